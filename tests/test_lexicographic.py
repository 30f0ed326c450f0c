"""The strictly lexicographic relaxation of the priority levels (issues 9, 27, 31).

When the QP is infeasible, level 1's least-squares violation is minimised first, then
level 2's given level 1's optimum, then level 3's, then |z|^2 with every level held
(zmpguard.codegen.control.qp_lexicographic). Checked against an independent reference:
the same sequence of QPs in (z, s) solved by daqp (through qpsolvers), on the problem scaled
by its largest bound (daqp fails on the controller's unscaled ones, bounds ~1e5 in jerk units):
each level's optimal violation, the final z, and that the nominal control (phase 4) never
replaces an answer. On random infeasible problems and on problems captured from the
controllers in a tight-limit window after a push (planar humanoid8; talos3d behind ``slow``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from zmpguard.codegen.control import CAPTURE_LEVEL, LEX_GIVE, qp_lexicographic
from zmpguard.codegen.qp import BIG

qpsolvers = pytest.importorskip("qpsolvers")

DATA = Path(__file__).parent / "data"


def _problem(rng, n, m):
    G = rng.normal(size=(m, n))
    G /= np.linalg.norm(G, axis=1)[:, None]
    hi = rng.normal(size=m) + 0.5
    lo = hi - rng.uniform(0.0, 2.0, size=m)
    lo[rng.random(m) < 0.5] = -BIG
    off = rng.random(m) < 0.2
    hi[off], lo[off] = BIG, -BIG
    return G, hi, lo


def _split(data, n, m):
    return data[:m * n].reshape(m, n), data[m * n:m * n + m], data[m * n + m:]


def _scale(hi, lo):
    """the largest finite bound (at least 1): the reference solves the problem divided by it"""
    fin = np.r_[np.abs(hi[hi < BIG / 10]), np.abs(lo[lo > -BIG / 10])]
    return max(1.0, fin.max()) if fin.size else 1.0


def _sides(G, hi, lo, rows):
    """(normal, bound, (row, side)) of the finite sides of the given rows: g^T z <= b."""
    out = []
    for i in rows:
        if hi[i] < BIG / 10:
            out.append((G[i], hi[i], (i, 0)))
        if lo[i] > -BIG / 10:
            out.append((-G[i], -lo[i], (i, 1)))
    return out


def _least_norm(G, hi, lo, w, rows, **tol):
    """min 1/2 |z|^2 over the given rows widened by w, by daqp (None if it fails)."""
    every = [(g, b + w[i, s]) for g, b, (i, s) in _sides(G, hi, lo, rows)]
    if not every:
        return np.zeros(G.shape[1])
    return qpsolvers.solve_qp(np.eye(G.shape[1]), np.zeros(G.shape[1]), np.array([g for g, _ in every]),
                              np.array([b for _, b in every]), solver="daqp", **tol)


def _reference(G, hi, lo, levels):
    """The lexicographic sequence by daqp on the problem scaled by its largest bound: for
    k = 1, 2, 3, min 1/2 |s|^2 over (z, s) with the rows of levels < k held at their widened
    bounds and level k's sides widened by s (lower levels and the capture rows left out; daqp's
    proximal iterations for the semidefinite Hessian); then min 1/2 |z|^2 with every level
    widened (capture rows left out: the tests' problems have none on). Returns (z, w) in the
    problem's units (w: the widening per row and side), or None if daqp fails."""
    m, n = G.shape
    c = _scale(hi, lo)
    hi = np.where(hi < BIG / 10, hi / c, BIG)
    lo = np.where(lo > -BIG / 10, lo / c, -BIG)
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
    z = _least_norm(G, hi, lo, w, np.flatnonzero(lv != CAPTURE_LEVEL))
    return None if z is None else (z * c, w * c)


def _violation(G, hi, lo, z):
    """per row, the violation of its upper and lower side (m x 2)"""
    gz = G @ z
    return np.c_[np.where(hi < BIG / 10, np.maximum(gz - hi, 0.0), 0.0),
                 np.where(lo > -BIG / 10, np.maximum(lo - gz, 0.0), 0.0)]


def _level_norms(G, hi, lo, levels, z):
    v = _violation(G, hi, lo, z)
    lv = np.asarray(levels)
    return np.array([np.linalg.norm(v[lv == k]) for k in (1, 2, 3)])


def _check(f, n, m, levels, datas, level_tol, z_tol):
    """Every relaxed result against daqp: no phase 4; each level's violation (norm) within
    ``level_tol`` of the reference's, relative to the problem's scale (never larger than the
    reference's by more: the lexicographic optimum is the least); the final |z|^2 equal to that of
    daqp's least-norm z over the same widened rows to ``z_tol`` (the final stage; scaled units);
    the phase names the highest level that gives way. Returns the counts and the worst
    differences (``z``: from the staged reference's z, relative to the scale)."""
    stats = {"feasible": 0, "relaxed": 0, "compared": 0, "phase4": 0}
    worst = {"level": 0.0, "final": 0.0, "z": 0.0}
    steps = []
    lv = np.asarray(levels)
    for data in datas:
        G, hi, lo = _split(data, n, m)
        res = np.array(f(1, data), dtype=float).ravel()
        assert np.all(np.isfinite(res))
        z, phase = res[:n], res[-1]
        if phase == 0:
            stats["feasible"] += 1
            continue
        stats["relaxed"] += 1
        steps.append(res[-2])
        stats["phase4"] += phase == 4.0
        ref = _reference(G, hi, lo, levels)
        if ref is None:
            continue
        stats["compared"] += 1
        c = _scale(hi, lo)
        zr, _wr = ref
        dv = (_level_norms(G, hi, lo, levels, z) - _level_norms(G, hi, lo, levels, zr)) / c
        worst["level"] = max(worst["level"], float(np.max(dv)))
        assert np.all(dv < level_tol), (dv, level_tol)
        # the final stage: daqp's least-norm z over the rows widened by this result's own violations
        w = _violation(G, hi, lo, z) / c
        zf = _least_norm(G, np.where(hi < BIG / 10, hi / c, BIG), np.where(lo > -BIG / 10, lo / c, -BIG), w,
                         np.flatnonzero(lv != CAPTURE_LEVEL), primal_tol=1e-12)
        if zf is not None:  # the objective (z itself is only as well determined as its square root)
            worst["final"] = max(worst["final"], float(abs(np.dot(z / c, z / c) - np.dot(zf, zf))))
        worst["z"] = max(worst["z"], float(np.max(np.abs(z - zr)) / c))
        v = _violation(G, hi, lo, z) / c
        top = min((lv[i] for i in range(m) if v[i].max() > 10 * LEX_GIVE), default=4)
        assert phase == 4 - top or (top == 4 and phase > 0) or v[lv == 4 - phase].max() > 0.1 * LEX_GIVE
    print(f"\n{stats}, steps median {np.median(steps) if steps else 0:.0f} max {max(steps, default=0):.0f}, "
          f"worst differences from daqp (relative to the scale): {worst}")
    assert stats["phase4"] == 0
    assert worst["final"] < z_tol, worst
    return stats, worst


@pytest.mark.parametrize("n, m, count", [(3, 10, 300), (8, 20, 300)])
@pytest.mark.heavy
def test_lexicographic_matches_the_staged_reference(n, m, count):
    """Random problems (most of them infeasible, random priority levels): every relaxed result
    equals daqp's staged solution: each level's violation to 5e-8 and the final |z|^2 to 1e-8, z to 1e-4;
    never phase 4."""
    rng = np.random.default_rng(40 + n)
    levels = tuple(int(v) for v in rng.integers(1, 4, size=m))
    f = qp_lexicographic(n, m, levels)
    datas = []
    for _ in range(count):
        G, hi, lo = _problem(rng, n, m)
        datas.append(np.r_[G.ravel(), hi, lo])
    stats, worst = _check(f, n, m, levels, datas, 5e-8, 1e-8)
    assert stats["compared"] > 0.9 * stats["relaxed"] > 0.3 * count
    assert worst["z"] < 1e-4  # daqp's own widenings are good to about 1e-7 of the scale, z to its square root


def test_a_level_gives_way_only_as_far_as_the_levels_above_force_it():
    """Two conflicting rows of level 1 and a level-2 row that either could satisfy: level 1's
    violation is its own minimum (the level-2 row gives way entirely if it must), where the
    weighted relaxation would trade a little of level 1 for level 2."""
    n, m = 2, 3
    f = qp_lexicographic(n, m, (1, 1, 2))
    # level 1: z_1 <= -1 and z_1 >= 1 (conflict: the least-squares compromise is z_1 = 0,
    # each side violated by 1); level 2: z_1 >= 0.5 (would pull z_1 up)
    G = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    hi = np.array([-1.0, BIG, BIG])
    lo = np.array([-BIG, 1.0, 0.5])
    res = np.array(f(1, np.r_[G.ravel(), hi, lo]), dtype=float).ravel()
    z, phase = res[:n], res[-1]
    assert phase == 3.0  # level 1 gives way
    assert z == pytest.approx([0.0, 0.0], abs=1e-8)  # level 1's own optimum, not nudged by level 2


def test_the_relaxation_never_applies_the_nominal_control_on_a_priority_conflict():
    """More conflicting sides of level 1 than the solver's default slots (n + 2): every one is
    soft in level 1's problem, so each needs a slot while active. The relaxation finds level 1's
    least-squares optimum (the mean of the bounds, by symmetry) instead of phase 4."""
    n, m = 2, 8
    f = qp_lexicographic(n, m, (1,) * m)
    G = np.array([[1.0, 0.0]] * 4 + [[0.0, 1.0]] * 4)
    hi = np.array([-1.0, -2.0, BIG, BIG, -1.0, -3.0, BIG, BIG])
    lo = np.array([-BIG, -BIG, 1.0, 2.0, -BIG, -BIG, 1.0, 3.0])
    res = np.array(f(1, np.r_[G.ravel(), hi, lo]), dtype=float).ravel()
    z, phase = res[:n], res[-1]
    assert phase == 3.0
    # min (z+1)^2 + (z+2)^2 + (z-1)^2 + (z-2)^2 at z = 0; likewise for the second coordinate
    assert z == pytest.approx([0.0, 0.0], abs=1e-8)


def _captured(name):
    f = np.load(DATA / f"lex_{name}_window.npz")
    return int(f["n"]), int(f["m"]), tuple(int(v) for v in f["levels"]), list(f["data"])


@pytest.mark.heavy
def test_captured_planar_window_is_lexicographic():
    """humanoid8, the QP data of a tight-limit window after a push (the 32 relaxed states of
    100, captured from the controller; before this relaxation 23 of the 100 ended in phase 4):
    none in phase 4, each level's violation within 5e-8 of daqp's (relative to the largest bound),
    the final |z|^2 daqp's over the same widening to 1e-8 (scaled units)."""
    n, m, levels, datas = _captured("humanoid8")
    stats, _ = _check(qp_lexicographic(n, m, levels), n, m, levels, datas, 5e-8, 1e-8)
    assert stats["relaxed"] == len(datas) and stats["compared"] == len(datas)


@pytest.mark.slow
def test_captured_talos3d_window_is_lexicographic():
    """talos3d (n = 22, m = 59), every fifth state of a tight-limit window after a diagonal push
    (before this relaxation 86 of the 101 ended in phase 4): as the planar window."""
    n, m, levels, datas = _captured("talos3d")
    stats, _ = _check(qp_lexicographic(n, m, levels), n, m, levels, datas, 5e-8, 1e-8)
    assert stats["compared"] == len(datas)


def test_a_levels_first_solve_would_start_cold_from_the_warm_start_too():
    """A level's first proximal solve starts from qp_initial_state without trying the warm start
    (qp_lexicographic): every side active in the solve before it belongs to a level above, widened at
    that level's end to LEX_MARGIN above the iterate, so its bound b > 0 and lam = -Q^-1 b has a
    negative entry on every subset (b^T Q^-1 b > 0). Checked where it matters: the warm start, tried at
    every level change of the captured humanoid8 window's relaxed states, returns qp_initial_state to
    the last bit (in most of them from a non-empty previous set)."""
    from zmpguard.codegen.control import LEX_ITERS, LEX_WARM_ROUNDS, _lex_layout, lex_slots
    from zmpguard.codegen.qp import qp_dims, qp_initial_state, state_offsets
    from zmpguard.codegen.qp_factor import qp_chain_factored_from, qp_warm_factored
    from zmpguard.runtime.params import offsets

    n, m, levels, datas = _captured("humanoid8")
    F = qp_lexicographic(n, m, levels, phase0=False)
    level, advance, start = (F.find_function(f"qp_lex_{k}") for k in ("level", "advance", "start"))
    K = max(lex_slots(n, m, levels), qp_dims(n, m).K)
    run_from, d = qp_chain_factored_from(n, m, K)
    warm = qp_warm_factored(n, m, K, LEX_WARM_ROUNDS)
    init = np.array(qp_initial_state(d))
    o_it, (o_occ, _) = offsets(_lex_layout(n, m))["it"][0], state_offsets(d)["occ"]
    tried = 0  # level changes from a non-empty set
    for dat in datas:
        lx, st = start(dat, 0.0), init
        for j in range(len({lv for lv in levels if lv in (1, 2, 3)}) * LEX_ITERS):  # at most L LEX_ITERS solves
            dk, sf = level(dat, lx)
            first = float(lx[o_it]) == 0.0
            if j > 0 and first:
                assert np.array_equal(np.array(warm(st, dk, sf)).ravel(), init)
                tried += bool(np.array(st).ravel()[o_occ] > 0.5)
            st = run_from(init if first else warm(st, dk, sf), dk, sf)
            lx, status = advance(st, dat, lx)
            if float(status) > 0.5:
                break
    assert tried >= len(datas) // 2
