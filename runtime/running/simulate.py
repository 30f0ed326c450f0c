"""Closed-loop simulation of the invariance-controlled robot, with impulsive pushes.

The plant state is ``xp = (q, q', tau)`` (rad, rad/s, N m). Each step of length
``dt`` the controller maps the plant state to the motor input ``v`` (held over
the step) and the plant advances by one RK4 step; both run inside the compiled
``closed_loop`` function. Between events the whole stretch runs in one C call
(``Build.simulate``); pushes are applied between stretches as velocity jumps
``M (q'+ - q'-) = J^T F`` (Sec. V-B) by the compiled ``impulse`` function.
"""

from __future__ import annotations

import csv
import functools
import json
import logging
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Iterator, Mapping, Sequence

import numpy as np

from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.files import atomic_write, publish_together
from zmpguard.runtime.inputs import NpzField, excerpt, plain_stem, read_npz
from zmpguard.runtime.kinds import AXES, PLANAR, SPATIAL, kind_of
from zmpguard.runtime.params import KINDS, NO_LIMIT, split
from zmpguard.runtime.running.criterion import OWN_PLANT_DWELL, sustained_onset
from zmpguard.runtime.running.motors import SaturatingPlant, motor_summary
from zmpguard.runtime.setup.fields import require_same_kind
from zmpguard.runtime.setup.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from zmpguard.runtime.loading.library import Build

__all__ = ["SimulationResult", "simulate", "closed_loop", "ClosedLoop", "check_run", "provenance", "desired_samples",
           "WHOLE_RUN", "check_actuators", "load_result", "read_run_file", "summarize", "initial_state", "RECOVERY_TOL", "PENETRATION_TOL", "GROUND_TOL", "ZMP_TOL",
           "POINT_PERIOD", "point_sample_rows", "point_stride", "body_point_indices", "failure_reason",
           "impulse_schedule", "apply_impulse", "compiled_stretches", "STOP_AFTER_FAILURE", "STOP_CHECK", "BodyHeights",
           "FailureWatch"]

log = logging.getLogger(__name__)

#: final posture error (rad) below which a run counts as recovered
RECOVERY_TOL = 0.01
#: a body point more than this far below the ground (m) during a run counts as
#: penetration (the run is not recovered). Not the rounding allowance of a static
#: posture check (:data:`zmpguard.runtime.phase.CLEARANCE_TOL`).
PENETRATION_TOL = 1e-3
#: the same penetration tolerance under its earlier name (used by :func:`summarize`)
GROUND_TOL = PENETRATION_TOL
#: the ZMP more than this far outside its bounds (m) means the foot would tip
ZMP_TOL = 1e-4
#: period (s) at which a run's body points are evaluated (:func:`point_sample_rows`)
POINT_PERIOD = 0.01
#: a study's run that asks for it (``stop_after_failure``) ends this long (s) after its first decided
#: failure: the verdict names the earliest failure, so nothing later changes it, and past it the welded
#: plant is no robot (its saturated motors keep a fallen one finite, its QP relaxed at every step: the
#: run's costliest part), and a prediction later than that warns of nothing
STOP_AFTER_FAILURE: float = 0.2
#: the most steps (:func:`closed_loop`'s ``stop_after_failure``) between two looks at a run for a failure
STOP_CHECK: int = 25


@dataclass
class SimulationResult:
    """Time series of one run (SI units; arrays indexed [time, joint]).

    ``t, q, qd, tau`` have ``n_steps + 1`` rows (states at the sample times);
    the per-step quantities ``v, u, u_nom, qdd, zmp, zmp_rate, mode, singular,
    fz, fx`` (ground forces, N) have ``n_steps`` rows and hold what the controller computed at the start
    of each step. ``mode``: 0 nominal, +1 corrective at the upper bound, -1 at the
    lower; ``bound`` names it.
    """

    #: the model kind (:mod:`zmpguard.runtime.kinds`)
    kind: ClassVar[str] = PLANAR

    scenario: Scenario
    joint_names: list[str]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    v: np.ndarray
    u: np.ndarray
    u_nom: np.ndarray
    qdd: np.ndarray
    zmp: np.ndarray
    zmp_rate: np.ndarray
    mode: np.ndarray
    singular: np.ndarray
    fz: np.ndarray
    fx: np.ndarray
    points: np.ndarray  # (n_steps + 1, 2, P) world (x, z) of build.point_names
    point_names: list[str]
    wall_s: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)
    segments: list = field(default_factory=list)  # stick-figure segments (index pairs into points)
    # per step: 0/1 per condition kind active in the controller's QP (params.KINDS order),
    # the number of priority relaxations (0: none) and the QP's active-set changes
    active: np.ndarray = field(default_factory=lambda: np.zeros((0, len(KINDS))))
    infeasible: np.ndarray = field(default_factory=lambda: np.zeros(0))
    qp_steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    com: np.ndarray | None = None  # (n_steps + 1, 2) world (x, z) of the CoM, m; NaN where not stored
    description: dict[str, Any] = field(default_factory=dict)  # the robot description of the build
    provenance: dict[str, Any] = field(default_factory=dict)  # zmpguard version, build key, command
    # per step (builds that log them, zmpguard.codegen.capture): the capture point of the whole-body
    # CoM (m), its pendulum rate (1/s), the capture condition's invariance function (m; > 0 violated),
    # the capture row active in the QP (law: capture) and the compiled failure flag (runtime/failure.py)
    capture: np.ndarray | None = None
    capture_omega: np.ndarray | None = None
    capture_y: np.ndarray | None = None
    capture_active: np.ndarray | None = None
    failure_flag: np.ndarray | None = None
    clearance: np.ndarray | None = None  # per step: least predicted height of a body point (m)
    capture_f: np.ndarray | None = None  # per step: the capture point the failure criterion watches (m)

    @property
    def invariance(self) -> bool:
        """Whether invariance control was on."""
        return self.scenario.controller.law != "off"

    @property
    def bound(self) -> np.ndarray:
        """Active bound per step: 'upper', 'lower' or ''."""
        return np.where(self.mode > 0, "upper", np.where(self.mode < 0, "lower", ""))

    def save(self, out_dir: str | Path, stem: str | None = None) -> dict[str, Path]:
        """Write ``<stem>.npz``, ``<stem>.csv`` and ``<stem>_summary.json`` atomically."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = stem or f"{self.scenario.name}_{'invariance' if self.invariance else 'nominal'}"
        paths = {"npz": out / f"{stem}.npz", "csv": out / f"{stem}.csv", "summary": out / f"{stem}_summary.json"}
        arrays = {k: getattr(self, k) for k in ("t", "q", "qd", "tau", "v", "u", "u_nom", "qdd", "zmp",
                                                 "zmp_rate", "mode", "singular", "fz", "fx", "points",
                                                 "active", "infeasible", "qp_steps")}
        arrays["joint_names"] = np.array(self.joint_names)
        arrays["point_names"] = np.array(self.point_names)
        # enough to redraw the run later without the build (zmpguard plot)
        arrays["scenario_json"] = np.array(json.dumps(self.scenario.to_dict()))
        arrays["summary_json"] = np.array(json.dumps(self.summary))
        arrays["segments"] = np.array(self.segments, dtype=int).reshape(-1, 2)
        if self.com is not None:
            arrays["com"] = self.com
        for k in _CAPTURE_FIELDS:  # the capture point and the failure flag (builds that log them)
            if getattr(self, k) is not None:
                arrays[k] = getattr(self, k)
        arrays["description_json"] = np.array(json.dumps(self.description))
        arrays["provenance_json"] = np.array(json.dumps(self.provenance))
        with publish_together():  # the three files appear together or not at all
            self._write(paths, arrays)
        return paths

    def _write(self, paths: dict[str, Path], arrays: dict[str, Any]) -> None:
        atomic_write(paths["npz"], lambda f: np.savez_compressed(f, **arrays), binary=True)

        def write_csv(f: Any) -> None:
            w = csv.writer(f)
            j = self.joint_names
            w.writerow(["t"] + [f"q_{n}" for n in j] + [f"qd_{n}" for n in j] + [f"tau_{n}" for n in j]
                       + [f"v_{n}" for n in j] + [f"u_{n}" for n in j] + ["zmp", "zmp_rate", "mode", "bound", "singular"])
            bound = self.bound
            for k in range(len(self.zmp)):
                w.writerow([f"{self.t[k]:.6f}"] + [f"{x:.9g}" for x in np.r_[self.q[k], self.qd[k], self.tau[k],
                                                                                self.v[k], self.u[k]]]
                           + [f"{self.zmp[k]:.9g}", f"{self.zmp_rate[k]:.9g}", int(self.mode[k]), bound[k],
                              int(self.singular[k])])

        atomic_write(paths["csv"], write_csv)
        atomic_write(paths["summary"], lambda f: json.dump(self.summary, f, indent=2))


#: a joint or point name in a saved run (``joint:ankle`` included)
_SAVED_NAME = re.compile(r"[A-Za-z0-9_.][A-Za-z0-9_.:\-]{0,63}")


#: the members of a saved run (:meth:`SimulationResult.save`): kind and sizes (T samples,
#: N = T - 1 steps, n joints, P points, K condition kinds)
def _run_spec() -> dict[str, NpzField]:
    F = NpzField
    spec = {k: F("f", ("T",), True) for k in ("t",)}
    spec.update({k: F("f", ("T", "n"), True) for k in ("q", "qd", "tau")})
    spec.update({k: F("f", ("N", "n"), True) for k in ("v", "u", "u_nom", "qdd")})
    spec.update({k: F("f", ("N",), True) for k in ("zmp", "zmp_rate", "fz", "fx")})
    spec.update(mode=F("i", ("N",), True), singular=F("b", ("N",), True), points=F("f", ("T", 2, "P"), True),
                joint_names=F("U", ("n",), True), point_names=F("U", ("P",), True),
                scenario_json=F("json", (), True), summary_json=F("json", (), True),
                segments=F("i", (None, 2), True), com=F("f", ("T", 2)),
                description_json=F("json"), provenance_json=F("json"),
                active=F("f", (None, None)), infeasible=F("f", (None,)), qp_steps=F("f", (None,)))
    spec.update({k: F("f", ()) for k in _CAPTURE_FIELDS})
    return spec


def read_run_file(path: "str | Path", spec: "Mapping[str, NpzField]", command: str) -> dict[str, Any]:
    """The members of a run saved by ``zmpguard COMMAND --out`` (``.npz``) that ``spec`` names,
    checked (:func:`zmpguard.runtime.inputs.read_npz`: a regular file, bounded sizes, no
    pickles, every member's kind and shape); JSON members come parsed. Then the time axis:
    ``t`` has at least two samples, finite, increasing, from >= 0 to at most the longest
    scenario (:data:`~zmpguard.runtime.scenario.MAX_DURATION`), and at most
    :data:`~zmpguard.runtime.scenario.MAX_STEPS` + 1 samples; ``N = T - 1`` where both are
    named. Refused in one line (:class:`SimulationError`) that names the file and the member."""
    from zmpguard.runtime.setup.scenario import MAX_DURATION, MAX_STEPS

    fix = f"give a .npz written by zmpguard {command} --out"
    d = read_npz(path, spec, SimulationError, fix=fix)

    def bad(text: str) -> SimulationError:
        return SimulationError(f"{path}: {text}; {fix}")

    if "t" in d:
        t = d["t"]
        if t.ndim != 1 or t.size < 2:
            raise bad(f"'t' has {t.size} sample(s); a run has at least 2")
        if t.size > MAX_STEPS + 1:
            raise bad(f"'t' has {t.size:,} samples; at most {MAX_STEPS + 1:,}")
        if not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0) or t[0] < 0 or t[-1] > MAX_DURATION:
            raise bad(f"'t' must be finite and increasing from >= 0 to at most {MAX_DURATION:g} s "
                      f"(found {excerpt(float(t[0]))} .. {excerpt(float(t[-1]))} s)")
    for per_step in ("zmp", "mode"):
        if per_step in d and "t" in d and len(d[per_step]) != len(d["t"]) - 1:
            raise bad(f"{per_step!r} has {len(d[per_step])} steps, 't' {len(d['t'])} samples (one more expected)")
    if "mode" in d and d["mode"].size and not np.all(np.isin(d["mode"], (-1, 0, 1))):
        raise bad("'mode' must hold only -1, 0 and +1")
    for names in ("joint_names", "point_names"):  # legends and titles: never mathtext, controls or paths
        for i, x in enumerate(d.get(names, ())):
            if not _SAVED_NAME.fullmatch(str(x)):
                raise bad(f"{names}[{i}] {excerpt(str(x))} is not a name (ASCII letters, digits, '_', '-', '.', ':')")
    if "segments" in d and "point_names" in d and d["segments"].size and not (
            d["segments"].min() >= 0 and d["segments"].max() < len(d["point_names"])):
        raise bad(f"'segments' must index the {len(d['point_names'])} points")
    for js in ("description_json", "provenance_json"):
        name = (d.get(js) or {}).get("name" if js == "description_json" else "robot")
        if name is not None:
            plain_stem(name, f"{js}.{'name' if js == 'description_json' else 'robot'}",
                       lambda m, field=None: bad(f"{field}: {m}" if field else m), "robot name")
    return d


def load_result(path: "str | Path") -> SimulationResult:
    """Read a run written by :meth:`SimulationResult.save` (``.npz``) back, every member checked
    (:func:`read_run_file`)."""
    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.setup.scenario import load_scenario

    d = read_run_file(path, _run_spec(), "simulate")
    joints = [str(x) for x in d["joint_names"]]
    points = [str(x) for x in d["point_names"]]
    try:
        sc = load_scenario(d["scenario_json"], joints, points)
    except ScenarioError as exc:
        raise SimulationError(f"{path}: scenario_json: {exc}; give a .npz written by zmpguard simulate --out") from None
    # a run that diverged or was stopped keeps its steps up to there: the summary's ``steps`` says how many
    N = len(d["zmp"])
    summary = d["summary_json"] if isinstance(d["summary_json"], dict) else {}
    steps = summary.get("steps", sc.n_steps)
    if (not isinstance(steps, int) or N != steps or N > sc.n_steps
            or abs(sc.dt * N - float(d["t"][-1] - d["t"][0])) > 1e-6 * sc.duration):
        raise SimulationError(f"{path}: the saved {N} steps over {float(d['t'][-1] - d['t'][0]):g} s do not match the "
                              f"summary's {steps} steps of the scenario's {sc.dt:g} s ({sc.n_steps} in all); give a "
                              ".npz written by zmpguard simulate --out")
    fields = {k: d[k] for k in ("t", "q", "qd", "tau", "v", "u", "u_nom", "qdd", "zmp", "zmp_rate", "fz", "fx",
                                "points")}
    res = SimulationResult(scenario=sc, joint_names=joints, mode=d["mode"].astype(int),
                           singular=d["singular"].astype(bool),
                           point_names=points, summary=d["summary_json"],
                           segments=d["segments"].astype(int).tolist(), com=d.get("com"),
                           description=d.get("description_json", {}), provenance=d.get("provenance_json", {}),
                           **fields)
    for k in ("active", "infeasible", "qp_steps") + _CAPTURE_FIELDS:
        if k in d:
            setattr(res, k, d[k])
    return res


def _one(out: Any) -> np.ndarray:
    """The single output of a compiled call (a bare array, or a 1-tuple)."""
    return out[0] if isinstance(out, tuple) else out


def initial_state(build: Build, q0: np.ndarray) -> np.ndarray:
    """The plant at rest at posture ``q0``: ``(q0, 0, tau)`` with tau holding gravity."""
    n = build.n
    tau = _one(build.function("inverse_dynamics")(q0, np.zeros(n), np.zeros(n)))
    return np.concatenate([q0, np.zeros(n), np.ravel(tau)])


def impulse_schedule(build: Build, scenario: Any) -> dict[int, np.ndarray]:
    """The scenario's pushes per control step: step -> F (A, P), the impulses (N s, world (x, z)
    planar, (x, y, z) spatial: A = :data:`~zmpguard.runtime.kinds.AXES`) at the build's
    non-joint named points (the columns of the compiled ``impulse`` function). An impulse acts
    at its step; a force pulse as equal impulses at the starts of the steps it covers
    (:meth:`Push.steps`); steps past the run are dropped."""
    names = [p_ for p_ in build.point_names if not p_.startswith("joint:")]
    N, dt = scenario.n_steps, scenario.dt
    axes = AXES[kind_of(build)]
    out: dict[int, np.ndarray] = {}
    for push in scenario.pushes:
        if push.point not in names:
            raise SimulationError(f"push point {push.point!r} is not a point of {build.robot}; known: "
                                  f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''}")
        k0, m = push.steps(dt)
        for j in range(m):
            if k0 + j < N:
                F = out.setdefault(k0 + j, np.zeros((axes, len(names)), order="F"))
                F[:, names.index(push.point)] += np.asarray(push.impulse, float) / m
    return out


def apply_impulse(build: Build, x: np.ndarray, F: np.ndarray) -> None:
    """Apply the impulses ``F`` (A, P; N s) to the plant state ``x`` (3n,) in place: the
    velocity jump ``M (q'+ - q'-) = J^T F`` of the compiled ``impulse`` function."""
    n = build.n
    x[n:2 * n] = np.ravel(_one(build.function("impulse")(x[:n], x[n:2 * n], F)))


def compiled_stretches(
    build: Build, x0: np.ndarray, des: np.ndarray, p: np.ndarray, pushes: dict[int, np.ndarray],
    start: int = 0, stop: int | None = None, limit: "int | Callable[[int], int] | None" = None,
    validate: bool = True, saturate: "SaturatingPlant | None" = None, mode: int | None = None,
    modes: np.ndarray | None = None,
) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray, bool]]:
    """Run the steps ``start .. stop - 1`` in compiled calls (``Build.simulate``), the
    impulses of ``pushes`` (:func:`impulse_schedule`) applied at their steps.

    A stretch ends at the next push step, at ``stop`` (default: every column of ``des``)
    and at ``limit``: a number of steps per call, or ``limit(k)``, the step before which
    a stretch starting at ``k`` must end (for callers that look at the run as it goes).
    Yields ``(k, x, xs, log, ok)`` per call: the stretch starts at step ``k`` from
    state ``x`` (after any push at ``k``), ``xs``/``log`` are what ``Build.simulate``
    returned, ``ok`` False when the state became non-finite (the last item then).
    ``x0`` is not modified. The one stretch loop of the runtime and the benchmarks. ``validate``: the first
    compiled call checks the inputs (``Build.simulate``'s ``validate``; the later ones read the same ``des``
    and ``p``).

    ``saturate`` (:class:`~zmpguard.runtime.running.motors.SaturatingPlant`): the motors saturate at
    their effort limits. A stretch is cut before the first step whose end state has a torque beyond
    its limit; that step and the ones after it run as ``saturate.step`` (each yielded as a stretch of
    one step) until ``QUIET_STEPS`` in a row held no motor, then compiled stretches again: first
    ``QUIET_STEPS`` steps long, each one that passes no limit doubling the next (so a motor that saturates
    again soon costs few compiled steps thrown away). Stretches with no torque beyond its limit are exactly
    what ``Build.simulate`` returned: a run that never saturates is bitwise the unsaturated one.
    ``mode``: the saturating plant's mode at ``start`` (None: compiled stretches; an int: stepping
    saturated, that many steps in a row having held no motor), for a run that continues another from
    ``start``; ``modes`` (int array over the steps, optional) receives the mode at each step run (-1:
    compiled), what such a continuation needs.
    """
    N = des.shape[1] if stop is None else int(stop)
    k, x = int(start), x0
    sat = saturate if saturate is not None and saturate.active else None
    n = int(build.n)
    quiet = mode if sat is not None else None  # saturated mode (not None): the steps in a row that held no motor
    span: int | None = None  # after a saturated episode: the next compiled stretch's longest length
    while k < N:
        if k in pushes:
            x = x.copy()
            apply_impulse(build, x, pushes[k])
        if quiet is not None:  # a motor saturated lately: step by step (SaturatingPlant)
            if modes is not None:
                modes[k] = quiet
            xn, lr, held = sat.step(x, des[:, k])
            ok = bool(np.all(np.isfinite(xn)))
            yield k, x, np.column_stack([x, xn]), lr[:, None], ok
            if not ok:
                return
            quiet = 0 if held else quiet + 1
            if quiet >= sat.QUIET_STEPS:
                quiet, span = None, sat.QUIET_STEPS
            x, k = xn, k + 1
            continue
        end = N if limit is None else (limit(k) if callable(limit) else k + int(limit))
        if span is not None:
            end = min(end, k + span)
        nxt = min([N, max(end, k + 1)] + [s for s in pushes if s > k])
        # the inputs are checked once (validate): later stretches read the same des and p, from a state the
        # loop checked finite
        xs, lg = build.simulate(x, des[:, k:nxt], p, nxt - k, check=False, validate=validate)
        validate = False
        if sat is not None:
            over = np.flatnonzero(sat.over(xs[2 * n:, 1:]))
            if over.size:
                r = int(over[0])  # step k + r passed a limit: the steps before it stand, it is redone
                if modes is not None:
                    modes[k:k + r] = -1
                if r:
                    yield k, x, xs[:, :r + 1], lg[:, :r], True
                x, k, quiet = (xs[:, r] if r else x), k + r, 0
                continue
            if span is not None:
                span *= 2
        if modes is not None:
            modes[k:nxt] = -1
        ok = lg.shape[1] == nxt - k and bool(np.all(np.isfinite(xs[:, -1])))
        yield k, x, xs, lg, ok
        if not ok:
            return
        x = xs[:, -1]
        k = nxt


class BodyHeights:
    """Heights (m) of a build's body points at many postures in one mapped C call of its compiled
    ``points``: ``columns`` the points that must stay above the ground, ``axis`` the vertical row of
    ``points`` (1 planar (x, z), 2 spatial). Maps of power-of-two widths (the postures padded with the
    last one), bound once per width: a handful serve every width (building a map costs more than
    evaluating it)."""

    def __init__(self, build: Any, columns: Sequence[int], axis: int) -> None:
        self.n, self.columns, self.axis = int(build.n), list(columns), int(axis)
        self._points = build.function("points").casadi
        self._maps: dict[int, Any] = {}

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """z (m) of the body points at the columns of ``q`` (n, k): (B, k)."""
        from zmpguard.runtime.loading.library import BoundCall

        k = q.shape[1]
        if k == 0 or not self.columns:
            return np.zeros((len(self.columns), k))
        w = 1 << (k - 1).bit_length()
        call = self._maps.get(w)
        if call is None:
            f = self._points.map(w)
            call = self._maps[w] = BoundCall(f, [np.zeros((self.n, w), order="F")],
                                             [np.zeros((f.size1_out(0), f.size2_out(0)), order="F")])
        qin, out = call.inputs[0], call.outputs[0]
        qin[:, :k] = q
        qin[:, k:] = q[:, -1:]
        call.trigger()
        if call.status() != 0:  # pragma: no cover - the compiled points function does not fail
            raise SimulationError(f"the compiled points function returned error code {call.status()}")
        return out.reshape(out.shape[0], -1, w, order="F")[self.axis][self.columns, :k]


class FailureWatch:
    """The first decided failure of a planar run, found as the run goes (:func:`closed_loop`'s
    ``stop_after_failure``, :class:`~zmpguard.runtime.running.verdict.Trunk`): the timed failures of
    :func:`summarize`, by the same rules and tolerances: the ZMP off the real foot (``ZMP_TOL``), no
    vertical load (per step), a joint beyond +-pi, a body point more than ``GROUND_TOL`` below the ground
    at a sampled row (every :data:`POINT_PERIOD` s; per state row)."""

    def __init__(self, build: Any) -> None:
        from zmpguard.runtime.params import offsets

        off = offsets(build.log_layout)
        #: the log rows of the ZMP and the vertical ground force (public: the verdict reads them too)
        self.r_row, self.fz_row = off["r"][0], off["fz"][0]
        self.heel, self.toe = (float(x) for x in build.support)
        self.n = int(build.n)
        self.heights = BodyHeights(build, body_point_indices(build, build.point_names, build.joint_names), 1)

    def off_foot(self, zmp: np.ndarray) -> np.ndarray:
        """Per step: the ZMP (m) more than ``ZMP_TOL`` off the real foot."""
        return (zmp > self.toe + ZMP_TOL) | (zmp < self.heel - ZMP_TOL)

    def first(self, zmp: np.ndarray, fz: np.ndarray, k0: int, q: np.ndarray, row0: int, stride: int) -> int | None:
        """The first failure (its step or state row: at ``index * dt`` s; None: none) among the steps
        ``k0..`` (the ZMP ``zmp``, m, and vertical force ``fz``, N, per step) and the state rows ``row0..``
        of ``q`` (n, r), body points checked at the rows that are multiples of ``stride``."""
        firsts = []
        bad = np.flatnonzero(self.off_foot(zmp) | ~(fz > 0))
        if bad.size:
            firsts.append(k0 + int(bad[0]))
        bad = np.flatnonzero(np.any(np.abs(q) > np.pi, axis=0))
        if bad.size:
            firsts.append(row0 + int(bad[0]))
        lo = -(-row0 // stride) * stride - row0  # the first sampled row among them
        if q.shape[1] > lo:
            z = self.heights(q[:, lo::stride])
            bad = np.flatnonzero(np.any(z < -GROUND_TOL, axis=0))
            if bad.size:
                firsts.append(row0 + lo + int(bad[0]) * stride)
        return min(firsts) if firsts else None

    def first_in_log(self, log: np.ndarray, k0: int, q: np.ndarray, row0: int, stride: int) -> int | None:
        """:meth:`first` of the steps ``k0..`` of a log (n_log, m; the build's layout)."""
        return self.first(log[self.r_row], log[self.fz_row], k0, q, row0, stride)


#: per thread, the failure watches of the last few builds (a watch's bound body-point maps cost about a
#: millisecond each to make, a run's check microseconds): build id -> (build, watch)
_WATCHES = threading.local()


def _failure_watch(build: Any) -> Any:
    """The failure watch of ``build``'s kind (:class:`FailureWatch`, or the 3-D
    :class:`~zmpguard.runtime.running.simulate_spatial.SpatialFailureWatch`), made once per build and thread
    (its bound calls are not shared between threads)."""
    cache = getattr(_WATCHES, "d", None)
    if cache is None:
        cache = _WATCHES.d = {}
    hit = cache.get(id(build))
    if hit is not None and hit[0] is build:
        return hit[1]
    if kind_of(build) == SPATIAL:
        from zmpguard.runtime.running.simulate_spatial import SpatialFailureWatch

        watch: Any = SpatialFailureWatch(build)
    else:
        watch = FailureWatch(build)
    if len(cache) >= 4:
        cache.pop(next(iter(cache)))
    cache[id(build)] = (build, watch)
    return watch


@dataclass
class ClosedLoop:
    """What the closed loop of a run produced, for either model kind: ``t`` (N + 1 sample times,
    s), ``xp`` (3n, N + 1: the plant state ``(q, q', tau)`` at each sample, the state after any
    push at that step), ``log`` (the build's log split by its layout, each (size, N)),
    ``points`` (N + 1, A, P: the build's points every :data:`POINT_PERIOD` s, NaN between),
    ``diverged_at`` (s; None: the state stayed finite), ``wall_s`` and ``stopped_at``."""

    t: np.ndarray
    xp: np.ndarray
    log: dict[str, np.ndarray]
    points: np.ndarray
    diverged_at: float | None
    wall_s: float
    rows: np.ndarray  # the rows of ``points`` that were evaluated
    #: s: where ``stop_after_failure`` ended the run (None: it ran to its end, or diverged)
    stopped_at: float | None = None


def check_run(build: Any, scenario: Any) -> None:
    """Refuse a scenario of the other model kind, for another robot's joints, or for the other
    actuator mode than the build's."""
    require_same_kind(scenario, build)
    if list(scenario.joint_names) != list(build.joint_names):
        raise SimulationError("the scenario was loaded for another robot's joints; load it with this build's "
                              "joint_names (load_scenario_for(build, source))")
    check_actuators(build, scenario)


def closed_loop(
    build: Build,
    scenario: Any,
    progress: Callable[[int, int], None] | None = None,
    chunk: int = 500,
    driver: str = "c",
    warn: bool = True,
    p: np.ndarray | None = None,
    stop: Callable[[int, np.ndarray], bool] | None = None,
    saturate: bool = True,
    stop_after_failure: float | None = None,
) -> ClosedLoop:
    """The closed loop of ``scenario`` on ``build`` from rest at its start posture, with its
    pushes: the one loop of both model kinds (see :func:`simulate`). ``p`` overrides the
    scenario's packed parameters. ``stop(k, log)`` (C driver): asked after each compiled
    stretch (at most ``chunk`` steps) with the steps done and their log (the build's layout,
    ``(n_log, k)``); True ends the run there (its arrays stop at step ``k``, not diverged): for
    studies whose verdict is decided before the end. ``saturate``: the motors saturate at the
    description's effort limits (:mod:`zmpguard.runtime.running.motors`; False: the plant applies
    whatever torque the controller asks, the model without motor limits).

    ``stop_after_failure`` (s, C driver; a study's setting, :data:`STOP_AFTER_FAILURE`): end the run
    exactly that long after its first decided failure, the first timed failure of its verdict (planar:
    :class:`FailureWatch`; 3-D: the ZMP off the real polygon or the sole unloaded,
    :class:`~zmpguard.runtime.running.simulate_spatial.SpatialFailureWatch`); its arrays stop there
    (``stopped_at``, not diverged). The verdict names the earliest failure, so the stopped run's is the
    full run's, and so are its arrays up to the stop, bit for bit; its other summary fields cover what ran.
    The run is looked at after compiled stretches of :data:`STOP_CHECK` steps from each push, doubling,
    and every :data:`STOP_CHECK` saturated steps; a stretch that ran past the stop is cut there."""
    if driver not in ("c", "python"):
        raise SimulationError(f"unknown driver {driver!r}; choose 'c' or 'python'")
    if stop_after_failure is not None and driver != "c":
        raise SimulationError("stop_after_failure stops the C driver's run; use driver='c'")
    check_run(build, scenario)
    n, N, dt = build.n, scenario.n_steps, scenario.dt
    t0 = time.perf_counter()
    t = np.arange(N + 1) * dt
    des = desired_samples(scenario.trajectory, t[:-1])
    p = scenario.params(build) if p is None else p
    xp_all = np.empty((3 * n, N + 1), order="F")
    nlog = sum(s for _, s in build.log_layout)
    log_all = np.empty((nlog, N), order="F")
    xp = initial_state(build, scenario.start)
    xp_all[:, 0] = xp
    # step -> F (A, P): the impulses at each push step (a force pulse spread over its steps)
    push_steps = impulse_schedule(build, scenario)
    sat = SaturatingPlant(build, p) if saturate else None
    stopped_at = None

    if driver == "python":
        from zmpguard.runtime.running.steploop import StepLoop

        # divergence is handled below, keeping the run
        loop = StepLoop(build, xp, des, p, check=False, saturate=sat)
        k = 0
        while k < N:
            if k in push_steps:
                apply_impulse(build, loop.state, push_steps[k])
            nxt = min([N, k + chunk] + [s for s in push_steps if s > k])
            loop.run(nxt - k)
            k = nxt
            if progress is not None:
                progress(k, N)
        xs, logs = loop.result()
        xp_all[:], log_all[:] = xs, logs
        bad = ~np.all(np.isfinite(xs), axis=0)
        n_ok = int(np.argmax(bad)) - 1 if bad.any() else N  # steps with a finite state after them
    else:
        n_ok = N
        watch, grace, k_end = None, 0, None  # stop_after_failure: the watch, the steps after it, the last row
        limit: "int | Callable[[int], int]" = chunk
        if stop_after_failure is not None:
            T = stop_after_failure
            if isinstance(T, bool) or not isinstance(T, (int, float, np.integer, np.floating)) or not 0 <= T < np.inf:
                raise SimulationError(f"stop_after_failure must be a time >= 0 s, found {T!r}")
            grace = max(1, int(round(float(T) / dt)))  # at least the failing step itself stays in the log
            watch = _failure_watch(build)
            stride, checked = point_stride(dt), 0  # steps looked at so far (and state rows 0..checked)
            batch = max(1, min(grace, STOP_CHECK))

            look = [chunk]  # the next compiled stretch's length while no failure is known

            def limit(k: int) -> int:
                # end at k_end once known; before, stretches of STOP_CHECK steps from each push, doubling: a
                # failure is seen soon after it (a fallen robot's steps are the dearest), a recovered run
                # costs a few calls more (before the first push: up to it)
                if k_end is not None:
                    return min(k + chunk, k_end)
                if k in push_steps:
                    look[0] = STOP_CHECK
                end = k + min(chunk, look[0])
                look[0] *= 2
                return end

        for k, x, xs, logs, ok in compiled_stretches(build, xp, des, p, push_steps, 0, N, limit, saturate=sat):
            xp_all[:, k] = x  # the state after any push at k
            m = xs.shape[1] - 1
            xp_all[:, k + 1:k + m + 1] = xs[:, 1:]
            log_all[:, k:k + m] = logs
            upto = k + m if ok else k + m - 1  # the steps whose state after is finite (as n_ok below)
            if watch is not None:
                # looked at in batches (a saturated stretch is one step): found at most `batch` steps late,
                # before the run passes its end (or at once when the state became non-finite)
                if k_end is None and (upto - checked >= batch or not ok) and upto > checked:
                    # the new steps checked..upto-1 and state rows (row 0 with the first)
                    r0 = checked + 1 if checked else 0
                    f = watch.first_in_log(log_all[:, checked:upto], checked, xp_all[:n, r0:upto + 1], r0, stride)
                    checked = upto
                    if f is not None:
                        k_end = f + grace
                if k_end is not None and upto >= k_end and k_end < N:
                    N = n_ok = k_end  # the run ends grace steps after its first failure
                    t, xp_all, log_all = t[:N + 1], xp_all[:, :N + 1], log_all[:, :N]
                    stopped_at = float(N * dt)
                    break
            if not ok:
                n_ok = k + m - 1  # the state after step k + m - 1 is the last finite one
                break
            if progress is not None:
                progress(k + m, N)
            if stop is not None and k + m < N and stop(k + m, log_all[:, :k + m]):
                N = k + m  # stopped by the caller: the run is kept to here, not diverged
                t, xp_all, log_all = t[:N + 1], xp_all[:, :N + 1], log_all[:, :N]
                n_ok = N
                break
    diverged = n_ok < N
    if diverged:
        # Keep everything up to the last finite state rather than losing the run.
        log.log(logging.WARNING if warn else logging.DEBUG,
                "the state became non-finite at t = %.4f s (step %d of %d); the results stop there",
                (n_ok + 1) * dt, n_ok + 1, N)
        N = max(n_ok, 0)
        t, xp_all, log_all = t[:N + 1], xp_all[:, :N + 1], log_all[:, :N]
    wall = time.perf_counter() - t0
    points_fn = build.function("points")
    P = len(build.point_names)
    idx = point_sample_rows(N, dt)
    # One mapped call evaluates the compiled points function at every sample in C
    # (the same code as one call per sample, bit for bit, without the Python loop).
    many = points_fn.casadi.map(len(idx))
    flat = np.asarray(many(np.asfortranarray(xp_all[:n, idx])), dtype=float)  # (A, P * len(idx))
    axes = flat.shape[0]
    pts = np.full((N + 1, axes, P), np.nan)
    pts[idx] = flat.reshape(axes, P, len(idx), order="F").transpose(2, 0, 1)
    return ClosedLoop(t=t, xp=xp_all, log=split(log_all, build.log_layout), points=pts,
                      diverged_at=float((N + 1) * dt) if diverged else None, wall_s=wall, rows=idx,
                      stopped_at=stopped_at)


def simulate(
    build: Build,
    scenario: Any,
    progress: Callable[[int, int], None] | None = None,
    chunk: int = 500,
    driver: str = "c",
    warn: bool = True,
    saturate: bool = True,
    stop_after_failure: float | None = None,
) -> Any:
    """Run ``scenario`` on a loaded build; returns the time series and a summary.

    Either model kind: a planar scenario gives a :class:`SimulationResult`, a 3-D one
    (:class:`~zmpguard.runtime.setup.scenario_spatial.SpatialScenario`) a
    :class:`~zmpguard.runtime.running.simulate_spatial.SpatialResult`; both run the same
    closed loop (:func:`closed_loop`) and are judged against the robot's real support. A
    scenario of the other kind than the build's is refused in one line.

    ``driver="c"`` runs each push-free stretch in one C call (``Build.simulate``);
    ``driver="python"`` steps the compiled closed loop from Python
    (:class:`~zmpguard.runtime.steploop.StepLoop`), the form to start from when
    Python must act between steps. Both give bit-identical results.
    ``progress(done_steps, total_steps)`` is called after each chunk of steps.
    If the state becomes non-finite (the robot fell through a singular
    configuration, or the gains are too stiff for dt) the run stops there with a
    warning; the result holds everything up to the last finite state and its
    summary says ``diverged`` (and ``recovered`` is False). ``warn=False``
    logs that at debug level (batch runs that probe beyond the limit).

    The motors saturate at the description's effort limits (``saturate``, the default:
    :mod:`zmpguard.runtime.running.motors`); the summary's ``motor_saturated_at`` (s) is the first
    sample at which a motor was held at its limit and ``motors_saturated`` names them. The verdict
    is that of the saturated run. ``saturate=False``: the plant applies whatever torque the
    controller asks (the model without motor limits; ``motor_saturated_at`` is then the first time
    a torque passed its limit).

    ``stop_after_failure`` (s; None: to the end): end the run that long after its first decided failure
    (:func:`closed_loop`; the studies' :data:`STOP_AFTER_FAILURE`); the summary's ``stopped_at`` says where,
    its verdict is the full run's and its other fields cover what ran.
    """
    if kind_of(build) == SPATIAL and kind_of(scenario) == SPATIAL:
        from zmpguard.runtime.running.simulate_spatial import spatial_result

        return spatial_result(build, scenario, closed_loop(build, scenario, progress, chunk, driver, warn,
                                                           saturate=saturate, stop_after_failure=stop_after_failure))
    run = closed_loop(build, scenario, progress, chunk, driver, warn, saturate=saturate,
                      stop_after_failure=stop_after_failure)
    n, dt = build.n, scenario.dt
    t, xp_all, L, pts, idx, wall = run.t, run.xp, run.log, run.points, run.rows, run.wall_s
    N = len(t) - 1
    com = np.full((N + 1, 2), np.nan)  # the CoM at the same samples (for pictures: its ground projection)
    if "com" in getattr(build, "function_names", ()):
        com_many = build.function("com").casadi.map(len(idx))
        com[idx] = np.asarray(com_many(np.asfortranarray(xp_all[:n, idx])), dtype=float).T
    res = SimulationResult(
        scenario=scenario, joint_names=list(build.joint_names), t=t,
        q=xp_all[:n].T.copy(), qd=xp_all[n:2 * n].T.copy(), tau=xp_all[2 * n:].T.copy(),
        v=L["v"].T.copy(), u=L["u"].T.copy(), u_nom=L["u_nom"].T.copy(), qdd=L["qdd"].T.copy(),
        zmp=L["r"][0].copy(), zmp_rate=L["rdot"][0].copy(), mode=L["mode"][0].astype(int),
        singular=L["singular"][0].astype(bool), fz=L["fz"][0].copy(), fx=L["fx"][0].copy(), points=pts,
        point_names=list(build.point_names), wall_s=wall,
        active=L["act"].T.copy() if "act" in L else np.zeros((N, len(KINDS))),
        infeasible=L["infeasible"][0].copy() if "infeasible" in L else np.zeros(N),
        qp_steps=L["qp_steps"][0].copy() if "qp_steps" in L else np.zeros(N),
        segments=[list(sg) for sg in getattr(build, "segments", [])], com=com,
        description=dict(getattr(build, "description", None) or {}), provenance=provenance(build))
    if "xi" in L:
        res.capture, res.capture_omega, res.capture_y = L["xi"][0].copy(), L["omega0"][0].copy(), L["cp_y"][0].copy()
        res.capture_active, res.failure_flag = L["cp_act"][0] > 0.5, L["fail"][0] > 0.5
        res.clearance = L["clearance"][0].copy() if "clearance" in L else None
        res.capture_f = L["xi_f"][0].copy() if "xi_f" in L else None
    res.summary = summarize(res, build, diverged_at=run.diverged_at, stopped_at=run.stopped_at)
    for msg in res.summary["warnings"]:
        log.log(logging.WARNING if warn else logging.DEBUG, "%s: %s", scenario.name, msg)
    return res


#: the per-step capture-point fields of SimulationResult that save/load carry when present
_CAPTURE_FIELDS = ("capture", "capture_omega", "capture_y", "capture_active", "failure_flag", "clearance",
                   "capture_f")


def check_actuators(build: Any, scenario: Scenario) -> None:
    """Refuse a scenario written for the other actuator mode than the build's (a rigid
    scenario's gains are acceleration gains; a motor build would read them as jerk gains)."""
    have = getattr(build, "actuators", "motor")
    want = getattr(scenario, "actuators", "motor")
    if have != want:
        raise SimulationError(f"the scenario is for {want} actuators, the build for {have}; load the build with "
                              f"actuators={want!r} (--actuators {want}) or use scenario.with_actuators({have!r})")


#: a ``chunk`` of :func:`simulate` no run reaches: every push-free stretch in one C call
WHOLE_RUN = 1 << 30

#: the last sampled desired trajectory, (trajectory, times, samples): batch runs that vary
#: only the pushes (limits, margins, Monte Carlo) sample the same trajectory every run
_LAST_DESIRED: list[Any] = [None]


def desired_samples(traj: Any, t: np.ndarray) -> np.ndarray:
    """``traj.sample(t)`` as a read-only Fortran array, reused while ``traj`` and ``t`` repeat."""
    last = _LAST_DESIRED[0]
    if last is not None and last[0] is traj and last[1].shape == t.shape and np.array_equal(last[1], t):
        return last[2]
    des = np.asfortranarray(traj.sample(t))
    des.flags.writeable = False
    _LAST_DESIRED[0] = (traj, t.copy(), des)
    return des


@functools.lru_cache(maxsize=1)
def _zmpguard_version() -> str:
    # looked up once per process: the metadata scan costs milliseconds, a whole run about ten
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("zmpguard")
    except PackageNotFoundError:  # a source tree that is not installed
        return "unknown"


def provenance(build: Any) -> dict[str, Any]:
    """What produced a run: the zmpguard version, the robot and the build key
    (the CLI adds the command line)."""
    return {"zmpguard": _zmpguard_version(), "robot": getattr(build, "robot", None),
            "build_key": getattr(build, "key", None)}


def point_sample_rows(last: int, dt: float) -> np.ndarray:
    """The state rows (0..``last``) at which a run's body points are evaluated: every
    ``POINT_PERIOD`` s (100 Hz is plenty to check the ground and draw) and the last row."""
    return np.unique(np.r_[np.arange(0, last + 1, point_stride(dt)), last])


def point_stride(dt: float) -> int:
    """Steps of length ``dt`` (s) between the rows of :func:`point_sample_rows`."""
    return max(1, int(round(POINT_PERIOD / dt)))


def body_point_indices(build: Any, point_names: Sequence[str], joint_names: Sequence[str]) -> list[int]:
    """Columns of ``points(q)`` that must stay above the ground: every named point but the
    stance foot's own and the frame of the first joint (on the foot)."""
    root_pts = set(build.foot_points)
    return [i for i, nm in enumerate(point_names) if nm not in root_pts and nm != f"joint:{joint_names[0]}"]


def outside_limits(build: Any, q: np.ndarray) -> np.ndarray:
    """``(n, k)`` booleans: each joint of the columns of ``q`` (n, k; rad) beyond its limits (the
    description's, ``build.limits``) by more than 1e-9 rad: the joints a real robot's stops would
    have stopped (:func:`summarize`'s ``limits_crossed_at``, the lean verdict's likewise)."""
    lim = np.asarray(build.limits, dtype=float)
    return (q < lim[:, :1] - 1e-9) | (q > lim[:, 1:] + 1e-9)


def failure_reason(t_div: float | None, t_tip: float | None, t_unl: float | None, t_gnd: float | None,
                   t_pi: float | None, final_error: float) -> str | None:
    """Why a run is not recovered (None: it is), from the first time (s) of each failure:
    non-finite state, ZMP off the foot, no vertical load, a body point below the ground,
    a joint beyond +-pi; the earliest wins (ties in that order); with none, a final posture
    error >= :data:`RECOVERY_TOL` (rad). The one place the verdict's reasons are worded
    (:func:`summarize` and the lean study path :mod:`zmpguard.runtime.verdict` use it)."""
    reasons: list[tuple[float, str]] = []
    if t_div is not None:
        reasons.append((t_div, f"joints diverged (non-finite state) at t = {t_div:.3f} s"))
    if t_tip is not None:
        reasons.append((t_tip, f"the foot would tip at t = {t_tip:.3f} s (ZMP off the foot)"))
    if t_unl is not None:
        reasons.append((t_unl, f"the foot would lift off at t = {t_unl:.3f} s (no vertical load)"))
    if t_gnd is not None:
        reasons.append((t_gnd, f"a body point is below the ground at t = {t_gnd:.3f} s"))
    if t_pi is not None:
        reasons.append((t_pi, f"joints diverged (beyond +-pi) at t = {t_pi:.3f} s"))
    if reasons:
        return min(reasons, key=lambda r: r[0])[1]
    if final_error >= RECOVERY_TOL:
        return f"final posture error {final_error:.3g} rad >= {RECOVERY_TOL} rad"
    return None


def _first_time(res: SimulationResult, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(res.t[idx[0]]) if idx.size else None


def summarize(res: SimulationResult, build: Build, diverged_at: float | None = None, *,
              tip: str = "zmp", stopped_at: float | None = None) -> dict[str, Any]:
    """ZMP range and violation, time in corrective mode, final error, recovery verdict.

    Physical verdicts are judged against the robot's real support, the stance
    foot's ``[heel, toe]`` from the description (``support``), never against the
    controller's configured ``bounds`` (which may be narrower, a margin, or wrongly
    wider than the foot: ``bounds_outside_support`` and ``warnings`` say so).

    ``recovered``: the ZMP stayed on the foot (to ``ZMP_TOL``; beyond that the
    stance foot would tip and the welded-foot model no longer holds), the vertical
    ground force stayed positive (``foot_loaded``), the final posture error is
    below ``RECOVERY_TOL``, no body point went below the ground (``GROUND_TOL``),
    every joint stayed within +-pi. ``failure`` names the first reason a run is not
    recovered and when (None if recovered). Joint limits crossed (``joints_outside_limits``,
    ``limits_crossed_at``) go to ``warnings``: the welded model has no joint stops, so they
    do not decide recovery. ``foot_tips_at`` is the first time the ZMP left the foot (None if never).
    ``max_violation`` (m) is the largest excursion past the controller's bounds
    (what invariance control guarantees), ``support_violation`` past the foot.
    ``diverged_at`` (s) is when the state became non-finite, if it did; ``stopped_at`` (s) where a study's
    run stopped after its failure (``stop_after_failure``: the verdict is the full run's, the other fields
    cover what ran). ``motor_saturated_at`` (s) is
    the first sample at which a motor asked for its effort limit or more (the saturating plant holds it
    there: :mod:`zmpguard.runtime.running.motors`), ``motors_saturated`` the joints; a warning says so.

    ``tip="pivot"`` judges the foot by the pivot bound of :mod:`zmpguard.runtime.running.tipping`
    instead (it tips when the bound on its far end's lift reaches ``FLAT_LIFT``: a one-sample excursion
    right after a push lifts nothing; the backup's verdict uses it), ``foot_tips_at`` then that time and
    ``foot_pivot_lift_mm`` the bound's largest lift; ``zmp_inside`` stays the sample-wise test.
    """
    sc = res.scenario
    y_l, y_u = sc.admissible  # what the controller keeps: the bounds less any zmp_margin
    heel, toe = (float(x) for x in build.support)
    zmp = res.zmp
    finite = bool(np.all(np.isfinite(res.q)))
    violation = float(max(0.0, np.max(zmp - y_u), np.max(y_l - zmp))) if zmp.size else 0.0
    support_violation = float(max(0.0, np.max(zmp - toe), np.max(heel - zmp))) if zmp.size else 0.0
    final_error = float(np.max(np.abs(res.q[-1] - sc.trajectory.final)))
    # Body points other than the stance foot's own must stay above the ground.
    body = body_point_indices(build, res.point_names, res.joint_names)
    zs = res.points[:, 1, body]
    min_z = float(np.nanmin(zs)) if zs.size else 0.0
    # points are sampled at 100 Hz (NaN between): a row is below when any sampled point is
    below = np.any(zs < -GROUND_TOL, axis=1) if zs.size else np.zeros(len(res.t), bool)
    within_pi = bool(np.all(np.abs(res.q) <= np.pi))
    # The model holds the stance foot flat; once the ZMP leaves the real foot the
    # foot would tip, so such a run cannot count as recovered whatever follows.
    off_foot = (zmp > toe + ZMP_TOL) | (zmp < heel - ZMP_TOL)
    zmp_inside = not bool(off_foot.any())
    # f_z <= 0: the ground would have to pull; the foot lifts off and the ZMP is meaningless.
    loaded = bool(np.all(res.fz > 0)) if zmp.size else True
    out_of_limits: list[str] = []
    limit_mask = np.zeros(len(res.t), bool)
    if build.limits:
        bad = outside_limits(build, res.q.T)  # (n, rows)
        out_of_limits = [nm for j, nm in enumerate(res.joint_names) if bad[j].any()]
        limit_mask = bad.any(axis=0)
    bounds_outside = bool(sc.bounds[0] < heel - 1e-12 or sc.bounds[1] > toe + 1e-12)
    warnings: list[str] = []
    if bounds_outside:
        warnings.append(f"the scenario's ZMP bounds [{sc.bounds[0]:g}, {sc.bounds[1]:g}] m reach beyond the foot "
                        f"[{heel:g}, {toe:g}] m: invariance control then lets the foot tip; verdicts use the foot")
    t_div = diverged_at if diverged_at is not None else (None if finite else float(res.t[-1]))
    t_tip = _first_time(res, off_foot)
    pivot_lift_mm = None
    if tip == "pivot":
        from zmpguard.runtime.running.tipping import articulated_inertias, tips_at

        t_tip, lift = tips_at(res.t[:len(zmp)], zmp, res.fz, heel, toe, sc.dt,
                              articulated_inertias(build, res.q, heel, toe))
        pivot_lift_mm = lift * 1e3
    elif tip != "zmp":
        raise ValueError(f"tip must be 'zmp' or 'pivot', not {tip!r}")
    t_unl = _first_time(res, ~(res.fz > 0)) if zmp.size else None
    t_gnd = _first_time(res, below)
    t_pi = _first_time(res, np.any(np.abs(res.q) > np.pi, axis=1))
    # The welded model has no joint stops: crossing a limit is reported (a real robot would hit
    # its stop there) but is not by itself a failure to recover (constraints.joint_limits keeps them).
    t_lim = _first_time(res, limit_mask)
    if t_lim is not None:
        warnings.append(f"joint limits crossed ({', '.join(out_of_limits)}) at t = {t_lim:.3f} s: "
                        "a real robot would hit its stops")
    failure = failure_reason(t_div, t_tip, t_unl, t_gnd, t_pi, final_error)
    recovered = failure is None
    motors = motor_summary(res.t, res.tau, getattr(build, "description", None) or res.description, res.joint_names)
    if motors["motor_saturated_at"] is not None:
        warnings.append(f"motors asked for their effort limits from t = {motors['motor_saturated_at']:.3f} s "
                        f"({', '.join(motors['motors_saturated'])}); the saturating plant holds them there")
    return {
        "scenario": sc.name, "robot": sc.robot, "law": sc.controller.law, "switching": sc.controller.switching,
        "actuators": getattr(sc, "actuators", "motor"),
        "invariance": sc.controller.law != "off",
        # None when no step completed (the state was non-finite right after a push at t = 0)
        "zmp_min": float(np.min(zmp)) if zmp.size else None, "zmp_max": float(np.max(zmp)) if zmp.size else None,
        "support": [heel, toe], "bounds": [float(y_l), float(y_u)], "bounds_outside_support": bounds_outside,
        "max_violation": violation, "max_violation_mm": violation * 1e3,
        "support_violation": support_violation, "support_violation_mm": support_violation * 1e3,
        "zmp_inside": bool(zmp_inside),
        "foot_tips_at": t_tip, **({"tip_rule": tip, "foot_pivot_lift_mm": pivot_lift_mm} if tip == "pivot" else {}),
        "corrective_fraction": float(np.mean(res.mode != 0)) if zmp.size else 0.0,
        "mode_switches": int(np.count_nonzero(np.diff(res.mode))) if zmp.size > 1 else 0,
        "singular_steps": int(np.sum(res.singular)),
        "min_vertical_force": float(np.min(res.fz)) if zmp.size else 0.0, "foot_loaded": loaded,
        # friction coefficient the stance foot needs so that it does not slip
        "max_friction_ratio": float(np.max(np.abs(res.fx) / np.maximum(res.fz, 1e-12))) if zmp.size else 0.0,
        "final_error": final_error, "min_body_z": min_z, "joints_within_pi": within_pi,
        "joints_outside_limits": out_of_limits, "limits_crossed_at": t_lim,
        "recovered": recovered, "failure": failure,
        # the failure criterion (zmpguard.runtime.failure): on the own plant the first time the compiled
        # flag is up (OWN_PLANT_DWELL, zmpguard.runtime.running.criterion; s; None: never)
        "predicted_failure_at": sustained_onset(res.t, res.failure_flag, sc.dt, OWN_PLANT_DWELL)
        if res.failure_flag is not None else None,
        "warnings": warnings,
        "diverged": diverged_at is not None, "diverged_at": diverged_at,
        "stopped_at": stopped_at,
        # the motors at their effort limits (zmpguard.runtime.running.motors): the first sample a motor
        # asked for its limit or more (the saturating plant held it there; s; None: never)
        **motors,
        "steps": int(len(zmp)), "dt": sc.dt, "duration": sc.duration, "wall_s": res.wall_s,
        "real_time_factor": sc.duration / res.wall_s if res.wall_s > 0 else None,
        "pushes": [{"t": p.t, "point": p.point, "impulse": list(p.impulse), "duration": p.duration}
                   for p in sc.pushes],
        **constraint_summary(res, build),
    }


def _excess(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float | None:
    """Largest amount by which x (steps x joints) leaves [lo, hi] (0 inside; None: no limit)."""
    finite = (np.abs(lo) < NO_LIMIT) | (np.abs(hi) < NO_LIMIT)
    if not np.any(finite) or x.size == 0:
        return None
    return float(max(0.0, np.max(x[:, finite] - hi[finite]), np.max(lo[finite] - x[:, finite])))


def constraint_summary(res: SimulationResult, build: Any) -> dict[str, Any]:
    """How the run met the controller's conditions (SI units), measured on the states:

    ``max_joint_limit_violation`` (rad) against the joint limits the scenario uses
    (the description's, overridden by ``constraints.limits``); ``max_velocity_limit_violation``
    (rad/s), ``max_torque_limit_violation`` (N m) and ``max_input_limit_violation``
    (N m/s) against the description's ``velocity_limit``, ``effort_limit`` and
    ``input_limit`` (None where the robot has none); ``infeasible_steps``, the steps
    whose conditions conflicted (a lower priority was relaxed); ``active_fraction``,
    the fraction of steps each condition kind was active in the QP; ``zmp_margin`` (m)."""
    sc = res.scenario
    desc = build.description if build is not None and getattr(build, "description", None) else None
    try:
        cp = sc.controller_params(desc)
    except Exception:  # noqa: BLE001 - a summary of a run whose limits cannot be read says so
        cp = None
    out: dict[str, Any] = {"zmp_margin": sc.constraints.zmp_margin,
                           "constraints_enabled": list(sc.constraints.enabled)}
    if cp is None:
        out.update({"max_joint_limit_violation": None, "max_velocity_limit_violation": None,
                    "max_torque_limit_violation": None, "max_input_limit_violation": None})
    else:
        out["max_joint_limit_violation"] = _excess(res.q, cp.q_lo, cp.q_hi)
        out["max_velocity_limit_violation"] = _excess(res.qd, -cp.qd_max, cp.qd_max)
        out["max_torque_limit_violation"] = _excess(res.tau, -cp.tau_max, cp.tau_max)
        out["max_input_limit_violation"] = _excess(res.v, -cp.v_max, cp.v_max)
    steps = len(res.zmp)
    act = res.active if res.active.shape[0] == steps else np.zeros((steps, len(KINDS)))
    out["infeasible_steps"] = int(np.count_nonzero(res.infeasible)) if res.infeasible.size == steps else 0
    out["active_fraction"] = {k: (float(np.mean(act[:, i] > 0.5)) if steps else 0.0) for i, k in enumerate(KINDS)}
    return out
