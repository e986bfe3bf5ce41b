"""The SoC with the C firmware, in Verilator: the driver against the simulated peripheral."""

import numpy as np
import pytest

from experiment.demo import HEADINGS_DEG, POSITIONS, TRANSMITTERS, DemoConfig, _configuration
from experiment.soc_demo import prepare
from hdl.params import ReceiveParams
from sim.verilator.soc import VerilatedSoc, build_soc_library, parse_fixes
from soc.firmware import FirmwareConfig, build_firmware
from soc.regmap import RegisterMap
from soc.soc import Soc, uart_divisor
from sw.fixed_point import FixedConfig
from sw.sound import SPEED_20C


def test_firmware_fixes_equal_the_fixed_point_ones_on_the_same_waveforms(tmp_path):
    """One pose of the demo, two measures: the SoC's firmware (SERV) prints the fixes that
    sw.fixed_point computes from the records the soft-CPU model read, integer for integer,
    and reads every record."""
    cfg = DemoConfig(measures=2)
    run = prepare(cfg, TRANSMITTERS, "serv", tmp_path)
    _, _, rows, info = _configuration(cfg, 5, POSITIONS[1], HEADINGS_DEG[1], True, run)
    python, firmware = info["integer_fixes"]["fixed-point"], info["integer_fixes"]["firmware"]
    assert len(rows) == 4 and sorted(python) == [0, 1]
    assert {m: f[:3] for m, f in firmware.items()} == python
    # read_cyc: two records; fix_cyc: the integer path on SERV (3.2e6 measured; a bound well
    # above it, and far below the run's 10 M cycles, catches a loop that never ends).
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
        parse_fixes(text)


def test_soc_refuses_an_image_larger_than_its_ram():
    with pytest.raises(ValueError, match="more than the 4096-byte RAM"):
        Soc(RegisterMap(), [0] * 2000, ram_bytes=4096)
    with pytest.raises(ValueError, match="CPU must be serv or picorv32"):
        Soc(RegisterMap(), [], cpu="vexriscv")
