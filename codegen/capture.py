"""The capture point of the whole-body CoM and its invariance condition (symbolic side).

**Capture point.** With ``c = (c_x, c_z)`` the whole-body CoM (m, world frame) and
``omega0 = sqrt(g / c_z)`` (1/s) the rate of the linear inverted pendulum at the
current CoM height, the capture point (divergent component of motion) is

    xi = c_x + c_x' / omega0        (m, world x on the ground).

From the moment balance about the ZMP ``r`` (the ground force has no moment there)
with ``c_z`` about constant, ``c_x'' = omega0^2 (c_x - r) - L'/(m c_z)`` where ``L`` is
the centroidal angular momentum about +y (the sign convention of the joints: a
positive rate turns +z toward +x). Hence

    xi' = omega0 (xi - r) - L' / (m c_z omega0) .

With the ZMP held anywhere on the foot ``[y_l, y_u]`` and no angular momentum
exchanged, ``xi`` moves away from the ZMP at the rate ``omega0``: a capture point
outside the foot diverges (the ZMP cannot be put beyond it), one inside can be held
(``r = xi``). So ``y_l <= xi <= y_u`` is the viability condition of the pendulum;
the whole body can move ``xi`` further only through ``L'`` (swinging arms, trunk),
a bounded reserve. This is the quantity :mod:`zmpguard.codegen.control` keeps
inside the support under ``law: capture`` and logs every step (the failure
criterion of :mod:`zmpguard.runtime.failure`).

**Relative degree.** ``xi`` depends on ``(q, q')``, ``xi'`` on ``q''``, and ``xi''`` is
affine in ``u = q'''``: relative degree 2. The condition ``h = y_l - xi <= 0`` (and
``h = xi - y_u <= 0``) is kept through the invariance function of relative degree one

    y = h + h' / lam_c        (m),

the output of the cascade ``h_2 = h' + lam_c h`` scaled by ``1/lam_c``: its impulse
response ``exp(-lam_c t)`` is positive, so ``y <= 0`` for all t keeps ``h <= 0`` from
every state with ``h <= 0`` and ``y <= 0``. Its rate ``y' = G u + kappa`` is affine in
u; ``G`` and ``kappa`` are CasADi AD derivatives (no formula typed in).
"""

from __future__ import annotations

import casadi as ca

from zmpguard.codegen.model import PlanarModel

__all__ = ["capture_point_expr", "centroidal_momentum_expr", "capture_functions", "capture_rates",
           "ground_clearance_expr"]


def capture_point_expr(model: PlanarModel, q: ca.SX | None = None, qd: ca.SX | None = None) -> tuple[ca.SX, ca.SX]:
    """``(xi, omega0)`` as SX in the model's ``q, qd`` (m, 1/s): the capture point of
    the whole-body CoM and the pendulum rate ``sqrt(g / c_z)`` at the current CoM height."""
    s = model.sym
    q0, qd0 = s["q"], s["qd"]
    com = s["com"]
    cx, cz = com[0], com[1]
    cxd = ca.jtimes(cx, q0, qd0)
    g = float(model.description.gravity)
    omega0 = ca.sqrt(g / cz)
    xi = cx + cxd / omega0
    if q is not None or qd is not None:
        xi, omega0 = (ca.substitute(e, ca.vertcat(q0, qd0), ca.vertcat(q if q is not None else q0,
                                                                        qd if qd is not None else qd0))
                      for e in (xi, omega0))
    return xi, omega0


def centroidal_momentum_expr(model: PlanarModel) -> ca.SX:
    """The angular momentum of the whole body about its CoM, about +y (kg m^2/s; positive turns
    +z toward +x, the joints' sense), as SX in ``q, qd``:
    ``L = sum_i [m_i ((z_i - c_z) x_i' - (x_i - c_x) z_i') + I_i theta_i']`` over the links' CoMs."""
    desc = model.description
    s = model.sym
    q, qd, kin = s["q"], s["qd"], s["kin"]
    c = s["com"]
    L = ca.SX(0)
    for i, lk in enumerate(desc.links):
        if lk.mass == 0 and lk.inertia == 0:
            continue
        x, z = kin.com[i][0], kin.com[i][1]
        xd, zd = ca.jtimes(x, q, qd), ca.jtimes(z, q, qd)
        L = L + lk.mass * ((z - c[1]) * xd - (x - c[0]) * zd) + lk.inertia * ca.jtimes(kin.theta[i], q, qd)
    return L


def capture_rates(model: PlanarModel) -> ca.Function:
    """``capture_rates(q, qd, qdd, lam_c, lo, hi, alpha) -> (xi, omega0, y_lo, g_lo, k_lo, y_hi, g_hi, k_hi, xi_a)``.

    ``xi`` the capture point (m), ``omega0`` (1/s). The condition is on
    ``xi_a = xi + alpha L / (m c_z omega0)`` (m) with ``L`` the centroidal angular momentum
    (:func:`centroidal_momentum_expr`): ``alpha = 0`` is the CoM's capture point; ``alpha = 1``
    counts the momentum stored in the swinging limbs (which must be given back to the
    ground before the robot is at rest: ``xi_1' = omega0 (xi_1 - r) - L/(m c_z)`` does not
    jump when the limbs are accelerated). For the two sides ``h = lo - xi_a``
    and ``h = xi_a - hi`` the invariance functions ``y = h + h'/lam_c`` (m) and their
    rates ``y' = g^T u + k`` along ``x' = (q', q'', u)`` (g: n, m s^3/rad; k: m/s), in the
    linearised coordinates ``x = (q, q', q'')``; all derivatives by CasADi AD."""
    n = model.n
    s = model.sym
    q, qd, qdd, u = s["q"], s["qd"], s["qdd"], s["u"]
    x = ca.vertcat(q, qd, qdd)
    xdot = ca.vertcat(qd, qdd, u)
    lam = ca.SX.sym("lam_c")
    lo, hi = ca.SX.sym("lo"), ca.SX.sym("hi")
    alpha = ca.SX.sym("alpha")
    xi, omega0 = capture_point_expr(model)
    mass = float(model.description.total_mass)
    xi_a = xi + alpha * centroidal_momentum_expr(model) / (mass * s["com"][1] * omega0)
    outs: list = [xi, omega0]
    zero = ca.SX.zeros(n)
    for h in (lo - xi_a, xi_a - hi):
        hd = ca.substitute(ca.jtimes(h, x, xdot), u, zero)  # h depends on (q, q'): h' has no u
        y = h + hd / lam
        yd = ca.jtimes(y, x, xdot)
        G = ca.jacobian(yd, u)
        kappa = ca.substitute(yd - ca.mtimes(G, u), u, zero)
        outs += [y, G.T, kappa]
    outs.append(xi_a)
    return ca.Function("capture_rates", [q, qd, qdd, lam, lo, hi, alpha], outs,
                       ["q", "qd", "qdd", "lam_c", "lo", "hi", "alpha"],
                       ["xi", "omega0", "y_lo", "g_lo", "k_lo", "y_hi", "g_hi", "k_hi", "xi_a"])


def ground_clearance_expr(model: PlanarModel, horizon: ca.SX) -> ca.SX:
    """The least predicted height (m) over the body points off the stance foot,
    ``min_p (z_p + horizon z_p')`` (``horizon`` in s): below 0, a point is about to touch
    the ground (a failure of the welded-foot model, judged by the run's summary).
    The points are the named points and joint origins except the stance foot's and the
    stance joint's (as in the summary's ground check)."""
    from zmpguard.codegen.model import point_expr

    desc = model.description
    s = model.sym
    q, qd, kin = s["q"], s["qd"], s["kin"]
    root = set((desc.links[0].points or {}).keys()) if hasattr(desc.links[0], "points") else set()
    zs = [point_expr(desc, kin, p)[1] for p in desc.point_names() if p not in root]
    zs += [kin.origin[i][1] for i in range(2, len(desc.links))]
    if not zs:
        return ca.SX(1e9)
    pred = [z + horizon * ca.jtimes(z, q, qd) for z in zs]
    out = pred[0]
    for e in pred[1:]:
        out = ca.fmin(out, e)
    return out


def capture_functions(model: PlanarModel) -> dict[str, ca.Function]:
    """Functions for export: ``capture_point(q, qd) -> (xi, omega0)`` (m, 1/s)."""
    q, qd = model.sym["q"], model.sym["qd"]
    xi, omega0 = capture_point_expr(model)
    return {"capture_point": ca.Function("capture_point", [q, qd], [xi, omega0], ["q", "qd"], ["xi", "omega0"])}
