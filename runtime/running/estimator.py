"""The compiled disturbance estimator at run time, with its state, its history and the prediction over a delay.

:class:`Estimator` wraps the generated ``estimator`` function of a build
(:mod:`zmpguard.codegen.estimation`) for :class:`~zmpguard.runtime.running.controller.Controller`:
one zero-copy bound call per step, plus, with a known delay of D steps
(:mod:`zmpguard.runtime.setup.estimation`), D calls of the compiled plant step that predict the
measured state forward through the model with the estimate; and, when the robot measures its motor
torques, the identification of the motor constants (the generated ``motor_identification`` and
``motor_input``: :class:`MotorIdentification`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.kinds import SPATIAL, kind_of
from zmpguard.runtime.params import estimator_param_layout, estimator_state_layout, layout_size, offsets
from zmpguard.runtime.params import motor_param_layout, motor_state_layout, split
from zmpguard.runtime.setup.estimation import MOTOR_RANGE, EstimationSettings
from zmpguard.runtime.spatial import SPATIAL_WRENCH

__all__ = ["Estimator", "MotorIdentification"]


class Estimator:
    """The compiled disturbance estimator of a build, with its state, and the prediction over a
    known delay (module docstring). Used by :class:`~zmpguard.runtime.controller.Controller`; one
    bound call of the generated ``estimator`` per step, plus ``delay`` calls of the plant step.

    Args:
        build: a loaded build with an ``estimator`` function (motor-model builds, planar or spatial).
        settings: the scenario's :class:`EstimationSettings` (``enabled``).
        dt: the control period (s).
    """

    def __init__(self, build: Any, settings: EstimationSettings, dt: float) -> None:
        if "estimator" not in getattr(build, "function_names", []):
            raise SimulationError("this build has no disturbance estimator (it is built for motor-model robots); "
                                  "regenerate it with this version of zmpguard, or turn estimation off")
        n = build.n
        self.n = n
        #: entries of the ground wrench: 3 planar ``(n_y, f_x, f_z)``, 6 spatial ``(f_x, f_y, f_z, n_x, n_y, n_z)``
        self.n_wrench = SPATIAL_WRENCH if kind_of(build) == SPATIAL else 3
        self.settings = settings
        self.dt = float(dt)
        self.delay = int(settings.delay)
        e_lay, s_lay = estimator_param_layout(n), estimator_state_layout(n, self.n_wrench)
        self._eo, self._so = offsets(e_lay), offsets(s_lay)
        self.ep = np.zeros(layout_size(e_lay))
        self._set("alpha", -math.expm1(-settings.observer_gain * self.dt))
        self._set("v_impulse", settings.impulse_speed)
        self._set("hold_steps", float(math.floor(settings.impulse_hold / self.dt + 0.5)))
        self._set("alpha_w", -math.expm1(-settings.wrench_gain * self.dt))
        self._set("root", 1.0 if settings.source == "links" else 0.0)
        self._set("dt", self.dt)
        self._set("w_jump", settings.wrench_jump)
        self.state = np.zeros(layout_size(s_lay))
        self._state_next = np.zeros(layout_size(s_lay))  # the call's output (never aliases an input)
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.tau = np.zeros(n)
        self.tau_bar = np.zeros(n)
        self.wrench = np.zeros(self.n_wrench)
        self.w_model = np.zeros(self.n_wrench)
        self.raw = np.zeros(n)
        self.w_off = np.zeros(self.n_wrench)
        self.v_jump = np.zeros(1)
        f = build.function("estimator")
        self._call = f.bind(self.q, self.qd, self.tau, self.tau_bar, self.wrench, self.state, self.ep,
                            outputs=[self._state_next, self.w_model, self.raw, self.w_off, self.v_jump])
        self._trig = self._call.trigger
        # the history of the last delay + 2 steps (a ring): motor state at the samples, inputs, mean torques
        self._size = self.delay + 2
        self.h_tau = np.zeros((self._size, n))
        self.h_v = np.zeros((self._size, n))
        self.h_tbar = np.zeros((self._size, n))
        self._i = {name: self._eo[name][0] for name in ("has_prev", "has_wrench", "clear", "valid")}
        o, k = self._so["d"]
        self._d = self.state[o:o + k]  # views: the estimate and the wrench error in the state
        o, k = self._so["e_w"]
        self._e_w = self.state[o:o + k]
        self.K = np.zeros(n)
        if self.delay:  # the model's RK4 step, zero-copy, in place over the prediction
            self._xp, self._xp1, self._v, self._h = np.zeros(3 * n), np.zeros(3 * n), np.zeros(n), np.array([self.dt])
            self._plant = build.function("plant_step").bind(self._xp, self._v, self._h, outputs=[self._xp1]).trigger

    def _set(self, name: str, value: Any) -> None:
        o, k = self._eo[name]
        self.ep[o:o + k] = value

    @property
    def d_hat(self) -> np.ndarray:
        """The estimated unmodelled joint torques (N m; a view, updated in place each step)."""
        return self._d

    @property
    def e_w(self) -> np.ndarray:
        """The estimated error of the model's ground wrench (from a measured wrench; planar ``(n_y, f_x,
        f_z)``, spatial ``(f_x, f_y, f_z, n_x, n_y, n_z)``)."""
        return self._e_w

    def reset(self, tau0: np.ndarray, K: np.ndarray) -> None:
        """Forget everything: the estimate 0, the history of the steps before the start at rest with the
        motor state ``tau0`` (N m) held (``v = K tau0``)."""
        self.state[:] = 0.0
        self.K[:] = K
        self.h_tau[:] = tau0
        self.h_v[:] = self.K * tau0
        self.h_tbar[:] = tau0
        self.ep[self._i["has_prev"]] = 0.0

    def record_tau(self, k: int, tau: np.ndarray) -> None:
        """The motor state (N m) at the sample of step ``k`` (before the step is taken)."""
        self.h_tau[k % self._size] = tau

    def record_step(self, k: int, v: np.ndarray, tau_bar: np.ndarray) -> None:
        """Step ``k``'s motor input (held over it) and its mean torque (N m/s, N m)."""
        i = k % self._size
        self.h_v[i] = v
        self.h_tbar[i] = tau_bar

    def update(self, k: int, q: np.ndarray, qd: np.ndarray, wrench: Any, clear: bool = True,
               valid: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """At control step ``k``: take the measurement of step ``k - delay`` (``q`` rad, ``q'`` rad/s and the
        ground wrench, :attr:`n_wrench` entries, or None) and update the estimate: the joint torques only while
        ``valid`` (the model's last ZMP on the foot, the foot loaded) and, after an impulse, once ``clear``
        (the ZMP clear of the bounds). Returns ``(d_hat, w_off)``."""
        ep, i = self.ep, self._i
        ep[i["clear"]] = 1.0 if clear else 0.0
        ep[i["valid"]] = 1.0 if valid else 0.0
        j = k - self.delay  # the step the measurement belongs to
        self.q[:] = q
        self.qd[:] = qd
        self.tau[:] = self.h_tau[j % self._size]
        self.tau_bar[:] = self.h_tbar[(j - 1) % self._size]
        if wrench is None:
            ep[i["has_wrench"]] = 0.0
        else:
            self.wrench[:] = wrench
            ep[i["has_wrench"]] = 1.0
        self._trig()
        if self._call.status() != 0:
            raise SimulationError(f"the compiled estimator failed at step {k}")
        self.state[:] = self._state_next
        ep[i["has_prev"]] = 1.0
        return self._d, self.w_off

    def predict(self, k: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q')`` at step ``k`` predicted from the measurement of step ``k - delay`` through the model
        with the estimate: the compiled RK4 plant step on ``(q, q', tau + d_hat)`` with the inputs sent
        then, ``v + K d_hat`` (``(tau + d)' = v - K tau`` for a constant d). The motor state is not
        predicted: it is the controller's own."""
        if not self.delay:
            return q, qd
        n, d, xp, x1, v = self.n, self._d, self._xp, self._xp1, self._v
        xp[:n] = q
        xp[n:2 * n] = qd
        np.add(self.h_tau[(k - self.delay) % self._size], d, out=xp[2 * n:])
        Kd = self.K * d
        for j in range(k - self.delay, k):
            np.add(self.h_v[j % self._size], Kd, out=v)
            self._plant()
            xp[:] = x1
        return xp[:n], xp[n:2 * n]


class MotorIdentification:
    """The motor constants identified from the measured motor torques (:mod:`zmpguard.codegen.estimation`,
    "The motors' constants"): one bound call of the generated ``motor_identification`` per measured sample and
    one of ``motor_input`` per step, which turns the controller's input (for its model's motors) into the one
    the real motors need.

    Args:
        build: a loaded build with the two functions (motor-model builds of this version).
        settings: the scenario's :class:`EstimationSettings` (``motor_gain`` K_M 1/s, ``motor_floor`` N m).
        K: the description's motor constants (1/s, per joint).
        dt: the control period (s).
    """

    def __init__(self, build: Any, settings: EstimationSettings, K: np.ndarray, dt: float) -> None:
        names = getattr(build, "function_names", [])
        if "motor_identification" not in names or "motor_input" not in names:
            raise SimulationError("this build has no motor identification (measured motor torques); regenerate it "
                                  "with this version of zmpguard (zmpguard generate --force)")
        n = build.n
        self.n, self.dt = n, float(dt)
        self.K = np.asarray(K, float).copy()
        s_lay, m_lay = motor_state_layout(n), motor_param_layout(n)
        prior = (self.dt * settings.motor_floor) ** 2
        #: the information the state starts with: the prior's steady value w / (1 - lam)
        self.info0 = prior / -math.expm1(-settings.motor_gain * self.dt)
        self.mp = np.zeros(layout_size(m_lay))  # packed by its layout, as the generated function reads it
        mp = split(self.mp, m_lay)
        mp["lam"][:] = math.exp(-settings.motor_gain * self.dt)
        mp["prior"][:] = prior
        mp["k_lo"][:], mp["k_hi"][:] = MOTOR_RANGE
        mp["dt"][:] = self.dt
        self.state = np.zeros(layout_size(s_lay))
        self._s = split(self.state, s_lay)  # views of K_hat and info
        self._next = np.zeros(layout_size(s_lay))
        self.residual = np.zeros(n)
        self.tau0 = np.zeros(n)  # the measured torque at the last sample
        self.tau1 = np.zeros(n)  # and at this one
        self.v = np.zeros(n)  # the input the motors got over the last step
        self.tau_model = np.zeros(n)  # the torque the model predicted for the last sample (the instrument)
        self._tau_pred = np.zeros(n)  # and for this one
        self._has_prev = False
        self._ident = build.function("motor_identification").bind(
            self.tau0, self.tau1, self.v, self.tau_model, self.state, self.K, self.mp,
            outputs=[self._next, self.residual]).trigger
        self._tau, self._vm, self._dt = np.zeros(n), np.zeros(n), np.array([self.dt])
        self.v_sent, self.tau_end = np.zeros(n), np.zeros(n)
        self._send = build.function("motor_input").bind(
            self._tau, self._vm, self.K, self._s["K_hat"], self._dt, outputs=[self.v_sent, self.tau_end]).trigger
        self.reset()

    @property
    def K_hat(self) -> np.ndarray:
        """The identified motor constants (1/s; a view, updated in place each step)."""
        return self._s["K_hat"]

    def reset(self) -> None:
        """The constants back to the description's, no information, no previous sample."""
        self._s["K_hat"][:] = self.K
        self._s["info"][:] = self.info0
        self._has_prev = False

    def observe(self, tau: np.ndarray, predicted: np.ndarray) -> None:
        """The measured motor torques (N m) at this step's sample and the ones the model predicted for it (the
        controller's motor state before the measurement replaces it): one identification step over the last
        step."""
        if self._has_prev:
            self.tau1[:] = tau
            self._ident()
            self.state[:] = self._next
        self.tau0[:] = tau
        self.tau_model[:] = predicted
        self._has_prev = True

    def send(self, tau: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The input (N m/s) that makes motors of the identified constants end this step where the model's motors
        would from ``tau`` (N m, the controller's motor state) with ``v``; also sets :attr:`tau_end`."""
        self._tau[:] = tau
        self._vm[:] = v
        self._send()
        self.v[:] = self.v_sent
        return self.v_sent
