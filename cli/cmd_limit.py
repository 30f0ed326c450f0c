"""``zmpguard limit``: the largest push a robot recovers from, with and without invariance control."""

from __future__ import annotations

import click

from zmpguard.cli.common import (LAW_CHOICES, constraints_option, echo_json, load_robot_and_scenario, robot_options,
                                 scenario_option)

__all__ = ["limit"]


@click.command()
@click.argument("robot")
@scenario_option
@click.option("--push", "index", type=int, default=0, show_default=True, help="Which push of the scenario to scale.")
@click.option("--law", "laws", multiple=True, type=click.Choice(LAW_CHOICES),
              help="Laws to compare (repeatable; off = invariance control off; default: the scenario's law and off).")
@constraints_option
@click.option("--max", "hi", type=float, default=100.0, show_default=True, help="Upper end of the search, N s.")
@click.option("--tol", type=float, default=0.1, show_default=True, help="Bracket width, N s.")
@click.option("--engine", "engines", multiple=True, type=click.Choice(["own", "mujoco"]),
              help="3-D robots: judge on the own plant (sole welded) and/or on MuJoCo with the sole free "
                   "(repeatable; default own).")
@click.option("--verdict", type=click.Choice(["recovered", "flat"]), default="recovered", show_default=True,
              help="3-D robots on MuJoCo: recovered (not tipped, the sole flat and the posture back at the end) "
                   "or flat (recovered and no sole corner ever 0.5 mm above the floor).")
@click.option("--sweep", metavar="START:STOP:STEP",
              help="3-D robots: instead of bisecting, run the push at every magnitude START, START + STEP, ... "
                   "<= STOP (N s) per law and engine (checks that recovery is monotone in the magnitude).")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="With --sweep: write sweep_<robot>_<scenario>.json and .png (the figure) here.")
@robot_options("the limits", actuators=True)
def limit(robot, scenario, index, laws, constraints, hi, tol, engines, verdict, sweep, out, build_dir, support,
          actuators, as_json) -> None:
    """Bisect the magnitude of one push of ROBOT's scenario for the largest recoverable one."""
    import numpy as np

    from zmpguard.cli.cmd_spatial import is_spatial_robot, limit_spatial_cli
    from zmpguard.runtime.running.batch import push_limits

    if sweep is not None or out is not None:
        from zmpguard.cli.cmd_spatial import parse_sweep, sweep_spatial_cli

        if sweep is None:
            raise click.UsageError("--out is for --sweep (a 3-D robot's push sweep)")
        if not is_spatial_robot(robot):
            raise click.UsageError("--sweep is for 3-D robots; planar robots: zmpguard limit ROBOT bisects")
        sweep_spatial_cli(robot, scenario, index, list(laws), list(engines) or ["mujoco"], parse_sweep(sweep), out,
                          build_dir, as_json)
        return
    if engines:  # 3-D robots on their own plant and/or on MuJoCo with the sole free
        if not is_spatial_robot(robot):
            raise click.UsageError("--engine is for 3-D robots; planar robots: zmpguard validate ROBOT for MuJoCo")
        if constraints:
            raise click.UsageError("--constraints is for planar robots; edit the 3-D scenario's constraints: block")
        limit_spatial_cli(robot, scenario, index, list(laws), list(engines), hi, tol, build_dir, as_json, verdict)
        return
    if verdict != "recovered":
        raise click.UsageError("--verdict is for 3-D robots (with --engine); planar robots: zmpguard validate ROBOT")
    build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, actuators, laws=laws,
                                        feature="constraints" if constraints else None)
    if constraints:
        sc = sc.with_constraints(constraints)
    laws = list(laws) or [sc.corrective_law, "off"]
    res = push_limits(build, sc, laws, index=index, hi=hi, tol=tol)
    if as_json:
        echo_json({"scenario": sc.name, "robot": build.robot, "actuators": sc.actuators,
                   "limits": [r.to_dict() for r in res]})
        return
    p = sc.pushes[index]
    click.echo(f"{sc.name}: push {index} at {p.point}, t = {p.t:g} s (scenario: {float(np.linalg.norm(p.impulse)):g} N s)"
               + (f", {sc.actuators} actuators" if sc.actuators != "motor" else ""))
    for r in res:
        if r.limit != r.limit:  # NaN
            click.echo(f"  {r.law:>9s}: not recovered even with this push at 0 N s (the rest of the scenario "
                       "already loses balance)")
            continue
        note = " (the search bound itself recovered)" if r.bracket_hit else ""
        click.echo(f"  {r.law:>9s}: largest recoverable {r.limit:7.2f} N s (+-{r.tol:g}, {len(r.runs)} runs){note}")
