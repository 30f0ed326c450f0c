"""Whether a welded foot whose centre of pressure left it would really have tipped: the pivot bound.

zmpguard's own plant welds the stance foot to the ground. Where the zero-moment point it needs lies
a distance ``d`` (m) beyond an edge ``e`` of the real foot under the vertical load ``f_z`` (N), the weld
carries a moment ``m = f_z d`` (N m) about ``e`` that unilateral contact cannot carry: a foot that is
free to lift would start to pivot about ``e``. At that state and with the same motor torques its pitch
about the edge obeys ``I_A theta'' = m``, with ``I_A`` the articulated inertia of the whole robot seen at
the pivot (the joints free, their torques given). The articulated-body recursion adds the children's
articulated inertias (each positive semi-definite) to the root's own, so ``I_A >= I_e``, the foot link's
own inertia about ``e`` (``I_c + m_f |c - e|^2`` from the description). With the moment about the edge
taken from the welded run, signed (``f_z`` times the ZMP's distance beyond the edge, negative while it is
inside: then the contact presses the lifted end back down), the pivot angle of

    I_e theta'' = m(t)   while theta > 0 or m > 0,   theta = theta' = 0 otherwise (the end lands),

integrated by semi-implicit Euler at the control step (a moment held over the step: the ZMP of a sample
is that at the step's start, and right after a push it is the largest of the step, the torques moving
it back inside during the step), is an upper bound to first order on the foot's real pivot: a smaller
inertia, a moment held over the step and the Euler step each overestimate it. The lifted end rises by
at most ``L theta`` (``L`` heel to toe).

**The verdict** (:func:`pivot_lift`, :func:`tips_at`): the foot tips when that bound on the lift of the
far end reaches :data:`FLAT_LIFT` (0.5 mm), the tolerance within which the MuJoCo validation counts a
sole as flat on the floor. Below it the welded run stays the physical one to first order (a pitch under
``FLAT_LIFT / L``, 1.7 mrad on humanoid8's 0.3 m foot).

Why not "any sample off the foot": a push is a velocity jump and the motor torques are continuous, so
at the sample right after a hard push the vertical load drops with the ankle torque unchanged and the
ZMP the weld needs can pass the toe for that one sample (2.8 mm at 577 N for humanoid8's leaning push of
78 N s: 1.6e-3 N m s beyond the toe, a heel lift below 0.02 mm by this bound). No foot tips on that, and
MuJoCo's free foot does not. A sustained excursion is still a tip: 5 mm for 20 ms at 700 N lifts the
heel by millimetres.

Why not "skip the push sample": that sample is not the impulse (the jump is instantaneous and lies
between the samples); it is the state right after it, with a finite ground reaction, as physical as any
other. Judging it by what it does to the foot, like every other sample, needs no exception.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["FLAT_LIFT", "edge_inertias", "pivot_lift", "tips_at"]

#: a sole end within this height of the floor (m) counts as touching it: the MuJoCo validation's
#: flatness tolerance and the pivot bound's tip threshold
FLAT_LIFT = 0.5e-3


def edge_inertias(description: dict[str, Any], heel: float, toe: float) -> tuple[float, float]:
    """``(I_heel, I_toe)`` (kg m^2): the stance foot link's own inertia about its heel and its toe edge
    (the first link of the planar description: ``inertia`` about its CoM ``com``, its ``mass``; the edges
    at ``(heel, 0)`` and ``(toe, 0)`` in the foot frame)."""
    foot = description["links"][0]
    m, (cx, cz), ic = float(foot["mass"]), (float(v) for v in foot["com"]), float(foot["inertia"])
    return ic + m * ((cx - heel) ** 2 + cz ** 2), ic + m * ((cx - toe) ** 2 + cz ** 2)


def _pivot(moment: np.ndarray, inertia: float, dt: float) -> np.ndarray:
    """The bound's pivot angle (rad) after each step under the signed moment per step (N m)."""
    th = np.zeros(len(moment))
    up = np.flatnonzero(~(moment <= 0.0))  # beyond the edge, or NaN
    if not up.size:
        return th  # the foot stays flat throughout: no pivot to integrate
    a = w = 0.0
    for k in range(int(up[0]), len(moment)):
        mk = moment[k]
        if not np.isfinite(mk):  # the run diverged: nothing after it is judged here
            th[k:] = a
            break
        if a > 0.0 or mk > 0.0:
            w += mk / inertia * dt
            a += w * dt
            if a <= 0.0:  # the lifted end is back on the ground (and stays: a plastic landing)
                a = w = 0.0
        th[k] = a
    return th


def pivot_lift(zmp: np.ndarray, fz: np.ndarray, heel: float, toe: float, dt: float, inertias: tuple[float, float],
               judged: np.ndarray | None = None) -> np.ndarray:
    """(N,) the bound (module docstring) on the lift (m) of the foot's far end after each step: the heel's
    when the foot pivots about its toe, the toe's about the heel, whichever is larger. ``zmp`` (m, foot
    frame) and ``fz`` (N) per step of the welded run; ``judged`` (N,) bool marks the steps on which the foot
    is alone on the ground (default all; elsewhere the pivot is reset: another verdict holds the foot)."""
    zmp, fz = np.asarray(zmp, float), np.asarray(fz, float)
    L = toe - heel
    i_heel, i_toe = inertias
    load = np.maximum(fz, 0.0)  # a foot without load lifts off: that is its own verdict
    lift = np.zeros(len(zmp))
    mask = np.ones(len(zmp), bool) if judged is None else np.asarray(judged, bool)
    # runs of judged steps, each from a flat foot
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        z, f = zmp[a:b], load[a:b]
        th = np.maximum(_pivot(f * (z - toe), i_toe, dt), _pivot(f * (heel - z), i_heel, dt))
        lift[a:b] = L * th
    return lift


def tips_at(t: np.ndarray, zmp: np.ndarray, fz: np.ndarray, heel: float, toe: float, dt: float,
            inertias: tuple[float, float], judged: np.ndarray | None = None) -> tuple[float | None, float]:
    """``(t_tip, max_lift)``: the first time (s, of ``t`` per step) the bound of :func:`pivot_lift`
    reaches :data:`FLAT_LIFT` (None: never) and the bound's largest lift (m)."""
    lift = pivot_lift(zmp, fz, heel, toe, dt, inertias, judged)
    idx = np.flatnonzero(lift >= FLAT_LIFT)
    return (float(t[idx[0]]) if idx.size else None), float(np.max(lift)) if lift.size else 0.0
