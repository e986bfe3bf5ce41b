"""The integer ALO path against the float closed form."""

import math

import numpy as np
import pytest
from hypothesis import example, given, strategies as st

from sw.alo import arrival_differences, closed_form, wrap_angle
from sw.fixed_point import FixedConfig, alo_integer, atan2_cdeg, isqrt
from sw.sound import SPEED_20C as C


TX = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])
CLK = 50e6


@given(st.integers(0, 2 ** 63 - 1))
def test_isqrt_rounds_to_nearest(n):
    r = isqrt(n)
    assert (r - 0.5) ** 2 <= n <= (r + 0.5) ** 2 or abs(r - math.sqrt(n)) <= 0.5


@given(st.integers(-10 ** 9, 10 ** 9), st.integers(-10 ** 9, 10 ** 9))
@example(0, 1)          # small inputs once lost precision in the shifts
@example(-1, -1)
def test_cordic_atan2_within_a_centidegree(y, x):
    if x == 0 and y == 0:
        return
    ref = math.degrees(math.atan2(y, x)) * 100
    got = atan2_cdeg(y, x)
    assert min(abs(got - ref), 36000 - abs(got - ref)) <= 1


@pytest.mark.parametrize("spacing", [0.03, 0.10])
def test_integer_path_agrees_with_the_float_path(spacing):
    """Documented bound over seed 002 §5's area: position within 2 mm and heading within
    0.1° of the float closed form on the same cycle counts (measured: 0.7 mm and 0.045° at
    3 cm, the worst near the line between the transmitters where eq. 7's square root
    amplifies rounding)."""
    rng = np.random.default_rng(4)
    xy = np.stack([rng.uniform(-1.0, 3.4, 3000), rng.uniform(-3.0, 3.0, 3000)], axis=1)
    heading = rng.uniform(-np.pi, np.pi, len(xy))
    counts = np.round(arrival_differences(xy, heading, TX, spacing, C) * CLK).astype(int)
    cfg = FixedConfig(CLK, C, spacing, tuple(map(tuple, TX)))
    ixy, ih, ok = alo_integer(counts, cfg)             # raises if a value leaves 64 bits
    fxy, fh, status = closed_form(counts / CLK, TX, spacing, C)
    assert ok.all() and (status == "ok").all()
    assert np.linalg.norm(ixy / 1e6 - fxy, axis=1).max() < 2e-3
    assert np.degrees(np.abs(wrap_angle(np.radians(ih / 100) - fh))).max() < 0.1


def test_integer_path_flags_non_physical_counts():
    cfg = FixedConfig(CLK, C, 0.03, tuple(map(tuple, TX)))
    _, _, ok = alo_integer(np.array([[[-6000, 0], [10, 10]]]), cfg)   # 120 µs > a/c
    assert not ok[0]
