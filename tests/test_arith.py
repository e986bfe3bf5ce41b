"""The carry-select subtractor against Python's modular arithmetic."""

from amaranth import Module, Signal
from amaranth.sim import Simulator
from hypothesis import given, settings, strategies as st

from hdl.arith import difference


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([8, 9, 32]), st.lists(st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)),
                                            min_size=1, max_size=20))
def test_difference_is_modular_subtraction(width, pairs):
    a, b = Signal(width), Signal(width)
    out = Signal(width)
    m = Module()
    m.d.comb += out.eq(difference(a, b, width))
    got = []

    async def bench(ctx):
        for x, y in pairs:
            ctx.set(a, x % 2**width)
            ctx.set(b, y % 2**width)
            got.append(ctx.get(out))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    assert got == [(x - y) % 2**width for x, y in pairs]
