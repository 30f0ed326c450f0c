"""Robot descriptions: YAML loading of the bundled robots, every validation error
(naming its field), dict round trip, and property tests that mangled dicts and
mangled URDF text give either a description or a ZmpguardError, never another
exception."""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from helpers import paths as _paths
from random_trees import random_tree
from zmpguard.codegen import DEFAULT_MOTOR_K, RobotDescription, bundled_robots, load_description
from zmpguard.runtime.errors import DescriptionError, ZmpguardError


def _base() -> dict:
    return load_description("single_joint").to_dict()


def _two_links() -> dict:
    """A three-link chain foot -> a -> b, handy for tree errors."""
    d = _base()
    d["links"].append(
        {
            "name": "b",
            "parent": "pendulum",
            "joint": {"name": "j2", "origin": [0.0, 0.4], "axis": "y"},
            "mass": 1.0,
            "com": [0.0, 0.2],
            "inertia": 0.01,
        }
    )
    return d


# ------------------------------------------------------------------ bundled
def test_bundled_list():
    assert {"humanoid8", "single_joint"} <= set(bundled_robots())


def test_humanoid8():
    d = load_description("humanoid8")
    assert d.n_dof == 8
    assert d.total_mass == pytest.approx(76.0, abs=1e-9)
    assert d.joint_names == [
        "stance_ankle", "stance_knee", "stance_hip", "swing_hip",
        "swing_knee", "swing_ankle", "shoulder", "elbow",
    ]
    assert d.support == (0.0, 0.3)
    assert d.root.name == "stance_foot"
    assert d.motor_K == [100.0] * 8
    assert d.limits[1] == (-2.3, 0.05)
    assert d.parent_joint_index() == [-1, 0, 1, 2, 3, 4, 2, 6]
    assert d.point_owner("head")[0].name == "trunk"
    assert d.gravity == 9.81


def test_single_joint():
    d = load_description("single_joint")
    assert d.n_dof == 1 and d.joint_names == ["ankle"]
    assert d.total_mass == pytest.approx(0.9)
    assert d.support == (-0.1, 0.1)
    assert d.links[1].com == (0.0, 0.4) and d.links[1].inertia == 0.0
    assert d.links[1].joint.axis == 1 and d.links[1].joint.K == 100.0


@pytest.mark.parametrize("name", ["single_joint", "humanoid8"])
def test_round_trips(name):
    d = load_description(name)
    assert RobotDescription.from_dict(d.to_dict()) == d
    assert RobotDescription.from_yaml(d.to_yaml()) == d
    assert RobotDescription.from_dict(d.to_dict()).to_dict() == d.to_dict()
    assert load_description(d.to_dict()) == d


def test_random_tree_round_trip():
    for s in range(10):
        d = RobotDescription.from_dict(random_tree(np.random.default_rng(s)))
        assert RobotDescription.from_dict(d.to_dict()) == d
        assert RobotDescription.from_yaml(d.to_yaml()) == d


def test_defaults_and_axis_forms():
    d = _base()
    j = d["links"][1]["joint"]
    for k in ("pitch", "limits", "K"):
        j.pop(k, None)
    j["axis"] = [0, -1, 0]
    desc = RobotDescription.from_dict(d)
    jj = desc.links[1].joint
    assert jj.axis == -1 and jj.pitch == 0.0 and jj.K == DEFAULT_MOTOR_K
    assert (jj.lower, jj.upper) == (-math.pi, math.pi)


def test_topological_order():
    d = _two_links()
    d["links"] = [d["links"][2], d["links"][0], d["links"][1]]  # child first in the file
    desc = RobotDescription.from_dict(d)
    assert [lk.name for lk in desc.links] == ["foot", "pendulum", "b"]
    assert desc.joint_names == ["ankle", "j2"]


# --------------------------------------------------------------- validation
def _err(d, field: str, *words: str) -> DescriptionError:
    with pytest.raises(DescriptionError) as info:
        RobotDescription.from_dict(d)
    msg = str(info.value)
    assert field in msg, msg
    for w in words:
        assert w in msg, msg
    return info.value


def test_unknown_keys():
    d = _base()
    d["colour"] = "red"
    _err(d, "'colour'", "unknown key")
    d = _base()
    d["links"][1]["colr"] = 1
    assert _err(d, "links[1]", "'colr'").field == "links[1]"
    d = _base()
    d["links"][1]["joint"]["damping"] = 1
    _err(d, "links[1].joint", "'damping'")


@pytest.mark.parametrize(
    "path, field",
    [
        (("name",), "name"),
        (("support",), "support"),
        (("links",), "links"),
        (("links", 0, "mass"), "links[0].mass"),
        (("links", 1, "com"), "links[1].com"),
        (("links", 1, "inertia"), "links[1].inertia"),
        (("links", 1, "name"), "links[1].name"),
        (("links", 1, "joint"), "links[1].joint"),
        (("links", 1, "joint", "name"), "links[1].joint.name"),
        (("links", 1, "joint", "origin"), "links[1].joint.origin"),
    ],
)
def test_missing_fields(path, field):
    d = _base()
    node = d
    for p in path[:-1]:
        node = node[p]
    del node[path[-1]]
    e = _err(d, field, "missing")
    assert e.field == field


@pytest.mark.parametrize("mass", [0, 0.0, -1.0])
def test_non_positive_mass(mass):
    d = _base()
    d["links"][1]["mass"] = mass
    _err(d, "links[1].mass", "'pendulum'", "> 0")


def test_negative_inertia():
    d = _base()
    d["links"][0]["inertia"] = -1e-6
    _err(d, "links[0].inertia", ">= 0")


def test_cycle():
    d = _two_links()
    d["links"][1]["parent"] = "b"  # pendulum <- b <- pendulum, foot is still a root
    _err(d, "parent", "cycle")


def test_self_parent():
    d = _base()
    d["links"][1]["parent"] = "pendulum"
    _err(d, "links[1].parent", "own parent")


def test_unknown_parent():
    d = _base()
    d["links"][1]["parent"] = "ghost"
    _err(d, "links[1].parent", "'ghost'")


def test_roots():
    d = _base()
    del d["links"][1]["parent"], d["links"][1]["joint"]
    _err(d, "links", "exactly one root", "foot", "pendulum")
    d = _base()
    d["links"][1].pop("parent")
    _err(d, "links[1].parent", "no parent")


def test_duplicate_names():
    d = _two_links()
    d["links"][2]["name"] = "pendulum"
    _err(d, "links[2].name", "duplicate link name")
    d = _two_links()
    d["links"][2]["joint"]["name"] = "ankle"
    _err(d, "links[2].joint.name", "duplicate joint name")
    d = _two_links()
    d["links"][2]["points"] = {"tip": [0, 0]}
    _err(d, "links[2].points.tip", "duplicate point name")


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 0, 1], [0, 1, 1], "x", "z", 1, None])
def test_axis_not_about_y(axis):
    d = _base()
    d["links"][1]["joint"]["axis"] = axis
    _err(d, "links[1].joint.axis", "planar")


def test_support_order():
    for sup in ([0.1, 0.1], [0.2, -0.1]):
        d = _base()
        d["support"] = sup
        _err(d, "support", "heel")


def test_limits_order():
    for lim in ([1.0, 1.0], [1.0, -1.0]):
        d = _base()
        d["links"][1]["joint"]["limits"] = lim
        _err(d, "links[1].joint.limits", "lower")


@pytest.mark.parametrize(
    "path, value, field",
    [
        (("links", 1, "mass"), "heavy", "links[1].mass"),
        (("links", 1, "mass"), True, "links[1].mass"),
        (("links", 1, "mass"), float("nan"), "links[1].mass"),
        (("links", 1, "mass"), float("inf"), "links[1].mass"),
        (("links", 1, "com"), [0.0, "x"], "links[1].com[1]"),
        (("links", 1, "com"), [0.0], "links[1].com"),
        (("links", 1, "joint", "K"), "fast", "links[1].joint.K"),
        (("links", 1, "joint", "K"), 0.0, "links[1].joint.K"),
        (("links", 1, "joint", "pitch"), None, "links[1].joint.pitch"),
        (("gravity",), "g", "gravity"),
        (("gravity",), -9.81, "gravity"),
        (("support",), [0.0, None], "support[1]"),
        (("name",), "has space", "name"),
        (("name",), 3, "name"),
        (("description",), ["x"], "description"),
        (("links",), [], "links"),
        (("links",), {"a": 1}, "links"),
        (("links", 0, "points"), {"p": "x"}, "links[0].points.p"),
        (("links", 0, "points"), [1, 2], "links[0].points"),
    ],
)
def test_bad_values(path, value, field):
    d = _base()
    node = d
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    e = _err(d, field)
    assert e.field == field


def test_not_a_mapping():
    for data in (None, [1, 2], "robot", 3):
        with pytest.raises(DescriptionError, match="mapping"):
            RobotDescription.from_dict(data)
    with pytest.raises(DescriptionError, match="keys must be strings"):
        RobotDescription.from_dict({1: 2})


@pytest.mark.parametrize("text", ["name: [unclosed", "a: b: c", "\t- x\n y: : ["])
def test_bad_yaml(text):
    with pytest.raises(DescriptionError, match="not valid YAML"):
        RobotDescription.from_yaml(text, source="bad.yaml")


def test_yaml_not_a_mapping():
    with pytest.raises(DescriptionError, match="mapping"):
        RobotDescription.from_yaml("- 1\n- 2\n")


def test_load_description_errors(tmp_path):
    with pytest.raises(DescriptionError, match="bundled"):
        load_description("no_such_robot")
    with pytest.raises(DescriptionError, match="no such description file"):
        load_description(tmp_path / "missing.yaml")
    p = tmp_path / "r.yaml"
    p.write_text(load_description("single_joint").to_yaml(), encoding="utf-8")
    assert load_description(p).name == "single_joint"


def test_huge_integer_is_a_description_error():
    # An integer literal beyond the float range (YAML reads it as int) must be a
    # DescriptionError, not the OverflowError of float().
    text = load_description("single_joint").to_yaml().replace("mass: 0.6", "mass: 1" + "0" * 400)
    assert "mass: 1000" in text
    with pytest.raises(DescriptionError, match="mass"):
        RobotDescription.from_yaml(text)


# ------------------------------------------------------------ property tests
_BASES = [load_description(n).to_dict() for n in ("single_joint", "humanoid8")] + [
    random_tree(np.random.default_rng(s)) for s in range(4)
]

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10**6), max_value=0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=0.0),
    st.just(float("nan")),
    st.text(max_size=8),
    st.sampled_from(["y", "-y", "x", "foot", "pendulum", "trunk", "link1", ""]),
)
_junk = st.recursive(
    _scalars,
    lambda c: st.one_of(
        st.lists(c, max_size=4),
        st.tuples(c, c),
        st.dictionaries(st.text(max_size=6), c, max_size=3),
        st.dictionaries(st.integers(), c, max_size=2),
    ),
    max_leaves=8,
)


def _containers(node):
    out = [node] if isinstance(node, (dict, list)) else []
    if isinstance(node, dict):
        for v in node.values():
            out.extend(_containers(v))
    elif isinstance(node, list):
        for v in node:
            out.extend(_containers(v))
    return out


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
@pytest.mark.heavy
def test_mutated_dicts_never_crash(data):
    d = copy.deepcopy(data.draw(st.sampled_from(_BASES)))
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["delete", "replace", "add", "parent", "rename"]))
        paths = _paths(d)
        if op == "delete" and paths:
            cont, key = data.draw(st.sampled_from(paths))
            del cont[key]
        elif op == "replace" and paths:
            cont, key = data.draw(st.sampled_from(paths))
            cont[key] = data.draw(_junk)
        elif op == "add":
            cont = data.draw(st.sampled_from(_containers(d)))
            if isinstance(cont, dict):
                cont[data.draw(st.text(max_size=6))] = data.draw(_junk)
            else:
                cont.append(data.draw(_junk))
        elif op in ("parent", "rename"):
            links = d.get("links")
            if isinstance(links, list) and links and all(isinstance(lk, dict) for lk in links):
                names = [lk.get("name") for lk in links] + ["ghost"]
                lk = data.draw(st.sampled_from(links))
                key = "parent" if op == "parent" else "name"
                lk[key] = data.draw(st.sampled_from(names))
    try:
        desc = RobotDescription.from_dict(d)
    except ZmpguardError as exc:
        event(f"error {type(exc).__name__}")
        return
    event("valid")
    # What validates is a well-formed tree that round-trips.
    assert len(desc.links) >= 1 and desc.support[0] < desc.support[1]
    assert RobotDescription.from_dict(desc.to_dict()) == desc


_URDFS = [
    load_description(n).to_urdf() for n in ("single_joint", "humanoid8")
] + [RobotDescription.from_dict(random_tree(np.random.default_rng(s))).to_urdf() for s in range(2)]
_URDF_JUNK = st.one_of(
    st.text(max_size=12),
    st.sampled_from(["nan", "inf", "-1", "0", "1e400", "0 1", "0 0 0 0", "1 0 0", "0 -1 0", "fixed",
                     "prismatic", "continuous", "", "foot", "<", "&amp;", '"', "-->"]),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
@pytest.mark.heavy
def test_mangled_urdf_never_crashes(data):
    text = data.draw(st.sampled_from(_URDFS))
    strip = data.draw(st.booleans())
    if strip:
        text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    for _ in range(data.draw(st.integers(1, 3))):
        op = data.draw(st.sampled_from(["attr", "cut", "insert", "dropline", "dupline"]))
        if op == "attr":
            attrs = list(re.finditer(r'="([^"]*)"', text))
            m = data.draw(st.sampled_from(attrs)) if attrs else None
            if m is not None:
                text = text[: m.start(1)] + data.draw(_URDF_JUNK) + text[m.end(1):]
        elif op == "cut" and text:
            i = data.draw(st.integers(0, len(text) - 1))
            j = data.draw(st.integers(i, min(len(text), i + 40)))
            text = text[:i] + text[j:]
        elif op == "insert":
            i = data.draw(st.integers(0, len(text)))
            text = text[:i] + data.draw(_URDF_JUNK) + text[i:]
        else:
            lines = text.splitlines()
            if lines:
                k = data.draw(st.integers(0, len(lines) - 1))
                lines = lines[:k] + ([lines[k]] * 2 if op == "dupline" else []) + lines[k + 1:]
                text = "\n".join(lines)
    support = data.draw(st.one_of(st.none(), st.just((0.0, 0.3)), st.tuples(_scalars, _scalars)))
    motor_K = data.draw(st.one_of(st.none(), st.floats(allow_nan=True), st.dictionaries(st.text(max_size=4), _scalars, max_size=2)))
    try:
        desc = RobotDescription.from_urdf(text, support=support, motor_K=motor_K)
    except ZmpguardError as exc:
        event(f"error {type(exc).__name__}")
        return
    event("valid")
    assert RobotDescription.from_dict(desc.to_dict()) == desc


# --------------------------------------------------------------------- CLI
def test_cli_robots_table_and_json():
    import json

    from click.testing import CliRunner

    from zmpguard.cli.main import main

    res = CliRunner().invoke(main, ["robots"])
    assert res.exit_code == 0, res.output
    line = next(ln for ln in res.output.splitlines() if ln.startswith("humanoid8"))
    assert line.split()[1:3] == ["8", "76.000"] and "[0, 0.3]" in line
    res = CliRunner().invoke(main, ["robots", "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["name"]: r for r in json.loads(res.output)}
    assert rows["humanoid8"]["dof"] == 8 and rows["humanoid8"]["mass_kg"] == 76.0
    assert rows["single_joint"]["support_m"] == [-0.1, 0.1] and rows["single_joint"]["mass_kg"] == 0.9


def test_joint_moving_no_inertia_is_refused():
    # A point mass on the joint axis with no rotational inertia makes M(q) singular.
    d = load_description("single_joint").to_dict()
    d["links"][1]["com"] = [0.0, 0.0]
    with pytest.raises(DescriptionError, match=r"links\[1\]\.com.*moves no inertia"):
        RobotDescription.from_dict(d)
    d["links"][1]["inertia"] = 0.01  # a rotational inertia makes it regular again
    assert RobotDescription.from_dict(d).n_dof == 1
