"""The run-time settings of the receive path, declared once: their widths, units, ranges
and defaults, the Amaranth layout the gateware takes them in, and their conversion from
seconds (through :meth:`ReceiveParams.cycles`, the one place where seconds become cycles)."""

from dataclasses import dataclass

from amaranth.lib import data, enum

from .params import ReceiveParams


__all__ = ["Mode", "Setting", "SETTINGS", "group_layout", "settings_layout", "setting", "settings_defaults", "Settings"]


class Mode(enum.IntEnum, shape=1):
    """What opens a measure (the ``mode`` setting, and the mode a measure was taken in)."""
    #: The first acceptance opens it; arrivals are reported relative to channel 0 (seed 002).
    DTOA = 0
    #: The trigger input (the RF control signal, seed 000 §4) opens it; arrivals are reported
    #: relative to the trigger.
    TOA = 1


@dataclass(frozen=True)
class Setting:
    """One run-time setting.

    Parameters
    ----------
    name : str
        Field name in the layout (``window``).
    group : str
        ``"checker"`` (read by every US checker) or ``"capture"`` (by the capture unit).
    unit : str
        ``"cycles"``, ``"pulses"``, ``"flag"`` or ``"strobe"``.
    doc : str
        What it means.
    width : str or int
        Bits: a width of :class:`ReceiveParams` by its name (``"window_width"``), or a number.
    default : callable
        ``default(params)``, the value after reset, in the unit.
    minimum : int
        Smallest value the hardware takes (the register map refuses below it).
    maximum : callable or None
        ``maximum(params)``; default: anything that fits the width.
    shape : ShapeCastable or None
        The field's shape in the gateware, if not plain bits (``Mode``).
    """

    name: str
    group: str
    unit: str
    doc: str
    width: object
    default: object
    minimum: int = 0
    maximum: object = None
    shape: object = None

    def bits(self, **widths):
        """The width, from keyword widths named as in :class:`ReceiveParams`."""
        return self.width if isinstance(self.width, int) else widths[self.width]

    def width_for(self, params):
        """The width for ``params``, bits."""
        return self.bits(**_widths(params))

    def range(self, params):
        """``(minimum, maximum)`` for ``params``."""
        top = (1 << self.width_for(params)) - 1 if self.maximum is None else self.maximum(params)
        return self.minimum, top


def _period_top(p):
    return (1 << p.period_width) - 2      # the period counter must be able to exceed period_max


def _widths(p):
    return dict(pulse_width=p.pulse_width, period_width=p.period_width, window_width=p.window_width,
                edge_count_width=max(1, p.edge_pulses.bit_length()))


#: Every run-time setting, in the order of the layout.
SETTINGS = (
    Setting("pulses_required", "checker", "pulses", "consecutive carrier pulses that accept a burst",
            "pulse_width", lambda p: p.default_pulses_required, minimum=1),
    Setting("period_min", "checker", "cycles", "shortest accepted rising-edge-to-rising-edge period, cycles",
            "period_width", lambda p: p.default_period_min_cyc, minimum=1, maximum=_period_top),
    Setting("period_max", "checker", "cycles", "longest accepted period, cycles; longer silence ends a train",
            "period_width", lambda p: p.default_period_max_cyc, minimum=1, maximum=_period_top),
    Setting("min_high", "checker", "cycles", "shortest high time of a pulse, cycles; shorter is a glitch",
            "period_width", lambda p: p.default_min_high_cyc, minimum=1),
    Setting("centre_pulses", "checker", "pulses",
            "pulses of an accepted train whose two edges are timed (the walk-free arrival is their mean centre)",
            "edge_count_width", lambda p: max(1, p.edge_pulses), minimum=1, maximum=lambda p: max(1, p.edge_pulses)),
    Setting("enable", "capture", "flag", "measure; 0 abandons the measure in progress",
            1, lambda p: 1),
    Setting("mode", "capture", "flag", "0 DTOA (first acceptance opens), 1 TOA (trigger opens)",
            1, lambda p: 0, shape=Mode),
    Setting("clear", "capture", "strobe", "abandon the measure in progress and run a guard time",
            1, lambda p: 0),
    Setting("window", "capture", "cycles", "measurement window after the opening acceptance (TOA: the trigger), cycles",
            "window_width", lambda p: p.default_window_cyc),
    Setting("guard", "capture", "cycles", "guard time after each measure (none after a DTOA record of one channel), cycles",
            "window_width", lambda p: p.default_guard_cyc),
)

_BY_NAME = {s.name: s for s in SETTINGS}
#: How error messages name the settings given in seconds or pulses.
_WHAT = {"window": "window", "guard": "guard time", "period_min": "shortest period",
         "period_max": "longest period", "min_high": "minimum high time", "pulses_required": "pulses required",
         "centre_pulses": "centre pulses"}


def group_layout(group, **widths):
    """The settings of one group as a :class:`amaranth.lib.data.StructLayout`; ``widths``
    are the widths its fields need (``period_width=12, pulse_width=8``)."""
    return data.StructLayout({s.name: s.shape or s.bits(**widths) for s in SETTINGS if s.group == group})


def settings_layout(params):
    """All the settings for ``params``: a struct of the ``checker`` and ``capture`` groups."""
    return data.StructLayout({group: group_layout(group, **_widths(params)) for group in ("checker", "capture")})


def setting(view, name):
    """The field ``name`` of a settings value (a view of :func:`settings_layout`)."""
    return view[_BY_NAME[name].group][name]


def settings_defaults(params):
    """Reset value of every setting, as the nested dict a :func:`settings_layout` takes as ``init``."""
    out = {"checker": {}, "capture": {}}
    for s in SETTINGS:
        value = s.default(params)
        out[s.group][s.name] = s.shape(value) if s.shape is not None else value
    return out


@dataclass(frozen=True)
class Settings:
    """Run-time settings in physical units, for the firmware (on the board or in simulation).

    Every field left at ``None`` keeps the peripheral's reset value.

    Parameters
    ----------
    mode : str
        ``"dtoa"`` or ``"toa"``.
    window_s, guard_s, period_min_s, period_max_s, min_high_s : float or None
        Seconds.
    pulses : int or None
        Consecutive carrier pulses that accept a burst.
    centre_pulses : int or None
        Pulses of a train whose two edges are timed for the walk-free arrival.
    """

    mode: str = "dtoa"
    window_s: float = None
    guard_s: float = None
    period_min_s: float = None
    period_max_s: float = None
    min_high_s: float = None
    pulses: int = None
    centre_pulses: int = None

    def cycles(self, params):
        """The settings given, name -> value in the hardware's unit; checked against the
        ranges of :data:`SETTINGS`.

        Raises
        ------
        ValueError
            A value the hardware cannot hold, named with its value.
        """
        if not isinstance(params, ReceiveParams):
            raise TypeError(f"params must be a ReceiveParams, not {params!r}")
        if self.mode not in ("dtoa", "toa"):
            raise ValueError(f"mode must be 'dtoa' or 'toa', not {self.mode!r}")
        given = {"window": self.window_s, "guard": self.guard_s, "period_min": self.period_min_s,
                 "period_max": self.period_max_s, "min_high": self.min_high_s}
        out = {name: params.cycles(seconds, _WHAT[name], _BY_NAME[name].width_for(params))
               for name, seconds in given.items() if seconds is not None}
        if self.pulses is not None:
            out["pulses_required"] = self.pulses
        if self.centre_pulses is not None:
            if not params.edge_pulses:
                raise ValueError(f"centre pulses: this peripheral times no edges (edge_pulses=0), "
                                 f"so it cannot take {self.centre_pulses!r}")
            out["centre_pulses"] = self.centre_pulses
        for name, value in out.items():
            low, high = _BY_NAME[name].range(params)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{_WHAT[name]} must be between {low} and {high}, not {value!r}")
        return out
