"""Section ``estimation``: what the disturbance estimator costs per control step.

In one process, interleaved per repeat (so load affects both alike): the plug-in
:class:`~zmpguard.runtime.running.controller.Controller` (``check=False``, ``record=False``)
stepped along the push scenario's own-plant run, without the estimator, with it, and with it
predicting over a known delay of 5 steps; and the compiled functions' bound calls alone (the
controller's, the estimator's and the RK4 plant step the prediction calls). Ratios are per
repeat (the same states, the same order), reported as median (min-max). Where the robot's bundled
scenario runs another law than the benchmark scenario (humanoid8: capture against the paper's
weighted law), the same is timed for it too, in the same repeats (keys ``estimation_<law>_*``)."""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import pinned_cpu, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["estimation"]


@section("estimation", defaults={"repeats": 7, "estimation_steps": 3000},
         quick={"repeats": 3, "estimation_steps": 1000}, default=False)
def estimation(ctx: Context) -> None:
    """The estimator's cost per step: Controller with and without it, and the bound calls alone; under the
    benchmark scenario's law and, where the robot's bundled scenario runs another (humanoid8: ``one_leg_push``
    under the capture law, the benchmark's ``one_leg_push_paper`` under the weighted law), under that one too."""
    from zmpguard.runtime.setup.scenario import default_scenario, load_scenario

    build, S = ctx.build(), ctx.scenario()
    cases = {"": S.sc}  # key prefix -> scenario
    bundled = load_scenario(default_scenario(build.robot), build.joint_names, build.point_names, tuple(build.support))
    if bundled.controller.law != S.sc.controller.law:
        cases[f"{bundled.controller.law}_"] = bundled
    N = min(int(ctx.cfg["estimation_steps"]), min(sc.n_steps for sc in cases.values()))
    runs = {pre: _variants(build, sc, N) for pre, sc in cases.items()}
    calls = 20000

    def loop(fn: Callable[[], None]) -> Callable[[], None]:
        def go() -> None:
            for _ in range(calls):
                fn()
        return go

    def nothing() -> None:
        return None

    timed: dict[str, list[float]] = {"loop": []}
    jobs: list[tuple[str, Callable[[], None], int]] = []
    for pre, r in runs.items():
        jobs += [(pre + k, fn, N) for k, fn in r["steps"].items()]
        jobs += [(pre + k, loop(fn), calls) for k, fn in r["calls"].items() if k != "plant" or not pre]
    jobs.append(("loop", loop(nothing), calls))
    per_call = {key: count for key, _, count in jobs}
    with pinned_cpu():
        for pre, r in runs.items():
            for fn in r["steps"].values():
                fn()  # warm-up
        for _ in range(ctx.reps):
            for key, fn, _ in jobs:
                t0 = time.process_time()
                fn()
                timed.setdefault(key, []).append(time.process_time() - t0)
    per = {k: np.array(v) / per_call[k] * 1e6 for k, v in timed.items()}
    R = ctx.R
    bare = per["loop"]
    for pre in runs:
        R[f"estimation_{pre}controller_step_us"] = stats(per[pre + "off"])
        R[f"estimation_{pre}on_step_us"] = stats(per[pre + "on"])
        R[f"estimation_{pre}delay5_step_us"] = stats(per[pre + "delay5"])
        R[f"estimation_{pre}on_ratio"] = stats(per[pre + "on"] / per[pre + "off"])
        R[f"estimation_{pre}delay5_ratio"] = stats(per[pre + "delay5"] / per[pre + "off"])
        R[f"{pre}estimator_call_us"] = stats(np.maximum(per[pre + "est"] - bare, 0.0))
        R[f"{pre}controller_call_us"] = stats(np.maximum(per[pre + "ctl"] - bare, 0.0))
        R[f"{pre}estimator_to_controller_call_ratio"] = stats((per[pre + "est"] - bare) / (per[pre + "ctl"] - bare))
    R["plant_call_us"] = stats(np.maximum(per["plant"] - bare, 0.0))
    R["estimation_laws"] = {pre.rstrip("_") or "benchmark": sc.controller.law for pre, sc in cases.items()}
    ctx.notes.append(
        f"estimation_*: CPU time per Controller.step (check=False, record=False) along {N} steps of the push run "
        "(from 1.5 s: the posture move, the push and its corrective episode), without the estimator, with it, and "
        "with it predicting over 5 steps; ratios per interleaved repeat. *_call_us: the compiled functions' bound "
        "calls alone (less the bare Python loop). Keys with a law's name (estimation_capture_*): the robot's bundled "
        "scenario under its own law, on its own run's states.")


def _variants(build: Any, sc: Any, N: int) -> dict[str, dict[str, Callable[[], None]]]:
    """For one scenario: its own-plant run's states from 1.5 s (``N`` steps), the plug-in controller's step
    loops without the estimator (``off``), with it (``on``) and with a 5-step delay (``delay5``), and the bound
    compiled calls of its controller (``ctl``) and estimator (``est``) and of the plant step (``plant``)."""
    from zmpguard.runtime.running.controller import Controller
    from zmpguard.runtime.running.simulate import simulate

    res = simulate(build, sc, warn=False)
    # the states of the run from 1.5 s: the posture move, the 42 N s push and its corrective episode
    k0 = min(1500, sc.n_steps - N)
    Q, QD = res.q[k0:k0 + N], res.qd[k0:k0 + N]
    est = sc.estimation if sc.estimation.enabled else None
    on = sc.with_estimation(est if est is not None else {})
    variants = {"off": sc.with_estimation(None), "on": on,
                "delay5": on.with_estimation(dict(on.estimation.to_dict(sc.joint_names), delay=5))}
    ctls = {k: Controller(build, s, record=False, check=False) for k, s in variants.items()}

    def run(ctl: Any) -> Callable[[], None]:
        def go() -> None:
            ctl.reset(sc.start)
            for k in range(N):
                ctl.step((k0 + k) * sc.dt, Q[k], QD[k])
        return go

    n = build.n
    xp = np.concatenate([Q[0], QD[0], res.tau[k0]])
    des = sc.trajectory.sample(k0 * sc.dt)[:, 0].copy()
    p = np.ascontiguousarray(sc.params(build))
    for ctl in ctls.values():
        run(ctl)()  # the estimator's bound call below holds its last inputs
    steps = {k: run(c) for k, c in ctls.items()}
    plant = build.function("plant_step")
    v0, dtv = np.zeros(n), np.array([sc.dt])
    return {"steps": steps,
            "calls": {"ctl": build.function("controller").bind(xp, des, p).trigger,
                      "est": ctls["on"].estimator._call.trigger,  # the estimator's own bound call, on its last inputs
                      "plant": plant.bind(xp, v0, dtv).trigger}}
