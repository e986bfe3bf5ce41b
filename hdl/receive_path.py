"""The receive path: synchronizers, one US checker per receiver, the timestamp counter and the capture unit."""

from amaranth import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

from .arith import SplitIncrement
from .capture import Capture, MeasureSignature
from .params import ReceiveParams
from .us_checker import USChecker


__all__ = ["ReceivePath"]


class ReceivePath(wiring.Component):
    """Comparator pins in, measures out.

    Each comparator output and the trigger pass through a two-stage synchronizer (they are
    asynchronous to the clock); the same two-cycle latency on every input cancels out of
    every difference, so an arrival is known to the sampling uncertainty of ±1 cycle.

    The setting inputs carry the defaults of :class:`ReceiveParams` as their reset values
    (in simulation; in the generated Verilog they are ports driven by the register file).

    Parameters
    ----------
    params : ReceiveParams
        Clock frequency, channel count and counter widths.
    timestamp_init : int
        Reset value of the timestamp counter (to test wrap-around). Default 0.

    Members
    -------
    rx : In(channels)
        Comparator outputs, asynchronous.
    trigger : In(1)
        RF trigger (TOA mode), asynchronous.
    enable, mode, clear : In(1)
        Control; see :class:`Capture`.
    pulses_required, period_min, period_max, min_high : In
        US checker settings (pulse count; cycles).
    window, guard : In(window_width)
        Measurement window and guard time, cycles.
    measure : Out(MeasureSignature)
        The last measure.
    timestamp : Out(timestamp_width)
        The free-running counter, for the register file.
    open, guarding : Out(1)
        Capture status.
    rx_sync : Out(channels)
        The synchronized comparator outputs (to watch in a trace).
    """

    def __init__(self, params=ReceiveParams(), *, timestamp_init=0):
        if not isinstance(params, ReceiveParams):
            raise TypeError(f"params must be a ReceiveParams, not {params!r}")
        if not isinstance(timestamp_init, int) or not 0 <= timestamp_init < (1 << params.timestamp_width):
            raise ValueError(f"timestamp reset value must fit {params.timestamp_width} bits, "
                             f"not {timestamp_init!r}")
        self.params = params
        self.timestamp_init = timestamp_init
        p = params
        super().__init__({
            "rx":              In(p.channels),
            "trigger":         In(1),
            "enable":          In(1, init=1),
            "mode":            In(1),
            "clear":           In(1),
            "pulses_required": In(p.pulse_width, init=p.default_pulses_required),
            "period_min":      In(p.period_width, init=p.default_period_min_cyc),
            "period_max":      In(p.period_width, init=p.default_period_max_cyc),
            "min_high":        In(p.period_width, init=p.default_min_high_cyc),
            "window":          In(p.window_width, init=p.default_window_cyc),
            "guard":           In(p.window_width, init=p.default_guard_cyc),
            "measure":         Out(MeasureSignature(channels=p.channels, timestamp_width=p.timestamp_width,
                                                    delay_width=p.delay_width, pulse_width=p.pulse_width)),
            "timestamp":       Out(p.timestamp_width, init=timestamp_init),
            "open":            Out(1),
            "guarding":        Out(1),
            "rx_sync":         Out(p.channels),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params

        # Free-running timestamp; it wraps by design (see Capture).
        SplitIncrement(self.timestamp).step(m)

        trigger_sync = Signal()
        m.submodules.trigger_sync = FFSynchronizer(self.trigger, trigger_sync)

        m.submodules.capture = capture = Capture(
            channels=p.channels, timestamp_width=p.timestamp_width,
            window_width=p.window_width, pulse_width=p.pulse_width)

        for k in range(p.channels):
            m.submodules[f"rx{k}_sync"] = FFSynchronizer(self.rx[k], self.rx_sync[k])
            checker = USChecker(period_width=p.period_width, timestamp_width=p.timestamp_width,
                                pulse_width=p.pulse_width)
            m.submodules[f"checker{k}"] = checker
            m.d.comb += [
                checker.rx.eq(self.rx_sync[k]),
                checker.timestamp.eq(self.timestamp),
                checker.pulses_required.eq(self.pulses_required),
                checker.period_min.eq(self.period_min),
                checker.period_max.eq(self.period_max),
                checker.min_high.eq(self.min_high),
            ]
            wiring.connect(m, checker.train, capture.rx[k])

        m.d.comb += [
            capture.timestamp.eq(self.timestamp),
            capture.trigger.eq(trigger_sync),
            capture.enable.eq(self.enable),
            capture.mode.eq(self.mode),
            capture.clear.eq(self.clear),
            capture.window.eq(self.window),
            capture.guard.eq(self.guard),
            self.open.eq(capture.open),
            self.guarding.eq(capture.guarding),
        ]
        wiring.connect(m, capture.measure, wiring.flipped(self.measure))
        return m
