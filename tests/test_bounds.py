"""Cramér–Rao bounds and GDOP maps."""

import numpy as np

from sw.alo import arrival_differences
from sw.alo_exact import exact
from sw.bounds import alo_crlb, gdop, grid, tdoa_crlb, toa_crlb
from sw.sound import SPEED_20C as C


TX = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])


def test_maps_over_an_area_have_the_grid_shape():
    gx, gy, pts = grid((-0.1, 0.7), (0.2, 0.8), 0.05)
    rx = np.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]])
    for f in (lambda p: gdop(p, rx), lambda p: toa_crlb(p, rx, 1e-7, 340.0), lambda p: tdoa_crlb(p, rx, 1e-7, 340.0)):
        m = f(pts).reshape(gx.shape)
        assert m.shape == gx.shape and np.all(np.isfinite(m)) and np.all(m > 0)


def test_gdop_of_a_square_centre_and_collinear_degeneracy():
    rx = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    # At the centre of a symmetric square HᵀH = 2 I, so GDOP = sqrt(2 · 1/2) = 1.
    assert np.isclose(gdop(np.array([0.0, 0.0]), rx), 1.0)
    # On the line of collinear receivers, y is unobservable.
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert np.isinf(gdop(np.array([3.0, 0.0]), line))
    # The unknown offset of TDOA can only make things worse.
    assert tdoa_crlb(np.array([0.2, 0.3]), rx, 1e-7, 340.0) >= toa_crlb(np.array([0.2, 0.3]), rx, 1e-7, 340.0)


def test_alo_exact_solver_reaches_its_bound():
    """Monte Carlo RMSE of the exact solver within 10 % of the ALO CRLB (small noise, where
    the estimator is efficient)."""
    rng = np.random.default_rng(7)
    p, psi, a, sigma = np.array([1.0, 1.0]), 0.3, 0.03, 20e-9
    trials = 3000
    dt = arrival_differences(np.tile(p, (trials, 1)), np.full(trials, psi), TX, a, C)
    arrivals = rng.normal(0, sigma, (trials, 2, 3))          # independent noise per receiver
    noisy = dt + arrivals[..., 1:] - arrivals[..., :1]
    xy, h, status = exact(noisy, TX, a, C)
    rmse = np.sqrt(np.mean(np.sum((xy - p) ** 2, axis=1)))
    bound, hbound = alo_crlb(p, psi, TX, a, sigma, C)
    assert abs(rmse / bound[0] - 1) < 0.10
    assert abs(np.sqrt(np.mean((h - psi) ** 2)) / hbound[0] - 1) < 0.10
