"""Correctness of the benchmark package (no timing is asserted)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from zmpguard.bench import SECTIONS, chain_description, config_for, parse_setting, run_bench, tree_description
from zmpguard.bench.common import Scenario, compare, fit_exponent, reference_run
from zmpguard.bench.numpy_ref import NumpyClosedLoop
from zmpguard.bench.registry import UnknownSectionError, resolve
from zmpguard.bench.scenario import python_loop, python_loop_prebound, whole
from helpers import flat


@pytest.fixture(scope="module")
def setup():
    from zmpguard.runtime.library import load_build

    build = load_build("humanoid8")
    S = Scenario(build, "one_leg_push_paper")  # the paper's law, which the references implement
    xp, lg = whole(build, S)
    return build, S, xp, lg


def _check(obj, build, S, xp, lg, k0, m):
    X, L, _ = reference_run(obj.step, obj.impulse, S, xp[:, k0], k0, m, m)
    c = compare("x", X, L, xp[:, k0:k0 + m + 1], lg[:, k0:k0 + m], 1e-9)
    assert c["max_state_err"] < 1e-9 and c["max_zmp_err"] < 1e-9 and c["modes_equal"], c
    # the full log (qdd, u, u_nom, v) agrees too, up to the entries the reference forms (the
    # capture point and the failure criterion that follow are checked in test_failure.py)
    assert np.allclose(L, lg[:L.shape[1], k0:k0 + m].T, rtol=1e-9, atol=1e-7)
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
        want = flat(build.function("impulse")(x[:n], x[n:2 * n], F))
        assert np.allclose(ref.impulse(x[:n], x[n:2 * n], F), want, atol=1e-11)


@pytest.mark.pinocchio
def test_pinocchio_matches_compiled(setup):
    pytest.importorskip("pinocchio")
    from zmpguard.bench.pinocchio_ref import PinocchioClosedLoop
    from zmpguard.codegen.description import load_description

    build, S, xp, lg = setup
    obj = PinocchioClosedLoop(load_description(build.description).to_urdf(), build.description, build.param_layout)
    _check(obj, build, S, xp, lg, 0, 30)
    c = _check(obj, build, S, xp, lg, min(S.pushes) - 5, 40)
    assert c["corrective_steps"] > 0


def test_python_loops_reproduce_whole_trajectory(setup):
    build, S, xp, lg = setup
    X, L = python_loop(build, S)
    assert np.array_equal(X, xp.T) and np.array_equal(L, lg.T)
    m = 300  # each step's buffer holds 620 kB of work (the pushes: python_loop above)
    run, X2, L2 = python_loop_prebound(build, S, m)
    run()
    assert X2.shape == (m + 1, 3 * S.n) and np.array_equal(X2, xp.T[:m + 1]) and np.array_equal(L2, lg.T[:m])


def test_chain_description_builds_a_valid_robot():
    from zmpguard.codegen.description import load_description

    d = load_description(chain_description(4))
    assert d.n_dof == 4 and abs(d.total_mass - 10.5) < 1e-12


def test_tree_description_is_a_binary_tree():
    from zmpguard.codegen.description import load_description

    d = load_description(tree_description(7))
    assert d.n_dof == 7 and abs(d.total_mass - 10.5) < 1e-12
    parents = {lk.name: lk.parent for lk in d.links[1:]}
    assert parents == {"link1": "foot", "link2": "link1", "link3": "link1", "link4": "link2", "link5": "link2",
                       "link6": "link3", "link7": "link3"}


def test_fit_exponent_recovers_a_power_law():
    n = np.array([2, 4, 8, 16, 32])
    assert fit_exponent(n, 3.0 * n ** 2.5) == pytest.approx(2.5, abs=1e-12)
    assert fit_exponent([1], [1]) is None


def test_registry_resolves_requirements_in_order():
    names = [s.name for s in resolve(["references"])]
    assert names == ["scenario", "references"]
    assert "scaling" not in [s.name for s in resolve(None)]  # on demand only
    assert {"step", "scenario", "references", "peer", "spread"} <= set(SECTIONS)
    with pytest.raises(UnknownSectionError, match="choose from"):
        resolve(["nope"])


def test_config_overrides_and_settings():
    assert config_for(True)["repeats"] == 3 and config_for(False)["repeats"] == 7
    assert parse_setting("chains=[1, 2]") == ("chains", (1, 2))
    assert parse_setting("tol=1e-9") == ("tol", 1e-9)
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_setting("repeats")
    with pytest.raises(KeyError, match="unknown bench setting"):
        config_for(False, {"repeatz": 1})


def test_real_time_factor_follows_the_scenario():
    """single_joint's scenario is 3 s: the real-time factors use its duration and dt."""
    R = run_bench("single_joint", quick=True, sections=["step", "scenario"],
                  config={"repeats": 2, "step_calls": 200})
    sc = R["scenario"]
    assert sc["duration_s"] == pytest.approx(sc["n_steps"] * sc["dt"])
    assert R["whole_sim_rtf"] == pytest.approx(sc["duration_s"] / R["whole_sim_s"])
    assert R["closed_loop_rtf"] == pytest.approx(sc["dt"] * 1e6 / R["closed_loop_step_us"])
    from zmpguard.bench import format_table

    table = format_table(R)
    rtf_line = [ln for ln in table.splitlines() if "compiled (C calls" in ln][0]
    assert f"{sc['duration_s'] / R['whole_sim']['median']:8.0f}x" in rtf_line
    assert R["sections"] == ["step", "scenario"] and "numpy" not in R


@pytest.mark.build
def test_bench_cli_sections_json():
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    args = ["bench", "--quick", "--json", "--section", "step,references,builds,portrait,chains",
            "--set", "repeats=2", "--set", "step_calls=500", "--set", "ref_steps=12", "--set", "check_steps=10",
            "--set", "interpreter=false", "--set", "chains=[1]", "--set", "chain_steps=200",
            "--set", "portrait_repeats=1", "--set", "new_process=false", "--set", "cold_robots=[single_joint]"]
    res = CliRunner().invoke(main, args)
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
    assert data["sections"] == ["step", "scenario", "references", "builds", "portrait", "chains"]
    assert {t["key"] for t in data["targets"]} >= {"closed_loop_step_us", "python_loop_ratio"}
    assert "speedup_vs_pinocchio_cpp" not in data  # the peer section did not run
    # the interpreter reference is left out here: its symbolic closed loop of humanoid8 holds ~3.8 GB
    assert data["interpreter"] == {"skipped": "--set interpreter=false"} and data["speedup_vs_interpreter"] is None


@pytest.mark.slow
def test_bench_interpreter_reference_matches_the_compiled_loop():
    """On demand: the CasADi interpreter reference (about 3.8 GB for humanoid8's symbolic closed loop)."""
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    res = CliRunner().invoke(main, ["bench", "--quick", "--json", "--section", "references", "--set", "repeats=1",
                                    "--set", "ref_steps=12", "--set", "check_steps=10", "--set", "interp_steps=20",
                                    "--set", "new_process=false"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout.strip().splitlines()[-1])
    assert data["interpreter"]["ok"] is True and data["speedup_vs_interpreter"] > 1


def test_bench_cli_rejects_bad_sections_and_settings():
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    for args, msg in ((["--section", "nope"], "unknown bench section"), (["--set", "repeatz=1"], "unknown bench setting"),
                      (["--set", "repeats"], "KEY=VALUE")):
        res = CliRunner().invoke(main, ["bench", *args])
        assert res.exit_code == 2 and msg in res.output, res.output
        assert "Traceback" not in res.output


class _Loaded(Exception):
    """Raised by the stand-in for ``Context.load``: which robot a section asked for."""


def _record_loads(monkeypatch):
    from zmpguard.bench.context import Context

    def load(self, robot):
        raise _Loaded(robot)

    def build(self):
        raise AssertionError(f"the planar build of {self.robot} was asked for")

    monkeypatch.setattr(Context, "load", load)
    monkeypatch.setattr(Context, "build", build)


@pytest.mark.parametrize("section", ["spatial", "spatial_peer", "tail"])
def test_3d_sections_take_a_3d_robot_from_robot(monkeypatch, tmp_path, section):
    """``zmpguard bench --robot g1 --section spatial`` runs on g1 (it ran talos3d, and first built g1
    as a planar robot, which failed); their own setting wins. Nothing is built or compiled: loading
    a build is replaced by a probe, and so is the C++ peer's compile."""
    import types

    import zmpguard.bench.peer as peer
    import zmpguard.bench.peer3d as peer3d

    _record_loads(monkeypatch)
    tc = types.SimpleNamespace(to_dict=lambda: {})
    monkeypatch.setattr(peer, "toolchain", lambda native=False: tc)
    monkeypatch.setattr(peer3d, "compile_peer3d", lambda root, tc: (None, {"key": "k", "compile_s": 0.0, "cached": True}))
    setting = {"spatial": "spatial_robot", "spatial_peer": "spatial_peer_robot", "tail": "tail_spatial_robot"}[section]
    for robot, config, want in (("g1", {}, "g1"), ("g1", {setting: "talos3d"}, "talos3d")):
        with pytest.raises(_Loaded) as exc:
            run_bench(robot, quick=True, sections=[section], build_root=tmp_path, config=config)
        assert exc.value.args[0] == want
    assert list(tmp_path.iterdir()) == []


def test_3d_sections_of_a_planar_robot_use_talos3d():
    from zmpguard.bench.context import DEFAULT_SPATIAL_ROBOT, Context

    for robot, cfg, want in (("humanoid8", {"spatial_robot": None}, DEFAULT_SPATIAL_ROBOT),
                             ("g1", {"spatial_robot": None}, "g1"),
                             ("humanoid8", {"spatial_robot": "mini3d"}, "mini3d")):
        ctx = Context(robot=robot, quick=True, cfg=cfg)
        assert ctx.spatial_robot("spatial_robot") == want
    assert Context(robot="humanoid8", quick=True, cfg={}).kind == "planar"
    assert Context(robot="g1", quick=True, cfg={}).kind == "spatial"


def test_bench_refuses_planar_sections_for_a_3d_robot_in_one_line(tmp_path):
    from click.testing import CliRunner

    from zmpguard.cli.main import main
    from zmpguard.runtime.errors import KindError

    with pytest.raises(KindError, match=r"g1 is a spatial \(3-D\) robot.*sections step are for planar") as exc:
        run_bench("g1", quick=True, sections=["step", "spatial"], build_root=tmp_path)
    assert "--section builds,spatial,spatial_peer,tail" in str(exc.value)
    for args in (["--section", "step,tail"], []):  # the default sections are planar
        res = CliRunner().invoke(main, ["bench", "--robot", "g1", "--build-root", str(tmp_path), *args])
        assert res.exit_code == 2 and "is a spatial (3-D) robot" in res.output, res.output
        assert len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output
    assert list(tmp_path.iterdir()) == []


def test_tail_summary_separates_the_preempted_blocks():
    """The tail's unpreempted figures leave out the calls of blocks that saw a context switch: a
    slow call there sets p99.9 and the maximum of all calls, not the unpreempted ones."""
    from zmpguard.bench.tail import _summary

    t = np.full(4000, 1e-6)
    t[::7] = 1.1e-6
    pre = np.zeros(4000, bool)
    pre[1000:1100] = True
    t[1000:1010] = 5e-3  # a time slice of another job inside the preempted block
    s = _summary(t, pre)
    assert s["median_us"] == pytest.approx(1.0) and s["max_us"] == pytest.approx(5000.0)
    assert s["p999_us"] == pytest.approx(5000.0) and s["p999_over_median"] == pytest.approx(5000.0)
    assert s["unpreempted_share"] == pytest.approx(0.975)
    assert s["p999_unpreempted_us"] == pytest.approx(1.1) and s["max_unpreempted_us"] == pytest.approx(1.1)
    assert s["p999_over_median_unpreempted"] == pytest.approx(1.1)
    few = _summary(t[:500], pre[:500])  # under a thousand clean calls a p99.9 says nothing
    assert few["p999_unpreempted_us"] is None and few["unpreempted_share"] == 1.0
    assert "unpreempted_share" not in _summary(t)


def test_tail_block_is_the_rendering_of_tail_json():
    """docs/performance.md's tail block has one source: benchmarks/tail.json, the file the tail section
    wrote (zmpguard.bench.tail.tail_markdown renders it; files only, no timing); the file holds a
    record per state of both robots and the machine's row."""
    from pathlib import Path

    from zmpguard.bench.speed_table import readme_block
    from zmpguard.bench.tail import CLOCK_ONLY, MACHINE, TAIL_BEGIN, TAIL_END, tail_markdown, tail_records

    root = Path(__file__).resolve().parents[1]
    R = json.loads((root / "benchmarks" / "tail.json").read_text())
    text = (root / "docs" / "performance.md").read_text()
    block = readme_block(text, TAIL_BEGIN, TAIL_END)
    assert block == tail_markdown(R)
    recs = {(robot, label): v for robot, label, v in tail_records(R)}
    assert (MACHINE, CLOCK_ONLY) in recs and {robot for robot, _ in recs} >= {"humanoid8", "talos3d"}
    assert all(v["calls"] >= 1000 and v["median_us"] > 0 for v in recs.values())


def test_tail_clock_alone_and_interrupts(tmp_path):
    """The tail's machine row: the harness times an empty function the same way (no build; each call's
    time is the clock's and the machine's, far below a controller step's microseconds), and the
    pinned CPU's interrupt count (``/proc/interrupts``) only grows; the share of calls an interrupt
    lands in at a rate r is 1 - exp(-r t)."""
    from zmpguard.bench.tail import _interrupt_share, cpu_interrupts, tail_samples

    cpu = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0
    i0 = cpu_interrupts(cpu)
    empty = np.zeros(0)
    t, pre = tail_samples(None, empty, empty, empty, 5000, tmp_path, block=50)
    assert t.shape == pre.shape == (5000,) and np.median(t) < 2e-6
    i1 = cpu_interrupts(cpu)
    if i0 is not None:
        assert i1 >= i0
    assert cpu_interrupts(None) is None and cpu_interrupts(10 ** 6) is None
    share = _interrupt_share([1000.0, 1.0], 1e-3)
    assert share["interrupts_per_s"] == 1000.0 and share["interrupted_share"] == pytest.approx(1 - np.exp(-1.0))
    assert _interrupt_share([0.0, 0.0], 1e-3)["interrupted_share"] is None


def test_tail_harness_times_each_call_and_counts_switches_per_block(h8, tmp_path):
    """The tail harness on the session's humanoid8 build: one time per call, and one context-switch
    count per block of ``block`` calls written by the harness (so the preemption flag is constant
    inside a block)."""
    from zmpguard.bench.tail import TAIL_BLOCK, tail_samples

    n = h8.n
    q = np.zeros(n)
    tau = np.asarray(h8.function("inverse_dynamics")(q, q, q)).ravel()
    xp, des = np.r_[q, q, tau], np.zeros(4 * n)
    from zmpguard.runtime.params import ControllerParams

    p = ControllerParams.with_omega(n, 7.0, y_l=h8.support[0] + 0.01, y_u=h8.support[1] - 0.01, dt=1e-3).pack(h8.param_layout)
    for block in (TAIL_BLOCK, 7):
        t, pre = tail_samples(h8, xp, des, p, 2050, tmp_path, block=block)
        assert t.shape == pre.shape == (2050,) and pre.dtype == bool
        assert np.all(t > 0) and np.all(t < 0.1)
        blocks = np.split(pre, range(block, 2050, block))
        assert all(b.all() or not b.any() for b in blocks) and len(blocks) == -(-2050 // block)
        # what the harness wrote: a time per call, then a switch count per block
        assert (tmp_path / "tail_out.bin").stat().st_size == 4 * (2050 + -(-2050 // block))
    from zmpguard.bench.tail import tail_block

    assert tail_block(1e-6) == TAIL_BLOCK and tail_block(1e-5) == 10 and tail_block(0.012) == 1
