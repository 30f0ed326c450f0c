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
    actuators: motor           # motor (tau' + K tau = v; default) | rigid (torques are the input)
    gains: {omega: 7.0}        # triple pole at -omega (rigid: a double pole), or KP/KD/KA: scalars or per joint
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

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from zmpguard.runtime import inputs
from zmpguard.runtime.errors import ParameterError, ScenarioError
from zmpguard.runtime.setup.estimation import EstimationSettings, parse_estimation, robust_margin
from zmpguard.runtime.inputs import excerpt
from zmpguard.runtime.params import (
    ACTUATORS,
    LAWS,
    NO_LIMIT,
    SWITCHING,
    ControllerParams,
    double_pole_gains,
    triple_pole_gains,
)
from zmpguard.runtime.kinds import PLANAR, SPATIAL, kind_of
from zmpguard.runtime.setup import fields
from zmpguard.runtime.setup.fields import Push, parse_pushes, read_scenario, require_same_kind, scenario_kind
from zmpguard.runtime.setup.trajectory import PostureTrajectory, Segment

__all__ = ["Push", "ControllerSettings", "ConstraintSettings", "parse_constraints", "override_constraints", "Scenario",
           "load_scenario", "load_scenario_for", "scenario_kind", "scenario_actuators", "bundled_scenarios", "default_scenario",
           "LAW_CODES", "SWITCHING_CODES",
           "MAX_STEPS", "MAX_DURATION", "MIN_DT", "MAX_OMEGA", "MAX_GAIN"]

log = logging.getLogger(__name__)

#: the law and switching codes (one source: :mod:`zmpguard.runtime.params`, recorded in the build manifest)
LAW_CODES = LAWS
SWITCHING_CODES = SWITCHING

# Ranges a scenario accepts, and why:
#: number of controller steps (duration / dt). The whole-trajectory arrays hold
#: about 100 doubles per step for humanoid8 (state, log, desired, points), so 1e6
#: steps (1000 s at 1 kHz) is about 1 GB: the most one run should allocate. It is
#: checked before anything is allocated.
MAX_STEPS = 1_000_000
#: s; a day-long balance run is not a push-recovery scenario
MAX_DURATION = 1.0e4
#: s; below 1 microsecond the RK4 step is far finer than any motor model (K <= 1e6 1/s)
MIN_DT = 1.0e-6
#: rad/s; the triple pole at -omega gives KP = omega^3 <= 1e12, the largest gain accepted
MAX_OMEGA = 1.0e4
#: largest |KP|, |KD|, |KA| (1/s^3, 1/s^2, 1/s) and weight; beyond it the
#: controller's products overflow long before the robot moves
MAX_GAIN = 1.0e12
#: |ZMP bound| (m), as the robot descriptions' coordinates
_MAX_LENGTH = 1.0e3
#: |angle| of a posture (rad); joint limits are checked separately when known
_MAX_ANGLE = 100.0

_TOP = {"name", "description", "robot", "duration", "dt", "postures", "start", "trajectory",
        "gains", "controller", "bounds", "pushes", "constraints", "contact", "actuators", "estimation", "backup"}


@dataclass(frozen=True)
class ControllerSettings:
    """Run-time controller settings (see ``zmpguard.codegen.control``)."""

    law: str = "weighted"
    weights: Mapping[str, float] = field(default_factory=dict)
    switching: str = "predictive"
    gamma: float = 0.0
    sing_tol: float = 1e-12
    #: the capture-point condition of ``law: capture`` and the failure criterion
    #: (``lam``, ``rate`` 1/s; ``inset``, ``fail_margin`` m; see zmpguard.runtime.params.CAPTURE_DEFAULTS)
    capture: Mapping[str, float] = field(default_factory=dict)
    #: ``controller.capture.weights``: the diagonal of W under ``law: capture`` (joint -> weight, 1 where
    #: not named); empty: the law uses ``weights`` (those of law (17)) like ``weighted``
    capture_weights: Mapping[str, float] = field(default_factory=dict)


#: scenario key under ``controller.capture`` -> ControllerParams field
CAPTURE_KEYS: dict[str, str] = {"lam": "cp_lam", "rate": "cp_rate", "inset": "cp_inset", "alpha": "cp_alpha",
                                 "hold": "cp_hold", "fail_margin": "fail_margin",
                                 "fail_horizon": "fail_horizon"}


@dataclass(frozen=True)
class ConstraintSettings:
    """The scenario's ``constraints:`` block (see :func:`parse_constraints`).

    ``zmp_margin`` (m) shrinks the ZMP bounds on both sides; ``friction`` (mu)
    and ``min_normal_force`` (N) switch the friction and unilateral-contact
    conditions on when given; the four flags switch on the joint position,
    joint speed, motor torque and motor input limits (values from the robot
    description, position limits overridden per joint by ``limits``, rad);
    ``joint_limit_rate`` and ``velocity_limit_rate`` (1/s) are the rates of
    their invariance functions (:mod:`zmpguard.codegen.control`); ``zmp_moment``
    also holds the ZMP bounds as moment conditions, whose one-step prediction is
    exact in the jerk (the sampled-time guarantee when another condition asks for a
    large jerk)."""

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
    zmp_moment: bool = False

    @property
    def enabled(self) -> tuple[str, ...]:
        """The optional controller conditions this block switches on (``CONDITIONS`` names)."""
        on = {"contact": self.min_normal_force is not None, "friction": self.friction is not None,
              "position": self.joint_limits, "velocity": self.velocity_limits,
              "torque": self.torque_limits, "input": self.input_limits, "zmp_moment": self.zmp_moment}
        return tuple(k for k, v in on.items() if v)

    def to_dict(self) -> dict[str, Any]:
        """The block in the YAML layout (keys left out when off)."""
        d: dict[str, Any] = {"zmp_margin": self.zmp_margin, "joint_limits": self.joint_limits,
                             "velocity_limits": self.velocity_limits, "torque_limits": self.torque_limits,
                             "input_limits": self.input_limits, "joint_limit_rate": self.joint_limit_rate,
                             "velocity_limit_rate": self.velocity_limit_rate, "zmp_moment": self.zmp_moment}
        if self.friction is not None:
            d["friction"] = self.friction
        if self.min_normal_force is not None:
            d["min_normal_force"] = self.min_normal_force
        if self.limits:
            d["limits"] = {k: [v[0], v[1]] for k, v in self.limits.items()}
        return d


_CONSTRAINT_KEYS = {"zmp_margin", "friction", "min_normal_force", "joint_limits", "velocity_limits",
                    "torque_limits", "input_limits", "limits", "joint_limit_rate", "velocity_limit_rate", "zmp_moment"}


def parse_constraints(raw: Any, joints: Sequence[str]) -> ConstraintSettings:
    """Parse and check a scenario's ``constraints:`` block (every key optional).

    Errors name the key (``constraints.<key>``) and say what is expected."""
    if raw is None:
        return ConstraintSettings()
    raw = _mapping(raw, "constraints", "constraint settings")
    _unknown(raw, _CONSTRAINT_KEYS, "constraints")

    def flag(key: str) -> bool:
        v = raw.get(key, False)
        if not isinstance(v, bool):
            raise ScenarioError(f"expected true or false, found {excerpt(v)}", f"constraints.{key}")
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
    lim_raw = _mapping(raw.get("limits"), "constraints.limits", "joint name -> [lower, upper] (rad)")
    limits: dict[str, tuple[float, float]] = {}
    for k, v in lim_raw.items():
        if k not in joints:
            raise ScenarioError(f"unknown joint {excerpt(k)}; joints: {', '.join(joints)}", "constraints.limits")
        w = f"constraints.limits.{k}"
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ScenarioError("expected [lower, upper] in rad", w)
        lo, hi = _num(v[0], f"{w}[0]", bound=_MAX_ANGLE, unit="rad"), _num(v[1], f"{w}[1]", bound=_MAX_ANGLE, unit="rad")
        if not lo < hi:
            raise ScenarioError(f"lower limit {lo} >= upper limit {hi}", w)
        limits[str(k)] = (lo, hi)
    return ConstraintSettings(
        zmp_margin=margin, friction=mu, min_normal_force=fmin, joint_limits=flag("joint_limits"),
        velocity_limits=flag("velocity_limits"), torque_limits=flag("torque_limits"),
        input_limits=flag("input_limits"), limits=limits, zmp_moment=flag("zmp_moment"),
        joint_limit_rate=_num(raw.get("joint_limit_rate", 20.0), "constraints.joint_limit_rate", positive=True),
        velocity_limit_rate=_num(raw.get("velocity_limit_rate", 20.0), "constraints.velocity_limit_rate",
                                 positive=True))


#: ``--constraints`` keys: the condition switches and numbers of the ``constraints:`` block
_OVERRIDE_KEYS = ("zmp_margin", "friction", "min_normal_force", "joint_limits", "velocity_limits", "torque_limits",
                  "input_limits", "zmp_moment", "joint_limit_rate", "velocity_limit_rate")
_FLAGS = ("joint_limits", "velocity_limits", "torque_limits", "input_limits", "zmp_moment")
_ON, _OFF = ("on", "true", "yes", "1"), ("off", "false", "no", "0")


def override_constraints(c: ConstraintSettings, spec: str, joints: Sequence[str],
                         option: str = "--constraints") -> ConstraintSettings:
    """``c`` with the settings of ``spec`` (``KEY=VALUE[,KEY=VALUE...]``) replaced.

    Keys are those of the ``constraints:`` block except ``limits``: the four limit
    switches take ``on``/``off``; ``friction`` (mu) and ``min_normal_force`` (N) take a
    number, or ``off`` to drop the condition; ``zmp_margin`` (m) a number (``off``: 0);
    the two rates (1/s) a positive number. The result is checked as the block itself
    is (:func:`parse_constraints`); a bad item raises one :class:`ScenarioError`
    naming ``option`` and the item."""
    raw: dict[str, Any] = c.to_dict()
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        key, eq, val = (t.strip() for t in item.partition("="))
        if not eq or not val:
            raise ScenarioError(f"expected KEY=VALUE, found {excerpt(item)}", option)
        if key not in _OVERRIDE_KEYS:
            raise ScenarioError(f"unknown key {excerpt(key)}; keys: {', '.join(_OVERRIDE_KEYS)}", option)
        low = val.lower()
        if key in _FLAGS:
            if low not in _ON + _OFF:
                raise ScenarioError(f"{key}: expected on or off, found {excerpt(val)}", option)
            raw[key] = low in _ON
            continue
        if low in ("off", "none", "false", "no") and key in ("friction", "min_normal_force", "zmp_margin"):
            raw[key] = 0.0 if key == "zmp_margin" else None
            if raw[key] is None:
                raw.pop(key)
            continue
        try:
            raw[key] = float(val)
        except ValueError:
            what = "off or a number" if key in ("friction", "min_normal_force", "zmp_margin") else "a number"
            raise ScenarioError(f"{key}: expected {what}, found {excerpt(val)}", option) from None
    try:
        return parse_constraints(raw, joints)
    except ScenarioError as exc:
        raise ScenarioError(str(exc).replace("constraints.", ""), option) from None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario of a planar robot; joint-indexed arrays follow the robot's ``joint_names``."""

    #: the model kind (:mod:`zmpguard.runtime.kinds`)
    kind: ClassVar[str] = PLANAR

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
    #: what loading noticed but accepted (e.g. a blend that ends after the run)
    warnings: tuple[str, ...] = ()
    constraints: ConstraintSettings = field(default_factory=ConstraintSettings)
    #: sliding friction coefficient of the stance sole (``contact.friction``), used by zmpguard validate
    friction: float = 1.5
    #: ``motor`` (the motor model, eq. (2)) or ``rigid`` (the torques are the input; a rigid build).
    #: In rigid mode KP (1/s^2) and KD (1/s) are acceleration-form gains and KA is unused.
    actuators: str = "motor"
    #: ``gains.omega`` (rad/s) when the gains were given that way (None: explicit KP/KD/KA)
    omega: float | None = None
    #: the ``estimation:`` block (:mod:`zmpguard.runtime.setup.estimation`): the disturbance estimator, the
    #: measured wrench's fusion, the known delay and the robust margin (off: the model as described)
    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    #: the ``backup:`` block (:class:`zmpguard.runtime.setup.backup_settings.BackupSettings`; None: no backup)
    backup: Any = None

    @property
    def n_steps(self) -> int:
        """Number of controller steps."""
        return int(round(self.duration / self.dt))

    @property
    def admissible(self) -> tuple[float, float]:
        """The ZMP interval the controller keeps: the bounds shrunk by ``constraints.zmp_margin`` (m)."""
        m = self.constraints.zmp_margin
        return (self.bounds[0] + m, self.bounds[1] - m)

    def with_constraints(self, constraints: "ConstraintSettings | str") -> "Scenario":
        """The same scenario with another ``constraints:`` block, or with the
        ``KEY=VALUE,...`` overrides of :func:`override_constraints` applied to its own."""
        if isinstance(constraints, str):
            constraints = override_constraints(self.constraints, constraints, self.joint_names)
        return replace(self, constraints=constraints)

    @property
    def law(self) -> str:
        """The controller's law (``controller.law``; ``off``: nominal control only), as both kinds name it."""
        return self.controller.law

    @property
    def corrective_law(self) -> str:
        """The law to compare against nominal control: the scenario's, or
        ``weighted`` when the scenario turns invariance control off."""
        return self.controller.law if self.controller.law != "off" else "weighted"

    def with_law(self, law: str) -> "Scenario":
        """The same scenario with another corrective law (``off`` disables invariance control)."""
        _choice(law, LAW_CODES, "controller.law", "law")
        return replace(self, controller=replace(self.controller, law=law))

    def with_switching(self, switching: str) -> "Scenario":
        """The same scenario with another switching mode."""
        _choice(switching, SWITCHING_CODES, "controller.switching", "switching")
        return replace(self, controller=replace(self.controller, switching=switching))

    def with_actuators(self, actuators: str) -> "Scenario":
        """The same scenario for the other actuator mode (``motor`` or ``rigid``). The gains
        follow from ``gains.omega``: a triple pole (motor, jerk form) or a double pole
        (rigid, acceleration form); a scenario with explicit KP/KD/KA cannot switch."""
        if actuators not in ACTUATORS:
            raise ScenarioError(f"unknown actuators {excerpt(actuators)}; choose {' or '.join(ACTUATORS)}",
                                "actuators")
        if actuators == self.actuators:
            return self
        if self.omega is None:
            raise ScenarioError(f"the scenario gives explicit KP/KD/KA for {self.actuators} actuators, which do "
                                f"not carry over to {actuators}; give gains: {{omega: W}} or write "
                                f"actuators: {actuators} with its own gains", "gains")
        n = len(self.joint_names)
        KP, KD, KA = (double_pole_gains if actuators == "rigid" else triple_pole_gains)(self.omega, n)
        # the disturbance estimator is built for the motor model: a rigid scenario runs without it
        est = self.estimation if actuators == "motor" else EstimationSettings()
        return replace(self, actuators=actuators, KP=KP, KD=KD, KA=KA, estimation=est)

    def with_estimation(self, estimation: "EstimationSettings | Mapping[str, Any] | None") -> "Scenario":
        """The same scenario with another ``estimation:`` block (settings, or a mapping in the YAML
        layout, checked as the loader checks it; None: off)."""
        if not isinstance(estimation, EstimationSettings):
            estimation = parse_estimation(estimation, self.joint_names)
        return replace(self, estimation=estimation)

    def robust_margins(self, description: Mapping[str, Any] | None) -> tuple[float, float]:
        """``(m_heel, m_toe)`` (m): the tightening of the ZMP bounds that ``estimation.uncertainty.mass``
        asks for (:func:`zmpguard.runtime.setup.estimation.robust_margin`; 0 when off), for the robot
        ``description`` (a build's description dict)."""
        est = self.estimation
        if not est.enabled or est.mass_uncertainty <= 0:
            return 0.0, 0.0
        if description is None:
            raise ScenarioError("the robust margin needs the robot description: pass it "
                                "(scenario.params(build) or controller_params(build.description))",
                                "estimation.uncertainty")
        mu = self.constraints.friction if self.constraints.friction is not None else self.friction
        return robust_margin(description, est.mass_uncertainty, float(mu), self.admissible)

    def with_backup(self, backup: Any) -> "Scenario":
        """The same scenario with another ``backup:`` block (a ``BackupSettings``, a mapping such
        as ``{"strategy": "step"}``, or None for none)."""
        from zmpguard.runtime.setup.backup_settings import BackupSettings, parse_backup

        return replace(self, backup=backup if isinstance(backup, BackupSettings) or backup is None
                       else parse_backup(backup))

    def with_pushes(self, pushes: Sequence[Push]) -> "Scenario":
        """The same scenario with other pushes."""
        return replace(self, pushes=tuple(pushes))

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the YAML layout; ``load_scenario(sc.to_dict(), ...)`` gives it back."""
        j = self.joint_names

        def posture(q: np.ndarray) -> dict[str, float]:
            return {name: float(q[i]) for i, name in enumerate(j)}

        capture = dict(self.controller.capture) | ({"weights": dict(self.controller.capture_weights)}
                                                   if self.controller.capture_weights else {})
        return {
            "name": self.name, "description": self.description, "robot": self.robot,
            "duration": self.duration, "dt": self.dt,
            "start": posture(self.start),
            "trajectory": [{"posture": posture(seg.posture), "start": seg.start, "duration": seg.duration}
                           for seg in self.trajectory.segments],
            "gains": {"KP": posture(self.KP), "KD": posture(self.KD), "KA": posture(self.KA)},
            "controller": {"law": self.controller.law, "weights": dict(self.controller.weights),
                           "switching": self.controller.switching, "gamma": self.controller.gamma,
                           "sing_tol": self.controller.sing_tol}
                          | ({"capture": capture} if capture else {}),
            "bounds": [self.bounds[0], self.bounds[1]],
            "constraints": self.constraints.to_dict(),
            "pushes": [p.to_dict() for p in self.pushes],
            "contact": {"friction": self.friction},
        } | ({"actuators": self.actuators} if self.actuators != "motor" else {}) \
            | ({"backup": self.backup.to_dict()} if self.backup is not None else {}) \
            | ({"estimation": self.estimation.to_dict(j)} if self.estimation.enabled else {})

    def weights_vector(self) -> np.ndarray:
        """Diagonal of W in joint order (1 where not given): ``controller.capture.weights`` under
        ``law: capture`` when the scenario gives them, else ``controller.weights``."""
        c = self.controller
        w = c.capture_weights if c.law == "capture" and c.capture_weights else c.weights
        return np.array([float(w.get(j, 1.0)) for j in self.joint_names])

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
            for key, name, flag in (("velocity_limit", "qd_max", "velocity_limits"),
                                    ("effort_limit", "tau_max", "torque_limits"),
                                    ("input_limit", "v_max", "input_limits")):
                vals = [j.get(key) for j in joints]
                if any(v is not None for v in vals):  # joints without one are not limited
                    lim[name] = np.array([float(v) if v is not None else NO_LIMIT for v in vals])
                elif getattr(c, flag):
                    raise ScenarioError(f"the robot description gives no joint a {key}; add {key} to its "
                                        f"joints or set {flag}: false", f"constraints.{flag}")
        if c.limits:
            lo = np.array(lim.get("q_lo", np.full(n, -np.pi)), dtype=float)
            hi = np.array(lim.get("q_hi", np.full(n, np.pi)), dtype=float)
            for k, (a, b) in c.limits.items():
                i = self.joint_names.index(k)
                lo[i], hi[i] = a, b
            lim["q_lo"], lim["q_hi"] = lo, hi
        if description is None and (c.joint_limits or c.velocity_limits or c.torque_limits or c.input_limits) \
                and not (c.limits and set(c.limits) == set(self.joint_names)):
            raise ScenarioError("the scenario enables limits of the robot description: pass it "
                                "(scenario.params(build) or controller_params(build.description))",
                                "constraints")
        y_l, y_u = self.admissible
        m_heel, m_toe = self.robust_margins(description)
        y_l, y_u = y_l + m_heel, y_u - m_toe
        try:
            return ControllerParams(
                n=n, KP=self.KP, KD=self.KD, KA=self.KA, w=self.weights_vector(), y_l=y_l, y_u=y_u,
                law=self.controller.law, switching=self.controller.switching, dt=self.dt,
                gamma=self.controller.gamma, sing_tol=self.controller.sing_tol, enabled=c.enabled,
                f_min=c.min_normal_force or 0.0, mu=c.friction or 1.0, lam_q=c.joint_limit_rate,
                lam_v=c.velocity_limit_rate,
                # the criterion's ZMP part: off the real foot as the summary judges it (margin + ZMP_TOL)
                fail_zmp=(c.zmp_margin or 0.0) + 1e-4,
                **{CAPTURE_KEYS[k]: v for k, v in self.controller.capture.items()}, **lim)
        except ParameterError as exc:
            where = {"y_l": "constraints.zmp_margin", "qd_max": "constraints.velocity_limits",
                     "tau_max": "constraints.torque_limits", "v_max": "constraints.input_limits"}
            if exc.field == "y_l" and (m_heel or m_toe):
                raise ScenarioError(f"{exc} (the robust margin takes {m_heel * 1e3:.3g} mm at the heel, "
                                    f"{m_toe * 1e3:.3g} mm at the toe)", "estimation.uncertainty.mass") from None
            raise ScenarioError(str(exc), where.get(exc.field or "", None)) from None

    def params(self, layout: Any, description: Mapping[str, Any] | None = None) -> np.ndarray:
        """The controller parameter vector packed by a build's ``param`` layout.

        ``layout`` is the layout or the build itself (whose description then supplies the limits)."""
        if hasattr(layout, "param_layout"):
            if getattr(layout, "actuators", "motor") == "rigid" and self.controller.law == "capture":
                # the rigid controller has no capture-point row: refuse rather than run nearest
                raise ScenarioError("law capture is not built for rigid actuators; pass --law weighted, nearest, "
                                    "min-norm or off (or set controller.law), or use the motor model "
                                    "(--actuators motor)", "controller.law")
            description = description if description is not None else getattr(layout, "description", None)
            layout = layout.param_layout
        try:
            return self.controller_params(description).pack(layout)
        except ParameterError as exc:
            raise ScenarioError(str(exc)) from None


def bundled_scenarios() -> list[str]:
    """Names of the planar scenarios shipped with zmpguard (3-D ones:
    :func:`zmpguard.runtime.setup.scenario_spatial.bundled_spatial_scenarios`)."""
    return fields.bundled_scenarios(PLANAR)


def _num(v: Any, where: str, positive: bool = False, bound: float | None = None, unit: str = "") -> float:
    """A finite float (> 0 if ``positive``; ``|v| <= bound`` if given)."""
    return inputs.number(v, where, ScenarioError, positive=positive,
                         lo=None if bound is None else -bound, hi=bound, unit=unit)


def _text(v: Any, where: str, limit: int = 10_000) -> str:
    return inputs.check_text(v, where, ScenarioError, limit)


def _choice(v: Any, choices: Mapping[str, int], where: str, what: str) -> str:
    if not isinstance(v, str) or v not in choices:
        raise ScenarioError(f"unknown {what} {excerpt(v)}; choose one of {', '.join(choices)}", where)
    return v


def _mapping(v: Any, where: str, what: str) -> Mapping[str, Any]:
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise ScenarioError(f"expected a mapping ({what}), found {excerpt(v)}", where)
    for k in v:
        if not isinstance(k, str):
            raise ScenarioError(f"keys must be names, found {excerpt(k)}", where)
    return v


def _list(v: Any, where: str, what: str) -> list[Any]:
    if v is None:
        return []
    if not isinstance(v, list):
        raise ScenarioError(f"expected a list of {what}, found {excerpt(v)}", where)
    return v


def _unknown(keys: Any, allowed: set[str], where: str | None) -> None:
    bad = sorted(str(k) for k in set(keys) - allowed)
    if bad:
        shown = ", ".join(excerpt(k, 30) for k in bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
        raise ScenarioError(f"unknown key(s) {shown}; allowed: {', '.join(sorted(allowed))}", where)


def _posture(v: Any, joints: Sequence[str], where: str, bound: float = _MAX_ANGLE, unit: str = "rad",
             positive: bool = False) -> np.ndarray:
    if not isinstance(v, Mapping):
        raise ScenarioError(f"expected a mapping joint name -> value ({unit or 'gain'}), found {excerpt(v)}", where)
    out = np.zeros(len(joints))
    for k, val in v.items():
        if not isinstance(k, str) or k not in joints:
            raise ScenarioError(f"unknown joint {excerpt(k)}; joints: {', '.join(joints)}", where)
        out[list(joints).index(k)] = _num(val, f"{where}.{k}", positive=positive, bound=bound, unit=unit)
    return out


def _weights(v: Any, joints: Sequence[str], where: str) -> dict[str, float]:
    """A weights mapping (joint name -> weight > 0) as a weight for every joint (1 where not
    named); an absent or empty mapping gives an empty dict."""
    named = _mapping(v, where, "joint name -> weight")
    if not named:
        return {}
    w = _posture(named, joints, where, MAX_GAIN, "", positive=True)
    return {j: float(w[i]) if j in named else 1.0 for i, j in enumerate(joints)}


def _gain(v: Any, joints: Sequence[str], where: str) -> np.ndarray:
    if isinstance(v, Mapping):
        return _posture(v, joints, where, MAX_GAIN, "")
    return np.full(len(joints), _num(v, where, bound=MAX_GAIN))


def _check_limits(q: np.ndarray, joints: Sequence[str], limits: Sequence[tuple[float, float]] | None,
                  where: str) -> None:
    """Refuse a posture outside the joint limits, naming the joint (0 if left out)."""
    if limits is None:
        return
    for i, (lo, hi) in enumerate(limits):
        if not lo <= q[i] <= hi:
            raise ScenarioError(f"joint {joints[i]!r} at {q[i]:.6g} rad is outside its limits [{lo:g}, {hi:g}] rad"
                                + (" (a joint left out is 0)" if q[i] == 0 else ""), f"{where}.{joints[i]}")


def build_limits(build: Any) -> list[tuple[float, float]] | None:
    """Joint limits (rad) of a loaded build, from its typed ``limits`` or its description."""
    limits = getattr(build, "limits", None)
    if limits is not None:
        return [(float(a), float(b)) for a, b in limits]
    desc = getattr(build, "description", None) or {}
    try:
        return [(float(lk["joint"]["limits"][0]), float(lk["joint"]["limits"][1])) for lk in desc["links"][1:]]
    except (KeyError, TypeError, IndexError, ValueError):
        return None


def load_scenario_for(build: Any, source: Any) -> Any:
    """The scenario ``source`` (a bundled name, a YAML path, a mapping or a loaded scenario)
    checked against a robot of either kind: a loaded build, or for a 3-D robot also its
    description (so that a scenario is checked before anything is compiled).

    Planar: :func:`load_scenario` with the build's joints, points, support and joint limits.
    Spatial: :func:`zmpguard.runtime.setup.scenario_spatial.load_spatial_scenario` with the
    robot's joints, limits and points. A source of the other kind than the robot's is refused
    in one line (:class:`~zmpguard.runtime.errors.KindError`)."""
    kind = kind_of(build)
    name = str(getattr(build, "robot", None) or getattr(build, "name", ""))
    if hasattr(source, "kind"):
        require_same_kind(source, build)
        if kind == PLANAR:
            return source if tuple(source.joint_names) == tuple(build.joint_names) else \
                load_scenario_for(build, source.to_dict())
        source = source.to_dict()
    if kind == SPATIAL:
        from zmpguard.runtime.setup.scenario_spatial import load_spatial_scenario

        return load_spatial_scenario(source, build)
    return load_scenario(source, build.joint_names, build.point_names, tuple(build.support),
                         limits=build_limits(build), robot=name)


def load_scenario(
    source: "str | Path | Mapping[str, Any]",
    joint_names: Sequence[str],
    point_names: Sequence[str] = (),
    support: tuple[float, float] | None = None,
    limits: Sequence[tuple[float, float]] | None = None,
    robot: str = "",
) -> Scenario:
    """Parse and validate a scenario (bundled name, YAML path or dict) for a robot
    with these joints and named points; ``support`` (heel, toe; m) is the default
    ZMP bound and the interval the bounds must lie in; ``limits`` (rad, per joint),
    when given, bound every posture; ``robot`` names the robot in messages. A 3-D scenario
    is refused in one line (:class:`~zmpguard.runtime.errors.KindError`).

    Every problem raises :class:`ScenarioError` naming the key. A blend that ends
    after the scenario's duration is kept and warned about (logged, and listed in
    ``Scenario.warnings``).
    """
    data, where = read_scenario(source, PLANAR, robot)
    _unknown(data, _TOP, None)
    joints = tuple(joint_names)
    warnings: list[str] = []
    duration = _num(data.get("duration", 6.0), "duration", positive=True, bound=MAX_DURATION, unit="s")
    dt = _num(data.get("dt", 1e-3), "dt", positive=True, unit="s")
    if dt < MIN_DT:
        raise ScenarioError(f"dt {dt:g} s is below {MIN_DT:g} s; use a larger step", "dt")
    if dt > duration:
        raise ScenarioError(f"dt {dt} s exceeds the duration {duration} s", "dt")
    steps = duration / dt
    if steps > MAX_STEPS:
        raise ScenarioError(f"duration / dt = {steps:.3g} steps; at most {MAX_STEPS:,} per run "
                            "(raise dt or shorten the duration)", "dt")
    postures_raw = _mapping(data.get("postures"), "postures", "name -> posture")
    postures = {}
    for pname, p in postures_raw.items():
        key = pname if len(pname) <= 40 else pname[:37] + "..."
        postures[pname] = _posture(p, joints, f"postures.{key}")
        _check_limits(postures[pname], joints, limits, f"postures.{key}")

    def resolve(p: Any, w: str) -> np.ndarray:
        if isinstance(p, str):
            if p not in postures:
                raise ScenarioError(f"unknown posture {excerpt(p)}; defined: {', '.join(postures) or 'none'}", w)
            return postures[p]
        q = _posture(p, joints, w)
        _check_limits(q, joints, limits, w)
        return q

    start = resolve(data["start"], "start") if "start" in data else np.zeros(len(joints))
    if "start" not in data:
        _check_limits(start, joints, limits, "start")
    segs = []
    for k, seg in enumerate(_list(data.get("trajectory"), "trajectory", "blends")):
        w = f"trajectory[{k}]"
        if not isinstance(seg, Mapping) or "posture" not in seg:
            raise ScenarioError("each blend needs posture, start and duration", w)
        _unknown(seg, {"posture", "start", "duration"}, w)
        s0 = _num(seg.get("start", 0.0), f"{w}.start", bound=MAX_DURATION, unit="s")
        T = _num(seg.get("duration", 1.0), f"{w}.duration", positive=True, bound=MAX_DURATION, unit="s")
        if s0 < 0:
            raise ScenarioError(f"a blend cannot start before t = 0, found {s0:g} s", f"{w}.start")
        if s0 >= duration:
            raise ScenarioError(f"the blend starts at {s0:g} s, at or after the end of the run ({duration:g} s); "
                                "start it earlier or lengthen duration", f"{w}.start")
        if s0 + T > duration + 1e-12:
            msg = (f"{w}: the blend ends at {s0 + T:g} s, after the run ({duration:g} s); the robot stops "
                   "short of that posture")
            warnings.append(msg)
            log.warning("%s: %s", where, msg)
        segs.append(Segment(start=s0, duration=T, posture=resolve(seg["posture"], f"{w}.posture")))
    traj = PostureTrajectory(start, segs)

    actuators = data.get("actuators", "motor")
    if actuators not in ACTUATORS:
        raise ScenarioError(f"unknown actuators {excerpt(actuators)}; choose {' or '.join(ACTUATORS)}", "actuators")
    gains = _mapping(data.get("gains", {"omega": 7.0}), "gains", "omega, or KP/KD/KA")
    _unknown(gains, {"omega", "KP", "KD", "KA"}, "gains")
    om = None
    if "omega" in gains:
        if set(gains) - {"omega"}:
            raise ScenarioError("give either omega or KP/KD/KA, not both", "gains")
        om = _num(gains["omega"], "gains.omega", positive=True, bound=MAX_OMEGA, unit="rad/s")
        KP, KD, KA = (double_pole_gains if actuators == "rigid" else triple_pole_gains)(om, len(joints))
    else:
        missing = {"KP", "KD", "KA"} - set(gains)
        if missing:
            raise ScenarioError(f"missing {', '.join(sorted(missing))} (or give omega)", "gains")
        KP, KD, KA = (_gain(gains[k], joints, f"gains.{k}") for k in ("KP", "KD", "KA"))

    c = _mapping(data.get("controller"), "controller", "law, weights, switching, gamma, sing_tol, capture")
    _unknown(c, {"law", "weights", "switching", "gamma", "sing_tol", "capture"}, "controller")
    cap_raw = dict(_mapping(c.get("capture"), "controller.capture",
                            "lam, rate, inset, alpha, hold, weights, fail_margin, fail_horizon"))
    _unknown(cap_raw, set(CAPTURE_KEYS) | {"weights"}, "controller.capture")
    capture_weights = _weights(cap_raw.pop("weights", None), joints, "controller.capture.weights")
    capture = {}
    for k, v in cap_raw.items():
        capture[k] = _num(v, f"controller.capture.{k}", positive=k == "lam", bound=MAX_GAIN,
                          unit={"lam": "1/s", "rate": "1/s", "fail_horizon": "s", "alpha": ""}.get(k, "m"))
        if k in ("rate", "fail_horizon", "hold") and capture[k] < 0:
            raise ScenarioError(f"must be >= 0, found {capture[k]:g}", f"controller.capture.{k}")
    law = _choice(c.get("law", "weighted"), LAW_CODES, "controller.law", "law")
    switching = _choice(c.get("switching", "predictive"), SWITCHING_CODES, "controller.switching", "switching")
    settings = ControllerSettings(
        law=law, weights=_weights(c.get("weights"), joints, "controller.weights") or {j: 1.0 for j in joints},
        switching=switching, gamma=_num(c.get("gamma", 0.0), "controller.gamma", bound=MAX_GAIN, unit="1/s"),
        sing_tol=_num(c.get("sing_tol", 1e-12), "controller.sing_tol", positive=True, bound=1.0), capture=capture,
        capture_weights=capture_weights)
    if settings.gamma < 0:
        raise ScenarioError(f"the recovery gain must be >= 0 1/s, found {settings.gamma:g}", "controller.gamma")

    bounds_raw = data.get("bounds", list(support) if support is not None else None)
    if bounds_raw is None:
        raise ScenarioError("no ZMP bounds: give bounds [y_l, y_u] (m)", "bounds")
    if not isinstance(bounds_raw, (list, tuple)) or len(bounds_raw) != 2:
        raise ScenarioError(f"expected [y_l, y_u] (m), found {excerpt(bounds_raw)}", "bounds")
    bounds = (_num(bounds_raw[0], "bounds[0]", bound=_MAX_LENGTH, unit="m"),
              _num(bounds_raw[1], "bounds[1]", bound=_MAX_LENGTH, unit="m"))
    if not bounds[0] < bounds[1]:
        raise ScenarioError(f"lower bound {bounds[0]} >= upper bound {bounds[1]}", "bounds")
    if support is not None:
        heel, toe = float(support[0]), float(support[1])
        for i, (b, ok) in enumerate(((bounds[0], bounds[0] >= heel - 1e-12), (bounds[1], bounds[1] <= toe + 1e-12))):
            if not ok:
                raise ScenarioError(f"ZMP bound {b:g} m is outside the foot [{heel:g}, {toe:g}] m: the foot would "
                                    "tip before the controller acts; keep the bounds within the support",
                                    f"bounds[{i}]")

    pushes = parse_pushes(data.get("pushes"), dims=2, duration=duration, dt=dt, point_names=point_names)
    contact = data.get("contact", {}) or {}
    if not isinstance(contact, Mapping) or set(contact) - {"friction"}:
        raise ScenarioError("expected a mapping with friction (the sole's sliding friction coefficient)", "contact")
    friction = _num(contact.get("friction", 1.5), "contact.friction", positive=True)
    # the name becomes the stem of every file a run writes (<out>/<name>_invariance.npz, the
    # report, the GIF) and a figure title: a plain name, never a path or mathtext
    name = (inputs.plain_stem(data["name"], "name", ScenarioError, "scenario name") if "name" in data
            else inputs.safe_stem(Path(where).stem, "scenario"))
    robot = (inputs.plain_stem(data["robot"], "robot", ScenarioError, "robot name")
             if data.get("robot") not in (None, "") else "")
    description = _text(data["description"], "description") if data.get("description") is not None else ""
    return Scenario(
        friction=friction,
        name=name, robot=robot,
        duration=duration, dt=dt, start=start, trajectory=traj, KP=KP, KD=KD, KA=KA,
        controller=settings, bounds=bounds, pushes=pushes,
        joint_names=joints, description=description, warnings=tuple(warnings),
        constraints=parse_constraints(data.get("constraints"), joints), actuators=actuators, omega=om,
        estimation=_estimation(data.get("estimation"), joints, actuators),
        backup=_backup(data.get("backup"), actuators))


def _estimation(raw: Any, joints: Sequence[str], actuators: str) -> EstimationSettings:
    """The validated ``estimation:`` block; the estimator is built for the motor model."""
    est = parse_estimation(raw, joints)
    if est.enabled and actuators != "motor":
        raise ScenarioError("the disturbance estimator is built for the motor model; leave actuators out or "
                            "set estimation: {enabled: false}", "estimation")
    return est


def _backup(raw: Any, actuators: str) -> Any:
    """The validated ``backup:`` block (None without one); the backup is built for the motor model."""
    if raw is None:
        return None
    from zmpguard.runtime.setup.backup_settings import parse_backup

    if actuators != "motor":
        raise ScenarioError("the stepping backup is built for the motor model; leave actuators out", "backup")
    return parse_backup(raw)


def scenario_actuators(source: "str | Path | Mapping[str, Any]") -> str:
    """The ``actuators`` entry of a scenario (bundled name, YAML path or dict) without
    loading it for a robot: which build (motor or rigid) the scenario needs."""
    data, _where = read_scenario(source, None)
    mode = data.get("actuators", "motor") if isinstance(data, Mapping) else "motor"
    if mode not in ACTUATORS:
        raise ScenarioError(f"unknown actuators {excerpt(mode)}; choose {' or '.join(ACTUATORS)}", "actuators")
    return str(mode)


def default_scenario(robot: str) -> str:
    """The bundled scenario (planar or 3-D) written for a bundled robot (its ``robot:`` field),
    else raise."""
    from zmpguard.runtime.bundled import bundled_text

    for kind in (PLANAR, SPATIAL):
        for name in fields.bundled_scenarios(kind):
            data = inputs.load_yaml(bundled_text("zmpguard.runtime", fields.BUNDLED_FOLDERS[kind], name), name,
                                    ScenarioError)
            if isinstance(data, Mapping) and data.get("robot") == robot:
                return name
    every = fields.bundled_scenarios(PLANAR) + fields.bundled_scenarios(SPATIAL)
    raise ScenarioError(f"no bundled scenario for robot {excerpt(robot)} (bundled: {', '.join(every)}); "
                        f"write one with `zmpguard scenario init {excerpt(robot)} -o S.yaml` and pass its path")
