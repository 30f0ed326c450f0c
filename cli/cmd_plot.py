"""``zmpguard plot``: redraw the figures of a saved run."""

from __future__ import annotations

from pathlib import Path

import click

from zmpguard.cli.common import echo_json, json_option, writable_dir

__all__ = ["plot"]


@click.command()
@click.argument("result", type=click.Path(exists=True, dir_okay=False))
@click.option("--compare", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A second saved run drawn grey beside it (e.g. without invariance control).")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Folder for the PNG files (default: beside RESULT).")
@json_option("the figure paths")
def plot(result, compare, out, as_json) -> None:
    """Draw the figures of RESULT (a .npz from simulate --out or validate --out, planar or 3-D):
    planar, the ZMP, snapshot, joint and mode figures; 3-D, the top view, the ZMP over time and
    the snapshots."""
    from zmpguard.runtime.views.plots import save_figures
    from zmpguard.runtime.views.runinfo import load_any

    folder = writable_dir(out or Path(result).parent, "--out")
    res = load_any(result)
    ref = load_any(compare) if compare else None
    figs = save_figures(res, getattr(res, "segments", []), folder, reference=ref, stem=Path(result).stem)
    if as_json:
        echo_json({"figures": {k: str(v) for k, v in figs.items()}})
        return
    for path in figs.values():
        click.echo(str(path))
