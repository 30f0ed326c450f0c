"""The invariance controller as a plug-in for a loop the user owns (any simulator, a real robot).

:class:`Controller` wraps the compiled ``controller`` function of a build (one
zero-copy bound call per step, no symbolic code at run time). Each control step
it reads the *measured* joint angles and rates ``q, q'`` (rad, rad/s), forms the
plant state ``xp = (q, q', tau)`` with its own motor state ``tau`` (N m), and
returns the torque command for the step.

The motor model ``tau' = v - K tau`` (eq. (2), ``K`` per joint from the
description, 1/s) lives inside the controller: ``v`` is held over the step of
length ``h = dt``, so over the step the torque is, exactly,

    tau(s) = v/K + (tau_k - v/K) exp(-K s),      0 <= s <= h,

and ``tau_{k+1} = tau(h)``. :meth:`Controller.step` returns the mean of
``tau(s)`` over the step (the torque whose impulse over the step equals the
motor's), the right command for a simulator or drive that holds the torque over
the control period; :meth:`Controller.torque` gives the mean over any part of
the step (for a simulator that sub-steps). :meth:`Controller.step_v` returns the
motor input ``v`` itself, for a plant that integrates the motor model.

With a rigid build (``load_build(robot, actuators="rigid")``, for a torque-controlled
robot or a simulator that takes torques: no motor model) the controller's output is
the torque itself, held over the step: :meth:`Controller.step`, :meth:`Controller.step_v`
and :meth:`Controller.torque` all return it, and :attr:`Controller.tau` is the torque of
the last step (:attr:`Controller.actuators` says which mode).

Desired samples ``(q_d, q'_d, q''_d, q'''_d)`` come from the scenario's posture
trajectory (tabulated on the scenario's grid; any other ``t`` is sampled), or
from the caller (``des=``).

The log of each step (ZMP ``r`` in m, ``mode`` 0/+1/-1, ``singular``, ground
forces, ``u``, ... by the build's ``log`` layout, including any entries a newer
controller adds such as active constraints) is :attr:`Controller.log`; with
``record=True`` the steps are kept and :meth:`Controller.history` returns them. The
record is a ring of the last ``max(scenario steps, RECORD_STEPS)`` steps (a run of the
scenario is kept whole; a loop that runs for hours keeps its last minute or more,
never growing: about 0.7 kB a step for humanoid8); ``record=N`` keeps the last N.

**Input checks and the fast path.** By default every call checks what it is given:
``t`` a finite real number later than the previous step's, ``q``, ``q'`` (and ``des``)
real, finite, of the right size and within :data:`MAX_ANGLE` rad and :data:`MAX_RATE`
rad/s, and the controller's output finite; a violation is one
:class:`~zmpguard.runtime.errors.SimulationError` naming the input, before anything
changes. A measurement that is a float64 vector of the right size is checked in one BLAS
call; the checks cost a few microseconds a step. A real-time loop that builds its
inputs itself can pass ``check=False`` (to the constructor, or set
:attr:`Controller.check`): then only the copy into the controller's buffers remains,
which still refuses a wrong size (NumPy's broadcast error becomes a SimulationError
only with checks on).

**Backup trigger.** Builds that log the failure criterion (:mod:`zmpguard.runtime.failure`:
the capture point beyond the support, the ZMP thrown out, an unloaded foot or a body point
about to touch the ground) raise ``log["fail"]`` in the step it holds. Once the flag has held
at every step over ``fail_dwell`` (default :data:`~zmpguard.runtime.running.criterion.FAIL_DWELL`
= 5 ms: on measured states a one-step transient of an impulse the contact takes predicts
nothing; ``fail_dwell=0`` is the own plant's rule, see :mod:`zmpguard.runtime.running.criterion`),
the controller sets
:attr:`Controller.failure_predicted_at` (s, that step, the first since :meth:`reset`) and calls
``on_failure(t, log)`` once, so that a stepping (or any backup) controller can take over;
:attr:`Controller.failing` is the flag of the last step.
"""

from __future__ import annotations

import collections
import math
from typing import Any, Callable

import numpy as np

from zmpguard.runtime.errors import ControllerGaveUp, SimulationError
from zmpguard.runtime.inputs import excerpt
from zmpguard.runtime.kinds import SPATIAL, kind_of
from zmpguard.runtime.running.criterion import FAIL_DWELL, dwell_steps
from zmpguard.runtime.running.estimator import Estimator, MotorIdentification
from zmpguard.runtime.running.motors import motor_constants
from zmpguard.runtime.setup.fields import require_same_kind
from zmpguard.runtime.setup.scenario import Scenario
from zmpguard.runtime.spatial import polygon_edges

__all__ = ["Controller", "motor_constants", "gravity_torques", "RECORD_STEPS", "MAX_ANGLE", "MAX_RATE", "MAX_TIME"]

#: the fewest steps the default record keeps (60 s at 1 kHz)
RECORD_STEPS = 60_000
#: the largest joint angle (rad) a measurement may hold: 1000 rad is 159 turns, far beyond
#: any joint; beyond it the trigonometry of the model has lost all its digits
MAX_ANGLE = 1.0e3
#: the largest joint rate (rad/s) a measurement may hold (and a desired sample's entries)
MAX_RATE = 1.0e5
#: the largest |t| (s) of a step: a wall clock in seconds since 1970 is about 2e9
MAX_TIME = 1.0e12


def gravity_torques(build: Any, q: np.ndarray) -> np.ndarray:
    """Joint torques (N m) holding posture ``q`` at rest (the compiled inverse dynamics)."""
    n = build.n
    out = build.function("inverse_dynamics")(np.asarray(q, float), np.zeros(n), np.zeros(n))
    return np.ravel(out[0] if isinstance(out, tuple) else out).copy()


class Controller:
    """One invariance-controller step per call, on measured ``q, q'``.

    Args:
        build: a loaded build (:func:`zmpguard.runtime.library.load_build`), planar or spatial.
        scenario: the scenario giving gains, law, bounds, dt and the desired trajectory
            (loaded for this build: :func:`zmpguard.runtime.scenario.load_scenario_for`; a 3-D
            scenario for a spatial build, whose desired trajectory holds its posture).
        record: keep the log (and v, tau) of the steps for :meth:`history`: True keeps the
            last ``max(scenario.n_steps, RECORD_STEPS)`` steps, an int N the last N, False none.
        on_failure: the backup trigger, ``on_failure(t, log)`` called once (per :meth:`reset`)
            at the first step the compiled failure criterion has held for ``fail_dwell`` (``t`` in
            s, ``log`` as :attr:`log`).
        check: check every input of every step (see the module docstring); False is the
            fast path for a real-time loop.
        fail_dwell: how long (s) the flag must hold before ``on_failure`` (default
            :data:`~zmpguard.runtime.running.criterion.FAIL_DWELL`; 0: the own plant's rule).

    Typical loop at the scenario's rate ``dt``::

        ctl = Controller(build, scenario)
        ctl.reset(q0)                     # tau starts at the gravity torques of q0
        for k in range(scenario.n_steps):
            tau = ctl.step(k * scenario.dt, q_measured, qd_measured)
            ...apply tau for dt...

    Steps must come in order, one per period; ``t`` selects the desired sample.
    """

    def __init__(self, build: Any, scenario: Scenario, record: "bool | int" = True,
                 on_failure: Callable[[float, dict[str, Any]], None] | None = None, check: bool = True,
                 fail_dwell: float = FAIL_DWELL) -> None:
        require_same_kind(scenario, build)
        if list(scenario.joint_names) != list(build.joint_names):
            raise SimulationError("the scenario was loaded for another robot's joints; "
                                  "load it with this build's joint_names")
        n = build.n
        self.build = build
        self.scenario = scenario
        self.n = n
        self.dt = float(scenario.dt)
        self.joint_names = list(build.joint_names)
        #: ``motor`` (the motor model inside the controller) or ``rigid`` (torques are the command)
        self.actuators = str(getattr(build, "actuators", "motor"))
        if getattr(scenario, "actuators", "motor") != self.actuators:
            raise SimulationError(f"the scenario is for {scenario.actuators} actuators, the build for "
                                  f"{self.actuators}; use scenario.with_actuators({self.actuators!r})")
        self.K = motor_constants(build)
        if self.actuators == "motor" and np.any(self.K <= 0):
            raise SimulationError("motor constants K must be > 0 1/s for the exact motor integration")
        # exp(-K h) and the step mean factor (1 - exp(-K h)) / (K h), exactly, for the fixed h = dt
        self._decay = np.exp(-self.K * self.dt)
        self._mean = -np.expm1(-self.K * self.dt) / (self.K * self.dt)  # (1 - e^{-K h}) / (K h)
        self._invK = 1.0 / self.K
        self._tmp = np.zeros(n)
        self._xp = np.zeros(3 * n)
        self._des = np.zeros(4 * n)
        self._p = np.ascontiguousarray(scenario.params(build), dtype=float)
        self._v = np.zeros(n)
        self._u = np.zeros(n)
        self._log = np.zeros(build.n_log)
        f = build.function("controller")
        self._call = f.bind(self._xp, self._des, self._p, outputs=[self._v, self._u, self._log])
        self._trig = self._call.trigger
        self._table = np.ascontiguousarray(scenario.trajectory.sample(np.arange(scenario.n_steps + 1) * self.dt).T)
        self._n_table = len(self._table)
        self._slices = {}
        k = 0
        for name, size in build.log_layout:
            self._slices[name] = slice(k, k + size)
            k += size
        self._tau0 = np.zeros(n)  # motor state at the start of the current step
        self._vK = np.zeros(n)  # v / K of the current step
        if isinstance(record, bool) or record is None:
            keep = max(scenario.n_steps + 1, RECORD_STEPS) if record else 0
        elif isinstance(record, (int, np.integer)) and record >= 0:
            keep = int(record)
        else:
            raise SimulationError(f"record must be True, False or a number of steps >= 0, found {record!r}")
        self.record = keep > 0
        #: the most steps :meth:`history` holds (the oldest are dropped)
        self.record_steps = keep
        self.check = bool(check)
        self.on_failure = on_failure
        self._fail = self._slices.get("fail")
        self._fail_k = dwell_steps(self.dt, fail_dwell)  # steps the flag must hold (s; criterion.FAIL_DWELL)
        self._fail_run = 0  # consecutive steps the flag has been up
        #: first time (s) the failure criterion had held for FAIL_DWELL since reset (None: not yet)
        self.failure_predicted_at: float | None = None
        self._hist: collections.deque[np.ndarray] = collections.deque(maxlen=max(keep, 1))
        self._t: collections.deque[float] = collections.deque(maxlen=max(keep, 1))
        self._last_t = -math.inf
        self.k = 0
        #: the disturbance estimator (:mod:`zmpguard.runtime.setup.estimation`) when the scenario's
        #: ``estimation:`` block is on, else None (the controller runs on the model as described)
        self.estimator: Estimator | None = None
        est = getattr(scenario, "estimation", None)
        if est is not None and est.enabled:
            if self.actuators != "motor":
                raise SimulationError("estimation is built for the motor model; turn the scenario's estimation "
                                      "block off for a rigid build")
            lay = dict(build.param_layout)
            if "d_hat" not in lay or "w_off" not in lay:
                raise SimulationError("this build's controller takes no disturbance estimate; regenerate it with "
                                      "this version of zmpguard (zmpguard generate --force)")
            at: dict[str, slice] = {}
            off = 0
            for name, size in build.param_layout:
                at[name] = slice(off, off + size)
                off += size
            self._p_d, self._p_w = at["d_hat"], at["w_off"]
            self._spatial = kind_of(build) == SPATIAL
            if self._spatial:
                # the real sole (the model holds while its ZMP is on it) and the admissible polygon (the
                # controller's, shrunk by the margin), as E p <= d, which the observer's learning watches
                E, d = polygon_edges(build.manifest["support_polygon"])
                V = len(d)
                A = self._p[at["edge_n"]].reshape(V, 2)
                # as plain floats (a few edges: a Python loop is faster than NumPy's call overhead)
                self._sole_edges = [(float(E[i, 0]), float(E[i, 1]), float(d[i])) for i in range(V)]
                self._adm_edges = [(float(A[i, 0]), float(A[i, 1]), float(self._p[at["edge_d"]][i])) for i in range(V)]
                self._i_zmp = self._slices["zmp"].start
                self._i_fz = self._slices["wrench"].start + 2
            else:
                #: the controller's admissible ZMP interval (m), which the observer's learning watches
                self._y_l, self._y_u = float(self._p[at["y_l"]][0]), float(self._p[at["y_u"]][0])
                self._heel, self._toe = (float(x) for x in build.support)
                self._i_r, self._i_fz = self._slices["r"].start, self._slices["fz"].start
            self.estimator = Estimator(build, est, self.dt)
        #: the motor constants' identification, made at the first step given measured motor torques
        self.motors: MotorIdentification | None = None
        self._v_out = self._v  # what the motors get: the controller's v, or with measured torques v_sent

    # ---------------------------------------------------------------- state
    @property
    def tau(self) -> np.ndarray:
        """The motor state (N m) the next step starts from (a copy)."""
        return self._xp[2 * self.n:].copy()

    @property
    def v(self) -> np.ndarray:
        """Motor input of the last step (held over it): with measured motor torques the one the real motors
        need (:attr:`motors`), else the controller's own (the log's ``v``)."""
        return self._v_out.copy()

    @property
    def log(self) -> dict[str, Any]:
        """What the controller computed in the last step, by the build's log layout
        (``r`` ZMP in m, ``mode``, ``singular``, ``fz``/``fx`` N, ``qdd``, ``u``, ``u_nom``, ``v``, ...).
        Scalars as floats, vectors as arrays."""
        out: dict[str, Any] = {}
        for name, sl in self._slices.items():
            val = self._log[sl]
            out[name] = float(val[0]) if val.size == 1 else val.copy()
        return out

    @property
    def log_vector(self) -> np.ndarray:
        """The last step's log as one vector by the build's log layout: the controller's own
        buffer, read-only and overwritten by the next step (:attr:`log` copies it into a dict)."""
        out = self._log.view()
        out.flags.writeable = False
        return out

    @property
    def zmp(self) -> float:
        """ZMP (m, world x) the controller computed in the last step."""
        return float(self._log[self._slices["r"]][0])

    @property
    def mode(self) -> int:
        """Switching mode of the last step: 0 nominal, +1 at the upper bound, -1 at the lower."""
        return int(self._log[self._slices["mode"]][0])

    @property
    def failing(self) -> bool:
        """Whether the failure criterion held in the last step (False for builds without it)."""
        return self._fail is not None and bool(self._log[self._fail][0] > 0.5)

    def history(self) -> dict[str, np.ndarray]:
        """The recorded steps (the last :attr:`record_steps`): ``t`` (s), ``v``, ``tau`` (motor
        state at the step start) and each log entry, rows indexed by step; with the estimator also
        ``d_hat`` (N m), ``w_off`` and ``w_model`` (the estimator's model of the ground wrench at the
        measured sample; N m, N, N)."""
        if not self._hist:
            return {"t": np.zeros(0)}
        H = np.array(self._hist)
        n = self.n
        out = {"t": np.array(self._t), "tau": H[:, :n], "v": H[:, n:2 * n]}
        L = H[:, 2 * n:2 * n + self.build.n_log]
        for name, sl in self._slices.items():
            col = L[:, sl]
            out[name] = col[:, 0] if col.shape[1] == 1 else col
        if self.estimator is not None:
            E = H[:, 2 * n + self.build.n_log:]
            nw = self.estimator.n_wrench
            out["d_hat"], out["w_off"], out["w_model"] = E[:, :n], E[:, n:n + nw], E[:, n + nw:n + 2 * nw]
        return out

    # ---------------------------------------------------------------- steps
    def reset(self, q0: Any, qd0: Any = None, tau0: Any = None) -> None:
        """Start a run at posture ``q0`` (rad). The motor state starts at ``tau0``, by default
        the torques that hold ``q0`` at rest (so a robot at rest stays at rest)."""
        n = self.n
        q0 = self._vec(q0, "q0", MAX_ANGLE)
        self._xp[:n] = q0
        self._xp[n:2 * n] = 0.0 if qd0 is None else self._vec(qd0, "qd0")
        self._xp[2 * n:] = gravity_torques(self.build, q0) if tau0 is None else self._vec(tau0, "tau0")
        self._tau0[:] = self._xp[2 * n:]
        self._vK[:] = self._tau0
        self._hist.clear()
        self._t.clear()
        self._last_t = -math.inf
        self.k = 0
        self.failure_predicted_at = None
        self._fail_run = 0
        if self.estimator is not None:
            self.estimator.reset(self._tau0, self.K)
            self._p[self._p_d] = 0.0
            self._p[self._p_w] = 0.0
        self.motors = None  # made again at the first step given measured motor torques
        self._v_out = self._v

    def step_v(self, t: float, q: Any, qd: Any, des: Any = None, wrench: Any = None,
               torque: Any = None) -> np.ndarray:
        """One controller step at time ``t`` (s) on measured ``q, q'``: the motor input ``v``
        (held over the step). Advances the internal motor state exactly to ``t + dt``.

        ``wrench``: the measured ground wrench on the stance foot about its frame's origin, in that frame
        (planar ``(n_y, f_x, f_z)`` in N m, N, N; spatial ``(f_x, f_y, f_z, n_x, n_y, n_z)`` in N, N m; e.g.
        a sole F/T sensor, or a simulator's contact force), the same quantity as the model's ``ground_wrench``; it needs the scenario's ``estimation:`` block,
        which fuses it (:mod:`zmpguard.codegen.estimation`). With a known delay (``estimation.delay``)
        ``q``, ``q'`` and ``wrench`` are the measurements of ``delay`` steps ago.

        ``torque``: the measured motor torques (N m, joint order; joint torque sensors, or the currents times
        a calibrated torque constant) at ``t``; it needs the ``estimation:`` block (no known delay). Given every
        step, the motor constants are identified from them (``estimation.motor_gain``, :attr:`motors`) and the
        returned input is the one the real motors need to follow the controller's motor model
        (:mod:`zmpguard.codegen.estimation`, "The motors' constants")."""
        n = self.n
        xp = self._xp
        if self.check:
            t = self._check_step(t, q, qd, des)
            q, qd = self._vec(q, "q", MAX_ANGLE), self._vec(qd, "qd", MAX_RATE)
            if des is not None:
                des = self._vec(des, "des", MAX_RATE, 4 * n)
            if wrench is not None and self.estimator is not None:
                wrench = self._vec(wrench, "wrench", 1.0e9, self.estimator.n_wrench)
            if torque is not None:
                torque = self._vec(torque, "torque", 1.0e9, n)
        est = self.estimator
        mot = None
        if torque is None and self.motors is not None:
            raise SimulationError("the measured motor torques were given from the start of this run: give them "
                                  "every step (or reset the controller)")
        if torque is not None:
            mot = self._motors_for(torque)
            mot.observe(torque, xp[2 * n:])
        if est is not None:
            k = self.k
            est.record_tau(k, xp[2 * n:])
            # the observer learns while the last step's model ZMP was on the foot with the foot loaded (the
            # welded-foot model holds) and, after a push, again once that ZMP is clear of the bounds
            valid, clear = (True, True) if k == 0 else self._zmp_on_foot(est.settings.learn_inside)
            d, w_off = est.update(k, q, qd, wrench, clear, valid)
            self._p[self._p_d] = d
            self._p[self._p_w] = w_off
            q, qd = est.predict(k, q, qd)
        elif wrench is not None:
            raise SimulationError("a measured wrench needs the scenario's estimation block (estimation: "
                                  "{enabled: true}), which fuses it")
        xp[:n] = q
        xp[n:2 * n] = qd
        if des is None:
            k = t / self.dt
            kr = int(k + 0.5)
            if abs(k - kr) < 1e-6 and 0 <= kr < self._n_table:
                self._des[:] = self._table[kr]
            else:
                self._des[:] = self.scenario.trajectory.sample(float(t))[:, 0]
        else:
            self._des[:] = des
        self._trig()
        if self._call.status() != 0:
            raise ControllerGaveUp(f"the compiled controller failed at t = {t:.6g} s")
        if self.check and not math.isfinite(float(self._v @ self._v)):
            raise ControllerGaveUp(f"the controller's command is not finite at t = {t:.6g} s (the measured state "
                                  "is beyond what the model can balance); nothing was applied")
        self._last_t = float(t)
        tau0, vK, tmp = self._tau0, self._vK, self._tmp
        tau = xp[2 * n:]
        tau0[:] = tau
        np.multiply(self._v, self._invK, out=vK)
        if self.record:
            row = [tau0, self._v, self._log]
            if est is not None:  # what the estimator gave the step: d_hat, w_off and its model's wrench
                row += [self._p[self._p_d], self._p[self._p_w], est.w_model]
            self._hist.append(np.concatenate(row))
            self._t.append(float(t))
        if self.actuators == "rigid":  # the command is the torque itself, held over the step
            tau[:] = self._v
            vK[:] = self._v
            self.k += 1
            return self._v.copy()
        # exact solution of tau' = v - K tau with v held: tau(h) = v/K + (tau_k - v/K) e^{-K h}
        np.subtract(tau0, vK, out=tmp)
        np.multiply(tmp, self._decay, out=tau)
        tau += vK
        if mot is not None:  # the input the real motors need to follow the model's over the step
            mot.send(tau0, self._v)
        if est is not None:  # the step's input and its mean torque, for the observer and the prediction
            est.record_step(self.k, self._v, vK + (tau0 - vK) * self._mean)
        self.k += 1
        self._fail_run = self._fail_run + 1 if self.failing else 0
        if self.failure_predicted_at is None and self._fail_run >= self._fail_k:
            self.failure_predicted_at = float(t)
            if self.on_failure is not None:
                self.on_failure(float(t), self.log)
        return self._v_out.copy()

    def _motors_for(self, torque: np.ndarray) -> MotorIdentification:
        """The motor identification for a step given measured torques (made at the first; refused in one line
        where it cannot run)."""
        if self.motors is not None:
            return self.motors
        est = self.estimator
        if est is None or self.actuators != "motor":
            raise SimulationError("measured motor torques need the scenario's estimation block (estimation: "
                                  "{enabled: true}) on a motor-model build, which identifies the motor constants")
        if est.delay:
            raise SimulationError("measured motor torques with a known delay are not built; set estimation.delay "
                                  "to 0 or give no torque")
        if self.k != 0:
            raise SimulationError("measured motor torques must be given from the first step after reset on")
        self.motors = MotorIdentification(self.build, est.settings, self.K, self.dt)
        self._v_out = self.motors.v_sent
        return self.motors

    def _zmp_on_foot(self, inside: float) -> tuple[bool, bool]:
        """``(valid, clear)`` of the last step's model ZMP: on the real foot with the foot loaded (the
        welded-foot model holds), and at least ``inside`` m inside the controller's bounds."""
        lg = self._log
        fz = float(lg[self._i_fz])
        if self._spatial:
            px, py = float(lg[self._i_zmp]), float(lg[self._i_zmp + 1])
            valid = fz > 0 and all(ex * px + ey * py <= dd for ex, ey, dd in self._sole_edges)
            return valid, all(ex * px + ey * py <= dd - inside for ex, ey, dd in self._adm_edges)
        r = float(lg[self._i_r])
        return (bool(self._heel <= r <= self._toe and fz > 0),
                bool(self._y_l + inside <= r <= self._y_u - inside))

    def step(self, t: float, q: Any, qd: Any, des: Any = None, wrench: Any = None) -> np.ndarray:
        """One controller step at time ``t`` (s) on measured ``q`` (rad), ``q'`` (rad/s): the
        torque command (N m), the mean of the motor torque over the step ``[t, t + dt]``.
        ``wrench``: an optional measured ground wrench (see :meth:`step_v`)."""
        self.step_v(t, q, qd, des, wrench)
        if self.actuators == "rigid":
            return self._v.copy()
        # the step mean v/K + (tau_k - v/K) (1 - e^{-K h}) / (K h), with the factor precomputed
        out = np.subtract(self._tau0, self._vK)
        out *= self._mean
        out += self._vK
        return out

    def torque(self, s0: float, s1: float) -> np.ndarray:
        """Mean motor torque (N m) over ``[t_k + s0, t_k + s1]`` of the last step (0 <= s0 < s1 <= dt);
        ``s0 == s1`` gives the torque at that instant."""
        if self.check:
            for name, s in (("s0", s0), ("s1", s1)):
                if not self._real(s) or not -1e-12 * self.dt <= float(s) <= self.dt * (1 + 1e-12):
                    raise SimulationError(f"torque: {name} must be a time in [0, dt = {self.dt:g}] s within the "
                                          f"step, found {excerpt(s)}")
            if float(s0) > float(s1):
                raise SimulationError(f"torque: s0 {s0!r} s is after s1 {s1!r} s; give 0 <= s0 <= s1 <= dt")
        K, tau0, vK = self.K, self._tau0, self._vK
        if self.actuators == "rigid":  # held over the step
            return vK.copy()
        if s1 - s0 <= 0.0:
            return vK + (tau0 - vK) * np.exp(-K * s0)
        # (1/(s1-s0)) int_{s0}^{s1} e^{-K s} ds = (e^{-K s0} - e^{-K s1}) / (K (s1 - s0))
        f = (np.exp(-K * s0) - np.exp(-K * s1)) / (K * (s1 - s0))
        return vK + (tau0 - vK) * f

    def saturated_torque(self, s0: float, s1: float, limits: np.ndarray) -> np.ndarray:
        """:meth:`torque` of motors that saturate at ``limits`` (N m, per joint; inf: none): the exact
        mean of the clipped motor torque (:func:`~zmpguard.runtime.running.motors.saturated_mean`; rigid
        actuators: the command clipped). Equal to :meth:`torque` while no motor reaches its limit."""
        from zmpguard.runtime.running.motors import clipped_input, saturated_mean

        if self.actuators == "rigid":
            return clipped_input(self._vK, limits)
        return saturated_mean(self._tau0, self._vK, self.K, float(s0), float(s1), np.asarray(limits, float))

    def saturate_motors(self, limits: np.ndarray) -> bool:
        """Hold the motor state the next step starts from (:attr:`tau`) within ``limits`` (N m), in place:
        a real motor gives at most its limit, and the controller's motor state is the torque it gives
        (:func:`~zmpguard.runtime.running.motors.hold_torques`); with an estimator, its record of the step's
        mean torque becomes the saturated motors' too. Whether a motor was beyond its limit."""
        from zmpguard.runtime.running.motors import hold_torques

        limits = np.asarray(limits, float)
        held = hold_torques(self._xp[2 * self.n:], limits)
        if held and self.estimator is not None and self.k > 0:
            # the observer's record of the last step's mean torque: the one the saturated motors gave
            self.estimator.record_step(self.k - 1, self._v, self.saturated_torque(0.0, self.dt, limits))
        return held

    @staticmethod
    def _real(x: Any) -> bool:
        if not isinstance(x, (int, float, np.integer, np.floating)) or isinstance(x, (bool, np.bool_)):
            return False
        try:
            return math.isfinite(float(x))
        except OverflowError:  # an int beyond any float
            return False

    def _check_step(self, t: Any, q: Any, qd: Any, des: Any) -> float:
        if not self._real(t) or abs(float(t)) > MAX_TIME:
            raise SimulationError(f"t must be a finite real number of seconds within +-{MAX_TIME:g}, found "
                                  f"{excerpt(t)}")
        t = float(t)
        if t <= self._last_t:
            raise SimulationError(f"t = {t:.9g} s does not come after the previous step's t = {self._last_t:.9g} s; "
                                  "steps must come in order, one per period (call reset() to start again)")
        return t

    def _vec(self, a: Any, what: str, bound: float = MAX_RATE, size: int | None = None) -> np.ndarray:
        size = self.n if size is None else size
        # the common case in one BLAS call: a float64 vector whose sum of squares is finite and
        # at most bound^2 (so every entry is within +-bound); anything else takes the full check
        if type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (size,):
            ss = float(a @ a)
            if ss <= bound * bound:
                return a
        return self._vec_checked(a, what, bound, size)

    def _vec_checked(self, a: Any, what: str, bound: float, size: int) -> np.ndarray:
        want = (f"{size} finite values (joints {', '.join(self.joint_names)})" if size == self.n
                else f"{size} finite values")
        if a is None or isinstance(a, (str, bytes)):
            raise SimulationError(f"{what} needs {want}, found {type(a).__name__}")
        try:
            raw = np.asarray(a)
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"{what} needs {want}: {exc}") from None
        if raw.dtype.kind not in "fiu" or raw.dtype.kind == "b":
            raise SimulationError(f"{what} needs {want}, found {raw.dtype} values")
        if raw.ndim > 1 or raw.size != size:  # a scalar only for a one-joint robot
            raise SimulationError(f"{what} needs {want} as a vector, found shape {raw.shape}")
        arr = raw.astype(float).ravel()
        bad = np.flatnonzero(~np.isfinite(arr) | (np.abs(arr) > bound))
        if bad.size:
            i = int(bad[0])
            raise SimulationError(f"{what}[{i}] = {arr[i]!r} is not finite or beyond +-{bound:g}; "
                                  f"{bad.size} of {size} entries are")
        return arr

