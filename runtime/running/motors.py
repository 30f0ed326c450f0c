"""The motors' effort limits: what a real motor gives, the one source for every plant.

**The motor.** zmpguard's motor model is ``tau' + K tau = v`` (per joint: ``tau`` the motor's torque,
N m, the plant's third state block; ``v`` the controller's input, N m/s, held over a control step;
``K`` the description's motor constant, 1/s). ``tau`` is the torque the motor *gives*: a real motor
gives at most its effort limit ``L`` (the description's ``effort_limit``, N m; a joint without one is
not limited, ``L = inf``). So the **state saturates**: ``|tau| <= L``, and while ``|tau| = L`` with the
input driving it outward (``sign(tau) (v - K tau) > 0``) the torque is held, ``tau' = 0`` (the
motor's current limit; the input itself is not what saturates: ``v`` is a rate command and
``|v| <= input_limit`` is the controller's own row). With ``v`` held the unsaturated torque
``tau(s) = v/K + (tau_0 - v/K) e^{-K s}`` is monotone over the step, so the saturated one is exactly
``clip(tau(s), -L, L)``: held from the crossing on. (Rigid actuators, ``actuators: rigid``: the torque
is the input itself, held over the step; it saturates as ``clip(v, -L, L)``.)

**What each plant does with it** (every one-foot plant, planar and 3-D, and the backup's):

* zmpguard's own plant (:func:`zmpguard.runtime.running.simulate.compiled_stretches`, the C loop of
  every run and study): a step whose end state has a torque beyond ``L`` (:data:`SATURATION_SLACK`
  past it) is run again as the controller's call and the plant's RK4 step with the motors at their
  limit held (:func:`held_input`: their input ``K tau``, so the RK4 step keeps them exactly there), then
  the torque state is clipped at the limit (:func:`hold_torques`). A motor that reaches its limit inside
  the step is exact at the samples; within that one step the mechanics see the unsaturated RK4 torque
  from the crossing to the sample (at most ``|v - K L| dt`` beyond ``L``). A run in which no torque
  passes its limit is bitwise the unsaturated run (steps are only redone where one does).
* MuJoCo (:mod:`zmpguard.runtime.contact.validate`, :mod:`~zmpguard.runtime.contact.validate_spatial`):
  the motor is integrated exactly there, so the applied torque is the exact saturated one
  (:func:`saturated_mean`: the mean of ``clip(tau(s))`` over each MuJoCo step) and the motor state the
  controller reads is clipped at the end of each step.
* The backup's hybrid run (:meth:`zmpguard.runtime.running.backup.HybridRun._saturate`): the torque
  state clipped at each sample (:func:`hold_torques`).

**The verdict** (``motor_saturated_at``, s): the first sample at which a motor asked beyond its limit
(the plant held it there). Saturation is no failure in itself: the verdict is that of the saturated run
(the push must be recovered by the motors the robot has). :func:`beyond_effort` (the backup's rule for
a run that did not saturate) fails a torque more than :data:`TORQUE_TOL` beyond the limit.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["TORQUE_TOL", "SATURATION_SLACK", "effort_limits", "motor_constants", "beyond_effort", "hold_torques",
           "over_limit", "held_input", "clipped_input", "saturated_mean", "first_saturation", "motor_summary",
           "SaturationRecord", "SaturatingPlant"]

#: a motor counts as beyond its effort limit when |tau| exceeds it by more than this (N m; the QPs' own
#: round-off stays below 0.5 N m on the Monte-Carlo pushes)
TORQUE_TOL = 1.0

#: a torque within this of its limit (N m) is not saturated and is left as it is: the controller's own
#: torque-limit rows hold ``|tau| <= tau_max`` only to the QP's round-off, and a run that stays within
#: them must be bitwise the unsaturated run. A saturated state is held at ``L`` plus this.
SATURATION_SLACK = 1.0e-6


def effort_limits(description: Mapping[str, Any]) -> np.ndarray:
    """(n,) each joint's motor effort limit (N m; inf where the description gives none), in the
    description's joint order (its links after the first)."""
    return np.array([float((lk.get("joint") or {}).get("effort_limit") or np.inf) for lk in description["links"][1:]])


def motor_constants(build: Any) -> np.ndarray:
    """Motor constants ``K`` (1/s) in joint order, from the build's description."""
    return np.array([float(lk["joint"]["K"]) for lk in build.description["links"][1:]])


def over_limit(tau: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Where ``|tau|`` (``(..., n)``, N m) is beyond ``limits`` (n,) by more than :data:`SATURATION_SLACK`
    (a NaN torque is not)."""
    with np.errstate(invalid="ignore"):
        return np.abs(tau) > limits + SATURATION_SLACK


def hold_torques(tau: np.ndarray, limits: np.ndarray) -> bool:
    """Hold the torques ``tau`` (a view, edited in place) within ``+-(limits + SATURATION_SLACK)``: a
    motor gives at most its limit, whatever the controller asks. Whether any was beyond."""
    if not over_limit(tau, limits).any():
        return False
    b = limits + SATURATION_SLACK
    np.clip(tau, -b, b, out=tau)
    return True


def held_input(tau: np.ndarray, v: np.ndarray, K: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """The input ``v`` (n,) with each motor at its limit (``|tau| >= limits``) that ``v`` drives outward
    replaced by ``K tau``: ``tau' = v - K tau = 0``, the saturated motor held over the step (a copy)."""
    out = np.array(v, float)
    with np.errstate(invalid="ignore"):
        held = (np.abs(tau) >= limits) & (np.sign(tau) * (v - K * tau) > 0)
    out[held] = K[held] * tau[held]
    return out


def clipped_input(v: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Rigid actuators' saturated torque: the command ``v`` (N m, held over the step) clipped at
    ``+-(limits + SATURATION_SLACK)`` (a copy), where the plants hold a saturated motor."""
    b = np.asarray(limits, float) + SATURATION_SLACK
    return np.clip(v, -b, b)


def saturated_mean(tau0: np.ndarray, vK: np.ndarray, K: np.ndarray, s0: float, s1: float,
                   limits: np.ndarray) -> np.ndarray:
    """The mean over ``[s0, s1]`` (s into the step; ``s0 == s1``: the torque at that instant) of the
    saturated motor torque ``clip(vK + (tau0 - vK) e^{-K s}, -B, B)`` (N m; ``vK = v / K``, ``tau0``
    within ``B = limits + SATURATION_SLACK``): exact, the unsaturated torque being monotone over the
    step. For a motor that stays within ``B`` over the step, the unsaturated mean as
    :meth:`Controller.torque <zmpguard.runtime.running.controller.Controller.torque>` gives it, bit for bit."""
    tau0, vK, K = (np.asarray(a, float) for a in (tau0, vK, K))
    B = np.asarray(limits, float) + SATURATION_SLACK  # where the plants hold a saturated motor
    L = np.where(vK >= tau0, 1.0, -1.0) * B  # the limit on the side the motor moves to
    e0, e1 = np.exp(-K * s0), np.exp(-K * s1)
    # the unsaturated mean as the controller's Controller.torque writes it (the same bits)
    if s1 - s0 <= 0.0:
        free = vK + (tau0 - vK) * e0
    else:
        free = vK + (tau0 - vK) * ((e0 - e1) / (K * (s1 - s0)))
    end = vK + (tau0 - vK) * e1
    with np.errstate(invalid="ignore"):
        crosses = np.abs(end) > B
    if not crosses.any():
        return free
    out = free.copy()
    for j in np.flatnonzero(crosses):
        # the crossing time s*: vK + (tau0 - vK) e^{-K s*} = L
        s_star = -np.log((L[j] - vK[j]) / (tau0[j] - vK[j])) / K[j] if tau0[j] != vK[j] else 0.0
        if s_star <= s0:
            out[j] = L[j]
        elif s1 - s0 <= 0.0:
            out[j] = free[j]
        else:  # unsaturated over [s0, s*], held at L over [s*, s1]
            part = vK[j] * (s_star - s0) + (tau0[j] - vK[j]) * (e0[j] - np.exp(-K[j] * s_star)) / K[j]
            out[j] = (part + L[j] * (s1 - s_star)) / (s1 - s0)
    return out


def first_saturation(t: np.ndarray, tau: np.ndarray, limits: np.ndarray) -> tuple[float | None, list[int]]:
    """``(t_first, joints)``: the first time (s, of ``t`` per row of ``tau``, (m, n)) a motor asked for its
    limit or more (``|tau| >= limits + SATURATION_SLACK``: a saturating plant holds it exactly there, an
    unsaturated one passes it) and the indices of the joints that ever did (None, []: never)."""
    with np.errstate(invalid="ignore"):
        at = np.abs(np.asarray(tau, float)) >= np.asarray(limits, float) + SATURATION_SLACK
    rows = np.flatnonzero(at.any(axis=1))
    if not rows.size:
        return None, []
    return float(t[rows[0]]), [int(j) for j in np.flatnonzero(at.any(axis=0))]


def motor_summary(t: np.ndarray, tau: np.ndarray, description: Mapping[str, Any] | None,
                  joint_names: Sequence[str]) -> dict[str, Any]:
    """The summary's motor fields of a run (``t`` (m,) s, ``tau`` (m, n) N m): ``motor_saturated_at``
    (s; the first sample at which a motor asked for its limit or more, :func:`first_saturation`; None:
    never, or no description) and ``motors_saturated`` (the joints that did)."""
    if not description:
        return {"motor_saturated_at": None, "motors_saturated": []}
    t_s, joints = first_saturation(t, tau, effort_limits(description))
    return {"motor_saturated_at": t_s, "motors_saturated": [str(joint_names[j]) for j in joints]}


def beyond_effort(t: np.ndarray, tau: np.ndarray, description: Mapping[str, Any],
                  joint_names: Sequence[str]) -> tuple[float | None, str]:
    """``(t_first, text)``: the first time (s, of ``t`` per row of ``tau``) a motor's torque exceeds its
    effort limit by more than :data:`TORQUE_TOL` and the verdict's words for it (None, "": never). A real
    motor saturates there, so a run that needs more (one whose plant did not saturate) is not the
    physical one: the backup's verdict fails it."""
    lim = effort_limits(description)
    tau = np.asarray(tau, float)
    with np.errstate(invalid="ignore"):
        over = np.abs(tau) - lim > TORQUE_TOL
    rows = np.flatnonzero(over.any(axis=1))
    if not rows.size:
        return None, ""
    k = int(rows[0])
    j = int(np.flatnonzero(over[k])[0])
    return float(t[k]), (f"the {joint_names[j]} motor would need {abs(tau[k, j]):.0f} N m, beyond its "
                         f"{lim[j]:g} N m, at t = {float(t[k]):.3f} s")


class SaturationRecord:
    """What a stepped plant (the MuJoCo runners) keeps of its motors' limits: ``limits`` (n,), N m, the
    description's effort limits, or None when the motors do not saturate (``saturate`` False, or no joint
    has a limit: nothing is clipped), and the run's first saturation.

    :meth:`note` takes each step's unclipped end torque, so that ``motor_saturated_at`` is the first step
    end at which a motor asked for its limit or more, whether the plant then held it (``saturate``) or not
    (the plant without limits: when a torque first passed its limit)."""

    def __init__(self, description: Mapping[str, Any], saturate: bool = True) -> None:
        lim = effort_limits(description)
        self._watch = lim if np.isfinite(lim).any() else None
        self.limits = self._watch if saturate else None
        self.at: float | None = None
        self.joints = np.zeros(lim.shape, bool)

    def note(self, tau: np.ndarray, t: float) -> bool:
        """Record the unclipped torque ``tau`` (n,) of the step ending at ``t`` (s): whether a motor is
        beyond its limit (:func:`over_limit`), so that the plant holds it (when :attr:`limits` is set)."""
        if self._watch is None:
            return False
        over = over_limit(tau, self._watch)
        if not over.any():
            return False
        self.joints |= over
        if self.at is None:
            self.at = float(t)
        return self.limits is not None

    def summary(self, joint_names: Sequence[str]) -> dict[str, Any]:
        """The summary's ``motor_saturated_at`` (s; None: never) and ``motors_saturated`` (joint names)."""
        return {"motor_saturated_at": self.at,
                "motors_saturated": [str(nm) for nm, on in zip(joint_names, self.joints) if on]}


class SaturatingPlant:
    """The saturated step of a build's closed loop (its own plant, either model kind): the compiled
    ``controller`` at the state, then the compiled ``plant_step`` with the saturated motors' input
    (:func:`held_input`; rigid actuators: the torque clipped, :func:`clipped_input`) and the torque state
    clipped (:func:`hold_torques`). Both functions are bound once (zero-copy calls on the plant's own
    arrays).

    The plants step the fused compiled ``closed_loop`` until a step passes a limit; that step is redone
    here, and the steps after it are taken here too (one controller and one plant call each, nothing
    thrown away while a motor stays held) until :data:`QUIET_STEPS` in a row held no motor; then the
    fused loop again, in stretches of :data:`QUIET_STEPS` steps doubling up to the caller's (a stretch
    that passes a limit again wastes at most its own length). ``p``: the run's packed parameters (its
    ``dt`` is the step's length). ``active`` is False for a build whose description gives no joint an
    ``effort_limit`` (nothing saturates)."""

    #: saturated steps in a row that held no motor before the plants return to the fused loop (and the
    #: first fused stretch's length after an episode)
    QUIET_STEPS = 16

    def __init__(self, build: Any, p: np.ndarray) -> None:
        from zmpguard.runtime.params import offsets

        n = self.n = int(build.n)
        self.limits = effort_limits(build.description)
        self.active = bool(np.isfinite(self.limits).any())
        self.rigid = str(getattr(build, "actuators", "motor")) == "rigid"
        self.K = motor_constants(build)
        self._p = np.array(p, float)
        self._h = np.array([float(self._p[offsets(build.param_layout)["dt"][0]])])
        # the bound calls' arrays: the state and desired sample in, the controller's outputs, the held
        # input and the next state
        self._x, self._des = np.zeros(3 * n), np.zeros(4 * n)
        self._v, self._u, self._log = np.zeros(n), np.zeros(n), np.zeros(int(build.n_log))
        self._vm, self._xn = np.zeros(n), np.zeros(3 * n)
        self._ctrl = build.function("controller").bind(self._x, self._des, self._p,
                                                       outputs=[self._v, self._u, self._log])
        self._plant = build.function("plant_step").bind(self._x, self._vm, self._h, outputs=[self._xn])

    @staticmethod
    def _call(call: Any, name: str) -> None:
        """Evaluate a bound compiled call; a non-zero return code is an error, not stale outputs."""
        call.trigger()
        if call.status() != 0:
            from zmpguard.runtime.errors import SimulationError

            raise SimulationError(f"the compiled {name} returned error code {call.status()}")

    def over(self, tau: np.ndarray) -> np.ndarray:
        """Per column of ``tau`` (n, m): whether a motor is beyond its limit (:func:`over_limit`)."""
        return over_limit(np.asarray(tau).T, self.limits).any(axis=1)

    def step(self, x: np.ndarray, des: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(x_next (3n,), log (n_log,), held)``: one saturated step from the plant state ``x`` (3n,)
        with the desired sample ``des`` (4n,) (new arrays); ``held``: a motor was held at its limit in it."""
        n = self.n
        self._x[:] = x
        self._des[:] = des
        self._call(self._ctrl, "controller")
        v = self._v
        if self.rigid:  # the torque is the input, held over the step
            self._vm[:] = clipped_input(v, self.limits)
        else:
            self._vm[:] = held_input(self._x[2 * n:], v, self.K, self.limits)
        held = not np.array_equal(self._vm, v)
        self._call(self._plant, "plant_step")
        xn = self._xn.copy()
        held = hold_torques(xn[2 * n:], self.limits) or held
        return xn, self._log.copy(), held
