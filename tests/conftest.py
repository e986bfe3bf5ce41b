import sys
from pathlib import Path

# The tests import the project's packages from the checkout and the helpers next to them.
ROOT = Path(__file__).resolve().parent.parent
for path in (ROOT, ROOT / "tests"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))


import pytest


@pytest.fixture(scope="session", autouse=True)
def yowasp_ready():
    """Every YoWASP tool compiled before any test runs one (each xdist worker waits on the
    same machine-wide lock; see toolchain.warm_yowasp)."""
    from toolchain import warm_yowasp
    warm_yowasp()
