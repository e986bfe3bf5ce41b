"""The records-only solving path (sw/track.py): which burst is whose, measures, the period
tracker, fixes with a status each; and `build.py track` on capture's output."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sw.alo import arrival_differences
from sw.installation import Installation
from sw.track import CARRIER_PERIOD, Fix, PeriodTracker, TrackError, burst_slots, track
from sw.tracking import _slip_patterns
from sw.alo_exact import exact, residual_m


ROOT = Path(__file__).resolve().parent.parent
ROOM = Installation()
TX, A, C = ROOM.transmitters_m, ROOM.spacing_m, ROOM.speed_m_s


def _record(seq, t, dt, pulses=15, flags=()):
    """A record as `build.py capture` prints it, with first-edge arrivals only."""
    return {"seq": seq, "first": 0, "mode": "dtoa", "arrivals_s": [0.0, *dt], "pulses": [pulses] * 3,
            "flags": list(flags), "t_first_s": t, "pulse_edges_s": [[], [], []]}


def _records(xy, heading, n, *, start=0.0123, schedule=0.05):
    dt = arrival_differences(np.array([xy]), np.array([heading]), TX, A, C)[0]
    out = []
    for k in range(n):
        for t in range(2):
            out.append(_record(len(out) + 1, start + (2 * k + t) * schedule + 0.001 * t, dt[t].tolist(),
                               pulses=(15, 19)[t]))
    return out


def test_the_burst_lengths_tell_which_transmitter_fired():
    # Tx2's bursts are longer (12 periods against 8): more pulses. The first record heard
    # may be Tx2's; the measures pair each Tx1 burst with the next Tx2 one.
    t = 0.004 + 0.05 * np.arange(6)
    pulses = [19, 15, 19, 15, 19, 15]
    assert burst_slots(t, pulses, ROOM).tolist() == [1, 2, 3, 4, 5, 6]
    assert burst_slots(t, [15, 19, 15, 19, 15, 19], ROOM).tolist() == [0, 1, 2, 3, 4, 5]
    # With the beacons' time base known, the schedule says it, whatever the counts.
    known = Installation(first_burst_s=0.0005)
    assert burst_slots(t, [15] * 6, known).tolist() == [0, 1, 2, 3, 4, 5]


def test_a_record_off_the_schedule_is_left_out_and_a_gap_keeps_the_count():
    t = np.array([0.004, 0.054, 0.079, 0.204, 0.254])       # a noise train at 0.079; two bursts lost
    slots = burst_slots(t, [15, 19, 15, 15, 19], ROOM)
    assert slots.tolist() == [0, 1, -1, 4, 5]


def test_records_out_of_order_and_equal_bursts_without_a_time_base_are_refused():
    with pytest.raises(TrackError, match="records must be in time order: record 2 at 0.040000 s follows one at "
                                         "0.050000 s"):
        burst_slots([0.0, 0.05, 0.04], [15] * 3, ROOM)
    with pytest.raises(TrackError, match="bursts are equally long"):
        burst_slots([0.0, 0.05], [15, 15], Installation(burst_pulses=(8, 8)))


def test_exact_records_give_exact_fixes_and_a_status_each():
    xy, heading = (1.6, 1.0), math.radians(30)
    records = _records(xy, heading, 3)
    records[3]["flags"] = ["timeout"]                      # measure 1's Tx2 burst: flagged
    records[3]["arrivals_s"][2] = None
    fixes = track(records, ROOM, estimator="exact")
    assert [f.status for f in fixes] == ["acquired", "incomplete", "tracked"]
    for f in (fixes[0], fixes[2]):
        assert math.hypot(f.x_m - xy[0], f.y_m - xy[1]) < 1e-6 and abs(f.heading_rad - heading) < 1e-6
    assert math.isnan(fixes[1].x_m) and fixes[1].seqs == (3, 4)


def test_a_period_slip_is_corrected_from_the_data_and_a_record_missing_is_said():
    xy, heading = (1.0, 1.0), math.radians(200)
    records = _records(xy, heading, 4)
    records[4]["arrivals_s"][2] += CARRIER_PERIOD          # receiver 3 a period late on Tx1, measure 2
    del records[7]                                         # measure 3's Tx2 burst never came
    fixes = track(records, ROOM, estimator="exact")
    assert [f.status for f in fixes] == ["acquired", "tracked", "tracked", "incomplete"]
    assert fixes[2].periods == ((0, -1), (0, 0))
    assert math.hypot(fixes[2].x_m - xy[0], fixes[2].y_m - xy[1]) < 1e-6


def test_a_first_fix_two_period_choices_explain_alike_is_unresolved():
    """No prior and two choices whose fixes lie far apart and fit alike: no fix, said."""
    offsets, _ = _slip_patterns(2, 1)
    xy = np.array([[1.0, 1.0], [2.0, 1.0]] + [[5.0, 5.0]] * (len(offsets) - 2))
    h = np.zeros(len(offsets))
    status = np.full(len(offsets), "ok")
    misfit = np.array([1e-6, 1.1e-6] + [1e-3] * (len(offsets) - 2))
    tracker = PeriodTracker()

    def chi2(misfit, ringup=np.zeros(len(offsets))):
        return tracker.fit_chi2(status, misfit, ringup)
    assert tracker.choose(xy, h, chi2(misfit), None, 0.0) == (None, False)
    # The previous fix tells them apart.
    assert tracker.choose(xy, h, chi2(misfit), np.array([2.0, 1.02, 0.0]), 0.1) == (1, False)
    # So does the ring-up's own likelihood of the periods each moves.
    assert tracker.choose(xy, h, chi2(misfit, np.r_[0.0, 20.0, np.zeros(len(offsets) - 2)]), None, 0.0) == (0, True)
    # A choice far from the previous fix that fits far better is a new acquisition.
    misfit[1] = 200e-6
    assert tracker.choose(xy, h, chi2(misfit), np.array([2.0, 1.02, 0.0]), 0.1) == (0, True)


def test_a_noisier_measure_weighs_its_misfit_less():
    """The misfit is weighed at fit_sigma_m times the edges' scatter where that is above 1
    (the demo at --noise 0.03: scatter 2.0, the right choices' misfit 48-73 µm RMS
    calibrated): 40 µm scores 4 at a scatter of 1 or less, 1 at 2; the first edges (no
    ring-up fit, scatter NaN) keep the weight."""
    tracker = PeriodTracker()
    for scatter, chi2 in ((0.5, 4.0), (1.0, 4.0), (2.0, 1.0), (math.nan, 4.0)):
        assert tracker.fit_chi2(np.array(["ok"]), np.array([40e-6]), np.zeros(1), scatter=scatter)[0] == \
            pytest.approx(chi2)


def test_a_first_fix_is_acquired_from_measures_that_agree():
    """The demo at --noise 0.03, seed 1, pose (1.6, 2.0) at 90°, its first two measures'
    scores: alone, the first measure's best choice (chi-square 3.9) is 107 cm off and the
    right one scores 29; the second's best (4.8) is right, a rival 3.5 m away scores 8.8.
    Together only the right pair explains both with a plausible move. And 2 °C warm, seed
    1, pose (1.6, 2.0) at 270°: a pose 1.9 m away fits as well as the right one, the ring-up
    tells them apart by 16.6, -8.6, 1.2 in three measures: the three together are not
    enough (a margin of 9), the fourth (4.3) makes the right path stand out."""
    tracker = PeriodTracker()
    right, wrong, far = [1.6, 2.0], [2.6, 1.6], [-1.5, 0.5]
    first = (np.array([wrong, right]), np.array([1.2, 1.57]), np.array([3.9, 29.1]), 0.0)
    second = (np.array([right, far]), np.array([1.57, 0.3]), np.array([4.8, 8.8]), 0.1)
    assert tracker.choose(*first[:3], None, 0.0) == (0, True)          # alone: the wrong one
    assert tracker.acquire([first, second]) == [1, 0]
    # Two measures that do not agree on any pose give no first fix.
    elsewhere = (np.array([far, [0.2, 0.2]]), np.array([0.3, 0.0]), np.array([1.0, 2.0]), 0.1)
    assert tracker.acquire([(first[0][:1], first[1][:1], first[2][:1], 0.0), elsewhere]) is None
    here, there = np.array([right, [1.0, 3.5]]), np.array([4.71, 4.0])
    chain = [(here, there, np.array(c), 0.1 * n) for n, c in enumerate([[2.8, 19.4], [16.7, 8.1], [1.5, 0.3],
                                                                        [5.7, 10.0]])]
    assert tracker.acquire(chain[:3]) is None
    assert tracker.acquire(chain) == [0, 0, 0, 0]


def test_a_first_fix_waits_while_a_pair_elsewhere_or_its_measure_alone_is_within_the_margin():
    """The demo at --noise 0.03 --gains 0.5 1.0 1.5, seed 3, calibrated (scores as there,
    the poses simplified). At (1.6, 2.0), 0°: a wrong pair 1.9 m off scores 38.7; the
    right choice of the second measure (0.06) is reached best with the first left out
    (30.06), and with the first's near-right choice (44.6, 12 cm off) the right pair scores
    47.5. Kept only the cheapest way to each choice, the pair was lost to the lone one and
    the wrong pair was acquired; scored, it is within the margin (9), and so is its lone
    version: no first fix until the third measure, which the right pose explains. At
    (1.0, 1.0), 270°: a wrong pair scores 41.8, the right one 55.7 (its second measure
    fits the right pose at 37.4), the right first measure alone 48.3: within the margin,
    a first fix waits; the fourth measure makes the right path stand out, the second left
    out (it fits better as an outlier, 30, than at the right pose)."""
    tracker = PeriodTracker()
    right, near_right, wrong = [1.6, 2.0], [1.6, 2.119], [3.2, 0.9]
    first = (np.array([wrong, near_right]), np.array([0.3, 1.57]), np.array([20.6, 44.6]), 0.0)
    second = (np.array([right, [3.2, 0.93]]), np.array([1.57, 0.3]), np.array([0.06, 17.9]), 0.1)
    third = (np.array([right, [3.2, 0.95]]), np.array([1.57, 0.3]), np.array([1.3, 22.4]), 0.2)
    assert tracker.acquire([first, second]) is None
    assert tracker.acquire([first, second, third]) == [None, 0, 0]
    right, wrong = [1.0, 1.0], [2.6, 2.3]
    cand, heading = np.array([right, wrong]), np.array([4.71, 2.0])
    scores = [[18.3, 39.06], [37.42, 2.72], [14.2, 45.6], [9.2, 18.1]]
    chain = [(cand, heading, np.array(c), 0.1 * n) for n, c in enumerate(scores)]
    assert tracker.acquire(chain[:2]) is None
    assert tracker.acquire(chain) == [0, None, 0, 0]


def test_a_first_fix_leaves_out_a_measure_no_choice_explains():
    """The demo at --noise 0.03 (the lone-train rule on), seed 1, pose (1.0, 1.0) at 90°:
    the second measure's every choice misfits (chi-square 243 and more: a record torn by
    noise) and the third's best (22) is 2.1 m off. Every chain through them scored beyond
    the gate, and the whole row stayed unresolved; left out, the others fix the pose."""
    tracker = PeriodTracker()
    right, wrong, far = [1.0, 1.0], [0.2, 2.3], [2.6, 0.2]
    cand, heading = np.array([right, wrong, far]), np.array([1.57, 0.4, 3.0])
    scores = [[5.2, 16.1, 41.1], [250.0, 243.1, 262.5], [236.4, 357.5, 22.0], [7.3, 18.4, 56.8], [1.2, 196.1, 211.6]]
    chain = [(cand, heading, np.array(c), 0.1 * n) for n, c in enumerate(scores)]
    assert tracker.acquire(chain[:4]) == [0, None, None, 0]
    assert tracker.acquire(chain[1:]) == [None, None, 0, 0]
    # Never from one measure: the others all left out, no first fix.
    assert tracker.acquire(chain[:3]) is None


def test_a_jump_away_from_the_track_is_taken_only_when_the_next_measure_confirms_it():
    """Four differences can fit a wrong pose well (one of them torn by noise): a measure
    whose fix jumps far from the track is unresolved until the next one lands near it
    (the robot was moved: a new acquisition); a lone one leaves the track as it was."""
    here, there, heading = (1.0, 1.0), (2.0, -1.0), math.radians(30)
    a, b = _records(here, heading, 4), _records(there, heading, 4)
    moved = a[:4] + b[4:]                                  # measures 0-1 here, 2-3 there
    fixes = track(moved, ROOM, estimator="exact")
    assert [f.status for f in fixes] == ["acquired", "tracked", "unresolved", "acquired"]
    assert math.hypot(fixes[3].x_m - there[0], fixes[3].y_m - there[1]) < 1e-6
    lone = a[:4] + b[4:6] + a[6:]                          # measure 2 alone elsewhere
    fixes = track(lone, ROOM, estimator="exact")
    assert [f.status for f in fixes] == ["acquired", "tracked", "unresolved", "tracked"]
    assert math.hypot(fixes[3].x_m - here[0], fixes[3].y_m - here[1]) < 1e-6
    # Without the confirmation (a tracker that believes every jump), the lone one is taken.
    eager = PeriodTracker(fit_sigma_m=1e-3, slip_chi2=9.0, margin=0.0, confirm_jumps=False)
    assert [f.status for f in track(lone, ROOM, estimator="exact", tracker=eager)] == \
        ["acquired", "tracked", "acquired", "acquired"]


def test_the_floor_plan_rules_out_a_fix_through_a_wall():
    """A choice whose fix lies off the installation's floor is not one the tracker makes;
    a measure that nothing on the floor explains is unresolved, said."""
    here, heading = (1.0, 1.0), math.radians(30)
    records = _records(here, heading, 2)
    inside = Installation(floor_m=((-1.3, 3.7), (-3.5, 3.5)))
    assert [f.status for f in track(records, inside, estimator="exact")] == ["acquired", "tracked"]
    elsewhere = Installation(floor_m=((1.5, 3.7), (-3.5, 3.5)))             # a wall at x = 1.5 m
    # The walk-free tracker (a wrong period leaves 0.15 mm of misfit, weighed at 20 µm):
    # nothing on that floor explains the measures.
    strict = PeriodTracker()
    assert [f.status for f in track(records, inside, estimator="exact", tracker=strict)] == ["acquired", "tracked"]
    assert [f.status for f in track(records, elsewhere, estimator="exact", tracker=strict)] == ["unresolved"] * 2
    # The first edges' lax one (1 mm) takes the best choice on the floor, never one off it.
    assert all(f.x_m >= 1.5 for f in track(records, elsewhere, estimator="exact"))
    with pytest.raises(ValueError, match=r"the floor must be \(\(x_min, x_max\), \(y_min, y_max\)\) in metres, "
                                         r"each min below its max, not \(\(3, 1\), \(0, 1\)\)"):
        Installation(floor_m=((3, 1), (0, 1)))


def test_the_timestamp_wrap_is_unwrapped_by_the_records_clock():
    """A board's recording longer than 2**32 cycles (86 s at 50 MHz): the records' times
    wrap; with their clk_freq the tracker carries on, without it it says why it cannot."""
    xy, heading = (1.6, 2.0), math.radians(120)
    wrap = 2 ** 32 / 50e6
    records = _records(xy, heading, 3, start=wrap - 0.1)
    for r in records:
        r["t_first_s"] %= wrap
        r["clk_freq"] = 50e6
    fixes = track(records, ROOM, estimator="exact")
    assert [f.status for f in fixes] == ["acquired", "tracked", "tracked"]
    for r in records:
        del r["clk_freq"]
    with pytest.raises(TrackError, match="without its clk_freq the timestamp's wrap is unknown"):
        track(records, ROOM, estimator="exact")


def test_fix_as_dict_is_json_with_nulls_for_no_fix():
    text = json.dumps(Fix(measure=3, time_s=0.1, status="unresolved").as_dict())
    assert json.loads(text)["x_m"] is None and "NaN" not in text


def test_build_py_track_takes_the_records_capture_prints(tmp_path):
    """`build.py capture --scenario alo-room` (the paper's room, a burst every 100 ms) then
    `build.py track` on its JSON lines: the robot's pose of the scenario, within the
    walk-free figures' centimetres (no calibration: the scenario has no mismatch)."""
    run = lambda *a: subprocess.run([sys.executable, str(ROOT / "build.py"), *a], capture_output=True,  # noqa: E731
                                    text=True, check=True)
    records = tmp_path / "records.jsonl"
    records.write_text(run("capture", "--scenario", "alo-room").stdout)
    out = run("track", str(records), "--schedule-s", "0.1", "--json")
    fixes = json.loads(out.stdout)
    assert [f["status"] for f in fixes] == ["acquired"] and "1 acquired" in out.stderr
    # The scenario's robot: (1.00, 1.00) m, heading 0°.
    assert math.hypot(fixes[0]["x_m"] - 1.0, fixes[0]["y_m"] - 1.0) < 0.01
    assert min(fixes[0]["heading_deg"], 360 - fixes[0]["heading_deg"]) < 0.5
    csv = run("track", str(records), "--schedule-s", "0.1", "--estimator", "paper").stdout.splitlines()
    assert csv[0] == "track,measure,time_s,status,x_m,y_m,heading_deg,misfit_m,periods" and len(csv) == 2


@pytest.mark.parametrize("text, words", [
    ("", "holds no records"),
    ("{\"seq\": 1}\n", "a record needs 't_first_s'"),
    ("[1, 2]", "holds no records: JSON lines of records"),
    ("not json", "is not JSON records"),
])
def test_build_py_track_refuses_what_is_not_records(tmp_path, text, words):
    path = tmp_path / "r.json"
    path.write_text(text)
    out = subprocess.run([sys.executable, str(ROOT / "build.py"), "track", str(path)], capture_output=True, text=True)
    assert out.returncode == 2 and words in out.stderr and out.stderr.count("\n") == 1, out.stderr
