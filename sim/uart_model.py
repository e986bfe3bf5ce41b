"""A host's serial port as an async model on simulated UART pins (for the bridge's tests)."""

from soc.wishbone import cycles_until


__all__ = ["SimUartLink"]


class SimUartLink:
    """Sends bytes into the simulated UART receiver and reads the transmitter, bit by bit.

    Parameters
    ----------
    ctx : SimulatorContext
    to_fpga : Signal
        The gateware's UART rx pin (this model drives it).
    from_fpga : Signal
        The gateware's UART tx pin (this model samples it).
    divisor : int
        Cycles per bit.
    clk_freq : float
        Hz of the simulation's clock, for times in seconds.
    """

    def __init__(self, ctx, to_fpga, from_fpga, divisor, *, clk_freq):
        self.ctx, self.to_fpga, self.from_fpga, self.divisor = ctx, to_fpga, from_fpga, divisor
        self.clk_freq = clk_freq
        self.cycle = 0          # cycles since this link was made
        ctx.set(to_fpga, 1)

    def now(self):
        return self.cycle / self.clk_freq

    async def _ticks(self, n=1):
        await self.ctx.tick().repeat(n)
        self.cycle += n

    async def send(self, data):
        for byte in data:
            for bit in [0] + [byte >> i & 1 for i in range(8)] + [1]:
                self.ctx.set(self.to_fpga, bit)
                await self._ticks(self.divisor)

    async def recv(self, n, timeout_cycles=100_000):
        out = []
        for _ in range(n):
            waited = 0
            while self.ctx.get(self.from_fpga):
                await self._ticks()
                waited += 1
                if waited > timeout_cycles:
                    raise TimeoutError(f"no byte from the FPGA after {timeout_cycles} cycles")
            await self._ticks(self.divisor + self.divisor // 2)   # middle of bit 0
            byte = 0
            for i in range(8):
                byte |= self.ctx.get(self.from_fpga) << i
                await self._ticks(self.divisor)
            out.append(byte)                  # now in the middle of the stop bit
        return bytes(out)

    async def idle(self, seconds):
        cycles = cycles_until(seconds, self.clk_freq)
        if cycles > 0:
            await self._ticks(cycles)
