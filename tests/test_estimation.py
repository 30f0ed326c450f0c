"""The disturbance estimator (codegen/estimation.py, runtime/running/estimator.py, the scenario block).

Each derived quantity against something independent:

* the momentum observer's ``beta = n - M' q'``: the closed form on the paper's single-joint robot
  (``M`` constant, ``beta = -m2 g l sin(alpha)``) and central finite differences of ``M(q)`` on humanoid8;
* the ground wrench with the root joints transmitting given torques: the RNEA's wrench plus
  ``E (tau - tau_model)`` at random states, and ``E``'s structure;
* the observer on a plant with a known constant disturbance ``d0`` (the model's own RK4 step on
  ``tau + d0``): the estimate converges to ``d0``; an impulse does not move it;
* the posture offset without the estimator is the closed form ``q - q_d = (K_A/K_P) M^-1 d0``, and
  it vanishes with the estimator;
* the prediction over a known delay reproduces the undelayed commands;
* estimation off, or on with every gain 0, gives today's commands bit for bit;
* on MuJoCo with a 10 % heavier trunk: the estimator's ground moment about the stance ankle equals the
  sole's measured one (the force differs by the unmodelled weight, which joint torques cannot see).
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from helpers import SINGLE_JOINT, flat, run_with_disturbance, standalone_objects
from zmpguard.codegen import build_model
from zmpguard.codegen.estimation import momentum_terms, root_torque_map
from zmpguard.codegen.model import rnea
from zmpguard.runtime.controller import Controller
from zmpguard.runtime.errors import ScenarioError, SimulationError
from zmpguard.runtime.scenario import load_scenario
from zmpguard.runtime.setup.estimation import EstimationSettings, parse_estimation, robust_margin


@pytest.fixture(scope="module")
def model8():
    return build_model("humanoid8")


def test_beta_is_the_closed_form_on_the_single_joint_robot():
    m = build_model("single_joint")
    c = SINGLE_JOINT
    f = momentum_terms(m)
    for a, ad in ((0.3, 1.7), (-0.9, -0.4), (1.2, 0.0)):
        p, beta = (flat(x) for x in f([a], [ad]))
        assert p[0] == pytest.approx(c.m2 * c.l**2 * ad, rel=1e-12)
        assert beta[0] == pytest.approx(-c.m2 * c.g * c.l * np.sin(a), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("robot", ["humanoid8", "mini3d"])
def test_beta_against_finite_differences_of_the_mass_matrix(model8, robot):
    """Planar humanoid8 and the spatial mini3d (the 3-D estimator's observer is the same construction)."""
    if robot == "mini3d":
        from helpers import MINI3D
        from zmpguard.codegen.spatial import build_spatial_model
        from zmpguard.codegen.spatial_description import parse_spatial

        model = build_spatial_model(parse_spatial(MINI3D))
    else:
        model = model8
    f = momentum_terms(model)
    rng = np.random.default_rng(3)
    for _ in range(4):
        q, qd = rng.uniform(-0.6, 0.6, model.n), rng.uniform(-2, 2, model.n)
        p, beta = (flat(x) for x in f(q, qd))
        M = lambda x: np.array(model.mass_matrix(x))  # noqa: E731
        h = 1e-6
        Mdot = (M(q + h * qd) - M(q - h * qd)) / (2 * h)
        assert np.allclose(p, M(q) @ qd, rtol=1e-12, atol=1e-12)
        ref = flat(model.bias(q, qd)) - Mdot @ qd
        assert np.abs(beta - ref).max() < 1e-6 * (1 + np.abs(ref).max())


def test_the_transmitted_torque_map_is_the_rnea_root_row(model8):
    E = root_torque_map(model8)
    want = np.zeros((3, 8))
    want[0, 0] = 1.0  # the stance ankle (axis +y) sits on the foot: its torque is the ground's moment
    assert np.array_equal(E, want)
    desc = model8.description
    q, qd, qdd, t = (ca.SX.sym(s, 8) for s in ("q", "qd", "qdd", "t"))
    _, w_t = rnea(desc, q, qd, qdd, transmitted=t)
    f = ca.Function("w_t", [q, qd, qdd, t], [w_t])
    rng = np.random.default_rng(4)
    for _ in range(4):
        x = [rng.uniform(-1, 1, 8) for _ in range(3)]
        tau = rng.uniform(-50, 50, 8)
        tau_m = flat(model8.inverse_dynamics(*x))
        w = flat(model8.ground_wrench(*x))
        assert np.allclose(flat(f(*x, tau)), w + E @ (tau - tau_m), rtol=1e-12, atol=1e-9)


def _held(sc, duration=2.0):
    """``sc`` holding its start posture (no trajectory, no pushes) for ``duration`` s."""
    from zmpguard.runtime.trajectory import PostureTrajectory

    return replace(sc, duration=duration, trajectory=PostureTrajectory(sc.start, []), pushes=())


def _run(build, sc, d0, steps, delay=0, impulse_at=None):
    """:func:`helpers.run_with_disturbance`; a push at ``impulse_at``: the stance ankle's rate jumps by 0.2 rad/s."""
    kick = np.zeros(build.n)
    kick[0] = 0.2
    return run_with_disturbance(build, sc, d0, steps, delay, impulse_at, kick)


@pytest.fixture(scope="module")
def held(h8, push):
    return _held(push, 3.5).with_estimation(None)  # the bundled scenario carries estimation: {}


def test_posture_offset_is_the_closed_form_without_and_vanishes_with_the_estimator(h8, held):
    d0 = np.array([1.0, -0.6, 0.5, 0.15, -0.1, 0.03, 0.12, -0.06])  # N m, a few % of the gravity torques
    Q, _, _ = _run(h8, held, d0, 3500)
    M = np.array(h8.function("mass_matrix")(Q[-1])).reshape(8, 8)
    KA, KP = held.KA, held.KP
    offset = (KA / KP) * np.linalg.solve(M, d0)
    assert np.abs((Q[-1] - held.start) - offset).max() < 1e-4 * np.abs(offset).max()
    assert np.abs(Q[-1] - held.start).max() > 1e-2
    est = held.with_estimation({"observer_gain": 20.0})
    Q2, _, ctl = _run(h8, est, d0, 3500)
    assert np.abs(Q2[-1] - held.start).max() < 1e-5
    assert np.allclose(ctl.estimator.d_hat, d0, rtol=0, atol=1e-3)


def test_an_impulse_does_not_move_the_estimate(h8, held):
    est = held.with_estimation({"observer_gain": 20.0})
    _, _, ctl = _run(h8, est, np.zeros(8), 300, impulse_at=100)
    H = ctl.history()
    # 0.2 rad/s at the ankle is worth sqrt(0.2^2 M_11 / m) = 0.2 m/s of the whole body: an impulse
    assert np.abs(H["d_hat"]).max() < 1e-3  # N m (the rest: the observer's O(dt^2) quadrature of the motion)
    low = est.with_estimation({"observer_gain": 20.0, "impulse_speed": 1.0})
    _, _, ctl = _run(h8, low, np.zeros(8), 300, impulse_at=100)
    assert np.abs(ctl.history()["d_hat"]).max() > 10.0  # read as a torque it would have been thousands of N m


def test_the_prediction_over_a_known_delay_reproduces_the_undelayed_commands(h8, push):
    sc = replace(push, duration=1.0, pushes=()).with_estimation(None)  # the posture move starts at 0.3 s
    est = sc.with_estimation({"observer_gain": 0.0})
    _, V0, _ = _run(h8, est, np.zeros(8), 1000)
    _, V5, _ = _run(h8, est.with_estimation(replace(est.estimation, delay=5)), np.zeros(8), 1000, delay=5)
    _, Vn, _ = _run(h8, sc, np.zeros(8), 1000, delay=5)  # today's controller on the old measurements
    scale = np.abs(V0).max()
    assert np.abs(V5 - V0).max() < 1e-6 * scale
    assert np.abs(Vn - V0).max() > 1e-3 * scale


def test_estimation_off_or_inert_gives_todays_commands_bit_for_bit(h8, push):
    from zmpguard.runtime.simulate import simulate

    sc = replace(push, duration=2.2).with_estimation(None)  # through the push's corrective episode (the QP runs)
    res = simulate(h8, sc)
    outs = []
    for s in (sc, sc.with_estimation({"observer_gain": 0.0, "wrench_gain": 0.0})):
        ctl = Controller(h8, s, record=False)
        ctl.reset(s.start)
        outs.append(np.array([ctl.step(k * s.dt, res.q[k], res.qd[k]) for k in range(s.n_steps)]))
    assert np.array_equal(outs[0], outs[1])
    assert Controller(h8, sc).estimator is None


def test_a_measured_wrench_needs_the_block(h8, push):
    assert push.estimation.enabled  # the bundled scenario carries it
    off = push.with_estimation(None)
    ctl = Controller(h8, off)
    ctl.reset(off.start)
    with pytest.raises(SimulationError, match="estimation"):
        ctl.step(0.0, push.start, np.zeros(8), wrench=[0.0, 0.0, 700.0])


def test_the_wrench_fusion_converges_to_a_constant_wrench_error(h8, held):
    est = held.with_estimation({"observer_gain": 0.0, "wrench_gain": 20.0})
    ctl = Controller(h8, est)
    ctl.reset(est.start)
    w0 = flat(h8.function("ground_wrench")(est.start, np.zeros(8), np.zeros(8)))
    off = np.array([2.0, -5.0, 30.0])
    for k in range(500):
        ctl.step(k * est.dt, est.start, np.zeros(8), wrench=w0 + off)
    assert np.allclose(ctl.estimator.e_w, off, rtol=1e-4)  # 1 - exp(-20 * 0.5) of the way
    r_meas = -(w0[0] + off[0]) / (w0[2] + off[2])
    assert ctl.zmp == pytest.approx(r_meas, abs=1e-6)  # the switching watches the measured CoP


def test_the_block_parses_and_refuses_bad_values_naming_the_key(h8):
    j = h8.joint_names
    s = parse_estimation({"observer_gain": 10, "delay": 3, "source": "joints", "uncertainty": {"mass": 0.05}}, j)
    assert s.enabled and s.observer_gain == 10 and s.delay == 3 and s.source == "joints"
    assert parse_estimation(None, j) == EstimationSettings()
    assert not parse_estimation({"enabled": False}, j).enabled
    for raw, key in (({"observer_gain": -1}, "estimation.observer_gain"), ({"delay": 2.5}, "estimation.delay"),
                     ({"source": "feet"}, "estimation.source"), ({"bogus": 1}, "estimation"),
                     ({"uncertainty": {"mass": 0.7}}, "estimation.uncertainty.mass"), ([1], "estimation")):
        with pytest.raises(ScenarioError) as e:
            parse_estimation(raw, j)
        assert e.value.field == key, (raw, e.value.field)


def test_the_block_round_trips_and_validates_against_the_schema(h8, push):
    import jsonschema

    from zmpguard.runtime.schemas import load_schema

    sc = push.with_estimation({"observer_gain": 15.0, "delay": 2, "uncertainty": {"mass": 0.02}})
    d = sc.to_dict()
    jsonschema.validate(d, load_schema("scenario"))
    back = load_scenario(d, h8.joint_names, h8.point_names, h8.support)
    assert back.estimation == sc.estimation
    assert "estimation" not in push.with_estimation(None).to_dict()


def test_robust_margin_is_the_derivation_and_tightens_the_bounds(h8, push):
    desc = h8.description
    y_l, y_u = push.admissible  # the support shrunk by the scenario's 5 mm zmp_margin
    m_l, m_u = robust_margin(desc, 0.05, 0.6, (y_l, y_u))
    x_a, z_a = 0.07, 0.074  # humanoid8's stance ankle on the foot
    assert m_l == pytest.approx(0.05 * (x_a - y_l + z_a * 0.6))
    assert m_u == pytest.approx(0.05 * (y_u - x_a + z_a * 0.6))
    # the derivation's worst case: at the tightened bound, a robot 5 % lighter has its real ZMP on y_l
    r, fx_fz = y_l + m_l, 0.6
    rho = x_a - r + z_a * fx_fz  # n_a / f_z with f_x = -mu f_z (the worst sign at the heel)
    assert r - rho * 0.05 / (1 - 0.05) == pytest.approx(y_l, abs=1e-12)
    sc = push.with_estimation({"uncertainty": {"mass": 0.05}})
    p0, p1 = push.controller_params(desc), sc.controller_params(desc)
    assert p1.y_l == pytest.approx(p0.y_l + m_l) and p1.y_u == pytest.approx(p0.y_u - m_u)
    narrow = replace(push, bounds=(0.06, 0.08)).with_estimation({"uncertainty": {"mass": 0.2}})
    with pytest.raises(ScenarioError, match="robust margin") as e:
        narrow.controller_params(desc)
    assert e.value.field == "estimation.uncertainty.mass"


def _mujoco_at_rest(h8, push, pert: str, est: dict, seconds: float = 1.0):
    from zmpguard.runtime.studies.robustness import parse_perturbation, perturbed_engine

    sc = _held(push, seconds).with_estimation(est)  # (the bundled block replaced)
    eng = perturbed_engine(h8, sc, parse_perturbation(pert, h8))
    m, d = eng.model, eng.data
    ctl = Controller(h8, sc, record=False)
    eng.place(sc.start)
    ctl.reset(sc.start)
    S = int(round(sc.dt / m.opt.timestep))
    h = m.opt.timestep
    for k in range(sc.n_steps):
        ctl.step_v(k * sc.dt, d.qpos[eng.qadr], d.qvel[eng.vadr])
        for j in range(S):
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[eng.vadr] = ctl.torque(j * h, (j + 1) * h)
            eng.mj.mj_step(m, d)
    d.qfrc_applied[:] = 0.0
    d.qfrc_applied[eng.vadr] = ctl.tau
    eng.mj.mj_forward(m, d)
    eng.cop()
    return eng.wrench, ctl


@pytest.mark.mujoco
@pytest.mark.parametrize("source", ["links", "joints"])
def test_the_estimators_ground_moment_against_mujocos_contact(h8, push, source):
    pytest.importorskip("mujoco")
    w_meas, ctl = _mujoco_at_rest(h8, push, "mass.trunk=+10%", {"observer_gain": 20.0, "source": source})
    est = ctl.estimator
    x_a, z_a = 0.07, 0.074

    def ankle_moment(w):  # n_y about the stance ankle from (n_y, f_x, f_z) about the foot origin
        return w[0] - z_a * w[1] + x_a * w[2]

    trunk = next(lk for lk in h8.description["links"] if lk["name"] == "trunk")
    dW = 0.1 * float(trunk["mass"]) * 9.81
    err_m = ankle_moment(est.w_model) - ankle_moment(w_meas)
    if source == "links":
        assert abs(err_m) < 0.1  # N m: the applied ankle torque is the ground's moment, exactly
    else:
        assert abs(err_m - est.d_hat[0]) < 0.1  # the joints source keeps the model's ankle torque, tau + d
        assert abs(est.d_hat[0]) > 2.0  # N m: the heavier trunk's ankle torque at the start posture
    print(f"{source}: ankle moment error {err_m:+.3f} N m (d_hat[0] {est.d_hat[0]:+.2f}), f_z error "
          f"{est.w_model[2] - w_meas[2]:+.1f} N (the extra weight {dW:.1f} N)")
    assert est.w_model[2] - w_meas[2] == pytest.approx(-dW, abs=3.0)  # the weight no joint torque sees


_DRIVER = r"""
#include <stdio.h>
#include "controller.h"
int main(int argc, char** argv) {
  FILE* f = fopen(argv[1], "rb");
  FILE* g = fopen(argv[2], "wb");
  double p[ZMPG_CTRL_NP], q0[ZMPG_CTRL_N], set[8], row[2 * ZMPG_CTRL_N + 4 + ZMPG_CTRL_NDES], tau[ZMPG_CTRL_N];
  long steps, k;
  static zmpg_ctrl c;
  if (!f || !g || argc < 3) return 3;
  if (fread(&steps, sizeof steps, 1, f) != 1 || fread(p, sizeof(double), ZMPG_CTRL_NP, f) != ZMPG_CTRL_NP
      || fread(q0, sizeof(double), ZMPG_CTRL_N, f) != ZMPG_CTRL_N || fread(set, sizeof(double), 8, f) != 8) return 4;
  if (zmpg_ctrl_init(&c, p)) return 5;
  if (zmpg_ctrl_estimation(&c, set[0], set[1], set[2], set[3], set[4], set[5], (int)set[6], (int)set[7])) return 8;
  if (zmpg_ctrl_reset(&c, q0, NULL, NULL)) return 5;
  for (k = 0; k < steps; ++k) {
    const long nr = 2 * ZMPG_CTRL_N + 4 + ZMPG_CTRL_NDES;
    if (fread(row, sizeof(double), nr, f) != (size_t)nr) return 6;
    if (zmpg_ctrl_step_w(&c, row, row + ZMPG_CTRL_N, row[2 * ZMPG_CTRL_N] > 0.5 ? row + 2 * ZMPG_CTRL_N + 1 : NULL,
                         row + 2 * ZMPG_CTRL_N + 4, tau)) return 7;
    fwrite(tau, sizeof(double), ZMPG_CTRL_N, g);
    fwrite(c.es + ZMPG_ES_D, sizeof(double), ZMPG_CTRL_N, g);
  }
  fclose(f);
  fclose(g);
  return 0;
}
"""


def test_the_standalone_c_estimator_matches_the_python_controller(h8, push, tmp_path):
    import shutil
    import subprocess
    from pathlib import Path

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    sta = Path(h8.path) / "standalone"
    (tmp_path / "drv.c").write_text(_DRIVER)
    exe = tmp_path / "drv"
    subprocess.run([cc, "-std=c99", "-O2", f"-I{sta}", "-o", str(exe), str(tmp_path / "drv.c"), *standalone_objects(sta),
                    "-lm"], check=True, capture_output=True, timeout=300)
    sc = replace(push, duration=0.8).with_estimation({"observer_gain": 20.0, "delay": 3, "wrench_gain": 20.0})
    d0 = np.array([1.0, -0.6, 0.5, 0.15, -0.1, 0.03, 0.12, -0.06])
    Q, _, _ = _run(h8, sc, d0, sc.n_steps)  # the measured angles of a disturbed run (rates: the plant's own)
    rng = np.random.default_rng(5)
    QD = np.vstack([np.zeros(8), np.diff(Q, axis=0) / sc.dt])[:sc.n_steps] + rng.normal(0, 1e-3, (sc.n_steps, 8))
    W = flat(h8.function("ground_wrench")(sc.start, np.zeros(8), np.zeros(8)))
    given = (np.arange(sc.n_steps) % 3) != 0  # the wrench on two steps of three
    des = sc.trajectory.sample(np.arange(sc.n_steps) * sc.dt)
    e = sc.estimation
    with open(tmp_path / "in.bin", "wb") as f:
        np.array([sc.n_steps], dtype=np.int64).tofile(f)
        sc.params(h8).astype(float).tofile(f)
        sc.start.astype(float).tofile(f)
        np.array([e.observer_gain, e.impulse_speed, e.impulse_hold, e.learn_inside, e.wrench_gain, e.wrench_jump, 1.0,
                  e.delay]).tofile(f)
        rows = np.hstack([Q[:sc.n_steps], QD, given[:, None].astype(float), np.tile(W + [1.0, -2.0, 20.0], (sc.n_steps, 1)),
                          des.T])
        rows.astype(float).tofile(f)
    subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    out = np.fromfile(tmp_path / "out.bin").reshape(sc.n_steps, 16)
    ctl = Controller(h8, sc, record=True)
    ctl.reset(sc.start)
    taus = np.array([ctl.step(k * sc.dt, Q[k], QD[k], wrench=(W + [1.0, -2.0, 20.0]) if given[k] else None)
                     for k in range(sc.n_steps)])
    H = ctl.history()
    assert np.abs(out[:, :8] - taus).max() <= 1e-11 * np.abs(taus).max()
    assert np.abs(out[:, 8:] - H["d_hat"]).max() <= 1e-9  # N m: the estimate each step used
    assert np.abs(H["d_hat"]).max() > 0.1  # the estimator did work
