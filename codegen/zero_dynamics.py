"""Zero dynamics of ZMP control for a constant ZMP ``r*`` (paper Sec. V-A, Figs. 5-7).

Derivation (from the model, not from the paper's printed eq. (25), which has sign
typos). The ZMP is ``r = -n_y / f_z`` (eq. (3)) with ``(n_y, f_x, f_z)`` the ground
wrench about the world origin (N m, N). For ``f_z != 0``

    r = r*   <=>   c(q, q', q''; r*) := n_y + r* f_z = 0 .

The wrench is affine in ``q''`` (RNEA), so ``c = c1(q; r*)^T q'' + c0(q, q'; r*)``
with ``c1 = dc/dq''`` (N m s^2 / rad per joint, a CasADi Jacobian; it does not
depend on ``q'`` or ``q''``) and ``c0 = c|_{q''=0}`` (N m).

* One joint: the zero dynamics is ``q'' = -c0 / c1`` (rad/s^2).
* ``n`` joints: one scalar constraint fixes one combination of ``q''``. We define
  the zero dynamics as the corrective law (15) ("nearest to nominal") applied at the
  acceleration level: ``q''`` is the Euclidean projection of a nominal acceleration
  ``q''_nom`` onto the affine set ``{q'' : c1^T q'' + c0 = 0}``::

      q'' = q''_nom - c1 (c1^T q''_nom + c0) / (c1^T c1) .

  The exported ``zd_accel`` uses ``q''_nom = 0``, i.e. the minimum-norm
  acceleration that holds the ZMP at ``r*`` (law (14) at the acceleration level);
  ``zd_accel_nominal`` takes any ``q''_nom`` (e.g. a PD toward a posture,
  ``-K_P (q - q_ref) - K_D q'``, formed by the caller). For ``n = 1`` both reduce to
  ``-c0 / c1``.

The denominator ``c1^T c1`` vanishing is the singularity: the accelerations no
longer move the ZMP (relative degree lost, Sec. IV-C). Nothing guards the division
here: a trajectory that reaches a singularity turns non-finite, which the runtime
treats as "singularity hit".

Equilibria at rest (``q' = q'' = 0``): ``c0(q, 0) = 0`` <=> the static ZMP, i.e. the
CoM x, equals ``r*`` (m, world frame).

Exported functions (``zero_dynamics_functions``), all SI units, world frame:

* ``zd_accel(q, qd, rstar) -> qdd`` (n,), rad/s^2, any n.
* ``zd_accel_nominal(q, qd, rstar, qdd_nom) -> qdd`` (n,), any n.
* ``zd_jacobian(q, qd, rstar) -> J`` (2n x 2n): ``d(q', zd_accel)/d(q, q')``.
* ``zd_denominator(q, rstar) -> (c1 (n,), c1sq)``: ``c1 = dc/dq''`` and ``c1^T c1``.
* ``zd_com_jacobian(q) -> J`` (2 x n): ``d(CoM_x, CoM_z)/dq``, m/rad.
* for ``n == 1`` only, the step functions of :data:`ROLLOUTS`, of the form
  ``(x, p) -> x_next`` with dense column vectors, one classical RK4 step of the
  state ``x = (q, q')``:

  - ``zd_step(x, p)``, ``p = (r*, dt)`` (m, s);
  - ``zd_switched_step(x, p)``, ``p = (r_left, r_right, q_switch, dt)`` (m, m,
    rad, s): the ZMP is held at ``r_left`` while ``q < q_switch`` and at
    ``r_right`` while ``q >= q_switch`` (Fig. 7). The mode is chosen once per step
    from ``q`` at the start of the step (a zero-order hold, as a sampled
    controller would), so every RK4 stage of one step uses the same ``r*``;
    sliding along the switching surface shows up as chattering of size O(dt).

  A negative ``dt`` integrates backward in time (used for stable manifolds).
"""

from __future__ import annotations

import casadi as ca

from zmpguard.codegen.integrators import rk4_step
from zmpguard.codegen.model import PlanarModel

__all__ = ["ROLLOUTS", "zero_dynamics_functions", "zmp_constraint", "zero_dynamics_expr",
           "corrective_mode_functions"]

#: step functions ``(x, p) -> x_next`` for which the build emits a batched C loop
ROLLOUTS: tuple[str, ...] = ("zd_step", "zd_switched_step")


def zmp_constraint(model: PlanarModel, rstar: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(c1, c0)`` of ``c = n_y + r* f_z = c1^T q'' + c0`` as SX in ``q, qd, rstar``.

    ``c1`` (n x 1) depends on ``q`` and ``r*`` only; ``c0`` is ``c`` at ``q'' = 0``.
    """
    s = model.sym
    qdd = s["qdd"]
    n = model.n
    c = s["wrench"][0] + rstar * s["wrench"][2]
    c1 = ca.jacobian(c, qdd).T
    # c is affine in q'': substituting q'' = 0 keeps c1 and c0 free of it.
    c1 = ca.substitute(c1, qdd, ca.DM.zeros(n))
    c0 = ca.substitute(c, qdd, ca.DM.zeros(n))
    return c1, c0


def zero_dynamics_expr(
    model: PlanarModel, rstar: ca.SX, qdd_nom: ca.SX | None = None
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(qdd, c1, c1sq)``: the zero-dynamics acceleration (projection of ``qdd_nom``,
    default 0, onto ``c1^T q'' + c0 = 0``), the constraint gradient and its squared norm.
    """
    c1, c0 = zmp_constraint(model, rstar)
    c1sq = ca.dot(c1, c1)
    if qdd_nom is None:
        qdd = -c1 * (c0 / c1sq)
    else:
        qdd = qdd_nom - c1 * ((ca.dot(c1, qdd_nom) + c0) / c1sq)
    return qdd, c1, c1sq


def zero_dynamics_functions(model: PlanarModel) -> dict[str, ca.Function]:
    """The zero-dynamics functions of a build, by name (see the module docstring)."""
    s = model.sym
    q, qd = s["q"], s["qd"]
    n = model.n
    rstar = ca.SX.sym("rstar")
    qdd_nom = ca.SX.sym("qdd_nom", n)
    qdd, c1, c1sq = zero_dynamics_expr(model, rstar)
    qdd_n, _, _ = zero_dynamics_expr(model, rstar, qdd_nom)
    x = ca.vertcat(q, qd)
    jac = ca.jacobian(ca.vertcat(qd, qdd), x)
    F = ca.Function
    out: dict[str, ca.Function] = {
        "zd_accel": F("zd_accel", [q, qd, rstar], [qdd], ["q", "qd", "rstar"], ["qdd"]),
        "zd_accel_nominal": F(
            "zd_accel_nominal", [q, qd, rstar, qdd_nom], [qdd_n],
            ["q", "qd", "rstar", "qdd_nom"], ["qdd"],
        ),
        "zd_jacobian": F("zd_jacobian", [q, qd, rstar], [jac], ["q", "qd", "rstar"], ["J"]),
        "zd_denominator": F("zd_denominator", [q, rstar], [c1, c1sq], ["q", "rstar"], ["c1", "c1sq"]),
        "zd_com_jacobian": F("zd_com_jacobian", [q], [ca.jacobian(s["com"], q)], ["q"], ["J"]),
    }
    if n != 1:
        return out

    accel = F("zd_rhs_accel", [q, qd, rstar], [qdd])
    xs = ca.SX.sym("x", 2)

    def rhs_for(r: ca.SX):
        def rhs(z: ca.SX) -> ca.SX:
            return ca.vertcat(z[1], accel(z[0], z[1], r))

        return rhs

    p = ca.SX.sym("p", 2)
    out["zd_step"] = F("zd_step", [xs, p], [rk4_step(rhs_for(p[0]), xs, p[1])], ["x", "p"], ["x_next"])
    ps = ca.SX.sym("p", 4)
    # Mode from q at the start of the step (zero-order hold), see the module docstring.
    r_sw = ca.if_else(xs[0] < ps[2], ps[0], ps[1])
    out["zd_switched_step"] = F(
        "zd_switched_step", [xs, ps], [rk4_step(rhs_for(r_sw), xs, ps[3])], ["x", "p"], ["x_next"]
    )
    return out


def corrective_mode_functions(model: PlanarModel) -> dict[str, ca.Function]:
    """The invariance controller held in corrective mode, linearised (analysis only).

    In the linearised coordinates ``x = (q, q', q'')`` with the jerk input ``u``
    the corrective mode applies the law of ``p.law`` (min-norm (14), nearest (15),
    weighted (17)) to ``a^T u = b`` (``r' = 0``: the ZMP stays where it is) with
    the nominal jerk-form PD ``u_nom = K_A (0 - q'') + K_D (0 - q') + K_P (q_ref - q)``
    toward a rest posture ``q_ref``. Its closed loop ``x' = (q', q'', u(x))`` at
    ``x* = (q_ref, 0, 0)``, with ``q_ref`` an equilibrium (CoM x = r*), has the
    Jacobian

        ``zd_corrective_jacobian(q, qd, qdd, qref, p) -> J`` (3n x 3n),

    by CasADi AD through a and b. One eigenvalue is 0 (the ZMP level r is
    conserved); the other 3n - 1 are the constrained dynamics on r = r*. For one
    joint they are the saddle pair of the (q, q') zero dynamics. ``p`` is the
    controller parameter vector (:func:`zmpguard.codegen.control.param_layout`).

    Second derivatives of the ZMP make this function large, so a build keeps it
    serialized for the CasADi interpreter instead of compiling it.
    """
    from zmpguard.codegen.control import corrective_control
    from zmpguard.runtime.params import layout_size, param_layout
    from zmpguard.runtime.params import split as _split

    s = model.sym
    n = model.n
    q, qd, qdd = s["q"], s["qd"], s["qdd"]
    qref = ca.SX.sym("qref", n)
    p = ca.SX.sym("p", layout_size(param_layout(n)))
    P = _split(p, param_layout(n))
    u_nom = P["KA"] * (-qdd) + P["KD"] * (-qd) + P["KP"] * (qref - q)
    u, _sing = corrective_control(s["a"], s["b"], u_nom, P["w"], P["law"], P["sing_tol"])
    x = ca.vertcat(q, qd, qdd)
    J = ca.jacobian(ca.vertcat(qd, qdd, u), x)
    return {"zd_corrective_jacobian": ca.Function(
        "zd_corrective_jacobian", [q, qd, qdd, qref, p], [J], ["q", "qd", "qdd", "qref", "p"], ["J"])}
