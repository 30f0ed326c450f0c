"""``zmpguard report``: one self-contained HTML file of saved runs."""

from __future__ import annotations

import json
from pathlib import Path

import click

from zmpguard.cli.common import output_file_option
from zmpguard.cli.invocation import command_line
from zmpguard.cli.progress import LazyProgress

__all__ = ["report", "write_html_report"]


def write_html_report(runs, out, animation: bytes | None = None, quiet: bool = False, fps: float = 15.0,
                      speed: float = 0.5):
    """Write the report of ``runs`` to ``out`` with a progress bar; returns the Report."""
    from zmpguard.runtime.views.report import write_report

    bar = LazyProgress("rendering the report's animation", enabled=not quiet)
    try:
        return write_report(runs, out, command=command_line(), animation=animation, progress=bar, fps=fps,
                            speed=speed)
    finally:
        bar.close()


@click.command()
@click.argument("results", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@output_file_option("The HTML file to write.", default="report.html")
@click.option("--fps", type=float, default=15.0, show_default=True, help="Frames per second of the embedded animation.")
@click.option("--speed", type=float, default=0.5, show_default=True,
              help="Simulated seconds per video second of the embedded animation.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as one JSON object.")
def report(results, out, fps, speed, as_json) -> None:
    """Write one self-contained HTML report of RESULTS (.npz files from simulate --out or validate --out), side by side."""
    from zmpguard.runtime.views.runinfo import load_any

    runs = [load_any(r) for r in results]
    rep = write_html_report(runs, out, quiet=as_json, fps=fps, speed=speed)
    if as_json:
        click.echo(json.dumps({"path": str(rep.path), "bytes": rep.bytes, "animation_bytes": rep.animation_bytes,
                               "seconds": rep.seconds, "cpu_seconds": rep.cpu_seconds}))
    else:
        click.echo(f"report: {Path(rep.path)} ({rep.bytes / 1e6:.2f} MB, animation {rep.animation_bytes / 1e6:.2f} MB, "
                   f"written in {rep.seconds:.1f} s, {rep.cpu_seconds:.1f} s of CPU)")
