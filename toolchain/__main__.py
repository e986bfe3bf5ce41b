"""``python -m toolchain warm``: compile every YoWASP tool once, serially (the set-up step)."""

import sys

from . import warm_yowasp


if __name__ == "__main__":
    if sys.argv[1:] != ["warm"]:
        sys.exit("usage: python -m toolchain warm")
    compiled = warm_yowasp(log=print)
    print(f"YoWASP tools ready ({len(compiled)} compiled now)")
