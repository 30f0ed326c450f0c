"""The motors' effort limits (:mod:`zmpguard.runtime.running.motors`), on arrays, and the saturating plants.

Oracles: the saturated motor ``tau' = v - K tau`` with ``|tau| <= L`` integrated by a fine explicit
Euler with the state clipped (independent of the closed form), the unsaturated controller's own mean
torque (bit for bit where no motor saturates), and on each engine (own plant planar and 3-D, MuJoCo planar
and 3-D) the same run without saturation: bitwise equal up to the first saturated sample, beyond the
limit after it, while the saturated run stays within it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import MINI3D, with_joint_fields

from zmpguard.codegen import load_description
from zmpguard.runtime.scenario import load_scenario_for
from zmpguard.runtime.running.motors import (SATURATION_SLACK, effort_limits, first_saturation, held_input,
                                             hold_torques, over_limit, saturated_mean)


def _euler_saturated(tau0: np.ndarray, v: np.ndarray, K: np.ndarray, L: np.ndarray, s1: float,
                     m: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """(mean over [0, s1], end) of the saturated motor by explicit Euler with the state clipped."""
    h = s1 / m
    tau = tau0.copy()
    acc = np.zeros_like(tau)
    B = L + SATURATION_SLACK
    for _ in range(m):
        acc += tau * h
        tau = np.clip(tau + h * (v - K * tau), -B, B)
    return acc / s1, tau


def test_saturated_mean_is_the_clipped_motors_mean_and_the_free_one_bit_for_bit():
    K = np.array([20.0, 50.0, 30.0, 10.0])
    L = np.array([100.0, 150.0, np.inf, 40.0])
    tau0 = np.array([90.0, -140.0, 500.0, 40.0 + SATURATION_SLACK])  # the last one held at its limit
    v = np.array([K[0] * 400.0, -K[1] * 300.0, K[2] * 900.0, K[3] * 80.0])  # all driven outward
    dt = 0.01
    mean, end = _euler_saturated(tau0, v, K, L, dt)
    got = saturated_mean(tau0, v / K, K, 0.0, dt, L)
    assert got == pytest.approx(mean, rel=1e-4)
    assert np.all(np.abs(got[[0, 1, 3]]) < L[[0, 1, 3]] + SATURATION_SLACK + 1e-12)
    assert got[3] == pytest.approx(L[3] + SATURATION_SLACK, abs=1e-12)  # held over the whole step
    # the part of a step: [s0, s1] after the crossing is at the limit, an instant before it is free
    assert saturated_mean(tau0, v / K, K, 0.008, dt, L)[0] == pytest.approx(L[0] + SATURATION_SLACK)
    assert saturated_mean(tau0, v / K, K, 0.0, 0.0, L)[0] == tau0[0]
    # a motor that stays within its limit: the controller's expression, the same bits
    v2 = np.array([K[0] * 50.0, K[1] * 10.0, K[2] * 2.0, 0.0])
    tau2 = np.array([40.0, 0.0, -3.0, 1.0])
    for s0, s1 in ((0.0, dt), (0.002, 0.007), (0.004, 0.004)):
        vK = v2 / K
        f = (np.exp(-K * s0) - np.exp(-K * s1)) / (K * (s1 - s0)) if s1 > s0 else None
        ref = vK + (tau2 - vK) * (f if f is not None else np.exp(-K * s0))
        assert np.array_equal(saturated_mean(tau2, vK, K, s0, s1, L), ref)


def test_saturate_holds_at_the_limit_and_leaves_round_off_of_the_torque_rows_alone():
    L = np.array([100.0, 150.0, np.inf])
    x = np.array([1.0, 2.0, 100.0 + 0.5 * SATURATION_SLACK, -170.0, 1e9])
    tau = x[2:]  # a view, as the plants pass their state's torque block
    assert over_limit(tau, L).tolist() == [False, True, False]
    assert hold_torques(tau, L)
    assert x.tolist() == [1.0, 2.0, 100.0 + 0.5 * SATURATION_SLACK, -(150.0 + SATURATION_SLACK), 1e9]
    assert not hold_torques(tau, L)  # held: nothing more to clip
    t = np.arange(3) * 0.1
    assert first_saturation(t, np.array([[0, 0, 0], [0, 151.0, 0], [200.0, 0, 0]]), L) == (0.1, [0, 1])
    held = np.array([[0, 0, 0], [0, 0, 0], [0, -(150.0 + SATURATION_SLACK), 0]])  # a saturated plant's state
    assert first_saturation(t, held, L) == (0.2, [1])
    assert first_saturation(t, np.zeros((3, 3)), L) == (None, [])


def test_held_input_keeps_a_motor_at_its_limit_and_releases_it_inward():
    K = np.array([20.0, 20.0, 20.0])
    L = np.array([100.0, 100.0, 100.0])
    tau = np.array([100.0 + SATURATION_SLACK, 100.0 + SATURATION_SLACK, 50.0])
    v = np.array([K[0] * 300.0, K[1] * 10.0, K[2] * 300.0])  # outward, inward (released), inside
    out = held_input(tau, v, K, L)
    assert out.tolist() == [K[0] * tau[0], v[1], v[2]]
    assert np.all(v - K * tau != 0) and out[0] - K[0] * tau[0] == 0.0  # tau' = 0 for the held motor


def test_effort_limits_are_the_descriptions_in_joint_order():
    desc = load_description("humanoid8").to_dict()
    lim = effort_limits(desc)
    want = [lk["joint"].get("effort_limit") for lk in desc["links"][1:]]
    assert lim.tolist() == [float(w) if w is not None else np.inf for w in want]
    assert np.isfinite(lim).any()


# ---------------------------------------------------------------- the saturating plants

@pytest.fixture(scope="module")
def mini_build(build_root):
    from zmpguard.runtime.library import load_build

    return load_build(MINI3D, build_root=build_root)


@pytest.fixture(scope="module")
def mini_lateral(mini_build):
    """mini3d pushed sideways at the chest (5 N s at 0.2 s): its ankle roll asks 24 N m, its hip roll 12; with
    both limited to 20 N m the ankle saturates 29 ms after the push, then the hip, and the sole tips."""
    return load_scenario_for(mini_build, MINI_LATERAL)


@pytest.fixture(scope="module")
def hard_push(h8):
    """humanoid8 standing in one_leg_push's first posture, 90 N s at the shoulder at 0.3 s: beyond what its
    motors give (stance knee and hip 250 N m, shoulder 60, elbow 40). The paper's weighted law
    (``one_leg_push_paper``; also the law the rigid build has)."""
    from zmpguard.runtime.scenario import Push, load_scenario
    from zmpguard.runtime.trajectory import PostureTrajectory

    sc = load_scenario("one_leg_push_paper", h8.joint_names, h8.point_names, tuple(h8.support))
    return dataclasses.replace(sc, duration=1.0, trajectory=PostureTrajectory(sc.start),
                               pushes=(Push(0.3, "shoulder", (-90.0, 0.0)),))


MINI_LATERAL = {"name": "mini_lateral", "model": "spatial", "robot": "mini3d", "duration": 2.0, "posture": {},
                "controller": {"law": "nearest"}, "constraints": {"margin": 0.005},
                "pushes": [{"t": 0.2, "point": "chest", "impulse": [0.0, 5.0, 0.0]}]}


def _held_row(summary, t):
    k = int(np.flatnonzero(np.isclose(t, summary["motor_saturated_at"], rtol=0, atol=1e-12))[0])
    return k


def test_a_run_whose_motors_stay_within_their_limits_is_bitwise_the_unsaturated_run(h8, push):
    from zmpguard.runtime.running.simulate import simulate

    sat, free = simulate(h8, push), simulate(h8, push, saturate=False)
    assert sat.summary["motor_saturated_at"] is None and sat.summary["motors_saturated"] == []
    for name in ("q", "qd", "tau", "v", "zmp", "fz"):
        assert np.array_equal(getattr(sat, name), getattr(free, name)), name
    # the controller's torque rows hold the motors below their limits here (torque_limits: true)
    assert np.max(np.abs(sat.tau) - effort_limits(h8.description)) < -1.0


def test_the_own_plant_holds_a_motor_at_its_limit_and_judges_the_saturated_run(h8, hard_push):
    from zmpguard.runtime.running.simulate import simulate
    from zmpguard.runtime.running.verdict import Trunk

    lim = effort_limits(h8.description)
    sat, free = simulate(h8, hard_push, warn=False), simulate(h8, hard_push, warn=False, saturate=False)
    t_s = sat.summary["motor_saturated_at"]
    assert 0.3 < t_s < 1.0 and free.summary["motor_saturated_at"] == t_s  # the sample the free motor passes it
    k = _held_row(sat.summary, sat.t)
    for name in ("q", "qd", "tau"):  # the same run up to the first saturated sample
        assert np.array_equal(getattr(sat, name)[:k], getattr(free, name)[:k]), name
    ok = np.isfinite(sat.tau).all(axis=1)
    assert np.all(np.abs(sat.tau[ok]) <= lim + SATURATION_SLACK)
    assert np.any(np.abs(sat.tau[k]) == lim + SATURATION_SLACK)  # held exactly there
    assert np.nanmax(np.abs(free.tau) - lim) > 100.0  # the free plant's motors give what no motor gives
    # the verdict is the saturated run's: its foot tips; the free plant's does not
    assert sat.summary["foot_tips_at"] is not None and free.summary["foot_tips_at"] is None
    # the Python driver steps the same saturated run, and the lean study verdict judges it the same
    py = simulate(h8, hard_push, warn=False, driver="python")
    assert np.array_equal(py.q, sat.q) and np.array_equal(py.tau, sat.tau)
    v = Trunk(h8, hard_push).verdict(hard_push.pushes)
    assert (v.recovered, v.failure, v.motor_saturated_at) == (False, sat.summary["failure"], t_s)


def test_a_trunk_that_saturates_before_the_push_continues_from_the_push_step(h8, push):
    """The lean verdict's trunk saturates its shoulder motor in the unpushed motion (its limit set to 5.5 N m,
    the controller's torque rows off: from 0.536 s on, in episodes): pushes while the plant steps saturated
    (0.54, 2.0 s) and between episodes (1.2 s) start from the push step in the trunk's mode there, and their
    verdicts, final errors and motor fields equal simulate()'s bit for bit; steps_run counts the steps from
    the push only."""
    from zmpguard.runtime.running.simulate import simulate
    from zmpguard.runtime.running.verdict import Trunk
    from zmpguard.runtime.scenario import Push

    weak = with_joint_fields(h8, {"shoulder": {"effort_limit": 5.5}})
    sc = push.with_law("weighted").with_constraints("torque_limits=off")
    trunk = Trunk(weak, sc)
    assert trunk.sat_row == 536
    for ps, held in ((Push(0.54, "shoulder", (-10.0, 0.0)), True), (Push(1.2, "shoulder", (-30.0, 0.0)), False),
                     (Push(2.0, "shoulder", (-60.0, 0.0)), True)):
        k0 = round(ps.t / sc.dt)
        assert (trunk.modes[k0] >= 0) == held
        v = trunk.verdict([ps], stop_at_failure=False)
        s = simulate(weak, sc.with_pushes([ps]), warn=False).summary
        assert (v.recovered, v.failure, v.motor_saturated_at, v.final_error) == (
            s["recovered"], s["failure"], s["motor_saturated_at"], s["final_error"]), ps
        assert v.steps_run == sc.n_steps - k0


def test_the_3d_own_plant_holds_a_motor_at_its_limit(mini_build, mini_lateral):
    from zmpguard.runtime.running.simulate import simulate

    free = simulate(mini_build, mini_lateral, warn=False)
    assert free.summary["recovered"] and free.summary["motor_saturated_at"] is None  # no limits: none
    assert np.abs(free.tau[:, 0]).max() > 22.0
    weak = with_joint_fields(mini_build, {"ankle_roll": {"effort_limit": 20.0}, "hip_roll": {"effort_limit": 20.0}})
    sat = simulate(weak, mini_lateral, warn=False)
    assert sat.summary["motors_saturated"] == ["ankle_roll", "hip_roll"] and 0.2 < sat.summary["motor_saturated_at"] < 0.3
    k = _held_row(sat.summary, sat.t)
    assert np.array_equal(sat.q[:k], free.q[:k]) and np.array_equal(sat.tau[:k], free.tau[:k])
    assert np.abs(sat.tau[:, 0]).max() == 20.0 + SATURATION_SLACK
    assert sat.summary["tipped"] and not sat.summary["recovered"]  # 20 N m at the ankle and hip rolls do not hold it


@pytest.mark.mujoco
def test_mujoco_gets_the_saturated_motor_torque(h8, hard_push):
    from zmpguard.runtime.contact.mjcf import ContactSettings
    from zmpguard.runtime.contact.validate import MujocoEngine, run_mujoco

    sc = dataclasses.replace(hard_push, duration=0.8)
    eng = MujocoEngine(h8, ContactSettings(friction=sc.friction))
    lim = effort_limits(h8.description)
    sat, free = run_mujoco(eng, sc), run_mujoco(eng, sc, saturate=False)
    t_s = sat.motor_saturated_at
    assert t_s is not None and 0.3 < t_s < 0.8 and "shoulder" in sat.motors_saturated
    k = int(round(t_s / sc.dt))
    assert np.array_equal(sat.q[:k], free.q[:k])  # the same run up to the step in which a motor saturated
    assert np.all(np.abs(sat.tau) <= lim + SATURATION_SLACK)  # the motor torque at each sample
    assert np.max(np.abs(free.tau) - lim) > 50.0 and not np.array_equal(sat.q, free.q)


@pytest.mark.mujoco
def test_mujoco_3d_holds_a_motor_at_its_limit(mini_build, mini_lateral):
    from zmpguard.runtime.contact.validate_spatial import validate_spatial_run

    sc = dataclasses.replace(mini_lateral, duration=0.5)
    weak = with_joint_fields(mini_build, {"ankle_roll": {"effort_limit": 20.0}})
    sat, free = validate_spatial_run(weak, sc), validate_spatial_run(weak, sc, saturate=False)
    s = sat.summary
    assert s["motors_saturated"] == ["ankle_roll"] and 0.2 < s["motor_saturated_at"] < 0.3
    # the plant without limits: when the unclipped torque first passed the limit, the same step
    assert free.summary["motor_saturated_at"] == s["motor_saturated_at"] and free.summary["motors_saturated"]
    k = int(round(s["motor_saturated_at"] / sc.dt)) - 1  # the step in which the ankle roll reached 20 N m
    assert np.array_equal(sat.q[:k + 1], free.q[:k + 1]) and not np.array_equal(sat.q[k + 1], free.q[k + 1])


def test_the_plug_in_controller_holds_its_motor_state_and_the_observers_record(h8, push):
    """Controller.saturate_motors: the motor state the next step starts from is held at the limits, and the
    estimator's record of the step's mean torque is the saturated motors' (Controller.saturated_torque)."""
    from zmpguard.runtime.running.controller import Controller

    ctl = Controller(h8, push, record=False)
    ctl.reset(push.start)
    ctl.step_v(0.0, push.start, np.zeros(h8.n))
    tau = ctl.tau
    lim = np.abs(tau) / 2  # limits every motor of the step is past
    free = ctl.torque(0.0, ctl.dt)
    assert ctl.saturate_motors(lim)
    assert np.array_equal(np.abs(ctl.tau), lim + SATURATION_SLACK)
    mean = ctl.saturated_torque(0.0, ctl.dt, lim)
    assert np.all(np.abs(mean) <= lim + SATURATION_SLACK) and not np.array_equal(mean, free)
    assert ctl.estimator is not None and np.array_equal(ctl.estimator.h_tbar[0], mean)  # the bundled estimator
    assert not ctl.saturate_motors(lim)  # held: nothing more to clip
