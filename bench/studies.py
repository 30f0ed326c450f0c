"""Section ``studies``: how the batch studies scale (Monte-Carlo pushes on humanoid8).

Three ratios, all taken in the same run:

* ``study_trajectory_overhead``: time per trajectory inside a study task
  (sample a push, run it through ``simulate``, keep the summary's verdict) over
  the compiled whole-trajectory call (``Build.simulate`` of the same run without
  the push), measured as interleaved pairs;
* ``study_task_vs_simulate``: the same, over a plain ``simulate`` call of the same
  pushes (what the task machinery itself adds);
* ``study_speedup_2v1``: the same Monte-Carlo study on a process pool of 1 and of 2
  workers (pools started and warmed first, so the ratio is of the work alone),
  alternated to spread the machine's noise over both;
* ``study_tasks_per_s`` and ``study_s_per_1000``: task throughput and the time per
  thousand trajectories on 2 workers.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from zmpguard.bench.common import stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["studies", "measure_studies"]


def _warm(build: Any) -> int:
    """Open the build in a worker (unpickling it) and hold the worker briefly."""
    import os

    time.sleep(0.2)
    return os.getpid() if build.n else -1


def measure_studies(build: Any, scenario: Any, samples: int = 200, pairs: int = 5, task_samples: int = 20,
                    repeats: int = 3, say: Any = None) -> dict[str, Any]:
    """The three ratios of the module docstring; returns JSON-ready results."""
    from zmpguard.runtime.montecarlo import load_distribution, monte_carlo, run_samples, sample_push
    from zmpguard.runtime.probes import law_scenarios, probe_scenario
    from zmpguard.runtime.simulate import initial_state, simulate

    say = say or (lambda msg: None)
    law = scenario.corrective_law
    bases = law_scenarios(scenario, [law])
    dist = load_distribution(None, build, scenario)
    base = bases[law]
    t = np.arange(base.n_steps) * base.dt
    des = np.asfortranarray(base.trajectory.sample(t))
    p = base.params(build)
    x0 = initial_state(build, base.start)
    say(f"studies: per-trajectory overhead, {pairs} pairs of {task_samples} trajectories")
    run_samples(build, bases, dist, 0, range(2))  # warm
    ratios, per_traj, whole, direct = [], [], [], []
    for k in range(pairs):
        idx = list(range(k * task_samples, (k + 1) * task_samples))
        t0 = time.perf_counter()
        run_samples(build, bases, dist, 0, idx)
        a = (time.perf_counter() - t0) / task_samples
        t0 = time.perf_counter()
        for _ in range(task_samples):
            build.simulate(x0, des, p, base.n_steps, check=False)
        b = (time.perf_counter() - t0) / task_samples
        pushes = [sample_push(dist, 0, i, base.duration, base.dt) for i in idx]
        t0 = time.perf_counter()
        for s in pushes:
            simulate(build, probe_scenario(base, s["point"], s["direction_deg"], s["impulse"], s["time"]),
                     chunk=1 << 30, warn=False)
        c = (time.perf_counter() - t0) / task_samples
        per_traj.append(a)
        whole.append(b)
        direct.append(a / c)
        ratios.append(a / b)
    out: dict[str, Any] = {
        "study_trajectory": {**stats(per_traj), "method": "run_samples: sample, simulate (summary), per trajectory"},
        "study_whole_call": {**stats(whole), "method": "Build.simulate, the whole unpushed trajectory in one call"},
        "study_trajectory_overhead": float(np.median(ratios)),
        "study_trajectory_overhead_spread": [float(min(ratios)), float(max(ratios))],
        # the study machinery alone: a task's trajectory over a plain simulate() of the same push
        "study_task_vs_simulate": float(np.median(direct)),
    }
    say(f"studies: {samples} Monte-Carlo pushes on 1 and 2 process workers, {repeats} rounds")
    walls: dict[int, list[float]] = {1: [], 2: []}
    tasks: dict[int, int] = {}
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=spawn) as one, ProcessPoolExecutor(2, mp_context=spawn) as two:
        for ex, n in ((one, 1), (two, 2)):
            list(ex.map(_warm, [build] * (2 * n)))
        for _ in range(repeats):
            for ex, n in ((one, 1), (two, 2)):
                mc = monte_carlo(build, scenario, samples, seed=0, distribution=dist, executor=ex, workers=2)
                walls[n].append(mc.wall_s)
                tasks[n] = mc.tasks
    speed = [a / b for a, b in zip(walls[1], walls[2])]
    out.update({
        "study_wall_1_worker": stats(walls[1]), "study_wall_2_workers": stats(walls[2]),
        "study_speedup_2v1": float(np.median(speed)), "study_speedup_spread": [float(min(speed)), float(max(speed))],
        "study_tasks": tasks[2],
        "study_tasks_per_s": tasks[2] / float(np.median(walls[2])),
        "study_s_per_1000": 1000.0 * float(np.median(walls[2])) / samples,
        "study_samples": samples,
    })
    return out


@section("studies", default=False,
         defaults={"studies_samples": 200, "studies_pairs": 5, "studies_repeats": 3},
         quick={"studies_samples": 60, "studies_pairs": 3, "studies_repeats": 2},
         targets={"study 2 workers vs 1": ("study_speedup_2v1", ">=", 1.7, "x"),
                  "study per-trajectory overhead": ("study_trajectory_overhead", "<=", 1.2, "x")})
def studies(ctx: Context) -> None:
    """Monte-Carlo study scaling: 2 process workers vs 1, tasks/s, per-trajectory overhead."""
    from zmpguard.runtime.scenario import load_scenario

    b = ctx.build()
    sc = load_scenario(ctx.scenario().name, b.joint_names, b.point_names, tuple(b.support))
    ctx.R.update(measure_studies(b, sc, samples=int(ctx.cfg["studies_samples"]), pairs=int(ctx.cfg["studies_pairs"]),
                                 repeats=int(ctx.cfg["studies_repeats"]), say=ctx.say))
    ctx.notes.append("studies: the 2-vs-1 ratio needs two idle cores; on a shared machine it measures the sharing")
