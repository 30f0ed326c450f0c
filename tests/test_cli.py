"""The command line's edges: one build-folder flag, --json everywhere, --version,
``python -m zmpguard``, contradictory flags, unwritable outputs, ``--law off``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from zmpguard.cli.main import COMMANDS, main
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.scenario import default_scenario

#: the commands that build or load a compiled build
LOADS = ["generate", "simulate", "demo", "limit", "phase", "bench", "margins", "montecarlo", "validate", "robustness",
         "failure", "capture", "actuators"]


def _help(cmd: str) -> str:
    r = CliRunner().invoke(main, [cmd, "--help"])
    assert r.exit_code == 0, r.output
    if cmd == "scenario":  # a group: its subcommand carries the options
        r = CliRunner().invoke(main, [cmd, "init", "--help"])
        assert r.exit_code == 0, r.output
    return r.output


@pytest.mark.parametrize("cmd", sorted(COMMANDS))
def test_every_command_has_json_and_one_build_flag(cmd):
    text = _help(cmd)
    assert "--json" in text
    assert ("--build-dir" in text) == (cmd in LOADS)
    if cmd in LOADS:
        assert "--build-root" not in text  # deprecated spellings of --build-dir are hidden
        # -o/--output is the one file a command writes (tests/test_cli_out.py); generate's
        # deprecated -o/--output (= --build-dir) stays hidden
        assert cmd != "generate" or "--output" not in text


@pytest.mark.compile  # its own folder: it compiles (or rebuilds) on purpose
def test_deprecated_build_flag_spellings_still_work(tmp_path):
    root = tmp_path / "root"
    # -O0: the spellings do not depend on it, and it compiles several times faster
    r = CliRunner().invoke(main, ["generate", "single_joint", "-o", str(root), "--json", "--opt-level", "0"])
    assert r.exit_code == 0, r.output
    a = json.loads(r.output)
    r = CliRunner().invoke(main, ["generate", "single_joint", "--build-dir", str(root), "--json", "--opt-level", "0"])
    b = json.loads(r.output)
    assert Path(a["path"]).parent == root and b["path"] == a["path"] and b["reused"]


def test_version():
    r = CliRunner().invoke(main, ["--version"])
    assert r.exit_code == 0 and r.output.startswith("zmpguard ") and r.output.split()[1][0].isdigit()


@pytest.mark.heavy
def test_python_dash_m_zmpguard():
    out = subprocess.run([sys.executable, "-m", "zmpguard", "--version"], capture_output=True, text=True,
                         check=True, cwd=os.path.expanduser("~")).stdout
    assert out.startswith("zmpguard ")
    out = subprocess.run([sys.executable, "-m", "zmpguard", "robots", "--json"], capture_output=True, text=True,
                         check=True).stdout
    assert {r["name"] for r in json.loads(out)} >= {"single_joint", "humanoid8"}


@pytest.mark.parametrize("args, says", [
    (["plot", "/"], "Invalid value for 'RESULT'"),
    (["simulate", "single_joint", "--law", "bogus"], "'bogus' is not one of"),
    (["nosuch"], "No such command 'nosuch'"),
    (["simulate"], "Missing argument 'ROBOT'"),
    (["robots", "--bogus"], "No such option '--bogus'"),
    (["scenario", "init"], "Missing argument"),
])
def test_usage_errors_are_one_line(args, says):
    """click's own usage errors (a bad choice, a missing argument, an unknown option) are one
    line naming the cause and the command's help, exit status 2, like every other refusal."""
    r = subprocess.run([sys.executable, "-m", "zmpguard", *args], capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], r.stderr
    assert "--help" in lines[0]


def test_help_and_version_exit_zero():
    for args in (["--help"], ["simulate", "--help"], ["--version"]):
        r = subprocess.run([sys.executable, "-m", "zmpguard", *args], capture_output=True, text=True)
        assert r.returncode == 0 and r.stdout and r.stderr == ""


def test_contradictory_flags_refused():
    r = CliRunner().invoke(main, ["simulate", "single_joint", "--no-invariance", "--law", "nearest"])
    assert r.exit_code == 2 and "--no-invariance contradicts --law nearest" in r.output
    r = CliRunner().invoke(main, ["phase", "single_joint", "--zmp", "0", "--law", "weighted",
                                  "--scenario", "single_joint_push"])
    assert r.exit_code == 2 and "contradicts --scenario" in r.output


@pytest.mark.heavy
def test_law_off_is_no_invariance(tmp_path):
    r1 = CliRunner().invoke(main, ["simulate", "single_joint", "--law", "off", "--json"])
    r2 = CliRunner().invoke(main, ["simulate", "single_joint", "--no-invariance", "--json"])
    assert r1.exit_code == 0 and r2.exit_code == 0, r1.output + r2.output
    a, b = json.loads(r1.output), json.loads(r2.output)
    assert a["law"] == b["law"] == "off"
    assert a["zmp_max"] == b["zmp_max"] and a["corrective_fraction"] == b["corrective_fraction"] == 0
    r = CliRunner().invoke(main, ["phase", "single_joint", "--zmp", "0.05", "--law", "off", "--json",
                                  "--out", str(tmp_path / "p.png")])
    assert r.exit_code == 0, r.output
    assert "corrective_mode" not in json.loads(r.output)


@pytest.mark.parametrize("args", [
    ["simulate", "single_joint", "--out"],
    ["phase", "single_joint", "--zmp", "0.05", "-o"],
])
def test_unwritable_out_is_one_line(tmp_path, args):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    target = blocker / "sub" / ("fig.png" if args[0] == "phase" else "")
    r = CliRunner().invoke(main, args + [str(target)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    option = "-o/--output" if args[0] == "phase" else "--out"
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}") and "fix:" in lines[0], r.output


@pytest.mark.heavy
def test_simulate_json_lists_files(tmp_path):
    r = CliRunner().invoke(main, ["simulate", "single_joint", "--out", str(tmp_path), "--plot", "--json"])
    assert r.exit_code == 0, r.output
    files = json.loads(r.output)["files"]
    assert any(k.startswith("figure.") for k in files) and all(Path(v).is_file() for v in files.values())
    npz = next(v for v in files.values() if v.endswith(".npz"))
    r = CliRunner().invoke(main, ["plot", npz, "--out", str(tmp_path / "again"), "--json"])
    assert r.exit_code == 0, r.output
    figs = json.loads(r.output)["figures"]
    assert figs and all(Path(v).is_file() and Path(v).parent == tmp_path / "again" for v in figs.values())


def test_library_messages_name_no_cli_flag():
    with pytest.raises(ScenarioError) as ei:
        default_scenario("no_such_robot")
    assert "--" not in str(ei.value)


@pytest.mark.heavy
def test_demo_json_includes_figure_paths(tmp_path):
    r = CliRunner().invoke(main, ["demo", "--robot", "single_joint", "--scenario", "single_joint_push",
                                  "--out", str(tmp_path), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert set(d) >= {"invariance", "nominal", "files"}
    figs = {k: v for k, v in d["files"].items() if k.startswith("figure.")}
    assert len(figs) == 5 and all(Path(v).is_file() for v in figs.values())
