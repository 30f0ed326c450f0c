"""Robot descriptions, the symbolic CasADi model, controllers and C code generation.

The names below load on first use, so ``import zmpguard.codegen.description``
(parsing a robot, ``zmpguard robots``) does not import CasADi; only the model,
the controller and the code generator do.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "DEFAULT_MOTOR_K": "zmpguard.codegen.description",
    "Joint": "zmpguard.codegen.description",
    "Link": "zmpguard.codegen.description",
    "RobotDescription": "zmpguard.codegen.description",
    "bundled_robots": "zmpguard.codegen.description",
    "load_description": "zmpguard.codegen.description",
    "PlanarModel": "zmpguard.codegen.model",
    "build_model": "zmpguard.codegen.model",
}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'zmpguard.codegen' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
