"""`build.py bench`: speed, cost and accuracy figures, measured in one run.

Timings are wall-clock minimum and median of repeated runs; comparisons are ratios taken
within the same run, so a busy machine shifts both sides alike.
"""

import math
import platform
import statistics
import time

import numpy as np

from hdl.params import ReceiveParams
from sim.capture import CaptureSettings, capture
from sim.scenarios import SCENARIOS
from sw.alo import arrival_differences, closed_form
from sw.alo_exact import exact
from sw.bounds import alo_crlb, tdoa_crlb, toa_crlb
from sw.error_analysis import error_map
from sw.multilateration import tdoa_least_squares, tdoa_three_collinear, toa_least_squares, toa_two_sensors
from sw.sound import speed_of_sound


__all__ = ["run_bench", "robustness", "ROBUSTNESS", "PARTS"]

TX = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])


def _timed(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def _bare_verilator_rate(cycles, reset=False):
    """Cycles/s of the Verilated peripheral (default map, 50 MHz) clocked with no input
    events and no bus access: the generated Verilog's own speed, as the Verilator backend
    builds it (without a reset: ``sim.verilator._without_reset``), or with the reset port
    ``build.py verilog`` writes, held low."""
    from sim.verilator import VerilatedPeripheral, build_library
    from soc.regmap import RegisterMap

    regmap = RegisterMap()
    model = VerilatedPeripheral(build_library(regmap, reset=reset), regmap.params.channels)
    try:
        model.run(1000)                    # out of reset, caches warm
        start = time.perf_counter()
        model.run(1000 + cycles)
        return cycles / (time.perf_counter() - start)
    finally:
        model.close()


def _simulation(quick, log):
    out = {}
    w = SCENARIOS["async-bench"].waveform()
    params = ReceiveParams(clk_freq=2e6, channels=3)    # Amaranth is slow: a 2 MHz clock
    settings = CaptureSettings(guard_s=0.002, window_s=0.002)
    rates = {}
    for backend in ("amaranth", "verilator"):
        records, info = capture(w, params=params, settings=settings, backend=backend)
        rates[backend] = info["cycles"] / info["seconds"]
        out[f"sim_{backend}_cycles_per_s"] = rates[backend]
        out["bus_cycles_per_measure"] = info["bus_cycles"] / max(1, info["records"])
    out["sim_verilator_over_amaranth"] = rates["verilator"] / rates["amaranth"]
    out["sim_verilator_bare_cycles_per_s"] = _bare_verilator_rate(2_000_000 if quick else 20_000_000)
    out["verilog_with_reset_bare_cycles_per_s"] = _bare_verilator_rate(2_000_000 if quick else 20_000_000, reset=True)
    # Seconds per simulated ALO measure at 50 MHz (a Tx1 + Tx2 pair, 200 ms of signal),
    # with the fast-forward and cycle by cycle (the waveform synthesized once).
    scenario = SCENARIOS["alo-room"]
    wave = scenario.waveform()
    for ff, name in ((True, "seconds_per_alo_measure_pair_verilator"),
                     (False, "seconds_per_alo_measure_pair_verilator_no_fast_forward")):
        best, out[name] = _timed(lambda: capture(wave, settings=CaptureSettings(), backend="verilator",
                                                 fast_forward=ff), 1 if quick else 3)
    median = out["seconds_per_alo_measure_pair_verilator"]
    out["alo_measure_pair_fast_forward_speedup"] = out["seconds_per_alo_measure_pair_verilator_no_fast_forward"] / median
    log(f"  simulation: Amaranth {rates['amaranth']:.3g} cycles/s, Verilator {rates['verilator']:.3g} cycles/s "
        f"(bare clock loop of the generated Verilog: {out['sim_verilator_bare_cycles_per_s']:.3g}; "
        f"with the reset port of build.py verilog: {out['verilog_with_reset_bare_cycles_per_s']:.3g}) "
        f"(× {out['sim_verilator_over_amaranth']:.0f}); an ALO measure pair {median:.3f} s "
        f"({out['alo_measure_pair_fast_forward_speedup']:.0f} × faster than cycle by cycle); "
        f"{out['bus_cycles_per_measure']:.0f} bus cycles per record")
    return out


def _math(quick, log):
    out = {}
    c = speed_of_sound(20.0)
    rng = np.random.default_rng(0)
    sizes = (10**3, 10**4) if quick else (10**3, 10**6)
    for n in sizes:
        xy = np.stack([rng.uniform(-1, 3.4, n), rng.uniform(-3, 3, n)], axis=1)
        heading = rng.uniform(-np.pi, np.pi, n)
        dt = arrival_differences(xy, heading, TX, 0.03, c)
        rx = np.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]])
        pts = np.stack([rng.uniform(-0.1, 0.7, n), rng.uniform(0.2, 0.8, n)], axis=1)
        t = np.linalg.norm(pts[:, None] - rx[None], axis=-1) / c
        repeat = 3 if n <= 10**4 else 1
        for name, fn in (("closed_form", lambda: closed_form(dt, TX, 0.03, c)),
                         ("exact", lambda: exact(dt, TX, 0.03, c)),
                         ("toa_ls", lambda: toa_least_squares(t, rx, c)),
                         ("tdoa_ls", lambda: tdoa_least_squares(t + 0.1, rx, c))):
            best, _ = _timed(fn, repeat)
            out[f"fixes_per_s_{name}_{n}"] = n / best
        out[f"exact_over_closed_form_cost_{n}"] = out[f"fixes_per_s_closed_form_{n}"] / out[f"fixes_per_s_exact_{n}"]
        log(f"  math, {n} fixes: " + ", ".join(f"{k} {out[f'fixes_per_s_{k}_{n}']:.3g}/s"
                                               for k in ("closed_form", "exact", "toa_ls", "tdoa_ls"))
            + f"; exact costs × {out[f'exact_over_closed_form_cost_{n}']:.1f}")
    return out


def _accuracy(quick, log):
    out = {}
    c = speed_of_sound(20.0)
    rng = np.random.default_rng(1)
    trials = 300 if quick else 3000
    for sigma in (20e-9, 100e-9, 500e-9):
        tag = f"{round(sigma * 1e9)}ns"
        # ALO room at (1.0, 1.0), heading 0.3 rad, 3 cm.
        p, psi = np.array([1.0, 1.0]), 0.3
        dt = arrival_differences(np.tile(p, (trials, 1)), np.full(trials, psi), TX, 0.03, c)
        noise = rng.normal(0, sigma, (trials, 2, 3))
        noisy = dt + noise[..., 1:] - noise[..., :1]
        bound = alo_crlb(p, psi, TX, 0.03, sigma, c)[0][0]
        for name, fn in (("closed_form", closed_form), ("exact", exact)):
            xy, _, _ = fn(noisy, TX, 0.03, c)
            rmse = math.sqrt(np.nanmean(np.sum((xy - p) ** 2, axis=1)))
            out[f"alo_{name}_rmse_over_crlb_{tag}"] = rmse / bound
        # Seed 000 benches (SYSTEM.md §2), the object at (0.30, 0.50) m.
        q = np.array([0.3, 0.5])
        sync = np.array([[0.0, 0.0], [0.60, 0.0]])
        asyn = np.array([[0.0, 0.0], [0.30, 0.0], [0.60, 0.0]])
        t_sync = np.linalg.norm(q - sync, axis=1) / c + rng.normal(0, sigma, (trials, 2))
        t_async = np.linalg.norm(q - asyn, axis=1) / c + 0.01 + rng.normal(0, sigma, (trials, 3))
        for name, xy, bound in (
                ("toa_closed_form", toa_two_sensors(t_sync, sync, c)[0], toa_crlb(q, sync, sigma, c)),
                ("toa_ls", toa_least_squares(t_sync, sync, c)[0], toa_crlb(q, sync, sigma, c)),
                ("tdoa_closed_form", tdoa_three_collinear(t_async, asyn, c)[0], tdoa_crlb(q, asyn, sigma, c)),
                ("tdoa_ls", tdoa_least_squares(t_async, asyn, c)[0], tdoa_crlb(q, asyn, sigma, c))):
            rmse = math.sqrt(np.nanmean(np.sum((xy - q) ** 2, axis=1)))
            out[f"{name}_rmse_over_crlb_{tag}"] = rmse / bound
        log(f"  accuracy at {tag}: ALO closed form {out[f'alo_closed_form_rmse_over_crlb_{tag}']:.2f}× CRLB, "
            f"exact {out[f'alo_exact_rmse_over_crlb_{tag}']:.2f}×; TOA closed form / LS "
            f"{out[f'toa_closed_form_rmse_over_crlb_{tag}']:.2f}× / {out[f'toa_ls_rmse_over_crlb_{tag}']:.2f}×, "
            f"TDOA closed form / LS {out[f'tdoa_closed_form_rmse_over_crlb_{tag}']:.2f}× / "
            f"{out[f'tdoa_ls_rmse_over_crlb_{tag}']:.2f}×")
    # The paper's error budget (mismatch ±500 ns, 4.2 cm tilt, spherical waves) over the area.
    from sw.bounds import grid
    _, _, pts = grid((-1.0, 3.4), (-3.0, 3.0), 0.4 if quick else 0.1)
    paper = float(np.nanmean(error_map(pts, TX, 0.03, c, "total", "closed-form")))
    best = float(np.nanmean(error_map(pts, TX, 0.03, c, "total", "exact")))
    out.update(budget_mean_error_closed_form_m=paper, budget_mean_error_exact_m=best,
               budget_closed_form_over_exact=paper / best)
    log(f"  error budget at 3 cm: closed form {paper * 100:.2f} cm mean, exact {best * 100:.2f} cm "
        f"(× {paper / best:.2f})")
    return out


def _walkfree(quick, log):
    """Arrival-difference error against the physics' ground truth, first rising edge
    against walk-free (sw.walkfree's weighted centres and sw.ringup's fit, on the records'
    edges), over receiver gains and comparator noise, through the gateware (Verilator) and
    the firmware model as in the demo; how often a difference is a period or more off (a
    slip), and how often after the periods of the fit's differences are chosen from both
    transmitters' four (sw.tracking.resolve_periods)."""
    from sim.physics import Q_RX, Channel, Emission, synthesize
    from sw.alo import receiver_positions
    from sw.alo_exact import residual_m
    from sw.tracking import resolve_periods
    from sw.ringup import fit_ringup
    from sw.walkfree import walkfree_arrival
    out = {}
    c = speed_of_sound(20.0)
    period = 25e-6
    params = ReceiveParams(clk_freq=50e6, channels=3)
    rx = receiver_positions(np.array([1.0, 1.0]), 0.3, 0.03)
    true_dt = arrival_differences(np.array([[1.0, 1.0]]), np.array([0.3]), TX, 0.03, c)[0]
    trials = 3 if quick else 20
    rng = np.random.default_rng(2)
    for noise in ((0.01,) if quick else (0.005, 0.01, 0.02)):
        for gain in ((0.5, 2.0) if quick else (0.3, 0.5, 1.0, 2.0, 3.0)):
            tag = f"gain{gain:g}_noise{noise:g}"
            first, walk, fitted, bound, measures = [], [], [], [], []
            for _ in range(trials):
                chans = [Channel(gain=g, noise=noise, q=Q_RX * (1 + rng.uniform(-0.15, 0.15)))
                         for g in (1.0, gain, 1.0)]
                w = synthesize([Emission(0.0005, tuple(TX[0]), 8), Emission(0.0505, tuple(TX[1]), 8)], rx, chans,
                               room=None, rng=rng)
                records, _ = capture(w, params=params, settings=CaptureSettings(), backend="verilator")
                dt = np.full((2, 2), np.nan)
                for r in records:
                    t = int(r.t_first_s > 0.03)
                    truth = np.array(w.truth["emissions"][t]["arrival_with_delay_s"])
                    if not r.complete:
                        continue
                    a = np.array([walkfree_arrival(e) for e in r.pulse_edges_s])
                    # The noise in threshold units (Channel's 0.1), never below the clock's quantum.
                    fit = fit_ringup(r.pulse_edges_s, burst_s=8 * period, noise=max(noise / 0.1, 0.01))
                    f, cov = fit.arrivals_s, fit.arrivals_cov_s2
                    bound.append(cov[1, 1] + cov[0, 0] - 2 * cov[1, 0])
                    first.append(r.arrivals_s[1] - (truth[1] - truth[0]))
                    walk.append(a[1] - a[0] - (truth[1] - truth[0]))
                    fitted.append(f[1] - f[0] - (truth[1] - truth[0]))
                    dt[t] = f[1:] - f[0]
                measures.append(dt)
            first, walk, fitted = np.array(first), np.array(walk), np.array(fitted)
            slipped = lambda e: float(np.mean(np.abs(e) >= period / 2)) if len(e) else math.nan    # noqa: E731
            within = lambda e: float(np.sqrt(np.mean((e - period * np.round(e / period)) ** 2))) \
                if len(e) else math.nan                                                          # noqa: E731
            out[f"first_edge_rmse_s_{tag}"], out[f"walkfree_rmse_s_{tag}"] = within(first), within(walk)
            out[f"ringup_rmse_s_{tag}"], out[f"ringup_slip_rate_{tag}"] = within(fitted), slipped(fitted)
            # The model's Cramér–Rao bound on the difference, from each fit's Jacobian.
            out[f"ringup_rmse_over_bound_{tag}"] = within(fitted) / float(np.sqrt(np.mean(bound))) \
                if bound else math.nan
            out[f"first_edge_slip_rate_{tag}"], out[f"walkfree_slip_rate_{tag}"] = slipped(first), slipped(walk)
            dts = np.array(measures)
            dts = dts[np.all(np.isfinite(dts.reshape(len(dts), -1)), axis=1)]
            if len(dts):
                fixed, _, status = resolve_periods(dts, lambda d: exact(d, TX, 0.03, c),
                                                   lambda d, xy, h: residual_m(d, xy, h, TX, 0.03, c))
                resolved = status != "unresolved"
                wrong = resolved & np.any(np.abs(fixed - true_dt) >= period / 2, axis=(1, 2))
                out[f"walkfree_resolved_rate_{tag}"] = float(resolved.mean())
                out[f"walkfree_wrong_after_resolution_rate_{tag}"] = float(wrong.mean())
            else:
                out[f"walkfree_resolved_rate_{tag}"] = out[f"walkfree_wrong_after_resolution_rate_{tag}"] = math.nan
            log(f"  gain {gain:g}, noise {noise:g}: difference RMSE (modulo periods) first edge "
                f"{out[f'first_edge_rmse_s_{tag}'] * 1e9:.0f} ns, "
                f"walk-free {out[f'walkfree_rmse_s_{tag}'] * 1e9:.0f} ns, "
                f"ring-up fit {out[f'ringup_rmse_s_{tag}'] * 1e9:.0f} ns "
                f"({out[f'ringup_rmse_over_bound_{tag}']:.2f} × its bound); "
                f"a period off {out[f'first_edge_slip_rate_{tag}']:.0%} / {out[f'walkfree_slip_rate_{tag}']:.0%} / "
                f"{out[f'ringup_slip_rate_{tag}']:.0%}; "
                f"periods resolved from the four differences {out[f'walkfree_resolved_rate_{tag}']:.0%}, "
                f"wrong {out[f'walkfree_wrong_after_resolution_rate_{tag}']:.0%}")
    return out


def _hardware(quick, log):
    from boards import build_tree, synthesize
    import tempfile
    out = {}
    for family in ("xc3sa", "xc6s", "ice40"):
        r = synthesize(family, "receiver")
        out[f"receiver_{family}_luts"] = r["luts"]
        out[f"receiver_{family}_ffs"] = r["ffs"]
    with tempfile.TemporaryDirectory() as tmp:
        report = build_tree("icebreaker", tmp, build=True)
    out["receiver_ice40_fmax_mhz"] = report["receiver"]["fmax_mhz"]
    out["beacon_ice40_fmax_mhz"] = report["beacon"]["fmax_mhz"]
    log("  hardware: receiver " + ", ".join(f"{f} {out[f'receiver_{f}_luts']} LUTs / {out[f'receiver_{f}_ffs']} FFs"
                                          for f in ("xc3sa", "xc6s", "ice40"))
        + f"; iCE40 fmax {out['receiver_ice40_fmax_mhz']:.1f} MHz")
    return out


def _firmware(quick, log):
    """The C firmware on the simulated SoC (Verilator): CPU cycles to read a record and to
    compute a fix, the fixes per second that leaves at 50 MHz, and the SoC's simulation
    speed. Ideal bursts (:func:`sim.waveform.square_bursts`) every 5 ms, Tx1 and Tx2 in
    turn, three receivers a few µs apart: the ALO path's cost does not depend on the
    physics."""
    import tempfile
    from sw.installation import TRANSMITTERS
    from hdl.params import ReceiveParams
    from hdl.settings import Settings
    from sim.verilator.soc import build_soc_library, parse_output, run_soc
    from sim.waveform import square_bursts
    from soc.firmware import FirmwareConfig, build_firmware_fitted
    from soc.soc import uart_divisor
    from sw.fixed_point import FixedConfig
    from sw.sound import SPEED_20C

    params = ReceiveParams()
    alo = FixedConfig(params.clk_freq, SPEED_20C, 0.03, tuple(map(tuple, TRANSMITTERS)))
    period, measures = 0.005, 1 if quick else 3
    bursts = 2 * measures
    t0 = 0.002 + period * np.arange(bursts) + 1e-3
    waveform = square_bursts(t0[:, None] + np.array([0.0, 3e-6, -2e-6]), pulses=4)
    out = {}
    for cpu in ("serv",) if quick else ("serv", "picorv32"):
        cfg = FirmwareConfig(alo, 0.002, period, settings=Settings(window_s=1e-3, guard_s=1e-3))
        with tempfile.TemporaryDirectory() as tmp:
            image, cfg = build_firmware_fitted(tmp, cfg, cpu)
            words = image.words
        library = build_soc_library(cfg.regmap, words, cpu=cpu, ram_bytes=cfg.ram_bytes)
        start, info = time.perf_counter(), {}
        text = run_soc(library, waveform, 3, params.clk_freq, uart_divisor(params.clk_freq, 115200),
                       waveform.duration_s, fixes=measures, info=info)
        seconds = time.perf_counter() - start
        fixes = [f for f in parse_output(text)["fixes"].values() if f is not None]
        if len(fixes) != measures:
            raise RuntimeError(f"the firmware on {cpu} printed {len(fixes)} fixes of {measures}: {text[-500:]!r}")
        read = max(f[3] for f in fixes) / 2
        fix = max(f[4] for f in fixes)
        out[f"firmware_{cpu}_text_bytes"] = image.text
        out[f"firmware_{cpu}_cycles_per_record"] = read
        out[f"firmware_{cpu}_cycles_per_fix"] = fix
        out[f"firmware_{cpu}_fixes_per_s_at_50mhz"] = params.clk_freq / (2 * read + fix)
        out[f"soc_{cpu}_verilator_cycles_per_s"] = info["cycles"] / seconds
        log(f"  firmware on {cpu}: {image.text} B, {read:.0f} cycles a record, {fix:.3g} a fix: "
            f"{out[f'firmware_{cpu}_fixes_per_s_at_50mhz']:.1f} fixes/s at 50 MHz; SoC simulated at "
            f"{out[f'soc_{cpu}_verilator_cycles_per_s']:.3g} cycles/s")
    return out


# The peak is the process's own high-water mark (VmHWM: ru_maxrss would carry the parent's
# from before the exec on Linux).
_PEAK = """
import re, resource, sys, time
sys.path.insert(0, {root!r})
start = time.perf_counter()
{body}
seconds = time.perf_counter() - start
try:
    peak = int(re.search(r"VmHWM:\\s*(\\d+) kB", open("/proc/self/status").read())[1]) / 1024
except OSError:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(seconds, peak)
"""


def _in_a_process(body):
    """(seconds, peak resident MB) of ``body`` run in a fresh Python (imports included)."""
    import subprocess
    import sys
    from pathlib import Path
    code = _PEAK.format(root=str(Path(__file__).resolve().parent.parent), body=body)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    seconds, peak = run.stdout.split()[-2:]
    return float(seconds), float(peak)


def _inputs(quick, log):
    """Big recordings and tables read in one pass: a VCD of three carrier-rate channels
    (every line an edge, the densest a comparator recording gets), a sampled CSV, and
    `locate` rows; time and peak memory of each, in its own process."""
    import tempfile
    from pathlib import Path
    out = {}
    vcd_mb, csv_rows, locate_rows = (2, 10**4, 10**4) if quick else (200, 10**6, 10**6)
    with tempfile.TemporaryDirectory() as tmp:
        vcd, csv_path, rows = Path(tmp) / "big.vcd", Path(tmp) / "big.csv", Path(tmp) / "rows.csv"
        with open(vcd, "w") as f:
            f.write("$timescale 1 ns $end\n$scope module top $end\n$var wire 1 ! rx0 $end\n"
                    "$var wire 1 \" rx1 $end\n$var wire 1 # rx2 $end\n$upscope $end\n$enddefinitions $end\n")
            k = 0
            while f.tell() < vcd_mb * 1e6:
                f.write("".join(f"#{12500 * j}\n1!\n0\"\n1#\n#{12500 * j + 6250}\n0!\n1\"\n0#\n"
                                for j in range(k, k + 10000)))
                k += 10000
        with open(csv_path, "w") as f:
            f.write("Time [s],rx0,rx1,rx2\n")
            f.write("".join(f"{j * 1e-7:.7f},{(j // 125) % 2},{((j + 10) // 125) % 2},{((j + 25) // 125) % 2}\n"
                            for j in range(csv_rows)))
        rng = np.random.default_rng(1)
        xy = np.c_[rng.uniform(0.3, 2.1, locate_rows), rng.uniform(0.3, 2.1, locate_rows)]
        dt = arrival_differences(xy, rng.uniform(0, 2 * np.pi, locate_rows), TX, 0.03, 343.2)
        with open(rows, "w") as f:
            f.write("tx1_dt2_s,tx1_dt3_s,tx2_dt2_s,tx2_dt3_s\n")
            np.savetxt(f, dt.reshape(locate_rows, 4), delimiter=",", fmt="%.9g")
        out["input_vcd_mb"] = vcd.stat().st_size / 1e6
        out["input_vcd_seconds"], out["input_vcd_peak_mb"] = _in_a_process(
            f"from sim.formats import read_waveform\nread_waveform({str(vcd)!r})")
        out["input_csv_rows"] = csv_rows
        out["input_csv_seconds"], out["input_csv_peak_mb"] = _in_a_process(
            f"from sim.formats import read_waveform\nread_waveform({str(csv_path)!r})")
        out["locate_rows"] = locate_rows
        out["locate_alo_seconds"], out["locate_alo_peak_mb"] = _in_a_process(
            "import runpy, io, contextlib\n"
            f"sys.argv = ['build.py', 'locate', '--method', 'alo', {str(rows)!r}]\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
            f"    runpy.run_path({str(Path(__file__).resolve().parent.parent / 'build.py')!r}, run_name='__main__')")
    log(f"  inputs: {out['input_vcd_mb']:.0f} MB VCD {out['input_vcd_seconds']:.1f} s / {out['input_vcd_peak_mb']:.0f} MB peak; "
        f"{csv_rows} CSV rows {out['input_csv_seconds']:.1f} s / {out['input_csv_peak_mb']:.0f} MB; "
        f"locate (ALO) {locate_rows} rows {out['locate_alo_seconds']:.1f} s / {out['locate_alo_peak_mb']:.0f} MB")
    return out


def _demo(quick, log):
    """`build.py demo` (default and --full) wall time as a user runs it (a fresh process:
    Dask's start, the caches warm from a run before), and the default one with
    --no-fast-forward: its table must be the same."""
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    if quick:
        return {}
    root = Path(__file__).resolve().parents[1]
    out, tables = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        def demo(name, *options):
            start = time.perf_counter()
            run = subprocess.run([sys.executable, str(root / "build.py"), "demo", "--json", "--out",
                                  str(Path(tmp) / name), *options], capture_output=True, text=True)
            if run.returncode:
                raise RuntimeError(f"build.py demo {' '.join(options)} failed:\n{run.stderr[-3000:]}")
            tables[name] = json.loads(run.stdout)
            return time.perf_counter() - start
        demo("warm")                  # compiles what the sources need, once
        out["demo_seconds"] = demo("default")
        out["demo_full_seconds"] = demo("full", "--full")
        out["demo_no_fast_forward_seconds"] = demo("slow", "--no-fast-forward")
    if tables["slow"] != tables["default"]:
        raise RuntimeError("the demo's table differs with and without the fast-forward")
    out["demo_fast_forward_speedup"] = out["demo_no_fast_forward_seconds"] / out["demo_seconds"]
    log(f"  demo: {out['demo_seconds']:.1f} s, --full {out['demo_full_seconds']:.1f} s; "
        f"--no-fast-forward {out['demo_no_fast_forward_seconds']:.1f} s (× {out['demo_fast_forward_speedup']:.1f}, "
        f"the same table)")
    return out


#: The robustness cases (issue 32): DemoConfig fields changed from the default.
ROBUSTNESS = {
    "default": {},
    "noise 0.03": {"noise": 0.03},
    "noise 0.03, 5 pulses required": {"noise": 0.03, "pulses": 5},
    "gains 0.5 1.0 1.5": {"gains": (0.5, 1.0, 1.5)},
    "noise 0.03, gains 0.5 1.0 1.5": {"noise": 0.03, "gains": (0.5, 1.0, 1.5)},
    "beam 40°": {"beam_deg": 40.0},
    "2 °C warmer at the test": {"temperature_change_c": 2.0},
    "calibration poses off 3 mm / 0.3°": {"calibration_pose_error_m": 0.003, "calibration_pose_error_deg": 0.3},
}


def robustness(seeds=(1, 2, 3), cases=None, *, workers=None, log=print):
    """The walk-free and calibrated estimators of `build.py demo` under each case of
    :data:`ROBUSTNESS` and seed: mean and median error, heading error, coverage (measures
    fixed of those made) and rows with a fix, from :func:`experiment.report.summarize`.
    Returns ``{case: {seed: {estimator: summary}}}``."""
    import dataclasses
    import tempfile

    from .demo import DemoConfig, run_demo
    from .report import summarize

    out = {}
    for case in cases or ROBUSTNESS:
        out[case] = {}
        for seed in seeds:
            cfg = dataclasses.replace(DemoConfig(seed=seed), **ROBUSTNESS[case])
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    table = run_demo(tmp, cfg, workers=workers, trace=False, log=lambda *a: None)
                except Exception as error:          # a case the system cannot calibrate at all: say so
                    out[case][seed] = {"error": f"{type(error).__name__}: {error}"}
                    log(f"  {case}, seed {seed}: {out[case][seed]['error']}")
                    continue
            out[case][seed] = {s: summarize(table, s) for s in ("walkfree", "calibrated")}
            log(f"  {case}, seed {seed}: " + "; ".join(
                f"{s} {v['mean_cm']:.2f} cm mean, {v['median_cm']:.2f} median, {v['heading_deg']:.2f}°, "
                f"{v['fixed']}/{v['measures']} fixed" for s, v in out[case][seed].items()))
    return out


def _robustness(quick, log):
    if quick:
        return {}
    log("robustness (build.py demo per case and seed):")
    figures = {}
    for case, seeds in robustness(log=log).items():
        for seed, result in seeds.items():
            for estimator, summary in result.items():
                if estimator == "error":
                    figures[f"robustness[{case}][{seed}]_error"] = summary
                    continue
                for key in ("mean_cm", "median_cm", "heading_deg", "coverage"):
                    figures[f"robustness[{case}][{seed}]_{estimator}_{key}"] = summary[key]
    return figures


def run_bench(*, quick=False, log=print, parts=None):
    """Measure everything (or the ``parts`` named, of :data:`PARTS`); return a flat dict of figures."""
    log(f"bench on {platform.node()} ({platform.machine()}, {platform.python_version()}), "
        f"{'quick' if quick else 'full'} mode")
    start = time.perf_counter()
    figures = {}
    for name, part in PARTS.items():
        if parts is None or name in parts:
            figures.update(part(quick, log))
    figures["bench_seconds"] = time.perf_counter() - start
    log(f"done in {figures['bench_seconds']:.1f} s")
    return figures


#: The bench's parts, in order (`build.py bench --part NAME` runs the ones named).
PARTS = {"simulation": _simulation, "math": _math, "accuracy": _accuracy, "walkfree": _walkfree,
         "hardware": _hardware, "firmware": _firmware, "inputs": _inputs, "demo": _demo, "robustness": _robustness}

