"""The scenario's ``estimation:`` block: the disturbance estimator's settings and the robust margin.

The estimator itself is generated C (:mod:`zmpguard.codegen.estimation`: the generalised-momentum
observer of the unmodelled joint torques, what they imply for the ground wrench, and the fusion
of a measured ground wrench); :class:`zmpguard.runtime.running.estimator.Estimator` runs it for
the :class:`~zmpguard.runtime.running.controller.Controller`. This module holds the settings and
their checks (:func:`parse_estimation`) and the robust ZMP margin (:func:`robust_margin`).

Scenario block (every key optional; ``estimation: {}`` or ``enabled: true`` switches it on with
the defaults)::

    estimation:
      enabled: true
      observer_gain: 20        # 1/s, K_O: the estimate follows the disturbance as K_O / (s + K_O)
      impulse_speed: 0.05      # m/s: a step whose unexplained momentum change is worth more is an impulse
      impulse_hold: 0.1        # s: after an impulse the estimate is held this long (then until the ZMP is clear)
      learn_inside: 0.005      # m: "clear" means this far inside the controller's ZMP bounds
      wrench_gain: 20          # 1/s, K_W: fusion of a measured ground wrench (Controller.step(wrench=...))
      wrench_jump: 0.1         # a measured wrench whose error jumps by more than this share of the weight is not fused
      source: links            # links | joints: where the unmodelled torques act (the ground moment)
      delay: 0                 # steps: the measurements are this old when the controller gets them
      uncertainty: {mass: 0.0} # relative bound on the total mass error: the robust ZMP margin

**Known delay.** With ``delay`` = D steps the measurements (q, q', wrench) that arrive at step k
are those of step k - D. The estimator runs on them (with the torques applied then, which the
controller keeps), and the state is predicted D steps forward through the model with the
estimate, ``M q'' + n = tau + d_hat``, and the motor inputs already sent (the compiled RK4 plant
step), before the controller decides. The motor state needs no prediction: the controller
integrates it itself.

**Robust margin** (``uncertainty.mass`` = eps). The ground moment about the joints on the stance
foot is the torque their actuators apply (:mod:`zmpguard.codegen.estimation`), whatever the links'
masses; the force is the model's. If the real mass is ``(1 + e) m`` with ``|e| <= eps`` and the
motion quasi-static (link accelerations small against g: the ground force scales with the mass),
the ZMP of a joint at ``(x_a, z_a)`` on the foot, ``r = x_a - (n_a + z_a f_x) / f_z``, is in truth

    r_true = r + rho e / (1 + e),        rho = x_a - r - z_a f_x / f_z = n_a / f_z.

For the real ZMP to stay inside the scenario's interval ``[y_l, y_u]`` (its bounds shrunk by
``constraints.zmp_margin``), the controller holds its ``r`` at a tightened bound ``y_l + m_l``; with
``|f_x| <= mu f_z`` the worst case ``e = -eps`` gives ``r_true >= y_l`` for every such e exactly when
``m_l >= eps (x_a - y_l - m_l + z_a mu) / (1 - eps)``, i.e. ``m_l = eps (x_a - y_l + z_a mu)``; at the
toe likewise. So the bounds are tightened by

    m_l = eps (x_a - y_l + z_a mu),        m_u = eps (y_u - x_a + z_a mu)

(the largest over the joints on the foot), with ``mu`` the friction condition's coefficient when
it is on, else the sole's ``contact.friction``. Errors of the links' centres of mass do not enter
the quasi-static ZMP at all: with the moment taken from the applied torque, ``r`` is the true
CoM's ground projection at rest. They enter only through the dynamic terms, which a measured
wrench removes.

**Robust margin of a 3-D sole** (:func:`robust_edge_margins`). A two-axis ankle (a joint on the sole and one
on its light intermediate link, :func:`zmpguard.codegen.spatial.transmitting_joints`) makes the ground moment
about both axes the applied torques'. With the roll axis along the sole's x through ``a_r`` and the pitch
axis along y through ``a_p`` (sole frame, the ground at z = 0), the moment balance about each axis gives the ZMP

    p_x = a_p,x - (tau_p + a_p,z f_x) / f_z,        p_y = a_r,y + (tau_r - a_r,z f_y) / f_z,

so with the torques exact and the force ``(1 + e)`` times the model's (quasi-static), ``p_true - p = rho e / (1 + e)``
with ``rho = a - p - Z f_xy / f_z``, ``a = (a_p,x, a_r,y)``, ``Z = diag(a_p,z, a_r,z)``: the planar case per axis.
For edge ``i`` (outward normal ``n``, offset ``d``: ``n^T p <= d``) and ``|f_x|, |f_y| <= mu f_z`` (the friction
pyramid), the worst cases ``e = -eps`` and ``e = +eps`` hold the real ZMP inside exactly when the controller keeps
``n^T p <= d - m`` with

    m = eps (max(d - n^T a, n^T a - d) + mu (|n_x| a_p,z + |n_y| a_r,z))

(planar: ``m_l = eps (x_a - y_l + z_a mu)``). The pitch axis turns with the roll angle; the margin takes the axes
at q = 0, and the intermediate link's own inertial terms stay the model's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.runtime import inputs
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.inputs import excerpt
from zmpguard.runtime.params import ESTIMATOR_MAX_DELAY

__all__ = ["EstimationSettings", "parse_estimation", "robust_margin", "root_joints", "ESTIMATION_DEFAULTS",
           "SOURCES", "MAX_DELAY", "MOTOR_RANGE", "ankle_axes",
           "robust_edge_margins"]

#: where the estimated torques act: ``links`` (the links' inertial parameters: the ground moment about
#: the root joints is the applied torque) or ``joints`` (torques in the joints: transmitted like the actuator's)
SOURCES = ("links", "joints")
#: the largest known delay (steps) the controller predicts over (its history is this long)
MAX_DELAY = ESTIMATOR_MAX_DELAY
#: defaults of the block's keys (see the module docstring)
ESTIMATION_DEFAULTS: dict[str, Any] = {"observer_gain": 20.0, "impulse_speed": 0.05, "impulse_hold": 0.1,
                                       "wrench_jump": 0.1,
                                       "learn_inside": 0.005,
                                       "wrench_gain": 20.0, "motor_gain": 10.0, "motor_floor": 0.1,
                                       "source": "links", "delay": 0, "uncertainty": {"mass": 0.0}}
_KEYS = {"enabled", "observer_gain", "impulse_speed", "impulse_hold", "learn_inside", "wrench_gain", "wrench_jump",
         "motor_gain", "motor_floor", "source", "delay", "uncertainty"}
#: the identified motor constants stay within this range relative to the description's K
MOTOR_RANGE = (0.5, 2.0)


@dataclass(frozen=True)
class EstimationSettings:
    """The scenario's ``estimation:`` block (module docstring). ``enabled`` False: the controller
    runs on the model as described, exactly as without the block (bit for bit).

    Attributes: ``observer_gain`` K_O (1/s, >= 0; 0: no joint-torque estimate), ``impulse_speed``
    (m/s, > 0), ``wrench_gain`` K_W (1/s, >= 0), ``motor_gain`` K_M (1/s, > 0: the motor constants'
    identification averages over about 1/K_M s; used only when the controller is given the measured motor
    torques), ``motor_floor`` (N m, > 0: a torque far below it teaches the identification little),
    ``source`` (:data:`SOURCES`), ``delay`` (control steps, 0 to :data:`MAX_DELAY`), ``mass_uncertainty``
    (relative, in [0, 0.5))."""

    enabled: bool = False
    observer_gain: float = ESTIMATION_DEFAULTS["observer_gain"]
    impulse_speed: float = ESTIMATION_DEFAULTS["impulse_speed"]
    impulse_hold: float = ESTIMATION_DEFAULTS["impulse_hold"]
    learn_inside: float = ESTIMATION_DEFAULTS["learn_inside"]
    wrench_jump: float = ESTIMATION_DEFAULTS["wrench_jump"]
    wrench_gain: float = ESTIMATION_DEFAULTS["wrench_gain"]
    motor_gain: float = ESTIMATION_DEFAULTS["motor_gain"]
    motor_floor: float = ESTIMATION_DEFAULTS["motor_floor"]
    source: str = "links"
    delay: int = 0
    mass_uncertainty: float = 0.0

    def to_dict(self, joints: Sequence[str] | None = None) -> dict[str, Any]:
        """The block in the YAML layout."""
        return {"enabled": self.enabled, "observer_gain": self.observer_gain, "impulse_speed": self.impulse_speed,
                "impulse_hold": self.impulse_hold, "learn_inside": self.learn_inside, "wrench_jump": self.wrench_jump,
                "wrench_gain": self.wrench_gain, "motor_gain": self.motor_gain, "motor_floor": self.motor_floor,
                "source": self.source, "delay": self.delay,
                "uncertainty": {"mass": self.mass_uncertainty}}


def _num(v: Any, where: str, lo: float | None = None, hi: float | None = None, unit: str = "",
         positive: bool = False) -> float:
    return inputs.number(v, where, ScenarioError, positive=positive, lo=lo, hi=hi, unit=unit)


def parse_estimation(raw: Any, joints: Sequence[str]) -> EstimationSettings:
    """Parse and check a scenario's ``estimation:`` block (absent or ``null``: off; a mapping: on
    unless ``enabled: false``). Errors name the key (``estimation.<key>``) and say what is expected."""
    if raw is None:
        return EstimationSettings()
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"expected a mapping (observer_gain, impulse_speed, wrench_gain, source, delay, "
                            f"uncertainty, enabled), found {excerpt(raw)}", "estimation")
    bad = sorted(str(k) for k in set(raw) - _KEYS)
    if bad:
        raise ScenarioError(f"unknown key(s) {', '.join(excerpt(k, 30) for k in bad[:5])}; allowed: "
                            f"{', '.join(sorted(_KEYS))}", "estimation")
    on = raw.get("enabled", True)
    if not isinstance(on, bool):
        raise ScenarioError(f"expected true or false, found {excerpt(on)}", "estimation.enabled")
    gain = _num(raw.get("observer_gain", ESTIMATION_DEFAULTS["observer_gain"]), "estimation.observer_gain",
                lo=0.0, hi=1e6, unit="1/s")
    wgain = _num(raw.get("wrench_gain", ESTIMATION_DEFAULTS["wrench_gain"]), "estimation.wrench_gain",
                 lo=0.0, hi=1e6, unit="1/s")
    mgain = _num(raw.get("motor_gain", ESTIMATION_DEFAULTS["motor_gain"]), "estimation.motor_gain",
                 hi=1e6, unit="1/s", positive=True)
    mfloor = _num(raw.get("motor_floor", ESTIMATION_DEFAULTS["motor_floor"]), "estimation.motor_floor",
                  hi=1e6, unit="N m", positive=True)
    vimp = _num(raw.get("impulse_speed", ESTIMATION_DEFAULTS["impulse_speed"]), "estimation.impulse_speed",
                hi=1e3, unit="m/s", positive=True)
    wjump = _num(raw.get("wrench_jump", ESTIMATION_DEFAULTS["wrench_jump"]), "estimation.wrench_jump",
                 hi=1e3, positive=True)
    inside = _num(raw.get("learn_inside", ESTIMATION_DEFAULTS["learn_inside"]), "estimation.learn_inside",
                  lo=0.0, hi=1e3, unit="m")
    vhold = _num(raw.get("impulse_hold", ESTIMATION_DEFAULTS["impulse_hold"]), "estimation.impulse_hold",
                 lo=0.0, hi=10.0, unit="s")
    source = raw.get("source", "links")
    if source not in SOURCES:
        raise ScenarioError(f"unknown source {excerpt(source)}; choose links (the links' masses, CoMs, inertias: "
                            f"the ground moment is the applied torque) or joints (torques in the joints)",
                            "estimation.source")
    delay = raw.get("delay", 0)
    if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= MAX_DELAY:
        raise ScenarioError(f"expected a whole number of control steps in [0, {MAX_DELAY}], found {excerpt(delay)}",
                            "estimation.delay")
    unc = raw.get("uncertainty") or {}
    if not isinstance(unc, Mapping) or set(unc) - {"mass"}:
        raise ScenarioError(f"expected {{mass: EPS}} (the relative bound on the total mass error), found "
                            f"{excerpt(unc)}", "estimation.uncertainty")
    eps = _num(unc.get("mass", 0.0), "estimation.uncertainty.mass", lo=0.0, hi=0.5)
    if eps >= 0.5:
        raise ScenarioError(f"must be below 0.5 (a relative mass error), found {eps:g}", "estimation.uncertainty.mass")
    return EstimationSettings(enabled=on, observer_gain=gain, impulse_speed=vimp, impulse_hold=vhold, learn_inside=inside, wrench_jump=wjump,
                              wrench_gain=wgain, motor_gain=mgain, motor_floor=mfloor,
                              source=str(source), delay=int(delay), mass_uncertainty=eps)


def root_joints(description: Mapping[str, Any]) -> list[tuple[float, float]]:
    """The origins ``(x, z)`` (m, foot frame) of the joints that sit on the root link (the stance foot)."""
    links = list(description["links"])
    root = str(links[0]["name"])
    return [(float(lk["joint"]["origin"][0]), float(lk["joint"]["origin"][1]))
            for lk in links[1:] if str(lk["parent"]) == root]


def robust_margin(description: Mapping[str, Any], eps: float, mu: float,
                  interval: tuple[float, float] | None = None) -> tuple[float, float]:
    """``(m_l, m_u)`` (m): the tightening of the ZMP interval ``[y_l, y_u]`` (default the support) that keeps
    the real ZMP inside it under a relative mass error up to ``eps`` (module docstring):
    ``eps (x_a - y_l + z_a mu)`` and ``eps (y_u - x_a + z_a mu)``, the largest over the joints on the foot
    (0 where a joint lies beyond that side)."""
    if eps <= 0:
        return 0.0, 0.0
    y_l, y_u = (float(s) for s in (interval if interval is not None else description["support"]))
    js = root_joints(description)
    if not js:
        return 0.0, 0.0
    m_l = max(eps * (x - y_l + abs(z) * mu) for x, z in js)
    m_u = max(eps * (y_u - x + abs(z) * mu) for x, z in js)
    return max(m_l, 0.0), max(m_u, 0.0)


def ankle_axes(description: Mapping[str, Any]) -> tuple[tuple[float, float], tuple[float, float]]:
    """A 3-D description's two-axis ankle (module docstring): ``(a, z)`` with ``a = (a_p,x, a_r,y)`` (m, sole
    frame) the pitch axis' x and the roll axis' y, ``z = (a_p,z, a_r,z)`` their heights above the sole, at q = 0.

    Raises:
        ScenarioError: the sole does not carry exactly one joint with one joint on its link whose axes are the
            sole's x and y (in either order).
    """
    from zmpguard.codegen.spatial_description import rpy_matrix  # numpy only, no casadi

    links = list(description["links"])
    root = str(links[0]["name"])
    on_root = [lk for lk in links[1:] if str(lk["parent"]) == root]
    kids = [lk for lk in links if on_root and str(lk.get("parent")) == str(on_root[0]["name"])]
    if len(on_root) != 1 or len(kids) != 1:
        raise ScenarioError("the robust margin of a 3-D robot needs a two-axis ankle: one joint on the sole and one "
                            "joint on its link; this robot has another structure, leave uncertainty.mass out",
                            "estimation.uncertainty.mass")
    j1, j2 = on_root[0]["joint"], kids[0]["joint"]
    R1 = rpy_matrix(j1.get("rpy", (0.0, 0.0, 0.0)))
    p1 = np.asarray(j1["origin"], float)
    u1 = R1 @ np.asarray(j1["axis"], float)
    p2 = p1 + R1 @ np.asarray(j2["origin"], float)
    u2 = R1 @ rpy_matrix(j2.get("rpy", (0.0, 0.0, 0.0))) @ np.asarray(j2["axis"], float)
    roll = pitch = None
    for p, u in ((p1, u1), (p2, u2)):
        u = u / np.linalg.norm(u)
        if abs(u[0]) > 1.0 - 1e-9:
            roll = p
        elif abs(u[1]) > 1.0 - 1e-9:
            pitch = p
    if roll is None or pitch is None:
        raise ScenarioError("the robust margin of a 3-D robot needs the ankle's axes along the sole's x and y (roll "
                            "and pitch); this ankle's are not, leave uncertainty.mass out", "estimation.uncertainty.mass")
    return (float(pitch[0]), float(roll[1])), (float(pitch[2]), float(roll[2]))


def robust_edge_margins(axes: tuple[tuple[float, float], tuple[float, float]], edges: np.ndarray,
                        offsets: np.ndarray, eps: float, mu: float) -> np.ndarray:
    """Per-edge tightening (m) of a 3-D admissible polygon ``n_i^T p <= d_i`` (``edges`` (V, 2) unit outward
    normals, ``offsets`` (V,) the ``d_i``, sole frame) that keeps the real ZMP inside it under a relative mass
    error up to ``eps``, with the friction pyramid's ``mu`` (module docstring), for the ankle ``axes``
    (:func:`ankle_axes`); 0 when ``eps`` is 0."""
    E, d = np.asarray(edges, float).reshape(-1, 2), np.asarray(offsets, float).ravel()
    if eps <= 0:
        return np.zeros(len(d))
    (ax, ay), (zx, zy) = axes
    s = E @ np.array([ax, ay])
    return eps * (np.abs(d - s) + mu * (np.abs(E[:, 0]) * zx + np.abs(E[:, 1]) * zy))
