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


__all__ = ["TrainEngine", "ENGINE_STAGES", "ENGINE_LOOP"]

#: Pipeline stages: cycles from a presentation to its events out.
ENGINE_STAGES = 4

#: Stages from a presentation to the write-back (in stage C) of the state its channel's
#: next presentation reads first, in its stage A: the service period must be at least
#: this, so that the next presentation reads what the last one wrote.
ENGINE_LOOP = 3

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
    handled in :data:`ENGINE_STAGES` pipeline stages against that channel's state (level
    and run, the previous pulse's rise, the train: active, accepted, count, saturation,
    arrival),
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
    period_max + 3``; from then on a sticky flag, ``aged``, says the silence candidate is
    long past and no period can be in the window; another, ``passed``, that the candidate
    lay before the interval: it was due at the channel's last presentation and no pulse
    came since), the latest run's rise and the arrival in
    ``arrival_width`` bits (the rise becomes the arrival of a train its run starts; its
    difference with ``c`` is taken in ``lw`` bits, exact while the run is pending: at
    most ``min_high + period + 1`` cycles). Events carry the low ``event_width`` bits of the cycles they stand for,
    and the arrival its low ``arrival_width`` bits: the consumer lifts them (the latest
    time at or before the output's cycle with those bits, as ``tests/train_model.lift``
    does).

    *Schedule.* Four stages (:data:`ENGINE_STAGES`), each with at most one carry chain
    of ``lw`` bits or more in series and a few levels of logic (for iCE40 at 52.5 MHz):

    * Stage A, the presentation's cycle: its channel's state is read and each difference
      with the timestamp taken in one carry chain, from the timestamp less a setting
      registered a cycle ahead (``ahead``: the timestamp counts up by one a cycle): the
      pending run's pulse (``c - run_r - min_high - 1``), the silence candidate
      (``c - x0 - 2``, ``x0 = r_p + period_max + 1``), and for the period tests the pending
      run's period ``run_r - r_p`` and ``c - r_p - period_min``; the presentation's edges
      and the new run's pulse as offsets from ``e`` (``width`` bits).
    * Stage B: the interval is resolved with compares of the offsets (``ob`` bits: a cycle
      of the interval is ``0 .. period - 1`` before ``e``): which run pulses, where the
      silence lies, the quiet changes, the pair (which run falls after its pulse, whether
      its train is still active then); the period tests of both candidate rises side by
      side (``r - r_p`` in ``[period_min, period_max]``, as signs of differences; the new
      run's upper bound as ``r`` before ``x0``), the rise lifted to ``arrival_width`` bits.
    * Stage C: the flags, the run's rise and the pulse's rise are written back (the state
      a channel's next presentation reads first: so the service period must be at least
      :data:`ENGINE_LOOP`, three); the pulse's period test is picked, whether it extends the
      train decided and a new train's arrival written; the train's count and acceptance are
      read (``train``), and the pair's rise offset from the arrival (``offset_width``
      bits, one chain; 0 for a train's first pulse) and its high time ``F - r`` (a
      carry-save layer and one chain) made.
    * Stage D: the count, acceptance and saturation are updated and written back, the
      events registered with their cycles, and the pair's fall offset (the rise's plus the
      high time) and the centre sum (read, ``old + 2 rise + high time`` through one
      carry-save layer and one chain of ``sum_width`` bits, written back) made.

    With LUT RAM (xc3sa, no iCE40 timing to meet) the settings are subtracted in stage A
    combinationally (two chains in series, no registers ahead) and the rise is lifted in
    stage C (from its offset, not a register of ``arrival_width`` bits): fewer flip-flops,
    the same outcomes.

    So events are out :data:`ENGINE_STAGES` cycles after the presentation, at most
    ``period + 1 + ENGINE_STAGES`` cycles after the cycle they stand for (at most
    ``period + 3`` in fact for acceptances, ends and pairs: the earliest of an interval
    stands for ``s + 2``; ``period + 4`` for a quiet change, which can stand for ``s + 1``;
    ``tests/test_train_engine.py`` checks the bound). Every memory is written in the stage
    that reads it or later (flags, rises: read in A, written in C; arrival: read and
    written in C; train: read in C, written in D; centre: read and written in D), so a
    channel's next presentation, a service period later, reads what the last one wrote;
    there is one presentation a cycle when the period equals the channel count, so the
    datapath is pipelined, not stepped through one subtractor.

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
        ``next_channel`` (the front's next presentation), transparent for stage C's write
        at a service period of :data:`ENGINE_LOOP`, a later stage's at the stage before's
        channel; a memory read in two stages has two read ports (Yosys gives it a second
        block RAM). The outcomes are the same, cycle for cycle.
        ``"ff"``: no attribute, asynchronous reads (Yosys keeps a few channels' state in
        flip-flops behind read multiplexers; on xc3sa, 3 channels: 483 LUTs and 372
        flip-flops for the engine against 312 and 162).

    Members
    -------
    timestamp : In(timestamp_width)
        The free-running timestamp (whose low bits the front latches), counting up by one
        a cycle; only its low ``arrival_width`` bits are read.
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
    counted : Out(1), counted_at : Out(event_width), count : Out(pulse_width), count_saturated : Out(1)
        The count of ``event_channel``'s train changed in cycle ``counted_at`` (low bits) to
        ``count`` (with its saturation): at a pulse's ``p + 2`` (one more, or 1 for a new
        train), or, with no pulse in the presentation, at a silence's ``T + 1`` (0). The
        checker's ``pulses`` is the count of the cycle before (a register): a consumer
        that keeps the last such value has it at every cycle, delayed (the running count of
        an incomplete record).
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
        previous pulse aged, silence candidate passed, train active, quiet), written at
        every presentation in stage C; ``train`` (accepted, count, saturated), at every
        presentation in stage D; ``run_rise``, at a new run; ``pulse_rise``, at a pulse;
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
        if period < max(channels, ENGINE_LOOP):
            raise ValueError(f"the engine needs a service period of at least {max(channels, ENGINE_LOOP)} "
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
        self.flags = data.StructLayout({"level": 1, "pulsed": 1, "aged": 1, "passed": 1, "active": 1,
                                        **({"quiet": 1} if quiet else {})})
        self.train = data.StructLayout({"accepted": 1, "count": pulse_width, "saturated": 1})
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
            "train":      Memory(shape=self.train, depth=channels, init=[], attrs=style),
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
            "counted":    Out(1),
            "counted_at": Out(self.event_width),
            "count":      Out(pulse_width),
            "count_saturated": Out(1),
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
        # Bits of the offsets from e compared in stage B: a cycle of the interval is
        # 0 .. period - 1 before e, and an offset counts in a compare only when it is due
        # (in the interval).
        ob = (period - 1).bit_length()
        top = (1 << cw) - 1
        for name, memory in self.memories.items():
            m.submodules[name] = memory
        flags, run_rise, pulse_rise, arrivals, trains = (self.memories[name] for name in
                                                         ("flags", "run_rise", "pulse_rise", "arrival", "train"))
        flags_w, run_w, pulse_w, arrival_w, train_w = (memory.write_port() for memory in
                                                       (flags, run_rise, pulse_rise, arrivals, trains))
        flags_a, run_a = self._read_a(flags, flags_w), self._read_a(run_rise, run_w)
        pulse_a = self._read_a(pulse_rise, pulse_w)
        run_c, arrival_c, train_c = self._read_later(run_rise), self._read_later(arrivals), self._read_later(trains)
        ts = self.timestamp

        def reg(name, shape=1, value=None):
            """A register of a stage, named (for the timing reports)."""
            r = Signal(shape, name=name)
            if value is not None:
                m.d.sync += r.eq(value)
            return r

        # The settings, registered (0 acts as 1 for min_high and pulses_required).
        s = self.settings
        mh_next = Mux(s.min_high == 0, 1, s.min_high)
        mh, required_m1, required_is1 = Signal(pw, init=1), Signal(cw), Signal(init=1)
        pmin, pmax = Signal(pw, name="pmin"), Signal(pw, name="pmax")
        m.d.sync += [mh.eq(mh_next),
                     required_m1.eq(Mux(s.pulses_required == 0, 0, s.pulses_required - 1)),
                     required_is1.eq(s.pulses_required <= 1),
                     pmin.eq(s.period_min), pmax.eq(s.period_max)]
        if self.edge_pulses:
            # centre_pulses (0 acts as 1, at most K), and less one.
            K = self.edge_pulses
            cp = Signal(range(K + 1), init=K)
            cp_m1 = Signal(len(cp))
            m.d.sync += [cp.eq(Mux(s.centre_pulses == 0, 1, Mux(s.centre_pulses > K, K, s.centre_pulses))),
                         cp_m1.eq(Mux(s.centre_pulses <= 1, 0, Mux(s.centre_pulses > K, K - 1, s.centre_pulses - 1)))]
        # The timestamp less a setting: with block RAM (iCE40) registered a cycle ahead (the
        # timestamp counts up by one a cycle), so that stage A subtracts the state from it
        # in one carry chain; with LUT RAM (xc3sa) combinational, two chains in series.
        pipelined = self.ram == "block"
        def ahead(name, less_next, less):
            if pipelined:
                return reg(name, lw, ts[:lw] + 1 - less_next)
            return (ts[:lw] - less)[:lw]
        t_pa = ahead("t_pa", mh_next + 1, mh + 1)                              # c - mh - 1
        t_xc = ahead("t_xc", s.period_max + 3, pmax + 3)                       # c - period_max - 3
        t_min = ahead("t_min", s.period_min, pmin)                             # c - period_min

        # --- Stage A: the channel's state; the differences with now (= c) ----------------
        st = flags_a.data
        m.d.comb += [port.addr.eq(self.next_channel if self.ram == "block" else self.channel)
                     for port in (flags_a, run_a, pulse_a)]
        # The edges as offsets from e = c - 2 (in [0, period - 1]), and the rise's from c.
        rise_c = (ts[:w] - self.rise)[:w]
        # The pending run's pulse p_a = run_r + mh - 1 as an offset from e:
        # e - p_a = c - run_r - mh - 1 (lw bits; c - run_r is at most mh + period + 1 while
        # the run is pending).
        run_r, r_p = run_a.data[:lw], pulse_a.data
        pa = (t_pa - run_r)[:lw]
        # The silence candidate x0 = r_p + period_max + 1 (S - 1), from c: xc = c - x0 - 2,
        # its offset from e. Valid (lw bits) until the previous pulse is older than about
        # 2**pw + period_max: then `aged` (sticky) says x0 is long past. It lies before
        # s = e - period + 1 iff it was due at the channel's last presentation (at most its
        # e = s - 1) and no pulse came since (which moves it after e: period_max >=
        # min_high + period): the flag `passed` (sticky, as xc grows).
        xc = (t_xc - r_p)[:lw]
        aged = st.aged | (~xc[lw - 1] & xc[lw - 2])             # c - x0 - 2 >= 2**pw
        passed = st.passed
        # The new run's pulse p_b = r + mh - 1: e - p_b = (c - r) + ~mh, due when mh is
        # small enough and that is not negative.
        pb = _minus_one_more(rise_c, mh[:w + 1], w + 2)       # signed
        a_valid, a_ch = reg("a_valid", 1, self.present), reg("a_ch", range(self.channels), self.channel)
        a_level, a_pulsed, a_active = reg("a_level", 1, st.level), reg("a_pulsed", 1, st.pulsed), \
            reg("a_active", 1, st.active)
        a_quiet = reg("a_quiet", 1, st.quiet if self.quiet else 0)
        a_fell, a_high = reg("a_fell", 1, self.fell), reg("a_high", 1, self.high)
        # A run pending since before the interval; a new run from the rise (after the fall
        # if the level was high), ended by a fall after it (only when the level was low
        # before). (Registered here, from the flags read and the presentation.)
        a_on_a = reg("a_on_a", 1, st.level & ~st.pulsed)
        a_new_b = reg("a_new_b", 1, self.rose & (~st.level | self.fall_first))
        a_b_falls = reg("a_b_falls", 1, ~st.level & self.fell & ~self.fall_first)
        a_r, a_r_c = reg("a_r", ob, rise_c - 2), reg("a_r_c", w, rise_c)
        a_f = reg("a_f", ob, ts[:w] - 2 - self.fall)
        a_pa_due, a_pa = reg("a_pa_due", 1, ~_signed(pa)), reg("a_pa", ob, pa[:ob])
        a_pb_due, a_pb = reg("a_pb_due", 1, (mh[w + 1:] == 0) & ~_signed(pb)), reg("a_pb", ob, pb[:ob])
        # The compares of the presentation's own offsets (of 2 bits, one LUT4; else the
        # front's width, stage B's compares' as signs of differences).
        def gt(a, b):
            if ob <= 2:
                return a > b
            return _signed((b - a)[:ob + 1])
        f_o, r_o = (ts[:w] - 2 - self.fall)[:ob], (rise_c - 2)[:ob]
        a_pb_gt_f, a_f_gt_r = reg("a_pb_gt_f", 1, gt(pb[:ob], f_o)), reg("a_f_gt_r", 1, gt(f_o, r_o))
        # x = max(x0, s), due if at most e
        # (As gates, not a multiplexer that Yosys would make a flip-flop's synchronous reset,
        # a level more.)
        a_x_due = reg("a_x_due", 1, passed | ~_signed(xc))
        a_x = reg("a_x", ob, (xc[:ob] & ~passed.replicate(ob)) | (Const(period - 1, ob) & passed.replicate(ob)))
        a_aged = reg("a_aged", 1, aged)
        # The period tests' operands: the pending run's period run_r - r_p; for the new
        # run's, r - r_p >= period_min: c - r_p - period_min less c - r, in stage B (and
        # r - r_p <= period_max: r before x0).
        a_period_a = reg("a_period_a", lw, run_r - r_p)
        a_lo = reg("a_lo", lw, t_min - r_p)

        # --- Stage B: the runs of the interval, the pulse and the silence -----------------
        # Offsets from e: a larger offset is an earlier cycle; "due" is at most e. (A compare
        # of 2-bit offsets is one LUT4; wider ones as the sign of a difference, a carry
        # chain: Yosys would map them to wider LUT trees, 56 LUTs more at 16 channels.)
        x_gt_pa, x_gt_pb, x_gt_f, x_gt_r = gt(a_x, a_pa), gt(a_x, a_pb), gt(a_x, a_f), gt(a_x, a_r)
        f_gt_r, pa_gt_f, pb_gt_f = a_f_gt_r, gt(a_pa, a_f), a_pb_gt_f

        on_a, new_b, b_falls = a_on_a, a_new_b, a_b_falls
        a_pulse = on_a & a_pa_due & (~a_fell | pa_gt_f)         # still high at p_a
        fall_a = on_a & a_fell & ~(a_pa_due & pa_gt_f)          # it ends, not a pulse
        b_pulse = new_b & a_pb_due & (~b_falls | pb_gt_f)
        fall_b = b_falls & ~(new_b & a_pb_due & pb_gt_f)
        # The silence: from x = max(x0, s), the first cycle not pending. At most one run is
        # pending at x: the pending one if x lies before its end (its pulse or its fall),
        # or the new one if x lies from its rise to before its end (the pending one ended
        # before the new one rose). Then the silence comes at that run's fall if it ends
        # without a pulse (a fall; no pulse can come before it), and not in this interval
        # if it pulses (the pulse restarts the count) or stays pending. Otherwise it comes
        # at x, unless a pulse came before x (`silent`: the silence if the train is active).
        x_before_pa = a_x_due & (~a_pa_due | x_gt_pa)
        x_before_pb = a_x_due & (~a_pb_due | x_gt_pb)
        x_before_f = a_x_due & x_gt_f
        defer_a = on_a & x_before_pa & (~a_fell | x_before_f)
        defer_b = new_b & ~(a_x_due & x_gt_r) & x_before_pb & (~b_falls | x_before_f)
        pulse_any = a_pulse | b_pulse
        pulse_o = Mux(a_pulse, a_pa, a_pb)
        at_x = a_x_due & (~pulse_any | Mux(a_pulse, x_before_pa, x_before_pb))
        silent = Mux(defer_a, fall_a, Mux(defer_b, fall_b, at_x))
        silence_o = Mux(defer_a | defer_b, a_f, a_x)             # T - 1
        # The period tests, of both candidates side by side (the pulse's is picked in stage
        # C): the pending run's period, and the new run's r - r_p = (c - r_p) - (c - r), in
        # [period_min, period_max], the previous pulse not aged.
        # (Compares as the signs of differences one bit wider: carry chains.)
        ok_a = ~a_aged & ~_signed((a_period_a - pmin)[:lw + 1]) & _signed(_minus_one_more(a_period_a, pmax, lw + 1))
        # (The new run's rise r lies in the interval: it is before x0 if x0 is not due, or
        # if x = x0 (not passed) is later; x = s (passed) is not later.)
        ok_b = ~a_aged & ~_signed((a_lo - a_r_c)[:lw]) & (~a_x_due | gt(a_r, a_x))

        # A pulse falls in the interval (at a_f): the pending run's after its pulse here, the
        # new run's after its pulse, or a run that pulsed before, whose train is still active
        # at its fall (the silence, at x + 1, comes after it). At most one a presentation.
        pair_new = (on_a & a_pulse & a_fell) | (b_pulse & b_falls)
        pair_old = a_level & a_pulsed & a_fell & a_active & ~x_before_f

        b_valid, b_ch = reg("b_valid", 1, a_valid), reg("b_ch", range(self.channels), a_ch)
        b_pulse_on, b_from_a, b_new = reg("b_pulse_on", 1, pulse_any), reg("b_from_a", 1, a_pulse), \
            reg("b_new", 1, b_pulse)
        b_pulse_o = reg("b_pulse_o", ob, pulse_o)
        b_silent, b_x_due = reg("b_silent", 1, silent), reg("b_x_due", 1, a_x_due)
        b_x = reg("b_x", ob, silence_o)
        b_aged, b_high, b_rose = reg("b_aged", 1, a_aged), reg("b_high", 1, a_high), reg("b_rose", 1, new_b)
        b_pulsed, b_active = reg("b_pulsed", 1, a_pulsed), reg("b_active", 1, a_active)
        b_ok_a, b_ok_b = reg("b_ok_a", 1, ok_a), reg("b_ok_b", 1, ok_b)
        # The rise, lifted: r = (c + 1) - 1 - (c - r) (block RAM: here, registered; LUT RAM:
        # in stage C, r = (c + 2) - 2 - (c - r)).
        if pipelined:
            b_rise = reg("b_rise", aw, _minus_one_more(ts[:aw], a_r_c, aw))
        else:
            b_rise = (ts[:aw] - 2 - reg("b_r_c", w, a_r_c))[:aw]
        # For the pair: which it is, and its fall's offset from e, plus 3.
        b_pair, b_pair_old, b_pair_b, b_f3 = Signal(), Signal(), Signal(), Signal(ob + 2)
        if self.edge_pulses:
            pair_b = b_pulse & b_falls
            b_pair, b_pair_old, b_pair_b = reg("b_pair", 1, pair_new | pair_old), \
                reg("b_pair_old", 1, pair_old), reg("b_pair_b", 1, pair_b)
            b_f3 = reg("b_f3", ob + 2, a_f + 3)

        # Quiet (the checker's train.quiet): cycle u + 1 is quiet if u >= x0 and u is not
        # pending (nor a pulse's cycle); `quiet` in the state is that of cycle s (if no run
        # is pending at s). In an interval (at most one rise and one fall) it can start at x
        # (not pending there, before any run of the interval; not quiet at s), end at the
        # rise's r + 1 (if quiet before it), and start at a pending run's fall (a glitch; at
        # max(f, x0), if due): before the rise if that run is the one pending at s (then it
        # ends after), else (the new run's) after the end, a *restart*.
        b_q_start, b_q_end, b_q_restart, b_q_new = Signal(), Signal(), Signal(), Signal()
        b_q_start_o, b_q_restart_o = Signal(ob), Signal(ob)
        if self.quiet:
            c1 = ~a_quiet & a_x_due & ~on_a & (~new_b | x_gt_r)
            x_lt_f = gt(a_f, a_x)
            c2_o = Mux(x_lt_f, a_x, a_f)                         # max(f, x0): from f on not pending
            c2a = fall_a & a_x_due & (~new_b | Mux(x_lt_f, x_gt_r, f_gt_r))
            c2b = fall_b & a_x_due
            end = new_b & Mux(on_a, c2a, a_quiet | c1)
            # (While a run is pending at e the new flag is a don't-care: it is read only when
            # no run is pending at s.)
            n_quiet = ~pulse_any & Mux(fall_a | fall_b, a_x_due, a_quiet | c1)
            b_q_start, b_q_start_o = reg("b_q_start", 1, c1 | c2a), reg("b_q_start_o", ob, Mux(c1, a_x, c2_o))
            b_q_end, b_q_restart = reg("b_q_end", 1, end), reg("b_q_restart", 1, c2b)
            b_q_restart_o, b_q_new = reg("b_q_restart_o", ob, c2_o), reg("b_q_new", 1, n_quiet)

        # --- Stage C: the state written back, the train's start -------------------------
        m.d.comb += [port.addr.eq(b_ch) for port in (flags_w, run_w, pulse_w, arrival_w)]
        m.d.comb += [port.addr.eq(a_ch if self.ram == "block" else b_ch) for port in (run_c, arrival_c, train_c)]
        silence = b_active & b_silent
        prise = Mux(b_from_a, run_c.data, b_rise)               # the pulse's rise
        new = Signal(self.flags)
        m.d.comb += [new.level.eq(b_high), new.pulsed.eq(Mux(b_rose, b_new, b_pulsed | (b_pulse_on & ~b_new))),
                     new.aged.eq(b_aged & ~b_pulse_on), new.passed.eq(b_x_due & ~b_pulse_on),
                     new.active.eq((b_active & ~silence) | b_pulse_on)]
        if self.quiet:
            m.d.comb += new.quiet.eq(b_q_new)
        m.d.comb += [flags_w.data.eq(new), flags_w.en.eq(b_valid),
                     run_w.data.eq(b_rise), run_w.en.eq(b_valid & b_rose),
                     pulse_w.data.eq(prise[:lw]), pulse_w.en.eq(b_valid & b_pulse_on)]
        # The train: a silence ends it (and a pulse after it starts one); a pulse extends
        # it if its period is in the window, else starts one (its arrival written here).
        ok = Mux(b_from_a, b_ok_a, b_ok_b)
        active1 = b_active & ~silence
        extends = active1 & ok
        start = b_pulse_on & ~extends
        m.d.comb += [arrival_w.data.eq(prise), arrival_w.en.eq(b_valid & start)]
        tr = train_c.data
        c_valid, c_ch = reg("c_valid", 1, b_valid), reg("c_ch", range(self.channels), b_ch)
        c_pulse_on, c_silence = reg("c_pulse_on", 1, b_pulse_on), reg("c_silence", 1, silence)
        c_extends, c_start, c_active1 = reg("c_extends", 1, extends), reg("c_start", 1, start), \
            reg("c_active1", 1, active1)
        c_count, c_accepted, c_saturated = reg("c_count", cw, tr.count), reg("c_accepted", 1, tr.accepted), \
            reg("c_saturated", 1, tr.saturated)
        c_full, c_reached = reg("c_full", 1, tr.count == top), reg("c_reached", 1, tr.count >= required_m1)
        c_arrival = reg("c_arrival", aw, Mux(extends, arrival_c.data, prise))
        c_pulse_o = reg("c_pulse_o", ob, b_pulse_o)
        c_end_o = reg("c_end_o", ob, Mux(silence, b_x, b_pulse_o))      # T - 1 or p, from e
        c_q_start, c_q_end, c_q_restart = Signal(), Signal(), Signal()
        c_q_start_o, c_q_restart_o, c_q_end_at = Signal(ob), Signal(ob), Signal(ew)
        if self.quiet:
            c_q_start, c_q_start_o = reg("c_q_start", 1, b_valid & b_q_start), reg("c_q_start_o", ob, b_q_start_o)
            c_q_end, c_q_end_at = reg("c_q_end", 1, b_valid & b_q_end), reg("c_q_end_at", ew, b_rise[:ew] + 1)
            c_q_restart = reg("c_q_restart", 1, b_valid & b_q_restart)
            c_q_restart_o = reg("c_q_restart_o", ob, b_q_restart_o)
        if self.edge_pulses:
            # The pair's pulse is its train's first: the count is 1 (a pulse of an earlier
            # presentation), or it does not extend the train. (A silence before the pulse
            # needs no term: the pulse's run then rose after x0 = r_p + period_max + 1, else
            # it would have deferred the silence, so its period is out of the window.) Its
            # rise's offset from the arrival (the train's, unless the pulse is its first).
            c_pair, c_pair_old = reg("c_pair", 1, b_pair), reg("c_pair_old", 1, b_pair_old)
            c_f3 = reg("c_f3", ob + 2, b_f3)
            # The pulse's rise (the new run's, or the run's before the interval) and its
            # high time F - r (at most period_max + 1), F = e - f = (c + 2) - 4 - f:
            # now + ~(f + 3) + ~r + 1, three operands through a carry-save layer.
            r_pair = Mux(b_pair_b, b_rise, run_c.data)
            hx, hy, hz = Signal(pw + 1), Signal(pw + 1), Signal(pw + 1)
            m.d.comb += [hx.eq(ts), hy.eq(~Cat(b_f3, Const(0, pw + 1))), hz.eq(~r_pair)]
            c_high_time = reg("c_high_time", pw + 1,
                              (hx ^ hy ^ hz) + Cat(Const(1, 1), (hx & hy) | (hx & hz) | (hy & hz)))
            c_first = reg("c_first", 1, Mux(b_pair_old, tr.count == 1, ~(b_active & ok)))
            # Among the first centre_pulses of the train, unless its first: index < cp, the
            # index count - pair_old, i.e. count <= cp - 1 + pair_old.
            kb = len(cp)
            c_within = reg("c_within", 1, (tr.count[kb:] == 0) & (tr.count[:kb] <= Mux(b_pair_old, cp, cp_m1)))
            c_raw = reg("c_raw", self.offset_width, r_pair - arrival_c.data)

        # --- Stage D: the train's count and acceptance, the events -----------------------
        m.d.comb += train_w.addr.eq(c_ch)
        grow = c_pulse_on & c_extends
        accept_grown = grow & ~c_accepted & c_reached
        accept = accept_grown | (c_start & required_is1)
        ended = (c_silence | (c_start & c_active1)) & c_accepted
        # The count: kept while the train goes on, one more at a pulse (from 0 at a start)
        # unless saturated; one masked increment, no multiplexer around it.
        keep = c_active1 & ~c_start
        n_train = Signal(self.train)
        m.d.comb += [n_train.count.eq(((c_count & keep.replicate(cw)) + (c_pulse_on & ~(grow & c_full)))[:cw]),
                     n_train.saturated.eq(~c_start & (c_saturated | (grow & c_full))),
                     n_train.accepted.eq(Mux(c_start, required_is1, (c_accepted & c_active1) | accept_grown)),
                     train_w.data.eq(n_train), train_w.en.eq(c_valid)]

        # The events' cycles: p + 2 and T + 1 = (T - 1) + 2, from offsets o from e = now - 5:
        # e - o + 2 = now - 3 - o.
        def event_time(o):
            return (ts[:ew] - 3 - o)[:ew]
        m.d.sync += [self.event_channel.eq(c_ch),
                     self.accept.eq(c_valid & accept), self.accept_at.eq(event_time(c_pulse_o)),
                     self.arrival.eq(c_arrival),
                     self.ended.eq(c_valid & ended), self.ended_at.eq(event_time(c_end_o)),
                     self.pulses.eq(c_count), self.saturated.eq(c_saturated),
                     # (A pulse's p + 2 if there is one, else the silence's T + 1.)
                     self.counted.eq(c_valid & (c_pulse_on | c_silence)),
                     self.counted_at.eq(event_time(Mux(c_pulse_on, c_pulse_o, c_end_o))),
                     self.count.eq(n_train.count), self.count_saturated.eq(n_train.saturated)]
        if self.quiet:
            # The first cycle of the new level: e - o + 1 = now - 4 - o; a rise's end r + 1.
            def quiet_time(o):
                return (ts[:ew] - 4 - o)[:ew]
            m.d.sync += [self.quiet_start.eq(c_q_start), self.quiet_start_at.eq(quiet_time(c_q_start_o)),
                         self.quiet_end.eq(c_q_end), self.quiet_end_at.eq(c_q_end_at),
                         self.quiet_restart.eq(c_q_restart), self.quiet_restart_at.eq(quiet_time(c_q_restart_o))]
        if self.edge_pulses:
            self._edges(m, ch=c_ch, read_ch=b_ch if self.ram == "block" else c_ch, valid=c_valid, pair=c_pair,
                        pair_old=c_pair_old, f3=c_f3, first=c_first, within=c_within, high_time=c_high_time,
                        count=c_count, raw=c_raw)
        return m

    def _read_a(self, memory, write_port):
        """Stage A's read port: asynchronous at the presentation's channel, or (block RAM)
        synchronous at the next presentation's, a cycle ahead; with a service period of
        :data:`ENGINE_LOOP` transparent for stage C's write (the channel's last
        presentation writes its state in the cycle its next one's read is issued: a bypass
        register and multiplexer), else it never collides with its channel's write."""
        if self.ram == "block":
            collides = self.period == ENGINE_LOOP
            return memory.read_port(domain="sync", transparent_for=(write_port,) if collides else ())
        return memory.read_port(domain="comb")

    def _read_later(self, memory):
        """A later stage's read port (C or D), at that stage's channel: asynchronous, or
        (block RAM) synchronous at the stage before's channel, a cycle ahead. It never
        collides with its channel's write: the memories read here are written in the stage
        that reads them or the one after, and the channel's last presentation was a service
        period (at least :data:`ENGINE_LOOP` cycles) earlier, its write before the read is
        issued."""
        if self.ram == "block":
            return memory.read_port(domain="sync")
        return memory.read_port(domain="comb")

    def _edges(self, m, *, ch, read_ch, valid, pair, pair_old, f3, first, within, high_time, count, raw):
        """Stage D of a pair: its offsets from its train's arrival, the train's centre sum."""
        K, ow, sw = self.edge_pulses, self.offset_width, self.sum_width
        sum_w = self.memories["centre"].write_port()
        sum_rw = self._read_later(self.memories["centre"])
        m.d.comb += [sum_rw.addr.eq(read_ch), sum_w.addr.eq(ch)]
        # The pair's index: 0 for its train's first pulse, else the train's count before it:
        # the count read less one if that pulse came in an earlier presentation, the count
        # read if in this one. (A count saturated at 2**pulse_width - 1 is beyond K.)
        index = Signal(range(K))
        m.d.comb += index.eq(Mux(first, 0, count[:len(index)] - pair_old))
        taken = valid & pair & (first | within)
        # Offsets: the first pulse's rise is the arrival; a later pulse's train goes on, so
        # its arrival is the one kept. The fall's is the rise's plus the high time.
        rise_o, fall_o = Signal(ow), Signal(ow)
        m.d.comb += [rise_o.eq(raw & (~first).replicate(ow)), fall_o.eq(rise_o + high_time)]
        # The new sum, old + 2 rise_o + high time (the old one 0 at the train's first pair):
        # three operands through one carry-save layer and one carry chain.
        x, y, z = Signal(sw), Signal(sw), Signal(sw)
        m.d.comb += [x.eq(sum_rw.data & (~first).replicate(sw)), y.eq(rise_o << 1), z.eq(high_time)]
        centre = Signal(sw)
        m.d.comb += centre.eq((x ^ y ^ z) + (((x & y) | (x & z) | (y & z)) << 1))
        m.d.comb += [sum_w.data.eq(centre), sum_w.en.eq(taken)]
        # F + 2 = e - f + 2 = now - 3 - f.
        edge_at = (self.timestamp[:self.event_width] - f3)[:self.event_width]
        m.d.sync += [self.edge.eq(taken), self.edge_at.eq(edge_at), self.edge_index.eq(index),
                     self.edge_rise.eq(rise_o), self.edge_fall.eq(fall_o), self.centre_sum.eq(centre)]
