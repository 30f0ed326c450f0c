"""3-D runs as the animation sees them: a ZMP in a support polygon, from above.

A 3-D run is anything with ``t`` (N + 1 sample times, s), ``zmp`` of shape (N, 2)
(x forward, y to the left, m, in the sole frame) and ``support_polygon`` of shape
(V, 2) (the real support, same frame); optionally ``edges_active`` (N, V: the
controller held the ZMP on that edge), ``wrench`` (N, 6: f_x, f_y, f_z, ...),
``law``, ``summary`` and ``admissible`` (the polygon shrunk by the margin). The
spatial runs of :mod:`zmpguard.runtime.simulate_spatial` are such objects; a saved
one (``STEM.npz`` with ``STEM.json`` beside it) loads as a :class:`PolygonRun`.

Whether the real foot would tip is judged against ``support_polygon``, never the
admissible polygon: a summary's ``tip_at`` is taken when the summary says it was
judged on that polygon, else the first step whose ZMP is more than ``ZMP_TOL``
outside an edge or whose vertical force is not positive.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from zmpguard.runtime.errors import KindError, SimulationError
from zmpguard.runtime.kinds import SPATIAL, kind_of
from zmpguard.runtime.running.simulate import ZMP_TOL

__all__ = ["PolygonRun", "is_top_view", "polygon_tip", "outside", "load_polygon_run", "is_polygon_npz"]


@dataclass
class PolygonRun:
    """A saved 3-D run, as much of it as a top view needs (see the module docstring)."""

    #: the model kind (:mod:`zmpguard.runtime.kinds`)
    kind: ClassVar[str] = SPATIAL

    t: np.ndarray
    zmp: np.ndarray
    support_polygon: np.ndarray
    edges_active: np.ndarray | None = None
    wrench: np.ndarray | None = None
    law: str = ""
    name: str = ""
    summary: dict[str, Any] = field(default_factory=dict)


def is_top_view(res: Any) -> bool:
    """Whether ``res`` is drawn from above: a 3-D run (:func:`zmpguard.runtime.kinds.kind_of`)."""
    try:
        return kind_of(res) == SPATIAL
    except KindError:
        return False


def outside(zmp: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """How far (m) each ZMP ``(N, 2)`` lies outside the convex ``polygon`` ``(V, 2)``:
    the largest signed distance to its edges' lines (<= 0 inside), either winding."""
    V = np.asarray(polygon, float)
    E = np.roll(V, -1, axis=0) - V
    area = 0.5 * float(np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]))
    normal = np.stack([E[:, 1], -E[:, 0]], axis=1) * (1.0 if area > 0 else -1.0)  # outward
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    d = np.einsum("ij,ij->i", normal, V)
    return (np.asarray(zmp, float) @ normal.T - d).max(axis=1)


def polygon_tip(res: Any) -> tuple[float, str] | None:
    """``(t, why)`` from when the real foot of 3-D run ``res`` would tip, or None. A MuJoCo run
    (``engine`` mujoco) is judged by its validation: when the sole first rolled about an edge."""
    V = np.asarray(res.support_polygon, float)
    s = getattr(res, "summary", None) or {}
    if getattr(res, "engine", "") == "mujoco":
        if s.get("rolled_at") is None:
            return None
        return float(s["rolled_at"]), "the sole rolled about an edge (MuJoCo, a corner lifted)"
    if "tip_at" in s and s.get("support_polygon") is not None and np.shape(s["support_polygon"]) == V.shape \
            and np.allclose(np.asarray(s["support_polygon"], float), V, atol=1e-12, rtol=0):
        if s["tip_at"] is None:
            return None
        edge = s.get("tip_edge")
        return float(s["tip_at"]), f"the ZMP left the polygon{f' ({edge})' if edge else ''}"
    t = np.asarray(res.t, float)[:len(res.zmp)]
    bad = outside(res.zmp, V) > ZMP_TOL
    w = getattr(res, "wrench", None)
    if w is not None and np.shape(w)[0] == len(bad):
        bad |= np.asarray(w)[:, 2] <= 0
    idx = np.flatnonzero(bad)
    return (float(t[idx[0]]), "the ZMP left the polygon") if idx.size else None


def is_polygon_npz(files: Any) -> bool:
    """Whether the keys of a saved ``.npz`` are those of a 3-D run."""
    return "support_polygon" in files and "zmp" in files and "scenario_json" not in files


def load_polygon_run(path: "str | Path") -> PolygonRun:
    """Read a saved 3-D run (``STEM.npz``, and its summary ``STEM.json`` when present)."""
    from zmpguard.runtime.inputs import NpzField, npz_members, read_summary, safe_stem
    from zmpguard.runtime.running.simulate import read_run_file

    path = Path(path)
    if not is_polygon_npz(npz_members(path, SimulationError)):
        raise SimulationError(f"{path} is not a 3-D run: it needs zmp (N, 2) and support_polygon (V, 2)")
    F = NpzField
    d = read_run_file(path, {"t": F("f", ("T",), True), "zmp": F("f", ("N", 2), True),
                             "support_polygon": F("f", ("V", 2), True), "edges_active": F("f", ("N", "V")),
                             "wrench": F("f", ("N", 6))}, "simulate")
    summary = read_summary(path.with_suffix(".json"))
    return PolygonRun(t=d["t"], zmp=d["zmp"], support_polygon=d["support_polygon"],
                      edges_active=d.get("edges_active"), wrench=d.get("wrench"),
                      law=str(summary.get("law", "")),
                      name=safe_stem(str(summary.get("robot") or path.stem), "robot"), summary=summary)
