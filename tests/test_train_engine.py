"""The shared train engine (hdl/train_engine.py) behind the edge front (hdl/edge_stamp.py)
against one US checker per channel on the same levels: the same acceptances and train
ends, at the cycles the checkers strobe them, with the same arrivals, counts and
saturation (issue 33), whenever nothing was merged and the engine's exactness conditions
hold (min_high >= period - 1, period_max >= min_high + period)."""

import pytest
from hypothesis import assume, example, given, settings, strategies as st
from amaranth import Module
from amaranth.sim import Simulator

from hdl.edge_stamp import EdgeStamps
from hdl.edge_store import EdgeStore
from hdl.train_engine import ENGINE_LOOP, ENGINE_STAGES, TrainEngine
from tests.test_train_model import CheckerBench, by_cycle, levels_of, long_runs, runs_from, runs_strategy
from tests.train_model import lift
from tier import examples


SETTINGS = dict(period_min=21, period_max=29, min_high=2, pulses_required=3)


def run_both(levels, pulse_width=8, edge_pulses=8, quiet=True, ram="lut", **overrides):
    """The checkers' events, the engine's, and the front's overload count (with
    ``edge_pulses``, the pairs too; ``centre_pulses`` defaults to it)."""
    s = {**SETTINGS, **({"centre_pulses": edge_pulses} if edge_pulses else {}), **overrides}
    n, cycles = len(levels), len(levels[0])
    period = max(n, ENGINE_LOOP)
    m = Module()
    m.submodules.front = front = EdgeStamps(n, period=period, synchronize=False)
    m.submodules.engine = engine = TrainEngine(channels=n, period=period, width=front.width, period_width=8,
                                               pulse_width=pulse_width, timestamp_width=16, edge_pulses=edge_pulses,
                                               quiet=quiet, ram=ram)
    for name in ("channel", "next_channel", "rise", "fall", "rose", "fell", "fall_first", "high", "merged",
                 "present"):
        if name in engine.signature.members:
            m.d.comb += getattr(engine, name).eq(getattr(front, name))
    bench = CheckerBench(m, n, pulse_width, edge_pulses, quiet=quiet)
    got, overloads = [[] for _ in range(n)], []

    async def testbench(ctx):
        bench.configure(ctx, s)
        for name, value in s.items():
            ctx.set(engine.settings[name], value)
        for t in range(cycles):
            ctx.set(front.timestamp, t % (1 << front.width))
            ctx.set(engine.timestamp, t)
            bench.step(ctx, levels, t)
            for k in range(n):
                ctx.set(front.rx[k], levels[k][t])
            # The engine's times are local (low bits); lifted here, as a consumer would.
            k = ctx.get(engine.event_channel)
            if ctx.get(engine.ended):
                ended_at = lift(ctx.get(engine.ended_at), engine.event_width, t)
                got[k].append(("ended", ended_at, ctx.get(engine.pulses), ctx.get(engine.saturated)))
                assert t - ended_at <= period + 1 + ENGINE_STAGES
            if ctx.get(engine.accept):
                accept_at = lift(ctx.get(engine.accept_at), engine.event_width, t)
                got[k].append(("accept", accept_at, lift(ctx.get(engine.arrival), engine.arrival_width, t)))
                assert t - accept_at <= period + 1 + ENGINE_STAGES
            if edge_pulses and ctx.get(engine.edge):
                edge_at, i = lift(ctx.get(engine.edge_at), engine.event_width, t), ctx.get(engine.edge_index)
                got[k].append(("edge", edge_at, i, ctx.get(engine.edge_rise), ctx.get(engine.edge_fall),
                               ctx.get(engine.centre_sum) | (i + 1) << 24))
                assert t - edge_at <= period + 1 + ENGINE_STAGES
            # Quiet: at most a start, an end and a restart a presentation, in that order.
            for name, kind in (("quiet_start", "quiet_start"), ("quiet_end", "quiet_end"),
                               ("quiet_restart", "quiet_start")):
                if quiet and ctx.get(getattr(engine, name)):
                    at = lift(ctx.get(getattr(engine, name + "_at")), engine.event_width, t)
                    got[k].append((kind, at))
                    assert t - at <= period + 1 + ENGINE_STAGES
            await ctx.tick()
        overloads.append(ctx.get(front.overloads))

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    horizon = cycles - period - ENGINE_STAGES - 3
    return by_cycle(bench.events, horizon), by_cycle(got, horizon), overloads[0]


RAMS = pytest.mark.parametrize("ram", ["lut", "block"])   # ("ff" simulates as "lut")


@RAMS
def test_a_burst_is_accepted_and_ends_at_the_checkers_cycles(ram):
    bursts = [[(10 + 25 * i, 8) for i in range(6)], [(17 + 25 * i, 8) for i in range(4)], []]
    want, got, overloads = run_both(levels_of(bursts, 250), ram=ram)
    assert overloads == 0 and want == got
    assert ("accept", 10 + 50 + 2 + 1, 10) in got[0] and ("ended", 10 + 125 + 29 + 3, 6, 0) in got[0]
    assert ("edge", 43 + 2, 1, 25, 33, 66 | 2 << 24) in got[0] and len([e for e in got[1] if e[0] == "edge"]) == 4
    assert got[2] == [("quiet_start", 31)] and ("quiet_start", 135 + 31) in got[0]


@RAMS
@settings(max_examples=examples(100), deadline=None)
@example([[(25, 8)] * 10, [(25, 1), (25, 8)] * 4, [(30, 2)] * 6], 3, 3, 8)
@given(st.lists(runs_strategy, min_size=2, max_size=4), st.sampled_from([3, 4, 6]), st.sampled_from([1, 3, 4]),
       st.sampled_from([8, 8, 3, 1, 0]))
def test_the_engine_matches_the_checker(ram, gaps_per_channel, min_high, required, centre):
    """The acceptances, ends and (K = 8, centre_pulses as drawn; 0 acts as 1) pairs."""
    runs, ends = zip(*(runs_from(g, 6 + 3 * k) for k, g in enumerate(gaps_per_channel)))
    levels = levels_of(runs, max(ends) + 60)
    want, got, overloads = run_both(levels, min_high=min_high, pulses_required=required, centre_pulses=centre,
                                    ram=ram)
    assume(overloads == 0)
    assert want == got


@RAMS
@settings(max_examples=examples(30), deadline=None)
@given(runs_strategy, st.sampled_from([2, 3]))
def test_saturating_counts_match(ram, gaps, pulse_width):
    runs, end = runs_from([(25, 8)] * 9 + gaps, 6)
    # (The engine times the edges of at most 2**pulse_width - 2 pulses.)
    want, got, overloads = run_both(levels_of([runs, []], end + 60), pulse_width=pulse_width, pulses_required=2,
                                    min_high=3, edge_pulses=(1 << pulse_width) - 2, ram=ram)
    assume(overloads == 0)
    assert want == got


@RAMS
@settings(max_examples=examples(4), deadline=None)
@given(st.lists(st.tuples(st.integers(0, 400), st.integers(3, 7), st.integers(17, 60), st.booleans()),
                min_size=16, max_size=16))
def test_sixteen_channels_at_a_service_period_of_sixteen(ram, trains):
    """16 channels (a service period of 16 cycles, the one a full receiver array has):
    a train on every channel, of any start, length and high time above min_high = 16,
    100-cycle periods in [85, 115], with or without a glitch (high 5 cycles) between
    pulses: the same events as the checkers'."""
    runs = []
    for start, pulses, high, glitchy in trains:
        rs = [(6 + start + 100 * i, high) for i in range(pulses)]
        if glitchy:
            rs += [(6 + start + 100 * i + 75, 5) for i in range(pulses)]
        runs.append(rs)
    levels = levels_of(runs, max(r + 200 for rs in runs for r, _ in rs))
    want, got, overloads = run_both(levels, period_min=85, period_max=115, min_high=16, pulses_required=3,
                                    ram=ram)
    assume(overloads == 0)
    assert want == got and all(want)


@RAMS
@settings(max_examples=examples(30), deadline=None)
@example([[(25, 8)] * 3 + [(60, 30), (25, 8)], [(25, 8)] * 3 + [(60, 31), (25, 8)]], 3, 3)
@given(st.lists(long_runs, min_size=2, max_size=3), st.sampled_from([3, 6]), st.sampled_from([1, 3]))
def test_long_pulses_match(ram, gaps_per_channel, min_high, required):
    """High times beyond period_max + 2 too: a pulse that falls after its train's silence
    has no pair."""
    runs, ends = zip(*(runs_from(g, 6 + 3 * k) for k, g in enumerate(gaps_per_channel)))
    want, got, overloads = run_both(levels_of(runs, max(ends) + 60), min_high=min_high, pulses_required=required,
                                    ram=ram)
    assume(overloads == 0)
    assert want == got


@RAMS
def test_without_edges(ram):
    """edge_pulses = 0 and no quiet: no such ports, the same trains."""
    bursts = [[(10 + 25 * i, 8) for i in range(6)], [(17 + 25 * i, 8) for i in range(4)], []]
    want, got, overloads = run_both(levels_of(bursts, 250), edge_pulses=0, quiet=False, ram=ram)
    assert overloads == 0 and want == got and not any(e[0] == "edge" for ev in got for e in ev)


@RAMS
def test_the_edge_store_holds_what_the_edge_events_say(ram):
    """Today's path itself: three checkers with edges into an EdgeStore (taking one channel
    a cycle, min_high >= channels - 1), its centre words summed and every word read back
    through its read port, against the store image the engine's edge events make: per
    channel, the pairs of its last train (from its last index-0 event), at or beyond their
    count 0, and the centre word of that train's last pair."""
    K, n = 8, 3
    trains = [[(10 + 25 * i, 8) for i in range(11)],                      # more pulses than K
              [(17 + 25 * i, 6) for i in range(5)] + [(17 + 25 * 4 + 40 + 25 * i, 9) for i in range(3)],
              [(12 + 23 * i, 4) for i in range(6)]]                      # a restart on channel 1
    levels = levels_of(trains, 420)
    s = {**SETTINGS, "centre_pulses": K}
    m = Module()
    m.submodules.front = front = EdgeStamps(n, period=n, synchronize=False)
    m.submodules.engine = engine = TrainEngine(channels=n, period=n, width=front.width, period_width=8,
                                               pulse_width=8, timestamp_width=16, edge_pulses=K, ram=ram)
    for name in ("channel", "next_channel", "rise", "fall", "rose", "fell", "fall_first", "high", "merged",
                 "present"):
        if name in engine.signature.members:
            m.d.comb += getattr(engine, name).eq(getattr(front, name))
    bench = CheckerBench(m, n, 8, K, take=False)
    m.submodules.store = store = EdgeStore(channels=n, edge_pulses=K, edge_width=16)
    for k, checker in enumerate(bench.checkers):
        t = checker.train
        m.d.comb += [store.edge[k].eq(t.edge), store.index[k].eq(t.edge_index), store.rise[k].eq(t.edge_rise),
                     store.fall[k].eq(t.edge_fall), t.edge_taken.eq(store.taken[k]),
                     store.count[k].eq(t.centre_count), store.arrival[k].eq(t.arrival)]
    events = [[] for _ in range(n)]
    words = {}

    async def testbench(ctx):
        bench.configure(ctx, s)
        for name, value in s.items():
            ctx.set(engine.settings[name], value)
        ctx.set(store.run, 1)
        for t in range(len(levels[0])):
            ctx.set(front.timestamp, t % (1 << front.width))
            ctx.set(engine.timestamp, t)
            bench.step(ctx, levels, t)
            for k in range(n):
                ctx.set(front.rx[k], levels[k][t])
            if ctx.get(engine.edge):
                events[ctx.get(engine.event_channel)].append(
                    (ctx.get(engine.edge_index), ctx.get(engine.edge_rise), ctx.get(engine.edge_fall),
                     ctx.get(engine.centre_sum)))
            await ctx.tick()
        ctx.set(store.run, 0)
        ctx.set(store.sum, 1)
        while not ctx.get(store.summed):
            await ctx.tick()
        ctx.set(store.sum, 0)
        for addr in range(store.size + 1):          # two cycles of latency: set, tick, tick, read
            if addr < store.size:
                ctx.set(store.read_addr, addr)
            await ctx.tick()
            if addr >= 1:
                words[addr - 1] = ctx.get(store.read_data)

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    want = {}
    for k, ev in enumerate(events):
        last = max(i for i, e in enumerate(ev) if e[0] == 0)
        train = ev[last:]
        assert [e[0] for e in train] == list(range(len(train)))
        for i in range(store.block):
            want[k * store.block + i] = train[i][1] | train[i][2] << 16 if i < len(train) else 0
        want[store.centres + k] = train[-1][3] | len(train) << 24
    assert [len(ev) for ev in events] == [8, 5 + 3, 6] and words == want
