"""The invariance controller and the closed-loop plant as CasADi functions.

Plant (eqs. (1), (2)): state ``xp = (q, q', tau)`` (3n), input ``v`` (n),
``q'' = M^-1 (tau - n)`` by L^T D L, ``tau' = v - K tau``.

Controller step (Secs. III-IV). From the plant state the controller forms the
linearised state ``x = (q, q', q'')`` with q'' from the forward dynamics, then:

* nominal control in jerk form (Sec. IV-B)
  ``u_nom = q'''_d + K_A (q''_d - q'') + K_D (q'_d - q') + K_P (q_d - q)``;
* the two outputs ``y1 = r - y_u <= 0`` (eq. (20)) and ``y2 = y_l - r <= 0``
  (eq. (21)), whose rates are ``y1' = r' = a^T u - b`` and ``y2' = -r'``
  with ``a, b`` of eq. (22) from :mod:`zmpguard.codegen.model`;
* the switching law (12) on both outputs, and when a bound is active the
  corrective control solving ``a^T u = c`` by one of the laws
  min-norm (14), nearest to nominal (15) or weighted (17) (diagonal W);
* ``v = v(u)`` (Sec. IV-A) from the model's exact derivative.

Every setting is a run-time parameter (vector ``p``, see :func:`param_layout`),
so one compiled library serves every scenario.

Switching modes (``p.switching``):

* ``0`` paper: corrective when ``y >= 0`` and ``y'(u_nom) >= 0`` (eq. (12)),
  target ``y' = -gamma * max(y, 0)`` (``gamma = 0`` is the paper's ``y' = 0``).
  In sampled time the ZMP overshoots the bound by about ``|r'| dt``.
* ``1`` predictive (default): the sampled-time form of (12). The ZMP one step
  ahead under nominal control, ``y + dt y'(u_nom)``, decides; the corrective
  control then aims the ZMP at the bound at the next sample,
  ``y' = -y / dt``. As ``dt -> 0`` it is the paper's law.

A singular configuration (``a^T W^2 a`` below ``sing_tol``, i.e. the relative
degree is lost) falls back to the nominal control and raises the ``singular``
flag; no division by a vanishing quantity is ever formed. So does an unloaded
foot (vertical ground force ``f_z <= 0``), where the ZMP is undefined.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import casadi as ca
import numpy as np

from zmpguard.codegen.capture import capture_rates, ground_clearance_expr, held_nominal, planar_body_point_heights
from zmpguard.codegen.integrators import rk4_from, rk4_step
from zmpguard.codegen.model import PlanarModel, ltdl_solve
from zmpguard.codegen.qp import BIG, TOL_V, select, qp_chain, qp_dims, qp_initial_state, state_layout, state_offsets
from zmpguard.codegen.qp_factor import qp_chain_factored_from, qp_warm_factored
from zmpguard.codegen.rates import affine_rate, jerk_coordinates
from zmpguard.runtime.params import CONDITIONS, KINDS, LAWS, SWITCHING, layout_size, param_layout
from zmpguard.runtime.params import offsets
from zmpguard.runtime.params import split as _split

__all__ = [
    "LAWS",
    "any_flag",
    "could_bind",
    "limits_could_bind",
    "box_could_bind",
    "shared_carry",
    "SWITCHING",
    "param_layout",
    "log_layout",
    "corrective_control",
    "controller_function",
    "normalised_rows",
    "switching_rule",
    "clearance_rates",
    "limb_joints",
    "nearest_to_ground",
    "CLEARANCE",
    "CLEARANCE_ROWS",
    "joint_box_bounds",
    "motor_row_bounds",
    "plant_functions",
    "closed_loop_function",
    "impulse_function",
    "control_functions",
    "RowList",
    "closed_loop_with",
    "qp_lexicographic",
    "qp_phases",
    "cse_function",
    "LEVEL_SOFTNESS",
    "CAPTURE_LEVEL",
]

def log_layout(n: int) -> list[tuple[str, int]]:
    """Per-step log of the closed-loop step: what the controller computed at the
    start of the step. ``r`` ZMP (m), ``rdot`` its rate under the applied u (m/s),
    ``mode`` (0 nominal, +1 corrective at the upper bound, -1 at the lower),
    ``singular`` flag, ``fz`` vertical ground force (N), ``qdd`` (rad/s^2),
    ``u`` applied jerk, ``u_nom`` nominal jerk (rad/s^3), ``v`` motor input,
    ``fx`` horizontal ground force (N; |fx| / fz is the friction the foot needs),
    ``act`` 0/1 per condition kind (``KINDS`` order) active in the QP's solution,
    ``infeasible`` the number of priority relaxations the step needed (0-3; 4: none
    sufficed and the control is nominal), ``qp_steps`` active-set changes of the QP;
    ``xi`` the capture point of the whole-body CoM (m, :mod:`zmpguard.codegen.capture`),
    ``omega0`` its pendulum rate (1/s), ``cp_y`` the larger of its two invariance functions
    (m; > 0: the capture condition is violated), ``cp_act`` 0/1 the capture row active in the
    QP (``law: capture``), ``fail`` 0/1 the failure criterion (see :mod:`zmpguard.runtime.failure`),
    ``clearance`` the least predicted height of a body point (m, :func:`ground_clearance_expr`),
    ``xi_f`` the capture point the criterion watches (m: ``xi`` itself, under ``law: capture`` the
    law's kept ``xi + cp_alpha L/(m c_z omega0)``)."""
    return [("r", 1), ("rdot", 1), ("mode", 1), ("singular", 1), ("fz", 1),
            ("qdd", n), ("u", n), ("u_nom", n), ("v", n), ("fx", 1),
            ("act", len(KINDS)), ("infeasible", 1), ("qp_steps", 1),
            ("xi", 1), ("omega0", 1), ("cp_y", 1), ("cp_act", 1), ("fail", 1), ("clearance", 1), ("xi_f", 1)]


def corrective_control(
    a: ca.SX, c: ca.SX, u_nom: ca.SX, w: ca.SX, law: ca.SX, sing_tol: ca.SX
) -> tuple[ca.SX, ca.SX]:
    """Solve ``a^T u = c`` by the selected law; returns ``(u, singular)``.

    The laws are the minimisers of an equality-constrained least-squares problem,
    written from its KKT conditions ``u = u0 + D a lambda``, ``a^T u = c``:

    * min-norm (14): ``min |u|^2``, u0 = 0, D = I;
    * nearest (15): ``min |u - u_nom|^2``, u0 = u_nom, D = I;
    * weighted (17): ``min |W^-1 (u - u_nom)|^2``, u0 = u_nom, D = W^2.

    ``lambda = (c - a^T u0) / (a^T D a)``. When ``a^T D a < sing_tol`` the
    control is ``u_nom`` and ``singular = 1``.
    """
    n = a.shape[0]
    is_w = law == LAWS["weighted"]
    is_mn = law == LAWS["min-norm"]
    d = ca.if_else(is_w, w * w, ca.SX.ones(n))
    u0 = ca.if_else(is_mn, ca.SX.zeros(n), u_nom)
    ada = ca.dot(a, d * a)
    singular = ada < sing_tol
    lam = (c - ca.dot(a, u0)) / ca.if_else(singular, 1.0, ada)
    u = ca.if_else(singular, u_nom, u0 + d * a * lam)
    return u, singular


#: softness of a relaxed row in the conflict phases, by priority level (1 highest):
#: phase 1 relaxes level 3, phase 2 levels 2-3, phase 3 every level (see controller_function)
LEVEL_SOFTNESS = {1: 1e-10, 2: 1e-7, 3: 1e-4, 4: 1e-4}
#: the priority level of the capture-point row (law: capture): soft in every phase, so it gives
#: way to every other condition and never makes the QP infeasible
CAPTURE_LEVEL = 4


def cse_function(name: str, ins: list, outs: list) -> ca.Function:
    """An SX function with common subexpressions merged (the build applies CSE only
    to the functions it exports, not to the ones they call)."""
    return ca.Function(name, ins, ca.cse(outs))


def could_bind(y: ca.SX, yd: ca.SX, use: ca.SX, dtp: ca.SX) -> ca.SX:
    """Whether the condition ``y <= 0`` may bind this step: its one-step prediction
    ``y + dtp y'`` under ``u_nom`` (``dtp = dt`` predictive, 0 paper) within a margin far
    above the rounding difference to the rows' own evaluation (:data:`LAZY_TOL`)."""
    t = dtp * yd
    return ca.logic_and(use, y + t + LAZY_TOL * (ca.fabs(y) + ca.fabs(t)) > -LAZY_TOL)


def box_could_bind(p_hi: ca.SX, half: ca.SX) -> ca.SX:
    """Whether either side of a box condition may bind this step (:func:`could_bind` for both
    sides at once): ``p_hi`` is the upper side's one-step prediction ``y_hi + dtp y_hi'`` and
    the lower side's is its mirror ``-p_hi - 2 half`` (``half``: half the box's width, so that
    ``y_lo = -y_hi - 2 half`` and ``y_lo' = -y_hi'``). The larger of the two is
    ``|p_hi + half| - half``; the margin is :data:`LAZY_TOL` relative to ``|p_hi + half| +
    |half|`` (the size of what is compared) and absolute, far above the rounding difference to
    the rows' own evaluation of either side."""
    c = ca.fabs(p_hi + half)
    return c - half + LAZY_TOL * (c + ca.fabs(half)) > -LAZY_TOL


def limits_could_bind(R: dict, u_nom: ca.SX, v_nom: ca.SX, tau: ca.SX, K: ca.SX, P: dict, on: ca.SX,
                      en: dict, dtp: ca.SX) -> list:
    """The flags of the joint and motor limits that may bind this step, one per kind (a kind's
    flag is its enable and any joint's test), for the planar and the 3-D controller alike:
    joint position and speed limits from the ``condition_rates`` outputs ``R`` (the upper side's
    ``y``, ``g``, ``k`` per joint, under ``u_nom``; the lower side is the mirror, see
    :func:`box_could_bind`), the torque limits (``tau_j' = v_j - K_j tau_j`` under ``v_nom``,
    N m/s) and the input limits (``|v_nom| <= v_max``). ``on``: invariance control on; ``en``:
    condition -> enabled flag; ``P`` the split parameters (``q_lo``, ``q_hi``, ``qd_max``,
    ``tau_max``, ``v_max``)."""
    n = tau.shape[0]
    half = {"q": 0.5 * (P["q_hi"] - P["q_lo"]), "v": P["qd_max"]}
    tests: dict[str, list] = {"position": [], "velocity": [], "torque": [], "input": []}
    for key, cond in (("q", "position"), ("v", "velocity")):
        for j in range(n):
            y, g, kap = R[f"y{key}_hi"][j], R[f"g{key}_hi"][j], R[f"k{key}_hi"][j]
            tests[cond].append(box_could_bind(y + dtp * (g * u_nom[j] + kap), half[key][j]))
    for j in range(n):
        tm = P["tau_max"][j]
        tests["torque"].append(box_could_bind(tau[j] - tm + dtp * (v_nom[j] - K[j] * tau[j]), tm))
        vm = P["v_max"][j]
        tests["input"].append(ca.fabs(v_nom[j]) - vm + LAZY_TOL * (ca.fabs(vm) + ca.fabs(v_nom[j])) > -LAZY_TOL)
    return [ca.logic_and(ca.logic_and(on, en[cond]), any_flag(ts)) for cond, ts in tests.items()]


def any_flag(flags: list) -> ca.SX:
    """The logical or of ``flags`` (0 for none), folded left to right."""
    if not flags:
        return ca.SX(0)
    out = flags[0]
    for f in flags[1:]:
        out = ca.logic_or(out, f)
    return out


def shared_carry(named: list[tuple[str, ca.SX]]) -> tuple[ca.SX, Callable[[ca.SX], dict[str, ca.SX]],
                                                        Callable[[list[tuple[str, ca.SX]]], ca.SX]]:
    """Pack the entries of expressions that are not constants into one vector.

    Returns ``(values, unpack, pack)``: ``pack(other)`` is the vector of this layout for other
    expressions of the same names and shapes (their entries at this layout's slots); ``unpack(c)``
    rebuilds every matrix from a vector ``c`` of
    that layout with the constant entries in place, so that an expression built on the
    unpacked matrices has the same structural zeros and constant folds as one built on the
    originals, and, fed the values, the same numbers to the last bit. An entry that is the
    same expression node as an earlier one (the two halves of the symmetric M) takes that
    one's slot: the same number, stored once."""
    vals: list = []
    specs = []
    slot: dict[int, int] = {}
    for name, X in named:
        X = ca.SX(X)
        idx = []
        for k in range(X.nnz()):
            e = X.nz[k]
            if e.is_constant():
                idx.append(None)
            elif e.element_hash() in slot:  # node identity: the very same value
                idx.append(slot[e.element_hash()])
            else:
                slot[e.element_hash()] = len(vals)
                idx.append(len(vals))
                vals.append(e)
        specs.append((name, X, idx))

    def unpack(c: ca.SX) -> dict[str, ca.SX]:
        out = {}
        for name, X, idx in specs:
            nz = [X.nz[k] if i is None else c[i] for k, i in enumerate(idx)]
            out[name] = ca.SX(X.sparsity(), ca.vertcat(*nz)) if nz else ca.SX(X.sparsity())
        return out

    def pack(other: list[tuple[str, ca.SX]]) -> ca.SX:
        got = dict(other)
        vals_o: list = [None] * len(vals)
        for name, X, idx in specs:
            Y = ca.project(ca.SX(got[name]), X.sparsity())
            for k, i in enumerate(idx):
                if i is None:
                    continue
                if vals_o[i] is None:
                    vals_o[i] = Y.nz[k]
                elif vals_o[i].element_hash() != Y.nz[k].element_hash():
                    raise ValueError(f"pack: {name}'s entry {k} shares a slot but not the value")
        return ca.vertcat(*[ca.SX(0) if v is None else v for v in vals_o])

    return ca.vertcat(*vals), unpack, pack


def _row_count(n: int) -> int:
    """QP rows: ZMP, contact, friction (2), joint box (n: position and speed limits
    of joint j act on u_j), motor rows (n: torque and input limits act on (M u)_j), the
    capture point (1, ``law: capture``), the ground clearance (``CLEARANCE_ROWS``: the body
    points nearest to the ground) and the two ZMP moment rows (predictive switching;
    the last two)."""
    return 7 + CLEARANCE_ROWS + 2 * n


#: least height (m) the controller keeps a body point off the stance foot above the ground
#: (the link capsules of the MuJoCo model are 5 mm thick; 5 mm more to spare)
CLEARANCE = 0.01
#: ground-clearance rows in the QP: the body points nearest to breaking ``z_p >= CLEARANCE``
#: under nominal control (two: a swing sole's heel and toe can near the ground together)
CLEARANCE_ROWS = 2


#: slack (m) of the ZMP moment rows beyond the bounds (see controller_function)
ZMP_MOMENT_SLACK = 5e-5
#: relative margin of the nominal pass's test "can a row bind?" (see controller_function)
LAZY_TOL = 1e-6


def condition_rates(model: PlanarModel) -> ca.Function:
    """``condition_rates(q, qd, qdd, lam_q, lam_v, q_lo, q_hi, qd_max)``: the outputs of the
    optional conditions and their rates ``y' = G u + kappa`` in the linearised
    coordinates (x = (q, q', q''), u = q'''), every gradient by CasADi AD.

    Outputs: ``fz, fx`` (N), ``g_fz, k_fz, g_fx, k_fx`` (rates of the ground forces),
    ``Mv`` (n x n, ``dv/du``, the inertia matrix) and ``v0`` (``v`` at ``u = 0``), then for
    the joint limits the invariance functions and their rates (see :func:`controller_function`):
    ``yq_hi, gq_hi, kq_hi, yq_lo, gq_lo, kq_lo, yv_hi, gv_hi, kv_hi, yv_lo, gv_lo, kv_lo``
    (the gains are the diagonals of diagonal Jacobians)."""
    n = model.n
    s = model.sym
    q, qd, qdd, u, x, xdot = jerk_coordinates(model)
    lam_q, lam_v = ca.SX.sym("lam_q"), ca.SX.sym("lam_v")
    q_lo, q_hi, qd_max = ca.SX.sym("q_lo", n), ca.SX.sym("q_hi", n), ca.SX.sym("qd_max", n)
    wrench = s["wrench"]
    fz, fx, my = wrench[2], wrench[1], wrench[0]
    g_fz, k_fz = affine_rate(fz, x, xdot, u)
    g_fx, k_fx = affine_rate(fx, x, xdot, u)
    g_my, k_my = affine_rate(my, x, xdot, u)
    v = s["v"]
    Mv = ca.jacobian(v, u)
    v0 = ca.substitute(v, u, ca.SX.zeros(n))
    outs = [fz, fx, g_fz.T, k_fz, g_fx.T, k_fx, Mv, v0, my, g_my.T, k_my]
    zero = ca.SX.zeros(n)
    # Joint limits: h(q) <= 0 has relative degree 3 in u = q''' (position) or 2 (speed).
    # The invariance functions of relative degree one, y = h + 2 h'/lam + h''/lam^2 and
    # y = h + h'/lam (speed), are the last outputs of the cascades h_1 = h,
    # h_{k+1} = h_k' + lam h_k, scaled by lam^-(r-1).
    for h_hi, h_lo, lam, order in ((q - q_hi, q_lo - q, lam_q, 3), (qd - qd_max, -qd_max - qd, lam_v, 2)):
        for h in (h_hi, h_lo):
            hd = ca.jtimes(h, x, xdot)
            if order == 3:
                hdd = ca.substitute(ca.jtimes(hd, x, xdot), u, zero)
                y = h + 2 * hd / lam + hdd / lam**2
            else:
                y = h + ca.substitute(hd, u, zero) / lam
            G, kappa = affine_rate(y, x, xdot, u)
            outs += [y, ca.diag(G), kappa]
    names = ["fz", "fx", "g_fz", "k_fz", "g_fx", "k_fx", "Mv", "v0", "my", "g_my", "k_my",
             "yq_hi", "gq_hi", "kq_hi", "yq_lo", "gq_lo", "kq_lo", "yv_hi", "gv_hi", "kv_hi", "yv_lo", "gv_lo", "kv_lo"]
    return ca.Function("condition_rates", [q, qd, qdd, lam_q, lam_v, q_lo, q_hi, qd_max], outs,
                       ["q", "qd", "qdd", "lam_q", "lam_v", "q_lo", "q_hi", "qd_max"], names)


def limb_joints(model: PlanarModel) -> np.ndarray:
    """Which joints (in the order of q) move a limb: a joint whose subtree does not hold the
    heaviest link (the trunk). The others (the stance leg's joints up to the trunk) carry the
    whole body: the ground-clearance rows leave them at their nominal jerk."""
    desc = model.description
    heavy = max(desc.links, key=lambda lk: lk.mass)
    parent = {lk.name: lk.parent for lk in desc.links}
    body, name = set(), heavy.name
    while name is not None:
        body.add(name)
        name = parent[name]
    return np.array([lk.name not in body for lk in desc.joint_links])


def clearance_rates(model: PlanarModel) -> ca.Function:
    """``clearance_rates(q, qd, qdd, lam) -> (y, G, kappa)``: the ground-clearance condition of
    the body points a limb moves (those of
    :func:`~zmpguard.codegen.capture.planar_body_point_heights` whose height depends on a
    :func:`limb_joints` joint: a swing foot, a hand; not the trunk's points).

    ``h_p = CLEARANCE - z_p(q) <= 0`` has relative degree 3 in the jerk ``u``, like a joint
    position limit, and gets the same invariance function (see :func:`controller_function`):
    ``y_p = h_p + 2 h_p' / lam + h_p'' / lam^2``, kept ``<= 0``: a point may approach the ground
    only at a speed it can still shed (braking starts about ``2 |z_p'| / lam`` above the
    clearance). ``y' = G u + kappa`` with ``G = -J_z / lam^2`` (``J_z = dz_p/dq``) and ``kappa``,
    both by AD. Outputs: ``y`` (P), ``G`` (P x n), ``kappa`` (P)."""
    n = model.n
    s = model.sym
    q, qd, qdd, u, x, xdot = jerk_coordinates(model)
    lam = ca.SX.sym("lam")
    zero = ca.SX.zeros(n)
    limb = limb_joints(model)
    ys, Gs, ks = [], [], []
    for z in planar_body_point_heights(model):
        if not any(ca.depends_on(z, q[j]) for j in range(n) if limb[j]):
            continue  # only the stance leg moves it: the trunk's points (a fall, not a clearance)
        h = CLEARANCE - z
        hd = ca.jtimes(h, x, xdot)
        hdd = ca.substitute(ca.jtimes(hd, x, xdot), u, zero)
        y = h + 2 * hd / lam + hdd / lam**2
        G, kappa = affine_rate(y, x, xdot, u)
        ys.append(y)
        Gs.append(G)
        ks.append(kappa)
    y_all = ca.vertcat(*ys) if ys else ca.SX(0, 1)
    G_all = ca.vertcat(*Gs) if Gs else ca.SX(0, n)
    k_all = ca.vertcat(*ks) if ks else ca.SX(0, 1)
    return ca.Function("clearance_rates", [q, qd, qdd, lam], [y_all, G_all, k_all], ["q", "qd", "qdd", "lam"],
                       ["y", "G", "kappa"])


def nearest_to_ground(y: ca.SX, G: ca.SX, kappa: ca.SX, u_nom: ca.SX, dt: ca.SX,
                      k: int) -> list[tuple[ca.SX, ca.SX, ca.SX]]:
    """The ``k`` clearance conditions nearest to breaking (largest ``y + dt y'(u_nom)``, the
    first index on ties), best first: ``k`` triples ``(y, G (n), kappa)``. A slot with no
    point left has ``y = -BIG`` and ``G = 0`` (it never binds)."""
    n = G.shape[1]
    slots = [(ca.SX(-ca.inf), ca.SX(-BIG), ca.SX.zeros(n), ca.SX(0)) for _ in range(k)]
    for p in range(y.shape[0]):
        g = G[p, :].T
        item = (y[p] + dt * (ca.dot(g, u_nom) + kappa[p]), y[p], g, kappa[p])
        # an insertion into the sorted slots: a slot takes the item if it is nearer to breaking
        # and hands its own on to the next slot
        for j in range(k):
            better = item[0] > slots[j][0]
            taken = tuple(ca.if_else(better, a, b) for a, b in zip(item, slots[j]))
            item = tuple(ca.if_else(better, b, a) for a, b in zip(item, slots[j]))
            slots[j] = taken
    return [(sl[1], sl[2], sl[3]) for sl in slots]


def switching_rule(P: dict, predictive: ca.SX, dt: ca.SX) -> Callable[[ca.SX, ca.SX, ca.SX], tuple[ca.SX, ca.SX]]:
    """The switching rule of every condition ``y <= 0`` with ``y' = g u + kappa``.

    ``bound(y, kappa, g u_nom) -> (c, imposed)``: the bound ``g u <= c`` and whether it is
    imposed. Predictive switching: ``c = -kappa - y / dt`` (y reaches 0 at the end of the
    step at the latest), always imposed; the paper's rule (12): ``c = -kappa - gamma max(y, 0)``,
    imposed only on or beyond the boundary (``y >= 0``) while ``u_nom`` would not decrease ``y``.
    Shared by the planar and the spatial controller.
    """
    def bound(y: ca.SX, kappa: ca.SX, g_unom: ca.SX) -> tuple[ca.SX, ca.SX]:
        pred = -kappa - y / dt
        paper = -kappa - P["gamma"] * ca.fmax(y, 0)
        imposed = select(predictive, 1, ca.logic_and(y >= 0, g_unom + kappa >= 0))
        return select(predictive, pred, paper), imposed

    return bound


def joint_box_bounds(R: dict, u_nom: ca.SX, on: ca.SX, en: dict, bound: Callable) -> list[tuple]:
    """Per joint ``j``: ``(hi, lo, kind_hi, kind_lo)`` of the box row ``lo <= u_j <= hi``.

    The position and the velocity invariance functions of ``condition_rates`` (``R``) both have
    ``y' = g u_j + kappa`` with ``g = +-1/lam^k``, so ``g u_j <= c`` bounds ``u_j`` from above
    (``g > 0``) or from below; of the two, the tighter bound is kept and ``kind_*`` is 1 where
    it is the velocity one. Shared by the planar and the spatial controller.
    """
    out = []
    for j in range(u_nom.numel()):
        cand: dict[str, list] = {"hi": [], "lo": []}
        for key, cond in (("q", "position"), ("v", "velocity")):
            for side in ("hi", "lo"):
                y, g, kap = R[f"y{key}_{side}"][j], R[f"g{key}_{side}"][j], R[f"k{key}_{side}"][j]
                bb, imp = bound(y, kap, g * u_nom[j])
                use = ca.logic_and(on, ca.logic_and(en[cond], imp))
                cand[side].append(select(use, bb / g, BIG if side == "hi" else -BIG))
        out.append((ca.fmin(cand["hi"][0], cand["hi"][1]), ca.fmax(cand["lo"][0], cand["lo"][1]),
                    select(cand["hi"][1] < cand["hi"][0], 1, 0), select(cand["lo"][1] > cand["lo"][0], 1, 0)))
    return out


def motor_row_bounds(M: ca.SX, v0: ca.SX, K: ca.SX, tau: ca.SX, u_nom: ca.SX, P: dict, on: ca.SX, en: dict,
                     bound: Callable) -> list[tuple]:
    """Per joint ``j``: ``(hi, lo, kind_hi, kind_lo)`` of the motor row ``lo <= M_j u <= hi``.

    With ``v = M u + v0`` (``M`` the joint-space inertia, ``v0`` the input at ``u = 0``) the
    torque has relative degree one through ``tau' = v - K tau``: ``tau_j' = M_j u + k_tau``, so
    ``|tau_j| <= tau_max`` bounds ``M_j u`` through ``bound``; the input limit ``|v_j| <= v_max``
    bounds it directly. Of the two, the tighter bound is kept and ``kind_*`` is 1 where it is the
    input one. Shared by the planar and the spatial controller.
    """
    out = []
    for j in range(u_nom.numel()):
        k_tau = v0[j] - K[j] * tau[j]  # tau_j' = M_j u + k_tau
        Mu = ca.dot(M[j, :].T, u_nom)
        th, timp = bound(tau[j] - P["tau_max"][j], k_tau, Mu)
        tl, limp = bound(-P["tau_max"][j] - tau[j], -k_tau, -Mu)
        use_t = ca.logic_and(on, en["torque"])
        t_hi = select(ca.logic_and(use_t, timp), th, BIG)
        t_lo = select(ca.logic_and(use_t, limp), -tl, -BIG)
        use_i = ca.logic_and(on, en["input"])
        i_hi = select(use_i, P["v_max"][j] - v0[j], BIG)
        i_lo = select(use_i, -P["v_max"][j] - v0[j], -BIG)
        out.append((ca.fmin(t_hi, i_hi), ca.fmax(t_lo, i_lo), select(i_hi < t_hi, 1, 0), select(i_lo > t_lo, 1, 0)))
    return out


def normalised_rows(rows: list, his: list, los: list, u0: ca.SX, sqd: ca.SX, sing_tol: ca.SX,
                    singular: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The QP's rows ``lo_i <= g_i^T u <= hi_i`` in ``z = W^-1 (u - u0)``, each scaled to unit norm.

    With ``sqd = diag(W)`` a row becomes ``g_hat = W g / |W g|`` with bounds
    ``(hi - g^T u0) / |W g|`` (``BIG`` stays ``BIG``). A row whose ``|W g|^2`` is below ``sing_tol``
    (the relative degree is lost there) is dropped, and raises ``singular`` if ``u0`` violates it.
    Returns ``(data, need, singular)``: ``data = (g_hat_1..m, hi_hat, lo_hat)`` as the solver reads
    it, ``need`` is true iff ``z = 0`` violates a side (exactly the solver's first pick, so the QP is
    skipped otherwise), and ``singular`` is the given flag or-ed with the dropped rows'. Shared by
    the motor-model, rigid and spatial controllers, so their QPs see the same scaling.
    """
    G_hat, hi_hat, lo_hat = [], [], []
    for g, hi, lo in zip(rows, his, los):
        hi, lo = ca.SX(hi), ca.SX(lo)  # a bound may be a plain number
        gs = g * sqd
        nu2 = ca.dot(gs, gs)
        degenerate = nu2 < sing_tol
        nu = ca.sqrt(select(degenerate, 1.0, nu2))
        gu0 = ca.dot(g, u0)
        wanted = ca.logic_or(ca.logic_and(hi < BIG, gu0 > hi), ca.logic_and(lo > -BIG, gu0 < lo))
        singular = ca.logic_or(singular, ca.logic_and(degenerate, wanted))
        G_hat.append(ca.densify(gs / nu))
        hi_hat.append(select(ca.logic_or(degenerate, hi >= BIG), BIG, (hi - gu0) / nu))
        lo_hat.append(select(ca.logic_or(degenerate, lo <= -BIG), -BIG, (lo - gu0) / nu))
    need = ca.SX(0)
    for hi, lo in zip(hi_hat, lo_hat):
        need = ca.logic_or(need, ca.logic_or(-hi / (1 + ca.fabs(hi)) > TOL_V, lo / (1 + ca.fabs(lo)) > TOL_V))
    return ca.vertcat(*G_hat, *hi_hat, *lo_hat), need, singular


def controller_function(model: PlanarModel, lazy: bool = True) -> ca.Function:
    """``controller(xp, des, p) -> (v, u, log)``: one step of the invariance controller.

    Inputs: plant state ``xp = (q, q', tau)`` (3n; rad, rad/s, N m), desired
    sample ``des = (q_d, q'_d, q''_d, q'''_d)`` (4n), parameters ``p``
    (:func:`param_layout`). Outputs: motor input ``v`` (n), applied jerk ``u``
    (n), and the log vector of :func:`log_layout`.

    **Conditions.** Each condition is an output ``y(x) <= 0`` whose rate is affine
    in ``u``, ``y' = G u + kappa`` (gradients by CasADi AD, :func:`condition_rates`):

    * ZMP (law > 0): ``r - y_u`` and ``y_l - r``, ``r' = a^T u - b`` (eq. (22));
    * contact: ``f_min - f_z``; friction: ``+-f_x - mu f_z`` (the ground forces are
      affine in q'', so their rates are affine in u);
    * joint position limits: ``h = q - q_hi`` (and ``q_lo - q``) has relative degree 3.
      The controller keeps ``y = h + 2 h'/lam_q + h''/lam_q^2 <= 0``, of relative degree
      one: ``lam_q^2 y = h'' + 2 lam_q h' + lam_q^2 h`` is the cascade
      ``h_2 = h' + lam_q h``, ``h_3 = h_2' + lam_q h_2`` with a double pole at ``-lam_q``,
      whose impulse response ``t exp(-lam_q t)`` is non-negative; so ``y <= 0`` kept for
      all t keeps ``h <= 0`` from every state with ``h <= 0`` and ``h' + lam_q h <= 0``
      (a joint may approach its limit only at a speed it can still shed: braking starts
      about ``2 q'/lam_q`` before the limit). ``lam_q`` (1/s, default 20) trades how
      close a joint may come at speed (larger: later braking) against the jerk the
      brake needs (it grows like ``lam_q^2``); it exceeds the nominal bandwidth
      (omega = 7 rad/s) so that nominal motions toward a limit are not slowed early;
    * joint speed limits: ``h = q' - qd_max`` (relative degree 2), ``y = h + h'/lam_v``
      (``lam_v`` default 20 1/s, the same argument with one pole);
    * ground clearance (with the position limits, ``joint_limits``): every body point a limb
      moves (a swing foot, a hand) keeps ``z_p >= CLEARANCE`` (1 cm) through the same invariance
      function with ``lam_q`` (:func:`clearance_rates`); the ``CLEARANCE_ROWS`` points nearest to
      breaking it under ``u_nom`` get a row each (priority 2, reported as ``position``), only
      while the foot is loaded. The row moves the limb's joints only (:func:`limb_joints`): the
      stance leg's jerk enters at its nominal value, so the clearance never pitches the body;
    * motor torque limits ``|tau| <= tau_max``: ``tau' = v - K tau`` has relative degree one;
    * motor input limits ``|v| <= v_max``: ``v = M u + v0`` bounds u directly.
    * ZMP moment rows (``zmp_moment``, predictive switching): the ZMP bounds once more as
      ``-(M_y + y_u f_z) <= 0`` and ``M_y + y_l f_z <= 0`` (``r = -M_y / f_z``, ``f_z > 0``).
      The ground wrench is affine in q'', so the one-step prediction of these rows has no
      term quadratic in the jerk, while that of the ratio ``r`` has one: when another
      condition demands a large jerk (a joint-limit brake after a push: tens of thousands
      of rad/s^3 for one step) the ZMP row's linear prediction misses the next sample by
      up to about a millimetre, and these rows hold it. Their bounds lie
      ``ZMP_MOMENT_SLACK`` (0.05 mm, half the sampled-time guarantee) outside the ZMP's,
      so they stay off while the ZMP row's own prediction is good to that order, and the
      laws (14), (15), (17) are then unchanged;

    **Switching** (per condition, as for the ZMP; ``p.switching``): *predictive* imposes
    ``y + dt y' <= 0`` (the condition holds at the next sample; a condition that
    ``u_nom`` already meets changes nothing, so the QP returns ``u_nom`` itself when no
    condition would be violated); *paper* imposes ``y' <= -gamma max(y, 0)`` only on the
    conditions with ``y >= 0`` and ``y'(u_nom) >= 0`` (eq. (12)).

    **Corrective control.** One QP, ``min |W^-1 (u - u0)|^2`` subject to the conditions
    (:mod:`zmpguard.codegen.qp`: exact dual active-set, bounded iterations, no
    allocation), with ``u0 = u_nom`` and W diagonal: ``diag(w)`` for ``weighted`` (17),
    ``I`` for ``nearest`` (15). With only the ZMP row active the solution is the law
    itself, ``u = u_nom + W^2 a (c - a^T u_nom) / (a^T W^2 a)``. ``min-norm`` (14) keeps
    its meaning: when the ZMP condition is switched on (u_nom would violate it),
    ``u0 = 0``, ``W = I`` and the ZMP row is held as the equality ``a^T u = c``;
    otherwise it acts like ``nearest``.

    **Conflicts.** Priority levels: 1 ZMP, ZMP moment, contact and friction; 2 joint
    position and speed limits; 3 motor torque and input limits (the capture row is soft
    at every level). If the QP is infeasible the relaxation is strictly lexicographic
    (:func:`qp_lexicographic`): each side of a row may give way by a slack ``s >= 0``
    (rows normalised, in ``z = W^-1 (u - u0)``); first the least-squares slack of level 1
    alone is minimised, then that of level 2 with level 1 held at its optimum, then
    level 3 with levels 1-2 held (proximal least-distance solves on the problem scaled by
    its largest bound); finally ``|W^-1 (u - u0)|^2`` is minimised with every level held at its
    optimum. A level gives way only as far as the levels above force it to, at any cost
    to the levels below. The log's ``infeasible`` is 0 when nothing gives way, else
    1, 2 or 3 when level 3, 2 or 1 is the highest level that gives way; 4 (the control is
    nominal) is kept in the log's meaning but the relaxation never gives it: every level is
    relaxable and each level's iterate satisfies every later problem. The work is
    bounded (phase 0, then at most ``3 LEX_ITERS + 2`` solves, the final one and its retry
    included, of at most ``3 K + 6`` steps each,
    fixed sizes, no allocation; every solve after the first starts from the previous one's
    active set) and no division by a quantity
    that can vanish is ever formed.

    A row whose gradient vanishes (``|W G|^2 < sing_tol``: the relative degree is lost)
    is dropped and flags ``singular`` if ``u0`` violates it; an unloaded foot
    (``f_z <= 0``) drops the ZMP, friction and contact rows (the ZMP is undefined and the
    welded-foot model no longer holds) and flags it.
    """
    n = model.n
    m = _row_count(n)
    lay = param_layout(n)
    llay = log_layout(n)
    rates = condition_rates(model)
    crates = clearance_rates(model)
    cp_rates = capture_rates(model)
    mrates = _model_rates(model)
    zw = _zmp_of_wrench()
    K = model.sym["K"]
    D_lay = [("q", n), ("qd", n), ("qdd", n), ("qddd", n)]

    def common(P: dict, rw: ca.SX) -> dict:
        en = {c: P["enable"][i] > 0.5 for i, c in enumerate(CONDITIONS)}
        on = P["law"] > 0
        loaded = rw[2] > 0
        predictive = P["switching"] == SWITCHING["predictive"]
        return {"en": en, "on": on, "loaded": loaded, "predictive": predictive, "dt": P["dt"],
                "zmp_on": ca.logic_and(on, loaded)}

    # ------------------------------------------------ the nominal pass (SX)
    xp = ca.SX.sym("xp", 3 * n)
    des = ca.SX.sym("des", 4 * n)
    p = ca.SX.sym("p", layout_size(lay))
    P = _split(p, lay)
    q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
    # the model with the estimated unmodelled joint torques (p.d_hat, 0 without estimation:
    # then tau + 0 is tau, bit for bit): M q'' + n = tau + d_hat
    d_hat, w_off = P["d_hat"], P["w_off"]
    qdd = model.forward_dynamics(q, qd, tau + d_hat)
    Mq = model.mass_matrix(q)  # the forward dynamics' own factor (CSE merges the two)
    D = _split(des, D_lay)
    u_nom = D["qddd"] + P["KA"] * (D["qdd"] - qdd) + P["KD"] * (D["qd"] - qd) + P["KP"] * (D["q"] - q)
    # law: capture holds the nominal's posture feedback while the capture point is outside
    # (zmpguard.codegen.capture.held_nominal); the capture values are needed for that first
    C = dict(zip(cp_rates.name_out(), cp_rates(q, qd, qdd, P["cp_lam"], P["y_l"] + P["cp_inset"],
                                               P["y_u"] - P["cp_inset"], P["cp_alpha"])))
    cap_on = ca.logic_and(P["law"] == LAWS["capture"], model.ground_wrench(q, qd, qdd)[2] + w_off[2] > 0)
    u_nom, _ = held_nominal(u_nom, qd, qdd, P["KD"], P["KA"], ca.fmax(C["y_lo"], C["y_hi"]), P["cp_hold"], cap_on,
                            C["motion"])
    # one forward sweep of the RNEA along x' = (q', q'', u_nom): tau' and the ground wrench's rate
    tau_r, rw, tau_r_dot, rw_dot = mrates(q, qd, qdd, u_nom)
    rw = rw + w_off  # the estimator's correction of the ground wrench (0 without estimation)
    # v(u_nom) (Sec. IV-A): tau' + K tau = v with the motor torque tau = ID(q, q', q'') - d_hat
    v_nom = tau_r_dot + K * (tau_r - d_hat)
    r, rdot_nom, _jr = zw(rw, rw_dot)
    Cm = common(P, rw)
    dt, predictive, en, on, loaded = Cm["dt"], Cm["predictive"], Cm["en"], Cm["on"], Cm["loaded"]
    zmp_on = Cm["zmp_on"]

    # Can a row bind? Each condition's one-step prediction under u_nom (predictive) or its
    # value (paper: a row is imposed only from y >= 0 on), against a margin far above the
    # rounding difference between this evaluation and the rows' (see the docstring).
    near: list = []

    dtp = select(predictive, dt, 0.0)  # paper switching: y itself decides

    def could(y: ca.SX, yd: ca.SX, use: ca.SX) -> None:
        near.append(could_bind(y, yd, use, dtp))

    fz, fx, my = rw[2], rw[1], rw[0]
    fz_d, fx_d, my_d = rw_dot[2], rw_dot[1], rw_dot[0]
    # two-sided conditions as one box test each (box_could_bind: the lower side is the upper
    # one's mirror): the ZMP in [y_l, y_u], |f_x| <= mu f_z, and the ZMP moment rows
    # -(m_y + y_b f_z) <= 0 at y_b = y_u + slack and (m_y + y_b f_z) <= 0 at y_b = y_l - slack
    near.append(ca.logic_and(zmp_on, box_could_bind(r - P["y_u"] + dtp * rdot_nom, 0.5 * (P["y_u"] - P["y_l"]))))
    could(P["f_min"] - fz, -fz_d, ca.logic_and(zmp_on, en["contact"]))
    fz_p = fz + dtp * fz_d  # f_z predicted one step on
    near.append(ca.logic_and(ca.logic_and(zmp_on, en["friction"]),
                             box_could_bind(fx - P["mu"] * fz + dtp * (fx_d - P["mu"] * fz_d), P["mu"] * fz_p)))
    use_m = ca.logic_and(ca.logic_and(zmp_on, predictive), en["zmp_moment"])
    yb_u, yb_l = P["y_u"] + ZMP_MOMENT_SLACK, P["y_l"] - ZMP_MOMENT_SLACK
    near.append(ca.logic_and(use_m, box_could_bind(-(my + yb_u * fz) - dtp * (my_d + yb_u * fz_d),
                                                   0.5 * (yb_u - yb_l) * fz_p)))
    # ground clearance of the body points (with the position limits; only on a loaded foot): here, where
    # the trigonometry it needs is at hand
    CL = dict(zip(crates.name_out(), crates(q, qd, qdd, P["lam_q"])))
    for i in range(CL["y"].shape[0]):
        could(CL["y"][i], ca.dot(CL["G"][i, :].T, u_nom) + CL["kappa"][i], ca.logic_and(zmp_on, en["position"]))
    # the joint and motor limits' tests run behind a branch on their enables (limit_could below)
    lim_on = ca.logic_and(on, ca.logic_or(ca.logic_or(en["position"], en["velocity"]),
                                          ca.logic_or(en["torque"], en["input"])))
    # law: capture always takes the rows (its row is soft and its recovery rule differs)
    near.append(ca.logic_and(P["law"] == LAWS["capture"], loaded))
    maybe = any_flag(near)

    xi = C["xi"]
    cp_y = ca.fmax(C["y_lo"], C["y_hi"])
    # the failure criterion (zmpguard.runtime.failure): the capture point beyond the interval by
    # fail_margin, the ZMP beyond it by fail_zmp (off the real foot: a push threw it out), an
    # unloaded foot, or a body point about to touch the ground
    # (under law: capture the capture point the law itself keeps, with its share of the momentum)
    d_f = P["fail_margin"]
    xi_f = select(P["law"] == LAWS["capture"], C["xi_a"], xi)
    clearance = ground_clearance_expr(model, P["fail_horizon"])
    clearance = ca.substitute(clearance, ca.vertcat(model.sym["q"], model.sym["qd"]), ca.vertcat(q, qd))
    fail = select(ca.logic_or(ca.logic_or(ca.logic_or(xi_f < P["y_l"] - d_f, xi_f > P["y_u"] + d_f),
                                        ca.logic_or(r < P["y_l"] - P["fail_zmp"], r > P["y_u"] + P["fail_zmp"])),
                            ca.logic_or(ca.logic_not(loaded), clearance < 0)), 1, 0)
    sing0 = select(ca.logic_and(on, ca.logic_not(loaded)), 1, 0)
    z1 = ca.SX.zeros(1)
    log_nom = ca.vertcat(r, rdot_nom, z1, sing0, fz, qdd, u_nom, u_nom, v_nom, fx, ca.SX.zeros(len(KINDS)), z1, z1,
                         xi, C["omega0"], cp_y, z1, fail, clearance, xi_f)
    # the carry from the nominal pass to the rows: the nominal log, the wrench's rate under u_nom,
    # the ground moment and the inertia matrix; each entry that is not a constant once (u and u_nom are one node, M's halves
    # too; M's zeros between branches and the log's constant entries are not stored)
    carry, unpack, _pack = shared_carry([("log", log_nom), ("w_dot", rw_dot), ("my", my), ("M", Mq)])
    ncarry = carry.numel()
    nominal = cse_function("controller_nominal", [xp, des, p], [carry, select(maybe, 1, 0), select(lim_on, 1, 0)])

    # ------------------------------------------ the limits' tests (SX; with a limit enabled)
    xp = ca.SX.sym("xp", 3 * n)
    p = ca.SX.sym("p", layout_size(lay))
    cy = ca.SX.sym("carry", ncarry)
    P = _split(p, lay)
    LG = _split(unpack(cy)["log"], llay)
    q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
    u_nom, v_nom = LG["u_nom"], LG["v"]
    on = P["law"] > 0
    en = {c: P["enable"][i] > 0.5 for i, c in enumerate(CONDITIONS)}
    dtp = select(P["switching"] == SWITCHING["predictive"], P["dt"], 0.0)
    R = dict(zip(rates.name_out(), rates(q, qd, LG["qdd"], P["lam_q"], P["lam_v"], P["q_lo"], P["q_hi"], P["qd_max"])))
    near_l = limits_could_bind(R, u_nom, v_nom, tau, K, P, on, en, dtp)
    limit_could = cse_function("controller_limits_could", [xp, p, cy], [select(any_flag(near_l), 1, 0)])
    limit_off = ca.Function("controller_limits_off", [xp, p, cy], [ca.SX(0)])

    # ---------------------------------------------------------- the rows (SX)
    xp = ca.SX.sym("xp", 3 * n)
    des = ca.SX.sym("des", 4 * n)
    p = ca.SX.sym("p", layout_size(lay))
    cy = ca.SX.sym("carry", ncarry)
    P = _split(p, lay)
    CY = unpack(cy)
    LG = _split(CY["log"], llay)
    q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
    qdd, u_nom, v_nom, r, rdot_nom = LG["qdd"], LG["u_nom"], LG["v"], LG["r"], LG["rdot"]
    rw = ca.vertcat(CY["my"], LG["fx"], LG["fz"])
    Mq = CY["M"]
    # the ground wrench is affine in q'': its gradient (by AD) and its rate without u
    G_w = ca.jacobian(model.ground_wrench(q, qd, qdd), qdd)
    k_w = CY["w_dot"] - ca.mtimes(G_w, u_nom)
    _r, _rd, jr = zw(rw, CY["w_dot"])
    a = ca.mtimes(jr, G_w).T  # r' = a^T u - b (eq. (22)), by the chain rule of AD
    b = ca.dot(a, u_nom) - rdot_nom
    R = dict(zip(rates.name_out(), rates(q, qd, qdd, P["lam_q"], P["lam_v"], P["q_lo"], P["q_hi"], P["qd_max"])))
    Cm = common(P, rw)
    dt, predictive, en, on, loaded = Cm["dt"], Cm["predictive"], Cm["en"], Cm["on"], Cm["loaded"]

    bound = switching_rule(P, predictive, dt)

    rows: list = []
    his: list = []
    los: list = []
    levels: list = []
    kind_hi: list = []
    kind_lo: list = []

    def add(g: ca.SX, hi: ca.SX, lo: ca.SX, level: int, khi: ca.SX = ca.SX(0), klo: ca.SX = ca.SX(0)) -> None:
        rows.append(ca.vec(g))
        his.append(hi)
        los.append(lo)
        levels.append(level)
        kind_hi.append(khi)
        kind_lo.append(klo)

    # ZMP: exactly the switching of the single-constraint controller
    y1 = r - P["y_u"]
    y2 = P["y_l"] - r
    act1 = select(predictive, y1 + dt * rdot_nom >= 0, ca.logic_and(y1 >= 0, rdot_nom >= 0))
    act2 = select(predictive, y2 + dt * (-rdot_nom) >= 0, ca.logic_and(y2 >= 0, -rdot_nom >= 0))
    act2 = ca.logic_and(act2, ca.logic_not(act1))
    zmp_on = Cm["zmp_on"]
    target1 = select(predictive, -y1 / dt, -P["gamma"] * ca.fmax(y1, 0))
    target2 = select(predictive, -y2 / dt, -P["gamma"] * ca.fmax(y2, 0))
    c1, c2 = b + target1, b - target2  # a^T u <= c1 (upper), a^T u >= c2 (lower)
    imp1 = ca.logic_and(zmp_on, ca.logic_or(predictive, act1))
    imp2 = ca.logic_and(zmp_on, ca.logic_or(predictive, act2))
    minnorm = ca.logic_and(P["law"] == LAWS["min-norm"], ca.logic_and(zmp_on, ca.logic_or(act1, act2)))
    zhi = select(imp1, c1, BIG)
    zlo = select(imp2, c2, -BIG)
    # min-norm (14): the active bound as an equality
    zhi = select(ca.logic_and(minnorm, act2), c2, zhi)
    zlo = select(ca.logic_and(minnorm, act1), c1, zlo)
    add(a, zhi, zlo, 1)
    # contact: f_min - f_z <= 0 with y' = -(g_fz u + k_fz)
    g_my, g_fx, g_fz = G_w[0, :].T, G_w[1, :].T, G_w[2, :].T
    k_my, k_fx, k_fz = k_w[0], k_w[1], k_w[2]
    # imposed only while the model's foot is loaded, like the ZMP and friction rows: once its f_z <= 0
    # the welded-foot model no longer holds, and the row's deadbeat recovery from f_z << 0 asks for an
    # unbounded jerk (the 3-D controller's defect on IHMC's Alexander, docs/robustness.md); nominal
    # control holds the posture until the foot is loaded again
    cb, cimp = bound(P["f_min"] - rw[2], -k_fz, -ca.dot(g_fz, u_nom))
    add(g_fz, BIG, select(ca.logic_and(zmp_on, ca.logic_and(en["contact"], cimp)), -cb, -BIG), 1)
    # friction: +-f_x - mu f_z <= 0
    for sgn in (1.0, -1.0):
        g = sgn * g_fx - P["mu"] * g_fz
        kap = sgn * k_fx - P["mu"] * k_fz
        fb, fimp = bound(sgn * rw[1] - P["mu"] * rw[2], kap, ca.dot(g, u_nom))
        use = ca.logic_and(ca.logic_and(on, loaded), ca.logic_and(en["friction"], fimp))
        add(g, select(use, fb, BIG), -BIG, 1)
    # joint box rows: u_j bounded by the position and speed invariance functions
    eye = ca.SX.eye(n)
    for j, (hi, lo, khi, klo) in enumerate(joint_box_bounds(R, u_nom, on, en, bound)):
        add(eye[j, :], hi, lo, 2, khi, klo)
    # motor rows: torque (relative degree one through tau' = v - K tau) and input (v = M u + v0)
    v0 = v_nom - ca.mtimes(Mq, u_nom)
    for j, (hi, lo, khi, klo) in enumerate(motor_row_bounds(Mq, v0, K, tau, u_nom, P, on, en, bound)):
        add(Mq[j, :], hi, lo, 3, khi, klo)
    # capture point (law: capture, zmpguard.codegen.capture): y = h + h'/cp_lam <= 0 on both sides,
    # always soft (CAPTURE_LEVEL: it gives way to every other condition). Inside, the predictive
    # y + dt y' <= 0; outside (after a push) the recovery y' <= -cp_rate y, not -y/dt, which
    # would ask for an impulsive correction.
    C = dict(zip(cp_rates.name_out(), cp_rates(q, qd, qdd, P["cp_lam"], P["y_l"] + P["cp_inset"],
                                               P["y_u"] - P["cp_inset"], P["cp_alpha"])))
    cap_on = ca.logic_and(P["law"] == LAWS["capture"], loaded)
    # y is affine in q'' (y = h + h'/lam, h(q, q')): y' = (dy/dq'') u + kappa, both by AD
    xq, xqd = ca.vertcat(q, qd), ca.vertcat(qd, qdd)
    g_cp = ca.gradient(C["y_hi"], qdd)
    k_hi, k_lo = ca.jtimes(C["y_hi"], xq, xqd), ca.jtimes(C["y_lo"], xq, xqd)

    def cp_bound(y: ca.SX, kappa: ca.SX) -> ca.SX:
        return -kappa - y * select(y <= 0, 1 / dt, P["cp_rate"])

    # the two sides share one gradient up to sign (h_hi = -h_lo + const): one row g^T u in [lo, hi]
    add(g_cp, select(cap_on, cp_bound(C["y_hi"], k_hi), BIG),
        select(cap_on, -cp_bound(C["y_lo"], k_lo), -BIG), CAPTURE_LEVEL)

    # ground clearance (level 2, with the joint limits): the CLEARANCE_ROWS body points nearest to
    # breaking z_p >= CLEARANCE under u_nom. Without it, braking a swing leg short of its joint
    # limits after a push at the swing foot could sweep the foot through the floor where nominal
    # control, stopped by the real joint stop, kept it up (the never-worse samples of issue 25)
    # The row acts on the limb's joints only (limb_joints): the stance leg's joints, which carry the
    # trunk, keep their jerk from the other rows (nominal here, y' = G_limb u + G_body u_nom + kappa);
    # lifting a swing toe by pitching the whole body threw the ZMP from heel to toe on MuJoCo
    CL = dict(zip(crates.name_out(), crates(q, qd, qdd, P["lam_q"])))
    use_c = ca.logic_and(ca.logic_and(on, loaded), en["position"])
    limb = ca.DM(limb_joints(model).astype(float))
    for y_c, g_c, k_c in nearest_to_ground(CL["y"], CL["G"], CL["kappa"], u_nom, dt, CLEARANCE_ROWS):
        g_l = g_c * limb
        k_l = k_c + ca.dot(g_c - g_l, u_nom)
        clb, climp = bound(y_c, k_l, ca.dot(g_l, u_nom))
        add(g_l, select(ca.logic_and(ca.logic_and(use_c, climp), y_c > -0.5 * BIG), clb, BIG), -BIG, 2)

    # the ZMP as a moment, r <= y  <=>  -(M_y + y f_z) <= 0 (f_z > 0): affine in q'', so its
    # one-step prediction has no term quadratic in u (the ratio r has); a slack keeps these
    # rows off while the ZMP row's own prediction is good to second order
    for yb, sgn, use in ((P["y_u"] + ZMP_MOMENT_SLACK, -1.0, imp1), (P["y_l"] - ZMP_MOMENT_SLACK, 1.0, imp2)):
        ym = sgn * (rw[0] + yb * rw[2])
        gm = sgn * (g_my + yb * g_fz)
        km = sgn * (k_my + yb * k_fz)
        mb, _ = bound(ym, km, ca.dot(gm, u_nom))
        on_m = ca.logic_and(ca.logic_and(use, predictive), ca.logic_and(en["zmp_moment"], ca.logic_not(minnorm)))
        add(gm, select(on_m, mb, BIG), -BIG, 1)
    # scaled, normalised rows in z = W^-1 (u - u0); law: capture uses the weights of (17)
    d = select(ca.logic_or(P["law"] == LAWS["weighted"], P["law"] == LAWS["capture"]), P["w"] * P["w"],
             ca.SX.ones(n))
    d = select(minnorm, ca.SX.ones(n), d)
    u0 = select(minnorm, ca.SX.zeros(n), u_nom)
    sqd = ca.sqrt(d)
    data, need, singular = normalised_rows(rows, his, los, u0, sqd, P["sing_tol"],
                                           ca.logic_and(on, ca.logic_not(loaded)))
    flags = ca.vertcat(singular, select(minnorm, select(act1, 1, -1), 0))
    aux = ca.vertcat(u0, sqd, a, flags, ca.vertcat(*kind_hi), ca.vertcat(*kind_lo))
    pre = cse_function("controller_rows", [xp, des, p, cy], [ca.densify(data), need, ca.densify(aux)])
    aux_lay = [("u0", n), ("sqd", n), ("a", n), ("flags", 2), ("khi", m), ("klo", m)]

    # ------------------------------------------------ the applied control (SX)
    res_s = ca.SX.sym("res", n + 2 * m + 2)
    aux_s = ca.SX.sym("aux", layout_size(aux_lay))
    cy_s = ca.SX.sym("carry", ncarry)
    A = _split(aux_s, aux_lay)
    CY = unpack(cy_s)
    LG = _split(CY["log"], llay)
    z_s, ins_s = res_s[:n], res_s[n:n + 2 * m]
    steps_s, phase_s = res_s[n + 2 * m], res_s[n + 2 * m + 1]
    sing_s, mn_dir = A["flags"][0], A["flags"][1]
    khi_s, klo_s = A["khi"], A["klo"]
    failed_all = phase_s > 3.5
    u = select(failed_all, LG["u_nom"], A["u0"] + A["sqd"] * z_s)
    ins = select(failed_all, ca.SX.zeros(2 * m), ins_s)
    act_hi, act_lo = ins[:m], ins[m:]
    box = slice(4, 4 + n)
    mot = slice(4 + n, 4 + 2 * n)
    clr = slice(5 + 2 * n, 5 + 2 * n + CLEARANCE_ROWS)  # the ground-clearance rows (kind: position)

    def anyof(*v: ca.SX) -> ca.SX:
        return select(ca.sum1(ca.vertcat(*v)) > 0.5, 1, 0)

    act = ca.vertcat(
        anyof(act_hi[0], act_lo[0]),
        act_lo[1],
        anyof(act_hi[2], act_hi[3]),
        anyof(act_hi[box] * (1 - khi_s[box]), act_lo[box] * (1 - klo_s[box]), act_hi[clr]),
        anyof(act_hi[box] * khi_s[box], act_lo[box] * klo_s[box]),
        anyof(act_hi[mot] * (1 - khi_s[mot]), act_lo[mot] * (1 - klo_s[mot])),
        anyof(act_hi[mot] * khi_s[mot], act_lo[mot] * klo_s[mot]),
        anyof(act_hi[m - 2], act_hi[m - 1]),
    )
    mode = select(ca.logic_or(act_hi[0] > 0.5, act_hi[m - 2] > 0.5), 1,
                select(ca.logic_or(act_lo[0] > 0.5, act_hi[m - 1] > 0.5), -1, 0))
    # min-norm holds the ZMP row as an equality: its side is the bound that switched on
    mode = select(ca.logic_and(mode != 0, mn_dir != 0), mn_dir, mode)
    mode = select(sing_s > 0.5, 0, mode)
    # v is affine in u (Sec. IV-A): v = v(u_nom) + M (u - u_nom), and r' likewise; at
    # u = u_nom both are the nominal pass's values exactly
    du = u - LG["u_nom"]
    v = LG["v"] + ca.mtimes(CY["M"], du)
    rdot = LG["rdot"] + ca.dot(A["a"], du)
    cp_k = 4 + 2 * n  # the capture row
    cp_act = anyof(act_hi[cp_k], act_lo[cp_k])
    log = ca.vertcat(LG["r"], rdot, mode, sing_s, LG["fz"], LG["qdd"], u, LG["u_nom"], v, LG["fx"], act, phase_s,
                     steps_s, LG["xi"], LG["omega0"], LG["cp_y"], cp_act, LG["fail"], LG["clearance"], LG["xi_f"])
    post = cse_function("controller_apply", [res_s, aux_s, cy_s], [v, u, log])

    # ---------------------------------------------- the QP and its phases (MX)
    lean = qp_lexicographic(n, m, tuple(levels))
    xp_m = ca.MX.sym("xp", 3 * n)
    des_m = ca.MX.sym("des", 4 * n)
    p_m = ca.MX.sym("p", layout_size(lay))
    cy_m = ca.MX.sym("carry", ncarry)
    data_m, need_m, aux_m = pre(xp_m, des_m, p_m, cy_m)
    v_m, u_m, log_m = post(lean(need_m, data_m), aux_m, cy_m)
    full = ca.Function("controller_full", [xp_m, des_m, p_m, cy_m], [v_m, u_m, log_m])
    lo_ = offsets(llay)
    (ov, nv), (ou, nu_) = lo_["v"], lo_["u_nom"]
    # SX: the switch's branch writes the step's outputs from the carry in place (an MX slice would
    # copy them once more)
    cy_s = ca.SX.sym("carry", ncarry)
    log_s = unpack(cy_s)["log"]
    skip = ca.Function("controller_skip", [ca.SX.sym("xp", 3 * n), ca.SX.sym("des", 4 * n),
                                           ca.SX.sym("p", layout_size(lay)), cy_s],
                       [log_s[ov:ov + nv], log_s[ou:ou + nu_], log_s])
    xp_m = ca.MX.sym("xp", 3 * n)
    des_m = ca.MX.sym("des", 4 * n)
    p_m = ca.MX.sym("p", layout_size(lay))
    carry_m, maybe_m, lim_m = nominal(xp_m, des_m, p_m)
    if lazy:
        # the limits' tests only while a limit is enabled and nothing else could bind already
        maybe_l = ca.Function.if_else("controller_limits_test", limit_could, limit_off)(
            ca.logic_and(lim_m, ca.logic_not(maybe_m)), xp_m, p_m, carry_m)
        out = ca.Function.if_else("controller_lazy", full, skip)(ca.logic_or(maybe_m, maybe_l), xp_m, des_m, p_m,
                                                                 carry_m)
    else:
        out = full(xp_m, des_m, p_m, carry_m)
    return ca.Function("controller", [xp_m, des_m, p_m], list(out), ["xp", "des", "p"], ["v", "u", "log"])


def qp_phases(n: int, m: int, levels: list[int], chain: Callable = qp_chain) -> ca.Function:
    """``qp_phases(need, data) -> res``: the QP and its relaxation phases, nested.

    ``res = (z (n), inset (2m), steps, phase)``. Without ``need`` (u0 violates nothing)
    ``res`` is zero and no solver code runs. Phase k (0-3) solves with the rows of the
    lowest k priority levels soft (:data:`LEVEL_SOFTNESS`); only if it is infeasible does the
    next phase run, inside its branch, so a phase that succeeds returns its short
    result at once. ``phase`` counts the relaxations used (4: none sufficed). ``chain`` is the
    solver (:func:`zmpguard.codegen.qp.qp_chain` or, same results, ``qp_chain_used``)."""
    run, dims = chain(n, m)
    S_lay = state_layout(dims)
    nres = n + 2 * m + 2
    ndata = run.size1_in(0)
    st = ca.SX.sym("st", sum(k for _, k in S_lay))
    S = _split(st, S_lay)
    soft = [ca.DM([LEVEL_SOFTNESS[lv] if lv > 3 - k or lv == CAPTURE_LEVEL else 0.0 for lv in levels])
            for k in range(4)]
    res_in, data_in = ca.MX.sym("res", nres), ca.MX.sym("data", ndata)
    keep = ca.Function("qp_res_keep", [res_in, data_in], [res_in])
    # after the last phase: nothing sufficed (the controller applies u_nom)
    nxt = ca.Function("qp_res_failed", [res_in, data_in], [ca.vertcat(ca.DM.zeros(n + 2 * m), res_in[-2], 4.0)])
    for k in reversed(range(4)):
        extract = ca.Function(f"qp_result{k}", [st], [ca.vertcat(S["z"], S["inset"], S["steps"], k), S["infeasible"]])
        res_in, data_in = ca.MX.sym("res", nres), ca.MX.sym("data", ndata)
        res_k, inf_k = extract(run(data_in, soft[k]))
        branch = ca.Function.if_else(f"qp_relax{k}", nxt, keep)
        nxt = ca.Function(f"qp_phase{k}", [res_in, data_in], [branch(inf_k, res_k, data_in)])
    res_in, data_in = ca.MX.sym("res", nres), ca.MX.sym("data", ndata)
    none = ca.Function("qp_none", [res_in, data_in], [ca.DM.zeros(nres)])
    need = ca.MX.sym("need")
    data_in = ca.MX.sym("data", ndata)
    top = ca.Function.if_else("qp_needed", nxt, none)
    return ca.Function("qp_phases", [need, data_in], [top(need, ca.DM.zeros(nres), data_in)], ["need", "data"],
                       ["res"])


#: the proximal weight of a level's problem (in the units of the problem scaled by its largest
#: bound): each solve minimises |s|^2 + LEX_PROX |z - z_j|^2, so a solve shrinks the distance of
#: the level's violation from its optimum by LEX_PROX / (sigma^2 + LEX_PROX) (sigma: the least
#: non-zero singular value of the level's active rows on the hard rows' null space)
LEX_PROX = 1.0e-6
#: after a solve that ends without an optimum (its multipliers grow like 1 / LEX_PROX, and a nearly
#: dependent active set then loses the active sides' equality to rounding), the next solve of the
#: level has LEX_PROX_UP times the weight, up to LEX_PROX_MAX
LEX_PROX_UP = 100.0
LEX_PROX_MAX = 1.0e-2
#: proximal solves per priority level at most (a level ends sooner when a solve moves z by less
#: than LEX_STILL (1 + |z|), relative, in the scaled units; 1e-10 ends levels sooner, but the
#: looser iterate then makes the final solve without margins fail more often, and the retry lets
#: priority 1 past its bound by the margin: 2.7e-9 m of ZMP in test_constraints' conflict)
LEX_ITERS = 10
LEX_STILL = 1.0e-12
#: the warm starts' rounds of dropping sides with a negative multiplier (qp_factor.qp_warm_factored;
#: each round is a rebuild of the active set's factor)
LEX_WARM_ROUNDS = 1
#: at a level's end every side kept so far is widened to the iterate's violation plus this (scaled
#: units): the iterate is then inside every later problem by this much, which so has an interior
#: point however the rounding falls (no dependent set of sides meets exactly at the iterate)
LEX_MARGIN = 1.0e-9
#: a level "gives way" (the log's ``infeasible``) when a side's violation exceeds this (scaled)
LEX_GIVE = 1.0e-9


def lex_slots(n: int, m: int, levels: tuple[int, ...]) -> int:
    """Active-set slots of the relaxation's solves: ``n`` hard sides and one soft side per row of
    the largest level (a level's problem), or the capture rows (the final one), and two for a row
    whose bounds cross (``lo > hi``: both sides violated at once); at most ``m``."""
    per = max([sum(1 for lv in levels if lv == k) for k in (1, 2, 3)] + [0])
    return min(m, n + max(per, sum(1 for lv in levels if lv == CAPTURE_LEVEL)) + 2)


def _lex_layout(n: int, m: int) -> list[tuple[str, int]]:
    """State of the lexicographic relaxation: ``z`` the iterate (scaled units), ``w`` the widening
    of each side (2m; side i < m raises ``hi_i``, side m + i lowers ``lo_i``; scaled; every side
    kept so far has LEX_MARGIN), ``wg`` the widening of the sides that gave way only, ``c`` the
    scale (the largest finite bound), ``steps`` (active-set changes over every solve), ``top`` the
    highest level that gave way (4: none), ``level`` the level being solved (4: all done), ``it``
    its solves so far, ``short`` the solves that ended without an optimum (iteration limit or a
    refused step; the iterate is then kept), ``prox`` the proximal weight of the next solve."""
    return [("z", n), ("w", 2 * m), ("wg", 2 * m), ("c", 1), ("steps", 1), ("top", 1), ("level", 1), ("it", 1),
            ("short", 1), ("prox", 1)]


@lru_cache(maxsize=16)
def qp_lexicographic(n: int, m: int, levels: tuple[int, ...], phase0: bool = True, pattern: tuple | None = None,
                     live: tuple | None = None) -> ca.Function:
    """``qp_phases(need, data) -> res``: the QP, and if it is infeasible, the strictly
    lexicographic relaxation of the priority levels (same interface as :func:`qp_phases`).

    With the rows' bounds widened by slacks ``s >= 0`` (one per side: side ``i < m`` raises
    ``hi_i``, side ``m + i`` lowers ``lo_i``), level ``k = 1, 2, 3`` in turn:
    ``s_k = argmin |s_k|^2`` such that the rows of levels ``<= k`` are feasible, levels ``< k``
    widened by their own optima (fixed) and lower levels left out. Then ``z = argmin |z|^2``
    subject to every level widened (the capture row soft, as always). So priority 1's
    least-squares violation is minimal; priority 2's is minimal given priority 1's optimum;
    then priority 3's; a level gives way only as far as the levels above force it to,
    whatever that costs the levels below.

    **Method.** The relaxation works on the problem scaled by its largest finite bound ``c``
    (bounds are ~1e5 in jerk units; the solver's tolerances are relative to ``1 + |bound|``, and
    the scaled problem's solution is the original's over ``c``, every objective being
    homogeneous). A level's problem ``min |s|^2`` over ``(z, s)`` is only semidefinite in ``z``;
    it is solved by proximal iterations ``z_{j+1} = argmin |s|^2 + LEX_PROX |z - z_j|^2``, each a
    least-distance problem in ``z - z_j`` with the level's rows soft (softness ``LEX_PROX``) and
    the higher levels hard: the solver of :mod:`zmpguard.codegen.qp` with the bounds shifted by
    ``G z_j``, warm from the previous solve's active set. Each iteration is exact, the iterates
    converge to a minimiser of the level (the proximal point method; on the final active set the
    violation's distance from its optimum shrinks by ``LEX_PROX / (sigma^2 + LEX_PROX)`` per
    solve), and at most :data:`LEX_ITERS` run (fewer when ``z`` stops moving). The level's sides
    are then widened by their violation at the last iterate (plus :data:`LEX_MARGIN`), so that
    iterate satisfies every widened level: the next level's problem, and the final one, are
    always feasible, whatever the rounding. The final solve widens only the sides that gave way
    (the others, priority 1 when it holds, at their own bounds); should it end without an optimum
    it is repeated with every kept side's margin, warm from the failed solve's active set (the two
    problems differ by the margins only; in the captured talos3d window's costliest state the retry
    takes 10 steps, 96 from the last level's set). Nothing is ever dropped: the relaxation has no hard
    rows left to be infeasible, so the nominal control (phase 4) is never its result. A solve that
    ends without an optimum (its iteration limit, or a step refused for rounding) keeps the
    previous iterate (still consistent; counted in ``short``), and if the final solve does, the
    result is the last iterate.

    Slots: :func:`lex_slots` (a soft side of the level needs a slot of its own while active).
    Work: phase 0, then at most ``L LEX_ITERS + 2`` solves (``L`` the levels present; the final
    solve and its retry), each of at
    most ``3 K + 6`` active-set changes (:func:`~zmpguard.codegen.qp.qp_dims`): fixed sizes, no
    allocation, deterministic; the chain is nested with short-circuit branches, so an infeasible
    step costs the solves it needs.

    ``res = (z, inset, steps, phase)``: ``phase`` 0 feasible; 1, 2, 3 when level 3, 2, 1 is the
    highest level that gives way (by more than :data:`LEX_GIVE` of ``c``). ``phase0`` False: the
    caller has found the QP infeasible already (the relaxation starts at once). ``pattern``, ``live``:
    the rows' structural zeros and the sides that can be violated, for every ``data`` (the
    relaxation's picks skip the others: :func:`~zmpguard.codegen.qp.qp_pick_lean`, the same result;
    a side that can never be violated is never violated in a level's problem either, its bound
    staying ``BIG``)."""
    lev = list(levels)
    K0 = qp_dims(n, m).K
    run0, dims0 = qp_chain(n, m)
    Kr = max(lex_slots(n, m, levels), K0)
    run_from, dims = qp_chain_factored_from(n, m, Kr, pattern, live)
    warm_f = qp_warm_factored(n, m, Kr, LEX_WARM_ROUNDS)
    S_lay, S0_lay = state_layout(dims), state_layout(dims0)
    nst, nst0 = layout_size(S_lay), layout_size(S0_lay)
    off = state_offsets(dims)
    nres = n + 2 * m + 2
    ndata = m * n + 2 * m
    lx_lay = _lex_layout(n, m)
    nlx = layout_size(lx_lay)
    LX = offsets(lx_lay)
    present = [k for k in (1, 2, 3) if k in lev]
    cap = [lv == CAPTURE_LEVEL for lv in lev]
    soft_cap = ca.DM([LEVEL_SOFTNESS[CAPTURE_LEVEL] if c else 0.0 for c in cap])

    def sx_in() -> tuple[ca.SX, ca.SX, dict, dict]:
        data = ca.SX.sym("data", ndata)
        lx = ca.SX.sym("lx", nlx)
        return data, lx, _split(data, [("G", m * n), ("hi", m), ("lo", m)]), _split(lx, lx_lay)

    def scaled(D: dict, c: ca.SX) -> tuple[list, list, list, list]:
        """the scaled bounds and whether each is finite"""
        fh = [D["hi"][i] < 0.5 * BIG for i in range(m)]
        fl = [D["lo"][i] > -0.5 * BIG for i in range(m)]
        return [D["hi"][i] / c for i in range(m)], [D["lo"][i] / c for i in range(m)], fh, fl

    # the problem of the level being solved, shifted to the iterate: higher levels hard and
    # widened, the level's rows soft (LEX_PROX), lower levels and the capture rows out
    data, lx, D, L = sx_in()
    k_s, z = L["level"], L["z"]
    hs, ls, fh, fl = scaled(D, L["c"])
    G = [D["G"][i * n:(i + 1) * n] for i in range(m)]
    gz = [ca.dot(G[i], z) for i in range(m)]
    hi, lo, soft = [], [], []
    for i, lv in enumerate(lev):
        above = ca.SX(0) if lv == CAPTURE_LEVEL else (lv < k_s)
        here = ca.SX(0) if lv == CAPTURE_LEVEL else (lv == k_s)
        keep = ca.logic_or(above, here)
        hi.append(select(ca.logic_and(keep, fh[i]), hs[i] + select(above, L["w"][i], 0.0) - gz[i], BIG))
        lo.append(select(ca.logic_and(keep, fl[i]), ls[i] - select(above, L["w"][m + i], 0.0) - gz[i], -BIG))
        soft.append(select(here, L["prox"], 0.0))
    level_data = ca.Function("qp_lex_level", [data, lx], ca.cse([ca.vertcat(D["G"], *hi, *lo), ca.vertcat(*soft)]))

    # after a solve: move the iterate (a solve without an optimum keeps it and the next one is
    # better conditioned, LEX_PROX_UP times the proximal weight); at the level's end widen its sides
    st = ca.SX.sym("st", nst)
    S = _split(st, S_lay)
    data, lx, D, L = sx_in()
    k_s, z, it, prox = L["level"], L["z"], L["it"], L["prox"]
    ok = S["infeasible"] < 0.5
    y = S["z"]
    z1 = select(ok, z + y, z)
    ymax = ca.mmax(ca.fabs(y)) if n else ca.SX(0)
    still = ca.logic_and(ok, ymax <= LEX_STILL * (1 + ca.mmax(ca.fabs(z1))))
    gave_up = ca.logic_and(ca.logic_not(ok), prox > 0.5 * LEX_PROX_MAX)
    it1 = it + 1
    end = ca.logic_or(ca.logic_or(still, gave_up), it1 > LEX_ITERS - 0.5)
    hs, ls, fh, fl = scaled(D, L["c"])
    G = [D["G"][i * n:(i + 1) * n] for i in range(m)]
    gz = [ca.dot(G[i], z1) for i in range(m)]
    w = [L["w"][s] for s in range(2 * m)]
    wg = [L["wg"][s] for s in range(2 * m)]
    gave = ca.SX(0)
    for i, lv in enumerate(lev):
        if lv == CAPTURE_LEVEL:
            continue
        # every side kept so far holds at the iterate with LEX_MARGIN to spare: the later problems
        # have an interior point however the rounding falls; a side of the level widens by its violation
        kept = ca.logic_and(end, lv <= k_s)
        for s, v, f in ((i, gz[i] - hs[i], fh[i]), (m + i, ls[i] - gz[i], fl[i])):
            v = ca.fmax(v, 0.0)
            w[s] = select(ca.logic_and(kept, f), ca.fmax(w[s], v + LEX_MARGIN), w[s])
            here = ca.logic_and(ca.logic_and(end, lv == k_s), f)
            wg[s] = select(here, select(v > 0, v + LEX_MARGIN, 0.0), wg[s])
            gave = ca.logic_or(gave, ca.logic_and(here, v > LEX_GIVE))
    nxt_level = ca.SX(4.0)
    for a, b in zip(present[::-1][1:], present[::-1]):
        nxt_level = select(k_s == a, b, nxt_level)  # the next level present (4: done)
    level1 = select(end, nxt_level, k_s)
    prox1 = select(end, LEX_PROX, select(ok, prox, ca.fmin(prox * LEX_PROX_UP, LEX_PROX_MAX)))
    lx1 = ca.vertcat(z1, *w, *wg, L["c"], L["steps"] + S["steps"], select(gave, ca.fmin(L["top"], k_s), L["top"]),
                     level1, select(end, 0.0, it1), L["short"] + select(ok, 0.0, 1.0), prox1)
    advance = ca.Function("qp_lex_advance", [st, data, lx], ca.cse([lx1, select(level1 > 3.5, 1.0, 0.0)]))

    # the final problem: every level widened, the capture rows soft, in the scaled units: first with
    # only the sides that gave way widened (the others at their bounds), and if that solve ends
    # without an optimum (a dependent set meeting at the iterate, to rounding), with every kept side's
    # LEX_MARGIN as the level problems had it
    data, lx, D, L = sx_in()
    hs, ls, fh, fl = scaled(D, L["c"])
    finals = []
    for key in ("wg", "w"):
        hi = [select(fh[i], hs[i] + (0.0 if cap[i] else L[key][i]), BIG) for i in range(m)]
        lo = [select(fl[i], ls[i] - (0.0 if cap[i] else L[key][m + i]), -BIG) for i in range(m)]
        finals.append(ca.Function(f"qp_lex_final_data_{key}", [data, lx], ca.cse([ca.vertcat(D["G"], *hi, *lo)])))
    st = ca.SX.sym("st", nst)
    S = _split(st, S_lay)
    lxs = ca.SX.sym("lx", nlx)
    Ls = _split(lxs, lx_lay)
    okf = S["infeasible"] < 0.5
    phase = select(Ls["top"] > 3.5, 0.0, 4.0 - Ls["top"])
    result = ca.Function("qp_lex_res", [st, lxs], ca.cse([ca.vertcat(
        Ls["c"] * select(okf, S["z"], Ls["z"]), select(okf, 1.0, 0.0) * S["inset"], Ls["steps"] + S["steps"], phase)]))

    # the start: the scale, the first level present, nothing widened
    data, lx, D, L = sx_in()
    fin = [ca.SX(1.0)]
    for i in range(m):
        fin.append(select(D["hi"][i] < 0.5 * BIG, ca.fabs(D["hi"][i]), 0.0))
        fin.append(select(D["lo"][i] > -0.5 * BIG, ca.fabs(D["lo"][i]), 0.0))
    c0 = fin[0]
    for v in fin[1:]:
        c0 = ca.fmax(c0, v)
    steps0 = ca.SX.sym("steps0")
    lx0 = ca.vertcat(ca.SX.zeros(n + 4 * m), c0, steps0, 4.0, float(present[0]) if present else 4.0, 0.0, 0.0, LEX_PROX)
    start = ca.Function("qp_lex_start", [data, steps0], ca.cse([lx0]))

    def mx(*spec: tuple[str, int]) -> list[ca.MX]:
        return [ca.MX.sym(nm, sz) for nm, sz in spec]

    def branch(name: str, cond: ca.MX, f_true: ca.Function, f_false: ca.Function, *args: ca.MX) -> ca.MX:
        return ca.Function.if_else(name, f_true, f_false)(cond, *args)

    def solve_from(st_prev: ca.MX, dat: ca.MX, sft: ca.MX) -> ca.MX:
        """a solve of ``(dat, sft)``, warm from the state ``st_prev`` of the previous solve"""
        return run_from(warm_f(st_prev, dat, sft), dat, sft)

    # one step: a proximal solve of the current level; then move, and maybe on to the next level. A level's
    # first solve starts cold: every side active in the solve before it (a side of a level above, widened at
    # that level's end) has its bound at LEX_MARGIN or more above the iterate, so b > 0 on the whole warm set
    # and lam = -Q^-1 b has a negative entry (b^T Q^-1 b > 0), on every subset too: the warm start would
    # return qp_initial_state after its rebuilds, at their cost
    lx_m, d_m, sp_m = mx(("lx", nlx), ("data", ndata), ("st", nst))
    dk_m, soft_m = level_data(d_m, lx_m)
    w_sp, w_d, w_s = mx(("st", nst), ("data", ndata), ("soft", m))
    cold = ca.Function("qp_lex_cold", [w_sp, w_d, w_s], [ca.DM(qp_initial_state(dims))])
    st_m = run_from(branch("qp_lex_warm", lx_m[LX["it"][0]] > 0.5, warm_f, cold, sp_m, dk_m, soft_m), dk_m, soft_m)
    lx1_m, status_m = advance(st_m, d_m, lx_m)
    step = ca.Function("qp_lex_step", [lx_m, d_m, sp_m], [lx1_m, status_m, st_m])
    # the end: the final solve (again with the margins if it fails, warm from the failed solve's active
    # set: the two problems differ by the margins only; then the last iterate)
    lx_m, d_m, sp_m = mx(("lx", nlx), ("data", ndata), ("st", nst))
    final_w = ca.Function("qp_lex_final_w", [lx_m, d_m, sp_m], [result(solve_from(sp_m, finals[1](d_m, lx_m), soft_cap),
                                                                      lx_m)])
    st_g = solve_from(sp_m, finals[0](d_m, lx_m), soft_cap)
    f_st, f_lx, f_d, f_sp = mx(("st", nst), ("lx", nlx), ("data", ndata), ("st_prev", nst))
    keep_g = ca.Function("qp_lex_final_keep", [f_st, f_lx, f_d, f_sp], [result(f_st, f_lx)])
    retry = ca.Function("qp_lex_final_retry", [f_st, f_lx, f_d, f_sp], [final_w(f_lx, f_d, f_st)])
    final = ca.Function("qp_lex_final", [lx_m, d_m, sp_m], [
        branch("qp_lex_final_ok", st_g[off["infeasible"][0]], retry, keep_g, st_g, lx_m, d_m, sp_m)])
    nxt = final
    for j in reversed(range(len(present) * LEX_ITERS)):
        lx_m, d_m, sp_m = mx(("lx", nlx), ("data", ndata), ("st", nst))
        lx1, status, st1 = step(lx_m, d_m, sp_m)
        nxt = ca.Function(f"qp_lex_{j}", [lx_m, d_m, sp_m], [
            branch(f"qp_lex_more{j}", status > 0.5, final, nxt, lx1, d_m, st1)])
    st_init = ca.DM(qp_initial_state(dims))
    d_m, s0 = ca.MX.sym("data", ndata), ca.MX.sym("steps0")
    relax = ca.Function("qp_lex_relax", [d_m, s0], [nxt(start(d_m, s0), d_m, st_init)])
    d_n = ca.MX.sym("data", ndata)
    none = ca.Function("qp_lex_none", [d_n], [ca.DM.zeros(nres)])
    need = ca.MX.sym("need")
    data_in = ca.MX.sym("data", ndata)
    if not phase0:
        d_m = ca.MX.sym("data", ndata)
        solve = ca.Function("qp_lex_solve", [d_m], [relax(d_m, 0.0)])
        return ca.Function("qp_phases", [need, data_in], [branch("qp_needed", need, solve, none, data_in)],
                           ["need", "data"], ["res"])
    # phase 0: every level hard (the capture row soft); infeasible: the lexicographic relaxation
    st0 = ca.SX.sym("st", nst0)
    S0 = _split(st0, S0_lay)
    first = ca.Function("qp_lex_first", [st0], ca.cse([ca.vertcat(S0["z"], S0["inset"], S0["steps"], 0.0), S0["steps"]]))
    d_m = ca.MX.sym("data", ndata)
    st_m = run0(d_m, soft_cap)
    res0, steps0_m = first(st_m)
    p_res, p_d, p_s = mx(("res", nres), ("data", ndata), ("steps", 1))
    lex = ca.Function("qp_lex_relaxed", [p_res, p_d, p_s], [relax(p_d, p_s)])
    done = ca.Function("qp_lex_feasible0", [p_res, p_d, p_s], [p_res])
    solve = ca.Function("qp_lex_solve", [d_m], [branch("qp_lex_phase0", st_m[state_offsets(dims0)["infeasible"][0]],
                                                       lex, done, res0, d_m, steps0_m)])
    return ca.Function("qp_phases", [need, data_in], [branch("qp_needed", need, solve, none, data_in)],
                       ["need", "data"], ["res"])


def _model_rates(model: PlanarModel) -> ca.Function:
    """``model_rates(q, qd, qdd, u) -> (tau, wrench, tau', wrench')``: the RNEA's joint torques
    (N m) and ground wrench ``(n_y, f_x, f_z)`` (N m, N) at ``(q, q', q'')``, and their rates
    along ``x' = (q', q'', u)`` in one forward AD sweep (``v = tau' + K tau``, Sec. IV-A)."""
    s = model.sym
    q, qd, qdd, u, x, xdot = jerk_coordinates(model)
    tw = ca.vertcat(s["tau"], s["wrench"])
    tw_dot = ca.jtimes(tw, x, xdot)
    n = model.n
    return ca.Function("model_rates", [q, qd, qdd, u], [tw[:n], tw[n:], tw_dot[:n], tw_dot[n:]])


def _zmp_of_wrench() -> ca.Function:
    """``zmp_of_wrench(w, w') -> (r, r', dr/dw)``: the ZMP ``r = -n_y / f_z`` (m, eq. (3)) of a
    ground wrench ``w = (n_y, f_x, f_z)``, its rate along ``w'`` and its gradient (1 x 3), by AD."""
    w, wd = ca.SX.sym("w", 3), ca.SX.sym("w_dot", 3)
    r = -w[0] / w[2]
    return ca.Function("zmp_of_wrench", [w, wd], [r, ca.jtimes(r, w, wd), ca.jacobian(r, w)])


def plant_functions(model: PlanarModel) -> dict[str, ca.Function]:
    """The real plant: ``plant_rhs(xp, v) -> xp'`` and the RK4 step
    ``plant_step(xp, v, dt) -> xp_next`` with v held over the step."""
    n = model.n
    xp = ca.SX.sym("xp", 3 * n)
    v = ca.SX.sym("v", n)
    h = ca.SX.sym("dt")
    K = model.sym["K"]

    def rhs(x: ca.SX) -> ca.SX:
        q, qd, tau = x[:n], x[n:2 * n], x[2 * n:]
        return ca.vertcat(qd, model.forward_dynamics(q, qd, tau), v - K * tau)

    # never_inline: the closed loop's SX step calls it (one copy of the forward dynamics in the C)
    f_rhs = ca.Function("plant_rhs", [xp, v], [rhs(xp)], ["xp", "v"], ["xpdot"], {"never_inline": True})
    qdd = ca.SX.sym("qdd", n)
    rhs_at = ca.Function("plant_rhs_at", [xp, v, qdd], [ca.vertcat(xp[n:2 * n], qdd, v - K * xp[2 * n:])],
                         ["xp", "v", "qdd"], ["xpdot"])
    return {
        "plant_rhs": f_rhs,
        "plant_step": ca.Function("plant_step", [xp, v, h], [rk4_step(rhs, xp, h)], ["xp", "v", "dt"], ["xp_next"]),
        "plant_rhs_at": rhs_at,
    }


def closed_loop_function(model: PlanarModel, ctrl: ca.Function | None = None) -> ca.Function:
    """``closed_loop(xp, des, p) -> (xp_next, log)``: controller, then one RK4 step
    of the plant of length ``p.dt`` with v held (zero-order hold), whose first stage is the
    right-hand side at the controller's own q'' (the same forward dynamics, so the same step)."""
    ctrl = controller_function(model) if ctrl is None else ctrl
    plant = plant_functions(model)
    return closed_loop_with(model.n, ctrl, plant["plant_step"],
                            first_stage=(plant["plant_rhs"], plant["plant_rhs_at"], offsets(log_layout(model.n))["qdd"][0]))


def impulse_function(model: PlanarModel) -> ca.Function:
    """``impulse(q, qd, F) -> qd_plus``: velocity jump of an impulsive push,
    ``M (q'+ - q'-) = sum_p J_p^T F_p`` (Sec. V-B), with ``F`` (2 x P) the
    impulse (N s, world x and z) at each named point (``description.point_names()``)."""
    desc = model.description
    n = model.n
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    names = desc.point_names()
    F = ca.SX.sym("F", 2, len(names))
    gen = ca.SX.zeros(n)
    for k, name in enumerate(names):
        J = model.point_jacobian(name)(q)
        gen = gen + ca.mtimes(J.T, F[:, k])
    M = model.mass_matrix(q)
    dqd = ltdl_solve(M, gen, desc.parent_joint_index())
    return ca.Function("impulse", [q, qd, F], [qd + dqd], ["q", "qd", "F"], ["qd_plus"])


def control_functions(model: PlanarModel) -> dict[str, ca.Function]:
    """All controller and plant functions, by name, for export."""
    ctrl = controller_function(model)
    out = {"controller": ctrl, "closed_loop": closed_loop_function(model, ctrl),
           "impulse": impulse_function(model)}
    out.update({k: f for k, f in plant_functions(model).items() if k != "plant_rhs_at"})
    return out


# ------------------------------------------------------- shared with control_rigid.py
class RowList:
    """The QP's rows as a controller collects them: ``lo <= g^T u <= hi`` at a
    priority ``level`` (1 highest), with ``kind_hi``/``kind_lo`` 0/1 telling which
    of two conditions sharing the row (e.g. a joint's position and velocity
    limits) gives each side. The lists are in the order of :func:`normalised_rows`
    and :func:`qp_phases` (``levels``)."""

    def __init__(self) -> None:
        self.rows: list = []
        self.his: list = []
        self.los: list = []
        self.levels: list[int] = []
        self.kind_hi: list = []
        self.kind_lo: list = []

    def add(self, g: ca.SX, hi: ca.SX, lo: ca.SX, level: int, khi: ca.SX = ca.SX(0), klo: ca.SX = ca.SX(0)) -> None:
        """Append the row ``lo <= g^T u <= hi`` (``BIG``/``-BIG``: no bound on that side)."""
        self.rows.append(ca.vec(g))
        self.his.append(hi)
        self.los.append(lo)
        self.levels.append(level)
        self.kind_hi.append(khi)
        self.kind_lo.append(klo)


def closed_loop_with(n: int, ctrl: ca.Function, plant_step: ca.Function,
                     param_lay: list[tuple[str, int]] | None = None,
                     first_stage: tuple[ca.Function, ca.Function, int] | None = None) -> ca.Function:
    """``closed_loop(xp, des, p) -> (xp_next, log)``: ``ctrl(xp, des, p) -> (v, u, log)``,
    then the plant's step with the controller's output held over the step (zero-order hold);
    ``n`` joints, ``p`` of ``param_lay`` (default :func:`param_layout`).

    ``first_stage = (rhs, rhs_at, o)``: the step is RK4 (:func:`~zmpguard.codegen.integrators.rk4_from`)
    over ``rhs(xp, v)``, its first stage ``rhs_at(xp, v, q'')`` at the q'' the controller logs at
    offset ``o`` (the controller has just evaluated the same forward dynamics at xp: the same
    number, one forward dynamics less per step); else ``plant_step(xp, v, p.dt)``."""
    lay = param_layout(n) if param_lay is None else param_lay
    xp = ca.MX.sym("xp", 3 * n)
    des = ca.MX.sym("des", 4 * n)
    p = ca.MX.sym("p", layout_size(lay))
    dt = _split(p, lay)["dt"]
    if first_stage is None:
        v, _u, log = ctrl(xp, des, p)
        xn = plant_step(xp, v, dt)
    else:
        # the controller's graph inlined (its outputs land in the loop's work, not copied out of a
        # call) and the RK4 step as SX over three calls of rhs (the stage arithmetic in registers,
        # not one loop over the work vector per vector operation; one copy of rhs in the C)
        v, _u, log = ctrl.call([xp, des, p], True, False)
        rhs, rhs_at, o = first_stage  # rhs never_inline: SX calls it
        xs, vs, ls, hs = ca.SX.sym("xp", 3 * n), ca.SX.sym("v", n), ca.SX.sym("log", log.shape[0]), ca.SX.sym("dt")
        step = ca.Function("plant_step_from", [xs, vs, ls, hs],
                           [rk4_from(lambda x: rhs(x, vs), xs, rhs_at(xs, vs, ls[o:o + n]), hs)])
        xn = step(xp, v, log, dt)
    return ca.Function("closed_loop", [xp, des, p], [xn, log], ["xp", "des", "p"], ["xp_next", "log"])
