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
rows' structural zeros; while no limit is enabled it runs over the rows of
priority 1 alone. A nominal pass decides first whether any row could bind
(:func:`spatial_controller_function`), so a step at rest forms no row. Laws: ``off`` (0) is the nominal control, ``nearest`` and ``weighted`` as
in the planar controller; ``min-norm`` (14) has no polygon form (it holds one
ZMP bound as an equality) and is refused by
:func:`zmpguard.runtime.spatial.pack_spatial_params`, as is ``capture``.
An unloaded sole (``f_z <= 0``, the ZMP undefined) drops the ZMP, friction, yaw and
contact rows and raises ``singular``: the welded-sole model no longer holds, and
the contact row's deadbeat recovery from ``f_z << 0`` would ask for an unbounded
jerk (an upward push on IHMC's Alexander on MuJoCo: the real sole lifts off, the
model's ``f_z`` reaches -5.7 kN within 3 ms and the contact row's jerk
``8.6e5`` against nominal's ``3e4`` blew the contact up; with the row kept the
bisected push limit was 11.0 N s, nominal control's 13.2; with it dropped every push
to 19 N s is recovered, docs/robustness.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca

from zmpguard.codegen.capture import (body_point_heights, held_nominal, spatial_capture_functions,
                                      spatial_capture_of_momentum)
from zmpguard.codegen.control import (CAPTURE_LEVEL, LAZY_TOL, LEVEL_SOFTNESS, any_flag, could_bind, cse_function,
                                      closed_loop_with,
                                      condition_rates, joint_box_bounds, motor_row_bounds, normalised_rows,
                                      limits_could_bind, qp_lexicographic, shared_carry,
                                      switching_rule)
from zmpguard.codegen.integrators import rk4_from
from zmpguard.codegen.model import ltdl_solve
from zmpguard.codegen.qp import BIG, select, qp_chain_used, qp_dims, state_layout
from zmpguard.codegen.spatial import SpatialModel, spatial_aba
from zmpguard.runtime.params import CONDITIONS, LAWS, SWITCHING, layout_size, offsets
from zmpguard.runtime.params import split as _split
from zmpguard.runtime.spatial import SPATIAL_KINDS, SPATIAL_WRENCH, spatial_log_layout, spatial_param_layout

__all__ = ["spatial_controller_function", "spatial_control_functions", "spatial_row_count", "spatial_layouts",
           "WrenchCondition", "wrench_conditions"]

def spatial_row_count(n: int, n_vertices: int) -> int:
    """QP rows: V edges, contact, friction (4), yaw (2), the capture point (V, ``law: capture``),
    joint box (n), motor (n)."""
    return 2 * n_vertices + 7 + 2 * n


def spatial_layouts(model: SpatialModel) -> dict[str, list[tuple[str, int]]]:
    """The manifest's layouts of a spatial build."""
    V = len(model.description.support)
    return {"param": spatial_param_layout(model.n, V), "log": spatial_log_layout(model.n, V)}


def _wrench_rates(model: SpatialModel) -> ca.Function:
    """``(q, qd, qdd, d_hat, w_off) -> (y, G, kappa, w, v0, Gw, w_dot0, com, zs, zs_dot)``: the outputs
    ``y = (p_x, p_y, f_x, f_y, f_z, n_z')`` of the ground wrench ``w``, their rates ``y' = G u + kappa``
    along ``x' = (q', q'', u)``, and ``v0``, the motor input ``v = d/dt tau + K tau`` at ``u = 0`` (so
    ``v = v0 + M u``, Sec. IV-A).

    With the disturbance estimate (:mod:`zmpguard.codegen.estimation`; both 0 without it, and then every
    output is the same number, ``x + 0`` being ``x``) the model is ``M q'' + n = tau + d_hat``: the
    motor torque is ``ID(q, q', q'') - d_hat`` (``v0 = d/dt ID + K (ID - d_hat)``, ``d_hat`` held over
    the step) and the ground wrench is the model's plus the estimator's correction ``w_off`` (held
    too, so its rate and gradients are the model's, evaluated at the corrected wrench).

    ``y = h(w)`` with ``p = (-n_y / f_z, n_x / f_z)`` and ``n_z' = n_z - p_x f_y + p_y f_x``, so by the
    chain rule ``G = J_h(w) G_w`` with ``G_w = dw/dq''`` from the composite pass
    (:func:`zmpguard.codegen.spatial.spatial_composite`), and ``kappa = J_h(w) w'_0`` with
    ``w'_0 = dw/d(q, q') . (q', q'')``; ``w'_0`` and ``d/dt tau`` at ``u = 0`` come from one forward
    AD sweep over the inverse dynamics (``J_h`` by AD of ``h``). Also ``Gw`` (6 x n, which is the
    momentum matrix: ``(P, H_O) = Gw q'``), the wrench's own rate ``w_dot0`` at ``u = 0``, the CoM, and
    the heights ``zs`` of the body points off the sole and their rates (the failure criterion's
    ground clearance): one function, so that all share the kinematics of one pass."""
    s = model.sym
    n = model.n
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    tw = ca.vertcat(s["tau"], s["wrench"])
    tw_dot = ca.jtimes(tw, ca.vertcat(q, qd), ca.vertcat(qd, qdd))
    ws = ca.SX.sym("w", SPATIAL_WRENCH)
    px, py = -ws[4] / ws[2], ws[3] / ws[2]
    h = ca.vertcat(px, py, ws[0], ws[1], ws[2], ws[5] - px * ws[1] + py * ws[0])
    out = ca.Function("zmp_of_wrench6", [ws], [h, ca.jacobian(h, ws)])
    d_hat, w_off = ca.SX.sym("d_hat", n), ca.SX.sym("w_off", SPATIAL_WRENCH)
    wrench = s["wrench"] + w_off
    y, J = out(wrench)
    G = ca.mtimes(J, s["Gw"])
    kappa = ca.mtimes(J, tw_dot[n:])
    v0 = tw_dot[:n] + s["K"] * (s["tau"] - d_hat)
    zs = body_point_heights(model)
    return ca.Function("wrench_rates", [q, qd, qdd, d_hat, w_off],
                       [y, G, kappa, wrench, v0, s["Gw"], tw_dot[n:], s["com"], zs, ca.jtimes(zs, q, qd)],
                       ["q", "qd", "qdd", "d_hat", "w_off"],
                       ["y", "G", "kappa", "w", "v0", "Gw", "w_dot0", "com", "zs", "zs_dot"])


@dataclass(frozen=True)
class WrenchCondition:
    """One condition on the ground wrench, ``y = c . y6 + off <= 0``, with
    ``y6 = (p_x, p_y, f_x, f_y, f_z, n_z')`` (:func:`_wrench_rates`); so its rate is
    ``y' = c . (G6 u + kappa6)``, one QP row ``g = G6^T c`` at ``level``, imposed while ``use``.
    ``coef`` holds the 6 coefficients (0.0 where a component does not enter)."""

    coef: tuple
    off: ca.SX
    use: ca.SX
    level: int

    def value(self, y6: ca.SX) -> ca.SX:
        """``c . y6 + off``."""
        return _combine(self.coef, [y6[k] for k in range(6)]) + self.off

    def rate(self, v6: ca.SX) -> ca.SX:
        """``c . v6`` for a vector of rates (``kappa6``, or ``y6'`` under some u)."""
        return _combine(self.coef, [v6[k] for k in range(6)])

    def gradient(self, G6: ca.SX) -> ca.SX:
        """``G6^T c`` (n): the row of ``u``."""
        return _combine(self.coef, [G6[k, :].T for k in range(6)])


def _combine(coef: tuple, parts: list) -> ca.SX:
    """``sum_k coef_k parts_k`` over the coefficients that are not a Python 0.0, in order."""
    out = None
    for c, x in zip(coef, parts):
        if isinstance(c, float) and c == 0.0:
            continue
        term = c * x
        out = term if out is None else out + term
    return out if out is not None else ca.SX(0)


def wrench_conditions(P: dict, V: int, on: ca.SX, loaded: ca.SX, en: dict) -> list[WrenchCondition]:
    """The conditions of priority 1, in the QP's row order: the ``V`` polygon edges
    ``e_i^T p - d_i <= 0``; contact ``f_min - f_z <= 0``; the friction pyramid
    ``+-f_x - mu f_z``, ``+-f_y - mu f_z <= 0``; the yaw moment about the ZMP ``+-n_z' - mu_yaw f_z <= 0``."""
    E = ca.reshape(P["edge_n"], 2, V)
    zmp_on = ca.logic_and(on, loaded)
    fr_on = ca.logic_and(ca.logic_and(on, loaded), en["friction"])
    z = 0.0
    out = [WrenchCondition((E[0, i], E[1, i], z, z, z, z), -P["edge_d"][i], zmp_on, 1) for i in range(V)]
    # contact too only while the model's sole is loaded: once its f_z <= 0 the welded-sole model no longer
    # describes the robot (the real sole has lifted: an upward push on IHMC's Alexander), and the deadbeat
    # recovery of f_min - f_z >> 0 would ask for a jerk without bound (measured: 8.6e5 against the nominal's 3e4,
    # MuJoCo's contact blew up); nominal control holds the posture until the sole is loaded again
    out.append(WrenchCondition((z, z, z, z, -1.0, z), P["f_min"], ca.logic_and(zmp_on, en["contact"]), 1))
    for k in (2, 3):
        for sgn in (1.0, -1.0):
            c = [z] * 6
            c[k], c[4] = sgn, -P["mu"]
            out.append(WrenchCondition(tuple(c), ca.SX(0), fr_on, 1))
    for sgn in (1.0, -1.0):
        c = [z] * 6
        c[5], c[4] = sgn, -P["mu_yaw"]
        out.append(WrenchCondition(tuple(c), ca.SX(0), fr_on, 1))
    return out


def _maxof(vals: list) -> ca.SX:
    out = vals[0]
    for v in vals[1:]:
        out = ca.fmax(out, v)
    return out


def _minof(v: ca.SX) -> ca.SX:
    out = v[0]
    for i in range(1, v.shape[0]):
        out = ca.fmin(out, v[i])
    return out


def _spatial_qp(n: int, m: int, levels: tuple, pattern: tuple, live: tuple, optional: tuple,
                rows: int | None = None, lex_pattern: tuple | None = None,
                lex_live: tuple | None = None) -> Callable[[ca.MX, ca.MX], ca.MX]:
    """``qp(need, data) -> res``, built in the caller's MX graph: the QP over the first ``rows``
    (default all ``m``) rows of the controller's and, if it is infeasible, the strictly lexicographic relaxation of the priority
    levels over all ``m`` rows (:func:`zmpguard.codegen.control.qp_lexicographic`; the rows left
    out are padded, off). ``res = (z, inset (2m), steps, phase)`` as :func:`qp_lexicographic`'s.

    The QP is :func:`zmpguard.codegen.qp.qp_chain_used` with ``pattern``, ``live`` and
    ``optional`` (the same iterates as the lexicographic relaxation's own first solve, cheaper),
    the iteration limit of the ``m``-row problem; the capture rows are soft, every other row hard.
    Only when that solve is infeasible does the relaxation run (at once, without a phase 0 of its own),
    with the ``m`` rows' ``lex_pattern`` and ``lex_live`` (default ``pattern`` and ``live``)."""
    k = m if rows is None else int(rows)
    run, dims = qp_chain_used(n, k, pattern, live, optional or None, max_iter=qp_dims(n, m).max_iter)
    lex = qp_lexicographic(n, m, tuple(levels), phase0=False, pattern=tuple(lex_pattern or pattern),
                           live=tuple(lex_live or live))
    soft0 = ca.DM([LEVEL_SOFTNESS[CAPTURE_LEVEL] if lv == CAPTURE_LEVEL else 0.0 for lv in levels[:k]])
    lay = state_layout(dims)
    st = ca.SX.sym("st", layout_size(lay))
    S = _split(st, lay)
    zk = ca.SX.zeros(m - k)
    ins = ca.vertcat(S["inset"][:k], zk, S["inset"][k:], zk)
    # the result of a feasible solve (SX: written in place by the switch's branch)
    extract = ca.Function("spatial_qp_res0", [st, ca.SX.sym("data", k * n + 2 * k)],
                          [ca.vertcat(S["z"], ins, S["steps"], 0.0)])
    o_inf = offsets(lay)["infeasible"][0]
    ndata = k * n + 2 * k
    r_in, d_in = ca.MX.sym("st", layout_size(lay)), ca.MX.sym("data", ndata)
    padded = ca.vertcat(d_in[:k * n], ca.DM.zeros((m - k) * n), d_in[k * n:k * n + k], BIG * ca.DM.ones(m - k),
                        d_in[k * n + k:], -BIG * ca.DM.ones(m - k))
    # the relaxation at once (this QP was its phase 0), its steps counted after this QP's
    r_lex = lex(1.0, padded)
    o_steps = offsets(lay)["steps"][0]
    relax = ca.Function("spatial_qp_relax", [r_in, d_in],
                        [ca.vertcat(r_lex[:-2], r_lex[-2] + r_in[o_steps], r_lex[-1])])
    d_in, s_in = ca.MX.sym("data", ndata), ca.MX.sym("soft", k)
    # the state of a QP that does not run: z = 0, no side, feasible (its result is zeros)
    none = ca.Function("spatial_qp_none", [d_in, s_in], [ca.DM.zeros(layout_size(lay))])
    needed = ca.Function.if_else("spatial_qp_needed", run, none)
    infeasible = ca.Function.if_else("spatial_qp_infeasible", relax, extract)

    def qp(need: ca.MX, data: ca.MX) -> ca.MX:
        # the two switches called in the caller's graph: each writes straight into its work (a
        # function around them would copy the state and the result once more)
        st0 = needed(need, data, soft0)
        return infeasible(st0[o_inf], st0, data)

    return qp


def spatial_controller_function(model: SpatialModel, lazy: bool = True) -> ca.Function:
    """``controller(xp, des, p) -> (v, u, log)``: one step (see the module doc).

    Inputs: plant state ``xp = (q, q', tau)`` (3n), desired sample
    ``des = (q_d, q'_d, q''_d, q'''_d)`` (4n), parameters ``p``
    (:func:`zmpguard.runtime.spatial.spatial_param_layout`). Outputs: motor input
    ``v`` (n), jerk ``u`` (n), log (:func:`zmpguard.runtime.spatial.spatial_log_layout`).

    The step is three parts (generated C runs only what a state needs):

    * the **nominal pass** (every step): q'' by L^T D L, the wrench outputs ``y6`` and their
      rates (``G6``, ``kappa6``), ``v0``, the capture point and the failure criterion
      (:func:`_capture_pass`), ``u_nom`` (under ``law: capture`` held while the robot is not
      captured, :func:`zmpguard.codegen.capture.held_nominal`), and whether any condition could
      bind (each one's value and one-step prediction under ``u_nom``, :func:`could_bind`); the joint
      and motor limits' tests sit behind a branch on their enables, so with none enabled
      they cost nothing. If nothing could bind, its output is the step's (``u = u_nom``,
      ``v = v0 + M u_nom``): the QP would see no violated side and return ``z = 0``;
    * the **rows** (when something could bind), from the nominal pass's values: the
      conditions of priority 1 (:func:`wrench_conditions`), the capture rows (one per edge,
      soft, ``law: capture``), and, behind the same branch, the joint box and motor rows;
      scaled and normalised (:func:`normalised_rows`);
    * the **QP** (only if a side is violated at ``z = 0``) and, if it is infeasible, the
      planar controller's strictly lexicographic relaxation of the priority levels
      (:func:`zmpguard.codegen.control.qp_lexicographic`).

    With every limit disabled, the joint box and motor rows are all off (both bounds
    ``BIG``): the QP then runs over the rows of priority 1 and the capture rows alone, with the
    full QP's iteration limit, which gives the same iterates (a side that is never violated is
    never picked). So each part returns what the full computation would, bit for bit (up to
    the sign of a zero); ``lazy=False`` always takes the rows branch (the tests compare the two).

    ``min-norm`` (14): when an edge switches on (u_nom would take the ZMP past it), the control
    is the least-norm jerk (``u0 = 0``, ``W = I``) that holds every switched-on edge as an
    equality (``e_i^T p`` reaches ``d_i`` at the next sample) and the others as inequalities;
    otherwise it acts like ``nearest``.
    """
    n = model.n
    desc = model.description
    V = len(desc.support)
    m = spatial_row_count(n, V)
    lay = spatial_param_layout(n, V)
    llay = spatial_log_layout(n, V)
    npar = layout_size(lay)
    jl = condition_rates(model)  # joint-limit invariance functions (the planar controller's own)
    wr = _wrench_rates(model)
    cap = spatial_capture_of_momentum(desc.total_mass, desc.gravity)
    K = model.sym["K"]
    s = model.sym

    def inputs() -> tuple[ca.SX, ca.SX, ca.SX, dict, ca.SX, ca.SX, ca.SX]:
        xp, des, p = ca.SX.sym("xp", 3 * n), ca.SX.sym("des", 4 * n), ca.SX.sym("p", npar)
        return xp, des, p, _split(p, lay), xp[:n], xp[n:2 * n], xp[2 * n:]

    def flags(P: dict, fz: ca.SX) -> dict:
        en = {c: P["enable"][i] > 0.5 for i, c in enumerate(CONDITIONS)}
        on = P["law"] > 0
        lim_on = ca.logic_and(on, any_flag([en[c] for c in ("position", "velocity", "torque", "input")]))
        loaded = fz > 0
        return {"en": en, "on": on, "loaded": loaded, "predictive": P["switching"] == SWITCHING["predictive"],
                "lim_on": lim_on, "cap_on": ca.logic_and(P["law"] == LAWS["capture"], loaded)}

    def sqd_of(P: dict) -> ca.SX:
        weighted = ca.logic_or(P["law"] == LAWS["weighted"], P["law"] == LAWS["capture"])
        return ca.sqrt(select(weighted, P["w"] * P["w"], ca.SX.ones(n)))

    def edges(P: dict) -> tuple[ca.SX, list]:
        return ca.reshape(P["edge_n"], 2, V), [P["edge_d"][i] for i in range(V)]

    def capture_values(P: dict, Y: ca.SX) -> list:
        """The capture condition per edge, ``e_i . Y - (d_i - cp_inset)`` (m)."""
        E, d = edges(P)
        return [E[0, i] * Y[0] + E[1, i] * Y[1] - (d[i] - P["cp_inset"]) for i in range(V)]

    def capture_rate(P: dict, i: int, v2: ca.SX) -> ca.SX:
        E, _ = edges(P)
        return E[0, i] * v2[0] + E[1, i] * v2[1]

    # ------------------------------------------------ the nominal pass (SX)
    def nominal_pass(capture: bool) -> tuple[list, list, list, list]:
        """The nominal pass's ``(inputs, (v, u, log), carried, (maybe, lim_on))``; ``capture``: the whole
        pass, run under ``law: capture`` (the held nominal, the capture rows' rates and their tests).
        Another law skips those: its ``s = 1`` leaves ``u_nom`` as it is and its ``xi_f`` is ``xi``, so
        the other pass gives the whole one's numbers (up to the sign of a zero; the tests compare the
        two), and its capture rows are off (their rates are carried as zeros)."""
        xp, des, p, P, q, qd, tau = inputs()
        M = ca.substitute(s["M"], s["q"], q)
        nb = ca.substitute(s["n"], ca.vertcat(s["q"], s["qd"]), ca.vertcat(q, qd))
        # the model with the estimated unmodelled joint torques (p.d_hat, 0 without estimation: then
        # tau + 0 is tau, bit for bit): M q'' + n = tau + d_hat; the ground wrench corrected by p.w_off
        qdd = ltdl_solve(M, tau + P["d_hat"] - nb, desc.parent_joint_index())
        y6, G6, k6, wrench, v0, Gw, wd0, com, zs, zs_dot = wr(q, qd, qdd, P["d_hat"], P["w_off"])
        F = flags(P, y6[4])
        C = dict(zip(cap.name_out(), cap(com, ca.mtimes(Gw, qd), wrench, wd0, P["cp_lam"], P["cp_alpha"])))
        # Y' = GY u + kY: only law: capture forms its rows (another law carries zeros, its rows are off)
        C["GY"], C["kY"] = (ca.mtimes(C["J_w"], Gw), C["k"]) if capture else (ca.SX.zeros(2, n), ca.SX.zeros(2))
        C["clearance"] = _minof(zs + P["fail_horizon"] * zs_dot) if zs.shape[0] else ca.SX(1e9)
        ycap = capture_values(P, C["Y"])
        cp_y = _maxof(ycap)
        D = _split(des, [("q", n), ("qd", n), ("qdd", n), ("qddd", n)])
        u_nom = D["qddd"] + P["KA"] * (D["qdd"] - qdd) + P["KD"] * (D["qd"] - qd) + P["KP"] * (D["q"] - q)
        # law: capture holds the nominal's posture feedback while the capture point is not captured
        if capture:
            u_nom, _ = held_nominal(u_nom, qd, qdd, P["KD"], P["KA"], cp_y, P["cp_hold"], F["cap_on"], C["motion"])
        v_nom = v0 + ca.mtimes(M, u_nom)  # v(u) = v0 + M u, at u = u_nom
        dtp = select(F["predictive"], P["dt"], 0.0)
        y6_nom = ca.mtimes(G6, u_nom) + k6  # the wrench outputs' rates under u_nom
        near = [could_bind(c.value(y6), c.rate(y6_nom), c.use, dtp)
                for c in wrench_conditions(P, V, F["on"], F["loaded"], F["en"])]
        # the capture rows are always predictive inside (y + dt y' <= 0) and ask for less outside
        if capture:
            Y_nom = ca.mtimes(C["GY"], u_nom) + C["kY"]
            near += [could_bind(ycap[i], capture_rate(P, i, Y_nom), F["cap_on"], P["dt"]) for i in range(V)]
        a, b = G6[0:2, :].T, -k6[0:2]  # p' = a^T u - b
        sing0 = ca.logic_and(F["on"], ca.logic_not(F["loaded"]))
        prate = ca.mtimes(a.T, u_nom) - b
        # the failure criterion (zmpguard.runtime.studies.failure): the capture point beyond the admissible
        # polygon by fail_margin, the ZMP off the real sole (fail_zmp past the admissible polygon), an
        # unloaded sole, or a body point about to touch the ground (under law: capture the capture point
        # the law keeps, with its share of the momentum)
        E, d = edges(P)
        xi_f = select(P["law"] == LAWS["capture"], C["xi_a"], C["xi"]) if capture else C["xi"]
        out_f = _maxof([E[0, i] * xi_f[0] + E[1, i] * xi_f[1] - d[i] for i in range(V)])
        out_p = _maxof([E[0, i] * y6[0] + E[1, i] * y6[1] - d[i] for i in range(V)])
        fail = select(ca.logic_or(ca.logic_or(out_f > P["fail_margin"], out_p > P["fail_zmp"]),
                                ca.logic_or(ca.logic_not(F["loaded"]), C["clearance"] < 0)), 1, 0)
        cap_log = ca.vertcat(C["xi"], C["omega0"], cp_y, 0, fail, C["clearance"], xi_f)
        z8 = ca.SX.zeros(len(SPATIAL_KINDS))
        log_nom = ca.vertcat(y6[0:2], prate, ca.SX.zeros(V), sing0, wrench, qdd, u_nom, u_nom, v_nom, z8, 0, 0, cap_log)
        # the carry holds every value of the nominal's output (v, u, log): the step's skip branch writes
        # them from it (the nominal itself writes no output that the rows branch would overwrite)
        named = [("u_nom", u_nom), ("qdd", qdd), ("M", M), ("v0", v0), ("v_nom", v_nom), ("y6", y6),
                 ("G6", G6), ("k6", k6), ("wrench", wrench), ("Y", C["Y"]), ("GY", C["GY"]),
                 ("kY", C["kY"]), ("cap_log", cap_log), ("log_nom", log_nom)]
        return [xp, des, p], [v_nom, u_nom, log_nom], named, [select(any_flag(near), 1, 0), select(F["lim_on"], 1, 0)]

    ins_c, out_c, named_c, flags_c = nominal_pass(True)
    cvals, unpack, pack = shared_carry(named_c)
    ncarry = cvals.shape[0]
    nominal_capture = cse_function("spatial_controller_nominal_capture", ins_c, [cvals] + flags_c)
    ins_o, out_o, named_o, flags_o = nominal_pass(False)
    nominal_other = cse_function("spatial_controller_nominal", ins_o, [pack(named_o)] + flags_o)
    by_law = ca.Function.if_else("spatial_nominal_capture", nominal_capture, nominal_other)
    o_law = offsets(lay)["law"][0]

    def nominal(xp_m: ca.MX, des_m: ca.MX, p_m: ca.MX, capture_m: ca.MX) -> list:
        # the switch called in the step's own graph: it writes straight into the step's work
        # (an MX function around it would copy its 800 outputs on every call)
        return by_law(capture_m, xp_m, des_m, p_m)

    # the nominal's step output (v, u, log) from its carry: the skip branch (SX, it writes the
    # step's outputs in place; the same values, so bitwise the nominal's)
    cy_k = ca.SX.sym("carry", ncarry)
    Cn = unpack(cy_k)
    skip_out = [Cn["v_nom"], Cn["u_nom"], Cn["log_nom"]]

    def carried() -> tuple[ca.SX, ca.SX, ca.SX, dict, ca.SX, ca.SX, ca.SX, ca.SX, dict]:
        xp, des, p, P, q, qd, tau = inputs()
        cy = ca.SX.sym("carry", ncarry)
        return xp, des, p, P, q, qd, tau, cy, unpack(cy)

    def limit_rows(P: dict, q: ca.SX, qd: ca.SX, tau: ca.SX, C: dict, F: dict) -> tuple[list, list]:
        """The joint box and motor rows ``(hi, lo, kind_hi, kind_lo)`` and their gradients."""
        R = dict(zip(jl.name_out(), jl(q, qd, C["qdd"], P["lam_q"], P["lam_v"], P["q_lo"], P["q_hi"],
                                       P["qd_max"])))
        bound = switching_rule(P, F["predictive"], P["dt"])
        eye = ca.SX.eye(n)
        rows = [eye[:, j] for j in range(n)] + [C["M"][j, :].T for j in range(n)]
        bnds = (joint_box_bounds(R, C["u_nom"], F["on"], F["en"], bound)
                + motor_row_bounds(C["M"], C["v0"], K, tau, C["u_nom"], P, F["on"], F["en"], bound))
        return rows, bnds

    # ------------------------------------------------ the limits' tests (SX; with a limit enabled)
    xp, des, p, P, q, qd, tau, cy, C = carried()
    F = flags(P, C["y6"][4])
    dtp = select(F["predictive"], P["dt"], 0.0)
    R = dict(zip(jl.name_out(), jl(q, qd, C["qdd"], P["lam_q"], P["lam_v"], P["q_lo"], P["q_hi"], P["qd_max"])))
    near = limits_could_bind(R, C["u_nom"], C["v_nom"], tau, K, P, F["on"], F["en"], dtp)
    lim_test = cse_function("spatial_limits_could", [xp, p, cy], [select(any_flag(near), 1, 0)])
    lim_none = ca.Function("spatial_limits_off", [xp, p, cy], [ca.SX(0)])

    # ------------------------------------------------ the rows (SX)
    def rows_pass(capture: bool) -> tuple[ca.Function, ca.SX, int, int]:
        """The rows of priority 1 and the capture rows, normalised: ``(function, data, n_wrench, rows)``.
        ``capture``: as run under ``law: capture``; another law's capture rows are off (``hi = BIG``,
        ``g = 0``: what its carried zero rates give, folded), so it forms no capture row."""
        xp, des, p, P, q, qd, tau, cy, C = carried()
        F = flags(P, C["y6"][4])
        bound = switching_rule(P, F["predictive"], P["dt"])
        G6c, k6c, y6c = C["G6"], C["k6"], C["y6"]
        rows, his, acts = [], [], []
        for c in wrench_conditions(P, V, F["on"], F["loaded"], F["en"]):
            g = c.gradient(G6c)
            hb, imp = bound(c.value(y6c), c.rate(k6c), ca.dot(g, C["u_nom"]))
            rows.append(ca.vec(g))
            his.append(select(ca.logic_and(c.use, imp), hb, BIG))
            # switched on: the one-step prediction under u_nom reaches the bound (predictive), or
            # on or beyond it and not decreasing (paper)
            yv, yr = c.value(y6c), c.rate(k6c) + ca.dot(g, C["u_nom"])
            acts.append(ca.logic_and(c.use, select(F["predictive"], yv + P["dt"] * yr >= 0,
                                                 ca.logic_and(yv >= 0, yr >= 0))))
        n_wrench = len(rows)
        assert n_wrench == V + 7
        # min-norm (14): the switched-on edges held as equalities, u0 = 0, W = I
        mn = ca.logic_and(P["law"] == LAWS["min-norm"], any_flag(acts[:V]))
        los: list = [select(ca.logic_and(mn, acts[i]), his[i], -BIG) for i in range(V)] + [-BIG] * 7
        # the capture point (law: capture): y = e_i . Y - (d_i - cp_inset) <= 0 per edge, always soft
        # (CAPTURE_LEVEL). Inside, the predictive y + dt y' <= 0; outside (after a push) the recovery
        # y' <= -cp_rate y, not -y/dt, which would ask for an impulsive correction.
        ycap = capture_values(P, C["Y"])
        E, _d = edges(P)
        for i in range(V):
            if capture:
                g = E[0, i] * C["GY"][0, :].T + E[1, i] * C["GY"][1, :].T
                kap = capture_rate(P, i, C["kY"])
                hb = -kap - ycap[i] * select(ycap[i] <= 0, 1 / P["dt"], P["cp_rate"])
                rows.append(ca.vec(g))
                his.append(select(F["cap_on"], hb, BIG))
            else:
                rows.append(ca.SX.zeros(n))
                his.append(ca.SX(BIG))
            los.append(-BIG)
        n_single = len(rows)
        assert n_single == 2 * V + 7
        u0 = select(mn, 0, C["u_nom"])
        sqd = select(mn, 1, sqd_of(P))
        data, need, sing = normalised_rows(rows, his, los, u0, sqd, P["sing_tol"],
                                           ca.logic_and(F["on"], ca.logic_not(F["loaded"])))
        # the data in one piece: the QP of the rows of priority 1 takes it as it is
        f = cse_function("spatial_controller_rows" + ("_capture" if capture else ""), [xp, des, p, cy],
                          [ca.densify(data), need, sing, select(mn, 1, 0)])
        return f, data, n_wrench, n_single

    core, data_c, n_wrench, n_single = rows_pass(True)
    core_other = rows_pass(False)[0]
    k1 = n_single
    pattern_c = [tuple(c for c in range(n) if not data_c[i * n + c].is_zero()) for i in range(k1)]

    xp, des, p, P, q, qd, tau, cy, C = carried()
    F = flags(P, C["y6"][4])
    sqd = sqd_of(P)
    rows_l, bnds = limit_rows(P, q, qd, tau, C, F)
    k2 = 2 * n
    data_l, need_l, sing_l = normalised_rows(rows_l, [bd[0] for bd in bnds], [bd[1] for bd in bnds], C["u_nom"], sqd,
                                             P["sing_tol"], ca.SX(0))
    khi_l, klo_l = ca.vertcat(*[bd[2] for bd in bnds]), ca.vertcat(*[bd[3] for bd in bnds])
    # the whole QP's data (G, hi, lo of every row) in one piece: the rows of priority 1 and the capture rows
    # come in (``rows``, the rows function's data) and go out in their places between the limit rows' (the
    # step's MX graph would otherwise copy both into a new vector)
    kn = k1 * n
    rows_in = ca.SX.sym("rows", kn + 2 * k1)
    lim_rows = cse_function("spatial_limit_rows", [xp, des, p, cy, rows_in], [
        ca.vertcat(rows_in[:kn], ca.densify(data_l[:k2 * n]), rows_in[kn:kn + k1],
                   ca.densify(data_l[k2 * n:k2 * n + k2]), rows_in[kn + k1:], ca.densify(data_l[k2 * n + k2:])),
        need_l, sing_l, ca.densify(khi_l), ca.densify(klo_l)])
    pattern_l = [tuple(c for c in range(n) if not data_l[i * n + c].is_zero()) for i in range(k2)]
    levels = [1] * n_wrench + [CAPTURE_LEVEL] * V + [2] * n + [3] * n
    assert len(levels) == m

    # the QP (qp_chain_used: the planar controller's Goldfarb-Idnani iterates to the last bit, at
    # a cost in the sides actually active) and, if it is infeasible, the strictly lexicographic
    # relaxation; the pick skips the rows' structural zeros (the joint box rows are unit vectors,
    # M has the zeros of the tree) and the lower sides of the rows that have none (the edges'
    # are live for min-norm's equalities)
    pattern = tuple(pattern_c) + tuple(pattern_l)
    live = tuple(range(m)) + tuple(m + i for i in range(V)) + tuple(m + i for i in range(n_single, m))
    # the capture rows are off unless law: capture, the joint box and motor rows unless a limit is
    # enabled: the QP's picks skip them then
    cap_rows = tuple(range(n_wrench, n_single))
    lean = _spatial_qp(n, m, tuple(levels), tuple(pattern), live, cap_rows + tuple(range(n_single, m)))
    # with every limit off, the QP over the rows of priority 1 and the capture rows alone: the same
    # iterates (the other rows are never violated, so never picked), with the full QP's iteration
    # limit; its relaxation pads the limit rows (off) and runs the full one's
    live_1 = tuple(range(n_single)) + tuple(n_single + i for i in range(V))
    lean_1 = _spatial_qp(n, m, tuple(levels), tuple(pattern_c), live_1, cap_rows, rows=n_single,
                         lex_pattern=tuple(pattern), lex_live=live)

    # ------------------------------------------------ the applied control and the log (SX): v = v0 + M u
    res_s = ca.SX.sym("res", n + 2 * m + 2)
    p_s = ca.SX.sym("p", npar)
    cy_s = ca.SX.sym("carry", ncarry)
    sing_s, khi_l_s, klo_l_s, mn_s = ca.SX.sym("sing"), ca.SX.sym("khi", k2), ca.SX.sym("klo", k2), ca.SX.sym("mn")
    Ps, Cs = _split(p_s, lay), unpack(cy_s)
    z_s, ins_s = res_s[:n], res_s[n:n + 2 * m]
    steps_s, phase_s = res_s[n + 2 * m], res_s[n + 2 * m + 1]
    khi_s = ca.vertcat(ca.SX.zeros(n_single), khi_l_s)
    klo_s = ca.vertcat(ca.SX.zeros(n_single), klo_l_s)
    failed_all = phase_s > 3.5
    mn_on = mn_s > 0.5
    u = select(failed_all, Cs["u_nom"], select(mn_on, 0, Cs["u_nom"]) + select(mn_on, 1, sqd_of(Ps)) * z_s)
    ins = select(failed_all, ca.SX.zeros(2 * m), ins_s)
    act_hi, act_lo = ins[:m], ins[m:]

    def anyof(v: ca.SX) -> ca.SX:
        return select(ca.sum1(v) > 0.5, 1, 0)

    box = slice(n_single, n_single + n)
    mot = slice(n_single + n, n_single + 2 * n)
    edge_act = act_hi[0:V] + act_lo[0:V]  # min-norm's equalities may hold at either side
    act = ca.vertcat(
        anyof(edge_act), act_hi[V], anyof(act_hi[V + 1:V + 5]), anyof(act_hi[V + 5:V + 7]),
        anyof(ca.vertcat(act_hi[box] * (1 - khi_s[box]), act_lo[box] * (1 - klo_s[box]))),
        anyof(ca.vertcat(act_hi[box] * khi_s[box], act_lo[box] * klo_s[box])),
        anyof(ca.vertcat(act_hi[mot] * (1 - khi_s[mot]), act_lo[mot] * (1 - klo_s[mot]))),
        anyof(ca.vertcat(act_hi[mot] * khi_s[mot], act_lo[mot] * klo_s[mot])),
    )
    assert act.shape[0] == len(SPATIAL_KINDS)
    v = Cs["v0"] + ca.mtimes(Cs["M"], u)
    a_s, b_s = Cs["G6"][0:2, :].T, -Cs["k6"][0:2]
    prate = ca.mtimes(a_s.T, u) - b_s
    cl = Cs["cap_log"]
    cap_log = ca.vertcat(cl[:4], anyof(act_hi[V + 7:n_single]), cl[5:])
    log = ca.vertcat(Cs["y6"][0:2], prate, select(edge_act > 0.5, 1, 0), sing_s, Cs["wrench"], Cs["qdd"], u,
                     Cs["u_nom"], v, act, phase_s, steps_s, cap_log)
    assert log.shape[0] == layout_size(llay)
    post = cse_function("spatial_controller_apply", [res_s, p_s, cy_s, sing_s, khi_l_s, klo_l_s, mn_s], [v, u, log])

    # ------------------------------------------------ the step (MX)
    # One switch on the nominal pass's verdict, each branch writing the step's outputs (a nested MX
    # function would copy the 166 outputs once per level): the nominal's output from its carry
    # (nothing could bind), the rows of priority 1 and the capture rows with their QP (no limit
    # enabled: the others are all off), every row and the full QP (a limit enabled); the last two
    # each as run under law: capture and under another law (whose capture rows are off).
    def mx_in() -> tuple[ca.MX, ca.MX, ca.MX, ca.MX]:
        return ca.MX.sym("xp", 3 * n), ca.MX.sym("des", 4 * n), ca.MX.sym("p", npar), ca.MX.sym("carry", ncarry)

    def with_limits_of(rows_f: ca.Function, name: str) -> ca.Function:
        xp_m, des_m, p_m, cy_m = mx_in()
        dc, needc, singc, mnc = rows_f(xp_m, des_m, p_m, cy_m)
        data_m, needl, singl, khi_m, klo_m = lim_rows(xp_m, des_m, p_m, cy_m, dc)
        res_m = lean(ca.logic_or(needc, needl), data_m)
        return ca.Function(name, [xp_m, des_m, p_m, cy_m],
                           list(post(res_m, p_m, cy_m, ca.logic_or(singc, singl), khi_m, klo_m, mnc)))

    # every row under law: capture, and under another law without the capture rows' work (they are off:
    # the other rows function forms none, what the capture one gives them from the carried zero rates)
    with_limits_capture = with_limits_of(core, "spatial_controller_limits_capture")
    with_limits = with_limits_of(core_other, "spatial_controller_limits")
    z2 = ca.MX(ca.DM.zeros(k2))

    def no_limits_of(rows_f: ca.Function, name: str) -> ca.Function:
        xp_m, des_m, p_m, cy_m = mx_in()
        dc, needc, singc, mnc = rows_f(xp_m, des_m, p_m, cy_m)
        return ca.Function(name, [xp_m, des_m, p_m, cy_m], list(post(lean_1(needc, dc), p_m, cy_m, singc, z2, z2, mnc)))

    no_limits_capture = no_limits_of(core, "spatial_controller_no_limits_capture")
    no_limits = no_limits_of(core_other, "spatial_controller_no_limits")
    keep = ca.Function("spatial_controller_skip", [ca.SX.sym("xp", 3 * n), ca.SX.sym("des", 4 * n),
                                                   ca.SX.sym("p", npar), cy_k], skip_out)
    xp_m, des_m, p_m, _ = mx_in()
    capture_m = p_m[o_law] == LAWS["capture"]
    cy_n, maybe_n, lim_n = nominal(xp_m, des_m, p_m, capture_m)
    if lazy:
        # the limits' tests only while a limit is enabled and nothing else could bind already
        maybe_l = ca.Function.if_else("spatial_limits_test", lim_test, lim_none)(
            ca.logic_and(lim_n, ca.logic_not(maybe_n)), xp_m, p_m, cy_n)
        # 0: skip; 1 (another law) or 2 (law: capture): the rows of priority 1 and the capture rows and
        # their QP; 3 (another law) or 4 (law: capture): every row
        which = ca.if_else(ca.logic_or(maybe_n, maybe_l), ca.if_else(lim_n, 3, 1) + capture_m, 0)
        out = ca.Function.conditional("spatial_controller_lazy", [keep, no_limits, no_limits_capture, with_limits],
                                      with_limits_capture)(which, xp_m, des_m, p_m, cy_n)
    else:
        out = ca.Function.conditional("spatial_limits", [no_limits, no_limits_capture, with_limits],
                                      with_limits_capture)(ca.if_else(lim_n, 2, 0) + capture_m, xp_m, des_m, p_m, cy_n)
    return ca.Function("controller", [xp_m, des_m, p_m], list(out), ["xp", "des", "p"], ["v", "u", "log"])


def _plant_functions(model: SpatialModel) -> dict[str, ca.Function]:
    """``plant_rhs(xp, v)`` (SX), its RK4 step ``plant_step(xp, v, dt)`` (MX calling the
    right-hand side four times: one copy of the forward dynamics in the C) and
    ``plant_rhs_at(xp, v, qdd)``, the right-hand side at a known ``q''`` (the controller's).

    The plant's forward dynamics is the articulated-body algorithm (:func:`spatial_aba`): the
    model's ``q''`` to rounding, in about 0.6x the operations of CRBA and L^T D L for talos3d
    (the controller keeps L^T D L, whose factor M it needs anyway)."""
    n = model.n
    xp, v, qdd_in = ca.SX.sym("xp", 3 * n), ca.SX.sym("v", n), ca.SX.sym("qdd", n)
    K = model.sym["K"]
    q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
    qdd = spatial_aba(model.description, q, qd, tau)
    # never_inline: the closed loop's SX step calls it (one copy of the forward dynamics in the C)
    rhs = ca.Function("plant_rhs", [xp, v], ca.cse([ca.vertcat(qd, qdd, v - K * tau)]), ["xp", "v"], ["xpdot"],
                      {"never_inline": True})
    rhs_at = ca.Function("plant_rhs_at", [xp, v, qdd_in], [ca.vertcat(qd, qdd_in, v - K * tau)])
    xm, vm, h = ca.MX.sym("xp", 3 * n), ca.MX.sym("v", n), ca.MX.sym("dt")
    step = ca.Function("plant_step", [xm, vm, h], [rk4_from(lambda x: rhs(x, vm), xm, rhs(xm, vm), h)],
                       ["xp", "v", "dt"], ["xp_next"])
    return {"plant_rhs": rhs, "plant_step": step, "plant_rhs_at": rhs_at}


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
    """Controller, closed loop, plant and impulse of a spatial robot, by name, for export.

    The closed loop's plant step starts from the controller's own ``q''``: its first RK4
    stage is the right-hand side at the step's state, whose forward dynamics the controller
    has just evaluated (by L^T D L; the plant's articulated-body ``q''`` agrees to rounding),
    and only the three later stages evaluate it again."""
    n = model.n
    V = len(model.description.support)
    ctrl = spatial_controller_function(model)
    plant = _plant_functions(model)
    cl = closed_loop_with(n, ctrl, plant["plant_step"], spatial_param_layout(n, V),
                          (plant["plant_rhs"], plant["plant_rhs_at"], offsets(spatial_log_layout(n, V))["qdd"][0]))
    plant = {k: f for k, f in plant.items() if k != "plant_rhs_at"}
    return {"controller": ctrl, "closed_loop": cl, "impulse": _impulse_function(model), **plant,
            **spatial_capture_functions(model)}
