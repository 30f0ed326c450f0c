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
from typing import Any, Callable
import casadi as ca
import numpy as np

from zmpguard.codegen.model import NamedPoints, linearised_outputs, ltdl_solve, model_functions, require_joints
from zmpguard.codegen.spatial_description import SpatialDescription, rpy_matrix

__all__ = ["SpatialModel", "SpatialKinematics", "build_spatial_model", "spatial_rnea", "spatial_crba", "spatial_aba",
           "spatial_kinetic_energy",
           "spatial_composite", "joint_axis", "transmitting_joints", "AXIS_SNAP"]


#: a joint axis this close to +-x, +-y or +-z (each other component below it) is taken as that axis
AXIS_SNAP = 1e-14


def joint_axis(axis: "tuple[float, float, float] | np.ndarray") -> np.ndarray:
    """A joint's unit axis as the model uses it: exactly +-x, +-y or +-z when it is one of them
    to :data:`AXIS_SNAP` (an importer's re-rooting leaves residues like 4e-18), so that the
    rotation and its products keep their exact zeros; else as given."""
    a = np.asarray(axis, dtype=float)
    for k in range(3):
        if abs(abs(a[k]) - 1.0) < AXIS_SNAP and all(abs(a[c]) < AXIS_SNAP for c in range(3) if c != k):
            out = np.zeros(3)
            out[k] = np.sign(a[k])
            return out
    return a


def _skew_rot(axis: np.ndarray, q: ca.SX) -> ca.SX:
    """The rotation by q about the unit (numeric) axis: Rodrigues, or for an axis along
    +-x, +-y, +-z the plane rotation itself (cos q and +-sin q, exact zeros and one)."""
    x, y, z = (float(a) for a in axis)
    for k in range(3):
        if abs((x, y, z)[k]) == 1.0 and all((x, y, z)[c] == 0.0 for c in range(3) if c != k):
            c, s = ca.cos(q), (x, y, z)[k] * ca.sin(q)
            i, j = (k + 1) % 3, (k + 2) % 3
            R = ca.SX.eye(3)
            R[i, i], R[j, j], R[i, j], R[j, i] = c, c, -s, s
            return R
    K = ca.SX(np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]))
    KK = ca.SX(np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]) @ np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]))
    return ca.SX.eye(3) + ca.sin(q) * K + (1 - ca.cos(q)) * KK


def _rotated_inertia(R: ca.SX, I: np.ndarray) -> ca.SX:
    """``R I R^T`` for a symmetric (numeric) I: the six distinct entries, mirrored."""
    A = ca.mtimes(R, ca.SX(I))
    out = ca.SX.zeros(3, 3)
    for a in range(3):
        for b in range(a, 3):
            out[a, b] = ca.dot(A[a, :].T, R[b, :].T)
            out[b, a] = out[a, b]
    return out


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
            a = joint_axis(j.axis)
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
        Iw = _rotated_inertia(R, lk.inertia_matrix)
        for lst, v in zip((K.R, K.origin, K.axis, K.omega, K.alpha, K.origin_acc, K.com, K.com_acc, K.inertia),
                          (R, o, zax, w, al, ao, c, ac, Iw)):
            lst.append(v)
    return K


def spatial_rnea(desc: SpatialDescription, q: ca.SX, qd: ca.SX, qdd: ca.SX,
                 gravity: bool = True, transmitted: ca.SX | None = None) -> tuple[ca.SX, ca.SX, SpatialKinematics]:
    """Spatial RNEA with the sole held still: ``(tau (n,), wrench (6,), kinematics)``,
    the wrench ``(f_x, f_y, f_z, n_x, n_y, n_z)`` (N, N m) the ground exerts on the
    sole, the moment about the world origin; ``kinematics`` the world-frame forward pass.

    ``transmitted`` (n, N m; optional): the joints of :func:`transmitting_joints` (the sole's joint and
    the second axis of a two-axis ankle) transmit these torques about their axes (the torque the
    actuator really applies) instead of the moment the model's links above need; their other moment
    components and their forces are the model's. The other entries are not used (the planar
    :func:`zmpguard.codegen.model.rnea`'s argument; see :mod:`zmpguard.codegen.estimation`).

    The recursion runs in link frames (:func:`_link_frame_rnea`): each link's rotation to its
    parent depends on its own coordinate alone and its inertia is a constant there, so the
    expression (and its time derivative by AD, which the controller's rates need) is far
    smaller than a world-frame pass, which rotates every inertia tensor into the world."""
    tau, wrench = _link_frame_rnea(desc, q, qd, qdd, gravity, transmitted)
    return tau, wrench, _forward(desc, q, qd, qdd)


def _link_frame_rnea(desc: SpatialDescription, q: ca.SX, qd: ca.SX, qdd: ca.SX,
                     gravity: bool = True, transmitted: ca.SX | None = None) -> tuple[ca.SX, ca.SX]:
    """The RNEA of :func:`spatial_rnea` in link frames (Featherstone's form).

    Link i's frame is its parent's moved by the joint origin ``r_i`` and turned by
    ``E_i = R0_i Rot(a_i, q_i)`` (child to parent axes). Gravity enters as an upward
    acceleration of the sole. Forward, in link i's axes (angular velocity w, angular
    acceleration al, origin acceleration ao)::

        w_i  = E_i^T w_p + a_i q'_i
        al_i = E_i^T al_p + a_i q''_i + (E_i^T w_p) x a_i q'_i
        ao_i = E_i^T (ao_p + al_p x r_i + w_p x (w_p x r_i))

    and with the constant CoM c_i and inertia I_i (about the CoM, link axes)::

        f_i = m_i (ao_i + al_i x c_i + w_i x (w_i x c_i))
        n_i = I_i al_i + w_i x I_i w_i + c_i x f_i

    Backward: ``F_i = f_i + sum_j E_j F_j``, ``N_i = n_i + sum_j (E_j N_j + r_j x E_j F_j)`` over
    the children j, ``tau_i = a_i . N_i``; the sole's frame is the world's, so ``(F_0, N_0)``
    is the ground wrench about the world origin."""
    nl = len(desc.links)
    z3 = ca.SX.zeros(3)
    W: list = [None] * nl
    AL: list = [None] * nl
    AO: list = [None] * nl
    F: list = [None] * nl
    N: list = [None] * nl
    par, E, r, ax = _joint_frames(desc, q)
    for i, lk in enumerate(desc.links):
        if par[i] is None:
            w, al, ao = z3, z3, ca.SX(np.array([0.0, 0.0, desc.gravity if gravity else 0.0]))
        else:
            p, a, k = par[i], ax[i], i - 1
            ET = E[i].T
            wp = ca.mtimes(ET, W[p])
            aq = ca.SX(a) * qd[k]
            w = wp + aq
            al = ca.mtimes(ET, AL[p]) + ca.SX(a) * qdd[k] + _cross(wp, aq)
            ao = ca.mtimes(ET, AO[p] + _cross(AL[p], r[i]) + _cross(W[p], _cross(W[p], r[i])))
        c = ca.SX(np.asarray(lk.com, dtype=float))
        I = ca.SX(lk.inertia_matrix)
        F[i] = lk.mass * (ao + _cross(al, c) + _cross(w, _cross(w, c)))
        N[i] = ca.mtimes(I, al) + _cross(w, ca.mtimes(I, w)) + _cross(c, F[i])
        W[i], AL[i], AO[i] = w, al, ao
    axes = ax[1:]
    through = set(transmitting_joints(desc)) if transmitted is not None else set()
    for i in reversed(range(1, nl)):
        p = par[i]
        Fi = ca.mtimes(E[i], F[i])
        F[p] = F[p] + Fi
        Ni = N[i]
        if transmitted is not None and i - 1 in through:  # its moment about the axis is the applied torque
            a = ca.SX(axes[i - 1])
            Ni = Ni + a * (transmitted[i - 1] - ca.dot(a, Ni))
        N[p] = N[p] + ca.mtimes(E[i], Ni) + _cross(r[i], Fi)
    tau = ca.vertcat(*[ca.dot(ca.SX(a), N[i + 1]) for i, a in enumerate(axes)])
    return tau, ca.vertcat(F[0], N[0])


def _joint_frames(desc: SpatialDescription, q: ca.SX) -> tuple[list, list, list, list]:
    """Each link's parent index, rotation to its parent's axes ``E_i = R0_i Rot(a_i, q_i)``,
    joint origin ``r_i`` in the parent's axes (SX constant) and joint axis ``a_i`` in its own axes
    (numeric); None at the root (lists indexed like ``links``)."""
    index = {lk.name: i for i, lk in enumerate(desc.links)}
    nl = len(desc.links)
    par: list = [None] * nl
    E: list = [None] * nl
    r: list = [None] * nl
    ax: list = [None] * nl
    for i, lk in enumerate(desc.links):
        if lk.parent is None:
            continue
        j = lk.joint
        assert j is not None
        par[i] = index[lk.parent]
        ax[i] = joint_axis(j.axis)
        E[i] = ca.mtimes(ca.SX(rpy_matrix(j.rpy)), _skew_rot(ax[i], q[i - 1]))
        r[i] = ca.SX(np.asarray(j.origin, dtype=float))
    return par, E, r, ax


def _sym3(f) -> ca.SX:
    """The symmetric 3 x 3 matrix with upper-triangle entries ``f(a, b)`` (a <= b), mirrored."""
    out = ca.SX.zeros(3, 3)
    for a in range(3):
        for b in range(a, 3):
            out[a, b] = f(a, b)
            out[b, a] = out[a, b]
    return out


def _plane_axis(joint: Any) -> int | None:
    """``k`` when the joint's rotation to its parent is a plane rotation about ``+-e_k`` (its frame
    unturned, ``rpy = 0``, and its axis one of ``+-x, +-y, +-z``), else None."""
    a = joint_axis(joint.axis)
    if not np.array_equal(rpy_matrix(joint.rpy), np.eye(3)) or np.count_nonzero(a) != 1:
        return None
    return int(np.flatnonzero(a)[0])


def _turned(E: ca.SX, k: int | None) -> Callable[[ca.SX, bool], ca.SX]:
    """``turn(S, symmetric) -> E S E^T`` for a 3 x 3 ``S``. For a plane rotation about ``e_k``
    (``k`` from :func:`_plane_axis`; ``E_ii = E_jj = c``, ``E_ji = -E_ij = s`` with ``i, j`` the
    other two axes in cyclic order) by the double angle: the ``(i, j)`` block's symmetric part
    ``[[m + d, e], [e, m - d]]`` turns into ``m + d c2 - e s2``, ``m - d c2 + e s2``, ``d s2 + e c2``
    (``c2 = c^2 - s^2``, ``s2 = 2 c s``), its antisymmetric part stays, and the entries off the block
    turn as vectors; 12 products for a symmetric ``S`` against 25 for the two matrix products
    (and ``E`` as the rotation uses it, to rounding). Else the two products."""
    if k is None:
        def general(S: ca.SX, symmetric: bool) -> ca.SX:
            ES = ca.mtimes(E, S)
            if symmetric:
                return _sym3(lambda x, y: ca.dot(ES[x, :].T, E[y, :].T))
            return ca.mtimes(ES, E.T)
        return general
    i, j = (k + 1) % 3, (k + 2) % 3
    c, s = E[i, i], E[j, i]
    c2, s2 = c * c - s * s, 2 * c * s

    def plane(S: ca.SX, symmetric: bool) -> ca.SX:
        e = S[i, j] if symmetric else 0.5 * (S[i, j] + S[j, i])
        m, d = 0.5 * (S[i, i] + S[j, j]), 0.5 * (S[i, i] - S[j, j])
        out = ca.SX.zeros(3, 3)
        out[k, k] = S[k, k]
        out[i, i] = m + d * c2 - e * s2
        out[j, j] = m - d * c2 + e * s2
        eij = d * s2 + e * c2
        out[i, k], out[j, k] = c * S[i, k] - s * S[j, k], s * S[i, k] + c * S[j, k]
        if symmetric:
            out[i, j] = out[j, i] = eij
            out[k, i], out[k, j] = out[i, k], out[j, k]
        else:
            w = 0.5 * (S[j, i] - S[i, j])
            out[i, j], out[j, i] = eij - w, eij + w
            out[k, i], out[k, j] = c * S[k, i] - s * S[k, j], s * S[k, i] + c * S[k, j]
        return out
    return plane


def _skew(r: np.ndarray) -> ca.SX:
    """The (numeric) cross-product matrix ``[r]x``: ``[r]x v = r x v``."""
    return ca.SX(np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]]))


def spatial_aba(desc: SpatialDescription, q: ca.SX, qd: ca.SX, tau: ca.SX) -> ca.SX:
    """Forward dynamics ``q''`` (n,) of the sole-held tree by the articulated-body algorithm,
    in link frames (Featherstone, Rigid Body Dynamics Algorithms, Table 7.1): the same
    ``q'' = M^-1 (tau - n)`` as CRBA and L^T D L (:func:`build_spatial_model`'s
    ``forward_dynamics``) to rounding, in fewer operations (each link's spatial inertia is a
    constant in its own axes).

    Spatial vectors are (angular; linear) at the link origin, in link axes (the frames of
    :func:`_link_frame_rnea`); a rigid body's inertia there is ``[[A, B], [B^T, C]]`` with
    ``A = I_c - m [c]x^2``, ``B = m [c]x``, ``C = m 1`` (CoM c, inertia I_c about it).
    Forward: ``v_i = X_i v_p + s_i``, ``s_i = (a_i q'_i, 0)``, the velocity product
    ``c_i = v_i x s_i`` and the bias force ``p_i = v_i x* I_i v_i``. Backward: ``U = I^A (a, 0)``,
    ``D = a . U_ang``, ``u = tau - a . p_ang``; the parent (not the fixed sole) gains
    ``X^T (I^A - U U^T / D) X`` and ``X^T (p + I^a c + U u / D)``. Forward again from the sole's
    acceleration ``(0, g e_z)`` (gravity as the support's upward acceleration):
    ``a' = X_i a_p + c_i``, ``q''_i = (u - U . a') / D``, ``a_i = a' + (a_i q''_i, 0)``.
    The shift of an inertia from the child origin to the parent's (``r`` the child origin in
    the parent's axes, after rotating by ``E``): ``A - B[r]x - (B[r]x)^T - [r]x C [r]x``,
    ``B + [r]x C``, ``C``."""
    nl = len(desc.links)
    z3 = ca.SX.zeros(3)
    par, E, r, ax = _joint_frames(desc, q)
    W, V, cA, cL = [z3] * nl, [z3] * nl, [None] * nl, [None] * nl
    IA: list = [None] * nl
    pA: list = [None] * nl
    for i, lk in enumerate(desc.links[1:], start=1):
        p, k = par[i], i - 1
        ET = E[i].T
        s = ca.SX(ax[i]) * qd[k]
        w = ca.mtimes(ET, W[p]) + s
        v = ca.mtimes(ET, V[p] + _cross(W[p], r[i]))
        W[i], V[i] = w, v
        cA[i], cL[i] = _cross(w, s), _cross(v, s)
        c = np.asarray(lk.com, dtype=float)
        cx = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
        A, B, C = (ca.SX(x) for x in (lk.inertia_matrix - lk.mass * cx @ cx, lk.mass * cx, lk.mass * np.eye(3)))
        IA[i] = [A, B, C]
        h = ca.mtimes(B.T, w) + ca.mtimes(C, v)  # the momentum (n, h) = I v
        nn = ca.mtimes(A, w) + ca.mtimes(B, v)
        pA[i] = [_cross(w, nn) + _cross(v, h), _cross(w, h)]
    U: list = [None] * nl
    D: list = [None] * nl
    u: list = [None] * nl
    for i in reversed(range(1, nl)):
        A, B, C = IA[i]
        a = ca.SX(ax[i])
        Ua, Ul = ca.mtimes(A, a), ca.mtimes(B.T, a)
        U[i], D[i] = (Ua, Ul), ca.dot(a, Ua)
        u[i] = tau[i - 1] - ca.dot(a, pA[i][0])
        p = par[i]
        if par[p] is None:  # the parent is the sole, held still: nothing to pass on
            continue
        Wa, Wl = Ua / D[i], Ul / D[i]
        Aa = _sym3(lambda x, y: A[x, y] - Wa[x] * Ua[y])
        Ca = _sym3(lambda x, y: C[x, y] - Wl[x] * Ul[y])
        Ba = B - ca.mtimes(Wa, Ul.T)
        pn = pA[i][0] + ca.mtimes(Aa, cA[i]) + ca.mtimes(Ba, cL[i]) + Wa * u[i]
        pf = pA[i][1] + ca.mtimes(Ba.T, cA[i]) + ca.mtimes(Ca, cL[i]) + Wl * u[i]
        Ei = E[i]
        turn = _turned(Ei, _plane_axis(desc.links[i].joint))
        Ar, Cr, Br = turn(Aa, True), turn(Ca, True), turn(Ba, False)
        rx = _skew(np.asarray(desc.links[i].joint.origin, dtype=float))  # type: ignore[union-attr]
        Brx, T = ca.mtimes(Br, rx), ca.mtimes(ca.mtimes(rx, Cr), rx)
        Ap = _sym3(lambda x, y: Ar[x, y] - Brx[x, y] - Brx[y, x] - T[x, y])
        fr = ca.mtimes(Ei, pf)
        nr = ca.mtimes(Ei, pn) + _cross(r[i], fr)
        PA, PB, PC = IA[p]
        IA[p] = [PA + Ap, PB + Br + ca.mtimes(rx, Cr), PC + Cr]
        pA[p] = [pA[p][0] + nr, pA[p][1] + fr]
    qdd: list = [None] * (nl - 1)
    AL, AO = [z3] * nl, [ca.SX(np.array([0.0, 0.0, desc.gravity]))] * nl
    for i in range(1, nl):
        p, k = par[i], i - 1
        ET = E[i].T
        al = ca.mtimes(ET, AL[p]) + cA[i]
        ao = ca.mtimes(ET, AO[p] + _cross(AL[p], r[i])) + cL[i]
        Ua, Ul = U[i]
        qdd[k] = (u[i] - ca.dot(Ua, al) - ca.dot(Ul, ao)) / D[i]
        AL[i], AO[i] = al + ca.SX(ax[i]) * qdd[k], ao
    return ca.vertcat(*qdd)


def spatial_kinetic_energy(desc: SpatialDescription, q: ca.SX, qd: ca.SX) -> ca.SX:
    """The kinetic energy ``T = 1/2 q'^T M(q) q'`` (J) from one velocity pass in link frames (O(n),
    no M): ``T = sum_i 1/2 (m_i |v_i + w_i x c_i|^2 + w_i . I_i w_i)`` with link i's angular
    velocity ``w_i = E_i^T w_p + a_i q'_i`` and origin velocity ``v_i = E_i^T (v_p + w_p x r_i)``
    (its axes, :func:`_link_frame_rnea`), CoM ``c_i`` and inertia ``I_i`` about it. Its reverse-mode
    gradient gives ``dT/dq`` at a few times T's cost (:func:`zmpguard.codegen.estimation.momentum_terms`)."""
    nl = len(desc.links)
    z3 = ca.SX.zeros(3)
    par, E, r, ax = _joint_frames(desc, q)
    W, V = [z3] * nl, [z3] * nl
    T = ca.SX(0)
    for i, lk in enumerate(desc.links[1:], start=1):
        p = par[i]
        ET = E[i].T
        W[i] = ca.mtimes(ET, W[p]) + ca.SX(ax[i]) * qd[i - 1]
        V[i] = ca.mtimes(ET, V[p] + _cross(W[p], r[i]))
        vc = V[i] + _cross(W[i], ca.SX(np.asarray(lk.com, dtype=float)))
        T = T + 0.5 * (lk.mass * ca.dot(vc, vc) + ca.dot(W[i], ca.mtimes(ca.SX(lk.inertia_matrix), W[i])))
    return T


def transmitting_joints(desc: SpatialDescription) -> list[int]:
    """The joints (indices into q) whose applied torques give the ground moment: each joint on the
    root (the sole), and, when such a joint's link carries exactly one joint whose axis is not
    parallel to its own (a two-axis ankle: roll on the sole, then pitch, as on Talos, G1 and IHMC's
    Alexander), that joint too. Between them the moment about both ankle axes is the applied
    torques', up to the small intermediate link's own inertial terms (the model's)."""
    index = {lk.name: i for i, lk in enumerate(desc.links)}
    root = desc.links[0].name
    out: list[int] = []
    for i, lk in enumerate(desc.links[1:], start=1):
        if lk.parent != root:
            continue
        out.append(i - 1)
        kids = [j for j, c in enumerate(desc.links) if c.parent == lk.name]
        if len(kids) != 1:
            continue
        c = desc.links[kids[0]]
        assert c.joint is not None and lk.joint is not None
        a1 = joint_axis(lk.joint.axis)
        a2 = rpy_matrix(c.joint.rpy) @ joint_axis(c.joint.axis)  # in the first joint's link frame
        if np.linalg.norm(np.cross(a1, a2)) > 1e-6:
            out.append(index[c.name] - 1)
    return sorted(out)


def _second_moment(Iw: ca.SX, m: float, c: ca.SX) -> ca.SX:
    """``I_w + m (|c|^2 E - c c^T)``: a body's inertia about the world origin (symmetric)."""
    cc = ca.dot(c, c)
    out = ca.SX.zeros(3, 3)
    for a in range(3):
        for b in range(a, 3):
            out[a, b] = Iw[a, b] + m * ((cc if a == b else 0.0) - c[a] * c[b])
            out[b, a] = out[a, b]
    return out


def spatial_crba(desc: SpatialDescription, kin: SpatialKinematics) -> ca.SX:
    """The joint-space inertia matrix (:func:`spatial_composite`)."""
    return spatial_composite(desc, kin)[0]


def spatial_composite(desc: SpatialDescription, kin: SpatialKinematics) -> tuple[ca.SX, ca.SX]:
    """Joint-space inertia matrix by composite rigid bodies (world coordinates).

    For joint j with composite subtree C_j (mass m, first moment h = sum m_k c_k,
    second moment about the world origin ``J_O = sum I_k + m_k (|c_k|^2 E - c_k c_k^T)``),
    a unit acceleration of joint j alone needs the moment, about the origin o_i of
    an ancestor-or-self joint i,

        n_ij = J_j z_j + (o_j - o_i) x (z_j x g_j),   g_j = h - m o_j,

    with ``J_j`` the inertia of C_j about o_j (parallel-axis shift of J_O). Then
    ``M_ij = z_i . n_ij``, and 0 between joints on different branches.

    Returns ``(M, G_w)``: the same pass gives ``G_w = d wrench / d q''`` (6 x n), the ground
    wrench about the world origin that a unit acceleration of joint j alone needs,
    ``(z_j x g_j, n_jj + o_j x (z_j x g_j))`` (the wrench is affine in q'').
    """
    nl = len(desc.links)
    mass = [ca.SX(lk.mass) for lk in desc.links]
    h = [lk.mass * kin.com[i] for i, lk in enumerate(desc.links)]
    JO = [_second_moment(kin.inertia[i], lk.mass, kin.com[i]) for i, lk in enumerate(desc.links)]
    parent = desc.parent_joint_index()
    for i in reversed(range(1, nl)):
        p = parent[i - 1] + 1
        mass[p] = mass[p] + mass[i]
        h[p] = h[p] + h[i]
        JO[p] = JO[p] + JO[i]
    n = nl - 1
    M = ca.SX.zeros(n, n)
    Gw = ca.SX.zeros(6, n)
    # joint i's axis as a line through o_i, (z_i, o_i x z_i): M_ij = z_i . N_j + (o_i x z_i) . F_j
    # for the wrench (F_j, N_j) about the world origin of joint j's column of G_w
    moment_arm = [_cross(kin.origin[i + 1], kin.axis[i + 1]) for i in range(n)]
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
        Gw[:3, j] = zg
        Gw[3:, j] = nj + _cross(o, zg)
        i = parent[j]
        while i >= 0:
            val = ca.dot(kin.axis[i + 1], Gw[3:, j]) + ca.dot(moment_arm[i], zg)
            M[i, j] = val
            M[j, i] = val
            i = parent[i]
    return M, Gw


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
    grav, _, _ = spatial_rnea(desc, q, zero, zero)
    kin = _forward(desc, q, zero, zero)
    M, Gw = spatial_composite(desc, kin)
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
             "qdd_fd": qdd_fd, "wrench": wrench, "Gw": Gw, "p": p, "points": pts, "a": a, "b": b, "v": v, "K": K, "kin": kin, "com": com,
             "g": grav, "T_links": spatial_kinetic_energy(desc, q, qd)},
    )
