"""Validate a spatial (3-D) build on MuJoCo: the stance sole on a free joint, a box
sole on a floor, the compiled controller in the loop.

MJCF (:func:`to_mjcf_spatial`, from the manifest's description, no symbolic code):
the root link hangs from the world by a free joint (at ``qpos`` = identity its
frame is the world frame); every other link is a body at its joint ``origin``
turned by ``rpy`` (URDF order) with a hinge about ``axis``, limited to its
limits; ``<inertial>`` carries the full tensor (``fullinertia``). The sole is a
box over the support polygon (which must be an axis-aligned rectangle) with its
bottom face on the sole frame's z = 0; only the sole collides (with the floor).
Contact settings are the planar validation's (:class:`~zmpguard.runtime.mjcf.ContactSettings`).

Loop, per control step of ``dt``: the controller reads MuJoCo's joint angles and
rates and its own motor state ``tau`` and returns ``v``; ``tau' = v - K tau`` is
integrated exactly over each MuJoCo substep and applied as joint torques; a push
is a force ``impulse / dt`` at its point over one control step.

Verdicts against the real contact: **rolled** when a corner of the sole lifts more
than :data:`LIFT_TOL` above the lowest one (the sole rotates about an edge: what
the ZMP leaving the polygon means), **tipped** when the sole tilts more than
:data:`TIP_DEG` (the robot falls over that edge), **recovered** when it never
rolled, no body point went below the floor (the named points but the sole's and
the joint origins but the first joint's, at 100 Hz: only the sole collides, so a
limb in the floor is not physical) and the final posture error is below
:data:`RECOVERY_TOL`; the sole's centre of pressure (from MuJoCo's contact forces,
sole frame) is compared with the controller's ZMP; ``predicted_failure_at`` is the
first step the controller's failure criterion rose.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from zmpguard.runtime.contact.mjcf import FLOOR_GEOM, SOLE_GEOM, SOLE_HALF_HEIGHT, ContactSettings
from zmpguard.runtime.errors import SimulationError
from zmpguard.runtime.params import ControllerParams, split, triple_pole_gains
from zmpguard.runtime.running.simulate import GROUND_TOL, RECOVERY_TOL
from zmpguard.runtime.setup.scenario_spatial import SpatialPush
from zmpguard.runtime.spatial import pack_spatial_params

__all__ = ["to_mjcf_spatial", "validate_spatial", "SpatialMujocoRun", "TIP_DEG", "LIFT_TOL", "MODEL_RTOL"]

#: sole tilt (deg) beyond which the robot falls over an edge: tipped
TIP_DEG = 5.0
#: lift (m) of a sole corner above the lowest one beyond which the sole rotates about an edge
LIFT_TOL = 0.5e-3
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


def to_mjcf_spatial(description: Mapping[str, Any], contact: ContactSettings = ContactSettings()) -> str:
    """The MJCF text of a spatial description dict (see the module doc)."""
    links = list(description["links"])
    root = links[0]
    V = np.asarray(description["support"], dtype=float)
    lo, hi = V.min(axis=0), V.max(axis=0)
    corners = {(x, y) for x in (lo[0], hi[0]) for y in (lo[1], hi[1])}
    if len(V) != 4 or {(float(x), float(y)) for x, y in V} != {(float(x), float(y)) for x, y in corners}:
        raise SimulationError("MuJoCo validation needs a support polygon that is an axis-aligned rectangle "
                              "(the sole is a box); give the rectangle's four corners")
    g = float(description.get("gravity", 9.81))
    children: dict[str, list] = {}
    for lk in links[1:]:
        children.setdefault(str(lk["parent"]), []).append(lk)
    solref, solimp = _v(*contact.solref), _v(*contact.solimp)
    out = [
        f'<mujoco model="{description["name"]}_free_sole">',
        '  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>',
        f'  <option timestep="{contact.timestep!r}" integrator="{contact.integrator}" cone="{contact.cone}" '
        f'solver="{contact.solver}" iterations="{int(contact.iterations)}" tolerance="{contact.tolerance!r}" '
        f'gravity="0 0 {-g!r}"/>',
        '  <worldbody>',
        f'    <geom name="{FLOOR_GEOM}" type="plane" size="5 5 0.1" contype="1" conaffinity="1" condim="3" '
        f'friction="{contact.friction!r} 0 0" solref="{solref}" solimp="{solimp}"/>',
        f'    <body name="{root["name"]}" pos="0 0 0">',
        '      <freejoint name="sole_free"/>',
        _inertial(root, "      "),
        f'      <geom name="{SOLE_GEOM}" type="box" size="{_v((hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, SOLE_HALF_HEIGHT)}" '
        f'pos="{_v((hi[0] + lo[0]) / 2, (hi[1] + lo[1]) / 2, SOLE_HALF_HEIGHT)}" contype="2" conaffinity="1" '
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
    """One MuJoCo run: ``t`` (N + 1), ``q`` (N + 1, n), ``tilt_deg`` (N + 1, the sole's
    tilt from the floor), ``cop`` (N, 2; sole frame, NaN unloaded), ``zmp`` (N, 2, the
    controller's), ``fz`` (N, the sole's normal force), ``summary``."""

    t: np.ndarray
    q: np.ndarray
    tilt_deg: np.ndarray
    cop: np.ndarray
    zmp: np.ndarray
    fz: np.ndarray
    model_check: dict[str, float]
    summary: dict[str, Any] = field(default_factory=dict)
    #: (N + 1,) the height of the sole's highest corner above its lowest one (m; a rolling sole)
    lift: np.ndarray = field(default_factory=lambda: np.zeros(0))


def validate_spatial(build: Any, q_ref: Sequence[float], duration: float, pushes: Sequence[SpatialPush] = (),
                     *, law: str = "nearest", dt: float = 1e-3, omega: float = 7.0, margin: float = 0.005,
                     enabled: Sequence[str] = ("contact", "friction"), f_min: float = 10.0, mu: float = 0.8,
                     mu_yaw: float = 0.05, contact: ContactSettings = ContactSettings(),
                     switching: str = "predictive", params: ControllerParams | None = None) -> SpatialMujocoRun:
    """Run the build's controller on MuJoCo with the sole free (see the module doc).
    ``params`` overrides the controller settings built from the keywords."""
    from zmpguard.runtime.contact.validate import require_mujoco

    mj = require_mujoco()
    if build.manifest.get("model") != "spatial":
        raise SimulationError(f"{build.robot} is not a spatial build; use zmpguard.runtime.validate")
    m = mj.MjModel.from_xml_string(to_mjcf_spatial(build.description, contact))
    d = mj.MjData(m)
    n = build.n
    names = list(build.joint_names)
    qa = np.array([m.joint(j).qposadr[0] for j in names])
    va = np.array([m.joint(j).dofadr[0] for j in names])
    sole = m.geom(SOLE_GEOM).id
    floor = m.geom(FLOOR_GEOM).id
    root_id = m.body(str(build.description["links"][0]["name"])).id
    qr = np.asarray(q_ref, dtype=float).ravel()
    # the model check: MuJoCo's joint-space inertia and gravity torques at the posture, sole fixed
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
    if max(worst.values()) > MODEL_RTOL:
        raise SimulationError(f"the MuJoCo model differs from the build: {worst} (tolerance {MODEL_RTOL:g})")
    if params is None:
        KP, KD, KA = triple_pole_gains(omega, n)
        params = ControllerParams(n=n, KP=KP, KD=KD, KA=KA, y_l=-1.0, y_u=1.0, dt=dt, law=law,
                                  switching=switching, enabled=tuple(enabled), f_min=f_min, mu=mu)
    cp = params
    p = np.ascontiguousarray(pack_spatial_params(cp, build.manifest["support_polygon"], margin, mu_yaw,
                                                 build.param_layout))
    des = np.ascontiguousarray(np.concatenate([qr, np.zeros(3 * n)]))
    K = np.asarray([float(lk["joint"]["K"]) for lk in build.description["links"][1:]])
    h = float(m.opt.timestep)
    S = int(round(dt / h))
    tau = np.asarray(inv(qr, np.zeros(n), np.zeros(n)), float).ravel()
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
    N = int(round(duration / dt))
    t = np.arange(N + 1) * dt
    Q = np.full((N + 1, n), np.nan)
    TILT = np.full(N + 1, np.nan)
    COP = np.full((N, 2), np.nan)
    ZMP = np.full((N, 2), np.nan)
    FZ = np.full(N, np.nan)
    lay = build.log_layout
    off = dict(zip([nm for nm, _ in lay], np.cumsum([0] + [s for _, s in lay])[:-1]))
    push_at = {int(round(ps.t / dt)): ps for ps in pushes}
    body_of = {}
    for lk in build.description["links"]:
        for pn, loc in (lk.get("points") or {}).items():
            body_of[pn] = (m.body(str(lk["name"])).id, np.asarray(loc, float))
    # the body points that must stay above the floor: named points off the sole, joint origins
    # (MuJoCo's body frames) but the first joint's
    root_pts = set(build.description["links"][0].get("points") or {})
    watch = [body_of[pn] for pn in body_of if pn not in root_pts]
    watch += [(m.body(str(lk["name"])).id, np.zeros(3)) for lk in build.description["links"][2:]]
    w_ids = np.array([b for b, _ in watch], dtype=int)
    w_loc = np.array([loc for _, loc in watch], dtype=float).reshape(-1, 3)
    stride = max(1, int(round(0.01 / dt)))
    min_z, below_at = math.inf, None
    FAIL = np.zeros(N)
    f6 = np.zeros(6)
    Vs = np.asarray(build.manifest["support_polygon"], float)
    corners = np.array([[x, y, 0.0] for x, y in Vs])  # the sole box's bottom corners, sole frame
    LIFT = np.full(N + 1, np.nan)
    t0 = time.perf_counter()
    K_end = N
    for k in range(N):
        Q[k] = d.qpos[qa]
        Rs = d.xmat[root_id].reshape(3, 3)
        TILT[k] = math.degrees(math.acos(max(-1.0, min(1.0, Rs[2, 2]))))
        cz = (corners @ Rs.T)[:, 2]
        LIFT[k] = float(cz.max() - cz.min())
        xp = np.concatenate([d.qpos[qa], d.qvel[va], tau])
        v, _u, lg = (np.asarray(x, float).ravel() for x in ctrl(xp, des, p))
        ZMP[k] = lg[off["zmp"]:off["zmp"] + 2]
        if "fail" in off:
            FAIL[k] = lg[off["fail"]]
        if k % stride == 0 and len(w_ids):
            zs = d.xpos[w_ids, 2] + np.einsum("kj,kj->k", d.xmat[w_ids].reshape(-1, 3, 3)[:, 2, :], w_loc)
            zmin = float(zs.min())
            min_z = min(min_z, zmin)
            if below_at is None and zmin < -GROUND_TOL:
                below_at = float(k * dt)
        # the sole's centre of pressure, sole frame
        os_, fz, mx, my = d.xpos[root_id], 0.0, 0.0, 0.0
        for i in range(d.ncon):
            con = d.contact[i]
            if {int(con.geom1), int(con.geom2)} != {sole, floor}:
                continue
            mj.mj_contactForce(m, d, i, f6)
            fw = con.frame.reshape(3, 3).T @ f6[:3]
            if int(con.geom1) == sole:
                fw = -fw
            pl, fl = Rs.T @ (con.pos - os_), Rs.T @ fw
            fz += fl[2]
            mx += pl[1] * fl[2] - pl[2] * fl[1]
            my += pl[2] * fl[0] - pl[0] * fl[2]
        FZ[k] = fz
        if fz > 1e-9:
            COP[k] = (-my / fz, mx / fz)
        ps = push_at.get(k)
        for j in range(S):
            e = np.exp(-K * h)
            tau = e * tau + (1.0 - e) / K * v
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[va] = tau
            if ps is not None:
                bid, loc = body_of[ps.point]
                w = d.xpos[bid] + d.xmat[bid].reshape(3, 3) @ loc
                mj.mj_applyFT(m, d, np.asarray(ps.impulse, float) / dt, np.zeros(3), w, bid, d.qfrc_applied)
            mj.mj_step(m, d)
        if not np.all(np.isfinite(d.qpos)):
            K_end = k
            break
        if math.degrees(math.acos(max(-1.0, min(1.0, d.xmat[root_id].reshape(3, 3)[2, 2])))) > 45.0:
            K_end = k + 1  # fallen: stop
            break
    Q[K_end] = d.qpos[qa]
    TILT[K_end] = math.degrees(math.acos(max(-1.0, min(1.0, d.xmat[root_id].reshape(3, 3)[2, 2]))))
    cz = (corners @ d.xmat[root_id].reshape(3, 3).T)[:, 2]
    LIFT[K_end] = float(cz.max() - cz.min())
    t, Q, TILT, LIFT = t[:K_end + 1], Q[:K_end + 1], TILT[:K_end + 1], LIFT[:K_end + 1]
    COP, ZMP, FZ, FAIL = COP[:K_end], ZMP[:K_end], FZ[:K_end], FAIL[:K_end]
    tipped = bool(np.nanmax(TILT) > TIP_DEG)
    rolled = bool(np.nanmax(LIFT) > LIFT_TOL)
    err = float(np.abs(Q[-1] - qr).max())
    quiet = np.isfinite(COP).all(axis=1) & (t[:-1] < (min(ps.t for ps in pushes) if pushes else t[-1] + 1))
    run = SpatialMujocoRun(t=t, q=Q, tilt_deg=TILT, cop=COP, zmp=ZMP, fz=FZ, model_check=worst, lift=LIFT)
    run.summary = {
        "robot": build.robot, "law": str(cp.law), "engine": "mujoco", "tipped": tipped,
        "tip_at": float(t[int(np.argmax(TILT > TIP_DEG))]) if tipped else None,
        "rolled": rolled, "rolled_at": float(t[int(np.argmax(LIFT > LIFT_TOL))]) if rolled else None,
        "max_lift_mm": float(np.nanmax(LIFT) * 1e3),
        "max_tilt_deg": float(np.nanmax(TILT)),
        "recovered": (not rolled) and below_at is None and K_end == N and err < RECOVERY_TOL,
        "min_body_z": min_z if math.isfinite(min_z) else None, "below_ground_at": below_at,
        "predicted_failure_at": float(t[int(np.argmax(FAIL > 0.5))]) if np.any(FAIL > 0.5) else None,
        "final_posture_error": err, "model_check": worst,
        "cop_vs_zmp_before_push_mm": float(np.abs(COP[quiet] - ZMP[quiet]).max() * 1e3) if quiet.any() else None,
        "wall_s": time.perf_counter() - t0, "steps": int(K_end),
    }
    return run
