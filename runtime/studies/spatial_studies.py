"""Push studies of a 3-D robot: balance margins, Monte-Carlo pushes and the failure criterion.

The planar studies' designs (:mod:`~zmpguard.runtime.studies.margins`,
:mod:`~zmpguard.runtime.studies.montecarlo`, :mod:`~zmpguard.runtime.studies.failure`) on a
spatial build: the same results (:class:`~zmpguard.runtime.studies.margins.MarginMap`,
:class:`~zmpguard.runtime.studies.montecarlo.MonteCarlo`,
:class:`~zmpguard.runtime.studies.failure.FailureStudy`, their tables, JSON and figures), the same
seeding (sample ``i`` of seed ``S`` from ``SeedSequence(S, spawn_key=(i,))``, drawn in the order
point, direction, impulse, time), any ``concurrent.futures.Executor``, results by task.

**Directions span the horizontal plane.** A probe push is ``impulse`` N s at a named point at
``time`` s, pointing at the azimuth ``direction_deg`` measured from +x toward +y (0: a push from
behind, pointing forward; 90: from the right, pointing left; 180: from the front; 270: from the
left), horizontal. It replaces the scenario's own pushes.

**Verdict**: the run's own ``recovered`` on the welded-sole plant
(:func:`~zmpguard.runtime.running.simulate_spatial.summarize_spatial`: the ZMP inside the real
polygon, no body point below the ground, the final posture within 0.01 rad), every run to its end.

**Default distribution** (:func:`spatial_default_distribution`): the point uniform over the
pushable points (every named point off the sole), the azimuth uniform on [0, 360) deg, the impulse
uniform on [0, 0.5 m/s x the robot's mass] (45 N s for the 90 kg talos3d), the time uniform on
[0.1, 0.3] x the scenario's duration (0.3-0.9 s of a 3 s run: time to regain the posture).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time as _time
from concurrent.futures import Executor
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError, SimulationError
from zmpguard.runtime.kinds import is_spatial
from zmpguard.runtime.running.batch import bisect_largest
from zmpguard.runtime.running.criterion import (CP_DWELL, CP_DWELL_GRID, DWELL_GRID, FAIL_DWELL, OWN_PLANT_CP_DWELL,
                                                OWN_PLANT_DWELL, POSTURE_RATE_GRID, posture_out_of_reach, spatial_criterion_terms,
                                                spatial_onset, sustained_onset)
from zmpguard.runtime.running.simulate import STOP_AFTER_FAILURE
from zmpguard.runtime.setup.scenario_spatial import SpatialPush, SpatialScenario
from zmpguard.runtime.studies.executors import default_chunk, run_tasks
from zmpguard.runtime.studies.failure import MARGIN_GRID, FailureStudy
from zmpguard.runtime.studies.margins import Margin, MarginMap, directions
from zmpguard.runtime.studies.montecarlo import Distribution, MonteCarlo, load_distribution, sample_push
from zmpguard.runtime.studies.probes import pushable_points

__all__ = ["STOP_AFTER_FAILURE", "azimuth_vector", "spatial_probe", "spatial_default_distribution", "spatial_distribution",
           "spatial_margin_map", "spatial_monte_carlo", "spatial_failure_study", "spatial_record"]

log = logging.getLogger(__name__)

def azimuth_vector(direction_deg: float) -> tuple[float, float, float]:
    """Unit horizontal (x, y, 0) of an azimuth in degrees from +x toward +y; exact on multiples of 90."""
    r = math.radians(float(direction_deg))
    c, s = math.cos(r), math.sin(r)
    return (0.0 if abs(c) < 1e-12 else c, 0.0 if abs(s) < 1e-12 else s, 0.0)


def spatial_probe(base: SpatialScenario, point: str, direction_deg: float, impulse: float,
                  time: float) -> SpatialScenario:
    """``base`` with its pushes replaced by one horizontal push (see the module doc)."""
    ux, uy, _ = azimuth_vector(direction_deg)
    m = float(impulse)
    return dataclasses.replace(base, pushes=(SpatialPush(float(time), point, (ux * m, uy * m, 0.0)),))


def spatial_default_distribution(build: Any, scenario: SpatialScenario) -> dict[str, Any]:
    """The documented 3-D default (module doc) as a YAML-layout dict."""
    mass = float(sum(float(lk.get("mass", 0.0)) for lk in build.description["links"]))
    T = scenario.duration
    return {"points": pushable_points(build), "direction_deg": {"uniform": [0.0, 360.0]},
            "impulse": {"uniform": [0.0, round(0.5 * mass, 6)]},
            "time": {"uniform": [round(0.1 * T, 9), round(0.3 * T, 9)]}}


def spatial_distribution(source: "str | Mapping[str, Any] | Distribution | None", build: Any,
                         scenario: SpatialScenario) -> Distribution:
    """A distribution (file, mapping or None: the 3-D default), its keys overriding the default's,
    checked as the planar ``--distribution`` is."""
    if isinstance(source, Distribution):
        return source
    user: Any = {}
    if isinstance(source, Mapping):
        user = dict(source)
    elif source is not None:  # a file: read and checked by the planar reader, its keys over the 3-D default
        load_distribution(source, build, scenario)
        import yaml

        with open(source, encoding="utf-8") as f:
            user = yaml.safe_load(f) or {}
    return load_distribution({**spatial_default_distribution(build, scenario), **user}, build, scenario)


def _laws(scenario: SpatialScenario, laws: Sequence[str] | None) -> dict[str, SpatialScenario]:
    from zmpguard.runtime.setup.scenario_spatial import SPATIAL_LAWS

    out = {}
    for law in laws or [scenario.law, "off"]:
        if law not in SPATIAL_LAWS:
            raise ScenarioError(f"unknown law {law!r}; choose one of {', '.join(SPATIAL_LAWS)}", "law")
        out[law] = dataclasses.replace(scenario.with_law(law), pushes=())
    return out


def _run(build: Any, sc: SpatialScenario, engine: str = "own") -> Any:
    """The run of a study on ``engine``: ``own`` (the welded-sole plant, to its end, or
    :data:`STOP_AFTER_FAILURE` s after it tipped) or ``mujoco`` (the sole free,
    :func:`~zmpguard.runtime.studies.spatial_demo.validate_spatial_scenario`: to its end, or
    :data:`STOP_AFTER_FAILURE` s after the sole tipped)."""
    from zmpguard.runtime.running.simulate import closed_loop
    from zmpguard.runtime.running.simulate_spatial import spatial_result
    from zmpguard.runtime.studies.spatial_demo import validate_spatial_scenario

    if engine == "own":
        return spatial_result(build, sc, closed_loop(build, sc, warn=False, stop_after_failure=STOP_AFTER_FAILURE))
    if engine == "mujoco":
        return validate_spatial_scenario(build, sc, stop_after_tip=STOP_AFTER_FAILURE)
    raise ScenarioError(f"unknown engine {engine!r}; choose own or mujoco", "engine")


def _criterion_terms(res: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per control step of a run (own plant or MuJoCo): ``t``, the watched capture point ``xi_f``
    (N, 2), the controller's ZMP (N, 2), its model's normal force (N) and the ground clearance (m;
    empty when not logged)."""
    crit = getattr(res, "criterion", None)
    if crit is not None:  # a MuJoCo run: the controller's own log
        if not crit:
            return (np.zeros(0),) * 5  # type: ignore[return-value]
        k = len(crit["xi_f"])
        return res.t[:k], crit["xi_f"], res.zmp[:k], crit["fz"], crit["clearance"]
    k = len(res.xi_f)
    return res.t[:k], res.xi_f, res.zmp[:k], res.wrench[:k, 2], res.clearance[:k] if len(res.clearance) else res.clearance


def spatial_record(res: Any, scenario: SpatialScenario, t_push: float) -> dict[str, Any]:
    """What a study keeps of a run: the verdict, when it failed (``failed_at``: the first of the
    sole tipping, a body point below the ground, divergence; the run's end for a final-posture
    failure), the criterion's prediction (``predicted_at``, the summary's; ``predicted_fall_at``,
    ``predicted_posture_at`` its two parts), and per margin of
    :data:`~zmpguard.runtime.studies.failure.MARGIN_GRID` the first time the criterion would rise
    (``over``, by the summary's rule: :func:`~zmpguard.runtime.running.criterion.spatial_onset`
    with the engine's dwells, ``OWN_PLANT_DWELL`` / ``OWN_PLANT_CP_DWELL`` on the own plant,
    ``FAIL_DWELL`` / ``CP_DWELL`` on MuJoCo, and the posture term), so that a margin,
    a dwell and a rate can be chosen on one seed and checked on another: ``over_cp`` the
    capture-point part alone (the engine's dwell); ``over_dwell``: the compiled flag's rule (every
    term held alike) per dwell of :data:`~zmpguard.runtime.running.criterion.DWELL_GRID`, keyed by
    the dwell in ms; ``over_cp_dwell``: the balance part (no posture term) per capture-point dwell
    of :data:`~zmpguard.runtime.running.criterion.CP_DWELL_GRID` (ms); ``posture_at``: the
    posture term's onset per rate of
    :data:`~zmpguard.runtime.running.criterion.POSTURE_RATE_GRID` and at the scenario's
    ``omega``, the summary's rate (1/s, keyed ``f"{rate:g}"``).
    ``res``: a run on its own plant or on MuJoCo (the verdicts of its summary, the criterion from
    the controller's log)."""
    from zmpguard.runtime.running.simulate import RECOVERY_TOL

    s = res.summary
    failed_at = None
    if not s["recovered"]:
        times = [x for x in (s.get("tip_at"), s.get("below_ground_at")) if x is not None]
        failed_at = min(times) if times else float(res.t[-1]) if len(res.t) else 0.0
    rec = {"recovered": bool(s["recovered"]), "failure": _reason(s), "failed_at": failed_at,
           "predicted_at": s.get("predicted_failure_at"), "predicted_fall_at": s.get("predicted_fall_at"),
           "predicted_posture_at": s.get("predicted_posture_at"), "t_push": float(t_push),
           "final_error": s.get("final_posture_error"), "motor_saturated_at": s.get("motor_saturated_at")}
    t, xi_f, zmp, fz, clearance = _criterion_terms(res)
    if len(xi_f):
        _fm, fail_zmp = scenario.criterion_settings()
        ex, other = spatial_criterion_terms(xi_f, zmp, fz, clearance, res.support_polygon,
                                            scenario.edge_margin(res.support_polygon), fail_zmp)
        err = np.abs(np.asarray(res.q)[:len(t)] - scenario.start).max(axis=1)
        dt = scenario.dt
        own = getattr(res, "criterion", None) is None
        dw, cw = (OWN_PLANT_DWELL, OWN_PLANT_CP_DWELL) if own else (FAIL_DWELL, CP_DWELL)  # as the summary's
        post = {f"{r:g}": posture_out_of_reach(t, err, scenario.duration, RECOVERY_TOL, r)
                for r in sorted(set(POSTURE_RATE_GRID) | {float(scenario.omega)})}
        here = post[f"{float(scenario.omega):g}"]  # the summary's rate: the nominal's pole
        rec["over"] = [spatial_onset(t, ex, other, dd, dt, dw, cw, posture=here) for dd in MARGIN_GRID]
        rec["over_cp"] = [sustained_onset(t, ex > dd, dt, dw) for dd in MARGIN_GRID]
        rec["over_dwell"] = {f"{1e3 * w:g}": [sustained_onset(t, (ex > dd) | other, dt, w) for dd in MARGIN_GRID]
                             for w in DWELL_GRID}
        rec["over_cp_dwell"] = {f"{1e3 * c:g}": [spatial_onset(t, ex, other, dd, dt, dw, c) for dd in MARGIN_GRID]
                                for c in CP_DWELL_GRID}
        rec["posture_at"] = {k: (float(t[int(np.argmax(m))]) if m.any() else None) for k, m in post.items()}
    return rec


def _reason(s: Mapping[str, Any]) -> str | None:
    if s["recovered"]:
        return None
    if s.get("tip_at") is not None:
        if s.get("tip_edge") is None:  # MuJoCo: the sole itself tipped
            return f"the sole tipped at t = {s['tip_at']:.3f} s"
        return f"the ZMP left the sole over the {s.get('tip_edge')} edge at t = {s['tip_at']:.3f} s"
    if s.get("below_ground_at") is not None:
        return f"a body point went below the ground at t = {s['below_ground_at']:.3f} s"
    if s.get("diverged") or s.get("diverged_at") is not None:
        return "the state diverged"
    if s.get("final_lift_mm") is not None and s["final_lift_mm"] >= 0.5:
        return f"the sole is not flat at the end (a corner {s['final_lift_mm']:.2f} mm above the floor)"
    return f"final posture error {s.get('final_posture_error', float('nan')):.3g} rad"


def _mc_task(build: Any, bases: Mapping[str, SpatialScenario], dist: Distribution, seed: int,
             indices: Sequence[int], engine: str = "own") -> list[dict[str, Any]]:
    out = []
    for i in indices:
        base0 = next(iter(bases.values()))
        smp = sample_push(dist, seed, i, base0.duration, base0.dt)
        t_push = round(smp["time"] / base0.dt) * base0.dt
        for law, base in bases.items():
            sc = spatial_probe(base, smp["point"], smp["direction_deg"], smp["impulse"], smp["time"])
            res = _run(build, sc, engine)
            out.append(dict(smp, law=law, engine=engine, **spatial_record(res, sc, t_push)))
    return out


def _check_spatial(build: Any) -> None:
    if not is_spatial(build):
        raise SimulationError(f"{build.robot} is not a spatial build; use the planar studies")


def spatial_monte_carlo(build: Any, scenario: SpatialScenario, samples: int, seed: int = 0,
                        distribution: "str | Mapping[str, Any] | Distribution | None" = None,
                        laws: Sequence[str] | None = None, executor: Executor | None = None, workers: int = 2,
                        progress: Callable[[int, int], None] | None = None, bins: int = 12,
                        engine: str = "own") -> MonteCarlo:
    """``samples`` random horizontal pushes under each law (paired: every law runs the same
    pushes); see the module doc. ``MonteCarlo.curve`` is the recovery curve against impulse.
    ``engine``: ``own`` (the welded-sole plant, its verdict) or ``mujoco`` (the sole free on
    MuJoCo, the verdict of ``zmpguard validate``: not tipped, no body point in the floor, at the
    end flat and back at the posture)."""
    _check_spatial(build)
    if engine not in ("own", "mujoco"):
        raise ScenarioError(f"unknown engine {engine!r}; choose own or mujoco", "engine")
    samples = int(samples)
    if samples < 1:
        raise SimulationError(f"need at least 1 sample, found {samples}")
    dist = spatial_distribution(distribution, build, scenario)
    bases = _laws(scenario, laws)
    size = default_chunk(samples, workers, per_worker=8, at_least=5)
    tasks = [(build, bases, dist, int(seed), list(range(a, min(samples, a + size))), engine)
             for a in range(0, samples, size)]
    t0 = _time.perf_counter()
    parts = run_tasks(executor, _mc_task, tasks, progress)
    recs = [r for part in parts for r in part]
    wall = _time.perf_counter() - t0
    log.info("3-D Monte Carlo: %d samples x %d laws in %.1f s", samples, len(bases), wall)
    return MonteCarlo(build.robot, scenario.name, int(seed), samples, list(bases), dist, recs, wall, len(tasks),
                      bins=int(bins))


def spatial_failure_study(build: Any, scenario: SpatialScenario, samples: int, seed: int = 0,
                          distribution: "str | Mapping[str, Any] | Distribution | None" = None,
                          law: str | None = None, executor: Executor | None = None, workers: int = 2,
                          progress: Callable[[int, int], None] | None = None,
                          mc: MonteCarlo | None = None, engine: str = "own") -> FailureStudy:
    """The failure criterion against the verdict on random pushes under ``law`` (default the
    scenario's): the planar study's confusion matrix, lead times and margin sweep, on ``engine``
    (:func:`spatial_monte_carlo`). ``mc``: the records of a Monte Carlo already run (its law's),
    instead of running the pushes again."""
    lw = law or scenario.law
    if mc is None:
        mc = spatial_monte_carlo(build, scenario, samples, seed, distribution, [lw], executor, workers, progress,
                                 engine=engine)
    recs = sorted((r for r in mc.records if r["law"] == lw), key=lambda r: r["index"])
    if not recs:
        raise SimulationError(f"the Monte Carlo has no run under law {lw}")
    margin = float(scenario.with_law(lw).controller_params(build.joint_names, build.description).fail_margin)
    eng = str(recs[0].get("engine", engine))
    return FailureStudy(build.robot, scenario.name, lw, mc.seed, mc.samples, margin, mc.distribution, recs,
                        mc.wall_s, extra={"engine": eng})


def _bisect_task(build: Any, bases: Mapping[str, SpatialScenario], cases: Sequence[tuple[str, float, float, str]],
                 hi: float, tol: float) -> list[tuple[float, bool, int]]:
    out = []
    for point, d, t, law in cases:
        n = [0]

        def ok(mag: float) -> bool:
            n[0] += 1
            return bool(_run(build, spatial_probe(bases[law], point, d, mag, t)).summary["recovered"])

        lim, hit = bisect_largest(ok, hi, tol)
        out.append((lim, hit, n[0]))
    return out


def spatial_margin_map(build: Any, scenario: SpatialScenario, points: Sequence[str] | None = None,
                       n_directions: int = 16, times: Sequence[float] | None = None,
                       laws: Sequence[str] | None = None, tol: float = 0.5, hi: float = 80.0,
                       executor: Executor | None = None, workers: int = 2,
                       progress: Callable[[int, int], None] | None = None) -> MarginMap:
    """The largest recoverable horizontal impulse per point x azimuth x time x law, bisected on
    ``[0, hi]`` to ``tol`` N s (the planar map's bisection); directions are azimuths (module doc).
    ``times`` default: the scenario's first push time."""
    _check_spatial(build)
    allowed = pushable_points(build)
    pts = list(points) if points else allowed
    for p in pts:
        if p not in allowed:
            raise ScenarioError(f"no pushable point {p!r} on {build.robot}; choose from {', '.join(allowed)}", "points")
    ts = [float(t) for t in (times or [scenario.pushes[0].t if scenario.pushes else scenario.duration / 10])]
    for t in ts:
        if not 0 <= t < scenario.duration:
            raise ScenarioError(f"push time {t:g} s is outside the run [0, {scenario.duration:g}) s", "times")
    bases = _laws(scenario, laws)
    dirs = directions(n_directions)
    cases = [(p, d, t, lw) for p in pts for t in ts for lw in bases for d in dirs]
    size = max(1, -(-len(cases) // max(1, 4 * int(workers))))
    tasks = [(build, bases, cases[a:a + size], float(hi), float(tol)) for a in range(0, len(cases), size)]
    t0 = _time.perf_counter()
    parts = run_tasks(executor, _bisect_task, tasks, progress)
    found = [r for part in parts for r in part]
    margins = [Margin(c[0], c[1], c[2], c[3], lim, hit, nr) for c, (lim, hit, nr) in zip(cases, found)]
    wall = _time.perf_counter() - t0
    return MarginMap(build.robot, scenario.name, margins, float(tol), float(hi), pts, ts, list(bases), dirs, wall,
                     sum(r[2] for r in found), len(tasks), {lw: True for lw in bases})
