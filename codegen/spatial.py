"""Symbolic spatial (3-D) rigid-body model in CasADi SX, rooted at the stance sole.

Built from a :class:`~zmpguard.codegen.spatial_description.SpatialDescription` by
a recursive Newton-Euler pass (RNEA) and a composite-rigid-body pass (CRBA) of
our own, all quantities in world coordinates; every derivative is CasADi AD.

Frames: the world frame is the sole frame (x forward, y left, z up, the ground
z = 0, gravity ``(0, 0, -g)``). Link i has rotation ``R_i`` and origin ``o_i``
(world); joint i turns about the world axis ``z_i = R_parent R0_i a_i``.

Forward pass (angular velocity w, angular acceleration al, origin acceleration
ao, CoM c and its acceleration ac)::

    w_i  = w_p + z_i q'_i
    al_i = al_p + z_i q''_i + w_p x z_i q'_i
    ao_i = ao_p + al_p x r + w_p x (w_p x r),      r = o_i - o_p
    ac_i = ao_i + al_i x d + w_i x (w_i x d),      d = c_i - o_i

Backward pass (the force F_i and moment N_i about o_i that the parent exerts on
link i and its subtree)::

    F_i = m_i (ac_i + g e_z) + sum_children F_j
    N_i = I_i al_i + w_i x I_i w_i + d x m_i (ac_i + g e_z)
          + sum_children (N_j + (o_j - o_i) x F_j)
    tau_i = z_i . N_i

The root's ``(F_0, N_0)`` is the ground wrench that holds the sole still, about
the world origin (a point on the ground). The ZMP is where its horizontal moment
vanishes: ``p = (-N_0y / F_0z, N_0x / F_0z)`` (m, sole frame); the yaw moment
about the ZMP is ``N_0z - p_x F_0y + p_y F_0x``.
"""

from __future__ import annotations

from dataclasses import dataclass
import casadi as ca
import numpy as np

from zmpguard.codegen.model import NamedPoints, linearised_outputs, ltdl_solve, model_functions, require_joints
from zmpguard.codegen.spatial_description import SpatialDescription, rpy_matrix

__all__ = ["SpatialModel", "SpatialKinematics", "build_spatial_model", "spatial_rnea", "spatial_crba"]


def _skew_rot(axis: np.ndarray, q: ca.SX) -> ca.SX:
    """Rodrigues: the rotation by q about the unit (numeric) axis."""
    x, y, z = (float(a) for a in axis)
    K = ca.SX(np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]))
    KK = ca.SX(np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]) @ np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]))
    return ca.SX.eye(3) + ca.sin(q) * K + (1 - ca.cos(q)) * KK


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@dataclass
class SpatialKinematics:
    """Per-link world quantities of one forward pass (lists indexed like ``links``)."""

    R: list  # rotation (3 x 3)
    origin: list  # frame origin (3,)
    axis: list  # joint axis, world (3,) (None at the root)
    omega: list
    alpha: list
    origin_acc: list
    com: list
    com_acc: list
    inertia: list  # world-frame inertia about the CoM (3 x 3)


def _forward(desc: SpatialDescription, q: ca.SX, qd: ca.SX, qdd: ca.SX) -> SpatialKinematics:
    index = {lk.name: i for i, lk in enumerate(desc.links)}
    z3 = ca.SX.zeros(3)
    K = SpatialKinematics([], [], [], [], [], [], [], [], [])
    for i, lk in enumerate(desc.links):
        if lk.parent is None:
            R, o, zax, w, al, ao = ca.SX.eye(3), z3, None, z3, z3, z3
        else:
            p = index[lk.parent]
            j = lk.joint
            assert j is not None
            k = i - 1
            R0 = rpy_matrix(j.rpy)
            a = np.asarray(j.axis, dtype=float)
            Rp = K.R[p]
            R = ca.mtimes(ca.mtimes(Rp, ca.SX(R0)), _skew_rot(a, q[k]))
            r = ca.mtimes(Rp, ca.SX(np.asarray(j.origin, dtype=float)))
            o = K.origin[p] + r
            zax = ca.mtimes(Rp, ca.SX(R0 @ a))
            wp = K.omega[p]
            w = wp + zax * qd[k]
            al = K.alpha[p] + zax * qdd[k] + _cross(wp, zax * qd[k])
            ao = K.origin_acc[p] + _cross(K.alpha[p], r) + _cross(wp, _cross(wp, r))
        d = ca.mtimes(R, ca.SX(np.asarray(lk.com, dtype=float)))
        c = o + d
        ac = ao + _cross(al, d) + _cross(w, _cross(w, d))
        Iw = ca.mtimes(ca.mtimes(R, ca.SX(lk.inertia_matrix)), R.T)
        for lst, v in zip((K.R, K.origin, K.axis, K.omega, K.alpha, K.origin_acc, K.com, K.com_acc, K.inertia),
                          (R, o, zax, w, al, ao, c, ac, Iw)):
            lst.append(v)
    return K


def spatial_rnea(desc: SpatialDescription, q: ca.SX, qd: ca.SX, qdd: ca.SX,
                 gravity: bool = True) -> tuple[ca.SX, ca.SX, SpatialKinematics]:
    """Spatial RNEA with the sole held still: ``(tau (n,), wrench (6,), kinematics)``,
    the wrench ``(f_x, f_y, f_z, n_x, n_y, n_z)`` (N, N m) the ground exerts on the
    sole, the moment about the world origin."""
    kin = _forward(desc, q, qd, qdd)
    g = ca.SX(np.array([0.0, 0.0, desc.gravity if gravity else 0.0]))
    nl = len(desc.links)
    F: list = [None] * nl
    N: list = [None] * nl
    children: dict[int, list[int]] = {i: [] for i in range(nl)}
    index = {lk.name: i for i, lk in enumerate(desc.links)}
    for i, lk in enumerate(desc.links):
        if lk.parent is not None:
            children[index[lk.parent]].append(i)
    for i in reversed(range(nl)):
        lk = desc.links[i]
        fm = lk.mass * (kin.com_acc[i] + g)
        w, Iw = kin.omega[i], kin.inertia[i]
        d = kin.com[i] - kin.origin[i]
        Fi = fm
        Ni = ca.mtimes(Iw, kin.alpha[i]) + _cross(w, ca.mtimes(Iw, w)) + _cross(d, fm)
        for j in children[i]:
            Fi = Fi + F[j]
            Ni = Ni + N[j] + _cross(kin.origin[j] - kin.origin[i], F[j])
        F[i], N[i] = Fi, Ni
    tau = ca.vertcat(*[ca.dot(kin.axis[i], N[i]) for i in range(1, nl)])
    return tau, ca.vertcat(F[0], N[0]), kin


def spatial_crba(desc: SpatialDescription, kin: SpatialKinematics) -> ca.SX:
    """Joint-space inertia matrix by composite rigid bodies (world coordinates).

    For joint j with composite subtree C_j (mass m, first moment h = sum m_k c_k,
    second moment about the world origin ``J_O = sum I_k + m_k (|c_k|^2 E - c_k c_k^T)``),
    a unit acceleration of joint j alone needs the moment, about the origin o_i of
    an ancestor-or-self joint i,

        n_ij = J_j z_j + (o_j - o_i) x (z_j x g_j),   g_j = h - m o_j,

    with ``J_j`` the inertia of C_j about o_j (parallel-axis shift of J_O). Then
    ``M_ij = z_i . n_ij``, and 0 between joints on different branches.
    """
    nl = len(desc.links)
    E = ca.SX.eye(3)
    mass = [ca.SX(lk.mass) for lk in desc.links]
    h = [lk.mass * kin.com[i] for i, lk in enumerate(desc.links)]
    JO = [kin.inertia[i] + lk.mass * (ca.dot(kin.com[i], kin.com[i]) * E - ca.mtimes(kin.com[i], kin.com[i].T))
          for i, lk in enumerate(desc.links)]
    parent = desc.parent_joint_index()
    for i in reversed(range(1, nl)):
        p = parent[i - 1] + 1
        mass[p] = mass[p] + mass[i]
        h[p] = h[p] + h[i]
        JO[p] = JO[p] + JO[i]
    n = nl - 1
    M = ca.SX.zeros(n, n)
    for j in range(n):
        lj = j + 1
        o, z, m, hj = kin.origin[lj], kin.axis[lj], mass[lj], h[lj]
        # J_j z = J_O z - (2 h.o - m |o|^2) z + h (o.z) + o (h.z) - m o (o.z)
        oz = ca.dot(o, z)
        nj = (ca.mtimes(JO[lj], z) - (2 * ca.dot(hj, o) - m * ca.dot(o, o)) * z
              + hj * oz + o * ca.dot(hj, z) - m * o * oz)
        gj = hj - m * o
        zg = _cross(z, gj)
        M[j, j] = ca.dot(z, nj)
        i = parent[j]
        while i >= 0:
            oi = kin.origin[i + 1]
            val = ca.dot(kin.axis[i + 1], nj + _cross(o - oi, zg))
            M[i, j] = val
            M[j, i] = val
            i = parent[i]
    return M


@dataclass
class SpatialModel(NamedPoints):
    """The symbolic spatial model of one robot; attributes are ``casadi.Function``.

    Functions (SI units, world = sole frame):
        mass_matrix(q) -> M (n x n)
        bias(q, qd) -> n (n,): Coriolis, centrifugal and gravity torques, N m
        inverse_dynamics(q, qd, qdd) -> tau (n,)
        forward_dynamics(q, qd, tau) -> qdd (n,), by L^T D L
        ground_wrench(q, qd, qdd) -> (f_x, f_y, f_z, n_x, n_y, n_z), moment about the origin
        zmp(q, qd, qdd) -> (x, y), m
        zmp_gradients(q, qd, qdd) -> (a (n x 2), b (2,)) with p' = a^T u - b
        v_of_u(q, qd, qdd, u) -> v (n,)
        com(q) -> (x, y, z); energy(q, qd) -> (kinetic, potential)
        points(q) -> (3 x P) named points then joint origins
    """

    description: SpatialDescription

    spatial = True

    def _point_expr(self, name: str) -> ca.SX:
        return point_expr(self.description, self.sym["kin"], name)


def point_expr(desc: SpatialDescription, kin: SpatialKinematics, name: str) -> ca.SX:
    """World position (x, y, z) of a named point."""
    link, local = desc.point_owner(name)
    i = desc.links.index(link)
    return kin.origin[i] + ca.mtimes(kin.R[i], ca.SX(np.asarray(local, dtype=float)))


def build_spatial_model(desc: SpatialDescription) -> SpatialModel:
    """Build the symbolic model of a spatial robot."""
    n = desc.n_dof
    require_joints(n)
    q, qd, qdd, u = (ca.SX.sym(nm, n) for nm in ("q", "qd", "qdd", "u"))
    tau_in = ca.SX.sym("tau", n)
    tau, wrench, _ = spatial_rnea(desc, q, qd, qdd)
    zero = ca.SX.zeros(n)
    nb, _, _ = spatial_rnea(desc, q, qd, zero)
    kin = _forward(desc, q, zero, zero)
    M = spatial_crba(desc, kin)
    qdd_fd = ltdl_solve(M, tau_in - nb, desc.parent_joint_index())
    fz = wrench[2]
    p = ca.vertcat(-wrench[4] / fz, wrench[3] / fz)
    a, b, v, K = linearised_outputs(q, qd, qdd, u, p, tau, desc.motor_K)
    mt = desc.total_mass
    com = sum((lk.mass * kin.com[i] for i, lk in enumerate(desc.links)), ca.SX.zeros(3)) / mt
    kinetic = 0.5 * ca.dot(qd, ca.mtimes(M, qd))
    potential = desc.gravity * mt * com[2]
    names = desc.point_names()
    cols = [point_expr(desc, kin, nm) for nm in names] + [kin.origin[i] for i in range(1, len(desc.links))]
    pts = ca.horzcat(*cols)
    return SpatialModel(
        description=desc,
        **model_functions(q, qd, qdd, u, tau_in, M=M, nb=nb, tau=tau, qdd_fd=qdd_fd, wrench=wrench, zmp=p,
                          zmp_name="p", a=a, b=b, v=v, com=com, kinetic=kinetic, potential=potential, pts=pts),
        point_names=names + [f"joint:{jn}" for jn in desc.joint_names],
        sym={"q": q, "qd": qd, "qdd": qdd, "u": u, "tau_in": tau_in, "tau": tau, "M": M, "n": nb,
             "qdd_fd": qdd_fd, "wrench": wrench, "p": p, "points": pts, "a": a, "b": b, "v": v, "K": K, "kin": kin, "com": com},
    )
