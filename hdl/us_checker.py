"""The US checker: recognises a 40 kHz pulse train on one comparator output (seed 002 §4)."""

from amaranth import Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .arith import at_least
from .params import ReceiveParams
from .pulses import CheckerLimits, LimitsSignature, PulseDetector, checker_settings


#: Width of an edge offset, bits.
EDGE_WIDTH = ReceiveParams.EDGE_WIDTH


__all__ = ["TrainSignature", "USChecker"]


class TrainSignature(wiring.Signature):
    """What a US checker tells the capture unit about the trains on its receiver.

    Members
    -------
    accept : Out(1)
        Strobe, one cycle: the current train has just reached the required pulse count.
    arrival : Out(timestamp_width)
        Timestamp of the first rising edge of the current train. Valid in the cycle after
        ``accept`` and the one after it, and until the next train starts; kept while
        ``hold``.
    hold : In(1)
        From the capture unit: keep ``arrival`` (a train that starts meanwhile does not
        load it; the capture unit then takes none of that train's acceptances).
    busy : Out(1)
        A train is in progress (at least one valid pulse, and no silence since).
    quiet : Out(1)
        No pulse for more than ``period_max`` cycles (counted from reset, too), and none
        pending: the receiver is silent.
    ended : Out(1)
        Strobe, one cycle: an accepted train has ended (silence, or an out-of-window period).
    pulses : Out(pulse_width)
        Pulse count of the train: the final count in the cycle of ``ended``, the running count
        (a cycle late) otherwise. Saturates at ``2**pulse_width - 1``.
    saturated : Out(1)
        The pulse count of the current (or just ended) train has saturated.

    With ``edge_pulses`` (the edges of the first pulses, :class:`USChecker`):

    edge : Out(1)
        A pair of edges waits to be taken: pulse ``edge_index`` of the train whose
        ``arrival`` is presented rose at ``edge_rise`` and fell at ``edge_fall - 1``
        (timestamps' low ``EDGE_WIDTH`` bits; ``edge_fall`` is taken a cycle after the
        fall). Less ``arrival``'s low bits (and one for the fall), they are the offsets
        from the train's first rising edge.
    edge_index : Out(range(edge_pulses))
    edge_rise, edge_fall : Out(EDGE_WIDTH)
    edge_taken : In(1)
        The pair is taken this cycle (only while ``edge``).
    centre_count : Out(range(edge_pulses + 1))
        Pairs taken of that train (it changes only when one is).
    """

    def __init__(self, *, timestamp_width, pulse_width, edge_pulses=0):
        edges = {}
        if edge_pulses:
            edges = {
                "edge":         Out(1),
                "edge_index":   Out(range(edge_pulses)),
                "edge_rise":    Out(EDGE_WIDTH),
                "edge_fall":    Out(EDGE_WIDTH),
                "edge_taken":   In(1),
                "centre_count": Out(range(edge_pulses + 1)),
            }
        super().__init__({
            **edges,
            "accept":    Out(1),
            "arrival":   Out(timestamp_width),
            "hold":      In(1),
            "busy":      Out(1),
            "quiet":     Out(1),
            "ended":     Out(1),
            "pulses":    Out(pulse_width),
            "saturated": Out(1),
        })


class USChecker(wiring.Component):
    """Accept a burst after ``pulses_required`` consecutive carrier pulses.

    A *pulse* is a high run of the (already synchronized) comparator output ``rx`` that lasts
    at least ``min_high`` cycles; a shorter high run is a glitch and is ignored altogether.
    The *period* of a pulse is the number of cycles from the rising edge of the previous pulse
    to its own rising edge. A train starts with one pulse and grows by one with every pulse
    whose period lies in ``[period_min, period_max]``; a pulse with a period outside that
    window restarts the count (it becomes the first pulse of a new train). When ``rx`` has
    been low, or stuck high after a pulse, for more than ``period_max`` cycles since the last
    rising edge, the train ends.

    When the count reaches ``pulses_required`` (a value below 1 acts as 1), ``train.accept``
    is strobed and ``train.arrival`` holds the timestamp of the train's first rising edge,
    so the arrival does not depend on how many pulses acceptance needs. When an accepted
    train ends, ``train.ended`` is strobed with its pulse count, so that transmitters can be
    told apart by burst length.

    With ``edge_pulses``, the checker also times both edges of the first ``centre_pulses``
    pulses of each train whose arrival it loads (glitches are no pulses; a pulse that
    starts a new train starts its edges again): at each such pulse's fall it offers the
    pair ``(rise, fall)`` (their timestamps' low bits, a cycle after the fall) on ``train.edge``
    until the capture unit takes it (``train.edge_taken``), and counts the pairs taken in
    ``train.centre_count``. A train that starts while ``hold`` (its
    arrival is not loaded) has no edges. A pair offered while the previous one still waits
    ends the train's edges there (``centre_count`` says how many were taken): with the
    capture unit taking one channel a cycle in turn, that cannot happen while
    ``min_high >= channels - 1`` (two falls of a channel are ``min_high + 1`` cycles apart
    at least).

    Timing: ``accept`` is strobed two cycles after the one in which the high run of the
    accepting pulse reaches ``min_high`` cycles; ``ended`` three cycles after the silence
    limit is passed (or two after the new train's first pulse, on a restart). The outputs
    are registered, and the train logic works on a registered pulse and silence, for timing.

    Parameters
    ----------
    period_width : int
        Width of the period and high-time counters and of the settings, bits.
    timestamp_width : int
        Width of ``timestamp`` and ``train.arrival``, bits.
    pulse_width : int
        Width of the pulse counter and of ``pulses_required``, bits.
    edge_pulses : int
        Pulses whose edges a train can have timed (0: no edges; the default).
    shared_limits : bool
        Take the registered settings from a shared :class:`CheckerLimits` (``limits``)
        instead of registering ``settings`` itself.
    fast_forward : bool
        Simulation only: add ``waiting`` (below).

    Members
    -------
    rx : In(1)
        Comparator output, synchronized to the clock domain.
    timestamp : In(timestamp_width)
        Free-running cycle counter shared by all checkers.
    settings : In(group_layout("checker", ...))
        (Unless ``shared_limits``.) The checker's run-time settings (:mod:`hdl.settings`):
        ``pulses_required``, ``period_min``, ``period_max``, ``min_high`` (cycles but the
        pulse count), registered by a :class:`CheckerLimits` of its own.
    limits : In(LimitsSignature)
        (``shared_limits``) The settings as a :class:`CheckerLimits` shared by several
        checkers makes them.
    train : Out(TrainSignature)
        Acceptance, arrival, train end and pulse count.
    waiting : Out(1)
        (``fast_forward``) Nothing is counting: no high run is pending and the silence
        count has saturated. With ``rx`` and the settings steady, the checker's state then
        settles within a few cycles and holds (see :class:`soc.peripheral.Peripheral`).
    """

    def __init__(self, *, period_width, timestamp_width, pulse_width, edge_pulses=0, shared_limits=False,
                 fast_forward=False):
        for name, value in (("period width", period_width), ("timestamp width", timestamp_width),
                            ("pulse width", pulse_width)):
            if not isinstance(value, int) or isinstance(value, bool):
                raise TypeError(f"{name} must be an integer, not {value!r}")
            if value < 1:
                raise ValueError(f"{name} must be at least 1, not {value!r}")
        self.period_width = period_width
        self.timestamp_width = timestamp_width
        self.pulse_width = pulse_width
        self.fast_forward = fast_forward
        self.shared_limits = shared_limits
        self.edge_pulses = edge_pulses
        if edge_pulses and edge_pulses << period_width > 1 << EDGE_WIDTH:
            raise ValueError(f"{edge_pulses} pulses of up to 2**{period_width} cycles do not fit "
                             f"{EDGE_WIDTH}-bit edge offsets")
        if shared_limits:
            source = {"limits": In(LimitsSignature(period_width=period_width, pulse_width=pulse_width,
                                                   edge_pulses=edge_pulses))}
        else:
            source = {"settings": checker_settings(period_width, pulse_width, edge_pulses)}
        super().__init__({
            **({"waiting": Out(1)} if fast_forward else {}),
            "rx":              In(1),
            "timestamp":       In(timestamp_width),
            **source,
            "train":           Out(TrainSignature(timestamp_width=timestamp_width, pulse_width=pulse_width,
                                                  edge_pulses=edge_pulses)),
        })

    def elaborate(self, platform):
        m = Module()

        pw, cw = self.period_width, self.pulse_width
        count_top = (1 << cw) - 1

        if self.shared_limits:
            lim = self.limits
        else:
            m.submodules.limits = own = CheckerLimits(period_width=pw, pulse_width=cw, edge_pulses=self.edge_pulses)
            m.d.comb += own.settings.eq(self.settings)
            lim = own.limits
        m.submodules.pulses = detector = PulseDetector(period_width=pw, pulse_width=cw, edge_pulses=self.edge_pulses)
        m.d.comb += detector.rx.eq(self.rx)
        wiring.connect(m, wiring.flipped(lim) if self.shared_limits else lim, detector.limits)
        rise, pulse, pending, min_high = detector.rise, detector.pulse, detector.pending, lim.min_high
        period_min_m1_n, period_min_zero, period_max_n = lim.period_min_m1_n, lim.period_min_zero, lim.period_max_n
        required_is1, required_m1_n = lim.required_is1, lim.required_m1_n

        # Cycles since the rising edge of the last pulse, saturating at 2**pw (one bit
        # wider than the settings: its top bit is the saturation). It starts from 0 at
        # reset so that a receiver is not taken as quiet until it has been silent.
        since_pulse = Signal(pw + 1)
        # Whether the period of the current candidate pulse (cycles from the last pulse's
        # rising edge to its own) is in the window, and the timestamp of its rising edge.
        cand_ok = Signal()      # period_min <= period <= period_max
        cand_ts = Signal(self.timestamp_width)
        # The test of a rising edge in this cycle, made in the cycle before (no pulse can
        # come just before a rising edge, so since_pulse only steps, or stays saturated):
        # since_pulse + 1 >= period_min is since_pulse >= period_min - 1, and
        # since_pulse + 1 <= period_max is since_pulse < period_max (both hold for a
        # saturated since_pulse as for 2**pw).
        period_ok = Signal()
        m.d.sync += period_ok.eq((period_min_zero | at_least(since_pulse, period_min_m1_n)) &
                                 ~at_least(since_pulse, period_max_n))
        with m.If(rise):
            m.d.sync += [cand_ok.eq(period_ok), cand_ts.eq(self.timestamp)]
        # The train logic works on the pulse one cycle later (a pipeline stage for timing):
        # by then the candidate's registers are set, and no new rising edge can have come
        # (the input was high).
        pulse_q = Signal()
        m.d.sync += pulse_q.eq(pulse)

        count = Signal(cw)
        active = Signal()       # count != 0
        accepted = Signal()
        saturated = Signal()
        arrival = Signal(self.timestamp_width)
        # Compares on the count, a cycle ahead: two pulses are at least two cycles apart.
        reaches, full = Signal(), Signal()
        m.d.sync += [reaches.eq(at_least(count, required_m1_n)), full.eq(count == count_top)]
        # since_pulse > period_max, computed a cycle ahead: since_pulse grows by one a cycle
        # (or saturates), so it exceeds period_max next cycle if it reaches it now, unless a
        # pulse restarts it.
        # The silence is registered too, so that it meets the train logic on the same
        # (one cycle late) timeline as pulse_q.
        beyond = Signal()
        m.d.sync += beyond.eq(~pulse & at_least(since_pulse, period_max_n))
        silent = Signal()
        m.d.sync += silent.eq(beyond & ~pending & ~pulse)

        # A pulse that does not extend the current train starts a new one.
        # Whether a pulse now would extend the train, from a flip-flop of its own (it
        # enables much of the train logic): the values active and cand_ok have in the next
        # cycle, when the pulse is seen as pulse_q. (Two pulses are at least two cycles
        # apart, so pulse_q does not set active then; a silence may clear it.)
        extends, extends_next = Signal(), Signal()
        m.d.comb += extends_next.eq(active & ~silent & Mux(rise, period_ok, cand_ok))
        m.d.sync += extends.eq(extends_next)
        start = Signal()
        m.d.comb += start.eq(pulse_q & ~extends)
        starting = Signal()     # start, from a flip-flop of its own (it enables the arrival)
        m.d.sync += starting.eq(pulse & ~extends_next)

        if self.fast_forward:
            m.d.comb += self.waiting.eq(since_pulse[pw] & ~pending)
        with m.If(pulse):
            # since_pulse counts from this pulse's rising edge, min_high cycles ago.
            m.d.sync += since_pulse.eq(min_high)
        with m.Elif(~since_pulse[pw]):
            m.d.sync += since_pulse.eq(since_pulse + 1)

        # The outputs are registered: accept and ended come a cycle after the event, with
        # the arrival, final pulse count and saturation of the train they are about.
        accept, ended = Signal(), Signal()
        m.d.sync += [
            self.train.accept.eq(accept),
            self.train.ended.eq(ended),
            self.train.pulses.eq(count),
            self.train.saturated.eq(saturated),
            self.train.busy.eq(active),
        ]
        m.d.comb += [
            self.train.quiet.eq(silent),
            self.train.arrival.eq(arrival),
        ]

        with m.If(pulse_q):
            with m.If(~start):
                with m.If(full):
                    m.d.sync += saturated.eq(1)
                with m.Else():
                    m.d.sync += count.eq(count + 1)
                with m.If(~accepted & reaches):
                    m.d.sync += accepted.eq(1)
                    m.d.comb += accept.eq(1)
            with m.Else():
                m.d.comb += [ended.eq(active & accepted), accept.eq(required_is1)]
                m.d.sync += [count.eq(1), active.eq(1), saturated.eq(0), accepted.eq(required_is1)]
        with m.Elif(silent & active):
            m.d.comb += ended.eq(accepted)
            m.d.sync += [count.eq(0), active.eq(0), accepted.eq(0)]

        # The arrival of a new train, unless held (the capture unit is reading it; it takes
        # none of that train's acceptances). In the cycle after an acceptance the capture
        # unit reads it too, so a train that starts then loads it a cycle later: that
        # needs no hold from the capture unit, whose hold is then a flip-flop of its own.
        # (cand_ts is still the train's first edge then: the next rising edge comes later.)
        after_accept, late = Signal(), Signal()
        m.d.sync += [after_accept.eq(self.train.accept), late.eq(starting & after_accept)]
        load = Signal()
        m.d.comb += load.eq((starting & ~after_accept | late) & ~self.train.hold)
        with m.If(load):
            m.d.sync += arrival.eq(cand_ts)

        if self.edge_pulses:
            self._edges(m, detector=detector, lim=lim, cand_ts=cand_ts, pulse=pulse, pulse_q=pulse_q,
                        active=active, silent=silent, starting=starting, late=late, load=load)
        return m

    def _edges(self, m, *, detector, lim, cand_ts, pulse, pulse_q, active, silent, starting, late, load):
        """The edges of the first pulses of a train (see the class docstring)."""
        train, ew = self.train, EDGE_WIDTH
        # The high run is a pulse (it reached min_high); it falls in the first low cycle.
        in_pulse = Signal()
        with m.If(~self.rx):
            m.d.sync += in_pulse.eq(0)
        with m.Elif(pulse):
            m.d.sync += in_pulse.eq(1)
        # A pulse of the current train fell (registered: the pair is handled a cycle after
        # the fall, from flip-flops, for timing). A pulse belongs to the train from the cycle
        # its start or extension is decided (pulse_q, the cycle after it reached min_high:
        # it can fall then, in the cycle a train starts) until the train ends. No train
        # starts in the cycle after a fall (a start comes the cycle after a high cycle), so
        # a pair handled then is of the train that `index`, `full` and `lost` are about.
        fell = Signal()
        m.d.sync += fell.eq(detector.fall & in_pulse & (pulse_q | active & ~silent))
        # The train whose arrival was loaded is the one whose edges are offered: a train
        # starts (`starting`) a cycle or two before its arrival is loaded (`load`).
        tracked = Signal()
        with m.If(load):
            m.d.sync += tracked.eq(1)
        with m.Elif(starting):
            m.d.sync += tracked.eq(0)

        # The pair is the rise's timestamp and the next cycle's, the fall's plus one (low
        # bits, see the class docstring): the capture unit takes it only while the train is
        # tracked, when `arrival` is its first rise, and makes the offsets from it (all of a
        # train's offsets fit EDGE_WIDTH bits, see ReceiveParams). cand_ts is still the rise
        # of the pulse that fell (the next rise is registered a cycle later at the soonest).
        index = Signal(range(self.edge_pulses + 1))     # pulses of the train with a pair
        full = Signal()                                 # index >= centre_pulses
        lost = Signal()                                 # the train's edges stopped
        offer = Signal()
        m.d.comb += offer.eq(fell & ~full & ~lost)
        waiting = Signal()      # a pair waits (of the train being tracked, or of one not loaded)
        taken = train.edge_taken
        m.d.comb += train.edge.eq(waiting & tracked)
        with m.If(starting):
            m.d.sync += [index.eq(0), lost.eq(0), full.eq(0)]
        # The pair's registers load at every fall unless a pair waits (a shallow enable);
        # whether it is a pair of the train is decided beside them.
        free = Signal()
        m.d.comb += free.eq(~waiting | taken)
        with m.If(fell & free):
            m.d.sync += [train.edge_index.eq(index), train.edge_rise.eq(cand_ts[:ew]),
                         train.edge_fall.eq(self.timestamp[:ew])]
        with m.If(offer):
            with m.If(~free):
                m.d.sync += lost.eq(1)
            with m.Else():
                m.d.sync += [waiting.eq(1), index.eq(index + 1), full.eq(index + 1 >= lim.centre_pulses)]
        # A pair of a train whose arrival was not loaded is dropped once that is known
        # (not while a load may still come, in the two cycles after a start), and one of
        # an earlier train when a train starts (its arrival may change).
        with m.Elif(taken | starting | ~tracked & ~late):
            m.d.sync += waiting.eq(0)

        with m.If(taken):
            m.d.sync += train.centre_count.eq(train.edge_index + 1)
        with m.If(load):
            m.d.sync += train.centre_count.eq(0)
