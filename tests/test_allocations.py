"""The standalone C controller makes no heap allocation in its step (issue 31).

The step (``zmpg_controller_step`` and ``zmpg_ctrl_step`` of ``standalone/``) is compiled with
a driver that defines ``malloc``, ``calloc``, ``realloc``, ``free`` and the aligned allocators
(forwarding to glibc's), so that every call made by the controller's code is counted; the
driver counts only while the steps run, at states along pushed runs of a planar and a 3-D
robot (the QP at one bound, at a corner, every limit enabled near the state). A deliberate
allocation inside the counting window first shows that the counter sees one."""

from __future__ import annotations

import platform
import subprocess
from typing import Callable

import numpy as np
import pytest

from zmpguard.codegen.key import compiler_identity
from zmpguard.runtime.params import CONDITIONS, ControllerParams, triple_pole_gains

from helpers import MINI3D

pytestmark = pytest.mark.skipif(platform.system() != "Linux", reason="counts glibc's allocator entry points")

_DRIVER = r"""
#include <stddef.h>
#include <stdio.h>
#include "controller.h"

extern void* __libc_malloc(size_t);
extern void* __libc_calloc(size_t, size_t);
extern void* __libc_realloc(void*, size_t);
extern void __libc_free(void*);
extern void* __libc_memalign(size_t, size_t);
static volatile int counting = 0;  /* volatile: stores around the allocator calls stay */
static long calls = 0;
static void* volatile probe;  /* volatile: the compiler may not drop the probe's malloc/free pair */
void* malloc(size_t n) { calls += counting; return __libc_malloc(n); }
void* calloc(size_t a, size_t b) { calls += counting; return __libc_calloc(a, b); }
void* realloc(void* p, size_t n) { calls += counting; return __libc_realloc(p, n); }
void free(void* p) { calls += counting && p; __libc_free(p); }
void* memalign(size_t a, size_t n) { calls += counting; return __libc_memalign(a, n); }
void* aligned_alloc(size_t a, size_t n) { calls += counting; return __libc_memalign(a, n); }
int posix_memalign(void** out, size_t a, size_t n) {
  calls += counting;
  *out = __libc_memalign(a, n);
  return *out ? 0 : 12;
}

int main(void) {
  static double xp[ZMPG_CTRL_NXP], des[ZMPG_CTRL_NDES], p[ZMPG_CTRL_NP], v[ZMPG_CTRL_N], u[ZMPG_CTRL_N],
      lg[ZMPG_CTRL_NLOG], tau[ZMPG_CTRL_N];
  static zmpg_ctrl c;
  int i, k, n, steps = 0;
  long control;
  if (scanf("%d", &n) != 1) return 2;
  for (i = 0; i < ZMPG_CTRL_NP; ++i) if (scanf("%lf", &p[i]) != 1) return 2;
  for (i = 0; i < ZMPG_CTRL_NDES; ++i) if (scanf("%lf", &des[i]) != 1) return 2;
  if (zmpg_ctrl_init(&c, p) != 0) return 3;
  counting = 1;  /* the counter sees an allocation */
  probe = malloc(64);
  counting = 0;
  control = calls;
  free(probe);
  calls = 0;
  for (k = 0; k < n; ++k) {
    for (i = 0; i < ZMPG_CTRL_NXP; ++i) if (scanf("%lf", &xp[i]) != 1) return 2;
    if (zmpg_ctrl_reset(&c, xp, xp + ZMPG_CTRL_N, xp + 2 * ZMPG_CTRL_N) != 0) return 3;
    counting = 1;
    if (zmpg_controller_step(xp, des, p, v, u, lg) != 0) return 3;
    if (zmpg_ctrl_step(&c, xp, xp + ZMPG_CTRL_N, des, tau) != 0) return 3;
    counting = 0;
    steps += lg[ZMPG_LOG_QP_STEPS] > 0;
  }
  printf("%ld %ld %d\n", control, calls, steps);
  return 0;
}
"""


def _counter(build, tmp_path) -> Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[int, int, int]]:
    """The build's standalone step compiled with the counting driver (once per test): a function
    ``(states, des, p) -> (allocations the counter saw when asked to, allocations in the steps,
    steps with the QP)``."""
    sta = build.path / "standalone"
    src, exe = tmp_path / "count.c", tmp_path / f"count_{build.robot}"
    src.write_text(_DRIVER)
    cc = compiler_identity()
    # -O0: a compiler never adds an allocation, and the generated units compile several times faster
    subprocess.run([*cc.command, "-O0", "-std=c99", f"-I{sta}", "-o", str(exe), str(src), str(sta / "controller.c"),
                    str(sta / "zmpg_controller_gen.c"), "-lm"], check=True, capture_output=True, timeout=600)

    def count(states: np.ndarray, des: np.ndarray, p: np.ndarray) -> tuple[int, int, int]:
        text = " ".join([str(len(states)), *(f"{v:.17g}" for v in np.concatenate([p, des, states.ravel()]))])
        out = subprocess.run([str(exe)], input=text, check=True, capture_output=True, text=True,
                             timeout=120).stdout.split()
        return int(out[0]), int(out[1]), int(out[2])

    return count


def _limits_on(n: int, X: np.ndarray, **kw) -> ControllerParams:
    """every limit enabled, a little outside the run's own range (so that some bind after the push)"""
    q, qd, tau = X[:, :n], X[:, n:2 * n], X[:, 2 * n:]
    KP, KD, KA = triple_pole_gains(7.0, n)
    return ControllerParams(n=n, KP=KP, KD=KD, KA=KA, dt=1e-3, law="nearest", enabled=CONDITIONS,
                            q_lo=q.min(0) - 0.01, q_hi=q.max(0) + 0.01, qd_max=np.abs(qd).max(0) * 0.9 + 0.05,
                            tau_max=np.abs(tau).max(0) * 0.95 + 1.0, v_max=np.full(n, 5e3), **kw)


# on demand: 37 s under load; the CI tier keeps the planar step (the same generated QP and driver code)
@pytest.mark.slow
@pytest.mark.build
def test_spatial_step_makes_no_heap_allocation(build_root, tmp_path):
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.simulate_spatial import SpatialPush, simulate_spatial, spatial_inputs
    from zmpguard.runtime.spatial import pack_spatial_params

    mini = load_build(MINI3D, build_root=build_root)
    r = simulate_spatial(mini, np.zeros(4), 0.6, [SpatialPush(0.2, "chest", (7.0, 4.0, 0.0))])
    _x0, des, p, _ = spatial_inputs(mini, np.zeros(4))
    X = np.hstack([r.q, r.qd, r.tau])[150:600:5]
    count = _counter(mini, tmp_path)
    for params in (p, pack_spatial_params(_limits_on(mini.n, X, y_l=-1.0, y_u=1.0, f_min=10.0, mu=0.8),
                                          MINI3D["support"], 0.005, 0.05)):
        control, calls, qp = count(X, des, params)
        assert control == 1 and calls == 0 and qp > 10, (control, calls, qp)


def test_planar_step_makes_no_heap_allocation(h8, push, tmp_path):
    from zmpguard.runtime.simulate import simulate

    res = simulate(h8, push)
    X = np.hstack([res.q, res.qd, res.tau])[::10]
    des = np.concatenate([res.q[0], np.zeros(3 * h8.n)])
    heel, toe = h8.support
    limited = _limits_on(h8.n, X, y_l=heel + 0.01, y_u=toe - 0.01).pack(h8.param_layout)
    count = _counter(h8, tmp_path)
    for p in (push.params(h8), limited):
        control, calls, qp = count(X, des, p)
        assert control == 1 and calls == 0 and qp > 5, (control, calls, qp)
