"""Scenario files: what to simulate on a robot (postures, timing, gains, law, pushes).

YAML layout (see ``runtime/scenarios/one_leg_push.yaml``)::

    name: one_leg_push
    robot: humanoid8
    duration: 6.0              # s
    dt: 0.001                  # s, controller and RK4 step
    postures:                  # rad, by joint name; joints left out are 0
      initial: {stance_ankle: 0.05, ...}
      final: {...}
    start: initial             # posture at t = 0 (at rest, torques holding gravity)
    trajectory:                # blends, in order
      - {posture: final, start: 0.5, duration: 1.5}
    gains: {omega: 7.0}        # triple pole at -omega, or KP/KD/KA: scalars or per joint
    controller:
      law: weighted            # off | min-norm | nearest | weighted
      weights: {stance_ankle: 0.5, shoulder: 15.0, elbow: 15.0}   # others 1
      switching: predictive    # predictive | paper
      gamma: 0.0               # 1/s, recovery gain in paper mode
      sing_tol: 1.0e-12
    bounds: [0.0, 0.3]         # ZMP bounds y_l, y_u (m); default: the support interval
    pushes:                    # impulses at named points, N s, world (x, z)
      - {t: 2.0, point: shoulder, impulse: [-42.0, 0.0]}
      - {t: 4.0, point: swing_heel, impulse: [4.2, 0.0], duration: 0.01}   # a 10 ms force pulse
    contact: {friction: 1.5}   # sliding friction of the stance sole on the floor (zmpguard validate)

A push without ``duration`` is an impulse: a velocity jump at ``t`` in zmpguard's own
plant. With ``duration`` D (s, >= dt) it is a force pulse of ``impulse / D`` N over
``[t, t + D)``; zmpguard's plant applies it as ``round(D / dt)`` equal impulses
``impulse / round(D / dt)`` at the starts of the control steps in that window (a
piecewise-constant force sampled at the control rate, the same total impulse).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.trajectory import PostureTrajectory, Segment

__all__ = ["Push", "ControllerSettings", "Scenario", "load_scenario", "bundled_scenarios", "default_scenario", "LAW_CODES", "SWITCHING_CODES"]

#: must match ``zmpguard.codegen.control.LAWS`` / ``SWITCHING`` (recorded in the build manifest)
LAW_CODES = {"off": 0, "min-norm": 1, "nearest": 2, "weighted": 3}
SWITCHING_CODES = {"paper": 0, "predictive": 1}

_TOP = {"name", "description", "robot", "duration", "dt", "postures", "start", "trajectory",
        "gains", "controller", "bounds", "pushes", "contact"}


@dataclass(frozen=True)
class Push:
    """An impulse ``impulse`` (N s, world x and z) at the named ``point`` at time ``t`` (s).

    ``duration`` 0: an instantaneous impulse. ``duration`` D > 0 (s): a force pulse of
    ``impulse / D`` (N) over ``[t, t + D)`` with the same total impulse (see :meth:`steps`).
    """

    t: float
    point: str
    impulse: tuple[float, float]
    duration: float = 0.0

    def steps(self, dt: float) -> tuple[int, int]:
        """``(k0, m)``: the pulse acts over control steps ``k0 .. k0 + m - 1`` of length ``dt``
        (``m = 1`` for an impulse, else ``max(1, round(duration / dt))``)."""
        m = 1 if self.duration <= 0 else max(1, int(round(self.duration / dt)))
        return int(round(self.t / dt)), m


@dataclass(frozen=True)
class ControllerSettings:
    """Run-time controller settings (see ``zmpguard.codegen.control``)."""

    law: str = "weighted"
    weights: Mapping[str, float] = field(default_factory=dict)
    switching: str = "predictive"
    gamma: float = 0.0
    sing_tol: float = 1e-12


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; joint-indexed arrays follow the robot's ``joint_names``."""

    name: str
    robot: str
    duration: float
    dt: float
    start: np.ndarray
    trajectory: PostureTrajectory
    KP: np.ndarray
    KD: np.ndarray
    KA: np.ndarray
    controller: ControllerSettings
    bounds: tuple[float, float]
    pushes: tuple[Push, ...]
    joint_names: tuple[str, ...]
    description: str = ""
    #: sliding friction coefficient of the stance sole (``contact.friction``), used by zmpguard validate
    friction: float = 1.5

    @property
    def n_steps(self) -> int:
        """Number of controller steps."""
        return int(round(self.duration / self.dt))

    @property
    def corrective_law(self) -> str:
        """The law to compare against nominal control: the scenario's, or
        ``weighted`` when the scenario turns invariance control off."""
        return self.controller.law if self.controller.law != "off" else "weighted"

    def with_law(self, law: str) -> "Scenario":
        """The same scenario with another corrective law (``off`` disables invariance control)."""
        if law not in LAW_CODES:
            raise ScenarioError(f"unknown law {law!r}; choose one of {', '.join(LAW_CODES)}", "controller.law")
        return replace(self, controller=replace(self.controller, law=law))

    def with_switching(self, switching: str) -> "Scenario":
        """The same scenario with another switching mode."""
        if switching not in SWITCHING_CODES:
            raise ScenarioError(f"unknown switching {switching!r}; choose one of {', '.join(SWITCHING_CODES)}",
                                "controller.switching")
        return replace(self, controller=replace(self.controller, switching=switching))

    def with_pushes(self, pushes: Sequence[Push]) -> "Scenario":
        """The same scenario with other pushes."""
        return replace(self, pushes=tuple(pushes))

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the YAML layout; ``load_scenario(sc.to_dict(), ...)`` gives it back."""
        j = self.joint_names

        def posture(q: np.ndarray) -> dict[str, float]:
            return {name: float(q[i]) for i, name in enumerate(j)}

        return {
            "name": self.name, "description": self.description, "robot": self.robot,
            "duration": self.duration, "dt": self.dt,
            "start": posture(self.start),
            "trajectory": [{"posture": posture(seg.posture), "start": seg.start, "duration": seg.duration}
                           for seg in self.trajectory.segments],
            "gains": {"KP": posture(self.KP), "KD": posture(self.KD), "KA": posture(self.KA)},
            "controller": {"law": self.controller.law, "weights": dict(self.controller.weights),
                           "switching": self.controller.switching, "gamma": self.controller.gamma,
                           "sing_tol": self.controller.sing_tol},
            "bounds": [self.bounds[0], self.bounds[1]],
            "pushes": [{"t": p.t, "point": p.point, "impulse": [p.impulse[0], p.impulse[1]]}
                       | ({"duration": p.duration} if p.duration > 0 else {}) for p in self.pushes],
            "contact": {"friction": self.friction},
        }

    def weights_vector(self) -> np.ndarray:
        """Diagonal of W in joint order (1 where not given)."""
        return np.array([float(self.controller.weights.get(j, 1.0)) for j in self.joint_names])

    def params(self, layout: Sequence[tuple[str, int]]) -> np.ndarray:
        """The controller parameter vector packed by the build's ``param`` layout."""
        values: dict[str, Any] = {
            "KP": self.KP, "KD": self.KD, "KA": self.KA, "w": self.weights_vector(),
            "y_l": self.bounds[0], "y_u": self.bounds[1],
            "law": LAW_CODES[self.controller.law], "switching": SWITCHING_CODES[self.controller.switching],
            "dt": self.dt, "gamma": self.controller.gamma, "sing_tol": self.controller.sing_tol,
        }
        parts = []
        for name, size in layout:
            if name not in values:
                raise ScenarioError(f"the build expects parameter {name!r}, which this runtime does not know; "
                                    "regenerate the build with this version of zmpguard")
            part = np.atleast_1d(np.asarray(values[name], dtype=float))
            if part.size != size:
                raise ScenarioError(f"parameter {name!r} has size {part.size}, the build expects {size}")
            parts.append(part)
        return np.concatenate(parts)


def bundled_scenarios() -> list[str]:
    """Names of the scenarios shipped with zmpguard."""
    root = resources.files("zmpguard.runtime") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def _read(source: "str | Path | Mapping[str, Any]") -> tuple[Mapping[str, Any], str]:
    if isinstance(source, Mapping):
        return copy.deepcopy(dict(source)), "scenario"
    path = Path(str(source))
    if path.is_file():
        text, where = path.read_text(encoding="utf-8"), str(path)
    elif not path.suffix and str(source) in bundled_scenarios():
        text = (resources.files("zmpguard.runtime") / "scenarios" / f"{source}.yaml").read_text(encoding="utf-8")
        where = str(source)
    else:
        raise ScenarioError(f"{source!r} is neither a scenario file nor a bundled scenario; "
                            f"bundled: {', '.join(bundled_scenarios())}")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{where} is not valid YAML: {exc}") from None
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{where}: expected a mapping at the top level")
    return data, where


def _num(v: Any, where: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ScenarioError(f"expected a finite number, found {v!r}", where)
    if positive and v <= 0:
        raise ScenarioError(f"must be > 0, found {v}", where)
    return float(v)


def _posture(v: Any, joints: Sequence[str], where: str) -> np.ndarray:
    if not isinstance(v, Mapping):
        raise ScenarioError("expected a mapping joint name -> angle (rad)", where)
    out = np.zeros(len(joints))
    for k, val in v.items():
        if k not in joints:
            raise ScenarioError(f"unknown joint {k!r}; joints: {', '.join(joints)}", where)
        out[list(joints).index(k)] = _num(val, f"{where}.{k}")
    return out


def _gain(v: Any, joints: Sequence[str], where: str) -> np.ndarray:
    if isinstance(v, Mapping):
        return _posture(v, joints, where)
    return np.full(len(joints), _num(v, where))


def load_scenario(
    source: "str | Path | Mapping[str, Any]",
    joint_names: Sequence[str],
    point_names: Sequence[str] = (),
    support: tuple[float, float] | None = None,
) -> Scenario:
    """Parse and validate a scenario (bundled name, YAML path or dict) for a robot
    with these joints and named points; ``support`` is the default ZMP bound."""
    data, where = _read(source)
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise ScenarioError(f"unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(_TOP))}")
    joints = tuple(joint_names)
    duration = _num(data.get("duration", 6.0), "duration", positive=True)
    dt = _num(data.get("dt", 1e-3), "dt", positive=True)
    if dt > duration:
        raise ScenarioError(f"dt {dt} s exceeds the duration {duration} s", "dt")
    postures_raw = data.get("postures", {}) or {}
    if not isinstance(postures_raw, Mapping):
        raise ScenarioError("expected a mapping name -> posture", "postures")
    postures = {name: _posture(p, joints, f"postures.{name}") for name, p in postures_raw.items()}

    def resolve(p: Any, w: str) -> np.ndarray:
        if isinstance(p, str):
            if p not in postures:
                raise ScenarioError(f"unknown posture {p!r}; defined: {', '.join(postures) or 'none'}", w)
            return postures[p]
        return _posture(p, joints, w)

    start = resolve(data["start"], "start") if "start" in data else np.zeros(len(joints))
    segs = []
    traj_raw = data.get("trajectory", []) or []
    if not isinstance(traj_raw, list):
        raise ScenarioError("expected a list of blends", "trajectory")
    for k, seg in enumerate(traj_raw):
        w = f"trajectory[{k}]"
        if not isinstance(seg, Mapping) or "posture" not in seg:
            raise ScenarioError("each blend needs posture, start and duration", w)
        segs.append(Segment(start=_num(seg.get("start", 0.0), f"{w}.start"),
                            duration=_num(seg.get("duration", 1.0), f"{w}.duration", positive=True),
                            posture=resolve(seg["posture"], f"{w}.posture")))
    traj = PostureTrajectory(start, segs)

    gains = data.get("gains", {"omega": 7.0}) or {}
    if not isinstance(gains, Mapping):
        raise ScenarioError("expected a mapping", "gains")
    if "omega" in gains:
        if set(gains) - {"omega"}:
            raise ScenarioError("give either omega or KP/KD/KA, not both", "gains")
        om = _num(gains["omega"], "gains.omega", positive=True)
        # Jerk-form error dynamics e''' + KA e'' + KD e' + KP e = 0 with a triple pole at -omega.
        KP, KD, KA = (np.full(len(joints), c) for c in (om**3, 3 * om**2, 3 * om))
    else:
        missing = {"KP", "KD", "KA"} - set(gains)
        if missing:
            raise ScenarioError(f"missing {', '.join(sorted(missing))} (or give omega)", "gains")
        KP, KD, KA = (_gain(gains[k], joints, f"gains.{k}") for k in ("KP", "KD", "KA"))

    c = data.get("controller", {}) or {}
    if not isinstance(c, Mapping):
        raise ScenarioError("expected a mapping", "controller")
    bad = sorted(set(c) - {"law", "weights", "switching", "gamma", "sing_tol"})
    if bad:
        raise ScenarioError(f"unknown key(s) {', '.join(map(repr, bad))}", "controller")
    law = c.get("law", "weighted")
    if law not in LAW_CODES:
        raise ScenarioError(f"unknown law {law!r}; choose one of {', '.join(LAW_CODES)}", "controller.law")
    switching = c.get("switching", "predictive")
    if switching not in SWITCHING_CODES:
        raise ScenarioError(f"unknown switching {switching!r}; choose one of {', '.join(SWITCHING_CODES)}",
                            "controller.switching")
    weights = c.get("weights", {}) or {}
    wvec = _posture(weights, joints, "controller.weights") if weights else np.ones(len(joints))
    if weights and np.any(np.array([weights[k] for k in weights]) <= 0):
        raise ScenarioError("weights must be > 0", "controller.weights")
    settings = ControllerSettings(
        law=law, weights={j: float(wvec[i]) if j in weights else 1.0 for i, j in enumerate(joints)},
        switching=switching, gamma=_num(c.get("gamma", 0.0), "controller.gamma"),
        sing_tol=_num(c.get("sing_tol", 1e-12), "controller.sing_tol", positive=True))

    bounds_raw = data.get("bounds", list(support) if support is not None else None)
    if bounds_raw is None:
        raise ScenarioError("no ZMP bounds: give bounds [y_l, y_u] (m)", "bounds")
    if not isinstance(bounds_raw, (list, tuple)) or len(bounds_raw) != 2:
        raise ScenarioError("expected [y_l, y_u]", "bounds")
    bounds = (_num(bounds_raw[0], "bounds[0]"), _num(bounds_raw[1], "bounds[1]"))
    if not bounds[0] < bounds[1]:
        raise ScenarioError(f"lower bound {bounds[0]} >= upper bound {bounds[1]}", "bounds")

    pushes = []
    for k, pr in enumerate(data.get("pushes", []) or []):
        w = f"pushes[{k}]"
        if not isinstance(pr, Mapping) or not {"t", "point", "impulse"} <= set(pr) <= {"t", "point", "impulse",
                                                                                       "duration"}:
            raise ScenarioError("each push needs t, point and impulse (and may have duration)", w)
        if point_names and pr["point"] not in point_names:
            raise ScenarioError(f"unknown point {pr['point']!r}; points: {', '.join(point_names)}", f"{w}.point")
        imp = pr["impulse"]
        if not isinstance(imp, (list, tuple)) or len(imp) != 2:
            raise ScenarioError("expected [Fx, Fz] in N s", f"{w}.impulse")
        t = _num(pr["t"], f"{w}.t")
        if not 0 <= t < duration:
            raise ScenarioError(f"push time {t} s is outside [0, {duration}) s", f"{w}.t")
        dur = _num(pr["duration"], f"{w}.duration", positive=True) if "duration" in pr else 0.0
        if "duration" in pr and dur < dt * (1 - 1e-9):
            raise ScenarioError(f"a force pulse lasts at least one control step (dt = {dt} s), found {dur} s; "
                                "leave duration out for an impulse", f"{w}.duration")
        if t + dur > duration + 1e-12:
            raise ScenarioError(f"the pulse ends at {t + dur} s, after the scenario ({duration} s)", f"{w}.duration")
        pushes.append(Push(t=t, point=str(pr["point"]), impulse=(_num(imp[0], f"{w}.impulse[0]"),
                                                                 _num(imp[1], f"{w}.impulse[1]")), duration=dur))
    contact = data.get("contact", {}) or {}
    if not isinstance(contact, Mapping) or set(contact) - {"friction"}:
        raise ScenarioError("expected a mapping with friction (the sole's sliding friction coefficient)", "contact")
    friction = _num(contact.get("friction", 1.5), "contact.friction", positive=True)
    return Scenario(
        friction=friction,
        name=str(data.get("name", Path(where).stem)), robot=str(data.get("robot", "")),
        duration=duration, dt=dt, start=start, trajectory=traj, KP=KP, KD=KD, KA=KA,
        controller=settings, bounds=bounds, pushes=tuple(sorted(pushes, key=lambda p: p.t)),
        joint_names=joints, description=str(data.get("description", "")))


def default_scenario(robot: str) -> str:
    """The bundled scenario written for a bundled robot (``robot:`` field), else raise."""
    for name in bundled_scenarios():
        text = (resources.files("zmpguard.runtime") / "scenarios" / f"{name}.yaml").read_text(encoding="utf-8")
        data = yaml.safe_load(text)
        if isinstance(data, Mapping) and data.get("robot") == robot:
            return name
    raise ScenarioError(f"no bundled scenario for robot {robot!r}; pass --scenario FILE "
                        f"(bundled: {', '.join(bundled_scenarios())})")
