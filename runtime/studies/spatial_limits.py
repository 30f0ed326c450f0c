"""The largest push a 3-D robot recovers from, on its own plant or on MuJoCo with the sole free.

One push of a 3-D scenario (its point, time and direction) is scaled: its magnitude is bisected
on ``[0, hi]`` N s to ``tol`` (:func:`zmpguard.runtime.running.batch.bisect_largest`, the midpoints
of the planar ``zmpguard limit``), the scenario's other pushes kept. The verdict is the run's own
``recovered``, judged against the real support:

* ``engine="own"``: the welded-sole plant (:func:`~zmpguard.runtime.running.simulate_spatial.simulate_spatial`):
  the ZMP inside the support polygon, no body point below the ground, the final posture within
  0.01 rad;
* ``engine="mujoco"``: MuJoCo with the sole on a free joint
  (:func:`~zmpguard.runtime.contact.validate_spatial.validate_spatial`): no sole corner lifted more
  than 0.5 mm, no body point in the floor, the final posture within 0.01 rad.

Recovery is assumed monotone in the magnitude along the direction (``bracket_hit``: ``hi`` itself
recovered; NaN: the scenario fails even with this push at 0).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.running.batch import bisect_largest
from zmpguard.runtime.setup.scenario_spatial import SpatialPush, SpatialScenario

__all__ = ["SpatialLimit", "ENGINES", "scaled_push", "spatial_verdict", "spatial_push_limit", "spatial_push_limits"]

log = logging.getLogger(__name__)

#: where a 3-D push is judged
ENGINES: tuple[str, ...] = ("own", "mujoco")


@dataclass(frozen=True)
class SpatialLimit:
    """The largest recoverable magnitude (N s) of one push under one law on one engine, with the
    runs of the bisection ``(magnitude, recovered)``."""

    law: str
    engine: str
    index: int
    point: str
    direction: tuple[float, float, float]
    limit: float
    tol: float
    runs: list[tuple[float, bool]] = field(default_factory=list)
    bracket_hit: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN becomes None)."""
        return {"law": self.law, "engine": self.engine, "index": self.index, "point": self.point,
                "direction": list(self.direction), "limit": None if math.isnan(self.limit) else self.limit,
                "tol": self.tol, "bracket_hit": self.bracket_hit, "runs": [list(r) for r in self.runs]}


def scaled_push(scenario: SpatialScenario, index: int, magnitude: float) -> SpatialScenario:
    """``scenario`` with push ``index`` scaled to ``magnitude`` N s along its own direction."""
    if not 0 <= index < len(scenario.pushes):
        raise ScenarioError(f"the scenario has {len(scenario.pushes)} push(es); push {index} does not exist",
                            "push")
    ps = scenario.pushes[index]
    d = np.asarray(ps.impulse, dtype=float)
    norm = float(np.linalg.norm(d))
    if norm == 0:
        raise ScenarioError(f"push {index} has no direction (a zero impulse); give it one", f"pushes[{index}]")
    new = SpatialPush(ps.t, ps.point, tuple(float(x) for x in d / norm * float(magnitude)))  # type: ignore[arg-type]
    pushes = list(scenario.pushes)
    pushes[index] = new
    return dataclasses.replace(scenario, pushes=tuple(pushes))


def spatial_verdict(build: Any, scenario: SpatialScenario, engine: str = "own", **kw: Any) -> dict[str, Any]:
    """The summary of one run of ``scenario`` on ``engine`` (its ``recovered`` is the verdict)."""
    from zmpguard.runtime.studies.spatial_demo import run_spatial_scenario, validate_spatial_scenario

    if engine == "own":
        return run_spatial_scenario(build, scenario, **kw).summary
    if engine == "mujoco":
        return validate_spatial_scenario(build, scenario, **kw).summary
    raise ScenarioError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}", "engine")


def spatial_push_limit(build: Any, scenario: SpatialScenario, law: str | None = None, *, index: int = 0,
                       engine: str = "own", hi: float = 80.0, tol: float = 0.5,
                       progress: Callable[[float, bool], None] | None = None, **kw: Any) -> SpatialLimit:
    """Bisect push ``index`` of ``scenario`` under ``law`` (default: the scenario's) on ``engine``
    for the largest magnitude the robot recovers from (see the module doc); ``kw`` goes to the run
    (e.g. ``contact=`` MuJoCo's settings)."""
    sc = scenario.with_law(law) if law else scenario
    ps = scaled_push(sc, index, 1.0).pushes[index]
    runs: list[tuple[float, bool]] = []

    def ok(mag: float) -> bool:
        r = bool(spatial_verdict(build, scaled_push(sc, index, mag), engine, **kw)["recovered"])
        runs.append((float(mag), r))
        if progress is not None:
            progress(float(mag), r)
        return r

    limit, hit = bisect_largest(ok, float(hi), float(tol))
    log.info("%s %s on %s: push %d limit %.2f N s (%d runs)", build.robot, sc.law, engine, index, limit, len(runs))
    return SpatialLimit(sc.law, engine, index, ps.point, tuple(float(x) for x in ps.impulse),  # type: ignore[arg-type]
                        limit, float(tol), runs, hit)


def _one(args: tuple) -> SpatialLimit:
    build, scenario, law, index, engine, hi, tol = args
    return spatial_push_limit(build, scenario, law, index=index, engine=engine, hi=hi, tol=tol)


def spatial_push_limits(build: Any, scenario: SpatialScenario, laws: Sequence[str], engines: Sequence[str] = ("own",),
                        *, index: int = 0, hi: float = 80.0, tol: float = 0.5,
                        executor: Executor | None = None) -> list[SpatialLimit]:
    """:func:`spatial_push_limit` for every law x engine (law-major), on ``executor`` (any
    ``concurrent.futures.Executor``; None: here, serially). Results are in task order."""
    from zmpguard.runtime.studies.executors import run_tasks

    tasks = [(build, scenario, law, index, engine, hi, tol) for law in laws for engine in engines]
    return list(run_tasks(executor, _one, [(t,) for t in tasks], None))
