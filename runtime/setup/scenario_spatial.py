"""3-D scenario files: what to simulate on a spatial robot standing on one sole.

YAML layout (``model: spatial`` tells it from a planar scenario; the schema is
``runtime/schemas/spatial_scenario.schema.json``; see
``runtime/scenarios_spatial/one_foot_frontal.yaml``)::

    name: one_foot_frontal
    model: spatial
    robot: talos3d                  # the robot it is written for (a bundled name)
    description: a 20 N s push forward at the torso
    duration: 3.0                   # s
    dt: 0.001                       # s, controller and RK4 step
    posture: {leg_left_4_joint: 0.5, ...}   # rad, held from rest; joints left out are 0
    gains: {omega: 7.0}             # rad/s: a triple pole at -omega
    controller:
      law: nearest                  # off | min-norm | nearest | weighted | capture
      capture:                      # law capture and the failure criterion (as in planar scenarios):
        fail_margin: 0.02           # inset, fail_margin m; lam, rate 1/s; alpha; hold m; fail_horizon s
        weights: {arm_left_4_joint: 2.0}   # law capture's W (others 1; default: weights)
      weights: {torso_1_joint: 2.0} # weighted: per joint, others 1
      switching: predictive         # predictive | paper
      gamma: 0.0                    # 1/s, recovery gain of the paper's rule
    constraints:
      margin: 0.005                 # m: the ZMP is kept this far inside every polygon edge
      enabled: [contact, friction]  # of contact, friction (with the yaw moment), position, velocity, torque, input
      f_min: 10.0                   # N, contact: f_z >= f_min
      mu: 0.8                       # friction pyramid |f_x|, |f_y| <= mu f_z
      mu_yaw: 0.05                  # m: |n_z'| <= mu_yaw f_z about the ZMP
    pushes:                         # impulses at named points, N s, world (x, y, z)
      - {t: 0.2, point: torso_2_link, impulse: [20.0, 0.0, 0.0]}
      - {t: 1.0, point: torso_2_link, impulse: [0.0, 5.0, 0.0], duration: 0.05}   # a 50 ms force pulse
    estimation: {enabled: true}     # the disturbance estimator, as in planar scenarios

The ``estimation:`` block is the planar one (:mod:`zmpguard.runtime.setup.estimation`: the
generalised-momentum observer, the measured ground wrench, now the 6-entry
``(f_x, f_y, f_z, n_x, n_y, n_z)`` about the sole origin, and the known delay). Its
``uncertainty.mass`` (the robust margin) tightens each polygon edge by
:func:`~zmpguard.runtime.setup.estimation.robust_edge_margins` on top of its own margin (the
derivation for a two-axis ankle is in that module's docstring); it needs the scenario loaded for
the robot and the friction condition on.

A push with ``duration`` is a force pulse (:class:`~zmpguard.runtime.setup.fields.Push`), as
in planar scenarios.

Every error is one line naming the field (``pushes[0].impulse: ...``) and what
is accepted. Joint names, joint limits and point names are checked against the
robot when it is known (:func:`load_spatial_scenario` with ``robot``); a scenario loaded for a
robot knows its ``joint_names`` and offers what a run needs (``start``, ``trajectory``,
``n_steps``, ``params(build)``), as the planar :class:`~zmpguard.runtime.scenario.Scenario`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from zmpguard.runtime import inputs
from zmpguard.runtime.errors import ParameterError, ScenarioError
from zmpguard.runtime.inputs import excerpt
from zmpguard.runtime.kinds import SPATIAL, require_kind
from zmpguard.runtime.params import CAPTURE_DEFAULTS, NO_LIMIT, SWITCHING, ControllerParams, triple_pole_gains
from zmpguard.runtime.setup import fields
from zmpguard.runtime.setup.estimation import (EstimationSettings, ankle_axes, parse_estimation,
                                             robust_edge_margins)
from zmpguard.runtime.setup.fields import Push, parse_pushes, read_scenario, scenario_kind
from zmpguard.runtime.setup.scenario import CAPTURE_KEYS, MAX_DURATION, MAX_GAIN, MAX_OMEGA, MAX_STEPS, MIN_DT
from zmpguard.runtime.setup.trajectory import PostureTrajectory
from zmpguard.runtime.spatial import (SPATIAL_CONDITIONS, SPATIAL_LAWS, pack_spatial_params, polygon_edges,
                                      scaled_margins)

__all__ = ["SpatialPush", "SpatialScenario", "load_spatial_scenario", "bundled_spatial_scenarios", "TRAINING_SUFFIX", "is_spatial_scenario",
           "SPATIAL_LAWS", "SPATIAL_CONDITIONS"]

_TOP = {"name", "model", "robot", "description", "duration", "dt", "posture", "gains", "controller", "constraints",
        "pushes", "estimation"}
_CTRL = {"law", "weights", "switching", "gamma", "capture"}
_CONS = {"margin", "margin_ratio", "enabled", "f_min", "mu", "mu_yaw"}
_MAX_ANGLE = 100.0  # rad
_MAX_LENGTH = 1.0e3  # m
_MAX_FORCE = 1.0e9  # N


#: a push on a 3-D robot (impulse world (x, y, z), N s): the one push class of both kinds
SpatialPush = Push


@dataclass(frozen=True)
class SpatialScenario:
    """A validated 3-D scenario (SI units; see the module doc). ``joint_names`` is the
    robot's joint order when the scenario was loaded for a robot (empty otherwise)."""

    #: the model kind (:mod:`zmpguard.runtime.kinds`)
    kind: ClassVar[str] = SPATIAL
    #: 3-D builds use the motor model
    actuators: ClassVar[str] = "motor"
    #: the stepping backup (``backup:``) is planar only: a 3-D scenario has none
    backup: ClassVar[Any] = None

    name: str
    robot: str
    posture: Mapping[str, float]
    duration: float = 3.0
    dt: float = 1e-3
    pushes: tuple[Push, ...] = ()
    law: str = "nearest"
    weights: Mapping[str, float] = field(default_factory=dict)
    switching: str = "predictive"
    gamma: float = 0.0
    omega: float = 7.0
    margin: float = 0.005
    #: ``constraints.margin_ratio``: the margin of edge i is ``max(margin, margin_ratio D_i)``, D_i the
    #: edge's distance from the polygon's centroid (:func:`~zmpguard.runtime.spatial.scaled_margins`);
    #: 0: ``margin`` on every edge
    margin_ratio: float = 0.0
    enabled: tuple[str, ...] = ("contact", "friction")
    f_min: float = 10.0
    mu: float = 0.8
    mu_yaw: float = 0.05
    description: str = ""
    source: str = "scenario"
    joint_names: tuple[str, ...] = ()
    #: ``controller.capture``: the capture condition of ``law: capture`` and the failure criterion
    #: (keys of :data:`~zmpguard.runtime.setup.scenario.CAPTURE_KEYS`, SI units)
    capture: Mapping[str, float] = field(default_factory=dict)
    #: ``controller.capture.weights``: W under ``law: capture`` (joint -> weight, 1 where not named;
    #: empty: the law uses ``weights``)
    capture_weights: Mapping[str, float] = field(default_factory=dict)
    #: the ``estimation:`` block (:mod:`zmpguard.runtime.setup.estimation`); off: the model as described
    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    #: the robot's two-axis ankle for the robust margin, :func:`~zmpguard.runtime.setup.estimation.ankle_axes`
    #: ``((a_p,x, a_r,y), (a_p,z, a_r,z))`` (m); None: the scenario was loaded without a robot, or its ankle has
    #: another structure (``estimation.uncertainty.mass`` is then refused)
    ankle: "tuple[tuple[float, float], tuple[float, float]] | None" = None

    @property
    def n_steps(self) -> int:
        """Number of controller steps."""
        return int(round(self.duration / self.dt))

    @property
    def start(self) -> np.ndarray:
        """The posture held (rad, :attr:`joint_names` order; the others 0)."""
        return self.q_ref(self._joints())

    @property
    def trajectory(self) -> PostureTrajectory:
        """The desired trajectory: the posture held throughout."""
        return PostureTrajectory(self.start)

    def _joints(self) -> tuple[str, ...]:
        if not self.joint_names:
            raise ScenarioError("the scenario was not loaded for a robot; load it with load_scenario_for(build, "
                                "source) (or load_spatial_scenario(source, build))")
        return self.joint_names

    def edge_margin(self, polygon: Any) -> "float | np.ndarray":
        """The ZMP margin (m) of each edge of ``polygon`` (V, 2; the build's support polygon):
        ``margin`` itself when ``margin_ratio`` is 0, else
        :func:`~zmpguard.runtime.spatial.scaled_margins` (V values)."""
        base: "float | np.ndarray" = float(self.margin)
        if self.margin_ratio:
            base = scaled_margins(polygon, self.margin, self.margin_ratio)
        eps = self.estimation.mass_uncertainty if self.estimation.enabled else 0.0
        if eps <= 0:
            return base
        # the robust margin (runtime/setup/estimation.py): on top of each edge's own, from the shrunk polygon
        if self.ankle is None:
            raise ScenarioError("the robust margin needs the robot's two-axis ankle: load the scenario for its build "
                                "(load_scenario_for(build, source)), or leave uncertainty.mass out",
                                "estimation.uncertainty.mass")
        if "friction" not in self.enabled:
            raise ScenarioError("the robust margin bounds the ground's horizontal force by the friction condition: "
                                "enable friction in constraints.enabled, or leave uncertainty.mass out",
                                "estimation.uncertainty.mass")
        E, d = polygon_edges(polygon, base)
        return base + robust_edge_margins(self.ankle, E, d, eps, self.mu)

    def params(self, build: Any) -> np.ndarray:
        """The controller parameter vector for ``build`` (its support polygon, shrunk by the
        margin of each edge, :meth:`edge_margin`, and its parameter layout)."""
        poly = build.manifest["support_polygon"]
        try:
            return pack_spatial_params(self.controller_params(build.joint_names, getattr(build, "description", None)),
                                       poly, self.edge_margin(poly), self.mu_yaw, build.param_layout)
        except ParameterError as exc:
            raise ScenarioError(str(exc)) from None

    def with_estimation(self, estimation: "EstimationSettings | Mapping[str, Any] | None") -> "SpatialScenario":
        """The same scenario with another ``estimation:`` block (settings, or a mapping in the YAML layout)."""
        import dataclasses

        if not isinstance(estimation, EstimationSettings):
            estimation = parse_estimation(estimation, self.joint_names)
        return dataclasses.replace(self, estimation=estimation)

    @property
    def corrective_law(self) -> str:
        """The law to compare against nominal control: the scenario's, or ``nearest`` when the
        scenario turns invariance control off."""
        return self.law if self.law != "off" else "nearest"

    def with_pushes(self, pushes: Sequence[Push]) -> "SpatialScenario":
        """The same scenario with other pushes."""
        import dataclasses

        return dataclasses.replace(self, pushes=tuple(pushes))

    def q_ref(self, joint_names: Sequence[str]) -> np.ndarray:
        """The posture as q in ``joint_names`` order (rad; the others 0)."""
        unknown = sorted(set(self.posture) - set(joint_names))
        if unknown:
            raise ScenarioError(f"unknown joint(s) {', '.join(unknown[:4])} for this robot", "posture")
        return np.array([float(self.posture.get(j, 0.0)) for j in joint_names])

    def with_law(self, law: str) -> "SpatialScenario":
        """The same scenario under another law (``off``: nominal control only)."""
        import dataclasses

        return dataclasses.replace(self, law=_choice(law, SPATIAL_LAWS, "controller.law", "law"))

    def with_switching(self, switching: str) -> "SpatialScenario":
        """The same scenario with another switching mode (``predictive`` or ``paper``)."""
        import dataclasses

        return dataclasses.replace(self, switching=_choice(switching, tuple(SWITCHING), "controller.switching",
                                                           "switching"))

    def with_constraints(self, constraints: Any) -> "SpatialScenario":
        """Refused: the planar ``--constraints`` overrides have no 3-D form (one line, KindError)."""
        require_kind(SPATIAL, "constraints", self.robot or None)
        return self

    def controller_params(self, joint_names: Sequence[str],
                          description: Mapping[str, Any] | None = None) -> ControllerParams:
        """The controller settings (gains, law, weights, switching, conditions, the capture
        block) for a robot with these joints; ``y_l``, ``y_u`` are unused (the polygon bounds
        the ZMP). ``description`` (a build's description dict) supplies the joint position,
        speed and torque limits that ``constraints.enabled`` switches on (``position``,
        ``velocity``, ``torque``, ``input``). The failure criterion's ZMP part is the real sole
        (``margin`` + 0.1 mm past the admissible polygon; with ``margin_ratio`` the edges whose
        margin is larger are watched that much inside the real sole)."""
        n = len(joint_names)
        KP, KD, KA = triple_pole_gains(self.omega, n)
        wts = self.capture_weights if self.law == "capture" and self.capture_weights else self.weights
        w = np.array([float(wts.get(j, 1.0)) for j in joint_names])
        return ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1.0, y_u=1.0, dt=self.dt, w=w, law=self.law,
                                switching=self.switching, gamma=self.gamma, enabled=tuple(self.enabled),
                                f_min=self.f_min, mu=self.mu, fail_zmp=self.margin + 1e-4,
                                **{CAPTURE_KEYS[k]: v for k, v in self.capture.items()},
                                **self._limits(joint_names, description))

    def criterion_settings(self) -> tuple[float, float]:
        """The failure criterion's ``(fail_margin, fail_zmp)`` (m) that :meth:`controller_params`
        gives the controller: the capture point's margin past the admissible polygon (the
        scenario's ``controller.capture.fail_margin``, else the law's default) and the ZMP's
        (``margin`` + 0.1 mm past it: the real sole)."""
        fm = self.capture.get("fail_margin")
        if fm is None:
            fm = CAPTURE_DEFAULTS["fail_margin_capture" if self.law == "capture" else "fail_margin"]
        return float(fm), float(self.margin + 1e-4)

    def _limits(self, joint_names: Sequence[str], description: Mapping[str, Any] | None) -> dict[str, np.ndarray]:
        """The description's joint limits the scenario enables, in ``joint_names`` order."""
        wanted = {"position", "velocity", "torque", "input"} & set(self.enabled)
        if not wanted:
            return {}
        if description is None:
            raise ScenarioError(f"the scenario enables {', '.join(sorted(wanted))} limits of the robot description: "
                                "pass it (controller_params(names, build.description))", "constraints.enabled")
        joints = {lk["joint"]["name"]: lk["joint"] for lk in description["links"][1:]}
        out: dict[str, np.ndarray] = {}
        out["q_lo"] = np.array([float(joints[j]["limits"][0]) for j in joint_names])
        out["q_hi"] = np.array([float(joints[j]["limits"][1]) for j in joint_names])
        for key, name, cond in (("velocity_limit", "qd_max", "velocity"), ("effort_limit", "tau_max", "torque"),
                                ("input_limit", "v_max", "input")):
            vals = [joints[j].get(key) for j in joint_names]
            if any(v is not None for v in vals):
                out[name] = np.array([float(v) if v is not None else NO_LIMIT for v in vals])
            elif cond in wanted:
                raise ScenarioError(f"the robot description gives no joint a {key}; add {key} to its joints or "
                                    f"drop {cond} from the enabled conditions", "constraints.enabled")
        return out

    def run_kwargs(self, joint_names: Sequence[str], description: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Keyword arguments of :func:`~zmpguard.runtime.simulate_spatial.simulate_spatial` and
        :func:`~zmpguard.runtime.validate_spatial.validate_spatial` after ``(build, q_ref, duration, pushes)``
        (``description``: a build's, for the limits the scenario enables)."""
        return {"law": self.law, "dt": self.dt, "omega": self.omega, "margin": self.margin,
                "enabled": tuple(self.enabled), "f_min": self.f_min, "mu": self.mu, "mu_yaw": self.mu_yaw,
                "switching": self.switching, "params": self.controller_params(joint_names, description)}

    def to_dict(self) -> dict[str, Any]:
        """The YAML layout (loads back to an equal scenario)."""
        return {"name": self.name, "model": "spatial", "robot": self.robot, "description": self.description,
                "duration": self.duration, "dt": self.dt, "posture": dict(self.posture),
                "gains": {"omega": self.omega},
                "controller": {"law": self.law, "weights": dict(self.weights), "switching": self.switching,
                               "gamma": self.gamma,
                               **({"capture": {**dict(self.capture),
                                               **({"weights": dict(self.capture_weights)}
                                                  if self.capture_weights else {})}}
                                  if self.capture or self.capture_weights else {})},
                "constraints": {"margin": self.margin, **({"margin_ratio": self.margin_ratio} if self.margin_ratio else {}),
                                "enabled": list(self.enabled), "f_min": self.f_min,
                                "mu": self.mu, "mu_yaw": self.mu_yaw},
                "pushes": [p.to_dict() for p in self.pushes],
                **({"estimation": self.estimation.to_dict()} if self.estimation.enabled else {})}


#: how a bundled training scenario's name ends (the capture law's weights and the failure
#: criterion's margin are chosen on these only; studies and figures report the others)
TRAINING_SUFFIX = "_train"


def bundled_spatial_scenarios(robot: str | None = None, *, training: bool = False) -> list[str]:
    """Names of the 3-D scenarios shipped with zmpguard (those written for ``robot`` only, when
    given); the training scenarios (names ending in :data:`TRAINING_SUFFIX`) only if ``training``."""
    names = [nm for nm in fields.bundled_scenarios(SPATIAL) if training or not nm.endswith(TRAINING_SUFFIX)]
    if robot is None:
        return names
    return [nm for nm in names if read_scenario(nm, SPATIAL)[0].get("robot") == robot]


def is_spatial_scenario(source: "str | Path | Mapping[str, Any]") -> bool:
    """Whether ``source`` names a bundled 3-D scenario or holds ``model: spatial``
    (False for anything unreadable: the caller's loader reports it)."""
    try:
        return scenario_kind(source) == SPATIAL
    except ScenarioError:
        return False


def _num(v: Any, where: str, *, positive: bool = False, lo: float | None = None, hi: float | None = None,
         unit: str = "") -> float:
    return inputs.number(v, where, ScenarioError, positive=positive, lo=lo, hi=hi, unit=unit)


def _text(v: Any, where: str, limit: int = 10_000) -> str:
    return inputs.check_text(v, where, ScenarioError, limit)


def _choice(v: Any, choices: Sequence[str], where: str, what: str) -> str:
    if not isinstance(v, str) or v not in choices:
        extra = ""
        raise ScenarioError(f"unknown {what} {excerpt(v)}{extra}; choose one of {', '.join(choices)}", where)
    return v


def _mapping(v: Any, where: str, allowed: set[str] | None = None) -> Mapping[str, Any]:
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise ScenarioError(f"expected a mapping, found {excerpt(v)}", where)
    for k in v:
        if not isinstance(k, str):
            raise ScenarioError(f"keys must be names, found {excerpt(k)}", where)
    if allowed is not None:
        bad = sorted(set(v) - allowed)
        if bad:
            raise ScenarioError(f"unknown key(s) {', '.join(excerpt(k, 30) for k in bad[:5])}; allowed: "
                                f"{', '.join(sorted(allowed))}", where)
    return v


def _joint_values(v: Any, where: str, joints: Sequence[str] | None, *, lo: float, hi: float, positive: bool = False,
                  unit: str = "rad", written_for: str = "") -> dict[str, float]:
    m = _mapping(v, where)
    out = {}
    for k, val in m.items():
        if joints is not None and k not in joints:
            shown = ", ".join(joints[:6]) + (f" and {len(joints) - 6} more" if len(joints) > 6 else "")
            other = f" (the scenario is for {written_for})" if written_for else ""
            raise ScenarioError(f"unknown joint {excerpt(k)}{other}; this robot's joints: {shown}", where)
        out[k] = _num(val, f"{where}.{k}", positive=positive, lo=lo, hi=hi, unit=unit)
    return out


def load_spatial_scenario(source: "str | Path | Mapping[str, Any]", robot: Any = None) -> SpatialScenario:
    """Load and validate a 3-D scenario: a bundled name, a YAML path or a mapping.

    ``robot`` (a spatial description, a build or None) checks the posture's and the
    weights' joint names, the posture against the joint limits and the pushes'
    points against the robot's named points.

    Raises:
        ScenarioError: one line naming the field and what it accepts.
    """
    data, where = read_scenario(source, SPATIAL, str(getattr(robot, "robot", None) or getattr(robot, "name", "")))
    bad = sorted(str(k) for k in set(data) - _TOP)
    if bad:
        raise ScenarioError(f"unknown key(s) {', '.join(excerpt(k, 30) for k in bad[:5])}; allowed: "
                            f"{', '.join(sorted(_TOP))}", where)
    if "model" not in data:
        raise ScenarioError("missing: a 3-D scenario says 'model: spatial' (planar scenarios: runtime/scenarios)",
                            "model")
    model = data["model"]
    if model != "spatial":
        raise ScenarioError(f"expected 'spatial' for a 3-D scenario, found {excerpt(model)} (planar scenarios: "
                            "runtime/scenarios)", "model")
    joints, limits, points = _robot_facts(robot)
    name = (inputs.plain_stem(data["name"], "name", ScenarioError, "scenario name") if "name" in data
            else inputs.safe_stem(Path(where).stem if where != "scenario" else "scenario", "scenario"))
    rname = (inputs.plain_stem(data["robot"], "robot", ScenarioError, "robot name")
             if data.get("robot") not in (None, "") else "")
    desc = _text(data["description"], "description") if data.get("description") is not None else ""
    duration = _num(data.get("duration", 3.0), "duration", positive=True, hi=MAX_DURATION, unit="s")
    dt = _num(data.get("dt", 1e-3), "dt", positive=True, lo=MIN_DT, hi=1.0, unit="s")
    if duration / dt > MAX_STEPS:
        raise ScenarioError(f"duration / dt = {duration / dt:,.0f} steps; at most {MAX_STEPS:,}", "duration")
    if "posture" not in data:
        raise ScenarioError("missing: the posture to hold (joint -> rad; {} for all zero)", "posture")
    posture = _joint_values(data["posture"], "posture", joints, lo=-_MAX_ANGLE, hi=_MAX_ANGLE, written_for=rname)
    if limits is not None:
        for j, val in posture.items():
            lo, hi = limits[j]
            if not lo <= val <= hi:
                raise ScenarioError(f"{val:g} rad is outside the joint's limits [{lo:g}, {hi:g}]", f"posture.{j}")
    g = _mapping(data.get("gains"), "gains", {"omega"})
    omega = _num(g.get("omega", 7.0), "gains.omega", positive=True, hi=MAX_OMEGA, unit="rad/s")
    c = _mapping(data.get("controller"), "controller", _CTRL)
    law = _choice(c.get("law", "nearest"), SPATIAL_LAWS, "controller.law", "law")
    weights = _joint_values(c.get("weights"), "controller.weights", joints, lo=0.0, hi=MAX_GAIN, positive=True,
                            unit="")
    switching = _choice(c.get("switching", "predictive"), tuple(SWITCHING), "controller.switching", "switching")
    gamma = _num(c.get("gamma", 0.0), "controller.gamma", lo=0.0, hi=MAX_GAIN, unit="1/s")
    cap_raw = dict(_mapping(c.get("capture"), "controller.capture", set(CAPTURE_KEYS) | {"weights"}))
    capture_weights = _joint_values(cap_raw.pop("weights", None), "controller.capture.weights", joints, lo=0.0,
                                    hi=MAX_GAIN, positive=True, unit="")
    capture = {}
    for ck, cv in cap_raw.items():
        unit = {"lam": "1/s", "rate": "1/s", "fail_horizon": "s", "alpha": ""}.get(ck, "m")
        capture[ck] = _num(cv, f"controller.capture.{ck}", positive=ck == "lam",
                           lo=0.0 if ck in ("rate", "fail_horizon", "hold") else -MAX_GAIN, hi=MAX_GAIN, unit=unit)
    k = _mapping(data.get("constraints"), "constraints", _CONS)
    margin = _num(k.get("margin", 0.005), "constraints.margin", lo=0.0, hi=_MAX_LENGTH, unit="m")
    margin_ratio = _num(k.get("margin_ratio", 0.0), "constraints.margin_ratio", lo=0.0, hi=0.99, unit="")
    en_raw = k.get("enabled", ["contact", "friction"])
    if not isinstance(en_raw, list):
        raise ScenarioError(f"expected a list of conditions, found {excerpt(en_raw)}", "constraints.enabled")
    enabled = []
    for i, e in enumerate(en_raw):
        enabled.append(_choice(e, SPATIAL_CONDITIONS, f"constraints.enabled[{i}]", "condition"))
    if len(set(enabled)) != len(enabled):
        raise ScenarioError("a condition is listed twice", "constraints.enabled")
    f_min = _num(k.get("f_min", 10.0), "constraints.f_min", lo=0.0, hi=_MAX_FORCE, unit="N")
    mu = _num(k.get("mu", 0.8), "constraints.mu", positive=True, hi=1e3)
    mu_yaw = _num(k.get("mu_yaw", 0.05), "constraints.mu_yaw", positive=True, hi=_MAX_LENGTH, unit="m")
    pushes = parse_pushes(data.get("pushes"), dims=3, duration=duration, dt=dt, point_names=points)
    estimation = parse_estimation(data.get("estimation"), joints or ())
    ankle = _ankle(robot, strict=estimation.enabled and estimation.mass_uncertainty > 0)
    return SpatialScenario(ankle=ankle, name=name, robot=rname, posture=posture, duration=duration, dt=dt, estimation=estimation,
                           pushes=pushes, law=law, weights=weights,
                           switching=switching, gamma=gamma, omega=omega, margin=margin, margin_ratio=margin_ratio,
                           enabled=tuple(enabled),
                           f_min=f_min, mu=mu, mu_yaw=mu_yaw, description=desc, source=where,
                           joint_names=tuple(joints) if joints is not None else (), capture=capture,
                           capture_weights=capture_weights)


def _ankle(robot: Any, strict: bool) -> "tuple[tuple[float, float], tuple[float, float]] | None":
    """The robust margin's ankle axes of a spatial description or build (None: no robot, or another ankle,
    which ``strict`` refuses in one line)."""
    if robot is None:
        return None
    try:
        return ankle_axes(robot.description if hasattr(robot, "manifest") else robot.to_dict())
    except ScenarioError:
        if strict:
            raise
        return None


def _robot_facts(robot: Any) -> tuple[list[str] | None, dict[str, tuple[float, float]] | None, list[str] | None]:
    """Joint names, joint limits and point names of a spatial description or build."""
    if robot is None:
        return None, None, None
    if hasattr(robot, "manifest"):  # a Build
        links = robot.description["links"][1:]
        limits = {lk["joint"]["name"]: tuple(map(float, lk["joint"].get("limits", (-math.pi, math.pi))))
                  for lk in links}
        names = [nm for nm in robot.point_names if not nm.startswith("joint:")]
        return list(robot.joint_names), limits, names  # type: ignore[return-value]
    joints = list(robot.joint_names)
    return joints, dict(zip(joints, robot.limits)), list(robot.point_names())
