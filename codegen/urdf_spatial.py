"""Import a real robot URDF as a spatial (3-D) model re-rooted at its stance sole.

Shares the reading, world-link handling, reference posing and the re-rooting traversal with the planar
importer (:func:`zmpguard.codegen.urdf_import.posed_urdf`), then:

1. **Kept joints.** The joints named in ``keep``; by default every
   revolute/continuous joint that is neither locked (``lock``), mimicking another
   joint, followed by mimic joints, nor moving no mass. Fixed joints, prismatic
   joints (at their lock value, default 0 m), mimic joints (at ``multiplier *
   master + offset``) and, by default, their masters (at their lock value, with
   a note) are locked; keeping a master is refused (no coupled coordinates).
2. **Re-rooting.** Links joined by locked joints form rigid bodies; the kept
   joints form a tree of bodies traversed from the stance body. Each body's frame
   sits at its joint with the sole frame's orientation at the reference posture
   (all kept joints 0), so a joint is ``origin`` (the joint position relative to
   the parent body's) and ``axis`` (the URDF axis in the sole frame). A joint on
   the path from the stance link to the URDF root is traversed child to parent:
   the relative rotation of the two bodies is then ``Rot(a, -q)`` and the axis is
   negated, so ``q`` equals the URDF joint value either way.
3. **Merging.** A body's mass, CoM and full inertia tensor (sole-frame axes,
   about its CoM) combine its links' exactly (parallel-axis theorem).
4. **Support.** The polygon from given vertices, else the convex hull of the
   stance link's box collisions projected on the ground, else of its mesh's
   vertices on the sole plane (collision mesh, else visual).

The world frame is the stance link's frame moved down to the sole plane
(``ground_z``). Units SI.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.codegen.spatial_description import SpatialDescription, convex_ccw, parse_spatial
from zmpguard.codegen.urdf_import import (
    ImportResult,
    rigid_bodies,
    sole_plane,
    stance_sole,
    upright_warning,
    body_mass_com,
    check_link_inertia,
    check_motor_K,
    joint_entry,
    moved_mass_function,
    point_adder,
    posed_urdf,
    robot_name_of,
    to_sole_frame,
    point_links,
)
from zmpguard.runtime import inputs
from zmpguard.runtime.errors import DescriptionError

__all__ = ["SpatialImportResult", "import_urdf_spatial", "parse_vertices", "parse_points3"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SpatialImportResult(ImportResult):
    """The spatial model of a URDF and how it was obtained: the fields of
    :class:`zmpguard.codegen.urdf_import.ImportResult`, with a spatial description
    (``inertia_fixes``: link -> the fixed 3 x 3 tensor about its CoM, link axes)."""

    description: SpatialDescription  # type: ignore[assignment]


def parse_vertices(text: str | None) -> list[tuple[float, float]] | None:
    """``"x,y;x,y;x,y"`` -> vertices (the CLI's ``--support-polygon``)."""
    if not text:
        return None
    out = []
    for item in text.split(";"):
        if not item.strip():
            continue
        try:
            x, y = (float(v) for v in item.split(","))
        except ValueError:
            raise DescriptionError(f"expected x,y;x,y;... (m, sole frame), found {item!r}",
                                   field="--support-polygon") from None
        out.append((x, y))
    return out


def parse_points3(items: Sequence[str]) -> dict[str, tuple[str, float, float, float]]:
    """``["hand=arm_7_link:0.1,0,0"]`` -> ``{"hand": ("arm_7_link", 0.1, 0.0, 0.0)}``."""
    out: dict[str, tuple[str, float, float, float]] = {}
    for item in items:
        name, _, rest = item.partition("=")
        link, _, xyz = rest.partition(":")
        try:
            x, y, z = (float(v) for v in xyz.split(","))
        except ValueError:
            raise DescriptionError(f"expected NAME=LINK:x,y,z, found {item!r}", field="--point") from None
        if not name.strip() or not link.strip():
            raise DescriptionError(f"expected NAME=LINK:x,y,z, found {item!r}", field="--point")
        out[name.strip()] = (link.strip(), x, y, z)
    return out


def import_urdf_spatial(
    source: str | Path,
    stance_link: str,
    *,
    keep: Sequence[str] | None = None,
    lock: Mapping[str, float] | None = None,
    support: Sequence[Sequence[float]] | None = None,
    ground_z: float | None = None,
    points: Mapping[str, tuple[str, float, float, float]] | None = None,
    motor_K: float | Mapping[str, float] | None = None,
    fix_inertia: bool = False,
    name: str | None = None,
    gravity: float = 9.81,
    all_points: bool = False,
    package_dirs: Mapping[str, str] | None = None,
) -> SpatialImportResult:
    """The spatial model of a URDF about ``stance_link`` (see the module doc).

    Args:
        keep: the joints to keep (revolute or continuous; every other joint is
            locked at its ``lock`` value, default 0); default: every revolute
            joint that is free (see the module doc).
        lock: joint -> value (rad; m for prismatic) for locked joints.
        support: polygon vertices (x, y) in the sole frame, m; default: the hull
            of the stance link's box collisions, else of its mesh's sole vertices.
        ground_z: the sole plane, z in the stance link's frame (m); default: the
            bottom of its box collision(s), else of its mesh, else 0 with a warning.
        points: extra named points ``name -> (link, x, y, z)`` in that link's frame.
        motor_K: one K (1/s) for every joint or joint -> K (default ``DEFAULT_MOTOR_K``).
        all_points: a named point at every link's origin (default: links with mass or a role).
        package_dirs: ``package://`` name -> folder, for meshes outside the URDF's tree.

    Raises :class:`DescriptionError` naming the link or joint at fault.
    """
    P = posed_urdf(source, stance_link, lock, keep or ())
    links, joints, lock, notes = P.links, P.joints, P.lock, P.notes
    if keep is not None:
        both = sorted(set(keep) & set(lock))
        if both:
            raise DescriptionError(f"joint(s) {', '.join(both)} both kept and locked", field="keep")
    R_of, p_of = P.R_of, P.p_of
    points = dict(points or {})

    # Ground plane and support from the stance link's boxes, else its meshes (its own frame).
    warnings: list[str] = []
    sole = stance_sole(P, stance_link, package_dirs, warnings)
    ground_z_given = ground_z is not None
    ground_z = sole_plane(sole, ground_z, stance_link, warnings)
    ground_z = inputs.number(ground_z, "--ground-z", DescriptionError, lo=-100.0, hi=100.0, unit="m")
    if support is None:
        if sole.contact.size == 0:
            raise DescriptionError(
                f"stance link {stance_link!r} has no box collision or mesh to take the support polygon from; pass "
                "--support-polygon 'x,y;x,y;x,y' (m, sole frame)", field="support")
        support = _hull(sole.contact[:, :2])
    verts = convex_ccw(np.asarray(support, dtype=float))

    to_sole_frame(P, stance_link, ground_z)
    up = upright_warning(P, stance_link)
    if up:
        warnings.append(up)

    # Kept joints: the given ones, else every free revolute joint that moves mass.
    followed = {j.mimic[0] for j in joints.values() if j.mimic is not None}
    moved_mass = moved_mass_function(P, stance_link)
    kept_set: set[str] = set()
    if keep is not None:
        for jn in keep:
            j = joints[jn]
            if j.type not in ("revolute", "continuous"):
                raise DescriptionError(f"joint {jn!r} is {j.type!r}; only revolute joints can be kept", field="keep")
            if j.mimic is not None:
                raise DescriptionError(f"joint {jn!r} mimics {j.mimic[0]!r}; it cannot be an independent "
                                       "coordinate: keep neither or lock its master", field="keep")
            if jn in followed:
                raise DescriptionError(
                    f"joint {jn!r} has mimic joints; the spatial model has no coupled coordinates: leave it out of "
                    "--keep (it is then locked, its mimic joints following it)", field="keep")
            kept_set.add(jn)
    else:
        for j in joints.values():
            if j.type not in ("revolute", "continuous") or j.mimic is not None or j.name in lock:
                continue
            if j.name in followed:
                notes.append(f"joint {j.name!r} has mimic joints: locked at {P.ref_value(j.name)} with them (the "
                             "spatial model has no coupled coordinates; --lock sets its value)")
                continue
            if moved_mass(j) <= 0.0:
                notes.append(f"joint {j.name!r} moves no mass: locked at 0")
                continue
            kept_set.add(j.name)
    if not kept_set:
        raise DescriptionError("no joint is kept: every revolute joint is locked (check --lock)", field="lock")

    fixes: dict[str, np.ndarray] = {}
    for lk in links.values():
        check_link_inertia(lk, fix_inertia, fixes, notes)

    # Bodies and their tree (breadth-first from the stance link); the URDF axis
    # keeps its sense, the sign only records a reversed traversal.
    body_of, order, origin = rigid_bodies(P, stance_link, kept_set, lambda j: 1)

    pts: dict[str, dict[str, list[float]]] = {h: {} for h, *_ in order}

    add_point = point_adder(P, body_of, origin, pts, lambda w: [float(v) for v in w])

    for ln in point_links(links, all_points):
        add_point(ln, ln, np.zeros(3))
    for pname, (ln, x, y, z) in points.items():
        if ln not in links:
            raise DescriptionError(f"point {pname!r} names unknown link {ln!r}", field="--point")
        add_point(pname, ln, np.array([x, y, z]))

    check_motor_K(motor_K, kept_set)
    out_links: list[dict[str, Any]] = []
    for head, jt, pb, sign in order:
        members, m, c = body_mass_com(P, body_of, head, jt)
        I = np.zeros((3, 3))
        for ln in members:
            lk = links[ln]
            d = R_of[ln] @ lk.com + p_of[ln] - c
            I += R_of[ln] @ lk.inertia @ R_of[ln].T + lk.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
        I = 0.5 * (I + I.T)
        o = origin[head]
        entry: dict[str, Any] = {"name": head}
        if jt is not None:
            a = sign * (R_of[jt.child] @ jt.axis)
            entry["parent"] = pb
            entry["joint"] = {"name": jt.name, "origin": [float(v) for v in o - origin[pb]],
                              "axis": [float(v) for v in a], **joint_entry(jt, motor_K)}
        entry["mass"] = float(m)
        entry["com"] = [float(v) for v in c - o]
        entry["inertia"] = [float(I[0, 0]), float(I[0, 1]), float(I[0, 2]), float(I[1, 1]), float(I[1, 2]),
                            float(I[2, 2])]
        entry["points"] = pts[head]
        out_links.append(entry)

    locked = {jn: P.ref_value(jn) for jn in joints if jn not in kept_set}
    robot_name = robot_name_of(name, P.root)
    data = {"name": robot_name, "model": "spatial",
            "description": f"spatial model of {P.src_name} about {stance_link} (zmpguard import --spatial)",
            "gravity": gravity, "support": [[float(x), float(y)] for x, y in verts], "links": out_links}
    desc = parse_spatial(data, source=P.src_name)
    provenance: dict[str, Any] = {
        "source": P.src_name, "sha256": P.sha, "stance_link": stance_link, "ground_z": float(ground_z),
        "sole_from": "--ground-z" if ground_z_given else sole.source,
        "kept": desc.joint_names,
        "locked": {jn: float(v) for jn, v in locked.items() if joints[jn].type != "fixed"},
        "fixed_merged": sorted(jn for jn in joints if joints[jn].type == "fixed"),
        "inertia_fixes": {ln: I.tolist() for ln, I in fixes.items()},
        "notes": notes,
        "warnings": warnings,
    }
    desc = dataclasses.replace(desc, provenance=provenance)
    for w in warnings:
        log.warning("%s", w)
    return SpatialImportResult(desc, provenance, desc.joint_names, locked,
                               {ln: I.tolist() for ln, I in fixes.items()}, notes, warnings)


def _hull(pts: np.ndarray) -> np.ndarray:
    """Convex hull (Andrew's monotone chain), counter-clockwise, collinear points dropped."""
    P = sorted({(round(float(x), 12), round(float(y), 12)) for x, y in pts})
    if len(P) < 3:
        raise DescriptionError("the stance link's boxes give no polygon on the ground; pass --support-polygon",
                               field="support")

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in P:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(P):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])
