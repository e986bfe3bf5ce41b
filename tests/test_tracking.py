"""Cycle-slip correction, median filter, outlier rejection and the Kalman tracker."""

import numpy as np
import pytest

from sw.alo import arrival_differences, closed_form
from sw.tracking import (CARRIER_PERIOD, KalmanTracker, correct_cycle_slips, median_filter,
                         median_position, reject_outliers)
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
