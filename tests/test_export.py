"""Register-map exports: the C header compiles, the SVD lists every field, the JSON agrees
with the addresses the soft-CPU model uses, and `build.py regmap` writes them."""

import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hdl.params import ReceiveParams
from soc.cpu import SoftCPU
from soc.export import export
from soc.regmap import RegisterMap


ROOT = Path(__file__).resolve().parent.parent
MAPS = [RegisterMap(), RegisterMap(ReceiveParams(channels=6, clk_freq=52e6), ring_depth=64)]


@pytest.mark.parametrize("rm", MAPS, ids=["default", "6ch"])
def test_c_header_compiles_and_computes_record_addresses(tmp_path, rm):
    header = tmp_path / "dtoa_regs.h"
    header.write_text(export(rm, "c"))
    main = tmp_path / "main.c"
    main.write_text('#include <stdio.h>\n#include "dtoa_regs.h"\n'
                    'int main(void) { printf("%u %u %u\\n", DTOA_SEQ_ADDR, DTOA_STATUS_IRQ_PENDING_MASK, '
                    'dtoa_record_address(21, 3)); return 0; }\n')
    gcc = shutil.which("gcc")
    assert gcc, "gcc is needed (the project's set-up assumes a C compiler)"
    subprocess.run([gcc, "-Wall", "-Werror", "-c", str(header), "-o", str(tmp_path / "h.o")], check=True)
    subprocess.run([gcc, "-Wall", "-Werror", str(main), "-o", str(tmp_path / "main")], check=True)
    out = subprocess.run([str(tmp_path / "main")], capture_output=True, text=True, check=True).stdout.split()
    assert [int(x) for x in out] == [rm.address("SEQ"), 1 << 24, rm.record_address(21, 3)]


@pytest.mark.parametrize("rm", MAPS, ids=["default", "6ch"])
def test_svd_parses_and_lists_every_field(rm):
    root = ET.fromstring(export(rm, "svd"))
    top = root.find("./peripherals/peripheral/registers")
    regs = {r.findtext("name"): r for r in top.findall("register")}
    for reg in rm.registers:
        node = regs[reg.name]
        assert int(node.findtext("addressOffset"), 16) == reg.address
        assert int(node.findtext("resetValue"), 16) == reg.reset
        assert {f.findtext("name") for f in node.iter("field")} == {f.name for f in reg.fields}
    cluster = top.find("cluster")
    assert int(cluster.findtext("dim")) == rm.ring_depth
    words = [r.findtext("name") for r in cluster.findall("register")]
    assert words == rm.record.word_names()
    flags = cluster.find("register[name='FLAGS']/fields")
    assert {f.findtext("name") for f in flags} == set(rm.record.FLAG_FIELDS)


def test_json_addresses_are_the_cpu_models():
    rm = RegisterMap()
    doc = json.loads(export(rm, "json"))
    cpu = SoftCPU(bus=None, regmap=rm)
    for reg in doc["registers"]:
        assert cpu.map.address(reg["name"]) == reg["address"]
    assert doc["ring"]["base"] == rm.record_address(0)
    assert doc["ring"]["stride"] == rm.record_address(1) - rm.record_address(0)
    assert doc["ring"]["words"]["DELAY0"] == 4 * cpu.layout.DELAY0


def test_markdown_has_every_register():
    rm = RegisterMap()
    text = export(rm, "md")
    for reg in rm.registers:
        assert f"| {reg.address:#06x} | {reg.name} |" in text


def test_build_regmap_command(tmp_path):
    out = tmp_path / "regs.json"
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "regmap", "--format", "json",
                          "-o", str(out), "--channels", "4"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert json.loads(out.read_text())["params"]["channels"] == 4
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "regmap", "--format", "c"],
                         capture_output=True, text=True)
    assert run.returncode == 0 and "#define DTOA_SEQ_ADDR 0x002Cu" in run.stdout
    run = subprocess.run([sys.executable, str(ROOT / "build.py"), "regmap", "--ring-depth", "12"],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "ring depth must be a power of two from 2 to 256, not 12" in run.stderr


def test_committed_register_map_document_is_current():
    """docs/regmap.md is `build.py regmap --format md` for the default peripheral."""
    assert (ROOT / "docs" / "regmap.md").read_text() == export(RegisterMap(), "md")


def test_field_values_come_from_the_map():
    rm = RegisterMap()
    ctrl = rm.encode("CTRL", ENABLE=1, MODE=1)
    assert ctrl == rm["CTRL"].field("ENABLE").mask | rm["CTRL"].field("MODE").mask == 0b011
    assert rm.encode("CTRL", ctrl, MODE=0, IRQ_ENABLE=1) == 0b101   # other fields kept
    assert rm.decode("STATUS", "IRQ_PENDING", rm.encode("STATUS", IRQ_PENDING=1)) == 1
    with pytest.raises(ValueError, match="CTRL.MODE is 1 bits wide: 2 does not fit"):
        rm.encode("CTRL", MODE=2)
    with pytest.raises(KeyError, match="no field 'SPEED'"):
        rm.encode("CTRL", SPEED=1)


@pytest.mark.parametrize("offset, width", [(30, 8), (-1, 4), (0, 0), (0, 33)])
def test_a_field_outside_the_register_is_refused(offset, width):
    from soc.regmap import Access, Field
    with pytest.raises(ValueError, match="does not fit a 32-bit register"):
        Field("X", offset, width, Access.RW)
