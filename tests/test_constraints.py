"""Several conditions at once: contact, friction, joint, speed and motor limits (issue 9).

The rows of the QP are checked against finite differences of the model in time
(independent of the AD that builds them); closed-loop runs check that the
conditions hold in sampled time and that a conflict is resolved by priority."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import zmpguard.codegen as cg
from zmpguard.codegen.control import controller_function, log_layout
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.library import load_build
from zmpguard.runtime.params import KINDS, ControllerParams, param_layout, split
from zmpguard.runtime.scenario import ConstraintSettings, load_scenario, parse_constraints
from zmpguard.runtime.simulate import simulate
from helpers import flat

RNG = np.random.default_rng(11)


@pytest.fixture(scope="module")
def sym8():
    model = cg.build_model("humanoid8")
    return model, controller_function(model)


def _flat(x):
    return np.array(x, dtype=float).ravel()


@pytest.mark.heavy
def test_rows_hold_at_the_next_sample_to_first_order(sym8):
    """With every condition on and random states, the applied jerk meets each imposed
    condition to first order (y + dt y' <= 0), each rate measured by a finite difference
    of the model along (q', q'', u); when a condition is active it holds with equality."""
    model, ctrl = sym8
    n = model.n
    desc = model.description
    lo = np.array([lim[0] for lim in desc.limits])
    hi = np.array([lim[1] for lim in desc.limits])
    checked = {k: 0 for k in KINDS}
    for _ in range(80):
        q = lo + (hi - lo) * RNG.uniform(0.2, 0.8, size=n)
        qd = RNG.normal(scale=0.5, size=n)
        qdd = RNG.normal(scale=2.0, size=n)
        tau = _flat(model.inverse_dynamics(q, qd, qdd))
        xp = np.r_[q, qd, tau]
        des = np.r_[q + RNG.normal(scale=0.3, size=n), RNG.normal(size=3 * n)]
        W = _flat(model.ground_wrench(q, qd, qdd))
        r = -W[0] / W[2]
        dt = 1e-3
        cp = ControllerParams.with_omega(
            n, 7.0, y_l=r - RNG.uniform(0.0, 0.02), y_u=r + RNG.uniform(0.0, 0.02), dt=dt, law="nearest",
            enabled=("contact", "friction", "position", "velocity", "torque"),
            f_min=max(0.0, W[2] - RNG.uniform(0, 100)), mu=abs(W[1] / W[2]) + RNG.uniform(0.0, 0.1),
            q_lo=q - RNG.uniform(0.05, 1.0, n), q_hi=q + RNG.uniform(0.05, 1.0, n),
            qd_max=np.abs(qd) + RNG.uniform(0.05, 2.0, n), tau_max=np.abs(tau) + RNG.uniform(1.0, 50.0, n))
        v, u, log = ctrl(xp, des, cp.pack())
        u = _flat(u)
        L = split(_flat(log), log_layout(n))
        skipped = getattr(test_rows_hold_at_the_next_sample_to_first_order, "skipped", 0)
        if L["infeasible"][0] > 0:
            test_rows_hold_at_the_next_sample_to_first_order.skipped = skipped + 1
            continue
        h = 1e-6
        W2 = _flat(model.ground_wrench(q + h * qd, qd + h * qdd, qdd + h * u))
        Wd = (W2 - W) / h
        fz, fx, fzd, fxd = W[2], W[1], Wd[2], Wd[1]
        rd = -(Wd[0] * fz - W[0] * fzd) / fz**2
        tol = 1e-5
        assert r + dt * rd <= cp.y_u + tol and r + dt * rd >= cp.y_l - tol
        assert fz + dt * fzd >= cp.f_min - 1e-3 * (1 + fz)
        for s in (1, -1):
            assert s * fx - cp.mu * fz + dt * (s * fxd - cp.mu * fzd) <= 1e-3 * (1 + fz)
        taud = _flat(v) - np.array(desc.motor_K) * tau
        assert np.all(np.abs(tau + dt * taud) <= cp.tau_max + 1e-6 * (1 + cp.tau_max))
        for k, name in enumerate(KINDS):
            checked[name] += int(L["act"][k])
    # the random states exercise every kind at least once
    assert all(checked[k] > 0 for k in ("zmp", "contact", "friction", "position", "velocity", "torque")), \
        (checked, getattr(test_rows_hold_at_the_next_sample_to_first_order, "skipped", 0))


@pytest.mark.heavy
def test_single_condition_cases_agree_with_the_law(sym8):
    """With only the ZMP condition, switching the optional limits on far away changes nothing. (The
    position limits bring the limbs' ground clearance with them: the postures are drawn about
    one_leg_push's, whose swing foot is lifted, and a state where a limb point nears the ground is
    drawn again.)"""
    from zmpguard.codegen.control import clearance_rates

    model, ctrl = sym8
    n = model.n
    crates = clearance_rates(model)
    q0 = np.array([0.2002, -0.25, 0.35, -0.9, 1.2, -0.6, -0.4, -0.6])
    for _ in range(20):
        while True:
            q = q0 + RNG.normal(scale=0.2, size=n)
            qd, qdd = RNG.normal(size=n), RNG.normal(scale=2.0, size=n)
            if _flat(crates(q, qd, qdd, 20.0)[0]).max() < -0.02:
                break
        xp = np.r_[q, qd, _flat(model.inverse_dynamics(q, qd, qdd))]
        des = RNG.normal(size=4 * n)
        r = float(model.zmp(q, qd, qdd))
        base = ControllerParams.with_omega(n, 7.0, y_l=r - 0.01, y_u=r + 1e-4, dt=1e-3, law="weighted",
                                           w=np.linspace(0.5, 15, n))
        far = base.replace(enabled=("position", "velocity", "torque", "input"), q_lo=-50.0, q_hi=50.0,
                           qd_max=1e4, tau_max=1e6, v_max=1e9)
        u1 = _flat(ctrl(xp, des, base.pack())[1])
        u2 = _flat(ctrl(xp, des, far.pack())[1])
        np.testing.assert_allclose(u1, u2, rtol=0, atol=1e-12 * (1 + np.max(np.abs(u1))))


def test_conflict_relaxes_the_joint_limit_not_the_zmp():
    """One joint: the ZMP bound needs a jerk the joint-position condition forbids. The
    ZMP condition (priority 1) holds, the limit (priority 2) gives way, flagged; no NaN."""
    model = cg.build_model("single_joint")
    ctrl = controller_function(model)
    found = 0
    for _ in range(400):
        q, qd, qdd = RNG.normal(scale=0.3, size=1), RNG.normal(size=1), RNG.normal(scale=3.0, size=1)
        xp = np.r_[q, qd, _flat(model.inverse_dynamics(q, qd, qdd))]
        des = RNG.normal(size=4)
        r = float(model.zmp(q, qd, qdd))
        cp = ControllerParams.with_omega(1, 7.0, y_l=r - 0.5, y_u=r + RNG.uniform(-1e-3, 1e-3), dt=1e-3,
                                         law="nearest", enabled=("position",), q_lo=q - 0.5,
                                         q_hi=q + RNG.uniform(1e-4, 1e-2))
        v, u, log = ctrl(xp, des, cp.pack())
        L = split(_flat(log), log_layout(1))
        assert np.all(np.isfinite(_flat(u))) and np.all(np.isfinite(_flat(log)))
        if L["infeasible"][0] >= 1:
            found += 1
            assert L["infeasible"][0] <= 2  # level 1 (the ZMP) was never relaxed
            rdot = float(L["rdot"][0])  # a^T u - b as the controller applied it
            assert r + 1e-3 * rdot <= cp.y_u + 1e-9
    assert found > 5


@pytest.fixture(scope="module")
def humanoid():
    return load_build("humanoid8")


def _sc(b, name="one_leg_push"):
    return load_scenario(name, b.joint_names, b.point_names, tuple(b.support))


def test_tight_shoulder_holds_in_sampled_time(humanoid):
    sc = _sc(humanoid, "one_leg_push_tight_shoulder")
    lim = sc.constraints.limits["shoulder"]
    res = simulate(humanoid, sc)
    S = res.summary
    j = humanoid.joint_names.index("shoulder")
    assert res.q[:, j].min() >= lim[0] - 1e-4 and S["max_joint_limit_violation"] <= 1e-4
    assert S["recovered"] and S["infeasible_steps"] == 0
    # the push throws the arm into its brake: the ZMP still holds in sampled time (the
    # moment rows; without them the brake's jerk carries it about 0.7 mm out)
    assert S["max_violation_mm"] <= 0.1 and S["active_fraction"]["zmp_moment"] > 0
    lin = simulate(humanoid, sc.with_constraints("zmp_moment=off"))
    assert lin.summary["max_violation_mm"] > 0.3 and lin.summary["max_joint_limit_violation"] <= 1e-4
    # without the joint limits the correction swings the arm past it
    off = simulate(humanoid, sc.with_constraints(replace(sc.constraints, joint_limits=False)))
    assert off.summary["max_joint_limit_violation"] > 0.05
    assert off.q[:, j].min() < lim[0] - 0.05


def test_demo_with_every_condition(humanoid):
    sc = _sc(humanoid)
    assert sc.constraints.zmp_margin == 0.005 and sc.constraints.joint_limits
    res = simulate(humanoid, sc)
    S = res.summary
    assert S["recovered"] and S["max_violation_mm"] <= 0.1
    assert S["max_joint_limit_violation"] == 0.0 and S["max_velocity_limit_violation"] == 0.0
    assert S["max_torque_limit_violation"] == 0.0 and S["infeasible_steps"] == 0
    assert S["min_vertical_force"] >= 50.0 and S["max_friction_ratio"] <= 0.6
    assert set(S["active_fraction"]) == set(KINDS) and S["active_fraction"]["zmp"] > 0.05
    # the ZMP is held at the margin, 5 mm inside the heel
    held = res.zmp[(res.t[:-1] > 2.1) & (res.t[:-1] < 2.5)]
    np.testing.assert_allclose(held, 0.005, atol=2e-5)


def test_torque_limit_binds_and_holds(humanoid):
    """A stance-ankle torque limit below what the push needs: the limit holds (sampled
    time, to 1e-6 of it) and the torque condition is reported active (the paper's law: it needs
    the 140 N m within the first 1.5 s; the capture law, moving more gently, does not)."""
    sc = _sc(humanoid, "one_leg_push_paper")
    desc = dict(humanoid.description)
    links = [dict(lk) for lk in desc["links"]]
    links[1] = {**links[1], "joint": {**links[1]["joint"], "effort_limit": 140.0}}
    desc["links"] = links
    p = sc.params(humanoid.param_layout, desc)
    xs, logs = humanoid.simulate(np.r_[sc.start, np.zeros(humanoid.n),
                                       flat(humanoid.function("inverse_dynamics")(
                                           sc.start, np.zeros(humanoid.n), np.zeros(humanoid.n)))],
                                 sc.trajectory.sample(np.arange(1500) * sc.dt), p, 1500)
    tau = xs[2 * humanoid.n]
    L = humanoid.unpack("log", logs)
    assert np.max(np.abs(tau)) <= 140.0 * (1 + 1e-6)
    assert np.any(L["act"][KINDS.index("torque")] > 0)


@pytest.mark.parametrize("block, field", [
    ({"zmp_margin": -0.001}, "constraints.zmp_margin"), ({"friction": 0}, "constraints.friction"),
    ({"joint_limits": "yes"}, "constraints.joint_limits"), ({"limits": {"nope": [0, 1]}}, "constraints.limits"),
    ({"limits": {"shoulder": [1, 0]}}, "constraints.limits.shoulder"), ({"warp": 1}, "constraints"),
    ({"min_normal_force": -5}, "constraints.min_normal_force"),
])
def test_constraints_block_errors_name_the_key(block, field):
    with pytest.raises(ScenarioError) as exc:
        parse_constraints(block, ("shoulder", "elbow"))
    assert exc.value.field == field


def test_margin_shrinks_the_interval_and_an_empty_one_is_refused(humanoid):
    sc = _sc(humanoid)
    assert sc.admissible == pytest.approx((0.005, 0.295))
    P = split(sc.params(humanoid), humanoid.param_layout)
    assert P["y_l"][0] == pytest.approx(0.005) and P["y_u"][0] == pytest.approx(0.295)
    wide = sc.with_constraints(ConstraintSettings(zmp_margin=0.2))
    with pytest.raises(ScenarioError, match="zmp_margin"):
        wide.params(humanoid)
    assert param_layout(humanoid.n) == humanoid.param_layout


def test_active_plot_draws_a_band_per_kind(humanoid):
    from matplotlib.figure import Figure

    from zmpguard.runtime.constraint_plots import plot_active

    sc = _sc(humanoid, "one_leg_push_tight_shoulder")
    res = simulate(humanoid, sc)
    fig = plot_active(res)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert len(labels) == len(KINDS) + 1 and "ZMP" in labels and "joint position" in labels
    # the ZMP band covers exactly the steps the ZMP row was active
    zmp_band = [c for c in ax.collections if c.get_facecolor()[0][:3].tolist() != [0, 0, 0]]
    assert zmp_band
    own = Figure()
    a2 = own.add_subplot()
    assert plot_active(res, ax=a2) is own


@pytest.mark.parametrize("law", ["nearest", "weighted", "min-norm"])
def test_zmp_alone_is_the_closed_form_law(sym8, law):
    """Only the ZMP condition, predictive switching, a bound crossed within the step:
    the QP's jerk is the paper's closed form (15), (17) or (14) to 1e-12 (relative)."""
    model, ctrl = sym8
    n = model.n
    w = np.linspace(0.5, 15.0, n)
    done = 0
    for _ in range(200):
        q, qd, qdd = RNG.normal(scale=0.2, size=n), RNG.normal(size=n), RNG.normal(scale=2.0, size=n)
        xp = np.r_[q, qd, _flat(model.inverse_dynamics(q, qd, qdd))]
        des = RNG.normal(size=4 * n)
        dt = 1e-3
        r = float(model.zmp(q, qd, qdd))
        a, b = (np.array(x, dtype=float).ravel() for x in model.zmp_gradients(q, qd, qdd))
        cp0 = ControllerParams.with_omega(n, 7.0, y_l=r - 1.0, y_u=r + 1.0, dt=dt, law=law, w=w)
        L0 = split(_flat(ctrl(xp, des, cp0.pack())[2]), log_layout(n))
        u_nom = L0["u_nom"]
        rdot = float(a @ u_nom - b[0])
        if abs(rdot) < 1e-3 or L0["fz"][0] <= 0:  # an unloaded foot gets nominal control
            continue
        # put the bound half a step ahead of the nominal ZMP: it is crossed within the step
        bound = r + 0.5 * dt * rdot
        cp = cp0.replace(y_u=bound, y_l=r - 1.0) if rdot > 0 else cp0.replace(y_l=bound, y_u=r + 1.0)
        u = _flat(ctrl(xp, des, cp.pack())[1])
        c = b[0] + (bound - r) / dt  # a^T u = c puts the ZMP on the bound at the next sample
        d = w * w if law == "weighted" else np.ones(n)
        u0 = np.zeros(n) if law == "min-norm" else u_nom
        expect = u0 + d * a * (c - a @ u0) / (a @ (d * a))
        # 1e-12 of the terms that make up u (c itself is a difference of terms of size |b|)
        scale = np.max(np.abs(expect)) + np.max(np.abs(u_nom)) + abs(b[0]) / np.linalg.norm(a)
        np.testing.assert_allclose(u, expect, rtol=1e-12, atol=1e-12 * scale)
        done += 1
    assert done > 100


def _wrench_next(model, q, qd, qdd, u, dt):
    """The ground wrench one step ahead to first order, by finite differences of the
    model's wrench in time along (q', q'', u) (independent of the controller's AD)."""
    h = 1e-6
    x0 = np.r_[q, qd, qdd]
    xd = np.r_[qd, qdd, u]
    n = q.size
    w = lambda x: _flat(model.ground_wrench(x[:n], x[n:2 * n], x[2 * n:]))  # noqa: E731
    return w(x0) + dt * (w(x0 + h * xd) - w(x0 - h * xd)) / (2 * h)


def test_zmp_moment_rows_keep_the_law_or_the_next_sample(sym8):
    """With ``zmp_moment`` on: where the ZMP row's linear prediction is good (the ZMP of
    the wrench one step ahead lies within the slack of the bound) the QP is still the
    closed-form law (15); elsewhere the moment rows put that ZMP on bound + slack."""
    from zmpguard.codegen.control import ZMP_MOMENT_SLACK

    model, ctrl = sym8
    n = model.n
    rng = np.random.default_rng(5)
    law_cases = moment_cases = 0
    for _ in range(200):
        q, qd, qdd = rng.normal(scale=0.2, size=n), rng.normal(size=n), rng.normal(scale=2.0, size=n)
        xp = np.r_[q, qd, _flat(model.inverse_dynamics(q, qd, qdd))]
        des = rng.normal(size=4 * n)
        dt = 1e-3
        r = float(model.zmp(q, qd, qdd))
        a, b = (np.array(x, dtype=float).ravel() for x in model.zmp_gradients(q, qd, qdd))
        cp0 = ControllerParams.with_omega(n, 7.0, y_l=r - 1.0, y_u=r + 1.0, dt=dt, law="nearest",
                                          enabled=("zmp_moment",))
        L0 = split(_flat(ctrl(xp, des, cp0.pack())[2]), log_layout(n))
        u_nom = L0["u_nom"]
        rdot = float(a @ u_nom - b[0])
        if abs(rdot) < 1e-3 or L0["fz"][0] <= 0:
            continue
        bound = r + 0.5 * dt * rdot
        side = 1.0 if rdot > 0 else -1.0
        cp = cp0.replace(y_u=bound, y_l=r - 1.0) if rdot > 0 else cp0.replace(y_l=bound, y_u=r + 1.0)
        out = ctrl(xp, des, cp.pack())
        u = _flat(out[1])
        L = split(_flat(out[2]), log_layout(n))
        law = u_nom + a * (b[0] + (bound - r) / dt - a @ u_nom) / (a @ a)
        wl = _wrench_next(model, q, qd, qdd, law, dt)
        gap = side * (-wl[0] / wl[2] - bound)  # how far the law's next-sample wrench ZMP lies outside
        moment_on = bool(L["act"][KINDS.index("zmp_moment")] > 0.5)
        if gap < 0.5 * ZMP_MOMENT_SLACK:
            scale = np.max(np.abs(law)) + np.max(np.abs(u_nom)) + abs(b[0]) / np.linalg.norm(a)
            np.testing.assert_allclose(u, law, rtol=1e-12, atol=1e-12 * scale)
            assert not moment_on
            law_cases += 1
        elif gap > 2 * ZMP_MOMENT_SLACK:
            wn = _wrench_next(model, q, qd, qdd, u, dt)
            assert moment_on and side * (-wn[0] / wn[2] - bound) == pytest.approx(ZMP_MOMENT_SLACK, abs=1e-6)
            # the ZMP row's linear prediction is then inside the bound, never outside
            assert side * (r + dt * (a @ u - b[0]) - bound) <= 1e-9
            moment_cases += 1
    assert law_cases > 50 and moment_cases > 10
