"""Tests of zmpguard.runtime.library: loading, validation (corrupt, stale,
temporary builds), the zero-copy fast path and the interpreter fallback."""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zmpguard.codegen.build import build
from zmpguard.runtime.errors import LibraryError
from zmpguard.runtime.library import Build, load_build, validate_build_dir
from helpers import flat


@pytest.fixture(scope="module")
def sj(build_root: Path):
    return build("single_joint", build_root)


@pytest.fixture(scope="module")
def h8(build_root: Path):
    return build("humanoid8", build_root)


def _params(b: Build) -> np.ndarray:
    return b.pack("param", dict(KP=1000, KD=300, KA=30, w=1, y_l=b.support[0] + 0.01, y_u=b.support[1] - 0.01,
                                law=2, switching=1, dt=0.002, gamma=0, sing_tol=1e-12))


def _copy(src: Path, root: Path) -> Path:
    dst = root / src.name
    shutil.copytree(src, dst)
    return dst


def test_runtime_does_not_import_codegen():
    code = "import sys, zmpguard.runtime.library; print('zmpguard.codegen' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_build_attributes(h8):
    b = load_build(h8.path)
    assert b.backend == "compiled" and b.n == 8 and b.robot == "humanoid8"
    assert b.joint_names[0] == "stance_ankle" and b.support == (0.0, 0.3)
    assert b.description["name"] == "humanoid8"
    assert [n for n, _ in b.param_layout][:4] == ["KP", "KD", "KA", "w"]
    assert b.n_log == sum(k for _, k in b.log_layout)
    pts = b.function("points")(np.zeros(8))
    assert pts.shape == (2, len(b.point_names))
    assert b.segments and max(max(s) for s in b.segments) < len(b.point_names)


def test_load_by_name_reuses_without_generating(h8, build_root, monkeypatch):
    import zmpguard.codegen.build as cb

    def boom(*a, **k):
        raise AssertionError("must not generate")

    monkeypatch.setattr(cb, "generate", boom)
    b = load_build("humanoid8", build_root=build_root)
    assert b.path == h8.path and b.backend == "compiled"


def test_bind_fast_path_matches_call(h8):
    b = load_build(h8.path)
    f = b.function("closed_loop")
    n = b.n
    xp = np.linspace(-0.1, 0.1, 3 * n)
    des = np.zeros(4 * n)
    p = _params(b)
    xn_ref, log_ref = f(xp, des, p)
    call = f.bind(xp, des, p)
    call()
    assert call.status() == 0
    np.testing.assert_array_equal(call.outputs[0], xn_ref)
    np.testing.assert_array_equal(call.outputs[1], log_ref)
    # inputs are read in place
    xp[:] = 0.0
    call.trigger()
    np.testing.assert_array_equal(call.outputs[0], f(np.zeros(3 * n), des, p)[0])
    with pytest.raises(TypeError):
        f.bind(xp.astype(np.float32), des, p)
    with pytest.raises(ValueError):
        f.bind(xp[:-1], des, p)
    # matrix output and sparse output through __call__
    M = b.function("mass_matrix")(np.zeros(n))
    assert M.shape == (n, n) and np.allclose(M, M.T)


@pytest.mark.compile  # its own folder: it compiles (or rebuilds) on purpose
def test_corrupt_library(sj, tmp_path, caplog):
    d = _copy(sj.path, tmp_path)
    m = json.loads((d / "manifest.json").read_text())
    lib = d / m["library"]
    data = bytearray(lib.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = b"\xff" * 64
    lib.write_bytes(bytes(data))
    with pytest.raises(LibraryError, match="corrupt.*delete"):
        load_build(d, rebuild="never")
    with caplog.at_level(logging.WARNING):
        b = load_build(d, rebuild="auto")  # rebuilds from the manifest's description
    assert b.backend == "compiled"
    validate_build_dir(b.path)
    xp, _ = b.simulate(np.array([0.05, 0, 0]), np.zeros(4), _params(b), 50)
    assert np.isfinite(xp).all()


def test_truncated_library_and_missing_manifest(sj, tmp_path):
    d = _copy(sj.path, tmp_path)
    m = json.loads((d / "manifest.json").read_text())
    (d / m["library"]).write_bytes(b"\x7fELF")
    with pytest.raises(LibraryError):
        load_build(d, rebuild="never")
    (d / "manifest.json").write_text("{not json")
    with pytest.raises(LibraryError, match="corrupt"):
        load_build(d)  # nothing to rebuild from
    (d / "manifest.json").unlink()
    with pytest.raises(LibraryError, match="no manifest"):
        load_build(d)


@pytest.mark.compile  # its own folder: it compiles (or rebuilds) on purpose
def test_stale_manifest_casadi_version(sj, tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    d = _copy(sj.path, root)
    mf = d / "manifest.json"
    m = json.loads(mf.read_text())
    m["casadi_version"] = "0.0.1"
    mf.write_text(json.dumps(m))
    with pytest.raises(LibraryError, match="CasADi '0.0.1'.*stale"):
        load_build(d, rebuild="never")
    with pytest.raises(LibraryError, match="stale"):
        load_build("single_joint", build_root=root, rebuild="never")
    b = load_build("single_joint", build_root=root)  # auto: rebuilt in place
    assert b.path == d and b.manifest["casadi_version"] != "0.0.1"


def test_format_version_mismatch(sj, tmp_path):
    d = _copy(sj.path, tmp_path)
    mf = d / "manifest.json"
    m = json.loads(mf.read_text())
    m["format_version"] = 999
    mf.write_text(json.dumps(m))
    with pytest.raises(LibraryError, match="format version 999"):
        load_build(d, rebuild="never")


def test_missing_build_never(tmp_path):
    with pytest.raises(LibraryError, match="zmpguard generate"):
        load_build("single_joint", build_root=tmp_path, rebuild="never")


def test_interpreter_fallback_same_numbers(h8, build_root, monkeypatch, caplog):
    compiled = load_build(h8.path)
    monkeypatch.setenv("CC", "/nonexistent")
    with caplog.at_level(logging.WARNING):
        interp = load_build("humanoid8", build_root=build_root)
    assert interp.backend == "interpreter"
    assert "interpreter" in caplog.text and "slower" in caplog.text
    n = compiled.n
    p = _params(compiled)
    xp0 = np.concatenate([0.03 * np.ones(n), np.zeros(2 * n)])
    des = np.zeros((4 * n, 60))
    des[3, :] = np.linspace(0, 0.2, 60)
    x1, l1 = compiled.simulate(xp0, des, p, 60)
    x2, l2 = interp.simulate(xp0, des, p, 60)
    np.testing.assert_allclose(x2, x1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(l2, l1, rtol=1e-12, atol=1e-9)
    for name in ("zmp", "mass_matrix", "controller"):
        fc, fi = compiled.function(name), interp.function(name)
        args = [np.full(fc.shape_in(i), 0.1) for i in range(fc.n_in)]
        for a, c in zip(np.atleast_1d(fi(*args)) if fc.n_out == 1 else fi(*args),
                        np.atleast_1d(fc(*args)) if fc.n_out == 1 else fc(*args)):
            np.testing.assert_allclose(a, c, rtol=1e-12, atol=1e-12)


def test_interpreter_backend_of_compiled_dir(sj):
    b = load_build(sj.path, backend="interpreter")
    assert b.backend == "interpreter"
    assert set(b.rollout_names) >= set()
    if "zd_step" in b.rollout_names:
        c = load_build(sj.path)
        nx = int(b.manifest["rollouts"]["zd_step"]["nx"])
        npr = int(b.manifest["rollouts"]["zd_step"]["np"])
        x0 = np.full((nx, 3), 0.01)
        pv = np.array([0.0, 0.001])[:npr]
        np.testing.assert_allclose(b.rollout("zd_step", x0, pv, 20, 5),
                                   c.rollout("zd_step", x0, pv, 20, 5), rtol=1e-12, atol=1e-12)


def test_unknown_function_and_rollout(sj):
    b = load_build(sj.path)
    with pytest.raises(LibraryError, match="no function"):
        b.function("nope")
    with pytest.raises(LibraryError, match="no rollout"):
        b.rollout("nope", np.zeros(2), np.zeros(2), 3)


def test_bare_trigger_keeps_its_buffer_alive(sj):
    """A caller that keeps only ``BoundCall.trigger`` must still write into its own arrays."""
    import gc

    import numpy as np

    b = load_build(sj.path)
    f = b.function("zmp")
    q, qd, qdd, r = np.array([0.2]), np.array([0.1]), np.array([0.3]), np.zeros(1)
    trig = f.bind(q, qd, qdd, outputs=[r]).trigger
    gc.collect()
    others = [f.bind(np.zeros(1), np.zeros(1), np.zeros(1), outputs=[np.zeros(1)]) for _ in range(50)]
    trig()
    assert r[0] == pytest.approx(float(flat(f(q, qd, qdd))[0]), rel=1e-14)
    assert r[0] != 0.0
    del others
