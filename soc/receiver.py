"""The receiver's gateware without the board: the peripheral behind the UART bridge, and
status LEDs."""

from amaranth import Cat, Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .peripheral import Peripheral
from .regmap import RegisterMap
from .uart_bridge import UartBridge


__all__ = ["ReceiverCore"]


class ReceiverCore(wiring.Component):
    """Peripheral + UART-to-Wishbone bridge: what a board's receiver top instantiates.

    Parameters
    ----------
    regmap : RegisterMap
    baud : int
        UART rate, bits per second (the divisor is clk_freq / baud, at least 4).
    structure, engine_ram : str
        The receive path's (:class:`soc.peripheral.Peripheral`).

    Members
    -------
    rx : In(channels), trigger : In(1)
        Comparator inputs and the RF trigger.
    uart_rx : In(1), uart_tx : Out(1)
    leds : Out(4)
        0: a measure is open; 1: the guard time runs; 2: the interrupt line (a record
        waits, with CTRL.IRQ_ENABLE set); 3: a comparator input is high.
    irq : Out(1)
    """

    def __init__(self, regmap=RegisterMap(), *, baud=115200, structure="checkers", engine_ram="lut"):
        divisor = round(regmap.params.clk_freq / baud)
        if divisor < 4:
            raise ValueError(f"{baud} baud is too fast for a {regmap.params.clk_freq:g} Hz clock "
                             f"(needs at least 4 cycles per bit)")
        self.regmap, self.divisor, self.structure, self.engine_ram = regmap, divisor, structure, engine_ram
        super().__init__({
            "rx":      In(regmap.params.channels),
            "trigger": In(1),
            "uart_rx": In(1, init=1),
            "uart_tx": Out(1, init=1),
            "leds":    Out(4),
            "irq":     Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.peripheral = per = Peripheral(self.regmap, structure=self.structure, engine_ram=self.engine_ram)
        m.submodules.bridge = bridge = UartBridge(divisor=self.divisor, addr_width=self.regmap.addr_width)
        wiring.connect(m, bridge.bus, per.bus)
        rp = per.receive
        m.d.comb += [
            per.rx.eq(self.rx), per.trigger.eq(self.trigger),
            bridge.rx.eq(self.uart_rx), self.uart_tx.eq(bridge.tx),
            self.irq.eq(per.irq),
            self.leds.eq(Cat(rp.open, rp.guarding, per.irq, rp.rx_sync.any())),
        ]
        return m

