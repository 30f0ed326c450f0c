"""A small exact QP for the generated controller: the Goldfarb-Idnani dual active-set method.

Problem (a least-distance problem, the form the corrective control takes after
scaling ``z = W^-1 (u - u0)``)::

    min 1/2 |z|^2 + 1/2 sum_i s_i^2 / soft_i   s.t.   lo_i - s_i <= g_i^T z <= hi_i + s_i

over ``m`` rows ``g_i`` (unit length), where a row with ``soft_i = 0`` is hard
(``s_i = 0``) and a row with ``soft_i > 0`` may be relaxed at the cost
``s_i^2 / soft_i``. Each row is two one-sided conditions ("sides"): side ``i``
is ``g_i^T z <= hi_i``, side ``m + i`` is ``-g_i^T z <= -lo_i``.

Method (Goldfarb and Idnani 1983, for the identity Hessian): start at the
unconstrained minimum ``z = 0``; repeatedly pick the most violated side ``p``
and move along the dual direction until it holds (a full step: ``p`` joins
the active set) or an active multiplier reaches zero first (a partial step:
that side leaves and the step continues). Every iterate is dual feasible, so
the first iterate with no violated side is the exact optimum, and a violated
side whose normal lies in the span of the active hard sides with no multiplier
to give way proves the problem infeasible. A soft side owns a slack coordinate
of its own, which enters only as ``soft`` on the diagonal of the active set's
Gram matrix ``Q = N N^T + diag(soft)``; so a soft side never makes the problem
infeasible.

Implementation: one iteration is two CasADi SX functions, ``pick`` (violations
and the most violated side, O(m n)) and ``step`` (Gram update, Cholesky of the
K x K Gram matrix, the step), over a fixed-size state (``K`` slots for the
active set). ``solve`` chains them in MX with short-circuit ``if_else``
(CasADi ``Switch``), so the generated C returns as soon as the optimum is
found: the cost is that of the iterations actually taken, there is no
allocation, and at most ``max_iter`` iterations run (the state then says
``infeasible`` with ``iter_limit``).

The lexicographic relaxation's sequence of problems over the same rows uses the same method on an
updated Cholesky factor, with warm starts (:mod:`zmpguard.codegen.qp_factor`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import casadi as ca

from zmpguard.runtime.params import offsets, split

__all__ = ["QPDims", "qp_dims", "PICKED", "state_layout", "state_offsets", "qp_chain",
           "qp_chain_used", "qp_solver",
           "qp_initial_state", "qp_certificate", "BIG", "TOL_V",
           # the method's pieces, shared with the updated-factor solver (zmpguard.codegen.qp_factor)
           "select", "data_layout", "qp_pick", "qp_pick_lean", "step_length", "insertion_slots", "stepped_scalars", "nested_chain",
           "dropped_side", "side_set_after", "side_index"]

#: stands for "no bound" (finite: no inf or NaN reaches the generated code)
BIG = 1.0e15
#: a side counts as violated when g^T z - hi > TOL_V (1 + |hi|)
TOL_V = 1.0e-10
#: a step direction with |P g|^2 below this (rows are unit length) is null
TOL_D = 1.0e-9
#: an active hard side off its bound by more than TOL_A (1 + |bound|) at the end: refused
TOL_A = 1.0e-7
#: a dual component below this does not block a step
TOL_R = 1.0e-12


@dataclass(frozen=True)
class QPDims:
    """``n`` variables, ``m`` rows, ``K`` active-set slots, ``max_iter`` iterations;
    ``used``: the state of :func:`qp_chain_used` (no stored normals or Gram matrix); ``factored``: the
    state of :mod:`zmpguard.codegen.qp_factor` (the Gram matrix's Cholesky factor instead of it)."""

    n: int
    m: int
    K: int
    max_iter: int
    used: bool = False
    factored: bool = False


def qp_dims(n: int, m: int, used: bool = False, max_iter: int | None = None, K: int | None = None,
            factored: bool = False) -> QPDims:
    """Slots for at most ``n`` hard plus two soft active sides (or ``K``: a problem with more soft
    sides, at most one active side per row, so ``K <= m``), and enough iterations for every side to
    enter and leave about once (or ``max_iter``: a QP over some of a larger problem's rows, the
    others off, keeps the larger one's limit and so its result)."""
    K = min(n + 2, m) if K is None else min(int(K), m)
    return QPDims(n, m, K, 3 * K + 6 if max_iter is None else int(max_iter), used, factored)


#: the state's entries a pick changes, in their order in :func:`state_layout` (where they are contiguous)
PICKED = ("p", "lam_p", "adding", "done", "infeasible")


def state_layout(d: QPDims) -> list[tuple[str, int]]:
    """Layout of the solver state vector.

    ``z`` the iterate; ``N`` the active normals (slot k: entries ``k*n .. k*n+n-1``);
    ``Q`` the Gram matrix of the slots (row-major K x K; ``factored``: ``L`` its lower Cholesky factor,
    rows packed, ``L_ic`` at ``i (i + 1) / 2 + c``); ``lam`` multipliers, ``occ`` slot
    used, ``sid`` side index (-1 when free), ``sft`` softness of the slots;
    ``inset`` side is active (2m); ``p`` the side being added (-1 none), ``lam_p``
    its multiplier; flags ``adding``, ``done``, ``infeasible``, ``iter_limit``; ``steps``
    the number of active-set changes."""
    n, K, m = d.n, d.K, d.m
    if d.used:  # qp_chain_used: the normals and the Gram matrix are rebuilt from data; ``hw`` slots in use
        return [("z", n), ("lam", K), ("occ", K), ("sid", K), ("sft", K), ("inset", 2 * m), ("hw", 1),
                ("opt", 1), ("p", 1), ("lam_p", 1), ("adding", 1), ("done", 1), ("infeasible", 1), ("iter_limit", 1),
                ("steps", 1)]
    gram = ("L", K * (K + 1) // 2) if d.factored else ("Q", K * K)
    return [("z", n), ("N", K * n), gram, ("lam", K), ("occ", K), ("sid", K), ("sft", K),
            ("inset", 2 * m), ("p", 1), ("lam_p", 1), ("adding", 1), ("done", 1), ("infeasible", 1),
            ("iter_limit", 1), ("steps", 1)]


def state_offsets(d: QPDims) -> dict[str, tuple[int, int]]:
    """name -> (offset, size) in the solver state."""
    return offsets(state_layout(d))


def qp_initial_state(d: QPDims) -> list[float]:
    """The state at ``z = 0`` with an empty active set."""
    out: list[float] = []
    for name, size in state_layout(d):
        if name == "Q":
            out += [1.0 if i % (d.K + 1) == 0 else 0.0 for i in range(size)]
        elif name == "L":
            out += [1.0 if c == i else 0.0 for i in range(d.K) for c in range(i + 1)]
        elif name in ("sid", "p"):
            out += [-1.0] * size
        else:
            out += [0.0] * size
    return out


def select(c: ca.SX, x, y) -> ca.SX:
    """``c ? x : y`` for c exactly 0 or 1, as arithmetic (``c x + (1 - c) y`` is exact
    for finite x, y): straight-line code, which C compilers digest far faster than
    thousands of conditional expressions."""
    c = ca.SX(c) if not isinstance(c, ca.SX) else c
    return c * x + (1 - c) * y


def data_layout(d: QPDims) -> list[tuple[str, int]]:
    """``G`` rows (row-major m x n), ``hi``, ``lo`` (m each); the softness ``soft`` (m)
    is a separate argument, so that the relaxation phases share one ``data`` vector."""
    return [("G", d.m * d.n), ("hi", d.m), ("lo", d.m)]


def _inputs(d: QPDims) -> tuple[ca.SX, ca.SX, ca.SX, dict[str, ca.SX], dict[str, ca.SX]]:
    """Symbols ``st``, ``data``, ``soft`` of one iteration and their split."""
    st = ca.SX.sym("st", sum(k for _, k in state_layout(d)))
    data = ca.SX.sym("data", sum(k for _, k in data_layout(d)))
    soft = ca.SX.sym("soft", d.m)
    D = split(data, data_layout(d))
    D["soft"] = soft
    return st, data, soft, split(st, state_layout(d)), D


def _picked(S: dict[str, ca.SX], best: ca.SX, idx: ca.SX, worst_active: ca.SX) -> tuple[dict[str, ca.SX], ca.SX]:
    """The state after a pick that found the most violated side ``idx`` (by ``best``) and
    ``worst_active``, the largest violation of an active hard side: ``(out, done)``.

    While a side is being added (a partial step was taken) it stays the side; else the side
    found is, when violated by more than ``TOL_V``, and with none the QP is done, refused as
    infeasible if an active hard side has drifted off its bound. A state already done passes
    unchanged. Shared by :func:`qp_pick` and :func:`qp_pick_lean`, so both decide alike.
    """
    found = best > TOL_V
    adding = S["adding"] > 0.5
    p = select(adding, S["p"], select(found, idx, -1.0))
    lam_p = select(adding, S["lam_p"], 0.0)
    done = ca.logic_and(ca.logic_not(adding), ca.logic_not(found))
    # rounding in a nearly dependent active set shows here: refuse rather than return it
    broken = ca.logic_and(done, worst_active > TOL_A)
    out = dict(S)
    out["p"], out["lam_p"], out["adding"], out["done"] = p, lam_p, select(done, 0.0, 1.0), done
    out["infeasible"] = select(broken, 1.0, S["infeasible"])
    # a state that a refused step marked done passes unchanged
    was_done = S["done"] > 0.5
    for k in PICKED:
        out[k] = select(was_done, S[k], out[k])
    return out, ca.logic_or(was_done, done)


@lru_cache(maxsize=32)
def qp_pick(d: QPDims) -> ca.Function:
    """``qp_pick(st, data, soft) -> (st_out, done)``: the pick of the next side over every side.

    Each side's violation scaled by its bound, ``(g_i^T z - hi_i) / (1 + |hi_i|)`` for side ``i`` and
    ``(lo_i - g_i^T z) / (1 + |lo_i|)`` for side ``m + i`` (an active side counts as -1), is scanned
    left to right; the first largest, when above :data:`TOL_V`, is the next side (:func:`_picked`
    says what the state becomes). O(m n); one cached function per ``d``."""
    n, m = d.n, d.m
    st, data, soft, S, D = _inputs(d)
    z = S["z"]
    rows = [D["G"][i * n:(i + 1) * n] for i in range(m)]
    gz = [ca.dot(rows[i], z) for i in range(m)]
    best = ca.SX(-1.0)
    idx = ca.SX(-1.0)
    worst_active = ca.SX(0.0)  # an active hard side must hold with equality
    for s in range(2 * m):
        i = s % m
        if s < m:
            v = (gz[i] - D["hi"][i]) / (1 + ca.fabs(D["hi"][i]))
        else:
            v = (D["lo"][i] - gz[i]) / (1 + ca.fabs(D["lo"][i]))
        hard_in = ca.logic_and(S["inset"][s] > 0.5, D["soft"][i] == 0)
        worst_active = ca.fmax(worst_active, select(hard_in, ca.fabs(v), 0.0))
        v = select(S["inset"][s] > 0.5, -1.0, v)
        better = v > best
        best = select(better, v, best)
        idx = select(better, s, idx)
    out, done = _picked(S, best, idx, worst_active)
    vec = ca.vertcat(*[out[name] for name, _ in state_layout(d)])
    return ca.Function("qp_pick", [st, data, soft], [vec, done], ["st", "data", "soft"], ["st_out", "done"])


def _argmax_first(vals: list, idxs: list) -> tuple[ca.SX, ca.SX]:
    """``(max, index)`` of ``vals`` by a balanced tree, ties to the earlier entry: the same
    maximum and the same first maximising index as a left-to-right scan with ``>``, with a
    dependency chain of log2 length instead of one as long as the list."""
    pairs = list(zip(vals, idxs))
    while len(pairs) > 1:
        nxt = []
        for k in range(0, len(pairs) - 1, 2):
            (va, ia), (vb, ib) = pairs[k], pairs[k + 1]
            better = vb > va
            nxt.append((select(better, vb, va), select(better, ib, ia)))
        if len(pairs) % 2:
            nxt.append(pairs[-1])
        pairs = nxt
    return pairs[0]


def qp_pick_lean(d: QPDims, pattern: tuple | None = None, live: tuple | None = None, optional: tuple | None = None,
                 mode: str = "full") -> ca.Function:
    """:func:`qp_pick` with the same result, fewer operations (the used solver's pick).

    ``pattern[i]``: the columns where row ``i`` of ``G`` may be non-zero (the others are
    exact zeros in every ``data``: their products add exact zeros to ``g_i . z``, so they are
    left out); ``live``: the sides that can be violated (a side whose bound is ``BIG`` in
    every ``data`` never is, and never enters). The most violated side is found by
    :func:`_argmax_first` (same side as ``qp_pick``'s scan), an active side's violation is
    replaced by -1 as in ``qp_pick``, by ``v (1 - a) - a`` (exact for a in {0, 1}).

    ``optional``: rows that are often all off (both bounds ``BIG``); ``mode`` ``first`` (the
    first pick) also sets the state's ``opt`` to whether any of them has a bound, ``small``
    leaves their sides out (exact while ``opt`` is 0: such a side is never violated, so never
    picked nor active), ``full`` checks every live side."""
    n, m = d.n, d.m
    st, data, soft, S, D = _inputs(d)
    z = S["z"]
    cols = pattern if pattern is not None else [range(n)] * m
    sides = sorted(live) if live is not None else list(range(2 * m))
    if mode == "small":
        sides = [s for s in sides if s % m not in set(optional or ())]
    need = sorted({s % m for s in sides})
    gz = {i: sum((D["G"][i * n + c] * z[c] for c in cols[i]), ca.SX(0)) for i in need}
    vals, idxs, worst = [], [], []
    for s in sides:
        i = s % m
        if s < m:
            v = (gz[i] - D["hi"][i]) / (1 + ca.fabs(D["hi"][i]))
        else:
            v = (D["lo"][i] - gz[i]) / (1 + ca.fabs(D["lo"][i]))
        a = S["inset"][s] > 0.5
        worst.append(select(ca.logic_and(a, D["soft"][i] == 0), ca.fabs(v), 0.0))
        vals.append(v * (1 - a) - a)
        idxs.append(ca.SX(s))
    best, idx = _argmax_first(vals, idxs) if sides else (ca.SX(-1.0), ca.SX(-1.0))
    while len(worst) > 1:  # an active hard side must hold with equality (the max, in any order)
        worst = [ca.fmax(worst[k], worst[k + 1]) for k in range(0, len(worst) - 1, 2)] + worst[len(worst) - len(worst) % 2:]
    worst_active = ca.fmax(ca.SX(0.0), worst[0]) if worst else ca.SX(0.0)
    out, done = _picked(S, best, idx, worst_active)
    if mode == "first" and d.used:
        on = ca.SX(0)
        for i in optional or ():
            on = ca.logic_or(on, ca.logic_or(D["hi"][i] < BIG, D["lo"][i] > -BIG))
        out["opt"] = on
    vec = ca.vertcat(*[out[name] for name, _ in state_layout(d)])
    return ca.Function(f"qp_pick_{mode}", [st, data, soft], [vec, done], ["st", "data", "soft"], ["st_out", "done"])


def _gram_solve(N: list, Q: list, g: ca.SX) -> tuple[list, list]:
    """``(w, r)``: ``w = N g`` (one entry per slot; zero for a free slot, whose normal is
    zero) and ``r`` solving ``Q r = w`` by the Cholesky factor of the slots' Gram matrix
    ``Q`` (a free slot holds 1 on its diagonal, so ``Q`` stays positive definite; the pivots
    are floored at 1e-300). Shared by the steps of both chains and the certificate."""
    w = [ca.dot(N[k], g) for k in range(len(N))]
    return w, _cholesky_solve(Q, w)[0]


def _cholesky_solve(Q: list, w: list) -> tuple[list, list]:
    """``(r, acc)``: ``r`` solving ``Q r = w`` by the Cholesky factor of ``Q`` (pivots floored at
    1e-300), ``acc`` the squared pivots before the floor (a Schur complement each)."""
    size = len(w)
    L = [[ca.SX(0)] * size for _ in range(size)]
    pivots = []
    for c in range(size):
        acc = Q[c][c] - sum((L[c][k] * L[c][k] for k in range(c)), ca.SX(0))
        pivots.append(acc)
        L[c][c] = ca.sqrt(ca.fmax(acc, 1e-300))
        for i in range(c + 1, size):
            L[i][c] = (Q[i][c] - sum((L[i][k] * L[c][k] for k in range(c)), ca.SX(0))) / L[c][c]
    y = [ca.SX(0)] * size
    for i in range(size):
        y[i] = (w[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i]
    r = [ca.SX(0)] * size
    for i in reversed(range(size)):
        r[i] = (y[i] - sum((L[k][i] * r[k] for k in range(i + 1, size)), ca.SX(0))) / L[i][i]
    return r, pivots


def step_length(n: int, N: list, Q: list | None, occ: list, sft: ca.SX, lam: ca.SX, g: ca.SX, z: ca.SX, bnd: ca.SX,
                 soft_p: ca.SX, lam_p: ca.SX, solve: Callable | None = None) -> tuple:
    """The step along the side ``p`` (signed normal ``g``, bound ``bnd``, softness ``soft_p``,
    multiplier so far ``lam_p``) on the slots ``N`` (their normals), ``Q`` (their Gram matrix,
    1 on the diagonal of a free slot), ``occ`` (occupied), ``sft`` and ``lam`` (their softness
    and multipliers): ``(w, r, dz, gg, full, t, kdrop, infeasible)``.

    ``w = N g``, ``r`` solves ``Q r = w`` (:func:`_gram_solve`), ``dz = g - N^T r`` is the primal
    direction; ``full`` says whether the step of length ``t`` adds ``p`` (else it drops the
    blocking slot ``kdrop``), and ``infeasible`` that neither can be taken. Shared by
    :func:`_step` (all ``K`` slots) and :func:`_step_used_core` (the slots below ``hw``), so
    the two chains do the same arithmetic in the same order. ``solve``: ``g -> (w, r)`` in place of
    :func:`_gram_solve` on ``Q`` (the factored solver's, :mod:`zmpguard.codegen.qp_factor`).
    """
    size = len(N)
    w, r = _gram_solve(N, Q, g) if solve is None else solve(g)
    dz = g - sum((r[k] * N[k] for k in range(size)), ca.SX.zeros(n))
    gg = ca.dot(g, g)
    denom = ca.dot(g, dz) + soft_p
    viol = ca.dot(g, z) - bnd - soft_p * lam_p
    # at most n hard sides can be independent: with n active, a hard p is dependent
    hard_count = sum((select(ca.logic_and(occ[k], sft[k] == 0), 1.0, 0.0) for k in range(size)), ca.SX(0))
    room = ca.logic_or(hard_count < n - 0.5, soft_p > 0)
    full_ok = ca.logic_and(denom > TOL_D * (gg + soft_p), room)
    t1 = select(full_ok, viol / select(full_ok, denom, 1.0), BIG)
    t2 = ca.SX(BIG)
    kdrop = ca.SX(-1.0)
    for k in range(size):
        blocks = ca.logic_and(occ[k], r[k] > TOL_R)
        ratio = select(blocks, lam[k] / select(blocks, r[k], 1.0), BIG)
        better = ratio < t2
        t2 = select(better, ratio, t2)
        kdrop = select(better, k, kdrop)
    infeasible = ca.logic_and(ca.logic_not(full_ok), t2 >= BIG)
    full = ca.logic_and(full_ok, t1 <= t2)
    t = select(infeasible, 0.0, ca.fmin(t1, t2))
    return w, r, dz, gg, full, t, kdrop, infeasible


def insertion_slots(occ: list, full: ca.SX) -> tuple[list, ca.SX]:
    """``(ins, overflow)``: on a full step the side enters the first free slot of ``occ``
    (``ins[k]``: it enters slot ``k``); ``overflow``: a full step found no free slot.
    Shared by the steps of both chains."""
    free_before = ca.SX(1.0)
    ins = []
    for k in range(len(occ)):
        here = ca.logic_and(ca.logic_not(occ[k]), free_before > 0.5)
        ins.append(ca.logic_and(full, here))
        free_before = select(here, 0.0, free_before)
    return ins, ca.logic_and(full, free_before > 0.5)


def stepped_scalars(S: dict[str, ca.SX], ok: ca.SX, bad: ca.SX, full: ca.SX, t: ca.SX) -> dict[str, ca.SX]:
    """The state's scalars after a step of length ``t`` (taken when ``ok``; ``bad``: refused,
    which ends the QP as infeasible): a full step has added the side ``p`` (none is being
    added any more), a partial one has dropped a slot and goes on adding ``p`` with its
    multiplier grown by ``t``. Shared by the steps of both chains."""
    p, lam_p = S["p"], S["lam_p"]
    return {
        "p": select(ca.logic_and(ok, full), -1.0, p),
        "lam_p": select(ca.logic_and(ok, full), 0.0, select(ok, lam_p + t, lam_p)),
        "adding": select(ca.logic_or(bad, full), 0.0, 1.0),
        "done": select(bad, 1.0, 0.0),
        "infeasible": select(bad, 1.0, S["infeasible"]),
        "steps": S["steps"] + select(ok, 1.0, 0.0),
    }


def dropped_side(drop: list, sid: ca.SX | list) -> tuple[ca.SX, ca.SX]:
    """``(any_drop, dropped_sid)``: whether a slot leaves (``drop[k]``: slot ``k`` does; at most one)
    and its side (0 when none)."""
    dropped_sid = sum((select(drop[k], sid[k], 0.0) for k in range(len(drop))), ca.SX(0))
    any_drop = sum((select(drop[k], 1.0, 0.0) for k in range(len(drop))), ca.SX(0)) > 0.5
    return any_drop, dropped_sid


def side_set_after(inset: ca.SX, added: ca.SX, p: ca.SX, dropped: ca.SX, dropped_sid: ca.SX) -> list[ca.SX]:
    """The side set (``inset``, 2m flags) after a step: the side ``p`` enters when ``added``, the side
    ``dropped_sid`` leaves when ``dropped``. The one O(m) update of every solver's steps
    (:func:`_step`, :func:`_post_used`, :mod:`zmpguard.codegen.qp_factor`'s)."""
    out = []
    for s in range(inset.shape[0]):
        v = select(ca.logic_and(added, p == s), 1.0, inset[s])
        out.append(select(ca.logic_and(dropped, dropped_sid == s), 0.0, v))
    return out


def side_index(side: ca.SX | ca.MX, m: int) -> tuple[ca.SX | ca.MX, ca.SX | ca.MX]:
    """``(side, row)``: a side index (``i < m``: ``g_i^T z <= hi_i``; ``m + i``: ``-g_i^T z <= -lo_i``)
    clamped into ``0 .. 2m - 1`` (a free slot's -1 reads side 0), and its row. Its bound is
    ``data[m n + side]`` (the data hold ``hi`` then ``lo``), negated for a lower side (MX gathers:
    :func:`_step_used`, :mod:`zmpguard.codegen.qp_factor`)."""
    side = ca.fmin(ca.fmax(side, 0), 2 * m - 1)
    return side, side - m * (side >= m)


def _side(D: dict[str, ca.SX], p: ca.SX, n: int, m: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(g, bnd, soft_p)``: the signed normal, bound and softness of the side ``p`` of the data ``D``
    (side ``i < m``: ``g_i^T z <= hi_i``; side ``m + i``: ``-g_i^T z <= -lo_i``)."""
    rows = [D["G"][i * n:(i + 1) * n] for i in range(m)]
    sel = [ca.logic_or(p == i, p == i + m) for i in range(m)]
    sgn = select(p < m, 1.0, -1.0)
    g = sgn * sum((select(sel[i], rows[i], ca.SX.zeros(n)) for i in range(m)), ca.SX.zeros(n))
    bnd = sum((select(p == i, D["hi"][i], 0.0) + select(p == i + m, -D["lo"][i], 0.0) for i in range(m)),
              ca.SX(0))
    soft_p = sum((select(sel[i], D["soft"][i], 0.0) for i in range(m)), ca.SX(0))
    return g, bnd, soft_p


def _step(d: QPDims) -> ca.Function:
    """One step of :func:`qp_chain`'s solver: ``(st, data, soft) -> (st_out, done)``."""
    n, m, K = d.n, d.m, d.K
    st, data, soft, S, D = _inputs(d)
    z, p, lam_p = S["z"], S["p"], S["lam_p"]
    g, bnd, soft_p = _side(D, p, n, m)
    N = [S["N"][k * n:(k + 1) * n] for k in range(K)]
    Q = [[S["Q"][k * K + l] for l in range(K)] for k in range(K)]
    occ = [S["occ"][k] > 0.5 for k in range(K)]
    w, r, dz, gg, full, t, kdrop, infeasible = step_length(n, N, Q, occ, S["sft"],
                                                            S["lam"], g, z, bnd, soft_p, lam_p)
    ins, overflow = insertion_slots(occ, full)
    bad = ca.logic_or(infeasible, overflow)
    drop = [ca.logic_and(ca.logic_not(full), kdrop == k) for k in range(K)]
    ok = ca.logic_not(bad)

    def keep(new: ca.SX, old: ca.SX) -> ca.SX:
        return select(ok, new, old)

    z_new = keep(z - t * dz, z)
    lam_new, N_new, occ_new, sid_new, sft_new = [], [], [], [], []
    for k in range(K):
        lk = select(occ[k], S["lam"][k] - t * r[k], 0.0)
        lk = select(ins[k], lam_p + t, select(drop[k], 0.0, ca.fmax(lk, 0.0)))
        lam_new.append(keep(lk, S["lam"][k]))
        N_new.append(keep(select(ins[k], g, select(drop[k], ca.SX.zeros(n), N[k])), N[k]))
        occ_new.append(keep(select(ins[k], 1.0, select(drop[k], 0.0, S["occ"][k])), S["occ"][k]))
        sid_new.append(keep(select(ins[k], p, select(drop[k], -1.0, S["sid"][k])), S["sid"][k]))
        sft_new.append(keep(select(ins[k], soft_p, select(drop[k], 0.0, S["sft"][k])), S["sft"][k]))
    # Q stays symmetric to the last bit (both halves are the same numbers), so the upper half is the
    # lower half's values: half the selections
    Qn = [[Q[k][l] for l in range(K)] for k in range(K)]
    for k in range(K):
        for l in range(k + 1):
            if k == l:
                val = select(ins[k], gg + soft_p, select(drop[k], 1.0, Q[k][l]))
            else:
                # the inserted slot's row and column are g . N_l (w; zero for free slots)
                val = select(ins[k], w[l], select(ins[l], w[k], Q[k][l]))
                val = select(ca.logic_or(drop[k], drop[l]), 0.0, val)
            Qn[k][l] = Qn[l][k] = keep(val, Q[k][l])
    Q_new = [Qn[k][l] for k in range(K) for l in range(K)]
    any_drop, dropped_sid = dropped_side(drop, S["sid"])
    inset_new = [keep(v, S["inset"][s]) for s, v in enumerate(side_set_after(S["inset"], full, p, any_drop, dropped_sid))]

    out = dict(S)
    out.update({
        "z": z_new, "N": ca.vertcat(*N_new), "Q": ca.vertcat(*Q_new), "lam": ca.vertcat(*lam_new),
        "occ": ca.vertcat(*occ_new), "sid": ca.vertcat(*sid_new), "sft": ca.vertcat(*sft_new),
        "inset": ca.vertcat(*inset_new),
    })
    out.update(stepped_scalars(S, ok, bad, full, t))
    vec = ca.vertcat(*[out[name] for name, _ in state_layout(d)])
    return ca.Function("qp_step", [st, data, soft], [vec, out["done"]],
                       ["st", "data", "soft"], ["st_out", "done"])


@lru_cache(maxsize=32)
def _iterate(d: QPDims) -> ca.Function:
    """One iteration as one SX function: the step along the side being added, then the
    pick of the next side (the pick passes a state the step refused unchanged)."""
    st, data, soft, _S, _D = _inputs(d)
    s1, _ = _step(d)(st, data, soft)
    s2, done = qp_pick(d)(s1, data, soft)
    return ca.Function("qp_iterate", [st, data, soft], ca.cse([s2, done]), ["st", "data", "soft"],
                       ["st_out", "done"])


@lru_cache(maxsize=32)
def qp_chain(n: int, m: int, K: int | None = None) -> tuple[ca.Function, QPDims]:
    """``qp_run(data, soft) -> st``: the solver from :func:`qp_initial_state`, the chained
    iterations in MX with short-circuit branches.

    ``data`` is ``(G row-major m x n, hi, lo)``, ``soft`` the softness of the rows. The
    first pick is specialised to the initial state (``z = 0``, nothing active: its
    arithmetic folds away). The chain is nested: level k is
    ``s, done = iterate(s); done ? s : level_{k+1}(s)``, so the generated C runs only
    the iterations needed and copies the state once per level on return. After
    ``max_iter`` steps a state not done is marked ``infeasible`` and ``iter_limit``. ``K``: the
    slots (:func:`qp_dims`)."""
    d = qp_dims(n, m, K=K)
    return nested_chain(d, _iterate(d)), d


def nested_chain(d: QPDims, it: ca.Function, pick: ca.Function | None = None, start: bool = False,
                 block: int | None = None) -> ca.Function:
    """The nested chain of :func:`qp_chain` over the iteration ``it(st, data, soft) -> (st, done)``;
    ``pick`` (default :func:`qp_pick`) is specialised to the initial state for the first pick, or with
    ``start`` applied to a given state: ``qp_run_from(st0, data, soft) -> st``.

    ``block``: the chain nested in two levels, blocks of ``block`` iterations (each returning when
    done, or after its last iteration) inside a chain of blocks (returning when a block ends done):
    the same iterations in the same order, so the same result to the last bit, with about
    ``2 sqrt(max_iter)`` nested functions instead of ``max_iter`` (less code, and a work vector
    ``block + max_iter / block`` states deep instead of ``max_iter``)."""
    m = d.m
    nst = sum(k for _, k in state_layout(d))
    ndata = sum(k for _, k in data_layout(d))
    off = state_offsets(d)

    def syms() -> tuple[ca.MX, ca.MX, ca.MX]:
        return ca.MX.sym("st", nst), ca.MX.sym("data", ndata), ca.MX.sym("soft", m)

    s, dat, sft = syms()
    keep = ca.Function("qp_keep", [s, dat, sft], [s])
    lim = ca.DM.zeros(nst)
    for name in ("infeasible", "iter_limit", "done"):
        lim[off[name][0]] = 1.0
    limit = ca.Function("qp_limit", [s, dat, sft], [s * (ca.DM.ones(nst) - lim) + lim])

    def nested(count: int, tail: ca.Function, tag: str) -> ca.Function:
        nxt = tail
        for level in reversed(range(count)):
            s, dat, sft = syms()
            s1, done1 = it(s, dat, sft)
            branch = ca.Function.if_else(f"qp_branch{tag}{level}", keep, nxt)
            nxt = ca.Function(f"qp_it{tag}{level}", [s, dat, sft], [branch(done1, s1, dat, sft)])
        return nxt

    if block is None or block >= d.max_iter:
        nxt = nested(d.max_iter, limit, "")
    else:
        sizes = [block] * (d.max_iter // block) + ([d.max_iter % block] if d.max_iter % block else [])
        inner = {b: nested(b, keep, f"_b{b}_") for b in set(sizes)}
        nxt = limit
        for j in reversed(range(len(sizes))):
            s, dat, sft = syms()
            s1 = inner[sizes[j]](s, dat, sft)
            branch = ca.Function.if_else(f"qp_block_branch{j}", keep, nxt)
            nxt = ca.Function(f"qp_block{j}", [s, dat, sft], [branch(s1[off["done"][0]], s1, dat, sft)])
    first = ca.Function.if_else("qp_first", keep, nxt)
    if start:
        s0, dat, sft = syms()
        s1, done1 = (pick or qp_pick(d))(s0, dat, sft)
        return ca.Function("qp_run_from", [s0, dat, sft], [first(done1, s1, dat, sft)], ["st0", "data", "soft"],
                           ["st"])
    _st, data_s, soft_s, _S, _D = _inputs(d)
    s0, done0 = (pick or qp_pick(d))(ca.SX(ca.DM(qp_initial_state(d))), data_s, soft_s)
    pick0 = ca.Function("qp_pick0", [data_s, soft_s], ca.cse([s0, done0]))
    _s, dat, sft = syms()
    s1, done1 = pick0(dat, sft)
    return ca.Function("qp_run", [dat, sft], [first(done1, s1, dat, sft)], ["data", "soft"], ["st"])


def _step_used_core(d: QPDims, j: int) -> ca.Function:
    """The step of :func:`_step` for a state whose occupied slots all lie below ``j``
    (``hw <= j``), on the rows of those slots and of the side ``p`` as gathered by
    :func:`_step_used`: ``(st, Nraw, graw, braw, soft_p) -> st_out``.

    The arithmetic is :func:`_step`'s restricted to the slots ``0..j-1`` (and ``j``,
    where a full step may insert): a free slot there holds a zero normal and a unit
    Gram diagonal exactly as ``_step`` stores them, and the slots from ``j`` on are free,
    so every value they add to ``_step``'s sums is an exact zero. ``N`` and ``Q`` are
    rebuilt from the rows: ``Q_kl = N_k . N_l`` is the dot product ``_step`` stored when
    the later of the two sides entered, ``Q_kk = N_k . N_k + soft_k``."""
    n, m, K = d.n, d.m, d.K
    lay = state_layout(d)
    st = ca.SX.sym("st", sum(k for _, k in lay))
    S = split(st, lay)
    Nraw, graw, braw, soft_p = ca.SX.sym("N", j * n), ca.SX.sym("g", n), ca.SX.sym("b"), ca.SX.sym("soft_p")
    z, p, lam_p = S["z"], S["p"], S["lam_p"]
    sgn = select(p < m, 1.0, -1.0)
    g = sgn * graw
    bnd = sgn * braw  # hi_p, or -lo for a lower side
    occ = [S["occ"][k] > 0.5 for k in range(j)]
    N = [select(occ[k], select(S["sid"][k] < m, 1.0, -1.0), 0.0) * Nraw[k * n:(k + 1) * n] for k in range(j)]
    Q = [[ca.SX(0)] * j for _ in range(j)]
    for k in range(j):
        Q[k][k] = select(occ[k], ca.dot(N[k], N[k]) + S["sft"][k], 1.0)
        for l in range(k):
            Q[k][l] = Q[l][k] = ca.dot(N[l], N[k])
    _w, r, dz, gg, full, t, kdrop, infeasible = step_length(n, N, Q, occ, S["sft"], S["lam"], g, z, bnd, soft_p,
                                                             lam_p)
    # the first free slot takes p on a full step: a hole below j, else slot j
    J = min(j + 1, K)  # the slots this step may change
    occ_all = occ + [ca.SX(0)] * (J - j)
    ins, overflow = insertion_slots(occ_all, full)  # an overflow is possible only with j == K
    bad = ca.logic_or(infeasible, overflow)
    drop = [ca.logic_and(ca.logic_not(full), kdrop == k) for k in range(j)] + [ca.SX(0)] * (J - j)
    ok = ca.logic_not(bad)

    def keep(new: ca.SX, old: ca.SX) -> ca.SX:
        return select(ok, new, old)

    rr = r + [ca.SX(0)] * (J - j)
    lam_new, occ_new, sid_new, sft_new = [], [], [], []
    for k in range(J):
        lk = select(occ_all[k], S["lam"][k] - t * rr[k], 0.0)
        lk = select(ins[k], lam_p + t, select(drop[k], 0.0, ca.fmax(lk, 0.0)))
        lam_new.append(keep(lk, S["lam"][k]))
        occ_new.append(keep(select(ins[k], 1.0, select(drop[k], 0.0, S["occ"][k])), S["occ"][k]))
        sid_new.append(keep(select(ins[k], p, select(drop[k], -1.0, S["sid"][k])), S["sid"][k]))
        sft_new.append(keep(select(ins[k], soft_p, select(drop[k], 0.0, S["sft"][k])), S["sft"][k]))
    hw = ca.SX(0)
    for k in range(J):
        hw = select(occ_new[k] > 0.5, k + 1, hw)
    any_drop, dropped_sid = dropped_side(drop[:j], S["sid"])

    def slots(name: str, new: list) -> ca.SX:
        return ca.vertcat(*new, S[name][J:])

    out = dict(S)
    out.update({
        "z": keep(z - t * dz, z), "lam": slots("lam", lam_new), "occ": slots("occ", occ_new),
        "sid": slots("sid", sid_new), "sft": slots("sft", sft_new),
        "hw": keep(hw, S["hw"]),
    })
    out.update(stepped_scalars(S, ok, bad, full, t))
    # the side set changes in qp_post_used (one copy of its O(m) code, not one per case)
    inset_change = ca.vertcat(ca.logic_and(ok, full), ca.logic_and(ok, any_drop), dropped_sid)
    vec = ca.vertcat(*[out[name] for name, _ in lay])
    return ca.Function(f"qp_step_core{j}", [st, Nraw, graw, braw, soft_p], ca.cse([vec, inset_change]),
                       ["st", "N", "g", "b", "soft_p"], ["st_out", "inset_change"])


def _step_used(d: QPDims, j: int) -> ca.Function:
    """``(st, data, soft) -> st_out`` for a state with ``hw == j`` (MX): gathers the rows of
    slots ``0..j-1`` and of the side ``p`` out of ``data`` by their run-time index
    (a free slot reads row 0, which :func:`_step_used_core` zeroes), then the core."""
    n, m = d.n, d.m
    lay = state_layout(d)
    off = state_offsets(d)
    st = ca.MX.sym("st", sum(k for _, k in lay))
    data = ca.MX.sym("data", sum(k for _, k in data_layout(d)))
    soft = ca.MX.sym("soft", m)

    cols = ca.DM(list(range(n)))
    o_sid = off["sid"][0]
    if j:
        _sides, rows = side_index(st[o_sid:o_sid + j], m)
        Nraw = data[ca.vec(ca.repmat(cols, 1, j) + n * ca.repmat(rows.T, n, 1))]
    else:
        Nraw = ca.MX(0, 1)
    side_p, ip = side_index(st[off["p"][0]], m)
    graw = data[n * ip + cols]
    braw = data[m * n + side_p]  # hi_i, or lo_i for the side m + i
    out, change = _step_used_core(d, j)(st, Nraw, graw, braw, soft[ip])
    return ca.Function(f"qp_step_used{j}", [st, data, soft], [out, change], ["st", "data", "soft"],
                       ["st_out", "inset_change"])


def _post_used(d: QPDims, pick: ca.Function) -> ca.Function:
    """``(st, p, change, data, soft) -> (st_out, done)``: the side set after a step of
    :func:`_step_used` (``change = (added, dropped, dropped side)``; ``p`` the side the
    step added), then :func:`qp_pick`. The same selections as :func:`_step`'s."""
    m = d.m
    st, data, soft, S, _D = _inputs(d)
    p, change = ca.SX.sym("p"), ca.SX.sym("change", 3)
    S = dict(S)
    S["inset"] = ca.vertcat(*side_set_after(S["inset"], change[0], p, change[1], change[2]))
    s1 = ca.vertcat(*[S[name] for name, _ in state_layout(d)])
    s2, done = pick(s1, data, soft)
    return ca.Function("qp_post_used", [st, p, change, data, soft], ca.cse([s2, done]),
                       ["st", "p", "change", "data", "soft"], ["st_out", "done"])


#: the slot counts :func:`qp_chain_used` has a step for (up to K): one case per count up to
#: four, then coarser; a case's code grows like j^2 n (its Gram matrix)
USED_TIERS = (0, 1, 2, 3, 4, 6, 8)


def used_tiers(K: int) -> tuple[int, ...]:
    """The steps of :func:`qp_chain_used` for ``K`` slots: :data:`USED_TIERS` below ``K``, and ``K``."""
    return tuple(t for t in USED_TIERS if t < K) + (K,)


def _iterate_used(d: QPDims, pick: ca.Function, pick_small: ca.Function | None = None) -> ca.Function:
    """One iteration of :func:`qp_chain_used`: the step for the smallest tier of slots
    holding every occupied one (a CasADi ``Switch`` on ``hw``: only that case runs; a
    larger tier than ``hw`` gives the same numbers, its extra slots are free), then the pick:
    ``pick_small`` (if given) while the state's ``opt`` is 0, else ``pick``."""
    lay = state_layout(d)
    off = state_offsets(d)
    st = ca.MX.sym("st", sum(k for _, k in lay))
    data = ca.MX.sym("data", sum(k for _, k in data_layout(d)))
    soft = ca.MX.sym("soft", d.m)
    tiers = used_tiers(d.K)
    cases = [_step_used(d, j) for j in tiers]
    sw = ca.Function.conditional("qp_step_hw", cases[:-1], cases[-1])
    hw = st[off["hw"][0]]
    case = sum((hw > t for t in tiers[:-1]), ca.MX(0))  # the smallest tier >= hw
    s1, change = sw(case, st, data, soft)
    if pick_small is None:
        s2, done = _post_used(d, pick)(s1, st[off["p"][0]], change, data, soft)
    else:
        post = ca.Function.if_else("qp_post_opt", _post_used(d, pick), _post_used(d, pick_small))
        s2, done = post(st[off["opt"][0]], s1, st[off["p"][0]], change, data, soft)
    return ca.Function("qp_iterate_used", [st, data, soft], [s2, done], ["st", "data", "soft"], ["st_out", "done"])


@lru_cache(maxsize=32)
def qp_chain_used(n: int, m: int, pattern: tuple | None = None, live: tuple | None = None,
                  optional: tuple | None = None, max_iter: int | None = None) -> tuple[ca.Function, QPDims]:
    """:func:`qp_chain` with an iteration that costs in the slots in use, not in ``K``.

    The same method, the same iterates and the same tests in the same order (so the
    same active sets, multipliers and ``z``, to the last bit in the tests): the state
    keeps, instead of the ``K`` stored normals and the ``K x K`` Gram matrix, only the
    slots' side indices and ``hw``, one past the highest occupied slot. A step on a
    state with ``hw = j`` gathers the ``j`` rows from ``data`` by index and rebuilds their
    Gram matrix (O(j^2 n)), factors it (O(j^3)) and updates only slots ``0..j``; a
    CasADi ``Switch`` on ``hw`` runs the one case needed. After a push one or two sides
    are active, so a step costs a few hundred operations against ``_step``'s O(K^3 + K m)
    for all K slots, and the state to copy between levels is ``n + 4K + 2m + 9`` numbers
    against ``_step``'s ``n (K + 1) + K^2 + ...``. The pick (O(m n)) is :func:`qp_pick_lean`:
    ``qp_pick``'s result with fewer operations, skipping the structural zeros of ``G``
    (``pattern``: per row, the columns that may be non-zero) and the sides that can never
    be violated (``live``: the side indices whose bound is not ``BIG`` in every ``data``).
    Both are promises about every ``data`` the function will see; None means dense / all.
    ``optional`` names rows that are often all off (e.g. limits not enabled): the first
    pick notes whether any has a bound, and while none has, the later picks skip them.
    None of these changes a result; ``max_iter`` is :func:`qp_dims`'s."""
    d = qp_dims(n, m, used=True, max_iter=max_iter)
    pick = qp_pick_lean(d, pattern, live)
    if not optional:
        return nested_chain(d, _iterate_used(d, pick), pick), d
    first = qp_pick_lean(d, pattern, live, optional, "first")
    small = qp_pick_lean(d, pattern, live, optional, "small")
    return nested_chain(d, _iterate_used(d, pick, small), first), d


@lru_cache(maxsize=32)
def qp_solver(n: int, m: int, used: bool = False, pattern: tuple | None = None,
              live: tuple | None = None, optional: tuple | None = None) -> tuple[ca.Function, QPDims]:
    """``qp_solve(data) -> st``: :func:`qp_chain` (or with ``used``, :func:`qp_chain_used`
    with its ``pattern`` and ``live``) with ``data = (G, hi, lo, soft)`` in one vector (the
    form the tests use). Returns the function and its dimensions."""
    run, d = qp_chain_used(n, m, pattern, live, optional) if used else qp_chain(n, m)
    ndata = sum(k for _, k in data_layout(d))
    dat = ca.MX.sym("data", ndata + m)
    f = ca.Function("qp_solve", [dat], [run(dat[:ndata], dat[ndata:])], ["data"], ["st"])
    return f, d


def qp_certificate(n: int, m: int) -> ca.Function:
    """``qp_certificate(st, data) -> (lam, valid)``: the infeasibility certificate of a state
    that :func:`qp_chain` ended as infeasible on a dependent side (hard rows only).

    At that end the side ``p`` being added has a normal ``g`` (side ``i < m``: ``G_i``; side
    ``m + i``: ``-G_i``) in the span of the active hard sides, ``g = sum_k r_k N_k``, with no
    ``r_k > 0`` left to give way (Goldfarb-Idnani's test). Then ``lam_p = 1`` and
    ``lam_{sid_k} = -r_k`` (>= 0) combine the sides' normals to zero, so every feasible ``z``
    would satisfy ``sum_i lam_i b_i >= 0`` with ``b_i`` the side's bound (``hi_i``, or ``-lo_i``
    for side ``m + i``), which the data violate (Farkas). ``r`` is recomputed from the state's
    Gram matrix (the step does not store it). ``lam`` has one entry per side (2m);
    ``valid`` is 0 unless the state is infeasible on a dependent side (not at the iteration
    limit, nor refused for rounding) and every slot in the combination is hard."""
    d = qp_dims(n, m)
    K = d.K
    st, data, _soft, S, D = _inputs(d)
    p = S["p"]
    rows = [D["G"][i * n:(i + 1) * n] for i in range(m)]
    sgn = select(p < m, 1.0, -1.0)
    g = sgn * sum((select(ca.logic_or(p == i, p == i + m), rows[i], ca.SX.zeros(n)) for i in range(m)),
                  ca.SX.zeros(n))
    N = [S["N"][k * n:(k + 1) * n] for k in range(K)]
    Q = [[S["Q"][k * K + l] for l in range(K)] for k in range(K)]
    _w, r = _gram_solve(N, Q, g)
    lam = []
    soft_used = ca.SX(0)
    for s in range(2 * m):
        v = select(p == s, 1.0, 0.0)
        for k in range(K):
            hit = ca.logic_and(S["occ"][k] > 0.5, S["sid"][k] == s)
            v = v + select(hit, ca.fmax(-r[k], 0.0), 0.0)
        lam.append(v)
    for k in range(K):
        soft_used = ca.logic_or(soft_used, ca.logic_and(S["occ"][k] > 0.5,
                                                       ca.logic_and(S["sft"][k] > 0, ca.fabs(r[k]) > TOL_R)))
    # g in the span (not an overflow of the slots): the projection residual is null
    dz = g - sum((r[k] * N[k] for k in range(K)), ca.SX.zeros(n))
    dependent = ca.dot(dz, dz) <= 10 * TOL_D * ca.fmax(ca.dot(g, g), 1e-300)
    valid = ca.logic_and(ca.logic_and(S["infeasible"] > 0.5, S["iter_limit"] < 0.5),
                         ca.logic_and(ca.logic_and(p >= 0, dependent), ca.logic_not(soft_used)))
    return ca.Function("qp_certificate", [st, data], ca.cse([ca.vertcat(*lam), select(valid, 1.0, 0.0)]),
                       ["st", "data"], ["lam", "valid"])
