"""Section ``scenario``: the push scenario in compiled calls, through
``runtime.simulate`` and driven from Python one step at a time."""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import Scenario, compare, pinned_cpu, repeat, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["scenario", "whole", "python_loop", "python_loop_prebound", "python_loop_ratio"]


def whole(build: Any, S: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The scenario in compiled calls: one C call per push-free stretch, the
    compiled impulse between (what ``runtime.simulate`` does, minus chunking and
    post-processing). Returns ``(xp (3n, N+1), log (nlog, N))``."""
    from zmpguard.runtime.errors import SimulationError
    from zmpguard.runtime.running.simulate import compiled_stretches

    n, N = S.n, S.N
    xp_all = np.empty((3 * n, N + 1), order="F")
    log_all = np.empty((build.n_log, N), order="F")
    for k, x, xs, lg, ok in compiled_stretches(build, S.x0, S.des, S.p, S.pushes, 0, N):
        if not ok:
            raise SimulationError(f"the benchmark scenario became non-finite after step {k}")
        xp_all[:, k] = x
        xp_all[:, k + 1:k + xs.shape[1]] = xs[:, 1:]
        log_all[:, k:k + lg.shape[1]] = lg
    return xp_all, log_all


def python_loop(build: Any, S: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Python drives the loop one step at a time through the runtime's
    :class:`~zmpguard.runtime.steploop.StepLoop` (a ring of zero-copy bound
    calls: one trigger per step, no per-step copies), applying the bound
    ``impulse`` to the live state at the push steps. Setup is included.
    Returns ``(xp (N+1, 3n), log (N, nlog))``."""
    from zmpguard.runtime.running.steploop import StepLoop

    n, N = S.n, S.N
    loop = StepLoop(build, S.x0, S.des, S.p, check=False)  # the fast path: one trigger per step
    qb, qdb, qdp = np.zeros(n), np.zeros(n), np.zeros(n)
    Fb = np.zeros_like(next(iter(S.pushes.values()))) if S.pushes else np.zeros((2, 1), order="F")
    imp = build.function("impulse").bind(qb, qdb, Fb, outputs=[qdp]) if S.pushes else None
    k = 0
    for kp in sorted(S.pushes) + [N]:
        loop.run(kp - k)  # one bound-call trigger per step, from Python
        k = kp
        if k < N:
            x = loop.state
            qb[:] = x[:n]
            qdb[:] = x[n:2 * n]
            Fb[:] = S.pushes[k]
            imp.trigger()  # type: ignore[union-attr]
            x[n:2 * n] = qdp
    xp, log = loop.result()
    return xp.T, log.T


def python_loop_prebound(build: Any, S: Scenario,
                         steps: int | None = None) -> tuple[Callable[[], None], np.ndarray, np.ndarray]:
    """Zero-copy throughout: one CasADi buffer per step bound to column k of the
    desired trajectory and to rows k / k+1 of the state record and row k of the
    log, for the first ``steps`` steps (all ``S.N`` when None; the pushes among them
    applied). Returns ``(run, X (steps+1, 3n), L (steps, nlog))``; building the buffers
    is the setup. Each buffer holds the function's own work vector (``sz_w`` doubles:
    620 kB for humanoid8), so the whole 6,000-step scenario would hold 3.7 GB."""
    n = S.n
    N = S.N if steps is None else max(1, min(int(steps), S.N))
    cf = build.function("closed_loop").casadi
    X = np.empty((N + 1, 3 * n))
    L = np.empty((N, build.n_log))
    D = S.des_rows
    pv = memoryview(np.ascontiguousarray(S.p))
    trigs = []
    keep = []
    for k in range(N):
        buf, trig = cf.buffer()
        buf.set_arg(0, memoryview(X[k]))
        buf.set_arg(1, memoryview(D[k]))
        buf.set_arg(2, pv)
        buf.set_res(0, memoryview(X[k + 1]))
        buf.set_res(1, memoryview(L[k]))
        keep.append(buf)
        trigs.append(trig)
    imp = build.function("impulse")
    qdp = np.zeros(n)
    for k, F in S.pushes.items():
        if k >= N:
            continue
        bc = imp.bind(X[k, :n], X[k, n:2 * n], np.asfortranarray(F), outputs=[qdp])
        keep.append(bc)

        def pushed(ip: Callable[[], None] = bc.trigger, trig: Callable[[], None] = trigs[k],
                   row: np.ndarray = X[k, n:2 * n]) -> None:
            ip()
            row[:] = qdp
            trig()

        trigs[k] = pushed
    x0 = S.x0

    def run() -> None:
        X[0] = x0
        for trig in trigs:
            trig()

    run.keep = keep  # type: ignore[attr-defined]
    return run, X, L


def python_loop_ratio(build: Any, S: Scenario, pairs: int) -> tuple[list[float], list[float], list[float]]:
    """A/B pairs, interleaved: (whole times, loop times, ratio of each pair). The
    median of the pair ratios holds when the machine's speed drifts between series."""
    python_loop(build, S)
    tws, tls, ratios = [], [], []
    for _ in range(pairs):
        tw = repeat(lambda: whole(build, S), 1, warmup=0)[0]
        tl = repeat(lambda: python_loop(build, S), 1, warmup=0)[0]
        tws.append(tw)
        tls.append(tl)
        ratios.append(tl / tw)
    return tws, tls, ratios


@section("scenario", defaults={"prebound_steps": 1000}, quick={"prebound_steps": 300}, targets={"Python loop / whole trajectory": ("python_loop_ratio", "<=", 1.3, "x")})
def scenario(ctx: Context) -> None:
    """The push scenario: compiled, runtime.simulate(), Python-driven loops."""
    build, S = ctx.build(), ctx.scenario()
    R, reps = ctx.R, ctx.reps
    xp_ref, log_ref = ctx.reference()
    with pinned_cpu() as cpu:
        R["machine"]["pinned_cpu"] = cpu
        ctx.say("push scenario: compiled")
        R["whole_sim"] = stats(repeat(lambda: whole(build, S), reps))
        R["whole_sim_s"] = R["whole_sim"]["median"]
        R["whole_sim_rtf"] = S.duration / R["whole_sim_s"]
        from zmpguard.runtime.running.simulate import simulate as _simulate

        R["simulate_api"] = stats(repeat(lambda: _simulate(build, S.sc), max(1, reps // 2)))

        ctx.say("push scenario: Python-driven loop")
        _tw, loop_t, pair_ratios = python_loop_ratio(build, S, max(reps, 5))
        X, L = python_loop(build, S)
        R["python_loop"] = stats(loop_t)
        R["python_loop_check"] = compare("python_loop", X, L, xp_ref, log_ref, 1e-12)
        R["python_loop_ratio_pairs"] = stats(pair_ratios)
        R["python_loop_ratio"] = R["python_loop_ratio_pairs"]["median"]
        t0 = time.perf_counter()
        m_pb = min(int(ctx.cfg["prebound_steps"]), S.N)
        run_pb, Xp, Lp = python_loop_prebound(build, S, m_pb)
        setup = time.perf_counter() - t0
        # per step, scaled to the whole scenario (the buffers of all N steps would not fit: see the function)
        R["python_loop_prebound"] = stats([t * S.N / m_pb for t in repeat(run_pb, reps)])
        R["python_loop_prebound"]["setup_s"] = setup
        R["python_loop_prebound"]["steps_run"] = m_pb
        R["python_loop_prebound_check"] = compare("python_loop_prebound", Xp, Lp, xp_ref[:, :m_pb + 1],
                                                  log_ref[:, :m_pb], 1e-12)
        R["python_loop_prebound_ratio"] = R["python_loop_prebound"]["median"] / R["whole_sim_s"]
        del run_pb
    ctx.check(R["python_loop_check"])
    ctx.check(R["python_loop_prebound_check"])
    n_calls = len([s for s in S.pushes if 0 < s < S.N]) + 1
    ctx.notes.append(
        f"whole_sim_s: the {S.duration:g} s scenario in compiled calls, one Build.simulate per push-free stretch "
        f"({n_calls} C calls, the {len(S.pushes)} impulses by the compiled impulse function between them; the C "
        "driver has no impulse events); simulate_api adds runtime.simulate's chunking, points and summary.")
    ctx.notes.append(
        "python_loop: runtime.steploop.StepLoop, one bound-call trigger per step from Python (a ring of "
        "zero-copy bound calls, copied out once per ring; setup included), the bound impulse applied "
        "to the live state at the pushes. python_loop_prebound: one CasADi buffer per step bound straight into the "
        "trajectory arrays (no copies; its one-off setup_s excluded from the ratio), over the first "
        f"{min(int(ctx.cfg['prebound_steps']), S.N)} steps scaled to the scenario (each buffer holds its own work vector).")
