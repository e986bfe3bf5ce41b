"""The soft-CPU model: a Wishbone bus master for Amaranth testbenches and the firmware that
polls the peripheral, reads records consistently and converts cycles to seconds."""

from dataclasses import dataclass

import numpy as np

from .regmap import ID_WORD, VERSION, RecordLayout, RegisterMap


__all__ = ["BusError", "WishboneMaster", "Record", "SoftCPU"]


class BusError(Exception):
    """A bus access ended with ERR."""

    def __init__(self, address, write, value=None):
        self.address, self.write, self.value = address, write, value
        what = f"write of {value:#x} to" if write else "read of"
        super().__init__(f"bus error on {what} address {address:#06x}")


class WishboneMaster:
    """Wishbone B4 classic master driven from an Amaranth 0.5 async testbench.

    Each access takes real bus cycles: the master raises ``cyc``/``stb`` and waits for
    ``ack`` or ``err``; ``cycles`` counts every clock cycle spent in accesses.

    Parameters
    ----------
    ctx : SimulatorContext
    bus : the master-side view of a :class:`~soc.wishbone.WishboneSignature`
    irq : Value or None
        Interrupt line, for :meth:`wait_irq`.
    """

    def __init__(self, ctx, bus, irq=None):
        self.ctx, self.bus, self.irq = ctx, bus, irq
        self.cycles = 0      # cycles spent in bus accesses
        self.now = 0         # cycles since this master was made (the start of the simulation)

    async def _access(self, address, write, value=0):
        if address % 4:
            raise ValueError(f"bus address must be word-aligned, not {address:#x}")
        ctx, bus = self.ctx, self.bus
        ctx.set(bus.adr, address // 4)
        ctx.set(bus.we, write)
        ctx.set(bus.dat_w, value)
        ctx.set(bus.sel, 0b1111)
        ctx.set(bus.cyc, 1)
        ctx.set(bus.stb, 1)
        while True:
            await ctx.tick()
            self.cycles += 1
            self.now += 1
            if ctx.get(bus.ack) or ctx.get(bus.err):
                break
        error, data = ctx.get(bus.err), ctx.get(bus.dat_r)
        ctx.set(bus.cyc, 0)
        ctx.set(bus.stb, 0)
        if error:
            raise BusError(address, write, value if write else None)
        return data

    async def read(self, address):
        """Read the word at byte ``address``."""
        return await self._access(address, False)

    async def write(self, address, value):
        """Write ``value`` to the word at byte ``address``."""
        await self._access(address, True, value & 0xFFFF_FFFF)

    async def idle(self, cycles=1):
        """Spend ``cycles`` cycles off the bus (the firmware doing something else)."""
        if cycles > 0:
            await self.ctx.tick().repeat(cycles)
            self.now += cycles

    async def wait_irq(self, until=None):
        """Wait until the interrupt line is high, or until cycle ``until``; return whether
        the interrupt is high."""
        if self.irq is None:
            raise RuntimeError("this bus master has no interrupt line")
        while not self.ctx.get(self.irq) and (until is None or self.now < until):
            await self.ctx.tick()
            self.now += 1
        return bool(self.ctx.get(self.irq))


@dataclass(frozen=True)
class Record:
    """A measure as the firmware read it. Times in cycles as stored; seconds derived.

    Attributes
    ----------
    seq : int
    valid : int
        Bit mask of the registered channels.
    first : int
    mode : str
        ``"dtoa"`` or ``"toa"``.
    flags : tuple of str
        Set flags among ``timeout``, ``rejected``, ``incomplete``, ``saturated``, ``overflow``.
    t_first_cyc : int
        Timestamp of the first arrival (32 bits, wrapping).
    arrivals_cyc : tuple of int or None
        Per channel, later minus reference (channel 0 in DTOA mode, the trigger in TOA mode);
        None for a missing channel.
    pulses : tuple of int
    clk_freq : float
        Hz, from the CLK_FREQ register.
    """

    seq: int
    valid: int
    first: int
    mode: str
    flags: tuple
    t_first_cyc: int
    arrivals_cyc: tuple
    pulses: tuple
    clk_freq: float

    @property
    def arrivals_s(self):
        """ndarray, shape (channels,), seconds; NaN where a channel is missing."""
        return np.array([np.nan if a is None else a / self.clk_freq for a in self.arrivals_cyc])

    @property
    def t_first_s(self):
        return self.t_first_cyc / self.clk_freq

    def as_dict(self):
        return {
            "seq": self.seq, "first": self.first, "mode": self.mode,
            "arrivals_s": [None if a is None else a / self.clk_freq for a in self.arrivals_cyc],
            "arrivals_cyc": list(self.arrivals_cyc), "pulses": list(self.pulses),
            "flags": list(self.flags), "t_first_s": self.t_first_s,
        }


def _signed32(word):
    return word - (1 << 32) if word & (1 << 31) else word


class SoftCPU:
    """The firmware: boot, configure, then poll (or wait for the interrupt) and read records.

    Every address comes from the :class:`RegisterMap`. ``bus`` is any transport with
    ``async read(address)``, ``async write(address, value)``, a ``cycles`` counter and
    ``async wait_irq()`` (a :class:`WishboneMaster` in simulation).

    A record is read consistently: its sequence word is checked, its words are read, and
    the read is committed by writing its sequence number to ``ACK``; a commit that ends in
    ERR means the record was overwritten meanwhile (the peripheral counted it in
    ``OVERFLOWS``) and the words read are discarded.

    Attributes
    ----------
    records_read : int
    lost_seen : int
        Records the firmware found overwritten (also counted by the peripheral).
    bus_cycles_per_record : float
        Bus cycles spent per record read, polling included.
    """

    def __init__(self, bus, regmap=RegisterMap()):
        self.bus, self.map = bus, regmap
        self.layout = RecordLayout(regmap.params.channels)
        self.last_seq = 0
        self.records_read = 0
        self.lost_seen = 0
        self.clk_freq = None
        self.channels = None

    async def read_reg(self, name):
        return await self.bus.read(self.map.address(name))

    async def write_reg(self, name, value):
        await self.bus.write(self.map.address(name), value)

    async def boot(self):
        """Check the identification and read the capabilities; return them as a dict."""
        ident = await self.read_reg("ID")
        if ident != ID_WORD:
            raise RuntimeError(f"no DTOA peripheral: ID reads {ident:#010x}, not {ID_WORD:#010x}")
        version = await self.read_reg("VERSION")
        if version >> 16 != VERSION[0]:
            raise RuntimeError(f"register map version {version >> 16}.{version & 0xFFFF} "
                               f"is not {VERSION[0]}.x")
        self.channels = await self.read_reg("CHANNELS")
        self.clk_freq = float(await self.read_reg("CLK_FREQ"))
        ring = await self.read_reg("RING")
        depth, stride = ring & 0xFFFF, ring >> 16
        if (self.channels, depth, stride) != (self.map.params.channels, self.map.ring_depth,
                                              self.layout.stride * 4):
            raise RuntimeError(f"peripheral has {self.channels} channels and a {depth}-record ring "
                               f"of stride {stride}, the register map says otherwise")
        self.last_seq = await self.read_reg("ACK")
        return {"channels": self.channels, "clk_freq": self.clk_freq, "ring_depth": depth}

    async def configure(self, settings=None, **registers):
        """Write the settings: a :class:`hdl.settings.Settings` in seconds (converted for this
        peripheral's clock, and refused with ``ValueError`` if the hardware cannot hold a
        value), then registers by name in their own unit (``window=...``, ``ctrl=...``)."""
        if settings is not None:
            for name, value in settings.cycles(self.map.params).items():
                await self.write_reg(self.map.setting_location(name)[0], value)
        for name, value in registers.items():
            await self.write_reg(name.upper(), value)

    async def read_record(self, seq):
        """Read record ``seq``; return a Record, or None if it was overwritten."""
        lay, rm = self.layout, self.map
        words = []
        for w in range(lay.words):
            words.append(await self.bus.read(rm.record_address(seq, w)))
        if words[lay.SEQ] != seq:
            return None
        try:
            await self.write_reg("ACK", seq)
        except BusError:
            return None
        return self._decode(words)

    def _decode(self, words):
        lay = self.layout
        flag_word = words[lay.FLAGS]

        def flag(name):
            offset, width, _ = lay.FLAG_FIELDS[name]
            return (flag_word >> offset) & ((1 << width) - 1)

        valid = flag("VALID")
        n = self.map.params.channels
        arrivals = tuple(_signed32(words[lay.DELAY0 + k]) if valid >> k & 1 else None for k in range(n))
        pulses = tuple((words[lay.pulses0 + k // 4] >> (8 * (k % 4))) & 0xFF for k in range(n))
        return Record(
            seq=words[lay.SEQ], valid=valid, first=flag("FIRST"),
            mode="toa" if flag("MODE") else "dtoa",
            flags=tuple(name.lower() for name in ("TIMEOUT", "REJECTED", "INCOMPLETE", "SATURATED", "OVERFLOW")
                        if flag(name)),
            t_first_cyc=words[lay.T_FIRST], arrivals_cyc=arrivals, pulses=pulses,
            clk_freq=self.clk_freq)

    async def poll(self):
        """Read every record newer than the last one read; return them in order."""
        newest = await self.read_reg("SEQ")
        out = []
        seq = self.last_seq + 1
        depth = self.map.ring_depth
        while (newest - seq) & 0xFFFF_FFFF < 1 << 31:  # seq <= newest, modulo 2**32
            if (newest - seq) & 0xFFFF_FFFF >= depth:
                # Already overwritten: skip to the oldest record still in the ring.
                skipped = ((newest - depth + 1) - seq) & 0xFFFF_FFFF
                self.lost_seen += skipped
                seq = (newest - depth + 1) & 0xFFFF_FFFF
                continue
            record = await self.read_record(seq)
            if record is None:
                self.lost_seen += 1
            else:
                out.append(record)
                self.records_read += 1
            self.last_seq = seq
            seq = (seq + 1) & 0xFFFF_FFFF
        return out

    async def run(self, handler, *, records=None, use_irq=False, poll_gap=8):
        """The firmware loop: wait for records (by polling SEQ every ``poll_gap`` cycles, or
        on the interrupt), read them and pass each to ``handler``. Stops after ``records``
        records if given."""
        if use_irq:
            await self.write_reg("CTRL", (await self.read_reg("CTRL")) | 0b100)
        done = 0
        while records is None or done < records:
            if use_irq:
                await self.bus.wait_irq()
                await self.write_reg("STATUS", 1 << 24)  # clear IRQ_PENDING before reading
            batch = await self.poll()
            for record in batch:
                handler(record)
            done += len(batch)
            if not batch and not use_irq:
                await self.bus.idle(poll_gap)

    @property
    def bus_cycles_per_record(self):
        return self.bus.cycles / self.records_read if self.records_read else float("nan")
