"""The backup the paper asks for (Sec. VI): when ZMP control will not succeed, put the other foot down.

A scenario with a ``backup: {strategy: step}`` block runs as a hybrid system on zmpguard's own
plant (:func:`simulate_backup`), with the compiled functions of a backup build
(``BuildOptions(backup=...)``, :mod:`zmpguard.codegen.step_control`):

1. **One foot.** The scenario's own controller on the welded stance foot (the compiled
   closed loop, the same run as :func:`~zmpguard.runtime.simulate.simulate`).
2. **Trigger** (``backup_at``): the first step at or after the first push at which the failure
   criterion predicts a failure (on the own plant its flag itself, ``OWN_PLANT_DWELL``; on MuJoCo held
   for ``FAIL_DWELL``: :mod:`zmpguard.runtime.running.criterion`;
   ``trigger: failure``), or also at which the capture point ``xi`` leaves the stance foot
   (``trigger: capture``, the default: the issue's "when the criterion fires, or the capture point
   leaves what the stance foot can hold"; on the first 97 Monte-Carlo pushes both triggers recover
   the same pushes; from behind the flag rises intermittently after the push, so a dwell of 5 ms
   starts the step 70 ms later and 30 N s falls, and on MuJoCo, whose prediction needs the dwell,
   the flag rose 0.5 s late).
3. **Plan.** The capture point at touchdown is predicted by the pendulum with the ZMP held at the
   near edge ``e``: ``xi_td = e + (xi - e) exp(omega0 T)`` (``T`` = ``swing_time``). The swing sole
   lands centred on it, clipped to ``max_step`` (heel to heel) and at least ``gap`` clear of the
   stance foot: behind it for a capture point behind the heel, in front for one beyond the toe
   (``step_length`` = landing heel - stance heel, signed). The standing posture for the two
   feet (the CoM over the middle between the soles' centres, the trunk upright, the knees bent
   by ``knee``) is solved by Gauss-Newton on the compiled ``stand_residual`` (AD Jacobian) within
   the joint limits; a landing it cannot reach is moved toward the stance foot until it can.
4. **Swing** (``swing_controller``): the stance foot alone, the swing sole on a quintic in each
   of ``(x_h, z_h, z_t)`` from its state at the trigger to the landing pose in ``T`` (arriving at
   ``touchdown_speed`` downward, flat), lifted by ``lift`` midway; the other joints move to the
   standing posture.
5. **Touchdown** (``touchdown_at``): the first time the sole's heel or toe reaches the ground,
   found inside the control step by bisection on the plant's RK4 step of partial length; there
   the plastic impact of the compiled ``touchdown`` (the sole's impulse ``Lambda``, the stance
   foot's, the energy lost) and the switch to the closed chain for the rest of the step.
6. **Double support** (``ds_controller``): the closed chain, the standing posture as target,
   to the end of the run.

**Verdict** (``recovered``), judged against the real feet, never the controller's settings: the
stance foot did not tip (the pivot bound of :mod:`zmpguard.runtime.running.tipping` on its far end's
lift stayed below ``FLAT_LIFT``; ``stance_pivot_lift_mm``, and ``stance_zmp_left_at`` the first sample
with the ZMP off it) and stayed loaded while it was alone; after
touchdown each foot's centre of pressure stayed on that foot, each carried a positive vertical
load (a sole that would be pulled would lift off: the bilateral closed chain is not physical
then), the touchdown impulse pressed the sole down, no body point other than the soles went
below the ground, the joints stayed within +-pi, and at the end the robot stands still (joint
speeds below ``STILL_SPEED``) in the standing posture (error below ``RECOVERY_TOL``), both feet flat
(the closed chain holds both), and no motor needed more than its effort limit (by ``TORQUE_TOL``;
``motor_beyond_effort_at``: a real motor saturates, and neither the own plant nor MuJoCo clips the
torque the controller asks). A run without a trigger is the one-foot run, judged by the same rules
(``summarize(..., tip="pivot")`` and the motors), as is ``one_foot_recovered``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.params import split
from zmpguard.runtime.running.motors import TORQUE_TOL, beyond_effort, effort_limits, hold_torques
from zmpguard.runtime.running.tipping import articulated_inertias, tips_at
from zmpguard.runtime.setup.backup_settings import (BACKUP_DEFAULTS, BACKUP_KEYS, BackupSettings, backup_schema,
                                                     parse_backup)

__all__ = ["TOUCHDOWN_WINDOW", "FLAT_PITCH_DEG", "BACKUP_KEYS", "backup_schema", "BackupSettings", "parse_backup",
           "load_backup_build", "simulate_backup", "BackupResult", "BACKUP_DEFAULTS", "STILL_SPEED", "plan_landing",
           "refine_landing", "standing_posture", "swing_trajectory", "step_params", "sole_length", "stepping_joints",
           "as_vector",
           "HybridRun", "load_backup_result", "is_backup_npz", "lift_trajectory", "shift_params", "SHIFT_COM_WEIGHT",
           "shift_reference", "TORQUE_TOL", "effort_limits", "beyond_effort"]

log = logging.getLogger(__name__)

#: joint speed (rad/s) below which the robot counts as standing still at the end
STILL_SPEED = 0.01
#: after touchdown (s), the stepping sole's load is not judged: the motor torques are continuous,
#: so the closed chain's constraint force right after the impact is the one the swing's torques
#: imply (it may pull); the double-support controller's load row restores it within one control
#: step. The summary reports the largest pull and its impulse in this window
#: (``touchdown_pull_N``, ``touchdown_pull_impulse_Ns``); MuJoCo shows what the real contact does.
TOUCHDOWN_WINDOW = 0.005
#: the stepping sole lands flat when its pitch at touchdown is below this (deg): the plastic impact of
#: :func:`zmpguard.codegen.double_support.impact_function` is that of the whole sole at once
FLAT_PITCH_DEG = 1.0

def load_backup_build(build: Any, settings: Any = None) -> Any:
    """The backup build of ``build``'s robot (``BuildOptions(backup=foot)``, its own key; generated
    and compiled once, like any build); ``build`` itself when it already holds the backup."""
    if "swing_controller" in build.function_names:
        return build
    from zmpguard.codegen.key import BuildOptions
    from zmpguard.runtime.loading.library import load_build

    raw = dict(build.manifest.get("options") or {})
    raw.pop("jobs", None)
    opts = BuildOptions(**{k: (tuple(v) if k == "extra_flags" else v) for k, v in raw.items()})
    opts = dataclasses.replace(opts, backup=(settings.foot if settings is not None else "auto"))
    return load_build(dict(build.description), build.path.parent, options=opts)


# ------------------------------------------------------------------ planning
def _quintic(t: np.ndarray, T: float, x0: float, v0: float, a0: float, x1: float, v1: float,
             a1: float) -> np.ndarray:
    """(4, len(t)): position and its first three derivatives of the quintic from (x0, v0, a0)
    at 0 to (x1, v1, a1) at T (held at the end state after T)."""
    A = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
    b = np.array([x1 - (x0 + v0 * T + a0 * T**2 / 2), v1 - (v0 + a0 * T), a1 - a0])
    c3, c4, c5 = np.linalg.solve(A, b)
    s = np.minimum(t, T)
    p = x0 + v0 * s + a0 * s**2 / 2 + c3 * s**3 + c4 * s**4 + c5 * s**5
    v = v0 + a0 * s + 3 * c3 * s**2 + 4 * c4 * s**3 + 5 * c5 * s**4
    a = a0 + 6 * c3 * s + 12 * c4 * s**2 + 20 * c5 * s**3
    j = 6 * c3 + 24 * c4 * s + 60 * c5 * s**2
    after = t > T
    # past T: extrapolate at the final velocity (the sole keeps descending until it touches)
    p = np.where(after, x1 + v1 * (t - T), p)
    v = np.where(after, v1, v)
    a = np.where(after, 0.0, a)
    j = np.where(after, 0.0, j)
    return np.vstack([p, v, a, j])


def swing_trajectory(t: np.ndarray, T: float, phi: np.ndarray, phid: np.ndarray, phidd: np.ndarray,
                     x_land: float, speed: float, lift: float) -> np.ndarray:
    """(12, len(t)): ``(phi_d, phi'_d, phi''_d, phi'''_d)`` of the sole ``(x_h, z_h, z_t)`` (m) at
    times ``t`` (s from the trigger): quintics from the sole's state to ``(x_land, 0, 0)`` at ``T``
    with a downward speed ``speed`` and a bump ``lift * 16 s^2 (1 - s)^2`` (``s = t / T``) on both
    heights."""
    return _sole_quintics(t, T, phi, phid, phidd, ((x_land, 0.0), (0.0, -speed), (0.0, -speed)), lift)


def lift_trajectory(t: np.ndarray, T: float, phi: np.ndarray, phid: np.ndarray, phidd: np.ndarray,
                    target: np.ndarray, lift: float) -> np.ndarray:
    """(12, len(t)): the return's sole ``(x_h, z_h, z_t)`` (m) from its state at lift-off to the pose
    ``target`` at rest at ``T`` (s, rate and acceleration 0 there: the one-foot controller takes over),
    quintics as :func:`swing_trajectory`'s with the bump ``lift (3125/108) s^2 (1 - s)^3`` (``s = t / T``,
    peak ``lift`` at ``s = 0.4``) on both heights: it lifts at once (a positive acceleration at 0; with
    ``s^3 (1 - s)^3`` the heel dipped 1 mm below the ground after the lift-off) and ends at rest; held at
    ``target`` after ``T``."""
    out = _sole_quintics(t, T, phi, phid, phidd, tuple((float(x), 0.0) for x in target), 0.0)
    if lift > 0:
        s = np.clip(t / T, 0.0, 1.0)
        bump = lift * 3125 / 108 * np.vstack([s**2 - 3 * s**3 + 3 * s**4 - s**5,
                                              (2 * s - 9 * s**2 + 12 * s**3 - 5 * s**4) / T,
                                              (2 - 18 * s + 36 * s**2 - 20 * s**3) / T**2,
                                              (-18 + 72 * s - 60 * s**2) / T**3])
        bump[:, t > T] = 0.0
        for i in (1, 2):
            out[[i, 3 + i, 6 + i, 9 + i], :] += bump
    out[:3, t > T] = np.asarray(target, float)[:, None]
    return out


def _sole_quintics(t: np.ndarray, T: float, phi: np.ndarray, phid: np.ndarray, phidd: np.ndarray,
                   ends: tuple, lift: float) -> np.ndarray:
    """(12, len(t)), rows position, rate, acceleration and jerk of each coordinate: the quintic from
    ``(phi, phid, phidd)`` to ``(x1, v1, 0)`` at ``T`` of ``ends[i] = (x1, v1)``, the bump on the heights."""
    out = np.zeros((12, len(t)))
    for i, (x1, v1) in enumerate(ends):
        seg = _quintic(t, T, float(phi[i]), float(phid[i]), float(phidd[i]), x1, v1, 0.0)
        if i > 0 and lift > 0:
            s = np.clip(t / T, 0.0, 1.0)
            bump = lift * 16 * np.vstack([s**2 * (1 - s)**2, (2 * s - 6 * s**2 + 4 * s**3) / T,
                                          (2 - 12 * s + 12 * s**2) / T**2, (-12 + 24 * s) / T**3])
            bump[:, t > T] = 0.0
            seg = seg + bump
        out[[i, 3 + i, 6 + i, 9 + i], :] = seg
    return out


def _fn(build: Any, name: str) -> Any:
    return build.function(name)


def as_vector(x: Any) -> np.ndarray:
    """A compiled function's output (or the first of several) as a flat float array."""
    return np.asarray(x[0] if isinstance(x, tuple) else x, float).ravel()


def standing_posture(build: Any, q0: np.ndarray, phi0: np.ndarray, knee: float, step_knee: float | None = None,
                     share: float = 0.5, iters: int = 40, com_weight: float = 1.0) -> tuple[np.ndarray, float]:
    """The standing posture in double support for the sole at ``phi0``: Gauss-Newton on the
    compiled ``stand_residual`` (its Jacobian by AD) from ``q0``, each iterate projected into the
    joint limits (less 0.02 rad). Targets: the sole held (weight 100), the CoM over the middle of
    the soles' centres, the trunk upright, the stance knee bent by ``knee`` and the stepping one by
    ``step_knee`` (default ``knee``), the arm hanging, a light pull toward ``q0``; the CoM's row
    weighs ``com_weight`` (1/m) against the joints' (1/rad). Returns ``(q, sole error)`` (m; above 1e-6 the pose is not reached)."""
    n = build.n
    names = list(build.joint_names)
    lim = np.array(build.limits, float)
    lo, hi = lim[:, 0] + 0.02, lim[:, 1] - 0.02
    f = _fn(build, "stand_residual")
    sf = build.manifest["swing_foot"]
    L = sole_length(build)
    heel, toe = build.support
    cx = (1 - share) * 0.5 * (heel + toe) + share * (float(phi0[0]) + 0.5 * L)
    q_ref = np.array(q0, float).copy()
    w_ref = np.full(n, 0.05)
    # the knees (the joint bending most when the leg shortens: by name where it says so)
    dep = set(sf["dependent"])
    for j, nm in enumerate(names):
        if "knee" in nm:
            kk = (knee if step_knee is None else step_knee) if nm in dep else knee
            q_ref[j] = -kk if hi[j] <= 0.1 else kk
            w_ref[j] = 0.5
        if nm in ("shoulder", "elbow"):
            q_ref[j] = 0.0 if nm == "shoulder" else -0.2
            w_ref[j] = 0.3
    for j in (names.index(d) for d in sf["dependent"]):
        w_ref[j] = 0.0 if "knee" not in names[j] else w_ref[j]
    q = np.clip(np.array(q0, float), lo, hi)
    wc = np.r_[np.full(3, 100.0), com_weight, np.ones(n), 1.0]
    for _ in range(iters):
        r, J = f(q, phi0, cx, q_ref, w_ref, 0.5)
        r, J = np.asarray(r, float).ravel() * wc, np.asarray(J, float) * wc[:, None]
        dq = np.linalg.lstsq(J, -r, rcond=None)[0]
        q = np.clip(q + dq, lo, hi)
        if np.abs(dq).max() < 1e-10:
            break
    sole = _fn(build, "sole")
    for _ in range(8):  # onto the constraint exactly: least-norm Newton steps on phi alone
        ph, Jp = sole(q)
        e = np.asarray(ph, float).ravel() - phi0
        if np.abs(e).max() < 1e-12:
            break
        q = np.clip(q - np.linalg.lstsq(np.asarray(Jp, float), e, rcond=None)[0], lo, hi)
    err = float(np.abs(as_vector(sole(q)) - phi0).max())
    return q, err


def sole_length(build: Any) -> float:
    """The stepping sole's length heel to toe (m) of a backup build."""
    sf = build.manifest["swing_foot"]
    lk = next(lk for lk in build.description["links"] if lk["name"] == sf["link"])
    return float(lk["points"][sf["toe"]][0]) - float(lk["points"][sf["heel"]][0])


def landing_heel(build: Any, settings: BackupSettings, xi: float, omega0: float, remaining: float,
                 y_l: float, y_u: float) -> tuple[float, float]:
    """``(x_heel, xi_td)`` (m): the landing heel for the capture point ``xi`` (m) and pendulum rate
    ``omega0`` (1/s) with ``remaining`` s to touchdown, the ZMP held at the near edge of
    ``[y_l, y_u]``: ``xi_td = e + (xi - e) exp(omega0 remaining)``; the heel ``capture_offset``
    behind ``xi_td`` for a step back (the toe that far in front of it for a step forward),
    clipped to ``max_step`` and ``gap`` (module docstring)."""
    heel, toe = build.support
    L = sole_length(build)
    back = xi < 0.5 * (heel + toe)
    e = y_l if back else y_u
    xi_td = e + (xi - e) * math.exp(omega0 * max(remaining, 0.0))
    if back:
        x_h = min(max(xi_td - settings.capture_offset, heel - settings.max_step), heel - settings.gap - L)
    else:
        x_h = max(min(xi_td + settings.capture_offset - L, heel + settings.max_step), toe + settings.gap)
    return x_h, xi_td


def plan_landing(build: Any, settings: BackupSettings, xi: float, omega0: float, q: np.ndarray,
                 y_l: float, y_u: float) -> tuple[float, np.ndarray, float]:
    """``(x_heel, standing posture, predicted xi at touchdown)`` (m, rad, m): :func:`landing_heel`
    at the trigger, moved toward the stance foot (2 cm at a time) until the standing posture
    (:func:`standing_posture`) reaches it."""
    heel, toe = build.support
    L = sole_length(build)
    x_h, xi_td = landing_heel(build, settings, xi, omega0, settings.swing_time, y_l, y_u)
    back = x_h < heel
    toward = 1.0 if back else -1.0
    limit = heel - settings.gap - L if back else toe + settings.gap
    for _ in range(60):
        qs, err = standing_posture(build, q, np.array([x_h, 0.0, 0.0]), settings.knee, settings.step_knee, settings.com_share)
        if err < 1e-6:
            return x_h, qs, xi_td
        nxt = x_h + toward * 0.02
        if (back and nxt > limit + 1e-12) or (not back and nxt < limit - 1e-12):
            break
        x_h = nxt
    raise SimulationError(f"no reachable landing for the step (capture point {xi:.3f} m): the standing posture "
                          "misses the sole; lower backup.max_step or backup.knee")


# ------------------------------------------------------------------ the run
@dataclass
class BackupResult:
    """A hybrid run (SI units): ``t`` (N + 1), ``q, qd, tau`` at the samples; per step ``mode``
    (0 one foot, 1 swing, 2 double support), ``zmp`` (the total centre of pressure), ``cop_s``,
    ``cop_sw``, ``fz_s``, ``fz_sw``, ``fx_s``, ``fx_sw``, ``xi``; ``points`` (rows, 2, P) at
    ``point_rows``; the summary (``backup_at``, ``touchdown_at``, ``step_length``, the verdict)."""

    scenario: Any
    joint_names: list[str]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    mode: np.ndarray
    zmp: np.ndarray
    cop_s: np.ndarray
    cop_sw: np.ndarray
    fz_s: np.ndarray
    fz_sw: np.ndarray
    fx_s: np.ndarray
    fx_sw: np.ndarray
    xi: np.ndarray
    points: np.ndarray
    point_names: list[str]
    final: np.ndarray
    landing: float | None = None
    impact: dict[str, Any] = field(default_factory=dict)
    relax: np.ndarray | None = None  # per step: the QP's relaxations (0 none, 4 nominal), backup phases
    summary: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    segments: list = field(default_factory=list)  # stick-figure segments (index pairs into points)
    com: np.ndarray | None = None  # (N + 1, 2) world (x, z) of the CoM where points are stored (m), NaN between
    description: dict[str, Any] = field(default_factory=dict)  # the robot description of the build

    @property
    def fz(self) -> np.ndarray:
        """The stance foot's vertical load per step (N; the views' name for it)."""
        return self.fz_s

    def save(self, out_dir: "str | Path", stem: str | None = None) -> dict[str, "Path"]:
        """Write ``<stem>.npz`` (every series, the scenario and the summary) and ``<stem>_summary.json``
        atomically (``stem`` default ``<scenario>_backup``)."""
        import json
        from pathlib import Path

        from zmpguard.runtime.files import atomic_write, publish_together

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = stem or f"{self.scenario.name}_backup"
        arrays = {k: getattr(self, k) for k in ("t", "q", "qd", "tau", "mode", "zmp", "cop_s", "cop_sw", "fz_s",
                                                 "fz_sw", "fx_s", "fx_sw", "xi", "points", "final")}
        if self.relax is not None:
            arrays["relax"] = self.relax
        if self.com is not None:
            arrays["com"] = self.com
        arrays["segments"] = np.asarray(self.segments, int).reshape(-1, 2)
        arrays["description_json"] = np.array(json.dumps(self.description))
        arrays["joint_names"] = np.array(self.joint_names)
        arrays["point_names"] = np.array(self.point_names)
        arrays["scenario_json"] = np.array(json.dumps(self.scenario.to_dict()))
        arrays["summary_json"] = np.array(json.dumps(self.summary))
        paths = {"npz": out / f"{stem}.npz", "summary": out / f"{stem}_summary.json"}
        with publish_together():  # both files, or neither
            atomic_write(paths["npz"], lambda f: np.savez_compressed(f, **arrays), binary=True)
            atomic_write(paths["summary"], lambda f: json.dump(self.summary, f, indent=2))
        return paths


def is_backup_npz(files: Any) -> bool:
    """Whether an ``.npz``'s member names are those of :meth:`BackupResult.save`."""
    return {"cop_sw", "fz_sw", "mode", "summary_json"} <= set(files)


def load_backup_result(path: "str | Path") -> BackupResult:
    """A run written by :meth:`BackupResult.save` (``zmpguard simulate --out`` of a scenario with a
    ``backup:`` block) read back; a file from before the views (no segments) loads without them."""
    import json

    from zmpguard.runtime.setup.scenario import load_scenario

    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise SimulationError(f"{path}: not a readable .npz ({exc}); give a file of zmpguard simulate --out") from None
    with z:
        if not is_backup_npz(z.files):
            raise SimulationError(f"{path}: not a backup run; give a file of zmpguard simulate --out for a scenario "
                                  "with a backup: block")
        joints = [str(x) for x in z["joint_names"]]
        points = [str(x) for x in z["point_names"]]
        sc = load_scenario(json.loads(str(z["scenario_json"])), joints, points)
        arr = {k: np.asarray(z[k]) for k in ("t", "q", "qd", "tau", "zmp", "cop_s", "cop_sw", "fz_s", "fz_sw", "fx_s",
                                             "fx_sw", "xi", "points", "final")}
        summary = json.loads(str(z["summary_json"]))
        res = BackupResult(sc, joints, mode=np.asarray(z["mode"]).astype(int), point_names=points,
                           relax=np.asarray(z["relax"]) if "relax" in z.files else None, summary=summary,
                           impact=summary.get("impact") or {}, landing=summary.get("planned_landing"),
                           segments=np.asarray(z["segments"]).astype(int).tolist() if "segments" in z.files else [],
                           com=np.asarray(z["com"]) if "com" in z.files else None,
                           description=json.loads(str(z["description_json"])) if "description_json" in z.files
                           else {}, **arr)
    return res


def step_params(build: Any, scenario: Any, st: BackupSettings, phi0: np.ndarray, swing: bool = False, *,
                omega: float, beta_min: float = 0.1) -> np.ndarray:
    """The backup controllers' parameters (:func:`zmpguard.codegen.step_control.step_param_layout`) for
    the held sole ``phi0`` (m; in the swing the planned landing): the law's gains and limits, the
    backup's settings, and the capture point's interval (the stance foot in the swing, the hull of
    both soles in double support, each ``cp_inset`` inside the admissible interval); ``omega`` (1/s)
    the capture point's pendulum rate, held constant (:func:`zmpguard.codegen.step_control.capture_terms`);
    ``beta_min`` the floor of each sole's share in the load split's nominal (0 in the return's shift)."""
    n = build.n
    cp = scenario.controller_params(build.description)
    om, fo = (st.swing_omega if swing else st.omega), st.foot_omega
    wts = np.asarray(cp.w, float).copy()
    dep = build.manifest["swing_foot"]["dependent"]
    for j, nm in enumerate(build.joint_names):  # the stance knee carries the body: dear to the correction
        if "knee" in nm and nm not in dep:
            wts[j] *= st.knee_weight
        if nm in dep:  # the stepping leg: dear, so that the correction keeps the sole on its way
            wts[j] = st.leg_weight
    # the projection onto the sole's rows: in the swing the stepping leg moves the sole, the body
    # (trunk, stance leg) as little as it can; in double support every joint by the law's weights
    wf = np.array([1.0 if nm in dep else st.swing_body for nm in build.joint_names]) if swing else wts
    # held while the capture point is not kept: every joint but, in the swing, the stance knee (it lowers
    # the hip, which the step's reach needs)
    held = np.array([0.0 if (swing and "knee" in nm and nm not in dep) else 1.0 for nm in build.joint_names])
    L = sole_length(build)
    heel, toe = (float(x) for x in build.support)
    inset = cp.cp_inset
    if swing:
        # the stance foot, widened toward the planned landing by swing_reach of the way to its far end
        far_lo = min(cp.y_l, float(phi0[0]) + st.margin)
        far_hi = max(cp.y_u, float(phi0[0]) + L - st.margin)
        cp_lo = cp.y_l + inset + st.swing_reach * (far_lo - cp.y_l)
        cp_hi = cp.y_u - inset + st.swing_reach * (far_hi - cp.y_u)
    else:
        m = st.margin
        cp_lo, cp_hi = min(heel, float(phi0[0])) + m + inset, max(toe, float(phi0[0]) + L) - m - inset
    # the stance foot's centre of pressure: the scenario's interval, in double support also margin inside the foot
    y_lo, y_hi = (cp.y_l, cp.y_u) if swing else (max(cp.y_l, heel + st.margin), min(cp.y_u, toe - st.margin))
    vals = {"KP": om**3, "KD": 3 * om**2, "KA": 3 * om, "w": wts, "w_lam": 100.0,
            "KPf": fo**3, "KDf": 3 * fo**2, "KAf": 3 * fo, "y_l": y_lo, "y_u": y_hi, "sw_margin": st.margin,
            "f_min": st.min_normal_force, "mu": st.friction, "phi0": phi0, "alpha": st.baumgarte, "dt": scenario.dt,
            "q_lo": np.array(build.limits)[:, 0], "q_hi": np.array(build.limits)[:, 1],
            "tau_max": np.asarray(cp.tau_max, float), "lam_q": cp.lam_q,
            "qd_max": _speed_limits(build), "lam_v": cp.lam_v, "k_lam": st.load_rate, "beta_min": beta_min,
            "sing_tol": cp.sing_tol, "on": 1.0, "wf": wf, "held": held, "cp_lam": cp.cp_lam,
            "cp_rate": cp.cp_rate if st.capture == "on" else 0.0, "cp_alpha": cp.cp_alpha,
            "cp_hold": cp.cp_hold if st.capture == "on" else 0.0,
            "cp_lo": cp_lo if st.capture == "on" else -BIG_M, "cp_hi": cp_hi if st.capture == "on" else BIG_M,
            "cp_omega": omega}
    lay = [(str(a), int(b)) for a, b in build.manifest["layouts"]["step_param"]]
    return np.concatenate([np.broadcast_to(np.asarray(vals[k], float).ravel(), (s,)) for k, s in lay])


def stepping_joints(build: Any) -> list[int]:
    """The indices (in ``q``) of the stepping leg's joints: those that move the stepping sole alone."""
    dep = build.manifest["swing_foot"]["dependent"]
    return [j for j, nm in enumerate(build.joint_names) if nm in dep]


def _speed_limits(build: Any) -> np.ndarray:
    """The joints' speed limits (rad/s) of the description (1e6 where it has none)."""
    return np.array([float((lk.get("joint") or {}).get("velocity_limit") or 1e6)
                     for lk in build.description["links"][1:]])


#: a capture interval this wide (m) is no condition (``capture: off``)
BIG_M = 1.0e6


def simulate_backup(build: Any, scenario: Any, settings: BackupSettings | None = None) -> BackupResult:
    """Run ``scenario`` as the hybrid system of the module docstring on a backup build
    (:func:`load_backup_build`). ``settings`` default to the scenario's ``backup`` block."""
    from zmpguard.runtime.running.simulate import ZMP_TOL, body_point_indices, simulate, summarize

    st = settings or getattr(scenario, "backup", None) or BackupSettings()
    t0 = time.perf_counter()
    n, N, dt = build.n, scenario.n_steps, scenario.dt
    one = simulate(build, scenario, warn=False, saturate=False)  # its own motor rules (trigger, beyond_effort)
    # the one-foot run under the backup's own verdict (the stance foot by the pivot bound): the comparison
    # with the step is then the step's, not a difference of verdicts
    one_summary = _with_motors(summarize(one, build, one.summary.get("diverged_at"), tip="pivot"), one.t, one.tau,
                               build)
    from zmpguard.runtime.running.criterion import OWN_PLANT_DWELL, dwell_steps, sustained

    # the criterion's prediction on the own plant: the flag itself (OWN_PLANT_DWELL, zmpguard.runtime.running.criterion)
    fail = (sustained(one.failure_flag, dwell_steps(dt, OWN_PLANT_DWELL)) if one.failure_flag is not None
            else np.zeros(N, bool))
    heel, toe = (float(x) for x in build.support)
    if st.trigger == "capture" and one.capture is not None:
        trig = fail | (one.capture < heel) | (one.capture > toe)
    else:
        trig = fail
    # and before the one-foot controller would drive a motor past its effort limit: its run applies whatever
    # it asks, a real motor saturates; the step starts from the last state within the limits (its motors
    # saturate from then on: HybridRun._saturate)
    tau1 = np.asarray(one.tau, float)
    with np.errstate(invalid="ignore"):
        over = np.any(np.abs(tau1) - effort_limits(build.description) > TORQUE_TOL, axis=1)
    trig = trig | np.r_[over[1:len(trig) + 1], np.zeros(max(0, len(trig) + 1 - len(over)), bool)][:len(trig)]
    if st.flung_speed > 0:  # not while a push has flung the stepping leg (BACKUP_KEYS' flung_speed)
        qd1 = np.asarray(one.qd, float)[:len(trig)]
        with np.errstate(invalid="ignore"):
            flung = np.abs(qd1[:, stepping_joints(build)]).max(axis=1) > st.flung_speed
        trig = trig & ~np.r_[flung, np.zeros(len(trig) - len(flung), bool)]
    # from the first push's step on (its row holds the state right after the jump, a push between samples too)
    k_push = min((int(p.steps(dt)[0]) for p in scenario.pushes), default=0)
    idx = np.flatnonzero(trig & (np.arange(len(trig)) >= k_push))
    div_at = one.summary.get("diverged_at")
    if div_at is not None:  # a one-foot run that fell may diverge later: the step starts before that
        idx = idx[one.t[idx] < div_at - 1e-12]
        idx = idx[np.all(np.isfinite(np.c_[one.q[idx], one.qd[idx], one.tau[idx]]), axis=1)]
    t = np.arange(N + 1) * dt
    P = len(build.point_names)
    def full(a: Any, rows: int) -> np.ndarray:  # a one-foot run that diverged stops early: NaN to the end
        a = np.asarray(a, float)
        return a if len(a) >= rows else np.concatenate([a, np.full((rows - len(a),) + a.shape[1:], np.nan)])

    Q, QD, TAU = full(one.q, N + 1), full(one.qd, N + 1), full(one.tau, N + 1)
    rec = {"mode": np.zeros(N, int), "zmp": full(one.zmp, N), "cop_s": full(one.zmp, N), "fz_s": full(one.fz, N),
           "fx_s": full(one.fx, N), "cop_sw": np.zeros(N), "fz_sw": np.zeros(N), "fx_sw": np.zeros(N),
           "relax": np.zeros(N), "xi": full(one.capture, N) if one.capture is not None else np.full(N, np.nan)}
    if not idx.size:
        res = BackupResult(scenario, list(build.joint_names), t, Q, QD, TAU, rec["mode"], rec["zmp"], rec["cop_s"],
                           rec["cop_sw"], rec["fz_s"], rec["fz_sw"], rec["fx_s"], rec["fx_sw"], rec["xi"], one.points,
                           list(one.point_names), scenario.trajectory.final, relax=rec["relax"])
        res.summary = {**one_summary, "backup": True, "backup_at": None, "touchdown_at": None, "step_length": None,
                       "failed_at": _failed_at(one_summary), "one_foot_recovered": bool(one_summary["recovered"])}
        res.segments, res.com, res.description = list(one.segments), one.com, dict(one.description)
        res.wall_s = time.perf_counter() - t0
        return res
    kb = int(idx[0])
    x0 = np.r_[Q[kb], QD[kb], TAU[kb]]
    y_l, y_u = scenario.admissible
    run = HybridRun(build, scenario, st, kb, x0, float(one.capture_omega[kb]))
    # the landing: the pendulum's guess, then the model's own swing to touchdown, repeated: land where
    # the capture point is at touchdown in the model (the leg's swing moves it: the ground pays for the
    # leg's acceleration), capture_offset behind (or in front of) it
    x_land, q_stand, xi_td = plan_landing(build, st, float(rec["xi"][kb]), float(one.capture_omega[kb]), Q[kb],
                                          y_l, y_u)
    x_land, q_stand, xi_td, plans = refine_landing(run, x_land, q_stand, xi_td)
    out = run.swing(x_land, q_stand, record=rec, Q=Q, QD=QD, TAU=TAU)
    err_msg = out["error"]
    k_td, t_td, impact = out["k_td"], out["t_td"], out["impact"]
    if t_td is not None:
        phi0 = np.array(impact["sole"])
        q_stand, serr = standing_posture(build, q_stand, phi0, st.knee, st.step_knee, st.com_share)
        if serr > 1e-6:
            err_msg = f"the standing posture misses the landed sole by {serr:.3g} m"
        err2 = run.double_support(out["x"], k_td + 1, phi0, q_stand, rec, Q, QD, TAU)
        err_msg = err_msg or err2
        if "liftoff_at" in run.events:  # back on one leg: the scenario's own final posture is the target
            q_stand = np.asarray(scenario.trajectory.final, float)
    # body points at 100 Hz (NaN between, as the one-foot run keeps them)
    pts = np.full((N + 1, 2, P), np.nan)
    stride = max(1, int(round(0.01 / dt)))
    fpts = build.function("points")
    for r in np.unique(np.r_[np.arange(0, N + 1, stride), N]):
        if np.all(np.isfinite(Q[r])):
            pts[r] = np.asarray(fpts(Q[r]), float).reshape(2, P)
    com = np.full((N + 1, 2), np.nan)
    if "com" in getattr(build, "function_names", ()):
        fcom = build.function("com")
        for r in np.flatnonzero(np.isfinite(pts[:, 0, 0])):
            com[r] = as_vector(fcom(Q[r]))[:2]
    res = BackupResult(scenario, list(build.joint_names), t, Q, QD, TAU, rec["mode"], rec["zmp"], rec["cop_s"],
                       rec["cop_sw"], rec["fz_s"], rec["fz_sw"], rec["fx_s"], rec["fx_sw"], rec["xi"], pts,
                       list(build.point_names), q_stand, landing=x_land, impact=impact, relax=rec["relax"],
                       segments=[list(sg) for sg in getattr(build, "segments", [])], com=com,
                       description=dict(getattr(build, "description", None) or {}))
    res.summary = _summary(res, build, one_summary, kb, k_td, t_td, x_land, xi_td, err_msg, ZMP_TOL,
                           body_point_indices(build, build.point_names, build.joint_names))
    res.summary["plans"] = [[float(a), float(b)] for a, b in plans]
    res.summary.update({k: run.events.get(k) for k in ("return_at", "liftoff_at", "returned_at")})
    res.wall_s = time.perf_counter() - t0
    res.summary["wall_s"] = res.wall_s
    return res


def refine_landing(run: "HybridRun", x_land: float, q_stand: np.ndarray,
                   xi_td: float) -> tuple[float, np.ndarray, float, list[tuple[float, float]]]:
    """The landing refined by the model's own swing (``plan_iterations`` rollouts of
    :meth:`HybridRun.swing`): land where the capture point is right after the modelled touchdown
    (the leg's swing moves it: the ground pays for the leg's acceleration), ``capture_offset`` inside
    the sole from its far end, within ``max_step`` and ``gap``, and only where the standing posture
    reaches. Returns ``(x_heel, standing posture, xi at touchdown, [(x_heel, xi_td)] per rollout)``
    (m, rad, m)."""
    build, st = run.b, run.st
    heel, toe = (float(x) for x in build.support)
    L = sole_length(build)
    back = x_land < heel
    lo_x, hi_x = (heel - st.max_step, heel - st.gap - L) if back else (toe + st.gap, heel + st.max_step)
    plans: list[tuple[float, float]] = []
    for _ in range(st.plan_iterations):
        out = run.swing(x_land, q_stand)
        if out["t_td"] is None or not np.isfinite(out["xi_after"]):
            break
        xi_td = out["xi_after"]
        nxt = min(max(xi_td - st.capture_offset if back else xi_td + st.capture_offset - L, lo_x), hi_x)
        plans.append((x_land, xi_td))
        if abs(nxt - x_land) < 1e-3:
            break
        q_new, err = standing_posture(build, q_stand, np.array([nxt, 0.0, 0.0]), st.knee, st.step_knee, st.com_share)
        if err > 1e-6:
            break
        x_land, q_stand = nxt, q_new
    return x_land, q_stand, xi_td, plans


class HybridRun:
    """The swing and the double support of one run from the trigger (step ``kb``, state ``x0``), stepped
    with the compiled closed loops; ``omega`` (1/s) the pendulum rate the capture conditions hold."""

    def __init__(self, build: Any, scenario: Any, st: BackupSettings, kb: int, x0: np.ndarray, omega: float) -> None:
        self.b, self.sc, self.st, self.kb, self.x0, self.omega = build, scenario, st, kb, x0, float(omega)
        n = build.n
        self.n, self.N, self.dt = n, scenario.n_steps, scenario.dt
        self.t = np.arange(self.N + 1) * self.dt
        self.lay = [(str(a), int(b)) for a, b in build.manifest["layouts"]["step_log"]]
        f = build.function
        self.sw_cl, self.ds_cl = f("swing_closed_loop"), f("ds_closed_loop")
        self.plant, self.ds_plant, self.sole = f("plant_step_free"), f("ds_plant_step"), f("sole")
        qdd0 = as_vector(f("forward_dynamics")(x0[:n], x0[n:2 * n], x0[2 * n:]))
        from zmpguard.runtime.running.simulate import impulse_schedule

        self.pushes = impulse_schedule(build, scenario)  # the scenario's pushes after the trigger
        self.impulse = f("impulse")
        self.phi, self.phid, self.phidd = (as_vector(a) for a in f("sole_rates")(x0[:n], x0[n:2 * n], qdd0))
        self.events: dict[str, float] = {}
        self.effort = effort_limits(build.description)

    def _store(self, k: int, L: dict, phase: int, rec: dict | None) -> None:
        if rec is None:
            return
        rec["mode"][k] = phase
        for key in ("zmp", "cop_s", "cop_sw", "fz_s", "fz_sw", "fx_s", "fx_sw", "xi"):
            rec[key][k] = L["r" if key == "zmp" else key][0]
        rec["relax"][k] = L["phase"][0]

    def swing(self, x_land: float, q_stand: np.ndarray, record: dict | None = None, Q: Any = None, QD: Any = None,
              TAU: Any = None) -> dict[str, Any]:
        """The swing from the trigger to touchdown (the impact applied): the state after the touchdown
        step, its step index and time, the impact, and the capture point right after the impact."""
        b, st, n, kb, dt, t = self.b, self.st, self.n, self.kb, self.dt, self.t
        tt = t[kb:self.N] - t[kb]
        sw_des = swing_trajectory(tt, st.swing_time, self.phi, self.phid, self.phidd, x_land, st.touchdown_speed,
                                  st.lift)
        ps = step_params(b, self.sc, st, np.array([x_land, 0.0, 0.0]), swing=True, omega=self.omega)
        des = np.zeros(4 * n + 12)
        des[:n] = q_stand
        x = self.x0.copy()
        out: dict[str, Any] = {"t_td": None, "k_td": None, "impact": {}, "error": None, "x": x, "xi_after": None}
        for k in range(kb, self.N):
            des[4 * n:] = sw_des[:, k - kb]
            if k in self.pushes and k > kb:  # a push during the swing: the free body's velocity jump
                x = x.copy()
                x[n:2 * n] = as_vector(self.impulse(x[:n], x[n:2 * n], self.pushes[k]))
            xn, lg = self.sw_cl(x, des, ps)
            xn = as_vector(xn)
            self._saturate(xn)
            L = split(as_vector(lg), self.lay)
            self._store(k, L, 1, record)
            if not np.all(np.isfinite(xn)):
                out["error"] = f"joints diverged (non-finite state) at t = {t[k + 1]:.3f} s"
                self._nan(k + 1, Q, QD, TAU)
                return out
            ph = as_vector(self.sole(xn[:n])[0])
            if min(ph[1], ph[2]) <= 0.0:
                v = L["v"]
                a, bb = 0.0, dt
                for _ in range(40):  # the crossing inside the step, by bisection on the RK4 step length
                    mid = 0.5 * (a + bb)
                    pm = as_vector(self.sole(as_vector(self.plant(x, v, mid))[:n])[0])
                    a, bb = (mid, bb) if min(pm[1], pm[2]) > 0.0 else (a, mid)
                s = bb
                xt = as_vector(self.plant(x, v, s))
                qd_plus, Lam, P_st, dE = (as_vector(o) for o in b.function("touchdown")(xt[:n], xt[n:2 * n]))
                ph_t, J_t = self.sole(xt[:n])
                pre = as_vector(ph_t)
                out["impact"] = {
                    "t": float(t[k] + s), "Lambda": Lam.tolist(), "P_stance": P_st.tolist(),
                    "energy_lost": float(dE[0]), "sole": pre.tolist(),
                    "pitch_deg": float(np.degrees(np.arctan2(pre[2] - pre[1], sole_length(b)))),
                    "sole_speed_before": float(np.abs(np.asarray(J_t, float) @ xt[n:2 * n]).max())}
                xt[n:2 * n] = qd_plus
                xn = as_vector(self.ds_plant(xt, v, dt - s, pre, st.baumgarte))
                self._saturate(xn)
                # the capture point after the impact: the double-support controller's log of that state
                xi = split(as_vector(self.ds_cl(xn, des, step_params(b, self.sc, st, pre, omega=self.omega))[1]),
                           self.lay)["xi"][0]
                out.update(t_td=float(t[k] + s), k_td=k, x=xn, xi_after=float(xi))
                if Q is not None:
                    Q[k + 1], QD[k + 1], TAU[k + 1] = xn[:n], xn[n:2 * n], xn[2 * n:]
                return out
            if Q is not None:
                Q[k + 1], QD[k + 1], TAU[k + 1] = xn[:n], xn[n:2 * n], xn[2 * n:]
            x = xn
            if t[k + 1] - t[kb] > st.swing_time + 0.5:
                out["error"] = f"no touchdown within {st.swing_time + 0.5:g} s of the trigger"
                break
        out["x"] = x
        if Q is not None and out["error"]:
            k = int(round((t[kb] + st.swing_time + 0.5) / dt))
            self._nan(min(k + 2, self.N), Q, QD, TAU)
        return out

    def _saturate(self, x: np.ndarray) -> None:
        """The motors saturate: the torques of the state ``x`` (in place) held within the effort limits
        (a motor gives at most its limit, whatever the controller asks; at the sample, so within one step)."""
        n = self.n
        hold_torques(x[2 * n:3 * n], self.effort)

    def _nan(self, k: int, Q: Any, QD: Any, TAU: Any) -> None:
        if Q is not None:
            Q[k:], QD[k:], TAU[k:] = np.nan, np.nan, np.nan

    def double_support(self, x: np.ndarray, k0: int, phi0: np.ndarray, q_stand: np.ndarray, rec: dict, Q: Any,
                       QD: Any, TAU: Any) -> str | None:
        """The closed chain from step ``k0`` to the end, or, with ``return_after`` set, to the lift-off
        of the return (:meth:`return_to_one_leg`); an error message or None. The return's events land
        in :attr:`events` (``return_at``, ``liftoff_at``, ``returned_at``; s)."""
        n, st, dt = self.n, self.st, self.dt
        ps = step_params(self.b, self.sc, st, phi0, omega=self.omega)
        des = np.zeros(4 * n + 12)
        des[:n] = q_stand
        k_ret = k0 + int(round(st.return_after / dt)) if st.return_after > 0 else None
        shifting = False
        for k in range(k0, self.N):
            if k_ret is not None and k == k_ret:
                ps, q_shift = shift_params(self.b, self.sc, st, phi0, q_stand, self.omega)
                shifting = True
                self.events["return_at"] = float(self.t[k])
            if shifting:
                des[:4 * n] = shift_reference(q_stand, q_shift, st.shift_time, float(self.t[k] - self.t[k_ret]))
            if k in self.pushes:  # a push in double support: the jump with the sole held (its impulse the ground's)
                x = x.copy()
                qd1 = as_vector(self.impulse(x[:n], x[n:2 * n], self.pushes[k]))
                x[n:2 * n] = as_vector(self.b.function("touchdown")(x[:n], qd1)[0])
            xn, lg = self.ds_cl(x, des, ps)
            L = split(as_vector(lg), self.lay)
            if shifting and self.t[k] - self.t[k_ret] >= st.shift_time - 1e-12 and L["fz_sw"][0] <= st.liftoff_load:
                # lift-off, once the shift has brought the posture to rest (lifted during it, the sole dipped
                # below the ground 30 ms later): the sole carries (about) nothing; from this step on it is free
                self.events["liftoff_at"] = float(self.t[k])
                return self.return_to_one_leg(x, k, rec, Q, QD, TAU)
            xn = as_vector(xn)
            self._saturate(xn)
            self._store(k, L, 2, rec)
            if not np.all(np.isfinite(xn)):
                self._nan(k + 1, Q, QD, TAU)
                return f"joints diverged (non-finite state) at t = {self.t[k + 1]:.3f} s"
            Q[k + 1], QD[k + 1], TAU[k + 1] = xn[:n], xn[n:2 * n], xn[2 * n:]
            x = xn
        if shifting:
            return f"no lift-off in the return: the stepping sole still carried {L['fz_sw'][0]:.3g} N at the end"
        return None

    def return_to_one_leg(self, x: np.ndarray, k0: int, rec: dict, Q: Any, QD: Any, TAU: Any) -> str | None:
        """From the lift-off at step ``k0``: the swing controller lifts the sole to its pose in the
        scenario's final posture in ``return_time`` (:func:`lift_trajectory`; the capture point kept
        over the stance foot, ``swing_reach`` 0), then the scenario's own one-foot controller
        (:class:`~zmpguard.runtime.running.controller.Controller`, started from the state there) to the
        end. Modes: 3 while the sole rises, 0 on one foot again. An error message or None."""
        from zmpguard.runtime.running.controller import Controller

        b, st, n, dt, t = self.b, self.st, self.n, self.dt, self.t
        q_fin = np.asarray(self.sc.trajectory.final, float)
        target = as_vector(self.sole(q_fin)[0])
        qdd0 = as_vector(b.function("forward_dynamics")(x[:n], x[n:2 * n], x[2 * n:]))
        phi, phid, phidd = (as_vector(a) for a in b.function("sole_rates")(x[:n], x[n:2 * n], qdd0))
        traj = lift_trajectory(t[k0:self.N] - t[k0], st.return_time, phi, phid, phidd, target, st.lift)
        ps = step_params(b, self.sc, dataclasses.replace(st, swing_reach=0.0), target, swing=True, omega=self.omega)
        des = np.zeros(4 * n + 12)
        des[:n] = q_fin
        k_one = k0 + int(round(st.return_time / dt))
        ctl = None
        for k in range(k0, self.N):
            if k in self.pushes and k > k0:  # the free body's velocity jump, as in the swing
                x = x.copy()
                x[n:2 * n] = as_vector(self.impulse(x[:n], x[n:2 * n], self.pushes[k]))
            if k < k_one:
                des[4 * n:] = traj[:, k - k0]
                xn, lg = self.sw_cl(x, des, ps)
                self._store(k, split(as_vector(lg), self.lay), 3, rec)
                xn = as_vector(xn)
                self._saturate(xn)
            else:
                if ctl is None:
                    self.events["returned_at"] = float(t[k])
                    ctl = Controller(b, self.sc.with_estimation(None), record=False)
                    ctl.reset(x[:n], x[n:2 * n], x[2 * n:])
                v = ctl.step_v(float(t[k]), x[:n], x[n:2 * n])
                xn = as_vector(self.plant(x, v, dt))
                self._saturate(xn)
                lg1 = ctl.log
                if rec is not None:
                    rec["mode"][k] = 0
                    rec["zmp"][k] = rec["cop_s"][k] = lg1["r"]
                    rec["fz_s"][k], rec["fx_s"][k], rec["xi"][k] = lg1["fz"], lg1["fx"], lg1.get("xi", np.nan)
                    rec["cop_sw"][k] = rec["fz_sw"][k] = rec["fx_sw"][k] = 0.0
                    rec["relax"][k] = 0.0
            if not np.all(np.isfinite(xn)):
                self._nan(k + 1, Q, QD, TAU)
                return f"joints diverged (non-finite state) at t = {t[k + 1]:.3f} s"
            Q[k + 1], QD[k + 1], TAU[k + 1] = xn[:n], xn[n:2 * n], xn[2 * n:]
            x = xn
        return None


#: the weight (1/m) of the CoM's row in the return's shift posture (:func:`standing_posture`)
SHIFT_COM_WEIGHT = 30.0


def shift_reference(q0: np.ndarray, q1: np.ndarray, T: float, s: float) -> np.ndarray:
    """(4n,): the posture and its first three rates (rad, rad/s, ...; the layout of the controllers'
    desired sample) ``s`` seconds into the return's shift, a quintic from ``q0`` at rest to ``q1`` at rest
    in ``T`` (held after): a step in the target threw the stance foot's centre of pressure off it 45 ms
    into the shift."""
    t = np.array([float(s)])
    rows = np.array([_quintic(t, T, float(a), 0.0, 0.0, float(b), 0.0, 0.0)[:, 0] for a, b in zip(q0, q1)])
    return rows.T.ravel()


def shift_params(build: Any, scenario: Any, st: BackupSettings, phi0: np.ndarray, q0: np.ndarray,
                 omega: float) -> tuple[np.ndarray, np.ndarray]:
    """The double support's parameters and posture target of the return's weight shift: the standing
    posture with the CoM over the stance foot's centre (``com_share`` 0), the least load of each foot 0
    and the load split's floor 0, so that the stepping sole's share of the nominal goes to 0 as the CoM
    reaches the stance foot (lift-off at ``liftoff_load``)."""
    # the CoM firmly over the stance foot (at weight 1 the joint references held it 0.15 m short, at its heel)
    q_shift, _err = standing_posture(build, q0, phi0, st.knee, st.step_knee, 0.0, com_weight=SHIFT_COM_WEIGHT)
    ps = step_params(build, scenario, dataclasses.replace(st, min_normal_force=0.0), phi0, omega=omega, beta_min=0.0)
    return ps, q_shift


def _excursion(res: BackupResult, win: np.ndarray, heel: float, toe: float, x_h: float, L: float) -> float:
    """Largest distance (m) by which a foot's centre of pressure left that foot in the touchdown window."""
    if not win.any():
        return 0.0
    s = np.maximum(res.cop_s[win] - toe, heel - res.cop_s[win])
    w = np.maximum(res.cop_sw[win] - (x_h + L), x_h - res.cop_sw[win])
    return float(max(0.0, np.nanmax(s), np.nanmax(w)))


def _with_motors(summary: dict[str, Any], t: np.ndarray, tau: np.ndarray, build: Any) -> dict[str, Any]:
    """A one-foot summary with the motors' effort limits judged as :func:`beyond_effort` does (the earliest
    failure wins; a recovered run that needs more than a motor gives is not recovered)."""
    t_m, text = beyond_effort(t, tau, build.description, list(build.joint_names))
    if t_m is None:
        return summary
    t_f = _failed_at(summary)
    if summary.get("recovered") or (t_f is not None and t_m < t_f):
        return {**summary, "recovered": False, "failure": text, "motor_beyond_effort_at": t_m}
    return {**summary, "motor_beyond_effort_at": t_m}


def _torque_excess(res: BackupResult, build: Any, until: float | None = None) -> float | None:
    """Largest |tau| beyond the description's effort limits (N m; 0 within, None: no limits) up to the
    first failure ``until`` (s; after it the run is not physical)."""
    lim = effort_limits(build.description)
    if not np.isfinite(lim).any():
        return None
    keep = np.isfinite(res.tau).all(axis=1) & (res.t <= (until if until is not None else np.inf))
    tau = np.abs(res.tau[keep])
    return float(max(0.0, np.max(tau - lim))) if tau.size else 0.0


def _failed_at(summary: dict[str, Any]) -> float | None:
    """When a one-foot run's verdict failed (s; None: recovered): its foot's tip or lift, else its end."""
    if summary.get("recovered"):
        return None
    return summary.get("foot_tips_at") or summary.get("decided_at") or summary.get("diverged_at")


def _weight(description: dict[str, Any]) -> float:
    """The robot's weight (N) from its description's link masses and gravity."""
    return float(sum(float(lk.get("mass", 0.0)) for lk in description["links"])) * float(description.get("gravity", 9.81))


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    i = np.flatnonzero(mask)
    return float(t[i[0]]) if i.size else None


def _summary(res: BackupResult, build: Any, one: dict[str, Any], kb: int, k_td: int | None, t_td: float | None,
             x_land: float, xi_td: float, err_msg: str | None, zmp_tol: float, body: list[int]) -> dict[str, Any]:
    from zmpguard.runtime.running.simulate import RECOVERY_TOL

    sc = res.scenario
    heel, toe = (float(x) for x in build.support)
    L = sole_length(build)
    sf = build.manifest["swing_foot"]
    ts = res.t[:-1]
    m = res.mode
    stance_alone = m != 2  # one foot, the swing, and the return's lift (mode 3) and one foot again
    zmp_left = stance_alone & ((res.cop_s > toe + zmp_tol) | (res.cop_s < heel - zmp_tol))
    # alone on the ground the stance foot tips when the pivot bound on its far end's lift reaches FLAT_LIFT
    # (zmpguard.runtime.running.tipping: a one-sample excursion right after a push lifts it by microns)
    t_tip, pivot_lift = tips_at(ts, res.cop_s, res.fz_s, heel, toe, sc.dt,
                                articulated_inertias(build, res.q, heel, toe), stance_alone)
    ds = m == 2
    x_h = res.impact.get("sole", [x_land])[0] if res.impact else x_land
    # the touchdown transient: the first TOUCHDOWN_WINDOW of double support is not judged (reported)
    settled = ds & (ts >= (t_td if t_td is not None else 0.0) + TOUCHDOWN_WINDOW - 1e-12)
    win = ds & ~settled
    # in double support a foot tips when the moment about its edge that it cannot carry, its load times
    # its centre of pressure's distance beyond the edge, exceeds zmp_tol times the robot's weight: the same
    # bound as zmp_tol on a foot carrying the robot, and no verdict on the centre of pressure of a sole
    # that carries nothing (0.01 N before the return's lift-off: there the ratio is round-off)
    W = _weight(res.description) if res.description else float(np.nanmax(np.abs(res.fz_s) + np.abs(res.fz_sw)))
    ex_s = np.maximum(0.0, np.maximum(res.cop_s - toe, heel - res.cop_s)) * np.abs(res.fz_s)
    ex_sw = np.maximum(0.0, np.maximum(res.cop_sw - (x_h + L), x_h - res.cop_sw)) * np.abs(res.fz_sw)
    off_ds_s = settled & (ex_s > zmp_tol * W)
    off_ds_sw = settled & (ex_sw > zmp_tol * W)
    reasons: list[tuple[float, str]] = []

    def add(tf: float | None, text: str) -> None:
        if tf is not None:
            reasons.append((tf, text.format(t=tf)))

    add(t_tip, "the stance foot would tip at t = {t:.3f} s (ZMP off the foot)")
    add(_first(ts, stance_alone & ~(res.fz_s > 0)), "the stance foot would lift off at t = {t:.3f} s (no vertical load)")
    add(_first(ts, off_ds_s), "the stance foot would tip at t = {t:.3f} s (its centre of pressure off it)")
    add(_first(ts, settled & ~(res.fz_s > 0)), "the stance foot would lift off at t = {t:.3f} s (no vertical load)")
    add(_first(ts, off_ds_sw), "the stepping foot would tip at t = {t:.3f} s (its centre of pressure off it)")
    add(_first(ts, settled & ~(res.fz_sw > 0)), "the stepping foot would lift off at t = {t:.3f} s (pulled by the ground)")
    if res.impact:
        lam = res.impact["Lambda"]
        if lam[1] + lam[2] < 0:
            add(res.impact["t"], "the touchdown impulse pulls the sole at t = {t:.3f} s")
        if abs(res.impact["pitch_deg"]) > FLAT_PITCH_DEG:
            # the impact model is that of a whole sole landing flat: one end first is another event
            add(res.impact["t"], f"the stepping sole lands on its {'toe' if res.impact['pitch_deg'] < 0 else 'heel'} "
                f"(pitch {res.impact['pitch_deg']:.2f} deg) at t = {{t:.3f}} s, not flat")
    # body points below the ground: not the stance foot's, not the stepping sole's (it lands)
    sole_pts = {sf["heel"], sf["toe"]}
    keep = [i for i in body if build.point_names[i] not in sole_pts]
    zs = res.points[:, 1, keep]
    below = np.any(zs < -1e-3, axis=1)
    lifted = np.r_[False, np.maximum.accumulate(m == 3)] if (m == 3).any() else np.zeros(len(res.t), bool)
    if lifted.any():  # after the return's lift-off the stepping sole is a body point like any other
        sole_i = [i for i in range(len(build.point_names)) if build.point_names[i] in sole_pts]
        below |= lifted & np.any(res.points[:, 1, sole_i] < -1e-3, axis=1)
    add(_first(res.t, below), "a body point is below the ground at t = {t:.3f} s")
    qf = np.isfinite(res.q).all(axis=1)
    add(_first(res.t, qf & np.any(np.abs(res.q) > np.pi, axis=1)), "joints diverged (beyond +-pi) at t = {t:.3f} s")
    # the one-foot run up to the trigger applies what its controller asks; from the trigger on the motors
    # saturate (HybridRun._saturate), so only the part before is judged by what it asked
    t_motor, motor_text = beyond_effort(res.t[:kb + 1], res.tau[:kb + 1], build.description, list(build.joint_names))
    if t_motor is not None:
        reasons.append((t_motor, motor_text))
    if err_msg:
        reasons.append((float(res.t[-1]), err_msg))
    final_error = float(np.max(np.abs(res.q[-1] - res.final))) if qf[-1] else float("inf")
    final_speed = float(np.max(np.abs(res.qd[-1]))) if qf[-1] else float("inf")
    failure = min(reasons, key=lambda r: r[0])[1] if reasons else None
    first_failure = min(reasons, key=lambda r: r[0])[0] if reasons else None
    if failure is None and k_td is None:
        failure = "no touchdown"
    if failure is None and final_error >= RECOVERY_TOL:
        failure = f"final posture error {final_error:.3g} rad >= {RECOVERY_TOL} rad"
    if failure is None and final_speed >= STILL_SPEED:
        failure = f"not standing still at the end (joint speed {final_speed:.3g} rad/s)"
    out = {
        "scenario": sc.name, "robot": sc.robot, "law": sc.controller.law, "backup": True,
        "backup_at": float(res.t[kb]), "touchdown_at": t_td,
        "step_length": float(x_h - heel) if k_td is not None else None,
        "planned_landing": float(x_land), "predicted_capture_at_touchdown": float(xi_td),
        "one_foot_recovered": bool(one.get("recovered")), "one_foot_failure": one.get("failure"),
        "predicted_failure_at": one.get("predicted_failure_at"),
        "zmp_min": float(np.nanmin(res.zmp)), "zmp_max": float(np.nanmax(res.zmp)),
        "stance_zmp_left_at": _first(ts, zmp_left), "stance_pivot_lift_mm": pivot_lift * 1e3,
        "min_vertical_force_stance": float(np.nanmin(res.fz_s)),
        "min_vertical_force_step": float(np.nanmin(res.fz_sw[ds])) if ds.any() else None,
        "max_friction_ratio_stance": float(np.nanmax(np.abs(res.fx_s) / np.maximum(res.fz_s, 1e-9))),
        "max_friction_ratio_step": float(np.nanmax(np.abs(res.fx_sw[ds]) / np.maximum(res.fz_sw[ds], 1e-9)))
        if ds.any() else None,
        "touchdown_cop_excursion_mm": _excursion(res, win, heel, toe, x_h, L) * 1e3,
        "impact": res.impact, "touchdown_pull_N": float(max(0.0, -np.min(res.fz_sw[win]))) if win.any() else 0.0,
        "touchdown_pull_impulse_Ns": float(np.sum(np.maximum(0.0, -res.fz_sw[win])) * sc.dt) if win.any() else 0.0,
        "final_error": final_error, "final_speed": final_speed,
        "both_feet_flat": bool(k_td is not None and not lifted.any()
                               and abs(res.impact.get("pitch_deg", 90.0)) <= FLAT_PITCH_DEG),
        "returned": bool(lifted.any()),
        "recovered": failure is None, "failure": failure, "failed_at": first_failure,
        "support": [heel, toe], "sole_length": L, "duration": sc.duration, "dt": sc.dt,
        "max_torque_limit_violation": _torque_excess(res, build, first_failure), "motor_beyond_effort_at": t_motor,
        "pushes": [{"t": p.t, "point": p.point, "impulse": list(p.impulse), "duration": p.duration}
                   for p in sc.pushes],
    }
    return out
