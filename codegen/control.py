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

import casadi as ca

from zmpguard.codegen.integrators import rk4_step
from zmpguard.codegen.model import PlanarModel, ltdl_solve
from zmpguard.runtime.params import LAWS, SWITCHING, layout_size, param_layout
from zmpguard.runtime.params import split as _split

__all__ = [
    "LAWS",
    "SWITCHING",
    "param_layout",
    "log_layout",
    "corrective_control",
    "controller_function",
    "plant_functions",
    "closed_loop_function",
    "impulse_function",
    "control_functions",
]

def log_layout(n: int) -> list[tuple[str, int]]:
    """Per-step log of the closed-loop step: what the controller computed at the
    start of the step. ``r`` ZMP (m), ``rdot`` its rate under the applied u (m/s),
    ``mode`` (0 nominal, +1 corrective at the upper bound, -1 at the lower),
    ``singular`` flag, ``fz`` vertical ground force (N), ``qdd`` (rad/s^2),
    ``u`` applied jerk, ``u_nom`` nominal jerk (rad/s^3), ``v`` motor input,
    ``fx`` horizontal ground force (N; |fx| / fz is the friction the foot needs)."""
    return [("r", 1), ("rdot", 1), ("mode", 1), ("singular", 1), ("fz", 1),
            ("qdd", n), ("u", n), ("u_nom", n), ("v", n), ("fx", 1)]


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


def controller_function(model: PlanarModel) -> ca.Function:
    """``controller(xp, des, p) -> (v, u, log)``: one step of the invariance controller.

    Inputs: plant state ``xp = (q, q', tau)`` (3n; rad, rad/s, N m), desired
    sample ``des = (q_d, q'_d, q''_d, q'''_d)`` (4n), parameters ``p``
    (:func:`param_layout`). Outputs: motor input ``v`` (n), applied jerk ``u``
    (n), and the log vector of :func:`log_layout`.
    """
    n = model.n
    xp = ca.SX.sym("xp", 3 * n)
    des = ca.SX.sym("des", 4 * n)
    p = ca.SX.sym("p", layout_size(param_layout(n)))
    P = _split(p, param_layout(n))
    q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
    qdd = model.forward_dynamics(q, qd, tau)
    r, rw = _at(model, q, qd, qdd)
    a, b = model.zmp_gradients(q, qd, qdd)
    D = _split(des, [("q", n), ("qd", n), ("qdd", n), ("qddd", n)])
    u_nom = D["qddd"] + P["KA"] * (D["qdd"] - qdd) + P["KD"] * (D["qd"] - qd) + P["KP"] * (D["q"] - q)
    rdot_nom = ca.dot(a, u_nom) - b

    dt = P["dt"]
    predictive = P["switching"] == SWITCHING["predictive"]
    y1 = r - P["y_u"]
    y2 = P["y_l"] - r
    y1dot, y2dot = rdot_nom, -rdot_nom
    # Sampled-time switching on the ZMP predicted one step ahead, or eq. (12).
    act1 = ca.if_else(predictive, y1 + dt * y1dot >= 0, ca.logic_and(y1 >= 0, y1dot >= 0))
    act2 = ca.if_else(predictive, y2 + dt * y2dot >= 0, ca.logic_and(y2 >= 0, y2dot >= 0))
    act2 = ca.logic_and(act2, ca.logic_not(act1))  # the bounds never compete (y_l < y_u)
    # With no vertical load (f_z <= 0) the foot would lift and the ZMP is undefined:
    # nothing to correct, so nominal control, flagged like a singular configuration.
    loaded = rw[2] > 0
    on = P["law"] > 0
    enabled = ca.logic_and(on, loaded)
    act1 = ca.logic_and(enabled, act1)
    act2 = ca.logic_and(enabled, act2)
    # Target rate of the active output: deadbeat onto the bound (predictive) or
    # the paper's y' = 0 with an optional recovery term.
    target1 = ca.if_else(predictive, -y1 / dt, -P["gamma"] * ca.fmax(y1, 0))
    target2 = ca.if_else(predictive, -y2 / dt, -P["gamma"] * ca.fmax(y2, 0))
    # a^T u - b = r'  and  r' = y1' = -y2'
    c = b + ca.if_else(act1, target1, -target2)
    u_cor, singular = corrective_control(a, c, u_nom, P["w"], P["law"], P["sing_tol"])
    active = ca.logic_or(act1, act2)
    u = ca.if_else(active, u_cor, u_nom)
    singular = ca.logic_or(ca.logic_and(active, singular), ca.logic_and(on, ca.logic_not(loaded)))
    mode = ca.if_else(singular, 0, ca.if_else(act1, 1, ca.if_else(act2, -1, 0)))
    v = model.v_of_u(q, qd, qdd, u)
    rdot = ca.dot(a, u) - b
    log = ca.vertcat(r, rdot, mode, singular, rw[2], qdd, u, u_nom, v, rw[1])
    return ca.Function(
        "controller", [xp, des, p], [v, u, log], ["xp", "des", "p"], ["v", "u", "log"]
    )


def _at(model: PlanarModel, q: ca.SX, qd: ca.SX, qdd: ca.SX) -> tuple[ca.SX, ca.SX]:
    rw = model.ground_wrench(q, qd, qdd)
    return -rw[0] / rw[2], rw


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

    f_rhs = ca.Function("plant_rhs", [xp, v], [rhs(xp)], ["xp", "v"], ["xpdot"])
    return {
        "plant_rhs": f_rhs,
        "plant_step": ca.Function("plant_step", [xp, v, h], [rk4_step(rhs, xp, h)], ["xp", "v", "dt"], ["xp_next"]),
    }


def closed_loop_function(model: PlanarModel) -> ca.Function:
    """``closed_loop(xp, des, p) -> (xp_next, log)``: controller, then one RK4 step
    of the plant of length ``p.dt`` with v held (zero-order hold)."""
    n = model.n
    ctrl = controller_function(model)
    plant = plant_functions(model)["plant_step"]
    xp = ca.SX.sym("xp", 3 * n)
    des = ca.SX.sym("des", 4 * n)
    p = ca.SX.sym("p", layout_size(param_layout(n)))
    P = _split(p, param_layout(n))
    v, _u, log = ctrl(xp, des, p)
    xn = plant(xp, v, P["dt"])
    return ca.Function("closed_loop", [xp, des, p], [xn, log], ["xp", "des", "p"], ["xp_next", "log"])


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
    out = {"controller": controller_function(model), "closed_loop": closed_loop_function(model),
           "impulse": impulse_function(model)}
    out.update(plant_functions(model))
    return out
