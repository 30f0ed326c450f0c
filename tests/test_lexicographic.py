"""The strictly lexicographic relaxation of the priority levels (issue 9).

When the QP is infeasible, level 1's least-squares violation is minimised first, then
level 2's given level 1's optimum, then level 3's, then |z|^2 with every level held
(zmpguard.codegen.control.qp_lexicographic). Checked against an independent reference:
the same sequence of QPs in (z, s) solved by daqp (through qpsolvers), on random
infeasible problems: the solution z and each level's violation to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.codegen.control import qp_lexicographic
from zmpguard.codegen.qp import BIG

qpsolvers = pytest.importorskip("qpsolvers")

#: the phase the tests give the weighted fallback, to tell it from a lexicographic result
FALLBACK = 9.0


def _problem(rng, n, m):
    G = rng.normal(size=(m, n))
    G /= np.linalg.norm(G, axis=1)[:, None]
    hi = rng.normal(size=m) + 0.5
    lo = hi - rng.uniform(0.0, 2.0, size=m)
    lo[rng.random(m) < 0.5] = -BIG
    off = rng.random(m) < 0.2
    hi[off], lo[off] = BIG, -BIG
    return G, hi, lo


def _sides(G, hi, lo, rows):
    """(normal, bound, (row, side)) of the finite sides of the given rows: g^T z <= b."""
    out = []
    for i in rows:
        if hi[i] < BIG / 10:
            out.append((G[i], hi[i], (i, 0)))
        if lo[i] > -BIG / 10:
            out.append((-G[i], -lo[i], (i, 1)))
    return out


def _reference(G, hi, lo, levels):
    """The lexicographic sequence by daqp: for k = 1, 2, 3, min 1/2 |s|^2 over (z, s) with
    the rows of levels < k held at their widened bounds and level k's sides widened by s
    (lower levels left out; daqp's proximal iterations for the semidefinite Hessian); then
    min 1/2 |z|^2 with every level widened. Returns z, or None if daqp fails."""
    m, n = G.shape
    w = np.zeros((m, 2))
    lv = np.asarray(levels)
    for k in (1, 2, 3):
        hard = [(g, b + w[i, s]) for g, b, (i, s) in _sides(G, hi, lo, np.flatnonzero(lv < k))]
        soft = _sides(G, hi, lo, np.flatnonzero(lv == k))
        if not soft:
            continue
        ns = len(soft)
        A = np.zeros((len(hard) + ns, n + ns))
        b = np.zeros(len(hard) + ns)
        for r, (g, bb) in enumerate(hard):
            A[r, :n], b[r] = g, bb
        for j, (g, bb, _) in enumerate(soft):
            A[len(hard) + j, :n], A[len(hard) + j, n + j], b[len(hard) + j] = g, -1.0, bb
        H = np.diag(np.r_[np.zeros(n), np.ones(ns)])
        x = qpsolvers.solve_qp(H, np.zeros(n + ns), A, b, solver="daqp", eps_prox=1e-2, eta_prox=1e-14,
                               primal_tol=1e-12, iter_limit=100000)
        if x is None:
            return None
        for j, (_g, _b, (i, s)) in enumerate(soft):
            w[i, s] = max(x[n + j], 0.0)
    every = [(g, b + w[i, s]) for g, b, (i, s) in _sides(G, hi, lo, range(m))]
    return qpsolvers.solve_qp(np.eye(n), np.zeros(n), np.array([g for g, _ in every]),
                              np.array([b for _, b in every]), solver="daqp")


def _violation(G, hi, lo, z):
    gz = G @ z
    return np.r_[np.where(hi < BIG / 10, np.maximum(gz - hi, 0.0), 0.0),
                 np.where(lo > -BIG / 10, np.maximum(lo - gz, 0.0), 0.0)]


@pytest.mark.parametrize("n, m, count", [(3, 10, 300), (8, 20, 300)])
@pytest.mark.heavy
def test_lexicographic_matches_the_staged_reference(n, m, count):
    """Random problems (most of them infeasible, random priority levels): every result
    that is not the fallback equals daqp's staged solution, z and each level's violation
    to 1e-9; no NaN; the fallback is rare."""
    rng = np.random.default_rng(40 + n)
    levels = tuple(int(v) for v in rng.integers(1, 4, size=m))
    f = qp_lexicographic(n, m, levels, FALLBACK)
    stats = {"feasible": 0, "lexicographic": 0, "fallback": 0, "compared": 0}
    worst = 0.0
    for _ in range(count):
        G, hi, lo = _problem(rng, n, m)
        res = np.array(f(1, np.r_[G.ravel(), hi, lo]), dtype=float).ravel()
        assert np.all(np.isfinite(res))
        z, phase = res[:n], res[-1]
        if phase == 0:
            stats["feasible"] += 1
            continue
        if phase in (FALLBACK, 4.0):
            stats["fallback"] += 1
            continue
        stats["lexicographic"] += 1
        zr = _reference(G, hi, lo, levels)
        if zr is None:
            continue
        stats["compared"] += 1
        scale = 1.0 + np.max(np.abs(zr))
        dz = np.max(np.abs(z - zr)) / scale
        dv = np.max(np.abs(_violation(G, hi, lo, z) - _violation(G, hi, lo, zr))) / scale
        worst = max(worst, dz, dv)
        # the phase names the highest level that gives way
        v = _violation(G, hi, lo, z)
        lv = np.r_[levels, levels]
        top = min((lv[i] for i in np.flatnonzero(v > 1e-9)), default=4)
        assert phase == 4 - top
    print(f"\nn={n} m={m}: {stats}, max difference from daqp {worst:.1e}")
    assert worst < 1e-9
    assert stats["compared"] > 0.5 * count
    assert stats["fallback"] < 0.2 * (count - stats["feasible"])


def test_a_level_gives_way_only_as_far_as_the_levels_above_force_it():
    """Two conflicting rows of level 1 and a level-2 row that either could satisfy: level 1's
    violation is its own minimum (the level-2 row gives way entirely if it must), where the
    weighted relaxation would trade a little of level 1 for level 2."""
    n, m = 2, 3
    f = qp_lexicographic(n, m, (1, 1, 2), FALLBACK)
    # level 1: z_1 <= -1 and z_1 >= 1 (conflict: the least-squares compromise is z_1 = 0,
    # each side violated by 1); level 2: z_1 >= 0.5 (would pull z_1 up)
    G = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    hi = np.array([-1.0, BIG, BIG])
    lo = np.array([-BIG, 1.0, 0.5])
    res = np.array(f(1, np.r_[G.ravel(), hi, lo]), dtype=float).ravel()
    z, phase = res[:n], res[-1]
    assert phase == 3.0  # level 1 gives way
    assert z == pytest.approx([0.0, 0.0], abs=1e-12)  # level 1's own optimum, not nudged by level 2


@pytest.mark.heavy
def test_warm_started_relaxation_gives_the_cold_ones_result_in_fewer_steps():
    """The relaxation with every solve warm from the previous one's active set (the default) and
    with cold solves: where both are lexicographic they agree to 1e-9 (the exact widening and z
    do not depend on the start), the warm one falls back no more often and takes fewer steps."""
    n, m = 8, 20
    rng = np.random.default_rng(48)
    levels = tuple(int(v) for v in rng.integers(1, 4, size=m))
    warm, cold = qp_lexicographic(n, m, levels, FALLBACK), qp_lexicographic(n, m, levels, FALLBACK, warm=False)
    steps = {"warm": 0.0, "cold": 0.0}
    fallbacks = {"warm": 0, "cold": 0}
    both = 0
    for _ in range(150):
        G, hi, lo = _problem(rng, n, m)
        data = np.r_[G.ravel(), hi, lo]
        rw, rc = (np.array(f(1, data), dtype=float).ravel() for f in (warm, cold))
        for key, r in (("warm", rw), ("cold", rc)):
            steps[key] += r[-2]
            fallbacks[key] += r[-1] in (FALLBACK, 4.0)
        if rw[-1] not in (FALLBACK, 4.0) and rc[-1] not in (FALLBACK, 4.0):
            both += 1
            assert rw[-1] == rc[-1]
            assert np.max(np.abs(rw[:n] - rc[:n])) < 1e-9 * (1 + np.max(np.abs(rc[:n])))
    print(f"\nsteps {steps}, fallbacks {fallbacks}, both lexicographic {both}")
    assert both > 100
    assert fallbacks["warm"] <= fallbacks["cold"]
    assert steps["warm"] < 0.7 * steps["cold"]
