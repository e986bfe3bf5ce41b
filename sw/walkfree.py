"""Walk-free arrival of a receiver from both edges of its first pulses (issue 14).

The comparator after the diode is high while the received carrier exceeds its threshold.
The first rising edge *walks* with the amplitude (a strong receiver crosses earlier in the
period, a weak one later or a period late); the centre of each high run sits at the
carrier's crest whatever the amplitude. Near a crest, with ``s(t) = A sin(w t) + noise``
and threshold ``theta``, the run is high between the phases ``p`` and ``pi - p`` with
``sin p = theta / A``, so its high time is ``h = (pi - 2 p) / w`` and ``theta / A =
cos(pi h / T)``. Each edge's jitter is the noise over the slope there, ``A w cos p = A w
sin(pi h / T)``; the centre (the mean of the two edges) has the variance ``sigma**2 / (2
A**2 w**2 sin**2(pi h / T))``, which with ``A = theta / cos(pi h / T)`` is proportional to
``1 / tan**2(pi h / T)``. So the pulses' centres are combined with the weights
``tan**2(pi h / T)``: the inverse of their variance, from the high times alone (no
envelope model, no quality factor: only a sinusoid crossing a threshold). The plain mean
of the centres, which the gateware sums (``Record.centre_arrivals_cyc``), is the
unweighted special case.
"""

import numpy as np

from .tracking import CARRIER_PERIOD


__all__ = ["pulse_centres", "walkfree_arrival"]

#: High times are clipped at this fraction of the period before weighting: a run of half
#: a period (a carrier far above the threshold) would weigh without bound, and its edges are
#: only known to a clock cycle.
MAX_HIGH_FRACTION = 0.45


def pulse_centres(edges, period=CARRIER_PERIOD):
    """Centres of the high runs ``edges`` (shape (n, 2): rise, fall, seconds), each brought
    back to the first pulse by its index times ``period``."""
    e = np.asarray(edges, dtype=float).reshape(-1, 2)
    return e.mean(axis=1) - np.arange(len(e)) * period


def walkfree_arrival(edges, period=CARRIER_PERIOD):
    """The walk-free arrival of one receiver: its pulses' centres (:func:`pulse_centres`)
    combined with the inverse-variance weights ``tan**2(pi h / T)`` of their high times
    ``h`` (module docstring); NaN for no pulse.

    Raises
    ------
    ValueError
        Edges that are not pairs of finite times with the fall after the rise.
    """
    e = np.asarray(edges, dtype=float)
    if e.size == 0:
        return np.nan
    e = e.reshape(-1, 2) if e.ndim == 1 else e
    if e.ndim != 2 or e.shape[1] != 2 or not np.all(np.isfinite(e)):
        raise ValueError(f"edges must be (rise, fall) pairs of finite times, not {edges!r}")
    high = e[:, 1] - e[:, 0]
    if np.any(high <= 0):
        raise ValueError(f"every fall must come after its rise, not {edges!r}")
    weights = np.tan(np.pi * np.minimum(high, MAX_HIGH_FRACTION * period) / period) ** 2
    return float(np.sum(weights * pulse_centres(e, period)) / np.sum(weights))
