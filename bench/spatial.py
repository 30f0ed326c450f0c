"""Section ``spatial`` (on demand): the 3-D humanoid's scale figures.

* generated code: bytes of C per unit, CasADi instructions per function, the
  library's size, and the build's own generate / compile times (its manifest);
* the closed-loop step (controller + RK4 plant) from the build's C loop, and the
  controller alone through the zero-copy fast path, at rest, during the frontal
  push's corrective phase (one edge active: a one-step QP) and at a corner after a
  diagonal push (two edges: the QP state with the most steps), CPU time, median and
  spread; the QP's share is the difference to the step at rest;
* the same model quantities in C++ over Pinocchio from Python on the robot's source
  URDF with a free flyer (:data:`SOURCE_URDF`; ``pin.aba``, ``pin.rnea``, ``pin.crba``), against our compiled
  forward and inverse dynamics and mass matrix through the same fast path (the
  C++ peer of :mod:`zmpguard.bench.peer` is planar; a 3-D controller peer is not
  written).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from zmpguard.bench.common import stats
from zmpguard.bench.context import Context
from zmpguard.bench.registry import section

__all__ = ["spatial", "spatial_states", "frontal_and_lateral", "SOURCE_URDF"]


def _cpu(fn: Callable[[], Any], reps: int) -> list[float]:
    fn()
    out = []
    for _ in range(reps):
        t = time.process_time()
        fn()
        out.append(time.process_time() - t)
    return out


@section("spatial", default=False, robot="spatial", defaults={"spatial_robot": None, "spatial_steps": 3000,
                                                             "spatial_calls": 3000, "repeats": 7},
         quick={"spatial_steps": 1000, "spatial_calls": 1000, "repeats": 3},
         targets={"3-D closed-loop step (C loop)": ("spatial_closed_loop_step_us", "<=", 100.0, "us"),
                  "3-D controller step": ("spatial_controller_step_us", "<=", 20.0, "us")})
def spatial(ctx: Context) -> None:
    """Code size, build times and step times of the bundled 3-D humanoid."""

    R, cfg, reps = ctx.R, ctx.cfg, int(ctx.cfg["repeats"])
    robot = ctx.spatial_robot("spatial_robot")
    ctx.say(f"loading (or building) the {robot} build")
    b = ctx.load(robot)
    m = b.manifest
    src = Path(b.path) / "src"
    units = {p.name: p.stat().st_size for p in sorted(src.glob("*.c"))}
    R["spatial"] = {
        "robot": robot, "n": b.n, "generate_s": m.get("generate_s"), "compile_s": m.get("compile_s"),
        "c_bytes": int(sum(units.values())), "c_units": len(units), "largest_unit_bytes": max(units.values()),
        "library_bytes": (Path(b.path) / m["library"]).stat().st_size if m.get("library") else None,
        "instructions": dict(m.get("instructions") or {}),
    }
    n = b.n
    St = spatial_states(b)
    x0, xc, xcorner, des, p = St["rest"], St["corrective"], St["corner"], St["des"], St["p"]
    q0, tau0 = x0[:n], x0[2 * n:]
    R["spatial_qp_steps"] = St["qp_steps"]
    N = int(cfg["spatial_steps"])
    ctx.say("3-D closed-loop step: C loop")
    R["spatial_closed_loop_step"] = stats(_cpu(lambda: b.simulate(x0, des, p, N), reps), 1e6 / N)
    R["spatial_closed_loop_step_us"] = R["spatial_closed_loop_step"]["median"]
    calls = int(cfg["spatial_calls"])
    labels = ("rest", "corrective", "corner")
    trigs = {}
    for label, x in zip(labels, (x0, xc, xcorner)):
        xin, din = np.ascontiguousarray(x).copy(), des.copy()
        trigs[label] = b.function("controller").bind(xin, din, p).trigger
    # the three states interleaved repeat by repeat, so a change of the machine's load hits all alike
    times: dict[str, list[float]] = {label: [] for label in labels}
    for _ in range(reps):
        for label in labels:
            times[label] += _cpu(lambda: [trigs[label]() for _ in range(calls)], 1)
    for label in labels:
        R[f"spatial_controller_step_{label}"] = stats(times[label], 1e6 / calls)
    med = {label: R[f"spatial_controller_step_{label}"]["median"] for label in labels}
    R["spatial_controller_step_us"] = max(med.values())
    R["spatial_qp_us"] = {"corrective": med["corrective"] - med["rest"], "corner": med["corner"] - med["rest"]}
    # our model functions through the fast path
    qd = np.linspace(-0.5, 0.5, n)
    ours: dict[str, Any] = {}
    for name, args in (("forward_dynamics", (q0, qd, tau0)), ("inverse_dynamics", (q0, qd, np.zeros(n))),
                       ("mass_matrix", (q0,))):
        f = b.function(name).bind(*[np.ascontiguousarray(a) for a in args])
        trig = f.trigger
        ours[name] = stats(_cpu(lambda: [trig() for _ in range(calls)], reps), 1e6 / calls)["median"]
    R["spatial_model_us"] = ours
    try:
        import pinocchio as pin
        import importlib.metadata as md

        if robot not in SOURCE_URDF:
            raise LookupError(f"{robot} has no example-robot-data source URDF here (known: {', '.join(SOURCE_URDF)})")
        root = Path(str(md.distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots")))
        pm = pin.buildModelFromUrdf(str(root / SOURCE_URDF[robot]), pin.JointModelFreeFlyer())
        pd = pm.createData()
        qp = pin.neutral(pm)
        v = np.zeros(pm.nv)
        t = np.zeros(pm.nv)
        peer = {}
        for name, fn in (("aba", lambda: pin.aba(pm, pd, qp, v, t)), ("rnea", lambda: pin.rnea(pm, pd, qp, v, t)),
                         ("crba", lambda: pin.crba(pm, pd, qp))):
            peer[name] = stats(_cpu(lambda: [fn() for _ in range(calls)], reps), 1e6 / calls)["median"]
        R["spatial_pinocchio_python_us"] = {"nv": pm.nv, "urdf": SOURCE_URDF[robot], **peer}
    except Exception as exc:  # noqa: BLE001 - the peer is optional
        ctx.notes.append(f"spatial: no Pinocchio reference ({type(exc).__name__}: {exc})")
    ctx.notes.append("spatial step times are CPU times (time.process_time) of the build's C loop and of "
                     "the zero-copy fast path; Pinocchio's are its Python bindings on the robot's source URDF "
                     "with a free flyer (model functions only, no controller)")


#: the example-robot-data URDF each bundled 3-D robot was imported from (the Pinocchio rows)
SOURCE_URDF = {"talos3d": "talos_data/robots/talos_reduced.urdf", "g1": "g1_description/urdf/g1_29dof_rev_1_0.urdf"}


def frontal_and_lateral(robot: str) -> tuple[str, str]:
    """The names of ``robot``'s bundled frontal and lateral 3-D scenarios (the benchmark's pushes),
    else raise :class:`~zmpguard.runtime.errors.ScenarioError` naming what it found."""
    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.setup.scenario_spatial import bundled_spatial_scenarios

    own = bundled_spatial_scenarios(robot)
    pick = [next((nm for nm in own if kind in nm), None) for kind in ("frontal", "lateral")]
    if None in pick:
        raise ScenarioError(f"the 3-D benchmark needs a frontal and a lateral bundled scenario for {robot}; "
                            f"found {', '.join(own) or 'none'}")
    return pick[0], pick[1]


def spatial_states(b: Any) -> dict[str, Any]:
    """The 3-D benchmark states of a spatial build (the posture of the robot's bundled frontal
    scenario, contact and friction on, law nearest): ``rest``; ``corrective``, 40 ms after the
    frontal push (the toe edge active, a one-step QP); ``corner``, of the 100 states after the
    frontal and the lateral push at once (1.1 times each) the one whose QP takes the most steps
    (the toe and the outer edge); with ``des``, ``p`` and the QP steps of the last two."""
    from zmpguard.runtime.params import ControllerParams, triple_pole_gains
    from zmpguard.runtime.spatial import pack_spatial_params
    from zmpguard.runtime.studies.spatial_demo import spatial_posture, spatial_scenario

    n, m = b.n, b.manifest
    pick = dict(zip(("frontal", "lateral"), frontal_and_lateral(b.robot)))
    sc = spatial_scenario(pick["frontal"])
    q0 = spatial_posture(b, sc["posture"])
    KP, KD, KA = triple_pole_gains(7.0, n)
    cp = ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1, y_u=1, dt=1e-3, law="nearest",
                          enabled=("contact", "friction"), f_min=10.0, mu=0.8)
    p = np.ascontiguousarray(pack_spatial_params(cp, m["support_polygon"], sc["margin"], 0.05, b.param_layout))
    tau0 = np.asarray(b.function("inverse_dynamics")(q0, np.zeros(n), np.zeros(n)), float).ravel()
    x0 = np.concatenate([q0, np.zeros(n), tau0])
    des = np.concatenate([q0, np.zeros(3 * n)])
    names = [nm for nm in b.point_names if not nm.startswith("joint:")]

    def pushed(scale: float, *scenarios: dict) -> np.ndarray:
        F = np.zeros((3, len(names)), order="F")
        for scn in scenarios:
            _t, pt, imp = scn["pushes"][0]
            F[:, names.index(pt)] += scale * np.asarray(imp, float)
        xk = x0.copy()
        xk[n:2 * n] = np.asarray(b.function("impulse")(x0[:n], x0[n:2 * n], F), float).ravel()
        return xk

    off = dict((name, k) for k, name in enumerate(_log_names(b.log_layout)))["qp_steps"]
    xs, logs = b.simulate(pushed(1.0, sc), des, p, 40)
    xs2, logs2 = b.simulate(pushed(1.1, sc, spatial_scenario(pick["lateral"])), des, p, 100)
    k2 = int(np.argmax(logs2[off]))
    return {"rest": x0, "corrective": np.ascontiguousarray(xs[:, -1]), "corner": np.ascontiguousarray(xs2[:, k2]),
            "after_corner_push": xs2, "des": des, "p": p, "margin": float(sc["margin"]),
            "qp_steps": {"corrective": float(logs[off, -1]), "corner": float(logs2[off, k2])}}


def _log_names(layout: Any) -> list[str]:
    """One name per entry of a log of this layout (a vector entry repeats its name)."""
    return [name for name, size in layout for _ in range(int(size))]
