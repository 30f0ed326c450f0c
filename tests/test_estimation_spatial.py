"""The disturbance estimator of spatial (3-D) builds, on mini3d (cheap), against independent checks.

* ``beta = n - M' q'`` against central finite differences of ``M(q)``: in tests/test_estimation.py (both kinds);
* the ground wrench with the two ankle joints transmitting given torques: the RNEA's wrench plus
  ``E(q) (tau - tau_model)`` at random states, ``E`` the roll axis and the rolled pitch axis in the
  moment rows;
* the observer on the model's own RK4 plant with a known constant joint torque ``d0``: the estimate
  converges to ``d0``; the posture offset is the closed form ``(K_A/K_P) M^-1 d0`` without it and
  vanishes with it;
* estimation on with every gain 0 gives the commands of estimation off, bit for bit (a pushed run);
* on MuJoCo with a 10 % heavier torso: the estimator's moment about both ankle axes (roll, pitch)
  equals the sole's measured contact moment (the force differs by the extra weight, which no joint torque sees),
  and with the measured wrench fused the corrected normal force is MuJoCo's;
* the ``estimation:`` block of a 3-D scenario: parsed, round-tripped, valid against the schema, and
  the robust margin per polygon edge: the two-axis ankle's axes, the derivation's worst case by the moment
  balance about both axes, the packed edge offsets, one-line refusals.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from helpers import MINI3D, MINI3D_FOOT, flat, run_with_disturbance
from zmpguard.codegen.estimation import root_torque_map
from zmpguard.codegen.spatial import build_spatial_model, spatial_rnea, transmitting_joints
from zmpguard.codegen.spatial_description import parse_spatial
from zmpguard.runtime.controller import Controller
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.scenario import load_scenario_for

#: mini3d standing upright (CoM over the ankle), pushed forward at the chest at 0.3 s
HELD = {"name": "mini_held", "model": "spatial", "robot": "mini3d", "duration": 3.0, "posture": {},
        "controller": {"law": "nearest"}, "constraints": {"margin": 0.005}, "pushes": []}


@pytest.fixture(scope="module")
def mini_model():
    return build_spatial_model(parse_spatial(MINI3D))


@pytest.fixture(scope="module")
def mini_build(build_root):
    from zmpguard.runtime.library import load_build

    return load_build(MINI3D, build_root=build_root)


def _scenario(build, est=None, **kw):
    d = {**HELD, **kw}
    if est is not None:
        d["estimation"] = est
    return load_scenario_for(build, d)


def test_the_spatial_transmitted_torque_map_is_the_two_ankle_axes(mini_model):
    m = mini_model
    n = m.n
    assert transmitting_joints(m.description) == [0, 1]  # ankle roll on the sole, then ankle pitch
    th = 0.3
    E = root_torque_map(m, [th, -0.4, 0.2, 0.5])
    want = np.zeros((6, n))
    want[3, 0] = 1.0  # ankle_roll (axis +x) sits on the sole: its torque is the ground's moment n_x
    want[4:, 1] = (np.cos(th), np.sin(th))  # ankle_pitch's axis (+y of the rolled ankle link)
    assert np.allclose(E, want, rtol=0, atol=1e-15)
    q, qd, qdd, t = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd", "t"))
    _, w_t, _ = spatial_rnea(m.description, q, qd, qdd, transmitted=t)
    f = ca.Function("w_t", [q, qd, qdd, t], [w_t])
    rng = np.random.default_rng(4)
    for _ in range(4):
        x = [rng.uniform(-1, 1, n) for _ in range(3)]
        tau = rng.uniform(-50, 50, n)
        tau_m = flat(m.inverse_dynamics(*x))
        w = flat(m.ground_wrench(*x))
        E = root_torque_map(m, x[0])
        assert np.allclose(flat(f(*x, tau)), w + E @ (tau - tau_m), rtol=1e-12, atol=1e-9)
        assert np.abs(tau - tau_m)[0] > 1.0  # the check is not vacuous


def _run(build, sc, d0, steps, push_at=None):
    """:func:`helpers.run_with_disturbance`; a push at ``push_at``: the ankle pitch's and the hip pitch's rates jump."""
    return run_with_disturbance(build, sc, d0, steps, 0, push_at, np.array([0.0, 0.15, 0.0, -0.3]))


def test_the_observer_recovers_an_injected_joint_torque_and_the_posture_converges(mini_build):
    b = mini_build
    n = b.n
    d0 = np.array([1.5, -2.0, 0.8, 1.2])  # N m, a few % of the gravity torques
    off = _scenario(b)
    Q, _, _ = _run(b, off, d0, 3000)
    M = np.array(b.function("mass_matrix")(Q[-1])).reshape(n, n)
    KP, KA = off.controller_params(b.joint_names).KP, off.controller_params(b.joint_names).KA
    offset = (KA / KP) * np.linalg.solve(M, d0)
    assert np.abs((Q[-1] - off.start) - offset).max() < 1e-3 * np.abs(offset).max()
    assert np.abs(Q[-1] - off.start).max() > 5e-3
    on = _scenario(b, {"observer_gain": 20.0, "source": "joints"})
    Q2, _, ctl = _run(b, on, d0, 3000)
    assert np.abs(Q2[-1] - on.start).max() < 1e-5
    assert np.allclose(ctl.estimator.d_hat, d0, rtol=0, atol=1e-4)
    # the model's wrench with the estimate (source joints: no correction) is the plant's own
    qdd = flat(b.function("forward_dynamics")(Q2[-1], np.zeros(n), ctl.tau + d0))
    assert np.allclose(ctl.estimator.w_model, flat(b.function("ground_wrench")(Q2[-1], np.zeros(n), qdd)),
                       atol=1e-3)


def test_estimation_with_every_gain_zero_gives_todays_commands_bit_for_bit(mini_build):
    b = mini_build
    pushes = [{"t": 0.3, "point": "chest", "impulse": [6.0, 2.0, 0.0]}]
    off = _scenario(b, pushes=pushes)
    inert = _scenario(b, {"observer_gain": 0.0, "wrench_gain": 0.0}, pushes=pushes)
    _, V0, _ = _run(b, off, np.zeros(b.n), 800, push_at=300)
    _, V1, ctl = _run(b, inert, np.zeros(b.n), 800, push_at=300)
    assert np.array_equal(V0, V1) and ctl.estimator is not None
    assert np.abs(V0).max() > 10.0


def test_the_3d_block_parses_and_round_trips(mini_build):
    import jsonschema

    from zmpguard.runtime.schemas import load_schema

    b = mini_build
    sc = _scenario(b, {"observer_gain": 15.0, "delay": 2})
    assert sc.estimation.enabled and sc.estimation.observer_gain == 15.0 and sc.estimation.delay == 2
    back = load_scenario_for(b, sc.to_dict())
    assert back.estimation == sc.estimation
    jsonschema.validate(sc.to_dict(), load_schema("spatial_scenario"))
    assert "estimation" not in _scenario(b).to_dict()
    with pytest.raises(ScenarioError, match=r"estimation\.observer_gain"):
        _scenario(b, {"observer_gain": -1})


def test_the_ankle_axes_of_a_two_axis_ankle_and_the_refusals():
    from zmpguard.runtime.setup.estimation import ankle_axes

    assert ankle_axes(MINI3D) == ((0.0, 0.0), (0.08, 0.08))
    links = [dict(lk) for lk in MINI3D["links"]]
    # the roll joint off the sole origin and turned by 90 deg about z (its x axis now the sole's y: pitch),
    # the second joint 1 cm up and along its link's y (the sole's -x: roll)
    links[1] = {**links[1], "joint": {**links[1]["joint"], "origin": [0.01, 0.02, 0.08], "rpy": [0, 0, np.pi / 2]}}
    links[2] = {**links[2], "joint": {**links[2]["joint"], "origin": [0.0, 0.005, 0.01], "axis": [0, 1, 0]}}
    (ax, ay), (zx, zy) = ankle_axes({**MINI3D, "links": links})
    # pitch (the first joint): x 0.01, z 0.08; roll (the second, at (0.01 - 0.005, 0.02, 0.09)): y 0.02, z 0.09
    assert (ax, ay, zx, zy) == pytest.approx((0.01, 0.02, 0.08, 0.09), abs=1e-12)
    one_axis = {**MINI3D, "links": MINI3D["links"][:2] + [{**MINI3D["links"][3], "parent": "ankle"}]}
    one_axis["links"][2] = {**one_axis["links"][2], "joint": {**one_axis["links"][2]["joint"], "axis": [1, 0, 0]}}
    with pytest.raises(ScenarioError, match="axes along the sole") as e:
        ankle_axes(one_axis)
    assert e.value.field == "estimation.uncertainty.mass" and "\n" not in str(e.value)


def test_the_3d_robust_margin_keeps_the_real_zmp_inside_every_edge(mini_build):
    """At the tightened edge, any wrench with the friction pyramid's force and a robot up to eps lighter or heavier
    (the moments about both ankle axes the applied torques', the force scaled): the real ZMP, solved from the
    moment balance about the two axes (cross products, not the margin's formula), stays inside the edge; the
    worst case reaches it. The scenario packs the margins into the controller's edge offsets."""
    import jsonschema

    from zmpguard.runtime.schemas import load_schema
    from zmpguard.runtime.setup.estimation import ankle_axes, robust_edge_margins
    from zmpguard.runtime.spatial import polygon_edges

    rng = np.random.default_rng(5)
    eps, mu = 0.05, 0.8
    links = [dict(lk) for lk in MINI3D["links"]]
    links[1] = {**links[1], "joint": {**links[1]["joint"], "origin": [0.012, -0.01, 0.08]}}
    links[2] = {**links[2], "joint": {**links[2]["joint"], "origin": [0.006, 0.0, 0.015]}}
    axes = ankle_axes({**MINI3D, "links": links})
    a_r, a_p = np.array([0.012, -0.01, 0.08]), np.array([0.018, -0.01, 0.095])  # roll (x), pitch (y) axis points
    E, d = polygon_edges(np.asarray(MINI3D_FOOT), 0.005)
    m = robust_edge_margins(axes, E, d, eps, mu)
    worst = np.full(len(d), -np.inf)
    for i, (n, di) in enumerate(zip(E, d)):
        t = np.array([-n[1], n[0]])
        for _ in range(400):
            p = n * (di - m[i]) + t * rng.uniform(-0.05, 0.05)  # the model's ZMP on the tightened edge
            f = np.array([*(rng.choice([-1.0, 1.0], 2) * mu * rng.uniform(0.7, 1.0, 2)), 1.0]) * 400.0
            P = np.array([p[0], p[1], 0.0])
            tau_r = np.cross(P - a_r, f)[0]  # the applied torques: the moments about the two axes
            tau_p = np.cross(P - a_p, f)[1]
            for e in (-eps, eps):
                g = (1 + e) * f

                def balance(x, g=g):  # the moments of the ground wrench about the two axes, ZMP at x
                    X = np.array([x[0], x[1], 0.0])
                    return np.array([np.cross(X - a_r, g)[0], np.cross(X - a_p, g)[1]])

                F0 = balance(np.zeros(2))
                J = np.column_stack([balance(np.eye(2)[k]) - F0 for k in range(2)])
                q = np.linalg.solve(J, np.array([tau_r, tau_p]) - F0)  # the real ZMP
                worst[i] = max(worst[i], n @ q - di)
    assert np.all(worst <= 1e-12), worst
    assert np.all(worst > -0.01 * m), (worst, m)  # reached within 1 % of the margin (3 um): not loose
    sc = _scenario(mini_build, {"uncertainty": {"mass": eps}}, constraints={"margin": 0.005})
    assert sc.ankle == ((0.0, 0.0), (0.08, 0.08))
    _, d_ctl = polygon_edges(np.asarray(MINI3D_FOOT), sc.edge_margin(MINI3D_FOOT))
    m0 = robust_edge_margins(sc.ankle, E, d, eps, sc.mu)
    np.testing.assert_allclose(d_ctl, d - m0, atol=1e-15)
    assert np.all(m0 > 0.006)
    from zmpguard.runtime.params import offsets

    o, k = offsets(mini_build.param_layout)["edge_d"]
    np.testing.assert_allclose(sc.params(mini_build)[o:o + k], d - m0, atol=1e-15)  # what the controller gets
    jsonschema.validate(sc.to_dict(), load_schema("spatial_scenario"))
    back = load_scenario_for(mini_build, sc.to_dict())
    np.testing.assert_array_equal(back.edge_margin(MINI3D_FOOT), sc.edge_margin(MINI3D_FOOT))
    with pytest.raises(ScenarioError, match="friction condition") as e:
        _scenario(mini_build, {"uncertainty": {"mass": eps}}, constraints={"enabled": ["contact"]}).edge_margin(
            MINI3D_FOOT)
    assert e.value.field == "estimation.uncertainty.mass"


@pytest.mark.mujoco
def test_the_3d_robust_margin_keeps_mujocos_cop_inside_with_every_link_10_percent_lighter(mini_build):
    """MuJoCo's mini3d 10 % lighter than the controller's model, pushed forward at the chest (8 N s) so that the
    ZMP is held at the toe edge: with no margin the real CoP runs to the sole's edge (5 mm past the admissible
    polygon) and the sole rocks; with ``uncertainty.mass = 0.1`` it stays inside the admissible polygon."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.validate_spatial import validate_spatial_run
    from zmpguard.runtime.spatial import polygon_edges
    from zmpguard.runtime.studies.robustness import parse_perturbation

    b = mini_build
    world = parse_perturbation("mass=-10%", b).described(b.description)
    E, d_adm = polygon_edges(np.asarray(MINI3D_FOOT), 0.005)
    out = {}
    for eps in (0.0, 0.1):
        sc = _scenario(b, {"uncertainty": {"mass": eps}}, duration=1.0,
                       pushes=[{"t": 0.3, "point": "chest", "impulse": [8.0, 0.0, 0.0]}])
        run = validate_spatial_run(b, sc, world=world)
        t = run.t[:len(run.cop)]
        keep = np.isfinite(run.cop).all(axis=1) & (t > 0.33)  # after the push's window
        out[eps] = (float((run.cop[keep] @ E.T - d_adm).max()), run.summary["max_tilt_deg"])
    assert out[0.0][0] > 4e-3 and out[0.0][1] > 0.5, out  # 5.0 mm: the CoP on the sole's toe edge, 1.1 deg
    assert out[0.1][0] < 0.0 and out[0.1][1] < 0.1, out  # 6.9 mm inside the admissible polygon, 0.05 deg


@pytest.mark.mujoco
def test_the_estimators_ground_wrench_against_mujocos_contact_with_a_heavier_torso(mini_build):
    """Through the robustness rows of a 3-D robot (MuJoCo's robot the description with the torso's mass and
    inertia 10 % up, the controller keeping its model): the estimator's moment about both ankle axes is the
    sole's measured one, its force is off by the extra weight, and the posture converges (not without it)."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.studies.robustness import parse_perturbation, run_row

    b = mini_build
    torso = next(lk for lk in b.description["links"] if lk["name"] == "torso")
    dW = 0.1 * float(torso["mass"]) * 9.81
    z_a = 0.08  # the ankle-roll joint's height on the sole

    def ankle_moment(w):  # (n_x, n_y) about the ankle (0, 0, z_a) from the wrench about the sole origin
        return np.array([w[3] + z_a * w[1], w[4] - z_a * w[0]])

    lean = {"ankle_pitch": -0.05, "hip_pitch": 0.15}  # the torso's weight has a lever at the hip and the ankle
    sc = _scenario(b, {"observer_gain": 20.0}, duration=1.5, posture=lean)
    heavy = parse_perturbation("mass.torso=+10%", b)
    off = run_row(b, sc, heavy, "off")
    on = run_row(b, sc, heavy, "on")
    est = on["estimator"]
    w_m, w_meas = np.array(est["w_model"]), np.array(est["wrench_measured"])
    # N m: the moment about both ankle axes from the applied torques (the light ankle link's terms the model's)
    assert np.abs(ankle_moment(w_m) - ankle_moment(w_meas)).max() < 0.05
    assert abs(ankle_moment(w_meas)[1]) > 2.0  # the leaning posture's pitch moment: the check is not vacuous
    assert w_m[2] - w_meas[2] == pytest.approx(-dW, abs=2.0)  # the weight no joint torque sees
    assert on["recovered"] and on["final_error"] < 1e-3 < 0.01 < off["final_error"] and "estimator" not in off
    print(f"ankle moment error {ankle_moment(w_m) - ankle_moment(w_meas)} N m, f_z error "
          f"{w_m[2] - w_meas[2]:+.2f} N (the extra weight {dW:.2f} N), posture error {on['final_error']:.2e} "
          f"rad (without the estimator {off['final_error']:.4f})")
    fused = run_row(b, sc, parse_perturbation("mass.torso=+10%;wrench", b), "on")["estimator"]
    w_f = np.array(fused["w_model"]) + np.array(fused["e_w"])
    assert fused["measured_wrench"] and abs(w_f[2] - fused["wrench_measured"][2]) < 0.5  # N: the measured force fused
