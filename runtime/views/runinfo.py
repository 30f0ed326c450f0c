"""What a saved run says about itself: the robot, its real support, from when the
welded-foot model stops being physical, why a run did or did not recover, and
which constraints were active when.

Everything here reads a :class:`~zmpguard.runtime.simulate.SimulationResult`
(fresh or loaded from its ``.npz``) and nothing else, so a report or an
animation can be made from a saved file without the build. A MuJoCo run
(:class:`~zmpguard.runtime.mujoco_result.MujocoResult`, free foot on real
contact) is judged by its validate summary: whether and when the real foot
tipped was measured there, and is never decided again here.

:func:`load_any` reads a saved run of any kind (simulate, validate, a 3-D run).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from zmpguard.runtime.running.simulate import GROUND_TOL, RECOVERY_TOL, ZMP_TOL, SimulationResult

__all__ = ["RobotInfo", "robot_info", "real_support", "NotPhysical", "not_physical_from", "verdict", "notes",
           "active_constraints", "is_mujoco", "contact_facts", "load_any"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotInfo:
    """The robot a run was made with.

    ``mass`` is the sum of the link masses (kg) and ``support`` the stance
    foot's real contact interval ``(heel, toe)`` (m, world x), or None when the
    result does not carry its description. ``joints`` holds, per joint,
    ``(name, lower limit, upper limit, K)`` (rad, rad, 1/s); limits and K are
    None when unknown.
    """

    name: str
    mass: float | None
    joints: tuple[tuple[str, float | None, float | None, float | None], ...]
    support: tuple[float, float] | None
    links: int | None
    text: str = ""


def robot_info(res: SimulationResult) -> RobotInfo:
    """The robot of ``res`` from the description saved with it (older results
    carry only the joint names)."""
    desc = res.description or {}
    links = desc.get("links") or []
    name = str(desc.get("name") or res.provenance.get("robot") or res.scenario.robot)
    if links:
        mass = float(sum(float(lk.get("mass", 0.0)) for lk in links))
        joints = tuple((str(lk["joint"]["name"]), float(lk["joint"]["limits"][0]), float(lk["joint"]["limits"][1]),
                        float(lk["joint"].get("K", np.nan))) for lk in links[1:])
    else:
        mass = None
        joints = tuple((j, None, None, None) for j in res.joint_names)
    return RobotInfo(name=name, mass=mass, joints=joints, support=real_support(res),
                     links=len(links) or None, text=str(desc.get("description") or ""))


def real_support(res: SimulationResult) -> tuple[float, float] | None:
    """The stance foot's contact interval ``(heel, toe)`` (m, world x).

    From the robot description saved with the run; for an older result
    without it, from the stored ``heel`` and ``toe`` points (the stance foot is
    the world frame, so they do not move). Never the controller's ZMP bounds,
    which may sit inside the foot. None when neither is known.
    """
    sup = (res.description or {}).get("support")
    if sup is not None and len(sup) == 2:
        return float(sup[0]), float(sup[1])
    if "heel" in res.point_names and "toe" in res.point_names:
        ok = np.flatnonzero(np.all(np.isfinite(res.points[:, 0, :]), axis=1))
        if ok.size:
            x = res.points[ok[0], 0]
            return float(x[res.point_names.index("heel")]), float(x[res.point_names.index("toe")])
    return None


@dataclass(frozen=True)
class NotPhysical:
    """From ``t`` (s) the welded-foot model no longer describes a real robot:
    the foot would tip (the ZMP left the real support) or lift (``f_z <= 0``)."""

    t: float
    reason: str
    short: str = ""  # "foot would tip" / "foot would lift"
    #: why a picture greys the run from ``t`` (two short lines)
    grey_note: str = "the welded-foot model\nno longer holds from here"


def is_mujoco(res: SimulationResult) -> bool:
    """Whether ``res`` is a MuJoCo run (free foot on real contact)."""
    return getattr(res, "engine", "") == "mujoco"


def _mujoco_tip(res: SimulationResult) -> NotPhysical | None:
    """The validate verdict's tip: its ``tipped_at``, the end the foot rocked onto (the lower one)."""
    t_tip = (res.summary or {}).get("tipped_at")
    if t_tip is None:
        return None
    deg = (getattr(res, "validation", None) or {}).get("tip_pitch_deg")
    k = int(np.clip(np.rint(float(t_tip) / res.scenario.dt), 0, len(res.t) - 1))
    side = "heel" if res.heel_z[k] < res.toe_z[k] else "toe"
    beyond = f" beyond {deg:g} deg" if deg is not None else ""
    return NotPhysical(float(t_tip), f"the real foot tipped over the {side} (pitch{beyond}, MuJoCo)",
                       f"the foot tipped over the {side}", grey_note=f"pitch{beyond}\non real contact")


def not_physical_from(res: SimulationResult) -> NotPhysical | None:
    """When the real foot would tip or lift in ``res``, or None if it never would.

    The tip time is the summary's ``foot_tips_at`` when the summary says it was
    judged against the real support (its ``support`` is the description's
    ``[heel, toe]``); otherwise it is computed here as the first step whose ZMP
    is more than ``ZMP_TOL`` outside ``[heel, toe]``. A lift is the first step
    with ``f_z <= 0``. The earlier of the two counts. Without a known support
    only the lift is checked (and a warning is logged).
    """
    if is_mujoco(res):
        return _mujoco_tip(res)
    support = real_support(res)
    t_steps = res.t[:len(res.zmp)]
    events: list[NotPhysical] = []
    if support is None:
        log.warning("the result carries no robot description or heel/toe points: cannot tell when its foot "
                    "would tip; rerun zmpguard simulate --out to save one")
    else:
        heel, toe = support
        s = res.summary or {}
        judged_on_support = ("foot_tips_at" in s and s.get("support") is not None
                             and np.allclose(np.asarray(s["support"], float), support, atol=1e-12, rtol=0))
        if judged_on_support:
            t_tip = s["foot_tips_at"]
        else:
            out = np.flatnonzero((res.zmp > toe + ZMP_TOL) | (res.zmp < heel - ZMP_TOL))
            t_tip = float(t_steps[out[0]]) if out.size else None
        if t_tip is not None:
            k = min(int(round(t_tip / res.scenario.dt)), len(res.zmp) - 1)
            side = "heel" if res.zmp[k] < 0.5 * (heel + toe) else "toe"
            events.append(NotPhysical(float(t_tip), f"the ZMP left the foot over the {side}: the foot would tip",
                                      f"the foot would tip over the {side}"))
    lift = np.flatnonzero(res.fz <= 0)
    if lift.size:
        events.append(NotPhysical(float(t_steps[lift[0]]), "the vertical ground force reached zero: the foot would lift",
                                  "the foot would lift"))
    return min(events, key=lambda e: e.t) if events else None


#: words in a summary's own ``failure`` text -> the kind of check it reports
_FAILURE_KINDS = {"tip": "tip", "lift": "lift", "diverged": "diverged", "final posture": "final",
                  "below the ground": "ground", "pi": "pi"}


def verdict(res: SimulationResult) -> tuple[str, list[str]]:
    """``("recovered" | "not recovered", reasons)`` from the run's summary fields.

    The summary's own ``failure`` (the first reason it found) comes first, when it
    states one. For a run that did not recover, the others are the further checks
    of the summary that failed (those of another kind than the stated failure);
    for one that did, the margins by which they passed.
    """
    s = res.summary or {}
    ok = bool(s.get("recovered"))
    if is_mujoco(res):
        stated = [str(s["failure"])] if s.get("failure") else []
        facts = [f for f in contact_facts(res) if not any(f.split(" (")[0] in x for x in stated)]
        return ("recovered" if ok else "not recovered"), stated + facts
    stated = [str(s[k]) for k in ("failure", "failure_reason", "reason") if s.get(k)]
    covered = {kind for text in stated for word, kind in _FAILURE_KINDS.items() if word in text}
    failed: list[tuple[str, str]] = []
    passed: list[str] = []
    np_ = not_physical_from(res)
    support = real_support(res)
    if np_ is not None:
        failed.append(("tip" if "tip" in np_.short else "lift", f"at t = {np_.t:.3f} s {np_.reason}"))
    elif support is not None:
        passed.append(f"the ZMP stayed on the foot [{support[0]:g}, {support[1]:g}] m "
                      f"(from {s.get('zmp_min', np.nan):.3g} to {s.get('zmp_max', np.nan):.3g} m)")
    if s.get("diverged"):
        failed.append(("diverged", f"the state became non-finite at t = {s.get('diverged_at') or float('nan'):.3f} s"))
    fe = s.get("final_error")
    if fe is not None:
        text = f"final posture error {fe:.2g} rad ({'<' if fe < RECOVERY_TOL else '>='} {RECOVERY_TOL:g} rad)"
        if fe < RECOVERY_TOL:
            passed.append(text)
        else:
            failed.append(("final", text))
    mz = s.get("min_body_z")
    if mz is not None and mz <= -GROUND_TOL:
        failed.append(("ground", f"a body point went {-mz * 1e3:.1f} mm below the ground"))
    if s.get("joints_within_pi") is False:
        failed.append(("pi", "a joint turned beyond +-pi"))
    if s.get("min_vertical_force") is not None and np_ is None:
        passed.append(f"the foot stayed loaded (min f_z {s['min_vertical_force']:.0f} N)")
    reasons = stated + [text for kind, text in failed if kind not in covered]
    if ok:
        reasons = stated + passed
    elif not reasons:
        reasons = ["the summary says it did not recover"]
    seen: set[str] = set()
    return ("recovered" if ok else "not recovered"), [r for r in reasons if not (r in seen or seen.add(r))]


def contact_facts(res: SimulationResult) -> list[str]:
    """What a MuJoCo run's summary measured of the real contact, as sentences: the
    foot's largest pitch, the lift of heel and toe, the largest ``|CoP - ZMP|`` in full
    contact, the slip and the final posture error (empty for a welded-foot run)."""
    if not is_mujoco(res):
        return []
    s, v = res.summary or {}, getattr(res, "validation", None) or {}
    out = []

    def num(key: str) -> float | None:
        x = s.get(key)
        return None if x is None or not np.isfinite(float(x)) else float(x)

    pitch, tip = num("max_pitch_deg"), v.get("tip_pitch_deg")
    if pitch is not None:
        out.append(f"largest foot pitch {pitch:.3g} deg" + (f" (the foot counts as tipped beyond {tip:g} deg)" if tip else ""))
    heel, toe = num("max_heel_lift_mm"), num("max_toe_lift_mm")
    if heel is not None and toe is not None:
        flat = v.get("flat_lift_mm")
        out.append(f"largest lift above the floor: heel {heel:.3g} mm, toe {toe:.3g} mm"
                   + (f" (flat: both below {flat:g} mm)" if flat else ""))
    window = v.get("post_push_window_s")
    during = f", outside {window * 1e3:g} ms after each push" if window else ""
    d = num("cop_vs_zmp_mm")
    if d is not None:
        out.append(f"largest |CoP - ZMP| {d:.3g} mm while heel and toe both carry load{during}")
    elif "cop_vs_zmp_mm" in s:
        out.append(f"the sole was never in full contact{during}: CoP and ZMP not compared")
    slip = num("slip_mm")
    if slip is not None:
        out.append(f"heel slip {slip:.3g} mm")
    fe = num("final_error")
    if fe is not None:
        out.append(f"final posture error {fe:.2g} rad ({'<' if fe < RECOVERY_TOL else '>='} {RECOVERY_TOL:g} rad)")
    if s.get("fallen_at") is not None:
        out.append(f"the run stopped at t = {float(s['fallen_at']):.3f} s: the foot pitched past the fall limit")
    return out


def notes(res: SimulationResult) -> list[str]:
    """What the summary warns about without it deciding recovery: its ``warnings``,
    or, for an older summary without them, the joints that left their limits."""
    if is_mujoco(res):
        return [str(w) for w in (getattr(res, "validation", None) or {}).get("warnings", [])]
    s = res.summary or {}
    if "warnings" in s:
        return [str(w) for w in s["warnings"]]
    if s.get("joints_outside_limits"):
        return ["joints outside their limits (the welded model has no stops): "
                + ", ".join(map(str, s["joints_outside_limits"]))]
    return []


def active_constraints(res: SimulationResult) -> list[tuple[str, np.ndarray]]:
    """Which constraints were active at each controller step: ``[(label, bool
    array of len(res.zmp)), ...]``.

    The ZMP bounds come from the controller mode (always there); further
    constraints come from a result that records them (an ``active`` mapping of
    label -> per-step flags), when it has any.
    """
    y_l, y_u = res.scenario.bounds
    rows = [(f"ZMP at the lower bound {y_l:g} m", res.mode < 0), (f"ZMP at the upper bound {y_u:g} m", res.mode > 0)]
    if np.any(res.singular):
        rows.append(("singular (nominal fallback)", np.asarray(res.singular, bool)))
    extra: Any = getattr(res, "active", None)
    if isinstance(extra, dict):
        for label, flags in extra.items():
            flags = np.asarray(flags).astype(bool).ravel()
            if flags.size == res.zmp.size:
                rows.append((str(label), flags))
    return rows


def load_any(path: "str | Path") -> Any:
    """A saved run of either model kind, told apart by its keys (:func:`zmpguard.runtime.kinds.kind_of`):
    planar, ``zmpguard simulate --out`` (a :class:`~zmpguard.runtime.simulate.SimulationResult`, or for a
    scenario with a ``backup:`` block a :class:`~zmpguard.runtime.running.backup.BackupResult`)
    or ``zmpguard validate --out`` (a :class:`~zmpguard.runtime.mujoco_result.MujocoResult`);
    3-D, ``zmpguard simulate --out`` (a
    :class:`~zmpguard.runtime.running.simulate_spatial.SpatialResult`), ``zmpguard validate
    --out`` (a :class:`~zmpguard.runtime.contact.validate_spatial.SpatialMujocoRun`) or an
    older or partial 3-D file (a :class:`~zmpguard.runtime.polygon_run.PolygonRun`)."""
    from zmpguard.runtime.contact.mujoco_result import ENGINE, load_mujoco_result
    from zmpguard.runtime.errors import SimulationError
    from zmpguard.runtime.kinds import SPATIAL, kind_of
    from zmpguard.runtime.running.simulate import load_result
    from zmpguard.runtime.views.polygon_run import load_polygon_run

    from zmpguard.runtime.inputs import NpzField, npz_members, read_npz

    fix = "give a .npz written by zmpguard simulate or validate --out"
    files = npz_members(path, SimulationError, fix)
    if kind_of(dict.fromkeys(files)) == SPATIAL:  # the arrays' names decide
        from zmpguard.runtime.contact.validate_spatial import is_spatial_mujoco_npz, load_spatial_mujoco
        from zmpguard.runtime.running.simulate_spatial import is_spatial_npz, load_spatial_result

        if is_spatial_mujoco_npz(files):
            return load_spatial_mujoco(path)
        return load_spatial_result(path) if is_spatial_npz(files) else load_polygon_run(path)
    from zmpguard.runtime.running.backup import is_backup_npz, load_backup_result

    if is_backup_npz(files):  # a run with the stepping backup (zmpguard.runtime.running.backup)
        from zmpguard.runtime.contact.validate_backup import is_mujoco_backup_npz, load_mujoco_backup_result

        # ... on MuJoCo (zmpguard validate --out), or on the own plant (zmpguard simulate --out)
        return load_mujoco_backup_result(path) if is_mujoco_backup_npz(path) else load_backup_result(path)
    engine = str(read_npz(path, {"engine": NpzField("U", ())}, SimulationError, fix=fix).get("engine", ""))
    if engine == ENGINE or {"cop", "foot"} <= files:
        return load_mujoco_result(path)
    return load_result(path)
