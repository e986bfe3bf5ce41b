"""Both edges of the first pulses of each train, through the whole peripheral: the checker
times them, the capture unit sums them, the ring carries them, the firmware decodes them."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hdl.params import ReceiveParams
from sim.capture import CaptureSettings, capture
from sim.waveform import Waveform
from tier import examples

CLK = 1e6                       # the carrier period is 25 cycles
PARAMS = ReceiveParams(clk_freq=CLK, channels=3, max_window_s=0.01)
SETTINGS = dict(period_min_s=21e-6, period_max_s=29e-6, min_high_s=2e-6, pulses=3,
                window_s=400e-6, guard_s=1.5e-3)
PHASE = 0.1                     # edges a tenth of a cycle after a sampling edge: cycle n exactly


def t(cycle):
    return (cycle + PHASE) / CLK


def waveform(trains, duration_cyc=None, trigger=None):
    """``trains``: per channel, a list of (rise, fall) in cycles (sorted, disjoint)."""
    signals = {f"rx{k}": np.array([t(c) for pair in pulses for c in pair]) for k, pulses in enumerate(trains)}
    if trigger is not None:
        signals["trig"] = np.array([t(trigger), t(trigger + 2)])
    last = max((p[-1][1] for p in trains if p), default=0)
    return Waveform(signals, t(duration_cyc or last + 100))


def burst(crest, pulses, high, period=25):
    """Pulses of ``high`` cycles centred on ``crest + i * period`` (high even: whole cycles)."""
    return [(crest + i * period - high // 2, crest + i * period + high // 2) for i in range(pulses)]


def run(trains, backend="amaranth", **overrides):
    records, _ = capture(waveform(trains, trigger=overrides.pop("trigger", None)), params=PARAMS,
                         settings=CaptureSettings(**{**SETTINGS, **overrides}), backend=backend)
    return records


def expected_edges(pulses, count):
    """What a record holds of a channel whose accepted train is ``pulses``."""
    first = pulses[0][0]
    return [(r - first, f - first) for r, f in pulses[:count]]


@pytest.mark.parametrize("backend", ["amaranth", "verilator"])
def test_unequal_duty_cycles_give_equal_centres_where_first_edges_differ(backend):
    """Three receivers see the same crests with different amplitudes (high times 4, 10 and
    16 cycles): the first rising edges differ by up to 6 cycles, the walk-free arrivals
    are the crests' differences exactly (the edges fall on whole cycles here; in general
    they agree within a cycle, the sampling's quantum)."""
    crest, highs, offsets = 1000, (4, 10, 16), (0, 37, 81)
    trains = [burst(crest + d, 12, h) for d, h in zip(offsets, highs)]
    [r] = run(trains, backend)
    assert r.valid == 0b111 and not r.flags
    first_edges = [crest + d - h // 2 for d, h in zip(offsets, highs)]
    assert list(r.arrivals_cyc) == [e - first_edges[0] for e in first_edges]      # the walk
    assert list(r.centre_arrivals_cyc) == [d - offsets[0] for d in offsets]       # no walk
    assert r.centre_counts == (8, 8, 8)                                           # CENTRE_PULSES reset
    assert [list(e) for e in r.edges_cyc] == [expected_edges(p, 8) for p in trains]
    # pulse_edges_s: the same reference as arrivals_s (channel 0's first rising edge).
    for k, edges in enumerate(r.pulse_edges_s):
        assert np.allclose(edges, [[(r0 - trains[0][0][0]) / CLK, (f0 - trains[0][0][0]) / CLK]
                                   for r0, f0 in trains[k][:8]])


def test_centre_pulses_sets_how_many_pulses_and_a_short_train_uses_what_it_has():
    trains = [burst(1000, 12, 8), burst(1020, 4, 8), burst(1040, 12, 6)]
    [r] = run(trains, centre_pulses=5)
    assert r.centre_counts == (5, 4, 5)
    assert [list(e) for e in r.edges_cyc] == [expected_edges(p, n) for p, n in zip(trains, (5, 4, 5))]
    assert r.centre_arrivals_cyc == (0, 20, 40)


def test_glitches_are_not_pulses_and_a_restart_restarts_the_edges():
    """A 1-cycle glitch (below min_high) in a low time is skipped; on channel 2 a pulse off
    the period restarts the train: its first-edge arrival and its edges are the new train's."""
    glitched = burst(1000, 10, 8)
    glitched.insert(3, (1000 + 2 * 25 + 10, 1000 + 2 * 25 + 11))
    early = [(700, 706), (740, 746)]                 # 40 cycles apart: off the period window
    restarted = early + burst(1040, 10, 8)
    [r] = run([glitched, burst(1020, 10, 8), restarted])
    clean = [p for p in glitched if p[1] - p[0] >= 2]
    assert [list(e) for e in r.edges_cyc] == [expected_edges(clean, 8), expected_edges(burst(1020, 10, 8), 8),
                                               expected_edges(burst(1040, 10, 8), 8)]
    assert r.centre_arrivals_cyc == (0, 20, 40)


def test_a_missing_channel_has_no_edges_and_toa_mode_refers_to_the_trigger():
    trains = [burst(1000, 10, 8), [], burst(1050, 10, 4)]
    [r] = run(trains)
    assert r.valid == 0b101 and "timeout" in r.flags
    assert r.edges_cyc[1] == () and r.centre_arrivals_cyc[1] is None
    assert r.centre_arrivals_cyc[2] == 50 and r.pulse_edges_s[1] == []
    [r] = run(trains, mode="toa", trigger=900)
    # The trigger's rising edge is timed like a comparator's: the crests are 100 and 150
    # cycles after it.
    assert r.mode == "toa" and r.centre_arrivals_cyc[0] == 100 and r.centre_arrivals_cyc[2] == 150


@settings(max_examples=examples(15), deadline=None)
@given(st.lists(st.tuples(st.integers(2, 12), st.integers(-2, 2)), min_size=3, max_size=11),
       st.integers(0, 24), st.integers(1, 8))
def test_edges_of_random_trains_match_the_pulses(shape, shift, centre_pulses):
    """Random high times and jitter (within the period window): channel 1's record holds
    the first ``centre_pulses`` pulses exactly, and its walk-free arrival is their mean
    centre; the reference channel is a plain burst."""
    start, pulses = 1000 + shift, []
    for i, (high, jitter) in enumerate(shape):
        rise = start + 25 * i + jitter
        pulses.append((rise, rise + high))
    [r] = run([burst(1000, 10, 8), pulses, []], centre_pulses=centre_pulses)
    n = min(centre_pulses, len(pulses))
    assert list(r.edges_cyc[1]) == expected_edges(pulses, n)
    # The mean centre, brought back to the first pulse by (n - 1) / 2 nominal periods.
    mean_centre = sum(a + b for a, b in pulses[:n]) / (2 * n) - (n - 1) / 2 * 25
    assert r.centre_arrivals_cyc[1] == pytest.approx(mean_centre - 1000)
