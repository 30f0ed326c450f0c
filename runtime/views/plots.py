"""Figures of simulation results (matplotlib; every function takes an optional
``ax`` (``fig`` for the multi-panel joints figure) and returns its Figure; nothing
here shows a figure or changes the backend).

* :func:`plot_zmp` — ZMP against time with the support interval, with and without
  invariance control on one axis (the paper's Fig. 8).
* :func:`plot_snapshots` — a snapshot series of stick figures, without (grey) and
  with (black) invariance control, arrows at the pushes (Fig. 9).
* :func:`plot_joints` — joint angles against time, desired dashed.
* :func:`plot_mode` — the controller mode (nominal / corrective at either bound).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from zmpguard.runtime.errors import SimulationError  # noqa: E402
from zmpguard.runtime.running.simulate import SimulationResult  # noqa: E402
from zmpguard.runtime.views.figures import clip_axis, figure_and_axes

__all__ = ["plot_zmp", "plot_snapshots", "plot_joints", "plot_mode", "draw_robot", "save_figures"]


def _pushes(ax: Axes, res: SimulationResult, label: bool = True) -> None:
    """Dotted lines at the pushes, each labelled with its size and point at the top."""
    for p in res.scenario.pushes:
        ax.axvline(p.t, color="tab:red", lw=0.8, ls=":", alpha=0.7)
        if label:
            ax.text(p.t, 1.0, f" {np.linalg.norm(p.impulse):g} N s at {p.point}", transform=ax.get_xaxis_transform(),
                    rotation=0, ha="left", va="bottom", fontsize=7, color="tab:red", clip_on=False, gid="push_label")


def plot_zmp(with_ic: SimulationResult, without_ic: SimulationResult | None = None, *,
             ax: Axes | None = None) -> Figure:
    """ZMP x (m) vs time (s); the ZMP bounds (heel and toe side) shaded; pushes
    dotted and labelled (Fig. 8). A run that leaves the bounds far (a diverging
    nominal run) is clipped to a few foot lengths around them, marked and noted."""
    fig, ax = figure_and_axes(ax, (8, 3.6))
    y_l, y_u = with_ic.scenario.bounds
    ax.axhspan(y_l, y_u, color="tab:green", alpha=0.08, label="admissible ZMP region")
    ax.axhline(y_l, color="k", lw=0.8)
    ax.axhline(y_u, color="k", lw=0.8)
    # the bounds' names at the left, before the first push (the legend is at the lower right)
    for y, name, va in ((y_l, "heel side", "top"), (y_u, "toe side", "bottom")):
        ax.text(0.005, y, f"{name} {y:g} m", transform=ax.get_yaxis_transform(), ha="left", va=va, fontsize=7,
                gid="bound_label")
    t = with_ic.t[:-1]
    if without_ic is not None:
        _welded(ax, without_ic, "-", "0.45", "without invariance control")
    label = (f"with invariance control ({with_ic.scenario.controller.law})" if with_ic.invariance
             else "without invariance control")
    _welded(ax, with_ic, "--", "k", label)
    _pushes(ax, with_ic)
    width = y_u - y_l
    runs = [(with_ic.t[:-1], with_ic.zmp, "with" if with_ic.invariance else "run")]
    if without_ic is not None:
        runs.append((without_ic.t[:-1], without_ic.zmp, "without"))
    clip_axis(ax, y_l - 1.5 * width, y_u + 1.5 * width, runs)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ZMP x [m]")
    ax.set_xlim(t[0], with_ic.t[-1])
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{with_ic.scenario.name}: ZMP trajectory", pad=14)
    return fig


def _welded(ax, res: SimulationResult, ls: str, color: str, label: str) -> None:
    """The ZMP of a welded-foot run; from the moment the ZMP left the foot (the real foot would
    tip, ``summary["foot_tips_at"]``) on, drawn faint over a grey band: not physical any more."""
    t, z = res.t[:-1], res.zmp
    tip = (res.summary or {}).get("foot_tips_at")
    if tip is None:
        ax.plot(t, z, ls, color=color, lw=1.3, label=label)
        return
    k = int(np.searchsorted(t, tip))
    ax.plot(t[:k + 1], z[:k + 1], ls, color=color, lw=1.3, label=label)
    ax.plot(t[k:], z[k:], ls, color=color, lw=0.8, alpha=0.35)
    ax.axvline(tip, color="tab:red", lw=1.0)
    ax.axvspan(tip, res.t[-1], color="0.85", alpha=0.5, lw=0, zorder=0,
               label=f"{label}: foot would tip at {tip:.3f} s, not physical after")


def draw_robot(ax, points: np.ndarray, segments: Sequence[Sequence[int]], color: str = "k",
               lw: float = 1.5, alpha: float = 1.0, zorder: int = 2) -> None:
    """Draw a stick figure: ``points`` is (2, P) world (x, z), ``segments`` index pairs."""
    for i, j in segments:
        ax.plot([points[0, i], points[0, j]], [points[1, i], points[1, j]], "-", color=color, lw=lw,
                alpha=alpha, zorder=zorder, solid_capstyle="round")


def plot_snapshots(
    with_ic: SimulationResult,
    segments: Sequence[Sequence[int]],
    without_ic: SimulationResult | None = None,
    times: Sequence[float] | None = None,
    spacing: float = 0.9,
    *,
    ax: Axes | None = None,
) -> Figure:
    """Snapshot series (Fig. 9): stick figures at ``times`` side by side (offset in
    x by ``spacing`` m), without invariance control grey, with it black; arrows
    show the pushes at their point of attack; each snapshot's time above it."""
    sc = with_ic.scenario
    if times is None:
        pts = [p.t for p in sc.pushes]
        times = sorted(set([0.0, 1.0] + pts + [t + 0.15 for t in pts] + [t + 0.4 for t in pts] + [sc.duration]))
    fig, ax = figure_and_axes(ax, (min(2 + 1.3 * len(times), 18), 4.2))
    dt = sc.dt
    idx = [min(int(round(t / dt)), len(with_ic.t) - 1) for t in times]
    runs = [r for r in (with_ic, without_ic) if r is not None]
    # the time labels go above the tallest figure, clear of the axis ticks
    top = max(float(np.nanmax(_points_at(r, min(i, len(r.t) - 1))[1])) for r in runs for i in idx)
    for k, t in enumerate(times):
        i = min(int(round(t / dt)), len(with_ic.t) - 1)
        off = np.array([[k * spacing], [0.0]])
        ax.plot([off[0, 0] - 0.35, off[0, 0] + 0.6], [0, 0], color="0.6", lw=0.8)
        for res, color, lw in ((without_ic, "0.65", 2.2), (with_ic, "k", 1.4)):
            if res is None:
                continue
            P = _points_at(res, i)
            draw_robot(ax, P + off, segments, color=color, lw=lw)
        ax.text(off[0, 0] + 0.1, top + 0.08, f"t = {t:.2f} s", ha="center", va="bottom", fontsize=8, gid="snapshot_time")
        for p in sc.pushes:
            if abs(p.t - t) < 0.5 * dt:
                j = with_ic.point_names.index(p.point)
                P = _points_at(with_ic, i) + off
                vec = np.array(p.impulse) / max(np.linalg.norm(p.impulse), 1e-12) * 0.3
                ax.annotate("", xy=(P[0, j], P[1, j]), xytext=(P[0, j] - vec[0], P[1, j] - vec[1]),
                            arrowprops=dict(arrowstyle="->", color="tab:red", lw=1.8))
                # under the arrow's tail: above it sits the snapshot's time
                ax.text(P[0, j] - vec[0], P[1, j] - vec[1] - 0.04, f"{np.linalg.norm(p.impulse):g} N s",
                        color="tab:red", fontsize=7, ha="center", va="top")
    lo = min(ax.get_ylim()[0], -0.05)
    ax.set_ylim(lo, top + 0.3)  # room for the time labels inside the axes
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [m] (snapshot k drawn at x + {spacing:g} k m)")
    ax.set_ylabel("z [m]")
    if without_ic is not None:
        ax.set_title("Snapshots: without invariance control (grey), with (black)")
    else:
        kind = f"with invariance control ({sc.controller.law})" if with_ic.invariance else "without invariance control"
        ax.set_title(f"Snapshots: {sc.name}, {kind}")
    return fig


def _points_at(res: SimulationResult, i: int) -> np.ndarray:
    """Stored points at sample i, or the nearest stored sample (points are kept at ~100 Hz)."""
    P = res.points[i]
    if np.all(np.isfinite(P)):
        return P
    stored = np.flatnonzero(np.all(np.isfinite(res.points.reshape(len(res.points), -1)), axis=1))
    return res.points[stored[np.argmin(np.abs(stored - i))]]


def plot_joints(res: SimulationResult, reference: SimulationResult | None = None, *,
                fig: Figure | None = None) -> Figure:
    """Joint angles (rad) vs time; desired trajectory dashed; ``reference`` grey;
    one panel per joint, drawn into ``fig`` (a new figure by default)."""
    n = len(res.joint_names)
    cols = 2 if n > 1 else 1
    rows = int(np.ceil(n / cols))
    if fig is None:
        fig = Figure(figsize=(9, 1.8 * rows + 0.6), layout="constrained")
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    des = res.scenario.trajectory.sample(res.t)
    for j, name in enumerate(res.joint_names):
        ax = axes[j // cols][j % cols]
        if reference is not None:
            ax.plot(reference.t, reference.q[:, j], color="0.6", lw=1.0, label="without invariance")
        ax.plot(res.t, res.q[:, j], "k", lw=1.2, label="q")
        ax.plot(res.t, des[j], "--", color="tab:blue", lw=0.9, label="q_d")
        _pushes(ax, res, label=(j < cols))
        ax.set_ylabel(f"{name} [rad]", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0][0].legend(fontsize=7, loc="best")
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    return fig


def plot_mode(res: SimulationResult, *, ax: Axes | None = None) -> Figure:
    """Controller mode vs time: +1 corrective at the upper bound (toe side), -1 at
    the lower (heel side), 0 nominal."""
    fig, ax = figure_and_axes(ax, (8, 2.4))
    ax.step(res.t[:-1], res.mode, where="post", color="k", lw=1.0)
    if np.any(res.singular):
        ax.plot(res.t[:-1][res.singular], np.zeros(int(res.singular.sum())), "x", color="tab:red",
                label="singular (nominal fallback)")
        ax.legend(fontsize=7)
    _pushes(ax, res)
    ax.set_yticks([-1, 0, 1], ["corrective,\nheel side", "nominal", "corrective,\ntoe side"], fontsize=7)
    ax.set_ylabel("mode")
    ax.set_xlabel("t [s]")
    ax.set_title("Controller mode", pad=14)
    return fig


def save_figures(res: SimulationResult, segments: Sequence[Sequence[int]], out_dir: "str | Path",
                 reference: SimulationResult | None = None, stem: str | None = None) -> dict[str, Path]:
    """Write the ZMP, snapshot, joint and mode figures of one run (``reference``, if
    given, drawn grey beside it) as ``<stem>_<figure>.png``; returns figure name -> path.

    A 3-D run gets its own figures (:func:`~zmpguard.runtime.views.spatial_plots.save_spatial_figures`:
    the top view, the ZMP over time (``reference`` beside it), the snapshots; ``segments`` unused)."""
    from zmpguard.runtime.files import write_pngs
    from zmpguard.runtime.kinds import SPATIAL, kind_of

    if kind_of(res) == SPATIAL:
        from zmpguard.runtime.views.spatial_plots import save_spatial_figures

        return save_spatial_figures(res, out_dir, stem, reference=reference)

    for r in (res, reference):
        if r is not None and len(r.zmp) == 0:
            raise SimulationError(f"nothing to plot: the {'nominal' if not r.invariance else 'invariance'} run "
                                  "diverged in its first step (the state became non-finite right after a push at "
                                  "t = 0?); its data and summary are saved, lower the push")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = stem or f"{res.scenario.name}_{'invariance' if res.invariance else 'nominal'}"
    figs = {"zmp": plot_zmp(res, reference), "snapshots": plot_snapshots(res, segments, reference),
            "joints": plot_joints(res, reference), "mode": plot_mode(res)}
    if res.invariance:  # which of the controller's conditions were active when
        from zmpguard.runtime.views.constraint_plots import plot_active

        figs["active"] = plot_active(res)
    return write_pngs(figs, out, stem, 130)
