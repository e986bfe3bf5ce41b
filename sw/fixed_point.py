"""The ALO closed form in integers only, as the C code on a MicroBlaze would run it: fixed
point, no trigonometry at run time, square roots and the heading angle by integer routines.

Every intermediate value stays below 2**63 for rooms up to 50 m across (checked by
:func:`alo_integer`'s ``check_range``), so the same steps port to C with ``int64_t``.

Units: lengths in L = 1/8 µm, so that one 20 ns clock cycle of sound path (6.9 µm) is 55 L.
"""

from dataclasses import dataclass

import numpy as np


__all__ = ["isqrt", "atan2_cdeg", "FixedConfig", "alo_integer", "burst_slots", "pair_measures"]

L_PER_M = 8_000_000
_LIMIT = 1 << 63


def isqrt(n):
    """Integer square root rounded to nearest, by Newton's method on integers."""
    if n < 0:
        raise ValueError(f"square root of a negative number: {n!r}")
    if n == 0:
        return 0
    x = 1 << ((n.bit_length() + 1) // 2)
    while True:
        y = (x + n // x) // 2
        if y >= x:
            break
        x = y
    # x = floor(sqrt(n)); round to nearest: (x + 1/2)² > n  <=>  x² + x >= n
    return x + 1 if x * x + x < n else x


# atan(2**-i) in centidegrees × 2**8, the CORDIC table (a constant table in the C code).
_ATAN_TABLE = [round(np.degrees(np.arctan(2.0 ** -i)) * 100 * 256) for i in range(24)]


def atan2_cdeg(y, x):
    """atan2 in centidegrees (-18000, 18000], by CORDIC vectoring: shifts and adds only."""
    if x == 0 and y == 0:
        return 0
    angle = 0
    if x < 0:                       # rotate by ±180° into the right half-plane
        x, y = -x, -y
        angle = 18000 * 256 if y <= 0 else -18000 * 256
    # Scale to 30 bits so that the shifts keep precision for small and large inputs alike.
    shift = 30 - max(abs(x), abs(y)).bit_length()
    x, y = (x << shift, y << shift) if shift >= 0 else (x >> -shift, y >> -shift)
    for i, step in enumerate(_ATAN_TABLE):
        if y > 0:
            x, y = x + (y >> i), y - (x >> i)
            angle += step
        else:
            x, y = x - (y >> i), y + (x >> i)
            angle -= step
    result = (angle + 128) >> 8
    return result - 36000 if result > 18000 else result


@dataclass(frozen=True)
class FixedConfig:
    """Firmware constants, computed once (on the host, or at start-up).

    Parameters
    ----------
    clk_freq : float, Hz
    c : float, m/s
    spacing : float, metres
    transmitters : ndarray, shape (2, 3), metres: Tx1 at (0, 0, h1), Tx2 at (b, 0, h2)
        (the frame of seed 002 Fig. 6).
    """

    clk_freq: float
    c: float
    spacing: float
    transmitters: tuple

    def __post_init__(self):
        for name in ("clk_freq", "c", "spacing"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, not {value!r}")
        tx = np.asarray(self.transmitters, dtype=float)
        if tx.shape != (2, 3) or tx[0, 0] != 0 or tx[0, 1] != 0 or tx[1, 1] != 0 or tx[1, 0] <= 0:
            raise ValueError("the integer path takes Tx1 at (0, 0, h1) and Tx2 at (b, 0, h2) with b > 0, "
                             f"not {tx.tolist()!r}")

    @property
    def path_q16(self):
        """Sound path per clock cycle, L units, Q16."""
        return round(self.c / self.clk_freq * L_PER_M * 65536)

    @property
    def a(self):
        return round(self.spacing * L_PER_M)

    @property
    def heights(self):
        return tuple(round(z * L_PER_M) for z in np.asarray(self.transmitters)[:, 2])

    @property
    def b(self):
        return round(float(np.asarray(self.transmitters)[1, 0]) * L_PER_M)


def _unit_q14(wx, wy):
    """(wx, wy) scaled to length 2**14, integers."""
    big = max(abs(wx), abs(wy))
    if big == 0:
        return 0, 0
    shift = max(0, big.bit_length() - 30)
    wx, wy = wx >> shift if wx >= 0 else -((-wx) >> shift), wy >> shift if wy >= 0 else -((-wy) >> shift)
    norm = isqrt(wx * wx + wy * wy)
    return (wx << 14) // norm, (wy << 14) // norm


def alo_integer(counts, cfg, check_range=True):
    """ALO closed form on integers.

    Parameters
    ----------
    counts : array_like of int, shape (n, 2, 2)
        Arrival differences in clock cycles, later minus reference, per transmitter
        ``[dt2, dt3]`` (what the peripheral's record holds).
    cfg : FixedConfig

    Returns
    -------
    xy_um : ndarray of int, shape (n, 2), micrometres (0 where non-physical)
    heading_cdeg : ndarray of int, shape (n,), centidegrees
    ok : ndarray of bool, shape (n,): False where an arrival difference is larger than
        the spacing allows (non-physical)
    """
    counts = np.asarray(counts)
    n = counts.shape[0]
    a, b = cfg.a, cfg.b
    h = cfg.heights
    k = cfg.path_q16
    out_xy = np.zeros((n, 2), dtype=np.int64)
    out_h = np.zeros(n, dtype=np.int64)
    ok = np.zeros(n, dtype=bool)
    seen = []
    for m in range(n):
        d = [[(-int(counts[m, t, j]) * k + (1 << 15)) >> 16 for j in range(2)] for t in range(2)]
        rho, fail = [], False
        for t in range(2):
            s2 = d[t][0] ** 2 + d[t][1] ** 2
            if s2 >= a * a:
                fail = True
                break
            num = h[t] * isqrt(s2)
            den = isqrt(a * a - s2)
            rho.append((num + den // 2) // den)
            seen += [s2, num, a * a]
        if fail:
            continue
        r1s, r2s = rho[0] ** 2, rho[1] ** 2
        x = (r1s - r2s + b * b + b) // (2 * b)
        y = isqrt(max(r1s - x * x, 0))
        seen += [r1s, r2s, b * b]
        best = None
        for sign in (1, -1):
            units = []
            for t, tx_x in enumerate((0, b)):
                px, py = tx_x - x, -sign * y          # from the robot to the projection
                d1, d2 = d[t]
                # w = P · conj(D): points along the heading (P rotated back by α).
                wx, wy = px * d1 + py * d2, py * d1 - px * d2
                seen += [wx, wy]
                units.append(_unit_q14(wx, wy))
            agree = units[0][0] * units[1][0] + units[0][1] * units[1][1]
            if best is None or agree > best[0]:
                best = (agree, sign * y, units)
        _, yy, units = best
        out_xy[m] = ((x + 4) >> 3, (yy + 4) >> 3 if yy >= 0 else -((-yy + 4) >> 3))
        out_h[m] = atan2_cdeg(units[0][1] + units[1][1], units[0][0] + units[1][0])
        ok[m] = True
    if check_range and seen and max(abs(v) for v in seen) >= _LIMIT:
        raise OverflowError("an intermediate value of the integer ALO path exceeds 64 bits")
    return out_xy, out_h, ok


def burst_slots(t_first_cyc, first_cyc, period_cyc):
    """The beacon's burst slot of each record, as the firmware counts it (``firmware/main.c``):
    bursts every ``period_cyc`` (Tx1, Tx2, Tx1, ...: slot ``k`` is measure ``k // 2`` and
    transmitter ``k % 2``), the first at ``first_cyc``. A record's first arrival comes
    less than 0.2 of a period after its burst (the flight), so the first record's slot is
    ``(t - first + 0.3 period) // period`` (the nearest slot to ``(t - first) / period -
    0.2``) and each later one that of the record before it plus the nearest whole number of
    periods between them, which lets the 32-bit timestamp wrap. Integers, modulo 2**32, as
    in the C code."""
    mask = (1 << 32) - 1
    lead = 3 * period_cyc // 10
    slots, k, prev = [], 0, None
    for t in t_first_cyc:
        t = int(t)
        if prev is None:
            k = ((t - first_cyc + lead) & mask) // period_cyc
        else:
            k = (k + (((t - prev) & mask) + period_cyc // 2 & mask) // period_cyc) & mask
        prev = t
        slots.append(k)
    return slots


def pair_measures(slots, delays):
    """The measures the firmware solves: ``[(measure, counts)]`` with ``counts`` the
    ``(2, 2)`` cycle differences ``[[dt2, dt3] of Tx1, [dt2, dt3] of Tx2]``, from records in
    order with their ``slots`` (:func:`burst_slots`) and ``delays`` (per record, the two
    later-minus-reference differences). A Tx2 record pairs with the last Tx1 record if it
    is of the same measure; a Tx1 record replaces an unpaired one."""
    out, pending = [], None
    for k, d in zip(slots, delays):
        measure, tx = divmod(k, 2)
        if tx == 0:
            pending = (measure, [int(d[0]), int(d[1])])
        elif pending is not None and pending[0] == measure:
            out.append((measure, [pending[1], [int(d[0]), int(d[1])]]))
            pending = None
    return out
