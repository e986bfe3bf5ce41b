"""Register file: every register, the bus protocol, the ring under torture, the interrupt."""

import random

import pytest
from amaranth import ResetInserter, Signal
from amaranth.sim import Simulator

from hdl.params import ReceiveParams
from soc.cpu import SoftCPU, WishboneMaster
from soc.wishbone import BusError
from soc.regfile import RegisterFile
from soc.regmap import Access, RegisterMap
from hdl.settings import setting


REGMAP = RegisterMap(ReceiveParams(clk_freq=1e6, channels=3, max_window_s=0.01), ring_depth=8)


def simulate(body, *, regmap=REGMAP, background=()):
    """Run ``await body(ctx, dut, master)`` against a fresh register file."""
    dut = RegisterFile(regmap)

    async def testbench(ctx):
        await body(ctx, dut, WishboneMaster(ctx, dut.bus, dut.irq, clk_freq=regmap.params.clk_freq))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    for bench in background:
        sim.add_testbench(bench(dut), background=True)
    sim.run()
    return dut


def identity(ident, channels=3):
    """A measure whose every word is derived from ``ident``: a torn mix of two is detectable."""
    return dict(valid=(ident % 7) + 1, first=ident % channels, t_first=ident * 1009 & 0xFFFF_FFFF,
                delay=[(ident * 10 + k) * (-1) ** k for k in range(channels)],
                pulses=[(ident + 3 * k) % 256 for k in range(channels)])


async def inject(ctx, dut, ident):
    """Present measure ``ident`` as the capture unit does: when the ring is ready for it."""
    m = dut.measure
    while not ctx.get(m.ready):
        await ctx.tick()
    values = identity(ident, len(m.delay))
    for name in ("valid", "first", "t_first"):
        ctx.set(getattr(m, name), values[name])
    for k, (d, p) in enumerate(zip(values["delay"], values["pulses"])):
        ctx.set(m.delay[k], d)
        ctx.set(m.pulses[k], p)
    ctx.set(m.done, 1)
    await ctx.tick()
    ctx.set(m.done, 0)


async def written(ctx, dut):
    """Wait until the ring has the presented record in RAM (it is ready for the next: it
    takes ``record.words + 2`` cycles), and two cycles more (``SEQ`` and the interrupt)."""
    await ctx.tick()
    while not ctx.get(dut.measure.ready):
        await ctx.tick()
    await ctx.tick().repeat(2)


def expected_reads():
    """Reset value of every register as an idle register file reads it."""
    return {reg.name: reg.reset for reg in REGMAP.registers}


def test_every_register_reads_its_reset_value():
    seen = {}

    async def body(ctx, dut, master):
        for reg in REGMAP.registers:
            seen[reg.name] = await master.read(reg.address)

    simulate(body)
    assert seen == expected_reads()
    assert seen["ID"] == 0x44544F41 and seen["CLK_FREQ"] == 1_000_000 and seen["CHANNELS"] == 3


def test_read_only_registers_refuse_writes():
    async def body(ctx, dut, master):
        for reg in REGMAP.registers:
            if not reg.writable:
                with pytest.raises(BusError):
                    await master.write(reg.address, 0x1234_5678)
                assert await master.read(reg.address) == reg.reset

    simulate(body)


SETTINGS = [reg for reg in REGMAP.registers
            if len(reg.fields) == 1 and reg.fields[0].access is Access.RW and reg.name != "ACK"]


@pytest.mark.parametrize("reg", SETTINGS, ids=lambda reg: reg.name)
def test_setting_range_width_and_rejection(reg):
    f = reg.fields[0]

    async def body(ctx, dut, master):
        status = REGMAP.address("STATUS")
        for good in (f.minimum, f.maximum):
            await master.write(reg.address, good)
            assert await master.read(reg.address) == good
            assert ctx.get(setting(dut.settings, reg.name.lower())) == good
        bad = [f.maximum + 1, 0xFFFF_FFFF] + ([f.minimum - 1] if f.minimum > 0 else [])
        for value in bad:
            with pytest.raises(BusError):
                await master.write(reg.address, value)
            assert await master.read(reg.address) == f.maximum   # unchanged
        assert (await master.read(status)) >> 26 & 1              # WRITE_ERROR
        await master.write(status, 1 << 26)                        # write one to clear
        assert not (await master.read(status)) >> 26 & 1

    simulate(body)


def test_a_reset_restores_every_setting_as_read():
    # Settings are read back from a shadow RAM that a reset does not clear: what a read
    # returns must follow the settings' flip-flops back to their reset values.
    dut = RegisterFile(REGMAP)
    rst = Signal()
    top = ResetInserter(rst)(dut)
    values = {reg.name: reg.fields[0].minimum if reg.fields[0].reset != reg.fields[0].minimum
              else reg.fields[0].maximum for reg in SETTINGS}

    async def testbench(ctx):
        master = WishboneMaster(ctx, dut.bus, dut.irq, clk_freq=REGMAP.params.clk_freq)
        await master.write(REGMAP.address("CTRL"), 0b110)
        for name, value in values.items():
            await master.write(REGMAP.address(name), value)
            assert await master.read(REGMAP.address(name)) == value
        ctx.set(rst, 1)
        await ctx.tick()
        ctx.set(rst, 0)
        for reg in REGMAP.registers:
            if reg.name not in ("STATUS", "TIMESTAMP"):
                assert await master.read(reg.address) == reg.reset, reg.name
        for name, value in values.items():          # and the shadow takes new writes again
            await master.write(REGMAP.address(name), value)
            assert await master.read(REGMAP.address(name)) == value

    sim = Simulator(top)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()


def test_ctrl_fields_and_clear_strobe():
    strobes = []

    def monitor(dut):
        async def bench(ctx):
            while True:
                await ctx.tick()
                strobes.append(ctx.get(dut.settings.capture.clear))
        return bench

    async def body(ctx, dut, master):
        ctrl = REGMAP.address("CTRL")
        await master.write(ctrl, 0b110 | 0xFFFF_0000)   # reserved bits are ignored
        assert await master.read(ctrl) == 0b110
        assert (ctx.get(dut.settings.capture.enable), ctx.get(dut.settings.capture.mode)) == (0, 1)
        await master.write(ctrl, 0b001 | 1 << 8)        # CLEAR: a strobe, reads back 0
        assert await master.read(ctrl) == 0b001

    simulate(body, background=[monitor])
    assert sum(strobes) == 1


def test_bus_protocol_timing_unmapped_and_partial_writes():
    acks = []

    def monitor(dut):
        async def bench(ctx):
            while True:
                await ctx.tick()
                acks.append(ctx.get(dut.bus.ack) + ctx.get(dut.bus.err))
        return bench

    async def body(ctx, dut, master):
        before = master.cycles
        for _ in range(10):
            await master.read(REGMAP.address("ID"))
        # ACK on the fourth cycle after STB, and the ACK cycle before the next access:
        # 5 cycles per access but the first (the bus was idle before it).
        assert master.cycles - before == 5 * 10 - 1
        for address in (0x01C, 0x038, 0x0FC):   # gaps in the map
            with pytest.raises(BusError):
                await master.read(address)
            assert ctx.get(dut.bus.dat_r) == 0
        with pytest.raises(BusError):   # the ring is read-only
            await master.write(REGMAP.RING_BASE, 1)
        # A write with a partial byte select is refused.
        window = REGMAP.address("WINDOW")
        bus = dut.bus
        ctx.set(bus.adr, window // 4); ctx.set(bus.we, 1); ctx.set(bus.dat_w, 7)
        ctx.set(bus.sel, 0b0011); ctx.set(bus.cyc, 1); ctx.set(bus.stb, 1)
        await ctx.tick()
        while not (ctx.get(bus.ack) or ctx.get(bus.err)):
            await ctx.tick()
        assert ctx.get(bus.err) and not ctx.get(bus.ack)
        ctx.set(bus.cyc, 0); ctx.set(bus.stb, 0)
        assert await master.read(window) == REGMAP["WINDOW"].reset
        master.accesses = 10 + 3 + 1 + 1 + 1

    dut_accesses = []

    async def counted(ctx, dut, master):
        await body(ctx, dut, master)
        dut_accesses.append(master.accesses)

    simulate(counted, background=[monitor])
    assert sum(acks) == dut_accesses[0]   # exactly one ACK or ERR cycle per access


def test_interrupt_set_enable_and_clear():
    async def body(ctx, dut, master):
        status, ctrl = REGMAP.address("STATUS"), REGMAP.address("CTRL")
        assert not ctx.get(dut.irq)
        await inject(ctx, dut, 1)
        await written(ctx, dut)
        assert (await master.read(status)) >> 24 & 1 and not ctx.get(dut.irq)
        await master.write(ctrl, 0b101)                 # IRQ_ENABLE
        assert ctx.get(dut.irq)
        await master.write(status, 1 << 24)             # clear IRQ_PENDING
        assert not ctx.get(dut.irq)
        await inject(ctx, dut, 2)
        await written(ctx, dut)
        assert ctx.get(dut.irq)
        await master.write(ctrl, 0b001)                 # disable: the line drops, pending stays
        assert not ctx.get(dut.irq) and (await master.read(status)) >> 24 & 1

    simulate(body)


def test_fill_ack_and_overflow_accounting():
    async def body(ctx, dut, master):
        for ident in range(1, 12):          # 11 records into an 8-record ring
            await inject(ctx, dut, ident)
            await written(ctx, dut)
        assert await master.read(REGMAP.address("SEQ")) == 11
        assert (await master.read(REGMAP.address("STATUS"))) & 0xFFFF == 8
        assert await master.read(REGMAP.address("OVERFLOWS")) == 3
        with pytest.raises(BusError):       # ACK cannot run ahead of SEQ
            await master.write(REGMAP.address("ACK"), 12)
        with pytest.raises(BusError):       # record 2 is gone: the commit says so
            await master.write(REGMAP.address("ACK"), 2)
        await master.write(REGMAP.address("ACK"), 10)
        assert (await master.read(REGMAP.address("STATUS"))) & 0xFFFF == 1

    simulate(body)


@pytest.mark.parametrize("delay", range(-3, 9))
def test_commit_racing_the_overwrite_agrees_with_the_overflow_count(delay):
    """The ACK commit of the oldest record of a full ring, with the record that overwrites it
    arriving `delay` cycles after the commit starts: the commit succeeds exactly when the
    record is not counted lost."""
    outcome = {}
    go = []

    def source(dut):
        async def bench(ctx):
            while not go:
                await ctx.tick()
            for _ in range(delay + 3):              # delay counted from the write's first cycle
                await ctx.tick()
            await inject(ctx, dut, 9)
        return bench

    async def body(ctx, dut, master):
        for ident in range(1, 9):                   # a full 8-record ring, none acknowledged
            await inject(ctx, dut, ident)
            await written(ctx, dut)
        go.append(True)
        await ctx.tick().repeat(3)
        try:
            await master.write(REGMAP.address("ACK"), 1)
            outcome["ack"] = True
        except BusError:
            outcome["ack"] = False
        await ctx.tick().repeat(REGMAP.record.words + 20)      # record 9 is in RAM
        outcome["overflows"] = await master.read(REGMAP.address("OVERFLOWS"))
        flags = await master.read(REGMAP.record_address(9, REGMAP.record.FLAGS))
        outcome["flag"] = flags >> REGMAP.record.FLAG_FIELDS["OVERFLOW"][0] & 1

    simulate(body, background=[source])
    assert outcome["overflows"] == outcome["flag"] == (0 if outcome["ack"] else 1), outcome


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_torture_no_torn_record_and_every_measure_accounted(seed):
    """Measures arrive every few cycles while the CPU model reads: no torn record is ever
    accepted, and every measure is either read or counted as overflow."""
    rng = random.Random(seed)
    total = 80
    read = []
    done = []
    torn = []

    def source(dut):
        async def bench(ctx):
            await ctx.tick().repeat(20)
            for ident in range(1, total + 1):
                await inject(ctx, dut, ident)
                await ctx.tick().repeat(rng.choice([1, 3, 6, 8, 12, 20, 40]))
            done.append(True)
        return bench

    class BusyCPU(WishboneMaster):
        """A CPU interrupted between bus accesses: records get overwritten while read."""
        async def read(self, address):
            await self.idle(rng.choice([0, 0, 1, 4, 15]) / self.clk_freq)
            return await super().read(address)

    async def body(ctx, dut, master):
        master = BusyCPU(ctx, dut.bus, clk_freq=REGMAP.params.clk_freq)
        cpu = SoftCPU(master, REGMAP)
        await cpu.boot()
        while not done:
            read.extend(await cpu.poll())
            await master.idle(rng.randrange(0, 6) / master.clk_freq)
        await ctx.tick().repeat(20)
        read.extend(await cpu.poll())
        read.append(await master.read(REGMAP.address("OVERFLOWS")))
        torn.append(cpu.lost_seen)

    simulate(body, background=[source])
    overflows = read.pop()
    idents = []
    for record in read:
        ident = record.t_first_cyc // 1009
        want = identity(ident)
        assert record.t_first_cyc == want["t_first"]
        assert record.valid == want["valid"] and record.first == want["first"]
        assert list(record.pulses) == want["pulses"]
        assert [a for a in record.arrivals_cyc if a is not None] == \
               [d for k, d in enumerate(want["delay"]) if want["valid"] >> k & 1]
        idents.append(ident)
    assert idents == sorted(set(idents))          # in order, never twice
    assert len(read) + overflows == total
    assert 0 < overflows < total                  # the torture did overflow the ring
    assert torn[0] > 0                            # and records were overwritten while read


def test_bad_ring_depth():
    with pytest.raises(ValueError, match=r"^ring depth must be a power of two from 2 to 256, not 12$"):
        RegisterMap(ring_depth=12)


async def _partial_write(ctx, bus, address, value):
    ctx.set(bus.adr, address // 4); ctx.set(bus.we, 1); ctx.set(bus.dat_w, value)
    ctx.set(bus.sel, 0b0011); ctx.set(bus.cyc, 1); ctx.set(bus.stb, 1)
    await ctx.tick()
    while not (ctx.get(bus.ack) or ctx.get(bus.err)):
        await ctx.tick()
    error = ctx.get(bus.err)
    ctx.set(bus.cyc, 0); ctx.set(bus.stb, 0); ctx.set(bus.sel, 0b1111)
    await ctx.tick()
    return error


@pytest.mark.parametrize("case, sets", [
    ("setting out of range", 1), ("ACK ahead of SEQ", 1),
    ("read-only register", 0), ("ring", 0), ("unmapped address", 0), ("partial write", 0),
    ("ACK of an overwritten record", 0),
])
def test_write_error_is_set_by_refused_values_only(case, sets):
    """Every one of these writes is answered ERR; STATUS.WRITE_ERROR says which were refused
    for their value, as the register map documents (docs/regmap.md, the SVD, the C header)."""
    status = REGMAP.address("STATUS")
    flag = REGMAP["STATUS"].field("WRITE_ERROR").mask

    async def body(ctx, dut, master):
        if case == "ACK of an overwritten record":
            for ident in range(1, 11):          # 10 records into an 8-record ring: 1, 2 gone
                await inject(ctx, dut, ident)
                await written(ctx, dut)
        writes = {"setting out of range": (REGMAP.address("PERIOD_MIN"), 0),
                  "ACK ahead of SEQ": (REGMAP.address("ACK"), 5),
                  "read-only register": (REGMAP.address("ID"), 1),
                  "ring": (REGMAP.RING_BASE, 1),
                  "unmapped address": (0x0FC, 1),
                  "ACK of an overwritten record": (REGMAP.address("ACK"), 1)}
        if case == "partial write":
            assert await _partial_write(ctx, dut.bus, REGMAP.address("WINDOW"), 7)
        else:
            with pytest.raises(BusError):
                await master.write(*writes[case])
        assert bool(await master.read(status) & flag) == bool(sets)

    simulate(body)


@pytest.mark.parametrize("drop", ["cyc", "stb"])
@pytest.mark.parametrize("held", [1, 2])
@pytest.mark.parametrize("case", ["setting", "bad setting", "commit"])
def test_an_aborted_access_has_no_effect_and_no_answer(case, held, drop):
    """Wishbone B4 RULE 3.35: the answer responds to CYC & STB. A master that abandons an
    access (drops CYC, or STB, before the answer: held for 1 or 2 of the 3 cycles the
    answer takes) gets no ACK or ERR, neither for it nor attached to its next access, and
    the access changes nothing: no setting, no ACK commit, no WRITE_ERROR."""
    window, status = REGMAP.address("WINDOW"), REGMAP.address("STATUS")
    address, value = {"setting": (window, 7), "bad setting": (REGMAP.address("PERIOD_MIN"), 0),
                      "commit": (REGMAP.address("ACK"), 1)}[case]
    answers = []

    def monitor(dut):
        async def bench(ctx):
            while True:
                await ctx.tick()
                answers.append(ctx.get(dut.bus.ack) | ctx.get(dut.bus.err))
        return bench

    async def body(ctx, dut, master):
        await inject(ctx, dut, 1)
        await written(ctx, dut)
        before = {reg: await master.read(reg) for reg in (window, status)}
        bus = dut.bus
        await ctx.tick()
        answers.clear()                             # (the last read's answer is behind)
        ctx.set(bus.adr, address // 4); ctx.set(bus.we, 1); ctx.set(bus.dat_w, value)
        ctx.set(bus.sel, 0b1111); ctx.set(bus.cyc, 1); ctx.set(bus.stb, 1)
        await ctx.tick().repeat(held)
        ctx.set(getattr(bus, drop), 0)
        await ctx.tick().repeat(5)
        assert sum(answers) == 0
        ctx.set(bus.cyc, 0); ctx.set(bus.stb, 0)
        assert await master.read(REGMAP.address("ID")) == REGMAP["ID"].reset
        await ctx.tick()
        assert sum(answers) == 1                    # the read's own answer, and only it
        assert {reg: await master.read(reg) for reg in (window, status)} == before
        assert before[status] & REGMAP["STATUS"].field("FILL").mask   # the record still unread

    simulate(body, background=[monitor])


def test_a_request_right_after_an_abort_gets_its_own_answer():
    """The master abandons a read of ID after one cycle and asks for WINDOW in the next:
    it gets WINDOW's value, once: the aborted access holds the pipeline for the five
    cycles of any access, then the read takes its own."""
    window = REGMAP.address("WINDOW")

    async def body(ctx, dut, master):
        bus = dut.bus
        ctx.set(bus.adr, REGMAP.address("ID") // 4); ctx.set(bus.we, 0)
        ctx.set(bus.sel, 0b1111); ctx.set(bus.cyc, 1); ctx.set(bus.stb, 1)
        await ctx.tick()
        ctx.set(bus.cyc, 0); ctx.set(bus.stb, 0)
        await ctx.tick()
        start = master.cycles
        assert await master.read(window) == REGMAP["WINDOW"].reset
        # Requested 2 cycles after the aborted one, taken 5 after it, answered 4 later.
        assert master.cycles - start == 3 + 4

    simulate(body)
