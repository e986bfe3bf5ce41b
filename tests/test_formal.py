"""Formal proof of the capture unit's invariants with SymbiYosys: k-induction (unbounded),
with window and guard settings free over their whole range; each property with a mutation
that makes it fail."""

import os

import pytest
from amaranth import Cat, Elaboratable, Module, Mux, Signal
from amaranth.hdl import Assert, Assume
from amaranth.hdl._ast import AnyConst, AnySeq

from hdl.capture import Capture, Mode
from tests.formal import failed_asserts, line_of, proved, run_check


CHANNELS = 3
#: Width of the window and guard settings, bits: every value they can hold is checked. The
#: logic is the same at every width; 3 bits (0..7 cycles) is what the suite proves,
#: FORMAL_WINDOW_WIDTH=4 proves 0..15 (about a minute).
WINDOW_WIDTH = int(os.environ.get("FORMAL_WINDOW_WIDTH", 3))
#: The timestamps the narrowest the unit accepts (window + 2 bits: they wrap every 32 or 64
#: cycles, inside the proof).
WIDTHS = dict(timestamp_width=WINDOW_WIDTH + 2, window_width=WINDOW_WIDTH, pulse_width=3)
#: Induction depth k: every property, and every auxiliary invariant, follows from any k
#: consecutive cycles that keep them all. The unit forgets a measure within about two
#: measures' length (open up to a window, drain up to a guard time, a 6-cycle scan, three
#: cycles of result); found by search: for 3 bits 36 fails and 40 passes, for 4 bits 64.
DEPTH = {3: 40, 4: 64}[WINDOW_WIDTH]
#: The mutants fail at the first reachable violation; two measures take under 40 cycles.
MUTANT_DEPTH = 40


class CaptureSpec(Elaboratable):
    """The capture unit with every input free, and the properties it must keep.

    1. No measure opens without an acceptance (DTOA) or a trigger edge (TOA), and only when
       idle and enabled.
    2. A closed measure's valid mask is made of channels accepted while it was open (the
       opening one included), and a channel that is not valid reports 0.
    3. No reported difference exceeds the window: in TOA mode every arrival lies in
       [0, window] after the trigger; in DTOA mode every arrival lies within the window of
       the opening one, so differences are within twice the window.
    4. A measure opens more than ``guard`` cycles after the last close (or abandon): the
       rebounds of one burst never make a second measure. Exempt: the close of a lone
       train (a DTOA record with one valid channel), which runs no guard time.
    5. Exactly one of the capture unit's phase flags is set (its one-hot state machine).

    ``mutant`` feeds the unit something the properties do not allow for (see
    ``MUTANTS``); ``mutate(m, dut)`` adds statements (a deliberately false property).
    """

    def __init__(self, mutant=None, mutate=None):
        self.mutant, self.mutate = mutant, mutate

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = Capture(channels=CHANNELS, **WIDTHS)
        tw, ww = WIDTHS["timestamp_width"], WIDTHS["window_width"]

        # The inputs, free; the settings window and guard constant, of any value.
        window, guard = AnyConst(ww), AnyConst(ww)
        trigger, accept_now = AnySeq(1), AnySeq(CHANNELS)
        settings = dut.settings
        for port in (settings.enable, settings.mode, settings.clear):
            m.d.comb += port.eq(AnySeq(1))
        m.d.sync += dut.timestamp.eq(dut.timestamp + 1)
        for k, ch in enumerate(dut.rx):
            for port in (ch.arrival, ch.busy, ch.quiet, ch.ended, ch.pulses, ch.saturated):
                m.d.comb += port.eq(AnySeq(len(port)))
            m.d.comb += ch.accept.eq(accept_now[k])
            # The checker's contract (tests/test_us_checker.py): its arrival is steady from
            # the cycle after an acceptance to the next, and from one cycle to the next
            # while held.
            steady, after, arrival_prev = (Signal(name=f"steady{k}"), Signal(name=f"after{k}"),
                                           Signal(len(ch.arrival), name=f"arrival_prev{k}"))
            m.d.sync += [after.eq(ch.accept), steady.eq(after | ch.hold), arrival_prev.eq(ch.arrival)]
            with m.If(steady):
                m.d.comb += Assume(ch.arrival == arrival_prev)
        m.d.comb += [dut.trigger.eq(trigger), settings.window.eq(window), settings.guard.eq(guard)]
        self._mutation(m, dut, window, guard, trigger, accept_now)

        # The capture's front end registers acceptances, the trigger's rising edge and the
        # enable/clear controls (pipeline stages): it acts on those of the cycle before.
        accept = Signal(CHANNELS)
        m.d.sync += accept.eq(accept_now)
        trigger_prev, trigger_rise = Signal(), Signal()
        go = Signal(init=1)             # enable & ~clear, registered (the unit's ~abort)
        m.d.sync += [trigger_prev.eq(trigger), trigger_rise.eq(trigger & ~trigger_prev),
                     go.eq(settings.enable & ~settings.clear)]
        cause = go & ~dut.guarding & Mux(settings.mode == Mode.TOA, trigger_rise, accept.any())

        # Shadow state, one cycle behind.
        was_open, had_cause = Signal(), Signal()
        m.d.sync += [was_open.eq(dut.open), had_cause.eq(cause)]
        heard = Signal(CHANNELS)          # channels accepted since the measure opened
        with m.If(~dut.open):
            m.d.sync += heard.eq(accept)
        with m.Else():
            m.d.sync += heard.eq(heard | accept)
        # Cycles since the guard time last started: a close (guarding rises) or an abort
        # (enable low or clear, registered as the unit registers it).
        was_guarding, seen_close, since_close = Signal(), Signal(), Signal(8)
        m.d.sync += was_guarding.eq(dut.guarding)
        with m.If(~go | (dut.guarding & ~was_guarding)):
            m.d.sync += [seen_close.eq(1), since_close.eq(0)]
        with m.Elif(since_close != 255):
            m.d.sync += since_close.eq(since_close + 1)
        # The last close published a lone train (its record: DTOA, one valid channel).
        valid = dut.measure.valid
        lone = Signal()
        with m.If(~go | (dut.guarding & ~was_guarding)):
            m.d.sync += lone.eq(0)
        with m.Elif(dut.measure.done):
            m.d.sync += lone.eq((dut.measure.mode == Mode.DTOA) & ((valid & (valid - 1)) == 0))

        # 1. Opening.
        with m.If(dut.open & ~was_open):
            m.d.comb += Assert(had_cause, "a measure opened without an acceptance or trigger")
            # 4. Guard time.
            with m.If(seen_close & ~lone):
                m.d.comb += Assert(since_close > guard, "a measure opened within the guard time")

        measure = dut.measure
        with m.If(measure.done):
            # 2. Valid mask.
            m.d.comb += Assert((measure.valid & ~heard) == 0,
                               "a valid channel was not accepted while the measure was open")
            with m.If(measure.mode == Mode.DTOA):
                m.d.comb += Assert(measure.valid != 0, "a DTOA measure without its opener")
            for k in range(CHANNELS):
                with m.If(~measure.valid[k]):
                    m.d.comb += Assert((measure.delay[k] == 0) & (measure.pulses[k] == 0),
                                       "a missing channel reports a value")
                # 3. Differences bounded by the window.
                with m.Elif(measure.mode == Mode.TOA):
                    m.d.comb += Assert((measure.delay[k] >= 0) & (measure.delay[k] <= window),
                                       "a TOA arrival outside [0, window]")
                with m.Else():
                    twice = Cat(window, 0).as_unsigned() << 1
                    m.d.comb += Assert((measure.delay[k] <= twice) & (measure.delay[k] >= -twice),
                                       "a DTOA difference larger than twice the window")

        # 5. One-hot phases.
        m.d.comb += Assert(dut.phases_one_hot, "the phases are not one-hot")

        # Auxiliary invariants: true of every reachable state, and what makes the properties
        # k-inductive (an induction step starts from any state that keeps them all).
        book, front = dut.book, dut.front
        for k in range(CHANNELS):
            with m.If(book.registered[k]):
                low = Mux(front.toa, 0, -window)
                m.d.comb += Assert((book.offset[k] >= low) & (book.offset[k] <= window),
                                   "aux: a registered offset outside the window")
        with m.If(dut.open):
            m.d.comb += Assert((book.registered & ~heard) == 0, "aux: a registered channel not heard")

        if self.mutate is not None:
            self.mutate(m, dut)
        return m

    def _mutation(self, m, dut, window, guard, trigger, accept_now):
        phantom = AnySeq(1)
        if self.mutant is None:
            return
        if self.mutant == "phantom trigger":        # an edge the spec does not see
            m.d.comb += dut.trigger.eq(trigger | phantom)
        elif self.mutant == "phantom acceptance":   # on channel 1, while a measure is open
            m.d.comb += dut.rx[1].accept.eq(accept_now[1] | (phantom & dut.open))
        elif self.mutant == "wider window":
            m.d.comb += dut.settings.window.eq(Mux(window == (1 << WINDOW_WIDTH) - 1, window, window + 1))
        elif self.mutant == "shorter guard":
            m.d.comb += dut.settings.guard.eq(Mux(guard == 0, 0, guard - 1))
        else:
            raise ValueError(self.mutant)


def test_capture_invariants_are_proven(tmp_path):
    result = run_check(CaptureSpec(), tmp_path, mode="prove", depth=DEPTH)
    assert proved(result) and "successful proof by k-induction" in result.stdout, result.stdout[-3000:]


#: Each mutant, and the assertions (by message) one of which its counterexample must break:
#: the property, or the auxiliary invariant that guards it earlier in the same trace.
MUTANTS = {
    "phantom trigger": ["a measure opened without an acceptance or trigger"],
    "phantom acceptance": ["a valid channel was not accepted while the measure was open",
                           "aux: a registered channel not heard"],
    "wider window": ["a TOA arrival outside [0, window]", "a DTOA difference larger than twice the window",
                     "aux: a registered offset outside the window"],
    "shorter guard": ["a measure opened within the guard time"],
}


@pytest.mark.parametrize("mutant", MUTANTS)
def test_each_property_can_fail(tmp_path, mutant):
    """Properties 1-4 each fail on a unit fed what they rule out (property 5 is the unit's
    own flag: tests/test_fsm.py shows it failing on a machine with two successors)."""
    result = run_check(CaptureSpec(mutant), tmp_path, mode="bmc", depth=MUTANT_DEPTH)
    assert failed_asserts(result) & {line_of(__file__, text) for text in MUTANTS[mutant]}, \
        result.stdout[-3000:]


def test_an_opening_after_a_close_is_reached(tmp_path):
    """The guard property (4) is not vacuous: a measure opening after a close is reachable
    (claiming it never happens fails)."""
    def never_after_a_close(m, dut):
        seen = Signal()
        with m.If(dut.guarding):
            m.d.sync += seen.eq(1)
        with m.If(dut.open & seen):
            m.d.comb += Assert(dut.guarding, "deliberately false: no opening after a close")
    result = run_check(CaptureSpec(mutate=never_after_a_close), tmp_path, mode="bmc", depth=MUTANT_DEPTH)
    assert line_of(__file__, "deliberately false: no opening after a close") in failed_asserts(result), \
        result.stdout[-3000:]
