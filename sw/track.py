"""From the peripheral's records to fixes, with nothing but what a robot has: the records
in the order they came, and the installation it believes (:class:`sw.installation.Installation`,
optionally corrected by a :class:`sw.calibration.Calibration`).

The path, one function per step:

1. :func:`burst_slots`: which transmitter fired each record's burst. The beacons fire in
   turn every ``schedule_s``; the schedule's phase on the receiver's clock comes from the
   installation's ``first_burst_s`` if it is known there, else from the whole records' own
   times, and which slot is Tx1's from the burst lengths (a longer burst rings for more
   pulses); a record off the schedule (noise, an echo) is left out.
2. :func:`measures`: a measure is one burst of each transmitter, in the same round; its
   arrival differences (``later minus reference``, shape (T, 2)) are the first rising
   edges' (``paper``, ``exact``) or the walk-free arrivals of :func:`sw.ringup.fit_ringup`
   (``walkfree``).
3. :func:`track`: the fixes. Whole carrier periods are chosen from the data
   (:class:`PeriodTracker`) with the tracker's own previous fix as the only prior; a
   measure no choice explains is reported as such, never dropped. With no track yet, the
   first fix is acquired from consecutive measures together (:meth:`PeriodTracker.acquire`,
   up to :data:`ACQUIRE_MEASURES`): it is known a measure or more later, and they all get
   their fixes then; a jump away from the track is taken once the next measure confirms it.

Every fix carries a status: ``"acquired"`` (a first fix, no prior), ``"tracked"``, and,
without a position, ``"incomplete"`` (a burst missing or flagged), ``"unresolved"`` (no
whole-period choice fits, or two fit alike far apart) or ``"no-solution"``.
"""

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .alo import closed_form, wrap_angle
from .alo_exact import exact, residual_m
from .calibration import apply_delays
from .installation import Installation
from .ringup import fit_ringup
from .tracking import CARRIER_PERIOD, _slip_patterns


__all__ = ["ESTIMATORS", "STATUSES", "TRACKERS", "TrackError", "Fix", "PeriodTracker", "Measure", "burst_slots",
           "measures", "track"]

ESTIMATORS = ("paper", "exact", "walkfree")
STATUSES = ("acquired", "tracked", "incomplete", "unresolved", "no-solution")
#: (A caller without the calibration an estimator needs marks its measures ``"uncalibrated"``.)
CARRIER_HZ = 1 / CARRIER_PERIOD


class TrackError(ValueError):
    """Records that cannot be tracked at all (not records, not in time order, options)."""


@dataclass(frozen=True)
class Fix:
    """One measure's result. Lengths in metres, angles in radians, times in seconds.

    ``x_m``, ``y_m``, ``heading_rad`` are NaN unless ``status`` is ``acquired`` or
    ``tracked``; ``periods`` (shape (T, 2)) are the whole carrier periods added to the
    measured differences ``dt_s`` (as measured, before any calibration); ``misfit_m`` the
    fixed differences' RMS misfit to the fix, metres of path; ``seqs`` the records' sequence
    numbers, one per transmitter (None where missing)."""
    measure: int
    time_s: float
    status: str
    x_m: float = math.nan
    y_m: float = math.nan
    heading_rad: float = math.nan
    misfit_m: float = math.nan
    periods: tuple = ()
    dt_s: tuple = ()
    seqs: tuple = ()

    @property
    def fixed(self):
        return self.status in ("acquired", "tracked")

    def as_dict(self):
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)
        return {"measure": self.measure, "time_s": num(self.time_s), "status": self.status,
                "x_m": num(self.x_m), "y_m": num(self.y_m),
                "heading_deg": num(math.degrees(self.heading_rad) % 360) if math.isfinite(self.heading_rad) else None,
                "misfit_m": num(self.misfit_m), "periods": [list(map(int, p)) for p in self.periods],
                "dt_s": [[num(v) for v in row] for row in self.dt_s], "seqs": list(self.seqs)}


def _field(record, name):
    if isinstance(record, dict):
        if name not in record:
            raise TrackError(f"a record needs {name!r}; record {record.get('seq', '?')} has "
                             f"{', '.join(sorted(record))}")
        return record[name]
    return getattr(record, name)


def _record(record):
    """The fields the tracker reads, from a :class:`soc.cpu.Record` or its ``as_dict()``
    (what ``build.py capture`` prints and the demo's ``records.json`` holds)."""
    t = _field(record, "t_first_s")
    arrivals = _field(record, "arrivals_s")
    if isinstance(arrivals, np.ndarray):
        arrivals = [None if not np.isfinite(a) else float(a) for a in arrivals]
    flags = tuple(_field(record, "flags"))
    edges = _field(record, "pulse_edges_s")
    pulses = tuple(_field(record, "pulses"))
    seq = _field(record, "seq")
    if not isinstance(t, (int, float)) or not math.isfinite(t):
        raise TrackError(f"record {seq}'s t_first_s must be a finite number of seconds, not {t!r}")
    arrivals = [None if a is None else float(a) for a in arrivals]
    complete = all(a is not None and math.isfinite(a) for a in arrivals) and not set(flags) - {"overflow"}
    clk = record.get("clk_freq") if isinstance(record, dict) else getattr(record, "clk_freq", None)
    return {"seq": seq, "t": float(t), "arrivals": arrivals, "edges": edges, "pulses": pulses,
            "complete": complete, "clk_freq": clk}


def burst_slots(times_s, pulses, installation, complete=None):
    """Each record's burst slot and transmitter.

    Parameters
    ----------
    times_s : array_like, shape (n,), seconds
        The records' first arrivals, in order.
    pulses : array_like, shape (n,)
        Each record's mean pulse count over its channels (NaN: none).
    installation : Installation
    complete : array_like of bool, shape (n,), or None
        Which records are whole measures (they set the schedule's phase; default all).

    Returns
    -------
    slots : ndarray of int, shape (n,)
        Rounds of the schedule: ``slot // T`` is the measure, ``slot % T`` the transmitter;
        -1 for a record off the schedule (heard more than a quarter slot from where the
        others put the bursts: noise, an echo after the guard).

    Raises
    ------
    TrackError
        Records out of time order, or a schedule whose phase cannot be told (equal burst
        lengths and no ``first_burst_s``).
    """
    t = np.asarray(times_s, dtype=float)
    if len(t) == 0:
        return np.zeros(0, int)
    if np.any(np.diff(t) < 0):
        k = int(np.argmax(np.diff(t) < 0))
        raise TrackError(f"records must be in time order: record {k + 1} at {t[k + 1]:.6f} s follows one at "
                         f"{t[k]:.6f} s")
    period = installation.schedule_s
    n_tx = len(installation.transmitters_m)
    whole = np.ones(len(t), bool) if complete is None else np.asarray(complete, bool)
    if installation.first_burst_s is not None:
        phase = installation.first_burst_s
    else:
        # The schedule's phase on the receiver's clock: the circular mean of the whole
        # records' times (flights differ by a few ms between the transmitters).
        ref = t[whole] if whole.any() else t
        phase = period * np.angle(np.mean(np.exp(2j * np.pi * (ref - ref[0]) / period))) / (2 * np.pi) + ref[0]
    raw = np.round((t - phase) / period).astype(int)
    off = np.abs(t - phase - raw * period) > period / 4
    first = raw[~off].min() if (~off).any() else 0
    if installation.first_burst_s is not None:
        raw -= n_tx * (first // n_tx)            # slot 0 is Tx1's: keep the parity
    else:
        raw -= first
        lengths = np.asarray(installation.burst_pulses, dtype=float)
        if n_tx > 1 and np.all(lengths == lengths[0]):
            raise TrackError("the transmitters' bursts are equally long: the installation's first_burst_s must say "
                             "which slot is whose")
        counts = np.asarray(pulses, dtype=float)
        use = ~off & whole & np.isfinite(counts)
        best, score = 0, -np.inf
        for shift in range(n_tx):
            tx = (raw[use] + shift) % n_tx
            s = float(np.sum((counts[use] - counts[use].mean()) * (lengths[tx] - lengths.mean()))) if use.any() else 0
            if s > score:
                best, score = shift, s
        raw += best
    return np.where(off, -1, raw)


@dataclass
class _Measure:
    index: int
    time_s: float
    records: list = field(default_factory=list)     # one per transmitter, or None


def _unwrap(recs):
    """``t_first_s`` is the peripheral's 32-bit timestamp: it wraps every ``2**32`` cycles
    (86 s at 50 MHz). A record earlier than the one before it is taken as one wrap later,
    given the clock (``clk_freq``, as the records say it)."""
    wraps = 0.0
    for before, r in zip(recs, recs[1:]):
        if r["t"] + wraps < before["t"]:
            if not r["clk_freq"]:
                raise TrackError(f"record {r['seq']} at {r['t']:.6f} s comes before the one before it "
                                 f"({before['t']:.6f} s), and without its clk_freq the timestamp's wrap is unknown")
            wraps += 2 ** 32 / r["clk_freq"]
        r["t"] += wraps
    return recs


def _rounds(records, installation):
    recs = _unwrap([_record(r) for r in records])
    pulses = [np.mean(r["pulses"]) if r["pulses"] else np.nan for r in recs]
    slots = burst_slots([r["t"] for r in recs], pulses, installation, [r["complete"] for r in recs])
    n_tx = len(installation.transmitters_m)
    rounds = {}
    for r, slot in zip(recs, slots):
        if slot < 0:
            continue
        m, t = divmod(int(slot), n_tx)
        measure = rounds.setdefault(m, _Measure(m, r["t"], [None] * n_tx))
        # Two records in one slot (a noise train before the burst): the whole one counts.
        if measure.records[t] is None or (r["complete"] and not measure.records[t]["complete"]):
            measure.records[t] = r
        measure.time_s = min(measure.time_s, r["t"])
    return [rounds[m] for m in sorted(rounds)]


class Measure(NamedTuple):
    """One measure's arrival differences (:func:`measures`)."""
    index: int
    time_s: float
    dt_s: np.ndarray            # (T, 2) seconds, or None: a burst missing or flagged
    seqs: tuple
    period_chi2: np.ndarray     # (T, channels, 2 PERIOD_SHIFTS + 1), or None (first edges: no ring-up fit)
    cov_s2: np.ndarray          # (2T, 2T) s², the differences' covariance, or None (first edges)
    scatter: float = math.nan   # the edges' RMS residual to their ring-up fits over the noise believed
    band_cov_s2: np.ndarray = None  # (2T, 2T) s², the same for noise band-limited by the receivers, or None


#: The differences ``[a2 - a1, a3 - a1]`` of one record's three arrivals.
_DIFFERENCES = np.array([[-1.0, 1.0, 0.0], [-1.0, 0.0, 1.0]])


def measures(records, installation, estimator="walkfree", *, noise=0.1):
    """Arrival differences of each measure by ``estimator``: a list of :class:`Measure`.

    For ``walkfree``, each record's ring-up fit gives its arrivals' covariance (the model's
    Cramér–Rao bound, :attr:`sw.ringup.RingUpFit.arrivals_cov_s2`), scaled up where the edges
    scatter more than the noise believed; the records of a measure are independent, so
    the differences' covariance is block-diagonal, one 2 × 2 block per transmitter.
    ``band_cov_s2`` is the same from :attr:`sw.ringup.RingUpFit.band_cov_s2` (the receivers'
    noise band-limited by their resonance: the scatter the differences have).
    """
    if estimator not in ESTIMATORS:
        raise TrackError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {estimator!r}")
    out = []
    for m in _rounds(records, installation):
        seqs = tuple(None if r is None else r["seq"] for r in m.records)
        if any(r is None or not r["complete"] for r in m.records):
            out.append(Measure(m.index, m.time_s, None, seqs, None, None))
            continue
        dt, chi2, blocks, band, rms = [], [], [], [], []
        for t, r in enumerate(m.records):
            if estimator == "walkfree":
                fit = fit_ringup(r["edges"], burst_s=installation.burst_pulses[t] / CARRIER_HZ, noise=noise,
                                 period_costs=True)
                a = fit.arrivals_s
                # Where the edges scatter more than the noise believed, their chi-square is
                # worth that much less (and their covariance that much more).
                excess = max(1.0, (fit.rms / noise) ** 2)
                rms.append(fit.rms)
                chi2.append(fit.period_chi2 / excess)
                blocks.append(excess * _DIFFERENCES @ fit.arrivals_cov_s2 @ _DIFFERENCES.T)
                band.append(excess * _DIFFERENCES @ fit.band_cov_s2 @ _DIFFERENCES.T)
            else:
                a = np.array(r["arrivals"], dtype=float)
            dt.append([a[1] - a[0], a[2] - a[0]])
        cov, band_cov = _block_diagonal(blocks), _block_diagonal(band)
        out.append(Measure(m.index, m.time_s, np.array(dt), seqs, np.array(chi2) if chi2 else None, cov,
                           float(np.sqrt(np.mean(np.square(rms)))) / noise if rms else math.nan, band_cov))
    return out


def _block_diagonal(blocks):
    """One 2 × 2 block a transmitter (None: no blocks)."""
    if not blocks:
        return None
    cov = np.zeros((2 * len(blocks),) * 2)
    for t, block in enumerate(blocks):
        cov[2 * t:2 * t + 2, 2 * t:2 * t + 2] = block
    return cov


def _pattern_chi2(chi2, offsets):
    """The ring-up's chi-square of each whole-period pattern (shape (M, T, 2) in periods,
    as :func:`sw.tracking._slip_patterns`): a difference ``dt_k`` moved by ``o_k`` periods
    is receiver k's arrival moved by ``s_k`` and receiver 1's by ``s_1`` with ``o_k = s_k -
    s_1``; of the shifts the ring-up fit scored (``-P .. P``) giving it, the likeliest."""
    m, n_tx, _ = offsets.shape
    total = np.zeros(m)
    p = chi2.shape[-1] // 2
    for t in range(n_tx):
        c = np.nan_to_num(chi2[t], nan=0.0)           # (channels, 2 P + 1)
        best = np.full(m, np.inf)
        for s1 in range(-p, p + 1):
            s2 = offsets[:, t, 0] + s1
            s3 = offsets[:, t, 1] + s1
            valid = (np.abs(s2) <= p) & (np.abs(s3) <= p)
            cost = c[0, s1 + p] + np.where(valid, c[1, np.clip(s2, -p, p) + p] + c[2, np.clip(s3, -p, p) + p], np.inf)
            best = np.minimum(best, cost)
        total += best
    return total


@dataclass
class PeriodTracker:
    """Whole carrier periods of a measure's differences, chosen from the data.

    Each choice (every receiver up to ``max_periods`` early or late against the others) is
    scored as a chi-square: the four differences' misfit to the three unknowns
    (``(misfit / fit_sigma_m)**2``, the weight scaled by the edges' scatter in a noisier room:
    :meth:`fit_chi2`), the ring-up fit's own likelihood of the periods it
    moves (:attr:`sw.ringup.RingUpFit.period_chi2`; the first edges have none: then
    ``slip_chi2`` a period moved, a prior that slips are rare), and, once there is a
    previous fix, the distance from it (``motion_sigma_m`` plus ``max_speed_m_s`` per second
    since, and the same in heading), at most ``jump_chi2``: a choice far from the previous
    fix that fits better by more than that wins (the robot was lifted, or the previous fix
    was wrong) and is a new acquisition. The best choice is kept if its score is within
    ``gate`` and every choice whose fix lies more than ``separation_m`` away scores at
    least ``margin`` more; else the measure is unresolved. With ``confirm_jumps``, a jump
    is taken only when the next measure's fix lands near it too (:func:`track`; until
    then that measure is unresolved): one difference torn by noise can make the four fit
    a pose decimetres away as well as the right one (the demo at ``--noise 0.03``: fixes
    1-2 m off with 23 µm of misfit). With ``acquire_jointly``, a first fix (no track) is
    chosen from consecutive measures together (:meth:`acquire`), for the same reason:
    alone, the first measure's best choice there was 107 cm off, and the pair's is right;
    a measure no choice explains is left out of it (an outlier), not let spoil the rest.
    """
    fit_sigma_m: float = 20e-6
    slip_chi2: float = 0.0
    motion_sigma_m: float = 0.02
    motion_sigma_rad: float = math.radians(2.0)
    max_speed_m_s: float = 0.5
    max_turn_rad_s: float = math.radians(90.0)
    jump_chi2: float = 25.0
    gate: float = 30.0
    margin: float = 9.0
    separation_m: float = 0.03
    max_periods: int = 1
    confirm_jumps: bool = True
    acquire_jointly: bool = True

    def motion_chi2(self, cand_xy, cand_h, previous, elapsed_s):
        """How unlikely a move from ``previous`` (x, y, heading) to each candidate is in
        ``elapsed_s`` seconds, a chi-square; for a stack of previous poses (shape (S, 3),
        ``elapsed_s`` of shape (S,)), one row of them a previous pose."""
        previous, elapsed = np.asarray(previous, float), np.asarray(elapsed_s, float)[..., None]
        sigma_xy = self.motion_sigma_m + self.max_speed_m_s * elapsed
        sigma_h = self.motion_sigma_rad + self.max_turn_rad_s * elapsed
        d = np.linalg.norm(np.atleast_2d(cand_xy) - previous[..., None, :2], axis=-1)
        dh = wrap_angle(np.atleast_1d(cand_h) - previous[..., None, 2])
        return (d / sigma_xy) ** 2 + (dh / sigma_h) ** 2

    def fit_chi2(self, status, misfit, prior_chi2, moved=None, scatter=1.0):
        """Each choice's chi-square from its measure alone (misfit, ring-up, the slip
        prior); infinite for a choice with no solution. The misfit is weighed at
        ``fit_sigma_m`` times ``scatter`` where that is above 1 (the measure's edges'
        RMS residual to their ring-up fits over the noise believed, :attr:`Measure.scatter`):
        the right choice's misfit grows with the noise."""
        sigma = self.fit_sigma_m * (max(1.0, scatter) if np.isfinite(scatter) else 1.0)
        score = (misfit / sigma) ** 2 + prior_chi2
        if moved is not None:
            score = score + self.slip_chi2 * moved
        return np.where((status == "ok") & np.isfinite(score), score, np.inf)

    def acquire(self, chain):
        """A first fix from consecutive measures, each ``(cand_xy, cand_h, chi2, time_s)``
        (``chi2`` from :meth:`fit_chi2`): the choice in each measure, a list of indices
        (None: the measure left out), along the likeliest path (each measure's chi-square
        plus the move between them, :meth:`motion_chi2`), or None. A measure may be left
        out at the cost of ``gate`` (an outlier: a record torn by noise, whose every choice
        is far off or fits badly), but a path must fix two at least. Kept if its score is
        within ``gate`` a measure and every rival, a path ending more than ``separation_m``
        from the best's end, scores at least ``margin`` more. A rival fixes two measures, or
        one where a path fixing two within the gate ends too (a first fix that could be
        acquired there, whose measure left out costs less than its choice there): the demo
        at ``--noise 0.03 --gains 0.5 1.0 1.5``, seed 3, calibrated, pose (1.0, 1.0) at
        270°: a wrong pair 2 m off scored 41.8, the right one 55.7 (its second measure's
        right choice 37.4) and the right first measure alone 48.3; acquired, the wrong pair
        held the track for three measures. A lone choice with no pair near it is no rival:
        two measures that agree stand against a third explanation of one of them with the
        other an outlier."""
        # The paths' states: the last choice's pose and time (NaN: none yet), the score,
        # how many measures the path fixes (0, 1, or 2 for two or more), and the path
        # itself. Each measure either extends the states by one of its choices or is left
        # out of them. A choice is reached from the state that reaches it best among those
        # fixing none, and again among those fixing one or more: the best path to a choice
        # that fixes two must not be lost to a cheaper one that fixes only it (the measures
        # before it left out), or a right pair is missing from the rivals (the demo at
        # ``--noise 0.03 --gains 0.5 1.0 1.5``, seed 3, calibrated, pose (1.6, 2.0) at 0°: the
        # right choice of a second measure (0.06) was reached best with the first left out
        # (30.06), its right pair (47.5) was never scored, and a wrong pair 2 m off (39.4)
        # was acquired).
        xy, h, t = np.full((1, 2), np.nan), np.full(1, np.nan), np.full(1, np.nan)
        cost, paths, fixes = np.zeros(1), [()], np.zeros(1, int)
        for cur_xy, cur_h, cur_chi2, cur_t in chain:
            motion = np.zeros((len(xy), len(cur_xy)))
            moved = np.isfinite(t)
            if moved.any():
                motion[moved] = self.motion_chi2(cur_xy, cur_h, np.c_[xy[moved], h[moved]], cur_t - t[moved])
            total = np.where(np.isfinite(motion), motion, np.inf) + cost[:, None] + cur_chi2[None]
            new_xy, new_h, new_t, new_cost, new_paths, new_fixes = [], [], [], [], [], []
            for count, start in ((1, fixes == 0), (2, fixes >= 1)):
                if not start.any():
                    continue
                reach = np.where(start[:, None], total, np.inf)
                best_from = np.argmin(reach, axis=0)
                new_xy.append(cur_xy)
                new_h.append(cur_h)
                new_t.append(np.full(len(cur_xy), cur_t))
                new_cost.append(reach[best_from, np.arange(len(cur_xy))])
                new_paths += [paths[b] + (k,) for k, b in enumerate(best_from)]
                new_fixes.append(np.full(len(cur_xy), count))
            xy, h = np.concatenate([*new_xy, xy]), np.concatenate([*new_h, h])
            t = np.concatenate([*new_t, t])
            cost = np.concatenate([*new_cost, cost + self.gate])
            paths = new_paths + [p + (None,) for p in paths]
            fixes = np.concatenate([*new_fixes, fixes])
            keep = np.isfinite(cost)                    # (a state no path reaches leads nowhere)
            xy, h, t, cost, fixes = xy[keep], h[keep], t[keep], cost[keep], fixes[keep]
            paths = [p for p, k in zip(paths, keep) if k]
        # The hypotheses: paths that fix two measures at least.
        raw, cost = cost, np.where(fixes >= 2, cost, np.inf)
        if not len(cost):
            return None
        end = int(np.argmin(cost))
        if not cost[end] <= self.gate * len(chain):
            return None
        with np.errstate(invalid="ignore"):
            far = np.linalg.norm(xy - xy[end], axis=1) > self.separation_m
        rival = far & (fixes >= 2)
        pairs = np.nonzero(cost <= self.gate * len(chain))[0]
        for i in np.nonzero(far & (fixes == 1) & (raw - cost[end] < self.margin))[0]:
            rival[i] = np.any(np.linalg.norm(xy[pairs] - xy[i], axis=1) <= self.separation_m)
        if np.min(np.where(rival, raw, np.inf)) - cost[end] < self.margin:
            return None
        return list(paths[end])

    def choose(self, cand_xy, cand_h, chi2, previous, elapsed_s):
        """From one measure's choices and their :meth:`fit_chi2`: the index of the choice
        kept (None: unresolved) and whether it is a new acquisition (no previous fix, or a
        jump away from it)."""
        score = chi2
        near = np.ones(len(score), bool)
        if previous is not None:
            motion = self.motion_chi2(cand_xy, cand_h, previous, elapsed_s)
            near = motion < self.jump_chi2
            score = score + np.minimum(motion, self.jump_chi2)
        score = np.where(np.isfinite(score), score, np.inf)      # (no solution: NaN pose)
        best = int(np.argmin(score))
        if not score[best] <= self.gate + (self.jump_chi2 if not near[best] else 0):
            return None, False
        far = np.linalg.norm(cand_xy - cand_xy[best], axis=1) > self.separation_m
        rival = np.min(np.where(far, score, np.inf))
        if rival - score[best] < self.margin:
            return None, False
        return best, previous is None or not near[best]


#: The most measures a first fix is chosen from (:meth:`PeriodTracker.acquire`); an older
#: one that did not help it stand out is left unresolved.
ACQUIRE_MEASURES = 4

#: Each estimator's default tracker. The walk-free arrivals' right periods fit within
#: micrometres of path, a wrong period leaves 0.15-0.35 mm. With a calibration the misfit is
#: weighed at 20 µm, the right choices' RMS (the demo's records, seeds 1-3: 17-19 µm); without
#: one at 40 µm, their median there (34-46 µm, RMS 50: the installation's systematic budget;
#: at 50 the nearest wrong period, chi-square 9, would leave a lone measure no margin).
#: Weighed at 20 µm uncalibrated, right choices scored chi-squares of 30 and more, and a wrong
#: pose 1.9 m away (`--noise 0.03`, seed 1) stood out against them. The
#: first edges walk by up to a quarter period, 2 mm of path, so their misfit is weighed at 1
#: mm and has no margin of its own: a choice is kept as the fewest late periods that fit
#: (seed 002 §5's rule), a slip a rare event (chi-square 9, about 1 %).
#: In a noisier room the weights grow with the edges' scatter (:meth:`PeriodTracker.fit_chi2`):
#: at ``--noise 0.03`` (the edges scatter 2.0 times the noise believed) the right choices'
#: misfit was 48-73 µm RMS calibrated (seeds 1-2, and ``--gains 0.5 1.0 1.5``), 69-89 µm
#: without; at 20 µm the wrong poses that fit within 10-40 µm won. The walk-free trackers
#: look two periods each way (:data:`sw.ringup.PERIOD_SHIFTS` scores them): with
#: ``--gains 0.5 1.0 1.5`` a third of the measures have a difference two periods off, and at
#: one period those were unresolved or fixed wrong; three let wrong poses in (seed 2: 17.7
#: cm calibrated against 1.9).
TRACKERS = {"walkfree": PeriodTracker(max_periods=2),
            "walkfree-uncalibrated": PeriodTracker(fit_sigma_m=40e-6, max_periods=2),
            "paper": PeriodTracker(fit_sigma_m=1e-3, slip_chi2=9.0, margin=0.0),
            "exact": PeriodTracker(fit_sigma_m=1e-3, slip_chi2=9.0, margin=0.0)}


def track(records, installation=Installation(), *, calibration=None, estimator="walkfree", noise=0.1,
          tracker=None):
    """Fixes from records, in order (module docstring).

    Parameters
    ----------
    records : sequence of soc.cpu.Record or dict
        As read from the peripheral, in order (``Record.as_dict()``: ``build.py capture``'s
        JSON lines); one configuration's burst after burst.
    installation : Installation
        What the system believes; ``calibration`` (a :class:`sw.calibration.Calibration`)
        replaces its transmitters, spacing and speed of sound and takes the receivers'
        delays out.
    estimator : str
        ``paper`` (seed 002's closed form on the first rising edges), ``exact`` (the exact
        solver on the same) or ``walkfree`` (the exact solver on the ring-up fit's arrivals).
    noise : float
        The comparators' input noise, RMS in threshold units, as believed (the ring-up fit's
        weights; a record whose edges scatter more has its period chi-square scaled down).
    tracker : PeriodTracker or None
        Default: :data:`TRACKERS` of the estimator (``walkfree-uncalibrated`` without a
        calibration): their misfits' weights differ (the first edges walk by microseconds,
        millimetres of path; uncalibrated, the systematic budget adds tens of micrometres).

    Returns
    -------
    list of Fix, one per measure (round of bursts), in order.
    """
    if not isinstance(installation, Installation):
        raise TrackError(f"installation must be an Installation, not {type(installation).__name__}")
    if calibration is not None:
        tx, spacing, c = calibration.transmitters_m, calibration.spacing_m, calibration.speed_m_s
    else:
        tx, spacing, c = installation.transmitters_m, installation.spacing_m, installation.speed_m_s
    solve = (lambda d: closed_form(d, tx, spacing, c)) if estimator == "paper" else (lambda d: exact(d, tx, spacing, c))
    if tracker is None:
        tracker = TRACKERS["walkfree-uncalibrated" if estimator == "walkfree" and calibration is None else estimator]
    offsets, _ = _slip_patterns(len(tx), tracker.max_periods)
    moved = np.abs(offsets).sum(axis=(1, 2))

    def fixed(measure, k, status):
        """The fix of choice ``k`` of a measure: with the periods chosen, the generalized
        least squares on the differences' covariance, from the unweighted fix."""
        cand, xy, h, cov = measure["cand"], measure["xy"], measure["h"], measure["cov"]
        (x, y), heading = xy[k], h[k]
        if cov is not None and np.all(np.isfinite(cov)) and np.all(np.linalg.eigvalsh(cov) > 0):
            gls_xy, gls_h, gls_st = exact(cand[k][None], tx, spacing, c, init=(xy[k][None], h[k][None]),
                                          cov_s2=cov[None])
            if gls_st[0] == "ok":
                (x, y), heading = gls_xy[0], gls_h[0]
        m = residual_m(cand[k][None], np.array([[x, y]]), np.array([heading]), tx, spacing, c)[0]
        return Fix(status=status, x_m=float(x), y_m=float(y), heading_rad=float(heading), misfit_m=float(m),
                   periods=tuple(map(tuple, offsets[k])), **measure["base"])

    fixes, previous, last_time = [], None, None
    pending = None          # a jump away from the track, waiting for the next measure to confirm it
    held = []               # with no track: the measures since, waiting for a first fix to stand out
    for index, time_s, dt, seqs, chi2, cov, scatter, _ in measures(records, installation, estimator, noise=noise):
        base = dict(measure=index, time_s=time_s, seqs=seqs)
        if dt is None:
            fixes.append(Fix(status="incomplete", **base))
            continue
        base["dt_s"] = tuple(map(tuple, dt))
        measured = dt if calibration is None else apply_delays(dt[None], calibration)[0]
        cand = measured + CARRIER_PERIOD * offsets
        xy, h, st = solve(cand)
        misfit = residual_m(cand, xy, h, tx, spacing, c)
        ringup = _pattern_chi2(chi2, offsets) if chi2 is not None else np.zeros(len(offsets))
        if installation.floor_m is not None:
            (x0, x1), (y0, y1) = installation.floor_m
            st = np.where((x0 <= xy[:, 0]) & (xy[:, 0] <= x1) & (y0 <= xy[:, 1]) & (xy[:, 1] <= y1), st, "off-floor")
        this = dict(base=base, cand=cand, xy=xy, h=h, cov=cov, time_s=time_s, position=len(fixes),
                    chi2=tracker.fit_chi2(st, misfit, ringup, moved, scatter))
        if not np.any(st == "ok"):
            fixes.append(Fix(status="no-solution", **base))
            continue
        if previous is None and tracker.acquire_jointly:
            # No track: a first fix from this measure and those before it since (up to
            # ACQUIRE_MEASURES), the likeliest path of choices through them; until one
            # stands out they are unresolved, and then all get their fixes.
            fixes.append(Fix(status="unresolved", **base))
            held = (held + [this])[-ACQUIRE_MEASURES:]
            path = tracker.acquire([(m["xy"], m["h"], m["chi2"], m["time_s"]) for m in held]) \
                if len(held) > 1 else None
            if path is None:
                continue
            kept = [(m, k) for m, k in zip(held, path) if k is not None]     # (outliers stay unresolved)
            for n, (m, k) in enumerate(kept):
                fixes[m["position"]] = fixed(m, k, "tracked" if n else "acquired")
            held = []
            last = fixes[kept[-1][0]["position"]]
            previous, last_time = np.array([last.x_m, last.y_m, last.heading_rad]), last.time_s
            continue
        elapsed = 0.0 if last_time is None else time_s - last_time
        best, acquired = tracker.choose(xy, h, this["chi2"], previous, elapsed)
        if best is None:
            fixes.append(Fix(status="unresolved", **base))
            continue
        if acquired and previous is not None and tracker.confirm_jumps:
            # A jump away from the track: four differences can fit a wrong pose well
            # when one of them is off (a ring-up fit on a noise-torn record), so a jump is
            # taken only when the next measure lands near it too (the robot was moved).
            confirmed = pending is not None and \
                tracker.motion_chi2(xy[best], h[best], pending[0], time_s - pending[1])[0] < tracker.jump_chi2
            if not confirmed:
                pending = (np.array([*xy[best], h[best]]), time_s)
                fixes.append(Fix(status="unresolved", **base))
                continue
        pending = None
        fixes.append(fixed(this, best, "acquired" if acquired else "tracked"))
        previous, last_time = np.array([fixes[-1].x_m, fixes[-1].y_m, fixes[-1].heading_rad]), time_s
    if len(held) == 1:
        # The records ended before a second measure: the first fix from that one alone.
        best, _ = tracker.choose(held[0]["xy"], held[0]["h"], held[0]["chi2"], None, 0.0)
        if best is not None:
            fixes[held[0]["position"]] = fixed(held[0], best, "acquired")
    return fixes
