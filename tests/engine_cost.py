"""The area of the event-driven front and train engine (issue 33), synthesized alone:
:class:`hdl.edge_stamp.EdgeStamps` + :class:`hdl.train_engine.TrainEngine` at the
receiver's parameters for a clock (default 50 MHz: 12-bit periods, 8-bit counts, 32-bit
timestamps, the edges of the first 8 pulses), the service period the least the engine takes, through Yosys
``synth_xilinx -flatten -family xc3sa`` (YoWASP), counted as a map report counts cells.

Run from the project's root: ``python -m tests.engine_cost 3 16`` (channel counts; each
with the edges of K = 8 pulses and without, K = 0, and with the quiet events and without;
``--edges K``, ``--quiet``, ``--no-quiet`` for one of each).
Not a test: it only prints the figures the design notes quote
(``docs/gateware-redesign.md``).
"""

import sys

from amaranth import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from hdl.edge_stamp import EdgeStamps
from hdl.params import ReceiveParams
from hdl.settings import group_layout
from hdl.train_engine import ENGINE_LOOP, TrainEngine


__all__ = ["front_and_engine", "cost"]

_PRESENTATION = ("present", "channel", "next_channel", "rise", "fall", "rose", "fell", "fall_first", "high", "merged")


def front_and_engine(channels, clk_freq=50e6, timestamp_width=32, ram="lut", edge_pulses=8, quiet=True):
    """A top with the front's comparator inputs, the timestamp and the checker settings
    in, and the engine's events and the front's overload count out."""
    params = ReceiveParams(clk_freq=clk_freq, channels=max(2, channels), timestamp_width=timestamp_width)
    period = max(channels, ENGINE_LOOP)
    front = EdgeStamps(channels, period=period)
    engine = TrainEngine(channels=channels, period=period, width=front.width, period_width=params.period_width,
                         pulse_width=params.pulse_width, timestamp_width=timestamp_width, ram=ram,
                         edge_pulses=edge_pulses, quiet=quiet)
    events = {name: Out(member.shape) for name, member in engine.signature.members.items()
              if member.flow == wiring.Out}

    class FrontAndEngine(wiring.Component):
        def __init__(self):
            super().__init__({"rx": In(channels), "timestamp": In(timestamp_width),
                              "settings": In(group_layout("checker", period_width=params.period_width,
                                                          pulse_width=params.pulse_width,
                                                          edge_count_width=max(1, edge_pulses.bit_length()))),
                              **events, "overloads": Out(16)})

        def elaborate(self, platform):
            m = Module()
            m.submodules.front, m.submodules.engine = front, engine
            m.d.comb += [front.rx.eq(self.rx), front.timestamp.eq(self.timestamp[:front.width]),
                         engine.timestamp.eq(self.timestamp), engine.settings.eq(self.settings),
                         self.overloads.eq(front.overloads)]
            m.d.comb += [getattr(engine, name).eq(getattr(front, name)) for name in _PRESENTATION
                         if name in engine.signature.members]
            m.d.comb += [getattr(self, name).eq(getattr(engine, name)) for name in events]
            return m

    return FrontAndEngine(), period


def cost(channels, **kwargs):
    """The service period and the cell counts (:func:`boards.resources._classify`'s, and the
    wide-function multiplexers MUXF5..8), with every cell type under ``"cells"``; xc3sa,
    flattened, as ``build.py synth`` synthesizes."""
    from boards.resources import _classify, _yosys_stat

    design, period = front_and_engine(channels, **kwargs)
    cells = _yosys_stat(design, "synth_xilinx -flatten -family xc3sa")["design"]["num_cells_by_type"]
    muxf = sum(n for cell, n in cells.items() if cell.startswith("MUXF"))
    return period, {**_classify(cells), "muxf": muxf, "cells": dict(sorted(cells.items()))}


if __name__ == "__main__":
    # Channel counts; "--edges K" (one K instead of 8 and 0), "--quiet" or "--no-quiet" (one
    # instead of both).
    args, edges, quiets = sys.argv[1:], [8, 0], [True, False]
    if "--edges" in args:
        at = args.index("--edges")
        edges = [int(args[at + 1])]
        del args[at:at + 2]
    for flag, value in (("--quiet", True), ("--no-quiet", False)):
        if flag in args:
            args.remove(flag)
            quiets = [value]
    for n in map(int, args or ["3", "16"]):
        for q in quiets:
            for k in edges:
                period, figures = cost(n, edge_pulses=k, quiet=q)
                cells = figures.pop("cells")
                print(f"{n} channels, edges K = {k}, quiet {'on' if q else 'off'}, service period {period}: "
                      + ", ".join(f"{name} {v}" for name, v in figures.items()))
                print("    " + ", ".join(f"{name} {v}" for name, v in cells.items() if not name.startswith("$")))
