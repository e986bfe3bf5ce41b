"""Edges of comparator waveforms, and an async model that plays them onto simulated pins."""

from dataclasses import dataclass


__all__ = ["Burst", "burst_edges", "merge_edges", "play_edges"]


@dataclass(frozen=True)
class Burst:
    """A comparator pulse train: what one receiver's comparator outputs for one burst.

    Parameters
    ----------
    start_s : float
        Time of the first rising edge, seconds.
    pulses : int
        Number of pulses.
    period_s : float
        Rising-edge-to-rising-edge period, seconds (25 µs at 40 kHz).
    high_s : float
        High time of each pulse, seconds (under half the period for a half-wave
        rectified carrier).
    """

    start_s: float
    pulses: int
    period_s: float = 25e-6
    high_s: float = 8e-6

    def __post_init__(self):
        if self.pulses < 0:
            raise ValueError(f"pulse count must not be negative, not {self.pulses!r}")
        if not 0 < self.high_s < self.period_s:
            raise ValueError(f"high time must lie between 0 and the period ({self.period_s!r} s), "
                             f"not {self.high_s!r}")

    def edges(self, channel):
        """``(time_s, channel, value)`` for every edge of the train."""
        out = []
        for i in range(self.pulses):
            rise = self.start_s + i * self.period_s
            out.append((rise, channel, 1))
            out.append((rise + self.high_s, channel, 0))
        return out


def burst_edges(bursts_by_channel):
    """Edges of ``{channel: [Burst, ...]}``, sorted by time."""
    return merge_edges(*(burst.edges(channel)
                         for channel, bursts in bursts_by_channel.items() for burst in bursts))


def merge_edges(*edge_lists):
    """Merge lists of ``(time_s, channel, value)`` into one, sorted by time (stable)."""
    return sorted((edge for edges in edge_lists for edge in edges), key=lambda edge: edge[0])


async def play_edges(ctx, pins, edges, *, start_s=0.0):
    """Drive ``pins[channel]`` to ``value`` at each ``time_s`` of ``edges`` (an Amaranth
    0.5 async testbench helper). Edges are applied at their own times, between clock edges,
    as an asynchronous comparator would change them.

    Parameters
    ----------
    ctx : SimulatorContext
    pins : mapping of channel to Value
        The one-bit input each channel drives.
    edges : iterable of (float, channel, int)
        Sorted by time, seconds from ``start_s``.
    start_s : float
        Simulation time at which this call is made, seconds.
    """
    now = start_s
    for time_s, channel, value in edges:
        if time_s < now:
            raise ValueError(f"edges must be sorted by time: {time_s!r} s comes after {now!r} s")
        if time_s > now:
            await ctx.delay(time_s - now)
            now = time_s
        ctx.set(pins[channel], value)
