"""Fixed-step integrators of symbolic ODEs, shared by the plant and the zero dynamics."""

from __future__ import annotations

from typing import Callable

import casadi as ca

__all__ = ["rk4_step", "rk4_from"]


def rk4_step(rhs: Callable[[ca.SX], ca.SX], x: ca.SX, h: ca.SX) -> ca.SX:
    """One classical Runge-Kutta step of ``x' = rhs(x)`` of length ``h`` (4th order,
    local error O(h^5)): ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``."""
    return rk4_from(rhs, x, rhs(x), h)


def rk4_from(rhs: Callable, x, k1, h):
    """The RK4 step of :func:`rk4_step` given its first stage ``k1 = rhs(x)`` (e.g. from values a
    controller computed at ``x``): the same arithmetic in the same order, so the same numbers."""
    k2 = rhs(x + h / 2 * k1)
    k3 = rhs(x + h / 2 * k2)
    k4 = rhs(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
