"""3-D scenario files: the bundled ones load and validate against the schema, bad
input is one line naming the field (and the schema refuses the same layout and
range errors), the robot's joints, limits and points are checked, and the CLI
runs a scenario file on a small 3-D robot."""

from __future__ import annotations

import copy
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml

from zmpguard.codegen import load_description
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.inputs import load_yaml
from zmpguard.runtime.scenario_spatial import SpatialScenario, bundled_spatial_scenarios, load_spatial_scenario
from zmpguard.runtime.schemas import load_schema

from helpers import MINI3D

_ROOT = Path(__file__).resolve().parent.parent


def _schema() -> jsonschema.Draft202012Validator:
    s = load_schema("spatial_scenario")
    jsonschema.Draft202012Validator.check_schema(s)
    return jsonschema.Draft202012Validator(s)


def _raw(name: str) -> dict:
    return load_yaml((_ROOT / "runtime" / "scenarios_spatial" / f"{name}.yaml").read_text(encoding="utf-8"), name)


def test_bundled_scenarios_load_for_talos3d_and_validate():
    assert bundled_spatial_scenarios("talos3d") == ["one_foot_frontal", "one_foot_lateral"]
    assert bundled_spatial_scenarios("talos3d", training=True) == ["one_foot_frontal", "one_foot_frontal_train",
                                                                   "one_foot_lateral", "one_foot_lateral_train"]
    assert bundled_spatial_scenarios("g1") == ["g1_one_foot_frontal", "g1_one_foot_lateral"]
    talos = load_description("talos3d")
    for name, imp in (("one_foot_frontal", (20.0, 0.0, 0.0)), ("one_foot_lateral", (0.0, 13.0, 0.0))):
        _schema().validate(_raw(name))
        sc = load_spatial_scenario(name, talos)
        assert sc.robot == "talos3d" and sc.duration == 3.0 and sc.margin == 0.005 and sc.law == "capture"
        assert set(sc.enabled) == {"contact", "friction", "position", "torque"} and sc.capture == {"fail_margin": 0.04}
        assert [(p.t, p.point, p.impulse) for p in sc.pushes] == [(0.2, "torso_2_link", imp)]
        q = sc.q_ref(talos.joint_names)
        assert q.shape == (22,) and q[talos.joint_names.index("leg_right_4_joint")] == 1.2
        assert np.count_nonzero(q) == 12
        # the round trip through the YAML layout gives the same scenario
        again = load_spatial_scenario(sc.to_dict(), talos)
        assert again == SpatialScenario(**{**again.__dict__, "source": again.source}) and again.to_dict() == sc.to_dict()
        _schema().validate(sc.to_dict())


#: (mutation, the field the loader names, a word of its message); each also fails the schema
_BAD = [
    (lambda d: d.__setitem__("extra", 1), "unknown key", "extra"),
    (lambda d: d.pop("model"), "model", "model: spatial"),
    (lambda d: d.__setitem__("model", "planar"), "model", "spatial"),
    (lambda d: d.pop("posture"), "posture", "missing"),
    (lambda d: d.__setitem__("duration", -1.0), "duration", "> 0"),
    (lambda d: d.__setitem__("dt", "fast"), "dt", "number"),
    (lambda d: d["posture"].__setitem__("leg_left_4_joint", "bent"), "posture.leg_left_4_joint", "number"),
    (lambda d: d.__setitem__("gains", {"omega": 0.0}), "gains.omega", "> 0"),
    (lambda d: d.__setitem__("gains", {"KP": 1.0}), "gains", "unknown key"),
    (lambda d: d.__setitem__("controller", {"law": "capture", "capture": {"lamb": 3}}), "controller.capture",
     "unknown key"),
    (lambda d: d.__setitem__("controller", {"switching": "sometimes"}), "controller.switching", "predictive"),
    (lambda d: d.__setitem__("controller", {"weights": {"leg_left_4_joint": -1.0}}),
     "controller.weights.leg_left_4_joint", "> 0"),
    (lambda d: d.__setitem__("constraints", {"margin": -0.01}), "constraints.margin", "below"),
    (lambda d: d.__setitem__("constraints", {"enabled": ["contact", "zmp_moment"]}), "constraints.enabled[1]",
     "friction"),
    (lambda d: d.__setitem__("constraints", {"enabled": ["contact", "contact"]}), "constraints.enabled", "twice"),
    (lambda d: d.__setitem__("constraints", {"mu": 0}), "constraints.mu", "> 0"),
    (lambda d: d["pushes"][0].__setitem__("impulse", [20.0, 0.0]), "pushes[0].impulse", "[x, y, z]"),
    (lambda d: d["pushes"][0].__setitem__("impulse", [20.0, "x", 0.0]), "pushes[0].impulse[1]", "number"),
    (lambda d: d["pushes"][0].pop("point"), "pushes[0].point", "missing"),
    (lambda d: d["pushes"][0].__setitem__("force", 1), "pushes[0]", "unknown key"),
    (lambda d: d.__setitem__("pushes", {"t": 0.2}), "pushes", "list"),
]


@pytest.mark.parametrize("k", range(len(_BAD)))
def test_bad_scenarios_are_one_line_naming_the_field_and_the_schema_agrees(k):
    mutate, where, word = _BAD[k]
    d = copy.deepcopy(_raw("one_foot_frontal"))
    mutate(d)
    with pytest.raises(ScenarioError) as ei:
        load_spatial_scenario(d)
    msg = str(ei.value)
    assert "\n" not in msg and where in msg and word in msg, msg
    assert not _schema().is_valid(d)


def test_the_robot_is_checked_joints_limits_points():
    talos = load_description("talos3d")
    d = _raw("one_foot_frontal")
    bad_joint = {**d, "posture": {"knee": 0.3}}
    with pytest.raises(ScenarioError, match=r"posture: unknown joint 'knee' \(the scenario is for talos3d\)"):
        load_spatial_scenario(bad_joint, talos)
    lo, hi = talos.limits[talos.joint_names.index("leg_left_4_joint")]
    beyond = {**d, "posture": {**d["posture"], "leg_left_4_joint": hi + 0.1}}
    with pytest.raises(ScenarioError, match=r"posture.leg_left_4_joint: .* outside the joint's limits"):
        load_spatial_scenario(beyond, talos)
    bad_point = copy.deepcopy(d)
    bad_point["pushes"][0]["point"] = "nose"
    with pytest.raises(ScenarioError, match=r"pushes\[0\].point: unknown point 'nose'"):
        load_spatial_scenario(bad_point, talos)
    late = copy.deepcopy(d)
    late["pushes"][0]["t"] = 5.0
    with pytest.raises(ScenarioError, match=r"pushes\[0\].t"):
        load_spatial_scenario(late)
    # without a robot only the layout is checked
    assert load_spatial_scenario(bad_joint).posture == {"knee": 0.3}


@pytest.mark.build
def test_cli_runs_a_scenario_file_on_a_small_3d_robot(tmp_path, build_root):
    """`zmpguard simulate ROBOT --scenario FILE`: the file's law and push decide the run
    (a lateral push: recovered under nearest, tipped over the left edge with --law off),
    a bad file is one line with exit 2 before any build. (The runs share the session's
    build folder: mini3d is compiled once per session.)"""
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    robot = tmp_path / "mini3d.yaml"
    robot.write_text(yaml.safe_dump(MINI3D))
    sc = {"name": "mini_lateral", "model": "spatial", "robot": "mini3d", "duration": 2.0, "posture": {},
          "controller": {"law": "nearest"}, "constraints": {"margin": 0.005},
          "pushes": [{"t": 0.2, "point": "chest", "impulse": [0.0, 5.0, 0.0]}]}
    path = tmp_path / "lateral.yaml"
    path.write_text(yaml.safe_dump(sc))
    bd = ["--build-dir", str(build_root)]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**sc, "pushes": [{"t": 0.2, "point": "chest", "impulse": [5.0]}]}))
    r = CliRunner().invoke(main, ["simulate", str(robot), "--scenario", str(bad), "--build-dir", str(tmp_path / "builds")])
    assert r.exit_code == 2 and "pushes[0].impulse" in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "builds").exists()
    r = CliRunner().invoke(main, ["simulate", str(robot), "--scenario", str(path), "--json", *bd])
    assert r.exit_code == 0, r.output
    import json

    s = json.loads(r.output)
    assert s["scenario"] == "mini_lateral" and s["law"] == "nearest" and s["recovered"] and not s["tipped"]
    assert s["zmp_max_outside_support"] <= -0.005 + 1e-6
    r = CliRunner().invoke(main, ["simulate", str(robot), "--scenario", str(path), "--law", "off", "--json", *bd])
    s = json.loads(r.output)
    assert s["law"] == "off" and s["tipped"] and s["tip_edge"] == "left"
    # zmpguard limit --sweep: the push at each magnitude, the runs' own verdicts, the figure
    sw = ["limit", str(robot), "--scenario", str(path), "--law", "nearest", "--engine", "own"]
    r = CliRunner().invoke(main, [*sw, "--sweep", "5:1:1", *bd])
    assert r.exit_code == 2 and "--sweep" in r.output and len(r.output.strip().splitlines()) == 1
    r = CliRunner().invoke(main, [*sw, "--sweep", "1:9:4", "--out", str(tmp_path / "sw"), "--json", *bd])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    recs = s["sweeps"]["nearest own"]
    assert [x["magnitude"] for x in recs] == [1.0, 5.0, 9.0] and recs[1]["recovered"] and recs[1]["flat"]
    assert recs[1]["final_posture_error"] < 0.01 and all(Path(f).is_file() for f in s["files"]) and len(s["files"]) == 2


@pytest.mark.heavy
def test_bundled_g1_scenarios_load_for_g1_and_stand_over_the_polygon():
    """The G1 scenarios check against the bundled g1 and their posture puts the CoM over the
    polygon's centre with the right foot off the ground (the stance posture solved offline)."""
    from zmpguard.codegen import build_model

    g1 = load_description("g1")
    m = build_model(g1)
    centre = np.mean(np.asarray(g1.support), axis=0)
    for name, imp in (("g1_one_foot_frontal", (4.0, 0.0, 0.0)), ("g1_one_foot_lateral", (0.0, 1.5, 0.0))):
        _schema().validate(_raw(name))
        sc = load_spatial_scenario(name, g1)
        assert sc.robot == "g1" and [(p.t, p.point, p.impulse) for p in sc.pushes] == [(0.2, "torso_link", imp)]
        q = sc.q_ref(g1.joint_names)
        assert q.shape == (29,)
        assert np.abs(np.asarray(m.com(q)).ravel()[:2] - centre).max() < 1e-5
        # per-edge margins: 0.25 of each edge's distance from the sole's centroid, at least 5 mm
        np.testing.assert_allclose(1e3 * sc.edge_margin(np.asarray(g1.support)), [6.89, 20.61, 6.89, 21.89], atol=0.01)
        pts = np.asarray(m.points(q))
        right_foot = [i for i, nm in enumerate(m.point_names) if nm.startswith("right_ankle")]
        assert pts[2, right_foot].min() > 0.1
