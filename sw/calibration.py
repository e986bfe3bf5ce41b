"""Calibration of an ALO installation from measures at known poses (issue 15).

What no solver can remove is systematic: each receiver's path delay (amplifier, filter,
wiring: seed 002 §5's ±500 ns), transmitters that are not where the robot believes (the
4.2 cm tilt), the speed of sound and the receiver triangle's size. Measured at known poses
``(x, y, heading)``, the four arrival differences a pose gives are, on the exact
spherical-wave model (:func:`sw.alo_exact.alo_jacobian`),

    dt[t, k] = (|R_k - T_t| - |R_1 - T_t|) / c + d_k,        k = 2, 3

with ``d_k`` receiver k's delay less receiver 1's. :func:`calibrate` fits ``d_2, d_3``, every
transmitter's position and optionally ``c`` and the spacing by least squares with a robust
loss (a measure a period off must not pull the fit), and reports their standard
uncertainties from the Jacobian and the residual. A pose set that cannot tell a parameter
apart (a single pose; headings that do not vary, so delays and geometry mix) is refused by
a rank check that names the parameter.

Not every pose need be known (self-calibration): a pose's position or heading given as NaN
is fitted with the installation, rows with the same ``points`` label sharing one unknown
position (the robot spun in place at a point nobody measured). Spins at one known point
and at unknown ones leave the scale to the wavefronts' curvature over the receivers' few
centimetres (a scaling about the known point keeps every direction): observable in exact
arithmetic, so the rank check passes, but poorly with noise, as the stated uncertainties
show; a prior on the transmitters (``transmitter_sigma_m``) or a second known point fixes it.
"""

from dataclasses import dataclass, field

import numpy as np

from .alo_exact import alo_jacobian, exact


__all__ = ["Calibration", "CalibrationError", "calibrate", "apply_delays"]


class CalibrationError(ValueError):
    """The poses or measures cannot give the calibration asked for."""


@dataclass
class Calibration:
    """The fitted installation. Times in seconds, lengths in metres.

    ``receiver_delays_s`` has one entry per receiver, the first 0 (only differences are
    observable); ``uncertainty`` maps each fitted parameter's name to its standard
    uncertainty (``"delay_2"``, ``"tx1_z"``, ``"speed"``, ``"point_A_x"``, ...);
    ``points_m`` the fitted ``[x, y]`` of each unknown point, by its label; ``rejected`` the
    measures left out of the uncertainties, ``(index among those given, why)``;
    ``baseline_rms_s`` the same measures' RMS misfit to the installation as believed before
    the fit, at the poses as given (known poses only): a calibration that does not beat it
    makes the fixes worse."""
    receiver_delays_s: np.ndarray
    transmitters_m: np.ndarray
    speed_m_s: float
    spacing_m: float
    residual_rms_s: float
    poses: int
    uncertainty: dict = field(default_factory=dict)
    outliers: int = 0
    rejected: list = field(default_factory=list)
    baseline_rms_s: float = float("nan")
    points_m: dict = field(default_factory=dict)

    def as_dict(self):
        return {"receiver_delays_s": [float(v) for v in self.receiver_delays_s],
                "transmitters_m": [[float(v) for v in t] for t in self.transmitters_m],
                "speed_m_s": float(self.speed_m_s), "spacing_m": float(self.spacing_m),
                "residual_rms_s": float(self.residual_rms_s), "poses": int(self.poses),
                "outliers": int(self.outliers), "rejected": [[int(i), str(why)] for i, why in self.rejected],
                "baseline_rms_s": float(self.baseline_rms_s),
                "uncertainty": {k: float(v) for k, v in self.uncertainty.items()},
                "points_m": {str(k): [float(v) for v in xy] for k, xy in self.points_m.items()}}

    @classmethod
    def from_dict(cls, data):
        """The inverse of :meth:`as_dict` (the JSON of ``build.py calibrate``).

        Raises
        ------
        CalibrationError
            Data that is not a calibration of three receivers and two transmitters.
        """
        try:
            cal = cls(receiver_delays_s=np.array(data["receiver_delays_s"], dtype=float),
                      transmitters_m=np.array(data["transmitters_m"], dtype=float),
                      speed_m_s=float(data["speed_m_s"]), spacing_m=float(data["spacing_m"]),
                      residual_rms_s=float(data.get("residual_rms_s", np.nan)), poses=int(data.get("poses", 0)),
                      uncertainty=dict(data.get("uncertainty", {})), outliers=int(data.get("outliers", 0)),
                      points_m={k: list(v) for k, v in dict(data.get("points_m", {})).items()},
                      rejected=[tuple(r) for r in data.get("rejected", [])],
                      baseline_rms_s=float(data.get("baseline_rms_s", np.nan)))
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise CalibrationError(f"not a calibration ({type(error).__name__}: {error})") from None
        if cal.receiver_delays_s.shape != (3,) or cal.transmitters_m.shape != (2, 3):
            raise CalibrationError(f"a calibration needs 3 receiver delays and 2 transmitters, not "
                                   f"{cal.receiver_delays_s.shape[0]} and {cal.transmitters_m.shape[0]}")
        return cal


def apply_delays(dt, calibration):
    """Arrival differences (n, T, 2) with the calibrated receiver delays taken out."""
    d = np.asarray(calibration.receiver_delays_s, dtype=float)
    return np.asarray(dt, dtype=float) - (d[1:] - d[0])


def calibrate(dt, poses, transmitters, *, points=None, spacing=0.03, speed=343.2, fit_speed=False,
              fit_spacing=False, noise_s=50e-9, cov_s2=None, transmitter_sigma_m=None, pose_sigma=None,
              speed_sigma_m_s=None, rank_tolerance=1e-6):
    """Fit the installation to arrival differences measured at known (or partly unknown) poses.

    Parameters
    ----------
    dt : array_like, shape (n, T, 2), seconds
        ``[dt2, dt3]`` per transmitter for each pose (later minus receiver 1), as measured.
    poses : array_like, shape (n, 3)
        ``x, y`` in metres and the heading in radians of each measure; NaN where unknown
        (``x`` and ``y`` both or neither): fitted.
    points : array_like, shape (n,), or None
        A label per measure: measures with the same label and an unknown position share it
        (one spin in place); None: each unknown position is the measure's own.
    transmitters : array_like, shape (T, 3), metres
        Where the transmitters are believed to be: the fit's start.
    spacing, speed : float
        The receiver triangle's side (m) and the speed of sound (m/s): fitted if
        ``fit_spacing`` / ``fit_speed``, else taken as given.
    noise_s : float
        The differences' noise, seconds: the scale of the robust loss (residuals beyond
        about three times it pull less and less).
    cov_s2 : array_like, shape (n, 2T, 2T), s², or None
        Each measure's own covariance of its differences (``[dt2, dt3]`` of each transmitter
        in turn, as :attr:`sw.track.Measure.band_cov_s2`), in place of ``noise_s``: its
        residuals are whitened by it (a weak channel's measures weigh less, and the two
        differences of a transmitter share its reference receiver's error), the robust
        loss and the outliers' 5 are in its standard deviations. None: ``noise_s`` for all.
    transmitter_sigma_m : float, array_like of shape (T, 3), or None; metres
        How far the transmitters may be from where they are believed, one standard
        deviation per coordinate (a tape measure's few centimetres; ``inf`` for a coordinate
        nobody measured): a prior. Spins at one known point and at unknown ones see the
        transmitters' directions only, which a scaling about the known point keeps: the
        scale then comes from this (or from the wavefronts' curvature over the receivers'
        few centimetres: poorly). None: no prior, the measures alone.
    pose_sigma : tuple (metres, radians) or None
        How well the known poses are known, one standard deviation: the position of each
        point (measures with one label share it: a spin in place) and each heading are then
        fitted too, with this prior around what was given (a tape measure's millimetres, a
        turntable's tenths of a degree). None: the known poses are taken as exact.
    speed_sigma_m_s : float or None
        With ``fit_speed``: how well ``speed`` is known beforehand (a thermometer's degree is
        0.6 m/s), a prior; None: the measures alone (over a few metres the speed trades
        with the transmitters' heights: both scale the angles).
    rank_tolerance : float
        A parameter is unobservable when the scaled Jacobian's smallest singular value
        is below this fraction of its largest.

    Returns
    -------
    Calibration

    Raises
    ------
    CalibrationError
        Too few good measures, poses with one of ``x, y`` unknown, or a pose set that
        leaves a parameter unobservable (named).
    """
    from scipy.optimize import least_squares      # here: 0.5 s that option checks need not pay
    dt = np.asarray(dt, dtype=float)
    poses = np.asarray(poses, dtype=float)
    tx0 = np.asarray(transmitters, dtype=float)
    if dt.ndim != 3 or dt.shape[2] != 2 or dt.shape[1] != len(tx0) or poses.shape != (len(dt), 3):
        raise CalibrationError(f"need differences of shape (n, {len(tx0)}, 2) and poses of shape (n, 3), "
                               f"not {dt.shape} and {poses.shape}")
    for name, value in (("noise_s", noise_s), ("spacing", spacing), ("speed", speed)):
        if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value) and value > 0):
            raise CalibrationError(f"{name} must be a positive number, not {value!r}")
    labels = np.arange(len(dt)).astype(str) if points is None else np.asarray(points).astype(str)
    if transmitter_sigma_m is not None:
        prior = np.broadcast_to(np.asarray(transmitter_sigma_m, dtype=float), tx0.shape) \
            if np.ndim(transmitter_sigma_m) in (0, 2) and np.size(transmitter_sigma_m) in (1, tx0.size) else None
        if prior is None or not np.all(prior > 0):
            raise CalibrationError(f"the transmitters' uncertainty must be positive metres, one or one per "
                                   f"coordinate ({tx0.shape}), not {transmitter_sigma_m!r}")
    if labels.shape != (len(dt),):
        raise CalibrationError(f"need one point label per measure ({len(dt)}), not {labels.shape}")
    half = np.isnan(poses[:, 0]) != np.isnan(poses[:, 1])
    if half.any():
        raise CalibrationError(f"pose {int(np.argmax(half))} has one of x, y unknown: {poses[half][0].tolist()}")
    if np.any(np.isinf(poses)):
        raise CalibrationError(f"poses must be finite numbers or NaN (unknown), not {poses[np.isinf(poses)][0]!r}")
    unlabelled = np.isnan(poses[:, 0]) & (np.char.strip(labels) == "")
    if unlabelled.any():
        raise CalibrationError(f"measure {int(np.argmax(unlabelled))} has an unknown position and no point label")
    good = np.all(np.isfinite(dt.reshape(len(dt), dt.shape[1] * 2)), axis=1)
    t = len(tx0)
    if cov_s2 is not None:
        cov_s2 = np.asarray(cov_s2, dtype=float)
        if cov_s2.shape != (len(dt), 2 * t, 2 * t):
            raise CalibrationError(f"need one covariance of shape ({2 * t}, {2 * t}) per measure ({len(dt)}), not "
                                   f"{cov_s2.shape}")
        good &= np.all(np.isfinite(cov_s2.reshape(len(dt), -1)), axis=1)
    dt, poses, labels = dt[good], poses[good].copy(), labels[good]
    # The residuals' whitening, one (2T, 2T) matrix a measure: L^-1 of its covariance L L^T.
    if cov_s2 is None:
        whiten = np.tile(np.eye(2 * t) / noise_s, (len(dt), 1, 1))
    else:
        try:
            whiten = np.linalg.inv(np.linalg.cholesky(cov_s2[good]))
        except np.linalg.LinAlgError:
            raise CalibrationError("a measure's covariance is not positive definite") from None
    names = ["delay_2", "delay_3"] + [f"tx{i + 1}_{a}" for i in range(t) for a in "xyz"]
    # Parameters in units that make the Jacobian's columns comparable: delays in µs,
    # positions in metres, the speed as a fraction of its start, the spacing in metres.
    scale = [1e-6, 1e-6] + [1.0] * (3 * t)
    start = [0.0, 0.0] + list(tx0.ravel())
    if speed_sigma_m_s is not None and not (np.isfinite(speed_sigma_m_s) and speed_sigma_m_s > 0):
        raise CalibrationError(f"the speed's prior must be a positive number of m/s, not {speed_sigma_m_s!r}")
    if fit_speed:
        names.append("speed")
        scale.append(speed)
        start.append(speed)
    if fit_spacing:
        names.append("spacing")
        scale.append(1.0)
        start.append(spacing)
    unknown_xy = np.isnan(poses[:, 0])
    unknown_heading = np.isnan(poses[:, 2])
    point_names = list(dict.fromkeys(labels[unknown_xy]))
    if unknown_xy.any() or unknown_heading.any():
        # Where the exact solver on the believed installation puts each measure: the start
        # of what is unknown (a point: the median of its measures).
        guess_xy, guess_heading, _ = exact(dt, tx0, spacing, speed)
        at = poses[:, :2].copy()
        for name in point_names:
            rows = unknown_xy & (labels == name)
            if not np.isfinite(guess_xy[rows]).any():
                raise CalibrationError(f"the exact solver places none of point {name}'s {rows.sum()} measures: "
                                       f"no start for its position")
            names += [f"point_{name}_x", f"point_{name}_y"]
            scale += [1.0, 1.0]
            at[rows] = np.nanmedian(guess_xy[rows], axis=0)
            start += list(at[rows][0])
        for row in np.nonzero(unknown_heading)[0]:
            names.append(f"heading_{row}")
            scale.append(1.0)
            start.append(guess_heading[row] if np.isfinite(guess_heading[row]) else
                         _best_heading(dt[row], at[row], tx0, spacing, speed))
    known = ~unknown_xy
    known_points = list(dict.fromkeys(labels[known])) if pose_sigma is not None else []
    known_headings = np.nonzero(~unknown_heading)[0] if pose_sigma is not None else np.zeros(0, int)
    if pose_sigma is not None:
        sigma_pose = np.asarray(pose_sigma, dtype=float)
        if sigma_pose.shape != (2,) or not np.all(sigma_pose > 0):
            raise CalibrationError(f"the poses' uncertainty must be two positive numbers (metres, radians), not "
                                   f"{pose_sigma!r}")
        for name in known_points:
            names += [f"known_{name}_dx", f"known_{name}_dy"]
            scale += [sigma_pose[0]] * 2
            start += [0.0, 0.0]
        names += [f"heading_offset_{row}" for row in known_headings]
        scale += [sigma_pose[1]] * len(known_headings)
        start += [0.0] * len(known_headings)
    needed_names = len(names) - 2 * len(known_points) - len(known_headings)
    scale = np.array(scale)
    needed = -(-needed_names // (2 * t)) + 1          # measures give 2T equations each; and redundancy
    if len(dt) < needed:
        raise CalibrationError(f"{len(dt)} good measure{'' if len(dt) == 1 else 's'} cannot fit {len(names)} "
                               f"parameters: at least {needed} "
                               f"poses are needed (spinning in place at two known points gives them)")

    def unpack(p):
        p = p * scale
        delays, tx = p[:2], p[2:2 + 3 * t].reshape(t, 3)
        rest = list(p[2 + 3 * t:])
        c = rest.pop(0) if fit_speed else speed
        a = rest.pop(0) if fit_spacing else spacing
        pose = poses.copy()
        fitted = {}
        for name in point_names:
            fitted[name] = (rest.pop(0), rest.pop(0))
            pose[unknown_xy & (labels == name), :2] = fitted[name]
        n_unknown = int(unknown_heading.sum())
        pose[unknown_heading, 2] = rest[:n_unknown]
        rest = rest[n_unknown:]
        offsets = []
        for name in known_points:
            d = (rest.pop(0), rest.pop(0))
            pose[known & (labels == name), :2] += d
            offsets += list(d)
        pose[known_headings, 2] += rest
        offsets += list(rest)
        return delays, tx, c, a, pose, fitted, np.array(offsets)

    pose_scale = np.repeat(sigma_pose, [2 * len(known_points), len(known_headings)]) if pose_sigma is not None \
        else np.zeros(0)

    def residual(p):
        delays, tx, c, a, pose, _, offsets = unpack(p)
        model, _ = alo_jacobian(pose[:, :2], pose[:, 2], tx, a, c)
        data = np.einsum("nij,nj->ni", whiten, ((model.reshape(-1, t, 2) + delays) - dt).reshape(len(dt), -1)).ravel()
        priors = [data, offsets / pose_scale]
        if speed_sigma_m_s is not None and fit_speed:
            priors.append(np.array([(c - speed) / speed_sigma_m_s]))
        if transmitter_sigma_m is not None:
            priors.append(((tx - tx0) / prior).ravel())
        return np.concatenate(priors)

    p0 = np.array(start) / scale
    n = dt.size                                        # the measures' residuals; then the prior's
    if not (unknown_xy.any() or unknown_heading.any()) and pose_sigma is None and speed_sigma_m_s is None \
            and cov_s2 is None:
        # Every pose known: the model's residuals and Jacobian in closed form, the robust
        # fit on normal equations summed over blocks of measures (10⁶ measures: a minute
        # and a few vectors of memory, where scipy's dense differenced fit took 13 minutes
        # and 3.5 GB).
        model = _KnownPoses(dt, poses, tx0, scale, speed, spacing, fit_speed, fit_spacing, noise_s,
                            None if transmitter_sigma_m is None else prior)
        _check_rank_gram(model.gram(p0), names, rank_tolerance, len(dt))
        x = model.fit(p0)
        fun = model.residual(x)
        _check_rank_gram(model.gram(x), names, rank_tolerance, len(dt))
        # The uncertainties of the scipy fit below, whose Jacobian at the end is Cauchy's
        # Gauss-Newton one: rows weighted by rho' + 2 rho'' f² (at least scipy's EPS).
        z = (fun / 3.0) ** 2
        weights = np.maximum((1 - z) / (1 + z) ** 2, np.finfo(float).eps)
        gram = lambda rows: model.gram(x, rows, weights)                          # noqa: E731
    else:
        # Observability, where the fit starts and where it ends: the scaled Jacobian's
        # singular values; the parameter leaning most on the weakest direction is named.
        _check_rank(_numeric_jacobian(residual, p0), names, rank_tolerance, len(dt))
        # A robust loss: soft-L1 from the start (near convex: far from the fit every residual
        # is large), then Cauchy from there, whose pull of a residual falls as it grows (a
        # measure a period off, hundreds of noise_s, then moves the fit by a small part of
        # its uncertainty).
        for loss in ("soft_l1", "cauchy"):
            fit = least_squares(residual, p0, loss=loss, f_scale=3.0, x_scale="jac", xtol=1e-12, ftol=1e-12,
                                gtol=1e-12, max_nfev=200)
            p0 = fit.x
        _check_rank(fit.jac, names, rank_tolerance, len(dt))
        x, fun = fit.x, fit.fun
        gram = lambda rows: fit.jac[rows].T @ fit.jac[rows]                       # noqa: E731
    # The residuals in seconds (the whitening undone) and in standard deviations.
    res = np.einsum("nij,nj->ni", np.linalg.inv(whiten), fun[:n].reshape(len(dt), -1)).ravel()
    outliers = np.abs(fun[:n]) > 5                     # beyond 5 noise_s: not used for the uncertainties
    given = np.nonzero(good)[0]
    worst = np.abs(res).reshape(len(dt), -1).max(axis=1)
    scale_text = f"{noise_s * 1e9:g} ns" if cov_s2 is None else "its standard deviations"
    rejected = [(int(given[i]), f"a difference {worst[i] * 1e9:.0f} ns off the fit (more than 5 x {scale_text}: "
                 f"a whole period, or a bad measure)") for i in np.nonzero(outliers.reshape(len(dt), -1).any(axis=1))[0]]
    rejected = [(int(i), "not a finite number") for i in np.nonzero(~good)[0]] + rejected
    rejected.sort()
    at = ~np.isnan(poses[:, 0]) & ~np.isnan(poses[:, 2])
    if at.any():
        believed, _ = alo_jacobian(poses[at, :2], poses[at, 2], tx0, spacing, speed)
        baseline = float(np.sqrt(np.mean((believed.reshape(-1, t, 2) - dt[at]) ** 2)))
    else:
        baseline = float("nan")
    inl = ~outliers
    dof = max(1, inl.sum() - len(names))
    s2 = np.sum(fun[:n][inl] ** 2) / dof               # the observed variance, in the rows' standard deviations
    # Covariance from the whitened Jacobian (d residual / d scaled parameter, in units of
    # each row's standard deviation): the measures' rows scaled to their observed variance.
    information = gram(np.concatenate([inl, np.zeros(len(fun) - n, bool)])) / s2
    if len(fun) > n:                                   # the priors' information
        information += gram(np.concatenate([np.zeros(n, bool), np.ones(len(fun) - n, bool)]))
    cov = np.linalg.pinv(information)
    sigma = np.sqrt(np.diag(cov)) * scale
    delays, tx, c, a, _, fitted, _ = unpack(x)
    bad = int(np.any(outliers.reshape(len(dt), -1), axis=1).sum())
    if bad > len(dt) / 2:
        # Most measures do not fit: the model (spacing, speed, columns, poses) is wrong,
        # not the measures, and the installation fitted to the rest is meaningless.
        beyond = f"5 × noise_s = {5 * noise_s:.3g} s" if cov_s2 is None else "5 of their standard deviations"
        raise CalibrationError(f"{bad} of the {len(dt)} measures are outliers (misfit beyond {beyond}; "
                               f"residual {np.sqrt(np.mean(res ** 2)):.3g} s RMS): the model "
                               f"does not fit them; check --spacing ({spacing:g} m), the speed of sound, the columns' "
                               f"order and the poses")
    # Receivers on the floor (z = 0) hear a transmitter and its mirror image below the
    # floor alike: the fit may end on the mirror, which is the same installation.
    tx = tx * np.where(tx[:, 2:] < 0, [1, 1, -1], 1)
    return Calibration(receiver_delays_s=np.concatenate([[0.0], delays]), transmitters_m=tx, speed_m_s=float(c),
                       spacing_m=float(a), residual_rms_s=float(np.sqrt(np.mean(res[inl] ** 2))), poses=len(dt),
                       uncertainty=dict(zip(names, sigma)), outliers=bad,
                       points_m={str(k): [float(v) for v in xy] for k, xy in fitted.items()}, rejected=rejected,
                       baseline_rms_s=baseline)


class _KnownPoses:
    """:func:`calibrate`'s residuals (in units of ``noise_s``, then the prior's) and
    Jacobian in its scaled parameters (delays, transmitters, then speed and spacing if
    fitted) where every pose is known: the receivers are ``R_k = R_1 + a U_k`` with fixed
    ``R_1`` and unit offsets ``U_k``. Computed a block of measures at a time."""

    BLOCK = 50_000

    def __init__(self, dt, poses, tx0, scale, speed, spacing, fit_speed, fit_spacing, noise_s, prior):
        self.n, self.t = len(dt), len(tx0)
        h = poses[:, 2]
        cos, sin, zero = np.cos(h), np.sin(h), np.zeros(self.n)
        self.r1 = np.stack([poses[:, 0], poses[:, 1], zero], axis=-1)                       # (n, 3)
        self.offsets = np.stack([np.zeros((self.n, 3)), np.stack([cos, sin, zero], axis=-1),
                                 np.stack([-sin, cos, zero], axis=-1)], axis=1)           # (n, 3, 3)
        self.target = dt.reshape(self.n, self.t, 2)
        self.tx0, self.scale, self.speed, self.spacing = tx0, scale, speed, spacing
        self.fit_speed, self.fit_spacing, self.noise_s, self.prior = fit_speed, fit_spacing, noise_s, prior

    def _unpack(self, p):
        q = p * self.scale
        rest = list(q[2 + 3 * self.t:])
        c = rest.pop(0) if self.fit_speed else self.speed
        a = rest.pop(0) if self.fit_spacing else self.spacing
        return q[:2], q[2:2 + 3 * self.t].reshape(self.t, 3), c, a

    def _blocks(self):
        return [slice(i, min(i + self.BLOCK, self.n)) for i in range(0, self.n, self.BLOCK)] or [slice(0, 0)]

    def _block(self, p, rows, jacobian):
        """One block's residuals (measures, T, 2) and, if asked, Jacobian (measures * 2T, k)."""
        delays, tx, c, a = self._unpack(p)
        vec = (self.r1[rows, None, :] + a * self.offsets[rows])[:, None] - tx[None, :, None]   # (m, T, 3, 3)
        dist = np.sqrt(np.einsum("ntkd,ntkd->ntk", vec, vec))
        res = ((dist[..., 1:] - dist[..., :1]) / c + delays - self.target[rows]) / self.noise_s
        if not jacobian:
            return res, None
        unit = vec / dist[..., None]
        k, t = len(self.scale), self.t
        jac = np.zeros(res.shape + (k,))
        jac[:, :, 0, 0] = jac[:, :, 1, 1] = 1.0                                # the delays
        for i in range(t):                                                     # d dist / d T = -unit
            jac[:, i, :, 2 + 3 * i:5 + 3 * i] = (unit[:, i, :1] - unit[:, i, 1:]) / c
        col = 2 + 3 * t
        if self.fit_speed:
            jac[..., col] = -(dist[..., 1:] - dist[..., :1]) / c ** 2
            col += 1
        if self.fit_spacing:
            along = np.einsum("ntkd,nkd->ntk", unit, self.offsets[rows])
            jac[..., col] = (along[..., 1:] - along[..., :1]) / c
        return res, jac.reshape(-1, k) * (self.scale / self.noise_s)

    def _prior(self, p):
        """The prior's residuals and Jacobian rows (none without a prior)."""
        k = len(self.scale)
        if self.prior is None:
            return np.zeros(0), np.zeros((0, k))
        _, tx, _, _ = self._unpack(p)
        rows = np.zeros((3 * self.t, k))
        rows[np.arange(3 * self.t), 2 + np.arange(3 * self.t)] = self.scale[2:2 + 3 * self.t] / self.prior.ravel()
        return ((tx - self.tx0) / self.prior).ravel(), rows

    def residual(self, p):
        data = np.concatenate([self._block(p, rows, False)[0].ravel() for rows in self._blocks()])
        return np.concatenate([data, self._prior(p)[0]])

    def gram(self, p, rows=None, weights=None):
        """``J^T W J`` over the residuals ``rows`` (a mask over :meth:`residual`; all if
        None), ``W`` the diagonal of ``weights`` (ones if None)."""
        k = len(self.scale)
        total = np.zeros((k, k))
        m = 2 * self.t
        spans = [(block.start * m, block.stop * m, self._block(p, block, True)[1]) for block in self._blocks()]
        for start, stop, jac in spans + [(self.n * m, self.n * m + 3 * self.t * (self.prior is not None),
                                          self._prior(p)[1])]:
            if weights is not None:
                jac = jac * np.sqrt(weights[start:stop])[:, None]
            if rows is not None:
                jac = jac[rows[start:stop]]
            total += jac.T @ jac
        return total

    def _robust(self, p, loss, jacobian):
        """The robust cost at ``p`` and, if asked, the IRLS normal equations ``(A, g)``:
        scipy's soft-L1 and Cauchy of ``f_scale`` 3, weights ``rho'(z)``, ``z = (f / 3)²``."""
        k = len(self.scale)
        cost, a, g = 0.0, np.zeros((k, k)), np.zeros(k)
        blocks = (self._block(p, rows, jacobian) for rows in self._blocks())
        for res, jac in [*blocks, self._prior(p)]:
            z = (np.ravel(res) / 3.0) ** 2
            if loss == "soft_l1":
                cost += 9.0 * np.sum(2 * (np.sqrt(1 + z) - 1))
                w = 1 / np.sqrt(1 + z)
            else:
                cost += 9.0 * np.sum(np.log1p(z))
                w = 1 / (1 + z)
            if jacobian:
                a += (jac * w[:, None]).T @ jac
                g += jac.T @ (w * np.ravel(res))
        return cost, a, g

    def fit(self, p, iterations=200):
        """Levenberg-Marquardt on the IRLS normal equations, soft-L1 then Cauchy (as
        :func:`calibrate`'s scipy fit: the same minimum of the same robust cost), each step
        within a trust radius in the scaled parameters (metres, µs): a start far off (the
        transmitters near the floor) must not throw a transmitter to infinity, where the
        waves are plane and nothing pulls it back."""
        for loss in ("soft_l1", "cauchy"):
            lam, radius = 1e-3, 1.0
            cost, a, g = self._robust(p, loss, True)
            for _ in range(iterations):
                d = np.maximum(np.diag(a), 1e-30)
                step = -np.linalg.solve(a + lam * np.diag(d), g)
                size = np.max(np.abs(step))
                if size > radius:
                    step, size = step * (radius / size), radius
                trial = p + step
                trial_cost = self._robust(trial, loss, False)[0]
                if trial_cost <= cost:
                    small = lam <= 1e-2 and (size <= 1e-12 * (1 + np.max(np.abs(p)))
                                             or cost - trial_cost <= 1e-12 * cost)
                    p, lam, radius = trial, max(lam * 0.3, 1e-12), max(radius, 2 * size)
                    cost, a, g = self._robust(p, loss, True)
                    if small:
                        break
                else:
                    lam, radius = lam * 10, max(size / 2, 1e-15)
                    if lam > 1e12:          # no step lowers the cost: at its minimum, to rounding
                        break
        return p


def _check_rank_gram(gram, names, tolerance, poses):
    """:func:`_check_rank` from ``J^T J``: the singular values of the column-normalized
    Jacobian are the square roots of the normalized Gram matrix's eigenvalues."""
    norms = np.sqrt(np.diag(gram))
    if np.any(norms == 0):
        raise CalibrationError(f"{names[int(np.argmin(norms))]} does not affect the measures of these "
                               f"{poses} poses: it cannot be fitted")
    values, vectors = np.linalg.eigh(gram / np.outer(norms, norms))
    s = np.sqrt(np.maximum(values, 0))
    if s[0] < tolerance * s[-1]:
        weakest = names[int(np.argmax(np.abs(vectors[:, 0])))]
        raise CalibrationError(f"these {poses} poses cannot tell {weakest} apart from the other parameters "
                               f"(singular values {s[0]:.2g} of {s[-1]:.2g}): add poses at other headings and "
                               f"positions")


def _best_heading(dt, xy, transmitters, spacing, speed):
    """The heading (of 360, one a degree) whose model best fits one measure ``dt`` (T, 2) at
    ``xy``: a start where the exact solver finds none (a measure a period off)."""
    headings = np.radians(np.arange(360.0))
    model, _ = alo_jacobian(np.tile(xy, (len(headings), 1)), headings, transmitters, spacing, speed)
    misfit = np.sum((model.reshape(len(headings), -1) - dt.ravel()) ** 2, axis=1)
    return float(headings[int(np.argmin(misfit))])


def _numeric_jacobian(fun, p, step=1e-7):
    f0 = fun(p)
    jac = np.empty((len(f0), len(p)))
    for i in range(len(p)):
        q = p.copy()
        q[i] += step
        jac[:, i] = (fun(q) - f0) / step
    return jac


def _check_rank(jac, names, tolerance, poses):
    norms = np.linalg.norm(jac, axis=0)
    if np.any(norms == 0):
        raise CalibrationError(f"{names[int(np.argmin(norms))]} does not affect the measures of these "
                               f"{poses} poses: it cannot be fitted")
    _, s, vt = np.linalg.svd(jac / norms, full_matrices=False)
    if s[-1] < tolerance * s[0]:
        weakest = names[int(np.argmax(np.abs(vt[-1])))]
        raise CalibrationError(f"these {poses} poses cannot tell {weakest} apart from the other parameters "
                               f"(singular values {s[-1]:.2g} of {s[0]:.2g}): add poses at other headings and "
                               f"positions")
