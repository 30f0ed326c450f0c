"""Section ``step``: the closed-loop step (controller + RK4 plant) per call, from
the build's C loop and through the zero-copy Python fast path; the controller
alone through the fast path."""

from __future__ import annotations

from typing import Callable

import numpy as np

from zmpguard.bench.common import pinned_cpu, repeat, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["step", "c_loop_step_us"]


def c_loop_step_us(ctx: Context, reps: int) -> dict:
    """Per-step time (us) of ``Build.simulate`` over the whole scenario (no pushes)."""
    build, S = ctx.build(), ctx.scenario()
    t = repeat(lambda: build.simulate(S.x0, S.des, S.p, S.N), reps)
    return stats(t, 1e6 / S.N)


@section("step", defaults={"repeats": 7, "step_calls": 20000}, quick={"repeats": 3, "step_calls": 5000},
         targets={"closed-loop step (C loop)": ("closed_loop_step_us", "<=", 1.5, "us"),
                  "real-time factor (C loop)": ("closed_loop_rtf", ">=", 650.0, "x")})
def step(ctx: Context) -> None:
    """Closed-loop step from the C loop and the Python fast path; controller step."""
    build, S = ctx.build(), ctx.scenario()
    reps = ctx.reps
    R = ctx.R
    with pinned_cpu() as cpu:
        R["machine"]["pinned_cpu"] = cpu
        ctx.say("closed-loop step: C loop")
        R["closed_loop_step_c"] = c_loop_step_us(ctx, reps)
        R["closed_loop_step_us"] = R["closed_loop_step_c"]["median"]
        # real time per step is the scenario's dt
        R["closed_loop_rtf"] = S.dt * 1e6 / R["closed_loop_step_us"]

        ctx.say("closed-loop and controller steps: Python fast path")
        calls = int(ctx.cfg["step_calls"])
        xin = S.x0.copy()
        din = S.des[:, 0].copy()
        pv = np.ascontiguousarray(S.p)
        cl = build.function("closed_loop").bind(xin, din, pv)
        ctrl = build.function("controller").bind(xin, din, pv)

        def loop(trig: Callable[[], None]) -> Callable[[], None]:
            def run() -> None:
                for _ in range(calls):
                    trig()
            return run

        R["closed_loop_step_python"] = stats(repeat(loop(cl.trigger), reps), 1e6 / calls)
        R["controller_step_python"] = stats(repeat(loop(ctrl.trigger), reps), 1e6 / calls)
        R["controller_step_us"] = R["controller_step_python"]["median"]
        R["python_call_overhead_us"] = stats(repeat(loop(lambda: None), reps), 1e6 / calls)["median"]
    ctx.notes.append(
        "controller_step_us is the controller alone through the zero-copy Python fast path "
        "(Build.function('controller').bind(...).trigger in a Python loop; the build has no C timing loop for the "
        f"controller alone); closed_loop_step_us is from the C loop (Build.simulate, {S.N} steps).")
