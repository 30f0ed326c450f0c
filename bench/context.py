"""The state one benchmark run shares between its sections."""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import Scenario

__all__ = ["Context"]


@dataclass
class Context:
    """What a section reads and writes.

    Attributes:
        robot: robot of the step and scenario benchmarks.
        quick: the ``--quick`` configuration is in force.
        cfg: the run configuration (every section's keys, see ``registry.defaults``).
        build_root: root of the warm builds (None: the default root).
        say: progress callback (one short message per stage).
        R: the result dict (JSON-ready values only).
        notes: method notes printed under the report.
    """

    robot: str
    quick: bool
    cfg: dict[str, Any]
    build_root: "str | os.PathLike[str] | None" = None
    say: Callable[[str], None] = lambda msg: None
    R: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    _build: Any = None
    _scenario: Scenario | None = None
    _reference: tuple[np.ndarray, np.ndarray] | None = None
    #: the compiled C++ peer of this run, ``(executable or None, record)`` (see ``peer_section``)
    peer: Any = None

    @property
    def reps(self) -> int:
        """Repeats of the fast measurements."""
        return int(self.cfg["repeats"])

    def build(self) -> Any:
        """The robot's warm build (loaded once; records load time and toolchain)."""
        if self._build is None:
            from zmpguard.runtime.loading.library import load_build

            self.say(f"loading the {self.robot} build")
            t0 = time.perf_counter()
            self._build = load_build(self.robot, self.build_root)
            self.R["first_load_s"] = time.perf_counter() - t0
            self.R["build_path"] = str(self._build.path)
            import casadi as ca

            m = self.R.setdefault("machine", machine())
            m["casadi"] = ca.__version__
            m["compiler"] = (self._build.manifest.get("compiler") or {}).get("version")
            m["flags"] = self._build.manifest.get("flags")
        return self._build

    def scenario(self) -> Scenario:
        """The benchmark scenario: ``one_leg_push`` for humanoid8, else the robot's default."""
        if self._scenario is None:
            from zmpguard.runtime.setup.scenario import default_scenario

            name = "one_leg_push" if self.robot == "humanoid8" else default_scenario(self.robot)
            self._scenario = Scenario(self.build(), name)
            self.R["scenario"] = self._scenario.info()
        return self._scenario

    def reference(self) -> tuple[np.ndarray, np.ndarray]:
        """The compiled trajectory of the scenario, ``(xp (3n, N+1), log (nlog, N))``:
        what every other implementation is checked against."""
        if self._reference is None:
            from zmpguard.bench.scenario import whole

            self._reference = whole(self.build(), self.scenario())
        return self._reference

    def check(self, result: dict[str, Any]) -> dict[str, Any]:
        """Record one agreement check (see ``common.compare``)."""
        self.R.setdefault("checks", []).append(result)
        return result


def machine() -> dict[str, Any]:
    """Python, platform, CPU count and NumPy version."""
    return {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count(),
            "numpy": np.__version__}
