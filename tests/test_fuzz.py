"""Property-based fuzzing of the input edges (the cases come from tests/fuzz_inputs.py).

For the API: a ZmpguardError, or a model that passes the validity check at 64
more random postures (or a scenario). For the CLI (in-process, plus a few real
subprocesses): exit 0, or exit 2 with exactly one ``error:`` line of at most
2,000 characters naming the field or the file, no traceback, within 5 s.

The default suite runs a few hundred derandomised cases; ``pytest -m slow`` runs
thousands.
"""

from __future__ import annotations

import logging
import random
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from fuzz_inputs import LIMIT_S, check_cli, make_case, run_api, run_cli
from fuzz_surfaces import SURFACES, Failure, run_case

_FAST = dict(deadline=None, derandomize=True, database=None,
             suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                    HealthCheck.data_too_large])
_SLOW = dict(_FAST, derandomize=False)


@pytest.fixture(autouse=True)
def _quiet():
    logging.disable(logging.WARNING)  # expected warnings (blends past the end, build generation)
    yield
    logging.disable(logging.NOTSET)


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def fuzz_builds(build_root) -> str:
    """The session's build root (shared with the other tests, so nothing compiles
    twice), holding the robots the scenario cases simulate."""
    from zmpguard.runtime.library import load_build

    root = build_root
    for robot in ("single_joint", "humanoid8"):
        load_build(robot, build_root=root)
    return str(root)


def _api(kind: str, rnd: random.Random, folder: Path) -> None:
    event(run_api(make_case(kind, rnd), folder))


@pytest.mark.parametrize("kind, n", [("description", 150), ("urdf", 100), ("scenario", 150)])
@pytest.mark.heavy
def test_api_never_crashes(kind, n, fuzz_dir):
    @settings(max_examples=n, **_FAST)
    @given(rnd=st.randoms(use_true_random=False))
    def run(rnd):
        _api(kind, rnd, fuzz_dir)

    run()


@pytest.mark.parametrize("kind, n", [("description", 60), ("urdf", 40), ("scenario", 60)])
def test_cli_one_error_line(kind, n, fuzz_dir, fuzz_builds):
    @settings(max_examples=n, **_FAST)
    @given(rnd=st.randoms(use_true_random=False))
    def run(rnd):
        event(run_cli(make_case(kind, rnd), fuzz_dir, fuzz_builds))

    run()


def _surface(surface: str, **cfg) -> None:
    @settings(**cfg)
    @given(rnd=st.randoms(use_true_random=False))
    def run(rnd):
        try:
            event(run_case(surface, rnd))
        except Failure as exc:
            raise AssertionError(str(exc)) from exc

    run()


@pytest.mark.parametrize("surface", list(SURFACES))
def test_hardened_surfaces(surface):
    """Issue 29's surfaces (saved runs, the plug-in controller, raw parameter vectors, option
    checks, distributions, scenario names): refused in one line or sound, never a traceback
    or a hang (tests/fuzz_surfaces.py; 40 derandomised cases each here, thousands with -m slow)."""
    _surface(surface, max_examples=40, **_FAST)


@pytest.mark.slow
@pytest.mark.parametrize("surface", list(SURFACES))
def test_hardened_surfaces_thousands(surface):
    _surface(surface, max_examples=1000, **_SLOW)


@pytest.mark.parametrize("seed", range(4))
def test_cli_subprocess(seed, tmp_path, fuzz_builds):
    """A few real processes: the console entry point, the real stderr, a wall-clock limit."""
    rnd = random.Random(seed)
    kind = ("description", "urdf", "scenario", "description")[seed]
    case = make_case(kind, rnd)
    path = tmp_path / f"case{case.suffix}"
    path.write_bytes(case.content)
    if kind == "scenario":
        args = ["simulate", case.robot, "--scenario", str(path), "--json", "--build-dir", fuzz_builds]
    else:
        args = ["scenario", "init", str(path), "-o", str(tmp_path / "out.yaml")]
        if kind == "urdf":
            args += ["--support", "0", "0.3"]
    proc = subprocess.run([sys.executable, "-m", "zmpguard", *args], capture_output=True, text=True,
                          timeout=LIMIT_S + 25)  # + the interpreter's start-up on a loaded machine
    check_cli(proc.returncode, proc.stderr, proc.stdout + proc.stderr, path)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["description", "urdf", "scenario"])
def test_api_never_crashes_thousands(kind, fuzz_dir):
    @settings(max_examples=3000, **_SLOW)
    @given(rnd=st.randoms(use_true_random=False))
    def run(rnd):
        _api(kind, rnd, fuzz_dir)

    run()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["description", "urdf", "scenario"])
def test_cli_one_error_line_thousands(kind, fuzz_dir, fuzz_builds):
    @settings(max_examples=1000, **_SLOW)
    @given(rnd=st.randoms(use_true_random=False))
    def run(rnd):
        event(run_cli(make_case(kind, rnd), fuzz_dir, fuzz_builds))

    run()
