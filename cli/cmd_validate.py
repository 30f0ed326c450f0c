"""``zmpguard validate``: the compiled controller against real contact (MuJoCo, free foot)."""

from __future__ import annotations

import click

from zmpguard.cli.common import (LAW_CHOICES, echo_json, load_robot_and_scenario, robot_options, scenario_option,
                                 table, writable_dir)
from zmpguard.cli.invocation import command_line
from zmpguard.cli.progress import LazyProgress
from zmpguard.runtime.kinds import SPATIAL, kind_of

__all__ = ["validate"]

_ROWS = ("max_pitch_deg", "max_heel_lift_mm", "max_toe_lift_mm", "slip_mm", "cop_min", "cop_max", "cop_vs_zmp_mm",
         "partial_contact_fraction", "tipped", "tipped_at", "max_joint_diff_rad", "max_zmp_diff_mm", "recovered")


@click.command()
@click.argument("robot")
@scenario_option
@click.option("--engine", type=click.Choice(["mujoco"]), default="mujoco", show_default=True, help="Simulator.")
@click.option("--law", type=click.Choice([c for c in LAW_CHOICES if c != "off"]), default=None,
              help="Corrective law of the run with invariance control (default: the scenario's; the other run "
                   "is nominal control).")
@click.option("--margin", type=float, default=0.0, show_default=True,
              help="ZMP margin (m): sets the scenario's constraints.zmp_margin (0: keep the scenario's); "
                   "verdicts use the real foot.")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None, help="Write validate.json, data, figures here.")
@click.option("--plot", is_flag=True, help="Also write the figures (CoP vs ZMP, foot pitch and lift, snapshots) to --out.")
@click.option("--animate", "animate", is_flag=True,
              help="Also write both runs side by side, as MuJoCo moved them, to <out>/<scenario>_mujoco.gif.")
@click.option("--report", "report", is_flag=True,
              help="Also write the one-file HTML report <out>/<scenario>_mujoco_report.html.")
@robot_options("the summary")
def validate(robot, scenario, engine, law, margin, out, plot, animate, report, build_dir, support, as_json) -> None:
    """Run ROBOT's scenario on MuJoCo with the stance foot free (a 3-D robot: the sole on a free
    joint), with and without invariance control."""
    from zmpguard.runtime.contact.validate import require_mujoco, validate as run

    require_mujoco()
    if (plot or animate or report) and not out:
        out = "out"
    if out:
        writable_dir(out, "--out")
    build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, laws=[law])
    if law:
        sc = sc.with_law(law)
    if sc.backup is not None:  # the stepping backup on MuJoCo with both feet free
        _validate_backup(build, sc, out, plot, as_json, animate, report)
        return
    spatial = kind_of(sc) == SPATIAL
    bar = LazyProgress("validating on MuJoCo")
    try:
        res = run(build, sc, engine=engine, margin=margin, progress=bar)
    finally:
        bar.close()
    if not spatial:
        res.meta.setdefault("provenance", {})["command"] = command_line()
    if out:
        res.save(out)
    renders = {}
    if animate or report:
        from pathlib import Path

        if spatial:
            runs = list(res.runs.values())
        else:
            from zmpguard.runtime.contact.mujoco_result import from_validation

            runs = list(from_validation(res).values())
        stem = Path(out) / f"{sc.name}_mujoco"
        gif = None
        if animate:
            from zmpguard.cli.cmd_animate import write_animation

            a = write_animation(runs, stem.with_suffix(".gif"), quiet=as_json)
            renders["animation"] = str(a.path)
            gif = a.path.read_bytes() if report else None
            if not as_json:
                click.echo(f"animation: {a.path} ({a.frames} frames, {a.bytes / 1e6:.2f} MB, {a.seconds:.1f} s)")
        if report:
            from zmpguard.cli.cmd_report import write_html_report

            rep = write_html_report(runs, Path(f"{stem}_report.html"), animation=gif, quiet=as_json)
            renders["report"] = str(rep.path)
            if not as_json:
                click.echo(f"report: {rep.path} ({rep.bytes / 1e6:.2f} MB)")
    if plot:
        from zmpguard.runtime.views.validate_plots import save_validation_figures

        for path in save_validation_figures(res, build.segments, out).values():
            if not as_json:
                click.echo(f"figure: {path}")
    if spatial:
        _print_spatial(res, build, as_json, renders)
        return
    s = res.summary
    if as_json:
        echo_json({**s, **({"files": renders} if renders else {})})
        return
    c = s["contact"]
    click.echo(f"{sc.name} on {build.robot} in MuJoCo (free foot; dt {c['timestep'] * 1e3:g} ms, "
               f"{c['integrator']}, {c['cone']} cone, solref {c['solref'][0]:g} {c['solref'][1]:g}, "
               f"friction {c['friction']:g}); controller keeps the ZMP in [{s['bounds'][0]:g}, {s['bounds'][1]:g}] m, "
               f"foot [{s['support'][0]:g}, {s['support'][1]:g}] m")
    click.echo(f"static CoP - ZMP: {s['static_cop_error_mm']:.2g} mm; model check (M, gravity) "
               f"{max(s['model_check'].values()):.1g} relative")
    for w in s["warnings"]:
        click.echo(f"warning: {w}")
    click.echo(table({"with invariance": s["invariance"], "without": s["nominal"]}, _ROWS))
    for name, label in (("invariance", "with invariance"), ("nominal", "without")):
        if s[name]["failure"]:
            click.echo(f"{label}: not recovered: {s[name]['failure']}")
    if out:
        click.echo(f"data: {out}")


def _print_spatial(res, build, as_json: bool, renders: dict) -> None:
    """The verdict of each 3-D MuJoCo run, one line each (or the JSON object)."""
    rows = res.summary
    if as_json:
        echo_json({"scenario": res.scenario.name, "runs": rows, **({"files": renders} if renders else {})})
        return
    for law, s in rows.items():
        verdict = "recovered" if s["recovered"] else (
            f"the sole rolled about an edge at t = {s['rolled_at']:.3f} s" if s["rolled"] else "not recovered")
        click.echo(f"{res.scenario.name} on {build.robot} (MuJoCo, sole free): law={law}: {verdict}; sole lift max "
                   f"{s['max_lift_mm']:.2f} mm, tilt max {s['max_tilt_deg']:.2f} deg, CoP - ZMP at rest "
                   f"{s['cop_vs_zmp_before_push_mm']:.2g} mm")


#: the rows of the text table of a backup run on MuJoCo
_BACKUP_ROWS = ("backup_at", "touchdown_at", "step_length", "touchdown_impulse_Ns", "touchdown_peak_force_N",
                "max_stance_pitch_deg", "max_stance_lift_mm", "max_step_lift_after_touchdown_mm", "step_slip_mm",
                "final_error", "recovered")


def _validate_backup(build, sc, out, plot, as_json, animate=False, report=False) -> None:
    """``zmpguard validate`` for a scenario with a ``backup:`` block (zmpguard.runtime.contact.validate_backup):
    with ``--out`` the series and summary (``<scenario>_mujoco_backup.npz``/``.json``), with ``--plot`` the
    figures, with ``--animate``/``--report`` the animation and the report of the MuJoCo run."""
    from zmpguard.runtime.contact.validate_backup import mujoco_backup_result, save_mujoco_backup, validate_backup
    from zmpguard.runtime.running.backup import load_backup_build, sole_length

    bb = load_backup_build(build, sc.backup)
    series: dict = {}
    bar = LazyProgress("validating the backup on MuJoCo")
    try:
        s = validate_backup(bb, sc, series=series, progress=bar)
    finally:
        bar.close()
    s["command"] = command_line()
    files = {}
    if out:
        stem = f"{sc.name}_mujoco_backup"
        files = {k: str(v) for k, v in save_mujoco_backup(out, stem, series, s, sc, bb).items()}
        if animate or report:
            from pathlib import Path

            run = mujoco_backup_result(series, s, sc, bb.joint_names, bb.point_names, bb.segments, bb.description)
            gif = None
            if animate:
                from zmpguard.cli.cmd_animate import write_animation

                a = write_animation([run], Path(out) / f"{stem}.gif", quiet=as_json)
                files["animation"] = str(a.path)
                gif = a.path.read_bytes() if report else None
            if report:
                from zmpguard.cli.cmd_report import write_html_report

                files["report"] = str(write_html_report([run], Path(out) / f"{stem}_report.html", animation=gif,
                                                        quiet=as_json).path)
        if plot:
            from zmpguard.runtime.views.backup_plots import save_mujoco_backup_figures

            files.update({f"figure.{k}": str(v) for k, v in
                          save_mujoco_backup_figures(series, s, bb.support, sole_length(bb), out, stem).items()})
        s["files"] = files
    if as_json:
        echo_json(s)
        return
    click.echo(f"{sc.name} on {build.robot} in MuJoCo (both feet free), backup: step")
    click.echo(table({"run": s}, _BACKUP_ROWS + (("return_at", "liftoff_at", "returned_at")
                                                  if s.get("liftoff_at") is not None else ())))
    click.echo("run: " + ("recovered" if s["recovered"] else f"not recovered: {s['failure']}"))
    for v in files.values():
        click.echo(f"wrote {v}")
