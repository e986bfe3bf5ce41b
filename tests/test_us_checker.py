"""US checker: pulse counting, period window, glitches, silence, burst length."""

import pytest
from hypothesis import example, given, settings, strategies as st
from amaranth.sim import Simulator

from hdl.us_checker import USChecker
from tier import examples


SETTINGS = dict(period_min=21, period_max=29, min_high=2, pulses_required=3)


def run_checker(runs, cycles=None, pulse_width=8, **overrides):
    """Drive ``rx`` high for each ``(rise_cycle, high_cycles)`` run; return the events.

    Returns a list of ``("accept", cycle, arrival)`` and ``("ended", cycle, pulses, saturated)``.
    The timestamp input equals the cycle number.
    """
    settings_ = {**SETTINGS, **overrides}
    if cycles is None:
        cycles = max((r + h for r, h in runs), default=0) + settings_["period_max"] + 5
    level = [0] * cycles
    for rise, high in runs:
        for t in range(rise, min(rise + high, cycles)):
            level[t] = 1
    dut = USChecker(period_width=8, timestamp_width=16, pulse_width=pulse_width)
    events = []

    async def testbench(ctx):
        for name, value in settings_.items():
            ctx.set(dut.settings[name], value)
        for t in range(cycles):
            ctx.set(dut.rx, level[t])
            ctx.set(dut.timestamp, t)
            if ctx.get(dut.train.ended):
                events.append(("ended", t, ctx.get(dut.train.pulses), ctx.get(dut.train.saturated)))
            if ctx.get(dut.train.accept):
                events.append(("accept", t, ctx.get(dut.train.arrival)))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    return events


def train(start, pulses, period=25, high=8):
    return [(start + i * period, high) for i in range(pulses)]


def accepts(events):
    return [e for e in events if e[0] == "accept"]


def test_two_pulses_are_not_a_burst_three_are():
    assert accepts(run_checker(train(10, 2))) == []
    # Accepted two cycles after the third pulse has been high for min_high = 2 cycles
    # (a registered pulse, a registered output): 60 + 1 + 2.
    assert accepts(run_checker(train(10, 3))) == [("accept", 63, 10)]


@pytest.mark.parametrize("required", [1, 2, 5])
def test_pulses_required_is_settable(required):
    events = run_checker(train(10, 6), pulses_required=required)
    last_rise = 10 + (required - 1) * 25
    assert accepts(events) == [("accept", last_rise + 3, 10)]


def test_required_zero_acts_as_one():
    assert accepts(run_checker(train(10, 2), pulses_required=0)) == [("accept", 13, 10)]


@pytest.mark.parametrize("period, accepted", [(20, False), (21, True), (29, True), (30, False)])
def test_period_window_edges(period, accepted):
    events = run_checker(train(10, 3, period=period))
    assert bool(accepts(events)) == accepted


def test_out_of_window_period_restarts_the_count():
    runs = [(10, 8), (35, 8), (50, 8), (75, 8), (100, 8)]  # 15-cycle period at the third pulse
    assert accepts(run_checker(runs)) == [("accept", 103, 50)]


def test_glitch_between_pulses_is_ignored():
    runs = train(10, 3)
    runs.insert(1, (22, 1))  # a one-cycle spike, shorter than min_high = 2
    assert accepts(run_checker(runs)) == [("accept", 63, 10)]


def test_glitch_before_the_train_is_not_its_first_edge():
    runs = [(3, 1)] + train(10, 3)
    assert accepts(run_checker(runs)) == [("accept", 63, 10)]


def test_min_high_boundary():
    assert accepts(run_checker(train(10, 3, high=3), min_high=3)) != []
    assert accepts(run_checker(train(10, 3, high=2), min_high=3)) == []


def test_silence_ends_the_train_and_reports_its_length():
    events = run_checker(train(10, 7))
    last_rise = 10 + 6 * 25
    assert events[-1] == ("ended", last_rise + 29 + 3, 7, 0)


def test_unaccepted_train_ends_silently():
    assert [e for e in run_checker(train(10, 2)) if e[0] == "ended"] == []


def test_restart_ends_an_accepted_train():
    runs = train(10, 4) + train(10 + 3 * 25 + 10, 4)  # the fifth pulse comes 10 cycles early
    events = run_checker(runs)
    assert events[:3] == [("accept", 63, 10), ("ended", 98, 4, 0), ("accept", 148, 95)]


def test_pulse_count_saturates_and_is_flagged():
    events = run_checker(train(10, 20), pulse_width=4)
    assert events[-1][0] == "ended" and events[-1][2:] == (15, 1)


def test_stuck_high_comparator_ends_the_train():
    runs = train(10, 3) + [(85, 200)]
    events = run_checker(runs, cycles=400)
    assert ("ended", 85 + 29 + 3, 4, 0) in events


# --- Property test against an event-level reference model ---------------------------------

def reference(runs, period_min=21, period_max=29, min_high=2, pulses_required=3):
    """The checker's acceptances, computed from the high runs rather than cycle by cycle."""
    events = []
    count, accepted, last_rise, first = 0, False, None, None
    glitches = []  # high runs shorter than min_high since the last pulse
    for rise, high in sorted(runs):
        if high < min_high:
            glitches.append((rise, high))
            continue
        if count:
            # The train ends in the first cycle after last_rise + period_max in which no
            # glitch is pending (high, and not yet min_high long); it survives if that
            # cycle is not before this pulse's rise.
            silence = last_rise + period_max + 1
            for r, h in glitches:
                if r <= silence < r + h:
                    silence = r + h
            if silence < rise:
                count, accepted = 0, False
        period = rise - last_rise if last_rise is not None else None
        if count and period_min <= period <= period_max:
            count += 1
        else:
            count, accepted, first = 1, False, rise
        last_rise, glitches = rise, []
        if not accepted and count >= max(pulses_required, 1):
            accepted = True
            events.append(("accept", rise + min_high + 1, first))
    return events


# Gaps mostly near the period window (19..31 around 21..29), sometimes anything; high times
# around min_high = 2 so that glitches and pulses mix.
gap = st.one_of(st.integers(19, 31), st.integers(19, 31), st.integers(2, 60))
runs_strategy = st.lists(st.tuples(gap, st.integers(1, 6)), min_size=1, max_size=16)


@settings(max_examples=examples(150), deadline=None)
@given(runs_strategy)
def test_accepts_match_the_reference_model(gaps_and_highs):
    runs, t = [], 5
    for gap, high in gaps_and_highs:
        high = min(high, gap - 1) if gap > 1 else 1
        runs.append((t, high))
        t += gap
    got = accepts(run_checker(runs, cycles=t + 40))
    want = reference(runs)
    assert got == want


@settings(max_examples=examples(60), deadline=None)
@example([(2, 1), (2, 1), (2, 1), (25, 1), (2, 1)], [False] * 8, 1, 1)   # pulses two cycles apart
@given(runs_strategy, st.lists(st.booleans(), min_size=8, max_size=8), st.sampled_from([1, 2]),
       st.sampled_from([1, 3]))
def test_arrival_is_steady_after_an_acceptance_and_while_held(gaps_and_highs, hold_pattern, min_high, required):
    """The contract the capture unit relies on instead of copying arrivals: the arrival is
    the same in the cycle after `accept` and the next, and from one cycle to the next while
    `hold`. (A minimum high time of 1 lets pulses come two cycles apart: a train can
    start in the cycle after an acceptance.)"""
    runs, t = [], 5
    for gap, high in gaps_and_highs:
        runs.append((t, min(high, gap - 1) if gap > 1 else 1))
        t += gap
    cycles = t + 40
    level = [0] * cycles
    for rise, high in runs:
        for c in range(rise, min(rise + high, cycles)):
            level[c] = 1
    dut = USChecker(period_width=8, timestamp_width=16, pulse_width=8)
    broken = []

    async def testbench(ctx):
        for name, value in {**SETTINGS, "min_high": min_high, "pulses_required": required}.items():
            ctx.set(dut.settings[name], value)
        steady, after, last = False, False, None
        for c in range(cycles):
            ctx.set(dut.rx, level[c])
            ctx.set(dut.timestamp, c)
            hold = hold_pattern[(c // 7) % len(hold_pattern)]     # held in stretches of 7 cycles
            ctx.set(dut.train.hold, hold)
            arrival = ctx.get(dut.train.arrival)
            if steady and arrival != last:
                broken.append(c)
            steady, last = after or hold, arrival
            after = bool(ctx.get(dut.train.accept))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert broken == []
