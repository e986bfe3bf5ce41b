"""The C firmware: its integer ALO path bit for bit against sw.fixed_point (compiled for
this machine), and its build for the RISC-V cores."""

import re
import struct
import subprocess

import numpy as np
import pytest

from hdl.settings import Settings
from soc import firmware
from soc.firmware import FIRMWARE_DIR, FirmwareConfig, build_firmware, config_header, zig_cc
from sw.alo import arrival_differences
from sw.fixed_point import FixedConfig, _ATAN_TABLE, alo_integer, atan2_cdeg, burst_slots, isqrt, pair_measures
from sw.sound import SPEED_20C as C
from toolchain import ToolNotFound

TX = np.array([[0.0, 0.0, 2.80], [2.40, 0.0, 2.80]])
CLK = 50e6


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """firmware/alo_fixed.c with tests/alo_cli.c, built for this machine by the same compiler."""
    exe = tmp_path_factory.mktemp("alo") / "alo_cli"
    subprocess.run([*zig_cc(), "cc", "-O2", "-std=c11", "-Wall", "-Wextra", "-Werror", "-I", str(FIRMWARE_DIR),
                    str(FIRMWARE_DIR / "alo_fixed.c"), str(FIRMWARE_DIR.parent / "tests" / "alo_cli.c"),
                    "-o", str(exe)], check=True, capture_output=True)

    def run(lines):
        out = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True)
        return [list(map(int, line.split())) for line in out.stdout.splitlines()]
    return run


def test_cordic_table_is_the_python_one():
    text = (FIRMWARE_DIR / "alo_fixed.c").read_text()
    table = re.search(r"atan_table\[24\] = \{([^}]*)\}", text).group(1)
    assert [int(v) for v in table.replace("\n", " ").split(",") if v.strip()] == _ATAN_TABLE


def test_isqrt_and_atan2_match_python(cli):
    rng = np.random.default_rng(1)
    ns = [0, 1, 2, 3, 4, 15, 16, 17, 2 ** 62, 2 ** 63 - 1, *[int(v) for v in rng.integers(0, 2 ** 63 - 1, 300)],
          *[int(v) ** 2 + d for v in rng.integers(0, 2 ** 31, 100) for d in (-1, 0, 1) if int(v) ** 2 + d >= 0]]
    assert [r[0] for r in cli([f"isqrt {n}" for n in ns])] == [isqrt(n) for n in ns]
    pairs = [(0, 0), (0, 1), (1, 0), (0, -1), (-1, 0), (-1, -1), (1, -1), (-1, 1), (5, -2 ** 40), (2 ** 40, 3),
             *[tuple(int(v) for v in p) for p in rng.integers(-2 ** 20, 2 ** 20, (300, 2))],
             *[tuple(int(v) for v in p) for p in rng.integers(-40, 40, (100, 2))]]
    assert [r[0] for r in cli([f"atan {y} {x}" for y, x in pairs])] == [atan2_cdeg(y, x) for y, x in pairs]


@pytest.mark.parametrize("spacing", [0.03, 0.10])
def test_fixes_are_bit_identical_to_python(cli, spacing):
    """Poses over seed 002 §5's area (as tests/test_fixed_point.py), counts with a few
    cycles of error, and counts beyond the spacing (non-physical): every output equal."""
    rng = np.random.default_rng(7)
    xy = np.stack([rng.uniform(-1.0, 3.4, 600), rng.uniform(-3.0, 3.0, 600)], axis=1)
    heading = rng.uniform(-np.pi, np.pi, len(xy))
    counts = np.round(arrival_differences(xy, heading, TX, spacing, C) * CLK).astype(int)
    counts[::3] += rng.integers(-30, 31, counts[::3].shape)
    counts[::17, 0, 0] = 100_000                        # 2 ms: more than either spacing allows
    cfg = FixedConfig(CLK, C, spacing, tuple(map(tuple, TX)))
    ixy, ih, ok = alo_integer(counts, cfg)
    got = cli([f"fix {cfg.a} {cfg.b} {cfg.heights[0]} {cfg.heights[1]} {cfg.path_q16} "
               + " ".join(str(int(v)) for v in c.ravel()) for c in counts])
    got = np.array(got)
    assert (~ok).sum() >= len(counts) // 17 and ok.sum() > len(counts) // 2
    np.testing.assert_array_equal(got[:, 0], ok)
    np.testing.assert_array_equal(got[ok, 1:3], ixy[ok])
    np.testing.assert_array_equal(got[ok, 3], ih[ok])


def test_burst_slots_and_pairing():
    period, first = 2_500_000, 25_000
    flight = [100_000, 400_000, 90_000, 480_000, 0, 20_000]      # < 0.2 of the period
    t = [first + k * period + f for k, f in zip([0, 1, 2, 3, 5, 6], flight)]
    assert burst_slots(t, first, period) == [0, 1, 2, 3, 5, 6]
    # A timestamp that wraps past 2**32 keeps counting.
    near = (1 << 32) - period // 3
    wrapped = [near, (near + period) % (1 << 32), (near + 2 * period + 1000) % (1 << 32)]
    assert np.diff(burst_slots(wrapped, near, period)).tolist() == [1, 1]
    # Measure 2's Tx2 (slot 5) has no Tx1 (slot 4 lost): only measures 0 and 1 pair.
    delays = [(k, -k) for k in range(6)]
    assert pair_measures([0, 1, 2, 3, 5, 6], delays) == [(0, [[0, 0], [1, -1]]), (1, [[2, -2], [3, -3]])]


def _alo():
    return FixedConfig(CLK, C, 0.03, tuple(map(tuple, TX)))


def test_configuration_converts_seconds_once_and_refuses_bad_values():
    cfg = FirmwareConfig(_alo(), 0.0005, 0.05, settings=Settings(window_s=0.004, pulses=4))
    writes = dict(cfg.register_writes())
    rm = cfg.regmap
    assert writes[rm.address("WINDOW")] == 200_000 and writes[rm.address("PULSES_REQUIRED")] == 4
    assert writes[rm.address("CTRL")] == rm.encode("CTRL", ENABLE=1)
    assert cfg.schedule_cyc() == (25_000, 2_500_000, 750_000)
    header = config_header(cfg)
    assert "#define FW_BURST_PERIOD_CYC 2500000u" in header and f".a = {cfg.alo.a}" in header
    with pytest.raises(ValueError, match="window"):
        FirmwareConfig(_alo(), 0.0005, 0.05, settings=Settings(window_s=10.0)).register_writes()
    with pytest.raises(ValueError, match="schedule"):
        FirmwareConfig(_alo(), 0.0005, 0.0)
    with pytest.raises(ValueError, match="RAM size"):
        FirmwareConfig(_alo(), 0.0005, 0.05, ram_bytes=1000)


@pytest.mark.parametrize("cpu", ["serv", "picorv32"])
def test_firmware_builds_for_each_core(tmp_path, cpu):
    image = build_firmware(tmp_path, FirmwareConfig(_alo(), 0.0005, 0.05), cpu)
    elf = image.elf.read_bytes()
    assert elf[:4] == b"\x7fELF" and struct.unpack_from("<H", elf, 0x12)[0] == 243     # EM_RISCV
    assert 0 < image.text and image.text + image.data + image.bss < image.ram_bytes
    words = image.hex.read_text().split()
    assert len(words) == image.ram_bytes // 4 and int(words[0], 16) == image.words[0] != 0
    # RV32I has no multiply: SERV's image calls compiler_rt for it, PicoRV32's (RV32IM) need not.
    mul = [w for w in image.words if w & 0xFE00707F == 0x02000033]              # MUL rd, rs1, rs2
    assert bool(mul) == (cpu == "picorv32")


def test_firmware_build_without_ziglang_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(firmware.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ToolNotFound, match="ziglang"):
        build_firmware(tmp_path, FirmwareConfig(_alo(), 0.0005, 0.05))
    with pytest.raises(ValueError, match="CPU"):
        build_firmware(tmp_path, FirmwareConfig(_alo(), 0.0005, 0.05), "vexriscv")


def test_firmware_too_big_for_its_ram_is_refused_with_the_sizes(tmp_path):
    with pytest.raises(ValueError, match=r"does not fit a 4096-byte RAM: it needs \d+ bytes more"):
        build_firmware(tmp_path, FirmwareConfig(_alo(), 0.0005, 0.05, ram_bytes=4096))
    with pytest.raises(ValueError, match="spacing must be a positive number, not -0.03"):
        FixedConfig(CLK, C, -0.03, tuple(map(tuple, TX)))
