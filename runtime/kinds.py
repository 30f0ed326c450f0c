"""The two model kinds, and the one place that tells them apart.

A robot is **planar** (a sagittal tree of links on a stance foot; the support is the interval
``[heel, toe]`` on the ground, the ZMP one coordinate x, pushes ``[x, z]``) or **spatial**
(a 3-D tree rooted at the stance sole; the support is a convex polygon, the ZMP ``(x, y)``,
pushes ``[x, y, z]``). Descriptions, builds, scenarios, run results and saved runs all
answer :func:`kind_of`; code that behaves differently per kind asks it and decides nothing
by itself.

What exists for one kind only (so far) is the table :data:`ONLY`: each entry names the
feature and what a user of the other kind can run instead. :func:`require_kind` refuses in
one line (:class:`~zmpguard.runtime.errors.KindError`) before anything is built, so a new
3-D study (issue 27) is added by removing its entry here and writing its spatial part.

Pure Python (no NumPy, no CasADi): the command line asks it before loading anything.
"""

from __future__ import annotations

from typing import Any, Mapping

from zmpguard.runtime.errors import KindError

__all__ = ["PLANAR", "SPATIAL", "KINDS", "LABELS", "AXES", "ONLY", "kind_of", "is_spatial", "require_kind"]

PLANAR = "planar"
SPATIAL = "spatial"
#: the model kinds
KINDS: tuple[str, ...] = (PLANAR, SPATIAL)
#: how messages name a kind
LABELS: dict[str, str] = {PLANAR: "planar", SPATIAL: "spatial (3-D)"}
#: the components of a world vector of each kind (a push's impulse, a point): (x, z) or (x, y, z)
AXES: dict[str, int] = {PLANAR: 2, SPATIAL: 3}

#: feature -> (the kind it exists for, what it is (with its verb), what a robot of the other kind can do instead)
ONLY: dict[str, tuple[str, str, str]] = {
    "failure": (PLANAR, "the capture figure (zmpguard capture: ZMP and capture point against time, the phase plane) is",
                "read a 3-D run's criterion (predicted_failure_at) from zmpguard simulate ROBOT --scenario FILE --json, "
                "or run zmpguard failure ROBOT"),
    "phase": (PLANAR, "the zero-dynamics phase plane (zmpguard phase) is",
              "look at a 3-D run's ZMP over time: zmpguard simulate ROBOT --plot"),
    "actuators": (PLANAR, "rigid actuators (relative degree 0, zmpguard actuators) are",
                  "3-D builds use the motor model: zmpguard simulate ROBOT"),
    "constraints": (PLANAR, "--constraints overrides (KEY=VALUE on the planar constraints: block) are",
                    "edit the 3-D scenario's constraints: block (margin, enabled, f_min, mu, mu_yaw)"),
}


def kind_of(x: Any) -> str:
    """``"planar"`` or ``"spatial"`` for a kind name, or anything that carries one.

    Asked in this order: a kind name itself; an object's ``kind`` (scenarios, results); a
    build's ``manifest`` (its ``model``); a description's ``spatial`` flag; a mapping's
    ``model`` key (a description or scenario as YAML data, a manifest; an unknown one is refused),
    else whether it holds a
    ``support_polygon`` (the arrays of a saved run); an ``np.load`` file's names likewise;
    else its ``to_dict()`` (a planar description).
    A mapping with neither is planar (planar files never said ``model``).

    Raises:
        KindError: ``x`` says nothing about a model kind, or names an unknown one.
    """
    if isinstance(x, str):
        if x in KINDS:
            return x
        raise KindError(f"unknown model kind {x!r}; the kinds are {', '.join(KINDS)}")
    k = getattr(x, "kind", None)
    if isinstance(k, str) and k in KINDS:
        return k
    man = getattr(x, "manifest", None)
    if isinstance(man, Mapping):
        return SPATIAL if man.get("model") == SPATIAL else PLANAR
    flag = getattr(x, "spatial", None)
    if isinstance(flag, bool):
        return SPATIAL if flag else PLANAR
    if isinstance(x, Mapping):
        if "model" in x:
            if x["model"] in KINDS:
                return str(x["model"])
            raise KindError(f"unknown model kind {x['model']!r}; the kinds are {', '.join(KINDS)}", "model")
        return SPATIAL if "support_polygon" in x else PLANAR
    files = getattr(x, "files", None)  # an np.load(...) of a saved run
    if isinstance(files, (list, tuple)):
        return SPATIAL if "support_polygon" in files else PLANAR
    desc = getattr(x, "description", None)  # a build-like object carrying its description dict
    if isinstance(desc, Mapping):
        return kind_of(desc)
    if callable(getattr(x, "to_dict", None)):  # a planar description: its YAML layout
        return kind_of(x.to_dict())
    raise KindError(f"cannot tell the model kind of a {type(x).__name__}")


def is_spatial(x: Any) -> bool:
    """Whether :func:`kind_of` says ``x`` is spatial."""
    return kind_of(x) == SPATIAL


def require_kind(x: Any, feature: str, subject: str | None = None) -> None:
    """Refuse ``feature`` (a key of :data:`ONLY`) for ``x`` (anything :func:`kind_of` reads)
    when it exists for the other kind only; ``subject`` names ``x`` in the message (a robot)."""
    kind = kind_of(x)
    if feature not in ONLY or ONLY[feature][0] == kind:
        return
    want, what, instead = ONLY[feature]
    raise KindError(f"{subject or 'this robot'} is a {LABELS[kind]} robot, and {what} built for {LABELS[want]} "
                    f"robots only so far; instead, {instead}", kind=kind, feature=feature)
