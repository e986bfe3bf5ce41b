"""The register map: one description from which the register file, the soft-CPU model's
addresses and every export (Markdown, JSON, C, SVD) are made. No address is written elsewhere."""

import enum
from dataclasses import dataclass, field as dc_field

from hdl.edge_store import edge_block
from hdl.params import ReceiveParams
from hdl.settings import SETTINGS


__all__ = ["Access", "Field", "Register", "RecordLayout", "RegisterMap", "ID_WORD", "VERSION"]


#: Identification word: ASCII "DTOA".
ID_WORD = 0x44544F41
#: Register-map version, major.minor; the major number changes when an address moves.
VERSION = (2, 0)


class Access(enum.Enum):
    """Access type of a field, as amaranth-soc names them."""
    R = "r"        #: read-only; writes to a register made only of R fields get ERR
    RW = "rw"      #: read-write; writes outside [minimum, maximum] are rejected
    RW1C = "rw1c"  #: read, write one to clear (sticky event bits)
    W = "w"        #: write-only strobe; reads as 0


@dataclass(frozen=True)
class Field:
    """A field of a register.

    Parameters
    ----------
    name : str
    offset, width : int
        Bit position and width.
    access : Access
    reset : int
        Value after reset.
    doc : str
        What it means, with its unit.
    minimum, maximum : int or None
        Accepted range of an RW field (default: anything that fits ``width``).
    """

    name: str
    offset: int
    width: int
    access: Access
    reset: int = 0
    doc: str = ""
    minimum: int = 0
    maximum: int | None = None

    def __post_init__(self):
        if self.maximum is None:
            object.__setattr__(self, "maximum", (1 << self.width) - 1)
        if not (0 <= self.offset and 1 <= self.width and self.offset + self.width <= 32):
            raise ValueError(f"field {self.name!r} (bits {self.offset} to {self.offset + self.width - 1}) "
                             f"does not fit a 32-bit register")
        if not self.minimum <= self.reset <= self.maximum:
            raise ValueError(f"field {self.name!r}: reset value {self.reset} outside "
                             f"[{self.minimum}, {self.maximum}]")

    @property
    def mask(self):
        return ((1 << self.width) - 1) << self.offset


@dataclass(frozen=True)
class Register:
    """A 32-bit register at a byte address."""

    name: str
    address: int
    fields: tuple
    doc: str = ""

    @property
    def reset(self):
        return sum(f.reset << f.offset for f in self.fields if f.access is not Access.W)

    @property
    def writable(self):
        return any(f.access is not Access.R for f in self.fields)

    @property
    def access(self):
        kinds = {f.access for f in self.fields}
        if kinds == {Access.R}:
            return "r"
        if kinds == {Access.W}:
            return "w"
        return "rw"

    def field(self, name):
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"register {self.name} has no field {name!r}")


@dataclass(frozen=True)
class RecordLayout:
    """Layout of one measure record in the RAM ring, in 32-bit words.

    Word 0 is the record's sequence number, word 1 its flags, word 2 the first-arrival
    timestamp, then one signed arrival difference per channel, then the pulse counts,
    four 8-bit counts per word (channel k in byte k % 4 of word k // 4). With
    ``edge_pulses``, the capture unit's edge store follows from word ``edges0`` (the head
    rounded up to a multiple of 8): for each channel ``edge_block`` words of pulse edges,
    ``rise | fall << 16``, then from ``centre0`` one centre word per channel, ``sum | count
    << 24`` (see :class:`hdl.capture.MeasureSignature`).
    """

    channels: int
    edge_pulses: int = 0

    SEQ = 0
    FLAGS = 1
    T_FIRST = 2
    DELAY0 = 3

    #: Bits of the FLAGS word: name -> (offset, width, meaning).
    FLAG_FIELDS = {
        "VALID":      (0, 16, "bit k set: channel k was registered"),
        "FIRST":      (16, 4, "index of the channel that heard the burst first"),
        "TIMEOUT":    (20, 1, "the window closed with channels missing"),
        "REJECTED":   (21, 1, "an arrival lay more than the window from the opening one (TOA: before the trigger)"),
        "INCOMPLETE": (22, 1, "a burst had not ended when the guard ran out; its pulse count is partial"),
        "SATURATED":  (23, 1, "a pulse count saturated"),
        "MODE":       (24, 1, "0 DTOA (differences to channel 0), 1 TOA (to the trigger)"),
        "OVERFLOW":   (25, 1, "writing this record overwrote an unread one"),
    }
    #: Bits of an edge word and of a centre word (with ``edge_pulses``): name -> (offset,
    #: width, meaning), as the capture unit's edge store writes them.
    EDGE_FIELDS = {
        "RISE": (0, 16, "the pulse's rising edge, cycles after the channel's first"),
        "FALL": (16, 16, "its falling edge, cycles after the channel's first rising edge"),
    }
    CENTRE_FIELDS = {
        "SUM":   (0, 24, "sum of the rising and falling edges of the timed pulses, cycles"),
        "COUNT": (24, 4, "pulses timed"),
    }

    @staticmethod
    def field(word, fields, name):
        """Field ``name`` of ``word`` by one of the tables above."""
        offset, width, _ = fields[name]
        return (word >> offset) & ((1 << width) - 1)

    @property
    def pulses0(self):
        return self.DELAY0 + self.channels

    @property
    def _packed(self):
        """Words of four 8-bit counts a channel."""
        return (self.channels + 3) // 4

    @property
    def head(self):
        """Words written from the measure's registers."""
        return self.pulses0 + self._packed

    @property
    def edge_block(self):
        """Words of edges a channel, as the edge store keeps them (:func:`hdl.edge_store.edge_block`)."""
        return edge_block(self.edge_pulses) if self.edge_pulses else 0

    @property
    def edges0(self):
        """First word of the edge store (the edges)."""
        return -(-self.head // 8) * 8 if self.edge_pulses else self.head

    @property
    def centre0(self):
        return self.edges0 + self.channels * self.edge_block

    def edge_word(self, channel, pulse):
        """Index of the word with the edges of pulse ``pulse`` of channel ``channel``."""
        return self.edges0 + channel * self.edge_block + pulse

    @property
    def words(self):
        return self.centre0 + (self.channels if self.edge_pulses else 0)

    @property
    def stride(self):
        """Words between records: the record size rounded up to a power of two."""
        return 1 << (self.words - 1).bit_length()

    def word_names(self):
        packed = [f"{4 * w}_{min(4 * w + 3, self.channels - 1)}" for w in range(self._packed)]
        names = ["SEQ", "FLAGS", "T_FIRST"]
        names += [f"DELAY{k}" for k in range(self.channels)]
        names += [f"PULSES{w}" for w in packed]
        if self.edge_pulses:
            names += [f"PAD{i}" for i in range(self.edges0 - self.head)]
            names += [f"EDGES{k}_{i}" for k in range(self.channels) for i in range(self.edge_block)]
            names += [f"CENTRE{k}" for k in range(self.channels)]
        return names


@dataclass(frozen=True)
class RegisterMap:
    """The peripheral's register map for a given receive path and ring depth.

    Parameters
    ----------
    params : ReceiveParams
    ring_depth : int
        Number of records the RAM ring keeps, a power of two from 2 to 256 (default 16).
    """

    params: ReceiveParams = ReceiveParams()
    ring_depth: int = 16
    registers: tuple = dc_field(init=False)

    RING_BASE = 0x100

    def __post_init__(self):
        d = self.ring_depth
        if not isinstance(d, int) or isinstance(d, bool) or d < 2 or d > 256 or d & (d - 1):
            raise ValueError(f"ring depth must be a power of two from 2 to 256, not {d!r}")
        object.__setattr__(self, "registers", tuple(self._describe()))

    @property
    def record(self):
        return RecordLayout(self.params.channels, self.params.edge_pulses)

    @property
    def ring_bytes(self):
        return self.ring_depth * self.record.stride * 4

    @property
    def addr_width(self):
        """Width of the Wishbone word address."""
        return ((self.RING_BASE + self.ring_bytes) // 4 - 1).bit_length()

    def __getitem__(self, name):
        for reg in self.registers:
            if reg.name == name:
                return reg
        raise KeyError(f"no register named {name!r}")

    def address(self, name):
        """Byte address of a register."""
        return self[name].address

    def encode(self, register, word=0, **fields):
        """``word`` with the named fields of ``register`` set to the values given:
        ``encode("CTRL", ENABLE=1, MODE=1)``; ``ValueError`` for a value that does not fit."""
        reg = self[register]
        for name, value in fields.items():
            f = reg.field(name)
            value = int(value)
            if not 0 <= value < 1 << f.width:
                raise ValueError(f"{register}.{name} is {f.width} bits wide: {value} does not fit")
            word = word & ~f.mask | value << f.offset
        return word

    def decode(self, register, field, word):
        """The value of field ``field`` of ``register`` in ``word``."""
        f = self[register].field(field)
        return (word & f.mask) >> f.offset

    def record_address(self, seq, word=0):
        """Byte address of word ``word`` of the record with sequence number ``seq``."""
        slot = seq % self.ring_depth
        return self.RING_BASE + (slot * self.record.stride + word) * 4

    #: The settings (:data:`hdl.settings.SETTINGS`) with a register of their own:
    #: name -> (register, byte address, field, title). The others are fields of CTRL.
    SETTING_REGISTERS = {
        "pulses_required": ("PULSES_REQUIRED", 0x040, "COUNT", "US checker: pulses required"),
        "period_min":      ("PERIOD_MIN", 0x044, "CYC", "US checker: shortest period"),
        "period_max":      ("PERIOD_MAX", 0x048, "CYC", "US checker: longest period"),
        "min_high":        ("MIN_HIGH", 0x04C, "CYC", "US checker: minimum high time"),
        "window":          ("WINDOW", 0x050, "CYC", "Measurement window"),
        "guard":           ("GUARD", 0x054, "CYC", "Guard time"),
        "centre_pulses":   ("CENTRE_PULSES", 0x058, "COUNT", "Walk-free arrival: pulses whose edges are timed"),
    }
    #: The fields of CTRL that are settings: name -> field.
    SETTING_FIELDS = {"enable": "ENABLE", "mode": "MODE", "clear": "CLEAR"}

    def has_setting(self, name):
        """Whether the setting ``name`` is there: ``centre_pulses`` only with edges."""
        return name != "centre_pulses" or bool(self.params.edge_pulses)

    def setting_location(self, name):
        """``(register name, field name)`` of the setting ``name``."""
        if name in self.SETTING_REGISTERS:
            register, _, field, _ = self.SETTING_REGISTERS[name]
            return register, field
        return "CTRL", self.SETTING_FIELDS[name]

    def _setting_field(self, name, field, offset):
        """The register field of a setting, from its description."""
        [setting] = [s for s in SETTINGS if s.name == name]
        p = self.params
        width = setting.width_for(p)
        if setting.unit == "strobe":
            return Field(field, offset, width, Access.W, 0, f"write 1: {setting.doc}")
        low, high = setting.range(p)
        return Field(field, offset, width, Access.RW, setting.default(p), setting.doc, minimum=low, maximum=high)

    def _describe(self):
        p = self.params
        R, RW, RW1C = Access.R, Access.RW, Access.RW1C
        pw, ww = p.period_width, p.window_width
        return [
            Register("ID", 0x000, (Field("ID", 0, 32, R, ID_WORD, "ASCII 'DTOA'"),),
                     "Identification"),
            Register("VERSION", 0x004, (
                Field("MINOR", 0, 16, R, VERSION[1], "register-map minor version"),
                Field("MAJOR", 16, 16, R, VERSION[0], "register-map major version"),
            ), "Register-map version"),
            Register("CHANNELS", 0x008, (Field("CHANNELS", 0, 5, R, p.channels, "number of receivers"),),
                     "Channel count"),
            Register("CLK_FREQ", 0x00C, (Field("HZ", 0, 32, R, round(p.clk_freq), "clock frequency, Hz"),),
                     "Clock frequency: converts every *_cyc value to seconds"),
            Register("WIDTHS", 0x010, (
                Field("TIMESTAMP", 0, 6, R, p.timestamp_width, "timestamp counter width, bits"),
                Field("WINDOW", 8, 6, R, ww, "window and guard counter width, bits"),
                Field("PERIOD", 16, 6, R, pw, "period and high-time counter width, bits"),
                Field("PULSE", 24, 6, R, p.pulse_width, "pulse counter width, bits"),
            ), "Counter widths"),
            Register("RING", 0x014, (
                Field("DEPTH", 0, 16, R, self.ring_depth, "records the ring keeps"),
                Field("STRIDE", 16, 16, R, self.record.stride * 4, "bytes from one record to the next"),
            ), "Ring geometry"),
            Register("RING_BASE", 0x018, (Field("ADDRESS", 0, 32, R, self.RING_BASE, "byte address of slot 0"),),
                     "Ring base address; record with sequence s is in slot s % DEPTH"),
            Register("CTRL", 0x020, (
                self._setting_field("enable", "ENABLE", 0), self._setting_field("mode", "MODE", 1),
                Field("IRQ_ENABLE", 2, 1, RW, 0, "drive the interrupt output while IRQ_PENDING"),
                self._setting_field("clear", "CLEAR", 8),
            ), "Control"),
            Register("STATUS", 0x024, (
                Field("FILL", 0, 16, R, 0, "unread records in the ring: min(SEQ - ACK, DEPTH)"),
                Field("OPEN", 16, 1, R, 0, "a measure is open or being completed"),
                Field("GUARDING", 17, 1, R, 0, "the guard time is running"),
                Field("IRQ_PENDING", 24, 1, RW1C, 0, "a record was written since last cleared"),
                Field("OVERFLOW", 25, 1, RW1C, 0, "a record was lost (see OVERFLOWS) since last cleared"),
                Field("WRITE_ERROR", 26, 1, RW1C, 0,
                      "a write was refused for its value since last cleared: a setting out of its range, or "
                      "an ACK ahead of SEQ (the other writes answered ERR, to a read-only register, the ring, "
                      "an unmapped address, with a partial byte select, or the ACK of an overwritten record, "
                      "leave it alone)"),
            ), "Status"),
            Register("OVERFLOWS", 0x028, (Field("COUNT", 0, 32, R, 0,
                     "records lost, saturating: overwritten before their ACK"),),
                     "Ring overflow count"),
            Register("SEQ", 0x02C, (Field("SEQ", 0, 32, R, 0,
                     "sequence number of the newest complete record (0: none yet); changes only after the record is written"),),
                     "Sequence word the CPU polls"),
            Register("ACK", 0x030, (Field("SEQ", 0, 32, RW, 0,
                     "sequence number of the last record consumed; writing s commits the read of record s: "
                     "ERR if it was overwritten since (it is then counted in OVERFLOWS) or if s is ahead of SEQ"),),
                     "Read acknowledge"),
            Register("TIMESTAMP", 0x034, (Field("CYC", 0, 32, R, 0, "free-running counter, cycles (low 32 bits)"),),
                     "Timestamp now"),
            *(Register(register, address, (self._setting_field(name, field, 0),), title)
              for name, (register, address, field, title) in self.SETTING_REGISTERS.items()
              if self.has_setting(name)),
        ]
