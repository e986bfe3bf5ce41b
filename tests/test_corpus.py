"""Recordings written by other tools (tests/data/make.sh says how each was made): read as a
careful user would expect, down to the records the gateware makes of them."""

from pathlib import Path

import numpy as np
import pytest

from hdl.params import ReceiveParams
from sim.capture import CaptureSettings, capture
from sim.formats import read_waveform

DATA = Path(__file__).resolve().parent / "data"
CLK = 50e6


@pytest.mark.parametrize("name, expected_log", [
    ("icarus.vcd", ["ignoring signals tb.burst0.i, tb.burst1.i, tb.burst2.i (not rx0 … or trig; --map renames)"]),
    ("ghdl.vcd", ["undefined values (x, z, U, W, -) read as low, as a logic analyzer would (rx0: 1, rx1: 1, rx2: 1)"]),
    ("verilator.vcd", ["ignoring signals burst0__Vstatic__i, burst1__Vstatic__i, burst2__Vstatic__i "
                       "(not rx0 … or trig; --map renames)"]),
    ("pyvcd.vcd", ["ignoring signals pulse, amplitude, phase (not rx0 … or trig; --map renames)"]),
])
def test_simulator_vcds_give_the_burst_they_describe(name, expected_log):
    """Icarus (a task-local `i` in three scopes, 1 ps timescale), GHDL (std_logic: U, then
    weak L, 1 fs timescale), Verilator (the same testbench, blank lines after the
    definitions) and pyvcd (beside an integer, a real and a string variable) write one
    8-pulse 40 kHz burst, rx1 1 µs and rx2 2.5 µs after rx0: one record with those
    arrivals, to the 20 ns clock cycle."""
    said = []
    w = read_waveform(DATA / name, log=said.append)
    assert said == expected_log
    assert [len(w.signals[f"rx{k}"]) for k in range(3)] == [16, 16, 16]
    records, _ = capture(w, params=ReceiveParams(clk_freq=CLK, channels=3), settings=CaptureSettings(),
                         backend="verilator")
    [record] = records
    assert record.flags == () and record.first == 0
    np.testing.assert_allclose(record.arrivals_s, [0.0, 1e-6, 2.5e-6], atol=1 / CLK)
    assert abs(record.t_first_s - 100e-6) <= 2 / CLK     # (the synchronizer's two cycles)


def test_sigrok_vcd_and_csv_of_one_acquisition_agree():
    """sigrok-cli exports one acquisition of its demo device as VCD and as CSV: the same
    edges on D0..D2 (named from the CSV's `; Channels` comment, as its columns are all
    headed `logic`; times from its `microseconds` column). sigrok's CSV counts its time
    from the end of the first sample: its edges are one sample period (1 µs) later."""
    vcd = read_waveform(DATA / "sigrok-demo.vcd", mapping={"D0": "rx0", "D1": "rx1", "D2": "rx2"})
    csv = read_waveform(DATA / "sigrok-demo.csv", mapping={"D0": "rx0", "D1": "rx1", "D2": "rx2"})
    for k in range(3):
        a, b = vcd.signals[f"rx{k}"], csv.signals[f"rx{k}"]
        assert len(a) > 400
        np.testing.assert_allclose(b - a, 1e-6, atol=1e-12)      # (1e-12: float rounding of µs times)
