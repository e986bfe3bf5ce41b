"""The board tops: the receiver (comparator inputs, the peripheral behind the UART bridge,
status LEDs) and the beacon (transmitter outputs), on an amaranth-boards platform."""

from amaranth import ClockDomain, Elaboratable, Instance, Module, Signal
from amaranth.build import Attrs, Pins, Resource
from amaranth.lib import io

from hdl.beacon import BeaconSequencer
from hdl.params import ReceiveParams
from soc.receiver import ReceiverCore
from soc.regmap import RegisterMap


__all__ = ["ReceiverTop", "SocTop", "BeaconTop", "beacon_sequencer", "platform_for", "pll_dividers"]


def _attrs(board):
    return Attrs(IO_STANDARD=board.iostandard) if board.iostandard.startswith("SB") else Attrs(IOSTANDARD=board.iostandard)


def _resources(board, kind):
    res = []
    if kind in ("receiver", "soc"):
        for k, (c, n, p) in enumerate(board.comparators):
            res.append(Resource("comparator", k, Pins(p, dir="i", conn=(c, n)), _attrs(board)))
        c, n, p = board.trigger
        res.append(Resource("rf_trigger", 0, Pins(p, dir="i", conn=(c, n)), _attrs(board)))
        if board.uart is not None:
            (c, n, tx), (_, _, rx) = board.uart
            res.append(Resource("host_uart", 0, Pins(tx, dir="o", conn=(c, n)), _attrs(board)))
            res.append(Resource("host_uart", 1, Pins(rx, dir="i", conn=(c, n)), _attrs(board)))
        for k, (c, n, p) in enumerate(board.leds or ()):
            res.append(Resource("status_led", k, Pins(p, dir="o", conn=(c, n)), _attrs(board)))
    else:
        for k, (c, n, p) in enumerate(board.transmitters):
            res.append(Resource("transmitter", k, Pins(p, dir="o", conn=(c, n)), _attrs(board)))
    return res


def pll_dividers(freq):
    """iCE40 ``SB_PLL40`` dividers for ``freq`` from the 12 MHz pad: DIVR 0 (a 12 MHz
    phase detector), DIVF and DIVQ with the VCO (12 MHz × (DIVF + 1)) in 533–1066 MHz and
    the output ``VCO / 2**DIVQ`` exactly ``freq``, which must be in the PLL's 16–275 MHz
    (Lattice's iCE40 sysCLOCK PLL Design and Usage Guide)."""
    if not 16e6 <= freq <= 275e6:
        raise ValueError(f"the iCE40 PLL's output is 16 to 275 MHz, not {freq / 1e6:g} MHz")
    for divq in range(1, 7):
        for divf in range(128):
            vco = 12e6 * (divf + 1)
            if 533e6 <= vco <= 1066e6 and abs(vco / 2 ** divq - freq) < 1:
                return divf, divq
    raise ValueError(f"the iCE40 PLL cannot make exactly {freq / 1e6:g} MHz from 12 MHz")


class _ClockFromPLL(Elaboratable):
    """iCE40: the 12 MHz pad straight into SB_PLL40_PAD, out at ``freq`` (52.5 MHz: DIVR 0,
    DIVF 69, DIVQ 4, a 840 MHz VCO), held in reset until the PLL locks."""

    def __init__(self, domain, freq):
        self.domain = domain
        self.divf, self.divq = pll_dividers(freq)

    def elaborate(self, platform):
        m = Module()
        pad = platform.request(platform.default_clk, dir="-")
        sync = self.domain
        lock = Signal()
        m.submodules.pll = Instance("SB_PLL40_PAD", p_FEEDBACK_PATH="SIMPLE", p_DIVR=0, p_DIVF=self.divf,
                                    p_DIVQ=self.divq, p_FILTER_RANGE=1, i_PACKAGEPIN=pad.io, i_RESETB=1,
                                    i_BYPASS=0, o_PLLOUTGLOBAL=sync.clk, o_LOCK=lock)
        m.d.comb += sync.rst.eq(~lock)
        # No add_clock_constraint here: nextpnr derives the constraint from the PLL's
        # dividers (52.52 MHz for 52.5), and one on the sync clock would name a net the
        # netlist does not have (nextpnr warns and ignores it).
        return m


def _clocking(m, board, freq=None):
    """The sync domain from the PLL where the board needs one (else the platform's clock),
    at ``freq`` (default the board's ``clk_freq``)."""
    if board.pll:
        m.domains.sync = sync = ClockDomain("sync")
        m.submodules.clocking = _ClockFromPLL(sync, freq or board.clk_freq)


def _input(m, platform, name, number):
    buf = io.Buffer("i", platform.request(name, number, dir="-"))
    m.submodules[f"{name}_{number}"] = buf
    return buf.i


def _output(m, platform, name, number, value):
    buf = io.Buffer("o", platform.request(name, number, dir="-"))
    m.submodules[f"{name}_{number}"] = buf
    m.d.comb += buf.o.eq(value)


def _front(m, platform, board, rx, trigger):
    """The comparator pins into ``rx``, the RF trigger pin into ``trigger``."""
    for k in range(len(board.comparators)):
        m.d.comb += rx[k].eq(_input(m, platform, "comparator", k))
    m.d.comb += trigger.eq(_input(m, platform, "rf_trigger", 0))


def _uart(m, platform, board, tx, rx=None):
    """``tx`` (and ``rx``, if given) on the board's UART resource, or on its header pins."""
    if board.uart is None:
        uart = platform.request("uart", 0, dir={"tx": "-", "rx": "-"})
        m.submodules.uart_tx = out = io.Buffer("o", uart.tx)
        m.d.comb += out.o.eq(tx)
        if rx is not None:
            m.submodules.uart_rx = pin = io.Buffer("i", uart.rx)
            m.d.comb += rx.eq(pin.i)
    else:
        _output(m, platform, "host_uart", 0, tx)
        if rx is not None:
            m.d.comb += rx.eq(_input(m, platform, "host_uart", 1))


def _leds(m, platform, board, leds):
    """As many bits of ``leds`` as the board has status LEDs (its own LED resources where
    the catalog names none)."""
    if board.leds is None:
        names = [("led", k) for k in range(min(len(leds), len([r for r in platform.resources if r[0] == "led"])))]
    else:
        names = [("status_led", k) for k in range(min(len(leds), len(board.leds)))]
    for k, (name, number) in enumerate(names):
        _output(m, platform, name, number, leds[k])


class ReceiverTop(Elaboratable):
    """Comparator inputs on a header, the peripheral behind the UART bridge, status LEDs."""

    def __init__(self, board, *, baud=115200, edge_pulses=None, clk_freq=None, structure="checkers"):
        self._MustUse__silence = True                     # until it is whole: no warning if refused
        self.board = board
        edge_pulses = board.edge_pulses if edge_pulses is None else edge_pulses
        self.clk_freq = board.clk_freq if clk_freq is None else clk_freq
        self.core = ReceiverCore(RegisterMap(ReceiveParams(clk_freq=self.clk_freq, channels=len(board.comparators),
                                                           edge_pulses=edge_pulses)), baud=baud,
                                 structure=structure, engine_ram=board.engine_ram)
        self._MustUse__silence = False

    def elaborate(self, platform):
        m = Module()
        _clocking(m, self.board, self.clk_freq)
        m.submodules.core = core = self.core
        _front(m, platform, self.board, core.rx, core.trigger)
        _uart(m, platform, self.board, core.uart_tx, core.uart_rx)
        _leds(m, platform, self.board, core.leds)
        return m


class SocTop(Elaboratable):
    """Comparator inputs on a header, the SoC (:class:`soc.soc.Soc`: a RISC-V core running
    the C firmware beside the peripheral) with its UART's transmit line and two LEDs.

    Parameters
    ----------
    board : boards.catalog.Board
    soc : soc.soc.Soc
        For the board's SoC clock (``soc_clk_freq``, else ``clk_freq``: the PLL is set
        from the SoC's register map), its firmware built for the same register map.
    """

    def __init__(self, board, soc):
        self.board, self.soc = board, soc

    def elaborate(self, platform):
        from soc.soc import cpu_sources

        m = Module()
        _clocking(m, self.board, self.soc.regmap.params.clk_freq)
        m.submodules.soc = soc = self.soc
        for path in cpu_sources(soc.cpu):
            platform.add_file(path.name, path.read_text())
        _front(m, platform, self.board, soc.rx, soc.trigger)
        _uart(m, platform, self.board, soc.tx)
        _leds(m, platform, self.board, soc.leds)
        return m


def beacon_sequencer(clk_freq, *, pulses=(8, 12), slot_s=0.1):
    """The beacon's sequencer for a ``clk_freq`` clock: the 40 kHz carrier and a slot of
    ``slot_s`` seconds in cycles, converted where every other duration is."""
    params = ReceiveParams(clk_freq=clk_freq)
    return BeaconSequencer(transmitters=len(pulses), carrier_cyc=params.carrier_cyc,
                           slot_cyc=params.cycles(slot_s, "beacon slot", width=32), pulses=pulses)


class BeaconTop(Elaboratable):
    """Two transmitter outputs and the driver enable on a header: trains of 8 and 12 pulses
    in turn every 100 ms."""

    def __init__(self, board, *, pulses=(8, 12), slot_s=0.1):
        self.board = board
        self.sequencer = beacon_sequencer(board.clk_freq, pulses=pulses, slot_s=slot_s)

    def elaborate(self, platform):
        m = Module()
        _clocking(m, self.board)
        m.submodules.sequencer = seq = self.sequencer
        for k in range(seq.transmitters):
            _output(m, platform, "transmitter", k, seq.tx[k])
        _output(m, platform, "transmitter", seq.transmitters, seq.driver_en)
        return m


def platform_for(board, kind):
    """The board's platform with the resources of a ``"receiver"`` (or ``"soc"``) or
    ``"beacon"`` top."""
    platform = board.platform_class()()
    platform.add_resources(_resources(board, kind))
    return platform
