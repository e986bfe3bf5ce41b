"""Play a waveform through the simulated peripheral and read every record with the soft-CPU
model, on either backend (Amaranth's simulator or Verilator); both give the same records."""

import math
import time

import numpy as np

from hdl.params import ReceiveParams
from hdl.settings import Settings
from soc.cpu import SoftCPU
from soc.regmap import RegisterMap


__all__ = ["CaptureSettings", "capture", "quantize_edges", "playback_origin", "settle_cycles", "AUTO_CYCLES"]

#: Above this many cycles the automatic choice is Verilator (Amaranth runs ~10^4–10^5 cycles/s).
AUTO_CYCLES = 200_000


class CaptureSettings(Settings):
    """:class:`hdl.settings.Settings` for a capture run, which also needs to know how long to
    simulate after the last edge. None keeps the peripheral's reset default."""

    def drain_cycles(self, params):
        """Cycles to keep simulating after the last edge so the last measure is published."""
        window = params.cycles(self.window_s, "window") if self.window_s is not None else params.default_window_cyc
        guard = params.cycles(self.guard_s, "guard time") if self.guard_s is not None else params.default_guard_cyc
        return window + guard + 4 * params.carrier_cyc + 1000


def quantize_edges(waveform, channels, clk_freq, origin=None):
    """Events ``(cycle, level bitmask)``: an edge at time t is sampled by the first rising
    clock edge at or after t (rising edges at (k + 0.5) / f, as Amaranth places them), the
    clock starting at ``origin`` (default: the recording's start, ``waveform.start_s``, 0
    or the first of its pre-trigger edges); bit k is rx k, bit ``channels`` the trigger.
    Both backends play these same events."""
    origin = waveform.start_s if origin is None else origin
    names = [f"rx{k}" for k in range(channels)] + ["trig"]
    level = 0
    cycles, levels = [], []
    for t, name, value in waveform.edges():
        if name not in names:
            continue
        bit = names.index(name)
        level = (level | (1 << bit)) if value else (level & ~(1 << bit))
        k = max(0, math.ceil((t - origin) * clk_freq - 0.5))
        if cycles and cycles[-1] == k:
            levels[-1] = level
        else:
            cycles.append(k)
            levels.append(level)
    return np.array(cycles, dtype=np.uint64), np.array(levels, dtype=np.uint32)


def settle_cycles(params, settings):
    """How many cycles before a recording's first edge the simulation starts: the
    firmware's boot and configuration (:func:`_firmware`: 6 reads, a write per setting and
    one of CTRL; 4 bus cycles each, bounded here by 8; a setting takes effect 2 cycles
    after its write), then twice the quiet each US checker must see from reset before it
    arms (``period_max``). A burst that starts sooner after cycle 0 loses its channel."""
    writes = settings.cycles(params)
    period_max = max(writes.get("period_max", 0), params.default_period_max_cyc)
    return 8 * (6 + len(writes) + 1) + 2 + 2 * period_max


def playback_origin(waveform, params, settings):
    """The recording's time at the simulation's cycle 0: 0, or (if its first receiver or
    trigger edge comes sooner than :func:`settle_cycles` after 0: a pre-trigger capture,
    one triggered on its own first edge, a burst a few µs into the file) a whole number of
    clock periods before 0 and at least :func:`settle_cycles` before that edge, so that every
    channel is quiet and the peripheral configured when the first burst comes. (Whole
    periods: the clock keeps its phase to the file's 0, so an edge is sampled in the same
    cycle of its file time however early the file starts.)"""
    names = [f"rx{k}" for k in range(params.channels)] + ["trig"]
    first = min((float(t[0]) for name, t in waveform.signals.items() if name in names and len(t)), default=0.0)
    # (1e-9 of a cycle: a first edge on a clock period of the file is not moved a period.)
    cycle = math.floor(first * params.clk_freq + 1e-9) - settle_cycles(params, settings)
    return min(0.0, cycle / params.clk_freq)


async def _firmware(bus, regmap, writes, ctrl, end_s):
    cpu = SoftCPU(bus, regmap)
    await cpu.boot()
    await cpu.configure(**writes, ctrl=ctrl)
    records = []
    await cpu.run(records.append, until_s=end_s, use_irq=True)
    overflows = await cpu.read_reg("OVERFLOWS")
    return records, {"bus_cycles": round(bus.busy_s * regmap.params.clk_freq), "records": cpu.records_read,
                     "overflows": overflows}


def _drive(coroutine):
    """Run a coroutine whose awaits all complete at once (the Verilator transport)."""
    try:
        coroutine.send(None)
    except StopIteration as done:
        return done.value
    raise RuntimeError("the firmware awaited something the Verilator backend cannot provide")


def _run_amaranth(regmap, waveform, origin, writes, ctrl, end_s, vcd, timestamp_init, structure="checkers"):
    from amaranth.sim import Simulator
    from soc.cpu import WishboneMaster
    from soc.peripheral import Peripheral

    p = regmap.params
    dut = Peripheral(regmap, timestamp_init=timestamp_init, structure=structure)
    cycles, levels = quantize_edges(waveform, p.channels, p.clk_freq, origin)
    result = {}

    async def stimulus(ctx):
        now = 0.0
        for k, level in zip(cycles.tolist(), levels.tolist()):
            at = (k + 0.25) / p.clk_freq       # between the rising edges k - 1 and k
            if at > now:
                await ctx.delay(at - now)
                now = at
            ctx.set(dut.rx, level & ((1 << p.channels) - 1))
            ctx.set(dut.trigger, level >> p.channels & 1)

    async def firmware(ctx):
        master = WishboneMaster(ctx, dut.bus, dut.irq, clk_freq=p.clk_freq)
        result["out"] = await _firmware(master, regmap, writes, ctrl, end_s)

    sim = Simulator(dut)
    sim.add_clock(1 / p.clk_freq)
    sim.add_testbench(stimulus, background=True)
    sim.add_testbench(firmware)
    if vcd:
        rp = dut.receive
        traces = {f"rx{k}": [dut.rx[k], rp.rx_sync[k]] for k in range(p.channels)}
        traces["capture"] = [rp.open, rp.guarding, rp.measure.done, rp.measure.valid, rp.timestamp]
        traces["bus"] = [dut.bus.cyc, dut.bus.stb, dut.bus.we, dut.bus.adr, dut.bus.ack, dut.bus.err, dut.irq]
        with sim.write_vcd(str(vcd), _gtkw_path(vcd), traces=traces):
            sim.run()
    else:
        sim.run()
    return result["out"]


def _run_verilator(regmap, waveform, origin, writes, ctrl, end_s, library, bus_log, vcd):
    from .verilator import VerilatedPeripheral, VerilatorBus

    p = regmap.params
    model = VerilatedPeripheral(library, p.channels)
    try:
        model.load(*quantize_edges(waveform, p.channels, p.clk_freq, origin))
        if vcd is not None:
            model.trace(vcd, p.clk_freq)
        records, info = _drive(_firmware(VerilatorBus(model, p.clk_freq, log=bus_log), regmap, writes, ctrl, end_s))
        info["skipped_cycles"] = model.skipped
        return records, info
    finally:
        model.close()


def capture(waveform, *, params=ReceiveParams(), settings=CaptureSettings(), backend="auto",
            ring_depth=16, vcd=None, timestamp_init=0, fast_forward=True, bus_log=None, structure="checkers"):
    """Play ``waveform`` into the peripheral and return what the firmware read.

    Parameters
    ----------
    waveform : Waveform
        ``rx0 … rxN-1`` (N must equal ``params.channels``) and optionally ``trig``.
    backend : ``"amaranth"``, ``"verilator"`` or ``"auto"`` (Verilator above
        :data:`AUTO_CYCLES` cycles)
    vcd : path or None
        Write a trace of every signal with a GTKWave save file beside it (either backend,
        every cycle; the automatic choice as without a trace: Amaranth, which names the
        signals as in the design, for a short recording; Verilator, which names them as in
        the generated Verilog and runs far faster, for a long one).
    fast_forward : bool
        Verilator backend: jump over the cycles in which only counters change (see
        :class:`soc.peripheral.Peripheral`; the same records and register reads). False,
        or a trace, simulates every cycle. The Amaranth backend always does.
    bus_log : list or None
        Verilator backend: append ``(cycle, word address, write, value, data, err)`` for
        every bus access, as the firmware made it.
    structure : str
        The receive path's (:class:`hdl.receive_path.ReceivePath`). ``"engine"`` has no
        fast-forward: it simulates every cycle.

    Returns
    -------
    records : list of soc.cpu.Record
    info : dict: ``backend``, ``cycles`` simulated (``skipped_cycles`` of them left out by
        the fast-forward), ``seconds`` of wall time simulating,
        ``build_seconds`` compiling (Verilator, 0 when cached), bus cycles, records read,
        the OVERFLOWS count, and ``start_s``: the recording's time at cycle 0
        (:func:`playback_origin`: negative for a pre-trigger capture or one whose first
        edge comes within :func:`settle_cycles` of 0; add it to a record's ``t_first_s`` for the
        file's time).
    """
    if waveform.channels != params.channels:
        raise ValueError(f"the waveform has {waveform.channels} receiver channels (rx0 … rx{waveform.channels - 1}), "
                         f"the peripheral {params.channels}")
    if settings.mode == "toa" and "trig" not in waveform.signals:
        raise ValueError(f"TOA mode needs the trigger signal trig (the RF trigger opens each measure); "
                         f"the waveform has {', '.join(waveform.signals)}")
    regmap = RegisterMap(params, ring_depth=ring_depth)
    writes = settings.cycles(params)
    ctrl = regmap.encode("CTRL", ENABLE=1, MODE=settings.mode == "toa")
    origin = playback_origin(waveform, params, settings)
    end_cycle = math.ceil((waveform.duration_s - origin) * params.clk_freq) + settings.drain_cycles(params)
    end_s = end_cycle / params.clk_freq
    if backend == "auto":
        backend = "verilator" if end_cycle > AUTO_CYCLES else "amaranth"
    if backend not in ("amaranth", "verilator"):
        raise ValueError(f"backend must be 'amaranth', 'verilator' or 'auto', not {backend!r}")
    if bus_log is not None and backend != "verilator":
        raise ValueError("a bus log is kept by the Verilator backend only (backend='verilator')")
    build_seconds = 0.0
    if backend == "verilator":
        from .verilator import build_library
        start = time.perf_counter()
        library = build_library(regmap, timestamp_init=timestamp_init,              # cached
                                fast_forward=fast_forward and vcd is None and structure == "checkers",
                                trace=vcd is not None, structure=structure)
        build_seconds = time.perf_counter() - start
    start = time.perf_counter()
    if backend == "amaranth":
        records, info = _run_amaranth(regmap, waveform, origin, writes, ctrl, end_s, vcd, timestamp_init,
                                      structure)
        info["skipped_cycles"] = 0
    else:
        records, info = _run_verilator(regmap, waveform, origin, writes, ctrl, end_s, library, bus_log, vcd)
        if vcd is not None:
            _verilator_gtkw(vcd, params.channels, regmap.addr_width)
    info.update(backend=backend, cycles=end_cycle, seconds=time.perf_counter() - start,
                build_seconds=build_seconds, start_s=origin)
    return records, info


def _gtkw_path(vcd):
    return str(vcd)[:-4] + ".gtkw" if str(vcd).endswith(".vcd") else str(vcd) + ".gtkw"


def _verilator_gtkw(vcd, channels, addr_width):
    """A GTKWave save file beside a Verilator trace, with the signals the Amaranth trace
    shows (Verilator names them by the generated Verilog's hierarchy)."""
    from vcd.gtkw import GTKWSave

    top, rp = "TOP.peripheral", "TOP.peripheral.receive"
    vector = f"[{channels - 1}:0]"
    with open(_gtkw_path(vcd), "w") as f:
        save = GTKWSave(f)
        save.dumpfile(str(vcd))
        with save.group("rx"):
            save.trace(f"{top}.rx{vector}")
            save.trace(f"{rp}.rx_sync{vector}")
        with save.group("capture"):
            for name in ("open", "guarding", "measure__done"):
                save.trace(f"{rp}.{name}")
            save.trace(f"{rp}.measure__valid{vector}")
            save.trace(f"{rp}.timestamp[31:0]", datafmt="dec")
        with save.group("bus"):
            for name in ("bus__cyc", "bus__stb", "bus__we"):
                save.trace(f"{top}.{name}")
            save.trace(f"{top}.bus__adr[{addr_width - 1}:0]")
            for name in ("bus__ack", "bus__err", "irq"):
                save.trace(f"{top}.{name}")
