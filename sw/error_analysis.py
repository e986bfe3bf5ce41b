"""Error analysis of ALO (seed 002 §5): position-error maps for each error source and the
mean error against receiver spacing, for the paper's closed form and the exact solver."""

import numpy as np

from .alo import arrival_differences, closed_form, receiver_positions
from .alo_exact import exact


__all__ = ["plane_wave_differences", "SOURCES", "error_map", "mean_error_vs_spacing"]

#: The paper's figures: ±500 ns amplification mismatch, Tx2 4.2 cm low.
MISMATCH_S = 500e-9
TILT_M = 0.042


def plane_wave_differences(xy, heading, transmitters, spacing, c):
    """Arrival differences of a plane wave arriving from each transmitter's direction as
    seen from R1: what the closed form inverts exactly. Shape (n, T, 2), seconds."""
    rx = receiver_positions(xy, heading, spacing)                       # (n, 3, 3)
    tx = np.asarray(transmitters, dtype=float)
    u = tx[None, :, :] - rx[:, None, 0, :]
    u /= np.linalg.norm(u, axis=-1, keepdims=True)                      # (n, T, 3)
    offsets = rx[:, 1:, :] - rx[:, :1, :]                               # (n, 2, 3)
    return -np.einsum("nkd,ntd->ntk", offsets, u) / c


def _measure(xy, heading, transmitters, spacing, c, source, exact_model, mismatch_s, tilt_m):
    """Arrival differences with one error source alone (or all, ``"total"``)."""
    tx = np.asarray(transmitters, dtype=float)
    true_tx = tx.copy()
    if source in ("tilt", "total"):
        true_tx[1, 2] -= tilt_m
    forward = arrival_differences if (exact_model or source in ("plane-wave", "total")) else plane_wave_differences
    dt = forward(xy, heading, true_tx, spacing, c)
    if source in ("mismatch", "total"):
        return [dt + mismatch_s * np.array([s2, s3]) for s2 in (-1, 1) for s3 in (-1, 1)]
    return [dt]


SOURCES = ("plane-wave", "mismatch", "tilt", "total")


def error_map(points, transmitters, spacing, c, source, solver="closed-form", heading=0.0, *,
              mismatch_s=MISMATCH_S, tilt_m=TILT_M):
    """Position error at each point with one error source (``plane-wave``, ``mismatch``
    — ±500 ns on each arrival difference, averaged over the four sign combinations —,
    ``tilt`` — Tx2 4.2 cm low while the solver believes the ceiling level — or ``total``).

    For the closed form, the single sources are isolated as in seed 002 §5: ``mismatch``
    and ``tilt`` are applied to plane-wave differences (which the closed form inverts
    exactly), ``plane-wave`` uses the exact spherical differences. The exact solver always
    sees spherical differences (its model), so its ``plane-wave`` error is zero.

    Parameters
    ----------
    points : ndarray, shape (n, 2), metres
    transmitters : ndarray, shape (2, 3), metres: the geometry the solver believes
    spacing : float, metres
    source : one of SOURCES
    solver : ``"closed-form"`` or ``"exact"``
    heading : float, radians (the robot faces the system north in the paper's figures)
    mismatch_s, tilt_m : float: the size of the mismatch (seconds) and of the tilt (metres)

    Returns
    -------
    ndarray, shape (n,), metres (NaN where the solver has no answer).
    """
    if source not in SOURCES:
        raise ValueError(f"error source must be one of {', '.join(SOURCES)}, not {source!r}")
    if solver not in ("closed-form", "exact"):
        raise ValueError(f"solver must be 'closed-form' or 'exact', not {solver!r}")
    pts = np.asarray(points, dtype=float)
    hd = np.full(len(pts), heading)
    errors = []
    for dt in _measure(pts, hd, transmitters, spacing, c, source, solver == "exact", mismatch_s, tilt_m):
        if solver == "exact":
            est, _, _ = exact(dt, transmitters, spacing, c)
        else:
            est, _, _ = closed_form(dt, transmitters, spacing, c)
        errors.append(np.linalg.norm(est - pts, axis=1))
    return np.mean(errors, axis=0)


def mean_error_vs_spacing(points, transmitters, spacings, c, solver="closed-form", **sizes):
    """Mean error over ``points`` for each source and spacing (seed 002 Fig. 18).

    Returns
    -------
    dict of source -> ndarray, shape (len(spacings),), metres
    """
    return {source: np.array([np.nanmean(error_map(points, transmitters, a, c, source, solver, **sizes))
                              for a in spacings])
            for source in SOURCES}
