import sys
from pathlib import Path

# The tests import the project's packages from the checkout and the helpers next to them.
ROOT = Path(__file__).resolve().parent.parent
for path in (ROOT, ROOT / "tests"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))


import pytest


def pytest_configure(config):
    """The contributor's tier (``-m "not slow"``) runs the costliest property tests with
    fewer examples (tests/tier.py)."""
    import tier
    tier.QUICK = "not slow" in (config.getoption("markexpr") or "")


@pytest.fixture(scope="session", autouse=True)
def yowasp_ready():
    """Every YoWASP tool compiled before any test runs one (each xdist worker waits on the
    same machine-wide lock, and the first warms them for all: see toolchain.warm_yowasp)."""
    import os
    from toolchain import warm_yowasp
    warm_yowasp(once_per=os.environ.get("PYTEST_XDIST_TESTRUNUID"))


# --- The two tiers ------------------------------------------------------------------------
# `make test` (the contributor's tier) runs `-m "not slow"`; `make check` (and CI) runs every
# test. The slow tier is listed here, by test (every parameter), by one parametrization
# (`name[id]`) or by the start of one (`name[id-*`: ids that hold a path), each with why it
# is slow: a list by name, so that tests added or renamed
# elsewhere merge without touching it (a name that no longer matches is reported).
# Each has a cheaper relative in the contributor's tier, named in its reason.
SLOW = {
    # Place and route, synthesis of the SoC: minutes of nextpnr / yosys.
    "test_boards.py::test_icebreaker_receiver_meets_a_lower_clock":
        "place and route (nextpnr) of the receiver at 42 MHz; test_every_board_tree_is_written writes the trees",
    "test_boards.py::test_icebreaker_bitstream_and_fmax":
        "place and route (nextpnr) and a bitstream; test_receiver_fits_every_family[ice40] synthesizes",
    "test_boards.py::test_soc_fits_the_papers_fpga": "synthesis of the whole SoC (CPU, RAM, peripheral)",
    "test_boards.py::test_icebreaker_soc_tree_runs_at_the_socs_clock":
        "synthesis of the SoC's board tree; test_soc_tree_carries_the_core_and_its_firmware writes it",
    "test_boards.py::test_verilog_soc_writes_the_soc_with_its_core_and_firmware":
        "the SoC's Verilog with its firmware built; test_soc_tree_carries_the_core_and_its_firmware writes the tree",
    **{f"test_boards.py::test_every_board_tree_is_written[{name}]":
       "another Spartan board's ISE tree, written as [mercury]'s is; [icebreaker] and [mercury] stay"
       for name in ("atlys", "mimas", "sk_xc6slx9")},
    **{f"test_boards.py::test_a_receiver_of_sixteen_channels_has_a_pin_for_each_comparator[{name}]":
       "a 16-channel tree of another board, written as [icebreaker]'s is; "
       "test_sixteen_comparators_have_pins_of_their_own checks every board's pins"
       for name in ("atlys", "mercury", "mimas", "sk_xc6slx9")},
    **{f"test_boards.py::test_receiver_fits_every_family[{family}]":
       "Yosys synthesis for another family; [ice40] stays" for family in ("xc3sa", "xc6s")},
    # The full formal proofs and most mutants (each property can fail); the bus proof and a
    # mutant of each file stay in the contributor's tier.
    "test_formal.py::test_capture_invariants_are_proven":
        "k-induction of the capture unit at depth 40; its mutants (test_each_property_can_fail) are quick",
    "test_formal_ring.py::test_the_ring_is_consistent":
        "k-induction of the record ring; its mutants (test_each_ring_property_can_fail) are quick",
    "test_formal_edges.py::test_the_centre_words_are_the_edges_sums":
        "bounded check of the edge store to depth 19, minutes; its two mutants fail quickly",
    "test_formal_ring.py::test_each_ring_property_can_fail[deeper compare-GONE]":
        "a 36-deep counterexample search; the other ring mutants are quick",
    "test_formal_ring.py::test_each_ring_property_can_fail[reads the other slot-WHOLE]":
        "a 36-deep counterexample search; the other ring mutants are quick",
    "test_formal.py::test_each_property_can_fail[phantom acceptance]":
        "a 40-deep counterexample search; [phantom trigger] and the opening after a close are quick",
    "test_formal.py::test_each_property_can_fail[wider window]":
        "a 40-deep counterexample search; [phantom trigger] and the opening after a close are quick",
    "test_formal.py::test_each_property_can_fail[shorter guard]":
        "a 40-deep counterexample search; [phantom trigger] and the opening after a close are quick",
    "test_formal_ring.py::test_each_ring_property_can_fail[ignores commits-GONE]":
        "a 36-deep counterexample search; [silent drops-COUNT] is the quick one",
    "test_formal_ring.py::test_each_ring_property_can_fail[always ready-REPLACED]":
        "a 36-deep counterexample search; [silent drops-COUNT] is the quick one",
    "test_formal_ring.py::test_each_ring_property_can_fail[believes all committed-UNCOUNTED]":
        "a 36-deep counterexample search; [silent drops-COUNT] is the quick one",
    "test_formal_edges.py::test_each_centre_property_can_fail[fall not late]":
        "a 19-deep counterexample search; [count one more] is the other",
    "test_formal_bus.py::test_each_bus_property_can_fail[hides a late answer-*":
        "a counterexample search; the bus proof and [ignores aborts] stay in the contributor's tier",
    "test_formal_bus.py::test_each_bus_property_can_fail[answers twice-*":
        "a counterexample search; the bus proof and [ignores aborts] stay in the contributor's tier",
    "test_formal_bus.py::test_each_bus_property_can_fail[ack with err-*":
        "a counterexample search; the bus proof and [ignores aborts] stay in the contributor's tier",
    "test_verilog.py::test_generated_verilog_passes_verilator_lint[2-52e6]":
        "Verilator's lint of another configuration; [3-50e6] is the default's",
    "test_verilog.py::test_generated_verilog_passes_verilator_lint[4-100e6]":
        "Verilator's lint of another configuration; [3-50e6] is the default's",
    # Long equivalence runs and traces.
    "test_fast_forward.py::test_every_scenario_is_the_same_with_and_without_fast_forward[alo-room]":
        "a long scenario simulated with and without the fast-forward; [stations] and [async-bench] are quick",
    "test_fast_forward.py::test_a_random_program_sees_the_same_with_and_without_fast_forward":
        "hypothesis programs each simulated twice on Verilator; the scenarios and the corpus stay",
    "test_sim.py::test_both_backends_give_identical_records":
        "a whole scenario on Amaranth's simulator; tests/test_recordings.py plays one file on both backends",
    "test_uart_bridge.py::test_firmware_over_the_uart_gets_the_same_records_as_over_the_bus":
        "the firmware model's whole run over a simulated UART; test_register_reads_writes_and_errors_over_the_uart",
    "test_fast_forward.py::test_every_scenario_is_the_same_with_and_without_fast_forward[sync-bench]":
        "every cycle of a 2 s scenario simulated; the other scenarios and the corpus are quick",
    "test_fast_forward.py::test_a_verilator_trace_shows_every_cycle_and_its_save_file_names_real_signals":
        "a trace of every cycle written and read back",
    "test_new_user.py::test_ctrl_c_in_analyze_is_one_line_and_leaves_no_process[12.0]":
        "Ctrl-C in the analysis's work, 12 s in; [3.0] interrupts it in the cluster's start",
    "test_new_user.py::test_analyze_leaves_diverged_fixes_out_and_counts_them":
        "a second analysis on a Dask cluster (two spacings, 713 points); "
        "test_experiment.py::test_analyze_and_demo_json_on_standard_output is the analysis's smoke",
    **{f"test_engine_recordings.py::test_every_scenario_gives_the_same_records[{case}]":
       "a long scenario simulated every cycle on both receive-path structures; "
       "[50000000.0-async-bench] and [50000000.0-stations] stay"
       for case in ("1000000.0-alo-room", "1000000.0-sync-bench", "50000000.0-sync-bench")},
    **{f"test_engine_path.py::test_the_same_records[{case}-block]":
       "a case of both structures side by side again, the engine's state in block RAM; "
       "[one burst-block], [two measures-block], [glitches-block] and [restart in a burst-block] stay"
       for case in ("echoes in the guard", "a missing channel", "a lone train, then a burst", "toa",
                    "toa without arrival", "wrap", "clear", "disable", "ringing past the guard", "rejected",
                    "one pulse required", "long high times", "centre pulses 3")},
    **{f"test_engine_path.py::test_a_burst_that_outlasts_the_guard[{start}-block]":
       "the guard's end at another phase, the engine's state in block RAM; [100-block] and [112-block] stay"
       for start in (103, 106, 109, 115, 118, 121)},
    # The demo, the benchmark, the SoC running its firmware.
    "test_experiment.py::test_small_demo_reproduces_the_experiment":
        "the demo's whole pipeline; test_analyze_and_demo_json_on_standard_output runs a short one",
    "test_experiment.py::test_the_table_is_the_same_on_one_dask_worker_and_on_two": "the demo on a Dask cluster, twice",
    "test_experiment.py::test_demo_without_error_sources_is_exact":
        "a demo run without error sources; test_analyze_and_demo_json_on_standard_output runs a short one",
    "test_experiment.py::test_coarse_analysis_matches_seed_002":
        "the error analysis on a grid; test_analyze_and_demo_json_on_standard_output runs a short one",
    "test_experiment.py::test_the_analysis_is_the_same_on_one_dask_worker_and_on_two":
        "the analysis on a Dask cluster, twice",
    "test_experiment.py::test_demo_on_the_soc_gives_the_fixed_point_fixes":
        "the demo's waveforms through the SoC's firmware on a simulated CPU",
    "test_bench.py::test_quick_bench_produces_every_figure": "the benchmark: every figure measured",
    "test_soc.py::test_firmware_under_overflow_counts_every_loss_and_uses_no_torn_record":
        "1200 records through the SoC's firmware on a simulated CPU; "
        "test_firmware_fixes_equal_the_fixed_point_ones_on_the_same_waveforms is the short one",
    "test_recordings.py::test_a_long_recording_traced_takes_verilator":
        "builds the tracing Verilator model and traces 240 000 cycles",
    "test_verilator_build.py::test_a_twelve_channel_capture_runs_on_verilator":
        "compiles a 12-channel peripheral (minutes); test_a_failed_build_leaves_no_directory_behind is quick",
    "test_verilator_build.py::test_a_model_split_into_many_files_builds_and_runs":
        "compiles Verilator's run-time library (a 12- or 16-channel peripheral is split the same way)",
}


def _slow_keys(nodeid):
    """The SLOW keys naming ``nodeid`` (``…/test_x.py::name[id]``): the test, the
    parametrization, or a ``name[id-*`` prefix (for ids that hold a path)."""
    name = nodeid.split("::", 1)[0].rsplit("/", 1)[-1] + "::" + nodeid.split("::", 1)[1]
    return [key for key in (name, name.split("[", 1)[0]) if key in SLOW] + \
           [key for key in SLOW if key.endswith("*") and name.startswith(key[:-1])]


@pytest.hookimpl(tryfirst=True)        # before -k and -m deselect: every collected test is seen
def pytest_collection_modifyitems(config, items):
    matched, files = set(), set()
    for item in items:
        files.add(item.nodeid.split("::", 1)[0].rsplit("/", 1)[-1])
        keys = _slow_keys(item.nodeid)
        if keys:
            item.add_marker(pytest.mark.slow(reason=SLOW[keys[0]]))
            matched.update(keys)
    for key in SLOW:
        if key.split("::", 1)[0] in files and key not in matched:
            config.issue_config_time_warning(pytest.PytestWarning(f"tests/conftest.py: SLOW names {key}, "
                                                                  f"which no collected test is"), stacklevel=2)
