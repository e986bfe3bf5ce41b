"""Digital waveforms: per-signal edge times, as synthesized or read from a logic analyzer."""

from dataclasses import dataclass, field

import numpy as np


__all__ = ["Waveform", "WaveformError", "square_bursts"]


class WaveformError(ValueError):
    """A waveform (or the file it came from) is malformed; the message says where."""


@dataclass
class Waveform:
    """One-bit signals described by the times at which they change.

    Parameters
    ----------
    signals : dict of str to ndarray
        For each signal (``rx0 … rxN-1``, ``trig``), the sorted times of its edges, seconds.
        The level is 0 before the first edge and toggles at each one. Times may be negative
        (a logic analyzer's pre-trigger samples): the recording then starts at ``start_s``.
    duration_s : float
        Length of the recording, seconds (at least the last edge).
    truth : dict
        Ground truth of a synthetic waveform (true arrival times, positions...); empty for
        a recording.
    """

    signals: dict
    duration_s: float
    truth: dict = field(default_factory=dict)

    def __post_init__(self):
        clean = {}
        for name, times in self.signals.items():
            t = np.asarray(times, dtype=float)
            if t.ndim != 1:
                raise WaveformError(f"signal {name!r}: edge times must be finite numbers")
            for start in range(0, len(t), 1 << 20):     # in slices: no copy of a long recording
                part = t[max(start - 1, 0):start + (1 << 20)]
                if not np.all(np.isfinite(part)):
                    raise WaveformError(f"signal {name!r}: edge times must be finite numbers")
                back = np.diff(part) < 0
                if back.any():
                    k = max(start - 1, 0) + int(np.argmax(back))
                    raise WaveformError(f"signal {name!r}: edge {k + 2} at {t[k + 1]!r} s comes before "
                                        f"edge {k + 1} at {t[k]!r} s")
            clean[name] = t
        self.signals = clean
        last = max((t[-1] for t in clean.values() if len(t)), default=0.0)
        self.duration_s = max(float(self.duration_s), last)

    @property
    def start_s(self):
        """Where the recording starts: 0, or its earliest edge if that is before 0."""
        return min([0.0] + [float(t[0]) for t in self.signals.values() if len(t)])

    @property
    def channels(self):
        """Number of receiver channels (``rx0`` … consecutive)."""
        n = 0
        while f"rx{n}" in self.signals:
            n += 1
        return n

    def edges(self):
        """All edges as ``(time_s, name, value)`` sorted by time (ties: in signal order)."""
        out = []
        for name, times in self.signals.items():
            values = np.arange(1, len(times) + 1) % 2
            out.extend(zip(times.tolist(), [name] * len(times), values.tolist()))
        out.sort(key=lambda e: e[0])
        return out

    def renamed(self, mapping):
        """A copy with signals renamed by ``{old: new}``; unknown names are an error."""
        unknown = [old for old in mapping if old not in self.signals]
        if unknown:
            raise WaveformError(f"--map names signal{'s' if len(unknown) > 1 else ''} "
                                f"{', '.join(unknown)} that the file does not have "
                                f"(it has {', '.join(self.signals)})")
        return Waveform({mapping.get(k, k): v for k, v in self.signals.items()}, self.duration_s, self.truth)

    def select(self):
        """Only the signals the peripheral takes (``rx0 …``, ``trig``), checked: a receiver
        channel may not be missing between two others."""
        names = [n for n in self.signals if n.startswith("rx")]
        n = self.channels
        stray = sorted(set(names) - {f"rx{k}" for k in range(n)})
        if stray:
            raise WaveformError(f"signal {stray[0]} has no rx{n} before it: receiver channels must be "
                                f"rx0 … rxN-1 (use --map to rename)")
        keep = {f"rx{k}": self.signals[f"rx{k}"] for k in range(n)}
        if "trig" in self.signals:
            keep["trig"] = self.signals["trig"]
        return Waveform(keep, self.duration_s, self.truth)


def square_bursts(arrivals_s, *, pulses, period_s=25e-6, high_s=10e-6, tail_s=1e-3):
    """An ideal comparator waveform: for each burst ``b`` and channel ``k``, ``pulses``
    high runs of ``high_s`` every ``period_s`` from ``arrivals_s[b][k]`` (no physics: for
    tests and benchmarks of what reads the records, not of the timing). The recording
    ends ``tail_s`` after the last burst's arrival."""
    arrivals = np.asarray(arrivals_s, dtype=float)
    if arrivals.ndim != 2 or not np.all(np.isfinite(arrivals)):
        raise WaveformError(f"arrivals must be finite seconds, one row per burst and a column per channel, "
                            f"not shape {arrivals.shape}")
    rises = arrivals[:, :, None] + period_s * np.arange(pulses)                   # (burst, channel, pulse)
    edges = np.stack([rises, rises + high_s], axis=-1)
    signals = {f"rx{k}": np.sort(edges[:, k].ravel()) for k in range(arrivals.shape[1])}
    return Waveform(signals, float(arrivals.max()) + tail_s)
