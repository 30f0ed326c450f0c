"""The 3-D C++/Pinocchio peer (zmpguard.bench.peer3d): its model file and parameter
block (fast), and the compiled peer's controller and plant step against a spatial
build's generated ones to 1e-9 (slow: the peer compiles in about a minute)."""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.bench.peer3d import MODEL_FORMAT3, model_data3d, peer3d_params, qp_constants
from zmpguard.codegen.spatial_description import parse_spatial
from zmpguard.runtime.errors import PeerUnavailableError

from helpers import MINI3D, spatial_params


def test_model_file_holds_the_description_in_description_order():
    d = parse_spatial(MINI3D)
    lines = model_data3d(d).strip().splitlines()
    assert lines[0] == MODEL_FORMAT3 and lines[1].split() == [str(len(d.links)), repr(d.gravity)]
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[2:]])
    assert rows.shape == (len(d.links), 21) and rows[0, 0] == -1
    names = [lk.name for lk in d.links]
    for row, lk in zip(rows[1:], d.links[1:]):
        j = lk.joint
        assert names[int(row[0])] == lk.parent
        assert np.array_equal(row[1:10], [*j.axis, *j.origin, *j.rpy])
        assert np.array_equal(row[10:20], [lk.mass, *lk.com, *lk.inertia]) and row[20] == j.K


def test_peer_params_by_name():
    from zmpguard.runtime.params import CONDITIONS, split
    from zmpguard.runtime.spatial import pack_spatial_params, spatial_param_layout

    n, V = 4, 4
    lay = spatial_param_layout(n, V)
    cp = spatial_params(n, "weighted", w=np.arange(1.0, 5.0), enabled=("friction", "torque"), f_min=7.0, mu=0.6,
                 tau_max=np.full(n, 55.0))
    p = pack_spatial_params(cp, MINI3D["support"], 0.004, 0.03, lay)
    blk = peer3d_params(p, lay, n, V)
    P = split(p, lay)
    assert blk.size == 9 * n + 3 * V + 24
    assert np.array_equal(blk[:4 * n], np.concatenate([P["KP"], P["KD"], P["KA"], P["w"]]))
    assert np.array_equal(blk[4 * n:4 * n + 5], [P[k][0] for k in ("law", "switching", "dt", "gamma", "sing_tol")])
    en = blk[4 * n + 5:4 * n + 11]
    assert list(en) == [P["enable"][CONDITIONS.index(c)] for c in ("contact", "friction", "position", "velocity",
                                                                   "torque", "input")] == [0, 1, 0, 0, 1, 0]
    assert blk[4 * n + 11] == 7.0 and blk[4 * n + 12] == 0.6
    o = 4 * n + 15
    assert np.array_equal(blk[o + 3 * n:o + 4 * n], np.full(n, 55.0))
    o += 5 * n
    assert np.array_equal(blk[o:o + 3 * V], np.concatenate([P["edge_n"], P["edge_d"]]))
    assert blk[o + 3 * V] == 0.03 and list(blk[-8:]) == qp_constants()


def test_peer3d_refuses_a_planar_description():
    from zmpguard.runtime.errors import DescriptionError

    with pytest.raises(DescriptionError, match="spatial description"):
        model_data3d("humanoid8")


def _peer(tmp_path, build):
    from zmpguard.bench.peer3d import PinocchioCppPeer3d, compile_peer3d

    try:
        exe, _rec = compile_peer3d()  # the default build root: compiled once, then cached
    except PeerUnavailableError as exc:
        pytest.skip(str(exc))
    return PinocchioCppPeer3d(exe, build.description, build.param_layout, tmp_path)


@pytest.mark.slow
def test_compiled_peer3d_matches_the_generated_controller_and_plant_on_mini3d(tmp_path, build_root):
    """Controller (v, u, every log entry) and plant step at states along pushed runs of
    mini3d, for the laws, switching rules and conditions the spatial controller builds,
    including corners (two edges), joint and motor limits and relaxation phases."""
    from zmpguard.bench.spatial_peer import check_peer3d
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.params import split
    from zmpguard.runtime.simulate_spatial import SpatialPush, simulate_spatial, spatial_inputs

    b = load_build(MINI3D, build_root=build_root)
    peer = _peer(tmp_path, b)
    n = b.n
    lim = dict(enabled=("contact", "friction", "position", "velocity", "torque", "input"), f_min=10.0, mu=0.8,
               q_lo=np.full(n, -0.04), q_hi=np.full(n, 0.04), qd_max=np.full(n, 0.3), tau_max=np.full(n, 30.0),
               v_max=np.full(n, 3e4))
    cases = {
        "nearest corner": (spatial_params(n, "nearest", enabled=("contact", "friction"), f_min=10.0, mu=0.8), (7.0, 4.0, 0.0)),
        "weighted lateral": (spatial_params(n, "weighted", w=np.array([1.0, 2.0, 0.5, 3.0]), enabled=("contact",),
                                     f_min=10.0), (0.0, 5.0, 0.0)),
        "paper switching": (spatial_params(n, "nearest", switching="paper", gamma=40.0, enabled=("contact", "friction"),
                                    f_min=10.0, mu=0.8), (7.0, 4.0, 0.0)),
        "limits, relaxed": (spatial_params(n, "nearest", **lim), (12.0, 5.0, 0.0)),
        "off": (spatial_params(n, "off"), (7.0, 0.0, 0.0)),
    }
    seen = {"qp": 0, "corner": 0, "relaxed": 0, "box": 0, "motor": 0}
    for label, (cp, imp) in cases.items():
        r = simulate_spatial(b, np.zeros(n), 0.8, [SpatialPush(0.2, "chest", imp)], params=cp)
        _x0, des, p, _ = spatial_inputs(b, np.zeros(n), params=cp)
        X = np.hstack([r.q, r.qd, r.tau])[150:700:3]
        c = check_peer3d(peer, b, X, des, p)
        assert c["worst"] <= 1e-9 and c["discrete_equal"], (label, c)
        S = peer.steps([(x, des) for x in X], p)
        L = split(S["log"].T, b.log_layout)
        seen["qp"] += int(np.sum(L["qp_steps"] > 0))
        seen["corner"] += int(np.sum(L["edges"].sum(axis=0) >= 2))
        seen["relaxed"] += int(np.sum(L["infeasible"] > 0))
        seen["box"] += int(np.sum(L["act"][4:6].sum(axis=0) > 0))
        seen["motor"] += int(np.sum(L["act"][6:8].sum(axis=0) > 0))
        if label == "off":
            assert np.all(L["qp_steps"] == 0)
    # the check covered the QP's cases: corners, joint-box and motor rows, relaxations
    assert all(v > 0 for v in seen.values()), seen


@pytest.mark.slow
def test_compiled_peer3d_on_talos3d_pushes(tmp_path):
    """The bundled humanoid's frontal and lateral pushes: per-step agreement to 1e-9,
    a 300-step closed loop from the push to 1e-9 in the state, and the timing call."""
    from zmpguard.bench.spatial_peer import check_peer3d
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.simulate_spatial import spatial_inputs
    from zmpguard.runtime.spatial_demo import run_spatial_scenario, spatial_posture, spatial_scenario

    b = load_build("talos3d")
    peer = _peer(tmp_path, b)
    for name in ("one_foot_frontal", "one_foot_lateral"):
        sc = spatial_scenario(name)
        _x0, des, p, _ = spatial_inputs(b, spatial_posture(b, sc["posture"]), margin=sc["margin"])
        r = run_spatial_scenario(b, name, "nearest")
        X = np.hstack([r.q, r.qd, r.tau])
        c = check_peer3d(peer, b, X[0:900:9], des, p)
        assert c["worst"] <= 1e-9 and c["discrete_equal"] and c["qp_states"] > 10, c
        Xp, _Lp = peer.run(X[200], np.tile(des[:, None], (1, 300)), p)
        Xg, _Lg = b.simulate(X[200], des, p, 300)
        assert np.max(np.abs(Xp - Xg)) < 1e-9
    T = peer.time(X[200], np.tile(des[:, None], (1, 50)), p, 2, [(X[0], des), (X[230], des)],
                  library=b.path / b.manifest["library"])
    assert len(T["closed_loop_step_us"]) == 2 and len(T["probes"]) == 2
    assert all(len(pr["generated_controller_us"]) == 2 for pr in T["probes"])
