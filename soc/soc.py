"""The SoC: a RISC-V core (SERV or PicoRV32, the packaged Verilog as an ``Instance``) with
one block RAM for code and data, the peripheral, a UART transmitter and the status LEDs
on one Wishbone bus; the firmware of ``firmware/`` (built by :mod:`soc.firmware`) is the
RAM's initial contents.

Memory map (``firmware/soc.h`` is its C side)::

    0x0000_0000  RAM, code and data (one image, zero-padded)
    0x4000_0000  the peripheral (its register map, soc/regmap.py)
    0x8000_0000  UART_TX: write sends the low byte; read: bit 0 = busy
    0x8000_0004  BUS_ERROR: read: bit 0 = an access ended in ERR since the last read of
                 this register (reading clears it)
    0x8000_0008  LEDS: write: one bit per LED

Neither core has a bus-error input: the SoC answers an access that ends in ``err`` (the
peripheral's: a refused setting, an ``ACK`` commit of a record overwritten meanwhile; or
an unmapped address) like any other, and sets the ``BUS_ERROR`` latch, which the
firmware reads after every access whose error matters (``firmware/dtoa.c``).
"""

from pathlib import Path

from amaranth import ClockSignal, Instance, Module, Mux, ResetSignal, Signal
from amaranth.lib import memory, wiring
from amaranth.lib.wiring import In, Out

from hdl.uart import UartTx

from .peripheral import Peripheral
from .regmap import RegisterMap


__all__ = ["Soc", "cpu_sources", "uart_divisor", "DTOA_BASE", "SOC_BASE"]

DTOA_BASE = 0x4000_0000
SOC_BASE = 0x8000_0000


def cpu_sources(cpu):
    """The Verilog files of ``cpu``'s core, from its ``pythondata`` package."""
    if cpu == "serv":
        import pythondata_cpu_serv as package
        rtl = Path(package.data_location) / "rtl"
        return sorted(p for p in rtl.glob("serv_*.v") if p.name != "serv_synth_wrapper.v")
    if cpu == "picorv32":
        import pythondata_cpu_picorv32 as package
        return [Path(package.data_location) / "picorv32.v"]
    raise ValueError(f"CPU must be serv or picorv32, not {cpu!r}")


def uart_divisor(clk_freq, baud):
    """The UART's clock cycles per bit."""
    return round(clk_freq / baud)


class Soc(wiring.Component):
    """The peripheral with a CPU that runs the C firmware.

    Parameters
    ----------
    regmap : RegisterMap
    image : list of int
        The RAM's initial contents, 32-bit words (:attr:`soc.firmware.FirmwareImage.words`).
    cpu : str
        ``"serv"`` (bit-serial RV32I, the smallest) or ``"picorv32"`` (RV32IM, with its
        multiplier and divider: the firmware built for it uses them).
    ram_bytes : int
    baud : int
        The UART's bit rate.

    Members
    -------
    rx : In(channels)
        Comparator outputs, asynchronous.
    trigger : In(1)
    tx : Out(1)
        UART, 8N1: the firmware's lines.
    leds : Out(2)
    """

    def __init__(self, regmap=RegisterMap(), image=(), *, cpu="serv", ram_bytes=16384, baud=115200):
        self._MustUse__silence = True                     # until it is whole: no warning if refused
        cpu_sources(cpu)                                  # refuses an unknown core
        if len(image) > ram_bytes // 4:
            raise ValueError(f"the firmware image is {4 * len(image)} bytes, more than the {ram_bytes}-byte RAM")
        self.regmap, self.image, self.cpu, self.ram_bytes = regmap, list(image), cpu, ram_bytes
        self.divisor = uart_divisor(regmap.params.clk_freq, baud)
        self.peripheral = Peripheral(regmap)
        super().__init__({
            "rx": In(regmap.params.channels),
            "trigger": In(1),
            "tx": Out(1, init=1),
            "leds": Out(2),
        })
        self._MustUse__silence = False

    def _cpu(self, m, adr, dat_w, sel, we, cyc, dat_r, ack):
        """The core, driving one master bus (byte address)."""
        if self.cpu == "picorv32":
            stb = Signal()
            m.submodules.cpu = Instance(
                "picorv32_wb", p_ENABLE_MUL=1, p_ENABLE_DIV=1, p_ENABLE_COUNTERS=0, p_ENABLE_COUNTERS64=0,
                p_PROGADDR_RESET=0, p_STACKADDR=self.ram_bytes,
                i_wb_clk_i=ClockSignal(), i_wb_rst_i=ResetSignal(),
                o_wbm_adr_o=adr, o_wbm_dat_o=dat_w, i_wbm_dat_i=dat_r, o_wbm_we_o=we, o_wbm_sel_o=sel,
                o_wbm_stb_o=stb, i_wbm_ack_i=ack, o_wbm_cyc_o=cyc,
                i_pcpi_wr=0, i_pcpi_rd=0, i_pcpi_wait=0, i_pcpi_ready=0, i_irq=0)
            return
        # SERV's instruction and data buses are never active at once (servant_arbiter.v).
        i_adr, i_cyc = Signal(32), Signal()
        d_adr, d_cyc, d_we = Signal(32), Signal(), Signal()
        m.submodules.cpu = Instance(
            "serv_rf_top", p_RESET_PC=0, p_WITH_CSR=0,
            i_clk=ClockSignal(), i_i_rst=ResetSignal(), i_i_timer_irq=0,
            o_o_ibus_adr=i_adr, o_o_ibus_cyc=i_cyc, i_i_ibus_rdt=dat_r, i_i_ibus_ack=ack & i_cyc,
            o_o_dbus_adr=d_adr, o_o_dbus_dat=dat_w, o_o_dbus_sel=sel, o_o_dbus_we=d_we, o_o_dbus_cyc=d_cyc,
            i_i_dbus_rdt=dat_r, i_i_dbus_ack=ack & ~i_cyc, i_i_ext_rd=0, i_i_ext_ready=0)
        m.d.comb += [adr.eq(Mux(i_cyc, i_adr, d_adr)), cyc.eq(i_cyc | d_cyc), we.eq(d_we & ~i_cyc)]

    def elaborate(self, platform):
        m = Module()
        adr, dat_w, dat_r, sel = Signal(32), Signal(32), Signal(32), Signal(4)
        we, cyc, ack = Signal(), Signal(), Signal()
        self._cpu(m, adr, dat_w, sel, we, cyc, dat_r, ack)

        # A register slice between the core and the slaves, both ways: the cores drive their
        # bus from logic, not flip-flops, and the slaves decode their request from it (on
        # the iCE40 the direct path was 30 ns). An access takes two cycles more. The core
        # drops cyc the cycle after its ack: no access starts while the ack is high.
        r_adr, r_dat, r_sel, r_we, r_cyc = Signal(32), Signal(32), Signal(4), Signal(), Signal()
        with m.If(cyc & ~r_cyc & ~ack):
            m.d.sync += [r_adr.eq(adr), r_dat.eq(dat_w), r_sel.eq(sel), r_we.eq(we), r_cyc.eq(1)]
        region = r_adr[30:32]
        is_ram, is_dtoa, is_soc, is_none = (r_cyc & (region == r) for r in range(4))

        # RAM: answers on the cycle after the request, with the word read then.
        words = self.ram_bytes // 4
        m.submodules.ram = ram = memory.Memory(shape=32, depth=words, init=self.image + [0] * (words - len(self.image)))
        rd, wr = ram.read_port(), ram.write_port(granularity=8)
        ram_ack = Signal()
        m.d.comb += [rd.addr.eq(r_adr[2:]), wr.addr.eq(r_adr[2:]), wr.data.eq(r_dat),
                     wr.en.eq(Mux(is_ram & r_we & ~ram_ack, r_sel, 0))]
        m.d.sync += ram_ack.eq(is_ram & ~ram_ack)

        # The peripheral: its own three-stage answer, ack or err.
        m.submodules.peripheral = per = self.peripheral
        m.d.comb += [per.rx.eq(self.rx), per.trigger.eq(self.trigger),
                     per.bus.adr.eq(r_adr[2:]), per.bus.dat_w.eq(r_dat), per.bus.sel.eq(r_sel),
                     per.bus.we.eq(r_we), per.bus.cyc.eq(is_dtoa), per.bus.stb.eq(is_dtoa)]

        # The SoC's registers, and an unmapped address: answered on the next cycle.
        m.submodules.uart = uart = UartTx(self.divisor)
        local_ack, bus_error, local_data = Signal(), Signal(), Signal(32)
        reg = r_adr[2:4]
        first = ~local_ack
        m.d.sync += local_ack.eq((is_soc | is_none) & first)
        m.d.comb += [self.tx.eq(uart.tx), uart.data.eq(r_dat[:8]), uart.start.eq(is_soc & r_we & first & (reg == 0))]
        with m.If(is_soc & ~r_we & first):
            m.d.sync += local_data.eq(Mux(reg == 0, ~uart.ready, Mux(reg == 1, bus_error, 0)))
        with m.If(is_soc & r_we & first & (reg == 2)):
            m.d.sync += self.leds.eq(r_dat[:2])
        # The latch: set by an ERR (or an unmapped access), cleared by its own read; a
        # set in the cycle of that read wins.
        with m.If(per.bus.err | (is_none & first)):
            m.d.sync += bus_error.eq(1)
        with m.Elif(is_soc & ~r_we & local_ack & (reg == 1)):
            m.d.sync += bus_error.eq(0)

        # The answer, registered to the core; the request ends with it.
        answered = ram_ack | per.bus.ack | per.bus.err | local_ack
        m.d.sync += ack.eq(r_cyc & answered)
        with m.If(r_cyc & answered):
            m.d.sync += [r_cyc.eq(0), dat_r.eq(Mux(ram_ack, rd.data, Mux(local_ack, local_data, per.bus.dat_r)))]
        return m
