"""The event-driven receive path's shared train engine (issue 33): the US checker's train
logic for every channel, the edges of each train's first pulses with their centre sum, and
the channels' quiet (the capture unit's arming), as events, one presentation of
:class:`hdl.edge_stamp.EdgeStamps` a cycle, on local times (a few low bits of the
timestamp), each channel's state in LUT RAM (xc3sa) or block RAM (iCE40)."""

from amaranth import Cat, Const, Module, Mux, Signal
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .params import ReceiveParams
from .settings import group_layout


__all__ = ["TrainEngine", "ENGINE_STAGES"]

#: Cycles from a presentation to its events out (and its channel's state written back in
#: the cycle before): the service period must be at least this, so that a channel's next
#: presentation reads what the last one wrote.
ENGINE_STAGES = 3

#: Width of an edge offset in the edge store, bits.
EDGE_WIDTH = ReceiveParams.EDGE_WIDTH


def _signed(value):
    """The top bit of a modular difference: it is negative (for values within half the
    range of each other)."""
    return value[len(value) - 1]


def _minus_one_more(a, b, width):
    """``a - b - 1`` modulo ``2**width``, as ``a + ~b`` (one carry chain, no carry-in)."""
    return (a + ~Cat(b, Const(0, width - len(b))))[:width]


class TrainEngine(wiring.Component):
    """The trains of every channel, event by event, from the edges' latched times.

    Each presentation (a channel's edges since its last one, :class:`EdgeStamps`) is
    handled in :data:`ENGINE_STAGES` cycles against that channel's state (level and run,
    the previous pulse's rise, the train: active, accepted, count, saturation, arrival),
    kept in LUT RAM or block RAM (:attr:`memories`, ``ram``). The outcomes are the US checker's
    (:class:`hdl.us_checker.USChecker`), at the cycles it would strobe them, computed from
    the times (``tests/train_model.py`` states the formulas; ``tests/test_train_engine.py``
    checks this engine against the checker):

    * a run from rise ``r`` is a pulse at ``p = r + mh - 1`` if still high then;
    * a pulse extends the active train if its period (``r`` minus the previous pulse's
      rise) lies in ``[period_min, period_max]``, else starts a new one (arrival ``r``),
      ending the old one if accepted; acceptance and such an end are at ``p + 2``;
    * silence ends an active train at ``T + 1``, ``T`` the first cycle from
      ``r_p + period_max + 2`` whose previous cycle is not pending (high in a run not yet a
      pulse);
    * (with ``edge_pulses``) a pulse of rise ``r`` that falls at ``F`` (its first low cycle)
      while its train is active (``F <= r + period_max + 1``: before the silence) and is
      among the first ``centre_pulses`` of its train has its pair at ``F + 2``, the cycle the
      checker offers it (:meth:`hdl.us_checker.USChecker._edges`).

    *Edges* (``edge_pulses = K``, default 8; 0: none). Each such pulse is an *edge event*
    (``edge``): ``edge_index`` (its place in the train, from 0), ``edge_rise = r - arrival``
    and ``edge_fall = F - arrival`` (offsets from its train's first rise, exactly the pair
    the edge store's read port gives today: :class:`hdl.edge_store.EdgeStore` stores the
    checker's fall, ``F + 1``, and reads it less one), and ``centre_sum``, the sum of the
    rising and falling offsets of the train's pairs through this one, so that
    ``centre_sum | (edge_index + 1) << 24`` is the centre word the edge store makes from
    the train's first ``edge_index + 1`` pairs. A train's pairs are indexed from 0 in
    order whatever ends it (a restart or a silence starts the next train's from 0, a train
    never accepted has its pairs too), and a pulse that falls after its train's silence
    has none, as the checker's. The engine keeps only the running sum, in the channel's
    word of a RAM (``centre``, written at each pair); the pair index is the train's count
    (so ``edge_pulses <= 2**pulse_width - 2``). What a consumer does with the events (the
    plan for the capture unit, not built here): write each pair into the edge store's
    block RAM at ``channel * edge_block + edge_index`` as ``edge_rise | edge_fall << 16``
    (offsets, so the store's read-port subtraction goes) and the centre word at
    ``centres + channel``, unless the channel is held (its registered train's pairs are
    kept, as the checker's ``hold`` does today); the record's centre word is then the one
    of its train's last pair before the drain's end, and no ``edge_taken`` handshake is
    needed (an event is never refused). The pair and the centre word are two writes of
    one event: a dual-port block RAM (xc3sa) takes both in its cycle; a single write port
    (iCE40) needs them apart (e.g. the centre words in a small RAM of their own).

    *Quiet* (``quiet``, default on): the checker's ``train.quiet``, the level the capture
    unit arms a channel by, as events at the first cycle of each new level, for an
    inactive channel as for an active one. Cycle ``t`` is quiet if ``t >= S`` (``S =
    r_p + period_max + 2`` of the latest pulse whose pulse cycle is before ``t``, or of
    reset) and ``t - 1`` is not pending (nor a pulse's cycle): so a quiet stretch starts at
    ``S`` (the active train's silence ``T``; deferred by a run pending at ``S - 1``) or at
    the cycle after a glitch's fall once ``S`` has passed, and ends at ``r + 1`` for a rise
    ``r``. A presentation has at most three changes, in this order: ``quiet_start`` (a
    start before the interval's rise, if any), ``quiet_end`` (at that rise), and
    ``quiet_restart`` (a start after it: the new run was a glitch), each with the low bits
    of its cycle (``..._at``). The level at the interval's end is a flag of the channel's
    word (a don't-care while a run is pending). A consumer that keeps each channel's last
    change and its level has today's ``quiet`` at every cycle, delayed.

    It is exact (the same outcomes as the checker) when nothing was merged and
    ``min_high >= period - 1`` and ``period_max >= min_high + period`` (``period`` the
    service period): then an interval holds at most one pulse, no silence after one, and
    at most one pulse's fall.

    *Local times.* Nothing is kept or computed at the timestamp's full width. A
    presentation's interval (the cycles ``s = e - period + 1 .. e``, ``e`` two before the
    presentation's cycle ``c``) is worked on as offsets from ``e`` of ``width`` bits: the
    edges', the pending run's pulse's and the silence candidate's ``max(r_p + period_max
    + 1, s)``, each of the last two with a flag *due* (at most ``e``; else it lies later).
    The state keeps the previous pulse's rise in ``lw = period_width + 2`` low bits (its
    difference with ``c`` is exact until it is older than ``2**period_width +
    period_max``; from then on a sticky flag says the silence candidate is long past and
    no period can be in the window), the latest run's rise and the arrival in
    ``arrival_width`` bits (the rise becomes the arrival of a train its run starts; its
    difference with ``c`` is taken in ``lw`` bits, exact while the run is pending: at
    most ``min_high + period + 1`` cycles). Events carry the low ``event_width`` bits of the cycles they stand for,
    and the arrival its low ``arrival_width`` bits: the consumer lifts them (the latest
    time at or before the output's cycle with those bits, as ``tests/train_model.lift``
    does).

    *Schedule.* In the cycle of the presentation (stage A) its channel's state is read
    and the four differences with the timestamp at ``lw`` bits are taken (the pending
    run's pulse and the silence candidate, each relative to ``c``, two carry chains in
    series) and registered as offsets; in stage B the interval is resolved with compares
    of ``width`` bits (which run pulses, where the silence lies) and the period test made
    (``u = r_p + period_max + 1 - r`` in ``[1, period_max + 1 - period_min]``, one
    ``lw``-bit difference and one compare), and, for the edges, the pair found (which run
    falls after its pulse, whether its train is still active then, whether it is its
    train's first pulse) with its high time ``F - r`` (one ``period_width + 1``-bit
    difference); in stage C the state is read again at the
    write address, the train is updated, the state written back (each RAM only when its
    field changes) and the events registered; the pair's offsets are made there, the rise's
    against the arrival read (``offset_width`` bits, 0 for a train's first pulse) and the
    fall's as the rise's plus the high time, and the centre sum read, added to and written
    back (three more carry chains of ``offset_width`` bits and one of ``sum_width``). The
    quiet changes are found in stage B too (compares of ``width`` bits, beside the
    silence's) and their cycles made in stage C. So events are out :data:`ENGINE_STAGES`
    cycles after the presentation, at most ``period + 1 + ENGINE_STAGES`` cycles after the
    cycle they stand for (at most ``period + 2`` in fact for acceptances, ends and pairs:
    the earliest of an interval stands for ``s + 2``; ``period + 3`` for a quiet change,
    which can stand for ``s + 1``; ``tests/test_train_engine.py`` checks the bound). The
    service period must be at least :data:`ENGINE_STAGES` (a channel's next presentation
    reads the state in the cycle after its last write, or later); there is one
    presentation a cycle when the period equals the channel count, so the datapath is
    pipelined, not stepped through one subtractor.

    Parameters
    ----------
    channels, period, width : int
        As the :class:`EdgeStamps` it follows.
    period_width, pulse_width, timestamp_width : int
        As :class:`hdl.us_checker.USChecker`'s.
    timestamp_init : int
        The timestamp's reset value (a pulse's period before the first counts from reset).
    quiet : bool
        Make the quiet events (default).
    edge_pulses : int
        K, the pulses of a train whose edges are timed (at most, with ``centre_pulses``);
        0 for none (no edge members, no ``centre`` RAM). At most ``2**pulse_width - 2``, and
        ``K << period_width <= 2**16``.
    ram : "lut", "block" or "ff"
        Where the state is kept. ``"lut"`` (default): LUT RAM whatever the channel count
        (``ram_style = "distributed"``), read asynchronously (xc3sa). ``"block"``: block RAM
        (``ram_style = "block"``; iCE40's SB_RAM40_4K: one synchronous read port and one
        write port), read through registered ports a cycle early: stage A's at
        ``next_channel`` (the front's next presentation), transparent for stage C's write,
        stage C's at stage B's channel; a memory read in both stages has two read ports
        (Yosys gives it a second block RAM). The outcomes are the same, cycle for cycle.
        ``"ff"``: no attribute, asynchronous reads (Yosys keeps a few channels' state in
        flip-flops behind read multiplexers; on xc3sa, 3 channels: 483 LUTs and 372
        flip-flops for the engine against 312 and 162).

    Members
    -------
    timestamp : In(timestamp_width)
        The free-running timestamp (whose low bits the front latches); only its low
        ``arrival_width`` bits are read.
    present, rose, fell, fall_first, high, merged : In(1)
    channel : In(range(channels))
    next_channel : In(range(channels))
        (With ``ram = "block"``.) The channel the front presents in the next cycle.
    rise, fall : In(width)
        The front's presentation.
    settings : In(group_layout("checker", ...))
        ``pulses_required``, ``period_min``, ``period_max``, ``min_high`` and (with
        ``edge_pulses``) ``centre_pulses`` (0 acts as 1, at most K) (registered here).
    accept : Out(1), accept_at : Out(event_width), arrival : Out(arrival_width)
        A train of ``event_channel`` was accepted in the cycle whose low bits are
        ``accept_at``; the low bits of its first rise.
    ended : Out(1), ended_at : Out(event_width), pulses : Out(pulse_width), saturated : Out(1)
        An accepted train of ``event_channel`` ended in cycle ``ended_at`` (low bits), with
        its count.
    event_channel : Out(range(channels))
        The channel of every event of the cycle.
    edge : Out(1), edge_at : Out(event_width), edge_index : Out(range(edge_pulses))
    edge_rise, edge_fall : Out(offset_width), centre_sum : Out(sum_width)
        (With ``edge_pulses``.) A pair of ``event_channel`` (above), at the cycle whose low
        bits are ``edge_at`` (``F + 2``).
    quiet_start, quiet_end, quiet_restart : Out(1)
    quiet_start_at, quiet_end_at, quiet_restart_at : Out(event_width)
        (With ``quiet``.) The changes of ``event_channel``'s quiet level (above), each at
        the cycle whose low bits it gives, the first of the new level.

    Attributes
    ----------
    memories : dict of str to Memory
        The channels' state, one word a channel in each: ``flags`` (level, run pulsed,
        previous pulse aged, train active and accepted, count, saturated), written at
        every presentation; ``run_rise``, at a new run; ``pulse_rise``, at a pulse;
        ``arrival``, at a train's start; with ``edge_pulses``, ``centre`` (the train's
        centre sum so far), at a pair.
    arrival_width : int
        ``min(timestamp_width, period_width + pulse_width + 1)``: an acceptance comes less
        than ``2**(period_width + pulse_width)`` cycles after its train's first rise.
    offset_width, sum_width : int
        Bits of a pair's offsets (at most ``K * period_max + 1``) and of the centre sum (at
        most ``K**2 * period_max + K``), for ``period_max < 2**period_width``.
    event_width : int
        Bits of an event's cycle: ``2**event_width > period + 1 + ENGINE_STAGES``.
    """

    def __init__(self, *, channels, period, width, period_width, pulse_width, timestamp_width, timestamp_init=0,
                 edge_pulses=8, quiet=True, ram="lut"):
        if period < max(channels, ENGINE_STAGES):
            raise ValueError(f"the engine needs a service period of at least {max(channels, ENGINE_STAGES)} "
                             f"cycles, not {period!r}")
        if (1 << width) <= period + 1:
            raise ValueError(f"a service period of {period} cycles needs edge times of more than {width} bits")
        self.channels, self.period, self.width = channels, period, width
        self.period_width, self.pulse_width, self.timestamp_width = period_width, pulse_width, timestamp_width
        self.timestamp_init = timestamp_init
        if edge_pulses < 0 or edge_pulses > (1 << pulse_width) - 2:
            raise ValueError(f"the engine times the edges of at most 2**pulse_width - 2 = {(1 << pulse_width) - 2} "
                             f"pulses (it takes a pair's index from the train's count, which saturates at "
                             f"2**pulse_width - 1), not {edge_pulses!r}")
        if edge_pulses << period_width > 1 << EDGE_WIDTH:
            raise ValueError(f"{edge_pulses} pulses of up to 2**{period_width} cycles do not fit "
                             f"{EDGE_WIDTH}-bit edge offsets")
        self.edge_pulses = K = edge_pulses
        self.lw = lw = period_width + 2     # local times: modulo 2**lw, compared as differences
        # A pair's offsets from its train's arrival are at most K * period_max + 1, their
        # sum over a train's pairs at most K**2 * period_max + K.
        pmax_top = (1 << period_width) - 1
        self.offset_width = ow = (K * pmax_top + 1).bit_length() if K else 0
        self.sum_width = (K * K * pmax_top + K).bit_length() if K else 0
        if ow > timestamp_width:
            raise ValueError(f"edge offsets of {ow} bits need a timestamp of as many, not {timestamp_width}")
        self.arrival_width = aw = min(timestamp_width, max(period_width + pulse_width + 1, ow))
        self.event_width = (period + 1 + ENGINE_STAGES).bit_length()
        # The channels' state, in LUT RAMs (RAM16X1D, RAM16X1S on xc3sa, even for a few
        # channels) split by when they are written, so that nothing is written back
        # unchanged through a multiplexer. Reads are at the presentation's channel (stage A)
        # and at the write address (stage C: a RAM16X1D's second port), asynchronous, or
        # (block RAM) registered, issued a cycle early.
        self.quiet = quiet
        self.flags = data.StructLayout({"level": 1, "pulsed": 1, "aged": 1, "active": 1, "accepted": 1,
                                        "count": pulse_width, "saturated": 1, **({"quiet": 1} if quiet else {})})
        if ram not in ("lut", "block", "ff"):
            raise ValueError(f"the engine keeps its state in \"lut\", \"block\" or \"ff\" RAM, not {ram!r}")
        self.ram = ram
        # (Block RAM: `no_rw_check`, as nothing reads what a collision gives: stage A's
        # ports are transparent by a bypass of their own, stage C's never collide. Without
        # it Yosys emulates iCE40's undefined collisions with a bypass on every port.)
        style = {"lut": {"ram_style": "distributed"}, "block": {"ram_style": "block", "no_rw_check": 1},
                 "ff": {}}[ram]
        self.memories = {
            "flags":      Memory(shape=self.flags, depth=channels, init=[], attrs=style),
            "run_rise":   Memory(shape=aw, depth=channels, init=[], attrs=style),
            "pulse_rise": Memory(shape=lw, depth=channels, init=[timestamp_init % (1 << lw)] * channels,
                                 attrs=style),
            "arrival":    Memory(shape=aw, depth=channels, init=[], attrs=style),
        }
        if K:
            self.memories["centre"] = Memory(shape=self.sum_width, depth=channels, init=[], attrs=style)
        edges = {}
        if K:
            edges = {
                "edge":        Out(1),
                "edge_at":     Out(self.event_width),
                "edge_index":  Out(range(K)),
                "edge_rise":   Out(ow),
                "edge_fall":   Out(ow),
                "centre_sum":  Out(self.sum_width),
            }
        super().__init__({
            "timestamp":  In(timestamp_width),
            "present":    In(1),
            "channel":    In(range(channels)),
            **({"next_channel": In(range(channels))} if ram == "block" else {}),
            "rise":       In(width),
            "fall":       In(width),
            "rose":       In(1),
            "fell":       In(1),
            "fall_first": In(1),
            "high":       In(1),
            "merged":     In(1),
            "settings":   In(group_layout("checker", period_width=period_width, pulse_width=pulse_width,
                                          edge_count_width=max(1, K.bit_length()))),
            "accept":     Out(1),
            "accept_at":  Out(self.event_width),
            "arrival":    Out(aw),
            "ended":      Out(1),
            "ended_at":   Out(self.event_width),
            "pulses":     Out(pulse_width),
            "saturated":  Out(1),
            "event_channel": Out(range(channels)),
            **edges,
            **({"quiet_start": Out(1), "quiet_start_at": Out(self.event_width),
                "quiet_end": Out(1), "quiet_end_at": Out(self.event_width),
                "quiet_restart": Out(1), "quiet_restart_at": Out(self.event_width)} if quiet else {}),
        })

    def elaborate(self, platform):
        m = Module()
        lw, aw, w, ew = self.lw, self.arrival_width, self.width, self.event_width
        pw, cw, period = self.period_width, self.pulse_width, self.period
        top = (1 << cw) - 1
        for name, memory in self.memories.items():
            m.submodules[name] = memory
        flags, run_rise, pulse_rise, arrivals = (self.memories[name] for name in
                                                 ("flags", "run_rise", "pulse_rise", "arrival"))
        flags_w, run_w, pulse_w, arrival_w = (memory.write_port()
                                              for memory in (flags, run_rise, pulse_rise, arrivals))
        flags_a, run_a = self._read_a(flags, flags_w), self._read_a(run_rise, run_w)
        pulse_a = self._read_a(pulse_rise, pulse_w)
        flags_c, run_c, arrival_c = self._read_c(flags), self._read_c(run_rise), self._read_c(arrivals)
        ts = self.timestamp

        # The settings, registered (0 acts as 1 for min_high and pulses_required), with the
        # window of the period test: a period p is in [period_min, period_max] iff
        # u = period_max + 1 - p is in [1, window].
        s = self.settings
        mh, required_m1, required_is1 = Signal(pw, init=1), Signal(cw), Signal(init=1)
        window, pmax = Signal(pw + 2), Signal(pw)
        m.d.sync += [mh.eq(Mux(s.min_high == 0, 1, s.min_high)),
                     required_m1.eq(Mux(s.pulses_required == 0, 0, s.pulses_required - 1)),
                     required_is1.eq(s.pulses_required <= 1),
                     pmax.eq(s.period_max), window.eq(s.period_max + 1 - s.period_min)]

        # --- Stage A: the channel's state; the wide differences with now (= c) ------------
        st = flags_a.data
        m.d.comb += [port.addr.eq(self.next_channel if self.ram == "block" else self.channel)
                     for port in (flags_a, run_a, pulse_a)]
        # The edges as offsets from e = c - 2 (in [0, period - 1]), and the rise's from c.
        rise_c = (ts[:w] - self.rise)[:w]
        # The pending run's pulse p_a = run_r + mh - 1 as an offset from e:
        # e - p_a = (c - run_r) - mh - 1 = (c - run_r) + ~mh (lw bits; c - run_r is at
        # most mh + period + 1 while the run is pending).
        since_run = (ts[:lw] - run_a.data[:lw])[:lw]
        pa = _minus_one_more(since_run, mh, lw)
        # The silence candidate x0 = r_p + period_max + 1 (S - 1) as an offset from c:
        # c - x0 = (c - r_p) + ~period_max. Valid (lw bits) until the previous pulse is
        # older than 2**pw + period_max: then `aged` (sticky) says x0 is long past.
        x0_c = _minus_one_more((ts[:lw] - pulse_a.data)[:lw], pmax, lw)
        a_valid, a_ch = Signal(), Signal.like(self.channel)
        a_level, a_pulsed, a_active, a_quiet = Signal(), Signal(), Signal(), Signal()
        a_rose, a_fell, a_ff, a_high = Signal(), Signal(), Signal(), Signal()
        a_r, a_r_c, a_f = Signal(w), Signal(w), Signal(w)
        a_pa_due, a_pa = Signal(), Signal(w)
        a_x_due, a_x, a_aged = Signal(), Signal(w), Signal()
        a_since_run, a_x0_c = Signal(lw), Signal(lw)
        aged = st.aged | (~x0_c[lw - 1] & x0_c[lw - 2])         # c - x0 >= 2**pw
        passed = aged | (~_signed(x0_c) & (x0_c > period + 1))  # x0 < s = e - period + 1
        m.d.sync += [a_valid.eq(self.present), a_ch.eq(self.channel),
                     a_level.eq(st.level), a_pulsed.eq(st.pulsed), a_active.eq(st.active),
                     a_quiet.eq(st.quiet if self.quiet else 0),
                     a_rose.eq(self.rose), a_fell.eq(self.fell), a_ff.eq(self.fall_first), a_high.eq(self.high),
                     a_r.eq(rise_c - 2), a_r_c.eq(rise_c), a_f.eq(ts[:w] - 2 - self.fall),
                     a_pa_due.eq(~_signed(pa)), a_pa.eq(pa[:w]),
                     # max(x0, s), due if at most e
                     a_x_due.eq(passed | (~_signed(x0_c) & (x0_c >= 2))),
                     a_x.eq(Mux(passed, period - 1, x0_c[:w] - 2)), a_aged.eq(aged),
                     a_since_run.eq(since_run), a_x0_c.eq(x0_c)]
        # For the edges: the train's count is 1; the fall's offset from c.
        a_count1, a_f_c = Signal(), Signal(w)
        if self.edge_pulses:
            m.d.sync += [a_count1.eq(st.count == 1), a_f_c.eq(ts[:w] - self.fall)]

        # --- Stage B: the runs of the interval, the pulse and the silence -----------------
        # Offsets from e: a larger offset is an earlier cycle; "due" is at most e.
        def before(a_due, a, b_due, b):     # cycle a < cycle b (b not due: later than e)
            return a_due & (~b_due | (a > b))

        on_a = a_level & ~a_pulsed                  # a run pending since before the interval
        a_pulse = on_a & a_pa_due & (~a_fell | (a_pa > a_f))         # still high at p_a
        fall_a = on_a & a_fell & ~a_pulse                            # it ends, not a pulse
        # A new run from the rise (after the fall if the level was high), ended by a fall
        # after it (only when the level was low before). Its pulse p_b = r + mh - 1:
        # e - p_b = (c - r) + ~mh, due when mh is small enough and that is not negative.
        new_b = a_rose & (~a_level | a_ff)
        b_falls = ~a_level & a_fell & ~a_ff
        pb = _minus_one_more(a_r_c, mh[:w + 1], w + 2)       # signed
        pb_due = (mh[w + 1:] == 0) & ~_signed(pb)
        pb_o = pb[:w]
        b_pulse = new_b & pb_due & (~b_falls | (pb_o > a_f))
        fall_b = b_falls & ~b_pulse
        # The silence: from x = max(x0, s), the first cycle not pending. At most one run is
        # pending at x: the pending one if x lies before its end (its pulse or its fall),
        # or the new one if x lies from its rise to before its end (the pending one ended
        # before the new one rose). Then the silence comes at that run's fall if it ends
        # without a pulse (a fall; no pulse can come before it), and not in this interval
        # if it pulses (the pulse restarts the count) or stays pending. Otherwise it comes
        # at x, unless a pulse came before x.
        x_before_pa = before(a_x_due, a_x, a_pa_due, a_pa)
        x_before_pb = before(a_x_due, a_x, pb_due, pb_o)
        x_before_f = a_x_due & (a_x > a_f)
        defer_a = on_a & x_before_pa & (~a_fell | x_before_f)
        defer_b = new_b & ~(a_x_due & (a_x > a_r)) & x_before_pb & (~b_falls | x_before_f)
        pulse_any = a_pulse | b_pulse
        pulse_o = Mux(a_pulse, a_pa, pb_o)
        at_x = a_x_due & (~pulse_any | Mux(a_pulse, x_before_pa, x_before_pb))
        silence = a_active & Mux(defer_a, fall_a, Mux(defer_b, fall_b, at_x))
        silence_o = Mux(defer_a | defer_b, a_f, a_x)             # T - 1
        # The period test of the pulse's rise r_q: u = x0 - r_q = (c - r_q) - (c - x0).
        since_rise = Mux(a_pulse, a_since_run, a_r_c)
        u = (since_rise - a_x0_c)[:lw]
        period_ok = ~a_aged & ~_signed(u) & (u != 0) & (u.as_signed() <= window.as_signed())

        # A pulse falls in the interval (at a_f): the pending run's after its pulse here, the
        # new run's after its pulse, or a run that pulsed before, whose train is still active
        # at its fall (the silence, at x + 1, comes after it). At most one a presentation.
        pair_new = (on_a & a_pulse & a_fell) | (b_pulse & b_falls)
        pair_old = a_level & a_pulsed & a_fell & a_active & ~x_before_f

        b_valid, b_ch = Signal(), Signal.like(a_ch)
        b_pulse_on, b_from_a, b_new, b_pulse_o = Signal(), Signal(), Signal(), Signal(w)
        b_silence, b_x, b_aged, b_high, b_rose, b_r_c, b_ok = (Signal(), Signal(w), Signal(), Signal(), Signal(),
                                                              Signal(w), Signal())
        m.d.sync += [b_valid.eq(a_valid), b_ch.eq(a_ch),
                     b_pulse_on.eq(pulse_any), b_from_a.eq(a_pulse), b_new.eq(b_pulse), b_pulse_o.eq(pulse_o),
                     b_silence.eq(silence), b_x.eq(silence_o), b_aged.eq(a_aged), b_high.eq(a_high),
                     b_rose.eq(new_b), b_r_c.eq(a_r_c), b_ok.eq(period_ok)]
        # For the pair, from flip-flops: which it is, whether the train's count is 1, and its
        # high time F - r (at most period_max + 1), from the offsets from c of its rise (the
        # new run's, or the run's before the interval) and of its fall.
        b_pair, b_pair_old, b_pair_b, b_f, b_count1 = Signal(), Signal(), Signal(), Signal(w), Signal()
        b_high_time = Signal(pw + 1)
        if self.edge_pulses:
            pair_b = b_pulse & b_falls
            m.d.sync += [b_pair.eq(pair_new | pair_old), b_pair_old.eq(pair_old), b_pair_b.eq(pair_b), b_f.eq(a_f),
                         b_count1.eq(a_count1), b_high_time.eq(Mux(pair_b, a_r_c, a_since_run) - a_f_c)]

        # Quiet (the checker's train.quiet): cycle u + 1 is quiet if u >= x0 and u is not
        # pending (nor a pulse's cycle); `quiet` in the state is that of cycle s (if no run
        # is pending at s). In an interval (at most one rise and one fall) it can start at x
        # (not pending there, before any run of the interval; not quiet at s), end at the
        # rise's r + 1 (if quiet before it), and start at a pending run's fall (a glitch; at
        # max(f, x0), if due): before the rise if that run is the one pending at s (then it
        # ends after), else (the new run's) after the end, a *restart*.
        b_q_start, b_q_end, b_q_restart, b_q_new = Signal(), Signal(), Signal(), Signal()
        b_q_start_o, b_q_restart_o = Signal(w), Signal(w)
        if self.quiet:
            c1 = ~a_quiet & a_x_due & ~on_a & (~new_b | (a_x > a_r))
            c2_o = Mux(a_x < a_f, a_x, a_f)                      # max(f, x0): from f on not pending
            c2a = fall_a & a_x_due & (~new_b | (c2_o > a_r))
            c2b = fall_b & a_x_due
            end = new_b & Mux(on_a, c2a, a_quiet | c1)
            # (While a run is pending at e the new flag is a don't-care: it is read only when
            # no run is pending at s.)
            n_quiet = ~pulse_any & Mux(fall_a | fall_b, a_x_due, a_quiet | c1)
            m.d.sync += [b_q_start.eq(c1 | c2a), b_q_start_o.eq(Mux(c1, a_x, c2_o)), b_q_end.eq(end),
                         b_q_restart.eq(c2b), b_q_restart_o.eq(c2_o), b_q_new.eq(n_quiet)]

        # --- Stage C: the train, the events, the state written back -----------------------
        st = flags_c.data
        m.d.comb += [port.addr.eq(b_ch) for port in (flags_w, run_w, pulse_w, arrival_w)]
        m.d.comb += [port.addr.eq(a_ch if self.ram == "block" else b_ch) for port in (flags_c, run_c, arrival_c)]
        # The rise, lifted: r = c - (c - r), and now = c + 2.
        rise = (ts[:aw] - (b_r_c + 2))[:aw]
        prise = Mux(b_from_a, run_c.data, rise)               # the pulse's rise
        active, accepted, count, saturated, arrival = st.active, st.accepted, st.count, st.saturated, arrival_c.data
        # The train: a silence ends it (and a pulse after it starts one); a pulse extends
        # it if its period is in the window, else starts one, ending an accepted one.
        active1 = active & ~b_silence
        extends = active1 & b_ok
        start, grow = b_pulse_on & ~extends, b_pulse_on & extends
        full = count == top
        accept_grown = grow & ~accepted & (count >= required_m1)
        accept = accept_grown | (start & required_is1)
        ended = (b_silence | (start & active1)) & accepted
        end_o = Mux(b_silence, b_x, b_pulse_o)              # of T - 1, or of the pulse, from e
        # The count: kept while the train goes on, one more at a pulse (from 0 at a start)
        # unless saturated; one masked increment, no multiplexer around it.
        keep = active1 & ~start
        n_count = ((count & keep.replicate(cw)) + (b_pulse_on & ~(grow & full)))[:cw]
        n_saturated = ~start & (saturated | (grow & full))
        n_accepted = Mux(start, required_is1, (accepted & active1) | accept_grown)

        new = Signal(self.flags)
        m.d.comb += [new.level.eq(b_high), new.pulsed.eq(Mux(b_rose, b_new, st.pulsed | (b_pulse_on & ~b_new))),
                     new.aged.eq(b_aged & ~b_pulse_on), new.active.eq(active1 | b_pulse_on),
                     new.accepted.eq(n_accepted), new.count.eq(n_count), new.saturated.eq(n_saturated)]
        if self.quiet:
            m.d.comb += new.quiet.eq(b_q_new)
        m.d.comb += [flags_w.data.eq(new), flags_w.en.eq(b_valid),
                     run_w.data.eq(rise), run_w.en.eq(b_valid & b_rose),
                     pulse_w.data.eq(prise[:lw]), pulse_w.en.eq(b_valid & b_pulse_on),
                     arrival_w.data.eq(prise), arrival_w.en.eq(b_valid & start)]

        # The events' cycles: p + 2 and T + 1 = (T - 1) + 2, from offsets o from e = now - 4:
        # e - o + 2 = now - 2 - o.
        def event_time(o):
            return (ts[:ew] - 2 - o)[:ew]
        m.d.sync += [self.event_channel.eq(b_ch),
                     self.accept.eq(b_valid & accept), self.accept_at.eq(event_time(b_pulse_o)),
                     self.arrival.eq(Mux(extends, arrival, prise)),
                     self.ended.eq(b_valid & ended), self.ended_at.eq(event_time(end_o)),
                     self.pulses.eq(count), self.saturated.eq(saturated)]
        if self.quiet:
            # The first cycle of the new level: e - o + 1 = now - 3 - o; a rise's end r + 1.
            def quiet_time(o):
                return (ts[:ew] - 3 - o)[:ew]
            m.d.sync += [self.quiet_start.eq(b_valid & b_q_start), self.quiet_start_at.eq(quiet_time(b_q_start_o)),
                         self.quiet_end.eq(b_valid & b_q_end), self.quiet_end_at.eq((ts[:ew] - 1 - b_r_c)[:ew]),
                         self.quiet_restart.eq(b_valid & b_q_restart),
                         self.quiet_restart_at.eq(quiet_time(b_q_restart_o))]
        if self.edge_pulses:
            # The pair's pulse is its train's first: the count is 1 (a pulse of an earlier
            # presentation), or it does not extend the train: one LUT of flip-flops and the
            # RAM (not the count's update, which ABC would copy into every bit of the sum).
            # (A silence before the pulse needs no term: the pulse's run then rose after
            # x0 = r_p + period_max + 1, else it would have deferred the silence, so its
            # period is out of the window.)
            first = Signal()
            m.d.comb += first.eq(Mux(b_pair_old, b_count1, ~(active & b_ok)))
            self._edges(m, ch=b_ch, read_ch=a_ch if self.ram == "block" else b_ch, valid=b_valid, pair=b_pair,
                        pair_old=b_pair_old, pair_b=b_pair_b, f=b_f,
                        first=first, high_time=b_high_time, count=count, arrival=arrival, rise=rise,
                        run_rise=run_c.data, event_time=event_time)
        return m

    def _read_a(self, memory, write_port):
        """Stage A's read port: asynchronous at the presentation's channel, or (block RAM)
        synchronous at the next presentation's, a cycle ahead; with a service period of
        :data:`ENGINE_STAGES` transparent for stage C's write (the channel's last
        presentation writes its state in the cycle its next one's read is issued: a bypass
        register and multiplexer), else it never collides with its channel's write."""
        if self.ram == "block":
            collides = self.period == ENGINE_STAGES
            return memory.read_port(domain="sync", transparent_for=(write_port,) if collides else ())
        return memory.read_port(domain="comb")

    def _read_c(self, memory):
        """Stage C's read port, at the write address: asynchronous, or (block RAM)
        synchronous at stage B's channel, a cycle ahead (no write to it is under way: the
        channel's last write was a service period earlier)."""
        if self.ram == "block":
            return memory.read_port(domain="sync")
        return memory.read_port(domain="comb")

    def _edges(self, m, *, ch, read_ch, valid, pair, pair_old, pair_b, f, first, high_time, count, arrival, rise, run_rise,
               event_time):
        """Stage C of a pair: its offsets from its train's arrival, the train's centre sum."""
        K, ow, sw = self.edge_pulses, self.offset_width, self.sum_width
        s = self.settings
        cp = Signal(range(K + 1), init=K)          # centre_pulses: 0 acts as 1, at most K
        m.d.sync += cp.eq(Mux(s.centre_pulses == 0, 1, Mux(s.centre_pulses > K, K, s.centre_pulses)))
        sum_w = self.memories["centre"].write_port()
        sum_rw = self._read_c(self.memories["centre"])
        m.d.comb += [sum_rw.addr.eq(read_ch), sum_w.addr.eq(ch)]
        # The pair's index: 0 for its train's first pulse, else the train's count before it:
        # the count read less one if that pulse came in an earlier presentation, the count
        # read if in this one. (A count saturated at 2**pulse_width - 1 is beyond K.)
        kb = len(cp)
        cp_m1 = Signal(kb)
        m.d.sync += cp_m1.eq(Mux(s.centre_pulses <= 1, 0, Mux(s.centre_pulses > K, K - 1, s.centre_pulses - 1)))
        index = Signal(range(K))
        m.d.comb += index.eq(Mux(first, 0, count[:len(index)] - pair_old))
        # index < cp: count - pair_old <= cp - 1, or count <= cp - 1 + pair_old.
        within = (count[kb:] == 0) & (count[:kb] <= Mux(pair_old, cp, cp_m1))
        taken = valid & pair & (first | within)
        # Offsets: the first pulse's rise is the arrival; a later pulse's train goes on, so
        # its arrival is the one kept. The fall's is the rise's plus the high time.
        rise_o, fall_o, pair_sum = Signal(ow), Signal(ow), Signal(ow + 1)
        m.d.comb += [rise_o.eq((Mux(pair_b, rise, run_rise) - arrival) & (~first).replicate(ow)),
                     fall_o.eq(rise_o + high_time), pair_sum.eq((rise_o << 1) + high_time)]
        centre = Signal(sw)
        m.d.comb += centre.eq((sum_rw.data & (~first).replicate(sw)) + pair_sum)
        m.d.comb += [sum_w.data.eq(centre), sum_w.en.eq(taken)]
        m.d.sync += [self.edge.eq(taken), self.edge_at.eq(event_time(f)), self.edge_index.eq(index),
                     self.edge_rise.eq(rise_o), self.edge_fall.eq(fall_o), self.centre_sum.eq(centre)]
