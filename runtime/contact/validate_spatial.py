"""Validate a spatial (3-D) build on MuJoCo: the stance sole on a free joint, a box
sole on a floor, the compiled controller in the loop.

MJCF (:func:`to_mjcf_spatial`, from the manifest's description, no symbolic code):
the root link hangs from the world by a free joint (at ``qpos`` = identity its
frame is the world frame); every other link is a body at its joint ``origin``
turned by ``rpy`` (URDF order) with a hinge about ``axis``, limited to its
limits; ``<inertial>`` carries the full tensor (``fullinertia``). The sole is a
box over the support polygon when that is an axis-aligned rectangle, else the prism over
the (convex) polygon, a mesh; its bottom face on the sole frame's z = 0; only the sole
collides (with the floor).
Contact settings are the planar validation's (:class:`~zmpguard.runtime.mjcf.ContactSettings`).

Loop, per control step of ``dt`` (a whole number of MuJoCo steps, else refused): the
controller reads MuJoCo's joint angles and rates and its own motor state ``tau`` and
returns ``v``; ``tau' = v - K tau`` is integrated exactly over each MuJoCo substep and
applied as joint torques; a push of impulse ``I`` and duration D is the force ``I / D``
at its point over ``[t, t + D)`` (one control step, ``I / dt``, for an impulse), as in
the planar validation. A step MuJoCo flags as unstable (``mjWARN_BADQACC``) or a
non-finite state ends the run (``diverged_at`` in the summary); a sole tilted past 45 deg
has fallen and ends it too.

At start-up the MuJoCo model is checked against the build (joints by name, the mass
matrix and the gravity torques at several postures, :data:`MODEL_RTOL`); a mismatch raises
:class:`~zmpguard.runtime.errors.ModelMismatchError` and nothing runs.

Verdicts against the real contact, as the planar validation's: the **lift** is the height of
the sole's highest bottom corner above the floor (0 while every corner touches; the settled
sole sinks about 0.16 mm into the soft contact, and a loaded edge sinks further, which is not
lift); **rolled** when the lift exceeds :data:`LIFT_TOL` (the planar ``FLAT_LIFT``, 0.5 mm) at
any time: a corner has left the floor, the sole turns about an edge, what the ZMP leaving the
polygon means; **tipped** when the sole tilts more than :data:`TIP_DEG`; **recovered** when it
did not tip, no body point went into the floor, MuJoCo stayed stable, and at the end the sole
is flat (lift below :data:`LIFT_TOL`) and the posture error below :data:`RECOVERY_TOL`; a run
that recovered after rolling says so (``rolled`` and ``recovered`` both true; ``held_flat``
is ``not rolled``: the sole never lifted, the guarantee kept on real contact). The sole's
centre of pressure (from MuJoCo's contact forces, sole frame) is compared with the
controller's ZMP.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from zmpguard.runtime.contact.mjcf import FLOOR_GEOM, SOLE_GEOM, SOLE_HALF_HEIGHT, ContactSettings
from zmpguard.runtime.contact.validate import FLAT_LIFT
from zmpguard.runtime.errors import ModelMismatchError, ScenarioError, SimulationError
from zmpguard.runtime.kinds import SPATIAL, kind_of
from zmpguard.runtime.params import ControllerParams, triple_pole_gains
from zmpguard.runtime.running.criterion import CP_DWELL, FAIL_DWELL
from zmpguard.runtime.running.simulate import GROUND_TOL, RECOVERY_TOL
from zmpguard.runtime.setup.scenario_spatial import SpatialPush, SpatialScenario
from zmpguard.runtime.spatial import pack_spatial_params

__all__ = ["to_mjcf_spatial", "validate_spatial", "validate_spatial_run", "SpatialMujocoRun", "SpatialValidation",
           "load_spatial_mujoco", "is_spatial_mujoco_npz", "sole_corner_heights", "spatial_validation", "TIP_DEG", "LIFT_TOL", "MODEL_RTOL"]

log = logging.getLogger(__name__)

#: sole tilt (deg) beyond which the robot falls over an edge: tipped
TIP_DEG = 5.0
#: height (m) of a sole corner above the floor beyond which the sole has rolled about an edge
#: (the planar validation's FLAT_LIFT: one threshold for both kinds)
LIFT_TOL = FLAT_LIFT
#: relative agreement of MuJoCo's mass matrix and gravity torques with the build's
MODEL_RTOL = 1e-6
#: time the robot is held at its posture while the sole settles into the contact, s
SETTLE_TIME = 0.3


def _rpy_quat(rpy: Sequence[float]) -> tuple[float, float, float, float]:
    from zmpguard.codegen.spatial_description import rpy_matrix  # numpy only, no casadi

    R = rpy_matrix(rpy)
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    if w > 1e-6:
        return (w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w))
    # a half turn: the axis from the largest diagonal entry
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(max(0.0, 1.0 + R[i, i] - R[j, j] - R[k, k])) * 2.0
    q = [0.0, 0.0, 0.0, 0.0]
    q[0] = (R[k, j] - R[j, k]) / s
    q[1 + i] = s / 4.0
    q[1 + j] = (R[j, i] + R[i, j]) / s
    q[1 + k] = (R[k, i] + R[i, k]) / s
    return tuple(q)  # type: ignore[return-value]


def _v(*xs: float) -> str:
    return " ".join(repr(float(x)) for x in xs)


def _inertial(lk: Mapping[str, Any], ind: str) -> str:
    a, b, c, d, e, f = (float(x) for x in lk["inertia"])
    eps = 1e-9  # MuJoCo needs a positive definite tensor; far below any tolerance
    return (f'{ind}<inertial pos="{_v(*lk["com"])}" mass="{float(lk["mass"])!r}" '
            f'fullinertia="{_v(a + eps, d + eps, f + eps, b, c, e)}"/>')


def _polygon_area(V: np.ndarray) -> float:
    """Signed area (m^2) of a polygon, positive counter-clockwise."""
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _is_convex_ccw(V: np.ndarray) -> bool:
    """Every turn of the polygon left (strictly convex, counter-clockwise)."""
    e = np.roll(V, -1, axis=0) - V
    f = np.roll(e, -1, axis=0)
    return bool(np.all(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0] > 0))


def to_mjcf_spatial(description: Mapping[str, Any], contact: ContactSettings = ContactSettings()) -> str:
    """The MJCF text of a spatial description dict (see the module doc)."""
    links = list(description["links"])
    root = links[0]
    V = np.asarray(description["support"], dtype=float)
    lo, hi = V.min(axis=0), V.max(axis=0)
    corners = {(x, y) for x in (lo[0], hi[0]) for y in (lo[1], hi[1])}
    box = len(V) == 4 and {(float(x), float(y)) for x, y in V} == {(float(x), float(y)) for x, y in corners}
    if not box and (len(V) < 3 or _polygon_area(V) <= 0 or not _is_convex_ccw(V)):
        raise SimulationError("MuJoCo validation needs a convex support polygon, vertices counter-clockwise "
                              "(the sole is a prism over it); fix the description's support")
    g = float(description.get("gravity", 9.81))
    children: dict[str, list] = {}
    for lk in links[1:]:
        children.setdefault(str(lk["parent"]), []).append(lk)
    solref, solimp = _v(*contact.solref), _v(*contact.solimp)
    if box:  # an axis-aligned rectangle: a box (MuJoCo's box-plane contact at its four corners)
        shape = (f'type="box" size="{_v((hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, SOLE_HALF_HEIGHT)}" '
                 f'pos="{_v((hi[0] + lo[0]) / 2, (hi[1] + lo[1]) / 2, SOLE_HALF_HEIGHT)}"')
        asset: list[str] = []
    else:  # any other convex polygon: the prism over it, 2 SOLE_HALF_HEIGHT thick (a convex mesh)
        verts = [(x, y, z) for z in (0.0, 2 * SOLE_HALF_HEIGHT) for x, y in V]
        shape = 'type="mesh" mesh="sole_prism"'
        asset = ['  <asset>', f'    <mesh name="sole_prism" vertex="{_v(*[c for p in verts for c in p])}"/>',
                 '  </asset>']
    out = [
        f'<mujoco model="{description["name"]}_free_sole">',
        '  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>',
        *asset,
        f'  <option timestep="{contact.timestep!r}" integrator="{contact.integrator}" cone="{contact.cone}" '
        f'solver="{contact.solver}" iterations="{int(contact.iterations)}" tolerance="{contact.tolerance!r}" '
        f'gravity="0 0 {-g!r}"/>',
        '  <worldbody>',
        f'    <geom name="{FLOOR_GEOM}" type="plane" size="5 5 0.1" contype="1" conaffinity="1" condim="3" '
        f'friction="{contact.friction!r} 0 0" solref="{solref}" solimp="{solimp}"/>',
        f'    <body name="{root["name"]}" pos="0 0 0">',
        '      <freejoint name="sole_free"/>',
        _inertial(root, "      "),
        f'      <geom name="{SOLE_GEOM}" {shape} contype="2" conaffinity="1" '
        f'condim="3" friction="{contact.friction!r} 0 0" solref="{solref}" solimp="{solimp}" density="0"/>',
    ]

    def body(lk: Mapping[str, Any], ind: str) -> None:
        j = lk["joint"]
        out.append(f'{ind}<body name="{lk["name"]}" pos="{_v(*j["origin"])}" quat="{_v(*_rpy_quat(j.get("rpy", [0, 0, 0])))}">')
        out.append(f'{ind}  <joint name="{j["name"]}" type="hinge" axis="{_v(*j["axis"])}" '
                   f'range="{_v(*j["limits"])}" limited="true"/>')
        out.append(_inertial(lk, ind + "  "))
        for ch in children.get(str(lk["name"]), []):
            body(ch, ind + "  ")
        out.append(f"{ind}</body>")

    for ch in children.get(str(root["name"]), []):
        body(ch, "      ")
    out += ["    </body>", "  </worldbody>", "</mujoco>"]
    return "\n".join(out) + "\n"


@dataclass
class SpatialMujocoRun:
    """One MuJoCo run of a 3-D robot: ``t`` (N + 1), ``q`` (N + 1, n), ``tilt_deg`` (N + 1,
    the sole's tilt from the floor), ``lift`` (N + 1, m: the highest sole corner above the
    floor, 0 while all touch), ``cop`` (N, 2; sole frame, NaN unloaded), ``zmp`` (N, 2, the controller's),
    ``fz`` (N, the sole's normal force), ``points`` (N + 1, 3, P: the build's points, world
    frame, every 10 ms, NaN between), ``summary``. ``support_polygon``, ``margin``, ``law``,
    ``pushes``, ``robot``, ``point_names`` and ``segments`` describe it for figures and reports."""

    #: the model kind (:mod:`zmpguard.runtime.kinds`) and the engine
    kind: ClassVar[str] = SPATIAL
    engine: ClassVar[str] = "mujoco"

    t: np.ndarray
    q: np.ndarray
    tilt_deg: np.ndarray
    cop: np.ndarray
    zmp: np.ndarray
    fz: np.ndarray
    model_check: dict[str, float]
    summary: dict[str, Any] = field(default_factory=dict)
    lift: np.ndarray = field(default_factory=lambda: np.zeros(0))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 0)))
    support_polygon: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    margin: float = 0.0
    law: str = ""
    pushes: list = field(default_factory=list)
    robot: str = ""
    joint_names: list[str] = field(default_factory=list)
    point_names: list[str] = field(default_factory=list)
    segments: list[list[int]] = field(default_factory=list)
    scenario_name: str = ""
    #: the controller's failure-criterion terms per control step (N): ``fail`` (its flag),
    #: ``xi_f`` (N, 2, the capture point it watches), ``clearance`` (m), ``fz`` (N, the normal force
    #: of its model); empty for a run loaded from a file (the studies read them from a fresh run)
    criterion: dict[str, np.ndarray] = field(default_factory=dict)
    #: the margin of each polygon edge when they differ (``constraints.margin_ratio``; m); empty: ``margin``
    edge_margin: list = field(default_factory=list)

    @property
    def admissible(self) -> np.ndarray:
        """The polygon shrunk by the controller's margin (its vertices, counter-clockwise)."""
        from zmpguard.runtime.spatial import polygon_edges

        E, d = polygon_edges(self.support_polygon, self.edge_margin if len(self.edge_margin) else self.margin)
        return np.array([np.linalg.solve(np.array([E[i - 1], E[i]]), [d[i - 1], d[i]]) for i in range(len(d))])

    @property
    def stem(self) -> str:
        """The name of the run's file: ``<scenario>_mujoco_<law>``."""
        return f"{self.scenario_name or self.robot}_mujoco_{self.law}"

    def save(self, out_dir: Any, stem: str | None = None) -> Path:
        """Write ``<stem>.npz`` (atomic): the arrays, the summary and what a figure, an
        animation or a report needs without the build (:func:`load_spatial_mujoco`)."""
        import json

        from zmpguard.runtime.files import atomic_write

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{stem or self.stem}.npz"
        idx = np.flatnonzero(np.isfinite(self.points[:, 0, 0])) if self.points.size else np.zeros(0, int)
        arrays = {"engine": np.array("mujoco"), "t": self.t, "q": self.q, "tilt_deg": self.tilt_deg, "lift": self.lift,
                  "cop": self.cop, "zmp": self.zmp, "fz": self.fz, "support_polygon": self.support_polygon,
                  "joint_names": np.array(self.joint_names),
                  "points_idx": idx, "points_at": self.points[idx], "point_names": np.array(self.point_names),
                  "segments": np.asarray(self.segments, dtype=np.int64).reshape(-1, 2),
                  "summary_json": np.array(json.dumps(self.summary)),
                  "meta_json": np.array(json.dumps({"margin": self.margin, "edge_margin": list(self.edge_margin), "law": self.law, "robot": self.robot,
                                                    "scenario": self.scenario_name,
                                                    "model_check": self.model_check,
                                                    "pushes": [p.to_dict() for p in self.pushes]}))}
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays), binary=True)
        return path


def is_spatial_mujoco_npz(files: Any) -> bool:
    """Whether the keys of a saved ``.npz`` are those of :meth:`SpatialMujocoRun.save`."""
    return {"engine", "support_polygon", "cop", "lift", "meta_json"} <= set(files)


def load_spatial_mujoco(path: Any) -> SpatialMujocoRun:
    """A MuJoCo run of a 3-D robot saved by :meth:`SpatialMujocoRun.save`, read through the
    checked reader (:func:`zmpguard.runtime.inputs.read_npz`: sizes, kinds and shapes).

    Raises:
        SimulationError: not such a file (one line, with what to give instead).
    """
    from zmpguard.runtime.inputs import NpzField, npz_members, safe_stem
    from zmpguard.runtime.running.simulate import read_run_file

    fix = "give a .npz written by zmpguard validate ROBOT3D --out"
    if not is_spatial_mujoco_npz(npz_members(path, SimulationError, fix)):
        raise SimulationError(f"{path} is not a saved 3-D MuJoCo run; {fix}")
    F = NpzField
    spec = {"t": F("f", ("T",), True), "q": F("f", ("T", "n"), True), "tilt_deg": F("f", ("T",), True),
            "lift": F("f", ("T",), True), "cop": F("f", ("N", 2), True), "zmp": F("f", ("N", 2), True),
            "fz": F("f", ("N",), True), "support_polygon": F("f", ("V", 2), True), "points_idx": F("i", ("S",)),
            "points_at": F("f", ("S", 3, "P")), "point_names": F("U", ("P",)), "segments": F("i", (None, 2)),
            "joint_names": F("U", ("n",)), "summary_json": F("json", (), True), "meta_json": F("json", (), True)}
    d = read_run_file(path, spec, "validate")
    if len(d["zmp"]) != len(d["t"]) - 1:
        raise SimulationError(f"{path}: 'zmp' has {len(d['zmp'])} steps, 't' {len(d['t'])} samples (one more "
                              f"expected); {fix}")
    meta = d["meta_json"]
    names = [str(x) for x in d.get("point_names", [])]
    pts = np.full((len(d["t"]), 3, len(names)), np.nan)
    idx = np.asarray(d.get("points_idx", np.zeros(0, int)), int)
    if len(names) and idx.size:
        if idx.min() < 0 or idx.max() >= len(d["t"]):
            raise SimulationError(f"{path}: 'points_idx' must index the {len(d['t'])} samples; {fix}")
        pts[idx] = d["points_at"]
    pushes = []
    for ps in meta.get("pushes", []) if isinstance(meta.get("pushes"), list) else []:
        try:
            pushes.append(SpatialPush(float(ps["t"]), str(ps["point"]), tuple(float(v) for v in ps["impulse"]),
                                      float(ps.get("duration", 0.0))))
        except (KeyError, TypeError, ValueError):
            raise SimulationError(f"{path}: 'meta_json' holds a malformed push; {fix}") from None
    return SpatialMujocoRun(
        t=d["t"], q=d["q"], tilt_deg=d["tilt_deg"], cop=d["cop"], zmp=d["zmp"], fz=d["fz"],
        model_check={str(k): float(v) for k, v in dict(meta.get("model_check") or {}).items()},
        summary=dict(d["summary_json"]), lift=d["lift"], points=pts, support_polygon=d["support_polygon"],
        margin=float(meta.get("margin", 0.0)), law=str(meta.get("law", "")),
        edge_margin=[float(x) for x in meta.get("edge_margin") or []],
        robot=safe_stem(str(meta.get("robot") or "robot"), "robot"), point_names=names,
        joint_names=[str(x) for x in d.get("joint_names", [])],
        segments=[list(map(int, sg)) for sg in d.get("segments", np.zeros((0, 2), int))],
        scenario_name=safe_stem(str(meta.get("scenario") or "scenario"), "scenario"), pushes=pushes)


@dataclass
class SpatialValidation:
    """Both MuJoCo runs of a 3-D scenario (the corrective law and ``off``): ``runs`` law -> run.
    ``summary`` is law -> the run's summary (the layout of ``<scenario>_validate.json``)."""

    kind: ClassVar[str] = SPATIAL

    scenario: SpatialScenario
    runs: dict[str, SpatialMujocoRun]

    @property
    def summary(self) -> dict[str, dict[str, Any]]:
        return {law: r.summary for law, r in self.runs.items()}

    def save(self, out_dir: Any) -> dict[str, Path]:
        """Write ``<scenario>_validate.json`` (the summaries) and each run's
        ``<scenario>_mujoco_<law>.npz``; returns key -> path."""
        import json

        from zmpguard.runtime.files import atomic_write_text

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {law: r.save(out) for law, r in self.runs.items()}
        paths["summary"] = out / f"{self.scenario.name}_validate.json"
        atomic_write_text(paths["summary"], json.dumps(self.summary, indent=1) + "\n")
        return paths


def sole_corner_heights(origin: np.ndarray, rotation: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Heights (m) above the floor (world z = 0) of the sole's bottom corners ``corners`` (K, 3;
    sole frame), the sole frame at ``origin`` (3) turned by ``rotation`` (3x3 or its 9 entries,
    row-major, MuJoCo's ``xmat``): negative while a corner is pressed into the soft floor."""
    R = np.asarray(rotation, float).reshape(3, 3)
    return (np.asarray(origin, float) + np.asarray(corners, float) @ R.T)[:, 2]


def _check_model(mj: Any, m: Any, d: Any, build: Any, qa: np.ndarray, va: np.ndarray, qr: np.ndarray) -> dict[str, float]:
    """MuJoCo's joint-space inertia and gravity torques against the build's at the posture, zero
    and three postures near it, sole fixed; :class:`ModelMismatchError` beyond :data:`MODEL_RTOL`."""
    n = build.n
    inv = build.function("inverse_dynamics")
    Mf = build.function("mass_matrix")
    worst = {"mass_matrix": 0.0, "gravity": 0.0}
    full = np.zeros((m.nv, m.nv))
    rng = np.random.default_rng(0)
    for q in [qr, np.zeros(n)] + [qr + rng.uniform(-0.2, 0.2, n) for _ in range(3)]:
        d.qpos[:] = 0.0
        d.qpos[3] = 1.0
        d.qvel[:] = 0.0
        d.qpos[qa] = q
        mj.mj_forward(m, d)
        mj.mj_fullM(m, d, full)
        Mb = np.asarray(Mf(q), float).reshape(n, n)
        worst["mass_matrix"] = max(worst["mass_matrix"], float(np.abs(full[np.ix_(va, va)] - Mb).max())
                                   / (1 + float(np.abs(Mb).max())))
        gb = np.asarray(inv(q, np.zeros(n), np.zeros(n)), float).ravel()
        worst["gravity"] = max(worst["gravity"], float(np.abs(d.qfrc_bias[va] - gb).max()) / (1 + float(np.abs(gb).max())))
    bad = {k: v for k, v in worst.items() if v > MODEL_RTOL}
    if bad:
        k, v = max(bad.items(), key=lambda kv: kv[1])
        raise ModelMismatchError(k, f"MuJoCo and the build differ by {v:.3g} (relative, tolerance {MODEL_RTOL:g})")
    return worst


def validate_spatial_run(build: Any, scenario: SpatialScenario, contact: ContactSettings = ContactSettings(),
                         p: np.ndarray | None = None, progress: Any = None, chunk: int = 500,
                         stop_after_tip: float | None = None, world: Mapping[str, Any] | None = None,
                         measured_wrench: bool = False, saturate: bool = True) -> SpatialMujocoRun:
    """Run ``scenario`` (loaded for ``build``) with the build's controller on MuJoCo with the
    sole free (see the module doc); ``p`` overrides the scenario's packed parameters.
    ``stop_after_tip`` (s): end the run that long after the sole first tilted past the tipping
    angle (studies whose verdict is decided there; the run is then not recovered).

    ``world``: the description of the robot MuJoCo simulates (default the build's), e.g. with a link's
    mass changed while the controller keeps its model (the model check is then skipped: the two differ
    on purpose). With the scenario's ``estimation:`` block on, the controller is the plug-in
    :class:`~zmpguard.runtime.running.controller.Controller` with its disturbance estimator, and
    ``measured_wrench`` feeds it the sole's contact wrench ``(f_x, f_y, f_z, n_x, n_y, n_z)`` about the
    sole origin (sole frame; MuJoCo's contact forces of the last physics step, 0.5 ms old).

    ``saturate`` (the default): the motors saturate at the build description's effort limits
    (:mod:`zmpguard.runtime.running.motors`): the motor state, integrated exactly over each MuJoCo step
    and applied there, is held at the limit (exact at each MuJoCo step for a held input), and so is the
    state the controller reads; the summary's ``motor_saturated_at`` is the end of the first control step
    in which a motor was held. False: MuJoCo gets whatever torque the controller asks."""
    from zmpguard.runtime.contact.validate import control_substeps, require_mujoco
    from zmpguard.runtime.running.controller import Controller
    from zmpguard.runtime.running.motors import SaturationRecord, hold_torques, motor_constants
    from zmpguard.runtime.running.simulate import check_run

    mj = require_mujoco()
    check_run(build, scenario)
    est_on = bool(getattr(scenario, "estimation", None) is not None and scenario.estimation.enabled)
    if measured_wrench and not est_on:
        raise ScenarioError("a measured wrench needs the scenario's estimation block (estimation: {enabled: true}), "
                            "which fuses it", "estimation")
    m = mj.MjModel.from_xml_string(to_mjcf_spatial(build.description if world is None else world, contact))
    d = mj.MjData(m)
    n = build.n
    names = list(build.joint_names)
    for j in names:
        if mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, j) < 0:
            raise ModelMismatchError(f"joint {j!r}", "missing from the MuJoCo model")
    qa = np.array([m.joint(j).qposadr[0] for j in names])
    va = np.array([m.joint(j).dofadr[0] for j in names])
    sole = m.geom(SOLE_GEOM).id
    floor = m.geom(FLOOR_GEOM).id
    root_id = m.body(str(build.description["links"][0]["name"])).id
    qr = scenario.start
    dt = float(scenario.dt)
    worst = _check_model(mj, m, d, build, qa, va, qr) if world is None else {}
    p = np.ascontiguousarray(scenario.params(build) if p is None else p)
    ctl = None
    if est_on:
        if p is not None and not np.array_equal(p, scenario.params(build)):
            raise ScenarioError("the estimator runs in the plug-in controller, which packs the scenario's own "
                                "parameters: leave p out", "estimation")
        ctl = Controller(build, scenario, record=False, check=False)
    des = np.ascontiguousarray(np.concatenate([qr, np.zeros(3 * n)]))
    K = motor_constants(build)
    h = float(m.opt.timestep)
    S = control_substeps(dt, h)
    inv = build.function("inverse_dynamics")
    tau = np.asarray(inv(qr, np.zeros(n), np.zeros(n)), float).ravel()
    sat = SaturationRecord(build.description, saturate)
    effort = sat.limits  # None: the motors do not saturate (saturate False, or no limits)
    # settle: joints held at the posture with their gravity torques
    mj.mj_resetData(m, d)
    for _ in range(int(round(SETTLE_TIME / h))):
        d.qpos[qa] = qr
        d.qvel[va] = 0.0
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[va] = tau
        mj.mj_step(m, d)
    d.qpos[qa] = qr
    d.qvel[:] = 0.0
    mj.mj_forward(m, d)
    ctrl = build.function("controller")
    if ctl is not None:
        ctl.reset(qr, tau0=tau)
    N = scenario.n_steps
    t = np.arange(N + 1) * dt
    Q = np.full((N + 1, n), np.nan)
    TILT = np.full(N + 1, np.nan)
    COP = np.full((N, 2), np.nan)
    ZMP = np.full((N, 2), np.nan)
    FZ = np.full(N, np.nan)
    lay = build.log_layout
    off = dict(zip([nm for nm, _ in lay], np.cumsum([0] + [s for _, s in lay])[:-1]))
    # force windows: (first step, steps, point, force N); an impulse is one control step of I / dt
    pulses = []
    for ps in scenario.pushes:
        k0, mm = ps.steps(dt)
        pulses.append((k0, mm, ps.point, np.asarray(ps.impulse, float) / (mm * dt)))
    body_of = {}
    for lk in build.description["links"]:
        for pn, loc in (lk.get("points") or {}).items():
            body_of[pn] = (m.body(str(lk["name"])).id, np.asarray(loc, float))
    for lk in build.description["links"][1:]:
        body_of.setdefault(f"joint:{lk['joint']['name']}", (m.body(str(lk["name"])).id, np.zeros(3)))
    pnames = list(build.point_names)
    stride = max(1, int(round(0.01 / dt)))
    PTS = np.full((N + 1, 3, len(pnames)), np.nan)

    def sample_points(row: int) -> None:
        for c, pn in enumerate(pnames):
            if pn in body_of:
                bid, loc = body_of[pn]
                PTS[row, :, c] = d.xpos[bid] + d.xmat[bid].reshape(3, 3) @ loc
            elif pn == str(build.description["links"][0]["name"]):
                PTS[row, :, c] = d.xpos[root_id]

    f6 = np.zeros(6)
    W_last = np.zeros(6)
    Vs = np.asarray(build.manifest["support_polygon"], float)
    corners = np.array([[x, y, 0.0] for x, y in Vs])  # the sole box's bottom corners, sole frame
    LIFT = np.full(N + 1, np.nan)
    sink = 0.0  # the deepest a sole corner went into the floor (m): the soft contact's compression

    def corner_heights() -> np.ndarray:
        return sole_corner_heights(d.xpos[root_id], d.xmat[root_id], corners)
    FAIL = np.zeros(N)  # the controller's failure criterion per step, and its terms
    XIF = np.full((N, 2), np.nan)
    CLR = np.full(N, np.nan)
    FZC = np.full(N, np.nan)
    bad_warn = int(mj.mjtWarning.mjWARN_BADQACC)
    t0 = time.perf_counter()
    K_end = N
    diverged_at = None
    tipped_k = None
    for k in range(N):
        Q[k] = d.qpos[qa]
        Rs = d.xmat[root_id].reshape(3, 3)
        TILT[k] = math.degrees(math.acos(max(-1.0, min(1.0, Rs[2, 2]))))
        cz = corner_heights()
        LIFT[k] = max(0.0, float(cz.max()))
        sink = max(sink, -float(cz.min()))
        if k % stride == 0:
            sample_points(k)
        # the sole's contact wrench about its origin, sole frame, and its centre of pressure
        os_ = d.xpos[root_id]
        W6 = np.zeros(6)
        for i in range(d.ncon):
            con = d.contact[i]
            if {int(con.geom1), int(con.geom2)} != {sole, floor}:
                continue
            mj.mj_contactForce(m, d, i, f6)
            fw = con.frame.reshape(3, 3).T @ f6[:3]
            if int(con.geom1) == sole:
                fw = -fw
            pl, fl = Rs.T @ (con.pos - os_), Rs.T @ fw
            W6[:3] += fl
            W6[3:] += np.cross(pl, fl)
        fz, mx, my = float(W6[2]), float(W6[3]), float(W6[4])
        FZ[k] = fz
        if fz > 1e-9:
            COP[k] = (-my / fz, mx / fz)
        W_last = W6
        if ctl is None:
            xp = np.concatenate([d.qpos[qa], d.qvel[va], tau])
            v, _u, lg = (np.asarray(x, float).ravel() for x in ctrl(xp, des, p))
        else:
            v = ctl.step_v(k * dt, d.qpos[qa].copy(), d.qvel[va].copy(), wrench=W6 if measured_wrench else None)
            lg = ctl.log_vector
        ZMP[k] = lg[off["zmp"]:off["zmp"] + 2]
        if "fail" in off:
            FAIL[k] = lg[off["fail"]]
            XIF[k] = lg[off["xi_f"]:off["xi_f"] + 2]
            CLR[k] = lg[off["clearance"]]
            FZC[k] = lg[off["wrench"] + 2]
        active = [(pt, F) for (k0, mm, pt, F) in pulses if k0 <= k < k0 + mm]
        for j in range(S):
            e = np.exp(-K * h)
            tau = e * tau + (1.0 - e) / K * v
            if sat.note(tau, float(t[k + 1])):  # the motors give at most their limits: the state held there
                hold_torques(tau, effort)
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[va] = tau
            for pt, F in active:
                bid, loc = body_of[pt]
                w = d.xpos[bid] + d.xmat[bid].reshape(3, 3) @ loc
                mj.mj_applyFT(m, d, F, np.zeros(3), w, bid, d.qfrc_applied)
            mj.mj_step(m, d)
        if ctl is not None and effort is not None:  # the plug-in controller's own motor state (its own model)
            ctl.saturate_motors(effort)
        if d.warning[bad_warn].number > 0 or not np.all(np.isfinite(d.qpos)):
            # MuJoCo resets the state of a bad step: keep the run up to the last good sample
            diverged_at = float(t[k + 1])
            K_end = k
            log.warning("MuJoCo became unstable at t = %.4f s; the run stops there", diverged_at)
            break
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, d.xmat[root_id].reshape(3, 3)[2, 2]))))
        if tilt > 45.0:
            K_end = k + 1  # fallen: stop
            break
        if stop_after_tip is not None:
            if tipped_k is None and tilt > TIP_DEG:
                tipped_k = k
            if tipped_k is not None and (k + 1 - tipped_k) * dt >= stop_after_tip - 1e-12 and k + 1 < N:
                K_end = k + 1  # tipped, the verdict decided: stop (asked for)
                break
        if progress is not None and (k + 1) % chunk == 0:
            progress(k + 1, N)
    if diverged_at is None:
        Q[K_end] = d.qpos[qa]
        TILT[K_end] = math.degrees(math.acos(max(-1.0, min(1.0, d.xmat[root_id].reshape(3, 3)[2, 2]))))
        cz = corner_heights()
        LIFT[K_end] = max(0.0, float(cz.max()))
        sink = max(sink, -float(cz.min()))
        sample_points(K_end)
    if progress is not None:
        progress(N, N)
    t, Q, TILT, LIFT, PTS = t[:K_end + 1], Q[:K_end + 1], TILT[:K_end + 1], LIFT[:K_end + 1], PTS[:K_end + 1]
    COP, ZMP, FZ, FAIL = COP[:K_end], ZMP[:K_end], FZ[:K_end], FAIL[:K_end]
    XIF, CLR, FZC = XIF[:K_end], CLR[:K_end], FZC[:K_end]
    # a body point in the floor (only the sole collides): the named points off the sole and the
    # joint origins but the first joint's, at the 100 Hz rows
    from zmpguard.runtime.running.simulate_spatial import body_columns, predictions

    cols = body_columns(build.description, pnames)
    rows = np.flatnonzero(np.isfinite(PTS[:, 2, 0])) if PTS.size else np.zeros(0, int)
    min_z, below_at = None, None
    if cols and len(rows):
        zs = PTS[np.ix_(rows, [2], cols)][:, 0, :]
        min_z = float(np.nanmin(zs))
        below = np.flatnonzero((zs < -GROUND_TOL).any(axis=1))
        below_at = float(t[rows[below[0]]]) if len(below) else None
    tipped = bool(np.nanmax(TILT) > TIP_DEG)
    rolled = bool(np.nanmax(LIFT) > LIFT_TOL)
    err = float(np.abs(Q[-1] - qr).max())
    flat_at_end = bool(LIFT[-1] < LIFT_TOL)
    pushes = list(scenario.pushes)
    quiet = np.isfinite(COP).all(axis=1) & (t[:-1] < (min(ps.t for ps in pushes) if pushes else t[-1] + 1))
    law = str(scenario.law)
    run = SpatialMujocoRun(t=t, q=Q, tilt_deg=TILT, cop=COP, zmp=ZMP, fz=FZ, model_check=worst, lift=LIFT,
                           points=PTS, support_polygon=Vs, margin=float(scenario.margin), law=law, pushes=pushes,
                           edge_margin=[float(x) for x in np.atleast_1d(scenario.edge_margin(Vs))]
                           if getattr(scenario, "margin_ratio", 0.0) else [],
                           robot=build.robot, joint_names=names, point_names=pnames,
                           segments=[list(sg) for sg in build.segments],
                           scenario_name=scenario.name,
                           criterion={"fail": FAIL, "xi_f": XIF, "clearance": CLR, "fz": FZC} if "fail" in off else {})
    run.summary = {
        "robot": build.robot, "law": law, "engine": "mujoco", "tipped": tipped,
        "tip_at": float(t[int(np.argmax(TILT > TIP_DEG))]) if tipped else None,
        "rolled": rolled, "rolled_at": float(t[int(np.argmax(LIFT > LIFT_TOL))]) if rolled else None,
        "held_flat": not rolled,
        "max_lift_mm": float(np.nanmax(LIFT) * 1e3), "final_lift_mm": float(LIFT[-1] * 1e3),
        "max_sink_mm": sink * 1e3,
        "max_tilt_deg": float(np.nanmax(TILT)),
        "recovered": (not tipped) and flat_at_end and err < RECOVERY_TOL and diverged_at is None
        and below_at is None and K_end == N,
        "min_body_z": min_z, "below_ground_at": below_at,
        # a real contact: the ZMP terms held for FAIL_DWELL, the capture point's for CP_DWELL, the
        # posture term (zmpguard.runtime.running.criterion)
        **predictions(t, XIF, ZMP, FZC, CLR, FAIL, Vs, scenario, np.abs(Q - qr).max(axis=1), FAIL_DWELL, CP_DWELL),
        "final_posture_error": err, "model_check": worst,
        # the motors saturate at their effort limits (zmpguard.runtime.running.motors; s, None: never)
        **sat.summary(names),
        "cop_vs_zmp_before_push_mm": float(np.abs(COP[quiet] - ZMP[quiet]).max() * 1e3) if quiet.any() else None,
        "wall_s": time.perf_counter() - t0, "steps": int(K_end),
        # the estimator at the last step (the sample's measured contact wrench beside its model's)
        **({"estimator": {"d_hat": ctl.estimator.d_hat.tolist(), "w_model": ctl.estimator.w_model.tolist(),
                          "w_off": ctl.estimator.w_off.tolist(), "e_w": ctl.estimator.e_w.tolist(),
                          "wrench_measured": W_last.tolist(), "measured_wrench": bool(measured_wrench)}}
           if ctl is not None else {}),
        # present when MuJoCo became unstable (the run stops there and is not recovered)
        **({"diverged_at": diverged_at} if diverged_at is not None else {}),
    }
    return run


def validate_spatial(build: Any, q_ref: Sequence[float], duration: float, pushes: Sequence[SpatialPush] = (),
                     *, law: str = "nearest", dt: float = 1e-3, omega: float = 7.0, margin: float = 0.005,
                     enabled: Sequence[str] = ("contact", "friction"), f_min: float = 10.0, mu: float = 0.8,
                     mu_yaw: float = 0.05, contact: ContactSettings = ContactSettings(),
                     switching: str = "predictive", params: ControllerParams | None = None) -> SpatialMujocoRun:
    """Run the build's controller on MuJoCo with the sole free (see the module doc): the keyword
    form of :func:`validate_spatial_run`. ``params`` overrides the controller settings built
    from the keywords."""
    if kind_of(build) != SPATIAL:
        raise SimulationError(f"{build.robot} is not a spatial build; use zmpguard.runtime.validate")
    n = build.n
    if params is None:
        KP, KD, KA = triple_pole_gains(omega, n)
        params = ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1.0, y_u=1.0, dt=dt, law=law,
                                  switching=switching, enabled=tuple(enabled), f_min=f_min, mu=mu)
    p = pack_spatial_params(params, build.manifest["support_polygon"], margin, mu_yaw, build.param_layout)
    joints = tuple(build.joint_names)
    qr = np.asarray(q_ref, dtype=float).ravel()
    sc = SpatialScenario(name="scenario", robot=build.robot, posture=dict(zip(joints, (float(x) for x in qr))),
                         duration=float(duration), dt=float(dt), pushes=tuple(pushes), law=str(params.law),
                         switching=switching, omega=omega, margin=float(margin), enabled=tuple(enabled), f_min=f_min,
                         mu=mu, mu_yaw=mu_yaw, joint_names=joints)
    return validate_spatial_run(build, sc, contact, p=p)


def spatial_validation(build: Any, scenario: SpatialScenario, contact: ContactSettings | None = None,
                              margin: float = 0.0, progress: Any = None) -> SpatialValidation:
    """``scenario`` on MuJoCo under its corrective law and with invariance control off
    (:func:`zmpguard.runtime.contact.validate.validate` with a 3-D scenario). ``margin`` (m),
    when not 0, replaces the scenario's ``constraints.margin``."""
    import dataclasses

    if margin:
        scenario = dataclasses.replace(scenario, margin=float(margin))
        try:
            scenario.params(build)
        except ScenarioError as exc:
            raise ScenarioError(f"{exc}; choose a smaller --margin", "margin") from None
    law = scenario.corrective_law
    runs = {}
    N = scenario.n_steps
    for i, lw in enumerate((law, "off")):
        prog = None if progress is None else (lambda k, _n, o=i * N: progress(o + k, 2 * N))
        runs[lw] = validate_spatial_run(build, scenario.with_law(lw), contact or ContactSettings(), progress=prog)
    return SpatialValidation(scenario, runs)
