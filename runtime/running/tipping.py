"""Whether a welded foot whose centre of pressure left it would really have tipped: the pivot.

zmpguard's own plant welds the stance foot to the ground. Where the zero-moment point it needs lies
a distance ``d`` (m) beyond an edge ``e`` of the real foot under the vertical load ``f_z`` (N), the weld
carries a moment ``m = f_z d`` (N m) about ``e`` that unilateral contact cannot carry: a foot that is
free to lift would start to pivot about ``e``. At that state and with the same motor torques its pitch
about the edge obeys ``I_A theta'' = m``, with ``I_A`` the articulated inertia of the whole robot at the
pivot (the joints free, their torques given; :func:`pivot_inertia`: the pivot model's mass matrix
``[[I_ee, a^T], [a, M]]`` gives ``I_A = I_ee - a^T M^-1 a``; tested against MuJoCo's joint-space inertia
of the free foot). On humanoid8 in its leaning posture ``I_A`` is 2.9 kg m^2 about the toe and 0.23 about
the heel (the ankle sits 7 cm from the heel: a pivot there hardly moves the rest of the robot); the
articulated-body recursion only adds positive semi-definite terms to the foot link's own inertia about
the edge (:func:`edge_inertias`, 0.050 and 0.044), a lower bound. With the moment about the edge taken
from the welded run, signed (``f_z`` times the ZMP's distance beyond the edge, negative while it is
inside: then the contact presses the lifted end back down), the pivot angle of

    I_A(q_k) theta'' = m(t)   while theta > 0 or m > 0,   theta = theta' = 0 otherwise (the end lands),

integrated by semi-implicit Euler at the control step (a moment held over the step: the ZMP of a sample
is that at the step's start, and right after a push it is the largest of the step, the torques moving
it back inside during the step) is the foot's pivot to first order in ``theta`` (the welded run's moments
along the welded motion), the held moment and the Euler step each overestimating it. The lifted end rises
by at most ``L theta`` (``L`` heel to toe).

**The verdict** (:func:`pivot_lift`, :func:`tips_at`): the foot tips when the lift of its far end reaches
:data:`FLAT_LIFT` (0.5 mm), the tolerance within which the MuJoCo validation counts a sole as flat on the
floor. Below it the welded run stays the physical one to first order (a pitch under ``FLAT_LIFT / L``,
1.7 mrad on humanoid8's 0.3 m foot).

Why not "any sample off the foot": a push is a velocity jump and the motor torques are continuous, so
at the sample right after a hard push the vertical load drops with the ankle torque unchanged and the
ZMP the weld needs can pass the toe for that one sample (2.8 mm at 577 N for humanoid8's leaning push of
78 N s: 1.6e-3 N m s beyond the toe). No foot tips on that, and MuJoCo's free foot does not. A sustained
excursion is still a tip: on the Monte-Carlo pushes the pivot's tip times fall within about 10 ms of
MuJoCo's.

Why not "skip the push sample": that sample is not the impulse (the jump is instantaneous and lies
between the samples); it is the state right after it, with a finite ground reaction, as physical as any
other. Judging it by what it does to the foot, like every other sample, needs no exception.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

__all__ = ["FLAT_LIFT", "edge_inertias", "pivot_lift", "tips_at", "pivot_inertia", "articulated_inertias", "link_frames"]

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


def _pivot(moment: np.ndarray, inertia: Callable[[int], float], dt: float) -> np.ndarray:
    """The pivot angle (rad) after each step under the signed moment per step (N m); ``inertia(k)`` the
    pivot's inertia (kg m^2) at step ``k``."""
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
            w += mk / inertia(k) * dt
            a += w * dt
            if a <= 0.0:  # the lifted end is back on the ground (and stays: a plastic landing)
                a = w = 0.0
        th[k] = a
    return th


Inertias = "tuple[float | Callable[[int], float], float | Callable[[int], float]]"


def _as_fn(i: Any) -> Callable[[int], float]:
    return i if callable(i) else (lambda k, v=float(i): v)


def pivot_lift(zmp: np.ndarray, fz: np.ndarray, heel: float, toe: float, dt: float, inertias: Inertias,
               judged: np.ndarray | None = None) -> np.ndarray:
    """(N,) the pivot's lift (m) of the foot's far end after each step (module docstring): the heel's
    when the foot pivots about its toe, the toe's about the heel, whichever is larger. ``zmp`` (m, foot
    frame) and ``fz`` (N) per step of the welded run; ``inertias`` ``(I_heel, I_toe)`` (kg m^2), each a
    number or a function of the step (:func:`articulated_inertias`); ``judged`` (N,) bool marks the steps
    on which the foot is alone on the ground (default all; elsewhere the pivot is reset: another verdict
    holds the foot)."""
    zmp, fz = np.asarray(zmp, float), np.asarray(fz, float)
    L = toe - heel
    i_heel, i_toe = (_as_fn(i) for i in inertias)
    load = np.maximum(fz, 0.0)  # a foot without load lifts off: that is its own verdict
    lift = np.zeros(len(zmp))
    mask = np.ones(len(zmp), bool) if judged is None else np.asarray(judged, bool)
    # runs of judged steps, each from a flat foot
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        z, f = zmp[a:b], load[a:b]
        th = np.maximum(_pivot(f * (z - toe), lambda k, a=a: i_toe(a + k), dt),
                        _pivot(f * (heel - z), lambda k, a=a: i_heel(a + k), dt))
        lift[a:b] = L * th
    return lift


def tips_at(t: np.ndarray, zmp: np.ndarray, fz: np.ndarray, heel: float, toe: float, dt: float,
            inertias: Inertias, judged: np.ndarray | None = None) -> tuple[float | None, float]:
    """``(t_tip, max_lift)``: the first time (s, of ``t`` per step) the lift of :func:`pivot_lift`
    reaches :data:`FLAT_LIFT` (None: never) and the largest lift (m)."""
    lift = pivot_lift(zmp, fz, heel, toe, dt, inertias, judged)
    idx = np.flatnonzero(lift >= FLAT_LIFT)
    return (float(t[idx[0]]) if idx.size else None), float(np.max(lift)) if lift.size else 0.0


def articulated_inertias(build: Any, q: np.ndarray, heel: float, toe: float) -> Inertias:
    """``(I_heel, I_toe)`` as functions of the step ``k``: :func:`pivot_inertia` about each edge at the
    joint angles ``q[k]`` (rows per step of a run), evaluated only where the foot pivots."""
    q = np.asarray(q, float)
    return (lambda k: pivot_inertia(build, q[k], heel)), (lambda k: pivot_inertia(build, q[k], toe))


def link_frames(description: dict[str, Any], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(theta, com)``: each link's pitch (rad) and CoM (m, world (x, z)) at the joint angles ``q`` of
    a planar description (the welded foot, link 0, at the origin), by the description's own kinematics:
    a child's frame at its joint ``origin`` in the parent's, turned by ``pitch + axis q``; a point ``v``
    of a frame turned by ``th`` lies at ``(c v_x + s v_z, -s v_x + c v_z)`` (about +y)."""
    links = description["links"]
    index = {lk["name"]: i for i, lk in enumerate(links)}
    th = np.zeros(len(links))
    org = np.zeros((len(links), 2))
    com = np.zeros((len(links), 2))

    def rot(t: float, v: Any) -> np.ndarray:
        c, s = math.cos(t), math.sin(t)
        return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]])

    for i, lk in enumerate(links):
        if lk.get("parent") is not None:
            p, j = index[lk["parent"]], lk["joint"]
            axis = -1.0 if str(j.get("axis", "y")).strip().startswith("-") else 1.0
            org[i] = org[p] + rot(th[p], j["origin"])
            th[i] = th[p] + float(j.get("pitch", 0.0)) + axis * float(q[i - 1])
        com[i] = org[i] + rot(th[i], lk["com"])
    return th, com


def pivot_inertia(build: Any, q: np.ndarray, edge: float) -> float:
    """``I_A`` (kg m^2): the articulated inertia of the whole robot about the foot's edge at ``(edge, 0)``
    (m, foot frame) at the joint angles ``q``, the joints free with their torques given: the pivot model
    (the welded model with a revolute joint at the edge below the foot) has the mass matrix
    ``[[I_ee, a^T], [a, M]]`` with ``I_ee`` the composite inertia about the edge and ``a = dL_e/dq'``
    (the angular momentum about the edge per joint rate) = the derivative of the ground's moment about the
    edge by ``q''`` (the ground wrench is linear in ``q''``: read off exactly at unit accelerations), so
    ``I_A = I_ee - a^T M^-1 a``."""
    desc = build.description
    q = np.asarray(q, float)
    n = len(q)
    _, com = link_frames(desc, q)
    m = np.array([float(lk["mass"]) for lk in desc["links"]])
    ic = np.array([float(lk["inertia"]) for lk in desc["links"]])
    i_ee = float(np.sum(ic + m * ((com[:, 0] - edge) ** 2 + com[:, 1] ** 2)))
    gw = build.function("ground_wrench")
    z = np.zeros(n)
    w0 = np.asarray(gw(q, z, z), float).ravel()
    # the moment about (edge, 0) of the wrench (N about the foot origin, F_x, F_z): N + edge F_z
    a = np.array([(lambda w: (w[0] + edge * w[2]) - (w0[0] + edge * w0[2]))(np.asarray(gw(q, z, e), float).ravel())
                  for e in np.eye(n)])
    M = np.asarray(build.function("mass_matrix")(q), float)
    return i_ee - float(a @ np.linalg.solve(M, a))
