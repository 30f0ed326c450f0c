"""The one-file HTML report: self-contained, escaped, complete; and as a browser shows it."""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import io
import json
import os
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from helpers import chromium, console_lines, make_short_runs, needs_chromium, root_attrs
from zmpguard.runtime.report import SCRIPT, STYLE, plot_active, render_report, write_report
from zmpguard.runtime.runinfo import verdict


@pytest.fixture(scope="module")
def short_runs(h8):
    return make_short_runs(h8)


@pytest.fixture(scope="module")
def report_file(tmp_path_factory, short_runs):
    path = tmp_path_factory.mktemp("report") / "report.html"
    rep = write_report(short_runs, path, command="zmpguard report a.npz b.npz", fps=5, speed=1.0)
    assert rep.path == path and rep.bytes == path.stat().st_size and rep.animation_bytes > 0
    return path


class _Page(HTMLParser):
    """Every tag with its attributes, the text of <style>/<script>, and all text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.inline: dict[str, list[str]] = {"style": [], "script": []}
        self.text: list[str] = []
        self._in: str | None = None

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag in self.inline:
            self._in = tag
            self.inline[tag].append("")

    def handle_endtag(self, tag):
        if tag == self._in:
            self._in = None

    def handle_data(self, data):
        if self._in:
            self.inline[self._in][-1] += data
        else:
            self.text.append(data)


def _parse(text: str) -> _Page:
    p = _Page()
    p.feed(text)
    return p


def _sha(s: str) -> str:
    return "sha256-" + base64.b64encode(hashlib.sha256(s.encode()).digest()).decode()


def test_report_is_self_contained(report_file):
    text = report_file.read_text(encoding="utf-8")
    page = _parse(text)
    imgs = [a["src"] for t, a in page.tags if t == "img"]
    assert len(imgs) == 5  # ZMP, joints, active constraints, snapshots, animation
    assert all(s.startswith(("data:image/png;base64,", "data:image/gif;base64,")) for s in imgs)
    for tag, attrs in page.tags:
        assert tag not in ("link", "iframe", "object", "embed", "base"), tag
        for name in ("src", "href", "srcset", "action"):
            v = attrs.get(name, "")
            assert not re.match(r"\s*(https?:|//|file:)", v), (tag, name, v[:60])
        assert not (tag == "script" and "src" in attrs)
        assert "style" not in attrs  # inline style attributes would need 'unsafe-inline'
    style, script = "".join(page.inline["style"]), "".join(page.inline["script"])
    assert "url(" not in style and "@import" not in style and "@font-face" not in style
    # the CSP forbids the network and admits exactly the page's own style and script
    csp = next(a["content"] for t, a in page.tags if t == "meta" and a.get("http-equiv") == "Content-Security-Policy")
    assert "default-src 'none'" in csp and "img-src data:" in csp
    assert f"'{_sha(style)}'" in csp and f"'{_sha(script)}'" in csp and style == STYLE and script == SCRIPT
    # the embedded animation is a real GIF of the runs
    gif_uri = next(s for s in imgs if s.startswith("data:image/gif"))
    gif = Image.open(io.BytesIO(base64.b64decode(gif_uri.split(",", 1)[1])))
    assert gif.format == "GIF" and gif.n_frames == 10  # 1.8 s at 5 fps, speed 1


def test_report_content(report_file, short_runs):
    with_ic, without = short_runs
    text = " ".join(_parse(report_file.read_text(encoding="utf-8")).text)
    text = re.sub(r"\s+", " ", text)
    for needle in ("with invariance control (capture): recovered", "without invariance control: not recovered",
                   verdict(without)[1][0],  # the summary's own failure, or the tip derived from the ZMP
                   "humanoid8", "76.000 kg", "heel 0 m, toe 0.3 m", "stance_ankle", "zmpguard report a.npz b.npz",
                   "zmpguard simulate humanoid8.yaml --scenario one_leg_push.yaml --law capture",
                   "--no-invariance", with_ic.provenance["build_key"],
                   "with invariance control (capture): no conflicts, every condition could be met at every step",
                   "Conditions the controller held active over time"):
        assert needle in text, needle
    assert f"{without.summary['foot_tips_at']:.3f} s" in verdict(without)[1][0] and "tip" in verdict(without)[1][0]
    # the summary table holds the summary's values
    assert f"{without.summary['max_violation_mm']:.4g}" in text
    assert f"{with_ic.summary['corrective_fraction']:.4g}" in text


def test_user_strings_are_escaped(short_runs, monkeypatch):
    from zmpguard.runtime import report

    monkeypatch.setattr(report, "_figures", lambda runs: [])  # not about figures; saves time
    with_ic, without = short_runs
    evil = '<script>alert(1)</script>'
    desc = json.loads(json.dumps(with_ic.description))
    desc["name"] = 'R&D <b onmouseover="x">bot</b>'
    desc["links"][1]["joint"]["name"] = '"><svg onload=alert(3)>'
    sc = dataclasses.replace(with_ic.scenario, name=evil, description='<img src=x onerror=alert(2)>')
    run = dataclasses.replace(with_ic, scenario=sc, description=desc)
    html_text, _ = render_report([run], command='zmpguard "<i>"', animation=b"GIF89a")
    page = _parse(html_text)
    assert [t for t, _ in page.tags].count("script") == 1
    assert not any(t in ("svg", "b", "i") for t, _ in page.tags)
    assert not any(t == "img" and a.get("src") == "x" for t, a in page.tags)
    text = "".join(page.text)
    for s in (evil, "<img src=x onerror=alert(2)>", 'R&D <b onmouseover="x">bot</b>', '"><svg onload=alert(3)>',
              'zmpguard "<i>"'):
        assert s in text, s  # shown as text, literally


def test_older_results_and_extra_constraints(short_runs, monkeypatch):
    from zmpguard.runtime import report

    monkeypatch.setattr(report, "_figures", lambda runs: [])  # drawn by the other tests
    with_ic, _ = short_runs
    old = dataclasses.replace(with_ic, description={}, com=None, provenance={})
    html_text, n = render_report([old], fps=5, speed=1.0)
    text = " ".join(_parse(html_text).text)
    assert "unknown (older result)" in text and n > 0
    # constraints a result records appear as rows of the active-constraint figure
    flags = np.zeros(len(with_ic.zmp), bool)
    flags[100:200] = True
    fig = plot_active(dataclasses.replace(with_ic), ax=None)
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["ZMP at the lower bound 0 m",
                                                                     "ZMP at the upper bound 0.3 m"]
    run = dataclasses.replace(with_ic)
    run.active = {"knee velocity limit": flags}
    fig = plot_active(run)
    assert fig.axes[0].get_yticklabels()[-1].get_text() == "knee velocity limit"
    bars = fig.axes[0].collections[-1].get_paths()
    assert len(bars) == 1 and bars[0].get_extents().x0 == pytest.approx(0.1)


def test_report_shows_the_conditions_and_their_conflicts(short_runs, monkeypatch):
    from zmpguard.runtime import report
    from zmpguard.runtime.params import KINDS

    with_ic, _ = short_runs
    assert with_ic.active.shape == (len(with_ic.zmp), len(KINDS))
    # the ZMP condition was active while the mode held the ZMP at a bound
    zmp_on = with_ic.active[:, KINDS.index("zmp")] > 0.5
    assert zmp_on.sum() > 50 and np.all(with_ic.mode[zmp_on] != 0)
    run = dataclasses.replace(with_ic, active=with_ic.active.copy(), infeasible=np.zeros(len(with_ic.zmp)))
    run.active[400:600, KINDS.index("position")] = 1
    run.infeasible[500:520] = 1
    assert report.conflicts(run) == (20, pytest.approx(0.5))
    key, caption, make = report._active_spec(run)
    fig = make()
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert "joint position" in labels and labels[0] == "conflict (relaxed)"
    # one bar per band with active steps: zmp (its runs), position (one), conflicts (one)
    bands = fig.axes[0].collections
    assert len(bands) == 3
    ext = bands[-1].get_paths()[0].get_extents()  # the conflicts, drawn last
    assert ext.x0 == pytest.approx(0.5) and ext.x1 == pytest.approx(0.52)
    monkeypatch.setattr(report, "_figures", lambda runs: [])  # the figure is checked above
    html_text, _ = render_report([run, short_runs[1]], animation=b"GIF89a")
    text = re.sub(r"\s+", " ", " ".join(_parse(html_text).text))
    assert ("with invariance control (capture): the conditions conflicted at 20 of 1800 steps (first at "
            "t = 0.500 s)") in text
    assert "without invariance control: no conflicts" in text


def test_cli_report(tmp_path, short_runs, monkeypatch):
    from zmpguard.cli.main import main
    from zmpguard.runtime import report

    monkeypatch.setattr(report, "_figures", lambda runs: [])  # drawn by the other tests

    a = short_runs[0].save(tmp_path)["npz"]
    b = short_runs[1].save(tmp_path)["npz"]
    r = CliRunner().invoke(main, ["report", str(a), str(b), "-o", str(tmp_path / "r.html"), "--fps", "2",
                                  "--speed", "1", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output.strip().splitlines()[-1])
    assert out["bytes"] == (tmp_path / "r.html").stat().st_size and out["animation_bytes"] > 0
    assert "Animation: 4 frames at 2 fps" in (tmp_path / "r.html").read_text(encoding="utf-8")
    r = CliRunner().invoke(main, ["report", str(tmp_path / "missing.npz")])
    assert r.exit_code == 2


# ------------------------------------------------------------------ in a real browser
@needs_chromium
def test_report_in_chromium_loads_every_image_without_console_errors(tmp_path, report_file):
    n = report_file.read_text(encoding="utf-8").count("<img ")
    p = chromium(tmp_path, report_file, "--dump-dom")
    assert p.returncode == 0, p.stderr[-2000:]
    root = root_attrs(p.stdout)
    assert root.get("data-images-loaded") == f"{n}/{n}" and root.get("data-images") == "ok", root
    assert root.get("data-csp-violations") == "0"
    assert console_lines(p.stderr) == []
    # the same checks catch a broken page: a corrupt image and one from the network
    text = report_file.read_text(encoding="utf-8")
    bad = tmp_path / "bad.html"
    bad.write_text(text.replace("data:image/png;base64,iVBOR", "data:image/png;base64,AAAA", 1)
                   .replace("</footer>", '</footer><img alt="net" src="http://127.0.0.1:9/x.png">', 1),
                   encoding="utf-8")
    p = chromium(tmp_path, bad, "--dump-dom")
    root = root_attrs(p.stdout)
    assert root.get("data-images") == "broken" and root.get("data-images-loaded") == f"{n - 1}/{n + 1}", root
    assert int(root.get("data-csp-violations", "0")) >= 1
    assert any("Content Security Policy" in line for line in console_lines(p.stderr))


@needs_chromium
def test_report_screenshot(tmp_path, report_file):
    shot = tmp_path / "report.png"
    p = chromium(tmp_path, report_file, "--window-size=1000,1400", f"--screenshot={shot}")
    assert p.returncode == 0 and shot.is_file(), p.stderr[-2000:]
    im = Image.open(shot).convert("RGB")
    assert im.size == (1000, 1400)
    a = np.asarray(im).astype(int)
    ink = np.any(a < 200, axis=2)
    assert 0.03 < ink.mean() < 0.6  # text, tables and figures, not a blank or a black page
    # the verdict boxes: a green one (recovered) and a red one (not recovered) near the top
    top = a[:500]
    green = np.all(np.abs(top - np.array([0xf1, 0xfa, 0xf2])) <= 2, axis=2).sum()
    red = np.all(np.abs(top - np.array([0xfd, 0xf1, 0xf1])) <= 2, axis=2).sum()
    assert green > 5000 and red > 5000, (green, red)
