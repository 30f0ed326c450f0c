"""The spatial invariance controller: the QP against a reference solver, the planar
controller as its special case, and closed-loop pushes on a small 3-D robot
(frontal, lateral, into a corner) in the project's own plant. The bundled 3-D
humanoid's demo is a slow test (its cold build takes minutes)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import MINI3D, spatial_params
from zmpguard.codegen import build_model, load_description
from zmpguard.codegen.spatial_description import parse_spatial, spatial_from_planar
from zmpguard.runtime.params import split
from zmpguard.runtime.spatial import SPATIAL_KINDS, pack_spatial_params, polygon_edges, spatial_log_layout

@pytest.fixture(scope="module")
def mini_model():
    return build_model(parse_spatial(MINI3D))


@pytest.mark.heavy
def test_qp_matches_a_reference_solver_at_an_edge_and_a_corner(mini_model):
    """With the ZMP conditions only (law nearest, W = I) the controller's u is the
    minimiser of |u - u_nom|^2 subject to e_i^T (a^T u - b) <= -(e_i^T p - d_i)/dt
    (predictive switching), solved independently by daqp."""
    qpsolvers = pytest.importorskip("qpsolvers")
    from zmpguard.codegen.control_spatial import spatial_controller_function

    m = mini_model
    n = m.n
    ctrl = spatial_controller_function(m)
    desc = m.description
    cp = spatial_params(n)
    margin = 0.005
    p = pack_spatial_params(cp, desc.support, margin)
    E, d = polygon_edges(desc.support, margin)
    lay = spatial_log_layout(n, 4)
    rng = np.random.default_rng(2)
    seen = {1: 0, 2: 0}
    for trial in range(60):
        q = rng.uniform(-0.05, 0.05, n)
        qd = rng.uniform(-1.0, 1.0, n)
        tau = np.asarray(m.inverse_dynamics(q, np.zeros(n), np.zeros(n))).ravel() + rng.uniform(-30, 30, n)
        xp = np.concatenate([q, qd, tau])
        des = np.zeros(4 * n)
        v, u, log = (np.asarray(x).ravel() for x in ctrl(xp, des, p))
        L = split(log, lay)
        qdd = np.asarray(m.forward_dynamics(q, qd, tau)).ravel()
        a, b = (np.asarray(x) for x in m.zmp_gradients(q, qd, qdd))
        pz = np.asarray(m.zmp(q, qd, qdd)).ravel()
        assert np.allclose(L["zmp"], pz, atol=1e-12) and np.allclose(L["qdd"], qdd, atol=1e-9)
        u_nom = L["u_nom"]
        G = E @ a.T  # rows e_i^T a^T
        h = -(E @ pz - d) / 1e-3 + E @ b.ravel()
        ref = qpsolvers.solve_qp(np.eye(n), -u_nom, G, h, solver="daqp")
        assert ref is not None
        assert np.abs(u - ref).max() <= 1e-7 * (1 + np.abs(ref).max()), trial
        k = int(L["edges"].sum())
        if k:
            seen[min(k, 2)] += 1
            assert L["act"][SPATIAL_KINDS.index("zmp")] == 1
        # the applied u keeps every edge at the next sample (the rate the log reports)
        assert np.all(E @ (pz + 1e-3 * L["zmp_rate"]) <= d + 1e-9)
    assert seen[1] > 3 and seen[2] > 0, seen  # single edges and corners both exercised


@pytest.mark.heavy
def test_planar_robot_as_spatial_gives_the_planar_controller_output():
    """humanoid8 written as a spatial description, the polygon its support interval
    widened laterally: the controller's v and u equal the planar controller's."""
    from zmpguard.codegen.control import controller_function
    from zmpguard.codegen.control_spatial import spatial_controller_function

    planar = load_description("humanoid8")
    pm, sm = build_model(planar), build_model(spatial_from_planar(planar, half_width=0.05))
    n = planar.n_dof
    margin = 0.01
    heel, toe = planar.support
    cp = spatial_params(n, y_l=heel + margin, y_u=toe - margin)
    pp = cp.pack()
    ps = pack_spatial_params(cp, sm.description.support, margin)
    cpl, csp = controller_function(pm), spatial_controller_function(sm)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(-0.2, 0.2, n)
        qd = rng.uniform(-1.0, 1.0, n)
        tau = np.asarray(pm.inverse_dynamics(q, np.zeros(n), np.zeros(n))).ravel() + rng.uniform(-20, 20, n)
        xp = np.concatenate([q, qd, tau])
        des = np.concatenate([rng.uniform(-0.1, 0.1, n), np.zeros(3 * n)])
        v1, u1, _ = (np.asarray(x).ravel() for x in cpl(xp, des, pp))
        v2, u2, _ = (np.asarray(x).ravel() for x in csp(xp, des, ps))
        worst = max(worst, float(np.abs(u1 - u2).max() / (1 + np.abs(u1).max())),
                    float(np.abs(v1 - v2).max() / (1 + np.abs(v1).max())))
    assert worst < 1e-12, worst


@pytest.fixture(scope="module")
def mini_build(build_root):
    from zmpguard.runtime.library import load_build

    return load_build(MINI3D, build_root=build_root)


@pytest.mark.parametrize("impulse, edge", [((7.0, 0.0, 0.0), "toe"), ((0.0, 5.0, 0.0), "left"),
                                           ((7.0, 4.0, 0.0), "toe")])
def test_push_tips_without_and_recovers_with_invariance_control(mini_build, impulse, edge):
    from zmpguard.runtime.simulate_spatial import SpatialPush, simulate_spatial

    push = [SpatialPush(0.2, "chest", impulse)]
    off = simulate_spatial(mini_build, np.zeros(4), 2.5, push, law="off")
    on = simulate_spatial(mini_build, np.zeros(4), 2.5, push, law="nearest")
    assert off.summary["tipped"] and off.summary["tip_edge"] == edge and not off.summary["recovered"]
    assert off.summary["zmp_max_outside_support"] > 1e-3
    s = on.summary
    assert not s["tipped"] and s["recovered"], s
    # the ZMP stays in the polygon shrunk by the 5 mm margin (to the sampled-time rounding)
    assert s["zmp_max_outside_support"] <= -0.005 + 1e-6
    assert s["min_fz"] > 0 and s["relaxed_steps"] == 0
    assert on.zmp.shape == (len(on.t) - 1, 2) and on.support_polygon.shape == (4, 2)
    if impulse[0] and impulse[1]:
        # into the corner: toe and left edges active in the same steps
        assert np.sum(on.edges_active[:, [1, 2]].sum(axis=1) == 2) > 20


def test_friction_and_yaw_rows_bound_the_sole_wrench(mini_build):
    """A diagonal push with a tight friction coefficient and yaw allowance: the
    sole's tangential force and yaw moment stay within mu f_z and mu_yaw f_z."""
    from zmpguard.runtime.simulate_spatial import SpatialPush, simulate_spatial

    push = [SpatialPush(0.2, "chest", (5.0, 3.0, 0.0))]
    free = simulate_spatial(mini_build, np.zeros(4), 1.0, push, law="nearest", enabled=("contact",))
    mu = 0.5 * free.summary["max_friction_ratio"] / np.sqrt(2)
    tight = simulate_spatial(mini_build, np.zeros(4), 1.0, push, law="nearest", mu=mu, mu_yaw=0.01)
    w = tight.wrench
    assert np.all(np.abs(w[:, 0]) <= mu * w[:, 2] + 1e-3) and np.all(np.abs(w[:, 1]) <= mu * w[:, 2] + 1e-3)
    assert tight.summary["max_yaw_per_fz"] <= 0.01 + 1e-5
    assert tight.summary["active_fraction"]["friction"] > 0


@pytest.mark.slow
def test_talos3d_one_foot_demo(tmp_path):
    """The bundled 3-D humanoid: frontal and lateral pushes tip it without invariance
    control (over the toe and the outer edge) and not with it."""
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.spatial_demo import spatial_demo

    b = load_build("talos3d")
    runs = spatial_demo(b, tmp_path)
    for name, edge in (("one_foot_frontal", "toe"), ("one_foot_lateral", "left")):
        on, off = runs[name]["nearest"].summary, runs[name]["off"].summary
        assert off["tipped"] and off["tip_edge"] == edge
        assert on["recovered"] and not on["tipped"] and on["zmp_max_outside_support"] <= -0.005 + 1e-6
    assert (tmp_path / "one_foot_lateral_zmp_top.png").is_file()


@pytest.mark.mujoco
@pytest.mark.parametrize("impulse", [(9.0, 0.0, 0.0), (0.0, 6.0, 0.0)])
def test_mujoco_free_sole_rolls_without_and_stays_flat_with_invariance_control(mini_build, impulse):
    """MuJoCo, the sole on a free joint on a floor: the model agrees with the build,
    the sole's centre of pressure is the controller's ZMP at rest, and a push that
    makes the sole roll about an edge under nominal control leaves it flat with
    invariance control."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.simulate_spatial import SpatialPush
    from zmpguard.runtime.validate_spatial import LIFT_TOL, validate_spatial

    push = [SpatialPush(0.5, "chest", impulse)]
    off = validate_spatial(mini_build, np.zeros(4), 1.0, push, law="off")
    on = validate_spatial(mini_build, np.zeros(4), 2.0, push, law="nearest")
    assert max(on.model_check.values()) < 1e-8
    assert on.summary["cop_vs_zmp_before_push_mm"] < 0.01  # CoP = ZMP at rest (soft contact)
    assert off.summary["rolled"] and off.summary["max_lift_mm"] > 3 * LIFT_TOL * 1e3
    assert not on.summary["rolled"] and on.summary["recovered"], on.summary


@pytest.mark.mujoco
def test_sole_lift_is_the_corners_height_above_the_floor_as_mujoco_measures_it(mini_build):
    """The 3-D verdict's lift: the sole's bottom corners' heights above the floor equal MuJoCo's
    signed contact distances at the corners it finds in contact (a tilted, sunk sole), the others
    are above the floor; the verdicts read it as the planar validation does (rolled: a corner more
    than 0.5 mm above the floor at any time; recovered: flat at the end)."""
    mj = pytest.importorskip("mujoco")
    from zmpguard.runtime.contact.mjcf import FLOOR_GEOM, SOLE_GEOM
    from zmpguard.runtime.contact.validate import FLAT_LIFT
    from zmpguard.runtime.contact.validate_spatial import LIFT_TOL, sole_corner_heights, to_mjcf_spatial
    from zmpguard.runtime.studies.spatial_limits import verdict_of

    assert LIFT_TOL == FLAT_LIFT == 0.5e-3
    m = mj.MjModel.from_xml_string(to_mjcf_spatial(mini_build.description))
    d = mj.MjData(m)
    root = m.body(str(mini_build.description["links"][0]["name"])).id
    corners = np.array([[x, y, 0.0] for x, y in mini_build.manifest["support_polygon"]])
    for tilt, axis in ((0.004, (0.0, 1.0, 0.0)), (-0.006, (1.0, 0.0, 0.0)), (0.003, (0.6, 0.8, 0.0))):
        d.qpos[:] = 0.0
        d.qpos[2] = -2e-4  # pressed into the floor, then turned about a horizontal axis
        d.qpos[3:7] = [np.cos(tilt / 2), *(np.sin(tilt / 2) * np.asarray(axis))]
        mj.mj_forward(m, d)
        z = sole_corner_heights(d.xpos[root], d.xmat[root], corners)
        sole, floor = m.geom(SOLE_GEOM).id, m.geom(FLOOR_GEOM).id
        dist = [float(c.dist) for c in d.contact[:d.ncon] if {int(c.geom1), int(c.geom2)} == {sole, floor}]
        assert len(dist) == int((z < 0).sum()) >= 1
        assert np.allclose(sorted(dist), np.sort(z[z < 0]), atol=1e-12, rtol=0)
        assert z.max() > 0  # the raised corners: no contact there
    assert verdict_of({"recovered": True, "rolled": True}) and not verdict_of({"recovered": True, "rolled": True}, "flat")
    assert verdict_of({"recovered": True}, "flat") and not verdict_of({"recovered": False}, "flat")


def test_mjcf_spatial_sole_is_a_box_or_the_prism_over_a_convex_polygon():
    from zmpguard.runtime.errors import SimulationError
    from zmpguard.runtime.validate_spatial import to_mjcf_spatial

    tri = [[-0.1, -0.05], [0.1, -0.05], [0.0, 0.05]]
    d = parse_spatial({**MINI3D, "support": tri}).to_dict()
    assert 'mesh="sole_prism"' in to_mjcf_spatial(d)
    with pytest.raises(SimulationError, match="convex support polygon"):
        to_mjcf_spatial({**d, "support": tri[::-1]})  # clockwise
    box = to_mjcf_spatial(parse_spatial(MINI3D).to_dict())
    assert "freejoint" in box and 'type="box"' in box and "sole_prism" not in box


def test_cli_simulate_dispatches_a_spatial_robot(tmp_path):
    """`zmpguard simulate` on a spatial description runs the 3-D path; a scenario written
    for another robot's joints is one line, exit 2."""
    import yaml
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    path = tmp_path / "mini3d.yaml"
    path.write_text(yaml.safe_dump(MINI3D))
    bd = ["--build-dir", str(tmp_path / "builds")]
    r = CliRunner().invoke(main, ["simulate", str(path), "--scenario", "one_foot_lateral", *bd])
    assert r.exit_code == 2 and "the scenario is for talos3d" in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "builds").exists()  # refused before any build
    r = CliRunner().invoke(main, ["simulate", str(path), "--scenario", "nowhere", *bd])
    assert r.exit_code == 2 and "no 3-D scenario" in r.output


@pytest.mark.mujoco
@pytest.mark.slow
def test_talos3d_mujoco_free_sole():
    """The bundled humanoid on MuJoCo: both pushes roll the sole about an edge under
    nominal control; with invariance control it stays flat and recovers."""
    pytest.importorskip("mujoco")
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.spatial_demo import validate_spatial_scenario

    b = load_build("talos3d")
    for name in ("one_foot_frontal", "one_foot_lateral"):
        on = validate_spatial_scenario(b, name, "nearest").summary
        off = validate_spatial_scenario(b, name, "off").summary
        assert max(on["model_check"].values()) < 1e-8 and on["cop_vs_zmp_before_push_mm"] < 0.01
        assert off["rolled"] and not on["rolled"] and on["recovered"], (name, on, off)


@pytest.mark.slow
@pytest.mark.mujoco
def test_talos3d_mujoco_criterion_ignores_the_one_step_push_transient():
    """A 21 N s frontal torso push under law capture on MuJoCo: recovered, and the controller's
    flag rose for the one step after the 1 ms push force (its ZMP a fraction of a mm past the real
    corner as MuJoCo's contact takes the push) and not again: with the 5 ms dwell no failure is
    predicted (the raw flag alone predicted one at 0.202 s)."""
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.running.criterion import sustained_onset
    from zmpguard.runtime.spatial_demo import validate_spatial_scenario
    from zmpguard.runtime.studies.spatial_limits import scaled_push
    from zmpguard.runtime.studies.spatial_demo import as_spatial_scenario

    b = load_build("talos3d")
    sc = scaled_push(as_spatial_scenario("one_foot_frontal", b).with_law("capture"), 0, 21.0)
    run = validate_spatial_scenario(b, sc)
    s, flag = run.summary, run.criterion["fail"] > 0.5
    assert s["recovered"] and not s["tipped"] and s["predicted_failure_at"] is None, s
    up = np.flatnonzero(flag)
    assert 1 <= len(up) <= 2 and abs(run.t[up[0]] - 0.202) < 0.0015
    assert sustained_onset(run.t[:len(flag)], flag, sc.dt, 0.0) == pytest.approx(run.t[up[0]])


def test_paper_switching_keeps_the_zmp_inside_with_its_sampled_overshoot(mini_build):
    """Law (12) exactly (paper switching): the ZMP overshoots the margin by about
    |p'| dt at a corner but stays inside the real polygon, and the robot recovers."""
    from zmpguard.runtime.simulate_spatial import SpatialPush, simulate_spatial

    push = [SpatialPush(0.2, "chest", (7.0, 4.0, 0.0))]
    r = simulate_spatial(mini_build, np.zeros(4), 2.5, push, law="nearest", switching="paper")
    s = r.summary
    assert s["recovered"] and not s["tipped"]
    assert -0.005 < s["zmp_max_outside_support"] < -0.003  # past the 5 mm margin, inside the sole


def test_every_law_runs_on_a_spatial_build(mini_build):
    """Every law of the planar controller has its 3-D form (min-norm and capture included): a
    short unpushed run holds the posture under each."""
    from zmpguard.runtime.params import LAWS
    from zmpguard.runtime.simulate_spatial import simulate_spatial

    for law in LAWS:
        s = simulate_spatial(mini_build, np.zeros(4), 0.2, (), law=law).summary
        assert s["recovered"] and s["law"] == law and s["predicted_failure_at"] is None, s


@pytest.mark.heavy
def test_an_unloaded_sole_takes_nominal_control_with_the_contact_row_dropped(mini_model):
    """The model's sole unloaded (f_z < 0: the hip's rate swings the torso round, its centripetal
    acceleration exceeds g): the welded-sole model no longer holds, so with the contact condition on
    no wrench row is imposed, ``singular`` is raised and the jerk is the nominal one (the contact row's
    deadbeat recovery from f_z << 0 asked for an unbounded jerk; an upward push on IHMC's Alexander on
    MuJoCo, docs/robustness.md)."""
    from zmpguard.codegen.control_spatial import spatial_controller_function

    m = mini_model
    n = m.n
    ctrl = spatial_controller_function(m)
    lay = spatial_log_layout(n, 4)
    p = pack_spatial_params(spatial_params(n, enabled=("contact", "friction"), f_min=10.0, mu=0.8),
                            MINI3D["support"], 0.005)
    # leaning (the contact row's gradient is not zero there), the hip turning at 10 rad/s
    q, qd = np.array([0.0, -0.3, 0.0, 0.6]), np.array([0.0, 0.0, 0.0, 10.0])
    tau = np.ravel(np.array(m.inverse_dynamics(q, np.zeros(n), np.zeros(n))))
    fz = float(np.ravel(np.array(m.ground_wrench(q, qd, m.forward_dynamics(q, qd, tau))))[2])
    assert fz < -10.0  # N: the model's sole would have to pull (before the fix the contact row acted here)
    des = np.concatenate([np.zeros(n), np.zeros(3 * n)])
    _v, u, log = (np.ravel(np.array(x)) for x in ctrl(np.concatenate([q, qd, tau]), des, p))
    L = split(log, lay)
    assert L["singular"][0] == 1.0 and not np.any(L["act"][:4])
    assert np.array_equal(L["u"], L["u_nom"]) and np.array_equal(u, L["u_nom"])
    assert np.abs(L["u_nom"]).max() > 1.0  # the nominal jerk itself is not zero


#: the start posture ``zmpguard scenario init`` writes for the 3-D Alexander (CoM over mid-foot)
ALEXANDER_POSTURE = {"LEFT_ANKLE_X": 0.180984, "LEFT_ANKLE_Y": -0.106196, "LEFT_KNEE_Y": 0.05, "LEFT_HIP_Y": 0.011362,
                     "LEFT_HIP_Z": -0.042802, "LEFT_HIP_X": -0.038961, "SPINE_Z": -0.000443, "RIGHT_HIP_X": 0.045485,
                     "RIGHT_HIP_Z": 0.011615, "RIGHT_HIP_Y": -0.022382, "RIGHT_KNEE_Y": 0.05,
                     "RIGHT_ANKLE_Y": -0.000345, "RIGHT_ANKLE_X": 0.000343}


@pytest.mark.slow
@pytest.mark.mujoco
@pytest.mark.build
def test_an_upward_torso_push_on_alexander_is_recovered_beyond_nominal_control(build_root):
    """IHMC's Alexander (example-robot-data, 3-D about LEFT_FOOT, the foot mesh's bounding rectangle as the
    sole), pushed straight up at TORSO_LINK on MuJoCo: the robot leaves the floor, the welded-sole model's
    f_z goes negative, and with the contact row kept there invariance control recovered less than nominal
    control (bisected: 11.0 against 13.2 N s). With the row dropped on an unloaded sole it recovers every
    push to 19 N s, nominal control none above 13 N s. Cold-compiles Alexander (3-20 min, with the load)."""
    pytest.importorskip("mujoco")
    from helpers import robots_dir
    from zmpguard.codegen.urdf_spatial import import_urdf_spatial
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.scenario import load_scenario_for
    from zmpguard.runtime.studies.spatial_limits import spatial_push_sweep

    path = robots_dir() / "alexander_description/urdf/alexander_v1.lowerBodyOnly.urdf"
    rect = [(-0.051224, -0.044258), (0.149203, -0.044258), (0.149203, 0.044258), (-0.051224, 0.044258)]
    b = load_build(import_urdf_spatial(path, "LEFT_FOOT", support=rect).description, build_root=build_root)
    sc = load_scenario_for(b, {"name": "alexander_up", "model": "spatial", "robot": "Alexander", "duration": 3.0,
                               "posture": ALEXANDER_POSTURE, "controller": {"law": "nearest"},
                               "constraints": {"margin": 0.005, "enabled": ["contact", "friction"], "f_min": 10.0},
                               "pushes": [{"t": 0.5, "point": "TORSO_LINK", "impulse": [0.0, 0.0, 20.0]}]})
    # a sweep, not a bisection: above 19 N s the corrective law's success set is not an interval (a 1 N s
    # sweep from 8 to 30 N s: every push to 19 recovered, 20-22 not, 23-24 again, ...; nominal to 13 N s)
    inv = spatial_push_sweep(b, sc, [10.0, 13.0, 16.0, 19.0], "nearest", engine="mujoco")
    nom = spatial_push_sweep(b, sc, [13.0, 16.0], "off", engine="mujoco")
    assert all(r["recovered"] for r in inv), inv
    assert [r["recovered"] for r in nom] == [True, False], nom
