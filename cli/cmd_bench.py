"""``zmpguard bench``: timings of the compiled controller against the alternatives (issue 6)."""

from __future__ import annotations

import sys
import time

import click

from zmpguard.cli.common import build_dir_option

__all__ = ["bench"]


@click.command()
@click.option("--robot", default="humanoid8", show_default=True, help="Robot of the step and scenario benchmarks.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the table.")
@click.option("--quick", is_flag=True, help="Fewer repeats, short horizons, no 16-link chain (under 30 s).")
@build_dir_option("--build-root")
def bench(robot: str, as_json: bool, quick: bool, build_dir: str | None) -> None:
    """Benchmark the compiled closed loop: per-step times, the 6 s push scenario against a
    Python loop, CasADi's interpreter, NumPy and Pinocchio, cold builds and warm loads,
    the phase-portrait rollout and scaling over planar chains."""
    from zmpguard.runtime.bench import dump_json, format_table, run_bench

    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        click.echo(f"[{time.perf_counter() - t0:6.1f} s] {msg}", err=True)

    result = run_bench(robot=robot, quick=quick, progress=progress, build_root=build_dir,
                       config=_TEST_CONFIG or None)
    if as_json:
        click.echo(dump_json(result))
    else:
        click.echo(format_table(result))
    sys.stdout.flush()


#: internal: overrides of the run configuration (tests shrink the run with it)
_TEST_CONFIG: dict = {}
