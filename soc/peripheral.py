"""The peripheral: receive path and register file behind one Wishbone slave, with an interrupt."""

from amaranth import Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from hdl.receive_path import ReceivePath
from .regfile import RegisterFile
from .regmap import RegisterMap
from .wishbone import WishboneSignature


__all__ = ["Peripheral", "FF_SETTLE"]

#: Fast-forward: cycles without activity after which the state has settled. The longest
#: chain that activity starts and that is not itself activity is well below it: a setting
#: written on the bus reaches its register with the answer, then a local copy and the
#: values derived from it (three cycles more); a checker's silence, its end-of-train
#: strobe and the capture unit's arming take four; the ring's last word, the interrupt
#: and the FILL compare two.
FF_SETTLE = 32


class Peripheral(wiring.Component):
    """Comparator pins and a trigger in; registers, the measure ring and an interrupt out.

    Parameters
    ----------
    regmap : RegisterMap
        Register map (it carries the receive-path parameters and the ring depth).
    timestamp_init : int
        Reset value of the timestamp counter (to test wrap-around).
    fast_forward : bool
        Simulation only (the Verilator backend): add the ``ff_*`` ports below, with which a
        simulation jumps over the cycles in which only counters change. Never built for a
        board.
    structure : "checkers" or "engine"
        The receive path's (:class:`hdl.receive_path.ReceivePath`): one US checker per
        channel (default), or the shared train engine with the capture unit on a delayed
        timeline (the same records, published ``receive.delay`` cycles later).
    engine_ram : "lut" or "block"
        The engine's state memory (the receive path's ``engine_ram``).

    Fast-forward. *Activity* is any of: an input (``rx``, ``trigger``) differs from the
    last cycle's; the bus is in a cycle; a checker is counting (a high run pending, or its
    silence count not yet saturated); the capture unit is between idle and its guard time
    or near the guard's end; the ring is writing or holds a record to write, or a measure
    is presented. After :data:`FF_SETTLE` cycles without activity every pipeline that
    activity starts has drained, and as long as there is none, the only state that changes
    is a set of counters that step by one a cycle: the timestamp, the guard timer, the
    trigger's timestamp and (idle in TOA mode) the anchor. So the next ``k`` cycles are
    known without simulating them while the inputs stay steady and ``k <= ff_span + 1``;
    ``ff_skip`` makes one clock edge stand for them. ``tests/test_fast_forward.py`` checks
    that records and register reads are the same with and without.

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
    ff_quiet : Out(1)
        (``fast_forward``) No activity now, nor in the last :data:`FF_SETTLE` cycles.
    ff_span : Out(32)
        (``fast_forward``) The most cycles a skip may leave out now.
    ff_skip : In(32)
        (``fast_forward``) This clock edge stands for ``1 + ff_skip`` cycles (with the
        inputs as they are). Nonzero only while ``ff_quiet`` and at most ``ff_span``.
    """

    def __init__(self, regmap=RegisterMap(), *, timestamp_init=0, fast_forward=False, structure="checkers",
                 engine_ram="lut"):
        if not isinstance(regmap, RegisterMap):
            raise TypeError(f"regmap must be a RegisterMap, not {regmap!r}")
        self.regmap = regmap
        self.fast_forward = fast_forward
        self.receive = ReceivePath(regmap.params, timestamp_init=timestamp_init, fast_forward=fast_forward,
                                   structure=structure, engine_ram=engine_ram)
        self.regfile = RegisterFile(regmap)
        super().__init__({
            **({"ff_quiet": Out(1), "ff_span": Out(32), "ff_skip": In(32)} if fast_forward else {}),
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
        if self.fast_forward:
            rx_prev, trigger_prev = Signal.like(self.rx), Signal()
            still = Signal(range(FF_SETTLE + 1))        # cycles without activity, saturating
            ring = rf.ring
            activity = ((self.rx != rx_prev) | (self.trigger != trigger_prev) | self.bus.cyc | self.bus.stb |
                        ~rp.settled | ring.busy | ring.deferred | rp.measure.done)
            m.d.sync += [rx_prev.eq(self.rx), trigger_prev.eq(self.trigger),
                         still.eq(Mux(activity, 0, Mux(still == FF_SETTLE, FF_SETTLE, still + 1)))]
            m.d.comb += [self.ff_quiet.eq((still == FF_SETTLE) & ~activity), self.ff_span.eq(rp.span),
                         rp.skip.eq(self.ff_skip)]
        return m
