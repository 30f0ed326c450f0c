"""Cross-check of the CasADi planar model against Pinocchio on the exported URDF.

Fixed base: M (crba) and n (nonLinearEffects) agree joint by joint (mapped by
name). Floating base (free-flyer root at the identity pose, zero base velocity
and acceleration): the first six entries of rnea are the wrench that holds the
base still, in the root (= world) frame about its origin -- our ground wrench
(n_y, f_x, f_z) -- hence also the ZMP and the CoM (which then counts the foot).

Measured max errors are collected in ``ERRORS`` (printed with ``pytest -s``).
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytestmark = pytest.mark.pinocchio

from random_trees import random_state, random_tree  # noqa: E402
from zmpguard.codegen import RobotDescription, build_model, load_description  # noqa: E402

#: case -> quantity -> (max abs error, max relative error)
ERRORS: dict[str, dict[str, tuple[float, float]]] = {}

CASES = ["single_joint", "humanoid8"] + [f"tree{s}" for s in range(20)]
N_STATES = 20


def _desc(case: str) -> RobotDescription:
    if case.startswith("tree"):
        return RobotDescription.from_dict(random_tree(np.random.default_rng(1000 + int(case[4:])), name=case))
    return load_description(case)


def _record(case: str, what: str, ours: np.ndarray, theirs: np.ndarray) -> tuple[float, float]:
    err = float(np.abs(ours - theirs).max())
    rel = err / max(float(np.abs(theirs).max()), 1e-300)
    old = ERRORS.setdefault(case, {}).get(what, (0.0, 0.0))
    ERRORS[case][what] = (max(old[0], err), max(old[1], rel))
    return err, rel


def _full(M: np.ndarray) -> np.ndarray:
    """crba fills the upper triangle; mirror it."""
    return np.triu(M) + np.triu(M, 1).T


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    lines = ["", "max errors vs Pinocchio (abs / rel):"]
    for case, d in ERRORS.items():
        lines.append(f"  {case:13s} " + "  ".join(f"{k} {a:.1e}/{r:.1e}" for k, (a, r) in d.items()))
    trees = [d for case, d in ERRORS.items() if case.startswith("tree")]
    if trees:
        worst = {k: (max(t[k][0] for t in trees if k in t), max(t[k][1] for t in trees if k in t)) for k in trees[0]}
        lines.append(f"  {'all trees':13s} " + "  ".join(f"{k} {a:.1e}/{r:.1e}" for k, (a, r) in worst.items()))
    print("\n".join(lines))


@pytest.mark.parametrize("case", CASES)
def test_fixed_base_M_and_n(case):
    desc = _desc(case)
    model = build_model(desc)
    pm = pin.buildModelFromXML(desc.to_urdf())
    pd = pm.createData()
    assert pm.nq == pm.nv == desc.n_dof
    np.testing.assert_allclose(pm.gravity.linear, [0, 0, -desc.gravity])
    # Pinocchio orders joints depth-first too, but possibly another child order.
    idx = np.array([pm.joints[pm.getJointId(j)].idx_q for j in desc.joint_names])
    rng = np.random.default_rng(zlib.crc32(case.encode()))
    for _ in range(N_STATES):
        q, qd, _, _ = random_state(rng, desc.n_dof)
        qp, vp = np.zeros(pm.nq), np.zeros(pm.nv)
        qp[idx], vp[idx] = q, qd
        M_pin = _full(pin.crba(pm, pd, qp).copy())[np.ix_(idx, idx)]
        n_pin = pin.nonLinearEffects(pm, pd, qp, vp)[idx]
        M = np.asarray(model.mass_matrix(q))
        n = np.asarray(model.bias(q, qd)).ravel()
        e_M, _ = _record(case, "M", M, M_pin)
        e_n, _ = _record(case, "n", n, n_pin)
        assert e_M <= 1e-10 * (1 + np.abs(M_pin).max())
        assert e_n <= 1e-10 * (1 + np.abs(n_pin).max())


@pytest.mark.parametrize("case", CASES)
def test_floating_base_wrench_zmp_com(case):
    desc = _desc(case)
    model = build_model(desc)
    pm = pin.buildModelFromXML(desc.to_urdf(), pin.JointModelFreeFlyer())
    pd = pm.createData()
    assert pm.nv == desc.n_dof + 6
    assert sum(i.mass for i in pm.inertias) == pytest.approx(desc.total_mass, rel=1e-14)
    idx_q = np.array([pm.joints[pm.getJointId(j)].idx_q for j in desc.joint_names])
    idx_v = np.array([pm.joints[pm.getJointId(j)].idx_v for j in desc.joint_names])
    rng = np.random.default_rng(zlib.crc32(case.encode()) + 1)
    for _ in range(N_STATES):
        q, qd, qdd, _ = random_state(rng, desc.n_dof, scale=0.5)
        qp = pin.neutral(pm)  # base at the identity pose (quaternion w = 1)
        vp, ap = np.zeros(pm.nv), np.zeros(pm.nv)
        qp[idx_q], vp[idx_v], ap[idx_v] = q, qd, qdd
        tau = pin.rnea(pm, pd, qp, vp, ap)
        # Base wrench (f_x, f_y, f_z, n_x, n_y, n_z) in the root frame about its
        # origin, which is the world frame here: the ground's force on the foot.
        f_pin = tau[:6]
        w_pin = np.array([f_pin[4], f_pin[0], f_pin[2]])
        w = np.asarray(model.ground_wrench(q, qd, qdd)).ravel()
        e_w, _ = _record(case, "wrench", w, w_pin)
        assert e_w <= 1e-9 * (1 + np.abs(w_pin).max())
        # Out-of-plane components vanish for a planar robot.
        assert np.abs(f_pin[[1, 3, 5]]).max() <= 1e-9 * (1 + np.abs(w_pin).max())
        # Joint torques agree as well.
        np.testing.assert_allclose(tau[idx_v], np.asarray(model.inverse_dynamics(q, qd, qdd)).ravel(), rtol=1e-9, atol=1e-9)
        r_pin = -w_pin[0] / w_pin[2]
        r = float(model.zmp(q, qd, qdd))
        e_r, _ = _record(case, "zmp", np.array([r]), np.array([r_pin]))
        assert e_r <= 1e-9 * (1 + abs(r_pin))
        c_pin = pin.centerOfMass(pm, pd, qp)
        c = np.asarray(model.com(q)).ravel()
        e_c, _ = _record(case, "com", c, c_pin[[0, 2]])
        assert e_c <= 1e-12 and abs(c_pin[1]) <= 1e-12
