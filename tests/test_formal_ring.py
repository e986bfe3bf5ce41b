"""Formal proof (k-induction) of the ring's consistency on the register file: a record
read after SEQ showed it and committed with an ACK answered ACK is the record published
with that sequence number, whole; every measure is published or counted in OVERFLOWS, and
every published record is committed or counted. Each property with a mutation that fails."""

import pytest
from amaranth import Cat, Elaboratable, Module, Mux, Signal
from amaranth.hdl import Assert, Assume
from amaranth.hdl._ast import AnyConst

from hdl.params import ReceiveParams
from soc.regfile import RegisterFile
from soc.ring import RecordRing
from soc.regmap import RegisterMap
from soc.wishbone_properties import ClassicSlaveProperties
from tests.formal import failed_asserts, free_register_file_inputs, line_of, proved, run_check


#: Two channels, a ring of two records and no edge words: the smallest map; its logic is
#: the same for any (the writer primes and counts down the same way; edge words only come
#: from another multiplexer input, the edge store's read port, as free as every measure
#: field here).
REGMAP = RegisterMap(ReceiveParams(clk_freq=1e6, channels=2, max_window_s=0.01, edge_pulses=0), ring_depth=2)
LAYOUT = REGMAP.record
#: Induction depth: a record is written in 9 cycles (2 priming, 7 words) after at most 4
#: of commit hold.
DEPTH = 16
#: Every mutant's counterexample is shorter.
MUTANT_DEPTH = 36

WHOLE = "a committed record is not record v whole: another sequence word, or torn"
GONE = "the commit of an overwritten record answered ACK"
REPLACED = "a measure not dropped is not the next record published"
UNCOUNTED = "a record overwritten before its commit was not counted"
COUNT = "OVERFLOWS does not count the losses"


def modular_before(a, b):
    """a <= b modulo 2**32 (b - a is less than half the range)."""
    return ~(b - a)[31]


class RingSpec(Elaboratable):
    """The register file with a free master (within the classic rules, aborts allowed) and
    free measures, each of whose T_FIRST and DELAY0 carry the same tag (so that a record
    made of two measures' words shows).

    Reading, for a sequence number ``v`` of any value, published (written since reset):
    once a read of ``SEQ`` has answered a value at or after ``v``, the words of ``v``'s slot
    then read are kept; a commit of ``v`` (a write of ``v`` to ``ACK``) answered ACK finds
    ``v`` still in its slot, and the words kept are one measure's with ``v`` as their
    sequence word.

    Accounting, for a measure of any tag ``T`` (made once, and presented as the capture
    unit presents it, when the ring is ready): it is the next record to be published;
    when that record's slot
    is taken by a new one, it was committed (``ACK`` at or after it) or ``lost`` strobes;
    and ``OVERFLOWS`` counts every ``lost`` strobe, saturating.

    ``mutant`` names a faulty register file (``mutant_register_file``); ``only`` keeps one
    property (by message) and drops the rest, for the mutation runs.
    """

    def __init__(self, mutant=None, only=None):
        self.mutant, self.only = mutant, only

    def elaborate(self, platform):
        m = Module()
        dut = RegisterFile(REGMAP) if self.mutant is None else mutant_register_file(self.mutant)
        m.submodules.dut = dut
        bus, ring = dut.bus, dut.ring
        m.submodules.props = props = ClassicSlaveProperties(bus, max_wait=7)
        free_register_file_inputs(m, dut, bus)
        measure = dut.measure
        tag_width = len(measure.delay[0])
        with m.If(measure.done):
            m.d.comb += Assume(measure.t_first[:tag_width] == measure.delay[0].as_unsigned())

        def tag(word):
            return word[:tag_width]

        def check(condition, message):
            if self.only in (None, message):
                m.d.comb += Assert(condition, message, src_loc_at=1)   # (at the caller's line)

        # The RAM, through read ports of the spec's own, by (slot, word).
        def ram_word(slot, word):
            port = ring.ram.read_port(domain="comb")
            m.d.comb += port.addr.eq(slot * LAYOUT.stride + word)
            return port.data

        def slot_of(seq):
            return seq[:(REGMAP.ring_depth - 1).bit_length()]

        # The access being answered: what the master held in its last cycle of holding it.
        req_adr, req_we, req_dat = Signal.like(bus.adr), Signal(), Signal(32)
        with m.If(props.held):
            m.d.sync += [req_adr.eq(bus.adr), req_we.eq(bus.we), req_dat.eq(bus.dat_w)]
        read_ack = bus.ack & ~req_we

        # --- Reading record v -------------------------------------------------------------
        v = AnyConst(32)
        slot = slot_of(v)
        # Published: its record was written since reset. (Right after reset SEQ and ACK are
        # 0 and the slots hold zeros: a commit of 0 or of -1 is then answered ACK though no
        # such record was made; the firmware's sequence word check refuses it.)
        born = Signal()
        with m.If(ring.complete & (ring.wseq == v)):
            m.d.sync += born.eq(1)
        # Sequence numbers are compared modulo 2**32: a number names one record for the
        # 2**31 records after it, and the proof considers the measures up to then.
        age = (ring.wseq - v)[:32]
        with m.If(born):
            m.d.comb += Assume(~age[31])
        # Likewise the records not acknowledged: fewer than 2**31 (the ring counts them
        # saturating above its depth, where a modular compare would wrap after 2**32).
        m.d.comb += Assume(~(ring.wseq - dut.acked)[31])
        gone = age >= REGMAP.ring_depth       # v's slot has been taken by a newer record
        ready = Signal()                      # SEQ was read at or after v, published
        with m.If(born & read_ack & (req_adr == REGMAP.address("SEQ") // 4) & modular_before(v, bus.dat_r)):
            m.d.sync += ready.eq(1)
        kept = {w: (Signal(32, name=f"kept_{w}"), Signal(name=f"got_{w}"))
                for w in (LAYOUT.SEQ, LAYOUT.T_FIRST, LAYOUT.DELAY0)}
        for w, (value, got) in kept.items():
            with m.If(ready & read_ack & (req_adr == REGMAP.RING_BASE // 4 + slot * LAYOUT.stride + w)):
                m.d.sync += [value.eq(bus.dat_r), got.eq(1)]

        commit_acked = bus.ack & req_we & (req_adr == REGMAP.address("ACK") // 4) & (req_dat == v)
        with m.If(commit_acked & ready):
            check(~gone, GONE)
            (seq_word, got_seq), (t_first, got_t), (delay0, got_d) = kept.values()
            check((~got_seq | (seq_word == v)) & (~(got_t & got_d) | (tag(t_first) == tag(delay0))), WHOLE)

        # --- Accounting for measure T -----------------------------------------------------
        target = AnyConst(tag_width)
        arrives = measure.done & (tag(measure.t_first) == target)
        arrived, waiting, published = Signal(), Signal(), Signal()
        m.d.comb += Assume(~(arrives & arrived))            # one measure has the tag
        just_arrived, s = Signal(), Signal(32)
        m.d.sync += just_arrived.eq(arrives)
        with m.If(arrives):
            m.d.sync += arrived.eq(1)
        with m.If(just_arrived):                            # (never dropped: done comes when ready)
            m.d.sync += waiting.eq(1)
        with m.If(waiting & ring.complete):
            check(tag(ram_word(slot_of(ring.wseq), LAYOUT.T_FIRST)) == target, REPLACED)
            m.d.sync += [waiting.eq(0), published.eq(1), s.eq(ring.wseq)]
        # The slot of record s is taken when record s + depth starts (wseq becomes it, and
        # lost strobes in the same cycle if s was not committed).
        was_wseq, was_acked = Signal(32), Signal(32)
        m.d.sync += [was_wseq.eq(ring.wseq), was_acked.eq(dut.acked)]
        with m.If(published & (ring.wseq != was_wseq) & (ring.wseq == (s + REGMAP.ring_depth)[:32])):
            check(ring.lost | modular_before(s, was_acked), UNCOUNTED)
            m.d.sync += published.eq(0)
        was_lost, was_overflows = Signal(), Signal(32)
        m.d.sync += [was_lost.eq(ring.lost), was_overflows.eq(ring.overflows)]
        saturated = was_overflows == 0xFFFF_FFFF
        check(ring.overflows == (was_overflows + (was_lost & ~saturated))[:32], COUNT)

        if self.only is not None:
            return m
        # --- Auxiliary invariants: true of every reachable state, and what makes the above
        # k-inductive.
        m.d.comb += Assert(~ready | born, "aux: SEQ read at v before v was published")
        m.d.comb += Assert(~Cat(got for _, got in kept.values()).any() | ready, "aux: a word kept before SEQ")
        with m.If(born):
            m.d.comb += Assert(modular_before(v, ring.seq), "aux: SEQ went back")
        with m.If(born & ~gone):
            m.d.comb += Assert(ram_word(slot, LAYOUT.SEQ) == v, "aux: an intact slot's sequence word")
            m.d.comb += Assert(tag(ram_word(slot, LAYOUT.T_FIRST)) == tag(ram_word(slot, LAYOUT.DELAY0)),
                               "aux: an intact slot is torn")
            for w, (value, got) in kept.items():
                with m.If(ready & got):
                    m.d.comb += Assert(value == ram_word(slot, w), "aux: a kept word is not the slot's")
        m.d.comb += Assert(ring.wseq == (ring.seq + ring.busy)[:32], "aux: wseq is not SEQ or the record being written")
        unacked = (ring.wseq - dut.acked)[:32]
        with m.If(~ring.commit):           # (it follows a commit a cycle late)
            m.d.comb += Assert(ring.behind == Mux(unacked > REGMAP.ring_depth, REGMAP.ring_depth + 1, unacked),
                               "aux: the ring's count of records not acknowledged")
        with m.Else():
            m.d.comb += Assert(ring.commit_behind == Mux(unacked > REGMAP.ring_depth, REGMAP.ring_depth + 1,
                                                         unacked), "aux: a commit's count")
        m.d.comb += Assert(ring.wseq_step.consistent, "aux: wseq's carry flip-flop")
        m.d.comb += Assert(ring.overflows_step.consistent, "aux: OVERFLOWS' carry flip-flop")
        with m.If(ring.deferred | ring.busy):
            m.d.comb += Assert(tag(measure.t_first) == tag(measure.delay[0].as_unsigned()),
                               "aux: the record being written is torn")
        with m.If(waiting):
            m.d.comb += Assert((ring.deferred | ring.busy) & (tag(measure.t_first) == target),
                               "aux: the measure waiting is not the one being written")
        return m


class RewiredRing(RecordRing):
    """A ring writer built with one of its ports replaced by a signal of the mutant's: the
    port is then left as the rest of the design drives it, or undriven (0)."""

    port = None

    def elaborate(self, platform):
        real = getattr(self, self.port)
        setattr(self, self.port, Signal.like(real))
        try:
            m = super().elaborate(platform)
            self.rewire(m, getattr(self, self.port), real)
        finally:
            setattr(self, self.port, real)
        return m

    def rewire(self, m, replacement, real):
        pass


class IgnoresCommits(RewiredRing):
    """Starts records while an ACK commit is in the bus pipeline (its hold reads 0)."""
    port = "hold"


class SilentDrops(RewiredRing):
    """Counts its losses but never strobes ``lost``."""
    port = "lost"


class AlwaysReady(RecordRing):
    """Tells the producer it is ready while it is still writing a record from its registers."""

    def elaborate(self, platform):
        m = super().elaborate(platform)
        m.d.comb += self.measure.ready.eq(1)
        return m


class BelievesAllCommitted(RewiredRing):
    """Takes every commit as one of the newest record: overwrites go uncounted."""
    port = "commit_behind"


class ReadsTheOtherSlot(RewiredRing):
    """Decodes the bus's ring address into the wrong record slot."""
    port = "read_addr"

    def rewire(self, m, replacement, real):
        m.d.comb += replacement.eq(real ^ LAYOUT.stride)


def mutant_register_file(mutant):
    if mutant == "deeper compare":      # the commit compare believes in a ring of 4 records
        dut = RegisterFile(RegisterMap(REGMAP.params, ring_depth=4))
        dut.ring._MustUse__silence = True      # (replaced: never elaborated, by design)
        dut.ring = RecordRing(REGMAP)
        return dut
    dut = RegisterFile(REGMAP)
    dut.ring._MustUse__silence = True
    dut.ring = {"ignores commits": IgnoresCommits, "silent drops": SilentDrops, "always ready": AlwaysReady,
                "believes all committed": BelievesAllCommitted,
                "reads the other slot": ReadsTheOtherSlot}[mutant](REGMAP)
    return dut


def test_the_ring_is_consistent(tmp_path):
    result = run_check(RingSpec(), tmp_path, mode="prove", depth=DEPTH)
    assert proved(result) and "successful proof by k-induction" in result.stdout, result.stdout[-3000:]


@pytest.mark.parametrize("mutant, name", [
    ("deeper compare", "GONE"), ("reads the other slot", "WHOLE"),
    ("ignores commits", "GONE"),
    ("always ready", "REPLACED"), ("silent drops", "COUNT"),
    ("believes all committed", "UNCOUNTED"),
])
def test_each_ring_property_can_fail(tmp_path, mutant, name):
    """Each property, checked alone, fails on a register file built wrong."""
    result = run_check(RingSpec(mutant, only=globals()[name]), tmp_path, mode="bmc", depth=MUTANT_DEPTH)
    assert line_of(__file__, f", {name})") in failed_asserts(result), result.stdout[-3000:]
