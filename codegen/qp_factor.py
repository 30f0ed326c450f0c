"""The relaxation's solver: :mod:`zmpguard.codegen.qp`'s Goldfarb-Idnani method on an updated factor.

The same method, picks and step lengths as :func:`zmpguard.codegen.qp.qp_chain_from` (the shared
:func:`~zmpguard.codegen.qp._pick` and :func:`~zmpguard.codegen.qp._step_length`), over a state that
holds the lower Cholesky factor ``L`` of the active set's Gram matrix ``Q = N N^T + diag(soft)``
instead of ``Q``, with the occupied slots kept contiguous (slots ``0 .. cnt-1``; a free slot has a
zero normal and a unit row of ``L``). So no step factorises anything:

* a step solves ``Q r = N g`` by two triangular solves with ``L`` (O(K^2));
* a full step appends the side: the new row of ``L`` is the forward solve's ``y = L^-1 N g`` and the
  pivot ``g . dz + soft_p`` (the step's own denominator, the Schur complement of the new side);
* a partial step drops slot ``k``: the slots after it move down one (``L`` loses row and column
  ``k``), and the rows below gain back column ``k``'s contribution by a rank-one update
  (``L' L'^T + x x^T``, Givens rotations; with ``x = 0``, as in a full step, every rotation is the
  identity to the last bit).

Every step is the same straight-line code whatever the number of active sides: the generated C is
O(K^2 + K n + m n) for the step (against O(K^3) for a step that factorises ``Q``, or the tiers of
such steps) and so is the warm start (:func:`qp_warm_factored`), whose re-factorisation is one
append per slot called in a loop. Used by the lexicographic relaxation
(:func:`zmpguard.codegen.control.qp_lexicographic`); the feasible QP (phase 0) keeps
:func:`~zmpguard.codegen.qp.qp_chain`, so the controller's feasible steps are unchanged.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from zmpguard.codegen.qp import (BIG, TOL_D, QPDims, _chain, _data_layout, _insertion, _inputs, _pick, _sel, _side,
                                 _split, _step_length, _stepped, qp_dims, qp_initial_state, state_layout,
                                 state_offsets)

__all__ = ["factored_dims", "qp_chain_factored_from", "qp_warm_factored"]


def factored_dims(n: int, m: int, K: int | None = None) -> QPDims:
    """:func:`~zmpguard.codegen.qp.qp_dims` for the factored state (``L`` packed, ``K (K + 1) / 2``)."""
    return qp_dims(n, m, K=K, factored=True)


def _lower(v: ca.SX, K: int) -> list[list[ca.SX]]:
    """The packed lower factor as rows: ``L[i][c]`` for ``c <= i``."""
    return [[v[i * (i + 1) // 2 + c] for c in range(i + 1)] for i in range(K)]


def _packed(L: list[list[ca.SX]]) -> ca.SX:
    return ca.vertcat(*[x for row in L for x in row])


def _forward(L: list[list[ca.SX]], w: list) -> list:
    """``y = L^-1 w``."""
    y: list = []
    for i in range(len(w)):
        y.append((w[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i])
    return y


def _backward(L: list[list[ca.SX]], y: list) -> list:
    """``r = L^-T y``."""
    K = len(y)
    r: list = [None] * K
    for i in reversed(range(K)):
        r[i] = (y[i] - sum((L[k][i] * r[k] for k in range(i + 1, K)), ca.SX(0))) / L[i][i]
    return r


def _rank_one_update(L: list[list[ca.SX]], x: list) -> list[list[ca.SX]]:
    """``L'`` with ``L' L'^T = L L^T + x x^T`` (column by column, the rotation that zeroes ``x_c``
    against ``L_cc``). Where ``x_c = 0`` exactly the rotation is ``(1, 0)``: ``sqrt(a^2) = a`` in
    binary floating point, so the column stays the same to the last bit."""
    L = [list(row) for row in L]
    x = list(x)
    for c in range(len(L)):
        a, b = L[c][c], x[c]
        rr = ca.sqrt(a * a + b * b)
        cs, sn = a / rr, b / rr
        L[c][c] = rr
        for i in range(c + 1, len(L)):
            lic = cs * L[i][c] + sn * x[i]
            x[i] = cs * x[i] - sn * L[i][c]
            L[i][c] = lic
    return L


@lru_cache(maxsize=32)
def _step_factored(d: QPDims) -> ca.Function:
    """One step on the factored state: ``(st, data, soft) -> (st_out, done)``, the decisions of
    :func:`zmpguard.codegen.qp._step` (shared step length, insertion into the first free slot)."""
    n, m, K = d.n, d.m, d.K
    st, data, soft, S, D = _inputs(d)
    z, p, lam_p = S["z"], S["p"], S["lam_p"]
    g, bnd, soft_p = _side(D, p, n, m)
    N = [S["N"][k * n:(k + 1) * n] for k in range(K)]
    L = _lower(S["L"], K)
    occ = [S["occ"][k] > 0.5 for k in range(K)]
    fwd: dict = {}

    def solve(gv: ca.SX) -> tuple[list, list]:
        w = [ca.dot(N[k], gv) for k in range(K)]  # zero on a free slot (zero normal)
        fwd["y"] = _forward(L, w)  # zero on a free slot (unit row)
        return w, _backward(L, fwd["y"])

    w, r, dz, gg, full, t, kdrop, infeasible = _step_length(n, N, None, occ, S["sft"], S["lam"], g, z, bnd, soft_p,
                                                            lam_p, solve=solve)
    y = fwd["y"]
    ins, overflow = _insertion(occ, full)
    bad = ca.logic_or(infeasible, overflow)
    ok = ca.logic_not(bad)
    drop = [ca.logic_and(ca.logic_not(full), kdrop == k) for k in range(K)]

    # the slots after the step, in place (as _step), then the dropped one closed up
    lam1, N1, occ1, sid1, sft1 = [], [], [], [], []
    for k in range(K):
        lk = _sel(occ[k], S["lam"][k] - t * r[k], 0.0)
        lam1.append(_sel(ins[k], lam_p + t, _sel(drop[k], 0.0, ca.fmax(lk, 0.0))))
        N1.append(_sel(ins[k], g, _sel(drop[k], ca.SX.zeros(n), N[k])))
        occ1.append(_sel(ins[k], 1.0, _sel(drop[k], 0.0, S["occ"][k])))
        sid1.append(_sel(ins[k], p, _sel(drop[k], -1.0, S["sid"][k])))
        sft1.append(_sel(ins[k], soft_p, _sel(drop[k], 0.0, S["sft"][k])))
    # a full step's row of L: y on the slots before it (zero after), the Schur complement's root
    piv = ca.sqrt(ca.fmax(ca.dot(g, dz) + soft_p, 1e-300))
    La = [[_sel(ins[i], piv if c == i else y[c], L[i][c]) for c in range(i + 1)] for i in range(K)]
    # a drop: slot i >= kdrop takes slot i + 1 (past the end: a free slot)
    moved = []
    after = ca.SX(0)
    for k in range(K):
        after = ca.logic_or(after, drop[k])
        moved.append(after)  # moved[i]: kdrop <= i (and a partial step)

    def up(vals: list, free) -> list:
        return [_sel(moved[i], vals[i + 1] if i + 1 < K else free, vals[i]) for i in range(K)]

    def at(i: int, c: int) -> ca.SX:
        if i >= K:
            return ca.SX(0)
        return La[i][c]

    free_row = [[ca.SX(1.0) if c == K else ca.SX(0)] for c in range(K + 1)]  # row K (a free slot)
    Lb = []
    for i in range(K):
        row = []
        for c in range(i + 1):
            nxt_ic = at(i + 1, c) if i + 1 < K else ca.SX(0)
            nxt_diag = (La[i + 1][c + 1] if i + 1 < K else free_row[c + 1][0]) if c + 1 <= i + 1 else ca.SX(0)
            row.append(_sel(moved[c], nxt_diag, _sel(moved[i], nxt_ic, La[i][c])))
        Lb.append(row)
    # the dropped column's part below it, moved up with its rows: added back by a rank-one update
    colk = []
    for rr in range(K):
        v = ca.SX(0)
        for c in range(rr + 1):
            v = _sel(drop[c], La[rr][c], v)
        colk.append(v)
    x = [_sel(moved[i], colk[i + 1], 0.0) if i + 1 < K else ca.SX(0) for i in range(K)]
    Lc = _rank_one_update(Lb, x)
    lam2, occ2, sid2, sft2 = up(lam1, 0.0), up(occ1, 0.0), up(sid1, -1.0), up(sft1, 0.0)
    N2 = up(N1, ca.SX.zeros(n))

    def keep(new: ca.SX, old: ca.SX) -> ca.SX:
        return _sel(ok, new, old)

    inset_new = []
    dropped_sid = sum((_sel(drop[k], S["sid"][k], 0.0) for k in range(K)), ca.SX(0))
    any_drop = moved[-1]
    for s in range(2 * m):
        v = S["inset"][s]
        v = _sel(ca.logic_and(full, p == s), 1.0, v)
        v = _sel(ca.logic_and(any_drop, dropped_sid == s), 0.0, v)
        inset_new.append(keep(v, S["inset"][s]))
    out = dict(S)
    out.update({
        "z": keep(z - t * dz, z), "N": ca.vertcat(*[keep(N2[k], N[k]) for k in range(K)]),
        "L": _packed([[keep(Lc[i][c], L[i][c]) for c in range(i + 1)] for i in range(K)]),
        "lam": ca.vertcat(*[keep(lam2[k], S["lam"][k]) for k in range(K)]),
        "occ": ca.vertcat(*[keep(occ2[k], S["occ"][k]) for k in range(K)]),
        "sid": ca.vertcat(*[keep(sid2[k], S["sid"][k]) for k in range(K)]),
        "sft": ca.vertcat(*[keep(sft2[k], S["sft"][k]) for k in range(K)]),
        "inset": ca.vertcat(*inset_new),
    })
    out.update(_stepped(S, ok, bad, full, t))
    vec = ca.vertcat(*[out[name] for name, _ in state_layout(d)])
    return ca.Function("qpf_step", [st, data, soft], [vec, out["done"]], ["st", "data", "soft"], ["st_out", "done"])


@lru_cache(maxsize=32)
def _iterate_factored(d: QPDims) -> ca.Function:
    st, data, soft, _S, _D = _inputs(d)
    s1, _ = _step_factored(d)(st, data, soft)
    s2, done = _pick(d)(s1, data, soft)
    return ca.Function("qpf_iterate", [st, data, soft], ca.cse([s2, done]), ["st", "data", "soft"],
                       ["st_out", "done"])


@lru_cache(maxsize=32)
def qp_chain_factored_from(n: int, m: int, K: int | None = None) -> tuple[ca.Function, QPDims]:
    """``qp_run_from(st0, data, soft) -> st``: :func:`zmpguard.codegen.qp.qp_chain_from` on the
    factored state (:func:`factored_dims`), from a state of :func:`qp_warm_factored` or
    :func:`~zmpguard.codegen.qp.qp_initial_state`."""
    d = factored_dims(n, m, K)
    return _chain(d, _iterate_factored(d), start=True), d


def _set_layout(d: QPDims) -> list[tuple[str, int]]:
    """The warm start's active set while it is rebuilt: ``L`` (packed), the normals ``N``, the sides
    ``sid``, softness ``sft`` and bounds ``b`` of the slots, ``cnt`` slots in use, ``inset``."""
    K, n, m = d.K, d.n, d.m
    return [("L", K * (K + 1) // 2), ("N", K * n), ("sid", K), ("sft", K), ("b", K), ("cnt", 1), ("inset", 2 * m)]


@lru_cache(maxsize=32)
def _append(d: QPDims) -> ca.Function:
    """``(set, slot) -> set``: one slot of a previous active set offered to the set being rebuilt,
    ``slot = (normal (n), side, softness, bound, candidate, occupied)``. A candidate joins at slot
    ``cnt`` when its pivot, the Schur complement ``|g|^2 + soft - |L^-1 N g|^2``, exceeds
    ``TOL_D (1 + soft)`` (the test of :func:`zmpguard.codegen.qp._cholesky_keep`: a side that the new
    softness makes dependent on the ones before it leaves); an occupied slot that does not join
    leaves the set of active sides."""
    K, n, m = d.K, d.n, d.m
    lay = _set_layout(d)
    sv = ca.SX.sym("set", sum(k for _, k in lay))
    A = _split(sv, lay)
    sl = ca.SX.sym("slot", n + 5)
    g, sid, sf, b, cand, was = sl[:n], sl[n], sl[n + 1], sl[n + 2], sl[n + 3] > 0.5, sl[n + 4] > 0.5
    L = _lower(A["L"], K)
    N = [A["N"][k * n:(k + 1) * n] for k in range(K)]
    y = _forward(L, [ca.dot(N[k], g) for k in range(K)])
    acc = ca.dot(g, g) + sf - sum((yk * yk for yk in y), ca.SX(0))
    join = ca.logic_and(cand, acc > TOL_D * (1 + sf))
    here = [ca.logic_and(join, A["cnt"] == i) for i in range(K)]
    root = ca.sqrt(ca.fmax(acc, 1e-300))
    L1 = [[_sel(here[i], root if c == i else y[c], L[i][c]) for c in range(i + 1)] for i in range(K)]
    gone = ca.logic_and(was, ca.logic_not(join))
    out = {
        "L": _packed(L1), "N": ca.vertcat(*[_sel(here[k], g, N[k]) for k in range(K)]),
        "sid": ca.vertcat(*[_sel(here[k], sid, A["sid"][k]) for k in range(K)]),
        "sft": ca.vertcat(*[_sel(here[k], sf, A["sft"][k]) for k in range(K)]),
        "b": ca.vertcat(*[_sel(here[k], b, A["b"][k]) for k in range(K)]),
        "cnt": A["cnt"] + _sel(join, 1.0, 0.0),
        "inset": ca.vertcat(*[_sel(ca.logic_and(gone, sid == s), 0.0, A["inset"][s]) for s in range(2 * m)]),
    }
    return ca.Function("qpf_append", [sv, sl], ca.cse([ca.vertcat(*[out[k] for k, _ in lay])]))


def _empty_set(d: QPDims, inset: ca.MX) -> ca.MX:
    K, n = d.K, d.n
    L0 = ca.DM([1.0 if c == i else 0.0 for i in range(K) for c in range(i + 1)])
    return ca.vertcat(L0, ca.DM.zeros(K * n), -ca.DM.ones(K), ca.DM.zeros(2 * K + 1), inset)


@lru_cache(maxsize=32)
def _rebuild(d: QPDims) -> ca.Function:
    """``(slots (n + 5) x K, inset) -> set``: the set rebuilt from the previous slots in their order
    (:func:`_append` called ``K`` times in the generated loop)."""
    K, n = d.K, d.n
    app = _append(d)
    slots = ca.MX.sym("slots", n + 5, K)
    inset = ca.MX.sym("inset", 2 * d.m)
    acc = _empty_set(d, inset)
    for k in range(K):
        acc = app(acc, slots[:, k])
    return ca.Function("qpf_rebuild", [slots, inset], [acc])


@lru_cache(maxsize=32)
def qp_warm_factored(n: int, m: int, K: int | None = None, rounds: int = 1) -> ca.Function:
    """``qp_warm(st, data, soft) -> st0``: :func:`zmpguard.codegen.qp.qp_warm` for the factored state.

    The previous active set's multipliers for the new bounds ``b`` are ``lam = -Q^-1 b`` (two
    triangular solves with the state's ``L`` when the new softness of every active side is its old
    one; else ``L`` is rebuilt first, :func:`_rebuild`, a side the new softness makes dependent
    leaving). The sides with a negative multiplier leave (``rounds`` times at most, each a rebuild);
    the start is the minimum on what is left when every multiplier is then ``>= 0`` and every active
    side has a bound, else :func:`~zmpguard.codegen.qp.qp_initial_state`: the solver reaches the same
    optimum either way (see ``qp_warm``)."""
    d = factored_dims(n, m, K)
    K = d.K
    lay = state_layout(d)
    nst = sum(k for _, k in lay)
    slay = _set_layout(d)
    nset = sum(k for _, k in slay)
    rebuild = _rebuild(d)

    # the state's slots as the set (softness unchanged), and whether the new softness is the old one
    st = ca.SX.sym("st", nst)
    S = _split(st, lay)
    b, sf = ca.SX.sym("b", K), ca.SX.sym("sf", K)
    occ = [S["occ"][k] > 0.5 for k in range(K)]
    same = ca.SX(1)
    for k in range(K):
        same = ca.logic_and(same, ca.logic_or(ca.logic_not(occ[k]), sf[k] == S["sft"][k]))
    as_set = ca.vertcat(S["L"], S["N"], S["sid"], S["sft"], ca.vertcat(*[_sel(occ[k], b[k], 0.0) for k in range(K)]),
                        sum((_sel(occ[k], 1.0, 0.0) for k in range(K)), ca.SX(0)), S["inset"])
    slots = ca.vertcat(ca.reshape(S["N"], n, K), S["sid"].T, sf.T, b.T,
                       ca.horzcat(*[_sel(occ[k], 1.0, 0.0) for k in range(K)]),
                       ca.horzcat(*[_sel(occ[k], 1.0, 0.0) for k in range(K)]))
    prep = ca.Function("qpf_warm_prep", [st, b, sf], ca.cse([as_set, slots, _sel(same, 1.0, 0.0)]))

    # on a set: the multipliers, the slots with a negative one offered again without them
    sv = ca.SX.sym("set", nset)
    A = _split(sv, slay)
    L = _lower(A["L"], K)
    r = _backward(L, _forward(L, [A["b"][k] for k in range(K)]))  # lam = -r; zero on a free slot
    act = [A["cnt"] > k for k in range(K)]
    neg = [ca.logic_and(act[k], r[k] > 0) for k in range(K)]
    any_neg = sum((_sel(neg[k], 1.0, 0.0) for k in range(K)), ca.SX(0)) > 0.5
    one = lambda c: _sel(c, 1.0, 0.0)  # noqa: E731
    again = ca.vertcat(ca.reshape(A["N"], n, K), A["sid"].T, A["sft"].T, A["b"].T,
                       ca.horzcat(*[one(ca.logic_and(act[k], ca.logic_not(neg[k]))) for k in range(K)]),
                       ca.horzcat(*[one(act[k]) for k in range(K)]))
    # the start on the set, and whether it is one (dual feasible, finite bounds, something active)
    good = ca.SX(1)
    for k in range(K):
        fine = ca.logic_and(ca.logic_and(r[k] <= 0, r[k] > -0.5 * BIG), ca.fabs(A["b"][k]) < 0.5 * BIG)
        good = ca.logic_and(good, ca.logic_or(ca.logic_not(act[k]), fine))
    good = ca.logic_and(good, A["cnt"] > 0.5)
    N = [A["N"][k * n:(k + 1) * n] for k in range(K)]
    z = sum((_sel(act[k], r[k], 0.0) * N[k] for k in range(K)), ca.SX.zeros(n))  # -N^T lam
    warm = {"z": z, "N": A["N"], "L": A["L"], "lam": ca.vertcat(*[_sel(act[k], -r[k], 0.0) for k in range(K)]),
            "occ": ca.vertcat(*[one(act[k]) for k in range(K)]), "sid": A["sid"], "sft": A["sft"],
            "inset": A["inset"], "p": ca.SX(-1.0), "lam_p": ca.SX(0), "adding": ca.SX(0), "done": ca.SX(0),
            "infeasible": ca.SX(0), "iter_limit": ca.SX(0), "steps": ca.SX(0)}
    start = ca.Function("qpf_warm_start", [sv], ca.cse([ca.vertcat(*[warm[k] for k, _ in lay]), one(good),
                                                         one(any_neg), again]))

    # the gathers and branches (MX)
    off = state_offsets(d)
    st_m = ca.MX.sym("st", nst)
    data = ca.MX.sym("data", sum(k for _, k in _data_layout(d)))
    soft = ca.MX.sym("soft", m)
    sid = st_m[off["sid"][0]:off["sid"][0] + K]
    side = ca.fmin(ca.fmax(sid, 0), 2 * m - 1)
    row = side - m * (side >= m)
    bnd = data[m * n + side]  # hi_i, or lo_i for the side m + i (the data hold hi then lo)
    b_m = ca.if_else(sid < m, bnd, -bnd)
    set0, slots0, same_m = prep(st_m, b_m, soft[row])
    ins_m = st_m[off["inset"][0]:off["inset"][0] + 2 * m]
    s_set, s_slots, s_ins = ca.MX.sym("set", nset), ca.MX.sym("slots", n + 5, K), ca.MX.sym("inset", 2 * m)
    keep_set = ca.Function("qpf_keep_set", [s_set, s_slots, s_ins], [s_set])
    redo = ca.Function("qpf_redo_set", [s_set, s_slots, s_ins], [rebuild(s_slots, s_ins)])
    set1 = ca.Function.if_else("qpf_same_soft", keep_set, redo)(same_m, set0, slots0, ins_m)
    out = None
    cur = set1
    for rnd in range(rounds + 1):
        vec, good_m, neg_m, again_m = start(cur)
        if rnd == rounds:
            out = (vec, good_m)
            break
        ins_c = cur[nset - 2 * m:]
        cur = ca.Function.if_else(f"qpf_drop{rnd}", redo, keep_set)(neg_m, cur, again_m, ins_c)
    vec, good_m = out
    # a true selection: a refused start may hold inf or NaN, which c x + (1 - c) y would pass on
    res = ca.if_else(good_m > 0.5, vec, ca.DM(qp_initial_state(d)))
    return ca.Function("qpf_warm", [st_m, data, soft], [res], ["st", "data", "soft"], ["st0"])
