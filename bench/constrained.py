"""Section ``constrained``: the closed-loop step with every condition of the
invariance controller on (ZMP with margin, contact, friction, joint position and
speed limits, motor torque and input limits) against the ZMP-only controller, on
the same push scenario and the same C loop; and the controller alone."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import pinned_cpu, repeat, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section
from zmpguard.runtime.params import CONDITIONS, NO_LIMIT

__all__ = ["constrained", "constrained_params"]


def constrained_params(build: Any, sc: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(all_on, zmp_only)`` parameter vectors of the scenario: every optional condition
    switched on (limits from the description; a joint without an input limit gets a
    non-binding one, so the rows are still formed and checked), and none."""
    cp = sc.controller_params(build.description)
    v_max = np.where(cp.v_max >= NO_LIMIT, 1e6, cp.v_max)
    tau_max = np.where(cp.tau_max >= NO_LIMIT, 1e6, cp.tau_max)
    qd_max = np.where(cp.qd_max >= NO_LIMIT, 1e3, cp.qd_max)
    on = cp.replace(enabled=CONDITIONS, f_min=max(cp.f_min, 1.0), v_max=v_max, tau_max=tau_max, qd_max=qd_max)
    off = cp.replace(enabled=())
    return on.pack(build.param_layout), off.pack(build.param_layout)


@section("constrained", defaults={"repeats": 7, "step_calls": 20000}, quick={"repeats": 3, "step_calls": 5000},
         targets={"closed-loop step, every condition on (C loop)": ("closed_loop_constrained_step_us", "<=", 3.0, "us"),
                  "controller alone, every condition on": ("controller_constrained_step_us", "<=", 1.5, "us")})
def constrained(ctx: Context) -> None:
    """Closed-loop and controller steps with every condition on, and with the ZMP alone."""
    build, S = ctx.build(), ctx.scenario()
    reps = ctx.reps
    R = ctx.R
    p_on, p_off = constrained_params(build, S.sc)
    calls = int(ctx.cfg["step_calls"])
    with pinned_cpu():
        for key, p in (("constrained", p_on), ("zmp_only", p_off)):
            ctx.say(f"closed-loop step ({key.replace('_', ' ')}): C loop")
            t = repeat(lambda p=p: build.simulate(S.x0, S.des, p, S.N), reps)
            R[f"closed_loop_{key}_step_c"] = stats(t, 1e6 / S.N)
            R[f"closed_loop_{key}_step_us"] = R[f"closed_loop_{key}_step_c"]["median"]
            xin = S.x0.copy()
            din = S.des[:, 0].copy()
            pv = np.ascontiguousarray(p)
            trig = build.function("controller").bind(xin, din, pv).trigger
            none: Callable[[], None] = lambda: None  # noqa: E731

            def loop(fn: Callable[[], None]) -> Callable[[], None]:
                def run() -> None:
                    for _ in range(calls):
                        fn()
                return run

            ctl = stats(repeat(loop(trig), reps), 1e6 / calls)
            over = stats(repeat(loop(none), reps), 1e6 / calls)["median"]
            R[f"controller_{key}_step_python"] = ctl
            # the controller alone: the fast-path call less the bare Python loop
            R[f"controller_{key}_step_us"] = max(ctl["median"] - over, 0.0)
        xs, logs = build.simulate(S.x0, S.des, p_on, S.N)
        L = build.unpack("log", logs)
        R["constrained_qp_steps_max"] = int(np.max(L["qp_steps"])) if L["qp_steps"].size else 0
        R["constrained_ratio"] = R["closed_loop_constrained_step_us"] / R["closed_loop_zmp_only_step_us"]
    ctx.notes.append(
        "closed_loop_constrained_step_us: the push scenario's C loop (Build.simulate, no pushes) with every "
        "condition on (contact, friction, joint position and speed, motor torque and input limits; limits from "
        "the description, non-binding where it has none); closed_loop_zmp_only_step_us the same loop with the "
        "ZMP condition alone; controller_*_step_us the controller through the zero-copy Python fast path less "
        "the bare Python loop.")
