"""The lean verdict of the studies equals the full simulation summary's, push for push."""

from __future__ import annotations

import dataclasses

import pytest

from zmpguard.runtime.montecarlo import load_distribution, sample_push
from zmpguard.runtime.probes import law_scenarios, probe_scenario
from zmpguard.runtime.scenario import Push
from zmpguard.runtime.simulate import failure_reason, impulse_schedule, simulate
from zmpguard.runtime.verdict import Trunk, verdict

#: the fields a verdict shares with the summary (equal whenever the run went to its end)
FIELDS = ("recovered", "failure", "max_violation_mm", "foot_tips_at", "final_error", "min_body_z", "diverged",
          "foot_loaded", "limits_crossed_at")


def summary(build, sc):
    return simulate(build, sc, chunk=1 << 30, warn=False).summary


def check(trunk, build, sc):
    """Both lean forms against the full summary; returns the summary."""
    s = summary(build, sc)
    full = trunk.verdict(sc.pushes, stop_at_failure=False)
    lean = trunk.verdict(sc.pushes)
    assert {k: getattr(full, k) for k in FIELDS} == {k: s[k] for k in FIELDS}, sc.pushes
    assert (lean.recovered, lean.failure) == (s["recovered"], s["failure"]), sc.pushes
    assert full.decided_at == sc.duration or full.diverged
    if lean.recovered:  # a recovered run always runs to the end: every field is the summary's
        assert lean == full
    else:
        assert lean.decided_at <= full.decided_at and lean.steps_run <= full.steps_run
    return s


@pytest.fixture(scope="module")
def trunks(h8, push):
    return {lw: Trunk(h8, b) for lw, b in law_scenarios(push, ["weighted", "off"]).items()}


# on demand: 38 s under load; the CI tier keeps the borderline and unpushed cases of the same check
@pytest.mark.slow
def test_random_pushes_match_the_summary(h8, push, trunks):
    base = trunks["weighted"].base
    dist = load_distribution(None, h8, push)
    verdicts = []
    for i in range(16):
        s = sample_push(dist, 5, i, base.duration, base.dt)
        sc = probe_scenario(base, s["point"], s["direction_deg"], s["impulse"], s["time"])
        verdicts.append(check(trunks["weighted"], h8, sc)["recovered"])
    assert 3 <= sum(verdicts) <= 13  # both verdicts are exercised


def test_borderline_pushes_match_the_summary(h8, push, trunks):
    # bisect with the lean verdict to 0.01 N s, then the full summary must agree on both sides
    for law, point, d, t in (("weighted", "shoulder", 180.0, 2.0), ("off", "shoulder", 180.0, 2.0),
                             ("weighted", "hip", 0.0, 2.0), ("weighted", "swing_heel", 200.0, 1.7)):
        tr = trunks[law]
        lo, hi = 0.0, 80.0
        while hi - lo > 0.01:
            mid = 0.5 * (lo + hi)
            ok = tr.verdict(probe_scenario(tr.base, point, d, mid, t).pushes).recovered
            lo, hi = (mid, hi) if ok else (lo, mid)
        assert check(tr, h8, probe_scenario(tr.base, point, d, lo, t))["recovered"]
        assert not check(tr, h8, probe_scenario(tr.base, point, d, hi, t))["recovered"]
        if (law, point) == ("weighted", "shoulder"):
            assert lo == pytest.approx(42.9, abs=0.1)  # test_montecarlo: 42.87 recovers, 42.97 does not


def test_divergence_pulses_and_several_pushes(h8, push, trunks):
    tr = trunks["weighted"]
    base = tr.base
    big = check(tr, h8, probe_scenario(base, "head", 200.0, 1000.0, 2.0))
    assert big["diverged"] and not big["recovered"]
    for pushes in ([Push(t=0.0, point="hip", impulse=(-5.0, 0.0))],  # at the first step
                   [Push(t=base.duration - base.dt, point="head", impulse=(30.0, 0.0))],  # at the last step
                   [Push(t=1.5, point="shoulder", impulse=(-20.0, 0.0), duration=0.05)],  # a force pulse
                   [Push(t=1.5, point="shoulder", impulse=(-8.0, 0.0)), Push(t=1.8, point="hip", impulse=(-9.0, 2.0))],
                   [Push(t=1.5, point="shoulder", impulse=(-30.0, 0.0)), Push(t=1.5, point="hip", impulse=(-30.0, 0.0))]):
        check(tr, h8, base.with_pushes(pushes))
    assert len(impulse_schedule(h8, base.with_pushes([Push(t=1.5, point="hip", impulse=(1.0, 0.0),
                                                          duration=0.05)]))) == 50


def test_failing_unpushed_runs(h8, push):
    # the start posture far from rest: the foot tips at once, before any push (the trunk decides)
    tipping = dataclasses.replace(push.with_pushes([]), start=push.start + 0.1)
    tr = Trunk(h8, tipping)
    assert (tr.unpushed.recovered, tr.unpushed.failure) == (False, summary(h8, tipping)["failure"])
    lean = tr.verdict([Push(t=2.0, point="hip", impulse=(-5.0, 0.0))])
    assert lean.steps_run == 0 and "tip at t = 0.000 s" in lean.failure
    check(tr, h8, tipping.with_pushes([Push(t=2.0, point="hip", impulse=(-5.0, 0.0))]))
    # too short to reach the final posture: fails on the final error alone
    short = dataclasses.replace(push.with_pushes([]), duration=1.0)
    s = check(Trunk(h8, short), h8, short.with_pushes([Push(t=0.5, point="hip", impulse=(-2.0, 0.0))]))
    assert s["failure"].startswith("final posture error")
    assert verdict(h8, short).to_dict()["failure"] == summary(h8, short)["failure"]


def test_failure_reason_order():
    # the earliest failure wins, ties in the documented order; else the final error decides
    assert failure_reason(None, 2.0, 1.0, None, None, 1.0).startswith("the foot would lift off at t = 1.000")
    assert failure_reason(1.0, 1.0, None, None, None, 0.0).startswith("joints diverged (non-finite")
    assert failure_reason(None, None, None, 0.5, 0.5, 0.0).startswith("a body point is below")
    assert failure_reason(None, None, None, None, None, 0.02).startswith("final posture error 0.02")
    assert failure_reason(None, None, None, None, None, 0.0) is None


@pytest.mark.slow
def test_many_random_pushes_match_the_summary(h8, push, trunks):
    # 120 pushes per law of another seed: every verdict and failure reason equals the summary's
    dist = load_distribution(None, h8, push)
    seen = set()
    for law, tr in trunks.items():
        for i in range(120):
            s = sample_push(dist, 11, i, tr.base.duration, tr.base.dt)
            out = check(tr, h8, probe_scenario(tr.base, s["point"], s["direction_deg"], s["impulse"], s["time"]))
            seen.add((out["failure"] or "recovered").split(" at t")[0])
    assert {"recovered", "the foot would tip", "a body point is below the ground"} <= seen
