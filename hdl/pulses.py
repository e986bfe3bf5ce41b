"""The US checkers' shared front: their settings registered once with the values derived
from them (:class:`CheckerLimits`), and the pulse detector that tells a carrier pulse from a
glitch (:class:`PulseDetector`)."""

from amaranth import Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .settings import group_layout


__all__ = ["LimitsSignature", "CheckerLimits", "PulseDetector", "checker_settings"]


class LimitsSignature(wiring.Signature):
    """The US checker's settings as its logic uses them: registered, with the values
    derived from them (complements, minus one, compares with constants), so that no
    arithmetic on a setting stands in a timing path. Made once by :class:`CheckerLimits`
    and shared by every checker of a receive path.

    Members
    -------
    min_high : Out(period_width)
        The minimum high time (0 acts as 1).
    mh_is1, mh_is2, mh_over2 : Out(1)
        ``min_high == 1``, ``== 2``, ``> 2``.
    mh_minus1 : Out(period_width)
    mh_minus2 : Out(signed(period_width + 1))
    period_min_m1_n : Out(period_width)
        ``~(period_min - 1)``.
    period_min_zero : Out(1)
    period_max_n : Out(period_width)
        ``~period_max``.
    required : Out(pulse_width)
        Pulses required (0 acts as 1).
    required_is1 : Out(1)
    required_m1_n : Out(pulse_width)
        ``~(required - 1)``.
    centre_pulses : Out(range(edge_pulses + 1))
        (With ``edge_pulses``.) Pulses whose edges are timed (0 acts as 1).
    """

    def __init__(self, *, period_width, pulse_width, edge_pulses=0):
        pw, cw = period_width, pulse_width
        # After reset the values are the most conservative ones (the longest periods: the
        # complements start at 0, which on an iCE40 costs no inverter in front of a carry
        # chain; nothing is quiet yet).
        super().__init__({
            "min_high":        Out(pw, init=1),
            "mh_is1":          Out(1, init=1),
            "mh_is2":          Out(1),
            "mh_over2":        Out(1),
            "mh_minus1":       Out(pw),
            "mh_minus2":       Out(signed(pw + 1), init=-1),
            "period_min_m1_n": Out(pw),
            "period_min_zero": Out(1),
            "period_max_n":    Out(pw),
            "required":        Out(cw, init=1),
            "required_is1":    Out(1, init=1),
            "required_m1_n":   Out(cw),
            **({"centre_pulses": Out(range(edge_pulses + 1), init=edge_pulses)} if edge_pulses else {}),
        })


def checker_settings(period_width, pulse_width, edge_pulses):
    """The checker group's layout and reset value."""
    layout = group_layout("checker", period_width=period_width, pulse_width=pulse_width,
                          edge_count_width=max(1, edge_pulses.bit_length()))
    init = {"pulses_required": 3, "period_max": (1 << period_width) - 2, "min_high": 1,
            "centre_pulses": max(1, edge_pulses)}
    return In(layout, init=init)


class CheckerLimits(wiring.Component):
    """The checkers' settings, registered with their derived values (:class:`LimitsSignature`).

    A change of ``min_high`` or ``pulses_required`` reaches ``min_high``/``required`` a
    cycle after it is presented and the values derived from them a cycle later; the
    period limits take one cycle.

    Members
    -------
    settings : In(group_layout("checker", ...))
    limits : Out(LimitsSignature)
    """

    def __init__(self, *, period_width, pulse_width, edge_pulses=0):
        self.period_width, self.pulse_width, self.edge_pulses = period_width, pulse_width, edge_pulses
        super().__init__({
            "settings": checker_settings(period_width, pulse_width, edge_pulses),
            "limits":   Out(LimitsSignature(period_width=period_width, pulse_width=pulse_width,
                                            edge_pulses=edge_pulses)),
        })

    def elaborate(self, platform):
        m = Module()
        pw, cw = self.period_width, self.pulse_width
        s, q = self.settings, self.limits
        m.d.sync += [q.min_high.eq(Mux(s.min_high == 0, 1, s.min_high)),
                     q.mh_is1.eq(q.min_high == 1), q.mh_is2.eq(q.min_high == 2), q.mh_over2.eq(q.min_high > 2),
                     q.mh_minus1.eq(q.min_high - 1), q.mh_minus2.eq(q.min_high - 2)]
        # The compares are additions (see `hdl.arith`), so the periods are kept complemented.
        m.d.sync += [q.period_min_m1_n.eq(~(s.period_min - 1)[:pw]), q.period_min_zero.eq(s.period_min == 0),
                     q.period_max_n.eq(~s.period_max),
                     q.required.eq(Mux(s.pulses_required == 0, 1, s.pulses_required)),
                     q.required_is1.eq(q.required == 1), q.required_m1_n.eq(~(q.required - 1)[:cw])]
        if self.edge_pulses:
            wanted = s.centre_pulses
            m.d.sync += q.centre_pulses.eq(Mux(wanted == 0, 1,
                                               Mux(wanted > self.edge_pulses, self.edge_pulses, wanted)))
        return m


class PulseDetector(wiring.Component):
    """High runs of a comparator output that are pulses: at least ``min_high`` cycles long.

    ``pulse`` is high in the cycle in which a high run reaches ``min_high`` cycles (once a
    run), ``pending`` while a high run is shorter (it may still become a pulse), ``rise`` on
    the first cycle of a high run, ``fall`` on the first low cycle after one. ``min_high``
    and the values derived from it come from :class:`CheckerLimits`.

    Members
    -------
    rx : In(1)
    limits : In(LimitsSignature)
    rise, fall, pulse, pending : Out(1)
    """

    def __init__(self, *, period_width, pulse_width, edge_pulses=0):
        self.width = period_width
        super().__init__({
            "rx":      In(1),
            "limits":  In(LimitsSignature(period_width=period_width, pulse_width=pulse_width,
                                          edge_pulses=edge_pulses)),
            "rise":    Out(1),
            "fall":    Out(1),
            "pulse":   Out(1),
            "pending": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        pw = self.width
        lim = self.limits
        rx_prev = Signal()
        m.d.sync += rx_prev.eq(self.rx)
        rise = self.rise
        m.d.comb += [rise.eq(self.rx & ~rx_prev), self.fall.eq(~self.rx & rx_prev)]

        # togo = min_high - 1 - (length of the current high run, counting this cycle): the
        # run becomes a pulse in the cycle in which it reaches min_high (togo would go from 0
        # to -1), and is pending (may still become one) while shorter. It stops at -1: a run
        # becomes a pulse once. For timing, the tests on it are made a cycle ahead:
        # one_short is "togo == 0", under is "togo > 0"; on a rising edge the run is 1 long.
        togo = Signal(signed(pw + 1))
        one_short, under = Signal(), Signal()
        with m.If(~self.rx):
            m.d.sync += togo.eq(lim.mh_minus1)
        with m.Elif(rise):
            m.d.sync += togo.eq(lim.mh_minus2)
        with m.Elif(~togo[-1]):
            m.d.sync += togo.eq(togo - 1)
        m.d.sync += [
            one_short.eq(Mux(self.rx, Mux(rx_prev, togo == 1, lim.mh_is2), lim.mh_is1)),
            under.eq(Mux(self.rx, Mux(rx_prev, ~togo[-1] & (togo[1:] != 0), lim.mh_over2), ~lim.mh_is1)),
        ]
        m.d.comb += [self.pulse.eq(self.rx & Mux(rise, lim.mh_is1, one_short)),
                     self.pending.eq(self.rx & Mux(rise, ~lim.mh_is1, under))]
        return m
