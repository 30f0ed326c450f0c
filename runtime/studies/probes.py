"""One probe push on a scenario, and the verdict of the run it makes.

A probe is an impulse of ``impulse`` N s at a named body point at time ``time``
(s), pointing in the sagittal plane at ``direction_deg`` measured from +x toward
+z: 0 pushes forward, 90 up, 180 backward (a push from the front), 270 down.
It replaces the scenario's own pushes, so that a study measures one disturbance
at a time. The verdict is the simulation summary's ``recovered`` field
(:func:`zmpguard.runtime.simulate.summarize`, judged against the real support):
:func:`run_probe` returns that summary, and the studies compute the same verdict
lean (:mod:`zmpguard.runtime.verdict`, :func:`probe_verdict`), which tests hold
equal to the summary's push for push.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.running.simulate import WHOLE_RUN, simulate
from zmpguard.runtime.setup.scenario import LAW_CODES, Push, Scenario

__all__ = ["check_bracket", "check_count", "MAX_SEARCH_IMPULSE", "MAX_BISECTIONS", "MAX_STUDY_STEPS", "direction_vector", "pushable_points", "check_points", "check_times", "probe_push", "probe_scenario",
           "probe_verdict", "run_probe",
           "law_scenarios", "finite_or_none", "LAWS"]

#: corrective laws a study can compare (``off``: nominal control only)
LAWS = tuple(LAW_CODES)

# the bisection's bracket checks live with the bisection (running/batch.py: a running stage
# may not import a study); re-exported here for the studies
from zmpguard.runtime.running.batch import MAX_BISECTIONS, MAX_SEARCH_IMPULSE, check_bracket  # noqa: E402


#: the most controller steps one study may run (cases x laws x steps per run): at about
#: 2 us a compiled humanoid8 step on one core that is some 10 hours
MAX_STUDY_STEPS = 2.0e10


def check_count(value: Any, option: str, hi: int, why: str, error: Any = ScenarioError) -> int:
    """``value`` as a whole number in ``[1, hi]``, else ``error`` naming ``option`` and ``why``
    the bound is there (the memory or time it implies)."""
    from zmpguard.runtime.inputs import excerpt, number

    x = number(value, option, error)
    if x != int(x):
        raise error(f"expected a whole number, found {excerpt(value)}", option)
    v = int(x)
    if not 1 <= v <= hi:
        raise error(f"{v:,} is outside [1, {hi:,}] ({why})", option)
    return v


def check_study_steps(runs: float, steps_per_run: int, option: str, error: Any = ScenarioError) -> None:
    """Refuse a study of ``runs`` runs of ``steps_per_run`` steps beyond :data:`MAX_STUDY_STEPS`."""
    total = float(runs) * float(steps_per_run)
    if total > MAX_STUDY_STEPS:
        raise error(f"{runs:,.0f} runs of {steps_per_run:,} steps are {total:.3g} controller steps; at most "
                    f"{MAX_STUDY_STEPS:.0e} (about 10 hours on one core): lower it", option)


def direction_vector(direction_deg: float) -> tuple[float, float]:
    """Unit (x, z) of a sagittal direction in degrees from +x toward +z; exact on multiples of 90."""
    r = math.radians(float(direction_deg))
    c, s = math.cos(r), math.sin(r)
    # cos(pi) is exact but sin(pi) is 1.2e-16: snap so that 180 deg is exactly (-1, 0)
    return (0.0 if abs(c) < 1e-12 else c, 0.0 if abs(s) < 1e-12 else s)


def pushable_points(build: Any) -> list[str]:
    """Named points a push can act on: every named point except the stance foot's own
    (the root link is welded to the ground) and the ``joint:*`` frames."""
    root = set((build.description["links"][0].get("points") or {}) if build.description else ())
    return [p for p in build.point_names if not p.startswith("joint:") and p not in root]


def check_points(build: Any, points: Sequence[str] | None) -> list[str]:
    """The study's points (default: :func:`pushable_points`), each checked."""
    allowed = pushable_points(build)
    if points is None or len(points) == 0:
        return allowed
    out = []
    for p in points:
        if p not in allowed:
            raise ScenarioError(f"no pushable point {p!r} on {build.robot}; choose from {', '.join(allowed)}",
                                "points")
        if p not in out:
            out.append(p)
    return out


def check_times(scenario: Scenario, times: Sequence[float] | None) -> list[float]:
    """The push times (default: the scenario's first push, else a third of its duration), each checked."""
    if times is None or len(times) == 0:
        times = [scenario.pushes[0].t] if scenario.pushes else [scenario.duration / 3.0]
    out = []
    for t in times:
        t = float(t)
        if not math.isfinite(t) or t < 0 or t >= scenario.duration:
            raise ScenarioError(f"push time {t:g} s is outside the run [0, {scenario.duration:g}) s", "times")
        out.append(t)
    return out


def probe_push(point: str, direction_deg: float, impulse: float, time: float) -> Push:
    """The probe push: ``impulse`` N s at ``point`` at ``time`` s toward ``direction_deg``."""
    ux, uz = direction_vector(direction_deg)
    m = float(impulse)
    return Push(t=float(time), point=point, impulse=(ux * m, uz * m))


def probe_scenario(base: Scenario, point: str, direction_deg: float, impulse: float, time: float) -> Scenario:
    """``base`` with its pushes replaced by the one probe push."""
    return base.with_pushes([probe_push(point, direction_deg, impulse, time)])


def probe_verdict(trunk: Any, point: str, direction_deg: float, impulse: float, time: float,
                  stop_at_failure: bool = True) -> Any:
    """The lean :class:`~zmpguard.runtime.verdict.Verdict` of one probe on ``trunk``
    (a :class:`~zmpguard.runtime.verdict.Trunk` of the probed scenario)."""
    return trunk.verdict([probe_push(point, direction_deg, impulse, time)], stop_at_failure)


def run_probe(build: Any, base: Scenario, point: str, direction_deg: float, impulse: float,
              time: float) -> dict[str, Any]:
    """Simulate one probe; returns the run's summary (``summary["recovered"]`` is the verdict)."""
    sc = probe_scenario(base, point, direction_deg, impulse, time)
    return simulate(build, sc, chunk=WHOLE_RUN, warn=False).summary


def law_scenarios(scenario: Scenario, laws: Sequence[str]) -> dict[str, Scenario]:
    """The scenario without pushes under each law (validated)."""
    out = {}
    for law in laws:
        if law not in LAWS:
            raise ScenarioError(f"unknown law {law!r}; choose one of {', '.join(LAWS)}", "law")
        out[law] = scenario.with_law(law).with_pushes([])
    return out


def finite_or_none(x: float) -> float | None:
    """JSON has no NaN: None for a NaN."""
    return None if x is None or (isinstance(x, float) and np.isnan(x)) else float(x)
