"""The beacon sequencer of the ceiling FPGA (seed 002 §4): trains of 40 kHz pulses on each
transmitter output in turn, on a fixed schedule."""

from amaranth import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out


__all__ = ["BeaconSequencer"]


class BeaconSequencer(wiring.Component):
    """Fire ``pulses[k]`` carrier periods on output ``k``, one transmitter per slot.

    Slot ``s`` starts at cycle ``s * slot_cyc`` and belongs to transmitter ``s % n``. In its
    slot, a transmitter's output is a square wave of period ``carrier_cyc`` (high for the
    first ``carrier_cyc // 2`` cycles of each period) for ``pulses[k]`` periods, starting at
    the slot's first cycle; ``driver_en`` (the 3.3 V → 20 V drivers) is high from the slot's
    first cycle until the train's last period ends, and ``active`` tells which transmitter
    fires. Outputs are registered: they change one cycle after the counters that set them.

    Parameters
    ----------
    transmitters : int
        Number of outputs, at least 1.
    carrier_cyc : int
        Carrier period, cycles (1250 at 50 MHz for 40 kHz).
    slot_cyc : int
        Time from one train's start to the next one's, cycles (100 ms: 5 000 000 at 50 MHz).
    pulses : sequence of int
        Train length per transmitter, so that receivers tell them apart by burst length.

    Members
    -------
    enable : In(1)
        Run; when low the outputs are low and the schedule restarts from slot 0.
    tx : Out(transmitters)
    driver_en : Out(1)
    active : Out(range(transmitters))
    """

    def __init__(self, *, transmitters=2, carrier_cyc=1250, slot_cyc=5_000_000, pulses=(8, 12)):
        if not isinstance(transmitters, int) or transmitters < 1:
            raise ValueError(f"transmitter count must be a positive integer, not {transmitters!r}")
        pulses = tuple(pulses)
        if len(pulses) != transmitters or any(not isinstance(p, int) or p < 1 for p in pulses):
            raise ValueError(f"need one positive pulse count per transmitter, not {pulses!r}")
        if not isinstance(carrier_cyc, int) or carrier_cyc < 2:
            raise ValueError(f"carrier period must be at least 2 cycles, not {carrier_cyc!r}")
        if not isinstance(slot_cyc, int) or slot_cyc < max(pulses) * carrier_cyc:
            raise ValueError(f"slot of {slot_cyc!r} cycles is shorter than the longest train "
                             f"({max(pulses) * carrier_cyc} cycles)")
        self.transmitters, self.carrier_cyc, self.slot_cyc, self.pulses = transmitters, carrier_cyc, slot_cyc, pulses
        super().__init__({
            "enable":    In(1, init=1),
            "tx":        Out(transmitters),
            "driver_en": Out(1),
            "active":    Out(range(transmitters)),
        })

    def elaborate(self, platform):
        m = Module()
        slot_time = Signal(range(self.slot_cyc))
        phase = Signal(range(self.carrier_cyc))
        count = Signal(range(max(self.pulses) + 1))      # carrier periods done in this slot
        slot = Signal(range(self.transmitters))
        # The counters' terminal counts, from flip-flops of their own (for timing): each is
        # set the cycle before its counter reaches the end (neither period is below 2).
        slot_end, phase_end = Signal(), Signal()
        restart = ~self.enable | slot_end
        m.d.sync += [slot_end.eq(~restart & (slot_time == self.slot_cyc - 2)),
                     phase_end.eq(~restart & ~phase_end & (phase == self.carrier_cyc - 2))]
        with m.If(~self.enable):
            m.d.sync += [slot_time.eq(0), phase.eq(0), count.eq(0), slot.eq(0),
                         self.tx.eq(0), self.driver_en.eq(0)]
        with m.Else():
            m.d.sync += slot_time.eq(slot_time + 1)
            with m.If(phase_end):
                m.d.sync += phase.eq(0)
                with m.If(count != max(self.pulses)):        # stops once every train is over
                    m.d.sync += count.eq(count + 1)
            with m.Else():
                m.d.sync += phase.eq(phase + 1)
            with m.If(slot_end):
                m.d.sync += [slot_time.eq(0), phase.eq(0), count.eq(0)]
                with m.If(slot == self.transmitters - 1):
                    m.d.sync += slot.eq(0)
                with m.Else():
                    m.d.sync += slot.eq(slot + 1)
            limit = Signal.like(count)
            with m.Switch(slot):
                for k, p in enumerate(self.pulses):
                    with m.Case(k):
                        m.d.comb += limit.eq(p)
            firing = count < limit
            high = phase < self.carrier_cyc // 2
            m.d.sync += [
                self.tx.eq(0),
                self.driver_en.eq(firing),
                self.active.eq(slot),
            ]
            with m.If(firing & high):
                m.d.sync += self.tx.bit_select(slot, 1).eq(1)
        return m
