"""``zmpguard generate``: generate and compile (or reuse) the build of a robot."""

from __future__ import annotations

import json
import logging

import click

from zmpguard.cli.common import build_dir_option, support_option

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
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def generate(description: str, build_dir: str | None, opt_level: int, native: bool, force: bool,
             support: tuple[float, float] | None, as_json: bool) -> None:
    """Generate C code for DESCRIPTION (YAML/URDF path or bundled robot name) and compile it."""
    from zmpguard.codegen.build import BuildOptions, build
    from zmpguard.codegen.description import load_description

    desc = load_description(description, support=tuple(support) if support else None)
    result = build(desc, build_dir, BuildOptions(opt_level=opt_level, native=native), force=force,
                   progress=lambda msg: log.info("%s", msg))
    if as_json:
        click.echo(json.dumps({
            "path": str(result.path),
            "key": result.key,
            "reused": result.reused,
            "generate_s": result.generate_s,
            "compile_s": result.compile_s,
            "robot": result.robot,
            "functions": sorted(result.instructions),
        }))
        return
    state = "reused (nothing compiled)" if result.reused else (
        f"generated in {result.generate_s:.2f} s, compiled in {result.compile_s:.2f} s")
    click.echo(f"{result.robot}: {result.path}")
    click.echo(f"  key       {result.key[:12]} ({result.key})")
    click.echo(f"  build     {state}")
    click.echo(f"  functions {len(result.instructions)}: {', '.join(sorted(result.instructions))}")
