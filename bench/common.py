"""Helpers shared by the benchmark sections: statistics, timing loops, the push
scenario unpacked for the loops, trajectory comparison and CPU pinning.

Times are seconds unless a name says otherwise; statistics are medians over repeats
with their spread: the interquartile range and the 10-90 % range (``p25``/``p75``,
``p10``/``p90``) besides ``min``/``max`` (``{"median", "p10", "p25", "p75", "p90", "min",
"max", "n"}``). Quote the median with a range, never the best run.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

__all__ = ["stats", "repeat", "Scenario", "compare", "reference_run", "chain_params", "pinned_cpu",
           "callgrind_per_step", "callgrind_casadi_step", "callgrind_count", "fit_exponent", "log_column"]


def stats(samples: Sequence[float], scale: float = 1.0) -> dict[str, Any]:
    """Median, the 10/25/75/90 % quantiles (linear interpolation), min, max and count of
    ``samples * scale``."""
    a = np.asarray(samples, dtype=float) * scale
    p10, p25, p50, p75, p90 = (float(x) for x in np.quantile(a, [0.1, 0.25, 0.5, 0.75, 0.9]))
    return {"median": p50, "p10": p10, "p25": p25, "p75": p75, "p90": p90, "min": float(np.min(a)),
            "max": float(np.max(a)), "n": int(a.size)}


def repeat(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> list[float]:
    """Wall times (s) of ``repeats`` calls of ``fn`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def fit_exponent(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Least-squares slope of ``log y`` against ``log x`` (``y ~ x^k``); None with
    fewer than two usable points."""
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = (xa > 0) & (ya > 0) & np.isfinite(ya)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(xa[ok]), np.log(ya[ok]), 1)[0])


class Scenario:
    """A scenario unpacked for the benchmark loops: ``N`` steps of ``dt`` s,
    packed parameters ``p``, the desired trajectory ``des`` (4n, N) and the
    pushes as ``{step index: F (2, P)}`` impulses (N s) at the named points."""

    def __init__(self, build: Any, name: str) -> None:
        from zmpguard.runtime.running.simulate import impulse_schedule, initial_state
        from zmpguard.runtime.setup.scenario import load_scenario

        self.name = name
        self.sc = load_scenario(name, build.joint_names, build.point_names, tuple(build.support))
        self.n = build.n
        self.N = self.sc.n_steps
        self.dt = self.sc.dt
        self.duration = float(self.N * self.dt)
        self.p = self.sc.params(build)
        self.des = np.asfortranarray(self.sc.trajectory.sample(np.arange(self.N) * self.dt))
        self.des_rows = np.ascontiguousarray(self.des.T)
        self.x0 = initial_state(build, self.sc.start)
        self.pushes: dict[int, np.ndarray] = impulse_schedule(build, self.sc)

    def info(self) -> dict[str, Any]:
        """JSON-ready summary (name, steps, dt, duration)."""
        return {"name": self.name, "n_steps": int(self.N), "dt": float(self.dt), "duration_s": self.duration,
                "pushes": len(self.pushes)}


def log_column(layout: Sequence[tuple[str, int]], name: str) -> int:
    """Row of the scalar ``name`` in a log vector of ``layout``."""
    k = 0
    for nm, size in layout:
        if nm == name:
            return k
        k += size
    raise KeyError(name)


def compare(name: str, X: np.ndarray, L: np.ndarray, Xc: np.ndarray, Lc: np.ndarray, tol: float,
            r_row: int = 0, mode_row: int = 2) -> dict[str, Any]:
    """Max deviations of a trajectory (states (m+1, nx), logs (m, nlog)) from the
    compiled one (columns): state, ZMP (log row ``r_row``) and the mode sequence
    (log row ``mode_row``)."""
    dx = float(np.max(np.abs(X - Xc.T)))
    dr = float(np.max(np.abs(L[:, r_row] - Lc[r_row])))
    modes = bool(np.array_equal(L[:, mode_row], Lc[mode_row]))
    ok = dx <= tol and dr <= tol and modes
    return {"impl": name, "max_state_err": dx, "max_zmp_err": dr, "modes_equal": modes,
            "corrective_steps": int(np.sum(Lc[mode_row] != 0)), "ok": bool(ok)}


def reference_run(step: Callable, impulse: Callable, S: Scenario, x_start: np.ndarray, k0: int, m: int,
                  chunk: int) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Run a Python reference ``m`` steps from step ``k0`` (pushes applied by
    ``impulse``); returns states, logs and the per-step time of each chunk."""
    n = S.n
    X = np.empty((m + 1, 3 * n))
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
    return X, np.array(logs), times


def chain_params(build: Any, omega: float = 7.0) -> np.ndarray:
    """Packed parameters of the scaling robots: triple pole ``omega`` (1/s), unit
    weights, the weighted law with predictive switching, 1 ms steps."""
    from zmpguard.runtime.params import ControllerParams

    return ControllerParams.with_omega(build.n, omega, y_l=build.support[0], y_u=build.support[1],
                                       law="weighted", dt=1e-3).pack(build.param_layout)


@contextmanager
def pinned_cpu() -> Iterator[int | None]:
    """Run the block pinned to one CPU (the last one, least used by the system);
    yields the CPU or None where affinity is not available. Migrations between
    cores on a shared host make per-step times bimodal (seen: 1.3 vs 2.2 us)."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    try:
        before = os.sched_getaffinity(0)
        cpu = max(before)
        os.sched_setaffinity(0, {cpu})
    except OSError:
        yield None
        return
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, before)


_HARNESS = r"""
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
"""


def callgrind_count(argv: Sequence[str], toggle: str, workdir: Path, tag: str) -> int | None:
    """Instructions executed inside ``toggle`` (a function name) by ``argv`` under
    callgrind, or None when valgrind is missing or the run fails."""
    vg = shutil.which("valgrind")
    if vg is None:
        return None
    out = workdir / f"cg.{tag}.out"
    try:
        subprocess.run([vg, "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={toggle}",
                        *argv], check=True, capture_output=True, timeout=900)
    except (subprocess.SubprocessError, OSError):
        return None
    m = re.search(r"^(?:totals|summary):\s+(\d+)", out.read_text(), re.M)
    return int(m.group(1)) if m else None


_CASADI_HARNESS = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
typedef long long casadi_int;
typedef int (*f_t)(const double**, double**, casadi_int*, double*, int);
typedef int (*w_t)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
typedef const casadi_int* (*s_t)(casadi_int);
/* argv: LIB NAME INPUT; INPUT = nx, nd, np, N, x0[nx], des[nd x N], p[np] (float64) */
int main(int argc, char** argv) {
  void* h = dlopen(argv[1], RTLD_NOW); if (!h) return 3;
  char nm[256]; f_t f = (f_t)dlsym(h, argv[2]);
  snprintf(nm, sizeof nm, "%s_work", argv[2]); w_t w = (w_t)dlsym(h, nm);
  snprintf(nm, sizeof nm, "%s_sparsity_out", argv[2]); s_t so = (s_t)dlsym(h, nm);
  if (!f || !w || !so) return 4;
  FILE* fp = fopen(argv[3], "rb"); double hd[4]; if (!fp || fread(hd, 8, 4, fp) != 4) return 5;
  long nx = (long)hd[0], nd = (long)hd[1], np = (long)hd[2], N = (long)hd[3];
  double* x = malloc(8 * nx * (N + 1)); double* d = malloc(8 * nd * N); double* p = malloc(8 * np);
  if (fread(x, 8, nx, fp) != (size_t)nx || fread(d, 8, nd * N, fp) != (size_t)(nd * N)
      || fread(p, 8, np, fp) != (size_t)np) return 6;
  casadi_int sa, sr, si, sw; w(&sa, &sr, &si, &sw);
  const double** arg = calloc(sa + 1, sizeof(double*)); double** res = calloc(sr + 1, sizeof(double*));
  casadi_int* iw = calloc(si + 1, sizeof(casadi_int)); double* wk = calloc(sw + 1, 8);
  double* lg = malloc(8 * (so(1)[0] + 1));
  for (long k = 0; k < N; ++k) {
    arg[0] = x + nx * k; arg[1] = d + nd * k; arg[2] = p; res[0] = x + nx * (k + 1); res[1] = lg;
    if (f(arg, res, iw, wk, 0)) return 7;
  }
  printf("%.17g\n", x[nx * N]); return 0;
}
"""


def harness_cc(build: Any | None = None) -> list[str] | None:
    """The C compiler command the bench compiles its small harnesses with: the one that compiled
    ``build`` (its manifest's compiler identity), else the build step's own choice
    (:func:`zmpguard.codegen.key.compiler_identity`: ``$CC``, else ``cc``); None without one."""
    cmd = ((getattr(build, "manifest", None) or {}).get("compiler") or {}).get("command")
    if cmd:
        return [str(c) for c in cmd]
    from zmpguard.codegen.key import compiler_identity
    from zmpguard.runtime.errors import CompilerNotFoundError

    try:
        return list(compiler_identity().command)
    except CompilerNotFoundError:
        return None


def callgrind_casadi_step(lib: Path, x0: np.ndarray, des: np.ndarray, p: np.ndarray, workdir: Path,
                          name: str = "closed_loop") -> float | None:
    """Instructions per call of the generated ``name(xp, des, p) -> (xp_next, log)``
    of the shared library ``lib``, stepped over the columns of ``des`` under
    callgrind (only the instructions inside ``name`` are collected), or None."""
    cc = harness_cc()
    if shutil.which("valgrind") is None or cc is None:
        return None
    src, exe = workdir / "cg_casadi.c", workdir / "cg_casadi"
    if not exe.exists():
        src.write_text(_CASADI_HARNESS)
        try:
            subprocess.run([*cc, "-O2", str(src), "-o", str(exe), "-ldl"], check=True, capture_output=True,
                           timeout=120)
        except (subprocess.SubprocessError, OSError):
            return None
    des = np.asarray(des, dtype=float).reshape(des.shape[0], -1)
    inp = workdir / f"cg_casadi_{lib.stem}.bin"
    np.concatenate([[x0.size, des.shape[0], p.size, des.shape[1]], x0, des.ravel(order="F"), p]).astype("<f8").tofile(inp)
    total = callgrind_count([str(exe), str(lib), name, str(inp)], name, workdir, f"casadi_{lib.stem}")
    return None if total is None else total / des.shape[1]


def callgrind_per_step(build: Any, xp0: np.ndarray, des: np.ndarray, p: np.ndarray, workdir: Path,
                       n1: int = 50, n2: int = 550) -> float | None:
    """Instructions per closed-loop step of the build's C loop under callgrind
    (difference of two run lengths, so set-up cancels), or None."""
    cc = harness_cc(build)
    if shutil.which("valgrind") is None or cc is None or build.backend != "compiled":
        return None
    lib = Path(build.path) / build.manifest["library"]
    libname = lib.name[3:-3]
    src = workdir / "cg_harness.c"
    src.write_text(_HARNESS)
    exe = workdir / "cg_harness"
    try:
        subprocess.run([*cc, "-O2", str(src), "-o", str(exe), f"-L{lib.parent}", f"-l{libname}",
                        f"-Wl,-rpath,{lib.parent}", "-lm"], check=True, capture_output=True, timeout=120)
    except (subprocess.SubprocessError, OSError):
        return None
    inp = workdir / "cg_input.bin"
    np.concatenate([xp0, des, p]).astype(np.float64).tofile(inp)
    counts = [callgrind_count([str(exe), str(inp), str(ns)], "zmpg_simulate", workdir, f"gen{ns}")
              for ns in (n1, n2)]
    if None in counts:
        return None
    return (counts[1] - counts[0]) / (n2 - n1)  # type: ignore[operator]


def mapping_get(d: Mapping[str, Any] | None, *keys: str) -> Any:
    """``d[k1][k2]...`` or None where a level is missing."""
    for k in keys:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d
