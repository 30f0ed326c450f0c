"""Zero dynamics for a constant ZMP (codegen/zero_dynamics.py), checked against
independent numerics on the model (not against the paper's printed eq. (25)).

:class:`CasadiBuild` is the ``Build`` API over the CasADi functions (no C), to compare the
compiled build with.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from helpers import SINGLE_JOINT

from zmpguard.codegen.functions import export_functions, rollout_names
from zmpguard.codegen.model import build_model
from zmpguard.codegen.zero_dynamics import ROLLOUTS, zero_dynamics_functions
from helpers import flat, make_build, qdd_by_brentq, zmp_numeric

M1, M2, L, G = SINGLE_JOINT.m1, SINGLE_JOINT.m2, SINGLE_JOINT.l, SINGLE_JOINT.g


def _flat(x):
    """A casadi DM (or array) as a flat float64 NumPy array."""
    return np.array(x, dtype=float).ravel()


class CasadiBuild:
    """The ``Build`` API over the CasADi functions of ``export_functions`` (no C)."""

    def __init__(self, robot: str) -> None:
        self.model = build_model(robot)
        self.functions = export_functions(self.model)
        self.n = self.model.n
        self.joint_names = self.model.joint_names
        self.point_names = self.model.point_names
        self.description = self.model.description.to_dict()
        self.support = tuple(self.model.description.support)
        self.segments: list = []
        self.manifest: dict = {}

    def function(self, name: str):  # -> array for one output, tuple for several
        f = self.functions[name]

        def call(*args: Any) -> tuple[np.ndarray, ...]:
            out = f(*args)
            out = out if isinstance(out, (tuple, list)) else [out]
            res = []
            for o in out:  # as the loader: 1-column outputs 1-D, one output bare
                full = np.asarray(o, dtype=float)
                res.append(full[:, 0] if full.ndim == 2 and full.shape[1] == 1 else full)
            return res[0] if len(res) == 1 else tuple(res)

        return call

    def rollout(self, name: str, x0: np.ndarray, p: np.ndarray, n_steps: int, stride: int = 1,
                n_threads: int = 2) -> np.ndarray:
        step = self.functions[name].map(x0.shape[1])
        B = x0.shape[1]
        P = np.repeat(np.asarray(p, float).reshape(-1, 1), B, axis=1)
        out = np.empty((x0.shape[0], n_steps // stride + 1, B))
        x = np.asarray(x0, float)
        out[:, 0] = x
        for k in range(1, n_steps + 1):
            x = np.asarray(step(x, P))
            if k % stride == 0:
                out[:, k // stride] = x
        # As the C loop: a member that turned non-finite is NaN from then on.
        bad = np.cumsum(~np.isfinite(out).all(axis=0), axis=0) > 0
        out[:, bad] = np.nan
        return out


@functools.lru_cache(maxsize=None)
def _model(robot: str):
    return build_model(robot)


@functools.lru_cache(maxsize=None)
def _zd(robot: str):
    return zero_dynamics_functions(_model(robot))


# ---------------------------------------------------------------------------- tests
def test_rollouts_registered() -> None:
    assert ROLLOUTS == ("zd_step", "zd_switched_step")
    assert rollout_names() == ["zd_step", "zd_switched_step"]
    f = _zd("single_joint")
    for name in ROLLOUTS:
        assert f[name].n_in() == 2 and f[name].n_out() == 1
        assert f[name].size_in(0) == (2, 1) and f[name].size_out(0) == (2, 1)
    assert f["zd_step"].size_in(1) == (2, 1)
    assert f["zd_switched_step"].size_in(1) == (4, 1)
    assert {"zd_accel", "zd_jacobian", "zd_denominator"} <= set(_zd("humanoid8"))


@pytest.mark.parametrize("rstar", [-0.1, 0.0, 0.1, 0.2])
@pytest.mark.parametrize("q,qd", [(0.0, 0.0), (0.3, 0.5), (-0.7, -2.0), (1.2, 1.0)])
def test_accel_matches_brentq(rstar: float, q: float, qd: float) -> None:
    qdd = float(_zd("single_joint")["zd_accel"]([q], [qd], rstar))
    ref = qdd_by_brentq(q, qd, rstar)
    assert qdd == pytest.approx(ref, rel=1e-9, abs=1e-9)
    assert zmp_numeric(q, qd, qdd) == pytest.approx(rstar, abs=1e-12)


def test_accel_hand_derivation() -> None:
    """Own derivation from Newton-Euler for the point mass (eq. (25) corrected):
    q'' = (m2 g l sin q - r*((m1+m2) g - m2 l cos q q'^2)) / (m2 l^2 - m2 l r* sin q)."""
    q, qd, r = 0.4, -1.3, -0.1
    ref = (M2 * G * L * math.sin(q) - r * ((M1 + M2) * G - M2 * L * math.cos(q) * qd**2)) / (
        M2 * L**2 - M2 * L * r * math.sin(q))
    assert float(_zd("single_joint")["zd_accel"]([q], [qd], r)) == pytest.approx(ref, rel=1e-12)


def test_denominator_single_joint() -> None:
    """c1 = dc/dq'' is +-(m2 l^2 - m2 l r* sin q): no zero for |r*| < l."""
    f = _zd("single_joint")["zd_denominator"]
    for q in np.linspace(-math.pi, math.pi, 13):
        for r in (-0.1, 0.1, 0.3):
            c1, c1sq = f([q], r)
            assert abs(float(c1)) == pytest.approx(abs(M2 * L**2 - M2 * L * r * math.sin(q)), rel=1e-12)
            assert float(c1sq) == pytest.approx(float(c1) ** 2, rel=1e-12)
    # r* = l: vanishes at q = pi/2 (the singular posture exists only beyond the link length)
    c1, _ = f([math.pi / 2], L)
    assert abs(float(c1)) < 1e-12


def test_multi_joint_projection_holds_zmp() -> None:
    """n > 1: zd_accel keeps r = r*, is the minimum-norm such q'' and projects a nominal."""
    m = _model("humanoid8")
    f = _zd("humanoid8")
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-0.3, 0.3, m.n)
        qd = rng.uniform(-0.5, 0.5, m.n)
        r = float(rng.uniform(0.0, 0.3))
        qdd = _flat(f["zd_accel"](q, qd, r))
        assert float(m.zmp(q, qd, qdd)) == pytest.approx(r, abs=1e-10)
        c1, _ = f["zd_denominator"](q, r)
        c1 = _flat(c1)
        # minimum norm: q'' is parallel to c1
        assert np.linalg.norm(qdd - c1 * (c1 @ qdd) / (c1 @ c1)) < 1e-9 * max(1.0, np.linalg.norm(qdd))
        nom = rng.normal(size=m.n)
        qn = _flat(f["zd_accel_nominal"](q, qd, r, nom))
        assert float(m.zmp(q, qd, qn)) == pytest.approx(r, abs=1e-10)
        # nearest to nominal: the correction is along c1
        d = qn - nom
        assert np.linalg.norm(d - c1 * (c1 @ d) / (c1 @ c1)) < 1e-9 * max(1.0, np.linalg.norm(d))


def test_jacobian_matches_finite_differences() -> None:
    f = _zd("humanoid8")
    rng = np.random.default_rng(7)
    n = 8
    q, qd, r = rng.uniform(-0.2, 0.2, n), rng.uniform(-0.3, 0.3, n), 0.15
    J = np.asarray(f["zd_jacobian"](q, qd, r))
    h = 1e-6
    x = np.r_[q, qd]
    fd = np.empty((2 * n, 2 * n))
    for k in range(2 * n):
        e = np.zeros(2 * n)
        e[k] = h
        fp = np.r_[(x + e)[n:], _flat(f["zd_accel"]((x + e)[:n], (x + e)[n:], r))]
        fm = np.r_[(x - e)[n:], _flat(f["zd_accel"]((x - e)[:n], (x - e)[n:], r))]
        fd[:, k] = (fp - fm) / (2 * h)
    assert np.allclose(J, fd, rtol=1e-5, atol=1e-5)


def test_switched_step_selects_mode() -> None:
    f = _zd("single_joint")
    dt = 1e-3
    for x in ([-0.2, 0.3], [0.2, -0.3], [0.0, 0.0]):
        r = -0.1 if x[0] < 0.0 else 0.1
        a = _flat(f["zd_switched_step"](x, [-0.1, 0.1, 0.0, dt]))
        b = _flat(f["zd_step"](x, [r, dt]))
        assert np.array_equal(a, b)


def _rhs(r: float):
    def rhs(_t: float, x: np.ndarray) -> list[float]:
        return [x[1], qdd_by_brentq(x[0], x[1], r)]

    return rhs


@pytest.mark.heavy
def test_batch_rollout_matches_solve_ivp() -> None:
    """1000 initial conditions x 2000 RK4 steps (dt = 1 ms) through the build's rollout;
    a few trajectories against solve_ivp on the brentq-solved model ZMP."""
    build = make_build("single_joint")
    rng = np.random.default_rng(11)
    B, N, dt, r = 1000, 2000, 1e-3, -0.1
    x0 = np.vstack([rng.uniform(-0.5, 0.5, B), rng.uniform(-1.0, 1.0, B)])
    X = np.asarray(build.rollout("zd_step", np.asfortranarray(x0), np.array([r, dt]), N, stride=10, n_threads=2))
    assert X.shape == (2, N // 10 + 1, B)
    assert np.array_equal(X[:, 0], x0)
    t_eval = np.arange(X.shape[1]) * 10 * dt
    for b in (0, 1, 500, 999):
        fallen = lambda _t, x: abs(x[0]) - 2.0  # noqa: E731  (stop once the link is far below the ground)
        fallen.terminal = True
        sol = solve_ivp(_rhs(r), (0.0, N * dt), x0[:, b], method="DOP853", rtol=1e-11, atol=1e-11,
                        t_eval=t_eval, events=fallen)
        m = sol.y.shape[1]
        assert m > 20
        assert np.max(np.abs(X[:, :m, b] - sol.y)) < 1e-6


def test_casadi_stand_in_matches_build() -> None:
    """The CasADi stand-in and the loaded build agree (identical when the loader is absent)."""
    build = make_build("single_joint")
    ref = CasadiBuild("single_joint")
    x0 = np.array([[0.1, -0.2, 0.0], [0.0, 0.5, -1.0]])
    for name, p in (("zd_step", [0.1, 1e-3]), ("zd_switched_step", [-0.1, 0.1, 0.0, 1e-3])):
        a = np.asarray(build.rollout(name, np.asfortranarray(x0), np.array(p), 300, stride=3))
        b = ref.rollout(name, x0, np.array(p), 300, stride=3)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12)
    qdd = build.function("zd_accel")(np.array([0.3]), np.array([0.5]), np.array([-0.1]))
    assert float(flat(qdd)[0]) == pytest.approx(qdd_by_brentq(0.3, 0.5, -0.1), rel=1e-10)
    assert isinstance(ca.Function, type)
