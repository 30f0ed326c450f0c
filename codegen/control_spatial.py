"""The invariance controller of a spatial (3-D) robot standing on one sole.

The same construction as the planar controller (:mod:`zmpguard.codegen.control`),
with the ZMP a 2-vector ``p = (-n_y / f_z, n_x / f_z)`` in the sole frame and its
admissible set the support polygon. In the linearised coordinates
``x = (q, q', q'')``, ``u = q'''``, every condition is an output ``y(x) <= 0``
whose rate is affine in u, ``y' = G u + kappa`` (CasADi AD):

* **ZMP**, one condition per polygon edge: ``y_i = e_i^T p - d_i`` with unit
  outward normal ``e_i`` and offset ``d_i`` (shrunk by the margin), so
  ``y_i' = e_i^T (a^T u - b)``; at a corner two edges are active at once;
* **contact** ``f_min - f_z <= 0``;
* **friction pyramid** ``+-f_x - mu f_z <= 0``, ``+-f_y - mu f_z <= 0``;
* **yaw** ``+-n_z' - mu_yaw f_z <= 0`` with ``n_z' = n_z - p_x f_y + p_y f_x`` the
  yaw moment about the ZMP (on with ``friction``);
* joint position and speed limits and motor torque and input limits, exactly as
  in the planar controller (the invariance functions of
  :func:`zmpguard.codegen.control.condition_rates`).

Switching per condition (``p.switching``): predictive imposes ``y + dt y' <= 0``;
paper imposes ``y' <= -gamma max(y, 0)`` on the conditions with ``y >= 0`` and
``y'(u_nom) >= 0``. The corrective control solves one QP ``min |W^-1 (u - u_nom)|^2``
over the imposed conditions, with the planar controller's priority levels and
relaxation phases (1: ZMP, contact, friction, yaw; 2: joint limits; 3: motor
limits). The solver is :func:`zmpguard.codegen.qp.qp_chain_used`: the planar
controller's Goldfarb-Idnani iterates to the last bit, at a cost in the sides
actually active rather than in the 24 slots of a 22-joint robot, skipping the
rows' structural zeros and, while no limit is enabled, the joint box and motor
rows. Laws: ``off`` (0) is the nominal control, ``nearest`` and ``weighted`` as
in the planar controller; ``min-norm`` (14) has no polygon form (it holds one
ZMP bound as an equality) and is refused by
:func:`zmpguard.runtime.spatial.pack_spatial_params`, as is ``capture``.
An unloaded sole (``f_z <= 0``, the ZMP undefined) drops the ZMP, friction and
yaw rows and raises ``singular``.
"""

from __future__ import annotations

from functools import partial

import casadi as ca

from zmpguard.codegen.control import (_qp_phases, condition_rates, joint_box_bounds, motor_row_bounds, normalised_rows,
                                      switching_rule)
from zmpguard.codegen.model import ltdl_solve
from zmpguard.codegen.qp import BIG, _sel, qp_chain_used
from zmpguard.codegen.spatial import SpatialModel
from zmpguard.runtime.params import CONDITIONS, LAWS, SWITCHING, layout_size
from zmpguard.runtime.params import split as _split
from zmpguard.runtime.spatial import SPATIAL_KINDS, spatial_log_layout, spatial_param_layout

__all__ = ["spatial_controller_function", "spatial_control_functions", "spatial_row_count", "spatial_layouts"]

def spatial_row_count(n: int, n_vertices: int) -> int:
    """QP rows: V edges, contact, friction (4), yaw (2), joint box (n), motor (n)."""
    return n_vertices + 7 + 2 * n


def spatial_layouts(model: SpatialModel) -> dict[str, list[tuple[str, int]]]:
    """The manifest's layouts of a spatial build."""
    V = len(model.description.support)
    return {"param": spatial_param_layout(model.n, V), "log": spatial_log_layout(model.n, V)}


def _wrench_rates(model: SpatialModel) -> ca.Function:
    """``(q, qd, qdd) -> (y, G, kappa)`` for ``y = (p_x, p_y, f_x, f_y, f_z, n_z')``:
    ``y' = G u + kappa`` along ``x' = (q', q'', u)`` (G = dy/dq'', kappa = dy/d(q, q') . (q', q''))."""
    s = model.sym
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    w, p = s["wrench"], s["p"]
    nz = w[5] - p[0] * w[1] + p[1] * w[0]
    y = ca.vertcat(p, w[0], w[1], w[2], nz)
    G = ca.jacobian(y, qdd)
    kappa = ca.jtimes(y, ca.vertcat(q, qd), ca.vertcat(qd, qdd))
    return ca.Function("wrench_rates", [q, qd, qdd], [y, G, kappa], ["q", "qd", "qdd"], ["y", "G", "kappa"])


def spatial_controller_function(model: SpatialModel) -> ca.Function:
    """``controller(xp, des, p) -> (v, u, log)``: one step (see the module doc).

    Inputs: plant state ``xp = (q, q', tau)`` (3n), desired sample
    ``des = (q_d, q'_d, q''_d, q'''_d)`` (4n), parameters ``p``
    (:func:`zmpguard.runtime.spatial.spatial_param_layout`). Outputs: motor input
    ``v`` (n), jerk ``u`` (n), log (:func:`zmpguard.runtime.spatial.spatial_log_layout`).
    """
    n = model.n
    desc = model.description
    V = len(desc.support)
    m = spatial_row_count(n, V)
    lay = spatial_param_layout(n, V)
    jl = condition_rates(model)  # joint-limit invariance functions (the planar controller's own)
    wr = _wrench_rates(model)

    xp = ca.SX.sym("xp", 3 * n)
    des = ca.SX.sym("des", 4 * n)
    p = ca.SX.sym("p", layout_size(lay))
    P = _split(p, lay)
    q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
    s = model.sym
    M = ca.substitute(s["M"], s["q"], q)
    nb = ca.substitute(s["n"], ca.vertcat(s["q"], s["qd"]), ca.vertcat(q, qd))
    qdd = ltdl_solve(M, tau - nb, desc.parent_joint_index())
    y6, G6, k6 = wr(q, qd, qdd)
    wrench = model.ground_wrench(q, qd, qdd)
    a, b = G6[0:2, :].T, -k6[0:2]  # p' = a^T u - b
    D = _split(des, [("q", n), ("qd", n), ("qdd", n), ("qddd", n)])
    u_nom = D["qddd"] + P["KA"] * (D["qdd"] - qdd) + P["KD"] * (D["qd"] - qd) + P["KP"] * (D["q"] - q)
    R = dict(zip(jl.name_out(), jl(q, qd, qdd, P["lam_q"], P["lam_v"], P["q_lo"], P["q_hi"], P["qd_max"])))

    dt = P["dt"]
    predictive = P["switching"] == SWITCHING["predictive"]
    en = {c: P["enable"][i] > 0.5 for i, c in enumerate(CONDITIONS)}
    on = P["law"] > 0
    fz = y6[4]
    loaded = fz > 0

    bound = switching_rule(P, predictive, dt)

    rows: list = []
    his: list = []
    levels: list = []

    def upper(g: ca.SX, y: ca.SX, kappa: ca.SX, use: ca.SX, level: int) -> None:
        """The condition y <= 0, y' = g u + kappa, as the row g u <= hi."""
        hb, imp = bound(y, kappa, ca.dot(g, u_nom))
        rows.append(ca.vec(g))
        his.append(_sel(ca.logic_and(use, imp), hb, BIG))
        levels.append(level)

    rows_lo: dict[int, ca.SX] = {}
    # ZMP edges: y_i = e_i^T p - d_i
    E = ca.reshape(P["edge_n"], 2, V)
    zmp_on = ca.logic_and(on, loaded)
    for i in range(V):
        e = E[:, i]
        upper(ca.mtimes(a, e), ca.dot(e, y6[0:2]) - P["edge_d"][i], ca.dot(e, k6[0:2]), zmp_on, 1)
    # contact: f_min - f_z <= 0
    upper(-G6[4, :].T, P["f_min"] - fz, -k6[4], ca.logic_and(on, en["contact"]), 1)
    # friction pyramid and the yaw moment about the ZMP
    fr_on = ca.logic_and(ca.logic_and(on, loaded), en["friction"])
    for k in (2, 3):
        for sgn in (1.0, -1.0):
            upper(sgn * G6[k, :].T - P["mu"] * G6[4, :].T, sgn * y6[k] - P["mu"] * fz,
                  sgn * k6[k] - P["mu"] * k6[4], fr_on, 1)
    for sgn in (1.0, -1.0):
        upper(sgn * G6[5, :].T - P["mu_yaw"] * G6[4, :].T, sgn * y6[5] - P["mu_yaw"] * fz,
              sgn * k6[5] - P["mu_yaw"] * k6[4], fr_on, 1)
    n_single = len(rows)
    los = [-BIG] * n_single
    kind_hi: list = [ca.SX(0)] * n_single
    kind_lo: list = [ca.SX(0)] * n_single
    # joint box rows (as the planar controller)
    eye = ca.SX.eye(n)
    for j, (hi, lo, khi, klo) in enumerate(joint_box_bounds(R, u_nom, on, en, bound)):
        rows.append(eye[:, j])
        his.append(hi)
        los.append(lo)
        levels.append(2)
        kind_hi.append(khi)
        kind_lo.append(klo)
    # motor rows: torque (tau' = v - K tau, v = M u + v0) and input
    v0 = ca.substitute(s["v"], ca.vertcat(s["q"], s["qd"], s["qdd"], s["u"]),
                       ca.vertcat(q, qd, qdd, ca.SX.zeros(n)))
    for j, (hi, lo, khi, klo) in enumerate(motor_row_bounds(M, v0, s["K"], tau, u_nom, P, on, en, bound)):
        rows.append(M[j, :].T)
        his.append(hi)
        los.append(lo)
        levels.append(3)
        kind_hi.append(khi)
        kind_lo.append(klo)
    assert len(rows) == m

    # scaled, normalised rows in z = W^-1 (u - u_nom)
    d = _sel(P["law"] == LAWS["weighted"], P["w"] * P["w"], ca.SX.ones(n))
    sqd = ca.sqrt(d)
    u0 = u_nom
    data, need, singular = normalised_rows(rows, his, los, u0, sqd, P["sing_tol"],
                                           ca.logic_and(on, ca.logic_not(loaded)))
    aux_lay = [("u0", n), ("sqd", n), ("unom", n), ("qdd", n), ("a", 2 * n), ("b", 2), ("p", 2), ("w", 6),
               ("sing", 1), ("khi", m), ("klo", m), ("M", n * n), ("v0", n)]
    aux = ca.vertcat(u0, sqd, u_nom, qdd, ca.vec(a), b, y6[0:2], wrench, singular, ca.vertcat(*kind_hi),
                     ca.vertcat(*kind_lo), ca.vec(M), v0)
    pre = ca.Function("spatial_controller_rows", [xp, des, p], ca.cse([data, need, aux]))

    # the QP and its relaxation phases (the planar controller's, MX, short-circuit), with the
    # solver whose steps cost in the active sides (qp_chain_used: the same iterates as qp_chain);
    # its pick skips the rows' structural zeros (the joint box rows are unit vectors, M has the
    # zeros of the tree) and the lower sides of the rows that have none;
    pattern = tuple(tuple(c for c in range(n) if not data[i * n + c].is_zero()) for i in range(m))
    live = tuple(range(m)) + tuple(m + i for i, lo in enumerate(los) if not (isinstance(lo, float) and lo <= -BIG))
    # the joint box and motor rows are all off unless a limit is enabled: the QP's picks skip them then
    optional = tuple(range(n_single, m))
    lean = _qp_phases(n, m, levels, partial(qp_chain_used, pattern=pattern, live=live, optional=optional))
    xp_m, des_m, p_m = ca.MX.sym("xp", 3 * n), ca.MX.sym("des", 4 * n), ca.MX.sym("p", layout_size(lay))
    data_m, need_m, aux_m = pre(xp_m, des_m, p_m)
    res_m = lean(need_m, data_m)

    # the applied control and the log (SX): v = v0 + M u
    res_s = ca.SX.sym("res", n + 2 * m + 2)
    aux_s = ca.SX.sym("aux", layout_size(aux_lay))
    A = _split(aux_s, aux_lay)
    z_s, ins_s = res_s[:n], res_s[n:n + 2 * m]
    steps_s, phase_s = res_s[n + 2 * m], res_s[n + 2 * m + 1]
    khi_s, klo_s = A["khi"], A["klo"]
    failed_all = phase_s > 3.5
    u = _sel(failed_all, A["unom"], A["u0"] + A["sqd"] * z_s)
    ins = _sel(failed_all, ca.SX.zeros(2 * m), ins_s)
    act_hi, act_lo = ins[:m], ins[m:]

    def anyof(v: ca.SX) -> ca.SX:
        return _sel(ca.sum1(v) > 0.5, 1, 0)

    box = slice(V + 7, V + 7 + n)
    mot = slice(V + 7 + n, V + 7 + 2 * n)
    act = ca.vertcat(
        anyof(act_hi[0:V]), act_hi[V], anyof(act_hi[V + 1:V + 5]), anyof(act_hi[V + 5:V + 7]),
        anyof(ca.vertcat(act_hi[box] * (1 - khi_s[box]), act_lo[box] * (1 - klo_s[box]))),
        anyof(ca.vertcat(act_hi[box] * khi_s[box], act_lo[box] * klo_s[box])),
        anyof(ca.vertcat(act_hi[mot] * (1 - khi_s[mot]), act_lo[mot] * (1 - klo_s[mot]))),
        anyof(ca.vertcat(act_hi[mot] * khi_s[mot], act_lo[mot] * klo_s[mot])),
    )
    assert act.shape[0] == len(SPATIAL_KINDS)
    v = A["v0"] + ca.mtimes(ca.reshape(A["M"], n, n), u)
    prate = ca.mtimes(ca.reshape(A["a"], n, 2).T, u) - A["b"]
    log = ca.vertcat(A["p"], prate, act_hi[0:V], A["sing"], A["w"], A["qdd"], u, A["unom"], v, act, phase_s,
                     steps_s)
    post = ca.Function("spatial_controller_apply", [res_s, aux_s], ca.cse([v, u, log]))
    v_m, u_m, log_m = post(res_m, aux_m)
    return ca.Function("controller", [xp_m, des_m, p_m], [v_m, u_m, log_m], ["xp", "des", "p"], ["v", "u", "log"])


def _plant_functions(model: SpatialModel) -> dict[str, ca.Function]:
    """``plant_rhs(xp, v)`` (SX) and its RK4 step ``plant_step(xp, v, dt)`` (MX calling
    the right-hand side four times: one copy of the forward dynamics in the C)."""
    n = model.n
    xp, v = ca.SX.sym("xp", 3 * n), ca.SX.sym("v", n)
    K = model.sym["K"]
    q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
    s = model.sym
    M = ca.substitute(s["M"], s["q"], q)
    nb = ca.substitute(s["n"], ca.vertcat(s["q"], s["qd"]), ca.vertcat(q, qd))
    qdd = ltdl_solve(M, tau - nb, model.description.parent_joint_index())
    rhs = ca.Function("plant_rhs", [xp, v], ca.cse([ca.vertcat(qd, qdd, v - K * tau)]), ["xp", "v"], ["xpdot"])
    xm, vm, h = ca.MX.sym("xp", 3 * n), ca.MX.sym("v", n), ca.MX.sym("dt")
    k1 = rhs(xm, vm)
    k2 = rhs(xm + h / 2 * k1, vm)
    k3 = rhs(xm + h / 2 * k2, vm)
    k4 = rhs(xm + h * k3, vm)
    step = ca.Function("plant_step", [xm, vm, h], [xm + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                       ["xp", "v", "dt"], ["xp_next"])
    return {"plant_rhs": rhs, "plant_step": step}


def _impulse_function(model: SpatialModel) -> ca.Function:
    """``impulse(q, qd, F) -> qd_plus``: ``M (q'+ - q'-) = sum_p J_p^T F_p`` with ``F``
    (3 x P) the impulse (N s, world x, y, z) at each named point."""
    desc = model.description
    n = model.n
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    names = desc.point_names()
    F = ca.SX.sym("F", 3, len(names))
    # sum_p J_p^T F_p is the gradient of sum_p F_p . x_p(q): one reverse sweep over the kinematics
    pts = ca.substitute(model.sym["points"][:, :len(names)], model.sym["q"], q)
    gen = ca.gradient(ca.dot(ca.vec(F), ca.vec(pts)), q)
    M = model.mass_matrix(q)
    return ca.Function("impulse", [q, qd, F], [qd + ltdl_solve(M, gen, desc.parent_joint_index())],
                       ["q", "qd", "F"], ["qd_plus"])


def spatial_control_functions(model: SpatialModel) -> dict[str, ca.Function]:
    """Controller, closed loop, plant and impulse of a spatial robot, by name, for export."""
    n = model.n
    ctrl = spatial_controller_function(model)
    plant = _plant_functions(model)
    lay = spatial_param_layout(n, len(model.description.support))
    xp, des, p = ca.MX.sym("xp", 3 * n), ca.MX.sym("des", 4 * n), ca.MX.sym("p", layout_size(lay))
    v, _u, log = ctrl(xp, des, p)
    xn = plant["plant_step"](xp, v, _split(p, lay)["dt"])
    cl = ca.Function("closed_loop", [xp, des, p], [xn, log], ["xp", "des", "p"], ["xp_next", "log"])
    return {"controller": ctrl, "closed_loop": cl, "impulse": _impulse_function(model), **plant}
