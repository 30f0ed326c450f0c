"""The paper's switching law (12) for the new conditions, in closed loop (issue 9).

The single-joint robot, its ankle limited to +-0.02 rad (or its motor torque to 70 %
of what the pushes need), pushed one way and then the other: the condition switches
on at both edges. On every step the paper's
rule is checked against the invariance function computed here in closed form from
the logged state (not the controller's AD): the condition is imposed exactly when
``y >= 0`` and ``y'(u_nom) >= 0``, and then ``y' = -gamma y``. The same for the speed
and friction limits (and the motor input limit, which is never switched) on an ankle
swung fore and back and pushed."""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.runtime.library import load_build
from zmpguard.runtime.params import KINDS
from zmpguard.runtime.scenario import load_scenario
from zmpguard.runtime.simulate import simulate
from helpers import flat, with_joint_fields

SCENARIO = """
name: ankle_limit_paper
robot: single_joint
duration: 3.0
dt: 0.001
start: {ankle: 0.0}
trajectory: []
gains: {omega: 10.0}
controller: {law: nearest, switching: paper, gamma: 50.0}
bounds: [-0.1, 0.1]
constraints: {joint_limits: true, limits: {ankle: [-0.02, 0.02]}}
pushes:
  - {t: 0.5, point: tip, impulse: [0.05, 0.0]}
  - {t: 1.5, point: tip, impulse: [-0.05, 0.0]}
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    b = load_build("single_joint")
    path = tmp_path_factory.mktemp("paper") / "ankle_limit_paper.yaml"
    path.write_text(SCENARIO)
    sc = load_scenario(str(path), b.joint_names, b.point_names, tuple(b.support))
    return sc, simulate(b, sc)


def test_paper_switching_of_the_joint_limit_on_both_edges(run):
    sc, res = run
    S = res.summary
    lam, gamma = sc.constraints.joint_limit_rate, sc.controller.gamma
    lo, hi = sc.constraints.limits["ankle"]
    N = res.u.shape[0]
    q, qd, qdd = res.q[:N, 0], res.qd[:N, 0], res.qdd[:N, 0]
    u, u_nom = res.u[:, 0], res.u_nom[:, 0]
    act = res.active[:, KINDS.index("position")] > 0.5
    assert not np.any(res.mode != 0)  # the ZMP stays inside: the joint limit alone acts

    def invariance(sgn: float, edge: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """h = +-(q - edge) <= 0: y = h + 2 h'/lam + h''/lam^2 and its rate under u and u_nom."""
        y = sgn * (q - edge) + 2 * sgn * qd / lam + sgn * qdd / lam**2
        base = sgn * qd + 2 * sgn * qdd / lam  # the jerk enters as +-u / lam^2
        return y, base + sgn * u / lam**2, base + sgn * u_nom / lam**2

    ys = {sgn: invariance(sgn, edge) for sgn, edge in ((1.0, hi), (-1.0, lo))}
    for sgn in (1.0, -1.0):
        y, rate, rate_nom = ys[sgn]
        side = act & (y > ys[-sgn][0])  # the edge the joint is nearer to (in y)
        assert side.sum() >= 10, f"the {'upper' if sgn > 0 else 'lower'} edge never switched on"
        # imposed exactly where the paper's rule (12) says (away from round-off at y = 0)
        rule = (y >= 0) & (rate_nom >= 0)
        clear = (np.abs(y) > 1e-12) & (y > ys[-sgn][0])
        assert np.array_equal(side[clear], rule[clear])
        # and there the law: y' = -gamma y
        np.testing.assert_allclose(rate[side], -gamma * y[side], rtol=1e-9, atol=1e-9)
    # off the condition the control is nominal
    np.testing.assert_array_equal(u[~act], u_nom[~act])
    # the joint's real limit holds: the law brings y back to 0 from above within a few
    # steps, so h stays below 0 (both pushes carry the joint near its limits)
    assert lo < q.min() < 0.75 * lo and 0.75 * hi < q.max() < hi and S["max_joint_limit_violation"] == 0.0
    assert S["switching"] == "paper" and S["recovered"] and S["infeasible_steps"] == 0


def test_paper_switching_of_the_torque_limit_on_both_edges(run):
    """The motor torque limit (relative degree one through tau' = v - K tau) at 70 % of
    the torque the pushes need, paper switching: imposed exactly by rule (12) on both
    edges, and there tau' = -gamma (|tau| - tau_max), checked from the logged v and the
    model's inertia (not the controller's AD)."""
    sc0, _ = run
    b = load_build("single_joint")
    sc = sc0.with_constraints("joint_limits=off")
    free = simulate(b, sc)
    tau_max = 0.7 * float(np.max(np.abs(free.tau)))
    limited = with_joint_fields(b, effort_limit=tau_max)
    desc = limited.description
    res = simulate(limited, sc.with_constraints("torque_limits=on"))
    S = res.summary
    gamma = sc.controller.gamma
    K = float(next(lk["joint"]["K"] for lk in desc["links"] if lk.get("joint")))  # the motor's 1/s
    N = res.u.shape[0]
    tau, v, u, u_nom = res.tau[:N, 0], res.v[:, 0], res.u[:, 0], res.u_nom[:, 0]
    M = np.array([float(flat(b.function("mass_matrix")(q))[0]) for q in res.q[:N, 0]])
    act = res.active[:, KINDS.index("torque")] > 0.5
    for sgn in (1.0, -1.0):
        y = sgn * tau - tau_max
        rate = sgn * (v - K * tau)
        rate_nom = sgn * (v + M * (u_nom - u) - K * tau)  # v is affine in u with slope M
        side = act & (sgn * tau > 0)
        assert side.sum() >= 10, f"the {'upper' if sgn > 0 else 'lower'} torque limit never switched on"
        clear = (np.abs(y) > 1e-12) & (sgn * tau > 0) & (np.abs(rate_nom) > 1e-9)
        assert np.array_equal(side[clear], ((y >= 0) & (rate_nom >= 0))[clear])
        np.testing.assert_allclose(rate[side], -gamma * y[side], rtol=1e-9, atol=1e-9 * tau_max)
    np.testing.assert_array_equal(u[~act], u_nom[~act])
    # the paper's law lets the torque pass its limit by about |tau'| dt before it acts
    assert 0.0 < S["max_torque_limit_violation"] < 0.05 * tau_max and S["recovered"]


SWING = """
name: ankle_swing_paper
robot: single_joint
duration: 3.0
dt: 0.001
postures: {fore: {ankle: 0.06}, back: {ankle: -0.06}, mid: {ankle: 0.0}}
start: {ankle: 0.0}
trajectory:
  - {posture: fore, start: 0.3, duration: 0.25}
  - {posture: back, start: 0.8, duration: 0.3}
  - {posture: mid, start: 1.4, duration: 0.25}
gains: {omega: 10.0}
controller: {law: nearest, switching: paper, gamma: 50.0}
bounds: [-0.1, 0.1]
pushes:
  - {t: 2.0, point: tip, impulse: [0.05, 0.0]}
  - {t: 2.5, point: tip, impulse: [-0.05, 0.0]}
"""


@pytest.fixture(scope="module")
def swing(tmp_path_factory):
    b = load_build("single_joint")
    path = tmp_path_factory.mktemp("paper") / "ankle_swing_paper.yaml"
    path.write_text(SWING)
    sc = load_scenario(str(path), b.joint_names, b.point_names, tuple(b.support))
    return b, sc, simulate(b, sc)


def _wrench_rate(b, q, qd, qdd, u, h=1e-5):
    """The ground wrench's rate along (q', q'', u) by a central difference of the model (not
    the controller's AD); (n, 3) for n steps."""
    W = b.function("ground_wrench")
    out = np.empty((q.size, 3))
    for k in range(q.size):
        wp = flat(W(q[k] + h * qd[k], qd[k] + h * qdd[k], qdd[k] + h * u[k]))
        wm = flat(W(q[k] - h * qd[k], qd[k] - h * qdd[k], qdd[k] - h * u[k]))
        out[k] = (wp - wm) / (2 * h)
    return out


@pytest.mark.parametrize("kind", ["velocity", "friction", "input"])
def test_paper_switching_of_further_conditions(swing, kind):
    """Speed and friction limits at 70 % of what the free run reaches, paper
    switching: imposed exactly where rule (12) says (y >= 0 and y'(u_nom) >= 0, away
    from round-off), and there y' = -gamma y, with y and y' computed here from the logged
    state (closed forms; the ground forces' rates by central differences of the model).
    The motor input limit has relative degree 0 (v = v0 + M u bounds u directly): it is
    never switched, |v| <= v_max holds on every step and binds where it is active.
    Where nothing is active the control is nominal. A swing of the ankle fore and back,
    then two pushes, drive each condition on both sides."""
    b, sc, free = swing
    gamma = sc.controller.gamma
    if kind == "velocity":
        lim = 0.7 * float(np.max(np.abs(free.qd)))
        b2, sc2 = with_joint_fields(b, velocity_limit=lim), sc.with_constraints("velocity_limits=on")
    elif kind == "input":
        lim = 0.7 * float(np.max(np.abs(free.v)))
        b2, sc2 = with_joint_fields(b, input_limit=lim), sc.with_constraints("input_limits=on")
    else:
        lim = 0.7 * float(np.max(np.abs(free.fx) / free.fz))
        b2, sc2 = b, sc.with_constraints(f"friction={lim}")
    res = simulate(b2, sc2)
    N = res.u.shape[0]
    assert res.summary["recovered"] and N == free.u.shape[0], res.summary
    q, qd, qdd = res.q[:N, 0], res.qd[:N, 0], res.qdd[:N, 0]
    u, u_nom, v = res.u[:, 0], res.u_nom[:, 0], res.v[:, 0]
    act = res.active[:, KINDS.index(kind)] > 0.5
    assert act.sum() >= 10, f"the {kind} condition never switched on"
    quiet = ~np.any(res.active > 0.5, axis=1)
    np.testing.assert_array_equal(u[quiet], u_nom[quiet])
    if kind == "input":
        assert np.all(np.abs(v) <= lim * (1 + 1e-9))
        np.testing.assert_allclose(np.abs(v[act]), lim, rtol=1e-9)
        return
    if kind == "velocity":
        lam = sc2.constraints.velocity_limit_rate
        cases = []
        for sgn in (1.0, -1.0):
            y = sgn * qd - lim + sgn * qdd / lam  # h = +-q' - qd_max, y = h + h'/lam
            cases.append((y, sgn * qdd + sgn * u / lam, sgn * qdd + sgn * u_nom / lam))
    else:
        Wd, Wd_nom = _wrench_rate(b, q, qd, qdd, u), _wrench_rate(b, q, qd, qdd, u_nom)
        fz, fx = res.fz, res.fx
        cases = [(sgn * fx - lim * fz, sgn * Wd[:, 1] - lim * Wd[:, 2], sgn * Wd_nom[:, 1] - lim * Wd_nom[:, 2])
                 for sgn in (1.0, -1.0)]
    ys = np.array([c[0] for c in cases])
    imposed = np.zeros(N, dtype=bool)
    for j, (y, rate, rate_nom) in enumerate(cases):
        side = act & (y >= ys.max(axis=0))  # the side nearer to its bound
        tol = 1e-6 * (1.0 + np.abs(rate_nom))  # the central differences' accuracy
        clear = (np.abs(y) > 1e-12) & (np.abs(rate_nom) > tol) & (y >= ys.max(axis=0))
        rule = (y >= 0) & (rate_nom >= 0)
        assert np.array_equal(side[clear], rule[clear]), kind
        scale = 1.0 + np.abs(rate[side]).max(initial=0.0)
        np.testing.assert_allclose(rate[side], -gamma * y[side], rtol=1e-6, atol=1e-6 * scale)
        imposed |= side
    assert imposed.sum() >= 10 and res.summary["recovered"]
