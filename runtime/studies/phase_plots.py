"""Pictures of the zero-dynamics analysis (paper Figs. 5-7), headless (Agg).

Every function returns a :class:`matplotlib.figure.Figure` and never shows it;
save with ``fig.savefig``. Artists carry a ``gid`` so tests and callers can find
them: ``trajectory``, ``separatrix``, ``equilibrium``, ``singular``, ``below_ground``
(Fig. 6); ``left_edge``, ``right_edge``, ``switching_surface``, ``switched``
(Fig. 7); ``segment``, ``com``, ``zmp``, ``ground`` (Fig. 5); ``slice`` (n > 1).
Axes: q in rad, q' in rad/s, positions in m (world x, z).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from zmpguard.runtime.defaults import PHASE_DT, PHASE_GRID, PHASE_HORIZON
from zmpguard.runtime.files import atomic_write  # noqa: E402
from zmpguard.runtime.views.figures import direction_arrows, root_figure
from zmpguard.runtime.studies.phase import (  # noqa: E402
    CLEARANCE_TOL,
    PhaseAnalysis,
    analyse,
    portrait,
    slice_field,
    Equilibrium,
    Portrait,
    SliceField,
    SwitchedResult,
    call,
)

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from zmpguard.runtime.loading.library import Build

__all__ = ["portrait_figure", "switching_figure", "equilibrium_figure", "slice_figure", "segments_of",
           "write_phase_report"]

log = logging.getLogger(__name__)

_MARKERS = {"saddle": "X", "centre": "o", "stable node": "v", "unstable node": "^",
            "stable focus": "s", "unstable focus": "D"}


def _marker(kind: str) -> str:
    for key, m in _MARKERS.items():
        if key in kind:
            return m
    return "P"


def _mark_equilibria(ax: Any, eqs: Sequence[Equilibrium]) -> None:
    for e in eqs:
        ax.plot([e.q[0]], [e.qd[0]], _marker(e.type), color="crimson", ms=10, zorder=5, gid="equilibrium",
                label=f"{e.type} q* = {e.q[0]:.4f} rad")


def _fig_ax(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes, bool]:
    if ax is not None:
        return root_figure(ax), ax, False
    fig = Figure(figsize=figsize)
    return fig, fig.add_subplot(), True


def portrait_figure(p: Portrait, title: str | None = None, *, ax: Axes | None = None) -> Figure:
    """Fig. 6: trajectories (one line per grid initial condition, an arrowhead
    showing the direction of time), separatrices of the saddles, equilibria marked
    by type, singular lines q = const, and the region where the robot would be
    below the ground shaded."""
    fig, ax, own = _fig_ax(ax, (7.5, 5.5))
    (ql, qh), (dl, dh) = p.box
    a, b = p.q_range
    for lo, hi in ((ql, a), (b, qh)):
        if hi > lo:
            ax.axvspan(lo, hi, color="0.85", zorder=0, gid="below_ground")
    for j in range(p.traj.shape[2]):
        ax.plot(p.traj[0, :, j], p.traj[1, :, j], color="steelblue", lw=0.7, gid="trajectory")
        direction_arrows(ax, p.traj[0, :, j], p.traj[1, :, j], color="steelblue", at=0.3, gid="direction")
    for s in p.separatrices:
        ax.plot(s[0], s[1], color="darkorange", lw=1.6, gid="separatrix")
    for qs in p.singular_q:
        if ql <= qs <= qh:
            ax.axvline(qs, color="k", ls=":", lw=1.2, gid="singular")
    _mark_equilibria(ax, p.equilibria)
    ax.set_xlim(ql, qh)
    ax.set_ylim(dl, dh)
    ax.set_xlabel("q (rad)")
    ax.set_ylabel("q' (rad/s)")
    ax.set_title(title or f"Zero dynamics, ZMP held at r* = {p.rstar:g} m (shaded: below the ground)")
    if p.equilibria:
        ax.legend(loc="upper right", fontsize=8)
    if own:
        fig.tight_layout()
    return fig


def switching_figure(left: Portrait, right: Portrait, sw: SwitchedResult, n_samples: int = 6,
                     title: str | None = None, *, ax: Axes | None = None) -> Figure:
    """Fig. 7: phase curves with the ZMP at the left edge (solid) and the right edge
    (dashed), the switching surface ``q = q_switch``, the bounded grid points and a
    few sample switched trajectories (arrowheads show the direction of time)."""
    fig, ax, own = _fig_ax(ax, (7.5, 5.5))
    (ql, qh), (dl, dh) = sw.box
    for j in range(left.traj.shape[2]):
        ax.plot(left.traj[0, :, j], left.traj[1, :, j], "-", color="0.45", lw=0.6, gid="left_edge")
    for j in range(right.traj.shape[2]):
        ax.plot(right.traj[0, :, j], right.traj[1, :, j], "--", color="0.45", lw=0.6, gid="right_edge")
    ax.axvline(sw.q_switch, color="k", lw=1.5, gid="switching_surface")
    ok = sw.bounded
    ax.plot(sw.x0[0, ok], sw.x0[1, ok], ".", color="seagreen", ms=3, gid="bounded", label="bounded start")
    # Samples: bounded starts spread over the set, then unbounded ones if too few.
    idx = list(np.flatnonzero(ok)[np.linspace(0, max(ok.sum() - 1, 0), min(n_samples, int(ok.sum())),
                                              dtype=int)]) if ok.any() else []
    idx += list(np.flatnonzero(~ok)[:max(0, n_samples - len(idx))])
    for j in idx:
        c = "crimson" if ok[j] else "purple"
        ax.plot(sw.traj[0, :, j], sw.traj[1, :, j], color=c, lw=1.2, gid="switched")
        direction_arrows(ax, sw.traj[0, :, j], sw.traj[1, :, j], color=c, at=0.15, size=11, gid="direction")
    _mark_equilibria(ax, left.equilibria + right.equilibria)
    ax.set_xlim(ql, qh)
    ax.set_ylim(dl, dh)
    ax.set_xlabel("q (rad)")
    ax.set_ylabel("q' (rad/s)")
    ax.set_title(title or (f"Switched ZMP: {sw.r_left:g} m for q < {sw.q_switch:g}, {sw.r_right:g} m above "
                           f"(solid / dashed); bounded {100 * sw.fraction:.1f} %"), fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    if own:
        fig.tight_layout()
    return fig


def segments_of(build: Build) -> list[tuple[int, int]]:
    """Stick-figure segments as index pairs into the columns of ``points``: the
    build's own (``manifest["segments"]``, made once by
    :func:`zmpguard.codegen.build.drawing_segments`), the one source every figure uses."""
    return [(int(a), int(b)) for a, b in build.segments]


def equilibrium_figure(build: Build, eq: Equilibrium, title: str | None = None, *,
                       ax: Axes | None = None) -> Figure:
    """Fig. 5: the robot at the equilibrium posture (stick figure from the compiled
    ``points``), with its CoM and the ZMP ``r*`` on the ground marked."""
    P = len(build.point_names)
    (pts,) = call(build, "points", eq.q)
    pts = pts if pts.shape == (2, P) else np.reshape(pts, (2, P), order="F")
    (com,) = call(build, "com", eq.q)
    com = np.ravel(com)
    fig, ax, own = _fig_ax(ax, (5.5, 5.5))
    for a, b in segments_of(build):
        ax.plot(pts[0, [a, b]], pts[1, [a, b]], "-", color="0.2", lw=2.5, gid="segment")
    ax.plot(pts[0], pts[1], "o", color="0.2", ms=3)
    x_lo = min(float(np.min(pts[0])), eq.rstar, *build.support) - 0.1
    x_hi = max(float(np.max(pts[0])), eq.rstar, *build.support) + 0.1
    ax.axhline(0.0, color="saddlebrown", lw=1.5, gid="ground")
    ax.axhspan(min(-0.05, float(np.min(pts[1])) - 0.05), 0.0, color="burlywood", alpha=0.4)
    ax.plot([com[0]], [com[1]], "o", ms=11, mfc="gold", mec="k", gid="com", label=f"CoM x = {com[0]:.4f} m")
    ax.plot([com[0], com[0]], [0.0, com[1]], ":", color="goldenrod")
    ax.plot([eq.rstar], [0.0], "^", ms=11, color="crimson", gid="zmp", label=f"ZMP r* = {eq.rstar:.4f} m")
    if build.n == 1:
        label = f"q* = {eq.q[0]:.4f} rad ({np.degrees(eq.q[0]):.2f} deg)"
    else:
        label = "q* = [" + ", ".join(f"{v:.3f}" for v in eq.q) + "] rad"
    ax.set_title(title or f"Equilibrium for r* = {eq.rstar:g} m: {eq.type}\n{label}", fontsize=9)
    # Equal aspect adjusts the data limits; an x-range hint keeps the ZMP and the foot in view.
    ax.update_datalim([(x_lo, 0.0), (x_hi, 0.0)])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.legend(loc="upper right", fontsize=8)
    if not eq.above_ground:
        ax.text(0.02, 0.02, f"a point is below the ground (tol {CLEARANCE_TOL:g} m)", transform=ax.transAxes,
                fontsize=8, color="crimson")
    if own:
        fig.tight_layout()
    return fig


def _slice_label(label: str) -> str:
    if label.startswith("qd["):
        return f"q'{label[2:]} (rad/s)"
    return f"{label} (rad)"


def slice_figure(s: SliceField, title: str | None = None, *, ax: Axes | None = None) -> Figure:
    """n > 1: the zero-dynamics vector field on a 2-D slice through an equilibrium
    (every other joint held at the equilibrium: q = q*, q' = 0), the equilibrium
    marked with its type; stream lines carry arrows in the direction of time."""
    fig, ax, own = _fig_ax(ax, (7.0, 5.5))
    X, Y = np.meshgrid(s.axes[0], s.axes[1])
    ax.streamplot(X, Y, s.U, s.V, density=1.2, color="steelblue", linewidth=0.8)
    ax.collections[-1].set_gid("slice")
    e = s.equilibrium
    x_eq = np.r_[e.q, e.qd]
    ax.plot([x_eq[s.coords[0]]], [x_eq[s.coords[1]]], _marker(e.type), color="crimson", ms=10, gid="equilibrium",
            label=e.type)
    ax.set_xlabel(_slice_label(s.labels[0]))
    ax.set_ylabel(_slice_label(s.labels[1]))
    lam = max(e.eigenvalues, key=lambda z: z.real)
    n = len(e.q)
    ax.set_title(title or f"Zero dynamics slice at r* = {e.rstar:g} m (largest Re lambda = {lam.real:.3f} 1/s)",
                 fontsize=9)
    if n > 1:
        ax.text(0.01, 0.01, f"the other {n - 1} joints are held at the equilibrium (q = q*, q' = 0)",
                transform=ax.transAxes, fontsize=7, va="bottom", gid="slice_note")
    ax.legend(loc="upper right", fontsize=8)
    if own:
        fig.tight_layout()
    return fig


def write_phase_report(
    build: Build, rstar: float, out: str | Path, switch_at: float | None = None, grid: int = PHASE_GRID,
    horizon: float = PHASE_HORIZON, dt: float = PHASE_DT, posture: Sequence[float] | None = None,
    controller: Any = None,
) -> tuple[PhaseAnalysis, list[Path]]:
    """Run :func:`~zmpguard.runtime.phase.analyse` and write its pictures.

    One joint: ``out`` gets the Fig. 6 portrait (ZMP at ``rstar``), ``<stem>_equilibrium``
    the Fig. 5 picture (when an equilibrium exists) and, with ``switch_at``,
    ``<stem>_switching`` the Fig. 7 portrait between the support edges. n joints:
    ``out`` gets the slice through the equilibrium in the first joint's (q, q')
    plane, ``<stem>_equilibrium`` the posture. The grid is ``grid x grid`` for the
    switched boundedness and about half that for drawn trajectories.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    res = analyse(build, rstar, switch_at=switch_at, grid=grid, horizon=horizon, dt=dt, posture=posture,
                  controller=controller)
    paths: list[Path] = []

    def save(fig: Figure, path: Path) -> None:
        fmt = path.suffix.lstrip(".") or "png"
        atomic_write(path, lambda f: fig.savefig(f, dpi=120, format=fmt), binary=True)
        paths.append(path)
        log.info("wrote %s", path)

    side = lambda tag: out.with_name(f"{out.stem}_{tag}{out.suffix or '.png'}")  # noqa: E731
    n_draw = max(3, min(grid, 15))
    if build.n == 1:
        save(portrait_figure(portrait(build, rstar, grid=n_draw, horizon=horizon, dt=dt)), out)
        if res.switched is not None:
            sw = res.switched
            left = portrait(build, sw.r_left, grid=n_draw, horizon=horizon, dt=dt, box=sw.box)
            right = portrait(build, sw.r_right, grid=n_draw, horizon=horizon, dt=dt, box=sw.box)
            save(switching_figure(left, right, sw), side("switching"))
    else:
        save(slice_figure(slice_field(build, res.equilibria[0])), out)
    if res.equilibria:
        save(equilibrium_figure(build, res.equilibria[0]), side("equilibrium"))
    return res, paths
