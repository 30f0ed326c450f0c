"""Batch runs and the push-limit search."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from zmpguard.runtime.batch import push_limit, scale_push, simulate_many
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.library import load_build
from zmpguard.runtime.scenario import load_scenario
from zmpguard.runtime.simulate import simulate


@pytest.fixture(scope="module")
def single(build_root):
    return load_build("single_joint", build_root=build_root)


@pytest.fixture(scope="module")
def scenario(single):
    return load_scenario("single_joint_push", single.joint_names, single.point_names, tuple(single.support))


def test_scale_push_keeps_direction(scenario):
    s = scale_push(scenario, 1, 2.0)
    assert s.pushes[1].impulse == pytest.approx((-2.0, 0.0))
    assert s.pushes[0] == scenario.pushes[0]
    with pytest.raises(ScenarioError, match="no push 5"):
        scale_push(scenario, 5, 1.0)


def test_simulate_many_equals_one_by_one(single, scenario):
    scs = [scale_push(scenario, 0, m) for m in (0.1, 0.3, 0.5, 0.2)]
    many = simulate_many(single, scs, threads=2)
    for sc, res in zip(scs, many):
        one = simulate(single, sc)
        np.testing.assert_array_equal(res.q, one.q)
        assert res.summary["recovered"] == one.summary["recovered"]


def test_push_limit_brackets_the_verdict(single, scenario):
    sc = scenario.with_pushes(scenario.pushes[:1])
    for law in ("nearest", "off"):
        lim = push_limit(single, sc, 0, law=law, hi=2.0, tol=0.01)
        assert not lim.bracket_hit and 0 < lim.limit < 2.0
        assert simulate(single, scale_push(sc.with_law(law), 0, lim.limit)).summary["recovered"]
        assert not simulate(single, scale_push(sc.with_law(law), 0, lim.limit + lim.tol)).summary["recovered"]
        if law == "off":
            off = lim.limit
        else:
            ic = lim.limit
    assert ic > 1.3 * off  # invariance control recovers clearly larger pushes


def test_cli_limit_json(single, monkeypatch, tmp_path):
    from zmpguard.cli.main import main

    monkeypatch.setenv("ZMPGUARD_BUILD_DIR", str(single.path.parent))
    r = CliRunner().invoke(main, ["limit", "single_joint", "--max", "1.5", "--tol", "0.05", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output.strip().splitlines()[-1])
    laws = {x["law"]: x["limit"] for x in d["limits"]}
    assert set(laws) == {"nearest", "off"} and laws["nearest"] > 0.3
    # the scenario's second push (-0.3 N s) alone already tips the nominal robot
    assert laws["off"] is None
