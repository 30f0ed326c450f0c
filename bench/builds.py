"""Sections ``profile`` (instruction counts, library and source sizes, callgrind)
and ``builds`` (cold generate + compile and warm loads)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from zmpguard.bench.common import callgrind_per_step, repeat, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["profile", "builds"]


@section("profile", defaults={"callgrind": True}, quick={"callgrind": False})
def profile(ctx: Context) -> None:
    """CasADi instruction counts, library and C source sizes, callgrind instructions per step."""
    build, S = ctx.build(), ctx.scenario()
    m = build.manifest
    srcs = sorted((Path(build.path) / "src").glob("*.c"))
    ctx.R["profile"] = {
        "instructions": {k: m.get("instructions", {}).get(k) for k in
                         ("closed_loop", "controller", "plant_step", "plant_rhs", "forward_dynamics",
                          "zmp_gradients", "v_of_u")},
        "library_bytes": (Path(build.path) / m["library"]).stat().st_size if m.get("library") else None,
        "c_source_bytes": {p.name: p.stat().st_size for p in srcs},
        "flags": m.get("flags"),
    }
    if ctx.cfg["callgrind"]:
        ctx.say("callgrind instruction count of the closed-loop step")
        with tempfile.TemporaryDirectory(prefix="zmpg-cg-") as td:
            ctx.R["profile"]["callgrind_instr_per_step"] = callgrind_per_step(build, S.x0, S.des[:, 0], S.p,
                                                                              Path(td))


@section("builds", robot="any", defaults={"cold_robots": None, "cold_repeats": 2, "new_process": True},
         quick={"cold_robots": "robot", "cold_repeats": 1},
         targets={"cold generate + compile": ("cold_build_s", "<=", 3.0, "s"),
                  "warm load": ("warm_load_s", "<=", 0.050, "s")})
def builds(ctx: Context) -> None:
    """Cold generate + compile of the bundled robots; warm loads by name, folder and in a new process."""
    from zmpguard.codegen.build import build as _build
    from zmpguard.codegen.description import bundled_robots
    from zmpguard.runtime.loading.library import load_build

    cfg, R, robot, build_root = ctx.cfg, ctx.R, ctx.robot, ctx.build_root
    reps = ctx.reps
    robots = bundled_robots() if cfg["cold_robots"] is None else (
        [robot] if cfg["cold_robots"] == "robot" else list(cfg["cold_robots"]))
    R["cold_build"] = {}
    R["warm_load"] = {}
    for name in robots:
        ctx.say(f"cold generate + compile: {name}")
        walls, gens, comps = [], [], []
        for _ in range(int(cfg["cold_repeats"])):
            td = tempfile.mkdtemp(prefix="zmpg-bench-")
            try:
                t0 = time.perf_counter()
                res = _build(name, build_root=td, force=True)
                walls.append(time.perf_counter() - t0)
                gens.append(res.generate_s)
                comps.append(res.compile_s)
            finally:
                shutil.rmtree(td, ignore_errors=True)
        R["cold_build"][name] = {"wall": stats(walls), "generate": stats(gens), "compile": stats(comps)}
        ctx.say(f"warm load: {name}")
        b = load_build(name, build_root)
        by_name = repeat(lambda: load_build(name, build_root), max(reps, 5))
        by_dir = repeat(lambda: load_build(b.path), max(reps, 5))
        R["warm_load"][name] = {"by_name": stats(by_name), "by_directory": stats(by_dir)}
    R["cold_build_s"] = R["cold_build"][robot]["wall"]["median"] if robot in R["cold_build"] else None
    if robot not in R["warm_load"]:
        by_name = repeat(lambda: load_build(robot, build_root), max(reps, 5))
        R["warm_load"][robot] = {"by_name": stats(by_name)}
    R["warm_load_s"] = R["warm_load"][robot]["by_name"]["median"]
    if cfg["new_process"]:
        code = ("import time; t0 = time.perf_counter(); from zmpguard.runtime.loading.library import load_build; "
                "t1 = time.perf_counter(); b = load_build(%r%s); t2 = time.perf_counter(); "
                "print(t1 - t0, t2 - t1)") % (robot, "" if build_root is None else f", {str(build_root)!r}")
        vals = []
        for _ in range(2 if ctx.quick else 3):
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
            wall = time.perf_counter() - t0
            try:
                imp_s, load_s = map(float, out.stdout.split()[-2:])
                vals.append((wall, imp_s, load_s))
            except ValueError:
                pass
        if vals:
            a = np.array(vals)
            R["warm_load_new_process"] = {"process_wall": stats(a[:, 0]), "import_runtime": stats(a[:, 1]),
                                          "load_build": stats(a[:, 2])}
    ctx.notes.append(
        "warm_load_s: load_build(<robot name>) of an existing build in a process that has loaded one "
        "before (key computation, manifest validation, library sha256, dlopen); by_directory loads a "
        "build folder (manifest only); warm_load_new_process adds interpreter start-up and imports "
        "(the first load in a process also imports zmpguard.codegen for the key).")
