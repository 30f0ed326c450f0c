"""Spatial (3-D) robot descriptions: the data classes, YAML layout and validation.

A spatial robot is a tree of rigid links rooted at the stance sole, whose frame
is the world frame: x forward along the sole, y to the left, z up, the ground
the plane z = 0 (gravity along -z). Every joint is revolute about an arbitrary
axis. The support polygon lies on the ground in the sole frame and bounds the
2-D ZMP ``p = (-n_y / f_z, n_x / f_z)``.

Kinematics of a joint (URDF's): the child frame is the parent frame moved to
``origin`` (parent coordinates), turned by the fixed rotation ``rpy`` (roll,
pitch, yaw about the fixed x, y, z axes, URDF order) and then by the joint angle
about ``axis`` (child coordinates, unit length after normalisation, right-hand
rule).

Units are SI: metres, kilograms, kg m^2, seconds, radians, 1/s for the motor
constant K of ``tau' + K tau = v``.

YAML layout (``model: spatial`` selects it; the planar layout is
:mod:`zmpguard.codegen.description`)::

    name: talos_one_foot
    model: spatial
    gravity: 9.81
    support: [[-0.1, -0.065], [0.11, -0.065], [0.11, 0.065], [-0.1, 0.065]]
    links:
      - name: sole                      # the root: no parent, no joint
        mass: 1.2
        com: [0.0, 0.0, 0.05]           # (x, y, z) in the link frame
        inertia: [ixx, ixy, ixz, iyy, iyz, izz]   # about the CoM, link axes
        points: {toe: [0.11, 0.0, 0.0]}
      - name: shin
        parent: sole
        joint: {name: ankle_pitch, origin: [0, 0, 0.1], rpy: [0, 0, 0],
                axis: [0, 1, 0], limits: [-1, 1], K: 100.0}
        ...

``support`` lists the polygon's vertices (x, y) in the sole frame, m; it must be
convex with at least three vertices (either orientation; it is stored
counter-clockwise).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from zmpguard.codegen import description_fields as _fields
from zmpguard.codegen.description_fields import (  # the shared checks, under their local names
    mapping as _mapping,
    name as _name,
    no_unknown as _no_unknown,
    number as _number,
    required as _required,
    where as _w,
)
from zmpguard.codegen.description import RobotDescription
from zmpguard.codegen.description_fields import (
    DEFAULT_MOTOR_K,
    MAX_ANGLE,
    MAX_INERTIA,
    MAX_LENGTH,
)
from zmpguard.runtime.errors import DescriptionError
from zmpguard.runtime.inputs import excerpt

__all__ = [
    "SpatialJoint",
    "SpatialLink",
    "SpatialDescription",
    "parse_spatial",
    "spatial_from_planar",
    "rpy_matrix",
    "convex_ccw",
]

_TOP_KEYS = {"name", "model", "description", "gravity", "support", "links", "provenance"}
_LINK_KEYS = {"name", "parent", "joint", "mass", "com", "inertia", "points"}
_JOINT_KEYS = {"name", "origin", "rpy", "axis", "limits", "K", "velocity_limit", "effort_limit", "input_limit"}
# Inertia checks: relative to the largest principal moment, plus an absolute floor (kg m^2).
_INERTIA_RTOL = 1.0e-9
_INERTIA_ATOL = 1.0e-15


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass(frozen=True)
class SpatialJoint:
    """A revolute joint about ``axis`` connecting a link to its parent.

    Attributes:
        name: unique joint name (a coordinate of q).
        origin: joint position (x, y, z) in the parent frame, m.
        rpy: fixed rotation of the child frame at q = 0 (URDF roll, pitch, yaw), rad.
        axis: unit rotation axis in the child frame.
        lower, upper: joint limits, rad.
        K: motor constant of ``tau' + K tau = v``, 1/s.
        velocity_limit, effort_limit, input_limit: optional limits (rad/s, N m,
            N m/s; None: none).
    """

    name: str
    origin: tuple[float, float, float]
    axis: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lower: float = -math.pi
    upper: float = math.pi
    K: float = DEFAULT_MOTOR_K
    velocity_limit: float | None = None
    effort_limit: float | None = None
    input_limit: float | None = None


@dataclass(frozen=True)
class SpatialLink:
    """A rigid link; ``parent`` and ``joint`` are None for the root (the stance sole).

    Attributes:
        mass: kg (> 0).
        com: centre of mass (x, y, z) in the link frame, m.
        inertia: (ixx, ixy, ixz, iyy, iyz, izz) about the CoM in link axes, kg m^2
            (positive semi-definite, triangle inequality).
        points: named points (x, y, z) in the link frame, m.
    """

    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]
    parent: str | None = None
    joint: SpatialJoint | None = None
    points: Mapping[str, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def inertia_matrix(self) -> np.ndarray:
        """The 3 x 3 inertia tensor about the CoM, link axes, kg m^2."""
        a, b, c, d, e, f = self.inertia
        return np.array([[a, b, c], [b, d, e], [c, e, f]], dtype=float)


@dataclass(frozen=True)
class SpatialDescription(_fields.TreeViews[SpatialLink]):
    """A validated spatial robot. ``links[0]`` is the root (the stance sole, the
    world frame); links are in topological order, which is the order of q.
    ``support`` holds the support polygon's vertices (x, y), counter-clockwise."""

    name: str
    links: tuple[SpatialLink, ...]
    support: tuple[tuple[float, float], ...]
    gravity: float = 9.81
    description: str = ""
    provenance: Mapping[str, Any] = field(default_factory=dict)

    #: tells a spatial description from a planar one without an isinstance check
    spatial = True

    @property
    def support_polygon(self) -> np.ndarray:
        """(V, 2) vertices, counter-clockwise, m (sole frame)."""
        return np.asarray(self.support, dtype=float)

    def support_edges(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """``(E, d)``: the polygon as ``E p <= d`` (one row per edge, unit outward
        normals), shrunk by ``margin`` m. Edge i joins vertex i to vertex i + 1."""
        from zmpguard.runtime.spatial import polygon_edges

        return polygon_edges(self.support, margin)

    def to_dict(self) -> dict[str, Any]:
        """A plain dict in the YAML layout (round-trips through :func:`parse_spatial`)."""
        return _fields.tree_dict(
            self,
            support=[list(v) for v in self.support],
            joint_geometry=lambda j: {"origin": list(j.origin), "rpy": list(j.rpy), "axis": list(j.axis)},
            link_body=lambda lk: {"com": list(lk.com), "inertia": list(lk.inertia)},
            point=list,
            model="spatial",
        )

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=120)


# ---------------------------------------------------------------- validation
# The checks both layouts share live in codegen/description_fields.py.


def _vec(value: Any, n: int, where: str, bound: float = MAX_LENGTH, unit: str = "m") -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise DescriptionError(f"expected a list of {n} numbers, found {excerpt(value)}", field=where)
    return tuple(_number(v, _w(where, i), bound, unit) for i, v in enumerate(value))


def _check_inertia(name: str, inertia: tuple[float, ...], where: str) -> None:
    a, b, c, d, e, f = inertia
    I = np.array([[a, b, c], [b, d, e], [c, e, f]])
    lam = np.linalg.eigvalsh(I)
    tol = _INERTIA_RTOL * max(float(lam[-1]), 0.0) + _INERTIA_ATOL
    if lam[0] < -tol:
        raise DescriptionError(f"link {name!r}: inertia has principal moments {lam.tolist()} kg m^2, not all >= 0; "
                               "give a positive semi-definite tensor", field=where)
    if lam[2] - lam[0] - lam[1] > tol:
        raise DescriptionError(f"link {name!r}: principal moments {lam.tolist()} kg m^2 break the triangle "
                               "inequality (I1 + I2 >= I3); no rigid body has them", field=where)


def _parse_joint(value: Any, where: str) -> SpatialJoint:
    j = _mapping(value, where)
    _no_unknown(j, _JOINT_KEYS, where)
    name = _name(_required(j, "name", where), _w(where, "name"))
    origin = _vec(_required(j, "origin", where), 3, _w(where, "origin"))
    rpy = _vec(j.get("rpy", [0.0, 0.0, 0.0]), 3, _w(where, "rpy"), MAX_ANGLE, "rad")
    axis = np.array(_vec(_required(j, "axis", where), 3, _w(where, "axis"), 1e3, ""))
    norm = float(np.linalg.norm(axis))
    if norm < 1e-9:
        raise DescriptionError(f"joint {name!r} has a zero axis; give a direction such as [0, 1, 0]",
                               field=_w(where, "axis"))
    if abs(norm - 1.0) > 1e-12:  # a unit axis is kept as written, so a description round-trips exactly
        axis = axis / norm
    lower, upper = _fields.joint_limits(j, name, where)
    K = _fields.motor_K(j, where)
    return SpatialJoint(name=name, origin=origin, rpy=rpy, axis=tuple(float(a) for a in axis),  # type: ignore[arg-type]
                        lower=lower, upper=upper, K=K, **_fields.optional_limits(j, name, where))


def _parse_link(value: Any, where: str) -> SpatialLink:
    lk = _mapping(value, where)
    _no_unknown(lk, _LINK_KEYS, where)
    name = _name(_required(lk, "name", where), _w(where, "name"))
    mass = _fields.link_mass(lk, name, where)
    com = _vec(_required(lk, "com", where), 3, _w(where, "com"))
    inertia = _vec(_required(lk, "inertia", where), 6, _w(where, "inertia"), MAX_INERTIA, "kg m^2")
    _check_inertia(name, inertia, _w(where, "inertia"))
    parent, joint = _fields.link_parent_joint(lk, name, where, _parse_joint)
    points = _fields.link_points(lk, where, lambda v, w: _vec(v, 3, w))
    return SpatialLink(name=name, mass=mass, com=com, inertia=inertia, parent=parent, joint=joint,  # type: ignore[arg-type]
                       points=points)


def convex_ccw(vertices: np.ndarray, where: str = "support") -> np.ndarray:
    """The vertices (V, 2) of a convex polygon in counter-clockwise order; refuses
    fewer than three vertices, repeated or collinear ones and non-convex polygons."""
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2 or V.shape[0] < 3:
        raise DescriptionError(f"expected at least 3 vertices [x, y], found {V.shape[0] if V.ndim == 2 else 0}",
                               field=where)
    t = np.roll(V, -1, axis=0) - V
    cross = t[:, 0] * np.roll(t, -1, axis=0)[:, 1] - t[:, 1] * np.roll(t, -1, axis=0)[:, 0]
    scale = float(np.abs(t).max()) ** 2
    if scale == 0 or np.any(np.abs(cross) <= 1e-12 * scale):
        raise DescriptionError("the support polygon has repeated or collinear vertices; list each corner once",
                               field=where)
    if not (np.all(cross > 0) or np.all(cross < 0)):
        raise DescriptionError("the support polygon is not convex; list the corners of its convex hull in order",
                               field=where)
    t2 = np.roll(t, -1, axis=0)
    turning = float(np.sum(np.arctan2(cross, np.einsum("ij,ij->i", t, t2))))
    if abs(turning) > 3.0 * math.pi:
        raise DescriptionError("the support polygon winds more than once; list its corners once around",
                               field=where)
    return V if turning > 0 else V[::-1].copy()


def parse_spatial(data: Any, source: str = "description") -> SpatialDescription:
    """Validate a dict in the spatial YAML layout (``model: spatial``)."""
    top = _mapping(data, source)
    _no_unknown(top, _TOP_KEYS, "")
    if top.get("model") != "spatial":
        raise DescriptionError(f"expected model: spatial, found {excerpt(top.get('model'))}", field="model")
    name, description, gravity = _fields.top_fields(top)
    raw_support = _required(top, "support", "")
    if not isinstance(raw_support, (list, tuple)):
        raise DescriptionError("expected a list of vertices [x, y] (m, sole frame)", field="support")
    verts = np.array([_vec(v, 2, f"support[{i}]") for i, v in enumerate(raw_support)]).reshape(-1, 2)
    verts = convex_ccw(verts)
    raw_links = _fields.link_list(top)
    links = [_parse_link(v, f"links[{i}]") for i, v in enumerate(raw_links)]
    order, _ = _fields.tree_order(links, "the stance sole")
    desc = SpatialDescription(name=name, links=tuple(order), support=tuple((float(x), float(y)) for x, y in verts),
                              gravity=gravity, description=description)
    prov = _fields.provenance(top)
    if prov:
        desc = dataclasses.replace(desc, provenance=copy.deepcopy(dict(prov)))
    return desc


def spatial_from_planar(desc: RobotDescription, half_width: float = 0.05) -> SpatialDescription:
    """The planar robot written as a spatial one: joints about +-y, the x-z data at
    y = 0, ``I_yy`` the planar inertia (``I_xx = I_zz = I_yy``: a physical tensor
    that the y-rotations of the planar motion never see), the support interval as
    a rectangle ``half_width`` m to either side."""
    links = []
    for lk in desc.links:
        j = None
        if lk.joint is not None:
            pj = lk.joint
            j = SpatialJoint(name=pj.name, origin=(pj.origin[0], 0.0, pj.origin[1]), rpy=(0.0, pj.pitch, 0.0),
                             axis=(0.0, float(pj.axis), 0.0), lower=pj.lower, upper=pj.upper, K=pj.K,
                             velocity_limit=pj.velocity_limit, effort_limit=pj.effort_limit,
                             input_limit=pj.input_limit)
        I = lk.inertia
        links.append(SpatialLink(name=lk.name, mass=lk.mass, com=(lk.com[0], 0.0, lk.com[1]),
                                 inertia=(I, 0.0, 0.0, I, 0.0, I), parent=lk.parent, joint=j,
                                 points={k: (v[0], 0.0, v[1]) for k, v in lk.points.items()}))
    heel, toe = desc.support
    w = half_width
    return SpatialDescription(name=desc.name, links=tuple(links),
                              support=((heel, -w), (toe, -w), (toe, w), (heel, w)), gravity=desc.gravity,
                              description=f"{desc.name} written as a spatial description")
