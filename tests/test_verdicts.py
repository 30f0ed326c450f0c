"""Verdicts judged against the real foot, failure reasons, and pushes as force pulses.

* A scenario whose ZMP bounds reach beyond the foot: invariance control keeps the ZMP
  inside the (wrong) bounds while it goes far past the heel; the summary must say the
  foot would tip, not "recovered", and warn about the bounds.
* ``failure`` names the first reason (the foot would tip at t, joints diverged, ...).
* A pulse of duration dt is exactly the impulse; a longer pulse is spread over its steps
  (a twentieth of the velocity jump at its first step for 20 steps) and has the same total
  effect (the runs converge) and shows in the summary.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.library import load_build
from zmpguard.runtime.scenario import Push, load_scenario
from zmpguard.runtime.simulate import simulate


@pytest.fixture(scope="module")
def hum():
    b = load_build("humanoid8")
    return b, load_scenario("one_leg_push", b.joint_names, b.point_names, b.support)


def test_bounds_wider_than_the_foot_are_not_recovered(hum, caplog):
    b, sc = hum
    wide = replace(sc, bounds=(-0.2, 0.5), duration=3.5,
                   constraints=replace(sc.constraints, zmp_margin=0.0))  # bounds as given
    with caplog.at_level("WARNING"):
        res = simulate(b, wide)
    s = res.summary
    # the controller keeps the ZMP within its bounds ...
    assert s["max_violation"] <= 1e-4 and s["zmp_min"] < -0.1
    # ... but the foot is [0, 0.3]: the real foot would tip
    assert s["support"] == [0.0, 0.3] and s["bounds"] == [-0.2, 0.5]
    assert s["support_violation_mm"] > 100 and not s["zmp_inside"]
    assert s["recovered"] is False and s["foot_tips_at"] == pytest.approx(2.0, abs=0.05)
    assert s["failure"].startswith("the foot would tip at t = 2.0")
    assert s["bounds_outside_support"] and "beyond the foot" in s["warnings"][0]
    assert any("beyond the foot" in r.message for r in caplog.records)


def test_failure_reason_and_a_clean_run(hum):
    b, sc = hum
    ok = simulate(b, sc)
    assert ok.summary["recovered"] and ok.summary["failure"] is None and ok.summary["warnings"] == []
    nominal = simulate(b, replace(sc.with_law("off"), duration=3.0))
    assert not nominal.summary["recovered"]
    assert nominal.summary["failure"].startswith("the foot would tip at t = 2.02")


def test_a_one_step_pulse_is_the_impulse_and_a_long_one_keeps_the_total(hum):
    b, sc = hum
    sc = replace(sc, duration=2.4)
    first = sc.pushes[0]
    base = simulate(b, sc.with_pushes([first]))
    one = simulate(b, sc.with_pushes([replace(first, duration=sc.dt)]))
    assert np.array_equal(base.q, one.q) and np.array_equal(base.zmp, one.zmp)
    long = simulate(b, sc.with_pushes([replace(first, duration=0.02)]))
    assert long.summary["pushes"][0]["duration"] == 0.02
    # 20 impulses of I/20 at steps 2000..2019, nothing else differs before
    k0 = int(round(first.t / sc.dt))
    assert np.array_equal(long.q[:k0 + 1], base.q[:k0 + 1])
    assert not np.array_equal(long.q[k0 + 2], base.q[k0 + 2])
    # the pulse spreads the push: at its first step the velocity jump (M dq' = J^T I, linear in I)
    # is exactly a twentieth of the impulse's
    free = simulate(b, sc.with_pushes([]))
    jump_imp = base.qd[k0] - free.qd[k0]
    jump_pulse = long.qd[k0] - free.qd[k0]
    assert np.abs(jump_imp).max() > 0.1
    assert np.allclose(jump_pulse, jump_imp / 20, rtol=1e-9, atol=1e-12)
    # the same total impulse: 0.4 s later both runs are close, and far from the unpushed one
    assert np.abs(long.q[-1] - base.q[-1]).max() < 0.1 * np.abs(base.q[-1] - free.q[-1]).max()


def test_pulse_fields_are_validated(hum):
    b, sc = hum
    d = sc.to_dict()
    d["pushes"][0]["duration"] = 0.0001
    with pytest.raises(ScenarioError, match="at least one control step"):
        load_scenario(d, b.joint_names, b.point_names, b.support)
    d["pushes"][0]["duration"] = 0.01
    back = load_scenario(d, b.joint_names, b.point_names, b.support)
    assert back.pushes[0] == Push(t=2.0, point="shoulder", impulse=(-42.0, 0.0), duration=0.01)
    assert back.pushes[0].steps(0.001) == (2000, 10) and back.pushes[1].steps(0.001) == (4000, 1)
    again = load_scenario(back.to_dict(), b.joint_names, b.point_names, b.support)
    assert again.pushes == back.pushes and again.friction == back.friction
    d["pushes"][0]["duration"] = 10.0
    with pytest.raises(ScenarioError, match="after the scenario"):
        load_scenario(d, b.joint_names, b.point_names, b.support)
    d["contact"] = {"friction": -1}
    d["pushes"][0]["duration"] = 0.01
    with pytest.raises(ScenarioError, match="contact.friction"):
        load_scenario(d, b.joint_names, b.point_names, b.support)


def test_cli_shows_why_a_run_failed_and_refuses_bounds_off_the_foot(hum, tmp_path):
    import yaml
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    _, sc = hum
    d = sc.to_dict()
    d["duration"] = 3.0
    d["pushes"] = d["pushes"][:1]
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    r = CliRunner().invoke(main, ["simulate", "humanoid8", "--scenario", str(path), "--no-invariance"])
    assert r.exit_code == 0, r.output
    assert "run: not recovered: the foot would tip at t = 2.02" in r.output
    # a scenario file whose bounds leave the foot is refused at load (one line, status 2)
    d["bounds"] = [-0.2, 0.5]
    path.write_text(yaml.safe_dump(d))
    r = CliRunner().invoke(main, ["simulate", "humanoid8", "--scenario", str(path)])
    assert r.exit_code == 2 and "outside the foot" in r.output and "Traceback" not in r.output
