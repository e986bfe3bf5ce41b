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


def cmd_verilog(args):
    from amaranth.back import verilog
    from hdl.params import ReceiveParams
    from hdl.receive_path import ReceivePath

    params = ReceiveParams(clk_freq=args.clk_freq, channels=args.channels)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "receive_path.v"
    path.write_text(verilog.convert(ReceivePath(params), name="receive_path"))
    print(f"wrote {path} ({params.channels} channels, {params.clk_freq:g} Hz clock)")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="build.py", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")

    p = sub.add_parser("verilog", help="write the Verilog of the receive path")
    p.add_argument("-o", "--output", default=str(BUILD / "verilog"), metavar="DIR",
                   help="output directory (default: build/verilog)")
    p.add_argument("--channels", type=_positive_int, default=3, metavar="N",
                   help="number of receivers, 2 to 16 (default: 3)")
    p.add_argument("--clk-freq", type=_frequency, default=50e6, metavar="HZ",
                   help="clock frequency in hertz (default: 50e6)")
    p.set_defaults(func=cmd_verilog)

    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (ValueError, TypeError) as error:
        parser.exit(2, f"build.py {args.command}: error: {error}\n")


if __name__ == "__main__":
    sys.exit(main())
