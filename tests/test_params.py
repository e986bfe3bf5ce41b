"""Receive-path parameters: defaults in cycles, widths, and conversion errors."""

import pytest

from hdl.params import ReceiveParams, seconds_to_cycles


def test_defaults_at_50_mhz():
    p = ReceiveParams()
    assert p.carrier_cyc == 1250
    assert (p.default_period_min_cyc, p.default_period_max_cyc) == (1062, 1438)
    assert p.default_min_high_cyc == 25            # 0.5 µs
    assert p.default_window_cyc == 250_000         # 5 ms
    assert p.default_guard_cyc == 1_500_000        # 30 ms
    assert p.period_width == 12 and p.window_width == 23 and p.delay_width == 25


def test_defaults_follow_the_clock():
    p = ReceiveParams(clk_freq=52e6)
    assert p.carrier_cyc == 1300
    assert p.default_window_cyc == 260_000


def test_seconds_to_cycles_rejects_what_does_not_fit():
    assert seconds_to_cycles(25e-6, 50e6, 12, "period") == 1250
    with pytest.raises(ValueError, match=r"^guard of 1 s is 50000000 cycles at 5e\+07 Hz, which does not fit the 23-bit field"):
        seconds_to_cycles(1, 50e6, 23, "guard")
    with pytest.raises(ValueError, match=r"^window must be a finite, non-negative number of seconds, not nan$"):
        seconds_to_cycles(float("nan"), 50e6, 23, "window")
    with pytest.raises(ValueError, match=r"not -1"):
        seconds_to_cycles(-1, 50e6, 23, "window")


@pytest.mark.parametrize("kwargs, message", [
    (dict(channels=1), "channel count must be between 2 and 16, not 1"),
    (dict(channels=3.0), "channel count must be an integer, not 3.0"),
    (dict(clk_freq=1e5), "clock frequency must be at least 400 kHz, not 100000.0"),
    (dict(timestamp_width=16), "timestamp width must be at least 25 bits"),
    (dict(pulse_width=12), r"pulse counter width must be between 2 and 8 bits \(a record keeps 8 bits"),
])
def test_bad_parameters(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        ReceiveParams(**kwargs)
