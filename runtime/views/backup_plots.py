"""Figures of a backup run (:class:`zmpguard.runtime.running.backup.BackupResult`; matplotlib, ``ax=`` accepted,
the figure returned, nothing shown, the backend never changed).

* :func:`plot_support` — the centres of pressure against time over the support: the stance foot alone
  until touchdown, then the hull of both soles (the support growing at touchdown); the total centre of
  pressure, each foot's, the capture point; the trigger and the touchdown marked.
* :func:`plot_step_snapshots` — stick figures from the push to the end, side by side in time as the
  robot moves, the soles drawn where they stand (the stepping sole from touchdown on), the push arrow.
* :func:`plot_mujoco_support` and :func:`plot_mujoco_feet` — the same run on MuJoCo (both feet free;
  the per-step series of :func:`~zmpguard.runtime.contact.validate_backup.validate_backup`): each
  sole's measured centre of pressure beside the controller model's, over the support that grows at
  touchdown; the stance foot's pitch and the stepping sole's height.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from zmpguard.runtime.views.figures import figure_and_axes
from zmpguard.runtime.files import atomic_write

__all__ = ["plot_support", "plot_step_snapshots", "save_backup_figures", "plot_mujoco_support", "plot_mujoco_feet",
           "save_mujoco_backup_figures"]


def _sole(res: Any) -> tuple[float, float] | None:
    if not res.impact:
        return None
    x_h = float(res.impact["sole"][0])
    return x_h, x_h + float(res.summary.get("sole_length", 0.3))


def _events(ax: Axes, summary: dict[str, Any]) -> None:
    """The trigger and the touchdown as dotted vertical lines; the trigger's name left of its line, the
    touchdown's right of its own (the trigger comes first), between the axes and the title."""
    for key, name, col, ha in (("backup_at", "backup", "tab:red", "right"),
                               ("touchdown_at", "touchdown", "tab:blue", "left")):
        if summary.get(key) is not None:
            ax.axvline(summary[key], color=col, lw=0.8, ls=":")
            ax.text(summary[key], 1.0, f" {name} {summary[key]:.3f} s ", transform=ax.get_xaxis_transform(),
                    fontsize=7, color=col, va="bottom", ha=ha)


def plot_support(res: Any, *, ax: Axes | None = None) -> Figure:
    """Centres of pressure (m, world x) against time (s) over the support (module docstring)."""
    fig, ax = figure_and_axes(ax, (8, 3.8))
    heel, toe = res.summary["support"]
    t = res.t[:-1]
    s = res.summary
    t_td = s.get("touchdown_at")
    t_end = float(res.t[-1])
    sole = _sole(res)
    if t_td is None or sole is None:
        ax.fill_between([0, t_end], heel, toe, color="tab:green", alpha=0.1, label="support: stance foot")
    else:
        ax.fill_between([0, t_td], heel, toe, color="tab:green", alpha=0.1, label="support: stance foot")
        lo, hi = min(heel, sole[0]), max(toe, sole[1])
        t_lo = s.get("liftoff_at")  # the return to one leg: the support shrinks back at lift-off
        t_ds = t_lo if t_lo is not None else t_end
        ax.fill_between([t_td, t_ds], lo, hi, color="tab:green", alpha=0.2, label="support: hull of both soles")
        ax.fill_between([t_td, t_ds], sole[0], sole[1], color="tab:blue", alpha=0.08, label="stepping sole")
        if t_lo is not None:
            ax.fill_between([t_lo, t_end], heel, toe, color="tab:green", alpha=0.1)
    ds = res.mode == 2
    ax.plot(t, np.where(~ds, res.cop_s, np.nan), color="k", lw=1.2, label="ZMP, stance foot alone")
    ax.plot(t, np.where(ds, res.zmp, np.nan), color="k", lw=1.6, ls="--", label="total centre of pressure")
    ax.plot(t, np.where(ds, res.cop_s, np.nan), color="tab:orange", lw=0.9, label="stance foot's")
    ax.plot(t, np.where(ds, res.cop_sw, np.nan), color="tab:blue", lw=0.9, label="stepping foot's")
    if np.isfinite(res.xi).any():
        ax.plot(t, res.xi, color="tab:purple", lw=0.9, ls=":", label="capture point")
    _finish(ax, s, min(heel, sole[0] if sole else heel) - 0.3, max(toe, sole[1] if sole else toe) + 0.3,
            f"{res.scenario.name}: backup step")
    return fig


def _finish(ax: Axes, s: dict[str, Any], lo: float, hi: float, title: str) -> None:
    """The events, the x range ``[lo, hi]`` (m), the labels, and the title with the step and the verdict."""
    _events(ax, s)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("x [m]")
    verdict = "recovered" if s.get("recovered") else f"not recovered: {s.get('failure')}"
    step = s.get("step_length")
    ax.set_title(title + (f" {step:+.2f} m" if step is not None else " not taken") + f" ({verdict})", fontsize=9, pad=14)
    ax.legend(loc="lower left", fontsize=7, ncol=2)


def plot_step_snapshots(res: Any, segments: Sequence[Sequence[int]], *, ax: Axes | None = None,
                        times: Sequence[float] | None = None) -> Figure:
    """Stick figures at ``times`` (default: the push, the trigger, every 0.1 s of the swing, touchdown,
    then every 0.5 s) in world coordinates, darker with time; soles as thick lines on the ground."""
    from zmpguard.runtime.views.plots import draw_robot

    fig, ax = figure_and_axes(ax, (9, 4.5))
    s = res.summary
    heel, toe = s["support"]
    if times is None:
        p0 = min((p.t for p in res.scenario.pushes), default=0.0)
        t_b = s.get("backup_at") or p0
        t_td = s.get("touchdown_at")
        times = [p0] + ([t_b + k * 0.1 for k in range(1, 10) if t_td is None or t_b + k * 0.1 < t_td]
                        + [t_td] if t_td is not None else [])
        times = times + list(np.arange((t_td or p0) + 0.5, float(res.t[-1]) + 1e-9, 0.5))
    rows = [int(np.nanargmin(np.abs(res.t - tt) + np.where(np.isfinite(res.points[:, 0, 0]), 0, 1e9)))
            for tt in times]
    ax.plot([heel, toe], [0, 0], color="tab:orange", lw=4, solid_capstyle="butt", label="stance sole")
    sole = _sole(res)
    if sole is not None:
        ax.plot(sole, [0, 0], color="tab:blue", lw=4, solid_capstyle="butt", label="stepping sole (landed)")
    for k, r in enumerate(rows):
        shade = 0.75 - 0.7 * k / max(1, len(rows) - 1)
        draw_robot(ax, res.points[r], segments, color=str(shade), lw=1.2)
    for p in res.scenario.pushes:
        r = int(np.nanargmin(np.abs(res.t - p.t) + np.where(np.isfinite(res.points[:, 0, 0]), 0, 1e9)))
        i = res.point_names.index(p.point)
        x, z = res.points[r, :, i]
        d = np.asarray(p.impulse, float)
        d = 0.3 * d / max(np.linalg.norm(d), 1e-9)
        ax.annotate("", xy=(x, z), xytext=(x - d[0], z - d[1]), arrowprops=dict(arrowstyle="->", color="tab:red"))
    ax.axhline(0, color="k", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"{res.scenario.name}: the step (t = " + ", ".join(f"{t:.2f}" for t in times[:6])
                 + (" ..." if len(times) > 6 else "") + " s)", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    return fig


def save_backup_figures(res: Any, segments: Sequence[Sequence[int]], out_dir: "str | Path",
                        stem: str | None = None) -> dict[str, Path]:
    """Write ``<stem>_support.png`` and ``<stem>_snapshots.png`` atomically (``stem`` default
    ``<scenario>_backup``)."""
    stem = stem or f"{res.scenario.name}_backup"
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for key, fig in (("support", plot_support(res)), ("snapshots", plot_step_snapshots(res, segments))):
        p = out / f"{stem}_{key}.png"
        atomic_write(p, lambda f, fig=fig: fig.savefig(f, format="png", dpi=130, bbox_inches="tight"), binary=True)
        paths[key] = p
    return paths


def plot_mujoco_support(series: dict[str, np.ndarray], summary: dict[str, Any], support: Sequence[float],
                        sole_length: float, *, ax: Axes | None = None) -> Figure:
    """MuJoCo's centre of pressure of each sole (m, x; the stance sole's in its own frame, the stepping
    sole's in the world: the stance foot's slip is below a few mm on a recovered run) against time (s),
    solid, beside the controller model's (dotted), over the support: the stance sole, from touchdown
    the hull of both soles (the stepping sole where MuJoCo landed it)."""
    fig, ax = figure_and_axes(ax, (8, 3.8))
    t = series["t"]
    ok = np.isfinite(t)
    t, m = t[ok], series["mode"][ok]
    heel, toe = (float(x) for x in support)
    t_td = summary.get("touchdown_at")
    t_end = float(t[-1]) if t.size else 0.0
    if t_td is None:
        ax.fill_between([0, t_end], heel, toe, color="tab:green", alpha=0.1, label="support: stance foot")
        x_h = None
    else:
        k = int(np.searchsorted(t, t_td))
        x_h = float(series["sole_x"][ok][min(k, t.size - 1)])
        ax.fill_between([0, t_td], heel, toe, color="tab:green", alpha=0.1, label="support: stance foot")
        ax.fill_between([t_td, t_end], min(heel, x_h), max(toe, x_h + sole_length), color="tab:green", alpha=0.2,
                        label="support: hull of both soles")
        ax.fill_between([t_td, t_end], x_h, x_h + sole_length, color="tab:blue", alpha=0.08, label="stepping sole")
    ax.plot(t, series["cop_s"][ok], color="tab:orange", lw=1.0, label="stance sole (MuJoCo)")
    ax.plot(t, np.where(m >= 1, series["model_cop_s"][ok], np.nan), color="tab:orange", lw=0.9, ls=":",
            label="stance sole (controller's model)")
    ax.plot(t, np.where(m == 2, series["cop_sw"][ok], np.nan), color="tab:blue", lw=1.0, label="stepping sole (MuJoCo)")
    ax.plot(t, np.where(m == 2, series["model_cop_sw"][ok], np.nan), color="tab:blue", lw=0.9, ls=":",
            label="stepping sole (controller's model)")
    _finish(ax, summary, min(heel, x_h if x_h is not None else heel) - 0.2,
            max(toe, x_h + sole_length if x_h is not None else toe) + 0.2,
            f"{summary.get('scenario', '')} on MuJoCo (both feet free): step")
    return fig


def plot_mujoco_feet(series: dict[str, np.ndarray], summary: dict[str, Any], *, ax: Axes | None = None) -> Figure:
    """MuJoCo's stance foot pitch (deg, > 0 toe down; left axis) and the stepping sole's heel height
    (mm, world; right axis) against time (s)."""
    fig, ax = figure_and_axes(ax, (8, 3.4))
    t = series["t"]
    ok = np.isfinite(t)
    ax.plot(t[ok], series["pitch"][ok], color="k", lw=1.0, label="stance foot pitch [deg]")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("stance foot pitch [deg]")
    ax2 = ax.twinx()
    ax2.plot(t[ok], 1e3 * series["sole_z"][ok], color="tab:blue", lw=1.0, label="stepping heel height [mm]")
    ax2.set_ylabel("stepping heel height [mm]")
    _events(ax, summary)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=7)
    ax.set_title(f"{summary.get('scenario', '')} on MuJoCo: the feet (largest pitch "
                 f"{summary.get('max_stance_pitch_deg', float('nan')):.2f} deg)", fontsize=9, pad=14)
    return fig


def save_mujoco_backup_figures(series: dict[str, np.ndarray], summary: dict[str, Any], support: Sequence[float],
                               sole_length: float, out_dir: "str | Path", stem: str) -> dict[str, Path]:
    """Write ``<stem>_support.png`` and ``<stem>_feet.png`` atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for key, fig in (("support", plot_mujoco_support(series, summary, support, sole_length)),
                     ("feet", plot_mujoco_feet(series, summary))):
        p = out / f"{stem}_{key}.png"
        atomic_write(p, lambda f, fig=fig: fig.savefig(f, format="png", dpi=130, bbox_inches="tight"), binary=True)
        paths[key] = p
    return paths
