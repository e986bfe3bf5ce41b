"""The US checker: recognises a 40 kHz pulse train on one comparator output (seed 002 §4)."""

from amaranth import Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out


__all__ = ["TrainSignature", "USChecker"]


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
        otherwise. Saturates at ``2**pulse_width - 1``.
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

    Timing: ``accept`` is strobed in the cycle after the one in which the high run of the
    accepting pulse reaches ``min_high`` cycles; ``ended`` in the cycle after the silence
    limit is passed (or, on a restart, with the new train's first pulse).

    Parameters
    ----------
    period_width : int
        Width of the period and high-time counters and of the settings, bits.
    timestamp_width : int
        Width of ``timestamp`` and ``train.arrival``, bits.
    pulse_width : int
        Width of the pulse counter and of ``pulses_required``, bits.

    Members
    -------
    rx : In(1)
        Comparator output, synchronized to the clock domain.
    timestamp : In(timestamp_width)
        Free-running cycle counter shared by all checkers.
    pulses_required, period_min, period_max, min_high : In
        Run-time settings, cycles (pulse count for ``pulses_required``).
    train : Out(TrainSignature)
        Acceptance, arrival, train end and pulse count.
    """

    def __init__(self, *, period_width, timestamp_width, pulse_width):
        for name, value in (("period width", period_width), ("timestamp width", timestamp_width),
                            ("pulse width", pulse_width)):
            if not isinstance(value, int) or isinstance(value, bool):
                raise TypeError(f"{name} must be an integer, not {value!r}")
            if value < 1:
                raise ValueError(f"{name} must be at least 1, not {value!r}")
        self.period_width = period_width
        self.timestamp_width = timestamp_width
        self.pulse_width = pulse_width
        super().__init__({
            "rx":              In(1),
            "timestamp":       In(timestamp_width),
            "pulses_required": In(pulse_width, init=3),
            "period_min":      In(period_width),
            "period_max":      In(period_width, init=(1 << period_width) - 2),
            "min_high":        In(period_width, init=1),
            "train":           Out(TrainSignature(timestamp_width=timestamp_width,
                                                  pulse_width=pulse_width)),
        })

    def elaborate(self, platform):
        m = Module()

        pw, cw = self.period_width, self.pulse_width
        period_top = (1 << pw) - 1
        count_top = (1 << cw) - 1

        rx_prev = Signal()
        m.d.sync += rx_prev.eq(self.rx)
        rise = self.rx & ~rx_prev

        # Length of the current high run, counting this cycle (saturating).
        high_run = Signal(pw)
        high_run_next = Signal(pw)
        m.d.comb += high_run_next.eq(Mux(~self.rx, 0, Mux(rise, 1,
                                        Mux(high_run == period_top, period_top, high_run + 1))))
        m.d.sync += high_run.eq(high_run_next)

        # Local copies of the settings (a change takes effect one cycle later): they keep
        # the register file's wiring out of the timing paths.
        # (After reset they start at the most conservative values: nothing is quiet yet.)
        min_high = Signal(pw, init=1)
        period_min = Signal(pw)
        period_max = Signal(pw, init=(1 << pw) - 2)
        required = Signal(cw, init=1)
        m.d.sync += [min_high.eq(Mux(self.min_high == 0, 1, self.min_high)),
                     period_min.eq(self.period_min), period_max.eq(self.period_max),
                     required.eq(Mux(self.pulses_required == 0, 1, self.pulses_required))]
        # The high run becomes a pulse in the cycle in which it reaches the minimum high time.
        # pulse: high_run_next == min_high; pending (a high run that may still become a
        # pulse): high_run_next < min_high. For timing, the compares are made a cycle ahead on
        # high_run (which high_run_next becomes), against min_high - 1; on a rising edge the
        # run is 1 long.
        one_short, under = Signal(), Signal()
        m.d.sync += [one_short.eq(high_run_next == min_high - 1), under.eq(high_run_next < min_high - 1)]
        pulse = Signal()
        m.d.comb += pulse.eq(self.rx & Mux(rise, min_high == 1, one_short))
        pending = Signal()
        m.d.comb += pending.eq(self.rx & Mux(rise, min_high > 1, under))

        # Cycles since the rising edge of the last pulse (saturating). It starts from 0 at
        # reset so that a receiver is not taken as quiet until it has been silent.
        since_pulse = Signal(pw)
        # Period and timestamp of the rising edge of the current candidate pulse.
        cand_period = Signal(pw)
        cand_ts = Signal(self.timestamp_width)
        with m.If(rise):
            m.d.sync += [cand_period.eq(since_pulse), cand_ts.eq(self.timestamp)]
        # The train logic works on the pulse one cycle later (a pipeline stage for timing):
        # by then the candidate's period and timestamp are in their registers, and no new
        # rising edge can have come (the input was high).
        pulse_q = Signal()
        m.d.sync += pulse_q.eq(pulse)
        period, edge_ts = cand_period, cand_ts

        count = Signal(cw)
        accepted = Signal()
        saturated = Signal()
        arrival = Signal(self.timestamp_width)
        # since_pulse > period_max, computed a cycle ahead: since_pulse grows by one a cycle
        # (or saturates), so it exceeds period_max next cycle if it reaches it now, unless a
        # pulse restarts it.
        beyond = Signal()
        m.d.sync += beyond.eq(~pulse & (since_pulse >= period_max))
        silent = beyond & ~pending & ~pulse
        in_window = (period >= period_min) & (period <= period_max)

        # A pulse that does not extend the current train starts a new one.
        start = Signal()
        m.d.comb += start.eq(pulse_q & ~((count != 0) & in_window))

        m.d.comb += [
            self.train.busy.eq(count != 0),
            self.train.quiet.eq(silent),
            # The new train's arrival is visible in the cycle it starts (and may accept in).
            self.train.arrival.eq(Mux(start, edge_ts, arrival)),
            self.train.pulses.eq(count),
            self.train.saturated.eq(saturated),
        ]

        with m.If(pulse):
            # since_pulse counts from this pulse's rising edge, min_high cycles ago.
            m.d.sync += since_pulse.eq(high_run_next)
        with m.Elif(since_pulse != period_top):
            m.d.sync += since_pulse.eq(since_pulse + 1)

        def start_train():
            m.d.sync += [count.eq(1), arrival.eq(edge_ts), saturated.eq(0),
                         accepted.eq(required <= 1)]
            m.d.comb += self.train.accept.eq(required <= 1)

        def end_train():
            m.d.comb += self.train.ended.eq(accepted)

        with m.If(pulse_q):
            with m.If(~start):
                with m.If(count == count_top):
                    m.d.sync += saturated.eq(1)
                with m.Else():
                    m.d.sync += count.eq(count + 1)
                with m.If(~accepted & (count + 1 >= required)):
                    m.d.sync += accepted.eq(1)
                    m.d.comb += self.train.accept.eq(1)
            with m.Else():
                with m.If(count != 0):
                    end_train()
                start_train()
        with m.Elif(silent & (count != 0)):
            end_train()
            m.d.sync += [count.eq(0), accepted.eq(0)]

        return m
