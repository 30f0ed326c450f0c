"""A balanced start posture and a commented scenario template for a spatial (3-D) robot.

``zmpguard scenario init ROBOT3D -o S.yaml [--com-x X --com-y Y]`` writes the text of
:func:`spatial_scenario_template`: the 3-D scenario layout with every key's unit and
meaning, a push at the robot's highest named point, and the posture of
:func:`find_spatial_posture`:

    minimise  |q - q0|^2
    such that c_xy(q) = target                        (the CoM over the chosen point)
              z_p(q) >= clearance  for every body point (the body clear of the ground)
              lower + m <= q <= upper - m              (inside the limits, margin m)

where ``q0`` is the zero posture moved inside the limits, ``c`` the whole-body CoM and
``z_p`` the height of each named point off the stance sole (the sole's own points excepted).
Solved by SLSQP with the exact derivatives of :func:`com_and_jacobian` and
:func:`points_and_jacobians`; the kinematics are NumPy (URDF joints: the child frame is the
parent's moved by ``origin``, turned by ``rpy``, then by q about ``axis``), so no CasADi is
needed; tests check them against the symbolic model and its AD Jacobians. A target outside
the support polygon, or one the solver cannot reach within the limits with the body clear,
is refused in one line (:class:`~zmpguard.runtime.errors.ScenarioError`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.spatial import polygon_centroid, polygon_edges

if TYPE_CHECKING:  # pragma: no cover
    from zmpguard.codegen.spatial_description import SpatialDescription

__all__ = ["spatial_frames", "com_and_jacobian", "points_and_jacobians", "body_points", "find_spatial_posture",
           "spatial_scenario_template", "LIMIT_MARGIN", "CLEARANCE"]

#: a posture keeps every joint this far inside its limits (rad; at most a quarter of the range)
LIMIT_MARGIN = 0.05
#: every body point but the stance sole's own stays this high above the ground (m)
CLEARANCE = 0.03
#: the CoM target must lie this far inside every support edge (m)
_INSIDE = 1e-3


def _axis_rotation(axis: Sequence[float], a: float) -> np.ndarray:
    """Rodrigues: the rotation by ``a`` rad about the unit ``axis``."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)


def spatial_frames(desc: "SpatialDescription", q: Sequence[float]) -> tuple[list, list, list, list]:
    """Per link: its rotation ``R`` and origin ``p`` in the sole (world) frame, its joint's
    world axis ``w`` (None for the root) and its ancestors' link indices with itself
    (``chain``: the joints whose motion moves it)."""
    q = np.asarray(q, dtype=float).ravel()
    index = {lk.name: i for i, lk in enumerate(desc.links)}
    R, p, w, chain = [np.eye(3)], [np.zeros(3)], [None], [[]]
    from zmpguard.codegen.spatial_description import rpy_matrix

    for i, lk in enumerate(desc.links[1:], start=1):
        j, par = lk.joint, index[lk.parent]
        Rj = R[par] @ rpy_matrix(j.rpy)
        axis = np.asarray(j.axis, dtype=float) / np.linalg.norm(j.axis)
        R.append(Rj @ _axis_rotation(axis, q[i - 1]))
        p.append(p[par] + R[par] @ np.asarray(j.origin, dtype=float))
        w.append(Rj @ axis)
        chain.append(chain[par] + [i])
    return R, p, w, chain


def _point_jacobian(x: np.ndarray, link: int, p: list, w: list, chain: list, n: int) -> np.ndarray:
    """d x / d q (3 x n) of a point x fixed to ``link``: ``w_j x (x - o_j)`` for each joint j moving it."""
    J = np.zeros((3, n))
    for i in chain[link]:
        J[:, i - 1] = np.cross(w[i], x - p[i])
    return J


def com_and_jacobian(desc: "SpatialDescription", q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The whole-body CoM (3,) in the sole frame (m) and its Jacobian (3 x n, m/rad)."""
    R, p, w, chain = spatial_frames(desc, q)
    n = len(desc.links) - 1
    M = sum(lk.mass for lk in desc.links)
    c, J = np.zeros(3), np.zeros((3, n))
    for i, lk in enumerate(desc.links):
        x = p[i] + R[i] @ np.asarray(lk.com, dtype=float)
        c += lk.mass * x
        J += lk.mass * _point_jacobian(x, i, p, w, chain, n)
    return c / M, J / M


def body_points(desc: "SpatialDescription") -> list[tuple[int, str]]:
    """(link, name) of every named point that must stay off the ground: all but the stance
    sole's own."""
    return [(i, name) for i, lk in enumerate(desc.links) if i > 0 for name in lk.points]


def points_and_jacobians(desc: "SpatialDescription", q: Sequence[float],
                         which: Sequence[tuple[int, str]]) -> tuple[np.ndarray, np.ndarray]:
    """Positions (P, 3) of the named points ``which`` (link, name) and their Jacobians (P, 3, n)."""
    R, p, w, chain = spatial_frames(desc, q)
    n = len(desc.links) - 1
    X = np.zeros((len(which), 3))
    J = np.zeros((len(which), 3, n))
    for k, (i, name) in enumerate(which):
        X[k] = p[i] + R[i] @ np.asarray(desc.links[i].points[name], dtype=float)
        J[k] = _point_jacobian(X[k], i, p, w, chain, n)
    return X, J


def _inner_limits(desc: "SpatialDescription", margin: float) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([lk.joint.lower for lk in desc.links[1:]], dtype=float)
    hi = np.array([lk.joint.upper for lk in desc.links[1:]], dtype=float)
    m = np.minimum(margin, 0.25 * (hi - lo))
    return lo + m, hi - m


def find_spatial_posture(desc: "SpatialDescription", com_xy: Sequence[float] | None = None,
                         margin: float = LIMIT_MARGIN, clearance: float = CLEARANCE) -> np.ndarray:
    """A posture (rad, joint order) with the CoM over ``com_xy`` (m, sole frame; default the
    support polygon's centroid), every body point at least ``clearance`` m above the ground
    and every joint ``margin`` rad inside its limits, nearest the zero posture (see the module
    doc).

    Raises:
        ScenarioError: the target lies outside the support polygon, or no such posture was found.
    """
    from scipy.optimize import minimize

    V = np.asarray(desc.support, dtype=float)
    target = polygon_centroid(V) if com_xy is None else np.asarray(com_xy, dtype=float).ravel()
    E, d = polygon_edges(V, _INSIDE)
    if target.shape != (2,) or not np.all(np.isfinite(target)):
        raise ScenarioError(f"expected the CoM target as x, y (m), found {com_xy!r}", "com")
    if np.any(E @ target > d):
        raise ScenarioError(f"({target[0]:g}, {target[1]:g}) m is outside the support polygon (x "
                            f"{V[:, 0].min():g}..{V[:, 0].max():g}, y {V[:, 1].min():g}..{V[:, 1].max():g} m); "
                            "choose a point inside it", "com")
    n = len(desc.links) - 1
    if n == 0:
        raise ScenarioError(f"robot {desc.name!r} has no joints: nothing to balance", "robot")
    lo, hi = _inner_limits(desc, margin)
    q0 = np.clip(np.zeros(n), lo, hi)
    which = body_points(desc)
    last: dict[str, Any] = {}

    def at(q: np.ndarray) -> tuple:
        """CoM, its Jacobian, the body points' heights and theirs at q (the solver asks each twice)."""
        if last.get("q") is None or not np.array_equal(last["q"], q):
            c, Jc = com_and_jacobian(desc, q)
            X, JX = points_and_jacobians(desc, q, which)
            last.update(q=np.array(q, copy=True), v=(c, Jc, X[:, 2], JX[:, 2, :]))
        return last["v"]

    def com_gap(q: np.ndarray) -> np.ndarray:
        return at(q)[0][:2] - target

    def com_jac(q: np.ndarray) -> np.ndarray:
        return at(q)[1][:2]

    def heights(q: np.ndarray) -> np.ndarray:
        return at(q)[2] - clearance if which else np.ones(1)

    def height_jac(q: np.ndarray) -> np.ndarray:
        return at(q)[3] if which else np.zeros((1, n))

    res = minimize(lambda q: float(np.sum((q - q0) ** 2)), q0, jac=lambda q: 2.0 * (q - q0), method="SLSQP",
                   bounds=list(zip(lo, hi)),
                   constraints=[{"type": "eq", "fun": com_gap, "jac": com_jac},
                                {"type": "ineq", "fun": heights, "jac": height_jac}],
                   options={"maxiter": 500, "ftol": 1e-14})
    q = np.clip(res.x, lo, hi)
    gap = float(np.abs(com_gap(q)).max())
    low = float(heights(q).min()) if which else 0.0
    if gap > 1e-6 or low < -1e-6:
        why = (f"the CoM stays {gap * 1e3:.3g} mm from the target" if gap > 1e-6 else
               f"a body point stays {-low * 1e3:.3g} mm below the {clearance:g} m clearance")
        raise ScenarioError(f"no posture of {desc.name} puts the CoM over ({target[0]:g}, {target[1]:g}) m with "
                            f"the body clear of the ground and the joints {margin:g} rad inside their limits ({why}); "
                            "choose a point nearer the polygon's centre, or write the posture yourself", "com")
    return q


def spatial_scenario_template(desc: "SpatialDescription", com_xy: Sequence[float] | None = None,
                              name: str | None = None) -> tuple[str, dict]:
    """The text of a commented 3-D scenario for ``desc`` (the layout of
    ``runtime/scenarios_spatial/*.yaml``) and what it holds (posture, CoM, push)."""
    q = find_spatial_posture(desc, com_xy)
    com = com_and_jacobian(desc, q)[0]
    which = body_points(desc)
    X, _ = points_and_jacobians(desc, q, which)
    top = which[int(np.argmax(X[:, 2]))][1] if which else desc.links[0].name
    mass = sum(lk.mass for lk in desc.links)
    impulse = round(0.1 * mass, 1)  # about 0.1 m/s of the whole body: a push it should recover from
    joints = [lk.joint.name for lk in desc.links[1:]]
    posture = "\n".join(f"  {j}: {q[k]:.6f}" for k, j in enumerate(joints) if abs(q[k]) > 5e-7) or "  {}"
    nm = name or f"{desc.name}_push"
    V = np.asarray(desc.support, dtype=float)
    text = f"""# A 3-D scenario for {desc.name}, written by `zmpguard scenario init` (edit freely).
# The posture holds the CoM over ({com[0]:.4f}, {com[1]:.4f}) m of the sole (support polygon x
# {V[:, 0].min():g}..{V[:, 0].max():g}, y {V[:, 1].min():g}..{V[:, 1].max():g} m), every body point at least {CLEARANCE:g} m off the
# ground, every joint {LIMIT_MARGIN:g} rad inside its limits (the posture nearest zero that does).
name: {nm}
model: spatial                  # a 3-D scenario (planar scenarios have no model: key)
robot: {desc.name}
description: the start posture held, pushed forward at {top}
duration: 3.0                   # s
dt: 0.001                       # s, controller and RK4 step
posture:                        # rad, held from rest; joints left out are 0
{posture}
gains: {{omega: 7.0}}             # rad/s: a triple pole at -omega
controller:
  law: nearest                  # off | nearest | weighted | min-norm | capture
  weights: {{}}                   # weighted: joint -> weight, others 1
  switching: predictive         # predictive | paper
  gamma: 0.0                    # 1/s, recovery gain of the paper's rule
constraints:
  margin: 0.005                 # m: the ZMP is kept this far inside every polygon edge
  enabled: [contact, friction]  # of contact, friction (with the yaw moment), position, velocity, torque, input
  f_min: 10.0                   # N, contact: f_z >= f_min
  mu: 0.8                       # friction pyramid |f_x|, |f_y| <= mu f_z
  mu_yaw: 0.05                  # m: |n_z'| <= mu_yaw f_z about the ZMP
pushes:                         # N s, world (x, y, z); add duration: D (s) for a force pulse
  - {{t: 0.5, point: {top}, impulse: [{impulse:g}, 0.0, 0.0]}}
"""
    return text, {"robot": desc.name, "model": "spatial", "com": [float(com[0]), float(com[1]), float(com[2])],
                  "posture": {j: float(q[k]) for k, j in enumerate(joints)}, "push_point": top,
                  "impulse": impulse}
