"""The backup's controllers: the step (swing) and double support, as CasADi functions.

Both are invariance controllers in the paper's linearised coordinates (jerk ``u = q'''``
with the motor model ``tau' + K tau = v``, Sec. IV-A), with one small QP over the same
solver as the one-foot controller (:mod:`zmpguard.codegen.qp`, relaxation phases of
:func:`zmpguard.codegen.control.qp_phases`). The joints split into the *dependent* ones
``D`` (the three nearest the swing foot, :class:`~zmpguard.codegen.double_support.SwingFoot`)
and the others ``I``.

**Swing** (``swing_controller``): the stance foot alone carries the robot (the welded plant of
:mod:`zmpguard.codegen.control`) while the swing sole ``phi = (x_h, z_h, z_t)`` follows a
trajectory ``phi_d(t)`` exactly: ``phi''' = J u + kappa`` (AD), and the nominal

    phi'''_cmd = phi'''_d + KA_f (phi''_d - phi'') + KD_f (phi'_d - phi') + KP_f (phi_d - phi)

fixes ``u_D = J_D^-1 (phi'''_cmd - kappa - J_I u_I)``; the joints ``I`` track a posture in
jerk form (Sec. IV-B). The correction ``u = u_nom + z`` moves every joint but the stepping
ankle (``w`` weighs them, the stepping leg's included), and the ankle follows so that the sole's pitch
``z_t - z_h`` keeps its nominal jerk exactly (the sole lands flat); the sole's position is the
nominal's and gives way to the conditions (a motor at its limit slows the step rather than tipping
the stance foot). Conditions: the stance
foot's ZMP inside ``[y_l, y_u]`` (as moments, ``r = -n_y / f_z``), its load and friction, the
joint position limits (the invariance function of relative degree one of
:func:`zmpguard.codegen.control.condition_rates`), the motor torque limits.

**Double support** (``ds_controller``): the closed chain of
:mod:`zmpguard.codegen.double_support` (with the plant's Baumgarte rate). Its linearised
state is ``(q, q', q'', lam)``, its input ``(u, lam')``: ``u`` must keep the constraint's
acceleration ``c = phi'' + 2 alpha phi' + alpha^2 (phi - phi0)`` at zero (``c' = J u + kappa_c
= 0`` fixes ``u_D``), and ``lam'`` (3, the load's distribution between the feet, which the
motion leaves free) is the rest of the 8 motor inputs: ``v = d/dt (tau_RNEA - J^T lam) + K tau``.
The nominal tracks a posture with ``u_I`` and drives the load toward the static split
``lam_ref``: the swing sole takes the share ``beta = (c_x - s_c) / (w_c - s_c)`` (clipped to
``[beta_min, 1 - beta_min]``) of the whole ground force, centred on it (``s_c``, ``w_c`` the
soles' centres, ``c_x`` the CoM), ``lam'_nom = k_lam (lam_ref - lam)``. Conditions, each
foot: centre of pressure inside the foot less the margin, vertical load >= ``f_min``,
``|f_x| <= mu f_z``; the joint position and torque limits. The total centre of pressure
(logged ``r``) lies in the hull of the soles whenever each foot's does.

Switching is predictive (the condition holds at the next sample, ``y + dt y' <= 0``), as in the
one-foot controller; priorities (:data:`TORQUE_LEVEL` ...): the motors' torque limits (1), each
foot's contact (2), the joint limits and, in the swing, the sole's position (3). The motors come
first because a motor gives at most its effort limit whatever the QP asks (the plants saturate): a
plan that relaxes a torque row is not the motion the robot makes, while one that relaxes a contact
row says by how much, least squares, the foot's condition gives way.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca

from zmpguard.codegen.capture import capture_point_expr, centroidal_momentum_expr, held_nominal
from zmpguard.codegen.control import CAPTURE_LEVEL, qp_phases, normalised_rows
from zmpguard.codegen.double_support import (SwingFoot, constrained_dynamics_expr, double_support_functions,
                                             sole_expr, swing_wrench_expr)
from zmpguard.codegen.integrators import rk4_step
from zmpguard.codegen.model import PlanarModel
from zmpguard.codegen.qp import BIG, select
from zmpguard.runtime.params import layout_size
from zmpguard.runtime.params import split as _split

__all__ = ["step_param_layout", "step_log_layout", "step_des_layout", "step_controller_function", "step_controller_parts", "EQ_BAND", "capture_terms",
           "TORQUE_LEVEL", "CONTACT_LEVEL", "JOINT_LEVEL", "SOLE_LEVEL",
           "step_functions", "stand_residual_function", "sole_rates_function"]


#: an equality row ``g^T z = 0`` enters the QP as the band ``|g_hat^T z| <= EQ_BAND`` (``g_hat`` the unit
#: row in the QP's scaled variables): with ``lo = hi`` the dual active-set method, once one side is
#: active, can find the opposite side violated by round-off (1e-10 with large multipliers), whose normal
#: is dependent on the active one, and end as infeasible; the band keeps the two sides apart. Its
#: effect on the constraint's jerk is below 1e-7 of a unit correction
EQ_BAND = 1.0e-7

#: the rows' priority levels (0: exact; relaxation phase k makes the rows of levels above 3 - k soft,
#: :func:`zmpguard.codegen.control.qp_phases`): the joint position and speed limits and the swing sole's
#: position give way first (the step slows or shortens), then each foot's contact, the motors' torque
#: limits last (a motor gives at most its effort limit, so a plan past it is not the robot's motion)
TORQUE_LEVEL, CONTACT_LEVEL, JOINT_LEVEL, SOLE_LEVEL = 1, 2, 3, 3

def capture_terms(model: PlanarModel, omega: ca.SX, alpha: ca.SX, lo: ca.SX, hi: ca.SX, lam: ca.SX) -> dict[str, ca.SX]:
    """The backup's capture point and its condition, as SX in the model's ``(q, q', q'')``:

    ``xi_a = c_x + c_x'/omega + alpha L omega / (m g)`` (m), the capture point of the pendulum of
    constant rate ``omega`` (1/s; height ``g / omega^2``) with the share ``alpha`` of the centroidal
    angular momentum ``L`` (:func:`zmpguard.codegen.capture.centroidal_momentum_expr`), and for the
    sides ``h = lo - xi_a``, ``h = xi_a - hi`` the invariance functions ``y = h + h'/lam`` (``y_lo``,
    ``y_hi``, m; relative degree one in the jerk). ``motion = |c_x'|/omega + |L| omega/(m g)`` (m, 0
    at rest).

    Why a constant rate: ``law: capture`` uses ``omega0 = sqrt(g / c_z)`` at the current height,
    whose capture point improves as the CoM drops (``d xi / d c_z = c_x' / (2 c_z omega0)``) and,
    through the condition's rates, as it accelerates downward. Driven hard (a step's capture point
    far outside the foot), the condition then bends the stance knee until the foot unloads. With
    ``omega`` fixed, falling earns nothing; the height is the posture's business."""
    s = model.sym
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    x, xdot = ca.vertcat(q, qd), ca.vertcat(qd, qdd)
    cx = s["com"][0]
    cxd = ca.jtimes(cx, q, qd)
    mg = float(model.description.total_mass) * float(model.description.gravity)
    L = centroidal_momentum_expr(model)
    xi_a = cx + cxd / omega + alpha * L * omega / mg
    out = {"xi_a": xi_a, "motion": ca.fabs(cxd) / omega + ca.fabs(L) * omega / mg}
    for name, h in (("y_lo", lo - xi_a), ("y_hi", xi_a - hi)):
        out[name] = h + ca.jtimes(h, x, xdot) / lam  # h(q, q'): h' is affine in q''
    return out


def step_param_layout(n: int) -> list[tuple[str, int]]:
    """The run-time parameters of both backup controllers (``ps``; SI units):
    ``KP, KD, KA`` posture gains of the joints ``I`` (1/s^3, 1/s^2, 1/s; entries of ``D`` unused),
    ``w`` QP weights (diagonal of W, > 0; ``D`` used in the swing only), ``w_lam`` the weight of ``lam'``,
    ``KPf, KDf, KAf`` (3 each) the swing sole's gains, ``y_l, y_u`` the stance foot's admissible
    ZMP interval (m), ``sw_margin`` (m) the swing sole's centre-of-pressure margin,
    ``f_min`` (N) the least vertical load of each foot, ``mu`` friction,
    ``phi0`` (3, m) the held sole, ``alpha`` (1/s) Baumgarte's rate, ``dt`` (s),
    ``q_lo, q_hi`` (rad), ``tau_max`` (N m), ``lam_q`` (1/s) the joint-limit invariance rate,
    ``qd_max`` (rad/s) and ``lam_v`` (1/s) the speed limits and their rate,
    ``k_lam`` (1/s) and ``beta_min`` the load distribution's nominal, ``sing_tol``, ``on`` (0:
    nominal only); ``wf`` the metric of the nominal's projection onto the sole's rows (the joints
    that move the sole there: the stepping leg in the swing), ``held`` (n, 0 or 1) the joints whose
    posture nominal is held while the capture point is not kept; the capture point's condition
    (``cp_lam``, ``cp_rate`` 1/s, ``cp_alpha``, ``cp_hold`` m, as in ``law: capture``) on
    ``[cp_lo, cp_hi]`` (m: the stance foot in the swing, the hull of both soles in double
    support, each less the inset), with the pendulum rate ``cp_omega`` (1/s) held constant
    (:func:`capture_terms`)."""
    return [("KP", n), ("KD", n), ("KA", n), ("w", n), ("w_lam", 1), ("KPf", 3), ("KDf", 3), ("KAf", 3),
            ("y_l", 1), ("y_u", 1), ("sw_margin", 1), ("f_min", 1), ("mu", 1), ("phi0", 3), ("alpha", 1),
            ("dt", 1), ("q_lo", n), ("q_hi", n), ("tau_max", n), ("lam_q", 1), ("qd_max", n), ("lam_v", 1), ("k_lam", 1), ("beta_min", 1),
            ("sing_tol", 1), ("on", 1), ("wf", n), ("held", n), ("cp_lam", 1), ("cp_rate", 1), ("cp_alpha", 1), ("cp_hold", 1),
            ("cp_lo", 1), ("cp_hi", 1), ("cp_omega", 1)]


def step_des_layout(n: int) -> list[tuple[str, int]]:
    """The desired sample of both controllers: the posture ``(q_d, q'_d, q''_d, q'''_d)`` (4n) and
    the swing sole's ``(phi_d, phi'_d, phi''_d, phi'''_d)`` (12; unused in double support)."""
    return [("q", n), ("qd", n), ("qdd", n), ("qddd", n), ("phi", 3), ("phid", 3), ("phidd", 3), ("phiddd", 3)]


def step_log_layout(n: int) -> list[tuple[str, int]]:
    """Per step: ``r`` the total centre of pressure (m, world x), ``cop_s``/``cop_sw`` each foot's
    (m; the swing sole's 0 in the swing), ``fz_s, fz_sw, fx_s, fx_sw`` the feet's ground forces (N),
    ``phase`` the QP's relaxations (0 none, 4: nominal), ``need`` 1 when a condition was imposed,
    ``xi`` the capture point (m), ``omega0`` (1/s), ``qdd`` (rad/s^2), ``u`` the applied jerk,
    ``lam`` the sole's forces (N), ``v`` the motor input, ``phi`` the sole (m), ``xi_f`` the kept
    capture point ``xi + cp_alpha L / (m c_z omega0)`` (m), ``cp_y`` its condition's invariance
    function (m, > 0: violated), ``hold`` the nominal's blend (1: the posture, 0: held)."""
    return [("r", 1), ("cop_s", 1), ("cop_sw", 1), ("fz_s", 1), ("fz_sw", 1), ("fx_s", 1), ("fx_sw", 1),
            ("phase", 1), ("need", 1), ("xi", 1), ("omega0", 1), ("qdd", n), ("u", n), ("lam", 3), ("v", n),
            ("phi", 3), ("xi_f", 1), ("cp_y", 1), ("hold", 1)]


def step_controller_function(model: PlanarModel, foot: SwingFoot, ds: bool) -> ca.Function:
    """``swing_controller`` (``ds`` False) or ``ds_controller`` (True):
    ``(xp, des, ps) -> (v, log)`` (module docstring; layouts :func:`step_param_layout`,
    :func:`step_des_layout`, :func:`step_log_layout`)."""
    n = model.n
    pre, post, nz, levels = step_controller_parts(model, foot, ds)
    m = len(levels)
    name = "ds" if ds else "swing"
    qp = qp_phases(nz, m, levels)
    xp_m = ca.MX.sym("xp", 3 * n)
    des_m = ca.MX.sym("des", layout_size(step_des_layout(n)))
    ps_m = ca.MX.sym("ps", layout_size(step_param_layout(n)))
    data_m, need_m, aux_m, lp_m = pre(xp_m, des_m, ps_m)
    v_m, log_m = post(qp(need_m, data_m), aux_m, lp_m, need_m)
    return ca.Function(f"{name}_controller", [xp_m, des_m, ps_m], [v_m, log_m], ["xp", "des", "ps"], ["v", "log"])


def step_controller_parts(model: PlanarModel, foot: SwingFoot, ds: bool) -> tuple[ca.Function, ca.Function, int, list[int]]:
    """The pieces of :func:`step_controller_function`: ``rows(xp, des, ps) -> (data, need, aux, logpre)``
    (the QP's normalised rows in the solver's layout, whether ``z = 0`` violates one, and what the
    output needs), ``apply(res, aux, logpre, need) -> (v, log)`` (the control from the QP's result),
    the number of QP variables and each row's priority level (0: exact, never relaxed)."""
    n = model.n
    s = model.sym
    desc = model.description
    D = [desc.joint_names.index(j) for j in foot.dependent]
    Q, QD, QDD = s["q"], s["qd"], s["qdd"]
    TAU = ca.SX.sym("tau", n)
    LAM = ca.SX.sym("lam", 3)
    U, LD = ca.SX.sym("u", n), ca.SX.sym("lam_dot", 3)
    des = ca.SX.sym("des", layout_size(step_des_layout(n)))
    ps = ca.SX.sym("ps", layout_size(step_param_layout(n)))
    P = _split(ps, step_param_layout(n))
    DS = _split(des, step_des_layout(n))
    X = ca.vertcat(Q, QD, QDD, LAM)
    Xd = ca.vertcat(QD, QDD, U, LD)
    K = s["K"]

    def rate(y: ca.SX) -> ca.SX:
        return ca.jtimes(y, X, Xd)

    phi = sole_expr(model, foot)
    phi_d1 = rate(phi)
    phi_d2 = rate(phi_d1)
    phi_d3 = rate(phi_d2)  # affine in U: J U + kappa
    zero_u = ca.SX.zeros(n)
    if ds:
        alpha = P["alpha"]
        c3 = phi_d3 + 2 * alpha * phi_d2 + alpha**2 * phi_d1  # c' of c = phi'' + 2 a phi' + a^2 (phi - phi0)
        target = ca.SX.zeros(3)
    else:
        c3 = phi_d3
        target = (DS["phiddd"] + P["KAf"] * (DS["phidd"] - phi_d2) + P["KDf"] * (DS["phid"] - phi_d1)
                  + P["KPf"] * (DS["phi"] - phi))
    Ju = ca.jacobian(c3, U)
    kap = ca.substitute(c3, U, zero_u)
    # the posture nominal of every joint (jerk form, Sec. IV-B), projected onto the sole's rows: the
    # jerk nearest to it in the metric diag(wp)^-2 with c' = target (double support: 0, the chain stays
    # closed; the swing: the sole's commanded jerk). Well posed while J has full rank, whatever joint
    # is straight: the whole body shares the sole's task.
    e = (DS["qddd"] + P["KA"] * (DS["qdd"] - QDD) + P["KD"] * (DS["qd"] - QD) + P["KP"] * (DS["q"] - Q))
    # the capture point kept on [cp_lo, cp_hi] (zmpguard.codegen.capture): while it is not, the
    # posture part of the nominal is held (the joints brought to rest where they are), so that no
    # posture motion spends the momentum the capture row needs (law: capture's held nominal)
    C = capture_terms(model, P["cp_omega"], P["cp_alpha"], P["cp_lo"], P["cp_hi"], P["cp_lam"])
    cp_y = ca.fmax(C["y_lo"], C["y_hi"])
    e_held, hold = held_nominal(e, QD, QDD, P["KD"], P["KA"], cp_y, P["cp_hold"], P["on"] > 0.5, C["motion"])
    e = P["held"] * e_held + (1 - P["held"]) * e  # the joints that keep tracking (the stance knee lowers the hip)
    wp2 = P["wf"] ** 2
    G3 = ca.mtimes(Ju * ca.repmat(wp2.T, 3, 1), Ju.T) + 1e-9 * ca.SX.eye(3)
    u_nom = e + wp2 * ca.mtimes(Ju.T, ca.solve(G3, target - kap - ca.mtimes(Ju, e)))
    # the correction: every joint (and in double support the load's rate lam'); the rows that must hold
    # exactly: the chain's three (double support) or the sole's pitch (the swing: it lands flat; its
    # position is the nominal's and gives way to the conditions)
    nz = n + 3 if ds else n
    zeta = ca.SX.sym("zeta", nz)
    u_z = u_nom + zeta[:n]
    zw = [P["w"][j] for j in range(n)] + ([P["w_lam"]] * 3 if ds else [])
    # (level 0) and, in the swing, the sole's position as the nominal has it (SOLE_LEVEL, with the joint
    # limits: the motors and the stance foot's contact come first, and the step then slows or shortens)
    if ds:
        exact = [(ca.vertcat(Ju[i, :].T, ca.SX.zeros(3)), 0) for i in range(3)]
    else:
        exact = [((Ju[2, :] - Ju[1, :]).T, 0), (Ju[0, :].T, SOLE_LEVEL), (Ju[1, :].T, SOLE_LEVEL)]
    # the ground wrenches: the welded model's for the whole motion; in double support less the sole's
    w_total = s["wrench"]
    if ds:
        w_sw = swing_wrench_expr(model, foot, LAM)
        w_st = w_total - w_sw
        h = sole_expr(model, foot)  # (x_h, z_h, z_t)
        sole_len = _sole_length(desc, foot)
        s_c = 0.5 * (float(desc.support[0]) + float(desc.support[1]))
        w_c = P["phi0"][0] + 0.5 * sole_len
        cx = s["com"][0]
        beta = ca.fmin(ca.fmax((cx - s_c) / (w_c - s_c), P["beta_min"]), 1 - P["beta_min"])
        lam_ref = ca.vertcat(beta * w_total[1], 0.5 * beta * w_total[2], 0.5 * beta * w_total[2])
        ld_nom = P["k_lam"] * (lam_ref - LAM)
        ld_z = ld_nom + zeta[n:]
        tau_expr = s["tau"] - ca.mtimes(ca.jacobian(phi, Q).T, LAM)
    else:
        w_st = w_total
        ld_z = ca.SX.zeros(3)
        tau_expr = s["tau"]
    sub_in, sub_out = ca.vertcat(U, LD), ca.vertcat(u_z, ld_z)
    v_z = ca.substitute(rate(tau_expr), sub_in, sub_out) + K * TAU

    dt = P["dt"]
    rows, his, los, levels = [], [], [], []
    sqd = ca.vertcat(*zw)
    for g, level in exact:  # equalities, as a band of EQ_BAND (normalised): see EQ_BAND
        band = EQ_BAND * ca.norm_2(g * sqd)
        rows.append(g)
        his.append(band)
        los.append(-band)
        levels.append(level)

    def cond(y: ca.SX, level: int, ydot: ca.SX | None = None, outside: ca.SX | None = None) -> None:
        """the condition y <= 0 (relative degree one in zeta): g^T zeta <= -kappa - y/dt; with
        ``outside`` (1/s) a violated condition asks only y' <= -outside y (the capture row)"""
        yd = ca.substitute(rate(y), sub_in, sub_out) if ydot is None else ydot
        g = ca.jacobian(yd, zeta).T
        kz = ca.substitute(yd, zeta, ca.SX.zeros(nz))
        rows.append(g)
        gain = 1 / dt if outside is None else select(y <= 0, 1 / dt, outside)
        his.append(select(P["on"] > 0.5, -kz - y * gain, BIG))
        los.append(ca.SX(-BIG))
        levels.append(level)

    ny, fx, fz = w_st[0], w_st[1], w_st[2]
    cond(-ny - P["y_u"] * fz, CONTACT_LEVEL)
    cond(ny + P["y_l"] * fz, CONTACT_LEVEL)
    cond(P["f_min"] - fz, CONTACT_LEVEL)
    cond(fx - P["mu"] * fz, CONTACT_LEVEL)
    cond(-fx - P["mu"] * fz, CONTACT_LEVEL)
    if ds:
        fzs = LAM[1] + LAM[2]
        m_ = P["sw_margin"]
        cond(m_ * fzs - (sole_len - 0) * LAM[2], CONTACT_LEVEL)  # CoP >= heel + margin
        cond(m_ * fzs - sole_len * LAM[1], CONTACT_LEVEL)  # CoP <= toe - margin
        cond(P["f_min"] - fzs, CONTACT_LEVEL)
        cond(LAM[0] - P["mu"] * fzs, CONTACT_LEVEL)
        cond(-LAM[0] - P["mu"] * fzs, CONTACT_LEVEL)
    lam_q = P["lam_q"]
    for j in range(n):
        for hq, sg in ((Q[j] - P["q_hi"][j], 1.0), (P["q_lo"][j] - Q[j], -1.0)):
            y = hq + 2 * sg * QD[j] / lam_q + sg * QDD[j] / lam_q**2
            cond(y, JOINT_LEVEL)
        for hv, sg in ((QD[j] - P["qd_max"][j], 1.0), (-P["qd_max"][j] - QD[j], -1.0)):
            cond(hv + sg * QDD[j] / P["lam_v"], JOINT_LEVEL)  # the speed limit, y = h + h'/lam_v (relative degree 2)
    for j in range(n):
        tr = v_z[j] - K[j] * TAU[j]  # tau_j'
        cond(TAU[j] - P["tau_max"][j], TORQUE_LEVEL, tr)
        cond(-P["tau_max"][j] - TAU[j], TORQUE_LEVEL, -tr)
    # the capture point (always soft: it gives way to every other condition)
    for y in (C["y_lo"], C["y_hi"]):
        cond(y, CAPTURE_LEVEL, outside=P["cp_rate"])
    m = len(rows)
    data, need, _sing = normalised_rows(rows, his, los, ca.SX.zeros(nz), sqd, P["sing_tol"], ca.SX(0))
    # the values the outputs need, then the actual (q'', lam) of the plant state substituted
    v0 = ca.substitute(v_z, zeta, ca.SX.zeros(nz))
    Vz = ca.jacobian(v_z, zeta)
    u0 = ca.substitute(u_z, zeta, ca.SX.zeros(nz))
    Uz = ca.jacobian(u_z, zeta)
    xi, omega0 = capture_point_expr(model)
    w_tot_ny = w_total[0]
    r = -w_tot_ny / w_total[2]
    cop_s = -ny / fz
    if ds:
        cop_sw = (h[0] * LAM[1] + (h[0] + sole_len) * LAM[2]) / (LAM[1] + LAM[2])
        fz_sw, fx_sw = LAM[1] + LAM[2], LAM[0]
    else:
        cop_sw = fz_sw = fx_sw = ca.SX(0)
    aux = ca.vertcat(v0, ca.vec(Vz), u0, ca.vec(Uz), sqd)
    logpre = ca.vertcat(r, cop_s, cop_sw, fz, fz_sw, fx, fx_sw, xi, omega0, QDD, LAM, phi, C["xi_a"], cp_y, hold)
    outs = [ca.densify(data), need, ca.densify(aux), ca.densify(logpre)]
    if ds:
        qdd_v, lam_v = constrained_dynamics_expr(model, foot, Q, QD, TAU, P["phi0"], P["alpha"])
    else:
        qdd_v, lam_v = model.forward_dynamics(Q, QD, TAU), ca.SX.zeros(3)
    outs = ca.substitute(outs, [QDD, LAM], [qdd_v, lam_v])
    xp = ca.vertcat(Q, QD, TAU)
    name = "ds" if ds else "swing"
    pre = ca.Function(f"{name}_rows", [xp, des, ps], ca.cse(outs))

    # the applied control (SX), after the QP
    nres = nz + 2 * m + 2
    res_s = ca.SX.sym("res", nres)
    aux_s = ca.SX.sym("aux", aux.shape[0])
    lp_s = ca.SX.sym("logpre", logpre.shape[0])
    need_s = ca.SX.sym("need")
    A = _split(aux_s, [("v0", n), ("Vz", n * nz), ("u0", n), ("Uz", n * nz), ("sqd", nz)])
    L = _split(lp_s, [("r", 1), ("cop_s", 1), ("cop_sw", 1), ("fz_s", 1), ("fz_sw", 1), ("fx_s", 1), ("fx_sw", 1),
                      ("xi", 1), ("omega0", 1), ("qdd", n), ("lam", 3), ("phi", 3), ("xi_f", 1), ("cp_y", 1),
                      ("hold", 1)])
    phase = res_s[nres - 1]
    zz = select(phase > 3.5, ca.SX.zeros(nz), A["sqd"] * res_s[:nz])
    v = A["v0"] + ca.mtimes(ca.reshape(A["Vz"], n, nz), zz)
    u = A["u0"] + ca.mtimes(ca.reshape(A["Uz"], n, nz), zz)
    log = ca.vertcat(L["r"], L["cop_s"], L["cop_sw"], L["fz_s"], L["fz_sw"], L["fx_s"], L["fx_sw"], phase, need_s,
                     L["xi"], L["omega0"], L["qdd"], u, L["lam"], v, L["phi"], L["xi_f"], L["cp_y"], L["hold"])
    post = ca.Function(f"{name}_apply", [res_s, aux_s, lp_s, need_s], ca.cse([v, log]))
    return pre, post, nz, levels


def _sole_length(desc, foot: SwingFoot) -> float:
    lk = next(lk for lk in desc.links if lk.name == foot.link)
    return float(lk.points[foot.toe][0]) - float(lk.points[foot.heel][0])


def stand_residual_function(model: PlanarModel, foot: SwingFoot) -> ca.Function:
    """``stand_residual(q, phi0, cx, q_ref, w_ref, w_up) -> (res, jac)``: the residual of a
    standing posture in double support and its Jacobian (AD), for a Gauss-Newton solve at run
    time: ``res = (phi(q) - phi0 (m), c_x(q) - cx (m), w_ref (q - q_ref) (rad), w_up theta_h)``
    with ``theta_h`` the absolute pitch (rad) of the heaviest link (the trunk: upright at 0)."""
    n = model.n
    q = model.sym["q"]
    desc = model.description
    phi0, cx = ca.SX.sym("phi0", 3), ca.SX.sym("cx")
    q_ref, w_ref, w_up = ca.SX.sym("q_ref", n), ca.SX.sym("w_ref", n), ca.SX.sym("w_up")
    heavy = max(range(len(desc.links)), key=lambda i: desc.links[i].mass)
    res = ca.vertcat(sole_expr(model, foot) - phi0, model.sym["com"][0] - cx, w_ref * (q - q_ref),
                     w_up * model.sym["kin"].theta[heavy])
    return ca.Function("stand_residual", [q, phi0, cx, q_ref, w_ref, w_up], [res, ca.jacobian(res, q)],
                       ["q", "phi0", "cx", "q_ref", "w_ref", "w_up"], ["res", "jac"])


def sole_rates_function(model: PlanarModel, foot: SwingFoot) -> ca.Function:
    """``sole_rates(q, qd, qdd) -> (phi, phi', phi'')``: the swing sole and its rates (m, m/s, m/s^2),
    by AD; the start of a swing trajectory."""
    s = model.sym
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    phi = sole_expr(model, foot)
    p1 = ca.jtimes(phi, q, qd)
    p2 = ca.jtimes(p1, ca.vertcat(q, qd), ca.vertcat(qd, qdd))
    return ca.Function("sole_rates", [q, qd, qdd], [phi, p1, p2], ["q", "qd", "qdd"], ["phi", "phid", "phidd"])


def step_functions(model: PlanarModel, foot: SwingFoot) -> dict[str, ca.Function]:
    """Every backup function of a build, by name: the double-support model
    (:func:`~zmpguard.codegen.double_support.double_support_functions`), both controllers and
    their closed loops ``swing_closed_loop(xp, des, ps) -> (xp_next, log)`` (the welded plant) and
    ``ds_closed_loop`` (the closed chain), and :func:`stand_residual_function`."""
    from zmpguard.codegen.control import plant_functions

    n = model.n
    out = dict(double_support_functions(model, foot))
    sw = step_controller_function(model, foot, ds=False)
    dsc = step_controller_function(model, foot, ds=True)
    plant = plant_functions(model)["plant_step"]
    lay = step_param_layout(n)
    for name, ctrl, ds in (("swing", sw, False), ("ds", dsc, True)):
        xp, des, ps = ca.MX.sym("xp", 3 * n), ca.MX.sym("des", layout_size(step_des_layout(n))), \
            ca.MX.sym("ps", layout_size(lay))
        P = _split(ps, lay)
        v, log = ctrl(xp, des, ps)
        xn = out["ds_plant_step"](xp, v, P["dt"], P["phi0"], P["alpha"]) if ds else plant(xp, v, P["dt"])
        out[f"{name}_controller"] = ctrl
        out[f"{name}_closed_loop"] = ca.Function(f"{name}_closed_loop", [xp, des, ps], [xn, log],
                                                 ["xp", "des", "ps"], ["xp_next", "log"])
    out["stand_residual"] = stand_residual_function(model, foot)
    out["sole_rates"] = sole_rates_function(model, foot)
    out["plant_step_free"] = plant
    return out


_ = (Sequence, rk4_step)  # re-exported helpers stay importable for tests
