"""Load compiled zmpguard builds, simulate, analyse and plot (no code generation here).

The main entry points are importable from here (loaded on first use, so that
``import zmpguard.runtime`` stays cheap)::

    from zmpguard.runtime import load_build, load_scenario
    from zmpguard.runtime.simulate import simulate   # (the module shares the name)

Layout, by stage (each subpackage's docstring says what it holds and what it may import;
a stage imports only the base and the stages before it):

* the base, at this level: the contracts every layer shares, the code generator included
  (``errors``, ``params``, ``spatial`` (the 3-D layouts), ``manifest``, ``files``,
  ``inputs``, ``defaults``, ``bundled``) and the bundled data (``scenarios/``,
  ``scenarios_spatial/``, ``schemas/``);
* ``loading``: find, load and call a compiled build;
* ``setup``: scenario files and desired trajectories;
* ``running``: the own plant (simulate), the controller as a plug-in, the step loop, batches;
* ``contact``: MuJoCo validation and the MJCF model;
* ``views``: figures of runs, animations, the HTML report;
* ``studies``: margins, Monte Carlo, the failure criterion, phase analysis, executors,
  the demos, and their figures.

The modules' earlier paths (``zmpguard.runtime.simulate``, ``zmpguard.runtime.library``,
...: the README's import paths) keep working: :data:`MOVED` maps each to its module, and
importing the old path gives the very same module object (not a copy), so ``isinstance``,
monkeypatching and pickling see one module.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from types import ModuleType
from typing import Any

from zmpguard.runtime.errors import *  # noqa: F401,F403
from zmpguard.runtime.errors import __all__ as _errors_all

#: earlier module name (``zmpguard.runtime.<name>``) -> its module in the stage layout
#: (``zmpguard.runtime.<stage>.<name>``): the one table of the old import paths
MOVED: dict[str, str] = {
    "library": "loading.library",
    "scenario": "setup.scenario",
    "scenario_spatial": "setup.scenario_spatial",
    "trajectory": "setup.trajectory",
    "estimation": "setup.estimation",
    "backup_settings": "setup.backup_settings",
    "simulate": "running.simulate",
    "simulate_spatial": "running.simulate_spatial",
    "steploop": "running.steploop",
    "controller": "running.controller",
    "estimator": "running.estimator",
    "batch": "running.batch",
    "backup": "running.backup",
    "validate": "contact.validate",
    "validate_spatial": "contact.validate_spatial",
    "mjcf": "contact.mjcf",
    "mujoco_result": "contact.mujoco_result",
    "validate_backup": "contact.validate_backup",
    "plots": "views.plots",
    "constraint_plots": "views.constraint_plots",
    "spatial_plots": "views.spatial_plots",
    "validate_plots": "views.validate_plots",
    "figures": "views.figures",
    "animate": "views.animate",
    "report": "views.report",
    "report_spatial": "views.report_spatial",
    "runinfo": "views.runinfo",
    "polygon_run": "views.polygon_run",
    "backup_plots": "views.backup_plots",
    "margins": "studies.margins",
    "spatial_limits": "studies.spatial_limits",
    "spatial_studies": "studies.spatial_studies",
    "montecarlo": "studies.montecarlo",
    "failure": "studies.failure",
    "phase": "studies.phase",
    "executors": "studies.executors",
    "probes": "studies.probes",
    "verdict": "running.verdict",
    "actuators": "studies.actuators",
    "margin_plots": "studies.margin_plots",
    "phase_plots": "studies.phase_plots",
    "demo": "studies.demo",
    "spatial_demo": "studies.spatial_demo",
    "robustness": "studies.robustness",
}

_LAZY = {
    "load_build": "zmpguard.runtime.loading.library",
    "Build": "zmpguard.runtime.loading.library",
    "load_scenario": "zmpguard.runtime.setup.scenario",
    "Scenario": "zmpguard.runtime.setup.scenario",
    "Push": "zmpguard.runtime.setup.scenario",
    "load_result": "zmpguard.runtime.running.simulate",
    "SimulationResult": "zmpguard.runtime.running.simulate",
    "StepLoop": "zmpguard.runtime.running.steploop",
    "simulate_many": "zmpguard.runtime.running.batch",
    "push_limit": "zmpguard.runtime.running.batch",
}

__all__ = list(_errors_all) + sorted(_LAZY) + ["MOVED"]


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports ``zmpguard.runtime.<old>`` as the module :data:`MOVED` names (the same object)."""

    def __init__(self) -> None:
        self._specs: dict[str, Any] = {}  # alias -> the module's own spec, while the alias is imported

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        prefix, _, name = fullname.rpartition(".")
        if prefix != __name__ or name not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(f"{__name__}.{MOVED[spec.name.rpartition('.')[2]]}")
        self._specs[spec.name] = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # the import system has just set the alias's spec on the module: give it back its own
        for alias, own in list(self._specs.items()):
            if own.name == module.__name__:
                module.__spec__ = self._specs.pop(alias)


if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedFinder())


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in MOVED:  # ``zmpguard.runtime.simulate`` as an attribute, before any import of it
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'zmpguard.runtime' has no attribute {name!r}")
