"""Test harness: run the receive path on comparator edges and collect the measures it presents."""

from amaranth.sim import Simulator

from hdl.params import ReceiveParams
from hdl.receive_path import ReceivePath
from hdl.settings import setting
from sim.playback import Burst, burst_edges, merge_edges, play_edges


# A 1 MHz clock keeps simulations short: the 40 kHz carrier period is 25 cycles.
TEST_CLK = 1e6
TEST_PARAMS = ReceiveParams(clk_freq=TEST_CLK, channels=3, max_window_s=0.01)
#: Settings for TEST_PARAMS: period window 21..29 cycles, 2-cycle minimum high time, a 400 µs
#: window and a 1.5 ms guard time.
TEST_SETTINGS = dict(period_min=21, period_max=29, min_high=2, pulses_required=3,
                     window=400, guard=1500)
#: Edge times are placed this fraction of a cycle after the falling clock edge, so that no
#: input changes at a rising edge (Amaranth's clock rises at (n + 0.5) periods).
PHASE = 0.1


def cyc(cycles, clk=TEST_CLK):
    """Seconds of ``cycles`` cycles, placed off the clock edges."""
    return (cycles + PHASE) / clk


def burst(start_cyc, pulses=8, period_cyc=25, high_cyc=8, clk=TEST_CLK):
    """A Burst whose times are given in cycles of the test clock."""
    return Burst(cyc(start_cyc, clk), pulses, period_cyc / clk, high_cyc / clk)


def run_until_done(sim, until_s, clk_freq):
    """Advance ``sim`` until its testbenches other than the background ones are done, or
    ``until_s`` at most (each clock cycle is at least two of the simulator's time steps)."""
    for _ in range(int(2 * until_s * clk_freq)):
        if not sim.advance():
            return


def read_measure(ctx, measure, channels):
    return {
        "valid":      ctx.get(measure.valid),
        "first":      ctx.get(measure.first),
        "t_first":    ctx.get(measure.t_first),
        "delay":      [ctx.get(measure.delay[k]) for k in range(channels)],
        "pulses":     [ctx.get(measure.pulses[k]) for k in range(channels)],
        "timeout":    ctx.get(measure.timeout),
        "rejected":   ctx.get(measure.rejected),
        "incomplete": ctx.get(measure.incomplete),
        "saturated":  ctx.get(measure.saturated),
        "mode":       ctx.get(measure.mode),
    }


def run(bursts=None, *, edges=(), params=TEST_PARAMS, settings=None, duration_s=None,
        trigger_s=(), timestamp_init=0, actions=(), vcd=None, structure="checkers"):
    """Simulate the receive path; return the list of measures (dicts) in order.

    Parameters
    ----------
    bursts : dict of channel to list of Burst
    edges : list of (time_s, channel, value)
        Extra edges (glitches), merged with those of ``bursts``.
    settings : dict
        Setting inputs of the receive path (default ``TEST_SETTINGS``).
    duration_s : float
        Simulated time; default: 3 ms after the last edge.
    trigger_s : iterable of float
        Times of rising edges of the trigger (a 2 µs pulse each).
    actions : iterable of (time_s, name, value)
        Other inputs set at given times (``clear``, ``enable``, ``mode``...).
    structure : str
        The receive path's (:data:`hdl.receive_path.STRUCTURES`).
    """
    dut = ReceivePath(params, timestamp_init=timestamp_init, structure=structure)
    settings = dict(TEST_SETTINGS if settings is None else settings)
    all_edges = merge_edges(burst_edges(bursts or {}), list(edges),
                            [(t, "trig", v) for t0 in trigger_s for t, v in ((t0, 1), (t0 + 2e-6, 0))],
                            [(t, name, v) for t, name, v in actions])
    if duration_s is None:
        duration_s = (all_edges[-1][0] if all_edges else 0) + 3e-3
    pins = {k: dut.rx[k] for k in range(params.channels)}
    pins["trig"] = dut.trigger
    for _, name, _ in actions:
        pins[name] = setting(dut.settings, name)
    measures = []

    async def stimulus(ctx):
        for name, value in settings.items():
            ctx.set(setting(dut.settings, name), value)
        await play_edges(ctx, pins, all_edges)

    async def collector(ctx):
        while True:
            await ctx.posedge(dut.measure.done)
            record = read_measure(ctx, dut.measure, params.channels)
            record["cycle"] = ctx.get(dut.timestamp)
            measures.append(record)

    sim = Simulator(dut)
    sim.add_clock(1 / params.clk_freq)
    sim.add_testbench(stimulus, background=True)
    sim.add_testbench(collector, background=True)
    if vcd:
        with sim.write_vcd(vcd):
            sim.run_until(duration_s)
    else:
        sim.run_until(duration_s)
    return measures
