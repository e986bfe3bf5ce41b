"""The receive path: synchronizers, one US checker per receiver, the timestamp counter and the capture unit."""

from amaranth import Cat, Module, ResetInserter, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

from .arith import SplitIncrement
from .capture import Capture, MeasureSignature
from .edge_stamp import EdgeStamps
from .params import ReceiveParams
from .replay import EngineReplay, replay_delay
from .settings import settings_defaults, settings_layout
from .pulses import CheckerLimits
from .train_engine import ENGINE_LOOP, ENGINE_STAGES, TrainEngine
from .us_checker import USChecker


__all__ = ["ReceivePath", "STRUCTURES"]

#: The receive path's structures: one US checker per channel (the default), or the
#: event-driven front, the shared train engine and the replay (issue 33).
STRUCTURES = ("checkers", "engine")


class ReceivePath(wiring.Component):
    """Comparator pins in, measures out.

    Each comparator output and the trigger pass through a two-stage synchronizer (they are
    asynchronous to the clock); the same two-cycle latency on every input cancels out of
    every difference, so an arrival is known to the sampling uncertainty of ±1 cycle.

    The settings come in one port (:func:`hdl.settings.settings_layout`): the checker group
    is registered once with its derived values (:class:`~hdl.pulses.CheckerLimits`) and
    shared by every US checker, the capture group goes to the capture unit. Its reset value is
    the defaults of :class:`ReceiveParams` (in simulation; in the generated Verilog it is a
    port driven by the register file).

    Parameters
    ----------
    params : ReceiveParams
        Clock frequency, channel count and counter widths.
    timestamp_init : int
        Reset value of the timestamp counter (to test wrap-around). Default 0.
    fast_forward : bool
        Simulation only: add ``skip``, ``settled`` and ``span`` (below; see
        :class:`soc.peripheral.Peripheral`). Not with ``structure="engine"``.
    structure : "checkers" or "engine"
        ``"checkers"`` (default): one :class:`USChecker` per channel. ``"engine"``: the
        per-channel front (:class:`~hdl.edge_stamp.EdgeStamps`), one shared
        :class:`~hdl.train_engine.TrainEngine` and the :class:`~hdl.replay.EngineReplay`,
        with the capture unit on a timeline delayed by ``delay`` cycles (its timestamp, the
        trigger and the ``enable``, ``mode`` and ``clear`` settings delayed alike, held in
        reset for the first ``delay`` cycles, so that its first cycle stands for the
        checkers' first): the same records, each published ``delay`` cycles later, under
        the engine's exactness conditions (``min_high >= period - 1``, ``period_max >=
        min_high + period``, no merged edges, settings steady) and but for the cases
        :class:`~hdl.replay.EngineReplay` lists. ``open`` and ``guarding`` are the delayed
        unit's; ``timestamp`` is not delayed. (The engine's state is in RAM, which a reset
        does not clear: a reset while trains are under way is not the checkers'.)
    engine_ram : "lut" or "block"
        (``structure="engine"``) Where the engine keeps the channels' state
        (:class:`~hdl.train_engine.TrainEngine`'s ``ram``): LUT RAM (default; Xilinx) or
        block RAM (iCE40, which has no LUT RAM); the same outcomes, cycle for cycle.

    Members
    -------
    rx : In(channels)
        Comparator outputs, asynchronous.
    trigger : In(1)
        RF trigger (TOA mode), asynchronous.
    settings : In(settings_layout(params))
        The run-time settings; see :class:`USChecker` and :class:`Capture`.
    measure : Out(MeasureSignature)
        The last measure.
    timestamp : Out(timestamp_width)
        The free-running counter, for the register file.
    open, guarding : Out(1)
        Capture status.
    rx_sync : Out(channels)
        The synchronized comparator outputs (to watch in a trace).
    skip : In(32)
        (``fast_forward``) This cycle stands for ``1 + skip`` cycles: the timestamp and the
        counters of the capture unit advance by that much. Only while ``settled`` and
        ``skip <= span``.
    settled : Out(1)
        (``fast_forward``) Every checker is waiting and the capture unit is settled: with
        steady inputs, the state settles within a few cycles, after which only the
        counters above change.
    span : Out(32)
        (``fast_forward``) The capture unit's span.
    """

    def __init__(self, params=ReceiveParams(), *, timestamp_init=0, fast_forward=False, structure="checkers",
                 engine_ram="lut"):
        if structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {', '.join(STRUCTURES)}, not {structure!r}")
        if structure == "engine" and fast_forward:
            raise NotImplementedError("fast-forward is not implemented for the engine structure "
                                      "(the replay's pending events are not part of its settled state)")
        if not isinstance(params, ReceiveParams):
            raise TypeError(f"params must be a ReceiveParams, not {params!r}")
        if not isinstance(timestamp_init, int) or not 0 <= timestamp_init < (1 << params.timestamp_width):
            raise ValueError(f"timestamp reset value must fit {params.timestamp_width} bits, "
                             f"not {timestamp_init!r}")
        self.params = params
        self.timestamp_init = timestamp_init
        self.fast_forward = fast_forward
        self.structure = structure
        if engine_ram not in ("lut", "block"):
            raise ValueError(f"the engine's state is kept in \"lut\" or \"block\" RAM, not {engine_ram!r}")
        self.engine_ram = engine_ram
        p = params
        #: The engine's service period (``structure="engine"``).
        self.period = max(p.channels, ENGINE_LOOP)
        #: Cycles the capture unit's timeline lags the checkers' (0 with the checkers).
        self.delay = replay_delay(self.period) if structure == "engine" else 0
        super().__init__({
            **({"skip": In(32), "settled": Out(1), "span": Out(32)} if fast_forward else {}),
            "rx":              In(p.channels),
            "trigger":         In(1),
            "settings":        In(settings_layout(p), init=settings_defaults(p)),
            "measure":         Out(MeasureSignature.of(p)),
            "timestamp":       Out(p.timestamp_width, init=timestamp_init),
            "open":            Out(1),
            "guarding":        Out(1),
            "rx_sync":         Out(p.channels),
        })

    def elaborate(self, platform):
        if self.structure == "engine":
            return self._elaborate_engine()
        m = Module()
        p = self.params

        # Free-running timestamp; it wraps by design (see Capture).
        if self.fast_forward:
            SplitIncrement(self.timestamp).advance(m, self.skip)
        else:
            SplitIncrement(self.timestamp).step(m)

        trigger_sync = Signal()
        m.submodules.trigger_sync = FFSynchronizer(self.trigger, trigger_sync)

        m.submodules.capture = capture = Capture(
            channels=p.channels, timestamp_width=p.timestamp_width,
            window_width=p.window_width, pulse_width=p.pulse_width, edge_pulses=p.edge_pulses,
            fast_forward=self.fast_forward)
        waiting = []
        # The checkers' settings, registered with their derived values once for all of them.
        m.submodules.limits = limits = CheckerLimits(period_width=p.period_width, pulse_width=p.pulse_width,
                                                     edge_pulses=p.edge_pulses)
        m.d.comb += limits.settings.eq(self.settings.checker)

        for k in range(p.channels):
            m.submodules[f"rx{k}_sync"] = FFSynchronizer(self.rx[k], self.rx_sync[k])
            checker = USChecker(period_width=p.period_width, timestamp_width=p.timestamp_width,
                                pulse_width=p.pulse_width, edge_pulses=p.edge_pulses, shared_limits=True,
                                fast_forward=self.fast_forward)
            m.submodules[f"checker{k}"] = checker
            if self.fast_forward:
                waiting.append(checker.waiting)
            m.d.comb += [
                checker.rx.eq(self.rx_sync[k]),
                checker.timestamp.eq(self.timestamp),
            ]
            wiring.connect(m, limits.limits, checker.limits)
            wiring.connect(m, checker.train, capture.rx[k])

        m.d.comb += [
            capture.timestamp.eq(self.timestamp),
            capture.trigger.eq(trigger_sync),
            capture.settings.eq(self.settings.capture),
            self.open.eq(capture.open),
            self.guarding.eq(capture.guarding),
        ]
        wiring.connect(m, capture.measure, wiring.flipped(self.measure))
        if self.fast_forward:
            m.d.comb += [capture.skip.eq(self.skip), self.span.eq(capture.span),
                         self.settled.eq(Cat(*waiting).all() & capture.settled)]
        return m

    def _elaborate_engine(self):
        m = Module()
        p, n, D = self.params, self.params.channels, self.delay
        SplitIncrement(self.timestamp).step(m)
        trigger_sync = Signal()
        m.submodules.trigger_sync = FFSynchronizer(self.trigger, trigger_sync)
        for k in range(n):
            m.submodules[f"rx{k}_sync"] = FFSynchronizer(self.rx[k], self.rx_sync[k])

        m.submodules.front = front = EdgeStamps(n, period=self.period, synchronize=False)
        self.front = front      # (for a test: its overload count)
        m.submodules.engine = engine = TrainEngine(
            channels=n, period=self.period, width=front.width, period_width=p.period_width,
            pulse_width=p.pulse_width, timestamp_width=p.timestamp_width, timestamp_init=self.timestamp_init,
            edge_pulses=p.edge_pulses, quiet=True, ram=self.engine_ram)
        if self.engine_ram == "block":
            m.d.comb += engine.next_channel.eq(front.next_channel)
        m.d.comb += [front.rx.eq(self.rx_sync), front.timestamp.eq(self.timestamp[:front.width]),
                     engine.timestamp.eq(self.timestamp), engine.settings.eq(self.settings.checker)]
        m.d.comb += [getattr(engine, name).eq(getattr(front, name))
                     for name in ("present", "channel", "rise", "fall", "rose", "fell", "fall_first", "high",
                                  "merged")]

        # The engine's outputs are a presentation's ENGINE_STAGES cycles after it.
        valid = front.present
        for i in range(ENGINE_STAGES):
            later = Signal(name=f"presented_{i + 1}")
            m.d.sync += later.eq(valid)
            valid = later
        m.submodules.replay = replay = EngineReplay(engine, timestamp_width=p.timestamp_width,
                                                    edge_pulses=p.edge_pulses)
        m.d.comb += [replay.timestamp.eq(self.timestamp), replay.quiet_valid.eq(valid),
                     replay.required_is1.eq(self.settings.checker.pulses_required <= 1)]
        m.d.comb += [getattr(replay, name).eq(getattr(engine, name)) for name in replay.event_names]

        # The capture unit, D cycles behind: held in reset for the first D cycles, its
        # timestamp, trigger and enable, mode and clear delayed alike.
        capture = Capture(channels=n, timestamp_width=p.timestamp_width, window_width=p.window_width,
                          pulse_width=p.pulse_width, edge_pulses=p.edge_pulses, arrival_port=True, edge_put=True)
        starting = Signal(range(D + 1), init=D)
        with m.If(starting != 0):
            m.d.sync += starting.eq(starting - 1)
        m.submodules.capture = ResetInserter(starting != 0)(capture)

        def delayed(value, name):
            for i in range(D):
                later = Signal.like(value, name=f"{name}_d{i + 1}")
                m.d.sync += later.eq(value)
                value = later
            return value

        s, cs = self.settings.capture, capture.settings
        m.d.comb += [capture.timestamp.eq(self.timestamp - D), capture.trigger.eq(delayed(trigger_sync, "trigger")),
                     cs.enable.eq(delayed(s.enable, "enable")), cs.mode.eq(delayed(s.mode, "mode")),
                     cs.clear.eq(delayed(s.clear, "clear")), cs.window.eq(s.window), cs.guard.eq(s.guard)]
        for k in range(n):
            wiring.connect(m, replay.train[k], capture.rx[k])
        m.d.comb += [replay.arrival_addr.eq(capture.arrival_addr), capture.arrival_data.eq(replay.arrival_data)]
        if p.edge_pulses:
            m.d.comb += [replay.base_addr.eq(capture.base_addr), capture.base_data.eq(replay.base_data),
                         replay.capture_reset.eq(starting != 0),
                         capture.edge_put.eq(replay.put), capture.edge_put_channel.eq(replay.put_channel),
                         capture.edge_put_index.eq(replay.put_index), capture.edge_put_rise.eq(replay.put_rise),
                         capture.edge_put_fall.eq(replay.put_fall), replay.put_taken.eq(capture.edge_put_taken)]
        m.d.comb += [self.open.eq(capture.open), self.guarding.eq(capture.guarding)]
        wiring.connect(m, capture.measure, wiring.flipped(self.measure))
        return m
