"""The settings description: one table that the register map, the layouts and the seconds API read."""

import pytest
from amaranth import Shape
from amaranth.sim import Simulator

from hdl.params import ReceiveParams
from hdl.settings import SETTINGS, Settings, settings_defaults, settings_layout
from soc.cpu import SoftCPU, WishboneMaster
from soc.regfile import RegisterFile
from soc.regmap import Access, RegisterMap


P = ReceiveParams()


@pytest.mark.parametrize("params", [P, ReceiveParams(clk_freq=1e6, channels=4, max_window_s=0.01)])
def test_register_map_fields_come_from_the_description(params):
    rm = RegisterMap(params)
    layout = settings_layout(params)
    defaults = settings_defaults(params)
    for s in SETTINGS:
        register, field = rm.setting_location(s.name)
        f = rm[register].field(field)
        assert f.width == Shape.cast(layout.members[s.group].members[s.name]).width
        if s.unit == "strobe":
            assert f.access is Access.W
        else:
            assert (f.minimum, f.maximum) == s.range(params)
            assert f.reset == defaults[s.group][s.name] == s.default(params)
            assert f.doc == s.doc


def test_seconds_become_cycles_at_the_hardware_widths():
    cycles = Settings(window_s=5e-3, guard_s=30e-3, period_min_s=21.25e-6, period_max_s=28.75e-6,
                      min_high_s=0.5e-6, pulses=4).cycles(P)
    assert cycles == {"window": 250_000, "guard": 1_500_000, "period_min": 1062, "period_max": 1438,
                      "min_high": 25, "pulses_required": 4}
    assert Settings().cycles(P) == {}      # nothing given: the reset values stay


@pytest.mark.parametrize("settings, message", [
    (Settings(window_s=1.0), r"^window of 1.0 s is 50000000 cycles at 5e\+07 Hz, which does not fit the 23-bit field"),
    (Settings(period_max_s=100e-6), r"^longest period of 0.0001 s is 5000 cycles .* 12-bit field"),
    (Settings(min_high_s=float("nan")), r"^minimum high time must be a finite, non-negative number of seconds, not nan$"),
    (Settings(period_min_s=0.0), r"^shortest period must be between 1 and 4094, not 0$"),
    (Settings(pulses=0), r"^pulses required must be between 1 and 255, not 0$"),
    (Settings(pulses=True), r"^pulses required must be between 1 and 255, not True$"),
    (Settings(mode="tdoa"), r"^mode must be 'dtoa' or 'toa', not 'tdoa'$"),
])
def test_values_the_hardware_cannot_hold_are_refused(settings, message):
    with pytest.raises(ValueError, match=message):
        settings.cycles(P)


def test_the_firmware_configures_in_seconds():
    regmap = RegisterMap(ReceiveParams(clk_freq=1e6, channels=3, max_window_s=0.01), ring_depth=8)
    dut = RegisterFile(regmap)
    seen = {}

    async def testbench(ctx):
        cpu = SoftCPU(WishboneMaster(ctx, dut.bus, dut.irq, clk_freq=regmap.params.clk_freq), regmap)
        await cpu.boot()
        await cpu.configure(Settings(window_s=400e-6, guard_s=1.5e-3, pulses=5), ctrl=0b011)
        for name in ("WINDOW", "GUARD", "PULSES_REQUIRED", "CTRL"):
            seen[name] = await cpu.read_reg(name)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert seen == {"WINDOW": 400, "GUARD": 1500, "PULSES_REQUIRED": 5, "CTRL": 0b011}
