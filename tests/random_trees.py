"""Random planar robot trees as description dicts (the YAML layout), for tests.

``random_tree(rng)`` draws a tree with random parents (each link hangs off an
earlier one), joint origins, pitches, axes +-1, masses > 0 and inertias >= 0
(some exactly 0, i.e. point masses), a few named points per link and a random
support interval. Units SI, as in the YAML files.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["random_tree", "random_state"]


def random_tree(rng: np.random.Generator, n_joints: int | None = None, name: str = "rand") -> dict[str, Any]:
    """A random valid description dict with ``n_joints`` joints (1..7 if None)."""
    n = int(rng.integers(1, 8)) if n_joints is None else n_joints
    heel = float(rng.uniform(-0.3, 0.0))
    toe = float(heel + rng.uniform(0.05, 0.5))
    links: list[dict[str, Any]] = [
        {
            "name": "foot",
            "mass": float(rng.uniform(0.1, 3.0)),
            "com": [float(rng.uniform(heel, toe)), float(rng.uniform(0.0, 0.1))],
            "inertia": 0.0 if rng.random() < 0.3 else float(rng.uniform(0.0, 0.05)),
            "points": {"heel": [heel, 0.0], "toe": [toe, 0.0]},
        }
    ]
    for i in range(1, n + 1):
        parent = links[int(rng.integers(0, i))]["name"]
        lo = float(rng.uniform(-3.0, -0.1))
        links.append(
            {
                "name": f"link{i}",
                "parent": parent,
                "joint": {
                    "name": f"j{i}",
                    "origin": [float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.5, 0.5))],
                    "pitch": float(rng.uniform(-1.0, 1.0)) if rng.random() < 0.6 else 0.0,
                    "axis": "y" if rng.random() < 0.5 else "-y",
                    "limits": [lo, float(rng.uniform(0.1, 3.0))],
                    "K": float(rng.uniform(10.0, 300.0)),
                },
                "mass": float(rng.uniform(0.1, 10.0)),
                "com": [float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.5, 0.5))],
                "inertia": 0.0 if rng.random() < 0.25 else float(rng.uniform(0.0, 0.3)),
                "points": {f"p{i}": [float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.5, 0.5))]},
            }
        )
    return {
        "name": name,
        "gravity": 9.81,
        "support": [heel, toe],
        "links": links,
    }


def random_state(rng: np.random.Generator, n: int, scale: float = 1.0) -> tuple[np.ndarray, ...]:
    """Random (q, qd, qdd, u) of length ``n`` (rad, rad/s, rad/s^2, rad/s^3)."""
    q = rng.uniform(-1.0, 1.0, n) * scale
    qd = rng.uniform(-2.0, 2.0, n) * scale
    qdd = rng.uniform(-5.0, 5.0, n) * scale
    u = rng.uniform(-20.0, 20.0, n) * scale
    return q, qd, qdd, u
