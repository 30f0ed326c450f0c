"""Section ``chains``: the generated closed-loop step over planar chains of
1..16 links (CasADi instructions, compile time, step time, callgrind)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from zmpguard.bench.common import callgrind_per_step, chain_params, repeat, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section
from zmpguard.bench.robots import chain_description

__all__ = ["chains"]


@section("chains", robot="own", defaults={"chains": (1, 2, 4, 8, 16), "chain_steps": 2000},
         quick={"chains": (1, 2, 4, 8), "chain_steps": 1000},
         targets={"16-link chain step": ("chain16_step_us", "<=", 10.0, "us")})
def chains(ctx: Context) -> None:
    """Cold builds and C-loop step times of planar chains (default 1, 2, 4, 8, 16 links)."""
    from zmpguard.codegen.build import build as _build
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.running.simulate import initial_state

    R, cfg = ctx.R, ctx.cfg
    R["chains"] = []
    with tempfile.TemporaryDirectory(prefix="zmpg-chains-") as td:
        for nl in cfg["chains"]:
            ctx.say(f"scaling: {nl}-link chain")
            t0 = time.perf_counter()
            res = _build(chain_description(nl), build_root=td, force=True)
            wall = time.perf_counter() - t0
            b = load_build(res.path)
            pc = chain_params(b)
            xc = initial_state(b, 0.02 * (-1.0) ** np.arange(nl))
            steps = int(cfg["chain_steps"])
            ts = repeat(lambda: b.simulate(xc, np.zeros(4 * nl), pc, steps), ctx.reps)
            row = {"links": nl, "instructions": res.instructions.get("closed_loop"),
                   "generate_s": res.generate_s, "compile_s": res.compile_s, "build_s": wall,
                   "step_us": stats(ts, 1e6 / steps)}
            if cfg["callgrind"]:
                row["callgrind_instr_per_step"] = callgrind_per_step(b, xc, np.zeros(4 * nl), pc, Path(td))
            R["chains"].append(row)
    c16 = [c for c in R["chains"] if c["links"] == 16]
    R["chain16_step_us"] = c16[0]["step_us"]["median"] if c16 else None
    if not c16:
        ctx.notes.append("the 16-link chain was not in this run's chains (--quick); chain16_step_us is null")
