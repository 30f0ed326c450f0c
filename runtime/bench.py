"""Benchmarks of zmpguard (issue 6): what ``zmpguard bench`` and ``benchmarks/run_bench.py`` run.

:func:`run_bench` measures, on one machine in one run (so ratios are meaningful):

* the humanoid closed-loop step (controller + RK4 plant) from a C loop
  (``Build.simulate``) and through the zero-copy Python fast path
  (``CompiledFunction.bind``); the controller step alone through the fast path
  (the build has no C timing loop for the controller alone);
* the 6 s push scenario at 1 kHz: compiled (one C call per push-free stretch:
  three calls and two compiled impulses), a Python-driven loop over the compiled
  step, CasADi's SX interpreter, a NumPy implementation
  (:mod:`zmpguard.runtime.bench_numpy`) and Python over Pinocchio
  (:mod:`zmpguard.runtime.bench_pinocchio`); every implementation is first
  checked against the compiled trajectory;
* cold generate + compile and warm load of every bundled robot;
* a 1000-trajectory zero-dynamics phase portrait (batched compiled rollout);
* scaling over planar chains of 1..16 links (instructions, compile, step time).

Times are medians over repeats with min and max. ``zmpguard.codegen`` is
imported lazily, only by the parts that generate code.
"""

from __future__ import annotations

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = ["run_bench", "chain_description", "TARGETS", "format_table", "dump_json", "DEFAULTS", "QUICK"]

#: target name -> (key in the result, comparison, bound, unit)
TARGETS: dict[str, tuple[str, str, float, str]] = {
    "closed-loop step (C loop)": ("closed_loop_step_us", "<=", 1.5, "us"),
    "real-time factor (C loop, 1 kHz)": ("closed_loop_rtf", ">=", 650.0, "x"),
    "Python loop / whole trajectory": ("python_loop_ratio", "<=", 1.3, "x"),
    "speed-up vs NumPy": ("speedup_vs_numpy", ">=", 300.0, "x"),
    "speed-up vs Pinocchio (Python)": ("speedup_vs_pinocchio", ">=", 20.0, "x"),
    "cold generate + compile": ("cold_build_s", "<=", 3.0, "s"),
    "warm load": ("warm_load_s", "<=", 0.050, "s"),
    "1000-trajectory portrait": ("phase_portrait_s", "<=", 0.2, "s"),
    "16-link chain step": ("chain16_step_us", "<=", 10.0, "us"),
}

#: full-run settings
DEFAULTS: dict[str, Any] = {
    "repeats": 7,             # repeats of the fast measurements
    "step_calls": 20000,      # calls per fast-path timing
    "ref_steps": 300,         # steps of the NumPy / Pinocchio timing window (0.3 s)
    "check_steps": 100,       # steps from t = 0 checked against the compiled run
    "interp_steps": 1000,     # steps of the interpreter run (1 s)
    "cold_robots": None,      # None: every bundled robot
    "cold_repeats": 2,
    "chains": (1, 2, 4, 8, 16),
    "chain_steps": 2000,
    "portrait": True,
    "portrait_repeats": 5,
    "callgrind": True,
    "new_process": True,
    "tol": 1e-6,
}
#: ``--quick`` settings (under 30 s on a 2-core machine)
QUICK: dict[str, Any] = {
    "repeats": 3, "step_calls": 5000, "ref_steps": 60, "check_steps": 50, "interp_steps": 200,
    "cold_robots": "robot", "cold_repeats": 1, "chains": (1, 2, 4, 8), "chain_steps": 1000,
    "portrait": True, "portrait_repeats": 3, "callgrind": False, "new_process": True, "tol": 1e-6,
}


# ------------------------------------------------------------------ helpers
def _stats(samples: Sequence[float], scale: float = 1.0) -> dict[str, Any]:
    a = np.asarray(samples, dtype=float) * scale
    return {"median": float(np.median(a)), "min": float(np.min(a)), "max": float(np.max(a)), "n": int(a.size)}


def _repeat(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def chain_description(n_links: int, height: float = 1.0, mass: float = 10.0) -> dict[str, Any]:
    """A planar serial chain of ``n_links`` uniform links (total ``height`` m and
    ``mass`` kg) standing on a 0.2 m foot, every joint about +y."""
    L = height / n_links
    m = mass / n_links
    links: list[dict[str, Any]] = [{
        "name": "foot", "mass": 0.5, "com": [0.0, 0.02], "inertia": 0.002,
        "points": {"heel": [-0.1, 0.0], "toe": [0.1, 0.0]},
    }]
    parent = "foot"
    for i in range(1, n_links + 1):
        links.append({
            "name": f"link{i}", "parent": parent,
            "joint": {"name": f"j{i}", "origin": [0.0, 0.05 if i == 1 else L], "pitch": 0.0, "axis": "y",
                      "limits": [-3.0, 3.0], "K": 100.0},
            "mass": m, "com": [0.0, L / 2], "inertia": m * L * L / 12.0,
            "points": {f"tip{i}": [0.0, L]},
        })
        parent = f"link{i}"
    return {"name": f"chain{n_links}", "description": f"{n_links}-link planar chain (benchmark)",
            "gravity": 9.81, "support": [-0.1, 0.1], "links": links}


def _compare(name: str, X: np.ndarray, L: np.ndarray, Xc: np.ndarray, Lc: np.ndarray, tol: float) -> dict[str, Any]:
    """Max deviations of a trajectory (states (n_steps+1, nx), logs (n_steps, nlog))
    from the compiled one (columns)."""
    dx = float(np.max(np.abs(X - Xc.T)))
    dr = float(np.max(np.abs(L[:, 0] - Lc[0])))
    modes = bool(np.array_equal(L[:, 2], Lc[2]))
    ok = dx <= tol and dr <= tol and modes
    return {"impl": name, "max_state_err": dx, "max_zmp_err": dr, "modes_equal": modes,
            "corrective_steps": int(np.sum(Lc[2] != 0)), "ok": bool(ok)}


class _Scenario:
    """The push scenario unpacked for the benchmark loops."""

    def __init__(self, build: Any, name: str = "one_leg_push") -> None:
        from zmpguard.runtime.scenario import load_scenario
        from zmpguard.runtime.simulate import initial_state

        self.sc = load_scenario(name, build.joint_names, build.point_names, tuple(build.support))
        self.n = build.n
        self.N = self.sc.n_steps
        self.dt = self.sc.dt
        self.p = self.sc.params(build)
        self.des = np.asfortranarray(self.sc.trajectory.sample(np.arange(self.N) * self.dt))
        self.des_rows = np.ascontiguousarray(self.des.T)
        self.x0 = initial_state(build, self.sc.start)
        names = [p for p in build.point_names if not p.startswith("joint:")]
        self.pushes: dict[int, np.ndarray] = {}
        for push in self.sc.pushes:
            k = int(round(push.t / self.dt))
            F = self.pushes.setdefault(k, np.zeros((2, len(names)), order="F"))
            F[:, names.index(push.point)] += push.impulse


# --------------------------------------------------------------- sections
def _whole(build: Any, S: _Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The scenario in compiled calls: one C call per push-free stretch, the
    compiled impulse between (what ``runtime.simulate`` does, minus chunking
    and post-processing)."""
    n, N = S.n, S.N
    xp_all = np.empty((3 * n, N + 1), order="F")
    log_all = np.empty((build.n_log, N), order="F")
    imp = build.function("impulse")
    xp = S.x0.copy()
    xp_all[:, 0] = xp
    k = 0
    stops = sorted(s for s in S.pushes if 0 < s < N) + [N]
    while k < N:
        if k in S.pushes:
            xp = xp.copy()
            xp[n:2 * n] = np.ravel(imp(xp[:n], xp[n:2 * n], S.pushes[k]))
            xp_all[:, k] = xp
        nxt = min(s for s in stops if s > k)
        xs, lg = build.simulate(xp, S.des[:, k:nxt], S.p, nxt - k)
        xp_all[:, k + 1:nxt + 1] = xs[:, 1:]
        log_all[:, k:nxt] = lg
        xp = xs[:, -1]
        k = nxt
    return xp_all, log_all


def _python_loop(build: Any, S: _Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Python drives the loop one step at a time through the runtime's
    :class:`~zmpguard.runtime.steploop.StepLoop` (a ring of zero-copy bound
    calls: one trigger per step, no per-step copies), applying the bound
    ``impulse`` to the live state at the push steps. Setup is included."""
    from zmpguard.runtime.steploop import StepLoop

    n, N = S.n, S.N
    loop = StepLoop(build, S.x0, S.des, S.p)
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


def _python_loop_prebound(build: Any, S: _Scenario) -> tuple[Callable[[], None], np.ndarray, np.ndarray]:
    """Zero-copy throughout: one CasADi buffer per step bound to column k of the
    desired trajectory and to rows k / k+1 of the state record and row k of the
    log. Returns ``(run, X, L)``; building the buffers is the setup."""
    n, N = S.n, S.N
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


def _reference_run(step: Callable, impulse: Callable, S: _Scenario, x_start: np.ndarray, k0: int, m: int,
                   chunk: int) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Run a Python reference ``m`` steps from step ``k0``; per-step times of chunks."""
    n = S.n
    X = np.empty((m + 1, 3 * n))
    L = None
    x = x_start.copy()
    times = []
    t0 = time.perf_counter()
    logs = []
    for j in range(m):
        k = k0 + j
        if k in S.pushes:
            x = x.copy()
            x[n:2 * n] = impulse(x[:n], x[n:2 * n], S.pushes[k])
        X[j] = x
        x, lg = step(x, S.des[:, k], S.p)
        logs.append(lg)
        if (j + 1) % chunk == 0 or j == m - 1:
            t1 = time.perf_counter()
            times.append((t1 - t0) / (chunk if (j + 1) % chunk == 0 else (j + 1) % chunk))
            t0 = t1
    X[m] = x
    L = np.array(logs)
    return X, L, times


def _callgrind_per_step(build: Any, xp0: np.ndarray, des: np.ndarray, p: np.ndarray, workdir: Path,
                        n1: int = 50, n2: int = 550) -> float | None:
    """Instructions per closed-loop step under callgrind (valgrind), or None."""
    vg = shutil.which("valgrind")
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if vg is None or cc is None or build.backend != "compiled":
        return None
    lib = Path(build.path) / build.manifest["library"]
    libname = lib.name[3:-3]
    src = workdir / "cg_harness.c"
    src.write_text(r"""
#include <stdio.h>
#include <stdlib.h>
void zmpg_dims(long*);
int zmpg_simulate(long, const double*, const double*, long, const double*, double*, double*, long*);
int main(int argc, char** argv) {
  long d[6]; zmpg_dims(d); long n = atol(argv[2]); long m = d[1] + d[2] + d[3];
  double* in = malloc(m * sizeof(double)); FILE* f = fopen(argv[1], "rb");
  if (!f || fread(in, sizeof(double), m, f) != (size_t)m) return 3; fclose(f);
  double* xp = malloc(d[1] * (n + 1) * sizeof(double)); double* lg = malloc(d[4] * n * sizeof(double));
  long done = 0; int st = zmpg_simulate(n, in, in + d[1], 0, in + d[1] + d[2], xp, lg, &done);
  printf("%d %ld\n", st, done); return st;
}
""")
    exe = workdir / "cg_harness"
    try:
        subprocess.run([cc, "-O2", str(src), "-o", str(exe), f"-L{lib.parent}", f"-l{libname}",
                        f"-Wl,-rpath,{lib.parent}", "-lm"], check=True, capture_output=True, timeout=120)
        inp = workdir / "cg_input.bin"
        np.concatenate([xp0, des, p]).astype(np.float64).tofile(inp)
        counts = []
        for ns in (n1, n2):
            out = workdir / f"cg.{ns}.out"
            subprocess.run([vg, "--tool=callgrind", f"--callgrind-out-file={out}", "--toggle-collect=zmpg_simulate",
                            str(exe), str(inp), str(ns)], check=True, capture_output=True, timeout=600)
            m = re.search(r"^(?:totals|summary):\s+(\d+)", out.read_text(), re.M)
            if not m:
                return None
            counts.append(int(m.group(1)))
        return (counts[1] - counts[0]) / (n2 - n1)
    except (subprocess.SubprocessError, OSError):
        return None


def _chain_params(build: Any, omega: float = 7.0) -> np.ndarray:
    from zmpguard.runtime.params import ControllerParams

    return ControllerParams.with_omega(build.n, omega, y_l=build.support[0], y_u=build.support[1],
                                       law="weighted", dt=1e-3).pack(build.param_layout)


# -------------------------------------------------------------------- main
def _pin_to_one_cpu() -> tuple[set[int], int] | None:
    """Pin this process to the CPU it runs on; returns (previous set, cpu) or None."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    try:
        before = os.sched_getaffinity(0)
        cpu = max(before)  # the last CPU is the one least used by the system
        os.sched_setaffinity(0, {cpu})
        return before, cpu
    except OSError:
        return None


def run_bench(
    robot: str = "humanoid8",
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    build_root: "str | os.PathLike[str] | None" = None,
    config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the benchmark suite; returns one JSON-ready dict (see the module docstring).

    Args:
        robot: the robot of the step and scenario benchmarks (the scenario is
            ``one_leg_push`` for humanoid8, else the robot's bundled scenario).
        quick: the short configuration :data:`QUICK` (under 30 s).
        progress: receives one short message per stage.
        build_root: root of the warm builds (default: the default build root).
        config: overrides of :data:`DEFAULTS` / :data:`QUICK` entries.
    """
    from zmpguard.runtime.library import load_build

    cfg = dict(QUICK if quick else DEFAULTS)
    cfg.update(config or {})
    say = progress or (lambda msg: None)
    t_start = time.perf_counter()
    R: dict[str, Any] = {"robot": robot, "quick": bool(quick), "config": {k: (list(v) if isinstance(v, tuple) else v)
                                                                         for k, v in cfg.items()}}
    R["machine"] = {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "numpy": np.__version__}
    notes: list[str] = []
    reps = int(cfg["repeats"])

    # ---------------------------------------------------- warm load / build
    say(f"loading the {robot} build")
    t0 = time.perf_counter()
    build = load_build(robot, build_root)
    R["first_load_s"] = time.perf_counter() - t0
    R["build_path"] = str(build.path)
    import casadi as ca

    R["machine"]["casadi"] = ca.__version__
    R["machine"]["compiler"] = (build.manifest.get("compiler") or {}).get("version")
    R["machine"]["flags"] = build.manifest.get("flags")

    # ------------------------------------------------------ per-step timings
    # Single-threaded sections run pinned to one CPU: migrations between cores
    # on a shared host make per-step times bimodal (seen here: 1.3 vs 2.2 us).
    affinity = _pin_to_one_cpu()
    R["machine"]["pinned_cpu"] = affinity[1] if affinity else None
    S = _Scenario(build, "one_leg_push" if robot == "humanoid8" else _default_scenario(robot))
    N, n = S.N, S.n
    say("closed-loop step: C loop")
    nosim = _repeat(lambda: build.simulate(S.x0, S.des, S.p, N), reps)
    R["closed_loop_step_c"] = _stats(nosim, 1e6 / N)
    R["closed_loop_step_us"] = R["closed_loop_step_c"]["median"]
    R["closed_loop_rtf"] = S.dt * 1e6 / R["closed_loop_step_us"]

    say("closed-loop and controller steps: Python fast path")
    calls = int(cfg["step_calls"])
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

    R["closed_loop_step_python"] = _stats(_repeat(loop(cl.trigger), reps), 1e6 / calls)
    R["controller_step_python"] = _stats(_repeat(loop(ctrl.trigger), reps), 1e6 / calls)
    R["controller_step_us"] = R["controller_step_python"]["median"]
    t_empty = _repeat(loop(lambda: None), reps)
    R["python_call_overhead_us"] = _stats(t_empty, 1e6 / calls)["median"]
    notes.append("controller_step_us is the controller alone through the zero-copy Python fast path "
                 "(Build.function('controller').bind(...).trigger in a Python loop; the build has no C timing loop "
                 "for the controller alone); closed_loop_step_us is from the C loop (Build.simulate, 6000 steps).")

    # -------------------------------------------------------- whole scenario
    say("push scenario: compiled")
    whole = _repeat(lambda: _whole(build, S), reps)
    xp_ref, log_ref = _whole(build, S)
    R["whole_sim"] = _stats(whole)
    R["whole_sim_s"] = R["whole_sim"]["median"]
    R["whole_sim_rtf"] = S.sc.duration / R["whole_sim_s"]
    from zmpguard.runtime.simulate import simulate as _simulate

    full = _repeat(lambda: _simulate(build, S.sc), max(1, reps // 2))
    R["simulate_api"] = _stats(full)
    notes.append("whole_sim_s: the 6 s scenario in compiled calls, one Build.simulate per push-free stretch "
                 "(3 C calls, the 2 impulses by the compiled impulse function between them; the C driver has no "
                 "impulse events); simulate_api adds runtime.simulate's 500-step chunking, points and summary.")

    say("push scenario: Python-driven loop")
    # A/B pairs, interleaved: the ratio of each pair, then the median, holds when
    # the machine's speed drifts between the two series.
    loop_t, pair_ratios = [], []
    _python_loop(build, S)
    for _ in range(max(reps, 5)):
        tw = _repeat(lambda: _whole(build, S), 1, warmup=0)[0]
        tl = _repeat(lambda: _python_loop(build, S), 1, warmup=0)[0]
        loop_t.append(tl)
        pair_ratios.append(tl / tw)
    X, L = _python_loop(build, S)
    R["python_loop"] = _stats(loop_t)
    R["python_loop_check"] = _compare("python_loop", X, L, xp_ref, log_ref, 1e-12)
    R["python_loop_ratio_pairs"] = _stats(pair_ratios)
    R["python_loop_ratio"] = R["python_loop_ratio_pairs"]["median"]
    t0 = time.perf_counter()
    run_pb, Xp, Lp = _python_loop_prebound(build, S)
    setup = time.perf_counter() - t0
    pb = _repeat(run_pb, reps)
    R["python_loop_prebound"] = _stats(pb)
    R["python_loop_prebound"]["setup_s"] = setup
    R["python_loop_prebound_check"] = _compare("python_loop_prebound", Xp, Lp, xp_ref, log_ref, 1e-12)
    R["python_loop_prebound_ratio"] = R["python_loop_prebound"]["median"] / R["whole_sim_s"]
    del run_pb
    notes.append("python_loop: runtime.steploop.StepLoop, one bound-call trigger per step from Python (a ring of "
                 "16 zero-copy bound calls, copied out once per ring; setup included), the bound impulse applied "
                 "to the live state at the pushes. (A single bound call with three small NumPy copies per step "
                 "measured 1.37-1.57x.) python_loop_prebound: one CasADi buffer per step bound straight into the "
                 "trajectory arrays (no copies; its one-off setup_s excluded from the ratio).")

    checks: list[dict[str, Any]] = [R["python_loop_check"], R["python_loop_prebound_check"]]
    tol = float(cfg["tol"])
    push_k = min(S.pushes) if S.pushes else N // 3
    m_ref = int(cfg["ref_steps"])
    k0 = max(0, push_k - m_ref // 3)
    n_check = int(cfg["check_steps"])
    chunk = max(10, m_ref // 6)

    def reference(name: str, obj: Any) -> dict[str, Any]:
        Xa, La, _ = _reference_run(obj.step, obj.impulse, S, S.x0, 0, n_check, n_check)
        c0 = _compare(f"{name} (t = 0, {n_check} steps)", Xa, La, xp_ref[:, :n_check + 1], log_ref[:, :n_check], tol)
        Xb, Lb, times = _reference_run(obj.step, obj.impulse, S, xp_ref[:, k0], k0, m_ref, chunk)
        c1 = _compare(f"{name} ({m_ref} steps from t = {k0 * S.dt:g} s, across the push)", Xb, Lb,
                      xp_ref[:, k0:k0 + m_ref + 1], log_ref[:, k0:k0 + m_ref], tol)
        checks.extend([c0, c1])
        st = _stats(times, 1e6)
        out = {"step_us": st, "scenario_s": st["median"] * 1e-6 * N, "steps_run": m_ref + n_check,
               "ok": bool(c0["ok"] and c1["ok"])}
        out["rtf"] = S.sc.duration / out["scenario_s"]
        out["speedup"] = out["scenario_s"] / R["whole_sim_s"]
        return out

    say(f"push scenario: NumPy reference ({m_ref} steps, scaled)")
    from zmpguard.runtime.bench_numpy import NumpyClosedLoop

    R["numpy"] = reference("numpy", NumpyClosedLoop(build.description, build.param_layout))
    R["numpy"]["derivatives"] = "complex step (exact to rounding)"
    R["speedup_vs_numpy"] = R["numpy"]["speedup"] if R["numpy"]["ok"] else None

    say(f"push scenario: Pinocchio in Python ({m_ref} steps, scaled)")
    from zmpguard.runtime.bench_pinocchio import PinocchioClosedLoop, available

    why = available()
    if why is None:
        from zmpguard.codegen.description import load_description

        urdf = load_description(build.description).to_urdf()
        R["pinocchio"] = reference("pinocchio", PinocchioClosedLoop(urdf, build.description, build.param_layout))
        import pinocchio

        R["pinocchio"]["version"] = pinocchio.__version__
        R["speedup_vs_pinocchio"] = R["pinocchio"]["speedup"] if R["pinocchio"]["ok"] else None
    else:
        R["pinocchio"] = {"skipped": f"pinocchio not importable ({why})"}
        R["speedup_vs_pinocchio"] = None
        notes.append(f"Pinocchio variant skipped: {why}")

    say("push scenario: CasADi interpreter")
    from zmpguard.codegen.control import closed_loop_function
    from zmpguard.codegen.model import build_model

    fi = closed_loop_function(build_model(build.description))
    interp = _Interp(fi, n, build.n_log)
    m_int = int(cfg["interp_steps"])
    Xa, La, _ = _reference_run(interp.step, _compiled_impulse(build), S, S.x0, 0, n_check, n_check)
    checks.append(_compare(f"casadi interpreter (t = 0, {n_check} steps)", Xa, La, xp_ref[:, :n_check + 1],
                           log_ref[:, :n_check], tol))
    ok_i = checks[-1]["ok"]
    Xb, Lb, times = _reference_run(interp.step, _compiled_impulse(build), S, xp_ref[:, k0], k0, m_int,
                                   max(10, m_int // 8))
    checks.append(_compare(f"casadi interpreter ({m_int} steps from t = {k0 * S.dt:g} s)", Xb, Lb,
                           xp_ref[:, k0:k0 + m_int + 1], log_ref[:, k0:k0 + m_int], tol))
    st = _stats(times, 1e6)
    R["interpreter"] = {"step_us": st, "scenario_s": st["median"] * 1e-6 * N, "steps_run": m_int + n_check,
                        "ok": bool(ok_i and checks[-1]["ok"]), "instructions": int(fi.n_instructions())}
    R["interpreter"]["rtf"] = S.sc.duration / R["interpreter"]["scenario_s"]
    R["interpreter"]["speedup"] = R["interpreter"]["scenario_s"] / R["whole_sim_s"]
    R["speedup_vs_interpreter"] = R["interpreter"]["speedup"]
    notes.append(f"NumPy, Pinocchio and interpreter runs are short ({m_ref}, {m_ref}, {m_int} steps starting "
                 f"{k0 * S.dt:g} s, across the first push) plus {n_check} checked steps from t = 0; their per-step "
                 "medians (over chunks of the run) are scaled to the 6000-step scenario. The interpreter is "
                 "closed_loop_function(build_model(...)) (no CSE, no code generation) called per step through a "
                 "CasADi buffer, impulses by the compiled impulse function.")
    R["checks"] = checks
    R["all_checks_ok"] = bool(all(c["ok"] for c in checks))
    if affinity:
        os.sched_setaffinity(0, affinity[0])  # builds and the threaded portrait use every core

    # -------------------------------------------------------- profile info
    m = build.manifest
    srcs = sorted((Path(build.path) / "src").glob("*.c"))
    R["profile"] = {
        "instructions": {k: m.get("instructions", {}).get(k) for k in
                         ("closed_loop", "controller", "plant_step", "plant_rhs", "forward_dynamics",
                          "zmp_gradients", "v_of_u")},
        "library_bytes": (Path(build.path) / m["library"]).stat().st_size if m.get("library") else None,
        "c_source_bytes": {p.name: p.stat().st_size for p in srcs},
        "flags": m.get("flags"),
    }
    if cfg["callgrind"]:
        say("callgrind instruction count of the closed-loop step")
        with tempfile.TemporaryDirectory(prefix="zmpg-cg-") as td:
            R["profile"]["callgrind_instr_per_step"] = _callgrind_per_step(build, S.x0, S.des[:, 0], S.p, Path(td))

    # ----------------------------------------------------------- cold builds
    from zmpguard.codegen.build import build as _build
    from zmpguard.codegen.description import bundled_robots

    robots = bundled_robots() if cfg["cold_robots"] is None else (
        [robot] if cfg["cold_robots"] == "robot" else list(cfg["cold_robots"]))
    R["cold_build"] = {}
    R["warm_load"] = {}
    for name in robots:
        say(f"cold generate + compile: {name}")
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
        R["cold_build"][name] = {"wall": _stats(walls), "generate": _stats(gens), "compile": _stats(comps)}
        say(f"warm load: {name}")
        b = load_build(name, build_root)
        by_name = _repeat(lambda: load_build(name, build_root), max(reps, 5))
        by_dir = _repeat(lambda: load_build(b.path), max(reps, 5))
        R["warm_load"][name] = {"by_name": _stats(by_name), "by_directory": _stats(by_dir)}
    if robot in R["cold_build"]:
        R["cold_build_s"] = R["cold_build"][robot]["wall"]["median"]
    else:
        R["cold_build_s"] = None
    if robot not in R["warm_load"]:
        by_name = _repeat(lambda: load_build(robot, build_root), max(reps, 5))
        R["warm_load"][robot] = {"by_name": _stats(by_name)}
    R["warm_load_s"] = R["warm_load"][robot]["by_name"]["median"]
    if cfg["new_process"]:
        code = ("import time; t0 = time.perf_counter(); from zmpguard.runtime.library import load_build; "
                "t1 = time.perf_counter(); b = load_build(%r%s); t2 = time.perf_counter(); "
                "print(t1 - t0, t2 - t1)") % (robot, "" if build_root is None else f", {str(build_root)!r}")
        vals = []
        for _ in range(2 if quick else 3):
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
            R["warm_load_new_process"] = {"process_wall": _stats(a[:, 0]), "import_runtime": _stats(a[:, 1]),
                                          "load_build": _stats(a[:, 2])}
    notes.append("warm_load_s: load_build(<robot name>) of an existing build in a process that has loaded one "
                 "before (key computation, manifest validation, library sha256, dlopen); by_directory loads a "
                 "build folder (manifest only); warm_load_new_process adds interpreter start-up and imports "
                 "(the first load in a process also imports zmpguard.codegen for the key).")

    # ---------------------------------------------------------- phase portrait
    if cfg["portrait"]:
        say("phase portrait: 1000 trajectories x 2000 RK4 steps")
        sj = load_build("single_joint", build_root)
        qs, qds = np.meshgrid(np.linspace(-1.0, 1.0, 40), np.linspace(-3.0, 3.0, 25))
        x0 = np.asfortranarray(np.vstack([qs.ravel(), qds.ravel()]))
        if "zd_step" in sj.rollout_names:
            pz = np.array([0.0, 1e-3])
            tp = _repeat(lambda: sj.rollout("zd_step", x0, pz, 2000, stride=10, n_threads=2),
                         int(cfg["portrait_repeats"]))
            R["phase_portrait"] = {**_stats(tp), "method": "Build.rollout('zd_step', 2 x 1000, r* = 0, dt = 1 ms, "
                                   "2000 steps, stride 10, 2 threads)"}
        else:
            psj = _chain_params(sj)
            xs0 = [np.array([q, qd, 0.0]) for q, qd in x0.T]

            def closed() -> None:
                for x in xs0:
                    sj.simulate(x, np.zeros(4), psj, 2000, check=False)
            tp = _repeat(closed, int(cfg["portrait_repeats"]))
            R["phase_portrait"] = {**_stats(tp), "method": "fallback: 1000 closed-loop Build.simulate runs "
                                   "(the build has no zd_step rollout)"}
            notes.append("phase portrait used the closed-loop rollout fallback (no zd_step in the build)")
        R["phase_portrait_s"] = R["phase_portrait"]["median"]
    else:
        R["phase_portrait_s"] = None

    # ---------------------------------------------------------------- chains
    R["chains"] = []
    with tempfile.TemporaryDirectory(prefix="zmpg-chains-") as td:
        for nl in cfg["chains"]:
            say(f"scaling: {nl}-link chain")
            desc = chain_description(nl)
            t0 = time.perf_counter()
            res = _build(desc, build_root=td, force=True)
            wall = time.perf_counter() - t0
            b = load_build(res.path)
            pc = _chain_params(b)
            i = np.arange(nl)
            from zmpguard.runtime.simulate import initial_state

            xc = initial_state(b, 0.02 * (-1.0) ** i)
            steps = int(cfg["chain_steps"])
            ts = _repeat(lambda: b.simulate(xc, np.zeros(4 * nl), pc, steps), reps)
            row = {"links": nl, "instructions": res.instructions.get("closed_loop"),
                   "generate_s": res.generate_s, "compile_s": res.compile_s, "build_s": wall,
                   "step_us": _stats(ts, 1e6 / steps)}
            if cfg["callgrind"]:
                row["callgrind_instr_per_step"] = _callgrind_per_step(
                    b, xc, np.zeros(4 * nl), pc, Path(td))
            R["chains"].append(row)
    c16 = [c for c in R["chains"] if c["links"] == 16]
    R["chain16_step_us"] = c16[0]["step_us"]["median"] if c16 else None
    if not c16:
        notes.append("the 16-link chain was skipped (--quick)")

    # --------------------------------------------------------------- targets
    R["targets"] = []
    for label, (key, op, bound, unit) in TARGETS.items():
        val = R.get(key)
        met = None if val is None else (val <= bound if op == "<=" else val >= bound)
        R["targets"].append({"target": label, "key": key, "measured": val, "bound": f"{op} {bound:g} {unit}",
                             "met": met})
    R["notes"] = notes
    R["total_s"] = time.perf_counter() - t_start
    return R


class _Interp:
    """``step(xp, des, p)`` on a CasADi (SX interpreter) function via a buffer."""

    def __init__(self, f: Any, n: int, n_log: int) -> None:
        self.x = np.zeros(3 * n)
        self.d = np.zeros(4 * n)
        self.p: np.ndarray | None = None
        self.xo = np.zeros(3 * n)
        self.lo = np.zeros(n_log)
        self.f = f
        self.buf, self.trig = f.buffer()
        self.buf.set_arg(0, memoryview(self.x))
        self.buf.set_arg(1, memoryview(self.d))
        self.buf.set_res(0, memoryview(self.xo))
        self.buf.set_res(1, memoryview(self.lo))

    def step(self, xp: np.ndarray, des: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.p is None:
            self.p = np.ascontiguousarray(p, dtype=float).copy()
            self.buf.set_arg(2, memoryview(self.p))
        self.x[:] = xp
        self.d[:] = des
        self.trig()
        return self.xo.copy(), self.lo.copy()


def _compiled_impulse(build: Any) -> Callable:
    f = build.function("impulse")
    return lambda q, qd, F: np.ravel(f(q, qd, F))


def _default_scenario(robot: str) -> str:
    from zmpguard.runtime.scenario import default_scenario

    return default_scenario(robot)


# ---------------------------------------------------------------- output
def format_table(R: Mapping[str, Any]) -> str:
    """A plain-text report of :func:`run_bench`'s result."""
    def f(x: Any, spec: str = ".3g") -> str:
        return "-" if x is None else format(x, spec)

    def st(d: Mapping[str, Any] | None, scale: float = 1.0, spec: str = ".3g") -> str:
        if not d or "median" not in d:
            return "-"
        return f"{d['median'] * scale:{spec}} [{d['min'] * scale:{spec}} .. {d['max'] * scale:{spec}}]"

    lines = [f"zmpguard bench: {R['robot']}{' (quick)' if R.get('quick') else ''}; "
             f"median [min .. max]; {R['machine']['cpus']} CPUs, {R['machine'].get('compiler')}", ""]
    lines.append("Per step")
    lines.append(f"  closed-loop step, C loop          {st(R['closed_loop_step_c'])} us  "
                 f"({f(R['closed_loop_rtf'], '.0f')}x real time at 1 kHz)")
    lines.append(f"  closed-loop step, Python bound    {st(R['closed_loop_step_python'])} us")
    lines.append(f"  controller step, Python bound     {st(R['controller_step_python'])} us")
    lines.append("")
    lines.append("6 s push scenario at 1 kHz                 time [s]              real-time   vs compiled")
    rows = [("compiled (3 C calls + 2 impulses)", R["whole_sim"], 1.0),
            ("runtime.simulate()", R["simulate_api"], None),
            ("Python loop, bound call per step", R["python_loop"], R["python_loop_ratio"]),
            ("Python loop, pre-bound buffers", R["python_loop_prebound"], R["python_loop_prebound_ratio"])]
    for label, d, ratio in rows:
        rtf = 6.0 / d["median"]
        lines.append(f"  {label:<40} {st(d, 1, '.4f'):<24} {rtf:8.0f}x   {f(ratio, '.2f')}x")
    for key, label in (("interpreter", "CasADi interpreter (scaled)"), ("numpy", "NumPy (scaled)"),
                       ("pinocchio", "Pinocchio in Python (scaled)")):
        d = R.get(key) or {}
        if "skipped" in d:
            lines.append(f"  {label:<40} skipped: {d['skipped']}")
            continue
        lines.append(f"  {label:<40} {d['scenario_s']:<24.3f} {d['rtf']:8.2f}x   {d['speedup']:.0f}x slower"
                     f"{'' if d['ok'] else '  (CHECK FAILED)'}")
    lines.append("")
    lines.append("Agreement with the compiled trajectory")
    for c in R["checks"]:
        lines.append(f"  {c['impl']:<62} state {c['max_state_err']:.1e}  zmp {c['max_zmp_err']:.1e}  "
                     f"modes {'=' if c['modes_equal'] else '!='}  {'ok' if c['ok'] else 'FAILED'}")
    lines.append("")
    lines.append("Builds                 cold generate + compile [s]        generate   compile    warm load [ms]")
    for name, d in R["cold_build"].items():
        w = R["warm_load"].get(name, {}).get("by_name")
        lines.append(f"  {name:<20} {st(d['wall'], 1, '.2f'):<34} {d['generate']['median']:<10.2f} "
                     f"{d['compile']['median']:<10.2f} {st(w, 1e3, '.1f')}")
    np_ = R.get("warm_load_new_process")
    if np_:
        lines.append(f"  new process: {np_['process_wall']['median']:.3f} s wall (import {np_['import_runtime']['median']:.3f} s, "
                     f"first load_build {np_['load_build']['median']:.3f} s)")
    if R.get("phase_portrait"):
        lines.append("")
        lines.append(f"Phase portrait (1000 x 2000 RK4 steps)  {st(R['phase_portrait'], 1, '.4f')} s")
    lines.append("")
    lines.append("Scaling (planar chains)  links  instructions  callgrind instr/step  generate [s]  compile [s]  step [us]")
    for c in R["chains"]:
        lines.append(f"  {'':<22} {c['links']:>5}  {f(c['instructions'], 'd'):>12}  "
                     f"{f(c.get('callgrind_instr_per_step'), '.0f'):>20}  {c['generate_s']:>12.2f}  "
                     f"{c['compile_s']:>11.2f}  {st(c['step_us'])}")
    lines.append("")
    lines.append("Targets                                measured        target         met")
    for t in R["targets"]:
        met = "n/a" if t["met"] is None else ("yes" if t["met"] else "NO")
        lines.append(f"  {t['target']:<36} {f(t['measured'], '.4g'):<15} {t['bound']:<14} {met}")
    lines.append("")
    for note in R["notes"]:
        lines.append(f"note: {note}")
    lines.append(f"total {R['total_s']:.1f} s")
    return "\n".join(lines)


def dump_json(R: Mapping[str, Any]) -> str:
    """``R`` as one JSON object."""
    return json.dumps(R, default=_json_default)


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
