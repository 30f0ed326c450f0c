"""One pipeline over both model kinds (issue 26): the one decision (runtime/kinds.py), the
refusals before any build, and a 3-D robot through the same calls as a planar one
(scenario -> simulate -> Controller -> MuJoCo -> figures, animation, report), checked
against the kind-specific code it replaced (bitwise) and against physics where it is new
(force pulses)."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from helpers import MINI3D
from zmpguard.cli.main import main
from zmpguard.codegen.description import load_description
from zmpguard.runtime.errors import KindError, ScenarioError
from zmpguard.runtime.kinds import ONLY, PLANAR, SPATIAL, kind_of, require_kind
from zmpguard.runtime.scenario import load_scenario, load_scenario_for, scenario_kind

#: a 3-D scenario for mini3d: stand, pushed sideways at the chest at 0.2 s
MINI_SCENARIO = {"name": "mini_lateral", "model": "spatial", "robot": "mini3d", "duration": 2.0, "posture": {},
                 "controller": {"law": "nearest"}, "constraints": {"margin": 0.005},
                 "pushes": [{"t": 0.2, "point": "chest", "impulse": [0.0, 5.0, 0.0]}]}


@pytest.fixture(scope="module")
def mini_build(build_root):
    from zmpguard.runtime.library import load_build

    return load_build(MINI3D, build_root=build_root)


@pytest.fixture(scope="module")
def mini_sc(mini_build):
    return load_scenario_for(mini_build, MINI_SCENARIO)


def test_kind_of_reads_every_carrier():
    talos, h8 = load_description("talos3d"), load_description("humanoid8")
    assert (kind_of(talos), kind_of(h8)) == (SPATIAL, PLANAR)
    assert kind_of(talos.to_dict()) == SPATIAL and kind_of(h8.to_dict()) == PLANAR
    assert kind_of({"manifest": None, "support_polygon": []}) == SPATIAL  # a saved run's arrays, by name
    assert kind_of({"t": 0, "zmp": 0}) == PLANAR
    assert scenario_kind("one_foot_frontal") == SPATIAL and scenario_kind("one_leg_push") == PLANAR
    assert scenario_kind(MINI_SCENARIO) == SPATIAL
    with pytest.raises(KindError, match="cannot tell"):
        kind_of(3.0)


def test_require_kind_names_the_kind_and_what_exists_instead():
    with pytest.raises(KindError) as ei:
        require_kind(load_description("talos3d"), "phase", "talos3d")
    msg = str(ei.value)
    assert "\n" not in msg and "spatial (3-D)" in msg and "planar robots only" in msg and "instead" in msg
    assert (ei.value.kind, ei.value.feature) == (SPATIAL, "phase")
    require_kind(load_description("humanoid8"), "phase")  # planar: no refusal
    for feature, (kind, what, instead) in ONLY.items():
        assert kind in (PLANAR, SPATIAL) and what.split()[-1] in ("is", "are") and instead, feature


def test_a_scenario_of_the_other_kind_is_one_line_naming_both():
    talos = load_description("talos3d")
    with pytest.raises(KindError, match=r"model: scenario 'one_leg_push' \(written for humanoid8\) is planar, "
                                        r"and talos3d is a spatial \(3-D\) robot.*one_foot_frontal"):
        load_scenario_for(talos, "one_leg_push")
    with pytest.raises(ScenarioError, match=r"is spatial \(3-D\), and the robot is a planar robot.*one_leg_push"):
        load_scenario("one_foot_frontal", ["a"], ["p"], (0.0, 0.3))


def _cli(*args: str) -> tuple[int, str]:
    r = CliRunner().invoke(main, list(args))
    return r.exit_code, r.output


@pytest.mark.parametrize("command", [
    ["capture"], ["phase", "--zmp", "0.0"], ["actuators"],
    ["simulate", "--constraints", "zmp_margin=0"], ["simulate", "--actuators", "rigid"],
])
def test_planar_only_commands_refuse_a_3d_robot_before_any_build(tmp_path, command):
    robot = tmp_path / "mini3d.yaml"
    robot.write_text(yaml.safe_dump(MINI3D))
    builds = tmp_path / "builds"
    code, out = _cli(command[0], str(robot), *command[1:], "--build-dir", str(builds))
    assert code == 2 and out.startswith("error: ") and len(out.strip().splitlines()) == 1, out
    assert "spatial (3-D) robot" in out and "instead" in out, out
    assert not builds.exists() or not any(builds.iterdir())  # nothing was generated or compiled


def test_the_wrong_kind_of_scenario_is_refused_before_any_build(tmp_path):
    builds = tmp_path / "builds"
    code, out = _cli("simulate", "talos3d", "--scenario", "one_leg_push", "--build-dir", str(builds))
    assert code == 2 and "is planar, and talos3d is a spatial (3-D) robot" in out and len(out.splitlines()) == 1
    assert not builds.exists() or not any(builds.iterdir())


def test_3d_scenario_loaded_for_a_robot_offers_what_a_run_needs(mini_sc):
    n = len(MINI3D["links"]) - 1
    assert mini_sc.kind == SPATIAL and mini_sc.n_steps == 2000 and mini_sc.start.shape == (n,)
    des = mini_sc.trajectory.sample(np.arange(3) * 1e-3)
    assert des.shape == (4 * n, 3) and not np.any(des)  # the zero posture held, its rates 0
    assert mini_sc.corrective_law == "nearest" and mini_sc.with_law("off").corrective_law == "nearest"
    assert mini_sc.with_law("min-norm").law == "min-norm" and mini_sc.with_law("capture").law == "capture"


def test_3d_pushes_take_a_duration_and_the_planar_checks():
    d = copy.deepcopy(MINI_SCENARIO)
    d["pushes"][0]["duration"] = 0.02
    sc = load_scenario_for(load_description(MINI3D), d)
    assert sc.pushes[0].duration == 0.02 and sc.pushes[0].steps(sc.dt) == (200, 20)
    assert sc.to_dict()["pushes"][0]["duration"] == 0.02
    assert "duration" not in load_scenario_for(load_description(MINI3D), MINI_SCENARIO).to_dict()["pushes"][0]
    for dur, match in ((1e-4, "at least one control step"), (1.9, "after the scenario")):
        d["pushes"][0]["duration"] = dur
        with pytest.raises(ScenarioError, match=match):
            load_scenario_for(load_description(MINI3D), d)


def test_simulate_takes_a_3d_scenario_the_same_as_its_keyword_form(mini_build, mini_sc):
    """simulate(build, scenario) and the keyword form simulate_spatial(...) run the one loop:
    the same arrays bit for bit, the C and the Python driver too."""
    from zmpguard.runtime.simulate import simulate
    from zmpguard.runtime.simulate_spatial import SpatialPush, SpatialResult, simulate_spatial

    res = simulate(mini_build, mini_sc)
    assert isinstance(res, SpatialResult) and res.summary["scenario"] == "mini_lateral" and res.summary["recovered"]
    old = simulate_spatial(mini_build, np.zeros(4), 2.0, [SpatialPush(0.2, "chest", (0.0, 5.0, 0.0))], law="nearest",
                           margin=0.005)
    py = simulate(mini_build, mini_sc, driver="python", chunk=97)
    for k in ("q", "qd", "tau", "zmp", "wrench", "u", "v", "active", "edges_active"):
        assert np.array_equal(getattr(res, k), getattr(old, k)), k
        assert np.array_equal(getattr(res, k), getattr(py, k)), k
    assert {k: v for k, v in res.summary.items() if k not in ("wall_s", "scenario", "scenario_spec")} == \
        {k: v for k, v in old.summary.items() if k != "wall_s"}


def test_a_3d_force_pulse_is_the_impulse_spread_over_its_steps(mini_build, mini_sc):
    """A pulse of one step is the impulse itself (bitwise); over 20 ms it is 20 equal velocity
    jumps whose momentum adds up to the impulse (J^T F through M: the same total as one jump)."""
    from zmpguard.runtime.simulate import impulse_schedule, simulate

    imp = simulate(mini_build, mini_sc)
    one = mini_sc.with_pushes([dataclasses.replace(mini_sc.pushes[0], duration=mini_sc.dt)])
    assert np.array_equal(simulate(mini_build, one).q, imp.q)
    pulse = mini_sc.with_pushes([dataclasses.replace(mini_sc.pushes[0], duration=0.02)])
    sched = impulse_schedule(mini_build, pulse)
    assert sorted(sched) == list(range(200, 220))
    total = sum(sched.values())
    col = [p for p in mini_build.point_names if not p.startswith("joint:")].index("chest")
    np.testing.assert_allclose(total[:, col], [0.0, 5.0, 0.0], rtol=0, atol=1e-12)
    res = simulate(mini_build, pulse)
    assert res.summary["recovered"] and not np.array_equal(res.q, imp.q)


def test_the_controller_runs_a_3d_build_and_matches_the_compiled_loop(mini_build, mini_sc):
    """Controller(build, 3-D scenario) at the states of a compiled run (q, q' and the plant's
    motor state tau) gives that run's v and logged ZMP: the plug-in and the closed loop are one
    controller with the same parameters and desired samples."""
    from zmpguard.runtime.controller import Controller
    from zmpguard.runtime.simulate import simulate

    res = simulate(mini_build, mini_sc)
    ctl = Controller(mini_build, mini_sc)
    worst = 0.0
    for k in list(range(0, 2000, 7)) + [199, 200, 201]:
        ctl.reset(res.q[k], res.qd[k], res.tau[k])
        v = ctl.step_v(k * mini_sc.dt, res.q[k], res.qd[k])
        worst = max(worst, float(np.abs(v - res.v[k]).max() / (1 + np.abs(res.v[k]).max())))
        assert np.abs(ctl.log["zmp"] - res.zmp[k]).max() <= 1e-12
    assert worst <= 1e-12
    planar = load_scenario("single_joint_push", ["ankle"], ["heel", "toe", "tip"], (-0.1, 0.1))
    with pytest.raises(KindError, match="is planar, and mini3d is a spatial"):
        Controller(mini_build, planar)


@pytest.mark.mujoco
def test_3d_validation_saves_plots_animates_and_reports(mini_build, mini_sc, tmp_path):
    """validate(build, 3-D scenario): both laws on MuJoCo (the sole free), saved as npz that
    report, animate and plot read back; a timestep that does not divide dt is refused."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.mjcf import ContactSettings
    from zmpguard.runtime.contact.validate_spatial import SpatialMujocoRun, validate_spatial_run
    from zmpguard.runtime.report import write_report
    from zmpguard.runtime.runinfo import load_any
    from zmpguard.runtime.validate import validate
    from zmpguard.runtime.views.validate_plots import save_validation_figures

    sc = dataclasses.replace(mini_sc, duration=0.6)
    val = validate(mini_build, sc)
    assert list(val.summary) == ["nearest", "off"] and not val.summary["nearest"]["rolled"]
    files = val.save(tmp_path)
    back = load_any(files["nearest"])
    assert isinstance(back, SpatialMujocoRun) and np.array_equal(back.zmp, val.runs["nearest"].zmp)
    assert back.summary == val.runs["nearest"].summary and back.joint_names == list(mini_build.joint_names)
    figs = save_validation_figures(val, mini_build.segments, tmp_path)
    assert {"top", "lift", "nearest_snapshots", "off_snapshots"} <= set(figs) and all(p.is_file() for p in figs.values())
    rep = write_report([back, load_any(files["off"])], tmp_path / "r.html", fps=5, speed=2.0)
    html = rep.path.read_text(encoding="utf-8")
    assert "MuJoCo, with invariance control (nearest)" in html and "largest corner height above the floor" in html
    with pytest.raises(ScenarioError, match="dt: the control period 0.001 s is not a multiple of MuJoCo's timestep"):
        validate_spatial_run(mini_build, sc, ContactSettings(timestep=0.0007))


def test_the_push_limit_bisects_a_3d_push_and_invariance_control_raises_it(mini_build, mini_sc, tmp_path):
    """zmpguard limit on a 3-D robot: the same bisection (batch.push_limit) over the 3-D verdict;
    invariance control recovers from a larger lateral push than nominal control."""
    from zmpguard.runtime.batch import push_limits

    on, off = push_limits(mini_build, mini_sc, ["nearest", "off"], hi=16.0, tol=0.5)
    assert on.law == "nearest" and off.law == "off" and on.limit > off.limit > 0, (on, off)
    assert all(isinstance(m, float) for m, _ in on.runs) and not on.bracket_hit
    # the 3-D capture law (issue 27) takes a larger lateral push than the greedy law
    cap, = push_limits(mini_build, mini_sc, ["capture"], hi=16.0, tol=0.5)
    assert cap.limit > on.limit, (cap, on)
