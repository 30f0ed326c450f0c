"""Tests of the symbolic planar model against independent derivations.

Eq. (24) (single-joint ZMP), statics (ZMP = CoM x at rest), M symmetric positive
definite, the exact derivatives a, b, v(u) against central finite differences,
forward/inverse dynamics, energy conservation of the passive plant and point
Jacobians. Random planar trees come from ``random_trees``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from helpers import SINGLE_JOINT
from random_trees import random_state, random_tree
from zmpguard.codegen import RobotDescription, build_model, load_description

ROBOTS = ["single_joint", "humanoid8"]
TREE_SEEDS = list(range(6))


def _np(x) -> np.ndarray:
    return np.asarray(x, dtype=float).reshape(-1)


@pytest.fixture(scope="module", params=ROBOTS + [f"tree{s}" for s in TREE_SEEDS])
def model(request):
    name = request.param
    if name.startswith("tree"):
        seed = int(name[4:])
        desc = RobotDescription.from_dict(random_tree(np.random.default_rng(100 + seed)))
        return build_model(desc)
    return build_model(name)


def test_single_joint_zmp_is_eq_24():
    m = build_model("single_joint")
    m1, m2, l, g = SINGLE_JOINT.m1, SINGLE_JOINT.m2, SINGLE_JOINT.l, SINGLE_JOINT.g
    rng = np.random.default_rng(0)
    for _ in range(200):
        al, ald, aldd = rng.uniform(-1.2, 1.2), rng.uniform(-3, 3), rng.uniform(-10, 10)
        den = (m1 + m2) * g - m2 * l * (np.cos(al) * ald**2 + np.sin(al) * aldd)
        if abs(den) < 0.5:  # keep away from f_z = 0 where r is ill-conditioned
            continue
        expected = (m2 * g * l * np.sin(al) - m2 * l**2 * aldd) / den
        r = float(m.zmp([al], [ald], [aldd]))
        assert r == pytest.approx(expected, rel=1e-12, abs=1e-14)


def test_single_joint_wrench_components():
    # f_z at rest is the total weight, f_x = 0, n_y = -m2 g l sin(alpha).
    m = build_model("single_joint")
    w = _np(m.ground_wrench([0.3], [0.0], [0.0]))
    sj = SINGLE_JOINT
    assert w[2] == pytest.approx((sj.m1 + sj.m2) * sj.g, rel=1e-14)
    assert w[1] == pytest.approx(0.0, abs=1e-14)
    assert w[0] == pytest.approx(-sj.m2 * sj.g * sj.l * np.sin(0.3), rel=1e-13)


def test_static_zmp_is_com_x(model):
    rng = np.random.default_rng(1)
    n = model.n
    z = np.zeros(n)
    for _ in range(30):
        q = rng.uniform(-1.5, 1.5, n)
        r = float(model.zmp(q, z, z))
        cx = float(_np(model.com(q))[0])
        assert r == pytest.approx(cx, rel=1e-10, abs=1e-12)


def test_static_wrench_is_weight(model):
    desc = model.description
    rng = np.random.default_rng(11)
    q = rng.uniform(-1, 1, model.n)
    w = _np(model.ground_wrench(q, np.zeros(model.n), np.zeros(model.n)))
    assert w[2] == pytest.approx(desc.total_mass * desc.gravity, rel=1e-12)
    assert w[1] == pytest.approx(0.0, abs=1e-10)


def test_mass_matrix_spd(model):
    rng = np.random.default_rng(2)
    for _ in range(30):
        q = rng.uniform(-np.pi, np.pi, model.n)
        M = np.asarray(model.mass_matrix(q))
        assert M.shape == (model.n, model.n)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_mass_matrix_matches_inverse_dynamics_columns(model):
    # M e_k = tau(q, 0, e_k) - tau(q, 0, 0): an independent read of the affine map.
    rng = np.random.default_rng(3)
    n = model.n
    q = rng.uniform(-1, 1, n)
    z = np.zeros(n)
    M = np.asarray(model.mass_matrix(q))
    t0 = _np(model.inverse_dynamics(q, z, z))
    for k in range(n):
        e = np.zeros(n)
        e[k] = 1.0
        np.testing.assert_allclose(_np(model.inverse_dynamics(q, z, e)) - t0, M[:, k], rtol=1e-10, atol=1e-10)
    # and n(q, qd) = tau(q, qd, 0)
    qd = rng.uniform(-2, 2, n)
    np.testing.assert_allclose(_np(model.bias(q, qd)), _np(model.inverse_dynamics(q, qd, z)), rtol=1e-12, atol=1e-12)


def test_zmp_gradients_vs_finite_differences(model):
    rng = np.random.default_rng(4)
    n = model.n
    h = 1e-6
    for _ in range(10):
        q, qd, qdd, u = random_state(rng, n, scale=0.5)
        a, b = model.zmp_gradients(q, qd, qdd)
        a, b = _np(a), float(b)
        # a = dr/dqdd
        a_fd = np.array(
            [
                (float(model.zmp(q, qd, qdd + h * e)) - float(model.zmp(q, qd, qdd - h * e))) / (2 * h)
                for e in np.eye(n)
            ]
        )
        np.testing.assert_allclose(a, a_fd, rtol=1e-6, atol=1e-7)
        # r' along (qd, qdd, u) = a^T u - b
        rp = float(model.zmp(q + h * qd, qd + h * qdd, qdd + h * u))
        rm = float(model.zmp(q - h * qd, qd - h * qdd, qdd - h * u))
        rdot_fd = (rp - rm) / (2 * h)
        assert a @ u - b == pytest.approx(rdot_fd, rel=1e-6, abs=1e-6)


def test_v_of_u_vs_finite_differences(model):
    rng = np.random.default_rng(5)
    n = model.n
    h = 1e-6
    K = np.asarray(model.description.motor_K)
    for _ in range(10):
        q, qd, qdd, u = random_state(rng, n, scale=0.5)
        v = _np(model.v_of_u(q, qd, qdd, u))
        tp = _np(model.inverse_dynamics(q + h * qd, qd + h * qdd, qdd + h * u))
        tm = _np(model.inverse_dynamics(q - h * qd, qd - h * qdd, qdd - h * u))
        tau = _np(model.inverse_dynamics(q, qd, qdd))
        v_fd = (tp - tm) / (2 * h) + K * tau
        np.testing.assert_allclose(v, v_fd, rtol=1e-6, atol=1e-5 * (1 + np.abs(v_fd).max()))


def _plant_step(model):
    """RK4 step of the motor plant x = (q, qd, tau), tau' = v - K tau, v held."""
    n = model.n
    x = ca.SX.sym("x", 3 * n)
    v = ca.SX.sym("v", n)
    h = ca.SX.sym("h")
    K = ca.DM(model.description.motor_K)

    def f(x):
        q, qd, tau = x[:n], x[n : 2 * n], x[2 * n :]
        return ca.vertcat(qd, model.forward_dynamics(q, qd, tau), v - K * tau)

    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return ca.Function("step", [x, v, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def test_plant_with_v_of_u_has_jerk_u(model):
    rng = np.random.default_rng(6)
    n = model.n
    step = _plant_step(model)
    # Small h: the motor pole K ~ 100 1/s makes the O((K h)^2) FD error dominate.
    h = 2e-6
    for _ in range(3):
        q, qd, qdd, u = random_state(rng, n, scale=0.5)
        tau = _np(model.inverse_dynamics(q, qd, qdd))
        v = _np(model.v_of_u(q, qd, qdd, u))
        x0 = np.concatenate([q, qd, tau])

        def qdd_at(hh):
            x = _np(step(x0, v, hh))
            return _np(model.forward_dynamics(x[:n], x[n : 2 * n], x[2 * n :]))

        jerk = (qdd_at(h) - qdd_at(-h)) / (2 * h)
        np.testing.assert_allclose(jerk, u, rtol=1e-5, atol=1e-5 * (1 + np.abs(u).max()))


def test_forward_dynamics_inverts_inverse_dynamics(model):
    rng = np.random.default_rng(7)
    n = model.n
    for _ in range(20):
        q, qd, qdd, _ = random_state(rng, n)
        tau = _np(model.inverse_dynamics(q, qd, qdd))
        back = _np(model.forward_dynamics(q, qd, tau))
        np.testing.assert_allclose(back, qdd, rtol=1e-9, atol=1e-9)


def test_forward_dynamics_matches_dense_solve(model):
    rng = np.random.default_rng(8)
    n = model.n
    q, qd, _, _ = random_state(rng, n)
    tau = rng.normal(size=n)
    M = np.asarray(model.mass_matrix(q))
    nb = _np(model.bias(q, qd))
    np.testing.assert_allclose(_np(model.forward_dynamics(q, qd, tau)), np.linalg.solve(M, tau - nb), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "source",
    ["humanoid8", "single_joint", "tree3", "tree4"],
)
def test_passive_energy_conservation(source):
    if source.startswith("tree"):
        desc = RobotDescription.from_dict(random_tree(np.random.default_rng(100 + int(source[4:])), n_joints=5))
    else:
        desc = load_description(source)
    model = build_model(desc)
    n = model.n
    x = ca.SX.sym("x", 2 * n)
    dt = 2.5e-4

    def f(x):
        return ca.vertcat(x[n:], model.forward_dynamics(x[:n], x[n:], ca.DM.zeros(n)))

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    step = ca.Function("step", [x], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    steps = int(round(1.0 / dt))
    traj = np.asarray(step.mapaccum(steps)(np.concatenate([np.full(n, 0.2), np.full(n, 0.5)])))
    xs = np.hstack([np.concatenate([np.full(n, 0.2), np.full(n, 0.5)])[:, None], traj])
    T, V = model.energy.map(xs.shape[1])(xs[:n], xs[n:])
    E = np.asarray(T).ravel() + np.asarray(V).ravel()
    # Scale: the energy that is exchanged (kinetic) plus the potential level.
    scale = abs(E[0]) + np.asarray(T).max()
    drift = np.abs(E - E[0]).max() / scale
    assert np.asarray(T).max() > 0.01 * scale  # it actually moved
    assert drift < 1e-6, drift


def test_point_jacobians_vs_finite_differences(model):
    rng = np.random.default_rng(9)
    n = model.n
    h = 1e-6
    q = rng.uniform(-1, 1, n)
    for name in model.description.point_names():
        J = np.asarray(model.point_jacobian(name)(q))
        J_fd = np.column_stack(
            [(_np(model.point(name)(q + h * e)) - _np(model.point(name)(q - h * e))) / (2 * h) for e in np.eye(n)]
        )
        np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-8)


def test_points_at_zero_pose_humanoid():
    m = build_model("humanoid8")
    z = np.zeros(8)
    # Upright: the head sits above the ankle at 0.074 + 0.4674 + 0.4655 + 0.8931.
    np.testing.assert_allclose(_np(m.point("head")(z)), [0.07, 0.074 + 0.4674 + 0.4655 + 0.8931], atol=1e-12)
    # A positive stance-ankle angle leans the body forward (+x).
    q = z.copy()
    q[0] = 0.1
    assert _np(m.point("head")(q))[0] > 0.07
    # points(q) lists named points then joint origins.
    P = np.asarray(m.points(z))
    assert P.shape == (2, len(m.point_names))
    assert m.point_names[-8:] == [f"joint:{j}" for j in m.joint_names]
