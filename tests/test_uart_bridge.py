"""UART and the UART-to-Wishbone bridge: the soft-CPU model reads the same records over the
simulated serial line as over the simulated bus."""

import pytest
from amaranth.sim import Simulator

from hdl.params import ReceiveParams
from sim.playback import burst_edges, play_edges
from sim.uart_model import SimUartLink
from soc.cpu import SoftCPU
from soc.wishbone import BusError
from soc.receiver import ReceiverCore
from soc.regmap import RegisterMap
from soc.uart_bridge import UartBus
from rxsim import TEST_SETTINGS, burst, run_until_done


PARAMS = ReceiveParams(clk_freq=1e6, channels=3, max_window_s=0.01)
REGMAP = RegisterMap(PARAMS, ring_depth=8)
BAUD = 250_000          # 4 cycles per bit at the 1 MHz test clock


def run_core(body, bursts=None, until_s=0.05):
    dut = ReceiverCore(REGMAP, baud=BAUD)
    result = {}

    async def host(ctx):
        link = SimUartLink(ctx, dut.uart_rx, dut.uart_tx, dut.divisor, clk_freq=PARAMS.clk_freq)
        result["value"] = await body(ctx, dut, link)

    sim = Simulator(dut)
    sim.add_clock(1 / PARAMS.clk_freq)
    sim.add_testbench(host)
    if bursts:
        edges = burst_edges(bursts)
        async def stimulus(ctx):
            await play_edges(ctx, {k: dut.rx[k] for k in range(3)}, edges)
        sim.add_testbench(stimulus, background=True)
    run_until_done(sim, until_s, PARAMS.clk_freq)
    return result.get("value")


def test_register_reads_writes_and_errors_over_the_uart():
    async def body(ctx, dut, link):
        bus = UartBus(link)
        ident = await bus.read(REGMAP.address("ID"))
        await bus.write(REGMAP.address("WINDOW"), 321)
        window = await bus.read(REGMAP.address("WINDOW"))
        with pytest.raises(BusError):
            await bus.read(0x0FC)                       # unmapped: the bus's ERR comes back
        with pytest.raises(BusError):
            await bus.write(REGMAP.address("ID"), 1)
        await link.send(b"?")                           # an unknown command
        unknown = await link.recv(1)
        # A read whose address byte has a low stop bit: a framing error, answered with the
        # status and the 4 data bytes of a read. The line goes high again just after the
        # receiver samples the middle of the stop bit.
        await link.send(b"R")
        for bit in [0] * 9:                             # start bit, 8 zero data bits
            ctx.set(dut.uart_rx, bit)
            await ctx.tick().repeat(dut.divisor)
        await ctx.tick().repeat(dut.divisor // 2 + 2)   # into the (low) stop bit
        ctx.set(dut.uart_rx, 1)
        framing = await link.recv(5)
        after = await bus.read(REGMAP.address("WINDOW"))   # the bridge takes requests again
        with pytest.raises(RuntimeError, match="UartBus has no interrupt line"):
            await bus.wait_irq()
        return ident, window, unknown, framing, after, bus.bit_times, bus.busy_s, bus.now()

    ident, window, unknown, framing, after, bits, busy, now = run_core(body, until_s=0.03)
    assert ident == 0x44544F41 and window == 321 and unknown == b"\x02"
    assert framing == b"\x03\x00\x00\x00\x00" and after == 321
    # Six accesses through the transport: four reads (8 bytes each way) and two writes (8).
    assert bits == 10 * (4 * 8 + 2 * 8)
    # The transport's clock is the simulation's: each byte takes at least its 10 bit times
    # at 4 cycles a bit, and the whole test ran in less than its 30 ms.
    assert bits * 4 / PARAMS.clk_freq <= busy < now < 0.03


def test_firmware_over_the_uart_gets_the_same_records_as_over_the_bus():
    bursts = {k: [burst(2000 + d), burst(9000 + 2 * d, pulses=5)] for k, d in enumerate([0, 30, -12])}

    async def body(ctx, dut, link):
        cpu = SoftCPU(UartBus(link), REGMAP)
        await cpu.boot()
        await cpu.configure(**TEST_SETTINGS)
        got = []
        while len(got) < 2:
            got += await cpu.poll()
            await link.idle(200 / PARAMS.clk_freq)
        return got

    records = run_core(body, bursts)
    # The same bursts over the simulated Wishbone bus (tests/test_peripheral.py) give these.
    assert [r.arrivals_cyc for r in records] == [(0, 30, -12), (0, 60, -24)]
    assert [r.pulses for r in records] == [(8, 8, 8), (5, 5, 5)]
    assert records[0].first == 2 and records[0].flags == ()
