"""The contract of SYSTEM.md §6 over every entry point: bad input → exit status 2 and one
line naming the problem and the value, never a traceback; mixed good and bad input → every
good row or record still produced."""

import contextlib
import io
from pathlib import Path

import pytest

import build

ROOT = Path(__file__).resolve().parent.parent
GOOD_VCD = ROOT / "examples" / "alo-room.vcd"
MAP = ["--map", "D0=rx0", "D1=rx1", "D2=rx2"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "bare.csv").write_text("Time,D0,D1\n0,0,0\n1,1,0\n")          # sigrok's sample-unit Time
    (d / "afile").write_text("x")
    (d / "binary.csv").write_bytes(b"\x00\x01\x02\xff\xfe")
    (d / "norx.vcd").write_text("$timescale 1 ns $end\n$scope module top $end\n$var wire 1 ! a $end\n"
                                "$upscope $end\n$enddefinitions $end\n#0\n1!\n")
    (d / "dup.csv").write_text("t1_s,t1_s\n1,2\n")
    return d


def run(args):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            build.main(args)
            code = 0
        except SystemExit as exit_:
            code = exit_.code
    return code, out.getvalue(), err.getvalue()


# (arguments, with {d} for the folder of bad files; what the error line must say)
CASES = [
    (["capture", "{d}/bare.csv", "--map", "D0=rx0", "D1=rx1"], "the time column 'Time' does not say its unit"),
    (["capture", str(GOOD_VCD), "--map", "D0=rx0", "D1=rx0", "D2=rx1"], "the mapping sends D0 and D1 to rx0"),
    (["capture", "--map", "D0=rx0", "D1=rx1", str(GOOD_VCD)], "(a recording goes before --map"),
    (["capture", str(GOOD_VCD), *MAP, "--mode", "toa"], "TOA mode needs the trigger signal trig"),
    (["capture", str(GOOD_VCD), *MAP, "--vcd", "{d}"], "--vcd {d}: is a directory, not a file"),
    (["capture", str(GOOD_VCD), *MAP, "--write-waveform", "{d}"], "--write-waveform {d}: is a directory"),
    (["capture", "--scenario", "{d}"], "{d}: Is a directory"),
    (["capture", "{d}/norx.vcd"], "has no receiver signal rx0 …; it has a: name them with --map"),
    (["capture", "{d}/binary.csv"], "{d}/binary.csv is not a text file"),
    (["analyze", "--step", "0"], "grid step must be a positive number of metres, not 0.0"),
    (["analyze", "--step", "-0.05"], "grid step must be a positive number of metres, not -0.05"),
    (["analyze", "--step", "nan"], "grid step must be a positive number of metres, not nan"),
    (["analyze", "--spacings", "1e6"], "no position can be solved anywhere in the area for a 1e+06 m spacing"),
    (["analyze", "--timing-error-s", "1"], "with a timing error of 1 s"),
    (["analyze", "--out", "{d}/afile/x"], "--out {d}/afile/x: {d}/afile is a file, not a directory"),
    (["demo", "--full", "--measures", "2"], "give --full (the paper's 45 measures per transmitter) or --measures 2"),
    (["demo", "--measures", "0"], "measures per transmitter must be at least 1, not 0"),
    (["demo", "--out", "{d}/afile/x"], "--out {d}/afile/x: {d}/afile is a file, not a directory"),
    (["locate", "--method", "toa", "--receivers", "0,0", "0.6,0,0", "{d}/dup.csv"],
     "expected comma-separated metres, not '{d}/dup.csv' (the FILE goes before"),
    (["locate", "--method", "toa", "{d}/dup.csv", "--receivers", "0,0", "0.6,0,0"],
     "receivers must all be X,Y or all X,Y,Z, not a mix: 0,0 0.6,0,0"),
    (["locate", "--method", "toa", "{d}/binary.csv"], "{d}/binary.csv is not a text CSV file"),
    (["locate", "--method", "toa", "{d}/dup.csv"], "missing column t2_s (the header has t1_s, t1_s)"),
    (["verilog", "--clk-freq", "5e9"], "clock frequency must be below 4.295 GHz"),
    (["verilog", "-o", "{d}/afile"], "-o {d}/afile: {d}/afile is a file, not a directory"),
    (["regmap", "-o", "/dev/full"], "/dev/full: No space left on device"),
    (["regmap", "-o", "{d}"], "-o {d}: is a directory, not a file"),
    (["board", "mercury", "-o", "{d}/afile"], "-o {d}/afile: {d}/afile is a file, not a directory"),
    (["bench", "--json", "{d}"], "--json {d}: is a directory, not a file"),
    (["bench", "--json", "/proc/sys/x.json"], "--json /proc/sys/x.json: cannot write in /proc/sys"),  # (even root)
    (["analyze", "--step", "1e-4"], "makes 2640104001 points over the 4.4 m × 6 m area; at most 1000000 fit"),
]


@pytest.mark.parametrize("args, says", CASES, ids=[" ".join(a[:2]) + f" [{k}]" for k, (a, _) in enumerate(CASES)])
def test_bad_input_exits_2_with_one_line_naming_it(files, args, says):
    args = [a.format(d=files) for a in args]
    code, out, err = run(args)
    assert code == 2, (code, err)
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"build.py {args[0]}: error: ") and says.format(d=files) in last, err
    # One line: argparse's own errors (a bad option) put the usage above it, nothing else does.
    assert len(err.strip().splitlines()) == 1 or "usage: build.py" in err


def test_mixed_good_and_bad_rows_keep_every_good_one(tmp_path):
    """A bad row among good ones (not a number, a blank row, a non-physical one): every good
    row's fix is the one the clean file gives, in its place; the bad row keeps its place."""
    rows = (ROOT / "examples" / "toa.csv").read_text().splitlines()
    bad = rows[:2] + ["nope,0.004"] + rows[2:] + [",", "1e9,-1"]
    path = tmp_path / "mixed.csv"
    path.write_text("\n".join(bad) + "\n")
    code, out, err = run(["locate", "--method", "toa", str(path)])
    assert code == 0
    lines = out.splitlines()
    expected = run(["locate", "--method", "toa", str(ROOT / "examples" / "toa.csv")])[1].splitlines()
    assert lines[0] == expected[0] and lines[1] == expected[1] and lines[3:3 + len(expected) - 2] == expected[2:]
    assert lines[2].endswith(",bad-input") and "line 3, column t1_s: 'nope' is not a number" in err


def test_a_recording_cut_short_keeps_the_records_before_the_cut(tmp_path):
    """A VCD that ends where the second burst begins, in a time stamp cut short (a logic
    analyzer's file cut short): the first burst's record as from the whole file, and a note
    saying where it was cut."""
    text = GOOD_VCD.read_text()
    fast = ["--sim", "verilator", "--clk-freq", "10e6"]          # (the logic is the same at any clock)
    whole = run(["capture", str(GOOD_VCD), *MAP, *fast])[1].splitlines()
    assert len(whole) == 2
    cut = tmp_path / "cut.vcd"
    second = text.index("\n#110066615\n")                   # the second burst's first edge
    cut.write_text(text[:second] + "\n#1")                   # ... replaced by a time stamp cut short
    code, out, err = run(["capture", str(cut), *MAP, *fast])
    assert code == 0 and out.splitlines() == whole[:1]
    assert "build.py capture: note: VCD truncated at line" in err and "in the time stamp #1" in err
    assert "the recording is read up to #" in err
