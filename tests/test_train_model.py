"""The train engine's reference model (tests/train_model.py) against the US checker: from
the edge front's presentations alone (hdl/edge_stamp.py, simulated beside the checkers on
the same levels), the same acceptances and train ends at the same cycles, with the same
arrivals, pulse counts and saturation, whenever the front merged nothing (issue 33: the
outcomes decided by the latched times, not by when an edge is served)."""

from hypothesis import assume, example, given, settings, strategies as st
from amaranth import Module
from amaranth.sim import Simulator

from hdl.edge_stamp import EdgeStamps
from hdl.us_checker import USChecker
from tests.train_model import TrainEngineModel
from tier import examples


SETTINGS = dict(period_min=21, period_max=29, min_high=2, pulses_required=3)


class CheckerBench:
    """One US checker per channel of a testbench's levels, beside the design under test:
    their acceptances and train ends, by channel, are the events it must match.

    With ``edge_pulses``, the checkers time the edges too, and each pair is taken in the
    cycle it is offered (as the capture unit's edge store does while it runs, one channel
    a cycle, when ``min_high >= channels - 1``): the event ``("edge", cycle, index, rise,
    fall, centre)`` has the offsets the edge store's read port gives (``rise - arrival``,
    the stored fall ``- arrival - 1``) and the centre word it would write from the pairs
    it holds, ``sum | count << 24`` over the first ``count = index + 1`` words of the
    channel (the checker's ``centre_count`` once the pair is taken). With ``take`` False
    the pairs are left to the caller (an edge store of its own). With ``quiet``, the
    changes of ``train.quiet``: ``("quiet_start", t)``, ``("quiet_end", t)`` at the first
    cycle of the new level."""

    def __init__(self, m, channels, pulse_width, edge_pulses=0, take=True, quiet=False):
        self.checkers, self.edge_pulses, self.take, self.quiet = [], edge_pulses, take, quiet
        self.was_quiet = [0] * channels
        for k in range(channels):
            m.submodules[f"checker{k}"] = checker = USChecker(period_width=8, timestamp_width=16,
                                                              pulse_width=pulse_width, edge_pulses=edge_pulses)
            self.checkers.append(checker)
        self.events = [[] for _ in range(channels)]
        self.store = [[(0, 0)] * edge_pulses for _ in range(channels)]     # the edge store's words

    def configure(self, ctx, settings):
        for checker in self.checkers:
            for name, value in settings.items():
                ctx.set(checker.settings[name], value)

    def step(self, ctx, levels, t):
        """Cycle ``t``: each checker's level, and the events it strobes."""
        for k, checker in enumerate(self.checkers):
            ctx.set(checker.rx, levels[k][t])
            ctx.set(checker.timestamp, t)
            if ctx.get(checker.train.ended):
                self.events[k].append(("ended", t, ctx.get(checker.train.pulses), ctx.get(checker.train.saturated)))
            if ctx.get(checker.train.accept):
                self.events[k].append(("accept", t, ctx.get(checker.train.arrival)))
            if self.quiet:
                quiet = ctx.get(checker.train.quiet)
                if quiet != self.was_quiet[k]:
                    self.events[k].append(("quiet_start" if quiet else "quiet_end", t))
                    self.was_quiet[k] = quiet
            if self.edge_pulses and self.take:
                offered = ctx.get(checker.train.edge)
                ctx.set(checker.train.edge_taken, offered)
                if offered:
                    i, base = ctx.get(checker.train.edge_index), ctx.get(checker.train.arrival)
                    assert ctx.get(checker.train.centre_count) == i     # the train's pairs in order
                    pair = ((ctx.get(checker.train.edge_rise) - base) % (1 << 16),
                            (ctx.get(checker.train.edge_fall) - base - 1) % (1 << 16))
                    self.store[k][i] = pair
                    centre = sum(map(sum, self.store[k][:i + 1])) % (1 << 24)
                    self.events[k].append(("edge", t, i, *pair, centre | (i + 1) << 24))


_ORDER = {"ended": 0, "accept": 1, "edge": 2, "quiet_end": 3, "quiet_start": 4}


def by_cycle(events, horizon):
    """Each channel's events of cycles up to ``horizon`` (those the design under test could
    know of by the end), in cycle order, an end before an acceptance before a pair of the
    same cycle."""
    return [sorted((e for e in ev if e[1] <= horizon), key=lambda e: (e[1], _ORDER[e[0]])) for ev in events]


def run_both(levels, pulse_width=8, edge_pulses=8, quiet=True, **overrides):
    """The checkers' events, the model's, and the front's overload count (with
    ``edge_pulses``, the pairs too; ``centre_pulses`` defaults to it)."""
    s = {**SETTINGS, **({"centre_pulses": edge_pulses} if edge_pulses else {}), **overrides}
    n, cycles = len(levels), len(levels[0])
    m = Module()
    m.submodules.front = front = EdgeStamps(n, synchronize=False)
    bench = CheckerBench(m, n, pulse_width, edge_pulses, quiet=quiet)
    model = TrainEngineModel(n, front.width, pulse_width=pulse_width, edge_pulses=edge_pulses, quiet=quiet, **s)
    overloads = []

    async def testbench(ctx):
        bench.configure(ctx, s)
        for t in range(cycles):
            ctx.set(front.timestamp, t % (1 << front.width))
            bench.step(ctx, levels, t)
            for k in range(n):
                ctx.set(front.rx[k], levels[k][t])
            if ctx.get(front.present):
                model.present(t, {name: ctx.get(getattr(front, name)) for name in
                                  ("channel", "rise", "fall", "rose", "fell", "fall_first", "high", "merged")})
            await ctx.tick()
        overloads.append(ctx.get(front.overloads))

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    horizon = cycles - n - 3                    # the last presentation's cycle
    return by_cycle(bench.events, horizon), by_cycle(model.events, horizon), overloads[0]


def levels_of(runs_per_channel, cycles):
    levels = []
    for runs in runs_per_channel:
        level = [0] * cycles
        for rise, high in runs:
            for t in range(rise, min(rise + high, cycles)):
                level[t] = 1
        levels.append(level)
    return levels


def runs_from(gaps_and_highs, start):
    runs, t = [], start
    for gap, high in gaps_and_highs:
        runs.append((t, max(1, min(high, gap - 1))))
        t += gap
    return runs, t


def test_a_burst_is_accepted_and_ends_at_the_checkers_cycles():
    bursts = [[(10 + 25 * i, 8) for i in range(6)], [(17 + 25 * i, 8) for i in range(4)], []]
    want, got, overloads = run_both(levels_of(bursts, 250))
    assert overloads == 0 and want == got
    assert ("accept", 10 + 50 + 2 + 1, 10) in got[0] and ("ended", 10 + 125 + 29 + 3, 6, 0) in got[0]
    # Pulse 1 of channel 0 rose at 35 and fell at 43 (its first low cycle): offsets 25 and
    # 33, the centre word of two pairs 0 + 8 + 25 + 33; seen two cycles after the fall.
    assert ("edge", 43 + 2, 1, 25, 33, 66 | 2 << 24) in got[0] and len([e for e in got[1] if e[0] == "edge"]) == 4
    # Quiet from reset's S = 0 + 29 + 2 on the silent channel 2; on channel 0 (its first rise
    # before that) from its last pulse's S, the cycle of its train's silence.
    assert got[2] == [("quiet_start", 31)] and ("quiet_start", 135 + 31) in got[0]


# Gaps mostly near the period window (19..31 around 21..29), sometimes anything; high times
# around min_high so that glitches and pulses mix (as tests/test_us_checker.py).
gap = st.one_of(st.integers(19, 31), st.integers(19, 31), st.integers(4, 70))
runs_strategy = st.lists(st.tuples(gap, st.integers(1, 12)), min_size=1, max_size=14)


@settings(max_examples=examples(120), deadline=None)
@example([[(25, 8)] * 10, [(25, 1), (25, 8)] * 4, [(30, 2)] * 6], 2, 3, 8)
@given(st.lists(runs_strategy, min_size=2, max_size=4), st.sampled_from([1, 2, 3, 5]), st.sampled_from([1, 3, 4]),
       st.sampled_from([8, 8, 3, 1, 0]))
def test_the_model_from_the_stamps_matches_the_checker(gaps_per_channel, min_high, required, centre):
    """The acceptances, ends and (K = 8, centre_pulses as drawn; 0 acts as 1) pairs."""
    runs, ends = zip(*(runs_from(g, 6 + 3 * k) for k, g in enumerate(gaps_per_channel)))
    levels = levels_of(runs, max(ends) + 50)
    want, got, overloads = run_both(levels, min_high=min_high, pulses_required=required, centre_pulses=centre)
    assume(overloads == 0)
    assert want == got


@settings(max_examples=examples(30), deadline=None)
@given(runs_strategy, st.sampled_from([2, 3]))
def test_saturating_counts_match(gaps, pulse_width):
    runs, end = runs_from([(25, 8)] * 9 + gaps, 6)
    want, got, overloads = run_both(levels_of([runs, []], end + 50), pulse_width=pulse_width, pulses_required=2)
    assume(overloads == 0)
    assert want == got


# High times up to beyond period_max + 2 (a pulse that falls after its train's silence has
# no pair), with gaps that leave them room.
long_runs = st.lists(st.tuples(st.integers(19, 70), st.one_of(st.integers(1, 12), st.integers(26, 45))),
                     min_size=1, max_size=10)


@settings(max_examples=examples(30), deadline=None)
@example([[(25, 8)] * 3 + [(60, 30), (25, 8)], [(25, 8)] * 3 + [(60, 31), (25, 8)]], 3)
@given(st.lists(long_runs, min_size=2, max_size=3), st.sampled_from([1, 3]))
def test_long_pulses_match(gaps_per_channel, required):
    runs, ends = zip(*(runs_from(g, 6 + 3 * k) for k, g in enumerate(gaps_per_channel)))
    want, got, overloads = run_both(levels_of(runs, max(ends) + 50), pulses_required=required)
    assume(overloads == 0)
    assert want == got
