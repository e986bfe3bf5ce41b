"""Seed 000 closed forms and least squares: round trips, mirror choice, CRLB efficiency."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sw.bounds import tdoa_crlb, toa_crlb
from sw.multilateration import (circle_intersection, tdoa_least_squares, tdoa_three_collinear,
                                toa_least_squares, toa_two_sensors)


C = 340.0                                            # seed 000 uses 340 m/s
SYNC = np.array([[0.0, 0.0], [0.60, 0.0]])           # SYSTEM.md §2 benches
ASYNC = np.array([[0.0, 0.0], [0.30, 0.0], [0.60, 0.0]])
field = st.tuples(st.floats(-0.10, 0.70), st.floats(0.20, 0.80))


def tof(points, receivers):
    return np.linalg.norm(np.asarray(points)[:, None] - receivers[None], axis=-1) / C


@settings(max_examples=60, deadline=None)
@given(st.lists(field, min_size=1, max_size=20))
def test_synchronous_two_sensor_round_trip(points):
    p = np.array(points)
    xy, status = toa_two_sensors(tof(p, SYNC), SYNC, C)
    assert (status == "ok").all()
    np.testing.assert_allclose(xy, p, atol=1e-9)     # exact method: float precision


@settings(max_examples=60, deadline=None)
@given(st.lists(field, min_size=1, max_size=20), st.floats(0, 0.05))
def test_asynchronous_three_sensor_round_trip(points, offset):
    p = np.array(points)
    xy, d0, status = tdoa_three_collinear(tof(p, ASYNC) + offset, ASYNC, C)
    ok = status == "ok"
    # Eq. 10 is singular where the object is equidistant from the outer sensors (x = 0.30).
    assert ok[np.abs(p[:, 0] - 0.30) > 1e-3].all()
    np.testing.assert_allclose(xy[ok], p[ok], atol=1e-6)
    assert np.all(d0[ok] >= -1e-9)                   # d0 = distance to the first-hearing sensor


def test_circle_intersection_three_cases():
    left, right, rho = circle_intersection([0, 0], np.array([1.0, 1.0, 0.2]), [2, 0], np.array([1.5, 1.0, 0.2]))
    assert rho[0] > 0 and left[0, 1] > 0 and right[0, 1] < 0            # two points
    assert rho[1] == 0 and np.allclose(left[1], [1, 0])                  # one point
    assert rho[2] < 0 and np.isnan(left[2]).all()                        # none
    _, status = toa_two_sensors(np.array([[0.1 / C, 0.1 / C]]), SYNC, C)
    assert status[0] == "no-intersection"


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.2, 2)), min_size=1, max_size=10))
def test_least_squares_3d_round_trip(points):
    rx = np.array([[0, 0, 0], [2, 0, 0.1], [0, 2, 0.3], [2, 2, 0.0], [1, -1, 2.5]])
    p = np.array(points)
    xy, status = toa_least_squares(tof(p, rx), rx, C)
    np.testing.assert_allclose(xy, p, atol=1e-7)
    xy, te, status = tdoa_least_squares(tof(p, rx) + 0.01, rx, C)
    assert (status == "ok").all()
    np.testing.assert_allclose(xy, p, atol=1e-7)
    np.testing.assert_allclose(te, 0.01, atol=1e-10)


def test_least_squares_takes_the_left_mirror_solution():
    p = np.array([[0.2, 0.5], [0.4, 0.3]])
    xy, _ = toa_least_squares(tof(p, SYNC), SYNC, C)
    np.testing.assert_allclose(xy, p, atol=1e-9)
    xy, _, _ = tdoa_least_squares(tof(p, ASYNC) + 0.1, ASYNC, C)
    np.testing.assert_allclose(xy, p, atol=1e-8)


@pytest.mark.parametrize("method", ["toa", "tdoa"])
def test_least_squares_reaches_the_cramer_rao_bound(method):
    """RMSE within 10 % of the CRLB under Gaussian timing noise (seeded Monte Carlo)."""
    rng = np.random.default_rng(11)
    rx = np.array([[0.0, 0.0], [0.6, 0.0], [0.0, 0.6], [0.6, 0.6]])
    p = np.array([0.25, 0.35])
    sigma = 100e-9
    trials = 4000
    t = tof(np.tile(p, (trials, 1)), rx) + rng.normal(0, sigma, (trials, len(rx)))
    if method == "toa":
        xy, status = toa_least_squares(t, rx, C)
        bound = toa_crlb(p, rx, sigma, C)
    else:
        xy, _, status = tdoa_least_squares(t + 0.2, rx, C)
        bound = tdoa_crlb(p, rx, sigma, C)
    rmse = np.sqrt(np.mean(np.sum((xy - p) ** 2, axis=1)))
    # 4000 trials: the RMSE's own sampling error is about 1/sqrt(2 * 4000) ≈ 1 %.
    assert abs(rmse / bound - 1) < 0.10


def test_bad_receivers_are_refused():
    with pytest.raises(ValueError, match=r"^receivers 1 and 2 coincide at \[0.0, 0.0\]$"):
        toa_least_squares(np.zeros((1, 2)), np.zeros((2, 2)), C)
    with pytest.raises(ValueError, match="needs three collinear sensors"):
        tdoa_three_collinear(np.zeros((1, 3)), np.array([[0, 0], [1, 0], [0, 1]]), C)
    with pytest.raises(ValueError, match="at least 3 receivers, not 2"):
        tdoa_least_squares(np.zeros((1, 2)), SYNC, C)
