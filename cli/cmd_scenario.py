"""``zmpguard scenario init``: write a commented scenario template for a robot."""

from __future__ import annotations

import json

import click

from zmpguard.cli.common import json_option, output_file_option, support_option

__all__ = ["scenario"]


@click.group("scenario")
def scenario() -> None:
    """Scenario files: write a template to start from."""


@scenario.command("init")
@click.argument("robot")
@output_file_option("The scenario file to write (YAML); required.")
@click.option("--com-x", type=float, default=None,
              help="World x (m) the start posture's CoM stands over (default: mid-foot; 3-D: the polygon's centre).")
@click.option("--com-y", type=float, default=None,
              help="3-D robots: world y (m) the CoM stands over (default: the polygon's centre).")
@click.option("--joint", default=None, help="The joint turned to balance (default: the heaviest at the foot).")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@support_option
@json_option("what was written")
def init(robot: str, out: str, com_x: float | None, com_y: float | None, joint: str | None, force: bool,
         support: tuple[float, float] | None, as_json: bool) -> None:
    """Write a commented scenario for ROBOT (bundled name, YAML or URDF) to -o/--output."""
    if out is None:
        raise click.UsageError("missing option '-o' / '--output' FILE: the scenario file to write")
    from zmpguard.codegen.scenario_template import write_template
    from zmpguard.runtime.kinds import SPATIAL, kind_of

    info = write_template(robot, out, com_x=com_x, joint=joint, force=force,
                          support=tuple(support) if support else None, com_y=com_y)
    if as_json:
        click.echo(json.dumps(info))
    elif kind_of(info) == SPATIAL:
        c = info["com"]
        click.echo(f"{info['path']}: 3-D scenario for {info['robot']}, CoM over ({c[0]:.4f}, {c[1]:.4f}) m of the sole, "
                   f"a {info['impulse']:g} N s push at {info['push_point']}")
    else:
        click.echo(f"{info['path']}: scenario for {info['robot']}, CoM over x = {info['com_x']:.4f} m "
                   f"(support [{info['support'][0]:g}, {info['support'][1]:g}] m)")
