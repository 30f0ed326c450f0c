"""Tests of ``zmpguard generate`` (click CliRunner)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main
from zmpguard.runtime.library import load_build
from zmpguard.runtime.manifest import LOCK_DIR

THREE_LINK = """\
name: three_link
gravity: 9.81
support: [-0.08, 0.12]
links:
  - name: foot
    mass: 0.5
    com: [0.02, 0.02]
    inertia: 0.001
    points: {heel: [-0.08, 0.0], toe: [0.12, 0.0]}
  - name: shank
    parent: foot
    joint: {name: ankle, origin: [0.0, 0.05], limits: [-1.0, 1.0], K: 80.0}
    mass: 2.0
    com: [0.0, 0.2]
    inertia: 0.01
    points: {knee: [0.0, 0.4]}
  - name: thigh
    parent: shank
    joint: {name: knee, origin: [0.0, 0.4], limits: [-2.0, 0.1]}
    mass: 4.0
    com: [0.0, 0.2]
    inertia: 0.03
  - name: torso
    parent: thigh
    joint: {name: hip, origin: [0.0, 0.4], axis: -y}
    mass: 10.0
    com: [0.0, 0.3]
    inertia: 0.2
    points: {head: [0.0, 0.6]}
"""


@pytest.fixture()
def yaml_robot(tmp_path: Path) -> Path:
    p = tmp_path / "three_link.yaml"
    p.write_text(THREE_LINK)
    return p


def _run(*args: str, env: dict | None = None):
    return CliRunner().invoke(main, list(args), env=env, catch_exceptions=False)


#: what these tests check (the JSON, the reuse, --force, the URDF path) does not depend on the
#: optimisation level, and -O0 compiles the generated units several times faster
O0 = ("--opt-level", "0")


@pytest.mark.build
def test_generate_yaml_json_and_reuse(yaml_robot, tmp_path):
    root = tmp_path / "root"
    res = _run("generate", str(yaml_robot), "-o", str(root), "--json", *O0)
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert set(data) >= {"path", "key", "reused", "generate_s", "compile_s", "robot", "functions"}
    assert data["robot"] == "three_link" and data["reused"] is False and data["compile_s"] > 0
    assert "closed_loop" in data["functions"]
    assert Path(data["path"]) == root / f"three_link-{data['key'][:12]}"
    again = json.loads(_run("generate", str(yaml_robot), "-o", str(root), "--json", *O0).output)
    assert again["reused"] is True and again["path"] == data["path"] and again["compile_s"] == 0
    text = _run("generate", str(yaml_robot), "-o", str(root), *O0).output
    assert data["key"][:12] in text and "reused" in text and data["path"] in text
    b = load_build(data["path"])
    assert b.n == 3 and b.joint_names == ["ankle", "knee", "hip"]
    xp, _ = b.simulate(np.zeros(9), np.zeros(12), b.pack("param", dict(
        KP=1000, KD=300, KA=30, w=1, y_l=-0.07, y_u=0.11, law=2, switching=1, dt=0.002, gamma=0,
        sing_tol=1e-12)), 20)
    assert np.isfinite(xp).all()


@pytest.mark.build
def test_generate_force_and_opt_level(yaml_robot, tmp_path):
    root = tmp_path / "root"
    a = json.loads(_run("generate", str(yaml_robot), "-o", str(root), "--json", *O0).output)
    b = json.loads(_run("generate", str(yaml_robot), "-o", str(root), "--json", *O0, "--force").output)
    assert a["key"] == b["key"] and b["reused"] is False
    assert [p.name for p in root.iterdir() if p.name != LOCK_DIR] == [Path(a["path"]).name]
    assert "-O0" in load_build(a["path"]).manifest["flags"]


def test_generate_missing_compiler(yaml_robot, tmp_path):
    res = CliRunner().invoke(main, ["generate", str(yaml_robot), "-o", str(tmp_path)],
                             env={"CC": "/nonexistent"})
    assert res.exit_code == 2
    assert "/nonexistent" in res.output and "compiler" in res.output


def test_generate_bad_description(tmp_path):
    res = CliRunner().invoke(main, ["generate", "no_such_robot", "-o", str(tmp_path)])
    assert res.exit_code == 2 and "bundled" in res.output


@pytest.mark.skipif(importlib.util.find_spec("zmpguard.codegen.urdf") is None, reason="URDF import not available")
@pytest.mark.build
def test_generate_urdf(yaml_robot, tmp_path):
    from zmpguard.codegen.description import load_description

    desc = load_description(yaml_robot)
    urdf = tmp_path / "three_link.urdf"
    urdf.write_text(desc.to_urdf())
    root = tmp_path / "root"
    res = _run("generate", str(urdf), "-o", str(root), "--json", "--support", "-0.08", "0.12", *O0)
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    b = load_build(data["path"])
    assert b.n == 3 and b.support == (-0.08, 0.12)
