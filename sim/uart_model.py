"""A host's serial port as an async model on simulated UART pins (for the bridge's tests)."""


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
    """

    def __init__(self, ctx, to_fpga, from_fpga, divisor):
        self.ctx, self.to_fpga, self.from_fpga, self.divisor = ctx, to_fpga, from_fpga, divisor
        ctx.set(to_fpga, 1)

    async def send(self, data):
        for byte in data:
            for bit in [0] + [byte >> i & 1 for i in range(8)] + [1]:
                self.ctx.set(self.to_fpga, bit)
                await self.ctx.tick().repeat(self.divisor)

    async def recv(self, n, timeout_cycles=100_000):
        out = []
        for _ in range(n):
            waited = 0
            while self.ctx.get(self.from_fpga):
                await self.ctx.tick()
                waited += 1
                if waited > timeout_cycles:
                    raise TimeoutError(f"no byte from the FPGA after {timeout_cycles} cycles")
            await self.ctx.tick().repeat(self.divisor + self.divisor // 2)   # middle of bit 0
            byte = 0
            for i in range(8):
                byte |= self.ctx.get(self.from_fpga) << i
                await self.ctx.tick().repeat(self.divisor)
            out.append(byte)                  # now in the middle of the stop bit
        return bytes(out)

    async def idle(self, cycles=1):
        if cycles > 0:
            await self.ctx.tick().repeat(cycles)
