"""The YAML files shipped inside the package (bundled robots and scenarios): their
names and their text.

A bundled file is ``<folder>/<name>.yaml`` in a package's data (e.g. the folder
``scenarios`` of ``zmpguard.runtime``); it is named by its stem.
"""

from __future__ import annotations

from importlib import resources

__all__ = ["bundled_names", "bundled_text"]


def bundled_names(package: str, folder: str) -> list[str]:
    """The names of the YAML files in ``folder`` of ``package``, sorted (none when the
    folder is absent)."""
    root = resources.files(package) / folder
    if not root.is_dir():
        return []
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def bundled_text(package: str, folder: str, name: str) -> str:
    """The text (UTF-8) of the bundled file ``name`` in ``folder`` of ``package``."""
    return (resources.files(package) / folder / f"{name}.yaml").read_text(encoding="utf-8")
