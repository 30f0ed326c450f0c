"""Balance margins: the largest recoverable impulse per point, direction, push time and law.

For each case (named point, sagittal direction, push time, corrective law) the
probe push of :mod:`zmpguard.runtime.probes` replaces the scenario's pushes and
its magnitude is bisected on ``[0, hi]`` N s, exactly as
:func:`zmpguard.runtime.batch.push_limit` does (same midpoints, so the same
number where the two overlap): the limit recovered and ``limit + tol`` (or less)
did not. The verdict is the summary's ``recovered``, computed lean
(:mod:`zmpguard.runtime.verdict`). Recovery is assumed monotone in the
magnitude along a direction; ``bracket_hit`` marks a direction
whose ``hi`` itself recovered, NaN a law whose unpushed run already fails.

The bisection is vectorised: a task holds several cases and advances all their
brackets in lock-step, one compiled run per case and step: each starts at its
push from the task's unpushed run of the law (a :class:`~zmpguard.runtime.verdict.Trunk`)
and a failed one stops once it has failed.
Tasks go to any :class:`concurrent.futures.Executor`; each case's result depends
only on the case, never on the task split or completion order.
"""

from __future__ import annotations

import csv
import logging
import math
import time as _time
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from zmpguard.runtime.files import atomic_write
from zmpguard.runtime.kinds import require_kind
from zmpguard.runtime.setup.scenario import Scenario
from zmpguard.runtime.studies.executors import default_chunk, run_tasks
from zmpguard.runtime.studies.probes import (check_bracket, check_count, check_points, check_study_steps, check_times,
                                            finite_or_none, law_scenarios, probe_verdict)

__all__ = ["Margin", "MarginMap", "margin_map", "directions", "bisect_cases", "CSV_COLUMNS"]

log = logging.getLogger(__name__)

#: columns of the tidy CSV (one row per point x direction x time x law)
CSV_COLUMNS = ("point", "direction_deg", "time", "law", "impulse_limit", "bracket_hit", "runs", "tol")


def directions(n: int) -> list[float]:
    """``n`` evenly spaced sagittal directions (deg from +x toward +z), starting at 0."""
    n = check_count(n, "--directions", 3600, "a tenth of a degree apart at most; each is a bisection of runs")
    return [360.0 * k / n for k in range(n)]


@dataclass(frozen=True)
class Margin:
    """The largest recoverable impulse (N s) of one case; NaN when the unpushed run fails."""

    point: str
    direction_deg: float
    time: float
    law: str
    impulse_limit: float
    bracket_hit: bool = False
    runs: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN becomes None)."""
        return {"point": self.point, "direction_deg": self.direction_deg, "time": self.time, "law": self.law,
                "impulse_limit": finite_or_none(self.impulse_limit), "bracket_hit": self.bracket_hit,
                "runs": self.runs}


@dataclass
class MarginMap:
    """All margins of a study, in the order point, time, law, direction."""

    robot: str
    scenario: str
    margins: list[Margin]
    tol: float
    hi: float
    points: list[str]
    times: list[float]
    laws: list[str]
    directions: list[float]
    wall_s: float = 0.0
    runs: int = 0
    tasks: int = 0
    baseline: dict[str, bool] = field(default_factory=dict)

    def limit(self, point: str, direction_deg: float, time: float, law: str) -> float:
        """The margin of one case (KeyError if the study has none)."""
        for m in self.margins:
            if (m.point, m.law) == (point, law) and math.isclose(m.direction_deg, direction_deg) \
                    and math.isclose(m.time, time):
                return m.impulse_limit
        raise KeyError((point, direction_deg, time, law))

    def curve(self, point: str, time: float, law: str) -> tuple[np.ndarray, np.ndarray]:
        """(directions in deg, limits in N s) of one point, time and law, by direction."""
        sel = sorted((m.direction_deg, m.impulse_limit) for m in self.margins
                     if m.point == point and m.law == law and math.isclose(m.time, time))
        return np.array([d for d, _ in sel]), np.array([v for _, v in sel])

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` object: ``margins`` (one entry per case), settings and cost."""
        return {"robot": self.robot, "scenario": self.scenario, "tol": self.tol, "max": self.hi,
                "points": self.points, "times": self.times, "laws": self.laws, "directions_deg": self.directions,
                "baseline_recovered": self.baseline, "margins": [m.to_dict() for m in self.margins],
                "wall_s": self.wall_s, "runs": self.runs, "tasks": self.tasks}

    def write_csv(self, path: "str | Path") -> Path:
        """The tidy table (:data:`CSV_COLUMNS`), written atomically; NaN as an empty cell."""
        path = Path(path)

        def write(f: Any) -> None:
            w = csv.writer(f)
            w.writerow(CSV_COLUMNS)
            for m in self.margins:
                lim = "" if math.isnan(m.impulse_limit) else f"{m.impulse_limit:.6g}"
                w.writerow([m.point, f"{m.direction_deg:g}", f"{m.time:g}", m.law, lim, int(m.bracket_hit),
                            m.runs, f"{self.tol:g}"])

        atomic_write(path, write)
        return path

    def table(self) -> str:
        """Plain-text table: one row per point, time and direction, one column per law."""
        head = f"{'point':>12s} {'time':>6s} {'dir':>6s}" + "".join(f"{lw:>10s}" for lw in self.laws)
        lines = [head]
        for p in self.points:
            for t in self.times:
                for d in self.directions:
                    cells = []
                    for lw in self.laws:
                        v = self.limit(p, d, t, lw)
                        m = next(x for x in self.margins if x.point == p and x.law == lw
                                 and math.isclose(x.direction_deg, d) and math.isclose(x.time, t))
                        txt = "-" if math.isnan(v) else (f">={v:.1f}" if m.bracket_hit else f"{v:.1f}")
                        cells.append(f"{txt:>10s}")
                    lines.append(f"{p:>12s} {t:6g} {d:6.1f}" + "".join(cells))
        return "\n".join(lines)


def bisect_cases(build: Any, bases: dict[str, Scenario], cases: Sequence[tuple[str, float, float, str]],
                 hi: float, tol: float) -> list[tuple[float, bool, int]]:
    """One task: bisect every case ``(point, direction_deg, time, law)`` in lock-step.

    Assumes each law's unpushed run recovers (the caller checks). Returns
    ``(limit, bracket_hit, runs)`` per case, in order; ``runs`` counts this
    case's own runs (the shared unpushed run not included).
    """
    from zmpguard.runtime.running.verdict import Trunk

    k = len(cases)
    lo, up, runs = [0.0] * k, [float(hi)] * k, [0] * k
    trunks = {law: Trunk(build, bases[law]) for law in dict.fromkeys(c[3] for c in cases)}

    def ok(i: int, m: float) -> bool:
        point, d, t, law = cases[i]
        runs[i] += 1
        return bool(probe_verdict(trunks[law], point, d, m, t).recovered)

    hit = [ok(i, up[i]) for i in range(k)]
    active = [i for i in range(k) if not hit[i] and up[i] - lo[i] > tol]
    while active:  # one bisection step of every open bracket per pass
        nxt = []
        for i in active:
            mid = 0.5 * (lo[i] + up[i])
            if ok(i, mid):
                lo[i] = mid
            else:
                up[i] = mid
            if up[i] - lo[i] > tol:
                nxt.append(i)
        active = nxt
    return [(up[i] if hit[i] else lo[i], hit[i], runs[i]) for i in range(k)]


def _baseline(build: Any, base: Scenario) -> bool:
    from zmpguard.runtime.running.verdict import Trunk

    return bool(Trunk(build, base).unpushed.recovered)


def margin_map(
    build: Any,
    scenario: Scenario,
    points: Sequence[str] | None = None,
    n_directions: int = 16,
    times: Sequence[float] | None = None,
    laws: Sequence[str] | None = None,
    tol: float = 0.1,
    hi: float = 100.0,
    executor: Executor | None = None,
    workers: int = 2,
    chunk: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> MarginMap:
    """Bisect the largest recoverable impulse of every point x direction x time x law.

    Args:
        points: named points (default: every pushable point of the robot).
        n_directions: evenly spaced sagittal directions (deg from +x toward +z).
        times: push times in s (default: the scenario's first push time).
        laws: corrective laws (default: the scenario's corrective law and ``off``).
        tol: bracket width (N s); hi: upper end of the search (N s).
        executor: any ``concurrent.futures.Executor`` (None: this process, serially);
            ``workers`` only sizes the tasks (:func:`default_chunk`), ``chunk``
            overrides the cases per task.
        progress: ``progress(tasks_done, tasks_total)``.
    """
    require_kind(build, "margins", getattr(build, "robot", None))
    hi, tol = check_bracket(hi, tol)
    pts = check_points(build, points)
    ts = check_times(scenario, times)
    lws = list(dict.fromkeys(laws or [scenario.corrective_law, "off"]))
    dirs = directions(n_directions)
    n_cases = len(pts) * len(ts) * len(lws) * len(dirs)
    check_study_steps(n_cases * (2 + math.ceil(math.log2(hi / tol))), scenario.n_steps, "--directions")
    bases = law_scenarios(scenario, lws)
    t0 = _time.perf_counter()
    baseline = {lw: _baseline(build, bases[lw]) for lw in lws}
    cases = [(p, d, t, lw) for p in pts for t in ts for lw in lws for d in dirs]
    todo = [c for c in cases if baseline[c[3]]]
    size = chunk or default_chunk(len(todo), workers)
    tasks = [(build, {lw: bases[lw] for lw in {c[3] for c in todo[a:a + size]}}, todo[a:a + size], hi, tol)
             for a in range(0, len(todo), size)]
    out = run_tasks(executor, bisect_cases, tasks, progress)
    found = dict(zip(todo, (r for part in out for r in part)))
    margins = []
    for c in cases:
        lim, hit, nr = found.get(c, (float("nan"), False, 0))
        margins.append(Margin(c[0], c[1], c[2], c[3], lim, hit, nr + 1))
    wall = _time.perf_counter() - t0
    n_runs = len(lws) + sum(r for part in out for _, _, r in part)
    log.info("margin map: %d cases, %d runs, %d tasks in %.1f s", len(cases), n_runs, len(tasks), wall)
    return MarginMap(build.robot, scenario.name, margins, tol, hi, pts, ts, lws, dirs, wall, n_runs, len(tasks),
                     baseline)
