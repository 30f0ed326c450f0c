"""Section ``references``: the push scenario in interpreted implementations
(NumPy, Python over Pinocchio, CasADi's SX interpreter), each first checked
against the compiled trajectory, timed on a short window and scaled."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import compare, pinned_cpu, reference_run, stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["references", "Interp"]


class Interp:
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


@section("references", requires=("scenario",),
         defaults={"ref_steps": 300, "check_steps": 100, "interp_steps": 1000, "tol": 1e-6, "interpreter": True},
         quick={"ref_steps": 60, "check_steps": 50, "interp_steps": 200},
         targets={"speed-up vs NumPy": ("speedup_vs_numpy", ">=", 300.0, "x"),
                  "speed-up vs Pinocchio (Python)": ("speedup_vs_pinocchio", ">=", 20.0, "x")})
def references(ctx: Context) -> None:
    """NumPy, Python over Pinocchio and the CasADi interpreter on the push scenario."""
    build, S = ctx.build(), ctx.scenario()
    R, cfg = ctx.R, ctx.cfg
    xp_ref, log_ref = ctx.reference()
    N, n = S.N, S.n
    tol = float(cfg["tol"])
    push_k = min(S.pushes) if S.pushes else N // 3
    m_ref = int(cfg["ref_steps"])
    k0 = max(0, push_k - m_ref // 3)
    n_check = int(cfg["check_steps"])
    chunk = max(10, m_ref // 6)

    def timed(name: str, step: Callable, impulse: Callable, m: int, chk: int) -> dict[str, Any]:
        Xa, La, _ = reference_run(step, impulse, S, S.x0, 0, n_check, n_check)
        c0 = ctx.check(compare(f"{name} (t = 0, {n_check} steps)", Xa, La, xp_ref[:, :n_check + 1],
                               log_ref[:, :n_check], tol))
        Xb, Lb, times = reference_run(step, impulse, S, xp_ref[:, k0], k0, m, chk)
        c1 = ctx.check(compare(f"{name} ({m} steps from t = {k0 * S.dt:g} s, across the push)", Xb, Lb,
                               xp_ref[:, k0:k0 + m + 1], log_ref[:, k0:k0 + m], tol))
        st = stats(times, 1e6)
        out = {"step_us": st, "scenario_s": st["median"] * 1e-6 * N, "steps_run": m + n_check,
               "ok": bool(c0["ok"] and c1["ok"])}
        out["rtf"] = S.duration / out["scenario_s"]
        out["speedup"] = out["scenario_s"] / R["whole_sim_s"]
        return out

    with pinned_cpu() as cpu:
        R["machine"]["pinned_cpu"] = cpu
        ctx.say(f"push scenario: NumPy reference ({m_ref} steps, scaled)")
        from zmpguard.bench.numpy_ref import NumpyClosedLoop

        obj = NumpyClosedLoop(build.description, build.param_layout)
        R["numpy"] = timed("numpy", obj.step, obj.impulse, m_ref, chunk)
        R["numpy"]["derivatives"] = "complex step (exact to rounding)"
        R["speedup_vs_numpy"] = R["numpy"]["speedup"] if R["numpy"]["ok"] else None

        ctx.say(f"push scenario: Pinocchio in Python ({m_ref} steps, scaled)")
        from zmpguard.bench.pinocchio_ref import PinocchioClosedLoop, available

        why = available()
        if why is None:
            from zmpguard.codegen.description import load_description

            urdf = load_description(build.description).to_urdf()
            pobj = PinocchioClosedLoop(urdf, build.description, build.param_layout)
            R["pinocchio"] = timed("pinocchio", pobj.step, pobj.impulse, m_ref, chunk)
            import pinocchio

            R["pinocchio"]["version"] = pinocchio.__version__
            R["speedup_vs_pinocchio"] = R["pinocchio"]["speedup"] if R["pinocchio"]["ok"] else None
        else:
            R["pinocchio"] = {"skipped": f"pinocchio not importable ({why})"}
            R["speedup_vs_pinocchio"] = None
            ctx.notes.append(f"Pinocchio variant skipped: {why}")

        m_int = int(cfg["interp_steps"]) if cfg["interpreter"] else 0
        if cfg["interpreter"]:
            ctx.say("push scenario: CasADi interpreter")
            from zmpguard.codegen.control import closed_loop_function
            from zmpguard.codegen.model import build_model

            fi = closed_loop_function(build_model(build.description))
            interp = Interp(fi, n, build.n_log)
            R["interpreter"] = timed("casadi interpreter", interp.step, _compiled_impulse(build), m_int,
                                     max(10, m_int // 8))
            R["interpreter"]["instructions"] = int(fi.n_instructions())
            R["speedup_vs_interpreter"] = R["interpreter"]["speedup"]
        else:
            # the interpreter needs the whole symbolic closed loop without CSE: for humanoid8 that
            # graph holds about 3.8 GB (measured with /usr/bin/time), so a run can leave it out
            R["interpreter"] = {"skipped": "--set interpreter=false"}
            R["speedup_vs_interpreter"] = None
    ctx.notes.append(
        f"NumPy, Pinocchio and interpreter runs are short ({m_ref}, {m_ref}, {m_int} steps starting "
        f"{k0 * S.dt:g} s, across the first push) plus {n_check} checked steps from t = 0; their per-step "
        f"medians (over chunks of the run) are scaled to the {N}-step scenario. The interpreter is "
        "closed_loop_function(build_model(...)) (no CSE, no code generation) called per step through a "
        "CasADi buffer, impulses by the compiled impulse function.")
