"""Planar robot descriptions: the data class, YAML loading/saving and validation.

A robot is a tree of rigid links in the sagittal x-z plane of the world frame
(x forward, z up, gravity along -z). Every joint is revolute about the y axis; a
positive angle turns +z toward +x (the right-hand rule about +y). The *root* link
is the stance foot: its frame is the world frame, it rests flat on the ground
z = 0, and its support interval ``[heel, toe]`` (world x, metres) bounds the ZMP.

Units are SI: metres, kilograms, kg m^2, seconds, radians, 1/s for the motor
constant K of ``tau' + K tau = v``.

YAML layout (see ``codegen/robots/*.yaml``)::

    name: single_joint
    gravity: 9.81               # m/s^2, optional
    support: [-0.1, 0.1]        # heel, toe (world x, m)
    links:
      - name: foot              # the root: no parent, no joint
        mass: 0.3
        com: [0.0, 0.0]         # (x, z) in the link frame
        inertia: 0.0            # about the CoM, about y (0 = point mass)
        points: {heel: [-0.1, 0.0], toe: [0.1, 0.0]}
      - name: pendulum
        parent: foot
        joint: {name: ankle, origin: [0.0, 0.0], pitch: 0.0, axis: y,
                limits: [-3.14, 3.14], K: 100.0}
        mass: 0.6
        com: [0.0, 0.4]
        inertia: 0.0
        points: {tip: [0.0, 0.4]}

``joint.origin`` is the joint position in the parent frame, ``joint.pitch`` a
fixed rotation about y applied before the joint angle, ``axis`` is ``y`` or
``-y`` (a ``-y`` joint turns the child the other way for a positive angle).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from zmpguard.codegen import description_fields as _fields
from zmpguard.codegen.description_fields import (  # the shared checks, under their local names
    mapping as _mapping,
    name as _name,
    no_unknown as _no_unknown,
    number as _number,
    pair as _pair,
    required as _required,
    where as _where,
)
from zmpguard.codegen.description_fields import DEFAULT_MOTOR_K, MAX_ANGLE, MAX_INERTIA
from zmpguard.runtime import inputs
from zmpguard.runtime.bundled import bundled_names, bundled_text
from zmpguard.runtime.errors import DescriptionError
from zmpguard.runtime.inputs import excerpt

__all__ = [
    "Joint",
    "Link",
    "RobotDescription",
    "load_description",
    "bundled_robots",
    "bundled_spatial_robots",
    "DEFAULT_MOTOR_K",
]  # the ranges a description accepts (MAX_LENGTH, MAX_MASS, ...): codegen/description_fields.py

_TOP_KEYS = {"name", "description", "gravity", "support", "links", "provenance"}
_LINK_KEYS = {"name", "parent", "joint", "mass", "com", "inertia", "points"}
_JOINT_KEYS = {"name", "origin", "pitch", "axis", "limits", "K", "velocity_limit", "effort_limit", "input_limit"}


@dataclass(frozen=True)
class Joint:
    """A revolute joint about +-y connecting a link to its parent.

    Attributes:
        name: joint name, unique in the robot (a coordinate of q).
        origin: joint position (x, z) in the parent link frame, m.
        pitch: fixed rotation about y of the child frame at q = 0, rad.
        axis: +1 for a +y axis, -1 for -y.
        lower, upper: joint limits, rad.
        K: motor constant of ``tau' + K tau = v``, 1/s.
        velocity_limit: largest joint speed |q'|, rad/s (None: none).
        effort_limit: largest motor torque |tau|, N m (None: none).
        input_limit: largest motor input |v|, N m/s (None: none).
    """

    name: str
    origin: tuple[float, float]
    pitch: float = 0.0
    axis: int = 1
    lower: float = -math.pi
    upper: float = math.pi
    K: float = DEFAULT_MOTOR_K
    velocity_limit: float | None = None
    effort_limit: float | None = None
    input_limit: float | None = None


@dataclass(frozen=True)
class Link:
    """A rigid link. ``parent`` and ``joint`` are None for the root (stance foot).

    Attributes:
        mass: kg (> 0).
        com: centre of mass (x, z) in the link frame, m.
        inertia: rotational inertia about the CoM about y, kg m^2 (>= 0; 0 is a
            point mass).
        points: named points (x, z) in the link frame, m (push sites, drawing).
    """

    name: str
    mass: float
    com: tuple[float, float]
    inertia: float
    parent: str | None = None
    joint: Joint | None = None
    points: Mapping[str, tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class RobotDescription(_fields.TreeViews[Link]):
    """A validated planar robot. ``links[0]`` is the root; links are in
    topological order (each parent before its children), which is also the order
    of the joint coordinates ``q``.
    """

    name: str
    links: tuple[Link, ...]
    support: tuple[float, float]
    gravity: float = 9.81
    description: str = ""
    #: Where an imported model comes from (``zmpguard import``: source sha256,
    #: stance link, kept/locked joints); free-form, no part of the dynamics.
    provenance: Mapping[str, Any] = field(default_factory=dict)

    # the views (root, joint_names, n_dof, point_owner, ...): description_fields.TreeViews

    # ------------------------------------------------------------ conversion
    def to_dict(self) -> dict[str, Any]:
        """A plain dict in the YAML layout (round-trips through :meth:`from_dict`)."""
        return _fields.tree_dict(
            self,
            support=[self.support[0], self.support[1]],
            joint_geometry=lambda j: {"origin": [j.origin[0], j.origin[1]], "pitch": j.pitch,
                                      "axis": "y" if j.axis > 0 else "-y"},
            link_body=lambda lk: {"com": [lk.com[0], lk.com[1]], "inertia": lk.inertia},
            point=lambda v: [v[0], v[1]],
        )

    def to_yaml(self) -> str:
        """The description as YAML text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def to_urdf(self) -> str:
        """The description as URDF (fixed base at the stance foot, joints about +-y).

        Support, motor constants and named points have no URDF fields; they are
        kept in a ``zmpguard`` comment that :meth:`from_urdf` reads back, and the
        support is also the root link's box collision geometry.
        """
        from zmpguard.codegen.urdf import description_to_urdf

        return description_to_urdf(self)

    @classmethod
    def from_dict(cls, data: Any, source: str = "description") -> "RobotDescription":
        """Validate a dict in the YAML layout; raise :class:`DescriptionError` naming the field."""
        return _parse(data, source)

    @classmethod
    def from_yaml(cls, text: str, source: str = "description") -> "RobotDescription":
        """Parse and validate YAML text."""
        return _parse(inputs.load_yaml(text, source, DescriptionError), source)

    @classmethod
    def from_urdf(
        cls,
        text: str,
        support: tuple[float, float] | None = None,
        motor_K: float | Mapping[str, float] | None = None,
        name: str | None = None,
        gravity: float = 9.81,
    ) -> "RobotDescription":
        """Import the planar subset of URDF; see :func:`zmpguard.codegen.urdf.description_from_urdf`."""
        from zmpguard.codegen.urdf import description_from_urdf

        return description_from_urdf(text, support=support, motor_K=motor_K, name=name, gravity=gravity)


# ---------------------------------------------------------------- validation
# The checks both layouts share live in codegen/description_fields.py.


def _parse_joint(value: Any, where: str) -> Joint:
    j = _mapping(value, where)
    _no_unknown(j, _JOINT_KEYS, where)
    name = _name(_required(j, "name", where), _where(where, "name"))
    origin = _pair(_required(j, "origin", where), _where(where, "origin"))
    pitch = _number(j.get("pitch", 0.0), _where(where, "pitch"), MAX_ANGLE, "rad")
    axis_raw = j.get("axis", "y")
    axes = {"y": 1, "+y": 1, "-y": -1}
    if isinstance(axis_raw, (list, tuple)) and len(axis_raw) == 3:
        vec = [_number(c, _where(_where(where, "axis"), i), 1e3) for i, c in enumerate(axis_raw)]
        if abs(vec[0]) > 1e-9 or abs(vec[2]) > 1e-9 or abs(abs(vec[1]) - 1.0) > 1e-9:
            raise DescriptionError(
                f"joint {name!r} has axis {vec}: only rotations about y ([0, 1, 0] or "
                "[0, -1, 0]) are planar",
                field=_where(where, "axis"),
            )
        axis = 1 if vec[1] > 0 else -1
    elif isinstance(axis_raw, str) and axis_raw.strip() in axes:
        axis = axes[axis_raw.strip()]
    else:
        raise DescriptionError(
            f"joint {name!r} has axis {excerpt(axis_raw)}: only 'y' or '-y' are planar (x-z plane)",
            field=_where(where, "axis"),
        )
    lower, upper = _fields.joint_limits(j, name, where)
    K = _fields.motor_K(j, where)
    return Joint(name=name, origin=origin, pitch=pitch, axis=axis, lower=lower, upper=upper, K=K,
                 **_fields.optional_limits(j, name, where))


def _parse_link(value: Any, where: str) -> Link:
    lk = _mapping(value, where)
    _no_unknown(lk, _LINK_KEYS, where)
    name = _name(_required(lk, "name", where), _where(where, "name"))
    mass = _fields.link_mass(lk, name, where)
    com = _pair(_required(lk, "com", where), _where(where, "com"))
    inertia = _number(_required(lk, "inertia", where), _where(where, "inertia"), MAX_INERTIA, "kg m^2")
    if inertia < 0:
        raise DescriptionError(
            f"link {name!r} has inertia {inertia}; rotational inertia about the CoM must be >= 0 "
            "kg m^2 (0 for a point mass)",
            _where(where, "inertia"),
        )
    parent, joint = _fields.link_parent_joint(lk, name, where, _parse_joint)
    points = _fields.link_points(lk, where, _pair)
    return Link(name=name, mass=mass, com=com, inertia=inertia, parent=parent, joint=joint, points=points)


def _parse(data: Any, source: str) -> RobotDescription:
    top = _mapping(data, source)
    if top.get("model") == "spatial":  # the 3-D layout: codegen/spatial_description.py
        from zmpguard.codegen.spatial_description import parse_spatial

        return parse_spatial(top, source)  # type: ignore[return-value]
    _no_unknown(top, _TOP_KEYS, "")
    name, description, gravity = _fields.top_fields(top)
    heel, toe = _pair(_required(top, "support", ""), "support")
    if not heel < toe:
        raise DescriptionError(
            f"support interval has heel {heel} >= toe {toe}; give [heel, toe] in world x", "support"
        )
    raw_links = _fields.link_list(top)
    links = [_parse_link(v, f"links[{i}]") for i, v in enumerate(raw_links)]
    provenance = _fields.provenance(top)
    desc = _assemble(name, links, (heel, toe), gravity, description)
    if provenance:
        desc = dataclasses.replace(desc, provenance=copy.deepcopy(dict(provenance)))
    return desc


def _assemble(
    name: str, links: list[Link], support: tuple[float, float], gravity: float, description: str
) -> RobotDescription:
    """Check the tree (one root, known parents, no cycles, unique names), order it
    and check the robot's validity (codegen/validity.py)."""
    order, seen = _fields.tree_order(links, "the stance foot")
    desc = RobotDescription(
        name=name, links=tuple(order), support=support, gravity=gravity, description=description
    )
    from zmpguard.codegen.validity import check_validity

    check_validity(desc, file_index=seen)
    return desc


# ------------------------------------------------------------------- loading
def bundled_robots() -> list[str]:
    """Names of the robots shipped with zmpguard."""
    return bundled_names("zmpguard.codegen", "robots")


def bundled_spatial_robots() -> list[str]:
    """Names of the spatial (3-D) robots shipped with zmpguard (codegen/robots_spatial)."""
    return bundled_names("zmpguard.codegen", "robots_spatial")


def load_description(
    source: "str | Path | RobotDescription | Mapping[str, Any]",
    support: tuple[float, float] | None = None,
    motor_K: float | Mapping[str, float] | None = None,
) -> RobotDescription:
    """Load a robot: a bundled name (``"humanoid8"``), a YAML or URDF path, or a dict.

    ``support`` and ``motor_K`` apply to URDF input only (URDF has no such fields);
    see :func:`zmpguard.codegen.urdf.description_from_urdf` for their defaults.
    """
    if isinstance(source, RobotDescription) or getattr(source, "spatial", False) is True:
        return source  # type: ignore[return-value]
    text_source = inputs.check_source(source, "robot", "description", DescriptionError)
    if not isinstance(text_source, str):
        return _parse(text_source, "description")
    path = Path(text_source)
    if not path.suffix and not path.exists() and text_source in bundled_spatial_robots():
        return RobotDescription.from_yaml(bundled_text("zmpguard.codegen", "robots_spatial", text_source),
                                          source=text_source)
    if not path.suffix and not path.exists():
        names = bundled_robots() + bundled_spatial_robots()
        if text_source not in names:
            raise DescriptionError(
                f"{excerpt(text_source)} is neither a file nor a bundled robot; bundled: {', '.join(names)}"
            )
        return RobotDescription.from_yaml(bundled_text("zmpguard.codegen", "robots", text_source), source=text_source)
    if not path.exists():
        raise DescriptionError(f"no such description file: {path}")
    text = inputs.read_text(path, inputs.MAX_XML_BYTES, DescriptionError, what="description file")
    if path.suffix.lower() in {".urdf", ".xml"} or text.lstrip().startswith("<"):
        return RobotDescription.from_urdf(text, support=support, motor_K=motor_K, name=None)
    return RobotDescription.from_yaml(text, source=str(path))
