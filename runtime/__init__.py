"""Load compiled zmpguard builds, simulate, analyse and plot (no code generation here).

The main entry points are importable from here (loaded on first use, so that
``import zmpguard.runtime`` stays cheap)::

    from zmpguard.runtime import load_build, load_scenario
    from zmpguard.runtime.simulate import simulate   # (the module shares the name)
"""

from __future__ import annotations

import importlib
from typing import Any

from zmpguard.runtime.errors import *  # noqa: F401,F403
from zmpguard.runtime.errors import __all__ as _errors_all

_LAZY = {
    "load_build": "zmpguard.runtime.library",
    "Build": "zmpguard.runtime.library",
    "load_scenario": "zmpguard.runtime.scenario",
    "Scenario": "zmpguard.runtime.scenario",
    "Push": "zmpguard.runtime.scenario",
    "load_result": "zmpguard.runtime.simulate",
    "SimulationResult": "zmpguard.runtime.simulate",
    "StepLoop": "zmpguard.runtime.steploop",
    "simulate_many": "zmpguard.runtime.batch",
    "push_limit": "zmpguard.runtime.batch",
}

__all__ = list(_errors_all) + sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'zmpguard.runtime' has no attribute {name!r}")
