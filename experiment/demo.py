"""`build.py demo`: the ALO experiment of seed 002 §6 end to end.

For each of the paper's three positions and four headings, M measures per transmitter go
the whole way: comparator waveforms synthesized from physics with the paper's error
sources on (amplification mismatch, a tilted ceiling, noise, weak channels that slip
cycles; :mod:`sim.physics`'s cascade channel, which the estimators do not share) → the
peripheral's gateware simulated → the soft-CPU model reading the records over the bus →
the fixes, computed from those records alone by :func:`sw.track.track` with the
installation the robot believes (:func:`fixes_of`: what ``build.py track`` computes) →
the scores, a separate step that alone reads the true poses (:func:`score`). Four
estimators per row (:data:`SOLVERS`): the paper's closed form and the exact solver on the
first rising edges, the exact solver on the walk-free arrivals (:mod:`sw.ringup`), and that
with the installation calibrated from a simulated run at known poses
(:func:`_calibration_run`, :mod:`sw.calibration`).
"""

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdl.params import ReceiveParams
from sim.capture import CaptureSettings, capture
from sim.physics import CARRIER_HZ, Channel, Emission, Room, Transducer, synthesize
from sw.alo import arrival_differences, receiver_positions, wrap_angle
from sw.alo_exact import exact, residual_m
from sw.sound import speed_of_sound
from sw.calibration import CalibrationError, apply_delays, calibrate
from sw.installation import BURST_PULSES, TRANSMITTERS, Installation
from sw.track import measures as track_measures, track
from sw.tracking import CARRIER_PERIOD, median_position, resolve_periods
from .report import print_table, write_outputs


__all__ = ["DemoConfig", "run_demo", "POSITIONS", "HEADINGS_DEG", "TRANSMITTERS"]

POSITIONS = [(1.00, 1.00), (1.60, 1.00), (1.60, 2.00)]
HEADINGS_DEG = [0, 90, 180, 270]
PULSES = BURST_PULSES                                              # per transmitter
#: The estimators of the table: the paper's closed form on the first rising edges, the exact
#: solver on the same, and the exact solver on the walk-free arrivals (issue 14).
SOLVERS = ("paper", "exact", "walkfree", "calibrated")
#: With ``--soc`` (:mod:`experiment.soc_demo`): the integer ALO path on the first-edge
#: differences, in Python on the soft-CPU model's records and in C on the simulated SoC.
SOC_SOLVERS = ("fixed-point", "firmware")
#: The calibration run (issue 15): the robot spun in place at known points distinct from the
#: test positions, one measure per transmitter at each heading.
CALIBRATION_POSITIONS = [(0.6, 1.6), (2.0, 1.4), (1.2, 2.4)]
CALIBRATION_HEADINGS_DEG = list(range(0, 360, 45))
THRESHOLD = 0.1                 # the comparators', in the units of sim.physics.Transducer.amplitude
#: The comparator noise the robot believes, in threshold units (the ring-up fit's weights;
#: it rescales the fit's chi-square by the residual it finds where the noise is higher).
BELIEVED_NOISE = 0.1
#: The robot's thermometer, °C (one standard deviation): the calibration's prior on the
#: speed of sound, which it fits.
THERMOMETER_C = 1.0
#: The calibration's prior on the poses the installer measured: 3 mm per axis, 0.3°.
POSE_PRIOR = (0.003, np.radians(0.3))
ROOM = Room(size=(5.0, 7.0, 2.81), origin=(-1.3, -3.5, 0.0), reflection=0.4, max_order=1)


@dataclass
class DemoConfig:
    """The experiment. Defaults: seed 002 §6 with §5's error budget.

    ``schedule_s`` is the time between bursts (Tx1, Tx2, Tx1, ...). The paper fires every
    100 ms; the simulation compresses that to 50 ms, which still covers the 30 ms guard and
    the room's echoes: only idle time is left out.
    """
    measures: int = 5
    spacing: float = 0.03
    temperature_c: float = 20.0
    mismatch_s: float = 500e-9      # receiver path delays drawn in ±this
    tilt_m: float = 0.042           # Tx2 this much lower than the robot believes
    noise: float = 0.01             # comparator-input noise RMS (sim.physics.Channel.noise), units of THRESHOLD's
    gains: tuple = (1.0, 0.75, 1.2) # per receiver; the weak one slips cycles now and then
    q_spread: float = 0.15          # each receiver's quality factor drawn within ±this of nominal
    schedule_s: float = 0.05
    clk_freq: float = 50e6
    period_tolerance_m: float = 50e-6   # walk-free: a period choice must fit within this path RMS
    beam_deg: float = None          # the transducers' -6 dB beam (sim.physics.Transducer); None: omnidirectional
    drive_db: float = 0.0           # the received amplitude this much above sim.physics.Transducer's
    known_points: int = 3           # of the calibration run's points, these first are known; the others fitted
    transmitter_sigma_m: float = None   # the calibration's prior on the believed transmitters (None: none)
    calibration_pose_error_m: float = 0.001     # the installer's error on each calibration point (RMS per axis)
    calibration_pose_error_deg: float = 0.1     # and on each heading there (RMS)
    fit_speed: bool = True          # the calibration fits the speed of sound
    temperature_change_c: float = 0.0   # the air at the test this much warmer than at the calibration
    pulses: int = None              # consecutive pulses that accept a burst (None: the peripheral's reset 3)
    seed: int = 1

    def __post_init__(self):
        def number(value):
            return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if not number(self.mismatch_s) or self.mismatch_s < 0:
            raise ValueError(f"path mismatch must be a non-negative number of seconds, not {self.mismatch_s!r}")
        if not number(self.tilt_m):
            raise ValueError(f"tilt must be a finite number of metres, not {self.tilt_m!r}")
        if not number(self.q_spread) or not 0 <= self.q_spread < 1:
            raise ValueError(f"Q spread must be a fraction from 0 to below 1, not {self.q_spread!r}")
        if not number(self.noise) or self.noise < 0:
            raise ValueError(f"noise must be a non-negative number (the threshold is {THRESHOLD}), not {self.noise!r}")
        if self.transmitter_sigma_m is not None and not (number(self.transmitter_sigma_m)
                                                         and self.transmitter_sigma_m > 0):
            raise ValueError(f"the transmitters' uncertainty must be a positive number of metres, not "
                             f"{self.transmitter_sigma_m!r}")
        if not number(self.drive_db):
            raise ValueError(f"drive must be a finite number of dB, not {self.drive_db!r}")
        Transducer(beam_deg=self.beam_deg)          # its check of the beam
        if not isinstance(self.known_points, int) or not 1 <= self.known_points <= len(CALIBRATION_POSITIONS):
            raise ValueError(f"known calibration points must be an integer from 1 to {len(CALIBRATION_POSITIONS)}, "
                             f"not {self.known_points!r}")
        if self.pulses is not None:
            CaptureSettings(pulses=self.pulses).cycles(ReceiveParams(clk_freq=self.clk_freq, channels=3))  # its range
        gains = tuple(self.gains)
        if len(gains) != 3 or not all(number(g) and g > 0 for g in gains):
            raise ValueError(f"gains must be three positive numbers, one a receiver, not {self.gains!r}")
        self.gains = gains

    def channels(self):
        rng = np.random.default_rng(self.seed)
        delays = rng.uniform(-self.mismatch_s, self.mismatch_s, 3)
        # Real 400SR parts differ: each receiver's resonator its own Q (after the delays, so
        # that these stay the draws they were before).
        qs = Transducer().q * (1 + rng.uniform(-self.q_spread, self.q_spread, 3))
        return [Channel(gain=g, threshold=THRESHOLD, delay_s=float(d), noise=self.noise, q=float(q))
                for g, d, q in zip(self.gains, delays, qs)]

    def installation(self):
        """What the robot believes: the paper's room, this spacing, this temperature, the
        beacons' schedule (not when they fire on the robot's clock: the burst lengths tell
        which transmitter fired), the floor within the room's walls (its plan)."""
        floor = tuple((o, o + size) for o, size in zip(ROOM.origin[:2], ROOM.size[:2]))
        return Installation(TRANSMITTERS, self.spacing, self.temperature_c, PULSES, self.schedule_s, floor_m=floor)

    def transmitter_qs(self):
        """Each transmitter's quality factor (sim.physics.Emission.q), drawn as the receivers'
        are, after them (so that theirs stay the draws they were)."""
        rng = np.random.default_rng(self.seed)
        rng.uniform(size=6)                             # the receivers' delays and Q's (channels)
        return [float(q) for q in Transducer().q_tx * (1 + rng.uniform(-self.q_spread, self.q_spread, 2))]

    def transducer(self):
        return Transducer(amplitude=Transducer().amplitude * 10 ** (self.drive_db / 20), beam_deg=self.beam_deg)

    def true_transmitters(self):
        tx = TRANSMITTERS.copy()
        tx[1, 2] -= self.tilt_m
        return tx


def _emissions(cfg):
    tx, qs = cfg.true_transmitters(), cfg.transmitter_qs()
    return [Emission(0.0005 + (2 * k + t) * cfg.schedule_s, tuple(tx[t]), PULSES[t], q=qs[t])
            for k in range(cfg.measures) for t in range(2)]


def _configuration(cfg, index, xy, heading_deg, fast_forward=True, soc=None, temperature_c=None):
    """Simulate one position and heading (in air at ``temperature_c``, default the
    configuration's); return the records the soft-CPU model read, in order, and the
    simulation's counts (with ``soc``, a :class:`experiment.soc_demo.SocRun`, also the
    integer fixes of the SoC's firmware and of sw.fixed_point, by estimator)."""
    rx = receiver_positions(np.array(xy), np.radians(heading_deg), cfg.spacing)
    rng = np.random.default_rng([cfg.seed, index])
    temperature = cfg.temperature_c if temperature_c is None else temperature_c
    waveform = synthesize(_emissions(cfg), rx, cfg.channels(), room=ROOM, temperature_c=temperature, rng=rng,
                          transducer=cfg.transducer())
    params = ReceiveParams(clk_freq=cfg.clk_freq, channels=3)
    records, info = capture(waveform, params=params, settings=CaptureSettings(pulses=cfg.pulses), backend="verilator",
                            fast_forward=fast_forward)
    if soc is not None:
        from . import soc_demo
        python = soc_demo.fixed_point_fixes(soc, records)
        output = soc_demo.firmware_fixes(soc, waveform, info["cycles"] / cfg.clk_freq, expected=len(python))
        info["integer_fixes"] = {"fixed-point": python, "firmware": output["fixes"]}
        info["firmware_records"] = output["records"]
    return index, [r.as_dict() for r in records], info


def fixes_of(records, cfg, calibration=None):
    """Every estimator's fixes (:data:`SOLVERS`) of one configuration's ``records``, by
    :func:`sw.track.track` alone, with what the robot believes (:meth:`DemoConfig.installation`,
    ``calibration`` for ``calibrated``): exactly what ``build.py track`` computes."""
    out = {}
    for solver in SOLVERS:
        if solver == "calibrated" and calibration is None:
            out[solver] = [dataclasses.replace(f, status="uncalibrated", x_m=math.nan, y_m=math.nan,
                                               heading_rad=math.nan, misfit_m=math.nan, periods=())
                           for f in out["walkfree"]]
            continue
        estimator = "walkfree" if solver == "calibrated" else solver
        out[solver] = track(records, cfg.installation(), estimator=estimator, noise=BELIEVED_NOISE,
                            calibration=calibration if solver == "calibrated" else None)
    return out


def score(fixes, truth_xy, truth_heading, expected=0):
    """A row's figures for one estimator's ``fixes`` against the true pose (the only place
    the truth is read): error at the median position, mean and standard deviation of the
    position error, the heading error at the circular median, over the fixed measures; the
    first fix (acquisition) apart from the tracked ones; how many measures there were
    (``expected``: the rounds the beacons fired, some perhaps never heard), were fixed, and
    how each ended."""
    fixed = [f for f in fixes if f.fixed]
    statuses = {s: sum(f.status == s for f in fixes) for s in sorted({f.status for f in fixes})}
    if expected > len(fixes):
        statuses["not heard"] = expected - len(fixes)
    base = dict(measures=max(expected, len(fixes)), used=len(fixed), statuses=statuses,
                slip_periods=int(sum(np.abs(np.array(f.periods)).sum() for f in fixed)))
    if not fixed:
        return dict(median_cm=math.nan, mean_cm=math.nan, std_cm=math.nan, heading_deg=math.nan,
                    first_cm=math.nan, tracked_cm=math.nan, **base)
    xy = np.array([[f.x_m, f.y_m] for f in fixed])
    h = np.array([f.heading_rad for f in fixed])
    errors = np.linalg.norm(xy - truth_xy, axis=1)
    first = [e for f, e in zip(fixed, errors) if f.status == "acquired"]
    tracked = [e for f, e in zip(fixed, errors) if f.status == "tracked"]
    # Circular median: the sample heading closest to the others.
    spread = np.abs(wrap_angle(h[:, None] - h[None, :])).sum(axis=1)
    h_med = h[int(np.argmin(spread))]
    return dict(median_cm=float(np.linalg.norm(median_position(xy) - truth_xy) * 100),
                mean_cm=float(errors.mean() * 100), std_cm=float(errors.std() * 100),
                heading_deg=float(abs(np.degrees(wrap_angle(h_med - truth_heading)))),
                first_cm=float(np.mean(first) * 100) if first else math.nan,
                tracked_cm=float(np.mean(tracked) * 100) if tracked else math.nan, **base)


def _progress(done, total, start):
    width = 30
    filled = int(width * done / total)
    elapsed = time.perf_counter() - start
    eta = elapsed / done * (total - done) if done else 0
    sys.stderr.write(f"\r  [{'#' * filled}{'.' * (width - filled)}] {done}/{total} configurations, "
                     f"{elapsed:5.1f} s elapsed, ~{eta:4.0f} s left")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _measure_row(xy, heading_deg, solver, fix):
    """A fix in ``measures.json``: the true pose (``position``, ``heading_deg``) beside it."""
    row = fix.as_dict()
    return {"position": list(xy), "heading_deg": heading_deg, "solver": solver, **row,
            "heading_est_deg": row["heading_deg"], "heading_deg": heading_deg}


def _solved_configuration(cfg, index, xy, heading_deg, fast_forward=True, calibration=None, soc=None):
    """One configuration simulated, its fixes computed from its records alone
    (:func:`fixes_of`), then scored against its pose (:func:`score`): its table row, its
    fixes (every solver), its records and the simulation's counts. ``calibration`` (a
    :class:`sw.calibration.Calibration`) is what the ``calibrated`` estimator applies."""
    index, records, info = _configuration(cfg, index, xy, heading_deg, fast_forward, soc,
                                          temperature_c=cfg.temperature_c + cfg.temperature_change_c)
    fixes = fixes_of(records, cfg, calibration)
    truth_xy, truth_h = np.array(xy), np.radians(heading_deg)
    row = {"position": xy, "heading_deg": heading_deg}
    measures = []
    for solver, solved in fixes.items():
        row[solver] = score(solved, truth_xy, truth_h, expected=cfg.measures)
        measures += [_measure_row(xy, heading_deg, solver, f) for f in solved]
    for solver, integer in info.get("integer_fixes", {}).items():
        from .soc_demo import as_estimates
        from sw.track import Fix
        est_xy, est_h = as_estimates(integer, cfg.measures)
        solved = [Fix(measure=m, time_s=math.nan, status="no-solution" if not np.isfinite(est_h[m]) else
                      ("acquired" if m == 0 else "tracked"), x_m=est_xy[m, 0], y_m=est_xy[m, 1],
                      heading_rad=est_h[m]) for m in range(cfg.measures)]
        row[solver] = {**score(solved, truth_xy, truth_h, expected=cfg.measures), "slip_periods": 0}
        measures += [{**_measure_row(xy, heading_deg, solver, f),
                      "integer": None if integer.get(f.measure) is None else list(integer[f.measure])}
                     for f in solved]
    return index, row, measures, records, info


def _write_hardware(out, params):
    """What `build.py verilog` and `build.py board mercury` write, by the same functions
    (kept in the cache by the sources they are generated from)."""
    from boards import build_tree, write_verilog
    from boards.cache import cached_tree, key_of, source_digest
    from soc.regmap import RegisterMap

    def make(work):
        write_verilog(RegisterMap(params), work / "verilog")
        build_tree("mercury", work / "board")      # the default board's receiver and beacon trees
    from importlib.metadata import version
    key = key_of(repr(params), source_digest("hdl", "soc", "boards"), f"amaranth-boards {version('amaranth-boards')}")
    cached_tree("demo-hardware", key, make, out)


def run_demo(out, cfg=DemoConfig(), *, workers=None, scheduler=None, fast_forward=True, trace=True, soc=None,
             log=print):
    """Run the experiment; write the figures, the data and one trace into ``out``; return
    the table rows.

    The configurations (and the trace and the hardware files) are independent jobs on Dask
    (:func:`experiment.cluster.dask_client`: ``workers`` local processes, or the cluster of
    ``scheduler``); the table depends on the seed only. ``fast_forward`` False simulates
    every cycle of the gateware (the same table, slower). ``soc`` (``"serv"`` or
    ``"picorv32"``) also plays every configuration into the SoC with the C firmware
    (:mod:`experiment.soc_demo`) and writes ``firmware.json``."""
    from distributed import as_completed
    from sim.verilator import build_library
    from soc.regmap import RegisterMap
    from .cluster import dask_client

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = ReceiveParams(clk_freq=cfg.clk_freq, channels=3)
    # Compile once, before the local workers share the cache (a remote worker compiles its own).
    build_library(RegisterMap(params), fast_forward=fast_forward)
    soc_run = None
    if soc is not None:
        from .soc_demo import prepare
        soc_run = prepare(cfg, TRANSMITTERS, soc, out)
        log(f"firmware for {soc}: {soc_run.image['text']} bytes of code and constants; SoC model {soc_run.library}")
    jobs = [(cfg, i, xy, h) for i, (xy, h) in enumerate((p, h) for p in POSITIONS for h in HEADINGS_DEG)]
    log(f"ALO experiment: {len(jobs)} positions × headings, {cfg.measures} measures per transmitter, "
        f"{cfg.spacing * 100:g} cm spacing, seed {cfg.seed}")
    start = time.perf_counter()
    results = {}
    cycles = skipped = 0
    with dask_client(scheduler, workers) as client:
        workers = len(client.scheduler_info()["workers"])
        calibration, cal_cycles = _calibration_run(client, cfg, fast_forward, log)
        cycles += cal_cycles[0]
        skipped += cal_cycles[1]
        if isinstance(calibration, str):
            log(f"no calibration: {calibration}; the calibrated estimator makes no fix")
            calibration = None
        futures = [client.submit(_solved_configuration, *job, fast_forward, calibration, soc_run, pure=False)
                   for job in jobs]
        # The files that do not depend on the results are made beside them (on a remote
        # cluster they would land on the workers' disks: then they are made here, after).
        side = []
        if scheduler is None:
            if trace:
                side.append(client.submit(write_trace, out, cfg, pure=False))
            side.append(client.submit(_write_hardware, out, params, pure=False))
        for n, future in enumerate(as_completed(futures), start=1):
            index, row, measures, records, info = future.result()
            results[index] = (row, measures, records)
            cycles += info["cycles"]
            skipped += info["skipped_cycles"]
            _progress(n, len(jobs), start)
        client.gather(side)
    if scheduler is not None:
        if trace:
            write_trace(out, cfg)
        _write_hardware(out, params)
    sim_seconds = time.perf_counter() - start

    table = [results[i][0] for i in sorted(results)]
    measures = [m for i in sorted(results) for m in results[i][1]]
    records = [results[i][2] for i in sorted(results)]
    print_table(table, (*SOLVERS, *SOC_SOLVERS), log)
    log(f"simulated {cycles / 1e6:.0f} M cycles of gateware ({skipped / max(1, cycles):.1%} of them jumped over "
        f"by the fast-forward) in {sim_seconds:.1f} s on {workers} Dask workers")
    write_outputs(out, table, measures, records, transmitters=TRANSMITTERS, headings_deg=HEADINGS_DEG)
    # The truth apart from the records: what `build.py track` reads holds none of it.
    (out / "truth.json").write_text(json.dumps({
        "configurations": [{"index": i, "position_m": list(xy), "heading_deg": h}
                           for i, (_, xy, h) in enumerate((j[1], j[2], j[3]) for j in jobs)],
        "injected": _injected(cfg)}, indent=1))
    (out / "installation.json").write_text(json.dumps(cfg.installation().as_dict(), indent=1))
    if calibration is not None:
        (out / "calibration.json").write_text(json.dumps(calibration.as_dict(), indent=1))
    if soc_run is not None:
        _write_firmware_report(out, soc_run, measures, log)
    return table


def _write_firmware_report(out, soc_run, measures, log):
    """``firmware.json``: the CPU's cycles, and whether every firmware fix equals the
    fixed-point one."""
    from .soc_demo import cycle_report
    key = lambda m: (tuple(m["position"]), m["heading_deg"], m["measure"])        # noqa: E731
    python = {key(m): m["integer"] for m in measures if m["solver"] == "fixed-point"}
    firmware = {key(m): m["integer"] for m in measures if m["solver"] == "firmware"}
    differ = [k for k in python if (python[k] and python[k][:3]) != (firmware.get(k) and firmware[k][:3])]
    report = {**cycle_report(soc_run, list(firmware.values())), "measures": len(python),
              "fixes_equal": len(python) - len(differ), "fixes_differ": [list(k) for k in differ]}
    (out / "firmware.json").write_text(json.dumps(report, indent=1))
    log(f"C firmware on {soc_run.cpu}: {report['fixes_equal']} of {report['measures']} fixes equal to the "
        f"fixed-point ones; {report.get('cycles_per_measure', {}).get('max', 0):.0f} cycles a measure at most "
        f"({report.get('share_of_burst_period', 0):.2%} of a 100 ms burst period)")


def _injected(cfg):
    """What the simulation put in (to compare with the fit, never used by it)."""
    delays = np.array([ch.delay_s for ch in cfg.channels()])
    return {"receiver_delays_s": (delays - delays[0]).tolist(), "transmitters_m": cfg.true_transmitters().tolist(),
            "speed_m_s": speed_of_sound(cfg.temperature_c), "spacing_m": cfg.spacing}


def _calibration_run(client, cfg, fast_forward, log):
    """Simulate the calibration run (the same gateware path and error budget as the test),
    fit the installation from its records and the poses as the installer measured them
    (each point's position and each heading off by the installer's errors,
    ``calibration_pose_error_m`` / ``_deg``, which the fit knows only as its prior,
    :data:`POSE_PRIOR`); return it and the cycles simulated (all, jumped over). The first
    ``cfg.known_points`` points are known; at the others the robot spins where nobody
    measured (position and headings unknown: fitted)."""
    one = dataclasses.replace(cfg, measures=1)
    poses = [(p, h) for p in CALIBRATION_POSITIONS for h in CALIBRATION_HEADINGS_DEG]
    futures = [client.submit(_configuration, one, 1000 + i, xy, h, fast_forward, pure=False)
               for i, (xy, h) in enumerate(poses)]
    installation = cfg.installation()
    c = installation.speed_m_s
    # What the installer wrote down: the true poses with a tape measure's and a turntable's errors.
    rng = np.random.default_rng([cfg.seed, 999])
    point_error = rng.normal(0, cfg.calibration_pose_error_m, (len(CALIBRATION_POSITIONS), 2))
    heading_error = rng.normal(0, np.radians(cfg.calibration_pose_error_deg), len(poses))
    dts, known, labels, rejected, covs, cycles, skipped = [], [], [], [], [], 0, 0
    for i, ((xy, h), future) in enumerate(zip(poses, futures)):
        _, records, info = future.result()
        cycles += info["cycles"]
        skipped += info["skipped_cycles"]
        point = i // len(CALIBRATION_HEADINGS_DEG)
        found = [m for m in track_measures(records, installation, "walkfree", noise=BELIEVED_NOISE)
                 if m.dt_s is not None]
        if not found:
            rejected.append(f"P{point + 1} at {h}°: no complete pair of bursts")
            continue
        measured = found[0].dt_s[None]
        covs.append(found[0].band_cov_s2)
        if point < cfg.known_points:
            pose = np.array([[xy[0] + point_error[point, 0], xy[1] + point_error[point, 1],
                              np.radians(h) + heading_error[i]]])
            # The pose is known: whole periods are whatever brings a difference nearest to
            # the believed geometry's (the systematic budget is a few µs, a period 25).
            model = arrival_differences(pose[:, :2], pose[:, 2], TRANSMITTERS, cfg.spacing, c)
            measured = measured - CARRIER_PERIOD * np.round((measured - model) / CARRIER_PERIOD)
        else:
            pose = np.full((1, 3), np.nan)
        dts.append(measured)
        known.append(pose[0])
        labels.append(f"P{point + 1}")
    if not dts:
        return "the calibration run gave no complete measure: " + "; ".join(rejected), (cycles, skipped)
    dts, known = np.concatenate(dts), np.array(known)
    # Each measure weighed by its own differences' covariance, from its edges: the ring-up
    # fit's, with the receivers' noise band-limited by their resonance (a channel's edges
    # move together: sw.ringup.RingUpFit.band_cov_s2), scaled up where the edges scatter
    # more than the noise believed (sw.track.measures). On the demo's calibration runs the
    # differences scatter 0.8-1.2 times it (seed 1; --noise 0.03 with and without --gains
    # 0.5 1.0 1.5, seed 3): a weak receiver's measures weigh less, and a measure is an
    # outlier beyond 5 of its own standard deviations.
    covs = np.array(covs)
    median_sigma_s = float(np.median(np.sqrt(np.diagonal(covs, axis1=1, axis2=2))))      # (for the log)
    options = dict(points=labels, spacing=cfg.spacing, speed=c, fit_speed=cfg.fit_speed, cov_s2=covs,
                   transmitter_sigma_m=cfg.transmitter_sigma_m, pose_sigma=POSE_PRIOR,
                   speed_sigma_m_s=speed_of_sound(cfg.temperature_c + THERMOMETER_C) - c)
    try:
        calibration = calibrate(dts, known, TRANSMITTERS, **options)
    except CalibrationError as error:
        return str(error) + ("" if not rejected else f" ({'; '.join(rejected)})"), (cycles, skipped)
    unknown = np.isnan(known[:, 0])
    if unknown.any():
        # Whole periods at the unknown poses: from the four differences' redundancy, on the
        # installation as first fitted (without its systematic budget the right periods fit
        # within tens of micrometres), then fitted again.
        geometry = (calibration.transmitters_m, calibration.spacing_m, calibration.speed_m_s)
        fixed, _, _ = resolve_periods(apply_delays(dts[unknown], calibration), lambda d: exact(d, *geometry),
                                      lambda d, p, h: residual_m(d, p, h, *geometry),
                                      tolerance=cfg.period_tolerance_m)
        dts[unknown] = fixed + (dts[unknown] - apply_delays(dts[unknown], calibration))
        calibration = calibrate(dts, known, TRANSMITTERS, **options)
    truth = _injected(cfg)
    log(f"calibration from {calibration.poses} measures at {len(CALIBRATION_POSITIONS)} points, "
        f"{cfg.known_points} known to {POSE_PRIOR[0] * 1e3:g} mm and {np.degrees(POSE_PRIOR[1]):g}° "
        f"(residual {calibration.residual_rms_s * 1e9:.0f} ns RMS, against {calibration.baseline_rms_s * 1e9:.0f} ns "
        f"for the installation as believed"
        + (f"; {len(rejected)} poses without a measure: {'; '.join(rejected)}" if rejected else "")
        + f"; each measure weighed by its differences' covariance from its edges: {median_sigma_s * 1e9:.0f} ns "
          f"the median standard deviation):")
    for index, why in calibration.rejected:
        log(f"  measure {labels[index]} #{index} left out: {why}")
    if not calibration.residual_rms_s < calibration.baseline_rms_s:
        log("  warning: the calibration fits its own measures no better than the installation as believed: "
            "its fixes will not be better than the uncalibrated ones")
    log("  receiver delays (ns, less receiver 1's): fitted " + ", ".join(
        f"{d * 1e9:+.1f} ± {calibration.uncertainty[f'delay_{k + 2}'] * 1e9:.1f}"
        for k, d in enumerate(calibration.receiver_delays_s[1:])) + "; injected " + ", ".join(
        f"{d * 1e9:+.1f}" for d in truth["receiver_delays_s"][1:]))
    if cfg.fit_speed:
        log(f"  speed of sound (m/s): fitted {calibration.speed_m_s:.3f} ± {calibration.uncertainty['speed']:.3f}; "
            f"in the air {truth['speed_m_s']:.3f}")
    for t, (fit, true) in enumerate(zip(calibration.transmitters_m, truth["transmitters_m"])):
        sigma = [calibration.uncertainty[f"tx{t + 1}_{a}"] for a in "xyz"]
        log(f"  Tx{t + 1} (m): fitted " + ", ".join(f"{v:.4f} ± {u:.4f}" for v, u in zip(fit, sigma)) + "; injected "
            + ", ".join(f"{v:.4f}" for v in true))
    for label, xy in calibration.points_m.items():
        true = CALIBRATION_POSITIONS[int(label[1:]) - 1]
        log(f"  unknown point {label} (m): fitted {xy[0]:.4f}, {xy[1]:.4f}; true {true[0]:.4f}, {true[1]:.4f}")
    return calibration, (cycles, skipped)


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def write_trace(out, cfg):
    """A VCD of every signal (and a GTKWave save file) of one measure, simulated by
    Verilator cycle by cycle: the emission is placed so that the burst arrives 0.3 ms into
    the trace."""
    rx = receiver_positions(np.array(POSITIONS[0]), 0.0, cfg.spacing)
    tx = cfg.true_transmitters()[0]
    c = speed_of_sound(cfg.temperature_c)
    flight = np.linalg.norm(tx - rx[0]) / c
    w = synthesize([Emission(3e-4 - flight, tuple(tx), PULSES[0], q=cfg.transmitter_qs()[0])], rx, cfg.channels(),
                   room=None, temperature_c=cfg.temperature_c, rng=np.random.default_rng(cfg.seed),
                   transducer=cfg.transducer())
    params = ReceiveParams(clk_freq=cfg.clk_freq, channels=3)
    capture(w, params=params, settings=CaptureSettings(window_s=3e-4, guard_s=3e-4), backend="verilator",
            vcd=Path(out) / "measure.vcd")
