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

**The law's gains** (``runtime.params.CAPTURE_DEFAULTS``; scenario ``controller.capture``):

* ``cp_lam`` = 20 1/s (``lam``): the pole of ``y = h + h'/lam_c``. A capture point may
  approach its bound at a speed ``h'`` it can shed within about ``1/lam_c`` = 50 ms;
  the same rate as the joint-limit conditions, well above the pendulum's ``omega0`` of
  about 3 1/s, so the condition acts on the fast (momentum) time scale and not on the
  pendulum's own.
* ``cp_rate`` = 45 1/s (``rate``): outside (after a push) the row asks ``y' <= -cp_rate y``
  (inside it asks the predictive ``y + dt y' <= 0``). The flywheel effect of the limbs is
  worth ``exp(-omega0 t)`` less the later it comes, so the recovery is asked for fast; it
  is a soft row, so an impossible rate costs slack, not feasibility.
* ``cp_inset`` = 0.02 m (``inset``): the capture point is kept this far inside the ZMP
  interval, so that the ZMP has room to stop the CoM when the limbs' range is spent.
* ``cp_alpha`` = 0.5 (``alpha``): the kept quantity ``xi + alpha L/(m c_z omega0)``. With
  ``alpha = 1`` (the momentum stored in the limbs counted fully: stopping them can only
  give it back) the law spends no range on the capture point's rate; with 0 it ignores
  that the limbs must stop; halfway keeps both.
* ``cp_hold`` = 0.03 m (``hold``): the nominal's posture feedback fades out while the
  invariance function is within 30 mm of violated, and is off while it is violated
  (:func:`held_nominal`).

**The law's weights** (scenario ``controller.capture.weights``, joint -> weight; without them
the weights of law (17), ``controller.weights``) are the diagonal of W in the QP's
``z = W^-1 (u - u0)``: a larger weight makes a joint cheaper to use. Law (17)'s (arms 15)
let the greedy QP spend the elbow's range first and bend the stance knee under the trunk
until its motor saturates; the bundled one-leg scenarios carry weights chosen like the gains
(on the training scenarios only, with the gains fixed; see the README).

The gains were chosen on two training scenarios only, ``one_leg_push_midfoot_train`` and
``one_leg_push_train`` (the two postures with the push at the head at t = 2.5 s): a
random search over ``alpha`` in {0.25, 0.5, 0.75, 1}, ``rate`` in {10, ..., 60},
``lam`` in {10, ..., 40}, ``inset`` in {0.02, ..., 0.08} and ``hold`` in {0, 0.01, 0.03,
0.1} for the largest sum of the two training push limits (ZMP inside to 0.1 mm, no joint
position limit crossed); the reported scenarios ``one_leg_push`` and
``one_leg_push_midfoot`` played no part in the choice.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from zmpguard.codegen.model import PlanarModel
from zmpguard.codegen.rates import affine_rate, jerk_coordinates

__all__ = ["capture_point_expr", "centroidal_momentum_expr", "capture_functions", "capture_rates", "held_nominal",
           "ground_clearance_expr", "planar_body_point_heights", "spatial_momentum_expr", "spatial_capture_of_momentum", "spatial_capture_functions",
           "body_point_heights"]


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
    """``capture_rates(q, qd, qdd, lam_c, lo, hi, alpha) -> (xi, omega0, y_lo, g_lo, k_lo, y_hi, g_hi, k_hi, xi_a,
    motion)``.

    ``xi`` the capture point (m), ``omega0`` (1/s). The condition is on
    ``xi_a = xi + alpha L / (m c_z omega0)`` (m) with ``L`` the centroidal angular momentum
    (:func:`centroidal_momentum_expr`): ``alpha = 0`` is the CoM's capture point; ``alpha = 1``
    counts the momentum stored in the swinging limbs (which must be given back to the
    ground before the robot is at rest: ``xi_1' = omega0 (xi_1 - r) - L/(m c_z)`` does not
    jump when the limbs are accelerated). For the two sides ``h = lo - xi_a``
    and ``h = xi_a - hi`` the invariance functions ``y = h + h'/lam_c`` (m) and their
    rates ``y' = g^T u + k`` along ``x' = (q', q'', u)`` (g: n, m s^3/rad; k: m/s), in the
    linearised coordinates ``x = (q, q', q'')``; all derivatives by CasADi AD. ``motion`` (m) is
    ``|xi - c_x| + |L|/(m c_z omega0)``: the capture point's offset from the CoM (its speed
    ``|c_x'|/omega0``) plus the momentum stored in the limbs, in the same units; 0 at rest."""
    n = model.n
    s = model.sym
    q, qd, qdd, u, x, xdot = jerk_coordinates(model)
    lam = ca.SX.sym("lam_c")
    lo, hi = ca.SX.sym("lo"), ca.SX.sym("hi")
    alpha = ca.SX.sym("alpha")
    xi, omega0 = capture_point_expr(model)
    mass = float(model.description.total_mass)
    # the centroidal momentum L and its scale to a capture-point shift (m): L / (m c_z omega0)
    L, L_scale = centroidal_momentum_expr(model), mass * s["com"][1] * omega0
    xi_a = xi + alpha * L / L_scale
    outs: list = [xi, omega0]
    zero = ca.SX.zeros(n)
    for h in (lo - xi_a, xi_a - hi):
        hd = ca.substitute(ca.jtimes(h, x, xdot), u, zero)  # h depends on (q, q'): h' has no u
        y = h + hd / lam
        G, kappa = affine_rate(y, x, xdot, u)
        outs += [y, G.T, kappa]
    # how far the body is from rest, in the capture point's units: the CoM's share
    # |xi - c_x| = |c_x'|/omega0 and the limbs' |L|/(m c_z omega0) (both 0 at rest)
    motion = ca.fabs(xi - s["com"][0]) + ca.fabs(L) / L_scale
    outs += [xi_a, motion]
    return ca.Function("capture_rates", [q, qd, qdd, lam, lo, hi, alpha], outs,
                       ["q", "qd", "qdd", "lam_c", "lo", "hi", "alpha"],
                       ["xi", "omega0", "y_lo", "g_lo", "k_lo", "y_hi", "g_hi", "k_hi", "xi_a", "motion"])


def planar_body_point_heights(model: PlanarModel) -> list[ca.SX]:
    """Heights ``z_p(q)`` (m, world) of the body points off the stance foot, each point once:
    the named points and the joint origins except the stance foot's and the stance joint's
    (as in the summary's ground check). A joint origin that is also a named point of its
    parent link (a knee that is the thigh's ``knee`` point) is listed once. Used by the
    failure criterion (:func:`ground_clearance_expr`) and the controller's ground-clearance
    rows (:mod:`zmpguard.codegen.control`)."""
    from zmpguard.codegen.model import point_expr

    desc = model.description
    kin = model.sym["kin"]
    root = set((desc.links[0].points or {}).keys()) if hasattr(desc.links[0], "points") else set()
    zs = [point_expr(desc, kin, p)[1] for p in desc.point_names() if p not in root]
    for i in range(2, len(desc.links)):
        lk = desc.links[i]
        parent = next((pl for pl in desc.links if pl.name == lk.parent), None)
        org = np.asarray(lk.joint.origin, float) if lk.joint is not None else None
        named = [np.asarray(c, float) for c in (parent.points or {}).values()] if parent is not None else []
        if org is not None and any(np.allclose(org, c, rtol=0.0, atol=1e-12) for c in named):
            continue  # the parent's named point at this joint is in the list already
        zs.append(kin.origin[i][1])
    return zs


def ground_clearance_expr(model: PlanarModel, horizon: ca.SX) -> ca.SX:
    """The least predicted height (m) over the body points off the stance foot
    (:func:`planar_body_point_heights`), ``min_p (z_p + horizon z_p')`` (``horizon`` in s): below 0,
    a point is about to touch the ground (a failure of the welded-foot model, judged by the
    run's summary)."""
    s = model.sym
    q, qd = s["q"], s["qd"]
    zs = planar_body_point_heights(model)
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


def held_nominal(u_nom: ca.SX, qd: ca.SX, qdd: ca.SX, KD: ca.SX, KA: ca.SX, cp_y: ca.SX, hold: ca.SX,
                 on: ca.SX, motion: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The nominal jerk of ``law: capture``: ``(u, s)`` with ``u = s u_nom + (1 - s) u_hold``.

    ``u_hold = -K_A q'' - K_D q'`` is the jerk-form nominal with the posture target at the
    current posture (the desired motion frozen: the joints are brought to rest where they
    are, with the nominal's own damping poles). The blend ``s = clip(-cp_y / hold, 0, 1)``
    (``cp_y`` the capture condition's invariance function, m; ``hold`` m) is 1 while the
    capture point is at least ``hold`` inside its interval and 0 once it is on or beyond it.
    The hold is also released as the body comes to rest (``motion``, m, :func:`capture_rates`), ``s = max(clip(-cp_y / hold, 0, 1), clip(1 - motion / hold, 0, 1))``: a robot
    that came to rest with its capture point on the bound is captured, and without the
    release the frozen posture target would keep it there for good (the soft capture row
    alone never moves it back inside).

    Why: after a push the capture row spends the swinging limbs' range (trunk, arms, swing
    leg) to bring the capture point back; the greedy nominal meanwhile pulls every joint back
    towards the desired posture, and returning a limb gives the momentum back
    (``xi' = omega0 (xi - r) - L'/(m c_z omega0)``): the nominal and the soft capture row then
    fight, and the stiffer nominal wins once the limbs are at their limits. Holding the
    posture while the robot is not captured lets the capture point drift inward on its own
    (with the ZMP at the edge, ``xi - r`` grows like ``exp(omega0 t)`` once positive); the
    return to the desired posture then resumes as the capture point comes inside, at the
    pace the capture row allows. ``hold = 0`` (or ``on`` false) leaves ``u_nom`` unchanged.
    ``s`` is a function of the state alone (the compiled step keeps no memory)."""
    h = ca.if_else(hold > 0, hold, 1.0)
    blend = ca.fmax(ca.fmin(ca.fmax(-cp_y / h, 0), 1), ca.fmin(ca.fmax(1 - motion / h, 0), 1))
    s = ca.if_else(ca.logic_and(on, hold > 0), blend, 1)
    u_hold = -KA * qdd - KD * qd
    return s * u_nom + (1 - s) * u_hold, s


# ----------------------------------------------------------------------------- 3-D
#
# The same construction for a spatial robot on one sole (zmpguard.codegen.spatial), with the capture
# point a 2-vector on the ground. With c the CoM, P = m c' the linear momentum and L = H_O - c x P the
# angular momentum about the CoM (H_O about the world origin), the moment balance about the ZMP p
# (c_z about constant) gives c_x'' = omega0^2 (c_x - p_x) - L_y'/(m c_z) and
# c_y'' = omega0^2 (c_y - p_y) + L_x'/(m c_z), so the kept capture point is
#
#     xi_a = c_xy + P_xy / (m omega0) + alpha (L_y, -L_x) / (m c_z omega0),
#
# the planar law's xi + alpha L/(m c_z omega0) on each horizontal axis (L_y turns +z toward +x, as
# the planar L does). Every quantity comes from the momentum and the ground wrench the model already
# has: (P, H_O) = A_O(q) q' with A_O = d wrench / d q'' (the ground wrench is the rate of the momentum
# plus gravity, so its sensitivity to q'' is the momentum matrix; model.sym["Gw"]), and the momentum's
# own rates are the wrench's: P' = f - m g e_z, H_O' = n_O - m g c x e_z (Newton-Euler of the whole
# body, the ground the only contact). The capture condition's rates follow by AD through these.


def spatial_momentum_expr(model: Any) -> tuple[ca.SX, ca.SX]:
    """``(P, H_O)`` as SX in the model's ``q, qd``: the linear momentum (kg m/s, world) and the
    angular momentum about the world origin (kg m^2/s), ``A_O(q) q'`` with ``A_O`` the ground
    wrench's gradient in ``q''`` (the composite pass's ``G_w``)."""
    h = ca.mtimes(model.sym["Gw"], model.sym["qd"])
    return h[:3], h[3:]


def spatial_capture_of_momentum(mass: float, gravity: float) -> ca.Function:
    """``capture_of_momentum(c, h, w, w_dot0, lam_c, alpha) -> (xi, omega0, xi_a, Y, J_w, k, motion, L)``.

    Inputs: the CoM ``c`` (3, m), the momentum ``h = (P, H_O)`` (6), the ground wrench
    ``w = (f, n_O)`` (6, about the world origin), its rate at ``u = 0`` ``w_dot0`` (6), the pole
    ``lam_c`` (1/s) and ``alpha``. Outputs: the capture point ``xi = c_xy + P_xy/(m omega0)`` (2, m),
    ``omega0 = sqrt(g / c_z)`` (1/s), the kept ``xi_a`` (2, m, see above), ``Y = xi_a + xi_a'/lam_c``
    (2, m; the per-edge invariance functions are ``e_i . Y - b_i``), and the rate
    ``Y' = J_w w' + k`` along the motion: ``J_w = dY/dw`` (2 x 6) and ``k`` (2, m/s) the rest with
    ``w' = w_dot0`` (so with ``w' = G_w u + w_dot0``, ``Y' = (J_w G_w) u + (J_w w_dot0 + k0)``; ``k``
    already includes ``J_w w_dot0``). ``motion`` (m): ``|xi - c_xy| + |L_xy|/(m c_z omega0)``, 0 at
    rest; ``L`` (3) the angular momentum about the CoM. Every derivative by CasADi AD."""
    m, g = float(mass), float(gravity)
    c, h, w, wd = ca.SX.sym("c", 3), ca.SX.sym("h", 6), ca.SX.sym("w", 6), ca.SX.sym("w_dot0", 6)
    lam, alpha = ca.SX.sym("lam_c"), ca.SX.sym("alpha")
    P, H = h[:3], h[3:]
    ez = ca.SX([0.0, 0.0, 1.0])
    L = H - _cross3(c, P)
    omega0 = ca.sqrt(g / c[2])
    scale = m * c[2] * omega0
    xi = c[:2] + P[:2] / (m * omega0)
    xi_a = xi + alpha * ca.vertcat(L[1], -L[0]) / scale
    z = ca.vertcat(c, h)
    zdot = ca.vertcat(P / m, w[:3] - m * g * ez, w[3:] - m * g * _cross3(c, ez))
    Y = xi_a + ca.mtimes(ca.jacobian(xi_a, z), zdot) / lam
    J_w = ca.jacobian(Y, w)
    k = ca.mtimes(ca.jacobian(Y, z), zdot) + ca.mtimes(J_w, wd)
    motion = ca.norm_2(xi - c[:2]) + ca.norm_2(L[:2]) / scale
    return ca.Function("capture_of_momentum", [c, h, w, wd, lam, alpha],
                       [xi, omega0, xi_a, Y, J_w, k, motion, L],
                       ["c", "h", "w", "w_dot0", "lam_c", "alpha"],
                       ["xi", "omega0", "xi_a", "Y", "J_w", "k", "motion", "L"])


def _cross3(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def body_point_heights(model: Any) -> ca.SX:
    """The heights z (m) of a spatial robot's body points off the sole, as SX in the model's ``q``:
    the named points but the sole's own, and the joint origins but the first joint's (fixed on the
    sole). The failure criterion's ground clearance is ``min (z + horizon z')`` over them (the
    planar :func:`ground_clearance_expr`); empty (0 x 1) when there is none."""
    desc = model.description
    names = desc.point_names()
    root = set(desc.links[0].points or {})
    pts = model.sym["points"]
    cols = [k for k, nm in enumerate(names) if nm not in root]
    cols += [len(names) + i for i in range(1, len(desc.links) - 1)]
    return ca.vertcat(*[pts[2, k] for k in cols]) if cols else ca.SX(0, 1)


def spatial_capture_functions(model: Any) -> dict[str, ca.Function]:
    """Functions for export of a spatial build: ``capture_point(q, qd) -> (xi (2), omega0, L (3))``
    (m, 1/s, kg m^2/s: the capture point of the whole-body CoM and the angular momentum about it)."""
    s = model.sym
    q, qd = s["q"], s["qd"]
    P, H = spatial_momentum_expr(model)
    f = spatial_capture_of_momentum(model.description.total_mass, model.description.gravity)
    z6 = ca.SX.zeros(6)
    out = f(s["com"], ca.vertcat(P, H), z6, z6, 1.0, 0.0)
    return {"capture_point": ca.Function("capture_point", [q, qd], [out[0], out[1], out[7]], ["q", "qd"],
                                         ["xi", "omega0", "L"])}
