"""The double-support model and the touchdown impact (codegen/double_support.py) against oracles.

* Constraint forces and accelerations: Pinocchio's own constrained dynamics (its crba,
  nonLinearEffects, frame Jacobians and classical accelerations of the sole's heel and toe
  frames, solved as the KKT system), on the exported URDF, with Baumgarte off.
* Touchdown: Pinocchio's ``impulseDynamics`` (plastic, restitution 0); the sole at rest after
  it, the energy lost >= 0 and equal to the closed form of Gauss' principle; the generalised
  momentum conserved along every motion that leaves the sole still; the stance foot's impulse
  from the change of the whole body's linear momentum (Pinocchio's centre-of-mass velocity).
* A static closed chain: the vertical forces on both feet add up to the weight, and the
  moments about the origin to the weight's.
"""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.codegen import build_model, load_description
from zmpguard.codegen.double_support import double_support_functions, resolve_swing_foot
from zmpguard.runtime.errors import DescriptionError

pin = pytest.importorskip("pinocchio")
pytestmark = pytest.mark.pinocchio


@pytest.fixture(scope="module")
def h8ds():
    desc = load_description("humanoid8")
    model = build_model(desc)
    foot = resolve_swing_foot(desc)
    return desc, model, foot, double_support_functions(model, foot)


def _np(x):
    return np.asarray(x, float).ravel()


def _pin_model(desc, foot):
    pm = pin.buildModelFromXML(desc.to_urdf())
    fid = pm.getFrameId(foot.link)
    fr = pm.frames[fid]
    pts = dict(next(lk for lk in desc.links if lk.name == foot.link).points)
    ids = []
    for name in (foot.heel, foot.toe):
        x, z = pts[name]
        place = fr.placement * pin.SE3(np.eye(3), np.array([x, 0.0, z]))
        ids.append(pm.addFrame(pin.Frame(f"sole_{name}", fr.parentJoint, fid, place, pin.FrameType.OP_FRAME)))
    idx = np.array([pm.joints[pm.getJointId(j)].idx_q for j in desc.joint_names])
    return pm, pm.createData(), ids, idx


def _pin_constraint(pm, pd, ids, qp, vp):
    """J (3 x nv) of (x_heel, z_heel, z_toe) and the classical acceleration drift J' v."""
    pin.computeJointJacobians(pm, pd, qp)
    pin.forwardKinematics(pm, pd, qp, vp, np.zeros(pm.nv))
    pin.updateFramePlacements(pm, pd)
    rows, drift = [], []
    for fid, comps in ((ids[0], (0, 2)), (ids[1], (2,))):
        Jf = pin.getFrameJacobian(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        a = pin.getFrameClassicalAcceleration(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
        for c in comps:
            rows.append(Jf[c])
            drift.append(a[c])
    return np.array(rows), np.array(drift)


def test_resolve_swing_foot_defaults_and_errors(h8ds):
    desc, _, foot, _ = h8ds
    assert foot.link == "swing_foot" and (foot.heel, foot.toe) == ("swing_heel", "swing_toe")
    assert foot.dependent == ("swing_hip", "swing_knee", "swing_ankle")
    with pytest.raises(DescriptionError, match="backup.foot"):
        resolve_swing_foot(desc, "stance_foot")
    with pytest.raises(DescriptionError, match="no point"):
        resolve_swing_foot(desc, {"link": "swing_foot", "heel": "nope", "toe": "swing_toe"})
    with pytest.raises(DescriptionError, match="must run along"):
        resolve_swing_foot(desc, {"link": "forearm", "heel": "hand", "toe": "hand"})
    with pytest.raises(DescriptionError, match="0 leaf links end in 'foot'"):
        resolve_swing_foot(load_description("single_joint"))


def test_sole_and_constrained_dynamics_match_pinocchio(h8ds):
    desc, model, foot, F = h8ds
    pm, pd, ids, idx = _pin_model(desc, foot)
    rng = np.random.default_rng(3)
    n = desc.n_dof
    for _ in range(12):
        q = rng.uniform(-0.6, 0.6, n)
        qd = rng.uniform(-2, 2, n)
        tau = rng.uniform(-80, 80, n)
        qp, vp = np.zeros(pm.nq), np.zeros(pm.nv)
        qp[idx], vp[idx] = q, qd
        phi, J = F["sole"](q)
        Jp, drift = _pin_constraint(pm, pd, ids, qp, vp)
        np.testing.assert_allclose(np.asarray(J), Jp[:, idx], atol=1e-12)
        heel = pd.oMf[ids[0]].translation
        np.testing.assert_allclose(_np(phi), [heel[0], heel[2], pd.oMf[ids[1]].translation[2]], atol=1e-12)
        # Pinocchio's constrained dynamics: [M -J^T; J 0] [a; lam] = [tau - nle; -J'v]
        M = pin.crba(pm, pd, qp)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(pm, pd, qp, vp)
        Jv = Jp[:, idx]
        tp = np.zeros(pm.nv)
        tp[idx] = tau
        K = np.block([[M, -Jp.T], [Jp, np.zeros((3, 3))]])
        sol = np.linalg.solve(K, np.r_[tp - nle, -drift])
        qdd, lam = F["ds_dynamics"](q, qd, tau, _np(phi), 0.0)
        np.testing.assert_allclose(_np(qdd), sol[:pm.nv][idx], rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(_np(lam), sol[pm.nv:], rtol=1e-8, atol=1e-7)
        assert Jv.shape == (3, n)


def test_static_closed_chain_carries_the_weight(h8ds):
    desc, model, foot, F = h8ds
    n = desc.n_dof
    q = np.array([0.15, -0.2, 0.1, 0.2, 0.4, -0.3, -0.3, -0.5])
    tau = np.random.default_rng(1).uniform(-50, 50, n) + _np(model.bias(q, np.zeros(n)))
    qdd, lam = F["ds_dynamics"](q, np.zeros(n), tau, _np(F["sole"](q)[0]), 0.0)
    ws, wsw, wt = (_np(w) for w in F["ds_wrenches"](q, np.zeros(n), qdd, lam))
    np.testing.assert_allclose(ws + wsw, wt, atol=1e-9)
    # at rest the whole ground wrench is the weight plus the momentum rate of q''
    c = _np(model.com(q))
    wrest = _np(model.ground_wrench(q, np.zeros(n), np.zeros(n)))
    np.testing.assert_allclose(wrest[2], desc.total_mass * desc.gravity, rtol=1e-12)
    np.testing.assert_allclose(-wrest[0] / wrest[2], c[0], atol=1e-12)
    # the sole's wrench is its forces: f_x, and f_zh + f_zt vertical
    assert wsw[1] == pytest.approx(float(lam[0])) and wsw[2] == pytest.approx(float(lam[1] + lam[2]))


def test_touchdown_matches_pinocchio_impulse_dynamics(h8ds):
    desc, model, foot, F = h8ds
    pm, pd, ids, idx = _pin_model(desc, foot)
    rng = np.random.default_rng(5)
    n = desc.n_dof
    for _ in range(10):
        q = rng.uniform(-0.6, 0.6, n)
        qd = rng.uniform(-2, 2, n)
        qp, vp = np.zeros(pm.nq), np.zeros(pm.nv)
        qp[idx], vp[idx] = q, qd
        Jp, _ = _pin_constraint(pm, pd, ids, qp, vp)
        v_pin = pin.impulseDynamics(pm, pd, qp, vp, Jp, 0.0, 0.0).copy()
        qd_plus, Lam, P_st, dE = (_np(x) for x in F["touchdown"](q, qd))
        np.testing.assert_allclose(qd_plus, v_pin[idx], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Lam, pd.impulse_c, rtol=1e-8, atol=1e-8)
        # the sole is at rest after the impact
        J = np.asarray(F["sole"](q)[1])
        assert np.abs(J @ qd_plus).max() < 1e-10
        # the energy lost: >= 0 and Gauss' closed form 1/2 v^T J^T A^-1 J v
        M = np.asarray(model.mass_matrix(q))
        A = J @ np.linalg.solve(M, J.T)
        e = 0.5 * (J @ qd) @ np.linalg.solve(A, J @ qd)
        assert dE >= 0 and dE == pytest.approx(e, rel=1e-9)
        # the generalised momentum is conserved along every motion leaving the sole still
        N = np.linalg.svd(J)[2][3:].T  # null space of J
        np.testing.assert_allclose(N.T @ M @ (qd_plus - qd), 0.0, atol=1e-9)
        # the stance foot's impulse: the change of linear momentum less the sole's
        pin.centerOfMass(pm, pd, qp, vp)
        v0 = pd.vcom[0].copy()
        vp2 = vp.copy()
        vp2[idx] = qd_plus
        pin.centerOfMass(pm, pd, qp, vp2)
        dh = pd.mass[0] * (pd.vcom[0] - v0)  # the moving mass (the welded root's is not in it)
        np.testing.assert_allclose(P_st[1:], [dh[0] - Lam[0], dh[2] - Lam[1] - Lam[2]], atol=1e-9)


def test_plant_step_keeps_the_chain_closed(h8ds):
    desc, model, foot, F = h8ds
    n = desc.n_dof
    q = np.array([0.15, -0.2, 0.1, 0.2, 0.4, -0.3, -0.3, -0.5])
    phi0 = _np(F["sole"](q)[0])
    tau = _np(model.bias(q, np.zeros(n))) + 5.0
    x = np.r_[q, np.zeros(n), tau]
    for k in range(500):
        x = _np(F["ds_plant_step"](x, np.full(n, 100.0) * tau, 1e-3, phi0, 40.0))
    phi = _np(F["sole"](x[:n])[0])
    assert np.abs(phi - phi0).max() < 1e-6
    J = np.asarray(F["sole"](x[:n])[1])
    assert np.abs(J @ x[n:2 * n]).max() < 1e-5


def test_baumgarte_terms_move_the_predicted_sole_forces_by_the_operational_inertia(h8ds):
    """The closed chain's predicted forces respond to the measured sole motion by exactly
    ``lam(alpha) - lam(0) = -Lambda (2 alpha J q' + alpha^2 (phi - phi0))``, ``Lambda = (J M^-1 J^T)^-1``
    (Pinocchio's crba): the sensitivity from which the default ``backup.baumgarte`` is chosen
    (on compliant contact the measured ``J q'`` and ``phi - phi0`` are not zero)."""
    desc, model, foot, F = h8ds
    pm, pd, ids, idx = _pin_model(desc, foot)
    rng = np.random.default_rng(5)
    n = desc.n_dof
    for _ in range(4):
        q, qd, tau = rng.uniform(-0.5, 0.5, n), rng.uniform(-1, 1, n), rng.uniform(-60, 60, n)
        qp = np.zeros(pm.nq)
        qp[idx] = q
        M = pin.crba(pm, pd, qp)
        M = (np.triu(M) + np.triu(M, 1).T)[np.ix_(idx, idx)]
        phi, J = (np.asarray(a, float) for a in F["sole"](q))
        phi0 = phi.ravel() + rng.uniform(-1e-3, 1e-3, 3)
        Lam = np.linalg.inv(J @ np.linalg.solve(M, J.T))
        lam0 = _np(F["ds_dynamics"](q, qd, tau, phi0, 0.0)[1])
        for alpha in (10.0, 40.0):
            lam = _np(F["ds_dynamics"](q, qd, tau, phi0, alpha)[1])
            want = -Lam @ (2 * alpha * J @ qd + alpha**2 * (phi.ravel() - phi0))
            np.testing.assert_allclose(lam - lam0, want, rtol=1e-8, atol=1e-8 * np.abs(want).max())
