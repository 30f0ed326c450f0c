"""The failure criterion's dwell (zmpguard.runtime.running.criterion): a prediction needs the
compiled flag up at every step over FAIL_DWELL, so a one-step transient predicts nothing; the 3-D
prediction's capture-point dwell and posture term."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zmpguard.runtime.running.criterion import (CP_DWELL, CP_DWELL_GRID, DWELL_GRID, FAIL_DWELL, OWN_PLANT_DWELL,
                                                POSTURE_RATE_GRID, dwell_steps, posture_out_of_reach,
                                                spatial_criterion_terms, spatial_onset, sustained, sustained_onset)


def _brute(mask: list[bool], k: int) -> list[bool]:
    return [i >= k - 1 and all(mask[i - k + 1:i + 1]) for i in range(len(mask))]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.booleans(), max_size=60), st.integers(1, 8))
def test_sustained_is_the_run_length_rule(mask, k):
    assert sustained(np.array(mask, bool), k).tolist() == _brute(mask, k)
    end = sustained(np.array(mask, bool), k, open_end=True).tolist()
    assert end[:-1] == _brute(mask, k)[:-1] and (not mask or end[-1] == mask[-1])


def test_dwell_steps_and_onset():
    assert dwell_steps(0.001) == 6 and dwell_steps(0.001, 0.0) == 1 and dwell_steps(0.002, 0.005) == 4
    assert FAIL_DWELL == 0.005 and OWN_PLANT_DWELL == 0.0 and {FAIL_DWELL, OWN_PLANT_DWELL} <= set(DWELL_GRID)
    t = np.arange(40) * 0.001
    m = np.zeros(40, bool)
    m[10] = True  # one step: the MuJoCo push transient
    assert sustained_onset(t, m, 0.001) is None and sustained_onset(t, m, 0.001, 0.0) == pytest.approx(0.010)
    m[20:26] = True  # held over 5 ms: predicted at its sixth step
    assert sustained_onset(t, m, 0.001) == pytest.approx(0.025)
    assert sustained_onset(t, m) == pytest.approx(0.025)  # dt from the spacing of t
    m[20] = False  # 5 steps only (4 ms): not yet
    assert sustained_onset(t, m, 0.001) is None
    m[26:40] = True
    assert sustained_onset(t, m, 0.001, after=0.027) == pytest.approx(0.032)
    assert sustained_onset(t[:0], m[:0], 0.001) is None
    # a record that stops while the flag is up (the run diverged or fell): held at its last step
    assert sustained_onset(t[:12], m[:12], 0.001) is None
    m[:] = False
    m[37:] = True
    assert sustained_onset(t, m, 0.001) == pytest.approx(0.039)
    assert sustained_onset(t, m, 0.001, open_end=False) is None
    with pytest.raises(ValueError, match="dwell"):
        dwell_steps(0.001, -1.0)


def test_failure_cli_engine_is_for_3d_robots():
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    r = CliRunner().invoke(main, ["failure", "humanoid8", "--samples", "1", "--engine", "mujoco"])
    assert r.exit_code == 2 and "--engine is for 3-D robots" in r.output and "Traceback" not in r.output


def test_posture_term_is_the_verdict_at_the_end_and_an_exponential_reach_before():
    """posture_out_of_reach: at the horizon it is the verdict's own rule (error > tol); before it,
    an error decaying exactly at the rate stays within reach (onset nowhere), one decaying at a
    fifth of the rate is out of reach from the closed-form time on."""
    tol, end, r = 0.01, 3.0, 7.0
    t = np.arange(0, 3.001, 0.001)
    assert posture_out_of_reach(t[-1:], np.array([0.0101]), end, tol, r).tolist() == [True]
    assert posture_out_of_reach(t[-1:], np.array([0.0099]), end, tol, r).tolist() == [False]
    e0 = 1.0
    exact = 0.999 * e0 * np.exp(-r * t)  # reaches tol at t = ln(100)/r (0.66 s), well before the end
    assert not posture_out_of_reach(t, exact, end, tol, r).any()
    a = 0.2 * r  # decaying at a: out of reach once ln(e0/tol) - a t > r (end - t)
    slow = e0 * np.exp(-a * t)
    m = posture_out_of_reach(t, slow, end, tol, r)
    t_on = (r * end - np.log(e0 / tol)) / (r - a)
    assert 0 < t_on < end and slow[-1] > tol
    assert t[np.argmax(m)] == pytest.approx(t_on, abs=2e-3) and m[t > t_on + 2e-3].all()
    assert not posture_out_of_reach(t, np.zeros_like(t), end, tol, r).any()  # no error, no prediction
    assert r in POSTURE_RATE_GRID


def test_posture_term_at_the_nominal_pole_never_flags_an_error_the_nominal_brings_back():
    """The summaries' posture rate is the scenario's omega: the nominal's error dynamics
    ``e''' + KA e'' + KD e' + KP e = 0`` (triple_pole_gains, the gains the controller packs), integrated
    here from rest by scipy, never fall faster than ``exp(-omega s)``. So an error at rest that the
    term flags is still above tol at the end under the nominal."""
    from scipy.integrate import solve_ivp

    from zmpguard.runtime.params import triple_pole_gains

    omega, tol, end = 7.0, 0.01, 3.0
    KP, KD, KA = (float(g[0]) for g in triple_pole_gains(omega))
    s = np.linspace(0.0, 2.5, 251)
    sol = solve_ivp(lambda _t, x: [x[1], x[2], -KP * x[0] - KD * x[1] - KA * x[2]], (0.0, 2.5), [1.0, 0.0, 0.0],
                    t_eval=s, rtol=1e-10, atol=1e-14)
    ratio = sol.y[0]  # e(t0 + s) / e(t0) from rest
    assert np.all(ratio >= np.exp(-omega * s) * (1 - 1e-9))
    assert ratio[-1] == pytest.approx((1 + 17.5 + 17.5**2 / 2) * np.exp(-17.5), rel=1e-6)  # closed form
    for t0, e0 in ((0.5, 3.0), (2.0, 0.5), (2.0, 2000.0), (2.8, 0.02), (2.8, 0.05)):
        flagged = bool(posture_out_of_reach(np.array([t0]), np.array([e0]), end, tol, omega)[0])
        final = e0 * np.interp(end - t0, s, ratio)
        assert (not flagged) or final > tol  # flagged => the nominal cannot bring it back in time
    assert posture_out_of_reach(np.array([2.0]), np.array([2000.0]), end, tol, omega)[0]  # ln 2e5 = 12.2 > 7
    assert not posture_out_of_reach(np.array([2.0]), np.array([0.5]), end, tol, omega)[0]  # ln 50 = 3.9 < 7


def test_spatial_onset_holds_the_capture_term_longer_than_the_others():
    """spatial_onset: the capture-point term predicts once held for max(dwell, cp_dwell), the
    ZMP/unloaded/clearance terms for dwell, the posture mask at once; the earliest wins."""
    t = np.arange(200) * 0.001
    ex, other = np.full(200, -0.01), np.zeros(200, bool)
    assert spatial_onset(t, ex, other, 0.02, 0.001, 0.0) is None
    ex[10:10 + 40] = 0.03  # 40 steps past the margin: one short of a 40 ms dwell (41 steps)
    assert spatial_onset(t, ex, other, 0.02, 0.001, 0.0, cp_dwell=0.04) is None
    assert spatial_onset(t, ex, other, 0.02, 0.001, 0.0, cp_dwell=0.0) == pytest.approx(0.010)
    assert spatial_onset(t, ex, other, 0.04, 0.001, 0.0, cp_dwell=0.0) is None  # below a larger margin
    ex[50] = 0.03  # now 41 steps
    assert spatial_onset(t, ex, other, 0.02, 0.001, 0.0, cp_dwell=0.04) == pytest.approx(0.050)
    other[30] = True  # the ZMP off the sole for one step: the own plant's flag itself predicts it
    assert spatial_onset(t, ex, other, 0.02, 0.001, OWN_PLANT_DWELL, cp_dwell=0.04) == pytest.approx(0.030)
    assert spatial_onset(t, ex, other, 0.02, 0.001, FAIL_DWELL, cp_dwell=0.04) == pytest.approx(0.050)
    post = np.zeros(200, bool)
    post[20:] = True
    assert spatial_onset(t, ex, other, 0.02, 0.001, FAIL_DWELL, posture=post) == pytest.approx(0.020)
    ex[:] = np.nan  # a diverged state counts as out, held to the open end
    assert spatial_onset(t[:3], np.where(np.isfinite(ex), ex, np.inf)[:3], other[:3], 0.02, 0.001, 0.0, 0.04) == \
        pytest.approx(0.002)
    assert CP_DWELL in CP_DWELL_GRID and 0.0 in CP_DWELL_GRID


def test_spatial_criterion_terms_measure_from_the_admissible_polygon():
    """The capture point's excess is its signed distance past the polygon shrunk by the margin
    (closed form on a square); the other terms: the ZMP past fail_zmp, an unloaded sole, a body
    point at the ground; a non-finite capture point is out (+inf)."""
    sq = np.array([[-0.1, -0.05], [0.1, -0.05], [0.1, 0.05], [-0.1, 0.05]])
    xi = np.array([[0.0, 0.0], [0.12, 0.0], [0.0, -0.08], [np.nan, 0.0]])
    zmp = np.array([[0.0, 0.0], [0.1002, 0.0], [0.0, 0.0], [0.0, 0.0]])
    ex, other = spatial_criterion_terms(xi, zmp, np.array([100.0, 100.0, 0.0, 100.0]), np.array([0.1, 0.1, 0.1, -1e-3]),
                                        sq, 0.005, 0.005 + 1e-4)
    np.testing.assert_allclose(ex[:3], [-0.045, 0.025, 0.035], atol=1e-12)
    assert ex[3] == np.inf and other.tolist() == [False, True, True, True]
    ex2, other2 = spatial_criterion_terms(xi, zmp, np.full(4, 100.0), np.zeros(0), sq, 0.005, 0.005 + 1e-4)
    assert other2.tolist() == [False, True, False, False]
