"""Monte-Carlo pushes: seeded sampling, Wilson intervals, executor independence, replay, validation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from zmpguard.runtime.errors import DistributionError
from zmpguard.runtime.executors import SerialExecutor, open_executor
from zmpguard.runtime.montecarlo import load_distribution, monte_carlo, replay, sample_push, wilson
from helpers import paper  # noqa: F401  (a fixture: the weighted law's figures below)


def test_wilson_matches_scipy():
    from scipy.stats import binomtest

    for k, n in ((0, 10), (3, 10), (10, 10), (517, 1000), (1, 3)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    assert wilson(0, 10)[1] == pytest.approx(1.959963984540054 ** 2 / (10 + 1.959963984540054 ** 2))
    assert wilson(0, 0) == (0.0, 1.0)


def test_default_distribution(h8, push):
    d = load_distribution(None, h8, push)
    assert "shoulder" in d.points and "heel" not in d.points and sum(d.weights) == pytest.approx(1.0)
    assert d.impulse == ("uniform", (0.0, pytest.approx(0.8 * 76.0, abs=0.5)))
    assert d.time == ("uniform", (pytest.approx(1.2), pytest.approx(3.6)))
    assert d.direction_deg == ("uniform", (0.0, 360.0))


def test_sample_i_is_its_own_seed_sequence_child(h8, push):
    d = load_distribution({"points": ["hip"], "impulse": {"uniform": [0, 50]}}, h8, push)
    a = [sample_push(d, 7, i, 6.0, 1e-3) for i in range(5)]
    assert sample_push(d, 7, 3, 6.0, 1e-3) == a[3]  # depends on (seed, index) alone
    assert sample_push(d, 8, 3, 6.0, 1e-3) != a[3]
    child = np.random.SeedSequence(7).spawn(5)[4]
    rng = np.random.default_rng(child)
    rng.choice(1, p=[1.0])
    assert a[4]["direction_deg"] == rng.uniform(0.0, 360.0) % 360.0
    assert a[4]["impulse"] == rng.uniform(0.0, 50.0)


def test_results_independent_of_executor_and_chunking(h8, push):
    ref = monte_carlo(h8, push, 12, seed=5, laws=["weighted", "off"], executor=SerialExecutor(), chunk=12)
    with open_executor("threads", 2) as ex:
        par = monte_carlo(h8, push, 12, seed=5, laws=["weighted", "off"], executor=ex, chunk=5)
    assert par.records == ref.records and (par.tasks, ref.tasks) == (3, 1)
    assert [r["index"] for r in ref.records] == [i for i in range(12) for _ in range(2)]
    rows = ref.curve("weighted", bins=4)
    assert sum(r["n"] for r in rows) == 12
    assert sum(r["recovered"] for r in rows) == ref.rate("weighted")["recovered"]
    # the same pushes for both laws (paired)
    w = [r for r in ref.records if r["law"] == "weighted"]
    o = [r for r in ref.records if r["law"] == "off"]
    assert [(r["point"], r["impulse"]) for r in w] == [(r["point"], r["impulse"]) for r in o]


def test_replay_reproduces_a_record(h8, paper):
    mc = monte_carlo(h8, paper, 8, seed=11)
    for rec in (next(r for r in mc.records if r["recovered"]), mc.worst("weighted", 1)[0]):
        s, res = replay(h8, paper, 11, rec["index"])
        assert s["impulse"] == rec["impulse"] and s["point"] == rec["point"]
        assert (res.summary["recovered"], res.summary["failure"]) == (rec["recovered"], rec["failure"])
        if rec["recovered"]:  # ran to the end: the summary's fields
            assert res.summary["final_error"] == rec["final_error"] and rec["decided_at"] == paper.duration
        else:  # stopped once it failed: at or after the failure it names
            assert rec["decided_at"] < paper.duration
        assert len(res.scenario.pushes) == 1


def test_agrees_with_the_margin_map(h8, paper):
    # the weighted law's bisected shoulder margin from the front is 42.87 N s (recovered; the
    # scenario keeps a 5 mm ZMP margin), 42.97 is not: the Monte-Carlo verdicts say the same
    d = {"points": ["shoulder"], "direction_deg": 180, "time": 2.0, "impulse": {"choice": [42.87, 42.97]}}
    mc = monte_carlo(h8, paper, 6, seed=0, distribution=d)
    seen = {r["impulse"]: r["recovered"] for r in mc.records}
    assert seen == {42.87: True, 42.97: False}
    zero = monte_carlo(h8, paper, 3, seed=0, distribution={"impulse": 0})
    assert zero.rate("weighted")["rate"] == 1.0  # no push: the scenario recovers


@pytest.mark.parametrize("spec, match", [
    ({"nonsense": 1}, "unknown key"),
    ({"impulse": {"uniform": [5, 1]}}, "impulse.uniform: lower end 5 exceeds upper end 1"),
    ({"impulse": -3}, "impulse: -3 N s is outside"),
    ({"time": {"uniform": [1, 9]}}, "time.uniform: 9 s is outside"),
    ({"direction_deg": {"gauss": [0, 1]}}, "direction_deg: expected a number or one of"),
    ({"impulse": {"normal": [10, -1]}}, "standard deviation must be >= 0"),
    ({"points": ["nose"]}, "points: no pushable point 'nose'"),
    ({"points": {"hip": 0}}, "points.hip: weights must be > 0"),
    ({"time": "soon"}, "time: expected a finite number"),
])
def test_bad_distribution_is_named(h8, push, spec, match):
    with pytest.raises(DistributionError, match=match):
        load_distribution(spec, h8, push)


def test_distribution_files(h8, push, tmp_path):
    ok = tmp_path / "d.yaml"
    ok.write_text("points: {shoulder: 3, head: 1}\ntime: {choice: [1.5, 2.5]}\n")
    d = load_distribution(ok, h8, push)
    assert d.points == ("shoulder", "head") and d.weights == (0.75, 0.25) and d.time == ("choice", (1.5, 2.5))
    assert load_distribution(d.to_dict(), h8, push) == d
    bad = tmp_path / "bad.yaml"
    bad.write_text("impulse: [1, 2\n")
    with pytest.raises(DistributionError, match="is not valid YAML"):
        load_distribution(bad, h8, push)
    big = tmp_path / "big.yaml"
    big.write_text("#" * 70_000)
    with pytest.raises(DistributionError, match="at most 65,536 bytes"):
        load_distribution(big, h8, push)
    with pytest.raises(DistributionError, match="no such distribution file"):
        load_distribution(tmp_path / "missing.yaml", h8, push)


@pytest.mark.build
def test_cli_json_replay_and_errors(tmp_path):
    from zmpguard.cli.main import main

    r = CliRunner().invoke(main, ["montecarlo", "humanoid8", "--samples", "6", "--seed", "2", "--executor", "serial",
                                  "--json", "--plot", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert list(d["recovery"]) == ["capture"]  # the bundled one_leg_push's law
    rate = d["recovery"]["capture"]
    assert rate["n"] == 6 and rate["ci"][0] <= rate["rate"] <= rate["ci"][1]
    assert sum(b["n"] for b in d["curve"]["capture"]) == 6 and d["seed"] == 2
    assert (tmp_path / "montecarlo_humanoid8.png").stat().st_size > 10_000
    assert len((tmp_path / "montecarlo_humanoid8.csv").read_text().splitlines()) == 7
    if d["worst"]["capture"]:
        w = d["worst"]["capture"][0]
        r = CliRunner().invoke(main, ["montecarlo", "humanoid8", "--seed", "2", "--replay", str(w["index"]), "--json"])
        assert r.exit_code == 0, r.output
        rep = json.loads(r.stdout)
        assert rep["push"]["impulse"] == w["impulse"] and rep["summary"]["recovered"] is False
    bad = tmp_path / "bad.yaml"
    bad.write_text("impulse: {uniform: [9, 1]}\n")
    for args, what in ((["--samples", "3", "--distribution", str(bad)], "impulse.uniform: lower end 9"),
                       ([], "give --samples N"),
                       (["--samples", "3", "--executor", "dask=bogus://x"], "cannot reach a Dask scheduler at bogus://x")):
        r = CliRunner().invoke(main, ["montecarlo", "humanoid8", *args])
        assert r.exit_code == 2 and what in r.output and "Traceback" not in r.output, r.output


def test_never_worse_separates_nominal_recoveries_past_a_joint_limit(h8, push):
    """Seed 11, sample 995 (8.7 N s down at the swing ankle): nominal control 'recovers' only by
    straightening the swing knee 0.08 rad past its stop. Law (17) holds the knee at its limit; before the
    limbs' ground-clearance rows its swing toe then touched the ground, now it recovers within every
    limit. The paired count tells a recovery past a limit from one within them (records below)."""
    from zmpguard.runtime.studies.montecarlo import MonteCarlo

    s_w, r_w = replay(h8, push, 11, 995, law="weighted")
    s_o, r_o = replay(h8, push, 11, 995, law="off")
    assert r_w.summary["recovered"] and r_w.summary["limits_crossed_at"] is None
    assert r_o.summary["recovered"] and r_o.summary["limits_crossed_at"] is not None
    assert "swing_knee" in r_o.summary["joints_outside_limits"]
    recs = [{"index": 995, "law": "weighted", "recovered": False, "limits_crossed_at": None, "impulse": 8.7},
            {"index": 995, "law": "off", "recovered": True, "limits_crossed_at": 2.4, "impulse": 8.7},
            {"index": 7, "law": "weighted", "recovered": False, "limits_crossed_at": None, "impulse": 3.0},
            {"index": 7, "law": "off", "recovered": True, "limits_crossed_at": None, "impulse": 3.0}]
    mc = MonteCarlo("humanoid8", "one_leg_push", 11, 2, ["weighted", "off"], load_distribution(None, h8, push), recs)
    assert mc.never_worse("weighted") == {"worse": [7, 995], "worse_within_limits": [7], "off_recovered_past_limits": 1}
    assert mc.to_dict()["never_worse"]["weighted"]["worse_within_limits"] == [7]
