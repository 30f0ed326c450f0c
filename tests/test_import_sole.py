"""The importer's sole from meshes, its named points, ``--keep`` with ``--spatial`` and mimic masters.

Oracles: vertices written by the test at known positions (binary and ASCII STL, OBJ,
COLLADA with node transforms, units and Y up); trimesh and pycollada on real meshes of
example-robot-data; and the same robot with a box collision in place of the mesh (the
box path predates the meshes), which must give the same ground plane and support.
"""

from __future__ import annotations

import json
import logging
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from helpers import TALOS, robots_dir
from zmpguard.cli.main import main as cli
from zmpguard.codegen.meshes import SOLE_BAND, read_vertices, resolve_mesh
from zmpguard.codegen.urdf_import import import_urdf, point_links
from zmpguard.codegen.urdf_spatial import import_urdf_spatial
from zmpguard.runtime.errors import DescriptionError

#: the corners of a 0.24 x 0.1 x 0.05 m box centred at (0.03, 0, -0.04): a foot
LO, HI = np.array([-0.09, -0.05, -0.065]), np.array([0.15, 0.05, -0.015])
CORNERS = np.array([[x, y, z] for x in (LO[0], HI[0]) for y in (LO[1], HI[1]) for z in (LO[2], HI[2])])
# the 12 triangles of the box (indices into CORNERS)
FACES = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6),
         (0, 6, 4), (1, 5, 7), (1, 7, 3)]


def _stl_binary(path: Path, v: np.ndarray) -> None:
    out = bytearray(b"\0" * 80 + struct.pack("<I", len(FACES)))
    for f in FACES:
        out += struct.pack("<12fH", 0, 0, 0, *v[list(f)].ravel(), 0)
    path.write_bytes(bytes(out))


def _stl_ascii(path: Path, v: np.ndarray) -> None:
    lines = ["solid box"]
    for f in FACES:
        lines += ["facet normal 0 0 0", " outer loop"] + [f"  vertex {a:.17g} {b:.17g} {c:.17g}" for a, b, c in v[list(f)]]
        lines += [" endloop", "endfacet"]
    path.write_text("\n".join(lines + ["endsolid box"]) + "\n")


def _obj(path: Path, v: np.ndarray) -> None:
    path.write_text("# box\n" + "".join(f"v {a:.17g} {b:.17g} {c:.17g}\n" for a, b, c in v)
                    + "vn 0 0 1\nvt 0 0\n" + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in FACES))


def _dae(path: Path, v: np.ndarray, up: str = "Z_UP", meter: float = 1.0, matrix: np.ndarray | None = None) -> None:
    M = np.eye(4) if matrix is None else matrix
    floats = " ".join(repr(float(x)) for x in v.ravel())
    path.write_text(f"""<?xml version="1.0"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit meter="{meter!r}" name="u"/><up_axis>{up}</up_axis></asset>
  <library_geometries><geometry id="g"><mesh>
    <source id="g-pos"><float_array id="g-arr" count="{v.size}">{floats}</float_array>
      <technique_common><accessor source="#g-arr" count="{len(v)}" stride="3"/></technique_common></source>
    <vertices id="g-v"><input semantic="POSITION" source="#g-pos"/></vertices>
    <triangles count="{len(FACES)}"><input semantic="VERTEX" source="#g-v" offset="0"/>
      <p>{" ".join(str(i) for f in FACES for i in f)}</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n1"><translate>0 0 0</translate>
    <node id="n2"><matrix>{" ".join(repr(float(x)) for x in M.ravel())}</matrix>
      <instance_geometry url="#g"/></node></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
""")


@pytest.mark.parametrize("writer", [_stl_binary, _stl_ascii, _obj], ids=["stl-binary", "stl-ascii", "obj"])
def test_vertices_read_back(tmp_path, writer):
    suffix = ".obj" if writer is _obj else ".stl"
    path = tmp_path / f"box{suffix}"
    writer(path, CORNERS)
    v = read_vertices(path)
    # every vertex written comes back (STL repeats them per facet), in float32 for binary STL
    assert {tuple(np.round(r, 6)) for r in v} == {tuple(np.round(r, 6)) for r in CORNERS}


def test_collada_transforms_units_and_up_axis(tmp_path):
    # a node matrix (a turn of 90 deg about z and a shift), millimetres, Y up
    c, s = 0.0, 1.0
    M = np.array([[c, -s, 0, 10.0], [s, c, 0, -20.0], [0, 0, 1, 5.0], [0, 0, 0, 1]])
    _dae(tmp_path / "a.dae", CORNERS * 1000.0, up="Y_UP", meter=0.001, matrix=M)
    v = read_vertices(tmp_path / "a.dae")
    placed = (CORNERS * 1000.0) @ M[:3, :3].T + M[:3, 3]
    y_up = placed * 0.001
    expect = np.column_stack([y_up[:, 0], -y_up[:, 2], y_up[:, 1]])  # Y up -> Z up, a proper rotation
    np.testing.assert_allclose(np.sort(v, axis=0), np.sort(expect, axis=0), atol=1e-12)
    _dae(tmp_path / "b.dae", CORNERS)
    np.testing.assert_allclose(np.sort(read_vertices(tmp_path / "b.dae"), axis=0), np.sort(CORNERS, axis=0))


@pytest.mark.heavy
def test_real_meshes_match_trimesh_and_pycollada():
    trimesh = pytest.importorskip("trimesh")
    collada = pytest.importorskip("collada")
    root = robots_dir()
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in (".stl", ".obj", ".dae"))
    # a spread of formats and robots, a few milliseconds each
    sample = [p for k, p in enumerate(files) if k % max(1, len(files) // 40) == 0]
    assert {p.suffix.lower() for p in sample} >= {".stl", ".obj", ".dae"}
    for p in sample:
        v = read_vertices(p)
        if p.suffix.lower() == ".dae":
            c = collada.Collada(str(p), ignore=[collada.common.DaeUnsupportedError, collada.common.DaeBrokenRefError])
            ref = np.vstack([prim.vertex.reshape(-1, 3) for g in c.scene.objects("geometry")
                             for prim in g.primitives() if prim.vertex is not None]) * (c.assetInfo.unitmeter or 1.0)
            if c.assetInfo.upaxis == "Y_UP":
                ref = np.column_stack([ref[:, 0], -ref[:, 2], ref[:, 1]])
        else:
            ref = np.asarray(trimesh.load(p, force="mesh", process=False).vertices)
        scale = max(1.0, float(np.abs(ref).max()))
        np.testing.assert_allclose(v.min(axis=0), ref.min(axis=0), atol=1e-6 * scale, err_msg=str(p))
        np.testing.assert_allclose(v.max(axis=0), ref.max(axis=0), atol=1e-6 * scale, err_msg=str(p))


def _robot(geometry: str, kind: str = "collision") -> str:
    """A two-link robot whose foot has ``geometry`` (turned 0.1 rad about z, shifted)."""
    return f"""<robot name="r">
  <link name="foot"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial>
    <{kind}><origin xyz="0.01 0 -0.002" rpy="0 0 0"/><geometry>{geometry}</geometry></{kind}></link>
  <joint name="ankle" type="revolute"><parent link="foot"/><child link="leg"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="50" velocity="5"/></joint>
  <link name="leg"><inertial><origin xyz="0 0 0.5"/><mass value="3"/><inertia ixx="0.1" iyy="0.1" izz="0.01"/></inertial></link>
  <link name="imu_frame"/>
  <joint name="imu" type="fixed"><parent link="leg"/><child link="imu_frame"/><origin xyz="0 0 0.3"/></joint>
  <link name="head"/>
  <joint name="neck" type="fixed"><parent link="leg"/><child link="head"/><origin xyz="0 0 1"/></joint>
</robot>"""


def _box_robot() -> str:
    """:func:`_robot` with the box of :data:`CORNERS` as its foot's collision."""
    centre, size = (LO + HI) / 2, HI - LO
    o = (0.01 + centre[0], centre[1], -0.002 + centre[2])
    return _robot(f'<box size="{size[0]:.17g} {size[1]:.17g} {size[2]:.17g}"/>').replace(
        'xyz="0.01 0 -0.002"', f'xyz="{o[0]:.17g} {o[1]:.17g} {o[2]:.17g}"')


@pytest.mark.parametrize("kind", ["collision", "visual"])
@pytest.mark.parametrize("writer", [_stl_binary, _obj], ids=["stl", "obj"])
def test_sole_from_a_mesh_equals_the_same_box(tmp_path, writer, kind):
    box_text = _box_robot()
    box = import_urdf(box_text, "foot")
    mesh_file = tmp_path / ("meshes/foot" + (".obj" if writer is _obj else ".stl"))
    mesh_file.parent.mkdir()
    writer(mesh_file, CORNERS)
    urdf = tmp_path / "urdf" / "r.urdf"
    urdf.parent.mkdir()
    urdf.write_text(_robot(f'<mesh filename="package://{tmp_path.name}/meshes/{mesh_file.name}" scale="1 1 1"/>',
                           kind))
    res = import_urdf(urdf, "foot")
    assert res.provenance["ground_z"] == pytest.approx(box.provenance["ground_z"], abs=1e-7)
    assert res.description.support == pytest.approx(box.description.support, abs=1e-7)
    assert res.provenance["sole_from"] == f"{kind} mesh {mesh_file.name}" and not res.warnings
    assert box.provenance["sole_from"] == "box collision"
    sp = import_urdf_spatial(urdf, "foot")
    sp_box = import_urdf_spatial(box_text, "foot")
    np.testing.assert_allclose(np.asarray(sp.description.support), np.asarray(sp_box.description.support), atol=1e-7)


def test_mesh_scale_and_package_dir(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    _stl_binary(tmp_path / "elsewhere" / "foot.stl", CORNERS * 1000.0)  # millimetres, scaled by the URDF
    text = _robot('<mesh filename="package://feet/foot.stl" scale="0.001 0.001 0.001"/>')
    urdf = tmp_path / "r.urdf"
    urdf.write_text(text)
    res = import_urdf(urdf, "foot", package_dirs={"feet": str(tmp_path / "elsewhere")})
    assert res.provenance["ground_z"] == pytest.approx(LO[2] - 0.002, abs=1e-6)
    assert res.description.support == pytest.approx((LO[0] + 0.01, HI[0] + 0.01), abs=1e-6)
    assert resolve_mesh("package://feet/foot.stl", urdf, None) is None


def test_ground_defaulted_is_warned(tmp_path, caplog):
    text = _robot('<mesh filename="package://nowhere/foot.stl"/>')
    with caplog.at_level(logging.WARNING):
        res = import_urdf(text, "foot", support=(-0.1, 0.1))
    assert res.provenance["ground_z"] == 0.0 and res.provenance["sole_from"] == "none"
    assert any("not found" in w for w in res.warnings)
    assert any("ground is defaulted" in w and "--ground-z" in w for w in res.warnings)
    assert any("ground is defaulted" in r.getMessage() for r in caplog.records)
    # a ground given is no default: no warning about it
    assert not any("defaulted" in w for w in import_urdf(text, "foot", support=(-0.1, 0.1), ground_z=-0.05).warnings)
    # without a support either: refused, naming the option
    with pytest.raises(DescriptionError, match="no box collision or mesh.*--support HEEL TOE"):
        import_urdf(text, "foot")
    # the CLI prints the warning on stderr and keeps stdout for the summary
    urdf = tmp_path / "r.urdf"
    urdf.write_text(text)
    r = CliRunner().invoke(cli, ["import", str(urdf), "--stance-link", "foot", "--support", "-0.1", "0.1",
                                 "-o", str(tmp_path / "r.yaml")])
    assert r.exit_code == 0, r.output
    assert "warning: the ground is defaulted" in r.stderr and "warning" not in r.stdout
    r = CliRunner().invoke(cli, ["import", str(urdf), "--stance-link", "foot", "--support", "-0.1", "0.1",
                                 "-o", str(tmp_path / "r2.yaml"), "--json"])
    assert any("defaulted" in w for w in json.loads(r.stdout)["warnings"])


def test_named_points_only_where_they_matter(tmp_path):
    text = _robot('<box size="0.2 0.1 0.05"/>')
    names = import_urdf(text, "foot").description.point_names()
    # the massless IMU frame is left out; the massless head has a role and stays
    assert "imu_frame" not in names and {"heel", "toe", "foot", "leg", "head"} <= set(names)
    assert "imu_frame" in import_urdf(text, "foot", all_points=True).description.point_names()
    sp = import_urdf_spatial(text, "foot").description.point_names()
    assert "imu_frame" not in sp and "head" in sp


def test_point_links_roles():
    class L:
        def __init__(self, m):
            self.mass = m

    links = {"l_foot": L(0), "LEFT_FOOT_IMU_LINK": L(0), "r_hand": L(0), "torso": L(0), "camera_link": L(0),
             "thigh": L(2.0), "gaze": L(0), "r_wrist_ft_sensor": L(0)}
    assert point_links(links) == ["l_foot", "r_hand", "torso", "thigh"]
    assert point_links(links, all_points=True) == list(links)


def test_spatial_keep_and_mimic_masters():
    path = robots_dir() / TALOS
    legs = [f"leg_{s}_{k}_joint" for s in ("left", "right") for k in range(1, 7)]
    res = import_urdf_spatial(path, "left_sole_link", keep=legs, support=[(-0.1, -0.05), (0.1, -0.05), (0.1, 0.05)])
    assert sorted(res.kept) == sorted(legs)
    assert all(res.locked[j] == 0.0 for j in ("torso_1_joint", "arm_left_1_joint", "head_1_joint"))
    with pytest.raises(DescriptionError, match="head_1_joint both kept and locked"):
        import_urdf_spatial(path, "left_sole_link", keep=["head_1_joint"], lock={"head_1_joint": 0.1})
    with pytest.raises(DescriptionError, match="no joint named 'nope'"):
        import_urdf_spatial(path, "left_sole_link", keep=["nope"])


def test_spatial_mimic_master_locked_with_a_note():
    text = """<robot name="m">
      <link name="foot"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial>
        <collision><geometry><box size="0.2 0.1 0.02"/></geometry></collision></link>
      <joint name="ankle" type="revolute"><parent link="foot"/><child link="leg"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1"/></joint>
      <link name="leg"><inertial><origin xyz="0 0 0.5"/><mass value="3"/><inertia ixx="0.1" iyy="0.1" izz="0.01"/></inertial></link>
      <joint name="grip" type="revolute"><parent link="leg"/><child link="f1"/><origin xyz="0.1 0 1"/><axis xyz="1 0 0"/>
        <limit lower="-1" upper="1"/></joint>
      <link name="f1"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001"/></inertial></link>
      <joint name="grip2" type="revolute"><parent link="f1"/><child link="f2"/><origin xyz="0 0 0.1"/><axis xyz="1 0 0"/>
        <limit lower="-1" upper="1"/><mimic joint="grip" multiplier="-1" offset="0.05"/></joint>
      <link name="f2"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001"/></inertial></link>
    </robot>"""
    res = import_urdf_spatial(text, "foot", lock={"grip": 0.2})
    assert res.kept == ["ankle"] and res.locked["grip2"] == pytest.approx(-0.15)
    res = import_urdf_spatial(text, "foot")
    assert res.kept == ["ankle"] and any("'grip' has mimic joints: locked" in n for n in res.notes)
    with pytest.raises(DescriptionError, match="'grip' has mimic joints.*leave it out of --keep"):
        import_urdf_spatial(text, "foot", keep=["ankle", "grip"])


def test_alexander_sole_from_its_foot_mesh():
    """IHMC's Alexander has no collision at all: the sole is its visual foot mesh (72 mm below the frame)."""
    trimesh = pytest.importorskip("trimesh")
    path = robots_dir() / "alexander_description/urdf/alexander_v1.lowerBodyOnly.urdf"
    res = import_urdf(path, "LEFT_FOOT")
    ref = np.asarray(trimesh.load(path.parents[1] / "meshes/Foot.obj", force="mesh", process=False).vertices)
    assert res.provenance["ground_z"] == pytest.approx(ref[:, 2].min(), abs=1e-9)
    sole = ref[ref[:, 2] <= ref[:, 2].min() + SOLE_BAND]
    assert res.description.support == pytest.approx((sole[:, 0].min(), sole[:, 0].max()), abs=1e-9)
    assert res.provenance["ground_z"] == pytest.approx(-0.072, abs=5e-4) and not res.warnings
    assert not any("IMU" in p for p in res.description.point_names())


def test_talos_sole_from_the_ankle_mesh_through_the_fixed_sole_frame():
    """Talos's left_sole_link is a massless frame 0.107 m below leg_left_6_link, which
    carries the foot's collision mesh: the import takes the sole from that mesh, moved
    into the sole frame (checked against trimesh's reading), within a millimetre of the
    support measured by hand for the bundled model."""
    trimesh = pytest.importorskip("trimesh")
    path = robots_dir() / TALOS
    res = import_urdf(path, "left_sole_link", keep=["leg_left_4_joint"])
    stl = robots_dir() / "talos_data/meshes/v2/ankle_X_collision.stl"
    ref = np.asarray(trimesh.load(stl, force="mesh", process=False).vertices) + [0.0, 0.0, 0.107]
    assert res.provenance["ground_z"] == pytest.approx(ref[:, 2].min(), abs=1e-9)
    assert res.provenance["sole_from"] == "collision mesh ankle_X_collision.stl" and not res.warnings
    sole = ref[ref[:, 2] <= ref[:, 2].min() + SOLE_BAND]
    assert res.description.support == pytest.approx((sole[:, 0].min(), sole[:, 0].max()), abs=1e-9)
    assert res.description.support == pytest.approx((-0.107, 0.096), abs=1e-3)


def _leg(axis_up: str) -> str:
    """A foot with a box sole and a 1 m leg standing along ``axis_up`` of the foot's frame."""
    up = {"z": "0 0 0.5", "y": "0 0.5 0"}[axis_up]
    return f"""<robot name="leg">
  <link name="foot"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.02"/><geometry><box size="0.2 0.1 0.04"/></geometry></collision></link>
  <link name="shank"><inertial><origin xyz="{up}"/><mass value="10"/>
    <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="ankle" type="revolute"><parent link="foot"/><child link="shank"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="100" velocity="5"/></joint>
</robot>"""


def test_a_robot_that_does_not_stand_up_along_z_is_warned():
    """URDF frames are z up: a model whose CoM lies along the sole frame's y (an ISB human
    model is y up) is reduced about the wrong plane, so the import says so; upright, nothing."""
    assert not import_urdf(_leg("z"), "foot").warnings
    res = import_urdf(_leg("y"), "foot")
    assert any("does not stand up along the frame's z" in w and "(0.000, 0.455, 0.040)" in w for w in res.warnings)


def test_a_pitch_joint_just_above_the_axis_tolerance_is_locked_with_a_note():
    """iCub's full URDF has its stance hip 1.1e-5 rad off y: above the default tolerance (1e-5) it
    is locked, which the import now says, with the tolerance that keeps it."""
    text = _leg("z").replace('<axis xyz="0 1 0"/>', '<axis xyz="0 1 2e-5"/>')
    with pytest.raises(DescriptionError, match="no joint is kept.*'ankle' is 2e-05 rad off y, above the axis "
                                               r"tolerance 1e-05 rad: locked at 0.0 \(--axis-tolerance 0.0001"):
        import_urdf(text, "foot")
    assert import_urdf(text, "foot", axis_tolerance=1e-4).kept == ["ankle"]
