"""The SoC (:class:`soc.soc.Soc`: a RISC-V core running the C firmware beside the
peripheral) compiled by Verilator with ``soc_harness.cpp``, driven by ctypes: comparator
events in, the firmware's UART lines out."""

import ctypes
import hashlib
import re
from pathlib import Path

from . import BUILD, CACHE, EVENTS, VerilatedModel, compile_model


__all__ = ["build_soc_library", "VerilatedSoc", "run_soc", "parse_output"]

HARNESS = Path(__file__).resolve().parent / "soc_harness.cpp"


def build_soc_library(regmap, image, *, cpu="serv", baud=115200, ram_bytes=16384, cache=CACHE):
    """Compile the SoC with the RAM image ``image`` (32-bit words) for ``cpu``; cached by
    the configuration, the image, the sources and the tool versions. Returns the path of
    the shared library."""
    from importlib.metadata import version
    from boards.cache import source_digest
    from soc.soc import Soc, cpu_sources

    sources = cpu_sources(cpu)
    key = hashlib.sha256(repr((regmap, list(image), cpu, baud, ram_bytes, BUILD, version("amaranth"), version("verilator"),
                               source_digest("hdl", "soc", files=[HARNESS, EVENTS, *sources]))).encode()).hexdigest()[:16]
    out = Path(cache) / f"soc-{key}"
    lib = out / "libsoc.so"
    if lib.exists():
        return lib
    from amaranth.back import verilog

    text = verilog.convert(Soc(regmap, image, cpu=cpu, ram_bytes=ram_bytes, baud=baud), name="soc", emit_src=False)
    # The cores' own Verilog draws lint warnings of its style (unused bits, widths).
    return compile_model(text, "soc", HARNESS, lib, sources=sources, verilator_flags=["-Wno-lint", "-Wno-style"])


class VerilatedSoc(VerilatedModel):
    """One instance of the compiled SoC, out of reset.

    Parameters
    ----------
    library : path
        From :func:`build_soc_library`.
    channels : int
    divisor : int
        The UART's cycles per bit (the SoC's ``divisor``).
    """

    def __init__(self, library, channels, divisor):
        super().__init__(library, [ctypes.c_uint, ctypes.c_uint32], channels, divisor)
        L = self.lib
        L.sim_framing_errors.restype = ctypes.c_uint64
        L.sim_framing_errors.argtypes = [ctypes.c_void_p]
        L.sim_leds.argtypes = [ctypes.c_void_p]
        L.sim_run.restype = ctypes.c_uint64
        L.sim_run.argtypes = [ctypes.c_void_p, ctypes.c_uint64, ctypes.c_int]
        L.sim_uart.restype = ctypes.c_uint64
        L.sim_uart.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_uint64]
        self.text = ""

    @property
    def leds(self):
        return self.lib.sim_leds(self.handle)

    @property
    def framing_errors(self):
        return self.lib.sim_framing_errors(self.handle)

    def run(self, limit, *, until_line=False):
        """Simulate up to cycle ``limit`` (or to the end of the next UART line); return the
        UART text received so far (also kept in :attr:`text`)."""
        self.lib.sim_run(self.handle, int(limit), int(until_line))
        buf = ctypes.create_string_buffer(4096)
        while n := self.lib.sim_uart(self.handle, buf, len(buf)):
            self.text += buf.raw[:n].decode("latin-1")
        return self.text


def run_soc(library, waveform, channels, clk_freq, divisor, end_s, *, fixes=0, grace_s=1.0, info=None):
    """Play ``waveform`` into the SoC until ``end_s`` (seconds of its clock from cycle 0),
    then on, line by line, until the firmware has printed ``fixes`` FIX or NOFIX lines
    (what the records allow) or ``grace_s`` more have passed; return the UART text (and
    put the cycles simulated in ``info["cycles"]`` if ``info`` is a dict)."""
    from sim.capture import quantize_edges

    model = VerilatedSoc(library, channels, divisor)
    try:
        model.load(*quantize_edges(waveform, channels, clk_freq))
        end = round(end_s * clk_freq)
        text = model.run(end)
        limit = end + round(grace_s * clk_freq)
        while len(re.findall(r"^(?:NO)?FIX .*\n", text, re.M)) < fixes and model.cycle < limit:
            text = model.run(limit, until_line=True)
        if info is not None:
            info["cycles"] = model.cycle
        return text
    finally:
        model.close()


def parse_output(text):
    """The firmware's lines (``firmware/main.c``) as a dict: ``fixes``, ``{measure: (x_um,
    y_um, heading_cdeg, read_cyc, fix_cyc)}`` for ``FIX`` lines and None for ``NOFIX``;
    ``records``, the sequence numbers of the ``REC`` lines; ``lost``, the last ``LOST``
    line's ``(lost, torn, overflows)`` (zeros if none). ``ValueError`` for a ``HALT`` or a
    line it does not know (a partial last line is left out)."""
    out = {"fixes": {}, "records": [], "lost": (0, 0, 0)}
    lines = text.split("\n")[:-1]
    for line in lines:
        word, *values = line.split()
        if word == "FIX" and len(values) == 6:
            out["fixes"][int(values[0])] = tuple(int(v) for v in values[1:])
        elif word == "NOFIX" and len(values) == 1:
            out["fixes"][int(values[0])] = None
        elif word == "REC" and len(values) == 1:
            out["records"].append(int(values[0]))
        elif word == "LOST" and len(values) == 3:
            out["lost"] = tuple(int(v) for v in values)
        elif word not in ("BOOT", "READY"):
            raise ValueError(f"the firmware printed {line!r}")
    return out
