"""No label of a bundled figure is clipped or overlaps another (issue 30: the margins polar figure
clipped its legends and its panels' titles sat on the 90 deg labels).

Each figure is drawn with Agg and its text inspected by bounding box: titles, the suptitle, axis
labels, legends (the axes' and the figure's) and the tick labels inside the view limits must lie
inside the figure; titles, axis labels and legends must not overlap one another, and a title or a
legend must not overlap its own axes' tick labels. Texts placed in an axes (names, values, annotations)
must lie inside the figure and overlap neither one another nor those labels. The study, 3-D,
validation, backup, constraint,
robustness, failure and actuator figures, the phase slice (n > 1) and the bench's scaling figure are
drawn from small stand-in results (the plot functions read only these
attributes, made up here so that no big build or MuJoCo run is needed), the run and phase figures
from a single-joint run. The 3-D animation's figure is checked at a frame, its moving artists set.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from zmpguard.runtime.studies.margin_plots import margins_figure, montecarlo_figure, polar_margins


def layout_problems(fig) -> list[str]:
    """What is clipped or overlaps in ``fig`` (an empty list when the layout is clean)."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    items, notes = [], []  # notes: the texts placed in an axes (names, values, annotations)
    if fig._suptitle is not None and fig._suptitle.get_text():
        items.append(("suptitle", fig._suptitle.get_window_extent(r)))
    for i, leg in enumerate(fig.legends):
        items.append((f"fig.legend{i}", leg.get_window_extent(r)))
    for i, t in enumerate(fig.texts):  # figure-level titles (an animation's row titles)
        if t.get_text() and t.get_visible() and not t.get_animated() and t is not fig._suptitle:
            items.append((f"fig.text{i}", t.get_window_extent(r)))
    for i, ax in enumerate(fig.axes):
        for name, t in (("title", ax.title), ("xlabel", ax.xaxis.label), ("ylabel", ax.yaxis.label)):
            if t.get_text() and t.get_visible():
                items.append((f"ax{i}.{name}", t.get_window_extent(r)))
        if ax.get_legend() is not None:
            items.append((f"ax{i}.legend", ax.get_legend().get_window_extent(r)))
        notes += [(f"ax{i}.text {t.get_text()[:24]!r}", t.get_window_extent(r)) for t in ax.texts
                  if t.get_text().strip() and t.get_visible() and not t.get_animated()]
        if not ax.axison:  # an axes drawn without its axis (the animation's views): no tick labels
            ticks = []
        elif ax.name == "rectilinear":  # tick labels outside the view limits are not drawn
            (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
            ticks = [t for t in ax.get_xticklabels() if x0 <= t.get_position()[0] <= x1]
            ticks += [t for t in ax.get_yticklabels() if y0 <= t.get_position()[1] <= y1]
        else:
            ticks = ax.get_xticklabels() + ax.get_yticklabels()
        items += [(f"ax{i}.tick {t.get_text()!r}", t.get_window_extent(r)) for t in ticks
                  if t.get_text() and t.get_visible()]
    out = [f"{n} clipped: {tuple(round(v) for v in b.bounds)} in {round(W)} x {round(H)}"
           for n, b in items + notes if b.x0 < -0.5 or b.y0 < -0.5 or b.x1 > W + 0.5 or b.y1 > H + 0.5]
    labels = [(n, b) for n, b in items if ".tick" not in n]
    out += [f"{n1} overlaps {n2}" for n1, b1 in notes for n2, b2 in labels if b1.overlaps(b2)]
    out += [f"{n1} overlaps {n2}" for (n1, b1), (n2, b2) in itertools.combinations(notes, 2) if b1.overlaps(b2)]
    out += [f"{n1} overlaps {n2}" for (n1, b1), (n2, b2) in itertools.combinations(labels, 2) if b1.overlaps(b2)]
    out += [f"{n1} overlaps {n2}" for n1, b1 in labels if n1.endswith(("title", "legend"))
            for n2, b2 in items if ".tick" in n2 and n2.split(".")[0] == n1.split(".")[0] and b1.overlaps(b2)]
    return out


class _MarginMap:
    """What the margins figures read of a :class:`~zmpguard.runtime.studies.margins.MarginMap`."""

    robot, scenario, tol = "humanoid8", "one_leg_push", 0.5
    times = [2.0]
    laws = ["weighted", "nearest", "min-norm", "off"]
    points = ["shoulder", "hip", "head", "swing_heel"]

    def curve(self, point, t, law):
        d = np.arange(0.0, 360.0, 30.0)
        return d, 20.0 + 10.0 * np.cos(np.radians(d)) + self.laws.index(law)


def _montecarlo():
    """What the Monte-Carlo figures read of a study: laws, binned rates, the pushes."""
    rng = np.random.default_rng(0)
    d, m = rng.uniform(0, 360, 200), rng.uniform(0, 50, 200)
    return SimpleNamespace(
        robot="humanoid8", samples=200, laws=["weighted", "off"],
        curve=lambda law: [{"lo": a, "hi": a + 5.0, "n": 10, "rate": 1.0 - a / 50, "ci": (0.8 - a / 50, 1.0 - a / 60)}
                           for a in range(0, 50, 5)],
        records=[{"law": law, "direction_deg": float(a), "impulse": float(i), "recovered": bool(i < 25)}
                 for law in ("weighted", "off") for a, i in zip(d, m)])


def test_the_checker_finds_a_clipped_legend_and_an_overlap():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3))
    ax = fig.add_subplot(projection="polar")
    ax.plot([0, 1], [1, 2], label="a")
    ax.legend(loc="lower left", bbox_to_anchor=(-0.1, -0.3))  # the old placement, pushed further out
    ax.set_title("a title")  # on the 90 deg label without a pad
    problems = layout_problems(fig)
    assert any("legend clipped" in p for p in problems) and any(p.startswith("ax0.title") for p in problems), problems


@pytest.mark.parametrize("name, make", [
    ("margins_figure", lambda: margins_figure(_MarginMap())),
    ("margins_figure, one point", lambda: margins_figure(type("OnePoint", (_MarginMap,), {"points": ["hip"]})())),
    ("polar_margins", lambda: polar_margins(_MarginMap(), "shoulder")),
    ("montecarlo_figure", lambda: montecarlo_figure(_montecarlo())),
])
def test_study_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []


def test_run_figures_have_no_clipped_or_overlapping_labels(build_root):
    from zmpguard.runtime import load_build, load_scenario
    from zmpguard.runtime.running.simulate import simulate
    from zmpguard.runtime.views.plots import plot_joints, plot_mode, plot_snapshots, plot_zmp

    b = load_build("single_joint", build_root=build_root)
    sc = load_scenario("single_joint_push", b.joint_names, b.point_names, b.support)
    with_ic, without_ic = simulate(b, sc), simulate(b, sc.with_law("off"))
    figures = {"zmp": plot_zmp(with_ic, without_ic), "joints": plot_joints(with_ic, without_ic),
               "mode": plot_mode(with_ic), "snapshots": plot_snapshots(with_ic, b.segments, without_ic)}
    problems = {k: layout_problems(f) for k, f in figures.items()}
    assert not any(problems.values()), problems


@pytest.mark.heavy
def test_phase_figures_have_no_clipped_or_overlapping_labels(build_root):
    from zmpguard.runtime import load_build
    from zmpguard.runtime.studies import phase
    from zmpguard.runtime.studies.phase_plots import equilibrium_figure, portrait_figure, switching_figure

    sj = load_build("single_joint", build_root=build_root)
    sw = phase.switched_boundedness(sj, -0.1, 0.1, 0.0, grid=7, horizon=1.0)
    left = phase.portrait(sj, -0.1, grid=5, horizon=1.0, box=sw.box)
    right = phase.portrait(sj, 0.1, grid=5, horizon=1.0, box=sw.box)
    figures = {"portrait": portrait_figure(left), "switching": switching_figure(left, right, sw),
               "equilibrium": equilibrium_figure(sj, phase.equilibria(sj, -0.1)[0][0])}
    problems = {k: layout_problems(f) for k, f in figures.items()}
    assert not any(problems.values()), problems


# -- stand-ins of 3-D, MuJoCo, backup and robustness results (the attributes the figures read) --

_DT = 1e-3
_SOLE = np.array([[-0.1, -0.065], [0.11, -0.065], [0.11, 0.065], [-0.1, 0.065]])


def _push(t=0.2, impulse=(7.0, 4.0, 0.0), point="chest"):
    from zmpguard.runtime.setup.fields import Push

    return Push(t, point, tuple(impulse))


def _stick3d(n: int, lean: float = 0.0) -> tuple[np.ndarray, list[str], list[list[int]]]:
    """A three-link 1.3 m stick robot swaying over ``n + 1`` samples, its points every 10 ms
    (NaN between, as runs store them)."""
    t = np.arange(n + 1) * _DT
    a = 0.05 * np.sin(2 * np.pi * t) + lean * t
    z = np.array([0.08, 0.88, 1.28])
    P = np.full((n + 1, 3, 4), np.nan)
    rows = np.arange(0, n + 1, 10)
    for k in rows:
        pts = [np.zeros(3)] + [np.array([np.sin(a[k]) * h, 0.3 * np.sin(a[k]) * h, np.cos(a[k]) * h]) for h in z]
        P[k] = np.array(pts).T
    return P, ["joint:ankle", "joint:ankle2", "joint:hip", "chest"], [[0, 1], [1, 2], [2, 3]]


class _Run3d:
    """A 3-D run (own plant or, ``mujoco=True``, a MuJoCo run with its measured CoP)."""

    kind = "spatial"

    def __init__(self, law: str = "nearest", mujoco: bool = False, n: int = 1200, tip: bool = False):
        from zmpguard.runtime.spatial import polygon_edges

        self.t = np.arange(n + 1) * _DT
        ts = self.t[:-1]
        self.zmp = np.stack([0.05 * np.sin(3 * ts), 0.03 * np.sin(5 * ts)], axis=1)
        if tip:
            self.zmp[600:, 0] = 0.05 + 0.4 * (ts[600:] - 0.6)
        self.xi = self.zmp * 1.3
        self.support_polygon, self.margin, self.law, self.robot = _SOLE, 0.005, law, "stand_in3d"
        E, d = polygon_edges(_SOLE)
        self.edges_active = (self.zmp @ E.T - d) > -0.006
        self.wrench = np.tile([0.0, 0.0, 400.0, 0.0, 0.0, 0.0], (n, 1))
        self.points, self.point_names, self.segments = _stick3d(n, lean=0.5 if tip else 0.0)
        self.pushes = [_push()]
        self.summary = {}
        if mujoco:
            self.engine = "mujoco"
            self.cop = self.zmp + 0.002
            self.lift = np.maximum(0.0, np.sin(4 * self.t)) * 1e-3
            self.tilt_deg = 2.0 * np.sin(4 * self.t)
            self.summary = {"rolled_at": 0.8 if tip else None}

    @property
    def admissible(self):
        return _SOLE * 0.9


def _push_sweep():
    m = np.arange(5.0, 45.0, 2.5)
    return {law: [{"magnitude": float(x), "max_lift_mm": 0.01 * x ** 2 if x > 20 else 0.0,
                   "final_posture_error": 1e-4 * np.exp(x / 6), "recovered": bool(x < 30 + 5 * k)} for x in m]
            for k, law in enumerate(("nearest", "capture", "off"))}


def _animation_frame(runs):
    from zmpguard.runtime.views.animate import compose, frame_times

    times = frame_times(float(runs[0].t[-1]), 10, 1.0)
    fig, panels, _size = compose(runs, times)
    f = 5
    for p in panels:
        for a in p.update(f, float(times[f])):
            a.set_animated(False)
        p.status.set_text(p.status_at(f, float(times[f]))[0])
        p.status.set_animated(False)
    return fig


@pytest.mark.parametrize("name, make", [
    ("plot_zmp_top", lambda: __import__("zmpguard.runtime.views.spatial_plots", fromlist=["x"]).plot_zmp_top(
        [_Run3d(), _Run3d("off", tip=True)], ["with invariance control (nearest)", "without invariance control"])),
    ("plot_zmp_top, MuJoCo", lambda: __import__("zmpguard.runtime.views.spatial_plots", fromlist=["x"]).plot_zmp_top(
        [_Run3d(mujoco=True), _Run3d("off", mujoco=True)], ["nearest, MuJoCo", "off, MuJoCo"])),
    ("plot_zmp_time", lambda: __import__("zmpguard.runtime.views.spatial_plots", fromlist=["x"]).plot_zmp_time(
        [_Run3d(), _Run3d("off", tip=True)])),
    ("plot_push_sweep", lambda: __import__("zmpguard.runtime.views.spatial_plots", fromlist=["x"]).plot_push_sweep(
        _push_sweep(), title="stand_in3d, torso pushes to the left")),
    ("plot_sole_lift", lambda: __import__("zmpguard.runtime.views.validate_plots", fromlist=["x"]).plot_sole_lift(
        [_Run3d(mujoco=True), _Run3d("off", mujoco=True, tip=True)], ["nearest, MuJoCo", "off, MuJoCo"])),
    ("plot_snapshots_3d", lambda: __import__("zmpguard.runtime.views.spatial_plots", fromlist=["x"]).plot_snapshots_3d(
        _Run3d(), [0.0, 0.3, 0.6, 1.1], views=((12, -60), (0, 0)))),
    ("animation, 3-D pair", lambda: _animation_frame([_Run3d(), _Run3d("off", tip=True)])),
    ("animation, 3-D MuJoCo", lambda: _animation_frame([_Run3d(mujoco=True)])),
])
def test_3d_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []


def _scenario2d(name="one_leg_push", duration=2.0, impulse=(15.0, 0.0), point="shoulder"):
    from zmpguard.runtime.setup.fields import Push

    return SimpleNamespace(name=name, dt=_DT, duration=duration, pushes=(Push(0.3, point, impulse),))


def _stick2d(n: int, step: float = 0.0) -> np.ndarray:
    """A planar three-link stick robot's points (N + 1, 2, 4: heel, ankle, hip, shoulder) every 10 ms."""
    t = np.arange(n + 1) * _DT
    a = 0.1 * np.sin(3 * t)
    P = np.full((n + 1, 2, 4), np.nan)
    for k in range(0, n + 1, 10):
        P[k] = np.array([[-0.05, 0.0], [0.0, 0.08], [0.8 * np.sin(a[k]) + step * t[k], 0.88],
                         [1.3 * np.sin(a[k]) + step * t[k], 1.38]]).T
    return P


def _validation():
    """A planar MuJoCo validation: both runs, the nominal one tipping at 0.9 s."""
    n = 2000
    t = np.arange(n + 1) * _DT
    sc = _scenario2d()
    runs = {}
    for name, tip in (("invariance", None), ("nominal", 0.9)):
        cop = 0.05 + 0.08 * np.sin(3 * t[:-1])
        pitch = np.where(t > (tip or 9), np.radians(8) * (t - (tip or 9)), 0.0)
        pts = _stick2d(n)
        rows = np.arange(0, n + 1, 10)
        runs[name] = SimpleNamespace(
            scenario=sc, t=t, cop=cop, zmp=cop - 0.003, foot=np.stack([0 * t, 0 * t, pitch], axis=1),
            heel_z=np.maximum(0, 0.3 * np.sin(pitch)), toe_z=np.zeros(n + 1), summary={"tipped_at": tip},
            points=pts[rows], point_t=t[rows])
    return SimpleNamespace(runs=runs, summary={"support": (-0.07, 0.2), "bounds": (-0.065, 0.195),
                                               "scenario": "one_leg_push"})


def _backup():
    """A backup step: the trigger at 0.35 s, touchdown at 0.7 s, 0.3 m ahead."""
    n = 2500
    t = np.arange(n + 1) * _DT
    ts = t[:-1]
    mode = np.where(ts < 0.35, 0, np.where(ts < 0.7, 1, 2))
    cop_s = 0.05 + 0.1 * np.sin(4 * ts)
    return SimpleNamespace(
        t=t, mode=mode, cop_s=cop_s, zmp=np.where(mode == 2, 0.25 + 0.02 * np.sin(4 * ts), cop_s),
        cop_sw=np.where(mode == 2, 0.4, np.nan), xi=0.1 + 0.3 * ts, impact={"sole": [0.3]},
        points=_stick2d(n, step=0.1), point_names=["heel", "joint:ankle", "joint:hip", "shoulder"],
        scenario=_scenario2d("one_leg_push_hard", 2.5, (30.0, 0.0)),
        summary={"support": (-0.07, 0.2), "backup_at": 0.35, "touchdown_at": 0.7, "recovered": True,
                 "step_length": 0.3, "sole_length": 0.27})


def _active():
    from zmpguard.runtime.params import KINDS

    n = 2000
    act = np.zeros((n, len(KINDS)))
    act[300:600, 0] = act[350:380, 1] = 1.0
    inf = np.zeros(n)
    inf[360:365] = 1
    return SimpleNamespace(t=np.arange(n + 1) * _DT, scenario=_scenario2d(), active=act, infeasible=inf)


def _robustness():
    modes = ["on", "off", "exact"]
    rows = [{"perturb": spec, **{m: {"final_error": 10.0 ** (-3 + k + 0.5 * i), "cop_vs_zmp_mm": 0.5 + 3 * i + k,
                                     "push_limit": 30.0 - 4 * i - k, "recovered": i + k < 3}
                                 for k, m in enumerate(modes)}}
            for i, spec in enumerate(["mass=+10%", "com_x=+1cm", "delay=10ms", "friction=0.5", "kp=-20%"])]
    return SimpleNamespace(robot="humanoid8", scenario="one_leg_push", modes=modes, rows=rows)


@pytest.mark.parametrize("name, make", [
    ("plot_cop_vs_zmp", lambda: __import__("zmpguard.runtime.views.validate_plots", fromlist=["x"]).plot_cop_vs_zmp(
        _validation())),
    ("plot_foot", lambda: __import__("zmpguard.runtime.views.validate_plots", fromlist=["x"]).plot_foot(_validation())),
    ("plot_validation_snapshots", lambda: __import__("zmpguard.runtime.views.validate_plots", fromlist=["x"])
     .plot_validation_snapshots(_validation(), [[0, 1], [1, 2], [2, 3]])),
    ("plot_support (backup)", lambda: __import__("zmpguard.runtime.views.backup_plots", fromlist=["x"]).plot_support(
        _backup())),
    ("plot_step_snapshots (backup)", lambda: __import__("zmpguard.runtime.views.backup_plots", fromlist=["x"])
     .plot_step_snapshots(_backup(), [[0, 1], [1, 2], [2, 3]])),
    ("plot_active (constraints)", lambda: __import__("zmpguard.runtime.views.constraint_plots", fromlist=["x"])
     .plot_active(_active())),
    ("plot_robustness", lambda: __import__("zmpguard.runtime.studies.robustness", fromlist=["x"]).plot_robustness(
        _robustness())),
])
def test_validation_backup_constraint_and_robustness_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []


class _FailureStudy:
    """What the failure criterion's figures read of a study: its names and the confusion matrix."""

    robot, scenario, law = "humanoid8", "one_leg_push", "weighted"

    def confusion(self, margin=None):
        rng = np.random.default_rng(1)
        return {"tp": 412, "fn": 5, "fp": 9, "tn": 574, "precision": 0.979, "recall": 0.988, "n": 1000,
                "margin": 0.01 if margin is None else margin, "lead_times_s": rng.exponential(0.05, 412),
                "warning_times_s": rng.exponential(0.2, 412)}


def _capture_run(law="weighted", fails=False):
    n = 2000
    t = np.arange(n + 1) * _DT
    ts = t[:-1]
    zmp = 0.05 * np.sin(3 * ts)
    xi = zmp + (0.3 * ts if fails else 0.02 * np.sin(5 * ts))
    com = np.full((n + 1, 2), np.nan)
    com[::10, 0] = 0.02 * np.sin(3 * t[::10]) - (0.1 * t[::10] if fails else 0.0)
    flag = np.zeros(n, bool)
    if fails:
        flag[700:] = True
    return SimpleNamespace(t=t, zmp=zmp, capture=xi, capture_omega=np.full(n, 3.2), com=com, failure_flag=flag,
                           summary={"recovered": not fails, "support": (-0.07, 0.2)},
                           scenario=SimpleNamespace(name="one_leg_push", controller=SimpleNamespace(law=law), dt=_DT,
                                                    bounds=(-0.065, 0.195), admissible=(-0.065, 0.195)))


def _capture_pair():
    from zmpguard.runtime.studies.failure import capture_figure

    fig = capture_figure(_capture_run(), support=(-0.07, 0.2), label="weighted")
    return capture_figure(_capture_run("off", fails=True), ax=fig.axes[0], support=(-0.07, 0.2), label="off",
                          color="C1")


@pytest.mark.parametrize("name, make", [
    ("study_figure", lambda: __import__("zmpguard.runtime.studies.failure", fromlist=["x"]).study_figure(
        _FailureStudy())),
    ("confusion_figure", lambda: __import__("zmpguard.runtime.studies.failure", fromlist=["x"]).confusion_figure(
        _FailureStudy())),
    ("lead_time_figure", lambda: __import__("zmpguard.runtime.studies.failure", fromlist=["x"]).lead_time_figure(
        _FailureStudy(), kind="warning")),
    ("capture_figure, two runs", _capture_pair),
    ("com_phase_figure", lambda: __import__("zmpguard.runtime.studies.failure", fromlist=["x"]).com_phase_figure(
        [_capture_run(), _capture_run("off", fails=True)], edge=-0.065, inset=0.01)),
])
def test_failure_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []


def _mujoco_backup_series():
    """The per-step series of a MuJoCo backup run (validate_backup): touchdown at 0.7 s, 0.3 m ahead."""
    n = 2500
    t = np.arange(n) * _DT
    mode = np.where(t < 0.35, 0, np.where(t < 0.7, 1, 2))
    cop = 0.05 + 0.1 * np.sin(4 * t)
    return {"t": t, "mode": mode, "cop_s": cop, "model_cop_s": cop + 0.002, "cop_sw": np.full(n, 0.4),
            "model_cop_sw": np.full(n, 0.41), "sole_x": np.full(n, 0.3), "pitch": 0.3 * np.sin(6 * t),
            "sole_z": np.where((t > 0.35) & (t < 0.7), 0.04 * np.sin(np.pi * (t - 0.35) / 0.35), 0.0)}


_BACKUP_SUMMARY = {"scenario": "one_leg_push_hard", "backup_at": 0.35, "touchdown_at": 0.7, "recovered": True,
                   "step_length": 0.3, "max_stance_pitch_deg": 0.42}


@pytest.mark.parametrize("name, make", [
    ("plot_mujoco_support", lambda: __import__("zmpguard.runtime.views.backup_plots", fromlist=["x"])
     .plot_mujoco_support(_mujoco_backup_series(), _BACKUP_SUMMARY, (-0.07, 0.2), 0.27)),
    ("plot_mujoco_feet", lambda: __import__("zmpguard.runtime.views.backup_plots", fromlist=["x"])
     .plot_mujoco_feet(_mujoco_backup_series(), _BACKUP_SUMMARY)),
])
def test_mujoco_backup_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []


def _actuator_runs():
    """The same push under the motor model and rigid actuators (what the actuator figures read)."""
    from zmpguard.runtime.setup.fields import Push

    n = 2000
    t = np.arange(n + 1) * _DT
    sc = SimpleNamespace(name="one_leg_push", dt=_DT, admissible=(0.005, 0.295), bounds=(0.0, 0.3),
                         pushes=(Push(0.3, "shoulder", (42.0, 0.0)),), controller=SimpleNamespace(law="weighted"))
    runs = {}
    for k, mode in enumerate(("motor", "rigid")):
        tau = np.stack([40 * np.sin(3 * t + k), 20 * np.cos(2 * t)], axis=1)
        runs[mode] = SimpleNamespace(t=t, zmp=0.15 + 0.1 * np.sin(4 * t[:-1] + k), tau=tau, scenario=sc,
                                     joint_names=["ankle", "hip"])
    return runs


@pytest.mark.parametrize("name, make", [
    ("plot_actuator_zmp", lambda: __import__("zmpguard.runtime.studies.actuators", fromlist=["x"])
     .plot_actuator_zmp(_actuator_runs())),
    ("plot_actuator_torque", lambda: __import__("zmpguard.runtime.studies.actuators", fromlist=["x"])
     .plot_actuator_torque(_actuator_runs(), "ankle", rate=True)),
])
def test_actuator_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []


# -- the phase slice (n > 1) and the bench's scaling figure, from stand-ins --

def _slice():
    from zmpguard.runtime.studies.phase import Equilibrium, SliceField

    n = 8  # humanoid8's slice: the note names the other seven joints
    eq = Equilibrium(q=np.full(n, 0.1), qd=np.zeros(n), rstar=0.1, eigenvalues=np.array([3.2, -3.2, -1.0 + 2.0j]),
                     eigenvectors=np.eye(2 * n)[:, :3], type="saddle", com_x=0.1, denominator=1.0)
    axes = (np.linspace(-0.2, 0.4, 25), np.linspace(-1.5, 1.5, 25))
    X, Y = np.meshgrid(*axes)
    return SliceField(equilibrium=eq, coords=(0, n), labels=("q[ankle]", "qd[ankle]"), axes=axes,
                      U=Y, V=10.0 * (X - 0.1), c1sq=np.ones_like(X))


def _scaling():
    rows = [{"kind": kind, "n": n, "compile_s": 2.0 * n ** 1.6,
             "callgrind_instr_per_step": {"generated": 900.0 * n ** 1.3, "pinocchio_cpp": 3000.0 * n ** 1.1},
             "generated_step_us": 0.4 * n ** 1.3, "pinocchio_step_us": 1.2 * n ** 1.1}
            for kind in ("chain", "tree") for n in (2, 4, 8, 16, 32)]
    fits = {kind: {"generated_callgrind": 1.3, "pinocchio_callgrind": 1.1, "generated_step": 1.31,
                   "pinocchio_step": 1.12, "generated_compile": 1.6} for kind in ("chain", "tree")}
    return {"rows": rows, "fits": fits, "peer_compile_s": 95.0}


def _scaling_figure():
    from matplotlib.figure import Figure

    from zmpguard.bench.plots import plot_scaling

    fig = Figure(figsize=(15, 4.2))
    return plot_scaling(_scaling(), ax=fig.subplots(1, 3))


def _slice_figure():
    from zmpguard.runtime.studies.phase_plots import slice_figure

    return slice_figure(_slice())


@pytest.mark.parametrize("name, make", [("slice_figure", _slice_figure), ("plot_scaling", _scaling_figure)])
def test_slice_and_scaling_figures_have_no_clipped_or_overlapping_labels(name, make):
    assert layout_problems(make()) == []
