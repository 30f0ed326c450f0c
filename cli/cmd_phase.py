"""``zmpguard phase``: zero-dynamics phase analysis for a constant ZMP (paper Sec. V-A)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import click

__all__ = ["phase"]

log = logging.getLogger(__name__)


@click.command()
@click.argument("robot")
@click.option("--zmp", "rstar", type=float, required=True, help="Held ZMP r* (m, world x on the ground).")
@click.option("--switch-at", type=float, default=None,
              help="Also analyse the switched system: ZMP at the heel for q < Q, at the toe above (rad, 1 joint).")
@click.option("--grid", type=int, default=21, show_default=True, help="Grid size N (N x N initial conditions).")
@click.option("--horizon", type=float, default=3.0, show_default=True, help="Integration horizon (s).")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Figure path (default out/phase_<robot>_<zmp>.png; switching/equilibrium figures beside it).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a summary.")
def phase(robot: str, rstar: float, switch_at: float | None, grid: int, horizon: float, out: str | None,
          as_json: bool) -> None:
    """Equilibria, their types, singularities and portraits of the zero dynamics of ROBOT
    (a bundled name or a description path) with the ZMP held at --zmp."""
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.phase_plots import write_phase_report

    build = load_build(robot)
    name = str(build.description.get("name", Path(robot).stem))
    path = Path(out) if out else Path("out") / f"phase_{name}_{rstar:g}.png"
    res, paths = write_phase_report(build, rstar, path, switch_at=switch_at, grid=grid, horizon=horizon)
    data = res.to_dict()
    data["figures"] = [str(p) for p in paths]
    if as_json:
        click.echo(json.dumps(data))
        return
    ex = data["existence"]
    click.echo(f"{name}: ZMP held at r* = {rstar:g} m; equilibria exist: {ex['exists']} ({ex['condition']})")
    for e in res.equilibria:
        lam = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in e.eigenvalues if abs(z) > 1e-6) or "all zero"
        click.echo(f"  q* = {[round(v, 6) for v in e.q.tolist()]} rad  type {e.type}  eigenvalues {lam}")
    if res.singularities is not None:
        click.echo(f"  singularities: {res.singularities.note} {res.singularities.q_in_range}")
    if res.switched is not None:
        click.echo(f"  switched at q = {switch_at:g}: bounded fraction {res.switched.fraction:.3f}")
    for p in paths:
        click.echo(f"  wrote {p}")
