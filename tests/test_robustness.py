"""``zmpguard robustness`` (runtime/studies/robustness.py): the rows' specs, the changed MuJoCo model, a
short run of each mode, the Monte-Carlo draws and the command line. The full table is ``pytest -m slow``."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from zmpguard.runtime.errors import ScenarioError
from helpers import paper  # noqa: F401  (a fixture: the paper's weighted law, one_leg_push_paper)
from zmpguard.runtime.studies.robustness import (DEFAULT_ROWS, Perturbation, parse_perturbation, perturbed_engine,
                                                 run_row, sample_perturbation)

pytest.importorskip("mujoco")
pytestmark = pytest.mark.mujoco  # every row runs (or builds) a MuJoCo model


def test_every_default_row_parses(h8):
    rows = [parse_perturbation(s, h8) for s in DEFAULT_ROWS]
    assert rows[0] == Perturbation(name="none")
    p = parse_perturbation("mass.trunk=-10%;com.trunk=+0.02,-0.01;K=+20%;delay=5ms;wrench;noise=0.002,0.02", h8)
    assert p.masses == (("trunk", -0.1),) and p.com == (("trunk", 0.02, -0.01),) and p.motor_K == (("*", 0.2),)
    assert p.delay == pytest.approx(0.005) and p.delay_steps(0.001) == 5 and p.wrench
    assert (p.noise_q, p.noise_qd) == (0.002, 0.02)
    assert parse_perturbation("delay=3", h8).delay_steps(0.002) == 3
    t = parse_perturbation("K=+20%;torque", h8)
    assert t.torque and not t.wrench and t.plant(h8, 0.001).torque and not p.torque


@pytest.mark.parametrize("spec, what", [("mass.torso=+5%", "unknown link"), ("mass=5", "relative change"),
                                         ("K.knee=+5%", "unknown joint"), ("delay=2.5", "whole number"),
                                         ("spin=3", "unknown item"), ("noise=1,2,3", "Q or Q,QD"),
                                         ("ground_friction=0", "> 0"), ("damping=-1", ">= 0"),
                                         ("torque=1", "unknown item")])
def test_bad_rows_are_one_line_naming_the_item(h8, spec, what):
    with pytest.raises(ScenarioError, match=what) as e:
        parse_perturbation(spec, h8)
    assert "\n" not in str(e.value) and spec in str(e.value)


def test_the_engine_carries_the_changes(h8, push):
    base = perturbed_engine(h8, push, Perturbation())
    p = parse_perturbation("mass.trunk=+10%;com.trunk=+0.02;inertia.trunk=+20%;damping=0.5;friction=1.0;"
                           "ground_friction=0.3;ground_stiffness=0.02", h8)
    eng = perturbed_engine(h8, push, p)
    m0, m = base.model, eng.model
    t = m.body("trunk").id
    assert m.body_mass[t] == pytest.approx(1.1 * m0.body_mass[t])
    assert m.body_inertia[t][1] == pytest.approx(1.1 * 1.2 * m0.body_inertia[t][1])
    assert m.body_ipos[t][0] == pytest.approx(m0.body_ipos[t][0] + 0.02)
    assert np.all(m.dof_damping[eng.vadr] == 0.5) and np.all(m.dof_frictionloss[eng.vadr] == 1.0)
    assert m.geom_friction[eng.sole][0] == 0.3 and m.geom_solref[eng.sole][0] == 0.02
    assert float(m.body_subtreemass[0]) == pytest.approx(float(m0.body_subtreemass[0]) + 0.1 * m0.body_mass[t])


def test_a_short_row_runs_in_both_modes(h8, push):
    from zmpguard.runtime.trajectory import PostureTrajectory

    sc = replace(push, duration=0.6, trajectory=PostureTrajectory(push.start, []), pushes=())
    p = parse_perturbation("mass.trunk=+10%;delay=2;wrench", h8)
    on, off = run_row(h8, sc, p, "on"), run_row(h8, sc, p, "off")
    # at rest the heavier trunk bends the unaided controller's posture; the estimator takes it back
    assert on["final_error"] < off["final_error"]
    assert not on["tipped"] and not off["tipped"]


def test_measured_motor_torques_take_back_a_stiffer_motors_posture(h8, push):
    """``K=+20%;torque``: every real motor 20 % stiffer; with the measured torques the estimator identifies the
    constants and the posture stays; with the estimator alone it does not."""
    from zmpguard.runtime.trajectory import PostureTrajectory

    sc = replace(push, duration=1.0, trajectory=PostureTrajectory(push.start, []), pushes=())
    told = run_row(h8, sc, parse_perturbation("K=+20%;torque", h8), "on")
    alone = run_row(h8, sc, parse_perturbation("K=+20%", h8), "on")
    assert told["final_error"] < 1e-3 and told["cop_vs_zmp_mm"] < 2.0
    assert alone["final_error"] > 10 * told["final_error"]


def test_the_ideal_prediction_over_a_delay_is_the_truth_except_while_a_push_is_unseen(h8, push, monkeypatch):
    """``PlantChange.ideal`` (the ``exact`` reference of a delay row): the controller gets MuJoCo's current
    state except within ``delay`` steps of a push; there, the model's prediction from the measurement of step
    ``k - delay``, which (checked against a second MuJoCo run without the push) is the state the robot would
    have had without it: no measurement has shown the push yet. Up to the push the run is the undelayed one,
    bit for bit."""
    import zmpguard.runtime.contact.validate as V
    from zmpguard.runtime.setup.estimation import EstimationSettings
    from zmpguard.runtime.setup.fields import Push
    from zmpguard.runtime.trajectory import PostureTrajectory

    k0, D = 100, 10
    sc = replace(push, duration=0.2, trajectory=PostureTrajectory(push.start, []),
                 pushes=(Push(t=k0 * push.dt, point="shoulder", impulse=(-8.0, 0.0)),)).with_estimation(
        EstimationSettings())
    fed: list[np.ndarray] = []
    step_v = V.Controller.step_v

    def spy(self, t, q, qd, des=None, wrench=None, torque=None):
        fed.append(np.r_[q, qd])
        return step_v(self, t, q, qd, des, wrench, torque)

    monkeypatch.setattr(V.Controller, "step_v", spy)
    eng = perturbed_engine(h8, sc, Perturbation())

    def run(scenario, plant=None):
        fed.clear()
        r = V.run_mujoco(eng, scenario, plant=plant)
        return r, np.array(fed)

    now, _ = run(sc)
    calm, _ = run(sc.with_pushes(()))
    ideal, F = run(sc, V.PlantChange(delay=D, ideal=True))
    truth = np.c_[ideal.q[:-1], ideal.qd[:-1]]
    win = np.arange(k0 + 1, k0 + D + 1)  # the steps whose last D steps saw the push act
    out = np.setdiff1d(np.arange(len(F)), win)
    assert np.array_equal(F[out], truth[out])  # the newest measurement
    assert np.array_equal(ideal.q[:k0 + 2], now.q[:k0 + 2])
    assert np.abs(F[win] - truth[win]).max() > 0.5  # the push's velocity jump (rad/s), not shown yet
    calm_x = np.c_[calm.q[win], calm.qd[win]]
    assert np.abs(F[win] - calm_x)[:, :h8.n].max() < 1e-8 and np.abs(F[win] - calm_x).max() < 1e-6  # 2e-10, 4e-8
    assert not np.array_equal(ideal.q, now.q)  # 10 ms late, the push's answer differs
    with pytest.raises(V.SimulationError, match="without an estimator"):
        V.run_mujoco(eng, replace(sc, estimation=replace(EstimationSettings(), enabled=True)),
                     plant=V.PlantChange(delay=D, ideal=True))


def test_monte_carlo_draws_depend_on_seed_and_index_only(h8):
    a, b = sample_perturbation(h8, 11, 7), sample_perturbation(h8, 11, 7)
    assert a == b and a != sample_perturbation(h8, 11, 8)
    assert all(abs(r) <= 0.1 for _, r in a.masses) and abs(a.com[0][1]) <= 0.02 and a.com[0][0] == "trunk"
    from zmpguard.runtime.studies.robustness import parse_widths

    w = parse_widths(["K=0", "mass=0.05"])
    assert w == {"K": 0.0, "mass": 0.05}
    c = sample_perturbation(h8, 11, 7, w)
    assert all(r == 0.0 for _, r in c.motor_K) and all(abs(r) <= 0.05 for _, r in c.masses) and c.com == a.com
    for bad, what in (("K", "KEY=VALUE"), ("spin=1", "KEY=VALUE"), ("mass=1.5", r"\[0, 1\)"), ("com=x", "m")):
        with pytest.raises(ScenarioError, match=what) as e:
            parse_widths([bad])
        assert "\n" not in str(e.value) and e.value.field == "width"
    t = sample_perturbation(h8, 11, 7, measured=("torque",))
    assert t.torque and not t.wrench and t.masses == a.masses and not a.torque
    with pytest.raises(ScenarioError, match="unknown measurement") as e:
        sample_perturbation(h8, 11, 7, measured=("current",))
    assert e.value.field == "measured"


def test_the_command_writes_json_and_the_figure(h8, tmp_path):
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    sc = tmp_path / "short.yaml"
    sc.write_text("name: short\nrobot: humanoid8\nduration: 0.3\npostures: {p: {stance_ankle: 0.1096, "
                  "stance_knee: -0.15, stance_hip: 0.15, swing_hip: -0.5, swing_knee: 0.9, swing_ankle: -0.5, "
                  "shoulder: -0.2, elbow: -0.4}}\nstart: p\nestimation: {}\n")
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["robustness", "humanoid8", "--scenario", str(sc), "--perturb", "none",
                                  "--perturb", "mass=+5%", "--executor", "serial", "--out", str(out), "--plot",
                                  "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert [row["perturb"] for row in d["rows"]] == ["none", "mass=+5%"]
    assert d["rows"][0]["on"]["recovered"] and d["estimation"]["enabled"]
    assert (out / "robustness_humanoid8.png").stat().st_size > 1000
    bad = CliRunner().invoke(main, ["robustness", "humanoid8", "--scenario", str(sc), "--perturb", "mass.x=1%"])
    assert bad.exit_code == 2 and bad.output.startswith("error:") and len(bad.output.strip().splitlines()) == 1
    bad = CliRunner().invoke(main, ["robustness", "humanoid8", "--scenario", str(sc), "--samples", "1", "--width",
                                    "K=2"])
    assert bad.exit_code == 2 and "K=2" in bad.output and len(bad.output.strip().splitlines()) == 1
    r = CliRunner().invoke(main, ["robustness", "humanoid8", "--scenario", str(sc), "--samples", "1", "--width",
                                  "K=0", "--mode", "on", "--executor", "serial", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["widths"]["K"] == 0.0


@pytest.mark.slow
def test_the_issue_rows_on_mujoco(h8, push):
    """The issue's targets under the bundled settings (``one_leg_push``: the capture law, the estimator on;
    docs/robustness): the trunk +-10 %, every mass +5 %, the trunk CoM 2 cm forward and back, each recovered from
    42 N s with the posture within 0.01 rad and the foot flat; the lighter trunk's push limit >= 40.7 N s (56.4
    measured); with the measured wrench 5 ms of delay within 10 mm (1.0 mm) and 10 ms recovered."""
    from zmpguard.runtime.studies.robustness import push_limit_mujoco

    assert push.controller.law == "capture" and push.estimation.enabled
    for spec in ("none", "mass.trunk=+10%", "mass.trunk=-10%", "mass=+5%", "com.trunk=+0.02", "com.trunk=-0.02"):
        s = run_row(h8, push, parse_perturbation(spec, h8), "on")
        assert s["recovered"] and s["final_error"] <= 0.01 and s["max_heel_lift_mm"] < 0.5, (spec, s)
        assert s["max_toe_lift_mm"] < 0.5, (spec, s)
    s = run_row(h8, push, parse_perturbation("delay=5ms;wrench", h8), "on")
    assert s["recovered"] and s["cop_vs_zmp_mm"] <= 10.0, s
    s = run_row(h8, push, parse_perturbation("delay=10ms;wrench", h8), "on")
    assert s["recovered"] and s["final_error"] <= 0.01, s
    light = parse_perturbation("mass.trunk=-10%", h8)
    assert push_limit_mujoco(h8, push, light, "on", top=45.0, tol=0.5) >= 40.7  # 45 recovered: 56.4 bisected


@pytest.mark.slow
def test_the_paper_laws_issue_rows_on_mujoco(h8, paper):
    """The issue's rows under the paper's weighted law (``one_leg_push_paper``; docs/robustness): the heavier /
    forward rows recovered from 42 N s with the estimator; the 10 % lighter trunk beyond 42 N s for the exact
    model too, its push limit with the estimator >= 40.7 N s; 5 ms delay with the measured wrench within 10 mm; 42 N s at 10 ms beyond the ideal
    prediction over the delay too; at 10 ms the prediction and the wrench bring the posture back after 36 N s,
    which the unaided controller does not within the run."""
    from zmpguard.runtime.studies.robustness import push_limit_mujoco

    assert paper.estimation.enabled
    for spec in ("none", "mass.trunk=+10%", "mass=+5%", "com.trunk=+0.02"):
        s = run_row(h8, paper, parse_perturbation(spec, h8), "on")
        assert s["recovered"] and s["final_error"] <= 0.01 and s["max_heel_lift_mm"] < 0.5, (spec, s)
    s = run_row(h8, paper, parse_perturbation("delay=5ms;wrench", h8), "on")
    assert s["recovered"] and s["cop_vs_zmp_mm"] <= 10.0, s
    light = parse_perturbation("mass.trunk=-10%", h8)
    assert not run_row(h8, paper, light, "exact")["recovered"]  # 42 N s: beyond the lighter robot itself
    assert push_limit_mujoco(h8, paper, light, "on", top=44.0, tol=0.1) >= 40.7  # 40.85 (docs/robustness)
    late = parse_perturbation("delay=10ms;wrench", h8)
    # 42 N s with 10 ms of delay: beyond this law even with the ideal prediction over the delay (limit 41.94 N s,
    # the estimator's too: docs/robustness)
    assert not run_row(h8, paper, late, "exact")["recovered"]
    p0 = paper.pushes[0]
    sc = paper.with_pushes((replace(p0, impulse=(-36.0, 0.0)),) + tuple(paper.pushes[1:]))
    on, off = run_row(h8, sc, late, "on"), run_row(h8, sc, late, "off")
    # without the prediction the foot stays flat but the posture is still 0.024 rad off at 6 s
    assert on["recovered"] and not off["recovered"] and "posture" in off["failure"] and not off["tipped"]


def test_the_exact_reference_describes_the_changed_world(h8, push):
    """``exact``'s description, through the MJCF writer, is the MuJoCo model every mode runs in (masses,
    inertias, CoMs, motor K), and a row that changes no description item keeps the build."""
    import mujoco

    from zmpguard.runtime.contact.mjcf import to_mjcf
    from zmpguard.runtime.studies.robustness import exact_build

    p = parse_perturbation("mass.trunk=-10%;mass=+5%;com.trunk=+0.02,-0.01;inertia.trunk=+20%;K.shoulder=-20%", h8)
    assert p.changes_model and not parse_perturbation("delay=5ms;noise=0.002;damping=0.5", h8).changes_model
    desc = p.described(h8.description)
    world = perturbed_engine(h8, push, p).model
    mine = mujoco.MjModel.from_xml_string(to_mjcf(desc))
    for name in [str(lk["name"]) for lk in h8.description["links"]]:
        a, b = world.body(name), mine.body(name)
        assert b.mass[0] == pytest.approx(a.mass[0], rel=1e-12) and b.ipos == pytest.approx(a.ipos, abs=1e-12)
        assert b.inertia == pytest.approx(a.inertia, rel=1e-12)
    trunk = next(lk for lk in desc["links"] if lk["name"] == "trunk")
    assert trunk["mass"] == pytest.approx(43.928 * 0.9 * 1.05)
    K = {lk["joint"]["name"]: lk["joint"]["K"] for lk in desc["links"][1:]}
    assert K["shoulder"] == pytest.approx(80.0) and K["elbow"] == 100.0
    # the build's own description is untouched
    assert next(lk for lk in h8.description["links"] if lk["name"] == "trunk")["mass"] == 43.928
    assert exact_build(h8, parse_perturbation("delay=2", h8)) is h8


def test_a_lighter_trunk_is_recovered_with_the_estimator_and_not_without(h8, push):
    """The headline on MuJoCo (free foot): the trunk 10 % lighter than the model (4.4 kg), 38 N s at the
    shoulder (95 % of the 40.2 N s that the lighter robot's own exact model recovers on its own plant under the
    paper's weighted law; the bundled capture law takes 42 N s and more, docs/robustness). With the estimator the foot stays flat and the posture
    returns; without it the foot stays flat too but the posture ends 0.19 rad off, the gravity-torque
    error's offset -(KA/KP) M^-1 dg."""
    from zmpguard.runtime.setup.scenario import Push

    p0 = push.pushes[0]
    sc = replace(push, duration=4.5).with_pushes((Push(t=p0.t, point=p0.point, impulse=(-38.0, 0.0)),))
    pert = parse_perturbation("mass.trunk=-10%", h8)
    on, off = run_row(h8, sc, pert, "on"), run_row(h8, sc, pert, "off")
    assert on["recovered"] and on["final_error"] < 0.005, on
    assert max(on["max_heel_lift_mm"], on["max_toe_lift_mm"]) < 0.5 and not on["tipped"]
    assert not off["recovered"] and not off["tipped"] and 0.15 < off["final_error"] < 0.25, off
    assert "posture" in off["failure"]


def test_the_push_limit_panel_marks_95_percent_of_the_exact_limit():
    """With the exact mode, the push-limit panel puts a red tick at 0.95 x each row's exact-model limit
    (the fair target of a model row: the changed robot's own limit, not the nominal robot's)."""
    from types import SimpleNamespace

    from zmpguard.runtime.studies.robustness import plot_robustness

    rows = [{"perturb": p, "on": {"final_error": 1e-3, "cop_vs_zmp_mm": 1.0, "push_limit": lim_on, "recovered": True},
             "exact": {"final_error": 1e-3, "cop_vs_zmp_mm": 1.0, "push_limit": lim_ex, "recovered": True}}
            for p, lim_on, lim_ex in (("none", 42.9, 42.9), ("mass.trunk=-10%", 40.9, 40.3))]
    fig = plot_robustness(SimpleNamespace(robot="humanoid8", scenario="one_leg_push", modes=["on", "exact"], rows=rows))
    ax = fig.axes[2]
    ticks = [c for c in ax.collections if c.get_label() == "95 % of the exact model's limit"]
    assert len(ticks) == 1
    xy = ticks[0].get_offsets()
    np.testing.assert_allclose(sorted(xy[:, 0]), sorted([0.95 * 42.9, 0.95 * 40.3]))
    assert "95 % of the exact model's limit" in [t.get_text() for t in fig.legends[0].get_texts()]


def test_the_standing_verdict_ignores_only_the_posture():
    """``standing``: a run that keeps its foot and body off the floor passes with its posture still off;
    any tip or body contact fails it; ``recovered`` is the run's own verdict; an unknown one is refused."""
    from zmpguard.runtime.studies.robustness import limit_verdict

    base = {"diverged_at": None, "tipped": False, "tipped_at": None, "body_contact_at": None, "end_flat": True}
    slow = dict(base, recovered=False, failure="final posture error 0.057 rad >= 0.01 rad", final_error=0.057)
    tipped = dict(base, recovered=False, tipped=True, tipped_at=2.187, failure="the foot tipped (pitch > 5 deg)")
    touched = dict(base, recovered=False, body_contact_at=4.03, failure="a link other than the sole touched the floor")
    rocked = dict(base, recovered=False, end_flat=False, failure="the foot is not flat on the floor at the end")
    ok = dict(base, recovered=True, failure=None, final_error=0.0004)
    runs = (slow, tipped, touched, rocked, ok)
    assert [limit_verdict(s, "standing") for s in runs] == [True, False, False, False, True]
    assert [limit_verdict(s) for s in runs] == [False, False, False, False, True]
    with pytest.raises(ScenarioError, match="unknown verdict 'flat'; choose one of recovered, standing"):
        limit_verdict(ok, "flat")


def test_a_controller_that_gives_up_ends_the_run_not_the_study(h8, push, monkeypatch):
    """A state the controller refuses mid-run (its command not finite once the robot has fallen far) ends that
    MuJoCo run as a failure naming the time and the reason; a push-limit bisection goes on instead of aborting."""
    from zmpguard.runtime.errors import ControllerGaveUp
    from zmpguard.runtime.running.controller import Controller

    real = Controller.step_v

    def refusing(self, t, q, qd, *args, **kwargs):
        if t >= 0.05 - 1e-9:
            raise ControllerGaveUp(f"the controller's command is not finite at t = {t:.6g} s (test)")
        return real(self, t, q, qd, *args, **kwargs)

    monkeypatch.setattr(Controller, "step_v", refusing)
    sc = replace(push, duration=0.2)
    for mode in ("on", "off"):  # the measured path (plant given) and the plain one
        s = run_row(h8, sc, parse_perturbation("noise=0.0005" if mode == "on" else "none", h8), mode)
        assert not s["recovered"] and s["controller_gave_up_at"] == pytest.approx(0.05)
        assert s["failure"].startswith("the controller gave up at t = 0.050 s (the controller's command is not finite")


def test_a_refusal_at_the_start_posture_is_an_error_not_a_verdict(h8, push, monkeypatch):
    """A controller that refuses the first step (a setup it was not built for, e.g. measured torques with a
    known delay) raises its one-line error: it is not turned into a failed run ("gave up at t = 0")."""
    from zmpguard.runtime.errors import SimulationError
    from zmpguard.runtime.running.controller import Controller

    def refusing(self, t, q, qd, *args, **kwargs):
        raise SimulationError("measured motor torques with a known delay are not built (test)")

    monkeypatch.setattr(Controller, "step_v", refusing)
    sc = replace(push, duration=0.05)
    for mode in ("on", "off"):
        with pytest.raises(SimulationError, match="known delay are not built"):
            run_row(h8, sc, parse_perturbation("noise=0.0005" if mode == "on" else "none", h8), mode)
