"""URDF export and import of planar robot descriptions.

The planar model (:mod:`zmpguard.codegen.description`) maps onto a small subset of
URDF: a fixed-base tree whose root link is the stance foot (its frame is the
world frame, the ground is z = 0) and whose joints are all ``revolute`` about
``0 1 0`` or ``0 -1 0``, with origins in the x-z plane (y = 0) and only a pitch
rotation. Conventions are the URDF ones, which agree with zmpguard's: the child
frame of a joint is ``T(origin) R_y(pitch) R_y(axis * q)``, so a positive angle
about +y turns +z toward +x.

URDF has no fields for the support interval, the motor constants K or named
points. :func:`description_to_urdf` therefore

* gives the root link a box ``<collision>`` whose x-extent is the support
  interval ``[heel, toe]`` (bottom face on the ground z = 0), and
* embeds a comment ``<!-- zmpguard: {json} -->`` carrying name, description,
  gravity, support, per-joint K and the named points,

and :func:`description_from_urdf` reads both back, so that export followed by
import restores the description exactly. URDF written by other tools is accepted
when it is planar; what it lacks comes from the arguments or the documented
defaults. Units are SI (m, kg, kg m^2, rad, 1/s).
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from typing import Any, Mapping, Sequence

from zmpguard.codegen.description import DEFAULT_MOTOR_K, RobotDescription
from zmpguard.runtime import inputs
from zmpguard.runtime.errors import DescriptionError
from zmpguard.runtime.inputs import excerpt

__all__ = [
    "description_to_urdf",
    "description_from_urdf",
    "COMMENT_TAG",
    "SUPPORT_BOX_SIZE_Y",
    "SUPPORT_BOX_SIZE_Z",
    # URDF parsing pieces the importers (zmpguard.codegen.urdf_import) share
    "parse_floats",
    "parse_urdf_xml",
    "rpy_matrix",
]

#: Prefix of the comment that carries the fields URDF has no place for.
COMMENT_TAG = "zmpguard:"
#: Width (y, m) of the root link's support box; irrelevant to the planar model.
SUPPORT_BOX_SIZE_Y = 0.1
#: Height (z, m) of the root link's support box; its bottom face lies on z = 0.
SUPPORT_BOX_SIZE_Z = 0.01

# Joint limits URDF requires for revolute joints but the planar model does not
# use: large, so that a simulator loading the URDF never saturates.
_EFFORT_LIMIT = 1.0e4  # N m
_VELOCITY_LIMIT = 1.0e3  # rad/s


def _effort_velocity(lim: Any, where: str) -> dict[str, float]:
    """``effort_limit`` / ``velocity_limit`` from a ``<limit effort velocity>`` element.
    Absent, zero or at least the placeholders zmpguard writes for "no limit" (the
    values above) reads as no limit, so that an exported description reads back unchanged."""
    out: dict[str, float] = {}
    if lim is None:
        return out
    for attr, key, none_at in (("effort", "effort_limit", _EFFORT_LIMIT), ("velocity", "velocity_limit",
                                                                         _VELOCITY_LIMIT)):
        if lim.get(attr) is None:
            continue
        val = _float_attr(lim, attr, 0.0, f"{where}.limit.{attr}")
        if 0 < val < none_at:
            out[key] = val
    return out


# ixx and izz play no part in planar motion (the angular velocity stays along y);
# a point mass (iyy = 0) still gets a tiny positive value so that simulators
# that demand a positive-definite inertia (MuJoCo) accept the file.
_MIN_OFF_PLANE_INERTIA = 1.0e-9  # kg m^2
# Tolerance for "lies in the x-z plane" / "is a pure rotation about y".
_PLANAR_TOL = 1.0e-9


# --------------------------------------------------------------------- export
def _num(x: float) -> str:
    """A float as the shortest text that parses back to the same double."""
    return repr(float(x))


def _json_for_comment(data: Mapping[str, Any]) -> str:
    """JSON text that may sit inside an XML comment.

    XML forbids ``--`` inside comments. In JSON output it can only occur inside a
    string (numbers carry one sign at most), where ``\\u002d`` is an equivalent
    escape, so the replacement keeps the JSON value unchanged.
    """
    text = json.dumps(data, sort_keys=False, allow_nan=False)
    while "--" in text:
        text = text.replace("--", "-\\u002d")
    return text


def description_to_urdf(desc: RobotDescription) -> str:
    """The description as URDF text (fixed base at the stance foot).

    Each joint becomes a ``revolute`` joint with axis ``0 1 0`` (or ``0 -1 0``),
    origin ``xyz = (x, 0, z)`` in the parent frame and ``rpy = (0, pitch, 0)``,
    limits ``[lower, upper]`` rad and large effort/velocity limits. Each link's
    ``<inertial>`` sits at its CoM ``(x, 0, z)``: ``iyy`` is the planar inertia
    about the CoM (kg m^2); ``ixx = izz = iyy`` (or 1e-9 kg m^2 for a point
    mass), off-diagonals 0 -- only ``iyy`` affects planar motion. The root link
    gets a box collision spanning the support interval in x with its bottom at
    z = 0, and a ``zmpguard`` comment keeps support, gravity, name, description,
    motor constants and named points for :func:`description_from_urdf`.
    """
    robot = ET.Element("robot", {"name": desc.name})
    meta = {
        "name": desc.name,
        "description": desc.description,
        "gravity": desc.gravity,
        "support": [desc.support[0], desc.support[1]],
        "K": {lk.joint.name: lk.joint.K for lk in desc.joint_links if lk.joint is not None},
        "points": {lk.name: {p: [v[0], v[1]] for p, v in lk.points.items()} for lk in desc.links},
    }
    robot.append(ET.Comment(f" {COMMENT_TAG} {_json_for_comment(meta)} "))

    for lk in desc.links:
        link = ET.SubElement(robot, "link", {"name": lk.name})
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", {"xyz": f"{_num(lk.com[0])} 0 {_num(lk.com[1])}", "rpy": "0 0 0"})
        ET.SubElement(inertial, "mass", {"value": _num(lk.mass)})
        off_plane = lk.inertia if lk.inertia > 0 else _MIN_OFF_PLANE_INERTIA
        ET.SubElement(
            inertial,
            "inertia",
            {
                "ixx": _num(off_plane),
                "ixy": "0",
                "ixz": "0",
                "iyy": _num(lk.inertia),
                "iyz": "0",
                "izz": _num(off_plane),
            },
        )
        if lk.parent is None:
            heel, toe = desc.support
            collision = ET.SubElement(link, "collision", {"name": "support"})
            ET.SubElement(
                collision,
                "origin",
                {"xyz": f"{_num(0.5 * (heel + toe))} 0 {_num(0.5 * SUPPORT_BOX_SIZE_Z)}", "rpy": "0 0 0"},
            )
            geometry = ET.SubElement(collision, "geometry")
            ET.SubElement(
                geometry,
                "box",
                {"size": f"{_num(toe - heel)} {_num(SUPPORT_BOX_SIZE_Y)} {_num(SUPPORT_BOX_SIZE_Z)}"},
            )

    for lk in desc.joint_links:
        j = lk.joint
        assert j is not None and lk.parent is not None
        joint = ET.SubElement(robot, "joint", {"name": j.name, "type": "revolute"})
        ET.SubElement(joint, "parent", {"link": lk.parent})
        ET.SubElement(joint, "child", {"link": lk.name})
        ET.SubElement(
            joint,
            "origin",
            {"xyz": f"{_num(j.origin[0])} 0 {_num(j.origin[1])}", "rpy": f"0 {_num(j.pitch)} 0"},
        )
        ET.SubElement(joint, "axis", {"xyz": "0 1 0" if j.axis > 0 else "0 -1 0"})
        ET.SubElement(
            joint,
            "limit",
            {
                "lower": _num(j.lower),
                "upper": _num(j.upper),
                "effort": _num(j.effort_limit if j.effort_limit is not None else _EFFORT_LIMIT),
                "velocity": _num(j.velocity_limit if j.velocity_limit is not None else _VELOCITY_LIMIT),
            },
        )

    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


# --------------------------------------------------------------------- import
def parse_floats(text: str | None, count: int, default: Sequence[float], where: str) -> list[float]:
    """Parse ``count`` finite floats from a URDF attribute (``None`` -> default)."""
    if text is None:
        return list(default)
    parts = text.split()
    if len(parts) != count:
        raise DescriptionError(f"expected {count} numbers, found {excerpt(text)}", field=where)
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise DescriptionError(f"expected {count} numbers, found {excerpt(text)}", field=where) from None
    if not all(math.isfinite(v) for v in values):
        raise DescriptionError(f"expected finite numbers, found {excerpt(text)}", field=where)
    return values


def _float_attr(elem: ET.Element, attr: str, default: float | None, where: str) -> float:
    text = elem.get(attr)
    if text is None:
        if default is None:
            raise DescriptionError(f"missing attribute {attr!r}", field=where)
        return default
    return parse_floats(text, 1, [default or 0.0], where)[0]


def rpy_matrix(rpy: Sequence[float]) -> list[list[float]]:
    """URDF fixed-axis roll-pitch-yaw: R = R_z(yaw) R_y(pitch) R_x(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def _pitch_of(rpy: Sequence[float], what: str, where: str) -> float:
    """The pitch of an rpy triple that must be a pure rotation about +y.

    Judged on the rotation matrix rather than the numbers, so that equivalent
    triples such as ``(pi, 0, pi)`` = R_y(pi) are accepted.
    """
    R = rpy_matrix(rpy)
    keeps_y = (
        abs(R[0][1]) <= _PLANAR_TOL
        and abs(R[2][1]) <= _PLANAR_TOL
        and abs(R[1][0]) <= _PLANAR_TOL
        and abs(R[1][2]) <= _PLANAR_TOL
        and abs(R[1][1] - 1.0) <= _PLANAR_TOL
    )
    if not keeps_y:
        raise DescriptionError(
            f"{what} has rpy {list(rpy)}: only a pitch (rotation about y, rpy = 0 p 0) keeps the "
            "x-z plane; roll and yaw are not planar",
            field=where,
        )
    pitch = math.atan2(R[0][2], R[0][0])
    # Keep the given number when it already is the pitch (exact round trip, and
    # angles beyond +-pi survive).
    if abs(rpy[0]) <= _PLANAR_TOL and abs(rpy[2]) <= _PLANAR_TOL:
        return float(rpy[1])
    return pitch


def _origin(elem: ET.Element | None, what: str, where: str) -> tuple[float, float, float]:
    """(x, z, pitch) of an ``<origin>`` that must lie in the x-z plane."""
    if elem is None:
        return 0.0, 0.0, 0.0
    xyz = parse_floats(elem.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where}.xyz")
    rpy = parse_floats(elem.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where}.rpy")
    if abs(xyz[1]) > _PLANAR_TOL:
        raise DescriptionError(
            f"{what} has origin y = {xyz[1]}: a planar robot lies in the x-z plane (y = 0)",
            field=f"{where}.xyz",
        )
    return xyz[0], xyz[2], _pitch_of(rpy, what, f"{where}.rpy")


def _find_comment(root: ET.Element) -> dict[str, Any] | None:
    """The JSON of the ``zmpguard`` comment, or None when there is none."""
    for node in root.iter():
        if node.tag is ET.Comment and isinstance(node.text, str):
            text = node.text.strip()
            if text.startswith(COMMENT_TAG):
                body = text[len(COMMENT_TAG):]
                # The JSON must not be nested past the input layer's depth limit:
                # json.loads recurses, and 500 levels of "[" would be a RecursionError.
                if len(body) > inputs.MAX_YAML_BYTES:
                    raise DescriptionError(f"{len(body):,} characters; at most {inputs.MAX_YAML_BYTES:,}",
                                           field="zmpguard comment")
                try:
                    meta = json.loads(body)
                except ValueError as exc:
                    raise DescriptionError(f"not valid JSON: {excerpt(str(exc), 200)}", field="zmpguard comment") from None
                except RecursionError:
                    raise DescriptionError(f"nested deeper than {inputs.MAX_DEPTH} levels",
                                           field="zmpguard comment") from None
                inputs.check_structure(meta, "zmpguard comment", DescriptionError)
                if not isinstance(meta, dict):
                    raise DescriptionError(
                        f"expected a JSON object, found {type(meta).__name__}", field="zmpguard comment"
                    )
                return meta
    return None


def _support_from_collision(link: ET.Element) -> tuple[float, float] | None:
    """World x-extent of the root link's box collision(s), or None if it has none.

    The box's corners are placed by the collision origin (full rpy), so a shifted
    or pitched box still gives the interval it covers on x; several boxes give
    the union.
    """
    lo, hi = math.inf, -math.inf
    for k, col in enumerate(link.findall("collision")):
        box = col.find("geometry/box")
        if box is None:
            continue
        where = f"link {link.get('name')!r} collision[{k}]"
        size = parse_floats(box.get("size"), 3, (0.0, 0.0, 0.0), f"{where}.box.size")
        org = col.find("origin")
        xyz = parse_floats(None if org is None else org.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where}.origin.xyz")
        rpy = parse_floats(None if org is None else org.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where}.origin.rpy")
        R = rpy_matrix(rpy)
        # x-extent of a rotated box: centre +- sum_k |R[0][k]| size_k / 2.
        half = sum(abs(R[0][i]) * abs(size[i]) / 2.0 for i in range(3))
        lo, hi = min(lo, xyz[0] - half), max(hi, xyz[0] + half)
    if lo > hi:
        return None
    return lo, hi


def parse_urdf_xml(text: str) -> ET.Element:
    """The root ``<robot>`` element of a URDF text, comments kept (one of them may carry the
    zmpguard fields); a text that is not XML, too large, or whose root is not ``<robot>`` raises
    :class:`~zmpguard.runtime.errors.DescriptionError` (field ``urdf``)."""
    root = inputs.parse_xml(text, "urdf", DescriptionError)
    if root.tag != "robot":
        raise DescriptionError(f"the root element is <{excerpt(root.tag, 40)}>, expected <robot>", field="urdf")
    return root


def _joint_K(
    joint: str, meta_K: Any, motor_K: float | Mapping[str, float] | None
) -> Any:
    """K of one joint: the comment's, else the argument's, else DEFAULT_MOTOR_K."""
    if isinstance(meta_K, Mapping) and joint in meta_K:
        return meta_K[joint]
    if motor_K is None:
        return DEFAULT_MOTOR_K
    if isinstance(motor_K, Mapping):
        return motor_K.get(joint, DEFAULT_MOTOR_K)
    return motor_K


def description_from_urdf(
    text: str,
    support: tuple[float, float] | None = None,
    motor_K: float | Mapping[str, float] | None = None,
    name: str | None = None,
    gravity: float = 9.81,
) -> RobotDescription:
    """Import the planar subset of URDF as a validated :class:`RobotDescription`.

    Accepted: ``revolute`` joints (``continuous`` ones get limits +-pi; a
    revolute joint without ``<limit>`` gets +-pi too) whose axis is parallel to y
    (normalised; ``0 -1 0`` becomes ``axis: -y``), whose origin has y = 0 and
    whose rotation is a pure pitch; ``<inertial>`` origins with y = 0 and only a
    pitch (which leaves ``iyy`` unchanged). Only ``iyy`` (kg m^2, about the CoM)
    enters the planar model; ``<dynamics>``, ``<mimic>``, visuals and other
    inertia entries are ignored. ``fixed``, ``prismatic``, ``floating`` and
    ``planar`` joints are refused: merge fixed links into their parent first.
    The root (stance foot, world frame) is the one link that is no joint's child.

    Fields URDF lacks, in order of precedence:

    * support ``(heel, toe)`` (world x, m): the ``zmpguard`` comment, else the
      ``support`` argument, else the x-extent of the root link's box collision(s);
      otherwise a :class:`DescriptionError`.
    * motor constants K (1/s): the comment, else ``motor_K`` (one float for all
      joints, or a mapping joint name -> K; joints it omits get the default),
      else ``DEFAULT_MOTOR_K`` = 100 1/s (a 10 ms motor time constant).
    * named points: the comment, else one point per link, named after the link,
      at its frame origin (0, 0).
    * gravity (m/s^2) and description: the comment, else ``gravity`` and "".
    * name: the ``name`` argument, else the comment, else ``<robot name>``.

    Every problem is a :class:`DescriptionError` naming the joint, link or field;
    the result passes through :meth:`RobotDescription.from_dict`, so the
    validation is the same as for YAML.
    """
    root = parse_urdf_xml(text)
    meta = _find_comment(root) or {}

    links_xml = root.findall("link")
    joints_xml = root.findall("joint")
    link_names: list[str] = []
    for k, lk in enumerate(links_xml):
        lname = lk.get("name")
        if not lname:
            raise DescriptionError("a <link> has no name", field=f"link[{k}]")
        inputs.check_name(lname, f"link[{k}].name", DescriptionError, what="link name")
        if lname in link_names:
            raise DescriptionError(f"two <link> elements are named {lname!r} (links {link_names.index(lname)} and "
                                   f"{k}); give each link its own name", field=f"link[{k}].name")
        link_names.append(lname)
    if not joints_xml:
        raise DescriptionError(f"the URDF has {len(links_xml)} link(s) and no <joint>: a robot to balance needs at "
                               "least one revolute joint about y", field="joint")

    # Joints: parse and check planarity; map child link -> (parent, joint dict).
    parent_of: dict[str, tuple[str, dict[str, Any]]] = {}
    meta_K = meta.get("K")
    for k, jx in enumerate(joints_xml):
        jname = jx.get("name")
        if not jname:
            raise DescriptionError("a <joint> has no name", field=f"joint[{k}]")
        inputs.check_name(jname, f"joint[{k}].name", DescriptionError, what="joint name")
        where = f"joint {jname!r}"
        jtype = jx.get("type")
        if jtype in ("fixed", "prismatic", "floating", "planar"):
            hint = (
                "merge fixed links into their parent before import"
                if jtype == "fixed"
                else "a planar robot has revolute joints about y only"
            )
            raise DescriptionError(
                f"joint {jname!r} is {jtype!r}; only revolute (or continuous) joints about y are "
                f"supported: {hint}",
                field=f"{where}.type",
            )
        if jtype not in ("revolute", "continuous"):
            raise DescriptionError(
                f"joint {jname!r} has unknown type {excerpt(jtype)}; only revolute (or continuous) joints "
                "about y are supported",
                field=f"{where}.type",
            )
        pe, ce = jx.find("parent"), jx.find("child")
        parent = None if pe is None else pe.get("link")
        child = None if ce is None else ce.get("link")
        if not parent or not child:
            raise DescriptionError(
                f"joint {jname!r} needs <parent link=...> and <child link=...>", field=where
            )
        for role, lname in (("parent", parent), ("child", child)):
            if lname not in link_names:
                raise DescriptionError(
                    f"joint {jname!r} names unknown {role} link {excerpt(lname)}", field=f"{where}.{role}"
                )
        if child in parent_of:
            raise DescriptionError(
                f"link {child!r} is the child of joints {parent_of[child][1]['name']!r} and "
                f"{jname!r}; URDF is a tree (one parent joint per link)",
                field=f"{where}.child",
            )
        x, z, pitch = _origin(jx.find("origin"), f"joint {jname!r}", f"{where}.origin")
        ax = jx.find("axis")
        # URDF's default axis is x, which is not planar.
        axis_v = parse_floats(None if ax is None else ax.get("xyz"), 3, (1.0, 0.0, 0.0), f"{where}.axis")
        norm = math.sqrt(sum(c * c for c in axis_v))
        if norm == 0.0 or abs(axis_v[0]) > _PLANAR_TOL * norm or abs(axis_v[2]) > _PLANAR_TOL * norm:
            raise DescriptionError(
                f"joint {jname!r} has axis {axis_v}: only rotations about y (0 1 0 or 0 -1 0) are "
                "planar",
                field=f"{where}.axis",
            )
        if jtype == "continuous" or jx.find("limit") is None:
            lower, upper = -math.pi, math.pi
        else:
            lim = jx.find("limit")
            assert lim is not None
            # URDF's defaults for missing bounds are 0 (validation then names them).
            lower = _float_attr(lim, "lower", 0.0, f"{where}.limit.lower")
            upper = _float_attr(lim, "upper", 0.0, f"{where}.limit.upper")
        extra = _effort_velocity(jx.find("limit"), where)
        parent_of[child] = (
            parent,
            {
                "name": jname,
                "origin": [x, z],
                "pitch": pitch,
                "axis": "y" if axis_v[1] > 0 else "-y",
                "limits": [lower, upper],
                "K": _joint_K(jname, meta_K, motor_K),
                **extra,
            },
        )

    roots = [n for n in link_names if n not in parent_of]
    if len(roots) != 1:
        raise DescriptionError(
            f"expected exactly one root link (a link that is no joint's child: the stance foot), "
            f"found {len(roots)}" + (f": {', '.join(roots)}" if roots else ""),
            field="links",
        )
    if isinstance(motor_K, Mapping):
        unknown = sorted(str(k) for k in motor_K if k not in {j["name"] for _, j in parent_of.values()})
        if unknown:
            raise DescriptionError(f"unknown joint(s) {', '.join(unknown)}", field="motor_K")

    meta_points = meta.get("points")
    if meta_points is not None and not isinstance(meta_points, Mapping):
        raise DescriptionError("expected a mapping link -> points", field="zmpguard comment.points")

    links: list[dict[str, Any]] = []
    for lx, lname in zip(links_xml, link_names):
        where = f"link {lname!r}"
        mass, com, iyy = 0.0, [0.0, 0.0], 0.0  # URDF: a link without <inertial> is massless
        inertial = lx.find("inertial")
        if inertial is not None:
            cx, cz, _ = _origin(inertial.find("origin"), f"link {lname!r} inertial", f"{where}.inertial.origin")
            com = [cx, cz]
            me = inertial.find("mass")
            if me is not None:
                mass = _float_attr(me, "value", None, f"{where}.inertial.mass")
            ie = inertial.find("inertia")
            if ie is not None:
                # iyy is invariant under the pitch of the inertial frame.
                iyy = _float_attr(ie, "iyy", 0.0, f"{where}.inertial.inertia.iyy")
        entry: dict[str, Any] = {"name": lname}
        if lname in parent_of:
            entry["parent"] = parent_of[lname][0]
            entry["joint"] = parent_of[lname][1]
        entry["mass"] = mass
        entry["com"] = com
        entry["inertia"] = iyy
        if meta_points is not None:
            pts = meta_points.get(lname)
            if pts:
                entry["points"] = pts
        else:
            entry["points"] = {lname: [0.0, 0.0]}
        links.append(entry)

    if "support" in meta:
        sup: Any = meta["support"]
    elif support is not None:
        sup = [support[0], support[1]] if isinstance(support, (list, tuple)) and len(support) == 2 else support
    else:
        sup = _support_from_collision(links_xml[link_names.index(roots[0])])
        if sup is None:
            raise DescriptionError(
                "the URDF gives no support interval: pass support=(heel, toe) (world x, m) or "
                "`--support HEEL TOE`, or give the root link a box collision spanning the foot",
                field="support",
            )
        sup = [sup[0], sup[1]]

    robot_name = name if name is not None else meta.get("name", root.get("name") or "robot")
    if name is None and "name" not in meta and isinstance(robot_name, str):
        # URDF robot names are free text; the planar description wants an identifier.
        robot_name = "".join(c if (c.isascii() and (c.isalnum() or c in "_-.")) else "_"
                             for c in robot_name).lstrip(".-")[: inputs.MAX_NAME_LENGTH] or "robot"
    data: dict[str, Any] = {
        "name": robot_name,
        "description": meta.get("description", ""),
        "gravity": meta.get("gravity", gravity),
        "support": sup,
        "links": links,
    }
    return RobotDescription.from_dict(data, source="URDF")
