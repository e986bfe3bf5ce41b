"""The per-channel edge front of the event-driven receive path (hdl/edge_stamp.py): every
edge presented within the service bound with its time, the overload rule, and no channel
touched by another's edges."""

import pytest
from hypothesis import given, settings, strategies as st
from amaranth.sim import Simulator

from hdl.edge_stamp import EdgeStamps, stamp_width
from tier import examples


def simulate(levels, *, synchronize=False, width=None, period=None):
    """Drive the channels' levels (a list per channel, one value a cycle; the timestamp is
    the cycle number); return the presentations, ``(cycle, fields)`` in order, and the
    final overload count."""
    n, cycles = len(levels), len(levels[0])
    dut = EdgeStamps(n, width=width, synchronize=synchronize, period=period)
    seen = []

    async def testbench(ctx):
        for t in range(cycles + dut.period + 4):
            for k in range(n):
                ctx.set(dut.rx[k], levels[k][t] if t < cycles else levels[k][-1])
            ctx.set(dut.timestamp, t % (1 << dut.width))
            if ctx.get(dut.present):
                seen.append((t, {name: ctx.get(getattr(dut, name)) for name in
                                 ("channel", "rise", "fall", "rose", "fell", "fall_first", "high", "merged")}))
            await ctx.tick()
        seen.append(("overloads", ctx.get(dut.overloads)))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    overloads = seen.pop()[1]
    return seen, overloads


def expected(levels, width, period=None):
    """What the docstring promises, from the levels alone: the service of channel k in
    the cycles ``c = k, k + n, ...`` (n the period) presents, a cycle later, the edges of
    cycles ``c - n .. c - 1`` (from 0 for the first)."""
    cycles = len(levels[0])
    n = period or len(levels)
    mask = (1 << width) - 1
    out, overloads = {}, 0
    for c in range(cycles + n + 3):
        k = c % n
        if k >= len(levels):
            continue
        lv = [levels[k][min(t, cycles - 1)] for t in range(c + 1)]
        edges = [(t, lv[t]) for t in range(max(0, c - n), c) if lv[t] != (lv[t - 1] if t else 0)]
        rises = [t for t, v in edges if v]
        falls = [t for t, v in edges if not v]
        fields = {"channel": k, "rose": int(bool(rises)), "fell": int(bool(falls)),
                  "high": lv[c - 1] if c else 0, "merged": int(len(rises) > 1 or len(falls) > 1)}
        if rises:
            fields["rise"] = rises[-1] & mask
        if falls:
            fields["fall"] = falls[0] & mask
        fields["fall_first"] = int(bool(rises and falls and falls[0] < rises[-1]))
        out[c + 1] = fields
        overloads += fields["merged"] and c + 1 < cycles + n + 3
    return out, overloads


def check(levels, width=None, period=None):
    n = period or len(levels)
    seen, overloads = simulate(levels, width=width, period=period)
    want, want_overloads = expected(levels, width or stamp_width(n), period)
    for t, fields in seen:
        exp = want[t]
        got = {key: value for key, value in fields.items() if key in exp}
        assert got == exp, (t, got, exp)
    assert overloads == want_overloads
    return seen


def runs_to_levels(runs, cycles):
    level = [0] * cycles
    for start, high in runs:
        for t in range(start, min(start + high, cycles)):
            level[t] = 1
    return level


def test_a_pulse_is_presented_with_its_edges_times_within_the_bound():
    # Channel 1 rises at 10 and falls at 17; 3 channels: served at cycles 1, 4, 7, ...
    levels = [[0] * 30, runs_to_levels([(10, 7)], 30), [0] * 30]
    seen = check(levels)
    rise = [(t, f) for t, f in seen if f["channel"] == 1 and f["rose"]]
    fall = [(t, f) for t, f in seen if f["channel"] == 1 and f["fell"]]
    assert [(t, f["rise"]) for t, f in rise] == [(14, 10 % 8)]      # served at 13, presented at 14
    assert [(t, f["fall"]) for t, f in fall] == [(20, 17 % 8)]
    # The service bound: within channels + 1 cycles of the edge.
    assert 14 - 10 <= 4 and 20 - 17 <= 4


def test_chatter_inside_an_interval_is_merged_and_counted():
    # Channel 0 of 3 (served at 0, 3, 6, ...): in its interval 3..5 it rises at 3, falls
    # at 4 (a glitch run) and rises at 5; the first fall and the latest rise are kept.
    level = [0] * 20
    for t in (3, 5, 6, 7, 8):
        level[t] = 1
    seen, overloads = simulate([level, [0] * 20, [0] * 20])
    check([level, [0] * 20, [0] * 20])
    merged = [(t, f) for t, f in seen if f["channel"] == 0 and f["merged"]]
    assert [(t, f["rise"], f["fall"], f["fall_first"]) for t, f in merged] == [(7, 5, 4, 1)]
    assert overloads == 1


levels_strategy = st.integers(2, 4).flatmap(
    lambda n: st.lists(st.lists(st.booleans(), min_size=40, max_size=40).map(lambda b: [int(x) for x in b]),
                       min_size=n, max_size=n))


@settings(max_examples=examples(60), deadline=None)
@given(levels_strategy)
def test_presentations_match_the_documented_rule_for_any_levels(levels):
    """Any levels, chatter at every cycle included: each presentation is the documented
    function of the channel's own edges in its interval, and the overload count counts
    the merged ones."""
    check(levels)


@settings(max_examples=20, deadline=None)
@given(levels_strategy, st.integers(1, 3))
def test_a_longer_service_period_has_idle_slots_and_the_same_rule(levels, extra):
    check(levels, period=len(levels) + extra)


@settings(max_examples=20, deadline=None)
@given(levels_strategy, st.integers(0, 3))
def test_a_channels_presentations_do_not_depend_on_the_others(levels, noisy):
    """Replacing every other channel's levels with chatter changes nothing presented for
    channel 0."""
    quiet = simulate(levels)[0]
    other = [levels[0]] + [[(t + noisy + j) % 2 for t in range(len(levels[0]))] for j in range(1, len(levels))]
    loud = simulate(other)[0]
    assert [f for _, f in quiet if f["channel"] == 0] == [f for _, f in loud if f["channel"] == 0]


def test_the_synchronizer_delays_every_channel_alike_by_two_cycles():
    level = runs_to_levels([(10, 9)], 40)
    direct = simulate([level, level])[0]
    synced = simulate([[0, 0] + level[:-2], [0, 0] + level[:-2]])[0]
    through = simulate([level, level], synchronize=True)[0]
    assert through == synced and through != direct


@pytest.mark.parametrize("channels, width, period", [(0, None, None), (3, 2, None), (16, 4, None),
                                                     (True, None, None), (3, None, 2), (3, 2, 4)])
def test_bad_parameters_are_refused_by_value(channels, width, period):
    with pytest.raises(ValueError, match="not"):
        EdgeStamps(channels, width=width, period=period)


def test_the_width_lifts_every_edge_back():
    # 2**width > channels + 1: an edge at most channels + 1 cycles old is unambiguous.
    for n in range(1, 17):
        assert (1 << stamp_width(n)) > n + 1 >= 1 << (stamp_width(n) - 1)
