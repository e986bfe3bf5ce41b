"""Board build trees, Yosys resource reports, and the iCEBreaker bitstream."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from boards import BOARDS, build_tree, synthesize


def receiver_design(report):
    """The receiver tree's design: Verilog for ISE, RTLIL for Yosys."""
    tree = Path(report["receiver"]["dir"])
    return (tree / "receiver.v" if (tree / "receiver.v").exists() else tree / "receiver.il").read_text()


ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", sorted(BOARDS))
def test_every_board_tree_is_written(tmp_path, name):
    report = build_tree(name, tmp_path)
    for kind in ("receiver", "beacon"):
        tree = Path(report[kind]["dir"])
        assert (tree / f"build_{kind}.sh").exists()
        if name == "icebreaker":
            pcf = (tree / f"{kind}.pcf").read_text()
            assert "set_io" in pcf
        else:
            ucf = (tree / f"{kind}.ucf").read_text()
            # The clock constraint and every comparator (or transmitter) pin are there.
            assert "PERIOD" in ucf
            pins = "comparator" if kind == "receiver" else "transmitter"
            assert ucf.count(f'NET "{pins}_') >= 2 * 3
            assert (tree / f"{kind}.v").exists()


@pytest.mark.parametrize("name, seed, words", [("icebreaker", -1, "-1"), ("icebreaker", "3", "'3'"),
                                                ("mercury", 3, "mercury")])
def test_a_bad_nextpnr_seed_is_refused_by_name(tmp_path, name, seed, words):
    with pytest.raises(ValueError, match=words):
        build_tree(name, tmp_path, build=True, seed=seed)


@pytest.mark.parametrize("value", [16, -1])
def test_a_bad_edge_count_is_refused_by_value(tmp_path, value):
    with pytest.raises(ValueError, match=f"edge pulses must be an integer from 0 to 15, not {value}"):
        build_tree("mercury", tmp_path, edge_pulses=value)


def test_the_edge_count_reaches_the_receiver_and_its_default_is_the_boards(tmp_path):
    """Every board's receiver times the edges by default; `edge_pulses` overrides it (the
    generated Verilog says so by the edge store, `edges`: Verilog for ISE, RTLIL for
    Yosys)."""
    for name, edge_pulses, has_edges in (("icebreaker", None, True), ("mercury", None, True),
                                         ("mercury", 0, False)):
        design = receiver_design(build_tree(name, tmp_path / f"{name}-{edge_pulses}", edge_pulses=edge_pulses))
        assert ("edges" in design) == has_edges, (name, edge_pulses)


def test_xilinx_build_says_when_ise_is_missing(tmp_path):
    report = build_tree("mercury", tmp_path, build=True)
    assert "ISE" in report["receiver"]["build"]


@pytest.mark.parametrize("family", ["xc3sa", "xc6s", "ice40"])
def test_receiver_fits_every_family(family):
    r = synthesize(family, "receiver")
    assert r["luts"] > 500 and r["ffs"] > 500             # the design is really there
    assert r["bram"] >= 1                                 # the measure ring is in block RAM
    assert all(share < 100 for share in r["share_percent"].values())


def test_synth_command_json():
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "synth", "--family", "ice40", "--top", "beacon",
                          "--json"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert data["top"] == "beacon" and 0 < data["luts"] < 300


def test_icebreaker_bitstream_and_fmax(tmp_path):
    report = build_tree("icebreaker", tmp_path, build=True)
    for kind in ("receiver", "beacon"):
        assert Path(report[kind]["bitstream"]).stat().st_size > 100_000   # a UP5K image is 104 kB
        # The PLL runs the design at 52.5 MHz (12 MHz x 70 / 16, the nearest to the paper's
        # 52 MHz): nextpnr must meet it (its default seed; the spread over seeds is in the
        # README, Boards).
        assert report[kind]["fmax_mhz"] >= 52.5, (kind, report[kind]["fmax_mhz"])
    # The same design again comes from the build cache, the same bitstream and fmax.
    again = build_tree("icebreaker", tmp_path / "again", build=True)
    for kind in ("receiver", "beacon"):
        assert again[kind]["cached"] and again[kind]["fmax_mhz"] == report[kind]["fmax_mhz"]
        assert Path(again[kind]["bitstream"]).read_bytes() == Path(report[kind]["bitstream"]).read_bytes()


def test_icebreaker_receiver_meets_a_lower_clock(tmp_path):
    """With the walk-free edges the UP5K is 79 % full and meets 52.5 MHz at nextpnr's
    default seed but not at every seed (the README's resources); at 42 MHz (12 MHz x 56 /
    16) it meets timing with room: the receiver runs at the clock asked for and its
    registers say so."""
    report = build_tree("icebreaker", tmp_path, build=True, clk_freq=42e6)
    design = (Path(report["receiver"]["dir"]) / "receiver.il").read_text()
    assert "edges" in design and "DIVF 55" in design
    assert report["receiver"]["fmax_mhz"] >= 42, report["receiver"]["fmax_mhz"]


def test_a_clock_frequency_is_taken_where_a_pll_makes_it_exactly(tmp_path):
    from boards.tops import ReceiverTop
    assert ReceiverTop(BOARDS["icebreaker"], clk_freq=42e6).core.regmap.params.clk_freq == 42e6
    with pytest.raises(ValueError, match="mercury board's clock is its oscillator's, 50 MHz"):
        build_tree("mercury", tmp_path, clk_freq=42e6)
    with pytest.raises(ValueError, match="cannot make exactly 43.1 MHz"):
        build_tree("icebreaker", tmp_path, clk_freq=43.1e6)
    for bad in (-1, 0, True, "42e6"):
        with pytest.raises(ValueError, match=f"clock frequency must be a positive number of Hz, not {bad!r}"):
            build_tree("icebreaker", tmp_path, clk_freq=bad)
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "board", "icebreaker", "--clk-freq", "43.1e6",
                          "-o", str(tmp_path / "cli")], capture_output=True, text=True)
    assert run.returncode == 2 and "cannot make exactly 43.1 MHz" in run.stderr, run.stderr


def test_soc_tree_carries_the_core_and_its_firmware(tmp_path):
    """`build.py board mercury --soc`: the SoC top in place of the receiver, the core's
    Verilog in the ISE project, the firmware built for the board in the smallest RAM."""
    report = build_tree("mercury", tmp_path, soc="serv")
    assert set(report) == {"soc", "beacon", "firmware"}
    tree = Path(report["soc"]["dir"])
    project = (tree / "soc.prj").read_text()
    assert "serv_rf_top.v" in project and "soc.v" in project
    assert "serv_rf_top" in (tree / "soc.v").read_text()
    fw = report["firmware"]
    assert fw["ram_bytes"] % 1024 == 0 and 1024 <= fw["ram_bytes"] - fw["text"] - fw["bss"] < 2048
    assert Path(fw["hex"]).read_text().count("\n") == fw["ram_bytes"] // 4


def test_soc_fits_the_papers_fpga():
    """Issue 19's bar: SERV, its RAM, the peripheral and the UART within 90 % of the
    xc3s200a's LUTs and flip-flops and its 16 block RAMs."""
    r = synthesize("xc3sa", "soc", cpu="serv")
    assert r["cpu"] == "serv" and r["luts"] > 2000 and r["bram"] >= 5      # the RAM and the ring are block RAM
    assert r["share_percent"]["luts"] <= 90 and r["share_percent"]["ffs"] <= 90 and r["bram"] <= 16


def test_ice40_pll_dividers_are_exact_or_refused():
    from boards.tops import pll_dividers
    assert pll_dividers(52.5e6) == (69, 4)            # the receiver's: 840 MHz VCO
    assert pll_dividers(35.25e6) == (46, 4)           # the SoC's on the iCEBreaker: 564 MHz VCO
    with pytest.raises(ValueError, match="cannot make exactly 51.1234 MHz"):
        pll_dividers(51.1234e6)
    with pytest.raises(ValueError, match="output is 16 to 275 MHz, not 10.5 MHz"):
        pll_dividers(10.5e6)            # (12 MHz x 56 / 64 would make it)


def test_icebreaker_soc_tree_runs_at_the_socs_clock(tmp_path):
    report = build_tree("icebreaker", tmp_path, soc="serv")
    design = (Path(report["soc"]["dir"]) / "soc.il").read_text()
    assert "DIVF" in design and "46" in design and "serv_rf_top" in design
    assert "edges" not in design        # (Board.soc_edge_pulses: the UP5K's block RAMs)
    header = (tmp_path / "firmware" / "dtoa_regs.h").read_text()
    assert "#define DTOA_CFG_CLK_FREQ_HZ 35250000u" in header


def test_verilog_soc_writes_the_soc_with_its_core_and_firmware(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "verilog", "--soc", "picorv32", "-o", str(tmp_path)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    text = (tmp_path / "soc.v").read_text()
    assert "module soc(" in text and "picorv32_wb" in text
    assert "module picorv32_wb" in (tmp_path / "picorv32.v").read_text()
    assert (tmp_path / "firmware" / "firmware.hex").stat().st_size > 0


@pytest.mark.parametrize("name", sorted(BOARDS))
def test_sixteen_comparators_have_pins_of_their_own(name):
    """Every comparator input of a 16-channel board is on a pin of its own, none shared
    with the trigger, the UART, the LEDs or another comparator."""
    board = BOARDS[name].with_channels(16)
    pins = board.comparators + (board.trigger,) + (board.uart or ()) + (board.leds or ())
    assert len(board.comparators) == 16 and len(set(pins)) == len(pins)


@pytest.mark.parametrize("name", sorted(BOARDS))
def test_a_receiver_of_sixteen_channels_has_a_pin_for_each_comparator(tmp_path, name):
    """`build.py board NAME --channels 16`: the receiver is built with 16 channels, each
    comparator constrained to its pin."""
    report = build_tree(name, tmp_path, channels=16)
    tree = Path(report["receiver"]["dir"])
    constraints = next(tree.glob("receiver.[pu]cf")).read_text()
    assert "comparator_15" in constraints and "comparator_16" not in constraints


@pytest.mark.parametrize("channels", [1, 17, 2.5])
def test_a_bad_channel_count_is_refused_by_value(tmp_path, channels):
    with pytest.raises(ValueError, match=f"not {channels!r}"):
        build_tree("icebreaker", tmp_path, channels=channels)


def test_the_engine_structure_reaches_the_receiver_with_the_boards_memory(tmp_path):
    """`build.py board NAME --structure engine`: the receiver's receive path is the shared
    engine's (its state memories in the design: distributed RAM on a Xilinx board, block
    RAM on the iCEBreaker, which has no LUT RAM); the SoC refuses it by name."""
    for name, style in (("mercury", "distributed"), ("icebreaker", "block")):
        design = receiver_design(build_tree(name, tmp_path / name, structure="engine"))
        assert "engine" in design and "pulse_rise" in design
        assert f'ram_style = "{style}"' in design or f'ram_style "{style}"' in design, name
        assert "pulse_rise" not in receiver_design(build_tree(name, tmp_path / f"{name}-checkers"))
    with pytest.raises(ValueError, match="checkers structure only, not 'engine'"):
        build_tree("mercury", tmp_path / "soc", soc="serv", structure="engine")


def test_a_failed_ice40_build_says_the_tools_error_and_keeps_its_logs(tmp_path):
    """The cache removes a failed build's work folder: the error names the tools' first
    ERROR line and points to copies of the logs in the tree."""
    from boards.build import _failure
    work, tree = tmp_path / "work", tmp_path / "tree" / "soc"
    work.mkdir()
    (work / "soc.rpt").write_text("Warning: something\n")
    (work / "soc.tim").write_text("Info: placing\nERROR: Unable to place cell 'ram', no BELs remaining\nERROR: later\n")
    message = _failure("icebreaker", "soc", 125, work, tree)
    assert message == (f"the icebreaker soc build failed (exit status 125): ERROR: Unable to place cell 'ram', "
                       f"no BELs remaining; see {tree / 'soc.rpt'} and {tree / 'soc.tim'}")
    assert (tree / "soc.tim").read_text().startswith("Info: placing")
