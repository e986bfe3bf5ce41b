"""The capture unit: turns the acceptances of N US checkers into measures (seed 002 §4, seed 000 §4–5.2)."""

from amaranth import Cat, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .arith import add, extend
from .capture_parts import ChannelBook, FirstChannel, FrontEnd, MeasureTimer
from .edge_store import EdgeStore, edge_block
from .fsm import OneHotFSM
from .settings import Mode, group_layout
from .us_checker import EDGE_WIDTH, TrainSignature


__all__ = ["Mode", "MeasureSignature", "MeasureTimer", "FrontEnd", "ChannelBook", "FirstChannel", "Result",
           "Capture"]


class MeasureSignature(wiring.Signature):
    """A closed measure, as the capture unit presents it.

    Every member but ``done`` holds its value from the cycle of ``done`` until the consumer
    is ``ready`` again: the consumer reads the record from the measure's own registers,
    without a copy. The producer changes them only while ``ready`` and strobes ``done``
    only while ``ready``.

    Members
    -------
    done : Out(1)
        Strobe, one cycle: a new measure is presented.
    ready : In(1)
        The consumer can take a measure (it has finished reading the last one). Reset
        value 1: a unit with no consumer presents every measure.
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

    With ``edge_pulses`` (the edges of the first pulses of each registered train):

    edge_addr : In(range((edge_block + 1) * channels))
    edge_data : Out(32)
        Read port of the edge store (:class:`~hdl.edge_store.EdgeStore`, two cycles
        of latency). Word ``k * edge_block + i`` holds pulse i of channel k as ``rise | fall
        << 16``, cycles from the channel's first rising edge (0 for ``i >= count``). Word
        ``channels * edge_block + k`` is channel k's centre word, ``sum | count << 24``:
        ``count`` pulses of its train were timed (``centre_pulses``, or fewer for a shorter
        train; 0 for a channel that is not valid) and ``sum`` is the sum of their rising
        and falling edges, cycles from the channel's first rising edge, so that the mean
        centre of those pulses is ``delay[k] + sum / (2 * count)`` (minus the same term of
        the reference channel in DTOA mode).
    """

    @classmethod
    def of(cls, params):
        """The signature for a :class:`~hdl.params.ReceiveParams`."""
        return cls(channels=params.channels, timestamp_width=params.timestamp_width,
                   delay_width=params.delay_width, pulse_width=params.pulse_width,
                   edge_pulses=params.edge_pulses)

    def __init__(self, *, channels, timestamp_width, delay_width, pulse_width, edge_pulses=0):
        edges = {}
        if edge_pulses:
            size = (edge_block(edge_pulses) + 1) * channels
            edges = {"edge_addr": In(range(size)), "edge_data": Out(32)}
        super().__init__({
            **edges,
            "done":       Out(1),
            "ready":      In(1, init=1),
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


class Result(wiring.Component):
    """The record's arithmetic, next to its operands, in three steps of a cycle each.

    ``refer``: the reference offset (the trigger in TOA mode, else channel 0 if registered,
    else the first channel) and the first arrival's offset. ``compute``: each channel's
    offset minus the reference (zero for a missing channel), the pulse counts and the first
    arrival's timestamp, straight into the measure's registers. ``publish``: the flags,
    with ``done`` for a cycle. (So the delays, counts and ``t_first`` of ``measure`` change
    in the cycle before ``done``; the ring takes them with ``done``.)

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
    edge_addr : Out(range(edge store)), edge_data : In(32)
        (With ``edge_pulses``.) The edge store's read port, passed on to ``measure``.
    measure : Out(MeasureSignature)
    """

    def __init__(self, *, channels, timestamp_width, window_width, pulse_width, edge_pulses=0):
        self.channels, self.timestamp_width, self.window_width = channels, timestamp_width, window_width
        self.edge_pulses = edge_pulses
        rw = window_width + 1
        edges = {}
        if edge_pulses:
            size = (edge_block(edge_pulses) + 1) * channels
            edges = {"edge_addr": Out(range(size)), "edge_data": In(32)}
        super().__init__({
            **edges,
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
                                                delay_width=window_width + 2, pulse_width=pulse_width,
                                                edge_pulses=edge_pulses)),
        })

    def elaborate(self, platform):
        m = Module()
        n, tw, rw = self.channels, self.timestamp_width, self.window_width + 1
        registered, measure = self.registered, self.measure
        reference_n = Signal(signed(rw))             # ~reference
        first_off = Signal(tw)                       # the first arrival's offset, extended
        with m.If(self.refer):
            with m.If(self.toa):
                m.d.sync += reference_n.eq(~0)
            with m.Elif(registered[0]):
                m.d.sync += reference_n.eq(~self.offset[0])
            with m.Else():
                m.d.sync += reference_n.eq(~self.best_offset)
            m.d.sync += first_off.eq(Mux(registered.any(), extend(self.best_offset, tw), 0))
        # The delays and counts in registers without a reset: a missing channel is zeroed
        # through each flip-flop's synchronous reset pin, the same for every bit of a carry
        # chain, which a second (the domain's) reset would push into a LUT a bit (xc3sa: 119
        # LUTs of this block, 87 of the flattened receiver). Nothing reads them before
        # `done`, which the domain's reset clears.
        delay = [Signal.like(measure.delay[k], reset_less=True, name=f"delay_{k}") for k in range(n)]
        pulses = [Signal.like(measure.pulses[k], reset_less=True, name=f"pulses_{k}") for k in range(n)]
        m.d.comb += [*(measure.delay[k].eq(delay[k]) for k in range(n)),
                     *(measure.pulses[k].eq(pulses[k]) for k in range(n))]
        with m.If(self.compute):
            # Into the measure's registers, a cycle before `done`.
            for k in range(n):
                with m.If(registered[k]):
                    m.d.sync += [delay[k].eq(add(self.offset[k], reference_n, rw + 1, carry=1)),  # rel - reference
                                 pulses[k].eq(self.pulses[k])]
                with m.Else():
                    m.d.sync += [delay[k].eq(0), pulses[k].eq(0)]
            m.d.sync += measure.t_first.eq(add(self.anchor, first_off, tw))
        with m.If(self.publish):
            m.d.sync += [measure.done.eq(1), measure.mode.eq(self.toa), measure.valid.eq(registered),
                         measure.first.eq(self.best),
                         measure.timeout.eq(~registered.all()), measure.rejected.eq(self.rejected),
                         measure.incomplete.eq(self.incomplete), measure.saturated.eq(self.saturated)]
        with m.If(measure.done):
            m.d.sync += measure.done.eq(0)
        if self.edge_pulses:
            m.d.comb += [self.edge_addr.eq(measure.edge_addr), measure.edge_data.eq(self.edge_data)]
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
    and the differences (``2 * channels + 4`` cycles, and waits for ``measure.ready``
    before it writes them) and strobes ``measure.done``.

    *Guard*: acceptances are ignored until ``guard`` cycles after the close. A channel also
    stays *disarmed* after the guard until its checker has been quiet once: a channel still
    ringing (or hearing an echo) when the guard ends cannot start a half measure.
    *A lone train* (a DTOA measure that closed with its opening channel alone, flagged
    ``timeout``: a noise train, or a burst the other receivers missed) is published but
    runs no guard time: there is no burst of several receivers whose echoes the guard
    would keep out, and a guard after a noise train would swallow the next real burst.
    Its channels stay disarmed until quiet once, as after any close.

    *Edges* (with ``edge_pulses``): from idle until the drain ends, an :class:`EdgeStore`
    takes the pairs of edges the checkers offer (``rx[k].edge``) into a block RAM; after
    the scan it sums each registered channel's pairs into its centre word (``n *
    edge_block + 5`` cycles); the record reads both from there (``measure.edge_addr`` /
    ``edge_data``). A checker keeps presenting the
    train of a taken channel (``rx[k].hold``, from its taking until idle), and every
    checker while the store is not taking pairs; a guard time also lasts until the
    record is read (``measure.ready``), so that the next measure's edges cannot reach
    the store before.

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
    edge_pulses : int
        Pulses whose edges a record keeps per channel (0: none, the default).
    fast_forward : bool
        Simulation only: add ``skip``, ``settled`` and ``span`` (below).
    arrival_port : bool
        Read the channels' arrivals from a memory the caller keeps, through two
        asynchronous read ports (``arrival_addr`` / ``arrival_data`` for the front end,
        ``base_addr`` / ``base_data`` for the edge store), instead of ``rx[k].arrival``
        (the event-driven receive path, :class:`hdl.receive_path.ReceivePath`). The caller
        keeps ``rx[k].hold``'s meaning: a held channel's word does not change.
    edge_put : bool
        The edge store takes one pair a cycle from ``edge_put`` (``edge_put_channel``,
        ``_index``, ``_rise``, ``_fall``; ``edge_put_taken`` says it was taken: while the
        store runs) instead of the channels' handshakes (``rx[k].edge``...; their
        ``centre_count`` and ``hold`` stay). With ``edge_pulses``.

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
    skip : In(32)
        (``fast_forward``) This cycle stands for ``1 + skip`` cycles (the timestamp steps
        that much too): the guard timer, the trigger's timestamp and, idle in TOA mode, the
        anchor follow. Only while ``settled`` and ``skip <= span``.
    settled : Out(1)
        (``fast_forward``) Idle, or in the guard time and not near its end: with steady
        inputs, only the counters above change.
    span : Out(32)
        (``fast_forward``) The most cycles a skip may leave out (the guard timer's span in
        the guard time, unbounded when idle).

    Attributes
    ----------
    window_timer, guard_timer, front, book, scan, result
        The parts, made with the unit (``tests/test_formal.py`` states its auxiliary
        invariants on their ports).
    """

    def __init__(self, *, channels=3, timestamp_width=32, window_width=23, pulse_width=8, edge_pulses=0,
                 fast_forward=False, arrival_port=False, edge_put=False):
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
        self.edge_pulses = edge_pulses
        self.fast_forward = fast_forward
        self.arrival_port, self.put_edges = arrival_port, edge_put
        puts = ({"edge_put": In(1), "edge_put_channel": In(range(channels)), "edge_put_index": In(range(edge_pulses)),
                 "edge_put_rise": In(EDGE_WIDTH), "edge_put_fall": In(EDGE_WIDTH), "edge_put_taken": Out(1)}
                if edge_put and edge_pulses else {})
        ports = ({"arrival_addr": Out(range(channels)), "arrival_data": In(timestamp_width),
                  **({"base_addr": Out(range(channels)), "base_data": In(EDGE_WIDTH)} if edge_pulses else {})}
                 if arrival_port else {})
        train = TrainSignature(timestamp_width=timestamp_width, pulse_width=pulse_width, edge_pulses=edge_pulses)
        #: High while exactly one phase flag is set (for the formal check; not a port).
        self.phases_one_hot = Signal()
        super().__init__({
            **({"skip": In(32), "settled": Out(1), "span": Out(32)} if fast_forward else {}),
            **ports, **puts,
            "rx":        In(train).array(channels),
            "timestamp": In(timestamp_width),
            "trigger":   In(1),
            "settings":  In(group_layout("capture", window_width=window_width),
                            init={"enable": 1, "window": (1 << window_width) - 1,
                                  "guard": (1 << window_width) - 1}),
            "measure":   Out(MeasureSignature(channels=channels, timestamp_width=timestamp_width,
                                              delay_width=self.delay_width, pulse_width=pulse_width,
                                              edge_pulses=edge_pulses)),
            "open":      Out(1),
            "guarding":  Out(1),
        })
        # The parts (attributes, so that a formal check can state invariants on their ports).
        n, tw, ww, pw = channels, timestamp_width, window_width, pulse_width
        self.window_timer = MeasureTimer(ww, start=1)     # cycles since the opening
        self.guard_timer = MeasureTimer(ww, start=0, fast_forward=fast_forward)   # cycles since the close
        self.front = FrontEnd(channels=n, timestamp_width=tw, window_width=ww, arrival_port=arrival_port)
        self.book = ChannelBook(channels=n, window_width=ww, pulse_width=pw)
        self.scan = FirstChannel(channels=n, window_width=ww)
        self.result = Result(channels=n, timestamp_width=tw, window_width=ww, pulse_width=pw,
                             edge_pulses=edge_pulses)
        if edge_pulses:
            self.edges = EdgeStore(channels=n, edge_pulses=edge_pulses, edge_width=EDGE_WIDTH,
                                   arrival_port=arrival_port, direct=edge_put)

    def elaborate(self, platform):
        m = Module()
        n, tw, ww = self.channels, self.timestamp_width, self.window_width
        settings = self.settings
        accept = Cat(ch.accept for ch in self.rx)

        m.submodules.window_timer = window = self.window_timer
        m.submodules.guard_timer = guard = self.guard_timer
        m.submodules.front = front = self.front
        m.submodules.book = book = self.book
        m.submodules.scan = scan = self.scan
        m.submodules.result = result = self.result

        # The trigger's rising edge and its timestamp, registered: the checkers' acceptances
        # come through registered outputs too, so the trigger keeps its place among them.
        trigger_prev, trigger_rise, trigger_ts = Signal(), Signal(), Signal(tw)
        # (A fast-forward's skip: the timestamp of the last cycle it stands for. Only in
        # the simulation's netlist: an adder of 0 is not always optimized away.)
        def skipped(value):
            return (value + self.skip)[:tw] if self.fast_forward else value
        m.d.sync += [trigger_prev.eq(self.trigger), trigger_rise.eq(self.trigger & ~trigger_prev),
                     trigger_ts.eq(skipped(self.timestamp))]
        # enable low or clear, registered: it fans out to most of the unit.
        abort = Signal()
        m.d.sync += abort.eq(~settings.enable | settings.clear)
        # The measure's mode and anchor (the trigger's timestamp, or the opening arrival).
        mode, anchor = Signal(Mode), Signal(tw)
        armed = Signal(n)       # channel quiet at least once since the last close or reset
        close, drain_done = Signal(), Signal()

        # One flip-flop a phase (hdl.fsm: a binary m.FSM measured 47.8 MHz on the iCEBreaker).
        phases = ("IDLE", "OPEN", "DRAIN", "SCAN", *(("CENTRE",) if self.edge_pulses else ()),
                  "REFER", "RESULT", "PUBLISH", "GUARD")
        fsm = OneHotFSM(m, phases, init="IDLE", name="phase")
        m.d.comb += self.phases_one_hot.eq(fsm.one_hot)
        with fsm.state("IDLE"):
            # The mode (and in TOA mode the anchor, the trigger's timestamp) follow their
            # sources while idle and keep the values of the opening cycle. A DTOA anchor
            # comes from the front end's stage B in the measure's first cycle.
            m.d.sync += mode.eq(settings.mode)
            with m.If(settings.mode == Mode.TOA):
                m.d.sync += anchor.eq(skipped(trigger_ts))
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
        steps = [("DRAIN", "SCAN", drain_done), ("SCAN", "REFER", scan.last),
                 ("REFER", "RESULT", self.measure.ready), ("RESULT", "PUBLISH", 1)]
        if self.edge_pulses:
            steps[1:2] = [("SCAN", "CENTRE", scan.last), ("CENTRE", "REFER", self.edges.summed)]
        for state, following, done in steps:
            with fsm.state(state):
                with m.If(abort):
                    fsm.next("GUARD")
                with m.Elif(done):
                    fsm.next(following)
        with fsm.state("PUBLISH"):
            fsm.next("GUARD")
        # A lone train (see the class docstring): set as it is published, so an abandoned
        # measure keeps its guard time.
        lone = Signal()
        registered = book.registered
        with m.If(fsm.ongoing("PUBLISH")):
            m.d.sync += lone.eq((mode == Mode.DTOA) & ((registered & (registered - 1)) == 0))
        with m.Elif(fsm.ongoing("IDLE") | abort):
            m.d.sync += lone.eq(0)
        with fsm.state("GUARD"):
            with m.If(~abort & (guard.reached | lone) & (self.measure.ready if self.edge_pulses else 1)):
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
        if self.arrival_port:
            m.d.comb += [self.arrival_addr.eq(front.arrival_addr), front.arrival_data.eq(self.arrival_data)]
        else:
            m.d.comb += [front.arrival[k].eq(self.rx[k].arrival) for k in range(n)]
        with m.If(front.opener_ready):
            m.d.sync += anchor.eq(front.opener)
        if not self.edge_pulses:
            m.d.comb += [self.rx[k].hold.eq(front.hold[k]) for k in range(n)]

        m.d.comb += [book.clear.eq(idle), book.track.eq(opened | draining),
                     book.finish.eq(draining & drain_done), book.present.eq(front.present),
                     book.hit.eq(front.hit), book.miss.eq(front.miss),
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
        if self.edge_pulses:
            self._edges(m, fsm, front)

        # The close, a cycle late: when it holds, nothing can come in any more (the window
        # is over, or every channel is registered); the end of the drain (every burst
        # ended, or the guard time out) likewise.
        m.d.sync += [close.eq(opened & (book.registered.all() |
                                        (window.reached & ~front.in_flight & ~front.incoming.any()))),
                     drain_done.eq(book.all_drained | guard.reached)]
        m.d.comb += [self.open.eq(~(idle | fsm.ongoing("GUARD"))), self.guarding.eq(~(idle | opened))]
        if self.fast_forward:
            guarding = fsm.ongoing("GUARD")
            m.d.comb += [guard.skip.eq(self.skip),
                         self.settled.eq(idle | guarding & ~guard.near & ~lone),
                         self.span.eq(Mux(guarding, guard.span, ~0))]
        return m

    def _edges(self, m, fsm, front):
        """The edge store, the checkers' hold, and what the record takes of them."""
        n, result = self.channels, self.result
        m.submodules.edges = store = self.edges
        # The store takes pairs from idle until the drain ends (a cycle late, from a
        # flip-flop: it fans out to every checker; the scan gives the last pair taken time
        # to be counted before the sums are made, in CENTRE).
        run, run_next = Signal(), Signal()
        m.d.comb += run_next.eq(fsm.ongoing("IDLE") | fsm.ongoing("OPEN") | fsm.ongoing("DRAIN"))
        m.d.sync += run.eq(run_next)
        m.d.comb += front.freeze.eq(~run_next)
        m.d.comb += [store.run.eq(run), store.sum.eq(fsm.ongoing("CENTRE")),
                     store.read_addr.eq(result.edge_addr), result.edge_data.eq(store.read_data)]
        if self.put_edges:
            m.d.comb += [store.put.eq(self.edge_put), store.put_channel.eq(self.edge_put_channel),
                         store.put_index.eq(self.edge_put_index), store.put_rise.eq(self.edge_put_rise),
                         store.put_fall.eq(self.edge_put_fall), self.edge_put_taken.eq(store.put_taken)]
        else:
            m.d.comb += store.edge.eq(Cat(ch.edge for ch in self.rx))
        for k in range(n):
            if not self.put_edges:
                m.d.comb += [store.index[k].eq(self.rx[k].edge_index), store.rise[k].eq(self.rx[k].edge_rise),
                             store.fall[k].eq(self.rx[k].edge_fall), self.rx[k].edge_taken.eq(store.taken[k])]
            m.d.comb += [self.rx[k].hold.eq(front.keep[k]),
                         store.count[k].eq(Mux(self.book.registered[k], self.rx[k].centre_count, 0))]
            if not self.arrival_port:
                m.d.comb += store.arrival[k].eq(self.rx[k].arrival[:EDGE_WIDTH])
        if self.arrival_port:
            m.d.comb += [self.base_addr.eq(store.base_addr), store.base_data.eq(self.base_data)]
