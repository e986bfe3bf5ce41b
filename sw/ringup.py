"""Arrivals from a fit of the transducer's ring-up to every edge of a record (issue 14).

The comparator after the diode is high while the received signal exceeds its threshold
``theta``. For one receiver, with ``u = t - t0`` (``t0`` the arrival of the direct path),
a burst of ``B`` seconds through the transducer pair, a resonator of time constant ``tau``
(:mod:`sim.physics` models the same), gives

    s(u) / theta = a [E(u) sin(w u) + rho E(u - d) sin(w (u - d))]

with ``E(u) = 1 - exp(-u / tau)`` while the burst lasts, ``(1 - exp(-B / tau)) exp(-(u -
B) / tau)`` after, 0 before. The second term is one reflection that arrives ``d`` after the
direct path with ``rho`` times its amplitude: a transmitter mounted at the ceiling is heard
a second time ``2 h cos(theta) / c`` later (the demo's, 1 cm below it: about 2 periods).
It moves the crests of the later pulses by tens of nanoseconds, and differently for a
receiver that starts a period later (a weaker one), so that the walk-free centres
(:mod:`sw.walkfree`) keep a bias that depends on the gains: measured on the demo's
calibration run without noise, -30 ns on the weaker receiver's difference with a 40 ns
spread over the poses, against -2 and 17 ns for this fit. The reflection is taken as
common to the receivers of a record: they are centimetres apart, so its delay differs
between them by a fraction of a microsecond (0.25 µs, 0.06 rad of the reflection's phase,
for the demo's ceiling), which the fit does not resolve.

Each edge time ``t_i`` gives the residual ``a s(t_i - t0) / theta - 1``, in threshold units:
for small noise it is minus the noise at that crossing, so that least squares on these
residuals is the maximum-likelihood fit for white noise of ``noise`` threshold units,
whatever the slope at the edge. A crest before a channel's first pulse that the model puts
above the threshold costs its excess (the comparator would have seen it). Each receiver's
time constant has a log-normal prior (``tau_spread``) around the nominal one: real parts
differ by some 10 %.
"""

from dataclasses import dataclass

import numpy as np

from .tracking import CARRIER_PERIOD
from .walkfree import walkfree_arrival


__all__ = ["RingUpFit", "fit_ringup", "TAU_S", "PERIOD_SHIFTS"]

#: The nominal ring-up time constant of the 400ST/SR pair: Q 12 at 40 kHz, ``Q / (pi f0)``.
TAU_S = 12 / (np.pi * 40e3)
#: A channel's first pulse may come this many carrier periods after its arrival at most.
MAX_LATE = 3
#: :attr:`RingUpFit.period_chi2` moves each arrival by up to this many periods either way.
#: Under noise a weak channel's fit is found that far off: the demo at ``--noise 0.03
#: --gains 0.5 1.0 1.5`` has differences off by ±2 periods in a third of its measures, most
#: of them the weak receiver's; 3 gave the same fixes there with 18 refits a record instead of 12.
PERIOD_SHIFTS = 2
#: Starting delays of the reflection, in periods: its phase makes the cost periodic in ``d``.
_ECHO_STARTS = np.arange(0.5, 8.01, 0.5)
#: Steps from each start, and how many of the best are then fitted to the end.
_STEPS, _FINISHED = 5, 2


@dataclass(frozen=True)
class RingUpFit:
    """The fitted model of one record.

    Members
    -------
    arrivals_s : ndarray, shape (channels,), seconds
        Each channel's direct-path arrival ``t0``, with the reference of the edges; NaN for
        a channel without pulses.
    amplitudes : ndarray, shape (channels,)
        ``a``, threshold units.
    taus_s : ndarray, shape (channels,), seconds
    late_periods : ndarray of int, shape (channels,)
        Whole carrier periods between the arrival and the first pulse seen.
    echo_gain, echo_delay_s : float
        ``rho`` and ``d`` (``rho`` 0: no reflection found).
    rms : float
        Residual RMS of the edges, threshold units.
    arrivals_cov_s2 : ndarray, shape (channels, channels), s²
        The arrivals' covariance for the noise given, from the Jacobian at the fit (the
        Cramér–Rao bound of the model, evaluated there); NaN rows for missing channels.
        A difference's variance is ``C[k, k] + C[0, 0] - 2 C[k, 0]``.
    band_cov_s2 : ndarray, shape (channels, channels), s²
        The same arrivals' covariance where the noise is band-limited by each receiver's
        resonance (white noise through it, as :mod:`sim.physics`'s cascade channel has it):
        the noise at two edges of a channel ``Δ`` apart is correlated by ``exp(-|Δ| / tau)
        cos(2 pi Δ / period)`` (``tau`` the channel's fitted time constant; the resonator's
        own correction, ``1 / (2 pi tau / period)``, 4 % at Q 12, left out), independent
        between channels. The fit is still least squares on the edges as if white: this is
        that estimate's covariance (``A J^T S J A``, ``A = (J^T J)^-1``, ``S`` the
        correlation). The crossings of one channel are microseconds apart and the noise's
        correlation time is ``tau`` (95 µs at Q 12, four periods), so their errors move
        together and the white bound understates the scatter: on the demo's calibration
        runs (seed 1; ``--noise 0.03`` and with ``--gains 0.5 1.0 1.5``, seed 3) the
        differences scattered 2.0-3.0 times :attr:`arrivals_cov_s2`'s RMS and 0.8-1.2 times
        this one's.
    period_chi2 : ndarray, shape (channels, 2 PERIOD_SHIFTS + 1), or None
        With ``period_costs``: how much worse (chi-square, ``2 Δcost`` in noise units) the
        record fits with each channel's arrival moved by whole carrier periods (columns
        ``-PERIOD_SHIFTS .. PERIOD_SHIFTS``, earlier to later; the others refitted), 0 for
        the fit itself, never negative; NaN for missing channels. The ring-up's own
        likelihood of a missed (or an invented) period, for a tracker to weigh against the
        geometry.
    """
    arrivals_s: np.ndarray
    amplitudes: np.ndarray
    taus_s: np.ndarray
    late_periods: np.ndarray
    echo_gain: float
    echo_delay_s: float
    rms: float
    arrivals_cov_s2: np.ndarray = None
    period_chi2: np.ndarray = None
    band_cov_s2: np.ndarray = None


def _envelope(u, tau, burst_s):
    """``E(u)`` and its derivatives by ``u`` and by ``log tau``."""
    v = np.clip(u, 0, burst_s)                   # time into the burst
    w = np.clip(u - burst_s, 0, None)            # time after it
    decay = np.exp(-w / tau)
    grow = np.exp(-v / tau)
    env = -np.expm1(-v / tau) * decay
    d_u = np.where(u > burst_s, -env / tau, np.where(u > 0, grow / tau, 0.0))
    d_log_tau = -(v / tau) * grow * decay + env * (w / tau)
    return env, d_u, d_log_tau


class _Model:
    """The residuals of the channels with pulses and their Jacobian, vectorized over all
    the edges. Parameters: ``t0, log a, log tau`` per channel, then ``rho, d`` (with the
    reflection) in one vector."""

    def __init__(self, edges, burst_s, period, tau_s, tau_spread, noise):
        self.n = len(edges)
        self.t = np.concatenate([e.ravel() for e in edges])
        self.ch = np.concatenate([np.full(e.size, k) for k, e in enumerate(edges)])
        self.first = np.array([e[0, 0] for e in edges])
        self.w = 2 * np.pi / period
        self.period, self.burst_s, self.noise = period, burst_s, noise
        self.log_tau, self.tau_spread = np.log(tau_s), tau_spread
        # Crest times after the arrival, one row a channel.
        self.crests = np.tile((np.arange(MAX_LATE + 1) + 0.25) * period, (self.n, 1))

    def _signal(self, u, tau, rho, d):
        """``s / theta / a`` and its derivatives by ``u``, ``log tau``, ``rho`` and ``d``."""
        e, e_u, e_l = _envelope(u, tau, self.burst_s)
        r, r_u, r_l = _envelope(u - d, tau, self.burst_s)
        sin, cos = np.sin(self.w * u), np.cos(self.w * u)
        sin_d, cos_d = np.sin(self.w * (u - d)), np.cos(self.w * (u - d))
        echo = r * sin_d
        echo_u = r_u * sin_d + r * self.w * cos_d
        return (e * sin + rho * echo, e_u * sin + e * self.w * cos + rho * echo_u,
                e_l * sin + rho * r_l * sin_d, echo, -rho * echo_u)

    def evaluate(self, x, echo):
        """Residuals and Jacobian at ``x``."""
        n, ch = self.n, self.ch
        t0, log_a, log_tau = x[0:3 * n:3], x[1:3 * n:3], x[2:3 * n:3]
        rho, d = (x[-2], x[-1]) if echo else (0.0, 0.0)
        a, tau = np.exp(log_a), np.exp(log_tau)
        cols = 3 * n + (2 if echo else 0)
        # Each edge: a s - 1, in noise units.
        s, s_u, s_l, s_rho, s_d = self._signal(self.t - t0[ch], tau[ch], rho, d)
        rows = np.arange(len(self.t))
        edges = (a[ch] * s - 1) / self.noise
        j_edges = np.zeros((len(self.t), cols))
        j_edges[rows, 3 * ch] = -a[ch] * s_u / self.noise
        j_edges[rows, 3 * ch + 1] = a[ch] * s / self.noise
        j_edges[rows, 3 * ch + 2] = a[ch] * s_l / self.noise
        if echo:
            j_edges[:, -2] = a[ch] * s_rho / self.noise
            j_edges[:, -1] = a[ch] * s_d / self.noise
        # Crests before each channel's first pulse (its crest is within half a period after
        # the first rise): the model must keep them below the threshold.
        c, _, c_l, c_rho, c_d = self._signal(self.crests, tau[:, None], rho, d)
        active = (t0[:, None] + self.crests < self.first[:, None] - self.period / 2) & (a[:, None] * c > 1)
        excess = np.where(active, a[:, None] * c - 1, 0.0).ravel() / self.noise
        j_excess = np.zeros((n, self.crests.shape[1], cols))
        k = np.arange(n)
        j_excess[k, :, 3 * k + 1] = a[:, None] * c
        j_excess[k, :, 3 * k + 2] = a[:, None] * c_l
        if echo:
            j_excess[:, :, -2] = a[:, None] * c_rho
            j_excess[:, :, -1] = a[:, None] * c_d
        j_excess = (j_excess * active[:, :, None]).reshape(-1, cols) / self.noise
        # The time constants' prior.
        prior = (log_tau - self.log_tau) / self.tau_spread
        j_prior = np.zeros((n, cols))
        j_prior[k, 3 * k + 2] = 1 / self.tau_spread
        return np.concatenate([edges, excess, prior]), np.vstack([j_edges, j_excess, j_prior])

    def correlation(self, taus):
        """The edges' noise correlation (:attr:`RingUpFit.band_cov_s2`), one block a
        channel, for each channel's time constant ``taus``."""
        lag = self.t[:, None] - self.t[None, :]
        tau = np.asarray(taus, dtype=float)[self.ch][:, None]
        return np.where(self.ch[:, None] == self.ch[None, :], np.exp(-np.abs(lag) / tau) * np.cos(self.w * lag), 0.0)

    def fit(self, x0, echo, max_nfev=None):
        """Least squares from ``x0`` (``max_nfev``: at most that many steps)."""
        from scipy.optimize import least_squares      # here: 0.5 s that option checks need not pay
        n = self.n
        lo = np.tile([-np.inf, -5, self.log_tau - 1], n)
        hi = np.tile([np.inf, 10, self.log_tau + 1], n)
        scale = np.tile([1e-6, 0.1, 0.1], n)
        if echo:
            lo, hi, scale = np.r_[lo, 0, 0.2 * self.period], np.r_[hi, 0.95, 8.5 * self.period], np.r_[scale, 0.1, 1e-6]
        margin = np.where(np.isfinite(hi - lo), 1e-9 * (hi - lo), 0)
        x0 = np.clip(x0, lo + margin, hi - margin)
        last = {}

        def both(x):
            if last.get("x") is None or not np.array_equal(last["x"], x):
                last["x"], last["value"] = x.copy(), self.evaluate(x, echo)
            return last["value"]
        return least_squares(lambda x: both(x)[0], x0, jac=lambda x: both(x)[1], x_scale=scale, bounds=(lo, hi),
                             max_nfev=max_nfev)


def _best_of(model, starts, echo):
    """The best fit from ``starts``: a few steps from each, then to the end from the best."""
    tries = sorted((model.fit(np.asarray(x0), echo, max_nfev=_STEPS) for x0 in starts), key=lambda f: f.cost)
    return min((model.fit(t.x, echo) for t in tries[:_FINISHED]), key=lambda f: f.cost)


def _pairs(edges, k):
    e = np.asarray(edges, dtype=float)
    if e.size == 0:
        return None
    e = e.reshape(-1, 2) if e.ndim == 1 else e
    if e.ndim != 2 or e.shape[1] != 2 or not np.all(np.isfinite(e)) or np.any(e[:, 1] <= e[:, 0]):
        raise ValueError(f"channel {k}'s edges must be (rise, fall) pairs of finite times, the fall after "
                         f"the rise, not {edges!r}")
    return e


def fit_ringup(edges, *, burst_s=np.inf, period=CARRIER_PERIOD, tau_s=TAU_S, tau_spread=0.3, noise=0.1,
               echo=True, period_costs=False):
    """Fit the ring-up model (module docstring) to every edge of one record.

    Parameters
    ----------
    edges : sequence of array_like, shape (n_k, 2), seconds
        Per channel, ``(rise, fall)`` of its first pulses, with one reference for all (as
        :attr:`soc.cpu.Record.pulse_edges_s`); empty for a missing channel.
    burst_s : float, seconds
        The burst's length (the transmitter's pulses times the period; infinite: longer
        than the pulses timed).
    period : float, seconds
    tau_s : float, seconds
        Nominal ring-up time constant.
    tau_spread : float
        Relative spread of the receivers' time constants (the prior's log-normal width).
    noise : float
        RMS noise at the comparator input, threshold units.
    echo : bool
        Fit one reflection common to the channels (``False``: the direct path alone).
    period_costs : bool
        Also refit with each channel's arrival up to :data:`PERIOD_SHIFTS` periods earlier
        and later (:attr:`RingUpFit.period_chi2`).

    Returns
    -------
    RingUpFit

    Raises
    ------
    ValueError
        Edges that are not pairs of finite times with the fall after the rise, or
        non-positive parameters.
    """
    for name, value in (("burst length", burst_s), ("period", period), ("time constant", tau_s),
                        ("time-constant spread", tau_spread), ("noise", noise)):
        if not isinstance(value, (int, float, np.floating)) or not value > 0:
            raise ValueError(f"{name} must be a positive number, not {value!r}")
    pairs = [_pairs(e, k) for k, e in enumerate(edges)]
    have = [k for k, e in enumerate(pairs) if e is not None]
    nan = np.full(len(pairs), np.nan)
    if not have:
        return RingUpFit(nan, nan.copy(), nan.copy(), np.zeros(len(pairs), int), 0.0, 0.0, float("nan"),
                         np.full((len(pairs), len(pairs)), np.nan), band_cov_s2=np.full((len(pairs), len(pairs)), np.nan))
    used = [pairs[k] for k in have]
    # Each channel alone, without the reflection, from its walk-free centre (a quarter
    # period after the arrival) less each count of periods it may have missed.
    starts = []
    for e in used:
        high = min(e[0, 1] - e[0, 0], 0.45 * period)
        centre = walkfree_arrival(e, period)
        tries = []
        for m in range(MAX_LATE + 1):
            envelope = _envelope((m + 0.25) * period, tau_s, burst_s)[0]
            a = 1 / max(envelope * np.cos(np.pi * high / period), 1e-3)
            tries.append([centre - (m + 0.25) * period, np.log(a), np.log(tau_s)])
        starts.append(_best_of(_Model([e], burst_s, period, tau_s, tau_spread, noise), tries, echo=False).x)
    model = _Model(used, burst_s, period, tau_s, tau_spread, noise)
    best = direct = model.fit(np.concatenate(starts), echo=False)
    rho = d = 0.0
    if echo:
        fit = _best_of(model, [np.r_[direct.x, 0.3, d0] for d0 in _ECHO_STARTS * period], echo=True)
        if fit.cost < best.cost:
            best, rho, d = fit, float(fit.x[-2]), float(fit.x[-1])
    x = best.x
    arrivals, amplitudes, taus = nan.copy(), nan.copy(), nan.copy()
    arrivals[have] = x[0:3 * len(have):3]
    amplitudes[have] = np.exp(x[1:3 * len(have):3])
    taus[have] = np.exp(x[2:3 * len(have):3])
    late_periods = np.zeros(len(pairs), int)
    first = np.array([e[0, 0] for e in used])
    late_periods[have] = np.floor((first - arrivals[have]) / period).astype(int)
    residuals, jacobian = model.evaluate(x, echo=len(x) > 3 * len(have))
    rms = float(np.sqrt(np.mean(residuals[:model.t.size] ** 2)) * noise)
    # Residuals in noise units: the inverse of J^T J is the parameters' covariance.
    cov = np.full((len(pairs), len(pairs)), np.nan)
    inverse = np.linalg.pinv(jacobian.T @ jacobian)
    cov[np.ix_(have, have)] = inverse[0:3 * len(have):3, 0:3 * len(have):3]
    # The same with the edges' noise band-limited (the other rows, the crests' excess and
    # the time constants' prior, independent as before).
    edges, rest = jacobian[:model.t.size], jacobian[model.t.size:]
    sandwich = inverse @ (edges.T @ model.correlation(taus[have]) @ edges + rest.T @ rest) @ inverse
    band = np.full_like(cov, np.nan)
    band[np.ix_(have, have)] = sandwich[0:3 * len(have):3, 0:3 * len(have):3]
    chi2 = None
    if period_costs:
        chi2 = np.full((len(pairs), 2 * PERIOD_SHIFTS + 1), np.nan)
        with_echo = len(x) > 3 * len(have)
        for j, k in enumerate(have):
            chi2[k, PERIOD_SHIFTS] = 0.0
            for shift in (*range(-PERIOD_SHIFTS, 0), *range(1, PERIOD_SHIFTS + 1)):
                x0 = x.copy()
                x0[3 * j] += shift * period
                # The envelope is a period further on (or back) at the first pulse: the
                # amplitude that keeps that pulse at the threshold is the start.
                u = (first[j] - x0[3 * j]) + 0.25 * period
                env = _envelope(np.array([u]), taus[k], burst_s)[0][0]
                x0[3 * j + 1] = np.log(1 / max(env, 1e-3)) if env > 0 else x0[3 * j + 1]
                trial = model.fit(x0, with_echo, max_nfev=30)
                chi2[k, PERIOD_SHIFTS + shift] = max(0.0, 2 * (trial.cost - best.cost))
    return RingUpFit(arrivals, amplitudes, taus, late_periods, rho, d, rms, cov, chi2, band)


