"""The C++/Pinocchio benchmark peer: model file, parameters, key and toolchain
checks (fast), and the compiled peer against the compiled trajectory (slow: the
header-only Pinocchio compile takes minutes)."""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.bench import chain_description, tree_description
from zmpguard.bench.peer import (MODEL_FORMAT, PEER_HEADERS, Toolchain, model_data, peer_headers, peer_key,
                                 peer_params, peer_source)
from zmpguard.runtime.errors import PeerUnavailableError


def _parse(text: str) -> tuple[int, float, np.ndarray]:
    lines = text.strip().splitlines()
    assert lines[0] == MODEL_FORMAT
    nl, g = lines[1].split()
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[2:]])
    assert rows.shape == (int(nl), 11)
    return int(nl), float(g), rows


@pytest.mark.pinocchio
@pytest.mark.parametrize("desc", ["humanoid8", tree_description(5), chain_description(3)],
                         ids=["humanoid8", "tree5", "chain3"])
def test_model_file_matches_pinocchio_urdf_model(desc):
    """The peer's model file against Pinocchio's own URDF parser on the exported URDF:
    joint placements, axes, masses, CoMs and inertias (an independent reading)."""
    pin = pytest.importorskip("pinocchio")
    from zmpguard.codegen.description import load_description

    d = load_description(desc)
    nl, g, rows = _parse(model_data(d))
    assert nl == len(d.links) and g == d.gravity
    m = pin.buildModelFromXML(d.to_urdf())
    for i, lk in enumerate(d.links[1:], start=1):
        jid = m.getJointId(lk.joint.name)
        parent, axis, ox, oz, pitch, mass, cx, cz, iyy, ioff, K = rows[i]
        pl = m.jointPlacements[jid]
        assert np.allclose(pl.translation, [ox, 0.0, oz], atol=1e-12)
        c, s = np.cos(pitch), np.sin(pitch)
        assert np.allclose(pl.rotation, [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=1e-12)
        # the parent row is the parent link's joint (or the foot, the universe)
        pj = m.parents[jid]
        want_parent = 0 if pj == 0 else [k for k, l2 in enumerate(d.links) if l2.joint is not None
                                         and m.getJointId(l2.joint.name) == pj][0]
        assert int(parent) == want_parent
        assert axis == (1 if m.joints[jid].shortname() == "JointModelRY" else -1)
        Y = m.inertias[jid]
        assert Y.mass == pytest.approx(mass) and np.allclose(Y.lever, [cx, 0.0, cz])
        assert np.allclose(np.diag(Y.inertia), [ioff, iyy, ioff]) and K == lk.joint.K


def test_peer_params_by_name():
    from zmpguard.runtime.library import load_build

    b = load_build("single_joint")
    p = np.arange(sum(k for _, k in b.param_layout), dtype=float)
    out = peer_params(p, b.param_layout, b.n)
    off = {}
    k = 0
    for name, size in b.param_layout:
        off[name] = p[k:k + size]
        k += size
    want = np.concatenate([off[nm] for nm in ("KP", "KD", "KA", "w", "y_l", "y_u", "law", "switching", "dt",
                                               "gamma", "sing_tol")])
    assert np.array_equal(out, want) and out.size == 4 * b.n + 7


def test_peer_key_covers_source_compiler_and_headers():
    tc = Toolchain(("/usr/bin/c++",), "c++ 12", ("/inc", "/inc/eigen3"), "4.1.0", "3.4.1", "1_90")
    base = peer_key(tc)
    assert peer_key(tc) == base and len(base) == 64
    assert peer_key(tc, peer_source() + "\n// changed") != base
    assert peer_key(tc, headers={name: text + "\n// changed" for name, text in peer_headers().items()}) != base
    from zmpguard.bench.peer import PEER_FLAGS_NATIVE

    for change in ({"cxx_version": "c++ 13"}, {"pinocchio": "4.2.0"}, {"eigen": "3.4.0"}, {"boost": "1_89"},
                   {"flags": PEER_FLAGS_NATIVE}):
        assert peer_key(Toolchain(**{**tc.__dict__, **change})) != base, change


def test_the_peers_quoted_includes_are_the_shared_headers():
    """Each #include "..." of the two peers is one of PEER_HEADERS, which compile_peer writes
    beside the source and peer_key covers (and pyproject installs as package data)."""
    import fnmatch
    import re
    import tomllib
    from pathlib import Path

    from zmpguard.bench.peer3d import peer3d_source

    for src in (peer_source(), peer3d_source()):
        assert set(re.findall(r'^#include "([^"]+)"', src, re.M)) == set(PEER_HEADERS)
    assert set(peer_headers()) == set(PEER_HEADERS)
    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["zmpguard.bench.cpp"]
    assert all(any(fnmatch.fnmatch(name, pat) for pat in patterns) for name in PEER_HEADERS)


def test_missing_compiler_is_a_skip_with_a_fix(monkeypatch):
    from zmpguard.bench.peer import toolchain

    monkeypatch.setenv("CXX", "/nonexistent/c++")
    with pytest.raises(PeerUnavailableError, match="no C\\+\\+ compiler") as ei:
        toolchain()
    assert "CXX" in ei.value.fix


def test_missing_headers_is_a_skip_with_a_fix(monkeypatch, tmp_path):
    from zmpguard.bench.peer import toolchain

    (tmp_path / "include" / "pinocchio").mkdir(parents=True)
    monkeypatch.setenv("ZMPGUARD_PINOCCHIO_PREFIX", str(tmp_path))
    with pytest.raises(PeerUnavailableError, match="headers incomplete"):
        toolchain()


def test_peer_section_skips_with_a_message(monkeypatch):
    from zmpguard.bench import run_bench

    monkeypatch.setenv("CXX", "/nonexistent/c++")
    R = run_bench("single_joint", quick=True, sections=["peer"])
    assert "skipped" in R["pinocchio_cpp"] and R["speedup_vs_pinocchio_cpp"] is None
    assert any("no C++ compiler" in n for n in R["notes"])


def test_scaling_fits_and_crossover():
    from zmpguard.bench.scaling import fits

    rows = [{"kind": "chain", "n": n, "generated_step_us": 0.1 * n ** 2, "pinocchio_step_us": 1.0 * n,
             "compile_s": 0.5 * n ** 1.5, "instructions": 100 * n ** 2, "ratio": 10.0 / n} for n in (1, 2, 4, 8, 16, 32)]
    f = fits(rows)["chain"]
    assert f["generated_step"] == pytest.approx(2.0) and f["pinocchio_step"] == pytest.approx(1.0)
    assert f["generated_compile"] == pytest.approx(1.5) and f["crossover_n"] == 16


@pytest.mark.slow
def test_compiled_peer_reproduces_the_compiled_trajectory(tmp_path):
    """Compile the peer (minutes; cached in the build root) and check it on humanoid8
    from t = 0 and across the push, and on a 5-joint tree, against the build."""
    try:
        from zmpguard.bench.peer import compile_peer

        exe, _rec = compile_peer()
    except PeerUnavailableError as exc:
        pytest.skip(str(exc))
    from zmpguard.bench.common import Scenario
    from zmpguard.bench.peer import PinocchioCppPeer
    from zmpguard.bench.scenario import whole
    from zmpguard.runtime.library import load_build

    b = load_build("humanoid8")
    S = Scenario(b, "one_leg_push_paper")  # the paper's law, which the peer implements
    xp, lg = whole(b, S)
    peer = PinocchioCppPeer(exe, b.description, b.param_layout, tmp_path)
    X, L = peer.run(S.x0, S.des[:, :200], S.p)
    assert L.shape[0] == peer.n_log  # the peer logs the first 4n+6 entries of the build's log
    assert np.max(np.abs(X - xp[:, :201])) < 1e-9 and np.allclose(L, lg[:peer.n_log, :200], atol=1e-7)
    k = min(S.pushes)
    X, L = peer.run(xp[:, k], S.des[:, k:k + 300], S.p)
    assert np.max(np.abs(X - xp[:, k:k + 301])) < 1e-9
    assert np.array_equal(L[2], lg[2, k:k + 300]) and np.any(L[2] != 0)  # corrective steps agree
    T = peer.time(S.x0, S.des[:, :500], S.p, 2, (xp[:, k], S.des[:, k]), library=b.path / b.manifest["library"])
    assert len(T["closed_loop_step_us"]) == 2 and "aba" in T["primitives_us"]
    assert "forward_dynamics" in T["generated_primitives_us"]
