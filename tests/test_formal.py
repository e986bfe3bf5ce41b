"""Formal check of the capture unit's invariants with SymbiYosys (bounded model check)."""

import textwrap

from amaranth import Cat, Elaboratable, Module, Mux, Signal
from amaranth.back import rtlil
from amaranth.hdl import Assert, Assume
from amaranth.hdl._ast import AnyConst, AnySeq

from hdl.capture import Capture, Mode
from toolchain import run_sby


CHANNELS = 3
#: Small widths keep the state space searchable; the logic is the same at every width.
WIDTHS = dict(timestamp_width=8, window_width=4, pulse_width=3)
#: Bounded model check depth, cycles: enough for two complete measures with a window and a
#: guard of up to 3 cycles (the pipelined front end, open + window, a registered close,
#: drain, scan of two cycles a channel, reference, result, publish, guard: a second measure
#: is first reachable at about 34 cycles; `test_a_second_measure_is_within_the_depth`
#: checks that the guard property is exercised).
DEPTH = 36


class CaptureSpec(Elaboratable):
    """The capture unit with every input free, and the properties it must keep.

    1. No measure opens without an acceptance (DTOA) or a trigger edge (TOA), and only when
       idle and enabled.
    2. A closed measure's valid mask is made of channels accepted while it was open (the
       opening one included), and a channel that is not valid reports 0.
    3. No reported difference exceeds the window: in TOA mode every arrival lies in
       [0, window] after the trigger; in DTOA mode every arrival lies within the window of
       the opening one, so differences are within twice the window.
    4. Two measures are always more than the guard time apart: rebounds of one burst
       never make a second measure.
    5. Exactly one of the capture unit's phase flags is set (its one-hot state machine).
    """

    def __init__(self, mutate=None):
        self.mutate = mutate

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = Capture(channels=CHANNELS, **WIDTHS)
        tw = WIDTHS["timestamp_width"]

        window = AnyConst(WIDTHS["window_width"])
        guard = AnyConst(WIDTHS["window_width"])
        m.d.comb += Assume((window <= 3) & (guard <= 3))
        settings = dut.settings
        m.d.comb += [settings.window.eq(window), settings.guard.eq(guard)]
        for port in (dut.trigger, settings.enable, settings.mode, settings.clear):
            m.d.comb += port.eq(AnySeq(1))
        m.d.sync += dut.timestamp.eq(dut.timestamp + 1)
        for ch in dut.rx:
            for port in (ch.accept, ch.arrival, ch.busy, ch.quiet, ch.ended, ch.pulses, ch.saturated):
                m.d.comb += port.eq(AnySeq(len(port)))

        # The capture's front end registers acceptances, the trigger's rising edge and the
        # enable/clear controls (pipeline stages): it acts on those of the cycle before.
        accept_now = Cat(ch.accept for ch in dut.rx)
        accept = Signal(CHANNELS)
        m.d.sync += accept.eq(accept_now)
        trigger_prev, trigger_rise, go = Signal(), Signal(), Signal()
        m.d.sync += [trigger_prev.eq(dut.trigger), trigger_rise.eq(dut.trigger & ~trigger_prev),
                     go.eq(settings.enable & ~settings.clear)]
        cause = go & ~dut.guarding & Mux(settings.mode == Mode.TOA, trigger_rise, accept.any())

        # Shadow state, one cycle behind.
        was_open, had_cause = Signal(), Signal()
        m.d.sync += [was_open.eq(dut.open), had_cause.eq(cause)]
        heard = Signal(CHANNELS)          # channels accepted since the measure opened
        with m.If(~dut.open):
            m.d.sync += heard.eq(accept)
        with m.Else():
            m.d.sync += heard.eq(heard | accept)
        trigger_ts = Signal(tw)           # trigger timestamp of the open measure
        with m.If(~dut.open):
            m.d.sync += trigger_ts.eq(dut.timestamp)
        seen_done = Signal()
        since_done = Signal(8)
        with m.If(dut.measure.done):
            m.d.sync += [seen_done.eq(1), since_done.eq(0)]
        with m.Elif(since_done != 255):
            m.d.sync += since_done.eq(since_done + 1)

        # 1. Opening.
        with m.If(dut.open & ~was_open):
            m.d.comb += Assert(had_cause, "a measure opened without an acceptance or trigger")

        with m.If(dut.measure.done):
            # 2. Valid mask.
            m.d.comb += Assert((dut.measure.valid & ~heard) == 0,
                               "a valid channel was not accepted while the measure was open")
            with m.If(dut.measure.mode == Mode.DTOA):
                m.d.comb += Assert(dut.measure.valid != 0, "a DTOA measure without its opener")
            for k in range(CHANNELS):
                with m.If(~dut.measure.valid[k]):
                    m.d.comb += Assert((dut.measure.delay[k] == 0) & (dut.measure.pulses[k] == 0),
                                       "a missing channel reports a value")
                # 3. Differences bounded by the window.
                with m.Elif(dut.measure.mode == Mode.TOA):
                    m.d.comb += Assert((dut.measure.delay[k] >= 0) & (dut.measure.delay[k] <= window),
                                       "a TOA arrival outside [0, window]")
                with m.Else():
                    twice = Cat(window, 0).as_unsigned() << 1
                    m.d.comb += Assert((dut.measure.delay[k] <= twice) & (dut.measure.delay[k] >= -twice),
                                       "a DTOA difference larger than twice the window")
            # 4. Guard time between measures.
            with m.If(seen_done):
                m.d.comb += Assert(since_done >= guard, "two measures within the guard time")

        # 5. One-hot phases.
        m.d.comb += Assert(dut.phases_one_hot, "the phases are not one-hot")

        if self.mutate is not None:
            self.mutate(m, dut)
        return m


def check(spec, tmp_path, depth=DEPTH):
    (tmp_path / "capture.il").write_text(rtlil.convert(spec, ports=[]))
    (tmp_path / "capture.sby").write_text(textwrap.dedent(f"""\
        [options]
        mode bmc
        depth {depth}

        [engines]
        smtbmc yices

        [script]
        read_rtlil capture.il
        prep -top top

        [files]
        capture.il
        """))
    return run_sby(tmp_path / "capture.sby", timeout=1200)


def test_capture_invariants_hold(tmp_path):
    result = check(CaptureSpec(), tmp_path)
    assert result.returncode == 0 and "DONE (PASS" in result.stdout, result.stdout[-3000:]


def test_the_check_finds_a_broken_invariant(tmp_path):
    """The same check on a spec whose window bound is too tight must fail: the flow can fail."""
    def tighten(m, dut):
        with m.If(dut.measure.done & (dut.measure.mode == Mode.DTOA) & dut.measure.valid[1]):
            m.d.comb += Assert(dut.measure.delay[1] == 0, "deliberately false")
    result = check(CaptureSpec(mutate=tighten), tmp_path, depth=30)
    assert "DONE (FAIL" in result.stdout, result.stdout[-3000:]


def test_a_second_measure_is_within_the_depth(tmp_path):
    """Claiming that no second measure ever comes must fail within DEPTH cycles: the guard
    invariant (4) is then checked on real pairs of measures."""
    def one_measure_only(m, dut):
        seen = Signal()
        with m.If(dut.measure.done):
            m.d.sync += seen.eq(1)
            m.d.comb += Assert(~seen, "deliberately false: a second measure")
    result = check(CaptureSpec(mutate=one_measure_only), tmp_path)
    assert "DONE (FAIL" in result.stdout, result.stdout[-3000:]
