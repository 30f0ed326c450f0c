"""`zmpguard report` and `zmpguard animate` for 3-D runs: a saved run loads back
whole, the page renders the top view, the edge distance, snapshots and the
animation, and its verdicts are judged against the real support polygon."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from helpers import MINI3D

_SC = {"name": "mini_corner", "model": "spatial", "robot": "mini3d", "duration": 1.2, "posture": {},
       "constraints": {"margin": 0.005}, "pushes": [{"t": 0.2, "point": "chest", "impulse": [7.0, 4.0, 0.0]}]}


@pytest.fixture(scope="module")
def mini_build(build_root):
    from zmpguard.runtime.library import load_build

    return load_build(MINI3D, build_root=build_root)


@pytest.fixture(scope="module")
def saved(mini_build, tmp_path_factory):
    from zmpguard.runtime.spatial_demo import run_spatial_scenario

    out = tmp_path_factory.mktemp("runs3d")
    runs = {law: run_spatial_scenario(mini_build, _SC, law) for law in ("nearest", "off")}
    paths = {law: r.save(out, f"mini_corner_{law}")["npz"] for law, r in runs.items()}
    return runs, paths


def test_a_saved_3d_run_loads_back_whole(saved):
    from zmpguard.runtime.simulate_spatial import load_spatial_result

    runs, paths = saved
    r, back = runs["nearest"], load_spatial_result(paths["nearest"])
    for k in ("t", "q", "zmp", "wrench", "active", "edges_active", "support_polygon"):
        assert np.array_equal(getattr(r, k), getattr(back, k)), k
    ok = np.isfinite(r.points[:, 0, 0])
    assert ok.sum() > 100 and np.array_equal(r.points[ok], back.points[ok]) and not np.isfinite(back.points[~ok]).any()
    assert back.segments == r.segments and back.point_names == r.point_names and back.margin == 0.005
    assert [(p.t, p.point, p.impulse) for p in back.pushes] == [(0.2, "chest", (7.0, 4.0, 0.0))]
    assert back.summary["scenario"] == "mini_corner" and back.law == "nearest"


def test_report_renders_a_3d_pair_with_verdicts_against_the_real_polygon(saved, tmp_path):
    from click.testing import CliRunner

    from zmpguard.cli.main import main
    from zmpguard.runtime.spatial import polygon_edges

    runs, paths = saved
    html_path = tmp_path / "r.html"
    r = CliRunner().invoke(main, ["report", str(paths["nearest"]), str(paths["off"]), "-o", str(html_path),
                                  "--fps", "5", "--speed", "2", "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.output.strip().splitlines()[-1])
    assert info["animation_bytes"] > 1000
    text = html_path.read_text()
    for fig in ("fig-top", "fig-edge", "fig-snapshots0", "fig-snapshots1", 'id="animation"'):
        assert fig in text, fig
    # every image is an inline PNG / GIF that decodes
    uris = re.findall(r'src="data:image/(png|gif);base64,([^"]+)"', text)
    assert len(uris) == 5
    for kind, b64 in uris:
        raw = base64.b64decode(b64)
        assert raw[:4] == (b"\x89PNG" if kind == "png" else b"GIF8")
    # the verdicts, from the arrays against the real polygon (independently here)
    E, d = polygon_edges(runs["off"].support_polygon)
    out = (runs["off"].zmp @ E.T - d).max(axis=1)
    k = int(np.flatnonzero(out > 1e-6)[0])
    assert f"with invariance control (nearest): <span class=\"badge\">recovered</span>" in text
    assert "without invariance control: <span class=\"badge\">tipped</span>" in text
    assert f"over the toe edge at t = {runs['off'].t[k]:.3f} s" in text
    inside = -(runs["nearest"].zmp @ E.T - d).max(axis=1).max() * 1e3
    assert f"at least {inside:.1f} mm from every edge" in text and inside >= 5.0 - 1e-3
    assert "mini_corner.yaml" in text and "Content-Security-Policy" in text


def test_report_judges_a_run_whose_saved_summary_lies(saved, tmp_path):
    """The verdict comes from the ZMP against the polygon, not the summary in the file."""
    from zmpguard.runtime.report_spatial import spatial_verdict
    from zmpguard.runtime.runinfo import load_any as load_run

    runs, paths = saved
    js = paths["off"].with_suffix(".json")
    s = json.loads(js.read_text())
    fake = tmp_path / "liar.npz"
    fake.write_bytes(paths["off"].read_bytes())
    fake.with_suffix(".json").write_text(json.dumps({**s, "tipped": False, "recovered": True, "tip_at": None}))
    word, reasons, _s = spatial_verdict(load_run(fake))
    assert word == "tipped" and "toe" in reasons[0]


def test_report_refuses_mixing_3d_and_planar_runs_in_one_line(saved, tmp_path, h8, push):
    from click.testing import CliRunner

    from zmpguard.cli.main import main
    from zmpguard.runtime.simulate import simulate

    _runs, paths = saved
    p = simulate(h8, push).save(tmp_path / "planar")["npz"]
    r = CliRunner().invoke(main, ["report", str(paths["off"]), str(p), "-o", str(tmp_path / "x.html")])
    assert r.exit_code == 2 and "either 3-D runs" in r.output and len(r.output.strip().splitlines()) == 1


def test_animate_writes_a_3d_run(saved, tmp_path):
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    _runs, paths = saved
    gif = tmp_path / "a.gif"
    r = CliRunner().invoke(main, ["animate", str(paths["nearest"]), "--compare", str(paths["off"]), "-o", str(gif),
                                  "--fps", "5", "--speed", "2"])
    assert r.exit_code == 0, r.output
    assert gif.read_bytes()[:4] == b"GIF8" and gif.stat().st_size > 1000


def _rot(axis: int, a: float) -> np.ndarray:
    """The rotation by ``a`` (rad) about the x (0) or y (1) axis."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) if axis == 0 else np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_the_3d_animation_draws_the_robot_where_the_build_puts_it(saved, mini_build):
    """Issue 30: the 3-D animation shows the robot from the side and the front. At a frame after
    the push (t = 0.3 s, a 100 Hz sample) the drawn links of each view are the projections of the
    build's compiled points(q) at the run's q, the chest where forward kinematics by hand puts it
    (mini3d: ankle roll-pitch at 8 cm, hip roll-pitch 0.8 m above, chest 0.4 m above the hip); the
    ZMP and the capture point sit on the ground at the run's logged values; the run without
    control is grey from its tip (0.26 s), the run with control is not."""
    from zmpguard.runtime.views import animate as anim
    from zmpguard.runtime.views.animate import compose, frame_times

    runs, _paths = saved
    on, off = runs["nearest"], runs["off"]
    times = frame_times(float(on.t[-1]), 10, 1.0)
    fig, panels, (W, H) = compose([on, off], times)
    assert len(panels) == 2 and H > 1.8 * 480 - 100  # one row per run
    f, k = 3, 300
    assert times[f] == pytest.approx(on.t[k]) and np.isfinite(on.points[k]).all()
    q = on.q[k]
    assert np.abs(q).max() > 1e-3  # the push has moved the robot
    P = np.asarray(mini_build.function("points")(q), float)  # (3, P), sole frame
    R1 = _rot(0, q[0]) @ _rot(1, q[1])
    chest = np.array([0, 0, 0.08]) + R1 @ (np.array([0, 0, 0.8]) + _rot(0, q[2]) @ _rot(1, q[3]) @ [0, 0, 0.4])
    np.testing.assert_allclose(P[:, on.point_names.index("chest")], chest, atol=1e-12)
    seg = np.asarray(on.segments)
    for row, run in zip(panels, (on, off)):
        row.update(f, float(times[f]))
        for name, (h, v) in (("side", (0, 2)), ("front", (1, 2))):
            view = row.views[name]
            drawn = np.asarray(view.robot.get_segments())  # (S, 2 ends, 2 coordinates)
            Pr = np.asarray(mini_build.function("points")(run.q[k]), float)
            expect = np.stack([Pr[[h, v]][:, seg[:, 0]].T, Pr[[h, v]][:, seg[:, 1]].T], axis=1)
            np.testing.assert_allclose(drawn, expect, atol=1e-12, err_msg=name)
            np.testing.assert_allclose(np.ravel(view.zmp.get_data()), [run.zmp[k, h], 0.0], atol=1e-15)
            np.testing.assert_allclose(np.ravel(view.xi.get_data()), [run.xi[k, h], 0.0], atol=1e-15)
    from matplotlib.colors import to_rgba

    assert tuple(panels[0].views["side"].robot.get_color()[0]) == to_rgba(anim._ROBOT)
    assert off.summary["tip_at"] < times[f] and tuple(panels[1].views["front"].robot.get_color()[0]) == to_rgba(anim._GREY)
    # the chest is drawn at the hand-computed point: the top end of the last segment in both views
    side = np.asarray(panels[0].views["side"].robot.get_segments())
    i = [j for j, (a, b) in enumerate(on.segments) if on.point_names.index("chest") in (a, b)][0]
    end = 0 if on.segments[i][0] == on.point_names.index("chest") else 1
    np.testing.assert_allclose(side[i][end], chest[[0, 2]], atol=1e-12)
