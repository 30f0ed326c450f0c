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

from zmpguard.runtime.errors import ParameterError, ScenarioError
from zmpguard.runtime.params import LAWS, SWITCHING, ControllerParams, triple_pole_gains
from zmpguard.runtime.trajectory import PostureTrajectory, Segment

__all__ = ["Push", "ControllerSettings", "ConstraintSettings", "parse_constraints", "Scenario", "load_scenario", "bundled_scenarios", "default_scenario", "LAW_CODES", "SWITCHING_CODES"]

#: the law and switching codes (one source: :mod:`zmpguard.runtime.params`, recorded in the build manifest)
LAW_CODES = LAWS
SWITCHING_CODES = SWITCHING

_TOP = {"name", "description", "robot", "duration", "dt", "postures", "start", "trajectory",
        "gains", "controller", "bounds", "pushes", "constraints", "contact"}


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
class ConstraintSettings:
    """The scenario's ``constraints:`` block (see :func:`parse_constraints`).

    ``zmp_margin`` (m) shrinks the ZMP bounds on both sides; ``friction`` (mu)
    and ``min_normal_force`` (N) switch the friction and unilateral-contact
    conditions on when given; the four flags switch on the joint position,
    joint speed, motor torque and motor input limits (values from the robot
    description, position limits overridden per joint by ``limits``, rad);
    ``joint_limit_rate`` and ``velocity_limit_rate`` (1/s) are the rates of
    their invariance functions (:mod:`zmpguard.codegen.control`)."""

    zmp_margin: float = 0.0
    friction: float | None = None
    min_normal_force: float | None = None
    joint_limits: bool = False
    velocity_limits: bool = False
    torque_limits: bool = False
    input_limits: bool = False
    limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    joint_limit_rate: float = 20.0
    velocity_limit_rate: float = 20.0

    @property
    def enabled(self) -> tuple[str, ...]:
        """The optional controller conditions this block switches on (``CONDITIONS`` names)."""
        on = {"contact": self.min_normal_force is not None, "friction": self.friction is not None,
              "position": self.joint_limits, "velocity": self.velocity_limits,
              "torque": self.torque_limits, "input": self.input_limits}
        return tuple(k for k, v in on.items() if v)

    def to_dict(self) -> dict[str, Any]:
        """The block in the YAML layout (keys left out when off)."""
        d: dict[str, Any] = {"zmp_margin": self.zmp_margin, "joint_limits": self.joint_limits,
                             "velocity_limits": self.velocity_limits, "torque_limits": self.torque_limits,
                             "input_limits": self.input_limits, "joint_limit_rate": self.joint_limit_rate,
                             "velocity_limit_rate": self.velocity_limit_rate}
        if self.friction is not None:
            d["friction"] = self.friction
        if self.min_normal_force is not None:
            d["min_normal_force"] = self.min_normal_force
        if self.limits:
            d["limits"] = {k: [v[0], v[1]] for k, v in self.limits.items()}
        return d


_CONSTRAINT_KEYS = {"zmp_margin", "friction", "min_normal_force", "joint_limits", "velocity_limits",
                    "torque_limits", "input_limits", "limits", "joint_limit_rate", "velocity_limit_rate"}


def parse_constraints(raw: Any, joints: Sequence[str]) -> ConstraintSettings:
    """Parse and check a scenario's ``constraints:`` block (every key optional).

    Errors name the key (``constraints.<key>``) and say what is expected."""
    if raw is None:
        return ConstraintSettings()
    if not isinstance(raw, Mapping):
        raise ScenarioError("expected a mapping of constraint settings", "constraints")
    bad = sorted(set(raw) - _CONSTRAINT_KEYS)
    if bad:
        raise ScenarioError(f"unknown key(s) {', '.join(map(repr, bad))}; allowed: {', '.join(sorted(_CONSTRAINT_KEYS))}",
                            "constraints")

    def flag(key: str) -> bool:
        v = raw.get(key, False)
        if not isinstance(v, bool):
            raise ScenarioError(f"expected true or false, found {v!r}", f"constraints.{key}")
        return v

    margin = _num(raw.get("zmp_margin", 0.0), "constraints.zmp_margin")
    if margin < 0:
        raise ScenarioError(f"must be >= 0 (m), found {margin}", "constraints.zmp_margin")
    mu = raw.get("friction")
    mu = None if mu is None else _num(mu, "constraints.friction", positive=True)
    fmin = raw.get("min_normal_force")
    fmin = None if fmin is None else _num(fmin, "constraints.min_normal_force")
    if fmin is not None and fmin < 0:
        raise ScenarioError(f"must be >= 0 (N), found {fmin}", "constraints.min_normal_force")
    lim_raw = raw.get("limits", {}) or {}
    if not isinstance(lim_raw, Mapping):
        raise ScenarioError("expected a mapping joint name -> [lower, upper] (rad)", "constraints.limits")
    limits: dict[str, tuple[float, float]] = {}
    for k, v in lim_raw.items():
        w = f"constraints.limits.{k}"
        if k not in joints:
            raise ScenarioError(f"unknown joint {k!r}; joints: {', '.join(joints)}", w)
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ScenarioError("expected [lower, upper] in rad", w)
        lo, hi = _num(v[0], f"{w}[0]"), _num(v[1], f"{w}[1]")
        if not lo < hi:
            raise ScenarioError(f"lower limit {lo} >= upper limit {hi}", w)
        limits[str(k)] = (lo, hi)
    return ConstraintSettings(
        zmp_margin=margin, friction=mu, min_normal_force=fmin, joint_limits=flag("joint_limits"),
        velocity_limits=flag("velocity_limits"), torque_limits=flag("torque_limits"),
        input_limits=flag("input_limits"), limits=limits,
        joint_limit_rate=_num(raw.get("joint_limit_rate", 20.0), "constraints.joint_limit_rate", positive=True),
        velocity_limit_rate=_num(raw.get("velocity_limit_rate", 20.0), "constraints.velocity_limit_rate",
                                 positive=True))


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
    constraints: ConstraintSettings = field(default_factory=ConstraintSettings)
    #: sliding friction coefficient of the stance sole (``contact.friction``), used by zmpguard validate
    friction: float = 1.5

    @property
    def n_steps(self) -> int:
        """Number of controller steps."""
        return int(round(self.duration / self.dt))

    @property
    def admissible(self) -> tuple[float, float]:
        """The ZMP interval the controller keeps: the bounds shrunk by ``constraints.zmp_margin`` (m)."""
        m = self.constraints.zmp_margin
        return (self.bounds[0] + m, self.bounds[1] - m)

    def with_constraints(self, constraints: "ConstraintSettings") -> "Scenario":
        """The same scenario with another ``constraints:`` block."""
        return replace(self, constraints=constraints)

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
            "constraints": self.constraints.to_dict(),
            "pushes": [{"t": p.t, "point": p.point, "impulse": [p.impulse[0], p.impulse[1]]}
                       | ({"duration": p.duration} if p.duration > 0 else {}) for p in self.pushes],
            "contact": {"friction": self.friction},
        }

    def weights_vector(self) -> np.ndarray:
        """Diagonal of W in joint order (1 where not given)."""
        return np.array([float(self.controller.weights.get(j, 1.0)) for j in self.joint_names])

    def controller_params(self, description: Mapping[str, Any] | None = None) -> ControllerParams:
        """The validated controller parameters of this scenario.

        ``description`` (a build's ``description`` dict) supplies the joint,
        speed, torque and input limits that ``constraints:`` switches on."""
        c = self.constraints
        n = len(self.joint_names)
        lim: dict[str, Any] = {}
        if description is not None:
            joints = [lk["joint"] for lk in description["links"][1:]]
            lim["q_lo"] = np.array([float(j["limits"][0]) for j in joints])
            lim["q_hi"] = np.array([float(j["limits"][1]) for j in joints])
            for key, name in (("velocity_limit", "qd_max"), ("effort_limit", "tau_max"), ("input_limit", "v_max")):
                vals = [j.get(key) for j in joints]
                if all(v is not None for v in vals):
                    lim[name] = np.array([float(v) for v in vals])
        if c.limits:
            lo = np.array(lim.get("q_lo", np.full(n, -np.pi)), dtype=float)
            hi = np.array(lim.get("q_hi", np.full(n, np.pi)), dtype=float)
            for k, (a, b) in c.limits.items():
                i = self.joint_names.index(k)
                lo[i], hi[i] = a, b
            lim["q_lo"], lim["q_hi"] = lo, hi
        y_l, y_u = self.admissible
        try:
            return ControllerParams(
                n=n, KP=self.KP, KD=self.KD, KA=self.KA, w=self.weights_vector(), y_l=y_l, y_u=y_u,
                law=self.controller.law, switching=self.controller.switching, dt=self.dt,
                gamma=self.controller.gamma, sing_tol=self.controller.sing_tol, enabled=c.enabled,
                f_min=c.min_normal_force or 0.0, mu=c.friction or 1.0, lam_q=c.joint_limit_rate,
                lam_v=c.velocity_limit_rate, **lim)
        except ParameterError as exc:
            where = {"y_l": "constraints.zmp_margin", "qd_max": "constraints.velocity_limits",
                     "tau_max": "constraints.torque_limits", "v_max": "constraints.input_limits"}
            raise ScenarioError(str(exc), where.get(exc.field or "", None)) from None

    def params(self, layout: Any, description: Mapping[str, Any] | None = None) -> np.ndarray:
        """The controller parameter vector packed by a build's ``param`` layout.

        ``layout`` is the layout or the build itself (whose description then supplies the limits)."""
        if hasattr(layout, "param_layout"):
            description = description if description is not None else getattr(layout, "description", None)
            layout = layout.param_layout
        try:
            return self.controller_params(description).pack(layout)
        except ParameterError as exc:
            raise ScenarioError(str(exc)) from None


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
        KP, KD, KA = triple_pole_gains(om, len(joints))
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
        joint_names=joints, description=str(data.get("description", "")),
        constraints=parse_constraints(data.get("constraints"), joints))


def default_scenario(robot: str) -> str:
    """The bundled scenario written for a bundled robot (``robot:`` field), else raise."""
    for name in bundled_scenarios():
        text = (resources.files("zmpguard.runtime") / "scenarios" / f"{name}.yaml").read_text(encoding="utf-8")
        data = yaml.safe_load(text)
        if isinstance(data, Mapping) and data.get("robot") == robot:
            return name
    raise ScenarioError(f"no bundled scenario for robot {robot!r} (bundled: {', '.join(bundled_scenarios())}); "
                        "write a scenario file for it and pass its path")
