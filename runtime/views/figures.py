"""Small helpers every figure module shares (matplotlib, no pyplot, no backend choice).

Plot functions take an optional ``ax`` (or ``fig`` when they draw several panels)
and return the :class:`~matplotlib.figure.Figure` they drew on. Without one they
make a new ``Figure`` that is not registered with pyplot: nothing is shown, no
global state changes, and the backend stays whatever the user chose (inline in
Jupyter, Agg in scripts via ``MPLBACKEND``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["figure_and_axes", "root_figure", "direction_arrows", "clip_axis"]


def figure_and_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    """``(ax.figure, ax)``, or a new constrained-layout figure with one axes."""
    if ax is not None:
        return root_figure(ax), ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def root_figure(ax: Axes) -> Figure:
    """The top-level figure of ``ax`` (also when ``ax`` sits in a sub-figure)."""
    fig = ax.figure
    while not isinstance(fig, Figure) and getattr(fig, "figure", None) is not None and fig.figure is not fig:
        fig = fig.figure
    return fig  # type: ignore[return-value]


def direction_arrows(ax: Axes, x: np.ndarray, y: np.ndarray, color: Any = "k", at: float = 0.5,
                     size: float = 9.0, gid: str | None = None) -> None:
    """An arrowhead on the curve ``(x, y)`` at fraction ``at`` of its length, pointing
    the way the curve runs (index order = time), so a phase portrait shows its flow."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = np.asarray(x)[ok], np.asarray(y)[ok]
    if x.size < 3:
        return
    seg = np.hypot(np.diff(x), np.diff(y))
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] <= 0:
        return
    i = int(np.clip(np.searchsorted(s, at * s[-1]), 1, x.size - 2))
    ann = ax.annotate("", xy=(x[i + 1], y[i + 1]), xytext=(x[i - 1], y[i - 1]),
                      arrowprops=dict(arrowstyle="-|>", color=color, lw=0.0, mutation_scale=size),
                      annotation_clip=True)
    if gid:
        ann.set_gid(gid)


def clip_axis(ax: Axes, lo: float, hi: float, series: list[tuple[np.ndarray, np.ndarray, str]],
              unit: str = "m") -> bool:
    """Limit the y axis to ``[lo, hi]`` when a series leaves it (a diverging run
    would otherwise autoscale the axis to its blow-up), mark where each series is
    clipped with triangles at the edge and say so in a note. Returns True if clipped."""
    clipped = []
    for t, y, label in series:
        y = np.asarray(y, float)
        out_hi, out_lo = y > hi, y < lo
        if out_hi.any() or out_lo.any():
            finite = y[np.isfinite(y)]
            ext = float(finite[np.argmax(np.abs(finite))]) if finite.size else float("nan")
            clipped.append(f"{label} reaches {ext:.3g} {unit}")
            for mask, edge, marker in ((out_hi, hi, "^"), (out_lo, lo, "v")):
                if mask.any():
                    k = np.flatnonzero(mask)
                    step = max(1, k.size // 40)
                    ax.plot(np.asarray(t)[k[::step]], np.full(k[::step].size, edge), marker, color="tab:red",
                            ms=3, clip_on=False, zorder=4, gid="clipped")
    if not clipped:
        return False
    ax.set_ylim(lo, hi)
    ax.text(0.01, 0.98, "axis clipped: " + "; ".join(clipped), transform=ax.transAxes, ha="left", va="top",
            fontsize=7, color="tab:red", gid="clip_note")
    return True
