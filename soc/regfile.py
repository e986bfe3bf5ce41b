"""The register file: Wishbone slave, control and setting registers, in front of the
record ring (:mod:`soc.ring`)."""

import operator
from functools import reduce

from amaranth import Cat, Const, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.arith import difference_parts, sign_of_sum
from hdl.capture import MeasureSignature
from hdl.settings import SETTINGS, setting, settings_layout
from .regmap import Access, RegisterMap
from .ring import RecordRing, pack
from .wishbone import WishboneSignature


__all__ = ["RegisterFile"]


class RegisterFile(wiring.Component):
    """Registers and measure ring of the peripheral, behind a Wishbone B4 classic slave.

    Bus timing: an access is pipelined through four stages (the request registered; its
    decode and write checks; what the access is and the commit compares; the answer, with
    the read value of that cycle), so it ends on the fourth cycle after the one in which
    ``cyc & stb`` is first seen, with ``ack`` (or ``err``) high for exactly one cycle and
    ``dat_r`` valid with it; a master can start the next access on the cycle after ``ack``,
    so back-to-back accesses take five cycles each. An access whose ``cyc`` or ``stb`` is
    dropped before its answer (an abort) has no effect and no answer (Wishbone B4 RULE
    3.35: the answer responds to ``cyc & stb``); it still holds the pipeline for five
    cycles, as any access does. ``err`` ends an access
    to an unmapped address (``dat_r`` reads 0), a write to a read-only register or
    to the ring, a write with ``sel`` other than ``0b1111``, a write of a value a setting
    cannot hold (the register keeps its value and ``STATUS.WRITE_ERROR`` is set), and an
    ``ACK`` commit of a record that is gone. ``STATUS.FILL`` may be two cycles old.

    Ring: the records are written by a :class:`RecordRing`, whose docstring says why a torn
    record is never taken for a good one. Its ``hold`` comes from here: an ``ACK`` commit
    is in the bus pipeline, or was answered less than two cycles ago.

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
    settings : Out(settings_layout(params))
        The receive path's settings (:mod:`hdl.settings`), from the registers that hold them.
    irq : Out(1)
        ``CTRL.IRQ_ENABLE & STATUS.IRQ_PENDING``.

    Attributes
    ----------
    ring : RecordRing
        The ring's writer, a submodule (its ports are what a formal check observes).
    acked : Signal(32)
        The ``ACK`` register.
    """

    def __init__(self, regmap=RegisterMap()):
        if not isinstance(regmap, RegisterMap):
            raise TypeError(f"regmap must be a RegisterMap, not {regmap!r}")
        self.regmap = regmap
        self.ring = RecordRing(regmap)
        #: The ``ACK`` register (an attribute: a formal check states invariants on it).
        self.acked = Signal(32, name="ack_seq")
        p = regmap.params
        super().__init__({
            "bus":             In(WishboneSignature(regmap.addr_width)),
            "measure":         In(MeasureSignature.of(p)),
            "timestamp":       In(p.timestamp_width),
            "open":            In(1),
            "guarding":        In(1),
            "settings":        Out(settings_layout(p)),
            "irq":             Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        rm = self.regmap
        layout = rm.record
        depth = rm.ring_depth
        bus = self.bus

        store = self._storage(rm)
        store["ACK", "SEQ"] = acked = self.acked
        # The ring, and the commit pipeline that holds its writer (see RecordRing).
        m.submodules.ring = ring = self.ring
        seq, wseq = ring.seq, ring.wseq
        commit = [Signal(name=f"commit_{i}") for i in range(4)]
        hold = Signal()         # Cat(*commit).any(), from its own flip-flop
        wiring.connect(m, wiring.flipped(self.measure), ring.measure)
        m.d.comb += ring.hold.eq(hold)

        live = self._live(ring)

        m.d.comb += [setting(self.settings, s.name).eq(store[rm.setting_location(s.name)] if rm.has_setting(s.name)
                                                       else s.default(rm.params)) for s in SETTINGS]
        m.d.comb += self.irq.eq(store["CTRL", "IRQ_ENABLE"] & store["STATUS", "IRQ_PENDING"])

        # --- Bus -----------------------------------------------------------------------------
        # Four stages: R registers the request as it is (and reads its decode from a ROM);
        # A registers the decode and the range checks of the written value; B computes what
        # the access is and the ACK commit's compares; C answers (the read value from the
        # live registers and the RAMs' read ports, which hold what was read for it) and
        # writes. The R and A registers hold until the answer (no request is taken before
        # it), so the later stages use them too. (Stage R keeps every decode off the
        # master's address register: decoded from the bus, through compares of the whole
        # address that Yosys shares into chains six LUTs deep, it was the iCEBreaker
        # receiver's critical path with the edges.)
        regs = rm.registers
        index_of = {reg.name: i for i, reg in enumerate(regs)}
        settings = [index_of[reg.name] for reg in regs if reg.writable and reg.name != "ACK"]
        ring_base = rm.RING_BASE // 4
        ring_words = depth * layout.stride
        r_valid, a_valid, a_held, b_valid = Signal(), Signal(), Signal(), Signal()
        r_adr, r_we, r_dat, r_sel = Signal.like(bus.adr), Signal(), Signal(32), Signal(4)
        a_adr = Signal.like(bus.adr)
        a_we, a_whole = Signal(), Signal()
        a_dat = Signal(32)
        a_hit = Signal(len(regs))
        a_read_hit = Signal(len(regs))    # a_hit of a read: the read multiplexer's selects
        a_mapped, a_writable, a_setting = Signal(), Signal(), Signal()  # a_hit of any, a writable, a setting
        a_ring = Signal()
        a_ring_addr = Signal.like(ring.read_addr)   # the word in the ring, registered with the request
        b_shadow_read = Signal()          # a read of a register the shadow holds
        # The range checks of the written value, one flip-flop per check.
        checks = [self._write_checks(reg, r_dat) for reg in regs]
        a_checks = [[Signal(name=f"a_check_{reg.name.lower()}_{j}") for j in range(len(checks[i]))]
                    for i, reg in enumerate(regs)]
        b_ok = Signal(len(regs))    # the access is a write to setting i that fits it
        b_fits = Signal()           # b_ok.any()
        b_busy, b_ahead, b_gone = Signal(), Signal(), Signal()
        # ~a_dat and ~(a_dat + depth - 1), so that the commit compares are plain additions.
        a_dat_n, a_dat_low_n = Signal(32), Signal(32)

        # An access is in the pipeline (r_valid, a_valid, b_valid, or answered this cycle),
        # from a flip-flop of its own: the request enables stage R.
        in_pipeline = Signal()
        request = bus.cyc & bus.stb & ~in_pipeline
        m.d.sync += [r_valid.eq(request), a_valid.eq(r_valid), in_pipeline.eq(request | r_valid | a_valid | b_valid)]
        # The registers' words are the first 2**reg_bits. Their decode is a ROM (in block
        # RAM) read with the request by the address's low bits: a flag per register, and
        # whether the word is a register, a writable one, a setting; r_regs says whether
        # the high bits are all zero. (The same table as LUTs was slower still.)
        reg_bits = max(reg.address // 4 for reg in regs).bit_length()
        n = len(regs)
        table = []
        for word in range(1 << reg_bits):
            hit = [reg.address // 4 == word for reg in regs]
            flags = [any(hit), any(h for h, reg in zip(hit, regs) if reg.writable), any(hit[i] for i in settings)]
            table.append(sum(1 << i for i, f in enumerate(hit + flags) if f))
        m.submodules.decode = decode = Memory(shape=n + 3, depth=1 << reg_bits, init=table,
                                              attrs={"ram_style": "block"})
        decode_rd = decode.read_port()
        m.d.comb += [decode_rd.addr.eq(bus.adr[:reg_bits]), decode_rd.en.eq(request)]
        r_regs = Signal()
        with m.If(request):
            m.d.sync += [r_adr.eq(bus.adr), r_we.eq(bus.we), r_dat.eq(bus.dat_w), r_sel.eq(bus.sel),
                         r_regs.eq(bus.adr[reg_bits:] == 0)]
        decoded = decode_rd.data & r_regs.replicate(n + 3)
        hits = decoded[:n]
        with m.If(r_valid):
            m.d.sync += [a_held.eq(bus.cyc & bus.stb),
                         a_adr.eq(r_adr), a_we.eq(r_we), a_dat.eq(r_dat), a_dat_n.eq(~r_dat),
                         a_dat_low_n.eq(~(r_dat + depth - 1)[:32]),
                         a_whole.eq(r_sel == 0b1111),
                         a_hit.eq(hits), a_read_hit.eq(hits & ~r_we.replicate(len(regs))),
                         a_mapped.eq(decoded[n]), a_writable.eq(decoded[n + 1]), a_setting.eq(decoded[n + 2]),
                         a_ring.eq((r_adr >= ring_base) & (r_adr < ring_base + ring_words)),
                         a_ring_addr.eq(r_adr - ring_base)]
            for flags, values in zip(a_checks, checks):
                m.d.sync += [flag.eq(value) for flag, value in zip(flags, values)]
        commit_request = r_valid & hits[index_of["ACK"]] & r_we
        m.d.sync += [commit[0].eq(commit_request), hold.eq(Cat(commit_request, *commit[:-1]).any())]
        m.d.sync += [commit[i].eq(commit[i - 1]) for i in range(1, len(commit))]

        # (Subtracted before the register: the ring RAM's read address, which Yosys compares
        # with its write address for iCE40's read-during-write, was the iCEBreaker
        # receiver's critical path with the edges.)
        m.d.comb += ring.read_addr.eq(a_ring_addr)
        # The read values: the registers of live fields (hardware state, sticky bits) from
        # a multiplexer of them; every other one from a shadow in block RAM read in stage A
        # (so the multiplexer is narrow): the constants from its initial contents, the
        # settings and ACK from what the bus wrote, once it wrote them (a flip-flop each,
        # cleared by a reset as the settings are; until then, their reset values). It is
        # written in stage C, when no access is requested: a read never meets a write
        # (`no_rw_check`: Yosys need not emulate iCE40's undefined collision).
        shadowed = [i for i, reg in enumerate(regs) if self._shadowed(reg, live)]
        written = {i: Signal(name=f"written_{regs[i].name.lower()}") for i in shadowed if regs[i].writable}
        words = 1 << reg_bits
        init = [0] * words
        for i in shadowed:
            init[regs[i].address // 4] = regs[i].reset
        m.submodules.shadow = shadow = Memory(shape=32, depth=words, init=init,
                                              attrs={"ram_style": "block", "no_rw_check": 1})
        shadow_rd, shadow_wr = shadow.read_port(), shadow.write_port()
        m.d.comb += [shadow_rd.addr.eq(r_adr), shadow_rd.en.eq(r_valid)]
        # Whether the answer is the shadow's word, from stage A's decode (the written flags
        # do not change while the access is in the pipeline: only its own stage C writes).
        m.d.sync += b_shadow_read.eq(Cat(a_read_hit[i] & written.get(i, 1) for i in shadowed).any())
        readable = [Mux(a_read_hit[i], self._read_value(reg, live, store), 0)
                    for i, reg in enumerate(regs) if i not in shadowed]
        resets = reduce(operator.or_, [Mux(a_read_hit[i], regs[i].reset, 0) for i in written])
        readable.append(Mux(b_shadow_read, shadow_rd.data, resets))
        hit_fits = [Cat(a_hit[i], *a_checks[i]).all() for i in range(len(regs))]
        # What the access is, decided in stage B from the decode alone, for an access the
        # master still holds (`a_live`): one it abandoned has no effect and no answer.
        held = Signal()
        m.d.comb += held.eq(bus.cyc & bus.stb)
        a_live = a_valid & a_held & held
        # A commit of record v leaves wseq - v = SEQ - v + busy records not acknowledged
        # (wseq is SEQ, or the record being written), for the ring's count. SEQ - v as the
        # registered parts of a carry-select subtractor, read in stage B (its operands are
        # stage A's and SEQ of that cycle), then registered with the answer.
        since_v = difference_parts(m, seq, a_dat, "since_v")
        k = (depth - 1).bit_length() + 1        # bits of 2 * depth - 1
        b_read, b_refused, b_setting, b_commit = Signal(), Signal(), Signal(), Signal()
        m.d.sync += [
            b_valid.eq(a_valid),
            b_read.eq(a_live & ~a_we & (a_ring | a_mapped)),
            b_refused.eq(a_live & Mux(a_we, a_ring | ~a_writable | ~a_whole, ~a_ring & ~a_mapped)),
            b_setting.eq(a_live & a_we & a_whole & a_setting),
            b_commit.eq(a_live & a_we & a_whole & a_hit[index_of["ACK"]]),
            b_ok.eq(Cat(*hit_fits)),
            b_fits.eq(Cat(hit_fits[i] for i in settings).any()),
            b_busy.eq(ring.busy),
            # Commit of record v: refused if v is after SEQ, (SEQ - v) mod 2**32 >= 2**31;
            # gone if v is before wseq - (depth - 1) (its slot is being or was rewritten),
            # (v + depth - 1 - wseq) mod 2**32 >= 2**31. As additions of flip-flops (~x =
            # -x - 1), one carry chain each and no LUT before it: SEQ - v = SEQ + ~v + 1,
            # and x - wseq = ~(~x + wseq).
            b_ahead.eq(sign_of_sum(seq, a_dat_n, carry=1)),
            b_gone.eq(~sign_of_sum(a_dat_low_n, wseq)),
        ]

        # Stage C: the answer, and the write, if the master still holds the access.
        setting_ok, setting_bad = b_setting & b_fits & held, b_setting & ~b_fits & held
        commit_taken = b_commit & ~b_ahead & held
        # The ring's count follows a cycle after the answer (no record starts for two
        # more), from the parts registered with it.
        c_commit, c_big, c_sum = Signal(), Signal(), Signal(k + 1)
        m.d.sync += [c_commit.eq(commit_taken), c_big.eq(since_v.at_least(1 << k)),
                     c_sum.eq(since_v.low[:k] + b_busy)]
        m.d.comb += [ring.commit.eq(c_commit),
                     ring.commit_behind.eq(Mux(c_big | (c_sum > depth + 1), depth + 1, c_sum))]
        write_error = setting_bad | (b_commit & b_ahead & held)
        m.d.sync += [bus.ack.eq(held & b_read | setting_ok | (commit_taken & ~b_gone)),
                     bus.err.eq(held & b_refused | write_error | (commit_taken & b_gone))]
        with m.If(b_valid):
            m.d.sync += bus.dat_r.eq(Mux(a_ring & ~a_we, ring.read_data, reduce(operator.or_, readable)))
        m.d.sync += [store[reg.name, f.name].eq(0)                 # strobes last one cycle
                     for reg in regs for f in reg.fields if f.access is Access.W]
        with m.If(commit_taken):
            m.d.sync += acked.eq(a_dat)
        # The shadow follows every write that changes a shadowed register (the next access
        # is requested two cycles after it at the earliest: it reads the new value).
        mask = reduce(operator.or_, [Mux(a_hit[i], Const(self._stored_mask(regs[i]), 32), 0) for i in written])
        m.d.comb += [shadow_wr.addr.eq(a_adr), shadow_wr.data.eq(a_dat & mask),
                     shadow_wr.en.eq(setting_ok | commit_taken)]
        with m.If(setting_ok | commit_taken):
            m.d.sync += [flag.eq(flag | a_hit[i]) for i, flag in written.items()]
        for i in settings:
            with m.If(b_setting & b_ok[i] & held):
                self._write(m, regs[i], a_dat, store)

        # Sticky status bits: hardware events win over a clear in the same cycle.
        with m.If(ring.complete):
            m.d.sync += store["STATUS", "IRQ_PENDING"].eq(1)
        with m.If(ring.lost):      # with the OVERFLOWS count, a cycle after the loss
            m.d.sync += store["STATUS", "OVERFLOW"].eq(1)
        with m.If(write_error):
            m.d.sync += store["STATUS", "WRITE_ERROR"].eq(1)
        return m

    def _live(self, ring):
        """The fields read from the hardware, by ``(register, field)``."""
        return {
            ("STATUS", "FILL"): ring.fill,
            ("STATUS", "OPEN"): self.open,
            ("STATUS", "GUARDING"): self.guarding,
            ("OVERFLOWS", "COUNT"): ring.overflows,
            ("SEQ", "SEQ"): ring.seq,
            ("TIMESTAMP", "CYC"): self.timestamp[:32],
        }

    @staticmethod
    def _shadowed(reg, live):
        """Whether the shadow holds ``reg``'s read value: none of its fields is live or
        set by the hardware (sticky)."""
        return not any((reg.name, f.name) in live or f.access is Access.RW1C for f in reg.fields)

    @staticmethod
    def _stored_mask(reg):
        """The bits of ``reg`` that a write stores and a read returns."""
        return sum(f.mask for f in reg.fields if f.access is Access.RW)

    @staticmethod
    def _storage(regmap):
        """A flip-flop for every RW and RW1C field, and a strobe for every W field, by
        ``(register, field)``."""
        store = {}
        for reg in regmap.registers:
            for f in reg.fields:
                if f.access is not Access.R:
                    init = f.reset if f.access in (Access.RW, Access.RW1C) else 0
                    store[reg.name, f.name] = Signal(f.width, init=init, name=f"{reg.name}_{f.name}".lower())
        return store

    @staticmethod
    def _read_value(reg, live, store):
        """What a read of ``reg`` returns: live values, stored fields, constants."""
        parts = []
        for f in reg.fields:
            if f.access is not Access.W:
                source = live.get((reg.name, f.name), store.get((reg.name, f.name)))
                parts.append((f.offset, f.width, Const(f.reset, f.width) if source is None else source))
        return pack(parts)

    @staticmethod
    def _write_checks(reg, value):
        """The checks a whole-word write of ``value`` to ``reg`` must pass (all true: every
        setting of the register holds its value)."""
        # A register made of one value field takes the whole word as the value; in a
        # register of several fields, reserved bits are ignored.
        fields = reg.fields
        single = len(fields) == 1 and fields[0].offset == 0
        checks = []
        for f in fields:
            if f.access is Access.RW and reg.name != "ACK" and (single or f.width > 1):
                v = value[f.offset:f.offset + f.width]
                if single and f.width < 32:     # the bits above the field must be zero:
                    # a flag per nibble (and the bits below the first whole one), each one
                    # LUT deep and shared by every register: one wide compare per width
                    # becomes a chain of LUTs once the synthesizer shares their parts.
                    start = -(-f.width // 4) * 4
                    if start > f.width:
                        checks.append(value[f.width:start] == 0)
                    checks += [value[j:j + 4] == 0 for j in range(start, 32, 4)]
                # The compares as the sign of a subtraction: a carry chain.
                if f.maximum < (1 << f.width) - 1:
                    checks.append(~(Const(f.maximum, f.width) - v)[-1])
                if f.minimum > 0:
                    checks.append(~(v - Const(f.minimum, f.width))[-1])
        return checks

    @staticmethod
    def _write(m, reg, value, store):
        """Statements for an accepted whole-word write of ``value`` to setting ``reg``."""
        for f in reg.fields:
            if f.access is Access.R:
                continue
            bits = value[f.offset:f.offset + f.width]
            target = store[reg.name, f.name]
            if f.access is Access.RW1C:
                with m.If(bits.any()):
                    m.d.sync += target.eq(target & ~bits)
            else:
                m.d.sync += target.eq(bits)
