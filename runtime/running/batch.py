"""Batch runs: many scenarios at once, and the largest recoverable push.

Each run is a :func:`~zmpguard.runtime.simulate.simulate` call whose stretches
run in compiled C; ctypes releases the GIL during those calls, so a thread pool
runs several scenarios in parallel on a multi-core machine.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.kinds import PLANAR, kind_of
from zmpguard.runtime.running.simulate import SimulationResult, simulate
from zmpguard.runtime.setup.scenario import Push, Scenario

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from zmpguard.runtime.loading.library import Build

__all__ = ["bisect_largest", "simulate_many", "RunSaturations", "PushLimit", "push_limit", "push_limits", "scale_push", "check_bracket",
           "MAX_SEARCH_IMPULSE", "MAX_BISECTIONS"]

#: the largest upper end of an impulse search (N s): 10^4 N s stops a 100 t truck at 0.1 m/s,
#: far beyond any push a legged robot survives
MAX_SEARCH_IMPULSE = 1.0e4
#: the most bisection steps of one bracket: 50 halvings take [0, hi] to hi * 9e-16,
#: the spacing of doubles near hi; a smaller tol could never be reached
MAX_BISECTIONS = 50


def check_bracket(hi: Any, tol: Any) -> tuple[float, float]:
    """``(hi, tol)`` of an impulse bisection on ``[0, hi]`` N s to a bracket of ``tol`` N s,
    checked before any run: both finite, ``0 < tol < hi <= MAX_SEARCH_IMPULSE`` and at most
    :data:`MAX_BISECTIONS` halvings (``log2(hi / tol)``, each one a simulation per case).
    :class:`ScenarioError` names the option (``--max``, ``--tol``)."""
    from zmpguard.runtime.inputs import number

    hi, tol = number(hi, "--max", ScenarioError, unit="N s"), number(tol, "--tol", ScenarioError, unit="N s")
    if not 0 < hi <= MAX_SEARCH_IMPULSE:
        raise ScenarioError(f"the search's upper end must be in (0, {MAX_SEARCH_IMPULSE:g}] N s, found {hi:g}", "--max")
    if not tol > 0:
        raise ScenarioError(f"the bracket width must be > 0 N s, found {tol:g} (a bisection to 0 never ends)", "--tol")
    if not tol < hi:
        raise ScenarioError(f"the bracket width {tol:g} N s must be below the search's upper end --max {hi:g} N s",
                            "--tol")
    steps = math.ceil(math.log2(hi / tol))
    if steps > MAX_BISECTIONS:
        raise ScenarioError(f"{tol:g} N s needs {steps} halvings of [0, {hi:g}] N s, at most {MAX_BISECTIONS} (the "
                            f"spacing of doubles); give --tol {hi / 2 ** MAX_BISECTIONS:.2g} or more", "--tol")
    return hi, tol


def simulate_many(
    build: Build,
    scenarios: Sequence[Scenario],
    threads: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> list[SimulationResult]:
    """Simulate every scenario (in order of the input) on ``threads`` threads."""
    done = 0
    total = len(scenarios)
    results: list[SimulationResult | None] = [None] * total

    def one(i: int) -> None:
        results[i] = simulate(build, scenarios[i])

    with ThreadPoolExecutor(max_workers=max(1, int(threads))) as pool:
        for _ in pool.map(one, range(total)):
            done += 1
            if progress is not None:
                progress(done, total)
    return [r for r in results if r is not None]


def scale_push(scenario: Scenario, index: int, magnitude: float) -> Scenario:
    """The scenario with push ``index`` rescaled to ``magnitude`` (N s, finite, at most
    :data:`MAX_SEARCH_IMPULSE`), same direction."""
    from zmpguard.runtime.inputs import number

    magnitude = number(magnitude, "--impulse", ScenarioError, lo=-MAX_SEARCH_IMPULSE, hi=MAX_SEARCH_IMPULSE,
                       unit="N s")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < len(scenario.pushes):
        raise ScenarioError(f"the scenario has {len(scenario.pushes)} pushes; there is no push {index!r}", "--push")
    p = scenario.pushes[index]
    d = np.asarray(p.impulse, dtype=float)
    norm = float(np.linalg.norm(d))
    if norm == 0:
        raise ScenarioError(f"push {index} has no direction (zero impulse)", f"pushes[{index}].impulse")
    new = dataclasses.replace(p, impulse=tuple(float(x) for x in d / norm * magnitude))  # a pulse stays a pulse
    pushes = list(scenario.pushes)
    pushes[index] = new
    return scenario.with_pushes(pushes)


class RunSaturations:
    """What a push-limit bisection keeps of its runs' motors (:class:`PushLimit`, the 3-D
    :class:`~zmpguard.runtime.studies.spatial_limits.SpatialLimit`): per run of ``runs``
    ``(magnitude, recovered)``, in the same order, ``saturated_at`` (when a motor first saturated, s; None:
    never)."""

    runs: list[tuple[float, bool]]
    saturated_at: list[float | None]
    limit: float

    @property
    def limit_saturated_at(self) -> float | None:
        """When a motor first saturated (s) in the run at :attr:`limit` (None: never, or no such run)."""
        return next((s for (m, _r), s in zip(self.runs, self.saturated_at) if m == self.limit), None)

    def saturation_dict(self) -> dict[str, Any]:
        """The JSON fields ``limit_motor_saturated_at`` and ``runs_motor_saturated_at``."""
        return {"limit_motor_saturated_at": self.limit_saturated_at,
                "runs_motor_saturated_at": list(self.saturated_at)}


@dataclass
class PushLimit(RunSaturations):
    """The largest recoverable magnitude (N s) of one push, bracketed to ``tol``.

    ``limit`` recovered and ``limit + tol`` (or less) did not; ``runs`` holds
    (magnitude, recovered) pairs in the order tried. ``limit`` is NaN when the
    scenario is not recovered even with this push at zero (its other pushes, or
    the motion itself, already lose balance).
    """

    law: str
    push: int
    point: str
    limit: float
    tol: float
    runs: list[tuple[float, bool]] = field(default_factory=list)
    bracket_hit: bool = False
    #: per run of ``runs`` (the same order): when a motor first saturated (s; None: never)
    saturated_at: list[float | None] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        limit = None if np.isnan(self.limit) else self.limit  # JSON has no NaN
        return {"law": self.law, "push": self.push, "point": self.point, "limit": limit, "tol": self.tol,
                "bracket_hit": self.bracket_hit, "runs": [[m, r] for m, r in self.runs], **self.saturation_dict()}


def push_limit(
    build: Build,
    scenario: Scenario,
    index: int = 0,
    law: str | None = None,
    hi: float = 100.0,
    tol: float = 0.1,
) -> PushLimit:
    """Bisect the magnitude of push ``index`` for the largest one the robot
    recovers from (the summary's ``recovered``: ZMP kept inside, final posture
    reached, no body point below the ground; on the saturating plant; planar robots judged by
    :class:`~zmpguard.runtime.running.verdict.Trunk`, which equals it). ``law`` overrides the scenario's
    (``off`` for nominal control alone). Assumes recovery is monotone in the
    magnitude over [0, hi]; if ``hi`` itself recovers, ``bracket_hit`` is set.
    """

    hi, tol = check_bracket(hi, tol)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < len(scenario.pushes):
        raise ScenarioError(f"push {index!r} is not one of the scenario's {len(scenario.pushes)} push(es) "
                            f"(0..{len(scenario.pushes) - 1})", "--push")
    from zmpguard.runtime.running.verdict import Trunk

    sc = scenario.with_law(law) if law else scenario
    runs: list[tuple[float, bool]] = []
    sat: list[float | None] = []
    # planar: the summary's verdict without the time series (it stops at the first failure: a fallen robot,
    # whose saturated motors keep it finite, is not run to the end); 3-D: the run's summary
    trunk = Trunk(build, sc) if kind_of(build) == PLANAR else None

    def ok(m: float) -> bool:
        if trunk is not None:
            v = trunk.verdict(scale_push(sc, index, m).pushes)
            r, t_s = bool(v.recovered), v.motor_saturated_at
        else:
            s = simulate(build, scale_push(sc, index, m), warn=False).summary
            r, t_s = bool(s["recovered"]), s.get("motor_saturated_at")
        runs.append((m, r))
        sat.append(t_s)
        return r

    limit, hit = bisect_largest(ok, hi, tol)
    return PushLimit(sc.law, index, sc.pushes[index].point, limit, tol, runs, bracket_hit=hit, saturated_at=sat)


def bisect_largest(ok: Callable[[float], bool], hi: float, tol: float) -> tuple[float, bool]:
    """The largest magnitude on ``[0, hi]`` for which ``ok`` holds, by bisection to ``tol``
    (recovery assumed monotone): ``(limit, bracket_hit)``; NaN when 0 itself fails, ``(hi, True)``
    when ``hi`` holds. The midpoints are those of every push-limit study (:func:`push_limit`,
    the margins, the 3-D limits on MuJoCo), so where two overlap they give the same number."""
    lo = 0.0
    if not ok(lo):
        return float("nan"), False
    if ok(hi):
        return float(hi), True
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, False


def push_limits(build: Build, scenario: Scenario, laws: Sequence[str], index: int = 0, hi: float = 100.0,
                tol: float = 0.1, threads: int = 2) -> list[PushLimit]:
    """:func:`push_limit` for several laws, one thread each (up to ``threads``)."""

    check_bracket(hi, tol)  # before any thread starts: one line, not one per law
    with ThreadPoolExecutor(max_workers=max(1, int(threads))) as pool:
        return list(pool.map(lambda lw: push_limit(build, scenario, index, lw, hi, tol), laws))

