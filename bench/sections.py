"""Imports every module that registers a benchmark section, in report order.

To add a section: write a module with an ``@section(...)`` function (see
:mod:`zmpguard.bench.registry`) and import it here (one line).
"""

from zmpguard.bench import step  # noqa: F401  (closed-loop step, controller step)
from zmpguard.bench import constrained  # noqa: F401  (every condition of the controller on vs the ZMP alone)
from zmpguard.bench import scenario  # noqa: F401  (push scenario, Python loops)
from zmpguard.bench import references  # noqa: F401  (NumPy, Pinocchio from Python, interpreter)
from zmpguard.bench import peer_section  # noqa: F401  (C++ over Pinocchio)
from zmpguard.bench import spread  # noqa: F401  (spread of the quiet-phase targets over runs)
from zmpguard.bench import builds  # noqa: F401  (profile; cold builds and warm loads)
from zmpguard.bench import portrait  # noqa: F401  (phase portrait)
from zmpguard.bench import chains  # noqa: F401  (chains 1..16)
from zmpguard.bench import scaling  # noqa: F401  (chains and trees 1..32 vs the peer; on demand)
from zmpguard.bench import studies  # noqa: F401  (batch studies: executors and scaling; on demand)
from zmpguard.bench import spatial  # noqa: F401  (the 3-D humanoid: code size, build and step times; on demand)
from zmpguard.bench import spatial_peer  # noqa: F401  (the 3-D step vs C++ over Pinocchio; on demand)
from zmpguard.bench import estimation  # noqa: F401  (the disturbance estimator's cost per step; on demand)
from zmpguard.bench import tail  # noqa: F401  (p99.9 and maximum of the controller step; on demand)

__all__: list[str] = []
