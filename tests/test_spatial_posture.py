"""``zmpguard scenario init`` for 3-D robots (codegen/spatial_posture.py): the NumPy
kinematics against the symbolic model and its AD Jacobians, the posture it solves (CoM over
the target, body clear of the ground, joints inside their limits), the template it writes
loads and runs, and bad targets are one line."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from helpers import MINI3D, flat
from zmpguard.cli.main import main
from zmpguard.codegen import build_model
from zmpguard.codegen.description import load_description
from zmpguard.codegen.spatial_posture import (CLEARANCE, LIMIT_MARGIN, body_points, com_and_jacobian,
                                              find_spatial_posture, points_and_jacobians, spatial_scenario_template)
from zmpguard.runtime.errors import ScenarioError
from zmpguard.runtime.scenario import load_scenario_for


@pytest.fixture(scope="module")
def talos():
    return load_description("talos3d")


@pytest.mark.heavy
def test_kinematics_equal_the_symbolic_model_and_its_ad_jacobians(talos):
    model = build_model(talos)
    q = ca.SX.sym("q", talos.n_dof)
    jac_com = ca.Function("jc", [q], [ca.jacobian(model.com(q), q)])
    which = body_points(talos)[::7]
    rng = np.random.default_rng(4)
    for _ in range(3):
        x = rng.uniform(-0.6, 0.6, talos.n_dof)
        c, J = com_and_jacobian(talos, x)
        np.testing.assert_allclose(c, flat(model.com(x)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(J, np.asarray(jac_com(x)), rtol=0, atol=1e-12)
        X, JX = points_and_jacobians(talos, x, which)
        for k, (_i, name) in enumerate(which):
            np.testing.assert_allclose(X[k], flat(model.point(name)(x)), rtol=0, atol=1e-12)
            np.testing.assert_allclose(JX[k], np.asarray(model.point_jacobian(name)(x)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("target", [None, (0.05, -0.03)])
def test_the_posture_puts_the_com_over_the_target_with_the_body_clear(talos, target):
    q = find_spatial_posture(talos, target)
    V = np.asarray(talos.support)
    want = np.array(target) if target else None
    c = com_and_jacobian(talos, q)[0]
    if want is not None:
        np.testing.assert_allclose(c[:2], want, atol=1e-7)
    else:  # the polygon's area centroid (a rectangle: its middle)
        np.testing.assert_allclose(c[:2], V.mean(axis=0), atol=1e-7)
    z = points_and_jacobians(talos, q, body_points(talos))[0][:, 2]
    assert z.min() >= CLEARANCE - 1e-7  # the lifted foot and everything else off the ground
    lo = np.array([lk.joint.lower for lk in talos.links[1:]])
    hi = np.array([lk.joint.upper for lk in talos.links[1:]])
    assert np.all(q >= lo + LIMIT_MARGIN - 1e-9) and np.all(q <= hi - LIMIT_MARGIN + 1e-9)


def test_a_target_outside_the_polygon_is_one_line(talos):
    with pytest.raises(ScenarioError, match=r"com: \(0.3, 0\) m is outside the support polygon"):
        find_spatial_posture(talos, (0.3, 0.0))


def test_the_template_loads_for_its_robot_and_the_cli_writes_it(tmp_path, talos):
    text, info = spatial_scenario_template(load_description(MINI3D))
    sc = load_scenario_for(load_description(MINI3D), yaml.safe_load(text))
    assert sc.law == "nearest" and sc.pushes[0].point == info["push_point"] and sc.pushes[0].impulse[0] > 0
    robot = tmp_path / "mini3d.yaml"
    robot.write_text(yaml.safe_dump(MINI3D))
    out = tmp_path / "s.yaml"
    r = CliRunner().invoke(main, ["scenario", "init", str(robot), "-o", str(out), "--com-x", "0.02", "--json"])
    assert r.exit_code == 0, r.output
    c = com_and_jacobian(load_description(MINI3D), list(load_scenario_for(load_description(MINI3D), str(out))
                                                        .start))[0]
    assert abs(c[0] - 0.02) < 1e-5
    r = CliRunner().invoke(main, ["scenario", "init", str(robot), "-o", str(tmp_path / "t.yaml"), "--joint",
                                  "hip_pitch"])
    assert r.exit_code == 2 and "--joint is planar" in r.output and len(r.output.strip().splitlines()) == 1
