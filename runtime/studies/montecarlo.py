"""Monte-Carlo push studies: random pushes, the recovery rate, and failures to replay exactly.

Sample ``i`` of a study with seed ``S`` is one probe push
(:mod:`zmpguard.runtime.probes`: it replaces the scenario's pushes) drawn from
its own random stream, ``numpy.random.default_rng(SeedSequence(S, spawn_key=(i,)))``
(the ``i``-th child of ``SeedSequence(S).spawn``), in the order point, direction,
impulse, time. A sample therefore depends on ``(S, i, distribution)`` alone: the
same seed gives the same numbers on any executor, task split or completion
order, and :func:`replay` re-runs one sample exactly. Every law of the study
runs the same pushes (paired comparison). The verdict is the summary's
``recovered`` and ``failure``, computed lean (:mod:`zmpguard.runtime.verdict`:
each run starts at its push from the task's unpushed run, a failed one stops
once it has failed, and ``decided_at`` says when).

The default distribution (:func:`default_distribution`):

- point: uniform over the robot's pushable points (all named points off the stance foot);
- direction: uniform on [0, 360) deg from +x toward +z;
- impulse: uniform on [0, 0.8 m/s x the robot's mass] N s (up to a 0.8 m/s jump of
  the CoM velocity; 60.8 N s for the 76 kg humanoid8);
- time: uniform on [0.2, 0.6] x the scenario's duration (1.2-3.6 s for ``one_leg_push``).

A YAML file (or dict) overrides any of the four keys::

    points: [shoulder, head]            # or {shoulder: 3, head: 1}: relative weights
    direction_deg: {uniform: [135, 225]}
    impulse: {uniform: [0, 50]}         # N s; or {normal: [mean, std]} (clipped at 0)
    time: 2.0                           # s; a number is fixed; or {choice: [1.5, 2.0, 2.5]}

Recovery rates carry Wilson score intervals (95 %), overall and per impulse bin.
"""

from __future__ import annotations

import logging
import math
import time as _time
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from zmpguard.runtime import inputs
from zmpguard.runtime.errors import DistributionError, ScenarioError
from zmpguard.runtime.kinds import require_kind
from zmpguard.runtime.setup.scenario import Scenario
from zmpguard.runtime.studies.executors import default_chunk, run_tasks
from zmpguard.runtime.studies.probes import (check_count, check_points, check_study_steps, law_scenarios,
                                            probe_scenario, probe_verdict)

__all__ = ["Distribution", "default_distribution", "load_distribution", "sample_push", "wilson",
           "MonteCarlo", "monte_carlo", "replay", "run_samples", "sample_chunks", "Z95", "STEP_SUFFIX"]

log = logging.getLogger(__name__)

#: two-sided 95 % standard normal quantile
Z95 = 1.959963984540054
#: largest distribution file read (bytes)
_MAX_FILE = 64 * 1024
#: the most samples of one study (a record of about 1 kB each is kept)
MAX_SAMPLES = 1_000_000
#: the most bins of a recovery curve
MAX_BINS = 10_000
_KEYS = ("points", "direction_deg", "impulse", "time")
_KINDS = ("uniform", "normal", "choice")


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (``(0, 1)`` when n = 0)."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


@dataclass(frozen=True)
class Distribution:
    """Where pushes come from. ``points``/``weights``: names and relative weights;
    the others are specs ``("fixed", (v,))``, ``("uniform", (lo, hi))``,
    ``("normal", (mean, std))`` or ``("choice", values)``."""

    points: tuple[str, ...]
    weights: tuple[float, ...]
    direction_deg: tuple[str, tuple[float, ...]]
    impulse: tuple[str, tuple[float, ...]]
    time: tuple[str, tuple[float, ...]]

    def to_dict(self) -> dict[str, Any]:
        """The distribution in the YAML layout (``load_distribution`` reads it back)."""
        def spec(s: tuple[str, tuple[float, ...]]) -> Any:
            kind, v = s
            return v[0] if kind == "fixed" else {kind: list(v)}

        return {"points": dict(zip(self.points, self.weights)), "direction_deg": spec(self.direction_deg),
                "impulse": spec(self.impulse), "time": spec(self.time)}

    def impulse_max(self) -> float:
        """The largest impulse the distribution draws (for normal: mean + 4 std)."""
        kind, v = self.impulse
        if kind == "normal":
            return v[0] + 4 * v[1]
        return max(v)


def _mass(build: Any) -> float:
    return float(sum(float(lk.get("mass", 0.0)) for lk in build.description["links"]))


def default_distribution(build: Any, scenario: Scenario) -> dict[str, Any]:
    """The documented default (see the module docstring) as a YAML-layout dict."""
    from zmpguard.runtime.studies.probes import pushable_points

    T = scenario.duration
    return {"points": pushable_points(build), "direction_deg": {"uniform": [0.0, 360.0]},
            "impulse": {"uniform": [0.0, round(0.8 * _mass(build), 6)]},
            "time": {"uniform": [round(0.2 * T, 9), round(0.6 * T, 9)]}}


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise DistributionError(f"expected a finite number, found {v!r}", where)
    return float(v)


def _spec(v: Any, where: str, lo_ok: float, hi_ok: float, unit: str) -> tuple[str, tuple[float, ...]]:
    """Parse a number or ``{uniform|normal|choice: [...]}``; values must lie in [lo_ok, hi_ok]."""
    def inside(x: float, w: str) -> float:
        if not lo_ok <= x <= hi_ok:
            raise DistributionError(f"{x:g} {unit} is outside [{lo_ok:g}, {hi_ok:g}] {unit}", w)
        return x

    if not isinstance(v, Mapping):
        return ("fixed", (inside(_number(v, where), where),))
    if len(v) != 1 or next(iter(v)) not in _KINDS:
        raise DistributionError(f"expected a number or one of {{uniform: [lo, hi]}}, {{normal: [mean, std]}}, "
                                f"{{choice: [values]}}; found {dict(v)!r}", where)
    kind, args = next(iter(v.items()))
    w = f"{where}.{kind}"
    if not isinstance(args, (list, tuple)) or (kind != "choice" and len(args) != 2) or not args:
        raise DistributionError("expected a list of two numbers" if kind != "choice" else
                                "expected a non-empty list of numbers", w)
    xs = tuple(_number(a, w) for a in args)
    if kind == "uniform":
        if xs[0] > xs[1]:
            raise DistributionError(f"lower end {xs[0]:g} exceeds upper end {xs[1]:g}", w)
        xs = (inside(xs[0], w), inside(xs[1], w))
    elif kind == "normal":
        if xs[1] < 0:
            raise DistributionError(f"the standard deviation must be >= 0, found {xs[1]:g}", w)
        inside(xs[0], w)
    else:
        xs = tuple(inside(x, w) for x in xs)
    return (kind, xs)


def load_distribution(source: "str | Path | Mapping[str, Any] | None", build: Any,
                      scenario: Scenario) -> Distribution:
    """Validate a distribution (YAML path, dict or None for the default) for this robot
    and scenario; keys left out keep their default. Raises :class:`DistributionError`."""
    data = dict(default_distribution(build, scenario))
    if source is not None:
        if isinstance(source, Mapping):
            user: Any = source
        else:
            # the input layer: a regular file (never a FIFO or /dev/zero) of at most _MAX_FILE bytes,
            # UTF-8, YAML 1.2 scalars (5e1 is a number), duplicate keys and alias bombs refused
            path = Path(source)
            text = inputs.read_text(path, _MAX_FILE, DistributionError, what="distribution file")
            user = inputs.load_yaml(text, str(path), DistributionError, max_bytes=_MAX_FILE)
        if user is None:
            user = {}
        if not isinstance(user, Mapping):
            raise DistributionError("expected a mapping with keys " + ", ".join(_KEYS))
        unknown = sorted(str(k) for k in user if k not in _KEYS)
        if unknown:
            raise DistributionError(f"unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(_KEYS)}")
        data.update(user)
    pts = data["points"]
    if isinstance(pts, str):
        pts = [pts]
    if isinstance(pts, Mapping):
        names = [str(k) for k in pts]
        weights = []
        for k, w in pts.items():
            x = _number(w, f"points.{k}")
            if x <= 0:
                raise DistributionError(f"weights must be > 0, found {x:g}", f"points.{k}")
            weights.append(x)
    elif isinstance(pts, (list, tuple)) and pts:
        names, weights = [str(p) for p in pts], [1.0] * len(pts)
    else:
        raise DistributionError("expected a list of point names or a mapping name -> weight", "points")
    try:
        checked = check_points(build, names)
    except ScenarioError as exc:
        raise DistributionError(str(exc).removeprefix("points: "), "points") from None
    if len(checked) != len(names):
        raise DistributionError("a point is named twice", "points")
    total = sum(weights)
    last = scenario.duration - scenario.dt
    return Distribution(
        points=tuple(names), weights=tuple(w / total for w in weights),
        direction_deg=_spec(data["direction_deg"], "direction_deg", -360.0, 720.0, "deg"),
        impulse=_spec(data["impulse"], "impulse", 0.0, 1e6, "N s"),
        time=_spec(data["time"], "time", 0.0, last, "s"),
    )


def _draw(rng: np.random.Generator, spec: tuple[str, tuple[float, ...]], lo: float, hi: float) -> float:
    kind, v = spec
    if kind == "fixed":
        return v[0]
    if kind == "uniform":
        return float(rng.uniform(v[0], v[1]))
    if kind == "normal":
        return float(min(hi, max(lo, rng.normal(v[0], v[1]))))  # clipped into the allowed range
    return float(v[int(rng.integers(len(v)))])


def sample_push(dist: Distribution, seed: int, index: int, duration: float, dt: float) -> dict[str, Any]:
    """Sample ``index`` of seed ``seed``: ``{"index", "point", "direction_deg", "impulse", "time"}``."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))
    k = int(rng.choice(len(dist.points), p=np.asarray(dist.weights)))
    d = _draw(rng, dist.direction_deg, -math.inf, math.inf) % 360.0
    m = _draw(rng, dist.impulse, 0.0, math.inf)
    t = _draw(rng, dist.time, 0.0, duration - dt)
    return {"index": int(index), "point": dist.points[k], "direction_deg": d, "impulse": m, "time": t}


#: summary fields kept per sample (besides the verdict ``recovered`` and ``failure``), over
#: ``[0, decided_at]`` s (see :class:`~zmpguard.runtime.verdict.Verdict`)
_KEEP = ("max_violation_mm", "foot_tips_at", "final_error", "min_body_z", "diverged", "foot_loaded", "decided_at",
         "limits_crossed_at", "motor_saturated_at")


#: the law name of a study's runs with the stepping backup (``--backup``): ``<law>+step``
STEP_SUFFIX = "+step"
#: the backup run's summary fields kept per sample (``<law>+step`` records)
_KEEP_STEP = ("backup_at", "touchdown_at", "step_length", "final_error", "max_torque_limit_violation",
              "one_foot_failure")


def run_samples(build: Any, bases: Mapping[str, Scenario], dist: Distribution, seed: int,
                indices: Sequence[int], full_runs: bool = False, backup: Any = None) -> list[dict[str, Any]]:
    """One task: every sample of ``indices`` under every law (law-major order: one
    :class:`~zmpguard.runtime.verdict.Trunk` per law, shared by the task's samples);
    one record per sample and law. ``recovered`` and ``failure`` are the simulation
    summary's; a failed run stops once it failed unless ``full_runs``.

    With ``backup`` (a :class:`~zmpguard.runtime.setup.backup_settings.BackupSettings`; ``build`` a
    backup build) each sample also runs as the hybrid run of
    :func:`~zmpguard.runtime.running.backup.simulate_backup` (the whole run: its verdict needs the
    end state), recorded under the law ``<law>+step`` with ``stepped`` (the trigger fired),
    :data:`_KEEP_STEP` and ``one_foot_recovered`` (the one-foot verdict of the same run, by the backup's rules:
    the stance foot by the pivot, the motors within their limits; the plain law's record keeps the
    study's own one-foot verdict)."""
    from zmpguard.runtime.running.verdict import Trunk

    out = []
    any_base = next(iter(bases.values()))
    pushes = [sample_push(dist, seed, i, any_base.duration, any_base.dt) for i in indices]
    for law, base in bases.items():
        trunk = Trunk(build, base)
        for s in pushes:
            v = probe_verdict(trunk, s["point"], s["direction_deg"], s["impulse"], s["time"],
                              stop_at_failure=not full_runs)
            rec = dict(s, law=law, recovered=v.recovered, failure=v.failure)
            rec.update({k: getattr(v, k) for k in _KEEP})
            out.append(rec)
        if backup is not None:
            out += [_step_record(build, base, backup, s, law) for s in pushes]
    return out


def _step_record(build: Any, base: Scenario, backup: Any, s: Mapping[str, Any], law: str) -> dict[str, Any]:
    """The record of sample ``s`` run with the stepping backup (:func:`run_samples`)."""
    from zmpguard.runtime.errors import ZmpguardError
    from zmpguard.runtime.running.backup import simulate_backup

    sc = probe_scenario(base, s["point"], s["direction_deg"], s["impulse"], s["time"])
    rec = dict(s, law=law + STEP_SUFFIX)
    try:
        r = simulate_backup(build, sc, backup).summary
    except ZmpguardError as exc:  # e.g. no reachable landing: the step failed, the sample is not lost
        return dict(rec, recovered=False, failure=f"backup: {exc}", stepped=True, one_foot_recovered=None,
                    **{k: None for k in _KEEP_STEP})
    rec.update(recovered=bool(r["recovered"]), failure=r.get("failure"), stepped=r.get("backup_at") is not None,
               one_foot_recovered=r.get("one_foot_recovered", r.get("recovered")))
    rec.update({k: r.get(k) for k in _KEEP_STEP})
    return rec


#: tasks per worker (balance, progress) and the fewest samples per task: each task runs
#: the unpushed trajectory once per law (its :class:`~zmpguard.runtime.verdict.Trunk`)
#: and travels to its worker once, so a task should hold many trajectories
TASKS_PER_WORKER, MIN_TASK_SAMPLES = 8, 25


def sample_chunks(samples: int, workers: int, chunk: int | None = None) -> list[list[int]]:
    """The sample indices of each task: ``chunk`` per task, by default
    :data:`TASKS_PER_WORKER` tasks per worker of at least :data:`MIN_TASK_SAMPLES`."""
    size = chunk or default_chunk(samples, workers, per_worker=TASKS_PER_WORKER, at_least=MIN_TASK_SAMPLES)
    return [list(range(a, min(samples, a + size))) for a in range(0, samples, size)]


@dataclass
class MonteCarlo:
    """A finished study: one record per sample and law (by index, then law)."""

    robot: str
    scenario: str
    seed: int
    samples: int
    laws: list[str]
    distribution: Distribution
    records: list[dict[str, Any]]
    wall_s: float = 0.0
    tasks: int = 0
    bins: int = 12
    extra: dict[str, Any] = field(default_factory=dict)

    def rate(self, law: str) -> dict[str, Any]:
        """``{"recovered", "n", "rate", "ci"}`` of one law (Wilson 95 %)."""
        ok = [r["recovered"] for r in self.records if r["law"] == law]
        k, n = int(sum(ok)), len(ok)
        return {"recovered": k, "n": n, "rate": k / n if n else float("nan"), "ci": list(wilson(k, n))}

    def curve(self, law: str, bins: int | None = None) -> list[dict[str, Any]]:
        """Recovery against impulse: equal-width bins over [0, the distribution's top]
        with counts, rate and Wilson interval (an empty bin has rate NaN)."""
        nb = check_count(bins or self.bins, "--bins", MAX_BINS, "one row each", DistributionError)
        top = max([self.distribution.impulse_max()] + [r["impulse"] for r in self.records]) or 1.0
        edges = np.linspace(0.0, top, nb + 1)
        rows = []
        recs = [r for r in self.records if r["law"] == law]
        m = np.array([r["impulse"] for r in recs])
        ok = np.array([r["recovered"] for r in recs], dtype=bool)
        which = np.clip(np.searchsorted(edges, m, side="right") - 1, 0, nb - 1)
        for b in range(nb):
            sel = which == b
            n, k = int(sel.sum()), int(ok[sel].sum())
            rows.append({"lo": float(edges[b]), "hi": float(edges[b + 1]), "n": n, "recovered": k,
                         "rate": k / n if n else float("nan"), "ci": list(wilson(k, n))})
        return rows

    def worst(self, law: str, count: int = 10) -> list[dict[str, Any]]:
        """The failures of one law with the smallest impulses (the pushes it should have
        taken), each with the seed and index that replay it."""
        fails = sorted((r for r in self.records if r["law"] == law and not r["recovered"]),
                       key=lambda r: (r["impulse"], r["index"]))
        return [dict(r, seed=self.seed) for r in fails[:count]]

    def never_worse(self, law: str) -> dict[str, Any]:
        """The paired comparison with nominal control (needs ``off`` among the laws): the samples that
        ``off`` recovers and ``law`` does not (``worse``), and of those the ones nominal control recovers
        without any joint passing its limits (``worse_within_limits``): on the welded plant a joint may
        pass its stop, which a real robot's stop would not let it, so only those are physical."""
        if "off" not in self.laws or law == "off":
            raise DistributionError("the paired comparison needs --law off and another law", "law")
        by: dict[int, dict[str, dict[str, Any]]] = {}
        for r in self.records:
            by.setdefault(int(r["index"]), {})[r["law"]] = r
        worse = sorted(i for i, d in by.items() if d["off"]["recovered"] and not d[law]["recovered"])
        phys = [i for i in worse if by[i]["off"].get("limits_crossed_at") is None]
        return {"worse": worse, "worse_within_limits": phys,
                "off_recovered_past_limits": sum(1 for d in by.values() if d["off"]["recovered"]
                                                 and d["off"].get("limits_crossed_at") is not None)}

    def to_dict(self, worst: int = 10) -> dict[str, Any]:
        """The ``--json`` object (records left out; see :attr:`records`)."""
        def clean(x: Any) -> Any:
            return None if isinstance(x, float) and math.isnan(x) else x

        curves = {lw: [{k: clean(v) for k, v in row.items()} for row in self.curve(lw)] for lw in self.laws}
        rates = {lw: {k: clean(v) for k, v in self.rate(lw).items()} for lw in self.laws}
        paired = ({lw: self.never_worse(lw) for lw in self.laws if lw != "off"} if "off" in self.laws else {})
        return {"robot": self.robot, "scenario": self.scenario, "seed": self.seed, "samples": self.samples,
                "laws": self.laws, "distribution": self.distribution.to_dict(), "recovery": rates,
                "never_worse": paired,
                "curve": curves, "worst": {lw: self.worst(lw, worst) for lw in self.laws},
                "wall_s": self.wall_s, "tasks": self.tasks, **self.extra}


def monte_carlo(
    build: Any,
    scenario: Scenario,
    samples: int,
    seed: int = 0,
    distribution: "str | Path | Mapping[str, Any] | Distribution | None" = None,
    laws: Sequence[str] | None = None,
    executor: Executor | None = None,
    workers: int = 2,
    chunk: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    full_runs: bool = False,
    bins: int = 12,
    backup: Any = None,
) -> MonteCarlo:
    """Run ``samples`` random pushes under each law (default: the scenario's corrective law).

    ``backup`` (:class:`~zmpguard.runtime.setup.backup_settings.BackupSettings`, with ``build`` a
    backup build: :func:`~zmpguard.runtime.running.backup.load_backup_build`): each law also
    runs every push with the stepping backup, as the law ``<law>+step`` on the same pushes
    (:func:`run_samples`), so the rates and curves compare the one foot with the step.

    ``executor``: any ``concurrent.futures.Executor`` (None: serially here);
    ``workers`` sizes the tasks, ``chunk`` overrides the samples per task;
    ``progress(tasks_done, tasks_total)``. Each record's ``recovered`` and
    ``failure`` are the simulation summary's; its other fields describe the run
    up to ``decided_at`` (s): a failed run stops once it has failed (nothing later
    can change its verdict), unless ``full_runs`` runs every push to the end.
    """
    require_kind(build, "montecarlo", getattr(build, "robot", None))
    bins = check_count(bins, "--bins", MAX_BINS, "one row of the recovery curve each", DistributionError)
    samples = check_count(samples, "--samples", MAX_SAMPLES, "each sample is a run per law and a record of about "
                          "1 kB", DistributionError)
    check_study_steps(samples * len(laws or [scenario.corrective_law]), scenario.n_steps, "--samples",
                      DistributionError)
    dist = distribution if isinstance(distribution, Distribution) else load_distribution(distribution, build,
                                                                                         scenario)
    lws = list(dict.fromkeys(laws or [scenario.corrective_law]))
    bases = law_scenarios(scenario, lws)
    if backup is not None:
        if "swing_controller" not in getattr(build, "function_names", ()):
            raise DistributionError("the backup runs need a backup build (load_backup_build)", "backup")
    tasks = [(build, bases, dist, int(seed), idx, bool(full_runs), backup)
             for idx in sample_chunks(samples, workers, chunk)]
    t0 = _time.perf_counter()
    out = run_tasks(executor, run_samples, tasks, progress)
    wall = _time.perf_counter() - t0
    if backup is not None:
        lws = [x for lw in lws for x in (lw, lw + STEP_SUFFIX)]
    recs = sorted((r for part in out for r in part), key=lambda r: (r["index"], lws.index(r["law"])))
    log.info("monte carlo: %d samples x %d laws in %d tasks, %.1f s", samples, len(lws), len(tasks), wall)
    mc = MonteCarlo(build.robot, scenario.name, int(seed), samples, lws, dist, recs, wall, len(tasks))
    mc.bins = bins
    return mc


def replay(build: Any, scenario: Scenario, seed: int, index: int,
           distribution: "str | Path | Mapping[str, Any] | Distribution | None" = None,
           law: str | None = None, backup: Any = None) -> tuple[dict[str, Any], Any]:
    """Re-run sample ``index`` of seed ``seed`` exactly: ``(push, SimulationResult)``; with ``backup``
    (``BackupSettings``, ``build`` a backup build) the hybrid run with the step, ``(push, BackupResult)``."""
    require_kind(build, "montecarlo", getattr(build, "robot", None))
    from zmpguard.runtime.running.simulate import WHOLE_RUN, simulate

    dist = distribution if isinstance(distribution, Distribution) else load_distribution(distribution, build,
                                                                                         scenario)
    lw = law or scenario.corrective_law
    base = law_scenarios(scenario, [lw])[lw]
    s = sample_push(dist, seed, index, base.duration, base.dt)
    sc = probe_scenario(base, s["point"], s["direction_deg"], s["impulse"], s["time"])
    if backup is not None:
        from zmpguard.runtime.running.backup import simulate_backup

        return s, simulate_backup(build, sc, backup)
    return s, simulate(build, sc, chunk=WHOLE_RUN, warn=False)
