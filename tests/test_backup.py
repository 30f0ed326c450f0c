"""The stepping backup: its scenario block, its controllers (symbolic, no compile) and, behind ``slow``,
the hybrid run on humanoid8's backup build.

Oracles: central finite differences of the plant's own trajectory (the jerk the controller says it
applies is the one the motor model produces; the sole's jerk is the commanded one while no condition
binds), the closed chain's constraint along the double-support plant, the static load balance.
"""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from zmpguard.codegen import build_model, load_description
from zmpguard.codegen.double_support import resolve_swing_foot
from zmpguard.codegen.step_control import step_des_layout, step_functions, step_log_layout, step_param_layout
from zmpguard.runtime.backup import BACKUP_DEFAULTS, BACKUP_KEYS, BackupSettings, backup_schema, parse_backup
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.params import layout_size, split
from zmpguard.runtime.scenario import load_scenario
from zmpguard.runtime.schemas import load_schema


# ------------------------------------------------------------------ the scenario block
def test_parse_backup_defaults_and_refusals():
    assert parse_backup(None) is None
    st = parse_backup({"strategy": "step"})
    assert st == BackupSettings() and st.to_dict() == BACKUP_DEFAULTS
    assert parse_backup({"swing_time": 0.4, "plan_iterations": 2}).swing_time == 0.4
    for raw, where in (({"strategy": "jump"}, "backup.strategy"), ({"swing_time": -1}, "backup.swing_time"),
                       ({"swing_time": "fast"}, "backup.swing_time"), ({"nope": 1}, "backup"),
                       ({"plan_iterations": 1.5}, "backup.plan_iterations"), ({"trigger": "x"}, "backup.trigger"),
                       ({"swing_time": True}, "backup.swing_time"), ("step", "backup")):
        with pytest.raises(ScenarioError) as e:
            parse_backup(raw)
        assert str(e.value).startswith(where + ":")
        assert "\n" not in str(e.value)


def test_scenario_block_round_trips_and_the_schema_is_the_table():
    d = load_description("humanoid8")
    sc = load_scenario("one_leg_push", d.joint_names, d.point_names(), tuple(d.support))
    assert sc.backup is None and "backup" not in sc.to_dict()
    raw = sc.to_dict() | {"backup": {"strategy": "step", "swing_time": 0.3}}
    sb = load_scenario(raw, d.joint_names, d.point_names(), tuple(d.support))
    assert sb.backup.swing_time == 0.3 and sb.backup.knee == BACKUP_DEFAULTS["knee"]
    again = load_scenario(sb.to_dict(), d.joint_names, d.point_names(), tuple(d.support))
    assert again.backup == sb.backup
    assert sc.with_backup({"strategy": "step"}).backup == BackupSettings()
    schema = load_schema("scenario")
    assert schema["properties"]["backup"] == backup_schema()
    v = jsonschema.Draft202012Validator(schema)
    v.validate(json.loads(json.dumps(sb.to_dict())))
    assert list(v.iter_errors(raw | {"backup": {"strategy": "jump"}}))
    assert list(v.iter_errors(raw | {"backup": {"swing_time": 99}}))
    assert set(BACKUP_KEYS) == set(schema["properties"]["backup"]["properties"])
    with pytest.raises(ScenarioError, match="motor model"):
        load_scenario(raw | {"actuators": "rigid", "gains": {"omega": 7.0}}, d.joint_names, d.point_names(),
                      tuple(d.support))


def test_lift_trajectory_rises_from_the_sole_state_to_the_target_at_rest():
    """The return's sole path (:func:`lift_trajectory`): at 0 the sole's state, at T the target at rest,
    held after T; each row the derivative of the one above (central differences, independent of the
    quintics' closed form); both heights above the start's while the bump lifts them."""
    from zmpguard.runtime.running.backup import lift_trajectory

    dt, T = 1e-4, 0.6
    t = np.arange(0, 0.8, dt)
    phi, phid, phidd = np.array([-0.4, 0.0, 0.001]), np.array([0.02, 0.0, 0.0]), np.zeros(3)
    target = np.array([-0.05, 0.15, 0.16])
    tr = lift_trajectory(t, T, phi, phid, phidd, target, 0.05)
    np.testing.assert_allclose(tr[:3, 0], phi, atol=1e-12)
    np.testing.assert_allclose(tr[3:6, 0], phid, atol=1e-12)
    kT = int(round(T / dt))
    np.testing.assert_allclose(tr[:3, kT], target, atol=1e-9)
    np.testing.assert_allclose(tr[3:9, kT], 0.0, atol=1e-9)  # at rest: rate and acceleration
    np.testing.assert_allclose(tr[:3, -1], target, atol=1e-12)
    for r in range(9):  # rows 3..11 are the derivatives of rows 0..8
        d = np.gradient(tr[r, :kT], dt)[2:-2]
        np.testing.assert_allclose(d, tr[r + 3, 2:kT - 2], atol=2e-3 * max(1.0, np.abs(tr[r + 3]).max()))
    assert (tr[1:3, 1:kT] > phi[1:3, None] - 1e-12).all()


# ------------------------------------------------------------------ the controllers (symbolic)
@pytest.fixture(scope="module")
def h8step():
    desc = load_description("humanoid8")
    model = build_model(desc)
    foot = resolve_swing_foot(desc)
    return desc, model, foot, step_functions(model, foot)


def _v(x):
    return np.asarray(x, float).ravel()


def _params(desc, n, phi0, **kw):
    lim = np.array([(lk.joint.lower, lk.joint.upper) for lk in desc.links[1:]])
    om, fo = 7.0, 25.0
    vals = dict(KP=om**3, KD=3 * om**2, KA=3 * om, w=np.ones(n), w_lam=100.0, KPf=fo**3, KDf=3 * fo**2, KAf=3 * fo,
                y_l=0.005, y_u=0.295, sw_margin=0.005, f_min=30.0, mu=0.6, phi0=phi0, alpha=40.0, dt=1e-3,
                q_lo=lim[:, 0], q_hi=lim[:, 1], tau_max=np.full(n, 1e4), lam_q=20.0, k_lam=20.0, beta_min=0.1,
                sing_tol=1e-12, on=1.0, qd_max=np.full(n, 1e6), lam_v=20.0, wf=np.ones(n), held=np.ones(n),
                cp_lam=20.0, cp_rate=0.0, cp_alpha=0.0, cp_hold=0.0, cp_lo=-1e6, cp_hi=1e6, cp_omega=3.0) | kw
    return np.concatenate([np.broadcast_to(np.asarray(vals[k], float).ravel(), (s,)) for k, s in step_param_layout(n)])


def test_swing_controller_applies_its_jerk_and_tracks_the_sole(h8step):
    desc, model, foot, F = h8step
    n = desc.n_dof
    q = np.array([0.2, -0.25, 0.35, -0.9, 1.2, -0.6, -0.4, -0.6])
    qd = np.array([-0.3, 0.1, 0.2, 0.5, -0.4, 0.2, -0.5, 0.3])
    tau = _v(model.inverse_dynamics(q, qd, np.zeros(n))) + 3.0
    x = np.r_[q, qd, tau]
    qdd = _v(model.forward_dynamics(q, qd, tau))
    phi, phid, phidd = (_v(a) for a in F["sole_rates"](q, qd, qdd))
    des = np.zeros(layout_size(step_des_layout(n)))
    D = split(des, step_des_layout(n))
    D["q"][:] = q
    D["phi"][:], D["phid"][:], D["phidd"][:] = phi + [0.01, -0.01, 0.0], phid, phidd
    ps = _params(desc, n, np.zeros(3), y_l=-10.0, y_u=10.0, f_min=0.0, mu=100.0)  # nothing binds
    v, lg = F["swing_controller"](x, des, ps)
    L = split(_v(lg), step_log_layout(n))
    assert L["need"][0] == 0 and L["phase"][0] == 0
    v = _v(v)
    h = 1e-4
    # the plant with v held: q''' at the sample equals the logged jerk u (central differences of q'')
    xp, xm = _v(F["plant_step_free"](x, v, h)), _v(F["plant_step_free"](x, v, -h))
    qdd_p = _v(model.forward_dynamics(xp[:n], xp[n:2 * n], xp[2 * n:]))
    qdd_m = _v(model.forward_dynamics(xm[:n], xm[n:2 * n], xm[2 * n:]))
    np.testing.assert_allclose((qdd_p - qdd_m) / (2 * h), L["u"], rtol=1e-5, atol=1e-5 * (1 + np.abs(L["u"]).max()))
    # the sole's jerk is the commanded one
    ph2 = [_v(F["sole_rates"](y[:n], y[n:2 * n], a)[2]) for y, a in ((xp, qdd_p), (xm, qdd_m))]
    jerk = (ph2[0] - ph2[1]) / (2 * h)
    KP, KD, KA = 25.0**3, 3 * 25.0**2, 75.0
    cmd = KA * (phidd - phidd) + KD * (phid - phid) + KP * (D["phi"] - phi)
    np.testing.assert_allclose(jerk, cmd, rtol=1e-4, atol=1e-3 * np.abs(cmd).max())


def test_double_support_controller_keeps_the_chain_and_shares_the_load(h8step):
    desc, model, foot, F = h8step
    n = desc.n_dof
    q = np.array([-0.1, -0.28, 0.43, 0.09, 0.23, -0.37, -0.02, -0.2])
    phi0, J = (np.asarray(a, float) for a in F["sole"](q))
    phi0 = phi0.ravel()
    lam0 = np.array([0.0, 200.0, 150.0])
    tau = _v(model.bias(q, np.zeros(n))) - J.T @ lam0
    x = np.r_[q, np.zeros(n), tau]
    des = np.zeros(layout_size(step_des_layout(n)))
    des[:n] = q
    ps = _params(desc, n, phi0)
    lay = step_log_layout(n)
    first = None
    for k in range(400):
        xn, lg = F["ds_closed_loop"](x, des, ps)
        L = split(_v(lg), lay)
        if first is None:
            first = L
            np.testing.assert_allclose(L["lam"], lam0, rtol=1e-9, atol=1e-6)
        x = _v(xn)
    # the chain stays closed, the body at rest, the load moved to the static split (each sole's CoP
    # at its centre), every foot loaded and inside
    assert np.abs(_v(F["sole"](x[:n])[0]) - phi0).max() < 1e-9
    assert np.abs(x[n:2 * n]).max() < 1e-3
    assert abs(L["lam"][1] - L["lam"][2]) < 1.0
    assert L["fz_s"][0] > 30 and L["fz_sw"][0] > 30
    c = _v(model.com(x[:n]))[0]
    w_c = phi0[0] + 0.15
    beta = np.clip((c - 0.15) / (w_c - 0.15), 0.1, 0.9)
    assert L["fz_sw"][0] == pytest.approx(beta * desc.total_mass * desc.gravity, rel=2e-3)
    assert L["r"][0] == pytest.approx(c, abs=1e-3)


def test_swing_qp_gives_way_on_the_sole_before_a_motor_past_its_limit(h8step, monkeypatch):
    """At rest with every motor 1 % past a tighter effort limit and the stance CoP asked 1 cm toward the
    toe: the swing QP keeps the CoP (its next sample within 1 mm of the bound) and brings every torque
    back within its limit (the motors give way last, TORQUE_LEVEL), where the former order (torques
    relaxed with the sole's position, level 3) met the CoP by asking the ankle and knee more than their
    limits (the plant then saturates: not the motion planned)."""
    import zmpguard.codegen.step_control as scm

    desc, model, foot, F = h8step
    n = desc.n_dof
    q = np.array([0.2, -0.25, 0.35, -0.9, 1.2, -0.6, -0.4, -0.6])
    tau = _v(model.bias(q, np.zeros(n)))  # static
    x = np.r_[q, np.zeros(n), tau]
    des = np.zeros(layout_size(step_des_layout(n)))
    D = split(des, step_des_layout(n))
    D["q"][:] = q
    D["phi"][:] = _v(F["sole"](q)[0])
    lay = step_log_layout(n)
    free = dict(y_l=-10.0, y_u=10.0, f_min=0.0, mu=100.0)
    cop = split(_v(F["swing_controller"](x, des, _params(desc, n, np.zeros(3), **free))[1]), lay)["cop_s"][0]
    limit = 0.99 * np.abs(tau)
    ps = _params(desc, n, np.zeros(3), tau_max=limit, **dict(free, y_l=cop + 0.01))

    def next_sample(ctrl):
        v = _v(ctrl(x, des, ps)[0])
        xn = _v(F["plant_step_free"](x, v, 1e-3))
        c = split(_v(F["swing_controller"](xn, des, _params(desc, n, np.zeros(3), **free))[1]), lay)["cop_s"][0]
        return c, np.abs(xn[2 * n:]) - limit

    c_new, over_new = next_sample(F["swing_controller"])
    assert (scm.TORQUE_LEVEL, scm.CONTACT_LEVEL) == (1, 2)
    monkeypatch.setattr(scm, "TORQUE_LEVEL", 3)
    monkeypatch.setattr(scm, "CONTACT_LEVEL", 1)
    monkeypatch.setattr(scm, "JOINT_LEVEL", 2)
    c_old, over_old = next_sample(scm.step_controller_function(model, foot, ds=False))
    for c in (c_new, c_old):
        assert c == pytest.approx(cop + 0.01, abs=1e-3)
    assert over_new.max() < 0.05  # within its limit (the rate row, linear in the step: 95 % of 3 N m)
    assert over_old.max() > 4.0  # the ankle: 4.7 N m past its limit


# ------------------------------------------------------------------ the hybrid run (slow: a backup build)
@pytest.fixture(scope="module")
def backup_build():
    from zmpguard.codegen.key import BuildOptions
    from zmpguard.runtime.library import load_build

    return load_build("humanoid8", options=BuildOptions(backup="auto"))  # the session's build root, as h8


def _pushed(build, impulse, scenario="one_leg_push", law="weighted"):
    """The bundled ``scenario`` with its shoulder push set to ``impulse`` (N s, (x, z)) and the backup on, under
    ``law`` (pinned: the figures these tests assert are that law's, whatever the bundled scenario's default)."""
    import dataclasses

    sc = load_scenario(scenario, build.joint_names, build.point_names, build.support).with_law(law)
    ps = tuple(dataclasses.replace(p, impulse=impulse) if p.point == "shoulder" else p for p in sc.pushes)
    return dataclasses.replace(sc, pushes=ps).with_backup({"strategy": "step"})


@pytest.mark.slow
def test_backup_step_recovers_a_push_the_one_foot_controller_does_not(backup_build):
    from zmpguard.runtime.backup import simulate_backup

    sc = _pushed(backup_build, (-45.0, 0.0))
    res = simulate_backup(backup_build, sc)
    s = res.summary
    assert not s["one_foot_recovered"]
    assert s["backup_at"] is not None and s["touchdown_at"] > s["backup_at"]
    assert s["step_length"] < -0.3  # a step back, behind the stance heel
    assert abs(s["impact"]["pitch_deg"]) < 1.0 and s["impact"]["energy_lost"] >= 0
    assert s["recovered"], s["failure"]
    assert s["final_speed"] < 0.01 and s["final_error"] < 0.01


@pytest.mark.slow
def test_backup_without_trigger_is_the_one_foot_run(backup_build):
    from zmpguard.runtime.backup import simulate_backup
    from zmpguard.runtime.simulate import simulate

    sc = _pushed(backup_build, (-20.0, 0.0))
    res = simulate_backup(backup_build, sc)
    one = simulate(backup_build, sc, warn=False)
    assert res.summary["backup_at"] is None and res.summary["recovered"] == one.summary["recovered"]
    np.testing.assert_array_equal(res.q, one.q)


@pytest.mark.mujoco
@pytest.mark.slow
def test_backup_step_recovers_on_mujoco_with_both_feet_free(backup_build):
    """Real contact (MuJoCo, both soles free): the 45 N s push is recovered by the step, the stance
    foot stays flat (pitch and lift against the real floor) and both feet end flat, at the default
    closed-chain rate (with 40 1/s the stance foot tipped after touchdown: the note of issue 28)."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.validate_backup import validate_backup

    sc = _pushed(backup_build, (-45.0, 0.0))
    m = validate_backup(backup_build, sc)
    assert m["touchdown_at"] is not None and m["step_length"] < -0.3
    assert m["recovered"], m["failure"]
    assert m["both_feet_flat"] and m["max_stance_pitch_deg"] < 1.0 and m["max_stance_lift_mm"] < 1.0


@pytest.mark.mujoco
def test_mjcf_swing_sole_lies_on_the_heel_toe_line():
    mujoco = pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.mjcf import SOLE_HALF_HEIGHT, SWING_SOLE_GEOM, to_mjcf

    desc = load_description("humanoid8")
    foot = resolve_swing_foot(desc)
    d = desc.to_dict()
    plain = to_mjcf(d)
    assert SWING_SOLE_GEOM not in plain and to_mjcf(d, swing_sole=None) == plain
    m = mujoco.MjModel.from_xml_string(to_mjcf(d, swing_sole=foot.to_dict()))
    data = mujoco.MjData(m)
    model = build_model(desc)
    q = np.array([0.2, -0.3, 0.3, 0.4, 0.5, -0.4, -0.2, -0.3])
    adr = [m.joint(j).qposadr[0] for j in desc.joint_names]
    data.qpos[adr] = q
    mujoco.mj_kinematics(m, data)
    g = m.geom(SWING_SOLE_GEOM).id
    R, c = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
    hx = m.geom_size[g][0]
    heel, toe = (_v(model.point(p)(q)) for p in (foot.heel, foot.toe))
    for sx, want in ((-1, heel), (1, toe)):  # the box's bottom edge ends are the sole's points
        w = c + R @ np.array([sx * hx, 0.0, -SOLE_HALF_HEIGHT])
        np.testing.assert_allclose([w[0], w[2]], want, atol=1e-12)
    # no capsules on the stepping foot: its sole is the box
    names = [m.geom(i).name for i in range(m.ngeom)]
    assert not any(nm.startswith(f"{foot.link}:") for nm in names)


@pytest.mark.mujoco
@pytest.mark.slow
def test_foot_stopped_rates_is_the_plastic_stop_of_the_stance_foot(backup_build):
    """The planner's start state on MuJoCo: the stance foot's three free coordinates brought to rest
    by a plastic impact with MuJoCo's own inertia. The generalised momentum changes only in the
    foot's coordinates, the foot ends at rest, and kinetic energy is lost, never gained."""
    mujoco = pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.mjcf import ContactSettings
    from zmpguard.runtime.contact.validate import MujocoEngine
    from zmpguard.runtime.contact.validate_backup import foot_stopped_rates

    eng = MujocoEngine(backup_build, ContactSettings(), swing_sole=backup_build.manifest["swing_foot"])
    m, d = eng.model, eng.data
    rng = np.random.default_rng(0)
    d.qpos[eng.qadr] = rng.uniform(-0.3, 0.3, len(eng.qadr))
    d.qpos[eng.fq] = [0.0, 0.2, 0.05]
    d.qvel[:] = rng.uniform(-1, 1, m.nv)
    v = d.qvel.copy()
    vj = foot_stopped_rates(eng)
    M = np.zeros((m.nv, m.nv))
    if hasattr(d, "qM"):
        mujoco.mj_fullM(m, M, d.qM)
    else:
        mujoco.mj_fullM(m, d, M)
    vp = v.copy()
    vp[eng.fv] = 0.0
    vp[eng.vadr] = vj
    others = np.setdiff1d(np.arange(m.nv), eng.fv)
    np.testing.assert_allclose((M @ (vp - v))[others], 0.0, atol=1e-10)
    assert 0.5 * v @ M @ v - 0.5 * vp @ M @ vp > 0


# ------------------------------------------------------------------ session 3: from behind, the study, the views
def test_montecarlo_backup_refuses_a_spatial_robot_in_one_line():
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    r = CliRunner().invoke(main, ["montecarlo", "talos3d", "--samples", "1", "--backup"])
    assert r.exit_code == 2 and "--backup is for planar robots" in r.output and "Traceback" not in r.output


@pytest.mark.slow
def test_backup_steps_forward_from_a_push_from_behind(backup_build):
    """30 N s from behind (the one-foot capture law falls, 15 N s is its limit): the step goes forward,
    beyond the toe, and lands; in the swing the capture point may run swing_reach of the way toward
    the landing (kept over the stance foot alone, the swing's QP failed at 2.21 s: issue 28's note)."""
    from zmpguard.runtime.backup import simulate_backup

    sc = _pushed(backup_build, (30.0, 0.0)).with_law("capture")
    s = simulate_backup(backup_build, sc).summary
    assert not s["one_foot_recovered"]
    assert s["step_length"] > 0.3 + 0.02  # in front of the stance toe (0.3 m), gap included
    assert s["recovered"], s["failure"]
    assert s["both_feet_flat"] and s["final_speed"] < 0.01
    kept = simulate_backup(backup_build, sc, BackupSettings(swing_reach=0.0)).summary
    assert not kept["recovered"]  # the former behaviour, for the record


@pytest.mark.mujoco
@pytest.mark.slow
def test_backup_steps_forward_on_mujoco_when_the_stopped_capture_point_leaves_the_toe(backup_build):
    """MuJoCo, both feet free, 30 N s from behind, trigger: capture: the capture point of the
    foot-stopped state leaves the toe at the push, so the step starts at once (the measured joint
    rates alone put it on the foot, and the failure flag rose 0.5 s later); recovered, both feet flat."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.validate_backup import validate_backup

    sc = _pushed(backup_build, (30.0, 0.0)).with_law("capture").with_backup({"strategy": "step",
                                                                             "trigger": "capture"})
    ser: dict = {}
    m = validate_backup(backup_build, sc, series=ser)
    assert m["backup_at"] == pytest.approx(2.0, abs=0.005)
    k = int(round(m["backup_at"] / sc.dt))
    assert ser["xi_stopped"][k] > 0.3 and ser["xi"][k] < ser["xi_stopped"][k]
    assert m["step_length"] > 0.3 and m["recovered"], m["failure"]
    assert m["both_feet_flat"] and m["max_stance_pitch_deg"] < 1.0


@pytest.mark.mujoco
@pytest.mark.slow
def test_backup_from_behind_35_on_mujoco_stands_for_the_soles_where_they_came_to_rest(backup_build):
    """MuJoCo, 35 N s from behind (40, the issue's target, needs 293 N m of the stepping hip's 150: with
    saturating motors it tips): the step goes forward and the robot comes to rest on both flat feet. The soft contact settles and the soles slip apart by a few mm under the
    load, so the standing posture of the pose first touched is out of the chain's reach (it ended
    0.0106 rad off, still); at rest the double support holds the sole where it is and stands for it
    (ANCHOR_TOL). Checked against the measured kinematics: the final target's sole pose is the
    measured one, and the run ends in that posture."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.validate_backup import ANCHOR_TOL, validate_backup

    sc = _pushed(backup_build, (35.0, 0.0)).with_law("capture")
    ser: dict = {}
    m = validate_backup(backup_build, sc, series=ser)
    assert m["step_length"] > 0.3 and m["reanchored"] >= 1
    assert m["recovered"], m["failure"]
    assert m["both_feet_flat"] and m["final_speed"] < 0.01 and m["max_stance_pitch_deg"] < 1.0
    sole = backup_build.function("sole")
    k = int(np.flatnonzero(np.isfinite(ser["q"][:, 0]))[-1])
    phi_end = np.asarray(sole(ser["q"][k])[0], float).ravel()
    phi_target = np.asarray(sole(np.array(m["final_posture"]))[0], float).ravel()
    assert np.abs(phi_end - phi_target).max() < ANCHOR_TOL + 1e-4
    assert np.abs(ser["q"][k] - m["final_posture"]).max() < 0.01


@pytest.mark.slow
def test_backup_returns_to_one_leg_when_the_scenario_asks(backup_build):
    """``return_after``: 60 N s leaning, the step, 2 s of double support, then the weight shifts onto
    the stance foot (``shift_time``), the stepping sole lifts off once the shift is done and it carries
    less than ``liftoff_load`` (the closed chain's own force: the event), rises to its pose in the scenario's final posture and the
    scenario's one-foot controller ends the run in that posture. Judged as one foot after lift-off:
    the stance ZMP on the foot, the lifted sole above the ground."""
    import dataclasses

    from zmpguard.runtime.backup import simulate_backup

    sc = dataclasses.replace(_pushed(backup_build, (-60.0, 0.0)).with_law("capture"), duration=9.0)
    st = BackupSettings(return_after=2.0)
    res = simulate_backup(backup_build, sc, st)
    s = res.summary
    assert s["recovered"], s["failure"]
    assert s["returned"] and not s["both_feet_flat"]
    assert s["return_at"] == pytest.approx(s["touchdown_at"] + 2.0, abs=2e-3)
    assert s["return_at"] < s["liftoff_at"] < s["returned_at"] == pytest.approx(s["liftoff_at"] + st.return_time,
                                                                                abs=2e-3)
    k_lo = int(round(s["liftoff_at"] / sc.dt))
    # the event: the shift done and the sole's load at most liftoff_load (the closed chain's own force)
    assert s["liftoff_at"] >= s["return_at"] + st.shift_time - 1e-9
    assert 0.0 <= res.fz_sw[k_lo - 1] <= st.liftoff_load + 1.0
    assert (res.fz_sw[k_lo:] == 0).all() and (res.mode[k_lo:] != 2).all()
    np.testing.assert_allclose(res.final, sc.trajectory.final)
    assert s["final_error"] < 0.01 and s["final_speed"] < 0.01
    heel, toe = backup_build.support
    assert ((res.zmp[k_lo:] >= heel) & (res.zmp[k_lo:] <= toe)).all()


@pytest.mark.mujoco
@pytest.mark.slow
def test_backup_returns_to_one_leg_on_mujoco(backup_build):
    """The same return on MuJoCo, both feet free: lift-off by the model's load of the stepping sole,
    the sole off the floor from then on (MuJoCo's contact), the stance foot flat, the scenario's final
    posture reached."""
    import dataclasses

    pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.validate_backup import validate_backup

    sc = dataclasses.replace(_pushed(backup_build, (-60.0, 0.0)).with_law("capture"), duration=9.0)
    ser: dict = {}
    m = validate_backup(backup_build, sc, BackupSettings(return_after=2.0), series=ser)
    assert m["recovered"], m["failure"]
    assert m["returned"] and m["liftoff_at"] > m["return_at"] > m["touchdown_at"]
    after = ser["t"] >= m["liftoff_at"] + 0.02
    assert np.nanmax(ser["fz_sw"][after]) == 0.0 and np.nanmin(ser["sole_z"][after]) > 0.0
    assert m["max_stance_pitch_deg"] < 1.0 and m["final_error"] < 0.01
    np.testing.assert_allclose(m["final_posture"], sc.trajectory.final)


@pytest.mark.slow
def test_the_trigger_waits_while_a_push_has_flung_the_stepping_leg(backup_build):
    """A push on the stepping leg itself (Monte-Carlo sample 5090 of seed 0: 30.6 N s at the stepping knee, law
    capture) flings the leg past ``flung_speed``: with the wait off the step starts at the push and the stance foot
    tips 28 ms later, in the swing; with the default the trigger waits, the one-foot controller keeps control and
    the robot recovers without a step (as the capture law alone does: the one-foot run of the same push)."""
    import dataclasses

    from zmpguard.runtime.backup import simulate_backup
    from zmpguard.runtime.running.backup import stepping_joints
    from zmpguard.runtime.studies.montecarlo import load_distribution, sample_push
    from zmpguard.runtime.studies.probes import law_scenarios, probe_scenario

    base = load_scenario("one_leg_push", backup_build.joint_names, backup_build.point_names, backup_build.support)
    b0 = law_scenarios(base, ["capture"])["capture"]
    s = sample_push(load_distribution(None, backup_build, base), 0, 5090, b0.duration, b0.dt)
    assert s["point"] == "swing_knee"
    sc = probe_scenario(b0, s["point"], s["direction_deg"], s["impulse"], s["time"])
    off = simulate_backup(backup_build, sc, dataclasses.replace(BackupSettings(), flung_speed=0.0))
    assert off.summary["backup_at"] == pytest.approx(s["time"], abs=2e-3)
    assert not off.summary["recovered"] and "stance foot would tip" in off.summary["failure"]
    k = int(round(off.summary["backup_at"] / sc.dt))
    assert np.abs(off.qd[k, stepping_joints(backup_build)]).max() > BackupSettings().flung_speed  # it was flung
    on = simulate_backup(backup_build, sc, BackupSettings())
    assert on.summary["recovered"], on.summary["failure"]
    assert on.summary["backup_at"] is None and on.summary["one_foot_recovered"]


@pytest.mark.slow
def test_backup_steps_even_when_the_one_foot_run_diverges_later(backup_build):
    """Monte-Carlo sample 53 of seed 0 (30 N s at the shoulder, 56 deg): the one-foot run falls and its
    state becomes non-finite at 4.13 s, long after the trigger (2.51 s). The step starts from the
    state at the trigger and recovers (a guard on the one-foot run's ``diverged`` flag skipped the step
    for every such push, about 3 % of the Monte Carlo)."""
    from zmpguard.runtime.studies.montecarlo import load_distribution, sample_push
    from zmpguard.runtime.studies.probes import law_scenarios, probe_scenario
    from zmpguard.runtime.backup import simulate_backup

    base = load_scenario("one_leg_push", backup_build.joint_names, backup_build.point_names, backup_build.support)
    b0 = law_scenarios(base, ["weighted"])["weighted"]
    s = sample_push(load_distribution(None, backup_build, base), 0, 53, b0.duration, b0.dt)
    sc = probe_scenario(b0, s["point"], s["direction_deg"], s["impulse"], s["time"])
    r = simulate_backup(backup_build, sc, BackupSettings())
    assert r.summary["backup_at"] == pytest.approx(s["time"], abs=2e-3)
    assert r.summary["recovered"], r.summary["failure"]
    from zmpguard.runtime.simulate import simulate

    # the one-foot run the backup steps from: its motors unsaturated (simulate_backup's); the project's default
    # plant saturates them, which keeps the fallen robot finite
    one = simulate(backup_build, sc, warn=False, saturate=False).summary
    assert one["diverged"] and one["diverged_at"] > r.summary["backup_at"] + 1.0


@pytest.mark.slow
def test_montecarlo_with_backup_pairs_each_push_with_its_step_run(backup_build):
    """``monte_carlo(..., backup=)``: every sample twice, under the scenario's law (the lean one-foot verdict)
    and ``<law>+step`` (the hybrid run); the two one-foot verdicts of a sample, by independent paths
    (the lean trunk of the study and the backup run's full one-foot simulation), agree up to the backup's
    own rules (where they differ, the study's one-foot run recovered with a motor past its limit, or
    failed on a tip the pivot does not count), and a sample whose trigger never fired has the backup's
    one-foot verdict; ``replay(..., backup=)`` re-runs one exactly."""
    from zmpguard.runtime.studies.montecarlo import monte_carlo, replay

    sc = load_scenario("one_leg_push", backup_build.joint_names, backup_build.point_names, backup_build.support)
    st = BackupSettings()
    mc = monte_carlo(backup_build, sc, 6, seed=0, backup=st)
    law = sc.corrective_law  # the bundled scenario's (capture since session 7; weighted before)
    assert mc.laws == [law, law + "+step"]
    by = {}
    for r in mc.records:
        by.setdefault(r["index"], {})[r["law"]] = r
    assert sorted(by) == list(range(6))
    for i, d in by.items():
        one, step = d[law], d[law + "+step"]
        if step["one_foot_recovered"] != one["recovered"]:
            if one["recovered"]:
                assert "motor" in step["one_foot_failure"], (i, step["one_foot_failure"])
            else:
                assert "would tip" in one["failure"], (i, one["failure"])
        if not step["stepped"]:
            assert step["recovered"] == step["one_foot_recovered"] and step["touchdown_at"] is None
    i = next(i for i, d in by.items() if d[law + "+step"]["stepped"])
    push, res = replay(backup_build, sc, 0, i, backup=st)
    assert push["index"] == i and res.summary["recovered"] == by[i][law + "+step"]["recovered"]
    assert res.summary["backup_at"] == by[i][law + "+step"]["backup_at"]
    assert mc.rate(law + "+step")["n"] == 6


def test_mujoco_backup_run_saves_round_trips_and_plots(tmp_path):
    """The MuJoCo backup run's file (``validate --out``): every series and the summary back exactly;
    the figures draw on a given axes and return its figure (a synthetic run: no MuJoCo here)."""
    from matplotlib.figure import Figure

    from zmpguard.runtime.contact.validate_backup import load_mujoco_backup, save_mujoco_backup
    from zmpguard.runtime.views.backup_plots import plot_mujoco_feet, plot_mujoco_support

    d = load_description("humanoid8")
    sc = load_scenario("one_leg_push", d.joint_names, d.point_names(), tuple(d.support))
    N = 200
    t = np.arange(N) * 1e-3
    rng = np.random.default_rng(1)
    ser = {k: rng.uniform(0, 0.3, N) for k in ("cop_s", "fz_s", "cop_sw", "fz_sw", "model_cop_s", "model_fz_s",
                                                 "model_cop_sw", "model_fz_sw", "sole_x", "sole_z", "pitch")}
    ser["t"], ser["mode"] = t, np.r_[np.zeros(50), np.ones(50), 2 * np.ones(100)]
    ser["t"][-10:] = np.nan  # the run stopped: NaN after
    summ = {"scenario": sc.name, "backup_at": 0.05, "touchdown_at": 0.1, "step_length": -0.4, "recovered": False,
            "failure": "the stance foot tipped", "max_stance_pitch_deg": 0.3}
    paths = save_mujoco_backup(tmp_path, "run", ser, summ, sc)
    back, s2 = load_mujoco_backup(paths["npz"])
    assert s2 == summ and json.loads(paths["summary"].read_text()) == summ
    assert set(back) == set(ser)
    for k, v in ser.items():
        np.testing.assert_array_equal(back[k], v)
    fig = Figure()
    ax = fig.add_subplot()
    assert plot_mujoco_support(back, s2, d.support, 0.3, ax=ax) is fig
    assert ax.get_ylim()[0] < min(d.support[0], float(back["sole_x"][100])) and "step -0.40 m" in ax.get_title()
    assert isinstance(plot_mujoco_feet(back, s2), Figure)


def test_mujoco_backup_run_reads_back_as_a_step_run_for_the_views(tmp_path):
    """``validate --out`` of a backup scenario written with the build: ``load_any`` gives the
    :class:`BackupResult` the views draw (animate, report), with MuJoCo's world points, the stance
    sole's CoP carried to the world by the foot pose, the total CoP the load-weighted mean of the
    soles', the landed sole where the summary says, and ``failed_at`` the verdict's time (a synthetic
    run: no MuJoCo, no compile)."""
    from types import SimpleNamespace

    from zmpguard.runtime.contact.validate_backup import save_mujoco_backup
    from zmpguard.runtime.views.animate import animate
    from zmpguard.runtime.views.runinfo import load_any

    d = load_description("humanoid8")
    sc = load_scenario("one_leg_push", d.joint_names, d.point_names(), tuple(d.support))
    N, P, n = 300, len(d.point_names()), len(d.joint_names)
    rng = np.random.default_rng(2)
    ser = {k: np.full(N, np.nan) for k in ("cop_sw", "model_cop_s", "model_fz_s", "model_cop_sw", "model_fz_sw",
                                            "sole_x", "sole_z", "pitch", "xi", "xi_stopped")}
    ser["t"] = np.arange(N) * sc.dt
    ser["mode"] = np.r_[np.zeros(100), np.ones(100), 2 * np.ones(100)]
    ser["foot"] = np.c_[np.full(N, 0.002), np.zeros(N), np.full(N, 0.01)]
    ser["cop_s"], ser["fz_s"] = rng.uniform(0.05, 0.25, N), rng.uniform(200, 700, N)
    ser["fz_sw"] = np.where(ser["mode"] == 2, 300.0, 0.0)
    ser["cop_sw"] = np.where(ser["mode"] == 2, -0.3, np.nan)
    ser["q"] = np.tile(np.asarray(sc.start, float), (N, 1))
    pts = np.full((N, 2, P), np.nan)
    pts[::10] = rng.uniform(0.0, 1.0, (N // 10, 2, P))
    ser["points"] = pts
    summ = {"scenario": sc.name, "backup_at": 0.1, "touchdown_at": 0.2, "step_length": -0.5, "recovered": False,
            "failure": "the stance foot tipped (pitch > 5 deg) at t = 0.250 s", "final_posture": list(sc.start),
            "landed_heel": -0.5, "sole_length": 0.3, "support": list(d.support)}
    segs = [[0, 1], [1, 2]]
    build = SimpleNamespace(joint_names=d.joint_names, point_names=d.point_names(), segments=segs,
                            description={"robot": "humanoid8"})
    paths = save_mujoco_backup(tmp_path, "run", ser, summ, sc, build)
    res = load_any(paths["npz"])
    assert res.engine == "mujoco" and res.summary["failed_at"] == 0.25 and res.segments == segs
    assert res.points.shape == (N + 1, 2, P) and res.q.shape == (N + 1, n) and np.isnan(res.qd).all()
    np.testing.assert_array_equal(res.points[:N:10], pts[::10])
    cop_w = 0.002 + ser["cop_s"] * np.cos(0.01)
    np.testing.assert_allclose(res.cop_s, cop_w)
    k = 250
    assert res.zmp[k] == pytest.approx((cop_w[k] * ser["fz_s"][k] - 0.3 * 300.0) / (ser["fz_s"][k] + 300.0))
    assert res.summary["impact"]["sole"][0] == -0.5
    a = animate([res], tmp_path / "run.gif", fps=10, speed=1.0)
    assert a.frames >= 3 and (tmp_path / "run.gif").stat().st_size > 0


@pytest.mark.slow
def test_saved_backup_run_loads_back_and_animates_the_step(backup_build, tmp_path):
    """``simulate --out`` of a backup run: :func:`load_any` reads it back as the run (every series
    equal), the animation draws it (the stepping sole on the ground from touchdown), ``report``
    writes its page (both figures, the animation) and refuses it beside another run in one line."""
    from click.testing import CliRunner

    from zmpguard.cli.main import main
    from zmpguard.runtime.backup import simulate_backup
    from zmpguard.runtime.views.animate import animate
    from zmpguard.runtime.views.runinfo import load_any

    res = simulate_backup(backup_build, _pushed(backup_build, (-45.0, 0.0)))
    path = res.save(tmp_path)["npz"]
    back = load_any(path)
    for k in ("t", "q", "mode", "zmp", "cop_sw", "fz_sw", "points", "com"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k))
    assert back.summary == json.loads(json.dumps(res.summary)) and back.segments == res.segments
    assert back.summary["touchdown_at"] is not None and back.description["support"] == list(backup_build.support)
    a = animate([back], tmp_path / "step.gif", fps=2.0, speed=1.0)
    assert a.frames == 13 and a.bytes > 0
    r = CliRunner().invoke(main, ["report", str(path), "-o", str(tmp_path / "r.html"), "--fps", "2", "--speed", "1"])
    assert r.exit_code == 0, r.output
    html = (tmp_path / "r.html").read_text()
    assert "the backup step" in html and "touchdown at" in html and html.count("data:image/png;base64,") == 2
    assert "data:image/gif;base64," in html
    r = CliRunner().invoke(main, ["report", str(path), str(path), "-o", str(tmp_path / "r2.html")])
    assert r.exit_code == 2 and "alone" in r.output and "Traceback" not in r.output


@pytest.mark.slow
def test_demo_of_a_backup_scenario_shows_the_one_foot_beside_the_step(backup_build, tmp_path):
    """``zmpguard demo --scenario S`` with a ``backup:`` block: both runs (the one foot alone falls at
    45 N s, the step recovers), their data and figures, both side by side in the animation, and the
    step run's report."""
    import yaml
    from click.testing import CliRunner

    from zmpguard.cli.main import main
    from zmpguard.runtime.views.runinfo import load_any

    path = tmp_path / "step45.yaml"
    sc = _pushed(backup_build, (-45.0, 0.0))
    path.write_text(yaml.safe_dump(json.loads(json.dumps(sc.to_dict()))))
    r = CliRunner().invoke(main, ["demo", "--scenario", str(path), "--out", str(tmp_path / "d"), "--animate",
                                  "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output[r.output.index("{"):])
    assert not d["one_foot"]["recovered"] and d["step"]["recovered"] and d["step"]["touchdown_at"] is not None
    files = d["files"]
    for k in ("animation", "report", "figure.step_support", "figure.step_snapshots", "step.npz", "one_foot.npz"):
        assert (tmp_path / "d").joinpath(files[k]).exists(), k
    assert load_any(files["step.npz"]).summary["step_length"] == d["step"]["step_length"]


@pytest.mark.mujoco
@pytest.mark.slow
def test_the_sample_after_a_hard_push_tips_no_foot_on_mujoco_nor_by_the_pivot_bound(backup_build):
    """Leaning, 78 N s: right after the push the welded foot's ZMP is 2.8 mm past the toe for one sample
    (the torques are continuous, the load drops). The pivot bound lifts the heel by microns, and MuJoCo's
    free foot, under the same push as a one-step force, stays flat through it (pitch below FLAT_LIFT / L)."""
    from zmpguard.runtime.backup import simulate_backup
    from zmpguard.runtime.contact.validate_backup import validate_backup
    from zmpguard.runtime.running.tipping import FLAT_LIFT

    sc = _pushed(backup_build, (-78.0, 0.0)).with_law("capture")
    s = simulate_backup(backup_build, sc).summary
    t_push = sc.pushes[0].t
    assert s["stance_zmp_left_at"] == pytest.approx(t_push)  # the sample-wise test would call it a tip
    assert s["stance_pivot_lift_mm"] < 0.01 * FLAT_LIFT * 1e3
    assert s["failed_at"] is None or s["failed_at"] > t_push + 0.1
    ser: dict = {}
    validate_backup(backup_build, sc, series=ser)
    win = (ser["t"] >= t_push - 1e-9) & (ser["t"] < t_push + 0.05)
    heel, toe = backup_build.support
    assert np.nanmax(np.abs(ser["pitch"][win])) < np.degrees(FLAT_LIFT / (toe - heel))


def test_beyond_effort_names_the_first_motor_past_its_limit_by_the_tolerance():
    from zmpguard.runtime.running.backup import TORQUE_TOL, beyond_effort, effort_limits

    desc = load_description("humanoid8").to_dict()
    lim = effort_limits(desc)
    names = [lk["joint"]["name"] for lk in desc["links"][1:]]
    t = np.arange(5) * 1e-3
    tau = np.zeros((5, len(lim)))
    tau[1, 3] = lim[3] + 0.5 * TORQUE_TOL  # within the tolerance: round-off of the QPs
    tau[3, 4] = -(lim[4] + 2 * TORQUE_TOL)
    tau[4, 0] = lim[0] + 10.0
    t_m, text = beyond_effort(t, tau, desc, names)
    assert t_m == pytest.approx(3e-3) and names[4] in text and f"{lim[4]:g} N m" in text
    assert beyond_effort(t, np.zeros_like(tau), desc, names) == (None, "")


@pytest.mark.mujoco
@pytest.mark.slow
def test_backup_from_behind_40_recovers_on_mujoco_within_the_motors_the_own_plant_loses_the_rear_foot(backup_build):
    """40 N s from behind, the motors saturating. With the torque rows the last the backup's QPs relax,
    MuJoCo's run recovers and no motor is asked past its limit; the own plant's double support loses
    the rear (stance) foot at 3.0 s, its load at ``min_normal_force`` (30 N) with its CoP at the toe's
    margin and the stepping hip and ankle at their limits: the contact rows give way, its CoP passes the
    toe. A load floor of 20 N recovers it (and loses leaning 75 N s, 1.9 s after touchdown: not the
    default). 30 N s needs no motor past its limit and is recovered."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.backup import simulate_backup
    from zmpguard.runtime.contact.validate_backup import validate_backup

    sc = _pushed(backup_build, (40.0, 0.0)).with_law("capture")
    own = simulate_backup(backup_build, sc).summary
    assert not own["recovered"] and "stance foot would tip" in own["failure"]
    assert 2.9 < own["failed_at"] < 3.1
    assert own["max_torque_limit_violation"] <= 1e-5  # saturated: never past the limit
    assert simulate_backup(backup_build, sc, BackupSettings(min_normal_force=20.0)).summary["recovered"]
    mj = validate_backup(backup_build, sc)
    assert mj["recovered"] and mj["motor_saturated_at"] is None
    ok = simulate_backup(backup_build, _pushed(backup_build, (30.0, 0.0)).with_law("capture")).summary
    assert ok["recovered"] and ok["motor_beyond_effort_at"] is None
