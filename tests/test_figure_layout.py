"""No label of a bundled figure is clipped or overlaps another (issue 30: the margins polar figure
clipped its legends and its panels' titles sat on the 90 deg labels).

Each figure is drawn with Agg and its text inspected by bounding box: titles, the suptitle, axis
labels, legends (the axes' and the figure's) and the tick labels inside the view limits must lie
inside the figure; titles, axis labels and legends must not overlap one another, and a title or a
legend must not overlap its own axes' tick labels. The study figures are drawn from small stand-in
results (the plot functions read only these attributes), the run figures from a single-joint run.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from zmpguard.runtime.studies.margin_plots import margins_figure, montecarlo_figure, polar_margins


def layout_problems(fig) -> list[str]:
    """What is clipped or overlaps in ``fig`` (an empty list when the layout is clean)."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    items = []
    if fig._suptitle is not None and fig._suptitle.get_text():
        items.append(("suptitle", fig._suptitle.get_window_extent(r)))
    for i, leg in enumerate(fig.legends):
        items.append((f"fig.legend{i}", leg.get_window_extent(r)))
    for i, ax in enumerate(fig.axes):
        for name, t in (("title", ax.title), ("xlabel", ax.xaxis.label), ("ylabel", ax.yaxis.label)):
            if t.get_text() and t.get_visible():
                items.append((f"ax{i}.{name}", t.get_window_extent(r)))
        if ax.get_legend() is not None:
            items.append((f"ax{i}.legend", ax.get_legend().get_window_extent(r)))
        if ax.name == "rectilinear":  # tick labels outside the view limits are not drawn
            (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
            ticks = [t for t in ax.get_xticklabels() if x0 <= t.get_position()[0] <= x1]
            ticks += [t for t in ax.get_yticklabels() if y0 <= t.get_position()[1] <= y1]
        else:
            ticks = ax.get_xticklabels() + ax.get_yticklabels()
        items += [(f"ax{i}.tick {t.get_text()!r}", t.get_window_extent(r)) for t in ticks
                  if t.get_text() and t.get_visible()]
    out = [f"{n} clipped: {tuple(round(v) for v in b.bounds)} in {round(W)} x {round(H)}"
           for n, b in items if b.x0 < -0.5 or b.y0 < -0.5 or b.x1 > W + 0.5 or b.y1 > H + 0.5]
    labels = [(n, b) for n, b in items if ".tick" not in n]
    out += [f"{n1} overlaps {n2}" for (n1, b1), (n2, b2) in itertools.combinations(labels, 2) if b1.overlaps(b2)]
    out += [f"{n1} overlaps {n2}" for n1, b1 in labels if n1.endswith(("title", "legend"))
            for n2, b2 in items if ".tick" in n2 and n2.split(".")[0] == n1.split(".")[0] and b1.overlaps(b2)]
    return out


class _MarginMap:
    """What the margins figures read of a :class:`~zmpguard.runtime.studies.margins.MarginMap`."""

    robot, scenario, tol = "humanoid8", "one_leg_push", 0.5
    times = [2.0]
    laws = ["weighted", "nearest", "min-norm", "off"]
    points = ["shoulder", "hip", "head", "swing_heel"]

    def curve(self, point, t, law):
        d = np.arange(0.0, 360.0, 30.0)
        return d, 20.0 + 10.0 * np.cos(np.radians(d)) + self.laws.index(law)


def _montecarlo():
    """What the Monte-Carlo figures read of a study: laws, binned rates, the pushes."""
    rng = np.random.default_rng(0)
    d, m = rng.uniform(0, 360, 200), rng.uniform(0, 50, 200)
    return SimpleNamespace(
        robot="humanoid8", samples=200, laws=["weighted", "off"],
        curve=lambda law: [{"lo": a, "hi": a + 5.0, "n": 10, "rate": 1.0 - a / 50, "ci": (0.8 - a / 50, 1.0 - a / 60)}
                           for a in range(0, 50, 5)],
        records=[{"law": law, "direction_deg": float(a), "impulse": float(i), "recovered": bool(i < 25)}
                 for law in ("weighted", "off") for a, i in zip(d, m)])


def test_the_checker_finds_a_clipped_legend_and_an_overlap():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3))
    ax = fig.add_subplot(projection="polar")
    ax.plot([0, 1], [1, 2], label="a")
    ax.legend(loc="lower left", bbox_to_anchor=(-0.1, -0.3))  # the old placement, pushed further out
    ax.set_title("a title")  # on the 90 deg label without a pad
    problems = layout_problems(fig)
    assert any("legend clipped" in p for p in problems) and any(p.startswith("ax0.title") for p in problems), problems


@pytest.mark.parametrize("name, make", [
    ("margins_figure", lambda: margins_figure(_MarginMap())),
    ("margins_figure, one point", lambda: margins_figure(type("OnePoint", (_MarginMap,), {"points": ["hip"]})())),
    ("polar_margins", lambda: polar_margins(_MarginMap(), "shoulder")),
    ("montecarlo_figure", lambda: montecarlo_figure(_montecarlo())),
])
def test_study_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []


def test_run_figures_have_no_clipped_or_overlapping_labels(build_root):
    from zmpguard.runtime import load_build, load_scenario
    from zmpguard.runtime.running.simulate import simulate
    from zmpguard.runtime.views.plots import plot_joints, plot_mode, plot_snapshots, plot_zmp

    b = load_build("single_joint", build_root=build_root)
    sc = load_scenario("single_joint_push", b.joint_names, b.point_names, b.support)
    with_ic, without_ic = simulate(b, sc), simulate(b, sc.with_law("off"))
    figures = {"zmp": plot_zmp(with_ic, without_ic), "joints": plot_joints(with_ic, without_ic),
               "mode": plot_mode(with_ic), "snapshots": plot_snapshots(with_ic, b.segments, without_ic)}
    problems = {k: layout_problems(f) for k, f in figures.items()}
    assert not any(problems.values()), problems


def test_phase_figures_have_no_clipped_or_overlapping_labels(build_root):
    from zmpguard.runtime import load_build
    from zmpguard.runtime.studies import phase
    from zmpguard.runtime.studies.phase_plots import equilibrium_figure, portrait_figure, switching_figure

    sj = load_build("single_joint", build_root=build_root)
    sw = phase.switched_boundedness(sj, -0.1, 0.1, 0.0, grid=7, horizon=1.0)
    left = phase.portrait(sj, -0.1, grid=5, horizon=1.0, box=sw.box)
    right = phase.portrait(sj, 0.1, grid=5, horizon=1.0, box=sw.box)
    figures = {"portrait": portrait_figure(left), "switching": switching_figure(left, right, sw),
               "equilibrium": equilibrium_figure(sj, phase.equilibria(sj, -0.1)[0][0])}
    problems = {k: layout_problems(f) for k, f in figures.items()}
    assert not any(problems.values()), problems
