"""The plug-in controller (runtime/controller.py) and the standalone C zmpg_ctrl_step.

* Fed the welded plant's own states, Controller reproduces simulate()'s motor input,
  ZMP and mode (the plant integrates tau by RK4, the controller exactly: they agree
  to RK4's error, (K dt)^5 / 120 relative).
* The motor integration is the exact solution: checked against a fine quadrature of
  tau' = v - K tau (scipy solve_ivp) and the step mean against the integral.
* The standalone C controller compiled with a C driver gives the same torques as
  Controller on the same measured states.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from helpers import c_compiler, plugin_torques, run_standalone
from zmpguard.runtime.controller import Controller, gravity_torques, motor_constants
from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.library import load_build
from zmpguard.runtime.scenario import load_scenario
from zmpguard.runtime.simulate import simulate


@pytest.fixture(scope="module")
def hum():
    b = load_build("humanoid8")
    # the plug-in against the welded plant's own runs: without the bundled estimator (tests/test_estimation.py)
    sc = load_scenario("one_leg_push", b.joint_names, b.point_names, b.support).with_estimation(None)
    return b, sc


def _short(sc, duration=2.5):
    from dataclasses import replace

    return replace(sc, duration=duration)


def test_controller_reproduces_the_welded_simulation(hum):
    b, sc = hum
    sc = _short(sc)  # includes the 42 N s push at 2 s and its corrective episode
    res = simulate(b, sc)
    ctl = Controller(b, sc)
    ctl.reset(sc.start)
    assert np.allclose(ctl.tau, gravity_torques(b, sc.start), rtol=0, atol=1e-12)
    wired = Controller(b, sc, record=False)  # given the plant's own motor state every step
    tau_err = v_err = 0.0
    for k in range(sc.n_steps):
        v = ctl.step_v(k * sc.dt, res.q[k], res.qd[k])
        v_err = max(v_err, float(np.abs(v - res.v[k]).max() / np.abs(res.v[k]).max()))
        tau_err = max(tau_err, float(np.abs(ctl.tau - res.tau[k + 1]).max()))
        wired.reset(res.q[k], res.qd[k], tau0=res.tau[k])
        vw = wired.step_v(k * sc.dt, res.q[k], res.qd[k])
        assert np.allclose(vw, res.v[k], rtol=1e-12, atol=1e-12 * np.abs(res.v[k]).max())
        assert wired.mode == res.mode[k]
    print(f"free-running: max relative v error {v_err:.2e}, max tau error {tau_err:.2e} N m")
    assert v_err < 5e-5
    h = ctl.history()
    assert np.array_equal(h["mode"].astype(int), res.mode)
    assert np.abs(h["r"] - res.zmp).max() < 1e-6  # m: 1 micrometre
    assert np.any(res.mode != 0)  # the corrective law was exercised
    assert 0 < tau_err < 1e-3  # N m, RK4 vs the exact exponential: small but not zero
    assert ctl.log["r"] == pytest.approx(res.zmp[-1], abs=1e-6) and ctl.zmp == ctl.log["r"]


def test_motor_state_is_the_exact_solution(hum):
    b, sc = hum
    ctl = Controller(b, sc)
    rng = np.random.default_rng(1)
    q = sc.start + 0.02 * rng.standard_normal(b.n)
    qd = 0.3 * rng.standard_normal(b.n)
    ctl.reset(sc.start, tau0=gravity_torques(b, sc.start) + rng.standard_normal(b.n))
    tau0 = ctl.tau
    v = ctl.step_v(0.0, q, qd)
    K, h = motor_constants(b), sc.dt
    ref = solve_ivp(lambda t, x: v - K * x, (0, h), tau0, rtol=1e-12, atol=1e-12, method="DOP853").y[:, -1]
    assert np.allclose(ctl.tau, ref, rtol=1e-10, atol=1e-10)
    # the step mean and a partial mean against quadrature of the closed form
    for s0, s1 in ((0.0, h), (0.25 * h, 0.75 * h)):
        mean = ctl.torque(s0, s1)
        for j in range(b.n):
            f = lambda s, j=j: v[j] / K[j] + (tau0[j] - v[j] / K[j]) * np.exp(-K[j] * s)
            assert mean[j] == pytest.approx(quad(f, s0, s1, epsabs=1e-13)[0] / (s1 - s0), rel=1e-10, abs=1e-10)
    assert np.allclose(ctl.torque(h, h), ctl.tau, rtol=1e-13, atol=1e-12)
    assert np.allclose(ctl.torque(0.0, 0.0), tau0, rtol=0, atol=1e-12)


def test_step_returns_the_mean_torque_and_rejects_bad_input(hum):
    b, sc = hum
    ctl = Controller(b, sc, record=False)
    ctl.reset(sc.start)
    tau = ctl.step(0.0, sc.start, np.zeros(b.n))
    assert np.allclose(tau, ctl.torque(0.0, sc.dt))
    assert ctl.history()["t"].size == 0
    with pytest.raises(SimulationError, match="needs 8 finite values"):
        ctl.reset(np.zeros(3))
    other = load_build("single_joint")
    with pytest.raises(SimulationError, match="another robot"):
        Controller(other, sc)


def test_off_grid_time_samples_the_trajectory(hum):
    b, sc = hum
    a, c = Controller(b, sc), Controller(b, sc)
    for ctl in (a, c):
        ctl.reset(sc.start)
    t = 0.8 + 0.3e-3  # off the 1 ms grid, inside the blend
    des = sc.trajectory.sample(t)[:, 0]
    assert np.array_equal(a.step_v(t, sc.start, np.zeros(b.n)), c.step_v(t, sc.start, np.zeros(b.n), des=des))


@pytest.mark.skipif(c_compiler() is None, reason="no C compiler")
def test_standalone_c_step_matches_the_python_controller(hum, tmp_path):
    b, sc = hum
    sc = _short(sc, 2.2)
    res = simulate(b, sc)
    out = run_standalone(b, sc, res, tmp_path)
    taus, ctl = plugin_torques(b, sc, res)
    scale = np.abs(taus).max()
    assert np.abs(out[:, :b.n] - taus).max() <= 1e-12 * scale
    assert np.abs(out[:, b.n] - ctl.history()["r"]).max() <= 1e-12
