"""The relaxation's solver: :mod:`zmpguard.codegen.qp`'s Goldfarb-Idnani method on an updated factor.

The same method, picks and step lengths as :func:`zmpguard.codegen.qp.qp_chain` (the shared
:func:`~zmpguard.codegen.qp.qp_pick` and :func:`~zmpguard.codegen.qp.step_length`), over a state that
holds the lower Cholesky factor ``L`` of the active set's Gram matrix ``Q = N N^T + diag(soft)``
instead of ``Q``, with the occupied slots kept contiguous (slots ``0 .. cnt-1``; a free slot has a
zero normal and a unit row of ``L``). So no step factorises anything:

* a step solves ``Q r = N g`` by two triangular solves with ``L`` (O(K^2), :func:`_decide`);
* a full step appends the side (:func:`_add`): the new row of ``L`` is the forward solve's
  ``y = L^-1 N g`` and the pivot ``sqrt(g . dz + soft_p)`` (the step's own denominator, the Schur
  complement of the new side);
* a partial step drops slot ``k`` (:func:`_drop`): the slots after it move down one (``L`` loses row
  and column ``k``), and the rows below gain back column ``k``'s part by a rank-one update
  (``L' L'^T = L L^T + x x^T``, Givens rotations, :func:`_rank_one_update`).

Each of these is straight-line code of O(K^2 + K n), against O(K^3) for a step that factorises ``Q``,
and is generated for fewer slots too (:func:`factored_tiers`: a ``Switch`` on the slots in use takes
O(j^2 + j n) with the same result); the warm start (:func:`qp_warm_factored`) keeps ``L`` when
the softness is unchanged and otherwise re-factorises from the first slot that changed, one append
per slot in a nested chain. The chain of iterations is nested in blocks
(:data:`CHAIN_BLOCK`). Used by the lexicographic relaxation
(:func:`zmpguard.codegen.control.qp_lexicographic`); the feasible QP (phase 0) keeps
:func:`~zmpguard.codegen.qp.qp_chain`, so the controller's feasible steps are unchanged.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from zmpguard.codegen.qp import (BIG, PICKED, TOL_D, QPDims, data_layout, dropped_side, insertion_slots, nested_chain,
                                 qp_dims, qp_initial_state, qp_pick, qp_pick_lean, select, side_index, side_set_after,
                                 state_layout, state_offsets, step_length, stepped_scalars)
from zmpguard.runtime.params import offsets, split

__all__ = ["factored_dims", "qp_chain_factored_from", "qp_warm_factored", "CHAIN_BLOCK"]

#: the chain's iterations per block (:func:`zmpguard.codegen.qp.nested_chain`'s ``block``)
CHAIN_BLOCK = 12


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


def _decision_layout(d: QPDims) -> list[tuple[str, int]]:
    """What a step decides (:func:`_decide`): ``t`` its length, ``full`` (``p`` enters) or a partial
    step (``kdrop`` leaves), ``ok`` (not refused), ``r = Q^-1 N g`` and the forward solve's
    ``y = L^-1 N g``, the side's normal ``g``, softness ``soft_p`` and pivot ``piv``, the direction
    ``dz``."""
    K, n = d.K, d.n
    return [("t", 1), ("full", 1), ("ok", 1), ("kdrop", 1), ("r", K), ("y", K), ("g", n), ("soft_p", 1),
            ("piv", 1), ("dz", n)]


def factored_tiers(d: QPDims) -> list[int]:
    """The slot counts ``j`` a step is generated for (:func:`_decide`, :func:`_add`, :func:`_drop`):
    ``n + 2`` (the feasible QP's slots, :func:`~zmpguard.codegen.qp.qp_dims`) when below ``K``, and ``K``.
    A state with fewer than ``j`` slots in use takes the step of the least such ``j``: its slots from
    ``j`` on are free and stay free (a full step fills slot ``cnt < j``; a drop moves a free slot
    down), so the step on the first ``j`` slots is the step on all ``K`` (the free slots' normals and
    rows of ``L`` contribute exact zeros), at O(j^2 + j n) instead of O(K^2 + K n)."""
    return sorted({j for j in (d.n + 2,) if j < d.K} | {d.K})


@lru_cache(maxsize=64)
def _decide(d: QPDims, j: int | None = None) -> ca.Function:
    """``(st, side) -> dec``: the step's length and kind (:func:`~zmpguard.codegen.qp.step_length`
    with the solve by ``L``; O(j^2 + j n)) for a state with fewer than ``j`` slots in use (default
    ``K``; :func:`factored_tiers`); ``side = (g, bnd, soft_p)`` the side being added, as
    :func:`_side_of` gathers it."""
    n, K = d.n, d.K
    j = K if j is None else j
    st = ca.SX.sym("st", sum(k for _, k in state_layout(d)))
    S = split(st, state_layout(d))
    side = ca.SX.sym("side", n + 2)
    g, bnd, soft_p = side[:n], side[n], side[n + 1]
    N = [S["N"][k * n:(k + 1) * n] for k in range(j)]
    L = _lower(S["L"], j)
    occ = [S["occ"][k] > 0.5 for k in range(j)]
    fwd: dict = {}

    def solve(gv: ca.SX) -> tuple[list, list]:
        w = [ca.dot(N[k], gv) for k in range(j)]  # zero on a free slot (zero normal)
        fwd["y"] = _forward(L, w)  # zero on a free slot (unit row)
        return w, _backward(L, fwd["y"])

    _w, r, dz, _gg, full, t, kdrop, infeasible = step_length(n, N, None, occ, S["sft"][:j], S["lam"][:j], g, S["z"],
                                                              bnd, soft_p, S["lam_p"], solve=solve)
    overflow = ca.logic_and(full, S["occ"][K - 1] > 0.5)  # no free slot (the slots are contiguous)
    ok = ca.logic_not(ca.logic_or(infeasible, overflow))
    piv = ca.sqrt(ca.fmax(ca.dot(g, dz) + soft_p, 1e-300))  # the step's denominator: the Schur complement
    pad = [ca.SX(0)] * (K - j)  # the free slots': exact zeros
    dec = {"t": t, "full": full, "ok": ok, "kdrop": kdrop, "r": ca.vertcat(*r, *pad), "y": ca.vertcat(*fwd["y"], *pad),
           "g": g, "soft_p": soft_p, "piv": piv, "dz": dz}
    return ca.Function(f"qpf_decide{j}" if j < K else "qpf_decide", [st, side],
                       ca.cse([ca.vertcat(*[dec[k] for k, _ in _decision_layout(d)])]))


def _side_of(d: QPDims, st: ca.MX, data: ca.MX, soft: ca.MX) -> ca.MX:
    """``(g, bnd, soft_p)`` of the side ``p`` being added (side ``i < m``: ``g_i^T z <= hi_i``; side
    ``m + i``: ``-g_i^T z <= -lo_i``), gathered by index (MX): the numbers of
    :func:`zmpguard.codegen.qp._side`, which selects them by arithmetic over every row (O(m n))."""
    n, m = d.n, d.m
    p, row = side_index(st[state_offsets(d)["p"][0]], m)
    upper = p < m
    g_row = data[row * n + ca.DM(list(range(n)))]
    bnd = data[m * n + p]
    return ca.vertcat(ca.if_else(upper, g_row, -g_row), ca.if_else(upper, bnd, -bnd), soft[row])


def _moved(d: QPDims, S: dict, Dc: dict, drop: list) -> dict:
    """The state's ``z``, multipliers, side set and scalars after the step (``drop[k]``: slot ``k``
    leaves; one entry per slot the step may change, ``j``: the slots from ``j`` on are free and keep
    their zero multiplier); a refused step (``ok`` 0) leaves them as they were (and the slots stay: a
    refused step neither inserts nor drops)."""
    K, m = len(drop), d.m
    ok, full, t, r = Dc["ok"] > 0.5, Dc["full"] > 0.5, Dc["t"], Dc["r"]
    p = S["p"]

    def keep(new: ca.SX, old: ca.SX) -> ca.SX:
        return select(ok, new, old)

    occ = [S["occ"][k] > 0.5 for k in range(K)]
    lam = [keep(select(drop[k], 0.0, ca.fmax(select(occ[k], S["lam"][k] - t * r[k], 0.0), 0.0)), S["lam"][k])
           for k in range(K)] + [S["lam"][k] for k in range(K, d.K)]
    any_drop, dropped_sid = dropped_side(drop, S["sid"])
    inset = [keep(v, S["inset"][s]) for s, v in enumerate(side_set_after(S["inset"], full, p, any_drop, dropped_sid))]
    out = dict(S)
    out.update({"z": keep(S["z"] - t * Dc["dz"], S["z"]), "lam": lam, "inset": ca.vertcat(*inset)})
    out.update(stepped_scalars(S, ok, ca.logic_not(ok), full, t))
    return out


def _state_out(d: QPDims, out: dict) -> ca.SX:
    return ca.vertcat(*[ca.vertcat(*out[k]) if isinstance(out[k], list) else out[k] for k, _ in state_layout(d)])


def _step_inputs(d: QPDims) -> tuple[ca.SX, ca.SX, dict, dict]:
    st = ca.SX.sym("st", sum(k for _, k in state_layout(d)))
    dec = ca.SX.sym("dec", sum(k for _, k in _decision_layout(d)))
    return st, dec, split(st, state_layout(d)), split(dec, _decision_layout(d))


def _slots_after(d: QPDims, S: dict, out: dict, j: int) -> None:
    """The slots from ``j`` on passed through unchanged (free slots of a step on the first ``j``)."""
    n, K = d.n, d.K
    out["L"] = ca.vertcat(out["L"], S["L"][j * (j + 1) // 2:])
    out["N"] = out["N"] + [S["N"][k * n:(k + 1) * n] for k in range(j, K)]
    for key in ("occ", "sid", "sft"):
        out[key] = out[key] + [S[key][k] for k in range(j, K)]


@lru_cache(maxsize=64)
def _add(d: QPDims, j: int | None = None) -> ca.Function:
    """``(st, dec) -> st``: a full step (``p`` enters the first free slot ``cnt``; the new row of ``L``
    is ``y`` and the pivot) or a refused one: O(j^2 + j n) selections, no arithmetic on ``L``, for a
    state with fewer than ``j`` slots in use (default ``K``; :func:`factored_tiers`)."""
    n, K = d.n, d.K
    j = K if j is None else j
    st, dec, S, Dc = _step_inputs(d)
    occ = [S["occ"][k] > 0.5 for k in range(j)]
    ins, _overflow = insertion_slots(occ, ca.logic_and(Dc["full"] > 0.5, Dc["ok"] > 0.5))
    out = _moved(d, S, Dc, [ca.SX(0)] * j)
    out["lam"] = [select(ins[k], S["lam_p"] + Dc["t"], out["lam"][k]) for k in range(j)] + out["lam"][j:]
    L = _lower(S["L"], j)
    y, g = Dc["y"], Dc["g"]
    out["L"] = _packed([[select(ins[i], Dc["piv"] if c == i else y[c], L[i][c]) for c in range(i + 1)]
                        for i in range(j)])
    out["N"] = [select(ins[k], g, S["N"][k * n:(k + 1) * n]) for k in range(j)]
    out["occ"] = [select(ins[k], 1.0, S["occ"][k]) for k in range(j)]
    out["sid"] = [select(ins[k], S["p"], S["sid"][k]) for k in range(j)]
    out["sft"] = [select(ins[k], Dc["soft_p"], S["sft"][k]) for k in range(j)]
    _slots_after(d, S, out, j)
    return ca.Function(f"qpf_add{j}" if j < K else "qpf_add", [st, dec], ca.cse([_state_out(d, out)]))


@lru_cache(maxsize=64)
def _drop(d: QPDims, j: int | None = None) -> ca.Function:
    """``(st, dec) -> st``: a partial step, slot ``kdrop`` leaves. The slots after it move down one
    (``L`` loses row and column ``kdrop``) and the rows below gain back that column's part by a
    rank-one update (:func:`_rank_one_update`): ``L' L'^T`` is the Gram matrix of the slots left.
    O(j^2 + j n) for a state with fewer than ``j`` slots in use (default ``K``; :func:`factored_tiers`):
    slot ``j - 1`` takes a free slot."""
    n, Kd = d.n, d.K
    K = Kd if j is None else j  # the slots the step reads and changes
    st, dec, S, Dc = _step_inputs(d)
    drop = [Dc["kdrop"] == k for k in range(K)]
    out = _moved(d, S, Dc, drop)
    moved = [Dc["kdrop"] <= i for i in range(K)]  # slot i takes slot i + 1 (past the end: a free slot)

    def up(vals: list, free) -> list:
        return [select(moved[i], vals[i + 1] if i + 1 < K else free, vals[i]) for i in range(K)]

    L = _lower(S["L"], K)

    def at(i: int, c: int) -> ca.SX:  # L and a free row K after it
        return L[i][c] if i < K else ca.SX(1.0 if c == K else 0.0)

    Lb = [[select(moved[c], at(i + 1, c + 1), select(moved[i], at(i + 1, c), L[i][c])) for c in range(i + 1)]
          for i in range(K)]
    colk = []  # column kdrop of L
    for rr in range(K):
        v = ca.SX(0)
        for c in range(rr + 1):
            v = select(drop[c], L[rr][c], v)
        colk.append(v)
    x = [select(moved[i], colk[i + 1], 0.0) if i + 1 < K else ca.SX(0) for i in range(K)]
    out["L"] = _packed(_rank_one_update(Lb, x))
    out["lam"] = up(out["lam"], 0.0)
    out["N"] = up([S["N"][k * n:(k + 1) * n] for k in range(K)], ca.SX.zeros(n))
    out["occ"] = up([S["occ"][k] for k in range(K)], 0.0)
    out["sid"] = up([S["sid"][k] for k in range(K)], -1.0)
    out["sft"] = up([S["sft"][k] for k in range(K)], 0.0)
    out["lam"] = out["lam"] + [S["lam"][k] for k in range(K, Kd)]
    _slots_after(d, S, out, K)
    return ca.Function(f"qpf_drop{K}" if K < Kd else "qpf_drop", [st, dec], ca.cse([_state_out(d, out)]))


def _partial(d: QPDims, dec: ca.MX) -> ca.MX:
    """Whether the decision ``dec`` is a partial step (taken, not full): a slot leaves."""
    off = offsets(_decision_layout(d))
    return ca.logic_and(dec[off["ok"][0]] > 0.5, dec[off["full"][0]] < 0.5)


@lru_cache(maxsize=32)
def _pick_of(d: QPDims, pattern: tuple | None = None, live: tuple | None = None) -> ca.Function:
    """The pick: :func:`~zmpguard.codegen.qp.qp_pick`, or given the rows' structural zeros ``pattern``
    or the sides that can be violated ``live``, :func:`~zmpguard.codegen.qp.qp_pick_lean` (the same
    side, fewer operations). Its SX core returns only the scalars a pick changes (:data:`~zmpguard.codegen.qp.PICKED`) and
    an inlined MX wrapper writes them into the state, in place in the iteration (whose state before
    the pick is not needed after it): the pick's work is the side's search, not the copy of the
    state, element by element, that an SX function's full output is (about four instructions for each
    of the state's ``K (K + 1) / 2 + K n + ...`` numbers)."""
    pick = qp_pick(d) if pattern is None and live is None else qp_pick_lean(d, pattern, live)
    off = state_offsets(d)
    o = off[PICKED[0]][0]
    assert [off[k][0] for k in PICKED] == list(range(o, o + len(PICKED)))
    st, data, soft = (ca.SX.sym(nm, pick.size1_in(i)) for i, nm in enumerate(("st", "data", "soft")))
    s1, done = pick(st, data, soft)
    core = ca.Function(f"{pick.name()}_core", [st, data, soft], ca.cse([s1[o:o + len(PICKED)], done]))
    st_m, data_m, soft_m = (ca.MX.sym(nm, pick.size1_in(i)) for i, nm in enumerate(("st", "data", "soft")))
    small, done_m = core(st_m, data_m, soft_m)
    out = ca.MX(st_m)
    out[o:o + len(PICKED)] = small  # in place where the caller's state is not needed after (the iteration's)
    return ca.Function(pick.name(), [st_m, data_m, soft_m], [out, done_m], ["st", "data", "soft"],
                       ["st_out", "done"], {"always_inline": True})


@lru_cache(maxsize=32)
def _iterate_factored(d: QPDims, pattern: tuple | None = None, live: tuple | None = None) -> ca.Function:
    """One iteration: the step, then the pick of the next side (:func:`_pick_of`). The step is
    :func:`_decide`, then :func:`_drop` (a partial step) or :func:`_add` (a full or a refused one), each
    on the least tier of :func:`factored_tiers` above the slots in use (``Switch`` es on the occupancy,
    the slots being contiguous: only the one needed runs)."""
    lay = state_layout(d)
    st = ca.MX.sym("st", sum(k for _, k in lay))
    data = ca.MX.sym("data", sum(k for _, k in data_layout(d)))
    soft = ca.MX.sym("soft", d.m)
    side = _side_of(d, st, data, soft)
    tiers = factored_tiers(d)
    o = state_offsets(d)["occ"][0]
    tier = sum((st[o + j - 1] > 0.5 for j in tiers[:-1]), ca.MX(0))  # slot j - 1 in use: j slots do not suffice
    # two Switches (the decision of the tier, then its add or drop) called here, in the inlined iteration:
    # each writes straight into the chain level's work (a function around them copies the state once more)
    decide = (_decide(d, d.K) if len(tiers) == 1 else
              ca.Function.conditional("qpf_decide_tier", [_decide(d, j) for j in tiers[:-1]], _decide(d, d.K)))
    dec = decide(st, side) if len(tiers) == 1 else decide(tier, st, side)
    steps = [f for j in tiers for f in (_add(d, j), _drop(d, j))]
    s1 = ca.Function.conditional("qpf_apply", steps[:-1], steps[-1])(2 * tier + _partial(d, dec), st, dec)
    s2, done = _pick_of(d, pattern, live)(s1, data, soft)
    # inlined into the chain's levels: no copy of the state on the way out
    return ca.Function("qpf_iterate", [st, data, soft], [s2, done], ["st", "data", "soft"], ["st_out", "done"],
                       {"always_inline": True})


@lru_cache(maxsize=32)
def qp_chain_factored_from(n: int, m: int, K: int | None = None, pattern: tuple | None = None,
                           live: tuple | None = None) -> tuple[ca.Function, QPDims]:
    """``qp_run_from(st0, data, soft) -> st``: the solver's chain on the factored state
    (:func:`factored_dims`), from a state of :func:`qp_warm_factored` or
    :func:`~zmpguard.codegen.qp.qp_initial_state`. ``pattern``, ``live``: the rows' structural zeros
    and the sides that can be violated in every ``data`` (:func:`~zmpguard.codegen.qp.qp_pick_lean`;
    the same result)."""
    d = factored_dims(n, m, K)
    return nested_chain(d, _iterate_factored(d, pattern, live), pick=_pick_of(d, pattern, live), start=True,
                        block=CHAIN_BLOCK), d


def _set_layout(d: QPDims) -> list[tuple[str, int]]:
    """The warm start's active set while it is rebuilt: ``L`` (packed), the normals ``N``, the sides
    ``sid``, softness ``sft`` and bounds ``b`` of the slots, ``cnt`` slots in use, ``inset``."""
    K, n, m = d.K, d.n, d.m
    return [("L", K * (K + 1) // 2), ("N", K * n), ("sid", K), ("sft", K), ("b", K), ("cnt", 1), ("inset", 2 * m)]


@lru_cache(maxsize=64)
def _append(d: QPDims, j: int | None = None) -> ca.Function:
    """``(set, g, sid, sf, b, cand, was) -> set``: one slot of a previous active set offered to the set
    being rebuilt (its normal, side, softness, bound; ``cand``: it may join, ``was``: it was active).
    A candidate joins at slot ``cnt`` when its pivot, the Schur complement
    ``|g|^2 + sf - |L^-1 N g|^2``, exceeds ``TOL_D (1 + sf)`` (a side that the new softness makes
    dependent on the ones before it leaves); a side that was active and does not join leaves the set of active sides.
    ``j``: for a set with fewer than ``j`` slots in use (default ``K``; :func:`factored_tiers`), on its
    first ``j`` slots (the free ones add exact zeros to the solve), the others passed through."""
    Kd, n, m = d.K, d.n, d.m
    K = Kd if j is None else j  # the slots read and changed
    lay = _set_layout(d)
    sv = ca.SX.sym("set", sum(k for _, k in lay))
    A = split(sv, lay)
    g = ca.SX.sym("g", n)
    sid, sf, b, cand_v, was_v = (ca.SX.sym(nm) for nm in ("sid", "sf", "b", "cand", "was"))
    cand, was = cand_v > 0.5, was_v > 0.5
    L = _lower(A["L"], K)
    N = [A["N"][k * n:(k + 1) * n] for k in range(K)]
    y = _forward(L, [ca.dot(N[k], g) for k in range(K)])
    acc = ca.dot(g, g) + sf - sum((yk * yk for yk in y), ca.SX(0))
    join = ca.logic_and(cand, acc > TOL_D * (1 + sf))
    here = [ca.logic_and(join, A["cnt"] == i) for i in range(K)]
    root = ca.sqrt(ca.fmax(acc, 1e-300))
    L1 = [[select(here[i], root if c == i else y[c], L[i][c]) for c in range(i + 1)] for i in range(K)]
    gone = ca.logic_and(was, ca.logic_not(join))

    def slots(key: str, v: ca.SX) -> ca.SX:
        return ca.vertcat(*[select(here[k], v, A[key][k]) for k in range(K)], A[key][K:])

    out = {
        "L": ca.vertcat(_packed(L1), A["L"][K * (K + 1) // 2:]),
        "N": ca.vertcat(*[select(here[k], g, N[k]) for k in range(K)], A["N"][K * n:]),
        "sid": slots("sid", sid), "sft": slots("sft", sf), "b": slots("b", b),
        "cnt": A["cnt"] + select(join, 1.0, 0.0),
        "inset": ca.vertcat(*[select(ca.logic_and(gone, sid == s), 0.0, A["inset"][s]) for s in range(2 * m)]),
    }
    return ca.Function(f"qpf_append{K}" if K < Kd else "qpf_append", [sv, g, sid, sf, b, cand_v, was_v],
                       ca.cse([ca.vertcat(*[out[k] for k, _ in lay])]))


@lru_cache(maxsize=32)
def _rebuild(d: QPDims) -> ca.Function:
    """``(set, N, sid, sf, b, cand, was, cnt, j) -> set``: the set rebuilt from its slot ``j`` on: the
    slots before ``j`` kept as they are (their rows of ``L`` do not depend on the later ones), the rest
    cleared, then the previous slots ``j .. cnt - 1`` offered again in their order (:func:`_append`;
    ``N, sid, sf, b, cand, was`` the previous slots' data, slot-major). A nested chain entered at
    level ``j`` (a ``Switch``), so only the appends needed run."""
    K, n, m = d.K, d.n, d.m
    lay = _set_layout(d)
    nset = sum(k for _, k in lay)
    tiers = factored_tiers(d)
    # the set cut at slot j (SX)
    sv, jv = ca.SX.sym("set", nset), ca.SX.sym("j")
    A = split(sv, lay)
    L = _lower(A["L"], K)
    cut = [jv <= i for i in range(K)]
    out = {"L": _packed([[select(cut[i], 1.0 if c == i else 0.0, L[i][c]) for c in range(i + 1)] for i in range(K)]),
           "N": ca.vertcat(*[select(cut[k], ca.SX.zeros(n), A["N"][k * n:(k + 1) * n]) for k in range(K)]),
           "sid": ca.vertcat(*[select(cut[k], -1.0, A["sid"][k]) for k in range(K)]),
           "sft": ca.vertcat(*[select(cut[k], 0.0, A["sft"][k]) for k in range(K)]),
           "b": ca.vertcat(*[select(cut[k], 0.0, A["b"][k]) for k in range(K)]),
           "cnt": ca.fmin(jv, A["cnt"]), "inset": A["inset"]}
    cut_f = ca.Function("qpf_cut", [sv, jv], ca.cse([ca.vertcat(*[out[k] for k, _ in lay])]))

    def syms() -> list[ca.MX]:
        return [ca.MX.sym("set", nset)] + [ca.MX.sym(nm, size) for nm, size in
                                           (("N", K * n), ("sid", K), ("sf", K), ("b", K), ("cand", K),
                                            ("was", K), ("cnt", 1))]

    args = syms()
    done = ca.Function("qpf_set_done", args, [args[0]])
    levels = [done]  # levels[K - k]: slots k .. cnt - 1 still to offer
    for k in reversed(range(K)):
        args = syms()
        acc, N, sid, sf, b, cand, was, _cnt = args
        # at level k at most k slots are in use (one append per level from the cut on): k + 1 suffice
        app = _append(d, min(t for t in tiers if t > k))
        more = ca.Function(f"qpf_offer{k}", args, [levels[-1](app(acc, N[k * n:(k + 1) * n], sid[k], sf[k], b[k],
                                                                       cand[k], was[k]), *args[1:])])
        args = syms()
        levels.append(ca.Function(f"qpf_from{k}", args,
                                  [ca.Function.if_else(f"qpf_more{k}", more, done)(args[-1] > k, *args)]))
    entry = ca.Function.conditional("qpf_enter", levels[:0:-1], done)  # case k: levels[K - k]
    args = syms()
    jm = ca.MX.sym("j")
    return ca.Function("qpf_rebuild", [args[0], *args[1:], jm], [entry(jm, cut_f(args[0], jm), *args[1:])])


@lru_cache(maxsize=32)
def qp_warm_factored(n: int, m: int, K: int | None = None, rounds: int = 1) -> ca.Function:
    """``qp_warm(st, data, soft) -> st0``: the warm start of the relaxation's solves, on the factored state.

    The previous active set's multipliers for the new bounds ``b`` are ``lam = -Q^-1 b`` (two
    triangular solves with the state's ``L`` when the new softness of every active side is its old
    one; else ``L`` is rebuilt first, :func:`_rebuild`, a side the new softness makes dependent
    leaving). The sides with a negative multiplier leave (``rounds`` times at most, each a rebuild);
    the start is the minimum on what is left when every multiplier is then ``>= 0`` and every active
    side has a bound, else :func:`~zmpguard.codegen.qp.qp_initial_state`: the solver reaches the same
    optimum either way."""
    d = factored_dims(n, m, K)
    K = d.K
    lay = state_layout(d)
    nst = sum(k for _, k in lay)
    slay = _set_layout(d)
    nset = sum(k for _, k in slay)
    rebuild = _rebuild(d)

    # the first active slot whose softness changes (K: none, L is kept); the bounds of the active slots
    occ_s, sft_s, sf_s, b_s = (ca.SX.sym(nm, K) for nm in ("occ", "sft", "sf", "b"))
    occ = [occ_s[k] > 0.5 for k in range(K)]
    first = ca.SX(K)
    for k in reversed(range(K)):
        first = select(ca.logic_and(occ[k], sf_s[k] != sft_s[k]), k, first)
    flags = ca.Function("qpf_warm_flags", [occ_s, sft_s, sf_s, b_s], ca.cse([
        ca.vertcat(*[select(occ[k], b_s[k], 0.0) for k in range(K)]),
        sum((select(occ[k], 1.0, 0.0) for k in range(K)), ca.SX(0)), first]))

    # on a set: the multipliers, which are negative, and the start (z, lam) with whether it is one
    # (dual feasible, finite bounds, something active)
    sv = ca.SX.sym("set", nset)
    A = split(sv, slay)
    lp, Nv, bv, cnt = A["L"], A["N"], A["b"], A["cnt"]
    L = _lower(lp, K)
    r = _backward(L, _forward(L, [bv[k] for k in range(K)]))  # lam = -r; zero on a free slot
    act = [cnt > k for k in range(K)]
    neg = [ca.logic_and(act[k], r[k] > 0) for k in range(K)]
    any_neg = sum((select(neg[k], 1.0, 0.0) for k in range(K)), ca.SX(0)) > 0.5
    good = ca.SX(1)
    for k in range(K):
        fine = ca.logic_and(ca.logic_and(r[k] <= 0, r[k] > -0.5 * BIG), ca.fabs(bv[k]) < 0.5 * BIG)
        good = ca.logic_and(good, ca.logic_or(ca.logic_not(act[k]), fine))
    good = ca.logic_and(good, cnt > 0.5)
    z = sum((select(act[k], r[k], 0.0) * Nv[k * n:(k + 1) * n] for k in range(K)), ca.SX.zeros(n))  # -N^T lam
    one = lambda c: select(c, 1.0, 0.0)  # noqa: E731
    first_neg = ca.SX(K)
    for k in reversed(range(K)):
        first_neg = select(neg[k], k, first_neg)
    start = ca.Function("qpf_warm_start", [sv], ca.cse([
        z, ca.vertcat(*[select(act[k], -r[k], 0.0) for k in range(K)]), ca.vertcat(*[one(a) for a in act]),
        ca.vertcat(*[one(ca.logic_and(act[k], ca.logic_not(neg[k]))) for k in range(K)]), one(any_neg), one(good),
        first_neg]))

    # the gathers and branches (MX)
    off = state_offsets(d)
    so = offsets(slay)
    st_m = ca.MX.sym("st", nst)
    data = ca.MX.sym("data", sum(k for _, k in data_layout(d)))
    soft = ca.MX.sym("soft", m)

    def part(v: ca.MX, o: int, size: int) -> ca.MX:
        return v[o:o + size]

    def of_state(name: str) -> ca.MX:
        return part(st_m, *off[name])

    def of_set(v: ca.MX, name: str) -> ca.MX:
        return part(v, *so[name])

    sid = of_state("sid")
    side, row = side_index(sid, m)
    bnd = data[m * n + side]  # hi_i, or lo_i for the side m + i (the data hold hi then lo)
    b_m = ca.if_else(side < m, bnd, -bnd)
    sf_m = soft[row]
    bocc_m, cnt_m, first_m = flags(of_state("occ"), of_state("sft"), sf_m, b_m)
    set0 = ca.vertcat(of_state("L"), of_state("N"), sid, of_state("sft"), bocc_m, cnt_m, of_state("inset"))
    args = [ca.MX.sym("set", nset), ca.MX.sym("N", K * n), ca.MX.sym("sid", K), ca.MX.sym("sf", K),
            ca.MX.sym("b", K), ca.MX.sym("cand", K), ca.MX.sym("was", K), ca.MX.sym("cnt"), ca.MX.sym("j")]
    keep_set = ca.Function("qpf_keep_set", args, [args[0]])
    redo = ca.Function("qpf_redo_set", args, [rebuild(*args)])
    occ_m = of_state("occ")
    cur = ca.Function.if_else("qpf_same_soft", keep_set, redo)(first_m > K - 0.5, set0, of_state("N"), sid, sf_m, b_m,
                                                              occ_m, occ_m, cnt_m, first_m)
    for rnd in range(rounds + 1):
        z_m, lam_m, act_m, cand_m, neg_m, good_m, jneg_m = start(cur)
        if rnd == rounds:
            break
        cur = ca.Function.if_else(f"qpf_drop{rnd}", redo, keep_set)(
            neg_m, cur, of_set(cur, "N"), of_set(cur, "sid"), of_set(cur, "sft"), of_set(cur, "b"), cand_m, act_m,
            of_set(cur, "cnt"), jneg_m)
    parts = {"z": z_m, "N": of_set(cur, "N"), "L": of_set(cur, "L"), "lam": lam_m, "occ": act_m,
             "sid": of_set(cur, "sid"), "sft": of_set(cur, "sft"), "inset": of_set(cur, "inset")}
    tail = {"p": -1.0}
    vec = ca.vertcat(*[parts[k] if k in parts else ca.DM([tail.get(k, 0.0)] * size) for k, size in lay])
    # a true selection (a refused start may hold inf or NaN, which c x + (1 - c) y would pass on), and a
    # branch: only the start taken is written, not both of them and their sum
    v_m = ca.MX.sym("start", nst)
    taken = ca.Function("qpf_warm_taken", [v_m], [v_m])
    cold = ca.Function("qpf_warm_cold", [v_m], [ca.DM(qp_initial_state(d))])
    res = ca.Function.if_else("qpf_warm_good", taken, cold)(good_m > 0.5, vec)
    return ca.Function("qpf_warm", [st_m, data, soft], [res], ["st", "data", "soft"], ["st0"])
