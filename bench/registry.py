"""The registry of benchmark sections: what ``zmpguard bench --section`` can run.

A section is a function ``fn(ctx) -> None`` that measures one thing and writes
its keys into ``ctx.R`` (and notes into ``ctx.notes``). It declares:

* ``requires``: sections whose keys it reads (run first, once, when selected);
* ``defaults`` / ``quick``: its own configuration keys (full and ``--quick``
  values), merged into :func:`defaults`;
* ``targets``: ``label -> (key, op, bound, unit)`` checked at the end of a run;
* ``default``: whether a plain ``zmpguard bench`` runs it;
* ``robot``: which robot it reads (:data:`ROBOT_USES`): ``"planar"``, ``--robot`` as a planar
  robot (the default); ``"spatial"``, a 3-D robot (``--robot`` when it is one, else its own
  setting's or ``talos3d``: :meth:`Context.spatial_robot`); ``"any"``, ``--robot`` of either
  kind; ``"own"``, robots of its own (chains, the single joint). A run with a 3-D ``--robot``
  refuses, before anything is built, the sections that read a planar one.

Adding a section is one decorated function in a module imported by
:mod:`zmpguard.bench.sections`::

    @section("constrained", requires=("step",), defaults={"constrained_steps": 6000},
             targets={"constrained step": ("closed_loop_constrained_step_us", "<=", 3.0, "us")})
    def constrained(ctx: Context) -> None:
        ctx.R["closed_loop_constrained_step_us"] = ...

Sections run in registration order, which is the order of the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

__all__ = ["Section", "SECTIONS", "ROBOT_USES", "section", "resolve", "defaults", "targets", "planar_only",
           "UnknownSectionError"]

#: what a section's ``robot`` may say (see the module docstring)
ROBOT_USES = ("planar", "spatial", "any", "own")


class UnknownSectionError(ValueError):
    """A section name that no module registered."""

    def __init__(self, name: str, known: Iterable[str]) -> None:
        self.name = name
        self.known = sorted(known)
        super().__init__(f"unknown bench section {name!r}; choose from: {', '.join(self.known)}")


@dataclass(frozen=True)
class Section:
    """One registered benchmark section (see the module docstring)."""

    name: str
    fn: Callable[[Any], None]
    summary: str
    requires: tuple[str, ...] = ()
    defaults: Mapping[str, Any] = field(default_factory=dict)
    quick: Mapping[str, Any] = field(default_factory=dict)
    targets: Mapping[str, tuple[str, str, float, str]] = field(default_factory=dict)
    default: bool = True
    robot: str = "planar"


#: name -> Section, in registration (= run and report) order
SECTIONS: dict[str, Section] = {}


def section(name: str, *, requires: Iterable[str] = (), defaults: Mapping[str, Any] | None = None,
            quick: Mapping[str, Any] | None = None,
            targets: Mapping[str, tuple[str, str, float, str]] | None = None,
            default: bool = True, robot: str = "planar") -> Callable[[Callable[[Any], None]], Callable[[Any], None]]:
    """Register ``fn(ctx)`` as the section ``name``; its docstring's first line is the summary."""
    if robot not in ROBOT_USES:
        raise ValueError(f"bench section {name!r}: robot={robot!r}, expected one of {', '.join(ROBOT_USES)}")

    def deco(fn: Callable[[Any], None]) -> Callable[[Any], None]:
        if name in SECTIONS and SECTIONS[name].fn is not fn:
            raise ValueError(f"bench section {name!r} registered twice")
        doc = (fn.__doc__ or "").strip().splitlines()
        SECTIONS[name] = Section(name, fn, doc[0] if doc else name, tuple(requires), dict(defaults or {}),
                                 dict(quick or {}), dict(targets or {}), default, robot)
        return fn

    return deco


def resolve(names: Iterable[str] | None) -> list[Section]:
    """The sections to run for ``names`` (None: every default section), with
    their requirements added, in registration order."""
    if names is None:
        wanted = {n for n, s in SECTIONS.items() if s.default}
    else:
        wanted = set()
        for n in names:
            if n not in SECTIONS:
                raise UnknownSectionError(n, SECTIONS)
            wanted.add(n)
    todo = list(wanted)
    while todo:
        for r in SECTIONS[todo.pop()].requires:
            if r not in SECTIONS:
                raise UnknownSectionError(r, SECTIONS)
            if r not in wanted:
                wanted.add(r)
                todo.append(r)
    return [s for n, s in SECTIONS.items() if n in wanted]


def planar_only(todo: Iterable[Section]) -> list[str]:
    """The names of the sections in ``todo`` that read ``--robot`` as a planar robot."""
    return [s.name for s in todo if s.robot == "planar"]


def defaults(quick: bool = False) -> dict[str, Any]:
    """The configuration of every registered section (full or ``--quick`` values)."""
    out: dict[str, Any] = {}
    for s in SECTIONS.values():
        out.update(s.defaults)
        if quick:
            out.update(s.quick)
    return out


def targets() -> dict[str, tuple[str, str, float, str]]:
    """Every registered target: ``label -> (key, op, bound, unit)``."""
    out: dict[str, tuple[str, str, float, str]] = {}
    for s in SECTIONS.values():
        out.update(s.targets)
    return out
