"""ALO math: round trips, the plane-wave error, the errata of seed 002, the exact solver."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sw.alo import (angle_1d, arrival_differences, closed_form, horizontal_distance,
                    orientation_correction, position_1d, reception_angles, wrap_angle)
from sw.alo_exact import exact
from sw.bounds import grid
from sw.sound import SPEED_20C as C
from tier import examples


TX = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])   # seed 002 §6
AREA = ((-1.0, 3.4), (-3.0, 3.0))                      # seed 002 §5


def plane_wave_dt(u, spacing):
    """Arrival differences of a plane wave from direction u at receivers at (a,0,0), (0,a,0)."""
    return -spacing * np.asarray(u)[..., 0] / C, -spacing * np.asarray(u)[..., 1] / C


@settings(max_examples=examples(50), deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(0.05, np.pi / 2 - 0.05), st.floats(0.005, 0.3))
def test_reception_angles_round_trip_a_plane_wave(alpha, beta, spacing):
    u = np.array([np.cos(beta) * np.cos(alpha), np.cos(beta) * np.sin(alpha), np.sin(beta)])
    dt2, dt3 = plane_wave_dt(u, spacing)
    a, b = reception_angles(dt2, dt3, spacing, C)
    assert abs(wrap_angle(a - alpha)) < 1e-9 and abs(b - beta) < 1e-9


def test_erratum_1_printed_sin_beta_is_sin_alpha():
    """002 eq. 4 prints sin β = d2 / sqrt(d1² + d2²); that is sin α, not the elevation."""
    alpha, beta, a = np.radians(30), np.radians(50), 0.03
    u = np.array([np.cos(beta) * np.cos(alpha), np.cos(beta) * np.sin(alpha), np.sin(beta)])
    dt2, dt3 = plane_wave_dt(u, a)
    d1, d2 = -C * dt2, -C * dt3
    printed_beta = np.arcsin(d2 / np.hypot(d1, d2))
    assert abs(printed_beta - beta) > np.radians(10)          # the printed form fails
    assert abs(printed_beta - alpha) < 1e-9                   # ... because it is α
    assert abs(reception_angles(dt2, dt3, a, C)[1] - beta) < 1e-9


def test_erratum_2_orientation_numerator():
    """002 eq. 8 prints P_x N_x + P_y P_y; with a north other than (1, 0) it is wrong."""
    p, n = np.array([1.0, 2.0]), np.array([0.0, 1.0])
    true = np.arctan2(p[1], p[0]) - np.arctan2(n[1], n[0])
    printed = np.arccos(np.clip((p[0] * n[0] + p[1] * p[1]) / (np.linalg.norm(p) * np.linalg.norm(n)), -1, 1))
    assert abs(abs(printed) - abs(true)) > 0.1
    assert abs(orientation_correction(p, n) - true) < 1e-12
    assert abs(orientation_correction(p) - np.arctan2(2, 1)) < 1e-12       # eq. 9


@settings(max_examples=50, deadline=None)
@given(st.floats(0.2, 5.0), st.floats(1.0, 4.0), st.floats(0.005, 0.3))
def test_1d_angle_and_position_round_trip(x, h, a):
    # Seed 002 Fig. 2: transmitter at (0, h), R1 at (x, 0), R2 at (x - a, 0).
    for sign in (1, -1):
        xr = sign * x
        r2 = xr - a if sign > 0 else xr + a   # R2 on the transmitter's side keeps eq. 1's triangle
        dt = (np.hypot(r2, h) - np.hypot(xr, h)) / C
        # The exact x from the plane-wave formula differs by the plane-wave error: bounded
        # by a (the receivers' size) for these heights.
        assert abs(abs(position_1d(dt, a, h, C)) - x) < 2 * a
    beta = angle_1d(np.array([-0.01 / C, 0.04 / C]), 0.03, C)
    assert np.isclose(np.cos(beta[0]), 0.01 / 0.03) and np.isnan(beta[1])


def test_horizontal_distance_trig_free_equals_h_over_tan_beta():
    a, h = 0.03, 2.8
    dt2, dt3 = np.array([-2e-5]), np.array([-4e-5])
    _, beta = reception_angles(dt2, dt3, a, C)
    assert np.isclose(horizontal_distance(dt2, dt3, a, h, C), h / np.tan(beta))


def test_closed_form_round_trip_with_the_plane_wave_error():
    rng = np.random.default_rng(3)
    xy = np.stack([rng.uniform(*AREA[0], 500), rng.uniform(*AREA[1], 500)], axis=1)
    heading = rng.uniform(-np.pi, np.pi, 500)
    for spacing in (0.01, 0.03):
        est, h, status = closed_form(arrival_differences(xy, heading, TX, spacing, C), TX, spacing, C)
        assert (status == "ok").all()
        # The plane-wave approximation misplaces the robot by about the receivers' size;
        # near the line joining the transmitters the circles of eq. 7 meet at a grazing
        # angle and amplify it (up to ~7 spacings in this area, measured).
        error = np.linalg.norm(est - xy, axis=1)
        assert np.median(error) < spacing and error.max() < 10 * spacing
        assert np.degrees(np.abs(wrap_angle(h - heading))).max() < 10


def test_plane_wave_error_grows_with_spacing():
    """Seed 002 §5: the error at 30 cm is about ten times that at 3 cm."""
    _, _, pts = grid(*AREA, 0.2)
    heading = np.zeros(len(pts))
    mean = {}
    for spacing in (0.03, 0.30):
        est, _, _ = closed_form(arrival_differences(pts, heading, TX, spacing, C), TX, spacing, C)
        mean[spacing] = np.nanmean(np.linalg.norm(est - pts, axis=1))
    assert 7 < mean[0.30] / mean[0.03] < 13


def test_non_physical_delay_is_flagged_not_solved():
    dt = np.array([[[-1e-4, 0.0], [-2e-5, -3e-5]]])      # 100 µs at 3 cm: more than a/c
    xy, h, status = closed_form(dt, TX, 0.03, C)
    assert status[0] == "non-physical-delay" and np.isnan(xy).all() and np.isnan(h[0])


def test_exact_solver_over_the_whole_error_analysis_area():
    """Better than 1 mm and 0.01° on noise-free data over seed 002 §5's area."""
    _, _, pts = grid(*AREA, 0.1)
    rng = np.random.default_rng(5)
    heading = rng.uniform(-np.pi, np.pi, len(pts))
    for spacing in (0.01, 0.03, 0.30):
        xy, h, status = exact(arrival_differences(pts, heading, TX, spacing, C), TX, spacing, C)
        assert (status == "ok").all()
        assert np.linalg.norm(xy - pts, axis=1).max() < 1e-3
        assert np.degrees(np.abs(wrap_angle(h - heading))).max() < 0.01


def test_exact_solver_with_a_tilted_ceiling():
    """With the true (tilted) transmitter heights the exact fit removes the tilt error."""
    tilted = TX.copy()
    tilted[1, 2] -= 0.042
    pts = np.array([[1.0, 1.0], [1.6, 2.0], [-0.5, -2.5]])
    dt = arrival_differences(pts, np.zeros(3), tilted, 0.03, C)
    xy, _, _ = exact(dt, tilted, 0.03, C)
    assert np.linalg.norm(xy - pts, axis=1).max() < 1e-6
    xy_paper, _, _ = closed_form(dt, TX, 0.03, C)         # the paper's belief: level ceiling
    assert np.linalg.norm(xy_paper - pts, axis=1).max() > 0.02


def test_bad_geometry_is_refused():
    with pytest.raises(ValueError, match=r"^receiver spacing must be positive, not 0$"):
        reception_angles(0.0, 0.0, 0, C)
    with pytest.raises(ValueError, match="must not share a projection"):
        closed_form(np.zeros((1, 2, 2)), np.array([[0, 0, 2.8], [0, 0, 2.0]]), 0.03, C)


def test_exact_solver_flags_a_nan_measure_and_solves_the_rest():
    """A NaN measure, even with a starting point given, is "bad-input" (not "ok" with a NaN
    position), and it does not stop the other rows of the batch."""
    from sw.alo_exact import exact
    pts = np.array([[1.0, 1.0], [0.5, -1.0], [2.0, 0.5]])
    heading = np.array([0.3, 1.2, -2.0])
    dt = arrival_differences(pts, heading, TX, 0.03, C)
    dt[1, 0, 0] = np.nan
    for init in (None, (pts + 0.05, heading + 0.02)):
        xy, h, status = exact(dt, TX, 0.03, C, init=init)
        assert list(status) == ["ok", "bad-input", "ok"], (init is None, status)
        assert np.isnan(xy[1]).all() and np.isnan(h[1])
        np.testing.assert_allclose(xy[[0, 2]], pts[[0, 2]], atol=1e-6)   # noise-free: micrometres


def test_exact_solver_weighs_the_differences_by_their_covariance():
    """Generalized least squares: a difference said to be a hundred times noisier than the
    others moves the fix far less than in the unweighted fit, and a covariance proportional
    to the identity gives the unweighted fix."""
    pts = np.array([[1.0, 1.0], [1.6, 2.0]])
    heading = np.array([0.4, -1.0])
    dt = arrival_differences(pts, heading, TX, 0.03, C)
    dt[:, 1, 0] += 300e-9                                  # Tx2's first difference off by 300 ns
    plain, plain_h, _ = exact(dt, TX, 0.03, C)
    cov = np.tile(np.diag([1.0, 1.0, 1e4, 1.0]) * (30e-9) ** 2, (2, 1, 1))
    weighted, weighted_h, status = exact(dt, TX, 0.03, C, cov_s2=cov)
    assert (status == "ok").all()
    plain_err = np.linalg.norm(plain - pts, axis=1)
    weighted_err = np.linalg.norm(weighted - pts, axis=1)
    # Down-weighted by 100 in standard deviation: its pull is ~1e-4 of the unweighted one's
    # (the other three differences fit the three unknowns exactly); a factor 30 leaves room.
    assert np.all(plain_err > 3e-3), plain_err            # 300 ns: 0.1 mm of path, millimetres on the floor
    assert np.all(weighted_err < plain_err / 30), (weighted_err, plain_err)
    same, same_h, _ = exact(dt, TX, 0.03, C, cov_s2=np.tile(np.eye(4) * 4e-16, (2, 1, 1)))
    np.testing.assert_allclose(same, plain, atol=1e-9)     # the same minimum: LM's tolerance
    np.testing.assert_allclose(same_h, plain_h, atol=1e-9)
