"""Animated runs: frame timing, the real-support tip time, what the frames show, formats, the CLI."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image, ImageColor

from helpers import make_short_runs
from zmpguard.runtime import animate as animate_mod
from zmpguard.runtime.animate import animate, frame_times
from zmpguard.runtime.errors import AnimationError
from zmpguard.runtime.runinfo import not_physical_from, real_support, robot_info, verdict
from zmpguard.runtime.simulate import ZMP_TOL, load_result


@pytest.fixture(scope="module")
def short_runs(h8):
    return make_short_runs(h8)


def test_frame_times():
    t = frame_times(6.0, 30, 0.5)
    assert len(t) == 361 and t[-1] == pytest.approx(6.0)
    np.testing.assert_allclose(np.diff(t), 0.5 / 30)
    assert len(frame_times(1.0, 10, 1.0)) == 11
    with pytest.raises(AnimationError, match="--fps"):
        frame_times(1.0, 0, 1.0)
    with pytest.raises(AnimationError, match="--speed"):
        frame_times(1.0, 30, -1)


def test_tip_time_is_judged_against_the_real_support(short_runs):
    with_ic, without = short_runs
    assert real_support(without) == (0.0, 0.3)
    assert robot_info(without).mass == pytest.approx(76.0, abs=0.01)
    assert not_physical_from(with_ic) is None
    tip = not_physical_from(without)
    k = np.flatnonzero((without.zmp < -ZMP_TOL) | (without.zmp > 0.3 + ZMP_TOL))[0]
    assert tip.t == pytest.approx(without.t[k]) and 0.3 <= tip.t < 0.4 and "heel" in tip.reason
    # Controller bounds inside the foot do not move it: a summary judged on those bounds is
    # ignored and the tip is the ZMP leaving the real foot.
    narrow = dataclasses.replace(without, scenario=dataclasses.replace(without.scenario, bounds=(0.05, 0.25)),
                                 summary={**without.summary, "support": [0.05, 0.25], "foot_tips_at": 0.01})
    assert not_physical_from(narrow).t == pytest.approx(tip.t)
    # A summary judged on the real support is taken as it is.
    judged = dataclasses.replace(without, summary={**without.summary, "support": [0.0, 0.3], "foot_tips_at": 0.35})
    assert not_physical_from(judged).t == 0.35
    word, why = verdict(without)
    assert word == "not recovered" and any("tip" in r for r in why)
    # a failure the summary states is given first, and not repeated in other words
    stated = dataclasses.replace(without, summary={**without.summary, "failure": "the foot would tip at t = 0.351 s"})
    assert verdict(stated)[1] == ["the foot would tip at t = 0.351 s"]
    word, why = verdict(with_ic)
    assert word == "recovered" and with_ic.summary["recovered"]
    assert any(r.startswith("the ZMP stayed on the foot [0, 0.3] m") for r in why)
    # a failed check of the summary is the reason given
    late = dataclasses.replace(with_ic, summary={**with_ic.summary, "recovered": False, "final_error": 0.5})
    assert verdict(late) == ("not recovered", ["final posture error 0.5 rad (>= 0.01 rad)"])


def _has(frame: np.ndarray, colour: str, tol: int = 6) -> int:
    """Number of pixels of ``colour`` (within tol per channel) in an RGB array."""
    c = np.array(ImageColor.getrgb(colour))
    return int(np.sum(np.all(np.abs(frame.astype(int) - c) <= tol, axis=2)))


def test_gif_frames_show_the_runs(tmp_path, short_runs):
    with_ic, without = short_runs
    seen = []
    a = animate([with_ic, without], tmp_path / "run.gif", fps=10, speed=1.0,
                progress=lambda d, n: seen.append((d, n)))
    assert a.frames == 19 and seen[-1] == (19, 19) and len(seen) == 19
    assert a.size[0] % 2 == 0 and a.size[1] % 2 == 0 and a.bytes == (tmp_path / "run.gif").stat().st_size
    im = Image.open(tmp_path / "run.gif")
    assert im.size == a.size and im.n_frames == 19 and im.info["duration"] == 100

    def frame(k):
        im.seek(k)
        return np.asarray(im.convert("RGB"))

    W, H = a.size
    rows = slice(0, int(0.93 * H))  # above the legend (which shows every marker colour)
    left, right = (rows, slice(0, W // 2)), (rows, slice(W // 2, W))
    f0, f_after = frame(0), frame(4)  # t = 0 and t = 0.4 s (after the tip at ~0.35 s)
    # before the push both robots are drawn in the robot colour, the ZMP nominal blue
    assert _has(f0[left], animate_mod._ROBOT) > 200 and _has(f0[right], animate_mod._ROBOT) > 200
    assert _has(f0[rows], animate_mod._ZMP_ACTIVE) == 0
    # after the foot would tip, the run without invariance control is grey, the other is not
    assert _has(f_after[right], animate_mod._ROBOT) == 0 and _has(f_after[right], animate_mod._GREY) > 200
    assert _has(f_after[left], animate_mod._ROBOT) > 200
    # while the ZMP is held at the heel its marker is red (left panel, mode -1 at 0.4 s)
    assert with_ic.mode[400] == -1 and _has(f_after[left], animate_mod._ZMP_ACTIVE) > 10
    # the push arrow is drawn at the push (frame at 0.3 s), not before
    assert _has(frame(3), animate_mod._PUSH) > _has(frame(2), animate_mod._PUSH) + 20
    # the background is exactly white (one shared palette keeps exact colours)
    assert tuple(f0[2, 2]) == (255, 255, 255)


def test_mp4_needs_ffmpeg(tmp_path, short_runs, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(AnimationError, match="ffmpeg.*run.gif"):
        animate(short_runs[:1], tmp_path / "run.mp4")
    with pytest.raises(AnimationError, match=r"\.gif or \.mp4"):
        animate(short_runs[:1], tmp_path / "run.avi")
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not installed")
def test_mp4_with_ffmpeg(tmp_path, short_runs):
    a = animate(short_runs, tmp_path / "run.mp4", fps=10, speed=1.0)
    data = (tmp_path / "run.mp4").read_bytes()
    assert a.format == "mp4" and len(data) == a.bytes and data[4:8] == b"ftyp"


def test_cli_animate(tmp_path, short_runs, monkeypatch):
    from zmpguard.cli.main import main

    a = short_runs[0].save(tmp_path)["npz"]
    b = short_runs[1].save(tmp_path)["npz"]
    back = load_result(b)
    assert back.description == short_runs[1].description and back.com.shape == (1801, 2)
    np.testing.assert_array_equal(back.com, short_runs[1].com)
    r = CliRunner().invoke(main, ["animate", str(a), "--compare", str(b), "-o", str(tmp_path / "x.gif"),
                                  "--fps", "5", "--speed", "1", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output.strip().splitlines()[-1])
    assert out["frames"] == 10 and out["path"].endswith("x.gif") and (tmp_path / "x.gif").stat().st_size == out["bytes"]
    monkeypatch.setattr(shutil, "which", lambda name: None)
    r = CliRunner().invoke(main, ["animate", str(a), "-o", str(tmp_path / "x.mp4")])
    assert r.exit_code == 2 and "ffmpeg" in r.output and ".gif" in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1
