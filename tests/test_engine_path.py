"""The receive path on the shared train engine (``ReceivePath(structure="engine")``, issue 33
step 4) against today's, one US checker per channel, on the same comparator levels: the same
records (mode, valid, first, t_first, delays, pulse counts, flags and every word of the edge
store), each published ``delay`` cycles later, whenever the engine's exactness conditions
hold (no merged edges, ``min_high >= period - 1``, ``period_max >= min_high + period``,
settings steady).

Here on Amaranth's simulator, both structures side by side, at the 1 MHz test clock
(``tests/rxsim.py``); the recordings of ``tests/data`` and the scenarios of
``sim/scenarios.py`` through the whole peripheral and the firmware model on Verilator are in
``tests/test_engine_recordings.py``."""

import gc

import pytest
from hypothesis import assume, example, given, settings, strategies as st
from amaranth import Module
from amaranth.sim import Simulator

from hdl.capture import edge_block
from hdl.params import ReceiveParams
from hdl.receive_path import ReceivePath
from hdl.replay import replay_delay
from hdl.settings import setting
from hdl.train_engine import ENGINE_LOOP, ENGINE_STAGES
from sim.playback import Burst, burst_edges, merge_edges, play_edges
from tests.rxsim import TEST_PARAMS, TEST_SETTINGS, burst, cyc, read_measure
from tier import examples


def exact_settings(params=TEST_PARAMS, **overrides):
    """TEST_SETTINGS with ``min_high`` raised to the engine's exactness bound if need be
    (``period - 1``: 2 at 3 channels, the service period ``max(channels, ENGINE_LOOP)``)."""
    period = max(params.channels, ENGINE_LOOP)
    s = {**TEST_SETTINGS, **overrides}
    s["min_high"] = max(s["min_high"], period - 1)
    return s


def run_both(bursts=None, *, edges=(), params=TEST_PARAMS, settings=None, duration_s=None, trigger_s=(),
             timestamp_init=0, actions=(), ram="lut"):
    """Both structures on the same inputs (``ram``: the engine's state memory); returns
    their records (each with ``cycle``, the timestamp at ``done``, and ``words``, the edge
    store read through the read port while the record is held), the engine path's delay
    and the front's overload count."""
    settings = exact_settings(params) if settings is None else settings
    m = Module()
    m.submodules.checkers = chk = ReceivePath(params, timestamp_init=timestamp_init)
    m.submodules.engine = eng = ReceivePath(params, timestamp_init=timestamp_init, structure="engine",
                                                engine_ram=ram)
    m.d.comb += [eng.rx.eq(chk.rx), eng.trigger.eq(chk.trigger), eng.settings.eq(chk.settings)]
    all_edges = merge_edges(burst_edges(bursts or {}), list(edges),
                            [(t, "trig", v) for t0 in trigger_s for t, v in ((t0, 1), (t0 + 2e-6, 0))],
                            list(actions))
    if duration_s is None:
        duration_s = (all_edges[-1][0] if all_edges else 0) + 3e-3 + settings.get("guard", 0) / params.clk_freq
    pins = {k: chk.rx[k] for k in range(params.channels)}
    pins["trig"] = chk.trigger
    for _, name, _ in actions:
        pins[name] = setting(chk.settings, name)
    n = params.channels
    size = (edge_block(params.edge_pulses) + 1) * n if params.edge_pulses else 0
    got = {"checkers": [], "engine": []}
    overloads = []

    async def stimulus(ctx):
        for name, value in settings.items():
            ctx.set(setting(chk.settings, name), value)
        await play_edges(ctx, pins, all_edges)

    def collector(dut, out):
        async def collect(ctx):
            while True:
                await ctx.posedge(dut.measure.done)
                record = read_measure(ctx, dut.measure, n)
                record["cycle"] = ctx.get(dut.timestamp)
                if size:
                    # Held (ready low) while the edge store is read, as the record ring does.
                    ctx.set(dut.measure.ready, 0)
                    words = []
                    for a in range(size):
                        ctx.set(dut.measure.edge_addr, a)
                        await ctx.tick().repeat(2)
                        words.append(ctx.get(dut.measure.edge_data))
                    ctx.set(dut.measure.ready, 1)
                    record["words"] = words
                out.append(record)
        return collect

    async def watch(ctx):
        await ctx.delay(duration_s - 2 / params.clk_freq)
        overloads.append(ctx.get(eng.front.overloads))

    sim = Simulator(m)
    sim.add_clock(1 / params.clk_freq)
    sim.add_testbench(stimulus, background=True)
    sim.add_testbench(collector(chk, got["checkers"]), background=True)
    sim.add_testbench(collector(eng, got["engine"]), background=True)
    sim.add_testbench(watch, background=True)
    sim.run_until(duration_s)
    return got["checkers"], got["engine"], eng.delay, overloads[0] if overloads else 0


def assert_same(want, got, delay):
    """The same records in the same order, each published ``delay`` cycles later (a record
    the checkers publish within ``delay`` cycles of the run's end may be missing)."""
    assert len(got) in (len(want), len(want) - 1)
    for w, g in zip(want, got):
        assert g["cycle"] - w["cycle"] == delay
        assert {k: v for k, v in g.items() if k != "cycle"} == {k: v for k, v in w.items() if k != "cycle"}


def check(*args, **kwargs):
    want, got, delay, overloads = run_both(*args, **kwargs)
    assert overloads == 0
    assert_same(want, got, delay)
    return want


def bursts_at(*starts, **kw):
    return {k: [burst(s, **kw)] for k, s in enumerate(starts)}


# (ReceivePaths made only to read their delay are never elaborated.)
@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")
def test_the_delay_is_the_documented_one():
    """D = period + ENGINE_STAGES + 1 (8 at 3 channels with four engine stages)."""
    assert ReceivePath(TEST_PARAMS, structure="engine").delay == replay_delay(max(3, ENGINE_LOOP)) \
        == max(3, ENGINE_LOOP) + ENGINE_STAGES + 1
    assert ReceivePath(TEST_PARAMS).delay == 0
    with pytest.raises(NotImplementedError, match="fast-forward"):
        ReceivePath(TEST_PARAMS, structure="engine", fast_forward=True)
    with pytest.raises(ValueError, match="structure must be one of checkers, engine, not 'x'"):
        ReceivePath(TEST_PARAMS, structure="x")
    gc.collect()  # let the warnings fire here, where they are filtered


# --- Cases of tests/test_capture.py and tests/test_edges.py, on both structures ---------

CASES = {
    "one burst": dict(bursts=bursts_at(100, 150, 90)),
    "two measures": dict(bursts={k: [burst(100 + 40 * k), burst(3100 + 30 * k, pulses=12)] for k in range(3)}),
    "echoes in the guard": dict(bursts={k: [burst(100 + 20 * k), burst(600 + 20 * k), burst(1300 + 7 * k)]
                                        for k in range(3)}),
    "a missing channel": dict(bursts={0: [burst(100)], 2: [burst(160)]}),
    "a lone train, then a burst": dict(bursts={0: [burst(100), burst(400 + 10)], 1: [burst(400 + 30)],
                                               2: [burst(400 + 50)]}),
    "toa": dict(bursts=bursts_at(150, 200, 260), trigger_s=[cyc(100)],
                settings=exact_settings(mode=1)),
    "toa without arrival": dict(bursts={}, trigger_s=[cyc(50)], settings=exact_settings(mode=1)),
    "wrap": dict(bursts=bursts_at(100, 150, 90), timestamp_init=(1 << 32) - 120),
    "clear": dict(bursts={k: [burst(100 + 40 * k), burst(3100 + 40 * k)] for k in range(3)},
                  actions=[(cyc(170), "clear", 1), (cyc(171), "clear", 0)]),
    "disable": dict(bursts={k: [burst(100), burst(2000), burst(3500)] for k in range(3)},
                    actions=[(cyc(50), "enable", 0), (cyc(1500), "enable", 1)]),
    "ringing past the guard": dict(bursts={0: [burst(100, pulses=120), burst(100 + 119 * 25 + 12, pulses=30),
                                               burst(5850)],
                                           1: [burst(110), burst(5855)], 2: [burst(120), burst(5860)]}),
    "rejected": dict(bursts={0: [Burst(cyc(240), 24, 21e-6, 8e-6)], 1: [Burst(cyc(100), 24, 29e-6, 8e-6)]},
                     settings=exact_settings(pulses_required=20, window=100)),
    "restart in a burst": dict(bursts={0: [burst(100, pulses=4), burst(100 + 3 * 25 + 12, pulses=6)],
                                       1: [burst(130)], 2: [burst(170)]}),
    "glitches": dict(bursts=bursts_at(100, 140, 180),
                     edges=[(cyc(t), k, v) for k in range(3) for t0 in (60, 118 + 25 * k, 400)
                            for t, v in ((t0 + 10 * k, 1), (t0 + 10 * k + 1, 0))]),
    "one pulse required": dict(bursts=bursts_at(100, 130, 160), settings=exact_settings(pulses_required=1)),
    "long high times": dict(bursts=bursts_at(100, 120, 140, high_cyc=20)),
    "centre pulses 3": dict(bursts=bursts_at(100, 120, 140), settings=exact_settings(centre_pulses=3)),
}


@pytest.mark.parametrize("ram", ["lut", "block"])
@pytest.mark.parametrize("name", CASES)
def test_the_same_records(name, ram):
    """Either engine memory (block RAM: iCE40's, its calendar in block RAM too)."""
    want = check(**CASES[name], ram=ram)
    assert want


@pytest.mark.parametrize("ram", ["lut", "block"])
@pytest.mark.parametrize("start", [100, 103, 106, 109, 112, 115, 118, 121])
def test_a_burst_that_outlasts_the_guard(start, ram):
    """Incomplete: the count so far when the guard time ran out (the engine's count
    changes, replayed), with the guard's end at every phase of the pulses' 25 cycles (by
    steps of 3): the same record."""
    bursts = {0: [burst(start, pulses=100)], 1: [burst(110)], 2: [burst(120)]}
    want = check(bursts, ram=ram)
    assert len(want) == 1 and want[0]["incomplete"]


@pytest.mark.parametrize("channels, starts", [(2, [100, 160]), (4, [130, 100, 190, 100])])
def test_two_and_four_channels(channels, starts):
    params = ReceiveParams(clk_freq=1e6, channels=channels, max_window_s=0.01)
    check(bursts_at(*starts), params=params, settings=exact_settings(params))


def test_saturating_counts():
    """2-bit counts (saturating at 3) and the edges of 2 pulses."""
    params = ReceiveParams(clk_freq=1e6, channels=3, max_window_s=0.01, pulse_width=2, edge_pulses=2)
    want = check(bursts_at(100, 110, 120, pulses=6), params=params,
                 settings=exact_settings(params, pulses_required=2, centre_pulses=2))
    assert want[0]["saturated"]


# --- Random trains ------------------------------------------------------------------------

trains = st.lists(st.tuples(st.integers(0, 500), st.integers(1, 12), st.floats(20.0, 31.0), st.integers(2, 14),
                            st.booleans()),
                  min_size=0, max_size=2)


@settings(max_examples=examples(25), deadline=None)
@example([[(0, 8, 25.0, 8, False)], [(40, 8, 25.0, 8, False)], [(80, 8, 25.0, 8, False)]], 2, 3, 8, False, 400)
@given(st.lists(trains, min_size=3, max_size=3), st.sampled_from([2, 3, 4]), st.sampled_from([1, 2, 3, 5]),
       st.sampled_from([1, 3, 8]), st.booleans(), st.sampled_from([150, 400]))
def test_random_trains_give_the_same_records(per_channel, min_high, required, centre, toa, window):
    """Up to two trains a channel (start, pulses, period 20–31 cycles: some out of the
    21–29 window, high time), some with a glitch after each pulse; DTOA or TOA (a trigger
    before the first train); any min_high at or above the exactness bound, pulses
    required, centre pulses, a short or long window (the guard, 500 cycles, is shorter
    than a long train: incomplete records, their running counts)."""
    bursts, edges = {}, []
    for k, channel in enumerate(per_channel):
        bursts[k] = []
        end = 0
        for start, pulses, period, high, glitchy in sorted(channel):
            start = max(start, end) + 100
            high = max(high, min_high)
            if high + 2 >= period:
                continue
            bursts[k].append(Burst(cyc(start), pulses, period * 1e-6, high * 1e-6))
            if glitchy:
                for i in range(pulses):
                    t = start + i * period + high + 3
                    if t + 2 < start + (i + 1) * period:
                        edges += [(cyc(t), k, 1), (cyc(t + 1), k, 0)]
            end = start + pulses * period + 10
    s = exact_settings(min_high=min_high, pulses_required=required, centre_pulses=centre, window=window,
                       guard=500, mode=int(toa))
    want, got, delay, overloads = run_both(bursts, edges=edges, settings=s, trigger_s=[cyc(60)] if toa else ())
    assume(overloads == 0)
    assert_same(want, got, delay)
