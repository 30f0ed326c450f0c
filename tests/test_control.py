"""The invariance controller (symbolic CasADi functions, no compilation).

Checks: the corrective law meets a^T u = b exactly; nearest (15) and weighted (17)
are the minimisers of the (weighted) distance to u_nom (against scipy's SLSQP);
with no active bound the control is exactly nominal; the switching law (12) on
both bounds; the singular fallback; the impulse response (momentum and Kelvin's
energy theorem).
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from scipy.optimize import minimize

import zmpguard.codegen as cg
from zmpguard.codegen.control import LAWS, SWITCHING, controller_function, impulse_function, param_layout
from zmpguard.runtime.params import ControllerParams

RNG = np.random.default_rng(7)


@pytest.fixture(autouse=True)
def _rng(request):
    """Each test draws its own states, whatever ran before it (the run may reorder tests)."""
    global RNG
    RNG = np.random.default_rng(zlib.crc32(request.node.nodeid.encode()))


def _flat(x):
    return np.array(x, dtype=float).ravel()


@pytest.fixture(scope="module", params=["single_joint", "humanoid8"])
def setup(request):
    model = cg.build_model(request.param)
    return model, controller_function(model)


def _params(n, *, law="weighted", switching="paper", y_l=-10.0, y_u=10.0, w=None, dt=1e-3, gamma=0.0,
            sing_tol=1e-12, omega=7.0):
    return ControllerParams.with_omega(n, omega, w=w, y_l=y_l, y_u=y_u, law=LAWS[law], switching=SWITCHING[switching],
                                       dt=dt, gamma=gamma, sing_tol=sing_tol).pack(param_layout(n))


def _state(model, scale=0.3):
    n = model.n
    q = RNG.normal(scale=scale, size=n)
    qd = RNG.normal(scale=1.0, size=n)
    qdd = RNG.normal(scale=2.0, size=n)
    tau = _flat(model.inverse_dynamics(q, qd, qdd))
    return q, qd, qdd, np.r_[q, qd, tau]


def _log(model, log):
    n = model.n
    log = _flat(log)
    return {"r": log[0], "rdot": log[1], "mode": log[2], "singular": log[3], "u": log[5 + n:5 + 2 * n],
            "u_nom": log[5 + 2 * n:5 + 3 * n], "qdd": log[5:5 + n]}


def test_no_active_bound_is_exactly_nominal(setup):
    model, ctrl = setup
    n = model.n
    for _ in range(20):
        _q, _qd, qdd, xp = _state(model)
        des = RNG.normal(size=4 * n)
        for law in ("min-norm", "nearest", "weighted"):
            for sw in ("paper", "predictive"):
                v, u, log = ctrl(xp, des, _params(n, law=law, switching=sw))
                L = _log(model, log)
                assert L["mode"] == 0
                np.testing.assert_array_equal(_flat(u), L["u_nom"])
                # and u_nom is the jerk-form computed torque law, evaluated independently
                om = 7.0
                expect = des[3 * n:] + 3 * om * (des[2 * n:3 * n] - qdd) + 3 * om**2 * (des[n:2 * n] - xp[n:2 * n]) \
                    + om**3 * (des[:n] - xp[:n])
                np.testing.assert_allclose(L["u_nom"], expect, rtol=1e-9, atol=1e-9)
                np.testing.assert_allclose(L["qdd"], qdd, rtol=1e-8, atol=1e-8)


def _active_case(model, ctrl, law, upper=True, w=None):
    """A state with the ZMP just outside one bound and the nominal rate pointing out."""
    n = model.n
    for _ in range(200):
        q, qd, qdd, xp = _state(model)
        des = RNG.normal(size=4 * n) * 3
        r = float(model.zmp(q, qd, qdd))
        a, b = (np.array(x).ravel() for x in model.zmp_gradients(q, qd, qdd))
        b = b.item()
        p0 = _params(n, law=law, w=w)
        _, _, log0 = ctrl(xp, des, p0)
        u_nom = _log(model, log0)["u_nom"]
        rdot_nom = a @ u_nom - b
        if upper and rdot_nom > 1e-3:
            return xp, des, _params(n, law=law, y_u=r - 1e-4, y_l=r - 1.0, w=w), a, b, u_nom
        if not upper and rdot_nom < -1e-3:
            return xp, des, _params(n, law=law, y_l=r + 1e-4, y_u=r + 1.0, w=w), a, b, u_nom
    pytest.skip("no active state found")


@pytest.mark.parametrize("law", ["min-norm", "nearest", "weighted"])
@pytest.mark.parametrize("upper", [True, False])
def test_corrective_meets_constraint_and_minimises(setup, law, upper):
    model, ctrl = setup
    n = model.n
    w = np.linspace(0.5, 15.0, n) if law == "weighted" else None
    xp, des, p, a, b, u_nom = _active_case(model, ctrl, law, upper, w)
    _, u, log = ctrl(xp, des, p)
    L = _log(model, log)
    u = _flat(u)
    assert L["mode"] == (1 if upper else -1)
    # a^T u = b: the ZMP rate vanishes (paper mode, gamma = 0)
    assert abs(a @ u - b) <= 1e-9 * max(1.0, abs(b), np.abs(a) @ np.abs(u))
    assert abs(L["rdot"]) <= 1e-9 * max(1.0, abs(b), np.abs(a) @ np.abs(u))
    if n == 1:
        np.testing.assert_allclose(u, [b / a[0]], rtol=1e-10)  # unique, eq. (13)
        return
    # independent numerical solution of the equality-constrained least squares
    W = np.ones(n) if w is None else w
    target = np.zeros(n) if law == "min-norm" else u_nom
    obj = lambda x: np.sum(((x - target) / W) ** 2)  # noqa: E731
    sol = minimize(obj, target, constraints=[{"type": "eq", "fun": lambda x: a @ x - b}], method="SLSQP",
                   options={"ftol": 1e-14, "maxiter": 500})
    assert sol.success
    # the KKT system of the same problem, solved numerically (no closed form)
    H = np.diag(2.0 / W**2)
    kkt = np.block([[H, a[:, None]], [a[None, :], np.zeros((1, 1))]])
    u_kkt = np.linalg.solve(kkt, np.r_[H @ target, b])[:n]
    np.testing.assert_allclose(u, u_kkt, rtol=1e-8, atol=1e-8 * max(1.0, np.abs(u_kkt).max()))
    np.testing.assert_allclose(u, sol.x, rtol=1e-3, atol=1e-3 * max(1.0, np.abs(sol.x).max()))
    assert obj(u) <= obj(sol.x) * (1 + 1e-9) + 1e-12


def test_switching_law_12_paper(setup):
    """On the bound with the nominal rate pointing inward the control stays nominal."""
    model, ctrl = setup
    n = model.n
    for _ in range(200):
        q, qd, qdd, xp = _state(model)
        des = RNG.normal(size=4 * n) * 3
        r = float(model.zmp(q, qd, qdd))
        _, _, log0 = ctrl(xp, des, _params(n))
        L0 = _log(model, log0)
        if L0["rdot"] < -1e-3:  # nominal moves the ZMP toward -x
            _, u, log = ctrl(xp, des, _params(n, y_u=r - 1e-4, y_l=r - 1))  # outside the upper bound
            assert _log(model, log)["mode"] == 0  # y >= 0 but y' < 0: nominal, eq. (12) row 2
            _, u, log = ctrl(xp, des, _params(n, y_l=r + 1e-4, y_u=r + 1))  # outside the lower bound
            assert _log(model, log)["mode"] == -1  # y2 >= 0 and y2' = -r' > 0: corrective
            return
    pytest.fail("no state with an inward nominal rate found")


def test_predictive_switching_aims_at_bound(setup):
    """Predictive mode: corrective before the bound, aiming the ZMP at it one step ahead."""
    model, ctrl = setup
    n = model.n
    dt = 1e-3
    for _ in range(200):
        q, qd, qdd, xp = _state(model)
        des = RNG.normal(size=4 * n) * 3
        r = float(model.zmp(q, qd, qdd))
        _, _, log0 = ctrl(xp, des, _params(n, switching="predictive", dt=dt))
        rdot = _log(model, log0)["rdot"]
        if rdot > 1e-2:
            y_u = r + 0.5 * dt * rdot  # crossed within the next step under nominal control
            _, u, log = ctrl(xp, des, _params(n, switching="predictive", dt=dt, y_u=y_u, y_l=r - 1))
            L = _log(model, log)
            assert L["mode"] == 1
            np.testing.assert_allclose(r + dt * L["rdot"], y_u, rtol=0, atol=1e-12 * max(1, abs(y_u)) + 1e-12)
            y_u = r + 2.0 * dt * rdot  # not reached within one step: nominal
            _, u, log = ctrl(xp, des, _params(n, switching="predictive", dt=dt, y_u=y_u, y_l=r - 1))
            assert _log(model, log)["mode"] == 0
            return
    pytest.fail("no state with an outward nominal rate found")


def test_singular_falls_back_to_nominal(setup):
    model, ctrl = setup
    n = model.n
    xp, des, p, a, b, u_nom = _active_case(model, ctrl, "nearest")
    layout = param_layout(n)
    k = sum(s for name, s in layout[: [nm for nm, _ in layout].index("sing_tol")])
    p = p.copy()
    p[k] = 1e30  # every configuration counts as singular
    _, u, log = ctrl(xp, des, p)
    L = _log(model, log)
    assert L["singular"] == 1 and L["mode"] == 0
    np.testing.assert_array_equal(_flat(u), L["u_nom"])
    assert np.all(np.isfinite(_flat(u)))


@pytest.mark.parametrize("robot", ["single_joint", "humanoid8"])
def test_impulse_momentum_and_energy(robot):
    """M (qd+ - qd-) = J^T F (J by finite differences), and Kelvin's theorem:
    the kinetic energy changes by F . (v+ + v-) / 2 at the point of attack."""
    model = cg.build_model(robot)
    imp = impulse_function(model)
    names = model.description.point_names()
    n = model.n
    for point in names:
        q = RNG.normal(scale=0.3, size=n)
        qd = RNG.normal(size=n)
        F = np.zeros((2, len(names)))
        Fp = RNG.normal(scale=5.0, size=2)
        F[:, names.index(point)] = Fp
        qd_plus = _flat(imp(q, qd, F))
        M = np.array(model.mass_matrix(q))
        h = 1e-6
        pt = model.point(point)
        J = np.column_stack([(_flat(pt(q + h * e)) - _flat(pt(q - h * e))) / (2 * h) for e in np.eye(n)])
        np.testing.assert_allclose(M @ (qd_plus - qd), J.T @ Fp, rtol=1e-6, atol=1e-7)
        T = lambda v: 0.5 * v @ M @ v  # noqa: E731
        np.testing.assert_allclose(T(qd_plus) - T(qd), Fp @ (J @ (qd_plus + qd)) / 2, rtol=1e-6, atol=1e-8)


def test_unloaded_foot_falls_back_to_nominal():
    """f_z <= 0 (the ground would have to pull): the ZMP is undefined, so nominal + flag."""
    model = cg.build_model("single_joint")
    ctrl = controller_function(model)
    n = model.n
    # a fast downward acceleration of the point mass unloads the foot: f_z = m g + m2 z''
    q, qd = np.array([0.3]), np.array([0.0])
    qdd = np.array([200.0])
    fz = float(_flat(model.ground_wrench(q, qd, qdd))[2])
    assert fz < 0
    xp = np.r_[q, qd, _flat(model.inverse_dynamics(q, qd, qdd))]
    r = float(model.zmp(q, qd, qdd))
    des = RNG.normal(size=4 * n)
    for y_l, y_u in ((r - 1.0, r - 1e-3), (r + 1e-3, r + 1.0)):  # either bound violated
        _, u, log = ctrl(xp, des, _params(n, law="nearest", y_l=y_l, y_u=y_u))
        L = _log(model, log)
        assert L["mode"] == 0 and L["singular"] == 1
        np.testing.assert_array_equal(_flat(u), L["u_nom"])
    _, _, log = ctrl(xp, des, _params(n, law="off", y_l=r - 1.0, y_u=r - 1e-3))
    assert _log(model, log)["singular"] == 0  # invariance control off: nothing flagged


@pytest.mark.parametrize("switching", ["paper", "predictive"])
def test_an_unloaded_foot_drops_the_contact_row_too(switching):
    """With the contact condition on (f_min = 10 N) and the model's f_z < 0, the welded-foot model no
    longer holds: no row is imposed, ``singular`` is raised and the jerk is the nominal one. Before
    this, the contact row's recovery from f_z << 0 stayed (the planar twin of the 3-D defect found on
    IHMC's Alexander, docs/robustness.md). With the foot loaded the row still acts."""
    model = cg.build_model("single_joint")
    ctrl = controller_function(model)
    n = model.n
    q, qd = np.array([0.3]), np.array([0.0])

    def run(qdd, q_d=0.0):
        xp = np.r_[q, qd, _flat(model.inverse_dynamics(q, qd, qdd))]
        fz = float(_flat(model.ground_wrench(q, qd, qdd))[2])
        p = ControllerParams.with_omega(n, 7.0, y_l=-10.0, y_u=10.0, law=LAWS["nearest"],
                                        switching=SWITCHING[switching], dt=1e-3, enabled=("contact",),
                                        f_min=10.0).pack(param_layout(n))
        des = np.r_[q_d, np.zeros(3 * n)]
        _, u, log = ctrl(xp, des, p)
        return fz, _flat(u), _log(model, log)

    fz, u, L = run(np.array([300.0]))
    assert fz < -10.0  # N: the ground would have to pull
    assert L["singular"] == 1 and L["mode"] == 0
    np.testing.assert_array_equal(u, L["u_nom"])
    assert abs(L["u_nom"][0]) > 1.0  # the nominal jerk itself is not zero
    # loaded but below f_min, u_nom (toward q_d = 1.3) lowering f_z further: the contact row acts
    fz, u, L = run(np.array([-2.0]), q_d=1.3)
    assert 0.0 < fz < 10.0 and L["singular"] == 0
    assert abs(u[0] - L["u_nom"][0]) > 1.0
