"""The US checker: recognises a 40 kHz pulse train on one comparator output (seed 002 §4)."""

from amaranth import Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .arith import at_least
from .settings import group_layout


__all__ = ["TrainSignature", "PulseDetector", "USChecker"]


class TrainSignature(wiring.Signature):
    """What a US checker tells the capture unit about the trains on its receiver.

    Members
    -------
    accept : Out(1)
        Strobe, one cycle: the current train has just reached the required pulse count.
    arrival : Out(timestamp_width)
        Timestamp of the first rising edge of the current train. Valid from the cycle of
        ``accept`` until the next train starts.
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
    """

    def __init__(self, *, timestamp_width, pulse_width):
        super().__init__({
            "accept":    Out(1),
            "arrival":   Out(timestamp_width),
            "busy":      Out(1),
            "quiet":     Out(1),
            "ended":     Out(1),
            "pulses":    Out(pulse_width),
            "saturated": Out(1),
        })


class PulseDetector(wiring.Component):
    """High runs of a comparator output that are pulses: at least ``min_high`` cycles long.

    ``pulse`` is high in the cycle in which a high run reaches ``min_high`` cycles (once a
    run), ``pending`` while a high run is shorter (it may still become a pulse), ``rise`` on
    the first cycle of a high run. ``min_high`` is copied into ``min_high_q`` (0 acts as 1;
    a change takes effect one to two cycles later), where the checker reads it too.

    Members
    -------
    rx : In(1)
    min_high : In(width)
    rise, pulse, pending : Out(1)
    min_high_q : Out(width)
    """

    def __init__(self, width):
        self.width = width
        super().__init__({
            "rx":         In(1),
            "min_high":   In(width),
            "rise":       Out(1),
            "pulse":      Out(1),
            "pending":    Out(1),
            "min_high_q": Out(width, init=1),
        })

    def elaborate(self, platform):
        m = Module()
        pw = self.width
        rx_prev = Signal()
        m.d.sync += rx_prev.eq(self.rx)
        rise = self.rise
        m.d.comb += rise.eq(self.rx & ~rx_prev)
        min_high = self.min_high_q
        mh_is1, mh_is2, mh_over2 = Signal(init=1), Signal(), Signal()
        mh_minus1, mh_minus2 = Signal(pw), Signal(signed(pw + 1), init=-1)
        m.d.sync += [min_high.eq(Mux(self.min_high == 0, 1, self.min_high)),
                     mh_is1.eq(min_high == 1), mh_is2.eq(min_high == 2), mh_over2.eq(min_high > 2),
                     mh_minus1.eq(min_high - 1), mh_minus2.eq(min_high - 2)]

        # togo = min_high - 1 - (length of the current high run, counting this cycle): the
        # run becomes a pulse in the cycle in which it reaches min_high (togo would go from 0
        # to -1), and is pending (may still become one) while shorter. It stops at -1: a run
        # becomes a pulse once. For timing, the tests on it are made a cycle ahead:
        # one_short is "togo == 0", under is "togo > 0"; on a rising edge the run is 1 long.
        togo = Signal(signed(pw + 1))
        one_short, under = Signal(), Signal()
        with m.If(~self.rx):
            m.d.sync += togo.eq(mh_minus1)
        with m.Elif(rise):
            m.d.sync += togo.eq(mh_minus2)
        with m.Elif(~togo[-1]):
            m.d.sync += togo.eq(togo - 1)
        m.d.sync += [
            one_short.eq(Mux(self.rx, Mux(rx_prev, togo == 1, mh_is2), mh_is1)),
            under.eq(Mux(self.rx, Mux(rx_prev, ~togo[-1] & (togo[1:] != 0), mh_over2), ~mh_is1)),
        ]
        m.d.comb += [self.pulse.eq(self.rx & Mux(rise, mh_is1, one_short)),
                     self.pending.eq(self.rx & Mux(rise, ~mh_is1, under))]
        return m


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
    fast_forward : bool
        Simulation only: add ``waiting`` (below).

    Members
    -------
    rx : In(1)
        Comparator output, synchronized to the clock domain.
    timestamp : In(timestamp_width)
        Free-running cycle counter shared by all checkers.
    settings : In(group_layout("checker", ...))
        The checker's run-time settings (:mod:`hdl.settings`): ``pulses_required``,
        ``period_min``, ``period_max``, ``min_high`` (cycles but the pulse count).
    train : Out(TrainSignature)
        Acceptance, arrival, train end and pulse count.
    waiting : Out(1)
        (``fast_forward``) Nothing is counting: no high run is pending and the silence
        count has saturated. With ``rx`` and the settings steady, the checker's state then
        settles within a few cycles and holds (see :class:`soc.peripheral.Peripheral`).
    """

    def __init__(self, *, period_width, timestamp_width, pulse_width, fast_forward=False):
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
        super().__init__({
            **({"waiting": Out(1)} if fast_forward else {}),
            "rx":              In(1),
            "timestamp":       In(timestamp_width),
            "settings":        In(group_layout("checker", period_width=period_width, pulse_width=pulse_width),
                                  init={"pulses_required": 3, "period_max": (1 << period_width) - 2,
                                        "min_high": 1}),
            "train":           Out(TrainSignature(timestamp_width=timestamp_width,
                                                  pulse_width=pulse_width)),
        })

    def elaborate(self, platform):
        m = Module()

        pw, cw = self.period_width, self.pulse_width
        count_top = (1 << cw) - 1

        m.submodules.pulses = detector = PulseDetector(self.period_width)
        m.d.comb += [detector.rx.eq(self.rx), detector.min_high.eq(self.settings.min_high)]
        rise, pulse, pending, min_high = detector.rise, detector.pulse, detector.pending, detector.min_high_q

        # Local copies of the settings (a change takes effect one to three cycles later), and values
        # derived from them: they keep the register file's wiring and the arithmetic on
        # settings out of the timing paths. After reset they start at the most conservative
        # values: nothing is quiet yet.
        # The compares are additions (see `hdl.arith`), so the periods are kept complemented,
        # ~x = -x - 1, starting at 0 (the longest period: an iCE40 flip-flop starts at 0,
        # one that starts at 1 costs an inverter LUT in front of the carry chain).
        period_min_m1_n, period_min_zero, period_max_n = Signal(pw), Signal(), Signal(pw)  # ~(min - 1)
        required = Signal(cw, init=1)
        required_is1 = Signal(init=1)
        required_m1_n = Signal(cw)     # ~(required - 1)
        setting = self.settings
        m.d.sync += [period_min_m1_n.eq(~(setting.period_min - 1)[:pw]), period_min_zero.eq(setting.period_min == 0),
                     period_max_n.eq(~setting.period_max),
                     required.eq(Mux(setting.pulses_required == 0, 1, setting.pulses_required)),
                     required_is1.eq(required == 1), required_m1_n.eq(~(required - 1)[:cw])]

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
        extends = Signal()
        m.d.sync += extends.eq(active & ~silent & Mux(rise, period_ok, cand_ok))
        start = Signal()
        m.d.comb += start.eq(pulse_q & ~extends)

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
                m.d.sync += [count.eq(1), active.eq(1), arrival.eq(cand_ts), saturated.eq(0),
                             accepted.eq(required_is1)]
        with m.Elif(silent & active):
            m.d.comb += ended.eq(accepted)
            m.d.sync += [count.eq(0), active.eq(0), accepted.eq(0)]

        return m
