"""Issue 29, command options: non-finite, huge, negative or mistyped values are refused up
front in one line that names the option (exit 2), never a hang, a traceback or a
misleading message. Each row is a case the hostile tester tried; only the single_joint
build (the session's) is loaded, and no case runs a study."""

from __future__ import annotations

import os
import re
import threading
from pathlib import Path

import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main

SMALL_URDF = Path(__file__).with_name("test_urdf_import.py")


def _small_urdf() -> str:
    text = SMALL_URDF.read_text()
    return re.search(r'_SMALL = """(.*?)"""', text, re.S).group(1)


def run(args: list[str], seconds: float = 60.0):
    box = {}
    th = threading.Thread(target=lambda: box.setdefault("r", CliRunner().invoke(main, args)), daemon=True)
    th.start()
    th.join(seconds)
    assert not th.is_alive(), f"hung: {args}"
    return box["r"]


def refused(args: list[str], *words: str) -> str:
    r = run(args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2, (args, r.exit_code, r.stderr, r.stdout, r.exception)
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, r.stderr)
    assert "Traceback" not in r.stderr and "out of memory" not in lines[0], lines[0]
    for w in words:
        assert w in lines[0], (args, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    import yaml

    from zmpguard.runtime.bundled import bundled_text
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.scenario import load_scenario_for
    from zmpguard.runtime.simulate import simulate

    d = tmp_path_factory.mktemp("opts")
    sj = load_build("single_joint")
    data = yaml.safe_load(bundled_text("zmpguard.runtime", "scenarios", "single_joint_push"))
    res = simulate(sj, load_scenario_for(sj, {**data, "duration": 0.6, "pushes": data["pushes"][:1]}))
    out = {"npz": str(res.save(d, "run")["npz"]), "dir": d}
    os.mkfifo(d / "fifo.yaml")
    out["fifo"] = str(d / "fifo.yaml")
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    (d / "bomb.yaml").write_text(bomb)
    out["bomb"] = str(d / "bomb.yaml")
    (d / "dup.yaml").write_text("impulse: {uniform: [0, 1]}\nimpulse: {uniform: [0, 2]}\n")
    out["dup"] = str(d / "dup.yaml")
    (d / "small.urdf").write_text(_small_urdf())
    out["urdf"] = str(d / "small.urdf")
    return out


SJ = ["single_joint"]

OPTION_CASES = [
    ("limit --tol nan", ["limit", *SJ, "--tol", "nan"], ("--tol",)),
    ("limit --tol 0", ["limit", *SJ, "--tol", "0"], ("--tol",)),
    ("limit --tol -1", ["limit", *SJ, "--tol", "-1"], ("--tol",)),
    ("limit --max -5", ["limit", *SJ, "--max", "-5"], ("--max",)),
    ("limit --max nan", ["limit", *SJ, "--max", "nan"], ("--max",)),
    ("limit --max 1e308", ["limit", *SJ, "--max", "1e308"], ("--max",)),
    ("limit --push 7", ["limit", *SJ, "--push", "7"], ("--push",)),
    ("margins --tol 1e-300", ["margins", *SJ, "--tol", "1e-300"], ("--tol", "halvings")),
    ("margins --directions 1e7", ["margins", *SJ, "--directions", "10000000"], ("--directions",)),
    ("capture --impulse nan", ["capture", *SJ, "--impulse", "nan"], ("--impulse",)),
    ("capture --impulse 1e308", ["capture", *SJ, "--impulse", "1e308"], ("--impulse",)),
    ("phase --zmp nan", ["phase", *SJ, "--zmp", "nan"], ("--zmp",)),
    ("phase --horizon 1e308", ["phase", *SJ, "--zmp", "0", "--horizon", "1e308"], ("--horizon",)),
    ("phase --horizon 1e5", ["phase", *SJ, "--zmp", "0", "--horizon", "1e5"], ("--horizon",)),
    ("phase --switch-at nan", ["phase", *SJ, "--zmp", "0", "--switch-at", "nan"], ("--switch-at",)),
    ("bench step_calls=abc", ["bench", "--set", "step_calls=abc"], ("step_calls",)),
    ("bench repeats=-3", ["bench", "--set", "repeats=-3"], ("repeats",)),
    ("bench step_calls=1e12", ["bench", "--set", "step_calls=1e12"], ("step_calls",)),
    ("montecarlo --samples 1e9", ["montecarlo", *SJ, "--samples", "1000000000"], ("--samples",)),
    ("montecarlo --bins 1e9", ["montecarlo", *SJ, "--samples", "2", "--bins", "1000000000"], ("--bins",)),
    ("margins --workers 10000", ["margins", *SJ, "--workers", "10000"], ("--workers",)),
    ("montecarlo --workers 10000", ["montecarlo", *SJ, "--samples", "2", "--workers", "10000"], ("--workers",)),
]


@pytest.mark.parametrize("case, args, words", OPTION_CASES, ids=[c[0] for c in OPTION_CASES])
def test_option_refused_in_one_line(case, args, words):
    refused(args, *words)


@pytest.mark.parametrize("flag, value", [("--fps", "1e308"), ("--fps", "100000"), ("--speed", "1e-300"),
                                         ("--fps", "nan"), ("--speed", "-1")])
def test_animate_flags_bounded(files, tmp_path, flag, value):
    refused(["animate", files["npz"], "-o", str(tmp_path / "a.gif"), flag, value], flag)
    assert not list(tmp_path.iterdir())


def test_animate_frames_bounded_from_the_count(files, tmp_path):
    line = refused(["animate", files["npz"], "-o", str(tmp_path / "a.gif"), "--fps", "240", "--speed", "0.001"],
                   "frames")
    assert "10,000" in line


@pytest.mark.parametrize("which", ["fifo", "/dev/zero", "bomb", "dup"])
def test_distribution_through_the_input_layer(files, which):
    path = files.get(which, which)
    line = refused(["montecarlo", *SJ, "--samples", "2", "--distribution", path], path)
    if which == "dup":
        assert "duplicate key" in line
    if which == "bomb":
        assert "alias" in line


def test_distribution_reads_yaml_12_numbers(files):
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.montecarlo import load_distribution
    from zmpguard.runtime.scenario import load_scenario_for

    p = files["dir"] / "num.yaml"
    p.write_text("impulse: {uniform: [0, 5e-1]}\n")
    sj = load_build("single_joint")
    d = load_distribution(str(p), sj, load_scenario_for(sj, "single_joint_push"))
    assert d.impulse == ("uniform", (0.0, 0.5))


IMPORT_CASES = [
    ("--lock nan", ["--lock", "hip=nan"], "--lock hip"),
    ("--lock 1e308", ["--lock", "hip=1e308"], "--lock hip"),
    ("--axis-tolerance nan", ["--axis-tolerance", "nan"], "--axis-tolerance"),
    ("--axis-tolerance -1", ["--axis-tolerance", "-1"], "--axis-tolerance"),
    ("--ground-z nan", ["--ground-z", "nan"], "--ground-z"),
    ("--ground-z 1e308", ["--ground-z", "1e308"], "--ground-z"),
    ("--motor-K hip=nan", ["--motor-K", "hip=nan"], "--motor-K"),
]


@pytest.mark.parametrize("case, extra, word", IMPORT_CASES, ids=[c[0] for c in IMPORT_CASES])
def test_import_options_named(files, tmp_path, case, extra, word):
    line = refused(["import", files["urdf"], "--stance-link", "foot", *extra, "-o", str(tmp_path / "o.yaml")], word)
    assert "no joint is kept" not in line and "links[0]" not in line


@pytest.mark.parametrize("which", ["fifo", "/dev/zero"])
def test_import_urdf_not_a_regular_file(files, tmp_path, which):
    path = {"fifo": files["fifo"], "/dev/zero": "/dev/zero"}[which]
    line = refused(["import", path, "--stance-link", "foot", "-o", str(tmp_path / "o.yaml")], path)
    assert "no such" not in line


@pytest.mark.parametrize("case", ["duplicate link", "no joints"])
def test_urdf_real_cause_named(case):
    from zmpguard.codegen.description import RobotDescription
    from zmpguard.runtime.errors import DescriptionError

    if case == "duplicate link":
        text = ('<robot name="r"><link name="a"/><link name="b"/><link name="b"/>'
                '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/></joint>'
                '<joint name="j2" type="revolute"><parent link="b"/><child link="b"/><axis xyz="0 1 0"/></joint>'
                '</robot>')
        word = "two <link> elements are named 'b'"
    else:
        text = '<robot name="r"><link name="a"/></robot>'
        word = "no <joint>"
    with pytest.raises(DescriptionError) as ei:
        RobotDescription.from_urdf(text, support=(-0.1, 0.1) if case == "no joints" else None)
    assert word in str(ei.value) and "support interval" not in str(ei.value)


@pytest.mark.mujoco
def test_validate_margin_advice():
    pytest.importorskip("mujoco")
    line = refused(["validate", *SJ, "--margin", "-1"], "--margin")
    assert "smaller" not in line


@pytest.mark.mujoco
def test_validate_dt_advice():
    pytest.importorskip("mujoco")
    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.scenario import load_scenario_for
    from zmpguard.runtime.validate import MujocoEngine, run_mujoco

    sj = load_build("single_joint")
    import yaml

    from zmpguard.runtime.bundled import bundled_text

    data = yaml.safe_load(bundled_text("zmpguard.runtime", "scenarios", "single_joint_push"))
    sc = load_scenario_for(sj, {**data, "dt": 0.00075, "duration": 0.6, "pushes": []})
    with pytest.raises(ScenarioError) as ei:
        run_mujoco(MujocoEngine(sj), sc)
    assert ei.value.field == "dt" and "scenario's dt" in str(ei.value) and "timestep that divides" not in str(ei.value)
