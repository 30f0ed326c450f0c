"""Test tiers: markers that name what a test needs, the fast tier, one build folder per run.

Hooks imported by ``conftest.py``. The markers are registered in ``pyproject.toml``:

* ``build``: the test compiles or loads the build of a big robot (humanoid8, the
  imported Talos, the small 3-D robot, ...): a cold compile takes tens of seconds.
* ``compile``: the test compiles generated C outside the run's shared build folder (a
  forced or concurrent rebuild, a killed compiler, its own folder): seconds each, every run.
* ``mujoco``: the test runs MuJoCo. ``pinocchio``: it checks against Pinocchio.
* ``browser``: it renders the HTML report in headless Chromium.
* ``docs``: it builds the documentation site (``mkdocs build --strict``, tens of seconds).
* ``heavy``: it takes more than about a second of one core on its own though it needs none
  of the above (an end-to-end CLI run, a numerical sweep, a fuzz batch, a local Dask cluster,
  a child pytest): the CI tier runs it, the fast tier leaves it out. Registered here.
* ``slow``: long studies and large fuzz batches, run on demand.
* ``fast``: given here to every test with none of ``build``, ``compile``, ``mujoco``,
  ``browser``, ``docs``, ``heavy`` and ``slow``.

The tiers (each command from the checkout):

* fast: ``python -m pytest -q tests -m fast`` (a developer's loop, about a minute);
* CI: ``python -m pytest -q tests`` (everything but ``slow``; what ``.ci/run`` runs);
* slow studies: ``python -m pytest -q tests -m slow``; all: ``-m ""``.

Markers are kept honest at run time: a test without ``build`` that asks for the build
of a big robot (more than :data:`BIG_BUILD` CasADi instructions, compiled or reused),
or a test without ``mujoco`` that starts MuJoCo through zmpguard, fails in the fast
tier and says to mark it, so the fast tier never compiles a big robot nor runs MuJoCo;
in the other tiers it is a :class:`TierWarning` (``ZMPGUARD_STRICT_TIERS=1``: a failure).

Each test's CPU time (its process and the child processes it waited for, so it does not grow
with the machine's load as wall time does) is measured: a fast-tier run lists the tests above
:data:`FAST_CPU_S` at its end (mark them ``heavy``), and ``$ZMPGUARD_TIER_TIMES=FILE`` writes
every test's CPU and wall seconds and markers there as JSON (to choose the markers from).

One build folder per run: ``$ZMPGUARD_BUILD_DIR`` when set (a developer's warm folder),
else a fresh temporary folder removed at the end. The ``build_root`` fixture and every
build by name (``load_build("humanoid8")``, the CLI in process or in a subprocess) use
it, so each robot is compiled once per run.

The tests that need no build run first, and a run that selects at least :data:`PREBUILD_MIN`
build tests starts ``prebuild.py`` beside them: it makes the shared builds on the core the
serial test process leaves idle, so the build tests find them made (``$ZMPGUARD_PREBUILD=0``
turns it off). Tests do not depend on their order; this one only saves the cold builds' wait.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Mapping

import pytest

__all__ = ["BIG_BUILD", "FAST_CPU_S", "FIXTURE_MARKS", "PREBUILD_MIN", "TierWarning", "pytest_configure",
           "pytest_unconfigure", "pytest_collection_modifyitems", "pytest_collection_finish", "pytest_runtest_protocol",
           "run_build_root"]

#: CasADi instructions (all functions of a build, after CSE) above which a build counts as
#: big: single_joint has about 1,300, the small 3-D robot 6,700, humanoid8 14,000 to 27,000
BIG_BUILD = 3000

#: fixtures that hand a test a big robot's build (or a scenario on one): the test needs ``build``
FIXTURE_MARKS: Mapping[str, str] = {name: "build" for name in (
    # conftest: humanoid8 and its bundled push
    "h8", "push",
    # module fixtures that load a big robot's build (fixtures built on these need no entry:
    # a test's fixture names are the closure)
    "hum", "humanoid", "h8step", "h8_rigid", "backup_build", "setup", "builds", "fuzz_builds", "demo_runs",
    "push_json", "mini_build", "mini", "saved",
)}

#: what the fast tier leaves out
NOT_FAST = ("build", "compile", "mujoco", "browser", "docs", "heavy", "slow")

#: CPU seconds (setup, call and teardown, child processes included) above which a test of the
#: fast tier is listed at the end of a fast-tier run, to be marked ``heavy``: about 1,000 tests
#: share the tier's minute
FAST_CPU_S = 1.0

#: build tests a run must select to start the background builds (``prebuild.py``): a developer's
#: run of a few files builds only what it needs, itself
PREBUILD_MIN = 100

_HEAVY = ("heavy: takes more than about a second of one core on its own (an end-to-end CLI run, a sweep, a fuzz "
          "batch, a Dask cluster, a child pytest): in the CI tier, not the fast tier (tests/tiers.py)")

_state: dict[str, Any] = {"item": None, "tmp": None, "times": {}}


def _cpu() -> float:
    """CPU seconds used so far by this process and the children it has waited for."""
    try:
        import resource
    except ImportError:  # not on Windows: the process time only
        return time.process_time()
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def run_build_root() -> Path:
    """The run's one build folder (``$ZMPGUARD_BUILD_DIR``, set by :func:`pytest_configure`)."""
    return Path(os.environ["ZMPGUARD_BUILD_DIR"])


def _check_build(robot: str, instructions: Mapping[str, int], what: str) -> None:
    item = _state["item"]
    n = sum(int(v) for v in instructions.values())
    if item is None or n <= BIG_BUILD or item.get_closest_marker("build") is not None:
        return
    _misses(f"{item.nodeid} {what} the build of {robot} ({n} CasADi instructions) without the `build` "
            "marker: mark it @pytest.mark.build (the fast tier leaves such tests out), or use a small robot")


def _check_mujoco() -> None:
    item = _state["item"]
    if item is not None and item.get_closest_marker("mujoco") is None:
        _misses(f"{item.nodeid} runs MuJoCo without the `mujoco` marker: mark it @pytest.mark.mujoco")


class TierWarning(UserWarning):
    """A test outside the fast tier does what its markers do not say."""


def _misses(message: str) -> None:
    """A missing marker fails the test in the fast tier (it would slow the developer's loop
    down) and is a warning in the other tiers (the test still belongs to them); with
    ``ZMPGUARD_STRICT_TIERS=1`` it fails everywhere."""
    if _state.get("strict"):
        pytest.fail(message, pytrace=False)
    import warnings

    warnings.warn(message, TierWarning, stacklevel=3)


def _guard_mujoco() -> None:
    """Wrap zmpguard's one way into MuJoCo (``require_mujoco``) with the check."""
    from zmpguard.runtime.contact import validate as zv

    require = zv.require_mujoco
    if getattr(require, "_tier_guard", False):
        return

    def guarded_require():
        _check_mujoco()
        return require()

    guarded_require._tier_guard = True  # type: ignore[attr-defined]
    zv.require_mujoco = guarded_require


def _guard_builds() -> None:
    """Wrap the build step's two exits (a fresh generation, a reused build) with the check."""
    from zmpguard.codegen import build as zb

    generate, reused = zb.generate, zb._reused
    if getattr(generate, "_tier_guard", False):
        return

    def guarded_generate(desc, *args, **kwargs):
        src = generate(desc, *args, **kwargs)
        _check_build(src.robot, src.instructions, "generates")
        return src

    def guarded_reused(final, key, robot, m):
        _check_build(robot, m.get("instructions", {}), "loads")
        return reused(final, key, robot, m)

    guarded_generate._tier_guard = True  # type: ignore[attr-defined]
    zb.generate, zb._reused = guarded_generate, guarded_reused


def _guard_compiles() -> None:
    """Wrap the C compiler's one call site (``codegen.build._run_cc``): a test without
    ``compile`` or ``build`` that compiles generated C outside the run's build folder (its
    own folder, a forced rebuild, ...) pays a cold compile every run, so it is marked."""
    from zmpguard.codegen import build as zb

    run_cc = zb._run_cc
    if getattr(run_cc, "_tier_guard", False):
        return

    def guarded_run_cc(argv, what):
        item = _state["item"]
        if item is not None and not any(item.get_closest_marker(m) is not None for m in ("compile", "build")):
            root = str(run_build_root().resolve())
            outside = [a for a in argv if a.startswith("/") and a.endswith((".so", ".dylib", ".o"))
                       and not str(Path(a).resolve()).startswith(root)]
            if outside:
                _misses(f"{item.nodeid} compiles generated C outside the run's build folder ({outside[0]}) "
                        "without the `compile` marker: mark it @pytest.mark.compile, or build into build_root")
        return run_cc(argv, what)

    guarded_run_cc._tier_guard = True  # type: ignore[attr-defined]
    zb._run_cc = guarded_run_cc


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", _HEAVY)
    expr = config.getoption("markexpr", "") or ""
    _state["fast"] = "fast" in expr.split()
    _state["strict"] = _state["fast"] or os.environ.get("ZMPGUARD_STRICT_TIERS") == "1"
    _state["config"] = config
    if not os.environ.get("ZMPGUARD_BUILD_DIR"):
        tmp = tempfile.mkdtemp(prefix="zmpguard-tests-")
        _state["tmp"] = tmp
        os.environ["ZMPGUARD_BUILD_DIR"] = tmp
    _guard_builds()
    _guard_compiles()
    _guard_mujoco()


def _report_times(config: pytest.Config) -> None:
    """Write the tests' times (``$ZMPGUARD_TIER_TIMES``) and, in a fast-tier run, list its tests
    above :data:`FAST_CPU_S` of CPU."""
    times = _state.get("times") or {}
    path = os.environ.get("ZMPGUARD_TIER_TIMES")
    if path and times:
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w") as f:
            json.dump(times, f, indent=1, sort_keys=True)
        os.replace(tmp, path)
    if not _state.get("fast"):
        return
    over = sorted(((v["cpu_s"], k) for k, v in times.items() if "fast" in v["markers"] and v["cpu_s"] > FAST_CPU_S),
                  reverse=True)
    rep = config.pluginmanager.get_plugin("terminalreporter")
    if over and rep is not None:
        total = sum(v["cpu_s"] for v in times.values())
        rep.write_line(f"tiers: {len(over)} fast-tier tests took more than {FAST_CPU_S:g} s of CPU each "
                       f"({sum(c for c, _ in over):.0f} of the run's {total:.0f} s): mark them heavy")
        for c, k in over[:30]:
            rep.write_line(f"  {c:6.1f} s  {k}")


def pytest_unconfigure(config: pytest.Config) -> None:
    _stop_prebuild()
    _report_times(config)
    tmp = _state.pop("tmp", None)
    if tmp:
        os.environ.pop("ZMPGUARD_BUILD_DIR", None)
        shutil.rmtree(tmp, ignore_errors=True)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        for fixture, marker in FIXTURE_MARKS.items():
            if fixture in getattr(item, "fixturenames", ()) and item.get_closest_marker(marker) is None:
                item.add_marker(marker)
        if not any(item.get_closest_marker(m) is not None for m in NOT_FAST):
            item.add_marker("fast")
    # the tests that need no build first (in their order), while prebuild.py makes the builds
    items.sort(key=lambda item: item.get_closest_marker("build") is not None)


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start ``prebuild.py`` when the run selects :data:`PREBUILD_MIN` build tests or more
    (``$ZMPGUARD_PREBUILD=0``: never). A child pytest that a test starts selects a few tests, so it
    starts none."""
    if os.environ.get("ZMPGUARD_PREBUILD", "1") == "0" or _state.get("prebuild") is not None:
        return
    if sum(item.get_closest_marker("build") is not None for item in session.items) < PREBUILD_MIN:
        return
    root = run_build_root()
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".zmpguard-prebuild.log", "ab") as log:
        # its own session: the end of the run stops it and the compilers it started, together
        _state["prebuild"] = subprocess.Popen([sys.executable, str(Path(__file__).with_name("prebuild.py"))],
                                              stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                              start_new_session=True)


def _stop_prebuild() -> None:
    proc = _state.pop("prebuild", None)
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    _state["item"] = item
    c0, t0 = _cpu(), time.perf_counter()
    try:
        yield
    finally:
        _state["item"] = None
        _state["times"][item.nodeid] = {"cpu_s": round(_cpu() - c0, 3), "wall_s": round(time.perf_counter() - t0, 3),
                                        "markers": sorted({m.name for m in item.iter_markers()})}
