"""The state one benchmark run shares between its sections."""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import Scenario

__all__ = ["Context", "DEFAULT_SPATIAL_ROBOT"]

#: the 3-D robot of the 3-D sections when ``--robot`` is planar and their setting names none
DEFAULT_SPATIAL_ROBOT = "talos3d"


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
        native: the ``--native`` variant: builds with ``-O3 -march=native`` and the C++ peers with
            :data:`zmpguard.bench.peer.PEER_FLAGS_NATIVE` (portable flags otherwise).
    """

    robot: str
    quick: bool
    cfg: dict[str, Any]
    build_root: "str | os.PathLike[str] | None" = None
    say: Callable[[str], None] = lambda msg: None
    R: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    native: bool = False
    _build: Any = None
    _scenario: Scenario | None = None
    _reference: tuple[np.ndarray, np.ndarray] | None = None
    #: the compiled C++ peer of this run, ``(executable or None, record)`` (see ``peer_section``)
    peer: Any = None
    _kind: str | None = None

    @property
    def kind(self) -> str:
        """The model kind of :attr:`robot` (``"planar"`` or ``"spatial"``), from its description
        (parsed without CasADi, before anything is built)."""
        if self._kind is None:
            from zmpguard.codegen.description import load_description
            from zmpguard.runtime.kinds import kind_of

            self._kind = kind_of(load_description(self.robot))
        return self._kind

    def spatial_robot(self, setting: str) -> str:
        """The 3-D robot of a 3-D section: the configuration key ``setting`` when it names one,
        else ``--robot`` when it is a 3-D robot, else :data:`DEFAULT_SPATIAL_ROBOT`."""
        from zmpguard.runtime.kinds import SPATIAL

        named = self.cfg.get(setting)
        if named is not None:
            return str(named)
        return self.robot if self.kind == SPATIAL else DEFAULT_SPATIAL_ROBOT

    def build_options(self) -> Any:
        """The build options of this run's builds (``--native``: ``-O3 -march=native``)."""
        from zmpguard.codegen.key import BuildOptions

        return BuildOptions(opt_level=3, native=True) if self.native else BuildOptions()

    def load(self, robot: Any) -> Any:
        """A warm build of ``robot`` with this run's options (built when missing)."""
        from zmpguard.runtime.loading.library import load_build

        return load_build(robot, self.build_root, options=self.build_options())

    @property
    def reps(self) -> int:
        """Repeats of the fast measurements."""
        return int(self.cfg["repeats"])

    def build(self) -> Any:
        """The planar robot's warm build (loaded once; records load time and toolchain). Only the sections
        that read a planar robot call it; :func:`zmpguard.bench.run.refuse_planar_sections` refuses them for a
        3-D :attr:`robot` before anything is built."""
        if self._build is None:
            from zmpguard.runtime.loading.library import load_build

            self.say(f"loading the {self.robot} build")
            t0 = time.perf_counter()
            self._build = load_build(self.robot, self.build_root, options=self.build_options())
            self.R["first_load_s"] = time.perf_counter() - t0
            self.R["build_path"] = str(self._build.path)
            import casadi as ca

            m = self.R.setdefault("machine", machine())
            m["casadi"] = ca.__version__
            m["compiler"] = (self._build.manifest.get("compiler") or {}).get("version")
            m["flags"] = self._build.manifest.get("flags")
        return self._build

    def scenario(self) -> Scenario:
        """The benchmark scenario: ``one_leg_push_paper`` for humanoid8 (the paper's law, which the Python
        and Pinocchio references implement), else the robot's default."""
        if self._scenario is None:
            from zmpguard.runtime.setup.scenario import default_scenario

            name = "one_leg_push_paper" if self.robot == "humanoid8" else default_scenario(self.robot)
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
