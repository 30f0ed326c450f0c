"""Figures: no backend switching, ``ax=``/``fig=`` honoured, labels that do not
mislead (single-run titles, push labels, bounds named, clipped diverging runs,
direction arrows, units on the slice)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from zmpguard.runtime.batch import scale_push
from zmpguard.runtime.library import load_build
from zmpguard.runtime.scenario import load_scenario
from zmpguard.runtime.simulate import simulate


@pytest.mark.heavy
def test_importing_plot_modules_keeps_the_backend():
    code = ("import json, matplotlib; matplotlib.use('svg'); "
            "import zmpguard.runtime.plots, zmpguard.runtime.phase_plots, zmpguard.runtime.figures; "
            "print(json.dumps(matplotlib.get_backend()))")
    env = {k: v for k, v in __import__("os").environ.items() if k != "MPLBACKEND"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    assert json.loads(out).lower() == "svg"


@pytest.fixture(scope="module")
def runs(build_root):
    b = load_build("single_joint", build_root=build_root)
    sc = load_scenario("single_joint_push", b.joint_names, b.point_names, b.support)
    big = scale_push(sc, 0, 3.0)  # the nominal run diverges to tens of metres of ZMP
    return b, simulate(b, sc), simulate(b, big), simulate(b, big.with_law("off"))


def test_plots_draw_into_a_given_axes(runs):
    from zmpguard.runtime.plots import plot_joints, plot_mode, plot_snapshots, plot_zmp

    b, res, _, _ = runs
    fig = Figure()
    a1, a2, a3 = fig.subplots(3)
    assert plot_zmp(res, ax=a1) is fig and plot_mode(res, ax=a2) is fig
    assert plot_snapshots(res, b.segments, ax=a3) is fig
    assert a1.get_lines() and a2.get_lines() and a3.get_lines()
    assert len(fig.axes) == 3  # nothing added beside the given axes
    g = Figure()
    assert plot_joints(res, fig=g) is g and len(g.axes) == 1


def test_labels_do_not_mislead(runs):
    from zmpguard.runtime.plots import plot_snapshots, plot_zmp

    b, res, _, _ = runs
    ax = plot_zmp(res).axes[0]
    texts = [t.get_text() for t in ax.texts]
    assert any("N s at tip" in t for t in texts)  # push labelled with size and point
    assert any(t.startswith("heel side") for t in texts) and any(t.startswith("toe side") for t in texts)
    title = plot_snapshots(res, b.segments).axes[0].get_title()
    assert "grey" not in title and "black" not in title and "with invariance control" in title
    snap = plot_snapshots(res, b.segments).axes[0]
    y_lo, y_hi = snap.get_ylim()
    times = [t for t in snap.texts if t.get_gid() == "snapshot_time"]
    assert times and all(y_lo < t.get_position()[1] < y_hi for t in times)  # inside, clear of the ticks


def test_diverging_run_is_clipped_and_marked(runs):
    from zmpguard.runtime.plots import plot_zmp

    _, _, w, wo = runs
    assert np.nanmax(np.abs(wo.zmp)) > 5.0
    ax = plot_zmp(w, wo).axes[0]
    lo, hi = ax.get_ylim()
    y_l, y_u = w.scenario.bounds
    width = y_u - y_l
    assert lo == pytest.approx(y_l - 1.5 * width) and hi == pytest.approx(y_u + 1.5 * width)
    assert any(t.get_gid() == "clip_note" and "without reaches" in t.get_text() for t in ax.texts)
    assert any(ln.get_gid() == "clipped" for ln in ax.get_lines())


def test_phase_portrait_has_direction_arrows(build_root):
    from zmpguard.runtime import phase
    from zmpguard.runtime.phase_plots import portrait_figure

    b = load_build("single_joint", build_root=build_root)
    p = phase.portrait(b, 0.05, grid=5, horizon=0.5)
    fig = Figure()
    ax = fig.add_subplot()
    assert portrait_figure(p, ax=ax) is fig
    arrows = [c for c in ax.texts if c.get_gid() == "direction"]
    assert len(arrows) >= p.traj.shape[2] // 2
    # each arrow points along its trajectory: from the sample before to the one after
    a = arrows[0]
    (x1, y1), (x0, y0) = a.xy, a.xyann
    assert (x1, y1) != (x0, y0)


@pytest.mark.build
def test_slice_has_units_and_names_the_held_joints(build_root):
    from zmpguard.runtime import phase
    from zmpguard.runtime.phase_plots import slice_figure

    b = load_build("humanoid8", build_root=build_root)
    eq, _ = phase.equilibrium_near(b, 0.15)
    ax = slice_figure(phase.slice_field(b, eq, grid=7)).axes[0]
    assert ax.get_xlabel().endswith("(rad)") and ax.get_ylabel().endswith("(rad/s)")
    assert any("other 7 joints are held at the equilibrium" in t.get_text() for t in ax.texts)
