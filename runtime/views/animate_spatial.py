"""3-D runs animated: the robot from the side and from the front, and the sole from above.

One row per run (the first on top), three views side by side, all in the sole frame
(x forward, y to the robot's left, z up, m; the ground is z = 0):

* **side**, seen from the robot's right (x to the right, z up), and **front**, seen from in
  front of the robot (its left, +y, to the right, z up): the robot's links as a stick figure
  projected onto that plane (the build's segments between its named points and joints, from
  the points the run stored: the build's compiled ``points(q)``, evaluated through the runtime
  every 10 ms), the joints as dots, the support polygon's extent on the ground (green), the
  ZMP on the ground (a triangle, red while the controller holds it on an edge), the capture
  point on the ground (a star), on MuJoCo the measured centre of pressure (a diamond), and an
  arrow at the point of each push for :data:`~zmpguard.runtime.views.animate.PUSH_SHOWN_S`
  after it (in the views it is not edge-on to);
* **from above**: the support polygon, the polygon shrunk by the margin (dashed), the ZMP's
  path so far and the ZMP, the capture point and the measured CoP.

A run is greyed from the moment its real foot would tip
(:func:`~zmpguard.runtime.views.polygon_run.polygon_tip`: the ZMP left the real polygon, or on
MuJoCo the sole rolled about an edge). A MuJoCo run stores its points in the world frame and
its ZMP, CoP and polygon in the sole frame; they are drawn together in the sole's frame at the
start (the world), which is the sole's frame as long as it is flat, i.e. until the grey.

A run without stored points (a :class:`~zmpguard.runtime.views.polygon_run.PolygonRun`, an
older or partial file) has only the view from above; runs are drawn with the side and front
views when every one of them has points.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import offset_copy

from zmpguard.runtime.views.animate import (ARROW_HEIGHTS, COLOURS, PUSH_SHOWN_S, even_px, interpolated_points,
                                            place_push_arrow, push_arrow)
from zmpguard.runtime.views.polygon_run import polygon_tip

__all__ = ["has_body", "spatial_figure", "VIEWS"]

_ROBOT, _GREY, _ZMP_NOMINAL, _ZMP_ACTIVE, _SUPPORT, _COP, _CAPTURE, _PUSH = (
    COLOURS[k] for k in ("robot", "grey", "zmp", "zmp_held", "support", "cop", "capture", "push"))

#: the two projections of the robot: name -> (the axes' horizontal and vertical coordinates
#: (0 x, 1 y, 2 z), title)
VIEWS = {"side": ((0, 2), "from the right, x \u2192"),
         "front": ((1, 2), "from the front, y \u2192")}

#: space (px) above the rows (the title) and below them (the legend), between two views, and left
#: of the view from above (its tick labels and y label)
_TOP_PX, _BOTTOM_PX, _GAP_PX, _TICKS_PX = 26, 24, 12, 62


def has_body(res: Any) -> bool:
    """Whether 3-D run ``res`` stored its body points (and segments to draw them)."""
    P = np.asarray(getattr(res, "points", np.zeros((0, 3, 0))))
    return bool(getattr(res, "segments", None)) and P.ndim == 3 and P.shape[1] == 3 and P.shape[2] > 0 \
        and bool(np.all(np.isfinite(P.reshape(len(P), -1)), axis=1).any())


def _title(res: Any) -> str:
    law = str(getattr(res, "law", "") or "")
    title = ("without invariance control" if law == "off" else f"with invariance control ({law})"
             if law else "3-D run")
    return f"MuJoCo, {title}" if getattr(res, "engine", "") == "mujoco" else title


def _dt(res: Any) -> float:
    t = np.asarray(res.t, float)
    return float(t[1] - t[0]) if len(t) > 1 else 1.0


def _per_frame(res: Any, times: np.ndarray) -> dict[str, np.ndarray]:
    """The run's state at the frames' samples, computed once: the step ``k``, the ZMP, whether an
    edge was held since the previous frame, the capture point and the measured CoP (NaN where
    the run has none)."""
    t = np.asarray(res.t, float)
    dt = _dt(res)
    z = np.asarray(res.zmp, float)
    n = len(z)
    k = np.clip(np.floor(times / dt + 1e-9).astype(int), 0, max(n - 1, 0))
    ea = getattr(res, "edges_active", None)
    held = (np.asarray(ea).reshape(n, -1).any(axis=1) if ea is not None and len(ea) == n else np.zeros(n, bool))
    cum = np.r_[0, np.cumsum(held)]
    k_prev = np.minimum(np.r_[k[:1], k[:-1] + 1], k)  # (slow motion: several frames per step)

    def at(name: str) -> np.ndarray:
        a = np.asarray(getattr(res, name, np.zeros((0, 2))), float)
        return a[np.minimum(k, len(a) - 1)] if a.ndim == 2 and len(a) == n and n else np.full((len(times), 2), np.nan)

    return {"k": k, "zmp": z[k] if n else np.full((len(times), 2), np.nan), "has_mode": ea is not None and len(ea) == n,
            "active": (cum[np.minimum(k + 1, n)] - cum[np.minimum(k_prev, n)]) > 0, "held": held[k],
            "xi": at("xi"), "cop": at("cop"), "ended": times > t[-1] + 1e-9}


class TopPanel:
    """One 3-D run seen from above (sole frame x forward, y to the left, m): the
    support polygon, the ZMP's path and the ZMP marker, the capture point and the measured CoP."""

    def __init__(self, fig: Figure, rect: Sequence[float], res: Any, times: np.ndarray, title: str,
                 lim: tuple[tuple[float, float], tuple[float, float]], state: dict[str, np.ndarray] | None = None,
                 labels: bool = True) -> None:
        self.res = res
        self.ax = ax = fig.add_axes(rect)
        ax.set_xlim(*lim[0])
        ax.set_ylim(*lim[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(title, fontsize=9 if labels else 8)
        ax.set_xlabel("x forward [m]", fontsize=7)
        ax.set_ylabel("y left [m]", fontsize=7, labelpad=1)
        ax.tick_params(labelsize=6)
        V = np.asarray(res.support_polygon, float)
        closed = np.vstack([V, V[:1]])
        ax.fill(closed[:, 0], closed[:, 1], color="0.93", zorder=0)
        ax.plot(closed[:, 0], closed[:, 1], "-", color=_SUPPORT, lw=2.5, zorder=1)
        adm = getattr(res, "admissible", None)
        if adm is not None and len(adm) >= 3:
            A = np.vstack([adm, adm[:1]])
            ax.plot(A[:, 0], A[:, 1], "--", color="0.45", lw=0.8, zorder=1)
        st = state if state is not None else _per_frame(res, times)
        self.st = st
        t = np.asarray(res.t, float)
        dt = _dt(res)
        z = np.asarray(res.zmp, float)
        self.xy = st["zmp"]
        # the path through every 5 ms of the run up to the frame's step, then the step itself
        self.stride = max(1, int(round(0.005 / dt)))
        self.path = z[::self.stride]
        self.k = st["k"]
        self.active, self.held, self.ended = st["active"], st["held"], st["ended"]
        self.t_end = float(t[-1])
        self.tip = polygon_tip(res)
        self.trace, = ax.plot([], [], "-", color=_ZMP_NOMINAL, lw=1.0, zorder=3, animated=True)
        self.xi, = ax.plot([], [], "*", ms=9, mfc=_CAPTURE, mec="k", mew=0.5, zorder=4, animated=True)
        self.cop, = ax.plot([], [], "D", ms=6, mfc=_COP, mec="k", mew=0.5, zorder=4, animated=True)
        self.zmp, = ax.plot([], [], "o", ms=7, mec="k", mew=0.6, zorder=5, animated=True)
        self.status = ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=8,
                              animated=True)

    def update(self, f: int, t: float) -> list:
        grey = self.tip is not None and t >= self.tip[0]
        m = int(self.k[f]) // self.stride + 1
        path = np.vstack([self.path[:m], self.xy[f:f + 1]])
        self.trace.set_data(path[:, 0], path[:, 1])
        self.trace.set_color(_GREY if grey else _ZMP_NOMINAL)
        self.zmp.set_data(self.xy[f, :1], self.xy[f, 1:])
        self.zmp.set_markerfacecolor(_GREY if grey else (_ZMP_ACTIVE if self.active[f] else _ZMP_NOMINAL))
        arts = [self.trace]
        for art, key, colour in ((self.xi, "xi", _CAPTURE), (self.cop, "cop", _COP)):
            p = self.st[key][f]
            if np.all(np.isfinite(p)):
                art.set_data(p[:1], p[1:])
                art.set_markerfacecolor(_GREY if grey else colour)
                arts.append(art)
        return arts + [self.zmp]

    def status_at(self, f: int, t: float) -> tuple[str, str]:
        grey = self.tip is not None and t >= self.tip[0]
        if self.ended[f]:
            msg = f"run ended at {self.t_end:.2f} s"
        elif grey:
            msg = f"{self.tip[0]:.2f} s: {self.tip[1]}\n(greyed: the foot would tip)"
        elif self.held[f]:
            msg = "corrective: ZMP held on an edge"
        elif self.st["has_mode"]:
            msg = "nominal control"
        else:  # a run that did not record the controller's mode (a MuJoCo run): no claim either way
            msg = ""
        return msg, ("0.45" if grey else ("k" if not self.held[f] else _ZMP_ACTIVE))


class BodyView:
    """One projection of a 3-D run's robot (:data:`VIEWS`) with the polygon's extent, the ZMP,
    the capture point and the CoP on the ground and the push arrows; its frame geometry is
    computed once (``self.segs``: (F, S, 2, 2), the drawn segments' end points, m)."""

    def __init__(self, fig: Figure, rect: Sequence[float], res: Any, pts: np.ndarray, view: str,
                 lim: tuple[tuple[float, float], tuple[float, float]], arrow: float, state: dict[str, np.ndarray],
                 tip: tuple[float, str] | None) -> None:
        (h, v), title = VIEWS[view]
        self.res, self.view, self.h, self.st, self.tip = res, view, h, state, tip
        self.ax = ax = fig.add_axes(rect)
        ax.set_xlim(*lim[0])
        ax.set_ylim(*lim[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_axis_off()
        ax.set_title(title, fontsize=8)
        below = offset_copy(ax.transData, fig=fig, y=-3.5, units="points")
        under = offset_copy(ax.transData, fig=fig, y=-10, units="points")
        ax.axhline(0.0, color="0.35", lw=1.0, zorder=1)
        ax.axhspan(lim[1][0], 0.0, color="0.93", zorder=0)
        V = np.asarray(res.support_polygon, float)
        ax.plot([V[:, h].min(), V[:, h].max()], [0, 0], "-", color=_SUPPORT, lw=4, solid_capstyle="butt", zorder=2,
                transform=below)
        seg = np.asarray(res.segments, dtype=int).reshape(-1, 2)
        P = pts[:, [h, v], :]  # (F, 2, P)
        self.segs = np.stack([P[:, :, seg[:, 0]], P[:, :, seg[:, 1]]], axis=-1).transpose(0, 2, 3, 1)  # F,S,2,2
        jcols = [k for k, nm in enumerate(res.point_names) if str(nm).startswith("joint:")]
        self.jh, self.jv = P[:, 0, jcols], P[:, 1, jcols]
        self.pts = pts
        self.robot = LineCollection(self.segs[0], colors=_ROBOT, linewidths=3.5, capstyle="round",
                                    joinstyle="round", zorder=5, animated=True)
        ax.add_collection(self.robot)
        self.joints, = ax.plot([], [], "o", ms=3.0, mfc="white", mec=_ROBOT, mew=0.9, zorder=6, animated=True)
        self.zmp, = ax.plot([], [], "^", ms=8, mec="k", mew=0.6, zorder=8, animated=True)
        self.xi, = ax.plot([], [], "*", ms=9, mfc=_CAPTURE, mec="k", mew=0.5, zorder=7, animated=True)
        self.cop, = ax.plot([], [], "D", ms=6, mfc=_COP, mec="k", mew=0.5, zorder=8, animated=True, transform=under)
        self.arrow = arrow
        self.arrows = []
        for p in getattr(res, "pushes", ()) or ():
            d = np.asarray(p.impulse, float)
            if str(p.point) not in list(res.point_names) or np.hypot(d[h], d[v]) < 0.2 * np.linalg.norm(d):
                continue  # edge-on in this view
            self.arrows.append((p, *push_arrow(ax, float(np.linalg.norm(d)), fontsize=7, size=12, lw=1.8)))

    def update(self, f: int, t: float) -> list:
        grey = self.tip is not None and t >= self.tip[0]
        colour = _GREY if grey else _ROBOT
        self.robot.set_segments(self.segs[f])
        self.robot.set_color(colour)
        self.joints.set_data(self.jh[f], self.jv[f])
        self.joints.set_markeredgecolor(colour)
        arts = [self.robot, self.joints]
        for art, key, face in ((self.xi, "xi", _CAPTURE), (self.cop, "cop", _COP)):
            p = self.st[key][f]
            if np.all(np.isfinite(p)):
                art.set_data([p[self.h]], [0.0])
                art.set_markerfacecolor(_GREY if grey else face)
                arts.append(art)
        self.zmp.set_data([self.st["zmp"][f, self.h]], [0.0])
        self.zmp.set_markerfacecolor(_GREY if grey else (_ZMP_ACTIVE if self.st["active"][f] else _ZMP_NOMINAL))
        arts.append(self.zmp)
        (h, v), _ = VIEWS[self.view]
        for p, a, text in self.arrows:
            if p.t <= t < p.t + PUSH_SHOWN_S:
                P = self.pts[f, :, list(self.res.point_names).index(str(p.point))]
                place_push_arrow(a, text, P[[h, v]], np.asarray(p.impulse, float)[[h, v]], self.arrow,
                                 0.2 * self.arrow)
                arts += [a, text]
        return arts


class SpatialRow:
    """One 3-D run's row: the side and front views of its robot and the view from above (the
    animation's panel: ``ax``, ``status``, ``update``, ``status_at``)."""

    def __init__(self, fig: Figure, top_px: float, row_px: float, W: int, H: int, widths: dict[str, float],
                 res: Any, times: np.ndarray, lims: dict[str, Any], arrow: float) -> None:
        state = _per_frame(res, times)
        pts, _ = interpolated_points(np.asarray(res.points, float), times, _dt(res))  # (F, 3, P)
        tip = polygon_tip(res)
        y0, hgt = (H - top_px - 0.92 * row_px) / H, 0.8 * row_px / H
        x = 10.0
        self.views: dict[str, Any] = {}
        for name in ("side", "front"):
            self.views[name] = BodyView(fig, [x / W, y0, widths[name] / W, hgt], res, pts, name, lims[name], arrow,
                                        state, tip)
            x += widths[name] + _GAP_PX
        x += _TICKS_PX
        top_w = widths["top"] - _TICKS_PX - 10
        self.top = TopPanel(fig, [x / W, y0 + 0.07 * hgt, top_w / W, 0.86 * hgt], res, times,
                            "from above (sole frame)", lims["top"], state=state, labels=False)
        fig.text(10 / W, (H - top_px - 0.02 * row_px) / H, _title(res), ha="left", va="top", fontsize=9,
                 fontweight="bold")
        self.ax, self.status = self.top.ax, self.top.status

    def update(self, f: int, t: float) -> list:
        return [a for v in self.views.values() for a in v.update(f, t)] + self.top.update(f, t)

    def status_at(self, f: int, t: float) -> tuple[str, str]:
        return self.top.status_at(f, t)


def top_limits(runs: Sequence[Any]) -> tuple[tuple[float, float], tuple[float, float]]:
    """A common view from above (m): the polygons with a third of their size around them."""
    V = np.vstack([np.asarray(r.support_polygon, float) for r in runs])
    lo, hi = V.min(axis=0), V.max(axis=0)
    pad = 0.35 * float(np.max(hi - lo))
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


def _body_limits(runs: Sequence[Any]) -> tuple[dict[str, tuple[tuple[float, float], tuple[float, float]]], float]:
    """Common side and front views of all runs (m): the body's reach over the runs and the
    polygons, clipped to a few standing heights around the sole (a diverging run would shrink
    the robot to a dot), with room for the push arrows; and the arrows' length (m)."""
    rows = [np.asarray(r.points, float) for r in runs]
    rows = [P[np.all(np.isfinite(P.reshape(len(P), -1)), axis=1)] for P in rows]
    h0 = max(float(np.max(rows[0][0, 2])), 0.2)  # the standing height
    arrow = ARROW_HEIGHTS * h0
    ztop = min(max(float(P[:, 2].max()) for P in rows), 1.6 * h0) + 0.12 * h0
    out = {}
    for name, ((h, _v), _t) in VIEWS.items():
        vals = np.concatenate([P[:, h].ravel() for P in rows] + [np.asarray(r.support_polygon, float)[:, h]
                                                                 for r in runs])
        lo, hi = max(float(vals.min()), -1.5 * h0), min(float(vals.max()), 1.5 * h0)
        out[name] = ((lo - arrow - 0.05 * h0, hi + arrow + 0.05 * h0), (-0.1 * h0, ztop))
    return out, arrow


def spatial_figure(runs: Sequence[Any], times: np.ndarray, height_px: int, dpi: float
                   ) -> tuple[Figure, list, int, int, list]:
    """The animation's figure of 3-D ``runs`` (see the module docstring): the figure, one panel
    per run, its width and height (px, even) and the legend's handles."""
    body = all(has_body(r) for r in runs)
    if not body:
        return (*_top_only(runs, times, even_px(height_px), dpi), )
    lims, arrow = _body_limits(runs)
    lims["top"] = top_limits(runs)
    row_px = float(height_px - _TOP_PX - _BOTTOM_PX)
    H = even_px(_TOP_PX + _BOTTOM_PX + len(runs) * row_px)
    panel_h = 0.8 * row_px
    widths = {}
    for name in ("side", "front"):  # equal aspect: a narrow view shows more ground on both sides
        (a, b), (c, d) = lims[name]
        w = panel_h * (b - a) / (d - c)
        w_min = max(0.42 * panel_h, 130.0)
        if w < w_min:
            grow = (w_min / panel_h * (d - c) - (b - a)) / 2
            lims[name] = ((a - grow, b + grow), (c, d))
            w = w_min
        widths[name] = w
    (a, b), (c, d) = lims["top"]
    widths["top"] = _TICKS_PX + 0.86 * panel_h * (b - a) / (d - c) + 10
    W = even_px(10 + widths["side"] + _GAP_PX + widths["front"] + _GAP_PX + widths["top"])
    fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi, facecolor="white")
    panels = [SpatialRow(fig, _TOP_PX + i * row_px, row_px, W, H, widths, r, times, lims, arrow)
              for i, r in enumerate(runs)]
    legend = [Line2D([], [], color=_ROBOT, lw=3, label="links"),
              Line2D([], [], ls="", marker="^", mfc=_ZMP_NOMINAL, mec="k", label="ZMP"),
              Line2D([], [], ls="", marker="^", mfc=_ZMP_ACTIVE, mec="k", label="ZMP on an edge"),
              Line2D([], [], color=_SUPPORT, lw=3, label="support polygon")]
    if any(np.ndim(getattr(r, "xi", None)) == 2 and len(r.xi) for r in runs):  # a build that logs it
        legend.insert(3, Line2D([], [], ls="", marker="*", ms=9, mfc=_CAPTURE, mec="k", label="capture point"))
    if any(getattr(r, "engine", "") == "mujoco" for r in runs):
        legend.insert(3, Line2D([], [], ls="", marker="D", mfc=_COP, mec="k", label="CoP (measured)"))
    return fig, panels, W, H, legend


def _top_only(runs: Sequence[Any], times: np.ndarray, H: int, dpi: float) -> tuple[Figure, list, int, int, list]:
    """Runs without body points: one view from above per run, side by side."""
    (x0, x1), (y0, y1) = lim = top_limits(runs)
    panel_w = max(H * 0.78 * (x1 - x0) / (y1 - y0), 0.62 * H)
    W = even_px(len(runs) * panel_w + 20)
    fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi, facecolor="white")
    panels = [TopPanel(fig, [(10 + i * panel_w + 0.12 * panel_w) / W, 0.1, 0.84 * panel_w / W, 0.76], r, times,
                       _title(r), lim) for i, r in enumerate(runs)]
    legend = [Line2D([], [], ls="", marker="o", mfc=_ZMP_NOMINAL, mec="k", label="ZMP"),
              Line2D([], [], ls="", marker="o", mfc=_ZMP_ACTIVE, mec="k", label="ZMP on an edge"),
              Line2D([], [], color=_ZMP_NOMINAL, lw=1, label="ZMP path"),
              Line2D([], [], color=_SUPPORT, lw=2.5, label="support polygon")]
    return fig, panels, W, H, legend
