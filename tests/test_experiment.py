"""`build.py demo` and `build.py analyze`: a small run of each, checked against the math."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiment.analyze import analyze
from experiment.demo import DemoConfig, run_demo


ROOT = Path(__file__).resolve().parent.parent


def test_small_demo_reproduces_the_experiment(tmp_path):
    # At 20 MHz rather than the paper's 50 (fewer cycles to simulate): the clock is not in the
    # error budget, its 50 ns steps are 17 µm of path against the ±500 ns mismatch.
    table = run_demo(tmp_path, DemoConfig(measures=2, clk_freq=20e6), trace=False, log=lambda *a: None)
    assert len(table) == 12
    for row in table:
        assert row["paper"]["measures"] == 2
        # The walk-free arrivals' whole periods are chosen from the data (no truth): every row
        # has its fixes (the demo at seed 1: 58 of 60 walk-free measures, 60 of 60 calibrated).
        for solver in ("walkfree", "calibrated"):
            assert row[solver]["used"] >= 1
    paper, exact, walkfree, calibrated = (np.nanmean([r[s]["mean_cm"] for r in table])
                                          for s in ("paper", "exact", "walkfree", "calibrated"))
    # The walk-free arrivals remove the first edge's time walk, the calibration the
    # systematic budget (README, 5 measures at 50 MHz, seed 1: 3.5 and 0.56 cm mean; the
    # first edges' periods, chosen without the truth, are decimetres off in some rows, so
    # the closed form and the exact solver on them are tens of centimetres off on average).
    assert calibrated < 1.5 and walkfree < 6 and calibrated < walkfree < min(exact, paper)
    fitted = json.loads((tmp_path / "calibration.json").read_text())
    injected = json.loads((tmp_path / "truth.json").read_text())["injected"]
    # Fitted from the calibration run's measures only; against what was injected: the
    # delays within 50 ns (their stated uncertainty is ~10 ns; at 20 MHz the edges are
    # 50 ns steps), the transmitters within 1 cm.
    assert np.abs(np.subtract(fitted["receiver_delays_s"], injected["receiver_delays_s"])).max() < 50e-9
    assert np.abs(np.subtract(fitted["transmitters_m"], injected["transmitters_m"])).max() < 0.01
    for name in ("map.png", "errors.png", "measures.csv", "measures.json", "records.json", "table.json",
                 "calibration.json", "truth.json", "installation.json",
                 "verilog/peripheral.v", "board/receiver/receiver.v"):
        assert (tmp_path / name).stat().st_size > 0
    records = json.loads((tmp_path / "records.json").read_text())
    assert len(records) == 12 and sum(map(len, records)) >= 12 * 2 * 2 - 4
    # records.json holds the records and nothing of the truth: `build.py track` on it, with the
    # installation and calibration the demo wrote, gives the demo's fixes to the bit.
    for solver, estimator, extra in (("walkfree", "walkfree", []),
                                     ("calibrated", "walkfree", ["--calibration", str(tmp_path / "calibration.json")]),
                                     ("paper", "paper", [])):
        out = subprocess.run([sys.executable, str(ROOT / "build.py"), "track", str(tmp_path / "records.json"),
                              "--installation", str(tmp_path / "installation.json"), "--estimator", estimator, "--json",
                              *extra], capture_output=True, text=True, check=True).stdout
        tracked = [{k: v for k, v in f.items() if k != "track"} for f in json.loads(out)]
        demo = [{k: v for k, v in m.items() if k not in ("position", "heading_deg", "solver", "heading_est_deg")}
                | {"heading_deg": m["heading_est_deg"]}
                for m in json.loads((tmp_path / "measures.json").read_text()) if m["solver"] == solver]
        assert tracked == demo
    assert not any(key in json.dumps(records) for key in ("position", "heading", "truth", "delay_s", "gain"))


def test_demo_without_error_sources_is_exact(tmp_path):
    """With mismatch, tilt and noise off and matched gains, the whole chain (physics →
    gateware → CPU model → exact solver) lands within a centimetre and a degree."""
    # At 10 MHz (the logic is the same at any clock; 5 times fewer cycles to simulate) the
    # clock's 100 ns steps are 34 µm of path: about 5 mm on the floor at the worst position.
    cfg = DemoConfig(measures=1, mismatch_s=0.0, tilt_m=0.0, noise=0.0, gains=(1.0, 1.0, 1.0), clk_freq=10e6,
                     q_spread=0.0)
    table = run_demo(tmp_path, cfg, trace=False, log=lambda *a: None)
    for row in table:
        for solver in ("exact", "walkfree", "calibrated"):
            assert row[solver]["median_cm"] < 1.0 and row[solver]["heading_deg"] < 1.0
    # Receivers whose resonators differ (Q within ±15 %) ring up differently: the first
    # edges walk (3-10 cm here), the walk-free arrivals do not.
    table = run_demo(tmp_path / "q", dataclasses.replace(cfg, q_spread=0.15), trace=False, log=lambda *a: None)
    assert np.mean([row["exact"]["median_cm"] for row in table]) > 2.0
    for row in table:
        assert row["walkfree"]["median_cm"] < 1.0 and row["walkfree"]["heading_deg"] < 1.0


def test_the_table_is_the_same_on_one_dask_worker_and_on_two(tmp_path):
    """The configurations are independent jobs, each seeded by the seed and its index: a
    LocalCluster of two workers makes the table one worker makes, number for number."""
    cfg = DemoConfig(measures=1, clk_freq=10e6)       # (10 MHz: fewer cycles; the clock is not in question)
    one = run_demo(tmp_path / "one", cfg, workers=1, trace=False, log=lambda *a: None)
    two = run_demo(tmp_path / "two", cfg, workers=2, trace=False, log=lambda *a: None)
    assert json.dumps(one) == json.dumps(two)
    assert (tmp_path / "one" / "records.json").read_text() == (tmp_path / "two" / "records.json").read_text()


def test_the_analysis_is_the_same_on_one_dask_worker_and_on_two(tmp_path):
    """Maps and curve points are independent Dask jobs: where they ran changes nothing."""
    runs = [analyze(tmp_path / str(n), spacings=(0.01, 0.03), step=0.4, workers=n, log=lambda *a: None)
            for n in (1, 2)]
    assert (tmp_path / "1" / "mean_error_vs_spacing.csv").read_text() == \
        (tmp_path / "2" / "mean_error_vs_spacing.csv").read_text()
    assert runs[0]["maps"] == runs[1]["maps"] and runs[0]["optimum"] == runs[1]["optimum"]


def test_coarse_analysis_matches_seed_002(tmp_path):
    res = analyze(tmp_path, spacings=(0.01, 0.03, 0.10, 0.30), step=0.2, log=lambda *a: None)
    curves = res["curves"]["closed-form"]
    sp = res["spacings"]
    pw, mm, tilt = curves["plane-wave"], curves["mismatch"], curves["tilt"]
    # Seed 002 §5: the plane-wave error at 30 cm is about ten times that at 3 cm ...
    assert 8 < pw[sp.index(0.30)] / pw[sp.index(0.03)] < 12
    # ... the mismatch error at 1 cm about three times that at 3 cm ...
    assert 2.5 < mm[sp.index(0.01)] / mm[sp.index(0.03)] < 3.5
    # ... the tilt error hardly depends on the spacing, and the total has a minimum inside.
    assert np.ptp(tilt) < 0.05 * tilt.mean()
    assert 0 < int(np.argmin(curves["total"])) < len(sp) - 1
    # The exact solver has no plane-wave error, so its optimum moves to larger spacing.
    assert np.all(res["curves"]["exact"]["plane-wave"] < 1e-6)
    assert res["optimum"]["exact"] > res["optimum"]["closed-form"]
    for name in ("error_maps_closed-form.png", "error_maps_exact.png", "mean_error_vs_spacing.png"):
        assert (tmp_path / name).stat().st_size > 0


@pytest.mark.parametrize("args, message", [
    (["demo", "--measures", "0"], "measures per transmitter must be at least 1, not 0"),
    (["demo", "--pulses", "0"], "pulses required must be between 1 and 255, not 0"),
    (["demo", "--full", "--measures", "2"], "give --full (the paper's 45 measures per transmitter) or --measures 2"),
    (["demo", "--soc", "--scheduler", "tcp://10.0.0.1:8786"], "--soc runs the SoC's Verilator model built on this "
                                                               "machine: it needs local workers, not --scheduler"),
    (["analyze", "--step", "0"], "grid step must be a positive number of metres, not 0.0"),
    (["analyze", "--step", "nan"], "grid step must be a positive number of metres, not nan"),
    (["analyze", "--step", "-0.05"], "grid step must be a positive number of metres, not -0.05"),
    (["analyze", "--step", "1e-4"], "a grid step of 0.0001 m makes 2640104001 points"),
    (["analyze", "--step", "0.5", "--spacings", "1e6"], "no position can be solved anywhere in the area for a 1e+06 m"),
    (["analyze", "--step", "0.5", "--timing-error-s", "1"], "with a timing error of 1 s"),
    (["analyze", "--timing-error-s=-1e-9"], "timing error must be a positive number of seconds, not -1e-09"),
])
def test_demo_and_analyze_refuse_bad_options(tmp_path, args, message):
    """Exit status 2 and one line naming the problem and the value (SYSTEM.md §6), no traceback."""
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), *args, "--out", str(tmp_path / "out")],
                         capture_output=True, text=True)
    assert run.returncode == 2 and message in run.stderr, run.stderr[-2000:]
    assert "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1, run.stderr


def test_analyze_and_demo_json_on_standard_output(tmp_path, monkeypatch, capsys):
    """--json: the results as JSON on standard output, the progress on standard error."""
    import build
    build.main(["analyze", "--json", "--spacings", "0.01", "0.03", "0.1", "--step", "0.4", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    res = json.loads(out)
    assert res["spacings_m"] == [0.01, 0.03, 0.1] and set(res["optimum_spacing_m"]) == {"closed-form", "exact"}
    assert res["maps"]["exact"]["Fig. 12"]["source"] == "plane-wave"
    assert res["maps"]["exact"]["Fig. 12"]["mean_error_m"] < 1e-9      # the exact solver has no plane-wave error
    assert len(res["curves_m"]["closed-form"]["total"]) == 3 and "Mean error over the area" in err
    # demo: the table run_demo returns (the run itself is the other tests' business).
    import experiment.demo
    table = [{"position": [0.5, 0.5], "heading_deg": 0, "exact": {"median_cm": 1.0}}]

    def fake_run_demo(out, cfg, *, log=print, **kw):
        log("ALO experiment: …")
        return table
    monkeypatch.setattr(experiment.demo, "run_demo", fake_run_demo)
    build.main(["demo", "--json", "--measures", "1", "--out", str(tmp_path / "demo")])
    out, err = capsys.readouterr()
    assert json.loads(out) == table and "ALO experiment" in err
    # The error budget's options reach the experiment's configuration; the defaults stay.
    seen = []
    monkeypatch.setattr(experiment.demo, "run_demo", lambda out, cfg, **kw: seen.append(cfg) or table)
    build.main(["demo", "--measures", "1", "--out", str(tmp_path / "demo"), "--mismatch-s", "0", "--tilt-m", "0",
                "--gains", "1", "2", "0.5", "--noise", "0.02", "--beam-deg", "60", "--drive-db", "25",
                "--known-points", "1", "--transmitter-sigma", "0.03"])
    build.main(["demo", "--measures", "1", "--out", str(tmp_path / "demo")])
    assert (seen[0].mismatch_s, seen[0].tilt_m, seen[0].gains, seen[0].noise) == (0, 0, (1, 2, 0.5), 0.02)
    assert (seen[0].beam_deg, seen[0].drive_db, seen[0].known_points, seen[0].transmitter_sigma_m) == (60, 25, 1, 0.03)
    assert (seen[1].mismatch_s, seen[1].tilt_m, seen[1].gains, seen[1].noise) == (500e-9, 0.042, (1.0, 0.75, 1.2), 0.01)
    assert (seen[1].beam_deg, seen[1].drive_db, seen[1].known_points, seen[1].transmitter_sigma_m) == (None, 0, 3, None)


@pytest.mark.parametrize("field, value, words", [
    ("mismatch_s", -1e-9, "path mismatch"), ("tilt_m", float("nan"), "tilt"), ("noise", -0.1, "noise"),
    ("gains", (1.0, 0.0, 1.0), "gains"), ("gains", (1.0, 1.0), "gains"), ("beam_deg", 0.0, "beam angle"),
    ("drive_db", float("inf"), "drive"), ("known_points", 4, "known calibration points"),
    ("transmitter_sigma_m", -0.01, "transmitters' uncertainty")])
def test_a_bad_error_budget_is_refused_with_its_value(field, value, words):
    with pytest.raises(ValueError, match=words) as info:
        DemoConfig(**{field: value})
    assert repr(value) in str(info.value)


def test_demo_on_the_soc_gives_the_fixed_point_fixes(tmp_path):
    """`build.py demo --soc`: every configuration also played into the SoC (SERV and the C
    firmware, Verilator). Every firmware fix is the fixed-point one, integer for integer,
    so the two rows of the table are the same; with the error budget off there is no slip,
    and the integer closed form is the paper's float one within its documented 2 mm
    (tests/test_fixed_point.py)."""
    cfg = DemoConfig(measures=1, mismatch_s=0.0, tilt_m=0.0, noise=0.0, gains=(1.0, 1.0, 1.0), clk_freq=10e6,
                     q_spread=0.0)
    table = run_demo(tmp_path, cfg, trace=False, soc="serv", log=lambda *a: None)
    report = json.loads((tmp_path / "firmware.json").read_text())
    assert report["measures"] == 12 and report["fixes_equal"] == 12 and report["fixes_differ"] == []
    for row in table:
        # (As JSON: a row of one measure has no tracked fix, NaN, which is not equal to itself.)
        assert json.dumps(row["firmware"]) == json.dumps(row["fixed-point"]) and row["firmware"]["used"] == 1
        assert abs(row["firmware"]["mean_cm"] - row["paper"]["mean_cm"]) < 0.2
    assert report["cycles_per_fix"]["max"] > report["cycles_per_record_read"]["max"] > 0
    measures = json.loads((tmp_path / "measures.json").read_text())
    assert sum(m["solver"] == "firmware" and m["x_m"] is not None for m in measures) == 12
