"""Import a real (3-D) robot URDF as the sagittal planar model about its stance sole.

:func:`import_urdf` turns a general URDF -- rooted anywhere (usually the pelvis),
with fixed sensor frames, joints about all three axes, a ``world`` link, mimic
joints, ``0 -1 0`` axes in rotated frames -- into the planar
:class:`~zmpguard.codegen.description.RobotDescription` of the paper: a tree of
revolute joints about the sole's y axis, rooted at the stance link.

Steps (all at the *reference posture*: kept joints at 0, locked joints at their
lock values, mimic joints at ``multiplier * master + offset``):

1. **Poses.** Every link's pose in the stance link's frame. The planar world
   frame is the stance link frame moved down to the sole plane:
   ``world = stance - (0, 0, ground_z)``, so the ground is z = 0, x is the sole's
   forward axis and y its lateral axis.
2. **Kept joints.** A revolute/continuous joint is kept when its axis, mapped to
   the world frame, is parallel to y within :data:`AXIS_TOLERANCE` (automatic),
   or when named in ``keep`` (then it must be parallel, else the reduction is
   not planar and the joint is named). Every other joint is locked: ``fixed``
   joints, joints in ``lock`` (at the given angle, or 0), the other revolute
   joints (at 0 unless given), prismatic joints (at 0 m unless given) and mimic
   joints (**locked**, following the mimic relation at the master's reference
   value; a mimic joint whose master is kept is refused, the planar model has no
   coupled coordinates). Rotations about y compose to rotations about y, so the
   kept axes stay parallel to y for every value of the kept joints: the model
   is planar for all q, not only at the reference.
3. **Re-rooting.** Links joined by locked joints form rigid *bodies*; the kept
   joints form a tree of bodies, traversed from the stance body. A kept joint on
   the path from the stance link to the URDF root is traversed child to parent:
   its planar axis sign is flipped, so that the planar coordinate equals the
   URDF joint value in both cases (``q = 0`` is the URDF zero, positive is the
   URDF's positive direction). Inertias stay with their links.
4. **Merging.** A body's mass, CoM and inertia combine those of its links
   exactly (parallel-axis theorem, full 3-D tensors in the world frame). Each
   body's planar frame sits at its joint (projected on the x-z plane), with
   the world's orientation at the reference posture (joint pitch 0).
5. **Projection.** The planar model keeps each body's x, z CoM, its mass and
   the world ``I_yy`` of its inertia about its CoM.

Why the projection is exact for the ZMP x. In a motion of the kept joints every
body turns about y only (``omega = w e_y``) and each of its points moves in a
plane y = const (``a_y = 0``). The ground wrench on the stance body is
``f = sum m (a_c + g e_z)`` and, about a point on the ground,
``n = sum [c x m (a_c + g e_z) + I omega' + omega x (I omega)]``. Then

* ``f_x, f_z`` involve only the x, z accelerations: no y offset enters.
* ``(c x F)_y = c_z F_x - c_x F_z`` does not depend on ``c_y``.
* ``(I omega')_y = I_yy w'`` and ``(omega x I omega)_y = w^2 (e_y x I e_y)_y = 0``:
  the products ``I_xy, I_yz`` do not reach ``n_y``; ``I_yy`` (world frame) is
  invariant under the rotations about y of the motion.

So ``f_x``, ``f_z``, ``n_y``, the ZMP x ``= -n_y / f_z``, the CoM x and z, the
mass matrix of the kept joints and their torques (each a moment about a y line,
``(r x F)_y`` again) are exact. Not represented, and not exact: the lateral
force ``f_y`` (zero here) and the moments ``n_x`` and ``n_z``. They carry
``m c_y a`` terms and the products ``I_xy, I_yz`` (``(omega x I omega)_x =
w^2 I_yz``, ``(I omega')_x = I_xy w'``), so the ZMP y and the yaw moment of the
full robot are beyond the planar model; a robot whose lateral ZMP matters must
be checked in 3-D.

Untidy files:

* axes up to :data:`AXIS_TOLERANCE` (1e-5 rad) off y are taken as parallel (and
  reported with their angle); the planar model then errs by about that angle,
  relative, in the terms of those joints;
* a link with mass but zero inertia is a point mass: accepted and reported;
* an inertia that is not positive semi-definite or breaks the triangle
  inequality (``I_1 + I_2 >= I_3`` of the principal moments) is refused, naming
  the link; ``fix_inertia=True`` (``--fix-inertia``) raises the two smaller
  principal moments by the deficit (half each, negative ones first to 0) and
  reports each fix;
* a link without mass but with inertia is refused; massless frames are kept as
  named points;
* a kept joint that would move a body without mass is refused (lock it); the
  model's own check refuses a joint that moves no inertia.

Units SI (m, kg, kg m^2, rad).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from zmpguard.codegen.description import DEFAULT_MOTOR_K, RobotDescription
from zmpguard.codegen.urdf import parse_floats, parse_urdf_xml, rpy_matrix
from zmpguard.runtime import inputs
from zmpguard.runtime.errors import DescriptionError

__all__ = [
    "AXIS_TOLERANCE",
    "ImportResult",
    "import_urdf",
    "parse_points",
    "parse_assignments",
    "point_links",
    "stance_sole",
    "upright_warning",
    "sole_plane",
    # the pieces the 3-D importer (zmpguard.codegen.urdf_spatial) shares with the planar one
    "PosedURDF",
    "posed_urdf",
    "to_sole_frame",
    "moved_mass_function",
    "rigid_bodies",
    "point_adder",
    "check_link_inertia",
    "check_motor_K",
    "body_mass_com",
    "joint_entry",
    "robot_name_of",
]

log = logging.getLogger(__name__)

#: Largest angle (rad) between a joint axis and the sole's y axis for the joint
#: to count as a pitch joint. Rounded rpy angles in real files (e.g. Romeo's
#: wrists, 5.7e-7 rad) stay far below it; deliberate tilts are degrees.
AXIS_TOLERANCE = 1.0e-5
# Tolerances of the inertia checks (positive semi-definite, triangle): relative
# to the largest principal moment, plus an absolute floor (kg m^2) far below any
# real body (a 1 g bead of 1 mm has 1e-10) so that exported round-off such as
# iCub's 1e-35 entries counts as zero.
_INERTIA_RTOL = 1.0e-9
_INERTIA_ATOL = 1.0e-15

_WORLD_NAMES = {"world", "map", "odom"}


@dataclass
class _Link3:
    name: str
    mass: float
    com: np.ndarray  # (3,) in the link frame
    inertia: np.ndarray  # (3, 3) about the CoM, link-frame axes
    has_inertial: bool
    collisions: list[tuple[np.ndarray, np.ndarray, np.ndarray]]  # boxes: (R, p, size)
    #: meshes: (collision | visual, R, p, filename, scale), in file order
    meshes: list[tuple[str, np.ndarray, np.ndarray, str, np.ndarray]] = field(default_factory=list)


@dataclass
class _Joint3:
    name: str
    type: str
    parent: str
    child: str
    R: np.ndarray
    p: np.ndarray
    axis: np.ndarray  # unit, in the child (joint) frame
    lower: float | None
    upper: float | None
    velocity: float | None
    effort: float | None
    mimic: tuple[str, float, float] | None


@dataclass(frozen=True)
class ImportResult:
    """The planar model of a URDF and how it was obtained.

    Attributes:
        description: the validated planar robot.
        provenance: what the YAML's ``provenance:`` block records (source
            sha256, stance link, kept/locked joints and values, tolerance,
            limits URDF gives beyond position, fixes, notes).
        kept: kept joint names, in the order of q.
        locked: locked joint name -> value (rad, or m for prismatic joints),
            including mimic and fixed joints (fixed ones with value 0).
        inertia_fixes: link -> the fixed inertia ``(ixx, ixy, ixz, iyy, iyz,
            izz)`` in the link's ``<inertial>`` frame (only with fix_inertia).
        notes: human-readable remarks (point masses, snapped axes, ...).
        warnings: what the user should check (a defaulted ground, a mesh not
            found); also logged as warnings.
    """

    description: RobotDescription
    provenance: dict[str, Any]
    kept: list[str]
    locked: dict[str, float]
    inertia_fixes: dict[str, list[float]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def to_yaml(self) -> str:
        """The description in the YAML layout, with its ``provenance`` block."""
        return self.description.to_yaml()


# ----------------------------------------------------------------- parsing
def _origin3(elem: ET.Element | None, where: str) -> tuple[np.ndarray, np.ndarray]:
    if elem is None:
        return np.eye(3), np.zeros(3)
    xyz = parse_floats(elem.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where}.xyz")
    rpy = parse_floats(elem.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where}.rpy")
    return np.array(rpy_matrix(rpy), dtype=float), np.array(xyz, dtype=float)


def _attr_float(elem: ET.Element | None, attr: str, where: str) -> float | None:
    if elem is None or elem.get(attr) is None:
        return None
    return parse_floats(elem.get(attr), 1, (0.0,), f"{where}.{attr}")[0]


def _parse_links(root: ET.Element) -> dict[str, _Link3]:
    links: dict[str, _Link3] = {}
    for k, lx in enumerate(root.findall("link")):
        name = lx.get("name")
        if not name:
            raise DescriptionError("a <link> has no name", field=f"link[{k}]")
        if name in links:
            raise DescriptionError(f"duplicate link name {name!r}", field=f"link {name!r}")
        where = f"link {name!r}"
        mass, com, inertia, has = 0.0, np.zeros(3), np.zeros((3, 3)), False
        inertial = lx.find("inertial")
        if inertial is not None:
            has = True
            R, p = _origin3(inertial.find("origin"), f"{where}.inertial.origin")
            me = inertial.find("mass")
            mass = _attr_float(me, "value", f"{where}.inertial.mass") or 0.0
            ie = inertial.find("inertia")
            v = {k2: (_attr_float(ie, k2, f"{where}.inertial.inertia") or 0.0)
                 for k2 in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            I_in = np.array([[v["ixx"], v["ixy"], v["ixz"]],
                             [v["ixy"], v["iyy"], v["iyz"]],
                             [v["ixz"], v["iyz"], v["izz"]]])
            com, inertia = p, R @ I_in @ R.T
        cols, meshes = [], []
        for c, col in enumerate(lx.findall("collision")):
            box = col.find("geometry/box")
            if box is None:
                continue
            size = np.array(parse_floats(box.get("size"), 3, (0.0, 0.0, 0.0), f"{where}.collision[{c}].box.size"))
            R, p = _origin3(col.find("origin"), f"{where}.collision[{c}].origin")
            cols.append((R, p, np.abs(size)))
        for kind in ("collision", "visual"):
            for c, el in enumerate(lx.findall(kind)):
                mesh = el.find("geometry/mesh")
                if mesh is None or not mesh.get("filename"):
                    continue
                R, p = _origin3(el.find("origin"), f"{where}.{kind}[{c}].origin")
                scale = np.array(parse_floats(mesh.get("scale"), 3, (1.0, 1.0, 1.0), f"{where}.{kind}[{c}].mesh.scale"))
                meshes.append((kind, R, p, str(mesh.get("filename")), scale))
        links[name] = _Link3(name, mass, com, inertia, has, cols, meshes)
    return links


def _parse_joints(root: ET.Element, links: Mapping[str, _Link3]) -> dict[str, _Joint3]:
    joints: dict[str, _Joint3] = {}
    child_of: dict[str, str] = {}
    for k, jx in enumerate(root.findall("joint")):
        name = jx.get("name")
        if not name:
            raise DescriptionError("a <joint> has no name", field=f"joint[{k}]")
        where = f"joint {name!r}"
        if name in joints:
            raise DescriptionError(f"duplicate joint name {name!r}", field=where)
        jtype = jx.get("type") or ""
        if jtype not in ("revolute", "continuous", "prismatic", "fixed", "floating", "planar"):
            raise DescriptionError(f"joint {name!r} has unknown type {jtype!r}", field=f"{where}.type")
        pe, ce = jx.find("parent"), jx.find("child")
        parent = None if pe is None else pe.get("link")
        child = None if ce is None else ce.get("link")
        if not parent or not child:
            raise DescriptionError(f"joint {name!r} needs <parent link=...> and <child link=...>", field=where)
        for role, ln in (("parent", parent), ("child", child)):
            if ln not in links:
                raise DescriptionError(f"joint {name!r} names unknown {role} link {ln!r}", field=f"{where}.{role}")
        if child in child_of:
            raise DescriptionError(
                f"link {child!r} is the child of joints {child_of[child]!r} and {name!r}; URDF is a tree",
                field=f"{where}.child")
        child_of[child] = name
        R, p = _origin3(jx.find("origin"), f"{where}.origin")
        ax = jx.find("axis")
        axis = np.array(parse_floats(None if ax is None else ax.get("xyz"), 3, (1.0, 0.0, 0.0), f"{where}.axis"))
        norm = float(np.linalg.norm(axis))
        if jtype in ("revolute", "continuous", "prismatic"):
            if norm == 0.0:
                raise DescriptionError(f"joint {name!r} has a zero axis", field=f"{where}.axis")
            axis = axis / norm
        lim = jx.find("limit")
        lower = _attr_float(lim, "lower", f"{where}.limit")
        upper = _attr_float(lim, "upper", f"{where}.limit")
        if jtype in ("revolute", "prismatic") and lim is not None:
            lower = 0.0 if lower is None else lower
            upper = 0.0 if upper is None else upper
        mimic = None
        mx = jx.find("mimic")
        if mx is not None and jtype in ("revolute", "continuous", "prismatic"):
            master = mx.get("joint")
            if not master:
                raise DescriptionError(f"joint {name!r}: <mimic> has no joint", field=f"{where}.mimic")
            mult = _attr_float(mx, "multiplier", f"{where}.mimic")
            off = _attr_float(mx, "offset", f"{where}.mimic")
            mimic = (master, 1.0 if mult is None else mult, 0.0 if off is None else off)
        joints[name] = _Joint3(name, jtype, parent, child, R, p, axis, lower, upper,
                               _attr_float(lim, "velocity", f"{where}.limit"),
                               _attr_float(lim, "effort", f"{where}.limit"), mimic)
    for j in joints.values():
        if j.mimic is not None and j.mimic[0] not in joints:
            raise DescriptionError(f"joint {j.name!r} mimics unknown joint {j.mimic[0]!r}",
                                   field=f"joint {j.name!r}.mimic")
    return joints


# ------------------------------------------------------------ small maths
def _topological(base: str, children: Mapping[str, Sequence[_Joint3]]) -> list[str]:
    """Link names, each parent before its children (depth-first from ``base``)."""
    out, stack = [], [base]
    while stack:
        ln = stack.pop()
        out.append(ln)
        stack.extend(j.child for j in children[ln])
    return out



def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` about the unit ``axis``."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def check_link_inertia(link: _Link3, fix: bool, fixes: dict[str, np.ndarray], notes: list[str]) -> None:
    """Refuse (or, with ``fix``, repair) a non-physical inertia tensor; note point masses."""
    I = link.inertia
    where = f"link {link.name!r}.inertial"
    if link.mass < 0:
        raise DescriptionError(f"link {link.name!r} has negative mass {link.mass} kg", field=f"{where}.mass")
    scale = float(np.abs(I).max())
    if link.mass == 0.0:
        if scale > _INERTIA_ATOL:
            raise DescriptionError(
                f"link {link.name!r} has inertia but mass 0; give it a mass or remove its <inertia>",
                field=where)
        return
    if scale <= _INERTIA_ATOL:
        notes.append(f"link {link.name!r} ({link.mass:g} kg) has zero inertia: taken as a point mass")
        return
    lam, V = np.linalg.eigh(I)
    tol = _INERTIA_RTOL * float(lam[-1]) + _INERTIA_ATOL
    deficit = float(lam[2] - lam[0] - lam[1])
    if lam[0] >= -tol and deficit <= tol:
        return
    what = (f"principal moments {lam.tolist()} kg m^2 "
            + ("are not all >= 0" if lam[0] < -tol else f"break the triangle inequality by {deficit:.3g} kg m^2"))
    if not fix:
        raise DescriptionError(
            f"link {link.name!r}: its inertia is not physical ({what}); correct the file or pass "
            "--fix-inertia (fix_inertia=True) to raise the smaller principal moments", field=where)
    lam = np.maximum(lam, 0.0)
    deficit = max(0.0, float(lam[2] - lam[0] - lam[1]))
    lam[0] += deficit / 2.0
    lam[1] += deficit / 2.0
    link.inertia = V @ np.diag(lam) @ V.T
    fixes[link.name] = link.inertia
    notes.append(f"link {link.name!r}: inertia fixed ({what}); new principal moments {lam.tolist()}")


def parse_assignments(text: str | None, what: str) -> dict[str, float]:
    """``"J1=0.1,J2=-0.2"`` -> ``{"J1": 0.1, "J2": -0.2}`` (the CLI's ``--lock``)."""
    out: dict[str, float] = {}
    if not text:
        return out
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            x = float(value)
        except ValueError:
            raise DescriptionError(f"expected NAME=VALUE, found {item!r}", field=what) from None
        # a joint value (rad, or m for a prismatic joint; a motor constant 1/s): finite and
        # within 1e6 (beyond that the pose, or the motor, has lost every digit)
        out[name.strip()] = inputs.number(x, f"{what} {name.strip()}", DescriptionError, lo=-1e6, hi=1e6)
    return out


def parse_points(items: Sequence[str]) -> dict[str, tuple[str, float, float]]:
    """``["hand=arm_7_link:0.1,0"]`` -> ``{"hand": ("arm_7_link", 0.1, 0.0)}`` (``--point``)."""
    out: dict[str, tuple[str, float, float]] = {}
    for item in items:
        name, _, rest = item.partition("=")
        link, _, xz = rest.partition(":")
        try:
            x, z = (float(v) for v in xz.split(","))
        except ValueError:
            raise DescriptionError(f"expected NAME=LINK:x,z, found {item!r}", field="--point") from None
        if not name or not link:
            raise DescriptionError(f"expected NAME=LINK:x,z, found {item!r}", field="--point")
        out[name.strip()] = (link.strip(), x, z)
    return out


# --------------------------------------------------------------- the import
@dataclass
class PosedURDF:
    """A parsed URDF at its reference posture (see :func:`posed_urdf`)."""

    text: str
    sha: str
    src_name: str
    path: Path | None  # the URDF file (None for text): meshes are found relative to it
    root: ET.Element
    links: dict[str, _Link3]
    joints: dict[str, _Joint3]
    lock: dict[str, float]
    notes: list[str]
    ref_value: Any  # joint name -> reference value (rad, m)
    children: dict[str, list[_Joint3]]
    base: str
    R_of: dict[str, np.ndarray]  # link -> rotation in the URDF root frame
    p_of: dict[str, np.ndarray]  # link -> origin in the URDF root frame


def posed_urdf(source: str | Path, stance_link: str, lock: Mapping[str, float] | None,
                extra_names: Sequence[str] = ()) -> "PosedURDF":
    """Read a URDF, drop a world link, and pose every link at the reference posture
    (steps 1-2 of the module doc, shared by the planar and the spatial importers).

    ``lock`` gives joint values (rad, m) for the reference posture; ``extra_names``
    are further joint names that must exist (``keep``). Poses are in the URDF root
    frame; the caller moves them to the sole frame."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        text, raw, src_name, src_path = source, source.encode("utf-8"), "<text>", None
    else:
        path = Path(source)
        # the input layer says which: missing, a folder, a FIFO or device, too large
        raw = inputs.read_bytes(path, inputs.MAX_XML_BYTES, DescriptionError, what="URDF file")
        text, src_name, src_path = inputs.decode_text(raw, str(path), DescriptionError), path.name, path
    # The hash is over the file's bytes, so `sha256sum FILE` gives the same value.
    sha = hashlib.sha256(raw).hexdigest()
    root = parse_urdf_xml(text)
    links = _parse_links(root)
    joints = _parse_joints(root, links)
    lock = dict(lock or {})
    notes: list[str] = []

    if stance_link not in links:
        raise DescriptionError(
            f"no link named {stance_link!r}; links with 'sole' or 'foot' in their name: "
            + (", ".join(n for n in links if "sole" in n.lower() or "foot" in n.lower()) or "none"),
            field="stance_link")
    for jn in list(lock) + list(extra_names):
        if jn not in joints:
            raise DescriptionError(f"no joint named {jn!r}", field="lock" if jn in lock else "keep")
    # A world link: a massless URDF root attached by a fixed or floating joint.
    # It is no body; the stance link becomes the world instead.
    child_joint = {j.child: j for j in joints.values()}
    roots = [n for n in links if n not in child_joint]
    if len(roots) != 1:
        raise DescriptionError(f"expected one root link, found {len(roots)}: {', '.join(roots)}", field="links")
    dropped: set[str] = set()
    r0 = links[roots[0]]
    world_joints = [j for j in joints.values() if j.parent == r0.name]
    is_world = r0.mass == 0.0 and (r0.name.lower() in _WORLD_NAMES or any(j.type == "floating" for j in world_joints))
    if is_world and stance_link == r0.name:
        raise DescriptionError(f"{r0.name!r} is the world link, no body of the robot; give the sole link",
                               field="stance_link")
    if is_world:
        for j in world_joints:
            if j.type not in ("fixed", "floating"):
                raise DescriptionError(
                    f"joint {j.name!r} attaches the robot to {r0.name!r} with type {j.type!r}; only a fixed "
                    "or floating joint to a world link is understood", field=f"joint {j.name!r}.type")
        if len(world_joints) == 1:
            dropped.add(world_joints[0].name)
            notes.append(f"world link {r0.name!r} and its {world_joints[0].type} joint "
                         f"{world_joints[0].name!r} dropped")
            del links[r0.name]
            del joints[world_joints[0].name]
    for j in joints.values():
        if j.type in ("floating", "planar"):
            raise DescriptionError(
                f"joint {j.name!r} is {j.type!r}; only a floating/fixed joint to a massless world root is "
                "understood (the stance sole is the planar model's world)", field=f"joint {j.name!r}.type")
    for jn in dropped:
        lock.pop(jn, None)

    # Reference joint values and the kept set.
    def ref_value(jn: str, trail: tuple[str, ...] = ()) -> float:
        j = joints[jn]
        if j.type == "fixed":
            return 0.0
        if j.mimic is not None:
            if jn in trail:
                raise DescriptionError(f"mimic joints form a cycle: {' -> '.join(trail + (jn,))}",
                                       field=f"joint {jn!r}.mimic")
            master, mult, off = j.mimic
            return mult * ref_value(master, trail + (jn,)) + off
        return float(lock.get(jn, 0.0))

    for jn in lock:
        if joints[jn].mimic is not None:
            raise DescriptionError(f"joint {jn!r} mimics {joints[jn].mimic[0]!r}: its value follows the "
                                   "master; lock the master instead", field="lock")
        if joints[jn].type == "fixed":
            raise DescriptionError(f"joint {jn!r} is fixed; it cannot be given a value", field="lock")

    # Poses of every link in the URDF root frame at the reference posture.
    children: dict[str, list[_Joint3]] = {n: [] for n in links}
    for j in joints.values():
        children[j.parent].append(j)
    base = next(n for n in links if n not in {j.child for j in joints.values()})
    R_of: dict[str, np.ndarray] = {base: np.eye(3)}
    p_of: dict[str, np.ndarray] = {base: np.zeros(3)}
    stack = [base]
    while stack:
        ln = stack.pop()
        for j in children[ln]:
            R, p = R_of[ln] @ j.R, p_of[ln] + R_of[ln] @ j.p
            v = ref_value(j.name)
            if j.type in ("revolute", "continuous") and v != 0.0:
                R = R @ _axis_angle(j.axis, v)
            elif j.type == "prismatic" and v != 0.0:
                p = p + R @ (j.axis * v)
            R_of[j.child], p_of[j.child] = R, p
            stack.append(j.child)

    return PosedURDF(text=text, sha=sha, src_name=src_name, path=src_path, root=root, links=links, joints=joints,
                     lock=lock, notes=notes, ref_value=ref_value, children=children, base=base, R_of=R_of, p_of=p_of)


# ------------------------------------------ the sole (planar and spatial)
@dataclass(frozen=True)
class _Sole:
    """Where the stance link meets the ground, in its own frame (m).

    ``ground_z``: the sole plane (None when nothing gives it); ``contact``: points
    (K x 3) on that plane whose extent is the support; ``source``: what they came
    from (for the provenance and the messages)."""

    ground_z: float | None
    contact: np.ndarray
    source: str


def _rigid_group(P: PosedURDF, stance_link: str) -> list[str]:
    """The stance link and every link joined to it by fixed joints (a sole frame is
    often a massless child of the ankle link that carries the foot's geometry)."""
    group, stack = [stance_link], [stance_link]
    while stack:
        ln = stack.pop()
        for j in P.joints.values():
            if j.type != "fixed" or ln not in (j.parent, j.child):
                continue
            other = j.child if j.parent == ln else j.parent
            if other not in group:
                group.append(other)
                stack.append(other)
    return group


def stance_sole(P: PosedURDF, stance_link: str, package_dirs: Mapping[str, str] | None,
          warnings: list[str]) -> _Sole:
    """The stance link's sole from the box collisions (every corner) of its rigid group
    (:func:`_rigid_group`), else from their collision meshes, else their visual meshes
    (the lowest vertex is the sole plane, the vertices within
    :data:`~zmpguard.codegen.meshes.SOLE_BAND` of it the contact), all in the stance
    link's frame. A mesh named but not found or not readable is reported in ``warnings``."""
    from zmpguard.codegen import meshes as M

    Rs_T, ps = P.R_of[stance_link].T, P.p_of[stance_link]
    group = _rigid_group(P, stance_link)

    def to_stance(ln: str, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A pose in link ``ln``'s frame -> the same pose in the stance link's frame."""
        return Rs_T @ P.R_of[ln] @ R, Rs_T @ (P.R_of[ln] @ p + P.p_of[ln] - ps)

    corners = []
    for ln in group:
        for R0, p0, size in P.links[ln].collisions:
            R, p = to_stance(ln, R0, p0)
            corners += [p + R @ (size * np.array([sx, sy, sz]))
                        for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)]
    if corners:
        c = np.array(corners)
        return _Sole(float(c[:, 2].min()), c, "box collision")
    for kind in ("collision", "visual"):
        pts, names = [], []
        for ln in group:
            for k, R0, p0, filename, scale in P.links[ln].meshes:
                if k != kind:
                    continue
                path = M.resolve_mesh(filename, P.path, package_dirs)
                if path is None:
                    warnings.append(f"the {kind} mesh {filename} of {ln!r} was not found (relative to the "
                                    "URDF, its ancestors and $ROS_PACKAGE_PATH); pass --package-dir PKG=DIR")
                    continue
                try:
                    v = M.read_vertices(path)
                except DescriptionError as exc:
                    warnings.append(f"the {kind} mesh of {ln!r}: {exc}")
                    continue
                R, p = to_stance(ln, R0, p0)
                pts.append(M.transformed(v, R, p, scale))
                names.append(path.name)
        if pts:
            z0, contact = M.sole_from_vertices(np.vstack(pts))
            return _Sole(z0, contact, f"{kind} mesh {', '.join(names)}")
    return _Sole(None, np.zeros((0, 3)), "none")


def sole_plane(sole: _Sole, ground_z: float | None, stance_link: str, warnings: list[str]) -> float:
    """The sole plane (m, stance link frame): the given one, else the sole's, else 0 with a warning."""
    if ground_z is not None:
        return ground_z
    if sole.ground_z is not None:
        return sole.ground_z
    warnings.append(f"the ground is defaulted to the stance link's frame (z = 0 in {stance_link!r}): it has no box "
                    "collision and no mesh that could be read; if the sole is elsewhere pass --ground-z Z")
    return 0.0


#: a joint this close to parallel to y (rad) but above the axis tolerance is locked with a note
#: (a URDF's round-off can put a pitch joint, even the stance hip, just above the tolerance)
NEAR_PARALLEL = 1e-3

#: link names that play a role (feet, hands, head, torso) and get a named point without mass
ROLE_RE = re.compile(r"foot|feet|sole|toe|heel|hand|palm|gripper|wrist|head|torso|chest|trunk|pelvis|waist",
                     re.IGNORECASE)
#: ... unless they are a sensor's frame
SENSOR_RE = re.compile(r"imu|sensor|camera|cam_|_cam|lidar|laser|depth|rgb|optical|_ft|ft_|force|gyro|accel",
                       re.IGNORECASE)


def point_links(links: "Mapping[str, Any]", all_points: bool = False) -> list[str]:
    """The links that get a named point at their origin: every link with ``all_points``,
    else those with mass and the massless ones whose name names a role (feet, hands,
    head, torso: :data:`ROLE_RE`) and not a sensor frame (:data:`SENSOR_RE`)."""
    return [ln for ln, lk in links.items()
            if all_points or lk.mass > 0.0 or (ROLE_RE.search(ln) and not SENSOR_RE.search(ln))]


# ------------------------------------------- re-rooting (planar and spatial)
def to_sole_frame(P: PosedURDF, stance_link: str, ground_z: float) -> None:
    """Move every pose in ``P`` from the URDF root frame to the world frame: the
    stance link's frame shifted down to the sole plane ``z = ground_z`` (in place)."""
    R_of, p_of = P.R_of, P.p_of
    Rs_T = R_of[stance_link].T
    ps = p_of[stance_link]
    for ln in P.links:
        R_of[ln] = Rs_T @ R_of[ln]
        p_of[ln] = Rs_T @ (p_of[ln] - ps) - np.array([0.0, 0.0, ground_z])


def upright_warning(P: PosedURDF, stance_link: str) -> str | None:
    """A warning when the robot does not stand up along the sole frame's z (in the world
    frame of :func:`to_sole_frame`, at the reference posture): the whole robot's CoM
    lower than its horizontal distance from the sole. URDF frames are z up (REP 103); a
    model in another convention (an ISB human model is y up) would be reduced about the
    wrong plane, so the user hears of it before trusting the result."""
    m = sum(lk.mass for lk in P.links.values())
    if m <= 0.0:
        return None
    c = sum(lk.mass * (P.R_of[ln] @ lk.com + P.p_of[ln]) for ln, lk in P.links.items()) / m
    if c[2] >= math.hypot(c[0], c[1]):
        return None
    return (f"the robot's CoM at the reference posture is at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m in the sole "
            f"frame of {stance_link!r}: it does not stand up along the frame's z. The importer takes z as up (URDF, "
            "REP 103); if this model uses another convention (y up), the reduction is about the wrong plane: "
            "choose a stance link whose frame has z up, or re-orient the model")


def moved_mass_function(P: PosedURDF, stance_link: str) -> Callable[[_Joint3], float]:
    """The mass (kg) each joint moves: its URDF subtree, or the rest of the robot
    when the stance link is in that subtree (the joint is then traversed reversed)."""
    children, links = P.children, P.links
    sub_mass: dict[str, float] = {}
    sub_links: dict[str, set[str]] = {}
    for ln in reversed(_topological(P.base, children)):
        sub_links[ln] = {ln}.union(*(sub_links[j.child] for j in children[ln]))
        sub_mass[ln] = links[ln].mass + sum(sub_mass[j.child] for j in children[ln])
    total = sub_mass[P.base]

    def moved(j: _Joint3) -> float:
        return total - sub_mass[j.child] if stance_link in sub_links[j.child] else sub_mass[j.child]

    return moved


#: one body of the re-rooted tree: (head link, joint to its parent body or None
#: at the stance body, parent body's head or None, joint sign +-1)
_BodyRow = tuple[str, "_Joint3 | None", "str | None", int]


def rigid_bodies(P: PosedURDF, stance_link: str, kept: set[str],
            sign: Callable[[_Joint3], int]) -> tuple[dict[str, str], list[_BodyRow], dict[str, np.ndarray]]:
    """The tree of rigid bodies, breadth-first from the stance link (step "re-rooting").

    Links joined by joints outside ``kept`` form one body, named after its first
    link reached (its head). A kept joint traversed parent -> child keeps the
    URDF sense, ``sign(j)``; child -> parent reverses it, ``-sign(j)``.

    Returns ``(body_of, order, origin)``: each link's body head, the bodies in
    traversal order (parents first) and each body frame's origin, the world
    position of its joint (zero at the stance body), m. ``P``'s poses must be in
    the world frame (:func:`to_sole_frame`).
    """
    links, joints, p_of = P.links, P.joints, P.p_of
    body_of: dict[str, str] = {}
    adj: dict[str, list[tuple[_Joint3, str]]] = {n: [] for n in links}
    for j in joints.values():
        adj[j.parent].append((j, j.child))
        adj[j.child].append((j, j.parent))
    order: list[_BodyRow] = []
    queue: list[_BodyRow] = [(stance_link, None, None, 1)]
    while queue:
        head, jt, pb, s = queue.pop(0)
        order.append((head, jt, pb, s))
        members = [head]
        body_of[head] = head
        k = 0
        pending: list[_BodyRow] = []
        while k < len(members):
            ln = members[k]
            k += 1
            for j, other in adj[ln]:
                if other in body_of:
                    continue
                if j.name in kept:
                    # Traversed parent -> child: URDF sense; child -> parent: reversed.
                    pending.append((other, j, head, sign(j) if j.parent == ln else -sign(j)))
                else:
                    body_of[other] = head
                    members.append(other)
        queue.extend(pending)
    for ln in links:
        if ln not in body_of:
            raise DescriptionError(f"link {ln!r} is not connected to the stance link", field="links")
    origin: dict[str, np.ndarray] = {}
    for head, jt, _, _ in order:
        origin[head] = np.zeros(3) if jt is None else p_of[jt.child]
    return body_of, order, origin


def point_adder(P: PosedURDF, body_of: Mapping[str, str], origin: Mapping[str, np.ndarray],
                 pts: dict[str, dict[str, list[float]]],
                 project: Callable[[np.ndarray], list[float]]) -> Callable[[str, str, np.ndarray], None]:
    """``add_point(name, link, local)``: store the point ``local`` (m, link frame)
    as ``project(w)`` of its position ``w`` in its body's frame, in ``pts[body]``;
    refuses names that are not identifiers and duplicates."""
    R_of, p_of = P.R_of, P.p_of

    def add_point(pname: str, ln: str, local: np.ndarray) -> None:
        if not pname or not all(c.isalnum() or c in "_-." for c in pname):
            raise DescriptionError(f"point name {pname!r} may hold only letters, digits, '_', '-', '.'",
                                   field="points")
        if any(pname in d for d in pts.values()):
            raise DescriptionError(f"duplicate point name {pname!r}", field="points")
        b = body_of[ln]
        w = R_of[ln] @ local + p_of[ln] - origin[b]
        pts[b][pname] = project(w)

    return add_point


def check_motor_K(motor_K: float | Mapping[str, float] | None, kept: set[str]) -> None:
    """A per-joint ``motor_K`` mapping may name kept joints only."""
    if isinstance(motor_K, Mapping):
        unknown = sorted(set(motor_K) - kept)
        if unknown:
            raise DescriptionError(f"motor K for joint(s) that are not kept: {', '.join(unknown)}", field="motor_K")


def body_mass_com(P: PosedURDF, body_of: Mapping[str, str], head: str,
                   jt: _Joint3 | None) -> tuple[list[str], float, np.ndarray]:
    """``(members, m, c)``: a body's links (file order), its mass (kg, > 0, else
    refused naming the joint to lock) and its CoM in the world frame, m."""
    links, R_of, p_of = P.links, P.R_of, P.p_of
    members = [ln for ln in links if body_of[ln] == head]
    m = sum(links[ln].mass for ln in members)
    if m <= 0.0:
        via = f"; joint {jt.name!r} moves it: lock that joint (--lock {jt.name}=VALUE)" if jt else ""
        raise DescriptionError(
            f"body {head!r} (links {', '.join(members)}) has no mass{via}", field=f"link {head!r}.mass")
    c = sum(links[ln].mass * (R_of[ln] @ links[ln].com + p_of[ln]) for ln in members) / m
    return members, m, c


def joint_entry(jt: _Joint3, motor_K: float | Mapping[str, float] | None) -> dict[str, Any]:
    """The description fields a kept joint takes from the URDF: ``limits`` (rad;
    +-pi for continuous joints or none given), ``K`` (1/s: ``motor_K`` for all, per
    joint, or :data:`DEFAULT_MOTOR_K`) and the ``velocity_limit``/``effort_limit``
    URDF gives (0 or absent means "no limit": the field is left out, as zmpguard's
    own URDF reader, codegen/urdf.py, reads them)."""
    lower = -math.pi if jt.lower is None or jt.type == "continuous" else jt.lower
    upper = math.pi if jt.upper is None or jt.type == "continuous" else jt.upper
    K = motor_K.get(jt.name, DEFAULT_MOTOR_K) if isinstance(motor_K, Mapping) else (
        DEFAULT_MOTOR_K if motor_K is None else float(motor_K))
    entry: dict[str, Any] = {"limits": [float(lower), float(upper)], "K": K}
    for key, v in (("velocity_limit", jt.velocity), ("effort_limit", jt.effort)):
        if v is not None and v > 0.0:
            entry[key] = float(v)
    return entry


def robot_name_of(name: str | None, root: ET.Element) -> str:
    """``name``, else the URDF robot's name with non-identifier characters as ``_``."""
    return name or "".join(ch if (ch.isalnum() or ch in "_-.") else "_" for ch in (root.get("name") or "robot"))


def import_urdf(
    source: str | Path,
    stance_link: str,
    *,
    keep: Sequence[str] | None = None,
    lock: Mapping[str, float] | None = None,
    support: tuple[float, float] | None = None,
    ground_z: float | None = None,
    points: Mapping[str, tuple[str, float, float]] | None = None,
    motor_K: float | Mapping[str, float] | None = None,
    fix_inertia: bool = False,
    axis_tolerance: float = AXIS_TOLERANCE,
    name: str | None = None,
    gravity: float = 9.81,
    all_points: bool = False,
    package_dirs: Mapping[str, str] | None = None,
) -> ImportResult:
    """The sagittal planar model of a URDF about ``stance_link`` (see the module doc).

    Args:
        source: URDF path (or URDF text starting with ``<``).
        stance_link: the link that stands on the ground (the sole); its x axis
            points forward along the sole, its z axis up.
        keep: joints to keep (default: every revolute joint parallel to the sole's
            y within ``axis_tolerance`` that is neither locked nor mimicked).
        lock: joint -> value (rad; m for prismatic) for locked joints (default 0).
        support: (heel, toe), m along the sole's x; default: the x-extent of the
            stance link's box collision(s), else of its mesh's vertices on the
            sole plane (collision mesh, else visual; see :func:`stance_sole`).
        ground_z: the sole plane, z in the stance link's frame (m); default: the
            bottom of its box collision(s), else of its mesh, else 0 with a
            warning (``ImportResult.warnings``).
        points: extra named points ``name -> (link, x, z)`` in that link's frame
            (y = 0).
        all_points: a named point at every link's origin; by default only at
            links with mass or a role (:func:`point_links`).
        package_dirs: ``package://`` name -> folder, for meshes outside the
            URDF's own tree.
        motor_K: one K (1/s) for every joint or a mapping joint -> K (default
            ``DEFAULT_MOTOR_K``).
        fix_inertia: repair non-physical inertias instead of refusing them.
        axis_tolerance: rad, see :data:`AXIS_TOLERANCE`.

    Raises :class:`DescriptionError` naming the link or joint at fault.
    """
    if ground_z is not None:
        ground_z = inputs.number(ground_z, "--ground-z", DescriptionError, lo=-100.0, hi=100.0, unit="m")
    axis_tolerance = inputs.number(axis_tolerance, "--axis-tolerance", DescriptionError, lo=0.0, hi=math.pi / 2,
                                   unit="rad")
    P = posed_urdf(source, stance_link, lock, keep or ())
    sha, src_name, root = P.sha, P.src_name, P.root
    links, joints, lock, notes = P.links, P.joints, P.lock, P.notes
    ref_value, R_of, p_of = P.ref_value, P.R_of, P.p_of
    points = dict(points or {})
    if keep is not None:
        both = sorted(set(keep) & set(lock))
        if both:
            raise DescriptionError(f"joint(s) {', '.join(both)} both kept and locked", field="keep")


    # Ground plane and support from the stance link's boxes, else its meshes (its own frame).
    warnings: list[str] = []
    sole = stance_sole(P, stance_link, package_dirs, warnings)
    ground_z_given = ground_z is not None
    ground_z = sole_plane(sole, ground_z, stance_link, warnings)
    if support is None:
        if sole.contact.size == 0:
            raise DescriptionError(
                f"stance link {stance_link!r} has no box collision or mesh to take the support from; pass "
                "--support HEEL TOE (m along the sole's x; support=(heel, toe))", field="support")
        support = (float(sole.contact[:, 0].min()), float(sole.contact[:, 0].max()))
    # World frame = stance frame shifted to the sole plane.
    to_sole_frame(P, stance_link, ground_z)
    up = upright_warning(P, stance_link)
    if up:
        warnings.append(up)

    # Kept joints.
    def y_angle(j: _Joint3) -> tuple[float, int]:
        a = R_of[j.child] @ j.axis
        return math.asin(min(1.0, math.hypot(a[0], a[2]))), (1 if a[1] > 0 else -1)

    followed = {j.mimic[0] for j in joints.values() if j.mimic is not None}
    if keep is None:
        moved_mass = moved_mass_function(P, stance_link)
        kept_set = set()
        for j in joints.values():
            if j.type not in ("revolute", "continuous") or j.mimic is not None or j.name in lock:
                continue
            ang, _ = y_angle(j)
            if axis_tolerance < ang <= NEAR_PARALLEL and moved_mass(j) > 0.0:
                notes.append(f"joint {j.name!r} is {ang:.2g} rad off y, above the axis tolerance "
                             f"{axis_tolerance:g} rad: locked at {ref_value(j.name)} (--axis-tolerance "
                             f"{10 ** math.ceil(math.log10(ang)):g} keeps it, or --keep it)")
            if ang <= axis_tolerance:
                if j.name in followed:
                    notes.append(f"joint {j.name!r} is parallel to y but has mimic joints: locked at "
                                 f"{ref_value(j.name)} (the planar model has no coupled coordinates)")
                    continue
                if moved_mass(j) <= 0.0:
                    notes.append(f"joint {j.name!r} is parallel to y but moves no mass: locked at 0")
                    continue
                kept_set.add(j.name)
    else:
        kept_set = set(keep)
        for jn in keep:
            j = joints[jn]
            if j.type not in ("revolute", "continuous"):
                raise DescriptionError(f"joint {jn!r} is {j.type!r}; only revolute joints can be kept",
                                       field="keep")
            if j.mimic is not None:
                raise DescriptionError(f"joint {jn!r} mimics {j.mimic[0]!r}; it cannot be an independent "
                                       "coordinate of the planar model: keep neither or lock it", field="keep")
            ang, _ = y_angle(j)
            if ang > axis_tolerance:
                a = R_of[j.child] @ j.axis
                raise DescriptionError(
                    f"joint {jn!r} is not a pitch joint: its axis in the sole frame is {a.round(6).tolist()}, "
                    f"{ang:.3g} rad ({math.degrees(ang):.4g} deg) off y with the other joints locked as given "
                    f"(tolerance {axis_tolerance:g} rad); the reduction would not be planar (lock it, or pass "
                    "--axis-tolerance if the tilt is round-off)", field="keep")
    for j in joints.values():
        if j.mimic is not None and j.mimic[0] in kept_set:
            raise DescriptionError(
                f"joint {j.name!r} mimics the kept joint {j.mimic[0]!r}; the planar model has no coupled "
                f"coordinates: lock {j.mimic[0]!r}", field=f"joint {j.name!r}.mimic")
    for jn in sorted(kept_set):
        ang, _ = y_angle(joints[jn])
        if ang > 1e-12:
            notes.append(f"joint {jn!r}: axis {ang:.2g} rad off y, taken as parallel")
    if not kept_set:
        raise DescriptionError("no joint is kept: none is a revolute joint parallel to the sole's y axis "
                               "(check --stance-link and --lock)" + ("; " + "; ".join(notes) if notes else ""),
                               field="keep")

    # Inertia checks (every link that has mass counts, kept or merged).
    fixes: dict[str, np.ndarray] = {}
    for lk in links.values():
        check_link_inertia(lk, fix_inertia, fixes, notes)

    # Bodies: links joined by non-kept joints; then the tree of kept joints.
    body_of, order, origin = rigid_bodies(P, stance_link, kept_set, lambda j: y_angle(j)[1])

    # Named points: link origins and user points; names must be unique identifiers.
    pts: dict[str, dict[str, list[float]]] = {h: {} for h, *_ in order}
    heel, toe = float(support[0]), float(support[1])
    pts[stance_link]["heel"] = [heel, 0.0]
    pts[stance_link]["toe"] = [toe, 0.0]

    add_point = point_adder(P, body_of, origin, pts, lambda w: [float(w[0]), float(w[2])])

    for ln in point_links(links, all_points):
        if ln in ("heel", "toe"):
            continue
        add_point(ln, ln, np.zeros(3))
    for pname, (ln, x, z) in points.items():
        if ln not in links:
            raise DescriptionError(f"point {pname!r} names unknown link {ln!r}", field="--point")
        add_point(pname, ln, np.array([x, 0.0, z]))

    # Merged mass properties and the planar links.
    planar_links: list[dict[str, Any]] = []
    kept_order: list[str] = []
    check_motor_K(motor_K, kept_set)
    extra_limits: dict[str, dict[str, float]] = {}
    for head, jt, pb, sign in order:
        members, m, c = body_mass_com(P, body_of, head, jt)
        Iyy = 0.0
        for ln in members:
            lk = links[ln]
            Iw = R_of[ln] @ lk.inertia @ R_of[ln].T
            ci = R_of[ln] @ lk.com + p_of[ln]
            Iyy += Iw[1, 1] + lk.mass * ((ci[0] - c[0]) ** 2 + (ci[2] - c[2]) ** 2)
        o = origin[head]
        entry: dict[str, Any] = {"name": head}
        if jt is not None:
            po = origin[pb]
            entry["parent"] = pb
            entry["joint"] = {"name": jt.name, "origin": [float(o[0] - po[0]), float(o[2] - po[2])],
                              "pitch": 0.0, "axis": "y" if sign > 0 else "-y", **joint_entry(jt, motor_K)}
            kept_order.append(jt.name)
            extra_limits[jt.name] = {k: v for k, v in (("velocity", jt.velocity), ("effort", jt.effort))
                                     if v is not None}
        entry["mass"] = float(m)
        entry["com"] = [float(c[0] - o[0]), float(c[2] - o[2])]
        entry["inertia"] = float(max(Iyy, 0.0))
        entry["points"] = pts[head]
        planar_links.append(entry)

    locked = {jn: ref_value(jn) for jn in joints if jn not in kept_set}
    robot_name = robot_name_of(name, root)
    inertia_fixes: dict[str, list[float]] = {}
    for ln, I in fixes.items():
        # Back into the <inertial> frame of the file, so the fix can be written there.
        lx = next(x for x in root.findall("link") if x.get("name") == ln)
        R, _ = _origin3(lx.find("inertial/origin"), f"link {ln!r}.inertial.origin")
        Ii = R.T @ I @ R
        inertia_fixes[ln] = [float(Ii[0, 0]), float(Ii[0, 1]), float(Ii[0, 2]),
                             float(Ii[1, 1]), float(Ii[1, 2]), float(Ii[2, 2])]
    provenance: dict[str, Any] = {
        "source": src_name,
        "sha256": sha,
        "stance_link": stance_link,
        "ground_z": float(ground_z),
        "sole_from": "--ground-z" if ground_z_given else sole.source,
        "axis_tolerance": float(axis_tolerance),
        "kept": kept_order,
        "locked": {jn: float(v) for jn, v in locked.items() if joints[jn].type != "fixed"},
        "fixed_merged": sorted(jn for jn in joints if joints[jn].type == "fixed"),
        "limits": extra_limits,
        "inertia_fixes": inertia_fixes,
        "notes": notes,
        "warnings": warnings,
    }
    data = {
        "name": robot_name,
        "description": f"sagittal model of {src_name} about {stance_link} (zmpguard import)",
        "gravity": gravity,
        "support": [heel, toe],
        "links": planar_links,
    }
    desc = RobotDescription.from_dict(data, source=src_name)
    kept_order = desc.joint_names  # the order of q (depth-first from the stance link)
    provenance["kept"] = kept_order
    desc = dataclasses.replace(desc, provenance=provenance)
    for n in notes:
        log.info("%s", n)
    for w in warnings:
        log.warning("%s", w)
    return ImportResult(desc, provenance, kept_order, locked, inertia_fixes, notes, warnings)
