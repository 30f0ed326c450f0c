"""Correctness of the benchmark implementations (no timing is asserted)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from zmpguard.runtime import bench as B
from zmpguard.runtime.bench_numpy import NumpyClosedLoop


@pytest.fixture(scope="module")
def setup():
    from zmpguard.runtime.library import load_build

    build = load_build("humanoid8")
    S = B._Scenario(build)
    xp, lg = B._whole(build, S)
    return build, S, xp, lg


def _check(obj, build, S, xp, lg, k0, m):
    X, L, _ = B._reference_run(obj.step, obj.impulse, S, xp[:, k0], k0, m, m)
    c = B._compare("x", X, L, xp[:, k0:k0 + m + 1], lg[:, k0:k0 + m], 1e-9)
    assert c["max_state_err"] < 1e-9 and c["max_zmp_err"] < 1e-9 and c["modes_equal"], c
    # the full log (qdd, u, u_nom, v) agrees too
    assert np.allclose(L, lg[:, k0:k0 + m].T, rtol=1e-9, atol=1e-7)
    return c


def test_numpy_matches_compiled_from_start(setup):
    build, S, xp, lg = setup
    _check(NumpyClosedLoop(build.description, build.param_layout), build, S, xp, lg, 0, 30)


def test_numpy_matches_compiled_across_push(setup):
    build, S, xp, lg = setup
    k = min(S.pushes)
    c = _check(NumpyClosedLoop(build.description, build.param_layout), build, S, xp, lg, k - 5, 40)
    assert c["corrective_steps"] > 0  # the window exercises the corrective law


def test_numpy_impulse_matches_compiled(setup):
    build, S, xp, _ = setup
    ref = NumpyClosedLoop(build.description, build.param_layout)
    n = build.n
    x = xp[:, 1000]
    for F in S.pushes.values():
        want = np.ravel(build.function("impulse")(x[:n], x[n:2 * n], F))
        assert np.allclose(ref.impulse(x[:n], x[n:2 * n], F), want, atol=1e-11)


def test_pinocchio_matches_compiled(setup):
    pytest.importorskip("pinocchio")
    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.bench_pinocchio import PinocchioClosedLoop

    build, S, xp, lg = setup
    obj = PinocchioClosedLoop(load_description(build.description).to_urdf(), build.description, build.param_layout)
    _check(obj, build, S, xp, lg, 0, 30)
    c = _check(obj, build, S, xp, lg, min(S.pushes) - 5, 40)
    assert c["corrective_steps"] > 0


def test_python_loops_reproduce_whole_trajectory(setup):
    build, S, xp, lg = setup
    X, L = B._python_loop(build, S)
    assert np.array_equal(X, xp.T) and np.array_equal(L, lg.T)
    run, X2, L2 = B._python_loop_prebound(build, S)
    run()
    assert np.array_equal(X2, xp.T) and np.array_equal(L2, lg.T)


def test_chain_description_builds_a_valid_robot():
    from zmpguard.codegen.description import load_description

    d = load_description(B.chain_description(4))
    assert d.n_dof == 4 and abs(d.total_mass - 10.5) < 1e-12


def test_bench_cli_quick_json(monkeypatch):
    from click.testing import CliRunner

    from zmpguard.cli import cmd_bench
    from zmpguard.cli.main import main

    # a tiny configuration so that the test stays fast (no 8-link chain, short runs)
    monkeypatch.setattr(cmd_bench, "_TEST_CONFIG", {
        "repeats": 2, "step_calls": 500, "ref_steps": 12, "check_steps": 10, "interp_steps": 20,
        "chains": (1,), "chain_steps": 200, "portrait_repeats": 1, "new_process": False,
        "cold_robots": ["single_joint"],
    })
    res = CliRunner().invoke(main, ["bench", "--quick", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout.strip().splitlines()[-1])
    for key in ("closed_loop_step_us", "controller_step_us", "whole_sim_s", "python_loop_ratio",
                "speedup_vs_numpy", "warm_load_s", "phase_portrait_s"):
        assert isinstance(data[key], float) and data[key] > 0, key
    assert "speedup_vs_pinocchio" in data and (data["speedup_vs_pinocchio"] is None
                                               or data["speedup_vs_pinocchio"] > 0)
    assert "cold_build_s" in data  # null here: the tiny run cold-builds single_joint only
    assert data["cold_build"]["single_joint"]["wall"]["median"] > 0
    assert data["all_checks_ok"] is True
    assert {t["key"] for t in data["targets"]} >= {"closed_loop_step_us", "python_loop_ratio"}
