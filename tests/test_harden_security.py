"""Issue 29, security and output files: each case a hostile tester tried, as a table.

Scenario names as paths, unhashed ``.casadi`` files, the build lock through a
symlink, shell words in the report's "To reproduce" block, bidirectional controls,
``-o`` onto links and devices, ``import -o`` without ``--force``, and outputs that
must appear all together or not at all. Uses the session's single_joint build.
"""

from __future__ import annotations

import errno
import html
import os
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main
from zmpguard.runtime.errors import BuildError, DescriptionError, LibraryError, OutputError, ScenarioError


def cli(*args: str) -> tuple[int, str, str]:
    r = CliRunner().invoke(main, list(args))
    return r.exit_code, r.stdout, r.stderr


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def sj():
    from zmpguard.runtime.library import load_build

    return load_build("single_joint")


def _scenario(**over):
    base = {"name": "ok", "robot": "single_joint", "duration": 0.2, "dt": 0.001, "postures": {}}
    base.update(over)
    return base


# ------------------------------------------------------------------ names as paths
BAD_NAMES = [
    ("parent path", "../outside/pwn"),
    ("absolute path", "/tmp/pwn"),
    ("slash", "a/b"),
    ("mathtext", "a$\\frac{$b"),
    ("NUL", "a\x00b"),
    ("bidi override", "safe\u202egpj.exe"),
    ("dot-dot", ".."),
    ("dot", "."),
    ("leading dash", "-rf"),
    ("shell", "x; touch PWNED #"),
]


@pytest.mark.parametrize("case, name", BAD_NAMES, ids=[c for c, _ in BAD_NAMES])
def test_scenario_name_must_be_a_plain_stem(sj, case, name):
    from zmpguard.runtime.scenario import load_scenario_for

    with pytest.raises(ScenarioError) as ei:
        load_scenario_for(sj, _scenario(name=name))
    assert ei.value.field == "name"


@pytest.mark.parametrize("case, name", BAD_NAMES[:6], ids=[c for c, _ in BAD_NAMES[:6]])
def test_scenario_robot_must_be_a_plain_name(sj, case, name):
    from zmpguard.runtime.scenario import load_scenario_for

    with pytest.raises(ScenarioError) as ei:
        load_scenario_for(sj, _scenario(robot=name))
    assert ei.value.field == "robot"


def test_spatial_scenario_name_refused_too():
    from zmpguard.runtime.scenario_spatial import load_spatial_scenario

    with pytest.raises(ScenarioError) as ei:
        load_spatial_scenario({"name": "../x", "model": "spatial", "posture": {}})
    assert ei.value.field == "name"


def test_derived_stem_is_plain(sj, tmp_path):
    """Without a ``name`` the file's stem is used, made plain."""
    from zmpguard.runtime.scenario import load_scenario_for

    f = tmp_path / "my $x$ run\u202e.yaml"
    f.write_text("duration: 0.2\ndt: 0.001\npostures: {}\n")
    sc = load_scenario_for(sj, str(f))
    assert re.fullmatch(r"[A-Za-z0-9_.\-]+", sc.name) and sc.name == "my__x__run_"


def test_simulate_out_cannot_escape(sj, tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("name: ../outside/pwn\nrobot: single_joint\nduration: 0.2\npostures: {}\n")
    code, _, err = cli("simulate", "single_joint", "--scenario", str(f), "--out", str(tmp_path / "out"), "--plot")
    assert code == 2 and "name" in one_error_line(err)
    assert not (tmp_path / "outside").exists()


def test_description_text_must_be_text():
    from zmpguard.codegen.description import load_description

    d = load_description("single_joint").to_dict()
    d["description"] = []
    with pytest.raises(DescriptionError) as ei:
        load_description(d)
    assert ei.value.field == "description"


# ------------------------------------------------------------- hashed .casadi files
@pytest.fixture()
def sj_copy(sj, tmp_path):
    """A copy of the single_joint build folder to tamper with."""
    dst = tmp_path / sj.path.name
    shutil.copytree(sj.path, dst)
    return dst


def _interpreted(path: Path) -> str:
    import json

    m = json.loads((path / "manifest.json").read_text())
    return next(iter(m["interpreted"]))


def _tamper(kind: str, f: Path) -> None:
    data = f.read_bytes()
    if kind == "truncated":
        f.write_bytes(data[: len(data) // 2])
    elif kind == "flipped":
        b = bytearray(data)
        b[len(b) // 3] ^= 0x01
        f.write_bytes(bytes(b))
    elif kind == "empty":
        f.write_bytes(b"")
    elif kind == "external":  # a valid .casadi that dlopens another library
        import casadi as ca

        x = ca.SX.sym("x")
        ca.Function("f", [x], [x]).save(str(f))


@pytest.mark.parametrize("kind", ["truncated", "flipped", "empty", "external"])
def test_casadi_file_checked_before_loading(sj_copy, kind):
    from zmpguard.runtime.library import load_build

    name = _interpreted(sj_copy)
    _tamper(kind, sj_copy / "casadi" / f"{name}.casadi")
    b = load_build(sj_copy, rebuild="never")
    with pytest.raises(LibraryError) as ei:
        b.function(name)
    assert "casadi" in str(ei.value) and ("sha256" in str(ei.value) or "cannot read" in str(ei.value))
    assert ei.value.fix


def test_manifest_without_casadi_hashes_is_stale(sj_copy):
    import json

    from zmpguard.runtime.manifest import validate_build_dir

    m = json.loads((sj_copy / "manifest.json").read_text())
    del m["casadi_sha256"]
    (sj_copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(LibraryError, match="casadi_sha256"):
        validate_build_dir(sj_copy)


def test_untampered_casadi_loads_and_matches_compiled(sj_copy, sj):
    """The hash-checked deserialization gives the same function as the library."""
    from zmpguard.runtime.library import load_build

    b = load_build(sj_copy, rebuild="never", backend="interpreter")
    rng = np.random.default_rng(0)
    args = [rng.normal(size=sj.function("controller").nnz_in(i)) for i in range(3)]
    want = sj.function("controller")(*args)
    got = b.function("controller")(*args)
    for w, g in zip(want, got):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------- the build lock
@pytest.mark.parametrize("where", ["file", "folder"])
def test_build_lock_never_follows_a_symlink(tmp_path, where):
    from zmpguard.codegen.build import key_lock
    from zmpguard.runtime.manifest import LOCK_DIR

    root = tmp_path / "root"
    root.mkdir()
    target = tmp_path / "victim"
    if where == "file":
        (root / LOCK_DIR).mkdir()
        os.symlink(target, root / LOCK_DIR / "x.lock")
    else:
        target.mkdir()
        os.symlink(target, root / LOCK_DIR)
    with pytest.raises(BuildError, match="symbolic link"):
        with key_lock(root, "x"):
            pass
    assert not (target.exists() if where == "file" else (target / "x.lock").exists())


def _final_name(robot: str) -> str:
    from zmpguard.codegen.description import load_description
    from zmpguard.codegen.key import BuildOptions, build_key, compiler_identity
    from zmpguard.runtime.manifest import build_dir_name

    desc = load_description(robot)
    return build_dir_name(desc.name, build_key(desc, BuildOptions(), compiler_identity()))


def test_dangling_symlink_at_build_path_names_the_link(tmp_path):
    from zmpguard.codegen.build import build

    root = tmp_path / "root"
    root.mkdir()
    link = root / _final_name("single_joint")
    os.symlink(tmp_path / "nowhere", link)
    with pytest.raises(BuildError) as ei:
        build("single_joint", root)
    assert str(link) in str(ei.value) and "symbolic link" in str(ei.value)
    assert ".zmpguard~tmp" not in str(ei.value)
    assert not [p for p in root.iterdir() if p.name.startswith(".zmpguard~tmp")]


def test_publish_over_a_symlink_removes_the_link_not_its_target(tmp_path):
    from zmpguard.codegen.build import _publish

    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    tmp = tmp_path / "root" / ".zmpguard~tmp-x"
    tmp.mkdir(parents=True)
    final = tmp_path / "root" / "x-000000000000"
    os.symlink(target, final)
    path, ours = _publish(tmp, final, force=True, require_library=True)
    assert ours and path.is_dir() and not path.is_symlink()
    assert (target / "keep.txt").read_text() == "mine"
    assert not [p for p in (tmp_path / "root").iterdir() if p.name.startswith(".zmpguard~old")]


# ------------------------------------------------------------ the report's recipe
@pytest.fixture(scope="module")
def short_run(sj):
    from zmpguard.runtime.scenario import load_scenario_for
    from zmpguard.runtime.simulate import simulate

    import yaml

    from zmpguard.runtime.bundled import bundled_text

    data = yaml.safe_load(bundled_text("zmpguard.runtime", "scenarios", "single_joint_push"))
    return simulate(sj, load_scenario_for(sj, {**data, "duration": 0.6, "pushes": data["pushes"][:1]}))


@pytest.mark.parametrize("name", ["x; touch PWNED #", "$(touch PWNED)", "`id`", "a\nrm -rf ~", "a'b\"c"])
def test_reproduce_block_quotes_every_word(short_run, name):
    import dataclasses

    from zmpguard.runtime.report import _reproduce_section

    r = dataclasses.replace(short_run, description={**short_run.description, "name": name},
                            scenario=dataclasses.replace(short_run.scenario, name=name))
    block = re.search(r"<pre><code>(.*?)</code></pre>", _reproduce_section([r], None, ""), re.S).group(1)
    lines = html.unescape(block).split("\n")
    assert len(lines) == 3  # the comment, simulate, report: a newline in a name starts no command
    flat = " ".join(name.splitlines())
    assert shlex.quote(f"{flat}.yaml") in lines[1]
    words = shlex.split(lines[1])
    assert words[:2] == ["zmpguard", "simulate"] and words[2] == f"{' '.join(name.splitlines())}.yaml"
    assert words[3:5] == ["--scenario", f"{' '.join(name.splitlines())}.yaml"]
    assert shlex.split(lines[2])[2] == f"out/{' '.join(name.splitlines())}_invariance.npz"


def test_bidi_controls_are_shown_as_codes():
    from zmpguard.runtime.report import escape

    out = escape("evil\u202etxt.exe\u2066")
    assert "\u202e" not in out and "\u2066" not in out and "&lt;U+202E&gt;" in out


# ------------------------------------------------------------------ output targets
@pytest.mark.parametrize("kind", ["symlink", "dangling symlink", "device", "fifo", "folder", "missing folder"])
def test_atomic_write_refuses_non_regular_targets(tmp_path, kind):
    from zmpguard.runtime.files import atomic_write_text

    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    p = tmp_path / "out.yaml"
    if kind == "symlink":
        os.symlink(victim, p)
    elif kind == "dangling symlink":
        os.symlink(tmp_path / "nowhere", p)
    elif kind == "device":  # a device node of its own: a broken writer must never replace /dev/null
        import stat as _stat

        try:
            os.mknod(p, _stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except (PermissionError, OSError):
            pytest.skip("cannot make a device node here (not root)")
    elif kind == "fifo":
        os.mkfifo(p)
    elif kind == "folder":
        p.mkdir()
    else:
        p = tmp_path / "missing" / "dir" / "o.yaml"
    with pytest.raises(OutputError) as ei:
        atomic_write_text(p, "x")
    assert str(p) in str(ei.value) and ".tmp" not in str(ei.value)
    assert victim.read_text() == "keep"
    if kind == "symlink":
        assert p.is_symlink()
    if kind == "device":
        assert p.is_char_device()
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("cmd", [
    ["import", "robot.urdf", "--stance-link", "foot", "-o"],
    ["scenario", "init", "single_joint", "-o"],
    ["report", "RUN", "-o"],
    ["animate", "RUN", "-o"],
])
@pytest.mark.heavy
def test_cli_o_onto_a_symlink_refused(tmp_path, cmd, short_run):
    if "RUN" in cmd:
        cmd = [str(short_run.save(tmp_path, "run")["npz"]) if c == "RUN" else c for c in cmd]
    victim = tmp_path / "victim"
    victim.write_text("keep")
    link = tmp_path / ("link.gif" if cmd[0] == "animate" else "link.html" if cmd[0] == "report" else "link.yaml")
    os.symlink(victim, link)
    code, _, err = cli(*cmd, str(link))
    assert code == 2 and str(link) in one_error_line(err)
    assert link.is_symlink() and victim.read_text() == "keep"


def test_import_refuses_existing_without_force(tmp_path):
    out = tmp_path / "o.yaml"
    out.write_text("keep")
    code, _, err = cli("import", str(tmp_path / "r.urdf"), "--stance-link", "foot", "-o", str(out))
    line = one_error_line(err)
    assert code == 2 and "exists" in line and "--force" in line and out.read_text() == "keep"


def test_import_o_in_missing_folder_names_the_target(tmp_path):
    out = tmp_path / "missing" / "dir" / "o.yaml"
    code, _, err = cli("import", str(tmp_path / "r.urdf"), "--stance-link", "foot", "-o", str(out))
    line = one_error_line(err)
    assert code == 2 and str(out) in line and ".tmp" not in line


# --------------------------------------------------------- all outputs or none
def test_publish_together_is_all_or_none(tmp_path):
    from zmpguard.runtime.files import atomic_write_text, publish_together, staged

    (tmp_path / "a.txt").write_text("old a")

    def full(f):
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OutputError) as ei:
        with publish_together():
            atomic_write_text(tmp_path / "a.txt", "new a")
            assert staged(tmp_path / "a.txt").read_text() == "new a"
            from zmpguard.runtime.files import atomic_write

            atomic_write(tmp_path / "b.txt", full)
    assert str(tmp_path / "b.txt") in str(ei.value) and "no space" in str(ei.value)
    assert (tmp_path / "a.txt").read_text() == "old a" and not (tmp_path / "b.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_result_save_publishes_nothing_on_a_full_disk(short_run, tmp_path, monkeypatch):
    import csv

    class Full:
        def __init__(self, f):
            pass

        def writerow(self, row):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(csv, "writer", Full)
    with pytest.raises(OutputError) as ei:
        short_run.save(tmp_path, "run")
    assert "run.csv" in str(ei.value)
    assert list(tmp_path.iterdir()) == []
