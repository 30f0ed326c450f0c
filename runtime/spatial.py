"""Layouts of the spatial (3-D) controller's vectors, in one place.

Pure Python (no CasADi), shared by the code generator
(:mod:`zmpguard.codegen.control_spatial`) and the runtime.

Parameters: the planar layout (:func:`zmpguard.runtime.params.param_layout`;
``y_l``, ``y_u`` are unused) followed by

=============  ====  ==========================================================
``edge_n``     2V    unit outward normals ``e_i`` of the support polygon's edges
                     (x, y per edge, sole frame)
``edge_d``     V     offsets ``d_i``, already shrunk by the margin: the ZMP is
                     admissible when ``e_i^T p <= d_i`` for every edge (m)
``mu_yaw``     1     the yaw moment the sole carries per newton of normal force,
                     ``|n_z'| <= mu_yaw f_z`` about the ZMP (m; with ``friction``)
=============  ====  ==========================================================

The planar layout's ``w_off`` has 6 entries here, the correction of the 6-entry
ground wrench (``d_hat`` and ``w_off``: :mod:`zmpguard.codegen.estimation`).

Log per step (:func:`spatial_log_layout`): ``zmp`` (x, y; m), ``zmp_rate``
(m/s), ``edges`` 0/1 per polygon edge active in the QP's solution,
``singular``, ``wrench`` (f_x, f_y, f_z, n_x, n_y, n_z about the sole origin; N,
N m), ``qdd``, ``u``, ``u_nom``, ``v``, ``act`` 0/1 per kind of
:data:`SPATIAL_KINDS`, ``infeasible`` (relaxations used, 4: none sufficed),
``qp_steps``; then the capture point and the failure criterion (as the planar log's):
``xi`` (x, y; m) the capture point of the whole-body CoM, ``omega0`` (1/s), ``cp_y`` the largest
of the capture condition's invariance functions over the edges (m; > 0: violated), ``cp_act`` 0/1 a
capture row active in the QP (``law: capture``), ``fail`` 0/1 the failure criterion,
``clearance`` the least predicted height of a body point (m), ``xi_f`` (x, y; m) the capture point
the criterion watches (under ``law: capture`` the law's kept ``xi_a``, with its share of the
centroidal angular momentum).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from zmpguard.runtime.params import param_layout

if TYPE_CHECKING:
    from zmpguard.runtime.params import ControllerParams

__all__ = ["SPATIAL_KINDS", "SPATIAL_WRENCH", "SPATIAL_LAWS", "SPATIAL_CONDITIONS", "spatial_param_layout", "spatial_log_layout", "polygon_edges", "polygon_centroid", "scaled_margins", "pack_spatial_params"]

#: the laws the spatial controller builds (every law of the planar one)
SPATIAL_LAWS: tuple[str, ...] = ("off", "min-norm", "nearest", "weighted", "capture")
#: the optional conditions of a 3-D scenario (``friction`` also switches the yaw moment)
SPATIAL_CONDITIONS: tuple[str, ...] = ("contact", "friction", "position", "velocity", "torque", "input")
#: entries of the spatial ground wrench ``(f_x, f_y, f_z, n_x, n_y, n_z)`` (the model's, its correction
#: ``w_off`` and a measured one)
SPATIAL_WRENCH = 6
#: condition kinds of the spatial controller, in the order of the log's ``act``
SPATIAL_KINDS: tuple[str, ...] = ("zmp", "contact", "friction", "yaw", "position", "velocity", "torque", "input")


def spatial_param_layout(n: int, n_vertices: int) -> list[tuple[str, int]]:
    """The spatial controller's parameter layout (see the module doc): the planar one with ``w_off``
    the correction of the 6-entry ground wrench, then the polygon."""
    base = [(name, SPATIAL_WRENCH if name == "w_off" else size) for name, size in param_layout(n)]
    return base + [("edge_n", 2 * n_vertices), ("edge_d", n_vertices), ("mu_yaw", 1)]


def spatial_log_layout(n: int, n_vertices: int) -> list[tuple[str, int]]:
    """The spatial controller's per-step log (see the module doc)."""
    return [("zmp", 2), ("zmp_rate", 2), ("edges", n_vertices), ("singular", 1), ("wrench", 6),
            ("qdd", n), ("u", n), ("u_nom", n), ("v", n), ("act", len(SPATIAL_KINDS)), ("infeasible", 1),
            ("qp_steps", 1), ("xi", 2), ("omega0", 1), ("cp_y", 1), ("cp_act", 1), ("fail", 1), ("clearance", 1),
            ("xi_f", 2)]


def polygon_edges(vertices: Sequence[Sequence[float]], margin: "float | Sequence[float]" = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(E (V x 2), d (V,))`` with ``E p <= d`` the counter-clockwise convex polygon
    shrunk by ``margin`` m (unit outward normals; edge i joins vertex i to i + 1): one margin
    for every edge, or one per edge (V values, in edge order)."""
    V = np.asarray(vertices, dtype=float)
    t = np.roll(V, -1, axis=0) - V
    nrm = np.stack([t[:, 1], -t[:, 0]], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    m = np.asarray(margin, dtype=float)
    if m.ndim and m.shape != (len(V),):
        raise ValueError(f"a per-edge margin needs {len(V)} values (one per polygon edge), found {m.size}")
    return nrm, np.einsum("ij,ij->i", nrm, V) - m


def polygon_centroid(vertices: Sequence[Sequence[float]]) -> np.ndarray:
    """The area centroid (m, 2) of the counter-clockwise polygon ``vertices``."""
    V = np.asarray(vertices, dtype=float)
    W = np.roll(V, -1, axis=0)
    cr = V[:, 0] * W[:, 1] - W[:, 0] * V[:, 1]
    area = cr.sum() / 2
    return ((V + W) * cr[:, None]).sum(axis=0) / (6 * area)


def scaled_margins(vertices: Sequence[Sequence[float]], margin: float, ratio: float) -> np.ndarray:
    """Per-edge ZMP margins (m, V): ``max(margin, ratio D_i)`` with ``D_i`` edge i's distance from
    the polygon's centroid, where a posture that stands the CoM over the sole's centre (the
    bundled g1 scenarios) rests its CoP: the admissible polygon is the sole scaled about its
    centre, at least ``margin`` inside.

    Why a share of the distance: a push moves the ZMP from where it rested to an edge within a
    few control steps, and the soft contact's CoP answers that step with a transient of its own;
    for a linear contact the transient scales with the step, so the margin it needs is a share of
    the ZMP's excursion. A uniform margin is a larger share across a narrow sole than along it. On
    g1 in MuJoCo (docs/spatial.md, the g1 section) a 5 N s push forward lifts the heel 1.8 mm at a
    5 mm toe margin and 0.5 mm at 20 mm; one backward still lifts the toe 1.4 mm at a 10 mm heel
    margin (the heel is 50 mm from the ankle but, like the toe, 85 mm from the centre), while
    5 mm keeps the sole flat under the pushes to the sides, 27.5 mm from the centre."""
    E, d0 = polygon_edges(vertices, 0.0)
    D = d0 - E @ polygon_centroid(vertices)
    return np.maximum(float(margin), float(ratio) * D)


def pack_spatial_params(params: "ControllerParams", vertices: Sequence[Sequence[float]],
                        margin: "float | Sequence[float]" = 0.0, mu_yaw: float = 0.05,
                        layout: Sequence[tuple[str, int]] | None = None) -> np.ndarray:
    """The spatial parameter vector: ``params`` (its ``y_l``, ``y_u`` are unused) plus
    the polygon shrunk by ``margin`` m (one value, or one per edge) and ``mu_yaw`` m, packed by
    ``layout`` (a build's; default :func:`spatial_param_layout`)."""
    from zmpguard.runtime.errors import ParameterError

    V = np.asarray(vertices, dtype=float)
    m = np.asarray(margin, dtype=float)
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise ParameterError(f"must be >= 0 m, found {margin}", "margin")
    try:
        E, d = polygon_edges(V, margin)
    except ValueError as exc:
        raise ParameterError(str(exc), "margin") from None
    # the shrunk polygon must keep an interior: some point strictly inside every edge
    if _empty(E, d):
        raise ParameterError(f"a margin of {margin} m leaves no admissible ZMP in the support polygon; reduce it",
                             "margin")
    if not np.isfinite(mu_yaw) or mu_yaw <= 0:
        raise ParameterError(f"must be > 0 m, found {mu_yaw}", "mu_yaw")
    vals = dict(params.values())
    vals.update({"edge_n": E.ravel(), "edge_d": d, "mu_yaw": np.array([float(mu_yaw)]),
                 "w_off": np.zeros(SPATIAL_WRENCH)})
    lay = spatial_param_layout(params.n, len(V)) if layout is None else [(str(a), int(b)) for a, b in layout]
    parts = []
    for name, size in lay:
        if name not in vals or np.size(vals[name]) != size:
            raise ParameterError(f"the build's parameter {name!r} ({size} values) does not fit this robot; "
                                 "regenerate the build", name)
        parts.append(np.asarray(vals[name], dtype=float).ravel())
    return np.concatenate(parts)


def _empty(E: np.ndarray, d: np.ndarray) -> bool:
    """Whether ``E p <= d`` has no interior point: the shrunk polygon's corners (adjacent
    edges intersected) must have a centroid strictly inside every edge."""
    V = len(d)
    pts = []
    for i in range(V):
        j = (i + 1) % V
        A = np.array([E[i], E[j]])
        if abs(np.linalg.det(A)) < 1e-12:
            return True
        pts.append(np.linalg.solve(A, [d[i], d[j]]))
    P = np.array(pts)
    c = P.mean(axis=0)
    return not np.all(E @ c < d)
