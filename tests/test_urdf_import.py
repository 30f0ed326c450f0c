"""Import of real humanoid URDFs (example-robot-data) checked against Pinocchio on the full 3-D file.

Reference: Pinocchio loads the *original* URDF with a free-flyer root (the pelvis).
For a planar state (q, qd, qdd) of the kept joints, the other joints sit at their
lock values and the base pose, velocity and acceleration are solved so that the
stance sole is held fixed at the planar world pose (identity, shifted by ground_z)
with zero velocity and zero spatial acceleration. With J_s the sole's LOCAL
Jacobian (base columns J_b, invertible) and N = [-J_b^-1 J_k; E_k] the map from
kept rates to the full velocity,

* mass matrix of the kept joints = N^T M N (same kinetic energy);
* rnea gives tau = M a + n; the ground wrench f on the sole solves J_b^T f =
  tau_base, and the kept joints' torques are tau_k - J_k^T f;
* ZMP x = -n_y / f_z with n_y about the world origin on the ground.

Measured max errors are collected in ``ERRORS`` (printed with ``pytest -s``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytestmark = pytest.mark.pinocchio

from helpers import G1, ROMEO, TALOS, MaxErrors, SoleHeldReference, random_states  # noqa: E402
from helpers import robots_dir as _robots_dir  # noqa: E402
from zmpguard.codegen import build_model  # noqa: E402
from zmpguard.codegen.urdf_import import import_urdf  # noqa: E402
from zmpguard.runtime.errors import DescriptionError  # noqa: E402


ERRORS = MaxErrors()


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print(ERRORS.report("imported planar model vs Pinocchio on the 3-D URDF (max abs error):", 22))


def _with_inertias(text: str, fixes: dict[str, list[float]]) -> str:
    """The URDF text with some links' <inertia> replaced (the importer's fixes)."""
    root = ET.fromstring(text)
    for lx in root.findall("link"):
        if lx.get("name") in fixes:
            ie = lx.find("inertial/inertia")
            for k, v in zip(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), fixes[lx.get("name")]):
                ie.set(k, repr(v))
    return ET.tostring(root, encoding="unicode")


_LAST_REFS: list[dict] = []


def _compare(case, res, text, n_states=8, tol=1e-9, seed=0):
    desc = res.description
    model = build_model(desc)
    ref = SoleHeldReference(text, res.provenance["stance_link"], res.provenance["ground_z"], desc.joint_names,
                            res.locked)
    n_x = 0.0
    refs = _LAST_REFS
    refs.clear()
    for q, qd, qdd in random_states(desc.n_dof, n_states, seed):
        full = ref.evaluate(q, qd, qdd)
        wr = full["wrench"]
        # the planar model's (n_y, f_x, f_z); n_x and n_z are beyond it
        r = {"M": full["M"], "tau": full["tau"], "wrench": np.array([wr[4], wr[0], wr[2]]), "n_x": wr[3],
             "n_z": wr[5], "zmp": -wr[4] / wr[2]}
        ours = {
            "M": np.asarray(model.mass_matrix(q)),
            "tau": np.asarray(model.inverse_dynamics(q, qd, qdd)).ravel(),
            "wrench": np.asarray(model.ground_wrench(q, qd, qdd)).ravel(),
            "zmp": float(model.zmp(q, qd, qdd)),
        }
        ERRORS.check(case, ours, r, tol)
        n_x = max(n_x, abs(r["n_x"]))
        refs.append(r)
    return n_x


def test_talos_matches_pinocchio():
    path = _robots_dir() / TALOS
    res = import_urdf(path, "left_sole_link", support=(-0.1, 0.1))
    assert res.description.total_mass == pytest.approx(90.272192, abs=1e-9)
    assert set(res.kept) == {
        "leg_left_3_joint", "leg_left_4_joint", "leg_left_5_joint", "leg_right_3_joint", "leg_right_4_joint",
        "leg_right_5_joint", "torso_2_joint", "head_1_joint", "arm_left_4_joint", "arm_right_4_joint",
        "arm_left_7_joint", "arm_right_7_joint",
    }
    assert res.description.n_dof == 12
    # The stance leg is traversed against the URDF (pelvis-rooted): ankle first.
    assert res.description.joint_names[0] == "leg_left_5_joint"
    n_x = _compare("talos", res, path.read_text())
    # The lateral moment is real (the robot's CoM is off the sole's x axis): it is
    # what the planar model does not represent.
    assert n_x > 1.0


def test_talos_locked_posture_and_reroot_at_pelvis_side():
    """Locks at non-zero angles (hip yaw and roll of the swing leg, shoulder roll)
    and another stance foot; still exact."""
    path = _robots_dir() / TALOS
    lock = {"leg_right_1_joint": 0.2, "leg_right_2_joint": -0.1, "arm_right_2_joint": -0.3,
            "arm_right_1_joint": 0.25, "torso_1_joint": 0.0}
    keep = ["leg_left_3_joint", "leg_left_4_joint", "leg_left_5_joint", "torso_2_joint", "arm_left_4_joint"]
    res = import_urdf(path, "left_sole_link", support=(-0.1, 0.1), keep=keep, lock=lock, ground_z=0.01)
    assert res.locked["leg_right_1_joint"] == 0.2
    _compare("talos locked", res, path.read_text(), n_states=5, seed=1)


def test_romeo_matches_pinocchio():
    path = _robots_dir() / ROMEO
    with pytest.raises(DescriptionError, match="RShoulderYawLink.*triangle inequality"):
        import_urdf(path, "l_sole", support=(-0.08, 0.15))
    res = import_urdf(path, "l_sole", support=(-0.08, 0.15), fix_inertia=True)
    # The shoulders' "pitch" axes are 25.6 deg off y: locked. The wrists are 5.7e-7
    # rad off y: kept under the tolerance and noted.
    assert "LShoulderPitch" not in res.kept and "LWristPitch" in res.kept
    assert any("LWristPitch" in n and "off y" in n for n in res.notes)
    assert set(res.inertia_fixes) == {"RShoulderYawLink", "RElbowYawLink"}
    text = _with_inertias(path.read_text(), res.inertia_fixes)
    # Exact comparison without the snapped wrists.
    keep = [j for j in res.kept if "Wrist" not in j]
    exact = import_urdf(path, "l_sole", support=(-0.08, 0.15), fix_inertia=True, keep=keep)
    _compare("romeo", exact, text)
    # With them, the error is of the order of their 5.7e-7 rad tilt.
    ERRORS.setdefault("romeo wrists snapped", {})
    _compare("romeo wrists snapped", res, text, n_states=3, tol=1e-5)


def test_keep_not_planar_is_refused_naming_the_joint():
    path = _robots_dir() / TALOS
    with pytest.raises(DescriptionError, match="arm_left_1_joint.*not a pitch joint"):
        import_urdf(path, "left_sole_link", support=(-0.1, 0.1), keep=["leg_left_4_joint", "arm_left_1_joint"])
    # Locking the ankle roll at a non-zero angle tilts the knee axis away from y.
    with pytest.raises(DescriptionError, match="leg_left_4_joint.*not a pitch joint"):
        import_urdf(path, "left_sole_link", support=(-0.1, 0.1), keep=["leg_left_4_joint"],
                    lock={"leg_left_6_joint": 0.1})


def test_mimic_joints_follow_their_master_when_locked():
    path = _robots_dir() / TALOS
    # Talos' gripper mimic joints are typed fixed: merged, whatever the master.
    res = import_urdf(path, "left_sole_link", support=(-0.1, 0.1), lock={"gripper_left_joint": -0.5})
    assert res.locked["gripper_left_joint"] == -0.5
    assert "gripper_left_inner_double_joint" in res.provenance["fixed_merged"]
    assert any("rgbd_optical_frame" in n and "point mass" in n for n in res.notes)
    text = """<robot name="m">
      <link name="foot"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial></link>
      <joint name="ankle" type="revolute"><parent link="foot"/><child link="leg"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1"/></joint>
      <link name="leg"><inertial><origin xyz="0 0 0.5"/><mass value="3"/><inertia ixx="0.1" iyy="0.1" izz="0.01"/></inertial></link>
      <joint name="grip" type="revolute"><parent link="leg"/><child link="f1"/><origin xyz="0.1 0 1"/><axis xyz="1 0 0"/>
        <limit lower="-1" upper="1"/></joint>
      <link name="f1"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001"/></inertial></link>
      <joint name="grip2" type="revolute"><parent link="leg"/><child link="f2"/><origin xyz="-0.1 0 1"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1"/><mimic joint="ankle" multiplier="2" offset="0.1"/></joint>
      <link name="f2"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001"/></inertial></link>
      <joint name="grip3" type="revolute"><parent link="leg"/><child link="f3"/><origin xyz="0 0 1"/><axis xyz="1 0 0"/>
        <limit lower="-1" upper="1"/><mimic joint="grip" multiplier="-1" offset="0.05"/></joint>
      <link name="f3"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001"/></inertial></link>
    </robot>"""
    # grip2 mimics the kept ankle: refused, no coupled coordinates.
    with pytest.raises(DescriptionError, match="'grip2' mimics the kept joint 'ankle'"):
        import_urdf(text, "foot", support=(-0.1, 0.1), keep=["ankle"])
    # Automatic selection locks a joint that others mimic, and says so.
    with pytest.raises(DescriptionError, match="no joint is kept.*'ankle' is parallel to y but has mimic joints"):
        import_urdf(text, "foot", support=(-0.1, 0.1))
    # Lock the ankle: grip2 follows it (2 * 0.3 + 0.1); grip3 follows grip (locked).
    res = import_urdf(text.replace('mimic joint="ankle"', 'mimic joint="grip"'), "foot", support=(-0.1, 0.1),
                      keep=["ankle"], lock={"grip": 0.2})
    assert res.locked["grip2"] == pytest.approx(0.5) and res.locked["grip3"] == pytest.approx(-0.15)
    with pytest.raises(DescriptionError, match="'grip3' mimics 'grip'.*lock the master"):
        import_urdf(text, "foot", support=(-0.1, 0.1), lock={"grip3": 0.1})


def test_points_and_provenance():
    path = _robots_dir() / TALOS
    # the sole frame is the ground (Pinocchio's frames below are in it; by default the sole is its mesh, 0.4 mm lower)
    res = import_urdf(path, "left_sole_link", support=(-0.1, 0.1), ground_z=0.0,
                      points={"hand": ("arm_left_7_link", 0.0, -0.2)})
    desc = res.description
    names = desc.point_names()
    for p in ("heel", "toe", "base_link", "right_sole_link", "rgbd_link", "hand", "imu_link"):
        assert p in names
    model = build_model(desc)
    q = np.zeros(desc.n_dof)
    pts = np.asarray(model.points(q))
    # Cross-check two points against Pinocchio's frames at the reference posture.
    ref = pin.buildModelFromUrdf(str(path))
    data = ref.createData()
    qp = pin.neutral(ref)
    pin.framesForwardKinematics(ref, data, qp)
    T_s = data.oMf[ref.getFrameId("left_sole_link")]
    for p, frame, local in (("right_sole_link", "right_sole_link", [0, 0, 0]), ("hand", "arm_left_7_link", [0, 0, -0.2])):
        w = T_s.actInv(data.oMf[ref.getFrameId(frame)].act(np.array(local, float)))
        col = names.index(p)
        np.testing.assert_allclose(pts[:, col] if pts.shape[0] == 2 else pts[col], w[[0, 2]], atol=1e-12)
    prov = res.provenance
    assert prov["sha256"] == __import__("hashlib").sha256(path.read_bytes()).hexdigest()
    assert prov["stance_link"] == "left_sole_link" and prov["kept"] == desc.joint_names
    assert prov["limits"]["leg_left_4_joint"]["effort"] > 0


def test_untidy_inputs_named():
    base = """<robot name="r">
      <link name="world"/>
      <joint name="w" type="floating"><parent link="world"/><child link="pelvis"/></joint>
      <link name="pelvis"><inertial><mass value="5"/><inertia ixx="0.1" iyy="0.1" izz="0.1"/></inertial></link>
      <joint name="hip" type="revolute"><parent link="pelvis"/><child link="shin"/>
        <origin xyz="0 0.1 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="9" velocity="3"/></joint>
      <link name="shin"><inertial><origin xyz="0 0 -0.2"/><mass value="2"/><inertia ixx="0.02" iyy="0.02" izz="0.001"/></inertial>
        <collision><origin xyz="0.05 0 -0.45"/><geometry><box size="0.2 0.1 0.02"/></geometry></collision></link>
      %s
    </robot>"""
    res = import_urdf(base % "", "shin")
    assert res.description.support == pytest.approx((-0.05, 0.15))
    assert res.provenance["ground_z"] == pytest.approx(-0.46)
    assert any("world" in n for n in res.notes)
    # The pelvis (the URDF's root) hangs from the shin: the hip is traversed
    # against the file, its planar axis flips.
    assert res.description.links[1].joint.axis == -1
    bad = '<joint name="j2" type="revolute"><parent link="shin"/><child link="toe"/><axis xyz="0 1 0"/>' \
          '<limit lower="-1" upper="1"/></joint><link name="toe"/>'
    # Automatic selection locks a joint that moves no mass; naming it is refused.
    auto = import_urdf(base % bad, "pelvis", support=(-0.1, 0.1))
    assert auto.kept == ["hip"] and any("'j2'" in n and "moves no mass" in n for n in auto.notes)
    with pytest.raises(DescriptionError, match="body 'toe'.*no mass.*j2"):
        import_urdf(base % bad, "pelvis", support=(-0.1, 0.1), keep=["hip", "j2"])
    tilted = base.replace('axis xyz="0 1 0"', f'axis xyz="0 1 {2e-5}"')
    with pytest.raises(DescriptionError, match="no joint is kept"):
        import_urdf(tilted % "", "shin")
    assert import_urdf(tilted % "", "shin", axis_tolerance=1e-4).kept == ["hip"]
    triangle = base.replace('ixx="0.02" iyy="0.02" izz="0.001"', 'ixx="0.02" iyy="0.001" izz="0.001"')
    with pytest.raises(DescriptionError, match="'shin'.*triangle"):
        import_urdf(triangle % "", "shin")
    massless = base.replace('<mass value="2"/>', '<mass value="0"/>')
    with pytest.raises(DescriptionError, match="'shin'.*mass 0"):
        import_urdf(massless % "", "shin")
    with pytest.raises(DescriptionError, match="'world' is the world link"):
        import_urdf(base % "", "world", support=(-0.1, 0.1))
    with pytest.raises(DescriptionError, match="no link named 'sole'"):
        import_urdf(base % "", "sole")
    assert not math.isnan(res.description.total_mass)


def test_lateral_offsets_and_products_of_inertia():
    """Lateral (y) offsets and the products I_xy, I_yz change n_x and n_z of the 3-D
    robot but neither f_x, f_z, n_y, the ZMP x, M nor the joint torques: two robots
    that differ only in those import to the same planar model, and Pinocchio's
    exact quantities agree between them while its n_x, n_z do not."""
    # The leg's frame is yawed by 90 deg: its x is the world y, its (x, y) product
    # is the world's I_xy and its (x, z) product the world's I_yz; I_yy (world) is
    # its ixx, untouched.
    leg = '<origin xyz="0 0 -0.4"/><mass value="3"/><inertia ixy="0" ixz="0" iyz="0" ixx="0.05" iyy="0.05" izz="0.01"/>'
    one = _SMALL.replace(leg, '<origin xyz="0.12 0 -0.4"/><mass value="3"/>'
                              '<inertia ixy="0.004" ixz="0.003" iyz="0" ixx="0.05" iyy="0.05" izz="0.03"/>')
    two = _SMALL.replace(leg, '<origin xyz="-0.2 0 -0.4"/><mass value="3"/>'
                              '<inertia ixy="-0.005" ixz="-0.002" iyz="0" ixx="0.05" iyy="0.05" izz="0.03"/>')
    assert one != _SMALL and two != _SMALL
    r1, r2 = import_urdf(one, "foot"), import_urdf(two, "foot")
    def numbers(desc):
        return np.array([v for lk in desc.links for v in (lk.mass, lk.inertia, *lk.com,
                                                           *(lk.joint.origin if lk.joint else ()))])

    assert [lk.joint for lk in r1.description.links] == [lk.joint for lk in r2.description.links]
    np.testing.assert_allclose(numbers(r1.description), numbers(r2.description), rtol=0, atol=1e-15)
    _compare("lateral + products 1", r1, one, n_states=6, seed=5)
    refs1 = [dict(r) for r in _LAST_REFS]
    _compare("lateral + products 2", r2, two, n_states=6, seed=5)
    refs2 = list(_LAST_REFS)
    for k in ("wrench", "zmp", "M", "tau"):
        diff = max(float(np.abs(np.asarray(a[k]) - np.asarray(b[k])).max()) for a, b in zip(refs1, refs2))
        assert diff <= 1e-10, k
    assert max(abs(a["n_x"] - b["n_x"]) for a, b in zip(refs1, refs2)) > 1.0
    assert max(abs(a["n_z"] - b["n_z"]) for a, b in zip(refs1, refs2)) > 1e-3


# ------------------------------------------------------------- the command line
_SMALL = """<robot name="small">
  <link name="world"/>
  <joint name="fix" type="fixed"><parent link="world"/><child link="pelvis"/></joint>
  <link name="pelvis"><inertial><mass value="5"/><inertia ixy="0" ixz="0" iyz="0" ixx="0.1" iyy="0.1" izz="0.1"/></inertial></link>
  <joint name="hip" type="revolute"><parent link="pelvis"/><child link="leg"/><origin xyz="0 0.1 0" rpy="0 0 1.5707963267948966"/>
    <axis xyz="-1 0 0"/><limit lower="-1" upper="1" effort="50" velocity="5"/></joint>
  <link name="leg"><inertial><origin xyz="0 0 -0.4"/><mass value="3"/><inertia ixy="0" ixz="0" iyz="0" ixx="0.05" iyy="0.05" izz="0.01"/></inertial></link>
  <joint name="ankle" type="revolute"><parent link="leg"/><child link="foot"/><origin xyz="0 0 -0.8" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="50" velocity="5"/></joint>
  <link name="foot"><inertial><mass value="1"/><inertia ixy="0" ixz="0" iyz="0" ixx="0.01" iyy="0.01" izz="0.01"/></inertial>
    <collision><origin xyz="0 0.05 -0.05" rpy="0 0 1.5707963267948966"/><geometry><box size="0.1 0.25 0.02"/></geometry></collision></link>
  <joint name="imu" type="fixed"><parent link="pelvis"/><child link="imu_link"/><origin xyz="0 0 0.1"/></joint>
  <link name="imu_link"/>
</robot>
"""


@pytest.mark.compile  # in its own folder (subprocesses or its own build root): a cold compile every run
def test_cli_import_generate_simulate(tmp_path, monkeypatch):
    """import -> YAML with provenance -> generate and one-step generate --stance-link."""
    import json

    import yaml
    from click.testing import CliRunner

    from zmpguard.cli.main import main
    from zmpguard.codegen import load_description

    monkeypatch.setenv("ZMPGUARD_BUILD_DIR", str(tmp_path / "builds"))
    urdf = tmp_path / "small.urdf"
    urdf.write_text(_SMALL)
    out = tmp_path / "small.yaml"
    run = CliRunner().invoke(main, ["import", str(urdf), "--stance-link", "foot", "--point", "knee=leg:0,-0.4",
                                    "--motor-K", "hip=70", "-o", str(out)])
    assert run.exit_code == 0, run.output
    assert load_description(out).motor_K == [100.0, 70.0]
    run = CliRunner().invoke(main, ["import", str(urdf), "--stance-link", "foot", "--point", "knee=leg:0,-0.4",
                                    "--motor-K", "50", "-o", str(out), "--force", "--json"])
    assert run.exit_code == 0, run.output
    info = json.loads(run.output)
    # The hip turns about -x in a frame yawed by 90 deg: about -y in the sole frame.
    assert info["kept"] == ["ankle", "hip"] and info["mass"] == pytest.approx(9.0)
    data = yaml.safe_load(out.read_text())
    assert data["provenance"]["stance_link"] == "foot"
    assert data["provenance"]["locked"] == {}
    assert data["provenance"]["limits"]["hip"] == {"velocity": 5.0, "effort": 50.0}
    desc = load_description(out)
    # The support box is yawed: its x-extent is the 0.25 m side; its bottom is the ground.
    assert desc.support == pytest.approx((-0.125, 0.125))
    assert desc.root.joint is None and desc.motor_K == [50.0, 50.0]
    # a massless sensor frame gets no named point (it would clutter every drawing); --all-points gives it one
    assert "knee" in desc.point_names() and "imu_link" not in desc.point_names()
    # The planar model equals Pinocchio on the 3-D file.
    res = import_urdf(urdf, "foot")
    _compare("small", res, _SMALL, n_states=4)
    run = CliRunner().invoke(main, ["generate", str(out), "--json"])
    assert run.exit_code == 0, run.output
    one = CliRunner().invoke(main, ["generate", str(urdf), "--stance-link", "foot", "--motor-K", "50",
                                    "--point", "knee=leg:0,-0.4", "--json"])
    assert one.exit_code == 0, one.output
    assert json.loads(one.output)["key"] == json.loads(run.output)["key"]  # the same description, the same build
    # simulate and phase take the imported YAML as it is.
    scen = tmp_path / "push.yaml"
    scen.write_text(yaml.safe_dump({
        "name": "small_push", "robot": "small", "duration": 1.0, "dt": 0.001,
        "postures": {"up": {"ankle": 0.0, "hip": 0.0}}, "start": "up", "trajectory": [],
        "gains": {"omega": 7.0}, "controller": {"law": "nearest"},
        "pushes": [{"t": 0.2, "point": "knee", "impulse": [-1.0, 0.0]}]}))
    sim = CliRunner().invoke(main, ["simulate", str(out), "--scenario", str(scen), "--json"])
    assert sim.exit_code == 0, sim.output
    assert json.loads(sim.output.strip().splitlines()[-1])["robot"] == "small"
    ph = CliRunner().invoke(main, ["phase", str(out), "--zmp", "0.0", "--grid", "3", "--horizon", "0.2",
                                   "--out", str(tmp_path / "ph.png"), "--json"])
    assert ph.exit_code == 0, ph.output
    bad = CliRunner().invoke(main, ["import", str(urdf), "--stance-link", "foot", "--keep", "imu", "-o", str(out),
                                    "--force"])
    assert bad.exit_code == 2 and "joint 'imu' is 'fixed'" in bad.output
    bad = CliRunner().invoke(main, ["generate", str(urdf), "--keep", "hip"])
    assert bad.exit_code == 2 and "--stance-link" in bad.output


# ------------------------------------------------------------ the bundled Talos
def test_bundled_talos_is_the_documented_import():
    """codegen/robots/talos.yaml is what its header's command gives today."""
    from importlib import resources

    import yaml

    from zmpguard.codegen import load_description

    text = (resources.files("zmpguard.codegen") / "robots" / "talos.yaml").read_text()
    cmd = " ".join(line.strip("# \\") for line in text.splitlines() if line.startswith("#   ") or line.startswith("#     "))
    keep = cmd.split("--keep ")[1].split()[0].split(",")
    ground_z = float(cmd.split("--ground-z ")[1].split()[0])
    res = import_urdf(_robots_dir() / TALOS, "left_sole_link", support=(-0.107, 0.096), keep=keep, ground_z=ground_z)
    bundled = load_description("talos")
    assert yaml.safe_load(text) == res.description.to_dict()
    assert bundled.provenance["sha256"] == res.provenance["sha256"]
    assert bundled.n_dof == 9 and bundled.total_mass == pytest.approx(90.272192)


def test_imported_velocity_and_effort_limits_are_the_urdfs():
    """Each kept joint's velocity_limit / effort_limit is its URDF <limit velocity effort>,
    read here straight from the file; 0 or a missing attribute leaves the field out."""
    import xml.etree.ElementTree as ET

    from zmpguard.codegen.description import RobotDescription

    path = _robots_dir() / TALOS
    keep = ["leg_left_5_joint", "leg_left_4_joint", "leg_left_3_joint", "torso_2_joint", "arm_left_4_joint"]
    res = import_urdf(path, "left_sole_link", support=(-0.107, 0.096), keep=keep)
    urdf = {j.get("name"): j.find("limit") for j in ET.parse(path).getroot().findall("joint")}
    joints = {lk.joint.name: lk.joint for lk in res.description.links[1:]}
    assert sorted(joints) == sorted(keep)
    for name, jt in joints.items():
        assert jt.velocity_limit == float(urdf[name].get("velocity")) > 0, name
        assert jt.effort_limit == float(urdf[name].get("effort")) > 0, name
        assert res.provenance["limits"][name] == {"velocity": jt.velocity_limit, "effort": jt.effort_limit}
    assert joints["leg_left_4_joint"].velocity_limit == 7.0 and joints["leg_left_4_joint"].effort_limit == 300.0
    # They survive the YAML layout.
    back = RobotDescription.from_dict(res.description.to_dict(), source="round trip")
    assert [lk.joint.effort_limit for lk in back.links[1:]] == [lk.joint.effort_limit for lk in res.description.links[1:]]

    text = _SMALL.replace('effort="50" velocity="5"/></joint>\n  <link name="leg">',
                          'effort="0"/></joint>\n  <link name="leg">')
    assert text != _SMALL
    small = {lk.joint.name: lk.joint for lk in import_urdf(text, "foot").description.links[1:]}
    assert small["hip"].velocity_limit is None and small["hip"].effort_limit is None
    hip = next(lk["joint"] for lk in import_urdf(text, "foot").description.to_dict()["links"][1:]
               if lk["joint"]["name"] == "hip")
    assert "velocity_limit" not in hip and "effort_limit" not in hip
    assert small["ankle"].velocity_limit == 5.0 and small["ankle"].effort_limit == 50.0


@pytest.mark.build
def test_bundled_talos_push_recovers_only_with_invariance(build_root):
    from zmpguard.codegen.build import BuildOptions
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.scenario import default_scenario, load_scenario
    from zmpguard.runtime.simulate import simulate

    # -O1, in the run's build folder: tests/prebuild.py makes this build early
    build = load_build("talos", build_root=build_root, options=BuildOptions(opt_level=1))
    assert default_scenario("talos") == "talos_push"
    sc = load_scenario("talos_push", build.joint_names, build.point_names, tuple(build.support))
    on = simulate(build, sc).summary
    off = simulate(build, sc.with_law("off")).summary
    assert on["recovered"] and on["zmp_inside"] and on["max_violation"] < 1e-5
    assert not off["recovered"] and not off["zmp_inside"] and off["zmp_min"] < -0.2


def test_unitree_g1_matches_pinocchio():
    """A third humanoid: Unitree G1 (29 DoF, BSD-3), rooted at the pelvis, standing on
    its left ankle-roll link; the sole plane is put 0.03 m below that link's origin
    (ground_z shifts the world frame; the agreement holds whatever its value)."""
    path = _robots_dir() / G1
    if not path.is_file():
        pytest.skip("this example-robot-data has no G1")
    res = import_urdf(path, "left_ankle_roll_link", support=(-0.05, 0.12), ground_z=-0.03)
    assert set(res.kept) == {"left_ankle_pitch_joint", "left_knee_joint", "left_hip_pitch_joint",
                             "right_hip_pitch_joint", "right_knee_joint", "right_ankle_pitch_joint",
                             "waist_pitch_joint"}
    _compare("g1", res, path.read_text(), n_states=6, seed=3)


def test_icub_axes_off_y_by_round_off():
    """iCub's pitch axes are 3e-6 .. 1.7e-5 rad off y (accumulated rounding): beyond
    the default tolerance for some, accepted with --axis-tolerance 1e-4, and the
    planar model then errs by about that angle."""
    path = _robots_dir() / "icub_description/robots/icub_reduced.urdf"
    with pytest.raises(DescriptionError, match="'l_hip_pitch'.*1.1e-05 rad.*--axis-tolerance"):
        import_urdf(path, "l_sole", support=(-0.05, 0.1), keep=["l_hip_pitch"])
    res = import_urdf(path, "l_sole", support=(-0.05, 0.1), axis_tolerance=1e-4)
    assert len(res.kept) == 11 and "l_hip_pitch" in res.kept
    _compare("icub (snapped 1.7e-5)", res, path.read_text(), n_states=4, tol=1e-4)
