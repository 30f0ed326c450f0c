"""Figures of a MuJoCo validation (``zmpguard validate --plot``); every function returns its Figure.

* :func:`plot_cop_vs_zmp` — the sole's measured CoP (MuJoCo) and the controller's ZMP
  against time, for both runs, the foot's heel and toe drawn, push windows shaded, the
  moment the foot tipped marked and what follows greyed out;
* :func:`plot_foot` — foot pitch (deg) and heel/toe lift (mm) against time;
* :func:`plot_validation_snapshots` — stick figures from MuJoCo's body poses (the foot
  drawn as it really lies), without invariance control grey, with it black;
* 3-D robots (the sole on a free joint): :func:`plot_sole_lift` — the highest sole corner
  above the floor (mm, the rolling limit dashed) and the sole's tilt (deg) against time, and
  the top view (:func:`~zmpguard.runtime.views.spatial_plots.plot_zmp_top`, the measured CoP
  beside the controller's ZMP) and 3-D snapshots from MuJoCo's poses.

Each accepts ``ax=`` (or ``axes=``) to draw into the caller's axes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.figure import Figure

from zmpguard.runtime.contact.validate import POST_PUSH_WINDOW, TIP_PITCH_DEG, MujocoRun, ValidationResult

__all__ = ["plot_cop_vs_zmp", "plot_foot", "plot_validation_snapshots", "save_validation_figures", "plot_sole_lift"]


def _new(ax: Any, figsize: tuple[float, float], nrows: int = 1) -> tuple[Figure, Any]:
    if ax is not None:
        return ax.figure if nrows == 1 else ax[0].figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=True)
    return fig, axes


def _windows(ax: Any, run: MujocoRun) -> None:
    sc = run.scenario
    for p in sc.pushes:
        k0, m = p.steps(sc.dt)
        ax.axvspan(k0 * sc.dt, (k0 + m) * sc.dt + POST_PUSH_WINDOW, color="tab:red", alpha=0.08, lw=0)


def _grey_after(ax: Any, t_tip: float | None, t_end: float, label: str | None = "after the foot tipped") -> None:
    if t_tip is None:
        return
    ax.axvline(t_tip, color="tab:red", lw=1.0)
    ax.axvspan(t_tip, t_end, color="0.85", alpha=0.6, lw=0, zorder=0, label=label)


def plot_cop_vs_zmp(res: ValidationResult, axes: Any = None) -> Figure:
    """CoP (MuJoCo, solid) and ZMP (controller, dashed), m, against time: one panel per run
    (with invariance control on top); after the foot tipped the panel is greyed out."""
    names = [n for n in ("invariance", "nominal") if n in res.runs]
    fig, axes = _new(axes, (8.5, 2.4 * len(names) + 0.8), nrows=len(names))
    axes = np.atleast_1d(axes)
    heel, toe = res.summary["support"]
    lo, hi = res.summary["bounds"]
    end = max(float(r.scenario.duration) for r in res.runs.values())
    for ax, name in zip(axes, names):
        r = res.runs[name]
        ax.axhline(heel, color="k", lw=0.8)
        ax.axhline(toe, color="k", lw=0.8)
        if (lo, hi) != (heel, toe):
            for y in (lo, hi):
                ax.axhline(y, color="tab:green", lw=0.7, ls=":")
        t = r.t[:-1]
        ax.plot(t, r.cop, "-", color="tab:orange", lw=1.6, label="CoP, MuJoCo")
        ax.plot(t, r.zmp, "--", color="k", lw=0.9, label="ZMP, controller")
        _grey_after(ax, r.summary.get("tipped_at"), end)
        _windows(ax, r)
        ax.set_ylim(heel - 0.25 * (toe - heel), toe + 0.25 * (toe - heel))
        ax.set_xlim(0, end)
        ax.set_ylabel("x on the foot [m]")
        label = "with invariance control" if name == "invariance" else "without invariance control"
        ax.set_title(f"{label}", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{res.summary['scenario']}: CoP (MuJoCo, free foot) vs ZMP (controller); "
                 "foot = black lines, push windows red", fontsize=10)
    return fig


def plot_foot(res: ValidationResult, axes: Any = None) -> Figure:
    """Foot pitch (deg) and heel/toe lift above the floor (mm) against time, both runs."""
    fig, axes = _new(axes, (8.5, 4.6), nrows=2)
    end = max(float(r.scenario.duration) for r in res.runs.values())
    for name, ls in (("nominal", ":"), ("invariance", "-")):
        r = res.runs.get(name)
        if r is None:
            continue
        axes[0].plot(r.t, np.degrees(r.foot[:, 2]), ls, color="k", lw=1.0, label=name)
        axes[1].plot(r.t, np.maximum(r.heel_z, 0) * 1e3, ls, color="tab:blue", lw=1.0, label=f"heel ({name})")
        axes[1].plot(r.t, np.maximum(r.toe_z, 0) * 1e3, ls, color="tab:orange", lw=1.0, label=f"toe ({name})")
        for k, ax in enumerate(axes):
            _grey_after(ax, r.summary.get("tipped_at"), end,
                        label=f"after the foot tipped ({name})" if k == 0 else None)
    for ax in axes:
        _windows(ax, next(iter(res.runs.values())))
    for s in (TIP_PITCH_DEG, -TIP_PITCH_DEG):
        axes[0].axhline(s, color="tab:red", lw=0.6, ls="--")
    axes[0].set_ylabel("foot pitch [deg]")
    axes[1].set_ylabel("lift above floor [mm]")
    axes[1].set_yscale("symlog", linthresh=0.01)
    axes[1].set_xlabel("t [s]")
    axes[0].set_xlim(0, end)
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7, ncol=2)
    axes[0].set_title("Stance foot on real contact")
    return fig


def plot_validation_snapshots(res: ValidationResult, segments: Sequence[Sequence[int]],
                              times: Sequence[float] | None = None, spacing: float = 0.9, ax: Any = None) -> Figure:
    """Stick figures from MuJoCo at ``times`` (s) side by side, without invariance grey, with it black."""
    from zmpguard.runtime.views.plots import draw_robot

    first = next(iter(res.runs.values()))
    sc = first.scenario
    if times is None:
        pts = [p.t for p in sc.pushes]
        times = sorted(set([0.0] + pts + [t + 0.3 for t in pts] + [sc.duration]))
    fig, ax = _new(ax, (min(2 + 1.3 * len(times), 18), 4.2))
    for k, t in enumerate(times):
        off = np.array([[k * spacing], [0.0]])
        ax.plot([off[0, 0] - 0.35, off[0, 0] + 0.6], [0, 0], color="0.6", lw=0.8)
        for name, color, lw in (("nominal", "0.65", 2.2), ("invariance", "k", 1.4)):
            r = res.runs.get(name)
            if r is None or not len(r.point_t):
                continue
            i = int(np.argmin(np.abs(r.point_t - t)))
            if abs(r.point_t[i] - t) > 0.05:
                continue  # the run stopped (the robot fell) before t
            draw_robot(ax, r.points[i] + off, segments, color=color, lw=lw)
        ax.text(off[0, 0] + 0.1, -0.12, f"{t:.2f} s", ha="center", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (snapshots offset)")
    ax.set_ylabel("z [m]")
    ax.set_title("MuJoCo, free foot: without invariance control (grey), with (black)")
    return fig


def plot_sole_lift(runs: Sequence[Any], labels: Sequence[str] | None = None, axes: Any = None) -> Figure:
    """3-D MuJoCo runs: the highest sole corner above the floor (mm, 0 while every corner
    touches; the sole rolls about an edge past ``LIFT_TOL``, dashed) and the sole's tilt from the floor (deg), against time."""
    from zmpguard.runtime.contact.validate_spatial import LIFT_TOL

    fig, (a1, a2) = _new(axes, (7.0, 4.2), nrows=2)
    for k, r in enumerate(runs):
        lab = labels[k] if labels else r.law
        a1.plot(r.t, np.asarray(r.lift) * 1e3, color=f"C{k}", lw=1.5 if k == 0 else 1.0, label=lab)
        a2.plot(r.t, r.tilt_deg, color=f"C{k}", lw=1.5 if k == 0 else 1.0, label=lab)
    a1.axhline(LIFT_TOL * 1e3, color="0.4", ls="--", lw=0.8, label=f"rolls beyond {LIFT_TOL * 1e3:g} mm")
    a1.set_ylabel("corner above floor (mm)")
    a2.set_ylabel("sole tilt (deg)")
    a2.set_xlabel("t (s)")
    a1.legend(fontsize=7, loc="upper right")
    a1.set_title(f"{runs[0].robot} on MuJoCo, the sole free", fontsize=9)
    return fig


def save_validation_figures(res: Any, segments: Sequence[Sequence[int]],
                            out_dir: "str | Path") -> dict[str, Path]:
    """Write ``<scenario>_mujoco_{cop,foot,snapshots}.png`` (a 3-D validation:
    ``<scenario>_mujoco_{top,lift}.png`` and ``<scenario>_mujoco_<law>_snapshots.png``);
    returns figure name -> path."""
    from zmpguard.runtime.files import write_pngs
    from zmpguard.runtime.kinds import SPATIAL, kind_of

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if kind_of(res) == SPATIAL:
        from zmpguard.runtime.views.spatial_plots import SNAPSHOT_TIMES, plot_snapshots_3d, plot_zmp_top

        runs = list(res.runs.values())
        labels = [f"{r.law}, MuJoCo" for r in runs]
        stem = f"{res.scenario.name}_mujoco"
        paths = write_pngs({"top": plot_zmp_top(runs, labels), "lift": plot_sole_lift(runs, labels)}, out, stem, 110,
                           tight=True)
        for r in runs:
            paths[f"{r.law}_snapshots"] = write_pngs(
                {"snapshots": plot_snapshots_3d(r, list(SNAPSHOT_TIMES), views=((12, -60), (0, 0)))}, out,
                f"{stem}_{r.law}", 100, tight=True)["snapshots"]
        return paths
    stem = f"{res.summary['scenario']}_mujoco"
    figs = {"cop": plot_cop_vs_zmp(res), "foot": plot_foot(res), "snapshots": plot_validation_snapshots(res, segments)}
    return write_pngs(figs, out, stem, 120)
