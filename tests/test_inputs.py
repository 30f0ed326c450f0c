"""The input-hardening layer (runtime/inputs.py), the physical validity check
(codegen/validity.py), scenario validation at the edge, the scenario template and
the CLI's one-line errors: each failure found by a hostile tester, reproduced."""

from __future__ import annotations

import copy
import json
import math
import os
import re
import time

import numpy as np
import pytest
from click.testing import CliRunner

from random_trees import random_tree
from zmpguard.cli.main import MAX_ERROR_CHARS, main
from zmpguard.codegen import RobotDescription, build_model, load_description
from zmpguard.codegen.scenario_template import find_com_posture, point_positions, scenario_template
from zmpguard.codegen.validity import (
    MAX_CONDITION,
    center_of_mass,
    check_validity,
    mass_matrices,
    mass_matrix,
    sample_postures,
)
from zmpguard.runtime import inputs
from zmpguard.runtime.errors import DescriptionError, ScenarioError
from zmpguard.runtime.inputs import excerpt, load_yaml
from zmpguard.runtime.scenario import MAX_STEPS, load_scenario


def _single() -> dict:
    return load_description("single_joint").to_dict()


def _bomb(levels: int = 9, width: int = 9) -> str:
    text = "a: &a [" + ", ".join(['"lol"'] * width) + "]\n"
    for i in range(1, levels):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        text += f"{cur}: &{cur} [" + ", ".join([f"*{prev}"] * width) + "]\n"
    return text


# ------------------------------------------------------------------- YAML
def test_yaml_12_scalars():
    d = load_yaml("a: 1e-9\nb: 017\nc: yes\nd: 0x1F\ne: -1.5E+3\nf: 2001-12-14\ng: ~\nh: true\ni: .5\nj: .inf", "x")
    assert d == {"a": 1e-9, "b": 17, "c": "yes", "d": 31, "e": -1500.0, "f": "2001-12-14", "g": None,
                 "h": True, "i": 0.5, "j": math.inf}
    assert isinstance(d["a"], float)
    # what a scenario writer types: sing_tol: 1e-9 is the number
    sc = load_scenario({"duration": 1.0, "bounds": [-0.1, 0.1], "controller": {"sing_tol": 1e-9}}, ["ankle"])
    assert sc.controller.sing_tol == 1e-9


def test_yaml_duplicate_keys_refused_with_lines():
    with pytest.raises(DescriptionError, match=r"line 3, column 1: duplicate key 'a' \(first at line 1\)"):
        load_yaml("a: 1\nb: 2\na: 3\n", "x.yaml")
    with pytest.raises(DescriptionError, match="duplicate key 'mass'"):
        RobotDescription.from_yaml(load_description("single_joint").to_yaml().replace(
            "mass: 0.6", "mass: 0.6\n  mass: 0.7"))


def test_yaml_syntax_error_is_one_line():
    with pytest.raises(DescriptionError) as e:
        load_yaml("name: [a\nlinks: {", "bad.yaml")
    msg = str(e.value)
    assert "\n" not in msg and "bad.yaml" in msg and "line 2, column 6" in msg


def test_alias_bomb_refused_fast_without_expanding():
    t0 = time.perf_counter()
    with pytest.raises(DescriptionError, match="alias bomb"):
        load_yaml(_bomb(), "bomb.yaml")
    assert time.perf_counter() - t0 < 1.0  # structural (linear) check; expanding would take minutes
    # the same bomb inside a description's mass
    text = "name: x\nsupport: [0, 1]\nlinks:\n - name: f\n   mass: " + _bomb().replace("\n", "\n     ")
    with pytest.raises(DescriptionError):
        RobotDescription.from_yaml(text)
    # modest aliases are fine
    assert load_yaml("l: &l [-1.0, 1.0]\nm: *l\n", "x") == {"l": [-1.0, 1.0], "m": [-1.0, 1.0]}


def test_recursive_alias_and_alias_count():
    with pytest.raises(DescriptionError, match="recursive alias"):
        load_yaml("a: &a [*a]", "x")
    many = "a: &a 1\nb: [" + ", ".join(["*a"] * (inputs.MAX_ALIASES + 1)) + "]"
    with pytest.raises(DescriptionError, match="aliases"):
        load_yaml(many, "x")


def test_deep_nesting_refused():
    for text in ("name: " + "[" * 500 + "]" * 500, "a:\n" + "".join("  " * i + "- \n" for i in range(1, 60))):
        with pytest.raises(DescriptionError, match="nesting deeper than 32"):
            load_yaml(text, "deep.yaml")
    urdf = re.sub(r"<!-- zmpguard:.*?-->", "<!-- zmpguard: " + "[" * 5000 + " -->",
                  load_description("single_joint").to_urdf(), flags=re.S)
    with pytest.raises(DescriptionError, match="zmpguard comment"):
        RobotDescription.from_urdf(urdf)
    deep_xml = "<robot name='r'>" + "<a>" * 500 + "</a>" * 500 + "</robot>"
    with pytest.raises(DescriptionError, match="deeper than 32"):
        RobotDescription.from_urdf(deep_xml)


def test_xml_entities_refused():
    bomb = ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;">]>'
            '<robot name="&b;"></robot>')
    ext = '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot name="&x;"/>'
    for text in (bomb, ext):
        with pytest.raises(DescriptionError, match="entity"):
            RobotDescription.from_urdf(text)


# -------------------------------------------------------------- encodings
@pytest.mark.parametrize("encode, match", [
    (lambda t: t.replace("single_joint", "caf\u00e9").encode("latin-1"), r"not UTF-8 text: byte 0xe9 at line \d+"),
    (lambda t: t.encode("utf-16"), "UTF-16"),
    (lambda t: t.encode("utf-32"), "UTF-32"),
    (lambda t: b"\x7fELF\x02\x01\x00\x00" + t.encode(), "binary"),
])
def test_encodings(tmp_path, encode, match):
    p = tmp_path / "r.yaml"
    p.write_bytes(encode(load_description("single_joint").to_yaml()))
    with pytest.raises(DescriptionError, match=match):
        load_description(p)
    with pytest.raises(ScenarioError, match=match):
        load_scenario(p, ["ankle"])


def test_utf8_bom_accepted_and_files_refused(tmp_path):
    p = tmp_path / "r.yaml"
    p.write_bytes(b"\xef\xbb\xbf" + load_description("single_joint").to_yaml().encode())
    assert load_description(p).name == "single_joint"
    with pytest.raises(DescriptionError, match="is a folder"):
        load_description(tmp_path / ".")
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (inputs.MAX_XML_BYTES + 1))
    with pytest.raises(DescriptionError, match="at most"):
        load_description(big)
    if hasattr(os, "mkfifo"):
        fifo = tmp_path / "fifo.yaml"
        os.mkfifo(fifo)
        with pytest.raises(ScenarioError, match="not a regular file"):
            load_scenario(fifo, ["ankle"])  # would block forever if opened


def test_excerpt_is_short_and_cheap():
    shared = [1.0] * 10
    for _ in range(8):
        shared = [shared] * 10  # 10^9 leaves if expanded
    t0 = time.perf_counter()
    text = excerpt(shared)
    assert len(text) <= inputs.EXCERPT_CHARS and time.perf_counter() - t0 < 0.1
    assert excerpt(10**5000) == "<integer of 16610 bits>"
    assert excerpt("x" * 10**6).startswith("'xxx") and len(excerpt("x" * 10**6)) <= inputs.EXCERPT_CHARS


# ------------------------------------------------------- description fields
@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["links"][0].__setitem__("com", [-1e200, 0.0]), "links[0].com[0]"),
    (lambda d: d["links"][1]["joint"].__setitem__("origin", [1e155, 0.0]), "links[1].joint.origin[0]"),
    (lambda d: d["links"][1].__setitem__("mass", 10**400), "links[1].mass"),
    (lambda d: d["links"][1].__setitem__("mass", 1e308), "links[1].mass"),
    (lambda d: d["links"][1].__setitem__("inertia", float("nan")), "links[1].inertia"),
    (lambda d: d.__setitem__("name", "x" * 240), "name"),
    (lambda d: d.__setitem__("name", "-rf"), "name"),
    (lambda d: d.__setitem__("name", "caf\u00e9"), "name"),
    (lambda d: d["links"][1].__setitem__("name", "y" * 65), "links[1].name"),
    (lambda d: d["links"][1]["joint"].__setitem__("limits", [-1e9, 1.0]), "links[1].joint.limits[0]"),
    (lambda d: d["links"][1]["joint"].__setitem__("K", 1e300), "links[1].joint.K"),
])
def test_description_numbers_and_names_name_the_field(mutate, field):
    d = _single()
    mutate(d)
    with pytest.raises(DescriptionError) as e:
        RobotDescription.from_dict(d)
    assert e.value.field == field, str(e.value)
    assert len(str(e.value)) < 300


def test_urdf_huge_mass_names_the_field():
    text = load_description("single_joint").to_urdf().replace('<mass value="0.6"', '<mass value="1e308"')
    with pytest.raises(DescriptionError, match=r"links\[1\]\.mass"):
        RobotDescription.from_urdf(text)
    long = load_description("single_joint").to_urdf()
    long = long.replace('"name": "single_joint"', '"name": "' + "z" * 240 + '"')
    with pytest.raises(DescriptionError, match="240 characters"):
        RobotDescription.from_urdf(long)


def test_dict_with_deep_or_recursive_values_refused():
    d = _single()
    deep: list = []
    for _ in range(2000):
        deep = [deep]
    d["description"] = deep
    with pytest.raises(DescriptionError, match="nested deeper"):
        load_description(d)
    r = _single()
    loop: list = []
    loop.append(loop)
    r["links"][1]["com"] = loop
    with pytest.raises(DescriptionError):
        load_description(r)


# ---------------------------------------------------------------- validity
@pytest.mark.parametrize("name", ["single_joint", "humanoid8"])
def test_numpy_mass_matrix_matches_casadi(name):
    desc = load_description(name)
    model = build_model(desc)
    for _, q in sample_postures(desc):
        assert np.allclose(mass_matrix(desc, q), np.array(model.mass_matrix(q)), rtol=1e-12, atol=1e-12)
        assert np.allclose(center_of_mass(desc, q), np.array(model.com(q)).ravel(), rtol=1e-12, atol=1e-12)


def test_numpy_mass_matrix_matches_casadi_random_trees():
    rng = np.random.default_rng(7)
    for _ in range(6):
        desc = RobotDescription.from_dict(random_tree(rng))
        model = build_model(desc)
        Q = rng.uniform(-2, 2, (5, desc.n_dof))
        Ms = mass_matrices(desc, Q)
        for q, M in zip(Q, Ms):
            assert np.allclose(M, np.array(model.mass_matrix(q)), rtol=1e-11, atol=1e-12)


def _chain(links: list[dict]) -> dict:
    d = {"name": "chain", "support": [-0.1, 0.1],
         "links": [{"name": "foot", "mass": 1.0, "com": [0.0, 0.0], "inertia": 0.0}]}
    parent = "foot"
    for i, lk in enumerate(links):
        d["links"].append({"name": f"l{i}", "parent": parent, "mass": lk.get("mass", 1.0), "com": lk["com"],
                           "inertia": lk.get("inertia", 0.0),
                           "joint": {"name": f"j{i}", "origin": lk.get("origin", [0.0, 0.0])}})
        parent = f"l{i}"
    return d


def test_point_mass_on_its_axis_is_singular_everywhere():
    d = _chain([{"com": [0.0, 0.5]}, {"com": [0.0, 0.0], "origin": [0.0, 0.5]}])
    with pytest.raises(DescriptionError, match=r"joint 'j1' moves no inertia.*") as e:
        RobotDescription.from_dict(d)
    assert e.value.field == "links[2].com"


def test_link_folding_onto_its_parent_axis_is_refused():
    # Both masses on l1 at the joint j0; l1's point mass 0.4 beyond j1, which is 0.4 from j0:
    # at q1 = pi it sits on j0's axis and j0 moves nothing. M at q = 0 is regular.
    d = _chain([{"com": [0.0, 0.0], "mass": 1e-3}, {"com": [0.0, 0.4], "origin": [0.0, 0.4]}])
    desc_like = copy.deepcopy(d)
    with pytest.raises(DescriptionError, match="j0' moves no inertia at some posture"):
        RobotDescription.from_dict(desc_like)


def test_coincident_joints_are_singular_by_sampling():
    # Two joints at the same point turning the same mass: M = m l^2 [[1, 1], [1, 1]] at every posture.
    d = _chain([{"com": [0.0, 0.0], "mass": 1.0, "inertia": 0.0}, {"com": [0.0, 0.4], "origin": [0.0, 0.0]}])
    with pytest.raises(DescriptionError, match="mass matrix is singular") as e:
        RobotDescription.from_dict(d)
    assert e.value.field in ("links[1]", "links[2]")


def test_ill_conditioned_model_is_refused():
    d = _chain([{"com": [0.0, 1.0], "mass": 1e3}, {"com": [0.0, 1e-4], "mass": 1e-9, "origin": [0.0, 1.0]}])
    with pytest.raises(DescriptionError, match="ill-conditioned|as little as"):
        RobotDescription.from_dict(d)


def test_accepted_random_trees_are_valid_everywhere_sampled():
    rng = np.random.default_rng(3)
    for _ in range(10):
        desc = RobotDescription.from_dict(random_tree(rng))
        Q = np.array([rng.uniform(lo, hi, 64) for lo, hi in desc.limits]).T
        w = np.linalg.eigvalsh(mass_matrices(desc, Q))
        assert np.all(w[:, 0] > 0) and np.all(w[:, -1] / w[:, 0] < MAX_CONDITION)
        check_validity(desc, n_random=64)


# ---------------------------------------------------------------- scenarios
_BASE = {"robot": "single_joint", "duration": 1.0, "dt": 0.001, "bounds": [-0.1, 0.1]}


@pytest.mark.parametrize("extra, field", [
    ({"controller": {"law": ["weighted"]}}, "controller.law"),
    ({"controller": {"switching": {"a": 1}}}, "controller.switching"),
    ({"pushes": 5}, "pushes"),
    ({"pushes": [{"t": 0.5, "point": ["tip"], "impulse": [1, 0]}]}, "pushes[0].point"),
    ({"gains": {"omega": 1e200}}, "gains.omega"),
    ({"gains": {"KP": 1e300, "KD": 1, "KA": 1}}, "gains.KP"),
    ({"pushes": [{"t": 0.5, "point": "tip", "impulse": [math.inf, 0]}]}, "pushes[0].impulse[0]"),
    ({"dt": 1e-12}, "dt"),
    ({"duration": 5000.0, "dt": 1e-3}, "dt"),
    ({"postures": {"a": {"ankle": 4.0}}, "start": "a"}, "postures.a.ankle"),
    ({"start": {"ankle": -3.5}}, "start.ankle"),
    ({"trajectory": [{"posture": {"ankle": 0.1}, "start": 2.0, "duration": 0.5}]}, "trajectory[0].start"),
    ({"trajectory": {"posture": {}}}, "trajectory"),
    ({"bounds": [-0.2, 0.1]}, "bounds[0]"),
    ({"bounds": [-0.1, 0.3]}, "bounds[1]"),
    ({"name": ["x"]}, "name"),
    ({"controller": 3}, "controller"),
    ({"controller": {"weights": {"ankle": -1.0}}}, "controller.weights.ankle"),
])
def test_scenario_errors_name_the_key(extra, field):
    data = {**_BASE, **extra}
    with pytest.raises(ScenarioError) as e:
        load_scenario(data, ["ankle"], ["tip"], (-0.1, 0.1), limits=[(-math.pi, math.pi)])
    assert e.value.field == field, str(e.value)


def test_scenario_steps_bounded_before_allocating():
    with pytest.raises(ScenarioError, match="steps; at most"):
        load_scenario({**_BASE, "duration": 6.0, "dt": 1e-6}, ["ankle"])
    sc = load_scenario({**_BASE, "duration": MAX_STEPS * 1e-3, "dt": 1e-3}, ["ankle"])
    assert sc.n_steps == MAX_STEPS


def test_blend_past_the_end_is_warned(caplog):
    sc = load_scenario({**_BASE, "trajectory": [{"posture": {"ankle": 0.1}, "start": 0.5, "duration": 1.0}]},
                       ["ankle"])
    assert len(sc.warnings) == 1 and "trajectory[0]" in sc.warnings[0] and "after the run" in caplog.text


# --------------------------------------------------------- scenario template
@pytest.mark.parametrize("name, com_x", [("single_joint", None), ("single_joint", 0.05), ("humanoid8", 0.2),
                                         ("humanoid8", None)])
def test_template_posture_stands_over_com_x(name, com_x):
    from zmpguard.codegen.scenario_template import inner_limits

    desc = load_description(name)
    q = find_com_posture(desc, com_x)
    target = 0.5 * sum(desc.support) if com_x is None else com_x
    # checked against the symbolic model's CoM, independently of the NumPy kinematics used to solve
    assert float(np.array(build_model(desc).com(q)).ravel()[0]) == pytest.approx(target, abs=1e-9)
    lo, hi = inner_limits(*np.array(desc.limits).T)
    assert np.all((lo - 1e-12 <= q) & (q <= hi + 1e-12))
    low = [p for p, xz in point_positions(desc, q).items() if p not in desc.root.points and xz[1] < -1e-9]
    assert not low
    text = scenario_template(desc, com_x)
    sc = load_scenario(load_yaml(text, "t"), desc.joint_names, desc.point_names(), desc.support,
                       limits=desc.limits)
    assert float(np.array(build_model(desc).com(sc.start)).ravel()[0]) == pytest.approx(target, abs=1e-5)
    assert sc.bounds == desc.support and sc.robot == desc.name and len(sc.pushes) == 1


def test_template_posture_keeps_every_joint_off_its_stops():
    """A leg whose knee range starts at 0 (IHMC Alexander's) and an ankle whose range ends
    near the balanced angle: the posture is bent off both stops by the margin, the CoM
    over mid-foot (the symbolic model's CoM, independent of the NumPy solve)."""
    from zmpguard.codegen.scenario_template import LIMIT_MARGIN, inner_limits

    d = _chain([{"com": [0.02, 0.2], "mass": 3.0}, {"com": [0.0, 0.2], "origin": [0.0, 0.4], "mass": 3.0},
                {"com": [0.0, 0.3], "origin": [0.0, 0.4], "mass": 10.0}])
    d["links"][2]["joint"]["limits"] = [0.0, 2.4]  # the knee: its stop at the straight leg
    d["links"][3]["joint"]["limits"] = [-0.02, 0.1]  # a narrow hip range: a quarter of it is under the margin
    desc = RobotDescription.from_dict(d)
    q = find_com_posture(desc)
    lo, hi = inner_limits(*np.array(desc.limits).T)
    assert np.all((lo - 1e-12 <= q) & (q <= hi + 1e-12)), (q, lo, hi)
    assert q[1] == pytest.approx(LIMIT_MARGIN) and lo[2] == pytest.approx(-0.02 + 0.25 * 0.12) and q[2] >= lo[2] > 0
    assert float(np.array(build_model(desc).com(q)).ravel()[0]) == pytest.approx(0.0, abs=1e-9)
    # a balance joint that would need its stop: the posture search moves the others instead
    d["links"][1]["joint"]["limits"] = [-0.05, 0.05]
    desc = RobotDescription.from_dict(d)
    q = find_com_posture(desc, com_x=0.06)
    lo, hi = inner_limits(*np.array(desc.limits).T)
    assert np.all((lo - 1e-9 <= q) & (q <= hi + 1e-9)), (q, lo, hi)
    assert float(np.array(build_model(desc).com(q)).ravel()[0]) == pytest.approx(0.06, abs=1e-6)


def test_template_refuses_com_outside_the_foot(tmp_path):
    res = CliRunner().invoke(main, ["scenario", "init", "humanoid8", "-o", str(tmp_path / "s.yaml"),
                                    "--com-x", "0.5"])
    assert res.exit_code == 2 and "com_x" in res.output and "outside the foot" in res.output


def test_cli_scenario_init_writes_a_file(tmp_path):
    out = tmp_path / "s.yaml"
    res = CliRunner().invoke(main, ["scenario", "init", "single_joint", "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["com_x"] == pytest.approx(0.0, abs=1e-6) and out.read_text().startswith("# Scenario for")
    res = CliRunner().invoke(main, ["scenario", "init", "single_joint", "-o", str(out)])
    assert res.exit_code == 2 and "--force" in res.output


# ---------------------------------------------------------------- CLI lines
def _one_error_line(res) -> str:
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in res.output, res.output
    assert len(errors[0]) <= MAX_ERROR_CHARS
    return errors[0]


@pytest.mark.parametrize("content, needle", [
    ("name: [a\nlinks: {", "line 2, column 6"),
    ("name: " + "[" * 500 + "]" * 500, "nesting"),
    (_bomb(), "alias bomb"),
    (b"\xff\xfename: x".decode("latin-1"), "UTF-8"),
])
def test_cli_descriptions_fail_in_one_line(tmp_path, content, needle):
    p = tmp_path / "r.yaml"
    p.write_bytes(content.encode("latin-1") if "\xff" in content else content.encode())
    line = _one_error_line(CliRunner().invoke(main, ["scenario", "init", str(p), "-o", str(tmp_path / "s.yaml")]))
    assert needle in line


def test_cli_long_messages_are_cut():
    from zmpguard.cli.main import _fail

    with pytest.raises(SystemExit) as e:
        _fail("x" * 10_000)
    assert e.value.code == 2


def test_validity_field_points_at_the_file_entry():
    # The singular link is listed first in the file; topological order moves it last.
    d = _chain([{"com": [0.0, 0.5]}, {"com": [0.0, 0.0], "origin": [0.0, 0.5]}])
    d["links"] = [d["links"][2], d["links"][0], d["links"][1]]
    with pytest.raises(DescriptionError) as e:
        RobotDescription.from_dict(d)
    assert e.value.field == "links[0].com" and "'j1'" in str(e.value)


def test_control_characters_are_one_error():
    # found by tests/fuzz_inputs.py: PyYAML's reader refuses them when the loader is made
    with pytest.raises(DescriptionError, match=r"not valid YAML: a control character \(#x0010\) at line 1, column 4"):
        load_yaml("tgg\x10\x14$V}\x08q", "x.yaml")


def test_template_for_a_robot_without_joints_is_one_error(tmp_path):
    # found by tests/fuzz_inputs.py: a description of the foot alone is valid, but has nothing to balance
    d = _single()
    d["links"] = d["links"][:1]
    p = tmp_path / "foot.yaml"
    p.write_text(RobotDescription.from_dict(d).to_yaml(), encoding="utf-8")
    line = _one_error_line(CliRunner().invoke(main, ["scenario", "init", str(p), "-o", str(tmp_path / "s.yaml")]))
    assert "robot: robot 'single_joint' has no joints" in line
