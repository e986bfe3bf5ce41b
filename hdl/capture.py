"""The capture unit: turns the acceptances of N US checkers into measures (seed 002 §4, seed 000 §4–5.2)."""

from amaranth import Array, Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .arith import SplitIncrement, add, at_least, extend, sign_of_sum
from .fsm import OneHotFSM
from .settings import Mode, group_layout
from .us_checker import TrainSignature


__all__ = ["Mode", "MeasureSignature", "MeasureTimer", "FrontEnd", "ChannelBook", "FirstChannel", "Result",
           "Capture"]


class MeasureSignature(wiring.Signature):
    """A closed measure, as the capture unit presents it.

    Every member but ``done`` holds its value from the cycle of ``done`` until the next one.

    Members
    -------
    done : Out(1)
        Strobe, one cycle: a new measure is presented.
    mode : Out(Mode)
        The :class:`~hdl.settings.Mode` the measure was taken in.
    valid : Out(channels)
        Bit k is set if channel k was registered in the measure.
    first : Out(range(channels))
        Index of the registered channel whose arrival came first (lowest index on a tie);
        0 when no channel was registered.
    t_first : Out(timestamp_width)
        Timestamp of the first arrival (in TOA mode with no arrival: of the trigger).
    delay : Out(signed(delay_width)).array(channels)
        Arrival of channel k, cycles, "later minus reference": in DTOA mode the reference is
        channel 0 (or, if channel 0 is missing, the first channel); in TOA mode it is the
        trigger. 0 for a channel that is not valid.
    pulses : Out(pulse_width).array(channels)
        Pulse count of each registered channel's burst; 0 for a channel that is not valid.
    timeout : Out(1)
        The window closed with channels missing (``valid`` is not all ones).
    rejected : Out(1)
        A channel was accepted in the window but its arrival was more than the window away
        from the opening one (or, in TOA mode, before the trigger); it is not valid.
    incomplete : Out(1)
        A registered channel's burst had not ended when the guard time ran out: its pulse
        count is the count so far.
    saturated : Out(1)
        A registered channel's pulse count saturated.
    """

    @classmethod
    def of(cls, params):
        """The signature for a :class:`~hdl.params.ReceiveParams`."""
        return cls(channels=params.channels, timestamp_width=params.timestamp_width,
                   delay_width=params.delay_width, pulse_width=params.pulse_width)

    def __init__(self, *, channels, timestamp_width, delay_width, pulse_width):
        super().__init__({
            "done":       Out(1),
            "mode":       Out(Mode),
            "valid":      Out(channels),
            "first":      Out(range(channels)),
            "t_first":    Out(timestamp_width),
            "delay":      Out(signed(delay_width)).array(channels),
            "pulses":     Out(pulse_width).array(channels),
            "timeout":    Out(1),
            "rejected":   Out(1),
            "incomplete": Out(1),
            "saturated":  Out(1),
        })


class MeasureTimer(wiring.Component):
    """Cycles since a restart, compared with a limit: the window and the guard time.

    ``count`` is ``start`` in the cycle after ``restart`` is last high, and grows by one a
    cycle from there (saturating above every limit). ``within`` is ``count <= limit`` and
    ``reached`` is ``count >= limit``, for the count of the current cycle. A change of the
    limit applies to a running count too, two cycles after it is presented.

    For timing (see :mod:`hdl.arith`), the limit is first copied into a register beside
    the compares (``limit_q``, also given complemented as ``limit_n`` for other compares
    against it), and each compare is made on the previous cycle's count (the count steps
    by one: ``count + 1 >= limit`` is ``count >= limit - 1``) into a flip-flop of its own;
    the first cycle of a count takes its tests from the limit alone.

    Parameters
    ----------
    width : int
        Width of the limit, bits.
    start : 0 or 1
        Count in the first cycle after a restart.

    Members
    -------
    restart : In(1)
    limit : In(width)
    within, reached : Out(1)
    limit_q, limit_n : Out(width)
        The registered limit, and its complement.
    """

    def __init__(self, width, *, start):
        if start not in (0, 1):
            raise ValueError(f"a timer starts at 0 or 1, not {start!r}")
        self.width, self.start = width, start
        top = (1 << width) - 1
        super().__init__({
            "restart": In(1),
            "limit":   In(width, init=top),
            "within":  Out(1),
            "reached": Out(1),
            "limit_q": Out(width, init=top),
            "limit_n": Out(width),
        })

    def elaborate(self, platform):
        m = Module()
        w = self.width
        # The derived values start at 0 (the longest limit): an iCE40 flip-flop that starts
        # at 1 costs an inverter LUT, here in front of a carry chain.
        limit_m1_n, zero, one = Signal(w), Signal(), Signal()      # ~(limit - 1)
        m.d.sync += [self.limit_q.eq(self.limit), self.limit_n.eq(~self.limit_q),
                     limit_m1_n.eq(~(self.limit_q - 1)[:w]), zero.eq(self.limit_q == 0),
                     one.eq(self.limit_q == 1)]

        count = Signal(w + 1)       # the top bit is the saturation
        counter = SplitIncrement(count)
        with m.If(self.restart):
            counter.load(m, self.start)
        with m.Elif(~count[w]):
            counter.step(m)

        first = Signal()            # the count is at its first cycle
        next_within, next_reached = Signal(), Signal()
        m.d.sync += [first.eq(self.restart),
                     next_within.eq(~at_least(count, self.limit_n)),     # count + 1 <= limit
                     next_reached.eq(at_least(count, limit_m1_n))]       # count + 1 >= limit
        if self.start:
            m.d.comb += [self.within.eq(Mux(first, ~zero, next_within)),
                         self.reached.eq(zero | Mux(first, one, next_reached))]
        else:
            m.d.comb += [self.within.eq(first | next_within),
                         self.reached.eq(zero | (~first & next_reached))]
        return m


class FrontEnd(wiring.Component):
    """The capture unit's front end: acceptances in, one registered arrival a cycle out.

    Stage A registers each channel's acceptance (of an armed channel, unless the measure is
    being abandoned) and its arrival. While ``run`` (the measure is open), a channel
    accepted within the window (``window_ok``) is *taken*, once per measure, and waits
    (while ``clear``, ``take`` takes stage A's acceptances: the opening ones); stage B picks the lowest-index waiting
    channel, one a cycle; stage C subtracts the anchor (one shared subtractor); stage D
    checks that the offset lies in ``[-window, window]`` (``[0, window]`` in TOA mode); the
    caller registers the channel on ``hit`` or flags the measure rejected on ``miss``.
    Every channel goes through the same stages, so the extra cycles change no difference.
    ``clear`` (while idle) empties the stages. A taken channel's arrival is kept (stage A
    may already hold its next acceptance).

    Members
    -------
    accept, armed : In(channels)
    arrival : In(timestamp_width).array(channels)
    abort, run, clear, take, toa, window_ok : In(1)
    anchor : In(timestamp_width)
    window, window_n : In(window_width)
        The window, registered, and its complement.
    acc_q : Out(channels)
        Stage A's acceptances.
    opener : Out(timestamp_width)
        Stage A's arrival of the lowest-index accepting channel.
    incoming : Out(channels)
        Channels accepted now within the window and not yet taken.
    in_flight : Out(1)
        A taken channel has not left stage D.
    hit, miss : Out(1)
        Stage D holds a channel whose offset is in range, or out of it (while ``run``).
    sel : Out(range(channels))
    rel : Out(signed(window_width + 1))
        Stage D's channel and its offset from the anchor.
    """

    def __init__(self, *, channels, timestamp_width, window_width):
        self.channels, self.timestamp_width, self.window_width = channels, timestamp_width, window_width
        super().__init__({
            "accept":    In(channels),
            "armed":     In(channels),
            "arrival":   In(timestamp_width).array(channels),
            "abort":     In(1),
            "run":       In(1),
            "clear":     In(1),
            "take":      In(1),
            "toa":       In(1),
            "window_ok": In(1),
            "anchor":    In(timestamp_width),
            "window":    In(window_width),
            "window_n":  In(window_width),
            "acc_q":     Out(channels),
            "opener":    Out(timestamp_width),
            "incoming":  Out(channels),
            "in_flight": Out(1),
            "hit":       Out(1),
            "miss":      Out(1),
            "sel":       Out(range(channels)),
            "rel":       Out(signed(window_width + 1)),
        })

    def elaborate(self, platform):
        m = Module()
        n, tw, rw = self.channels, self.timestamp_width, self.window_width + 1
        acc_q = self.acc_q
        arr_q = Array(Signal(tw, name=f"arr_q{k}") for k in range(n))
        m.d.sync += acc_q.eq(self.accept & self.armed & ~self.abort.replicate(n))
        for k in range(n):
            with m.If(self.accept[k]):
                m.d.sync += arr_q[k].eq(self.arrival[k])
        for k in reversed(range(n)):
            with m.If(acc_q[k]):
                m.d.comb += self.opener.eq(arr_q[k])

        taken, pend = Signal(n), Signal(n)
        arrv = Array(Signal(tw, name=f"arrv{k}") for k in range(n))
        for k in range(n):
            with m.If(~taken[k]):
                m.d.sync += arrv[k].eq(arr_q[k])
        # The range check's lower addend: low >= -window is low + window >= 0 (low >= 0 in
        # TOA mode).
        lower_add = Signal(rw + 1)
        m.d.sync += lower_add.eq(Mux(self.toa, 0, self.window))

        valid_b, sel_b, arr_b_n = Signal(), Signal(range(n)), Signal(tw)   # arr_b_n: ~arrival
        valid_c, sel_c, diff_c = Signal(), Signal(range(n)), Signal(tw)
        valid_d, zeros_d, ones_d, above_d, below_d = Signal(), Signal(), Signal(), Signal(), Signal()
        m.d.comb += [self.incoming.eq(acc_q & ~taken & self.window_ok.replicate(n)),
                     self.in_flight.eq(pend.any() | valid_b | valid_c | valid_d)]
        in_range = (zeros_d | ones_d) & above_d & below_d
        m.d.comb += [self.hit.eq(self.run & valid_d & in_range), self.miss.eq(self.run & valid_d & ~in_range)]

        with m.If(self.clear):
            m.d.sync += [taken.eq(0), pend.eq(0), valid_b.eq(0), valid_c.eq(0), valid_d.eq(0)]
            with m.If(self.take):
                m.d.sync += [pend.eq(acc_q), taken.eq(acc_q)]
        with m.If(self.run):
            for k in range(n):
                with m.If(self.incoming[k]):
                    m.d.sync += [pend.bit_select(k, 1).eq(1), taken.bit_select(k, 1).eq(1)]
            m.d.sync += valid_b.eq(0)
            for k in reversed(range(n)):
                with m.If(pend[k] & ~(pend & ((1 << k) - 1)).any()):
                    m.d.sync += [valid_b.eq(1), sel_b.eq(k), arr_b_n.eq(~arrv[k]),
                                 pend.bit_select(k, 1).eq(0)]
            # ~(~x + a) = x - a
            m.d.sync += [valid_c.eq(valid_b), sel_c.eq(sel_b), diff_c.eq(~add(arr_b_n, self.anchor, tw))]
            # The difference is modular: it is in range if its high bits are a sign
            # extension and a narrow compare says so. The bounds are additions with
            # registered addends: low + lower_add >= 0 and low <= window, which is
            # low + ~window < 0, in rw + 1 bits.
            top = diff_c[rw - 1:]
            low = diff_c[:rw].as_signed()
            m.d.sync += [valid_d.eq(valid_c), self.sel.eq(sel_c), self.rel.eq(low),
                         zeros_d.eq(top == 0), ones_d.eq(top == (1 << len(top)) - 1),
                         above_d.eq(~sign_of_sum(extend(low, rw + 1), lower_add)),
                         below_d.eq(sign_of_sum(extend(low, rw + 1), Cat(self.window_n, Const(0b11, 2))))]
        return m


class ChannelBook(wiring.Component):
    """Per measure, what is known of each channel: registered or not, its offset from the
    anchor, whether its burst has ended and its pulse count.

    ``clear`` (while idle) forgets everything. On ``hit`` channel ``sel`` is registered
    with offset ``rel``; ``miss`` flags the measure rejected. While ``track``, a registered
    channel's burst end is noted with its pulse count; when tracking stops (``finish``, the
    drain ends) a registered channel whose burst has not ended keeps its count so far, and
    the measure is flagged incomplete. ``saturated``: a registered channel's count has.

    Members
    -------
    clear, track, finish, hit, miss : In(1)
    sel : In(range(channels))
    rel : In(signed(window_width + 1))
    ended, saturated_in : In(channels)
    pulses_in : In(pulse_width).array(channels)
    registered : Out(channels)
    offset : Out(signed(window_width + 1)).array(channels)
    pulses : Out(pulse_width).array(channels)
    all_drained : Out(1)
        Every registered channel's burst has ended (a cycle late).
    rejected, incomplete, saturated : Out(1)
    """

    def __init__(self, *, channels, window_width, pulse_width):
        self.channels = channels
        rw = window_width + 1
        super().__init__({
            "clear":        In(1),
            "track":        In(1),
            "finish":       In(1),
            "hit":          In(1),
            "miss":         In(1),
            "sel":          In(range(channels)),
            "rel":          In(signed(rw)),
            "ended":        In(channels),
            "saturated_in": In(channels),
            "pulses_in":    In(pulse_width).array(channels),
            "registered":   Out(channels),
            "offset":       Out(signed(rw)).array(channels),
            "pulses":       Out(pulse_width).array(channels),
            "all_drained":  Out(1),
            "rejected":     Out(1),
            "incomplete":   Out(1),
            "saturated":    Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        n = self.channels
        registered = self.registered
        offset, counts = Array(self.offset), Array(self.pulses)
        drained, saturated = Signal(n), Signal(n)
        incomplete = Signal(n)      # per channel, so that each flag's enable is one LUT
        m.d.comb += [self.saturated.eq((saturated & registered).any()), self.incomplete.eq(incomplete.any())]
        m.d.sync += self.all_drained.eq(drained == registered)   # drained only grows
        with m.If(self.clear):
            m.d.sync += [registered.eq(0), drained.eq(0), self.rejected.eq(0), incomplete.eq(0),
                         saturated.eq(0)]
            m.d.sync += [r.eq(0) for r in offset]
            m.d.sync += [c.eq(0) for c in counts]
        with m.If(self.hit):
            m.d.sync += [registered.bit_select(self.sel, 1).eq(1), offset[self.sel].eq(self.rel)]
        with m.If(self.miss):
            m.d.sync += self.rejected.eq(1)
        for k in range(n):
            with m.If(self.finish & registered[k] & ~drained[k]):
                m.d.sync += incomplete[k].eq(1)
            # A channel's count follows its checker's until its burst has ended (the final
            # count is presented in the cycle of `ended`), or until tracking stops: after
            # `finish`, the count so far. (A channel that is not registered follows too;
            # its count is not published.) One enable, shallow, for timing.
            with m.If(self.track & ~drained[k]):
                m.d.sync += [counts[k].eq(self.pulses_in[k]), saturated[k].eq(self.saturated_in[k])]
                with m.If(registered[k] & self.ended[k]):
                    m.d.sync += drained[k].eq(1)
        return m


class FirstChannel(wiring.Component):
    """The scan for the registered channel with the smallest offset (lowest index on a tie).

    ``start`` resets it; then, while ``run``, it takes two cycles a channel, for timing:
    load the channel as the candidate, then compare it with the best so far (the best is
    updated in the cycle after, before the next compare). ``last`` is high in the cycle
    after the last compare was loaded; ``best`` and ``best_offset`` are final a cycle later
    (0 if no channel is registered).

    Members
    -------
    start, run : In(1)
    registered : In(channels)
    offset : In(signed(window_width + 1)).array(channels)
    last : Out(1)
    best : Out(range(channels))
    best_offset : Out(signed(window_width + 1))
    """

    def __init__(self, *, channels, window_width):
        self.channels, self.window_width = channels, window_width
        rw = window_width + 1
        super().__init__({
            "start":       In(1),
            "run":         In(1),
            "registered":  In(channels),
            "offset":      In(signed(rw)).array(channels),
            "last":        Out(1),
            "best":        Out(range(channels)),
            "best_offset": Out(signed(rw)),
        })

    def elaborate(self, platform):
        m = Module()
        n, rw = self.channels, self.window_width + 1
        scan = Signal(range(2 * n + 1))
        cand_ok, cand_k, cand_rel_n = Signal(), Signal(range(n)), Signal(signed(rw))   # ~offset
        compared = Signal()     # the candidate was compared with the best so far: ...
        before = Signal()       # ... and its offset is smaller
        found = Signal()
        m.d.comb += self.last.eq(scan == 2 * n)
        m.d.sync += compared.eq(0)
        with m.If(self.start):
            m.d.sync += [scan.eq(0), cand_ok.eq(0), found.eq(0), self.best.eq(0), self.best_offset.eq(0)]
        with m.If(self.run):
            k = scan[1:][:max(1, (n - 1).bit_length())]
            m.d.sync += scan.eq(scan + 1)
            with m.If(~scan[0]):
                m.d.sync += [cand_ok.eq(self.registered.bit_select(k, 1)), cand_k.eq(k),
                             cand_rel_n.eq(~Array(self.offset)[k])]
            with m.Else():
                # cand < best unless ~cand + best = best - cand - 1 is negative.
                m.d.sync += [compared.eq(cand_ok),
                             before.eq(~sign_of_sum(extend(cand_rel_n, rw + 1), extend(self.best_offset, rw + 1)))]
        with m.If(compared & (~found | before)):
            m.d.sync += [found.eq(1), self.best.eq(cand_k), self.best_offset.eq(~cand_rel_n)]
        return m


class Result(wiring.Component):
    """The record's arithmetic, next to its operands, in three steps of a cycle each.

    ``refer``: the reference offset (the trigger in TOA mode, else channel 0 if registered,
    else the first channel) and the first arrival's offset. ``compute``: each channel's
    offset minus the reference, and the first arrival's timestamp. ``publish``: the measure
    on ``measure`` with ``done`` for a cycle (a missing channel's delay and count zeroed
    there: a condition in ``compute`` could become some bits' flip-flop reset, and the
    flip-flops of one carry chain's tile must share their controls).

    Members
    -------
    refer, compute, publish, toa : In(1)
    registered : In(channels)
    offset : In(signed(window_width + 1)).array(channels)
    pulses : In(pulse_width).array(channels)
    best : In(range(channels))
    best_offset : In(signed(window_width + 1))
    anchor : In(timestamp_width)
    rejected, incomplete, saturated : In(1)
    measure : Out(MeasureSignature)
    """

    def __init__(self, *, channels, timestamp_width, window_width, pulse_width):
        self.channels, self.timestamp_width, self.window_width = channels, timestamp_width, window_width
        rw = window_width + 1
        super().__init__({
            "refer":       In(1),
            "compute":     In(1),
            "publish":     In(1),
            "toa":         In(1),
            "registered":  In(channels),
            "offset":      In(signed(rw)).array(channels),
            "pulses":      In(pulse_width).array(channels),
            "best":        In(range(channels)),
            "best_offset": In(signed(rw)),
            "anchor":      In(timestamp_width),
            "rejected":    In(1),
            "incomplete":  In(1),
            "saturated":   In(1),
            "measure":     Out(MeasureSignature(channels=channels, timestamp_width=timestamp_width,
                                                delay_width=window_width + 2, pulse_width=pulse_width)),
        })

    def elaborate(self, platform):
        m = Module()
        n, tw, rw = self.channels, self.timestamp_width, self.window_width + 1
        registered, measure = self.registered, self.measure
        reference_n = Signal(signed(rw))             # ~reference
        first_off = Signal(tw)                       # the first arrival's offset, extended
        delays = [Signal(rw + 1, name=f"delay{k}") for k in range(n)]
        t_first = Signal(tw)
        with m.If(self.refer):
            with m.If(self.toa):
                m.d.sync += reference_n.eq(~0)
            with m.Elif(registered[0]):
                m.d.sync += reference_n.eq(~self.offset[0])
            with m.Else():
                m.d.sync += reference_n.eq(~self.best_offset)
            m.d.sync += first_off.eq(Mux(registered.any(), extend(self.best_offset, tw), 0))
        with m.If(self.compute):
            for k in range(n):
                m.d.sync += delays[k].eq(add(self.offset[k], reference_n, rw + 1, carry=1))   # rel - reference
            m.d.sync += t_first.eq(add(self.anchor, first_off, tw))
        with m.If(self.publish):
            for k in range(n):
                m.d.sync += [measure.delay[k].eq(Mux(registered[k], delays[k], 0)),
                             measure.pulses[k].eq(Mux(registered[k], self.pulses[k], 0))]
            m.d.sync += [measure.done.eq(1), measure.mode.eq(self.toa), measure.valid.eq(registered),
                         measure.first.eq(self.best), measure.t_first.eq(t_first),
                         measure.timeout.eq(~registered.all()), measure.rejected.eq(self.rejected),
                         measure.incomplete.eq(self.incomplete), measure.saturated.eq(self.saturated)]
        with m.If(measure.done):
            m.d.sync += measure.done.eq(0)
        return m


class Capture(wiring.Component):
    """Group the acceptances of N channels into measures, with a window and a guard time.

    A measure goes through four phases.

    *Idle*: waiting. In DTOA mode the first acceptance opens the measure; in TOA mode a rising
    edge of ``trigger`` does. The *anchor* is the opening arrival (the lowest-index channel if
    several are accepted in the same cycle) or the trigger's timestamp.

    *Open*, for at most ``window`` cycles after the opening cycle: each channel's first
    acceptance is registered, with its arrival relative to the anchor, if that lies in
    ``[-window, window]`` (in TOA mode, ``[0, window]``); otherwise ``measure.rejected`` is set
    and the channel stays missing. The measure closes when every channel is registered or
    the window has run out; a measure with missing channels is flagged ``timeout``, never
    dropped and never merged with the next burst.

    *Drain*: the guard timer starts when the measure closes. The measure waits for the
    bursts of its registered channels to end so that their pulse counts are known (or for
    the guard time to run out, which sets ``incomplete``), then computes the first channel
    and the differences (``2 * channels + 4`` cycles) and strobes ``measure.done``.

    *Guard*: acceptances are ignored until ``guard`` cycles after the close. A channel also
    stays *disarmed* after the guard until its checker has been quiet once: a channel still
    ringing (or hearing an echo) when the guard ends cannot start a half measure.

    Timestamps are compared modulo ``2**timestamp_width``, which is exact while a measure
    spans less than half the counter range (guaranteed by the window width).

    ``enable`` low, or a ``clear`` strobe, abandons (a cycle later) the measure in progress
    without a record and runs a guard time from the cycle enable returns (or clear falls).
    After reset the unit is idle with every channel disarmed until it has been quiet for
    ``period_max``.

    The parts, each a component of this module: a :class:`FrontEnd` takes the acceptances
    through a pipeline (registered, so the measure opens the cycle after the opening
    acceptance; one waiting channel a cycle gets its offset from the anchor, one shared
    subtractor, and its range checked); a :class:`ChannelBook` keeps what each channel
    brought; two :class:`MeasureTimer` time the window and the guard; a
    :class:`FirstChannel` scan and a :class:`Result` make the record; the phases are a
    one-hot :class:`~hdl.fsm.OneHotFSM` (``phases_one_hot`` for the formal check). The
    trigger edge, ``enable`` and ``clear`` are registered too, and the settings pass through
    local registers (a change takes effect two cycles later, three for the range check).
    Every channel sees the same latency, so no difference changes.

    Parameters
    ----------
    channels : int
        Number of receivers, at least 2.
    timestamp_width, window_width, pulse_width : int
        Widths of the timestamps, the window and guard settings, and the pulse counts, bits.

    Members
    -------
    rx : In(TrainSignature).array(channels)
        The checkers' outputs.
    timestamp : In(timestamp_width)
        Free-running cycle counter (the same one the checkers see).
    trigger : In(1)
        Synchronized trigger input (TOA mode); its rising edge opens a measure.
    settings : In(group_layout("capture", window_width=window_width))
        The capture unit's run-time settings (:mod:`hdl.settings`): ``enable``, ``mode`` (a
        :class:`~hdl.settings.Mode`, sampled when a measure opens), the ``clear`` strobe, and
        ``window`` and ``guard`` in cycles.
    measure : Out(MeasureSignature)
        The last closed measure.
    open, guarding : Out(1)
        Status: a measure is open (or draining); the guard time is running.
    """

    def __init__(self, *, channels=3, timestamp_width=32, window_width=23, pulse_width=8):
        if not isinstance(channels, int) or isinstance(channels, bool):
            raise TypeError(f"channel count must be an integer, not {channels!r}")
        if channels < 2:
            raise ValueError(f"channel count must be at least 2, not {channels!r}")
        if not isinstance(window_width, int) or window_width < 1:
            raise ValueError(f"window width must be a positive integer, not {window_width!r}")
        if not isinstance(timestamp_width, int) or timestamp_width < window_width + 2:
            raise ValueError(f"timestamp width must be at least the window width + 2 "
                             f"({window_width + 2}), not {timestamp_width!r}")
        self.channels = channels
        self.timestamp_width = timestamp_width
        self.window_width = window_width
        self.pulse_width = pulse_width
        self.delay_width = window_width + 2
        train = TrainSignature(timestamp_width=timestamp_width, pulse_width=pulse_width)
        #: High while exactly one phase flag is set (for the formal check; not a port).
        self.phases_one_hot = Signal()
        super().__init__({
            "rx":        In(train).array(channels),
            "timestamp": In(timestamp_width),
            "trigger":   In(1),
            "settings":  In(group_layout("capture", window_width=window_width),
                            init={"enable": 1, "window": (1 << window_width) - 1,
                                  "guard": (1 << window_width) - 1}),
            "measure":   Out(MeasureSignature(channels=channels, timestamp_width=timestamp_width,
                                              delay_width=self.delay_width, pulse_width=pulse_width)),
            "open":      Out(1),
            "guarding":  Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        n, tw, ww = self.channels, self.timestamp_width, self.window_width
        settings = self.settings
        accept = Cat(ch.accept for ch in self.rx)

        m.submodules.window_timer = window = MeasureTimer(ww, start=1)   # cycles since the opening
        m.submodules.guard_timer = guard = MeasureTimer(ww, start=0)     # cycles since the close
        m.submodules.front = front = FrontEnd(channels=n, timestamp_width=tw, window_width=ww)
        m.submodules.book = book = ChannelBook(channels=n, window_width=ww, pulse_width=self.pulse_width)
        m.submodules.scan = scan = FirstChannel(channels=n, window_width=ww)
        m.submodules.result = result = Result(channels=n, timestamp_width=tw, window_width=ww,
                                              pulse_width=self.pulse_width)

        # The trigger's rising edge and its timestamp, registered: the checkers' acceptances
        # come through registered outputs too, so the trigger keeps its place among them.
        trigger_prev, trigger_rise, trigger_ts = Signal(), Signal(), Signal(tw)
        m.d.sync += [trigger_prev.eq(self.trigger), trigger_rise.eq(self.trigger & ~trigger_prev),
                     trigger_ts.eq(self.timestamp)]
        # enable low or clear, registered: it fans out to most of the unit.
        abort = Signal()
        m.d.sync += abort.eq(~settings.enable | settings.clear)
        # The measure's mode and anchor (the trigger's timestamp, or the opening arrival).
        mode, anchor = Signal(Mode), Signal(tw)
        armed = Signal(n)       # channel quiet at least once since the last close or reset
        close, drain_done = Signal(), Signal()

        # One flip-flop a phase (hdl.fsm: a binary m.FSM measured 47.8 MHz on the iCEBreaker).
        fsm = OneHotFSM(m, ("IDLE", "OPEN", "DRAIN", "SCAN", "REFER", "RESULT", "PUBLISH", "GUARD"),
                        init="IDLE", name="phase")
        m.d.comb += self.phases_one_hot.eq(fsm.one_hot)
        with fsm.state("IDLE"):
            # The mode and the anchor follow their sources while idle and keep the
            # values of the opening cycle.
            m.d.sync += [mode.eq(settings.mode),
                         anchor.eq(Mux(settings.mode == Mode.TOA, trigger_ts, front.opener))]
            with m.If(abort):
                fsm.next("GUARD")
            with m.Elif(settings.mode == Mode.TOA):
                with m.If(trigger_rise):
                    fsm.next("OPEN")
            with m.Elif(front.acc_q.any()):
                fsm.next("OPEN")
        with fsm.state("OPEN"):
            with m.If(abort):
                fsm.next("GUARD")
            with m.Elif(close):
                fsm.next("DRAIN")
        for state, following, done in (("DRAIN", "SCAN", drain_done), ("SCAN", "REFER", scan.last),
                                       ("REFER", "RESULT", 1), ("RESULT", "PUBLISH", 1)):
            with fsm.state(state):
                with m.If(abort):
                    fsm.next("GUARD")
                with m.Elif(done):
                    fsm.next(following)
        with fsm.state("PUBLISH"):
            fsm.next("GUARD")
        with fsm.state("GUARD"):
            with m.If(~abort & guard.reached):
                fsm.next("IDLE")
        idle, opened, draining = fsm.ongoing("IDLE"), fsm.ongoing("OPEN"), fsm.ongoing("DRAIN")

        # The timers run by state, so that no transition has to set them: the window counts
        # the cycles of OPEN from 1; the guard the cycles since the close, or since the
        # release of an abort (abandoning a measure, or disabling, also runs a guard time,
        # so the rest of the burst cannot make a half measure). armed is cleared from the
        # close until IDLE.
        idle_or_open = Signal(init=1)      # a cycle late, for timing
        m.d.sync += idle_or_open.eq(idle | opened)
        m.d.comb += [window.limit.eq(settings.window), window.restart.eq(~opened),
                     guard.limit.eq(settings.guard), guard.restart.eq(abort | idle_or_open)]
        with m.If(abort | ~idle_or_open):
            m.d.sync += armed.eq(0)
        with m.Else():
            m.d.sync += armed.eq(armed | Cat(ch.quiet for ch in self.rx))

        # While idle, the front end takes the opening acceptances (none is there in TOA mode
        # or while abandoning: then nothing opens).
        m.d.comb += front.take.eq(~abort & (settings.mode == Mode.DTOA))
        m.d.comb += [front.accept.eq(accept), front.armed.eq(armed), front.abort.eq(abort),
                     front.run.eq(opened), front.clear.eq(idle), front.toa.eq(mode == Mode.TOA),
                     front.window_ok.eq(window.within), front.anchor.eq(anchor),
                     front.window.eq(window.limit_q), front.window_n.eq(window.limit_n)]
        m.d.comb += [front.arrival[k].eq(self.rx[k].arrival) for k in range(n)]

        m.d.comb += [book.clear.eq(idle), book.track.eq(opened | draining),
                     book.finish.eq(draining & drain_done), book.hit.eq(front.hit), book.miss.eq(front.miss),
                     book.sel.eq(front.sel), book.rel.eq(front.rel),
                     book.ended.eq(Cat(ch.ended for ch in self.rx)),
                     book.saturated_in.eq(Cat(ch.saturated for ch in self.rx))]
        m.d.comb += [book.pulses_in[k].eq(self.rx[k].pulses) for k in range(n)]

        m.d.comb += [scan.start.eq(draining), scan.run.eq(fsm.ongoing("SCAN")), scan.registered.eq(book.registered)]
        m.d.comb += [scan.offset[k].eq(book.offset[k]) for k in range(n)]

        m.d.comb += [result.refer.eq(fsm.ongoing("REFER")), result.compute.eq(fsm.ongoing("RESULT")),
                     result.publish.eq(fsm.ongoing("PUBLISH")), result.toa.eq(mode == Mode.TOA),
                     result.registered.eq(book.registered), result.best.eq(scan.best),
                     result.best_offset.eq(scan.best_offset), result.anchor.eq(anchor),
                     result.rejected.eq(book.rejected), result.incomplete.eq(book.incomplete),
                     result.saturated.eq(book.saturated)]
        m.d.comb += [result.offset[k].eq(book.offset[k]) for k in range(n)]
        m.d.comb += [result.pulses[k].eq(book.pulses[k]) for k in range(n)]
        wiring.connect(m, result.measure, wiring.flipped(self.measure))

        # The close, a cycle late: when it holds, nothing can come in any more (the window
        # is over, or every channel is registered); the end of the drain (every burst
        # ended, or the guard time out) likewise.
        m.d.sync += [close.eq(opened & (book.registered.all() |
                                        (window.reached & ~front.in_flight & ~front.incoming.any()))),
                     drain_done.eq(book.all_drained | guard.reached)]
        m.d.comb += [self.open.eq(~(idle | fsm.ongoing("GUARD"))), self.guarding.eq(~(idle | opened))]
        return m
