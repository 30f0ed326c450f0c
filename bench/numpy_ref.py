"""A plain NumPy reference of the closed-loop step (plant + invariance controller).

Written from the robot description alone (the manifest's ``description`` dict),
without CasADi, to benchmark the generated C against an ordinary interpreted
implementation and to cross-check it. It repeats the maths of
:mod:`zmpguard.codegen.model` and :mod:`zmpguard.codegen.control`:

* a numeric planar RNEA with the stance foot held still, vectorised over a batch
  of columns ``(q, q', q'', g)``: one call with the columns ``(q, q', 0, g)`` and
  ``(q, 0, e_j, 0)`` gives the bias ``n(q, q')``, the mass matrix ``M(q)`` and the
  ``q''``-linear part of the ground wrench;
* forward dynamics ``q'' = M^-1 (tau - n)`` (``numpy.linalg.solve``);
* the derivatives the controller needs, by the **complex step** (exact to
  rounding, no finite-difference error: RNEA is analytic in ``q, q', q''``):
  one extra RNEA column at ``(q + i h q', q' + i h q'', q'')`` gives the ZMP rate
  part ``b = -(dr/dq q' + dr/dq' q'')`` and ``d/dt tau`` along ``(q', q'', 0)``;
  ``a = dr/dq''`` follows from the linear wrench part, and
  ``v(u) = d/dt tau + M u + K tau`` (tau is affine in ``q''``);
* the nominal jerk law, switching (paper or predictive) on both bounds and the
  min-norm / nearest / weighted corrective laws, exactly as in ``control.py``
  (:func:`control_law`, shared with :mod:`zmpguard.bench.pinocchio_ref`);
* RK4 of the plant ``(q', q'', v - K tau)`` with ``v`` held over the step, and
  the impulse ``M (q'+ - q'-) = sum J_p^T F_p`` (``J^T F`` by the complex step).

SI units; state ``xp = (q, q', tau)``; ``des = (q_d, q'_d, q''_d, q'''_d)``;
``p`` packed by the build's ``param_layout``; the log follows ``log_layout``.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["ReferenceClosedLoop", "NumpyClosedLoop", "control_law", "split_params"]

_H = 1e-30  # complex-step size


def split_params(p: np.ndarray, layout: Sequence[tuple[str, int]]) -> dict[str, Any]:
    """The parameter vector as a dict (vectors for size > 1, floats otherwise)."""
    from zmpguard.runtime.params import split

    return {name: np.array(v, dtype=float) if len(v) > 1 else float(v[0]) for name, v in split(p, layout).items()}


def qp_log_tail(mode: int) -> np.ndarray:
    """The controller log's QP entries for the ZMP-only law (no optional condition on):
    ``act`` (only the ZMP kind, when a bound is active), ``infeasible`` 0, ``qp_steps``
    (one active-set change when a bound is active)."""
    from zmpguard.runtime.params import KINDS

    act = np.zeros(len(KINDS))
    act[0] = 1.0 if mode != 0 else 0.0
    return np.r_[act, 0.0, 1.0 if mode != 0 else 0.0]


def control_law(r: float, a: np.ndarray, b: float, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                des: np.ndarray, P: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, int, int, float]:
    """Nominal jerk, switching and corrective law of ``control.controller_function``.

    Returns ``(u, u_nom, mode, singular, rdot)``.
    """
    n = q.size
    q_d, qd_d, qdd_d, qddd_d = des[:n], des[n:2 * n], des[2 * n:3 * n], des[3 * n:]
    u_nom = qddd_d + P["KA"] * (qdd_d - qdd) + P["KD"] * (qd_d - qd) + P["KP"] * (q_d - q)
    rdot_nom = float(a @ u_nom) - b
    dt = P["dt"]
    predictive = P["switching"] == 1
    y1 = r - P["y_u"]
    y2 = P["y_l"] - r
    y1dot, y2dot = rdot_nom, -rdot_nom
    if predictive:
        act1 = y1 + dt * y1dot >= 0
        act2 = y2 + dt * y2dot >= 0
    else:
        act1 = y1 >= 0 and y1dot >= 0
        act2 = y2 >= 0 and y2dot >= 0
    act2 = act2 and not act1
    enabled = P["law"] > 0
    act1 = enabled and act1
    act2 = enabled and act2
    singular = False
    u = u_nom
    if act1 or act2:
        if predictive:
            target = -y1 / dt if act1 else -(-y2 / dt)
        else:
            target = -P["gamma"] * max(y1, 0.0) if act1 else P["gamma"] * max(y2, 0.0)
        c = b + target
        law = P["law"]
        d = P["w"] * P["w"] if law == 3 else np.ones(n)
        u0 = np.zeros(n) if law == 1 else u_nom
        ada = float(a @ (d * a))
        singular = ada < P["sing_tol"]
        if not singular:
            lam = (c - float(a @ u0)) / ada
            u = u0 + d * a * lam
    mode = 0 if singular else (1 if act1 else (-1 if act2 else 0))
    rdot = float(a @ u) - b
    return u, u_nom, mode, int(singular), rdot


class ReferenceClosedLoop:
    """The plant and RK4 step shared by the reference implementations; a
    subclass provides ``n``, ``K``, ``layout``, ``forward_dynamics`` and ``controller``."""

    n: int
    K: np.ndarray
    layout: Sequence[tuple[str, int]]

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def controller(self, xp: np.ndarray, des: np.ndarray, P: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def rhs(self, xp: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Plant right-hand side ``(q', q'', v - K tau)``."""
        n = self.n
        q, qd, tau = xp[:n], xp[n:2 * n], xp[2 * n:]
        return np.concatenate([qd, self.forward_dynamics(q, qd, tau), v - self.K * tau])

    def step(self, xp: np.ndarray, des: np.ndarray, p: Any) -> tuple[np.ndarray, np.ndarray]:
        """``closed_loop(xp, des, p) -> (xp_next, log)``: controller, then one RK4
        step of length ``p.dt`` with v held. ``p`` is the packed vector or the
        dict of :func:`split_params`."""
        P = p if isinstance(p, Mapping) else split_params(np.asarray(p, dtype=float), self.layout)
        v, log = self.controller(xp, des, P)
        h = P["dt"]
        k1 = self.rhs(xp, v)
        k2 = self.rhs(xp + h / 2 * k1, v)
        k3 = self.rhs(xp + h / 2 * k2, v)
        k4 = self.rhs(xp + h * k3, v)
        return xp + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), log


class NumpyClosedLoop(ReferenceClosedLoop):
    """The closed-loop step ``step(xp, des, p) -> (xp_next, log)`` in NumPy.

    Args:
        description: the robot description dict (``Build.description``).
        param_layout: the build's parameter layout.
    """

    def __init__(self, description: Mapping[str, Any], param_layout: Sequence[tuple[str, int]]) -> None:
        links = list(description["links"])
        self.g = float(description.get("gravity", 9.81))
        names = [lk["name"] for lk in links]
        self.nl = len(links)
        self.n = self.nl - 1
        self.parent = [-1] + [names.index(lk["parent"]) for lk in links[1:]]
        self.origin = [(0.0, 0.0)] + [tuple(map(float, lk["joint"]["origin"])) for lk in links[1:]]
        self.pitch = [0.0] + [float(lk["joint"].get("pitch", 0.0)) for lk in links[1:]]
        self.axis = [1.0] + [(-1.0 if str(lk["joint"].get("axis", "y")).startswith("-") else 1.0)
                             for lk in links[1:]]
        self.mass = [float(lk["mass"]) for lk in links]
        self.com = [tuple(map(float, lk["com"])) for lk in links]
        self.inertia = [float(lk.get("inertia", 0.0)) for lk in links]
        self.children = [[j for j in range(self.nl) if self.parent[j] == i] for i in range(self.nl)]
        self.K = np.array([float(lk["joint"].get("K", 100.0)) for lk in links[1:]])
        self.layout = list(param_layout)
        self.points: list[tuple[int, tuple[float, float]]] = []
        for i, lk in enumerate(links):
            for _nm, pt in (lk.get("points") or {}).items():
                self.points.append((i, (float(pt[0]), float(pt[1]))))
        n = self.n
        self._eye = np.eye(n)
        # batch columns of the mass/bias call: (q, q', 0, g) then (q, 0, e_j, 0)
        self._qdd_batch = np.concatenate([np.zeros((n, 1)), np.eye(n)], axis=1)
        self._g_batch = np.r_[self.g, np.zeros(n)]

    # ------------------------------------------------------------ dynamics
    def rnea(self, q: Any, qd: Any, qdd: Any, g: Any) -> tuple[list, list, list]:
        """Batched planar RNEA. ``q, qd, qdd`` are (n, B) (or broadcastable, e.g.
        (n, 1)), ``g`` (B,) the gravity of each column. Returns ``(tau_rows,
        wrench_rows)``: lists of n and 3 arrays of shape (B,): joint torques and
        the ground wrench ``(n_y, f_x, f_z)`` about the world origin."""
        nl = self.nl
        th = [0.0] * nl
        ox = [0.0] * nl
        oz = [0.0] * nl
        w = [0.0] * nl
        al = [0.0] * nl
        ax = [0.0] * nl
        az = [0.0] * nl
        Fx = [None] * nl
        Fz = [None] * nl
        N = [None] * nl
        dxs = [0.0] * nl
        dzs = [0.0] * nl
        acx = [0.0] * nl
        acz = [0.0] * nl
        for i in range(nl):
            cx, cz = self.com[i]
            if i == 0:
                t_i, w_i, al_i, ox_i, oz_i, ax_i, az_i = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
                dx, dz = cx, cz
            else:
                p = self.parent[i]
                k = i - 1
                s = self.axis[i]
                jx, jz = self.origin[i]
                cp, sp = np.cos(th[p]), np.sin(th[p])
                rx = cp * jx + sp * jz
                rz = -sp * jx + cp * jz
                ox_i = ox[p] + rx
                oz_i = oz[p] + rz
                wp2 = w[p] * w[p]
                ax_i = ax[p] + al[p] * rz - wp2 * rx
                az_i = az[p] - al[p] * rx - wp2 * rz
                t_i = th[p] + self.pitch[i] + s * q[k]
                w_i = w[p] + s * qd[k]
                al_i = al[p] + s * qdd[k]
                c, sn = np.cos(t_i), np.sin(t_i)
                dx = c * cx + sn * cz
                dz = -sn * cx + c * cz
            w2 = w_i * w_i
            th[i], ox[i], oz[i], w[i], al[i], ax[i], az[i] = t_i, ox_i, oz_i, w_i, al_i, ax_i, az_i
            dxs[i], dzs[i] = dx, dz
            acx[i] = ax_i + al_i * dz - w2 * dx
            acz[i] = az_i - al_i * dx - w2 * dz
        for i in reversed(range(nl)):
            m = self.mass[i]
            fx = m * acx[i]
            fz = m * (acz[i] + g)
            Ni = self.inertia[i] * al[i] + (dzs[i] * fx - dxs[i] * fz)
            for j in self.children[i]:
                fx = fx + Fx[j]
                fz = fz + Fz[j]
                rx, rz = ox[j] - ox[i], oz[j] - oz[i]
                Ni = Ni + N[j] + (rz * Fx[j] - rx * Fz[j])
            Fx[i], Fz[i], N[i] = fx, fz, Ni
        tau = [self.axis[i] * N[i] for i in range(1, nl)]
        return tau, [N[0], Fx[0], Fz[0]]

    def mass_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(M, n, WL)``: mass matrix, bias ``n(q, q')`` and the ``q''``-linear
        part of the ground wrench (3 x n), from one batched RNEA call."""
        n = self.n
        qb = q[:, None]
        qdb = np.zeros((n, n + 1))
        qdb[:, 0] = qd
        tau, wr = self.rnea(qb, qdb, self._qdd_batch, self._g_batch)
        T = np.array(tau).reshape(n, n + 1)
        W = np.array(wr)
        M = T[:, 1:]
        return 0.5 * (M + M.T), T[:, 0], W[:, 1:]

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``q'' = M^-1 (tau - n(q, q'))``."""
        M, nb, _ = self.mass_bias(q, qd)
        return np.linalg.solve(M, tau - nb)

    # ---------------------------------------------------------- controller
    def controller(self, xp: np.ndarray, des: np.ndarray, P: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """One controller step: ``(v, log)`` with the build's log layout."""
        n = self.n
        q, qd, tau_in = xp[:n], xp[n:2 * n], xp[2 * n:]
        M, nb, WL = self.mass_bias(q, qd)
        qdd = np.linalg.solve(M, tau_in - nb)
        h = _H
        tc, wc = self.rnea((q + 1j * h * qd)[:, None], (qd + 1j * h * qdd)[:, None], qdd[:, None],
                           np.array([self.g]))
        tauc = np.array(tc).ravel()
        ny, fx, fz = (complex(x[0]) for x in wc)
        rc = -ny / fz
        r = rc.real
        b = -rc.imag / h
        fzr, nyr = fz.real, ny.real
        a = -(WL[0] * fzr - nyr * WL[2]) / (fzr * fzr)
        u, u_nom, mode, singular, rdot = control_law(r, a, b, q, qd, qdd, des, P)
        tau = tauc.real
        v = tauc.imag / h + M @ u + self.K * tau
        log = np.concatenate([[r, rdot, mode, singular, fzr], qdd, u, u_nom, v, [fx.real], qp_log_tail(mode)])
        return v, log

    # ------------------------------------------------------------- impulse
    def point_positions(self, q: Any) -> tuple[list, list]:
        """World (x, z) of the named points (description order) for q (n,) or (n, B)."""
        nl = self.nl
        th = [0.0] * nl
        ox = [0.0] * nl
        oz = [0.0] * nl
        for i in range(1, nl):
            p = self.parent[i]
            jx, jz = self.origin[i]
            cp, sp = np.cos(th[p]), np.sin(th[p])
            ox[i] = ox[p] + cp * jx + sp * jz
            oz[i] = oz[p] - sp * jx + cp * jz
            th[i] = th[p] + self.pitch[i] + self.axis[i] * q[i - 1]
        xs, zs = [], []
        for i, (px, pz) in self.points:
            c, s = np.cos(th[i]), np.sin(th[i])
            xs.append(ox[i] + c * px + s * pz)
            zs.append(oz[i] - s * px + c * pz)
        return xs, zs

    def impulse(self, q: np.ndarray, qd: np.ndarray, F: np.ndarray) -> np.ndarray:
        """``q'+ = q' + M^-1 sum_p J_p^T F_p``; ``F`` (2, P) in N s at the named points."""
        n = self.n
        qc = q[:, None] + 1j * _H * self._eye  # column j perturbs q_j
        xs, zs = self.point_positions(qc)
        gen = np.zeros(n)
        for k in range(F.shape[1]):
            if F[0, k] or F[1, k]:
                gen += (F[0, k] * np.imag(xs[k]) + F[1, k] * np.imag(zs[k])) / _H
        M, _, _ = self.mass_bias(q, qd)
        return qd + np.linalg.solve(M, gen)
