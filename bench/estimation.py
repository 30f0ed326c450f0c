"""Section ``estimation``: what the disturbance estimator costs per control step.

In one process, interleaved per repeat (so load affects both alike): the plug-in
:class:`~zmpguard.runtime.running.controller.Controller` (``check=False``, ``record=False``)
stepped along the push scenario's own-plant run, without the estimator, with it, and with it
predicting over a known delay of 5 steps; and the compiled functions' bound calls alone (the
controller's, the estimator's and the RK4 plant step the prediction calls). Ratios are per
repeat (the same states, the same order), reported as median (min-max)."""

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
    """The estimator's cost per step: Controller with and without it, and the bound calls alone."""
    from zmpguard.runtime.running.controller import Controller
    from zmpguard.runtime.running.simulate import simulate

    build, S = ctx.build(), ctx.scenario()
    sc = S.sc
    R = ctx.R
    N = min(int(ctx.cfg["estimation_steps"]), sc.n_steps)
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
    f_ctl = build.function("controller").bind(xp, des, p).trigger
    e = ctls["on"].estimator
    f_est = e._call.trigger  # the estimator's own bound call, on its last inputs
    plant = build.function("plant_step")
    v0, dtv = np.zeros(n), np.array([sc.dt])
    f_pl = plant.bind(xp, v0, dtv).trigger
    calls = 20000

    def loop(fn: Callable[[], None]) -> Callable[[], None]:
        def go() -> None:
            for _ in range(calls):
                fn()
        return go

    def nothing() -> None:
        return None

    timed: dict[str, list[float]] = {k: [] for k in ("off", "on", "delay5", "ctl", "est", "plant", "loop")}
    with pinned_cpu():
        for fn in [run(c) for c in ctls.values()]:
            fn()  # warm-up
        for _ in range(ctx.reps):
            for key, fn in (("off", run(ctls["off"])), ("on", run(ctls["on"])), ("delay5", run(ctls["delay5"])),
                            ("ctl", loop(f_ctl)), ("est", loop(f_est)), ("plant", loop(f_pl)), ("loop", loop(nothing))):
                t0 = time.process_time()
                fn()
                timed[key].append(time.process_time() - t0)
    per = {k: np.array(v) / (N if k in ("off", "on", "delay5") else calls) * 1e6 for k, v in timed.items()}
    R["estimation_controller_step_us"] = stats(per["off"])
    R["estimation_on_step_us"] = stats(per["on"])
    R["estimation_delay5_step_us"] = stats(per["delay5"])
    R["estimation_on_ratio"] = stats(per["on"] / per["off"])
    R["estimation_delay5_ratio"] = stats(per["delay5"] / per["off"])
    R["estimator_call_us"] = stats(np.maximum(per["est"] - per["loop"], 0.0))
    R["controller_call_us"] = stats(np.maximum(per["ctl"] - per["loop"], 0.0))
    R["plant_call_us"] = stats(np.maximum(per["plant"] - per["loop"], 0.0))
    R["estimator_to_controller_call_ratio"] = stats((per["est"] - per["loop"]) / (per["ctl"] - per["loop"]))
    ctx.notes.append(
        "estimation_*: CPU time per Controller.step (check=False, record=False) along 3000 steps of the push run "
        "(from 1.5 s: the posture move, the push and its corrective episode), without the estimator, with it, and "
        "with it predicting over 5 steps; ratios per interleaved repeat. *_call_us: the compiled functions' bound "
        "calls alone (less the bare Python loop).")
