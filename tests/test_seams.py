"""The seams between layers: what loading a build by name imports, the manifest
schema, the build lock, read-only roots, robot names that look like temp
folders, runtime input validation and errors that carry data."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from zmpguard.codegen.build import build, sweep_temp_dirs
from zmpguard.codegen.description import load_description
from zmpguard.runtime.errors import BuildError, LibraryError, SimulationError
from zmpguard.runtime.library import load_build
from zmpguard.runtime.manifest import LOCK_DIR, TEMP_PREFIX, is_scratch_name, validate_build_dir

PY = sys.executable

#: the zmpguard modules loading a build by robot name may import: the runtime's
#: loader, the build-folder contract, the errors, the controller parameters, the description parser and the
#: key (plus the two lazy package modules). Everything else of zmpguard.codegen
#: (model, control, zero_dynamics, functions, build: the CasADi symbolics and the
#: code generator) must stay unloaded. ``casadi`` itself is allowed: the runtime
#: evaluates the build's functions through ``casadi.external``.
ALLOWED_BY_NAME = {
    "zmpguard", "zmpguard.runtime", "zmpguard.runtime.errors", "zmpguard.runtime.manifest",
    # the loader (and its stage package), under its stage path and under the path the README documents
    "zmpguard.runtime.loading", "zmpguard.runtime.loading.library", "zmpguard.runtime.library",
    "zmpguard.runtime.params", "zmpguard.codegen", "zmpguard.codegen.description", "zmpguard.codegen.key",
    # the input layer (safe YAML/XML/file reading) and the NumPy validity check of a
    # description's mass matrix: neither imports CasADi
    "zmpguard.runtime.inputs", "zmpguard.codegen.validity",
    # the description parser's field checks, shared with the spatial layout (no CasADi)
    "zmpguard.codegen.description_fields",
    # the names and text of the bundled YAML files (importlib.resources only)
    "zmpguard.runtime.bundled",
}


@pytest.fixture(scope="module")
def sj(build_root: Path):
    return build("single_joint", build_root)


def _modules_after(code: str, env: dict | None = None) -> list[str]:
    full = textwrap.dedent(code) + "\nimport json, sys\nprint(json.dumps(sorted(m for m in sys.modules " \
                                   "if m.startswith(('zmpguard', 'casadi')))))\n"
    out = subprocess.run([PY, "-c", full], capture_output=True, text=True, check=True,
                         env=dict(os.environ, **(env or {}))).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_load_by_name_imports_no_symbolic_code(sj, build_root):
    """The call, not only the import: load_build("single_joint") by name, evaluate
    a function and simulate, then look at sys.modules."""
    mods = _modules_after(f"""
        import numpy as np
        from zmpguard.runtime.library import load_build
        b = load_build("single_joint", build_root={str(build_root)!r}, rebuild="never")
        assert b.path.name == {sj.path.name!r}, b.path
        b.function("com")(np.zeros(1))
    """)
    zm = {m for m in mods if m.startswith("zmpguard")}
    assert zm <= ALLOWED_BY_NAME, sorted(zm - ALLOWED_BY_NAME)
    assert "zmpguard.codegen.key" in zm and "zmpguard.runtime.manifest" in zm


def test_parsing_a_description_does_not_import_casadi():
    mods = _modules_after("""
        import zmpguard.codegen.description as d
        d.load_description("humanoid8")
        from zmpguard.codegen import bundled_robots
        bundled_robots()
    """)
    assert not [m for m in mods if m.startswith("casadi")], mods
    mods = _modules_after("""
        from zmpguard.cli.main import main
        try:
            main(["robots", "--json"])
        except SystemExit:
            pass
    """)
    assert not [m for m in mods if m.startswith("casadi")], mods


def test_no_import_cycle_between_library_and_build():
    """codegen.build depends on the contract (runtime.manifest), never on the loader."""
    mods = _modules_after("import zmpguard.codegen.build")
    assert "zmpguard.runtime.loading.library" not in mods
    mods = _modules_after("import zmpguard.runtime.library")
    assert not [m for m in mods if m.startswith("zmpguard.codegen")]


# ------------------------------------------------------------- the schema
def _copy(src: Path, root: Path) -> Path:
    dst = root / src.name
    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("field, value, match", [
    ("n", None, "'n' must be an integer"),
    ("n", "8", "'n' must be an integer"),
    ("joint_names", ["a", "b"], "'joint_names' must be a list of 1"),
    ("support", [0.3, 0.0], "'support'"),
    ("layouts", {"param": [["KP", 1]]}, "'layouts'"),
    ("segments", [[0, 99]], "'segments'"),
    ("library", "../../../etc/libx.so", "'library'"),
    ("library_sha256", 5, "'library_sha256'"),
    ("functions", {"closed_loop": {"inputs": [], "outputs": []}}, "closed_loop"),
    ("key", "not-a-key", "'key'"),
])
def test_manifest_schema_refuses_partial_or_foreign(sj, tmp_path, field, value, match):
    d = _copy(sj.path, tmp_path)
    mf = d / "manifest.json"
    m = json.loads(mf.read_text())
    if value is None:
        del m[field]
    else:
        m[field] = value
    mf.write_text(json.dumps(m))
    with pytest.raises(LibraryError, match=match) as ei:
        validate_build_dir(d)
    assert ei.value.path == d and "zmpguard generate single_joint" in ei.value.fix
    with pytest.raises(LibraryError, match=match):
        load_build(d, rebuild="never")


@pytest.mark.compile  # its own folder: it compiles (or rebuilds) on purpose
def test_partial_manifest_is_rebuilt_not_keyerror(sj, tmp_path):
    d = _copy(sj.path, tmp_path)
    mf = d / "manifest.json"
    m = json.loads(mf.read_text())
    del m["point_names"], m["layouts"]
    mf.write_text(json.dumps(m))
    b = load_build(d, rebuild="auto")  # rebuilt from the manifest's description
    assert b.path == d and b.point_names and b.n == 1
    del m["description"]
    mf.write_text(json.dumps(m))
    with pytest.raises(LibraryError, match="'description'|no description"):
        load_build(d, rebuild="auto")


# --------------------------------------------- lock, names, read-only roots
_WRAP = """#!/bin/sh
for a in "$@"; do if [ "$a" = "-shared" ]; then echo link >> {log}; fi; done
exec {real} "$@"
"""

_BUILD = textwrap.dedent("""
    import json, sys
    from zmpguard.codegen.build import build
    from zmpguard.codegen.description import load_description
    d = load_description("single_joint").to_dict()
    d["name"] = ".tmp-x"
    r = build(d, sys.argv[1])
    print(json.dumps({"path": str(r.path), "reused": r.reused}))
""")


@pytest.mark.compile  # in its own folder (subprocesses or its own build root): a cold compile every run
def test_concurrent_cold_builders_compile_once(tmp_path, monkeypatch):
    """Four processes build the same key into an empty root: one compiles (one
    link), three wait on the lock and reuse it. The robot is called ``.tmp-x``:
    its build is not mistaken for a temporary folder (loaded, never swept)."""
    root = tmp_path / "root"
    log = tmp_path / "links.log"
    wrapper = tmp_path / "countcc"
    real = shutil.which("gcc") or shutil.which("cc")
    wrapper.write_text(_WRAP.format(log=log, real=real))
    wrapper.chmod(0o755)
    env = dict(os.environ, CC=str(wrapper))
    procs = [subprocess.Popen([PY, "-c", _BUILD, str(root)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert log.read_text().splitlines() == ["link"]  # compiled exactly once
    assert sorted(r["reused"] for r in results) == [False, True, True, True]
    (path,) = {r["path"] for r in results}
    assert Path(path).name.startswith(".tmp-x-") and not is_scratch_name(Path(path).name)
    assert sorted(e.name for e in root.iterdir()) == sorted([LOCK_DIR, Path(path).name])
    assert sweep_temp_dirs(root, max_age_s=0.0) == []
    desc = load_description("single_joint").to_dict()
    desc["name"] = ".tmp-x"
    monkeypatch.setenv("CC", str(wrapper))
    b = load_build(desc, build_root=root, rebuild="never")
    assert b.robot == ".tmp-x" and str(b.path) == path and b.backend == "compiled"


def test_unwritable_root_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(BuildError) as ei:
        build("single_joint", blocker / "root")
    msg = str(ei.value)
    assert "\n" not in msg and str(blocker / "root") in msg and "ZMPGUARD_BUILD_DIR" in msg


def test_read_only_root_reuses_valid_build(sj, tmp_path):
    root = tmp_path / "ro"
    root.mkdir()
    _copy(sj.path, root)
    before = sorted(e.name for e in root.iterdir())
    if os.geteuid() != 0:  # root ignores permissions; the listing check below still holds
        root.chmod(0o555)
    try:
        b = load_build("single_joint", build_root=root)
        assert b.path.parent == root
        assert sorted(e.name for e in root.iterdir()) == before  # nothing written, no lock taken
    finally:
        root.chmod(0o755)


# ----------------------------------------------------- runtime validation
def _p(b):
    return b.pack("param", dict(KP=100, KD=20, KA=10, w=1, y_l=b.support[0], y_u=b.support[1], law=2,
                                switching=1, dt=0.001, gamma=0, sing_tol=1e-12))


def test_simulate_validates_inputs(sj):
    b = load_build(sj.path)
    p, x0, des = _p(b), np.zeros(3), np.zeros(4)
    with pytest.raises(SimulationError, match="xp0: complex"):
        b.simulate(x0 + 1j, des, p, 5)
    with pytest.raises(SimulationError, match="p: 1 non-finite"):
        b.simulate(x0, des, np.where(np.arange(p.size) == 3, np.inf, p), 5)
    with pytest.raises(SimulationError, match="whole number"):
        b.simulate(x0, des, p, 2.5)
    with pytest.raises(SimulationError, match="must be an integer"):
        b.simulate(x0, des, p, "10")
    with pytest.raises(SimulationError, match=r"GB for its result.*fewer steps"):
        b.simulate(x0, des, p, 10 ** 13)
    with pytest.raises(SimulationError, match="xp0 needs 3"):
        b.simulate(np.zeros(4), des, p, 5, validate=False)  # shapes are checked on the fast path too
    xp, lg = b.simulate(x0, des, p, 5.0)
    xp2, lg2 = b.simulate(x0, des, p, 5, validate=False)
    np.testing.assert_array_equal(xp, xp2)
    assert xp.shape == (3, 6)


def test_rollout_and_function_validate_inputs(sj):
    b = load_build(sj.path)
    name = b.rollout_names[0]
    nx, npr = (int(b.manifest["rollouts"][name][k]) for k in ("nx", "np"))
    with pytest.raises(SimulationError, match="complex"):
        b.rollout(name, np.zeros(nx) + 0j, np.zeros(npr), 3)
    with pytest.raises(SimulationError, match="GB for its result"):
        b.rollout(name, np.zeros((nx, 1000)), np.zeros(npr), 10 ** 12)
    with pytest.raises(SimulationError, match="complex"):
        b.function("com")(np.array([1 + 2j]))


def test_errors_carry_data_and_pickle():
    e = LibraryError("bad build", path="/x/y", fix="delete it")
    assert str(e) == "bad build; fix: delete it" and e.path == Path("/x/y") and e.fix == "delete it"
    e2 = pickle.loads(pickle.dumps(e))
    assert (str(e2), e2.path, e2.fix) == (str(e), e.path, e.fix)
    s = SimulationError("diverged", xp=np.ones((3, 2)), log=np.zeros((4, 1)), step=1)
    s2 = pickle.loads(pickle.dumps(s))
    assert s2.step == 1 and s2.xp.shape == (3, 2) and str(s2) == "diverged"
    assert SimulationError("plain").xp is None


def test_typed_build_attributes(sj):
    b = load_build(sj.path)
    desc = load_description("single_joint")
    assert b.limits == tuple((lk.joint.lower, lk.joint.upper) for lk in desc.joint_links)
    assert set(b.foot_points) >= {"heel", "toe"}
    assert b.foot_points["heel"][0] == pytest.approx(b.support[0])
    assert b.foot_points["toe"][0] == pytest.approx(b.support[1])
    assert TEMP_PREFIX.startswith(".") and "~" in TEMP_PREFIX


# ------------------------------------------------------------------ umask
@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_outputs_follow_the_umask(tmp_path, mask):
    from zmpguard.runtime.files import atomic_write_text, current_umask, make_temp_dir

    old = os.umask(mask)
    try:
        assert current_umask() == mask
        f = tmp_path / f"out{mask:o}.txt"
        atomic_write_text(f, "x")
        d = make_temp_dir("scratch-", tmp_path)
        plain = tmp_path / f"plain{mask:o}"
        plain.write_text("y")
    finally:
        os.umask(old)
    assert f.stat().st_mode & 0o777 == 0o666 & ~mask == plain.stat().st_mode & 0o777
    assert d.stat().st_mode & 0o777 == 0o777 & ~mask


def test_published_build_follows_the_umask(sj):
    """The session's builds were made under the test run's umask."""
    mask = os.umask(0o022)
    os.umask(mask)
    assert sj.path.stat().st_mode & 0o777 == 0o777 & ~mask
    assert (sj.path / "manifest.json").stat().st_mode & 0o777 == 0o666 & ~mask
