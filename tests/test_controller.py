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

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from helpers import plugin_torques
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


def _cc() -> str | None:
    return shutil.which("cc") or shutil.which("gcc")


_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "controller.h"
int main(int argc, char** argv) {
  FILE* f = fopen(argv[1], "rb");
  FILE* g = fopen(argv[2], "wb");
  double p[ZMPG_CTRL_NP], q0[ZMPG_CTRL_N], row[2 * ZMPG_CTRL_N + ZMPG_CTRL_NDES], tau[ZMPG_CTRL_N];
  long steps, k;
  zmpg_ctrl c;
  if (!f || !g || argc < 3) return 3;
  if (fread(&steps, sizeof steps, 1, f) != 1 || fread(p, sizeof(double), ZMPG_CTRL_NP, f) != ZMPG_CTRL_NP
      || fread(q0, sizeof(double), ZMPG_CTRL_N, f) != ZMPG_CTRL_N) return 4;
  if (zmpg_ctrl_init(&c, p) || zmpg_ctrl_reset(&c, q0, NULL, NULL)) return 5;
  for (k = 0; k < steps; ++k) {
    if (fread(row, sizeof(double), 2 * ZMPG_CTRL_N + ZMPG_CTRL_NDES, f) != 2 * ZMPG_CTRL_N + ZMPG_CTRL_NDES) return 6;
    if (zmpg_ctrl_step(&c, row, row + ZMPG_CTRL_N, row + 2 * ZMPG_CTRL_N, tau)) return 7;
    fwrite(tau, sizeof(double), ZMPG_CTRL_N, g);
    fwrite(&c.log[ZMPG_LOG_R], sizeof(double), 1, g);
  }
  fclose(f);
  fclose(g);
  return 0;
}
"""


def run_standalone(b, sc, res, tmp_path: Path) -> np.ndarray:
    """Compile the build's standalone C controller with ``_DRIVER`` and run it on the measured
    (q, q') of ``res``; returns one row per step: the torque command and the logged ZMP r."""
    sta = Path(b.path) / "standalone"
    (tmp_path / "drv.c").write_text(_DRIVER)
    exe = tmp_path / "drv"
    subprocess.run([_cc(), "-std=c99", "-O2", f"-I{sta}", "-o", str(exe), str(tmp_path / "drv.c"),
                    str(sta / "controller.c"), str(sta / "zmpg_controller_gen.c"), "-lm"], check=True,
                   capture_output=True)
    N = sc.n_steps
    des = sc.trajectory.sample(np.arange(N) * sc.dt)
    with open(tmp_path / "in.bin", "wb") as f:
        np.array([N], dtype=np.int64).tofile(f)
        sc.params(b).astype(float).tofile(f)
        sc.start.astype(float).tofile(f)
        np.hstack([res.q[:N], res.qd[:N], des.T]).astype(float).tofile(f)
    subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    return np.fromfile(tmp_path / "out.bin").reshape(N, b.n + 1)


@pytest.mark.skipif(_cc() is None, reason="no C compiler")
def test_standalone_c_step_matches_the_python_controller(hum, tmp_path):
    b, sc = hum
    sc = _short(sc, 2.2)
    res = simulate(b, sc)
    out = run_standalone(b, sc, res, tmp_path)
    taus, ctl = plugin_torques(b, sc, res)
    scale = np.abs(taus).max()
    assert np.abs(out[:, :b.n] - taus).max() <= 1e-12 * scale
    assert np.abs(out[:, b.n] - ctl.history()["r"]).max() <= 1e-12
