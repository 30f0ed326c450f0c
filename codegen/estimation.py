"""Disturbance estimation from what a robot measures: the generalised-momentum observer (symbolic side).

The controller's model is ``M(q) q'' + n(q, q') = tau`` (eq. (1)) with the stance foot held
still. A real robot differs: its links' masses, centres of mass and inertias are CAD
estimates, its joints have friction, its motors deliver another torque than the model's. All
of it is lumped into an unmodelled joint torque ``d`` (N m, joint order),

    M(q) q'' + n(q, q') = tau + d,

and estimated from the joint angles and rates ``q, q'`` and the torque the motors apply (the
controller's own motor state: :class:`zmpguard.runtime.controller.Controller` integrates
``tau' = v - K tau`` exactly, so the mean torque over each control step is known).

**The observer.** The generalised momentum ``p = M(q) q'`` obeys, since
``d/dt M = C + C^T`` (so ``n - M' q' = g - C^T q'``, no ``q''`` needed),

    p' = tau + d - beta(q, q'),        beta = n(q, q') - M'(q, q') q',

``M' q'`` being the directional derivative of ``M(q) q'`` along ``q'`` with ``q'`` held (CasADi
``jtimes``; nothing is typed in). Over one control step ``[t_k, t_k+1]`` the momentum's change,
the exact mean applied torque ``tau_bar_k`` and the trapezoidal mean of ``beta`` give the mean
disturbance over the step,

    d_raw = (p_k+1 - p_k) / dt - tau_bar_k + (beta_k + beta_k+1) / 2        (error O(dt^2)),

and the estimate follows it through a first-order filter of gain ``K_O`` (1/s), discretised
exactly for a piecewise-constant input:

    d_k+1 = d_k + alpha (d_raw - d_k),        alpha = 1 - exp(-K_O dt).

This is the classical momentum observer (De Luca et al.): ``d_hat`` is ``d`` through the low-pass
``K_O / (s + K_O)``, no acceleration is measured, and noise on ``q'`` enters only through the
momentum, so its differences telescope: the estimate's noise is about ``K_O M dq'``.

**Impulses.** A push is a momentum jump ``J^T F dt`` within one step, which the observer would read
as a torque ``J^T F`` (thousands of N m for a push of tens of N s) and feed to the controller for
``1/K_O`` seconds. The step's unexplained momentum change ``e = dt (d_raw - d_k)`` (N m s) is
therefore measured by the kinetic energy of the joint-velocity jump it would be, as a whole-body
speed ``v_jump = sqrt(e^T M^-1 e / m)`` (m/s, ``m`` the robot's mass; ``M^-1 e`` by the model's
L^T D L). A step with ``v_jump > v_impulse`` is an impulse: the estimate is kept, the momentum of the
new sample becomes the reference, and the estimate is held for ``hold_steps`` (0.1 s by default: the
contact rings for about 20 ms after a push, and the corrective episode that follows it starts within
that time) and then until ``ep.clear`` says the ZMP is clear of the controller's bounds again (while
it is held at a bound the real foot may rock on its edge, a motion of the "welded" root that the
observer would read as joint torques). It learns only while ``ep.valid`` says the model's own ZMP is
on the foot and the foot loaded (otherwise the welded-foot model does not hold by its own account). Noise does not trip it (the
threshold is several times the ``v_jump`` of the velocity noise: a re-anchored reference absorbs one
noise sample, ``K_O M dq'``). The observer is deterministic and allocation-free; its work per step
is one mass matrix and its factorisation, one bias and one directional derivative (the momentum
and ``beta`` of the previous sample are carried in its state).

**What the estimate implies for the ground wrench** (the base rows of the stance-rooted model).
The ground wrench ``w = (n_y, f_x, f_z)`` about the world origin is the root link's row of the
RNEA: the foot's own inertial terms plus what the joints that sit on the foot transmit to it,
their reaction forces and the moments about their axes. A joint transmits the torque its
actuator applies; the model's links above it need ``tau + d`` at the true acceleration. Hence,
exactly, whatever is wrong with the links above the foot,

    w = w_model(q, q', q'') + E (tau - tau_model),        tau_model = tau + d,

where ``E = dw/dtau_transmitted`` is derived by AD from the RNEA with the root joints' moments
replaced by the applied torques (:func:`root_torque_map`; for humanoid8 it is ``(axis, 0, 0)``
in the stance ankle's column, 0 elsewhere). So the ground *moment about the stance ankle* is
known from the applied ankle torque, and the correction ``-E d`` is exact, **under the
assumption** that ``d`` comes from the links' inertial parameters (masses, CoMs, inertias: the
``links`` source of the scenario's ``estimation.source``). If instead ``d`` is a torque acting
in the joints themselves (joint friction, a motor delivering another torque: ``source: joints``)
it is transmitted like the actuator's and no correction applies. The ground *force*
``(f_x, f_z)``, the rate of the whole body's linear momentum, is not observable from joint
torques: n torques do not determine the inertial parameters' errors that change it (a trunk
3 % heavier or a CoM 1 cm higher give other forces for the same torques). It stays the model's
at the corrected acceleration; a measured ground wrench (a sole F/T sensor) corrects it (below),
and without one the robust margin of :func:`zmpguard.runtime.setup.estimation.robust_margin` bounds
the ZMP error a mass error causes. ``tests/test_estimation.py`` checks all of this against
MuJoCo's measured contact forces.

**Spatial (3-D) builds.** The same observer on the spatial model (``p = M q'``, ``beta`` by ``jtimes``),
and the same correction of the 6-entry ground wrench ``(f_x, f_y, f_z, n_x, n_y, n_z)`` about the sole
origin, with ``E(q)`` the RNEA's map from the torques transmitted by the joint on the sole and, for a
two-axis ankle (roll on the sole, then a pitch joint on a light intermediate link: Talos, G1, IHMC's
Alexander, mini3d), by that second joint as well
(:func:`zmpguard.codegen.spatial.transmitting_joints`): the moment about both ankle axes is then the
applied torques', so the ZMP's correction holds in x and y (up to the intermediate link's own inertial
terms, which stay the model's; the pitch axis turns with the roll angle, hence ``E(q)``). The spatial
controller takes ``d_hat`` (n) and ``w_off`` (6) like the planar one: ``q'' = FD(q, q', tau + d_hat)``,
the wrench ``+ w_off`` in every wrench condition (ZMP per polygon edge, contact, friction, yaw) and the
capture point, ``v = d/dt ID + K (ID - d_hat)``; with both 0 every output is today's to the last bit.
The impulse test and the fusion's outlier test are the planar ones, the moments' jump measured over the
polygon's diameter.

**A measured ground wrench** ``w_meas`` (optional, per step) is fused through the wrench's own
error: ``e_w`` follows ``w_meas - w_model`` through a first-order filter of gain ``K_W`` (1/s),
and the controller uses ``w_model + e_w`` for the ZMP, the contact and the friction conditions. It is
fused under the observer's conditions (not while held after a push, not while the model's ZMP is off
the foot) and not from a sample whose error jumps by more than ``w_jump`` of the robot's weight (the
moment over the support's length): a push's force acts on the body during that sample, which the
model does not see (measured: fusing that one sample biased the wrench by 46 N for the whole hold and
tipped the foot after a 26-30 N s push with 5 ms of delay).
With ``K_W dt`` near 1 the switching watches the measured centre of pressure itself (paper,
Sec. IV-D); a smaller gain keeps the contact's ringing out of the deadbeat correction, while
the model's gradients still give the rates.

**The motors' constants** (``motor_identification``, ``motor_input``; used only when the robot measures its
motor torques, e.g. joint torque sensors or the current times a calibrated torque constant). The model's
actuator is ``tau' = v - K tau`` with ``K`` from the description; a real motor with another constant ``K'``
delivers another torque for the same input (``K/K'`` of it at rest), an error the momentum observer cannot
tell from a link error: both are a joint torque the model lacks, and at rest both are a static offset. The
torque the motor itself reports separates them: over a step with ``v`` held the exact motor map is

    tau_k+1 = f(tau_k, v_k, K') = e^{-K' dt} tau_k + (1 - e^{-K' dt}) v_k / K',

and ``K'`` is identified per joint by exponentially weighted least squares on the measured torques (a
recursive Gauss-Newton on this exact map: no trapezoid, no finite difference): with the residual
``r = tau_k+1 - f(tau_k, v_k, K_hat)`` of the measured torques and the sensitivity ``J = df/dK`` at ``K_hat``
(CasADi's forward AD) evaluated at the torque the model predicted for the sample (the controller's own motor
state: no measurement enters it, so sensor noise on ``tau_k`` and ``tau_k+1``, which enters ``r``, is
uncorrelated with it and leaves the estimate unbiased, an instrumental variable; with the measured ``tau_k`` in
``J`` the noise would bias ``K_hat`` by about ``sigma^2 / (dt tau^2)``),

    I_k+1 = lam I_k + J^2 + w,        K_hat <- K_hat + (J r + w (K - K_hat)) / I_k+1,        w = (dt tau_floor)^2,

``lam = exp(-K_M dt)`` (the estimate averages over about ``1/K_M`` seconds; K_M is the documented gain
``estimation.motor_gain``), clamped to ``[k_lo, k_hi]`` times the description's ``K``. ``w`` is a prior at the
description's constant worth a torque ``tau_floor`` held over the window (``J`` is about ``-dt tau``): a joint
whose torque stays far below ``tau_floor`` keeps its described constant, one that holds ``tau`` moves
``(tau_floor / tau)^2`` of its error less far, and the gain stays bounded where the torque vanishes.

The controller keeps its own motor model and state; what it sends is corrected so that a motor of the
identified constant ends each step where the model's would from the model's state,
``f(tau_k, v_sent, K_hat) = f(tau_k, v, K)``: ``f`` is affine in ``v``, so
``v_sent = (f(tau_k, v, K) - f(tau_k, 0, K_hat)) / (df/dv at K_hat)`` (both by AD of ``f``). The real torque
then follows the model's; what is left of the motors' error (the first steps, before ``K_hat`` has settled, and
the prior's pull on a lightly loaded joint) decays in the real motor at ``K'`` per second and stays with the
observer's ``d``. The measured torque is not put into the model's state: with it there, an error
of ``K_hat`` becomes an error in the torque's *rate* that no torque estimate can see (measured on humanoid8's
swing ankle, 0.026 kg m^2: a 0.4 % error of its ``K_hat`` held it 0.03 rad off), and the sensor's noise would
enter the controller's model at every step.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from typing import TYPE_CHECKING

from zmpguard.codegen.model import PlanarModel, ltdl_solve, rnea
from zmpguard.runtime.errors import BuildError
from zmpguard.runtime.params import estimator_param_layout, estimator_state_layout, layout_size
from zmpguard.runtime.params import motor_param_layout, motor_state_layout
from zmpguard.runtime.params import split as _split

if TYPE_CHECKING:
    from zmpguard.codegen.spatial import SpatialModel

__all__ = ["momentum_terms", "root_torque_map", "transmitted_torque_map", "estimator_function", "estimation_functions",
           "motor_map", "motor_identification_function", "motor_input_function"]


def momentum_terms(model: "PlanarModel | SpatialModel") -> ca.Function:
    """``momentum_terms(q, qd) -> (p, beta)``: the generalised momentum ``p = M(q) q'`` (N m s) and
    ``beta = n(q, q') - M'(q, q') q'`` (N m), so that ``p' = tau + d - beta`` along the motion.

    Planar: ``M' q'`` by a forward AD sweep of ``M(q) q'`` in q along q', q' held. Spatial: by
    Lagrange's equations ``M q'' + M' q' - dT/dq + g = tau``, so ``n - M' q' = g(q) - dT/dq``, with
    the gravity torques ``g`` (the RNEA at rest) and ``dT/dq`` by reverse AD of the kinetic energy
    from one link-frame velocity pass (:func:`zmpguard.codegen.spatial.spatial_kinetic_energy`):
    O(n), where the sweep through M is O(n^2) (G1: 37k -> 19k operations with M q'; the same beta
    to rounding, ``tests/test_estimation_spatial.py``)."""
    s = model.sym
    q, qd = s["q"], s["qd"]
    mom = ca.mtimes(s["M"], qd)
    if "T_links" in s:  # spatial
        beta = s["g"] - ca.gradient(s["T_links"], q)
    else:
        beta = s["n"] - ca.jtimes(mom, q, qd)
    return ca.Function("momentum_terms", [q, qd], [mom, beta], ["q", "qd"], ["p", "beta"])


def _wrench_parts(model: "PlanarModel | SpatialModel") -> tuple[int, tuple[int, ...], tuple[int, ...], float]:
    """``(size, forces, moments, L)`` of the model's ground wrench: planar ``(n_y, f_x, f_z)``, spatial
    ``(f_x, f_y, f_z, n_x, n_y, n_z)``; the indices of its forces and moments, and the support's length
    ``L`` (m; spatial: the polygon's diameter), the moment arm that makes a moment a force."""
    desc = model.description
    if getattr(model, "spatial", False):
        V = np.asarray(desc.support, dtype=float)
        L = float(max(np.linalg.norm(a - b) for a in V for b in V))
        return 6, (0, 1, 2), (3, 4, 5), L
    heel, toe = (float(x) for x in desc.support)
    return 3, (1, 2), (0,), toe - heel


def transmitted_torque_map(model: "PlanarModel | SpatialModel") -> ca.SX:
    """``E(q)`` (3 x n planar, 6 x n spatial, in the model's ``q``): how the ground wrench (the model's
    ``ground_wrench``) changes with the torques the joints next to the foot transmit,
    ``dw/dtau_transmitted``, by AD of the RNEA whose joints on the root (planar; spatial also the second
    axis of a two-axis ankle, :func:`zmpguard.codegen.spatial.transmitting_joints`) transmit given torques
    (:func:`zmpguard.codegen.model.rnea`, :func:`zmpguard.codegen.spatial.spatial_rnea`, ``transmitted``).
    The wrench is affine in those torques, so ``E`` depends on neither them nor the rates (checked); it is
    constant for the joints on the root, and the second ankle axis turns with the first joint's angle."""
    desc = model.description
    s = model.sym
    t = ca.SX.sym("tau_transmitted", model.n)
    if getattr(model, "spatial", False):
        from zmpguard.codegen.spatial import spatial_rnea

        _, w, _ = spatial_rnea(desc, s["q"], s["qd"], s["qdd"], transmitted=t)
    else:
        _, w = rnea(desc, s["q"], s["qd"], s["qdd"], transmitted=t)
    E = ca.jacobian(w, t)
    if ca.depends_on(E, ca.vertcat(s["qd"], s["qdd"], t)):
        raise BuildError("the ground wrench's map from the transmitted torques depends on the rates; "
                         "the model's root is not the stance foot")
    return E


def root_torque_map(model: "PlanarModel | SpatialModel", q: "np.ndarray | None" = None) -> np.ndarray:
    """``E`` of :func:`transmitted_torque_map` as numbers, at ``q`` (rad; default 0: the planar map is
    constant, the axis of the stance ankle in its column)."""
    E = transmitted_torque_map(model)
    qv = np.zeros(model.n) if q is None else np.asarray(q, dtype=float)
    val = ca.Function("E", [model.sym["q"]], [E])(qv)
    return np.array(val, dtype=float).reshape(E.shape[0], model.n)


def estimator_function(model: "PlanarModel | SpatialModel", terms: ca.Function | None = None) -> ca.Function:
    """``estimator(q, qd, tau, tau_bar, wrench, state, ep) -> (state_next, w_model, raw, w_off)``: one step of
    the disturbance estimator (module docstring), after the measurement of a new sample.

    Inputs: the measured ``q`` (rad), ``qd`` (rad/s); ``tau`` (N m) the motor torque at the sample;
    ``tau_bar`` (N m) the mean torque applied over the step that ended at the sample; ``wrench`` the
    measured ground wrench about the stance foot's origin (planar ``(n_y, f_x, f_z)`` N m, N, N; spatial
    ``(f_x, f_y, f_z, n_x, n_y, n_z)``; used when
    ``ep.has_wrench``); ``state`` (:func:`~zmpguard.runtime.params.estimator_state_layout`: ``mom``,
    ``beta`` of the last sample, the estimate ``d`` (N m), the wrench error ``e_w``); ``ep``
    (:func:`~zmpguard.runtime.params.estimator_param_layout`). With ``ep.has_prev`` 0 (the first
    sample) the momentum and ``beta`` are recorded and the estimate is kept.

    Outputs: ``state_next`` the next state; ``w_model`` the model's ground wrench at the sample with the
    estimate (``w_model(q, q', FD(q, q', tau + d)) - root E d``, ``root`` 1 for ``source: links``);
    ``raw`` the step's raw disturbance ``d_raw`` (N m); ``w_off`` the correction of the model's wrench
    the controller applies, ``-root E d + e_w`` (its parameter ``w_off``; ``d`` is its ``d_hat``).
    ``terms``: the model's :func:`momentum_terms` when the caller has it (built here otherwise).
    """
    n = model.n
    nw, forces, moments, length = _wrench_parts(model)
    s_lay, e_lay = estimator_state_layout(n, nw), estimator_param_layout(n)
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    tau, tau_bar = ca.SX.sym("tau", n), ca.SX.sym("tau_bar", n)
    w_meas = ca.SX.sym("wrench", nw)
    st = ca.SX.sym("state", layout_size(s_lay))
    ep = ca.SX.sym("ep", layout_size(e_lay))
    S, P = _split(st, s_lay), _split(ep, e_lay)
    mom, beta = (momentum_terms(model) if terms is None else terms)(q, qd)
    dt = P["dt"]
    raw = (mom - S["mom"]) / dt - tau_bar + 0.5 * (beta + S["beta"])
    # the step's unexplained momentum change e = dt (d_raw - d) (N m s) and the kinetic energy of the
    # joint-velocity jump it would be, e^T M^-1 e / 2, as a whole-body speed sqrt(e^T M^-1 e / m)
    e = dt * (raw - S["d"])
    Minv_e = ltdl_solve(model.mass_matrix(q), e, model.description.parent_joint_index())
    v_jump = ca.sqrt(ca.fmax(ca.dot(e, Minv_e), 0.0) / model.description.total_mass)
    impulse = ca.logic_and(P["has_prev"] > 0.5, v_jump > P["v_impulse"])
    # after an impulse the estimate is held for at least hold_steps (the contact rings) and then until
    # ep.clear says the ZMP is clear of the bounds again (while it is held there the foot may rock)
    hold = ca.if_else(impulse, P["hold_steps"], ca.fmax(S["hold"] - 1.0, 0.0))
    frozen = ca.logic_or(impulse, ca.logic_and(S["frozen"] > 0.5,
                                               ca.logic_or(hold > 0.5, P["clear"] < 0.5)))
    # and only while the model itself says the foot is flat (ep.valid: its ZMP on the foot, the foot loaded)
    update = ca.logic_and(ca.logic_and(P["has_prev"] > 0.5, ca.logic_not(frozen)), P["valid"] > 0.5)
    d = ca.if_else(update, S["d"] + P["alpha"] * (raw - S["d"]), S["d"])
    Eq = transmitted_torque_map(model)
    if ca.depends_on(Eq, model.sym["q"]):  # the second ankle axis of a 3-D robot turns with the first joint
        E = ca.substitute(Eq, model.sym["q"], q)
    else:  # planar, and a 3-D robot with one joint on the sole: a constant
        E = ca.DM(root_torque_map(model))
    corr = -P["root"] * ca.mtimes(E, d)
    qdd = model.forward_dynamics(q, qd, tau + d)
    w_model = model.ground_wrench(q, qd, qdd) + corr
    # the wrench's error is fused under the same conditions as the torques are learnt (not while the contact
    # rings after a push, nor while the model's own ZMP is off the foot)
    # and not a sample whose error jumps by more than w_jump (a push's force acts on the body during that
    # sample, which the model does not see: an outlier, not a model error). The jump is measured as a share
    # of the robot's weight: |df| / (m g) and |dn_y| / (m g L), L the support's length
    innov = w_meas - w_model - S["e_w"]
    mg = model.description.total_mass * model.description.gravity
    jump = ca.SX(0)
    for i in forces:
        jump = ca.fmax(jump, ca.fabs(innov[i]) / mg)
    for i in moments:
        jump = ca.fmax(jump, ca.fabs(innov[i]) / (mg * length))
    fuse = ca.logic_and(ca.logic_and(P["has_wrench"] > 0.5, jump <= P["w_jump"]),
                        ca.logic_and(ca.logic_not(frozen), P["valid"] > 0.5))
    e_w = ca.if_else(fuse, S["e_w"] + P["alpha_w"] * innov, S["e_w"])
    state = ca.vertcat(mom, beta, d, e_w, hold, ca.if_else(frozen, 1.0, 0.0))
    return ca.Function("estimator", [q, qd, tau, tau_bar, w_meas, st, ep],
                       ca.cse([state, w_model, raw, corr + e_w, v_jump]),
                       ["q", "qd", "tau", "tau_bar", "wrench", "state", "ep"],
                       ["state_next", "w_model", "raw", "w_off", "v_jump"])


def motor_map(tau: ca.SX, v: ca.SX, K: ca.SX, dt: ca.SX) -> ca.SX:
    """The model's actuator over one step, elementwise: the exact solution of ``tau' = v - K tau`` with ``v``
    held for ``dt`` (s) from ``tau`` (N m), ``e^{-K dt} tau + (1 - e^{-K dt}) v / K`` (``K`` > 0, 1/s)."""
    return ca.exp(-K * dt) * tau - ca.expm1(-K * dt) / K * v


def motor_identification_function(n: int) -> ca.Function:
    """``motor_identification(tau0, tau1, v, tau_model, state, K, mp) -> (state_next, residual)``: one step of the
    motor constants' identification (module docstring, "The motors' constants").

    Inputs: ``tau0``, ``tau1`` (n, N m) the measured motor torques at the start and the end of the last step;
    ``v`` (n, N m/s) the input the motors got over it; ``tau_model`` (n, N m) the torque the model predicted for
    the start of that step (the regressor's instrument); ``state`` (:func:`~zmpguard.runtime.params.motor_state_layout`:
    ``K_hat`` 1/s, ``info``); ``K`` (n, 1/s) the description's constants (the prior and the clamp's reference); ``mp``
    (:func:`~zmpguard.runtime.params.motor_param_layout`). Outputs: the next state and the step's residual
    ``tau1 - f(tau0, v, K_hat)`` (N m) before the update."""
    s_lay, m_lay = motor_state_layout(n), motor_param_layout(n)
    tau0, tau1, v = ca.SX.sym("tau0", n), ca.SX.sym("tau1", n), ca.SX.sym("v", n)
    tau_m = ca.SX.sym("tau_model", n)
    st, K = ca.SX.sym("state", layout_size(s_lay)), ca.SX.sym("K", n)
    mp = ca.SX.sym("mp", layout_size(m_lay))
    S, P = _split(st, s_lay), _split(mp, m_lay)
    k_hat = S["K_hat"]
    r = tau1 - motor_map(tau0, v, k_hat, P["dt"])
    # df_i/dK_i at the model's torque (f is elementwise: its Jacobian is diagonal)
    J = ca.jtimes(motor_map(tau_m, v, k_hat, P["dt"]), k_hat, ca.DM.ones(n))
    info = P["lam"] * S["info"] + J * J + P["prior"]
    k_new = ca.fmin(ca.fmax(k_hat + (J * r + P["prior"] * (K - k_hat)) / info, P["k_lo"] * K), P["k_hi"] * K)
    return ca.Function("motor_identification", [tau0, tau1, v, tau_m, st, K, mp],
                       ca.cse([ca.vertcat(k_new, info), r]),
                       ["tau0", "tau1", "v", "tau_model", "state", "K", "mp"], ["state_next", "residual"])


def motor_input_function(n: int) -> ca.Function:
    """``motor_input(tau, v, K, K_hat, dt) -> (v_sent, tau_end)``: the input (N m/s) that makes a motor
    of constant ``K_hat`` end the step of ``dt`` s where the model's motor (``K``) ends from ``tau`` (N m) with
    ``v``, ``f(tau, v_sent, K_hat) = f(tau, v, K)`` (module docstring; ``f`` affine in ``v``, its slope by AD),
    and that end torque (N m)."""
    tau, v, K, k_hat = ca.SX.sym("tau", n), ca.SX.sym("v", n), ca.SX.sym("K", n), ca.SX.sym("K_hat", n)
    dt = ca.SX.sym("dt")
    end = motor_map(tau, v, K, dt)
    slope = ca.jtimes(motor_map(tau, v, k_hat, dt), v, ca.DM.ones(n))  # (1 - e^{-K_hat dt}) / K_hat
    v_sent = (end - motor_map(tau, ca.DM.zeros(n), k_hat, dt)) / slope
    return ca.Function("motor_input", [tau, v, K, k_hat, dt], ca.cse([v_sent, end]),
                       ["tau", "v", "K", "K_hat", "dt"], ["v_sent", "tau_end"])


def estimation_functions(model: "PlanarModel | SpatialModel") -> dict[str, ca.Function]:
    """The estimation functions a build exports, by name: ``estimator``, ``momentum_terms``,
    ``motor_identification`` and ``motor_input``."""
    terms = momentum_terms(model)
    return {"estimator": estimator_function(model, terms), "momentum_terms": terms,
            "motor_identification": motor_identification_function(model.n),
            "motor_input": motor_input_function(model.n)}
