"""Generated robots of the scaling studies: planar chains and trees of n joints."""

from __future__ import annotations

from typing import Any

__all__ = ["chain_description", "tree_description", "scaling_description"]


def _foot() -> dict[str, Any]:
    return {"name": "foot", "mass": 0.5, "com": [0.0, 0.02], "inertia": 0.002,
            "points": {"heel": [-0.1, 0.0], "toe": [0.1, 0.0]}}


def _link(i: int, parent: str, origin: list[float], L: float, m: float) -> dict[str, Any]:
    return {"name": f"link{i}", "parent": parent,
            "joint": {"name": f"j{i}", "origin": origin, "pitch": 0.0, "axis": "y", "limits": [-3.0, 3.0],
                      "K": 100.0},
            "mass": m, "com": [0.0, L / 2], "inertia": m * L * L / 12.0, "points": {f"tip{i}": [0.0, L]}}


def chain_description(n_links: int, height: float = 1.0, mass: float = 10.0) -> dict[str, Any]:
    """A planar serial chain of ``n_links`` uniform links (total ``height`` m and
    ``mass`` kg) standing on a 0.2 m foot, every joint about +y."""
    L = height / n_links
    m = mass / n_links
    links: list[dict[str, Any]] = [_foot()]
    parent = "foot"
    for i in range(1, n_links + 1):
        links.append(_link(i, parent, [0.0, 0.05 if i == 1 else L], L, m))
        parent = f"link{i}"
    return {"name": f"chain{n_links}", "description": f"{n_links}-link planar chain (benchmark)",
            "gravity": 9.81, "support": [-0.1, 0.1], "links": links}


def tree_description(n_joints: int, mass: float = 10.0, length: float = 0.25) -> dict[str, Any]:
    """A planar binary tree of ``n_joints`` uniform links (``mass`` kg in total)
    on a 0.2 m foot: link k (1-based, breadth first) hangs from link k // 2 (the
    foot for k = 1), so the depth is about log2(n) -- the branching of a
    humanoid's trunk, arms and legs rather than one long chain. Siblings sit at
    +-0.02 m in x at the parent's tip; every joint is about +y."""
    m = mass / n_joints
    L = length
    links: list[dict[str, Any]] = [_foot()]
    for k in range(1, n_joints + 1):
        parent = "foot" if k == 1 else f"link{k // 2}"
        origin = [0.0, 0.05] if k == 1 else [0.02 if k % 2 == 0 else -0.02, L]
        links.append(_link(k, parent, origin, L, m))
    return {"name": f"tree{n_joints}", "description": f"{n_joints}-joint planar binary tree (benchmark)",
            "gravity": 9.81, "support": [-0.1, 0.1], "links": links}


def scaling_description(kind: str, n: int) -> dict[str, Any]:
    """``chain_description(n)`` or ``tree_description(n)`` by ``kind``."""
    if kind == "chain":
        return chain_description(n)
    if kind == "tree":
        return tree_description(n)
    raise ValueError(f"unknown scaling robot kind {kind!r}; use 'chain' or 'tree'")
