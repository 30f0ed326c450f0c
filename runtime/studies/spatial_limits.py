"""The largest push a 3-D robot recovers from, on its own plant or on MuJoCo with the sole free.

One push of a 3-D scenario (its point, time and direction) is scaled: its magnitude is bisected
on ``[0, hi]`` N s to ``tol`` (:func:`zmpguard.runtime.running.batch.bisect_largest`, the midpoints
of the planar ``zmpguard limit``), the scenario's other pushes kept. The verdict (``verdict``) is
judged against the real support:

* ``engine="own"``: the welded-sole plant (:func:`~zmpguard.runtime.running.simulate_spatial.simulate_spatial`):
  the run's ``recovered``: the ZMP inside the support polygon, no body point below the ground,
  the final posture within 0.01 rad (the sole cannot lift there, so both verdicts agree);
* ``engine="mujoco"``: MuJoCo with the sole on a free joint
  (:func:`~zmpguard.runtime.contact.validate_spatial.validate_spatial`): ``"recovered"`` (the
  default, the planar validation's): not tipped, no body point in the floor, and at the end
  the sole flat (no corner more than 0.5 mm above the floor) and the posture within 0.01 rad;
  ``"flat"``: recovered and the sole never rolled (no corner ever more than 0.5 mm above the
  floor: the ZMP guarantee kept on real contact throughout).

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
from zmpguard.runtime.running.batch import RunSaturations, bisect_largest
from zmpguard.runtime.setup.scenario_spatial import SpatialPush, SpatialScenario

__all__ = ["SpatialLimit", "ENGINES", "VERDICTS", "SWEEP_KEYS", "verdict_of", "spatial_push_sweep", "scaled_push", "spatial_verdict", "spatial_push_limit", "spatial_push_limits"]

log = logging.getLogger(__name__)

#: where a 3-D push is judged
ENGINES: tuple[str, ...] = ("own", "mujoco")
#: what counts as recovered (see the module doc)
VERDICTS: tuple[str, ...] = ("recovered", "flat")


def verdict_of(summary: dict[str, Any], verdict: str = "recovered") -> bool:
    """Whether a run's summary passes ``verdict`` (one of :data:`VERDICTS`)."""
    if verdict not in VERDICTS:
        raise ScenarioError(f"unknown verdict {verdict!r}; choose one of {', '.join(VERDICTS)}", "verdict")
    ok = bool(summary["recovered"])
    return ok and not summary.get("rolled", False) if verdict == "flat" else ok


@dataclass(frozen=True)
class SpatialLimit(RunSaturations):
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
    verdict: str = "recovered"
    #: per run of ``runs`` (the same order): when a motor first saturated (s; None: never)
    saturated_at: list[float | None] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN becomes None)."""
        return {"law": self.law, "engine": self.engine, "verdict": self.verdict, "index": self.index,
                "point": self.point, "direction": list(self.direction),
                "limit": None if math.isnan(self.limit) else self.limit,
                "tol": self.tol, "bracket_hit": self.bracket_hit, "runs": [list(r) for r in self.runs],
                **self.saturation_dict()}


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
                       engine: str = "own", hi: float = 80.0, tol: float = 0.5, verdict: str = "recovered",
                       progress: Callable[[float, bool], None] | None = None, **kw: Any) -> SpatialLimit:
    """Bisect push ``index`` of ``scenario`` under ``law`` (default: the scenario's) on ``engine``
    for the largest magnitude the robot recovers from under ``verdict`` (see the module doc);
    ``kw`` goes to the run (e.g. ``contact=`` MuJoCo's settings)."""
    verdict_of({"recovered": True}, verdict)  # an unknown verdict is one line before any run
    sc = scenario.with_law(law) if law else scenario
    ps = scaled_push(sc, index, 1.0).pushes[index]
    runs: list[tuple[float, bool]] = []
    sat: list[float | None] = []

    def ok(mag: float) -> bool:
        s = spatial_verdict(build, scaled_push(sc, index, mag), engine, **kw)
        r = verdict_of(s, verdict)
        runs.append((float(mag), r))
        sat.append(s.get("motor_saturated_at"))
        if progress is not None:
            progress(float(mag), r)
        return r

    limit, hit = bisect_largest(ok, float(hi), float(tol))
    log.info("%s %s on %s (%s): push %d limit %.2f N s (%d runs)", build.robot, sc.law, engine, verdict, index, limit,
             len(runs))
    return SpatialLimit(sc.law, engine, index, ps.point, tuple(float(x) for x in ps.impulse),  # type: ignore[arg-type]
                        limit, float(tol), runs, hit, verdict, sat)


#: what :func:`spatial_push_sweep` keeps of each run's summary (the MuJoCo ones are None on the own plant)
SWEEP_KEYS: tuple[str, ...] = ("recovered", "rolled", "max_lift_mm", "final_lift_mm", "max_tilt_deg", "tipped",
                               "final_posture_error", "below_ground_at", "diverged_at", "predicted_failure_at",
                               "motor_saturated_at")


def _sweep_one(args: tuple) -> dict[str, Any]:
    build, scenario, index, engine, mag = args
    s = spatial_verdict(build, scaled_push(scenario, index, mag), engine)
    return {"magnitude": float(mag), **{k: s.get(k) for k in SWEEP_KEYS},
            "flat": verdict_of(s, "flat"), "recovered": verdict_of(s, "recovered")}


def spatial_push_sweep(build: Any, scenario: SpatialScenario, magnitudes: Sequence[float], law: str | None = None, *,
                       index: int = 0, engine: str = "mujoco", executor: Executor | None = None) -> list[dict[str, Any]]:
    """Push ``index`` of ``scenario`` (under ``law``, default the scenario's) at every magnitude
    (N s, along its direction) on ``engine``: per magnitude the run's :data:`SWEEP_KEYS` and both
    verdicts. What a bisection assumes (recovery monotone in the magnitude) is checked here: the
    conservative limit is the largest magnitude below the first failure."""
    from zmpguard.runtime.studies.executors import run_tasks

    sc = scenario.with_law(law) if law else scenario
    scaled_push(sc, index, 1.0)  # a push that does not exist is one line before any run
    tasks = [((build, sc, index, engine, float(m)),) for m in magnitudes]
    return list(run_tasks(executor, _sweep_one, tasks, None))


def _one(args: tuple) -> SpatialLimit:
    build, scenario, law, index, engine, hi, tol, verdict = args
    return spatial_push_limit(build, scenario, law, index=index, engine=engine, hi=hi, tol=tol, verdict=verdict)


def spatial_push_limits(build: Any, scenario: SpatialScenario, laws: Sequence[str], engines: Sequence[str] = ("own",),
                        *, index: int = 0, hi: float = 80.0, tol: float = 0.5, verdict: str = "recovered",
                        executor: Executor | None = None) -> list[SpatialLimit]:
    """:func:`spatial_push_limit` for every law x engine (law-major), on ``executor`` (any
    ``concurrent.futures.Executor``; None: here, serially). Results are in task order."""
    from zmpguard.runtime.studies.executors import run_tasks

    tasks = [(build, scenario, law, index, engine, hi, tol, verdict) for law in laws for engine in engines]
    return list(run_tasks(executor, _one, [(t,) for t in tasks], None))
