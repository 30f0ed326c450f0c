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
