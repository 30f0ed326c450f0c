"""The scenario's ``estimation:`` block and the run-time side of the disturbance estimator.

The estimator itself is generated C (:mod:`zmpguard.codegen.estimation`: the generalised-momentum
observer of the unmodelled joint torques, what they imply for the ground wrench, and the fusion
of a measured ground wrench). This module holds what the runtime needs around it, without
CasADi: the settings and their checks (:func:`parse_estimation`), the robust ZMP margin
(:func:`robust_margin`) and :class:`Estimator`, the compiled estimator with its state, the
history a known delay needs and the prediction over that delay, as
:class:`~zmpguard.runtime.controller.Controller` uses it.

Scenario block (every key optional; ``estimation: {}`` or ``enabled: true`` switches it on with
the defaults)::

    estimation:
      enabled: true
      observer_gain: 20        # 1/s, K_O: the estimate follows the disturbance as K_O / (s + K_O)
      impulse_speed: 0.02      # m/s: a step whose unexplained momentum change is worth more is an impulse
      wrench_gain: 200         # 1/s, K_W: fusion of a measured ground wrench (Controller.step(wrench=...))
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

The controller's ``r`` at the lower bound ``y`` with ``|f_x| <= mu f_z`` then keeps ``r_true >=
heel`` for every such e exactly when ``y >= heel + eps (x_a - heel + z_a mu)``; at the toe
likewise. So the bounds are tightened by

    m_heel = eps (x_a - heel + z_a mu),        m_toe = eps (toe - x_a + z_a mu)

(the largest over the joints on the foot), with ``mu`` the friction condition's coefficient when
it is on, else the sole's ``contact.friction``. Errors of the links' centres of mass do not enter
the quasi-static ZMP at all: with the moment taken from the applied torque, ``r`` is the true
CoM's ground projection at rest. They enter only through the dynamic terms, which a measured
wrench removes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.runtime import inputs
from zmpguard.runtime.errors import ScenarioError, SimulationError
from zmpguard.runtime.inputs import excerpt
from zmpguard.runtime.params import estimator_param_layout, estimator_state_layout, layout_size, offsets

__all__ = ["EstimationSettings", "parse_estimation", "robust_margin", "Estimator", "ESTIMATION_DEFAULTS",
           "SOURCES", "MAX_DELAY"]

#: where the estimated torques act: ``links`` (the links' inertial parameters: the ground moment about
#: the root joints is the applied torque) or ``joints`` (torques in the joints: transmitted like the actuator's)
SOURCES = ("links", "joints")
#: the largest known delay (steps) the controller predicts over (its history is this long)
MAX_DELAY = 1000
#: defaults of the block's keys (see the module docstring)
ESTIMATION_DEFAULTS: dict[str, Any] = {"observer_gain": 20.0, "impulse_speed": 0.05, "impulse_hold": 0.03,
                                       "learn_inside": 0.005,
                                       "wrench_gain": 20.0,
                                       "source": "links", "delay": 0, "uncertainty": {"mass": 0.0}}
_KEYS = {"enabled", "observer_gain", "impulse_speed", "impulse_hold", "learn_inside", "wrench_gain", "source", "delay",
         "uncertainty"}


@dataclass(frozen=True)
class EstimationSettings:
    """The scenario's ``estimation:`` block (module docstring). ``enabled`` False: the controller
    runs on the model as described, exactly as without the block (bit for bit).

    Attributes: ``observer_gain`` K_O (1/s, >= 0; 0: no joint-torque estimate), ``impulse_speed``
    (m/s, > 0), ``wrench_gain`` K_W (1/s, >= 0), ``source`` (:data:`SOURCES`), ``delay``
    (control steps, 0 to :data:`MAX_DELAY`), ``mass_uncertainty`` (relative, in [0, 0.5))."""

    enabled: bool = False
    observer_gain: float = ESTIMATION_DEFAULTS["observer_gain"]
    impulse_speed: float = ESTIMATION_DEFAULTS["impulse_speed"]
    impulse_hold: float = ESTIMATION_DEFAULTS["impulse_hold"]
    learn_inside: float = ESTIMATION_DEFAULTS["learn_inside"]
    wrench_gain: float = ESTIMATION_DEFAULTS["wrench_gain"]
    source: str = "links"
    delay: int = 0
    mass_uncertainty: float = 0.0

    def to_dict(self, joints: Sequence[str] | None = None) -> dict[str, Any]:
        """The block in the YAML layout."""
        return {"enabled": self.enabled, "observer_gain": self.observer_gain, "impulse_speed": self.impulse_speed,
                "impulse_hold": self.impulse_hold, "learn_inside": self.learn_inside,
                "wrench_gain": self.wrench_gain, "source": self.source, "delay": self.delay,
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
    vimp = _num(raw.get("impulse_speed", ESTIMATION_DEFAULTS["impulse_speed"]), "estimation.impulse_speed",
                hi=1e3, unit="m/s", positive=True)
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
    return EstimationSettings(enabled=on, observer_gain=gain, impulse_speed=vimp, impulse_hold=vhold, learn_inside=inside,
                              wrench_gain=wgain,
                              source=str(source), delay=int(delay), mass_uncertainty=eps)


def root_joints(description: Mapping[str, Any]) -> list[tuple[float, float]]:
    """The origins ``(x, z)`` (m, foot frame) of the joints that sit on the root link (the stance foot)."""
    links = list(description["links"])
    root = str(links[0]["name"])
    return [(float(lk["joint"]["origin"][0]), float(lk["joint"]["origin"][1]))
            for lk in links[1:] if str(lk["parent"]) == root]


def robust_margin(description: Mapping[str, Any], eps: float, mu: float,
                  support: tuple[float, float] | None = None) -> tuple[float, float]:
    """``(m_heel, m_toe)`` (m): the tightening of the ZMP bounds that keeps the real ZMP on the foot
    under a relative mass error up to ``eps`` (module docstring): ``eps (x_a - heel + z_a mu)`` and
    ``eps (toe - x_a + z_a mu)``, the largest over the joints on the foot."""
    if eps <= 0:
        return 0.0, 0.0
    heel, toe = (float(s) for s in (support if support is not None else description["support"]))
    js = root_joints(description)
    if not js:
        return 0.0, 0.0
    m_l = max(eps * (x - heel + abs(z) * mu) for x, z in js)
    m_u = max(eps * (toe - x + abs(z) * mu) for x, z in js)
    return max(m_l, 0.0), max(m_u, 0.0)


@dataclass
class _History:
    """The last ``size`` control steps' motor states (at the sample), inputs and mean torques."""

    tau: np.ndarray
    v: np.ndarray
    tau_bar: np.ndarray
    k0: int = 0  # the step index of row 0 of the ring

    def row(self, k: int) -> int:
        return k % len(self.tau)


class Estimator:
    """The compiled disturbance estimator of a build, with its state, and the prediction over a
    known delay (module docstring). Used by :class:`~zmpguard.runtime.controller.Controller`; one
    bound call of the generated ``estimator`` per step, plus ``delay`` calls of the plant step.

    Args:
        build: a loaded build with an ``estimator`` function (motor-model planar builds).
        settings: the scenario's :class:`EstimationSettings` (``enabled``).
        dt: the control period (s).
    """

    def __init__(self, build: Any, settings: EstimationSettings, dt: float) -> None:
        if "estimator" not in getattr(build, "function_names", []):
            raise SimulationError("this build has no disturbance estimator (it is built for motor-model planar "
                                  "robots); regenerate it with this version of zmpguard, or turn estimation off")
        n = build.n
        self.n = n
        self.settings = settings
        self.dt = float(dt)
        self.delay = int(settings.delay)
        e_lay, s_lay = estimator_param_layout(n), estimator_state_layout(n)
        self._eo, self._so = offsets(e_lay), offsets(s_lay)
        self.ep = np.zeros(layout_size(e_lay))
        self._set("alpha", -math.expm1(-settings.observer_gain * self.dt))
        self._set("v_impulse", settings.impulse_speed)
        self._set("hold_steps", float(round(settings.impulse_hold / self.dt)))
        self._set("alpha_w", -math.expm1(-settings.wrench_gain * self.dt))
        self._set("root", 1.0 if settings.source == "links" else 0.0)
        self._set("dt", self.dt)
        self.state = np.zeros(layout_size(s_lay))
        self._state_next = np.zeros(layout_size(s_lay))  # the call's output (never aliases an input)
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.tau = np.zeros(n)
        self.tau_bar = np.zeros(n)
        self.wrench = np.zeros(3)
        self.w_model = np.zeros(3)
        self.raw = np.zeros(n)
        self.w_off = np.zeros(3)
        self.v_jump = np.zeros(1)
        f = build.function("estimator")
        self._call = f.bind(self.q, self.qd, self.tau, self.tau_bar, self.wrench, self.state, self.ep,
                            outputs=[self._state_next, self.w_model, self.raw, self.w_off, self.v_jump])
        size = self.delay + 2
        self.hist = _History(np.zeros((size, n)), np.zeros((size, n)), np.zeros((size, n)))
        self._plant = build.function("plant_step") if self.delay else None
        self.K = None

    def _set(self, name: str, value: Any) -> None:
        o, k = self._eo[name]
        self.ep[o:o + k] = value

    @property
    def d_hat(self) -> np.ndarray:
        """The estimated unmodelled joint torques (N m)."""
        o, k = self._so["d"]
        return self.state[o:o + k]

    @property
    def e_w(self) -> np.ndarray:
        """The estimated error of the model's ground wrench ``(n_y, f_x, f_z)`` (from a measured wrench)."""
        o, k = self._so["e_w"]
        return self.state[o:o + k]

    def reset(self, tau0: np.ndarray, K: np.ndarray) -> None:
        """Forget everything: the estimate 0, the history of the steps before the start at rest with the
        motor state ``tau0`` (N m) held (``v = K tau0``)."""
        self.state[:] = 0.0
        self.K = np.asarray(K, float)
        self.hist.tau[:] = tau0
        self.hist.v[:] = self.K * tau0
        self.hist.tau_bar[:] = tau0
        self._set("has_prev", 0.0)

    def record_tau(self, k: int, tau: np.ndarray) -> None:
        """The motor state (N m) at the sample of step ``k`` (before the step is taken)."""
        self.hist.tau[self.hist.row(k)] = tau

    def record_step(self, k: int, v: np.ndarray, tau_bar: np.ndarray) -> None:
        """Step ``k``'s motor input (held over it) and its mean torque (N m/s, N m)."""
        i = self.hist.row(k)
        self.hist.v[i] = v
        self.hist.tau_bar[i] = tau_bar

    def update(self, k: int, q: np.ndarray, qd: np.ndarray, wrench: Any, learn: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """At control step ``k``: take the measurement of step ``k - delay`` (``q`` rad, ``q'`` rad/s and the
        ground wrench ``(n_y, f_x, f_z)`` or None) and update the estimate (the joint torques only when
        ``learn``). Returns ``(d_hat, w_off)``."""
        self._set("clear", 1.0 if learn else 0.0)
        j = k - self.delay  # the step the measurement belongs to
        self.q[:] = q
        self.qd[:] = qd
        self.tau[:] = self.hist.tau[self.hist.row(j)]
        self.tau_bar[:] = self.hist.tau_bar[self.hist.row(j - 1)]
        if wrench is None:
            self._set("has_wrench", 0.0)
        else:
            self.wrench[:] = wrench
            self._set("has_wrench", 1.0)
        self._call()
        if self._call.status() != 0:
            raise SimulationError(f"the compiled estimator failed at step {k}")
        self.state[:] = self._state_next
        self._set("has_prev", 1.0)
        return self.d_hat, self.w_off

    def predict(self, k: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q')`` at step ``k`` predicted from the measurement of step ``k - delay`` through the model
        with the estimate: the compiled RK4 plant step on ``(q, q', tau + d_hat)`` with the inputs sent
        then, ``v + K d_hat`` (``(tau + d)' = v - K tau`` for a constant d). The motor state is not
        predicted: it is the controller's own."""
        if not self.delay:
            return q, qd
        n = self.n
        d = self.d_hat
        xp = np.concatenate([q, qd, self.hist.tau[self.hist.row(k - self.delay)] + d])
        for j in range(k - self.delay, k):
            out = self._plant(xp, self.hist.v[self.hist.row(j)] + self.K * d, self.dt)
            xp = np.ravel(out[0] if isinstance(out, tuple) else out).copy()
        return xp[:n], xp[n:2 * n]
