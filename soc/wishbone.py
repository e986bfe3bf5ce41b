"""Wishbone B4 classic bus signature, 32-bit data, word addresses, byte select."""

from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out


__all__ = ["WishboneSignature"]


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
