"""The fast backend: the generated Verilog of the peripheral compiled by Verilator into a
shared library with a small C harness (``harness.cpp`` beside this file), driven by ctypes.

Why not cocotb: here the soft-CPU model's Python code stays in control of one process and
calls into the model (one call per bus access, one per stretch of idle time), while the
clock loop and the comparator events run in C++; there is no simulator subprocess and no
Python wake-up per clock cycle.
"""

import ctypes
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from soc.wishbone import Transport, cycles_until
from toolchain import VERILATOR_GENERATED_STYLE, ToolNotFound, run_tool, verilator_env


__all__ = ["build_library", "compile_model", "VerilatedModel", "VerilatedPeripheral", "VerilatorBus"]

HARNESS = Path(__file__).resolve().parent / "harness.cpp"
#: The comparator events, shared by both harnesses.
EVENTS = Path(__file__).resolve().parent / "events.h"
CACHE = Path(__file__).resolve().parents[2] / "build" / "verilator"
#: The C++ compiler's options for the Verilated model and the harness. -fno-semantic-interposition
#: lets GCC inline and call directly, within the model's one translation unit, the functions
#: that a shared library's -fPIC would otherwise call through the PLT (Verilator's eval()
#: phases): the bare clock loop 1.1 × as fast. Part of every cache key (:data:`BUILD`).
CXXFLAGS = ("-fPIC", "-O2", "-fno-semantic-interposition")
#: What the build adds to a model's sources, in its cache key: the options above and
#: Verilator's (a change of either makes new libraries, not a reuse of stale ones).
#: --output-split-cfuncs 500 cuts the model's one clock-edge function (some 3700 lines of C++
#: for 3 channels) into functions of some 500 of Verilator's operations each, still in one
#: file, that GCC compiles with its locals in registers (the instructions that touch the
#: stack, 1321 of 4806 in that function, become 18 of 4706): the bare clock loop 1.2 × as
#: fast (median of 7, alternating).
BUILD = (CXXFLAGS, ("-O3", "--output-split-cfuncs", "500"))


def _design_key(regmap, timestamp_init, fast_forward, trace=False, reset=False, structure="checkers"):
    """The cache key of a compiled model, without generating its Verilog: the
    configuration, the sources it is generated from (every module of ``hdl/`` and ``soc/``,
    the harness and its events header) and the versions of Amaranth and Verilator."""
    from importlib.metadata import version
    from boards.cache import source_digest
    # (The default structure adds nothing to the key.)
    extra = () if structure == "checkers" else (structure,)
    return hashlib.sha256(repr((regmap, timestamp_init, bool(fast_forward), bool(trace), bool(reset), *extra, BUILD,
                                version("amaranth"),
                                version("verilator"), source_digest("hdl", "soc", files=[HARNESS, EVENTS]))).encode()
                          ).hexdigest()[:16]


def build_library(regmap, *, timestamp_init=0, fast_forward=False, trace=False, reset=False, cache=CACHE,
                  structure="checkers"):
    """Compile the peripheral for ``regmap`` (with the fast-forward ports if
    ``fast_forward``; able to write a VCD of every signal if ``trace``; with its reset port,
    held low, as ``build.py verilog`` writes it, if ``reset``, else without, see
    :func:`_without_reset`; cached, see :func:`_design_key`; ``structure``: the receive
    path's, :class:`hdl.receive_path.ReceivePath`); return the path of the shared library."""
    out = Path(cache) / _design_key(regmap, timestamp_init, fast_forward, trace, reset, structure)
    lib = out / "libperipheral.so"
    if lib.exists():
        return lib
    from amaranth.back import verilog
    from soc.peripheral import Peripheral

    peripheral = Peripheral(regmap, timestamp_init=timestamp_init, fast_forward=fast_forward, structure=structure)
    text = verilog.convert(peripheral, name="peripheral", emit_src=False) if reset else _without_reset(peripheral)
    return compile_model(text, "peripheral", HARNESS, lib, trace=trace,
                         defines=[*(["FAST_FORWARD"] if fast_forward else []), *(["RESET"] if reset else [])])


def _without_reset(peripheral):
    """The Verilog of ``peripheral`` in a ``sync`` domain without a reset (same module,
    hierarchy and port names, but no ``rst`` port).

    The harness never resets the model: its registers start from their initial values, as
    in the Amaranth backend and after an FPGA's configuration. A reset port would make every
    register's next-state logic depend on a top-level input, which Verilator re-evaluates
    in every ``eval()``, the clock's falling edge included: the bare clock loop ran
    0.94 × 10⁶ cycles/s with it and 1.66 × 10⁶ without (a C++ loop on the model, this
    machine, 2026-12-17). The gateware keeps its reset (``tests/test_capture.py`` resets it
    mid-measure); only this simulation model goes without."""
    from amaranth import ClockDomain
    from amaranth.back import verilog
    from amaranth.hdl import Fragment

    fragment = Fragment.get(peripheral, None)
    sync = ClockDomain("sync", reset_less=True)
    fragment.add_domains(sync)
    ports = [sync.clk, *(value for _, _, value in peripheral.signature.flatten(peripheral))]
    return verilog.convert(fragment, name="peripheral", ports=ports, emit_src=False)


def compile_model(text, top, harness, lib, *, sources=(), verilator_flags=(), make_flags=(), defines=(),
                  trace=False):
    """Verilate the Verilog ``text`` (module ``top``, with the Verilog files ``sources``
    it instantiates) and link it with the C++ ``harness`` into the shared library ``lib``
    (``-D`` each of ``defines``; ``TRACE`` and ``--trace`` with ``trace``). It is built in a
    private directory beside ``lib`` and moved into place at the end, so that two
    processes (pytest-xdist workers) building the same library do not collide; a failed
    build's directory is removed (it can hold over 100 MB of objects)."""
    exe, env = verilator_env()
    lib = Path(lib)
    lib.parent.mkdir(parents=True, exist_ok=True)
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        raise ToolNotFound("a C++ compiler (g++) is needed for the Verilator backend")
    work = Path(tempfile.mkdtemp(prefix="build-", dir=lib.parent))
    (work / f"{top}.v").write_text(text)
    obj = work / "obj"

    def run(cmd):
        result = run_tool(cmd, env=env)
        if result.returncode:
            raise RuntimeError(f"{' '.join(map(str, cmd[:2]))} failed:\n{result.stdout[-2000:]}{result.stderr[-2000:]}")

    try:
        run([exe, "--cc", str(work / f"{top}.v"), *map(str, sources), "--top-module", top, *BUILD[1], "--Mdir", str(obj),
             "-Wno-fatal", *VERILATOR_GENERATED_STYLE, *verilator_flags, *(["--trace"] if trace else []),
             "-CFLAGS", " ".join(CXXFLAGS)])
        # A large model is split into many files compiled against a precompiled header, which
        # the Verilator wheel's verilated.mk names with an empty CFG_CXXFLAGS_PCH_I (the header
        # then goes to the compiler as a linker input, and every split model fails): GCC's
        # option is -include.
        run(["make", "-s", "-C", str(obj), "-f", f"V{top}.mk", "-j2", "CFG_CXXFLAGS_PCH_I=-include", *make_flags])
        root = Path(env["VERILATOR_ROOT"])
        run([cxx, "-shared", *CXXFLAGS, "-std=c++20", *[f"-D{d}" for d in defines], *(["-DTRACE"] if trace else []),
             "-I", str(obj), "-I", str(root / "include"),
             "-I", str(root / "include" / "vltstd"), str(harness), str(obj / f"V{top}__ALL.a"),
             str(obj / "libverilated.a"), "-pthread", "-o", str(work / lib.name)])
        os.replace(work / lib.name, lib)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return lib


class VerilatedModel:
    """A compiled model loaded with ctypes: what every harness has (``sim_new`` with the
    arguments ``new_args`` of ctypes types, ``sim_free``, ``sim_load`` of the comparator
    events, ``sim_cycle``); a subclass declares the rest of its harness's functions."""

    def __init__(self, library, new_args, *args):
        self.lib = L = ctypes.CDLL(str(library))
        L.sim_new.restype = ctypes.c_void_p
        L.sim_new.argtypes = list(new_args)
        L.sim_free.argtypes = [ctypes.c_void_p]
        L.sim_load.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint64),
                               ctypes.POINTER(ctypes.c_uint32), ctypes.c_uint64]
        L.sim_cycle.restype = ctypes.c_uint64
        L.sim_cycle.argtypes = [ctypes.c_void_p]
        self.handle = L.sim_new(*args)

    def load(self, cycles, levels):
        """The comparator events: from cycle ``cycles[i]`` the inputs are ``levels[i]``
        (receiver bits, the trigger above them)."""
        self._cycles = np.ascontiguousarray(cycles, dtype=np.uint64)
        self._levels = np.ascontiguousarray(levels, dtype=np.uint32)
        self.lib.sim_load(self.handle, self._cycles.ctypes.data_as(ctypes.POINTER(ctypes.c_uint64)),
                          self._levels.ctypes.data_as(ctypes.POINTER(ctypes.c_uint32)), len(self._cycles))

    @property
    def cycle(self):
        return self.lib.sim_cycle(self.handle)

    def close(self):
        if getattr(self, "handle", None):
            self.lib.sim_free(self.handle)
            self.handle = None

    def __del__(self):
        self.close()


class VerilatedPeripheral(VerilatedModel):
    """One instance of the compiled peripheral."""

    def __init__(self, library, channels):
        super().__init__(library, [ctypes.c_uint], channels)
        L = self.lib
        L.sim_skipped.restype = ctypes.c_uint64
        L.sim_skipped.argtypes = [ctypes.c_void_p]
        L.sim_trace.restype = ctypes.c_int
        L.sim_trace.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint64]
        L.sim_irq.argtypes = [ctypes.c_void_p]
        L.sim_run.argtypes = [ctypes.c_void_p, ctypes.c_uint64, ctypes.c_int]
        L.sim_bus.restype = ctypes.c_uint32
        L.sim_bus.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_int, ctypes.c_uint32,
                              ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_uint64)]
        self.channels = channels

    def trace(self, path, clk_freq):
        """Write a VCD of every signal to ``path`` from now on (a library built with
        ``trace=True``), closed with the model."""
        if not self.lib.sim_trace(self.handle, str(path).encode(), round(0.5e12 / clk_freq)):
            raise ValueError("this model was built without tracing (build_library(..., trace=True))")

    @property
    def skipped(self):
        """Cycles the fast-forward left out (0 for a library built without it)."""
        return self.lib.sim_skipped(self.handle)

    def run(self, limit, stop_on_irq=False):
        return bool(self.lib.sim_run(self.handle, int(limit), int(stop_on_irq)))

    def bus(self, adr, we, value):
        err, cycles = ctypes.c_int(), ctypes.c_uint64()
        data = self.lib.sim_bus(self.handle, adr, int(we), value & 0xFFFF_FFFF, ctypes.byref(err), ctypes.byref(cycles))
        return data, bool(err.value), cycles.value


class VerilatorBus(Transport):
    """The transport over the Verilated peripheral, with the same bus timing as
    :class:`soc.cpu.WishboneMaster` (the harness makes the access the same way). Its awaits
    never suspend: the model runs inside each call.

    Parameters
    ----------
    log : list or None
        If given, every access is appended to it as ``(cycle, word address, write, value,
        data, err)``, the cycle being the one the access started in.

    Attributes
    ----------
    cycles : int
        Clock cycles spent in bus accesses.
    """

    has_irq = True

    def __init__(self, model, clk_freq, *, log=None):
        super().__init__()
        self.model, self.clk_freq, self.log = model, clk_freq, log
        self.cycles = 0

    def now(self):
        return self.model.cycle / self.clk_freq

    async def _transfer(self, word_address, write, value):
        start = self.model.cycle
        data, err, cycles = self.model.bus(word_address, write, value)
        self.cycles += cycles
        if self.log is not None:
            self.log.append((start, word_address, bool(write), value, data, err))
        return data, err

    async def idle(self, seconds):
        self.model.run(self.model.cycle + max(0, cycles_until(seconds, self.clk_freq)))

    async def wait_irq(self, until_s=None):
        limit = (1 << 63) if until_s is None else cycles_until(until_s, self.clk_freq)
        return self.model.run(limit, stop_on_irq=True)
