"""Section ``scaling`` (on demand): the generated closed-loop step against the
C++/Pinocchio peer on planar chains and binary trees of 1..32 joints -- step
time, callgrind instructions per step and compile time, with the fitted
exponents -- and a study of what bounds the generated code's expression growth.

Why the generated code grows: CasADi traces the whole closed-loop step into
one flat expression graph. The forward dynamics is an L^T D L solve of the
mass matrix, which is dense for a chain (cost ~ n^3 / 6 per solve, five solves
per step: one in the controller, four in RK4) and sparse along the tree for a
branched robot (cost ~ n * depth^2); the ZMP derivatives come from AD of the
same graph. Pinocchio's ``aba`` is O(n) and ``computeRNEADerivatives`` O(n *
depth), evaluated with loops over joints and no code growth. So the generated
code's instruction count grows faster than the peer's; the crossover is where
the peer wins. The study (``scaling_study_n``) measures three ways to bound the
growth on one robot: splitting the function (the RK4 stages call one compiled
``plant_rhs`` instead of inlining four copies), CasADi's ``cse`` setting, and
the C optimisation level (what CasADi's ``jit`` options would pass).
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from zmpguard.bench.common import callgrind_casadi_step, chain_params, fit_exponent, harness_cc, pinned_cpu
from zmpguard.bench.context import Context
from zmpguard.bench.peer_section import compare_with_peer, peer_executable
from zmpguard.bench.registry import section
from zmpguard.bench.robots import scaling_description

__all__ = ["scaling", "fits", "closed_loop_variants"]


def fits(rows: list[dict[str, Any]], n_min: int = 4) -> dict[str, Any]:
    """Per kind: exponents k of ``y ~ n^k`` fitted over ``n >= n_min`` for the
    generated and peer step times and callgrind counts, the generated compile
    time and instruction count; the crossover (smallest n where the peer is
    faster by callgrind count, else by time), or None."""
    out: dict[str, Any] = {}
    for kind in sorted({r["kind"] for r in rows}):
        rs = sorted((r for r in rows if r["kind"] == kind and r["n"] >= n_min), key=lambda r: r["n"])
        n = [r["n"] for r in rs]

        def col(key: str, sub: str | None = None) -> list[float]:
            return [float(((r.get(key) or {}).get(sub) if sub else r.get(key)) or np.nan) for r in rs]

        cross = None
        for r in sorted((r for r in rows if r["kind"] == kind), key=lambda r: r["n"]):
            cg = r.get("callgrind_instr_per_step") or {}
            ratio = cg.get("ratio") or r.get("ratio")
            if ratio is not None and ratio < 1.0:
                cross = r["n"]
                break
        out[kind] = {
            "n_min": n_min, "n": n,
            "generated_step": fit_exponent(n, col("generated_step_us")),
            "pinocchio_step": fit_exponent(n, col("pinocchio_step_us")),
            "generated_callgrind": fit_exponent(n, col("callgrind_instr_per_step", "generated")),
            "pinocchio_callgrind": fit_exponent(n, col("callgrind_instr_per_step", "pinocchio_cpp")),
            "generated_compile": fit_exponent(n, col("compile_s")),
            "instructions": fit_exponent(n, col("instructions")),
            "crossover_n": cross,
        }
        # where the callgrind power laws would meet, extrapolated from the largest n
        kg, kp = out[kind]["generated_callgrind"], out[kind]["pinocchio_callgrind"]
        last = rs[-1] if rs else {}
        cg = last.get("callgrind_instr_per_step") or {}
        if cross is None and kg and kp and kg > kp and cg.get("ratio"):
            out[kind]["crossover_n_extrapolated"] = float(last["n"] * cg["ratio"] ** (1.0 / (kg - kp)))
    return out


def _row(ctx: Context, exe: Path, kind: str, n: int) -> dict[str, Any]:
    from zmpguard.codegen.build import build as _build
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.running.simulate import initial_state

    cfg = ctx.cfg
    t0 = time.perf_counter()
    res = _build(scaling_description(kind, n), build_root=ctx.build_root)
    wall = time.perf_counter() - t0
    b = load_build(res.path)
    m = b.manifest
    p = chain_params(b)
    steps = int(cfg["scaling_steps"])
    x0 = initial_state(b, 0.02 * (-1.0) ** np.arange(n))
    des = np.zeros((4 * n, steps), order="F")
    X, L = b.simulate(x0, des, p, steps)
    mc = min(200, steps)
    with pinned_cpu():
        rec = compare_with_peer(ctx, exe, b, x0, des, p, [("t = 0", x0, 0, X[:, :mc + 1], L[:, :mc])],
                                (X[:, mc // 2], des[:, 0]), int(cfg["scaling_repeats"]),
                                bool(cfg["scaling_callgrind"]), float(cfg.get("tol", 1e-6)))
    for c in rec["checks"]:
        c["impl"] += f" [{kind} {n}]"
        ctx.check(c)
    srcs = list((Path(b.path) / "src").glob("*.c"))
    row = {"kind": kind, "n": n, "instructions": (m.get("instructions") or {}).get("closed_loop"),
           "generate_s": m.get("generate_s"), "compile_s": m.get("compile_s"), "cached": bool(res.reused),
           "build_wall_s": wall, "c_source_bytes": int(sum(s.stat().st_size for s in srcs)), "ok": rec["ok"]}
    if rec["ok"]:
        row.update({"generated_step_us": rec["generated_closed_loop_step_us"]["median"],
                    "pinocchio_step_us": rec["closed_loop_step_us"]["median"], "ratio": rec["speedup"],
                    "generated_step": rec["generated_closed_loop_step_us"], "pinocchio_step": rec["closed_loop_step_us"]})
        if "callgrind_instr_per_step" in rec:
            row["callgrind_instr_per_step"] = rec["callgrind_instr_per_step"]
    return row


def closed_loop_variants(description: Any) -> dict[str, tuple[Any, int]]:
    """``closed_loop`` written three ways, ``name -> (casadi.Function, SX instructions)``:

    * ``inlined``: the build's form, one SX graph with ``cse`` (four inlined
      copies of the plant right-hand side);
    * ``no-cse``: the same graph without ``casadi.cse``;
    * ``split``: an MX function calling the controller once and one compiled
      ``plant_rhs`` (SX, cse) four times -- the RK4 stages share one body.
    """
    import casadi as ca

    from zmpguard.codegen.control import control_functions
    from zmpguard.codegen.model import build_model
    from zmpguard.runtime.params import layout_size, offsets, param_layout

    model = build_model(description)
    fns = control_functions(model)
    n = model.n

    def sx(f: Any, cse: bool) -> Any:
        x = f.sx_in()
        y = f.call(x)
        return ca.Function(f.name(), x, ca.cse(y) if cse else y, f.name_in(), f.name_out())

    inl = sx(fns["closed_loop"], True)
    raw = sx(fns["closed_loop"], False)
    ctrl = sx(fns["controller"], True)
    rhs = sx(fns["plant_rhs"], True)
    xp, des = ca.MX.sym("xp", 3 * n), ca.MX.sym("des", 4 * n)
    p = ca.MX.sym("p", layout_size(param_layout(n)))
    k0, _k1 = offsets(param_layout(n))["dt"]
    h = p[k0]
    v, _u, lg = ctrl(xp, des, p)
    k1 = rhs(xp, v)
    k2 = rhs(xp + h / 2 * k1, v)
    k3 = rhs(xp + h / 2 * k2, v)
    k4 = rhs(xp + h * k3, v)
    split = ca.Function("closed_loop", [xp, des, p], [xp + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), lg],
                        ["xp", "des", "p"], ["xp_next", "log"])
    return {"inlined": (inl, int(inl.n_instructions())), "no-cse": (raw, int(raw.n_instructions())),
            "split": (split, int(ctrl.n_instructions() + rhs.n_instructions()))}


def _compile_variant(f: Any, workdir: Path, tag: str, opt: str) -> tuple[Path, float, int]:
    import casadi as ca

    d = workdir / tag
    d.mkdir()
    cg = ca.CodeGenerator(f"variant_{tag}.c", {"with_header": False})
    cg.add(f)
    src = Path(cg.generate(str(d) + "/"))
    lib = d / f"libvariant_{tag}.so"
    cc = harness_cc() or ["cc"]
    t0 = time.perf_counter()
    subprocess.run([*cc, opt, "-fPIC", "-shared", "-std=c99", str(src), "-o", str(lib), "-lm"], check=True,
                   capture_output=True, timeout=3600)
    return lib, time.perf_counter() - t0, src.stat().st_size


def _study(ctx: Context, exe: Path, kind: str, n: int) -> dict[str, Any]:
    """Bounding the expression growth on one robot: variants of closed_loop
    compiled alone, each timed in the peer's C++ loop against the peer."""
    from zmpguard.codegen.build import build as _build
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.running.simulate import initial_state

    from zmpguard.bench.peer import PinocchioCppPeer

    desc = scaling_description(kind, n)
    b = load_build(_build(desc, build_root=ctx.build_root).path)
    p = chain_params(b)
    steps = int(ctx.cfg["scaling_steps"])
    x0 = initial_state(b, 0.02 * (-1.0) ** np.arange(n))
    des = np.zeros((4 * n, steps), order="F")
    X, _L = b.simulate(x0, des, p, steps)
    variants = closed_loop_variants(b.description)
    plan = [("inlined SX + cse, -O2 (the build's form)", "inlined", "-O2"),
            ("inlined SX + cse, -O1", "inlined", "-O1"),
            ("inlined SX without cse, -O2", "no-cse", "-O2"),
            ("split: plant_rhs called 4x, -O2", "split", "-O2")]
    out = []
    with tempfile.TemporaryDirectory(prefix="zmpg-study-") as td:
        peer = PinocchioCppPeer(exe, b.description, b.param_layout, Path(td))
        for i, (label, key, opt) in enumerate(plan):
            ctx.say(f"scaling study ({kind} {n}): {label}")
            f, instr = variants[key]
            lib, comp, size = _compile_variant(f, Path(td), f"v{i}", opt)
            # the variant must reproduce the build's trajectory before it is timed
            xv = x0.copy()
            ok = True
            for k in range(min(50, steps)):
                xn, _ = f(xv, des[:, k], p)
                xv = np.ravel(np.asarray(xn))
                ok = ok and bool(np.max(np.abs(xv - X[:, k + 1])) < 1e-9)
            row = {"variant": label, "instructions": instr, "c_bytes": size, "compile_s": comp, "ok": ok}
            if ok:
                with pinned_cpu():
                    T = peer.time(x0, des, p, int(ctx.cfg["scaling_repeats"]), (X[:, 1], des[:, 0]), library=lib)
                row["step_us"] = float(np.median(T["generated_closed_loop_step_us"]))
                row["pinocchio_step_us"] = float(np.median(T["closed_loop_step_us"]))
                row["step_us_min"] = float(np.min(T["generated_closed_loop_step_us"]))
                row["ratio"] = float(np.median(np.array(T["closed_loop_step_us"])
                                               / np.array(T["generated_closed_loop_step_us"])))
                if ctx.cfg["scaling_callgrind"]:
                    row["callgrind_instr_per_step"] = callgrind_casadi_step(lib, x0, des[:, :50], p, Path(td))
            out.append(row)
    return {"kind": kind, "n": n, "variants": out}


@section("scaling", default=False, robot="own",
         defaults={"scaling_sizes": (1, 2, 4, 8, 16, 24, 32), "scaling_kinds": ("chain", "tree"),
                   "scaling_steps": 1000, "scaling_repeats": 5, "scaling_callgrind": True,
                   "scaling_study": "chain:16"},
         quick={"scaling_sizes": (1, 2, 4, 8), "scaling_repeats": 3, "scaling_callgrind": False,
                "scaling_study": ""})
def scaling(ctx: Context) -> None:
    """Chains and trees of 1..32 joints: generated vs C++/Pinocchio step, compile, fitted exponents."""
    exe, rec = peer_executable(ctx)
    if exe is None:
        ctx.R["scaling"] = {"skipped": rec["skipped"], "rows": []}
        ctx.notes.append(rec["skipped"])
        return
    cfg = ctx.cfg
    rows = []
    for kind in cfg["scaling_kinds"]:
        for n in cfg["scaling_sizes"]:
            ctx.say(f"scaling: {kind} of {n} joints (build, check, time)")
            rows.append(_row(ctx, exe, kind, int(n)))
    S: dict[str, Any] = {"rows": rows, "fits": fits(rows), "peer_compile_s": rec["compile_s"]}
    study = str(cfg["scaling_study"] or "")
    if study:
        kind, _, n = study.partition(":")
        S["study"] = _study(ctx, exe, kind, int(n))
    ctx.R["scaling"] = S
    ctx.notes.append(
        "scaling: generated builds are cached in the build root (compile_s is the build's own, all exported "
        "functions, 2 jobs); the peer is one binary for every robot (its compile_s once). Exponents are fitted "
        "over n >= 4; callgrind counts are the noise-free complement of the loaded machine's timings.")
