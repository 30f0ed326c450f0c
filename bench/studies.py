"""Section ``studies``: how the batch studies scale (Monte-Carlo pushes on humanoid8).

Per-trajectory cost, in this process, over rounds of the same pushes: a study
task over the round's pushes, then each push through the other variants in turn
(interleaved push by push); CPU time, which a loaded machine distorts less than
wall time (the wall ratios are reported beside):

* ``study_trajectory_overhead``: a study task's time per trajectory
  (:func:`~zmpguard.runtime.montecarlo.run_samples`: sample the push, judge it
  with the lean verdict, its task's unpushed run included) over the bare
  compiled calls of the same pushed trajectory from start to end
  (``Build.simulate`` to the push, the compiled ``impulse``, ``Build.simulate``
  to the end). Below 1 because the lean path skips work, not because it is
  free: the next ratio isolates that;
* ``study_lean_overhead``: the lean verdict with every run taken to its end
  (``stop_at_failure=False``) over the bare compiled calls of that same work
  (impulse, ``Build.simulate`` from the push step to the end): what the
  verdict's bookkeeping costs on top of C;
* ``study_simulate_overhead``: ``simulate()`` (the full time series and
  summary, the path studies took before the lean verdict) over the same bare
  calls as the first ratio;
* ``study_vs_unpushed_call``: a study trajectory over one compiled call of the
  whole unpushed trajectory.

Scaling: the same Monte-Carlo study (same tasks) on a process pool of 1 and of
2 workers, pools started and warmed first, alternated over ``repeats`` rounds
(``study_speedup_2v1`` with its spread). Each task reports its CPU time, so
``study_cpu_per_trajectory_*`` shows whether the workers slowed each other
(equal per-trajectory CPU at 1 and 2 workers: nothing in the study serialises
them) and ``study_parallelism_2`` the cores the 2-worker run really had
(worker CPU over wall). ``study_load_avg`` is the 1-minute load average before
and after: on a machine with other work the wall-clock ratio measures the sharing.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["studies", "measure_studies", "timed_samples"]


def _warm(build: Any) -> int:
    """Open the build in a worker (unpickling it) and hold the worker briefly."""
    time.sleep(0.2)
    return os.getpid() if build.n else -1


def timed_samples(*args: Any) -> tuple[list[dict[str, Any]], float, float, int]:
    """:func:`~zmpguard.runtime.montecarlo.run_samples` in a worker, with the task's CPU
    time (s, this process's threads), wall time (s) and the worker's pid."""
    from zmpguard.runtime.studies.montecarlo import run_samples

    c0, w0 = time.process_time(), time.perf_counter()
    out = run_samples(*args)
    return out, time.process_time() - c0, time.perf_counter() - w0, os.getpid()


def _load() -> float | None:
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):  # not on every platform
        return None


def _clock(fn: Callable[[], Any]) -> tuple[float, float]:
    """(CPU s, wall s) of one call."""
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - w0


def measure_studies(build: Any, scenario: Any, samples: int = 400, pairs: int = 3, task_samples: int = 25,
                    repeats: int = 3, say: Any = None) -> dict[str, Any]:
    """The ratios and scaling figures of the module docstring; returns JSON-ready results."""
    from zmpguard.runtime.running.simulate import apply_impulse, impulse_schedule, initial_state, simulate
    from zmpguard.runtime.studies.executors import open_executor, run_tasks
    from zmpguard.runtime.studies.montecarlo import load_distribution, run_samples, sample_chunks, sample_push
    from zmpguard.runtime.studies.probes import law_scenarios, probe_push, probe_scenario
    from zmpguard.runtime.running.verdict import Trunk

    say = say or (lambda msg: None)
    load_before = _load()
    law = scenario.corrective_law
    bases = law_scenarios(scenario, [law])
    dist = load_distribution(None, build, scenario)
    base = bases[law]
    N = base.n_steps
    des = np.asfortranarray(base.trajectory.sample(np.arange(N) * base.dt))
    p = base.params(build)
    x0 = initial_state(build, base.start)
    trunk = Trunk(build, base)

    def bare_whole(pu: Any) -> None:  # the compiled calls of one whole pushed trajectory
        (k0, F), = impulse_schedule(build, base.with_pushes([pu])).items()
        xs, _ = build.simulate(x0, des[:, :k0], p, k0, check=False, validate=False)
        x = xs[:, -1].copy()
        apply_impulse(build, x, F)
        build.simulate(x, des[:, k0:], p, N - k0, check=False, validate=False)

    def bare_post(pu: Any) -> None:  # the same from the push step on (the lean path's C work)
        (k0, F), = impulse_schedule(build, base.with_pushes([pu])).items()
        x = trunk.xs[:, k0].copy()
        apply_impulse(build, x, F)
        build.simulate(x, des[:, k0:], p, N - k0, check=False, validate=False)

    say(f"studies: per-trajectory cost, {pairs} rounds of {task_samples} pushes")
    run_samples(build, bases, dist, 0, range(2))  # warm
    cpu: dict[str, list[float]] = {k: [] for k in ("task", "whole", "lean_full", "post", "simulate", "unpushed")}
    wall: dict[str, list[float]] = {k: [] for k in cpu}
    for r in range(pairs):
        idx = list(range(r * task_samples, (r + 1) * task_samples))
        s = [sample_push(dist, 0, i, base.duration, base.dt) for i in idx]
        pushes = [probe_push(x["point"], x["direction_deg"], x["impulse"], x["time"]) for x in s]
        # a whole study task over the round's pushes, then the others push by push, interleaved
        c, w = _clock(lambda: run_samples(build, bases, dist, 0, idx))
        sums = {k: [0.0, 0.0] for k in cpu}
        sums["task"] = [c, w]
        for x, pu in zip(s, pushes):
            runs = {
                "whole": lambda: bare_whole(pu),
                "lean_full": lambda: trunk.verdict([pu], stop_at_failure=False),
                "post": lambda: bare_post(pu),
                "simulate": lambda: simulate(build, probe_scenario(base, x["point"], x["direction_deg"], x["impulse"],
                                                                   x["time"]), chunk=1 << 30, warn=False),
                "unpushed": lambda: build.simulate(x0, des, p, N, check=False, validate=False),
            }
            for k, fn in runs.items():
                c, w = _clock(fn)
                sums[k][0] += c
                sums[k][1] += w
        for k, (c, w) in sums.items():
            cpu[k].append(c / task_samples)
            wall[k].append(w / task_samples)

    def ratio(a: str, b: str, src: dict[str, list[float]]) -> tuple[float, list[float]]:
        x = [u / v for u, v in zip(src[a], src[b])]
        return float(np.median(x)), [float(min(x)), float(max(x))]

    out: dict[str, Any] = {f"study_{k}_ms": stats(v, 1e3) for k, v in cpu.items()}
    out["study_ms_method"] = ("CPU ms per trajectory: task = run_samples (lean verdict, its trunk included); "
                              "whole = compiled calls of the whole pushed run; lean_full = verdict run to the end "
                              "from the trunk; post = the compiled calls of that; simulate = simulate(); "
                              "unpushed = one compiled call of the unpushed run")
    for name, (a, b) in {"trajectory_overhead": ("task", "whole"), "lean_overhead": ("lean_full", "post"),
                         "simulate_overhead": ("simulate", "whole"), "vs_unpushed_call": ("task", "unpushed")}.items():
        out[f"study_{name}"], out[f"study_{name}_spread"] = ratio(a, b, cpu)
        out[f"study_{name}_wall"] = ratio(a, b, wall)[0]

    say(f"studies: {samples} Monte-Carlo pushes on 1 and 2 process workers, {repeats} rounds")
    chunks = sample_chunks(samples, 2)
    tasks = [(build, bases, dist, 0, idx) for idx in chunks]
    walls: dict[int, list[float]] = {1: [], 2: []}
    cpus: dict[int, list[float]] = {1: [], 2: []}
    per_worker: dict[int, list[int]] = {1: [], 2: []}
    with open_executor("processes", 1) as one, open_executor("processes", 2) as two:
        for ex, n in ((one, 1), (two, 2)):
            list(ex.map(_warm, [build] * (2 * n)))
        for _ in range(repeats):
            for ex, n in ((one, 1), (two, 2)):
                t0 = time.perf_counter()
                res = run_tasks(ex, timed_samples, tasks)
                walls[n].append(time.perf_counter() - t0)
                cpus[n].append(sum(r[1] for r in res))
                per_worker[n] = sorted({r[3] for r in res})
    speed = [a / b for a, b in zip(walls[1], walls[2])]
    w2 = float(np.median(walls[2]))
    out.update({
        "study_wall_1_worker": stats(walls[1]), "study_wall_2_workers": stats(walls[2]),
        "study_speedup_2v1": float(np.median(speed)), "study_speedup_spread": [float(min(speed)), float(max(speed))],
        "study_cpu_per_trajectory_1_ms": stats(cpus[1], 1e3 / samples),
        "study_cpu_per_trajectory_2_ms": stats(cpus[2], 1e3 / samples),
        "study_parallelism_2": float(np.median([c / w for c, w in zip(cpus[2], walls[2])])),
        "study_workers_used_2": len(per_worker[2]),
        "study_tasks": len(tasks),
        "study_tasks_per_s": len(tasks) / w2,
        "study_s_per_1000": 1000.0 * w2 / samples,
        # the 10,000-push target (<= 120 s on 2 workers) at this throughput
        "study_10000_pushes_s": 10000.0 * w2 / samples,
        # the same from the workers' CPU time: what two idle cores would take
        "study_10000_pushes_cpu_estimate_s": 10000.0 * float(np.median(cpus[2])) / samples / 2,
        "study_samples": samples,
        "study_load_avg": [load_before, _load()],
        "study_cpus": os.cpu_count(),
    })
    return out


@section("studies", default=False,
         defaults={"studies_samples": 400, "studies_pairs": 3, "studies_repeats": 3},
         quick={"studies_samples": 100, "studies_pairs": 2, "studies_repeats": 2},
         targets={"study 2 workers vs 1": ("study_speedup_2v1", ">=", 1.7, "x"),
                  "study per-trajectory cost vs the compiled calls": ("study_trajectory_overhead", "<=", 1.2, "x"),
                  "study lean verdict over the same compiled work": ("study_lean_overhead", "<=", 1.2, "x"),
                  "study 10,000 pushes on 2 workers": ("study_10000_pushes_s", "<=", 120.0, "s")})
def studies(ctx: Context) -> None:
    """Monte-Carlo study scaling: 2 process workers vs 1, tasks/s, per-trajectory overhead."""
    from zmpguard.runtime.setup.scenario import load_scenario

    b = ctx.build()
    sc = load_scenario(ctx.scenario().name, b.joint_names, b.point_names, tuple(b.support))
    ctx.R.update(measure_studies(b, sc, samples=int(ctx.cfg["studies_samples"]), pairs=int(ctx.cfg["studies_pairs"]),
                                 repeats=int(ctx.cfg["studies_repeats"]), say=ctx.say))
    R = ctx.R
    ctx.notes.append(
        f"studies: load average {R['study_load_avg'][0]} -> {R['study_load_avg'][1]} on {R['study_cpus']} CPUs; "
        f"the 2-worker run had {R['study_parallelism_2']:.2f} cores' worth of CPU; CPU per trajectory "
        f"{R['study_cpu_per_trajectory_1_ms']['median']:.1f} ms (1 worker) vs "
        f"{R['study_cpu_per_trajectory_2_ms']['median']:.1f} ms (2): the 2-vs-1 ratio needs two idle cores")
