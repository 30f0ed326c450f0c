"""The controller's nominal pass decides whether the rows and the QP run (issue 9, speed).

The step first evaluates every condition's value and its one-step prediction under
``u_nom`` (forward AD sweeps, no Jacobian); only if some row could bind does it form the
rows and solve the QP. These tests check that the shortcut never changes the output: the
lazy controller against the same controller with the rows always formed, bitwise, on
random states whose bounds sit near the state (so that rows switch on and off) and along
the push scenario, in both switching modes."""

from __future__ import annotations

import numpy as np
import pytest

import zmpguard.codegen as cg
from zmpguard.bench.common import Scenario
from zmpguard.bench.scenario import whole
from zmpguard.codegen.control import controller_function, log_layout
from zmpguard.runtime.params import CONDITIONS, ControllerParams, split

RNG = np.random.default_rng(23)


@pytest.fixture(scope="module")
def pair():
    model = cg.build_model("humanoid8")
    return model, controller_function(model, lazy=True), controller_function(model, lazy=False)


def _out(f, *args):
    return [np.array(x, dtype=float).ravel() for x in f(*args)]


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("switching", ["predictive", "paper"])
@pytest.mark.heavy
def test_lazy_step_is_the_full_step_on_random_states(pair, switching):
    """Random states with every bound a little inside or outside them: the lazy step and the
    full step agree bitwise, and both QP-solving and QP-free steps occur."""
    model, lazy, full = pair
    n = model.n
    desc = model.description
    lo = np.array([lim[0] for lim in desc.limits])
    hi = np.array([lim[1] for lim in desc.limits])
    solved = quiet = 0
    for k in range(120):
        q = lo + (hi - lo) * RNG.uniform(0.2, 0.8, size=n)
        qd = RNG.normal(scale=0.5, size=n)
        qdd = RNG.normal(scale=2.0, size=n)
        tau = np.array(model.inverse_dynamics(q, qd, qdd), dtype=float).ravel()
        xp = np.r_[q, qd, tau]
        v_scale = np.array(model.v_of_u(q, qd, qdd, np.zeros(n)), dtype=float).ravel() + 10.0
        des = np.r_[q + RNG.normal(scale=0.05, size=n), RNG.normal(scale=0.1, size=3 * n)]
        W = np.array(model.ground_wrench(q, qd, qdd), dtype=float).ravel()
        r = -W[0] / W[2]
        # bounds at random distances on either side of the state: some steps need rows, some not
        near = k % 2 == 0

        def off(lo_, hi_, size=n):
            return RNG.uniform(lo_, hi_, size) if near else RNG.uniform(5 * hi_, 20 * hi_, size)

        cp = ControllerParams.with_omega(
            n, 7.0, y_l=r - 0.02 * off(-0.3, 1.0, None), y_u=r + 0.03 * off(0.25, 1.0, None), dt=1e-3,
            law=["nearest", "weighted", "min-norm"][k % 3], switching=switching, gamma=5.0, enabled=CONDITIONS,
            f_min=max(0.0, W[2] - 200 * off(-0.3, 1.0, None)), mu=max(abs(W[1] / W[2]) + 0.1 * off(-0.3, 1.0, None), 0.01),
            q_lo=q - off(-0.1, 1.0), q_hi=q + off(0.1, 1.0), qd_max=np.maximum(np.abs(qd) + off(-0.3, 2.0), 0.05),
            tau_max=np.maximum(np.abs(tau) + off(-20.0, 50.0), 1.0), v_max=np.abs(v_scale) * off(0.5, 1.5))
        a, b = _out(lazy, xp, des, cp.pack()), _out(full, xp, des, cp.pack())
        assert _same(a, b), k
        L = split(a[2], log_layout(n))
        if L["qp_steps"][0] > 0:
            solved += 1
        else:
            quiet += 1
    assert solved > 20 and quiet > 20


def test_lazy_step_is_the_full_step_along_the_push(pair, h8):
    """Along the compiled one_leg_push run (quiet standing, the push, the recovery with the QP
    iterating): the lazy and the full step agree bitwise, with every condition on and with
    the scenario's own settings."""
    model, lazy, full = pair
    S = Scenario(h8, "one_leg_push")
    xp, _log = whole(h8, S)
    cpar = S.sc.controller_params(h8.description)
    params = [S.p, cpar.replace(enabled=CONDITIONS, f_min=max(cpar.f_min, 1.0)).pack(h8.param_layout)]
    solved = 0
    for p in params:
        for k in list(range(1995, 2400, 5)) + list(range(0, S.N, 500)):
            args = (xp[:, k], S.des[:, k], p)
            a = _out(lazy, *args)
            assert _same(a, _out(full, *args)), k
            solved += split(a[2], log_layout(model.n))["qp_steps"][0] > 0
    assert solved > 10


def test_limit_rates_mirror_the_box():
    """The screen tests both sides of a joint box at once (``box_could_bind``): it needs the
    lower side's invariance function to be the upper one's mirror, ``y_lo = -y_hi - 2 half``
    and ``y_lo' = -y_hi'`` (position: ``half = (q_hi - q_lo)/2``; speed: ``half = qd_max``).
    Checked on ``condition_rates`` (the planar and the 3-D controller's) at random states."""
    from zmpguard.codegen.control import condition_rates

    model = cg.build_model("humanoid8")
    n = model.n
    rates = condition_rates(model)
    for _ in range(20):
        q, qd, qdd = RNG.normal(size=n), RNG.normal(scale=2.0, size=n), RNG.normal(scale=5.0, size=n)
        q_lo, q_hi = q - RNG.uniform(0, 1, n), q + RNG.uniform(-0.2, 1, n)
        qd_max = RNG.uniform(0.1, 3.0, n)
        R = dict(zip(rates.name_out(), rates(q, qd, qdd, 7.0, 11.0, q_lo, q_hi, qd_max)))
        R = {k: np.array(v, dtype=float).ravel() for k, v in R.items()}
        for key, half in (("q", 0.5 * (q_hi - q_lo)), ("v", qd_max)):
            np.testing.assert_allclose(R[f"y{key}_lo"], -R[f"y{key}_hi"] - 2 * half, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(R[f"g{key}_lo"], -R[f"g{key}_hi"])
            np.testing.assert_allclose(R[f"k{key}_lo"], -R[f"k{key}_hi"], rtol=0, atol=1e-12)


def test_box_test_is_both_sides_test():
    """``box_could_bind`` says a box may bind wherever either side's one-step prediction is
    above minus the absolute margin (a row that binds has a prediction >= 0, up to rounding),
    and says no where both sides are clearly inside (by more than twice the margin); between
    the two it agrees with the one-sided tests of ``could_bind`` on most draws."""
    import casadi as ca

    from zmpguard.codegen.control import LAZY_TOL, box_could_bind, could_bind

    rng = np.random.default_rng(5)
    y, yd, half, dtp = (ca.SX.sym(s) for s in ("y", "yd", "half", "dtp"))
    one = ca.SX(1)
    f = ca.Function("f", [y, yd, half, dtp], [box_could_bind(y + dtp * yd, half),
                                              ca.logic_or(could_bind(y, yd, one, dtp),
                                                          could_bind(-y - 2 * half, -yd, one, dtp)),
                                              ca.fmax(y + dtp * yd, -y - dtp * yd - 2 * half)])
    N = 4000
    s = 10.0 ** rng.uniform(-8, 3, N)
    args = (s * rng.normal(size=N), s * rng.normal(size=N), s * rng.uniform(0, 2, N), np.tile([1e-3, 0.0], N // 2))
    box, sides, worst = (np.array(v, dtype=float).ravel() for v in f.map(N)(*args))
    assert box[worst > -LAZY_TOL].all()
    assert not box[worst < -2 * LAZY_TOL * (1 + np.abs(worst) + 2 * args[2])].any()
    assert 500 < box.sum() < 3500 and (box == sides).sum() > 3900
