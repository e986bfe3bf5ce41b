"""Arithmetic shaped for timing on small FPGAs (iCE40 carry chains are slow: 0.28 ns a bit)."""

from amaranth import Cat, Const, Mux, Signal


__all__ = ["add", "at_least", "sign_of_sum", "difference_parts", "DifferenceParts", "SplitIncrement",
           "extend"]


def _high_halves(a, b):
    """``a - b`` and ``a - b - 1``, as two carry chains on different operands (the second
    is ``a + ~b``, the first ``~(~a + b)``), so that synthesis keeps them apart."""
    return ~(~a + b)[:len(a)], (a + ~b)[:len(a)]


class DifferenceParts:
    """The registered parts of a carry-select ``a - b`` (see :func:`difference_parts`)."""

    def __init__(self, low, high, high_borrowed):
        self._low, self._high, self._high_borrowed = low, high, high_borrowed

    @property
    def low(self):
        """The low half of the difference."""
        return self._low[:len(self._high)]

    def at_least(self, power_of_two):
        """Whether the difference is at least ``power_of_two`` (which fits the low half):
        some bit from its position up is set. Three OR-trees side by side, then a pick."""
        k = power_of_two.bit_length() - 1
        assert power_of_two == 1 << k and k < len(self._high)
        return self.low[k:].any() | Mux(self._low[-1], self._high_borrowed.any(), self._high.any())


def difference_parts(m, a, b, name, width=32):
    """``a - b`` modulo ``2**width`` as the three registered parts of a carry-select
    subtractor, for a consumer that picks and reduces them in the next cycle."""
    half = width // 2
    low = Signal(half + 1, name=f"{name}_low")              # with the borrow
    high = Signal(width - half, name=f"{name}_high")
    high_borrowed = Signal(width - half, name=f"{name}_high_borrowed")
    high_now, high_borrowed_now = _high_halves(a[half:width], b[half:width])
    m.d.sync += [low.eq(a[:half] - b[:half]), high.eq(high_now), high_borrowed.eq(high_borrowed_now)]
    return DifferenceParts(low, high, high_borrowed)


class SplitIncrement:
    """``value + 1`` as two halves: the high half adds a carry kept in a flip-flop (the low
    half is all ones), so no carry chain is longer than half the width. ``value`` must be
    changed only through :meth:`step`.
    """

    def __init__(self, value):
        self.value = value
        self._half = len(value) // 2
        mask = (1 << self._half) - 1
        self.low_ones = Signal(init=(value.init & mask) == mask, name=f"{value.name}_low_ones")

    @property
    def next(self):
        """The incremented value (combinational)."""
        half = self._half
        low, high = self.value[:half], self.value[half:]
        return Cat((low + 1)[:half], (high + self.low_ones)[:len(high)])

    @property
    def consistent(self):
        """The carry flip-flop agrees with the value (true of every reachable state; an
        auxiliary invariant for a formal proof)."""
        return self.low_ones == (self.value[:self._half] == (1 << self._half) - 1)

    def step(self, m):
        """Statements (in the current condition) that increment the value."""
        m.d.sync += [self.value.eq(self.next),
                     self.low_ones.eq(self.value[:self._half] == (1 << self._half) - 2)]

    def advance(self, m, extra):
        """Statements (in the current condition) that add ``1 + extra``: one cycle that
        stands for ``1 + extra`` steps (the fast-forward of a simulation, see
        :class:`soc.peripheral.Peripheral`; a full adder, never built for hardware)."""
        mask = (1 << self._half) - 1
        total = (self.value + 1 + extra)[:len(self.value)]
        m.d.sync += [self.value.eq(total), self.low_ones.eq(total[:self._half] == mask)]

    def load(self, m, constant):
        """Statements (in the current condition) that set the value to ``constant``."""
        mask = (1 << self._half) - 1
        m.d.sync += [self.value.eq(constant), self.low_ones.eq((constant & mask) == mask)]


def add(a, b, width, carry=0):
    """``(a + b + carry) mod 2**width`` (each operand extended by its own signedness) as
    a single ripple carry chain fed straight from the operands.

    With flip-flop operands nothing stands between them and the chain, and each sum bit's
    LUT feeds its flip-flop in the same logic cell. A subtraction puts a LUT before the
    chain to invert an operand (so callers keep the operand complemented instead, and use
    ``x - y = x + ~y + 1`` or ``~(~x + y)``), and a carry-select pick puts one after it;
    on an iCE40 either costs more than the longer chain."""
    a, b = extend(a, width), extend(b, width)
    if carry:
        return (Cat(Const(1, 1), a) + Cat(Const(1, 1), b))[1:width + 1]   # 2a+1 + 2b+1 = 2(a+b+1)
    return (a + b)[:width]


def at_least(a, b_n):
    """``a >= b`` for unsigned ``a`` and ``b``, given ``b_n = ~b`` (as wide as ``b``): the
    carry out of ``a + ~b + 1``, in the width of the wider operand.

    The chain stops one bit short and the top carry is computed by a LUT from the two top
    bits and the chain's carry, so that the chain ends in a LUT and the flip-flop it feeds
    shares that logic cell (a chain whose carry out drives a flip-flop directly needs a
    pass-out cell and a route to a flip-flop elsewhere, on an iCE40 some 3 ns)."""
    width = max(len(a), len(b_n))
    a = extend(a.as_unsigned(), width)
    if width > len(b_n):
        b_n = Cat(b_n.as_unsigned(), Const(-1, width - len(b_n)))     # ~(b zero-extended)
    if width == 1:
        return a | b_n
    top = width - 1
    carry = (Cat(Const(1, 1), a[:top]) + Cat(Const(1, 1), b_n[:top]))[top + 1]
    return (a[top] & b_n[top]) | (carry & (a[top] | b_n[top]))


def sign_of_sum(a, b, carry=0):
    """The top bit of :func:`add` in the width of the wider operand."""
    width = max(len(a), len(b))
    return add(a, b, width, carry)[width - 1]


def extend(value, width):
    """``value`` widened to ``width`` bits, by its sign if it is signed, as unsigned bits."""
    pad = width - len(value)
    assert pad >= 0
    fill = value[-1].replicate(pad) if value.shape().signed else Const(0, pad)
    return Cat(value.as_unsigned(), fill)
