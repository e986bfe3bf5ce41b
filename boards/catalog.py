"""The supported boards: where the comparators, the trigger, the UART, the LEDs and the
transmitters go, and the clock each design runs at."""

import importlib
from dataclasses import dataclass, replace


__all__ = ["Board", "BOARDS"]


@dataclass(frozen=True)
class Board:
    """Where things go on a board.

    ``comparators`` and ``trigger``, ``uart`` (tx, rx: None when the board has a UART
    resource), ``leds`` (None: the board's own LED resources) and ``transmitters`` (the
    beacon outputs, then the driver enable) are connector pins, ``(connector, number, pin)``.
    ``edge_pulses`` is the receiver's :attr:`hdl.params.ReceiveParams.edge_pulses` (0: no
    walk-free edge timing) unless a build asks for another; ``soc_edge_pulses`` the SoC's, where
    it is not ``edge_pulses`` (where its RAM and the edges' ring do not both fit). ``soc_clk_freq`` is the SoC
    top's clock where it is not ``clk_freq`` (from the PLL: the core misses the receiver's
    clock there). ``extra_comparators`` are free header pins for the comparators of a
    receiver with more than ``len(comparators)`` channels (:meth:`with_channels`).
    ``engine_ram`` is where the engine structure's train engine keeps the channels' state
    (:class:`hdl.receive_path.ReceivePath`): LUT RAM on Xilinx, block RAM on iCE40 (which
    has no LUT RAM).
    """
    name: str
    module: str
    platform: str
    clk_freq: float
    comparators: tuple
    trigger: tuple
    uart: tuple
    leds: tuple
    transmitters: tuple
    iostandard: str = "LVCMOS33"
    pll: bool = False
    edge_pulses: int = 8
    soc_edge_pulses: int = None
    soc_clk_freq: float = None
    extra_comparators: tuple = ()
    engine_ram: str = "lut"

    def with_channels(self, channels):
        """This board with ``channels`` comparator inputs: its own, then as many of
        ``extra_comparators`` as needed (or fewer of its own)."""
        pins = self.comparators + self.extra_comparators
        if isinstance(channels, bool) or not isinstance(channels, int) or not 2 <= channels <= len(pins):
            raise ValueError(f"the {self.name} board has header pins for 2 to {len(pins)} comparators, "
                             f"not {channels!r}")
        return replace(self, comparators=pins[:channels])

    def platform_class(self):
        return getattr(importlib.import_module(f"amaranth_boards.{self.module}"), self.platform)


def _pins(conn, *pins):
    return tuple((conn[0], conn[1], str(p)) for p in pins)


BOARDS = {
    "mercury": Board("mercury", "mercury", "MercuryPlatform", 50e6,
                     comparators=_pins(("pmod", 0), 1, 2, 3), trigger=_pins(("pmod", 0), 4)[0],
                     uart=_pins(("pmod", 0), 7, 8), leds=_pins(("led", 0), 1, 2, 3, 4),
                     transmitters=_pins(("pmod", 0), 1, 2, 3),
                     extra_comparators=_pins(("gpio", 0), *range(1, 14))),
    "mimas": Board("mimas", "numato_mimas", "NumatoMimasPlatform", 100e6,
                   comparators=_pins(("p", 2), 3, 4, 5), trigger=_pins(("p", 2), 6)[0],
                   uart=_pins(("p", 1), 3, 4), leds=None,
                   transmitters=_pins(("p", 2), 3, 4, 5),
                   extra_comparators=_pins(("p", 2), *range(7, 19), 21)),
    "sk_xc6slx9": Board("sk_xc6slx9", "sk_xc6slx9", "SK_XC6SLX9Platform", 50e6,
                        comparators=_pins(("x", 7), 3, 5, 6), trigger=_pins(("x", 7), 7)[0],
                        uart=_pins(("x", 9), 3, 5), leds=(),
                        transmitters=_pins(("x", 7), 3, 5, 6),
                        extra_comparators=_pins(("x", 8), 3, *range(5, 17))),
    "atlys": Board("atlys", "atlys", "AtlysPlatform", 100e6,
                   comparators=_pins(("pmod", 0), 1, 2, 3), trigger=_pins(("pmod", 0), 4)[0],
                   uart=None, leds=None, transmitters=_pins(("pmod", 0), 1, 2, 3),
                   extra_comparators=_pins(("pmod", 0), 7, 8, 9, 10) + _pins(("vhdci", 0), 1, 3, 4, 6, 7, 9, 10, 12,
                                                                              13, 15)),
    # 12 MHz in, 52.5 MHz from the PLL (the paper's MicroBlaze ran at 52 MHz); the receiver
    # with the edge timing meets it at nextpnr's default seed (the spread over seeds is in
    # the README). The SoC at 35.25 MHz (SERV's own paths reach 37 MHz on the UP5K) and
    # without the edges: with them its RAM and the record ring need more than the UP5K's 30
    # block RAMs.
    "icebreaker": Board("icebreaker", "icebreaker", "ICEBreakerPlatform", 52.5e6,
                        comparators=_pins(("pmod", 1), 1, 2, 3), trigger=_pins(("pmod", 1), 4)[0],
                        uart=None, leds=None, transmitters=_pins(("pmod", 1), 1, 2, 3),
                        iostandard="SB_LVCMOS", pll=True, soc_edge_pulses=0, soc_clk_freq=35.25e6, engine_ram="block",
                        extra_comparators=_pins(("pmod", 1), 7, 8, 9, 10) + _pins(("pmod", 0), 1, 2, 3, 4, 7, 8, 9, 10)
                        + _pins(("pmod", 2), 1, 2, 3, 4)),
}
