"""The field checks shared by the planar and the spatial description layouts.

:mod:`zmpguard.codegen.description` (planar, x-z) and
:mod:`zmpguard.codegen.spatial_description` (3-D) read the same top-level keys
(name, description, gravity, links, provenance), the same link keys (name,
mass, parent, joint, points) and the same joint keys (name, limits, K and the
optional velocity/effort/input limits). Each check lives here once; every
failure raises :class:`~zmpguard.runtime.errors.DescriptionError` with one line
naming the field (``links[2].joint.limits``) and how to fix it.

The ranges (``MAX_*``) are the single source of the numbers a description
accepts; both layouts re-export them.

The writer goes the other way: :func:`tree_dict` is the YAML layout of either
description, the parts each layout spells its own way passed in.

This module imports no casadi: numbers and names only.
"""

from __future__ import annotations

import math
import copy
from typing import Any, Callable, Generic, Mapping, Protocol, Sequence, TypeVar

from zmpguard.runtime import inputs
from zmpguard.runtime.errors import DescriptionError
from zmpguard.runtime.inputs import excerpt

__all__ = [
    "DEFAULT_MOTOR_K",
    "MAX_LENGTH",
    "MAX_ANGLE",
    "MAX_MASS",
    "MAX_INERTIA",
    "MAX_K",
    "MAX_GRAVITY",
    "MAX_LINKS",
    "OPTIONAL_LIMITS",
    "where",
    "mapping",
    "no_unknown",
    "required",
    "number",
    "pair",
    "name",
    "top_fields",
    "link_list",
    "provenance",
    "link_mass",
    "link_parent_joint",
    "link_points",
    "joint_limits",
    "motor_K",
    "optional_limits",
    "TreeLink",
    "tree_order",
    "TreeViews",
    "tree_dict",
]

#: Motor constant K (1/s) used when a source (URDF) has none: a 10 ms time constant.
DEFAULT_MOTOR_K = 100.0

# Ranges of the numbers a description accepts. Each is orders of magnitude beyond
# any legged robot (1.9 m and 76 kg for the bundled humanoid) and small enough
# that every product the model forms (m g r, m r^2, n links deep) stays below
# about 1e30, far from double overflow (1.8e308): a description that passes
# cannot overflow M, the bias or the ZMP by its numbers alone.
#: |coordinate| (joint origins, CoMs, points, support), m
MAX_LENGTH = 1.0e3
#: |angle| (joint pitch and limits), rad: 16 turns
MAX_ANGLE = 100.0
#: link mass, kg
MAX_MASS = 1.0e6
#: rotational inertia about the CoM, kg m^2
MAX_INERTIA = 1.0e9
#: motor constant K, 1/s (a 1 microsecond motor time constant)
MAX_K = 1.0e6
#: gravity, m/s^2 (100 g)
MAX_GRAVITY = 1.0e3
#: number of links; the generated C grows with the tree, 200 is beyond any humanoid
MAX_LINKS = 200

#: optional per-joint limits the controller can enforce (YAML key -> unit)
OPTIONAL_LIMITS = {"velocity_limit": "rad/s", "effort_limit": "N m", "input_limit": "N m/s"}


# ------------------------------------------------------------------ primitives
def where(path: str, key: str | int) -> str:
    """The field path one level down: ``links[2]`` for an index, ``links.name`` for a key."""
    return f"{path}[{key}]" if isinstance(key, int) else (f"{path}.{key}" if path else key)


def mapping(value: Any, where: str) -> Mapping[str, Any]:
    """``value`` as a mapping with string keys, or a :class:`DescriptionError` at ``where``."""
    if not isinstance(value, Mapping):
        raise DescriptionError(f"expected a mapping, found {type(value).__name__}", field=where)
    for k in value:
        if not isinstance(k, str):
            raise DescriptionError(f"keys must be strings, found {excerpt(k)}", field=where)
    return value


def no_unknown(value: Mapping[str, Any], allowed: set[str], where: str) -> None:
    """Refuse keys outside ``allowed`` (the first five are named)."""
    unknown = sorted(set(value) - allowed)
    if unknown:
        shown = ", ".join(excerpt(k, 30) for k in unknown[:5]) + (f" and {len(unknown) - 5} more" if len(unknown) > 5 else "")
        raise DescriptionError(
            f"unknown key(s) {shown}; allowed: {', '.join(sorted(allowed))}",
            field=where or None,
        )


def required(value: Mapping[str, Any], key: str, where_: str) -> Any:
    """``value[key]``, or a "missing required field" error naming it."""
    if key not in value:
        raise DescriptionError("missing required field", field=where(where_, key))
    return value[key]


def number(value: Any, where: str, bound: float | None = None, unit: str = "") -> float:
    """A finite float, with ``|value| <= bound`` when a bound is given."""
    return inputs.number(value, where, DescriptionError, lo=None if bound is None else -bound, hi=bound, unit=unit)


def pair(value: Any, where_: str, bound: float | None = MAX_LENGTH, unit: str = "m") -> tuple[float, float]:
    """Two finite numbers ``[a, b]`` with ``|a|, |b| <= bound``."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise DescriptionError(f"expected a pair [x, z], found {excerpt(value)}", field=where_)
    return (number(value[0], where(where_, 0), bound, unit), number(value[1], where(where_, 1), bound, unit))


def name(value: Any, where: str) -> str:
    """A link, joint or point name (:func:`zmpguard.runtime.inputs.check_name`)."""
    return inputs.check_name(value, where, DescriptionError)


# ------------------------------------------------------------------ top level
def top_fields(top: Mapping[str, Any]) -> tuple[str, str, float]:
    """``(name, description, gravity)`` of a description's top level.

    ``gravity`` (m/s^2, > 0, acting along -z) defaults to 9.81; ``description`` is
    free text of at most 10,000 characters.
    """
    robot = inputs.plain_stem(required(top, "name", ""), "name", DescriptionError, what="robot name")
    description = top.get("description")
    description = "" if description is None else description  # `description: []` is not text
    if not isinstance(description, str):
        raise DescriptionError(f"expected text, found {inputs.excerpt(description)}", field="description")
    if len(description) > 10_000:
        raise DescriptionError(f"{len(description):,} characters; at most 10,000", field="description")
    gravity = number(top.get("gravity", 9.81), "gravity", MAX_GRAVITY, "m/s^2")
    if gravity <= 0:
        raise DescriptionError(f"gravity must be > 0 m/s^2 (it acts along -z), found {gravity}", "gravity")
    return robot, description, gravity


def link_list(top: Mapping[str, Any]) -> Sequence[Any]:
    """The raw ``links`` list: non-empty, at most :data:`MAX_LINKS` entries."""
    raw_links = required(top, "links", "")
    if not isinstance(raw_links, (list, tuple)) or not raw_links:
        raise DescriptionError("expected a non-empty list of links", field="links")
    if len(raw_links) > MAX_LINKS:
        raise DescriptionError(f"{len(raw_links)} links; at most {MAX_LINKS}", field="links")
    return raw_links


def provenance(top: Mapping[str, Any]) -> Mapping[str, Any]:
    """The free-form ``provenance`` mapping (empty when absent)."""
    return mapping(top.get("provenance", {}) or {}, "provenance")


# ------------------------------------------------------------------- links
def link_mass(lk: Mapping[str, Any], link: str, where_: str) -> float:
    """The required link ``mass``, kg, ``0 < mass <= MAX_MASS``."""
    mass = number(required(lk, "mass", where_), where(where_, "mass"), MAX_MASS, "kg")
    if mass <= 0:
        raise DescriptionError(f"link {link!r} has mass {mass}; masses must be > 0 kg", where(where_, "mass"))
    return mass


J = TypeVar("J")


def link_parent_joint(lk: Mapping[str, Any], link: str, where_: str,
                      parse_joint: Callable[[Any, str], J]) -> tuple[str | None, J | None]:
    """``(parent, joint)``: both given (the joint parsed by ``parse_joint``) or, at
    the root, neither; a joint without a parent is refused."""
    parent = lk.get("parent")
    joint = None
    if parent is not None:
        parent = name(parent, where(where_, "parent"))
        joint = parse_joint(required(lk, "joint", where_), where(where_, "joint"))
    elif "joint" in lk:
        raise DescriptionError(f"link {link!r} has a joint but no parent; give its parent link", where(where_, "parent"))
    return parent, joint


P = TypeVar("P")


def link_points(lk: Mapping[str, Any], where_: str, parse_point: Callable[[Any, str], P]) -> dict[str, P]:
    """The link's named ``points`` (a mapping name -> coordinates read by ``parse_point``)."""
    pts = mapping(lk.get("points", {}) or {}, where(where_, "points"))
    points = {}
    for k, v in pts.items():
        pname = name(k, where(where_, "points"))
        points[pname] = parse_point(v, where(where(where_, "points"), pname))
    return points


# ------------------------------------------------------------------- joints
def joint_limits(j: Mapping[str, Any], joint: str, where_: str) -> tuple[float, float]:
    """``(lower, upper)`` from ``limits`` (rad, default [-pi, pi]), ``lower < upper``."""
    lower, upper = pair(j.get("limits", [-math.pi, math.pi]), where(where_, "limits"), MAX_ANGLE, "rad")
    if not lower < upper:
        raise DescriptionError(
            f"joint {joint!r} has lower limit {lower} >= upper limit {upper}; give [lower, upper]",
            field=where(where_, "limits"),
        )
    return lower, upper


def motor_K(j: Mapping[str, Any], where_: str) -> float:
    """The motor constant ``K`` of ``tau' + K tau = v`` (1/s, > 0, default :data:`DEFAULT_MOTOR_K`)."""
    K = number(j.get("K", DEFAULT_MOTOR_K), where(where_, "K"), MAX_K, "1/s")
    if K <= 0:
        raise DescriptionError(f"motor constant K must be > 0 (1/s), found {K}", field=where(where_, "K"))
    return K


def optional_limits(j: Mapping[str, Any], joint: str, where_: str) -> dict[str, float | None]:
    """The optional ``velocity_limit``, ``effort_limit`` and ``input_limit`` (> 0 when given)."""
    out: dict[str, float | None] = {}
    for key, unit in OPTIONAL_LIMITS.items():
        raw = j.get(key)
        if raw is None:
            out[key] = None
            continue
        val = number(raw, where(where_, key))
        if val <= 0:
            raise DescriptionError(f"joint {joint!r}: {key} must be > 0 ({unit}), found {val}",
                                   field=where(where_, key))
        out[key] = val
    return out


# -------------------------------------------------------------------- tree
class _Named(Protocol):
    @property
    def name(self) -> str: ...


class TreeLink(Protocol):
    """What :func:`tree_order` reads of a link (planar and spatial links both have it)."""

    @property
    def name(self) -> str: ...

    @property
    def parent(self) -> str | None: ...

    @property
    def joint(self) -> _Named | None: ...

    @property
    def points(self) -> Mapping[str, Any]: ...


L = TypeVar("L", bound=TreeLink)


def tree_order(links: Sequence[L], root: str) -> tuple[list[L], dict[str, int]]:
    """Check the tree and order it: unique link, joint and point names, exactly one
    root (``root`` says what it is, e.g. "the stance foot"), known parents, no link
    its own parent, no cycle. Returns the links depth-first from the root
    (children in file order, so each parent precedes its children: the order of
    q) and each link name's index in the file."""
    seen: dict[str, int] = {}
    for i, lk in enumerate(links):
        if lk.name in seen:
            raise DescriptionError(
                f"duplicate link name {lk.name!r} (also links[{seen[lk.name]}])", f"links[{i}].name"
            )
        seen[lk.name] = i
    joints: dict[str, int] = {}
    points: dict[str, int] = {}
    for i, lk in enumerate(links):
        if lk.joint is not None:
            if lk.joint.name in joints:
                raise DescriptionError(
                    f"duplicate joint name {lk.joint.name!r} (also links[{joints[lk.joint.name]}])",
                    f"links[{i}].joint.name",
                )
            joints[lk.joint.name] = i
        for p in lk.points:
            if p in points:
                raise DescriptionError(
                    f"duplicate point name {p!r} (also on links[{points[p]}])", f"links[{i}].points.{p}"
                )
            points[p] = i
    roots = [i for i, lk in enumerate(links) if lk.parent is None]
    if len(roots) != 1:
        raise DescriptionError(
            f"expected exactly one root link ({root}, no parent), found {len(roots)}"
            + (f": {', '.join(links[i].name for i in roots)}" if roots else ""),
            field="links",
        )
    for i, lk in enumerate(links):
        if lk.parent is not None and lk.parent not in seen:
            raise DescriptionError(
                f"link {lk.name!r} names unknown parent {lk.parent!r}", f"links[{i}].parent"
            )
        if lk.parent == lk.name:
            raise DescriptionError(f"link {lk.name!r} is its own parent", f"links[{i}].parent")
    # Every link must reach the root; a link that does not sits on a cycle.
    for i, lk in enumerate(links):
        trail = [lk.name]
        cur = lk
        while cur.parent is not None:
            if cur.parent in trail:
                raise DescriptionError(
                    f"links form a cycle: {' -> '.join(trail + [cur.parent])}", f"links[{i}].parent"
                )
            trail.append(cur.parent)
            cur = links[seen[cur.parent]]
    # Stable topological order: depth-first from the root, children in file order.
    children: dict[str, list[L]] = {lk.name: [] for lk in links}
    for lk in links:
        if lk.parent is not None:
            children[lk.parent].append(lk)
    order: list[L] = []
    stack = [links[roots[0]]]
    while stack:
        lk = stack.pop()
        order.append(lk)
        stack.extend(reversed(children[lk.name]))
    return order, seen


# ------------------------------------------------------------------- views
class TreeViews(Generic[L]):
    """The views a validated description gives of its link tree, shared by
    :class:`~zmpguard.codegen.description.RobotDescription` and
    :class:`~zmpguard.codegen.spatial_description.SpatialDescription` (both hold
    ``links``: the root first, then topological order, the order of q)."""

    links: tuple[L, ...]

    @property
    def root(self) -> L:
        """The stance link (its frame is the world frame)."""
        return self.links[0]

    @property
    def joint_links(self) -> tuple[L, ...]:
        """The links that carry a joint, in the order of q."""
        return self.links[1:]

    @property
    def joint_names(self) -> list[str]:
        """Joint names in the order of q."""
        return [lk.joint.name for lk in self.joint_links]  # type: ignore[union-attr]

    @property
    def n_dof(self) -> int:
        """Number of joints (length of q)."""
        return len(self.links) - 1

    @property
    def total_mass(self) -> float:
        """Total mass including the stance link, kg."""
        return float(sum(lk.mass for lk in self.links))  # type: ignore[attr-defined]

    @property
    def motor_K(self) -> list[float]:
        """Motor constants K (1/s) in the order of q."""
        return [lk.joint.K for lk in self.joint_links]  # type: ignore[union-attr,attr-defined]

    @property
    def limits(self) -> list[tuple[float, float]]:
        """Joint limits (lower, upper), rad, in the order of q."""
        return [(lk.joint.lower, lk.joint.upper) for lk in self.joint_links]  # type: ignore[union-attr,attr-defined]

    def parent_joint_index(self) -> list[int]:
        """For each joint i, the index of the joint of its parent link (-1 at the root)."""
        index = {lk.name: i - 1 for i, lk in enumerate(self.links)}
        return [index[lk.parent] for lk in self.joint_links]  # type: ignore[index]

    def point_names(self) -> list[str]:
        """All named points, in link order then file order."""
        return [p for lk in self.links for p in lk.points]

    def point_owner(self, point: str) -> tuple[L, Any]:
        """The link carrying ``point`` and its local coordinates (m, link frame)."""
        for lk in self.links:
            if point in lk.points:
                return lk, lk.points[point]
        raise DescriptionError(
            f"no point named {excerpt(point)}; known points: {', '.join(self.point_names()) or 'none'}",
            field="points",
        )


# ------------------------------------------------------------------- writing
def tree_dict(desc: Any, *, support: Any, joint_geometry: Callable[[Any], Mapping[str, Any]],
              link_body: Callable[[Any], Mapping[str, Any]], point: Callable[[Any], Any],
              model: str | None = None) -> dict[str, Any]:
    """A validated description as a plain dict in its YAML layout (keys in the
    layout's order, so that the YAML written from it reads like the bundled files).

    The layouts share the top level (name, model, description, gravity, support,
    links, provenance), the link keys (name, parent, joint, mass, then the body,
    points) and the joint keys (name, then the geometry, limits, K and the optional
    limits that are set); what differs is given: ``support`` (the written support),
    ``joint_geometry(joint)`` (origin, pitch or rpy, axis), ``link_body(link)`` (com,
    inertia), ``point(coordinates)`` (one named point) and ``model`` (``"spatial"``
    for the 3-D layout, None for the planar one, which writes no model key).
    """
    links = []
    for lk in desc.links:
        d: dict[str, Any] = {"name": lk.name}
        if lk.parent is not None and lk.joint is not None:
            j = lk.joint
            d["parent"] = lk.parent
            d["joint"] = {"name": j.name, **joint_geometry(j), "limits": [j.lower, j.upper], "K": j.K}
            for key in OPTIONAL_LIMITS:
                if getattr(j, key) is not None:
                    d["joint"][key] = getattr(j, key)
        d["mass"] = lk.mass
        d.update(link_body(lk))
        if lk.points:
            d["points"] = {k: point(v) for k, v in lk.points.items()}
        links.append(d)
    out: dict[str, Any] = {"name": desc.name}
    if model is not None:
        out["model"] = model
    if desc.description:
        out["description"] = desc.description
    out["gravity"] = desc.gravity
    out["support"] = support
    out["links"] = links
    if desc.provenance:
        out["provenance"] = copy.deepcopy(dict(desc.provenance))
    return out
