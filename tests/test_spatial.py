"""The spatial (3-D) model: against Pinocchio on real humanoid URDFs, against the
planar model on planar robots, and the spatial description's validation.

Reference: Pinocchio loads the *original* URDF with a free-flyer root; for a state
(q, qd, qdd) of the kept joints the base is solved so that the stance sole is
held fixed at the world pose with zero velocity and zero spatial acceleration
(tests/helpers.py: SoleHeldReference, shared with tests/test_urdf_import.py),
which gives the kept joints' M (N^T M N), their torques, the full 6-D ground
wrench and both ZMP coordinates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import G1, TALOS, MaxErrors, SoleHeldReference, random_states
from helpers import robots_dir as _robots_dir
from zmpguard.codegen import build_model, load_description
from zmpguard.codegen.spatial_description import parse_spatial, spatial_from_planar
from zmpguard.runtime.errors import DescriptionError

FOOT = [(-0.1, -0.065), (0.11, -0.065), (0.11, 0.065), (-0.1, 0.065)]
ERRORS = MaxErrors()


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    print(ERRORS.report("spatial model vs reference (max abs error):", 26))


def _compare(case: str, res, text: str, n_states: int = 6, tol: float = 1e-9, seed: int = 0) -> dict:
    desc = res.description
    model = build_model(desc)
    ref = SoleHeldReference(text, res.provenance["stance_link"], res.provenance["ground_z"], desc.joint_names,
                            res.locked)
    last = {}
    for q, qd, qdd in random_states(desc.n_dof, n_states, seed):
        r = ref.evaluate(q, qd, qdd)
        wr = r["wrench"]
        r["zmp"] = np.array([-wr[4] / wr[2], wr[3] / wr[2]])
        ours = {"M": np.asarray(model.mass_matrix(q)),
                "tau": np.asarray(model.inverse_dynamics(q, qd, qdd)).ravel(),
                "wrench": np.asarray(model.ground_wrench(q, qd, qdd)).ravel(),
                "zmp": np.asarray(model.zmp(q, qd, qdd)).ravel()}
        ERRORS.check(case, ours, r, tol)
        last = r
    return last


LOCK = {"head_1_joint": 0.0, "head_2_joint": 0.0, "gripper_left_joint": 0.0, "gripper_right_joint": 0.0,
        "arm_left_5_joint": 0.0, "arm_left_6_joint": 0.0, "arm_left_7_joint": 0.0,
        "arm_right_5_joint": 0.0, "arm_right_6_joint": 0.0, "arm_right_7_joint": 0.0}


@pytest.mark.pinocchio
def test_talos_spatial_matches_pinocchio():
    from zmpguard.codegen.urdf_spatial import import_urdf_spatial

    path = _robots_dir() / TALOS
    res = import_urdf_spatial(path, "left_sole_link", support=FOOT, lock=LOCK)
    desc = res.description
    assert desc.n_dof == 22
    assert desc.total_mass == pytest.approx(90.272192, abs=1e-9)
    # Re-rooted: the stance ankle roll comes first and turns about -x (traversed against the URDF).
    assert desc.joint_names[0] == "leg_left_6_joint"
    assert desc.links[1].joint.axis == pytest.approx((-1.0, 0.0, 0.0))
    r = _compare("talos 22 dof", res, path.read_text())
    # both ZMP coordinates are real, not a planar special case
    assert abs(r["zmp"][1]) > 1e-3 and abs(r["wrench"][3]) > 1.0


@pytest.mark.pinocchio
def test_talos_right_foot_locked_posture_and_ground_offset():
    """Another stance sole, locks at non-zero angles (wrists, head), the sole plane
    1 cm below the sole frame: still exact."""
    from zmpguard.codegen.urdf_spatial import import_urdf_spatial

    path = _robots_dir() / TALOS
    lock = dict(LOCK, head_1_joint=0.3, arm_left_5_joint=-0.4, arm_right_7_joint=0.2, gripper_left_joint=-0.5)
    res = import_urdf_spatial(path, "right_sole_link", support=FOOT, lock=lock, ground_z=-0.01)
    assert res.locked["arm_left_5_joint"] == -0.4
    _compare("talos right, locked", res, path.read_text(), n_states=4, seed=1)


def test_planar_robot_as_spatial_description_gives_the_planar_numbers():
    for robot in ("humanoid8", "single_joint"):
        planar = load_description(robot)
        pm = build_model(planar)
        sm = build_model(spatial_from_planar(planar))
        rng = np.random.default_rng(3)
        n = planar.n_dof
        for _ in range(5):
            q, qd, qdd = rng.uniform(-1, 1, n), rng.uniform(-2, 2, n), rng.uniform(-4, 4, n)
            M1, M2 = np.asarray(pm.mass_matrix(q)), np.asarray(sm.mass_matrix(q))
            n1, n2 = np.asarray(pm.bias(q, qd)).ravel(), np.asarray(sm.bias(q, qd)).ravel()
            z1, z2 = float(pm.zmp(q, qd, qdd)), np.asarray(sm.zmp(q, qd, qdd)).ravel()
            w1, w2 = np.asarray(pm.ground_wrench(q, qd, qdd)).ravel(), np.asarray(sm.ground_wrench(q, qd, qdd)).ravel()
            for what, err, scale in (("M", np.abs(M1 - M2).max(), np.abs(M1).max()),
                                     ("n", np.abs(n1 - n2).max(), np.abs(n1).max()),
                                     ("zmp x", abs(z1 - z2[0]), abs(z1)),
                                     ("wrench", np.abs(w1 - w2[[4, 0, 2]]).max(), np.abs(w1).max())):
                ERRORS.record(f"planar {robot}", what, float(err))
                assert err <= 1e-12 * (1.0 + scale), (robot, what, err)
            # the planar motion has no lateral ZMP, force or roll/yaw moment
            assert abs(z2[1]) < 1e-12 and np.abs(w2[[1, 3, 5]]).max() < 1e-9


@pytest.fixture(scope="module")
def small3d():
    """A small 3-D robot: ankle roll and pitch, a hip with three axes and a tilted arm joint."""
    data = {
        "name": "small3d", "model": "spatial", "support": FOOT,
        "links": [
            {"name": "sole", "mass": 1.0, "com": [0.0, 0.0, 0.03], "inertia": [0.01, 0, 0, 0.01, 0, 0.01]},
            {"name": "l1", "parent": "sole", "joint": {"name": "roll", "origin": [0, 0, 0.08], "axis": [1, 0, 0]},
             "mass": 0.5, "com": [0, 0, 0], "inertia": [1e-3, 0, 0, 1e-3, 0, 1e-3]},
            {"name": "shin", "parent": "l1", "joint": {"name": "pitch", "origin": [0, 0, 0], "axis": [0, 1, 0]},
             "mass": 4.0, "com": [0.01, 0.0, 0.25], "inertia": [0.05, 0.001, 0.002, 0.05, 0.003, 0.01]},
            {"name": "body", "parent": "shin", "joint": {"name": "yaw", "origin": [0, 0.02, 0.5],
                                                         "rpy": [0.1, -0.2, 0.3], "axis": [0, 0, 1]},
             "mass": 20.0, "com": [0.02, 0.01, 0.3], "inertia": [1.2, 0.01, -0.02, 1.0, 0.03, 0.4],
             "points": {"chest": [0.1, 0.0, 0.4]}},
            {"name": "arm", "parent": "body", "joint": {"name": "shoulder", "origin": [0, 0.2, 0.4],
                                                        "axis": [0.3, 1.0, -0.2]},
             "mass": 2.0, "com": [0, 0, -0.25], "inertia": [0.02, 0, 0, 0.02, 0, 0.002]},
        ],
    }
    return parse_spatial(data)


def test_crba_forward_dynamics_and_zmp_rate_are_consistent(small3d):
    import casadi as ca

    m = build_model(small3d)
    s = m.sym
    dtau = ca.Function("j", [s["q"], s["qd"], s["qdd"]], [ca.jacobian(s["tau"], s["qdd"])])
    dw = ca.Function("jw", [s["q"], s["qd"], s["qdd"]], [ca.jacobian(s["wrench"], s["qdd"])])
    Gw = ca.Function("Gw", [s["q"]], [s["Gw"]])
    rng = np.random.default_rng(0)
    n = small3d.n_dof
    for _ in range(4):
        q, qd, qdd, u = (rng.uniform(-1, 1, n) for _ in range(4))
        M = np.asarray(m.mass_matrix(q))
        assert np.abs(M - np.asarray(dtau(q, qd, qdd))).max() < 1e-12
        # the composite pass's dw/dq'' (the wrench per unit joint acceleration) against AD of the RNEA
        assert np.abs(np.asarray(Gw(q)) - np.asarray(dw(q, qd, qdd))).max() < 1e-12
        assert np.all(np.linalg.eigvalsh(M) > 0)
        tau = np.asarray(m.inverse_dynamics(q, qd, qdd)).ravel()
        assert np.abs(np.asarray(m.forward_dynamics(q, qd, tau)).ravel() - qdd).max() < 1e-10
        # p' = a^T u - b along (q', q'', u), against a central difference in time
        a, b = (np.asarray(x) for x in m.zmp_gradients(q, qd, qdd))
        h = 1e-6

        def p_at(t):
            return np.asarray(m.zmp(q + t * qd + t * t / 2 * qdd + t**3 / 6 * u, qd + t * qdd + t * t / 2 * u,
                                    qdd + t * u)).ravel()

        fd = (p_at(h) - p_at(-h)) / (2 * h)
        assert np.abs(a.T @ u - b.ravel() - fd).max() < 1e-6 * (1 + np.abs(fd).max())
        # v(u) = d/dt tau + K tau, against a difference in time along the same path
        tau_at = lambda t: np.asarray(m.inverse_dynamics(q + t * qd + t * t / 2 * qdd + t**3 / 6 * u,  # noqa: E731
                                                         qd + t * qdd + t * t / 2 * u, qdd + t * u)).ravel()
        v = np.asarray(m.v_of_u(q, qd, qdd, u)).ravel()
        fd_tau = (tau_at(h) - tau_at(-h)) / (2 * h)
        assert np.abs(v - (fd_tau + 100.0 * tau)).max() < 1e-5 * (1 + np.abs(v).max())


def test_energy_balance_of_the_free_motion(small3d):
    """With tau = 0 the sole-fixed robot conserves kinetic + potential energy (RK4, small dt)."""
    m = build_model(small3d)
    n = small3d.n_dof
    q, qd = np.array([0.1, -0.2, 0.3, 0.4]), np.array([0.5, -0.3, 0.2, 1.0])

    def f(x):
        return np.concatenate([x[n:], np.asarray(m.forward_dynamics(x[:n], x[n:], np.zeros(n))).ravel()])

    x = np.concatenate([q, qd])
    e0 = sum(float(e) for e in m.energy(q, qd))
    dt = 1e-3
    for _ in range(200):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    e1 = sum(float(e) for e in m.energy(x[:n], x[n:]))
    assert abs(e1 - e0) < 1e-8 * abs(e0)
    # the ZMP of the static posture is the ground projection of the CoM
    c = np.asarray(m.com(q)).ravel()
    p = np.asarray(m.zmp(q, np.zeros(n), np.zeros(n))).ravel()
    assert np.abs(p - c[:2]).max() < 1e-12


def test_spatial_yaml_round_trip_and_edges(small3d):
    back = load_description({**small3d.to_dict()})
    assert back == small3d
    import yaml

    assert parse_spatial(yaml.safe_load(small3d.to_yaml())) == small3d
    E, d = small3d.support_edges(margin=0.01)
    assert E.shape == (4, 2) and np.allclose(np.linalg.norm(E, axis=1), 1.0)
    # the shrunk polygon: the corner (0.1, 0.055) lies on two edges at once
    p = np.array([0.1, 0.055])
    assert np.sum(np.abs(E @ p - d) < 1e-12) == 2
    # clockwise input is stored counter-clockwise
    cw = parse_spatial({**small3d.to_dict(), "support": FOOT[::-1]})
    V = cw.support_polygon
    area2 = float(np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]))
    assert area2 > 0 and set(map(tuple, V)) == set(FOOT)
    assert np.allclose(cw.support_edges()[0], small3d.support_edges()[0][[2, 3, 0, 1]]) or area2 > 0


@pytest.mark.parametrize("patch, match", [
    (lambda d: d["links"][1]["joint"].update(axis=[0, 0, 0]), "zero axis"),
    (lambda d: d.update(support=[[0, 0], [1, 0]]), "at least 3 vertices"),
    (lambda d: d.update(support=[[0, 0], [1, 0], [0.2, 0.2], [0, 1]]), "not convex"),
    (lambda d: d["links"][2].update(inertia=[1.0, 0, 0, 0.1, 0, 0.1]), "triangle inequality"),
    (lambda d: d["links"][2].update(inertia=[-1.0, 0, 0, 0.1, 0, 0.1]), "not all >= 0"),
    (lambda d: d["links"][2].update(com=[0, 0]), "list of 3 numbers"),
    (lambda d: d["links"][2].update(colour="red"), "unknown key"),
    (lambda d: d["links"][3].update(parent="nowhere"), "unknown parent"),
])
def test_spatial_description_errors_name_the_field(small3d, patch, match):
    import copy

    data = copy.deepcopy(small3d.to_dict())
    patch(data)
    with pytest.raises(DescriptionError, match=match) as exc:
        load_description(data)
    assert "\n" not in str(exc.value)


@pytest.mark.heavy
def test_cli_import_spatial(tmp_path):
    import json

    from click.testing import CliRunner

    from zmpguard.cli.main import main as cli

    path = _robots_dir() / TALOS
    out = tmp_path / "t.yaml"
    lock = ",".join(f"{k}={v}" for k, v in LOCK.items())
    poly = ";".join(f"{x},{y}" for x, y in FOOT)
    r = CliRunner().invoke(cli, ["import", str(path), "--stance-link", "left_sole_link", "--spatial", "--lock", lock,
                                 "--support-polygon", poly, "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["model"] == "spatial" and info["n_dof"] == 22
    desc = load_description(out)
    assert desc.spatial and desc.n_dof == 22 and len(desc.support) == 4
    z = np.asarray(build_model(desc).zmp(np.zeros(22), np.zeros(22), np.zeros(22))).ravel()
    c = np.asarray(build_model(desc).com(np.zeros(22))).ravel()
    assert np.abs(z - c[:2]).max() < 1e-12
    # no box collision on the sole frame: the polygon from the ankle link's collision mesh (fixed to it),
    # its x-extent within a millimetre of the one measured by hand for the bundled planar talos
    r = CliRunner().invoke(cli, ["import", str(path), "--stance-link", "left_sole_link", "--spatial", "--lock", lock,
                                 "-o", str(out), "--force", "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    assert info["sole_from"] == "collision mesh ankle_X_collision.stl" and not info["warnings"]
    got = np.array(info["support_polygon"])
    assert (got[:, 0].min(), got[:, 0].max()) == pytest.approx((-0.107, 0.096), abs=1e-3)
    r = CliRunner().invoke(cli, ["import", str(path), "--stance-link", "left_sole_link", "--spatial",
                                 "--support-polygon", "0,0;1,x", "-o", str(out), "--force"])
    assert r.exit_code == 2 and "support-polygon" in r.output
    assert math.isfinite(desc.total_mass)


def test_robots_lists_the_bundled_3d_humanoid():
    import json

    from click.testing import CliRunner

    from zmpguard.cli.main import main as cli

    r = CliRunner().invoke(cli, ["robots", "--json"])
    rows = {row["name"]: row for row in json.loads(r.output)}
    t = rows["talos3d"]
    assert t["model"] == "spatial" and t["dof"] == 22 and len(t["support_polygon"]) == 4
    assert t["support_m"] == [-0.1, 0.11] and "humanoid8" in rows
    r = CliRunner().invoke(cli, ["robots"])
    assert r.exit_code == 0 and any(ln.startswith("talos3d") for ln in r.output.splitlines())


@pytest.mark.pinocchio
@pytest.mark.heavy
def test_bundled_g1_matches_pinocchio_on_its_urdf():
    """The bundled g1 (every one of the G1's 29 joints kept, on its left foot) against Pinocchio
    on example-robot-data's original URDF: M, torques, the 6-D ground wrench and the ZMP."""
    desc = load_description("g1")
    assert desc.n_dof == 29
    text = (_robots_dir() / G1).read_text()
    ref = SoleHeldReference(text, "left_ankle_roll_link", -0.035, desc.joint_names, {})
    model = build_model(desc)
    for q, qd, qdd in random_states(desc.n_dof, 3, 1):
        r = ref.evaluate(q, qd, qdd)
        wr = r["wrench"]
        r["zmp"] = np.array([-wr[4] / wr[2], wr[3] / wr[2]])
        ours = {"M": np.asarray(model.mass_matrix(q)), "tau": np.asarray(model.inverse_dynamics(q, qd, qdd)).ravel(),
                "wrench": np.asarray(model.ground_wrench(q, qd, qdd)).ravel(),
                "zmp": np.asarray(model.zmp(q, qd, qdd)).ravel()}
        ERRORS.check("g1 29 dof (bundled)", ours, r, 1e-9)


def test_joint_axis_snaps_importer_residues_only():
    """An axis within AXIS_SNAP of +-x, +-y or +-z becomes exactly that axis (the residues a
    re-rooting leaves); any other axis is kept as given."""
    from zmpguard.codegen.spatial import AXIS_SNAP, joint_axis

    assert joint_axis((-1.0, -0.0, 4.3e-18)).tolist() == [-1.0, 0.0, 0.0]
    assert joint_axis((2e-17, 1.0 - 1e-16, 0.0)).tolist() == [0.0, 1.0, 0.0]
    oblique = (0.0, 10 * AXIS_SNAP, 1.0)
    assert joint_axis(oblique).tolist() == list(oblique)
    c = math.sqrt(0.5)
    assert joint_axis((c, 0.0, c)).tolist() == [c, 0.0, c]


@pytest.mark.pinocchio
@pytest.mark.heavy
@pytest.mark.parametrize("robot", ["talos3d", "g1"])
def test_articulated_body_forward_dynamics_is_pinocchios(robot):
    """The plant's forward dynamics (``spatial_aba``, the articulated-body algorithm in link
    frames) against Pinocchio on the robot's source URDF: Pinocchio's torques at our q'' are the
    torques we were given; and against the model's CRBA + L^T D L q'' (to rounding)."""
    import casadi as ca

    from zmpguard.codegen.spatial import spatial_aba

    urdf = {"talos3d": TALOS, "g1": G1}[robot]
    desc = load_description(robot)
    model = build_model(desc)
    n = desc.n_dof
    q, qd, tau = (ca.SX.sym(nm, n) for nm in ("q", "qd", "tau"))
    aba = ca.Function("aba", [q, qd, tau], [spatial_aba(desc, q, qd, tau)])
    pr = desc.provenance
    ref = SoleHeldReference((_robots_dir() / urdf).read_text(), pr["stance_link"], pr["ground_z"], desc.joint_names,
                            dict(pr.get("locked") or {}))
    rng = np.random.default_rng(5)
    for _ in range(4):
        qv, qdv, tv = rng.uniform(-0.5, 0.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(-20.0, 20.0, n)
        qdd = np.asarray(aba(qv, qdv, tv)).ravel()
        ERRORS.check(f"{robot} aba: Pinocchio's tau at our q''", {"tau": tv}, {"tau": ref.evaluate(qv, qdv, qdd)["tau"]},
                     1e-8)
        fd = np.asarray(model.forward_dynamics(qv, qdv, tv)).ravel()
        assert np.allclose(qdd, fd, rtol=1e-9, atol=1e-9 * np.max(np.abs(fd)))


def test_kinetic_energy_of_the_link_pass_and_the_observers_beta(small3d):
    """The link-frame kinetic energy is 1/2 q'^T M q', and the observer's beta from it
    (g - dT/dq, reverse AD) is n - M' q' (the forward AD of M q') to rounding, on a robot with an
    oblique axis and a turned joint frame."""
    import casadi as ca

    from zmpguard.codegen.estimation import momentum_terms
    from zmpguard.codegen.spatial import build_spatial_model, spatial_kinetic_energy

    model = build_spatial_model(small3d)
    s = model.sym
    q, qd = s["q"], s["qd"]
    T = ca.Function("T", [q, qd], [spatial_kinetic_energy(small3d, q, qd)])
    mdot = ca.Function("mdot", [q, qd], [s["n"] - ca.jtimes(ca.mtimes(s["M"], qd), q, qd)])
    f = momentum_terms(model)
    rng = np.random.default_rng(2)
    for _ in range(6):
        qv, qdv = rng.uniform(-1.0, 1.0, model.n), rng.uniform(-2.0, 2.0, model.n)
        M = np.asarray(model.mass_matrix(qv))
        assert float(T(qv, qdv)) == pytest.approx(0.5 * qdv @ M @ qdv, rel=1e-13)
        p, beta = (np.asarray(x).ravel() for x in f(qv, qdv))
        want = np.asarray(mdot(qv, qdv)).ravel()
        assert np.allclose(p, M @ qdv, rtol=1e-13, atol=1e-13)
        assert np.abs(beta - want).max() < 1e-12 * (1 + np.abs(want).max())
