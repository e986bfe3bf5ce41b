"""What `build.py demo` shows: the printed table, its files (JSON, CSV) and its plots."""

import json
import math

import numpy as np


__all__ = ["SOLVER_NAMES", "null_nan", "print_table", "summarize", "write_outputs"]

#: The estimators' names in the table and the plots.
SOLVER_NAMES = {"paper": "closed form", "exact": "exact solver", "walkfree": "walk-free + exact",
                "calibrated": "calibrated walk-free", "fixed-point": "fixed point (Python)",
                "firmware": "C firmware on the SoC"}


def print_table(table, solvers, log):
    """The table like the paper's Table 2 through ``log``, a column per estimator of
    ``solvers`` that ``table`` has, and each one's averages over the table."""
    solvers = [s for s in solvers if s in table[0]]
    log("\nLocalization error (seed 002 Table 2): " + " | ".join(SOLVER_NAMES[s] for s in solvers)
        + "; cm, degrees, measures fixed of those made")
    log("  position     heading |" + " |".join("  median   mean    std heading fixed" for _ in solvers))

    def cell(r):
        if not r["used"]:
            return f"  {'no fix':>27} {0:2d}/{r['measures']:<2d}"
        return (f" {r['median_cm']:6.2f} {r['mean_cm']:6.2f} {r['std_cm']:6.2f} {r['heading_deg']:6.2f} "
                f"{r['used']:2d}/{r['measures']:<2d}")
    for row in table:
        cells = " |".join(cell(row[s]) for s in solvers)
        log(f"  {row['position'][0] * 100:3.0f}-{row['position'][1] * 100:3.0f} cm {row['heading_deg']:5d}° |{cells}")
    for solver in solvers:
        s = summarize(table, solver)
        log(f"  {SOLVER_NAMES[solver]}: {s['median_cm']:.2f} cm at the median position, {s['mean_cm']:.2f} cm mean "
            f"error, {s['heading_deg']:.2f}° heading error (over the {s['rows_fixed']} of {s['rows']} rows with a "
            f"fix); {s['fixed']} of {s['measures']} measures fixed ({s['coverage']:.0%}); first fixes "
            f"{_mean_text(s['first_cm'])}, tracked {_mean_text(s['tracked_cm'])}")


def _mean_text(cm):
    """A mean error of some fixes, or that there were none (one measure a pose: no tracked fix)."""
    return f"{cm:.2f} cm mean" if math.isfinite(cm) else "none"


def summarize(table, solver):
    """One estimator's figures over the table: the rows' medians, mean errors and heading
    errors averaged over the rows with a fix (``rows_fixed`` of ``rows``), the measures
    fixed of those made (``coverage``), the mean error of first fixes (acquisition, no
    prior) and of tracked ones, each measure weighted alike."""
    rows = [r[solver] for r in table]
    with_fix = [r for r in rows if r["used"]]

    def mean(key, weight=None):
        pairs = [(r[key], r[weight] if weight else 1) for r in with_fix if np.isfinite(r[key])]
        w = sum(p[1] for p in pairs)
        return float(sum(v * k for v, k in pairs) / w) if w else math.nan
    fixed, made = sum(r["used"] for r in rows), sum(r["measures"] for r in rows)
    first = sum(r.get("statuses", {}).get("acquired", 0) for r in rows)
    return {"rows": len(rows), "rows_fixed": len(with_fix), "median_cm": mean("median_cm"),
            "mean_cm": mean("mean_cm"), "heading_deg": mean("heading_deg"), "fixed": fixed, "measures": made,
            "coverage": fixed / made if made else math.nan,
            "first_cm": mean("first_cm"), "first_fixes": first,
            "tracked_cm": mean("tracked_cm")}


def null_nan(value):
    """JSON with ``null`` for the NaN a row without a fix has (``NaN`` is not JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: null_nan(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [null_nan(v) for v in value]
    return value


def write_outputs(out, table, measures, records, *, transmitters, headings_deg):
    """``table.json``, ``measures.json`` (every estimator's fixes), ``records.json`` (per
    configuration, its records in order: what ``build.py track`` takes), ``measures.csv``, the map of the
    estimates (``map.png``: the ``transmitters``, a colour per heading of ``headings_deg``)
    and the histogram of their errors (``errors.png``) in ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "table.json").write_text(json.dumps(null_nan(table), indent=1))
    (out / "measures.json").write_text(json.dumps(null_nan(measures), indent=1))
    (out / "records.json").write_text(json.dumps(records, indent=1))
    with open(out / "measures.csv", "w") as f:
        f.write("x_true_m,y_true_m,heading_true_deg,measure,solver,status,x_m,y_m,heading_deg,slip_periods\n")
        for m in measures:
            slips = int(np.abs(np.array(m["periods"])).sum()) if m.get("periods") else 0
            f.write(",".join("" if v is None else str(v) for v in (
                m["position"][0], m["position"][1], m["heading_deg"], m["measure"], m["solver"], m["status"],
                m["x_m"], m["y_m"], m["heading_est_deg"], slips)) + "\n")
    fig, ax = plt.subplots(figsize=(9, 9))
    tx = np.asarray(transmitters)
    ax.plot(tx[:, 0], tx[:, 1], "rx", ms=12, mew=3, label="transmitters")
    colors = plt.cm.tab10(np.arange(4))
    for row_i, row in enumerate(table):
        p, h = np.array(row["position"]), np.radians(row["heading_deg"])
        ax.plot(*p, "ko", ms=6)
        ax.arrow(*p, 0.15 * np.cos(h), 0.15 * np.sin(h), color="k", width=0.005)
    for m in measures:
        if m["x_m"] is None:
            continue
        color = colors[headings_deg.index(m["heading_deg"])]
        ax.plot(m["x_m"], m["y_m"], {"paper": "+", "exact": ".", "walkfree": "x", "calibrated": "1", "fixed-point": "3",
                                         "firmware": "4"}[m["solver"]],
                color=color, alpha=0.6, ms=6)
    for i, hd in enumerate(headings_deg):
        ax.plot([], [], "s", color=colors[i], label=f"heading {hd}°")
    ax.plot([], [], "k+", label="closed form (paper)")
    ax.plot([], [], "k.", label="exact solver")
    ax.plot([], [], "kx", label="walk-free arrivals, exact solver")
    ax.plot([], [], "k1", label="calibrated walk-free")
    ax.set_xlim(-0.3, 2.7)
    ax.set_ylim(-0.3, 2.7)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_title("ALO room: true positions and headings (black), estimates")
    ax.legend(loc="upper left", fontsize=8)
    fig.savefig(out / "map.png", dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4))
    for solver, style in (("paper", "tab:red"), ("exact", "tab:blue"), ("walkfree", "tab:green"),
                          ("calibrated", "tab:purple")):
        err = [math.hypot(m["x_m"] - m["position"][0], m["y_m"] - m["position"][1]) * 100
               for m in measures if m["solver"] == solver and m["x_m"] is not None]
        if err:
            ax.hist(err, bins=30, alpha=0.6, color=style, label=f"{SOLVER_NAMES[solver]} (median {np.median(err):.1f} cm)")
    ax.set_xlabel("position error of each measure, cm")
    ax.set_ylabel("measures")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "errors.png", dpi=90)
    plt.close(fig)
