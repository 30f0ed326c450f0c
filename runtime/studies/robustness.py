"""How the controller fares on a robot that is not its model: MuJoCo with a free foot, one change per row.

Each row changes the world the controller runs in while the controller keeps its model: link
masses, centres of mass and inertias, the motors' constant K, joint damping and friction,
measurement noise, a transport delay, the ground's friction and stiffness, and whether the
controller is given the sole's measured contact wrench. A row runs the scenario on MuJoCo
(:func:`zmpguard.runtime.validate.run_mujoco`, the stance foot free on the floor) with the
disturbance estimator of the scenario's ``estimation:`` block (``on``), without it (``off``) and,
as the reference of what a perfect model achieves in that world, with the controller built for the
changed robot itself and no estimator (``exact``: the row's masses, CoMs, inertias and motor
constants written into the description, one more build per such row; for a row with a delay, that
controller given the ideal prediction over it: the true state except within the delay after a push,
:class:`~zmpguard.runtime.validate.PlantChange`'s ``ideal``), and reports the verdict judged on MuJoCo's real contact (:func:`~zmpguard.runtime.validate.summarize_run`:
recovered, foot pitch, heel and toe lift, ``|CoP - ZMP|``, the final posture error) and, on request,
the largest shoulder push it recovers (the scenario's first push scaled, bisected on MuJoCo).
A delay in the world is known to the estimator (``estimation.delay``): the ``on`` runs predict over
it; the ``off`` runs do not.

**Row specs** (``zmpguard robustness --perturb SPEC``; items of one row joined by ``;``)::

    none                     the robot as modelled
    mass=+5%                 every link's mass (and inertia, a uniform density change) +5 %
    mass.trunk=-10%          one link
    com.trunk=+0.02          a link's CoM moved 2 cm along its frame's x (``=DX,DZ``: x and z, m)
    inertia=+20%             every link's rotational inertia (``inertia.LINK=...``: one link)
    K=-20%                   every motor's constant K (``K.JOINT=...``: one joint); the controller keeps its own
    damping=0.5              viscous joint damping, N m s/rad (``damping.JOINT=...``)
    friction=1.0             dry joint friction, N m (``friction.JOINT=...``)
    noise=0.002              white noise on the measured angles, rad (``noise=Q,QD``: and on the rates, rad/s)
    delay=5ms                transport delay of the measurements (``delay=5``: control steps)
    ground_friction=0.3      the sole's sliding friction coefficient
    ground_stiffness=0.02    the contact's time constant, s (MuJoCo solref; 0.005 s by default: larger is softer)
    wrench                   the controller is given the sole's measured contact wrench (a sole F/T sensor)
    torque                   the controller is given the motors' measured torques (joint torque sensors): the
                             estimator identifies the motor constants from them (``K=+20%;torque``)

**Monte Carlo** (:func:`monte_carlo_robustness`): sample ``i`` of seed ``S`` draws every link mass
(uniform, +-``mass``), the trunk's CoM (+-``com`` in x and z), every inertia (+-``inertia``) and
every motor constant (+-``K``) from ``numpy.random.default_rng(SeedSequence(S, spawn_key=(i,)))``;
both modes run the same robot (paired), on any executor.
"""

from __future__ import annotations

import logging
import math
import re
import time
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.kinds import SPATIAL, kind_of
from zmpguard.runtime.setup.estimation import EstimationSettings
from zmpguard.runtime.studies.executors import run_tasks
from zmpguard.runtime.setup.scenario import Push, Scenario
from zmpguard.runtime.contact.validate import (FLAT_LIFT, POST_PUSH_WINDOW, MujocoEngine, PlantChange, run_mujoco,
                                               summarize_run)

__all__ = ["Perturbation", "parse_perturbation", "DEFAULT_ROWS", "perturbed_engine", "run_row", "Robustness",
           "robustness", "push_limit_mujoco", "limit_verdict", "LIMIT_VERDICTS", "monte_carlo_robustness", "sample_perturbation", "MODES",
           "MEASUREMENTS",
           "plot_robustness", "MC_DEFAULTS", "ALL_MODES", "exact_build", "parse_widths"]

log = logging.getLogger(__name__)

#: the modes ``zmpguard robustness`` runs by default: the scenario's estimator on / off
MODES = ("on", "off")
#: every mode: also ``exact``, the controller built for the changed robot (the reference; module docstring)
ALL_MODES = ("on", "off", "exact")
#: the rows ``zmpguard robustness`` runs without ``--perturb`` (the issue's table)
DEFAULT_ROWS: tuple[str, ...] = (
    "none", "noise=0.0005", "noise=0.002", "noise=0.002,0.02", "ground_friction=0.5", "ground_friction=0.3",
    "ground_stiffness=0.02", "delay=1ms", "delay=2ms", "delay=5ms", "delay=10ms", "delay=5ms;wrench",
    "delay=10ms;wrench", "wrench", "mass.trunk=+10%", "mass.trunk=+5%", "mass.trunk=-5%", "mass.trunk=-10%",
    "mass=+10%", "mass=+5%", "mass=-5%", "mass=-10%", "com.trunk=+0.02", "com.trunk=-0.02", "inertia=+20%", "K=-20%", "K=+20%", "damping=0.5", "friction=1.0",
)
#: half-widths of the Monte-Carlo draws (relative, except ``com`` in m)
MC_DEFAULTS: dict[str, float] = {"mass": 0.10, "com": 0.02, "inertia": 0.20, "K": 0.20}


@dataclass(frozen=True)
class Perturbation:
    """One row: how the world differs from the controller's model (module docstring; SI units).

    ``masses``, ``inertias``, ``motor_K``: name (``*``: every link / joint) -> relative change;
    ``com``: link -> (dx, dz) in the link frame (m); ``damping`` (N m s/rad), ``friction`` (N m):
    joint -> value; ``noise_q`` (rad), ``noise_qd`` (rad/s); ``delay`` (s) or ``delay_in_steps`` (control
    steps, when given so); ``ground_friction``;
    ``ground_stiffness`` (solref time constant, s); ``wrench``: the measured wrench is given; ``torque``: the
    motors' measured torques are given (the estimator identifies the motor constants from them)."""

    name: str = "none"
    masses: tuple[tuple[str, float], ...] = ()
    com: tuple[tuple[str, float, float], ...] = ()
    inertias: tuple[tuple[str, float], ...] = ()
    motor_K: tuple[tuple[str, float], ...] = ()
    damping: tuple[tuple[str, float], ...] = ()
    friction: tuple[tuple[str, float], ...] = ()
    noise_q: float = 0.0
    noise_qd: float = 0.0
    delay: float = 0.0
    delay_in_steps: int | None = None
    ground_friction: float | None = None
    ground_stiffness: float | None = None
    wrench: bool = False
    torque: bool = False

    @property
    def changes_model(self) -> bool:
        """Whether the row changes what the description holds (masses, CoMs, inertias, motor K)."""
        return bool(self.masses or self.com or self.inertias or self.motor_K)

    def described(self, description: Mapping[str, Any]) -> dict[str, Any]:
        """The robot description with the row's masses, CoMs, inertias and motor constants applied exactly as
        :func:`perturbed_engine` applies them to MuJoCo's model (a mass change scales the link's inertia
        too; a CoM moves in the link's frame), so that a build of it is the changed robot's exact model."""
        import copy

        desc = copy.deepcopy(dict(description))
        links = desc["links"]

        def pick(name: str) -> list[dict[str, Any]]:
            return list(links) if name == "*" else [lk for lk in links if str(lk["name"]) == name]

        def scaled(inertia: Any, f: float) -> Any:  # planar: one number; spatial: the six entries
            return [float(x) * f for x in inertia] if isinstance(inertia, (list, tuple)) else float(inertia) * f

        for name, rel in self.masses:
            for lk in pick(name):
                lk["mass"] = float(lk["mass"]) * (1.0 + rel)
                lk["inertia"] = scaled(lk["inertia"], 1.0 + rel)
        for name, rel in self.inertias:
            for lk in pick(name):
                lk["inertia"] = scaled(lk["inertia"], 1.0 + rel)
        for name, dx, dz in self.com:
            for lk in pick(name):
                c = [float(x) for x in lk["com"]]  # x and the vertical: (x, z) planar, (x, y, z) spatial
                lk["com"] = [c[0] + dx, c[1] + dz] if len(c) == 2 else [c[0] + dx, c[1], c[2] + dz]
        for name, rel in self.motor_K:
            for lk in links[1:]:
                if name == "*" or str(lk["joint"]["name"]) == name:
                    lk["joint"]["K"] = float(lk["joint"]["K"]) * (1.0 + rel)
        return desc

    def delay_steps(self, dt: float) -> int:
        """The delay in control steps of ``dt`` s."""
        return self.delay_in_steps if self.delay_in_steps is not None else int(round(self.delay / dt))

    def plant(self, build: Any, dt: float, seed: int = 0) -> PlantChange:
        """The sensing and actuation part (:class:`~zmpguard.runtime.validate.PlantChange`)."""
        K = None
        if self.motor_K:
            base = np.array([float(lk["joint"]["K"]) for lk in build.description["links"][1:]])
            K = base.copy()
            for name, rel in self.motor_K:
                idx = range(build.n) if name == "*" else [list(build.joint_names).index(name)]
                for i in idx:
                    K[i] = base[i] * (1.0 + rel)
            K = tuple(float(k) for k in K)
        return PlantChange(noise_q=self.noise_q, noise_qd=self.noise_qd, delay=self.delay_steps(dt), motor_K=K,
                           wrench=self.wrench, torque=self.torque, seed=seed)


_PCT = re.compile(r"^([+-]?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?)\s*%$")


def _rel(v: str, where: str) -> float:
    m = _PCT.match(v.strip())
    if m:
        return float(m.group(1)) / 100.0
    raise ScenarioError(f"expected a relative change such as +10% or -5%, found {v!r}", where)


def _num(v: str, where: str, unit: str, lo: float = 0.0) -> float:
    try:
        x = float(v)
    except ValueError:
        raise ScenarioError(f"expected a number ({unit}), found {v!r}", where) from None
    if not math.isfinite(x) or x < lo:
        raise ScenarioError(f"expected a finite number >= {lo:g} ({unit}), found {v!r}", where)
    return x


def parse_perturbation(spec: str, build: Any) -> Perturbation:
    """A row from its spec (module docstring), checked against the robot (link and joint names).
    A bad item raises one :class:`ScenarioError` naming it and what is expected."""
    links = [str(lk["name"]) for lk in build.description["links"]]
    joints = list(build.joint_names)
    kw: dict[str, Any] = {k: [] for k in ("masses", "com", "inertias", "motor_K", "damping", "friction")}
    out: dict[str, Any] = {}
    spec = str(spec).strip()
    where = f"--perturb {spec}"
    for item in (s.strip() for s in spec.split(";")):
        if not item or item == "none":
            continue
        key, eq, val = (t.strip() for t in item.partition("="))
        head, _, target = key.partition(".")
        if head in ("wrench", "torque") and not eq and not target:
            out[head] = True
            continue
        if not eq or not val:
            raise ScenarioError(f"expected KEY=VALUE (or wrench, torque), found {item!r}", where)
        if head in ("mass", "inertia", "com"):
            name = target or "*"
            if name != "*" and name not in links:
                raise ScenarioError(f"unknown link {name!r}; links: {', '.join(links)}", where)
            if head == "com":
                parts = [p.strip() for p in val.split(",")]
                if len(parts) not in (1, 2):
                    raise ScenarioError(f"com takes DX or DX,DZ (m), found {val!r}", where)
                dx = _num(parts[0], where, "m", lo=-1.0)
                dz = _num(parts[1], where, "m", lo=-1.0) if len(parts) == 2 else 0.0
                kw["com"].append((name, dx, dz))
            else:
                kw["masses" if head == "mass" else "inertias"].append((name, _rel(val, where)))
        elif head in ("K", "damping", "friction"):
            name = target or "*"
            if name != "*" and name not in joints:
                raise ScenarioError(f"unknown joint {name!r}; joints: {', '.join(joints)}", where)
            if head == "K":
                kw["motor_K"].append((name, _rel(val, where)))
            else:
                kw[head].append((name, _num(val, where, "N m s/rad" if head == "damping" else "N m")))
        elif head == "noise" and not target:
            parts = [p.strip() for p in val.split(",")]
            if len(parts) not in (1, 2):
                raise ScenarioError(f"noise takes Q or Q,QD (rad, rad/s), found {val!r}", where)
            out["noise_q"] = _num(parts[0], where, "rad")
            out["noise_qd"] = _num(parts[1], where, "rad/s") if len(parts) == 2 else 0.0
        elif head == "delay" and not target:
            if val.endswith("ms"):
                out["delay"] = _num(val[:-2], where, "ms") * 1e-3
            elif val.endswith("s"):
                out["delay"] = _num(val[:-1], where, "s")
            else:
                steps = _num(val, where, "control steps")
                if steps != int(steps):
                    raise ScenarioError(f"a delay in steps is a whole number, found {val!r} (or give 5ms)", where)
                out["delay_in_steps"] = int(steps)
        elif head in ("ground_friction", "ground_stiffness") and not target:
            x = _num(val, where, "" if head == "ground_friction" else "s")
            if x <= 0:
                raise ScenarioError(f"{head} must be > 0, found {val!r}", where)
            out[head] = x
        else:
            raise ScenarioError(f"unknown item {item!r}; known: mass, com, inertia (.LINK), K, damping, friction "
                                f"(.JOINT), noise, delay, ground_friction, ground_stiffness, wrench, torque", where)
    return Perturbation(name=spec or "none", **{k: tuple(v) for k, v in kw.items()}, **out)


def perturbed_engine(build: Any, scenario: Scenario, pert: Perturbation) -> MujocoEngine:
    """The build's MuJoCo model (checked against the build, :class:`MujocoEngine`), then changed by
    ``pert``'s robot and ground items (the constants MuJoCo derives from them recomputed)."""
    from zmpguard.runtime.contact.mjcf import ContactSettings

    contact = ContactSettings(friction=pert.ground_friction or scenario.friction)
    if pert.ground_stiffness is not None:
        contact = replace(contact, solref=(float(pert.ground_stiffness), 1.0))
    eng = MujocoEngine(build, contact)
    mj, m = eng.mj, eng.model
    links = [str(lk["name"]) for lk in build.description["links"]]

    def bodies(name: str) -> list[int]:
        return [m.body(lk).id for lk in links] if name == "*" else [m.body(name).id]

    for name, rel in pert.masses:  # a density change: mass and inertia scale together
        for i in bodies(name):
            m.body_mass[i] *= 1.0 + rel
            m.body_inertia[i] *= 1.0 + rel
    for name, rel in pert.inertias:
        for i in bodies(name):
            m.body_inertia[i] *= 1.0 + rel
    for name, dx, dz in pert.com:
        for i in bodies(name):
            m.body_ipos[i][0] += dx
            m.body_ipos[i][2] += dz
    for attr, items in (("dof_damping", pert.damping), ("dof_frictionloss", pert.friction)):
        for name, val in items:
            js = build.joint_names if name == "*" else [name]
            for j in js:
                getattr(m, attr)[m.joint(j).dofadr[0]] = val
    mj.mj_setConst(m, eng.data)
    return eng


def exact_build(build: Any, pert: Perturbation) -> Any:
    """The build of the changed robot itself (:meth:`Perturbation.described`), next to ``build`` and with its
    options, generated once per row (cached by its key) and run by the CasADi interpreter: no compile (a
    reference run on MuJoCo spends its time in MuJoCo; the interpreter's controller step costs tens of
    microseconds against MuJoCo's milliseconds). ``build`` when the row leaves the description as it is."""
    if not pert.changes_model:
        return build
    from pathlib import Path

    from zmpguard.codegen.build import BuildOptions  # lazy: code generation, only for the reference mode
    from zmpguard.runtime.loading.library import load_build

    raw = dict(build.manifest.get("options") or {})
    opts = BuildOptions(**{k: (tuple(v) if k == "extra_flags" else v) for k, v in raw.items()})
    return load_build(pert.described(build.description), build_root=Path(build.path).parent, options=opts,
                      backend="interpreter")


def _scenario_for(scenario: Scenario, mode: str, pert: Perturbation) -> Scenario:
    """The scenario of one mode: ``on`` the scenario's estimation block (its defaults if it has none)
    knowing the row's delay; ``off`` and ``exact`` no estimation."""
    if mode in ("off", "exact"):
        return scenario.with_estimation(EstimationSettings())
    est = scenario.estimation if scenario.estimation.enabled else replace(EstimationSettings(), enabled=True)
    return scenario.with_estimation(replace(est, delay=pert.delay_steps(scenario.dt)))


def run_row(build: Any, scenario: Scenario, pert: Perturbation, mode: str, seed: int = 0,
            engine: MujocoEngine | None = None, controller_build: Any = None) -> dict[str, Any]:
    """One MuJoCo run of ``scenario`` in the world ``pert`` with the estimator ``on``, ``off``, or the
    controller of the changed robot (``exact``; ``controller_build``, default :func:`exact_build`): the
    summary of :func:`~zmpguard.runtime.validate.summarize_run` (verdicts on the real contact)."""
    if mode not in ALL_MODES:
        raise ScenarioError(f"unknown mode {mode!r}; choose {', '.join(ALL_MODES)}", "modes")
    if kind_of(build) == SPATIAL:
        return _spatial_row(build, scenario, pert, mode)
    eng = engine or perturbed_engine(build, scenario, pert)
    sc = _scenario_for(scenario, mode, pert)
    plant = pert.plant(build, scenario.dt, seed)
    if mode != "on":  # today's controller takes no measured wrench or motor torques
        plant = replace(plant, wrench=False, torque=False)
    if mode == "exact":  # the reference of a delay: the ideal prediction over it (PlantChange.ideal)
        plant = replace(plant, ideal=plant.delay > 0)
    ctl = None
    if mode == "exact":
        ctl = controller_build if controller_build is not None else exact_build(build, pert)
    run = run_mujoco(eng, sc, plant=plant, controller_build=ctl)
    return summarize_run(run, None, *(float(x) for x in build.support), eng.lower, eng.upper)


#: what a row of a 3-D robot may change (MuJoCo's spatial model: the links' inertial parameters) and give
SPATIAL_ITEMS = ("mass", "com", "inertia", "wrench")


def _spatial_row(build: Any, scenario: Any, pert: Perturbation, mode: str) -> dict[str, Any]:
    """One row of a 3-D robot: :func:`~zmpguard.runtime.contact.validate_spatial.validate_spatial_run` with
    MuJoCo's robot the description changed by the row (``pert.described``) and the estimator ``on`` (with
    the sole's measured wrench when the row says ``wrench``) or ``off``; the summary in the planar row's
    keys (``max_pitch_deg`` the sole's tilt, ``max_heel_lift_mm`` its highest corner's lift)."""
    from zmpguard.runtime.contact.validate_spatial import validate_spatial_run

    other = [k for k, v in (("K", pert.motor_K), ("damping", pert.damping), ("friction", pert.friction),
                            ("noise", pert.noise_q or pert.noise_qd), ("delay", pert.delay or pert.delay_in_steps),
                            ("torque", pert.torque),
                            ("ground_friction", pert.ground_friction is not None),
                            ("ground_stiffness", pert.ground_stiffness is not None)) if v]
    if other or mode == "exact":
        what = f"the item(s) {', '.join(other)}" if other else "mode exact"
        raise ScenarioError(f"a 3-D robot's row takes {', '.join(SPATIAL_ITEMS)} and modes on/off; {what} are "
                            "planar only so far", "perturb")
    sc = _scenario_for(scenario, mode, pert)
    world = pert.described(build.description) if pert.changes_model else None
    run = validate_spatial_run(build, sc, world=world, measured_wrench=bool(pert.wrench and mode == "on"))
    s = run.summary
    # |CoP - ZMP| as the planar rows measure it: the sole flat, outside each push's window
    ts = run.t[:len(run.cop)]
    keep = (np.isfinite(run.cop).all(axis=1) & np.isfinite(run.zmp).all(axis=1)
            & (run.lift[:len(run.cop)] < FLAT_LIFT))
    for ps in sc.pushes:
        k0, mm = ps.steps(sc.dt)
        keep &= ~((ts >= k0 * sc.dt - 1e-12) & (ts < (k0 + mm) * sc.dt + POST_PUSH_WINDOW))
    cz = float(np.linalg.norm(run.cop[keep] - run.zmp[keep], axis=1).max() * 1e3) if keep.any() else float("nan")
    failure = None
    if not s["recovered"]:
        failure = ("tipped" if s["tipped"] else "body on floor" if s["below_ground_at"] is not None
                   else "diverged" if "diverged_at" in s else "posture" if s["final_posture_error"] >= 0.01
                   else "sole not flat")
    return {"recovered": bool(s["recovered"]), "failure": failure, "max_pitch_deg": s["max_tilt_deg"],
            "max_heel_lift_mm": s["max_lift_mm"], "max_toe_lift_mm": s["max_lift_mm"], "cop_vs_zmp_mm": cz,
            "final_error": s["final_posture_error"], "slip_mm": None, "partial_contact_fraction": None,
            "motor_saturated_at": s.get("motor_saturated_at"), "motors_saturated": s.get("motors_saturated", []),
            **({"estimator": s["estimator"]} if "estimator" in s else {})}


#: what a push-limit run must achieve (:func:`limit_verdict`)
LIMIT_VERDICTS: tuple[str, ...] = ("recovered", "standing")


def limit_verdict(summary: Mapping[str, Any], verdict: str = "recovered") -> bool:
    """Whether a MuJoCo run passes a push-limit verdict: ``"recovered"`` (the run's own verdict: no tip, no
    body point on the floor, the foot flat at the end and the final posture within 0.01 rad) or
    ``"standing"`` (balance alone: not diverged, no tip, no body point on the floor and the foot flat at
    the end; the posture not judged: the fair measure where the posture converges slowly, e.g. without
    the estimator in a changed world or with joint losses)."""
    if verdict not in LIMIT_VERDICTS:
        raise ScenarioError(f"unknown verdict {verdict!r}; choose one of {', '.join(LIMIT_VERDICTS)}", "verdict")
    if verdict == "standing":
        return (summary.get("diverged_at") is None and not summary.get("tipped") and summary.get("body_contact_at") is None
                and bool(summary.get("end_flat", True)))
    return bool(summary["recovered"])


def push_limit_mujoco(build: Any, scenario: Scenario, pert: Perturbation, mode: str, top: float | None = None,
                      tol: float = 0.1, seed: int = 0, verdict: str = "recovered") -> float:
    """The largest multiple of the scenario's first push (N s, its direction, point and time kept, the
    other pushes as they are) that passes ``verdict`` (:func:`limit_verdict`) on MuJoCo in the world
    ``pert``: bisection on ``[0, top]`` (default 1.5 x the push) to ``tol`` N s. Returns 0 when even no
    push fails."""
    if kind_of(build) == SPATIAL:
        raise ScenarioError("the push limit of a 3-D robot in a changed world is not built yet; zmpguard limit "
                            "--engine mujoco bisects it for the robot as modelled", "push_limit")
    if not scenario.pushes:
        raise ScenarioError("the scenario has no push to scale; add one under pushes", "pushes")
    p0 = scenario.pushes[0]
    mag = float(math.hypot(*p0.impulse))
    if mag <= 0:
        raise ScenarioError("the first push has no impulse", "pushes[0].impulse")
    u = (p0.impulse[0] / mag, p0.impulse[1] / mag)
    eng = perturbed_engine(build, scenario, pert)
    ctl = exact_build(build, pert) if mode == "exact" else None

    def ok(imp: float) -> bool:
        push = Push(t=p0.t, point=p0.point, impulse=(u[0] * imp, u[1] * imp), duration=p0.duration)
        sc = scenario.with_pushes((push,) + tuple(scenario.pushes[1:]))
        return limit_verdict(run_row(build, sc, pert, mode, seed, engine=eng, controller_build=ctl), verdict)

    lo, hi = 0.0, float(top if top is not None else 1.5 * mag)
    if not ok(lo):
        return 0.0
    if ok(hi):
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


_KEYS = ("recovered", "failure", "max_pitch_deg", "max_heel_lift_mm", "max_toe_lift_mm", "cop_vs_zmp_mm",
         "final_error", "slip_mm", "partial_contact_fraction")


def _row_task(build: Any, scenario: Scenario, pert: Perturbation, mode: str, limit: bool,
              seed: int, verdict: str = "recovered") -> dict[str, Any]:
    t0 = time.perf_counter()
    s = run_row(build, scenario, pert, mode, seed)
    out = {k: s.get(k) for k in _KEYS}
    out["lift_mm"] = max(s["max_heel_lift_mm"], s["max_toe_lift_mm"])
    if limit:
        out["push_limit"] = push_limit_mujoco(build, scenario, pert, mode, seed=seed, verdict=verdict)
    out["wall_s"] = time.perf_counter() - t0
    return out


@dataclass
class Robustness:
    """The rows of a study: ``rows[i] = {"perturb": spec, MODE: summary, ...}`` for each mode run (each
    summary: recovered, failure, pitch, lift, ``|CoP - ZMP|``, final posture error, optional
    ``push_limit``; ``exact`` of a row that changes no description item is the ``off`` run, marked
    ``same_as: off``)."""

    robot: str
    scenario: str
    modes: list[str]
    rows: list[dict[str, Any]]
    estimation: dict[str, Any]
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` object."""
        def clean(x: Any) -> Any:
            if isinstance(x, float) and not math.isfinite(x):
                return None
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            return x

        return {"robot": self.robot, "scenario": self.scenario, "modes": self.modes,
                "estimation": self.estimation, "rows": [clean(r) for r in self.rows], "wall_s": self.wall_s,
                **self.extra}


def robustness(build: Any, scenario: Scenario, perturbations: Sequence[Perturbation], modes: Sequence[str] = MODES,
               push_limit: bool = False, executor: Executor | None = None, seed: int = 0,
               progress: Callable[[int, int], None] | None = None, verdict: str = "recovered") -> Robustness:
    """Run every row under every mode (``on``: the scenario's estimator, ``off``: none, ``exact``: the
    changed robot's own controller) on ``executor`` (any ``concurrent.futures.Executor``; None: here).
    ``push_limit`` also bisects the first push under ``verdict`` (:func:`limit_verdict`)."""
    limit_verdict({"recovered": True}, verdict)  # an unknown verdict: one line before any run
    for m in modes:
        if m not in ALL_MODES:
            raise ScenarioError(f"unknown mode {m!r}; choose {', '.join(ALL_MODES)}", "modes")
    if push_limit and kind_of(build) == SPATIAL:  # one line before any run
        raise ScenarioError("the push limit of a 3-D robot in a changed world is not built yet; zmpguard limit "
                            "--engine mujoco bisects it for the robot as modelled", "push_limit")
    perts = list(perturbations)

    def same_as_off(p: Perturbation, m: str) -> bool:
        # a row that changes no description item and has no delay (whose reference is the ideal prediction over
        # it): the exact controller is the off one, the same run
        return m == "exact" and "off" in modes and not p.changes_model and not p.delay_steps(scenario.dt)

    todo = [(i, m) for i, p in enumerate(perts) for m in modes if not same_as_off(p, m)]
    tasks = [(build, scenario, perts[i], m, bool(push_limit), int(seed), verdict) for i, m in todo]
    t0 = time.perf_counter()
    done = dict(zip(todo, run_tasks(executor, _row_task, tasks, progress)))
    rows = []
    for i, p in enumerate(perts):
        row: dict[str, Any] = {"perturb": p.name}
        for m in modes:
            row[m] = dict(done[(i, "off")], same_as="off") if same_as_off(p, m) else done[(i, m)]
        rows.append(row)
    est = _scenario_for(scenario, "on", Perturbation()).estimation
    return Robustness(build.robot, scenario.name, list(modes), rows, est.to_dict(scenario.joint_names),
                      time.perf_counter() - t0, extra={"verdict": verdict} if push_limit else {})


#: what a Monte-Carlo robot may also give the controller (:func:`sample_perturbation`'s ``measured``)
MEASUREMENTS: tuple[str, ...] = ("wrench", "torque")


def sample_perturbation(build: Any, seed: int, index: int, widths: Mapping[str, float] | None = None,
                        measured: Sequence[str] = ()) -> Perturbation:
    """Sample ``index`` of seed ``seed`` (module docstring): every link mass, the trunk's CoM, every
    inertia and every motor K drawn uniformly within ``widths`` (default :data:`MC_DEFAULTS`); ``measured``
    (:data:`MEASUREMENTS`) what the controller is also given: the sole's wrench, the motors' torques."""
    bad = sorted(set(measured) - set(MEASUREMENTS))
    if bad:
        raise ScenarioError(f"unknown measurement(s) {', '.join(bad)}; choose from {', '.join(MEASUREMENTS)}",
                            "measured")
    w = dict(MC_DEFAULTS, **(widths or {}))
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))
    links = [str(lk["name"]) for lk in build.description["links"]]
    masses = tuple((lk, float(rng.uniform(-w["mass"], w["mass"]))) for lk in links)
    inertias = tuple((lk, float(rng.uniform(-w["inertia"], w["inertia"]))) for lk in links)
    heavy = max(build.description["links"], key=lambda lk: float(lk["mass"]))["name"]
    com = ((str(heavy), float(rng.uniform(-w["com"], w["com"])), float(rng.uniform(-w["com"], w["com"]))),)
    K = tuple((j, float(rng.uniform(-w["K"], w["K"]))) for j in build.joint_names)
    return Perturbation(name=f"sample {index}", masses=masses, com=com, inertias=inertias, motor_K=K,
                        wrench="wrench" in measured, torque="torque" in measured)


def parse_widths(items: Sequence[str]) -> dict[str, float]:
    """``KEY=VALUE`` items (``zmpguard robustness --samples N --width K=0``) as Monte-Carlo widths over
    :data:`MC_DEFAULTS`: ``mass``, ``inertia``, ``K`` relative (in [0, 1)), ``com`` in m (in [0, 0.5]).

    Raises:
        ScenarioError: one line naming the item and what it accepts.
    """
    out: dict[str, float] = {}
    for item in items:
        key, sep, val = str(item).partition("=")
        key = key.strip()
        if not sep or key not in MC_DEFAULTS:
            raise ScenarioError(f"{item!r}: expected KEY=VALUE with KEY one of {', '.join(MC_DEFAULTS)}", "width")
        hi, unit = (0.5, " m") if key == "com" else (1.0, "")
        try:
            v = float(val)
        except ValueError:
            v = math.nan
        if not (0.0 <= v < hi or (key == "com" and v == hi)):
            raise ScenarioError(f"{item!r}: the width of {key} is a number in [0, {hi:g}{')' if key != 'com' else ']'}"
                                f"{unit}", "width")
        out[key] = v
    return out


def _mc_task(build: Any, scenario: Scenario, seed: int, indices: Sequence[int], modes: Sequence[str],
             widths: Mapping[str, float] | None, measured: Sequence[str] = ()) -> list[dict[str, Any]]:
    out = []
    for i in indices:
        p = sample_perturbation(build, seed, i, widths, measured)
        for m in modes:
            s = run_row(build, scenario, p, m, seed)
            out.append({"index": int(i), "mode": m, **{k: s.get(k) for k in _KEYS}})
    return out


def monte_carlo_robustness(build: Any, scenario: Scenario, samples: int, seed: int = 0,
                           modes: Sequence[str] = MODES, widths: Mapping[str, float] | None = None,
                           executor: Executor | None = None, workers: int = 2,
                           progress: Callable[[int, int], None] | None = None,
                           measured: Sequence[str] = ()) -> dict[str, Any]:
    """``samples`` random robots (:func:`sample_perturbation`, the controller also given ``measured``) under
    each mode on ``executor``: the recovery rate per mode with its Wilson 95 % interval, and every record."""
    from zmpguard.runtime.studies.executors import default_chunk
    from zmpguard.runtime.studies.montecarlo import wilson

    n = int(samples)
    if "exact" in modes:
        raise ScenarioError("the exact mode builds one controller per robot; sample with on and off", "modes")
    if n < 1:
        raise ScenarioError(f"need at least 1 sample, found {n}", "samples")
    sample_perturbation(build, seed, 0, widths, measured)  # a bad measurement: one line before any run
    size = default_chunk(n, workers, per_worker=4)
    chunks = [list(range(i, min(n, i + size))) for i in range(0, n, size)]
    t0 = time.perf_counter()
    res = run_tasks(executor, _mc_task, [(build, scenario, int(seed), c, tuple(modes), widths, tuple(measured))
                                         for c in chunks], progress)
    recs = sorted((r for part in res for r in part), key=lambda r: (r["index"], list(modes).index(r["mode"])))
    rates = {}
    for m in modes:
        ok = [bool(r["recovered"]) for r in recs if r["mode"] == m]
        k = int(sum(ok))
        rates[m] = {"recovered": k, "n": len(ok), "rate": k / len(ok) if ok else float("nan"),
                    "ci": list(wilson(k, len(ok)))}
    w = dict(MC_DEFAULTS, **(widths or {}))
    return {"robot": build.robot, "scenario": scenario.name, "seed": int(seed), "samples": n, "modes": list(modes),
            "widths": w, "measured": list(measured), "recovery": rates, "records": recs,
            "wall_s": time.perf_counter() - t0}


def plot_robustness(study: Robustness, fig: Any = None) -> Any:
    """One row per perturbation: the final posture error (rad, log scale), the largest ``|CoP - ZMP|``
    (mm) and, when measured, the push limit (N s), with the estimator on and off; a filled marker is a
    recovered run (judged on MuJoCo's contact), a hollow one a failed run. With the ``exact`` mode the
    push-limit panel marks 95 % of each row's exact-model limit (a red tick). Returns the figure."""
    from matplotlib.figure import Figure

    has_limit = any("push_limit" in r.get(m, {}) for r in study.rows for m in study.modes)
    ncol = 3 if has_limit else 2
    nrow = len(study.rows)
    if fig is None:
        fig = Figure(figsize=(4.0 * ncol + 2.5, 0.34 * nrow + 1.6), layout="constrained")
    axes = fig.subplots(1, ncol, sharey=True)
    y = np.arange(nrow)[::-1]
    style = {"on": ("tab:blue", "o", "estimator on"), "off": ("tab:gray", "s", "estimator off"),
             "exact": ("tab:green", "^", "exact model; delay rows: ideal prediction (reference)")}
    cols = [("final_error", "final posture error (rad)", True), ("cop_vs_zmp_mm", "max |CoP - ZMP| (mm)", True)]
    if has_limit:
        cols.append(("push_limit", "push limit (N s)", False))
    for ax, (key, label, logx) in zip(axes, cols):
        for k, m in enumerate(study.modes):
            color, marker, lab = style[m]
            xs = np.array([r[m].get(key) if r[m].get(key) is not None else np.nan for r in study.rows], float)
            rec = np.array([bool(r[m].get("recovered")) for r in study.rows])
            yy = y + 0.3 * (0.5 - k / max(1, len(study.modes) - 1)) if len(study.modes) > 1 else y
            ax.scatter(xs[rec], yy[rec], color=color, marker=marker, label=lab)
            ax.scatter(xs[~rec], yy[~rec], facecolors="none", edgecolors=color, marker=marker)
        if logx:
            ax.set_xscale("log")
        if key == "final_error":  # the recovery criterion's bound
            ax.axvline(0.01, color="tab:red", lw=0.8, ls="--")
        if key == "push_limit" and "exact" in study.modes:
            # 95 % of the changed robot's own exact-model limit: the fair target for a model row
            ref = np.array([r["exact"].get("push_limit") if r["exact"].get("push_limit") is not None else np.nan
                            for r in study.rows], float)
            ax.scatter(0.95 * ref, y, color="tab:red", marker="|", s=120, label="95 % of the exact model's limit")
        ax.set_xlabel(label)
        ax.grid(True, axis="x", alpha=0.3)
    axes[0].set_yticks(y, [r["perturb"] for r in study.rows])
    seen: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncols=len(seen), fontsize="small")
    fig.suptitle(f"{study.robot}, {study.scenario} on MuJoCo (free foot): filled = recovered")
    return fig
