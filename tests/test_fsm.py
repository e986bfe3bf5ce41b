"""The one-hot state machine helper: used as m.FSM, its one-hotness flag can fail."""

import pytest
from amaranth import Fragment, Module, Signal
from amaranth.sim import Simulator

from hdl.fsm import OneHotFSM


def simulate(build, inputs):
    """Run the machine ``build(m, fsm, go)`` on the ``go`` sequence; return (state, one_hot) per cycle."""
    m = Module()
    go = Signal()
    fsm = OneHotFSM(m, ("A", "B", "C"), init="A", name="t")
    build(m, fsm, go)
    trace = []

    async def bench(ctx):
        for value in inputs:
            ctx.set(go, value)
            await ctx.tick()
            state = [s for s in "ABC" if ctx.get(fsm.ongoing(s))]
            trace.append(("".join(state), ctx.get(fsm.one_hot)))

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return trace


def cycle_through(m, fsm, go):
    for state, following in (("A", "B"), ("B", "C"), ("C", "A")):
        with fsm.state(state):
            with m.If(go):
                fsm.next(following)


def test_transitions_follow_the_inputs_and_stay_one_hot():
    trace = simulate(cycle_through, [1, 0, 1, 1, 0, 1])
    assert [s for s, _ in trace] == ["B", "B", "C", "A", "A", "B"]
    assert all(one_hot for _, one_hot in trace)


def test_two_transitions_in_one_cycle_break_one_hotness_and_the_flag_says_so():
    def forked(m, fsm, go):
        with fsm.state("A"):
            fsm.next("B")
            with m.If(go):
                m.d.sync += fsm.ongoing("C").eq(1)     # a second successor: a design error
    trace = simulate(forked, [0, 1])
    assert trace[0] == ("B", 1)
    assert simulate(forked, [1])[0] == ("BC", 0)


def test_misuse_is_refused():
    m = Module()
    with pytest.raises(ValueError, match="initial state 'X' is not one of"):
        OneHotFSM(m, ("A", "B"), init="X")
    fsm = OneHotFSM(m, ("A", "B"), init="A")
    with pytest.raises(RuntimeError, match="a transition outside a state block"):
        fsm.next("B")
    with pytest.raises(RuntimeError, match="state 'B' inside state 'A'"):
        with fsm.state("A"):
            with fsm.state("B"):
                pass
    Fragment.get(m, None)       # the module itself is still sound
