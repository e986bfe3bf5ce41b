"""Wishbone B4 classic: the bus signature (32-bit data, word addresses, byte select) and the
transport protocol through which the firmware model makes accesses."""

import math

from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out


__all__ = ["WishboneSignature", "BusError", "Transport", "cycles_until"]


class WishboneSignature(wiring.Signature):
    """Wishbone B4 classic, from the master's side.

    Members
    -------
    adr : Out(addr_width)
        Word address (byte address / 4).
    dat_w, dat_r : Out(32), In(32)
    sel : Out(4)
        Byte select; this project's slaves take only whole-word writes.
    cyc, stb, we : Out(1)
    ack, err : In(1)
        One of them is high for exactly one cycle per access.
    """

    def __init__(self, addr_width):
        if not isinstance(addr_width, int) or not 1 <= addr_width <= 30:
            raise ValueError(f"address width must be between 1 and 30 bits, not {addr_width!r}")
        self.addr_width = addr_width
        super().__init__({
            "adr":   Out(addr_width),
            "dat_w": Out(32),
            "dat_r": In(32),
            "sel":   Out(4),
            "cyc":   Out(1),
            "stb":   Out(1),
            "we":    Out(1),
            "ack":   In(1),
            "err":   In(1),
        })


class BusError(Exception):
    """A bus access ended with ERR."""

    def __init__(self, address, write, value=None):
        self.address, self.write, self.value = address, write, value
        what = f"write of {value:#x} to" if write else "read of"
        super().__init__(f"bus error on {what} address {address:#06x}")


class Transport:
    """How the firmware reaches the peripheral's registers: the one protocol that the
    simulated bus (:class:`soc.cpu.WishboneMaster`), the Verilated model
    (:class:`sim.verilator.VerilatorBus`) and the serial bridge (:class:`soc.uart_bridge.UartBus`)
    implement and :class:`soc.cpu.SoftCPU` takes.

    A transport implements :meth:`_transfer` (one access by word address), :meth:`now` and
    :meth:`idle`, and :meth:`wait_irq` if it has an interrupt line; this class does the
    checks, the ``BusError`` and the accounting. Times are seconds: of simulated time in
    simulation, of wall-clock time on a board.

    Attributes
    ----------
    busy_s : float
        Time spent in accesses since the transport was made (or this was last set to 0).
    has_irq : bool
        Whether :meth:`wait_irq` works (else the firmware polls).
    """

    has_irq = False

    def __init__(self):
        self.busy_s = 0.0

    async def _transfer(self, word_address, write, value):
        """One access; return ``(data, error)``."""
        raise NotImplementedError

    def now(self):
        """Seconds since the transport was made."""
        raise NotImplementedError

    async def idle(self, seconds):
        """Spend ``seconds`` off the bus (the firmware doing something else)."""
        raise NotImplementedError

    async def wait_irq(self, until_s=None):
        """Wait until the interrupt line is high, or until time ``until_s``; return whether
        it is high."""
        raise RuntimeError(f"{type(self).__name__} has no interrupt line: poll instead")

    async def _access(self, address, write, value=0):
        if address % 4:
            raise ValueError(f"bus address must be word-aligned, not {address:#x}")
        start = self.now()
        data, error = await self._transfer(address // 4, write, value)
        self.busy_s += self.now() - start
        if error:
            raise BusError(address, write, value if write else None)
        return data

    async def read(self, address):
        """Read the word at byte ``address``; ``BusError`` if the peripheral answers ERR."""
        return await self._access(address, False)

    async def write(self, address, value):
        """Write ``value`` (taken modulo 2**32) to the word at byte ``address``; ``BusError``
        if the peripheral answers ERR."""
        await self._access(address, True, value & 0xFFFF_FFFF)


def cycles_until(seconds, clk_freq):
    """The clock cycle at which ``seconds`` have passed (the first at or after it), for the
    transports that count cycles; robust to the rounding of ``cycle / clk_freq``."""
    return math.ceil(seconds * clk_freq - 1e-6)
