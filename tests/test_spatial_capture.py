"""The capture law, the failure criterion, min-norm and the lexicographic relaxation in 3-D
(issue 27).

Every derived quantity against something independent: the capture point and the centroidal
angular momentum against Pinocchio's ``computeCentroidalMomentum`` on the full Talos URDF; the
capture condition's rates, which the controller forms by the chain rule through the ground wrench
and the momentum, against CasADi AD of the capture point written directly from the kinematics;
min-norm's jerk against its closed form; the lexicographic relaxation's level 1 held on a real
conflict; and the law and the criterion in closed loop on the small 3-D robot (mini3d)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from helpers import MINI3D, TALOS, SoleHeldReference, random_states
from helpers import robots_dir as _robots_dir
from zmpguard.codegen import build_model
from zmpguard.codegen.spatial_description import parse_spatial
from zmpguard.runtime.params import ControllerParams, split, triple_pole_gains
from zmpguard.runtime.spatial import pack_spatial_params, polygon_edges, spatial_log_layout

FOOT = [(-0.1, -0.065), (0.11, -0.065), (0.11, 0.065), (-0.1, 0.065)]
#: talos3d's locked joints (its bundled description)
TALOS_LOCK = {"head_1_joint": 0.0, "head_2_joint": 0.0, "gripper_left_joint": 0.0, "gripper_right_joint": 0.0,
              "arm_left_5_joint": 0.0, "arm_left_6_joint": 0.0, "arm_left_7_joint": 0.0,
              "arm_right_5_joint": 0.0, "arm_right_6_joint": 0.0, "arm_right_7_joint": 0.0}


@pytest.fixture(scope="module")
def mini():
    from zmpguard.codegen.control_spatial import spatial_controller_function

    model = build_model(parse_spatial(MINI3D))
    return model, spatial_controller_function(model)


def _params(n: int, law: str, **kw) -> ControllerParams:
    KP, KD, KA = triple_pole_gains(7.0, n)
    return ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1.0, y_u=1.0, dt=1e-3, law=law, **kw)


@pytest.mark.heavy
def test_capture_point_and_centroidal_momentum_match_pinocchio():
    """Talos (example-robot-data), 22 joints, the sole held still: the CoM, the linear momentum
    and the angular momentum about the CoM of the build's capture function against Pinocchio's
    centroidal momentum, and the capture point c_xy + c'_xy / sqrt(g / c_z) from them."""
    from zmpguard.codegen.capture import spatial_capture_functions
    from zmpguard.codegen.urdf_spatial import import_urdf_spatial

    path = _robots_dir() / TALOS
    res = import_urdf_spatial(path, "left_sole_link", support=FOOT, lock=TALOS_LOCK)
    desc = res.description
    model = build_model(desc)
    cap = spatial_capture_functions(model)["capture_point"]
    ref = SoleHeldReference(path.read_text(), res.provenance["stance_link"], res.provenance["ground_z"],
                            desc.joint_names, res.locked)
    m, g = desc.total_mass, desc.gravity
    worst = 0.0
    for q, qd, qdd in random_states(desc.n_dof, 5, 3):
        r = ref.evaluate(q, qd, qdd)
        c = np.asarray(model.com(q)).ravel()
        assert np.allclose(c, r["com"], atol=1e-12)
        xi, om, L = (np.asarray(x).ravel() for x in cap(q, qd))
        assert np.abs(L).max() > 1.0  # a real test: the limbs carry momentum
        err_L = np.abs(L - r["angular_momentum"]).max() / (1 + np.abs(r["angular_momentum"]).max())
        om_ref = np.sqrt(g / r["com"][2])
        xi_ref = r["com"][:2] + r["momentum"][:2] / (m * om_ref)
        worst = max(worst, err_L, float(np.abs(xi - xi_ref).max()), abs(float(om[0]) - om_ref))
    assert worst < 1e-10, worst


def _direct_capture(model, lam: float, alpha: float):
    """``Y = xi_a + xi_a'/lam`` and its rate ``Y' = G u + k``, written from the kinematics and
    differentiated by CasADi AD directly (no wrench, no momentum matrix): the reference."""
    from zmpguard.codegen.spatial import _forward

    desc = model.description
    s = model.sym
    q, qd, qdd, u = s["q"], s["qd"], s["qdd"], s["u"]
    n = model.n
    kin = _forward(desc, q, qd, ca.SX.zeros(n))
    m = desc.total_mass
    c = sum((lk.mass * kin.com[i] for i, lk in enumerate(desc.links)), ca.SX.zeros(3)) / m
    cd = ca.jtimes(c, q, qd)
    L = ca.SX.zeros(3)
    for i, lk in enumerate(desc.links):
        ci = kin.com[i]
        L += ca.mtimes(kin.inertia[i], kin.omega[i]) + lk.mass * ca.cross(ci - c, ca.jtimes(ci, q, qd))
    om = ca.sqrt(desc.gravity / c[2])
    xi_a = c[:2] + cd[:2] / om + alpha * ca.vertcat(L[1], -L[0]) / (m * c[2] * om)
    x, xdot = ca.vertcat(q, qd, qdd), ca.vertcat(qd, qdd, u)
    Y = xi_a + ca.jtimes(xi_a, ca.vertcat(q, qd), ca.vertcat(qd, qdd)) / lam
    Yd = ca.jtimes(Y, x, xdot)
    G = ca.jacobian(Yd, u)
    k = ca.substitute(Yd - ca.mtimes(G, u), u, ca.SX.zeros(n))
    return ca.Function("direct", [q, qd, qdd], [Y, G, k, L])


def test_capture_rates_through_the_wrench_equal_direct_ad(mini):
    """The controller's capture condition (the momentum from the wrench's q''-gradient, its rates
    from the wrench by Newton-Euler, AD through them) against AD of the capture point written
    directly from the link kinematics: Y, G and k to rounding, on random states."""
    from zmpguard.codegen.capture import spatial_capture_of_momentum
    from zmpguard.codegen.control_spatial import _wrench_rates

    model, _ = mini
    desc = model.description
    lam, alpha = 20.0, 0.7
    ref = _direct_capture(model, lam, alpha)
    wr = _wrench_rates(model)
    cap = spatial_capture_of_momentum(desc.total_mass, desc.gravity)
    rng = np.random.default_rng(5)
    n = model.n
    for _ in range(20):
        q, qd, qdd = rng.uniform(-0.3, 0.3, n), rng.uniform(-2, 2, n), rng.uniform(-20, 20, n)
        o = dict(zip(wr.name_out(), wr(q, qd, qdd, np.zeros(n), np.zeros(6))))
        C = dict(zip(cap.name_out(), cap(o["com"], ca.mtimes(o["Gw"], qd), o["w"], o["w_dot0"], lam, alpha)))
        Y, G, k, L = (np.asarray(x) for x in ref(q, qd, qdd))
        GY = np.asarray(C["J_w"]) @ np.asarray(o["Gw"])
        assert np.allclose(np.asarray(C["Y"]).ravel(), Y.ravel(), atol=1e-12, rtol=1e-12)
        assert np.allclose(GY, G, atol=1e-11, rtol=1e-12)
        assert np.allclose(np.asarray(C["k"]).ravel(), k.ravel(), atol=1e-10, rtol=1e-11)
        assert np.allclose(np.asarray(C["L"]).ravel(), L.ravel(), atol=1e-12)
        assert np.abs(G).max() > 1e-3 and np.abs(L).max() > 0.1


def test_min_norm_is_the_least_norm_jerk_holding_the_edge(mini):
    """min-norm (14) at a state where one edge switches on: u is the least-norm jerk that puts
    the ZMP on that edge at the next sample, u = g c / (g . g) with g = a e_i,
    c = -(e_i . p - d_i)/dt + e_i . b (closed form); elsewhere it is nearest's u_nom."""
    model, ctrl = mini
    n = model.n
    desc = model.description
    p = pack_spatial_params(_params(n, "min-norm"), desc.support, 0.005)
    E, d = polygon_edges(desc.support, 0.005)
    lay = spatial_log_layout(n, len(d))
    rng = np.random.default_rng(7)
    seen = 0
    for _ in range(200):
        q, qd = rng.uniform(-0.05, 0.05, n), rng.uniform(-1, 1, n)
        tau = np.asarray(model.inverse_dynamics(q, np.zeros(n), np.zeros(n))).ravel() + rng.uniform(-30, 30, n)
        xp = np.concatenate([q, qd, tau])
        v, u, log = (np.asarray(x).ravel() for x in ctrl(xp, np.zeros(4 * n), p))
        L = split(log, lay)
        qdd = np.asarray(model.forward_dynamics(q, qd, tau)).ravel()
        a, b = (np.asarray(x) for x in model.zmp_gradients(q, qd, qdd))
        pz = np.asarray(model.zmp(q, qd, qdd)).ravel()
        y = E @ pz - d
        rate_nom = E @ (a.T @ L["u_nom"] - b.ravel())
        on = y + 1e-3 * rate_nom >= 0
        if on.sum() != 1:
            continue
        i = int(np.flatnonzero(on)[0])
        g = a @ E[i]
        c = -y[i] / 1e-3 + E[i] @ b.ravel()
        u_ref = g * c / (g @ g)
        # the other edges must not bind at the closed form (a single-edge case)
        if np.any(np.delete(y + 1e-3 * (E @ (a.T @ u_ref - b.ravel())), i) > 0):
            continue
        seen += 1
        assert np.allclose(u, u_ref, rtol=1e-9, atol=1e-9 * (1 + np.abs(u_ref).max()))
        assert L["edges"][i] == 1
    assert seen >= 10


@pytest.fixture(scope="module")
def mini_build(build_root):
    from zmpguard.runtime.loading.library import load_build

    return load_build(MINI3D, build_root=build_root)


@pytest.mark.parametrize("impulse, edge", [((12.0, 0.0, 0.0), "toe"), ((0.0, 8.0, 0.0), "left")])
def test_capture_law_recovers_what_the_greedy_law_cannot_and_the_criterion_warns(mini_build, impulse, edge):
    """mini3d at the chest: a push that law nearest cannot recover (the ZMP is held at the edge
    while the CoM falls over it) is recovered by law capture, which swings the torso (the hip's
    momentum) to keep the capture point inside; the failure criterion predicts nearest's fall
    long before its ZMP leaves the sole, and raises nothing under capture."""
    from zmpguard.runtime.running.criterion import spatial_criterion_terms
    from zmpguard.runtime.running.simulate_spatial import SpatialPush, simulate_spatial

    push = [SpatialPush(0.2, "chest", impulse)]
    runs = [simulate_spatial(mini_build, np.zeros(4), 3.0, push, law=law) for law in ("nearest", "capture")]
    for res in runs:  # the runtime's two parts of the criterion are the compiled flag, step for step
        fm, fz = res.scenario.criterion_settings()
        ex, other = spatial_criterion_terms(res.xi_f, res.zmp, res.wrench[:, 2], res.clearance, res.support_polygon,
                                            res.margin, fz)
        np.testing.assert_array_equal((ex > fm) | other, res.fail > 0.5)
        assert res.fail.any() == (res.law == "nearest")
    near, cap = (res.summary for res in runs)
    assert not near["recovered"] and near["tip_edge"] == edge
    # the balance part warns first (the posture term follows the fall: the error grows with it)
    assert near["predicted_fall_at"] == near["predicted_failure_at"] < (near["predicted_posture_at"] or np.inf)
    assert near["predicted_failure_at"] is not None and near["predicted_failure_at"] < near["tip_at"] - 0.5
    assert cap["recovered"] and cap["predicted_failure_at"] is None, cap
    assert cap["zmp_max_outside_support"] <= -0.005 + 1e-4  # the sampled-time guarantee (0.1 mm)
    assert cap["min_body_z"] > 0


def test_lexicographic_relaxation_keeps_the_zmp_when_a_speed_limit_must_give_way(mini_build):
    """A push that throws the joints past a tight speed limit (0.05 rad/s): the speed rows and the
    ZMP rows cannot both hold, the QP is infeasible, and the strictly lexicographic relaxation gives
    way at level 2 (the joint limits) only (phase 2): the ZMP stays in its admissible polygon."""
    from zmpguard.runtime.running.simulate_spatial import SpatialPush, simulate_spatial

    n = mini_build.n
    cp = _params(n, "nearest", enabled=("contact", "friction", "velocity"), f_min=10.0, mu=0.8,
                 qd_max=np.full(n, 0.05))
    r = simulate_spatial(mini_build, np.zeros(n), 1.0, [SpatialPush(0.2, "chest", (9.0, 0.0, 0.0))], params=cp)
    s = r.summary
    assert s["relaxed_steps"] > 50
    assert set(np.unique(r.infeasible[r.infeasible > 0])) == {2.0}  # level 2 gave way, nothing above it
    assert s["zmp_max_outside_support"] <= -0.005 + 1e-6 and not s["tipped"]


def test_spatial_scenario_capture_block(mini_build):
    """A 3-D scenario's controller.capture block: its gains reach the packed parameters, its
    weights are W under law capture (and only then), the criterion's ZMP part is the real sole;
    an unknown key is one line naming the field."""
    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.setup.scenario_spatial import load_spatial_scenario

    raw = {"name": "cap", "model": "spatial", "posture": {}, "duration": 1.0,
           "controller": {"law": "capture", "weights": {"hip_pitch": 3.0},
                          "capture": {"inset": 0.03, "alpha": 0.25, "fail_margin": 0.04, "weights": {"hip_pitch": 2.0}}},
           "constraints": {"margin": 0.004}}
    sc = load_spatial_scenario(raw, mini_build)
    assert load_spatial_scenario(sc.to_dict(), mini_build) == sc
    cp = sc.controller_params(mini_build.joint_names, mini_build.description)
    j = mini_build.joint_names.index("hip_pitch")
    assert (cp.cp_inset, cp.cp_alpha, cp.fail_margin) == (0.03, 0.25, 0.04) and cp.w[j] == 2.0
    assert cp.fail_zmp == pytest.approx(0.004 + 1e-4)
    assert sc.with_law("weighted").controller_params(mini_build.joint_names).w[j] == 3.0
    bad = {**raw, "controller": {"law": "capture", "capture": {"insett": 0.1}}}
    with pytest.raises(ScenarioError, match="controller.capture"):
        load_spatial_scenario(bad, mini_build)


@pytest.fixture(scope="module")
def mini_scenario(mini_build):
    from zmpguard.runtime.setup.scenario_spatial import load_spatial_scenario

    return load_spatial_scenario({"name": "mini", "model": "spatial", "posture": {}, "duration": 2.0,
                                  "pushes": [{"t": 0.2, "point": "chest", "impulse": [5.0, 0.0, 0.0]}]}, mini_build)


def test_spatial_studies_agree_with_each_other_and_any_executor(mini_build, mini_scenario):
    """3-D studies on mini3d: the margin map's bisection is the push limit's (same number along
    the same horizontal direction); the Monte Carlo is the same on any executor and its verdicts
    are the runs' own; the failure study's confusion is over the same records."""
    from concurrent.futures import ThreadPoolExecutor

    from zmpguard.runtime.studies.spatial_limits import spatial_push_limit
    from zmpguard.runtime.studies.spatial_studies import (spatial_failure_study, spatial_margin_map,
                                                          spatial_monte_carlo, spatial_probe)
    from zmpguard.runtime.studies.spatial_demo import run_spatial_scenario

    b, sc = mini_build, mini_scenario
    mm = spatial_margin_map(b, sc, n_directions=4, laws=["nearest"], tol=0.5, hi=30)
    lim = spatial_push_limit(b, sc, "nearest", hi=30, tol=0.5)  # the scenario's push points along +x: azimuth 0
    assert mm.limit("chest", 0.0, 0.2, "nearest") == lim.limit and 8 < lim.limit < 14
    assert mm.limit("chest", 90.0, 0.2, "nearest") < lim.limit  # the sole is narrower than long
    serial = spatial_monte_carlo(b, sc, 6, seed=4, laws=["nearest", "capture"])
    with ThreadPoolExecutor(2) as ex:
        threads = spatial_monte_carlo(b, sc, 6, seed=4, laws=["nearest", "capture"], executor=ex, workers=2)
    assert serial.records == threads.records and len(serial.records) == 12
    r = serial.records[0]
    one = run_spatial_scenario(b, spatial_probe(sc.with_law(r["law"]), r["point"], r["direction_deg"], r["impulse"],
                                                r["time"])).summary
    assert one["recovered"] == r["recovered"] and one["predicted_failure_at"] == r["predicted_at"]
    st = spatial_failure_study(b, sc, 6, law="nearest", mc=serial)
    c = st.confusion()
    assert c["tp"] + c["fp"] + c["fn"] + c["tn"] == 6 and len(st.sweep()) > 10


def test_push_sweep_records_the_runs_own_verdicts_and_brackets_the_limit(mini_build, mini_scenario):
    """spatial_push_sweep on mini3d's own plant: each record is that run's own summary, the
    bisected limit lies between the sweep's last recovered and first failed magnitude, and the
    figure draws one line per sweep on each of its two axes (axes given are drawn on)."""
    from matplotlib.figure import Figure

    from zmpguard.runtime.studies.spatial_demo import run_spatial_scenario
    from zmpguard.runtime.studies.spatial_limits import scaled_push, spatial_push_limit, spatial_push_sweep
    from zmpguard.runtime.views.spatial_plots import plot_push_sweep

    recs = spatial_push_sweep(mini_build, mini_scenario, [6.0, 10.0, 16.0], "nearest", engine="own")
    assert [r["magnitude"] for r in recs] == [6.0, 10.0, 16.0] and recs[0]["recovered"] and not recs[-1]["recovered"]
    s = run_spatial_scenario(mini_build, scaled_push(mini_scenario.with_law("nearest"), 0, 16.0)).summary
    assert recs[-1]["final_posture_error"] == s["final_posture_error"] and recs[-1]["max_lift_mm"] is None
    lim = spatial_push_limit(mini_build, mini_scenario, "nearest", hi=30, tol=0.5).limit
    ok = [r["magnitude"] for r in recs if r["recovered"]]
    assert max(ok) <= lim + 0.5 and lim < min(r["magnitude"] for r in recs if not r["recovered"])
    axes = Figure().subplots(2, 1)
    fig = plot_push_sweep({"nearest": recs, "again": recs}, axes=axes)
    assert fig is axes[0].figure and all(len(ax.lines) == 2 * 3 + 1 for ax in axes)


@pytest.mark.mujoco
def test_failure_study_on_mujoco_reads_the_controllers_own_criterion(mini_build, mini_scenario):
    """The 3-D Monte Carlo with ``engine="mujoco"`` (the sole free): each record's verdict and
    prediction are that MuJoCo run's own summary, and the criterion recomputed from the
    controller's logged terms at the scenario's margin, dwells and posture rate is the summary's
    prediction (the margin sweep is the criterion the runs report); the flag's dwell of 0 never
    predicts later than its 5 ms dwell."""
    from zmpguard.runtime.running.criterion import CP_DWELL, FAIL_DWELL
    from zmpguard.runtime.studies.failure import MARGIN_GRID
    from zmpguard.runtime.studies.spatial_demo import validate_spatial_scenario
    from zmpguard.runtime.studies.spatial_studies import spatial_failure_study, spatial_probe

    b, sc = mini_build, mini_scenario.with_law("nearest")
    dist = {"points": {"chest": 1.0}, "impulse": {"uniform": [2.0, 14.0]}}
    st = spatial_failure_study(b, sc, 3, seed=2, distribution=dist, law="nearest", engine="mujoco")
    margin = sc.controller_params(b.joint_names).fail_margin
    k = int(np.argmin(np.abs(np.asarray(MARGIN_GRID) - margin)))
    assert abs(MARGIN_GRID[k] - margin) < 1e-12 and len(st.records) == 3
    for r in st.records:
        one = validate_spatial_scenario(b, spatial_probe(sc, r["point"], r["direction_deg"], r["impulse"],
                                                         r["time"])).summary
        assert r["engine"] == "mujoco" and one["recovered"] == r["recovered"]
        assert one["predicted_failure_at"] == r["predicted_at"] == r["over"][k]
        # the capture point's own dwell and the posture term's rate at their defaults are the summary's rule
        assert r["over_cp_dwell"][f"{1e3 * CP_DWELL:g}"][k] == one["predicted_fall_at"]  # MuJoCo: CP_DWELL
        assert r["posture_at"][f"{sc.omega:g}"] == one["predicted_posture_at"]  # the nominal's pole
        if r["over_dwell"]["0"][k] is not None:  # every term held alike: the flag's dwell sweep
            fl = r["over_dwell"][f"{1e3 * FAIL_DWELL:g}"][k]
            assert fl is None or r["over_dwell"]["0"][k] <= fl
    assert {r["recovered"] for r in st.records} == {True, False}  # both outcomes drawn


def test_study_runs_stop_after_their_verdict_bit_for_bit(mini_build, mini_scenario):
    """closed_loop's stop hook ends a run at a stretch boundary with the full run's prefix, bit
    for bit; a study's own-plant run of a failing push stops STOP_AFTER_FAILURE s after it tipped
    with the full run's verdict, tipping time and prediction; stop_after_failure ends it exactly there."""
    from zmpguard.runtime.running.simulate import closed_loop
    from zmpguard.runtime.studies import spatial_studies as S
    from zmpguard.runtime.studies.spatial_demo import run_spatial_scenario

    b = mini_build
    sc = S.spatial_probe(mini_scenario.with_law("nearest"), "chest", 0.0, 16.0, 0.2)
    full = closed_loop(b, sc)
    part = closed_loop(b, sc, chunk=100, stop=lambda k, lg: k >= 700)
    assert part.t.shape == (701,) and part.diverged_at is None
    np.testing.assert_array_equal(part.xp, full.xp[:, :701])
    for name, arr in part.log.items():
        np.testing.assert_array_equal(arr, full.log[name][:, :700])
    whole = run_spatial_scenario(b, sc).summary
    short = S._run(b, sc)
    s = short.summary
    assert not whole["recovered"] and not s["recovered"] and s["tip_at"] == whole["tip_at"]
    assert s["predicted_failure_at"] == whole["predicted_failure_at"] is not None
    # mini3d's welded plant diverges 14 ms after this tip, before the grace: the stopped run ends
    # there too; the rule itself: up STOP_AFTER_FAILURE s after the first step off the polygon
    assert short.t[-1] == full.t[-1] and full.diverged_at is not None
    k_tip = int(round(s["tip_at"] / sc.dt))
    soon = closed_loop(b, sc, stop_after_failure=5 * sc.dt)  # 5 steps: before the divergence
    assert soon.stopped_at == pytest.approx((k_tip + 5) * sc.dt) and soon.diverged_at is None
    np.testing.assert_array_equal(soon.xp, full.xp[:, :k_tip + 6])


@pytest.mark.mujoco
def test_mujoco_sole_of_a_trapezoid_is_the_prism_over_it(mini_build):
    """A support polygon that is no axis-aligned rectangle (g1's trapezoid) becomes the prism over
    it: MuJoCo's contacts with the floor sit at its four bottom corners; the rectangle stays the
    box; a polygon that is not convex and counter-clockwise is one line."""
    import mujoco

    from zmpguard.runtime.contact.validate_spatial import to_mjcf_spatial
    from zmpguard.runtime.errors import SimulationError

    trap = [[-0.05, -0.025], [0.12, -0.03], [0.12, 0.03], [-0.05, 0.025]]
    desc = {**mini_build.description, "links": [mini_build.description["links"][0]], "support": trap}
    xml = to_mjcf_spatial(desc)
    assert 'type="mesh"' in xml
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    for _ in range(400):
        mujoco.mj_step(m, d)
    pts = sorted((round(float(d.contact[i].pos[0]), 3), round(float(d.contact[i].pos[1]), 3)) for i in range(d.ncon))
    assert d.ncon == 4 and np.allclose(pts, sorted(map(tuple, trap)), atol=1e-3)
    assert 'type="box"' in to_mjcf_spatial(mini_build.description)
    with pytest.raises(SimulationError, match="convex support polygon"):
        to_mjcf_spatial({**desc, "support": [trap[0], trap[2], trap[1], trap[3]]})


def test_per_edge_margins_reach_the_controller_and_its_criterion(mini_build):
    """``constraints.margin_ratio``: edge i keeps max(margin, ratio D_i), D_i its distance from the
    polygon's centroid (closed form on mini3d's rectangle); the generated controller holds the ZMP inside
    that polygon (a push that takes it to the toe stops at the toe's own bound, not the uniform
    one), and the runtime's criterion terms at those margins are the compiled flag step for step."""
    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.running.criterion import spatial_criterion_terms
    from zmpguard.runtime.setup.scenario_spatial import load_spatial_scenario
    from zmpguard.runtime.spatial import polygon_centroid, polygon_edges, scaled_margins
    from zmpguard.runtime.studies.spatial_demo import run_spatial_scenario

    raw = {"name": "edges", "model": "spatial", "posture": {}, "duration": 1.0,
           "constraints": {"margin": 0.005, "margin_ratio": 0.2},
           "pushes": [{"t": 0.2, "point": "chest", "impulse": [7.0, 0.0, 0.0]}]}
    sc = load_spatial_scenario(raw, mini_build)
    assert load_spatial_scenario(sc.to_dict(), mini_build) == sc
    poly = np.asarray(mini_build.manifest["support_polygon"], float)
    # the rectangle x in [-0.1, 0.11], y in [-0.065, 0.065]: centroid (0.005, 0); edges in order
    # y = -0.065, x = 0.11, y = 0.065, x = -0.1, at 0.065, 0.105, 0.065, 0.105 from it
    np.testing.assert_allclose(polygon_centroid(poly), [0.005, 0.0], atol=1e-12)
    np.testing.assert_allclose(polygon_centroid([[0, 0], [3, 0], [0, 3]]), [1.0, 1.0], atol=1e-12)  # a triangle
    np.testing.assert_allclose(sc.edge_margin(poly), [0.013, 0.021, 0.013, 0.021], atol=1e-12)
    np.testing.assert_allclose(scaled_margins(poly, 0.015, 0.2), [0.015, 0.021, 0.015, 0.021], atol=1e-12)
    runs = {}
    for ratio in (0.0, 0.2):
        import dataclasses

        s2 = dataclasses.replace(sc, margin_ratio=ratio).with_law("nearest")
        res = run_spatial_scenario(mini_build, s2)
        E, d = polygon_edges(poly, s2.edge_margin(poly))
        out = (res.zmp @ E.T - d).max(axis=0)
        assert np.all(out <= 1e-4), out  # the sampled-time guarantee at each edge's own margin
        fm, fz = s2.criterion_settings()
        ex, other = spatial_criterion_terms(res.xi_f, res.zmp, res.wrench[:, 2], res.clearance, poly,
                                            s2.edge_margin(poly), fz)
        np.testing.assert_array_equal((ex > fm) | other, res.fail > 0.5)
        runs[ratio] = res.zmp[:, 0].max()
    assert runs[0.0] == pytest.approx(0.11 - 0.005, abs=1e-3)  # at the toe's uniform bound
    assert runs[0.2] == pytest.approx(0.11 - 0.021, abs=1e-3)  # at its own, 16 mm further in
    with pytest.raises(ScenarioError, match="constraints.margin_ratio"):
        load_spatial_scenario({**raw, "constraints": {"margin_ratio": 1.5}}, mini_build)
    with pytest.raises(ValueError, match="one per polygon edge"):
        polygon_edges(poly, [0.01, 0.02])
