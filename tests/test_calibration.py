"""Calibration from measures at known poses (and at unknown ones): round trip, observability,
robustness, the command line."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sw.alo import arrival_differences
from sw.alo_exact import exact
from sw.calibration import CalibrationError, apply_delays, calibrate
from sw.tracking import CARRIER_PERIOD


TX = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])        # what the robot believes
TRUE_TX = TX + np.array([[0.02, -0.01, -0.01], [-0.015, 0.02, -0.042]])   # the paper's tilt and more
DELAYS = np.array([0.0, 320e-9, -410e-9])
HEADINGS = np.radians(np.arange(0, 360, 45))
#: Spinning in place at three known points, 8 headings each.
POSES = np.array([[x, y, h] for (x, y) in ((0.5, 1.5), (2.0, 1.0), (1.2, 2.5)) for h in HEADINGS])


def measured(poses, c=343.9, spacing=0.03):
    return arrival_differences(poses[:, :2], poses[:, 2], TRUE_TX, spacing, c) + DELAYS[1:]


def test_a_round_trip_on_exact_data_recovers_every_parameter():
    cal = calibrate(measured(POSES, spacing=0.0302), POSES, TX, speed=343.2, fit_speed=True, fit_spacing=True)
    np.testing.assert_allclose(cal.receiver_delays_s, DELAYS, atol=1e-15)
    np.testing.assert_allclose(cal.transmitters_m, TRUE_TX, atol=1e-10)
    assert cal.speed_m_s == pytest.approx(343.9, abs=1e-8) and cal.spacing_m == pytest.approx(0.0302, abs=1e-12)
    assert cal.residual_rms_s < 1e-15 and cal.poses == len(POSES) and cal.outliers == 0
    # Applied, the exact solver places the robot at other poses within a millimetre.
    test = np.array([[1.0, 1.0, 0.3], [1.6, 2.0, 2.0], [1.6, 1.0, 4.0]])
    dt = apply_delays(measured(test, spacing=0.0302), cal)
    xy, heading, status = exact(dt, cal.transmitters_m, cal.spacing_m, cal.speed_m_s)
    assert (status == "ok").all() and np.abs(xy - test[:, :2]).max() < 1e-3


@settings(max_examples=15, deadline=None)
@given(delays=st.lists(st.floats(-1e-6, 1e-6), min_size=2, max_size=2),
       offsets=st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6), speed=st.floats(330.0, 355.0))
def test_a_round_trip_recovers_random_installations(delays, offsets, speed):
    """Any delays within ±1 µs, transmitters within 5 cm of the belief, a speed of sound
    from 330 to 355 m/s: recovered to numerical precision from exact data."""
    true_tx = TX + np.reshape(offsets, (2, 3))
    dt = arrival_differences(POSES[:, :2], POSES[:, 2], true_tx, 0.03, speed) + np.array(delays)
    cal = calibrate(dt, POSES, TX, speed=343.2, fit_speed=True)
    np.testing.assert_allclose(cal.receiver_delays_s[1:], delays, atol=1e-13)
    np.testing.assert_allclose(cal.transmitters_m, true_tx, atol=1e-8)
    assert cal.speed_m_s == pytest.approx(speed, abs=1e-6)


def test_noise_gives_uncertainties_that_cover_the_error():
    rng = np.random.default_rng(4)
    noise = 30e-9                    # the walk-free arrivals' (README's bench)
    dt = measured(POSES) + noise * rng.standard_normal((len(POSES), 2, 2))
    cal = calibrate(dt, POSES, TX, speed=343.9, noise_s=noise)
    errors = {"delay_2": cal.receiver_delays_s[1] - DELAYS[1], "delay_3": cal.receiver_delays_s[2] - DELAYS[2],
              "tx2_z": cal.transmitters_m[1, 2] - TRUE_TX[1, 2]}
    for name, error in errors.items():
        assert abs(error) < 4 * cal.uncertainty[name], (name, error, cal.uncertainty[name])
    assert abs(errors["delay_2"]) < 20e-9 and abs(errors["tx2_z"]) < 5e-3      # issue 15's bars


def test_a_measure_a_period_off_does_not_pull_the_fit():
    rng = np.random.default_rng(5)
    dt = measured(POSES) + 30e-9 * rng.standard_normal((len(POSES), 2, 2))
    clean = calibrate(dt, POSES, TX, speed=343.9, noise_s=30e-9)
    slipped = dt.copy()
    slipped[5, 1] += CARRIER_PERIOD                  # receiver 1 late on Tx2: both differences
    cal = calibrate(slipped, POSES, TX, speed=343.9, noise_s=30e-9)
    assert cal.outliers == 1
    for k, name in ((1, "delay_2"), (2, "delay_3")):
        assert abs(cal.receiver_delays_s[k] - clean.receiver_delays_s[k]) < clean.uncertainty[name]
    assert np.abs(cal.transmitters_m - clean.transmitters_m).max() < 3 * max(
        clean.uncertainty[f"tx{t}_{a}"] for t in (1, 2) for a in "xyz")


def test_a_pose_set_that_cannot_tell_the_parameters_apart_is_refused():
    one = np.repeat(POSES[:1], 10, axis=0)           # ten measures at one pose
    with pytest.raises(CalibrationError, match="cannot tell"):
        calibrate(measured(one), one, TX)
    with pytest.raises(CalibrationError, match="at least 3 poses"):
        calibrate(measured(POSES[:2]), POSES[:2], TX)
    with pytest.raises(CalibrationError, match=r"shape \(n, 2, 2\)"):
        calibrate(measured(POSES)[:, :1], POSES, TX)
    # A bad measure (NaN) is left out, not fatal.
    dt = measured(POSES)
    dt[3, 0, 0] = np.nan
    assert calibrate(dt, POSES, TX, speed=343.9).poses == len(POSES) - 1


LABELS = np.repeat(["A", "B", "C"], len(HEADINGS))


def unknown_after_first_point(poses, headings=True):
    """The poses with the second and third points' positions (and headings) unknown."""
    p = poses.copy()
    p[len(HEADINGS):, :2] = np.nan
    if headings:
        p[len(HEADINGS):, 2] = np.nan
    return p


@pytest.mark.parametrize("headings", [False, True])
def test_self_calibration_from_one_known_point_recovers_everything_on_exact_data(headings):
    """Spins at one known point and two unknown ones (positions, and headings too): on exact
    data the fit recovers the installation and the points (the scale, which the
    transmitters' directions alone do not give, from the wavefronts' curvature)."""
    cal = calibrate(measured(POSES), unknown_after_first_point(POSES, headings), TX, points=LABELS, speed=343.9)
    np.testing.assert_allclose(cal.receiver_delays_s, DELAYS, atol=1e-14)
    np.testing.assert_allclose(cal.transmitters_m, TRUE_TX, atol=1e-7)
    assert set(cal.points_m) == {"B", "C"}
    np.testing.assert_allclose([cal.points_m["B"], cal.points_m["C"]], [POSES[8, :2], POSES[16, :2]], atol=1e-7)
    assert ("heading_8" in cal.uncertainty) == headings and "point_B_x" in cal.uncertainty
    round_trip = type(cal).from_dict(cal.as_dict())
    assert round_trip.points_m == cal.points_m


def test_with_noise_the_scale_needs_a_prior_and_the_uncertainties_say_so():
    """With 40 ns of noise the curvature is too weak: the transmitters' heights are only
    known to decimetres, and the stated uncertainty says it. A prior (the transmitters within
    3 cm of the believed positions, as the truth here is: up to 4.2 cm off) brings them to
    centimetres, with errors inside the stated uncertainties."""
    rng = np.random.default_rng(1)
    dt = measured(POSES) + 40e-9 * rng.standard_normal((len(POSES), 2, 2))
    poses = unknown_after_first_point(POSES)
    free = calibrate(dt, poses, TX, points=LABELS, speed=343.9, noise_s=40e-9)
    assert free.uncertainty["tx1_z"] > 0.05
    cal = calibrate(dt, poses, TX, points=LABELS, speed=343.9, noise_s=40e-9, transmitter_sigma_m=0.03)
    assert cal.uncertainty["tx1_z"] < 0.03
    for t in range(2):
        for k, a in enumerate("xyz"):
            error = cal.transmitters_m[t, k] - TRUE_TX[t, k]
            assert abs(error) < 3 * cal.uncertainty[f"tx{t + 1}_{a}"], (t, a, error)
    # The delays do not depend on the scale: the spins give them.
    assert np.abs(cal.receiver_delays_s - DELAYS).max() < 3 * cal.uncertainty["delay_2"]


def test_a_slipped_measure_at_an_unknown_pose_is_an_outlier_not_a_failure():
    """A measure a period off where the pose is unknown: the exact solver may place it
    nowhere (its heading then starts from a scan), and the robust loss leaves it out."""
    rng = np.random.default_rng(2)
    dt = measured(POSES) + 30e-9 * rng.standard_normal((len(POSES), 2, 2))
    poses = unknown_after_first_point(POSES)
    clean = calibrate(dt, poses, TX, points=LABELS, speed=343.9, noise_s=30e-9, transmitter_sigma_m=0.03)
    slipped = dt.copy()
    slipped[12, 0] += [CARRIER_PERIOD, 2 * CARRIER_PERIOD]
    cal = calibrate(slipped, poses, TX, points=LABELS, speed=343.9, noise_s=30e-9, transmitter_sigma_m=0.03)
    assert cal.outliers == 1
    for k, name in ((1, "delay_2"), (2, "delay_3")):
        assert abs(cal.receiver_delays_s[k] - clean.receiver_delays_s[k]) < clean.uncertainty[name]


@pytest.mark.parametrize("change, words", [
    (dict(poses=lambda p: np.where(np.arange(3) == 0, np.nan, p)), "has one of x, y unknown"),
    (dict(points=["A"] * 5), "one point label per measure"),
    (dict(poses=lambda p: np.where(np.arange(3) < 2, np.nan, p), points=[" "] * 24),
     "measure 0 has an unknown position and no point label"),
    (dict(transmitter_sigma_m=-0.01), "the transmitters' uncertainty must be positive"),
    (dict(transmitter_sigma_m=[0.01, 0.02]), "the transmitters' uncertainty must be positive"),
    (dict(poses=lambda p: np.where(np.arange(3) == 2, np.inf, p)), "finite numbers or NaN"),
])
def test_bad_unknown_poses_are_refused(change, words):
    kwargs = dict(poses=POSES.copy(), points=None)
    for key, value in change.items():
        kwargs[key] = value(kwargs[key]) if callable(value) else value
    with pytest.raises(CalibrationError, match=words):
        calibrate(measured(POSES), kwargs.pop("poses"), TX, speed=343.9, **kwargs)


def test_self_calibration_on_the_command_line(tmp_path, capsys):
    """The CSV marks what is unknown with the word ``unknown`` and groups a spin by its
    ``point``; the JSON gives the points it fitted."""
    import json
    import build
    path = _csv(tmp_path / "self.csv", measured(POSES), POSES)
    lines = path.read_text().splitlines()
    out = [lines[0] + ",point"]
    for k, line in enumerate(lines[1:]):
        cells = line.split(",")
        if k >= len(HEADINGS):
            cells[4:7] = ["unknown", "Unknown", "unknown"]
        out.append(",".join(cells) + f",{LABELS[k]}")
    out.append("1e-5,2e-5,3e-5,oops,1,1,0,A")              # a bad row: left out, said so
    path.write_text("\n".join(out) + "\n")
    build.main(["calibrate", str(path), "--method", "alo", "--speed", "343.9", "-o", str(tmp_path / "cal.json")])
    err = capsys.readouterr().err
    assert "column tx2_dt3_s: 'oops' is not a number (row left out)" in err and "point B at 2.0000, 1.0000 m" in err
    cal = json.loads((tmp_path / "cal.json").read_text())
    assert cal["poses"] == len(POSES)
    np.testing.assert_allclose(cal["points_m"]["C"], POSES[16, :2], atol=1e-6)
    np.testing.assert_allclose(cal["transmitters_m"], TRUE_TX, atol=1e-6)


def _csv(path, dt, poses=None):
    head = "tx1_dt2_s,tx1_dt3_s,tx2_dt2_s,tx2_dt3_s" + (",x_m,y_m,heading_deg" if poses is not None else "")
    lines = [head]
    for k, d in enumerate(dt):
        cells = [repr(float(v)) for v in d.ravel()]
        if poses is not None:
            cells += [repr(float(poses[k, 0])), repr(float(poses[k, 1])), repr(float(np.degrees(poses[k, 2])))]
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_calibrate_and_locate_with_the_calibration_on_the_command_line(tmp_path, capsys):
    import json
    import build
    calib = _csv(tmp_path / "calibration.csv", measured(POSES), POSES)
    build.main(["calibrate", str(calib), "--method", "alo", "--speed", "343.9", "-o", str(tmp_path / "cal.json")])
    out = json.loads((tmp_path / "cal.json").read_text())
    assert set(out) >= {"receiver_delays_s", "transmitters_m", "speed_m_s", "spacing_m", "residual_rms_s", "poses",
                        "uncertainty"}
    np.testing.assert_allclose(out["receiver_delays_s"], DELAYS, atol=1e-14)
    np.testing.assert_allclose(out["transmitters_m"], TRUE_TX, atol=1e-9)
    test = np.array([[1.0, 1.0, 0.3], [1.6, 2.0, 2.0], [1.6, 1.0, 4.0]])
    shots = _csv(tmp_path / "shots.csv", measured(test))
    capsys.readouterr()
    build.main(["locate", str(shots), "--method", "alo", "--calibration", str(tmp_path / "cal.json"), "--json"])
    fixes = json.loads(capsys.readouterr().out)
    assert [f["status"] for f in fixes] == ["ok"] * 3
    assert max(abs(f["x_m"] - t[0]) + abs(f["y_m"] - t[1]) for f, t in zip(fixes, test)) < 1e-3
    # Without it, the same shots are centimetres off (the delays and the tilt).
    build.main(["locate", str(shots), "--method", "alo", "--speed", "343.9", "--json"])
    fixes = json.loads(capsys.readouterr().out)
    assert max(abs(f["x_m"] - t[0]) + abs(f["y_m"] - t[1]) for f, t in zip(fixes, test)) > 1e-2


@pytest.mark.parametrize("argv, words", [
    (["calibrate", "{few}", "--method", "alo"], "at least 3 poses"),
    (["calibrate", "{nopose}", "--method", "alo"], "missing columns x_m, y_m, heading_deg"),
    (["locate", "{shots}", "--method", "toa", "--calibration", "{bad}"], "applies to --method alo"),
    (["locate", "{shots}", "--method", "alo", "--calibration", "{bad}"], "not a calibration file"),
])
def test_the_command_line_refuses_what_cannot_calibrate_with_status_2(tmp_path, capsys, argv, words):
    import build
    files = {"few": _csv(tmp_path / "few.csv", measured(POSES[:2]), POSES[:2]),
             "nopose": _csv(tmp_path / "nopose.csv", measured(POSES)),
             "shots": _csv(tmp_path / "shots.csv", measured(POSES[:3])),
             "bad": tmp_path / "bad.json"}
    files["bad"].write_text('{"receiver_delays_s": [0, 1e-7]}')
    with pytest.raises(SystemExit) as exit_:
        build.main([a.format(**files) for a in argv])
    assert exit_.value.code == 2 and words in capsys.readouterr().err


def test_poses_known_to_millimetres_are_fitted_within_their_prior():
    """The installer's tape and turntable: each point's position 3 mm off, each heading
    0.3° off. Taken as exact they bias the fit; with the prior (3 mm, 0.3°) the fit moves
    them, and applied the installation places other poses better: over 8 draws (measured
    about 4 mm mean error taken as exact, 2.7 mm with the prior)."""
    labels = np.repeat(["A", "B", "C"], len(HEADINGS))
    test = np.array([[1.0, 1.0, 0.3], [1.6, 2.0, 2.0], [1.6, 1.0, 4.0], [1.0, 2.0, 5.5]])

    def error(cal):
        xy, _, status = exact(apply_delays(measured(test), cal), cal.transmitters_m, cal.spacing_m, cal.speed_m_s)
        assert (status == "ok").all()
        return np.linalg.norm(xy - test[:, :2], axis=1).mean()
    errors = []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        noise = 30e-9
        dt = measured(POSES) + noise * rng.standard_normal((len(POSES), 2, 2))
        believed = POSES.copy()
        for label in "ABC":
            believed[labels == label, :2] += rng.normal(0, 0.003, 2)
        believed[:, 2] += np.radians(rng.normal(0, 0.3, len(POSES)))
        # Taken as exact, many measures misfit by more than 5 × 30 ns (often most: then refused
        # as not fitting), unless the noise is said to be larger than it is.
        as_exact = calibrate(dt, believed, TX, points=labels, speed=343.9, noise_s=5 * noise)
        prior = calibrate(dt, believed, TX, points=labels, speed=343.9, noise_s=noise,
                          pose_sigma=(0.003, np.radians(0.3)))
        errors.append((error(as_exact), error(prior)))
        # Against the installation as believed (its misfit at the poses as given), better.
        assert prior.residual_rms_s < prior.baseline_rms_s
    as_exact, prior = np.mean(errors, axis=0)
    assert prior < 0.8 * as_exact


def test_the_speed_prior_holds_the_speed_the_heights_trade_with():
    """Fitting the speed of sound from spins at three points: it trades with the
    transmitters' heights (both scale the angles), so noise moves both; a thermometer's prior
    (1 °C: 0.6 m/s) keeps the speed within it and the heights nearer."""
    rng = np.random.default_rng(3)
    noise = 60e-9
    dt = measured(POSES) + noise * rng.standard_normal((len(POSES), 2, 2))
    free = calibrate(dt, POSES, TX, speed=343.9, fit_speed=True, noise_s=noise)
    held = calibrate(dt, POSES, TX, speed=343.9, fit_speed=True, noise_s=noise, speed_sigma_m_s=0.6)
    assert held.uncertainty["speed"] < free.uncertainty["speed"] and held.uncertainty["speed"] < 0.6
    assert held.uncertainty["tx2_z"] < free.uncertainty["tx2_z"]
    with pytest.raises(CalibrationError, match="the speed's prior must be a positive number of m/s, not -1"):
        calibrate(dt, POSES, TX, fit_speed=True, speed_sigma_m_s=-1)


def test_a_measure_a_period_off_is_named_with_why():
    dt = measured(POSES)
    dt[5, 1, 0] += CARRIER_PERIOD
    cal = calibrate(dt, POSES, TX, speed=343.9)
    assert [i for i, _ in cal.rejected] == [5] and "off the fit" in cal.rejected[0][1]


def test_a_million_known_poses_fit_in_bounded_memory():
    """Every pose known: closed-form residuals and Jacobian on blocks of measures (10⁶
    rows took 13 min 32 s and 3.5 GB through scipy's differenced dense fit). 60 000
    measures: the old fit peaked at about 180 MB of Python-traced memory (2.9 kB a measure,
    measured with tracemalloc), this one at about 60 MB; the bound sits between."""
    import tracemalloc
    rng = np.random.default_rng(4)
    n = 60_000
    poses = np.column_stack([rng.uniform(0.5, 2.5, n), rng.uniform(0.5, 2.5, n), rng.uniform(0, 2 * np.pi, n)])
    dt = measured(poses) + rng.normal(0, 30e-9, (n, 2, 2))
    tracemalloc.start()
    try:
        cal = calibrate(dt, poses, TX, speed=343.9)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 110e6, f"{peak / 1e6:.0f} MB"
    # 60 000 measures of 30 ns: the delays to a nanosecond, the transmitters to 0.1 mm.
    np.testing.assert_allclose(cal.receiver_delays_s, DELAYS, atol=1e-9)
    np.testing.assert_allclose(cal.transmitters_m, TRUE_TX, atol=1e-4)


def test_the_known_pose_fit_agrees_with_scipys_on_noisy_data_with_an_outlier():
    """The block fit (every pose known) reaches the minimum scipy's robust fit reaches,
    uncertainties included: the same poses with one heading marked unknown take scipy's
    way, and its fitted heading is the true one."""
    rng = np.random.default_rng(9)
    dt = measured(POSES) + rng.normal(0, 30e-9, (len(POSES), 2, 2))
    dt[5, 1, 0] += CARRIER_PERIOD                          # a measure a period off
    block = calibrate(dt, POSES, TX, speed=343.9)
    poses = POSES.copy()
    poses[0, 2] = np.nan
    scipy_way = calibrate(dt, poses, TX, speed=343.9)
    assert block.outliers == scipy_way.outliers == 1
    # One more parameter (the heading, well determined by its own measure): the same fit
    # to a small part of its uncertainty.
    for name in ("delay_2", "delay_3", "tx1_z", "tx2_z"):
        assert abs(block.uncertainty[name] / scipy_way.uncertainty[name] - 1) < 0.05
    np.testing.assert_allclose(block.transmitters_m, scipy_way.transmitters_m,
                               atol=0.1 * max(block.uncertainty[f"tx{t}_{a}"] for t in (1, 2) for a in "xyz"))


@pytest.mark.parametrize("change, words", [
    (dict(spacing=0.3), "24 of the 24 measures are outliers"),            # the spacing wrong tenfold
    (dict(noise_s=0.0), "noise_s must be a positive number, not 0.0"),    # was 'SVD did not converge'
    (dict(speed=-343.0), "speed must be a positive number, not -343.0"),
])
def test_a_model_that_fits_no_measure_or_a_bad_scale_is_refused(change, words):
    """--spacing 0.3 gave exit 0, '24 measures, 24 outliers' and heights of 38 and 46 m."""
    with pytest.raises(CalibrationError, match=words):
        calibrate(measured(POSES), POSES, TX, **{"speed": 343.9, **change})


def test_a_fit_on_the_mirror_below_the_floor_gives_the_transmitters_above_it():
    """Receivers on the floor hear a transmitter and its mirror image below it alike; a fit
    started below the floor used to write the mirror, which locate --calibration refuses."""
    cal = calibrate(measured(POSES), POSES, TX * [1, 1, -1], speed=343.9)
    np.testing.assert_allclose(cal.transmitters_m, TRUE_TX, atol=1e-9)


def test_the_command_line_on_a_header_only_file_and_an_output_it_cannot_write(tmp_path, capsys):
    """A header-only file said 'cannot reshape array of size 0'; -o in a directory that
    cannot be made failed only after the fit."""
    import build
    empty = _csv(tmp_path / "empty.csv", measured(POSES)[:0], POSES[:0])
    with pytest.raises(SystemExit) as exit_:
        build.main(["calibrate", str(empty), "--method", "alo"])
    assert exit_.value.code == 2
    assert "0 good measures cannot fit 8 parameters" in capsys.readouterr().err
    one = _csv(tmp_path / "one.csv", measured(POSES)[:1], POSES[:1])
    with pytest.raises(SystemExit):
        build.main(["calibrate", str(one), "--method", "alo"])
    assert "1 good measure cannot fit" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    full = _csv(tmp_path / "full.csv", measured(POSES), POSES)
    with pytest.raises(SystemExit) as exit_:
        build.main(["calibrate", str(full), "--method", "alo", "-o", str(tmp_path / "file" / "cal.json")])
    assert exit_.value.code == 2 and "is a file, not a directory" in capsys.readouterr().err
    build.main(["calibrate", str(full), "--method", "alo", "-o", str(tmp_path / "new" / "dir" / "cal.json")])
    assert (tmp_path / "new" / "dir" / "cal.json").exists()


def test_each_measure_weighed_by_its_own_covariance():
    """A weak channel's measures scatter more (the demo's --gains 0.5 1.0 1.5 at --noise
    0.03: 310-460 ns RMS, against 220-330 ns at --noise 0.03 alone): with each measure's
    covariance (``cov_s2``, here every other measure's a hundred times the others') none
    of them is an outlier and the uncertainties cover the errors (within 4 of them: 1 in
    16 000 for a normal error); with one noise for all, the noisy measures beyond 5 x 30
    ns are left out. With the same covariance for every measure, the fit is the one of
    ``noise_s`` (the same minimum of the same cost, to the fits' tolerance: 1e-12)."""
    rng = np.random.default_rng(6)
    sigma = np.where(np.arange(len(POSES)) % 2, 300e-9, 30e-9)
    dt = measured(POSES) + sigma[:, None, None] * rng.standard_normal((len(POSES), 2, 2))
    cov = sigma[:, None, None] ** 2 * np.eye(4)
    cal = calibrate(dt, POSES, TX, speed=343.9, cov_s2=cov)
    assert cal.outliers == 0
    errors = {"delay_2": cal.receiver_delays_s[1] - DELAYS[1], "delay_3": cal.receiver_delays_s[2] - DELAYS[2],
              "tx2_z": cal.transmitters_m[1, 2] - TRUE_TX[1, 2]}
    for name, error in errors.items():
        assert abs(error) < 4 * cal.uncertainty[name], (name, error, cal.uncertainty[name])
    assert calibrate(dt, POSES, TX, speed=343.9, noise_s=30e-9).outliers > 0
    same = calibrate(dt, POSES, TX, speed=343.9, cov_s2=np.tile((30e-9) ** 2 * np.eye(4), (len(POSES), 1, 1)))
    scalar = calibrate(dt, POSES, TX, speed=343.9, noise_s=30e-9)
    np.testing.assert_allclose(same.receiver_delays_s, scalar.receiver_delays_s, atol=1e-12)
    assert same.outliers == scalar.outliers
    with pytest.raises(CalibrationError, match="one covariance of shape"):
        calibrate(dt, POSES, TX, cov_s2=cov[:3])
