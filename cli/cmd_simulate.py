"""``zmpguard simulate`` and ``zmpguard demo``."""

from __future__ import annotations

from pathlib import Path

import click

from zmpguard.cli.common import (LAW_CHOICES, SWITCHING_CHOICES, constraints_option, echo_json, load_robot_and_scenario, robot_options,
                                 scenario_option, table, writable_dir)
from zmpguard.cli.invocation import command_line
from zmpguard.cli.progress import LazyProgress
from zmpguard.runtime.kinds import SPATIAL, kind_of

__all__ = ["simulate", "demo"]

def _m(x: float | None) -> str:
    """A length in metres, or "n/a" for a run without a completed step."""
    return "n/a" if x is None else f"{x:.3f} m"


def _verdict_lines(rows: dict[str, dict]) -> str:
    """Why each run failed (``failure``) and its warnings, one line each (verdicts against the real foot)."""
    lines = []
    for head, s in rows.items():
        lines.append(f"{head}: " + ("recovered" if s.get("recovered") else f"not recovered: {s.get('failure')}"))
        lines += [f"{head}: warning: {w}" for w in s.get("warnings") or []]
    return "\n".join(lines)


@click.command()
@click.argument("robot")
@scenario_option
@click.option("--no-invariance", is_flag=True, help="Nominal control only (the same as --law off).")
@click.option("--law", type=click.Choice(LAW_CHOICES), default=None,
              help="Corrective law; off = invariance control off (default: the scenario's).")
@click.option("--switching", type=click.Choice(SWITCHING_CHOICES), default=None,
              help="Sampled-time switching (predictive) or the paper's law (12) exactly.")
@constraints_option
@click.option("--out", "out", type=click.Path(file_okay=False), default=None, help="Write .npz/.csv/summary here.")
@click.option("--plot", is_flag=True, help="Also write the figures (ZMP, joints, mode, snapshots) to --out.")
@click.option("--animate", "animate", is_flag=True, help="Also write the animated run (<out>/<run>.gif).")
@robot_options("the summary (and the files written)", actuators=True)
def simulate(robot, scenario, no_invariance, law, switching, constraints, out, plot, animate, build_dir, support,
             actuators, as_json) -> None:
    """Simulate ROBOT (bundled name or description file, planar or 3-D) in a scenario."""
    from zmpguard.runtime.running.simulate import simulate as run

    if no_invariance and law not in (None, "off"):
        raise click.UsageError(f"--no-invariance contradicts --law {law}; give one of them")
    if (plot or animate) and not out:
        out = "out"
    if out:
        writable_dir(out, "--out")
    build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, actuators, laws=[law],
                                        feature="constraints" if constraints else None)
    if law:
        sc = sc.with_law(law)
    if no_invariance:
        sc = sc.with_law("off")
    if switching:
        sc = sc.with_switching(switching)
    if constraints:
        sc = sc.with_constraints(constraints)
    if sc.backup is not None:  # the stepping backup: a hybrid run on the backup build
        _simulate_backup(build, sc, out, plot, as_json)
        return
    bar = LazyProgress("simulating", enabled=True)
    try:
        res = run(build, sc, progress=bar)
    finally:
        bar.close()
    spatial = kind_of(res) == SPATIAL
    if not spatial:
        res.provenance["command"] = command_line()
    from zmpguard.runtime.files import publish_together

    with publish_together():  # the data, figures and animation appear together or not at all
        files: dict[str, str] = {}
        if out:
            files.update({k: str(v) for k, v in res.save(out).items()})
        if animate:
            from zmpguard.cli.cmd_animate import write_animation

            a = write_animation([res], Path(files["npz"]).with_suffix(".gif"), quiet=as_json)
            files["animation"] = str(a.path)
            if not as_json:
                click.echo(f"animation: {a.path} ({a.frames} frames, {a.bytes / 1e6:.2f} MB, {a.seconds:.1f} s)")
        if plot:
            from zmpguard.runtime.views.plots import save_figures

            files.update({f"figure.{k}": str(v) for k, v in save_figures(res, build.segments, out).items()})
    if as_json:
        echo_json({**res.summary, "files": files} if files or spatial else res.summary)
        return
    if spatial:
        _print_spatial_run(res, build, files)
        return
    s = res.summary
    click.echo(f"{sc.name} on {build.robot}: law={s['law']} switching={s['switching']}"
               + (f" actuators={build.actuators}" if build.actuators != "motor" else ""))
    click.echo(table({"run": s}, ("zmp_min", "zmp_max", "max_violation_mm", "zmp_inside", "corrective_fraction",
                                  "final_error", "diverged", "recovered", "steps", "wall_s")))
    click.echo(_verdict_lines({"run": s}))
    for key, path in files.items():
        if key.startswith("figure."):
            click.echo(f"figure: {path}")


def _print_spatial_run(res, build, files: dict[str, str]) -> None:
    """The one-line verdict of a 3-D run and the files written."""
    s = res.summary
    verdict = "recovered" if s["recovered"] else (
        f"tipped over the {s['tip_edge']} edge at t = {s['tip_at']:.3f} s" if s["tipped"] else "not recovered")
    click.echo(f"{s.get('scenario')} on {build.robot} (3-D): law={res.law}: {verdict}; ZMP max "
               f"{s['zmp_max_outside_support'] * 1e3:+.2f} mm outside the support polygon (<= 0: inside), "
               f"min f_z {s['min_fz']:.1f} N, friction {s['max_friction_ratio']:.3f}, "
               f"{s['n_steps']} steps in {s['wall_s']:.2f} s")
    for key, path in files.items():
        click.echo(f"{key}: {path}")


#: the rows of the text table of a backup run
BACKUP_KEYS = ("backup_at", "touchdown_at", "step_length", "zmp_min", "zmp_max", "min_vertical_force_step",
               "touchdown_pull_impulse_Ns", "final_error", "final_speed", "recovered", "wall_s")
#: ... and of one that returned to one leg (backup.return_after)
RETURN_KEYS = ("return_at", "liftoff_at", "returned_at")


def _simulate_backup(build, sc, out, plot, as_json) -> None:
    """``zmpguard simulate`` for a scenario with a ``backup:`` block (zmpguard.runtime.backup)."""
    from zmpguard.runtime.running.backup import load_backup_build, simulate_backup

    bb = load_backup_build(build, sc.backup)
    res = simulate_backup(bb, sc)
    res.summary["command"] = command_line()
    files: dict[str, str] = {}
    if out:
        files.update({k: str(v) for k, v in res.save(out).items()})
    if plot:
        from zmpguard.runtime.views.backup_plots import save_backup_figures

        files.update({f"figure.{k}": str(v) for k, v in save_backup_figures(res, bb.segments, out).items()})
    if as_json:
        echo_json({**res.summary, "files": files} if files else res.summary)
        return
    s = res.summary
    click.echo(f"{sc.name} on {build.robot}: law={s['law']} backup=step")
    click.echo(table({"run": s}, BACKUP_KEYS + (RETURN_KEYS if s.get("liftoff_at") is not None else ())))
    click.echo(_verdict_lines({"run": s}))
    for key, path in files.items():
        if key.startswith("figure."):
            click.echo(f"figure: {path}")


@click.command()
@click.option("--out", "out", type=click.Path(file_okay=False), default="out/demo", show_default=True,
              help="Folder for the figures and data.")
@click.option("--scenario", "scenario", default="one_leg_push", show_default=True)
@click.option("--robot", default="humanoid8", show_default=True)
@click.option("--law", type=click.Choice([c for c in LAW_CHOICES if c != "off"]), default=None,
              help="Corrective law of the run with invariance control (default: the scenario's; the other run "
                   "is nominal control).")
@click.option("--animate", "animate", is_flag=True,
              help="Also write both runs side by side as <out>/<scenario>.gif (30 fps, half speed).")
@click.option("--report/--no-report", default=True, show_default=True,
              help="Write the one-file HTML report <out>/<scenario>_report.html.")
@robot_options("the comparison (and the files written)")
def demo(out, scenario, robot, law, animate, report, build_dir, support, as_json) -> None:
    """The humanoid push demo: the scenario with and without invariance control (a 3-D robot:
    its scenario's corrective law and off, the 3-D figures, the report)."""
    from zmpguard.runtime.studies.demo import COMPARISON_KEYS, run_comparison

    writable_dir(out, "--out")
    build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, laws=[law])
    if law:
        sc = sc.with_law(law)
    if kind_of(sc) == SPATIAL:
        _spatial_demo(build, sc, out, animate, report, as_json)
        return
    if sc.backup is not None:  # the one foot alone beside the step
        _backup_demo(build, sc, out, animate, report, as_json)
        return
    bar = LazyProgress("simulating both runs")
    frames = LazyProgress("rendering frames", enabled=not as_json)
    try:
        res = run_comparison(build, sc, out, progress=bar, animate=animate, report=report,
                             command=command_line(), frame_progress=frames)
    finally:
        bar.close()
        frames.close()
    if as_json:
        echo_json({**res.comparison, "files": {k: str(v) for k, v in sorted(res.files.items())}})
        return
    w, wo = res.with_ic.summary, res.without_ic.summary
    click.echo(f"{sc.name} on {build.robot}, {w['law']} law against nominal control ({sc.duration:g} s at "
               f"dt = {sc.dt * 1e3:g} ms; "
               f"pushes: " + ", ".join(f"{abs(p.impulse[0]):g} N s at {p.point} t={p.t:g} s" for p in sc.pushes) + ")")
    click.echo(table({"with invariance": w, "without": wo}, COMPARISON_KEYS))
    click.echo(_verdict_lines({"with invariance": w, "without": wo}))
    # the verdict is the summary's (judged against the support), not re-decided here
    click.echo(f"ZMP inside [{sc.bounds[0]:g}, {sc.bounds[1]:g}] m with invariance control: "
               f"{'yes' if w['zmp_inside'] else 'NO'} (max violation {w['max_violation_mm']:.4f} mm); "
               f"without: min {_m(wo['zmp_min'])}, max {_m(wo['zmp_max'])}")
    click.echo(f"figures and data: {Path(out).resolve()}")
    for key in sorted(res.files):
        if key.startswith("figure."):
            click.echo(f"  {res.files[key]}")
    if "animation" in res.renders:
        a = res.renders["animation"]
        click.echo(f"animation: {a.path} ({a.frames} frames, {a.bytes / 1e6:.2f} MB, rendered in {a.seconds:.1f} s, "
                   f"{a.cpu_seconds:.1f} s of CPU)")
    if "report" in res.renders:
        r = res.renders["report"]
        click.echo(f"report: {r.path} ({r.bytes / 1e6:.2f} MB with a {r.animation_bytes / 1e6:.2f} MB animation, "
                   f"written in {r.seconds:.1f} s, {r.cpu_seconds:.1f} s of CPU)")


def _backup_demo(build, sc, out: str, animate: bool, report: bool, as_json: bool) -> None:
    """``zmpguard demo --scenario S`` for a scenario with a ``backup:`` block
    (:func:`zmpguard.runtime.studies.demo.run_backup_comparison`)."""
    from zmpguard.runtime.studies.demo import BACKUP_COMPARISON_KEYS, run_backup_comparison

    frames = LazyProgress("rendering frames", enabled=not as_json)
    try:
        runs, files = run_backup_comparison(build, sc, out, animate=animate, report=report, command=command_line(),
                                            frame_progress=frames)
    finally:
        frames.close()
    sums = {"one foot": runs["one_foot"].summary, "with the step": runs["step"].summary}
    if as_json:
        echo_json({"one_foot": sums["one foot"], "step": sums["with the step"],
                   "files": {k: str(v) for k, v in sorted(files.items())}})
        return
    click.echo(f"{sc.name} on {build.robot}: the one foot alone and with the backup step")
    click.echo(table(sums, BACKUP_COMPARISON_KEYS))
    click.echo(_verdict_lines(sums))
    for key in sorted(files):
        if key.startswith("figure.") or key in ("report", "animation"):
            click.echo(f"  {files[key]}")


def _spatial_demo(build, sc, out: str, animate: bool, report: bool, as_json: bool) -> None:
    """``zmpguard demo`` on a 3-D robot (:func:`zmpguard.runtime.studies.spatial_demo.spatial_comparison`)."""
    from zmpguard.runtime.studies.spatial_demo import spatial_comparison

    bar = LazyProgress("simulating both runs")
    try:
        runs, files = spatial_comparison(build, sc, out, report=report, animate=animate, command=command_line(),
                                         progress=bar)
    finally:
        bar.close()
    if as_json:
        echo_json({"scenario": sc.name, "robot": build.robot, "runs": {k: r.summary for k, r in runs.items()},
                   "files": {k: str(v) for k, v in sorted(files.items())}})
        return
    for r in runs.values():
        _print_spatial_run(r, build, {})
    click.echo(f"figures and data: {Path(out).resolve()}")
    for key in sorted(files):
        if key.startswith("figure.") or key in ("report", "animation"):
            click.echo(f"  {files[key]}")


def _load(robot: str, scenario: str | None, build_dir: str | None):
    """Deprecated: use :func:`zmpguard.cli.common.load_robot_and_scenario` (kept for
    commands written against the earlier private helper)."""
    return load_robot_and_scenario(robot, scenario, build_dir)


#: deprecated: use :func:`zmpguard.cli.common.table`
_table = table
