"""Formal proof (k-induction) that the register file keeps the Wishbone B4 classic slave's
rules with a master that may abort (soc.wishbone_properties), and that an access has an
effect only with its answer; each property with a mutation that makes it fail."""

import pytest
from amaranth import Cat, Elaboratable, Module, Mux, Signal
from amaranth.hdl import Assert

import soc.wishbone_properties
from hdl.params import ReceiveParams
from hdl.settings import SETTINGS, setting
from soc.regfile import RegisterFile
from soc.regmap import RegisterMap
from soc.wishbone import WishboneSignature
from soc.wishbone_properties import ClassicSlaveProperties
from tests.formal import failed_asserts, free_register_file_inputs, line_of, proved, run_check


#: The smallest map (2 channels, a ring of 2 records); the bus logic is the same for every map.
REGMAP = RegisterMap(ReceiveParams(clk_freq=1e6, channels=2, max_window_s=0.01), ring_depth=2)
#: A request is taken on its first cycle and answered on the fifth; an aborted access
#: still holds the pipeline for its five cycles, so a request made two cycles after an
#: aborted one (the earliest: the abort is a cycle without STB) waits 3 + 4 cycles.
MAX_WAIT = 7
#: k of the induction: the pipeline's state is a function of the last five cycles' inputs,
#: and the spec's own state (the wait count) of the last MAX_WAIT + 1.
DEPTH = 10

EFFECT = "a register changed without an answer"
STROBE = "a strobe without an answer"
TIMING = "an answer not on the cycle the timing rule gives"


class BusSpec(Elaboratable):
    """The register file with every input free, under :class:`ClassicSlaveProperties` and the
    effect rule: a setting, or ``ACK``, changes only in the cycle its access is answered, and
    the ``CLEAR`` strobe is high only then.

    ``mutant`` puts a faulty bridge between the checked bus and the register file.
    """

    def __init__(self, mutant=None, max_wait=MAX_WAIT, timing=False):
        self.mutant, self.max_wait, self.timing = mutant, max_wait, timing

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = RegisterFile(REGMAP)
        outer = WishboneSignature(REGMAP.addr_width).flip().create(path=("outer",))
        m.submodules.props = props = ClassicSlaveProperties(outer, max_wait=self.max_wait)
        free_register_file_inputs(m, dut, outer)
        self._bridge(m, outer, dut.bus)

        watched = Cat(*(setting(dut.settings, s.name) for s in SETTINGS if s.name != "clear"),
                      dut.acked)
        before = Signal.like(watched)
        m.d.sync += before.eq(watched)
        with m.If(props.settled & (watched != before)):
            m.d.comb += Assert(props.answer, EFFECT)
        with m.If(setting(dut.settings, "clear")):
            m.d.comb += Assert(props.answer, STROBE)

        if not self.timing:
            return m
        # The timing rule of docs/regmap.md, exactly (soc/export.py writes it): an access is
        # taken in the first cycle in which CYC & STB are high and no access was taken in
        # the four cycles before (an abandoned one too: it holds its five cycles); it is
        # answered, ACK or ERR, on the fourth cycle after the one in which it was taken if
        # CYC & STB stay high in the three cycles after that one (what they are in the
        # answer's own cycle does not matter), and never otherwise.
        held = outer.cyc & outer.stb
        age = Signal(range(6), init=5)       # cycles since an access was taken; 5: five or more
        taken = Signal()
        live = Signal(4)                     # taken 1, 2, 3, 4 cycles ago, and held since
        m.d.comb += taken.eq(held & (age == 5))
        m.d.sync += [age.eq(Mux(taken, 1, Mux(age == 5, 5, age + 1))),
                     live.eq(Cat(taken, live[0] & held, live[1] & held, live[2] & held))]
        with m.If(props.settled):
            m.d.comb += Assert((outer.ack | outer.err) == live[3], TIMING)
        return m

    def _bridge(self, m, outer, inner):
        m.d.comb += [inner.adr.eq(outer.adr), inner.dat_w.eq(outer.dat_w), inner.sel.eq(outer.sel),
                     inner.we.eq(outer.we), inner.cyc.eq(outer.cyc), inner.stb.eq(outer.stb),
                     outer.dat_r.eq(inner.dat_r), outer.ack.eq(inner.ack), outer.err.eq(inner.err)]
        if self.mutant is None:
            return
        held = outer.cyc & outer.stb
        latched, ack_q, was_held = Signal(), Signal(), Signal()
        m.d.sync += [ack_q.eq(inner.ack), was_held.eq(held)]
        with m.If(inner.ack | inner.err):
            m.d.sync += latched.eq(0)
        with m.Elif(held):
            m.d.sync += latched.eq(1)
        if self.mutant == "ignores aborts":        # the request is kept until its answer
            m.d.comb += [inner.cyc.eq(held | latched), inner.stb.eq(held | latched)]
        elif self.mutant == "hides a late answer":  # ... and the answer of a dropped one hidden
            m.d.comb += [inner.cyc.eq(held | latched), inner.stb.eq(held | latched),
                         outer.ack.eq(inner.ack & was_held), outer.err.eq(inner.err & was_held)]
        elif self.mutant == "answers twice":        # an ACK stretched after the master has let go
            m.d.comb += outer.ack.eq(inner.ack | (ack_q & ~held & was_held))
        elif self.mutant == "ack with err":
            m.d.comb += outer.err.eq(inner.err | (inner.ack & inner.we))
        elif self.mutant == "answers a cycle late":  # one more stage: still within MAX_WAIT
            err_q = Signal()
            m.d.sync += err_q.eq(inner.err)
            m.d.comb += [outer.ack.eq(ack_q & was_held), outer.err.eq(err_q & was_held)]
        else:
            raise ValueError(self.mutant)


def test_the_register_file_keeps_the_bus_rules(tmp_path):
    result = run_check(BusSpec(), tmp_path, mode="prove", depth=DEPTH)
    assert proved(result) and "successful proof by k-induction" in result.stdout, result.stdout[-3000:]


RULES = soc.wishbone_properties.__file__


@pytest.mark.parametrize("mutant, where, texts", [
    ("ignores aborts", RULES, ["an answer without CYC & STB the cycle before"]),
    # An aborted write that takes effect: to a setting or ACK, or to CTRL.CLEAR.
    ("hides a late answer", __file__, ["props.answer, EFFECT", "props.answer, STROBE"]),
    ("answers twice", RULES, ["a second answer to one access"]),
    ("ack with err", RULES, ["ACK and ERR together"]),
    (None, RULES, ["a held request not answered in time"]),    # the bound is tight: one less fails
])
def test_each_bus_property_can_fail(tmp_path, mutant, where, texts):
    spec = BusSpec(mutant) if mutant else BusSpec(max_wait=MAX_WAIT - 1)
    result = run_check(spec, tmp_path, mode="bmc", depth=DEPTH + 2)
    assert failed_asserts(result) & {line_of(where, text) for text in texts}, result.stdout[-3000:]


#: Cycles from reset the timing rule is checked over: every way of abandoning an access
#: (after one, two or three cycles) followed by the next access at each distance, twice over.
TIMING_DEPTH = 20


@pytest.mark.parametrize("mutant", [None, "answers a cycle late", "ignores aborts"])
def test_the_timing_rule_of_the_documentation_holds_and_can_fail(tmp_path, mutant):
    """docs/regmap.md's timing and abandonment rules (issue 34 items 27, 28), exactly, as a
    bounded check from reset (the proof above bounds the wait; this states the cycle):
    an access is answered on the fourth cycle after it is taken, and one taken within the
    five cycles of an abandoned one waits for them. A mutant one cycle late, or one that
    answers an abandoned access, breaks it."""
    result = run_check(BusSpec(mutant, timing=True), tmp_path, mode="bmc", depth=TIMING_DEPTH)
    if mutant is None:
        assert proved(result), result.stdout[-3000:]
    else:
        assert line_of(__file__, "TIMING") in failed_asserts(result), result.stdout[-3000:]
