import sys
from pathlib import Path

# The tests import the project's packages from the checkout and the helpers next to them.
ROOT = Path(__file__).resolve().parent.parent
for path in (ROOT, ROOT / "tests"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
