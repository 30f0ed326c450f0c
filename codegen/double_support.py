"""Double support: the second foot on the ground, as holonomic constraints (symbolic side).

The planar model welds the stance foot to the world (:mod:`zmpguard.codegen.model`). A step
puts the other foot (the *swing foot*) down too; the robot is then a closed chain. Here the
swing foot's sole contact is three holonomic constraints on the joint angles,

    phi(q) = (x_h(q), z_h(q), z_t(q)) = phi0        (m),

the world x and z of the sole's heel end and the z of its toe end (the sole line from heel to
toe of :class:`SwingFoot`): the foot pinned where it landed and flat on the ground. Their
Jacobian ``J = dphi/dq`` (3 x n) comes from CasADi AD, and so does every derivative below.
The constraint forces are the ground's forces on the sole, world frame (N):

    lam = (f_x, f_zh, f_zt):  the horizontal force (on the sole line, z = 0, where its
    moment about any ground point is nil) and the vertical forces at the heel and the toe,

whose virtual work is ``lam . delta phi``, so they enter the joint space as ``J^T lam``:

    M q'' + n = tau + J^T lam,      J q'' = -J' q' - 2 alpha J q' - alpha^2 (phi - phi0).

The second line is the constraint's acceleration, with Baumgarte's stabilisation (a double
pole at ``-alpha``) so that the integrated chain does not drift off the constraint; with
``alpha = 0`` it is the exact second derivative. Solved by the Schur complement
``A = J M^-1 J^T`` (M^-1 by the tree's L^T D L), ``lam = A^-1 (rhs - J M^-1 (tau - n))``.

The swing sole carries a unilateral, frictional contact: it holds while ``f_zh >= 0`` and
``f_zt >= 0`` (the centre of pressure between heel and toe: ``x_cop = (x_h f_zh + x_t f_zt) /
(f_zh + f_zt)``) and ``|f_x| <= mu (f_zh + f_zt)``. The stance foot's ground wrench is the
welded model's (the RNEA's, for the whole motion) less the swing sole's, both about the world
origin as ``(n_y, f_x, f_z)``; the total centre of pressure ``-n_y / f_z`` of the whole ground
wrench lies in the hull of the two soles whenever each sole's does.

**Touchdown** (:func:`impact_function`): a plastic impact of the whole sole. The constraint
impulse ``Lambda`` (N s) stops the sole at once, ``J q'+ = 0``:

    M (q'+ - q'-) = J^T Lambda,    Lambda = -A^-1 J q'-,

the velocity jump of least kinetic energy compatible with the constraint (Gauss): the energy
lost is ``1/2 q'-^T J^T A^-1 J q'- >= 0``. The stance foot receives the rest of the change of
momentum, ``Delta h - Lambda`` (the impulsive RNEA at rest without gravity).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import casadi as ca

from zmpguard.codegen.description import RobotDescription
from zmpguard.codegen.integrators import rk4_step
from zmpguard.codegen.model import PlanarModel, ltdl_solve, point_expr, rnea
from zmpguard.runtime.errors import DescriptionError

__all__ = ["SwingFoot", "resolve_swing_foot", "sole_expr", "double_support_functions", "impact_function",
           "constrained_dynamics_expr", "swing_wrench_expr", "BAUMGARTE_ALPHA"]

#: Baumgarte's rate (1/s) of the constraint stabilisation of the double-support plant: a double
#: pole far above the body's bandwidth (omega about 7 rad/s) and far below 1/dt at 1 kHz
BAUMGARTE_ALPHA = 40.0


@dataclass(frozen=True)
class SwingFoot:
    """The foot that steps: its link and the two named points of its sole line (heel, toe),
    and the joints nearest it on its chain (``dependent``: as many as the constraint has
    rows, 3), whose rates follow from the others' while the sole is held."""

    link: str
    heel: str
    toe: str
    dependent: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values."""
        return {"link": self.link, "heel": self.heel, "toe": self.toe, "dependent": list(self.dependent)}


def resolve_swing_foot(desc: RobotDescription, foot: "str | Mapping[str, Any] | None" = None) -> SwingFoot:
    """The swing foot of ``desc``: ``foot`` names its link (or gives ``{link, heel, toe}``).

    Defaults: the link, other than the root, that is a leaf and whose name ends in ``foot``
    (exactly one must); its heel and toe are its named points of least and largest x in its
    own frame, which must lie at the same z (a flat sole). The three joints nearest the foot
    on the chain from the root are the dependent ones. A bad choice raises
    :class:`DescriptionError` naming the field ``backup.foot``."""
    spec: dict[str, Any] = {}
    if isinstance(foot, Mapping):
        spec = dict(foot)
    elif foot is not None:
        spec = {"link": str(foot)}
    links = {lk.name: lk for lk in desc.links}
    root = desc.links[0].name
    parents = {lk.parent for lk in desc.links if lk.parent is not None}
    name = spec.get("link")
    if name is None:
        cand = [lk.name for lk in desc.links[1:] if lk.name not in parents and lk.name.endswith("foot")]
        if len(cand) != 1:
            raise DescriptionError(f"cannot tell the swing foot: {len(cand)} leaf links end in 'foot' "
                                   f"({', '.join(cand) or 'none'}); name it with backup.foot", "backup.foot")
        name = cand[0]
    if name not in links or name == root:
        raise DescriptionError(f"no link {name!r} other than the stance foot; choose one of "
                               f"{', '.join(n for n in links if n != root)}", "backup.foot")
    lk = links[name]
    pts = dict(lk.points or {})
    heel, toe = spec.get("heel"), spec.get("toe")
    if heel is None or toe is None:
        if len(pts) < 2:
            raise DescriptionError(f"link {name!r} has fewer than two named points; give its sole as "
                                   "backup.foot: {link, heel, toe}", "backup.foot")
        order = sorted(pts, key=lambda p: float(pts[p][0]))
        heel = order[0] if heel is None else heel
        toe = order[-1] if toe is None else toe
    for p in (heel, toe):
        if p not in pts:
            raise DescriptionError(f"link {name!r} has no point {p!r}; its points are {', '.join(pts)}",
                                   "backup.foot")
    (hx, hz), (tx, tz) = (tuple(map(float, pts[heel])), tuple(map(float, pts[toe])))
    if not tx > hx or abs(tz - hz) > 1e-9:
        raise DescriptionError(f"the sole {heel!r} -> {toe!r} of {name!r} must run along +x of the foot frame "
                               f"at one height (found ({hx}, {hz}) -> ({tx}, {tz}))", "backup.foot")
    chain: list[str] = []
    cur = lk
    while cur.parent is not None:
        chain.append(cur.joint.name)  # type: ignore[union-attr]
        cur = links[cur.parent]
    if len(chain) < 4:
        raise DescriptionError(f"the chain from the stance foot to {name!r} has {len(chain)} joints; a closed "
                               "chain needs at least 4 (3 held by the sole, one free)", "backup.foot")
    return SwingFoot(name, str(heel), str(toe), tuple(reversed(chain[:3])))


def sole_expr(model: PlanarModel, foot: SwingFoot, q: ca.SX | None = None) -> ca.SX:
    """``phi(q) = (x_h, z_h, z_t)`` (m) of the swing sole as SX (in ``q``, default the model's)."""
    desc, kin = model.description, model.sym["kin"]
    h = point_expr(desc, kin, foot.heel)
    t = point_expr(desc, kin, foot.toe)
    phi = ca.vertcat(h[0], h[1], t[1])
    if q is not None:
        phi = ca.substitute(phi, model.sym["q"], q)
    return phi


def _sole_points(model: PlanarModel, foot: SwingFoot) -> tuple[ca.SX, ca.SX]:
    desc, kin = model.description, model.sym["kin"]
    return point_expr(desc, kin, foot.heel), point_expr(desc, kin, foot.toe)


def swing_wrench_expr(model: PlanarModel, foot: SwingFoot, lam: ca.SX) -> ca.SX:
    """The swing sole's ground wrench ``(n_y, f_x, f_z)`` about the world origin (N m, N) for the
    constraint forces ``lam = (f_x, f_zh, f_zt)``: the horizontal force and the vertical one at
    the heel, the vertical one at the toe (moments ``(p x f)_y = p_z f_x - p_x f_z``)."""
    h, t = _sole_points(model, foot)
    ny = (h[1] * lam[0] - h[0] * lam[1]) - t[0] * lam[2]
    return ca.vertcat(ny, lam[0], lam[1] + lam[2])


def _minv(model: PlanarModel, q: ca.SX, rhs: ca.SX) -> ca.SX:
    """``M(q)^-1 rhs`` (rhs n x k) by the tree's L^T D L, column by column."""
    M = model.mass_matrix(q)
    par = model.description.parent_joint_index()
    return ca.horzcat(*[ltdl_solve(M, rhs[:, j], par) for j in range(rhs.shape[1])])


def constrained_dynamics_expr(model: PlanarModel, foot: SwingFoot, q: ca.SX, qd: ca.SX, tau: ca.SX, phi0: ca.SX,
                              alpha: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(q'', lam)`` of the closed chain (see the module docstring), as SX."""
    phi = sole_expr(model, foot, q)
    J = ca.jacobian(phi, q)
    Jd_qd = ca.jtimes(ca.mtimes(J, qd), q, qd)  # J' q', by forward AD
    nb = model.bias(q, qd)
    X = _minv(model, q, ca.horzcat(tau - nb, J.T))
    qdd_free, MiJt = X[:, 0], X[:, 1:]
    A = ca.mtimes(J, MiJt)
    rhs = -Jd_qd - 2 * alpha * ca.mtimes(J, qd) - alpha**2 * (phi - phi0)
    lam = ca.solve(A, rhs - ca.mtimes(J, qdd_free))
    qdd = qdd_free + ca.mtimes(MiJt, lam)
    return qdd, lam


def impact_function(model: PlanarModel, foot: SwingFoot) -> ca.Function:
    """``touchdown(q, qd) -> (qd_plus, Lambda, P_stance, dE)``: the plastic impact of the whole
    swing sole (module docstring). ``Lambda = (P_x, P_zh, P_zt)`` the sole's impulse (N s, world),
    ``P_stance = (n_y, P_x, P_z)`` the stance foot's impulse about the world origin (N m s, N s),
    ``dE`` the kinetic energy lost (J, >= 0)."""
    n = model.n
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    phi = sole_expr(model, foot, q)
    J = ca.jacobian(phi, q)
    MiJt = _minv(model, q, J.T)
    A = ca.mtimes(J, MiJt)
    Lam = -ca.solve(A, ca.mtimes(J, qd))
    dqd = ca.mtimes(MiJt, Lam)
    qd_plus = qd + dqd
    # the change of the whole body's momentum: the impulsive RNEA (at rest, no gravity) of the jump
    _, w_imp = rnea(model.description, q, ca.SX.zeros(n), dqd, gravity=False)
    sw = ca.substitute(swing_wrench_expr(model, foot, Lam), model.sym["q"], q)
    M = model.mass_matrix(q)
    dE = 0.5 * ca.dot(qd, ca.mtimes(M, qd)) - 0.5 * ca.dot(qd_plus, ca.mtimes(M, qd_plus))
    return ca.Function("touchdown", [q, qd], [qd_plus, Lam, w_imp - sw, dE], ["q", "qd"],
                       ["qd_plus", "Lambda", "P_stance", "dE"])


def double_support_functions(model: PlanarModel, foot: SwingFoot) -> dict[str, ca.Function]:
    """The double-support model as CasADi functions (SI units, world frame):

    * ``sole(q) -> (phi, J)``: the sole's ``(x_h, z_h, z_t)`` (m) and its Jacobian (3 x n);
    * ``ds_dynamics(q, qd, tau, phi0, alpha) -> (qdd, lam)``: the closed chain's accelerations
      and constraint forces ``(f_x, f_zh, f_zt)`` (N);
    * ``ds_wrenches(q, qd, qdd, lam) -> (w_stance, w_swing, w_total)``: ground wrenches
      ``(n_y, f_x, f_z)`` about the world origin;
    * ``ds_plant_step(xp, v, dt, phi0, alpha) -> xp_next``: the closed chain with the motor model
      ``tau' = v - K tau``, one RK4 step with v held;
    * ``touchdown(q, qd) -> (qd_plus, Lambda, P_stance, dE)``: :func:`impact_function`.
    """
    n = model.n
    s = model.sym
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    phi = sole_expr(model, foot)
    J = ca.jacobian(phi, q)
    tau = ca.SX.sym("tau", n)
    phi0, alpha = ca.SX.sym("phi0", 3), ca.SX.sym("alpha")
    lam = ca.SX.sym("lam", 3)
    qdd_c, lam_c = constrained_dynamics_expr(model, foot, q, qd, tau, phi0, alpha)
    w_total = s["wrench"]
    w_sw = swing_wrench_expr(model, foot, lam)
    K = s["K"]
    ds_dyn = ca.Function("ds_dynamics", [q, qd, tau, phi0, alpha], [qdd_c, lam_c],
                         ["q", "qd", "tau", "phi0", "alpha"], ["qdd", "lam"])
    xp, v, h = ca.SX.sym("xp", 3 * n), ca.SX.sym("v", n), ca.SX.sym("dt")

    def rhs(x: ca.SX) -> ca.SX:
        qq, vv, tt = x[:n], x[n:2 * n], x[2 * n:]
        return ca.vertcat(vv, ds_dyn(qq, vv, tt, phi0, alpha)[0], v - K * tt)

    return {
        "sole": ca.Function("sole", [q], [phi, J], ["q"], ["phi", "J"]),
        "ds_dynamics": ds_dyn,
        "ds_wrenches": ca.Function("ds_wrenches", [q, qd, qdd, lam], [w_total - w_sw, w_sw, w_total],
                                   ["q", "qd", "qdd", "lam"], ["w_stance", "w_swing", "w_total"]),
        "ds_plant_step": ca.Function("ds_plant_step", [xp, v, h, phi0, alpha], [rk4_step(rhs, xp, h)],
                                     ["xp", "v", "dt", "phi0", "alpha"], ["xp_next"]),
        "touchdown": impact_function(model, foot),
    }
