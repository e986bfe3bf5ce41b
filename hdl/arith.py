"""Arithmetic shaped for timing on small FPGAs (iCE40 carry chains are slow: 0.28 ns a bit)."""

from amaranth import Cat, Mux


__all__ = ["difference"]


def difference(a, b, width=32):
    """``(a - b) mod 2**width`` as a carry-select subtractor: the low and high halves, and
    the high half with a borrow, are three carry chains of half the width side by side, and
    the low half's borrow picks the high result. Both operands are taken as unsigned."""
    half = width // 2
    low = a[:half] - b[:half]                   # half + 1 bits: the top one is the borrow
    high = a[half:width] - b[half:width]
    high_borrowed = a[half:width] - b[half:width] - 1
    return Cat(low[:half], Mux(low[half], high_borrowed, high)[:width - half])
