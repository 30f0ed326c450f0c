"""``zmpguard import``: the sagittal planar model of a real robot's URDF, as YAML."""

from __future__ import annotations

import json
from typing import Any, Callable

import click

__all__ = ["import_cmd", "import_options", "import_from_options"]


def import_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """The importer's options (shared by ``import`` and ``generate``)."""
    opts = [
        click.option("--stance-link", default=None, metavar="LINK",
                     help="The link standing on the ground (the sole): import a 3-D URDF about it."),
        click.option("--keep", default=None, metavar="J1,J2,..",
                     help="Joints to keep, the others locked (default: every revolute joint parallel to the sole's "
                          "y; with --spatial every free revolute joint)."),
        click.option("--lock", default=None, metavar="J=V,..",
                     help="Angles (rad) of locked joints (default 0)."),
        click.option("--ground-z", type=float, default=None, metavar="Z",
                     help="Sole plane, z in the stance link's frame (m; default: bottom of its box collision, "
                          "else of its collision or visual mesh, else 0 with a warning)."),
        click.option("--point", "points", multiple=True, metavar="NAME=LINK:x,z",
                     help="An extra named point (x, z in LINK's frame, m); repeatable."),
        click.option("--motor-K", "motor_K", default=None, metavar="K|J=K,..",
                     help="Motor constant K (1/s): one value for every kept joint, or per joint "
                          "(J=K,..; the others get 100)."),
        click.option("--fix-inertia", is_flag=True,
                     help="Repair inertias that break the triangle inequality instead of refusing them."),
        click.option("--axis-tolerance", type=float, default=None, metavar="RAD",
                     help="Largest angle between a kept axis and the sole's y (default 1e-5 rad)."),
    ]
    for opt in reversed(opts):
        func = opt(func)
    return func


def _names(text: str | None) -> list[str] | None:
    """``"J1, J2"`` -> ``["J1", "J2"]`` (the CLI's ``--keep``); None when not given."""
    return [k.strip() for k in text.split(",") if k.strip()] if text else None


def _package_dirs(items: tuple[str, ...]) -> dict[str, str]:
    """``("pkg=/path",)`` -> ``{"pkg": "/path"}`` (``--package-dir``)."""
    from zmpguard.runtime.errors import DescriptionError

    out = {}
    for item in items:
        pkg, sep, folder = item.partition("=")
        if not sep or not pkg.strip() or not folder.strip():
            raise DescriptionError(f"expected PKG=DIR, found {item!r}", field="--package-dir")
        out[pkg.strip()] = folder.strip()
    return out


def import_from_options(urdf: str, stance_link: str, keep: str | None, lock: str | None,
                        support: tuple[float, float] | None, ground_z: float | None, points: tuple[str, ...],
                        motor_K: str | None, fix_inertia: bool, axis_tolerance: float | None = None,
                        all_points: bool = False, package_dirs: tuple[str, ...] = ()):
    """Call :func:`zmpguard.codegen.urdf_import.import_urdf` with parsed CLI values."""
    from zmpguard.codegen.urdf_import import AXIS_TOLERANCE, import_urdf, parse_assignments, parse_points
    from zmpguard.runtime.errors import DescriptionError

    K: float | dict[str, float] | None = None
    if motor_K is not None:
        if "=" in motor_K:
            K = parse_assignments(motor_K, "--motor-K")
        else:
            try:
                K = float(motor_K)
            except ValueError:
                raise DescriptionError(f"expected a number or J=K,.., found {motor_K!r}", field="--motor-K") from None
    return import_urdf(
        urdf, stance_link,
        keep=_names(keep),
        lock=parse_assignments(lock, "--lock"),
        support=tuple(support) if support else None,
        ground_z=ground_z,
        points=parse_points(points),
        motor_K=K,
        fix_inertia=fix_inertia,
        axis_tolerance=AXIS_TOLERANCE if axis_tolerance is None else axis_tolerance,
        all_points=all_points,
        package_dirs=_package_dirs(package_dirs),
    )


@click.command("import")
@click.argument("urdf", type=click.Path(dir_okay=False))
@import_options
@click.option("--support", nargs=2, type=float, default=None, metavar="HEEL TOE",
              help="Support interval (m along the sole's x; default: the stance link's box collision).")
@click.option("--spatial", is_flag=True,
              help="Import the full 3-D model (every revolute joint not locked; --point takes x,y,z).")
@click.option("--support-polygon", default=None, metavar="x,y;x,y;..",
              help="With --spatial: support polygon vertices (m, sole frame; default: the stance link's boxes, "
                   "else its mesh).")
@click.option("--all-points", is_flag=True,
              help="A named point at every link (default: links with mass, feet, hands, head and torso).")
@click.option("--package-dir", "package_dirs", multiple=True, metavar="PKG=DIR",
              help="Where package://PKG/ meshes live (default: searched from the URDF's folder up and in "
                   "$ROS_PACKAGE_PATH); repeatable.")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), required=True,
              help="The YAML description to write.")
@click.option("--force", is_flag=True, help="Overwrite an existing -o file.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def import_cmd(urdf, stance_link, keep, lock, ground_z, points, motor_K, fix_inertia, axis_tolerance, support,
               spatial, support_polygon, all_points, package_dirs, output, force, as_json) -> None:
    """Reduce the 3-D URDF to its sagittal model about --stance-link (or, with --spatial,
    its 3-D model re-rooted there) and write it as YAML."""
    from zmpguard.runtime.errors import DescriptionError
    from zmpguard.runtime.files import atomic_write_text, check_new_target

    check_new_target(output, force, "-o")  # before the import's work: a bad target fails at once

    if not stance_link:
        raise DescriptionError("give --stance-link LINK (the sole the robot stands on)", field="--stance-link")
    if spatial:
        _import_spatial(urdf, stance_link, keep, lock, ground_z, points, motor_K, fix_inertia, support,
                        support_polygon, all_points, package_dirs, output, as_json)
        return
    if support_polygon is not None:
        raise DescriptionError("--support-polygon needs --spatial (planar models take --support HEEL TOE)",
                               field="--support-polygon")
    res = import_from_options(urdf, stance_link, keep, lock, support, ground_z, points, motor_K, fix_inertia,
                              axis_tolerance, all_points, package_dirs)
    atomic_write_text(output, res.to_yaml())
    desc = res.description
    if as_json:
        click.echo(json.dumps({
            "output": str(output), "robot": desc.name, "n_dof": desc.n_dof, "mass": desc.total_mass,
            "support": list(desc.support), "kept": res.kept,
            "locked": res.provenance["locked"], "notes": res.notes, "warnings": res.warnings,
            "sole_from": res.provenance["sole_from"], "ground_z": res.provenance["ground_z"],
            "sha256": res.provenance["sha256"],
        }))
        for w in res.warnings:
            click.echo(f"warning: {w}", err=True)
        return
    click.echo(f"{desc.name}: {desc.n_dof} joints kept, {desc.total_mass:.3f} kg, support "
               f"[{desc.support[0]:g}, {desc.support[1]:g}] m -> {output}")
    click.echo(f"  kept    {', '.join(res.kept)}")
    nz = {k: v for k, v in res.provenance["locked"].items() if v != 0.0}
    click.echo(f"  locked  {len(res.provenance['locked'])} joints"
               + (f" ({', '.join(f'{k}={v:g}' for k, v in nz.items())}; others at 0)" if nz else " at 0"))
    _echo_notes(res)


def _echo_notes(res) -> None:
    """The sole's source, the notes and (on stderr) the warnings of an import."""
    click.echo(f"  sole    ground_z {res.provenance['ground_z']:.6g} m in the stance link's frame, from "
               f"{res.provenance['sole_from']}")
    for n in res.notes:
        click.echo(f"  note    {n}")
    for w in res.warnings:
        click.echo(f"warning: {w}", err=True)


def _import_spatial(urdf, stance_link, keep, lock, ground_z, points, motor_K, fix_inertia, support,
                    support_polygon, all_points, package_dirs, output, as_json) -> None:
    """``import --spatial``: the 3-D model (codegen/urdf_spatial.py)."""
    from zmpguard.codegen.urdf_import import parse_assignments
    from zmpguard.codegen.urdf_spatial import import_urdf_spatial, parse_points3, parse_vertices
    from zmpguard.runtime.errors import DescriptionError
    from zmpguard.runtime.files import atomic_write_text

    if support:
        raise DescriptionError("--support HEEL TOE is planar; with --spatial give --support-polygon 'x,y;x,y;..'",
                               field="--support")
    K: float | dict[str, float] | None = None
    if motor_K is not None:
        K = parse_assignments(motor_K, "--motor-K") if "=" in motor_K else _float(motor_K, "--motor-K")
    res = import_urdf_spatial(urdf, stance_link, keep=_names(keep), lock=parse_assignments(lock, "--lock"),
                              support=parse_vertices(support_polygon), ground_z=ground_z,
                              points=parse_points3(points), motor_K=K, fix_inertia=fix_inertia,
                              all_points=all_points, package_dirs=_package_dirs(package_dirs))
    atomic_write_text(output, res.to_yaml())
    desc = res.description
    if as_json:
        click.echo(json.dumps({
            "output": str(output), "robot": desc.name, "model": "spatial", "n_dof": desc.n_dof,
            "mass": desc.total_mass, "support_polygon": [list(v) for v in desc.support], "kept": res.kept,
            "locked": res.provenance["locked"], "notes": res.notes, "warnings": res.warnings,
            "sole_from": res.provenance["sole_from"], "ground_z": res.provenance["ground_z"],
            "sha256": res.provenance["sha256"],
        }))
        for w in res.warnings:
            click.echo(f"warning: {w}", err=True)
        return
    click.echo(f"{desc.name}: spatial, {desc.n_dof} joints kept, {desc.total_mass:.3f} kg, support polygon of "
               f"{len(desc.support)} vertices -> {output}")
    click.echo(f"  kept    {', '.join(res.kept)}")
    click.echo(f"  locked  {len(res.provenance['locked'])} joints")
    _echo_notes(res)


def _float(text: str, what: str) -> float:
    from zmpguard.runtime.errors import DescriptionError

    try:
        return float(text)
    except ValueError:
        raise DescriptionError(f"expected a number or J=K,.., found {text!r}", field=what) from None
