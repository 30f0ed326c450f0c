"""The recovery verdict of a pushed run, computed lean: what batch studies need and no more.

:func:`zmpguard.runtime.simulate.simulate` returns the whole time series and a
summary of some forty fields; a study (margins, Monte Carlo) keeps one of them,
``recovered``, and the failure reason. :class:`Trunk` computes exactly those
(and a few cheap by-products) from the compiled calls alone:

- it runs the scenario *without* pushes once and keeps that run. A pushed run
  is the same run up to its first push step ``k0`` (the compiled closed loop
  holds no state between steps, so a run split at ``k0`` is bit-identical to
  one call), so each probe starts at the trunk's state at ``k0`` and the
  prefix's failure checks are read off masks computed once;
- after the push it runs compiled stretches and keeps only ``q``, the ZMP and
  the vertical ground force; body points are evaluated at the same 100 Hz rows
  as :func:`~zmpguard.runtime.simulate.simulate` (one mapped C call);
- with ``stop_at_failure`` (the default) it stops as soon as a failure has
  happened: the verdict's reason is the *earliest* failure, so nothing that
  happens later can change it. The run is checked (ZMP off the foot, no load,
  a joint beyond +-pi, a sampled body point below the ground) after stretches
  that double in length (:data:`FIRST_CHECK_S` after the push, then 2x, 4x, ...
  up to :data:`MAX_CHECK_S`); once one failed, the whole run so far is judged.

The verdict is judged against the real foot exactly as
:func:`~zmpguard.runtime.simulate.summarize` judges it: the same tolerances, the
same sampled rows, the same reasons worded by the same function
(:func:`~zmpguard.runtime.simulate.failure_reason`). ``recovered`` and
``failure`` always equal the summary's (tests check it on many pushes, near the
push limit too). The other fields equal the summary's when the run went to the
end (``decided_at`` equals the duration: every recovered run, and every run with
``stop_at_failure=False``); a run stopped early reports them over the part that
ran.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.running.motors import SaturatingPlant, first_saturation
from zmpguard.runtime.setup.scenario import Push, Scenario
from zmpguard.runtime.running.simulate import (GROUND_TOL, FailureWatch, desired_samples, check_actuators,
                                               compiled_stretches, failure_reason, impulse_schedule, initial_state,
                                               outside_limits, point_sample_rows, point_stride)

__all__ = ["Trunk", "Verdict", "verdict", "FIRST_CHECK_S", "MAX_CHECK_S"]

#: first check (s) after a push for an early failure; later checks double the stretch up
#: to :data:`MAX_CHECK_S` (a failed run runs at most that much past its failure)
FIRST_CHECK_S = 0.01
MAX_CHECK_S = 0.25


@dataclass(frozen=True)
class Verdict:
    """The verdict of one run and what it cost.

    ``recovered`` and ``failure`` are the summary's. ``max_violation_mm`` (past the
    controller's admissible bounds), ``foot_tips_at`` (s, first time the ZMP left the foot),
    ``final_error`` (rad, at the last state that ran), ``min_body_z`` (m), ``diverged``
    and ``foot_loaded`` are the summary's fields over the part of the run that ran,
    ``[0, decided_at]`` s. ``steps_run``: compiled steps this verdict ran (the trunk's
    shared prefix not counted)."""

    recovered: bool
    failure: str | None
    decided_at: float
    max_violation_mm: float
    foot_tips_at: float | None
    final_error: float
    min_body_z: float
    diverged: bool
    foot_loaded: bool
    steps_run: int
    #: first time (s) a joint was beyond its limits (the summary's ``limits_crossed_at``: not a failure,
    #: the welded model has no stops, but a real robot would have hit them), over what ran
    limits_crossed_at: float | None = None
    #: first sample (s) at which a motor was held at its effort limit (the summary's
    #: ``motor_saturated_at``: the plant's motors saturate, the verdict is the saturated run's), over what ran
    motor_saturated_at: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict (JSON-ready)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _first(mask: np.ndarray) -> int | None:
    """Index of the first True (None if none)."""
    if not mask.size:
        return None
    i = int(np.argmax(mask))
    return i if mask[i] else None


class Trunk:
    """The unpushed run of a scenario, kept to judge many pushed variants of it.

    ``base``: the scenario whose pushes are replaced (its own pushes are ignored).
    Holds the states of every step (3n x (N+1) floats: 1.2 MB for humanoid8's 6 s
    run) and masks of the failure checks; build one per task and law, then call
    :meth:`verdict` for each set of pushes. The motors saturate at their effort limits as in
    :func:`~zmpguard.runtime.running.simulate.simulate` (``saturate=False``: the plant without motor limits).
    """

    def __init__(self, build: Any, base: Scenario, first_check: float = FIRST_CHECK_S,
                 max_check: float = MAX_CHECK_S, saturate: bool = True) -> None:
        if list(base.joint_names) != list(build.joint_names):
            raise SimulationError("the scenario was loaded for another robot's joints; load it with this build's "
                                  "joint_names")
        check_actuators(build, base)
        self.build = build
        self.base = base.with_pushes([])
        n, N, dt = build.n, self.base.n_steps, self.base.dt
        self.n, self.N, self.dt = n, N, dt
        self.first_check = max(1, int(round(float(first_check) / dt)))
        self.max_check = max(self.first_check, int(round(float(max_check) / dt)))
        self.des = desired_samples(self.base.trajectory, np.arange(N) * dt)
        self.p = self.base.params(build)
        self.x0 = initial_state(build, self.base.start)
        # the failure checks of simulate()'s summary (the ZMP off the real foot, no load, beyond +-pi, a body
        # point below the ground), one source with closed_loop's stop_after_failure
        self.watch = FailureWatch(build)
        self._r, self._fz = self.watch.r_row, self.watch.fz_row
        self.y_l, self.y_u = self.base.admissible
        self.final = np.asarray(self.base.trajectory.final, dtype=float)
        self.stride = point_stride(dt)
        # the motors saturate at their effort limits, as in simulate() (zmpguard.runtime.running.motors)
        self.sat = SaturatingPlant(build, self.p)
        self._plant = self.sat if saturate else None  # False: the plant without motor limits (comparisons)
        # the saturating plant's mode at each step of the unpushed run (-1: compiled stretches): a pushed
        # run continues the trunk from its push step in the mode the trunk had there, bit for bit
        self.modes = np.full(N, -1, dtype=np.int64)
        xs, lg = self._unpushed()
        self.xs = xs
        m = lg.shape[1]
        # the first state row with a motor held at its limit (None: none)
        t_s, _j = first_saturation(np.arange(xs.shape[1]), xs[2 * n:].T, self.sat.limits)
        self.sat_row = None if t_s is None else int(t_s)
        # the last finite state row (as simulate(): the step that produced a non-finite state is dropped)
        self.n_ok = N if (m == N and np.all(np.isfinite(xs[:, -1]))) else m - 1
        zmp, fz = lg[self._r], lg[self._fz]
        # masks of the whole unpushed run (per step, per state row), read by prefix
        self.off_foot = self._off_foot(zmp)
        self.unloaded = ~(fz > 0)
        self.beyond_pi = np.any(np.abs(xs[:n]) > np.pi, axis=0)
        self.has_limits = bool(build.limits)
        self.beyond_limits = (outside_limits(build, xs[:n]).any(axis=0) if self.has_limits
                              else np.zeros(xs.shape[1], bool))
        self.over = np.maximum.accumulate(np.maximum(zmp - self.y_u, self.y_l - zmp)) if zmp.size else zmp
        diverged = self.n_ok < N
        last = max(self.n_ok, 0) if diverged else N
        self.unpushed = self._judge(last + 1, last, np.zeros((n, 0)), np.zeros(0), np.zeros(0), diverged, True, 0)

    # ------------------------------------------------------------ pieces
    def _unpushed(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xs (3n, m + 1), log (n_log, m))`` of the unpushed run (one compiled call when no motor
        saturates; m < N: it diverged)."""
        xs, lgs = [self.x0[:, None]], []
        for _k, _x, x_s, lg, _ok in compiled_stretches(self.build, self.x0, self.des, self.p, {}, 0, self.N,
                                                       validate=False, saturate=self._plant, modes=self.modes):
            xs.append(x_s[:, 1:])
            lgs.append(lg)
        return (np.asfortranarray(np.concatenate(xs, axis=1)),
                np.asfortranarray(np.concatenate(lgs, axis=1)) if lgs else np.zeros((self.build.n_log, 0)))

    def _off_foot(self, zmp: np.ndarray) -> np.ndarray:
        return self.watch.off_foot(zmp)

    def _body_z(self, q: np.ndarray) -> np.ndarray:
        """z (m) of the body points at the columns of ``q`` (n, k): (B, k), one mapped C call."""
        return self.watch.heights(q)

    def _t(self, i: int | None, k0: int) -> float | None:
        return None if i is None else float((k0 + i) * self.dt)

    def _run(self, pushes: dict[int, np.ndarray], stop_at_failure: bool) -> Verdict:
        """Run from the first push step ``k0`` (from the trunk's state there) and judge."""
        n, N = self.n, self.N
        k0 = min(pushes)
        if self.n_ok < k0:  # the unpushed run diverged before the push: so does this one
            return self.unpushed
        if stop_at_failure and (self.off_foot[:k0].any() or self.unloaded[:k0].any() or self.beyond_pi[:k0].any()):
            # the trunk failed before the push: that earliest failure is the verdict
            return self._judge(k0, k0 - 1, np.zeros((n, 0)), np.zeros(0), np.zeros(0), False, False, 0)
        # the saturating plant's mode at k0 is the trunk's there (a run from step 0 is the trunk up to k0)
        mode = int(self.modes[k0]) if self._plant is not None and self.modes[k0] >= 0 else None
        x = self.xs[:, k0]
        qs, zs, fzs = [x[:n, None]], [], []  # row k0 (a push changes velocities only), then rows k0+1..
        t_sat = None
        check = {"at": k0 + self.first_check, "grow": self.first_check, "from": 0, "row": k0 + 1}
        n_ok: int | None = None
        steps = 0
        for k, _x, xs, lg, ok in compiled_stretches(self.build, x, self.des, self.p, pushes, k0,
                                                    N, (lambda k: check["at"]) if stop_at_failure else None,
                                                    validate=False, saturate=self._plant, mode=mode):
            m = lg.shape[1]
            steps += m
            if t_sat is None:
                t_sat, _j = first_saturation((k + 1 + np.arange(xs.shape[1] - 1)) * self.dt, xs[2 * n:, 1:].T,
                                             self.sat.limits)
            qs.append(xs[:n, 1:])
            zs.append(lg[self._r])
            fzs.append(lg[self._fz])
            if not ok:
                n_ok = k + m - 1  # the last finite state row (as in simulate())
                break
            if stop_at_failure and k + m == check["at"]:
                c = check["from"]
                if self.watch.first(np.concatenate(zs[c:]), np.concatenate(fzs[c:]), 0,
                                    np.concatenate(qs[c + 1:], axis=1), check["row"], self.stride) is not None:
                    break
                check["grow"] = min(2 * check["grow"], self.max_check)
                check["at"] = k + m + check["grow"]
                check["from"], check["row"] = len(zs), k + m + 1
        q_post = np.concatenate(qs, axis=1)
        z_post, f_post = np.concatenate(zs) if zs else np.zeros(0), np.concatenate(fzs) if fzs else np.zeros(0)
        if n_ok is not None:
            if n_ok < k0:  # pragma: no cover - a finite state whose very first step returned nothing
                raise SimulationError(f"the run stopped at step {n_ok + 1} before its push at step {k0}")
            q_post, z_post, f_post = q_post[:, :n_ok - k0 + 1], z_post[:n_ok - k0], f_post[:n_ok - k0]
            return self._judge(k0, n_ok, q_post, z_post, f_post, True, True, steps, t_sat)
        last = k0 + q_post.shape[1] - 1
        return self._judge(k0, last, q_post, z_post, f_post, False, last == N, steps, t_sat)

    def _judge(self, k0: int, last: int, q_post: np.ndarray, z_post: np.ndarray, f_post: np.ndarray,
               diverged: bool, to_end: bool, steps: int, t_sat_post: float | None = None) -> Verdict:
        """Judge the run of state rows ``0..last`` and steps ``0..(last - 1)`` (on divergence)
        or up to what ran: rows and steps before ``k0`` from the trunk, from ``k0`` on the
        pieces (``q_post`` rows k0.., ``z_post``/``f_post`` steps k0..). ``to_end``: the run
        went to its end (or diverged), so the whole summary applies. ``t_sat_post``: the pieces' first
        motor saturation (s; rows k0 + 1..)."""
        n, dt = self.n, self.dt
        pre_steps = min(k0, last if to_end or q_post.shape[1] else k0)
        pre_rows = min(k0, last + 1)
        # the step-wise checks, the trunk's prefix first
        t_tip = self._t(_first(self.off_foot[:pre_steps]), 0)
        if t_tip is None:
            t_tip = self._t(_first(self._off_foot(z_post)), k0)
        t_unl = self._t(_first(self.unloaded[:pre_steps]), 0)
        if t_unl is None:
            t_unl = self._t(_first(~(f_post > 0)), k0)
        t_pi = self._t(_first(self.beyond_pi[:pre_rows]), 0)
        if t_pi is None and q_post.shape[1]:
            t_pi = self._t(_first(np.any(np.abs(q_post) > np.pi, axis=0)), k0)
        t_lim = self._t(_first(self.beyond_limits[:pre_rows]), 0)
        if t_lim is None and q_post.shape[1] and self.has_limits:
            t_lim = self._t(_first(outside_limits(self.build, q_post).any(axis=0)), k0)
        # body points at simulate()'s sampled rows (with the last row when the run ran to its end)
        rows = point_sample_rows(last, dt) if to_end else np.arange(0, last + 1, self.stride)
        r_pre, r_post = rows[rows < k0], rows[rows >= k0]
        bz = self._body_z(np.concatenate([self.xs[:n, r_pre], q_post[:, r_post - k0]], axis=1))
        i_gnd = _first(np.any(bz < -GROUND_TOL, axis=0))
        t_gnd = float(rows[i_gnd] * dt) if i_gnd is not None else None
        q_last = q_post[:, last - k0] if last >= k0 else self.xs[:n, last]
        finite = bool(np.all(np.isfinite(self.xs[:n, :pre_rows]))) and bool(np.all(np.isfinite(q_post)))
        final_error = float(np.max(np.abs(q_last - self.final)))
        diverged_at = float((last + 1) * dt) if diverged else None
        t_div = diverged_at if diverged_at is not None else (None if finite else float(last * dt))
        failure = failure_reason(t_div, t_tip, t_unl, t_gnd, t_pi, final_error if to_end else 0.0)
        if failure is None and not to_end:  # pragma: no cover - a run stops early only on a failure
            raise AssertionError("a run stopped early without a failure")
        # by-products over what ran
        n_steps = pre_steps + z_post.size
        over = float(self.over[pre_steps - 1]) if pre_steps > 0 else -math.inf
        if z_post.size:
            over = max(over, float(np.max(np.maximum(z_post - self.y_u, self.y_l - z_post))))
        loaded = _first(self.unloaded[:pre_steps]) is None and not bool(np.any(~(f_post > 0)))
        return Verdict(recovered=failure is None, failure=failure,
                       decided_at=float(self.base.duration) if to_end and not diverged else float(last * dt),
                       max_violation_mm=max(0.0, over) * 1e3 if n_steps else 0.0, foot_tips_at=t_tip,
                       final_error=final_error, min_body_z=float(np.nanmin(bz)) if bz.size else 0.0,
                       diverged=diverged, foot_loaded=loaded, steps_run=steps, limits_crossed_at=t_lim,
                       motor_saturated_at=(float(self.sat_row * dt) if self.sat_row is not None
                                           and self.sat_row <= min(k0, last) else t_sat_post))

    # ------------------------------------------------------------ public
    def verdict(self, pushes: Sequence[Push], stop_at_failure: bool = True) -> Verdict:
        """The verdict of the base scenario with ``pushes`` (replacing its own)."""
        sched = impulse_schedule(self.build, self.base.with_pushes(pushes))
        if not sched:
            return self.unpushed
        return self._run(sched, stop_at_failure)


def verdict(build: Any, scenario: Scenario, stop_at_failure: bool = True) -> Verdict:
    """The verdict of ``scenario`` (with its pushes) without its time series: one
    :class:`Trunk` for this run alone (a study builds one and reuses it)."""
    return Trunk(build, scenario).verdict(scenario.pushes, stop_at_failure)
