"""The RAM ring of measure records: its writer, the commit hold and the overflow count
(the torn-read argument is :class:`RecordRing`'s docstring)."""

from amaranth import Array, Cat, Const, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.arith import SplitIncrement
from hdl.capture import MeasureSignature


__all__ = ["RecordRing", "pack"]


def pack(parts):
    """A 32-bit word from ``(offset, width, value)`` parts, zeros elsewhere."""
    pieces, at = [], 0
    for offset, width, value in sorted(parts, key=lambda part: part[0]):
        if offset > at:
            pieces.append(Const(0, offset - at))
        value = value[:width]
        pieces.append(value)
        if len(value) < width:
            pieces.append(Const(0, width - len(value)))
        at = offset + width
    if at < 32:
        pieces.append(Const(0, 32 - at))
    return Cat(*pieces)


class RecordRing(wiring.Component):
    """The RAM ring of measure records: the writer, the commit hold and the overflow count.

    When ``measure.done`` is strobed the record waits (``deferred``) while ``hold``, then
    is written to slot ``wseq % depth`` over ``record.words + 2`` cycles, the sequence word
    last, straight from the measure's registers (no copy: the capture unit keeps them
    until ``measure.ready``, which is low from ``done`` until the record is in RAM).
    ``seq`` changes when the whole record is in RAM (``complete`` strobes in the cycle its
    sequence word is written). A record that overwrites one not yet acknowledged
    (``wseq - ACK >= depth``) carries its ``OVERFLOW`` flag, is counted in ``overflows``
    (saturating) and strobed on ``lost``, a cycle later.

    The ring does not compare sequence numbers: it counts ``behind = min(wseq - ACK,
    depth + 1)``, one more at each record it starts, and set to the bus's ``commit_behind``
    at each ``commit`` (the bus computes it from its own compare of the committed value).
    ``fill = min(seq - ACK, depth)`` (``STATUS.FILL``) follows from it.

    Why a torn record is never taken for a good one. The reader reads a record's words,
    then writes its sequence number ``v`` to ``ACK``; the bus answers that commit with
    ``err`` if ``v`` is before ``wseq - (depth - 1)``, i.e. if the writer has started on
    ``v``'s slot since ``v`` was written, and with ``ack`` otherwise. The bus keeps ``hold``
    high while a commit is in its pipeline and for two cycles after (at most four cycles),
    and the writer starts no record while it is high. So no record starts between the
    commit's compare and its answer: an ``ack`` means that no word of ``v``'s slot was
    written after the reader's reads, which all came before the commit. And the writer's
    overwrite decision, registered, uses a ``behind`` that no commit changes meanwhile (a
    commit sets it a cycle after its answer, within the hold): a record that takes the
    slot of one not acknowledged is counted, and a commit of that record is answered
    ``err``. Every measure is therefore
    either read intact or counted in ``overflows`` (``tests/test_regfile.py`` sweeps a
    record's arrival across a commit, cycle by cycle; ``tests/test_formal_ring.py`` proves
    it).

    Parameters
    ----------
    regmap : RegisterMap

    Members
    -------
    measure : In(MeasureSignature)
    commit : In(1)
        An ``ACK`` commit was answered in the last cycle (ACK has its value).
    commit_behind : In(range(depth + 2))
        ``min(wseq - value, depth + 1)`` of that commit.
    hold : In(1)
        An ``ACK`` commit is in the bus pipeline or in the two cycles after it.
    read_addr : In(range(depth * stride)), read_data : Out(32)
        The bus's read port (a cycle of latency).
    seq, wseq : Out(32)
        Newest complete record; newest record whose writing has started.
    overflows : Out(32)
    fill : Out(range(depth + 1))
        ``min(seq - ACK, depth)``, a cycle late.
    complete, lost : Out(1)

    Attributes
    ----------
    ram : Memory
    deferred, busy : Signal
        A record waits to start; a record is being written.
    behind : Signal
        ``min(wseq - ACK, depth + 1)``.
    wseq_step, overflows_step : SplitIncrement
        The counters' increments. (These are what ``tests/test_formal_ring.py`` states
        its invariants on.)
    """

    def __init__(self, regmap):
        self.regmap = regmap
        ring_words = regmap.ring_depth * regmap.record.stride
        super().__init__({
            "measure":   In(MeasureSignature.of(regmap.params)),
            "commit":    In(1),
            "commit_behind": In(range(regmap.ring_depth + 2)),
            "hold":      In(1),
            "read_addr": In(range(ring_words)),
            "read_data": Out(32),
            "seq":       Out(32),
            "wseq":      Out(32),
            "overflows": Out(32),
            "fill":      Out(range(regmap.ring_depth + 1)),
            "complete":  Out(1),
            "lost":      Out(1),
        })
        # The RAM and the writer's state (attributes, for the formal check's invariants).
        self.ram = Memory(shape=32, depth=ring_words, init=[])
        self.deferred = Signal()
        self.busy = Signal()        # a record is being written
        self.behind = Signal(range(regmap.ring_depth + 2))
        self.wseq_step = SplitIncrement(self.wseq)
        self.overflows_step = SplitIncrement(self.overflows)

    def words(self, overflow):
        """The record's words from the measure's registers and ``wseq`` (its head), by index."""
        layout, meas, p = self.regmap.record, self.measure, self.regmap.params
        flags = {
            "VALID": meas.valid, "FIRST": meas.first, "TIMEOUT": meas.timeout,
            "REJECTED": meas.rejected, "INCOMPLETE": meas.incomplete,
            "SATURATED": meas.saturated, "MODE": meas.mode, "OVERFLOW": overflow,
        }
        words = [Const(0, 32)] * layout.head
        words[layout.SEQ] = self.wseq
        words[layout.FLAGS] = pack([(offset, width, flags[name])
                                    for name, (offset, width, _) in layout.FLAG_FIELDS.items()])
        words[layout.T_FIRST] = meas.t_first
        for k in range(p.channels):
            words[layout.DELAY0 + k] = meas.delay[k].as_signed()
        for w in range((p.channels + 3) // 4):
            counts = [meas.pulses[k] for k in range(4 * w, min(4 * w + 4, p.channels))]
            words[layout.pulses0 + w] = Cat(*(c[:8] for c in counts))
        return words

    def elaborate(self, platform):
        m = Module()
        rm = self.regmap
        layout = rm.record
        depth = rm.ring_depth
        seq, wseq = self.seq, self.wseq

        m.submodules.ram = ring = self.ram
        wr = ring.write_port()
        rd = ring.read_port()
        m.d.comb += [rd.addr.eq(self.read_addr), self.read_data.eq(rd.data)]

        busy, deferred = self.busy, self.deferred
        m.d.comb += self.measure.ready.eq(~busy & ~deferred)
        overflow = Signal()         # the record being written overwrote an unread one
        index = Signal(range(layout.words))
        slot = Signal(range(depth))
        words = [Signal(32, name=f"word_{name.lower()}") for name in layout.word_names()[:layout.head]]
        m.d.comb += [word.eq(value) for word, value in zip(words, self.words(overflow))]   # (delays sign-extended)
        data = Array(words)[index[:max(1, (layout.head - 1).bit_length())]]
        # The writer: two first cycles (`prime`) in which the edges' read port gets the
        # address of the last edge word (it answers two cycles later), then a word a cycle
        # from the last (`emit`: index counts down; the edges' address two cycles ahead of
        # it). `busy` lasts until the sequence word is in RAM.
        prime, emit, last = Signal(2), Signal(), Signal()      # last: index == 0, a flip-flop
        if layout.edge_pulses:
            data = Mux(index >= layout.edges0, self.measure.edge_data, data)
            with m.If(prime.any() | emit):
                m.d.sync += self.measure.edge_addr.eq(self.measure.edge_addr - 1)
        m.d.sync += prime.eq(prime << 1)
        with m.If(prime[1]):
            m.d.sync += emit.eq(1)
        with m.If(emit):
            with m.If(last):
                m.d.sync += emit.eq(0)
            with m.Else():
                m.d.sync += [index.eq(index - 1), last.eq(index == 1)]
        m.d.comb += [
            wr.addr.eq(slot * layout.stride + index),
            wr.data.eq(data),
            wr.en.eq(emit),
        ]
        complete = self.complete    # the sequence word of a record is written this cycle
        with m.If(emit & last):
            m.d.comb += complete.eq(1)
            m.d.sync += [busy.eq(0), seq.eq(wseq)]

        # Records started and not acknowledged, saturating above the depth; FILL is the
        # same count without the record being written.
        behind = self.behind
        with m.If(self.commit):
            m.d.sync += behind.eq(self.commit_behind)
        unread = Signal(range(depth + 2))
        m.d.comb += unread.eq(behind - busy)
        m.d.sync += self.fill.eq(Mux(unread >= depth, depth, unread))       # (a cycle late)
        # A record about to be written overwrites one not yet acknowledged, registered:
        # `behind` is steady for a cycle before any record starts (a record takes more
        # cycles to write; for a commit, see `hold`).
        assert layout.words >= 4
        overwrite = Signal()
        m.d.sync += overwrite.eq(behind >= depth)
        # An ACK commit compares its value with wseq while it goes through the bus pipeline,
        # and its result must agree with the `overwrite` decision of the next record: no
        # record starts while `hold` (a commit is in the pipeline or in the two cycles after
        # it). The measure waits meanwhile (`deferred`) and its record starts after.
        lost = Signal()        # a record overwritten unread starts this cycle
        with m.If(self.measure.done):
            m.d.sync += deferred.eq(1)
        with m.Elif(deferred & ~busy & ~self.hold):
            m.d.comb += lost.eq(overwrite)
            m.d.sync += [deferred.eq(0), overflow.eq(overwrite),
                         slot.eq(self.wseq_step.next[:max(1, (depth - 1).bit_length())]),
                         busy.eq(1), prime.eq(1), index.eq(layout.words - 1), last.eq(layout.words == 1),
                         behind.eq(Mux(behind == depth + 1, depth + 1, behind + 1))]
            if layout.edge_pulses:
                m.d.sync += self.measure.edge_addr.eq(layout.words - 1 - layout.edges0)
            self.wseq_step.step(m)
        # The count of losses, saturating. Losses come a record apart at least, so whether
        # the count is full is known from the last cycle's compares (registered, for timing).
        lost_q = self.lost
        was_full = Signal()
        m.d.sync += [lost_q.eq(lost), was_full.eq(self.overflows == 0xFFFF_FFFF)]
        with m.If(lost_q & ~was_full):
            self.overflows_step.step(m)

        return m
