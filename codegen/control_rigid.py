"""Relative degree 0: the invariance controller without the motor model (the paper's Sec. VI).

With rigid actuators the torques are the input and the plant is eq. (1) alone:
state ``(q, q')``, input ``tau``, ``q'' = M^-1 (tau - n)``. The ZMP then has
relative degree ``r = 0``: the torque of a sample sets the ZMP of that sample.
The paper leaves this case open ("an extension of the invariance control
concept would be necessary to account for outputs with r = 0 ... the resulting
controller has to solve the algebraic loop and preview the ZMP with nominal
controller applied"). This module is that extension.

**The algebraic loop, solved exactly.** The ground wrench ``(n_y, f_x, f_z)``
from the RNEA is affine in ``q''``, and ``q''`` is affine in ``tau``
(``tau = M q'' + n``, an exact bijection since M is positive definite). The ZMP
``r = -n_y / f_z`` is a ratio of two affine functions, so its bounds are
multiplied through by ``f_z``: ``r <= y_u`` is ``-n_y - y_u f_z <= 0`` and
``r >= y_l`` is ``n_y + y_l f_z <= 0``. Both are affine in ``q''`` and imposing
both forces ``f_z >= 0``. Contact ``f_min - f_z <= 0`` and friction
``+-f_x - mu f_z <= 0`` are affine likewise. Every condition is an output
``y(q, q', q'') = G q'' + kappa`` with ``G = dy/dq''`` and ``kappa`` its value at
``q'' = 0``, both by CasADi AD of the model's wrench; the controller solves for
``q''`` and applies ``tau = M q'' + n`` (the model's inverse dynamics). No
iteration and no approximation: the torque applied makes the conditions hold
exactly at the sample. In torque coordinates the rows are ``G M^-1`` (tested
against finite differences of the forward dynamics).

**Nominal control** is computed torque in acceleration form (Sec. IV-B with
``r = 0``): ``q''_nom = q''_d + K_D (q'_d - q') + K_P (q_d - q)``, gains KP
(1/s^2) and KD (1/s) from the parameter vector (``KA`` is unused; a scenario's
``omega`` gives the double pole ``KP = omega^2``, ``KD = 2 omega``).

**The laws** are those of the motor-model controller, (14), (15), (17), on the
linearising input, which is ``u = q''`` here: one QP
``min |W^-1 (u - u0)|^2`` subject to every active condition, solved by
:mod:`zmpguard.codegen.qp` (the same solver, the same row scaling, the same
priority levels and relaxation phases as :mod:`zmpguard.codegen.control`):
``u0 = u_nom`` and ``W = diag(w)`` (weighted) or ``I`` (nearest); min-norm:
``u0 = 0`` (the least acceleration) with the violated ZMP row held as an equality
(and without the preview row of that side).

**Conditions** (priority 1: ZMP, contact, friction; 2: joint limits; 3: torque):

* ZMP at the sample (both bounds, always imposed while the law is on: a
  condition ``u_nom`` meets changes nothing, so the QP returns ``u_nom`` itself
  when no condition would be violated; this is the preview of the ZMP under
  nominal control that the paper asks for);
* *predictive* switching (default) adds the first-order preview of the ZMP at the
  end of the step under the held torque, ``y + dt y' <= 0`` with ``y'`` the rate
  along ``q''' = -M^-1 (M' q'' + n')`` (``d/dt (M q'' + n) = 0`` at constant tau,
  by AD); with the sample row this keeps the linear interpolation of the ZMP
  over the step inside, so the inter-sample violation is second order in dt.
  ``y'`` is affine in ``q''`` (tested). *paper* switching imposes the sample rows
  only (the ZMP exact at the samples, a first-order drift between them);
* contact and friction at the sample;
* joint position limits ``h = q - q_hi <= 0`` have relative degree 2 in tau:
  ``y = h + 2 h'/lam_q + h''/lam_q^2 <= 0`` (the same invariance function as the
  motor-model controller, whose last term is now the input ``q''_j / lam_q^2``);
  speed limits ``h = q' - qd_max`` have relative degree 1: ``y = h + h'/lam_v``;
  both are boxes on ``u_j``;
* torque limits ``|tau_j| <= tau_max_j`` act on the input itself (relative degree
  0): the rows ``M_j u + n_j``, no invariance function;
* motor input limits have no meaning without a motor model and are ignored
  (their ``act`` entry stays 0), and so is ``zmp_moment`` (the motor mode's extra ZMP
  rows in moment form: here the ZMP rows have that form already).

**The plant** has no motor states: ``(q, q')`` advance by RK4 under the
zero-order-held torque. The plant vector keeps the layout ``xp = (q, q', tau)``
of the motor mode so that every runtime path (results, pushes, batches,
limits, the plug-in) works unchanged, but its third block is only the record of
the torque applied over the last step: ``plant_step`` sets it to the applied
torque, ``plant_rhs`` gives it rate 0, and the controller never reads it (tested).

**The log** has the motor mode's layout: ``r`` the ZMP at the sample under the
applied torque, ``rdot`` its rate under the held torque, ``qdd = u`` the applied
acceleration, ``u_nom`` the nominal acceleration, ``v`` the applied torque (N m). The
capture-point entries and the failure criterion (``law: capture``) are not part of the
rigid mode: they are logged as 0, and ``law: capture`` acts as ``nearest`` here.
"""

from __future__ import annotations

import casadi as ca

from zmpguard.codegen.control import (
    RowList,
    cse_function,
    qp_phases,
    closed_loop_with,
    impulse_function,
    joint_box_bounds,
    log_layout,
    normalised_rows,
)
from zmpguard.codegen.integrators import rk4_step
from zmpguard.codegen.model import PlanarModel, ltdl_solve
from zmpguard.codegen.qp import BIG, select
from zmpguard.runtime.params import CONDITIONS, KINDS, LAWS, SWITCHING, layout_size, param_layout
from zmpguard.runtime.params import split as _split

__all__ = [
    "ACTUATORS",
    "rigid_row_count",
    "rigid_condition_rows",
    "rigid_controller_function",
    "rigid_plant_functions",
    "rigid_closed_loop_function",
    "rigid_control_functions",
]

#: the actuator modes of a build: ``motor`` (eq. (2), relative degree 1) and ``rigid`` (relative degree 0)
ACTUATORS: tuple[str, ...] = ("motor", "rigid")

#: the QP's rows, in order: ZMP upper/lower at the sample, ZMP upper/lower previewed at the end of
#: the step, contact, friction (+f_x, -f_x), then n joint boxes and n torque rows
_FIXED_ROWS = ("zmp_hi", "zmp_lo", "zmp_hi_end", "zmp_lo_end", "contact", "friction_p", "friction_m")


def rigid_row_count(n: int) -> int:
    """QP rows of the rigid-mode controller: 7 fixed rows (see ``_FIXED_ROWS``) plus the
    joint boxes (n) and the torque rows (n)."""
    return len(_FIXED_ROWS) + 2 * n


def _affine(y: ca.SX, u: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(G, kappa)`` with ``y = G u + kappa`` for y affine in u, by AD."""
    G = ca.jacobian(y, u)
    return G, ca.substitute(y, u, ca.SX.zeros(u.shape[0]))


def _held_torque_jerk(model: PlanarModel) -> ca.SX:
    """``q'''`` (rad/s^3) under a torque held constant, in the model's symbols ``(q, q', q'')``:
    ``d/dt (M q'' + n) = 0`` gives ``q''' = -M^-1 (M' q'' + n')``, the time derivatives along
    ``(q', q'')`` by AD."""
    s = model.sym
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    Mdot_qdd = ca.jtimes(ca.mtimes(s["M"], qdd), q, qd)
    ndot = ca.jtimes(s["n"], ca.vertcat(q, qd), ca.vertcat(qd, qdd))
    return -ltdl_solve(s["M"], Mdot_qdd + ndot, model.description.parent_joint_index())


def rigid_condition_rows(model: PlanarModel) -> ca.Function:
    """``rigid_rows(q, qd, u, y_l, y_u, f_min, mu, dt) -> (G, kappa, y, ydot)``: the fixed
    conditions of the rigid-mode controller as functions of the acceleration ``u = q''``.

    ``y`` (7) are the condition values (``<= 0`` when met) in the order of ``_FIXED_ROWS``
    with the two preview rows ``y + dt y'``; ``G`` (7 x n) and ``kappa`` (7) give
    ``y = G u + kappa`` exactly (``G`` by AD; ``kappa`` at ``u = 0``); ``ydot`` (2) are the
    rates of the two sample ZMP rows under the held torque (N m/s). Units: the ZMP rows in
    N m (multiplied through by f_z), contact and friction in N."""
    s = model.sym
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    y_l, y_u, f_min, mu, dt = (ca.SX.sym(k) for k in ("y_l", "y_u", "f_min", "mu", "dt"))
    w = s["wrench"]  # (n_y, f_x, f_z) at (q, q', q''), affine in q''
    zmp_hi = -w[0] - y_u * w[2]
    zmp_lo = w[0] + y_l * w[2]
    qddd = _held_torque_jerk(model)
    x3, x3dot = ca.vertcat(q, qd, qdd), ca.vertcat(qd, qdd, qddd)
    rate_hi = ca.jtimes(zmp_hi, x3, x3dot)
    rate_lo = ca.jtimes(zmp_lo, x3, x3dot)
    ys = ca.vertcat(zmp_hi, zmp_lo, zmp_hi + dt * rate_hi, zmp_lo + dt * rate_lo,
                    f_min - w[2], w[1] - mu * w[2], -w[1] - mu * w[2])
    G, kappa = _affine(ys, qdd)
    return ca.Function("rigid_rows", [q, qd, qdd, y_l, y_u, f_min, mu, dt],
                       [G, kappa, ys, ca.vertcat(rate_hi, rate_lo)],
                       ["q", "qd", "u", "y_l", "y_u", "f_min", "mu", "dt"], ["G", "kappa", "y", "ydot"])


def _zmp_rate(model: PlanarModel) -> ca.Function:
    """``zmp_rate_held(q, qd, u) -> (r, rdot)``: the ZMP (m) at acceleration ``u`` and its
    rate (m/s) under the torque ``M u + n`` held constant, by AD."""
    s = model.sym
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    qddd = _held_torque_jerk(model)
    r = s["r"]
    rdot = ca.jtimes(r, ca.vertcat(q, qd, qdd), ca.vertcat(qd, qdd, qddd))
    return ca.Function("zmp_rate_held", [q, qd, qdd], [r, rdot], ["q", "qd", "u"], ["r", "rdot"])


def _joint_invariance(model: PlanarModel, P: dict, q: ca.SX, qd: ca.SX) -> dict[str, list]:
    """The joint limits' invariance functions at ``(q, q')`` as conditions on the acceleration
    ``u = q''``, under the keys of :func:`zmpguard.codegen.control.condition_rates` (``yq_hi,
    gq_hi, kq_hi, ...``, per joint): ``y = g u_j + kappa <= 0`` where the position limit
    ``h = q - q_hi`` (relative degree 2 in tau) gives ``y = h + 2 h'/lam_q + h''/lam_q^2`` and
    the speed limit ``h = q' - qd_max`` (relative degree 1) ``y = h + h'/lam_v``;
    ``g = +-1/lam^k`` and ``kappa`` (``y`` at ``u = 0``, also stored as ``y``) by AD."""
    n = model.n
    s = model.sym
    x2, x2dot = ca.vertcat(s["q"], s["qd"]), ca.vertcat(s["qd"], s["qdd"])
    uj = s["qdd"]
    lam_q, lam_v = P["lam_q"], P["lam_v"]
    R: dict[str, list] = {f"{c}{k}_{side}": [] for c in "ygk" for k in "qv" for side in ("hi", "lo")}
    for j in range(n):
        for key, h_hi, h_lo, order in (("q", s["q"][j] - P["q_hi"][j], P["q_lo"][j] - s["q"][j], 2),
                                       ("v", s["qd"][j] - P["qd_max"][j], -P["qd_max"][j] - s["qd"][j], 1)):
            for side, h in (("hi", h_hi), ("lo", h_lo)):
                hd = ca.jtimes(h, x2, x2dot)
                if order == 2:
                    yj = h + 2 * ca.substitute(hd, uj, ca.SX.zeros(n)) / lam_q + ca.jtimes(hd, x2, x2dot) / lam_q**2
                else:
                    yj = h + hd / lam_v
                g, kap = _affine(yj, uj)
                g, kap = (ca.substitute(e, x2, ca.vertcat(q, qd)) for e in (g[j], kap))
                R[f"y{key}_{side}"].append(kap)
                R[f"g{key}_{side}"].append(g)
                R[f"k{key}_{side}"].append(kap)
    return R


def _at_the_sample(y: ca.SX, kappa: ca.SX, g_unom: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The rigid mode's switching rule for :func:`zmpguard.codegen.control.joint_box_bounds`:
    ``y = g u + kappa`` is the condition itself at the sample (the invariance function has
    relative degree 0 in u here, no rate to aim), so the row is ``g u <= -kappa``, always
    imposed while its condition is on."""
    return -kappa, ca.SX(1)


def rigid_controller_function(model: PlanarModel) -> ca.Function:
    """``controller(xp, des, p) -> (tau, u, log)``: one step of the rigid-mode controller.

    Inputs: ``xp = (q, q', tau_prev)`` (3n; the last block is not read), the desired sample
    ``des = (q_d, q'_d, q''_d, q'''_d)`` (4n; the jerk is not used) and ``p``
    (:func:`zmpguard.runtime.params.param_layout`). Outputs: the torque to hold over the
    step (N m), the applied acceleration ``u`` (rad/s^2) and the log
    (:func:`zmpguard.codegen.control.log_layout`; see the module doc)."""
    n = model.n
    m = rigid_row_count(n)
    lay = param_layout(n)
    rows_fn = rigid_condition_rows(model)
    s = model.sym

    # ---------------------------------------------------------- the rows (SX)
    xp = ca.SX.sym("xp", 3 * n)
    des = ca.SX.sym("des", 4 * n)
    p = ca.SX.sym("p", layout_size(lay))
    P = _split(p, lay)
    q, qd = xp[:n], xp[n:2 * n]
    D = _split(des, [("q", n), ("qd", n), ("qdd", n), ("qddd", n)])
    u_nom = D["qdd"] + P["KD"] * (D["qd"] - qd) + P["KP"] * (D["q"] - q)
    G, kappa, _y, _yd = rows_fn(q, qd, u_nom, P["y_l"], P["y_u"], P["f_min"], P["mu"], P["dt"])
    y_nom = ca.mtimes(G, u_nom) + kappa  # the conditions under nominal control (the preview)
    M = ca.substitute(s["M"], s["q"], q)
    nb = ca.substitute(s["n"], ca.vertcat(s["q"], s["qd"]), ca.vertcat(q, qd))

    predictive = P["switching"] == SWITCHING["predictive"]
    en = {c: P["enable"][i] > 0.5 for i, c in enumerate(CONDITIONS)}
    on = P["law"] > 0

    Q = RowList()
    add = Q.add

    # ZMP rows (y = G u + kappa <= 0, i.e. G u <= -kappa); which bound u_nom would cross
    act1 = ca.logic_or(y_nom[0] > 0, ca.logic_and(predictive, y_nom[2] > 0))
    act2 = ca.logic_and(ca.logic_or(y_nom[1] > 0, ca.logic_and(predictive, y_nom[3] > 0)), ca.logic_not(act1))
    minnorm = ca.logic_and(P["law"] == LAWS["min-norm"], ca.logic_and(on, ca.logic_or(act1, act2)))
    for i in range(4):
        use = on if i < 2 else ca.logic_and(on, predictive)
        # min-norm holds the sample row as an equality; the preview row of that side, nearly
        # parallel to it, would pin the ZMP rate too and is left out
        if i == 2:
            use = ca.logic_and(use, ca.logic_not(ca.logic_and(minnorm, act1)))
        elif i == 3:
            use = ca.logic_and(use, ca.logic_not(ca.logic_and(minnorm, act2)))
        hi = select(use, -kappa[i], BIG)
        lo = -BIG
        if i == 0:  # min-norm (14): the violated bound at the sample as an equality
            lo = select(ca.logic_and(minnorm, act1), -kappa[0], lo)
        elif i == 1:
            lo = select(ca.logic_and(minnorm, act2), -kappa[1], lo)
        add(G[i, :].T, hi, lo, 1)
    add(G[4, :].T, select(ca.logic_and(on, en["contact"]), -kappa[4], BIG), -BIG, 1)
    for i in (5, 6):
        add(G[i, :].T, select(ca.logic_and(on, en["friction"]), -kappa[i], BIG), -BIG, 1)
    # joint boxes: u_j bounded by the position (relative degree 2) and speed (1) invariance functions
    eye = ca.SX.eye(n)
    R = _joint_invariance(model, P, q, qd)
    for j, (hi, lo, khi, klo) in enumerate(joint_box_bounds(R, u_nom, on, en, _at_the_sample)):
        add(eye[j, :], hi, lo, 2, khi, klo)
    # torque limits: the input itself, tau_j = M_j u + n_j
    use_t = ca.logic_and(on, en["torque"])
    for j in range(n):
        add(M[j, :], select(use_t, P["tau_max"][j] - nb[j], BIG), select(use_t, -P["tau_max"][j] - nb[j], -BIG), 3)

    # scaled, normalised rows in z = W^-1 (u - u0), as in zmpguard.codegen.control
    d = select(P["law"] == LAWS["weighted"], P["w"] * P["w"], ca.SX.ones(n))
    d = select(minnorm, ca.SX.ones(n), d)
    u0 = select(minnorm, ca.SX.zeros(n), u_nom)
    sqd = ca.sqrt(d)
    data, need, singular = normalised_rows(Q.rows, Q.his, Q.los, u0, sqd, P["sing_tol"], ca.SX(0))
    aux = ca.vertcat(u0, sqd, u_nom, singular, select(minnorm, select(act1, 1, -1), 0), ca.vertcat(*Q.kind_hi),
                     ca.vertcat(*Q.kind_lo))
    aux_lay = [("u0", n), ("sqd", n), ("unom", n), ("flags", 2), ("khi", m), ("klo", m)]
    pre = cse_function("rigid_controller_rows", [xp, des, p], [data, need, aux])

    # ---------------------------------------------- the QP and its relaxation phases (MX)
    lean = qp_phases(n, m, Q.levels)
    xp_m = ca.MX.sym("xp", 3 * n)
    des_m = ca.MX.sym("des", 4 * n)
    p_m = ca.MX.sym("p", layout_size(lay))
    data_m, need_m, aux_m = pre(xp_m, des_m, p_m)
    res_m = lean(need_m, data_m)

    # ------------------------------------------------ the applied control (SX)
    xp_s = ca.SX.sym("xp", 3 * n)
    res_s = ca.SX.sym("res", n + 2 * m + 2)
    aux_s = ca.SX.sym("aux", layout_size(aux_lay))
    A = _split(aux_s, aux_lay)
    z_s, ins_s = res_s[:n], res_s[n:n + 2 * m]
    steps_s, phase_s = res_s[n + 2 * m], res_s[n + 2 * m + 1]
    sing_s, mn_dir = A["flags"][0], A["flags"][1]
    khi_s, klo_s = A["khi"], A["klo"]
    unom_s = A["unom"]
    failed_all = phase_s > 3.5
    u = select(failed_all, unom_s, A["u0"] + A["sqd"] * z_s)
    ins = select(failed_all, ca.SX.zeros(2 * m), ins_s)
    act_hi, act_lo = ins[:m], ins[m:]
    nf = len(_FIXED_ROWS)
    box = slice(nf, nf + n)
    tor = slice(nf + n, nf + 2 * n)

    def anyof(*v: ca.SX) -> ca.SX:
        return select(ca.sum1(ca.vertcat(*v)) > 0.5, 1, 0)

    # the ZMP rows are one-sided (hi) except min-norm's equality (lo on the same row)
    zu = anyof(act_hi[0], act_hi[2], act_lo[1])
    zl = anyof(act_hi[1], act_hi[3], act_lo[0])
    active = {
        "zmp": anyof(zu, zl),  # the rigid ZMP rows are already moment rows (multiplied by f_z)
        "contact": act_hi[4],
        "friction": anyof(act_hi[5], act_hi[6]),
        "position": anyof(act_hi[box] * (1 - khi_s[box]), act_lo[box] * (1 - klo_s[box])),
        "velocity": anyof(act_hi[box] * khi_s[box], act_lo[box] * klo_s[box]),
        "torque": anyof(act_hi[tor], act_lo[tor]),
    }
    # in KINDS order; kinds without meaning here (motor input, the motor mode's moment rows) are 0
    act = ca.vertcat(*[active.get(k, ca.SX(0)) for k in KINDS])
    mode = select(zu > 0.5, 1, select(zl > 0.5, -1, 0))
    mode = select(ca.logic_and(mode != 0, mn_dir != 0), mn_dir, mode)
    mode = select(sing_s > 0.5, 0, mode)
    qs, qds = xp_s[:n], xp_s[n:2 * n]
    tau = model.inverse_dynamics(qs, qds, u)
    wr = model.ground_wrench(qs, qds, u)
    r, rdot = _zmp_rate(model)(qs, qds, u)
    log = ca.vertcat(r, rdot, mode, sing_s, wr[2], u, u, unom_s, tau, wr[1], act, phase_s, steps_s)
    # the motor controller's further log entries (the capture point and the failure criterion of
    # law: capture) are not computed in rigid mode: zeros, so the layout stays one
    extra = layout_size(log_layout(n)) - log.shape[0]
    log = ca.vertcat(log, ca.SX.zeros(extra))
    post = cse_function("rigid_controller_apply", [xp_s, res_s, aux_s], [tau, u, log])
    tau_m, u_m, log_m = post(xp_m, res_m, aux_m)
    return ca.Function("controller", [xp_m, des_m, p_m], [tau_m, u_m, log_m], ["xp", "des", "p"],
                       ["v", "u", "log"])


def rigid_plant_functions(model: PlanarModel) -> dict[str, ca.Function]:
    """The plant without motor states: ``plant_rhs(xp, tau) -> xp'`` (the third block's
    rate is 0: it is not a state) and ``plant_step(xp, tau, dt) -> xp_next``, RK4 on
    ``(q, q')`` with ``tau`` held, the third block of ``xp_next`` set to ``tau``."""
    n = model.n
    xp = ca.SX.sym("xp", 3 * n)
    tau = ca.SX.sym("v", n)
    h = ca.SX.sym("dt")

    def rhs2(x: ca.SX) -> ca.SX:
        return ca.vertcat(x[n:2 * n], model.forward_dynamics(x[:n], x[n:2 * n], tau))

    rhs = ca.vertcat(rhs2(xp[:2 * n]), ca.SX.zeros(n))
    step = ca.vertcat(rk4_step(rhs2, xp[:2 * n], h), tau)
    return {
        "plant_rhs": ca.Function("plant_rhs", [xp, tau], [rhs], ["xp", "v"], ["xpdot"]),
        "plant_step": ca.Function("plant_step", [xp, tau, h], [step], ["xp", "v", "dt"], ["xp_next"]),
    }


def rigid_closed_loop_function(model: PlanarModel, ctrl: ca.Function | None = None) -> ca.Function:
    """``closed_loop(xp, des, p) -> (xp_next, log)``: the rigid-mode controller, then one RK4
    step of the rigid plant of length ``p.dt`` with the torque held (zero-order hold)."""
    ctrl = rigid_controller_function(model) if ctrl is None else ctrl
    return closed_loop_with(model.n, ctrl, rigid_plant_functions(model)["plant_step"])


def rigid_control_functions(model: PlanarModel) -> dict[str, ca.Function]:
    """The rigid-mode controller and plant functions under the names the motor mode exports
    (``controller``, ``closed_loop``, ``impulse``, ``plant_rhs``, ``plant_step``), plus the
    condition rows ``rigid_rows`` and ``zmp_rate_held`` for checks."""
    ctrl = rigid_controller_function(model)
    out = {"controller": ctrl, "closed_loop": rigid_closed_loop_function(model, ctrl),
           "impulse": impulse_function(model), "rigid_rows": rigid_condition_rows(model),
           "zmp_rate_held": _zmp_rate(model)}
    out.update(rigid_plant_functions(model))
    return out
