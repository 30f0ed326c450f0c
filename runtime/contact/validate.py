"""Validate the compiled controller against real contact: MuJoCo with the stance foot free.

zmpguard's own plant welds the stance foot to the ground and only computes the
ZMP. Here the same compiled controller (:class:`~zmpguard.runtime.controller.Controller`)
drives the robot of :mod:`zmpguard.runtime.mjcf` in MuJoCo, where the foot is
free in the sagittal plane on a floor with soft, one-sided, frictional contact.

Loop, per control step ``k`` (``t_k = k dt``, dt from the scenario):

1. the controller reads MuJoCo's joint angles and rates (``q, q'``) and returns
   ``v``; its motor state ``tau`` follows ``tau' = v - K tau`` exactly;
2. the centre of pressure is measured at ``t_k``: ``mj_forward`` with the motor
   torque at ``t_k`` applied, then the sole's contact forces; the CoP is the point of
   the sole line (foot frame, like the controller's ZMP) where their moment vanishes,
   ``(sum x f_z - sum z f_x) / sum f_z``;
3. MuJoCo advances ``dt / timestep`` steps, each with the exact mean motor torque
   over that sub-step applied as a joint force.

Pushes: a push of impulse ``I`` (N s) and ``duration`` D is the force ``I / D``
(world x, z) at the named point over ``[t, t + D)`` (``mj_applyFT`` at the point's
current position, every MuJoCo step); a push without duration is applied over one
control step, ``I / dt``. zmpguard's own plant gets the same pushes (see
:class:`~zmpguard.runtime.scenario.Push`).

Per run the summary gives: the largest foot pitch (deg), heel and toe lift (mm, height
of each sole end above the floor: 0 while it touches, the settled sole sinks about
0.1 mm into the soft contact), slip (mm, of the heel along x), the CoP range, the
largest ``|CoP - ZMP|`` while both sole ends carry load (full contact) outside
``POST_PUSH_WINDOW`` after each push, the fraction of time in partial contact,
``tipped`` (pitch above ``TIP_PITCH_DEG``) and when, ``recovered`` (not tipped, no
link but the sole touched the floor, MuJoCo stable, final posture error below
``RECOVERY_TOL`` and the foot flat, both ends within ``FLAT_LIFT`` of the floor, at the
end) with a ``failure`` reason otherwise, and the largest joint and ZMP differences from
zmpguard's own simulation while the foot has stayed flat (the ZMP outside the push
windows, where an impulse and a one-step force differ by design). A run stops once the
foot pitches past ``FALL_PITCH_DEG``: the robot has fallen.

At start-up the MuJoCo model is checked against the build: joint mapping by name,
mass matrix and gravity torques at several postures (``MODEL_RTOL``); a mismatch
raises :class:`~zmpguard.runtime.errors.ModelMismatchError` and nothing runs.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping

import numpy as np

from zmpguard.runtime.contact.mjcf import FLOOR_GEOM, FOOT_JOINTS, SOLE_GEOM, ContactSettings, to_mjcf
from zmpguard.runtime.errors import (ControllerGaveUp, EngineNotInstalledError, ModelMismatchError, ScenarioError,
                                     SimulationError)
from zmpguard.runtime.kinds import PLANAR, SPATIAL, kind_of
from zmpguard.runtime.running.controller import Controller, gravity_torques
from zmpguard.runtime.running.motors import SaturationRecord, hold_torques, saturated_mean
from zmpguard.runtime.running.simulate import RECOVERY_TOL, SimulationResult, simulate
from zmpguard.runtime.running.tipping import FLAT_LIFT
from zmpguard.runtime.setup.fields import require_same_kind
from zmpguard.runtime.setup.scenario import Scenario

__all__ = ["MujocoEngine", "MujocoRun", "PlantChange", "ValidationResult", "validate", "run_mujoco", "static_cop_error", "require_mujoco",
           "control_substeps",
           "POST_PUSH_WINDOW", "TIP_PITCH_DEG", "FLAT_LIFT", "END_TOL", "FALL_PITCH_DEG", "MODEL_RTOL", "SETTLE_TIME", "JSON_KEYS"]

log = logging.getLogger(__name__)

#: after each push (from its start to its end plus this, s) the CoP is not compared with
#: the ZMP: the soft contact rings for about 20 ms after a push
POST_PUSH_WINDOW = 0.03
#: the foot counts as tipped beyond this pitch (deg)
TIP_PITCH_DEG = 5.0
#: the foot counts as flat while heel and toe are less than ``FLAT_LIFT`` above the floor (m; defined with the
#: own plant's pivot bound, :mod:`zmpguard.runtime.running.tipping`, whose tip threshold it is too)
#: a sole contact this close to the heel or toe (m, along the foot) loads that end; the CoP is
#: compared with the ZMP only while both ends carry load (full contact)
END_TOL = 1e-3
#: the run stops once the foot has pitched this far (deg): the robot has fallen
FALL_PITCH_DEG = 15.0
#: relative tolerance of the start-up model check (mass matrix, gravity torques)
MODEL_RTOL = 1e-6
#: time the robot settles on the floor before t = 0 (joints held, s)
SETTLE_TIME = 0.3
#: keys of each run in ``zmpguard validate --json`` (besides the others in the summary)
JSON_KEYS = ("max_pitch_deg", "max_heel_lift_mm", "max_toe_lift_mm", "tipped", "tipped_at", "recovered",
             "cop_vs_zmp_mm", "slip_mm")


def require_mujoco() -> Any:
    """Import and return :mod:`mujoco`, or raise saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise EngineNotInstalledError("mujoco", "pip install 'zmpguard[mujoco]'") from None
    return mujoco


class MujocoEngine:
    """The robot of a build in MuJoCo (free stance foot on a floor), checked against the build.

    Args:
        build: a loaded build.
        contact: the contact settings (:class:`~zmpguard.runtime.mjcf.ContactSettings`).
        description: the description to export (default ``build.description``; tests pass a
            modified one to see the model check refuse it).
        swing_sole: a sole box on the stepping foot (``build.manifest["swing_foot"]`` of a backup
            build, :func:`~zmpguard.runtime.contact.mjcf.to_mjcf`); None: the one-foot model.
    """

    def __init__(self, build: Any, contact: ContactSettings = ContactSettings(),
                 description: Mapping[str, Any] | None = None, swing_sole: Mapping[str, Any] | None = None) -> None:
        mj = require_mujoco()
        self.mj = mj
        self.build = build
        self.contact = contact
        self.description = dict(description if description is not None else build.description)
        self.xml = to_mjcf(self.description, contact, swing_sole=swing_sole)
        self.model = mj.MjModel.from_xml_string(self.xml)
        self.data = mj.MjData(self.model)
        m = self.model
        names = list(build.joint_names)
        for j in names + list(FOOT_JOINTS):
            if mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, j) < 0:
                raise ModelMismatchError(f"joint {j!r}", "missing from the MuJoCo model")
        self.qadr = np.array([m.joint(j).qposadr[0] for j in names])
        self.vadr = np.array([m.joint(j).dofadr[0] for j in names])
        self.fq = np.array([m.joint(j).qposadr[0] for j in FOOT_JOINTS])
        self.fv = np.array([m.joint(j).dofadr[0] for j in FOOT_JOINTS])
        self.sole = m.geom(SOLE_GEOM).id
        self.floor = m.geom(FLOOR_GEOM).id
        self.heel, self.toe = (float(s) for s in self.description["support"])
        self.lower = m.jnt_range[[m.joint(j).id for j in names], 0].copy()
        self.upper = m.jnt_range[[m.joint(j).id for j in names], 1].copy()
        # named points and joint origins, in build.point_names order, as (body id, local x, local z)
        owner: dict[str, tuple[int, float, float]] = {}
        for lk in self.description["links"]:
            bid = m.body(str(lk["name"])).id
            for pname, (px, pz) in (lk.get("points") or {}).items():
                owner[str(pname)] = (bid, float(px), float(pz))
            if lk.get("joint"):
                owner[f"joint:{lk['joint']['name']}"] = (bid, 0.0, 0.0)
        self.point_names = list(build.point_names)
        self._pts = [owner[p] for p in self.point_names]
        self.model_check = self.check_model()

    # ------------------------------------------------------------ checks
    def check_model(self, n_random: int = 6, seed: int = 0) -> dict[str, float]:
        """Compare MuJoCo's joint-space mass matrix and gravity torques with the build's at the
        zero posture, mid-range and ``n_random`` postures within the limits; raise
        :class:`ModelMismatchError` beyond ``MODEL_RTOL``. Returns the worst relative errors."""
        mj, m, d, b = self.mj, self.model, self.data, self.build
        n = b.n
        rng = np.random.default_rng(seed)
        lo, hi = np.maximum(self.lower, -math.pi), np.minimum(self.upper, math.pi)
        postures = [np.zeros(n), (lo + hi) / 2] + [rng.uniform(lo, hi) for _ in range(n_random)]
        full = np.zeros((m.nv, m.nv))
        worst = {"mass_matrix": 0.0, "gravity": 0.0, "mass": 0.0}
        tot = float(sum(float(lk["mass"]) for lk in self.description["links"]))
        bm = float(sum(float(lk["mass"]) for lk in b.description["links"]))
        worst["mass"] = abs(tot - bm) / bm
        M_fn = b.function("mass_matrix")
        for q in postures:
            d.qpos[:] = 0.0
            d.qvel[:] = 0.0
            d.qpos[self.qadr] = q
            mj.mj_forward(m, d)
            mj.mj_fullM(m, d, full)
            Mmj = full[np.ix_(self.vadr, self.vadr)]
            Mb = np.asarray(M_fn(q), float).reshape(n, n)
            e = float(np.abs(Mmj - Mb).max()) / (1.0 + float(np.abs(Mb).max()))
            worst["mass_matrix"] = max(worst["mass_matrix"], e)
            g = gravity_torques(b, q)
            e = float(np.abs(d.qfrc_bias[self.vadr] - g).max()) / (1.0 + float(np.abs(g).max()))
            worst["gravity"] = max(worst["gravity"], e)
        bad = {k: v for k, v in worst.items() if v > MODEL_RTOL}
        if bad:
            k, v = max(bad.items(), key=lambda kv: kv[1])
            raise ModelMismatchError(k, f"MuJoCo and the build differ by {v:.3g} (relative, tolerance {MODEL_RTOL:g})")
        return worst

    # ------------------------------------------------------------ state
    def foot(self) -> tuple[float, float, float]:
        """Foot frame pose ``(x, z, pitch)`` (m, m, rad) in the world."""
        x = self.data.qpos[self.fq]
        return float(x[0]), float(x[1]), float(x[2])

    def end_heights(self) -> tuple[float, float]:
        """World z (m) of the sole's heel and toe ends."""
        _, z, th = self.foot()
        return z - self.heel * math.sin(th), z - self.toe * math.sin(th)

    def cop(self) -> tuple[float, float, bool, bool, bool]:
        """``(cop, f_z, other, heel, toe)``: the sole's centre of pressure (m, foot frame x; NaN
        without load), its vertical force (N, foot frame), whether any other geom touches the
        floor, and whether the heel and the toe end of the sole carry load (a contact within
        ``END_TOL`` of the end with a positive normal force). Needs the contacts of the
        current state (after ``mj_forward``). :attr:`wrench` then holds the sole's whole
        contact wrench."""
        mj, m, d = self.mj, self.model, self.data
        xf, zf, th = self.foot()
        c, s = math.cos(th), math.sin(th)
        f6 = np.zeros(6)
        fz = mom = fxs = 0.0
        other = heel_on = toe_on = False
        for i in range(d.ncon):
            con = d.contact[i]
            g = {int(con.geom1), int(con.geom2)}
            if self.floor not in g:
                continue
            if self.sole not in g:
                other = True
                continue
            mj.mj_contactForce(m, d, i, f6)
            fw = con.frame.reshape(3, 3).T @ f6[:3]  # on geom2, world frame
            if int(con.geom1) == self.sole:
                fw = -fw
            # into the foot frame: p_f = R^T (p - o), R = [[c, s], [-s, c]] for (x, z)
            px, pz = con.pos[0] - xf, con.pos[2] - zf
            lx, lz = c * px - s * pz, s * px + c * pz
            fx, fzl = c * fw[0] - s * fw[2], s * fw[0] + c * fw[2]
            fz += fzl
            fxs += fx
            mom += lx * fzl - lz * fx
            if f6[0] > 0:
                heel_on |= abs(lx - self.heel) < END_TOL
                toe_on |= abs(lx - self.toe) < END_TOL
        #: the floor's wrench on the sole ``(n_y, f_x, f_z)`` about the foot frame's origin, in that
        #: frame (N m, N, N): the model's ``ground_wrench`` as a sole F/T sensor measures it
        self.wrench = np.array([-mom, fxs, fz])
        return (mom / fz if fz > 1e-9 else float("nan")), fz, other, heel_on, toe_on

    def points(self) -> np.ndarray:
        """(2, P) world (x, z) of ``build.point_names`` (needs the kinematics of the state)."""
        d = self.data
        out = np.empty((2, len(self._pts)))
        for i, (bid, px, pz) in enumerate(self._pts):
            R = d.xmat[bid].reshape(3, 3)
            w = d.xpos[bid] + R @ np.array([px, 0.0, pz])
            out[:, i] = (w[0], w[2])
        return out

    def place(self, q0: np.ndarray, settle: float = SETTLE_TIME) -> None:
        """Put the robot at rest at posture ``q0`` with the foot settled on the floor: the
        joints are held at ``q0`` (with their gravity torques applied) for ``settle`` s while
        the foot sinks into the soft contact; then every velocity is zeroed."""
        mj, m, d = self.mj, self.model, self.data
        mj.mj_resetData(m, d)
        tg = gravity_torques(self.build, q0)
        for _ in range(int(round(settle / m.opt.timestep))):
            d.qpos[self.qadr] = q0
            d.qvel[self.vadr] = 0.0
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[self.vadr] = tg
            mj.mj_step(m, d)
        d.qpos[self.qadr] = q0
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self.vadr] = tg
        mj.mj_forward(m, d)

    def apply_force(self, point: str, force: np.ndarray) -> None:
        """Add a world force (N; x, z) at a named point to ``qfrc_applied`` (current kinematics)."""
        mj, m, d = self.mj, self.model, self.data
        bid, px, pz = self._pts[self.point_names.index(point)]
        R = d.xmat[bid].reshape(3, 3)
        w = d.xpos[bid] + R @ np.array([px, 0.0, pz])
        mj.mj_applyFT(m, d, np.array([force[0], 0.0, force[1]]), np.zeros(3), w, bid, d.qfrc_applied)


def static_cop_error(build: Any, q: np.ndarray, contact: ContactSettings = ContactSettings(),
                     engine: "MujocoEngine | None" = None) -> float:
    """|CoP - ZMP| (m) at rest in posture ``q``: the sole's measured CoP after settling against
    the welded model's static ZMP."""
    eng = engine or MujocoEngine(build, contact)
    eng.place(np.asarray(q, float))
    cop = eng.cop()[0]
    n = build.n
    out = build.function("zmp")(np.asarray(q, float), np.zeros(n), np.zeros(n))
    r = float(np.ravel(out[0] if isinstance(out, tuple) else out)[0])
    return abs(cop - r)


@dataclass
class MujocoRun:
    """Time series of one MuJoCo run (SI units). ``t, q, qd, foot, heel_z, toe_z`` at the
    control samples (``n + 1`` rows); ``zmp`` (the controller's), ``mode``, ``cop``, ``cop_fz``,
    ``tau`` (command at the sample) per step (``n`` rows); ``points`` (rows, 2, P) and ``com`` (rows, 2;
    the whole robot's centre of mass, world x, z) at ``point_t``."""

    scenario: Scenario
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    foot: np.ndarray
    heel_z: np.ndarray
    toe_z: np.ndarray
    zmp: np.ndarray
    mode: np.ndarray
    cop: np.ndarray
    cop_fz: np.ndarray
    tau: np.ndarray
    other_contact: np.ndarray
    ends: np.ndarray  # (n, 2) heel, toe end of the sole loaded at the sample
    points: np.ndarray
    point_t: np.ndarray
    wall_s: float = 0.0
    diverged_at: float | None = None
    fallen_at: float | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    #: when (s) and why the controller refused a state and the run stopped there (None: it never did)
    controller_gave_up_at: float | None = None
    controller_gave_up: str | None = None
    com: np.ndarray | None = None
    #: the first sample (s) at which a motor was held at its effort limit (None: never) and those joints
    motor_saturated_at: float | None = None
    motors_saturated: list[str] = field(default_factory=list)

    @property
    def invariance(self) -> bool:
        """Whether invariance control was on."""
        return self.scenario.controller.law != "off"


@dataclass(frozen=True)
class PlantChange:
    """How the real robot's sensing and actuation differ from what the controller assumes (SI units):

    * ``noise_q`` (rad), ``noise_qd`` (rad/s): white Gaussian noise on the measured joint angles and rates;
    * ``delay`` (control steps): the measurements (angles, rates, wrench) reach the controller this late;
    * ``motor_K`` (1/s per joint, or None: the description's): the real motors' constants, so the real torque
      follows ``tau' = v - K_real tau`` while the controller integrates its own K;
    * ``wrench``: give the controller the sole's measured contact wrench each step
      (:meth:`Controller.step <zmpguard.runtime.controller.Controller.step>`'s ``wrench``);
    * ``torque``: give the controller the motors' measured torques each step (``step_v``'s ``torque``: joint
      torque sensors; the controller identifies the motor constants from them);
    * ``ideal``: the reference of a delay (with ``delay`` > 0, for a controller without an estimator): the best
      any prediction over the delay can do. The controller gets the newest measurement (of step ``k``)
      whenever no push acted within the last ``delay`` steps, which an exact model predicts exactly from the
      measurement of step ``k - delay`` and the inputs sent since; within ``delay`` steps of a push, which no
      measurement has shown yet, that prediction (the controller's model, its RK4 ``plant_step`` from the
      measured state and its own motor state of step ``k - delay`` with the inputs sent since);
    * ``seed``: of the noise.
    """

    noise_q: float = 0.0
    noise_qd: float = 0.0
    delay: int = 0
    motor_K: tuple[float, ...] | None = None
    wrench: bool = False
    torque: bool = False
    ideal: bool = False
    seed: int = 0

    @property
    def none(self) -> bool:
        """Whether the plant is what the controller assumes."""
        return (self.noise_q == 0 and self.noise_qd == 0 and self.delay == 0 and self.motor_K is None
                and not self.wrench and not self.torque)


class _Motors:
    """The real motors of a :class:`PlantChange` with other constants: ``tau' = v - K tau`` integrated
    exactly with v held, as the controller does with its own (mean torque over any part of the step);
    with ``limits`` they saturate there (:mod:`zmpguard.runtime.running.motors`)."""

    def __init__(self, K: np.ndarray, tau0: np.ndarray, limits: np.ndarray | None = None) -> None:
        self.K = np.asarray(K, float)
        self.tau = np.asarray(tau0, float).copy()
        self.tau0 = self.tau.copy()
        self.vK = self.tau.copy()
        self.limits = limits
        self.held = False  # a motor reaches its limit within this step (set by the run's SaturationRecord)

    def start(self, v: np.ndarray) -> None:
        """The step's input ``v`` held over it."""
        self.tau0 = self.tau.copy()
        self.vK = v / self.K
        self.held = False

    def tau_end(self, h: float) -> np.ndarray:
        """The unsaturated torque ``h`` (s) into the step."""
        return self.vK + (self.tau0 - self.vK) * np.exp(-self.K * h)

    def torque(self, s0: float, s1: float) -> np.ndarray:
        K = self.K
        if self.held:
            return saturated_mean(self.tau0, self.vK, K, s0, s1, self.limits)
        if s1 - s0 <= 0.0:
            return self.vK + (self.tau0 - self.vK) * np.exp(-K * s0)
        return self.vK + (self.tau0 - self.vK) * (np.exp(-K * s0) - np.exp(-K * s1)) / (K * (s1 - s0))

    def end(self, h: float) -> None:
        self.tau = self.tau_end(h)
        if self.held:
            hold_torques(self.tau, self.limits)


class _IdealPrediction:
    """The reference of a delay (:class:`PlantChange`'s ``ideal``): what the controller would get from a
    perfect prediction over ``D`` steps."""

    def __init__(self, ctl: Controller, D: int) -> None:
        if ctl.estimator is not None:
            raise SimulationError("the ideal prediction over a delay is the reference for a controller without an "
                                  "estimator (it replaces the estimator's own prediction)")
        self.ctl, self.n = ctl, ctl.n
        self._step = ctl.build.function("plant_step")
        self._h = np.array([ctl.dt])
        self._tau: deque[np.ndarray] = deque(maxlen=D + 1)  # the controller's motor state at each step's start
        self._v: deque[np.ndarray] = deque(maxlen=D)  # and the input it sent

    def state(self, meas: deque, pushed: bool) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q')`` for this step ``k``: the newest of ``meas`` (the measurements of steps
        ``max(0, k - D) .. k``), or, when ``pushed`` (a push acted within the last D steps), the model's
        prediction from the oldest, of step ``max(0, k - D)``."""
        self._tau.append(self.ctl.tau)
        if not pushed:
            return meas[-1][0], meas[-1][1]
        x = np.concatenate([meas[0][0], meas[0][1], self._tau[0]])
        for v in self._v:  # the inputs of steps max(0, k - D) .. k - 1
            x = np.asarray(self._step(x, v, self._h), float).ravel()
        return x[:self.n], x[self.n:2 * self.n]

    def record(self) -> None:
        """The input this step sent."""
        self._v.append(self.ctl.v)


def run_mujoco(engine: MujocoEngine, scenario: Scenario, progress: Callable[[int, int], None] | None = None,
               chunk: int = 500, plant: PlantChange | None = None, controller_build: Any = None,
               saturate: bool = True) -> MujocoRun:
    """Run ``scenario`` with the compiled controller on MuJoCo (see the module docstring); ``plant``
    changes the sensing and the actuation (:class:`PlantChange`; None: as the controller assumes);
    ``controller_build`` is the controller's build when it is not the engine's (a robot with the same
    joints whose masses differ: the reference of ``zmpguard robustness``).

    ``saturate`` (the default): the motors saturate at the description's effort limits
    (:mod:`zmpguard.runtime.running.motors`): in a step in which a motor reaches its limit MuJoCo gets
    the exact mean of the clipped motor torque over each of its steps, and the motor state the controller
    reads next is held at the limit; ``motor_saturated_at`` is the end of the first such step. False:
    MuJoCo gets whatever torque the controller asks."""
    mj, m, d, b = engine.mj, engine.model, engine.data, engine.build
    n, N, dt = b.n, scenario.n_steps, scenario.dt
    h = float(m.opt.timestep)
    S = control_substeps(dt, h)
    plant = None if plant is None or plant.none else plant
    ctl = Controller(b if controller_build is None else controller_build, scenario, record=False)
    engine.place(scenario.start)
    ctl.reset(scenario.start)
    sat = SaturationRecord(b.description, saturate)
    effort = sat.limits  # None: the motors do not saturate (saturate False, or no limits)
    if effort is not None:
        ctl.saturate_motors(effort)  # a start posture that needs more: the motors give their limits
    motors = (None if plant is None or plant.motor_K is None
              else _Motors(np.asarray(plant.motor_K), ctl.tau, effort))
    rng = np.random.default_rng(None if plant is None else plant.seed)
    # the measurements the controller gets (delayed by plant.delay steps: at first those of the start)
    D = 0 if plant is None else int(plant.delay)
    meas: deque[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = deque(maxlen=D + 1)
    # force windows: (first step, steps, point, force N)
    pulses = []
    pushed = np.zeros(N, bool)  # the steps a push acts in
    for p in scenario.pushes:
        k0, mm = p.steps(dt)
        pulses.append((k0, mm, p.point, np.asarray(p.impulse, float) / (mm * dt)))
        pushed[k0:k0 + mm] = True
    ideal = _IdealPrediction(ctl, D) if plant is not None and plant.ideal and D > 0 else None
    qa, va = engine.qadr, engine.vadr
    t = np.arange(N + 1) * dt
    Q = np.full((N + 1, n), np.nan)
    QD = np.full((N + 1, n), np.nan)
    FOOT = np.full((N + 1, 3), np.nan)
    HZ = np.full(N + 1, np.nan)
    TZ = np.full(N + 1, np.nan)
    ZMP = np.full(N, np.nan)
    MODE = np.zeros(N, int)
    COP = np.full(N, np.nan)
    CFZ = np.full(N, np.nan)
    TAU = np.full((N, n), np.nan)
    OTHER = np.zeros(N, bool)
    ENDS = np.zeros((N, 2), bool)
    stride = max(1, int(round(0.01 / dt)))
    pts, pts_t, coms = [], [], []
    i_r, i_m = _log_index(b, "r"), _log_index(b, "mode")
    bad_warn = int(mj.mjtWarning.mjWARN_BADQACC)
    t0 = time.perf_counter()
    diverged_at = fallen_at = None
    gave_up: tuple[float, str] | None = None
    K = N
    for k in range(N):
        Q[k], QD[k] = d.qpos[qa], d.qvel[va]
        FOOT[k] = engine.foot()
        HZ[k], TZ[k] = engine.end_heights()
        active = [(pt, F) for (k0, mm, pt, F) in pulses if k0 <= k < k0 + mm]

        def measure(tau_now: np.ndarray) -> None:
            # the CoP (and the sole's wrench) at t_k, with the motor torque at t_k applied
            d.qfrc_applied[:] = 0.0
            TAU[k] = tau_now
            d.qfrc_applied[va] = TAU[k]
            if active:
                mj.mj_kinematics(m, d)
                for pt, F in active:
                    engine.apply_force(pt, F)
            mj.mj_forward(m, d)
            COP[k], CFZ[k], OTHER[k], ENDS[k, 0], ENDS[k, 1] = engine.cop()
            if k % stride == 0:
                pts.append(engine.points())
                pts_t.append(t[k])
                coms.append(d.subtree_com[0, [0, 2]].copy())  # the world body's subtree: the whole robot

        try:
            if plant is None:
                ctl.step_v(t[k], Q[k], QD[k])
                measure(ctl.torque(0.0, 0.0))
            else:  # measured first: the controller may be given the sole's wrench at t_k
                tau_k = ctl.tau if motors is None else motors.tau.copy()  # the motors' torque at t_k
                measure(tau_k)
                qm = Q[k] + (rng.normal(0.0, plant.noise_q, n) if plant.noise_q > 0 else 0.0)
                qdm = QD[k] + (rng.normal(0.0, plant.noise_qd, n) if plant.noise_qd > 0 else 0.0)
                meas.append((qm, qdm, engine.wrench.copy() if plant.wrench else None))
                qm, qdm, wm = meas[0]  # those of step max(0, k - D)
                if ideal is not None:
                    qm, qdm = ideal.state(meas, bool(pushed[max(0, k - D):k].any()))
                ctl.step_v(t[k], qm, qdm, wrench=wm, torque=tau_k if plant.torque else None)
        except ControllerGaveUp as exc:
            # only a refused state ends the run: a setup refusal (a SimulationError naming what to fix, e.g.
            # measured torques with a known delay) stays the user's one line, not a verdict on the run.
            # The controller refuses a (finite) MuJoCo state its model cannot balance, e.g. a non-finite command
            # once the robot has fallen far: the run ends there, a failure of the run, not of the study
            gave_up = (float(t[k]), str(exc))
            K = k
            log.info("the controller gave up at t = %.4f s (%s); the run stops there", t[k], exc)
            break
        if plant is not None:
            if ideal is not None:
                ideal.record()
            if motors is not None:
                motors.start(ctl.v)
        lg = ctl.log_vector  # the step's log, the controller's own buffer (no copy)
        ZMP[k], MODE[k] = lg[i_r], int(lg[i_m])
        # a motor reaches its limit within this step (the end torque: the controller's motor state, or the real
        # motors'): the saturated torque, and the state held at the step's end
        held = sat.note(ctl.tau if motors is None else motors.tau_end(dt), float(t[k + 1]))
        if motors is not None:
            motors.held = held
        for j in range(S):
            d.qfrc_applied[:] = 0.0
            if motors is not None:
                d.qfrc_applied[va] = motors.torque(j * h, (j + 1) * h)
            elif held:
                d.qfrc_applied[va] = ctl.saturated_torque(j * h, (j + 1) * h, effort)
            else:
                d.qfrc_applied[va] = ctl.torque(j * h, (j + 1) * h)
            if active:
                if j:
                    mj.mj_kinematics(m, d)
                for pt, F in active:
                    engine.apply_force(pt, F)
            mj.mj_step(m, d)
        if motors is not None:
            motors.end(dt)
        if held or (effort is not None and motors is not None):
            # the controller's motor state too: held with the motors (without real motors of their own it is
            # theirs, so it passed the limit exactly when they did), else its model of them, clipped
            ctl.saturate_motors(effort)
        if d.warning[bad_warn].number > 0 or not np.all(np.isfinite(d.qpos)):
            # MuJoCo resets the state of a bad step: keep the run up to the last good sample
            diverged_at = float(t[k + 1])
            K = k
            log.warning("MuJoCo became unstable at t = %.4f s; the run stops there", diverged_at)
            break
        if abs(math.degrees(d.qpos[engine.fq[2]])) > FALL_PITCH_DEG:
            fallen_at = float(t[k + 1])
            K = k + 1
            break
        if progress is not None and (k + 1) % chunk == 0:
            progress(k + 1, N)
    if diverged_at is None:
        Q[K], QD[K] = d.qpos[qa], d.qvel[va]
        FOOT[K] = engine.foot()
        HZ[K], TZ[K] = engine.end_heights()
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        pts.append(engine.points())
        pts_t.append(t[K])
        coms.append(d.subtree_com[0, [0, 2]].copy())
    if K < N:
        t, Q, QD, FOOT, HZ, TZ = t[:K + 1], Q[:K + 1], QD[:K + 1], FOOT[:K + 1], HZ[:K + 1], TZ[:K + 1]
        ZMP, MODE, COP, CFZ, TAU, OTHER = ZMP[:K], MODE[:K], COP[:K], CFZ[:K], TAU[:K], OTHER[:K]
        ENDS = ENDS[:K]
    if progress is not None:
        progress(N, N)
    return MujocoRun(scenario=scenario, t=t, q=Q, qd=QD, foot=FOOT, heel_z=HZ, toe_z=TZ, zmp=ZMP, mode=MODE,
                     cop=COP, cop_fz=CFZ, tau=TAU, other_contact=OTHER, ends=ENDS, points=np.array(pts),
                     point_t=np.array(pts_t), wall_s=time.perf_counter() - t0, diverged_at=diverged_at,
                     fallen_at=fallen_at, com=np.array(coms).reshape(-1, 2),
                     controller_gave_up_at=None if gave_up is None else gave_up[0],
                     controller_gave_up=None if gave_up is None else gave_up[1],
                     **sat.summary(b.joint_names))


def control_substeps(dt: float, timestep: float) -> int:
    """MuJoCo steps of ``timestep`` (s) per control step ``dt`` (s); refused (one line naming the
    scenario's ``dt``) unless ``dt`` is a whole multiple of the timestep."""
    S = int(round(dt / timestep))
    if S < 1 or abs(S * timestep - dt) > 1e-9 * dt:
        # the scenario's dt is what a user sets (MuJoCo's step is zmpguard's contact setting)
        near = max(1, S) * timestep
        raise ScenarioError(f"the control period {dt:g} s is not a multiple of MuJoCo's timestep {timestep:g} s; set "
                            f"the scenario's dt to a multiple of {timestep:g} s (e.g. {near:g} s)", "dt")
    return S


def _log_index(build: Any, name: str) -> int:
    k = 0
    for nm, size in build.log_layout:
        if nm == name:
            return k
        k += size
    raise SimulationError(f"the build's log has no {name!r}")


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def summarize_run(run: MujocoRun, own: SimulationResult | None, heel: float, toe: float,
                  lower: np.ndarray, upper: np.ndarray) -> dict[str, Any]:
    """The per-run figures of the module docstring (lengths in mm where the key says so)."""
    sc = run.scenario
    t = run.t
    pitch = np.degrees(np.abs(run.foot[:, 2]))
    # lift: height of each sole end above the floor (0 while it touches; the settled sole
    # sinks about 0.1 mm into the soft contact, and unloading an end only raises it to 0)
    heel_lift = np.maximum(run.heel_z, 0.0)
    toe_lift = np.maximum(run.toe_z, 0.0)
    heel_x = run.foot[:, 0] + heel * np.cos(run.foot[:, 2])
    slip = np.abs(heel_x - heel_x[0])
    ok = np.isfinite(run.heel_z) & np.isfinite(run.toe_z)
    flat = (heel_lift < FLAT_LIFT) & (toe_lift < FLAT_LIFT) & ok
    tipped = pitch > TIP_PITCH_DEG
    tipped_at = _first(t, tipped)
    ts = t[:-1]
    window = np.zeros(len(ts), bool)
    for p in sc.pushes:
        k0, mm = p.steps(sc.dt)
        window |= (ts >= k0 * sc.dt - 1e-12) & (ts < (k0 + mm) * sc.dt + POST_PUSH_WINDOW)
    both = run.ends[:, 0] & run.ends[:, 1] & np.isfinite(run.cop)
    cmp_mask = both & ~window
    dz = np.abs(run.cop - run.zmp)
    cop_vs_zmp = float(np.max(dz[cmp_mask])) if cmp_mask.any() else float("nan")
    cop_vs_zmp_window = float(np.nanmax(dz[both & window])) if (both & window).any() else 0.0
    body_contact_at = _first(ts, run.other_contact)
    qfin = np.all(np.isfinite(run.q), axis=1)
    lim = np.any((run.q < lower - 1e-3) | (run.q > upper + 1e-3), axis=1) & qfin
    limit_at = _first(t, lim)
    final_error = float(np.max(np.abs(run.q[-1] - sc.trajectory.final))) if qfin[-1] else float("inf")
    end_flat = bool(flat[-1])
    partial = ~(run.ends[:, 0] & run.ends[:, 1])
    reasons: list[tuple[float, str]] = []
    if run.diverged_at is not None:
        reasons.append((run.diverged_at, f"MuJoCo diverged at t = {run.diverged_at:.3f} s"))
    if run.controller_gave_up_at is not None:
        reasons.append((run.controller_gave_up_at, f"the controller gave up at t = {run.controller_gave_up_at:.3f} s "
                                                   f"({run.controller_gave_up})"))
    if tipped_at is not None:
        reasons.append((tipped_at, f"the foot tipped (pitch > {TIP_PITCH_DEG:g} deg) at t = {tipped_at:.3f} s"))
    if body_contact_at is not None:
        reasons.append((body_contact_at, f"a link other than the sole touched the floor at t = {body_contact_at:.3f} s"))
    failure = min(reasons, key=lambda r: r[0])[1] if reasons else None
    if failure is None and not end_flat:
        failure = "the foot is not flat on the floor at the end"
    if failure is None and final_error >= RECOVERY_TOL:
        failure = f"final posture error {final_error:.3g} rad >= {RECOVERY_TOL} rad"
    out: dict[str, Any] = {
        "invariance": run.invariance, "law": sc.controller.law,
        "max_pitch_deg": float(np.nanmax(pitch)),
        "max_heel_lift_mm": float(max(0.0, np.nanmax(heel_lift))) * 1e3,
        "max_toe_lift_mm": float(max(0.0, np.nanmax(toe_lift))) * 1e3,
        "slip_mm": float(np.nanmax(slip)) * 1e3,
        "cop_min": float(np.nanmin(run.cop)) if np.isfinite(run.cop).any() else None,
        "cop_max": float(np.nanmax(run.cop)) if np.isfinite(run.cop).any() else None,
        "cop_vs_zmp_mm": cop_vs_zmp * 1e3,
        "cop_vs_zmp_in_push_window_mm": cop_vs_zmp_window * 1e3,
        "partial_contact_fraction": float(np.mean(partial)) if partial.size else 0.0,
        "fallen_at": run.fallen_at,
        "tipped": tipped_at is not None, "tipped_at": tipped_at,
        "body_contact_at": body_contact_at, "joint_limit_at": limit_at,
        "diverged_at": run.diverged_at, "final_error": final_error,
        "controller_gave_up_at": run.controller_gave_up_at, "controller_gave_up": run.controller_gave_up,
        "recovered": failure is None, "failure": failure,
        # the motors saturate at their effort limits (zmpguard.runtime.running.motors; s, None: never)
        "motor_saturated_at": run.motor_saturated_at, "motors_saturated": list(run.motors_saturated),
        "flat_until": _first(t, ~flat), "end_flat": end_flat,
        "wall_s": run.wall_s,
    }
    if own is not None:
        # while the foot has stayed flat (up to the first sample it is not)
        k_end = np.flatnonzero(~flat)
        kf = int(k_end[0]) if k_end.size else len(t)
        kf = min(kf, len(own.t), len(t))
        dq = np.abs(run.q[:kf] - own.q[:kf])
        out["max_joint_diff_rad"] = float(np.max(dq)) if kf else 0.0
        kz = min(kf, len(own.zmp), len(run.zmp))
        # outside the push windows: there an impulse (own plant) and a one-step force (MuJoCo) differ by design
        zd = np.abs(run.zmp[:kz] - own.zmp[:kz])[~window[:kz]]
        out["max_zmp_diff_mm"] = float(np.max(zd)) * 1e3 if zd.size else 0.0
        out["own_recovered"] = bool(own.summary.get("recovered"))
        out["own_failure"] = own.summary.get("failure")
    return out


@dataclass
class ValidationResult:
    """Both MuJoCo runs, zmpguard's own runs of the same scenario, and the summary. ``meta``
    holds what a saved run needs to be redrawn without the build (joint and point names,
    stick-figure segments, the robot description, the provenance)."""

    #: the model kind (:mod:`zmpguard.runtime.kinds`; a 3-D validation is a SpatialValidation)
    kind: ClassVar[str] = PLANAR

    runs: dict[str, MujocoRun]
    own: dict[str, SimulationResult]
    summary: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)

    def save(self, out_dir: "str | Path") -> dict[str, Path]:
        """Write ``validate.json`` and ``<scenario>_mujoco_<run>.npz`` into ``out_dir`` (each ``.npz``
        also holds what :func:`zmpguard.runtime.mujoco_result.load_mujoco_result` needs to
        animate or report it without the build)."""
        import json

        from zmpguard.runtime.files import atomic_write, publish_together

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with publish_together():  # every run's file and the summary, or none
            return self._write(out, atomic_write, json)

    def _write(self, out: Path, atomic_write: Any, json: Any) -> dict[str, Path]:
        paths: dict[str, Path] = {}
        for name, r in self.runs.items():
            p = out / f"{r.scenario.name}_mujoco_{name}.npz"
            arrays = {k: getattr(r, k) for k in ("t", "q", "qd", "foot", "heel_z", "toe_z", "zmp", "mode", "cop",
                                                 "cop_fz", "tau", "other_contact", "ends", "points", "point_t")}
            if r.com is not None:
                arrays["com"] = r.com
            arrays.update(_redraw_arrays(r, self.summary, self.meta))
            atomic_write(p, lambda f, a=arrays: np.savez_compressed(f, **a), binary=True)
            paths[name] = p
        p = out / "validate.json"
        atomic_write(p, lambda f: json.dump(self.summary, f, indent=2))
        paths["summary"] = p
        return paths


def _redraw_arrays(run: MujocoRun, summary: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The keys of a saved run that say what it is (the layout read by
    :func:`zmpguard.runtime.mujoco_result.load_mujoco_result`)."""
    import json

    shared = {k: v for k, v in summary.items() if k not in ("invariance", "nominal")}
    return {"engine": np.array("mujoco"), "scenario_json": np.array(json.dumps(run.scenario.to_dict())),
            "summary_json": np.array(json.dumps(run.summary)), "validation_json": np.array(json.dumps(shared)),
            "joint_names": np.array(list(meta.get("joint_names", run.scenario.joint_names))),
            "point_names": np.array(list(meta.get("point_names", []))),
            "segments": np.array(meta.get("segments", []), dtype=int).reshape(-1, 2),
            "description_json": np.array(json.dumps(meta.get("description", {}))),
            "provenance_json": np.array(json.dumps(meta.get("provenance", {})))}


def validate(build: Any, scenario: Any, engine: str = "mujoco", contact: ContactSettings | None = None,
             margin: float = 0.0, progress: Callable[[int, int], None] | None = None) -> Any:
    """Run ``scenario`` with and without invariance control on MuJoCo and on zmpguard's own plant.

    Either model kind: a 3-D scenario runs with the sole on a free joint
    (:func:`zmpguard.runtime.contact.validate_spatial.spatial_validation`, its
    :class:`~zmpguard.runtime.contact.validate_spatial.SpatialValidation`; no own-plant
    comparison yet); the rest of this docstring is the planar one.

    ``margin`` (m), when not 0, sets the scenario's ``constraints.zmp_margin`` for these runs
    (the controller keeps the ZMP that far inside the bounds: with the bound exactly on the
    heel the real foot rocks onto it); every verdict is still judged against the real foot. Returns a :class:`ValidationResult` whose ``summary``
    has ``invariance`` and ``nominal`` (each with :data:`JSON_KEYS` and more, see
    :func:`summarize_run`), the contact settings, the start-up model check and the static
    CoP error of the start posture.
    """
    if engine != "mujoco":
        raise SimulationError(f"unknown engine {engine!r}; the only engine is 'mujoco'")
    if kind_of(build) == SPATIAL:
        from zmpguard.runtime.contact.validate_spatial import spatial_validation

        require_same_kind(scenario, build)
        return spatial_validation(build, scenario, contact, margin, progress)
    if margin:
        from zmpguard.runtime.inputs import number

        margin = number(margin, "--margin", ScenarioError, lo=0.0, unit="m")  # a margin moves the bounds inward
        try:
            scenario = scenario.with_constraints(replace(scenario.constraints, zmp_margin=float(margin)))
            scenario.params(build)  # validates the margin against the bounds
        except ScenarioError as exc:
            y_l, y_u = scenario.bounds
            raise ScenarioError(f"{exc}; the bounds [{y_l:g}, {y_u:g}] m leave room for a margin below "
                                f"{(y_u - y_l) / 2:g} m: choose a smaller --margin", "--margin") from None
    contact = contact or ContactSettings(friction=scenario.friction)
    eng = MujocoEngine(build, contact)
    static = static_cop_error(build, scenario.start, engine=eng)
    heel, toe = (float(x) for x in build.support)
    y_l, y_u = scenario.admissible
    warnings = []
    if scenario.bounds[0] < heel - 1e-12 or scenario.bounds[1] > toe + 1e-12:
        warnings.append(f"the scenario's ZMP bounds [{scenario.bounds[0]:g}, {scenario.bounds[1]:g}] m reach beyond "
                        f"the foot [{heel:g}, {toe:g}] m; the verdicts use the foot")
    runs: dict[str, MujocoRun] = {}
    own: dict[str, SimulationResult] = {}
    summary: dict[str, Any] = {"scenario": scenario.name, "robot": scenario.robot, "engine": "mujoco",
                               "contact": contact.to_dict(), "model_check": eng.model_check,
                               "static_cop_error_mm": static * 1e3, "support": [heel, toe],
                               "bounds": [float(y_l), float(y_u)], "margin": float(scenario.constraints.zmp_margin),
                               "warnings": warnings,
                               "post_push_window_s": POST_PUSH_WINDOW, "flat_lift_mm": FLAT_LIFT * 1e3,
                               "tip_pitch_deg": TIP_PITCH_DEG}
    total = 2 * scenario.n_steps
    for i, (name, law) in enumerate((("invariance", scenario.corrective_law), ("nominal", "off"))):
        sc = scenario.with_law(law)
        prog = None if progress is None else (lambda k, _n, off=i * scenario.n_steps: progress(off + k, total))
        own[name] = simulate(build, sc, warn=False)
        runs[name] = run_mujoco(eng, sc, progress=prog)
        runs[name].summary = summarize_run(runs[name], own[name], heel, toe, eng.lower, eng.upper)
        summary[name] = runs[name].summary
    from zmpguard.runtime.running.simulate import provenance  # the version lookup, in one place

    meta = {"joint_names": list(build.joint_names), "point_names": list(build.point_names),
            "segments": [list(sg) for sg in getattr(build, "segments", [])],
            "description": dict(build.description), "provenance": provenance(build)}
    return ValidationResult(runs, own, summary, meta)
