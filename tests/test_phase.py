"""Phase-plane analysis (runtime/phase.py), its pictures and the ``phase`` command,
checked against closed forms and independent numerics for the single-joint robot."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from matplotlib.figure import Figure
from helpers import SINGLE_JOINT, make_build, qdd_by_brentq

from zmpguard.runtime import phase
from zmpguard.runtime.errors import AnalysisError
from zmpguard.runtime.phase_plots import (
    equilibrium_figure,
    portrait_figure,
    slice_figure,
    switching_figure,
    write_phase_report,
)
from helpers import flat

M1, M2, L = SINGLE_JOINT.m1, SINGLE_JOINT.m2, SINGLE_JOINT.l


def _lines(fig: Figure, gid: str) -> list:
    return [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == gid]


@pytest.fixture(scope="module")
def sj():
    return make_build("single_joint")


def test_meaningful_range(sj) -> None:
    (a, b), = phase.meaningful_range(sj)
    assert a == pytest.approx(-math.pi / 2, abs=1e-7) and b == pytest.approx(math.pi / 2, abs=1e-7)


@pytest.mark.parametrize("rstar", [-0.1, 0.1, 0.05])
def test_equilibria_closed_form_and_type(sj, rstar: float) -> None:
    eqs, ex = phase.equilibria(sj, rstar)
    assert ex.exists and len(eqs) == 1
    e = eqs[0]
    assert e.q[0] == pytest.approx(math.asin(rstar * (M1 + M2) / (M2 * L)), abs=1e-10)
    assert e.com_x == pytest.approx(rstar, abs=1e-12)
    # Independent eigenvalues: central differences of q'' solved from r(q, q', q'') = r* by brentq.
    h = 1e-5
    a = (qdd_by_brentq(e.q[0] + h, 0.0, rstar) - qdd_by_brentq(e.q[0] - h, 0.0, rstar)) / (2 * h)
    bq = (qdd_by_brentq(e.q[0], h, rstar) - qdd_by_brentq(e.q[0], -h, rstar)) / (2 * h)
    ref = np.sort(np.linalg.eigvals(np.array([[0.0, 1.0], [a, bq]])).real)
    assert np.allclose(np.sort(e.eigenvalues.real), ref, rtol=1e-6, atol=1e-6)
    assert np.all(np.abs(e.eigenvalues.imag) < 1e-12)
    assert e.type == "saddle"
    assert ref[0] < 0 < ref[1]
    # eigenvectors: J v = lambda v with v = (1, lambda) up to scale
    for k, lam in enumerate(e.eigenvalues):
        v = e.eigenvectors[:, k]
        assert v[1] / v[0] == pytest.approx(lam, rel=1e-9)


def test_saddle_rate_closed_form(sj) -> None:
    """At q*: lambda^2 = m2 g l cos q* / (m2 l^2 - m2 l r* sin q*) (own derivation)."""
    r = -0.1
    e = phase.equilibria(sj, r)[0][0]
    qs = e.q[0]
    lam2 = M2 * 9.81 * L * math.cos(qs) / (M2 * L**2 - M2 * L * r * math.sin(qs))
    assert max(e.eigenvalues.real) == pytest.approx(math.sqrt(lam2), rel=1e-10)


def test_no_equilibrium_outside_com_range(sj) -> None:
    eqs, ex = phase.equilibria(sj, 0.5)
    assert eqs == [] and not ex.exists
    lo, hi = ex.com_x_range
    reach = M2 * L / (M1 + M2)
    assert lo == pytest.approx(-reach, abs=1e-9) and hi == pytest.approx(reach, abs=1e-9)
    assert "0.266667" in ex.condition and "eq. (26)" in ex.condition


@pytest.mark.parametrize("rstar", [-0.1, 0.1])
def test_no_singularity_in_range(sj, rstar: float) -> None:
    s = phase.singularities(sj, rstar)
    assert s.q_in_range == [] and s.q_all == []
    # |c1| >= m2 l (l - |r*|) over the whole circle
    assert s.min_abs_c1 == pytest.approx(M2 * L * (L - abs(rstar)), rel=1e-6)


def test_singularity_beyond_link_length(sj) -> None:
    """For |r*| > l the denominator m2 l (l - r* sin q) vanishes at sin q = l / r*."""
    s = phase.singularities(sj, 0.5)
    assert s.q_in_range == [pytest.approx(math.asin(L / 0.5), abs=1e-10)]
    assert len(s.q_all) == 2 and s.q_all[1] == pytest.approx(math.pi - math.asin(L / 0.5), abs=1e-10)


@pytest.mark.parametrize(
    "eig,kind",
    [([1.0, -2.0], "saddle"), ([1j, -1j], "centre"), ([-1.0, -2.0], "stable node"),
     ([1.0, 3.0], "unstable node"), ([-1 + 2j, -1 - 2j], "stable focus"), ([1 + 1j, 1 - 1j], "unstable focus"),
     ([0.0, 0.0], "degenerate"), ([2.0, -2.0, 0.0, 0.0], "non-hyperbolic saddle")],
)
def test_classify(eig, kind: str) -> None:
    assert phase.classify(eig) == kind


@pytest.mark.heavy
def test_switched_bounded_near_origin_and_swapped_empty(sj) -> None:
    """Heel ZMP for q < 0 and toe ZMP for q >= 0 push the link back to upright
    (q'' > 0 between q*_heel and 0, q'' < 0 between 0 and q*_toe), so orbits around
    the origin stay bounded; swapped edges push it away on both sides: none stays."""
    sw = phase.switched_boundedness(sj, -0.1, 0.1, 0.0, grid=21, horizon=2.0)
    assert 0.05 < sw.fraction < 0.9
    centre = np.argmin(np.hypot(sw.x0[0] - 0.05, sw.x0[1]))
    assert sw.bounded[centre]
    corner = np.argmax(np.hypot(sw.x0[0], sw.x0[1]))
    assert not sw.bounded[corner]
    # Starting at rest between the saddles (|q| < q*) the link swings to -q and back:
    # bounded; at rest beyond a saddle it falls away: unbounded.
    qstar = math.asin(0.375)
    rest = np.abs(sw.x0[1]) < 1e-12
    assert rest.sum() == 21
    # (the grid hits the saddles themselves, which are equilibria: bounded)
    assert np.array_equal(sw.bounded[rest], np.abs(sw.x0[0, rest]) <= qstar + 1e-9)
    swapped = phase.switched_boundedness(sj, 0.1, -0.1, 0.0, grid=21, horizon=2.0, box=sw.box)
    assert swapped.fraction == 0.0


def test_portrait_figure(sj) -> None:
    p = phase.portrait(sj, -0.1, grid=7, horizon=1.5)
    assert p.traj.shape[2] == 49
    fig = portrait_figure(p)
    assert len(_lines(fig, "trajectory")) == 49
    assert len(_lines(fig, "separatrix")) == 4  # two branches each of the stable and unstable manifold
    (eq,) = _lines(fig, "equilibrium")
    assert eq.get_xdata()[0] == pytest.approx(-math.asin(0.375), abs=1e-10)
    assert eq.get_marker() == "X"
    shaded = [c for c in fig.axes[0].patches if c.get_gid() == "below_ground"]
    assert len(shaded) == 2
    # unstable separatrix leaves the saddle along lambda: q' / (q - q*) ~ +lambda
    e = p.equilibria[0]
    s = p.separatrices[0]
    assert (s[1, 1] - e.qd[0]) / (s[0, 1] - e.q[0]) == pytest.approx(max(e.eigenvalues.real), rel=1e-2)


@pytest.mark.heavy
def test_switching_and_equilibrium_figures(sj) -> None:
    sw = phase.switched_boundedness(sj, -0.1, 0.1, 0.0, grid=11, horizon=1.5)
    left = phase.portrait(sj, -0.1, grid=5, horizon=1.5, box=sw.box)
    right = phase.portrait(sj, 0.1, grid=5, horizon=1.5, box=sw.box)
    fig = switching_figure(left, right, sw)
    assert len(_lines(fig, "left_edge")) == 25 and len(_lines(fig, "right_edge")) == 25
    assert all(ln.get_linestyle() == "--" for ln in _lines(fig, "right_edge"))
    assert all(ln.get_linestyle() == "-" for ln in _lines(fig, "left_edge"))
    (surf,) = _lines(fig, "switching_surface")
    assert np.allclose(surf.get_xdata(), 0.0)
    assert len(_lines(fig, "switched")) == 6
    e = phase.equilibria(sj, -0.1)[0][0]
    fig5 = equilibrium_figure(sj, e)
    (com,) = _lines(fig5, "com")
    (zmp,) = _lines(fig5, "zmp")
    assert com.get_xdata()[0] == pytest.approx(-0.1, abs=1e-12)
    assert zmp.get_xdata()[0] == pytest.approx(-0.1)
    assert com.get_ydata()[0] == pytest.approx(M2 * L * math.cos(e.q[0]) / (M1 + M2), abs=1e-12)
    assert len(_lines(fig5, "segment")) >= 2


@pytest.mark.heavy
def test_write_report(sj, tmp_path) -> None:
    res, paths = write_phase_report(sj, -0.1, tmp_path / "p.png", switch_at=0.0, grid=9, horizon=1.0)
    assert [p.name for p in paths] == ["p.png", "p_switching.png", "p_equilibrium.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    d = json.loads(json.dumps(res.to_dict()))
    assert d["equilibria"][0]["type"] == "saddle" and d["existence"]["exists"]
    assert d["bounded_fraction"] > 0


@pytest.mark.build
def test_humanoid_equilibrium_non_minimum_phase(tmp_path) -> None:
    h = make_build("humanoid8")
    e, ex = phase.equilibrium_near(h, 0.15)
    (com,) = phase.call(h, "com", e.q)
    assert float(flat(com)[0]) == pytest.approx(0.15, abs=1e-9)
    assert ex.exists
    assert np.linalg.norm(e.q) < 0.2  # the posture nearest q = 0, not some far one
    pos_real = [z for z in e.eigenvalues if z.real > 1e-6 and abs(z.imag) < 1e-6]
    assert len(pos_real) >= 1
    assert "saddle" in e.type
    assert len(e.eigenvalues) == 16
    s = phase.slice_field(h, e, grid=9)
    fig = slice_figure(s)
    assert s.U.shape == (9, 9)
    assert _lines(fig, "equilibrium")
    # on the slice the ankle rate equals the ankle velocity coordinate
    assert np.allclose(s.U, np.broadcast_to(s.axes[1][:, None], (9, 9)))
    with pytest.raises(AnalysisError):
        phase.equilibria(h, 0.15)
    with pytest.raises(AnalysisError):
        phase.equilibrium_near(h, 5.0)


@pytest.mark.heavy
def test_cli_json(tmp_path) -> None:
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    out = tmp_path / "ph.png"
    r = CliRunner().invoke(main, ["phase", "single_joint", "--zmp", "-0.1", "--switch-at", "0", "--grid", "9",
                                  "--horizon", "1", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["equilibria"][0]["q"][0] == pytest.approx(-math.asin(0.375), abs=1e-9)
    assert d["equilibria"][0]["type"] == "saddle"
    assert d["existence"]["exists"] is True and d["singularities"]["q_in_range"] == []
    assert 0 < d["bounded_fraction"] < 1
    assert out.exists() and (tmp_path / "ph_switching.png").exists()
    r = CliRunner().invoke(main, ["phase", "single_joint", "--zmp", "0.5", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["existence"]["exists"] is False and d["equilibria"] == []


def test_corrective_mode_linearisation_single_joint():
    """One joint: held in corrective mode the loop is the (q, q') zero dynamics plus
    the conserved ZMP level: eigenvalues {+l, 0, -l}, whatever the gains or law."""
    from zmpguard.runtime import phase as ph

    b = make_build("single_joint")
    eqs, _ = ph.equilibria(b, -0.1)
    lam_zd = np.sort(eqs[0].eigenvalues.real)
    for omega, law in ((7.0, "nearest"), (3.0, "min-norm"), (12.0, "weighted")):
        lam, _ = ph.corrective_linearisation(b, eqs[0].q, ph.controller_params(b, omega, law))
        lam = np.sort(lam.real)
        np.testing.assert_allclose(lam, [lam_zd[0], 0.0, lam_zd[1]], atol=1e-8)


@pytest.mark.build
def test_corrective_mode_linearisation_humanoid():
    """humanoid8 at r* = 0.15: held in corrective mode the loop has the conserved ZMP
    level (0), one saddle pair and the nominal triple pole at -omega on the other
    n - 1 directions (3 (n - 1) eigenvalues). With W = I (nearest, as the free zero
    dynamics' minimum-norm projection) the saddle is the free zero dynamics' one;
    weights change which joints move, hence the saddle rate."""
    from zmpguard.runtime import phase as ph

    b = make_build("humanoid8")
    eq, _ = ph.equilibrium_near(b, 0.15)
    sad = eq.eigenvalues.real.max()
    omega = 5.0
    rates = {}
    for law, w in (("nearest", None), ("weighted", np.linspace(0.5, 15, b.n))):
        lam, _ = ph.corrective_linearisation(b, eq.q, ph.controller_params(b, omega, law, w))
        assert np.sum(lam.real > 1e-7) == 1  # non-minimum phase: one unstable direction
        rest = lam[np.abs(lam.real + omega) < 0.05]
        assert rest.size == 3 * (b.n - 1)
        np.testing.assert_allclose(rest, -omega, atol=5e-3)  # a defective triple pole: perturbed ~eps^(1/3)
        assert np.sum(np.abs(lam) < 1e-6) == 1
        assert np.sum(np.abs(lam + lam[0].real) < 1e-6) == 1  # the saddle pair is symmetric
        rates[law] = lam[0].real
    np.testing.assert_allclose(rates["nearest"], sad, rtol=1e-8)
    assert abs(rates["weighted"] - sad) > 1e-3
