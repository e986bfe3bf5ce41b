"""Which tier of the suite is running, for the property tests that scale with it.

`make test` (the contributor's tier, ``-m "not slow"``) runs the costliest property tests
with an eighth of their examples; `make check` (and CI, and any other pytest run) runs them
all. Hypothesis keeps the examples that ever failed in its database (``.hypothesis/``) and
replays them first on every run, so a failure found by either tier is not lost by the other.
"""

#: Set by tests/conftest.py (pytest_configure, before any test module is imported).
QUICK = False


def examples(full):
    """Hypothesis ``max_examples`` for a property test whose full run is ``full`` examples."""
    return max(2, full // 8) if QUICK else full
