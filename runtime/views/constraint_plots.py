"""Which conditions of the invariance controller were active when (matplotlib).

:func:`plot_active` draws one band per condition kind (``params.KINDS``: ZMP,
contact, friction, joint position, joint speed, motor torque, motor input): the
steps where the kind was active in the controller's QP are filled, the steps whose
conditions conflicted (a lower priority was relaxed) are marked in red on a band
of their own. It accepts ``ax=`` and returns the figure; it never picks a backend.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from zmpguard.runtime.params import KINDS

__all__ = ["plot_active", "LABELS"]

#: band labels of the condition kinds
LABELS = {"zmp": "ZMP", "contact": "contact f_z", "friction": "friction", "position": "joint position",
          "velocity": "joint speed", "torque": "motor torque", "input": "motor input", "zmp_moment": "ZMP moment"}


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of a boolean vector."""
    m = np.r_[False, mask.astype(bool), False]
    d = np.flatnonzero(np.diff(m.astype(int)))
    return list(zip(d[::2], d[1::2]))


def plot_active(res: Any, ax: Any = None) -> Any:
    """Bands of the active condition kinds against time (s) for one run.

    ``res`` is a :class:`~zmpguard.runtime.simulate.SimulationResult`; ``ax`` an
    axes to draw into (default: a new figure). Returns the figure."""
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(8, 3.2), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    t = np.asarray(res.t[:-1])
    dt = float(res.scenario.dt)
    act = np.asarray(res.active)
    if act.shape[0] != t.size:
        act = np.zeros((t.size, len(KINDS)))
    rows = list(KINDS) + ["infeasible"]
    for i, kind in enumerate(rows):
        y = len(rows) - 1 - i
        mask = (np.asarray(res.infeasible) > 0) if kind == "infeasible" else act[:, i] > 0.5
        if kind == "infeasible" and mask.size != t.size:
            mask = np.zeros(t.size, bool)
        color = "tab:red" if kind == "infeasible" else f"C{i}"
        spans = [(t[a], (b - a) * dt) for a, b in _runs(mask)]
        if spans:
            ax.broken_barh(spans, (y - 0.35, 0.7), facecolors=color)
        frac = float(np.mean(mask)) if mask.size else 0.0
        ax.text(1.005, (y + 0.5) / len(rows), f"{100 * frac:.1f} %", transform=ax.transAxes, va="center",
                fontsize=8)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([("conflict (relaxed)" if k == "infeasible" else LABELS[k]) for k in reversed(rows)])
    ax.set_ylim(-0.6, len(rows) - 0.4)
    if t.size:
        ax.set_xlim(t[0], t[-1] + dt)
    for p in res.scenario.pushes:
        ax.axvline(p.t, color="tab:red", lw=0.8, ls=":", alpha=0.7)
    ax.set_xlabel("time [s]")
    ax.set_title(f"{res.scenario.name}: active conditions (pushes dotted)")
    return fig
