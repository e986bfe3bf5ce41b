"""Receive path end to end at the pins: arrival orders, window, guard, TOA mode, wrap, reset."""

import gc
import itertools

import pytest
from amaranth import Signal, ResetInserter
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from hdl.capture import Capture
from hdl.params import ReceiveParams
from hdl.settings import setting
from sim.playback import Burst, burst_edges, play_edges
from rxsim import TEST_PARAMS, TEST_SETTINGS, burst, cyc, read_measure, run
from tier import examples


WINDOW, GUARD = TEST_SETTINGS["window"], TEST_SETTINGS["guard"]


def bursts_at(*starts, pulses=8):
    return {k: [burst(s, pulses)] for k, s in enumerate(starts) if s is not None}


@pytest.mark.parametrize("order", list(itertools.permutations(range(3))))
def test_every_arrival_order(order):
    offsets = [0, 37, 81]
    starts = [100 + offsets[order[k]] for k in range(3)]
    [m] = run(bursts_at(*starts))
    assert m["valid"] == 0b111 and not m["timeout"]
    assert m["delay"] == [s - starts[0] for s in starts]   # later minus channel 0
    assert m["first"] == starts.index(min(starts))
    assert m["t_first"] == min(starts) + 2                 # two synchronizer stages
    assert m["pulses"] == [8, 8, 8]


def test_simultaneous_arrivals():
    [m] = run(bursts_at(100, 100, 100))
    assert m["delay"] == [0, 0, 0] and m["first"] == 0 and m["valid"] == 0b111


@pytest.mark.parametrize("difference", [0, 1, 200, WINDOW - 1, WINDOW])
def test_differences_up_to_the_window_edge(difference):
    [m] = run(bursts_at(100, 100 + difference, 100))
    assert m["valid"] == 0b111 and m["delay"] == [0, difference, 0]


def test_a_difference_past_the_window_is_a_missing_channel():
    measures = run(bursts_at(100, 100 + WINDOW + 1, 100))
    assert measures[0]["valid"] == 0b101 and measures[0]["timeout"]
    assert measures[0]["delay"] == [0, 0, 0] and measures[0]["pulses"] == [8, 0, 8]
    # The late channel falls in the guard time: it does not make a half measure of its own.
    assert len(measures) == 1


def test_one_pulse_short_of_acceptance_is_missing():
    bursts = {0: [burst(100)], 1: [burst(120, pulses=2)], 2: [burst(140)]}
    [m] = run(bursts)
    assert m["valid"] == 0b101 and m["timeout"] and m["delay"] == [0, 0, 40]


def test_missing_reference_channel_uses_the_first_arrival():
    [m] = run(bursts_at(None, 150, 120))
    assert m["valid"] == 0b110 and m["timeout"] and m["first"] == 2
    assert m["delay"] == [0, 30, 0]


def test_echo_inside_the_guard_is_ignored_and_after_it_measured():
    echo_inside = 100 + 600           # the guard runs until ~1650 after the close at ~153
    echo_after = 100 + 200 + GUARD + 400
    bursts = {k: [burst(100 + 10 * k), burst(echo_inside + 10 * k), burst(echo_after + 10 * k)]
              for k in range(3)}
    measures = run(bursts)
    assert len(measures) == 2
    assert all(m["delay"] == [0, 10, 20] and m["valid"] == 0b111 for m in measures)
    assert measures[1]["t_first"] == echo_after + 2


def test_a_lone_train_runs_no_guard_time():
    # A short noise train on channel 1 opens a measure no other channel joins; the burst
    # 1000 cycles later (inside what would be its 1500-cycle guard) is measured in full.
    bursts = {0: [burst(1100)], 1: [burst(100, pulses=4), burst(1110)], 2: [burst(1120)]}
    lone, real = run(bursts)
    assert lone["valid"] == 0b010 and lone["timeout"] and lone["pulses"] == [0, 4, 0]
    assert real["valid"] == 0b111 and real["delay"] == [0, 10, 20] and real["t_first"] == 1100 + 2


def test_a_measure_of_two_channels_keeps_its_guard_time():
    # The same with the noise train heard on two channels: the guard time runs, and the
    # burst inside it is not measured.
    bursts = {0: [burst(1100)], 1: [burst(100, pulses=4), burst(1110)], 2: [burst(105, pulses=4), burst(1120)]}
    [m] = run(bursts)
    assert m["valid"] == 0b110 and m["timeout"] and m["delay"] == [0, 0, 5]


def test_burst_length_tells_transmitters_apart():
    measures = run({k: [burst(100, pulses=5), burst(100 + 3000, pulses=12)] for k in range(3)},
                   settings={**TEST_SETTINGS, "guard": 2000})
    assert [m["pulses"] for m in measures] == [[5, 5, 5], [12, 12, 12]]


def test_channel_ringing_past_the_guard_does_not_start_a_half_measure():
    # Channel 0 keeps ringing through the guard (150 pulses, 3750 cycles) and its train
    # restarts (a 12-cycle period) after the guard has ended, which the checker accepts anew.
    ringing = [burst(100, pulses=120), burst(100 + 119 * 25 + 12, pulses=30)]
    bursts = {0: ringing, 1: [burst(110)], 2: [burst(120)]}
    fresh = 100 + 150 * 25 + 1000
    for k in range(3):
        bursts[k].append(burst(fresh + 5 * k))
    measures = run(bursts)
    assert len(measures) == 2
    assert measures[0]["valid"] == 0b111 and measures[0]["delay"] == [0, 10, 20]
    assert measures[1]["valid"] == 0b111 and measures[1]["delay"] == [0, 5, 10]


def test_long_burst_is_published_when_the_guard_runs_out():
    bursts = {0: [burst(100, pulses=100)], 1: [burst(110)], 2: [burst(120)]}
    [m] = run(bursts)
    assert m["incomplete"] and m["valid"] == 0b111
    assert 50 <= m["pulses"][0] < 100 and m["pulses"][1:] == [8, 8]


def test_arrival_far_before_the_opening_one_is_rejected():
    # Channel 1 starts first but with long periods; channel 0, 140 cycles later with short
    # periods, is accepted first (20 pulses needed) and opens the measure. Channel 1's
    # arrival lies 140 cycles before the anchor: more than the 100-cycle window.
    bursts = {0: [Burst(cyc(240), 24, 21e-6, 8e-6)], 1: [Burst(cyc(100), 24, 29e-6, 8e-6)]}
    settings_ = {**TEST_SETTINGS, "pulses_required": 20, "window": 100}
    [m] = run(bursts, settings=settings_)
    assert m["rejected"] and m["timeout"] and m["valid"] & 0b010 == 0


def test_toa_mode_measures_from_the_trigger():
    # The window must cover the time of flight plus the acceptance latency (3 pulses).
    [m] = run(bursts_at(300, 340, 420), trigger_s=[cyc(50)],
              settings={**TEST_SETTINGS, "mode": 1, "window": 600})
    assert m["mode"] == 1 and m["valid"] == 0b111
    assert m["delay"] == [250, 290, 370] and m["t_first"] == 302 and m["first"] == 0


def test_toa_mode_ignores_bursts_without_a_trigger_and_rejects_early_ones():
    assert run(bursts_at(300, 340, 420), settings={**TEST_SETTINGS, "mode": 1}) == []
    # A train that began before the trigger is no time of flight.
    [m] = run(bursts_at(300, 340, 420), trigger_s=[cyc(330)],
              settings={**TEST_SETTINGS, "mode": 1})
    assert m["valid"] == 0b110 and m["rejected"] and m["delay"][1:] == [10, 90]


def test_toa_window_with_no_arrival_is_flagged():
    [m] = run({}, trigger_s=[cyc(50)], settings={**TEST_SETTINGS, "mode": 1})
    assert m["valid"] == 0 and m["timeout"] and m["t_first"] == 52


def test_timestamp_wrap_inside_a_measure():
    init = (1 << 32) - 120
    [m] = run(bursts_at(100, 150, 90), timestamp_init=init)
    assert m["delay"] == [0, 50, -10] and m["first"] == 2
    assert m["t_first"] == (init + 92) % (1 << 32)


def test_clear_in_the_middle_of_a_measure_drops_it_and_recovers():
    # Channel 0 opens at ~153; clear at 170, before channels 1 and 2 are accepted.
    second = 100 + 3000
    bursts = {k: [burst(100 + 40 * k), burst(second + 40 * k)] for k in range(3)}
    measures = run(bursts, actions=[(cyc(170), "clear", 1), (cyc(171), "clear", 0)])
    assert len(measures) == 1 and measures[0]["t_first"] == second + 2


def test_disable_stops_measuring():
    # Disabled at 50 and enabled again at 1500: the guard time runs until 3000.
    bursts = {k: [burst(100), burst(2000), burst(3500)] for k in range(3)}
    measures = run(bursts, actions=[(cyc(50), "enable", 0), (cyc(1500), "enable", 1)])
    assert [m["t_first"] for m in measures] == [3502]


def test_reset_in_the_middle_of_a_measure():
    params = TEST_PARAMS
    from hdl.receive_path import ReceivePath
    dut = ReceivePath(params)
    reset = Signal()
    top = ResetInserter(reset)(dut)
    second = 3000
    edges = burst_edges({k: [burst(100 + 40 * k), burst(second + 40 * k)] for k in range(3)})
    measures = []

    async def stimulus(ctx):
        for name, value in TEST_SETTINGS.items():
            ctx.set(setting(dut.settings, name), value)
        await play_edges(ctx, {k: dut.rx[k] for k in range(3)}, edges)

    async def resetter(ctx):
        await ctx.tick().repeat(170)
        ctx.set(reset, 1)
        await ctx.tick()
        ctx.set(reset, 0)
        # After reset the settings inputs are ports, not registers: they keep their values.

    async def collector(ctx):
        while True:
            await ctx.posedge(dut.measure.done)
            measures.append(read_measure(ctx, dut.measure, 3))

    sim = Simulator(top)
    sim.add_clock(1 / params.clk_freq)
    for bench in (stimulus, resetter, collector):
        sim.add_testbench(bench, background=True)
    sim.run_until(cyc(second + 2500))
    assert len(measures) == 1 and measures[0]["delay"] == [0, 40, 80]


@pytest.mark.parametrize("channels, starts", [(2, [100, 160]), (4, [130, 100, 190, 100])])
def test_two_and_four_channels(channels, starts):
    params = ReceiveParams(clk_freq=1e6, channels=channels, max_window_s=0.01)
    [m] = run(bursts_at(*starts), params=params)
    assert m["valid"] == (1 << channels) - 1
    assert m["delay"] == [s - starts[0] for s in starts]
    assert m["first"] == starts.index(min(starts))


# A constructor that raises leaves an object Amaranth warns was never elaborated.
@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")
def test_capture_rejects_bad_parameters():
    with pytest.raises(ValueError, match=r"^channel count must be at least 2, not 1$"):
        Capture(channels=1)
    with pytest.raises(ValueError, match=r"^timestamp width must be at least the window width \+ 2 \(25\), not 24$"):
        Capture(timestamp_width=24, window_width=23)
    gc.collect()  # let the warning fire here, where it is filtered


# --- Properties on random pulse trains ----------------------------------------------------

@settings(max_examples=examples(25), deadline=None)
@given(st.lists(st.floats(0, 300), min_size=3, max_size=3),
       st.floats(22.0, 28.0), st.integers(3, 10),
       st.lists(st.floats(100, 1200), max_size=3))
def test_differences_match_first_edges_and_one_measure_per_burst(starts, period, pulses, echoes):
    """A reported difference equals the difference of the first edges within the
    synchronizer's ±1 cycle; echoes inside the guard never make a second measure."""
    base = 100.0
    bursts = {}
    for k, s in enumerate(starts):
        t0 = (base + s) / 1e6
        bursts[k] = [Burst(t0, pulses, period * 1e-6, 8e-6)]
        for e in echoes:  # each echo comes back within the guard time of the close
            bursts[k].append(Burst(t0 + e * 1e-6 + pulses * period * 1e-6, pulses, period * 1e-6, 8e-6))
    # Merge overlapping trains of one channel by keeping them sorted and non-overlapping.
    for k in bursts:
        bursts[k].sort(key=lambda b: b.start_s)
        kept = [bursts[k][0]]
        for b in bursts[k][1:]:
            prev = kept[-1]
            if b.start_s > prev.start_s + prev.pulses * prev.period_s:
                kept.append(b)
        bursts[k] = kept
    measures = run(bursts)
    assert len(measures) == 1
    [m] = measures
    assert m["valid"] == 0b111
    for k in range(3):
        assert abs(m["delay"][k] - (starts[k] - starts[0])) <= 1
