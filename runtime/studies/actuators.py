"""The two actuator modes side by side: motor model (relative degree 1) against rigid (relative degree 0).

* :func:`torque_peaks`: the largest torque (N m), the largest torque step between
  two samples (N m) and the matching rate ``step / dt`` (N m/s) of a run. In
  motor mode the torque is the motor state, continuous, so its step over one
  sample is ``tau' dt``; in rigid mode the torque is the zero-order-held input, so
  each switch of the controller is a jump: the price of ``r = 0``.
* :func:`intersample_violation`: the run re-integrated with each step split into
  ``substeps`` RK4 sub-steps under the held input (``v`` or ``tau``), the ZMP
  evaluated at every sub-step: the largest excursion (m) past the controller's
  bounds *between* the samples (the same check for both modes; the plant vector
  has one layout).
* :func:`compare_actuators`: both modes on one scenario (runs, peaks, inter-sample
  violation, push limits), as a JSON-ready dict.
* :func:`plot_actuator_zmp`, :func:`plot_actuator_torque`: the comparison figures
  (return a Figure, take ``ax=``).

Only compiled builds are used here (runtime side; nothing symbolic).
"""

from __future__ import annotations

import logging
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from zmpguard.runtime.running.simulate import SimulationResult, check_actuators, initial_state, simulate
from zmpguard.runtime.views.figures import figure_and_axes

__all__ = ["torque_peaks", "intersample_violation", "compare_actuators", "plot_actuator_zmp",
           "plot_actuator_torque", "COLORS"]

log = logging.getLogger(__name__)

#: line colour per mode in the comparison figures
COLORS: dict[str, str] = {"motor": "tab:blue", "rigid": "tab:orange"}


def torque_peaks(res: SimulationResult) -> dict[str, Any]:
    """Peaks of the torque a run applied: ``max_torque`` (N m, any joint, any sample),
    ``max_torque_step`` (N m, the largest ``|tau_{k+1} - tau_k|`` between consecutive
    samples), ``max_torque_rate`` (N m/s, that step over dt), ``joint`` names of where
    the step peak is, and ``torque_steps_over_10`` the number of samples with a step above
    10 N m (jumps). The torque sequence is ``res.tau``: the motor state in motor mode; in
    rigid mode the torque held over the step before (row 0: the gravity torques of the start)."""
    tau = res.tau
    steps = np.abs(np.diff(tau, axis=0))
    if steps.size == 0:
        return {"max_torque": float(np.max(np.abs(tau))) if tau.size else 0.0, "max_torque_step": 0.0,
                "max_torque_rate": 0.0, "joint": None, "torque_steps_over_10": 0}
    k, j = np.unravel_index(int(np.argmax(steps)), steps.shape)
    return {"max_torque": float(np.max(np.abs(tau))), "max_torque_step": float(steps[k, j]),
            "max_torque_rate": float(steps[k, j] / res.scenario.dt), "joint": res.joint_names[j],
            "at": float(res.t[k + 1]), "torque_steps_over_10": int(np.count_nonzero(np.max(steps, axis=1) > 10.0))}


def intersample_violation(build: Any, scenario: Any, substeps: int = 4,
                          progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The ZMP between the samples: the closed loop stepped from Python (the compiled
    ``controller``, ``plant_step``, ``forward_dynamics``, ``zmp`` and ``impulse``), each
    step re-integrated in ``substeps`` RK4 sub-steps of ``dt / substeps`` with the input
    held, the ZMP checked at every sub-step. Returns ``max_violation`` (m, past the
    controller's bounds, i.e. the bounds less the margin; 0 inside), ``at`` (s) and
    ``max_violation_at_samples`` (m, the same at the samples only).

    The run itself advances by full steps (as :func:`zmpguard.runtime.simulate.simulate`);
    the sub-steps only measure."""
    check_actuators(build, scenario)
    n, N, dt = build.n, scenario.n_steps, scenario.dt
    p = scenario.params(build)
    des = np.asarray(scenario.trajectory.sample(np.arange(N) * dt))
    ctrl, step = build.function("controller"), build.function("plant_step")
    fd, zmp, imp = build.function("forward_dynamics"), build.function("zmp"), build.function("impulse")
    names = [x for x in build.point_names if not x.startswith("joint:")]
    y_l, y_u = scenario.admissible
    x = initial_state(build, scenario.start)
    pushes: dict[int, list] = {}
    for ps in scenario.pushes:
        k0, m = ps.steps(dt)
        for j in range(m):
            pushes.setdefault(k0 + j, []).append((ps.point, np.asarray(ps.impulse, float) / m))
    worst, at, worst_s = 0.0, None, 0.0

    def r_of(xs: np.ndarray) -> float:
        q, qd = xs[:n], xs[n:2 * n]
        return float(np.ravel(zmp(q, qd, np.ravel(fd(q, qd, xs[2 * n:]))))[0])

    for k in range(N):
        if k in pushes:
            F = np.zeros((2, len(names)), order="F")
            for point, im in pushes[k]:
                F[:, names.index(point)] += im
            x = x.copy()
            x[n:2 * n] = np.ravel(imp(x[:n], x[n:2 * n], F))
        v, _u, lg = ctrl(x, des[:, k], p)
        v = np.ravel(v)
        r0 = float(np.ravel(lg)[0])
        worst_s = max(worst_s, r0 - y_u, y_l - r0)
        xs = x
        for i in range(substeps):
            xs = np.ravel(step(xs, v, dt / substeps))
            if not np.all(np.isfinite(xs)):
                break
            e = max(r_of(xs) - y_u, y_l - r_of(xs))
            if e > worst:
                worst, at = e, (k + (i + 1) / substeps) * dt
        x = np.ravel(step(x, v, dt))
        if not np.all(np.isfinite(x)):
            break
        if progress is not None and (k + 1) % 500 == 0:
            progress(k + 1, N)
    return {"max_violation": float(max(worst, 0.0)), "at": at, "max_violation_at_samples": float(max(worst_s, 0.0)),
            "substeps": int(substeps)}


def compare_actuators(builds: Mapping[str, Any], scenario: Any, *, law: str | None = None,
                      limit_laws: Sequence[str] = (), hi: float = 100.0, tol: float = 0.1,
                      intersample: bool = True, substeps: int = 4,
                      say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Both actuator modes on one scenario. ``builds`` maps ``motor``/``rigid`` to loaded
    builds of one robot; ``scenario`` is switched to each mode (:meth:`Scenario.with_actuators`,
    so it must give ``gains.omega``). Returns ``{"runs": {mode: SimulationResult}, "rows":
    {mode: {summary entries, torque peaks, inter-sample violation, push limits}}}``."""
    from zmpguard.runtime.running.batch import push_limits

    say = say or (lambda msg: None)
    runs: dict[str, SimulationResult] = {}
    rows: dict[str, dict[str, Any]] = {}
    scenarios = {}
    for mode, build in builds.items():  # every mode's settings checked before the first (long) run
        sc = scenario.with_actuators(mode)
        scenarios[mode] = sc.with_law(law) if law else sc
        scenarios[mode].params(build)  # e.g. a rigid build refuses the capture law: one line, before any run
    for mode, build in builds.items():
        sc = scenarios[mode]
        say(f"{mode}: simulating {sc.name}")
        res = simulate(build, sc)
        runs[mode] = res
        s = res.summary
        row: dict[str, Any] = {k: s.get(k) for k in ("law", "switching", "recovered", "failure", "zmp_min", "zmp_max",
                                                    "max_violation_mm", "corrective_fraction", "mode_switches",
                                                    "final_error", "infeasible_steps")}
        row.update(torque_peaks(res))
        if intersample:
            say(f"{mode}: the ZMP between the samples ({substeps} sub-steps)")
            iv = intersample_violation(build, sc, substeps)
            row["intersample_violation_mm"] = iv["max_violation"] * 1e3
            row["intersample_at"] = iv["at"]
        if limit_laws:
            say(f"{mode}: push limits ({', '.join(limit_laws)})")
            row["push_limits"] = {r.law: (None if np.isnan(r.limit) else r.limit)
                                  for r in push_limits(build, sc, list(limit_laws), hi=hi, tol=tol)}
        rows[mode] = row
    return {"runs": runs, "rows": rows}


def plot_actuator_zmp(runs: Mapping[str, SimulationResult], *, ax: Axes | None = None,
                      window: tuple[float, float] | None = None) -> Figure:
    """ZMP (m) against time (s) of the same scenario under each actuator mode, with the
    admissible interval (the bounds less the margin) and the pushes; ``window`` (s) limits
    the time axis."""
    fig, ax = figure_and_axes(ax, (8, 3.6))
    first = next(iter(runs.values()))
    y_l, y_u = first.scenario.admissible
    ax.axhspan(y_l, y_u, color="tab:green", alpha=0.08, label="admissible ZMP (bounds less margin)")
    for y in first.scenario.bounds:
        ax.axhline(y, color="k", lw=0.8)
    for mode, res in runs.items():
        ax.plot(res.t[:-1], res.zmp, color=COLORS.get(mode), lw=1.0,
                label=f"{mode} actuators ({res.scenario.controller.law})")
    for p in first.scenario.pushes:
        ax.axvline(p.t, color="tab:red", lw=0.8, ls=":", alpha=0.7)
    lo, hi = first.scenario.bounds
    w = hi - lo
    ax.set_ylim(lo - 0.15 * w, hi + 0.15 * w)
    if window is not None:
        ax.set_xlim(*window)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ZMP x [m]")
    ax.set_title(f"{first.scenario.name}: ZMP, motor model (r = 1) vs rigid actuators (r = 0)")
    ax.legend(loc="lower right", fontsize=7)
    return fig


def plot_actuator_torque(runs: Mapping[str, SimulationResult], joint: str | None = None, *,
                         ax: Axes | None = None, window: tuple[float, float] | None = None,
                         rate: bool = False) -> Figure:
    """The torque (N m) of one joint (default: the one with the largest step in rigid
    mode) against time under each mode; ``rate=True`` draws the step between samples over
    dt (N m/s) instead, where the rigid mode's jumps show."""
    fig, ax = figure_and_axes(ax, (8, 3.6))
    first = next(iter(runs.values()))
    if joint is None:
        pick = runs.get("rigid", first)
        joint = torque_peaks(pick)["joint"] or first.joint_names[0]
    j = first.joint_names.index(joint)
    for mode, res in runs.items():
        tau = res.tau
        if rate:
            ax.plot(res.t[1:], np.diff(tau[:, j]) / res.scenario.dt, color=COLORS.get(mode), lw=0.8,
                    label=f"{mode} actuators")
        else:
            ax.plot(res.t, tau[:, j], color=COLORS.get(mode), lw=1.0, label=f"{mode} actuators")
    for p in first.scenario.pushes:
        ax.axvline(p.t, color="tab:red", lw=0.8, ls=":", alpha=0.7)
    if window is not None:
        ax.set_xlim(*window)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{joint}: " + ("(tau_k+1 - tau_k) / dt [N m/s]" if rate else "torque [N m]"))
    ax.set_title(f"{first.scenario.name}: {joint} torque{' rate' if rate else ''}")
    ax.legend(loc="upper right", fontsize=7)
    return fig
