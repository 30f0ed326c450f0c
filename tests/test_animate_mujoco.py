"""MuJoCo runs (``zmpguard validate``) animated and reported: the free foot drawn where
MuJoCo put it, the measured CoP beside the controller's ZMP, the greying taken from the
validate verdict (real contact), the report's contact facts; and the CLI.

The run: 1.5 s of the demo robot standing in its initial posture, pushed by 30 N s at the
shoulder at 0.3 s. Without invariance control the real foot tips over the heel (pitch past
5 deg at about 0.73 s) and the run stops when it has pitched 15 deg; with it, the foot
stays flat. MuJoCo runs the pair in well under a second.
"""

from __future__ import annotations

import dataclasses
import html
import json
import re

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from PIL import Image, ImageColor

mujoco = pytest.importorskip("mujoco")
pytestmark = pytest.mark.mujoco

from zmpguard.cli.main import main  # noqa: E402
from zmpguard.runtime import animate as animate_mod  # noqa: E402
from zmpguard.runtime.animate import animate, frame_times  # noqa: E402
from zmpguard.runtime.mujoco_result import MujocoResult, foot_to_world, from_validation  # noqa: E402
from zmpguard.runtime.runinfo import load_any, not_physical_from, real_support, verdict  # noqa: E402
from zmpguard.runtime.scenario import Push, load_scenario  # noqa: E402
from zmpguard.runtime.simulate import SimulationResult, simulate  # noqa: E402
from zmpguard.runtime.trajectory import PostureTrajectory  # noqa: E402
from zmpguard.runtime.validate import validate  # noqa: E402

DURATION = 1.5


def _scenario(build):
    sc = load_scenario("one_leg_push", build.joint_names, build.point_names, tuple(build.support))
    return dataclasses.replace(sc, name="short_push", duration=DURATION, trajectory=PostureTrajectory(sc.start),
                               pushes=(Push(0.3, "shoulder", (-30.0, 0.0)),))


@pytest.fixture(scope="module")
def hum(h8):
    return h8, _scenario(h8)


@pytest.fixture(scope="module")
def validated(hum):
    b, sc = hum
    v = validate(b, sc, margin=0.005)
    return v, from_validation(v)


def test_the_run_tips_without_and_not_with(validated):
    v, _ = validated
    w, wo = v.summary["invariance"], v.summary["nominal"]
    assert not w["tipped"] and w["max_pitch_deg"] < 0.5
    assert wo["tipped"] and 0.5 < wo["tipped_at"] < 1.0 and wo["fallen_at"] is not None


def test_adapter_carries_mujoco_kinematics(validated, hum, tmp_path):
    v, runs = validated
    b, sc = hum
    for name, res in runs.items():
        run = v.runs[name]
        assert isinstance(res, MujocoResult) and res.engine == "mujoco" and res.invariance == (name == "invariance")
        rows = np.rint(run.point_t / sc.dt).astype(int)
        # points spread onto the control samples, NaN between the 10 ms samples
        np.testing.assert_array_equal(res.points[rows], run.points)
        assert np.isnan(res.points[1]).all() and len(res.points) == len(run.t)
        # the foot pose carries foot-frame points to where MuJoCo's own kinematics put them
        ip = {p: res.point_names.index(p) for p in ("heel", "toe", "stance_ankle")}
        foot_pts = b.description["links"][0]["points"]
        for p, k in ip.items():
            x, z = foot_to_world(run.foot[rows], *foot_pts[p])
            np.testing.assert_allclose(x, run.points[:, 0, k], atol=1e-9)
            np.testing.assert_allclose(z, run.points[:, 1, k], atol=1e-9)
        assert real_support(res) == (0.0, 0.3)
    # the MuJoCo CoM at rest is the welded model's (the foot sinks ~0.1 mm into the floor)
    own = simulate(b, sc, warn=False)
    np.testing.assert_allclose(runs["invariance"].com[0], own.com[0], atol=1e-3)
    assert np.isfinite(runs["nominal"].com[rows[-1]]).all()
    # saved and read back without the build
    paths = v.save(tmp_path)
    back = load_any(paths["nominal"])
    assert isinstance(back, MujocoResult) and back.summary == runs["nominal"].summary
    assert back.validation["tip_pitch_deg"] == 5.0 and back.segments == runs["nominal"].segments
    for k in ("cop", "foot", "zmp", "mode", "heel_z", "toe_z", "points", "com"):
        np.testing.assert_array_equal(getattr(back, k), getattr(runs["nominal"], k))
    welded = load_any(own.save(tmp_path)["npz"])
    assert type(welded) is SimulationResult


def test_grey_comes_from_the_validate_verdict(validated):
    _, runs = validated
    w, wo = runs["invariance"], runs["nominal"]
    assert not_physical_from(w) is None
    tip = not_physical_from(wo)
    assert tip.t == wo.summary["tipped_at"] and "heel" in tip.short
    # not decided again from the controller's bounds or the ZMP: narrow bounds change nothing,
    # and a summary that says "not tipped" is taken as it is
    narrow = dataclasses.replace(wo, scenario=dataclasses.replace(wo.scenario, bounds=(0.1, 0.2)))
    assert not_physical_from(narrow).t == tip.t
    assert not_physical_from(dataclasses.replace(wo, summary={**wo.summary, "tipped_at": None})) is None
    # the verdict: validate's failure first, then the contact facts it measured
    word, why = verdict(wo)
    assert word == "not recovered" and why[0] == wo.summary["failure"]
    s = wo.summary
    assert f"largest foot pitch {s['max_pitch_deg']:.3g} deg (the foot counts as tipped beyond 5 deg)" in why
    assert (f"largest lift above the floor: heel {s['max_heel_lift_mm']:.3g} mm, toe {s['max_toe_lift_mm']:.3g} mm "
            "(flat: both below 0.5 mm)") in why
    word, why = verdict(w)
    assert any(r.startswith(f"largest |CoP - ZMP| {w.summary['cop_vs_zmp_mm']:.3g} mm while heel and toe") for r in why)


def _count(a: np.ndarray, colour: str, tol: int = 6) -> int:
    c = np.array(ImageColor.getrgb(colour))
    return int(np.sum(np.all(np.abs(a.astype(int) - c) <= tol, axis=2)))


def test_gif_shows_the_free_foot_and_the_measured_cop(validated, tmp_path):
    _, runs = validated
    w, wo = runs["invariance"], runs["nominal"]
    a = animate([w, wo], tmp_path / "mj.gif", fps=10, speed=1.0)
    assert a.frames == 16
    im = Image.open(tmp_path / "mj.gif")
    W, H = a.size

    def frame(k):
        im.seek(k)
        return np.asarray(im.convert("RGB"))

    rows = slice(0, H - 18)  # above the legend (the CoP diamond sits just under the ground line)
    left, right = (rows, slice(0, W // 2)), (rows, slice(W // 2, W))
    f0, f8 = frame(0), frame(8)  # t = 0 and 0.8 s (after the tip at ~0.73 s)
    for side in (left, right):
        assert _count(f0[side], animate_mod._ROBOT) > 200
        assert _count(f0[side], animate_mod._COP) > 10  # the measured CoP diamond
        assert _count(f0[side], animate_mod._SUPPORT) > 50  # the sole
    # after the validate verdict's tip the run without is grey, CoP and sole included
    for c in (animate_mod._ROBOT, animate_mod._COP):
        assert _count(f8[right], c) == 0, c
    # (the heel and toe names stay green: they are text of the static background)
    assert _count(f8[right], animate_mod._SUPPORT) < 0.5 * _count(f0[right], animate_mod._SUPPORT)
    assert _count(f8[right], animate_mod._GREY) > 200
    assert _count(f8[left], animate_mod._ROBOT) > 200 and _count(f8[left], animate_mod._COP) > 10
    # the sole is drawn where MuJoCo's foot is: at 1.3 s the nominal foot has rocked onto the heel
    times = frame_times(DURATION, 10, 1.0)
    from matplotlib.figure import Figure

    fig = Figure()
    p = animate_mod._Panel(fig, [0, 0, 1, 1], wo, times, (-0.5, 1.0), (-0.2, 2.0), "", 0.3)
    f = int(np.argmin(np.abs(times - 1.3)))
    k = int(round(times[f] / wo.scenario.dt))
    ih, it = wo.point_names.index("heel"), wo.point_names.index("toe")
    np.testing.assert_allclose(p.sole_xz[f][:, 0], wo.points[k, :, ih], atol=1e-9)
    np.testing.assert_allclose(p.sole_xz[f][:, 1], wo.points[k, :, it], atol=1e-9)
    assert wo.points[k, 1, it] > 0.03  # the toe is in the air
    # the markers: the CoP and the controller's ZMP, each on the sole at its own foot-frame x
    np.testing.assert_allclose(p.cop_xz[0], foot_to_world(wo.foot[0], wo.cop[0]), atol=1e-12)
    np.testing.assert_allclose((p.zmpx[0], p.zmpz[0]), foot_to_world(wo.foot[0], wo.zmp[0]), atol=1e-12)


def _text(html_text: str) -> str:
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", " ", html_text)))


@pytest.mark.browser
def test_cli_validate_animate_report(hum, tmp_path):
    b, sc = hum
    scen = tmp_path / "short_push.yaml"
    scen.write_text(yaml.safe_dump(sc.to_dict()))
    out = tmp_path / "v"
    r = CliRunner().invoke(main, ["validate", "humanoid8", "--scenario", str(scen), "--margin", "0.005", "--out",
                                  str(out), "--animate", "--report", "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output.strip().splitlines()[-1])
    gif, html_path = out / "short_push_mujoco.gif", out / "short_push_mujoco_report.html"
    assert s["files"] == {"animation": str(gif), "report": str(html_path)}
    assert Image.open(gif).n_frames == len(frame_times(DURATION, 30, 0.5))
    html_text = html_path.read_text(encoding="utf-8")
    ids = re.findall(r'<figure id="(?:fig-)?([\w-]+)"', html_text)
    assert ids == ["animation", "cop", "foot", "joints", "active", "snapshots"]
    text = _text(html_text)
    wo = s["nominal"]
    for needle in ("without invariance control, MuJoCo: not recovered", wo["failure"],
                   f"largest foot pitch {wo['max_pitch_deg']:.3g} deg",
                   f"toe {wo['max_toe_lift_mm']:.3g} mm",
                   f"largest |CoP - ZMP| {s['invariance']['cop_vs_zmp_mm']:.3g} mm",
                   "largest toe lift [mm]", "zmpguard validate humanoid8.yaml --scenario short_push.yaml --out out "
                   "--animate", "out/short_push_mujoco_invariance.npz out/short_push_mujoco_nominal.npz"):
        assert needle in text, needle
    # as a browser shows it: every image loads, no policy violation, no console message
    from helpers import CHROMIUM, chromium, console_lines, root_attrs

    if CHROMIUM is not None:
        p = chromium(tmp_path, html_path, "--dump-dom")
        root = root_attrs(p.stdout)
        assert root.get("data-images-loaded") == "6/6" and root.get("data-csp-violations") == "0", root
        assert console_lines(p.stderr) == []
    # the saved runs animate and report again, without the build
    inv, nom = out / "short_push_mujoco_invariance.npz", out / "short_push_mujoco_nominal.npz"
    r = CliRunner().invoke(main, ["animate", str(nom), "--compare", str(inv), "-o", str(tmp_path / "a.gif"),
                                  "--fps", "2", "--speed", "1", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output.strip().splitlines()[-1])["frames"] == 4
