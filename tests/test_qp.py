"""The controller's QP (zmpguard.codegen.qp) against a reference QP solver (daqp via
qpsolvers): thousands of random least-distance problems with random active sets, hard
and soft rows, feasible and infeasible; KKT residuals of our solution to 1e-9. Both
solvers, ``qp_chain`` and ``qp_chain_used`` (the spatial controller's), and the two
against each other: the same state to the last bit."""

from __future__ import annotations

import numpy as np
import pytest

from zmpguard.codegen.qp import BIG, qp_solver, state_layout
from zmpguard.runtime.params import split
from helpers import flat

qpsolvers = pytest.importorskip("qpsolvers")

#: (n, m, problems) per batch
CASES = [(1, 6, 400), (3, 10, 800), (8, 20, 1200)]


def _problems(rng, n, m, count):
    for _ in range(count):
        G = rng.normal(size=(m, n))
        if n > 1 and rng.random() < 0.3:  # nearly parallel rows (about 0.6 deg apart)
            G[1] = G[0] + 1e-2 * rng.normal(size=n)
        G /= np.linalg.norm(G, axis=1)[:, None]
        hi = rng.normal(size=m) + 0.5
        lo = hi - rng.uniform(0.0, 3.0, size=m)
        lo[rng.random(m) < 0.5] = -BIG
        off = rng.random(m) < rng.uniform(0.0, 0.7)
        hi[off], lo[off] = BIG, -BIG
        # at most two soft rows: the controller's QP has slots for n hard and two soft sides
        soft = np.zeros(m)
        if rng.random() < 0.4:
            soft[rng.choice(m, size=min(2, m), replace=False)] = 10.0 ** rng.uniform(-6, -1, size=min(2, m))
        yield G, hi, lo, soft


def _reference(G, hi, lo, soft):
    """daqp on (z, s): min 1/2 |z|^2 + 1/2 sum s_i^2 / soft_i, lo - s <= G z <= hi + s."""
    m, n = G.shape
    sv = np.flatnonzero(soft > 0)
    S = np.zeros((m, sv.size))
    S[sv, np.arange(sv.size)] = 1.0
    H = np.diag(np.r_[np.ones(n), 1.0 / soft[sv]])
    A = np.r_[np.c_[G, -S], np.c_[-G, -S]]
    b = np.r_[hi, -lo]
    keep = np.abs(b) < BIG / 10
    x = qpsolvers.solve_qp(H, np.zeros(n + sv.size), A[keep], b[keep], solver="daqp")
    return None if x is None else x[:n]


@pytest.mark.parametrize("used", [False, True], ids=["chain", "used"])
@pytest.mark.parametrize("n, m, count", CASES)
@pytest.mark.heavy
def test_qp_matches_reference_and_kkt(n, m, count, used):
    rng = np.random.default_rng(100 + n)
    f, d = qp_solver(n, m, used)
    probs = list(_problems(rng, n, m, count))
    data = np.column_stack([np.r_[G.ravel(), hi, lo, soft] for G, hi, lo, soft in probs])
    out = np.array(f.map(count)(data))
    lay = state_layout(d)
    stats = {"feasible": 0, "infeasible": 0, "max_kkt": 0.0, "max_diff": 0.0, "max_steps": 0}
    for k, (G, hi, lo, soft) in enumerate(probs):
        S = split(out[:, k], lay)
        ref = _reference(G, hi, lo, soft)
        ours_infeasible = S["infeasible"][0] > 0.5
        assert S["iter_limit"][0] == 0
        if ref is None:
            assert ours_infeasible, f"problem {k}: the reference finds it infeasible, the QP does not"
            stats["infeasible"] += 1
            continue
        assert not ours_infeasible, f"problem {k}: the QP says infeasible, the reference solves it"
        stats["feasible"] += 1
        z = S["z"]
        # KKT of the least-distance problem: z + sum_s lam_s n_s = 0, lam >= 0, every
        # side feasible up to its slack lam_s soft_s, complementarity on the active sides
        occ = S["occ"] > 0.5
        sid = S["sid"][occ].astype(int)
        lam = S["lam"][occ]
        rows = sid % m
        sgn = np.where(sid < m, 1.0, -1.0)
        N = sgn[:, None] * G[rows]
        stationarity = np.max(np.abs(z + N.T @ lam))
        slack = lam * soft[rows]
        bnd = np.where(sid < m, hi[rows], -lo[rows])
        active_res = np.max(np.abs(N @ z - slack - bnd), initial=0.0)
        s_all = np.zeros(m)
        for r, sl in zip(rows, slack):
            s_all[r] = sl
        primal = max(0.0, np.max(G @ z - hi - s_all), np.max(lo - G @ z - s_all))
        scale = 1.0 + np.max(np.abs(np.r_[hi[hi < BIG], lo[lo > -BIG], 0.0]))
        kkt = max(stationarity, active_res / scale, primal / scale, -np.min(lam, initial=0.0))
        assert kkt < 1e-9, (k, stationarity, active_res, primal)
        diff = np.max(np.abs(z - ref))
        assert diff < 1e-6 * (1 + np.max(np.abs(ref))), (k, diff)
        stats["max_kkt"] = max(stats["max_kkt"], kkt)
        stats["max_diff"] = max(stats["max_diff"], diff)
        stats["max_steps"] = max(stats["max_steps"], int(S["steps"][0]))
    print(f"n={n} m={m}: {stats}")
    assert stats["feasible"] > count // 3 and stats["infeasible"] > 0


def test_no_violation_is_zero_steps():
    f, d = qp_solver(3, 4)
    G = np.eye(4, 3)
    G[3] = [1.0, 1.0, 0.0]
    G /= np.linalg.norm(G, axis=1)[:, None]
    data = np.r_[G.ravel(), np.ones(4), -np.ones(4), np.zeros(4)]
    S = split(flat(f(data)), state_layout(d))
    assert S["steps"][0] == 0 and np.all(S["z"] == 0) and S["infeasible"][0] == 0


@pytest.mark.parametrize("n, m, count", CASES + [(22, 55, 300)])
@pytest.mark.heavy
def test_used_solver_equals_chain_bitwise(n, m, count):
    """qp_chain_used takes the same steps as qp_chain (same picks, ratio tests, slots and
    arithmetic; only the stored normals and Gram matrix are rebuilt from the rows): every
    state entry equal to the last bit, over problems that reach every tier of slots in use
    (the talos3d size reaches all 24 slots), drop sides and end infeasible."""
    rng = np.random.default_rng(200 + n)
    f0, d0 = qp_solver(n, m)
    f1, d1 = qp_solver(n, m, True)
    probs = list(_problems(rng, n, m, count))
    data = np.column_stack([np.r_[G.ravel(), hi, lo, soft] for G, hi, lo, soft in probs])
    o0, o1 = np.array(f0.map(count)(data)), np.array(f1.map(count)(data))
    hws, drops, infeasible = set(), 0, 0
    for k in range(count):
        A, B = split(o0[:, k], state_layout(d0)), split(o1[:, k], state_layout(d1))
        for key in B:
            if key not in ("hw", "opt"):
                np.testing.assert_array_equal(A[key], B[key], err_msg=f"problem {k}: {key}")
        occ = np.flatnonzero(B["occ"] > 0.5)
        assert B["hw"][0] == (occ[-1] + 1 if occ.size else 0)
        hws.add(int(B["hw"][0]))
        drops += int(B["steps"][0] > occ.size)
        infeasible += int(B["infeasible"][0] > 0.5)
    assert drops > 0 and infeasible > 0
    # hw grows by at most one per step, so a solve ending at hw passed every tier below it:
    # the K-slot case (above the tiers up to 8) runs for n = 22
    assert d1.K in hws and min(hws) <= 3, sorted(hws)


@pytest.mark.parametrize("with_optional", [False, True], ids=["all", "optional"])
@pytest.mark.heavy
def test_used_solver_sparse_pattern_and_dead_sides_bitwise(with_optional):
    """qp_chain_used told the structural zeros of G (``pattern``), the sides that can never
    be violated (``live``: rows without a lower bound) and rows that are often all off
    (``optional``: off in half the problems, on in the others) equals qp_chain to the last
    bit on problems that honour the promises."""
    n, m, count = 8, 20, 1500
    rng = np.random.default_rng(7)
    keep = rng.random((m, n)) < 0.5
    keep[np.arange(m), rng.integers(0, n, m)] = True  # no empty row
    keep[:4] = False
    keep[np.arange(4), np.arange(4)] = True  # unit rows, as the joint box rows
    no_lower = np.arange(m) < 6
    pattern = tuple(tuple(int(c) for c in np.flatnonzero(keep[i])) for i in range(m))
    live = tuple(range(m)) + tuple(m + i for i in range(m) if not no_lower[i])
    optional = tuple(range(12, m)) if with_optional else None
    f0, d0 = qp_solver(n, m)
    f1, d1 = qp_solver(n, m, True, pattern, live, optional)
    probs, off = [], []
    for G, hi, lo, soft in _problems(rng, n, m, count):
        G = np.where(keep, G, 0.0)
        G /= np.linalg.norm(G, axis=1)[:, None]
        lo = np.where(no_lower, -BIG, lo)
        off.append(with_optional and rng.random() < 0.5)
        if off[-1]:
            hi[12:], lo[12:] = BIG, -BIG
        probs.append(np.r_[G.ravel(), hi, lo, soft])
    data = np.column_stack(probs)
    o0, o1 = np.array(f0.map(count)(data)), np.array(f1.map(count)(data))
    steps = []
    for k in range(count):
        A, B = split(o0[:, k], state_layout(d0)), split(o1[:, k], state_layout(d1))
        for key in B:
            if key not in ("hw", "opt"):
                np.testing.assert_array_equal(A[key], B[key], err_msg=f"problem {k}: {key}")
        if with_optional:
            assert B["opt"][0] == (0.0 if off[k] else 1.0) or not np.any(np.abs(data[m * n + 12:m * n + m, k]) < BIG)
        steps.append(B["steps"][0])
    assert max(steps) >= 4
    # and the pick did less: about 3/4 of the products and 7/8 of the sides
    from zmpguard.codegen.qp import qp_pick, qp_pick_lean

    assert qp_pick_lean(d1, pattern, live).n_instructions() < 0.8 * qp_pick(d0).n_instructions()


def _factor(S, K):
    """L (K x K) from the factored state's packed rows."""
    L = np.zeros((K, K))
    L[np.tril_indices(K)] = S["L"]
    return L


@pytest.mark.heavy
def test_warm_start_reaches_the_reference_in_fewer_steps():
    """qp_warm_factored + qp_chain_factored_from (the relaxation's solver): a problem solved, then
    its bounds widened or tightened and its softness changed, and solved again from the first
    solve's active set. The warm solve ends feasible exactly when daqp finds the new problem
    feasible, at daqp's optimum (1e-6 like the cold solver's test) and the cold dense solver's
    (qp_chain, 1e-9); it takes fewer steps overall, and a start it refuses is the cold start to
    the last bit."""
    from zmpguard.codegen.qp import qp_chain, qp_initial_state
    from zmpguard.codegen.qp_factor import qp_chain_factored_from, qp_warm_factored

    n, m, count = 8, 20, 300
    rng = np.random.default_rng(7)
    run, d = qp_chain(n, m)
    run_from, df = qp_chain_factored_from(n, m)
    warm = qp_warm_factored(n, m)
    lay = state_layout(df)
    cold0 = np.array(qp_initial_state(df))
    steps = {"cold": 0, "warm": 0}
    used = refused = feasible = 0
    for G, hi, lo, soft in _problems(rng, n, m, count):
        st1 = np.array(run_from(cold0, np.r_[G.ravel(), hi, lo], soft)).ravel()
        shift = rng.uniform(-0.3, 0.5, size=m) * (rng.random(m) < 0.4)
        hi2 = np.where(hi < BIG, hi + shift, hi)
        lo2 = np.where(lo > -BIG, np.minimum(lo - shift, hi2), lo)  # lo <= hi, as the solver assumes
        # at most two soft rows, as in the cold test (the slots hold n hard and two soft sides)
        soft2 = soft if rng.random() < 0.5 else np.where(np.isin(np.arange(m), rng.choice(m, 2)), 1e-4, 0.0)
        d2 = np.r_[G.ravel(), hi2, lo2]
        s0 = np.array(warm(st1, d2, soft2)).ravel()
        S0 = split(s0, lay)
        if S0["occ"].sum() > 0:
            used += 1
        else:
            refused += 1
            assert np.array_equal(s0, cold0)
        Sw = split(np.array(run_from(s0, d2, soft2)).ravel(), lay)
        Sc = split(np.array(run(d2, soft2)).ravel(), state_layout(d))
        ref = _reference(G, hi2, lo2, soft2)
        assert (Sw["infeasible"][0] > 0.5) == (ref is None), (Sw["infeasible"], Sc["infeasible"], Sw["steps"])
        assert (Sc["infeasible"][0] > 0.5) == (ref is None)
        assert Sw["iter_limit"][0] == 0
        if ref is not None:
            feasible += 1
            assert np.max(np.abs(Sw["z"] - ref)) < 1e-6 * (1 + np.max(np.abs(ref)))
            assert np.max(np.abs(Sw["z"] - Sc["z"])) < 1e-9 * (1 + np.max(np.abs(Sc["z"])))
            steps["cold"] += Sc["steps"][0]
            steps["warm"] += Sw["steps"][0]
    print(f"warm starts used {used}, refused {refused}, feasible {feasible}, steps {steps}")
    assert used > count // 2 and refused > 0 and feasible > count // 3
    assert steps["warm"] < 0.7 * steps["cold"]


def _soft_problems(rng, n, m, count):
    """``(data, soft)`` of problems with many soft sides (60 % of the rows at softness 1e-6, the
    relaxation's proximal weight), half the rows one-sided: active sets with more soft sides than n."""
    for _ in range(count):
        G = rng.normal(size=(m, n))
        G /= np.linalg.norm(G, axis=1)[:, None]
        hi = rng.normal(size=m) - 0.3
        lo = np.where(rng.random(m) < 0.5, hi - rng.uniform(0, 2, m), -BIG)
        soft = np.where(rng.random(m) < 0.6, 1e-6, 0.0)
        yield np.r_[G.ravel(), hi, lo], soft


@pytest.mark.heavy
def test_factored_solver_keeps_its_factor_and_the_dense_optimum():
    """The relaxation's solver (many slots: one per soft side of a level) on problems whose active
    sets hold more soft sides than n, with drops: the same feasibility and optimum as the dense
    solver (qp_chain with the same slots), the occupied slots contiguous, and the state's factor L
    with L L^T equal to the Gram matrix of its slots N N^T + diag(soft) (a free slot: 1) to 1e-12
    after every solve (appends and rank-one updates, never refactorised: measured 3e-14). The
    softness 1e-6 makes Q's condition number up to 1e10, so the two solvers' z agree to 1e-6 of
    |z| (measured 3e-7), the rounding of either times that condition; at that conditioning the
    factored solver refuses (TOL_A) a few end states the dense one accepts (3 of 120 here; 126
    against 113 of 400 such problems at softness 1e-6, 101 against 100 at 1e-4)."""
    from zmpguard.codegen.qp import qp_chain, qp_initial_state
    from zmpguard.codegen.qp_factor import qp_chain_factored_from

    n, m, K = 8, 24, 20
    dense, d = qp_chain(n, m, K)
    run_from, df = qp_chain_factored_from(n, m, K)
    cold0 = np.array(qp_initial_state(df))
    rng = np.random.default_rng(3)
    occupied, drops, refused_more = [], 0, 0
    for data, soft in _soft_problems(rng, n, m, 120):
        A = split(np.array(dense(data, soft)).ravel(), state_layout(d))
        B = split(np.array(run_from(cold0, data, soft)).ravel(), state_layout(df))
        # the factored solver may refuse a nearly dependent end state the dense one accepts (an
        # active hard side off its bound by TOL_A): a few of the problems conditioned to 1e10
        assert B["infeasible"][0] >= A["infeasible"][0]
        refused_more += int(B["infeasible"][0] > A["infeasible"][0])
        if B["infeasible"][0] < 0.5:
            assert np.max(np.abs(A["z"] - B["z"])) < 1e-6 * (1 + np.max(np.abs(A["z"])))
        occ = B["occ"] > 0.5
        cnt = int(occ.sum())
        assert occ[:cnt].all() and not occ[cnt:].any()
        L = _factor(B, K)
        N = B["N"].reshape(K, n)
        Q = N @ N.T + np.diag(np.where(occ, B["sft"], 1.0))
        assert np.max(np.abs(L @ L.T - Q)) < 1e-12
        occupied.append(cnt)
        drops += int(B["steps"][0]) - cnt  # every step adds or drops a side
    assert max(occupied) > n and drops > 50 and refused_more <= 6


@pytest.mark.heavy
def test_factored_step_on_fewer_slots_is_the_full_step_bitwise():
    """The relaxation's step generated for the first j slots (qp_factor.factored_tiers: j = n + 2
    below K) gives the state of the step on all K slots to the last bit, on every state with fewer
    than j slots in use met along the solves (adds and drops; the slots from j on free and left so),
    and the solver's iteration there (the occupancy Switch, then the pick) is that step and the pick."""
    import casadi as ca

    from zmpguard.codegen.qp import qp_initial_state
    from zmpguard.codegen.qp_factor import (_add, _decide, _drop, _iterate_factored, _partial, _pick_of, _side_of,
                                            factored_dims, factored_tiers)

    n, m, K = 8, 24, 20
    d = factored_dims(n, m, K)
    j = factored_tiers(d)[0]
    assert factored_tiers(d) == [n + 2, K]
    st, data, soft = ca.MX.sym("st", len(qp_initial_state(d))), ca.MX.sym("data", m * n + 2 * m), ca.MX.sym("soft", m)
    side = _side_of(d, st, data, soft)

    def step(jj):  # the step on the first jj slots: the decision, then the drop or the add
        dec = _decide(d, jj)(st, side)
        return ca.if_else(_partial(d, dec), _drop(d, jj)(st, dec), _add(d, jj)(st, dec))

    both = ca.Function("both", [st, data, soft], [step(j), step(K)])
    it, pick = _iterate_factored(d), _pick_of(d)
    rng = np.random.default_rng(5)
    compared, above, drops = 0, 0, 0
    for dat, sft in _soft_problems(rng, n, m, 30):
        s, done = pick(np.array(qp_initial_state(d)), dat, sft)
        for _k in range(d.max_iter):
            if float(done) > 0.5:
                break
            S = split(np.array(s).ravel(), state_layout(d))
            cnt = int((S["occ"] > 0.5).sum())
            s_next, done_next = it(s, dat, sft)  # the chain's iteration (step and pick)
            s1 = np.array(s_next).ravel()
            if cnt < j:
                a, b = (np.array(v).ravel() for v in both(s, dat, sft))
                assert np.array_equal(a, b)
                assert np.array_equal(s1, np.array(pick(b, dat, sft)[0]).ravel())  # the iteration: that step, the pick
                compared += 1
            else:
                above += 1
            drops += int((split(s1, state_layout(d))["occ"] > 0.5).sum() < cnt)
            s, done = s_next, done_next
    assert compared > 100 and above > 20 and drops > 10


def test_rank_one_update_is_exact_and_leaves_columns_before_x_bitwise():
    """The drop's update L' L'^T = L L^T + x x^T (1e-12); where x is zero (the columns before the
    dropped slot, and every column when nothing drops) L' is L to the last bit."""
    import casadi as ca

    from zmpguard.codegen.qp_factor import _rank_one_update

    K = 7
    Ls, xs = ca.SX.sym("L", K, K), ca.SX.sym("x", K)
    Lr = _rank_one_update([[Ls[i, c] for c in range(i + 1)] for i in range(K)], [xs[i] for i in range(K)])
    f = ca.Function("upd", [Ls, xs], [ca.vertcat(*[v for row in Lr for v in row])])
    rng = np.random.default_rng(1)
    for first in range(K + 1):
        A = rng.normal(size=(K, K))
        L = np.linalg.cholesky(A @ A.T + 0.1 * np.eye(K))
        x = np.r_[np.zeros(first), rng.normal(size=K - first)]
        out = np.zeros((K, K))
        out[np.tril_indices(K)] = np.array(f(L, x)).ravel()
        assert np.max(np.abs(out @ out.T - (L @ L.T + np.outer(x, x)))) < 1e-12 * np.max(np.abs(L @ L.T))
        assert np.array_equal(out[:, :first], L[:, :first])


def test_factored_pick_is_the_pick_to_the_last_bit():
    """The relaxation's pick (qp_factor._pick_of: an SX core returning the five scalars a pick changes,
    an MX wrapper copying the rest of the state) gives qp_pick's state and flag to the last bit, on the
    states met along solves with many soft sides (adds and drops)."""
    from zmpguard.codegen.qp import qp_initial_state, qp_pick
    from zmpguard.codegen.qp_factor import _iterate_factored, _pick_of, factored_dims

    d = factored_dims(8, 24, 20)
    it, pick, plain = _iterate_factored(d), _pick_of(d), qp_pick(d)
    rng = np.random.default_rng(11)
    compared = 0
    for dat, sft in _soft_problems(rng, d.n, d.m, 10):
        s = np.array(qp_initial_state(d))
        for _k in range(d.max_iter):
            a, b = pick(s, dat, sft), plain(s, dat, sft)
            assert np.array_equal(np.array(a[0]), np.array(b[0])) and float(a[1]) == float(b[1])
            compared += 1
            s, done = it(s, dat, sft)
            if float(done) > 0.5:
                break
    assert compared > 50
