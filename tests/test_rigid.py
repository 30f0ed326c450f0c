"""Rigid actuators (relative degree 0, codegen/control_rigid.py) against independent references.

* The condition rows: the ZMP, contact and friction rows in torque coordinates (``G M^-1``)
  against central finite differences of the model's forward dynamics and wrench in tau;
  the preview rows are affine in the acceleration (a second difference vanishes).
* The law: on the single-joint robot the corrective control is unique and equals the
  closed forms of the paper's Sec. V-A (zero dynamics (25) with its sign corrected, torque
  from (23), with the paper's constants of conftest); on humanoid8 the QP's solution equals a reference QP
  (daqp through qpsolvers) over rows built from the wrench alone (exact for affine maps).
* The plant: without torque, RK4 conserves the energy; the third block is the held torque
  and the controller never reads it.
* The phase tool: the controller held at the heel reproduces the equilibrium and the
  eigenvalues of the zero dynamics (``phase.equilibria``), Sec. V-A.
* The paper's push scenario in both modes: the rigid mode recovers, keeps the ZMP inside
  between the samples, and pays with torque jumps.
* The plug-in controller in rigid mode reproduces simulate(); the CLI and scenario options.
"""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main
from zmpguard.runtime.errors import ScenarioError, SimulationError
from zmpguard.runtime.library import load_build
from zmpguard.runtime.scenario import load_scenario_for
from zmpguard.runtime.simulate import initial_state, simulate
from helpers import flat


@pytest.fixture(scope="module")
def sj_rigid():
    return load_build("single_joint", actuators="rigid")


@pytest.fixture(scope="module")
def h8_rigid():
    return load_build("humanoid8", actuators="rigid")


@pytest.fixture(scope="module")
def push_rigid(h8_rigid):
    """The paper's push scenario (``one_leg_push_paper``, law (17)) with rigid actuators (which have no capture law)."""
    return load_scenario_for(h8_rigid, "one_leg_push_paper").with_actuators("rigid")


@pytest.fixture(scope="module")
def push(h8):
    """The paper's push scenario with the motor model: the comparison's other side (this module's ``push``)."""
    return load_scenario_for(h8, "one_leg_push_paper")


@pytest.fixture(scope="module")
def h8_model():
    from zmpguard.codegen import build_model

    return build_model("humanoid8")


def _post_push_state(build, sc):
    """The state of the rigid run just after the 42 N s push (the ZMP is pinned at the heel)."""
    res = simulate(build, replace(sc, duration=2.05))
    k = 2003
    return np.r_[res.q[k], res.qd[k], res.tau[k]], sc.trajectory.sample(np.array([k * sc.dt]))[:, 0], res


# ------------------------------------------------------------------ the rows
def test_rows_in_torque_match_finite_differences_of_the_forward_dynamics(h8_model):
    from zmpguard.codegen.control_rigid import rigid_condition_rows

    m = h8_model
    n = m.n
    rows = rigid_condition_rows(m)
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-0.4, 0.4, n), rng.uniform(-1, 1, n)
    y_l, y_u, f_min, mu, dt = 0.005, 0.295, 50.0, 0.6, 1e-3
    tau = flat(m.inverse_dynamics(q, qd, rng.uniform(-2, 2, n)))

    def conds(t):  # the conditions through the plant's own algebraic loop tau -> q'' -> wrench
        w = flat(m.ground_wrench(q, qd, flat(m.forward_dynamics(q, qd, t))))
        return np.array([-w[0] - y_u * w[2], w[0] + y_l * w[2], f_min - w[2], w[1] - mu * w[2], -w[1] - mu * w[2]])

    u = flat(m.forward_dynamics(q, qd, tau))
    G, kappa, y, _yd = (np.asarray(x) for x in rows(q, qd, u, y_l, y_u, f_min, mu, dt))
    sample = [0, 1, 4, 5, 6]
    Minv = np.linalg.inv(np.asarray(m.mass_matrix(q)))
    G_tau = G[sample] @ Minv
    h = 1e-3
    fd = np.column_stack([(conds(tau + h * e) - conds(tau - h * e)) / (2 * h) for e in np.eye(n)])
    scale = np.abs(fd).max(axis=1, keepdims=True)
    assert np.abs(G_tau - fd).max() / scale.max() < 1e-7, np.abs(G_tau - fd).max()
    # the conditions themselves: y = G u + kappa at the applied acceleration
    np.testing.assert_allclose(flat(y)[sample], conds(tau), rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(G @ u + flat(kappa), flat(y), rtol=1e-10, atol=1e-8)
    # the ZMP rows hold at the bound exactly where the model's ZMP sits on it
    r = float(flat(m.zmp(q, qd, u))[0])
    f_z = float(flat(m.ground_wrench(q, qd, u))[2])
    assert flat(y)[0] == pytest.approx(f_z * (r - y_u), rel=1e-10)


def test_preview_rows_are_affine_and_are_the_rate_under_held_torque(h8_model):
    """y + dt y' is affine in u (zero second difference), and y' is the time derivative of the
    sample condition along the rigid plant with the torque held (central difference in time)."""
    from zmpguard.codegen.control_rigid import rigid_condition_rows

    m = h8_model
    n = m.n
    rows = rigid_condition_rows(m)
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-0.4, 0.4, n), rng.uniform(-1, 1, n)
    args = (0.005, 0.295, 50.0, 0.6, 1e-3)
    ua, ub = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    ya = flat(rows(q, qd, ua, *args)[2])
    yb = flat(rows(q, qd, ub, *args)[2])
    ym = flat(rows(q, qd, 0.5 * (ua + ub), *args)[2])
    assert np.abs(ya + yb - 2 * ym).max() < 1e-8 * np.abs(ya).max()
    # the rate: integrate the rigid plant with tau held for +-h and difference the sample rows
    tau = flat(m.inverse_dynamics(q, qd, ua))
    from zmpguard.codegen.control_rigid import rigid_plant_functions

    step = rigid_plant_functions(m)["plant_step"]
    h = 1e-5

    def y_at(dt_):
        x = flat(step(np.r_[q, qd, tau], tau, dt_))
        uu = flat(m.forward_dynamics(x[:n], x[n:2 * n], tau))
        return flat(rows(x[:n], x[n:2 * n], uu, *args)[2])[:2]

    rate_fd = (y_at(h) - y_at(-h)) / (2 * h)
    rate = flat(rows(q, qd, ua, *args)[3])
    np.testing.assert_allclose(rate, rate_fd, rtol=1e-5, atol=1e-6 * np.abs(rate).max())
    np.testing.assert_allclose(ya[2:4], ya[:2] + 1e-3 * rate, rtol=1e-10, atol=1e-8)


# ------------------------------------------------------------------ the law
def test_single_joint_law_is_the_closed_form_of_sec_va(sj_rigid, single_joint_constants):
    """One joint, ZMP held at the heel: u is eq. (25) and tau is eq. (23) (paper switching,
    the ZMP exact at the sample)."""
    c = single_joint_constants
    b = sj_rigid
    sc = load_scenario_for(b, "single_joint_push").with_actuators("rigid").with_switching("paper")
    p = sc.params(b)
    ctrl = b.function("controller")
    rs = c.support[0]
    checked = 0
    for al in np.linspace(-0.6, 0.4, 6):
        for ald in (-1.0, 0.0, 0.8):
            des = np.array([al + 2.0, 0.0, 0.0, 0.0])  # nominal accelerates forward: ZMP behind the heel
            tau, u, lg = (flat(x) for x in ctrl(np.array([al, ald, 123.0]), des, p))
            L = b.unpack("log", lg)
            assert L["mode"][0] == -1
            # (25) solved from (24) for alpha'' (the paper prints the numerator with the wrong sign, README)
            zd = (c.m2 * c.g * c.l * np.sin(al) - ((c.m1 + c.m2) * c.g - c.m2 * c.l * np.cos(al) * ald**2) * rs) / (
                c.m2 * c.l**2 - c.m2 * c.l * np.sin(al) * rs)
            assert u[0] == pytest.approx(zd, rel=1e-10, abs=1e-10)
            assert tau[0] == pytest.approx(c.m2 * c.l**2 * zd - c.m2 * c.g * c.l * np.sin(al), rel=1e-10, abs=1e-10)
            assert L["r"][0] == pytest.approx(rs, abs=1e-12)
            checked += 1
    assert checked == 18


def test_humanoid_law_matches_a_reference_qp(h8_rigid, push_rigid):
    qpsolvers = pytest.importorskip("qpsolvers")
    b = h8_rigid
    sc = push_rigid.with_switching("paper")
    xp, des, _res = _post_push_state(b, sc)
    n = b.n
    ctrl = b.function("controller")
    wrench, idyn = b.function("ground_wrench"), b.function("inverse_dynamics")
    q, qd = xp[:n], xp[n:2 * n]
    cp = sc.controller_params(b.description)
    for law in ("nearest", "weighted"):
        p = sc.with_law(law).params(b)
        tau, u, lg = (flat(x) for x in ctrl(xp, des, p))
        u_nom = b.unpack("log", lg)["u_nom"]
        # rows of the affine maps u -> wrench, u -> tau, exact from n + 1 evaluations
        w0 = flat(wrench(q, qd, np.zeros(n)))
        Wj = np.column_stack([flat(wrench(q, qd, e)) - w0 for e in np.eye(n)])
        t0 = flat(idyn(q, qd, np.zeros(n)))
        Mj = np.column_stack([flat(idyn(q, qd, e)) - t0 for e in np.eye(n)])
        y_l, y_u = sc.admissible
        A = [-Wj[0] - y_u * Wj[2], Wj[0] + y_l * Wj[2], -Wj[2], Wj[1] - cp.mu * Wj[2], -Wj[1] - cp.mu * Wj[2]]
        bb = [w0[0] + y_u * w0[2], -w0[0] - y_l * w0[2], w0[2] - cp.f_min, -w0[1] + cp.mu * w0[2],
              w0[1] + cp.mu * w0[2]]
        A += list(Mj) + list(-Mj)
        bb += list(cp.tau_max - t0) + list(cp.tau_max + t0)
        for j in range(n):  # joint position and speed invariance functions, boxes on u_j
            e = np.eye(n)[j]
            A += [e, -e, e, -e]
            bb += [cp.lam_q**2 * (cp.q_hi[j] - q[j]) - 2 * cp.lam_q * qd[j],
                   cp.lam_q**2 * (q[j] - cp.q_lo[j]) + 2 * cp.lam_q * qd[j],
                   cp.lam_v * (cp.qd_max[j] - qd[j]), cp.lam_v * (cp.qd_max[j] + qd[j])]
        w2 = cp.w**2 if law == "weighted" else np.ones(n)
        P = np.diag(1.0 / w2)
        ref = qpsolvers.solve_qp(P, -P @ u_nom, np.array(A), np.array(bb), solver="daqp")
        assert ref is not None
        assert b.unpack("log", lg)["mode"][0] == -1  # the heel bound is active
        np.testing.assert_allclose(u, ref, rtol=1e-7, atol=1e-7 * np.abs(ref).max())
        np.testing.assert_allclose(tau, flat(idyn(q, qd, u)), rtol=1e-12, atol=1e-9)


# ------------------------------------------------------------------ the plant
def test_rigid_plant_conserves_energy_and_records_the_held_torque(sj_rigid, h8_rigid):
    for b in (sj_rigid, h8_rigid):
        n = b.n
        step, energy = b.function("plant_step"), b.function("energy")
        x = np.r_[np.linspace(0.1, 0.3, n), np.linspace(-0.5, 0.5, n), np.zeros(n)]
        e0 = sum(float(flat(v)[0]) for v in energy(x[:n], x[n:2 * n]))
        for _ in range(300):
            x = flat(step(x, np.zeros(n), 1e-3))
        e1 = sum(float(flat(v)[0]) for v in energy(x[:n], x[n:2 * n]))
        assert abs(e1 - e0) < 1e-7 * max(1.0, abs(e0)), (b.robot, e0, e1)
        tau = np.arange(1.0, n + 1)
        assert np.array_equal(flat(step(x, tau, 1e-3))[2 * n:], tau)


def test_controller_never_reads_the_torque_block(h8_rigid, push_rigid):
    xp, des, _res = _post_push_state(h8_rigid, push_rigid)
    ctrl, n = h8_rigid.function("controller"), h8_rigid.n
    p = push_rigid.params(h8_rigid)
    a = [flat(x) for x in ctrl(xp, des, p)]
    xp2 = xp.copy()
    xp2[2 * n:] = 1e3 * np.arange(n)
    b_ = [flat(x) for x in ctrl(xp2, des, p)]
    for x, y in zip(a, b_):
        assert np.array_equal(x, y)


# ------------------------------------------------------------------ phase tool
def test_rigid_controller_at_the_heel_reproduces_the_zero_dynamics_equilibrium(sj_rigid):
    """Sec. V-A: held at r* = -0.1 m the rigid controller's closed loop (q, q') -> (q', u) has the
    zero dynamics' equilibrium (u = 0 at q*, q' = 0) and its eigenvalues (a saddle, +-5.009 1/s)."""
    from zmpguard.runtime.phase import equilibria

    b = sj_rigid
    sc = load_scenario_for(b, "single_joint_push").with_actuators("rigid").with_switching("paper")
    p = sc.params(b)
    ctrl = b.function("controller")
    (eq,), _exist = equilibria(b, -0.1)

    def f(x):
        tau, u, lg = ctrl(np.array([x[0], x[1], 0.0]), np.array([x[0] + 2.0, 0, 0, 0]), p)
        assert b.unpack("log", flat(lg))["mode"][0] == -1
        return np.array([x[1], float(flat(u)[0])])

    x0 = np.array([float(eq.q[0]), 0.0])
    assert abs(f(x0)[1]) < 1e-10
    assert np.sin(x0[0]) == pytest.approx(-0.375, abs=1e-9)
    h = 1e-6
    J = np.column_stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(2)])
    lam = np.sort(np.linalg.eigvals(J).real)
    np.testing.assert_allclose(lam, np.sort(np.asarray(eq.eigenvalues).real), rtol=1e-6)
    assert lam[1] == pytest.approx(5.009, abs=1e-3) and lam[0] == pytest.approx(-5.009, abs=1e-3)


# ------------------------------------------------------------------ the push scenario, both modes
def test_one_leg_push_in_both_modes(h8, push, h8_rigid, push_rigid):
    from zmpguard.runtime.actuators import intersample_violation, torque_peaks

    rig = simulate(h8_rigid, push_rigid)
    mot = simulate(h8, push)
    s = rig.summary
    assert s["recovered"] and s["actuators"] == "rigid" and mot.summary["actuators"] == "motor"
    assert s["max_violation"] < 1e-9  # r = 0: exact at the samples
    pk_r, pk_m = torque_peaks(rig), torque_peaks(mot)
    assert pk_r["max_torque_step"] > 100.0 > 10.0 > pk_m["max_torque_step"]  # the torque jumps of r = 0
    assert pk_r["joint"] == "stance_ankle" and pk_r["at"] == pytest.approx(2.001)
    # between the samples (the same check as for the motor mode): second order in dt with the preview
    iv = intersample_violation(h8_rigid, replace(push_rigid, duration=2.6))
    assert iv["max_violation"] < 1e-5 and iv["max_violation_at_samples"] < 1e-9
    ivp = intersample_violation(h8_rigid, replace(push_rigid.with_switching("paper"), duration=2.6))
    assert ivp["max_violation"] > 3 * iv["max_violation"]  # without the preview: first order in dt


def test_rigid_plug_in_controller_reproduces_simulate(sj_rigid):
    from zmpguard.runtime.controller import Controller

    b = sj_rigid
    sc = load_scenario_for(b, "single_joint_push").with_actuators("rigid")
    res = simulate(b, sc)
    ctl = Controller(b, sc)
    assert ctl.actuators == "rigid"
    ctl.reset(sc.start)
    step = b.function("plant_step")
    x = initial_state(b, sc.start)
    for k in range(sc.n_steps):
        tau = ctl.step(k * sc.dt, res.q[k], res.qd[k])
        assert np.array_equal(tau, res.v[k]) and np.array_equal(ctl.torque(0.0, sc.dt / 3), tau)
        assert ctl.mode == res.mode[k]
        if k < 400:  # free-running before the first push: the controller's torque drives the plant
            x = flat(step(x, tau, sc.dt))
            assert np.array_equal(x[:2], np.r_[res.q[k + 1], res.qd[k + 1]])
    assert np.array_equal(ctl.tau, res.tau[-1])
    with pytest.raises(SimulationError, match="rigid"):
        Controller(b, load_scenario_for(b, "single_joint_push"))


# ------------------------------------------------------------------ options, keys, CLI
def test_builds_of_the_two_modes_never_mix(h8, h8_rigid):
    from zmpguard.codegen.key import BuildOptions

    assert h8.actuators == "motor" and h8_rigid.actuators == "rigid"
    assert h8.key != h8_rigid.key and h8.path != h8_rigid.path
    assert h8_rigid.manifest["actuators"] == "rigid" and h8_rigid.manifest["options"]["actuators"] == "rigid"
    assert "actuators" not in BuildOptions().to_dict()  # motor builds keep their options
    from zmpguard.runtime.errors import LibraryError

    with pytest.raises(LibraryError, match="rigid actuators, not motor"):
        load_build(h8_rigid.path, actuators="motor")
    with pytest.raises(SimulationError, match="actuators"):
        simulate(h8_rigid, load_scenario_for(h8, "one_leg_push"))


def test_scenario_actuators_key(h8, tmp_path):
    sc = load_scenario_for(h8, "one_leg_push")
    r = sc.with_actuators("rigid")
    assert r.actuators == "rigid" and np.all(r.KP == 49.0) and np.all(r.KD == 14.0)
    assert r.with_actuators("motor").KP[0] == pytest.approx(343.0)
    d = r.to_dict()
    assert d["actuators"] == "rigid" and "actuators" not in sc.to_dict()
    back = load_scenario_for(h8, d)
    assert back.actuators == "rigid" and np.array_equal(back.KP, r.KP)
    with pytest.raises(ScenarioError, match="explicit KP/KD/KA"):
        back.with_actuators("motor")
    bad = dict(d, actuators="hydraulic")
    with pytest.raises(ScenarioError, match="actuators"):
        load_scenario_for(h8, bad)
    f = tmp_path / "bad.yaml"
    import yaml

    f.write_text(yaml.safe_dump(bad))
    out = CliRunner().invoke(main, ["simulate", "humanoid8", "--scenario", str(f)])
    assert out.exit_code == 2 and "actuators" in out.output and "Traceback" not in out.output


def test_cli_actuators_flag(h8_rigid):
    r = CliRunner().invoke(main, ["simulate", "single_joint", "--actuators", "rigid", "--json"])
    assert r.exit_code == 0, r.output
    import json

    s = json.loads(r.output)
    assert s["actuators"] == "rigid" and s["recovered"]
    r = CliRunner().invoke(main, ["limit", "humanoid8", "--actuators", "rigid", "--law", "weighted", "--tol", "1",
                                  "--max", "64", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["actuators"] == "rigid" and 42.0 <= d["limits"][0]["limit"] <= 45.0
    r = CliRunner().invoke(main, ["simulate", "humanoid8", "--actuators", "pneumatic"])
    assert r.exit_code == 2


def test_comparison_figures_take_ax(h8, push, h8_rigid, push_rigid):
    from matplotlib.figure import Figure

    from zmpguard.runtime.actuators import plot_actuator_torque, plot_actuator_zmp

    short = replace(push, duration=2.2)
    runs = {"motor": simulate(h8, short), "rigid": simulate(h8_rigid, short.with_actuators("rigid"))}
    fig = Figure()
    axs = fig.subplots(1, 3)
    assert plot_actuator_zmp(runs, ax=axs[0]) is fig
    assert plot_actuator_torque(runs, ax=axs[1]) is fig
    assert plot_actuator_torque(runs, ax=axs[2], rate=True, window=(1.9, 2.2)) is fig
    assert len(axs[0].get_lines()) >= 2 and axs[1].get_ylabel().startswith("stance_ankle")
    assert isinstance(plot_actuator_zmp(runs), Figure)


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
@pytest.mark.compile  # in its own folder (subprocesses or its own build root): a cold compile every run
def test_standalone_c_controller_of_a_rigid_build_returns_the_held_torque(sj_rigid, tmp_path):
    """The standalone C zmpg_ctrl_step of a rigid build gives the Python plug-in's torques (no motor
    model integrated over the step), bit for bit up to the C compiler's rounding."""
    from helpers import plugin_torques, run_standalone

    b = sj_rigid
    sc = load_scenario_for(b, "single_joint_push").with_actuators("rigid")
    res = simulate(b, sc)
    N = sc.n_steps
    out = run_standalone(b, sc, res, tmp_path)
    taus, ctl = plugin_torques(b, sc, res)
    assert np.abs(taus - res.v[:N]).max() == 0.0  # the plug-in is simulate's held torque
    assert np.abs(out[:, :b.n] - taus).max() <= 1e-12 * np.abs(taus).max()
    assert np.abs(out[:, b.n] - ctl.history()["r"]).max() <= 1e-12


def test_capture_law_is_refused_for_rigid_actuators(h8_rigid, push_rigid):
    """The rigid controller has no capture-point row: law capture is refused with the field named."""
    with pytest.raises(ScenarioError, match="law capture is not built for rigid actuators"):
        push_rigid.with_law("capture").params(h8_rigid)
    assert np.isfinite(push_rigid.with_law("nearest").params(h8_rigid)).all()  # the other laws pack


def test_rigid_actuators_saturate_as_the_command_clipped(h8_rigid, push_rigid):
    """Rigid actuators: the torque is the command, held over the step; a saturating plant clips it there (the
    plant state's third block is the torque applied over the step before). humanoid8 standing in
    one_leg_push's first posture, 120 N s at the shoulder at 0.3 s: beyond its motors (test_motors.py)."""
    import dataclasses

    from zmpguard.runtime.running.motors import SATURATION_SLACK, effort_limits
    from zmpguard.runtime.scenario import Push
    from zmpguard.runtime.trajectory import PostureTrajectory

    sc = dataclasses.replace(push_rigid, duration=1.0, trajectory=PostureTrajectory(push_rigid.start),
                             pushes=(Push(0.3, "shoulder", (-120.0, 0.0)),))
    lim = effort_limits(h8_rigid.description)
    sat, free = simulate(h8_rigid, sc, warn=False), simulate(h8_rigid, sc, warn=False, saturate=False)
    t_s = sat.summary["motor_saturated_at"]
    assert t_s is not None and 0.3 < t_s < 1.0  # 120 N s: from 0.787 s
    k = int(np.flatnonzero(np.isclose(sat.t, t_s, rtol=0, atol=1e-12))[0])
    assert np.array_equal(sat.q[:k], free.q[:k]) and np.array_equal(sat.tau[:k], free.tau[:k])
    ok = np.isfinite(sat.tau).all(axis=1)
    assert np.all(np.abs(sat.tau[ok]) <= lim + SATURATION_SLACK) and np.nanmax(np.abs(free.tau) - lim) > 1.0
    py = simulate(h8_rigid, sc, warn=False, driver="python")
    assert np.array_equal(py.q, sat.q) and np.array_equal(py.tau, sat.tau)


def test_compare_actuators_refuses_a_law_the_rigid_build_lacks_before_any_run(h8, h8_rigid):
    """``zmpguard actuators`` on the bundled one_leg_push (the capture law, which rigid builds do not have):
    the one-line refusal comes before the motor side's run, not after it."""
    from zmpguard.runtime.studies.actuators import compare_actuators

    said: list[str] = []
    with pytest.raises(ScenarioError, match="law capture is not built for rigid actuators"):
        compare_actuators({"motor": h8, "rigid": h8_rigid}, load_scenario_for(h8, "one_leg_push"), say=said.append)
    assert said == []
