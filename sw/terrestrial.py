"""Synchronized stations (seed 001 §2): the quadratic for PA, the centroid of the major
intersections of three circles, and the two-station case with a prior position."""

import numpy as np

from .multilateration import circle_intersection


__all__ = ["pa_quadratic", "station_triangle_position", "major_intersections_centroid",
           "two_station_position"]


def pa_quadratic(i, j, a):
    """Coefficients of the quadratic for x = PA, seed 001 eq. 2, derived again.

    Frame of eq. 1 (SYSTEM.md §4, erratum 3): C at the origin, A at (a, 0), B at (0, a);
    PB = PA + i and PC = PA + j (eq. 3). From ``|P-A|² = x²``, ``|P-C|² = (x+j)²`` and
    ``|P-B|² = (x+i)²``: ``P = (u, v)`` with ``u = (2jx + j² + a²) / (2a)`` and
    ``v = (2(j-i)x + j² - i² + a²) / (2a)``, and ``u² + v² = (x+j)²`` gives

    * x²: ``4((i-j)² + j² - a²)`` (as printed),
    * x: ``4i³ + 8j³ - 4i²j - 4ij² - 4ia²`` (the printed ``4i³ - 6ij² - 4ia² - 2ji² - 4ja²``
      is wrong),
    * 1: ``2j⁴ + 2a⁴ + i⁴ - 2j²i² - 2a²i²`` (as printed).

    Returns
    -------
    (q2, q1, q0) : ndarrays
    """
    i, j = np.asarray(i, dtype=float), np.asarray(j, dtype=float)
    q2 = 4 * ((i - j) ** 2 + j ** 2 - a ** 2)
    q1 = 4 * i ** 3 + 8 * j ** 3 - 4 * i ** 2 * j - 4 * i * j ** 2 - 4 * i * a ** 2
    q0 = 2 * j ** 4 + 2 * a ** 4 + i ** 4 - 2 * j ** 2 * i ** 2 - 2 * a ** 2 * i ** 2
    return q2, q1, q0


def station_triangle_position(i, j, a):
    """Position of P in the station triangle from the range differences (seed 001 eq. 1–3).

    Parameters
    ----------
    i, j : ndarray, shape (n,), metres
        ``PB - PA`` and ``PC - PA`` (delay of B and C relative to A, times the speed).
    a : float, metres
        AC = BC.

    Returns
    -------
    xy : ndarray, shape (n, 2), metres, in the frame C = (0, 0), A = (a, 0), B = (0, a)
    pa : ndarray, shape (n,), metres
    status : ndarray of str: ``"ok"`` or ``"no-intersection"`` (no root gives
        non-negative distances)

    Of two admissible roots, the one placing P inside the triangle is taken.
    """
    if not a > 0:
        raise ValueError(f"station spacing must be positive, not {a!r}")
    i, j = np.asarray(i, dtype=float), np.asarray(j, dtype=float)
    q2, q1, q0 = pa_quadratic(i, j, a)
    disc = q1 ** 2 - 4 * q2 * q0
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.maximum(disc, 0))
        roots = np.stack([(-q1 + sq) / (2 * q2), (-q1 - sq) / (2 * q2)], axis=-1)
        linear = -q0 / q1
    roots = np.where(np.abs(q2)[..., None] < 1e-15 * (a ** 2), linear[..., None], roots)
    best_x = np.full(i.shape, np.nan)
    best_err = np.full(i.shape, np.inf)
    for k in range(2):
        x = roots[..., k]
        u = (2 * j * x + j ** 2 + a ** 2) / (2 * a)
        v = (2 * (j - i) * x + j ** 2 - i ** 2 + a ** 2) / (2 * a)
        ok = (x >= 0) & (x + i >= 0) & (x + j >= 0) & np.isfinite(x)
        # Both roots can satisfy every equation (two hyperbola branches meet twice): the
        # one inside the triangle, where seed 001 places P, is preferred.
        inside = (u >= 0) & (v >= 0) & (u + v <= a)
        err = np.abs(np.hypot(u - a, v) - x) + np.where(inside, 0, a)
        take = ok & (err < best_err)
        best_x, best_err = np.where(take, x, best_x), np.where(take, err, best_err)
    x = best_x
    xy = np.stack([(2 * j * x + j ** 2 + a ** 2) / (2 * a),
                   (2 * (j - i) * x + j ** 2 - i ** 2 + a ** 2) / (2 * a)], axis=-1)
    status = np.where(np.isfinite(x) & (disc >= -1e-12 * np.abs(q1) ** 2), "ok", "no-intersection")
    return xy, x, status


def major_intersections_centroid(centres, radii):
    """Centroid of the three major intersections of three circles (seed 001 §2.2).

    For each pair of circles, of its two intersection points the *major* one is the point
    inside the third circle when exactly one is (first case, Fig. 4); otherwise (second
    case, Fig. 5, no internal intersection) the one nearest the third circle. A pair that
    does not intersect contributes the point of the line of centres midway between the
    two circles. The position is the centroid of the three major points.

    Parameters
    ----------
    centres : ndarray, shape (3, 2), metres
    radii : ndarray, shape (n, 3), metres

    Returns
    -------
    xy : ndarray, shape (n, 2), metres
    points : ndarray, shape (n, 3, 2): the major intersections (pairs 01, 12, 20)
    """
    centres = np.asarray(centres, dtype=float)
    radii = np.atleast_2d(np.asarray(radii, dtype=float))
    points = []
    for p, q, o in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        left, right, rho = circle_intersection(centres[p], radii[:, p], centres[q], radii[:, q])
        gap_left = np.linalg.norm(left - centres[o], axis=-1) - radii[:, o]
        gap_right = np.linalg.norm(right - centres[o], axis=-1) - radii[:, o]
        inside_l, inside_r = gap_left <= 0, gap_right <= 0
        pick_left = np.where(inside_l ^ inside_r, inside_l, np.abs(gap_left) <= np.abs(gap_right))
        chosen = np.where(pick_left[:, None], left, right)
        # No intersection: midway between the two circles along the line of centres.
        delta = centres[q] - centres[p]
        length = np.hypot(*delta)
        e = delta / length
        outer = radii[:, p] + radii[:, q] < length
        along = np.where(outer, (radii[:, p] + length - radii[:, q]) / 2,
                         np.where(radii[:, p] >= radii[:, q], (radii[:, p] + radii[:, q] + length) / 2,
                                  -(radii[:, p] + radii[:, q] - length) / 2))
        fallback = centres[p] + along[:, None] * e
        points.append(np.where((rho >= 0)[:, None], chosen, fallback))
    points = np.stack(points, axis=1)
    return points.mean(axis=1), points


def two_station_position(centre1, r1, centre2, r2, prior):
    """Two stations and a prior (seed 001 §2.3): of the two circle intersections, the one
    nearest the previous position.

    Parameters
    ----------
    prior : ndarray, shape (n, 2) or (2,), metres

    Returns
    -------
    xy : ndarray, shape (n, 2), metres (NaN without an intersection)
    status : ndarray of str
    """
    left, right, rho = circle_intersection(centre1, r1, centre2, r2)
    prior = np.broadcast_to(np.asarray(prior, dtype=float), left.shape)
    take_left = np.linalg.norm(left - prior, axis=-1) <= np.linalg.norm(right - prior, axis=-1)
    xy = np.where(take_left[:, None], left, right)
    return xy, np.where(rho >= 0, "ok", "no-intersection")
