"""Exact ALO: x, y and heading fitted to all four arrival differences with the spherical-wave
model (no plane-wave approximation), started from the paper's closed form."""

import numpy as np

from .alo import OK, closed_form, receiver_positions, wrap_angle
from .multilateration import levenberg_marquardt


__all__ = ["exact", "alo_jacobian", "residual_m"]


def alo_jacobian(xy, heading, transmitters, spacing, c):
    """Model arrival differences and their derivatives with respect to (x, y, heading).

    Returns
    -------
    model : ndarray, shape (n, 2T), seconds
    jac : ndarray, shape (n, 2T, 3), seconds per metre (x, y) and per radian (heading)
    """
    tx = np.asarray(transmitters, dtype=float)
    rx = receiver_positions(xy, heading, spacing)                       # (n, 3, 3)
    vec = rx[:, None, :, :] - tx[None, :, None, :]                      # (n, T, 3, 3)
    dist = np.linalg.norm(vec, axis=-1)                                 # (n, T, 3)
    unit = vec / dist[..., None]                                        # d dist / d receiver
    model = (dist[..., 1:] - dist[..., :1]) / c                         # (n, T, 2)
    h = np.asarray(heading, dtype=float)
    # d receiver / d heading: R1 fixed, R2 = a (-sin, cos), R3 = a (-cos, -sin).
    dr = np.zeros(rx.shape)
    dr[:, 1, 0], dr[:, 1, 1] = -spacing * np.sin(h), spacing * np.cos(h)
    dr[:, 2, 0], dr[:, 2, 1] = -spacing * np.cos(h), -spacing * np.sin(h)
    ddist_dpsi = np.einsum("ntkd,nkd->ntk", unit, dr)                   # (n, T, 3)
    j = np.empty(model.shape + (3,))
    # Moving the robot moves every receiver alike.
    j[..., 0] = (unit[..., 1:, 0] - unit[..., :1, 0]) / c
    j[..., 1] = (unit[..., 1:, 1] - unit[..., :1, 1]) / c
    j[..., 2] = (ddist_dpsi[..., 1:] - ddist_dpsi[..., :1]) / c
    n, m = model.shape[0], model.shape[1] * model.shape[2]      # explicit: n may be 0
    return model.reshape(n, m), j.reshape(n, m, 3)


def exact(dt, transmitters, spacing, c, *, init=None, cov_s2=None, iterations=30, tolerance=1e-10):
    """Levenberg–Marquardt fit of (x, y, heading) to the measured arrival differences.

    Parameters
    ----------
    dt : ndarray, shape (n, T, 2), seconds
        ``[dt2, dt3]`` per transmitter (T >= 2).
    transmitters : ndarray, shape (T, 3), metres
    spacing : float, metres
    c : float, m/s
    init : tuple (xy, heading) or None
        Starting point; default the closed form (first two transmitters).
    cov_s2 : ndarray, shape (n, 2T, 2T), s², or None
        The covariance of each measure's differences (in the order of ``dt`` flattened):
        generalized least squares, the residuals whitened by it (two differences that share
        receiver 1's arrival are correlated; a weaker record weighs less). None: every
        difference alike.
    iterations : int
    tolerance : float
        Converged when a step is below this many metres (and radians), or the residual
        below 1 pm (noise-free data).

    Returns
    -------
    xy : ndarray, shape (n, 2), metres
    heading : ndarray, shape (n,), radians
    status : ndarray of str: ``"ok"``, ``"non-physical-delay"`` (no start),
        ``"no-convergence"``, or ``"bad-input"`` (a measure that is not a finite number).
    """
    dt = np.asarray(dt, dtype=float)
    n = dt.shape[0]
    target = dt.reshape(n, dt.shape[1] * dt.shape[2])
    if init is None:
        xy, heading, status = closed_form(dt[:, :2], np.asarray(transmitters)[:2], spacing, c)
    else:
        xy, heading = (np.array(v, dtype=float) for v in init)
        status = np.full(n, OK, dtype=object)
    status = np.asarray(status, dtype=object)
    alive = np.all(np.isfinite(xy), axis=-1) & np.isfinite(heading) & np.all(np.isfinite(target), axis=-1)
    theta = np.concatenate([np.nan_to_num(xy), np.nan_to_num(heading)[:, None]], axis=1)

    if cov_s2 is not None:
        # Whitened residuals ``L^-1 r`` with ``L L^T`` the covariance in metres of path.
        whiten = np.linalg.inv(np.linalg.cholesky(c ** 2 * np.asarray(cov_s2, dtype=float)))

    def residual_jac(th):
        # Residuals in metres of path (c * seconds) keep the normal equations well scaled.
        model, jac = alo_jacobian(th[:, :2], th[:, 2], transmitters, spacing, c)
        r, j = c * (model - np.nan_to_num(target)), c * jac
        if cov_s2 is not None:
            r, j = np.einsum("nab,nb->na", whiten, r), np.einsum("nab,nbk->nak", whiten, j)
        return r, j

    theta, converged = levenberg_marquardt(residual_jac, theta, iterations, tolerance, done=~alive,
                                           cost_floor=1e-24)
    status = np.where(alive & ~converged, "no-convergence", status)
    status = np.where(np.all(np.isfinite(target), axis=-1), status, "bad-input")   # a NaN measure
    xy = np.where(alive[:, None], theta[:, :2], np.nan)
    heading = np.where(alive, wrap_angle(theta[:, 2]), np.nan)
    return xy, heading, status.astype(str)


def residual_m(dt, xy, heading, transmitters, spacing, c):
    """RMS misfit of the arrival differences ``dt`` (shape (n, T, 2), seconds) to the
    position and heading given, metres of path (c times seconds); NaN where either is."""
    dt = np.asarray(dt, dtype=float)
    n = dt.shape[0]
    model, _ = alo_jacobian(np.nan_to_num(xy), np.nan_to_num(heading), transmitters, spacing, c)
    misfit = c * (model - dt.reshape(n, -1))
    rms = np.sqrt(np.mean(misfit ** 2, axis=1))
    return np.where(np.all(np.isfinite(xy), axis=1) & np.isfinite(heading), rms, np.nan)
