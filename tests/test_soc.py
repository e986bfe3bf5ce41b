"""The SoC with the C firmware, in Verilator: the driver against the simulated peripheral."""

from pathlib import Path

import numpy as np
import pytest

from hdl.settings import Settings
from sim.capture import CaptureSettings, capture
from sim.waveform import square_bursts
from sw.fixed_point import alo_integer, burst_slots, pair_measures

from experiment.demo import HEADINGS_DEG, POSITIONS, TRANSMITTERS, DemoConfig, _configuration
from experiment.soc_demo import prepare
from hdl.params import ReceiveParams
from sim.verilator.soc import VerilatedSoc, build_soc_library, parse_output, run_soc
from soc.firmware import FirmwareConfig, build_firmware
from soc.regmap import RegisterMap
from soc.soc import Soc, uart_divisor
from sw.fixed_point import FixedConfig
from sw.sound import SPEED_20C


def test_firmware_fixes_equal_the_fixed_point_ones_on_the_same_waveforms(tmp_path):
    """One pose of the demo, one measure (the SoC demo, in the slow tier, runs them all): the
    SoC's firmware (SERV) prints the fix that sw.fixed_point computes from the records the
    soft-CPU model read, integer for integer, and reads every record."""
    cfg = DemoConfig(measures=1)
    run = prepare(cfg, TRANSMITTERS, "serv", tmp_path)
    _, rows, info = _configuration(cfg, 5, POSITIONS[1], HEADINGS_DEG[1], True, run)
    python, firmware = info["integer_fixes"]["fixed-point"], info["integer_fixes"]["firmware"]
    assert len(rows) == 2 and sorted(python) == [0]
    assert {m: f[:3] for m, f in firmware.items()} == python
    assert info["firmware_records"] == [r["seq"] for r in rows]
    # read_cyc: two records; fix_cyc: the integer path on SERV (3.2e6 measured; a bound well
    # above it, and far below the run's 5 M cycles, catches a loop that never ends).
    assert all(0 < f[3] < 50_000 and 0 < f[4] < 8_000_000 for f in firmware.values())


def test_boot_refuses_a_peripheral_other_than_the_one_built_for(tmp_path):
    """Firmware built for an 8-record ring on a peripheral with 16: BOOT reports the
    geometry mismatch with the RING word read, HALT, and the error LED."""
    params = ReceiveParams()
    alo = FixedConfig(params.clk_freq, SPEED_20C, 0.03, tuple(map(tuple, TRANSMITTERS)))
    image = build_firmware(tmp_path, FirmwareConfig(alo, 0.0005, 0.05, regmap=RegisterMap(params, ring_depth=8)))
    soc_map = RegisterMap(params)
    model = VerilatedSoc(build_soc_library(soc_map, image.words), params.channels, uart_divisor(params.clk_freq, 115200))
    text = model.run(400_000)
    ring = soc_map.encode("RING", DEPTH=16, STRIDE=soc_map.record.stride * 4)
    assert text.splitlines() == [f"BOOT 3 {ring:#010x}", "HALT 3"]
    assert model.leds == 2 and model.framing_errors == 0
    with pytest.raises(ValueError, match="HALT 3"):
        parse_output(text)


def test_soc_refuses_an_image_larger_than_its_ram():
    with pytest.raises(ValueError, match="more than the 4096-byte RAM"):
        Soc(RegisterMap(), [0] * 2000, ram_bytes=4096)
    with pytest.raises(ValueError, match="CPU must be serv or picorv32"):
        Soc(RegisterMap(), [], cpu="vexriscv")


def _fast_bursts(first, period, bursts, rng):
    """Bursts every ``period``: 3 pulses of 40 kHz on three channels, channel 0 10 µs
    after the burst, the others a few µs from it by a different amount each burst (so
    that every record differs from the one it overwrites)."""
    t0 = first + period * np.arange(bursts) + 10e-6
    offsets = np.column_stack([np.zeros(bursts), rng.uniform(-4e-6, 4e-6, (bursts, 2))])
    return square_bursts(t0[:, None] + offsets, pulses=3)


def test_firmware_under_overflow_counts_every_loss_and_uses_no_torn_record(tmp_path):
    """Records every 0.17 ms, far faster than SERV solves them (a fix takes ~60 ms): the ring
    overflows again and again and some records are overwritten while the firmware reads
    them (this schedule gives such a torn read in the first catch-up; the simulation is
    deterministic). Its REC lines are records the soft-CPU model read with the same words
    (the fixes it made from them are sw.fixed_point's on the model's records of those
    sequence numbers), every record is read, lost or still in the ring, and the firmware's
    loss count equals the peripheral's OVERFLOWS. The first burst comes after the firmware has written
    its settings."""
    first, period, bursts = 0.003, 0.00017, 1200
    waveform = _fast_bursts(first, period, bursts, np.random.default_rng(3))
    params = ReceiveParams()
    settings = Settings(window_s=8e-5, guard_s=5e-5)
    model_records, info = capture(waveform, params=params, settings=CaptureSettings(window_s=8e-5, guard_s=5e-5),
                                  backend="verilator")
    assert len(model_records) == bursts and info["overflows"] == 0      # the model keeps up
    alo = FixedConfig(params.clk_freq, SPEED_20C, 0.03, tuple(map(tuple, TRANSMITTERS)))
    fw = FirmwareConfig(alo, first, period, settings=settings)
    image = build_firmware(tmp_path, fw)
    library = build_soc_library(fw.regmap, image.words)
    out = parse_output(run_soc(library, waveform, 3, params.clk_freq, uart_divisor(params.clk_freq, 115200),
                               waveform.duration_s + 0.3))
    lost, torn, overflows = out["lost"]
    read = out["records"]
    # Every record is read, counted lost, or still in the 16-record ring (the firmware is
    # still solving what it read when the run ends).
    assert torn >= 1 and lost == overflows and bursts - 16 <= len(read) + lost <= bursts
    assert read == sorted(read) and len(set(read)) == len(read)
    by_seq = {r.seq: r for r in model_records}
    used = [by_seq[s] for s in read if by_seq[s].complete]
    pairs = pair_measures(burst_slots([r.t_first_cyc for r in used], *fw.schedule_cyc()[:2]),
                          [r.arrivals_cyc[1:] for r in used])
    xy, heading, ok = alo_integer(np.array([c for _, c in pairs]), alo)
    python = {m: (int(xy[i, 0]), int(xy[i, 1]), int(heading[i])) if ok[i] else None for i, (m, _) in enumerate(pairs)}
    assert len(out["fixes"]) >= 2
    assert {m: f and f[:3] for m, f in out["fixes"].items()} == {m: python[m] for m in out["fixes"]}


@pytest.mark.parametrize("valid, flags, complete", [
    (0b111, (), True),
    (0b111, ("overflow",), True),            # it overwrote an unread record: itself it is whole
    (0b111, ("saturated",), False),
    (0b111, ("overflow", "timeout"), False),
    (0b011, (), False),                      # a channel missing
])
def test_a_record_is_complete_as_the_c_driver_says(valid, flags, complete):
    from soc.cpu import Record
    arrivals = tuple(0 if valid >> k & 1 else None for k in range(3))
    record = Record(seq=1, valid=valid, first=0, mode="dtoa", flags=flags, t_first_cyc=0, arrivals_cyc=arrivals,
                    pulses=(8, 8, 8), clk_freq=50e6)
    assert record.complete is complete
    # The C side rejects the same flags: every one of the record's but OVERFLOW.
    source = (Path(__file__).resolve().parent.parent / "firmware" / "dtoa.c").read_text()
    body = source[source.index("int dtoa_record_complete"):]
    for name in ("TIMEOUT", "REJECTED", "INCOMPLETE", "SATURATED"):
        assert f"DTOA_FLAG_{name}_MASK" in body
    assert "DTOA_FLAG_OVERFLOW_MASK" not in body
