"""What the planar and the 3-D scenario loaders share: the push, its parser, and reading a
scenario source of either kind.

A **push** is an impulse ``impulse`` (N s, world frame: ``(x, z)`` on a planar robot,
``(x, y, z)`` on a spatial one) at a named point at time ``t`` (s). With ``duration`` D > 0
(s) it is a force pulse of ``impulse / D`` N over ``[t, t + D)``, the same total impulse;
zmpguard's own plant applies it as ``round(D / dt)`` equal impulses at the starts of the
control steps in that window (:meth:`Push.steps`), MuJoCo as the force over the window.

A scenario **source** is a bundled name (``runtime/scenarios/*.yaml`` planar,
``runtime/scenarios_spatial/*.yaml`` 3-D), a YAML file or a mapping. Its kind is read by
:func:`zmpguard.runtime.kinds.kind_of` (a 3-D file says ``model: spatial``); a source of the
other kind than the robot's is refused in one line (:class:`KindError`) naming both kinds
and the bundled scenarios of the robot's kind, before the fields are read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from zmpguard.runtime import inputs
from zmpguard.runtime.bundled import bundled_names, bundled_text
from zmpguard.runtime.errors import KindError, ScenarioError
from zmpguard.runtime.inputs import excerpt
from zmpguard.runtime.kinds import LABELS, PLANAR, SPATIAL, kind_of

__all__ = ["Push", "parse_pushes", "BUNDLED_FOLDERS", "bundled_scenarios", "read_scenario", "scenario_kind",
           "require_same_kind", "MAX_IMPULSE"]

#: kind -> the package-data folder of ``zmpguard.runtime`` holding its bundled scenarios
BUNDLED_FOLDERS: dict[str, str] = {PLANAR: "scenarios", SPATIAL: "scenarios_spatial"}
#: |impulse| (N s): any finite push is simulated (a huge one ends in a clean "diverged" run);
#: this only keeps the number a double can square
MAX_IMPULSE = 1.0e150
#: the components of a push's impulse per kind, as messages name them
_AXES = {2: "[x, z]", 3: "[x, y, z]"}


@dataclass(frozen=True)
class Push:
    """An impulse ``impulse`` (N s, world ``(x, z)`` planar, ``(x, y, z)`` spatial) at the named
    ``point`` at time ``t`` (s).

    ``duration`` 0: an instantaneous impulse. ``duration`` D > 0 (s): a force pulse of
    ``impulse / D`` (N) over ``[t, t + D)`` with the same total impulse (see :meth:`steps`).
    """

    t: float
    point: str
    impulse: tuple[float, ...]
    duration: float = 0.0

    def steps(self, dt: float) -> tuple[int, int]:
        """``(k0, m)``: the pulse acts over control steps ``k0 .. k0 + m - 1`` of length ``dt``
        (``m = 1`` for an impulse, else ``max(1, round(duration / dt))``)."""
        m = 1 if self.duration <= 0 else max(1, int(round(self.duration / dt)))
        return int(round(self.t / dt)), m

    def to_dict(self) -> dict[str, Any]:
        """The YAML layout (``duration`` only for a pulse)."""
        return ({"t": self.t, "point": self.point, "impulse": list(self.impulse)}
                | ({"duration": self.duration} if self.duration > 0 else {}))


def _num(v: Any, where: str, **kw: Any) -> float:
    return inputs.number(v, where, ScenarioError, **kw)


def parse_pushes(raw: Any, *, dims: int, duration: float, dt: float,
                 point_names: Sequence[str] | None) -> tuple[Push, ...]:
    """The ``pushes:`` list of a scenario: each ``{t, point, impulse, duration?}`` with an
    impulse of ``dims`` components (2 planar, 3 spatial), a time in ``[0, duration)`` s, a
    point among ``point_names`` (when known) and a pulse of at least one step ``dt`` that ends
    within the run. Sorted by time. Errors name the entry and its key (``pushes[0].impulse``)."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise ScenarioError(f"expected a list of pushes, found {excerpt(raw)}", "pushes")
    axes = _AXES[dims]
    out = []
    for i, ps in enumerate(raw):
        w = f"pushes[{i}]"
        if not isinstance(ps, Mapping):
            raise ScenarioError(f"expected a mapping {{t, point, impulse}}, found {excerpt(ps)}", w)
        bad = sorted(str(k) for k in set(ps) - {"t", "point", "impulse", "duration"})
        if bad:
            raise ScenarioError(f"unknown key(s) {', '.join(excerpt(k, 30) for k in bad[:5])}; allowed: "
                                "duration, impulse, point, t", w)
        for key in ("t", "point", "impulse"):
            if key not in ps:
                raise ScenarioError(f"missing (t s, point name, impulse {axes} N s)", f"{w}.{key}")
        t = _num(ps["t"], f"{w}.t", unit="s")
        if not 0 <= t < duration:
            raise ScenarioError(f"push time {t:g} s is outside [0, {duration:g}) s", f"{w}.t")
        point = ps["point"]
        if not isinstance(point, str) or (point_names and point not in point_names):
            names = list(point_names or [])
            shown = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
            raise ScenarioError(f"unknown point {excerpt(point)}; points: {shown}", f"{w}.point")
        imp = ps["impulse"]
        if not isinstance(imp, (list, tuple)) or len(imp) != dims:
            raise ScenarioError(f"expected {axes} (N s, world), found {excerpt(imp)}", f"{w}.impulse")
        vec = tuple(_num(v, f"{w}.impulse[{j}]", lo=-MAX_IMPULSE, hi=MAX_IMPULSE, unit="N s")
                    for j, v in enumerate(imp))
        dur = 0.0
        if "duration" in ps:
            dur = _num(ps["duration"], f"{w}.duration", positive=True, unit="s")
            if dur < dt * (1 - 1e-9):
                raise ScenarioError(f"a force pulse lasts at least one control step (dt = {dt:g} s), found "
                                    f"{dur:g} s; leave duration out for an impulse", f"{w}.duration")
            if t + dur > duration + 1e-12:
                raise ScenarioError(f"the pulse ends at {t + dur:g} s, after the scenario ({duration:g} s)",
                                    f"{w}.duration")
        out.append(Push(t=t, point=point, impulse=vec, duration=dur))
    return tuple(sorted(out, key=lambda p: p.t))


def bundled_scenarios(kind: str = PLANAR) -> list[str]:
    """Names of the scenarios of ``kind`` shipped with zmpguard."""
    return bundled_names("zmpguard.runtime", BUNDLED_FOLDERS[kind])


def _bundled_kind(name: str) -> str | None:
    for kind in (PLANAR, SPATIAL):
        if name in bundled_scenarios(kind):
            return kind
    return None


def scenario_kind(source: Any) -> str:
    """The kind of a scenario source: a loaded scenario's, a bundled name's folder, or what
    its YAML data says (``model: spatial``). Unreadable sources raise the reader's one-line
    :class:`ScenarioError`."""
    if hasattr(source, "kind"):
        return kind_of(source)
    if isinstance(source, str) and not Path(source).suffix and not Path(source).exists():
        found = _bundled_kind(source)
        if found is not None:
            return found
    return kind_of(read_scenario(source, None)[0])


def read_scenario(source: Any, kind: str | None, robot: str = "") -> tuple[Mapping[str, Any], str]:
    """The top-level mapping of a scenario source and where it came from (a path, a bundled
    name, or ``"scenario"`` for a mapping). With ``kind`` (the robot's), a source of the other
    kind is refused (:class:`KindError`; ``robot`` names the robot in the message)."""
    def names() -> list[str]:
        return bundled_scenarios(PLANAR) + bundled_scenarios(SPATIAL)

    def text(name: str) -> str:
        return bundled_text("zmpguard.runtime", BUNDLED_FOLDERS[_bundled_kind(name) or PLANAR], name)

    missing = (": no 3-D scenario of that name and no such file" if kind == SPATIAL
               else " is neither a scenario file nor a bundled scenario")
    data, where = inputs.load_yaml_source(source, "scenario", ScenarioError, bundled=names, bundled_text=text,
                                          not_found=missing)
    if kind is not None:
        try:
            have = kind_of(data)
        except KindError:  # an unknown model: the loader names the field and what it accepts
            have = kind
        if have != kind:
            raise _refusal(have, kind, where, data.get("robot"), robot)
    return data, where


def require_same_kind(scenario: Any, robot: Any) -> None:
    """Refuse a loaded scenario of the other kind than ``robot`` (a build or a description):
    the one-line :class:`KindError` of :func:`read_scenario`."""
    kind, have = kind_of(robot), kind_of(scenario)
    if have != kind:
        raise _refusal(have, kind, str(getattr(scenario, "name", "scenario")), getattr(scenario, "robot", None),
                       str(getattr(robot, "robot", None) or getattr(robot, "name", "")))


def _refusal(have: str, kind: str, where: str, written_for: Any, robot: str) -> KindError:
    """The one message of a scenario of kind ``have`` given to a robot of kind ``kind``."""
    other = ", ".join(bundled_scenarios(kind)) or "none"
    written = f" (written for {written_for})" if isinstance(written_for, str) and written_for else ""
    says = "model: spatial" if kind == SPATIAL else "no model: key"
    return KindError(f"scenario {where!r}{written} is {LABELS[have]}, and {robot or 'the robot'} is a "
                     f"{LABELS[kind]} robot: give a {LABELS[kind]} scenario ({says}; bundled: {other}; "
                     f"zmpguard scenario init {robot or 'ROBOT'} -o S.yaml writes one)", "model",
                     kind=kind, feature="scenario")
