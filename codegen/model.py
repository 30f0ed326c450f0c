"""Symbolic planar rigid-body model in CasADi SX.

Everything here is built from the robot description by the planar recursive
Newton-Euler algorithm (RNEA) and differentiated by CasADi's automatic
differentiation; no equation of the paper is typed in.

Frames and signs: world x forward, z up, gravity (0, -g); a joint angle rotates
the child about +y (or -y for an ``axis: -y`` joint), turning +z toward +x.
A 2-D vector (x, z) in a frame rotated by theta about y maps to the world as
``E(theta) = [[cos, sin], [-sin, cos]]``. Moments are the y components of the 3-D
cross product, ``(p x f)_y = p_z f_x - p_x f_z``.

Quantities (SI units, world frame):

* ``tau = M(q) q'' + n(q, q')`` (eq. (1)), joint torques, N m.
* The ground wrench on the stance foot ``(n_y, f_x, f_z)`` about the world
  origin, the one that holds the foot still; the ZMP on the ground line is
  ``r = -n_y / f_z`` (eq. (3)), m. The foot's own mass counts.
* In the feedback-linearised coordinates x = (q, q', q''), u = q''' (Sec. IV-A):
  ``a = dr/dq''`` and ``b = -(dr/dq q' + dr/dq' q'')`` so that
  ``r' = a^T u - b`` (eq. (22)); ``v(u) = d/dt tau(q, q', q'') + K tau`` along
  (q', q'', u), so that ``tau' + K tau = v`` (eq. (2)) reproduces q''' = u.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import casadi as ca

from zmpguard.codegen.description import RobotDescription
from zmpguard.runtime.errors import DescriptionError

__all__ = ["NamedPoints", "PlanarModel", "build_model", "rnea", "crba", "ltdl_solve", "Kinematics",
           "require_joints", "linearised_outputs", "model_functions"]


def _rot(theta: ca.SX) -> Callable[[Sequence[ca.SX]], tuple[ca.SX, ca.SX]]:
    c, s = ca.cos(theta), ca.sin(theta)

    def apply(v: Sequence[ca.SX]) -> tuple[ca.SX, ca.SX]:
        return (c * v[0] + s * v[1], -s * v[0] + c * v[1])

    return apply


def _cross_w(w: ca.SX, r: Sequence[ca.SX]) -> tuple[ca.SX, ca.SX]:
    """(0, w, 0) x (r_x, 0, r_z) in (x, z) components."""
    return (w * r[1], -w * r[0])


def _moment(p: Sequence[ca.SX], f: Sequence[ca.SX]) -> ca.SX:
    """y component of p x f."""
    return p[1] * f[0] - p[0] * f[1]


@dataclass
class Kinematics:
    """Per-link world quantities of one forward pass (lists indexed like ``links``)."""

    theta: list  # absolute angle about y, rad
    origin: list  # link frame origin (x, z), m
    omega: list  # angular velocity about y, rad/s
    alpha: list  # angular acceleration, rad/s^2
    origin_acc: list  # acceleration of the frame origin (x, z), m/s^2
    com: list  # CoM position (x, z), m
    com_acc: list  # CoM acceleration (x, z), m/s^2


def _forward(desc: RobotDescription, q: ca.SX, qd: ca.SX, qdd: ca.SX) -> Kinematics:
    index = {lk.name: i for i, lk in enumerate(desc.links)}
    zero = ca.SX(0)
    th: list = []
    o: list = []
    w: list = []
    al: list = []
    ao: list = []
    c: list = []
    ac: list = []
    for i, lk in enumerate(desc.links):
        if lk.parent is None:
            th_i, o_i, w_i, al_i, ao_i = zero, (zero, zero), zero, zero, (zero, zero)
        else:
            p = index[lk.parent]
            j = lk.joint
            assert j is not None
            r = _rot(th[p])(j.origin)
            o_i = (o[p][0] + r[0], o[p][1] + r[1])
            cr = _cross_w(al[p], r)
            ao_i = (
                ao[p][0] + cr[0] - w[p] ** 2 * r[0],
                ao[p][1] + cr[1] - w[p] ** 2 * r[1],
            )
            k = i - 1
            th_i = th[p] + j.pitch + j.axis * q[k]
            w_i = w[p] + j.axis * qd[k]
            al_i = al[p] + j.axis * qdd[k]
        d = _rot(th_i)(lk.com)
        cd = _cross_w(al_i, d)
        c_i = (o_i[0] + d[0], o_i[1] + d[1])
        ac_i = (ao_i[0] + cd[0] - w_i**2 * d[0], ao_i[1] + cd[1] - w_i**2 * d[1])
        th.append(th_i)
        o.append(o_i)
        w.append(w_i)
        al.append(al_i)
        ao.append(ao_i)
        c.append(c_i)
        ac.append(ac_i)
    return Kinematics(th, o, w, al, ao, c, ac)


def rnea(
    desc: RobotDescription, q: ca.SX, qd: ca.SX, qdd: ca.SX, gravity: bool = True,
    transmitted: ca.SX | None = None,
) -> tuple[ca.SX, ca.SX]:
    """Planar RNEA with the stance foot held still.

    Returns ``(tau, wrench)``: joint torques (n,) in N m, and the ground wrench
    ``(n_y, f_x, f_z)`` on the root about the world origin (N m, N) needed to
    hold the foot still. The backward pass accumulates, for each link, the force
    and moment its parent exerts on it, so the root's is the ground's.

    ``transmitted`` (n, N m; optional): the moments the joints that sit on the root
    transmit to it are these joint torques (``axis_j transmitted_j``, the torque the
    actuator really applies) instead of the ones the model's links above need. The
    other entries are not used. The wrench then is the ground's when the links above
    the root differ from the model (see :mod:`zmpguard.codegen.estimation`).
    """
    kin = _forward(desc, q, qd, qdd)
    g = desc.gravity if gravity else 0.0
    nl = len(desc.links)
    F = [None] * nl
    N = [None] * nl
    for i in reversed(range(nl)):
        lk = desc.links[i]
        # Net force on the link: m (a_c - g_vec), g_vec = (0, -g).
        fm = (lk.mass * kin.com_acc[i][0], lk.mass * (kin.com_acc[i][1] + g))
        d = (kin.com[i][0] - kin.origin[i][0], kin.com[i][1] - kin.origin[i][1])
        Fi = [fm[0], fm[1]]
        Ni = lk.inertia * kin.alpha[i] + _moment(d, fm)
        for j in range(i + 1, nl):
            if desc.links[j].parent == lk.name:
                r = (kin.origin[j][0] - kin.origin[i][0], kin.origin[j][1] - kin.origin[i][1])
                Fi[0] = Fi[0] + F[j][0]
                Fi[1] = Fi[1] + F[j][1]
                Nj = N[j] if (i != 0 or transmitted is None) else desc.links[j].joint.axis * transmitted[j - 1]
                Ni = Ni + Nj + _moment(r, F[j])
        F[i] = Fi
        N[i] = Ni
    # The joint torque is the moment the parent exerts about the joint axis.
    tau = ca.vertcat(*[lk.joint.axis * N[i] for i, lk in enumerate(desc.links) if lk.joint is not None])
    wrench = ca.vertcat(N[0], F[0][0], F[0][1])
    return tau, wrench


def crba(desc: RobotDescription, kin: Kinematics) -> ca.SX:
    """Joint-space inertia matrix by a planar composite-rigid-body pass.

    A unit rate of joint j moves every link k it carries at ``s_j (0, 1, 0) x
    (c_k - o_j)``, so with composite sums over the subtree of joint i (mass m,
    first moment h = sum m_k c_k, second moment S = sum I_k + m_k |c_k|^2):

        M_ij = s_i s_j (A_i + g_i . (o_i - o_j)),  j = i or an ancestor of i,

    with ``g_i = h_i - m_i o_i`` and ``A_i = S_i - 2 h_i . o_i + m_i |o_i|^2`` the
    first and second moments about joint i,

    and 0 between joints on different branches. O(n depth) operations instead
    of the O(n^2) of differentiating the RNEA.
    """
    nl = len(desc.links)
    mass = [ca.SX(lk.mass) for lk in desc.links]
    hx = [lk.mass * kin.com[i][0] for i, lk in enumerate(desc.links)]
    hz = [lk.mass * kin.com[i][1] for i, lk in enumerate(desc.links)]
    S = [lk.inertia + lk.mass * (kin.com[i][0] ** 2 + kin.com[i][1] ** 2) for i, lk in enumerate(desc.links)]
    n = nl - 1
    parent = desc.parent_joint_index()  # joint i sits on link i + 1
    for i in reversed(range(1, nl)):
        p = parent[i - 1] + 1
        mass[p] = mass[p] + mass[i]
        hx[p] = hx[p] + hx[i]
        hz[p] = hz[p] + hz[i]
        S[p] = S[p] + S[i]
    axis = [lk.joint.axis for lk in desc.joint_links]  # type: ignore[union-attr]
    M = ca.SX.zeros(n, n)
    for i in range(n):
        li = i + 1
        oi = kin.origin[li]
        # About the joint itself: first moment g = h - m o_i, inertia A = M_ii.
        gx = hx[li] - mass[li] * oi[0]
        gz = hz[li] - mass[li] * oi[1]
        A = S[li] - hx[li] * oi[0] - hz[li] * oi[1] - gx * oi[0] - gz * oi[1]
        M[i, i] = A
        j = parent[i]
        while j >= 0:
            oj = kin.origin[j + 1]
            # sum m_k (c_k - o_i).(c_k - o_j) = A + g . (o_i - o_j)
            val = axis[i] * axis[j] * (A + gx * (oi[0] - oj[0]) + gz * (oi[1] - oj[1]))
            M[i, j] = val
            M[j, i] = val
            j = parent[j]
    return M


def ltdl_solve(M: ca.SX, rhs: ca.SX, parent: Sequence[int]) -> ca.SX:
    """Solve ``M x = rhs`` by Featherstone's sparse L^T D L factorisation.

    ``M`` is the joint-space inertia matrix of a tree whose joints are ordered so
    that ``parent[i] < i``; its branch-induced sparsity is kept (entries between
    joints on different branches are never formed). Symmetric positive definite
    M needs no pivoting.
    """
    n = M.shape[0]
    H = [[M[i, j] for j in range(n)] for i in range(n)]
    for k in reversed(range(n)):
        i = parent[k]
        while i >= 0:
            a = H[k][i] / H[k][k]
            j = i
            while j >= 0:
                H[i][j] = H[i][j] - a * H[k][j]
                j = parent[j]
            H[k][i] = a
            i = parent[i]
    x = [rhs[i] for i in range(n)]
    # M = L^T D L with L unit lower triangular (L[k][i] for i an ancestor of k).
    for i in reversed(range(n)):  # L^T y = rhs
        j = parent[i]
        while j >= 0:
            x[j] = x[j] - H[i][j] * x[i]
            j = parent[j]
    for i in range(n):  # D z = y
        x[i] = x[i] / H[i][i]
    for i in range(n):  # L x = z
        j = parent[i]
        while j >= 0:
            x[i] = x[i] - H[i][j] * x[j]
            j = parent[j]
    return ca.vertcat(*x)


@dataclass
class NamedPoints:
    """What the planar and the spatial model share: the functions of :func:`model_functions`,
    the point names, the symbols, the joint count and names, and each named point's world
    position and Jacobian as CasADi functions built once and cached.

    A subclass narrows ``description`` and gives ``_point_expr(name)``, the point's world
    position as an SX column ((x, z) planar, (x, y, z) spatial, m).
    """

    description: Any
    mass_matrix: ca.Function
    bias: ca.Function
    inverse_dynamics: ca.Function
    forward_dynamics: ca.Function
    ground_wrench: ca.Function
    zmp: ca.Function
    zmp_gradients: ca.Function
    v_of_u: ca.Function
    com: ca.Function
    energy: ca.Function
    points: ca.Function
    point_names: list[str]
    sym: dict = field(repr=False, default_factory=dict)
    _point_cache: dict = field(repr=False, default_factory=dict)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.description.n_dof

    @property
    def joint_names(self) -> list[str]:
        """Joint names in the order of q."""
        return self.description.joint_names

    def point(self, name: str) -> ca.Function:
        """``point(name)(q) -> p``: world position of a named point, m ((x, z) or (x, y, z))."""
        return self._point_fn(name)[0]

    def point_jacobian(self, name: str) -> ca.Function:
        """``point_jacobian(name)(q) -> J``: dp/dq of a named point (2 x n or 3 x n)."""
        return self._point_fn(name)[1]

    def _point_expr(self, name: str) -> ca.SX:
        raise NotImplementedError

    def _point_fn(self, name: str) -> tuple[ca.Function, ca.Function]:
        if name not in self._point_cache:
            q = self.sym["q"]
            p = self._point_expr(name)
            self._point_cache[name] = (
                ca.Function(f"point_{_cname(name)}", [q], [p], ["q"], ["p"]),
                ca.Function(f"point_jac_{_cname(name)}", [q], [ca.jacobian(p, q)], ["q"], ["J"]),
            )
        return self._point_cache[name]


@dataclass
class PlanarModel(NamedPoints):
    """The symbolic model of one robot; every attribute below is a ``casadi.Function``.

    Call them with NumPy arrays (SI units, radians, world frame); outputs are
    ``casadi.DM`` (use ``np.asarray(...)``). ``sym`` holds the underlying SX
    symbols and expressions for building further functions (controllers).

    The functions::

        mass_matrix(q) -> M (n x n), kg m^2
        bias(q, qd) -> n (n,), N m: Coriolis, centrifugal and gravity terms
        inverse_dynamics(q, qd, qdd) -> tau (n,), N m
        forward_dynamics(q, qd, tau) -> qdd (n,), rad/s^2, by L^T D L
        ground_wrench(q, qd, qdd) -> (n_y, f_x, f_z) about the world origin
        zmp(q, qd, qdd) -> r, m (world x on the ground)
        zmp_gradients(q, qd, qdd) -> (a (n,), b (scalar)) with r' = a^T u - b
        v_of_u(q, qd, qdd, u) -> v (n,), motor input reproducing q''' = u
        com(q) -> (x, z), m (all links, stance foot included)
        energy(q, qd) -> (kinetic, potential), J
        points(q) -> (2 x P) world positions of ``point_names`` then joint origins
    """

    description: RobotDescription

    def _point_expr(self, name: str) -> ca.SX:
        return point_expr(self.description, self.sym["kin"], name)


def _cname(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name)


def point_expr(desc: RobotDescription, kin: Kinematics, name: str) -> ca.SX:
    """World position (x, z) of a named point as an SX column."""
    link, local = desc.point_owner(name)
    i = desc.links.index(link)
    r = _rot(kin.theta[i])(local)
    return ca.vertcat(kin.origin[i][0] + r[0], kin.origin[i][1] + r[1])


def require_joints(n: int) -> None:
    """Refuse a robot without joints (there is no q to build a model of)."""
    if n < 1:
        raise DescriptionError("the robot has no joints; add at least one link with a joint", "links")


def linearised_outputs(q: ca.SX, qd: ca.SX, qdd: ca.SX, u: ca.SX, zmp: ca.SX, tau: ca.SX,
                       motor_K: Sequence[float]) -> tuple[ca.SX, ca.SX, ca.SX, ca.DM]:
    """``(a, b, v, K)`` in the feedback-linearised coordinates x = (q, q', q''), u = q''' (Sec. IV-A).

    ``a = dzmp/dq''`` (transposed: n x dim(zmp)) and ``b = -(dzmp/dq q' + dzmp/dq' q'')``, so
    that ``zmp' = a^T u - b`` (eq. (22)); ``v = d/dt tau + K tau`` along (q', q'', u), the motor
    input of ``tau' + K tau = v`` (eq. (2)) that reproduces q''' = u; ``K`` the motor constants
    (1/s). Every derivative by CasADi AD.
    """
    a = ca.jacobian(zmp, qdd).T
    b = -ca.jtimes(zmp, ca.vertcat(q, qd), ca.vertcat(qd, qdd))
    x = ca.vertcat(q, qd, qdd)
    K = ca.DM(motor_K)
    v = ca.jtimes(tau, x, ca.vertcat(qd, qdd, u)) + K * tau
    return a, b, v, K


def model_functions(q: ca.SX, qd: ca.SX, qdd: ca.SX, u: ca.SX, tau_in: ca.SX, *, M: ca.SX, nb: ca.SX,
                    tau: ca.SX, qdd_fd: ca.SX, wrench: ca.SX, zmp: ca.SX, zmp_name: str, a: ca.SX, b: ca.SX,
                    v: ca.SX, com: ca.SX, kinetic: ca.SX, potential: ca.SX,
                    pts: ca.SX) -> dict[str, ca.Function]:
    """The model's CasADi functions (the function fields of :class:`NamedPoints`), by name, with
    their argument and result names; ``zmp_name`` names the ZMP output (``r`` planar, ``p`` spatial)."""
    F = ca.Function
    return dict(
        mass_matrix=F("mass_matrix", [q], [M], ["q"], ["M"]),
        bias=F("bias", [q, qd], [nb], ["q", "qd"], ["n"]),
        inverse_dynamics=F("inverse_dynamics", [q, qd, qdd], [tau], ["q", "qd", "qdd"], ["tau"]),
        forward_dynamics=F("forward_dynamics", [q, qd, tau_in], [qdd_fd], ["q", "qd", "tau"], ["qdd"]),
        ground_wrench=F("ground_wrench", [q, qd, qdd], [wrench], ["q", "qd", "qdd"], ["wrench"]),
        zmp=F("zmp", [q, qd, qdd], [zmp], ["q", "qd", "qdd"], [zmp_name]),
        zmp_gradients=F("zmp_gradients", [q, qd, qdd], [a, b], ["q", "qd", "qdd"], ["a", "b"]),
        v_of_u=F("v_of_u", [q, qd, qdd, u], [v], ["q", "qd", "qdd", "u"], ["v"]),
        com=F("com", [q], [com], ["q"], ["com"]),
        energy=F("energy", [q, qd], [kinetic, potential], ["q", "qd"], ["kinetic", "potential"]),
        points=F("points", [q], [pts], ["q"], ["p"]),
    )


def build_model(description: RobotDescription | str) -> PlanarModel:
    """Build the symbolic model of a robot (a description, bundled name or path)."""
    from zmpguard.codegen.description import load_description

    desc = load_description(description)
    if getattr(desc, "spatial", False):  # a 3-D description: codegen/spatial.py
        from zmpguard.codegen.spatial import build_spatial_model

        return build_spatial_model(desc)  # type: ignore[arg-type,return-value]
    n = desc.n_dof
    require_joints(n)
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    qdd = ca.SX.sym("qdd", n)
    u = ca.SX.sym("u", n)
    tau_in = ca.SX.sym("tau", n)

    tau, wrench = rnea(desc, q, qd, qdd)
    kin = _forward(desc, q, ca.SX.zeros(n), ca.SX.zeros(n))
    M = crba(desc, kin)  # equals d tau / d qdd (tested), at a fraction of the cost
    nb, _ = rnea(desc, q, qd, ca.SX.zeros(n))
    qdd_fd = ltdl_solve(M, tau_in - nb, desc.parent_joint_index())

    r = -wrench[0] / wrench[2]
    a, b, v, K = linearised_outputs(q, qd, qdd, u, r, tau, desc.motor_K)

    mt = desc.total_mass
    com = ca.vertcat(
        sum(lk.mass * kin.com[i][0] for i, lk in enumerate(desc.links)) / mt,
        sum(lk.mass * kin.com[i][1] for i, lk in enumerate(desc.links)) / mt,
    )
    kinetic = 0.5 * ca.dot(qd, ca.mtimes(M, qd))
    potential = desc.gravity * sum(lk.mass * kin.com[i][1] for i, lk in enumerate(desc.links))
    names = desc.point_names()
    cols = [point_expr(desc, kin, p) for p in names]
    cols += [ca.vertcat(kin.origin[i][0], kin.origin[i][1]) for i in range(1, len(desc.links))]
    pts = ca.horzcat(*cols) if cols else ca.SX(2, 0)

    model = PlanarModel(
        description=desc,
        **model_functions(q, qd, qdd, u, tau_in, M=M, nb=nb, tau=tau, qdd_fd=qdd_fd, wrench=wrench, zmp=r,
                          zmp_name="r", a=a, b=b, v=v, com=com, kinetic=kinetic, potential=potential, pts=pts),
        point_names=names + [f"joint:{jn}" for jn in desc.joint_names],
        sym={
            "q": q, "qd": qd, "qdd": qdd, "u": u, "tau_in": tau_in,
            "tau": tau, "M": M, "n": nb, "qdd_fd": qdd_fd, "wrench": wrench,
            "r": r, "a": a, "b": b, "v": v, "K": K, "kin": kin, "com": com,
        },
    )
    return model
