"""Waveform physics, logic-analyzer formats, and the capture harness on both backends."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hdl.params import ReceiveParams
from sim.capture import CaptureSettings, capture, settle_cycles
from sim.formats import (read_edges_csv, read_sampled_csv, read_vcd, read_waveform, write_edges_csv,
                         write_sampled_csv, write_vcd)
from sim.physics import Channel, Emission, Room, synthesize, image_sources
from sim.playback import Burst
from sim.scenarios import SCENARIOS
from sim.waveform import Waveform, WaveformError
from sw.alo_exact import exact
from sw.alo import wrap_angle


ROOT = Path(__file__).resolve().parent.parent
TX = (0.0, 0.0, 2.8)
TRIANGLE = np.array([[1.0, 1.0, 0.0], [1.03, 1.0, 0.0], [1.0, 1.03, 0.0]])


# --- Physics ---------------------------------------------------------------------------

@pytest.mark.parametrize("gain", [2.0, 8.0])
def test_arrival_differences_match_geometry_within_a_clock_period(gain):
    w = synthesize([Emission(0.001, TX, 8)], TRIANGLE, [Channel(gain=gain)] * 3, room=None)
    arrival = np.array(w.truth["emissions"][0]["arrival_s"])
    first_edges = np.array([w.signals[f"rx{k}"][0] for k in range(3)])
    # Matched channels well above threshold cross at the same phase: first-edge differences
    # are the geometric ones within a 50 MHz period (20 ns). (Just above threshold, the
    # 0.3 % amplitude difference across 3 cm shifts a crossing by a few tens of ns: a real
    # property of threshold detection, which the error budget's mismatch term covers.)
    assert np.abs((first_edges - first_edges[0]) - (arrival - arrival[0])).max() < 20e-9


def test_weaker_channels_cross_later_cycle_slips_from_the_physics():
    slips = []
    for gain in (1.0, 0.6, 0.35):
        w = synthesize([Emission(0.001, TX, 12)], TRIANGLE[:1], [Channel(gain=gain)], room=None)
        onset = w.truth["emissions"][0]["arrival_s"][0]
        slips.append(int((w.signals["rx0"][0] - onset) // 25e-6))
    assert slips == sorted(slips) and slips[-1] >= slips[0] + 2


def test_first_edge_walk_grows_with_gain_mismatch_while_the_pulse_centres_do_not():
    """Two receivers at one point, the second's gain 1.5 to 3 times the first's, each with
    its own Q (5.0 and 6.2, within the demo's ±15 % of the nominal 5.6), at carrier phases
    all round: the stronger crosses the threshold earlier, so the first rising edges differ
    by microseconds, growing with the gain (and by a whole period when the stronger crosses
    a period earlier); the mean centres of the first 8 high runs (brought back to the
    first pulse) stay together but for whole periods."""
    def first_and_centre(w, k):
        e = w.signals[f"rx{k}"]
        rises, falls = e[0:16:2], e[1:16:2]
        return rises[0], np.mean((rises + falls) / 2) - 3.5 * 25e-6
    for phase in np.linspace(0, 2 * np.pi, 7, endpoint=False):
        walk, centre = [], []
        for gain in (1.5, 2.0, 3.0):
            w = synthesize([Emission(0.0005, TX, 8, phase_rad=phase)], np.array([TRIANGLE[0]] * 2),
                           [Channel(gain=1.0, q=5.0), Channel(gain=gain, q=6.2)], room=None)
            (f0, c0), (f1, c1) = first_and_centre(w, 0), first_and_centre(w, 1)
            walk.append(f0 - f1)
            centre.append(abs(c0 - c1 - 25e-6 * np.round((c0 - c1) / 25e-6)))
        # Measured: 0.8 to 3.1 µs within a period, 23 to 26 µs across one.
        assert walk == sorted(walk) and walk[0] > 0.5e-6 and walk[-1] - walk[0] > 1.5e-6, walk
        # The centres within 0.15 µs but for whole periods (measured 3-92 ns: the S-shaped
        # ring-up leaves each high run a little asymmetric, and the Q's differ): against
        # the microseconds of walk, and far from a period.
        assert max(centre) < 0.15e-6, centre


def test_slip_rate_rises_as_gain_falls():
    rng = np.random.default_rng(0)
    rates = []
    for gain in (1.0, 0.45):
        late = 0
        for _ in range(30):
            w = synthesize([Emission(0.001, TX, 12)], TRIANGLE[:1], [Channel(gain=gain, noise=0.02)],
                           room=None, rng=rng)
            onset = w.truth["emissions"][0]["arrival_s"][0]
            late += (w.signals["rx0"][0] - onset) > 2 * 25e-6
        rates.append(late / 30)
    assert rates[1] > rates[0]


def test_echo_arrives_at_the_image_source_delay():
    room = Room(size=(10.0, 10.0, 3.0), origin=(-5.0, -5.0, 0.0), reflection=0.8, max_order=1)
    source, receiver = (0.0, 0.0, 1.5), np.array([[0.5, 0.0, 1.5]])
    images, orders = image_sources(source, room)
    assert len(images) == 7 and sorted(orders.tolist()) == [0, 1, 1, 1, 1, 1, 1]
    w = synthesize([Emission(0.001, source, 4)], receiver, room=room, tail_s=2e-3)
    echoes = w.truth["emissions"][0]["echo_s"][0]
    floor = min(echoes)                                  # floor and ceiling: 1.5 m away
    expect = 0.001 + np.hypot(0.5, 3.0) / w.truth["speed_m_s"]
    assert abs(floor - expect) < 1e-9
    rises = w.signals["rx0"][::2]
    direct_end = 0.001 + 0.5 / w.truth["speed_m_s"] + 4 * 25e-6 + 10 * 95e-6
    later = rises[rises > direct_end]
    # The comparator fires again within a few carrier periods after the echo's arrival.
    assert len(later) and floor <= later[0] < floor + 5 * 25e-6


def test_a_piston_beam_and_the_images_mirrors():
    """The pattern of a baffled piston of a 60° beam: 1 on the axis, half (-6 dB) at 30°,
    its first null near 43°... nothing behind it; each image says along which axes it is
    mirrored (the ray it sends, mirrored back, left the source)."""
    from sim.physics import Transducer
    t = Transducer(beam_deg=60)
    d = t.directivity(np.cos(np.radians([0.0, 30.0, 91.0, 180.0])))
    np.testing.assert_allclose(d, [1.0, 0.5, 0.0, 0.0], atol=1e-4)     # (2.2152: 2 J1(x)/x = 1/2 to 1e-4)
    np.testing.assert_allclose(Transducer().directivity([1.0, 0.0, -1.0]), 1.0)
    with pytest.raises(ValueError, match="beam angle must be between 0 and 180 degrees, not 0"):
        Transducer(beam_deg=0)
    room = Room(size=(10.0, 10.0, 3.0), origin=(-5.0, -5.0, 0.0), reflection=0.8, max_order=1)
    images, orders, mirrors = image_sources((0.0, 0.0, 1.5), room, mirrors=True)
    for image, order, mirror in zip(images, orders, mirrors):
        assert (mirror == -1).sum() == order
        moved = np.nonzero(np.abs(image - (0.0, 0.0, 1.5)) > 1e-12)[0]
        assert np.all(mirror[moved] == -1)


# --- The channel the estimator does not share (issue 32: two resonators, noise always) ---

def _ode_envelope(t, burst_s, q_tx, q_rx, detune_tx_hz, detune_rx_hz):
    """The two resonators' complex-baseband equations integrated numerically (an
    independent check of sim.physics.cascade_envelope's closed form)."""
    from scipy.integrate import solve_ivp
    poles = [-np.pi * (40e3 + d) / q + 2j * np.pi * d for q, d in ((q_tx, detune_tx_hz), (q_rx, detune_rx_hz))]

    def rhs(x):
        def f(_, y):
            return [poles[0] * y[0] - poles[0].real * x, poles[1] * y[1] - poles[1].real * y[0]]
        return f
    on = solve_ivp(rhs(1.0), (0, burst_s), [0j, 0j], rtol=1e-10, atol=1e-13, dense_output=True)
    off = solve_ivp(rhs(0.0), (burst_s, t[-1]), on.y[:, -1], rtol=1e-10, atol=1e-13, dense_output=True)
    return np.where(t < burst_s, on.sol(np.minimum(t, burst_s))[1], off.sol(np.maximum(t, burst_s))[1])


@pytest.mark.parametrize("q_tx, q_rx, detune_tx, detune_rx", [(5.6, 5.6, 0.0, 0.0), (4.8, 6.4, 0.0, 0.0),
                                                               (5.0, 6.2, 400.0, -250.0)])
def test_the_cascade_envelope_is_the_two_resonators_equations(q_tx, q_rx, detune_tx, detune_rx):
    """The closed form (equal Q's included, and detuned parts, whose ring-up also turns the
    carrier's phase) against the equations integrated numerically, through the ring-up, the
    steady state of a long gate and the ring-down after it."""
    from sim.physics import cascade_envelope
    burst = 60 / 40e3                                   # 60 periods: 29 time constants, steady
    t = np.linspace(0, burst + 1e-3, 6001)
    closed = cascade_envelope(t, burst, q_tx, q_rx, detune_tx, detune_rx)
    np.testing.assert_allclose(closed, _ode_envelope(t, burst, q_tx, q_rx, detune_tx, detune_rx), atol=1e-8)
    # Steady state: each resonator's 1 / (1 - j dw tau).
    steady = np.prod([1 / (1 - 2j * np.pi * d * q / (np.pi * (40e3 + d))) for q, d in ((q_tx, detune_tx),
                                                                                         (q_rx, detune_rx))])
    assert closed[np.searchsorted(t, burst) - 1] == pytest.approx(steady, abs=1e-8)
    # Rung down 1 ms after the gate (e^-20 of the slower, times 20).
    assert abs(closed[-1]) < 1e-6


def test_the_cascade_rises_s_shaped_and_slower_than_either_resonator():
    """SYSTEM.md §7.1: the rise is slower and S-shaped at its start. The closed form of the
    brief (``1 - (t1 e^{-t/t1} - t2 e^{-t/t2}) / (t1 - t2)``), its slope 0 at the onset
    (where a single resonator's is 1 / tau), its 10-90 % rise longer than a single
    resonator's of either Q (tau ln 9), and the nominal pair at 63 % after about 4 periods,
    as the single Q-12 resonator was."""
    from sim.physics import Q_RX, Q_TX, cascade_envelope
    t = np.linspace(0, 2e-3, 200001)
    for q1, q2 in ((4.8, 6.4), (Q_TX, Q_RX), (3.0, 12.0)):
        t1, t2 = q1 / (np.pi * 40e3), q2 / (np.pi * 40e3)
        e = cascade_envelope(t, 1.0, q1, q2)
        assert np.abs(e.imag).max() == 0
        if q1 != q2:
            np.testing.assert_allclose(e.real, 1 - (t1 * np.exp(-t / t1) - t2 * np.exp(-t / t2)) / (t1 - t2),
                                       atol=1e-12)
        slope = np.diff(e.real) / np.diff(t)
        assert slope[0] < 1e-3 / max(t1, t2) and slope.argmax() > 0      # 0 at the onset, largest later
        rise = t[np.argmax(e.real >= 0.9)] - t[np.argmax(e.real >= 0.1)]
        assert rise > max(t1, t2) * np.log(9), (q1, q2)
    e = cascade_envelope(t, 1.0, Q_TX, Q_RX).real
    single = 12 / (np.pi * 40e3)                                         # 95.5 µs
    assert t[np.argmax(e >= 1 - np.exp(-1))] == pytest.approx(single, rel=0.02)
    # Equal Q's: 1 - (1 + t / tau) e^{-t / tau}.
    tau = Q_RX / (np.pi * 40e3)
    np.testing.assert_allclose(cascade_envelope(t, 1.0, Q_RX, Q_RX).real, 1 - (1 + t / tau) * np.exp(-t / tau),
                               atol=1e-12)


def test_comparator_pulses_trace_the_cascade_steady_amplitude_and_ring_down():
    """A long burst in free field: in the steady state the comparator is high for the part
    ``(pi - 2 asin(h / A)) / (2 pi)`` of each period of a carrier of amplitude A = the
    transducer's amplitude x gain / distance x absorption; after the gate it keeps firing
    while the cascade rings down, and stops where ``A |y|`` falls below the threshold."""
    from sim.physics import Transducer, absorption_db_per_m, cascade_envelope
    pulses, q_rx, q_tx = 60, 6.0, 5.0
    w = synthesize([Emission(0.001, TX, pulses, q=q_tx, phase_rad=1.0)], TRIANGLE[:1],
                   [Channel(gain=0.5, q=q_rx)], room=None)
    distance = np.linalg.norm(TRIANGLE[0] - TX)
    amp = Transducer().amplitude * 0.5 / distance * 10 ** (-absorption_db_per_m() * distance / 20)
    e = w.signals["rx0"].reshape(-1, 2)
    arrival = w.truth["emissions"][0]["arrival_s"][0]
    steady = e[(e[:, 0] > arrival + 40 * 25e-6) & (e[:, 0] < arrival + 58 * 25e-6)]
    high = np.mean(steady[:, 1] - steady[:, 0]) / 25e-6
    # Within 0.1 % of the amplitude: the 4 MHz synthesis interpolates each crossing (~1 ns).
    assert np.sin(np.pi * (1 - 2 * high) / 2) * amp == pytest.approx(0.1, rel=1e-3)
    t = np.linspace(0, pulses * 25e-6 + 1e-3, 200001)
    env = amp * np.abs(cascade_envelope(t, pulses * 25e-6, q_tx, q_rx))
    stops = arrival + t[np.nonzero(env > 0.1)[0][-1]]
    assert e[-1, 1] > arrival + pulses * 25e-6 + 25e-6        # it rings on after the gate
    assert stops - 25e-6 < e[-1, 1] <= stops


def test_noise_is_band_limited_by_the_receiver_and_its_rms_is_the_channels():
    """White noise through the receiver's resonator (sim.physics.noise_filter): its RMS is
    the one asked for, and most of its power lies near the carrier (a second-order
    resonance's Lorentzian: (2 / pi) atan(2 x 10 kHz Q / f0) = 78 % within ±10 kHz at Q
    5.6; white noise at 4 MHz would have 1 % there)."""
    from scipy.signal import lfilter, welch
    from sim.physics import noise_filter
    b, a, scale = noise_filter(5.6)
    x = lfilter(b, a, scale * 0.03 * np.random.default_rng(0).standard_normal(1 << 21))[10000:]
    assert np.std(x) == pytest.approx(0.03, rel=0.02)      # 0.5 s of a 7 kHz band: ~1 % sampling error
    f, p = welch(x, fs=4e6, nperseg=1 << 14)
    band = np.sum(p[(f > 30e3) & (f < 50e3)]) / np.sum(p)
    assert band == pytest.approx(2 / np.pi * np.arctan(2 * 10e3 * 5.6 / 40e3), abs=0.03)
    # Through synthesize, with no burst at all: the comparator at the noise's RMS is high
    # 15.9 % of the time (a Gaussian above one standard deviation), and it follows the
    # carrier: high again a period later far more often than at random (measured 0.44: the
    # resonance's correlation e^(-25 µs / 45 µs)), half a period later almost never (white
    # noise would give 0.159 at every lag, as this does 1 ms later). Tolerances: 0.5 s
    # hold some 10^4 correlation times: a few % of sampling error.
    w = synthesize([], TRIANGLE[:1], [Channel(noise=0.05, threshold=0.05)], room=None, duration_s=0.5,
                   rng=np.random.default_rng(1))
    e = w.signals["rx0"]
    assert np.sum(e[1::2] - e[0::2]) / 0.5 == pytest.approx(0.1587, rel=0.05)
    t = np.arange(1e-3, 0.49, 1e-6)

    def high(at):
        return np.searchsorted(e, at, side="right") % 2 == 1
    now = high(t)
    again = {lag: np.mean(now & high(t + lag)) / np.mean(now) for lag in (12.5e-6, 25e-6, 1e-3)}
    assert again[12.5e-6] < 0.02 and again[25e-6] > 0.35
    assert again[1e-3] == pytest.approx(0.1587, abs=0.02)


def test_a_comparator_can_fire_before_the_burst_when_the_noise_is_high():
    """Noise is present the whole time (cascade model): at an RMS of 0.04 (0.4 of the
    threshold) the comparator fires in the 20 ms before a burst arrives; at 0.01 it does not;
    the single model (SINGLE: noise only from the arrival on) never does."""
    from sim.physics import SINGLE
    def before(noise, **kw):
        w = synthesize([Emission(0.02, TX, 8)], TRIANGLE, [Channel(noise=noise)] * 3, room=None,
                       rng=np.random.default_rng(3), **kw)
        first = min(w.truth["emissions"][0]["arrival_s"])
        return sum(int(np.sum(w.signals[f"rx{k}"] < first)) for k in range(3))
    assert before(0.04) > 0
    assert before(0.01) == 0
    assert before(0.04, transducer=SINGLE) == 0


def test_the_carrier_phase_at_arrival_is_drawn_per_emission_and_common_to_receivers():
    """Each emission's carrier phase is drawn (uniform, recorded in the truth) unless given;
    the pulses' crests move by -phase / (2 pi f0) with it, at every receiver alike."""
    from scipy.stats import kstest
    emissions = [Emission(0.001 + 0.01 * k, TX, 8) for k in range(40)]
    w = synthesize(emissions, TRIANGLE, room=None, rng=np.random.default_rng(7))
    phases = np.array([e["phase_rad"] for e in w.truth["emissions"]])
    assert np.all((phases >= 0) & (phases < 2 * np.pi)) and len(set(phases.tolist())) == 40
    assert kstest(phases / (2 * np.pi), "uniform").pvalue > 0.01

    def crests(phase):
        w = synthesize([Emission(0.001, TX, 40, phase_rad=phase)], TRIANGLE, room=None)
        out = []
        for k in range(3):
            e = w.signals[f"rx{k}"].reshape(-1, 2)
            t = w.truth["emissions"][0]["arrival_s"][k]
            late = e[(e[:, 0] > t + 30 * 25e-6) & (e[:, 0] < t + 39 * 25e-6)]
            out.append(np.mean(((late[:, 0] + late[:, 1]) / 2 - t) % 25e-6))
        return np.array(out)
    zero, quarter = crests(0.0), crests(np.pi / 2)
    # Within 2 ns: the linear interpolation of each crossing between 4 MHz samples.
    np.testing.assert_allclose(zero, 6.25e-6, atol=2e-9)           # sin's crest, a quarter period in
    np.testing.assert_allclose((quarter + 12.5e-6) % 25e-6 - 12.5e-6, 0.0, atol=2e-9)     # at 0 (mod 25 µs)


def test_the_channel_is_reproducible_from_the_rng_and_the_truth_has_its_draws():
    emissions = [Emission(0.001, TX, 8, q=5.2), Emission(0.03, TX, 12)]
    channels = [Channel(noise=0.02, q=q) for q in (5.0, 6.0, None)]

    def run(seed):
        return synthesize(emissions, TRIANGLE, channels, rng=np.random.default_rng(seed))
    a, b, c = run(4), run(4), run(5)
    for k in range(3):
        np.testing.assert_array_equal(a.signals[f"rx{k}"], b.signals[f"rx{k}"])
    assert not np.array_equal(a.signals["rx0"], c.signals["rx0"])
    assert a.truth["channel_model"] == "cascade" and a.truth["q_rx"] == [5.0, 6.0, 5.6]
    assert [e["q_tx"] for e in a.truth["emissions"]] == [5.2, 5.6]
    assert [e["phase_rad"] for e in a.truth["emissions"]] == [e["phase_rad"] for e in b.truth["emissions"]]


def test_the_old_single_resonator_model_is_kept():
    """sim.physics.SINGLE: one resonator of Q 12, phase 0 at the arrival: the first edge of
    a strong channel where ``A (1 - e^{-t / tau}) sin(2 pi f0 t)`` first exceeds the
    threshold."""
    from sim.physics import SINGLE, Transducer, absorption_db_per_m
    w = synthesize([Emission(0.001, TX, 8)], TRIANGLE[:1], [Channel(gain=4.0)], room=None, transducer=SINGLE)
    distance = np.linalg.norm(TRIANGLE[0] - TX)
    amp = Transducer().amplitude * 4.0 / distance * 10 ** (-absorption_db_per_m() * distance / 20)
    u = np.linspace(0, 25e-6, 250001)
    first = u[np.argmax(amp * (1 - np.exp(-u / SINGLE.tau_s)) * np.sin(2 * np.pi * 40e3 * u) > 0.1)]
    arrival = w.truth["emissions"][0]["arrival_s"][0]
    # Within 5 ns: the linear interpolation between 4 MHz samples (measured 2.6 ns here,
    # where the envelope is still low and the curve bends between samples).
    assert w.signals["rx0"][0] - arrival == pytest.approx(first, abs=5e-9)
    assert w.truth["channel_model"] == "single" and w.truth["emissions"][0]["phase_rad"] == 0.0


@pytest.mark.parametrize("make, message", [
    (lambda: Emission(0.0, TX, 8, q=0.0), "a transmitter's Q must be a positive number, not 0.0"),
    (lambda: Emission(0.0, TX, 8, phase_rad=float("nan")), "carrier phase must be a finite number of radians"),
    (lambda: __import__("sim.physics").physics.Transducer(model="double"),
     "channel model must be one of cascade, single, not 'double'"),
    (lambda: __import__("sim.physics").physics.Transducer(q_tx=-1), "transducer q_tx must be a positive number"),
])
def test_bad_channel_parameters_are_named(make, message):
    with pytest.raises(ValueError, match=message):
        make()


# --- Formats ---------------------------------------------------------------------------

def sample_waveform():
    w = synthesize([Emission(0.001, TX, 8)], TRIANGLE, trigger=True)
    return w


@pytest.mark.parametrize("writer, tolerance", [(write_vcd, 1e-9), (write_edges_csv, 1e-12),
                                                (lambda w, p: write_sampled_csv(w, p, 20e6), 50e-9)])
def test_round_trip_of_each_format(tmp_path, writer, tolerance):
    w = sample_waveform()
    path = tmp_path / "w.dat"
    writer(w, path)
    back = read_waveform(path)
    assert list(back.signals) == ["rx0", "rx1", "rx2", "trig"]
    for name, times in w.signals.items():
        assert len(back.signals[name]) == len(times)
        # Tolerance: the format's time resolution (1 ns VCD, 12 digits CSV, 50 ns samples).
        assert np.abs(back.signals[name] - times).max() <= tolerance


def test_vcd_written_by_pyvcd_with_other_names_and_a_map(tmp_path):
    from vcd import VCDWriter
    path = tmp_path / "la.vcd"
    with open(path, "w") as f, VCDWriter(f, timescale="10 ns") as vw:
        a = vw.register_var("la", "CH_A", "wire", size=1, init=0)
        b = vw.register_var("la", "CH_B", "wire", size=1, init=0)
        bus = vw.register_var("la", "BUS", "wire", size=4, init=0)
        vw.change(bus, 10, 5)
        for k in range(3):
            vw.change(a, 100 + 2500 * k, 1); vw.change(b, 150 + 2500 * k, 1)
            vw.change(a, 900 + 2500 * k, 0); vw.change(b, 950 + 2500 * k, 0)
    w = read_waveform(path, mapping={"CH_A": "rx0", "CH_B": "rx1"})
    assert list(w.signals) == ["rx0", "rx1"]
    np.testing.assert_allclose(w.signals["rx1"][:2], [1.5e-6, 9.5e-6])
    with pytest.raises(WaveformError, match=r"signal BUS \(as rx1\) is 4 bits wide"):
        read_waveform(path, mapping={"CH_A": "rx0", "BUS": "rx1"})
    with pytest.raises(WaveformError, match="names signal NOPE that the file does not have"):
        read_waveform(path, mapping={"NOPE": "rx0"})
    with pytest.raises(WaveformError, match="the mapping sends CH_A and CH_B to rx0: one signal per input"):
        read_waveform(path, mapping={"CH_A": "rx0", "CH_B": "rx0"})


@pytest.mark.parametrize("args, message", [
    (["examples/alo-room.vcd", "--map", "D0=rx0", "D1=rx0", "D2=rx1"], "the mapping sends D0 and D1 to rx0"),
    (["examples/alo-room.vcd", "--map", "D0=rx0", "D0=rx1", "D2=rx2"], "--map names D0 more than once"),
    (["--map", "D0=rx0", "D1=rx1", "examples/alo-room.vcd"],
     "not 'examples/alo-room.vcd' (a recording goes before --map, or after a -- that ends the mappings)"),
    (["--scenario", "alo-room", "--burst-pulses", "0"], "--burst-pulses must be at least 1 carrier period, not 0"),
    (["--scenario", "alo-room", "--burst-pulses", "8", "--comparator-noise", "-1"],
     "--comparator-noise must be a positive fraction of the threshold, not -1.0"),
])
def test_capture_refuses_a_bad_mapping(args, message):
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "capture", *args], capture_output=True,
                         text=True, cwd=ROOT)
    assert run.returncode == 2 and message in run.stderr, run.stderr[-2000:]
    assert "Traceback" not in run.stderr


def test_sigrok_and_saleae_sampled_csv():
    sigrok = "; CSV, generated by libsigrok\n; Channels (2/8): D0, D1\nTime [s],D0,D1\n0,0,0\n1e-6,1,0\n2e-6,1,1\n3e-6,0,1\n"
    w = read_sampled_csv(sigrok)
    np.testing.assert_allclose(w.signals["D0"], [1e-6, 3e-6])
    saleae = "Time [s],Channel 0,Channel 1\n0.000000000,0,0\n0.000001000,1,1\n"
    # The names as the file has them (they were once renamed Channel_0 behind the user's back).
    assert list(read_sampled_csv(saleae).signals) == ["Channel 0", "Channel 1"]


@pytest.mark.parametrize("header, scale", [("Time [s]", 1.0), ("Time [ms]", 1e-3), ("Time [us]", 1e-6),
                                           ("Time [µs]", 1e-6), ("Time [ns]", 1e-9), ("time_ns", 1e-9),
                                           ("Time (ms)", 1e-3)])
def test_sampled_csv_time_units_come_from_the_header(header, scale):
    w = read_sampled_csv(f"{header},D0\n0,0\n250,1\n500,0\n")
    np.testing.assert_allclose(w.signals["D0"], [250 * scale, 500 * scale])


def test_sampled_csv_without_a_time_unit_is_refused():
    # sigrok-cli -O csv:time=true heads the column "Time" and counts in a unit set by the
    # sample rate: reading it as seconds made a 110 584 710 s recording.
    with pytest.raises(WaveformError, match=r"the time column 'Time' does not say its unit; head it 'Time \[s\]'"):
        read_sampled_csv("; CSV, generated by libsigrok\nTime,D0\n0,0\n10,1\n")
    with pytest.raises(WaveformError, match=r"is in 'fortnights'"):
        read_sampled_csv("Time [fortnights],D0\n0,0\n")


@pytest.mark.parametrize("text", [
    "\ufefftime_s,channel,value\n1e-6,rx0,1\n2e-6,rx1,1\n",                  # a byte-order mark
    "# recorded on the bench\ntime_s,channel,value\n1e-6,rx0,1\n2e-6,rx1,1\n",  # a comment line
    "time_s, channel, value\n1e-6, rx0, 1\n2e-6, rx1, 1\n",                   # spaces after commas
    "time_s;channel;value\n1e-6;rx0;1\n2e-6;rx1;1\n",                         # semicolons
    "time_s\tchannel\tvalue\n1e-6\trx0\t1\n2e-6\trx1\t1\n",                     # tabs
])
def test_edge_csv_variants_are_read_as_edges(tmp_path, text):
    path = tmp_path / "edges.csv"
    path.write_text(text, encoding="utf-8")
    w = read_waveform(path)
    assert list(w.signals) == ["rx0", "rx1"]
    np.testing.assert_allclose(w.signals["rx1"], [2e-6])


def test_semicolon_sampled_csv_scanastudio_style():
    w = read_sampled_csv("Time [s];CH1;CH2\n0;0;0\n1e-6;1;0\n2e-6;1;1\n")
    np.testing.assert_allclose(w.signals["CH2"], [2e-6])


@pytest.mark.parametrize("text, message", [
    ("time_s,channel,value\n1e-6,rx0,1\n0.5e-6,rx0,0\n", "line 3: time 0.5e-6 is not after"),
    ("time_s,channel,value\n1e-6,rx0,1\n2e-6,rx0", "line 3 has 2 fields"),
    ("time_s,channel,value\n1e-6,rx0,7\n", "line 2: value '7' is not 0 or 1"),
])
def test_malformed_edge_csv_names_the_line(text, message):
    with pytest.raises(WaveformError, match=message):
        read_edges_csv(text)


VCD_HEAD = ("$timescale 1 ns $end\n$scope module top $end\n$var wire 1 ! rx0 $end\n"
            "$var wire 1 \" rx1 $end\n$upscope $end\n$enddefinitions $end\n")


@pytest.mark.parametrize("tail, message", [
    ("", "VCD truncated at line 5: the file ends before $enddefinitions"),     # (the head cut)
    ("$dumpvars\n0!\n", "VCD truncated at line 8: the file ends inside $dumpvars (no $end)"),
    ("#0\n0!\n#10\n1!\n#1", "VCD truncated at line 11, in the time stamp #1"),
    ("#0\n0!\n#10\n1!\n#5\n0!\n", "VCD line 11: time goes backwards, #5 after #10"),
    ("#0\nb1", "VCD truncated at line 8: the file ends after the value b1 (no id)"),
    ("#0\n1%\n", "VCD line 8: a value change for id '%', which no $var declares"),
    ("#0\n7!\n", "VCD line 8: '7!' is not a value change"),
    ("#1.5\n", "VCD line 7: time stamp '#1.5' is not a whole number"),
])
def test_malformed_vcd_is_refused_by_line(tail, message):
    text = VCD_HEAD[:-len("$enddefinitions $end\n")] if not tail else VCD_HEAD + tail
    with pytest.raises(WaveformError) as error:
        read_vcd(text)
    assert str(error.value) == message


def test_a_truncated_vcd_read_partially_keeps_what_it_recorded():
    said = []
    w = read_vcd(VCD_HEAD + "#0\n0!\n#10\n1!\n1\"\n#20\n0!\n#1", log=said.append, partial=True)
    assert w.signals["rx0"].tolist() == [10e-9, 20e-9] and w.signals["rx1"].tolist() == [10e-9]
    assert w.truncated == "VCD truncated at line 14, in the time stamp #1"
    assert said == ["VCD truncated at line 14, in the time stamp #1; the recording is read up to #20 (2e-08 s)"]
    with pytest.raises(WaveformError, match="before \\$enddefinitions"):     # nothing to keep
        read_vcd(VCD_HEAD[:60], partial=True)


def test_ghdl_std_logic_and_undefined_values_read_as_a_logic_analyzer_would():
    """GHDL writes std_logic: U before the first assignment, weak H/L from a pull, W and -.
    A logic analyzer sees a weak high as high and anything undefined or floating as low; the
    reader does the same and says once which signals had undefined values."""
    body = "$dumpvars\nU!\nU\"\n$end\n#10\nH!\n1\"\n#20\nL!\nW\"\n#30\n1!\n-\"\n#40\nx!\nz\"\n"
    said = []
    w = read_vcd(VCD_HEAD + body, log=said.append)
    np.testing.assert_allclose(w.signals["rx0"], [10e-9, 20e-9, 30e-9, 40e-9])
    np.testing.assert_allclose(w.signals["rx1"], [10e-9, 20e-9])
    assert said == ["undefined values (x, z, U, W, -) read as low, as a logic analyzer would (rx0: 2, rx1: 4)"]
    assert read_vcd(VCD_HEAD + "#0\n1!\n", log=said.append).signals["rx0"].tolist() == [0.0]
    assert len(said) == 1                                  # nothing to say for a clean file


def test_vcd_is_read_in_one_pass_from_the_file(tmp_path):
    """read_vcd takes lines as they come (a generator here: there is no text to hold) and
    read_waveform hands it the open file; 400 000 value changes read edge for edge
    (build.py bench measures the memory of a 200 MB file)."""
    def lines():
        yield from VCD_HEAD.splitlines(keepends=True)
        for k in range(100_000):
            yield from (f"#{40 * k}\n", "1!\n", "0\"\n", f"#{40 * k + 20}\n", "0!\n", "1\"\n")
    w = read_vcd(lines())
    assert len(w.signals["rx0"]) == 2 * 100_000 and w.signals["rx0"][1] == 20e-9
    assert len(w.signals["rx1"]) == 2 * 100_000 - 1 and w.signals["rx1"][0] == 20e-9   # (low at 0: no edge)
    path = tmp_path / "long.vcd"
    path.write_text("".join(lines()))
    assert read_waveform(path).signals["rx0"].tolist() == w.signals["rx0"].tolist()


def test_a_missing_channel_between_others_is_named(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text("time_s,channel,value\n1e-6,rx0,1\n2e-6,rx2,1\n")
    with pytest.raises(WaveformError, match="signal rx2 has no rx1 before it"):
        read_waveform(path)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=300), st.sampled_from(["vcd", "edges", "sampled"]))
def test_parsers_fail_only_with_the_documented_error(text, fmt):
    prefix = {"vcd": "$timescale 1 ns $end\n", "edges": "time_s,channel,value\n", "sampled": "Time [s],D0\n"}[fmt]
    reader = {"vcd": read_vcd, "edges": read_edges_csv, "sampled": read_sampled_csv}[fmt]
    for candidate in (text, prefix + text):
        try:
            reader(candidate)
        except WaveformError:
            pass


# --- Capture: end to end and the two backends ------------------------------------------

def test_alo_room_end_to_end_within_a_centimetre_and_a_degree():
    scenario = SCENARIOS["alo-room"]
    w = scenario.waveform()
    records, info = capture(w, settings=CaptureSettings(guard_s=0.02), backend="verilator")
    assert [r.flags for r in records] == [(), ()]
    dt = np.array([[r.arrivals_s[1], r.arrivals_s[2]] for r in records])[None]
    tx = np.array([e["position"] for e in scenario.emitters])
    xy, heading, status = exact(dt, tx, scenario.robot["spacing"], w.truth["speed_m_s"])
    assert np.linalg.norm(xy[0] - [scenario.robot["x"], scenario.robot["y"]]) < 0.01
    assert abs(np.degrees(wrap_angle(heading[0] - np.radians(scenario.robot["heading_deg"])))) < 1.0


def equivalence_waveform(clk):
    """Every arrival order, simultaneous arrivals, echoes inside the guard, a glitch, a
    missing channel (timeout) and a burst one pulse short, in 3 ms slots."""
    period = 25e-6
    t = 0.0005
    orders = [(0, 10, 20), (0, 20, 10), (10, 0, 20), (20, 0, 10), (10, 20, 0), (20, 10, 0), (0, 0, 0)]
    edges = {k: [] for k in range(3)}
    for offsets in orders:
        for k, off in enumerate(offsets):
            edges[k].append(Burst(t + off * 1e-6, 8, period, 8e-6))
            edges[k].append(Burst(t + off * 1e-6 + 1.0e-3, 8, period, 8e-6))       # echo inside the guard
        t += 3e-3
    for k in (0, 2):                                                              # channel 1 missing
        edges[k].append(Burst(t + 7e-6 * k, 8, period, 8e-6))
    edges[1].append(Burst(t, 2, period, 8e-6))                                    # one pulse short
    t += 3e-3
    signals = {}
    for k, bursts in edges.items():
        times = sorted(x for b in bursts for x, _, _ in b.edges(k))
        if k == 0:
            times += [t + 1e-4, t + 1e-4 + 0.3e-6]                                # a glitch
        signals[f"rx{k}"] = np.sort(np.array(times))
    return Waveform(signals, t + 1e-3)


def test_both_backends_give_identical_records():
    clk = 2e6     # Amaranth's simulator is slow; the logic is the same at any clock
    params = ReceiveParams(clk_freq=clk, channels=3)
    w = equivalence_waveform(clk)
    st_ = CaptureSettings(window_s=1e-3, guard_s=2e-3)
    fast, info_fast = capture(w, params=params, settings=st_, backend="verilator")
    slow, info_slow = capture(w, params=params, settings=st_, backend="amaranth")
    assert [r.as_dict() for r in fast] == [r.as_dict() for r in slow]
    assert len(fast) == 8 and fast[-1].flags == ("timeout",)
    assert {r.first for r in fast[:6]} == {0, 1, 2}


def test_capture_command_on_the_example_recording_and_a_scenario(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "capture", str(ROOT / "examples" / "alo-room.vcd"),
                          "--map", "D0=rx0", "D1=rx1", "D2=rx2", "--sim", "verilator", "--clk-freq", "10e6"],
                         capture_output=True, text=True)        # (10 MHz: the logic is the same at any clock)
    assert run.returncode == 0, run.stderr
    lines = [json.loads(line) for line in run.stdout.splitlines()]
    assert [d["seq"] for d in lines] == [1, 2] and lines[0]["arrivals_cyc"][0] == 0
    assert set(lines[0]) >= {"seq", "first", "arrivals_s", "arrivals_cyc", "pulses", "flags", "t_first_s"}
    assert "verilator simulated" in run.stderr
    vcd = tmp_path / "trace.vcd"
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "capture", "--scenario", "sync-bench",
                          "--clk-freq", "1e6", "--guard-s", "0.0005", "--window-s", "0.002", "--vcd", str(vcd)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    [record] = [json.loads(line) for line in run.stdout.splitlines()]
    assert record["mode"] == "toa" and abs(record["arrivals_s"][0] - 0.5831 / 343.2) < 2e-5
    assert vcd.exists() and (tmp_path / "trace.gtkw").exists()
    assert "amaranth simulated" in run.stderr


def test_capture_adds_the_ring_up_fit_when_told_the_burst():
    """`--burst-pulses N`: each record gains `ringup_arrivals_s`, referenced like
    `arrivals_s`; on the scenario its differences are within 50 ns of the physics' (the
    demo's scatter is 40-60 ns RMS at 0.1 of the threshold)."""
    from sim.scenarios import load_scenario
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "capture", "--scenario", "alo-room",
                          "--burst-pulses", "8"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    records = [json.loads(line) for line in run.stdout.splitlines()]
    truth = [e["arrival_with_delay_s"] for e in load_scenario("alo-room").waveform().truth["emissions"]]
    assert len(records) == len(truth) == 2
    for record, arrival in zip(records, truth):
        fit = record["ringup_arrivals_s"]
        assert fit[0] == 0 and len(fit) == 3
        assert max(abs(f - (a - arrival[0])) for f, a in zip(fit, arrival)) < 50e-9


def test_signals_left_out_are_named_and_a_file_without_receivers_is_refused(tmp_path):
    path = tmp_path / "la.csv"
    path.write_text("time_s,channel,value\n1e-6,D0,1\n2e-6,D1,1\n3e-6,CLK,1\n")
    with pytest.raises(WaveformError, match=r"has no receiver signal rx0 …; it has D0, D1, CLK: name them "
                                            r"with --map \(--map D0=rx0 D1=rx1 …\)"):
        read_waveform(path)
    notes = []
    w = read_waveform(path, mapping={"D0": "rx0", "D1": "rx1"}, log=notes.append)
    assert list(w.signals) == ["rx0", "rx1"]
    assert notes == ["ignoring signals CLK (not rx0 … or trig; --map renames)"]


def test_toa_mode_without_a_trigger_is_refused():
    w = Waveform({"rx0": np.array([1e-3, 1.1e-3]), "rx1": np.array([1e-3, 1.1e-3]),
                  "rx2": np.array([1e-3, 1.1e-3])}, 2e-3)
    with pytest.raises(ValueError, match="TOA mode needs the trigger signal trig .* the waveform has rx0, rx1, rx2"):
        capture(w, settings=CaptureSettings(mode="toa"))


def test_vcd_with_a_name_in_two_scopes_is_read_and_scoped_names_map(tmp_path):
    """An Icarus-style dump with a task-local `i` in two scopes (and the same receiver in two
    scopes, as Amaranth's traces have it): the file is read; the unique names stay short,
    the repeated ones are scoped, and --map takes scoped names."""
    from vcd import VCDWriter
    path = tmp_path / "icarus.vcd"
    with open(path, "w") as f, VCDWriter(f, timescale="1 ns") as vw:
        i_a = vw.register_var("top.a", "i", "integer", size=1, init=0)
        i_b = vw.register_var("top.b", "i", "integer", size=1, init=0)
        probe0 = vw.register_var("top.dut", "p0", "wire", size=1, init=0)
        probe1 = vw.register_var("top.dut", "p1", "wire", size=1, init=0)
        vw.change(i_a, 5, 1); vw.change(i_b, 6, 1)
        vw.change(probe0, 1000, 1); vw.change(probe1, 1500, 1)
    w = read_waveform(path, mapping={"top.dut.p0": "rx0", "p1": "rx1"})
    assert list(w.signals) == ["rx0", "rx1"]
    np.testing.assert_allclose(w.signals["rx1"], [1.5e-6])
    raw = read_vcd(path.read_text())
    assert {"top.a.i", "top.b.i", "p0", "p1"} <= set(raw.signals)


def test_a_pre_trigger_recording_is_played_from_its_start_and_keeps_its_times():
    """A logic analyzer's capture with samples before its trigger (negative times): the
    same edges 1 ms earlier give the same records, their times 1 ms earlier."""
    from sim.scenarios import SCENARIOS
    params = ReceiveParams(clk_freq=2e6, channels=3)
    settings = CaptureSettings(guard_s=0.002, window_s=0.002)
    base = SCENARIOS["async-bench"].waveform()
    trig = np.array([0.0, 1e-6])            # marks the start (ignored in DTOA mode)
    original = Waveform({**base.signals, "trig": trig}, base.duration_s)
    shifted = Waveform({name: t - 1e-3 for name, t in original.signals.items()}, base.duration_s - 1e-3)
    assert shifted.start_s == -1e-3
    a, info_a = capture(original, params=params, settings=settings, backend="verilator")
    b, info_b = capture(shifted, params=params, settings=settings, backend="verilator")
    assert len(a) >= 1 and [r.arrivals_cyc for r in a] == [r.arrivals_cyc for r in b]
    # The clock starts a settling time before the first edge, trig's (sim.capture.playback_origin).
    assert info_a["start_s"] == -settle_cycles(params, settings) / params.clk_freq
    assert info_b["start_s"] == pytest.approx(info_a["start_s"] - 1e-3, abs=1e-15)
    for ra, rb in zip(a, b):
        # The same cycles, so equal but for the rounding of the sum (1 ms + a few ms: ~1e-18 s).
        assert rb.t_first_s + info_b["start_s"] == pytest.approx(ra.t_first_s + info_a["start_s"] - 1e-3, abs=1e-12)
    with pytest.raises(WaveformError, match="starts at -0.001 s, before 0 .* write it as CSV"):
        write_vcd(shifted, "/dev/null")


@pytest.mark.parametrize("text, message", [
    ('{"mode": 3}', "not a scenario description: missing description, emitters, name"),
    ('{"name": "x", "description": "d", "emitters": [], "receivers": [], "colour": 1}', "unknown field colour"),
    ('{"name": "x", "description": "d", "emitters": [{"time_s": "soon", "position": [0, 0, 2.8]}], '
     '"receivers": [[0, 0, 0]]}', "field 'emitters': entry 1 needs a number time_s"),
    ('{"name": "x", "description": "d", "emitters": [{"time_s": 0, "position": [0, 0, 2.8]}], '
     '"receivers": [[0, 0]]}', "field 'receivers': must be a list of [x, y, z]"),
    ('[1, 2]', "not a scenario description (a JSON object"),
    ('{"name": ', "not a scenario description (not JSON"),
])
def test_a_bad_scenario_file_is_named(tmp_path, text, message):
    path = tmp_path / "scenario.json"
    path.write_text(text)
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "capture", "--scenario", str(path)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and message in run.stderr, run.stderr[-2000:]
    assert "Traceback" not in run.stderr


def test_capture_notes_a_truncated_vcd_and_reads_a_ghdl_one(tmp_path, capsys):
    import build
    good = (ROOT / "examples" / "alo-room.vcd").read_text()
    cut = tmp_path / "cut.vcd"
    cut.write_text(good[:good.index("$dumpvars") + len("$dumpvars\n")])
    with pytest.raises(SystemExit) as stop:                          # nothing recorded yet: nothing lost
        build.main(["capture", str(cut), "--map", "D0=rx0", "D1=rx1", "D2=rx2"])
    out, err = capsys.readouterr()
    assert stop.value.code == 2 and out == "" and "Traceback" not in err
    assert "the file ends inside $dumpvars (no $end); the recording is read up to #0 (0 s)" in err
    assert f"error: {cut} holds no value changes of rx0, rx1, rx2 after $dumpvars: nothing to capture" in err
    # The same recording as GHDL would write it: U until the first assignment.
    ghdl = tmp_path / "ghdl.vcd"
    ghdl.write_text(good.replace("$dumpvars\n0!\n0\"\n0#\n", "$dumpvars\nU!\nU\"\nU#\n", 1))
    build.main(["capture", str(ghdl), "--map", "D0=rx0", "D1=rx1", "D2=rx2", "--sim", "verilator",
                "--clk-freq", "10e6"])                         # (the logic is the same at any clock)
    out, err = capsys.readouterr()
    assert [json.loads(line)["seq"] for line in out.splitlines()] == [1, 2]
    assert "undefined values (x, z, U, W, -) read as low, as a logic analyzer would (D0: 1, D1: 1, D2: 1)" in err
