"""`build.py analyze`: seed 002 §5's error maps (Figs. 12–17) and mean error against receiver
spacing (Fig. 18), for the paper's closed form and for the exact solver."""

import math
import warnings
from pathlib import Path

import numpy as np

from sw.bounds import grid
from sw.error_analysis import SOURCES, error_map
from sw.installation import TRANSMITTERS
from sw.sound import speed_of_sound


__all__ = ["TRANSMITTERS", "AREA", "FIGURES", "analyze"]

AREA = ((-1.00, 3.40), (-3.00, 3.00))
#: The paper's maps: (figure, source, spacing in metres).
FIGURES = [(12, "plane-wave", 0.30), (13, "plane-wave", 0.03), (14, "mismatch", 0.03),
           (15, "mismatch", 0.01), (16, "tilt", 0.10), (17, "tilt", 0.03)]
DEFAULT_SPACINGS = (0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05, 0.07, 0.10, 0.15, 0.20, 0.30)


#: Largest grid the maps are computed on (memory: a few arrays of this many points per solver).
MAX_POINTS = 1_000_000


def _require_fixes(errors, what, timing_error_s):
    if not np.isfinite(errors).any():
        raise ValueError(f"no position can be solved anywhere in the area for {what} with a timing "
                         f"error of {timing_error_s:g} s: the receivers cannot tell the transmitters' "
                         f"directions apart (the spacing must be small against the distances, and "
                         f"the timing error small against the spacing's flight time)")


#: A fix further than the area's diagonal from the truth has diverged (a spacing of metres,
#: comparable to the distances: the exact solver ends hundreds of kilometres off); it is
#: left out of the means and counted, not averaged in.
DIVERGED_M = math.hypot(AREA[0][1] - AREA[0][0], AREA[1][1] - AREA[1][0])


def _without_diverged(errors):
    """``errors`` with the diverged fixes NaN, and how many there were."""
    diverged = np.nan_to_num(errors, nan=0.0) > DIVERGED_M
    return np.where(diverged, np.nan, errors), int(diverged.sum())


def _mean_error(pts, spacing, c, source, solver, timing_error_s):
    """One point of Fig. 18 (as :func:`sw.error_analysis.mean_error_vs_spacing` computes
    it, without the diverged fixes): ``(mean, diverged fixes)``."""
    with warnings.catch_warnings():     # a spacing where nothing solves is reported by the caller
        warnings.simplefilter("ignore", RuntimeWarning)
        errors, diverged = _without_diverged(error_map(pts, TRANSMITTERS, spacing, c, source, solver,
                                                       mismatch_s=timing_error_s))
        return np.nanmean(errors), diverged


def analyze(out, *, spacings=DEFAULT_SPACINGS, step=0.05, timing_error_s=None, temperature_c=20.0,
            workers=None, scheduler=None, log=print):
    """Compute the maps and curves, write PNGs and a CSV into ``out``; return the results.

    The 12 maps and every point of the curves are independent jobs on Dask
    (:func:`experiment.cluster.dask_client`: ``workers`` local processes, or the cluster of
    ``scheduler``); the results do not depend on where they ran.

    Parameters
    ----------
    out : path
    spacings : sequence of float, metres (Fig. 18's abscissa)
    step : float, metres: grid step over the area (the paper's figures: about 5 cm)
    timing_error_s : float or None: amplification mismatch (default 500 ns, seed 002 §5)
    """
    from sw.error_analysis import MISMATCH_S

    timing_error_s = MISMATCH_S if timing_error_s is None else timing_error_s
    if not (math.isfinite(timing_error_s) and timing_error_s > 0):
        raise ValueError(f"timing error must be a positive number of seconds, not {timing_error_s!r}")
    spacings = sorted(float(a) for a in spacings)
    if not spacings or not all(math.isfinite(a) and a > 0 for a in spacings):
        raise ValueError(f"spacings must be positive metres, not {spacings!r}")
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise ValueError(f"grid step must be a positive number of metres, not {step!r}")
    (x0, x1), (y0, y1) = AREA
    points = (math.floor((x1 - x0) / step) + 1) * (math.floor((y1 - y0) / step) + 1)
    if points > MAX_POINTS:
        smallest = math.sqrt((x1 - x0) * (y1 - y0) / MAX_POINTS)
        raise ValueError(f"a grid step of {step:g} m makes {points} points over the {x1 - x0:g} m × "
                         f"{y1 - y0:g} m area; at most {MAX_POINTS} fit in memory (a step of at least "
                         f"{smallest:.3g} m)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    c = speed_of_sound(temperature_c)
    gx, gy, pts = grid(*AREA, step)
    results = {"maps": {}, "curves": {}, "spacings": spacings, "step": step}
    from distributed import as_completed
    from .cluster import dask_client
    solvers = ("closed-form", "exact")
    diverged = {}
    with dask_client(scheduler, workers) as client:
        shared = client.scatter(pts, broadcast=True)
        maps = {(solver, number): client.submit(error_map, shared, TRANSMITTERS, spacing, c, source, solver,
                                                mismatch_s=timing_error_s, pure=False)
                for solver in solvers for number, source, spacing in FIGURES}
        points = {(solver, source, a): client.submit(_mean_error, shared, a, c, source, solver, timing_error_s,
                                                     pure=False)
                  for solver in solvers for source in SOURCES for a in spacings}
        # Each result is checked as it comes: an input for which nothing solves is refused
        # after its first job, not after all of them.
        jobs = {future: ("map", key) for key, future in maps.items()}
        jobs.update({future: ("point", key) for key, future in points.items()})
        for future in as_completed(jobs):
            kind, key = jobs[future]
            if kind == "map":
                maps[key], _ = _without_diverged(future.result())
                number, source, spacing = next(f for f in FIGURES if f[0] == key[1])
                _require_fixes(maps[key], f"Fig. {number} ({source}, {spacing:g} m spacing)", timing_error_s)
            else:
                points[key], diverged[key] = future.result()
                _require_fixes(np.array([points[key]]), f"a {key[2]:g} m spacing ({key[1]})", timing_error_s)
    results["diverged"] = diverged

    import matplotlib                          # here: 0.7 s that a refused option need not pay
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    for solver in solvers:
        fig, axes = plt.subplots(2, 3, figsize=(15, 9))
        for ax, (number, source, spacing) in zip(axes.ravel(), FIGURES):
            err = maps[solver, number].reshape(gx.shape)
            results["maps"][solver, number] = float(np.nanmean(err))
            im = ax.pcolormesh(gx, gy, err * 100, shading="auto", cmap="viridis")
            ax.plot(TRANSMITTERS[:, 0], TRANSMITTERS[:, 1], "rx", markersize=10, mew=2)
            ax.set_title(f"Fig. {number}: {source}, {spacing * 100:g} cm (mean {np.nanmean(err) * 100:.2f} cm)")
            ax.set_aspect("equal")
            fig.colorbar(im, ax=ax, label="position error, cm")
        fig.suptitle(f"Position error over the area, {solver} solver")
        fig.tight_layout()
        fig.savefig(out / f"error_maps_{solver}.png", dpi=90)
        plt.close(fig)

        curves = {source: np.array([points[solver, source, a] for a in spacings]) for source in SOURCES}
        results["curves"][solver] = curves
        total = curves["total"]
        # The optimum among the spacings where every fix converged (where there is one).
        lost = np.array([diverged[solver, "total", a] for a in spacings])
        best = int(np.nanargmin(np.where(lost == 0, total, np.inf) if (lost == 0).any() else total))
        results.setdefault("optimum", {})[solver] = spacings[best]
        log(f"\nMean error over the area (cm), {solver} solver (seed 002 Fig. 18):")
        log("  spacing  " + "".join(f"{s:>12}" for s in SOURCES))
        for k, a in enumerate(spacings):
            log(f"  {a * 100:5.1f} cm" + "".join(f"{curves[s][k] * 100:12.2f}" for s in SOURCES)
                + (f"   ({lost[k]} of {len(pts)} fixes diverged, more than {DIVERGED_M:.1f} m off: left out)"
                   if lost[k] else ""))
        log(f"  minimum total error {total[best] * 100:.2f} cm at {spacings[best] * 100:g} cm spacing")

    fig, axes = plt.subplots(1, 2, figsize=(13, 5), sharey=True)
    for ax, solver in zip(axes, ("closed-form", "exact")):
        for source in SOURCES:
            ax.plot(np.array(spacings) * 100, results["curves"][solver][source] * 100, "o-", label=source)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("receiver spacing, cm")
        ax.set_title(f"{solver}: optimum {results['optimum'][solver] * 100:g} cm")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    axes[0].set_ylabel("mean position error over the area, cm")
    fig.tight_layout()
    fig.savefig(out / "mean_error_vs_spacing.png", dpi=90)
    plt.close(fig)

    with open(out / "mean_error_vs_spacing.csv", "w") as f:
        f.write("solver,spacing_m," + ",".join(f"{s}_m" for s in SOURCES) + "\n")
        for solver in ("closed-form", "exact"):
            for k, a in enumerate(spacings):
                f.write(f"{solver},{a}," + ",".join(f"{results['curves'][solver][s][k]:.6g}" for s in SOURCES) + "\n")
    log(f"\nwrote {out}/error_maps_closed-form.png, error_maps_exact.png, mean_error_vs_spacing.png and .csv")
    return results


def results_as_json(results):
    """:func:`analyze`'s results as JSON values: the mean error of each map by solver and
    seed 002 figure (``"Fig. 12"`` …, with its error source and spacing), the curves by
    solver and error source (metres, one per spacing), the spacings, the grid step, the
    optimum spacing of each solver, and the fixes left out of each curve's point because
    they diverged."""
    maps = {}
    figures = {number: (source, spacing) for number, source, spacing in FIGURES}
    for (solver, number), value in results["maps"].items():
        source, spacing = figures[number]
        maps.setdefault(solver, {})[f"Fig. {number}"] = {"source": source, "spacing_m": spacing,
                                                          "mean_error_m": value}
    return {"spacings_m": [float(s) for s in results["spacings"]], "step_m": float(results["step"]),
            "maps": maps,
            "curves_m": {solver: {source: [float(v) for v in values] for source, values in curves.items()}
                         for solver, curves in results["curves"].items()},
            "optimum_spacing_m": {solver: float(v) for solver, v in results["optimum"].items()},
            "diverged_fixes": {solver: {source: [int(results["diverged"][solver, source, a]) for a in results["spacings"]]
                                        for source in SOURCES} for solver in results["curves"]}}
