"""The capture unit's parts that take the channels in (see :class:`hdl.capture.Capture`): the
front end, the per-channel bookkeeping, the first-channel scan, the window and guard
and timers (the store of the pulses' edges is :mod:`hdl.edge_store`). The record's
arithmetic and the unit itself are in :mod:`hdl.capture`."""

from amaranth import Array, Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .arith import SplitIncrement, add, at_least, extend, sign_of_sum


__all__ = ["MeasureTimer", "FrontEnd", "ChannelBook", "FirstChannel", "FF_MARGIN"]

#: Fast-forward (simulation only, see :class:`soc.peripheral.Peripheral`): a running timer
#: is "near" its limit this many cycles before it (and is then simulated cycle by cycle),
#: more than the few cycles its compares and what they start take to settle.
FF_MARGIN = 32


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
    fast_forward : bool
        Simulation only: add ``skip``, ``near`` and ``span`` (below).

    Members
    -------
    restart : In(1)
    limit : In(width)
    within, reached : Out(1)
    limit_q, limit_n : Out(width)
        The registered limit, and its complement.
    skip : In(32)
        (``fast_forward``) This cycle stands for ``1 + skip`` cycles: a running count grows
        by that much. Only while the count is not ``near`` and ``skip <= span``.
    near : Out(1)
        (``fast_forward``) ``count + FF_MARGIN >= limit_q``.
    span : Out(32)
        (``fast_forward``) ``limit_q - FF_MARGIN - 1 - count``, or 0 when ``near``: the most
        cycles a skip may leave out with the count still short of ``near`` after it.
    """

    def __init__(self, width, *, start, fast_forward=False):
        if start not in (0, 1):
            raise ValueError(f"a timer starts at 0 or 1, not {start!r}")
        self.width, self.start, self.fast_forward = width, start, fast_forward
        top = (1 << width) - 1
        ports = {
            "restart": In(1),
            "limit":   In(width, init=top),
            "within":  Out(1),
            "reached": Out(1),
            "limit_q": Out(width, init=top),
            "limit_n": Out(width),
        }
        if fast_forward:
            ports.update(skip=In(32), near=Out(1), span=Out(32))
        super().__init__(ports)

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
            if self.fast_forward:
                counter.advance(m, self.skip)
            else:
                counter.step(m)
        if self.fast_forward:
            ahead = count + FF_MARGIN
            m.d.comb += [self.near.eq(ahead >= self.limit_q),
                         self.span.eq(Mux(self.near, 0, self.limit_q - ahead - 1))]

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
    being abandoned). While ``run`` (the measure is open), a channel
    accepted within the window (``window_ok``) is *taken*, once per measure, and waits
    (while ``clear``, ``take`` takes stage A's acceptances: the opening ones); stage B picks the lowest-index waiting
    channel, one a cycle; stage C subtracts the anchor (one shared subtractor); stage D
    checks that the offset lies in ``[-window, window]`` (``[0, window]`` in TOA mode); the
    caller registers the channel on ``hit`` or flags the measure rejected on ``miss``.
    Every channel goes through the same stages, so the extra cycles change no difference.
    ``clear`` (while idle) empties the stages. The arrivals are not copied: a checker's
    arrival is steady in the cycle after its acceptance (stage A) and the next, and ``hold``
    keeps it so while its channel waits for stage B (a train that starts meanwhile cannot
    be taken in this measure, and its channel is disarmed until quiet after it).

    With ``arrival_port``, the arrivals are read through one read port of a memory the
    caller keeps (``arrival_addr``, asynchronous: ``arrival_data`` is the word at that
    address in the same cycle) instead of ``arrival``: stage B reads one channel's a cycle.

    Members
    -------
    accept, armed : In(channels)
    arrival : In(timestamp_width).array(channels)
        (Unless ``arrival_port``.)
    arrival_addr : Out(range(channels)), arrival_data : In(timestamp_width)
        (``arrival_port``.) The read port.
    abort, run, clear, take, toa, window_ok : In(1)
    anchor : In(timestamp_width)
        The anchor (from ``opener`` in DTOA mode: used from stage C's second channel on).
    window, window_n : In(window_width)
        The window, registered, and its complement.
    acc_q : Out(channels)
        Stage A's acceptances.
    opener : Out(timestamp_width), opener_ready : Out(1)
        The arrival of a DTOA measure's opening channel (the lowest-index one of the
        opening acceptances), to take as the anchor while ``opener_ready``: stage B reads
        it in the measure's first cycle, and its own offset is 0.
    hold : Out(channels)
        To the checkers: keep the arrival.
    taken : Out(channels)
        Channels taken in this measure (a train of theirs that starts now cannot be).
    freeze : In(1)
    keep : Out(channels)
        ``taken``, and every channel while ``freeze`` was high, a cycle later, from
        flip-flops of their own (``taken`` contains ``hold``'s channels): what the checkers
        hold when a taken train's edges must stay too (``freeze``: the caller's "no edge
        is being taken").
    incoming : Out(channels)
        Channels accepted now within the window and not yet taken.
    in_flight : Out(1)
        A taken channel has not left stage D.
    present, hit, miss : Out(1)
        Stage D holds a channel (while ``run``); whose offset is in range, or out of it.
    sel : Out(range(channels))
    rel : Out(signed(window_width + 1))
        Stage D's channel and its offset from the anchor.
    """

    def __init__(self, *, channels, timestamp_width, window_width, arrival_port=False):
        self.channels, self.timestamp_width, self.window_width = channels, timestamp_width, window_width
        self.arrival_port = arrival_port
        arrivals = ({"arrival_addr": Out(range(channels)), "arrival_data": In(timestamp_width)} if arrival_port
                    else {"arrival": In(timestamp_width).array(channels)})
        super().__init__({
            "accept":    In(channels),
            "armed":     In(channels),
            **arrivals,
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
            "opener_ready": Out(1),
            "hold":      Out(channels),
            "taken":     Out(channels),
            "freeze":    In(1),
            "keep":      Out(channels),
            "incoming":  Out(channels),
            "in_flight": Out(1),
            "present":   Out(1),
            "hit":       Out(1),
            "miss":      Out(1),
            "sel":       Out(range(channels)),
            "rel":       Out(signed(window_width + 1)),
        })

    def elaborate(self, platform):
        m = Module()
        n, tw, rw = self.channels, self.timestamp_width, self.window_width + 1
        acc_q = self.acc_q
        m.d.sync += acc_q.eq(self.accept & self.armed & ~self.abort.replicate(n))
        # The arrivals are read where the checkers keep them: a checker keeps its arrival
        # steady in the cycle after its acceptance (stage A) by itself, and while `hold`,
        # which is high while its channel waits for stage B.
        taken, pend = self.taken, Signal(n)
        if self.arrival_port:
            # The lowest-index waiting channel's (the one stage B takes), from the port.
            pick = Signal(range(n))
            for k in reversed(range(n)):
                with m.If(pend[k]):
                    m.d.comb += pick.eq(k)
            m.d.comb += self.arrival_addr.eq(pick)
            arrival = [self.arrival_data] * n
        else:
            arrival = Array(self.arrival)
        m.d.comb += self.hold.eq(pend)
        # The range check's lower addend: low >= -window is low + window >= 0 (low >= 0 in
        # TOA mode).
        lower_add = Signal(rw + 1)
        m.d.sync += lower_add.eq(Mux(self.toa, 0, self.window))

        valid_b, sel_b, arr_b_n = Signal(), Signal(range(n)), Signal(tw)   # arr_b_n: ~arrival
        # The opening channels are the first taken (the lowest index goes first): stage B's
        # first channel of a DTOA measure is the opener, whose arrival is the anchor.
        opening, first_b = Signal(), Signal()
        m.d.comb += [self.opener_ready.eq(self.run & first_b), self.opener.eq(~arr_b_n)]
        valid_c, sel_c, diff_c = Signal(), Signal(range(n)), Signal(tw)
        valid_d, zeros_d, ones_d, above_d, below_d = Signal(), Signal(), Signal(), Signal(), Signal()
        m.d.comb += [self.incoming.eq(acc_q & ~taken & self.window_ok.replicate(n)),
                     self.in_flight.eq(pend.any() | valid_b | valid_c | valid_d)]
        in_range = (zeros_d | ones_d) & above_d & below_d
        m.d.comb += [self.present.eq(self.run & valid_d),
                     self.hit.eq(self.run & valid_d & in_range), self.miss.eq(self.run & valid_d & ~in_range)]

        # `taken` as it will be next cycle, for `keep` (a flip-flop of its own: it fans out
        # to every enable of a checker's arrival and edges).
        taken_next = Signal(n)
        m.d.comb += taken_next.eq(Mux(self.clear, Mux(self.take, acc_q, 0), taken)
                                  | Mux(self.run, self.incoming, 0))
        m.d.sync += [taken.eq(taken_next), self.keep.eq(taken_next | self.freeze.replicate(n))]
        with m.If(self.clear):
            m.d.sync += [pend.eq(0), valid_b.eq(0), valid_c.eq(0), valid_d.eq(0),
                         opening.eq(self.take & acc_q.any())]
            with m.If(self.take):
                m.d.sync += pend.eq(acc_q)
        with m.If(self.run):
            for k in range(n):
                with m.If(self.incoming[k]):
                    m.d.sync += pend.bit_select(k, 1).eq(1)
            m.d.sync += valid_b.eq(0)
            for k in reversed(range(n)):
                with m.If(pend[k] & ~(pend & ((1 << k) - 1)).any()):
                    m.d.sync += [valid_b.eq(1), sel_b.eq(k), arr_b_n.eq(~arrival[k]),
                                 pend.bit_select(k, 1).eq(0)]
            m.d.sync += [first_b.eq(opening), opening.eq(0)]
            # ~(~x + a) = x - a; the opener's is 0 (the anchor is taken from it now).
            m.d.sync += [valid_c.eq(valid_b), sel_c.eq(sel_b)]
            with m.If(first_b):
                m.d.sync += diff_c.eq(0)
            with m.Else():
                m.d.sync += diff_c.eq(~add(arr_b_n, self.anchor, tw))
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

    ``clear`` (while idle) forgets which channels are registered, and the flags. While
    ``present``, channel ``sel``'s offset is ``rel``; on ``hit`` the channel is registered,
    ``miss`` flags the measure rejected. While ``track``, a registered
    channel's burst end is noted with its pulse count; when tracking stops (``finish``, the
    drain ends) a registered channel whose burst has not ended keeps its count so far, and
    the measure is flagged incomplete. ``saturated``: a registered channel's count has.

    Members
    -------
    clear, track, finish, present, hit, miss : In(1)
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
            "present":      In(1),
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
        # (The offset, count and saturation of a channel that is not registered are not
        # used, so `clear` leaves them: each is a plain load, no logic in front of it.)
        with m.If(self.clear):
            m.d.sync += [registered.eq(0), drained.eq(0), self.rejected.eq(0), incomplete.eq(0)]
        with m.If(self.present):        # (in range or not: from flip-flops alone, for timing)
            m.d.sync += offset[self.sel].eq(self.rel)
        with m.If(self.hit):
            m.d.sync += registered.bit_select(self.sel, 1).eq(1)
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
