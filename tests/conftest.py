"""Test configuration and shared fixtures.

* ``tests/`` is importable so test modules can share ``random_trees`` and the
  single-joint constants below (``from conftest import SINGLE_JOINT``).
* Under CI (``CI`` set) hypothesis runs derandomised, so a run is reproducible;
  locally it explores new examples each time.
* Figures are drawn headless (Agg). This is the test run's choice; the library
  itself never switches the backend.
* ``build_root``: the run's one build folder (``$ZMPGUARD_BUILD_DIR``, else a fresh
  temporary one), so each robot is compiled once and every module reuses it.
* The test tiers (markers that name what a test needs, ``-m fast``) and their checks
  live in ``tiers.py``; its hooks are imported here.
"""

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

from hypothesis import settings  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tiers import (  # noqa: E402,F401 - pytest finds the hooks by name here
    pytest_collection_modifyitems,
    pytest_configure,
    pytest_runtest_protocol,
    pytest_unconfigure,
    run_build_root,
)

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@dataclass(frozen=True)
class SingleJointConstants:
    """The paper's single-joint robot (Sec. V-A, Fig. 4), typed once here so the
    closed forms the tests check are independent of ``single_joint.yaml``.

    m1: foot mass, kg; m2: point mass at the link tip, kg; l: link length, m;
    g: gravity, m/s^2; support: (heel, toe) of the 0.2 m foot, m.
    """

    m1: float = 0.3
    m2: float = 0.6
    l: float = 0.4  # noqa: E741 - the paper's symbol
    g: float = 9.81
    support: tuple[float, float] = (-0.1, 0.1)


SINGLE_JOINT = SingleJointConstants()


@pytest.fixture(scope="session")
def build_root() -> Path:
    """The run's one build folder; every test module, and every build by name, uses it."""
    return run_build_root()


@pytest.fixture(scope="session")
def single_joint_constants() -> SingleJointConstants:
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
