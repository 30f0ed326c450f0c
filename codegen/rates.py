"""The linearised coordinates of the jerk-form model and the rates of conditions along them (symbolic side).

The controller's state is ``x = (q, q', q'')`` with the jerk ``u = q'''`` as input, so ``x' = (q', q'', u)``
(paper, Sec. IV-A). A condition's invariance function ``y(x)`` has the rate ``y' = G u + kappa``, affine
in ``u``; both parts by CasADi AD. The joint, clearance, contact and capture rows all use this one setup.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca

if TYPE_CHECKING:
    from zmpguard.codegen.model import PlanarModel

__all__ = ["jerk_coordinates", "affine_rate"]


def jerk_coordinates(model: "PlanarModel") -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """``(q, qd, qdd, u, x, xdot)``: the model's symbols (rad, rad/s, rad/s^2, rad/s^3), ``x = (q, q', q'')``
    and ``x' = (q', q'', u)``."""
    s = model.sym
    q, qd, qdd, u = s["q"], s["qd"], s["qdd"], s["u"]
    return q, qd, qdd, u, ca.vertcat(q, qd, qdd), ca.vertcat(qd, qdd, u)


def affine_rate(y: ca.SX, x: ca.SX, xdot: ca.SX, u: ca.SX) -> tuple[ca.SX, ca.SX]:
    """For outputs ``y(x)`` whose rate along ``x' = xdot(x, u)`` is affine in ``u``: ``(G, kappa)`` with
    ``y' = G u + kappa`` (``G = d y'/du``), both by CasADi AD."""
    ydot = ca.jtimes(y, x, xdot)
    G = ca.jacobian(ydot, u)
    kappa = ca.substitute(ydot - ca.mtimes(G, u), u, ca.SX.zeros(u.shape[0]))
    return G, kappa
