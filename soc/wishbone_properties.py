"""Formal properties of a Wishbone B4 classic slave, written from the B4 specification, for
SymbiYosys (``tests/test_formal_bus.py`` proves them on the register file by k-induction).

The master is free within the rules of a classic master, and may abort: it may drop ``stb``
(or ``cyc``, which drops ``stb``) before the answer. The slave must then keep:

- RULE 3.35 (the answer responds to ``cyc & stb``), in its registered form: ``ack`` or
  ``err`` only in a cycle that follows one in which ``cyc & stb`` was high, and never in
  the cycle after an answer unless ``stb`` is still high (a new access).
- The terminations exclude each other: at most one of ``ack`` and ``err`` at a time.
- A bounded answer: a request held for ``max_wait`` cycles is answered (no lock-up; a
  slave that never answers would pass the rules above).
"""

from amaranth import Elaboratable, Module, Signal
from amaranth.hdl import Assert, Assume


__all__ = ["ClassicSlaveProperties"]


class ClassicSlaveProperties(Elaboratable):
    """Assumptions on the master's side of ``bus`` and assertions on the slave's side.

    Parameters
    ----------
    bus : the slave's view of a :class:`~soc.wishbone.WishboneSignature` (its ``bus`` port)
    max_wait : int
        Cycles a held request may go unanswered (counting from its first cycle, the answer's
        cycle excluded).
    aborts : bool
        Whether the master may abandon an access.

    Attributes
    ----------
    held : Signal
        ``cyc & stb`` this cycle.
    answer : Signal
        ``ack | err`` this cycle.
    settled : Signal
        High from the second cycle on: the cycle before is a real one (a one-cycle-behind
        property holds only when it is high).
    """

    def __init__(self, bus, *, max_wait, aborts=True):
        self.bus, self.max_wait, self.aborts = bus, max_wait, aborts
        self.held, self.answer, self.settled = Signal(), Signal(), Signal()

    def elaborate(self, platform):
        m = Module()
        bus, held, answer, settled = self.bus, self.held, self.answer, self.settled
        m.d.comb += [held.eq(bus.cyc & bus.stb), answer.eq(bus.ack | bus.err)]
        m.d.sync += settled.eq(1)

        # The cycle before, and how long the present request has waited.
        was_held, was_answer, was_we = Signal(), Signal(), Signal()
        was_adr, was_sel, was_dat = Signal.like(bus.adr), Signal.like(bus.sel), Signal.like(bus.dat_w)
        m.d.sync += [was_held.eq(held), was_answer.eq(answer), was_we.eq(bus.we),
                     was_adr.eq(bus.adr), was_sel.eq(bus.sel), was_dat.eq(bus.dat_w)]
        waiting = Signal(range(self.max_wait + 2))
        with m.If(held & ~answer):
            with m.If(waiting <= self.max_wait):
                m.d.sync += waiting.eq(waiting + 1)
        with m.Else():
            m.d.sync += waiting.eq(0)

        # The master (assumed). It starts with the bus idle; STB only within CYC; a request
        # not yet answered is held unchanged, or (aborts) abandoned.
        m.d.comb += Assume(~bus.stb | bus.cyc)
        with m.If(~settled):
            m.d.comb += Assume(~bus.cyc)
        with m.Elif(was_held & ~was_answer):
            stable = ((bus.we == was_we) & (bus.adr == was_adr) & (bus.sel == was_sel)
                      & (~bus.we | (bus.dat_w == was_dat)))
            if self.aborts:
                m.d.comb += Assume(~bus.stb | stable)
            else:
                m.d.comb += Assume(held & stable)

        # The slave (asserted).
        m.d.comb += Assert(~(bus.ack & bus.err), "ACK and ERR together")
        with m.If(answer):
            m.d.comb += Assert(settled & was_held, "an answer without CYC & STB the cycle before")
            with m.If(was_answer):
                m.d.comb += Assert(held, "a second answer to one access")
        m.d.comb += Assert(waiting <= self.max_wait, "a held request not answered in time")
        return m
