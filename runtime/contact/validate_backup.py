"""The stepping backup on real contact: MuJoCo with both feet free (:mod:`zmpguard.runtime.running.backup`).

The robot of :mod:`zmpguard.runtime.contact.mjcf` with a sole box on the stepping foot
(``swing_sole``): the stance foot free in the sagittal plane, the stepping foot a link like any other,
both soles colliding with the floor. The controllers are the backup build's compiled ones, driven by
MuJoCo's measured joint angles and rates, the motor state ``tau' = v - K tau`` integrated exactly
inside (``v`` held over the control step; MuJoCo gets each sub-step's mean torque):

1. the one-foot controller (:class:`~zmpguard.runtime.running.controller.Controller`) until its
   failure criterion predicts a failure (the flag held for ``FAIL_DWELL``) at or after the first
   push (the trigger, ``backup_at``; with ``trigger:
   capture`` also when the capture point leaves the stance foot, as in the own plant's run: the
   capture point of the state the ground brings the body to, :func:`foot_stopped_rates`, since the
   measured joint rates leave out the stance foot's own motion right after a push, and with them
   about 3 cm of capture point per 0.1 rad/s of foot pitch rate);
2. the landing planned by the model from the measured state (the same planner as the own plant:
   :func:`~zmpguard.runtime.running.backup.plan_landing` and the model's swing rollouts), then the
   swing controller;
3. touchdown (``touchdown_at``) when the stepping sole first carries load in MuJoCo; from then on
   the double-support controller, its sole held at the measured pose ``phi(q)`` (stance foot frame)
   of that instant;
4. to the end.

Per run: the stance foot's pitch and the heel/toe lift of both soles, the stepping sole's slip after
touchdown (mm), the touchdown impulse (N s, the stepping sole's normal contact force integrated over
the first 30 ms) and the largest normal force, each sole's centre of pressure, and the verdict:
``recovered`` when no link other than the two soles touched the floor, the stance foot never pitched
past ``TIP_PITCH_DEG``, MuJoCo stayed stable, and at the end both soles lie flat (ends within
``FLAT_LIFT`` of the floor), the joints are still (``STILL_SPEED``) and in the standing posture
(``RECOVERY_TOL``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from zmpguard.runtime.contact.mjcf import FLOOR_GEOM, SOLE_GEOM, SWING_SOLE_GEOM, ContactSettings
from zmpguard.runtime.contact.validate import FLAT_LIFT, TIP_PITCH_DEG, MujocoEngine
from zmpguard.runtime.params import split
from zmpguard.runtime.running.backup import (STILL_SPEED, BackupSettings, HybridRun, as_vector, lift_trajectory,
                                             plan_landing, refine_landing, shift_params, shift_reference, sole_length,
                                             standing_posture, step_params, stepping_joints, swing_trajectory)
from zmpguard.runtime.running.controller import Controller, motor_constants
from zmpguard.runtime.running.criterion import dwell_steps
from zmpguard.runtime.running.motors import TORQUE_TOL, beyond_effort, effort_limits
from zmpguard.runtime.running.simulate import POINT_PERIOD, RECOVERY_TOL

__all__ = ["validate_backup", "foot_stopped_rates", "TOUCHDOWN_IMPULSE_WINDOW", "ANCHOR_TOL", "ANCHOR_SPEED", "LIFT_CLEAR", "mujoco_backup_result",
           "load_mujoco_backup_result", "is_mujoco_backup_npz",
           "save_mujoco_backup",
           "load_mujoco_backup"]

#: the touchdown impulse is the stepping sole's normal force integrated over this (s) from first contact
TOUCHDOWN_IMPULSE_WINDOW = 0.03
#: in double support the held sole pose follows the measured one once they differ by this (m, rad): the
#: soft contact settles about 3 mm after first contact and the soles slip a few mm apart under the load;
#: the standing posture of the pose first touched is then out of the closed chain's reach (at 40 N s
#: from behind it ended 0.0106 rad from it, still, both feet flat)
ANCHOR_TOL = 5e-4
#: ... and the joints are this still (rad/s)
ANCHOR_SPEED = 0.05
#: after the return's lift-off (s) the stepping sole must be off the floor (its contact may linger this long)
LIFT_CLEAR = 0.02


def _mean_torque(tau0: np.ndarray, v: np.ndarray, K: np.ndarray, s0: float, s1: float) -> np.ndarray:
    """Mean over [s0, s1] of ``tau(s) = v/K + (tau0 - v/K) exp(-K s)`` (N m)."""
    a = v / K
    return a + (tau0 - a) * (np.exp(-K * s0) - np.exp(-K * s1)) / (K * (s1 - s0))


def foot_stopped_rates(eng: MujocoEngine) -> np.ndarray:
    """The joint rates (rad/s, the build's joint order) once the ground has stopped the stance foot:
    the plastic impact on the foot's three free coordinates, ``M (v+ - v) = J^T Lambda``, ``J v+ = 0``
    (``J`` selects them; ``M`` MuJoCo's joint-space inertia of the present state).

    Why: the planner's model welds the stance foot. Right after a short push on real (soft)
    contact the foot still moves (at 55 N s over 1 ms, mid-foot: 0.085 rad/s of pitch, 3 cm of
    capture point at a 1 m CoM height), and the measured joint rates leave that motion out. The
    ground takes it out of the foot within about 10 ms and hands it to the body, which is the state
    the step has to catch."""
    mj, m, d = eng.mj, eng.model, eng.data
    mj.mj_forward(m, d)  # the inertia of the present state (no time step)
    M = np.zeros((m.nv, m.nv))
    if hasattr(d, "qM"):  # MuJoCo < 3.3: mj_fullM(m, dst, qM)
        mj.mj_fullM(m, M, d.qM)
    else:
        mj.mj_fullM(m, d, M)
    J = np.zeros((len(eng.fv), m.nv))
    J[np.arange(len(eng.fv)), eng.fv] = 1.0
    MiJt = np.linalg.solve(M, J.T)
    v = d.qvel.copy()
    v_plus = v - MiJt @ np.linalg.solve(J @ MiJt, J @ v)
    return v_plus[eng.vadr]


def validate_backup(build: Any, scenario: Any, settings: Any = None,
                    contact: ContactSettings | None = None, series: dict[str, np.ndarray] | None = None,
                    progress: Any = None) -> dict[str, Any]:
    """Run ``scenario`` with the stepping backup on MuJoCo (module docstring); returns the summary.

    ``series``, when given a dict, receives per control step (N rows, NaN after the run stopped):
    ``t`` (s), ``mode`` (0 one foot, 1 swing, 2 double support), ``pitch`` (deg, the stance foot's,
    signed: > 0 the toe down), MuJoCo's ``cop_s``, ``fz_s`` (the stance sole's centre of pressure, m
    in its frame, and normal force, N) and ``cop_sw``, ``fz_sw`` (the stepping sole's, m in the world
    and N), and the controller's model of the same (``model_cop_s``, ``model_fz_s``, ``model_cop_sw``,
    ``model_fz_sw``; NaN on one foot), the stepping sole's heel ``sole_x``, ``sole_z`` (m, world), and
    the stance foot's velocity ``foot_vx``, ``foot_vz``, ``foot_w`` (m/s, m/s, rad/s; the welded
    model's controllers assume 0) and pose ``foot`` (N, 3: x, z, pitch; m, m, rad, world), the joint
    angles ``q`` (N, n; rad, the build's joint order), the named points ``points`` (N, 2, P; m, world (x, z),
    every ``POINT_PERIOD``, NaN between), the one-foot controller's capture point ``xi`` (m, from the
    measured joint rates) and, with ``trigger: capture`` after the first push, ``xi_stopped`` (m, the
    one the trigger watches: of the state the ground brings the body to, :func:`foot_stopped_rates`).
    ``progress(done, total)`` is called every 100 control steps."""
    st = settings or scenario.backup or BackupSettings()
    contact = contact or ContactSettings(friction=scenario.friction)
    eng = MujocoEngine(build, contact, swing_sole=build.manifest["swing_foot"])
    mj, m, d = eng.mj, eng.model, eng.data
    n, N, dt = build.n, scenario.n_steps, scenario.dt
    h = float(m.opt.timestep)
    S = int(round(dt / h))
    K = motor_constants(build)
    sw_geom, floor, sole_geom = m.geom(SWING_SOLE_GEOM).id, m.geom(FLOOR_GEOM).id, m.geom(SOLE_GEOM).id
    sw_body = int(m.geom_bodyid[sw_geom])
    L = sole_length(build)
    sfp = build.manifest["swing_foot"]
    lk = next(x for x in build.description["links"] if x["name"] == sfp["link"])
    hx, hz = (float(c) for c in lk["points"][sfp["heel"]])
    eng.place(scenario.start)
    # the estimator's model is the welded single stance, which the step leaves: the backup's runs are those
    # of the model as described (zmpguard.runtime.setup.estimation)
    ctl = Controller(build, scenario.with_estimation(None), record=False)
    ctl.reset(scenario.start)
    pulses = []
    for p in scenario.pushes:
        k0, mm = p.steps(dt)
        pulses.append((k0, mm, p.point, np.asarray(p.impulse, float) / (mm * dt)))
    p0 = min((p.t for p in scenario.pushes), default=0.0)
    lay = [(str(a), int(b)) for a, b in build.manifest["layouts"]["step_log"]]
    # trigger: capture also fires on the capture point off the stance foot, as in the own plant's run
    names = [nm for nm, _ in build.log_layout]
    i_xi = sum(sz for _, sz in build.log_layout[:names.index("xi")]) if "xi" in names else None
    heel, toe = (float(x) for x in build.support)
    f_sw, f_ds = build.function("swing_controller"), build.function("ds_controller")
    sole_fn = build.function("sole")
    phase, tau = 0, None
    motor = np.full((N, n), np.nan)
    effort = effort_limits(build.description)
    legs = stepping_joints(build)
    fail_run, fail_k = 0, dwell_steps(dt)
    t_b = t_td = None
    x_land = q_stand = None
    plans: list[tuple[float, float]] = []
    ps = des = sw_des = None
    kb = 0
    anchors = 0
    t_ret = t_lo = t_one = again_at = None
    k_lo = 0
    lift_des = None
    pitch, lift_s, lift_w, slip, fz_w = (np.full(N + 1, np.nan) for _ in range(5))
    other_at = None
    imp_td, fmax_td = 0.0, 0.0
    x_td_world = None
    t0 = time.perf_counter()
    diverged_at = None
    rows = {key: np.full(N, np.nan) for key in ("t", "mode", "pitch", "cop_s", "fz_s", "cop_sw", "fz_sw", "model_cop_s",
                                                 "model_fz_s", "model_cop_sw", "model_fz_sw", "sole_x", "sole_z",
                                                 "foot_vx", "foot_vz", "foot_w", "xi", "xi_stopped")}
    rows["q"] = np.full((N, n), np.nan)
    rows["foot"] = np.full((N, 3), np.nan)
    rows["points"] = np.full((N, 2, len(build.point_names)), np.nan)  # world, every POINT_PERIOD (NaN between)
    stride = max(1, int(round(POINT_PERIOD / dt)))
    ps0 = step_params(build, scenario, st, np.zeros(3), swing=True, omega=1.0)  # (xi does not depend on them)
    for k in range(N):
        t = k * dt
        if progress is not None and k % 100 == 0:
            progress(k, N)
        q, qd = d.qpos[eng.qadr].copy(), d.qvel[eng.vadr].copy()
        xf, zf, th = eng.foot()
        pitch[k] = abs(math.degrees(th))
        hzw, tzw = eng.end_heights()
        lift_s[k] = max(hzw, tzw, 0.0)
        # the stepping sole's ends in the world (its body pose)
        R = d.xmat[sw_body].reshape(3, 3)
        ends = [d.xpos[sw_body] + R @ np.array([x_, 0.0, hz]) for x_ in (hx, hx + L)]
        lift_w[k] = max(ends[0][2], ends[1][2], 0.0)
        # contacts: the stepping sole's normal force, any other link on the floor
        f6 = np.zeros(6)
        fz = mom_w = 0.0
        for i in range(d.ncon):
            con = d.contact[i]
            g = {int(con.geom1), int(con.geom2)}
            if floor not in g:
                continue
            if sw_geom in g:
                mj.mj_contactForce(m, d, i, f6)
                fz += f6[0]
                mom_w += float(con.pos[0]) * f6[0]
            elif sole_geom not in g and other_at is None and t >= 0:
                other_at = t
        fz_w[k] = fz
        if series is not None:
            cs, fs, *_ = eng.cop()
            rows["t"][k], rows["mode"][k], rows["pitch"][k] = t, (0 if phase == 4 else phase), math.degrees(th)
            rows["cop_s"][k], rows["fz_s"][k], rows["fz_sw"][k] = cs, fs, fz
            rows["cop_sw"][k] = mom_w / fz if fz > 1e-9 else np.nan
            rows["sole_x"][k], rows["sole_z"][k] = ends[0][0], ends[0][2]
            rows["foot_vx"][k], rows["foot_vz"][k], rows["foot_w"][k] = d.qvel[eng.fv]
            rows["q"][k], rows["foot"][k] = q, (xf, zf, th)
            if k % stride == 0:
                rows["points"][k] = eng.points()
        if phase == 1 and fz > 1e-6:  # touchdown: the stepping sole carries load
            phase, t_td = 2, t
            phi0 = as_vector(sole_fn(q)[0])
            q_stand, _err = standing_posture(build, q_stand, phi0, st.knee, st.step_knee, st.com_share)
            ps = step_params(build, scenario, st, phi0, omega=omega)
            des = np.zeros(4 * n + 12)
            des[:n] = q_stand
            x_td_world = (ends[0][0], ends[0][2])
        if phase == 2 and st.return_after > 0 and t_ret is None and t >= t_td + st.return_after - 1e-12:
            # the return: shift the weight onto the stance foot (shift_params, on shift_reference's quintic)
            ps, q_shift = shift_params(build, scenario, st, phi0, q_stand, omega)
            t_ret = t
        if phase == 2 and t_ret is not None:
            des[:4 * n] = shift_reference(q_stand, q_shift, st.shift_time, t - t_ret)
        if phase == 3 and t >= t_lo + st.return_time - 1e-12:
            # back on one leg: the scenario's own controller from the measured state and the motor state
            phase, t_one = 4, t
            ctl.reset(q, qd, tau)
        if phase == 4:
            v = None
            ctl.step_v(t, q, qd)
        if phase == 0:
            v = None
            ctl.step_v(t, q, qd)
            off = False
            if st.trigger == "capture" and t >= p0 - 1e-12:
                # the capture point of the state the ground brings the body to (foot_stopped_rates): the
                # measured joint rates leave out the stance foot's own motion after a push
                xs = np.r_[q, foot_stopped_rates(eng), ctl.tau]
                xi_now = float(split(as_vector(f_sw(xs, np.zeros(4 * n + 12), ps0)[1]), lay)["xi"][0])
                off = not heel <= xi_now <= toe
                rows["xi_stopped"][k] = xi_now
            if series is not None and i_xi is not None:
                rows["xi"][k] = float(ctl.log_vector[i_xi])
            fail_run = fail_run + 1 if ctl.failing else 0  # the criterion's prediction: held FAIL_DWELL
            # or the one-foot controller would drive a motor past its limit within this step (as the own plant's)
            sat = bool(np.any(np.abs(ctl.torque(dt, dt)) > effort + TORQUE_TOL))
            # not while a push has flung the stepping leg (BACKUP_KEYS' flung_speed), as on the own plant
            flung = st.flung_speed > 0 and float(np.abs(qd[legs]).max()) > st.flung_speed
            if t >= p0 - 1e-12 and (fail_run >= fail_k or off or sat) and not flung:
                phase, t_b, kb = 1, t, k
                tau = ctl.tau.copy()
                # the plan starts from the state the ground brings the body to (foot_stopped_rates)
                x0 = np.r_[q, foot_stopped_rates(eng), tau]
                lg = split(as_vector(f_sw(x0, np.zeros(4 * n + 12), step_params(build, scenario, st, np.zeros(3),
                                                                                 swing=True, omega=1.0))[1]), lay)
                # (the log's xi and omega0 do not depend on the parameters' cp_omega)
                omega = float(lg["omega0"][0])  # the pendulum rate at the trigger, as the own plant's run holds it
                run = HybridRun(build, scenario, st, k, x0, omega)
                x_land, q_stand, _ = plan_landing(build, st, float(lg["xi"][0]), omega, q, *scenario.admissible)
                x_land, q_stand, _xi, plans = refine_landing(run, x_land, q_stand, float(lg["xi"][0]))
                tt = np.arange(N - k + 1) * dt
                sw_des = swing_trajectory(tt, st.swing_time, run.phi, run.phid, run.phidd, x_land,
                                          st.touchdown_speed, st.lift)
                ps = step_params(build, scenario, st, np.array([x_land, 0.0, 0.0]), swing=True, omega=omega)
                des = np.zeros(4 * n + 12)
                des[:n] = q_stand
        if 1 <= phase <= 3:
            if phase == 1:
                des[4 * n:] = sw_des[:, k - kb]
                v, lg_k = f_sw(np.r_[q, qd, tau], des, ps)
            elif phase == 3:
                des[4 * n:] = lift_des[:, k - k_lo]
                v, lg_k = f_sw(np.r_[q, qd, tau], des, ps)
            else:
                # the sole is where the ground holds it: once the robot has come to rest (joint speeds below
                # ANCHOR_SPEED) with the measured pose ANCHOR_TOL from the held one (the soft contact settled,
                # slip), hold it there and stand for it (the posture for the old pose is out of the closed
                # chain's reach). Not during the transient: the stance foot's compliance moves the measured
                # pose then, and a target that follows it tipped the stance foot at 40 N s from behind
                phi_m = as_vector(sole_fn(q)[0])
                if t_ret is None and np.abs(qd).max() < ANCHOR_SPEED and np.abs(phi_m - phi0).max() > ANCHOR_TOL:
                    phi0 = phi_m
                    q_stand, _err = standing_posture(build, q_stand, phi0, st.knee, st.step_knee, st.com_share)
                    ps = step_params(build, scenario, st, phi0, omega=omega)
                    des[:n] = q_stand
                    anchors += 1
                v, lg_k = f_ds(np.r_[q, qd, tau], des, ps)
                if (t_ret is not None and t - t_ret >= st.shift_time - 1e-12
                        and split(as_vector(lg_k), lay)["fz_sw"][0] <= st.liftoff_load):
                    # lift-off: the model's stepping sole carries (about) nothing; the swing controller lifts it
                    # from the measured state to its pose in the scenario's final posture (as the own plant)
                    phase, t_lo, k_lo = 3, t, k
                    q_fin = np.asarray(scenario.trajectory.final, float)
                    qdd0 = as_vector(build.function("forward_dynamics")(q, qd, tau))
                    phi, phid, phidd = (as_vector(a) for a in build.function("sole_rates")(q, qd, qdd0))
                    lift_des = lift_trajectory(np.arange(N - k + 1) * dt, st.return_time, phi, phid, phidd,
                                               as_vector(sole_fn(q_fin)[0]), st.lift)
                    ps = step_params(build, scenario, dataclasses.replace(st, swing_reach=0.0),
                                     as_vector(sole_fn(q_fin)[0]), swing=True, omega=omega)
                    des[:n], des[n:4 * n] = q_fin, 0.0
                    des[4 * n:] = lift_des[:, 0]
                    v, lg_k = f_sw(np.r_[q, qd, tau], des, ps)
            if series is not None:
                Lk = split(as_vector(lg_k), lay)
                for key in ("cop_s", "fz_s", "cop_sw", "fz_sw"):
                    rows["model_" + key][k] = Lk[key][0]
            v = as_vector(v)
        if t_lo is not None and t >= t_lo + LIFT_CLEAR and fz > 1e-6 and again_at is None:
            again_at = t
        if t_td is not None and t_lo is None:
            slip[k] = abs(ends[0][0] - x_td_world[0])
            if t - t_td < TOUCHDOWN_IMPULSE_WINDOW:
                imp_td += fz * dt
                fmax_td = max(fmax_td, fz)
        active = [(pt, F) for (k0, mm, pt, F) in pulses if k0 <= k < k0 + mm]
        motor[k] = ctl.tau if v is None else tau  # the motors' torque at the step's start
        for j in range(S):
            d.qfrc_applied[:] = 0.0
            # the motors saturate at their effort limits: MuJoCo gets at most what a motor gives
            d.qfrc_applied[eng.vadr] = np.clip(ctl.torque(j * h, (j + 1) * h) if v is None else
                                               _mean_torque(tau, v, K, j * h, (j + 1) * h), -effort, effort)
            if active:
                mj.mj_kinematics(m, d)
                for pt, F in active:
                    eng.apply_force(pt, F)
            mj.mj_step(m, d)
        if v is not None:  # the motor state, exactly, with v held
            tau = v / K + (tau - v / K) * np.exp(-K * dt)
        if not np.all(np.isfinite(d.qpos)) or d.warning[int(mj.mjtWarning.mjWARN_BADQACC)].number > 0:
            diverged_at = float((k + 1) * dt)
            break
        if pitch[k] > 15.0:
            break
    K_end = k + 1
    if series is not None:
        series.update(rows)
    q, qd = d.qpos[eng.qadr], d.qvel[eng.vadr]
    final = q_stand if q_stand is not None and t_lo is None else scenario.trajectory.final
    final_error = float(np.max(np.abs(q - final)))
    final_speed = float(np.max(np.abs(qd)))
    hzw, tzw = eng.end_heights()
    R = d.xmat[sw_body].reshape(3, 3)
    ends = [d.xpos[sw_body] + R @ np.array([x_, 0.0, hz]) for x_ in (hx, hx + L)]
    # both soles flat on the floor; after a return the stance sole flat and the stepping one off the floor
    flat = max(hzw, tzw) < FLAT_LIFT and (t_td is None or max(ends[0][2], ends[1][2]) < FLAT_LIFT
                                          or (t_lo is not None and min(ends[0][2], ends[1][2]) > FLAT_LIFT))
    tipped = bool(np.nanmax(pitch[:K_end]) > TIP_PITCH_DEG)
    reasons = []
    if diverged_at is not None:
        reasons.append(f"MuJoCo diverged at t = {diverged_at:.3f} s")
    if tipped:
        reasons.append(f"the stance foot tipped (pitch > {TIP_PITCH_DEG:g} deg) at t = "
                       f"{float(np.flatnonzero(pitch > TIP_PITCH_DEG)[0]) * dt:.3f} s")
    if other_at is not None:
        reasons.append(f"a link other than the soles touched the floor at t = {other_at:.3f} s")
    if again_at is not None:
        reasons.append(f"the lifted stepping sole touched the floor again at t = {again_at:.3f} s")
    if t_ret is not None and t_lo is None:
        reasons.append("no lift-off in the return: the stepping sole still carried load at the end")
    # the motors saturated (MuJoCo applied their limit, not what the controller asked): reported, its consequence
    # is what the verdict judges
    t_motor, _text = beyond_effort(np.arange(N) * dt, motor[:K_end], build.description, list(build.joint_names))
    if not reasons and not flat:
        reasons.append("a sole is not flat on the floor at the end")
    if not reasons and final_error >= RECOVERY_TOL:
        reasons.append(f"final posture error {final_error:.3g} rad >= {RECOVERY_TOL} rad")
    if not reasons and final_speed >= STILL_SPEED:
        reasons.append(f"not standing still at the end (joint speed {final_speed:.3g} rad/s)")
    tt_ = np.arange(N + 1) * dt  # double support: from touchdown to the return's lift-off
    ds = (tt_ >= (t_td if t_td is not None else np.inf)) & (tt_ < (t_lo if t_lo is not None else np.inf))
    return {
        "engine": "mujoco", "scenario": scenario.name, "backup_at": t_b, "touchdown_at": t_td,
        "step_length": float(x_td_world[0] - xf - build.support[0]) if x_td_world is not None else None,
        "planned_landing": x_land, "plans": [[float(a), float(b)] for a, b in plans], "touchdown_impulse_Ns": imp_td, "touchdown_peak_force_N": fmax_td,
        "max_stance_pitch_deg": float(np.nanmax(pitch[:K_end])),
        "max_stance_lift_mm": float(np.nanmax(lift_s[:K_end])) * 1e3,
        "max_step_lift_after_touchdown_mm": float(np.nanmax(lift_w[:K_end][ds[:K_end]])) * 1e3 if ds[:K_end].any()
        else None,
        "step_slip_mm": float(np.nanmax(slip[:K_end])) * 1e3 if np.isfinite(slip[:K_end]).any() else None,
        "final_error": final_error, "final_speed": final_speed, "final_posture": [float(x) for x in final],
        "reanchored": anchors, "return_at": t_ret, "liftoff_at": t_lo, "returned_at": t_one,
        "returned": t_lo is not None,
        "both_feet_flat": bool(flat and t_td is not None and t_lo is None),
        "recovered": not reasons and (t_td is not None or t_b is None), "failure": reasons[0] if reasons else
        (None if t_td is not None or t_b is None else "no touchdown"), "wall_s": time.perf_counter() - t0,
        "contact": contact.to_dict(), "sole_length": L, "support": [heel, toe],
        "landed_heel": float(x_td_world[0]) if x_td_world is not None else None, "motor_saturated_at": t_motor,
    }



def save_mujoco_backup(out_dir: "str | Path", stem: str, series: dict[str, np.ndarray], summary: dict[str, Any],
                       scenario: Any, build: Any = None) -> dict[str, "Path"]:
    """Write ``<stem>.npz`` (every series of :func:`validate_backup`, the scenario and the summary as
    JSON; ``engine`` = ``mujoco_backup``; with ``build`` also its joint and point names, stick-figure
    segments and description, which :func:`mujoco_backup_result` needs) and ``<stem>.json`` (the
    summary), both or neither."""
    import json
    from pathlib import Path

    from zmpguard.runtime.files import atomic_write, publish_together

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(v) for k, v in series.items()}
    arrays["engine"] = np.array("mujoco_backup")
    arrays["scenario_json"] = np.array(json.dumps(scenario.to_dict()))
    arrays["summary_json"] = np.array(json.dumps(summary))
    if build is not None:
        arrays["joint_names"] = np.array(list(build.joint_names))
        arrays["point_names"] = np.array(list(build.point_names))
        arrays["segments"] = np.asarray(getattr(build, "segments", []), int).reshape(-1, 2)
        arrays["description_json"] = np.array(json.dumps(dict(build.description)))
    paths = {"npz": out / f"{stem}.npz", "summary": out / f"{stem}.json"}
    with publish_together():
        atomic_write(paths["npz"], lambda f: np.savez_compressed(f, **arrays), binary=True)
        atomic_write(paths["summary"], lambda f: json.dump(summary, f, indent=2))
    return paths


def load_mujoco_backup(path: "str | Path") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """``(series, summary)`` of a file of :func:`save_mujoco_backup`."""
    import json

    with np.load(path, allow_pickle=False) as z:
        series = {k: z[k] for k in z.files if k not in ("engine", "scenario_json", "summary_json")}
        summary = json.loads(str(z["summary_json"]))
    return series, summary


def is_mujoco_backup_npz(path: "str | Path") -> bool:
    """Whether ``path`` is a file of :func:`save_mujoco_backup` (its ``engine``)."""
    with np.load(path, allow_pickle=False) as z:
        return "engine" in z.files and str(z["engine"]) == "mujoco_backup"


def mujoco_backup_result(series: dict[str, np.ndarray], summary: dict[str, Any], scenario: Any,
                         joint_names: Any, point_names: Any, segments: Any = (),
                         description: dict[str, Any] | None = None) -> Any:
    """A MuJoCo backup run (:func:`validate_backup`'s ``series`` and summary) as a
    :class:`~zmpguard.runtime.running.backup.BackupResult`, for the views (``animate``, ``report``):
    MuJoCo's measured world points and soles' centres of pressure (the stance sole's carried to the
    world by the foot pose), the total centre of pressure their load-weighted mean, the joint angles;
    rates and torques are not recorded (NaN). ``failed_at`` is the time the verdict names."""
    import re

    from zmpguard.runtime.running.backup import BackupResult

    N = len(series["t"])
    t = np.arange(N + 1) * scenario.dt
    pad = lambda a: np.concatenate([a, a[-1:]], axis=0)  # noqa: E731 (the end sample: the last step's)
    foot = series["foot"]
    cop_s_w = foot[:, 0] + series["cop_s"] * np.cos(foot[:, 2])
    fz_s, fz_sw = np.nan_to_num(series["fz_s"]), np.nan_to_num(series["fz_sw"])
    cop_sw = np.where(fz_sw > 1e-9, series["cop_sw"], 0.0)
    tot = fz_s + fz_sw
    zmp = np.where(tot > 1e-9, (np.nan_to_num(cop_s_w) * fz_s + np.nan_to_num(cop_sw) * fz_sw) / np.maximum(tot, 1e-9),
                   np.nan)
    q = pad(series["q"])
    nanq = np.full_like(q, np.nan)
    nan = np.full(N, np.nan)
    fail = summary.get("failure") or ""
    m = re.search(r"t = ([0-9.]+) s", fail)
    summ = {**summary, "failed_at": float(m.group(1)) if m else (float(series["t"][-1]) if fail else None)}
    imp = {"sole": [summary["landed_heel"], 0.0, 0.0]} if summary.get("landed_heel") is not None else {}
    summ["impact"] = imp  # where the views draw the landed sole (world x of its heel)
    res = BackupResult(scenario, [str(x) for x in joint_names], t, q, nanq.copy(), nanq.copy(),
                        np.asarray(series["mode"], float).astype(int), zmp, cop_s_w, cop_sw, series["fz_s"],
                        series["fz_sw"], nan.copy(), nan.copy(), series.get("xi_stopped", nan.copy()),
                        pad(series["points"]), [str(x) for x in point_names], np.asarray(summary["final_posture"]),
                        landing=summary.get("planned_landing"), impact=imp, summary=summ,
                        segments=[list(map(int, sg)) for sg in segments], description=dict(description or {}))
    res.engine = "mujoco"  # the views' titles say so; the points are already in the world (no foot pose to apply)
    return res


def load_mujoco_backup_result(path: "str | Path") -> Any:
    """A file of :func:`save_mujoco_backup` (written with the build) as :func:`mujoco_backup_result`'s
    :class:`~zmpguard.runtime.running.backup.BackupResult`."""
    import json

    from zmpguard.runtime.errors import SimulationError
    from zmpguard.runtime.setup.scenario import load_scenario

    series, summary = load_mujoco_backup(path)
    if "point_names" not in series or "points" not in series:
        raise SimulationError(f"{path}: a MuJoCo backup run without its points (written before they were "
                              "recorded); run zmpguard validate --out again")
    with np.load(path, allow_pickle=False) as z:
        sc_raw = json.loads(str(z["scenario_json"]))
    joints, points = [str(x) for x in series.pop("joint_names")], [str(x) for x in series.pop("point_names")]
    sc = load_scenario(sc_raw, joints, points)
    segs = series.pop("segments", np.zeros((0, 2), int))
    desc = json.loads(str(series.pop("description_json"))) if "description_json" in series else {}
    return mujoco_backup_result(series, summary, sc, joints, points, segs, desc)
