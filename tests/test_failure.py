"""The capture point, the compiled failure criterion, the backup trigger and ``law: capture``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from zmpguard.runtime.batch import scale_push
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.params import CAPTURE_DEFAULTS, ControllerParams, LAWS
from zmpguard.runtime.running.criterion import FAIL_DWELL, sustained_onset
from zmpguard.runtime.simulate import simulate
from helpers import flat, paper  # noqa: F401  (paper: a fixture, the weighted law's scenario)


@pytest.fixture(scope="module")
def midfoot(h8):
    from zmpguard.runtime.scenario import load_scenario

    return load_scenario("one_leg_push_midfoot", h8.joint_names, h8.point_names, tuple(h8.support))


def _fd_capture(h8, q, qd, g=9.81):
    """xi = c_x + c_x' sqrt(c_z / g) from the compiled CoM and a central-difference c' (independent of AD)."""
    com = lambda x: flat(np.asarray(h8.function("com")(x), float))  # noqa: E731
    eps = 1e-6
    c = com(q)
    cd = (com(q + eps * qd) - com(q - eps * qd)) / (2 * eps)
    return c[0] + cd[0] * np.sqrt(c[1] / g), np.sqrt(g / c[1])


def test_logged_capture_point_matches_the_com_and_its_rate(h8, push):
    res = simulate(h8, scale_push(push, 0, 42.0), warn=False)
    for k in (0, 1999, 2000, 2050, 3500):
        xi, om = _fd_capture(h8, res.q[k], res.qd[k])
        assert res.capture[k] == pytest.approx(xi, abs=1e-8)
        assert res.capture_omega[k] == pytest.approx(om, rel=1e-10)
    # at rest in the initial posture the capture point is the CoM (x = 0.15 m, mid-foot)
    assert res.capture[0] == pytest.approx(0.15, abs=1e-3)
    # the 42 N s push moves it 0.18 m toward the heel at once
    assert res.capture[1999] - res.capture[2000] == pytest.approx(0.1796, abs=2e-3)


def test_capture_rates_are_the_derivative_of_the_invariance_function():
    """G u + kappa of codegen.capture against a finite difference of y along x' = (q', q'', u)."""
    from zmpguard.codegen import build_model
    from zmpguard.codegen.capture import capture_rates

    model = build_model("humanoid8")
    f = capture_rates(model)
    rng = np.random.default_rng(3)
    n = model.n
    q = np.array([0.2, -0.25, 0.35, -0.9, 1.2, -0.6, -0.4, -0.6]) + 0.05 * rng.standard_normal(n)
    qd, qdd, u = rng.standard_normal(n), 3 * rng.standard_normal(n), 50 * rng.standard_normal(n)
    lam, lo, hi = 10.0, 0.045, 0.255
    for alpha in (0.0, 1.0):
        def outs(q_, qd_, qdd_):
            return {k: np.asarray(v, float).ravel()
                    for k, v in zip(f.name_out(), f(q_, qd_, qdd_, lam, lo, hi, alpha))}

        o = outs(q, qd, qdd)
        h = 1e-6
        p, m = outs(q + h * qd, qd + h * qdd, qdd + h * u), outs(q - h * qd, qd - h * qdd, qdd - h * u)
        for side in ("lo", "hi"):
            fd = (p[f"y_{side}"] - m[f"y_{side}"]) / (2 * h)
            ad = o[f"g_{side}"] @ u + o[f"k_{side}"]
            assert ad == pytest.approx(fd, rel=1e-5, abs=1e-6)
        # the two sides are one condition: y_lo + y_hi = lo - hi
        assert o["y_lo"] + o["y_hi"] == pytest.approx(lo - hi, abs=1e-12)
        np.testing.assert_allclose(o["g_lo"], -o["g_hi"], atol=1e-12)
        if alpha == 0.0:
            assert o["xi_a"] == pytest.approx(o["xi"], abs=1e-15)


def test_centroidal_momentum_changes_by_the_ground_force_moment():
    """L' (a finite difference along q' , q'') equals the moment of the ground force at the ZMP
    about the CoM, -c_z f_x - (r - c_x) f_z (gravity has none): Euler's law, independent of the
    expression's construction from the links."""
    import casadi as ca

    from zmpguard.codegen import build_model
    from zmpguard.codegen.capture import centroidal_momentum_expr

    model = build_model("humanoid8")
    s = model.sym
    L = ca.Function("L", [s["q"], s["qd"]], [centroidal_momentum_expr(model)])
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = np.array([0.2, -0.25, 0.35, -0.9, 1.2, -0.6, -0.4, -0.6]) + 0.1 * rng.standard_normal(model.n)
        qd, qdd = rng.standard_normal(model.n), 5 * rng.standard_normal(model.n)
        h = 1e-6
        Ld = (float(L(q + h * qd, qd + h * qdd)) - float(L(q - h * qd, qd - h * qdd))) / (2 * h)
        n_y, f_x, f_z = flat(np.asarray(model.ground_wrench(q, qd, qdd), float))
        r = -n_y / f_z
        cx, cz = flat(np.asarray(model.com(q), float))
        assert Ld == pytest.approx(-cz * f_x - (r - cx) * f_z, rel=1e-6, abs=1e-6)


def test_failure_prediction_on_real_pushes(h8, paper):
    ok = simulate(h8, paper, warn=False).summary
    assert ok["recovered"] and ok["predicted_failure_at"] is None
    bad = simulate(h8, scale_push(paper, 0, 52.0), warn=False).summary
    assert not bad["recovered"]
    t = bad["predicted_failure_at"]
    # a marginal failure (the weighted law's limit is 43.8 N s): the capture point crosses the heel
    # bound less the 20 mm margin 111 ms after the push, 1.2 s before the run's own verdict (the own
    # plant's rule: the flag itself)
    assert t == pytest.approx(2.111, abs=0.002)
    assert bad["failure"] and float(bad["failure"].split("t = ")[1].split(" s")[0]) > t + 1.0
    # a 52 N s push from behind at the head: the capture point leaves over the toe at once
    from zmpguard.runtime.probes import probe_scenario

    fwd = simulate(h8, probe_scenario(paper.with_pushes([]), "head", 0.0, 30.0, 2.0), warn=False).summary
    assert not fwd["recovered"] and fwd["predicted_failure_at"] == pytest.approx(2.0, abs=1e-9)


def test_backup_trigger_of_the_controller_plug_in(h8, paper):
    from zmpguard.runtime.controller import Controller
    from zmpguard.runtime.simulate import initial_state

    sc = scale_push(paper, 0, 52.0).with_estimation(None)  # the plug-in on the welded plant: its model exactly
    n = h8.n
    impulse = h8.function("impulse")
    names = [p for p in h8.point_names if not p.startswith("joint:")]
    ref = simulate(h8, sc, warn=False)

    def drive(ctl: Controller) -> list[bool]:
        """The plug-in on the welded plant, the push at step 2000; its flag per step."""
        ctl.reset(sc.start)
        xp, flags = initial_state(h8, sc.start), []
        for k in range(2150):
            if k == 2000:
                F = np.zeros((2, len(names)), order="F")
                F[:, names.index("shoulder")] = sc.pushes[0].impulse
                out = impulse(xp[:n], xp[n:2 * n], F)
                xp[n:2 * n] = flat(out[0] if isinstance(out, tuple) else out)
            v = ctl.step_v(k * sc.dt, xp[:n], xp[n:2 * n])
            flags.append(ctl.failing)
            out = h8.function("plant_step")(xp, v, sc.dt)
            xp = flat(out[0] if isinstance(out, tuple) else out)
            xp[2 * n:] = ctl.tau  # the controller's exact motor state (as the plug-in is meant to run)
        return flags

    calls = []
    ctl = Controller(h8, sc, record=False, on_failure=lambda t, log: calls.append((t, log["xi"], log["fail"])))
    flags = drive(ctl)
    assert len(calls) == 1
    t, xi, flag = calls[0]
    assert flag == 1.0 and ctl.failure_predicted_at == t
    # the plug-in calls back where its own flag has held for FAIL_DWELL (on measured states), not at
    # the flag's first step; with fail_dwell=0 at that first step (the own plant's rule)
    tt = np.arange(len(flags)) * sc.dt
    assert t == sustained_onset(tt, np.array(flags), sc.dt, FAIL_DWELL) and t > sustained_onset(tt, np.array(flags), sc.dt, 0.0)
    raw = Controller(h8, sc, record=False, fail_dwell=0.0)
    assert drive(raw) == flags and raw.failure_predicted_at == sustained_onset(tt, np.array(flags), sc.dt, 0.0)
    # the same step as the compiled closed loop predicts (RK4 vs the exact motor: within a few steps)
    assert t == pytest.approx(ref.summary["predicted_failure_at"], abs=0.005)
    assert xi < paper.admissible[0] - CAPTURE_DEFAULTS["fail_margin"]


def test_capture_law_survives_a_push_the_greedy_laws_do_not(h8, paper):
    sc = scale_push(paper, 0, 50.0)
    w = simulate(h8, sc, warn=False).summary
    c_res = simulate(h8, sc.with_law("capture"), warn=False)
    c = c_res.summary
    assert not w["recovered"]
    assert c["recovered"], c["failure"]
    assert c["max_violation_mm"] < 0.1
    assert c["predicted_failure_at"] is None
    assert c_res.capture_active.any() and not simulate(h8, sc.with_law("nearest"), warn=False).summary["recovered"]
    # the capture point is held inside the support throughout (to the condition's softness)
    assert np.nanmin(c_res.capture) > paper.admissible[0] + CAPTURE_DEFAULTS["cp_inset"] - 0.03


def test_capture_law_at_mid_foot(h8, midfoot):
    sc = scale_push(midfoot, 0, 32.0)
    assert not simulate(h8, sc, warn=False).summary["recovered"]
    c = simulate(h8, sc.with_law("capture"), warn=False).summary
    assert c["recovered"] and c["max_violation_mm"] < 0.1


def test_capture_law_meets_the_mid_foot_target_with_its_own_weights(h8, midfoot):
    """The issue's mid-foot target: 40 N s at the shoulder recovered with the ZMP inside to
    0.1 mm and no joint position limit crossed; law (17)'s weights in the same law do not."""
    sc = scale_push(midfoot, 0, 40.0)
    c = simulate(h8, sc.with_law("capture"), warn=False).summary
    assert c["recovered"], c["failure"]
    assert c["support_violation_mm"] < 0.1 and c["limits_crossed_at"] is None
    assert not simulate(h8, sc, warn=False).summary["recovered"]  # the weighted law
    plain = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, capture_weights={}))
    assert not simulate(h8, plain.with_law("capture"), warn=False).summary["recovered"]


def test_held_nominal_blends_the_nominal_with_a_hold_of_the_current_posture():
    """``s = clip(-cp_y / hold, 0, 1)`` and ``u_hold = -K_A q'' - K_D q'`` (closed form)."""
    import casadi as ca

    from zmpguard.codegen.capture import held_nominal

    n = 3
    un, qd, qdd, KD, KA = (ca.SX.sym(k, n) for k in ("un", "qd", "qdd", "KD", "KA"))
    y, hold, on = ca.SX.sym("y"), ca.SX.sym("hold"), ca.SX.sym("on")
    u, s = held_nominal(un, qd, qdd, KD, KA, y, hold, on, ca.SX(1.0))  # far from rest: no release
    f = ca.Function("f", [un, qd, qdd, KD, KA, y, hold, on], [u, s])
    rng = np.random.default_rng(3)
    a = [rng.normal(size=n) for _ in range(3)] + [np.full(n, 147.0), np.full(n, 21.0)]
    u_hold = -a[4] * a[2] - a[3] * a[1]
    for yv, sv in ((-0.05, 1.0), (-0.03, 1.0), (-0.012, 0.4), (0.0, 0.0), (0.2, 0.0)):
        uo, so = (flat(np.asarray(x, float)) for x in f(*a, yv, 0.03, 1))
        assert so[0] == pytest.approx(sv)
        np.testing.assert_allclose(uo, sv * a[0] + (1 - sv) * u_hold, rtol=1e-12, atol=1e-12)
    for hold_v, on_v in ((0.0, 1), (0.03, 0)):  # off: the nominal unchanged
        uo, so = (flat(np.asarray(x, float)) for x in f(*a, 0.2, hold_v, on_v))
        assert so[0] == 1.0
        np.testing.assert_allclose(uo, a[0], rtol=0, atol=0)


def test_the_hold_is_released_as_the_body_comes_to_rest():
    """``s = max(clip(-cp_y/hold, 0, 1), clip(1 - motion/hold, 0, 1))`` (closed form)."""
    import casadi as ca

    from zmpguard.codegen.capture import held_nominal

    n = 2
    un, qd, qdd, KD, KA = (ca.SX.sym(k, n) for k in ("un", "qd", "qdd", "KD", "KA"))
    y, hold, on, motion = ca.SX.sym("y"), ca.SX.sym("hold"), ca.SX.sym("on"), ca.SX.sym("motion")
    f = ca.Function("f", [un, qd, qdd, KD, KA, y, hold, on, motion],
                    list(held_nominal(un, qd, qdd, KD, KA, y, hold, on, motion)))
    a = [np.array([1.0, -2.0]), np.array([0.3, 0.1]), np.array([-1.0, 2.0]), np.full(n, 147.0), np.full(n, 21.0)]
    u_hold = -a[4] * a[2] - a[3] * a[1]
    for yv, mv, sv in ((0.0, 0.0, 1.0), (0.0, 0.012, 0.6), (0.0, 0.05, 0.0), (-0.012, 0.05, 0.4),
                       (-0.012, 0.006, 0.8), (0.2, 0.0, 1.0)):
        uo, so = (flat(x) for x in f(*a, yv, 0.03, 1, mv))
        assert so[0] == pytest.approx(sv)
        np.testing.assert_allclose(uo, sv * a[0] + (1 - sv) * u_hold, rtol=1e-12, atol=1e-12)


def test_capture_law_regains_the_posture_after_coming_to_rest_on_the_bound(h8, push):
    """A 12.3 N s hand push at 3.3 s brings the leaning robot to rest with its capture point on the
    kept bound (cp_y about 0). Without the release the frozen posture target kept it there (final
    error 1.07 rad); with it the robot returns to the final posture."""
    from zmpguard.runtime.scenario import Push

    sc = push.with_pushes([Push(t=3.3, point="hand", impulse=(2.5, 12.0))]).with_law("capture")
    res = simulate(h8, sc, warn=False)
    assert res.summary["recovered"], res.summary["failure"]
    assert res.summary["final_error"] < 0.006
    assert np.max(res.capture_y[3500:]) > -1e-3  # it did come onto the bound


def test_holding_the_nominal_raises_the_mid_foot_limit(h8, midfoot):
    """At 37 N s (above the 34 N s the capture row alone reached at mid-foot) the law recovers
    with the ZMP inside and no joint position limit crossed only with the nominal held while
    not captured."""
    sc = scale_push(midfoot, 0, 37.0).with_law("capture")
    held = simulate(h8, sc, warn=False).summary
    assert held["recovered"], held["failure"]
    assert held["max_violation_mm"] < 0.1 and not held["joints_outside_limits"]
    free = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, capture={"hold": 0.0}))
    f = simulate(h8, free, warn=False).summary
    assert not f["recovered"] or f["joints_outside_limits"]  # without the hold it crosses the shoulder's stop


def test_criterion_watches_the_law_s_own_capture_point(h8, paper):
    """Under law capture the flag is on ``xi + cp_alpha L/(m c_z omega0)`` (logged ``xi_f``) at the
    law's margin (50 mm); under the greedy laws on ``xi`` at 20 mm."""
    import casadi as ca

    from zmpguard.codegen import build_model
    from zmpguard.codegen.capture import centroidal_momentum_expr
    from zmpguard.runtime.failure import capture_excess

    model = build_model("humanoid8")
    s = model.sym
    f = ca.Function("L", [s["q"], s["qd"]], [centroidal_momentum_expr(model), s["com"][1]])
    mass = float(model.description.total_mass)
    sc = scale_push(paper, 0, 50.0)
    w = simulate(h8, sc, warn=False)
    np.testing.assert_array_equal(w.capture_f, w.capture)
    c = simulate(h8, sc.with_law("capture"), warn=False)
    for k in (1999, 2000, 2100, 3000):
        L, cz = (float(x) for x in f(c.q[k], c.qd[k]))
        want = c.capture[k] + CAPTURE_DEFAULTS["cp_alpha"] * L / (mass * cz * c.capture_omega[k])
        assert c.capture_f[k] == pytest.approx(want, abs=1e-9)
    # the 50 N s push that law capture recovers stays within the law's margin, and is not flagged
    assert np.nanmax(capture_excess(c)) < CAPTURE_DEFAULTS["fail_margin_capture"] and not c.failure_flag.any()
    # a 60 N s push it does not: the flag rises in the step the capture point passes the margin
    big = simulate(h8, scale_push(paper, 0, 60.0).with_law("capture"), warn=False)
    assert not big.summary["recovered"]
    k = int(np.flatnonzero(capture_excess(big) > CAPTURE_DEFAULTS["fail_margin_capture"])[0])
    assert int(np.flatnonzero(big.failure_flag)[0]) == k and big.summary["predicted_failure_at"] == big.t[k]
    assert ControllerParams(n=2, KP=1, KD=1, KA=1, y_l=0, y_u=1, dt=0.001, law="capture").fail_margin == 0.05
    assert ControllerParams(n=2, KP=1, KD=1, KA=1, y_l=0, y_u=1, dt=0.001).fail_margin == 0.02
    assert ControllerParams(n=2, KP=1, KD=1, KA=1, y_l=0, y_u=1, dt=0.001, law="capture",
                            fail_margin=0.03).fail_margin == 0.03
    assert sc.with_law("capture").controller_params(h8.description).fail_margin == 0.05


def test_capture_parameters_pack_and_validate(h8, push):
    assert LAWS["capture"] == 4
    sc = dataclasses.replace(push, controller=dataclasses.replace(push.controller, law="capture",
                                                                  capture={"inset": 0.03, "lam": 12.0}))
    cp = sc.controller_params(h8.description)
    assert (cp.cp_inset, cp.cp_lam, cp.cp_rate) == (0.03, 12.0, CAPTURE_DEFAULTS["cp_rate"])
    assert cp.fail_zmp == pytest.approx(push.constraints.zmp_margin + 1e-4)
    back = ControllerParams.from_vector(cp.pack(h8.param_layout), cp.n, h8.param_layout)
    assert (back.law, back.cp_inset, back.cp_lam) == ("capture", 0.03, 12.0)
    with pytest.raises(Exception, match="cp_lam"):
        cp.replace(cp_lam=0.0)


def _one_leg_push_with_capture(h8, block: dict):
    """one_leg_push with its ``controller.capture`` block replaced by ``block``, loaded."""
    import yaml

    from zmpguard.runtime.bundled import bundled_text
    from zmpguard.runtime.scenario import load_scenario

    d = yaml.safe_load(bundled_text("zmpguard.runtime", "scenarios", "one_leg_push"))
    d["controller"]["capture"] = block
    return load_scenario(d, h8.joint_names, h8.point_names, tuple(h8.support))


def test_scenario_capture_block_is_checked(h8):
    with pytest.raises(ScenarioError, match="bogus"):
        _one_leg_push_with_capture(h8, {"inset": 0.02, "bogus": 1})
    with pytest.raises(ScenarioError, match="rate"):
        _one_leg_push_with_capture(h8, {"rate": -1})
    sc = _one_leg_push_with_capture(h8, {"inset": 0.02})
    assert sc.controller.capture == {"inset": 0.02} and not sc.controller.capture_weights
    assert sc.to_dict()["controller"]["capture"] == {"inset": 0.02}


def test_capture_weights_replace_the_weights_under_law_capture(h8):
    """``controller.capture.weights`` is the diagonal of W under law capture only (1 where not
    named); without it the law uses ``controller.weights``; bad joints or values are refused."""
    from zmpguard.runtime.scenario import load_scenario

    def load(block: dict):
        return _one_leg_push_with_capture(h8, block)

    sc = load({"weights": {"elbow": 4.0, "stance_knee": 0.5}, "inset": 0.02})
    i = {j: k for k, j in enumerate(h8.joint_names)}
    want = np.ones(len(i))
    want[i["elbow"]], want[i["stance_knee"]] = 4.0, 0.5
    np.testing.assert_array_equal(sc.with_law("capture").controller_params(h8.description).w, want)
    np.testing.assert_array_equal(sc.with_law("weighted").controller_params(h8.description).w,
                                  sc.with_law("weighted").weights_vector())
    assert sc.with_law("weighted").weights_vector()[i["elbow"]] == 15.0
    # the run's saved scenario keeps them (zmpguard report, load_result)
    again = load_scenario(sc.to_dict(), h8.joint_names, h8.point_names, tuple(h8.support))
    np.testing.assert_array_equal(again.with_law("capture").weights_vector(), want)
    assert again.controller.capture == {"inset": 0.02}
    # without capture.weights the law uses the weights of (17)
    plain = load({"inset": 0.02})
    assert plain.with_law("capture").weights_vector()[i["elbow"]] == 15.0
    with pytest.raises(ScenarioError, match=r"controller\.capture\.weights: unknown joint 'elbo'"):
        load({"weights": {"elbo": 1.0}})
    with pytest.raises(ScenarioError, match=r"controller\.capture\.weights\.elbow: must be > 0"):
        load({"weights": {"elbow": 0}})
    with pytest.raises(ScenarioError, match=r"controller\.capture\.weights"):
        load({"weights": 3})


def test_failure_study_small_batch_and_figures(h8, paper):
    from zmpguard.runtime.failure import capture_figure, confusion_figure, failure_study, lead_time_figure

    st = failure_study(h8, paper, 12, seed=5)
    c = st.confusion()
    assert c["tp"] + c["fp"] + c["fn"] + c["tn"] == 12
    # every record's verdict is the simulation's own (replay one)
    from zmpguard.runtime.montecarlo import replay

    _, res = replay(h8, paper, 5, 3)
    assert res.summary["recovered"] == st.records[3]["recovered"]
    assert res.summary["predicted_failure_at"] == st.records[3]["predicted_at"]
    assert len(st.sweep()) == 31
    for fig in (confusion_figure(st), lead_time_figure(st)):
        assert fig.axes
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot(1, 1, 1)
    assert capture_figure(res, ax=ax) is fig
    # a run that falls is drawn in full only until its real foot would tip or it reaches the ground
    # (to 3.6 s: the fallen robot's last 2.4 s, its motors saturated, would only cost QP steps)
    fell = simulate(h8, dataclasses.replace(scale_push(paper, 0, 50.0), duration=3.6), warn=False)
    fig2 = capture_figure(fell)
    ax2 = fig2.axes[0]
    # the weighted law's fall: the motors saturate from 3.286 s and the foot tips at 3.287 s (the plant without
    # motor limits held the ZMP on the foot with the motors past them and reached the ground at 3.380 s)
    assert "the foot would tip at t = 3.287 s" in fell.summary["failure"]
    assert fell.summary["motor_saturated_at"] == pytest.approx(3.286)
    t_end = fell.summary["foot_tips_at"]
    solid = [ln for ln in ax2.get_lines() if ln.get_label().startswith("ZMP")][0]
    assert solid.get_xdata()[-1] == pytest.approx(t_end, abs=2e-3)
    assert any("not physical after" in str(h.get_label()) for h in ax2.patches)


def test_a_run_stopped_after_its_failure_has_the_full_runs_verdict(h8, push):
    """simulate(..., stop_after_failure=T): the run ends exactly T after its first failure, its arrays the
    full run's up to there bit for bit, its verdict, failure (words and time) and prediction the full run's;
    a recovered run goes to its end unchanged. Cases (weighted law): a shoulder push that throws the ZMP off
    the foot at the push step (the motors saturating long after), a swing-heel kick that tips it 20 ms
    later, a head push that tips it 1.1 s later, a recovered push."""
    from zmpguard.runtime.running.simulate import STOP_AFTER_FAILURE
    from zmpguard.runtime.scenario import Push

    sc = push.with_law("weighted")
    T = STOP_AFTER_FAILURE
    cases = [(Push(2.0, "shoulder", (-90.0, 0.0)), 2.0), (Push(2.0, "swing_heel", (0.0, -30.0)), 2.02),
             (Push(2.5, "head", (20.0, 0.0)), 3.646), (Push(2.0, "shoulder", (-40.0, 0.0)), None)]
    for ps, t_fail in cases:
        one = sc.with_pushes([ps])
        full, part = simulate(h8, one, warn=False), simulate(h8, one, warn=False, stop_after_failure=T)
        F, P = full.summary, part.summary
        assert (P["recovered"], P["failure"], P["predicted_failure_at"]) == (
            F["recovered"], F["failure"], F["predicted_failure_at"]), ps
        k = len(part.t)
        for name in ("q", "qd", "tau", "zmp", "fz"):
            assert np.array_equal(getattr(part, name), getattr(full, name)[:len(getattr(part, name))]), name
        if t_fail is None:
            assert F["recovered"] and P["stopped_at"] is None and k == len(full.t)
            continue
        assert f"t = {t_fail:.3f} s" in F["failure"] and F["stopped_at"] is None
        assert P["stopped_at"] == pytest.approx(t_fail + T, abs=1e-9) and part.t[-1] == P["stopped_at"]
        assert not P["diverged"] and P["steps"] == k - 1 < F["steps"]
    with pytest.raises(Exception, match="stop_after_failure"):
        simulate(h8, sc, stop_after_failure=-1.0)


def test_the_criterion_study_stopped_after_failures_keeps_every_verdict(h8, push):
    """The criterion study's records with the failed runs stopped (its default) equal those of full runs: the
    verdict, the failure, its time, the prediction; the per-margin times up to the stop."""
    from zmpguard.runtime.failure import failure_study

    sc = push.with_law("weighted")
    short, full = (failure_study(h8, sc, 8, seed=5, stop_after_failure=s) for s in (True, False))
    assert any(r["stopped_at"] is not None for r in short.records) and not any(r["stopped_at"] for r in full.records)
    for a, b in zip(short.records, full.records):
        for key in ("recovered", "failure", "failed_at", "predicted_at"):
            assert a[key] == b[key], key
        end = a["stopped_at"] if a["stopped_at"] is not None else np.inf
        for key in ("over", "over_cp"):
            assert a[key] == [x if x is not None and x <= end else None for x in b[key]], key
    assert short.confusion() == full.confusion()


def test_cli_failure_and_capture(h8, tmp_path):
    import json

    from click.testing import CliRunner

    from zmpguard.cli.main import main

    r = CliRunner().invoke(main, ["failure", "humanoid8", "--samples", "4", "--seed", "5", "--executor", "serial",
                                  "--out", str(tmp_path), "--plot", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    c = d["confusion"]
    assert c["n"] == 4 and c["tp"] + c["fp"] + c["fn"] + c["tn"] == 4 and len(d["files"]) == 5
    # the study comes back from its JSON with the same confusion matrix, and redraws
    from zmpguard.runtime.failure import FailureStudy, study_figure

    js = [f for f in d["files"] if f.endswith(".json")][0]
    back = FailureStudy.from_dict(json.load(open(js)))
    assert back.confusion() == {k: v for k, v in c.items()} and back.distribution.to_dict() == d["distribution"]
    assert len(study_figure(back).axes) == 3
    r = CliRunner().invoke(main, ["capture", "humanoid8", "--impulse", "50", "-o", str(tmp_path / "c.png"),
                                  "--phase", str(tmp_path / "p.png"), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert [x["recovered"] for x in d["runs"]] == [False, True]
    assert d["runs"][0]["predicted_failure_at"] == pytest.approx(2.147, abs=0.002)
    zd = d["zero_dynamics"]
    # the zero dynamics with the ZMP at the heel bound: a saddle whose rate is near the pendulum's
    assert "saddle" in zd["type"] and zd["unstable_eigenvalue"] == pytest.approx(2.709, abs=0.005)
    assert zd["pendulum_rate"] == pytest.approx(2.972, abs=0.005)
    assert (tmp_path / "c.png").stat().st_size > 0 and (tmp_path / "p.png").stat().st_size > 0
    r = CliRunner().invoke(main, ["limit", "humanoid8", "--law", "capture", "--law", "nope"])
    assert r.exit_code == 2 and "capture" in r.output


@pytest.mark.slow
@pytest.mark.parametrize("law", ["weighted", "capture"])
@pytest.mark.parametrize("scenario", ["one_leg_push", "one_leg_push_midfoot"])
def test_failure_criterion_over_1000_pushes(h8, scenario, law):
    """The issue's figures: precision and recall of "will not recover" >= 0.95, median push
    to prediction <= 100 ms, over 1000 random pushes (seed 2; the margins were chosen on seed 1),
    under the weighted law and under law capture (its own margin and capture point)."""
    from zmpguard.runtime.executors import open_executor
    from zmpguard.runtime.failure import failure_study
    from zmpguard.runtime.scenario import load_scenario

    sc = load_scenario(scenario, h8.joint_names, h8.point_names, tuple(h8.support))
    with open_executor("processes", 2) as ex:
        st = failure_study(h8, sc, 1000, seed=2, law=law, executor=ex)
    c = st.confusion()
    assert c["precision"] >= 0.95 and c["recall"] >= 0.95
    assert c["lead_median_s"] <= 0.1


@pytest.mark.slow
def test_capture_law_push_limits(h8, push, midfoot):
    from zmpguard.runtime.batch import push_limit

    assert push_limit(h8, push, law="capture").limit == pytest.approx(59.0, abs=0.5)
    assert push_limit(h8, midfoot, law="capture").limit == pytest.approx(41.0, abs=0.5)
    assert push_limit(h8, midfoot, law="weighted").limit == pytest.approx(25.7, abs=0.5)


def test_saved_run_keeps_the_capture_point(h8, push, tmp_path):
    from zmpguard.runtime.simulate import load_result

    res = simulate(h8, scale_push(push, 0, 52.0), warn=False)
    back = load_result(res.save(tmp_path)["npz"])
    np.testing.assert_array_equal(back.capture, res.capture)
    np.testing.assert_array_equal(back.failure_flag, res.failure_flag)
    from zmpguard.runtime.failure import predicted_failure_at

    assert predicted_failure_at(back) == res.summary["predicted_failure_at"] == back.summary["predicted_failure_at"]
