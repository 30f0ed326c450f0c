"""The failure criterion: when ZMP control will not succeed any more (the paper's open question).

**Definition.** Every step the generated controller computes the capture point of the
whole-body CoM, ``xi = c_x + c_x' / omega0`` with ``omega0 = sqrt(g / c_z)``
(:mod:`zmpguard.codegen.capture`, logged as ``xi``), and raises the flag ``fail`` when

    xi < y_l - d     or     xi > y_u + d        (d = ``fail_margin``, m)

with ``[y_l, y_u]`` the controller's ZMP interval (the other parts of the flag: the ZMP off
the real foot, an unloaded foot, a body point about to touch the ground). Why: with the ZMP anywhere on the
foot, ``xi' = omega0 (xi - r) - L'/(m c_z omega0)``, so a capture point beyond the
edge runs away from it at the rate ``omega0`` (the unstable eigenvalue of the zero
dynamics with the ZMP held at that edge is about ``omega0``, see ``zmpguard phase``);
only angular momentum (arms, trunk) can bring it back, a bounded reserve that ``d``
stands for. The flag is a function of the measured state alone, so it rises in the
step the push arrives for pushes far beyond the reserve, and as ``xi`` runs away
for the marginal ones.

**Under law: capture** the law itself spends that reserve: it swings the trunk, arms and
swing leg to bring the capture point back, and recovers pushes whose ``xi`` went well
beyond 20 mm. The criterion then watches the quantity the law keeps,
``xi_f = xi + cp_alpha L / (m c_z omega0)`` (logged ``xi_f``; ``xi`` for the other laws),
with the law's own margin ``fail_margin`` = 50 mm (``CAPTURE_DEFAULTS["fail_margin_capture"]``;
a scenario's ``controller.capture.fail_margin`` overrides it for every law). Both were
chosen on the training seed 1 only (300 pushes per posture): over ``alpha`` in
{0, 0.25, ..., 1.25} and the 10 mm grid of margins, the smallest margin with precision
>= 0.96 and recall >= 0.97 in both postures (0.96, not 0.95: room for the sampling
error of about 0.015 with some 160 failures). That was ``alpha = 0.5``, the law's own
``cp_alpha``, at 50 mm (precision 0.963 / 0.975, recall 1.000 / 0.981, leaning /
mid-foot); ``alpha = 0`` needed 70 mm, 0.25 and 0.75 60 mm, 1 80 mm. The held-out
seed 2 is reported in the README.

``predicted_failure_at`` (s, or None) is the first time the flag is up on the own plant (the
summary and ``--json`` carry it), and on a real contact the first time it has held at every
step over ``FAIL_DWELL`` = 5 ms (:mod:`zmpguard.runtime.running.criterion`: a one-step
transient of an impulse the contact takes predicts nothing);
:class:`~zmpguard.runtime.controller.Controller` calls its ``on_failure`` callback at that
step (the backup trigger for a stepping controller).

**Evaluation.** :func:`failure_study` runs random pushes (the Monte-Carlo
distribution of :mod:`zmpguard.runtime.montecarlo`, same seeds and samples) and
compares the prediction with the ground truth, the summary's ``recovered`` (judged
against the real foot): the confusion matrix of "will not recover", precision,
recall, and the lead time from the push to the prediction. It also records, for a
grid of margins ``d``, when the flag would have risen, so a margin can be chosen on
one seed and checked on another (:meth:`FailureStudy.sweep`).
"""

from __future__ import annotations

import logging
import time as _time
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from zmpguard.runtime.errors import DistributionError, SimulationError
from zmpguard.runtime.kinds import require_kind
from zmpguard.runtime.running.criterion import OWN_PLANT_DWELL, sustained_onset
from zmpguard.runtime.setup.scenario import Scenario
from zmpguard.runtime.studies.executors import default_chunk, run_tasks
from zmpguard.runtime.studies.montecarlo import Distribution, load_distribution, sample_push
from zmpguard.runtime.studies.probes import law_scenarios, probe_scenario

__all__ = ["LATE", "MARGIN_GRID", "predicted_failure_at", "capture_excess", "com_phase", "FailureStudy", "failure_study",
           "study_figure", "confusion_figure", "lead_time_figure", "capture_figure", "com_phase_figure"]

log = logging.getLogger(__name__)

#: a failure whose verdict comes more than this after the push (s) counts as "late" in the figures
LATE = 0.05
#: margins d (m) at which every study records when the flag would have risen
MARGIN_GRID: tuple[float, ...] = tuple(round(0.005 * k, 3) for k in range(0, 31))


def predicted_failure_at(res: Any, after: float | None = None, dwell: float = OWN_PLANT_DWELL) -> float | None:
    """First time (s) the compiled failure flag of a run has held over ``dwell`` s (counted at or
    after ``after``; :func:`~zmpguard.runtime.running.criterion.sustained_onset`; default the own
    plant's rule, the flag itself), or None. None too for a build that does not log the flag."""
    flag = getattr(res, "failure_flag", None)
    if flag is None or len(flag) == 0:
        return None
    return sustained_onset(res.t, flag, res.scenario.dt if getattr(res, "scenario", None) is not None else None,
                           dwell, after)


def capture_excess(res: Any) -> np.ndarray:
    """Per step, how far the criterion's capture point is beyond the controller's ZMP interval
    (m; negative inside): ``max(y_l - xi_f, xi_f - y_u)`` with ``xi_f`` the logged ``xi_f``
    (``xi`` itself, under ``law: capture`` the law's kept capture point), or ``xi`` for a run
    that does not carry it. NaN where it is not finite."""
    y_l, y_u = res.scenario.admissible
    xi = np.asarray(res.capture_f if getattr(res, "capture_f", None) is not None else res.capture, float)
    return np.maximum(y_l - xi, xi - y_u)


def _first_over(t: np.ndarray, ex: np.ndarray, d: float, after: float, dt: float) -> float | None:
    # a non-finite capture point (the state blew up) counts as beyond every margin; the own
    # plant's rule, as the summary's prediction
    return sustained_onset(t, (ex > d) | ~np.isfinite(ex), dt, OWN_PLANT_DWELL, after)


def _failed_at(summary: Mapping[str, Any]) -> float | None:
    """When the run's own verdict says it failed (s): the first of the summary's timed
    reasons (tipping, lift-off, ground, divergence); the run's end for a final-posture
    failure; None if it recovered."""
    if summary.get("recovered"):
        return None
    reason = summary.get("failure") or ""
    if "t = " in reason:
        try:
            return float(reason.split("t = ")[1].split(" s")[0])
        except ValueError:  # pragma: no cover - the summary's own format
            pass
    return float(summary.get("duration") or 0.0)


def _run(build: Any, base: Scenario, dist: Distribution, seed: int, indices: Sequence[int],
         stop_after_failure: bool = True) -> list[dict[str, Any]]:
    """One task: simulate the samples, one record each (``stop_after_failure``: the failed runs end
    :data:`~zmpguard.runtime.running.simulate.STOP_AFTER_FAILURE` s after their first failure)."""
    from zmpguard.runtime.running.simulate import STOP_AFTER_FAILURE, WHOLE_RUN, simulate

    out = []
    for i in indices:
        s = sample_push(dist, seed, i, base.duration, base.dt)
        sc = probe_scenario(base, s["point"], s["direction_deg"], s["impulse"], s["time"])
        # a failed run ends STOP_AFTER_FAILURE s after its first failure: its verdict and failure time are
        # the full run's; a prediction later than that warns of nothing
        res = simulate(build, sc, chunk=WHOLE_RUN, warn=False,
                       stop_after_failure=STOP_AFTER_FAILURE if stop_after_failure else None)
        if res.capture is None:
            raise SimulationError("this build does not log the capture point; regenerate it "
                                  "(zmpguard generate --force)")
        summ = res.summary
        t = res.t[:len(res.capture)]
        ex = capture_excess(res)
        # the push acts at the start of step round(time / dt): that sample is the first after it
        t_push = round(s["time"] / base.dt) * base.dt
        # the other parts of the criterion (ZMP beyond the interval by d, unloaded foot, ground
        # clearance) recorded per margin too, so that a margin can be chosen after the runs
        y_l, y_u = sc.admissible
        zx = np.maximum(y_l - res.zmp, res.zmp - y_u)
        other = (res.fz <= 0) | (zx > (sc.constraints.zmp_margin or 0.0) + 1e-4)
        if res.clearance is not None:
            other |= res.clearance < 0
        ex_all = np.where(other, np.inf, ex)
        rec = dict(s, recovered=bool(summ["recovered"]), failure=summ.get("failure"),
                   failed_at=_failed_at(summ), predicted_at=summ.get("predicted_failure_at"), t_push=t_push,
                   motor_saturated_at=summ.get("motor_saturated_at"), stopped_at=summ.get("stopped_at"),
                   over=[_first_over(t, ex_all, d, 0.0, base.dt) for d in MARGIN_GRID],
                   over_cp=[_first_over(t, ex, d, 0.0, base.dt) for d in MARGIN_GRID])
        out.append(rec)
    return out


@dataclass
class FailureStudy:
    """Random pushes with the criterion's prediction and the ground truth, one record each.

    Each record: the push (``index``, ``point``, ``direction_deg``, ``impulse`` N s,
    ``time`` s), ``recovered`` (ground truth), ``predicted_at`` (s or None: the compiled
    flag at the scenario's ``fail_margin``), ``t_push`` (the sample of the push),
    ``over`` (per :data:`MARGIN_GRID` margin, the first time the flag would be up), ``over_cp`` (the
    capture-point part alone) and ``stopped_at`` (s: a failed run ends
    :data:`~zmpguard.runtime.running.simulate.STOP_AFTER_FAILURE` s after its first failure, its verdict,
    ``failed_at`` and any prediction up to then the full run's; a time in ``over``/``over_cp`` later than
    that is None: it warns of nothing; None: the run went to its end)."""

    robot: str
    scenario: str
    law: str
    seed: int
    samples: int
    fail_margin: float
    distribution: Distribution
    records: list[dict[str, Any]]
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def _pred(self, margin: float | None) -> list[float | None]:
        if margin is None:
            return [r["predicted_at"] for r in self.records]
        k = int(np.argmin(np.abs(np.asarray(MARGIN_GRID) - margin)))
        if abs(MARGIN_GRID[k] - margin) > 1e-9:
            raise SimulationError(f"margin {margin:g} m is not on the recorded grid (0 to 0.15 m by 0.005 m)")
        return [r["over"][k] for r in self.records]

    def confusion(self, margin: float | None = None) -> dict[str, Any]:
        """Confusion matrix of "will not recover" (positive: predicted to fail / failed):
        ``tp, fp, fn, tn``, ``precision``, ``recall`` (None where undefined), the lead
        times (s) of the true positives from the push to the prediction, their median
        and 90th percentile, and how many predictions came before the push."""
        pred = self._pred(margin)
        tp = fp = fn = tn = early = 0
        lead: list[float] = []
        warn: list[float] = []
        late_lead: list[float] = []
        late_n = 0
        for r, p in zip(self.records, pred):
            # failures whose own verdict comes more than LATE s after the push (not a push that
            # throws the ZMP off the foot at once): the ones a prediction can warn of
            late = not r["recovered"] and r.get("failed_at") is not None and r["failed_at"] - r["t_push"] > LATE
            late_n += late
            if late and p is not None:
                late_lead.append(max(0.0, p - r["t_push"]))
            fail, said = not r["recovered"], p is not None
            if said and p < r["t_push"] - 1e-9:
                early += 1
            if fail and said:
                tp += 1
                lead.append(max(0.0, p - r["t_push"]))
                if r.get("failed_at") is not None:
                    warn.append(r["failed_at"] - p)
            elif said:
                fp += 1
            elif fail:
                fn += 1
            else:
                tn += 1
        prec = tp / (tp + fp) if tp + fp else None
        rec = tp / (tp + fn) if tp + fn else None
        lt = np.asarray(lead)
        return {"margin": self.fail_margin if margin is None else margin, "tp": tp, "fp": fp, "fn": fn, "tn": tn,
                "precision": prec, "recall": rec, "n": len(self.records),
                "lead_median_s": float(np.median(lt)) if lt.size else None,
                "lead_p90_s": float(np.percentile(lt, 90)) if lt.size else None,
                "lead_max_s": float(lt.max()) if lt.size else None,
                "before_push": early, "at_push_step": int(np.sum(lt < 1e-9)),
                "late_failures": late_n, "late_predicted": len(late_lead),
                "late_lead_median_s": float(np.median(late_lead)) if late_lead else None,
                "late_within_100ms": float(np.mean(np.asarray(late_lead) <= 0.1)) if late_lead else None,
                "warning_median_s": float(np.median(warn)) if warn else None,
                "lead_times_s": lt.tolist(), "warning_times_s": [float(w) for w in warn]}

    def sweep(self) -> list[dict[str, Any]]:
        """:meth:`confusion` at every margin of :data:`MARGIN_GRID` (lead times left out)."""
        out = []
        for d in MARGIN_GRID:
            c = self.confusion(d)
            c.pop("lead_times_s")
            c.pop("warning_times_s")
            out.append(c)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "FailureStudy":
        """The study back from the JSON ``zmpguard failure --out`` writes (``to_dict`` plus
        ``records``), e.g. to redraw its figures without running it again."""
        def spec(v: Any) -> tuple[str, tuple[float, ...]]:
            if isinstance(v, Mapping):
                (kind, vals), = v.items()
                return str(kind), tuple(float(x) for x in vals)
            return "fixed", (float(v),)

        try:
            d = data["distribution"]
            dist = Distribution(tuple(d["points"]), tuple(float(w) for w in d["points"].values()),
                                spec(d["direction_deg"]), spec(d["impulse"]), spec(d["time"]))
            return cls(str(data["robot"]), str(data["scenario"]), str(data["law"]), int(data["seed"]),
                       int(data["samples"]), float(data["fail_margin"]), dist, list(data["records"]),
                       float(data.get("wall_s", 0.0)))
        except (KeyError, TypeError, ValueError) as exc:
            raise SimulationError(f"not a failure study written by zmpguard failure --out ({exc}); "
                                  "run the study again") from None

    def to_dict(self, sweep: bool = True) -> dict[str, Any]:
        """The ``--json`` object (records left out)."""
        c = self.confusion()
        return {"robot": self.robot, "scenario": self.scenario, "law": self.law, "seed": self.seed,
                "samples": self.samples, "fail_margin": self.fail_margin,
                "distribution": self.distribution.to_dict(), "confusion": c,
                "failures": sum(not r["recovered"] for r in self.records), "wall_s": self.wall_s,
                **({"sweep": self.sweep()} if sweep else {}), **self.extra}


def failure_study(
    build: Any,
    scenario: Scenario,
    samples: int,
    seed: int = 0,
    distribution: "str | Mapping[str, Any] | Distribution | None" = None,
    law: str | None = None,
    executor: Executor | None = None,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    stop_after_failure: bool = True,
) -> FailureStudy:
    """Run ``samples`` random pushes (the Monte-Carlo distribution and seeds) under ``law``
    (default: the scenario's corrective law) and record prediction and verdict.
    ``executor``: any ``concurrent.futures.Executor`` (None: serially here). ``stop_after_failure``
    (the default): a failed run ends :data:`~zmpguard.runtime.running.simulate.STOP_AFTER_FAILURE` s after
    its first failure (its record's ``stopped_at``; False: every run to its end)."""
    require_kind(build, "failure", getattr(build, "robot", None))
    from zmpguard.runtime.studies.montecarlo import MAX_SAMPLES
    from zmpguard.runtime.studies.probes import check_count, check_study_steps

    samples = check_count(samples, "--samples", MAX_SAMPLES, "each sample is a run and a record", DistributionError)
    check_study_steps(samples, scenario.n_steps, "--samples", DistributionError)
    dist = distribution if isinstance(distribution, Distribution) else load_distribution(distribution, build,
                                                                                         scenario)
    lw = law or scenario.corrective_law
    base = law_scenarios(scenario, [lw])[lw]
    margin = float(base.controller_params(build.description).fail_margin)
    size = default_chunk(samples, workers, per_worker=20, at_least=10)
    tasks = [(build, base, dist, int(seed), list(range(a, min(samples, a + size))), bool(stop_after_failure))
             for a in range(0, samples, size)]
    t0 = _time.perf_counter()
    parts = run_tasks(executor, _run, tasks, progress)
    wall = _time.perf_counter() - t0
    recs = sorted((r for part in parts for r in part), key=lambda r: r["index"])
    log.info("failure study: %d samples in %.1f s", samples, wall)
    return FailureStudy(build.robot, scenario.name, lw, int(seed), samples, margin, dist, recs, wall)


# ------------------------------------------------------------------------------------------ figures
def _axes(ax: Any, size: tuple[float, float] = (5.0, 4.0)) -> tuple[Any, Any]:
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    return fig, fig.add_subplot(1, 1, 1)


def study_figure(study: FailureStudy, margin: float | None = None) -> Any:
    """One figure of three panels: :func:`confusion_figure`, the push-to-prediction and the
    prediction-to-verdict histograms (:func:`lead_time_figure`); returns the figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(18.2, 5.2))
    axes = fig.subplots(1, 3)
    confusion_figure(study, ax=axes[0], margin=margin)
    lead_time_figure(study, ax=axes[1], margin=margin)
    lead_time_figure(study, ax=axes[2], margin=margin, kind="warning")
    fig.tight_layout()
    return fig


def confusion_figure(study: FailureStudy, ax: Any = None, margin: float | None = None) -> Any:
    """The confusion matrix of "will not recover" as an annotated 2 x 2 image; returns the figure."""
    c = study.confusion(margin)
    fig, ax = _axes(ax)
    M = np.array([[c["tp"], c["fn"]], [c["fp"], c["tn"]]], dtype=float)
    ax.imshow(M, cmap="Blues")
    for i in range(2):
        for j in range(2):
            ax.text(j, i, f"{int(M[i, j])}", ha="center", va="center",
                    color="white" if M[i, j] > 0.5 * M.max() else "black", fontsize=14)
    ax.set_xticks([0, 1], ["predicted: fails", "predicted: recovers"])
    ax.set_yticks([0, 1], ["fails", "recovers"])
    ax.set_ylabel("ground truth (summary's recovered)")
    p = "n/a" if c["precision"] is None else f"{c['precision']:.3f}"
    r = "n/a" if c["recall"] is None else f"{c['recall']:.3f}"
    ax.set_title(f"{study.scenario}, {study.law}: d = {c['margin'] * 1e3:g} mm\nprecision {p}, recall {r}, "
                 f"n = {c['n']}", fontsize=9)
    return fig


def lead_time_figure(study: FailureStudy, ax: Any = None, margin: float | None = None, kind: str = "push",
                     top_ms: float = 500.0, bin_ms: float = 10.0) -> Any:
    """Histogram over the predicted failures (log counts) of the time from the push to the
    prediction (``kind="push"``, ms) or from the prediction to the run's own failure verdict
    (``kind="warning"``: the time a backup controller gets). Times beyond ``top_ms`` go to
    the last bin."""
    if kind not in ("push", "warning"):
        raise SimulationError(f"kind must be 'push' or 'warning', found {kind!r}")
    c = study.confusion(margin)
    fig, ax = _axes(ax)
    lt = np.asarray(c["lead_times_s" if kind == "push" else "warning_times_s"]) * 1e3
    if lt.size:
        edges = np.arange(0.0, top_ms + bin_ms, bin_ms)
        ax.hist(np.clip(lt, 0.0, top_ms - 1e-9), bins=edges, color="C0" if kind == "push" else "C2", log=True)
        med = float(np.median(lt))
        ax.axvline(min(med, top_ms), color="k", ls="--", lw=1, label=f"median {med:.0f} ms")
        if kind == "push":
            ax.axvline(100.0, color="C3", ls=":", lw=1, label="100 ms")
        ax.legend(fontsize=8)
    what = "push to prediction" if kind == "push" else "prediction to the failure verdict"
    ax.set_xlabel(f"{what} [ms] (last bin: >= {top_ms:g} ms)")
    ax.set_ylabel("failures predicted")
    ax.set_title(f"{study.scenario}, {study.law}: {what} (n = {lt.size})", fontsize=9)
    return fig


def capture_figure(res: Any, ax: Any = None, support: Sequence[float] | None = None, label: str | None = None,
                   color: str = "C0") -> Any:
    """ZMP (solid), capture point (dashed) and the support (grey band) against time for one run
    (a :class:`~zmpguard.runtime.simulate.SimulationResult` of a build that logs the capture point);
    the predicted failure as a vertical line. Call again with the same ``ax`` to overlay a second run."""
    fig, ax = _axes(ax, (8.0, 4.0))
    t = res.t[:len(res.zmp)]
    heel, toe = support if support is not None else res.summary.get("support", res.scenario.bounds)
    if not getattr(ax, "_zmpguard_support", False):
        ax.axhspan(heel, toe, color="0.9", zorder=0, label="support")
        ax._zmpguard_support = True
    name = label or res.scenario.controller.law
    # a welded-foot run is physical only until the real foot would tip or a body point reaches
    # the ground: from there on it is drawn faint over a grey band
    summ = res.summary or {}
    ends = [x for x in (summ.get("foot_tips_at"), _failed_at(summ) if "t = " in (summ.get("failure") or "") else None)
            if x is not None]
    k = int(np.searchsorted(t, min(ends))) + 1 if ends else len(t)
    xi = np.clip(res.capture, heel - 0.5, toe + 0.5) if res.capture is not None else None  # a fall leaves the picture
    ax.plot(t[:k], res.zmp[:k], color=color, lw=1.2, label=f"ZMP ({name})")
    if xi is not None:
        ax.plot(t[:k], xi[:k], color=color, lw=1.0, ls="--", label=f"capture point ({name})")
    if k < len(t):
        ax.plot(t[k - 1:], res.zmp[k - 1:], color=color, lw=0.6, alpha=0.3)
        if xi is not None:
            ax.plot(t[k - 1:], xi[k - 1:], color=color, lw=0.6, ls="--", alpha=0.3)
        ax.axvspan(t[k - 1], t[-1], color="0.8", alpha=0.35, lw=0, zorder=0,
                   label=f"{name}: not physical after {t[k - 1]:.3f} s")
    tf = predicted_failure_at(res)
    if tf is not None:
        ax.axvline(tf, color=color, ls=":", lw=1)
    ax.set_ylim(heel - 0.25, toe + 0.15)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("x [m]")
    ax.legend(fontsize=7, loc="lower right")
    rec = res.summary.get("recovered")
    ax.set_title(f"{res.scenario.name}: ZMP and capture point" + (f" ({name}: {'recovered' if rec else 'fails'})"
                                                                  if rec is not None else ""), fontsize=9)
    return fig


def com_phase(res: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, c_x, c_x')`` of a run at the samples where the CoM was stored (s, m, m/s);
    ``c_x' = omega0 (xi - c_x)`` from the logged capture point."""
    if res.com is None or res.capture is None:
        raise SimulationError("the run has no CoM or capture point (a build without them)")
    n = len(res.capture)
    idx = np.flatnonzero(np.isfinite(res.com[:n, 0]))
    cx = res.com[idx, 0]
    return res.t[idx], cx, res.capture_omega[idx] * (res.capture[idx] - cx)


def com_phase_figure(runs: Sequence[Any], ax: Any = None, after: float | None = None, edge: float | None = None,
                     omega: float | None = None, inset: float | None = None) -> Any:
    """The CoM phase plane ``(c_x, c_x')`` of several runs (from ``after`` s on) with the
    separatrix of the zero dynamics with the ZMP held at ``edge`` (m): the stable eigen-line
    ``c_x' = -omega (c_x - edge)`` of the saddle (``omega`` 1/s, its unstable eigenvalue; the
    capture point equals ``edge`` on it). States left of it fall with the ZMP at the edge;
    ``law: capture`` keeps the state right of the line shifted by ``inset``."""
    fig, ax = _axes(ax, (6.0, 4.5))
    lo = edge if edge is not None else runs[0].scenario.admissible[0]
    for k, res in enumerate(runs):
        t, cx, cxd = com_phase(res)
        sel = t >= after if after is not None else np.ones(t.shape, bool)
        ok = "recovers" if res.summary.get("recovered") else "falls"
        ax.plot(cx[sel], cxd[sel], color=f"C{k}", lw=1.2, label=f"{res.scenario.controller.law} ({ok})")
        if sel.any():
            ax.plot(cx[sel][0], cxd[sel][0], "o", color=f"C{k}", ms=4)
    om = omega if omega is not None else float(np.nanmedian(runs[0].capture_omega))
    x = np.linspace(lo - 0.1, lo + 0.35, 50)
    ax.plot(x, -om * (x - lo), color="k", lw=1, ls="--", label=f"separatrix: xi = {lo:.3f} m (omega {om:.2f} 1/s)")
    if inset:
        ax.plot(x, -om * (x - lo - inset), color="0.5", lw=1, ls=":", label=f"xi = {lo + inset:.3f} m (the law's bound)")
    ax.axvline(lo, color="0.7", lw=0.8)
    ax.set_xlim(lo - 0.1, lo + 0.35)
    ax.set_ylim(-1.2, 0.8)
    ax.set_xlabel("CoM x [m]")
    ax.set_ylabel("CoM x' [m/s]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("CoM phase plane after the push, ZMP held at the heel", fontsize=9)
    return fig
