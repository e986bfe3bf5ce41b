"""The peripheral: receive path and register file behind one Wishbone slave, with an interrupt."""

from amaranth import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from hdl.receive_path import ReceivePath
from .regfile import RegisterFile
from .regmap import RegisterMap
from .wishbone import WishboneSignature


__all__ = ["Peripheral"]


class Peripheral(wiring.Component):
    """Comparator pins and a trigger in; registers, the measure ring and an interrupt out.

    Parameters
    ----------
    regmap : RegisterMap
        Register map (it carries the receive-path parameters and the ring depth).
    timestamp_init : int
        Reset value of the timestamp counter (to test wrap-around).

    Members
    -------
    rx : In(channels)
        Comparator outputs, asynchronous.
    trigger : In(1)
        RF trigger for TOA mode, asynchronous.
    bus : In(WishboneSignature)
        Wishbone B4 classic slave; see :class:`RegisterFile` for its timing.
    irq : Out(1)
        High while an enabled interrupt is pending.
    """

    def __init__(self, regmap=RegisterMap(), *, timestamp_init=0):
        if not isinstance(regmap, RegisterMap):
            raise TypeError(f"regmap must be a RegisterMap, not {regmap!r}")
        self.regmap = regmap
        self.receive = ReceivePath(regmap.params, timestamp_init=timestamp_init)
        self.regfile = RegisterFile(regmap)
        super().__init__({
            "rx":      In(regmap.params.channels),
            "trigger": In(1),
            "bus":     In(WishboneSignature(regmap.addr_width)),
            "irq":     Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.receive = rp = self.receive
        m.submodules.regfile = rf = self.regfile
        m.d.comb += [rp.rx.eq(self.rx), rp.trigger.eq(self.trigger), self.irq.eq(rf.irq),
                     rp.settings.eq(rf.settings),
                     rf.timestamp.eq(rp.timestamp), rf.open.eq(rp.open), rf.guarding.eq(rp.guarding)]
        wiring.connect(m, rp.measure, rf.measure)
        wiring.connect(m, wiring.flipped(self.bus), rf.bus)
        return m
