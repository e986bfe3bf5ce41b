#!/usr/bin/env python3
"""The project's command line: `python build.py SUBCOMMAND --help` tells each one's options."""

import argparse
import sys
from pathlib import Path


BUILD = Path(__file__).resolve().parent / "build"


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, not {text!r}") from None
    return value


def _frequency(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frequency in hertz, not {text!r}") from None
    return value


def _regmap(args):
    from hdl.params import ReceiveParams
    from soc.regmap import RegisterMap
    return RegisterMap(ReceiveParams(clk_freq=args.clk_freq, channels=args.channels),
                       ring_depth=args.ring_depth)


def cmd_verilog(args):
    from amaranth.back import verilog
    from soc.peripheral import Peripheral

    regmap = _regmap(args)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "peripheral.v"
    path.write_text(verilog.convert(Peripheral(regmap), name="peripheral"))
    p = regmap.params
    print(f"wrote {path} ({p.channels} channels, {p.clk_freq:g} Hz clock, "
          f"{regmap.ring_depth}-record ring)")


def cmd_regmap(args):
    from soc.export import export

    text = export(_regmap(args), args.format)
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)


def _add_hardware_options(p):
    p.add_argument("--channels", type=_positive_int, default=3, metavar="N",
                   help="number of receivers, 2 to 16 (default: 3)")
    p.add_argument("--clk-freq", type=_frequency, default=50e6, metavar="HZ",
                   help="clock frequency in hertz (default: 50e6)")
    p.add_argument("--ring-depth", type=_positive_int, default=16, metavar="K",
                   help="records kept in the RAM ring, a power of two from 2 to 256 (default: 16)")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="build.py", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")

    p = sub.add_parser("verilog", help="write the Verilog of the peripheral (receive path, registers, bus)")
    p.add_argument("-o", "--output", default=str(BUILD / "verilog"), metavar="DIR",
                   help="output directory (default: build/verilog)")
    _add_hardware_options(p)
    p.set_defaults(func=cmd_verilog)

    p = sub.add_parser("regmap", help="export the register map")
    p.add_argument("--format", choices=["md", "json", "c", "svd"], default="md",
                   help="Markdown table, JSON, C header or CMSIS-SVD (default: md)")
    p.add_argument("-o", "--output", metavar="FILE", help="write to FILE instead of standard output")
    _add_hardware_options(p)
    p.set_defaults(func=cmd_regmap)

    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (ValueError, TypeError) as error:
        parser.exit(2, f"build.py {args.command}: error: {error}\n")


if __name__ == "__main__":
    sys.exit(main())
