"""The motors' effort limits (:mod:`zmpguard.runtime.running.motors`), on arrays, and the saturating plants.

Oracles: the saturated motor ``tau' = v - K tau`` with ``|tau| <= L`` integrated by a fine explicit
Euler with the state clipped (independent of the closed form), the unsaturated controller's own mean
torque (bit for bit where no motor saturates).
"""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.codegen import load_description
from zmpguard.runtime.running.motors import (SATURATION_SLACK, effort_limits, first_saturation, held_input,
                                             over_limit, saturate, saturated_mean)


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
    assert saturate(tau, L)
    assert x.tolist() == [1.0, 2.0, 100.0 + 0.5 * SATURATION_SLACK, -(150.0 + SATURATION_SLACK), 1e9]
    assert not saturate(tau, L)  # held: nothing more to clip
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
