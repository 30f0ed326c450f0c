"""The CI tier's shared builds, made by a background process while the first tests run.

A test run is one serial process: while it runs the tests that need no build (about 1,000 of
them, two of its minutes) the machine's second core is idle, and then the first test of each big
robot waits for its cold build (generation, then compilation). ``tiers.py`` therefore runs the
tests that need no build first and starts this script as a child process (``nice``-d, so it only
takes what the tests leave) at the start of a run that selects the build tests: it builds
:data:`BUILDS` into the run's build folder (``$ZMPGUARD_BUILD_DIR``) in the order the tests first
need them, then the standalone objects (``helpers.standalone_objects``).

Nothing here changes what a test sees: the build step's key lock makes a test that asks for a
build this process is making wait for it and then reuse it (one compile per key), exactly as a
second builder would; a build this list misses is made by its test as before. The run stops this
process at its end (``tiers.pytest_unconfigure``); a killed build leaves only a temporary folder.

Run by hand: ``ZMPGUARD_BUILD_DIR=DIR python tests/prebuild.py`` warms ``DIR``.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

__all__ = ["BUILDS", "main"]

log = logging.getLogger("zmpguard.tests.prebuild")

#: (robot, build options other than the defaults, interpreter only) in the order the reordered run
#: first needs them; keep in step with the tests (a missing or stale entry costs only idle CPU:
#: the test builds it itself)
BUILDS: tuple[tuple[str, dict[str, Any], bool], ...] = (
    ("humanoid8", {}, False),
    ("mini3d", {}, False),
    ("humanoid8", {"actuators": "rigid"}, False),
    ("single_joint", {}, False),
    ("single_joint", {"actuators": "rigid"}, False),
    ("humanoid8", {}, True),
    ("talos", {"opt_level": 1}, False),  # test_urdf_import's bundled push
)


def _source(robot: str) -> Any:
    from helpers import MINI3D

    return MINI3D if robot == "mini3d" else robot


def main() -> int:
    from zmpguard.codegen.build import BuildOptions, build

    from helpers import standalone_objects

    root = Path(os.environ["ZMPGUARD_BUILD_DIR"])
    made = {}
    for robot, changed, interpreted in BUILDS:
        r = build(_source(robot), root, dataclasses.replace(BuildOptions(), **changed), interpreter_only=interpreted)
        log.info("prebuilt %s (%s)", r.path.name, "reused" if r.reused else "built")
        if not changed and not interpreted:
            made[robot] = r.path
    for robot in ("humanoid8", "mini3d"):
        if (made[robot] / "standalone").is_dir():
            standalone_objects(made[robot] / "standalone")
    return 0


if __name__ == "__main__":
    os.nice(10)  # the tests come first: this process only takes the CPU they leave
    logging.basicConfig(level=logging.INFO, format="prebuild: %(message)s")
    sys.exit(main())
