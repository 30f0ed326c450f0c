"""Section ``portrait``: a 1000-trajectory zero-dynamics phase portrait (batched compiled rollout)."""

from __future__ import annotations

import numpy as np

from zmpguard.bench.common import chain_params, repeat, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["portrait"]


@section("portrait", robot="own", defaults={"portrait_repeats": 5}, quick={"portrait_repeats": 3},
         targets={"1000-trajectory portrait": ("phase_portrait_s", "<=", 0.2, "s")})
def portrait(ctx: Context) -> None:
    """single_joint phase portrait: 1000 trajectories x 2000 RK4 steps on 2 threads."""
    from zmpguard.runtime.loading.library import load_build

    ctx.say("phase portrait: 1000 trajectories x 2000 RK4 steps")
    R = ctx.R
    sj = load_build("single_joint", ctx.build_root)
    qs, qds = np.meshgrid(np.linspace(-1.0, 1.0, 40), np.linspace(-3.0, 3.0, 25))
    x0 = np.asfortranarray(np.vstack([qs.ravel(), qds.ravel()]))
    reps = int(ctx.cfg["portrait_repeats"])
    if "zd_step" in sj.rollout_names:
        pz = np.array([0.0, 1e-3])
        tp = repeat(lambda: sj.rollout("zd_step", x0, pz, 2000, stride=10, n_threads=2), reps)
        R["phase_portrait"] = {**stats(tp), "method": "Build.rollout('zd_step', 2 x 1000, r* = 0, dt = 1 ms, "
                               "2000 steps, stride 10, 2 threads)"}
    else:
        psj = chain_params(sj)
        xs0 = [np.array([q, qd, 0.0]) for q, qd in x0.T]

        def closed() -> None:
            for x in xs0:
                sj.simulate(x, np.zeros(4), psj, 2000, check=False)
        tp = repeat(closed, reps)
        R["phase_portrait"] = {**stats(tp), "method": "fallback: 1000 closed-loop Build.simulate runs "
                               "(the build has no zd_step rollout)"}
        ctx.notes.append("phase portrait used the closed-loop rollout fallback (no zd_step in the build)")
    R["phase_portrait_s"] = R["phase_portrait"]["median"]
