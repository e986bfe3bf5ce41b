"""The ALO installation a robot believes: where the transmitters are, the receivers'
spacing, the air's temperature and the beacons' schedule (seed 002 §4, §6).

This is data, not a measurement: every layer that needs the room (the experiment, the
boards' firmware build, the tracker of :mod:`sw.track`) reads it from here, and a
calibration (:mod:`sw.calibration`) corrects it.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .sound import speed_of_sound


__all__ = ["Installation", "PAPER_ROOM", "TRANSMITTERS", "BURST_PULSES"]

#: Seed 002 §4, §6: two ceiling transmitters 2.40 m apart, 2.80 m up.
TRANSMITTERS = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])
#: Carrier periods per burst, by transmitter: the length tells which transmitter fired.
BURST_PULSES = (8, 12)


@dataclass(frozen=True)
class Installation:
    """An ALO room as the system believes it.

    Parameters
    ----------
    transmitters_m : array_like, shape (T, 3), metres
    spacing_m : float, metres
        The receiver triangle's side ``a`` (SYSTEM.md §3).
    temperature_c : float, °C
        The air's, for the speed of sound.
    burst_pulses : tuple of int, one per transmitter
    schedule_s : float, seconds
        Time between bursts; the transmitters fire in turn (Tx1, Tx2, Tx1, ...).
    first_burst_s : float or None, seconds
        Emission time of a Tx1 burst on the receiver's clock, where the beacons and the
        receiver share a time base; None (the default): not known, the burst lengths tell
        which transmitter fired (:func:`sw.track.burst_slots`).
    floor_m : ((x_min, x_max), (y_min, y_max)) or None, metres
        The floor the robot moves on, from the room's plan: a fix outside it is not a
        choice the tracker makes (a whole-period choice can put one metres away, through
        a wall, as well as the right one fits). None (the default): anywhere.
    """
    transmitters_m: np.ndarray = field(default_factory=lambda: TRANSMITTERS.copy())
    spacing_m: float = 0.03
    temperature_c: float = 20.0
    burst_pulses: tuple = BURST_PULSES
    schedule_s: float = 0.05
    first_burst_s: float = None
    floor_m: tuple = None

    def __post_init__(self):
        tx = np.array(self.transmitters_m, dtype=float)
        if tx.ndim != 2 or tx.shape[1] != 3 or len(tx) < 1 or not np.all(np.isfinite(tx)):
            raise ValueError(f"transmitters must be finite (x, y, z) rows, not {self.transmitters_m!r}")
        object.__setattr__(self, "transmitters_m", tx)
        for name in ("spacing_m", "schedule_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, not {value!r}")
        if not isinstance(self.temperature_c, (int, float)) or not -50 <= self.temperature_c <= 60:
            raise ValueError(f"temperature must be from -50 to 60 °C, not {self.temperature_c!r}")
        if self.first_burst_s is not None and not (isinstance(self.first_burst_s, (int, float))
                                                   and math.isfinite(self.first_burst_s)):
            raise ValueError(f"first_burst_s must be a finite number of seconds or None, not {self.first_burst_s!r}")
        pulses = tuple(self.burst_pulses)
        if len(pulses) != len(tx) or not all(isinstance(p, int) and p > 0 for p in pulses):
            raise ValueError(f"burst pulses must be one positive integer per transmitter, not {self.burst_pulses!r}")
        object.__setattr__(self, "burst_pulses", pulses)
        if self.floor_m is not None:
            floor = np.array(self.floor_m, dtype=float).reshape(2, 2) if np.size(self.floor_m) == 4 else None
            if floor is None or not np.all(np.isfinite(floor)) or not np.all(floor[:, 0] < floor[:, 1]):
                raise ValueError(f"the floor must be ((x_min, x_max), (y_min, y_max)) in metres, each min below its "
                                 f"max, not {self.floor_m!r}")
            object.__setattr__(self, "floor_m", tuple(map(tuple, floor.tolist())))

    @property
    def speed_m_s(self):
        return speed_of_sound(self.temperature_c)

    def as_dict(self):
        return {"transmitters_m": self.transmitters_m.tolist(), "spacing_m": self.spacing_m,
                "temperature_c": self.temperature_c, "burst_pulses": list(self.burst_pulses),
                "schedule_s": self.schedule_s, "first_burst_s": self.first_burst_s,
                "floor_m": None if self.floor_m is None else [list(r) for r in self.floor_m]}


#: The paper's room with the demo's compressed schedule (a burst every 50 ms).
PAPER_ROOM = Installation()
