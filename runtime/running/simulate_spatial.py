"""Closed-loop simulation of a spatial (3-D) robot on one sole, with impulsive pushes.

The same closed loop as the planar runs (:func:`zmpguard.runtime.running.simulate.closed_loop`,
reached through :func:`~zmpguard.runtime.running.simulate.simulate` with a 3-D scenario): the
compiled ``closed_loop`` of a spatial build (controller + RK4 step of ``(q, q', tau)``) runs each
push-free stretch in one C call (``Build.simulate``); a push is a velocity jump
``M (q'+ - q'-) = J^T F`` at a named point (the compiled ``impulse``, F in world x, y, z, N s),
a force pulse as equal jumps over its steps. What is kind-specific is here: the result's
layout (``zmp`` (N, 2), the 6-D wrench, the polygon) and the verdicts.

Verdicts are judged against the real support, not the controller's margin:

* **tipped**: the ZMP left the support polygon by more than :data:`ZMP_TOL`
  (the sole would rotate about that edge), or the sole unloaded (``f_z <= 0``);
  ``tip_edge`` names the edge first crossed;
* **below the ground**: a body point off the sole (the named points but the sole's,
  the joint origins but the first joint's) more than :data:`GROUND_TOL` below the
  ground at a sampled row (100 Hz, as the planar summary): the welded-sole model has
  no other contact, so the run is not physical from there;
* **recovered**: not tipped, nothing below the ground, and the final posture error
  ``max |q - q_d|`` is below :data:`RECOVERY_TOL` rad;
* ``predicted_failure_at``: the first time the controller's failure criterion
  (the log's ``fail``) rose, or None (the own plant's rule, see
  :mod:`zmpguard.runtime.running.criterion`);
* the friction the sole needs, ``max |f_t| / f_z``, and the yaw moment per
  newton ``max |n_z'| / f_z`` are reported (not verdicts: the plant has no slip).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Sequence

import numpy as np

from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.files import atomic_write, publish_together
from zmpguard.runtime.inputs import NpzField, npz_members, read_summary, safe_stem
from zmpguard.runtime.kinds import SPATIAL, kind_of
from zmpguard.runtime.params import ControllerParams, triple_pole_gains
from zmpguard.runtime.running.criterion import (OWN_PLANT_CP_DWELL, OWN_PLANT_DWELL, posture_out_of_reach,
                                                spatial_criterion_terms, spatial_onset, sustained_onset)
from zmpguard.runtime.running.simulate import GROUND_TOL, RECOVERY_TOL, ZMP_TOL, ClosedLoop, closed_loop, read_run_file
from zmpguard.runtime.running.motors import motor_summary
from zmpguard.runtime.setup.scenario_spatial import SpatialPush, SpatialScenario
from zmpguard.runtime.spatial import SPATIAL_KINDS, pack_spatial_params, polygon_edges

if TYPE_CHECKING:  # pragma: no cover
    from zmpguard.runtime.loading.library import Build

__all__ = ["SpatialPush", "SpatialResult", "simulate_spatial", "spatial_result", "spatial_inputs", "edge_names", "predictions",
           "load_spatial_result", "is_spatial_npz", "summarize_spatial", "SpatialFailureWatch"]

log = logging.getLogger(__name__)


def edge_names(vertices: np.ndarray) -> list[str]:
    """A readable name per polygon edge by its outward normal: toe (+x), heel (-x),
    left (+y), right (-y), or the normal's angle in degrees."""
    E, _ = polygon_edges(vertices)
    out = []
    for ex, ey in E:
        if ex > 0.9:
            out.append("toe")
        elif ex < -0.9:
            out.append("heel")
        elif ey > 0.9:
            out.append("left")
        elif ey < -0.9:
            out.append("right")
        else:
            out.append(f"edge@{np.degrees(np.arctan2(ey, ex)):.0f}deg")
    return out


@dataclass
class SpatialResult:
    """Time series of one 3-D run (SI units).

    ``t, q, qd, tau`` have N + 1 rows (sample times); the per-step ``zmp`` (N, 2),
    ``wrench`` (N, 6: f_x, f_y, f_z, n_x, n_y, n_z about the sole origin), ``u``,
    ``v``, ``active`` (N, len(SPATIAL_KINDS)) have N rows. ``support_polygon``
    (V, 2) is the real support, ``admissible`` (V, 2) the polygon shrunk by the
    margin; ``points`` (N + 1, 3, P) holds the build's points at 100 Hz (NaN
    between), for drawing.
    """

    #: the model kind (:mod:`zmpguard.runtime.kinds`)
    kind: ClassVar[str] = SPATIAL

    robot: str
    joint_names: list[str]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    zmp: np.ndarray
    wrench: np.ndarray
    u: np.ndarray
    v: np.ndarray
    active: np.ndarray
    edges_active: np.ndarray
    infeasible: np.ndarray
    support_polygon: np.ndarray
    margin: float
    q_ref: np.ndarray
    pushes: list[SpatialPush]
    law: str
    points: np.ndarray
    point_names: list[str]
    segments: list[list[int]]
    wall_s: float
    summary: dict[str, Any] = field(default_factory=dict)
    #: the scenario of the run (None for a run loaded from a file)
    scenario: SpatialScenario | None = None
    #: per step: the capture point (N, 2; m), the one the failure criterion watches (N, 2),
    #: the criterion's flag (N,), whether a capture row was active (N,) and the least predicted
    #: height of a body point (N, m); empty when a saved run predates them
    xi: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    xi_f: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    fail: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cp_active: np.ndarray = field(default_factory=lambda: np.zeros(0))
    clearance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: the margin of each polygon edge when they differ (``constraints.margin_ratio``; m); empty: ``margin``
    edge_margin: list = field(default_factory=list)

    @property
    def admissible(self) -> np.ndarray:
        """The polygon shrunk by the margin of each edge (its vertices, counter-clockwise)."""
        E, d = polygon_edges(self.support_polygon, self.edge_margin if len(self.edge_margin) else self.margin)
        V = len(d)
        return np.array([np.linalg.solve(np.array([E[i - 1], E[i]]), [d[i - 1], d[i]]) for i in range(V)])

    @property
    def stem(self) -> str:
        """The name of the run's files: ``<scenario>_<law>`` (``<robot>_<law>`` without a scenario)."""
        return f"{(self.summary or {}).get('scenario') or self.robot}_{self.law}"

    def save(self, out_dir: str | Path, stem: str | None = None) -> dict[str, Path]:
        """Write ``STEM.npz`` (every array) and ``STEM.json`` (the summary; ``stem`` default
        :attr:`stem`); returns the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = stem or self.stem
        arrays = {k: getattr(self, k) for k in ("t", "q", "qd", "tau", "zmp", "wrench", "u", "v", "active",
                                                  "edges_active", "infeasible", "support_polygon", "q_ref",
                                                  "xi", "xi_f", "fail", "cp_active", "clearance")
                  if len(getattr(self, k)) or k not in ("xi", "xi_f", "fail", "cp_active", "clearance")}
        # the drawing: the sampled rows of points, their names and the stick-figure segments
        idx = np.flatnonzero(np.isfinite(self.points[:, 0, 0])) if self.points.size else np.zeros(0, int)
        arrays.update({"points_idx": idx, "points_at": self.points[idx], "point_names": np.array(self.point_names),
                       "segments": np.asarray(self.segments, dtype=np.int64).reshape(-1, 2),
                       "joint_names": np.array(self.joint_names)})
        npz, js = out / f"{stem}.npz", out / f"{stem}.json"

        def write_npz(f: Any) -> None:
            np.savez_compressed(f, **arrays)

        with publish_together():  # the arrays and the summary, or neither
            atomic_write(npz, write_npz, binary=True)
            atomic_write(js, lambda f: f.write(json.dumps(self.summary, indent=1) + "\n"))
        return {"npz": npz, "json": js}


def spatial_inputs(
    build: "Build",
    q_ref: Sequence[float],
    *,
    law: str = "nearest",
    dt: float = 1e-3,
    omega: float = 7.0,
    margin: float = 0.005,
    enabled: Sequence[str] = ("contact", "friction"),
    f_min: float = 10.0,
    mu: float = 0.8,
    mu_yaw: float = 0.05,
    switching: str = "predictive",
    params: ControllerParams | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, ControllerParams]:
    """The inputs of a run holding ``q_ref`` (rad): the initial state ``xp`` (3n: at
    rest at the gravity torques), the desired sample ``des`` (4n), the packed
    parameters ``p`` and the settings (see :func:`simulate_spatial`)."""
    poly = build.manifest.get("support_polygon")
    if kind_of(build) != SPATIAL or poly is None:
        raise SimulationError(f"{build.robot} is not a spatial build; use zmpguard.runtime.simulate")
    V = np.asarray(poly, dtype=float)
    n = build.n
    qr = np.asarray(q_ref, dtype=float).ravel()
    if qr.size != n:
        raise SimulationError(f"q_ref needs {n} values (the build's joints), got {qr.size}")
    if params is None:
        KP, KD, KA = triple_pole_gains(omega, n)
        params = ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1.0, y_u=1.0, dt=dt, law=law,
                                  switching=switching, enabled=tuple(enabled), f_min=f_min, mu=mu)
    p = pack_spatial_params(params, V, margin, mu_yaw, build.param_layout)
    des = np.concatenate([qr, np.zeros(3 * n)])
    tau0 = np.asarray(build.function("inverse_dynamics")(qr, np.zeros(n), np.zeros(n)), dtype=float).ravel()
    return np.concatenate([qr, np.zeros(n), tau0]), des, p, params


def _edge_margin(scenario: SpatialScenario, polygon: Any) -> list:
    """The scenario's per-edge margins (m) when they differ from its ``margin``, else []."""
    return [float(x) for x in np.atleast_1d(scenario.edge_margin(polygon))] if scenario.margin_ratio else []


def spatial_result(build: "Build", scenario: SpatialScenario, run: ClosedLoop, named: bool = True) -> SpatialResult:
    """The 3-D result of a closed loop (:func:`~zmpguard.runtime.running.simulate.closed_loop`)
    of ``scenario`` on ``build``, with its summary; ``named`` adds the scenario's name and its
    YAML layout to the summary (``scenario``, ``scenario_spec``)."""
    n = build.n
    L = run.log
    res = SpatialResult(
        robot=build.robot, joint_names=list(build.joint_names), t=run.t,
        q=run.xp[:n].T.copy(), qd=run.xp[n:2 * n].T.copy(), tau=run.xp[2 * n:].T.copy(),
        zmp=L["zmp"].T.copy(), wrench=L["wrench"].T.copy(), u=L["u"].T.copy(), v=L["v"].T.copy(),
        active=L["act"].T.copy(), edges_active=L["edges"].T.copy(), infeasible=L["infeasible"][0].copy(),
        support_polygon=np.asarray(build.manifest["support_polygon"], dtype=float), margin=float(scenario.margin),
        edge_margin=_edge_margin(scenario, build.manifest["support_polygon"]),
        q_ref=scenario.start, pushes=list(scenario.pushes), law=str(scenario.law), points=run.points,
        point_names=list(build.point_names), segments=[list(s) for s in build.segments], wall_s=run.wall_s,
        scenario=scenario, **_capture_arrays(L))
    res.summary = summarize_spatial(res, diverged=run.diverged_at is not None,
                                    body=body_columns(build.description, build.point_names))
    res.summary.update(motor_summary(res.t, res.tau, build.description, res.joint_names))
    res.summary["stopped_at"] = run.stopped_at  # stop_after_failure: where the run ended after its failure
    if named:
        res.summary["scenario"] = scenario.name
        res.summary["scenario_spec"] = scenario.to_dict()
    return res


def simulate_spatial(
    build: "Build",
    q_ref: Sequence[float],
    duration: float,
    pushes: Sequence[SpatialPush] = (),
    *,
    law: str = "nearest",
    dt: float = 1e-3,
    omega: float = 7.0,
    margin: float = 0.005,
    enabled: Sequence[str] = ("contact", "friction"),
    f_min: float = 10.0,
    mu: float = 0.8,
    mu_yaw: float = 0.05,
    switching: str = "predictive",
    params: ControllerParams | None = None,
) -> SpatialResult:
    """Hold the posture ``q_ref`` (rad, the build's joint order) for ``duration`` s
    from rest at gravity torques, with ``pushes``; returns the run and its summary.

    The keyword form of ``simulate(build, scenario)`` with a 3-D scenario (the same loop and
    verdicts). ``params`` overrides the controller settings built from the keyword arguments
    (its ``y_l``, ``y_u`` are unused: the polygon and ``margin`` bound the ZMP).
    """
    _xp, des, p, params = spatial_inputs(build, q_ref, law=law, dt=dt, omega=omega, margin=margin, enabled=enabled,
                                         f_min=f_min, mu=mu, mu_yaw=mu_yaw, switching=switching, params=params)
    if int(round(duration / dt)) < 1:
        raise SimulationError(f"duration {duration} s holds no step of {dt} s")
    joints = tuple(build.joint_names)
    sc = SpatialScenario(name="scenario", robot=build.robot, posture=dict(zip(joints, (float(x) for x in des[:build.n]))),
                         duration=float(duration), dt=float(dt), pushes=tuple(pushes), law=str(params.law),
                         switching=switching, omega=omega, margin=float(margin), enabled=tuple(enabled), f_min=f_min,
                         mu=mu, mu_yaw=mu_yaw, joint_names=joints)
    return spatial_result(build, sc, closed_loop(build, sc, p=p), named=False)


def _capture_arrays(L: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The capture point and the failure criterion's entries of a split log (none in a build
    generated before them)."""
    if "xi" not in L:
        return {}
    return {"xi": L["xi"].T.copy(), "xi_f": L["xi_f"].T.copy(), "fail": L["fail"][0].copy(),
            "cp_active": L["cp_act"][0].copy(), "clearance": L["clearance"][0].copy()}


def body_columns(description: Any, point_names: Sequence[str]) -> list[int]:
    """The columns of ``points(q)`` that must stay above the ground: every named point but the
    sole's own, every joint origin but the first joint's (fixed on the sole)."""
    root = set((description or {}).get("links", [{}])[0].get("points") or {}) if description else set()
    first = None
    if description and len(description.get("links", [])) > 1:
        first = f"joint:{description['links'][1]['joint']['name']}"
    return [k for k, nm in enumerate(point_names) if nm not in root and nm != first]


class SpatialFailureWatch:
    """The first decided failure of a 3-D run as it goes (:func:`~zmpguard.runtime.running.simulate.closed_loop`'s
    ``stop_after_failure``): the summary's ``tipped`` rule, the model's ZMP more than ``ZMP_TOL`` outside the
    real support polygon or the sole unloaded (``f_z <= 0``), per step. (A body point below the ground does
    not stop a run: its sole's tip, if it comes, is part of the verdict's words.)"""

    def __init__(self, build: Any) -> None:
        from zmpguard.runtime.params import offsets

        self.E, self.d = polygon_edges(build.manifest["support_polygon"])
        off = offsets(build.log_layout)
        self._zmp, self._fz = off["zmp"][0], off["wrench"][0] + 2

    def first_in_log(self, log: np.ndarray, k0: int, q: np.ndarray, row0: int, stride: int) -> int | None:
        """The first tipped step among the steps ``k0..`` of ``log`` (n_log, m) (None: none); the state rows
        (``q``, ``row0``, ``stride``: the planar watch's arguments) are not looked at."""
        out = (self.E @ log[self._zmp:self._zmp + 2] - self.d[:, None]).max(axis=0)
        bad = np.flatnonzero((out > ZMP_TOL) | ~(log[self._fz] > 0))
        return k0 + int(bad[0]) if bad.size else None


def summarize_spatial(res: SpatialResult, diverged: bool = False, body: Sequence[int] | None = None) -> dict[str, Any]:
    """The verdicts of a 3-D run (see the module doc) and its extremes; ``body``: the columns of
    ``res.points`` that must stay above the ground (default: none checked)."""
    E, d = polygon_edges(res.support_polygon)
    fz = res.wrench[:, 2]
    loaded = fz > 0
    # signed distance of the ZMP outside each edge (m; <= 0 inside)
    out = res.zmp @ E.T - d
    out[~loaded] = np.inf
    worst = out.max(axis=1) if len(out) else np.zeros(0)
    tip = np.nonzero(worst > ZMP_TOL)[0]
    tipped = bool(len(tip)) or diverged
    names = edge_names(res.support_polygon)
    tip_at = float(res.t[tip[0]]) if len(tip) else None
    tip_edge = names[int(np.argmax(out[tip[0]]))] if len(tip) and np.isfinite(out[tip[0]]).all() else (
        "unloaded" if len(tip) else None)
    err = float(np.abs(res.q[-1] - res.q_ref).max()) if len(res.q) else float("nan")
    # body points below the ground at the sampled rows
    rows = np.flatnonzero(np.isfinite(res.points[:, 2, 0])) if res.points.size else np.zeros(0, int)
    min_z, below_at = None, None
    if body and len(rows):
        zs = res.points[np.ix_(rows, [2], list(body))][:, 0, :]
        min_z = float(zs.min())
        below = np.flatnonzero((zs < -GROUND_TOL).any(axis=1))
        below_at = float(res.t[rows[below[0]]]) if len(below) else None
    ft = np.hypot(res.wrench[:, 0], res.wrench[:, 1])
    pz = res.zmp
    nz = res.wrench[:, 5] - pz[:, 0] * res.wrench[:, 1] + pz[:, 1] * res.wrench[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        friction = float(np.nanmax(np.where(loaded, ft / fz, np.inf))) if len(fz) else 0.0
        yaw = float(np.nanmax(np.where(loaded, np.abs(nz) / fz, np.inf))) if len(fz) else 0.0
    return {
        "robot": res.robot, "law": res.law, "n_steps": int(len(res.zmp)), "wall_s": res.wall_s,
        "tipped": tipped, "tip_at": tip_at, "tip_edge": tip_edge, "diverged": bool(diverged),
        "recovered": (not tipped) and below_at is None and err < RECOVERY_TOL, "final_posture_error": err,
        "min_body_z": min_z, "below_ground_at": below_at,
        # own plant: the ZMP terms' flag itself (OWN_PLANT_DWELL), the capture point's for OWN_PLANT_CP_DWELL,
        # the posture term (zmpguard.runtime.running.criterion)
        **predictions(res.t, res.xi_f, res.zmp, res.wrench[:, 2], res.clearance, res.fail, res.support_polygon,
                      res.scenario, np.abs(res.q - res.q_ref).max(axis=1) if len(res.q) else np.zeros(0),
                      OWN_PLANT_DWELL, OWN_PLANT_CP_DWELL),
        "zmp_max_outside_support": float(np.nanmax(np.where(np.isfinite(worst), worst, np.nan)))
        if len(worst) and np.isfinite(worst).any() else None,
        "zmp_min_clearance": float(-np.nanmax(worst[np.isfinite(worst)])) if np.isfinite(worst).any() else None,
        "min_fz": float(fz.min()) if len(fz) else None, "max_friction_ratio": friction,
        "max_yaw_per_fz": yaw,
        "active_fraction": {k: float(res.active[:, i].mean()) for i, k in enumerate(SPATIAL_KINDS)}
        if len(res.active) else {},
        "relaxed_steps": int(np.sum(res.infeasible > 0)),
        "pushes": [ps.to_dict() for ps in res.pushes],
        "margin": res.margin, "support_polygon": res.support_polygon.tolist(),
        **({"edge_margin": list(res.edge_margin)} if len(res.edge_margin) else {}),
    }


def predictions(t: np.ndarray, xi_f: np.ndarray, zmp: np.ndarray, fz: np.ndarray, clearance: np.ndarray,
                fail: np.ndarray, polygon: np.ndarray, scenario: SpatialScenario | None, error: np.ndarray,
                dwell: float, cp_dwell: float) -> dict[str, float | None]:
    """The 3-D run's predictions (s, or None) from its controller's logged criterion terms, at the
    times ``t`` of its control steps (:func:`~zmpguard.runtime.running.criterion.spatial_onset`):
    ``predicted_fall_at`` (the capture point held past ``fail_margin`` for ``cp_dwell``, the ZMP
    off the sole, unloaded, a body point at the ground, for ``dwell``; s), ``predicted_posture_at``
    (the posture error ``error`` per step out of reach of the verdict by the scenario's end) and
    ``predicted_failure_at``, the first of the two. Without the scenario (a run read from a file)
    or the terms: the compiled flag held for ``dwell``, no posture term."""
    n = len(fail)
    if scenario is None or not n or len(xi_f) < n:
        return {"predicted_failure_at": sustained_onset(t, np.asarray(fail) > 0.5, None, dwell) if n else None}
    fail_margin, fail_zmp = scenario.criterion_settings()
    ex, other = spatial_criterion_terms(xi_f[:n], zmp[:n], fz[:n], clearance[:n] if len(clearance) else clearance,
                                        polygon, scenario.edge_margin(polygon), fail_zmp)
    post = posture_out_of_reach(t[:n], error[:n], scenario.duration, RECOVERY_TOL, scenario.omega)
    fall = spatial_onset(t[:n], ex, other, fail_margin, scenario.dt, dwell, cp_dwell)
    pos = float(t[:n][int(np.argmax(post))]) if post.any() else None
    first = min((x for x in (fall, pos) if x is not None), default=None)
    return {"predicted_failure_at": first, "predicted_fall_at": fall, "predicted_posture_at": pos}


def is_spatial_npz(files: Any) -> bool:
    """Whether the keys of a saved ``.npz`` are those of :meth:`SpatialResult.save`."""
    return {"support_polygon", "zmp", "wrench", "q", "active", "edges_active"} <= set(files)


def load_spatial_result(path: "str | Path") -> SpatialResult:
    """A 3-D run saved by :meth:`SpatialResult.save` (``STEM.npz`` and ``STEM.json``).

    Files written before the points were saved load without them (``points`` all
    NaN, no segments): everything but the snapshots is there.

    Raises:
        SimulationError: not a readable 3-D run (one line, with what to give instead).
    """
    path = Path(path)
    F = NpzField
    spec = {"t": F("f", ("T",), True), "q": F("f", ("T", "n"), True), "qd": F("f", ("T", "n"), True),
            "tau": F("f", ("T", "n"), True), "zmp": F("f", ("N", 2), True), "wrench": F("f", ("N", 6), True),
            "u": F("f", ("N", "n"), True), "v": F("f", ("N", "n"), True), "active": F("f", ("N", None), True),
            "edges_active": F("f", ("N", "V"), True), "infeasible": F("f", ("N",), True),
            "support_polygon": F("f", ("V", 2), True), "q_ref": F("f", ("n",), True),
            "points_idx": F("i", ("S",)), "points_at": F("f", ("S", 3, "P")), "point_names": F("U", ("P",)),
            "segments": F("i", (None, 2)), "joint_names": F("U", ("n",)),
            "xi": F("f", ("N", 2)), "xi_f": F("f", ("N", 2)), "fail": F("f", ("N",)), "cp_active": F("f", ("N",)),
            "clearance": F("f", ("N",))}
    if not is_spatial_npz(npz_members(path, SimulationError)):
        raise SimulationError(f"{path} is not a saved 3-D run (it needs zmp, wrench, q, active, edges_active and "
                              "support_polygon); give a .npz written by zmpguard simulate ROBOT3D --out")
    d = read_run_file(path, spec, "simulate")
    if len(d["zmp"]) != len(d["t"]) - 1:
        raise SimulationError(f"{path}: 'zmp' has {len(d['zmp'])} steps, 't' {len(d['t'])} samples (one more "
                              "expected); give a .npz written by zmpguard simulate ROBOT3D --out")
    if "points_idx" in d and d["points_idx"].size and not (0 <= d["points_idx"].min()
                                                           and d["points_idx"].max() < len(d["t"])):
        raise SimulationError(f"{path}: 'points_idx' must index the {len(d['t'])} samples; give a .npz written "
                              "by zmpguard simulate ROBOT3D --out")
    summary = read_summary(path.with_suffix(".json"))
    N1 = len(d["t"])
    names = [str(x) for x in d.get("point_names", np.array([], dtype=str))]
    pts = np.full((N1, 3, len(names)), np.nan)
    if "points_idx" in d and len(names):
        pts[np.asarray(d["points_idx"], int)] = d["points_at"]
    pushes = [SpatialPush(float(p["t"]), str(p["point"]), tuple(float(v) for v in p["impulse"]),
                          float(p.get("duration", 0.0))) for p in summary.get("pushes", [])]
    n = d["q"].shape[1]
    joints = [str(x) for x in d["joint_names"]] if "joint_names" in d else [f"q{i}" for i in range(n)]
    extra = {k: d[k] for k in ("xi", "xi_f", "fail", "cp_active", "clearance") if k in d}
    return SpatialResult(
        robot=safe_stem(str(summary.get("robot") or path.stem), "robot"), joint_names=joints, t=d["t"], q=d["q"], qd=d["qd"],
        tau=d["tau"], zmp=d["zmp"], wrench=d["wrench"], u=d["u"], v=d["v"], active=d["active"],
        edges_active=d["edges_active"], infeasible=d["infeasible"], support_polygon=d["support_polygon"],
        margin=float(summary.get("margin", 0.0)), edge_margin=[float(x) for x in summary.get("edge_margin", [])],
        q_ref=d["q_ref"], pushes=pushes, law=str(summary.get("law", "")),
        points=pts, point_names=names, segments=[list(map(int, s)) for s in d.get("segments", np.zeros((0, 2)))],
        wall_s=float(summary.get("wall_s", 0.0)), summary=summary, **extra)
