"""The humanoid push demo: one scenario with and without invariance control.

Runs the scenario twice (its corrective law, and ``off``), writes the data of both
runs (``.npz``, ``.csv``, summaries), the figures (ZMP Fig. 8, snapshots Fig. 9,
joint angles, mode) and ``comparison.json`` into ``out_dir``; optionally the
animation of both runs side by side (``<scenario>.gif``) and the one-file HTML
report (``<scenario>_report.html``).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from zmpguard.runtime.files import atomic_write, publish_together, staged
from zmpguard.runtime.running.simulate import SimulationResult, simulate
from zmpguard.runtime.setup.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover - annotations only
    from zmpguard.runtime.loading.library import Build

__all__ = ["DemoResult", "run_comparison", "COMPARISON_KEYS", "run_backup_comparison", "BACKUP_COMPARISON_KEYS"]

log = logging.getLogger(__name__)

#: summary entries shown side by side
COMPARISON_KEYS = ("zmp_min", "zmp_max", "max_violation_mm", "zmp_inside", "foot_tips_at", "corrective_fraction",
                   "max_friction_ratio", "min_vertical_force", "final_error",
                   "min_body_z", "recovered", "wall_s")


@dataclass
class DemoResult:
    """Both runs, the paths written, and the side-by-side summary."""

    with_ic: SimulationResult
    without_ic: SimulationResult
    files: dict[str, Path]
    renders: dict[str, Any] = field(default_factory=dict)  # "animation" / "report": what was rendered

    @property
    def comparison(self) -> dict[str, dict[str, Any]]:
        """``{"invariance": summary, "nominal": summary}``."""
        return {"invariance": self.with_ic.summary, "nominal": self.without_ic.summary}


def run_comparison(
    build: Build,
    scenario: Scenario,
    out_dir: str | Path,
    progress: Callable[[int, int], None] | None = None,
    animate: bool = False,
    report: bool = False,
    command: str | None = None,
    frame_progress: Callable[[int, int], None] | None = None,
) -> DemoResult:
    """Simulate ``scenario`` with its law and with invariance control off; write
    data and figures to ``out_dir``. ``progress(done, total)`` counts steps of both runs.

    ``animate`` also writes ``<scenario>.gif`` (both runs side by side, 30 fps at
    half speed) and ``report`` writes ``<scenario>_report.html`` (embedding that
    animation, or a lighter 15 fps one); ``frame_progress(done, total)`` counts
    the frames rendered. ``command`` (the command line) is recorded in both
    runs' provenance."""
    from zmpguard.runtime.views.plots import save_figures

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    total = 2 * scenario.n_steps

    def prog(offset: int) -> Callable[[int, int], None] | None:
        return None if progress is None else (lambda k, _n: progress(offset + k, total))

    with_ic = simulate(build, scenario.with_law(scenario.corrective_law), progress=prog(0))
    without_ic = simulate(build, scenario.with_law("off"), progress=prog(scenario.n_steps))
    if command:
        for res in (with_ic, without_ic):
            res.provenance["command"] = command
    with publish_together():  # every file of the demo, or none (a full disk halfway publishes nothing)
        files: dict[str, Path] = {}
        for res, stem in ((with_ic, f"{scenario.name}_invariance"), (without_ic, f"{scenario.name}_nominal")):
            for kind, path in res.save(out, stem).items():
                files[f"{stem}.{kind}"] = path
        for name, path in save_figures(with_ic, build.segments, out, reference=without_ic, stem=scenario.name).items():
            files[f"figure.{name}"] = path
        result = DemoResult(with_ic, without_ic, files)
        path = out / "comparison.json"
        atomic_write(path, lambda f: json.dump(result.comparison, f, indent=2))
        files["comparison"] = path
        gif = None
        if animate:
            from zmpguard.runtime.views.animate import animate as render

            anim = render([with_ic, without_ic], out / f"{scenario.name}.gif", progress=frame_progress)
            files["animation"] = anim.path
            result.renders["animation"] = anim
            gif = staged(anim.path).read_bytes()  # published with the rest, below
        if report:
            from zmpguard.runtime.views.report import write_report

            rep = write_report([with_ic, without_ic], out / f"{scenario.name}_report.html", command=command,
                               animation=gif, progress=frame_progress)
            files["report"] = rep.path
            result.renders["report"] = rep
    return result


#: summary entries of the backup demo, one foot alone beside the step
BACKUP_COMPARISON_KEYS = ("recovered", "failure", "backup_at", "touchdown_at", "step_length", "zmp_min", "zmp_max",
                          "final_error", "wall_s")


def run_backup_comparison(build: Build, scenario: Scenario, out_dir: str | Path, animate: bool = False,
                          report: bool = False, command: str | None = None,
                          frame_progress: Callable[[int, int], None] | None = None) -> tuple[dict[str, Any], dict[str, Path]]:
    """The demo of a scenario with a ``backup:`` block: the one foot alone (the scenario's law on the
    welded stance foot) beside the run with the step (:func:`~zmpguard.runtime.running.backup.simulate_backup`,
    on the backup build). Writes both runs' data, the one foot's figures and the step's two figures, with
    ``animate`` both side by side (``<scenario>.gif``), with ``report`` the step run's page
    (``<scenario>_report.html``). Returns ``({"one_foot": result, "step": result}, files)``."""
    from zmpguard.runtime.running.backup import load_backup_build, simulate_backup
    from zmpguard.runtime.views.backup_plots import save_backup_figures
    from zmpguard.runtime.views.plots import save_figures

    out = Path(out_dir)
    bb = load_backup_build(build, scenario.backup)
    one = simulate(bb, scenario, warn=False)
    step = simulate_backup(bb, scenario)
    if command:
        step.summary["command"] = command
    files: dict[str, Path] = {}
    files.update({f"one_foot.{k}": v for k, v in one.save(out, stem=f"{scenario.name}_one_foot").items()})
    files.update({f"step.{k}": v for k, v in step.save(out).items()})
    files.update({f"figure.one_foot_{k}": v for k, v in
                  save_figures(one, bb.segments, out, stem=f"{scenario.name}_one_foot").items()})
    files.update({f"figure.step_{k}": v for k, v in save_backup_figures(step, bb.segments, out).items()})
    if animate:
        from zmpguard.runtime.views.animate import animate as render

        files["animation"] = render([one, step], out / f"{scenario.name}.gif", progress=frame_progress).path
    if report:
        from zmpguard.runtime.views.report import write_report

        files["report"] = write_report([step], out / f"{scenario.name}_report.html", command=command,
                                       progress=frame_progress).path
    return {"one_foot": one, "step": step}, files
