"""Figures of 3-D runs: the ZMP in the support polygon (top view and over time)
and 3-D snapshots of the robot. Each function returns a matplotlib Figure and
accepts ``ax=`` (``fig=`` for the snapshots); figures are made without pyplot (nothing is
shown, registered or switched). :func:`save_spatial_figures` writes a run's three figures
atomically."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from zmpguard.runtime.running.simulate_spatial import SpatialResult, edge_names
from zmpguard.runtime.spatial import polygon_edges

__all__ = ["plot_zmp_top", "plot_zmp_time", "plot_snapshots_3d", "save_spatial_figures", "plot_push_sweep",
           "SNAPSHOT_TIMES"]

#: the times (s) of a run's snapshots
SNAPSHOT_TIMES = (0.0, 0.3, 0.6, 1.5)


def _closed(V: np.ndarray) -> np.ndarray:
    return np.vstack([V, V[:1]])


def plot_zmp_top(runs: Sequence[Any] | Any, labels: Sequence[str] | None = None,
                 ax: Any = None) -> Any:
    """Top view (sole frame, mm): the support polygon, the admissible polygon
    (shrunk by the margin) and the ZMP path of each run, its pushes marked; a MuJoCo run
    (the sole free) also its measured centre of pressure, dotted."""
    from matplotlib.figure import Figure

    runs = list(runs) if isinstance(runs, (list, tuple)) else [runs]
    fig = ax.figure if ax is not None else Figure(figsize=(5.5, 4.5), layout="constrained")
    ax = ax if ax is not None else fig.add_subplot(111)
    S = _closed(runs[0].support_polygon) * 1e3
    A = _closed(runs[0].admissible) * 1e3
    ax.fill(S[:, 0], S[:, 1], color="0.92", zorder=0)
    ax.plot(S[:, 0], S[:, 1], "k-", lw=1.5, label="support polygon")
    ax.plot(A[:, 0], A[:, 1], "k--", lw=0.8, label=f"margin {runs[0].margin * 1e3:g} mm")
    colors = [f"C{k}" for k in range(len(runs))]
    for k in reversed(range(len(runs))):  # the first run on top
        r = runs[k]
        lab = labels[k] if labels else r.law
        z = r.zmp * 1e3
        (line,) = ax.plot(z[:, 0], z[:, 1], lw=2.0 if k == 0 else 1.0, ls="-" if k == 0 else "--",
                          color=colors[k], label=lab)
        for ps in r.pushes:
            i = min(int(round(ps.t / (r.t[1] - r.t[0]))), len(z) - 1)
            ax.plot(*z[i], "o", color=line.get_color(), ms=4)
        cop = getattr(r, "cop", None)
        if cop is not None and np.ndim(cop) == 2:
            c = np.asarray(cop, float) * 1e3
            ax.plot(c[:, 0], c[:, 1], ":", lw=1.0, color=line.get_color(), label=f"{lab}: measured CoP")
    lo, hi = S.min(axis=0), S.max(axis=0)
    pad = 0.6 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("ZMP x (mm, forward)")
    ax.set_ylabel("ZMP y (mm, left)")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{runs[0].robot}: ZMP on the sole (top view)", fontsize=9)
    return fig


def plot_zmp_time(runs: Sequence[Any] | Any, labels: Sequence[str] | None = None,
                  ax: Any = None) -> Any:
    """The ZMP's distance outside the support polygon over time, ``max_i e_i^T p - d_i``
    (mm; <= 0 inside, the margin dashed), per run."""
    from matplotlib.figure import Figure

    runs = list(runs) if isinstance(runs, (list, tuple)) else [runs]
    fig = ax.figure if ax is not None else Figure(figsize=(6, 3.2), layout="constrained")
    ax = ax if ax is not None else fig.add_subplot(111)
    for k, r in enumerate(runs):
        E, d = polygon_edges(r.support_polygon)
        out = (r.zmp @ E.T - d).max(axis=1) * 1e3
        ax.plot(r.t[:len(out)], out, lw=1.2, label=labels[k] if labels else r.law)
    ax.axhline(0.0, color="k", lw=1.2, label="support boundary")
    ax.axhline(-runs[0].margin * 1e3, color="k", ls="--", lw=0.8, label="margin")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("ZMP outside the polygon (mm)")
    ax.legend(fontsize=7)
    names = ", ".join(edge_names(runs[0].support_polygon))
    ax.set_title(f"ZMP to the nearest edge ({names})", fontsize=9)
    return fig


def plot_snapshots_3d(res: Any, times: Sequence[float], views: Sequence[tuple[float, float]] = ((15, -60),
                      (0, 0)), fig: Any = None) -> Any:
    """Stick-figure snapshots at ``times`` (s) from each ``(elevation, azimuth)``
    view (deg), one 3-D axes per view; the support polygon on the ground and the
    ZMP as a red dot."""
    import matplotlib
    import mpl_toolkits.mplot3d  # noqa: F401 - registers the 3-D projection
    from matplotlib.figure import Figure

    fig = fig if fig is not None else Figure(figsize=(4.5 * len(views), 5))
    idx_ok = np.nonzero(np.isfinite(res.points[:, 0, 0]))[0]
    S = _closed(res.support_polygon)
    cmap = matplotlib.colormaps["viridis"]
    for v, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), v + 1, projection="3d")
        ax.plot(S[:, 0], S[:, 1], np.zeros(len(S)), "k-", lw=1.5)
        for j, t in enumerate(times):
            i = idx_ok[np.argmin(np.abs(res.t[idx_ok] - t))]
            P = res.points[i]
            c = cmap(j / max(1, len(times) - 1))
            for a, b in res.segments:
                ax.plot([P[0, a], P[0, b]], [P[1, a], P[1, b]], [P[2, a], P[2, b]], color=c, lw=1.2)
            if i < len(res.zmp):
                ax.scatter([res.zmp[i, 0]], [res.zmp[i, 1]], [0.0], color="r", s=8)
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_xlim(-0.6, 0.6)
        ax.set_ylim(-0.6, 0.6)
        ax.set_zlim(0.0, 1.6)
        ax.set_box_aspect((1, 1, 1.33))
        ax.set_title(f"view elev {elev:g}, azim {azim:g}; t = " + ", ".join(f"{t:g}" for t in times) + " s",
                     fontsize=8)
    fig.suptitle(f"{res.robot}, {res.law}", fontsize=10)
    return fig


def save_spatial_figures(res: Any, out_dir: Any, stem: str | None = None, reference: Any = None) -> dict[str, Any]:
    """Write the top view, the ZMP over time (``reference``, another run, beside it) and the 3-D
    snapshots of one run as ``<stem>_zmp_top.png``, ``<stem>_zmp_time.png``,
    ``<stem>_snapshots.png`` (110 dpi, atomic; ``stem`` default the run's); returns figure
    name -> path."""
    from pathlib import Path

    from zmpguard.runtime.files import write_pngs

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = stem or res.stem
    runs = [res] if reference is None else [res, reference]
    figs = {"zmp_top": plot_zmp_top(runs), "zmp_time": plot_zmp_time(runs),
            "snapshots": plot_snapshots_3d(res, list(SNAPSHOT_TIMES))}
    return write_pngs(figs, out, stem, 110, tight=True)


def plot_push_sweep(sweeps: "dict[str, Sequence[dict]]", axes: Any = None, title: str = "") -> Any:
    """Push sweeps (label -> the records of
    :func:`~zmpguard.runtime.studies.spatial_limits.spatial_push_sweep`) against the magnitude
    (N s): the highest sole corner above the floor (mm; rolled past 0.5 mm, dashed) and the final
    posture error (rad, log; recovered below 0.01 rad, dashed); a filled marker is recovered, an
    open one not (tipped or fallen runs sit at the axes' top). ``axes``: two axes to draw on."""
    from matplotlib.figure import Figure

    from zmpguard.runtime.contact.validate_spatial import LIFT_TOL
    from zmpguard.runtime.running.simulate import RECOVERY_TOL

    if axes is None:
        fig = Figure(figsize=(7.0, 5.0), layout="constrained")
        axes = fig.subplots(2, 1, sharex=True)
    fig = axes[0].figure
    for k, (label, recs) in enumerate(sweeps.items()):
        m = np.array([r["magnitude"] for r in recs], float)
        lift = np.array([np.nan if r.get("max_lift_mm") is None else min(max(r["max_lift_mm"], 0.01), 20.0) for r in recs])
        err = np.array([min(float(r["final_posture_error"]), 1.0) for r in recs])
        ok = np.array([bool(r["recovered"]) for r in recs])
        c = f"C{k}"
        for ax, y in ((axes[0], lift), (axes[1], err)):
            ax.plot(m, y, color=c, lw=1.0, label=label)
            ax.plot(m[ok], y[ok], "o", color=c, ms=4)
            ax.plot(m[~ok], y[~ok], "o", mfc="none", color=c, ms=4)
    axes[0].axhline(LIFT_TOL * 1e3, color="0.4", ls="--", lw=0.8)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("sole corner above floor, max (mm)")
    axes[1].axhline(RECOVERY_TOL, color="0.4", ls="--", lw=0.8)
    axes[1].set_yscale("log")
    axes[1].set_ylabel("final posture error (rad)")
    axes[1].set_xlabel("push magnitude (N s)")
    axes[0].legend(fontsize=7, loc="upper left")
    if title:
        axes[0].set_title(title, fontsize=9)
    return fig
