"""Write pyvcd.vcd with pyvcd's VCDWriter: the same burst as icarus-tb.v (one 8-pulse
40 kHz burst, rx1 1 us and rx2 2.5 us after rx0), beside an integer, a real and a string
variable that a reader must pass over."""

from vcd import VCDWriter

with open("pyvcd.vcd", "w") as f, VCDWriter(f, timescale="1 ns", date="today") as w:
    rx = [w.register_var("bench.frontend", f"rx{k}", "wire", size=1, init=0) for k in range(3)]
    pulse = w.register_var("bench", "pulse", "integer", size=8, init=0)
    level = w.register_var("bench", "amplitude", "real", init=0.0)
    phase = w.register_var("bench", "phase", "string", init="idle")
    w.change(phase, 0, "idle")
    events = []
    for k, start in enumerate((100_000, 101_000, 102_500)):
        for n in range(8):
            events += [(start + 25_000 * n, k, 1), (start + 25_000 * n + 12_500, k, 0)]
    for n, (t, k, v) in enumerate(sorted(events)):
        w.change(rx[k], t, v)
        if k == 0 and v:
            w.change(pulse, t, n // 6 + 1)
            w.change(level, t, 0.5 + 0.01 * n)
            w.change(phase, t, "burst")
    w.change(phase, 400_000, "done")
