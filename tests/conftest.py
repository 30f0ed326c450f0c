"""Test configuration.

* ``tests/`` is importable so test modules can share ``random_trees``.
* Under CI (``CI`` set) hypothesis runs derandomised, so a run is reproducible;
  locally it explores new examples each time.
* Figures are drawn headless (Agg).
"""

import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from hypothesis import settings  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
