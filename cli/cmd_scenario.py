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
              help="World x (m) the start posture's CoM stands over (default: mid-foot).")
@click.option("--joint", default=None, help="The joint turned to balance (default: the heaviest at the foot).")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@support_option
@json_option("what was written")
def init(robot: str, out: str, com_x: float | None, joint: str | None, force: bool,
         support: tuple[float, float] | None, as_json: bool) -> None:
    """Write a commented scenario for ROBOT (bundled name, YAML or URDF) to -o/--output."""
    if out is None:
        raise click.UsageError("missing option '-o' / '--output' FILE: the scenario file to write")
    from zmpguard.codegen.scenario_template import write_template

    info = write_template(robot, out, com_x=com_x, joint=joint, force=force,
                          support=tuple(support) if support else None)
    if as_json:
        click.echo(json.dumps(info))
    else:
        click.echo(f"{info['path']}: scenario for {info['robot']}, CoM over x = {info['com_x']:.4f} m "
                   f"(support [{info['support'][0]:g}, {info['support'][1]:g}] m)")
