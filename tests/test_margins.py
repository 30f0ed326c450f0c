"""Balance margins: bisection per point x direction x time x law, agreement with `limit`, outputs."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from zmpguard.runtime.batch import push_limit
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.executors import SerialExecutor, open_executor
from zmpguard.runtime.margins import CSV_COLUMNS, bisect_cases, directions, margin_map
from zmpguard.runtime.probes import (check_points, direction_vector, law_scenarios, probe_scenario, pushable_points,
                                     run_probe)
from zmpguard.runtime.simulate import simulate


def test_direction_convention():
    # from +x toward +z; 180 deg is exactly backward (a push from the front)
    assert direction_vector(0) == (1.0, 0.0)
    assert direction_vector(90) == (0.0, 1.0)
    assert direction_vector(180) == (-1.0, 0.0)
    assert direction_vector(270) == (0.0, -1.0)
    ux, uz = direction_vector(30)
    assert (ux, uz) == pytest.approx((math.sqrt(3) / 2, 0.5)) and math.hypot(ux, uz) == pytest.approx(1.0)
    assert directions(4) == [0.0, 90.0, 180.0, 270.0]
    with pytest.raises(ScenarioError, match=r"--directions: 0 is outside \[1"):
        directions(0)


def test_points_exclude_the_stance_foot(h8):
    pts = pushable_points(h8)
    assert {"shoulder", "hip", "head", "swing_heel"} <= set(pts)
    assert not {"heel", "toe", "stance_ankle"} & set(pts) and not any(p.startswith("joint:") for p in pts)
    with pytest.raises(ScenarioError, match="no pushable point 'heel'"):
        check_points(h8, ["heel"])


def test_probe_replaces_the_scenario_pushes(push):
    sc = probe_scenario(push, "hip", 180.0, 12.0, 1.5)
    assert len(sc.pushes) == 1
    p = sc.pushes[0]
    assert (p.point, p.t, p.impulse) == ("hip", 1.5, (-12.0, 0.0))


def test_simulate_points_batched_equal_one_call_per_sample(h8, push):
    # simulate evaluates the points in one mapped C call; it must equal one call per sample bit for bit
    res = simulate(h8, push)
    f = h8.function("points")
    idx = np.flatnonzero(~np.isnan(res.points[:, 0, 0]))
    assert idx.size == 601 and idx[-1] == len(res.t) - 1
    for i in idx[::37]:
        assert np.array_equal(np.reshape(f(res.q[i]), (2, -1), order="F"), res.points[i])


def test_margins_agree_with_push_limit(h8, push):
    # the shoulder push from the front at 2 s: the same bisection as `zmpguard limit`
    mm = margin_map(h8, push, points=["shoulder"], n_directions=2, laws=["weighted", "off"])
    for law, about in (("weighted", 42.9), ("off", 19.4)):  # the scenario keeps a 5 mm ZMP margin
        ref = push_limit(h8, push, 0, law)
        got = mm.limit("shoulder", 180.0, 2.0, law)
        assert got == ref.limit and abs(got - about) < 0.1
        m = next(x for x in mm.margins if x.law == law and x.direction_deg == 180.0)
        assert m.runs == len(ref.runs) and not m.bracket_hit
    assert mm.baseline == {"weighted": True, "off": True}
    # a push from behind (0 deg) tips the robot toward its toe far sooner
    assert mm.limit("shoulder", 0.0, 2.0, "weighted") < 15.0


def test_bracket_is_honest(h8, push):
    # independently of the bisection: the limit recovers, limit + tol does not
    bases = law_scenarios(push, ["weighted"])
    (lim, hit, runs), = bisect_cases(h8, bases, [("head", 135.0, 2.0, "weighted")], hi=100.0, tol=0.5)
    assert not hit and runs >= 8
    assert run_probe(h8, bases["weighted"], "head", 135.0, lim, 2.0)["recovered"]
    assert not run_probe(h8, bases["weighted"], "head", 135.0, lim + 0.5, 2.0)["recovered"]


def test_bracket_hit_and_failing_baseline(h8, push):
    mm = margin_map(h8, push, points=["hip"], n_directions=1, laws=["weighted"], hi=2.0, tol=0.5)
    m, = mm.margins
    assert m.bracket_hit and m.impulse_limit == 2.0 and m.runs == 2
    # with the final posture out of reach in the run's time, nothing recovers, pushed or not
    short = dataclasses.replace(push, duration=1.0)  # stops mid-motion: the final posture is not reached
    mm = margin_map(h8, short, points=["hip"], n_directions=2, laws=["weighted"], times=[0.5])
    assert mm.baseline == {"weighted": False}
    assert all(math.isnan(x.impulse_limit) for x in mm.margins)
    assert mm.to_dict()["margins"][0]["impulse_limit"] is None


def test_results_independent_of_executor_and_chunking(h8, push):
    kw = dict(points=["shoulder", "swing_heel"], n_directions=3, laws=["weighted"], tol=2.0)
    ref = margin_map(h8, push, executor=SerialExecutor(), chunk=6, **kw)
    with open_executor("threads", 2) as ex:
        par = margin_map(h8, push, executor=ex, chunk=1, **kw)
    assert [m.to_dict() for m in par.margins] == [m.to_dict() for m in ref.margins]
    assert par.tasks == 6 and ref.tasks == 1


def test_bad_settings(h8, push):
    with pytest.raises(ScenarioError, match="outside the run"):
        margin_map(h8, push, points=["hip"], times=[7.0])
    with pytest.raises(ScenarioError, match="unknown law"):
        margin_map(h8, push, points=["hip"], laws=["fancy"])
    with pytest.raises(ScenarioError, match="--tol: the bracket width must be > 0"):
        margin_map(h8, push, points=["hip"], tol=0)


@pytest.mark.build
def test_cli_json_csv_and_plot(tmp_path):
    from zmpguard.cli.main import main

    r = CliRunner().invoke(main, ["margins", "humanoid8", "--points", "shoulder", "--directions", "2",
                                  "--law", "weighted", "--tol", "5", "--executor", "serial", "--json",
                                  "--plot", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)  # stdout alone: a cold build logs to stderr
    assert [set(m) >= {"point", "direction_deg", "time", "law", "impulse_limit"} for m in d["margins"]] == [True] * 2
    assert [m["direction_deg"] for m in d["margins"]] == [0.0, 180.0] and d["wall_s"] > 0
    # bisection to 5 N s from [0, 100]: 50 fails, 25 and 37.5 recover, 43.75 fails, 40.625 recovers
    assert d["margins"][1]["impulse_limit"] == 40.625 and d["margins"][1]["runs"] == 7
    with open(tmp_path / "margins_humanoid8.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == 3 and rows[2][:4] == ["shoulder", "180", "2", "weighted"]
    assert (tmp_path / "margins_humanoid8_t2.png").stat().st_size > 10_000


@pytest.mark.build
def test_cli_bad_input_is_one_line():
    from zmpguard.cli.main import main

    for args, what in ((["--points", "nose"], "no pushable point 'nose'"),
                       (["--times", "soon"], "comma-separated numbers"),
                       (["--executor", "gpu"], "unknown executor 'gpu'")):
        r = CliRunner().invoke(main, ["margins", "humanoid8", *args])
        assert r.exit_code == 2 and what in r.output and "Traceback" not in r.output, r.output


def test_polar_plot_draws_on_a_given_axis(h8, push):
    from matplotlib.figure import Figure

    from zmpguard.runtime.margin_plots import polar_margins

    mm = margin_map(h8, push, points=["hip"], n_directions=4, laws=["weighted", "off"], tol=10.0)
    fig = Figure()
    ax = fig.add_subplot(projection="polar")
    assert polar_margins(mm, "hip", ax=ax) is fig
    closed = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 5]
    assert len(closed) == 2  # one closed curve per law (4 directions + the first again)
    assert all(ln.get_ydata()[0] == ln.get_ydata()[-1] for ln in closed)
