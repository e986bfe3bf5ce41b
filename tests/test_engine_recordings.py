"""The receive path on the shared train engine (``structure="engine"``, issue 33 step 4)
against today's on every recording of ``tests/data`` and every scenario of
``sim/scenarios.py``: the whole peripheral on Verilator, the records as the firmware model
reads them (``sim.capture.capture``: flags, arrivals, counts, centre sums and edges) must be
the same. At the 50 MHz defaults (``min_high`` 25 cycles, ``period_max`` 1438: the engine's
exactness conditions hold with room), and the scenarios at a 1 MHz clock too with the
tests' period window and ``min_high`` at the exactness bound (2 cycles at 3 channels)."""

from pathlib import Path

import pytest

from hdl.params import ReceiveParams
from hdl.train_engine import ENGINE_LOOP, ENGINE_STAGES
from sim.capture import CaptureSettings, capture
from sim.formats import read_waveform
from sim.scenarios import SCENARIOS


DATA = Path(__file__).resolve().parent / "data"
SIGROK = {"D0": "rx0", "D1": "rx1", "D2": "rx2"}
RECORDINGS = {"icarus.vcd": None, "ghdl.vcd": None, "verilator.vcd": None, "pyvcd.vcd": None,
              "sigrok-demo.vcd": SIGROK, "sigrok-demo.csv": SIGROK}


def both(waveform, params, settings):
    out = {}
    for structure in ("checkers", "engine"):
        records, info = capture(waveform, params=params, settings=settings, backend="verilator",
                                structure=structure)
        out[structure] = records
    return out["checkers"], out["engine"]


def test_every_file_of_tests_data_gives_the_same_records():
    """Every recording there (a file with no record is fine, as long as both agree)."""
    assert sorted(RECORDINGS) == sorted(p.name for p in DATA.iterdir() if p.suffix in (".vcd", ".csv"))
    counted = 0
    for name, mapping in RECORDINGS.items():
        w = read_waveform(DATA / name, mapping=mapping, log=lambda _: None)
        want, got = both(w, ReceiveParams(clk_freq=50e6, channels=w.channels), CaptureSettings())
        assert got == want, name
        counted += len(want)
    assert counted >= 4


@pytest.mark.parametrize("name", SCENARIOS)
@pytest.mark.parametrize("clk_freq", [50e6, 1e6])
def test_every_scenario_gives_the_same_records(name, clk_freq):
    scenario = SCENARIOS[name]
    w = scenario.waveform()
    params = ReceiveParams(clk_freq=clk_freq, channels=w.channels)
    if clk_freq == 50e6:
        settings = CaptureSettings(mode=scenario.mode)
    else:
        period = max(w.channels, ENGINE_LOOP)
        settings = CaptureSettings(mode=scenario.mode, period_min_s=21e-6, period_max_s=29e-6,
                                   min_high_s=max(2, period - 1) / clk_freq)
    want, got = both(w, params, settings)
    assert want and got == want
