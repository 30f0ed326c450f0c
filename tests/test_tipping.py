"""The pivot bound on a welded foot's tipping (:mod:`zmpguard.runtime.running.tipping`), on arrays (no build).

Oracles: the continuous pivot under a constant moment and under an impulse followed by a constant restoring
moment (closed forms the Euler pivot must not fall below and must stay near), the parallel-axis theorem on
humanoid8's foot, the compiled CoM for the description's kinematics, and MuJoCo's joint-space inertia of the
free foot (its foot joints and the robot's) for the articulated inertia about an edge.
"""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.codegen import load_description
from zmpguard.runtime.running.tipping import FLAT_LIFT, edge_inertias, link_frames, pivot_inertia, pivot_lift, tips_at

HEEL, TOE, DT = 0.0, 0.3, 1e-3
L = TOE - HEEL


def test_edge_inertias_are_the_foot_links_own_about_each_edge():
    desc = load_description("humanoid8").to_dict()
    foot = desc["links"][0]
    i_heel, i_toe = edge_inertias(desc, HEEL, TOE)
    cx, cz = foot["com"]
    # parallel axes: the inertia about the CoM plus m d^2
    assert i_heel == pytest.approx(foot["inertia"] + foot["mass"] * (cx**2 + cz**2), rel=1e-12)
    assert i_toe == pytest.approx(foot["inertia"] + foot["mass"] * ((TOE - cx) ** 2 + cz**2), rel=1e-12)
    assert 0.04 < i_heel < i_toe < 0.06  # humanoid8: 1.1 kg, CoM 0.14 m from the heel


def test_a_constant_moment_beyond_the_toe_lifts_the_heel_no_less_than_the_continuous_pivot():
    # the ZMP 5 mm beyond the toe at 700 N for 20 ms: theta = m t^2 / (2 I) continuous, the bound above it
    inert = (0.05, 0.05)
    n = 20
    zmp = np.r_[np.full(n, TOE + 5e-3), np.full(200, 0.15)]
    fz = np.full(len(zmp), 700.0)
    lift = pivot_lift(zmp, fz, HEEL, TOE, DT, inert)
    m = 700.0 * 5e-3
    exact = L * m * (n * DT) ** 2 / (2 * inert[1])
    assert exact <= lift[n - 1] <= exact * (1 + 2.0 / n)  # semi-implicit Euler: k (k + 1) / 2 against k^2 / 2
    assert lift[n - 1] > FLAT_LIFT  # millimetres: a tip
    t_tip, peak = tips_at(np.arange(len(zmp)) * DT, zmp, fz, HEEL, TOE, DT, inert)
    k = int(np.ceil((np.sqrt(1 + 8 * FLAT_LIFT * inert[1] / (L * m * DT**2)) - 1) / 2)) - 1  # first Euler k >= tol
    assert t_tip == pytest.approx(k * DT) and peak >= lift[n - 1]
    assert lift[-1] == 0.0  # the restoring moment brought the heel back down


def test_one_sample_after_a_push_lifts_the_heel_by_microns():
    # humanoid8's leaning push of 78 N s: 2.8 mm beyond the toe at 577 N for the one sample, then 10 cm inside
    inert = edge_inertias(load_description("humanoid8").to_dict(), HEEL, TOE)
    zmp = np.r_[0.246, TOE + 2.78e-3, np.full(50, 0.2)]
    fz = np.r_[746.0, 577.0, np.full(50, 640.0)]
    lift = pivot_lift(zmp, fz, HEEL, TOE, DT, inert)
    # continuous oracle: the angular impulse H = m dt, then the restoring moment r stops the pivot after
    # w^2 I / (2 r) more: theta = m dt^2 / (2 I) + H^2 / (2 I r)
    m, r = 577.0 * 2.78e-3, 640.0 * (TOE - 0.2)
    exact = L * (m * DT**2 / (2 * inert[1]) + (m * DT) ** 2 / (2 * inert[1] * r))
    assert exact <= lift.max() <= 3 * exact
    assert lift.max() < 0.02 * FLAT_LIFT
    assert tips_at(np.arange(len(zmp)) * DT, zmp, fz, HEEL, TOE, DT, inert)[0] is None
    assert lift[-1] == 0.0


def test_behind_the_heel_lifts_the_toe_and_unjudged_steps_reset_the_pivot():
    inert = (0.05, 0.05)
    zmp = np.r_[np.full(30, HEEL - 5e-3), np.full(30, HEEL - 5e-3)]
    fz = np.full(60, 700.0)
    judged = np.r_[np.ones(15, bool), np.zeros(30, bool), np.ones(15, bool)]
    lift = pivot_lift(zmp, fz, HEEL, TOE, DT, inert, judged)
    full = pivot_lift(zmp, fz, HEEL, TOE, DT, inert)
    assert lift[14] == pytest.approx(full[14]) and np.all(lift[15:45] == 0.0)
    assert lift[-1] == pytest.approx(full[14])  # the second judged stretch starts from a flat foot
    assert full[-1] > lift.max()
    # a foot without load is not pivoted here (it lifts off: its own verdict)
    assert pivot_lift(zmp, np.full(60, -1.0), HEEL, TOE, DT, inert).max() == 0.0


@pytest.fixture(scope="module")
def h8_symbolic():
    """humanoid8's symbolic model as a build-like object (``description``, ``function``): no compile."""
    from types import SimpleNamespace

    from zmpguard.codegen import build_model

    desc = load_description("humanoid8")
    model = build_model(desc)
    return SimpleNamespace(description=desc.to_dict(), function=lambda name: getattr(model, name), model=model,
                           n=desc.n_dof, joint_names=[lk.joint.name for lk in desc.links[1:]])


def test_link_frames_are_the_models_kinematics(h8_symbolic):
    b = h8_symbolic
    m = np.array([lk["mass"] for lk in b.description["links"]])
    for q in np.random.default_rng(0).uniform(-1.0, 1.0, (5, b.n)):
        _, com = link_frames(b.description, q)
        np.testing.assert_allclose((m[:, None] * com).sum(0) / m.sum(), np.asarray(b.model.com(q), float).ravel()[:2],
                                   rtol=0, atol=1e-12)


@pytest.mark.mujoco
def test_pivot_inertia_is_mujocos_articulated_inertia_about_the_edge(h8_symbolic):
    """MuJoCo's model has the foot free (slide x, slide z, hinge about the heel): the pivot about a sole
    point ``e`` is the foot velocity ``(0, e w, w)``; with the joints free its inertia is
    ``1 / [(G^T M G)^-1]_00``, ``M`` MuJoCo's full joint-space inertia."""
    mujoco = pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.mjcf import FOOT_JOINTS, to_mjcf

    b = h8_symbolic
    m = mujoco.MjModel.from_xml_string(to_mjcf(b.description))
    d = mujoco.MjData(m)
    qadr = [m.joint(j).qposadr[0] for j in b.joint_names]
    vadr = [m.joint(j).dofadr[0] for j in b.joint_names]
    fv = [m.joint(j).dofadr[0] for j in FOOT_JOINTS]
    full = np.zeros((m.nv, m.nv))
    i_heel, i_toe = edge_inertias(b.description, HEEL, TOE)
    for q in np.random.default_rng(1).uniform(-0.6, 0.6, (4, b.n)):
        d.qpos[:] = 0.0
        d.qpos[qadr] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        for e, lower in ((HEEL, i_heel), (TOE, i_toe)):
            G = np.zeros((m.nv, 1 + b.n))
            G[fv[1], 0], G[fv[2], 0] = e, 1.0
            G[vadr, 1 + np.arange(b.n)] = 1.0
            ref = 1.0 / np.linalg.inv(G.T @ full @ G)[0, 0]
            ia = pivot_inertia(b, q, e)
            assert ia == pytest.approx(ref, rel=1e-9)
            assert ia > lower  # the foot's own inertia is a lower bound (articulated-body recursion)
