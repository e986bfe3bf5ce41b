"""`build.py demo --soc`: the experiment's waveforms also played into the SoC (a RISC-V
core running the C firmware beside the peripheral, simulated by Verilator), whose UART
fixes become the ``firmware`` estimator, beside ``fixed-point``: :mod:`sw.fixed_point` on
the records the soft-CPU model read from the same waveforms, paired by the same rule
(:func:`sw.fixed_point.burst_slots`). The two must agree exactly: same integers."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from soc.firmware import FirmwareConfig, build_firmware
from sw.fixed_point import FixedConfig, alo_integer, burst_slots, pair_measures
from sw.sound import speed_of_sound


__all__ = ["SocRun", "prepare", "firmware_fixes", "fixed_point_fixes", "as_estimates", "cycle_report"]


@dataclass(frozen=True)
class SocRun:
    """What a worker needs to run the SoC (picklable)."""

    cpu: str
    library: str
    divisor: int
    channels: int
    clk_freq: float
    firmware: FirmwareConfig
    image: dict


def prepare(cfg, transmitters, cpu, out):
    """Build the firmware (into ``out/firmware``) and the SoC's Verilator model for the
    demo's configuration ``cfg``: the robot's belief of the installation
    (``transmitters``, the spacing, the speed of sound at the temperature) and the beacon's
    schedule."""
    from hdl.params import ReceiveParams
    from sim.verilator.soc import build_soc_library
    from soc.regmap import RegisterMap
    from soc.soc import uart_divisor

    params = ReceiveParams(clk_freq=cfg.clk_freq, channels=3)
    alo = FixedConfig(cfg.clk_freq, speed_of_sound(cfg.temperature_c), cfg.spacing, tuple(map(tuple, transmitters)))
    fw = FirmwareConfig(alo, first_burst_s=0.0005, burst_period_s=cfg.schedule_s, regmap=RegisterMap(params))
    image = build_firmware(Path(out) / "firmware", fw, cpu)
    library = build_soc_library(fw.regmap, image.words, cpu=cpu, ram_bytes=fw.ram_bytes)
    divisor = uart_divisor(cfg.clk_freq, 115200)
    return SocRun(cpu, str(library), divisor, params.channels, cfg.clk_freq, fw, image.as_dict())


def firmware_fixes(run, waveform, end_s, expected=0):
    """The SoC's output for ``waveform`` (:func:`sim.verilator.soc.parse_output`: its
    ``fixes``, ``{measure: (x_um, y_um, heading_cdeg, read_cyc, fix_cyc) or None}``, the
    records it read, its loss counts). The simulation goes on after ``end_s`` until
    ``expected`` fixes are printed (or a second has passed)."""
    from sim.verilator.soc import parse_output, run_soc
    return parse_output(run_soc(run.library, waveform, run.channels, run.clk_freq, run.divisor, end_s,
                                fixes=expected))


def fixed_point_fixes(run, records):
    """:mod:`sw.fixed_point` on the soft-CPU model's ``records``, paired as the firmware
    pairs them: ``{measure: (x_um, y_um, heading_cdeg) or None}``."""
    good = [r for r in records if r.complete]
    first, period, _ = run.firmware.schedule_cyc()
    pairs = pair_measures(burst_slots([r.t_first_cyc for r in good], first, period),
                          [r.arrivals_cyc[1:] for r in good])
    if not pairs:
        return {}
    xy, heading, ok = alo_integer(np.array([c for _, c in pairs]), run.firmware.alo)
    return {m: (int(xy[i, 0]), int(xy[i, 1]), int(heading[i])) if ok[i] else None
            for i, (m, _) in enumerate(pairs)}


def as_estimates(fixes, measures):
    """Per measure ``0 .. measures - 1``: positions (m) and headings (rad), NaN where none."""
    xy, heading = np.full((measures, 2), np.nan), np.full(measures, np.nan)
    for m, fix in fixes.items():
        if fix is not None and 0 <= m < measures:
            xy[m] = np.array(fix[:2]) / 1e6
            heading[m] = np.radians(fix[2] / 100)
    return xy, heading


def cycle_report(run, fixes, burst_period_s=0.1):
    """The CPU's cycles per record read and per fix (the peripheral's TIMESTAMP around the
    reads and around ``alo_fix``), and the share of one burst period of the paper (100 ms)
    at this clock that a fix costs (it reads two records)."""
    done = [f for f in fixes if f is not None]
    if not done:
        return {"cpu": run.cpu, "fixes": 0}
    read = np.array([f[3] for f in done]) / 2
    fix = np.array([f[4] for f in done])
    per_fix = 2 * read + fix
    budget = burst_period_s * run.clk_freq
    return {"cpu": run.cpu, "clk_freq_hz": run.clk_freq, "fixes": len(done),
            "cycles_per_record_read": {"mean": float(read.mean()), "max": float(read.max())},
            "cycles_per_fix": {"mean": float(fix.mean()), "max": float(fix.max())},
            "cycles_per_measure": {"mean": float(per_fix.mean()), "max": float(per_fix.max())},
            "share_of_burst_period": float(per_fix.max() / budget),
            "fixes_per_second_possible": float(run.clk_freq / per_fix.max()),
            "image": run.image}
