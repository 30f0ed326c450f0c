"""Section ``spatial_peer`` (on demand): the 3-D controller and closed-loop step
against the same steps in C++ over Pinocchio (:mod:`zmpguard.bench.peer3d`).

Two peers share the executable: the project's first one (one ``computeRNEADerivatives``
on six base joints, the full QP) and the one written as Pinocchio's experts would
(``aba``'s data for the wrench, ``crba`` for M and dw/dq'', one O(n) time-derivative sweep,
limit rows only while a limit is enabled, the QP over occupied slots and bounded sides, no
heap allocation, the plant's first RK4 stage from the controller's q''). Each is first
checked, on the bundled frontal and lateral pushes of the 3-D humanoid under invariance
control: one controller step (v, u and every log entry) and one plant step at states sampled
along each run, including the corrective ones while the QP runs, and a closed-loop window
from the push (state against the build's own loop). Only peers that agree are timed. All
run in one C++ process, interleaved repeat by repeat: the closed loop over the steps after
the frontal push (the QP runs in most of them), and the controller and the plant step at a
state at rest and at a corrective state. Ratios are peer / generated per repeat (median and
spread): above 1 the generated code is faster. ``spatial_speedup_vs_pinocchio_cpp`` is the
ratio to the expert peer.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from zmpguard.bench.common import pinned_cpu, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["spatial_peer", "check_peer3d"]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / (1 + |b|) (0 for empty)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b)))) if a.size else 0.0


def check_peer3d(peer: Any, build: Any, states: np.ndarray, des: np.ndarray, p: np.ndarray) -> dict[str, Any]:
    """One controller step and one plant step of the peer against the build's
    ``controller`` and ``plant_step`` at each state (rows of ``states``, 3n):
    the worst relative error ``|peer - ours| / (1 + |ours|)`` of v, u, the next
    state and each log entry, whether the QP's discrete outcome (active edges,
    kinds, relaxation phase, QP steps) is equal at every state, and how many of
    the states ran the QP."""
    from zmpguard.runtime.params import split

    probes = [(x, des) for x in states]
    S = peer.steps(probes, p)
    ctrl, plant = build.function("controller"), build.function("plant_step")
    dt = float(split(np.asarray(p), build.param_layout)["dt"][0])
    err: dict[str, float] = {}
    discrete = True
    qp_states = 0
    for i, x in enumerate(states):
        v, u, lg = (np.asarray(a, float).ravel() for a in ctrl(x, des, p))
        xn = np.asarray(plant(x, S["v"][i], dt), float).ravel()
        for name, a, b in (("v", S["v"][i], v), ("u", S["u"][i], u), ("xp_next", S["xp_next"][i], xn)):
            err[name] = max(err.get(name, 0.0), _rel(a, b))
        L1, L2 = split(S["log"][i], build.log_layout), split(lg, build.log_layout)
        for name in [nm for nm in L2 if L1[nm].size == L2[nm].size]:  # the peer's entries (up to qp_steps)
            err[f"log.{name}"] = max(err.get(f"log.{name}", 0.0), _rel(L1[name], L2[name]))
        for name in ("edges", "act", "infeasible", "qp_steps", "singular"):
            discrete = discrete and bool(np.array_equal(L1[name], L2[name]))
        qp_states += int(L2["qp_steps"][0] > 0)
    return {"states": int(len(states)), "qp_states": qp_states, "max_rel_err": err,
            "worst": max(err.values()) if err else 0.0, "discrete_equal": discrete}


@section("spatial_peer", default=False, robot="spatial",
         defaults={"spatial_peer_robot": None, "spatial_peer_repeats": 21, "spatial_peer_steps": 300,
                   "spatial_peer_stride": 5, "spatial_peer_tol": 1e-9, "spatial_peer_callgrind": True},
         quick={"spatial_peer_repeats": 3, "spatial_peer_steps": 100, "spatial_peer_stride": 20},
         targets={"3-D closed loop: generated vs the expert Pinocchio C++ peer":
                  ("spatial_speedup_vs_pinocchio_cpp", ">=", 3.0, "x")})
def spatial_peer(ctx: Context) -> None:
    """The 3-D controller and closed-loop step in C++ over Pinocchio: checked, then timed against the build."""
    from zmpguard.bench.peer import VARIANTS, toolchain
    from zmpguard.bench.peer3d import PinocchioCppPeer3d, compile_peer3d
    from zmpguard.bench.spatial import frontal_and_lateral
    from zmpguard.runtime.errors import PeerUnavailableError
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.running.simulate_spatial import spatial_inputs
    from zmpguard.runtime.setup.scenario_spatial import load_spatial_scenario
    from zmpguard.runtime.studies.spatial_demo import run_spatial_scenario

    R, cfg = ctx.R, ctx.cfg
    R["spatial_speedup_vs_pinocchio_cpp"] = None
    try:
        tc = toolchain(native=ctx.native)
        ctx.say("3-D C++/Pinocchio peer: compiling (about a minute, once per toolchain; cached)")
        exe, rec = compile_peer3d(ctx.build_root, tc)
    except PeerUnavailableError as exc:
        R["spatial_pinocchio_cpp"] = {"skipped": str(exc)}
        ctx.notes.append(str(exc))
        return
    out: dict[str, Any] = {"key": rec["key"], "compile_s": rec["compile_s"], "cached": rec["cached"],
                           "toolchain": tc.to_dict(), "checks": {}}
    R["spatial_pinocchio_cpp"] = out
    robot = out["robot"] = ctx.spatial_robot("spatial_peer_robot")
    ctx.say(f"loading (or building) the {robot} build")
    b = ctx.load(robot)
    n = b.n
    tol = float(cfg["spatial_peer_tol"])
    stride = int(cfg["spatial_peer_stride"])
    M = int(cfg["spatial_peer_steps"])
    timing: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="zmpg-peer3d-") as td:
        peers = {v: PinocchioCppPeer3d(exe, b.description, b.param_layout, Path(td), v) for v in VARIANTS}
        peer = peers["project"]
        ok = True
        # the runs the peer is checked on: the robot's bundled frontal and lateral pushes, law nearest
        scenarios = frontal_and_lateral(b.robot)
        for name in scenarios:
            sc = load_spatial_scenario(name, b)
            # law nearest, the peers' (they have no capture rows); the scenario's limits from the description
            sc = sc.with_law("nearest")
            x0, des, p, _ = spatial_inputs(b, sc.q_ref(b.joint_names), **sc.run_kwargs(b.joint_names, b.description))
            ctx.say(f"3-D peers: checking on {name}")
            r = run_spatial_scenario(b, name, "nearest")
            X = np.hstack([r.q, r.qd, r.tau])
            k_push = int(round(min(ps.t for ps in r.pushes) / (r.t[1] - r.t[0]))) if r.pushes else 0
            ks = np.unique(np.r_[np.arange(0, min(len(X), k_push + 2 * M), stride), k_push])
            D = np.tile(des[:, None], (1, M))
            Xg, Lg = b.simulate(X[k_push], des, p, M)
            for variant, pr in peers.items():
                c = check_peer3d(pr, b, X[ks], des, p)
                # a closed-loop window from the push (the state after the impulse)
                Xp, Lp = pr.run(X[k_push], D, p)
                c["closed_loop_steps"] = M
                c["closed_loop_max_state_err"] = float(np.max(np.abs(Xp - Xg)))
                c["closed_loop_discrete_equal"] = bool(np.array_equal(Lp[-2:], Lg[-2:]))
                c["ok"] = bool(c["worst"] <= tol and c["discrete_equal"] and c["closed_loop_max_state_err"] <= 1e-6)
                out["checks"][name if variant == "project" else f"{name} ({variant})"] = c
                ctx.check({"impl": f"3-D Pinocchio C++ peer, {variant} ({name}: {c['states']} states, "
                                   f"{c['qp_states']} with the QP; {M}-step loop)",
                           "max_state_err": max(c["max_rel_err"]["xp_next"], c["closed_loop_max_state_err"]),
                           "max_zmp_err": c["max_rel_err"]["log.zmp"], "modes_equal": c["discrete_equal"],
                           "ok": c["ok"]})
                ok = ok and c["ok"]
            if name == scenarios[0]:
                timing = {"x_push": X[k_push], "x_rest": X[0], "x_qp": None, "des": des, "p": p}
                qp_rows = [k for k in range(k_push, min(len(r.infeasible), k_push + M))
                           if r.active[k].any()]
                timing["x_qp"] = X[qp_rows[len(qp_rows) // 4]] if qp_rows else X[k_push]
        out["ok"] = ok
        if not ok:
            ctx.notes.append("3-D peer: the check failed; not timed")
            return
        ctx.say("3-D peers: heap allocations per closed-loop step (LD_PRELOAD counter)")
        out["allocations_per_step"] = {v: pr.allocations(timing["x_push"], timing["des"], timing["p"])
                                       for v, pr in peers.items()}
        ctx.say(f"3-D peer: timing ({cfg['spatial_peer_repeats']} repeats, interleaved)")
        D = np.tile(timing["des"][:, None], (1, M))
        with pinned_cpu() as cpu:
            T = peer.time(timing["x_push"], D, timing["p"], int(cfg["spatial_peer_repeats"]),
                          [(timing["x_rest"], timing["des"]), (timing["x_qp"], timing["des"])],
                          library=Path(b.path) / b.manifest["library"])
        out["pinned_cpu"] = cpu
        if cfg.get("spatial_peer_callgrind", True):
            from zmpguard.bench.common import callgrind_per_step

            ctx.say("3-D peer: callgrind instruction counts (the closed loop from the push)")
            cg = {"pinocchio_cpp": peer.callgrind(timing["x_push"], timing["des"], timing["p"]),
                  "pinocchio_cpp_expert": peers["expert"].callgrind(timing["x_push"], timing["des"], timing["p"]),
                  "generated": callgrind_per_step(b, timing["x_push"], timing["des"], timing["p"], Path(td),
                                                  n1=20, n2=120)}
            if cg["pinocchio_cpp"] and cg["generated"]:
                cg["ratio"] = cg["pinocchio_cpp"] / cg["generated"]
            if cg["pinocchio_cpp_expert"] and cg["generated"]:
                cg["ratio_expert"] = cg["pinocchio_cpp_expert"] / cg["generated"]
            out["callgrind_instr_per_step"] = cg
            from zmpguard.bench.tail import callgrind_per_call

            ctx.say("3-D peer: callgrind instructions per controller call (at rest, while the QP runs)")
            for label, key in (("rest", "x_rest"), ("qp", "x_qp")):
                x, d_, p_ = timing[key], timing["des"], timing["p"]
                c = {"generated": callgrind_per_call(b, x, d_, p_, Path(td)),
                     "pinocchio_cpp": peer.callgrind_controller(x, d_, p_),
                     "pinocchio_cpp_expert": peers["expert"].callgrind_controller(x, d_, p_)}
                for k, ratio in (("pinocchio_cpp", "ratio"), ("pinocchio_cpp_expert", "ratio_expert")):
                    if c[k] and c["generated"]:
                        c[ratio] = c[k] / c["generated"]
                out[f"callgrind_instr_per_controller_call_{label}"] = c
    tp, tg = np.array(T["closed_loop_step_us"]), np.array(T["generated_closed_loop_step_us"])
    te = np.array(T["expert_closed_loop_step_us"])
    out.update({"pinocchio": T["pinocchio"], "eigen": T["eigen"], "steps": int(T["steps"]),
                "closed_loop_step_us": stats(tp), "expert_closed_loop_step_us": stats(te),
                "generated_closed_loop_step_us": stats(tg), "closed_loop_ratio": stats(tp / tg),
                "expert_closed_loop_ratio": stats(te / tg)})
    for label, pr in zip(("rest", "qp"), T["probes"]):
        pc, ec, gc = (np.array(pr[k]) for k in ("peer_controller_us", "expert_controller_us", "generated_controller_us"))
        pp, ep, gp = (np.array(pr[k]) for k in ("peer_plant_step_us", "expert_plant_step_us", "generated_plant_step_us"))
        out[f"controller_{label}"] = {"qp_steps": pr["qp_steps"], "pinocchio_us": stats(pc), "expert_us": stats(ec),
                                      "generated_us": stats(gc), "ratio": stats(pc / gc), "expert_ratio": stats(ec / gc)}
        out[f"plant_step_{label}"] = {"pinocchio_us": stats(pp), "expert_us": stats(ep), "generated_us": stats(gp),
                                      "ratio": stats(pp / gp), "expert_ratio": stats(ep / gp)}
    R["spatial_speedup_vs_pinocchio_cpp"] = out["expert_closed_loop_ratio"]["median"]
    R["spatial_speedup_vs_project_peer"] = out["closed_loop_ratio"]["median"]
    R["spatial_controller_speedup_vs_pinocchio_cpp"] = out["controller_qp"]["expert_ratio"]["median"]
    cg = out.get("callgrind_instr_per_step") or {}
    R["spatial_callgrind_ratio_vs_pinocchio_cpp"] = cg.get("ratio_expert")
    R["spatial_callgrind_ratio_vs_project_peer"] = cg.get("ratio")
    ctx.notes.append(
        f"spatial_peer: the 3-D controller (polygon edges, contact, friction pyramid, yaw, joint and motor rows; "
        f"the same QP and relaxation phases) and RK4 plant in C++ over Pinocchio {T['pinocchio']} (header-only, "
        f"{' '.join(rec['toolchain']['flags'])}). The project's peer: aba on the tree welded at the sole, one "
        "computeRNEADerivatives on six base joints at rest for the wrench and its rates. The expert peer: aba's "
        "data for the wrench, crba for M and dw/dq'', one O(n) time-derivative sweep, the QP over occupied slots "
        "and bounded sides, no heap allocation, q'' reused as the plant's first RK4 stage. All run in one C++ "
        "process, interleaved per repeat; ratios are peer / generated, median [p10 .. p90] over the repeats "
        "(wall time, shared machine).")
