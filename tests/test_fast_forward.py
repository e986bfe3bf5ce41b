"""The fast-forward of the Verilator backend (soc.peripheral.Peripheral, sim/verilator): a
run that jumps over the cycles in which only counters change makes the same records and
the same register reads, at the same cycles, as one that simulates every cycle."""

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hdl.params import ReceiveParams
from sim.capture import CaptureSettings, capture, quantize_edges
from sim.formats import read_waveform
from sim.scenarios import SCENARIOS, load_scenario
from sim.verilator import VerilatedPeripheral, build_library
from soc.regmap import RegisterMap

ROOT = Path(__file__).resolve().parents[1]
CORPUS = [(ROOT / "tests" / "data" / name, mapping) for name, mapping in (
    ("icarus.vcd", {}), ("ghdl.vcd", {}), ("verilator.vcd", {}), ("pyvcd.vcd", {}),
    ("sigrok-demo.vcd", {"D0": "rx0", "D1": "rx1", "D2": "rx2"}),
    ("sigrok-demo.csv", {"D0": "rx0", "D1": "rx1", "D2": "rx2"}))] + [(ROOT / "examples" / "alo-room.vcd", {"D0": "rx0", "D1": "rx1", "D2": "rx2"})]


def both_ways(waveform, settings):
    """Records (as dicts), bus log and info with and without the fast-forward."""
    params = ReceiveParams(channels=waveform.channels)
    runs = []
    for fast_forward in (False, True):
        log = []
        records, info = capture(waveform, params=params, settings=settings, backend="verilator",
                                fast_forward=fast_forward, bus_log=log)
        runs.append(([r.as_dict() for r in records], log, info))
    return runs


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_is_the_same_with_and_without_fast_forward(name):
    scenario = load_scenario(name)
    (records, log, slow), (ff_records, ff_log, fast) = both_ways(scenario.waveform(), CaptureSettings(mode=scenario.mode))
    assert records and ff_records == records
    assert ff_log == log          # every access: its cycle, address, value, data and error
    assert slow["skipped_cycles"] == 0
    # Most of a scenario is silence or guard time (measured: 93-99 % is left out); far
    # less would mean the fast-forward stopped working.
    assert fast["skipped_cycles"] > 0.8 * fast["cycles"]


@pytest.mark.parametrize("path, mapping", CORPUS, ids=[p.name for p, _ in CORPUS])
def test_every_recording_of_the_corpus_is_the_same_with_and_without_fast_forward(path, mapping):
    (records, log, _), (ff_records, ff_log, fast) = both_ways(read_waveform(path, mapping=mapping), CaptureSettings())
    assert ff_records == records and ff_log == log
    assert fast["skipped_cycles"] > 0


# --- Random programs: inputs and bus accesses at random cycles, every setting written -----

REGMAP = RegisterMap()          # the default configuration (its models are built for other tests too)
P = REGMAP.params
RECORD_WORDS = REGMAP.ring_depth * REGMAP.record.stride


@st.composite
def bursts(draw):
    """Events (cycle, rx bits | trigger << channels): bursts near the carrier's period,
    glitches, trigger edges, and long silences between them."""
    changes = {}

    def pulse(bit, at, high):
        changes.setdefault(at, []).append((bit, 1))
        changes.setdefault(at + high, []).append((bit, 0))

    at = 0
    for _ in range(draw(st.integers(1, 4))):
        at += draw(st.integers(1, 200_000))
        trigger = draw(st.booleans())
        if trigger:
            pulse(P.channels, at, draw(st.integers(1, 5000)))
        for k in range(P.channels):
            start = at + draw(st.integers(0, 4000))
            period = draw(st.integers(P.carrier_cyc - 40, P.carrier_cyc + 40))
            high = draw(st.integers(1, period - 2))
            for n in range(draw(st.integers(0, 14))):
                pulse(k, start + n * period, high)
        for _ in range(draw(st.integers(0, 3))):        # glitches, or a comparator stuck high
            pulse(draw(st.integers(0, P.channels - 1)), at + draw(st.integers(0, 60_000)),
                  draw(st.sampled_from([1, 2, 3, 50_000])))
    level, cycles, levels = 0, [], []
    for cycle in sorted(changes):
        for bit, value in changes[cycle]:
            level = level | (1 << bit) if value else level & ~(1 << bit)
        cycles.append(cycle)
        levels.append(level)
    return cycles, levels


SETTING_VALUES = {
    "WINDOW": st.one_of(st.integers(0, 80), st.integers(0, 20_000)),
    "GUARD": st.one_of(st.integers(0, 80), st.integers(0, 200_000)),   # around the margin, and long
    "PULSES_REQUIRED": st.integers(1, 12),
    "PERIOD_MIN": st.integers(1, 1300),
    "PERIOD_MAX": st.integers(1000, 4094),
    "MIN_HIGH": st.one_of(st.integers(1, 30), st.integers(1, 4095)),
    "CTRL": st.integers(0, 0x107),
    "ACK": st.integers(0, 20),
    "STATUS": st.sampled_from([0, 1 << 24, 7 << 24]),
}
READABLE = ["STATUS", "SEQ", "OVERFLOWS", "TIMESTAMP", "ACK", "CTRL", "WINDOW", "GUARD"]

operation = st.one_of(
    st.tuples(st.just("run"), st.integers(1, 200_000)),
    st.tuples(st.just("irq"), st.integers(1, 200_000)),
    st.tuples(st.just("read"), st.sampled_from(READABLE)),
    st.tuples(st.just("ring"), st.integers(0, RECORD_WORDS - 1)),
    st.sampled_from(sorted(SETTING_VALUES)).flatmap(lambda name: st.tuples(st.just("write"), st.just(name),
                                                                           SETTING_VALUES[name])),
)


def play(library, events, program):
    """Run ``program`` on a fresh model; return what every operation saw, with its cycle.
    ``("run", n)`` runs n cycles, ``("irq", n)`` as many or until the interrupt,
    ``("until", c)`` up to cycle c."""
    model = VerilatedPeripheral(library, P.channels)
    seen = []
    try:
        model.load(*events)
        for op in program:
            if op[0] == "until":
                seen.append((op, model.cycle, model.run(op[1])))
            elif op[0] in ("run", "irq"):
                stopped = model.run(model.cycle + op[1], stop_on_irq=op[0] == "irq")
                seen.append((op, model.cycle, stopped))
            elif op[0] == "write":
                seen.append((op, model.cycle, model.bus(REGMAP.address(op[1]) // 4, True, op[2])))
            elif op[0] == "read":
                seen.append((op, model.cycle, model.bus(REGMAP.address(op[1]) // 4, False, 0)))
            else:
                seen.append((op, model.cycle, model.bus(REGMAP.RING_BASE // 4 + op[1], False, 0)))
        return seen, model.skipped
    finally:
        model.close()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(events=bursts(), program=st.lists(operation, min_size=1, max_size=14))
def test_a_random_program_sees_the_same_with_and_without_fast_forward(events, program):
    """Bursts, glitches, a stuck comparator and trigger edges; settings, CLEAR, ACK and
    STATUS written and registers and the ring read at random cycles, in both modes and with
    guard times around the fast-forward's margin: every access returns the same data at
    the same cycle, and every run stops at the same cycle."""
    program = [("write", "CTRL", 0b101), *program, ("run", 800_000), ("read", "STATUS"), ("read", "SEQ")]
    slow, skipped_slow = play(build_library(REGMAP), events, program)
    fast, _ = play(build_library(REGMAP, fast_forward=True), events, program)
    assert fast == slow
    assert skipped_slow == 0



@pytest.mark.parametrize("mode", ["dtoa", "toa"])
def test_the_guard_time_ends_on_the_same_cycle(mode):
    """A burst (with its trigger in TOA mode), then STATUS read once, at every cycle around
    the end of the guard time: the fast-forward leaps over the guard time and must land
    so that GUARDING falls on the same cycle, and a burst right after it opens the
    same measure."""
    guard = 30_000          # the burst's checkers are waiting (4096 cycles after its end) well before it ends
    burst = [(10_000 + n * P.carrier_cyc + d, level) for n in range(8) for d, level in ((0, 0b1111), (300, 0))]
    events = ([c for c, _ in burst], [lv if mode == "toa" else lv & 0b111 for _, lv in burst])
    ctrl = 0b111 if mode == "toa" else 0b101
    setup = [("write", "GUARD", guard), ("write", "CTRL", ctrl)]
    slow, fast = build_library(REGMAP), build_library(REGMAP, fast_forward=True)
    # Where GUARDING falls, cycle by cycle.
    seen, _ = play(slow, events, setup + [("until", 40_000)] +
                   [op for _ in range(500) for op in (("run", 20), ("read", "STATUS"))])
    guarding = [(cycle, answer[0] >> 17 & 1) for op, cycle, answer in seen if op == ("read", "STATUS")]
    end = next(cycle for (cycle, g), (_, before) in zip(guarding[1:], guarding) if before and not g)
    for at in range(end - 60, end + 10):
        program = setup + [("until", at), ("read", "STATUS"), ("read", "TIMESTAMP")]
        assert play(fast, events, program)[0] == play(slow, events, program)[0], at


def test_a_verilator_trace_shows_every_cycle_and_its_save_file_names_real_signals(tmp_path):
    """`capture(..., backend="verilator", vcd=...)` (the demo's measure.vcd): the same
    records as without a trace, a VCD that runs to the last simulated cycle (a trace is
    never fast-forwarded), and a GTKWave save file whose every trace is a signal in it."""
    import re
    w = load_scenario("sync-bench").waveform()
    params = ReceiveParams(clk_freq=10e6, channels=w.channels)       # (a smaller trace)
    settings = CaptureSettings(mode="toa", window_s=3e-4, guard_s=3e-4)
    vcd = tmp_path / "measure.vcd"
    traced, info = capture(w, params=params, settings=settings, backend="verilator", vcd=vcd)
    plain, _ = capture(w, params=params, settings=settings, backend="verilator")
    assert [r.as_dict() for r in traced] == [r.as_dict() for r in plain] and traced
    assert info["skipped_cycles"] == 0
    text = vcd.read_text()
    last = int(re.findall(r"^#(\d+)$", text, re.M)[-1])
    # ps, two dumps a 100 ns cycle: to the end of the run and the firmware's last reads.
    assert 0 <= last - (2 * info["cycles"] - 1) * 50_000 < 2 * 20 * 50_000
    # Every $var under its scope path, as GTKWave names it (TOP.peripheral.receive.open).
    names, scope = set(), []
    for line in text[:text.index("$enddefinitions")].splitlines():
        words = line.split()
        if words[:1] == ["$scope"]:
            scope.append(words[2])
        elif words[:1] == ["$upscope"]:
            scope.pop()
        elif words[:1] == ["$var"]:
            names.add(".".join([*scope, words[4] + (words[5] if words[5] != "$end" else "")]))
    traces = re.findall(r"^([A-Za-z_].*)$", (tmp_path / "measure.gtkw").read_text(), re.M)
    assert len(traces) >= 10 and set(traces) <= names, set(traces) - names
