"""``zmpguard actuators``: one scenario under both actuator modes, side by side (motor model vs rigid)."""

from __future__ import annotations

from pathlib import Path

import click

from zmpguard.cli.common import LAW_CHOICES, echo_json, load_robot, robot_options, table, writable_dir

__all__ = ["actuators"]

_KEYS = ("recovered", "zmp_min", "zmp_max", "max_violation_mm", "intersample_violation_mm", "corrective_fraction",
         "mode_switches", "max_torque", "max_torque_step", "max_torque_rate", "torque_steps_over_10", "final_error")


@click.command("actuators")
@click.argument("robot")
@click.option("--scenario", "scenario", default=None, help="Bundled scenario name or YAML file (default: the robot's); "
              "its gains must be given as omega (a triple pole for the motor model, a double pole for rigid).")
@click.option("--law", type=click.Choice(LAW_CHOICES), default=None, help="Law of both runs (default: the scenario's).")
@click.option("--limits", "limit_laws", multiple=True, type=click.Choice(LAW_CHOICES),
              help="Also bisect the push limit of push 0 under these laws, in both modes (repeatable).")
@click.option("--substeps", type=click.IntRange(1, 64), default=4, show_default=True,
              help="Sub-steps per step for the inter-sample ZMP check.")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Write the comparison figures (ZMP, torque, torque rate) and comparison.json here.")
@robot_options("the comparison")
def actuators(robot, scenario, law, limit_laws, substeps, out, build_dir, support, as_json) -> None:
    """Run ROBOT's scenario with the motor model and with rigid actuators; compare."""
    import json

    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.files import atomic_write_text
    from zmpguard.runtime.setup.scenario import default_scenario, load_scenario_for
    from zmpguard.runtime.studies.actuators import compare_actuators, plot_actuator_torque, plot_actuator_zmp

    if out:
        writable_dir(out, "--out")
    builds = {m: load_robot(robot, build_dir, support, actuators=m, feature="actuators") for m in ("motor", "rigid")}
    if scenario is None:
        try:
            scenario = default_scenario(builds["motor"].robot)
        except ScenarioError as exc:
            raise ScenarioError(f"{exc}; pass --scenario FILE") from None
    sc = load_scenario_for(builds["motor"], scenario)
    say = (lambda msg: None) if as_json else (lambda msg: click.echo(msg, err=True))
    cmp = compare_actuators(builds, sc, law=law, limit_laws=limit_laws, substeps=substeps, say=say)
    rows = cmp["rows"]
    files: dict[str, str] = {}
    if out:
        runs = cmp["runs"]
        w0 = (sc.pushes[0].t - 0.1, sc.pushes[0].t + 0.6) if sc.pushes else None
        figs = {"zmp": plot_actuator_zmp(runs), "zmp_push": plot_actuator_zmp(runs, window=w0),
                "torque": plot_actuator_torque(runs, window=w0), "torque_rate": plot_actuator_torque(runs, window=w0,
                                                                                                 rate=True)}
        for name, fig in figs.items():
            path = Path(out) / f"{sc.name}_actuators_{name}.png"
            fig.savefig(path, dpi=120)
            files[f"figure.{name}"] = str(path)
        path = Path(out) / f"{sc.name}_actuators.json"
        atomic_write_text(path, json.dumps({"scenario": sc.name, "robot": builds["motor"].robot, "rows": rows},
                                           indent=1, default=str) + "\n")
        files["comparison"] = str(path)
    if as_json:
        echo_json({"scenario": sc.name, "robot": builds["motor"].robot, "rows": rows, "files": files})
        return
    click.echo(f"{sc.name} on {builds['motor'].robot}: motor model (r = 1) vs rigid actuators (r = 0)")
    click.echo(table(rows, _KEYS))
    for mode, row in rows.items():
        for lw, lim in (row.get("push_limits") or {}).items():
            click.echo(f"  {mode:>5s} {lw:>9s}: largest recoverable push 0: "
                       + ("not recovered at 0 N s" if lim is None else f"{lim:.2f} N s"))
    for key, path in files.items():
        click.echo(f"{key}: {path}")
