"""Test configuration: make ``tests/`` importable so test modules can share
``random_trees`` (no fixtures live here)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
