"""The register file: Wishbone slave, control and setting registers, and the RAM ring of measures."""

from amaranth import Cat, Const, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.capture import MeasureSignature
from .regmap import Access, RegisterMap
from .wishbone import WishboneSignature


__all__ = ["RegisterFile"]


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


class RegisterFile(wiring.Component):
    """Registers and measure ring of the peripheral, behind a Wishbone B4 classic slave.

    Bus timing: every access ends on the cycle after the one in which ``cyc & stb`` is first
    seen, with ``ack`` (or ``err``) high for exactly one cycle and ``dat_r`` valid with it; a
    master can start the next access on the cycle after ``ack``, so back-to-back accesses
    take two cycles each. ``err`` ends an access to an unmapped address (``dat_r`` reads 0),
    a write to a read-only register or to the ring, a write with ``sel`` other than
    ``0b1111``, a write of a value a setting cannot hold (the register keeps its value and
    ``STATUS.WRITE_ERROR`` is set), and an ``ACK`` commit of a record that is gone.

    Ring: when ``measure.done`` is strobed the record is latched and written to its slot
    over ``record.words`` cycles, the sequence word last; ``SEQ`` changes when the whole
    record is in RAM. A measure that arrives while the previous one is still being written
    is dropped and counted, as is a record that overwrites one not yet acknowledged.
    A reader reads the record, then writes its sequence number to ``ACK``: the write ends
    with ``ack`` if the record was still in the ring (so the words read before it are
    intact) and with ``err`` if it has been overwritten since — it is then already counted
    in ``OVERFLOWS``, so every measure is either read or counted.

    Parameters
    ----------
    regmap : RegisterMap

    Members
    -------
    bus : In(WishboneSignature)
    measure : In(MeasureSignature)
        From the capture unit.
    timestamp : In(timestamp_width)
    open, guarding : In(1)
        Capture status.
    enable, mode, clear, pulses_required, period_min, period_max, min_high, window, guard : Out
        Control and settings for the receive path.
    irq : Out(1)
        ``CTRL.IRQ_ENABLE & STATUS.IRQ_PENDING``.
    """

    def __init__(self, regmap=RegisterMap()):
        if not isinstance(regmap, RegisterMap):
            raise TypeError(f"regmap must be a RegisterMap, not {regmap!r}")
        self.regmap = regmap
        p = regmap.params
        super().__init__({
            "bus":             In(WishboneSignature(regmap.addr_width)),
            "measure":         In(MeasureSignature(channels=p.channels, timestamp_width=p.timestamp_width,
                                                   delay_width=p.delay_width, pulse_width=p.pulse_width)),
            "timestamp":       In(p.timestamp_width),
            "open":            In(1),
            "guarding":        In(1),
            "enable":          Out(1),
            "mode":            Out(1),
            "clear":           Out(1),
            "pulses_required": Out(p.pulse_width),
            "period_min":      Out(p.period_width),
            "period_max":      Out(p.period_width),
            "min_high":        Out(p.period_width),
            "window":          Out(p.window_width),
            "guard":           Out(p.window_width),
            "irq":             Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        rm = self.regmap
        p = rm.params
        layout = rm.record
        depth = rm.ring_depth
        bus = self.bus

        # --- Storage of RW and RW1C fields, strobes of W fields ----------------------------
        store = {}
        for reg in rm.registers:
            for f in reg.fields:
                if f.access in (Access.RW, Access.RW1C):
                    store[reg.name, f.name] = Signal(f.width, init=f.reset, name=f"{reg.name}_{f.name}".lower())
                elif f.access is Access.W:
                    store[reg.name, f.name] = Signal(f.width, name=f"{reg.name}_{f.name}".lower())

        seq = Signal(32)        # newest complete record
        wseq = Signal(32)       # newest record whose writing has started
        acked = store["ACK", "SEQ"]
        overflows = Signal(32)
        fill = Signal(16)
        unread = Signal(32)
        m.d.comb += [unread.eq(seq - acked),
                     fill.eq(Mux(unread >= depth, depth, unread))]

        live = {
            ("STATUS", "FILL"): fill,
            ("STATUS", "OPEN"): self.open,
            ("STATUS", "GUARDING"): self.guarding,
            ("OVERFLOWS", "COUNT"): overflows,
            ("SEQ", "SEQ"): seq,
            ("TIMESTAMP", "CYC"): self.timestamp[:32],
        }

        m.d.comb += [
            self.enable.eq(store["CTRL", "ENABLE"]),
            self.mode.eq(store["CTRL", "MODE"]),
            self.clear.eq(store["CTRL", "CLEAR"]),
            self.pulses_required.eq(store["PULSES_REQUIRED", "COUNT"]),
            self.period_min.eq(store["PERIOD_MIN", "CYC"]),
            self.period_max.eq(store["PERIOD_MAX", "CYC"]),
            self.min_high.eq(store["MIN_HIGH", "CYC"]),
            self.window.eq(store["WINDOW", "CYC"]),
            self.guard.eq(store["GUARD", "CYC"]),
            self.irq.eq(store["CTRL", "IRQ_ENABLE"] & store["STATUS", "IRQ_PENDING"]),
        ]

        def read_value(reg):
            parts = []
            for f in reg.fields:
                if f.access is not Access.W:
                    source = live.get((reg.name, f.name), store.get((reg.name, f.name)))
                    parts.append((f.offset, f.width, Const(f.reset, f.width) if source is None else source))
            return pack(parts)

        # --- The ring ----------------------------------------------------------------------
        m.submodules.ring = ring = Memory(shape=32, depth=depth * layout.stride, init=[])
        wr = ring.write_port()
        rd = ring.read_port()

        staged = [Signal(32, name=f"staged_{name.lower()}") for name in layout.word_names()]
        busy = Signal()
        index = Signal(range(layout.words))
        slot = Signal(range(depth))
        m.d.comb += [
            wr.addr.eq(slot * layout.stride + index),
            wr.data.eq(Cat(staged).word_select(index, 32)),
            wr.en.eq(busy),
        ]

        lost = Signal()        # a record lost this cycle (dropped or overwritten unread)
        complete = Signal()    # the sequence word of a record is written this cycle
        with m.If(busy):
            with m.If(index == 0):
                m.d.comb += complete.eq(1)
                m.d.sync += [busy.eq(0), seq.eq(wseq)]
            with m.Else():
                m.d.sync += index.eq(index - 1)

        new_seq = Signal(32)
        overwrite = Signal()
        m.d.comb += [new_seq.eq(wseq + 1), overwrite.eq((wseq - acked) >= depth)]
        meas = self.measure
        with m.If(meas.done):
            with m.If(busy):
                m.d.comb += lost.eq(1)
            with m.Else():
                m.d.comb += lost.eq(overwrite)
                flags = {
                    "VALID": meas.valid, "FIRST": meas.first, "TIMEOUT": meas.timeout,
                    "REJECTED": meas.rejected, "INCOMPLETE": meas.incomplete,
                    "SATURATED": meas.saturated, "MODE": meas.mode, "OVERFLOW": overwrite,
                }
                flag_word = pack([(offset, width, flags[name])
                                  for name, (offset, width, _) in layout.FLAG_FIELDS.items()])
                m.d.sync += [
                    staged[layout.SEQ].eq(new_seq),
                    staged[layout.FLAGS].eq(flag_word),
                    staged[layout.T_FIRST].eq(meas.t_first),
                ]
                for k in range(p.channels):
                    m.d.sync += staged[layout.DELAY0 + k].eq(meas.delay[k].as_signed())
                for w in range((p.channels + 3) // 4):
                    counts = [meas.pulses[k] for k in range(4 * w, min(4 * w + 4, p.channels))]
                    m.d.sync += staged[layout.pulses0 + w].eq(Cat(*(c[:8] for c in counts)))
                m.d.sync += [wseq.eq(new_seq), slot.eq(new_seq[:max(1, (depth - 1).bit_length())]),
                             busy.eq(1), index.eq(layout.words - 1)]
        with m.If(lost):
            with m.If(overflows != 0xFFFF_FFFF):
                m.d.sync += overflows.eq(overflows + 1)

        # --- Bus -----------------------------------------------------------------------------
        request = bus.cyc & bus.stb & ~bus.ack & ~bus.err
        reply_ack = Signal()
        reply_err = Signal()
        read_data = Signal(32)
        ring_read = Signal()
        m.d.sync += [bus.ack.eq(reply_ack), bus.err.eq(reply_err), ring_read.eq(0)]
        m.d.comb += bus.dat_r.eq(Mux(ring_read, rd.data, read_data))

        ring_base = rm.RING_BASE // 4
        ring_words = depth * layout.stride
        m.d.comb += rd.addr.eq(bus.adr - ring_base)

        write_error = Signal()
        value = bus.dat_w
        whole = bus.sel == 0b1111

        with m.If(request):
            with m.Switch(bus.adr):
                for reg in rm.registers:
                    with m.Case(reg.address // 4):
                        with m.If(~bus.we):
                            m.d.sync += read_data.eq(read_value(reg))
                            m.d.comb += reply_ack.eq(1)
                        if not reg.writable:
                            with m.Else():
                                m.d.comb += reply_err.eq(1)
                        else:
                            with m.Elif(~whole):
                                m.d.comb += reply_err.eq(1)
                            with m.Else():
                                self._write(m, reg, value, store, reply_ack, reply_err, write_error,
                                            seq=seq, wseq=wseq, depth=depth)
                with m.Default():
                    in_ring = (bus.adr >= ring_base) & (bus.adr < ring_base + ring_words)
                    with m.If(in_ring & ~bus.we):
                        m.d.sync += ring_read.eq(1)
                        m.d.comb += reply_ack.eq(1)
                    with m.Else():
                        m.d.sync += read_data.eq(0)
                        m.d.comb += reply_err.eq(1)

        # Sticky status bits: hardware events win over a clear in the same cycle.
        with m.If(complete):
            m.d.sync += store["STATUS", "IRQ_PENDING"].eq(1)
        with m.If(lost):
            m.d.sync += store["STATUS", "OVERFLOW"].eq(1)
        with m.If(write_error):
            m.d.sync += store["STATUS", "WRITE_ERROR"].eq(1)
        return m

    def _write(self, m, reg, value, store, reply_ack, reply_err, write_error, *, seq, wseq, depth):
        """Statements for a whole-word write to ``reg`` (inside the bus request)."""
        fields = reg.fields
        if reg.name == "ACK":
            # Commit of the read of record `value`: refused if ahead of SEQ; ERR (but taken)
            # if that record has been overwritten since.
            ahead = Signal(32, name="ack_ahead")
            behind = Signal(32, name="ack_behind")
            m.d.comb += [ahead.eq(value - seq), behind.eq(wseq - value)]
            with m.If((ahead != 0) & ~ahead[31]):
                m.d.comb += [reply_err.eq(1), write_error.eq(1)]
            with m.Else():
                m.d.sync += store["ACK", "SEQ"].eq(value)
                with m.If(behind >= depth):
                    m.d.comb += reply_err.eq(1)
                with m.Else():
                    m.d.comb += reply_ack.eq(1)
            return
        # A register made of one value field takes the whole word as the value; in a
        # register of several fields, reserved bits are ignored.
        single = len(fields) == 1 and fields[0].offset == 0
        checks = []
        for f in fields:
            if f.access is Access.RW and (single or f.width > 1):
                v = value if single else value[f.offset:f.offset + f.width]
                checks.append(v <= f.maximum)
                if f.minimum > 0:
                    checks.append(v >= f.minimum)
        ok = Signal(name=f"{reg.name.lower()}_ok")
        m.d.comb += ok.eq(Cat(*checks).all() if checks else 1)
        with m.If(ok):
            m.d.comb += reply_ack.eq(1)
            for f in fields:
                if f.access is Access.R:
                    continue
                bits = value[f.offset:f.offset + f.width]
                target = store[reg.name, f.name]
                if f.access is Access.RW:
                    m.d.sync += target.eq(bits)
                elif f.access is Access.RW1C:
                    with m.If(bits.any()):
                        m.d.sync += target.eq(target & ~bits)
                elif f.access is Access.W:
                    m.d.comb += target.eq(bits)
        with m.Else():
            m.d.comb += [reply_err.eq(1), write_error.eq(1)]
