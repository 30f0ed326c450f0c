"""The vertices of the meshes a URDF names (STL, OBJ, COLLADA), for the sole's height and support.

The importers need one thing from a foot's mesh: where its vertices are in the
link frame, so that the sole plane is the lowest vertex and the support is the
extent of the vertices that touch the ground when the foot stands flat. Faces,
normals and materials do not matter, so the readers here return the vertex
positions only (no dependency, a few milliseconds for a foot):

* STL, binary or ASCII (every ``vertex`` of every facet);
* Wavefront OBJ (every ``v`` line);
* COLLADA ``.dae``: every ``<geometry>``'s ``POSITION`` source, placed by the
  ``<visual_scene>`` nodes that instance it (``matrix``, ``translate``,
  ``rotate``, ``scale``, in document order), scaled by ``<unit meter=...>``
  and turned to Z up when ``<up_axis>`` is ``Y_UP`` (COLLADA's default) or
  ``X_UP``: the proper rotation taking that axis to z, ``(x, y, z) -> (x, -z, y)``
  for Y up and ``(x, y, z) -> (-z, y, x)`` for X up.

URDF ``<mesh filename=... scale="sx sy sz">`` names are resolved by
:func:`resolve_mesh`: ``package://PKG/rest`` is looked up in the folders given for
``PKG``, then in the URDF file's ancestors (a folder named ``PKG``, or ``rest``
relative to an ancestor), then in ``$ROS_PACKAGE_PATH``; ``file://`` and plain
paths are taken relative to the URDF file.

Units: the mesh's, times the URDF scale (m for every robot in example-robot-data).
"""

from __future__ import annotations

import math
import os
import struct
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from zmpguard.runtime import inputs
from zmpguard.runtime.errors import DescriptionError

__all__ = ["MAX_MESH_BYTES", "read_vertices", "resolve_mesh", "sole_from_vertices"]

#: largest mesh file read (bytes); a foot's mesh is usually well under 1 MB
MAX_MESH_BYTES = 128 * 1024 * 1024
#: vertices within this height (m) of the lowest one touch the ground when the foot stands flat
SOLE_BAND = 0.002


def resolve_mesh(filename: str, urdf_path: "Path | None",
                 package_dirs: "Mapping[str, str | os.PathLike[str]] | None" = None) -> Path | None:
    """The file a URDF ``<mesh filename=...>`` names, or None when it cannot be found."""
    bases: list[Path] = []
    if urdf_path is not None:
        here = Path(urdf_path).resolve().parent
        bases = [here, *here.parents]
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://"):].partition("/")
        cands: list[Path] = []
        if package_dirs and pkg in package_dirs:
            cands.append(Path(package_dirs[pkg]) / rest)
        for b in bases:
            if b.name == pkg:
                cands.append(b / rest)
            cands.append(b / pkg / rest)
        for entry in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
            if entry:
                cands += [Path(entry) / pkg / rest, Path(entry) / rest]
        for b in bases:  # last: ``rest`` under an ancestor (a package folder renamed on install)
            cands.append(b / rest)
    else:
        name = filename[len("file://"):] if filename.startswith("file://") else filename
        p = Path(name)
        cands = [p] if p.is_absolute() else [b / p for b in bases[:1]]
    for c in cands:
        if c.is_file():
            return c
    return None


def read_vertices(path: "str | os.PathLike[str]") -> np.ndarray:
    """The vertices (N x 3, the mesh's units, its own frame) of an STL, OBJ or COLLADA file."""
    p = Path(path)
    data = inputs.read_bytes(p, MAX_MESH_BYTES, DescriptionError, what="mesh file")
    kind = p.suffix.lower()
    try:
        if kind == ".stl":
            v = _stl(data)
        elif kind == ".obj":
            v = _obj(data)
        elif kind == ".dae":
            v = _dae(inputs.decode_text(data, str(p), DescriptionError), str(p))
        else:
            raise DescriptionError(f"mesh {p.name}: {kind or 'no suffix'} is not read (STL, OBJ and DAE are); "
                                   "give --ground-z and --support", field="mesh")
    except (ValueError, struct.error, IndexError) as exc:
        raise DescriptionError(f"mesh {p}: cannot read it ({exc})", field="mesh") from None
    if v.size == 0:
        raise DescriptionError(f"mesh {p} has no vertices", field="mesh")
    if not np.all(np.isfinite(v)):
        raise DescriptionError(f"mesh {p} has non-finite vertices", field="mesh")
    return v


def _stl(data: bytes) -> np.ndarray:
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * n:  # binary (an ASCII file starting with "solid" never has this length)
            rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                                count=n, offset=84)
            return rec["v"].reshape(-1, 3).astype(float)
    text = data.decode("ascii", errors="replace")
    rows = [line.split()[1:4] for line in text.splitlines() if line.lstrip().startswith("vertex")]
    return np.array(rows, dtype=float).reshape(-1, 3)


def _obj(data: bytes) -> np.ndarray:
    rows = []
    for line in data.decode("utf-8", errors="replace").splitlines():
        if line.startswith("v ") or line.startswith("v\t"):
            rows.append(line.split()[1:4])
    return np.array(rows, dtype=float).reshape(-1, 3)


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _children(elem, name: str):
    return [c for c in elem if _local(c.tag) == name]


def _node_transform(node) -> np.ndarray:
    """The 4 x 4 transform of a COLLADA ``<node>``: its transform elements composed in order."""
    T = np.eye(4)
    for c in node:
        tag = _local(c.tag)
        vals = [float(x) for x in (c.text or "").split()]
        if tag == "matrix":
            T = T @ np.array(vals, dtype=float).reshape(4, 4)
        elif tag == "translate":
            M = np.eye(4)
            M[:3, 3] = vals[:3]
            T = T @ M
        elif tag == "scale":
            T = T @ np.diag([*vals[:3], 1.0])
        elif tag == "rotate":
            ax = np.array(vals[:3], dtype=float)
            ax = ax / np.linalg.norm(ax)
            a = math.radians(vals[3])
            K = np.array([[0.0, -ax[2], ax[1]], [ax[2], 0.0, -ax[0]], [-ax[1], ax[0], 0.0]])
            M = np.eye(4)
            M[:3, :3] = np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)
            T = T @ M
    return T


def _dae(text: str, source: str) -> np.ndarray:
    root = inputs.parse_xml(text, source, DescriptionError, max_bytes=MAX_MESH_BYTES)
    by_id = {e.get("id"): e for e in root.iter() if e.get("id")}
    # each geometry's positions, from its <vertices> POSITION input
    geoms: dict[str, np.ndarray] = {}
    for g in root.iter():
        if _local(g.tag) != "geometry":
            continue
        pts = []
        for mesh in _children(g, "mesh"):
            for verts in _children(mesh, "vertices"):
                for inp in _children(verts, "input"):
                    if inp.get("semantic") != "POSITION":
                        continue
                    src = by_id.get((inp.get("source") or "").lstrip("#"))
                    arr = next((e for e in src.iter() if _local(e.tag) == "float_array"), None) if src else None
                    acc = next((e for e in src.iter() if _local(e.tag) == "accessor"), None) if src else None
                    if arr is None:
                        continue
                    vals = np.array((arr.text or "").split(), dtype=float)
                    stride = int(acc.get("stride", 3)) if acc is not None else 3
                    count = int(acc.get("count", len(vals) // stride)) if acc is not None else len(vals) // stride
                    pts.append(vals[: count * stride].reshape(count, stride)[:, :3])
        if pts:
            geoms[g.get("id") or ""] = np.vstack(pts)
    out: list[np.ndarray] = []

    def walk(node, T: np.ndarray, depth: int) -> None:
        if depth > 64:
            raise ValueError("nodes nested deeper than 64")
        T = T @ _node_transform(node)
        for c in node:
            tag = _local(c.tag)
            if tag in ("instance_geometry", "instance_controller"):
                url = (c.get("url") or "").lstrip("#")
                target = by_id.get(url)
                if target is not None and _local(target.tag) == "controller":  # a skin: its source mesh
                    skin = next((e for e in target.iter() if _local(e.tag) == "skin"), None)
                    url = (skin.get("source") or "").lstrip("#") if skin is not None else ""
                if url in geoms:
                    v = geoms[url]
                    out.append(v @ T[:3, :3].T + T[:3, 3])
            elif tag == "node":
                walk(c, T, depth + 1)

    scenes = [e for e in root.iter() if _local(e.tag) == "visual_scene"]
    for scene in scenes:
        for node in _children(scene, "node"):
            walk(node, np.eye(4), 0)
    v = np.vstack(out) if out else (np.vstack(list(geoms.values())) if geoms else np.zeros((0, 3)))
    unit = next((e for e in root.iter() if _local(e.tag) == "unit"), None)
    if unit is not None and unit.get("meter"):
        v = v * float(unit.get("meter"))
    up = next((e for e in root.iter() if _local(e.tag) == "up_axis"), None)
    axis = (up.text or "").strip().upper() if up is not None else "Y_UP"
    if axis == "Y_UP":
        v = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    elif axis == "X_UP":
        v = np.column_stack([-v[:, 2], v[:, 1], v[:, 0]])
    return v


def sole_from_vertices(points: np.ndarray, band: float = SOLE_BAND) -> tuple[float, np.ndarray]:
    """``(ground_z, contact)``: the lowest z of ``points`` (N x 3, link frame, m) and the
    points within ``band`` of it (those that touch the ground when the foot stands flat)."""
    z0 = float(points[:, 2].min())
    return z0, points[points[:, 2] <= z0 + band]


def transformed(points: np.ndarray, R: np.ndarray, p: np.ndarray, scale: Sequence[float]) -> np.ndarray:
    """Mesh points scaled by the URDF ``scale`` and placed by the geometry's origin ``(R, p)``."""
    return (points * np.asarray(scale, dtype=float)) @ R.T + p
