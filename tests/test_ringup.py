"""The ring-up fit (sw/ringup.py) on comparator edges synthesized from physics (sim.physics),
without the gateware: free field, a reflection close behind the direct path, noise, bad
input. On sim.physics.SINGLE, the single-resonator channel the fit models exactly (these
tests are of the fit's own accuracy; the channel it does not share is sim.physics's default)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sim.physics import CARRIER_HZ, SINGLE, Channel, Emission, Room, synthesize
from sw.alo import receiver_positions
from sw.ringup import PERIOD_SHIFTS, fit_ringup
from sw.walkfree import walkfree_arrival
from tier import examples

PERIOD = 1 / CARRIER_HZ
PULSES = 8
GAINS = (1.0, 0.75, 1.2)
QS = (13.6, 11.3, 11.7)         # within the ±15 % the demo draws; the fit knows only Q 12
TX = (0.0, 0.0, 2.80)
CEILING = Room(size=(5.0, 7.0, 2.81), origin=(-1.3, -3.5, 0.0), reflection=0.4, max_order=1)


def record(xy, heading_deg, room=None, noise=0.0, seed=0, channels=None):
    """The first 8 pulses' edges of one burst (seconds, from receiver 0's first rise) and
    the true arrival differences (later minus receiver 0)."""
    rx = receiver_positions(np.array(xy), np.radians(heading_deg), 0.03)
    channels = channels or [Channel(gain=g, threshold=0.1, noise=noise, q=q) for g, q in zip(GAINS, QS)]
    w = synthesize([Emission(1e-3, TX, PULSES)], rx, channels, room=room, rng=np.random.default_rng(seed),
                   transducer=SINGLE)
    edges = []
    for k in range(3):
        e = w.signals[f"rx{k}"].reshape(-1, 2)
        edges.append(e[:8])
    ref = edges[0][0, 0]
    edges = [e - ref for e in edges]
    truth = np.array(w.truth["emissions"][0]["arrival_with_delay_s"])
    return edges, truth - truth[0]


def differences(arrivals):
    return arrivals[1:] - arrivals[0]


def wrapped(err):
    return err - PERIOD * np.round(err / PERIOD)


def test_free_field_arrivals_are_exact_whatever_the_gain_and_q():
    """Without a room or noise the model is the physics (but for each receiver's Q, which
    the fit takes from its prior and the edges): the arrival differences come out within
    a few nanoseconds (the 4 MHz synthesis interpolates each crossing linearly: ~1 ns), the
    whole periods included, where the walk-free centres keep a bias of several."""
    fit_err, centre_err = [], []
    for h in range(0, 360, 45):
        edges, truth = record((1.0, 1.0), h)
        fit = fit_ringup(edges, burst_s=PULSES * PERIOD, noise=0.02)
        fit_err.append(differences(fit.arrivals_s) - truth[1:])
        centres = np.array([walkfree_arrival(e) for e in edges])
        centre_err.append(wrapped(differences(centres) - truth[1:]))
        assert fit.echo_gain < 0.05
        # The weaker receivers first cross a period or more after their arrival.
        assert all(m >= 1 for m in fit.late_periods)
    fit_err, centre_err = np.abs(fit_err), np.abs(centre_err)
    assert fit_err.max() < 5e-9
    assert centre_err.mean() > 2 * fit_err.mean()


def test_a_reflection_behind_the_direct_path_is_fitted():
    """The transmitter 1 cm below a reflecting ceiling: its image is heard about two periods
    after the direct path, with 0.4 of its amplitude, and moves the later pulses' crests.
    The fit finds it (the delay is ``2 h cos(theta) / c``) and keeps the arrival
    differences unbiased, where the walk-free centres of the weaker receiver are tens of
    nanoseconds off. Tolerances from the demo's calibration run without noise: fit -1 ns
    mean, 15 ns RMS (the reflection is taken as common to receivers that hear it 0.25 µs
    apart), centres -30 ns mean."""
    fit_err, centre_err = [], []
    for h in range(0, 360, 30):
        edges, truth = record((1.2, 2.4), h, room=CEILING)
        fit = fit_ringup(edges, burst_s=PULSES * PERIOD, noise=0.02)
        fit_err.append(wrapped(differences(fit.arrivals_s) - truth[1:]))
        centres = np.array([walkfree_arrival(e) for e in edges])
        centre_err.append(wrapped(differences(centres) - truth[1:]))
        distance = np.linalg.norm(np.r_[1.2, 2.4, 0] - np.array(TX))
        delay = 2 * 0.01 * TX[2] / distance / 343.2
        # The floor's image of the source adds to the direct path in phase (the receivers
        # are on the floor): the ceiling's is 0.4 of 1.4 times the direct path's amplitude.
        assert fit.echo_gain == pytest.approx(0.4 / 1.4, abs=0.05)
        assert fit.echo_delay_s == pytest.approx(delay, abs=2e-6)
    fit_err, centre_err = np.array(fit_err), np.array(centre_err)
    assert abs(fit_err[:, 0].mean()) < 10e-9
    assert np.sqrt(np.mean(fit_err ** 2)) < 25e-9
    assert abs(centre_err[:, 0].mean()) > 2 * abs(fit_err[:, 0].mean())


def test_a_downward_transmitter_sends_nothing_to_the_ceiling():
    """With the transducers' directivity (sim.physics.Transducer.beam_deg) the transmitter
    facing down sends nothing up to the ceiling, and the receivers facing up hear nothing
    from the floor: the fit finds no reflection, and the arrivals as in free field (with
    the drive 25 dB up, as an installation with a 60° beam needs to reach (1.2, 2.4) m)."""
    from sim.physics import Transducer
    rx = receiver_positions(np.array((1.2, 2.4)), 0.5, 0.03)
    channels = [Channel(gain=g, threshold=0.1, q=q) for g, q in zip(GAINS, QS)]
    w = synthesize([Emission(1e-3, TX, PULSES)], rx, channels, room=CEILING, rng=np.random.default_rng(0),
                   transducer=Transducer(q=SINGLE.q, model="single", amplitude=2.0 * 10 ** (25 / 20), beam_deg=60))
    edges = [w.signals[f"rx{k}"].reshape(-1, 2)[:8] for k in range(3)]
    edges = [e - edges[0][0, 0] for e in edges]
    truth = np.array(w.truth["emissions"][0]["arrival_with_delay_s"])
    fit = fit_ringup(edges, burst_s=PULSES * PERIOD, noise=0.02)
    assert fit.echo_gain < 0.05
    # Receiver 3's difference within a few nanoseconds. Receiver 2 (gain 0.75) is weak this
    # far off both axes: 5 pulses above the threshold, from which the fit takes a period
    # more missed and a shorter time constant (55 µs, its prior 95 ± 30 %), 34 ns and a
    # period off: the whole period is for the solver's redundancy (sw.tracking), and the
    # sub-period part of so short a train is this fit's limit.
    err = wrapped(differences(fit.arrivals_s) - differences(truth))
    assert abs(err[1]) < 5e-9 and abs(err[0]) < 50e-9


def test_noise_gives_a_scatter_not_a_bias():
    """With the demo's noise (0.1 of the threshold) through the gateware (at 50 MHz; noise
    makes the comparator chatter around its edges, which the checkers sort out), the fit's
    differences scatter by some tens of nanoseconds (the demo's calibration run: 40-60 ns
    RMS) around the truth."""
    from hdl.params import ReceiveParams
    from sim.capture import CaptureSettings, capture
    rx = receiver_positions(np.array((1.0, 1.0)), np.radians(30), 0.03)
    channels = [Channel(gain=g, threshold=0.1, noise=0.01, q=q) for g, q in zip(GAINS, QS)]
    bursts = 16
    w = synthesize([Emission(1e-3 + 0.05 * k, TX, PULSES) for k in range(bursts)], rx, channels, room=None,
                   rng=np.random.default_rng(5), transducer=SINGLE)
    records, _ = capture(w, params=ReceiveParams(clk_freq=50e6, channels=3), settings=CaptureSettings(),
                         backend="verilator")
    assert len(records) == bursts and not any(r.flags for r in records)
    truth = np.array(w.truth["emissions"][0]["arrival_with_delay_s"])
    err, bound = [], []
    for r in records:
        fit = fit_ringup(r.pulse_edges_s, burst_s=PULSES * PERIOD, noise=0.1)
        err.append(wrapped(differences(fit.arrivals_s) - differences(truth)))
        c = fit.arrivals_cov_s2
        bound.append([c[k, k] + c[0, 0] - 2 * c[k, 0] for k in (1, 2)])
        # The edges' misfit is of the noise's order (threshold units): below its 0.1, as the
        # checkers keep the outer crossings of a chattering edge and the fit takes its share.
        assert 0.02 < fit.rms < 0.15
    err = np.array(err)
    rms = np.sqrt(np.mean(err ** 2))
    assert rms < 100e-9
    # The mean within 3 standard errors of the truth.
    assert abs(err.mean()) < 3 * rms / np.sqrt(err.size)
    # The stated covariance (the model's Cramér–Rao bound at the fit) is the scatter's size:
    # within a factor of 2 (32 differences give the RMS to about 13 %; the checkers' outer
    # crossings of a chattering edge are not the model's white noise).
    assert 0.5 < rms / np.sqrt(np.mean(bound)) < 2


def test_period_costs_score_each_arrival_moved_by_up_to_period_shifts():
    """A column per whole period an arrival is moved by, -PERIOD_SHIFTS .. PERIOD_SHIFTS,
    0 for the fit itself. Without noise every move fits worse, and two periods worse than
    one (at (1, 1) m, 0° and 135°: one period 82-1736, two 369-7757, at the 0.02 believed):
    more than 25, five standard deviations, is a period the tracker need not consider."""
    for heading in (0, 135):
        edges, _ = record((1.0, 1.0), heading)
        chi2 = fit_ringup(edges, burst_s=PULSES * PERIOD, noise=0.02, period_costs=True).period_chi2
        assert chi2.shape == (3, 2 * PERIOD_SHIFTS + 1)
        assert np.all(chi2[:, PERIOD_SHIFTS] == 0)
        assert np.all(np.delete(chi2, PERIOD_SHIFTS, axis=1) > 25)
        assert np.all(chi2[:, [0, -1]] > chi2[:, [1, -2]])


def test_a_missing_channel_and_no_reflection_asked():
    edges, truth = record((1.0, 1.0), 0)
    fit = fit_ringup([edges[0], [], edges[2]], burst_s=PULSES * PERIOD, noise=0.02, echo=False)
    assert np.isnan(fit.arrivals_s[1]) and np.isnan(fit.amplitudes[1])
    assert fit.echo_gain == 0 and fit.echo_delay_s == 0
    assert abs(fit.arrivals_s[2] - fit.arrivals_s[0] - truth[2]) < 5e-9
    nothing = fit_ringup([[], [], []])
    assert np.all(np.isnan(nothing.arrivals_s))


@settings(max_examples=examples(40), deadline=None)
@given(counts=st.lists(st.integers(0, 8), min_size=3, max_size=3), seed=st.integers(0, 2 ** 32 - 1),
       burst=st.sampled_from([8, 12, None]), echo=st.booleans())
def test_any_train_gives_an_arrival_before_its_first_pulse(counts, seed, burst, echo):
    """Whatever the trains (0 to 8 pulses of any high times, one a period), the fit gives
    every channel with pulses a finite arrival no later than its first rise and at most
    a few periods before it (the periods it may have missed), and NaN to the others."""
    rng = np.random.default_rng(seed)
    edges = []
    for n in counts:
        highs = np.sort(rng.uniform(0.5e-6, 11e-6, n))
        rises = rng.uniform(0, 100e-6) + np.arange(n) * PERIOD + (PERIOD / 4 - highs / 2)
        edges.append(np.column_stack([rises, rises + highs]))
    fit = fit_ringup(edges, burst_s=np.inf if burst is None else burst * PERIOD, noise=rng.uniform(0.01, 0.3),
                     echo=echo)
    for e, arrival in zip(edges, fit.arrivals_s):
        if len(e):
            assert e[0, 0] - 5 * PERIOD < arrival <= e[0, 0]
        else:
            assert np.isnan(arrival)


@pytest.mark.parametrize("edges, message", [
    ([[[1e-6, 0.5e-6]]], "channel 0's edges must be (rise, fall) pairs of finite times, the fall after the rise"),
    ([[[0, 1e-6]], [[np.nan, 1e-6]]], "channel 1's edges must be"),
    ([[[0, 1e-6, 2e-6]]], "channel 0's edges must be"),
])
def test_bad_edges_are_refused_by_channel(edges, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        fit_ringup(edges)


@pytest.mark.parametrize("name, kwargs", [
    ("noise", dict(noise=0)), ("burst length", dict(burst_s=-1.0)), ("time constant", dict(tau_s=float("nan"))),
])
def test_bad_parameters_are_refused(name, kwargs):
    with pytest.raises(ValueError, match=f"{name} must be a positive number"):
        fit_ringup([[[0, 1e-6]]], **kwargs)


def test_band_limited_noise_moves_a_channels_edges_together():
    """The receivers' noise is band-limited by their resonance: its correlation time (95 µs
    at Q 12) spans a channel's timed pulses, so their errors move together and the
    arrivals scatter more than the white bound says. ``band_cov_s2`` is that least-squares
    estimate's covariance under the correlation: here its differences' standard deviations
    are 2.7 times the white bound's, within the 2.0-3.0 the demo's calibration runs
    scattered by (seed 1; ``--noise 0.03`` with and without ``--gains 0.5 1.0 1.5``, seed
    3), and below the bound of errors all alike (a correlation of at most 1 between a
    channel's 16 edges: 4 times, Cauchy-Schwarz)."""
    for heading in (0, 135):
        edges, _ = record((1.0, 1.0), heading)
        fit = fit_ringup(edges, burst_s=PULSES * PERIOD, noise=0.02)
        white, band = fit.arrivals_cov_s2, fit.band_cov_s2
        assert np.allclose(band, band.T) and np.all(np.linalg.eigvalsh(band) > 0)
        var = lambda c: np.array([c[k, k] + c[0, 0] - 2 * c[k, 0] for k in (1, 2)])     # noqa: E731
        ratio = np.sqrt(var(band) / var(white))
        assert np.all((2.0 < ratio) & (ratio < 3.0)) and np.all(ratio <= np.sqrt(2 * PULSES)), ratio
