"""``zmpguard animate``: an animated run (GIF, or MP4 with ffmpeg)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from zmpguard.cli.common import output_file_option
from zmpguard.cli.progress import LazyProgress

__all__ = ["animate", "write_animation"]


def write_animation(runs, out, fps: float = 30.0, speed: float = 0.5, quiet: bool = False):
    """Render ``runs`` side by side to ``out`` with a progress bar; returns the Animation."""
    from zmpguard.runtime.views.animate import animate as render

    bar = LazyProgress("rendering frames", enabled=not quiet)
    try:
        return render(runs, out, fps=fps, speed=speed, progress=bar)
    finally:
        bar.close()


@click.command()
@click.argument("result", type=click.Path(exists=True, dir_okay=False))
@click.option("--compare", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A second saved run shown beside it (e.g. without invariance control).")
@output_file_option("run.gif or run.mp4 (MP4 needs ffmpeg); default: RESULT with .gif.")
@click.option("--fps", type=float, default=30.0, show_default=True, help="Frames per second of the video.")
@click.option("--speed", type=float, default=0.5, show_default=True,
              help="Simulated seconds per video second (0.5: half speed).")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as one JSON object.")
def animate(result, compare, out, fps, speed, as_json) -> None:
    """Animate RESULT (a .npz from simulate --out or validate --out, or a 3-D run), with --compare side by side."""
    from zmpguard.runtime.views.runinfo import load_any

    runs = [load_any(result)] + ([load_any(compare)] if compare else [])
    out = out or str(Path(result).with_suffix(".gif"))
    a = write_animation(runs, out, fps=fps, speed=speed, quiet=as_json)
    if as_json:
        click.echo(json.dumps({"path": str(a.path), "format": a.format, "frames": a.frames, "fps": a.fps,
                               "width": a.size[0], "height": a.size[1], "bytes": a.bytes, "seconds": a.seconds,
                               "cpu_seconds": a.cpu_seconds}))
    else:
        click.echo(f"animation: {a.path} ({a.frames} frames, {a.size[0]}x{a.size[1]} px, "
                   f"{a.bytes / 1e6:.2f} MB, rendered in {a.seconds:.1f} s, {a.cpu_seconds:.1f} s of CPU)")
