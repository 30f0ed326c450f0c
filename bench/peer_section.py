"""Section ``peer``: the generated closed-loop step against the same step in C++
over Pinocchio (:mod:`zmpguard.bench.peer`), on the benchmark robot and on the
16-link chain: closed-loop step, primitives side by side, callgrind counts.

Two peers share the executable: the project's first one (one ``computeRNEADerivatives`` on a
planar base) and the one written as Pinocchio's experts would (``aba``'s data for the wrench,
``crba``, one time-derivative sweep, no heap allocation, the plant's first RK4 stage from the
controller's q''). Each is first checked against the compiled trajectory (state, ZMP and mode
sequence, from t = 0 and across the first push); only peers that agree are timed. The loops
run in one C++ process, interleaved repeat by repeat, over the same steps and inputs;
``speedup_vs_pinocchio_cpp`` (the project's peer) and ``speedup_vs_pinocchio_cpp_expert`` are
medians of the per-repeat ratios (peer / generated).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from zmpguard.bench.common import chain_params, compare, log_column, pinned_cpu, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["peer", "PRIMITIVES", "compare_with_peer", "peer_executable"]

#: the side-by-side rows: label -> (generated functions summed, peer primitive)
PRIMITIVES: dict[str, tuple[tuple[str, ...], str]] = {
    "forward dynamics": (("forward_dynamics",), "aba"),
    "inverse dynamics": (("inverse_dynamics",), "rnea"),
    "mass matrix": (("mass_matrix",), "crba"),
    "ZMP and its gradients (r, a, b)": (("zmp", "zmp_gradients"), "zmp_and_gradients"),
    "ZMP, gradients and v(u)": (("zmp", "zmp_gradients", "v_of_u"), "zmp_and_gradients"),
    "controller step": (("controller",), "controller"),
    "plant step (RK4, 4 x forward dynamics)": (("plant_step",), "plant_step"),
}


def peer_executable(ctx: Context) -> tuple[Path | None, dict[str, Any]]:
    """The compiled peer (cached under the build root) or ``(None, {"skipped": why})``."""
    from zmpguard.bench.peer import compile_peer, toolchain
    from zmpguard.runtime.errors import PeerUnavailableError

    if ctx.peer is not None:
        return ctx.peer
    try:
        tc = toolchain(native=ctx.native)
        ctx.say("C++/Pinocchio peer: compiling (minutes, once per toolchain; cached)")
        exe, rec = compile_peer(ctx.build_root, tc)
        out: tuple[Path | None, dict[str, Any]] = (exe, {"toolchain": tc.to_dict(), "key": rec["key"],
                                                         "compile_s": rec["compile_s"], "cached": rec["cached"]})
    except PeerUnavailableError as exc:
        out = (None, {"skipped": str(exc)})
    ctx.peer = out
    return out


def _table(gen: dict[str, list[float]], pin: dict[str, list[float]]) -> list[dict[str, Any]]:
    rows = []
    for label, (gnames, pname) in PRIMITIVES.items():
        g = [np.median(gen[nm]) for nm in gnames if nm in gen]
        p = pin.get(pname)
        if len(g) != len(gnames) or p is None:
            continue
        gs, ps = float(sum(g)), float(np.median(p))
        rows.append({"what": label, "generated": list(gnames), "pinocchio": pname, "generated_us": gs,
                     "pinocchio_us": ps, "ratio": ps / gs})
    return rows


def compare_with_peer(ctx: Context, exe: Path, build: Any, x0: np.ndarray, des: np.ndarray, p: np.ndarray,
                      windows: Sequence[tuple[str, np.ndarray, int, np.ndarray, np.ndarray]],
                      probe: tuple[np.ndarray, np.ndarray], repeats: int, callgrind: bool,
                      tol: float) -> dict[str, Any]:
    """Check the peer on ``windows`` ``(label, x_start, k0, X_ref (3n, m+1), L_ref (nlog, m))``
    (desired samples ``des[:, k0:k0+m]``), then time both closed loops over ``des``
    from ``x0`` and the primitives at ``probe``. Returns the JSON-ready record."""
    from zmpguard.bench.peer import VARIANTS, PinocchioCppPeer

    r_row = log_column(build.log_layout, "r")
    mode_row = log_column(build.log_layout, "mode")
    out: dict[str, Any] = {"n": build.n, "checks": []}
    with tempfile.TemporaryDirectory(prefix="zmpg-peer-") as td:
        peers = {v: PinocchioCppPeer(exe, build.description, build.param_layout, Path(td), v) for v in VARIANTS}
        peer = peers["project"]
        ok = True
        for variant, pr in peers.items():
            for label, xs, k0, Xr, Lr in windows:
                m = Xr.shape[1] - 1
                X, L = pr.run(xs, des[:, k0:k0 + m], p)
                # the peer logs r and mode in rows 0 and 2 (codegen/control.py); the build's rows by name
                c = compare(f"pinocchio C++, {variant} ({label})", X.T, L[[0, 2]].T, Xr, Lr[[r_row, mode_row]], tol,
                            r_row=0, mode_row=1)
                out["checks"].append(c)
                ok = ok and c["ok"]
        out["ok"] = bool(ok)
        if not ok:
            return out
        lib = Path(build.path) / build.manifest["library"]
        T = peer.time(x0, des, p, repeats, probe, library=lib)
        tp, tg = np.array(T["closed_loop_step_us"]), np.array(T["generated_closed_loop_step_us"])
        te = np.array(T["expert_closed_loop_step_us"])
        out["steps"] = int(T["steps"])
        out["closed_loop_step_us"] = stats(tp)
        out["expert_closed_loop_step_us"] = stats(te)
        out["generated_closed_loop_step_us"] = stats(tg)
        out["ratio_pairs"] = stats(tp / tg)
        out["expert_ratio_pairs"] = stats(te / tg)
        out["speedup"] = out["ratio_pairs"]["median"]
        out["speedup_expert"] = out["expert_ratio_pairs"]["median"]
        out["primitives_us"] = {k: stats(v) for k, v in T["primitives_us"].items()}
        out["expert_primitives_us"] = {k: stats(v) for k, v in T["expert_primitives_us"].items()}
        out["generated_primitives_us"] = {k: stats(v) for k, v in T["generated_primitives_us"].items()}
        out["side_by_side"] = _table(T["generated_primitives_us"], T["primitives_us"])
        out["pinocchio"] = T["pinocchio"]
        out["eigen"] = T["eigen"]
        out["allocations_per_step"] = {v: pr.allocations(x0, des, p) for v, pr in peers.items()}
        if callgrind:
            from zmpguard.bench.common import callgrind_per_step

            out["callgrind_instr_per_step"] = {
                "pinocchio_cpp": peer.callgrind(x0, des, p),
                "pinocchio_cpp_expert": peers["expert"].callgrind(x0, des, p),
                "generated": callgrind_per_step(build, x0, des[:, 0], p, Path(td)),
            }
            cg = out["callgrind_instr_per_step"]
            if cg["pinocchio_cpp"] and cg["generated"]:
                cg["ratio"] = cg["pinocchio_cpp"] / cg["generated"]
            if cg["pinocchio_cpp_expert"] and cg["generated"]:
                cg["ratio_expert"] = cg["pinocchio_cpp_expert"] / cg["generated"]
    return out


@section("peer", defaults={"peer_repeats": 15, "peer_check_steps": 300, "peer_chain": 16, "peer_chain_steps": 2000,
                           "peer_with_chain": True},
         quick={"peer_repeats": 3, "peer_check_steps": 100, "peer_chain_steps": 1000},
         targets={"speed-up vs Pinocchio C++": ("speedup_vs_pinocchio_cpp", ">=", 5.0, "x"),
                  "speed-up vs the expert Pinocchio C++ peer": ("speedup_vs_pinocchio_cpp_expert", ">=", 7.0, "x")})
def peer(ctx: Context) -> None:
    """The closed loop in C++ over Pinocchio: checked, then timed with its primitives, robot and 16-link chain."""
    R, cfg = ctx.R, ctx.cfg
    exe, rec = peer_executable(ctx)
    R["pinocchio_cpp"] = dict(rec)
    R["speedup_vs_pinocchio_cpp"] = None
    R["speedup_vs_pinocchio_cpp_expert"] = None
    R["speedup_vs_pinocchio_cpp_chain16"] = None
    if exe is None:
        ctx.notes.append(rec["skipped"])
        return
    build, S = ctx.build(), ctx.scenario()
    xp_ref, log_ref = ctx.reference()
    tol = float(cfg["tol"]) if "tol" in cfg else 1e-6
    m = int(cfg["peer_check_steps"])
    push_k = min(S.pushes) if S.pushes else 0
    m_push = min(m, S.N - push_k)
    windows = [("t = 0", S.x0, 0, xp_ref[:, :m + 1], log_ref[:, :m])]
    if S.pushes:
        windows.append((f"{m_push} steps from the push at t = {push_k * S.dt:g} s", xp_ref[:, push_k], push_k,
                        xp_ref[:, push_k:push_k + m_push + 1], log_ref[:, push_k:push_k + m_push]))
    kp = min(push_k + 10, S.N - 1)
    callgrind = bool(cfg.get("callgrind", False))
    with pinned_cpu() as cpu:
        R["machine"]["pinned_cpu"] = cpu
        ctx.say(f"C++/Pinocchio peer: check and time on {ctx.robot}")
        res = compare_with_peer(ctx, exe, build, S.x0, S.des, S.p, windows, (xp_ref[:, kp], S.des[:, kp]),
                                int(cfg["peer_repeats"]), callgrind, tol)
    for c in res["checks"]:
        ctx.check(c)
    R["pinocchio_cpp"].update(res)
    if res["ok"]:
        R["speedup_vs_pinocchio_cpp"] = res["speedup"]
        R["speedup_vs_pinocchio_cpp_expert"] = res["speedup_expert"]
    nc = int(cfg["peer_chain"]) if cfg.get("peer_with_chain", True) else 0
    if nc:
        from zmpguard.codegen.build import build as _build
        from zmpguard.runtime.loading.library import load_build
        from zmpguard.runtime.running.simulate import initial_state

        from zmpguard.bench.robots import chain_description

        ctx.say(f"C++/Pinocchio peer: {nc}-link chain (cached build)")
        b = load_build(_build(chain_description(nc), build_root=ctx.build_root, options=ctx.build_options()).path)
        pc = chain_params(b)
        steps = int(cfg["peer_chain_steps"])
        xc = initial_state(b, 0.02 * (-1.0) ** np.arange(nc))
        dc = np.zeros((4 * nc, steps), order="F")
        Xc, Lc = b.simulate(xc, dc, pc, steps)
        mc = min(m, steps)
        with pinned_cpu():
            rc = compare_with_peer(ctx, exe, b, xc, dc, pc, [("t = 0", xc, 0, Xc[:, :mc + 1], Lc[:, :mc])],
                                   (Xc[:, mc // 2], dc[:, 0]), int(cfg["peer_repeats"]), callgrind, tol)
        for c in rc["checks"]:
            c["impl"] += f" [{nc}-link chain]"
            ctx.check(c)
        R[f"pinocchio_cpp_chain{nc}"] = rc
        if rc["ok"]:
            R[f"speedup_vs_pinocchio_cpp_chain{nc}"] = rc["speedup"]
    ctx.notes.append(
        "speedup_vs_pinocchio_cpp: the same closed-loop step (controller + RK4 plant) in C++ over Pinocchio "
        f"{R['pinocchio_cpp'].get('pinocchio', '')} (header-only, {' '.join(rec['toolchain']['flags'])}): aba for q'' "
        "and the plant, one computeRNEADerivatives on a PX-PZ-RY base at rest for the ground wrench, r, a, b and "
        "v(u); the expert peer: aba's data for the wrench, crba for M and dw/dq'', one O(n) time-derivative sweep "
        "for b and v(u), no heap allocation, the plant's first RK4 stage from the controller's q''. The loops run "
        "in one C++ process over the same steps, interleaved per repeat; each figure is the median of the "
        "per-repeat ratios. Primitives are timed at one state after the push.")
