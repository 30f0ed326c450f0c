"""``zmpguard robots``: list the bundled robot descriptions.

A thin shell over :func:`zmpguard.codegen.bundled_robots` and
:func:`zmpguard.codegen.load_description`: one row per robot with its number of
joints, total mass (kg, stance foot included) and support interval (world x, m).
"""

from __future__ import annotations

import json

import click

__all__ = ["robots"]


@click.command("robots")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list instead of a table.")
def robots(as_json: bool) -> None:
    """List the bundled robots: DoF, total mass (kg) and support interval [heel, toe] (m)."""
    from zmpguard.codegen import bundled_robots, load_description

    rows = []
    for name in bundled_robots():
        desc = load_description(name)
        rows.append(
            {
                "name": desc.name,
                "dof": desc.n_dof,
                "mass_kg": round(desc.total_mass, 9),
                "support_m": [desc.support[0], desc.support[1]],
                "description": desc.description,
            }
        )
    from zmpguard.codegen.description import bundled_spatial_robots

    for name in bundled_spatial_robots():  # 3-D robots: the support polygon's x-extent in the table
        desc = load_description(name)
        xs = [v[0] for v in desc.support]
        rows.append({"name": desc.name, "dof": desc.n_dof, "mass_kg": round(desc.total_mass, 9),
                     "support_m": [min(xs), max(xs)], "description": desc.description, "model": "spatial",
                     "support_polygon": [list(v) for v in desc.support]})
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    header = ("robot", "dof", "mass [kg]", "support [m]")
    table = [
        (r["name"], str(r["dof"]), f"{r['mass_kg']:.3f}", f"[{r['support_m'][0]:g}, {r['support_m'][1]:g}]")
        for r in rows
    ]
    widths = [max(len(row[i]) for row in [header, *table]) for i in range(len(header))]
    for row in [header, *table]:
        click.echo("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(row, widths))))
