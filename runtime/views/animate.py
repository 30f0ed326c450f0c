"""Animated runs: the robot moving, one panel per run, as a GIF (Pillow) or MP4 (ffmpeg).

Each panel shows the robot as a capsule stick figure (the build's segments
between its named points and joints), the stance foot's real support
``[heel, toe]`` on the ground, the ZMP as a marker on the ground (red while the
controller holds it at a bound, i.e. ``mode != 0``), the CoM and its ground
projection, an arrow at the point of each push for a short while after it, and
a status line. A run whose real foot would tip or lift (see
:func:`~zmpguard.runtime.runinfo.not_physical_from`) is drawn grey from that
moment, since the welded-foot model no longer describes a robot there.

A MuJoCo run (``zmpguard validate``, see :mod:`~zmpguard.runtime.mujoco_result`)
has a free foot: its sole is drawn where it really lies (it may rock or lift),
the measured centre of pressure is a diamond on the sole and the controller's ZMP
the triangle beside it, both in the sole's frame carried to the world by the foot
pose. It is greyed, sole included, from the moment its validate verdict says the
foot tipped (``tipped_at``, judged on the real contact).

A 3-D run (``zmp`` of shape (N, 2): x, y in the sole frame, and a
``support_polygon`` of shape (V, 2); see :mod:`~zmpguard.runtime.polygon_run`) is
drawn in one row of three views (:mod:`~zmpguard.runtime.views.animate_spatial`): the
robot from the side and from the front, with the support polygon, the ZMP, the capture
point and the measured CoP on the ground, and the sole from above with the ZMP's path;
greyed from the moment the real foot would tip
(:func:`~zmpguard.runtime.polygon_run.polygon_tip`).

Frames are sampled at ``t_k = k * speed / fps`` seconds of simulated time
(``speed`` < 1 is slow motion). Points are stored at about 100 Hz; a frame
between two stored samples interpolates them linearly (a drawing aid only: at
10 ms the links stretch by far less than a pixel).

Drawing uses one static background and artist updates (blitting on the Agg
canvas); nothing is re-plotted per frame. GIF frames share one palette so
Pillow stores only the changed rectangle of each frame.
"""

from __future__ import annotations

import io
import logging
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import IO, Any, Callable, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch
from matplotlib.transforms import offset_copy

from zmpguard.runtime.contact.mujoco_result import foot_to_world
from zmpguard.runtime.errors import AnimationError
from zmpguard.runtime.files import atomic_write
from zmpguard.runtime.running.simulate import SimulationResult
from zmpguard.runtime.views.polygon_run import is_top_view
from zmpguard.runtime.views.runinfo import NotPhysical, is_mujoco, not_physical_from, real_support

__all__ = ["Animation", "animate", "compose", "frame_times", "interpolated_points", "even_px", "push_arrow",
           "place_push_arrow", "FORMATS", "PUSH_SHOWN_S",
           "COLOURS", "ARROW_HEIGHTS"]

log = logging.getLogger(__name__)

#: output formats by file suffix
FORMATS = {".gif": "gif", ".mp4": "mp4"}
#: how long (s of simulated time) a push arrow stays on screen after the push
PUSH_SHOWN_S = 0.25
#: push arrow length, in standing heights of the robot
ARROW_HEIGHTS = _ARROW = 0.18

_ROBOT = "#1f3b5c"
_GREY = "#b4b4b4"
_ZMP_NOMINAL = "#1f77b4"
_ZMP_ACTIVE = "#d62728"
_COM = "#e08a00"
_PUSH = "#d62728"
_SUPPORT = "#2a8f3c"
_COP = "#8e24aa"
_CAPTURE = "#00897b"
#: the animation's colours by what they show (the GIF palette keeps each exact)
COLOURS = MappingProxyType({"robot": _ROBOT, "grey": _GREY, "zmp": _ZMP_NOMINAL, "zmp_held": _ZMP_ACTIVE, "com": _COM,
                            "push": _PUSH, "support": _SUPPORT, "cop": _COP, "capture": _CAPTURE})


@dataclass(frozen=True)
class Animation:
    """What :func:`animate` wrote: ``path`` (None when written to a stream), the
    format, the number of frames, the frame rate (1/s), the pixel size, the
    file size (bytes), and the wall and CPU time it took (s; on a shared machine
    the wall time also counts the waits for a CPU)."""

    path: Path | None
    format: str
    frames: int
    fps: float
    size: tuple[int, int]
    bytes: int
    seconds: float
    cpu_seconds: float = 0.0


#: the highest frame rate (1/s) of a video: no display shows more
MAX_FPS = 240.0
#: the most frames of one video: a GIF holds every frame in memory (about 0.5 MB each at
#: the default size) and each takes about 20 ms to draw, so 10,000 frames are about 5 GB
#: and 3 minutes; a 6 s run at half speed and 30 fps is 360
MAX_FRAMES = 10_000


def frame_times(duration: float, fps: float, speed: float) -> np.ndarray:
    """Simulated times (s) of the frames: ``k * speed / fps`` up to ``duration``; at most
    :data:`MAX_FRAMES` of them, refused up front (one line) from the count they imply."""
    if not (isinstance(fps, (int, float)) and 0 < fps <= MAX_FPS):
        raise AnimationError(f"--fps must be in (0, {MAX_FPS:g}] frames per second, found {fps!r}",
                             fix="give e.g. --fps 30")
    if not (isinstance(speed, (int, float)) and 1e-3 <= speed <= 1e3):
        raise AnimationError(f"--speed must be in [0.001, 1000] simulated seconds per video second, found {speed!r}",
                             fix="give e.g. --speed 0.5 (slow motion) or 1")
    step = speed / fps
    frames = duration / step + 1
    if not frames <= MAX_FRAMES:
        raise AnimationError(f"{duration:g} s of run at --speed {speed:g} and --fps {fps:g} make {frames:.3g} frames; "
                             f"at most {MAX_FRAMES:,} (about 0.5 MB and 20 ms each)",
                             fix=f"raise --speed or lower --fps (--fps {max(1.0, (MAX_FRAMES - 1) * speed / duration):.3g} "
                                 "or less at this speed)")
    n = int(np.floor(duration / step + 1e-9)) + 1
    return np.arange(n) * step


def interpolated_points(points: np.ndarray, times: np.ndarray, dt: float
                        ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The stored points ``(N + 1, A, P)`` (NaN rows between the evaluated ones) at ``times``
    (s; sample ``k`` is at ``k dt``), linearly between the two evaluated rows around each time
    and held at the first and last; returns ``(F, A, P)`` and ``(i0, i1, w)``, the rows and
    the weight of ``i1`` (to interpolate other per-sample arrays the same way)."""
    stored = np.flatnonzero(np.all(np.isfinite(points.reshape(len(points), -1)), axis=1))
    s = np.clip(times / dt, stored[0], stored[-1])
    j = np.clip(np.searchsorted(stored, s, side="right") - 1, 0, len(stored) - 1)
    j1 = np.minimum(j + 1, len(stored) - 1)
    i0, i1 = stored[j], stored[j1]
    w = np.where(i1 > i0, (s - i0) / np.maximum(i1 - i0, 1), 0.0)
    return points[i0] * (1 - w)[:, None, None] + points[i1] * w[:, None, None], (i0, i1, w)


def push_arrow(ax: Any, magnitude: float, fontsize: float = 8.0, size: float = 14.0,
               lw: float = 2.0) -> tuple[FancyArrowPatch, Any]:
    """A push's animated arrow and its label (``magnitude`` in N s) on ``ax``, both hidden until
    :func:`place_push_arrow` puts them at a frame."""
    arrow = FancyArrowPatch((0, 0), (0, 0), arrowstyle="-|>", mutation_scale=size, color=_PUSH, lw=lw, zorder=9,
                            animated=True)
    ax.add_patch(arrow)
    text = ax.text(0, 0, f"{magnitude:.3g} N s", color=_PUSH, fontsize=fontsize, ha="center", va="bottom", zorder=9,
                   animated=True)
    return arrow, text


def place_push_arrow(arrow: FancyArrowPatch, text: Any, tip: np.ndarray, direction: np.ndarray, length: float,
                     lift: float) -> None:
    """Point ``arrow`` at ``tip`` (the push's point, data units) along ``direction`` (the impulse,
    in the view's two coordinates), ``length`` long, its label ``lift`` above the tail."""
    d = np.asarray(direction, float)[:2]
    d = d / max(float(np.linalg.norm(d)), 1e-12) * length
    arrow.set_positions((tip[0] - d[0], tip[1] - d[1]), (tip[0], tip[1]))
    text.set_position((tip[0] - d[0], tip[1] - d[1] + lift))


def _label(res: SimulationResult) -> str:
    law = res.scenario.controller.law
    text = f"with invariance control ({law})" if law != "off" else "without invariance control"
    return text + (", MuJoCo" if is_mujoco(res) else "") + (", backup step" if _is_step(res) else "")


def _is_step(res: Any) -> bool:
    """Whether ``res`` is a run with the stepping backup (:class:`~zmpguard.runtime.running.backup.BackupResult`)."""
    return hasattr(res, "cop_sw") and hasattr(res, "fz_sw")


class _Panel:
    """One run's axes and the artists that change per frame."""

    def __init__(self, fig: Figure, rect: Sequence[float], res: SimulationResult, times: np.ndarray,
                 xlim: tuple[float, float], zlim: tuple[float, float], title: str, arrow: float) -> None:
        self.res = res
        self.free_foot = is_mujoco(res) and len(getattr(res, "foot", ())) > 0
        self.ax = ax = fig.add_axes(rect)
        ax.set_xlim(*xlim)
        ax.set_ylim(*zlim)
        ax.set_aspect("equal", adjustable="box")
        ax.set_axis_off()
        ax.set_title(title, fontsize=9)
        # the support is drawn just under the ground line and the foot (which would hide it), the
        # measured CoP under the support (so the ZMP triangle above stays visible beside it)
        below = offset_copy(ax.transData, fig=fig, y=-3.5, units="points")
        under = offset_copy(ax.transData, fig=fig, y=-10, units="points")
        self._frames(times)
        # static: ground, support, bounds
        ax.axhline(0.0, color="0.35", lw=1.0, zorder=1)
        ax.axhspan(zlim[0], 0.0, color="0.93", zorder=0)
        sup = real_support(res)
        self.sole = None
        if sup is not None and self.free_foot:
            # the sole moves with the foot: only the names stay, where the foot started
            hx, _ = foot_to_world(res.foot[0], np.asarray(sup))
            for x, name, ha in ((hx[0] - 0.015, "heel", "right"), (hx[1] + 0.015, "toe", "left")):
                ax.text(x, -0.035, name, ha=ha, va="top", fontsize=8, color=_SUPPORT)
            self.sole, = ax.plot([], [], "-", color=_SUPPORT, lw=4, solid_capstyle="butt", zorder=2, animated=True,
                                 transform=below)
        elif sup is not None:
            ax.plot(sup, [0, 0], "-", color=_SUPPORT, lw=4, solid_capstyle="butt", zorder=2, transform=below)
            for x, name, ha in ((sup[0], "heel", "right"), (sup[1], "toe", "left")):
                ax.text(x, -0.035, name, ha=ha, va="top", fontsize=8, color=_SUPPORT)
        y_l, y_u = res.scenario.bounds
        if sup is None or not np.allclose((y_l, y_u), sup):
            ax.plot([y_l, y_u], [0, 0], "|", color="k", ms=8, zorder=3)  # controller bounds inside the foot
        # animated artists
        self.robot = LineCollection(self.segs[0], colors=_ROBOT, linewidths=4.5, capstyle="round",
                                    joinstyle="round", zorder=5, animated=True)
        ax.add_collection(self.robot)
        self.joints, = ax.plot([], [], "o", ms=3.5, mfc="white", mec=_ROBOT, mew=1.0, zorder=6, animated=True)
        self.com, = ax.plot([], [], "o", ms=6, mfc=_COM, mec="k", mew=0.6, zorder=7, animated=True)
        self.com_line, = ax.plot([], [], ":", color=_COM, lw=1.0, zorder=4, animated=True)
        self.com_ground, = ax.plot([], [], "x", color=_COM, ms=7, mew=1.6, zorder=7, animated=True)
        self.zmp, = ax.plot([], [], "^", ms=9, mec="k", mew=0.6, zorder=8, animated=True)
        self.cop, = ax.plot([], [], "D", ms=7, mfc=_COP, mec="k", mew=0.6, zorder=8, animated=True, transform=under)
        self.status = ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=8,
                              animated=True)
        self.arrows = []
        self.arrow = arrow
        for p in res.scenario.pushes:
            self.arrows.append((p, *push_arrow(ax, float(np.linalg.norm(p.impulse)))))

    def _frames(self, times: np.ndarray) -> None:
        """Per-frame geometry and controller state, computed once, vectorised."""
        res = self.res
        dt = res.scenario.dt
        pts, (i0, i1, w) = interpolated_points(res.points, times, dt)  # (F, 2, P)
        seg = np.asarray(res.segments, dtype=int).reshape(-1, 2)
        self.segs = np.stack([pts[:, :, seg[:, 0]], pts[:, :, seg[:, 1]]], axis=-1).transpose(0, 2, 3, 1)  # F,S,2,2
        jcols = [k for k, nm in enumerate(res.point_names) if nm.startswith("joint:")]
        self.jx, self.jz = pts[:, 0, jcols], pts[:, 1, jcols]
        self.pts = pts
        if res.com is not None and np.isfinite(res.com).any():
            c = res.com
            self.comxz = c[i0] * (1 - w)[:, None] + c[i1] * w[:, None]
        else:
            self.comxz = None
        n = len(res.zmp)
        k = np.clip(np.floor(times / dt + 1e-9).astype(int), 0, max(n - 1, 0))
        self.zmpx = res.zmp[k] if n else np.full(len(times), np.nan)
        self.zmpz = np.zeros(len(times))
        self.cop_xz = self.sole_xz = None
        if self.free_foot:
            # the sole's frame carried to the world by the foot pose at the frame's sample
            foot = res.foot[np.minimum(k, len(res.foot) - 1)]
            self.zmpx, self.zmpz = foot_to_world(foot, self.zmpx)
            cop = res.cop[k] if n else np.full(len(times), np.nan)
            self.cop_xz = np.stack(foot_to_world(foot, cop), axis=1)  # NaN while the sole is unloaded
            sup = real_support(res)
            if sup is not None:
                self.sole_xz = np.stack(foot_to_world(foot[:, None, :], np.asarray(sup)[None, :]), axis=1)  # F,2,2
        # a bound counts as active in a frame if it was at any step since the previous frame
        active = np.r_[0, np.cumsum(res.mode != 0)] if n else np.zeros(1)
        k_prev = np.minimum(np.r_[k[:1], k[:-1] + 1], k)  # (slow motion: several frames per step)
        self.active = (active[np.minimum(k + 1, n)] - active[np.minimum(k_prev, n)]) > 0
        self.mode = res.mode[k] if n else np.zeros(len(times), int)
        self.ended = times > res.t[-1] + 1e-9
        self.np_ = not_physical_from(res)
        self.t_end = float(res.t[-1])

    def update(self, f: int, t: float) -> list:
        grey = self.np_ is not None and t >= self.np_.t
        color = _GREY if grey else _ROBOT
        self.robot.set_segments(self.segs[f])
        self.robot.set_color(color)
        self.joints.set_data(self.jx[f], self.jz[f])
        self.joints.set_markeredgecolor(color)
        arts = [self.robot, self.joints]
        if self.comxz is not None:
            cx, cz = self.comxz[f]
            self.com.set_data([cx], [cz])
            self.com_line.set_data([cx, cx], [0.0, cz])
            self.com_ground.set_data([cx], [0.0])
            arts += [self.com_line, self.com, self.com_ground]
        if self.sole is not None and self.sole_xz is not None:
            self.sole.set_data(self.sole_xz[f, 0], self.sole_xz[f, 1])
            self.sole.set_color(_GREY if grey else _SUPPORT)
            arts.insert(0, self.sole)
        self.zmp.set_data([self.zmpx[f]], [self.zmpz[f]])
        self.zmp.set_markerfacecolor(_GREY if grey else (_ZMP_ACTIVE if self.active[f] else _ZMP_NOMINAL))
        arts.append(self.zmp)
        if self.cop_xz is not None:
            self.cop.set_data(self.cop_xz[f, :1], self.cop_xz[f, 1:])
            self.cop.set_markerfacecolor(_GREY if grey else _COP)
            arts.append(self.cop)
        for p, arrow, text in self.arrows:
            if p.t <= t < p.t + PUSH_SHOWN_S and p.point in self.res.point_names:
                P = self.pts[f, :, self.res.point_names.index(p.point)]
                place_push_arrow(arrow, text, P, np.asarray(p.impulse, float), self.arrow, 0.03)
                arts += [arrow, text]
        return arts

    def status_at(self, f: int, t: float) -> tuple[str, str]:
        """The status line at frame ``f``: (text, colour)."""
        grey = self.np_ is not None and t >= self.np_.t
        if self.ended[f]:
            msg = f"run ended at {self.t_end:.2f} s"
            if grey:
                msg = f"{self.np_.t:.2f} s: {self.np_.short}\n{msg}"
        elif grey:
            note = self.np_.grey_note
            msg = f"{self.np_.t:.2f} s: {self.np_.short}\n(greyed: {note})"
        elif self.mode[f] < 0:
            msg = "corrective: ZMP held at the lower bound"
        elif self.mode[f] > 0:
            msg = "corrective: ZMP held at the upper bound"
        else:
            msg = "nominal control"
        return msg, ("0.45" if grey else ("k" if self.mode[f] == 0 else _ZMP_ACTIVE))


class _StepPanel(_Panel):
    """A run with the stepping backup: the stepping sole drawn on the ground from touchdown (the support
    grows to both soles), the marker the total centre of pressure, the status the phase (one foot, swing,
    double support, the return's lift); greyed from the first failure of its verdict (``failed_at``)."""

    _PHASES = ("one foot", "swing: stepping", "double support", "return: lifting the stepping foot")

    def __init__(self, fig: Figure, rect: Sequence[float], res: Any, times: np.ndarray, xlim: tuple[float, float],
                 zlim: tuple[float, float], title: str, arrow: float) -> None:
        super().__init__(fig, rect, res, times, xlim, zlim, title, arrow)
        s = res.summary
        self.t_td = s.get("touchdown_at")
        self.t_lo = s.get("liftoff_at")  # the return to one leg lifts the sole again
        imp = s.get("impact") or {}
        self.step_x = None
        if self.t_td is not None and imp.get("sole"):
            x_h = float(imp["sole"][0])
            self.step_x = [x_h, x_h + float(s.get("sole_length", 0.0))]
        below = offset_copy(self.ax.transData, fig=fig, y=-3.5, units="points")
        self.step_sole, = self.ax.plot([], [], "-", color=_SUPPORT, lw=4, solid_capstyle="butt", zorder=2,
                                       animated=True, transform=below)

    def _frames(self, times: np.ndarray) -> None:
        super()._frames(times)
        res = self.res
        self.active = np.zeros(len(times), bool)  # (which bound binds is not logged by the backup's controllers)
        t_f = (res.summary or {}).get("failed_at")
        self.np_ = (None if t_f is None else
                    NotPhysical(float(t_f), str(res.summary.get("failure")), "not recovered",
                                grey_note="the verdict failed here"))

    def update(self, f: int, t: float) -> list:
        arts = super().update(f, t)
        if self.step_x is not None and t >= self.t_td and (self.t_lo is None or t < self.t_lo):
            grey = self.np_ is not None and t >= self.np_.t
            self.step_sole.set_data(self.step_x, [0.0, 0.0])
            self.step_sole.set_color(_GREY if grey else _SUPPORT)
            arts.insert(0, self.step_sole)
        return arts

    def status_at(self, f: int, t: float) -> tuple[str, str]:
        """The status line at frame ``f``: the phase, or the failure once it happened."""
        grey = self.np_ is not None and t >= self.np_.t
        if grey:
            return f"{self.np_.t:.2f} s: {self.np_.short}\n{self.np_.reason[:60]}", "0.45"
        if self.ended[f]:
            return f"run ended at {self.t_end:.2f} s", "k"
        m = int(np.clip(self.mode[f], 0, 3))
        return self._PHASES[m], ("k" if m == 0 else _ZMP_ACTIVE)


class _Clock:
    """The time stamp, composited from pre-rendered glyphs (monospace, so every
    character has the same cell): drawing text through matplotlib every frame
    would cost more than all the rest of a frame."""

    CHARS = "0123456789.-ts= "

    def __init__(self, fontsize: float, dpi: float) -> None:
        from matplotlib.font_manager import FontProperties

        prop = FontProperties(family="monospace", size=fontsize)
        px = fontsize * dpi / 72.0
        self.w, self.h = int(np.ceil(0.62 * px)), int(np.ceil(1.5 * px))
        fig = Figure(figsize=(self.w / dpi, self.h / dpi), dpi=dpi, facecolor="white")
        canvas = FigureCanvasAgg(fig)
        text = fig.text(0.0, 0.3, "", fontproperties=prop, color="k")
        self.glyphs = {}
        for ch in self.CHARS:
            text.set_text(ch)
            canvas.draw()
            rgb = np.asarray(canvas.buffer_rgba())[:, :, :3].astype(np.float32)
            self.glyphs[ch] = rgb.min(axis=2, keepdims=True) / 255.0  # 1 - coverage

    def paint(self, frame: np.ndarray, text: str, right: int, top: int) -> None:
        """Draw ``text`` (black) into the RGB(A) ``frame`` (on a white background)
        with its right edge at column ``right`` and its top at row ``top``."""
        x = right - self.w * len(text)
        for ch in text:
            a = self.glyphs.get(ch)
            if a is not None:
                cell = frame[top:top + self.h, x:x + self.w, :3]
                cell[:] = (cell * a[:cell.shape[0], :cell.shape[1]]).astype(np.uint8)
            x += self.w


def _limits(runs: Sequence[SimulationResult]) -> tuple[tuple[float, float], tuple[float, float], float]:
    """A common view of all runs (m): the body's reach over the runs and the feet,
    clipped to a few standing heights around the foot (a run that diverges would
    otherwise shrink the robot to a dot), with room for the push arrows; and the
    arrows' length (m)."""
    finite = [r.points[np.all(np.isfinite(r.points.reshape(len(r.points), -1)), axis=1)] for r in runs]
    h0 = max(float(np.max(finite[0][0, 1])) if len(finite[0]) else 1.0, 0.2)  # standing height
    x = np.concatenate([P[:, 0].ravel() for P in finite])
    z = np.concatenate([P[:, 1].ravel() for P in finite])
    sup = [s for s in (real_support(r) for r in runs) if s is not None]
    lo = max(min([float(x.min())] + [s[0] for s in sup]), -1.5 * h0)
    hi = min(max([float(x.max())] + [s[1] for s in sup]), 1.5 * h0)
    arrow = _ARROW * h0
    return ((lo - arrow - 0.05 * h0, hi + 0.1 * h0), (-0.1 * h0, min(float(z.max()), 1.6 * h0) + 0.12 * h0),
            arrow)


def even_px(v: float) -> int:
    """``v`` (px) rounded to an even number (yuv420p video needs even sizes)."""
    return int(round(v / 2.0)) * 2


def animate(
    runs: Sequence[SimulationResult],
    out: "str | os.PathLike[str] | IO[bytes]",
    fps: float = 30.0,
    speed: float = 0.5,
    format: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    height_px: int = 480,
    dpi: float = 100.0,
) -> Animation:
    """Render ``runs`` side by side (the first on the left; 3-D runs one row each, the first on top)
    as an animation.

    ``out`` is a path ending in ``.gif`` or ``.mp4`` (MP4 needs ``ffmpeg`` on
    PATH), or a binary stream (``format`` then says which; default GIF).
    ``fps`` is the frame rate (1/s) of the video and ``speed`` the simulated
    seconds per video second. ``progress(done, total)`` is called as frames
    are drawn. Returns what was written.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    if not runs:
        raise AnimationError("nothing to animate", fix="give at least one result")
    path: Path | None = None
    if isinstance(out, (str, os.PathLike)):
        path = Path(out)
        fmt = format or FORMATS.get(path.suffix.lower())
        if fmt is None:
            raise AnimationError(f"cannot tell the animation format of {path.name!r}",
                                 fix="name the file .gif or .mp4 (e.g. -o run.gif)")
    else:
        fmt = format or "gif"
    if fmt not in FORMATS.values():
        raise AnimationError(f"unknown animation format {fmt!r}", fix="use gif or mp4")
    ffmpeg = shutil.which("ffmpeg") if fmt == "mp4" else None
    if fmt == "mp4" and ffmpeg is None:
        raise AnimationError("writing .mp4 needs ffmpeg, which is not on PATH",
                             fix="install ffmpeg, or write a GIF instead (-o run.gif)")
    duration = max(float(r.t[-1]) for r in runs)
    times = frame_times(duration, fps, speed)
    fig, panels, (W, H) = compose(runs, times, height_px, dpi)
    return _render(fig, FigureCanvasAgg(fig), panels, times, W, H, fps, fmt, ffmpeg, out, path, progress, dpi, t0,
                   c0)


def compose(runs: Sequence[Any], times: np.ndarray, height_px: int = 480, dpi: float = 100.0
            ) -> tuple[Figure, list, tuple[int, int]]:
    """The animation's static figure of ``runs`` (title, panels, legend) and its panels, whose
    ``update(f, t)`` sets frame ``f`` (at ``times[f]``, s) on the animated artists and returns
    them; and the pixel size (even: yuv420p needs it). :func:`animate` draws every frame of it."""
    top = [is_top_view(r) for r in runs]
    if any(top) and not all(top):
        raise AnimationError("cannot show a 3-D run beside a planar one",
                             fix="animate the 3-D runs (ZMP in a support polygon) on their own")
    for r in runs:
        if not top[0] and not r.segments:
            raise AnimationError(f"the result of {r.scenario.name!r} has no stick-figure segments",
                                 fix="rerun zmpguard simulate --out with this version to save them")
    H = even_px(height_px)
    if top[0]:
        from zmpguard.runtime.views.animate_spatial import has_body, spatial_figure

        fig, panels, W, H, legend = spatial_figure(runs, times, H, dpi)
        name = getattr(runs[0], "name", "") or getattr(runs[0], "robot", "")
        what = "side, front and from above" if all(has_body(r) for r in runs) else "from above"
        fig.text(0.5, 1 - 4 / H, f"{name} · {what}, sole frame", ha="center", va="top", fontsize=10)
    else:
        fig, panels, W, legend = _planar_figure(runs, times, H, dpi)
    fig.legend(handles=legend, loc="lower center", ncol=len(legend), fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    return fig, panels, (W, H)


def _planar_figure(runs: Sequence[SimulationResult], times: np.ndarray, H: int, dpi: float
                   ) -> tuple[Figure, list, int, list]:
    """The figure, panels, width (px) and legend of planar runs side by side."""
    xlim, zlim, arrow = _limits(runs)
    # panel size from the view's aspect; the pixel size is kept even (yuv420p needs it)
    aspect = (xlim[1] - xlim[0]) / (zlim[1] - zlim[0])
    panel_w = max(H * 0.86 * aspect, 0.62 * H)  # room for the title and status lines
    if panel_w > H * 0.86 * aspect:  # a wider panel shows more ground on both sides
        grow = (panel_w / (H * 0.86) * (zlim[1] - zlim[0]) - (xlim[1] - xlim[0])) / 2
        xlim = (xlim[0] - grow, xlim[1] + grow)
    W = even_px(len(runs) * panel_w + 20)
    fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi, facecolor="white")
    panels = []
    for i, r in enumerate(runs):
        left = (10 + i * panel_w) / W
        kind = _StepPanel if _is_step(r) else _Panel
        panels.append(kind(fig, [left, 0.02, panel_w / W, 0.86], r, times, xlim, zlim, _label(r), arrow))
    sc = runs[0].scenario
    fig.text(0.5, 0.985, f"{sc.name} · {runs[0].scenario.robot}", ha="center", va="top", fontsize=10)
    legend = [Line2D([], [], ls="", marker="^", mfc=_ZMP_NOMINAL, mec="k", label="ZMP"),
              Line2D([], [], ls="", marker="^", mfc=_ZMP_ACTIVE, mec="k", label="ZMP at a bound"),
              Line2D([], [], ls="", marker="o", mfc=_COM, mec="k", label="CoM (x: on the ground)"),
              Line2D([], [], color=_SUPPORT, lw=4, label="support")]
    if any(is_mujoco(r) for r in runs):
        legend.insert(2, Line2D([], [], ls="", marker="D", mfc=_COP, mec="k", label="CoP (measured)"))
    return fig, panels, W, legend


def _render(fig: Figure, canvas: FigureCanvasAgg, panels: list, times: np.ndarray, W: int, H: int,
            fps: float, fmt: str, ffmpeg: str | None, out: Any, path: Path | None,
            progress: Callable[[int, int], None] | None, dpi: float, t0: float, c0: float) -> Animation:
    """Draw every frame of ``panels`` over the static background and write the animation."""
    canvas.draw()
    base = canvas.copy_from_bbox(fig.bbox)
    clock = _Clock(10, dpi)
    # status lines change rarely: each combination is drawn once onto a copy of the
    # background and reused
    layers: dict = {}
    rgb_frames = _FrameSink(fmt, W, H, fps, ffmpeg)
    total = len(times)
    try:
        for f, t in enumerate(times):
            key = tuple(p.status_at(f, float(t)) for p in panels)
            if key not in layers:
                if len(layers) > 32:
                    layers.clear()
                canvas.restore_region(base)
                for p, (msg, color) in zip(panels, key):
                    p.status.set_text(msg)
                    p.status.set_color(color)
                    p.ax.draw_artist(p.status)
                layers[key] = canvas.copy_from_bbox(fig.bbox)
            canvas.restore_region(layers[key])
            for p in panels:
                for a in p.update(f, float(t)):
                    p.ax.draw_artist(a)
            buf = np.asarray(canvas.buffer_rgba())
            clock.paint(buf, f"t = {t:5.2f} s", right=W - 8, top=4)
            rgb_frames.add(buf)
            if progress is not None:
                progress(f + 1, total)
        nbytes = rgb_frames.finish(out if path is None else path)
    finally:
        rgb_frames.close()
    return Animation(path=path, format=fmt, frames=total, fps=float(fps), size=(W, H), bytes=nbytes,
                     seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0)


#: colours kept exact in the GIF palette (the rest are anti-aliasing blends)
_EXACT = ("#ffffff", "#000000", _ROBOT, _GREY, _ZMP_NOMINAL, _ZMP_ACTIVE, _COM, _SUPPORT, _COP, _CAPTURE, "#595959", "#737373",
          "#ededed")


def _palette(first: "Image.Image") -> "Image.Image":
    """One palette for every frame (so Pillow stores only what changed): the exact
    colours of the drawing plus a median-cut of the first frame's blends, 128
    entries at most, leaving room for the transparent index."""
    from PIL import Image, ImageColor

    exact = [ImageColor.getrgb(c) for c in _EXACT]
    blend = first.quantize(colors=128 - len(exact), method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    flat = np.array(blend.getpalette()[: 3 * (128 - len(exact))]).reshape(-1, 3)
    # Pillow maps colours to a palette through a cache of 4-level cells (each colour is
    # matched as its cell's corner), so a blend within a few levels of an exact colour
    # would take its place (an off-white background): drop blends that close
    far = np.min(np.abs(flat[:, None, :] - np.array(exact)[None]).max(axis=2), axis=1) > 12
    colours = [c for rgb in exact for c in rgb] + flat[far].ravel().tolist()
    pal = Image.new("P", (1, 1))
    pal.putpalette(colours)
    return pal


class _FrameSink:
    """Collects RGB frames: palette-indexed for GIF, piped to ffmpeg for MP4."""

    def __init__(self, fmt: str, W: int, H: int, fps: float, ffmpeg: str | None) -> None:
        self.fmt, self.W, self.H, self.fps = fmt, W, H, fps
        self.frames: list = []
        self.palette = None
        self.proc = None
        self.tmpdir = None
        if fmt == "mp4":
            self.tmpdir = tempfile.TemporaryDirectory(prefix="zmpguard-mp4-")
            self.mp4 = Path(self.tmpdir.name) / "out.mp4"
            self.proc = subprocess.Popen(
                [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{W}x{H}",
                 "-r", f"{fps:g}", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "23",
                 "-movflags", "+faststart", str(self.mp4)],
                stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def add(self, rgba: np.ndarray) -> None:
        """Take one frame from the canvas buffer (RGBA, H x W x 4)."""
        from PIL import Image

        im = Image.frombuffer("RGBA", (self.W, self.H), rgba, "raw", "RGBA", 0, 1).convert("RGB")
        if self.proc is not None:
            self.proc.stdin.write(im.tobytes())
            return
        if self.palette is None:
            self.palette = _palette(im)
        self.frames.append(im.quantize(palette=self.palette, dither=Image.Dither.NONE))

    def finish(self, out: "Path | IO[bytes]") -> int:
        if self.proc is not None:
            _, err = self.proc.communicate()
            if self.proc.returncode != 0:
                raise AnimationError(f"ffmpeg failed: {err.decode(errors='replace').strip()[:300]}",
                                     fix="check the ffmpeg install, or write a GIF instead (-o run.gif)")
            data = self.mp4.read_bytes()
            self._publish(out, lambda f: f.write(data))
            return len(data)
        ms = 1000.0 / self.fps
        buf = io.BytesIO()
        # optimize: pixels unchanged since the previous frame become transparent, which
        # LZW stores in a few bits (about a third of the size of plain delta frames)
        self.frames[0].save(buf, format="GIF", save_all=True, append_images=self.frames[1:], duration=ms,
                            loop=0, optimize=True, disposal=1)
        data = buf.getvalue()
        self._publish(out, lambda f: f.write(data))
        return len(data)

    @staticmethod
    def _publish(out: "Path | IO[bytes]", write: Callable[[IO[bytes]], None]) -> None:
        if isinstance(out, Path):
            out.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(out, write, binary=True)
        else:
            write(out)

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if self.tmpdir is not None:
            self.tmpdir.cleanup()
