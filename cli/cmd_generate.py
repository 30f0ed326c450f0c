"""``zmpguard generate``: generate and compile (or reuse) the build of a robot."""

from __future__ import annotations

import json
import logging

import click

from zmpguard.cli.cmd_import import import_from_options, import_options
from zmpguard.cli.common import actuators_option, build_dir_option, support_option

__all__ = ["generate"]

log = logging.getLogger(__name__)


@click.command("generate")
@click.argument("description")
@build_dir_option("-o", "--output")
@click.option("--opt-level", type=click.IntRange(0, 3), default=2, show_default=True,
              help="Compiler optimisation level -O<N>.")
@click.option("--native", is_flag=True, help="Compile with -march=native (not portable).")
@click.option("--force", is_flag=True, help="Rebuild even when a valid build of the same key exists.")
@support_option
@actuators_option
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@import_options
def generate(description: str, build_dir: str | None, opt_level: int, native: bool, force: bool,
             support: tuple[float, float] | None, as_json: bool, actuators: str | None = None,
             stance_link: str | None = None,
             keep: str | None = None, lock: str | None = None, ground_z: float | None = None,
             points: tuple[str, ...] = (), motor_K: str | None = None, fix_inertia: bool = False,
             axis_tolerance: float | None = None) -> None:
    """Generate C code for DESCRIPTION (YAML/URDF path or bundled robot name) and compile it.

    With --stance-link, DESCRIPTION is a real robot's 3-D URDF, imported as by ``zmpguard import``.
    """
    from zmpguard.codegen.build import BuildOptions, build
    from zmpguard.codegen.description import load_description

    if stance_link:
        desc = import_from_options(description, stance_link, keep, lock, support, ground_z, points, motor_K,
                                   fix_inertia, axis_tolerance).description
    else:
        if (keep or lock or ground_z is not None or points or motor_K is not None or fix_inertia
                or axis_tolerance is not None):
            from zmpguard.runtime.errors import DescriptionError

            raise DescriptionError("--keep/--lock/--ground-z/--point/--motor-K/--fix-inertia import a 3-D "
                                   "URDF: give --stance-link LINK too", field="--stance-link")
        desc = load_description(description, support=tuple(support) if support else None)
    result = build(desc, build_dir, BuildOptions(opt_level=opt_level, native=native, actuators=actuators or "motor"), force=force,
                   progress=lambda msg: log.info("%s", msg))
    if as_json:
        click.echo(json.dumps({
            "path": str(result.path),
            "key": result.key,
            "reused": result.reused,
            "generate_s": result.generate_s,
            "compile_s": result.compile_s,
            "robot": result.robot,
            "actuators": actuators or "motor",
            "functions": sorted(result.instructions),
        }))
        return
    state = "reused (nothing compiled)" if result.reused else (
        f"generated in {result.generate_s:.2f} s, compiled in {result.compile_s:.2f} s")
    click.echo(f"{result.robot}: {result.path}")
    click.echo(f"  key       {result.key[:12]} ({result.key})")
    click.echo(f"  build     {state}")
    click.echo(f"  functions {len(result.instructions)}: {', '.join(sorted(result.instructions))}")
