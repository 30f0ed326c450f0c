"""Closed-loop simulation through the compiled build: pushes, bounds, recovery, outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from helpers import SINGLE_JOINT

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.library import load_build
from zmpguard.runtime.scenario import Push, load_scenario
from zmpguard.runtime.simulate import simulate
from zmpguard.runtime.trajectory import PostureTrajectory, Segment, septic_blend
from helpers import flat


@pytest.fixture(scope="session")
def humanoid(build_root):
    return load_build("humanoid8", build_root=build_root)


@pytest.fixture(scope="session")
def single(build_root):
    return load_build("single_joint", build_root=build_root)


def _scenario(build, name):
    return load_scenario(name, build.joint_names, build.point_names, tuple(build.support))


# ------------------------------------------------------------------ trajectory
def test_septic_blend_derivatives_and_ends():
    s = np.linspace(0, 1, 2001)
    h, h1, h2, h3 = septic_blend(s)
    ds = s[1] - s[0]
    np.testing.assert_allclose(np.gradient(h, ds)[5:-5], h1[5:-5], atol=1e-4)
    np.testing.assert_allclose(np.gradient(h1, ds)[5:-5], h2[5:-5], atol=1e-3)
    np.testing.assert_allclose(np.gradient(h2, ds)[5:-5], h3[5:-5], atol=1e-2)
    assert h[0] == 0 and h[-1] == pytest.approx(1.0, abs=1e-15)
    for d in (h1, h2, h3):
        assert abs(d[0]) < 1e-12 and abs(d[-1]) < 1e-9


def test_posture_trajectory_is_jerk_continuous():
    tr = PostureTrajectory([0.0, 1.0], [Segment(0.5, 1.0, np.array([1.0, -1.0])),
                                        Segment(2.0, 0.5, np.array([0.0, 0.0]))])
    t = np.arange(0, 3, 1e-4)
    d = tr.sample(t)
    assert d.shape == (8, t.size)
    np.testing.assert_allclose(d[:2, -1], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(d[:2, t.searchsorted(1.75)], [1.0, -1.0], atol=1e-12)
    for tb in (0.5, 1.5, 2.0, 2.5):  # jerk (and all lower derivatives) vanish where blends meet
        k = int(np.argmin(np.abs(t - tb)))
        assert np.all(np.abs(d[2:, k]) < 1e-6)
        assert np.all(np.abs(d[6:, k - 1:k + 2]) < 1e-2 * np.abs(d[6:]).max())
    # each derivative is the time derivative of the one before (finite differences)
    for lo, hi, tol in ((0, 2, 1e-6), (2, 4, 1e-5), (4, 6, 1e-4)):
        scale = max(1.0, np.abs(d[hi:hi + 2]).max())
        np.testing.assert_allclose(np.gradient(d[lo:lo + 2], t, axis=1)[:, 10:-10], d[hi:hi + 2, 10:-10],
                                   atol=tol * scale * 100)
    with pytest.raises(ScenarioError, match="before the previous one ends"):
        PostureTrajectory([0.0], [Segment(1.0, 1.0, np.array([1.0])), Segment(1.5, 1.0, np.array([0.0]))])


# ------------------------------------------------------------------ scenarios
def test_scenario_errors_name_the_field(single):
    base = {"robot": "single_joint", "duration": 1.0, "dt": 0.001, "bounds": [-0.1, 0.1]}
    cases = [
        ({"speed": 1}, "unknown key"),
        ({"controller": {"law": "magic"}}, "controller.law"),
        ({"pushes": [{"t": 0.5, "point": "nose", "impulse": [1, 0]}]}, r"pushes\[0\]\.point"),
        ({"pushes": [{"t": 5.0, "point": "tip", "impulse": [1, 0]}]}, r"pushes\[0\]\.t"),
        ({"bounds": [0.1, -0.1]}, "bounds"),
        ({"dt": -1}, "dt"),
        ({"gains": {"omega": 3, "KP": 1}}, "gains"),
        ({"postures": {"a": {"knee": 1.0}}}, "postures.a"),
    ]
    for extra, match in cases:
        with pytest.raises(ScenarioError, match=match):
            load_scenario({**base, **extra}, single.joint_names, single.point_names, tuple(single.support))


def test_gains_are_a_triple_pole(single):
    sc = load_scenario({"duration": 1.0, "gains": {"omega": 5.0}}, single.joint_names, (), (-0.1, 0.1))
    # s^3 + KA s^2 + KD s + KP = (s + 5)^3
    np.testing.assert_allclose(np.roots([1, sc.KA[0], sc.KD[0], sc.KP[0]]), [-5, -5, -5], atol=1e-4)


# ------------------------------------------------------------------ single joint
@pytest.mark.parametrize("impulse", [0.3, 0.35, 0.4, -0.3])
def test_single_joint_zmp_stays_inside(single, impulse):
    sc = _scenario(single, "single_joint_push").with_pushes([Push(0.5, "tip", (impulse, 0.0))])
    with_ic = simulate(single, sc)
    without = simulate(single, sc.with_law("off"))
    assert with_ic.summary["max_violation"] <= 1e-4
    assert with_ic.summary["recovered"]
    assert with_ic.summary["corrective_fraction"] > 0
    # the same push leaves the foot under nominal control alone
    assert without.summary["max_violation"] > 5e-3
    assert not without.summary["recovered"]


def test_push_is_the_impulse_response(single):
    sc = _scenario(single, "single_joint_push").with_pushes([Push(0.5, "tip", (0.2, 0.0))])
    res = simulate(single, sc)
    k = 500
    # point mass m2 at the tip of a link of length l: m2 l^2 dqd = l cos(alpha) F
    q = res.q[k, 0]
    m2, l = SINGLE_JOINT.m2, SINGLE_JOINT.l
    dqd_expected = l * np.cos(q) * 0.2 / (m2 * l**2)
    # the state at k is after the jump; the step before moved it by O(dt)
    assert res.qd[k, 0] - res.qd[k - 1, 0] == pytest.approx(dqd_expected, rel=0.02)


# ------------------------------------------------------------------ humanoid
@pytest.fixture(scope="module")
def demo_runs(humanoid):
    """The paper's Sec. V-B run (``one_leg_push_paper``: law (17)) and nominal control."""
    sc = _scenario(humanoid, "one_leg_push_paper")
    return simulate(humanoid, sc), simulate(humanoid, sc.with_law("off")), sc


def test_bundled_one_leg_push_is_the_paper_scenario_under_the_capture_law(humanoid):
    """``one_leg_push`` (what ``zmpguard demo`` runs) differs from ``one_leg_push_paper`` in its law
    alone; under it the push is recovered with the ZMP inside, nominal control tips the foot."""
    sc, paper = _scenario(humanoid, "one_leg_push"), _scenario(humanoid, "one_leg_push_paper")
    assert sc.controller.law == "capture" and paper.controller.law == "weighted"
    a, b = sc.with_law("weighted").to_dict(), paper.to_dict()
    assert {k: v for k, v in a.items() if k not in ("name", "description")} == \
        {k: v for k, v in b.items() if k not in ("name", "description")}
    s = simulate(humanoid, sc, warn=False).summary
    assert s["recovered"] and s["final_error"] < 0.01 and s["max_violation"] <= 1e-4, s
    assert s["law"] == "capture" and s["zmp_min"] == pytest.approx(0.005, abs=1e-4)  # held at the heel's margin
    w = simulate(humanoid, sc.with_law("off"), warn=False).summary
    assert not w["recovered"] and w["foot_tips_at"] == pytest.approx(2.026, abs=2e-3)


def test_humanoid_demo_outcome(demo_runs):
    with_ic, without, sc = demo_runs
    s = with_ic.summary
    assert sc.controller.law == "weighted" and sc.bounds == (0.0, 0.3)
    assert s["max_violation"] <= 1e-4, s
    assert s["recovered"] and s["final_error"] < 0.01
    assert 0 < s["corrective_fraction"] < 0.5
    assert s["singular_steps"] == 0
    assert s["min_vertical_force"] > 0  # the foot stays loaded
    w = without.summary
    assert w["zmp_min"] < -0.1  # the ZMP leaves the foot at the heel without invariance control
    assert not w["recovered"] and w["foot_tips_at"] == pytest.approx(2.0, abs=0.1)


def test_humanoid_corrective_acts_at_the_heel_after_the_push(demo_runs):
    with_ic, _, sc = demo_runs
    heel = sc.admissible[0]  # the heel edge shrunk by the scenario's margin
    k = np.flatnonzero(with_ic.mode != 0)
    assert with_ic.t[k[0]] >= 2.0 - 1e-9  # nothing to correct before the push
    assert np.all(with_ic.mode[(with_ic.t[:-1] > 2.05) & (with_ic.t[:-1] < 2.5)] == -1)
    held = with_ic.zmp[with_ic.mode == -1]
    # the first corrective steps aim the ZMP at the heel; from then on it is held there
    assert held[0] > held[1] > held[2] >= heel - 1e-4
    np.testing.assert_allclose(held[3:], heel, atol=2e-5)


def test_paper_switching_overshoots_more(humanoid, demo_runs):
    with_ic, _, sc = demo_runs
    paper = simulate(humanoid, sc.with_switching("paper"))
    assert paper.summary["max_violation"] > 10 * max(with_ic.summary["max_violation"], 1e-6)
    assert paper.summary["max_violation"] < 0.02  # about |r'| dt, millimetres


def test_min_norm_law_recovers_less_than_the_weighted_law(humanoid, demo_runs):
    """Law (14) is the weakest of the three (the paper: it does not recover from the scenario's push).
    With the limbs' ground clearance kept (the position limits' condition) its swing foot no longer
    goes through the floor and it recovers 42 N s; its limit is 42.0 N s against the weighted law's
    42.9 N s (docs/demo.md), so at 42.5 N s only the weighted law recovers."""
    from zmpguard.runtime.running.batch import scale_push

    _, _, sc = demo_runs
    mn = simulate(humanoid, scale_push(sc.with_law("min-norm"), 0, 42.5), warn=False)
    wt = simulate(humanoid, scale_push(sc, 0, 42.5), warn=False)
    assert not mn.summary["recovered"] and wt.summary["recovered"]


def test_results_save(tmp_path, demo_runs):
    with_ic, _, _ = demo_runs
    paths = with_ic.save(tmp_path)
    data = np.load(paths["npz"])
    np.testing.assert_array_equal(data["zmp"], with_ic.zmp)
    assert list(data["joint_names"]) == with_ic.joint_names
    lines = paths["csv"].read_text().splitlines()
    assert len(lines) == with_ic.summary["steps"] + 1
    assert lines[0].startswith("t,q_stance_ankle")
    assert json.loads(paths["summary"].read_text())["recovered"] is True


@pytest.mark.build
def test_cli_simulate_and_demo(tmp_path, build_root, monkeypatch):
    from zmpguard.cli.main import main

    monkeypatch.setenv("ZMPGUARD_BUILD_DIR", str(build_root))
    runner = CliRunner()
    r = runner.invoke(main, ["simulate", "single_joint", "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output.strip().splitlines()[-1])
    for key in ("zmp_min", "zmp_max", "support", "max_violation", "corrective_fraction", "final_error",
                "recovered", "steps", "wall_s"):
        assert key in s
    assert s["steps"] == 3000 and s["recovered"]
    r = runner.invoke(main, ["simulate", "single_joint", "--no-invariance", "--json"])
    assert json.loads(r.output.strip().splitlines()[-1])["corrective_fraction"] == 0
    r = runner.invoke(main, ["simulate", "single_joint", "--scenario", "nope"])
    assert r.exit_code == 2 and "bundled" in r.output
    out = tmp_path / "demo"
    r = runner.invoke(main, ["demo", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "with invariance" in r.output
    for name in ("one_leg_push_zmp.png", "one_leg_push_snapshots.png", "one_leg_push_joints.png",
                 "one_leg_push_mode.png", "comparison.json", "one_leg_push_invariance.npz",
                 "one_leg_push_nominal.csv"):
        assert (out / name).stat().st_size > 0, name
    comp = json.loads((out / "comparison.json").read_text())
    assert comp["invariance"]["recovered"] and not comp["nominal"]["recovered"]
    assert (out / "one_leg_push_report.html").stat().st_size > 0  # the demo writes its report by default


def test_python_driver_is_bit_identical(humanoid):
    """Stepping the compiled loop from Python (StepLoop) gives the C driver's numbers exactly."""
    sc = _scenario(humanoid, "one_leg_push")
    a = simulate(humanoid, sc)
    b = simulate(humanoid, sc, driver="python")
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(a.zmp, b.zmp)
    np.testing.assert_array_equal(a.mode, b.mode)


@pytest.mark.parametrize("kick", [13, 16])  # inside a ring of 8, and at a ring boundary
def test_steploop_events_edit_the_live_state(single, kick):
    from zmpguard.runtime.simulate import initial_state
    from zmpguard.runtime.steploop import StepLoop

    sc = _scenario(single, "single_joint_push")
    N = 37  # not a multiple of the ring size
    des = np.asfortranarray(sc.trajectory.sample(np.arange(N) * sc.dt))
    p = sc.params(single.param_layout)
    x0 = initial_state(single, sc.start)
    loop = StepLoop(single, x0, des, p, ring=8)
    for k in range(N):
        if k == kick:
            loop.state[1] += 0.5  # a velocity kick before step `kick`
        loop.step()
    xp, log = loop.result()
    # the same by C stretches with the kick applied in between
    x1, l1 = single.simulate(x0, des[:, :kick], p, kick)
    x_kick = x1[:, -1].copy()
    x_kick[1] += 0.5
    x2, l2 = single.simulate(x_kick, des[:, kick:], p, N - kick)
    np.testing.assert_array_equal(xp[:, :kick], x1[:, :kick])
    np.testing.assert_array_equal(xp[:, kick], x_kick)
    np.testing.assert_array_equal(xp[:, kick + 1:], x2[:, 1:])
    np.testing.assert_array_equal(log, np.hstack([l1, l2]))


@pytest.mark.parametrize("driver", ["c", "python"])
def test_divergence_keeps_the_run_so_far(single, driver, caplog):
    """Gains far too stiff for dt blow the state up: the run stops with a warning
    and keeps every finite sample instead of raising and losing the output."""
    sc = load_scenario({"duration": 3.0, "dt": 0.05, "gains": {"omega": 200.0},
                        "pushes": [{"t": 0.5, "point": "tip", "impulse": [0.3, 0.0]}]},
                       single.joint_names, single.point_names, tuple(single.support))
    with caplog.at_level("WARNING"):
        res = simulate(single, sc, driver=driver)
    s = res.summary
    assert s["diverged"] and not s["recovered"]
    assert 0 < s["steps"] < sc.n_steps
    assert s["diverged_at"] == pytest.approx((s["steps"] + 1) * sc.dt)
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.zmp))
    assert res.q.shape[0] == s["steps"] + 1
    assert "non-finite" in caplog.text


@pytest.mark.parametrize("front, back", [(20.0, 0.0), (30.0, 0.0), (40.0, 0.0), (0.0, 8.0)])
def test_humanoid_pushes_keep_the_zmp_inside(humanoid, front, back):
    """A set of shoulder pushes (from the front, -x, and from behind, +x) with the
    swing-heel push: the ZMP stays within [0, 0.3] m to 0.1 mm and the robot recovers."""
    sc = _scenario(humanoid, "one_leg_push")
    pushes = [Push(2.0, "shoulder", (-front + back, 0.0)), Push(4.0, "swing_heel", (4.2, 0.0))]
    res = simulate(humanoid, sc.with_pushes(pushes))
    s = res.summary
    assert s["max_violation"] <= 1e-4 and s["recovered"], s
    assert s["max_friction_ratio"] < 0.5  # a rubber sole holds (mu ~ 0.6-1)
    nominal = simulate(humanoid, sc.with_pushes(pushes).with_law("off")).summary
    if front >= 30 or back >= 8:  # beyond what nominal control alone keeps inside the foot
        assert not nominal["zmp_inside"]


def test_cli_simulate_a_new_robot_from_files(tmp_path, build_root, monkeypatch):
    """A robot nobody bundled, with its own scenario file, end to end through the CLI."""
    from zmpguard.cli.main import main

    robot = tmp_path / "hopper.yaml"
    robot.write_text("""
name: hopper
support: [-0.08, 0.12]
links:
  - {name: foot, mass: 0.5, com: [0.02, 0.01], inertia: 0.001, points: {heel: [-0.08, 0], toe: [0.12, 0]}}
  - name: leg
    parent: foot
    joint: {name: ankle, origin: [0, 0.03], axis: y, limits: [-1, 1], K: 80}
    mass: 2.0
    com: [0, 0.25]
    inertia: 0.02
    points: {knee: [0, 0.5]}
  - name: body
    parent: leg
    joint: {name: knee, origin: [0, 0.5], axis: -y, limits: [-2, 2], K: 80}
    mass: 4.0
    com: [0, 0.2]
    inertia: 0.05
    points: {chest: [0, 0.35]}
""")
    scen = tmp_path / "hop.yaml"
    scen.write_text("""
name: hop
duration: 3.0
dt: 0.001
postures: {bent: {ankle: 0.05, knee: 0.3}}
trajectory: [{posture: bent, start: 0.2, duration: 0.8}]
gains: {omega: 8.0}
controller: {law: weighted, weights: {knee: 5.0}}
pushes: [{t: 1.2, point: chest, impulse: [-1.0, 0.0]}]
""")
    monkeypatch.setenv("ZMPGUARD_BUILD_DIR", str(build_root))
    r = CliRunner().invoke(main, ["simulate", str(robot), "--scenario", str(scen), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output.strip().splitlines()[-1])
    assert s["robot"] == "" or s["scenario"] == "hop"
    assert s["support"] == [-0.08, 0.12] and s["steps"] == 3000
    assert s["max_violation"] <= 1e-4 and s["corrective_fraction"] > 0 and s["recovered"]
    r = CliRunner().invoke(main, ["simulate", str(robot)])
    assert r.exit_code == 2 and "--scenario" in r.output


def test_saved_run_loads_back_and_replots(tmp_path, demo_runs, humanoid):
    from zmpguard.cli.main import main
    from zmpguard.runtime.simulate import load_result

    with_ic, without, _ = demo_runs
    a = with_ic.save(tmp_path)["npz"]
    b = without.save(tmp_path)["npz"]
    back = load_result(a)
    np.testing.assert_array_equal(back.zmp, with_ic.zmp)
    np.testing.assert_array_equal(back.q, with_ic.q)
    assert back.scenario.to_dict() == with_ic.scenario.to_dict()
    desc = humanoid.description
    np.testing.assert_array_equal(back.scenario.params([("KP", 8), ("w", 8)], desc),
                                  with_ic.scenario.params([("KP", 8), ("w", 8)], desc))
    assert back.segments == with_ic.segments and back.summary["recovered"]
    r = CliRunner().invoke(main, ["plot", str(a), "--compare", str(b), "--out", str(tmp_path / "figs")])
    assert r.exit_code == 0, r.output
    assert len(list((tmp_path / "figs").glob("*.png"))) == 5  # zmp, snapshots, joints, mode, active conditions
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    r = CliRunner().invoke(main, ["plot", str(tmp_path / "junk.npz")])
    assert r.exit_code == 2 and "cannot read" in r.output


def _cut(res, m):
    """``res`` as if it had ended after step ``m`` (the arrays a diverged or stopped run keeps)."""
    import dataclasses

    N = len(res.zmp)
    cut = {}
    for f in dataclasses.fields(res):
        x = getattr(res, f.name)
        if isinstance(x, np.ndarray) and x.ndim and len(x) in (N, N + 1):
            cut[f.name] = x[:m + (len(x) - N)]
    return dataclasses.replace(res, summary={**res.summary, "steps": m, "diverged": True}, **cut)


def test_a_run_that_ended_early_loads_back(tmp_path, demo_runs):
    """A run kept up to where it diverged (or was stopped) saves and loads back with its steps;
    a file whose arrays disagree with its summary's steps is refused, naming both counts."""
    import dataclasses

    from zmpguard.runtime.errors import SimulationError
    from zmpguard.runtime.simulate import load_result

    with_ic = demo_runs[0]
    short = _cut(with_ic, 1234)
    back = load_result(short.save(tmp_path / "short")["npz"])
    assert len(back.zmp) == 1234 and len(back.t) == 1235 and back.summary["diverged"]
    np.testing.assert_array_equal(back.q, with_ic.q[:1235])
    lying = dataclasses.replace(short, summary={**short.summary, "steps": len(with_ic.zmp)})
    with pytest.raises(SimulationError, match="saved 1234 steps .* summary's 6000 steps"):
        load_result(lying.save(tmp_path / "lying")["npz"])


def test_zmp_between_samples_stays_inside(humanoid):
    """The bound holds between the 1 kHz samples too: with v held, the plant is
    re-integrated in 4 sub-steps per step and the ZMP checked at each."""
    sc = _scenario(humanoid, "one_leg_push")
    n, N, dt = humanoid.n, sc.n_steps, sc.dt
    p = sc.params(humanoid)
    des = sc.trajectory.sample(np.arange(N) * dt)
    ctrl, step = humanoid.function("controller"), humanoid.function("plant_step")
    fd, zmp, imp = humanoid.function("forward_dynamics"), humanoid.function("zmp"), humanoid.function("impulse")
    names = [x for x in humanoid.point_names if not x.startswith("joint:")]
    from zmpguard.runtime.simulate import initial_state

    x = initial_state(humanoid, sc.start)
    pushes = {int(round(ps.t / dt)): ps for ps in sc.pushes}
    worst = 0.0
    for k in range(N):
        if k in pushes:
            F = np.zeros((2, len(names)), order="F")
            F[:, names.index(pushes[k].point)] = pushes[k].impulse
            x = x.copy()
            x[n:2 * n] = imp(x[:n], x[n:2 * n], F)
        v, _u, _log = ctrl(x, des[:, k], p)
        xs = x
        for _ in range(4):
            xs = step(xs, v, dt / 4)
            r = float(flat(zmp(xs[:n], xs[n:2 * n], fd(xs[:n], xs[n:2 * n], xs[2 * n:])))[0])
            worst = max(worst, r - sc.admissible[1], sc.admissible[0] - r)
        x = step(x, v, dt)
    assert worst <= 1e-4, worst
