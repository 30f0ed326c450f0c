"""zmpguard: invariance-controlled ZMP balance for planar legged robots.

The work is in the subpackages (imported on demand, nothing here loads them):

* :mod:`zmpguard.codegen`: robot descriptions, the symbolic CasADi model, the
  controllers and the C code generator;
* :mod:`zmpguard.runtime`: loading compiled builds, simulation, analysis, figures;
* :mod:`zmpguard.cli`: the ``zmpguard`` command (also ``python -m zmpguard``).
"""

from __future__ import annotations

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("zmpguard")
        except PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
            return "0+unknown"
    raise AttributeError(f"module 'zmpguard' has no attribute {name!r}")
