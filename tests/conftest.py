"""Test configuration and shared fixtures.

* ``tests/`` is importable so test modules can share ``helpers`` (the single-joint
  constants, the small 3-D robot, ...) and ``random_trees``; test modules never import
  one another.
* Under CI (``CI`` set) hypothesis runs derandomised, so a run is reproducible;
  locally it explores new examples each time.
* Figures are drawn headless (Agg). This is the test run's choice; the library
  itself never switches the backend.
* ``hang_guard``: every test phase has a time limit (``$ZMPGUARD_TEST_TIMEOUT``), so a test
  that blocks fails with every thread's stack instead of eating CI's budget.
* ``build_root``: the run's one build folder (``$ZMPGUARD_BUILD_DIR``, else a fresh
  temporary one), so each robot is compiled once and every module reuses it.
* The test tiers (markers that name what a test needs, ``-m fast``) and their checks
  live in ``tiers.py``; its hooks are imported here.
"""

import os
import sys
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

from hypothesis import settings  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from helpers import SINGLE_JOINT, SingleJointConstants  # noqa: E402,F401
from tiers import (  # noqa: E402,F401 - pytest finds the hooks by name here
    pytest_collection_finish,
    pytest_collection_modifyitems,
    pytest_configure,
    pytest_runtest_protocol,
    pytest_unconfigure,
    run_build_root,
)

pytest_plugins = ["hang_guard"]

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def build_root() -> Path:
    """The run's one build folder; every test module, and every build by name, uses it."""
    return run_build_root()


@pytest.fixture(scope="session")
def single_joint_constants() -> "SingleJointConstants":
    """:data:`SINGLE_JOINT` as a fixture."""
    return SINGLE_JOINT


@pytest.fixture(scope="session")
def h8():
    """The humanoid8 build, loaded (or built) once for the session."""
    from zmpguard.runtime.library import load_build

    return load_build("humanoid8")


@pytest.fixture(scope="session")
def push(h8):
    """The bundled ``one_leg_push`` scenario on :func:`h8`."""
    from zmpguard.runtime.scenario import load_scenario

    return load_scenario("one_leg_push", h8.joint_names, h8.point_names, tuple(h8.support))
