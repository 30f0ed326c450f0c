"""MkDocs hook: the import package ``zmpguard`` as one folder tree, for mkdocstrings.

The repository maps ``zmpguard.codegen`` to ``codegen/``, ``zmpguard.runtime`` to
``runtime/`` and so on (``package-dir`` in ``pyproject.toml``), which griffe (the
static reader behind mkdocstrings) cannot follow. Before each build this hook lays
``build/docs-src/zmpguard/`` out as the installed package looks, with symbolic links
to the sources, read from ``pyproject.toml`` so there is one source of the mapping;
``mkdocs.yml`` points mkdocstrings there.
"""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "build" / "docs-src"


def on_startup(**_: Any) -> None:
    mapping = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    if SRC.exists():
        shutil.rmtree(SRC)
    top = SRC / "zmpguard"
    top.mkdir(parents=True)
    for f in (ROOT / mapping["zmpguard"]).iterdir():
        if f.suffix == ".py" and f.name != "__main__.py":
            (top / f.name).symlink_to(f)
    for name, folder in mapping.items():
        if name != "zmpguard":
            (SRC / name.replace(".", "/")).symlink_to(ROOT / folder, target_is_directory=True)
