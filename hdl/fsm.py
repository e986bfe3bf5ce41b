"""A state machine with one flip-flop per state, for where a binary-encoded ``m.FSM`` is
measured too slow (the capture unit: `m.FSM` put its state decode in front of the enables
of a dozen registers, 47.8 MHz on the iCEBreaker against 54.7 MHz one-hot)."""

from contextlib import contextmanager

from amaranth import Cat, Signal


__all__ = ["OneHotFSM"]


class OneHotFSM:
    """A one-hot state machine built into module ``m``, used like ``m.FSM``::

        fsm = OneHotFSM(m, ("IDLE", "RUN"), init="IDLE", name="phase")
        with fsm.state("IDLE"):
            with m.If(go):
                fsm.next("RUN")

    Each state is a flip-flop (``fsm.ongoing(name)``) and a transition clears the current
    state's and sets the next one's, so the decode costs nothing. Nothing in the logic
    keeps the flags one-hot but the transitions themselves: ``fsm.one_hot`` is high while
    exactly one flag is set, for a formal check to assert.

    Unlike ``m.FSM``, the blocks of different states are independent ``m.If`` blocks: a
    transition made in a state's block must be the only one made in it that cycle.
    """

    def __init__(self, m, states, *, init, name="state"):
        if init not in states:
            raise ValueError(f"initial state {init!r} is not one of {states!r}")
        self.m = m
        self._flags = {s: Signal(init=s == init, name=f"{name}_{s.lower()}") for s in states}
        self._current = None
        self.one_hot = Signal(name=f"{name}_one_hot")
        flags = Cat(*self._flags.values())
        # Exactly one bit set: nonzero, and clearing its lowest set bit leaves nothing.
        m.d.comb += self.one_hot.eq((flags != 0) & ((flags & (flags - 1)) == 0))

    def ongoing(self, state):
        """The flag of ``state``."""
        return self._flags[state]

    @contextmanager
    def state(self, state):
        """The logic of ``state``: an ``m.If`` on its flag, in which :meth:`next` works."""
        if self._current is not None:
            raise RuntimeError(f"state {state!r} inside state {self._current!r}")
        self._current = state
        try:
            with self.m.If(self._flags[state]):
                yield
        finally:
            self._current = None

    def next(self, state):
        """Go to ``state`` at the next cycle (from within a :meth:`state` block)."""
        if self._current is None:
            raise RuntimeError("a transition outside a state block")
        self.m.d.sync += [self._flags[self._current].eq(0), self._flags[state].eq(1)]
