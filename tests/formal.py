"""Running a SymbiYosys check of an Amaranth spec, and reading which assertion failed."""

import ast
import re
import textwrap
from pathlib import Path

from amaranth import Signal
from amaranth.back import rtlil
from amaranth.hdl import Assume
from amaranth.hdl._ast import AnySeq
from amaranth.lib.wiring import Out

from toolchain import run_sby


def free_register_file_inputs(m, dut, bus):
    """Drive every input of a register file freely: the master's side of ``bus`` (its own
    bus, or the outer side of a bridge to it), the capture status and the measures, these
    as a producer may (:class:`hdl.capture.MeasureSignature`): the fields change only while
    the ring is ready, and ``done`` comes only then; the edge store's read data is free
    in every cycle (it follows the ring's read address)."""
    for port in (bus.adr, bus.dat_w, bus.sel, bus.cyc, bus.stb, bus.we, dut.timestamp, dut.open, dut.guarding):
        m.d.comb += port.eq(AnySeq(len(port)))
    measure = dut.measure
    for path, member, value in measure.signature.flatten(measure):
        if member.flow == Out:      # driven by the register file: ready, edge_addr
            continue
        m.d.comb += value.eq(AnySeq(len(value)))
        if path not in (("done",), ("edge_data",)):
            previous = Signal.like(value, name=f"{value.name}_prev")
            m.d.sync += previous.eq(value)
            m.d.comb += Assume(measure.ready | (value == previous))
    m.d.comb += Assume(~measure.done | measure.ready)


def run_check(spec, directory, *, mode, depth, name="check"):
    """Check ``spec`` (every input free, no ports) with SymbiYosys in ``mode`` ("bmc" or
    "prove": k-induction with k = ``depth``); return the completed process. ROMs (the
    register file's decode) become logic of their constants: as memories, their contents
    would be free state in an induction step."""
    directory = Path(directory)
    (directory / f"{name}.il").write_text(rtlil.convert(spec, ports=[]))
    (directory / f"{name}.sby").write_text(textwrap.dedent(f"""\
        [options]
        mode {mode}
        depth {depth}

        [engines]
        smtbmc yices

        [script]
        read_rtlil {name}.il
        prep -top top
        memory_map -rom-only

        [files]
        {name}.il
        """))
    return run_sby(directory / f"{name}.sby", timeout=1200)


def proved(result):
    """Whether the check passed (for ``prove``: by k-induction, unbounded)."""
    return result.returncode == 0 and "DONE (PASS" in result.stdout


def failed_asserts(result):
    """``(file name, line)`` of every assertion a real counterexample (the base case, not an
    induction step, whose trace starts from a state that may be unreachable) violates:
    SymbiYosys's summary gives those with the step of the violation."""
    found = re.findall(r"failed assertion \S+ at (\S+):(\d+) step \d+", result.stdout)
    return {(Path(path).name, int(line)) for path, line in found}


def line_of(path, text):
    """The line of ``path`` where the one ``Assert(...)`` (or ``check(...)``, a spec's
    wrapper that asserts at its caller's line) call whose source holds ``text`` (its
    message, or its arguments) begins: where SymbiYosys says it failed."""
    source = Path(path).read_text()
    lines = [node.lineno for node in ast.walk(ast.parse(source))
             if isinstance(node, ast.Call) and getattr(node.func, "id", None) in ("Assert", "check")
             and text in ast.get_source_segment(source, node)]
    assert len(lines) == 1, (path, text, lines)
    return Path(path).name, lines[0]
