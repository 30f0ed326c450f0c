"""Physical validity of a planar robot: a mass matrix that is finite, positive
definite and well conditioned, and not only at one posture.

A description can pass every field check and still describe no robot that can
be simulated: a point mass on its own joint axis (the joint moves nothing, M is
singular at every posture), a second link that can fold its mass back onto the
first joint's axis (singular at that posture), or numbers so large that M
overflows. :func:`check_validity` refuses such models with a
:class:`~zmpguard.runtime.errors.DescriptionError` naming the joint, its link and
the posture. It runs on every description (``RobotDescription`` construction
calls it), in NumPy only: no CasADi, a few milliseconds for 30 links.

Two checks:

1. **Structural, for all postures.** Joint i moves the links of its subtree.
   Its diagonal entry is ``M_ii(q) = sum_k (I_k + m_k |c_k(q) - o_i(q)|^2)`` over
   the subtree (``c_k`` the link CoMs, ``o_i`` the joint position, world x-z).
   The vector from ``o_i`` to ``c_k`` is a chain of fixed vectors (the joint
   origins along the path, then the CoM), each turned by its own joint angle,
   so over all angles ``|c_k - o_i| >= max(0, 2 max_j |w_j| - sum_j |w_j|)``
   (the polygon inequality). Summing these bounds gives a lower bound of
   ``M_ii`` valid for every posture (joint limits ignored: the plant does not
   enforce them). A joint whose bound is zero, or below
   ``lambda_max / MAX_CONDITION``, can put everything it moves on its own axis:
   refused. Since ``lambda_min(M) <= M_ii``, this is a necessary condition for
   the bound on the condition number below.
2. **Sampled.** M is evaluated at q = 0, every joint alone at its lower limit,
   upper limit and +-pi (clipped to the limits), all joints at their lower and
   at their upper limits, and :data:`N_RANDOM` uniformly random postures within
   the limits (a fixed seed, so the verdict is reproducible). At each: every
   entry finite, M symmetric positive definite, and
   ``cond(M) = lambda_max / lambda_min <= MAX_CONDITION``.

:data:`MAX_CONDITION` = 1e12: forward dynamics solves ``M q'' = tau - n``; in
double precision (eps = 2.2e-16) a condition number of 1e12 still leaves about
four significant digits in q''. The bundled humanoid has 5e3; a tiny link far
from the body (1 g, 1e-7 kg m^2 on a 90 kg humanoid) reaches about 1e9.

M is computed here from the kinematic tree, as ``sum_k m_k J_k^T J_k + I_k a_k
a_k^T`` with ``J_k`` the CoM Jacobian of link k and ``a_k`` its angular-velocity
row; tests compare it with the CasADi model's composite-rigid-body M.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from zmpguard.runtime.errors import DescriptionError

if TYPE_CHECKING:  # pragma: no cover
    from zmpguard.codegen.description import RobotDescription

__all__ = ["MAX_CONDITION", "N_RANDOM", "mass_matrix", "mass_matrices", "world_frames", "to_world", "center_of_mass", "sample_postures", "check_validity"]

MAX_CONDITION = 1e12
N_RANDOM = 16
_SEED = 20240613


def world_frames(desc: "RobotDescription", Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Link frames for the postures ``Q`` (P, n): absolute angles theta (P, links),
    rad about +y, and origins o (P, links, 2), world x-z, m."""
    P, nl = Q.shape[0], len(desc.links)
    theta = np.zeros((P, nl))
    org = np.zeros((P, nl, 2))
    index = {lk.name: k for k, lk in enumerate(desc.links)}
    for k, lk in enumerate(desc.links):
        if lk.parent is not None and lk.joint is not None:
            p = index[lk.parent]
            org[:, k] = org[:, p] + to_world(theta[:, p], lk.joint.origin)
            theta[:, k] = theta[:, p] + lk.joint.pitch + lk.joint.axis * Q[:, k - 1]
    return theta, org


def to_world(th: np.ndarray, v: Sequence[float]) -> np.ndarray:
    """A link-frame vector (x, z) in the world for link angles ``th``: ``E(th) v``
    with ``E = [[cos, sin], [-sin, cos]]`` (a rotation about +y)."""
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * v[0] + s * v[1], -s * v[0] + c * v[1]], axis=-1)


def _world(desc: "RobotDescription", Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions o (P, links, 2) and CoMs c (P, links, 2), world x-z, for the
    postures ``Q`` (P, n)."""
    theta, org = world_frames(desc, Q)
    com = np.stack([org[:, k] + to_world(theta[:, k], lk.com) for k, lk in enumerate(desc.links)], axis=1)
    return org, com


def _ancestors(desc: "RobotDescription") -> list[list[int]]:
    """For each link, the joint indices (0-based, order of q) on its path to the root."""
    index = {lk.name: k for k, lk in enumerate(desc.links)}
    out: list[list[int]] = []
    for k, lk in enumerate(desc.links):
        if lk.parent is None:
            out.append([])
        else:
            out.append(out[index[lk.parent]] + [k - 1])
    return out


def mass_matrices(desc: "RobotDescription", Q: "np.ndarray | Sequence[Sequence[float]]") -> np.ndarray:
    """M(q) (kg m^2) for each row of ``Q`` (P, n): an array (P, n, n), joints in the order of q.

    ``M = sum_k m_k J_k^T J_k + I_k a_k a_k^T``: the kinetic energy of each link is
    that of its CoM (velocity ``J_k q'``, with column j equal to
    ``s_j (dz, -dx)`` for ``d = c_k - o_j`` and axis sign s_j) plus its rotation
    about the CoM (angular velocity ``a_k q'``, ``a_kj = s_j`` on its path).
    """
    Qv = np.atleast_2d(np.asarray(Q, dtype=float))
    n = desc.n_dof
    org, com = _world(desc, Qv)
    anc = _ancestors(desc)
    axis = np.array([lk.joint.axis for lk in desc.joint_links], dtype=float)  # type: ignore[union-attr]
    M = np.zeros((Qv.shape[0], n, n))
    with np.errstate(over="ignore", invalid="ignore"):
        for k, lk in enumerate(desc.links):
            js = anc[k]
            if not js:
                continue
            d = com[:, k, None, :] - org[:, [j + 1 for j in js], :]  # (P, len(js), 2)
            J = np.stack([d[..., 1], -d[..., 0]], axis=1) * axis[js]  # (P, 2, len(js))
            a = axis[js]
            blk = lk.mass * np.einsum("pci,pcj->pij", J, J) + lk.inertia * np.outer(a, a)
            M[np.ix_(np.arange(Qv.shape[0]), js, js)] += blk
    return M


def center_of_mass(desc: "RobotDescription", q: "np.ndarray | Sequence[float]") -> np.ndarray:
    """The whole robot's CoM (x, z), world, m, at posture q (the stance foot included)."""
    _, com = _world(desc, np.asarray(q, dtype=float).reshape(1, -1))
    m = np.array([lk.mass for lk in desc.links])
    return (m @ com[0]) / m.sum()


def mass_matrix(desc: "RobotDescription", q: "np.ndarray | Sequence[float]") -> np.ndarray:
    """The joint-space mass matrix M(q) (kg m^2), n x n, in the order of q (see
    :func:`mass_matrices`)."""
    return mass_matrices(desc, np.asarray(q, dtype=float).reshape(1, -1))[0]


def sample_postures(desc: "RobotDescription", n_random: int = N_RANDOM) -> list[tuple[str, np.ndarray]]:
    """The postures the sampled check visits, each with a label for messages."""
    n = desc.n_dof
    lo = np.array([lim[0] for lim in desc.limits])
    hi = np.array([lim[1] for lim in desc.limits])
    out: list[tuple[str, np.ndarray]] = [("q = 0", np.zeros(n))]
    names = desc.joint_names
    for i in range(n):
        for label, value in (("lower limit", lo[i]), ("upper limit", hi[i]),
                             ("+pi", min(max(math.pi, lo[i]), hi[i])), ("-pi", min(max(-math.pi, lo[i]), hi[i]))):
            q = np.zeros(n)
            q[i] = value
            out.append((f"{names[i]} at {label} ({value:.4g} rad), others 0", q))
    out.append(("every joint at its lower limit", lo.copy()))
    out.append(("every joint at its upper limit", hi.copy()))
    rng = np.random.default_rng(_SEED)
    for r in range(n_random):
        out.append((f"random posture {r}", rng.uniform(lo, hi)))
    return out


def _subtree(desc: "RobotDescription") -> list[list[int]]:
    """For each link, the link indices of its subtree (itself first)."""
    children: dict[str, list[int]] = {lk.name: [] for lk in desc.links}
    for k, lk in enumerate(desc.links):
        if lk.parent is not None:
            children[lk.parent].append(k)
    out = []
    for k, lk in enumerate(desc.links):
        sub, i = [k], 0
        while i < len(sub):
            sub.extend(children[desc.links[sub[i]].name])
            i += 1
        out.append(sub)
    return out


def _min_diagonal(desc: "RobotDescription") -> np.ndarray:
    """A lower bound of each M_ii over all postures (see the module docstring)."""
    index = {lk.name: k for k, lk in enumerate(desc.links)}
    subs = _subtree(desc)
    out = np.zeros(desc.n_dof)
    for k in range(1, len(desc.links)):
        total = 0.0
        for m in subs[k]:
            # the chain of fixed vectors from joint k to the CoM of link m
            path = [m]
            while path[-1] != k:
                path.append(index[desc.links[path[-1]].parent])  # type: ignore[index]
            path.reverse()  # k ... m
            lengths = [math.hypot(*desc.links[b].joint.origin) for b in path[1:]]  # type: ignore[union-attr]
            lengths.append(math.hypot(*desc.links[m].com))
            reach = max(0.0, 2.0 * max(lengths) - sum(lengths))
            total += desc.links[m].inertia + desc.links[m].mass * reach * reach
        out[k - 1] = total
    return out


def _fmt_q(q: np.ndarray) -> str:
    text = "[" + ", ".join(f"{v:.4g}" for v in q[:12]) + (", ..." if len(q) > 12 else "") + "]"
    return text


def check_validity(desc: "RobotDescription", n_random: int = N_RANDOM,
                   max_condition: float = MAX_CONDITION, file_index: "dict[str, int] | None" = None) -> None:
    """Raise :class:`DescriptionError` unless M(q) is finite, symmetric positive
    definite and has ``cond(M) <= max_condition`` wherever it can be checked
    (structurally for all postures, numerically at :func:`sample_postures`).

    ``file_index`` maps link names to their index in the source's ``links`` list
    (which may differ from the topological order of ``desc.links``), so that the
    error's field points at the right entry of the file."""
    n = desc.n_dof
    if n == 0:
        return

    def at(k: int) -> int:
        """The file index of ``desc.links[k]``."""
        return file_index.get(desc.links[k].name, k) if file_index else k

    postures = sample_postures(desc, n_random)
    Ms = mass_matrices(desc, np.array([q for _, q in postures]))
    finite = np.all(np.isfinite(Ms), axis=(1, 2))
    if not np.all(finite):
        p = int(np.argmin(finite))
        label, q = postures[p]
        bad = int(np.argwhere(~np.isfinite(Ms[p]))[0][0])
        raise DescriptionError(
            f"the mass matrix is not finite at {label} (q = {_fmt_q(q)}): joint "
            f"{desc.joint_names[bad]!r} (link {desc.links[bad + 1].name!r}) carries masses or lengths too "
            "large for double precision; use SI units (kg, m)", field=f"links[{at(bad + 1)}]")
    w_all, V_all = np.linalg.eigh(0.5 * (Ms + np.transpose(Ms, (0, 2, 1))))
    lam_max_min = float(np.min(w_all[:, -1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        conds = np.where(w_all[:, 0] > 0, w_all[:, -1] / w_all[:, 0], np.inf)
    p = int(np.argmax(conds))
    worst = (float(conds[p]), postures[p][0], postures[p][1], w_all[p], V_all[p][:, 0])
    # Structural bound: joint i can bring everything it moves onto its axis.
    bound = _min_diagonal(desc)
    floor = lam_max_min / max_condition
    for i in range(n):
        if bound[i] <= floor:
            lk = desc.links[i + 1]
            moved = "no inertia" if bound[i] <= 0 else f"as little as {bound[i]:.3g} kg m^2"
            raise DescriptionError(
                f"joint {desc.joint_names[i]!r} moves {moved} at some posture: every link it carries is a point "
                "mass whose CoM can reach the joint axis, so M(q) is singular there; move the CoM of link "
                f"{lk.name!r} (or of a link below it) off the joint, or give one a rotational inertia",
                field=f"links[{at(i + 1)}].com")
    cond, label, q, w, v = worst
    if cond > max_condition:
        j = int(np.argmax(np.abs(v)))
        what = "singular" if w[0] <= 0 else f"ill-conditioned (condition number {cond:.3g} > {max_condition:.0e})"
        raise DescriptionError(
            f"the mass matrix is {what} at {label} (q = {_fmt_q(q)}): joint {desc.joint_names[j]!r} "
            f"(link {desc.links[j + 1].name!r}) moves almost nothing that the other joints do not move too; "
            "give its link a rotational inertia or move its CoM off the joint axes", field=f"links[{at(j + 1)}]")
