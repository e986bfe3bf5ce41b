"""ALO: angle localization and orientation from arrival differences (seed 002 §2–3).

Frames and signs (SYSTEM.md §3): the robot's reference receiver R1 is at its position,
R2 at distance ``a`` along the heading, R3 at ``a`` along heading + 90°. Arrival
differences are later minus reference, ``dt_k = T(R_k) - T(R1)``; the path advantages of
the seed are ``d = -c * dt``. Angles in radians; heading counter-clockwise from +x.
"""

import numpy as np


__all__ = [
    "receiver_positions", "arrival_differences", "angle_1d", "position_1d",
    "reception_angles", "horizontal_distance", "orientation_correction", "closed_form",
    "wrap_angle",
]

OK = "ok"
NON_PHYSICAL = "non-physical-delay"


def wrap_angle(angle):
    """Angle wrapped to [-pi, pi), radians."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _check_spacing(spacing):
    if not np.isfinite(spacing) or spacing <= 0:
        raise ValueError(f"receiver spacing must be positive, not {spacing!r}")


def receiver_positions(xy, heading, spacing):
    """Positions of R1, R2, R3 on the floor.

    Parameters
    ----------
    xy : ndarray, shape (..., 2), metres
    heading : ndarray, shape (...), radians
    spacing : float, metres

    Returns
    -------
    ndarray, shape (..., 3, 3), metres: ``[R1, R2, R3]``, z = 0.
    """
    _check_spacing(spacing)
    xy = np.asarray(xy, dtype=float)
    heading = np.asarray(heading, dtype=float)
    c, s = np.cos(heading), np.sin(heading)
    zero = np.zeros_like(c)
    r1 = np.stack([xy[..., 0], xy[..., 1], zero], axis=-1)
    r2 = r1 + spacing * np.stack([c, s, zero], axis=-1)
    r3 = r1 + spacing * np.stack([-s, c, zero], axis=-1)
    return np.stack([r1, r2, r3], axis=-2)


def arrival_differences(xy, heading, transmitters, spacing, c):
    """Exact (spherical-wave) arrival differences at the robot's receivers.

    Parameters
    ----------
    xy : ndarray, shape (..., 2), metres
    heading : ndarray, shape (...), radians
    transmitters : ndarray, shape (T, 3), metres
    spacing : float, metres
    c : float, m/s

    Returns
    -------
    ndarray, shape (..., T, 2), seconds: ``[dt2, dt3]`` for each transmitter,
    ``T(R_k) - T(R1)``.
    """
    rx = receiver_positions(xy, heading, spacing)                       # (..., 3, 3)
    tx = np.asarray(transmitters, dtype=float)                          # (T, 3)
    dist = np.linalg.norm(tx[:, None, :] - rx[..., None, :, :], axis=-1)  # (..., T, 3)
    return (dist[..., 1:] - dist[..., :1]) / c


def _path_advantages(dt, c):
    """Seed 002's d = -c dt: how much nearer the transmitter a receiver is than R1, metres."""
    return -c * np.asarray(dt, dtype=float)


def angle_1d(dt, spacing, c):
    """Vertical reception angle in one dimension, seed 002 eq. 2–3: ``cos β = d / a`` with
    ``d = V N / f = -c dt``.

    Parameters
    ----------
    dt : ndarray, seconds
        ``T(R2) - T(R1)``.
    spacing : float, metres
    c : float, m/s

    Returns
    -------
    beta : ndarray, radians in [0, pi]; NaN where ``|c dt| > a`` (non-physical).
    """
    _check_spacing(spacing)
    ratio = _path_advantages(dt, c) / spacing
    with np.errstate(invalid="ignore"):
        return np.where(np.abs(ratio) <= 1, np.arccos(np.clip(ratio, -1, 1)), np.nan)


def position_1d(dt, spacing, height, c):
    """Position on a line, seed 002 eq. 5 in its trigonometry-free form
    ``x = h d / sqrt(a² - d²)``.

    The geometry of seed 002 Fig. 2: transmitter at (0, h), R1 at (x, 0), R2 at (x - a, 0).
    The sign of x comes out of the sign of ``d = -c dt``: R2 hearing first means x > 0.

    Returns
    -------
    x : ndarray, metres; NaN where ``|c dt| >= a``.
    """
    _check_spacing(spacing)
    d = _path_advantages(dt, c)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.abs(d) < spacing, height * d / np.sqrt(spacing**2 - d**2), np.nan)


def reception_angles(dt2, dt3, spacing, c):
    """Horizontal and vertical reception angles, seed 002 eq. 4 as corrected in SYSTEM.md §4.

    With R1 at the origin, R2 at (a, 0, 0), R3 at (0, a, 0) and ``u`` the unit vector to the
    transmitter, the path advantages are ``d1 = a u_x`` and ``d2 = a u_y``, so
    ``cos α = d1 / sqrt(d1² + d2²)`` (α's sign that of d2) and
    ``cos β = sqrt(d1² + d2²) / a``, β measured from the receivers' plane. (The printed
    ``sin β = d2 / sqrt(d1² + d2²)`` is sin α.)

    Returns
    -------
    alpha : ndarray, radians in (-pi, pi]: direction of the transmitter counter-clockwise
        from the heading.
    beta : ndarray, radians in [0, pi/2]; NaN where ``sqrt(d1² + d2²) > a``.
    """
    _check_spacing(spacing)
    d1 = _path_advantages(dt2, c)
    d2 = _path_advantages(dt3, c)
    s = np.hypot(d1, d2)
    alpha = np.arctan2(d2, d1)
    with np.errstate(invalid="ignore"):
        beta = np.where(s <= spacing, np.arccos(np.clip(s / spacing, 0, 1)), np.nan)
    return alpha, beta


def horizontal_distance(dt2, dt3, spacing, height, c):
    """Horizontal distance from the robot to a transmitter's projection, seed 002 eq. 6
    without trigonometry: ``d = h / tan β = h s / sqrt(a² - s²)``, ``s = sqrt(d1² + d2²)``.

    Returns
    -------
    ndarray, metres; NaN where ``s >= a`` (non-physical: the transmitter would be on the
    floor or below).
    """
    _check_spacing(spacing)
    s = np.hypot(_path_advantages(dt2, c), _path_advantages(dt3, c))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(s < spacing, height * s / np.sqrt(spacing**2 - s**2), np.nan)


def orientation_correction(p, north=(1.0, 0.0)):
    """Orientation correction factor θ, seed 002 eq. 8 (corrected: the numerator is
    ``P_x N_x + P_y N_y``, SYSTEM.md §4) and eq. 9 for north = (1, 0).

    θ is the angle from the north vector N to the vector P from the robot to the
    transmitter's projection, signed counter-clockwise (eq. 8 gives its cosine; the sign
    comes from the cross product). The absolute heading is ``θ - α``.

    Parameters
    ----------
    p : ndarray, shape (..., 2)
    north : array_like, shape (2,) or (..., 2)

    Returns
    -------
    ndarray, radians.
    """
    p = np.asarray(p, dtype=float)
    n = np.broadcast_to(np.asarray(north, dtype=float), p.shape)
    dot = p[..., 0] * n[..., 0] + p[..., 1] * n[..., 1]
    norm = np.linalg.norm(p, axis=-1) * np.linalg.norm(n, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_theta = np.clip(dot / norm, -1, 1)
    cross = n[..., 0] * p[..., 1] - n[..., 1] * p[..., 0]
    return np.where(cross < 0, -1, 1) * np.arccos(cos_theta)


def _transmitter_frame(transmitters):
    """Origin, x axis and baseline of the frame of seed 002 Fig. 6 (Tx1 projection at the
    origin, Tx2 on +x), for two transmitters given in world coordinates."""
    tx = np.asarray(transmitters, dtype=float)
    if tx.shape != (2, 3):
        raise ValueError(f"ALO needs two transmitters as (x, y, z) rows, not an array of shape {tx.shape}")
    if not np.all(np.isfinite(tx)):
        raise ValueError(f"transmitter positions must be finite, not {tx.tolist()!r}")
    delta = tx[1, :2] - tx[0, :2]
    b = float(np.hypot(*delta))
    if b <= 0:
        raise ValueError(f"the two transmitters must not share a projection on the floor: {tx.tolist()!r}")
    if np.any(tx[:, 2] <= 0):
        raise ValueError(f"transmitters must be above the floor (z > 0), not {tx[:, 2].tolist()!r}")
    return tx, tx[0, :2], delta / b, b


def closed_form(dt, transmitters, spacing, c):
    """The paper's closed-form ALO fix: position and heading from two transmitters
    (seed 002 eq. 4, 6, 7, 8–9, with the corrections of SYSTEM.md §4).

    For each transmitter the horizontal distance comes from eq. 6 (trigonometry-free)
    with that transmitter's own height; the circles of eq. 7 are intersected in the frame
    with Tx1's projection at the origin and Tx2's on +x. Of the two mirror points, the one
    where the absolute headings seen from the two transmitters (θ − α, eq. 8–9) agree is
    kept; the heading is their circular mean. Where the circles do not meet (noise near
    the line between the transmitters) the nearest point on that line is taken.

    Parameters
    ----------
    dt : ndarray, shape (n, 2, 2), seconds
        ``[[tx1_dt2, tx1_dt3], [tx2_dt2, tx2_dt3]]`` per measure.
    transmitters : ndarray, shape (2, 3), metres
    spacing : float, metres
    c : float, m/s

    Returns
    -------
    xy : ndarray, shape (n, 2), metres
    heading : ndarray, shape (n,), radians
    status : ndarray of str, shape (n,): ``"ok"`` or ``"non-physical-delay"`` (an arrival
        difference larger than spacing/c allows; xy and heading are NaN).
    """
    tx, origin, ex, b = _transmitter_frame(transmitters)
    dt = np.asarray(dt, dtype=float)
    if dt.shape[-2:] != (2, 2):
        raise ValueError(f"arrival differences must have shape (n, 2, 2), not {dt.shape}")
    ey = np.array([-ex[1], ex[0]])
    rho = horizontal_distance(dt[..., 0], dt[..., 1], spacing, tx[:, 2], c)   # (n, 2)
    alpha, _ = reception_angles(dt[..., 0], dt[..., 1], spacing, c)            # (n, 2)
    xl = (rho[..., 0] ** 2 - rho[..., 1] ** 2 + b ** 2) / (2 * b)
    yl = np.sqrt(np.maximum(rho[..., 0] ** 2 - xl ** 2, 0))

    best = None
    for sign in (1, -1):
        xy = origin + xl[..., None] * ex + (sign * yl)[..., None] * ey
        psi = np.stack([orientation_correction(tx[i, :2] - xy) - alpha[..., i] for i in range(2)], axis=-1)
        disagreement = np.abs(wrap_angle(psi[..., 0] - psi[..., 1]))
        heading = np.arctan2(np.sin(psi).sum(-1), np.cos(psi).sum(-1))
        if best is None:
            best = (xy, heading, disagreement)
        else:
            take = disagreement < best[2]
            best = (np.where(take[..., None], xy, best[0]), np.where(take, heading, best[1]),
                    np.minimum(disagreement, best[2]))
    xy, heading, _ = best
    bad = ~np.all(np.isfinite(rho), axis=-1)
    status = np.where(bad, NON_PHYSICAL, OK)
    xy = np.where(bad[..., None], np.nan, xy)
    heading = np.where(bad, np.nan, heading)
    return xy, heading, status
