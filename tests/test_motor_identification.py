"""The motor constants identified from measured motor torques (codegen/estimation.py, "The motors' constants";
runtime/running/estimator.py's MotorIdentification; Controller.step_v's ``torque``).

Each derived quantity against something independent:

* the exact motor map and the input that makes another motor end the step where the model's does: against
  scipy's ODE solver on ``tau' = v - K tau``;
* the identification: on torques that scipy's solver produces for motors 20 % off (with and without sensor
  noise) it converges to the real constants; a joint whose torque vanishes keeps the description's;
* the closed loop: humanoid8 standing on its own model with every motor 20 % stiffer, integrated here with the
  real motors' torque in closed form at each RK4 stage: without the measured torques the posture drifts off,
  with them the constants are identified and the posture and the real torque are the model's (the observer
  keeps what is left of the motors' error, a few mN m);
* given the model's own motor state as the measurement, the commands are today's to rounding; not given, bit
  for bit (tests/test_estimation.py).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from helpers import flat
from zmpguard.codegen.estimation import motor_identification_function, motor_input_function
from zmpguard.runtime.controller import Controller
from zmpguard.runtime.running.controller import motor_constants
from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.params import motor_param_layout, motor_state_layout, layout_size

DT = 1e-3


def _ode_end(tau0, v, K, h=DT):
    """The motor torque after ``h`` s by scipy's solver (an oracle independent of the closed form)."""
    sol = solve_ivp(lambda t, x: v - K * x, (0.0, h), np.asarray(tau0, float), rtol=1e-12, atol=1e-12,
                    dense_output=True)
    return sol.y[:, -1], sol


def _mp(gain=10.0, floor=0.1, dt=DT):
    return np.array([np.exp(-gain * dt), (dt * floor) ** 2, 0.5, 2.0, dt])


def _model_end(tau, v, K):
    return np.exp(-K * DT) * tau - np.expm1(-K * DT) / K * v


def test_the_layouts_match_the_generated_functions():
    f = motor_identification_function(3)
    assert f.size1_in(4) == layout_size(motor_state_layout(3))
    assert f.size1_in(6) == layout_size(motor_param_layout(3))


def test_the_input_for_another_motor_ends_the_step_where_the_models_does():
    fm = motor_input_function(3)
    K, K_real = np.array([100.0, 100.0, 60.0]), np.array([120.0, 80.0, 60.0])
    tau, v = np.array([150.0, -40.0, 3.0]), np.array([2.0e4, -3.0e3, 900.0])
    v_sent, end = (flat(x) for x in fm(tau, v, K, K_real, DT))
    model_end, _ = _ode_end(tau, v, K)
    real_end, _ = _ode_end(tau, v_sent, K_real)
    assert np.allclose(end, model_end, rtol=1e-10, atol=1e-9)
    assert np.allclose(real_end, model_end, rtol=1e-10, atol=1e-9)
    assert v_sent[2] == pytest.approx(v[2], rel=1e-12)  # a motor as modelled gets the controller's input
    assert abs(v_sent[0] - v[0]) > 0.01 * abs(v[0])


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_the_identification_converges_to_the_real_constants(noise):
    """Torques from scipy's solver for motors 20 % off, measured with and without noise (N m); the regressor's
    instrument is what the runtime gives it: the previous sample's prediction through the current estimate."""
    fi = motor_identification_function(4)
    K = np.full(4, 100.0)
    K_real = np.array([120.0, 80.0, 100.0, 130.0])
    rng = np.random.default_rng(7)
    st = np.concatenate([K, np.full(4, (DT * 0.1) ** 2 / (1 - np.exp(-10.0 * DT)))])
    hold = np.array([150.0, -60.0, 20.0, 0.0])  # the last joint holds nothing: no information
    tau = hold.copy()
    meas, pred = tau + rng.normal(0.0, noise, 4), tau.copy()
    for k in range(600):
        v = K_real * hold + rng.normal(0.0, 2.0e3, 4) * np.array([1, 1, 1, 0])
        tau, _ = _ode_end(tau, v, K_real)
        m1 = tau + rng.normal(0.0, noise, 4)
        st = flat(fi(meas, m1, v, pred, st, K, _mp())[0])
        pred = _model_end(meas, v, st[:4])  # what the model expects at the next sample from this one
        meas = m1
    K_hat = st[:4]
    tol = 1e-5 if noise == 0 else 2e-3
    assert np.allclose(K_hat[:3], K_real[:3], rtol=tol)
    if noise == 0:
        assert K_hat[3] == 100.0  # no torque: the described constant
    else:  # no torque, only noise: an unbiased random walk (std about 20 1/s here), not pushed to the clamp
        assert 60.0 < K_hat[3] < 140.0
    assert np.all(st[4:] > 0)


def _real_motor_run(build, sc, K_real, steps, measured):
    """humanoid8 on its own dynamics with motors of constants ``K_real``: RK4 on (q, q') with the real motors'
    torque in closed form at each stage (``tau' = v - K_real tau``, v held), the controller given
    the measured torques when ``measured``. Returns the last state, the real torque and the controller."""
    n = build.n
    fd = build.function("forward_dynamics")
    ctl = Controller(build, sc, record=False)
    ctl.reset(sc.start)
    q, qd, tau = np.array(sc.start, float), np.zeros(n), ctl.tau

    def acc(qq, vv, tt):
        return flat(fd(qq, vv, tt))

    for k in range(steps):
        v = ctl.step_v(k * sc.dt, q, qd, torque=tau if measured else None)
        vK = v / K_real

        def tq(s):
            return vK + (tau - vK) * np.exp(-K_real * s)

        h = sc.dt
        a1 = acc(q, qd, tq(0.0))
        q2, v2 = q + 0.5 * h * qd, qd + 0.5 * h * a1
        a2 = acc(q2, v2, tq(0.5 * h))
        q3, v3 = q + 0.5 * h * v2, qd + 0.5 * h * a2
        a3 = acc(q3, v3, tq(0.5 * h))
        q4, v4 = q + h * v3, qd + h * a3
        a4 = acc(q4, v4, tq(h))
        q = q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4)
        qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        tau = tq(h)
    return q, qd, tau, ctl


@pytest.fixture(scope="module")
def standing(h8, push):
    from zmpguard.runtime.trajectory import PostureTrajectory

    return replace(push, duration=1.5, trajectory=PostureTrajectory(push.start, []), pushes=())


@pytest.mark.timeout(120)
def test_measured_torques_identify_stiffer_motors_and_keep_the_posture(h8, standing):
    K = motor_constants(h8)
    K_real = 1.2 * K
    q_off, _, _, _ = _real_motor_run(h8, standing, K_real, 1500, measured=False)
    q_on, qd_on, tau_on, ctl = _real_motor_run(h8, standing, K_real, 1500, measured=True)
    start = np.asarray(standing.start)
    assert np.abs(q_off - start).max() > 5e-3  # the estimator alone reads the motors' error as the links'
    assert np.abs(q_on - start).max() < 2e-4
    assert np.abs(qd_on).max() < 1e-3
    # joints that hold a torque identify their motor; the real torque is the model's motor state
    held = np.abs(tau_on) > 5.0
    assert held.sum() >= 4
    assert np.allclose(ctl.motors.K_hat[held], K_real[held], rtol=2e-3)
    assert np.allclose(ctl.tau, tau_on, rtol=1e-3, atol=0.05)
    assert np.abs(ctl.estimator.d_hat).max() < 0.5  # N m: nothing left for the links' estimate


def test_the_models_own_torques_give_todays_commands(h8, standing):
    sc = replace(standing, duration=0.3)
    outs = []
    for measured in (False, True):
        ctl = Controller(h8, sc, record=False)
        ctl.reset(sc.start)
        plant = h8.function("plant_step")
        xp = np.concatenate([sc.start, np.zeros(h8.n), ctl.tau])
        V = []
        for k in range(sc.n_steps):
            V.append(ctl.step_v(k * sc.dt, xp[:h8.n], xp[h8.n:2 * h8.n], torque=xp[2 * h8.n:] if measured else None))
            xp = flat(plant(xp, V[-1], sc.dt))
        outs.append(np.array(V))
    assert np.allclose(outs[0], outs[1], rtol=1e-9, atol=1e-6 * np.abs(outs[0]).max())
    K = motor_constants(h8)
    assert np.allclose(ctl.motors.K_hat, K, rtol=1e-9)  # the model's motors identify as themselves


def test_measured_torques_are_refused_where_they_cannot_run(h8, standing):
    off = standing.with_estimation(None)
    ctl = Controller(h8, off)
    ctl.reset(off.start)
    with pytest.raises(SimulationError, match="estimation"):
        ctl.step_v(0.0, off.start, np.zeros(8), torque=ctl.tau)
    late = Controller(h8, standing)
    late.reset(standing.start)
    late.step_v(0.0, standing.start, np.zeros(8), torque=late.tau)
    with pytest.raises(SimulationError, match="every step"):
        late.step_v(standing.dt, standing.start, np.zeros(8))
    delayed = standing.with_estimation(replace(standing.estimation, delay=2))
    ctl = Controller(h8, delayed)
    ctl.reset(delayed.start)
    with pytest.raises(SimulationError, match="delay"):
        ctl.step_v(0.0, delayed.start, np.zeros(8), torque=ctl.tau)
