"""Cramér–Rao lower bounds and GDOP for a geometry and a timing noise, as maps over an area."""

import numpy as np

from .alo_exact import alo_jacobian


__all__ = ["grid", "gdop", "toa_crlb", "tdoa_crlb", "alo_crlb"]


def grid(xlim, ylim, step):
    """Points of a rectangular grid: returns ``(X, Y, points)`` with ``points`` of shape
    (ny * nx, 2), so that ``f(points).reshape(X.shape)`` is a map. Limits inclusive, metres."""
    xs = np.arange(xlim[0], xlim[1] + step / 2, step)
    ys = np.arange(ylim[0], ylim[1] + step / 2, step)
    gx, gy = np.meshgrid(xs, ys)
    return gx, gy, np.stack([gx.ravel(), gy.ravel()], axis=1)


def _geometry(points, receivers, kind):
    p = np.asarray(points, dtype=float)
    r = np.asarray(receivers, dtype=float)
    vec = p[..., None, :] - r
    g = vec / np.linalg.norm(vec, axis=-1, keepdims=True)       # (..., N, D)
    if kind == "toa":
        return g
    if kind == "tdoa":
        return np.concatenate([g, np.ones(g.shape[:-1] + (1,))], axis=-1)
    raise ValueError(f"kind must be 'toa' or 'tdoa', not {kind!r}")


def _position_bound(h, dim):
    """sqrt(trace) of the position block of (HᵀH)⁻¹; inf where singular."""
    info = np.einsum("...mi,...mj->...ij", h, h)
    with np.errstate(all="ignore"):
        det_ok = np.linalg.cond(info) < 1e12
        inv = np.linalg.pinv(info)
    trace = np.trace(inv[..., :dim, :dim], axis1=-2, axis2=-1)
    return np.where(det_ok, np.sqrt(np.maximum(trace, 0)), np.inf)


def gdop(points, receivers, kind="toa"):
    """Geometric dilution of precision: position RMSE per unit range RMSE (unitless).

    Parameters
    ----------
    points : ndarray, shape (..., D), metres
    receivers : ndarray, shape (N, D), metres
    kind : ``"toa"`` (ranges known) or ``"tdoa"`` (unknown common offset)
    """
    h = _geometry(points, receivers, kind)
    return _position_bound(h, np.asarray(points).shape[-1])


def toa_crlb(points, receivers, sigma_t, c):
    """Cramér–Rao bound on position RMSE for TOA with independent Gaussian timing noise of
    standard deviation ``sigma_t`` (seconds) on every time of flight: ``c sigma_t GDOP``.

    Returns
    -------
    ndarray, shape (...), metres.
    """
    return c * sigma_t * gdop(points, receivers, "toa")


def tdoa_crlb(points, receivers, sigma_t, c):
    """Cramér–Rao bound on position RMSE for TDOA (the emission time a nuisance parameter)
    with independent Gaussian noise ``sigma_t`` on every arrival time. Metres."""
    return c * sigma_t * gdop(points, receivers, "tdoa")


def alo_crlb(xy, heading, transmitters, spacing, sigma_t, c):
    """Cramér–Rao bounds for ALO: independent Gaussian noise ``sigma_t`` on each receiver's
    arrival time, so each transmitter's ``(dt2, dt3)`` has covariance
    ``sigma_t² [[2, 1], [1, 2]]``; unknowns x, y and heading, spherical-wave model.

    Returns
    -------
    position : ndarray, shape (n,), metres (RMSE bound of x, y)
    heading : ndarray, shape (n,), radians
    """
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    heading = np.broadcast_to(np.asarray(heading, dtype=float), xy.shape[:1])
    _, jac = alo_jacobian(xy, heading, transmitters, spacing, c)   # (n, 2T, 3)
    t = jac.shape[1] // 2
    block = np.linalg.inv(np.array([[2.0, 1.0], [1.0, 2.0]]))
    w = np.kron(np.eye(t), block) / sigma_t ** 2
    info = np.einsum("nmi,mk,nkj->nij", jac, w, jac)
    with np.errstate(all="ignore"):
        cov = np.linalg.pinv(info)
        ok = np.linalg.cond(info) < 1e14
    pos = np.sqrt(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 0))
    return np.where(ok, pos, np.inf), np.where(ok, np.sqrt(np.maximum(cov[:, 2, 2], 0)), np.inf)
