"""The event-driven receive path's per-channel front (issue 33): what must see every cycle
of a comparator, and nothing else: a two-stage synchronizer, edge detection, the edges'
times latched, and one server that presents the channels to a shared engine in turn."""

from amaranth import Cat, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out


__all__ = ["EdgeStamps", "stamp_width"]


def stamp_width(period):
    """Bits of the timestamp an edge is latched with: enough to lift it back to a full
    timestamp at its presentation, at most ``period + 1`` cycles after the edge
    (:class:`EdgeStamps`, ``period`` its service period), so ``2**width > period + 1``."""
    return (period + 1).bit_length()


class EdgeStamps(wiring.Component):
    """Per channel the edges' times; one channel presented a cycle, in turn.

    Per channel, every cycle: the comparator output passes a two-stage synchronizer
    (``rx_sync``); a rising (falling) edge is a cycle whose level is 1 (0) after a 0 (1).
    Its time is the timestamp of that cycle, kept in its low ``width`` bits. Nothing else
    runs per channel.

    *Service.* A one-hot turn steps through ``period`` slots, one a cycle, the first
    ``channels`` of them the channels' (the others idle): channel k is *served* every
    ``period`` cycles, and its *interval* is the cycles since its last service. In the
    cycle after a service, ``present`` is high with what the channel kept of that
    interval: ``rose`` and ``rise`` (its latest rising edge), ``fell`` and
    ``fall`` (its first falling edge), ``fall_first`` (with both: the fall came before
    the rise), ``high`` (its level at the interval's end) and ``merged``. An edge in the
    cycle of a service belongs to the next interval. So every edge is presented within
    ``period + 1`` cycles of its own cycle (the *service bound*), and
    :func:`stamp_width` bits lift it back unambiguously.

    *Overload rule.* With at most one rising and one falling edge in an interval, the
    presentation is exact (every edge, in order). With more, the first fall and the
    latest rise are kept and the others are *merged* away: each high run of which an edge
    is lost began and ended inside the interval, so it was shorter than ``period``
    cycles, and a train engine whose ``min_high`` is at least ``period`` loses no pulse
    by it (only glitches, which it ignores). ``merged`` says so and ``overloads`` counts
    such presentations (saturating at ``2**16 - 1``). A channel's kept state changes
    only in a cycle with an edge of its own or its own service: another channel's edges,
    merged or not, never touch it (``tests/test_formal_stamps.py`` proves it, with the
    service bound).

    Parameters
    ----------
    channels : int
        Number of comparators, at least 1.
    period : int
        Cycles between two services of a channel (default and least: ``channels``).
    width : int
        Bits of the latched times (default :func:`stamp_width`; at least that).
    synchronize : bool
        Pass ``rx`` through the two-stage synchronizers (default). False: ``rx`` is
        already synchronous (a formal check).

    Members
    -------
    rx : In(channels)
        Comparator outputs.
    timestamp : In(width)
        The low bits of the free-running timestamp.
    rx_sync : Out(channels)
        The synchronized levels.
    present : Out(1)
    channel : Out(range(channels))
    rise, fall : Out(width)
    rose, fell, fall_first, high, merged : Out(1)
        The presentation (above), valid while ``present``.
    next_channel : Out(range(channels))
        The channel of the next cycle's presentation (from the turn, combinational), for a
        block RAM's registered read a cycle ahead (``TrainEngine(ram="block")``).
    overloads : Out(16)

    Attributes
    ----------
    state : list of Value
        Per channel, everything it keeps (for the formal check of isolation).
    turn : Signal(period)
        One-hot, the slot served this cycle (for the formal check).
    """

    def __init__(self, channels, *, period=None, width=None, synchronize=True):
        self._MustUse__silence = True           # until it is whole: no warning if refused
        if isinstance(channels, bool) or not isinstance(channels, int) or channels < 1:
            raise ValueError(f"channel count must be a positive integer, not {channels!r}")
        period = channels if period is None else period
        if isinstance(period, bool) or not isinstance(period, int) or period < channels:
            raise ValueError(f"a service period is at least the channel count, {channels}, not {period!r}")
        least = stamp_width(period)
        width = least if width is None else width
        if isinstance(width, bool) or not isinstance(width, int) or width < least:
            raise ValueError(f"{channels} channels need edge times of at least {least} bits, not {width!r}")
        self._MustUse__silence = False
        self.channels, self.period, self.width, self.synchronize = channels, period, width, synchronize
        super().__init__({
            "rx":         In(channels),
            "timestamp":  In(width),
            "rx_sync":    Out(channels),
            "present":    Out(1),
            "channel":    Out(range(channels)),
            "next_channel": Out(range(channels)),
            "rise":       Out(width),
            "fall":       Out(width),
            "rose":       Out(1),
            "fell":       Out(1),
            "fall_first": Out(1),
            "high":       Out(1),
            "merged":     Out(1),
            "overloads":  Out(16),
        })
        self.turn = Signal(period, init=1)
        # Per channel: its level last cycle, its latest rise's and first fall's times, and
        # the interval's flags (made here, so that a formal check can name them).
        self._kept = [{name: Signal(width if name in ("rise", "fall") else 1, name=f"{name}{k}")
                       for name in ("prev", "rise", "fall", "rose", "fell", "fall_first", "merged")}
                      for k in range(channels)]
        self.state = [Cat(*kept.values()) for kept in self._kept]

    def elaborate(self, platform):
        m = Module()
        n, w = self.channels, self.width
        level = self.rx_sync
        if self.synchronize:
            for k in range(n):
                m.submodules[f"rx{k}_sync"] = FFSynchronizer(self.rx[k], level[k])
        else:
            m.d.comb += level.eq(self.rx)
        turn = self.turn                    # one-hot: the channel served this cycle
        m.d.sync += turn.eq(turn.rotate_left(1))

        fields = []                          # per channel, the presentation's fields
        for k in range(n):
            kept = self._kept[k]
            prev, rise, fall, rose, fell = kept["prev"], kept["rise"], kept["fall"], kept["rose"], kept["fell"]
            fall_first, merged = kept["fall_first"], kept["merged"]
            m.d.sync += prev.eq(level[k])
            up, down = level[k] & ~prev, ~level[k] & prev
            with m.If(up):
                m.d.sync += rise.eq(self.timestamp)
            with m.If(turn[k]):
                # Served: a new interval starts, with this cycle's edge in it.
                m.d.sync += [rose.eq(up), fell.eq(down), fall_first.eq(0), merged.eq(0)]
                with m.If(down):
                    m.d.sync += fall.eq(self.timestamp)
            with m.Else():
                with m.If(up):
                    m.d.sync += rose.eq(1)
                    with m.If(rose):
                        m.d.sync += merged.eq(1)
                    with m.If(fell):
                        m.d.sync += fall_first.eq(1)
                with m.If(down):
                    m.d.sync += fell.eq(1)
                    with m.If(fell):
                        m.d.sync += merged.eq(1)
                    with m.Else():
                        m.d.sync += fall.eq(self.timestamp)
            fields.append(Cat(rise, fall, rose, fell, fall_first, prev, merged))

        # The presentation: the served channel's fields (an OR of masked fields: the turn
        # is one-hot), registered.
        chosen = 0
        for k in range(n):
            chosen = chosen | Mux(turn[k], fields[k], 0)
        index = 0
        for k in range(1, n):
            index = index | Mux(turn[k], k, 0)
        out = Cat(self.rise, self.fall, self.rose, self.fell, self.fall_first, self.high, self.merged)
        m.d.sync += [self.present.eq(turn[:n].any()), out.eq(chosen), self.channel.eq(index)]
        m.d.comb += self.next_channel.eq(index)
        with m.If(self.present & self.merged & ~self.overloads.all()):
            m.d.sync += self.overloads.eq(self.overloads + 1)
        return m
