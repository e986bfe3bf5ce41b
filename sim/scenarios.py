"""Declarative scenarios: the ALO room (seed 002), the benches of seed 000, the station
triangle of seed 001. Each is a small JSON-able description the command line accepts."""

import dataclasses
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sw.alo import receiver_positions
from .physics import Channel, Emission, Room, Transducer, synthesize


__all__ = ["Scenario", "SCENARIOS", "load_scenario"]


@dataclass
class Scenario:
    """What a synthetic recording contains.

    Parameters
    ----------
    name, description : str
    receivers : list of (x, y, z), metres — or, with ``robot``, computed from it
    emitters : list of dict(time_s, position, pulses)
    mode : ``"dtoa"`` or ``"toa"``
    robot : dict(x, y, heading_deg, spacing) or None: the ALO robot whose R1, R2, R3 are
        the receivers
    channels : list of dict(gain, threshold, delay_s, noise) or None (nominal)
    room : dict(size, origin, reflection, max_order) or None (free field)
    temperature_c, humidity : air
    trigger : bool: add the RF trigger at each emission (synchronous systems)
    """

    name: str
    description: str
    emitters: list
    receivers: list = None
    mode: str = "dtoa"
    robot: dict = None
    channels: list = None
    room: dict = field(default_factory=lambda: asdict(Room()))
    temperature_c: float = 20.0
    humidity: float = 0.5
    trigger: bool = False
    transducer: dict = field(default_factory=lambda: asdict(Transducer()))

    def __post_init__(self):
        def fail(field_name, problem):
            raise ValueError(f"scenario {self.name!r}, field {field_name!r}: {problem}")

        def number(value):
            return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)

        def point(value):
            return isinstance(value, (list, tuple)) and len(value) == 3 and all(map(number, value))

        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                fail(name, f"must be text, not {getattr(self, name)!r}")
        if self.mode not in ("dtoa", "toa"):
            fail("mode", f"must be 'dtoa' or 'toa', not {self.mode!r}")
        if not isinstance(self.emitters, list) or not self.emitters:
            fail("emitters", f"must be a non-empty list of {{time_s, position, pulses}}, not {self.emitters!r}")
        for k, e in enumerate(self.emitters, start=1):
            if not isinstance(e, dict) or not number(e.get("time_s")) or not point(e.get("position")):
                fail("emitters", f"entry {k} needs a number time_s and a position [x, y, z], not {e!r}")
            pulses = e.get("pulses", 8)
            if not isinstance(pulses, int) or isinstance(pulses, bool) or pulses < 1:
                fail("emitters", f"entry {k}: pulses must be a positive integer, not {pulses!r}")
        if self.robot is None:
            if not isinstance(self.receivers, list) or not all(map(point, self.receivers)):
                fail("receivers", f"must be a list of [x, y, z] (or give robot), not {self.receivers!r}")
        elif not (isinstance(self.robot, dict)
                  and all(number(self.robot.get(k)) for k in ("x", "y", "heading_deg", "spacing"))):
            fail("robot", f"must give numbers x, y, heading_deg and spacing, not {self.robot!r}")
        if self.channels is not None and not (isinstance(self.channels, list)
                                              and all(isinstance(c, dict) for c in self.channels)):
            fail("channels", f"must be a list of {{gain, threshold, delay_s, noise}}, not {self.channels!r}")
        for name in ("temperature_c", "humidity"):
            if not number(getattr(self, name)):
                fail(name, f"must be a number, not {getattr(self, name)!r}")
        if not isinstance(self.trigger, bool):
            fail("trigger", f"must be true or false, not {self.trigger!r}")
        for name in ("room", "transducer"):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), dict):
                fail(name, f"must be an object, not {getattr(self, name)!r}")

    def receiver_positions(self):
        if self.robot is not None:
            r = self.robot
            pos = receiver_positions(np.array([r["x"], r["y"]]), np.radians(r["heading_deg"]), r["spacing"])
            return pos
        return np.asarray(self.receivers, dtype=float)

    def waveform(self, rng=None):
        """Synthesize the comparator outputs; ground truth travels in ``waveform.truth``."""
        rx = self.receiver_positions()
        channels = [Channel(**c) for c in self.channels] if self.channels else None
        room = Room(**{k: tuple(v) if isinstance(v, list) else v for k, v in self.room.items()}) if self.room else None
        emissions = [Emission(e["time_s"], tuple(e["position"]), e.get("pulses", 8)) for e in self.emitters]
        w = synthesize(emissions, rx, channels, room=room, temperature_c=self.temperature_c,
                       humidity=self.humidity, transducer=Transducer(**self.transducer),
                       rng=rng if rng is not None else np.random.default_rng(0), trigger=self.trigger)
        w.truth.update(scenario=self.name, receivers=rx.tolist(), robot=self.robot, mode=self.mode)
        return w

    def to_json(self):
        return json.dumps(asdict(self), indent=2)


# The ceiling 1 cm above the transmitters, so that their images do not coincide with them.
ROOM = dict(size=(5.0, 7.0, 2.81), origin=(-1.3, -3.5, 0.0), reflection=0.4, max_order=1)

SCENARIOS = {
    "alo-room": Scenario(
        name="alo-room",
        description="Seed 002 §6: transmitters at (0, 0, 2.80) and (2.40, 0, 2.80) m firing in turn "
                    "every 100 ms (8 and 12 pulses), the robot at (1.00, 1.00) m heading 0°, 3 cm spacing",
        emitters=[dict(time_s=0.0005, position=(0.0, 0.0, 2.80), pulses=8),
                  dict(time_s=0.1005, position=(2.40, 0.0, 2.80), pulses=12)],
        robot=dict(x=1.0, y=1.0, heading_deg=0.0, spacing=0.03),
        room=ROOM),
    "sync-bench": Scenario(
        name="sync-bench",
        description="Seed 000 §4: the object at (0.30, 0.50) m emits with an RF trigger; sensors at "
                    "(0, 0) and (0.60, 0) m",
        emitters=[dict(time_s=0.0005, position=(0.30, 0.50, 0.0), pulses=8)],
        receivers=[(0.0, 0.0, 0.0), (0.60, 0.0, 0.0)], mode="toa", trigger=True, room=None),
    "async-bench": Scenario(
        name="async-bench",
        description="Seed 000 §5: the object at (0.30, 0.50) m emits without trigger; sensors at "
                    "(0, 0), (0.30, 0), (0.60, 0) m",
        emitters=[dict(time_s=0.0005, position=(0.30, 0.50, 0.0), pulses=8)],
        receivers=[(0.0, 0.0, 0.0), (0.30, 0.0, 0.0), (0.60, 0.0, 0.0)], room=None),
    "stations": Scenario(
        name="stations",
        description="Seed 001 §2 with ultrasound: stations A (2, 0), B (0, 2), C (0, 0) m as rx0, rx1, "
                    "rx2; the object at (0.60, 0.50) m",
        emitters=[dict(time_s=0.0005, position=(0.60, 0.50, 0.0), pulses=8)],
        receivers=[(2.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 0.0)], room=None),
}


def load_scenario(name_or_path):
    """A scenario by name, or from a JSON file with the fields of :class:`Scenario`."""
    if name_or_path in SCENARIOS:
        return SCENARIOS[name_or_path]
    path = Path(name_or_path)
    if not path.exists():
        raise ValueError(f"no scenario named {name_or_path!r} (known: {', '.join(SCENARIOS)}) "
                         f"and no such JSON file")
    try:
        fields = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a scenario description (not JSON: {error})") from None
    if not isinstance(fields, dict):
        raise ValueError(f"{path}: not a scenario description (a JSON object of the fields of Scenario)")
    known = {f.name for f in dataclasses.fields(Scenario)}
    unknown = sorted(set(fields) - known)
    missing = sorted({"name", "description", "emitters"} - set(fields))
    if unknown or missing:
        raise ValueError(f"{path}: not a scenario description: "
                         + "; ".join(([f"unknown field{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}"] if unknown else [])
                                     + ([f"missing {', '.join(missing)}"] if missing else [])))
    try:
        return Scenario(**fields)
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
