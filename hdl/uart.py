"""8N1 UART receiver and transmitter, in cycles per bit."""

from amaranth import Cat, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out


__all__ = ["UartRx", "UartTx"]


def _check_divisor(divisor):
    if not isinstance(divisor, int) or divisor < 4:
        raise ValueError(f"UART divisor must be an integer of at least 4 cycles per bit, not {divisor!r}")


class UartRx(wiring.Component):
    """Receive 8N1 bytes on ``rx`` (asynchronous; synchronized here).

    The start bit's falling edge starts a bit timer; each bit is sampled in its middle.
    ``valid`` is strobed for one cycle with ``data`` at the middle of the stop bit;
    ``error`` instead if the stop bit is low (a framing error).

    Parameters
    ----------
    divisor : int
        Cycles per bit (clock frequency / baud rate), at least 4.
    """

    rx: In(1, init=1)
    data: Out(8)
    valid: Out(1)
    error: Out(1)

    def __init__(self, divisor):
        _check_divisor(divisor)
        self.divisor = divisor
        super().__init__()

    def elaborate(self, platform):
        m = Module()
        rx = Signal(init=1)
        m.submodules.sync = FFSynchronizer(self.rx, rx, init=1)
        timer = Signal(range(self.divisor * 3 // 2 + 1))
        timer_zero = Signal()       # timer == 0, kept as a register for timing
        bit = Signal(range(10))
        shift = Signal(8)
        m.d.sync += [self.valid.eq(0), self.error.eq(0)]
        with m.FSM():
            with m.State("IDLE"):
                with m.If(~rx):
                    # First sample in the middle of data bit 0: 1.5 bits after the edge.
                    m.d.sync += [timer.eq(self.divisor * 3 // 2 - 1), timer_zero.eq(0), bit.eq(0)]
                    m.next = "BITS"
            with m.State("BITS"):
                with m.If(timer_zero):
                    m.d.sync += [timer.eq(self.divisor - 1), timer_zero.eq(0)]
                    with m.If(bit == 8):
                        with m.If(rx):
                            m.d.sync += [self.data.eq(shift), self.valid.eq(1)]
                            m.next = "IDLE"
                        with m.Else():
                            m.d.sync += self.error.eq(1)
                            m.next = "BREAK"
                    with m.Else():
                        m.d.sync += [shift.eq(Cat(shift[1:], rx)), bit.eq(bit + 1)]
                with m.Else():
                    m.d.sync += [timer.eq(timer - 1), timer_zero.eq(timer == 1)]
            with m.State("BREAK"):
                with m.If(rx):          # wait for the line to return high
                    m.next = "IDLE"
        return m


class UartTx(wiring.Component):
    """Send 8N1 bytes on ``tx``: strobe ``start`` with ``data`` while ``ready``.

    Parameters
    ----------
    divisor : int
        Cycles per bit, at least 4.
    """

    data: In(8)
    start: In(1)
    ready: Out(1)
    tx: Out(1, init=1)

    def __init__(self, divisor):
        _check_divisor(divisor)
        self.divisor = divisor
        super().__init__()

    def elaborate(self, platform):
        m = Module()
        timer = Signal(range(self.divisor))
        frame = Signal(10)          # stop bit, data, start bit; sent LSB first
        bits = Signal(range(11))
        timer_zero = Signal(init=1)     # timer == 0, kept as a register for timing
        # Ready once the stop bit has lasted its whole bit time.
        m.d.comb += self.ready.eq((bits == 0) & timer_zero)
        with m.If(~timer_zero):
            m.d.sync += [timer.eq(timer - 1), timer_zero.eq(timer == 1)]
        with m.Elif(bits != 0):
            m.d.sync += [self.tx.eq(frame[0]), frame.eq(frame >> 1), bits.eq(bits - 1),
                         timer.eq(self.divisor - 1), timer_zero.eq(0)]
        with m.Elif(self.start):
            m.d.sync += [frame.eq((1 << 9) | (self.data << 1)), bits.eq(10)]
        return m
