"""The capture unit: turns the acceptances of N US checkers into measures (seed 002 §4, seed 000 §4–5.2)."""

from amaranth import Array, Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .arith import SplitIncrement, add, at_least, extend, sign_of_sum
from .settings import Mode, group_layout
from .us_checker import TrainSignature


__all__ = ["Mode", "MeasureSignature", "Capture"]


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

    For timing (see README, Boards), acceptances go through a pipelined front end: they are
    registered (the measure opens the cycle after the opening acceptance), then one waiting
    channel per cycle is selected, gets its offset from the anchor (one shared subtractor),
    its range checked, and is registered. The trigger edge, ``enable`` and ``clear`` are
    registered too, and the settings pass through local registers (a change takes effect
    two cycles later, three for the range check). Every channel sees the same latency, so no
    difference changes.

    ``enable`` low, or a ``clear`` strobe, abandons (a cycle later) the measure in progress without a record
    and runs a guard time from the cycle enable returns (or clear falls). After reset the
    unit is idle with every channel disarmed until it has been quiet for ``period_max``.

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
        n = self.channels
        ww, rw = self.window_width, self.window_width + 1  # rel: signed, |rel| <= window

        accept = Cat(ch.accept for ch in self.rx)
        quiet = Cat(ch.quiet for ch in self.rx)
        ended = Cat(ch.ended for ch in self.rx)

        # The trigger's rising edge and its timestamp, registered: the checkers' acceptances
        # come through registered outputs too, so the trigger keeps its place among them.
        trigger_prev = Signal()
        trigger_rise = Signal()
        trigger_ts = Signal(self.timestamp_width)
        m.d.sync += [trigger_prev.eq(self.trigger), trigger_rise.eq(self.trigger & ~trigger_prev),
                     trigger_ts.eq(self.timestamp)]

        # Per-measure state.
        mode = Signal(Mode)
        anchor = Signal(self.timestamp_width)
        registered = Signal(n)
        rel = Array(Signal(signed(rw), name=f"rel{k}") for k in range(n))
        drained = Signal(n)
        counts = Array(Signal(self.pulse_width, name=f"count{k}") for k in range(n))
        rejected = Signal()
        incomplete = Signal()
        saturated = Signal(n)   # per channel: its pulse count saturated
        # Saturating counters, one bit wider than the settings (the top bit is the saturation).
        elapsed = Signal(ww + 1)    # cycles since the measure opened
        guard_cnt = Signal(ww + 1)  # cycles since the measure closed
        elapsed_step, guard_step = SplitIncrement(elapsed), SplitIncrement(guard_cnt)
        # The counters' tests: window_ok = elapsed <= window, window_over = elapsed >=
        # window, guard_over = guard_cnt >= guard. A setting change applies to a running
        # window or guard too. For timing, the compares are made on the counter of the
        # cycle before (the counters step by one) into flip-flops of their own, and the
        # first cycle of a count takes its test from the setting alone (see below).
        window_ok, window_over, guard_over = Signal(), Signal(), Signal()
        armed = Signal(n)       # channel quiet at least once since the last close or reset

        # enable low or clear, registered: it fans out to most of the unit.
        abort = Signal()
        settings = self.settings
        m.d.sync += abort.eq(~settings.enable | settings.clear)

        tw = self.timestamp_width

        # The settings are first registered here (the register file is far away on the chip),
        # then the values the compares need are derived: a change takes effect two cycles
        # later.
        # The compares against them are additions (see `hdl.arith`): the derived values are
        # kept complemented, ~x = -x - 1. They start at 0, the longest window and guard: an
        # iCE40 flip-flop starts at 0, so one that starts at 1 costs an inverter LUT, here
        # in front of a carry chain.
        top = (1 << ww) - 1
        window, guard = Signal(ww, init=top), Signal(ww, init=top)
        window_n, window_m1_n, guard_m1_n = Signal(ww), Signal(ww), Signal(ww)
        window_zero, window_one, guard_zero = Signal(), Signal(), Signal()
        m.d.sync += [window.eq(settings.window), guard.eq(settings.guard),
                     window_n.eq(~window), window_m1_n.eq(~(window - 1)[:ww]), window_zero.eq(window == 0),
                     window_one.eq(window == 1),
                     guard_m1_n.eq(~(guard - 1)[:ww]), guard_zero.eq(guard == 0)]

        # The range check's lower addend (see stage D), from the window and the measure's mode.
        lower_add = Signal(rw + 1)
        m.d.sync += lower_add.eq(Mux(mode == Mode.TOA, 0, window))

        # Front end, pipelined for timing. Stage A registers each acceptance and its
        # arrival; a channel accepted while the window is open is *taken* (once per measure)
        # and waits; stage B selects the lowest-index waiting channel, one per cycle; stage
        # C subtracts the anchor (one shared subtractor); stage D checks the range; stage E
        # registers the channel, or flags it rejected. Every channel goes through the same
        # stages, so the extra cycles change no difference.
        acc_q = Signal(n)
        arr_q = Array(Signal(tw, name=f"arr_q{k}") for k in range(n))
        m.d.sync += acc_q.eq(accept & armed & ~abort.replicate(n))
        for k in range(n):
            with m.If(accept[k]):
                m.d.sync += arr_q[k].eq(self.rx[k].arrival)
        taken = Signal(n)
        pend = Signal(n)
        # A channel's arrival follows stage A until the channel is taken, then it is kept
        # (stage A may already hold the channel's next acceptance).
        arrv = Array(Signal(tw, name=f"arrv{k}") for k in range(n))
        for k in range(n):
            with m.If(~taken[k]):
                m.d.sync += arrv[k].eq(arr_q[k])
        valid_b, sel_b, arr_b_n = Signal(), Signal(range(n)), Signal(tw)   # arr_b_n: ~arrival
        valid_c, sel_c, diff_c = Signal(), Signal(range(n)), Signal(tw)
        valid_d, sel_d, rel_d = Signal(), Signal(range(n)), Signal(signed(rw))
        zeros_d, ones_d, above_d, below_d = Signal(), Signal(), Signal(), Signal()
        in_flight = Signal()
        m.d.comb += in_flight.eq(pend.any() | valid_b | valid_c | valid_d)

        def front_end():
            """Stages B to E; the channels waiting in `pend` are fed in by the caller."""
            m.d.sync += valid_b.eq(0)
            for k in reversed(range(n)):
                with m.If(pend[k] & ~(pend & ((1 << k) - 1)).any()):
                    m.d.sync += [valid_b.eq(1), sel_b.eq(k), arr_b_n.eq(~arrv[k]),
                                 pend.bit_select(k, 1).eq(0)]
            # ~(~x + a) = x - a
            m.d.sync += [valid_c.eq(valid_b), sel_c.eq(sel_b), diff_c.eq(~add(arr_b_n, anchor, tw))]
            # The difference is modular: it is in [-window, window] (or [0, window] in TOA
            # mode) if its high bits are a sign extension and a narrow compare says so.
            # The bounds are additions with registered addends: low >= -window is
            # low + window >= 0 (low >= 0 in TOA mode) and low <= window is
            # low + ~window < 0, in rw + 1 bits.
            top = diff_c[rw - 1:]
            low = diff_c[:rw].as_signed()
            m.d.sync += [valid_d.eq(valid_c), sel_d.eq(sel_c), rel_d.eq(low),
                         zeros_d.eq(top == 0), ones_d.eq(top == (1 << len(top)) - 1),
                         above_d.eq(~sign_of_sum(extend(low, rw + 1), lower_add)),
                         below_d.eq(sign_of_sum(extend(low, rw + 1), Cat(window_n, Const(0b11, 2))))]
            with m.If(valid_d):
                with m.If((zeros_d | ones_d) & above_d & below_d):
                    m.d.sync += [registered.bit_select(sel_d, 1).eq(1), rel[sel_d].eq(rel_d)]
                with m.Else():
                    m.d.sync += rejected.eq(1)

        def track_burst_ends():
            for k in range(n):
                with m.If(registered[k] & ~drained[k] & ended[k]):
                    m.d.sync += [drained[k].eq(1), counts[k].eq(self.rx[k].pulses)]
                    m.d.sync += saturated[k].eq(self.rx[k].saturated)


        # drained == registered, a cycle late (drained only grows while a measure drains),
        # and the end of the drain (every burst ended, or the guard time out) a cycle later.
        all_drained, drain_done = Signal(), Signal()
        m.d.sync += all_drained.eq(drained == registered)

        # The scan that finds the first channel (pipelined: a candidate, then its compare),
        # and the record's reference offsets.
        scan = Signal(range(2 * n + 1))
        cand_ok, cand_k, cand_rel_n = Signal(), Signal(range(n)), Signal(signed(rw))   # ~offset
        compared = Signal()     # the candidate was compared with the best so far: ...
        before = Signal()       # ... and its offset is smaller
        found = Signal()
        best = Signal(range(n))
        best_rel = Signal(signed(rw))
        reference_n = Signal(signed(rw))             # ~reference
        first_off = Signal(self.timestamp_width)     # the first arrival's offset, extended

        # The close condition, a cycle late: when it holds, nothing can come in any more (the
        # window is over, or every channel is registered).
        incoming = Signal(n)
        close = Signal()

        m.d.sync += compared.eq(0)

        # The phase, one-hot (a flip-flop per phase keeps the transition logic shallow).
        phase = {name: Signal(init=name == "IDLE", name=f"phase_{name.lower()}")
                 for name in ("IDLE", "OPEN", "DRAIN", "SCAN", "REFER", "RESULT", "PUBLISH", "GUARD")}

        def goto(current, following):
            m.d.sync += [phase[current].eq(0), phase[following].eq(1)]

        with m.If(phase["IDLE"]):
            # The per-measure state is cleared while idle.
            m.d.sync += [registered.eq(0), drained.eq(0), rejected.eq(0), incomplete.eq(0),
                         saturated.eq(0), taken.eq(0), pend.eq(0),
                         valid_b.eq(0), valid_c.eq(0), valid_d.eq(0)]
            m.d.sync += [r.eq(0) for r in rel]
            m.d.sync += [c.eq(0) for c in counts]
            # The mode and the anchor follow their sources while idle and keep the values
            # of the opening cycle: the trigger's timestamp, or the arrival of the lowest-index
            # accepting channel.
            opener = Signal(tw)
            for k in reversed(range(n)):
                with m.If(acc_q[k]):
                    m.d.comb += opener.eq(arr_q[k])
            m.d.sync += [mode.eq(settings.mode), anchor.eq(Mux(settings.mode == Mode.TOA, trigger_ts, opener))]
            with m.If(abort):
                goto("IDLE", "GUARD")
            with m.Elif(settings.mode == Mode.TOA):
                with m.If(trigger_rise):
                    goto("IDLE", "OPEN")
            with m.Elif(acc_q.any()):
                goto("IDLE", "OPEN")
                m.d.sync += [pend.eq(acc_q), taken.eq(acc_q)]

        with m.If(phase["OPEN"]):
            m.d.comb += incoming.eq(acc_q & ~taken & window_ok.replicate(n))
            for k in range(n):
                with m.If(incoming[k]):
                    m.d.sync += [pend.bit_select(k, 1).eq(1), taken.bit_select(k, 1).eq(1)]
            front_end()
            track_burst_ends()
            with m.If(abort):
                goto("OPEN", "GUARD")
            with m.Elif(close):
                goto("OPEN", "DRAIN")

        with m.If(phase["DRAIN"]):
            track_burst_ends()
            m.d.sync += [scan.eq(0), cand_ok.eq(0), found.eq(0), best.eq(0), best_rel.eq(0)]
            with m.If(abort):
                goto("DRAIN", "GUARD")
            with m.Elif(drain_done):
                for k in range(n):
                    with m.If(registered[k] & ~drained[k]):
                        m.d.sync += [counts[k].eq(self.rx[k].pulses), incomplete.eq(1)]
                        m.d.sync += saturated[k].eq(self.rx[k].saturated)
                goto("DRAIN", "SCAN")

        with m.If(phase["SCAN"]):
            # Keep the registered channel with the smallest offset. Two cycles a channel,
            # for timing: load it as the candidate, then compare it with the best so far
            # (the best is updated in the cycle after, before the next compare).
            k = scan[1:][:max(1, (n - 1).bit_length())]
            m.d.sync += scan.eq(scan + 1)
            with m.If(~scan[0]):
                m.d.sync += [cand_ok.eq(registered.bit_select(k, 1)), cand_k.eq(k), cand_rel_n.eq(~rel[k])]
            with m.Else():
                # cand < best unless ~cand + best = best - cand - 1 is negative.
                m.d.sync += [compared.eq(cand_ok),
                             before.eq(~sign_of_sum(extend(cand_rel_n, rw + 1), extend(best_rel, rw + 1)))]
            with m.If(abort):
                goto("SCAN", "GUARD")
            with m.Elif(scan == 2 * n):
                goto("SCAN", "REFER")

        with m.If(phase["REFER"]):
            with m.If(mode == Mode.TOA):
                m.d.sync += reference_n.eq(~0)
            with m.Elif(registered[0]):
                m.d.sync += reference_n.eq(~rel[0])
            with m.Else():
                m.d.sync += reference_n.eq(~best_rel)
            m.d.sync += first_off.eq(Mux(registered.any(), extend(best_rel, tw), 0))
            with m.If(abort):
                goto("REFER", "GUARD")
            with m.Else():
                goto("REFER", "RESULT")

        # The record's arithmetic is done here, next to its operands; PUBLISH only copies
        # it to the outputs (which sit by the register file).
        delays = [Signal(self.delay_width, name=f"delay{k}") for k in range(n)]
        t_first = Signal(tw)
        with m.If(phase["RESULT"]):
            for k in range(n):
                # rel - reference = rel + ~reference + 1 (a missing channel's is zeroed in
                # PUBLISH: a condition here could become some bits' flip-flop reset, and
                # flip-flops of one carry chain's tile must share their controls).
                m.d.sync += delays[k].eq(add(rel[k], reference_n, rw + 1, carry=1))
            m.d.sync += t_first.eq(add(anchor, first_off, tw))
            with m.If(abort):
                goto("RESULT", "GUARD")
            with m.Else():
                goto("RESULT", "PUBLISH")

        with m.If(phase["PUBLISH"]):
            for k in range(n):
                m.d.sync += [
                    self.measure.delay[k].eq(Mux(registered[k], delays[k], 0)),
                    self.measure.pulses[k].eq(Mux(registered[k], counts[k], 0)),
                ]
            m.d.sync += [
                self.measure.done.eq(1),
                self.measure.mode.eq(mode),
                self.measure.valid.eq(registered),
                self.measure.first.eq(best),
                self.measure.t_first.eq(t_first),
                self.measure.timeout.eq(~registered.all()),
                self.measure.rejected.eq(rejected),
                self.measure.incomplete.eq(incomplete),
                self.measure.saturated.eq(saturated.any()),
            ]
            goto("PUBLISH", "GUARD")

        with m.If(phase["GUARD"]):
            with m.If(~abort & guard_over):
                goto("GUARD", "IDLE")

        with m.If(self.measure.done):
            m.d.sync += self.measure.done.eq(0)
        # The scan's update, outside the FSM: `compared` is only set in SCAN.
        with m.If(compared & (~found | before)):
            m.d.sync += [found.eq(1), best.eq(cand_k), best_rel.eq(~cand_rel_n)]
        # The counters run by state, so that no transition has to set them: elapsed counts
        # the cycles of OPEN from 1; guard_cnt the cycles since the close, or since the
        # release of an abort (abandoning a measure, or disabling, also runs a guard time,
        # so the rest of the burst cannot make a half measure). armed is cleared from the
        # close until IDLE.
        idle_or_open = Signal(init=1)      # a cycle late, for timing
        m.d.sync += idle_or_open.eq(phase["IDLE"] | phase["OPEN"])
        # elapsed + 1 <= window is elapsed < window; elapsed + 1 >= window is elapsed >=
        # window - 1 (for window >= 1); the same for the guard.
        next_ok, next_over, next_guard_over = Signal(), Signal(), Signal()
        m.d.sync += [next_ok.eq(~at_least(elapsed, window_n)), next_over.eq(at_least(elapsed, window_m1_n)),
                     next_guard_over.eq(at_least(guard_cnt, guard_m1_n))]
        first_open, first_guard = Signal(), Signal()    # the count is at its first cycle
        with m.If(~phase["OPEN"]):
            elapsed_step.load(m, 1)
        with m.Elif(~elapsed[ww]):
            elapsed_step.step(m)
        guard_reset = abort | idle_or_open
        with m.If(guard_reset):
            guard_step.load(m, 0)
        with m.Elif(~guard_cnt[ww]):
            guard_step.step(m)
        m.d.sync += [first_open.eq(~phase["OPEN"]), first_guard.eq(guard_reset)]
        m.d.comb += [
            window_ok.eq(Mux(first_open, ~window_zero, next_ok)),                  # elapsed = 1
            window_over.eq(window_zero | Mux(first_open, window_one, next_over)),
            guard_over.eq(guard_zero | (~first_guard & next_guard_over)),         # guard_cnt = 0
        ]
        with m.If(abort | ~idle_or_open):
            m.d.sync += armed.eq(0)
        with m.Else():
            m.d.sync += armed.eq(armed | quiet)

        m.d.sync += drain_done.eq(all_drained | guard_over)
        m.d.sync += close.eq(phase["OPEN"] &
                             (registered.all() | (window_over & ~in_flight & ~incoming.any())))

        m.d.comb += [
            self.open.eq(~(phase["IDLE"] | phase["GUARD"])),
            self.guarding.eq(~(phase["IDLE"] | phase["OPEN"])),
        ]
        return m
