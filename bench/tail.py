"""Section ``tail`` (on demand): the controller step's worst case, not only its median.

A small C program (compiled here once per run) opens a build's library and calls its
generated ``controller`` at one state, ``tail_steps`` times (10^6 by default) after a warm-up,
reading the monotonic clock around every call; it runs pinned to one CPU. Per state it
reports the median, p99, p99.9 and the maximum of the per-call times (microseconds), and
p99.9 / median. The states:

* planar (the bench robot, humanoid8): ``rest`` (the push scenario's start), ``one edge``
  (the first step after the push whose ZMP row is active), ``every limit on`` (every joint
  and motor limit enabled, the description's where it gives them, at the state after the push
  whose QP takes the most steps) and ``limits binding, relaxed`` (every bound just inside what
  the run reaches: many bind at once, the QP relaxes priorities; the costliest step there is);
* 3-D (talos3d, :func:`zmpguard.bench.spatial.spatial_states`): ``rest``, ``one edge`` (40 ms
  after the frontal push), ``corner`` (two edges, after a diagonal push), and the two limit
  states likewise after the diagonal push.

The maximum of a million calls on a shared machine includes whatever preempted the process
(other jobs, interrupts): the section records the load average next to it. The calls of the
states are interleaved in ``tail_rounds`` rounds (each state's calls split among them), so a
change of the machine's load hits every state alike. The harness counts the process's
context switches per block of calls (``getrusage``, outside the timed calls; about
:data:`TAIL_BLOCK_S` of calls, at most :data:`TAIL_BLOCK`, one for a slow state); the ``*_unpreempted`` figures keep the calls of the blocks without one: the step's
own tail (cache and branch state, the interrupts that stay on its CPU) without the other
jobs' time slices, which no measurement on a shared machine can remove from the rest. A state whose call
is slow (the relaxed QP takes milliseconds) gets fewer calls, as many as ``tail_budget_s``
allows (at least 1000; the count is reported). Under callgrind the same harness gives each
state's instructions per call (``callgrind_instr_per_call``), which no other job changes: the
deterministic cost of that state, and with the states' QP steps what bounds the worst case.
Two figures say what makes the tail of a state whose path is the same on every call: the row
``machine, clock only`` (an empty function timed the same way, interleaved with the states: the
clock's and the machine's own tail), and per state the interrupts per second on the pinned CPU
(``/proc/interrupts``) with ``interrupted_share``, the share of calls one lands in at that rate:
an interrupt does not switch the process out, so the unpreempted calls keep it, and once that share
passes 0.1 % the p99.9 is the median plus an interrupt's cost.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from zmpguard.bench.common import harness_cc, pinned_cpu
from zmpguard.bench.context import Context
from zmpguard.runtime.kinds import PLANAR
from zmpguard.bench.registry import section
from zmpguard.bench.speed_table import number, replace_block

__all__ = ["tail", "tail_times", "tail_samples", "tail_block", "TAIL_BLOCK", "TAIL_BLOCK_S", "callgrind_per_call",
           "tail_records", "planar_tail_states", "spatial_tail_states", "cpu_interrupts", "MACHINE", "CLOCK_ONLY",
           "tail_markdown", "update_tail_block", "TAIL_BEGIN", "TAIL_END", "TAIL_COMMAND"]

_HARNESS = r"""
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
typedef long long casadi_int;
typedef int (*f_t)(const double**, double**, casadi_int*, double*, int);
typedef int (*w_t)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
typedef const casadi_int* (*s_t)(casadi_int);
/* argv: LIB INPUT OUTPUT N [BLOCK]; INPUT = nx, nd, np, xp[nx], des[nd], p[np] (float64);
   OUTPUT: N uint32 nanoseconds, one per call of the library's controller, then per block of
   BLOCK calls (100) the process's context switches during it (uint32; getrusage, outside the
   timed calls): a block with none ran without being preempted. LIB "-": an empty function in
   place of the controller (the clock and the machine alone) */
static long switches(void) {
  struct rusage ru; if (getrusage(RUSAGE_SELF, &ru)) return 0; return ru.ru_nvcsw + ru.ru_nivcsw;
}
static int nothing(const double** a, double** r, casadi_int* i, double* w, int m) {
  (void)a; (void)r; (void)i; (void)w; (void)m; return 0;
}
int main(int argc, char** argv) {
  int lib = strcmp(argv[1], "-") != 0;
  f_t f = nothing; w_t w = 0; s_t so = 0;
  if (lib) {
    void* h = dlopen(argv[1], RTLD_NOW); if (!h) return 3;
    f = (f_t)dlsym(h, "controller"); w = (w_t)dlsym(h, "controller_work");
    so = (s_t)dlsym(h, "controller_sparsity_out");
    if (!f || !w || !so) return 4;
  }
  FILE* fp = fopen(argv[2], "rb"); double hd[3]; if (!fp || fread(hd, 8, 3, fp) != 3) return 5;
  long nx = (long)hd[0], nd = (long)hd[1], np = (long)hd[2], N = atol(argv[4]), k;
  long B = argc > 5 ? atol(argv[5]) : 100, nb = (N + B - 1) / B, b, s0;
  if (B < 1) return 9;
  double* x = malloc(8 * nx); double* d = malloc(8 * nd); double* p = malloc(8 * np);
  if (fread(x, 8, nx, fp) != (size_t)nx || fread(d, 8, nd, fp) != (size_t)nd || fread(p, 8, np, fp) != (size_t)np)
    return 6;
  fclose(fp);
  casadi_int sa = 3, sr = 3, si = 0, sw = 0; if (lib) w(&sa, &sr, &si, &sw);
  const double** arg = calloc(sa + 1, sizeof(double*)); double** res = calloc(sr + 1, sizeof(double*));
  casadi_int* iw = calloc(si + 1, sizeof(casadi_int)); double* wk = calloc(sw + 1, 8);
  for (k = 0; k < 3; ++k) res[k] = calloc(lib ? so(k)[0] * so(k)[1] + 1 : 1, 8);
  arg[0] = x; arg[1] = d; arg[2] = p;
  uint32_t* ns = malloc(4 * N); uint32_t* cs = calloc(nb, 4);
  struct timespec t0, t1;
  for (k = 0; k < N / 20 + 100; ++k) if (f(arg, res, iw, wk, 0)) return 7;  /* warm-up */
  for (b = 0, k = 0; b < nb; ++b) {
    s0 = switches();
    for (; k < N && k < (b + 1) * B; ++k) {
      clock_gettime(CLOCK_MONOTONIC, &t0);
      f(arg, res, iw, wk, 0);
      clock_gettime(CLOCK_MONOTONIC, &t1);
      long long dt = (long long)(t1.tv_sec - t0.tv_sec) * 1000000000LL + (t1.tv_nsec - t0.tv_nsec);
      ns[k] = (uint32_t)(dt > 4000000000LL ? 4000000000LL : dt);
    }
    cs[b] = (uint32_t)(switches() - s0);
  }
  FILE* fo = fopen(argv[3], "wb");
  if (!fo || fwrite(ns, 4, N, fo) != (size_t)N || fwrite(cs, 4, nb, fo) != (size_t)nb) return 8;
  fclose(fo);
  return 0;
}
"""


def _harness(build: Any, workdir: Path) -> Path:
    exe = workdir / "tail_harness"
    if not exe.exists():
        src = workdir / "tail_harness.c"
        src.write_text(_HARNESS)
        subprocess.run([*(harness_cc(build) or ["cc"]), "-O2", "-std=c99", str(src), "-o", str(exe), "-ldl"], check=True, capture_output=True,
                       timeout=120)
    return exe


def _argv(build: Any, xp: np.ndarray, des: np.ndarray, p: np.ndarray, steps: int, workdir: Path) -> list[str]:
    """The harness's command line for ``steps`` calls of the build's controller at one state
    (``build`` None: of an empty function, the clock alone)."""
    exe = _harness(build, workdir)
    inp, out = workdir / "tail_in.bin", workdir / "tail_out.bin"
    x, d, pv = (np.ascontiguousarray(a, dtype=float).ravel() for a in (xp, des, p))
    np.concatenate([[x.size, d.size, pv.size], x, d, pv]).astype("<f8").tofile(inp)
    lib = "-" if build is None else str(Path(build.path) / build.manifest["library"])
    return [str(exe), lib, str(inp), str(out), str(int(steps))]


#: calls per block of the harness's preemption count (at most; fewer for a slow state: :func:`tail_block`)
TAIL_BLOCK = 100
#: the wall time a block of calls is aimed at (s): a preempted block then loses few calls
TAIL_BLOCK_S = 1e-4


def tail_block(call_s: float) -> int:
    """Calls per preemption block for a state whose call takes ``call_s`` (s): about
    :data:`TAIL_BLOCK_S` of calls, between 1 and :data:`TAIL_BLOCK`."""
    return int(min(TAIL_BLOCK, max(1, TAIL_BLOCK_S / max(call_s, 1e-12))))


def cpu_interrupts(cpu: int | None) -> int | None:
    """Interrupts served so far by CPU ``cpu`` (the sum of its column of ``/proc/interrupts``: timer,
    rescheduling, device and inter-processor interrupts), or None where that file is not there.
    Each one stops the code running on that CPU for a while without a context switch of the
    process (so :func:`tail_samples` does not see it)."""
    if cpu is None:
        return None
    try:
        lines = Path("/proc/interrupts").read_text().splitlines()
    except OSError:
        return None
    head = lines[0].split() if lines else []
    if f"CPU{cpu}" not in head:
        return None
    col, ncpu = head.index(f"CPU{cpu}"), len(head)
    total = 0
    for line in lines[1:]:
        fields = line.split()[1:1 + ncpu]
        if len(fields) == ncpu and all(f.isdigit() for f in fields):
            total += int(fields[col])
    return total


def tail_samples(build: Any, xp: np.ndarray, des: np.ndarray, p: np.ndarray, steps: int, workdir: Path,
                 cpu: int | None = None, block: int = TAIL_BLOCK) -> tuple[np.ndarray, np.ndarray]:
    """``(times, preempted)``: per-call times (s) of the build's compiled ``controller`` at one
    state over ``steps`` calls in a C loop (pinned to ``cpu`` with taskset where it exists), and
    per call whether its block of ``block`` calls saw a context switch of the process (then
    another job or the kernel took the CPU for a while in that block). ``build`` None: an empty
    function's (the clock's and the machine's own tail; ``xp``, ``des``, ``p`` empty)."""
    argv = _argv(build, xp, des, p, steps, workdir) + [str(int(block))]
    out = workdir / "tail_out.bin"
    if cpu is not None and shutil.which("taskset"):
        argv = ["taskset", "-c", str(cpu), *argv]
    subprocess.run(argv, check=True, capture_output=True, timeout=3600)
    raw = np.fromfile(out, dtype="<u4")
    steps = int(steps)
    switched = raw[steps:] > 0
    return raw[:steps].astype(float) * 1e-9, np.repeat(switched, int(block))[:steps]


def tail_times(build: Any, xp: np.ndarray, des: np.ndarray, p: np.ndarray, steps: int, workdir: Path,
               cpu: int | None = None) -> np.ndarray:
    """Per-call times (s) of :func:`tail_samples`."""
    return tail_samples(build, xp, des, p, steps, workdir, cpu)[0]


def callgrind_per_call(build: Any, xp: np.ndarray, des: np.ndarray, p: np.ndarray, workdir: Path,
                       calls: int = 20) -> float | None:
    """Machine instructions per call of the build's compiled ``controller`` at one state
    (callgrind, only the instructions inside ``controller``; every call takes the same path),
    or None without valgrind."""
    from zmpguard.bench.common import callgrind_count

    argv = _argv(build, xp, des, p, calls, workdir)
    total = callgrind_count(argv, "controller", workdir, "tail")
    return None if total is None else total / (calls + calls // 20 + 100)  # the harness's warm-up calls too


def tail_records(R: Mapping[str, Any]) -> Iterator[tuple[str, str, Mapping[str, Any]]]:
    """``(robot, state, record)`` of a run's tail section (``R["tail"]``), in measured order."""
    for robot, states in (R.get("tail") or {}).items():
        if isinstance(states, Mapping):  # the other entries are the run's settings and loads
            for label, rec in states.items():
                yield robot, label, rec


#: the markers of the tail block in docs/performance.md (rewritten from benchmarks/tail.json by :func:`tail_markdown`)
TAIL_BEGIN = "<!-- tail figures: generated from benchmarks/tail.json by zmpguard.bench.tail.tail_markdown; do not edit -->"
TAIL_END = "<!-- end of tail figures -->"
#: the command that writes benchmarks/tail.json and the tail block
TAIL_COMMAND = ("python benchmarks/run_bench.py --section tail --set tail_budget_s=15 --out benchmarks/tail.json "
                "--tail-doc docs/performance.md")


def tail_markdown(R: Mapping[str, Any]) -> str:
    """The tail block (:data:`TAIL_BEGIN` .. :data:`TAIL_END`, markers included) from a run's result ``R``:
    per robot and state the QP steps, calls, median, p99.9 and maximum (us), p99.9 / median of all
    calls and of the unpreempted ones, the interrupts per second on the pinned CPU and the share of
    calls one lands in, and the instructions per call (callgrind; the same on every call)."""
    t = R.get("tail") or {}
    m = R.get("machine") or {}
    lb, la = ((t.get(k) or [None])[0] for k in ("load_before", "load_after"))
    rows = [f"| {robot} | {label} | {v.get('qp_steps', 0):g} | {number(v.get('calls'))} | {number(v.get('median_us'), '.2f')} "
            f"| {number(v.get('p999_us'), '.2f')} | {number(v.get('max_us'), '.0f')} | {number(v.get('p999_over_median'), '.2f', 'x')} "
            f"| {number(v.get('unpreempted_share'), '.1%')} | {number(v.get('p999_over_median_unpreempted'), '.2f', 'x')} "
            f"| {number(v.get('interrupts_per_s'), '.0f')} | {number(v.get('interrupted_share'), '.3%')} "
            f"| {number(v.get('callgrind_instr_per_call'))} |" for robot, label, v in tail_records(R)]
    return "\n".join([
        TAIL_BEGIN, "",
        f"`{TAIL_COMMAND}` wrote these figures (`benchmarks/tail.json`, {R.get('measured_at') or 'see the file'}): "
        f"{m.get('cpus')} CPUs, {m.get('compiler')}, {' '.join(m.get('flags') or [])}; 1-minute load average "
        f"{number(lb, '.1f')} before and {number(la, '.1f')} after the section; up to {number(t.get('steps'))} calls per "
        f"state, the states interleaved in {number(t.get('rounds'))} rounds, pinned to CPU {t.get('pinned_cpu')}. "
        "*Unpreempted*: the calls of blocks (about 0.1 ms of calls) during which the process was not switched out; "
        "*interrupts / s*: the pinned CPU's, while the state's calls ran, and the share of calls one lands in at that "
        "rate; *instructions*: callgrind, the same on every call of a state; *machine, clock only*: an empty "
        "function timed the same way.", "",
        "| robot | state | QP steps | calls | median us | p99.9 us | max us | p99.9 / median | unpreempted share "
        "| unpreempted p99.9 / median | interrupts / s | calls with one | instructions |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|", *rows, "", TAIL_END])


def update_tail_block(path: "str | Path", R: Mapping[str, Any]) -> None:
    """Rewrite the tail block of the file ``path`` (atomically) from ``R``; ValueError without its markers."""
    from zmpguard.runtime.files import atomic_write_text

    p = Path(path)
    atomic_write_text(p, replace_block(p.read_text(), tail_markdown(R), TAIL_BEGIN, TAIL_END))


def _summary(t: np.ndarray, preempted: np.ndarray | None = None) -> dict[str, Any]:
    """Median, p99, p99.9 and maximum (us) of the per-call times ``t`` (s), p99.9 / median; with
    ``preempted`` (per call) also the p99.9 and maximum over the calls whose block saw no context
    switch (``*_unpreempted``, with their share of the calls): the step's own tail, with the
    interrupts that stay on the CPU but without the other jobs' time slices."""
    med = float(np.median(t))
    q99, q999 = (float(x) for x in np.quantile(t, [0.99, 0.999]))
    out = {"calls": int(t.size), "median_us": med * 1e6, "p99_us": q99 * 1e6, "p999_us": q999 * 1e6,
           "max_us": float(t.max()) * 1e6, "p999_over_median": q999 / med if med > 0 else None}
    if preempted is not None:
        clean = t[~preempted]
        out["unpreempted_share"] = float(clean.size / t.size) if t.size else None
        if clean.size >= 1000:  # a p99.9 needs a thousand calls
            c999 = float(np.quantile(clean, 0.999))
            out.update(p999_unpreempted_us=c999 * 1e6, max_unpreempted_us=float(clean.max()) * 1e6,
                       p999_over_median_unpreempted=c999 / med if med > 0 else None)
        else:
            out.update(p999_unpreempted_us=None, max_unpreempted_us=None, p999_over_median_unpreempted=None)
    return out


def _limits_params(build: Any, X: np.ndarray, base: Any, tight: bool = False) -> Any:
    """``base`` (ControllerParams) with every joint and motor limit enabled: the description's
    joint range and its speed, torque and input limits where it gives them, else bounds with
    room around what the states ``X`` (3n x N) reach (1.5 times, plus a margin); ``tight``:
    every bound just inside that reach, so that many bind at once and the QP must relax."""
    from zmpguard.runtime.params import CONDITIONS

    n = build.n
    q, qd, tau = X[:n], X[n:2 * n], X[2 * n:]
    if tight:
        return base.replace(enabled=CONDITIONS, q_lo=q.min(1) - 0.01, q_hi=q.max(1) + 0.01,
                            qd_max=np.abs(qd).max(1) * 0.9 + 0.05, tau_max=np.abs(tau).max(1) * 0.95 + 1.0,
                            v_max=np.full(n, 5e3))
    joints = [lk["joint"] for lk in build.description["links"][1:]]

    def given(key: str, fallback: np.ndarray) -> np.ndarray:
        return np.array([float(j[key]) if j.get(key) is not None else f for j, f in zip(joints, fallback)])

    lim = np.array([j.get("limits", (j.get("lower", -np.pi), j.get("upper", np.pi))) for j in joints], dtype=float)
    return base.replace(enabled=CONDITIONS, q_lo=np.minimum(lim[:, 0], q.min(1) - 0.05),
                        q_hi=np.maximum(lim[:, 1], q.max(1) + 0.05),
                        qd_max=given("velocity_limit", 1.5 * np.abs(qd).max(1) + 0.5),
                        tau_max=given("effort_limit", 1.5 * np.abs(tau).max(1) + 10.0),
                        v_max=given("input_limit", np.full(n, 1e5)))


def _most_steps(build: Any, X: np.ndarray, des: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, float]:
    """The state (a column of X) whose controller step takes the most QP steps, and that count."""
    ctrl = build.function("controller")
    best, steps = X[:, 0], -1.0
    for k in range(X.shape[1]):
        log = build.unpack("log", np.asarray(ctrl(X[:, k], des, p)[2]).ravel())
        if float(log["qp_steps"][0]) > steps:
            best, steps = X[:, k], float(log["qp_steps"][0])
    return np.ascontiguousarray(best), steps


def planar_tail_states(ctx: Context) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``label -> (xp, des, p)`` of the planar robot (see the module doc)."""
    from zmpguard.runtime.params import ControllerParams

    b, S = ctx.build(), ctx.scenario()
    X, L = ctx.reference()
    mode = L[[name for name, size in b.log_layout for _ in range(int(size))].index("mode")]
    k_push = min(S.pushes) if S.pushes else 0
    k_edge = next((k for k in range(k_push, S.N) if mode[k] != 0), k_push)
    heel, toe = b.support
    base = ControllerParams.with_omega(b.n, 7.0, y_l=heel + 0.01, y_u=toe - 0.01, dt=S.dt, law="nearest")
    win = X[:, k_push:k_push + 300]
    out = {"rest": (X[:, 0], S.des[:, 0], S.p), "one edge": (X[:, k_edge], S.des[:, k_edge], S.p)}
    for label, tight in (("every limit on", False), ("limits binding, relaxed", True)):
        p_lim = _limits_params(b, win, base, tight).pack(b.param_layout)
        x_lim, _ = _most_steps(b, win[:, ::3], S.des[:, k_push], p_lim)
        out[label] = (x_lim, S.des[:, k_push], p_lim)
    return out


def spatial_tail_states(b: Any) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``label -> (xp, des, p)`` of a spatial build (see the module doc)."""
    from zmpguard.bench.spatial import spatial_states
    from zmpguard.runtime.params import ControllerParams, triple_pole_gains
    from zmpguard.runtime.spatial import pack_spatial_params

    St = spatial_states(b)
    des, p = St["des"], St["p"]
    KP, KD, KA = triple_pole_gains(7.0, b.n)
    base = ControllerParams(n=b.n, KP=KP, KD=KD, KA=KA, y_l=-1, y_u=1, dt=1e-3, law="nearest",
                            enabled=("contact", "friction"), f_min=10.0, mu=0.8)
    win = St["after_corner_push"]
    out = {"rest": (St["rest"], des, p), "one edge": (St["corrective"], des, p), "corner": (St["corner"], des, p)}
    for label, tight in (("every limit on", False), ("limits binding, relaxed", True)):
        p_lim = pack_spatial_params(_limits_params(b, win, base, tight), b.manifest["support_polygon"],
                                    St["margin"], 0.05, b.param_layout)
        x_lim, _ = _most_steps(b, win[:, ::2], des, p_lim)
        out[label] = (x_lim, des, p_lim)
    return out


#: the tail's row of the machine alone (:func:`tail`: an empty function timed like the controller)
MACHINE, CLOCK_ONLY = "machine", "clock only"


def _interrupt_share(irq: list[float], median_s: float) -> dict[str, float | None]:
    """``interrupts_per_s`` on the pinned CPU while a state's calls ran (``irq``: interrupts, wall
    seconds) and ``interrupted_share``, the share of calls an interrupt would land in if they came
    at random at that rate (``1 - exp(-rate median)``): where it exceeds 0.001, the p99.9 is a call
    with an interrupt in it, whatever the step's own code does."""
    count, wall = irq
    if wall <= 0:
        return {"interrupts_per_s": None, "interrupted_share": None}
    rate = count / wall
    return {"interrupts_per_s": rate, "interrupted_share": float(-np.expm1(-rate * median_s))}


@section("tail", default=False, robot="any", defaults={"tail_steps": 1_000_000, "tail_spatial_robot": None,
                                                      "tail_budget_s": 60.0, "tail_callgrind": True, "tail_rounds": 5},
         quick={"tail_steps": 100_000, "tail_budget_s": 5.0, "tail_callgrind": False, "tail_rounds": 2},
         targets={"controller step p99.9 / median, worst state": ("tail_p999_over_median", "<=", 2.0, "x")})
def tail(ctx: Context) -> None:
    """p99.9 and maximum of the controller step over a million pinned calls, planar and 3-D."""

    R, steps = ctx.R, int(ctx.cfg["tail_steps"])
    budget, use_cg = float(ctx.cfg["tail_budget_s"]), bool(ctx.cfg["tail_callgrind"])
    out: dict[str, Any] = {"steps": steps, "load_before": list(os.getloadavg())}
    # the planar robot (--robot, when planar) and the 3-D robot (--robot, when 3-D)
    robots = {ctx.robot: (ctx.build(), planar_tail_states(ctx))} if ctx.kind == PLANAR else {}
    spatial_robot = ctx.spatial_robot("tail_spatial_robot")
    ctx.say(f"tail: loading (or building) the {spatial_robot} build")
    b3 = ctx.load(spatial_robot)
    robots[spatial_robot] = (b3, spatial_tail_states(b3))
    rounds = int(ctx.cfg["tail_rounds"])
    out["rounds"] = rounds
    todo = [(robot, b, label, st) for robot, (b, states) in robots.items() for label, st in states.items()]
    # the clock alone (an empty function timed alike): the machine's own tail, interleaved with the states
    empty = np.zeros(0)
    todo.append((MACHINE, None, CLOCK_ONLY, (empty, empty, empty)))
    with tempfile.TemporaryDirectory(prefix="zmpg-tail-") as td, pinned_cpu() as cpu:
        calls, blocks = {}, {}
        for robot, b, label, (xp, des, p) in todo:
            # as many calls as the budget allows at this state's median (at least 1000 per round)
            probe = float(np.median(tail_times(b, xp, des, p, 200, Path(td), cpu)))
            calls[robot, label] = int(min(steps, max(1000 * rounds, budget / max(probe, 1e-9)))) // rounds
            blocks[robot, label] = tail_block(probe)
        # the states interleaved round by round: a change of the machine's load hits every state alike
        got: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray]]] = {k: [] for k in calls}
        irq: dict[tuple[str, str], list[float]] = {k: [0.0, 0.0] for k in calls}  # interrupts on the CPU, wall s
        for r in range(rounds):
            for robot, b, label, (xp, des, p) in todo:
                ctx.say(f"tail: round {r + 1}/{rounds}, {robot} {label}, {calls[robot, label]} calls")
                i0, w0 = cpu_interrupts(cpu), time.perf_counter()
                got[robot, label].append(tail_samples(b, xp, des, p, calls[robot, label], Path(td), cpu,
                                                      blocks[robot, label]))
                i1, w1 = cpu_interrupts(cpu), time.perf_counter()
                if i0 is not None and i1 is not None:
                    irq[robot, label][0] += i1 - i0
                    irq[robot, label][1] += w1 - w0
        for robot, b, label, (xp, des, p) in todo:
            t, pre = (np.concatenate(x) for x in zip(*got[robot, label]))
            log = None if b is None else b.unpack("log", np.asarray(b.function("controller")(xp, des, p)[2]).ravel())
            rec = {**_summary(t, pre), "block_calls": blocks[robot, label],
                   "qp_steps": 0.0 if log is None else float(log["qp_steps"][0]), "load_after": list(os.getloadavg()),
                   **_interrupt_share(irq[robot, label], float(np.median(t))),
                   "callgrind_instr_per_call": callgrind_per_call(b, xp, des, p, Path(td)) if use_cg and b else None}
            out.setdefault(robot, {})[label] = rec
        out["pinned_cpu"] = cpu
    out["load_after"] = list(os.getloadavg())
    R["tail"] = out
    ratios = [v["p999_over_median"] for r in robots for v in out[r].values() if v["p999_over_median"]]
    R["tail_p999_over_median"] = max(ratios) if ratios else None
    clean = [v["p999_over_median_unpreempted"] for r in robots for v in out[r].values()]
    R["tail_p999_over_median_unpreempted"] = max(clean) if clean and None not in clean else None
    ctx.notes.append(
        f"tail: per-call times of the compiled controller at fixed states, up to {steps} calls each (at most "
        f"{budget:g} s of calls per state) in a C loop after a "
        f"warm-up, pinned to one CPU, the states interleaved in {rounds} rounds, clock_gettime(CLOCK_MONOTONIC) "
        "around every call; p99.9 and the maximum include preemption by other jobs (load average "
        f"{out['load_before'][0]:.1f} before, {out['load_after'][0]:.1f} after); the *_unpreempted figures keep only "
        f"the calls in blocks (about {TAIL_BLOCK_S * 1e3:g} ms of calls, at most {TAIL_BLOCK}) during which the process "
        "was not switched out (getrusage), the "
        "step's own tail with the interrupts that stay on its CPU; interrupts per second: the pinned CPU's column of "
        "/proc/interrupts over each state's runs, and the share of calls an interrupt at that rate lands in; "
        f"'{MACHINE}, {CLOCK_ONLY}': an empty function timed the same way (the clock and the machine alone)")
