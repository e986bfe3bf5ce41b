"""The timing-shaped arithmetic of `hdl.arith` against Python's."""

from amaranth import Module, Signal, signed
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from hdl.arith import SplitIncrement, add, at_least, difference_parts, extend, sign_of_sum


def evaluate(a, b, out, m, cases):
    """The combinational ``out`` of ``m`` for each ``(a, b)`` of ``cases``."""
    got = []

    async def bench(ctx):
        for x, y in cases:
            ctx.set(a, x)
            ctx.set(b, y)
            got.append(ctx.get(out))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    return got


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**16 - 1),
       st.lists(st.one_of(st.booleans(), st.sampled_from([0, 1, 0xFE, 0xFF, 0x1FF, 0xFFFF])), min_size=1, max_size=80))
def test_split_increment_counts_like_plus_one(init, actions):
    """A 16-bit counter started near its low half's wrap (the carry flip-flop's cases),
    stepped (True), held (False) or loaded with a constant near a wrap (an int)."""
    value = Signal(16, init=(init & 0xFF00) | 0xF8)
    inc = SplitIncrement(value)
    enable = Signal()
    load = {c: Signal(name=f"load_{c}") for c in (0, 1, 0xFE, 0xFF, 0x1FF, 0xFFFF)}
    m = Module()
    with m.If(enable):
        inc.step(m)
    for c, strobe in load.items():
        with m.If(strobe):
            inc.load(m, c)
    got = []

    async def bench(ctx):
        for action in actions:
            ctx.set(enable, action is True)
            for c, strobe in load.items():
                ctx.set(strobe, action is not True and action is not False and action == c)
            await ctx.tick()
            got.append(ctx.get(value))

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    want, v = [], value.init
    for action in actions:
        v = (v + 1) % 2**16 if action is True else v if action is False else action
        want.append(v)
    assert got == want


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([0, 1]),
       st.lists(st.tuples(st.integers(-2**11, 2**11 - 1), st.integers(0, 2**13 - 1)), min_size=1, max_size=20))
def test_sign_of_sum_is_the_top_bit_of_the_modular_sum(carry, pairs):
    """A signed 12-bit value (extended to 13 bits, as the capture unit's range check does)
    plus a 13-bit one, with and without a carry in: bit 12 of the sum modulo 2**13."""
    a, b = Signal(signed(12)), Signal(13)
    sign = Signal()
    m = Module()
    m.d.comb += sign.eq(sign_of_sum(extend(a, 13), b, carry=carry))
    got = evaluate(a, b, sign, m, pairs)
    assert got == [((x + y + carry) % 2**13) >> 12 for x, y in pairs]


@settings(max_examples=40, deadline=None)
@given(st.sampled_from([(1, 1), (5, 5), (9, 8), (13, 12), (8, 13)]),
       st.lists(st.tuples(st.integers(0, 2**13 - 1), st.integers(0, 2**13 - 1)), min_size=1, max_size=20))
def test_at_least_is_the_unsigned_compare(widths, pairs):
    """a >= b from a and ~b, for operands of equal and of different widths (a counter one bit
    wider than its setting, as in the checkers and the capture unit), edges included."""
    wa, wb = widths
    a, b = Signal(wa), Signal(wb)
    out = Signal()
    m = Module()
    m.d.comb += out.eq(at_least(a, ~b))
    cases = [(x % 2**wa, y % 2**wb) for x, y in pairs]
    cases += [(0, 0), (2**wa - 1, 2**wb - 1), (0, 2**wb - 1), (2**wa - 1, 0)]
    got = evaluate(a, b, out, m, cases)
    assert got == [int(x >= y) for x, y in cases]


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([0, 1]),
       st.lists(st.tuples(st.integers(-2**11, 2**11 - 1), st.integers(0, 2**13 - 1)), min_size=1, max_size=20))
def test_add_is_the_modular_sum_with_sign_extension(carry, pairs):
    """A signed 12-bit value (extended by its sign) plus an unsigned 13-bit one, modulo 2**14."""
    a, b = Signal(signed(12)), Signal(13)
    out = Signal(14)
    m = Module()
    m.d.comb += out.eq(add(a, b, 14, carry=carry))
    got = evaluate(a, b, out, m, pairs)
    assert got == [(x + y + carry) % 2**14 for x, y in pairs]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**32 - 1), st.integers(-40, 2**17)), min_size=1, max_size=20))
def test_difference_parts_give_the_low_half_and_the_threshold(pairs):
    """The register file's FILL: a - b modulo 2**32 (b near a, as a sequence and its
    acknowledged number), its low half and whether it is at least 16, a cycle later."""
    a, b = Signal(32), Signal(32)
    low, full = Signal(16), Signal()
    m = Module()
    parts = difference_parts(m, a, b, "d")
    m.d.comb += [low.eq(parts.low), full.eq(parts.at_least(16))]
    got = []

    async def bench(ctx):
        for x, gap in pairs:
            ctx.set(a, x)
            ctx.set(b, (x - gap) % 2**32)
            await ctx.tick()
            got.append((ctx.get(low), ctx.get(full)))

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    assert got == [(gap % 2**32 & 0xFFFF, int(gap % 2**32 >= 16)) for _, gap in pairs]
