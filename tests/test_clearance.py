"""The controller's ground-clearance rows (zmpguard.codegen.control.clearance_rates): body points off
the stance foot kept ``z_p >= CLEARANCE`` through the joint-limit invariance function.

Checks (symbolic CasADi functions, no compilation): the invariance function against the model's own
point positions and finite differences of its rate along a trajectory; the two points nearest to
breaking the condition are the rows' (sorted insertion); a swing toe moving toward the floor gets a
row that holds the next sample exactly on the boundary, nothing changes with ``joint_limits`` off.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import zmpguard.codegen as cg
from zmpguard.codegen.control import (CLEARANCE, LAWS, SWITCHING, clearance_rates, controller_function, limb_joints,
                                      log_layout, nearest_to_ground, param_layout)
from zmpguard.runtime.params import KINDS, ControllerParams, offsets

RNG = np.random.default_rng(25)
LAM = 20.0


@pytest.fixture(scope="module")
def h8():
    return cg.build_model("humanoid8")


def _flat(x):
    return np.array(x, dtype=float).ravel()


#: humanoid8's body points a limb moves (swing leg, arm), in the order of the description
LIMB_POINTS = ["swing_knee", "swing_ankle", "swing_heel", "swing_toe", "elbow", "hand"]


def test_the_clearance_points_are_those_a_limb_moves(h8):
    """The limbs are the subtrees without the heaviest link (the trunk): the swing leg and the arm; the
    stance leg's joints carry the body. The points are the limbs' named points (their joint origins are
    named points already); at rest y = h = CLEARANCE - z (the model's own point positions)."""
    assert limb_joints(h8).tolist() == [False, False, False, True, True, True, True, True]
    q = RNG.normal(scale=0.4, size=h8.n)
    y = _flat(clearance_rates(h8)(q, np.zeros(h8.n), np.zeros(h8.n), LAM)[0])
    z = np.array([_flat(h8.point(p)(q))[1] for p in LIMB_POINTS])
    np.testing.assert_allclose(y, CLEARANCE - z, rtol=0, atol=1e-12)


def test_the_invariance_function_and_its_rate_against_finite_differences(h8):
    """y = h + 2 h'/lam + h''/lam^2 with h = CLEARANCE - z_p: h' and h'' by central differences of the
    model's point height along q(t); y' = G u + kappa by central differences of y along the cubic
    x(t) with jerk u."""
    n = h8.n
    f = clearance_rates(h8)
    names = LIMB_POINTS
    for _ in range(5):
        q, qd, qdd, u = (RNG.normal(scale=s, size=n) for s in (0.4, 1.0, 3.0, 30.0))
        y, G, kap = (np.array(v) for v in f(q, qd, qdd, LAM))
        y, kap = y.ravel(), kap.ravel()

        def z_at(t):
            qt = q + qd * t + qdd * t**2 / 2
            return np.array([_flat(h8.point(p)(qt))[1] for p in names])

        e = 1e-4
        hd = -(z_at(e) - z_at(-e)) / (2 * e)
        hdd = -(z_at(e) - 2 * z_at(0.0) + z_at(-e)) / e**2
        np.testing.assert_allclose(y, CLEARANCE - z_at(0.0) + 2 * hd / LAM + hdd / LAM**2, rtol=0, atol=1e-6)

        def y_at(t):
            qt = q + qd * t + qdd * t**2 / 2 + u * t**3 / 6
            qdt = qd + qdd * t + u * t**2 / 2
            qddt = qdd + u * t
            return _flat(f(qt, qdt, qddt, LAM)[0])

        e = 1e-5
        np.testing.assert_allclose(G @ u + kap, (y_at(e) - y_at(-e)) / (2 * e), rtol=1e-6, atol=1e-6)


def test_the_rows_take_the_two_points_nearest_to_breaking():
    """A sorted insertion by y + dt y'(u_nom), best first, the first index on ties; with fewer points
    than rows the empty slot never binds (y = -BIG)."""
    n = 2
    y = ca.DM([-0.3, 0.1, -0.05, 0.1, -0.2])
    G = ca.DM([[1.0, 0.0], [0.0, 1.0], [2.0, 0.0], [0.0, 3.0], [1.0, 1.0]])
    kap = ca.DM([0.0, -100.0, 0.0, 0.0, 0.0])  # point 1 is moving away from the ground fast
    u_nom = ca.DM([0.0, 0.0])
    got = nearest_to_ground(ca.SX(y), ca.SX(G), ca.SX(kap), ca.SX(u_nom), ca.SX(1e-3), 2)
    vals = [(float(ca.evalf(a)), _flat(ca.evalf(g)).tolist()) for a, g, _k in got]
    # predictions: -0.3, 0.0, -0.05, 0.1, -0.2: first point 3, then point 1
    assert vals == [(0.1, [0.0, 3.0]), (0.1, [0.0, 1.0])]
    one = nearest_to_ground(ca.SX(ca.DM([0.2])), ca.SX(ca.DM([[1.0, 2.0]])), ca.SX(ca.DM([0.0])),
                            ca.SX(u_nom), ca.SX(1e-3), 2)
    assert float(ca.evalf(one[0][0])) == 0.2 and float(ca.evalf(one[1][0])) < -1e14
    assert np.all(_flat(ca.evalf(one[1][1])) == 0.0)


def _toe_state(m):
    """humanoid8's final posture of one_leg_push with the swing leg swung down and back: the swing toe
    7.6 mm above the floor, the swing hip turning it further down at 1.5 rad/s."""
    q = np.array([0.2002, -0.25, 0.35, -0.25, 0.3, -0.3, -0.4, -0.6])
    qd = np.zeros(m.n)
    qd[3] = 1.5
    tau = _flat(m.inverse_dynamics(q, qd, np.zeros(m.n)))
    return q, qd, tau


def _params(n, enabled, switching="predictive"):
    lo = np.array([-0.8, -2.3, -0.5, -2.0, -0.05, -1.6, -3.0, -2.6])
    hi = np.array([0.8, 0.05, 2.0, 0.5, 2.3, 0.9, 1.0, 0.4])
    w = np.array([0.5, 1, 1, 1, 1, 1, 15, 15])
    return ControllerParams.with_omega(n, 7.0, y_l=-1.0, y_u=1.0, law=LAWS["weighted"], switching=SWITCHING[switching],
                                       dt=1e-3, enabled=enabled, q_lo=lo, q_hi=hi, w=w).pack(param_layout(n))


def test_a_swing_toe_nearing_the_floor_gets_a_row_that_holds_the_next_sample(h8):
    m = h8
    n = m.n
    q, qd, tau = _toe_state(m)
    toe = float(_flat(m.point("swing_toe")(q))[1])
    assert 0.0 < toe < CLEARANCE
    assert _flat(m.ground_wrench(q, qd, np.zeros(n)))[2] > 0  # the stance foot is loaded
    ctrl = controller_function(m)
    off = offsets(log_layout(n))
    y, G, kap = (np.array(v) for v in clearance_rates(m)(q, qd, np.zeros(n), LAM))
    y, kap = y.ravel(), kap.ravel()
    des = np.r_[q, np.zeros(3 * n)]

    def run(enabled):
        _v, u, log = (_flat(x) for x in ctrl(np.r_[q, qd, tau], des, _params(n, enabled)))
        a, k = off["act"]
        b, kk = off["u_nom"]
        return u, log[b:b + kk], log[a:a + k]

    u, u_nom, act = run(("position",))
    pred_nom = y + 1e-3 * (G @ u_nom + kap)
    pred = y + 1e-3 * (G @ u + kap)
    assert pred_nom.max() > 1e-3  # under nominal control a point would break the condition at the next sample
    assert act[KINDS.index("position")] == 1.0 and not np.any(np.delete(act, KINDS.index("position")))
    assert pred.max() == pytest.approx(0.0, abs=1e-9)  # the row holds it exactly on the boundary
    # by the swing leg alone: the stance leg, which carries the trunk, keeps its nominal jerk
    assert np.array_equal(u[:3], u_nom[:3]) and np.abs(u[3:6] - u_nom[3:6]).max() > 1.0
    # the condition belongs to the joint limits: with them off, nominal control, bit for bit
    u0, u_nom0, act0 = run(())
    assert not np.any(act0) and np.array_equal(u0, u_nom0) and np.array_equal(u_nom0, u_nom)
