"""The paper's switching law (12) for the new conditions, in closed loop (issue 9).

The single-joint robot, its ankle limited to +-0.02 rad (or its motor torque to 70 %
of what the pushes need), pushed one way and then the other: the condition switches
on at both edges. On every step the paper's
rule is checked against the invariance function computed here in closed form from
the logged state (not the controller's AD): the condition is imposed exactly when
``y >= 0`` and ``y'(u_nom) >= 0``, and then ``y' = -gamma y``."""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.runtime.library import load_build
from zmpguard.runtime.params import KINDS
from zmpguard.runtime.scenario import load_scenario
from zmpguard.runtime.simulate import simulate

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


class _WithDescription:
    """A build seen with another robot description (the limits the parameters take)."""

    def __init__(self, build, description) -> None:
        self._build, self.description = build, description

    def __getattr__(self, name):
        return getattr(self._build, name)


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
    desc = dict(b.description)
    desc["links"] = [({**lk, "joint": {**lk["joint"], "effort_limit": tau_max}} if lk.get("joint") else lk)
                     for lk in desc["links"]]
    res = simulate(_WithDescription(b, desc), sc.with_constraints("torque_limits=on"))
    S = res.summary
    gamma = sc.controller.gamma
    K = float(next(lk["joint"]["K"] for lk in desc["links"] if lk.get("joint")))  # the motor's 1/s
    N = res.u.shape[0]
    tau, v, u, u_nom = res.tau[:N, 0], res.v[:, 0], res.u[:, 0], res.u_nom[:, 0]
    M = np.array([float(np.ravel(b.function("mass_matrix")(q))[0]) for q in res.q[:N, 0]])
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
