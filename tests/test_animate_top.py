"""3-D runs from above: the ZMP in the support polygon, the tip judged on the real polygon,
what the frames show, and the CLI on a saved run. The run is made up (no build needed):
the ZMP circles inside a 0.25 x 0.1 m sole, is held on an edge for a while, then walks out
over the toe."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image, ImageColor

from zmpguard.runtime import animate as animate_mod
from zmpguard.runtime.animate import animate
from zmpguard.runtime.errors import AnimationError
from zmpguard.runtime.polygon_run import PolygonRun, is_top_view, outside, polygon_tip
from zmpguard.runtime.runinfo import load_any
from zmpguard.runtime.simulate import ZMP_TOL

SOLE = np.array([[-0.05, -0.05], [0.2, -0.05], [0.2, 0.05], [-0.05, 0.05]])  # counter-clockwise
DT, N = 1e-3, 1000


def _run(**kw) -> PolygonRun:
    t = np.arange(N + 1) * DT
    ts = t[:-1]
    z = np.stack([0.05 + 0.03 * np.cos(2 * np.pi * ts), 0.03 * np.sin(2 * np.pi * ts)], axis=1)
    late = ts >= 0.6
    z[late, 0] = 0.08 + 0.5 * (ts[late] - 0.6)  # out over the toe (x = 0.2) at t = 0.84 s
    z[late, 1] = 0.0
    edges = np.zeros((N, 4), bool)
    edges[200:400, 1] = True
    return PolygonRun(t=t, zmp=z, support_polygon=SOLE, edges_active=edges, law="nearest", name="made_up", **kw)


def test_outside_and_the_tip_are_judged_on_the_real_polygon():
    d = outside(np.array([[0.3, 0.0], [0.0, 0.0], [0.1, 0.06]]), SOLE)
    np.testing.assert_allclose(d, [0.1, -0.05, 0.01], atol=1e-15)
    np.testing.assert_allclose(outside(np.array([[0.3, 0.0]]), SOLE[::-1]), [0.1])  # either winding
    r = _run()
    assert is_top_view(r)
    t_out = 0.6 + (0.2 + ZMP_TOL - 0.08) / 0.5
    t, why = polygon_tip(r)
    assert t == pytest.approx(t_out, abs=1.5 * DT) and "polygon" in why
    # a summary judged on the real polygon is taken; one judged on another polygon is not
    r.summary = {"support_polygon": SOLE.tolist(), "tip_at": 0.9, "tip_edge": "toe"}
    assert polygon_tip(r) == (0.9, "the ZMP left the polygon (toe)")
    r.summary = {"support_polygon": (SOLE * 0.5).tolist(), "tip_at": 0.1}
    assert polygon_tip(r)[0] == pytest.approx(t_out, abs=1.5 * DT)


def _count(a: np.ndarray, colour: str, tol: int = 6) -> int:
    c = np.array(ImageColor.getrgb(colour))
    return int(np.sum(np.all(np.abs(a.astype(int) - c) <= tol, axis=2)))


def test_top_view_frames(tmp_path):
    a = animate([_run()], tmp_path / "top.gif", fps=10, speed=1.0)
    assert a.frames == 11
    im = Image.open(tmp_path / "top.gif")
    H = a.size[1]

    def frame(k):
        im.seek(k)
        return np.asarray(im.convert("RGB"))[: H - 20]  # above the legend

    f1, f3, f5, f9 = frame(1), frame(3), frame(5), frame(9)
    for f in (f1, f3, f5, f9):
        assert _count(f, animate_mod._SUPPORT) > 200  # the polygon
    # nominal: a blue marker; held on an edge (0.2-0.4 s): red; the path grows
    assert _count(f1, animate_mod._ZMP_ACTIVE) == 0 and _count(f1, animate_mod._ZMP_NOMINAL) > 20
    assert _count(f3, animate_mod._ZMP_ACTIVE) > 20
    assert _count(f5, animate_mod._ZMP_NOMINAL) > _count(f1, animate_mod._ZMP_NOMINAL) + 50
    # after the ZMP left the polygon (0.85 s) marker and path are grey
    assert _count(f9, animate_mod._ZMP_NOMINAL) == 0 and _count(f9, animate_mod._ZMP_ACTIVE) == 0
    assert _count(f9, animate_mod._GREY) > 50


def test_saved_3d_run_animates_from_the_cli_and_the_report_refuses(tmp_path):
    from zmpguard.cli.main import main

    r = _run()
    np.savez_compressed(tmp_path / "run3d.npz", t=r.t, zmp=r.zmp, support_polygon=r.support_polygon,
                        edges_active=r.edges_active)
    (tmp_path / "run3d.json").write_text(json.dumps({"robot": "mini3d", "law": "nearest"}))
    back = load_any(tmp_path / "run3d.npz")
    assert isinstance(back, PolygonRun) and back.name == "mini3d" and back.law == "nearest"
    np.testing.assert_array_equal(back.zmp, r.zmp)
    res = CliRunner().invoke(main, ["animate", str(tmp_path / "run3d.npz"), "-o", str(tmp_path / "a.gif"), "--fps",
                                    "5", "--speed", "1", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output.strip().splitlines()[-1])["frames"] == 6
    res = CliRunner().invoke(main, ["report", str(tmp_path / "run3d.npz"), "-o", str(tmp_path / "r.html")])
    assert res.exit_code == 2 and "3-D" in res.output and "Traceback" not in res.output
    with pytest.raises(AnimationError, match="3-D run beside a planar"):
        animate([r, _planar_stub()], tmp_path / "x.gif")


def _planar_stub():
    """Just enough of a planar result to be told apart from a 3-D one."""
    class Planar:
        zmp = np.zeros(3)
        support_polygon = None
        segments = [[0, 1]]
        t = np.arange(4) * DT
    return Planar()


@pytest.mark.build
def test_a_spatial_run_from_above(build_root, tmp_path):
    """A real 3-D run (the small 3-D robot of the spatial tests, pushed into the toe-left
    corner), one row per run: the grey starts at the spatial summary's own tip, the marker is
    red while the controller holds the ZMP on an edge (counted in the view from above, where
    no push arrow is drawn)."""
    from helpers import MINI3D

    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.simulate_spatial import SpatialPush, simulate_spatial
    from zmpguard.runtime.views.animate import compose, frame_times

    b = load_build(MINI3D, build_root=build_root)
    push = [SpatialPush(0.2, "chest", (7.0, 4.0, 0.0))]
    on = simulate_spatial(b, np.zeros(4), 1.0, push, law="nearest")
    off = simulate_spatial(b, np.zeros(4), 1.0, push, law="off")
    assert is_top_view(on) and polygon_tip(on) is None
    assert polygon_tip(off) == (off.summary["tip_at"], "the ZMP left the polygon (toe)")
    a = animate([on, off], tmp_path / "sp.gif", fps=10, speed=1.0)
    im = Image.open(tmp_path / "sp.gif")
    W, H = a.size
    # the pixel boxes of the two views from above and of the two rows' robot views (same layout)
    fig, panels, size = compose([on, off], frame_times(1.0, 10, 1.0))
    assert size == (W, H)

    def box(ax):
        x0, y0, x1, y1 = ax.get_window_extent().extents
        return slice(int(H - y1), int(H - y0)), slice(int(x0), int(x1))

    top_on, top_off = box(panels[0].top.ax), box(panels[1].top.ax)
    body_off = box(panels[1].views["side"].ax)
    held = [k for k in range(a.frames) if on.edges_active[min(int(round(k * 0.1 / 1e-3)), len(on.zmp) - 1)].any()]
    assert held
    im.seek(held[0])
    f = np.asarray(im.convert("RGB"))
    assert _count(f[top_on], animate_mod._ZMP_ACTIVE) > 20
    im.seek(a.frames - 1)  # after the tip at ~0.26 s
    f = np.asarray(im.convert("RGB"))
    assert _count(f[top_off], animate_mod._ZMP_NOMINAL) == 0 and _count(f[top_off], animate_mod._GREY) > 50
    assert _count(f[top_on], animate_mod._ZMP_NOMINAL) > 20
    # the robot of the run without control is grey too, that of the run with control is not
    assert _count(f[body_off], animate_mod._ROBOT) == 0 and _count(f[body_off], animate_mod._GREY) > 100
    assert _count(f[box(panels[0].views["side"].ax)], animate_mod._ROBOT) > 100
