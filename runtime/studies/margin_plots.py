"""Figures of the balance studies: polar margin maps and Monte-Carlo recovery curves.

Every function returns a matplotlib ``Figure``, draws on ``ax=`` when given, and
never shows a window or picks a backend. Polar angles follow the study's
convention: the direction the impulse points, from +x (forward, right) toward +z
(up), so a push from the front (pointing backward) sits at 180 deg (left).
"""

from __future__ import annotations

import textwrap
from typing import Any, Sequence

import numpy as np

__all__ = ["polar_margins", "margins_figure", "recovery_curve", "pushes_scatter", "montecarlo_figure", "save_figure"]

_STYLE = {"weighted": "C0", "nearest": "C2", "min-norm": "C3", "off": "0.45"}


def _figure(ax: Any, polar: bool = False, size: tuple[float, float] = (5.0, 5.0)) -> tuple[Any, Any]:
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot(projection="polar" if polar else None)


def polar_margins(mmap: Any, point: str, time: float | None = None, laws: Sequence[str] | None = None,
                  ax: Any = None) -> Any:
    """The recoverable region of one point: per law, the closed curve of the largest
    recoverable impulse (N s, radius) against the push direction (angle)."""
    fig, ax = _figure(ax, polar=True)
    t = mmap.times[0] if time is None else time
    for law in laws or mmap.laws:
        d, v = mmap.curve(point, t, law)
        if d.size == 0 or np.all(np.isnan(v)):
            continue
        th = np.radians(np.r_[d, d[:1]])
        r = np.r_[v, v[:1]]
        color = _STYLE.get(law, None)
        ax.plot(th, r, "-o", ms=3, color=color, label=law)
        ax.fill(th, np.nan_to_num(r), color=color, alpha=0.08)
    ax.set_title(f"{point}, t = {t:g} s", fontsize=10, pad=16)  # clear of the 90 deg label
    ax.set_rlabel_position(90)
    # below the 270 deg label; constrained layout makes room for it inside the figure
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, frameon=False, ncol=4)
    return fig


def margins_figure(mmap: Any, time: float | None = None) -> Any:
    """One polar panel per point of the study (:func:`polar_margins`), at one push time."""
    from matplotlib.figure import Figure

    n = len(mmap.points)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig = Figure(figsize=(4.2 * cols, 4.4 * rows), layout="constrained")
    axes = [fig.add_subplot(rows, cols, k + 1, projection="polar") for k in range(n)]
    for ax, p in zip(axes, mmap.points):
        polar_margins(mmap, p, time, ax=ax)
    _one_legend(fig, axes)
    title = (f"{mmap.robot} / {mmap.scenario}: largest recoverable impulse (N s, +-{mmap.tol:g}) by the "
             "direction it points (180 deg: a push from the front)")
    fig.suptitle(textwrap.fill(title, width=46 * cols), fontsize=11)  # wrapped to the panels' width
    return fig


def recovery_curve(mc: Any, ax: Any = None) -> Any:
    """Recovery probability against impulse magnitude, binned, with Wilson intervals, per law."""
    fig, ax = _figure(ax, size=(6.0, 4.0))
    for law in mc.laws:
        rows = mc.curve(law)
        if not rows:
            continue
        mid = np.array([0.5 * (r["lo"] + r["hi"]) for r in rows])
        p = np.array([np.nan if r["n"] == 0 else r["rate"] for r in rows])
        lo = np.array([r["ci"][0] for r in rows])
        hi = np.array([r["ci"][1] for r in rows])
        # a law's runs with the backup step (montecarlo --backup: "<law>+step"): its own colour, dashed
        step = law.endswith("+step")
        color = "C1" if step else _STYLE.get(law, None)
        ax.plot(mid, p, "--s" if step else "-o", ms=3, color=color, label=law)
        ax.fill_between(mid, lo, hi, color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel("impulse (N s)")
    ax.set_ylabel("recovered fraction")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{mc.robot}: {mc.samples} pushes, 95 % Wilson intervals", fontsize=10)
    return fig


def pushes_scatter(mc: Any, law: str | None = None, ax: Any = None) -> Any:
    """Every sampled push of one law on a polar plot (direction, impulse), recovered or not."""
    fig, ax = _figure(ax, polar=True)
    law = law or mc.laws[0]
    rec = [r for r in mc.records if r["law"] == law]
    th = np.radians([r["direction_deg"] for r in rec])
    m = np.array([r["impulse"] for r in rec])
    ok = np.array([r["recovered"] for r in rec], dtype=bool)
    ax.scatter(th[~ok], m[~ok], s=4, color="C3", alpha=0.4, label="not recovered")
    ax.scatter(th[ok], m[ok], s=4, color="C0", alpha=0.6, label="recovered")  # on top: the rarer outcome
    ax.set_title(f"{law}: pushes by direction and impulse (N s)", fontsize=10, pad=16)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, frameon=False, ncol=2)
    return fig


def _one_legend(fig: Any, axes: Sequence[Any]) -> None:
    """The panels share their legend: drop each panel's and put one below them all."""
    handles, labels = axes[0].get_legend_handles_labels() if axes else ([], [])
    for ax in axes:
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9, frameon=False)


def montecarlo_figure(mc: Any) -> Any:
    """The recovery curve next to one scatter per law."""
    from matplotlib.figure import Figure

    n = len(mc.laws)
    fig = Figure(figsize=(6.0 + 4.4 * n, 4.4), layout="constrained")
    recovery_curve(mc, ax=fig.add_subplot(1, n + 1, 1))
    for k, law in enumerate(mc.laws):
        pushes_scatter(mc, law, ax=fig.add_subplot(1, n + 1, k + 2, projection="polar"))
    return fig


def save_figure(fig: Any, path: Any, dpi: int = 130) -> Any:
    """Write ``fig`` as PNG to ``path`` atomically; returns the path."""
    from pathlib import Path

    from zmpguard.runtime.files import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: fig.savefig(f, dpi=dpi, format="png"), binary=True)
    return path
