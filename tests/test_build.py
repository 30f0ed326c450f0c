"""Tests of zmpguard.codegen.build: generation, compilation, reuse, concurrency,
killed builds, the C driver (simulate, rollouts) and the standalone controller."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from zmpguard.codegen import build_model
from zmpguard.codegen.build import BuildOptions, build, compile, compiler_identity, generate, sweep_temp_dirs
from zmpguard.codegen.functions import export_functions
from zmpguard.runtime.errors import BuildError, CompilerNotFoundError, LibraryError
from zmpguard.runtime.library import load_build, validate_build_dir
from zmpguard.runtime.manifest import LOCK_DIR, TEMP_PREFIX

from helpers import standalone_objects

ROBOTS = ["single_joint", "humanoid8"]
PY = sys.executable


@pytest.fixture(scope="module")
def builds(build_root: Path) -> dict:
    return {r: build(r, build_root) for r in ROBOTS}


@pytest.fixture(scope="module")
def registry() -> dict:
    return {r: export_functions(build_model(r)) for r in ROBOTS}


def params(b, rng: np.random.Generator | None = None) -> np.ndarray:
    """A valid parameter vector (random gains when rng is given)."""
    n = b.n
    r = (lambda lo, hi: rng.uniform(lo, hi, n)) if rng is not None else (lambda lo, hi: np.full(n, (lo + hi) / 2))
    return b.pack("param", dict(
        KP=r(500, 1500), KD=r(200, 400), KA=r(20, 40), w=r(0.5, 2.0),
        y_l=b.support[0] + 0.02, y_u=b.support[1] - 0.02,
        law=2 if rng is None else float(rng.integers(0, 4)),
        switching=1 if rng is None else float(rng.integers(0, 2)),
        dt=0.002, gamma=5.0, sing_tol=1e-12))


def random_inputs(f, b, rng) -> list[np.ndarray]:
    out = []
    for i in range(f.n_in):
        r, c = f.shape_in(i)
        if f.name_in[i] == "p" and r * c == b.n_param:
            out.append(params(b, rng))
        elif f.name_in[i] == "dt":
            out.append(np.array([0.002]))
        else:
            a = rng.uniform(-0.4, 0.4, (r, c))
            out.append(a[:, 0] if c == 1 else a)
    return out


def assert_close(a, b, rtol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale)


@pytest.mark.parametrize("robot", ROBOTS)
def test_compiled_equals_casadi(builds, registry, robot):
    b = load_build(builds[robot].path)
    assert b.backend == "compiled"
    rng = np.random.default_rng(1)
    assert set(b.function_names) == set(registry[robot])
    for name, ref in registry[robot].items():
        f = b.function(name)
        for _ in range(5):
            args = random_inputs(f, b, rng)
            got = f(*args)
            want = [np.array(o.full()) for o in ref.call([ca.DM(a) for a in args])]
            got = got if isinstance(got, tuple) else (got,)
            for g, w in zip(got, want):
                assert_close(g, w[:, 0] if w.shape[1] == 1 else w)


def test_reuse_compiles_nothing(builds, build_root):
    first = builds["single_joint"]
    again = build("single_joint", build_root)
    assert again.reused and again.compile_s == 0.0 and again.generate_s == 0.0
    assert again.path == first.path and again.key == first.key
    assert again.instructions == first.instructions


def test_manifest(builds):
    r = builds["humanoid8"]
    m = json.loads((r.path / "manifest.json").read_text())
    assert r.path.name == f"humanoid8-{r.key[:12]}"
    for k in ("format_version", "robot", "description", "joint_names", "point_names", "support", "layouts",
              "functions", "rollout_names", "casadi_version", "compiler", "flags", "key", "library",
              "library_sha256", "built_at", "segments"):
        assert k in m, k
    assert m["casadi_version"] == ca.__version__
    assert "-march=native" not in m["flags"] and "-O2" in m["flags"]
    assert m["point_names"][-8:] == [f"joint:{j}" for j in m["joint_names"]]
    npts = len(m["point_names"])
    assert m["segments"] and all(0 <= a < npts and 0 <= c < npts for a, c in m["segments"])
    cl = m["functions"]["closed_loop"]
    assert [i["name"] for i in cl["inputs"]] == ["xp", "des", "p"]
    assert cl["outputs"][0]["nnz"] == 24
    assert all((r.path / "casadi" / f"{n}.casadi").is_file() for n in m["functions"])
    validate_build_dir(r.path)


def test_key_changes_with_options(builds, build_root):
    from zmpguard.codegen.build import build_key
    from zmpguard.codegen.description import load_description

    d = load_description("single_joint")
    cc = compiler_identity()
    k2 = build_key(d, BuildOptions(), cc)
    assert k2 == builds["single_joint"].key
    assert build_key(d, BuildOptions(opt_level=3), cc) != k2
    assert build_key(d, BuildOptions(native=True), cc) != k2
    assert build_key(d, BuildOptions(), None) != k2


def test_simulate_equals_python_loop(builds, registry):
    b = load_build(builds["humanoid8"].path)
    cl = registry["humanoid8"]["closed_loop"]
    n, steps = b.n, 300
    p = params(b)
    xp0 = np.concatenate([0.02 * np.ones(n), np.zeros(2 * n)])
    t = np.arange(steps) * 0.002
    des = np.zeros((4 * n, steps))
    des[2, :] = 0.1 * np.sin(3 * t)
    des[n + 2, :] = 0.3 * np.cos(3 * t)
    for d in (des, des[:, 0]):
        xp, lg = b.simulate(xp0, d, p, steps)
        assert xp.shape == (3 * n, steps + 1) and lg.shape == (b.n_log, steps) and xp.flags.f_contiguous
        x = xp0.copy()
        for k in range(steps):
            dk = d[:, k] if d.ndim == 2 else d
            xn, lk = cl(x, dk, p)
            x = np.array(xn.full())[:, 0]
            assert_close(lg[:, k], np.array(lk.full())[:, 0])
            assert_close(xp[:, k + 1], x)


def test_simulate_nonfinite_stops(builds):
    from zmpguard.runtime.errors import SimulationError

    b = load_build(builds["single_joint"].path)
    xp0 = np.array([np.nan, 0.0, 0.0])
    # a non-finite input is refused before the C loop runs ...
    with pytest.raises(SimulationError, match="xp0: 1 non-finite"):
        b.simulate(xp0, np.zeros(4), params(b), 10)
    # ... and the C loop's own detection still works on the unchecked fast path
    with pytest.raises(SimulationError, match="non-finite at step 1") as ei:
        b.simulate(xp0, np.zeros(4), params(b), 10, validate=False)
    assert ei.value.step == 1 and ei.value.xp.shape == (3, 2)
    xp, lg = b.simulate(xp0, np.zeros(4), params(b), 10, check=False, validate=False)
    assert xp.shape == (3, 2) and lg.shape[1] == 1


def _toy_step() -> ca.Function:
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 2)  # (dt, k)
    xn = ca.vertcat(x[0] + p[0] * x[1], x[1] - p[0] * p[1] * x[0] - 0.1 * p[0] * x[1] * ca.cos(x[0]))
    return ca.Function("toy_step", [x, p], [xn], ["x", "p"], ["x_next"])


def test_rollout_with_test_step_function(build_root):
    toy = _toy_step()
    r = build("single_joint", build_root, extra_functions={"toy_step": toy}, extra_rollouts=("toy_step",))
    b = load_build(r.path)
    assert "toy_step" in b.rollout_names
    rng = np.random.default_rng(3)
    x0 = rng.uniform(-1, 1, (2, 7))
    p = np.array([0.01, 4.0])
    n_steps, stride = 101, 7
    out1 = b.rollout("toy_step", x0, p, n_steps, stride=stride, n_threads=1)
    out2 = b.rollout("toy_step", x0, p, n_steps, stride=stride, n_threads=3)
    n_saved = n_steps // stride + 1
    assert out1.shape == (2, n_saved, 7)
    np.testing.assert_array_equal(out1, out2)
    for bi in range(7):
        x = x0[:, bi].copy()
        saved = [x.copy()]
        for k in range(1, n_steps + 1):
            x = np.array(toy(x, p).full())[:, 0]
            if k % stride == 0:
                saved.append(x.copy())
        assert_close(out1[:, :, bi], np.array(saved).T)
    # a diverging member becomes NaN, the others are untouched
    x0[:, 2] = [1e308, 1e308]
    out3 = b.rollout("toy_step", x0, np.array([1e3, 4.0]), 5, n_threads=2)
    assert np.isnan(out3[:, 1:, 2]).all() and np.isfinite(out3[:, :, 0]).all()
    # single initial state
    assert b.rollout("toy_step", x0[:, 0], p, 3).shape == (2, 4, 1)


def test_standalone_controller_example(builds):
    """main.c compiles with plain cc (no CasADi) and prints what the runtime computes."""
    r = builds["humanoid8"]
    sta = r.path / "standalone"
    exe = sta.parent / "example_test_bin"
    cc = compiler_identity()
    # the README's command (cc -O2 -std=c99 main.c controller.c zmpg_controller_gen.c -lm), with the two
    # controller units compiled once per test run by those flags (helpers.standalone_objects)
    subprocess.run([*cc.command, "-O2", "-std=c99", "-o", str(exe), "main.c", *standalone_objects(sta),
                    "-lm"], cwd=sta, check=True, capture_output=True, timeout=300)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    exe.unlink()
    lines = dict(line.split(":", 1) for line in out.strip().splitlines())
    ex = json.loads((sta / "example.json").read_text())
    b = load_build(r.path)
    v, _u, lg = b.function("controller")(ex["xp"], ex["des"], ex["p"])
    logd = b.unpack("log", lg)
    assert_close([float(s) for s in lines["v"].split()], v)
    assert_close(float(lines["zmp"]), logd["r"][0])
    assert int(lines["mode"]) == int(logd["mode"][0])
    text = (sta / "controller.c").read_text() + (sta / "zmpg_controller_gen.c").read_text()
    assert "Python.h" not in text and "casadi/" not in text


# -O0: what these tests check (the lock, the publication, the temporary folders) does not depend on
# the optimisation level, and the generated units compile several times faster
_BUILD_SCRIPT = textwrap.dedent("""
    import json, sys
    from zmpguard.codegen.build import BuildOptions, build
    r = build(sys.argv[1], sys.argv[2], BuildOptions(opt_level=0))
    print(json.dumps({"path": str(r.path), "reused": r.reused}))
""")


@pytest.mark.compile  # in its own folder (subprocesses or its own build root): a cold compile every run
def test_concurrent_builders(tmp_path, registry):
    root = tmp_path / "root"
    root.mkdir()
    procs = [subprocess.Popen([PY, "-c", _BUILD_SCRIPT, "single_joint", str(root)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    paths = {r["path"] for r in results}
    assert len(paths) == 1
    entries = [e.name for e in root.iterdir() if e.name != LOCK_DIR]
    assert entries == [Path(paths.pop()).name], entries  # no temp dirs left behind
    b = load_build(root / entries[0], rebuild="never")
    f = b.function("closed_loop")
    rng = np.random.default_rng(0)
    args = random_inputs(f, b, rng)
    xn, _ = f(*args)
    want = registry["single_joint"]["closed_loop"].call([ca.DM(a) for a in args])[0]
    assert_close(xn, np.array(want.full())[:, 0])


@pytest.mark.compile  # its own folder: it compiles (or rebuilds) on purpose
def test_killed_compile_leaves_no_build(tmp_path):
    root = tmp_path / "root"
    slow = tmp_path / "slowcc"
    marker = tmp_path / "compiling"
    real = shutil.which("gcc") or shutil.which("cc")
    slow.write_text(f'#!/bin/sh\nfor a in "$@"; do if [ "$a" = "-c" ]; then touch {marker}; sleep 60; fi; done\n'
                    f'exec {real} "$@"\n')
    slow.chmod(0o755)
    env = dict(os.environ, CC=str(slow))
    p = subprocess.Popen([PY, "-c", _BUILD_SCRIPT, "single_joint", str(root)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        t0 = time.time()
        while not marker.exists():
            assert p.poll() is None, p.communicate()
            assert time.time() - t0 < 60
            time.sleep(0.05)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
    entries = list(root.iterdir())
    entries = [e for e in entries if e.name != LOCK_DIR]
    assert entries and all(e.name.startswith(TEMP_PREFIX) for e in entries)
    for e in entries:
        with pytest.raises(LibraryError, match="temporary"):
            validate_build_dir(e)
        with pytest.raises(LibraryError):
            load_build(e)
    # a later build with the real compiler works; old temp dirs can be swept
    b = load_build(build("single_joint", root, BuildOptions(opt_level=0)).path)
    assert b.backend == "compiled"
    assert sweep_temp_dirs(root, max_age_s=0.0) == entries
    assert [e.name for e in root.iterdir() if e.name != LOCK_DIR] == [b.path.name]


def test_missing_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(CompilerNotFoundError, match=r"/nonexistent/cc.*CC environment variable.*install"):
        build("single_joint", tmp_path)
    assert not any(p.name.startswith("single_joint-") for p in tmp_path.iterdir())


@pytest.mark.compile  # its own folder: it compiles (or rebuilds) on purpose
def test_compile_error_reports_stderr(tmp_path):
    src = generate("single_joint", tmp_path / "g")
    assert (tmp_path / "g" / "manifest.json").is_file() and (tmp_path / "g" / "standalone" / "main.c").is_file()
    with pytest.raises(BuildError, match="-fno-such-flag-zmpg"):
        compile(src, extra_flags=["-fno-such-flag-zmpg"])


def test_generate_rejects_bad_rollout(tmp_path):
    x = ca.SX.sym("x", 2)
    bad = ca.Function("bad", [x], [x])
    with pytest.raises(BuildError, match="step function"):
        generate("single_joint", tmp_path, extra_functions={"bad": bad}, extra_rollouts=("bad",))


def test_large_leaf_functions_compile_in_units_of_their_own(builds, tmp_path):
    """The controller's unit is split: its nominal pass, rows and QP iteration move to
    files of their own (compiled in parallel; the library equals CasADi, see
    test_compiled_equals_casadi); a small or unrecognised file is left whole. (The closed
    loop no longer calls plant_step: its RK4 starts from the controller's q'' through
    plant_rhs / plant_rhs_at, which stay in the closed loop's unit.)"""
    from zmpguard.codegen.build import split_unit

    src = builds["humanoid8"].path / "src"
    parts = sorted(src.glob("f_*_[0-9].c"))
    assert len(parts) >= 3
    moved = set()
    for part in parts:
        text = part.read_text()
        names = [line.split(":")[0][3:] for line in text.splitlines() if line.startswith("/* ") and ":(" in line]
        assert len(names) == 1, (part.name, names)
        moved.add(names[0])
        main = (src / (part.stem.rsplit("_", 1)[0] + ".c")).read_text()
        assert f"/* {names[0]}:(" not in main
    assert {"qp_iterate", "controller_rows", "controller_nominal"} <= moved
    # a unit that is one large function stays whole (nothing would compile beside it)
    assert (src / "f_plant_step.c").is_file() and not (src / "f_plant_step_0.c").exists()
    # a function below the threshold stays; text CasADi did not write is left alone
    x = ca.SX.sym("x", 3)
    cg = ca.CodeGenerator("small.c")
    cg.add(ca.Function("small", [x], [ca.sin(x)]))
    cg.generate(str(tmp_path) + os.sep)
    before = (tmp_path / "small.c").read_text()
    assert split_unit(tmp_path / "small.c") == [] and (tmp_path / "small.c").read_text() == before
    assert split_unit(tmp_path / "small.c", min_lines=0) != []
    (tmp_path / "other.c").write_text("int f(void) { return 0; }\n")
    assert split_unit(tmp_path / "other.c", min_lines=0) == []


def test_inputs_read_without_null_tests_only_where_no_caller_passes_null(tmp_path):
    """``_direct_inputs``: an SX function that only the file's MX code calls (directly, or
    through a switch that passes its own argument array on) reads its inputs without CasADi's
    per-element null test; an exported function keeps the tests (its caller may pass null), and
    so does every function a call could hand a null argument (directly or through a switch).
    (The library with it equals CasADi: test_compiled_equals_casadi.)"""
    import re

    from zmpguard.codegen.build import _direct_inputs

    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    inner = ca.Function("inner", [x, y], [ca.sin(x) * y[0] + y[1]])
    other = ca.Function("other", [x, y], [x * 2 + y[0]])
    sw = ca.Function.conditional("sw", [inner], other)
    X, Y, c = ca.MX.sym("X", 3), ca.MX.sym("Y", 2), ca.MX.sym("c")
    outer = ca.Function("outer", [c, X, Y], [sw(c, X, Y) + inner(2 * X, Y)])
    cg = ca.CodeGenerator("t.c")
    cg.add(outer)
    cg.add(other)  # exported: its own entry point
    cg.generate(str(tmp_path) + os.sep)
    text = (tmp_path / "t.c").read_text()
    tested = re.compile(r"arg\[\d\]\? arg\[\d\]\[\d\] : 0")

    def body(t: str, name: str) -> str:
        return t[t.index(f"/* {name}:("):].split("\n}\n", 1)[0]

    new = _direct_inputs(text)
    assert tested.search(body(text, "inner")) and not tested.search(body(new, "inner"))
    assert "a0=arg[0][0];" in body(new, "inner")
    assert body(new, "other") == body(text, "other")
    assert body(new, "outer") == body(text, "outer") and body(new, "sw") == body(text, "sw")
    # a call that passes a null argument: its callee, and what the switch passes it on to, keep the tests
    at = text.index("\n", text.index("/* outer:(")) + 1
    at = text.index("\n", text.index("{", at)) + 1
    nulled = text[:at] + "  arg1[1]=0;\n" + text[at:]
    assert _direct_inputs(nulled) == nulled
    assert _direct_inputs("int f(void) { return 0; }\n") == "int f(void) { return 0; }\n"


def test_exported_sx_entry_points_substitute_zeros_for_null_inputs(tmp_path):
    """An exported SX function named in ``entries`` reads its inputs without the per-element
    null test: its entry point passes a pointer to zeros for a null input instead. Compiled and
    called with a null input, it returns what the zeros give (and what CasADi's own test gave);
    an MX entry point (it passes its array on to callees) is left as CasADi wrote it."""
    import ctypes
    import re
    import subprocess

    from zmpguard.codegen.build import _direct_inputs

    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    other = ca.Function("other", [x, y], [ca.sin(x) * y[0] + y[1] + 1])
    X = ca.MX.sym("X", 3)
    outer = ca.Function("outer", [X], [other(X, ca.MX.ones(2))])
    cg = ca.CodeGenerator("t.c")
    cg.add(other)
    cg.add(outer)
    cg.generate(str(tmp_path) + os.sep)
    text = (tmp_path / "t.c").read_text()
    tested = re.compile(r"arg\[\d\]\? arg\[\d\]\[\d\] : 0")
    new = _direct_inputs(text, {"other": (2, 3), "outer": (1, 3)})
    assert tested.search(text) and not tested.search(new)
    assert "for (i=0; i<2; ++i) a[i] = arg[i] ? arg[i] : zeros;" in new
    assert new.count("a[i] = arg[i] ? arg[i] : zeros;") == 1  # outer (MX) keeps CasADi's entry
    assert _direct_inputs(text) == text  # no entries: an exported function keeps the tests
    for name, src in (("old", text), ("new", new)):
        (tmp_path / f"{name}.c").write_text(src)
        subprocess.run([*compiler_identity().command, "-O1", "-fPIC", "-shared", "-o", str(tmp_path / f"{name}.so"), str(tmp_path / f"{name}.c"),
                        "-lm"], check=True)
    D = ctypes.POINTER(ctypes.c_double)
    xs, ys = (ctypes.c_double * 3)(0.1, -0.4, 2.0), (ctypes.c_double * 2)(0.7, -1.5)
    zero = (ctypes.c_double * 2)()
    want = {}
    for name in ("old", "new"):
        lib = ctypes.CDLL(str(tmp_path / f"{name}.so"))
        for label, yin in (("y", ctypes.cast(ys, D)), ("null", None), ("zeros", ctypes.cast(zero, D))):
            out = (ctypes.c_double * 3)()
            arg = (D * 8)(ctypes.cast(xs, D), yin)
            res = (D * 8)(ctypes.cast(out, D))
            w = (ctypes.c_double * 64)()
            assert lib.other(arg, res, None, w, 0) == 0
            want.setdefault(label, list(out))
            assert list(out) == want[label], (name, label)
    assert want["null"] == want["zeros"] == [1.0, 1.0, 1.0] and want["y"] != want["null"]


def test_unit_compiler_starts_the_largest_waiting_unit_first(tmp_path):
    """Units queue as they are generated; whenever a compiler process is free the largest waiting
    one (bytes of C) starts, so the longest compiles are not left for the end; a failing unit's
    error reaches the caller, and closing drops the units not started."""
    import threading

    from zmpguard.codegen.build import UnitCompiler
    from zmpguard.codegen.key import BuildOptions

    (tmp_path / "src").mkdir()
    files = []
    for name, size in (("a", 10), ("b", 300), ("c", 50), ("d", 900), ("e", 20)):
        f = tmp_path / "src" / f"{name}.c"
        f.write_text("x" * size)
        files.append(f)
    order, gate = [], threading.Event()
    uc = UnitCompiler(tmp_path, BuildOptions(jobs=1))

    def one(c):
        gate.wait(10)  # the first unit holds the only process until every unit is queued
        order.append(c.stem)
        return c.with_suffix(".o")

    uc._one = one
    with uc:
        for f in files:
            uc.submit(f)
        gate.set()
        assert uc.objects(files) == [f.with_suffix(".o") for f in files]
    assert order == ["a", "d", "b", "c", "e"]
    bad = UnitCompiler(tmp_path, BuildOptions(jobs=1))

    def fails(c):
        raise BuildError(f"compiling {c.name} failed")

    bad._one = fails
    with bad, pytest.raises(BuildError, match="compiling a.c failed"):
        bad.objects(files[:1])
