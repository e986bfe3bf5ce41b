"""The peripheral end to end: bursts at the pins, the soft-CPU model over Wishbone, seconds out."""

import math

import numpy as np
from amaranth.sim import Simulator

from soc.cpu import SoftCPU, WishboneMaster
from soc.peripheral import Peripheral
from soc.regmap import RegisterMap
from sim.playback import burst_edges, play_edges
from rxsim import TEST_PARAMS, TEST_SETTINGS, burst, cyc, run_until_done


REGMAP = RegisterMap(TEST_PARAMS, ring_depth=8)


def run_peripheral(bursts, *, ctrl=0b001, trigger_s=(), records=2, use_irq=False, until_s=0.02,
                   settings=TEST_SETTINGS):
    dut = Peripheral(REGMAP)
    edges = burst_edges(bursts) + [(t, "trig", v) for t0 in trigger_s for t, v in ((t0, 1), (t0 + 2e-6, 0))]
    edges.sort(key=lambda e: e[0])
    pins = {k: dut.rx[k] for k in range(REGMAP.params.channels)}
    pins["trig"] = dut.trigger
    got, info = [], {}

    async def firmware(ctx):
        master = WishboneMaster(ctx, dut.bus, dut.irq, clk_freq=REGMAP.params.clk_freq)
        cpu = SoftCPU(master, REGMAP)
        info.update(await cpu.boot())
        await cpu.configure(**settings, ctrl=ctrl)
        cycles_before = master.cycles
        cpu.bus.busy_s = 0
        await cpu.run(got.append, records=records, use_irq=use_irq)
        info["cycles_per_record"] = round(cpu.bus_time_per_record_s * REGMAP.params.clk_freq, 6)
        info["setup_cycles"] = cycles_before

    async def stimulus(ctx):
        await play_edges(ctx, pins, edges)

    sim = Simulator(dut)
    sim.add_clock(1 / REGMAP.params.clk_freq)
    sim.add_testbench(firmware)
    sim.add_testbench(stimulus, background=True)
    run_until_done(sim, until_s, REGMAP.params.clk_freq)
    return got, info


def test_records_reach_the_firmware_in_seconds():
    # Bursts start after the firmware has configured the settings (~50 cycles).
    bursts = {k: [burst(400 + d), burst(4000 + 2 * d, pulses=5)] for k, d in enumerate([0, 30, -12])}
    records, info = run_peripheral(bursts)
    assert info == {**info, "channels": 3, "clk_freq": 1e6}
    assert [r.seq for r in records] == [1, 2]
    first, second = records
    assert first.arrivals_cyc == (0, 30, -12) and second.arrivals_cyc == (0, 60, -24)
    np.testing.assert_allclose(first.arrivals_s, [0, 30e-6, -12e-6])
    assert first.first == 2 and first.pulses == (8, 8, 8) and second.pulses == (5, 5, 5)
    assert first.flags == () and first.mode == "dtoa"
    assert first.t_first_cyc == 400 - 12 + 2
    # Polling SEQ while waiting dominates; the record itself is 7 reads and an ACK write.
    assert info["cycles_per_record"] >= 4 * (REGMAP.record.words + 1)


def test_interrupt_driven_firmware_and_missing_channel():
    bursts = {0: [burst(400)], 2: [burst(450)]}
    records, info = run_peripheral(bursts, records=1, use_irq=True)
    [r] = records
    assert r.arrivals_cyc == (0, None, 50) and r.flags == ("timeout",)
    assert math.isnan(r.arrivals_s[1])
    # Waiting on the interrupt costs no polling. Accesses: CTRL read and write (enable the
    # interrupt), the IRQ clear, one SEQ read, the record's words, the ACK commit; each takes
    # five cycles but the first (the bus was idle before it).
    assert info["cycles_per_record"] == 5 * (REGMAP.record.words + 5) - 1


def test_toa_mode_through_ctrl():
    records, _ = run_peripheral(bursts={k: [burst(600 + 40 * k)] for k in range(3)},
                                ctrl=0b011, trigger_s=[cyc(300)], records=1,
                                # the window covers the flight time and 3 pulses of latency
                                settings={**TEST_SETTINGS, "window": 600})
    [r] = records
    assert r.mode == "toa" and r.arrivals_cyc == (300, 340, 380)
    np.testing.assert_allclose(r.arrivals_s, [300e-6, 340e-6, 380e-6])
