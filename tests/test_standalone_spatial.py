"""The standalone C controller of a spatial (3-D) build: main.c compiles with plain
cc (no CasADi) and prints what the runtime computes, and zmpg_controller_step gives
the build's controller output to rounding at states along a pushed run, including
those where the QP holds one edge or a corner."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from zmpguard.codegen.key import compiler_identity

from helpers import MINI3D, standalone_objects

_DRIVER = r"""
#include <stdio.h>
#include "controller.h"
int main(void) {
  double xp[ZMPG_CTRL_NXP], des[ZMPG_CTRL_NDES], p[ZMPG_CTRL_NP], v[ZMPG_CTRL_N], u[ZMPG_CTRL_N], lg[ZMPG_CTRL_NLOG];
  int i, k, n;
  if (scanf("%d", &n) != 1) return 2;
  for (i = 0; i < ZMPG_CTRL_NP; ++i) if (scanf("%lf", &p[i]) != 1) return 2;
  for (i = 0; i < ZMPG_CTRL_NDES; ++i) if (scanf("%lf", &des[i]) != 1) return 2;
  for (k = 0; k < n; ++k) {
    for (i = 0; i < ZMPG_CTRL_NXP; ++i) if (scanf("%lf", &xp[i]) != 1) return 2;
    if (zmpg_controller_step(xp, des, p, v, u, lg) != 0) return 3;
    for (i = 0; i < ZMPG_CTRL_N; ++i) printf("%.17g ", v[i]);
    for (i = 0; i < ZMPG_CTRL_NLOG; ++i) printf("%.17g ", lg[i]);
    printf("\n");
  }
  return 0;
}
"""


@pytest.fixture(scope="module")
def mini(build_root):
    from zmpguard.runtime.library import load_build

    return load_build(MINI3D, build_root=build_root)


def _cc(sta, exe, *sources):
    cc = compiler_identity()
    subprocess.run([*cc.command, "-O2", "-std=c99", "-o", str(exe), *sources, *standalone_objects(sta),
                    "-lm"], cwd=sta, check=True, capture_output=True, timeout=300)


def test_spatial_standalone_example_prints_what_the_runtime_computes(mini, tmp_path):
    sta = mini.path / "standalone"
    exe = tmp_path / "example"
    _cc(sta, exe, "main.c")
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    lines = dict(line.split(":", 1) for line in out.strip().splitlines())
    ex = json.loads((sta / "example.json").read_text())
    v, _u, lg = mini.function("controller")(ex["xp"], ex["des"], ex["p"])
    L = mini.unpack("log", lg)
    assert np.allclose([float(s) for s in lines["v"].split()], np.asarray(v).ravel(), rtol=1e-12, atol=1e-9)
    assert np.allclose([float(s) for s in lines["zmp"].split()], L["zmp"], rtol=1e-12, atol=1e-15)
    assert [int(s) for s in lines["edges"].split()] == [int(e) for e in L["edges"]]
    assert int(lines["qp_steps"]) == int(L["qp_steps"][0])
    text = (sta / "controller.c").read_text() + (sta / "zmpg_controller_gen.c").read_text()
    assert "Python.h" not in text and "casadi/" not in text


def test_spatial_standalone_step_matches_the_build_while_the_qp_runs(mini, tmp_path):
    from zmpguard.runtime.simulate_spatial import SpatialPush, simulate_spatial, spatial_inputs

    sta = mini.path / "standalone"
    (tmp_path / "driver.c").write_text(_DRIVER)
    exe = tmp_path / "driver"
    cc = compiler_identity()
    subprocess.run([*cc.command, "-O2", "-std=c99", f"-I{sta}", "-o", str(exe), str(tmp_path / "driver.c"),
                    *standalone_objects(sta), "-lm"], check=True, capture_output=True, timeout=300)
    r = simulate_spatial(mini, np.zeros(4), 0.6, [SpatialPush(0.2, "chest", (7.0, 4.0, 0.0))])
    _x0, des, p, _ = spatial_inputs(mini, np.zeros(4))
    X = np.hstack([r.q, r.qd, r.tau])[150:600:5]
    text = " ".join([str(len(X)), *(f"{v:.17g}" for v in np.concatenate([p, des, X.ravel()]))])
    out = subprocess.run([str(exe)], input=text, check=True, capture_output=True, text=True).stdout
    rows = np.array([[float(s) for s in ln.split()] for ln in out.strip().splitlines()])
    n = mini.n
    ctrl = mini.function("controller")
    corners = qp = 0
    for x, row in zip(X, rows):
        v, _u, lg = (np.asarray(a).ravel() for a in ctrl(x, des, p))
        assert np.allclose(row[:n], v, rtol=1e-12, atol=1e-9)
        assert np.allclose(row[n:], lg, rtol=1e-12, atol=1e-9)
        L = mini.unpack("log", lg)
        qp += int(L["qp_steps"][0] > 0)
        corners += int(L["edges"].sum() >= 2)
    assert qp > 10 and corners > 3, (qp, corners)
