"""URDF export/import: exact round trip, import of foreign (comment-less) URDF,
the planar-subset errors, and MuJoCo's reading of the exported file."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from random_trees import random_state, random_tree
from zmpguard.codegen import DEFAULT_MOTOR_K, RobotDescription, build_model, load_description
from zmpguard.codegen.urdf import description_from_urdf, description_to_urdf
from zmpguard.runtime.errors import DescriptionError

ROBOTS = ["single_joint", "humanoid8"]


def _strip_comment(text: str) -> str:
    out = re.sub(r"<!--\s*zmpguard:.*?-->", "", text, flags=re.S)
    assert out != text
    return out


def _descs():
    out = [load_description(r) for r in ROBOTS]
    out += [RobotDescription.from_dict(random_tree(np.random.default_rng(50 + s), name=f"t{s}")) for s in range(5)]
    return out


@pytest.mark.parametrize("desc", _descs(), ids=lambda d: d.name)
def test_round_trip_is_exact(desc):
    text = desc.to_urdf()
    assert text == description_to_urdf(desc)
    back = RobotDescription.from_urdf(text)
    assert back.to_dict() == desc.to_dict()
    assert back == desc


@pytest.mark.parametrize("desc", _descs(), ids=lambda d: d.name)
def test_round_trip_same_model(desc):
    m0 = build_model(desc)
    m1 = build_model(RobotDescription.from_urdf(_strip_comment(desc.to_urdf()), support=desc.support))
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, qd, qdd, _ = random_state(rng, desc.n_dof, scale=0.5)
        np.testing.assert_allclose(np.asarray(m1.mass_matrix(q)), np.asarray(m0.mass_matrix(q)), rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(np.asarray(m1.bias(q, qd)), np.asarray(m0.bias(q, qd)), rtol=1e-13, atol=1e-13)
        assert float(m1.zmp(q, qd, qdd)) == pytest.approx(float(m0.zmp(q, qd, qdd)), rel=1e-12, abs=1e-14)


def test_export_structure_humanoid():
    import xml.etree.ElementTree as ET

    desc = load_description("humanoid8")
    root = ET.fromstring(desc.to_urdf())
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert list(joints) == desc.joint_names
    assert all(j.get("type") == "revolute" for j in joints.values())
    knee = joints["stance_knee"]
    assert knee.find("origin").get("xyz").split() == ["0.0", "0", "0.4674"]
    assert knee.find("axis").get("xyz") == "0 1 0"
    assert float(knee.find("limit").get("lower")) == -2.3
    trunk = root.find("link[@name='trunk']/inertial")
    assert float(trunk.find("mass").get("value")) == 43.928
    assert float(trunk.find("inertia").get("iyy")) == 3.327588
    assert float(trunk.find("inertia").get("ixx")) == 3.327588
    assert trunk.find("origin").get("xyz").split() == ["0.0", "0", "0.3612"]
    box = root.find("link[@name='stance_foot']/collision")
    size = [float(s) for s in box.find("geometry/box").get("size").split()]
    xyz = [float(s) for s in box.find("origin").get("xyz").split()]
    assert xyz[0] == pytest.approx(0.15) and size[0] == pytest.approx(0.3)
    assert xyz[2] - size[2] / 2 == pytest.approx(0.0)  # bottom face on the ground


def test_negative_axis_and_pitch_exported():
    d = random_tree(np.random.default_rng(0), n_joints=2)
    d["links"][1]["joint"]["axis"] = "-y"
    d["links"][1]["joint"]["pitch"] = 0.25
    text = RobotDescription.from_dict(d).to_urdf()
    assert '<axis xyz="0 -1 0"' in text
    assert 'rpy="0 0.25 0"' in text


def test_comment_survives_double_dash():
    d = load_description("single_joint").to_dict()
    d["description"] = "a -- b --- c <tag> & 'q' \"dq\" -->"
    d["name"] = "x--y"
    desc = RobotDescription.from_dict(d)
    text = desc.to_urdf()
    body = text.split("<!--", 1)[1].split("-->", 1)[0]
    assert "--" not in body
    assert RobotDescription.from_urdf(text) == desc


def test_import_without_comment_defaults():
    desc = load_description("humanoid8")
    back = description_from_urdf(_strip_comment(desc.to_urdf()))
    # support from the root's box collision
    assert back.support == pytest.approx(desc.support, abs=1e-15)
    assert back.motor_K == [DEFAULT_MOTOR_K] * 8
    # one point per link, named after it, at its frame origin
    for lk in back.links:
        assert dict(lk.points) == {lk.name: (0.0, 0.0)}
    assert back.name == "humanoid8" and back.description == ""
    assert back.joint_names == desc.joint_names
    assert [lk.mass for lk in back.links] == [lk.mass for lk in desc.links]
    assert [lk.inertia for lk in back.links] == [lk.inertia for lk in desc.links]


def test_import_support_and_K_arguments():
    text = _strip_comment(load_description("single_joint").to_urdf())
    d = description_from_urdf(text, support=(-0.05, 0.2), motor_K=42.0, name="renamed", gravity=9.8)
    assert d.support == (-0.05, 0.2) and d.motor_K == [42.0]
    assert d.name == "renamed" and d.gravity == 9.8
    d = description_from_urdf(text, motor_K={"ankle": 7.0})
    assert d.motor_K == [7.0]
    with pytest.raises(DescriptionError, match="motor_K.*nope"):
        description_from_urdf(text, motor_K={"nope": 7.0})
    # the comment wins over the arguments
    full = load_description("single_joint").to_urdf()
    d = description_from_urdf(full, support=(-1.0, 1.0), motor_K=1.0)
    assert d.support == (-0.1, 0.1) and d.motor_K == [100.0]


def test_support_from_shifted_pitched_box():
    text = _strip_comment(load_description("single_joint").to_urdf())
    text = text.replace('<box size="0.2 0.1 0.01" />', '<box size="0.4 0.1 0.0" />')
    text = text.replace('<origin xyz="0.0 0 0.005" rpy="0 0 0" />', '<origin xyz="0.5 0 0.1" rpy="0 1.0471975511965976 0" />')
    d = description_from_urdf(text)
    # half x-extent of a pitched box: cos(60 deg) * 0.4 / 2 = 0.1
    assert d.support == pytest.approx((0.4, 0.6), abs=1e-12)


SIMPLE = """<robot name="r">
  <link name="base"><inertial><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <collision><origin xyz="0.1 0 0"/><geometry><box size="0.4 0.1 0.02"/></geometry></collision></link>
  <link name="arm"><inertial><origin xyz="0 0 0.5" rpy="0 0.3 0"/><mass value="2"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="1"/></inertial></link>
  <joint name="J" type="JTYPE"><parent link="base"/><child link="arm"/>
    <origin xyz="0.1 OY 0.2" rpy="RPY"/><axis xyz="AXIS"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def _simple(jtype="revolute", oy="0", rpy="0 0 0", axis="0 1 0") -> str:
    return SIMPLE.replace("JTYPE", jtype).replace("OY", oy).replace("RPY", rpy).replace("AXIS", axis)


def test_import_foreign_urdf():
    d = description_from_urdf(_simple(axis="0 -2 0", rpy="0 0.5 0"))
    lk = d.links[1]
    assert lk.joint.axis == -1 and lk.joint.pitch == 0.5 and lk.joint.origin == (0.1, 0.2)
    assert (lk.joint.lower, lk.joint.upper) == (-1.0, 1.0)
    assert lk.mass == 2.0 and lk.com == (0.0, 0.5) and lk.inertia == 0.25
    assert d.support == pytest.approx((-0.1, 0.3))
    c = description_from_urdf(_simple(jtype="continuous"))
    assert (c.links[1].joint.lower, c.links[1].joint.upper) == (-math.pi, math.pi)
    # rpy (pi, 0, pi) is R_y(pi): a pure pitch written differently
    e = description_from_urdf(_simple(rpy=f"{math.pi} 0 {math.pi}"))
    assert abs(abs(e.links[1].joint.pitch) - math.pi) < 1e-12


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"jtype": "prismatic"}, r"joint 'J'.*prismatic"),
        ({"jtype": "fixed"}, r"joint 'J'.*merge fixed links into their parent"),
        ({"jtype": "floating"}, r"joint 'J'.*floating"),
        ({"jtype": "planar"}, r"joint 'J'.*planar"),
        ({"axis": "1 0 0"}, r"joint 'J'.*axis.*only rotations about y"),
        ({"axis": "0 1 0.1"}, r"joint 'J'.*axis.*only rotations about y"),
        ({"axis": "0 0 0"}, r"joint 'J'.*axis"),
        ({"oy": "0.05"}, r"joint 'J'.*origin.*y = 0.05"),
        ({"rpy": "0.1 0 0"}, r"joint 'J'.*rpy.*roll"),
        ({"rpy": "0 0 0.2"}, r"joint 'J'.*rpy"),
        ({"oy": "abc"}, r"joint 'J'.*origin.*xyz"),
        ({"rpy": "0 0"}, r"joint 'J'.*rpy"),
    ],
)
def test_import_errors_name_the_joint(kwargs, match):
    with pytest.raises(DescriptionError, match=match):
        description_from_urdf(_simple(**kwargs))


def test_import_error_no_support():
    text = re.sub(r"<collision>.*?</collision>", "", _simple(), flags=re.S)
    with pytest.raises(DescriptionError, match=r"support.*support=\(heel, toe\).*--support HEEL TOE"):
        description_from_urdf(text)
    assert description_from_urdf(text, support=(0.0, 0.1)).support == (0.0, 0.1)


@pytest.mark.parametrize(
    "text, match",
    [
        ("<robot name='r'><link name='a'></robot>", "malformed XML"),
        ("not xml at all", "malformed XML"),
        ("", "malformed XML"),
        ("<model/>", "expected <robot>"),
    ],
)
def test_import_error_malformed(text, match):
    with pytest.raises(DescriptionError, match=match):
        description_from_urdf(text)


def test_import_error_tree_problems():
    # Reversing the joint makes "arm" the root: one root, but the point-mass "base"
    # then hangs on the joint axis with no inertia, so M would be singular.
    reversed_joint = _simple().replace('<child link="arm"/>', '<child link="X"/>').replace(
        '<parent link="base"/>', '<parent link="arm"/>'
    ).replace('<child link="X"/>', '<child link="base"/>')
    with pytest.raises(DescriptionError, match="joint 'J' moves no inertia"):
        description_from_urdf(reversed_joint, support=(0, 1))
    heavy = reversed_joint.replace('iyy="0" iyz="0" izz="0"', 'iyy="0.01" iyz="0" izz="0.01"')
    assert description_from_urdf(heavy, support=(0, 1)).root.name == "arm"
    extra = _simple().replace("</robot>", '<link name="loose"><inertial><mass value="1"/></inertial></link></robot>')
    with pytest.raises(DescriptionError, match="exactly one root.*loose"):
        description_from_urdf(extra, support=(0, 1))
    unknown = _simple().replace('<child link="arm"/>', '<child link="ghost"/>')
    with pytest.raises(DescriptionError, match="joint 'J'.*unknown child link 'ghost'"):
        description_from_urdf(unknown)
    massless = _simple().replace('<mass value="2"/>', "")
    with pytest.raises(DescriptionError, match="mass"):
        description_from_urdf(massless)
    bad_inertial = _simple().replace('<origin xyz="0 0 0.5" rpy="0 0.3 0"/>', '<origin xyz="0 0.1 0.5"/>')
    with pytest.raises(DescriptionError, match="link 'arm' inertial.*y = 0.1"):
        description_from_urdf(bad_inertial)


def test_load_description_reads_urdf_file(tmp_path):
    desc = load_description("humanoid8")
    p = tmp_path / "h.urdf"
    p.write_text(desc.to_urdf(), encoding="utf-8")
    assert load_description(p) == desc
    p2 = tmp_path / "h2.urdf"
    p2.write_text(_strip_comment(desc.to_urdf()), encoding="utf-8")
    assert load_description(p2, motor_K=5.0).motor_K == [5.0] * 8


@pytest.mark.mujoco
@pytest.mark.parametrize("desc", _descs(), ids=lambda d: d.name)
def test_mujoco_total_mass(desc):
    mujoco = pytest.importorskip("mujoco")
    # Keep the fixed root body (fusestatic would merge it and its mass into the
    # world) and lift point masses' zero iyy, which MuJoCo rejects.
    ext = '<mujoco><compiler fusestatic="false" boundinertia="1e-9" discardvisual="false"/></mujoco>'
    text = desc.to_urdf().replace("<link ", ext + "\n  <link ", 1)
    mj = mujoco.MjModel.from_xml_string(text)
    assert mj.nq == desc.n_dof
    assert float(mj.body_mass.sum()) == pytest.approx(desc.total_mass, rel=1e-12)
    names = [mj.joint(i).name for i in range(mj.njnt)]
    assert sorted(names) == sorted(desc.joint_names)
