#!/usr/bin/env python3
"""The project's command line: `python build.py SUBCOMMAND --help` tells each one's options."""

import argparse
import json
import os
import sys
from pathlib import Path


BUILD = Path(__file__).resolve().parent / "build"


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, not {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, not {text!r}")
    return value


def _frequency(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frequency in hertz, not {text!r}") from None
    return value


def _regmap(args):
    from hdl.params import ReceiveParams
    from soc.firmware import RAM_MAX_BYTES
    from soc.regmap import RegisterMap
    regmap = RegisterMap(ReceiveParams(clk_freq=args.clk_freq, channels=args.channels), ring_depth=args.ring_depth)
    if regmap.ring_bytes > RAM_MAX_BYTES:
        print(f"build.py {args.command}: note: the {regmap.ring_depth}-record ring takes {regmap.ring_bytes // 1024} KiB "
              f"of block RAM, more than any listed device holds (the largest, the Atlys board's XC6SLX45, has "
              f"{RAM_MAX_BYTES // 1024} KiB)", file=sys.stderr)
    return regmap


def cmd_verilog(args):
    from boards import write_soc_verilog, write_verilog

    regmap = _regmap(args)
    _output_dir("-o", args.output)
    if args.soc:
        path = write_soc_verilog(regmap, args.output, args.soc)
        print(f"wrote {path}, the {args.soc} core's Verilog beside it and its firmware in "
              f"{Path(args.output) / 'firmware'}")
        return
    path = write_verilog(regmap, args.output)
    p = regmap.params
    print(f"wrote {path} ({p.channels} channels, {p.clk_freq:g} Hz clock, "
          f"{regmap.ring_depth}-record ring)")


def cmd_regmap(args):
    from soc.export import export

    text = export(_regmap(args), args.format)
    if args.output:
        _output_file("-o", args.output)
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        try:
            Path(args.output).write_text(text)
        except OSError as error:                 # a full disk, /dev/full: name the file
            raise OSError(error.errno, error.strerror, args.output) from None
    else:
        sys.stdout.write(text)


def _point(dims):
    def parse(text):
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated metres, not {text!r} (the FILE goes "
                                             f"before the options that take several points, or after a --)") from None
        if len(values) not in dims:
            raise argparse.ArgumentTypeError(
                f"expected {' or '.join(map(str, dims))} comma-separated coordinates, not {text!r}")
        return values
    return parse


def cmd_firmware(args):
    import json

    from experiment.demo import DemoConfig
    from sw.installation import TRANSMITTERS
    from soc.firmware import FirmwareConfig, build_firmware
    from sw.fixed_point import FixedConfig
    from sw.sound import speed_of_sound

    regmap = _regmap(args)
    _output_dir("-o", args.output)
    demo = DemoConfig()
    tx = args.transmitters or TRANSMITTERS
    alo = FixedConfig(regmap.params.clk_freq, speed_of_sound(args.temperature), args.spacing,
                      tuple(map(tuple, tx)))
    cfg = FirmwareConfig(alo, first_burst_s=args.first_burst,
                         burst_period_s=demo.schedule_s if args.schedule is None else args.schedule,
                         regmap=regmap, ram_bytes=args.ram)
    image = build_firmware(args.output, cfg, args.cpu)
    (Path(args.output) / "firmware.json").write_text(json.dumps(image.as_dict(), indent=1) + "\n")
    print(f"wrote {image.elf}, {image.bin.name} and {image.hex.name} for {args.cpu}: "
          f"{image.text} B code and constants, {image.data} B data, {image.bss} B zeroed, "
          f"{image.ram_bytes - image.text - image.data - image.bss} B of the {image.ram_bytes}-byte RAM "
          f"left for the stack")


def _stdout(text):
    """Write to standard output now: a reader that stops early (``| head``) ends the
    command quietly; a full disk is named as the output, not as the input."""
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
    except BrokenPipeError:
        # Python flushes standard output again at exit: point it at nothing first.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(1) from None
    except OSError as error:
        raise ValueError(f"cannot write the standard output: {error.strerror}") from None


def cmd_locate(args):
    from sw import locate as loc

    c = _speed(args)
    if args.method == "alo" and args.receivers:
        raise ValueError("--receivers applies to --method toa and tdoa; alo's receivers are the triangle of "
                         "--spacing on the robot")
    if args.method != "alo" and args.transmitters:
        raise ValueError(f"--transmitters applies to --method alo, not to {args.method} (its transmitter is the "
                         f"point located)")
    if args.receivers and len({len(r) for r in args.receivers}) > 1:
        shown = " ".join(",".join(f"{v:g}" for v in r) for r in args.receivers)
        raise ValueError(f"receivers must all be X,Y or all X,Y,Z, not a mix: {shown}")
    path = Path(args.file)
    calibration = None
    if args.calibration:
        if args.method != "alo":
            raise ValueError(f"--calibration applies to --method alo (it is fitted from ALO differences), "
                             f"not to {args.method}")
        calibration = _calibration_file(args.calibration)
        # Its geometry, unless given explicitly.
        if args.transmitters is None:
            args.transmitters = calibration.transmitters_m
        if args.spacing is None:
            args.spacing = calibration.spacing_m
        if args.speed is None and args.temperature is None:
            c = calibration.speed_m_s
    if args.spacing is None:
        args.spacing = 0.03
    if args.method == "alo":
        columns = loc.alo_columns()
    else:
        n = len(args.receivers) if args.receivers else len(loc.DEFAULT_RECEIVERS[args.method])
        columns = loc.time_columns(n)
    # In one pass, a batch of rows at a time: the fixes of each batch are written before
    # the next is read (bounded memory for any number of rows).
    written = False
    try:
        with open(path, encoding="utf-8", newline="") as f:
            for values, problems, lines in loc.read_row_batches(f, columns):
                if calibration is not None:
                    from sw.calibration import apply_delays
                    values = apply_delays(values.reshape(-1, 2, 2), calibration).reshape(-1, 4)
                fixes, unsolved = loc.locate(args.method, values, receivers=args.receivers,
                                             transmitters=args.transmitters, spacing=args.spacing, c=c,
                                             solver=args.solver, line_numbers=lines, side=args.side,
                                             max_residual_s=args.max_residual_s)
                for _, message in sorted(set(problems) | set(unsolved)):
                    print(f"build.py locate: {path.name}: {message}", file=sys.stderr)
                if args.json:
                    text = loc.json_items(args.method, fixes, first=not written)
                    written = written or bool(text)
                else:
                    text = loc.format_csv(args.method, fixes, header=not written)
                    written = True
                _stdout(text)
    except OSError as error:
        raise ValueError(f"cannot read {path}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a text CSV file (it is not UTF-8 text)") from None
    if args.json:
        _stdout("\n]\n" if written else "[]\n")


def cmd_calibrate(args):
    import numpy as np
    from sw import locate as loc
    from sw.calibration import calibrate

    c = _speed(args)
    if args.output:                       # found out now, not after the fit
        _output_file("-o", args.output)
    path = Path(args.file)
    pose_columns = ["x_m", "y_m", "heading_deg"]
    columns = loc.alo_columns() + pose_columns
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a text CSV file (it is not UTF-8 text)") from None
    values, problems, lines = loc.read_rows(text, columns, unknown=pose_columns)
    points = loc.read_labels(text, "point", lines)
    for _, message in problems:
        print(f"build.py calibrate: {path.name}: {message} (row left out)", file=sys.stderr)
    bad = np.zeros(len(values), bool)
    bad[[row for row, _ in problems]] = True
    values = values[~bad]
    points = None if points is None else [p for p, b in zip(points, bad) if not b]
    dt = values[:, :4].reshape(-1, 2, 2)
    poses = np.column_stack([values[:, 4], values[:, 5], np.radians(values[:, 6])])
    transmitters = np.array(args.transmitters if args.transmitters else loc.DEFAULT_TRANSMITTERS, dtype=float)
    cal = calibrate(dt, poses, transmitters, points=points, spacing=args.spacing, speed=c, fit_speed=args.fit_speed,
                    fit_spacing=args.fit_spacing, noise_s=args.noise_s, transmitter_sigma_m=args.transmitter_sigma)
    text = json.dumps(cal.as_dict(), indent=1) + "\n"
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(text)
    if args.json or not args.output:
        _stdout(text)
    print(f"build.py calibrate: {cal.poses} measures, {cal.outliers} outliers, residual "
          f"{cal.residual_rms_s * 1e9:.1f} ns RMS; receiver delays "
          + ", ".join(f"{d * 1e9:+.1f} ns" for d in cal.receiver_delays_s) + "; transmitter heights "
          + ", ".join(f"{tx[2]:.4f} ± {cal.uncertainty[f'tx{t + 1}_z']:.4f} m"
                      for t, tx in enumerate(cal.transmitters_m))
          + "".join(f"; point {k} at {xy[0]:.4f}, {xy[1]:.4f} m" for k, xy in cal.points_m.items()), file=sys.stderr)


def cmd_track(args):
    from sw.installation import Installation
    from sw.track import track

    if args.output:
        _output_file("-o", args.output)
    tracks = _read_records(Path(args.file))
    installation = Installation()
    if args.installation:
        try:
            installation = Installation(**json.loads(Path(args.installation).read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError, TypeError) as error:
            raise ValueError(f"{args.installation} is not an installation file (the demo's installation.json: "
                             f"{error})") from None
    changes = {name: value for name, value in (("spacing_m", args.spacing), ("temperature_c", args.temperature),
                                                ("schedule_s", args.schedule_s), ("first_burst_s", args.first_burst_s))
               if value is not None}
    if args.transmitters:
        changes["transmitters_m"] = args.transmitters
    if args.burst_pulses:
        changes["burst_pulses"] = tuple(args.burst_pulses)
    if args.floor:
        changes["floor_m"] = (tuple(args.floor[:2]), tuple(args.floor[2:]))
    if changes:
        installation = Installation(**{**installation.as_dict(), **changes})
    calibration = _calibration_file(args.calibration) if args.calibration else None
    rows = []
    for number, records in enumerate(tracks):
        for fix in track(records, installation, calibration=calibration, estimator=args.estimator, noise=args.noise):
            rows.append({"track": number, **fix.as_dict()})
    counts = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    if args.json:
        text = json.dumps(rows, indent=1) + "\n"
    else:
        columns = ["track", "measure", "time_s", "status", "x_m", "y_m", "heading_deg", "misfit_m", "periods"]
        lines = [",".join(columns)]
        for row in rows:
            row = {**row, "periods": " ".join(f"{a}:{b}" for a, b in row["periods"])}
            lines.append(",".join("" if row[c] is None else str(row[c]) for c in columns))
        text = "\n".join(lines) + "\n"
    if args.output:
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)
    print(f"build.py track: {len(tracks)} track{'s' * (len(tracks) != 1)}, {len(rows)} measures: "
          + ", ".join(f"{n} {status}" for status, n in sorted(counts.items())), file=sys.stderr)


def _read_records(path):
    """Records from ``path``, as tracks (lists of record dicts): JSON lines (``build.py
    capture``'s output: one track), a JSON array of records (one track) or of arrays of
    records (the demo's ``records.json``: one track a configuration)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a text file of JSON records (it is not UTF-8 text)") from None
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        raise ValueError(f"{path} holds no records (it is empty)")
    try:
        if lines and lines[0].lstrip().startswith("{"):
            data = [[json.loads(line) for line in lines]]
        else:
            data = json.loads(text)
            data = [data] if data and isinstance(data[0], dict) else data
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not JSON records (line {error.lineno}: {error.msg})") from None
    if not isinstance(data, list) or not all(isinstance(t, list) and all(isinstance(r, dict) for r in t)
                                             for t in data):
        raise ValueError(f"{path} holds no records: JSON lines of records, an array of them, or an array of such "
                         f"arrays are read")
    if not any(data):
        raise ValueError(f"{path} holds no records")
    return data


def _calibration_file(path):
    """A calibration JSON (``build.py calibrate -o``) as a :class:`sw.calibration.Calibration`."""
    from sw.calibration import Calibration, CalibrationError
    try:
        return Calibration.from_dict(json.loads(Path(path).read_text(encoding="utf-8")))
    except (json.JSONDecodeError, CalibrationError) as error:
        raise ValueError(f"{path} is not a calibration file from build.py calibrate ({error})") from None


def _speed(args):
    """The speed of sound of ``--speed`` or ``--temperature`` (default 20 °C), m/s."""
    from sw.sound import speed_of_sound
    if args.speed is not None and args.temperature is not None:
        raise ValueError("give --speed or --temperature, not both")
    return args.speed if args.speed is not None else speed_of_sound(20.0 if args.temperature is None else args.temperature)


def _ringup_arrivals(record, args):
    """The ring-up fit's arrivals of a record (sw.ringup), with the reference of its
    ``arrivals_s`` (the reference channel's fitted arrival in DTOA mode, the trigger in TOA
    mode); None where a channel has no timed pulse."""
    import math
    from hdl.params import CARRIER_HZ
    from sw.ringup import fit_ringup
    arrivals = fit_ringup(record.pulse_edges_s, burst_s=args.burst_pulses / CARRIER_HZ,
                          noise=args.comparator_noise).arrivals_s
    ref = record.reference_channel
    if ref is not None:
        arrivals = arrivals - arrivals[ref]
    return [None if not math.isfinite(a) else float(a) for a in arrivals]


def _mapping(text):
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=rxK or NAME=trig, not {text!r} (a recording goes "
                                         f"before --map, or after a -- that ends the mappings)")
    old, new = text.split("=", 1)
    return old, new


def cmd_capture(args):
    import json
    from hdl.params import ReceiveParams
    from sim.capture import CaptureSettings, capture
    from sim.formats import read_waveform, write_edges_csv, write_sampled_csv, write_vcd
    from sim.scenarios import load_scenario

    if (args.file is None) == (args.scenario is None):
        raise ValueError("give a waveform FILE or --scenario NAME, one of them")
    if args.burst_pulses is not None and args.burst_pulses < 1:
        raise ValueError(f"--burst-pulses must be at least 1 carrier period, not {args.burst_pulses}")
    if not args.comparator_noise > 0:
        raise ValueError(f"--comparator-noise must be a positive fraction of the threshold, "
                         f"not {args.comparator_noise}")
    mode = args.mode
    if args.scenario is not None:
        scenario = load_scenario(args.scenario)
        waveform = scenario.waveform()
        mode = mode or scenario.mode
    else:
        mapping = dict(args.map or [])
        if len(mapping) != len(args.map or []):
            sources = [old for old, _ in args.map]
            twice = sorted({name for name in sources if sources.count(name) > 1})
            raise ValueError(f"--map names {', '.join(twice)} more than once")
        # A damaged end (a recording cut short) keeps the measures before it, with a note.
        waveform = read_waveform(args.file, args.format, mapping, partial=True,
                                 log=lambda line: print(f"build.py capture: note: {line}", file=sys.stderr))
    for option, path in (("--write-waveform", args.write_waveform), ("--vcd", args.vcd)):
        if path:
            _output_file(option, path)
    if args.write_waveform:
        out = Path(args.write_waveform)
        out.parent.mkdir(parents=True, exist_ok=True)
        {".vcd": write_vcd, ".csv": write_edges_csv}.get(out.suffix, write_sampled_csv)(waveform, out)
    params = ReceiveParams(clk_freq=args.clk_freq, channels=waveform.channels)
    settings = CaptureSettings(mode=mode or "dtoa", window_s=args.window_s, guard_s=args.guard_s,
                               pulses=args.pulses)
    if args.vcd:
        Path(args.vcd).parent.mkdir(parents=True, exist_ok=True)
    records, info = capture(waveform, params=params, settings=settings, backend=args.sim, vcd=args.vcd,
                            fast_forward=not args.no_fast_forward)
    for record in records:
        entry = record.as_dict()
        entry["t_first_s"] += info["start_s"]   # the file's time (a pre-trigger capture starts before 0)
        if args.burst_pulses is not None:
            entry["ringup_arrivals_s"] = _ringup_arrivals(record, args)
        print(json.dumps(entry))
    rate = info["cycles"] / info["seconds"] if info["seconds"] else float("inf")
    print(f"build.py capture: {info['backend']} simulated {info['cycles']} cycles "
          f"({info['cycles'] / params.clk_freq:.3f} s at {params.clk_freq:g} Hz) in {info['seconds']:.2f} s "
          f"({rate:.3g} cycles/s; {info['skipped_cycles'] / info['cycles']:.1%} jumped over by the fast-forward); "
          f"{info['records']} records, {info['overflows']} lost", file=sys.stderr)


def cmd_board(args):
    from boards import build_tree
    out = Path(args.output or BUILD / "boards" / args.name)
    _output_dir("-o", out)
    if args.seed is not None and not args.build:
        raise ValueError(f"--seed {args.seed} needs --build (it is nextpnr's placement seed)")
    if args.build and args.name != "icebreaker":
        from shutil import which
        if not which("xst"):        # found out now: exit 0 with nothing built would say it was
            raise ValueError(f"--build: the {args.name} board's build needs Xilinx ISE (xst, ngdbuild, map, par, "
                             f"bitgen), which is not installed here; without --build the build tree is written, "
                             f"for ISE elsewhere")
    report = build_tree(args.name, out, build=args.build, seed=args.seed, edge_pulses=args.edge_pulses, soc=args.soc,
                        clk_freq=args.clk_freq, channels=args.channels, structure=args.structure)
    firmware = report.pop("firmware", None)
    if firmware:
        print(f"firmware for {firmware['cpu']}: {firmware['text']} B of code and constants in a "
              f"{firmware['ram_bytes']}-byte RAM, {firmware['elf']}")
    for kind, entry in report.items():
        line = f"{kind}: build tree in {entry['dir']}"
        if "fmax_mhz" in entry:
            line += f"; bitstream {entry['bitstream']}; nextpnr fmax {entry['fmax_mhz']:.2f} MHz"
            if entry.get("cached"):
                line += " (the same design was built before: from build/cache)"
        if "build" in entry:
            line += f"; {entry['build']}"
        print(line)


def cmd_synth(args):
    import json
    from boards import synthesize
    result = synthesize(args.family, args.top, blocks=args.blocks, cpu=args.cpu, channels=args.channels,
                        structure=args.structure)
    if args.json:
        print(json.dumps(result, indent=1))
        return
    share = result["share_percent"]
    what = f"soc ({result['cpu']})" if result["top"] == "soc" else result["top"]
    if "channels" in result:
        what += f", {result['channels']} channels"
    if "structure" in result:
        what += f", {result['structure']} structure"
    print(f"{what} on {result['device']} ({result['clk_freq'] / 1e6:g} MHz design), Yosys:")
    print(f"  LUTs        {result['luts']:6d}  ({share['luts']}% of {result['capacity']['luts']})")
    print(f"  flip-flops  {result['ffs']:6d}  ({share['ffs']}% of {result['capacity']['ffs']})")
    print(f"  carry cells {result['carry']:6d}")
    print(f"  block RAM   {result['bram']:6d}  ({share['bram']}% of {result['capacity']['bram']})")
    if result["inv"]:
        print(f"  inverters   {result['inv']:6d}  (INV cells, not in the LUT count)")
    if args.blocks:
        print("per block, its own cells (hierarchy kept, so no optimization across blocks):")
        print(f"  {'block':40s} {'LUTs':>6s} {'FFs':>6s} {'INV':>6s}")
        for name, c in result["blocks"].items():
            print(f"  {name:40s} {c['luts']:6d} {c['ffs']:6d} {c['inv']:6d}")


def _output_dir(option, path, shown=None):
    """Refuse, before any work, an output directory that cannot be made or written."""
    path = Path(path)
    for place in (path, *path.parents):
        if place.exists():
            if not place.is_dir():
                raise ValueError(f"{option} {shown or path}: {place} is a file, not a directory")
            if not os.access(place, os.W_OK):
                raise ValueError(f"{option} {shown or path}: cannot write in {place}")
            return


def _output_file(option, path):
    """Refuse, before any work, an output file that cannot be written."""
    if Path(path).is_dir():
        raise ValueError(f"{option} {path}: is a directory, not a file")
    _output_dir(option, Path(path).absolute().parent, shown=path)


def cmd_bench(args):
    from experiment.bench import run_bench
    if args.json:       # found out now, not after the minutes of measuring
        _output_file("--json", args.json)
    figures = run_bench(quick=args.quick, parts=args.part)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
        print(f"wrote {args.json}")


def _dask_options(parser, what):
    parser.add_argument("--workers", type=int, metavar="N", help="local Dask worker processes (default: up to 2)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help=f"run the {what} on a running Dask scheduler's workers instead")


def _check_workers(args):
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be at least 1, not {args.workers}")


def _fast_forward_option(parser):
    parser.add_argument("--no-fast-forward", action="store_true",
                        help="Verilator: simulate every cycle (the same records; by default the cycles in "
                             "which only counters change are jumped over)")


def cmd_demo(args):
    from experiment.demo import DemoConfig, run_demo
    if args.measures is not None and args.measures < 1:
        raise ValueError(f"measures per transmitter must be at least 1, not {args.measures}")
    if args.full and args.measures is not None:
        raise ValueError(f"give --full (the paper's 45 measures per transmitter) or --measures {args.measures}, "
                         f"not both")
    measures = 45 if args.full else (args.measures or DemoConfig.measures)
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer (numpy's seeds are), not {args.seed}")
    _output_dir("--out", args.out)
    _check_workers(args)
    if args.soc and args.scheduler:
        raise ValueError(f"--soc runs the SoC's Verilator model built on this machine: it needs local workers, "
                         f"not --scheduler {args.scheduler}")
    budget = {name: value for name, value in (("mismatch_s", args.mismatch_s), ("tilt_m", args.tilt_m),
                                              ("gains", args.gains and tuple(args.gains)), ("noise", args.noise),
                                              ("beam_deg", args.beam_deg), ("drive_db", args.drive_db),
                                              ("known_points", args.known_points), ("pulses", args.pulses),
                                              ("transmitter_sigma_m", args.transmitter_sigma))
              if value is not None}
    table = run_demo(args.out, DemoConfig(measures=measures, seed=args.seed, **budget), workers=args.workers,
                     scheduler=args.scheduler, fast_forward=not args.no_fast_forward, soc=args.soc,
                     log=_log_for(args))
    if args.json:
        from experiment.report import null_nan
        # A figure that could not be computed (NaN) is null: JSON has no NaN.
        print(json.dumps(null_nan(table), indent=1, allow_nan=False))


def cmd_analyze(args):
    from experiment.analyze import DEFAULT_SPACINGS, analyze, results_as_json
    _output_dir("--out", args.out)
    _check_workers(args)
    results = analyze(args.out, spacings=args.spacings or DEFAULT_SPACINGS, step=args.step,
                      timing_error_s=args.timing_error_s, workers=args.workers, scheduler=args.scheduler,
                      log=_log_for(args))
    if args.json:
        print(json.dumps(results_as_json(results), indent=1))


def _log_for(args):
    """Progress lines: standard output, or standard error when ``--json`` takes standard output."""
    return (lambda *a: print(*a, file=sys.stderr)) if args.json else print


def _add_hardware_options(p):
    p.add_argument("--channels", type=_positive_int, default=3, metavar="N",
                   help="number of receivers, 2 to 16 (default: 3)")
    p.add_argument("--clk-freq", type=_frequency, default=50e6, metavar="HZ",
                   help="clock frequency in hertz (default: 50e6)")
    p.add_argument("--ring-depth", type=_positive_int, default=16, metavar="K",
                   help="records kept in the RAM ring, a power of two from 2 to 256 (default: 16)")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="build.py", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")

    p = sub.add_parser("verilog", help="write the Verilog of the peripheral (receive path, registers, bus)")
    p.add_argument("-o", "--output", default=str(BUILD / "verilog"), metavar="DIR",
                   help="output directory (default: build/verilog)")
    p.add_argument("--soc", nargs="?", const="serv", choices=["serv", "picorv32"], metavar="CPU",
                   help="the SoC instead (soc.v: the peripheral with a RISC-V core, serv by default, and the "
                        "C firmware in its RAM)")
    _add_hardware_options(p)
    p.set_defaults(func=cmd_verilog)

    p = sub.add_parser("regmap", help="export the register map")
    p.add_argument("--format", choices=["md", "json", "c", "svd"], default="md",
                   help="Markdown table, JSON, C header or CMSIS-SVD (default: md)")
    p.add_argument("-o", "--output", metavar="FILE", help="write to FILE instead of standard output")
    _add_hardware_options(p)
    p.set_defaults(func=cmd_regmap)

    p = sub.add_parser("firmware", help="build the C firmware for a RISC-V core beside the peripheral")
    p.add_argument("--cpu", choices=["serv", "picorv32"], default="serv",
                   help="serv: bit-serial RV32I (default); picorv32: RV32IM, faster and larger")
    p.add_argument("-o", "--output", default=str(BUILD / "firmware"), metavar="DIR",
                   help="output directory (default: build/firmware)")
    p.add_argument("--transmitters", type=_point((3,)), nargs=2, metavar="X,Y,Z",
                   help="ALO transmitters, metres: Tx1 at 0,0,h1 and Tx2 at b,0,h2 (default: 0,0,2.8 2.4,0,2.8)")
    p.add_argument("--spacing", type=float, default=0.03, metavar="A", help="receiver spacing, metres (default: 0.03)")
    p.add_argument("--temperature", type=float, default=20.0, metavar="CELSIUS",
                   help="air temperature for the speed of sound (default: 20)")
    p.add_argument("--schedule", type=float, metavar="S",
                   help="seconds from one beacon burst to the next, Tx1, Tx2, Tx1, ... (default: the demo's 0.05)")
    p.add_argument("--first-burst", type=float, default=0.0005, metavar="S",
                   help="Tx1's first burst, seconds after the peripheral's reset (default: 0.0005, the demo's)")
    p.add_argument("--ram", type=_positive_int, default=16384, metavar="BYTES",
                   help="the CPU's RAM for code, data and stack (default: 16384)")
    _add_hardware_options(p)
    p.set_defaults(func=cmd_firmware)

    p = sub.add_parser("locate", help="positions (and ALO headings) from a CSV of measured times")
    p.add_argument("file", metavar="FILE", help="CSV with a header row, one row per shot, times in seconds")
    p.add_argument("--method", choices=["toa", "tdoa", "alo"], required=True,
                   help="toa: times of arrival; tdoa: differences to receiver 0; alo: the two-transmitter "
                        "ALO differences (position and heading)")
    p.add_argument("--receivers", type=_point((2, 3)), nargs="+", metavar="X,Y",
                   help="receiver positions, metres (default: the seed 000 bench of the method)")
    p.add_argument("--transmitters", type=_point((3,)), nargs=2, metavar="X,Y,Z",
                   help="ALO transmitters, metres (default: 0,0,2.8 2.4,0,2.8)")
    p.add_argument("--calibration", metavar="JSON",
                   help="ALO: a build.py calibrate file: its receiver delays are taken out, its transmitters, "
                        "spacing and speed used (explicit options override)")
    p.add_argument("--spacing", type=float, metavar="A",
                   help="ALO receiver spacing, metres (default: 0.03)")
    p.add_argument("--speed", type=float, metavar="M_PER_S", help="speed of sound, m/s")
    p.add_argument("--temperature", type=float, metavar="CELSIUS",
                   help="air temperature for the speed of sound (default: 20 °C)")
    p.add_argument("--solver", choices=["closed-form", "least-squares", "exact"],
                   help="default: the most accurate that applies (exact for alo, least-squares otherwise)")
    p.add_argument("--side", choices=["below", "above"], default="below",
                   help="toa, tdoa with receivers in one plane (a ceiling): the mirror solution below it "
                        "(default) or above it")
    p.add_argument("--max-residual-s", type=float, default=10e-6, metavar="S",
                   help="toa, tdoa least squares: a fix whose times misfit by more than S seconds RMS is "
                        "large-residual, not ok; also the timing noise allowed on two arrivals' difference "
                        "(default: 10e-6)")
    p.add_argument("--json", action="store_true", help="print a JSON array instead of CSV")
    p.set_defaults(func=cmd_locate)

    p = sub.add_parser("track", help="fixes from the peripheral's records (build.py capture's JSON lines, the "
                                     "demo's records.json), with only the installation the robot believes")
    p.add_argument("file", metavar="RECORDS", help="JSON lines of records, or a JSON array of records or of "
                                                   "arrays of them (one track each)")
    p.add_argument("--estimator", choices=["paper", "exact", "walkfree"], default="walkfree",
                   help="paper: seed 002's closed form on the first edges; exact: the exact solver on them; "
                        "walkfree (default): the exact solver on the ring-up fit's arrivals")
    p.add_argument("--calibration", metavar="JSON", help="a build.py calibrate (or demo) file: delays taken out, "
                                                         "its transmitters, spacing and speed used")
    p.add_argument("--installation", metavar="JSON", help="the installation (the demo's installation.json); "
                                                          "default: the paper's room, 50 ms schedule")
    p.add_argument("--transmitters", type=_point((3,)), nargs=2, metavar="X,Y,Z", help="transmitters, metres")
    p.add_argument("--spacing", type=float, metavar="A", help="receiver spacing, metres (default: 0.03)")
    p.add_argument("--temperature", type=float, metavar="CELSIUS", help="air temperature (default: 20 °C)")
    p.add_argument("--schedule-s", type=float, metavar="S", help="time between bursts (default: 0.05)")
    p.add_argument("--first-burst-s", type=float, metavar="S",
                   help="when a Tx1 burst was emitted on the receiver's clock, if known (default: the burst "
                        "lengths tell the transmitters apart)")
    p.add_argument("--burst-pulses", type=_positive_int, nargs=2, metavar="N", help="carrier periods per burst, "
                                                                                      "by transmitter (default: 8 12)")
    p.add_argument("--floor", type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
                   help="the floor the robot moves on, metres: no fix outside it (default: anywhere)")
    p.add_argument("--noise", type=float, default=0.1, metavar="SIGMA",
                   help="comparator input noise, RMS in threshold units, as believed (default: 0.1)")
    p.add_argument("--json", action="store_true", help="print a JSON array instead of CSV")
    p.add_argument("-o", "--output", metavar="FILE", help="write the fixes here instead of standard output")
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("calibrate", help="receiver delays and transmitter positions from measures at known (or "
                                         "unknown) poses")
    p.add_argument("file", metavar="FILE", help="CSV: the locate --method alo columns (tx1_dt2_s, tx1_dt3_s, "
                                                "tx2_dt2_s, tx2_dt3_s) and the pose x_m, y_m, heading_deg (a cell "
                                                "'unknown': fitted); optional column point: rows with one label "
                                                "share their unknown position")
    p.add_argument("--method", choices=["alo"], required=True, help="alo: the two-transmitter ALO differences")
    p.add_argument("--transmitters", type=_point((3,)), nargs=2, metavar="X,Y,Z",
                   help="where the transmitters are believed to be, the fit's start (default: 0,0,2.8 2.4,0,2.8)")
    p.add_argument("--spacing", type=float, default=0.03, metavar="A", help="receiver spacing, metres (default: 0.03)")
    p.add_argument("--speed", type=float, metavar="M_PER_S", help="speed of sound, m/s")
    p.add_argument("--temperature", type=float, metavar="CELSIUS",
                   help="air temperature for the speed of sound (default: 20)")
    p.add_argument("--fit-speed", action="store_true", help="fit the speed of sound too")
    p.add_argument("--fit-spacing", action="store_true", help="fit the receiver spacing too")
    p.add_argument("--noise-s", type=float, default=50e-9, metavar="S",
                   help="the differences' noise, the robust loss's scale (default: 50e-9)")
    p.add_argument("--transmitter-sigma", type=float, metavar="M",
                   help="a prior: the transmitters within this of --transmitters, m, one standard deviation per "
                        "coordinate (what fixes the scale with a single known point; default: none)")
    p.add_argument("-o", "--output", metavar="FILE", help="write the calibration JSON to FILE")
    p.add_argument("--json", action="store_true", help="print the JSON on standard output (the default without -o)")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("capture", help="play a waveform (or a scenario) through the simulated peripheral")
    p.add_argument("file", nargs="?", metavar="FILE", help="VCD, edge CSV or sampled CSV recording")
    p.add_argument("--scenario", metavar="NAME", help="alo-room, sync-bench, async-bench, stations, or a JSON file")
    p.add_argument("--format", choices=["vcd", "edges", "sampled"], help="input format (default: guessed)")
    p.add_argument("--map", type=_mapping, nargs="+", metavar="NAME=rxK",
                   help="rename signals of the file (after FILE, or end the list with --)")
    p.add_argument("--clk-freq", type=_frequency, default=50e6, metavar="HZ", help="clock (default: 50e6)")
    p.add_argument("--mode", choices=["dtoa", "toa"], help="default: dtoa (a scenario sets its own)")
    p.add_argument("--window-s", type=float, metavar="S", help="measurement window, seconds (default 5 ms)")
    p.add_argument("--guard-s", type=float, metavar="S", help="guard time, seconds (default 30 ms)")
    p.add_argument("--pulses", type=int, metavar="N", help="pulses required (default 3)")
    p.add_argument("--vcd", metavar="OUT", help="write a VCD trace and a GTKWave save file (of every cycle)")
    p.add_argument("--sim", choices=["amaranth", "verilator", "auto"], default="auto",
                   help="simulation backend (default: auto, Verilator for long recordings)")
    _fast_forward_option(p)
    p.add_argument("--write-waveform", metavar="OUT", help="also write the input waveform (.vcd, .csv edges, other: sampled)")
    p.add_argument("--burst-pulses", type=int, metavar="N",
                   help="the bursts' length in carrier periods: adds ringup_arrivals_s, the arrivals of a fit of the "
                        "transducers' ring-up to each record's edges (sw.ringup)")
    p.add_argument("--comparator-noise", type=float, default=0.1, metavar="SIGMA",
                   help="for that fit: the comparator-input noise, RMS, as a fraction of the threshold (default 0.1)")
    p.set_defaults(func=cmd_capture)

    p = sub.add_parser("board", help="write a board's receiver and beacon build trees (and build them)")
    p.add_argument("name", nargs="?", default="mercury",
                   choices=["mercury", "mimas", "sk_xc6slx9", "atlys", "icebreaker"],
                   help="default: mercury (Spartan-3A xc3s200a, as the paper)")
    p.add_argument("-o", "--output", metavar="DIR", help="default: build/boards/NAME")
    p.add_argument("--build", action="store_true",
                   help="run the build: YoWASP for icebreaker (bitstream and fmax), ISE for the others")
    p.add_argument("--seed", type=int, metavar="N",
                   help="nextpnr placement seed for the icebreaker build (default: nextpnr's own)")
    p.add_argument("--edge-pulses", type=int, metavar="K",
                   help="pulses whose two edges the receiver times for the walk-free arrival, 0 to 15 "
                        "(0: none; default: 8; the icebreaker's SoC: 0, its block RAM holds no more)")
    p.add_argument("--soc", nargs="?", const="serv", choices=["serv", "picorv32"], metavar="CPU",
                   help="the SoC (CPU serv, the default, or picorv32, with the C firmware) in place of the "
                        "receiver's UART bridge")
    p.add_argument("--clk-freq", type=float, metavar="HZ",
                   help="the receiver's (or SoC's) clock on a board with a PLL (icebreaker: one the PLL makes "
                        "exactly from 12 MHz, e.g. 42e6; default: the board's)")
    p.add_argument("--channels", type=_positive_int, metavar="N",
                   help="comparator inputs, 2 to 16 (default: the board's 3; the others on free header pins)")
    p.add_argument("--structure", choices=["checkers", "engine"], default="checkers",
                   help="the receiver's receive path: one US checker per channel (default), or the per-channel "
                        "front and one shared train engine (see synth --structure)")
    p.set_defaults(func=cmd_board)

    p = sub.add_parser("synth", help="resource report from Yosys")
    p.add_argument("--family", choices=["xc3sa", "xc6s", "ice40"], default="xc3sa",
                   help="device family (default: xc3sa, the paper's xc3s200a)")
    p.add_argument("--top", choices=["receiver", "beacon", "peripheral", "soc"], default="receiver",
                   help="receiver: the peripheral with the UART bridge (default); peripheral: alone; "
                        "soc: the peripheral with a RISC-V core, its RAM and the firmware (see --cpu)")
    p.add_argument("--cpu", choices=["serv", "picorv32"], default="serv", help="the SoC's core (default: serv)")
    p.add_argument("--blocks", action="store_true",
                   help="also a per-block breakdown (a second synthesis with the hierarchy kept)")
    p.add_argument("--channels", type=_positive_int, default=3, metavar="N",
                   help="receive channels of the receiver, peripheral or soc top, 2 to 16 (default: 3)")
    p.add_argument("--structure", choices=["checkers", "engine"], default="checkers",
                   help="the receive path: one US checker per channel (default), or the per-channel front, "
                        "one shared train engine and the capture unit on a delayed timeline, "
                        "the redesign under way: docs/gateware-redesign.md (receiver and peripheral tops)")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("bench", help="speed, cost and accuracy figures")
    p.add_argument("--quick", action="store_true", help="a smoke run of every figure (under two minutes)")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--part", action="append", metavar="NAME",
                   choices=["simulation", "math", "accuracy", "walkfree", "hardware", "firmware", "inputs", "demo",
                            "robustness"],
                   help="run only this part (repeatable): simulation, math, accuracy, walkfree, hardware, firmware, "
                        "inputs, demo, robustness (the demo's estimators under harsher budgets, seeds 1-3)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="the ALO experiment of seed 002 end to end (the main job)")
    p.add_argument("--out", default=str(BUILD / "demo"), metavar="DIR", help="default: build/demo")
    p.add_argument("--full", action="store_true", help="the paper's 45 measures per transmitter")
    p.add_argument("--soc", nargs="?", const="serv", choices=["serv", "picorv32"], metavar="CPU",
                   help="also run the C firmware on the simulated SoC (CPU serv, the default, or picorv32): "
                        "estimators fixed-point and firmware, and firmware.json")
    p.add_argument("--measures", type=int, metavar="M", help="measures per transmitter (default 5)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--mismatch-s", type=float, metavar="S",
                   help="receiver path delays drawn within ±S seconds (default: the paper's 500e-9)")
    p.add_argument("--tilt-m", type=float, metavar="M",
                   help="Tx2 this much lower than the robot believes, m (default: the paper's 0.042)")
    p.add_argument("--gains", type=float, nargs=3, metavar="G",
                   help="the three receivers' gains (default: 1 0.75 1.2)")
    p.add_argument("--noise", type=float, metavar="SIGMA",
                   help="comparator-input noise, its RMS there (band-limited by each receiver's resonator, "
                        "present all the time), in the units of the 0.1 threshold (default: 0.01, a tenth of it)")
    p.add_argument("--pulses", type=int, metavar="N",
                   help="consecutive carrier pulses that accept a burst (the PULSES_REQUIRED register; default: "
                        "its reset value, 3): more keep noise trains out in a noisy room")
    p.add_argument("--beam-deg", type=float, metavar="DEG",
                   help="the transducers' -6 dB beam angle, degrees (a baffled piston; default: omnidirectional)")
    p.add_argument("--drive-db", type=float, metavar="DB",
                   help="the received amplitude this many dB above the default's (default 0)")
    p.add_argument("--known-points", type=int, metavar="N",
                   help="of the calibration run's 3 points, the first N are known; at the others the position "
                        "and the headings are fitted too (default 3)")
    p.add_argument("--transmitter-sigma", type=float, metavar="M",
                   help="the calibration's prior: the transmitters within this of where the robot believes them, "
                        "m, one standard deviation per coordinate (default: no prior)")
    p.add_argument("--json", action="store_true",
                   help="print the table as JSON on standard output (progress goes to standard error)")
    _dask_options(p, "configurations")
    _fast_forward_option(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("analyze", help="seed 002's error analysis: error maps and mean error against spacing")
    p.add_argument("--out", default=str(BUILD / "analyze"), metavar="DIR", help="default: build/analyze")
    p.add_argument("--spacings", type=float, nargs="+", metavar="M",
                   help="receiver spacings, metres (default: 13 from 0.005 to 0.30)")
    p.add_argument("--timing-error-s", type=float, metavar="S", help="amplification mismatch (default 500e-9)")
    p.add_argument("--step", type=float, default=0.05, metavar="M", help="grid step, metres (default 0.05)")
    p.add_argument("--json", action="store_true",
                   help="print the curves, maps and optima as JSON on standard output")
    _dask_options(p, "maps and curves")
    p.set_defaults(func=cmd_analyze)

    args = parser.parse_args(argv)
    from toolchain import ToolFailed
    try:
        args.func(args)
    except KeyboardInterrupt:       # Ctrl-C: one line (the workers of a local cluster do not hear it)
        parser.exit(130, f"build.py {args.command}: interrupted\n")
    except (ValueError, TypeError) as error:
        parser.exit(2, f"build.py {args.command}: error: {error}\n")
    except ToolFailed as error:     # a tool ran and failed: what it said, and where its log is
        parser.exit(1, f"build.py {args.command}: error: {error}\n")
    except OSError as error:        # an output (or input) path that cannot be used
        where = f"{error.filename}: " if error.filename else ""
        parser.exit(2, f"build.py {args.command}: error: {where}{error.strerror or error}\n")


if __name__ == "__main__":
    sys.exit(main())
