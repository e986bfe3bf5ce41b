"""Hardware parameters of the receive path, and the one place where seconds become cycles."""

import math
from dataclasses import dataclass


__all__ = ["CARRIER_HZ", "ReceiveParams", "seconds_to_cycles"]


#: Ultrasonic carrier frequency of the 400ST/SR transducers (seed 002 §4).
CARRIER_HZ = 40e3


def seconds_to_cycles(seconds, clk_freq, width, name):
    """Convert a duration to a whole number of clock cycles that fits ``width`` bits.

    Parameters
    ----------
    seconds : float
        Duration, seconds.
    clk_freq : float
        Clock frequency, hertz.
    width : int
        Width in bits of the hardware field that will hold the result.
    name : str
        Name of the setting, for the error message.

    Returns
    -------
    int
        ``round(seconds * clk_freq)``.

    Raises
    ------
    ValueError
        If ``seconds`` is negative or not finite, or the result does not fit ``width`` bits.
    """
    if not isinstance(seconds, (int, float)) or not math.isfinite(seconds) or seconds < 0:
        raise ValueError(f"{name} must be a finite, non-negative number of seconds, not {seconds!r}")
    cycles = round(seconds * clk_freq)
    if cycles >= 1 << width:
        raise ValueError(
            f"{name} of {seconds!r} s is {cycles} cycles at {clk_freq:g} Hz, which does not fit "
            f"the {width}-bit field (at most {(1 << width) - 1} cycles, "
            f"{((1 << width) - 1) / clk_freq:g} s)")
    return cycles


@dataclass(frozen=True)
class ReceiveParams:
    """Elaboration-time parameters of the receive path, and its run-time defaults in cycles.

    Parameters
    ----------
    clk_freq : float
        Clock frequency, hertz. Default 50 MHz (the Mercury board; the paper ran at 52 MHz).
    channels : int
        Number of receivers, at least 2. Default 3 (the ALO triangle).
    timestamp_width : int
        Width of the free-running timestamp counter, bits. Default 32: it wraps every
        ``2**32 / clk_freq`` seconds (85.9 s at 50 MHz). Arrivals are compared modulo
        ``2**timestamp_width``, which is exact because a measure spans at most the window.
    pulse_width : int
        Width of the pulse counters, bits, 2 to 8 (a record keeps 8 bits of count a channel).
        Default 8: bursts of up to 255 pulses are counted; a longer one saturates and is
        flagged.
    max_window_s : float
        Longest measurement window or guard time the hardware can hold, seconds. Default 0.1 s
        (one burst period of seed 002 §4). Sets the width of the window and guard counters.
    edge_pulses : int
        Pulses a channel's record keeps both edges of, 1 to 15 (the most the ``centre_pulses``
        setting can ask for). Default 8. Each edge is kept as a 16-bit offset from the
        train's first rising edge, so ``edge_pulses * 2**period_width`` must fit 16 bits.

    Raises
    ------
    TypeError, ValueError
        If a parameter has the wrong type or is out of range.
    """

    clk_freq: float = 50e6
    channels: int = 3
    timestamp_width: int = 32
    pulse_width: int = 8
    max_window_s: float = 0.1
    edge_pulses: int = 8

    def __post_init__(self):
        if not isinstance(self.clk_freq, (int, float)) or not math.isfinite(self.clk_freq):
            raise TypeError(f"clock frequency must be a number of hertz, not {self.clk_freq!r}")
        # Below 400 kHz a 40 kHz period is under 10 cycles and the ±15 % period window
        # cannot be resolved.
        if self.clk_freq < 400e3:
            raise ValueError(f"clock frequency must be at least 400 kHz, not {self.clk_freq!r}")
        if round(self.clk_freq) >= 1 << 32:
            raise ValueError(f"clock frequency must be below 4.295 GHz (the CLK_FREQ register holds it "
                             f"in 32 bits), not {self.clk_freq!r}")
        if not isinstance(self.channels, int) or isinstance(self.channels, bool):
            raise TypeError(f"channel count must be an integer, not {self.channels!r}")
        if not 2 <= self.channels <= 16:
            raise ValueError(f"channel count must be between 2 and 16, not {self.channels!r}")
        if not isinstance(self.pulse_width, int) or not 2 <= self.pulse_width <= 8:
            raise ValueError(f"pulse counter width must be between 2 and 8 bits (a record keeps 8 bits "
                             f"of count a channel), not {self.pulse_width!r}")
        if not isinstance(self.max_window_s, (int, float)) or not self.max_window_s > 0:
            raise ValueError(f"maximum window must be a positive number of seconds, not {self.max_window_s!r}")
        if not isinstance(self.timestamp_width, int) or self.timestamp_width > 64:
            raise ValueError(f"timestamp width must be an integer of at most 64 bits, not {self.timestamp_width!r}")
        if not isinstance(self.edge_pulses, int) or isinstance(self.edge_pulses, bool) \
                or not 0 <= self.edge_pulses <= 15:
            raise ValueError(f"edge pulses must be an integer from 0 to 15, not {self.edge_pulses!r}")
        # The last counted fall lies less than edge_pulses periods (each at most
        # 2**period_width cycles) after the first rise.
        if self.edge_pulses << self.period_width > 1 << self.EDGE_WIDTH:
            raise ValueError(
                f"{self.edge_pulses} edge pulses of up to {(1 << self.period_width) - 1} cycles do not fit "
                f"{self.EDGE_WIDTH}-bit edge offsets at {self.clk_freq:g} Hz: at most "
                f"{(1 << self.EDGE_WIDTH) >> self.period_width} at this clock")
        # Differences of timestamps are taken modulo 2**timestamp_width and must stay
        # unambiguous: twice the longest window has to fit in half the counter range.
        if self.timestamp_width < self.window_width + 2:
            raise ValueError(
                f"timestamp width must be at least {self.window_width + 2} bits for a "
                f"{self.max_window_s:g} s window at {self.clk_freq:g} Hz, not {self.timestamp_width!r}")

    @property
    def carrier_cyc(self):
        """Carrier period, cycles (1250 at 50 MHz)."""
        return round(self.clk_freq / CARRIER_HZ)

    @property
    def period_width(self):
        """Width of the pulse-period and high-time counters: holds twice the carrier period."""
        return (2 * self.carrier_cyc).bit_length()

    #: Width of an edge offset in a record, bits (two to a word).
    EDGE_WIDTH = 16

    @property
    def window_width(self):
        """Width of the window and guard counters, bits."""
        return math.ceil(self.max_window_s * self.clk_freq).bit_length()

    @property
    def delay_width(self):
        """Width of a signed arrival difference: any two arrivals of a measure lie within
        twice the window of each other (each within the window of the opening one)."""
        return self.window_width + 2

    def cycles(self, seconds, name, width=None):
        """``seconds`` in cycles of this clock, checked against ``width`` (default the window width)."""
        return seconds_to_cycles(seconds, self.clk_freq, self.window_width if width is None else width, name)

    # Run-time defaults. They are the reset values of the core's setting inputs and, later,
    # of the registers. Each is documented in the README with its unit.

    @property
    def default_period_min_cyc(self):
        """Shortest accepted rising-edge-to-rising-edge period: the carrier period − 15 %."""
        return math.floor(0.85 * self.clk_freq / CARRIER_HZ)

    @property
    def default_period_max_cyc(self):
        """Longest accepted period: the carrier period + 15 %; longer silence ends a train."""
        return math.ceil(1.15 * self.clk_freq / CARRIER_HZ)

    @property
    def default_min_high_cyc(self):
        """Shortest high time of a pulse, 0.5 µs (at least one cycle); shorter is a glitch."""
        return max(1, self.cycles(0.5e-6, "minimum high time", self.period_width))

    default_pulses_required = 3

    @property
    def default_window_cyc(self):
        """Measurement window, 5 ms: covers the 1.76 ms DTOA of seed 000's 0.60 m bench
        and times of flight up to 1.7 m in TOA mode."""
        return self.cycles(min(5e-3, self.max_window_s), "window")

    @property
    def default_guard_cyc(self):
        """Guard time after a measure, 30 ms: echoes up to 10 m of extra path die out
        before the next train of the 100 ms schedule."""
        return self.cycles(min(30e-3, self.max_window_s), "guard time")
