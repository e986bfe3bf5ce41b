"""Comparator waveforms from physics: propagation, spreading, 40 kHz air absorption,
the transducers' ring-up and ring-down, optionally their directivity
(:attr:`Transducer.beam_deg`), shoebox echoes, per-channel mismatch, noise, threshold.

Two channel models (:attr:`Transducer.model`):

``"cascade"`` (the default; SYSTEM.md §7.1: a channel the estimator does not share)
    The transmitter's transducer (its own Q, :attr:`Emission.q`) is driven by the gated
    carrier and drives the air; the receiver's (its own Q, :attr:`Channel.q`) responds.
    Near its resonance a high-Q resonator's complex envelope obeys the first-order
    ``dy/dt = (-1/tau + j dw) y + x / tau`` (``tau = Q / (pi f_r)``, ``dw = 2 pi (f_r - f0)``,
    its detuning from the carrier), so a path's received pressure is
    ``A Im{y(t - t_a) exp(j (2 pi f0 (t - t_a) + phi))}`` with ``y`` the two resonators'
    cascade's exact response to the gate (:func:`cascade_envelope`): at zero detuning
    ``1 - (t1 e^{-t/t1} - t2 e^{-t/t2}) / (t1 - t2)`` while the burst lasts, S-shaped at its
    start (its slope is 0 at the onset), and the cascade's ring-down after. ``phi`` is the
    carrier's phase when the burst's gate opened (drawn for each emission: a beacon's
    carrier runs free of its gate), the same on every path and at every receiver. Noise is
    present the whole time at each comparator input: white noise through that receiver's
    resonator (a second-order band-pass of its Q at its resonance), scaled so that its RMS
    there is :attr:`Channel.noise`; a comparator can fire before a burst, or between bursts.
``"single"`` (the model before issue 32, which ``sw/ringup.py`` fits exactly; :data:`SINGLE`)
    One resonator for the pair: ``A env(t - t_a) sin(2 pi f0 (t - t_a))``, ``env`` rising as
    ``1 - exp(-t / tau)`` while the burst lasts and decaying as ``exp(-t / tau)`` after,
    ``tau = Q / (pi f0)`` with the receiver's Q; carrier phase 0 at the arrival (unless
    :attr:`Emission.phase_rad` says otherwise); white noise of standard deviation
    :attr:`Channel.noise` per 4 MHz sample, only from each burst's first arrival on.

The comparator (after the diode, seed 002 §4) is high while the sum of all paths plus noise
exceeds its threshold. Because the envelope rises over several periods, a weak channel first
crosses the threshold one or more periods late: cycle slips come out of the physics.
"""

from dataclasses import dataclass

import numpy as np
# scipy.signal and scipy.special are imported where they are used: together 1.5 s, which
# every command that only reads a scenario or checks its options would pay.

from sw.sound import speed_of_sound
from .waveform import Waveform


__all__ = ["absorption_db_per_m", "Transducer", "Channel", "Room", "Emission", "synthesize",
           "image_sources", "cascade_envelope", "noise_filter", "MODELS", "SINGLE", "Q_RX", "Q_TX"]

CARRIER_HZ = 40e3
MODELS = ("cascade", "single")
#: Nominal quality factors of each transducer of the cascade model. Chosen so that the pair
#: rises as the single-resonator model's Q 12 did (63 % of the steady amplitude 95 µs, 3.8
#: periods, after the onset): two equal resonators reach 63 % at 2.146 tau, so tau = 44.5 µs,
#: Q = pi f0 tau = 5.6. (Datasheets of 16 mm 40 kHz aluminium-case parts give a -6 dB
#: bandwidth of 1.2-2.0 kHz, which for one resonator is Q = sqrt(3) f0 / B = 35-58: a much
#: slower pair, 63 % after ~24 periods, that the 8- and 12-pulse bursts of this installation
#: would not fill. Set them here, or per part, to study that.)
Q_RX = 5.6
Q_TX = 5.6
#: Samples synthesized at once: memory stays bounded (a few times 8 MB) whatever the length.
CHUNK = 1 << 20


def absorption_db_per_m(frequency_hz=CARRIER_HZ, temperature_c=20.0, humidity=0.5, pressure_pa=101325.0):
    """Atmospheric absorption, dB/m, by ISO 9613-1 (about 1.3 dB/m at 40 kHz, 20 °C, 50 %)."""
    t = temperature_c + 273.15
    t0, t01, pr = 293.15, 273.16, 101325.0
    pa = pressure_pa / pr
    psat = 10 ** (-6.8346 * (t01 / t) ** 1.261 + 4.6151)
    h = 100 * humidity * psat / pa                     # molar concentration of vapour, %
    fro = pa * (24 + 4.04e4 * h * (0.02 + h) / (0.391 + h))
    frn = pa * (t / t0) ** -0.5 * (9 + 280 * h * np.exp(-4.170 * ((t / t0) ** (-1 / 3) - 1)))
    f2 = frequency_hz ** 2
    return 8.686 * f2 * (1.84e-11 / pa * (t / t0) ** 0.5 + (t / t0) ** -2.5 * (
        0.01275 * np.exp(-2239.1 / t) / (fro + f2 / fro) + 0.1068 * np.exp(-3352.0 / t) / (frn + f2 / frn)))


def _positive(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value) and value > 0


def _finite(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)


@dataclass(frozen=True)
class Transducer:
    """The 400ST/SR transducers, their nominal values, and the channel model.

    Parameters
    ----------
    q : float
        A receiver's nominal quality factor (for a :class:`Channel` whose ``q`` is None):
        in the cascade model the receiving transducer's (:data:`Q_RX`, 5.6: ring-up time
        constant ``q / (pi f0)`` = 45 µs); in the single model the pair's (12 in
        :data:`SINGLE`: 95 µs, about 4 periods).
    q_tx : float
        A transmitter's nominal quality factor (for an :class:`Emission` whose ``q`` is
        None), cascade model only (:data:`Q_TX`, 5.6).
    amplitude : float
        Received amplitude at 1 m on axis with unit channel gain, in the steady state of a
        long burst at resonance, in units of the comparator threshold scale (volts after
        the amplifier, say).
    beam_deg : float or None
        Total beam angle at -6 dB of each transducer, degrees: its pressure pattern that of
        a baffled piston of that beam, ``|2 J1(ka sin t) / (ka sin t)|`` at ``t`` off its
        axis (Kinsler & Frey, *Fundamentals of Acoustics*, the circular piston), nothing
        behind it; the transmitters face down, the receivers up, and a path is weighed by
        the transmitter's pattern where it leaves and the receiver's where it arrives. A
        16 mm 40 kHz aluminium-case pair's datasheet gives 60° ± 10° (the 400ST/SR160's own
        was not reachable here). None (the default): omnidirectional.
    model : str
        ``"cascade"`` (the default) or ``"single"`` (the model before issue 32): see the
        module's description.
    """
    q: float = Q_RX
    amplitude: float = 2.0
    beam_deg: float = None
    q_tx: float = Q_TX
    model: str = "cascade"

    def __post_init__(self):
        if self.beam_deg is not None and not 0 < self.beam_deg < 180:
            raise ValueError(f"beam angle must be between 0 and 180 degrees, not {self.beam_deg!r}")
        if self.model not in MODELS:
            raise ValueError(f"channel model must be one of {', '.join(MODELS)}, not {self.model!r}")
        for name in ("q", "q_tx"):
            if not _positive(getattr(self, name)):
                raise ValueError(f"transducer {name} must be a positive number, not {getattr(self, name)!r}")

    @property
    def tau_s(self):
        return self.q / (np.pi * CARRIER_HZ)

    def directivity(self, cos_off_axis):
        """The pressure pattern at angles off the axis given by their cosines (1 on axis)."""
        c = np.asarray(cos_off_axis, dtype=float)
        if self.beam_deg is None:
            return np.ones_like(c)
        from scipy.special import j1
        # 2 J1(x) / x = 1/2 at x = 2.2152: the -6 dB half angle fixes ka.
        ka = 2.2152 / np.sin(np.radians(self.beam_deg) / 2)
        x = ka * np.sqrt(np.clip(1 - c ** 2, 0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.where(x > 1e-9, 2 * j1(x) / np.where(x > 1e-9, x, 1), 1.0)
        return np.where(c > 0, np.abs(d), 0.0)


#: The single-resonator model of before issue 32, its Q 12 for the pair (to compare with).
SINGLE = Transducer(q=12.0, model="single")


@dataclass(frozen=True)
class Channel:
    """One receiver's analog path.

    Parameters
    ----------
    gain : float
        Amplifier gain relative to nominal.
    threshold : float
        Comparator threshold, same units as the amplitude.
    delay_s : float
        Extra delay of this path (amplifier, filters, wiring): seed 002 §5's mismatch.
    noise : float
        Cascade model: the RMS of the noise at the comparator input, present the whole
        time, band-limited by this receiver's resonance (white noise through it). Single
        model: the standard deviation of white noise per 4 MHz sample, from each burst's
        arrival on only.
    q : float or None
        This receiver's quality factor (its transducer's, see :class:`Transducer`), None
        for the transducer's nominal: real 400SR parts differ, so an estimator must not
        rely on knowing the simulator's one value.
    detune_hz : float
        Cascade model: this receiver's resonance less the carrier, Hz (0: at resonance).
        A detuned resonator responds less (``1 / |1 - j dw tau|``), with a phase lead (it
        resonates above the carrier) or lag, and its ring-up turns the carrier's phase.
    """
    gain: float = 1.0
    threshold: float = 0.1
    delay_s: float = 0.0
    noise: float = 0.0
    q: float = None
    detune_hz: float = 0.0


@dataclass(frozen=True)
class Room:
    """A shoebox ``[0, size_x] × [0, size_y] × [0, size_z]`` shifted by ``origin``; walls
    reflect with pressure coefficient ``reflection``, image sources up to ``max_order``.
    ``max_order = 0`` is free field."""
    size: tuple = (6.0, 6.0, 3.0)
    origin: tuple = (-2.0, -3.0, 0.0)
    reflection: float = 0.5
    max_order: int = 1


@dataclass(frozen=True)
class Emission:
    """A burst: ``pulses`` carrier periods emitted from ``position`` starting at ``time_s``.

    ``q`` is the transmitter's quality factor (None: :attr:`Transducer.q_tx`; give the
    same to every burst of one transmitter), ``detune_hz`` its resonance less the carrier,
    and ``phase_rad`` the carrier's phase when the gate opens (None: drawn uniformly in
    [0, 2 pi) from the ``rng`` of :func:`synthesize` in the cascade model, 0 in the single
    one). The cascade model only uses ``q`` and ``detune_hz``.
    """
    time_s: float
    position: tuple
    pulses: int = 8
    q: float = None
    phase_rad: float = None
    detune_hz: float = 0.0

    def __post_init__(self):
        if self.q is not None and not _positive(self.q):
            raise ValueError(f"a transmitter's Q must be a positive number, not {self.q!r}")
        if self.phase_rad is not None and not _finite(self.phase_rad):
            raise ValueError(f"an emission's carrier phase must be a finite number of radians, not {self.phase_rad!r}")
        if not _finite(self.detune_hz):
            raise ValueError(f"a transmitter's detuning must be a finite number of Hz, not {self.detune_hz!r}")


def image_sources(position, room, *, mirrors=False):
    """Image sources of a point in a shoebox up to the room's reflection order.

    Returns
    -------
    positions : ndarray, shape (m, 3); order : ndarray of int, shape (m,) (0 = direct path);
    with ``mirrors``, also ndarray, shape (m, 3): -1 along each axis an image is mirrored
    in (an odd number of reflections), 1 along the others (a ray from an image, so
    flipped, is the ray as it left the source).
    """
    p = np.asarray(position, dtype=float) - np.asarray(room.origin)
    size = np.asarray(room.size, dtype=float)
    out, orders, flips = [], [], []
    n = room.max_order
    rng = range(-n, n + 1)
    for ix in rng:
        for iy in rng:
            for iz in rng:
                order = abs(ix) + abs(iy) + abs(iz)
                if order > n:
                    continue
                img = []
                for k, i in enumerate((ix, iy, iz)):
                    # i reflections along axis k: mirror images at 2·ceil(i/2)·L ± p.
                    img.append(i * size[k] + (p[k] if i % 2 == 0 else size[k] - p[k]))
                out.append(img)
                orders.append(order)
                flips.append([-1 if i % 2 else 1 for i in (ix, iy, iz)])
    if mirrors:
        return np.array(out) + np.asarray(room.origin), np.array(orders), np.array(flips)
    return np.array(out) + np.asarray(room.origin), np.array(orders)


def _envelope(t, burst_s, tau):
    """Single model: resonator envelope for a gated carrier starting at t = 0 and lasting burst_s."""
    env = np.zeros_like(t)
    on = (t >= 0) & (t < burst_s)
    env[on] = 1 - np.exp(-t[on] / tau)
    after = t >= burst_s
    env[after] = (1 - np.exp(-burst_s / tau)) * np.exp(-(t[after] - burst_s) / tau)
    return env


def _pole(q, detune_hz):
    """The complex-baseband pole of a resonator of quality factor q at f0 + detune_hz."""
    f = CARRIER_HZ + detune_hz
    return -np.pi * f / q + 2j * np.pi * detune_hz


def _step(u, p1, p2):
    """Response of the cascade ``1/(s - p1)`` then ``1/(s - p2)``, each scaled to unit gain
    at zero detuning (by ``-Re p``), to a unit step at u = 0 (u >= 0)."""
    k = p1.real * p2.real
    if abs(p1 - p2) > 1e-4 * abs(p1):
        return k * (np.expm1(p1 * u) / p1 - np.expm1(p2 * u) / p2) / (p1 - p2)
    # (Nearly) equal poles: the divided difference is the derivative at the midpoint to
    # within (p1 - p2)^2 relative, 1e-8 here, where the difference would lose digits.
    p = (p1 + p2) / 2
    return k * (u * np.exp(p * u) / p - np.expm1(p * u) / p ** 2)


def cascade_envelope(t, burst_s, q_tx, q_rx, detune_tx_hz=0.0, detune_rx_hz=0.0):
    """Complex envelope of the transmitter's and the receiver's resonators in cascade for a
    carrier gated on at ``t = 0`` for ``burst_s`` (relative to the carrier: 1 in the steady
    state at resonance, its angle the phase the resonators add). Exact: the convolution
    of the two first-order complex-baseband responses with the gate."""
    t = np.asarray(t, dtype=float)
    p1, p2 = _pole(q_tx, detune_tx_hz), _pole(q_rx, detune_rx_hz)
    y = np.zeros(t.shape, dtype=complex)
    on = t >= 0
    y[on] = _step(t[on], p1, p2)
    off = t >= burst_s
    y[off] -= _step(t[off] - burst_s, p1, p2)
    return y


def noise_filter(q, detune_hz=0.0, fs=4e6):
    """A receiver's resonance as a digital filter for the noise: the second-order band-pass
    of quality factor q at f0 + detune_hz (-3 dB bandwidth f / q), ``(b, a)``, and the
    gain that makes white noise of unit standard deviation per sample come out of it with
    unit RMS."""
    from scipy.signal import iirpeak, lfilter
    f = CARRIER_HZ + detune_hz
    b, a = iirpeak(f, q, fs)
    # The output variance of unit white noise is the impulse response's energy; 40 time
    # constants (q / (pi f)) hold it to 1e-30.
    n = int(40 * q / (np.pi * f) * fs) + 1
    impulse = np.zeros(n)
    impulse[0] = 1.0
    h = lfilter(b, a, impulse)
    return b, a, 1 / np.sqrt(np.sum(h ** 2))


@dataclass
class _Path:
    arrival_s: float
    amplitude: float
    order: int


def _paths(source, receiver, room, c, alpha_db, transducer, gain):
    images, orders, flips = image_sources(source, room, mirrors=True) if room is not None else \
        (np.atleast_2d(source), np.array([0]), np.ones((1, 3)))
    ray = np.asarray(receiver, dtype=float) - images
    dist = np.linalg.norm(ray, axis=1)
    amp = transducer.amplitude * gain * (room.reflection if room is not None else 1.0) ** orders \
        / np.maximum(dist, 0.05) * 10 ** (-alpha_db * dist / 20)
    # The transmitter faces down: the ray as it left it (the image's ray mirrored back);
    # the receiver faces up: the ray arriving comes down to it.
    unit = ray / np.maximum(dist, 1e-12)[:, None]
    amp = amp * transducer.directivity(-(unit * flips)[:, 2]) * transducer.directivity(-unit[:, 2])
    return [_Path(float(d / c), float(a), int(o)) for d, a, o in zip(dist, amp, orders)]


def synthesize(emissions, receivers, channels=None, *, room=Room(), temperature_c=20.0, humidity=0.5,
               transducer=Transducer(), rng=None, fs=4e6, tail_s=None, duration_s=None, trigger=False):
    """Comparator outputs of ``receivers`` for a series of emissions.

    Parameters
    ----------
    emissions : list of Emission
    receivers : ndarray, shape (N, 3), metres
    channels : list of Channel or None (all nominal)
    room : Room or None (free field)
    temperature_c, humidity : air, for the speed of sound and the absorption
    transducer : Transducer
        The nominal parts and the channel model (``transducer.model``: ``"cascade"``, the
        default, or ``"single"``, e.g. :data:`SINGLE`).
    rng : numpy Generator (the carrier phases the emissions do not give, then the noise)
    fs : float
        Sampling rate of the analog signal, Hz; edges are interpolated between samples.
    tail_s : float or None
        How long after each path's burst to synthesize its ring-down (default: until it
        has rung down, 15 of the slower time constants in the cascade model, 12 in the
        single one, where it is counted from the last echo).
    duration_s : float or None
        Length of the recording (default: until the last path has rung down). With noise
        (cascade model), the noise fills it from 0 on.
    trigger : bool
        Add a ``trig`` signal: a 10 µs pulse at each emission (the RF control signal of the
        synchronous system, seed 000 §4).

    Returns
    -------
    Waveform, with ``truth`` holding the speed of sound, the channel model, each receiver's
    Q (``q_rx``) and, per emission, the direct-path arrival time at each receiver
    (geometric, and with the channel delay), the echoes' arrivals, the source position, the
    transmitter's Q and detuning and the carrier's phase at the gate (``q_tx``,
    ``detune_tx_hz``, ``phase_rad``; cascade model).
    """
    emissions = list(emissions)
    receivers = np.atleast_2d(np.asarray(receivers, dtype=float))
    n = len(receivers)
    channels = list(channels) if channels is not None else [Channel()] * n
    if len(channels) != n:
        raise ValueError(f"{n} receivers need {n} channels, not {len(channels)}")
    if not isinstance(transducer, Transducer):
        raise ValueError(f"transducer must be a sim.physics.Transducer, not {transducer!r}")
    rng = rng if rng is not None else np.random.default_rng(0)
    c = speed_of_sound(temperature_c)
    alpha = absorption_db_per_m(CARRIER_HZ, temperature_c, humidity)
    q_rx = [ch.q if ch.q is not None else transducer.q for ch in channels]
    truth = {"speed_m_s": c, "channel_model": transducer.model, "q_rx": q_rx, "emissions": []}
    synth = _single if transducer.model == "single" else _cascade
    signals, end = synth(emissions, receivers, channels, q_rx, room, c, alpha, transducer, rng, fs, tail_s,
                         duration_s, truth)
    if trigger:
        signals["trig"] = np.array([t for em in emissions for t in (em.time_s, em.time_s + 10e-6)])
    return Waveform(signals, duration_s if duration_s is not None else end, truth)


def _new_record(em):
    return {"time_s": em.time_s, "position": list(em.position), "pulses": em.pulses,
            "arrival_s": [], "arrival_with_delay_s": [], "echo_s": []}


def _add_arrivals(record, em, paths, ch):
    """The truth of one receiver: its direct path's arrival (geometric, and with the
    channel's delay) and its echoes'."""
    direct = min(paths, key=lambda p: p.arrival_s)
    record["arrival_s"].append(em.time_s + direct.arrival_s)
    record["arrival_with_delay_s"].append(em.time_s + direct.arrival_s + ch.delay_s)
    record["echo_s"].append(sorted(em.time_s + p.arrival_s + ch.delay_s for p in paths if p.order > 0))


def _crossings(s, first_index, threshold, fs):
    """Times at which ``s`` (samples from ``first_index``) crosses ``threshold``, each
    interpolated linearly between its two samples."""
    above = s > threshold
    flips = np.nonzero(above[1:] != above[:-1])[0]
    s0, s1 = s[flips], s[flips + 1]
    return (first_index + flips) / fs + (threshold - s0) / (s1 - s0) / fs


def _single(emissions, receivers, channels, q_rx, room, c, alpha, transducer, rng, fs, tail_s, duration_s, truth):
    """The single-resonator model, arrival-gated white noise (as before issue 32)."""
    n = len(receivers)
    edges = {f"rx{k}": [] for k in range(n)}
    end = 0.0
    for em in emissions:
        burst_s = em.pulses / CARRIER_HZ
        phase = 0.0 if em.phase_rad is None else float(em.phase_rad)
        record = _new_record(em)
        record["phase_rad"] = phase
        for k in range(n):
            ch = channels[k]
            tau = q_rx[k] / (np.pi * CARRIER_HZ)
            paths = _paths(em.position, receivers[k], room, c, alpha, transducer, ch.gain)
            _add_arrivals(record, em, paths, ch)
            start = em.time_s + min(p.arrival_s for p in paths) + ch.delay_s
            last = em.time_s + max(p.arrival_s for p in paths) + ch.delay_s
            stop = last + burst_s + (tail_s if tail_s is not None else 12 * tau)
            t = np.arange(np.floor(start * fs), np.ceil(stop * fs) + 1) / fs
            s = np.zeros_like(t)
            for p in paths:
                ta = em.time_s + p.arrival_s + ch.delay_s
                # A path adds nothing before it arrives (its envelope is 0 there).
                u = t[np.searchsorted(t, ta):] - ta
                s[len(t) - len(u):] += p.amplitude * _envelope(u, burst_s, tau) * np.sin(
                    2 * np.pi * CARRIER_HZ * u + phase)
            if ch.noise > 0:
                s += rng.normal(0, ch.noise, s.shape)
            times = _crossings(s, 0, ch.threshold, fs) + t[0]
            if s[0] > ch.threshold:
                times = np.concatenate([[t[0]], times])
            if len(times) % 2:
                times = np.concatenate([times, [t[-1]]])
            edges[f"rx{k}"].append(times)
            end = max(end, stop)
        truth["emissions"].append(record)
    return {name: np.sort(np.concatenate(parts)) if parts else np.zeros(0) for name, parts in edges.items()}, end


def _cascade(emissions, receivers, channels, q_rx, room, c, alpha, transducer, rng, fs, tail_s, duration_s, truth):
    """The two resonators in cascade, band-limited noise the whole time (the default)."""
    from scipy.signal import lfilter
    n = len(receivers)
    # The carrier phases first (in the order of the emissions), the noise after: the same
    # rng gives the same waveform.
    phases = [float(rng.uniform(0, 2 * np.pi)) if em.phase_rad is None else float(em.phase_rad)
              for em in emissions]
    windows = [[] for _ in range(n)]            # per channel: (first sample, samples) of each path
    end = 0.0
    for em, phase in zip(emissions, phases):
        burst_s = em.pulses / CARRIER_HZ
        q_tx = em.q if em.q is not None else transducer.q_tx
        record = _new_record(em)
        record.update(q_tx=q_tx, detune_tx_hz=em.detune_hz, phase_rad=phase)
        p_tx = _pole(q_tx, em.detune_hz)
        for k in range(n):
            ch = channels[k]
            p_rx = _pole(q_rx[k], ch.detune_hz)
            tail = tail_s if tail_s is not None else 15 / min(-p_tx.real, -p_rx.real)
            paths = _paths(em.position, receivers[k], room, c, alpha, transducer, ch.gain)
            _add_arrivals(record, em, paths, ch)
            for p in paths:
                ta = em.time_s + p.arrival_s + ch.delay_s
                stop = ta + burst_s + tail
                end = max(end, stop)
                if p.amplitude == 0:
                    continue
                i0, i1 = int(np.ceil(ta * fs)), int(np.ceil(stop * fs)) + 1
                u = np.arange(i0, i1) / fs - ta
                y = cascade_envelope(u, burst_s, q_tx, q_rx[k], em.detune_hz, ch.detune_hz)
                windows[k].append((i0, p.amplitude * np.imag(y * np.exp(1j * (2 * np.pi * CARRIER_HZ * u + phase)))))
        truth["emissions"].append(record)
    last = int(np.ceil((duration_s if duration_s is not None else end) * fs)) + 1      # samples 0 ... last - 1
    signals = {}
    for k, ch in enumerate(channels):
        starts = np.array([i for i, _ in windows[k]], dtype=np.int64)
        stops = np.array([i + len(v) for i, v in windows[k]], dtype=np.int64)
        if ch.noise > 0:
            first = min(0, int(starts.min()) if len(starts) else 0)
            spans = [(first, last)]
            b, a, scale = noise_filter(q_rx[k], ch.detune_hz, fs)
            scale *= ch.noise
            # Start the filter in its steady state: 40 time constants of noise before.
            warm = int(40 * q_rx[k] / (np.pi * (CARRIER_HZ + ch.detune_hz)) * fs)
            _, zi = lfilter(b, a, scale * rng.standard_normal(warm), zi=np.zeros(2))
        else:
            spans = _union(starts, np.minimum(stops, last))
        parts = []
        for a0, a1 in spans:
            previous = None
            for c0 in range(a0, a1, CHUNK):
                c1 = min(c0 + CHUNK, a1)
                if ch.noise > 0:
                    s, zi = lfilter(b, a, scale * rng.standard_normal(c1 - c0), zi=zi)
                else:
                    s = np.zeros(c1 - c0)
                for j in np.nonzero((starts < c1) & (stops > c0))[0]:
                    i, v = windows[k][j]
                    lo, hi = max(i, c0), min(i + len(v), c1)
                    s[lo - c0:hi - c0] += v[lo - i:hi - i]
                if previous is None:
                    if s[0] > ch.threshold:
                        parts.append([c0 / fs])                  # high from the start
                    parts.append(_crossings(s, c0, ch.threshold, fs))
                else:                                            # with the last sample before
                    parts.append(_crossings(np.concatenate([[previous], s]), c0 - 1, ch.threshold, fs))
                previous = s[-1]
            if previous is not None and previous > ch.threshold:
                parts.append([(a1 - 1) / fs])                    # still high at the end
        signals[f"rx{k}"] = np.concatenate(parts) if parts else np.zeros(0)
    return signals, end


def _union(starts, stops):
    """The sample ranges covered by any of ``[starts, stops)``, in order."""
    out = []
    for i in np.argsort(starts, kind="stable"):
        a, b = int(starts[i]), int(stops[i])
        if b <= a:
            continue
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [tuple(s) for s in out]
