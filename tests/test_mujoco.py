"""Independent oracle: the CasADi planar model against MuJoCo on the exported URDF.

MuJoCo reads ``desc.to_urdf()`` itself (its own URDF parser, its own
recursive Newton-Euler and composite-rigid-body code), with the compiler
extension ``fusestatic="false"`` (keep the fixed root body and its mass) and
``boundinertia="1e-15"`` (MuJoCo rejects the exact zero ``iyy`` of a point
mass; 1e-15 kg m^2 is far below the tolerances, unlike the 1e-9 of
test_urdf.py, which would shift M by 1e-9 absolute). Gravity is set to
(0, 0, -g) from the description; contact and all constraints (joint limits)
are disabled, and the test asserts that no damping, armature, friction loss,
stiffness or gravity compensation is present, so ``mj_inverse`` gives exactly
``qfrc_inverse = M qacc + qfrc_bias``.

1. Fixed base: ``qfrc_inverse`` equals ``inverse_dynamics`` joint by joint
   (mapped by name) and ``mj_fullM`` equals ``mass_matrix``.
2. Floating base: the root body gets a free joint at the identity pose with
   zero velocity and acceleration. MuJoCo's free joint generalised force is
   (force in the world frame, torque in the body frame about the body origin);
   at the identity pose the body frame is the world frame and the body origin
   is the world origin, so ``qfrc_inverse[:6] = (f_x, f_y, f_z, n_x, n_y, n_z)``
   is the wrench that holds the foot -- our ``ground_wrench`` (n_y, f_x, f_z)
   -- and hence the ZMP. The convention is checked numerically at rest
   (f_z = m g, n_y = -m g c_x, with c from MuJoCo's ``subtree_com``).
3. Static: at rest MuJoCo's subtree CoM of the root body has x equal to our ZMP.

Measured max errors are collected in ``ERRORS`` (printed with ``pytest -s``).
"""

from __future__ import annotations

import functools
import warnings
import zlib

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytestmark = pytest.mark.mujoco

from random_trees import random_state, random_tree  # noqa: E402
from zmpguard.codegen import RobotDescription, build_model, load_description  # noqa: E402

#: case -> quantity -> (max abs error, max relative error)
ERRORS: dict[str, dict[str, tuple[float, float]]] = {}

CASES = ["single_joint", "humanoid8"] + [f"tree{s}" for s in range(6)]
N_STATES = 20
RTOL = 1e-9

_EXT = '<mujoco><compiler fusestatic="false" boundinertia="1e-15" discardvisual="false"/></mujoco>'


@functools.lru_cache(maxsize=None)
def _desc(case: str) -> RobotDescription:
    if case.startswith("tree"):
        return RobotDescription.from_dict(random_tree(np.random.default_rng(3000 + int(case[4:])), name=case))
    return load_description(case)


@functools.lru_cache(maxsize=None)
def _model(case: str):
    return build_model(_desc(case))


def _mj(desc: RobotDescription, free: bool):
    """MuJoCo model of the exported URDF (root fixed, or on a free joint) and its data."""
    text = desc.to_urdf().replace("<link ", _EXT + "\n  <link ", 1)
    spec = mujoco.MjSpec.from_string(text)
    root = spec.worldbody.first_body()
    assert root.name == desc.root.name
    if free:
        root.add_freejoint()
    with warnings.catch_warnings():
        # single_joint on a free joint: the foot is a point mass at its origin,
        # so base pitch and the ankle move the same inertia and M is singular up
        # to the 1e-15 bound. Harmless here: mj_inverse factorises M (and warns)
        # but computes qfrc_inverse = M qacc + qfrc_bias without using the factor.
        warnings.filterwarnings("ignore", message="Inertia matrix is too close to singular")
        m = spec.compile()
    m.opt.gravity[:] = (0.0, 0.0, -desc.gravity)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    # Nothing but rigid-body dynamics may enter qfrc_inverse.
    for arr in (m.dof_damping, m.dof_armature, m.dof_frictionloss, m.jnt_stiffness, m.body_gravcomp):
        assert not np.any(arr)
    assert m.nu == 0 and m.neq == 0 and m.ntendon == 0
    assert float(m.body_mass.sum()) == pytest.approx(desc.total_mass, rel=1e-14)
    nfree = 1 if free else 0
    assert m.njnt == desc.n_dof + nfree and m.nv == desc.n_dof + 6 * nfree
    qadr = np.array([m.joint(j).qposadr[0] for j in desc.joint_names])
    vadr = np.array([m.joint(j).dofadr[0] for j in desc.joint_names])
    assert all(m.jnt_type[m.joint(j).id] == mujoco.mjtJoint.mjJNT_HINGE for j in desc.joint_names)
    if free:
        fj = [i for i in range(m.njnt) if m.jnt_type[i] == mujoco.mjtJoint.mjJNT_FREE]
        assert len(fj) == 1 and m.jnt_qposadr[fj[0]] == 0 and m.jnt_dofadr[fj[0]] == 0
    return m, mujoco.MjData(m), qadr, vadr, root.name


def _set(m, d, qadr, vadr, q, qd, qdd, free: bool) -> None:
    d.qpos[:] = 0.0
    d.qvel[:] = 0.0
    d.qacc[:] = 0.0
    if free:
        d.qpos[:7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # identity pose, quaternion w = 1
    d.qpos[qadr], d.qvel[vadr], d.qacc[vadr] = q, qd, qdd


def _record(case: str, what: str, ours: np.ndarray, theirs: np.ndarray) -> tuple[float, float]:
    ours, theirs = np.atleast_1d(np.asarray(ours, float)), np.atleast_1d(np.asarray(theirs, float))
    err = float(np.abs(ours - theirs).max())
    rel = err / max(float(np.abs(theirs).max()), 1e-300)
    old = ERRORS.setdefault(case, {}).get(what, (0.0, 0.0))
    ERRORS[case][what] = (max(old[0], err), max(old[1], rel))
    return err, rel


def _check(case: str, what: str, ours, theirs, rtol: float = RTOL) -> None:
    theirs = np.atleast_1d(np.asarray(theirs, float))
    err, _ = _record(case, what, ours, theirs)
    assert err <= rtol * (1.0 + float(np.abs(theirs).max())), f"{case} {what}: error {err:.3e}"


#: MuJoCo runtime warnings (mju_warning), caught so that none is printed or
#: appended to MUJOCO_LOG.TXT in the working directory.
MJ_WARNINGS: list[str] = []


def _inertia_warnings(case: str, d, free: bool) -> None:
    """Only single_joint on a free joint may warn of a near-singular M (see _mj)."""
    n = d.warning[int(mujoco.mjtWarning.mjWARN_INERTIA)].number
    if case == "single_joint" and free:
        return
    assert n == 0, f"{case}: MuJoCo found M near-singular"


@pytest.fixture(scope="module", autouse=True)
def _report():
    old = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(MJ_WARNINGS.append)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(old)
    lines = ["", "max errors vs MuJoCo (abs / rel):"]
    for case, d in ERRORS.items():
        lines.append(f"  {case:13s} " + "  ".join(f"{k} {a:.1e}/{r:.1e}" for k, (a, r) in d.items()))
    trees = [d for case, d in ERRORS.items() if case.startswith("tree")]
    if trees:
        keys = sorted({k for t in trees for k in t}, key=list(trees[0]).index if trees[0] else None)
        worst = {k: (max(t[k][0] for t in trees if k in t), max(t[k][1] for t in trees if k in t)) for k in keys}
        lines.append(f"  {'all trees':13s} " + "  ".join(f"{k} {a:.1e}/{r:.1e}" for k, (a, r) in worst.items()))
    print("\n".join(lines))


@pytest.mark.parametrize("case", CASES)
def test_fixed_base_tau_and_M(case):
    desc, model = _desc(case), _model(case)
    m, d, qadr, vadr, _ = _mj(desc, free=False)
    assert m.nq == m.nv == desc.n_dof
    rng = np.random.default_rng(zlib.crc32(case.encode()))
    Mfull = np.zeros((m.nv, m.nv))
    for _ in range(N_STATES):
        q, qd, qdd, _ = random_state(rng, desc.n_dof)
        _set(m, d, qadr, vadr, q, qd, qdd, free=False)
        mujoco.mj_inverse(m, d)
        tau_mj = d.qfrc_inverse[vadr].copy()
        _check(case, "tau", np.asarray(model.inverse_dynamics(q, qd, qdd)).ravel(), tau_mj)
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, Mfull)
        M_mj = Mfull[np.ix_(vadr, vadr)]
        _check(case, "M", np.asarray(model.mass_matrix(q)), M_mj)
        assert np.allclose(Mfull, Mfull.T, rtol=0, atol=1e-15)
    _inertia_warnings(case, d, free=False)


@pytest.mark.parametrize("case", CASES)
def test_floating_base_wrench_and_zmp(case):
    desc, model = _desc(case), _model(case)
    m, d, qadr, vadr, _ = _mj(desc, free=True)
    rng = np.random.default_rng(zlib.crc32(case.encode()) + 1)
    for _ in range(N_STATES):
        q, qd, qdd, _ = random_state(rng, desc.n_dof, scale=0.5)
        _set(m, d, qadr, vadr, q, qd, qdd, free=True)
        mujoco.mj_inverse(m, d)
        f = d.qfrc_inverse[:6].copy()  # (force world, torque body = world at identity)
        w_mj = np.array([f[4], f[0], f[2]])
        w = np.asarray(model.ground_wrench(q, qd, qdd)).ravel()
        _check(case, "wrench", w, w_mj)
        # Out-of-plane components vanish for a planar robot.
        assert np.abs(f[[1, 3, 5]]).max() <= RTOL * (1.0 + np.abs(w_mj).max())
        # The joint torques do not depend on the base being fixed or held.
        _check(case, "tau_free", np.asarray(model.inverse_dynamics(q, qd, qdd)).ravel(), d.qfrc_inverse[vadr])
        r_mj = -w_mj[0] / w_mj[2]
        _check(case, "zmp", float(model.zmp(q, qd, qdd)), r_mj)
    _inertia_warnings(case, d, free=True)


@pytest.mark.parametrize("case", CASES)
def test_static_zmp_is_subtree_com(case):
    """At rest: f_z = m g, n_y = -m g c_x (the free-joint convention), ZMP = c_x."""
    desc, model = _desc(case), _model(case)
    m, d, qadr, vadr, root = _mj(desc, free=True)
    rid = m.body(root).id
    mt, g = desc.total_mass, desc.gravity
    assert float(m.body_subtreemass[rid]) == pytest.approx(mt, rel=1e-14)
    rng = np.random.default_rng(zlib.crc32(case.encode()) + 2)
    z = np.zeros(desc.n_dof)
    for k in range(N_STATES):
        q = np.zeros(desc.n_dof) if k == 0 else random_state(rng, desc.n_dof)[0]
        _set(m, d, qadr, vadr, q, z, z, free=True)
        # No mj_forward here: it would overwrite qacc with the free-fall
        # acceleration. mj_inverse runs the position stage (subtree_com) itself.
        d.subtree_com[:] = np.nan
        mujoco.mj_inverse(m, d)
        c = d.subtree_com[rid].copy()
        f = d.qfrc_inverse[:6].copy()
        _check(case, "rest_fz", f[2], mt * g, rtol=1e-12)
        _check(case, "rest_ny", f[4], -mt * g * c[0], rtol=1e-12)
        assert abs(f[0]) <= 1e-12 * mt * g and abs(c[1]) <= 1e-14
        _check(case, "static_zmp", float(model.zmp(q, z, z)), c[0], rtol=1e-12)
        _check(case, "com", np.asarray(model.com(q)).ravel(), c[[0, 2]], rtol=1e-12)
    _inertia_warnings(case, d, free=True)
