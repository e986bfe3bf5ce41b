"""A UART-to-Wishbone bridge, so that a host computer plays the soft CPU on a real board,
and the host-side transport that lets the same soft-CPU model code use it.

Framing (8N1 bytes; multi-byte fields big-endian):

========================  ==============================================  =====================
request                   bytes                                           response
========================  ==============================================  =====================
read                      ``'R'`` (0x52), address (2 bytes, byte address)  status, data (4 bytes)
write                     ``'W'`` (0x57), address (2), data (4)            status
anything else             one byte                                        status 0x02
========================  ==============================================  =====================

Status: 0x00 ACK, 0x01 ERR (the bus access ended in error), 0x02 unknown command,
0x03 framing error (a byte with a bad stop bit; the request is dropped), 0x04 bus timeout
(no ACK or ERR within 255 cycles). A read that fails still sends 4 data bytes (zeros).
"""

import time

from amaranth import Cat, Const, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from hdl.fsm import OneHotFSM
from hdl.uart import UartRx, UartTx
from .wishbone import Transport, WishboneSignature


__all__ = ["CMD_READ", "CMD_WRITE", "STATUS", "UartBridge", "UartBus", "BridgeError"]

CMD_READ = 0x52
CMD_WRITE = 0x57
STATUS = {0x00: "ack", 0x01: "bus error", 0x02: "unknown command", 0x03: "framing error", 0x04: "bus timeout"}
TIMEOUT_CYC = 255


class UartBridge(wiring.Component):
    """Wishbone B4 classic master driven by framed UART requests (see the module docstring).

    Parameters
    ----------
    divisor : int
        Cycles per UART bit (clock / baud).
    addr_width : int
        Word-address width of the bus it masters.

    Members
    -------
    rx : In(1), tx : Out(1)
        UART pins (rx asynchronous).
    bus : Out(WishboneSignature(addr_width))
    """

    def __init__(self, *, divisor, addr_width):
        self.divisor = divisor
        super().__init__({
            "rx":  In(1, init=1),
            "tx":  Out(1, init=1),
            "bus": Out(WishboneSignature(addr_width)),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.urx = urx = UartRx(self.divisor)
        m.submodules.utx = utx = UartTx(self.divisor)
        m.d.comb += [urx.rx.eq(self.rx), self.tx.eq(utx.tx)]

        is_read, is_write = Signal(), Signal()     # the request's command
        address = Signal(16)
        # One shift register for the write data coming in, the read data and the bytes
        # going out (most significant first): every byte moves it by 8 bits the same way.
        data = Signal(32)
        status = Signal(3)              # the status codes fit 3 bits
        count = Signal(range(5))        # bytes of the field being received
        timer = Signal(range(TIMEOUT_CYC + 1))
        timed_out = Signal()
        out_bytes = Signal(range(6))    # bytes left to send
        first = Signal()                # the next byte sent is the status
        # The phase, one-hot (hdl.fsm). BUS drives cyc and stb straight from its flip-flop.
        fsm = OneHotFSM(m, ("COMMAND", "ADDRESS", "DATA", "BUS", "SEND"), init="COMMAND", name="phase")

        bus = self.bus
        m.d.comb += [bus.adr.eq(address[2:]), bus.dat_w.eq(data), bus.sel.eq(0b1111),
                     bus.cyc.eq(fsm.ongoing("BUS")), bus.stb.eq(fsm.ongoing("BUS")), bus.we.eq(is_write)]

        blank = Signal()                # the data bytes sent are zeros (no read data)

        def send(code=None):
            """Answer: the status (and, for a read, 4 data bytes)."""
            if code is not None:                    # a status without a bus access
                m.d.sync += [status.eq(code), blank.eq(1)]
            fsm.next("SEND")

        def start_bus():
            m.d.sync += [timer.eq(0), timed_out.eq(0)]
            fsm.next("BUS")

        # The received byte, registered with its compares (bytes come a frame apart).
        got, bad, byte, byte_r, byte_w = Signal(), Signal(), Signal(8), Signal(), Signal()
        m.d.sync += [got.eq(urx.valid), bad.eq(urx.error), byte.eq(urx.data),
                     byte_r.eq(urx.data == CMD_READ), byte_w.eq(urx.data == CMD_WRITE)]

        with fsm.state("COMMAND"):
            with m.If(got):
                m.d.sync += [is_read.eq(byte_r), is_write.eq(byte_w), count.eq(2)]
                with m.If(byte_r | byte_w):
                    fsm.next("ADDRESS")
                with m.Else():
                    send(0x02)
        with fsm.state("ADDRESS"):
            with m.If(bad):
                send(0x03)
            with m.Elif(got):
                m.d.sync += [address.eq(Cat(byte, address[:8])), count.eq(count - 1)]
                with m.If(count == 1):
                    with m.If(is_write):
                        m.d.sync += count.eq(4)
                        fsm.next("DATA")
                    with m.Else():
                        start_bus()
        with fsm.state("DATA"):
            with m.If(bad):
                send(0x03)
            with m.Elif(got):
                m.d.sync += count.eq(count - 1)
                with m.If(count == 1):
                    start_bus()
        with fsm.state("BUS"):
            m.d.sync += [timer.eq(timer + 1), timed_out.eq(timer == TIMEOUT_CYC - 1)]
            with m.If(bus.ack | bus.err | timed_out):
                # Status 0x00 ack, 0x01 bus error, 0x04 timeout; read data only with ack.
                m.d.sync += [status.eq(Cat(bus.err, Const(0, 1), ~bus.ack & ~bus.err)), blank.eq(~bus.ack)]
                send()
        # What to send, set in every cycle before SEND, so that no transition has to (a
        # request's is_read is known after its command byte; a bad command sends 1 byte).
        # The byte to send and whether none is left are registered too, and SEND waits a
        # cycle after it starts for them (the transmitter's ready is the only late input).
        out_zero, tx_byte, settled = Signal(), Signal(8), Signal()
        m.d.sync += [tx_byte.eq(Mux(first, status, Mux(blank, 0, data[24:]))), settled.eq(fsm.ongoing("SEND"))]
        with m.If(~fsm.ongoing("SEND")):
            m.d.sync += [out_bytes.eq(Mux(is_read & ~fsm.ongoing("COMMAND"), 5, 1)), out_zero.eq(0),
                         first.eq(1)]
        sending = Signal()
        m.d.comb += utx.data.eq(tx_byte)
        with fsm.state("SEND"):
            with m.If(out_zero):
                fsm.next("COMMAND")
            with m.Elif(settled & utx.ready):
                m.d.comb += [utx.start.eq(1), sending.eq(1)]
                m.d.sync += [out_bytes.eq(out_bytes - 1), out_zero.eq(out_bytes == 1), first.eq(0)]

        # The data register's two operations, outside the phase logic so that its enables
        # stay shallow: load the read data, or shift a byte in (a write's data) or out.
        # A byte sent moves the register a cycle later (the transmitter has latched it,
        # and takes no other for a frame): its enable comes from flip-flops alone.
        receiving, sent = fsm.ongoing("DATA") & got & ~bad, Signal()
        m.d.sync += sent.eq(sending & ~first)
        with m.If(fsm.ongoing("BUS") & ~is_write):        # (a write's data stays on dat_w)
            m.d.sync += data.eq(bus.dat_r)
        with m.Elif(receiving | sent):
            m.d.sync += data.eq(Cat(byte & fsm.ongoing("DATA").replicate(8), data[:24]))
        return m


class BridgeError(RuntimeError):
    """The bridge answered with a status other than ACK or ERR."""


class UartBus(Transport):
    """The transport over the UART bridge, raising :class:`soc.wishbone.BusError` on ERR.

    ``link`` carries bytes: ``async send(data)``, ``async recv(n)``, ``async idle(seconds)``
    and ``now()`` in seconds — a pyserial port (:class:`SerialLink`) on a board, a UART
    model in simulation (:class:`sim.uart_model.SimUartLink`). There is no interrupt line:
    the firmware polls.

    Attributes
    ----------
    bit_times : int
        UART bit times (10 per byte) the accesses took on the wire.
    """

    def __init__(self, link):
        super().__init__()
        self.link = link
        self.bit_times = 0

    def now(self):
        return self.link.now()

    async def _transfer(self, word_address, write, value):
        address = word_address * 4
        if write:
            request, reply_len = [CMD_WRITE, address >> 8 & 0xFF, address & 0xFF, *value.to_bytes(4, "big")], 1
        else:
            request, reply_len = [CMD_READ, address >> 8 & 0xFF, address & 0xFF], 5
        await self.link.send(bytes(request))
        reply = await self.link.recv(reply_len)
        self.bit_times += 10 * (len(request) + reply_len)
        if reply[0] not in (0x00, 0x01):
            what = f"a write of {address:#06x}" if write else f"a read of {address:#06x}"
            raise BridgeError(f"bridge answered {STATUS.get(reply[0], hex(reply[0]))} to {what}")
        return int.from_bytes(reply[1:5], "big") if not write else 0, reply[0] == 0x01

    async def idle(self, seconds):
        await self.link.idle(seconds)


class SerialLink:
    """Bytes over a serial port (pyserial), for a real board."""

    def __init__(self, port, baud=115200, timeout=1.0):
        import serial
        self.port = serial.Serial(port, baud, timeout=timeout)
        self.start = time.monotonic()

    def now(self):
        return time.monotonic() - self.start

    async def send(self, data):
        self.port.write(data)

    async def recv(self, n):
        data = self.port.read(n)
        if len(data) != n:
            raise BridgeError(f"the board sent {len(data)} of {n} bytes before the timeout")
        return data

    async def idle(self, seconds):
        time.sleep(max(0.0, seconds))
