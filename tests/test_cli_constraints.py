"""``--constraints KEY=VALUE,...`` of ``simulate`` and ``limit``: the scenario's
``constraints:`` block with settings replaced; bad items are one-line errors."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.scenario import ConstraintSettings, override_constraints

JOINTS = ("shoulder", "elbow")


def test_override_replaces_only_the_named_settings():
    c = ConstraintSettings(zmp_margin=0.005, friction=0.6, min_normal_force=50.0, joint_limits=True,
                           velocity_limits=True, limits={"shoulder": (-0.5, 1.0)})
    d = override_constraints(c, "joint_limits=off, zmp_margin=0,friction=off,torque_limits=on,joint_limit_rate=40",
                             JOINTS)
    assert (d.joint_limits, d.zmp_margin, d.friction, d.torque_limits, d.joint_limit_rate) == (False, 0.0, None,
                                                                                               True, 40.0)
    # the rest is kept, and the switches follow
    assert d.velocity_limits and d.min_normal_force == 50.0 and d.limits == {"shoulder": (-0.5, 1.0)}
    assert d.enabled == ("contact", "velocity", "torque")
    assert override_constraints(c, "", JOINTS) == c
    assert override_constraints(c, "min_normal_force=off,zmp_margin=off", JOINTS).enabled == (
        "friction", "position", "velocity")
    # a number is a number: 0 N keeps the contact condition on (f_z >= 0)
    assert override_constraints(c, "min_normal_force=0", JOINTS).min_normal_force == 0.0


@pytest.mark.parametrize("spec, words", [
    ("joint_limits", "expected KEY=VALUE"), ("joint_limit=off", "unknown key 'joint_limit'"),
    ("joint_limits=maybe", "joint_limits: expected on or off"), ("zmp_margin=abc", "zmp_margin: expected off or"),
    ("zmp_margin=-0.001", "zmp_margin: must be >= 0"), ("friction=0", "friction"),
    ("joint_limit_rate=off", "joint_limit_rate: expected a number"), ("min_normal_force=-1", "min_normal_force"),
])
def test_bad_override_names_the_item(spec, words):
    with pytest.raises(ScenarioError) as exc:
        override_constraints(ConstraintSettings(), spec, JOINTS)
    assert exc.value.field == "--constraints" and words in str(exc.value)


def test_simulate_with_joint_limits_off(h8):
    args = ["simulate", "humanoid8", "--scenario", "one_leg_push_tight_shoulder", "--json"]
    on = CliRunner().invoke(main, args)
    off = CliRunner().invoke(main, args + ["--constraints", "joint_limits=off"])
    assert on.exit_code == 0 and off.exit_code == 0, (on.output, off.output)
    S_on, S_off = json.loads(on.output), json.loads(off.output)
    # the tight shoulder holds its limit with the joint limits on and swings past it without
    assert S_on["max_joint_limit_violation"] <= 1e-4 and S_off["max_joint_limit_violation"] > 0.05
    assert S_off["active_fraction"]["position"] == 0.0 < S_on["active_fraction"]["position"]


def test_limit_takes_the_override(h8):
    args = ["limit", "humanoid8", "--scenario", "one_leg_push_tight_shoulder", "--law", "weighted", "--max", "8",
            "--tol", "4", "--json"]
    r = CliRunner().invoke(main, args + ["--constraints", "joint_limits=off,zmp_margin=0"])
    assert r.exit_code == 0, r.output
    lim = json.loads(r.output)["limits"]
    assert len(lim) == 1 and lim[0]["law"] == "weighted" and lim[0]["limit"] >= 4.0


@pytest.mark.parametrize("cmd", ["simulate", "limit"])
def test_bad_constraints_value_is_one_line_exit_2(cmd):
    r = CliRunner().invoke(main, [cmd, "single_joint", "--constraints", "joint_limits=maybe"])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert lines == ["error: --constraints: joint_limits: expected on or off, found 'maybe'"], r.output
