"""Section ``spread``: the two targets met only in quiet phases of this shared
machine -- closed-loop step <= 1.5 us and Python loop <= 1.3x -- measured in
``spread_runs`` separate runs (each a median over ``repeats``, as in the
``step`` and ``scenario`` sections) spaced ``spread_gap_s`` apart, reported as
min / median / max of the run medians."""

from __future__ import annotations

import time

import numpy as np

from zmpguard.bench.common import pinned_cpu, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section
from zmpguard.bench.scenario import python_loop_ratio
from zmpguard.bench.step import c_loop_step_us

__all__ = ["spread"]


@section("spread", defaults={"spread_runs": 5, "spread_gap_s": 1.0}, quick={"spread_runs": 3, "spread_gap_s": 0.2})
def spread(ctx: Context) -> None:
    """Spread over repeated runs of the closed-loop step and the Python-loop ratio."""
    build, S = ctx.build(), ctx.scenario()
    runs = int(ctx.cfg["spread_runs"])
    steps, ratios = [], []
    with pinned_cpu():
        for i in range(runs):
            ctx.say(f"spread: run {i + 1}/{runs}")
            if i:
                time.sleep(float(ctx.cfg["spread_gap_s"]))
            steps.append(c_loop_step_us(ctx, ctx.reps)["median"])
            ratios.append(float(np.median(python_loop_ratio(build, S, max(ctx.reps, 5))[2])))
    ctx.R["closed_loop_step_us_spread"] = {**stats(steps), "runs": steps, "target": "<= 1.5 us",
                                           "runs_meeting": int(sum(s <= 1.5 for s in steps))}
    ctx.R["python_loop_ratio_spread"] = {**stats(ratios), "runs": ratios, "target": "<= 1.3x",
                                         "runs_meeting": int(sum(r <= 1.3 for r in ratios))}
    ctx.notes.append(
        f"*_spread: {runs} separate runs {ctx.cfg['spread_gap_s']:g} s apart, each the median of its repeats; "
        "min / median / max over the runs show how the quiet-phase targets move with the machine's load.")
