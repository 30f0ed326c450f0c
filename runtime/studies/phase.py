"""Phase-plane analysis of the ZMP zero dynamics on a loaded build (paper Sec. V-A).

The zero dynamics for a constant ZMP ``r*`` (m, world x on the ground) is defined
and compiled in :mod:`zmpguard.codegen.zero_dynamics`: ``q'' = zd_accel(q, q', r*)``,
the projection of ``q''_nom = 0`` onto ``{q'' : c1^T q'' + c0 = 0}`` with
``c = n_y + r* f_z`` (for one joint simply ``q'' = -c0 / c1``). This module only
calls compiled functions of a :class:`~zmpguard.runtime.library.Build`:
``zd_accel``, ``zd_jacobian``, ``zd_denominator``, ``zd_com_jacobian``, ``com``,
``points`` and the batched rollouts of ``zd_step`` / ``zd_switched_step``.

What it computes (SI units: rad, rad/s, m, s):

* the *meaningful range*: postures with every named point and joint origin at
  ``z >= 0`` (the robot above the ground), for one joint a union of q intervals;
* equilibria at rest, ``q' = 0`` and static ZMP = CoM x = ``r*``. One joint: all
  roots of ``CoM_x(q) = r*`` in the meaningful range, and the existence condition
  ``r* in [min CoM_x, max CoM_x]`` (the paper's eq. (26) in general form). n joints:
  the posture on the equilibrium manifold reached by least-norm Newton steps from
  a given posture (default ``q = 0``);
* the local type from the eigenvalues of ``d(q', q'')/d(q, q')`` (saddle, centre,
  stable/unstable node or focus; "non-hyperbolic" when zero eigenvalues, e.g. the
  2(n-1) along the equilibrium manifold of an n-joint robot, are present);
* singularities: where ``c1^T c1`` (the zero dynamics' denominator) vanishes;
* the switched system of Fig. 7 and which initial conditions stay bounded;
* portrait data (trajectories, separatrices) for :mod:`zmpguard.runtime.phase_plots`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from zmpguard.runtime.defaults import PHASE_DT, PHASE_GRID, PHASE_HORIZON, PHASE_OMEGA
from zmpguard.runtime.errors import AnalysisError
from zmpguard.runtime.kinds import require_kind

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from zmpguard.runtime.loading.library import Build

__all__ = [
    "CLEARANCE_TOL",
    "Equilibrium",
    "Existence",
    "Singularities",
    "Portrait",
    "SwitchedResult",
    "SliceField",
    "PhaseAnalysis",
    "controller_params",
    "corrective_linearisation",
    "call",
    "rollout",
    "ground_clearance",
    "meaningful_range",
    "primary_interval",
    "com_x_range",
    "classify",
    "linearise",
    "equilibria",
    "equilibrium_near",
    "singularities",
    "portrait",
    "switched_boundedness",
    "slice_field",
    "analyse",
]

log = logging.getLogger(__name__)

#: a posture's point counts as above the ground for z >= -CLEARANCE_TOL (m): a
#: rounding allowance only (the foot's own points lie exactly on z = 0). Not the
#: penetration a simulated run may show (:data:`zmpguard.runtime.simulate.PENETRATION_TOL`).
CLEARANCE_TOL = 1e-9


# --------------------------------------------------------------------------- calls
def call(build: Build, name: str, *args: Any) -> list[np.ndarray]:
    """Call the compiled function ``name`` with float arrays; returns float arrays.

    Scalars are passed as length-1 arrays. The loader returns a bare array for a
    single output and a tuple otherwise; this always returns a list. Outputs keep
    the loader's shapes; callers reshape in CasADi's column-major order.
    """
    arrays = [np.ascontiguousarray(np.atleast_1d(np.asarray(a, dtype=float))) for a in args]
    res = build.function(name)(*arrays)
    res = res if isinstance(res, (tuple, list)) else (res,)
    return [np.asarray(o, dtype=float) for o in res]


def _matrix(a: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """A CasADi output as a (rows x cols) matrix (flat buffers are column-major)."""
    if a.shape == (rows, cols):
        return a
    return np.reshape(a, (rows, cols), order="F")


def rollout(
    build: Build, name: str, x0: np.ndarray, p: Sequence[float], n_steps: int, stride: int = 1,
    n_threads: int = 2,
) -> np.ndarray:
    """Batched integration of the step function ``name`` through ``build.rollout``.

    ``x0`` is (nx x B); returns (nx, n_steps // stride + 1, B) with the initial
    states at index 0 and sample k at time ``k * stride * dt``. (A loader that does
    not return the initial state gets it prepended here.)
    """
    x0 = np.asfortranarray(np.atleast_2d(np.asarray(x0, dtype=float)))
    X = np.asarray(build.rollout(name, x0, np.asarray(p, dtype=float), int(n_steps),
                                 stride=int(stride), n_threads=n_threads))
    if X.ndim != 3 or X.shape[0] != x0.shape[0] or X.shape[2] != x0.shape[1]:
        raise AnalysisError(f"rollout {name!r} returned shape {X.shape}, expected "
                            f"({x0.shape[0]}, n_saved, {x0.shape[1]}); rebuild the library")
    if X.shape[1] == n_steps // stride:
        X = np.concatenate([x0[:, None, :], X], axis=1)
    return X


def _need_one_joint(build: Build, what: str) -> None:
    if build.n != 1:
        raise AnalysisError(f"{what} is defined for single-joint robots (this one has {build.n} joints); "
                            "use equilibrium_near and slice_field for n > 1")


# ----------------------------------------------------------------- ground and CoM
def ground_clearance(build: Build, q: Sequence[float]) -> float:
    """Lowest z (m) of all named points and joint origins at posture ``q``."""
    (pts,) = call(build, "points", q)
    P = len(build.point_names)
    return float(np.min(_matrix(pts, 2, P)[1])) if P else 0.0


def _com_x(build: Build, q: Sequence[float]) -> float:
    (c,) = call(build, "com", q)
    return float(np.ravel(c)[0])


def _q_bounds(build: Build) -> tuple[float, float]:
    """Joint limits of a 1-joint robot from its description (rad)."""
    lo, hi = build.limits[0]
    return float(lo), float(hi)


def meaningful_range(build: Build, n_grid: int = 4001) -> list[tuple[float, float]]:
    """Intervals of q (rad, within the joint limits) where the robot is above the ground.

    One joint only. Found on a grid of ``n_grid`` points over the joint limits;
    each interval end is refined by root finding on :func:`ground_clearance`.
    """
    _need_one_joint(build, "meaningful_range")
    lo, hi = _q_bounds(build)
    qs = np.linspace(lo, hi, n_grid)
    h = np.array([ground_clearance(build, [q]) + CLEARANCE_TOL for q in qs])
    ok = h >= 0
    out: list[tuple[float, float]] = []
    f = lambda q: ground_clearance(build, [q]) + CLEARANCE_TOL  # noqa: E731
    k = 0
    while k < n_grid:
        if not ok[k]:
            k += 1
            continue
        start = k
        while k + 1 < n_grid and ok[k + 1]:
            k += 1
        a = qs[start] if start == 0 else brentq(f, qs[start - 1], qs[start], xtol=1e-14)
        b = qs[k] if k == n_grid - 1 else brentq(f, qs[k], qs[k + 1], xtol=1e-14)
        out.append((float(a), float(b)))
        k += 1
    return out


def primary_interval(intervals: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """The interval containing q = 0, else the widest one (rad)."""
    if not intervals:
        raise AnalysisError("no posture within the joint limits keeps the robot above the ground (z >= 0)")
    for a, b in intervals:
        if a <= 0.0 <= b:
            return a, b
    return max(intervals, key=lambda ab: ab[1] - ab[0])


def com_x_range(build: Build, interval: tuple[float, float], n_grid: int = 2001) -> tuple[float, float]:
    """``(min, max)`` of CoM x (m) over a q interval of a 1-joint robot."""
    qs = np.linspace(interval[0], interval[1], n_grid)
    cx = np.array([_com_x(build, [q]) for q in qs])
    ext = []
    for sign in (1.0, -1.0):
        k = int(np.argmin(sign * cx))
        a, b = qs[max(k - 1, 0)], qs[min(k + 1, n_grid - 1)]
        best = sign * cx[k]
        if b > a:
            res = minimize_scalar(lambda q: sign * _com_x(build, [q]), bounds=(a, b), method="bounded",
                                  options={"xatol": 1e-12})
            best = min(best, float(res.fun))
        ext.append(sign * best)
    return float(ext[0]), float(ext[1])


# ------------------------------------------------------------- equilibria and type
def classify(eigenvalues: Sequence[complex], rtol: float = 1e-7) -> str:
    """Type of an equilibrium from the eigenvalues of its linearisation.

    Hyperbolic 2-D cases: ``saddle`` (real, opposite signs), ``stable node`` /
    ``unstable node`` (real, same sign), ``stable focus`` / ``unstable focus``
    (complex pair), ``centre`` (purely imaginary). Zero eigenvalues (|lambda| below
    ``rtol`` times the largest) are set aside and the type of the rest is prefixed
    with ``non-hyperbolic``; all zero gives ``degenerate``.
    """
    lam = np.asarray(eigenvalues, dtype=complex)
    scale = max(1.0, float(np.max(np.abs(lam)))) if lam.size else 1.0
    tol = rtol * scale
    zero = np.abs(lam) <= tol
    rest = lam[~zero]
    if rest.size == 0:
        return "degenerate"
    pos = np.sum(rest.real > tol)
    neg = np.sum(rest.real < -tol)
    cplx = np.any(np.abs(rest.imag) > tol)
    if pos and neg:
        kind = "saddle"
    elif pos == 0 and neg == 0:
        kind = "centre"
    elif neg:
        kind = "stable focus" if cplx else "stable node"
    else:
        kind = "unstable focus" if cplx else "unstable node"
    if pos + neg and (pos + neg) < rest.size:
        kind = f"{kind} with centre directions"
    return f"non-hyperbolic {kind}" if np.any(zero) else kind


def linearise(build: Build, q: Sequence[float], qd: Sequence[float], rstar: float) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (2n, complex, 1/s) and eigenvectors (columns, over (q, q')) of
    ``d(q', q'')/d(q, q')`` of the zero dynamics at ``(q, q')`` (compiled ``zd_jacobian``)."""
    n = build.n
    (J,) = call(build, "zd_jacobian", q, qd, rstar)
    J = _matrix(J, 2 * n, 2 * n)
    lam, vec = np.linalg.eig(J)
    order = np.lexsort((lam.imag, -lam.real))  # most unstable first, reproducibly
    return lam[order], vec[:, order]


@dataclass
class Equilibrium:
    """An equilibrium ``(q*, q' = 0)`` of the zero dynamics for ZMP ``rstar``.

    ``eigenvalues`` (1/s) and ``eigenvectors`` (columns over (q, q')) of the
    linearisation; ``com_x`` the CoM x at q* (m); ``denominator`` is ``c1^T c1``
    there; ``above_ground`` / ``within_limits`` say whether q* is physical.
    """

    q: np.ndarray
    qd: np.ndarray
    rstar: float
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    type: str
    com_x: float
    denominator: float
    above_ground: bool = True
    within_limits: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: eigenvalues as ``[re, im]`` pairs, eigenvectors as ``[[re, im], ...]`` columns."""
        return {
            "q": self.q.tolist(), "qd": self.qd.tolist(), "rstar": self.rstar,
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "eigenvectors": [[[float(z.real), float(z.imag)] for z in col] for col in self.eigenvectors.T],
            "type": self.type, "com_x": self.com_x, "denominator": self.denominator,
            "above_ground": self.above_ground, "within_limits": self.within_limits,
        }


@dataclass
class Existence:
    """Whether equilibria exist for ``rstar`` and the condition that decides it."""

    exists: bool
    condition: str
    rstar: float
    com_x_range: tuple[float, float] | None = None
    q_range: tuple[float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"exists": self.exists, "condition": self.condition, "rstar": self.rstar,
                "com_x_range": list(self.com_x_range) if self.com_x_range else None,
                "q_range": list(self.q_range) if self.q_range else None}


def _equilibrium_at(build: Build, q: np.ndarray, rstar: float) -> Equilibrium:
    n = build.n
    qd = np.zeros(n)
    lam, vec = linearise(build, q, qd, rstar)
    _, c1sq = call(build, "zd_denominator", q, rstar)
    lims = build.limits
    within = all(lo - 1e-12 <= qi <= hi + 1e-12 for qi, (lo, hi) in zip(q, lims))
    return Equilibrium(q=np.asarray(q, float), qd=qd, rstar=float(rstar), eigenvalues=lam, eigenvectors=vec,
                       type=classify(lam), com_x=_com_x(build, q), denominator=float(np.ravel(c1sq)[0]),
                       above_ground=ground_clearance(build, q) >= -CLEARANCE_TOL, within_limits=within)


def equilibria(build: Build, rstar: float, n_grid: int = 4001) -> tuple[list[Equilibrium], Existence]:
    """All equilibria of a 1-joint robot's zero dynamics for ZMP ``rstar`` (m).

    Solves ``CoM_x(q) = r*`` (static ZMP = CoM x) for every root in the primary
    meaningful interval (:func:`primary_interval`): sign changes on a grid, refined
    by Brent's method to 1e-14 rad. Existence: ``r*`` within the CoM's x-range over
    that interval.
    """
    require_kind(build, "phase", getattr(build, "robot", None))
    _need_one_joint(build, "equilibria")
    a, b = primary_interval(meaningful_range(build))
    lo, hi = com_x_range(build, (a, b))
    cond = (f"r* = {rstar:.6g} m must lie in the CoM's reachable x-range [{lo:.6g}, {hi:.6g}] m over the "
            f"meaningful range q in [{a:.6g}, {b:.6g}] rad (robot above the ground); paper eq. (26) in general form")
    g = lambda q: _com_x(build, [q]) - rstar  # noqa: E731
    qs = np.linspace(a, b, n_grid)
    gv = np.array([g(q) for q in qs])
    roots: list[float] = []
    for k in range(n_grid - 1):
        if gv[k] == 0.0:
            roots.append(float(qs[k]))
        elif gv[k] * gv[k + 1] < 0:
            roots.append(float(brentq(g, qs[k], qs[k + 1], xtol=1e-14, rtol=1e-15)))
    if gv[-1] == 0.0:
        roots.append(float(qs[-1]))
    if not roots:
        # A tangency (r* at the edge of the CoM range) has no sign change.
        k = int(np.argmin(np.abs(gv)))
        res = minimize_scalar(lambda q: abs(g(q)), bounds=(qs[max(k - 1, 0)], qs[min(k + 1, n_grid - 1)]),
                              method="bounded", options={"xatol": 1e-13})
        if res.fun < 1e-12:
            roots.append(float(res.x))
    eqs = [_equilibrium_at(build, np.array([q]), rstar) for q in roots]
    exists = bool(eqs)
    log.info("r* = %g m: %d equilibria %s", rstar, len(eqs), [round(e.q[0], 6) for e in eqs])
    return eqs, Existence(exists=exists, condition=cond, rstar=float(rstar), com_x_range=(lo, hi), q_range=(a, b))


def equilibrium_near(
    build: Build, rstar: float, posture: Sequence[float] | None = None, tol: float = 1e-12, max_iter: int = 100,
) -> tuple[Equilibrium, Existence]:
    """The equilibrium posture for ZMP ``rstar`` (m) nearest a given posture (any n).

    The rest postures with CoM_x = r* form an (n-1)-manifold; least-norm Newton
    (Gauss-Newton) steps ``q <- q - J^T (CoM_x(q) - r*) / (J J^T)``, ``J = dCoM_x/dq``
    (compiled ``zd_com_jacobian``), from ``posture`` (default 0) converge to a point
    on it close to the start (exactly the nearest to first order). Raises
    :class:`AnalysisError` if Newton does not reach ``|CoM_x - r*| <= tol``.
    """
    n = build.n
    q = np.zeros(n) if posture is None else np.asarray(posture, dtype=float).copy()
    if q.shape != (n,):
        raise AnalysisError(f"posture has {q.size} values, the robot has {n} joints ({', '.join(build.joint_names)})")
    q0 = q.copy()
    err = _com_x(build, q) - rstar
    for _ in range(max_iter):
        if abs(err) <= tol:
            break
        (J,) = call(build, "zd_com_jacobian", q)
        jx = _matrix(J, 2, n)[0]
        jj = float(jx @ jx)
        if jj < 1e-16:
            raise AnalysisError("the CoM x does not move with the joints at this posture (dCoM_x/dq = 0); "
                                "start from another posture")
        q = q - jx * (err / jj)
        err = _com_x(build, q) - rstar
    if abs(err) > tol:
        raise AnalysisError(f"no rest posture with CoM x = {rstar:.6g} m found from the given posture "
                            f"(residual {err:.3g} m); r* may be outside the CoM's reach")
    eq = _equilibrium_at(build, q, rstar)
    cond = (f"least-norm Newton from the posture reached CoM_x = r* = {rstar:.6g} m "
            f"(|dq| = {np.linalg.norm(q - q0):.4g} rad; above ground: {eq.above_ground}, "
            f"within limits: {eq.within_limits})")
    return eq, Existence(exists=True, condition=cond, rstar=float(rstar))


# ------------------------------------------------------------------ singularities
@dataclass
class Singularities:
    """Where the zero dynamics' denominator ``c1^T c1`` vanishes.

    For one joint the singular set in the (q, q') plane is the vertical lines
    ``q = q_i`` (c1 does not depend on q'): ``q_in_range`` inside the meaningful
    range, ``q_all`` over the scanned q interval ``scanned``. ``min_abs_c1`` is the
    smallest ``|c1|`` met in the meaningful range.
    """

    rstar: float
    q_in_range: list[float]
    q_all: list[float]
    scanned: tuple[float, float]
    min_abs_c1: float
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"rstar": self.rstar, "q_in_range": self.q_in_range, "q_all": self.q_all,
                "scanned": list(self.scanned), "min_abs_c1": self.min_abs_c1, "note": self.note}


def _c1(build: Build, q: float, rstar: float) -> float:
    c1, _ = call(build, "zd_denominator", [q], rstar)
    return float(np.ravel(c1)[0])


def singularities(
    build: Build, rstar: float, scan: tuple[float, float] | None = None, n_grid: int = 4001, rtol: float = 1e-9,
) -> Singularities:
    """Zeros of the 1-joint denominator ``c1(q; r*)`` over ``scan`` (default: joint limits)."""
    _need_one_joint(build, "singularities")
    a, b = primary_interval(meaningful_range(build))
    scan = scan or _q_bounds(build)
    qs = np.linspace(scan[0], scan[1], n_grid)
    cv = np.array([_c1(build, q, rstar) for q in qs])
    scale = float(np.max(np.abs(cv))) or 1.0
    zs: list[float] = []
    for k in range(n_grid - 1):
        if cv[k] == 0.0:
            zs.append(float(qs[k]))
        elif cv[k] * cv[k + 1] < 0:
            zs.append(float(brentq(lambda q: _c1(build, q, rstar), qs[k], qs[k + 1], xtol=1e-14)))
    # A double zero (tangency) has no sign change: look for near-zero local minima of |c1|.
    absc = np.abs(cv)
    for k in range(1, n_grid - 1):
        if absc[k] <= absc[k - 1] and absc[k] <= absc[k + 1] and absc[k] < 1e-6 * scale:
            res = minimize_scalar(lambda q: abs(_c1(build, q, rstar)), bounds=(qs[k - 1], qs[k + 1]),
                                  method="bounded", options={"xatol": 1e-13})
            if res.fun < rtol * scale and not any(abs(res.x - z) < 1e-6 for z in zs):
                zs.append(float(res.x))
    zs.sort()
    inside = [z for z in zs if a <= z <= b]
    in_mask = (qs >= a) & (qs <= b)
    min_c1 = float(np.min(absc[in_mask])) if np.any(in_mask) else float("nan")
    note = ("no singularity in the meaningful range" if not inside
            else f"{len(inside)} singular posture(s) in the meaningful range")
    return Singularities(rstar=float(rstar), q_in_range=inside, q_all=zs, scanned=(float(scan[0]), float(scan[1])),
                         min_abs_c1=min_c1, note=note)


# ------------------------------------------------------------------------ portraits
@dataclass
class Portrait:
    """Trajectories of the 1-joint zero dynamics for one constant ZMP (Fig. 6).

    ``x0`` (2 x B) grid initial conditions, ``traj`` (2, n_saved, B) states at
    times ``t`` (s); samples after a trajectory first leaves ``box`` are NaN.
    ``separatrices``: (2, m) arrays from each saddle along its unstable (forward)
    and stable (backward in time) eigenvectors. ``box`` = ((q_lo, q_hi), (qd_lo,
    qd_hi)); ``q_range`` the meaningful range (the rest is shaded).
    """

    rstar: float
    x0: np.ndarray
    t: np.ndarray
    traj: np.ndarray
    separatrices: list[np.ndarray]
    equilibria: list[Equilibrium]
    singular_q: list[float]
    q_range: tuple[float, float]
    box: tuple[tuple[float, float], tuple[float, float]]


def _clip_to_box(X: np.ndarray, box: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
    """NaN every sample of (2, m, B) from the first one outside ``box`` (so lines stop at the frame)."""
    (ql, qh), (dl, dh) = box
    inside = (X[0] >= ql) & (X[0] <= qh) & (X[1] >= dl) & (X[1] <= dh) & np.isfinite(X).all(axis=0)
    gone = np.cumsum(~inside, axis=0) > 0
    # Keep the first outside sample so each line reaches the frame edge.
    gone[1:] &= gone[:-1]
    out = X.copy()
    out[:, gone] = np.nan
    return out


def _default_box(build: Build, eqs: Sequence[Equilibrium], q_range: tuple[float, float],
                 margin: float = 0.35) -> tuple[tuple[float, float], tuple[float, float]]:
    a, b = q_range
    w = b - a
    lo, hi = _q_bounds(build)
    ql, qh = max(lo, a - margin * w), min(hi, b + margin * w)
    rates = [abs(z.real) for e in eqs for z in e.eigenvalues] or [math.sqrt(9.81 / max(w, 1e-3))]
    vd = max(1.0, 0.5 * max(rates) * w)
    return (ql, qh), (-vd, vd)


def portrait(
    build: Build, rstar: float, grid: int = 11, horizon: float = 2.0, dt: float = 1e-3,
    box: tuple[tuple[float, float], tuple[float, float]] | None = None, stride: int = 10,
) -> Portrait:
    """Phase portrait data of the 1-joint zero dynamics with the ZMP held at ``rstar`` (m).

    ``grid x grid`` initial conditions evenly over ``box`` (default: the meaningful
    range widened by 35 % each side, |q'| up to half the fastest eigenvalue times
    the range width), integrated for ``horizon`` s by the compiled RK4 ``zd_step``
    with step ``dt`` (s), saved every ``stride`` steps.
    """
    require_kind(build, "phase", getattr(build, "robot", None))
    check_phase_inputs(rstar, grid, horizon, dt)
    _need_one_joint(build, "portrait")
    eqs, _ = equilibria(build, rstar)
    q_range = primary_interval(meaningful_range(build))
    box = box or _default_box(build, eqs, q_range)
    (ql, qh), (dl, dh) = box
    Q, D = np.meshgrid(np.linspace(ql, qh, grid), np.linspace(dl, dh, grid))
    x0 = np.vstack([Q.ravel(), D.ravel()])
    n_steps = max(1, int(round(horizon / dt)))
    X = rollout(build, "zd_step", x0, [rstar, dt], n_steps, stride)
    t = np.arange(X.shape[1]) * stride * dt
    seps: list[np.ndarray] = []
    for e in eqs:
        if "saddle" not in e.type:
            continue
        for k, lam in enumerate(e.eigenvalues):
            if abs(lam.imag) > 1e-9 or abs(lam.real) < 1e-9:
                continue
            v = np.real(e.eigenvectors[:, k])
            v = v / np.linalg.norm(v)
            h = dt if lam.real > 0 else -dt  # unstable: forward; stable: backward in time
            starts = np.column_stack([np.r_[e.q, e.qd] + s * 1e-4 * v for s in (1.0, -1.0)])
            S = _clip_to_box(rollout(build, "zd_step", starts, [rstar, h], n_steps, stride), box)
            seps.extend(S[:, :, j] for j in range(S.shape[2]))
    sing = singularities(build, rstar, scan=(ql, qh))
    return Portrait(rstar=float(rstar), x0=x0, t=t, traj=_clip_to_box(X, box), separatrices=seps,
                    equilibria=eqs, singular_q=sing.q_all, q_range=q_range, box=box)


@dataclass
class SwitchedResult:
    """Boundedness of the switched zero dynamics (Fig. 7) over a grid.

    ZMP at ``r_left`` (m) while ``q < q_switch`` (rad), at ``r_right`` otherwise.
    ``x0`` (2 x B) grid initial conditions over ``box``; ``bounded`` (B,) True when
    over ``horizon`` s q stays in the meaningful range ``q_range``, |q'| <= ``qd_cap``
    (rad/s), the state stays finite and no singular q is crossed. ``traj`` (2,
    n_saved, B) sampled states at times ``t``.
    """

    r_left: float
    r_right: float
    q_switch: float
    x0: np.ndarray
    bounded: np.ndarray
    box: tuple[tuple[float, float], tuple[float, float]]
    q_range: tuple[float, float]
    qd_cap: float
    horizon: float
    dt: float
    t: np.ndarray
    traj: np.ndarray
    grid: int

    @property
    def fraction(self) -> float:
        """Fraction of the grid that stays bounded."""
        return float(np.mean(self.bounded)) if self.bounded.size else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no trajectories)."""
        return {"r_left": self.r_left, "r_right": self.r_right, "q_switch": self.q_switch,
                "bounded_fraction": self.fraction, "n_bounded": int(np.sum(self.bounded)),
                "n_initial": int(self.bounded.size), "grid": self.grid,
                "box": [list(self.box[0]), list(self.box[1])], "q_range": list(self.q_range),
                "qd_cap": self.qd_cap, "horizon": self.horizon, "dt": self.dt}


def switched_boundedness(
    build: Build, r_left: float, r_right: float, q_switch: float = 0.0, grid: int = PHASE_GRID,
    horizon: float = PHASE_HORIZON, dt: float = PHASE_DT, box: tuple[tuple[float, float], tuple[float, float]] | None = None,
    qd_cap: float = 20.0, stride: int = 5,
) -> SwitchedResult:
    """Which initial conditions of a ``grid x grid`` box stay bounded in the switched system.

    Default box: q within ``q_switch`` +- 1.25 times the farthest equilibrium of
    the two modes from the switching surface (a quarter of the meaningful range
    when neither mode has one), |q'| up to the fastest mode eigenvalue times that
    half-width. Bounded is judged on samples every ``stride`` RK4 steps and at the end.
    """
    require_kind(build, "phase", getattr(build, "robot", None))
    _need_one_joint(build, "switched_boundedness")
    q_range = primary_interval(meaningful_range(build))
    if box is None:
        eqs = equilibria(build, r_left)[0] + equilibria(build, r_right)[0]
        w = 1.25 * max([abs(e.q[0] - q_switch) for e in eqs] or [0.25 * (q_range[1] - q_range[0])])
        rate = max([abs(z.real) for e in eqs for z in e.eigenvalues] or [1.0])
        box = ((q_switch - w, q_switch + w), (-rate * w, rate * w))
    (ql, qh), (dl, dh) = box
    Q, D = np.meshgrid(np.linspace(ql, qh, grid), np.linspace(dl, dh, grid))
    x0 = np.vstack([Q.ravel(), D.ravel()])
    n_steps = max(1, int(round(horizon / dt)))
    X = rollout(build, "zd_switched_step", x0, [r_left, r_right, q_switch, dt], n_steps, stride)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(X).all(axis=(0, 1))
        ok &= np.all((X[0] >= q_range[0]) & (X[0] <= q_range[1]), axis=0)
        ok &= np.all(np.abs(X[1]) <= qd_cap, axis=0)
        for r in {r_left, r_right}:
            for qs in singularities(build, r, scan=q_range).q_in_range:
                crossed = (np.nanmin(X[0], axis=0) <= qs) & (np.nanmax(X[0], axis=0) >= qs)
                ok &= ~crossed
    t = np.arange(X.shape[1]) * stride * dt
    res = SwitchedResult(r_left=float(r_left), r_right=float(r_right), q_switch=float(q_switch), x0=x0,
                         bounded=ok, box=box, q_range=q_range, qd_cap=float(qd_cap), horizon=float(horizon),
                         dt=float(dt), t=t, traj=X, grid=int(grid))
    log.info("switched (%g | %g at q = %g): %.1f %% of %d bounded", r_left, r_right, q_switch,
             100 * res.fraction, ok.size)
    return res


@dataclass
class SliceField:
    """The zero-dynamics vector field on a 2-D slice of the 2n-D state (n > 1).

    State coordinates ``coords`` (indices into (q, q'), e.g. (0, n) for the first
    joint's (q, q')) vary over ``axes``; all other coordinates are held at the
    equilibrium. ``U, V`` (grid x grid) are the rates of the two coordinates,
    ``c1sq`` the denominator ``c1^T c1`` on the grid.
    """

    equilibrium: Equilibrium
    coords: tuple[int, int]
    labels: tuple[str, str]
    axes: tuple[np.ndarray, np.ndarray]
    U: np.ndarray
    V: np.ndarray
    c1sq: np.ndarray


def slice_field(
    build: Build, eq: Equilibrium, coords: tuple[int, int] | None = None, grid: int = 25,
    span: tuple[float, float] = (0.3, 1.5),
) -> SliceField:
    """The vector field ``(x_i', x_j')`` on a slice through ``eq`` (any n).

    ``span`` = half-widths for a q coordinate (rad) and a q' coordinate (rad/s).
    """
    n = build.n
    coords = coords or (0, n)
    names = [f"q[{nm}]" for nm in build.joint_names] + [f"qd[{nm}]" for nm in build.joint_names]
    x_eq = np.r_[eq.q, eq.qd]
    axes = tuple(np.linspace(x_eq[c] - span[c >= n], x_eq[c] + span[c >= n], grid) for c in coords)
    U = np.empty((grid, grid))
    V = np.empty((grid, grid))
    C = np.empty((grid, grid))
    for a, xa in enumerate(axes[1]):
        for b, xb in enumerate(axes[0]):
            x = x_eq.copy()
            x[coords[0]], x[coords[1]] = xb, xa
            (qdd,) = call(build, "zd_accel", x[:n], x[n:], eq.rstar)
            dx = np.r_[x[n:], np.ravel(qdd)]
            U[a, b], V[a, b] = dx[coords[0]], dx[coords[1]]
            C[a, b] = float(np.ravel(call(build, "zd_denominator", x[:n], eq.rstar)[1])[0])
    return SliceField(equilibrium=eq, coords=(int(coords[0]), int(coords[1])),
                      labels=(names[coords[0]], names[coords[1]]), axes=(axes[0], axes[1]), U=U, V=V, c1sq=C)


# ------------------------------------------------------------------------ summary
@dataclass
class PhaseAnalysis:
    """Everything :func:`analyse` found for one robot and ZMP ``rstar`` (m)."""

    robot: str
    rstar: float
    equilibria: list[Equilibrium]
    existence: Existence
    singularities: Singularities | None
    q_range: tuple[float, float] | None
    switched: SwitchedResult | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        out: dict[str, Any] = {
            "robot": self.robot, "rstar": self.rstar,
            "equilibria": [e.to_dict() for e in self.equilibria],
            "existence": self.existence.to_dict(),
            "singularities": self.singularities.to_dict() if self.singularities else None,
            "meaningful_range": list(self.q_range) if self.q_range else None,
        }
        if self.switched is not None:
            out["switched"] = self.switched.to_dict()
            out["bounded_fraction"] = self.switched.fraction
        out.update(self.extra)
        return out


def controller_params(build: Build, omega: float = PHASE_OMEGA, law: str = "nearest",
                      weights: Sequence[float] | None = None) -> np.ndarray:
    """A controller parameter vector for the corrective-mode analysis: jerk-form
    gains with a triple pole at ``-omega`` (1/s), the given law and weights."""
    from zmpguard.runtime.params import LAWS, ControllerParams

    if law not in LAWS or law == "off":
        raise AnalysisError(f"unknown corrective law {law!r}; choose one of {', '.join(k for k in LAWS if k != 'off')}")
    return ControllerParams.with_omega(build.n, omega, w=weights, y_l=build.support[0], y_u=build.support[1],
                                       law=law, dt=1e-3).pack(build.param_layout)


def corrective_linearisation(build: Build, q_eq: Sequence[float], p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (3n, 1/s, most unstable first) and eigenvectors of the invariance
    controller held in corrective mode at the rest posture ``q_eq``, over
    ``x = (q, q', q'')`` (see ``zd_corrective_jacobian``): one 0 for the conserved
    ZMP level, the rest the closed loop on ``r = r*`` with the nominal PD toward q_eq."""
    n = build.n
    q = np.asarray(q_eq, dtype=float)
    (J,) = call(build, "zd_corrective_jacobian", q, np.zeros(n), np.zeros(n), q, np.asarray(p, dtype=float))
    J = _matrix(J, 3 * n, 3 * n)
    lam, vec = np.linalg.eig(J)
    order = np.lexsort((lam.imag, -lam.real))
    return lam[order], vec[:, order]


#: the longest horizon (s) of a phase analysis: the zero dynamics' time constants are 0.1-1 s
MAX_PHASE_HORIZON = 100.0
#: the most integration steps of one analysis (grid x grid initial conditions x horizon / dt):
#: at about 1 us a compiled step, 10^9 steps are some 20 minutes
MAX_PHASE_STEPS = 1_000_000_000


def check_phase_inputs(rstar: Any, grid: Any = PHASE_GRID, horizon: Any = PHASE_HORIZON, dt: Any = PHASE_DT,
                       switch_at: Any = None) -> None:
    """Refuse, before any work, a held ZMP, grid, horizon or step that is not finite or whose
    run would be unbounded (:data:`MAX_PHASE_HORIZON`, :data:`MAX_PHASE_STEPS`); the error
    names the option (``--zmp``, ``--grid``, ``--horizon``, ``--switch-at``)."""
    from zmpguard.runtime.inputs import number

    number(rstar, "--zmp", _analysis_error, lo=-100.0, hi=100.0, unit="m")
    if switch_at is not None:
        number(switch_at, "--switch-at", _analysis_error, lo=-100.0, hi=100.0, unit="rad")
    h = number(horizon, "--horizon", _analysis_error, positive=True, hi=MAX_PHASE_HORIZON, unit="s")
    step = number(dt, "dt", _analysis_error, positive=True, hi=1.0, unit="s")
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or not 1 <= grid <= 10_000:
        raise _analysis_error(f"expected a grid size in [1, 10000], found {grid!r}", "--grid")
    steps = float(grid) ** 2 * h / step
    if steps > MAX_PHASE_STEPS:
        raise _analysis_error(f"{grid} x {grid} initial conditions over {h:g} s at dt = {step:g} s are {steps:.3g} "
                                 f"integration steps; at most {MAX_PHASE_STEPS:.0e} (about 20 min): shorten the "
                                 "horizon or the grid", "--horizon")


def _analysis_error(message: str, field: str | None = None) -> AnalysisError:
    """An :class:`AnalysisError` whose message leads with the option at fault."""
    return AnalysisError(f"{field}: {message}" if field else message)


def analyse(
    build: Build, rstar: float, switch_at: float | None = None, grid: int = PHASE_GRID,
    horizon: float = PHASE_HORIZON, dt: float = PHASE_DT, posture: Sequence[float] | None = None, controller: np.ndarray | None = None,
) -> PhaseAnalysis:
    """Equilibria, their types, existence, singularities and (with ``switch_at``)
    the switched boundedness between the support edges, for ZMP ``rstar`` (m).

    For n > 1 only the equilibrium nearest ``posture`` (least-norm Newton) and the
    denominator there are reported; ``singularities`` is None and the switched
    analysis is not available.

    ``extra["corrective_mode"]`` holds the eigenvalues of the invariance
    controller held in corrective mode at the (first) equilibrium, with the
    parameters ``controller`` (default :func:`controller_params`).
    """
    require_kind(build, "phase", getattr(build, "robot", None))
    check_phase_inputs(rstar, grid, horizon, dt, switch_at)
    p = controller_params(build) if controller is None else np.asarray(controller, dtype=float)
    name = str(build.description.get("name", "robot")) if build.description else "robot"
    if build.n == 1:
        eqs, ex = equilibria(build, rstar)
        sing = singularities(build, rstar)
        q_range = ex.q_range
        sw = None
        if switch_at is not None:
            y_l, y_u = (float(s) for s in build.support)
            sw = switched_boundedness(build, y_l, y_u, switch_at, grid=grid, horizon=horizon, dt=dt)
        return PhaseAnalysis(robot=name, rstar=float(rstar), equilibria=eqs, existence=ex, singularities=sing,
                             q_range=q_range, switched=sw, extra=_corrective_extra(build, eqs, p))
    if switch_at is not None:
        raise AnalysisError("the switched-system analysis (--switch-at) needs a single-joint robot")
    eq, ex = equilibrium_near(build, rstar, posture)
    extra = {"denominator_at_equilibrium": eq.denominator,
             "non_minimum_phase": bool(np.any(eq.eigenvalues.real > 1e-9))}
    extra.update(_corrective_extra(build, [eq], p))
    return PhaseAnalysis(robot=name, rstar=float(rstar), equilibria=[eq], existence=ex, singularities=None,
                         q_range=None, extra=extra)


def _corrective_extra(build: Build, eqs: Sequence[Equilibrium], p: np.ndarray) -> dict[str, Any]:
    if not eqs or "zd_corrective_jacobian" not in (build.manifest.get("interpreted") or {}):
        return {}
    lam, _ = corrective_linearisation(build, eqs[0].q, p)
    from zmpguard.runtime.params import LAWS

    law = {v: k for k, v in LAWS.items()}.get(int(build.unpack("param", p)["law"][0]), "?")
    return {"corrective_mode": {
        "law": law, "q": [float(x) for x in eqs[0].q],
        "eigenvalues": [[float(z.real), float(z.imag)] for z in lam],
        "unstable": int(np.sum(lam.real > 1e-7)),
        "note": "invariance controller held in corrective mode (r' = 0) at the equilibrium, nominal PD toward it; "
                "one eigenvalue 0 is the conserved ZMP level"}}
