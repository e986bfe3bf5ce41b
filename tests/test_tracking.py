"""Cycle-slip correction, median filter, outlier rejection and the Kalman tracker."""

import numpy as np
import pytest

from sw.alo import arrival_differences, closed_form
from sw.alo_exact import exact, residual_m
from sw.tracking import (CARRIER_PERIOD, KalmanTracker, correct_cycle_slips, median_filter,
                         median_position, reject_outliers, resolve_periods)
from sw.walkfree import pulse_centres, walkfree_arrival
from sw.sound import SPEED_20C as C


TX = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])
A = 0.03


def solve(dt):
    return closed_form(dt, TX, A, C)


def test_cycle_slips_are_corrected_against_the_previous_position():
    p = np.array([1.6, 2.0])
    n = 20
    dt = arrival_differences(np.tile(p, (n, 1)), np.full(n, np.pi / 2), TX, A, C)
    slipped = dt.copy()
    slipped[3, 0, 1] += CARRIER_PERIOD          # R3 late on Tx1: dt3 one period larger
    slipped[7, 1, 0] -= CARRIER_PERIOD          # R1 late on Tx2 affects both of its differences
    slipped[7, 1, 1] -= CARRIER_PERIOD
    before, _, _ = solve(slipped)
    # One period of slip moves the fix by most of a metre here (a 0.3 m threshold; seed
    # 002 suggests 1 m for a moving robot).
    assert np.linalg.norm(before[3] - p) > 0.3 or np.isnan(before[3]).any()
    corrected, periods, status = correct_cycle_slips(slipped, solve, reference=p, threshold=0.3)
    np.testing.assert_allclose(corrected, dt, atol=1e-15)
    assert periods[3].tolist() == [[0, -1], [0, 0]] and periods[7].tolist() == [[0, 0], [1, 1]]
    assert status[3] == status[7] == "corrected" and (status[[0, 1, 2, 4]] == "ok").all()


def test_periods_are_resolved_from_the_four_differences_alone():
    """No previous position: a difference a period off leaves a misfit of the exact
    solution that the right periods do not. With the walk-free arrivals' few tens of ns of
    noise the choice is nearly always right or the measure left unresolved; with a first edge's
    microsecond of walk the misfit cannot tell, which is why the demo resolves only the
    walk-free arrivals this way."""
    rng = np.random.default_rng(1)
    n = 60
    p = np.column_stack([rng.uniform(0.8, 1.8, n), rng.uniform(0.8, 2.2, n)])
    dt = arrival_differences(p, rng.uniform(0, 2 * np.pi, n), TX, A, C)
    solve_exact = lambda d: exact(d, TX, A, C)                          # noqa: E731
    fit = lambda d, xy, h: residual_m(d, xy, h, TX, A, C)               # noqa: E731
    # Every measure with a random pattern of late receivers (up to a period), and noise.
    lates = rng.integers(0, 2, size=(n, 2, 3))
    slipped = dt + 30e-9 * rng.standard_normal(dt.shape) \
        + CARRIER_PERIOD * (lates[:, :, 1:] - lates[:, :, :1])
    fixed, periods, status = resolve_periods(slipped, solve_exact, fit)
    resolved = status != "unresolved"
    assert resolved.sum() >= 0.85 * n, status
    right = resolved & np.all(np.abs(fixed - dt) < 2e-7, axis=(1, 2))
    # Rarely a wrong one fits better (measured: 1 of the 60, a whole transmitter's pair a
    # period off); the demo's outlier rejection follows.
    assert (resolved & ~right).sum() <= 2
    slipped_right = (lates[right] != lates[right][..., :1]).any(axis=(1, 2))
    assert (status[right] == np.where(slipped_right, "corrected", "ok")).all()
    walked = dt + 1e-6 * rng.standard_normal(dt.shape)
    _, periods, status = resolve_periods(walked, solve_exact, fit)
    assert ((periods != 0).any(axis=(1, 2)) & (status != "unresolved")).any()     # measured: 14 wrong
    with pytest.raises(ValueError, match="two transmitters"):
        resolve_periods(dt[:, :1], solve_exact, fit)


def test_walkfree_arrival_weights_the_pulse_centres_by_their_high_times():
    """Centres of runs on the crests of a carrier, however unequal their high times, give
    the first crest; a noisy narrow pulse (a weak crossing) weighs less than a wide one,
    by tan^2(pi h / T), the inverse variance of a crossing's centre."""
    T = CARRIER_PERIOD
    crest, highs = 1e-3, [2e-6, 5e-6, 8e-6, 10e-6]
    edges = [(crest + i * T - h / 2, crest + i * T + h / 2) for i, h in enumerate(highs)]
    assert np.allclose(pulse_centres(edges), crest)
    assert walkfree_arrival(edges) == pytest.approx(crest, abs=1e-15)
    # The first (2 µs) pulse's centre 1 µs off: weighted by tan^2(pi 0.08) = 0.068 against
    # tan^2(pi 0.4) = 9.5 of the last, it moves the arrival by 1 µs * 0.068 / 13.1.
    shifted = [(edges[0][0] + 1e-6, edges[0][1] + 1e-6)] + edges[1:]
    w = np.tan(np.pi * np.array(highs) / T) ** 2
    assert walkfree_arrival(shifted) - crest == pytest.approx(1e-6 * w[0] / w.sum(), rel=1e-9)
    assert np.isnan(walkfree_arrival([]))
    with pytest.raises(ValueError, match="after its rise"):
        walkfree_arrival([(2e-3, 1e-3)])
    with pytest.raises(ValueError, match="finite"):
        walkfree_arrival([(1e-3, np.nan)])


def test_median_filter_and_median_position():
    x = np.array([[0.0], [10.0], [0.0], [0.0], [1.0]])
    np.testing.assert_array_equal(median_filter(x, 3)[:, 0], [5.0, 0.0, 0.0, 0.0, 0.5])
    xy = np.array([[1, 1], [1.1, 0.9], [5, 5], [0.9, 1.2]])
    np.testing.assert_allclose(median_position(xy), [1.05, 1.1])
    with pytest.raises(ValueError, match="odd positive integer, not 4"):
        median_filter(x, 4)


def test_outliers_are_rejected():
    rng = np.random.default_rng(1)
    xy = rng.normal([1.0, 1.0], 0.02, (100, 2))
    xy[[5, 50]] = [[3.0, 1.0], [1.0, -2.0]]
    mask = reject_outliers(xy)
    assert not mask[5] and not mask[50] and mask.sum() >= 95
    # Five fixes, four a millimetre around the true point: their distances' median absolute
    # deviation is nil, which would reject the fifth, 7 mm off; a 1 cm floor keeps it, and
    # still rejects a fix a period off (decimetres).
    few = np.array([[1.601, 2.0], [1.599, 2.0], [1.6, 2.001], [1.6, 1.999], [1.607, 2.0]])
    assert not reject_outliers(few).all()
    assert reject_outliers(few, floor=0.01).all()
    assert reject_outliers(np.vstack([few, [[1.9, 2.3]]]), floor=0.01).tolist() == [True] * 5 + [False]


def test_kalman_tracker_follows_a_walk_and_gates_a_jump():
    rng = np.random.default_rng(2)
    t = np.arange(100) * 0.1
    truth = np.stack([0.5 * t, 0.2 * t], axis=1)
    z = truth + rng.normal(0, 0.03, truth.shape)
    z[40] += [2.0, -1.5]                                  # a cycle slip gone uncorrected
    est, accepted = KalmanTracker(accel_sigma=0.2, meas_sigma=0.03).track(t, z)
    assert not accepted[40] and accepted[41:].all()
    raw = np.sqrt(np.mean(np.sum((z[50:] - truth[50:]) ** 2, axis=1)))
    filt = np.sqrt(np.mean(np.sum((est[50:] - truth[50:]) ** 2, axis=1)))
    assert filt < 0.8 * raw                               # smoothing beats the raw fixes
