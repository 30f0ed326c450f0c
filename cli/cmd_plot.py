"""``zmpguard plot``: redraw the figures of a saved run."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["plot"]


@click.command()
@click.argument("result", type=click.Path(exists=True, dir_okay=False))
@click.option("--compare", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A second saved run drawn grey beside it (e.g. without invariance control).")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Folder for the PNG files (default: beside RESULT).")
def plot(result, compare, out) -> None:
    """Draw the ZMP, snapshot, joint and mode figures of RESULT (a .npz from simulate --out)."""
    from zmpguard.runtime.plots import save_figures
    from zmpguard.runtime.simulate import load_result

    res = load_result(result)
    ref = load_result(compare) if compare else None
    for path in save_figures(res, res.segments, out or Path(result).parent, reference=ref,
                             stem=Path(result).stem).values():
        click.echo(str(path))
