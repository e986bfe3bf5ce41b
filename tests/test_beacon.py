"""Beacon sequencer: timing to the cycle."""

import gc

import pytest
from amaranth.sim import Simulator

from hdl.beacon import BeaconSequencer


def trace(dut, cycles):
    out = []

    async def bench(ctx):
        for _ in range(cycles):
            await ctx.tick()
            out.append((ctx.get(dut.tx), ctx.get(dut.driver_en), ctx.get(dut.active)))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return out


def test_trains_alternate_with_their_lengths_to_the_cycle():
    dut = BeaconSequencer(transmitters=2, carrier_cyc=10, slot_cyc=200, pulses=(3, 5))
    out = trace(dut, 600)
    tx = [t for t, _, _ in out]
    # Outputs are registered: slot cycle i shows on sample i (the sample after tick i+1).
    for slot, (bit, pulses) in enumerate([(1, 3), (2, 5), (1, 3)]):
        base = slot * 200
        for i in range(200):
            period, phase = divmod(i, 10)
            want = bit if (period < pulses and phase < 5) else 0
            assert tx[base + i] == want, (slot, i)
            assert out[base + i][1] == (period < pulses)          # driver enable
            assert out[base + i][2] == slot % 2                    # which transmitter


def test_three_transmitters_in_turn_and_disable():
    dut = BeaconSequencer(transmitters=3, carrier_cyc=4, slot_cyc=40, pulses=(1, 2, 3))
    out = trace(dut, 160)
    firsts = [next(i for i in range(s * 40, s * 40 + 40) if out[i][0]) - s * 40 for s in range(4)]
    assert firsts == [0, 0, 0, 0]
    assert [sum(1 for i in range(s * 40, s * 40 + 40) if out[i][0]) for s in range(4)] == [2, 4, 6, 2]
    assert [out[s * 40][0] for s in range(4)] == [1, 2, 4, 1]


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")
def test_bad_parameters():
    with pytest.raises(ValueError, match=r"^need one positive pulse count per transmitter, not \(8,\)$"):
        BeaconSequencer(transmitters=2, pulses=(8,))
    with pytest.raises(ValueError, match="shorter than the longest train"):
        BeaconSequencer(carrier_cyc=1250, slot_cyc=1000, pulses=(8, 12))
    gc.collect()  # let the warning fire here, where it is filtered
