"""Series of measures: cycle-slip correction and median filter (seed 002 §5–6), outlier
rejection, and a constant-velocity Kalman tracker with gating."""

import itertools

import numpy as np


__all__ = ["CARRIER_PERIOD", "correct_cycle_slips", "resolve_periods", "median_filter", "median_position",
           "reject_outliers", "KalmanTracker"]

#: One 40 kHz carrier period: a cycle slip shifts an arrival by a multiple of it.
CARRIER_PERIOD = 25e-6


def _slip_patterns(transmitters, max_periods):
    """Corrections, in periods, for every way the receivers can have triggered late.

    A receiver k late by s_k periods shifts ``dt_k = T(R_k) - T(R1)`` by ``(s_k - s_1)``
    periods, so the correction is ``-(s_k - s_1)``; only the differences matter, so one
    receiver of each transmitter is on time (min s = 0). Returns ``(offsets (m, T, 2),
    slips (m,))`` sorted by the number of late periods, ``sum s``."""
    per_tx = [(s1, s2, s3) for s1, s2, s3 in itertools.product(range(max_periods + 1), repeat=3)
              if min(s1, s2, s3) == 0]
    offsets, slips = [], []
    for combo in itertools.product(per_tx, repeat=transmitters):
        offsets.append([[-(s2 - s1), -(s3 - s1)] for s1, s2, s3 in combo])
        slips.append(sum(map(sum, combo)))
    order = np.argsort(slips, kind="stable")
    return np.array(offsets)[order], np.array(slips)[order]


def correct_cycle_slips(dt, solve, reference, *, threshold=1.0, period=CARRIER_PERIOD, max_periods=2):
    """Cycle-slip correction against the previous position (seed 002 §5, last part).

    A receiver that crosses its comparator threshold late shifts the arrival differences
    by a whole number of carrier periods (a late R1 shifts both of its transmitter's). When
    a measure's position lies more than ``threshold`` from the previous one, whole periods
    are added to or removed from its differences (each receiver up to ``max_periods`` late)
    until it agrees: of the corrections that bring it within the threshold, one explaining
    it with the fewest late periods (the paper applies ±25 µs "until" the position agrees),
    and of those the nearest to the previous position, is kept.

    Parameters
    ----------
    dt : ndarray, shape (n, T, 2), seconds
    solve : callable
        ``solve(dt) -> (xy, heading, status)`` on a batch of shape (m, T, 2).
    reference : array_like, shape (2,), metres
        Position before the first measure (the robot's last known position).
    threshold : float, metres
    period : float, seconds
    max_periods : int

    Returns
    -------
    corrected : ndarray, shape (n, T, 2), seconds
    periods : ndarray of int, shape (n, T, 2): the correction applied to each difference,
        in periods (seed 002 Fig. 20)
    status : ndarray of str: ``"ok"``, ``"corrected"``, or ``"unresolved"`` (no
        correction comes within the threshold; the measure is left as it was)
    """
    dt = np.asarray(dt, dtype=float)
    n, t, _ = dt.shape
    offsets, slips = _slip_patterns(t, max_periods)
    previous = np.asarray(reference, dtype=float)
    corrected = dt.copy()
    periods = np.zeros((n, t, 2), dtype=int)
    status = np.full(n, "ok", dtype=object)
    xy, _, st = solve(dt)
    for i in range(n):
        if st[i] == "ok" and np.linalg.norm(xy[i] - previous) <= threshold:
            previous = xy[i]
            continue
        cand_xy, _, cand_st = solve(dt[i] + period * offsets)
        dist = np.linalg.norm(cand_xy - previous, axis=1)
        dist = np.where(cand_st == "ok", dist, np.inf)
        within = dist <= threshold
        if within.any():
            fewest = slips[within].min()
            best = int(np.argmin(np.where(within & (slips == fewest), dist, np.inf)))
            corrected[i] = dt[i] + period * offsets[best]
            periods[i] = offsets[best]
            status[i] = "corrected"
            previous = cand_xy[best]
        else:
            status[i] = "unresolved"
    return corrected, periods, status.astype(str)


def resolve_periods(dt, solve, residual, *, tolerance=50e-6, ambiguity=2.0, period=CARRIER_PERIOD,
                    max_periods=1):
    """Whole carrier periods of each measure's arrival differences, from their redundancy
    alone (no previous position): two transmitters give four differences for three
    unknowns, so a difference a period off (8.6 mm of path) leaves a misfit that the right
    periods do not (in the demo's room: at most 15 µm RMS for the right ones, 60 µm and
    more for every other). Of the corrections (each receiver up to ``max_periods`` late or
    early against the others), the best fitting is kept if it fits within ``tolerance``
    metres of path RMS and ``ambiguity`` times better than every other; else the measure is
    unresolved. A wrong choice remains possible (a transmitter's pair shifted together fits
    nearly as well in some poses: 1 of 60 random poses at 30 ns of noise,
    ``tests/test_tracking.py``), so an outlier rejection should follow.

    Meant for differences precise to far below a period's path, like the walk-free
    arrivals (tens of nanoseconds: micrometres); first-edge differences walk by
    microseconds, which a misfit cannot tell from a wrong period.

    Parameters
    ----------
    dt : ndarray, shape (n, T, 2), seconds (T >= 2: a single transmitter has no redundancy)
    solve : callable
        ``solve(dt) -> (xy, heading, status)`` on a batch of shape (m, T, 2).
    residual : callable
        ``residual(dt, xy, heading) -> ndarray (m,)``, metres of path RMS.
    tolerance : float, metres
    ambiguity : float

    Returns
    -------
    corrected, periods, status
        As :func:`correct_cycle_slips`: ``status`` is ``"ok"`` (no correction),
        ``"corrected"`` or ``"unresolved"`` (no correction fits: left as it was).
    """
    dt = np.asarray(dt, dtype=float)
    n, t, _ = dt.shape
    if t < 2:
        raise ValueError(f"resolving periods needs at least two transmitters' differences, not {t}")
    offsets, slips = _slip_patterns(t, max_periods)
    corrected = dt.copy()
    periods = np.zeros((n, t, 2), dtype=int)
    status = np.full(n, "unresolved", dtype=object)
    for i in range(n):
        cand = dt[i] + period * offsets
        xy, heading, st = solve(cand)
        fit = residual(cand, xy, heading)
        fit = np.where(st == "ok", fit, np.inf)
        first, second = np.argsort(fit)[:2]
        if not (fit[first] <= tolerance and fit[second] >= ambiguity * fit[first]):
            continue
        best = int(first)
        corrected[i], periods[i] = cand[best], offsets[best]
        status[i] = "ok" if not offsets[best].any() else "corrected"
    return corrected, periods, status.astype(str)


def median_filter(values, window):
    """Running median along axis 0 with an odd ``window``; the window shrinks at the ends.
    NaN values are ignored (a window of NaN only gives NaN)."""
    if not isinstance(window, int) or window < 1 or window % 2 == 0:
        raise ValueError(f"median window must be an odd positive integer, not {window!r}")
    v = np.asarray(values, dtype=float)
    half = window // 2
    out = np.empty_like(v)
    for i in range(len(v)):
        chunk = v[max(0, i - half): i + half + 1]
        with np.errstate(all="ignore"):
            out[i] = np.nanmedian(chunk, axis=0) if np.isfinite(chunk).any() else np.nan
    return out


def median_position(xy):
    """Coordinate-wise median of a series of positions (seed 002 §6's median position)."""
    return np.nanmedian(np.asarray(xy, dtype=float), axis=0)


def reject_outliers(xy, k=3.5, floor=0.0):
    """Mask of inliers: points whose distance from the median position is within ``k``
    robust standard deviations (1.4826 × the median absolute deviation of the distances,
    at least ``floor``).

    Parameters
    ----------
    xy : ndarray, shape (n, D)
    k : float
    floor : float, the unit of ``xy``
        The smallest robust deviation: with a few tightly clustered points their median
        absolute deviation can be far below the estimate's real spread, and a good point
        a few millimetres off would be rejected as an outlier.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    xy = np.asarray(xy, dtype=float)
    finite = np.all(np.isfinite(xy), axis=1)
    if not finite.any():
        return finite
    dist = np.linalg.norm(xy - median_position(xy[finite]), axis=1)
    scale = 1.4826 * np.median(np.abs(dist[finite] - np.median(dist[finite])))
    scale = max(scale, floor, 1e-9)
    return finite & (np.abs(dist - np.median(dist[finite])) <= k * scale)


class KalmanTracker:
    """Constant-velocity Kalman filter in 2D (or 3D) with a chi-square gate.

    Parameters
    ----------
    accel_sigma : float
        Standard deviation of the white acceleration driving the model, m/s².
    meas_sigma : float
        Standard deviation of each position coordinate measured, metres.
    gate : float
        Mahalanobis distance squared beyond which a measure is rejected (default 13.8,
        the 99.9 % point of chi-square with 2 degrees of freedom).
    dim : int
        2 or 3.

    Attributes
    ----------
    x : ndarray, shape (2 dim,): position then velocity.
    p : ndarray, shape (2 dim, 2 dim): covariance.
    """

    def __init__(self, accel_sigma=0.5, meas_sigma=0.05, gate=13.8, dim=2):
        if accel_sigma <= 0 or meas_sigma <= 0:
            raise ValueError(f"noise levels must be positive, not {accel_sigma!r} and {meas_sigma!r}")
        self.q, self.r, self.gate, self.dim = accel_sigma, meas_sigma, gate, dim
        self.x = None
        self.p = None
        self.t = None
        self.misses = 0

    def _predict(self, t):
        d = self.dim
        dt = t - self.t
        f = np.eye(2 * d)
        f[:d, d:] = dt * np.eye(d)
        g = np.vstack([0.5 * dt ** 2 * np.eye(d), dt * np.eye(d)])
        x = f @ self.x
        p = f @ self.p @ f.T + self.q ** 2 * g @ g.T
        return x, p

    def update(self, t, z):
        """Feed a measure ``z`` (shape (dim,), metres; NaN for none) taken at time ``t``
        (seconds). Returns ``(position estimate, accepted)``."""
        z = np.asarray(z, dtype=float)
        d = self.dim
        if self.x is None:
            if not np.all(np.isfinite(z)):
                return np.full(d, np.nan), False
            self.x = np.concatenate([z, np.zeros(d)])
            self.p = np.diag([self.r ** 2] * d + [1.0] * d)
            self.t = t
            return z.copy(), True
        x, p = self._predict(t)
        accepted = False
        if np.all(np.isfinite(z)):
            h = np.hstack([np.eye(d), np.zeros((d, d))])
            s = h @ p @ h.T + self.r ** 2 * np.eye(d)
            innov = z - h @ x
            if innov @ np.linalg.solve(s, innov) <= self.gate or self.misses >= 3:
                k = p @ h.T @ np.linalg.inv(s)
                x = x + k @ innov
                p = (np.eye(2 * d) - k @ h) @ p
                accepted = True
        self.misses = 0 if accepted else self.misses + 1
        self.x, self.p, self.t = x, p, t
        return x[:d].copy(), accepted

    def track(self, times, positions):
        """Run over a series; returns ``(estimates (n, dim), accepted (n,))``."""
        out, acc = [], []
        for t, z in zip(times, positions):
            e, a = self.update(t, z)
            out.append(e)
            acc.append(a)
        return np.array(out), np.array(acc)
