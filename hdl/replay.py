"""The event-driven receive path's replay (issue 33, step 4): the shared train engine's
events, which come out of order across channels, re-presented per channel as the US
checker's :class:`~hdl.us_checker.TrainSignature` on a timeline delayed by a constant, for
an unchanged :class:`~hdl.capture.Capture` that runs on that delayed timeline."""

from amaranth import Cat, Module, Mux, Signal
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .train_engine import ENGINE_STAGES
from .us_checker import EDGE_WIDTH, TrainSignature


__all__ = ["replay_delay", "EngineReplay"]


def replay_delay(period):
    """``D``, the cycles the capture unit's timeline lags the comparators' behind the engine
    (:class:`EngineReplay`): ``period + ENGINE_STAGES + 1`` for a service period ``period``."""
    return period + ENGINE_STAGES + 1


class EngineReplay(wiring.Component):
    """The engine's events of each channel, re-presented at their own cycles plus ``D``.

    *Windows.* The engine's events of a presentation (made at cycle ``c`` of the front, out
    at ``c + ENGINE_STAGES``) stand for cycles of one window of ``period`` cycles, fixed by
    the front's interval (``s = c - 1 - period .. e = c - 2``): acceptances, ends and pairs
    for ``[s + 2, e + 2]``, quiet changes for ``[s + 1, e + 1]`` (``TrainEngine``'s
    documentation). A channel's windows follow one another without overlap, one a service
    period. With ``D = period + ENGINE_STAGES + 1`` (:func:`replay_delay`) each window is
    replayed (at its cycles plus ``D``) in exactly the ``period`` cycles after its events are
    registered here, before the channel's next presentation replaces them: the quiet
    changes straight from the engine's outputs, the others through one shared register
    stage (their window lies a cycle later). So each channel keeps *one* presentation's
    events (a flag and ``event_width`` low bits of time each, and the count), with no queue;
    an event fires where its time equals the delayed timeline's low bits. The arrivals and
    the pairs are not kept per channel (below).

    *Per channel, re-presented as the checker's train* (``train``, a
    :class:`TrainSignature` for the capture unit, which runs ``D`` cycles behind):
    ``accept`` and ``ended`` at their cycles; ``pulses`` and ``saturated`` the value of
    the engine's last count change (``counted``: at each pulse and at a silence), from the
    cycle after it, as the checker's registered count; ``quiet`` the level the quiet
    changes give, at every cycle; ``busy`` is 0 (the capture unit does not read it);
    ``centre_count`` (below).

    *Pairs* (``train.edge`` is 0): put straight into the capture unit's edge store
    (``Capture(edge_put=True)``: ``put``, ``put_channel``, ``put_index``, ``put_rise``,
    ``put_fall``; ``put_taken`` while the store runs) at the cycle the checker's store would
    take them: the pair's channel's first turn of the store (one channel a cycle, from the
    capture unit's reset) at or after the cycle the checker offers it (the engine's
    ``edge_at``). That cycle is computed once, at the shared register stage, at most
    ``period + channels - 1`` cycles ahead, and the pair waits for it in a *calendar* (a
    memory of one entry a cycle of that horizon, with a flag each; two pairs never share a
    take cycle: a channel's falls are ``min_high + 1 >= channels`` cycles apart), as the rise
    and the fall plus one in timestamps' low bits (what the checker offers; the store
    subtracts the arrival when read), rebuilt from the pair's cycle and its high time. Per
    channel only two things: whether its current train is *tracked* (its pairs are put),
    set or cleared (``~hold``) when a train starts, i.e. its first pair falls due (or, with
    ``pulses_required <= 1``, its acceptance fires), as the checker tracks the train whose
    arrival it loads; and ``centre_count``, the pairs of that train taken (0 from a start).
    A pair falling due while the store does not run is dropped: the checker's would wait,
    and be taken once a new measure starts, into a record that never reads it.

    *Arrivals* (``train.arrival`` is 0): in a memory of one word a channel (``arrivals``),
    read by the capture unit (``Capture(arrival_port=True)``) through two asynchronous
    ports, ``arrival_addr``/``arrival_data`` (its front end) and ``base_addr``/``base_data``
    (its edge store). An acceptance's arrival is written from the shared register stage two
    cycles later, at the cycle after its window's first (``ws + 1`` on the delayed
    timeline), unless its channel is ``hold`` then: one write a cycle, no per-channel
    register. The capture unit reads a channel's arrival from the second cycle after taking
    its acceptance ``a`` on, and holds the channel from then; the write of a later
    acceptance ``a'`` of that channel comes at ``ws' + 1 >= a + 2`` (its window starts after
    ``a``), so it is held off, and the write of ``a`` itself comes at ``ws + 1 <= a + 1``,
    in time; for a taken acceptance the channel is not held at ``ws + 1`` (it could be only
    by an earlier taking or by the end of a measure, after which a train that began within
    a period cannot be armed, with ``min_high >= period - 1``). So the word is the
    checker's arrival whenever the capture unit reads it (the checker loads it at the
    train's start; only acceptances are ever read).

    *Not replayed exactly* (a record can differ): at the exactness boundary ``min_high =
    period - 1`` with ``channels = period``, a pair still waiting for the store's turn
    when its channel's next train starts (a one-cycle low gap), which the checker drops;
    and a count of 0 between a silence and a pulse of the same window (the count goes
    straight to the pulse's): the capture unit reads a count only of a channel whose
    accepted train has not ended, so no record shows it.

    Members
    -------
    timestamp : In(timestamp_width)
        The free-running timestamp (the delayed timeline is ``timestamp - D``).
    required_is1 : In(1)
        ``pulses_required <= 1``.
    quiet_valid : In(1)
        The engine's outputs are a presentation's (the front's ``present``,
        ``ENGINE_STAGES`` cycles late).
    engine : the engine's event members (``event_channel``, ``accept``...), In.
    train : Out(TrainSignature).array(channels)
    arrival_addr : In(range(channels)), arrival_data : Out(timestamp_width)
    base_addr : In(range(channels)), base_data : Out(EDGE_WIDTH)
        (``base_*`` with ``edge_pulses``.) The arrivals' read ports.
    capture_reset : In(1)
        (With ``edge_pulses``.) The capture unit is held in reset (its store's turn starts
        after it).
    put, put_channel, put_index, put_rise, put_fall : Out, put_taken : In(1)
        (With ``edge_pulses``.) The pair to the edge store.

    Attributes
    ----------
    event_names : tuple of str
        The engine's event members this takes, by the engine's names (``In`` here).
    arrivals, calendar : Memory
        The calendar is read asynchronously, or, with the engine's block RAM (iCE40: no LUT
        RAM, where its entries would be flip-flops), in block RAM through a synchronous port
        a cycle ahead, transparent for the write (a pair can be written for the next
        cycle's entry).
    """

    def __init__(self, engine, *, timestamp_width, edge_pulses):
        self.channels, self.period = engine.channels, engine.period
        self.delay = replay_delay(engine.period)
        self.ew, self.aw = engine.event_width, engine.arrival_width
        self.timestamp_width, self.pulse_width = timestamp_width, engine.pulse_width
        self.edge_pulses = edge_pulses
        self.block = engine.ram == "block"
        if edge_pulses != engine.edge_pulses:
            raise ValueError("the replay and the engine must time the same edges")
        events = {name: In(member.shape) for name, member in engine.signature.members.items()
                  if member.flow == Out}
        self.event_names = tuple(events)
        train = TrainSignature(timestamp_width=timestamp_width, pulse_width=engine.pulse_width,
                               edge_pulses=edge_pulses)
        super().__init__({
            "timestamp":    In(timestamp_width),
            "required_is1": In(1),
            "quiet_valid":  In(1),
            **events,
            "train":        Out(train).array(self.channels),
            "arrival_addr": In(range(self.channels)),
            "arrival_data": Out(timestamp_width),
            **({"base_addr": In(range(self.channels)), "base_data": Out(EDGE_WIDTH)} if edge_pulses else {}),
            **({"capture_reset": In(1),
                "put": Out(1), "put_channel": Out(range(self.channels)), "put_index": Out(range(edge_pulses)),
                "put_rise": Out(EDGE_WIDTH), "put_fall": Out(EDGE_WIDTH), "put_taken": In(1)}
               if edge_pulses else {}),
        })
        self.arrivals = Memory(shape=timestamp_width, depth=self.channels, init=[])
        if edge_pulses:
            # The pairs' calendar: an entry a take cycle, at most period + channels - 1 ahead.
            self.calendar_bits = (self.period + self.channels - 1).bit_length()
            self.calendar = Memory(shape=data.StructLayout({"channel": range(self.channels),
                                                            "index": range(edge_pulses),
                                                            "rise": EDGE_WIDTH, "fall": EDGE_WIDTH}),
                                   depth=1 << self.calendar_bits, init=[],
                                   attrs={"ram_style": "block"} if self.block else {})

    def elaborate(self, platform):
        m = Module()
        n, ew, aw, tw = self.channels, self.ew, self.aw, self.timestamp_width
        ts, K = self.timestamp, self.edge_pulses
        # The delayed timeline's low bits, and the real timeline's against which the engine's
        # local times are lifted (every event is at or before the cycle it is out).
        now = Signal(ew)
        m.d.comb += now.eq((ts - self.delay)[:ew])

        def lift(low, width, out_width):
            return (ts - (ts[:width] - low)[:width])[:out_width]

        # The acceptances, ends and pairs through one register stage (their windows lie a
        # cycle after the quiet changes'), with the arrival lifted and the pair made into the
        # checker's timestamps: fall + 1 = (F + 2) - 1, rise = fall - (F - r).
        valid_q, ch_q = Signal(), Signal(range(n))
        acc_q, acc_at_q, arrival_q = Signal(), Signal(ew), Signal(tw)
        end_q, end_at_q = Signal(), Signal(ew)
        counted_q, counted_at_q, count_q, count_sat_q = Signal(), Signal(ew), Signal(self.pulse_width), Signal()
        m.d.sync += [valid_q.eq(self.quiet_valid), ch_q.eq(self.event_channel),
                     acc_q.eq(self.accept), acc_at_q.eq(self.accept_at),
                     arrival_q.eq(lift(self.arrival, aw, tw)),
                     end_q.eq(self.ended), end_at_q.eq(self.ended_at),
                     counted_q.eq(self.counted), counted_at_q.eq(self.counted_at),
                     count_q.eq(self.count), count_sat_q.eq(self.count_saturated)]
        ew16 = EDGE_WIDTH
        # The arrivals: written two cycles after the register stage (see the class
        # docstring), one acceptance a cycle, unless its channel is held then.
        m.submodules.arrivals = self.arrivals
        write = self.arrivals.write_port()
        reads = [self.arrivals.read_port(domain="comb") for _ in range(2 if K else 1)]
        stage = [acc_q & valid_q, ch_q, arrival_q]
        for i in range(2):
            later = [Signal(len(x), name=f"{name}_w{i + 1}") for x, name in zip(stage, ("acc", "ch", "arrival"))]
            m.d.sync += [a.eq(b) for a, b in zip(later, stage)]
            stage = later
        acc_w, ch_w, arrival_w = stage
        held = Cat(t.hold for t in self.train)
        m.d.comb += [write.en.eq(acc_w & ~held.bit_select(ch_w, 1)), write.addr.eq(ch_w), write.data.eq(arrival_w),
                     reads[0].addr.eq(self.arrival_addr), self.arrival_data.eq(reads[0].data)]
        if K:
            m.d.comb += [reads[1].addr.eq(self.base_addr), self.base_data.eq(reads[1].data[:EDGE_WIDTH])]
        if K:
            # (delta: the offer's cycle less the next one's, in [1, period] then.)
            edge_q, delta, index_q = Signal(), Signal(ew), Signal(range(K))
            rise_q, fall_q = Signal(ew16), Signal(ew16)
            at16 = lift(self.edge_at, ew, ew16)
            m.d.sync += [edge_q.eq(self.edge), delta.eq((self.edge_at - now - 1)[:ew]), index_q.eq(self.edge_index),
                         fall_q.eq((at16 - 1)[:ew16]),
                         rise_q.eq((at16 - 2 - self.edge_fall + self.edge_rise)[:ew16])]
            # The cycle the checker's pair would be taken: its channel's first turn of the
            # edge store (one channel a cycle, from the capture unit's reset) at or after
            # its offer, delta cycles from now: the turn then is (turn + delta) mod n, and
            # the wait from it (k - that) mod n (for a power of two, their low bits).
            turn = Signal(range(n))             # the store's turn now (its slot, binary)
            with m.If(self.capture_reset | (turn == n - 1)):
                m.d.sync += turn.eq(0)
            with m.Else():
                m.d.sync += turn.eq(turn + 1)

            def modulo(value, most):
                """``value mod n`` for ``0 <= value <= most``."""
                if n & (n - 1) == 0:
                    return value[:max(1, (n - 1).bit_length())]
                for _ in range(most // n):
                    value = Mux(value >= n, value - n, value)
                return value
            offered = modulo(turn + delta, n - 1 + self.period)
            wait = modulo(ch_q + n - offered, 2 * n - 1)
            cb = self.calendar_bits
            m.submodules.calendar = self.calendar
            cal_w = self.calendar.write_port()
            pending = Signal(1 << cb)
            put_at = (now + delta + wait)[:cb]
            here = now[:cb]
            if self.block:
                # (A pair is put at the next cycle's entry at the earliest: delta >= 1.)
                cal_r = self.calendar.read_port(domain="sync", transparent_for=(cal_w,))
                m.d.comb += cal_r.addr.eq((now + 1)[:cb])
            else:
                cal_r = self.calendar.read_port(domain="comb")
                m.d.comb += cal_r.addr.eq(here)
            m.d.comb += [cal_w.en.eq(edge_q), cal_w.addr.eq(put_at),
                         cal_w.data.channel.eq(ch_q), cal_w.data.index.eq(index_q),
                         cal_w.data.rise.eq(rise_q), cal_w.data.fall.eq(fall_q)]
            m.d.sync += pending.eq((pending & ~(1 << here)) | Mux(edge_q, 1 << put_at, 0))
            due = Signal()
            m.d.comb += [due.eq(pending.bit_select(here, 1)),
                         self.put_channel.eq(cal_r.data.channel), self.put_index.eq(cal_r.data.index),
                         self.put_rise.eq(cal_r.data.rise), self.put_fall.eq(cal_r.data.fall)]
            entry = cal_r.data
            tracked_now = Signal(n)

        for k in range(n):
            t = self.train[k]
            load_q = Signal(name=f"load_quiet{k}")      # this channel's quiet changes
            load = Signal(name=f"load{k}")              # its other events, a cycle later
            m.d.comb += [load_q.eq(self.quiet_valid & (self.event_channel == k)),
                         load.eq(valid_q & (ch_q == k))]

            def kept(value, strobe, name):
                reg = Signal.like(value, name=f"{name}{k}")
                with m.If(strobe):
                    m.d.sync += reg.eq(value)
                return reg

            def fires(flag, at, strobe, name):
                return kept(flag, strobe, name) & (kept(at, strobe, name + "_at") == now)

            # Quiet: the level, changed at the first cycle of each new level.
            qs = fires(self.quiet_start, self.quiet_start_at, load_q, "q_start")
            qe = fires(self.quiet_end, self.quiet_end_at, load_q, "q_end")
            qr = fires(self.quiet_restart, self.quiet_restart_at, load_q, "q_restart")
            level, quiet = Signal(name=f"quiet_level{k}"), Signal(name=f"quiet{k}")
            m.d.comb += quiet.eq(Mux(qs | qr, 1, Mux(qe, 0, level)))
            m.d.sync += level.eq(quiet)

            accept = fires(acc_q, acc_at_q, load, "acc")
            ended = fires(end_q, end_at_q, load, "end")
            # The count: the last change's value, a cycle after it (the checker's
            # `pulses` is its count of the cycle before).
            counted = fires(counted_q, counted_at_q, load, "counted")
            count, count_sat = kept(count_q, load, "count"), kept(count_sat_q, load, "count_sat")
            pulses, saturated = Signal(self.pulse_width, name=f"pulses{k}"), Signal(name=f"saturated{k}")
            with m.If(counted):
                m.d.sync += [pulses.eq(count), saturated.eq(count_sat)]
            m.d.comb += [t.accept.eq(accept), t.ended.eq(ended), t.arrival.eq(0), t.quiet.eq(quiet),
                         t.pulses.eq(pulses), t.saturated.eq(saturated), t.busy.eq(0)]

            if K:
                # This channel's pair is due (at its take cycle). A train starts (as far as
                # its edges are concerned) with its first pair, or with its acceptance when
                # that is its first pulse's; its pairs are put while it is tracked.
                hit = Signal(name=f"hit{k}")
                m.d.comb += hit.eq(due & (entry.channel == k))
                start = Signal(name=f"start{k}")
                m.d.comb += start.eq(Mux(self.required_is1, accept, hit & (entry.index == 0)))
                tracked = Signal(name=f"tracked{k}")
                m.d.comb += tracked_now[k].eq(Mux(start, ~t.hold, tracked))
                m.d.sync += tracked.eq(tracked_now[k])
                taken = Signal(name=f"taken{k}")
                m.d.comb += taken.eq(self.put_taken & (entry.channel == k))
                count = Signal(range(K + 1), name=f"centre_count{k}")
                with m.If(taken):
                    m.d.sync += count.eq(entry.index + 1)
                with m.If(start & ~t.hold & (self.required_is1 | ~taken)):
                    m.d.sync += count.eq(0)
                m.d.comb += [t.edge.eq(0), t.centre_count.eq(count)]
        if K:
            m.d.comb += self.put.eq(due & tracked_now.bit_select(entry.channel, 1))
        return m
