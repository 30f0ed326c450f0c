"""The 3-D studies' command-line parts (``zmpguard limit --engine``, ``margins``, ``montecarlo`` and
``failure`` on a spatial robot): load the build and its scenario; the work is the runtime's."""

from __future__ import annotations

from typing import Any

import click

__all__ = ["is_spatial_robot", "limit_spatial_cli", "spatial_robot_and_scenario"]


def is_spatial_robot(robot: str) -> bool:
    """Whether ``robot`` (a bundled name or a description file) is a spatial description."""
    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.errors import ZmpguardError
    from zmpguard.runtime.kinds import is_spatial

    try:
        return is_spatial(load_description(robot))
    except ZmpguardError:
        return False  # the planar path reports the error


def _scenario_for(robot: str, scenario: str | None) -> Any:
    """The 3-D scenario (bundled name or file; default ``one_foot_frontal``), checked
    against the robot's description before any build."""
    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.studies.spatial_demo import as_spatial_scenario

    return as_spatial_scenario(scenario or "one_foot_frontal", load_description(robot))


def spatial_robot_and_scenario(robot: str, scenario: str | None, build_dir: str | None) -> tuple[Any, Any]:
    """The build of a 3-D robot and its scenario (checked against it before the build)."""
    from zmpguard.runtime.loading.library import load_build

    sc = _scenario_for(robot, scenario)
    return load_build(robot, build_root=build_dir), sc


def limit_spatial_cli(robot: str, scenario: str | None, index: int, laws: list[str], engines: list[str], hi: float,
                      tol: float, build_dir: str | None, as_json: bool) -> None:
    """``limit`` of a 3-D robot: one push of its scenario bisected per law and engine."""
    from zmpguard.cli.common import echo_json
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.studies.spatial_limits import scaled_push, spatial_push_limits

    sc = _scenario_for(robot, scenario)
    scaled_push(sc, index, 1.0)  # a push that does not exist is one line before any build
    laws = laws or [sc.law, "off"]
    build = load_build(robot, build_root=build_dir)
    res = spatial_push_limits(build, sc, laws, engines, index=index, hi=hi, tol=tol)
    if as_json:
        echo_json({"scenario": sc.name, "robot": build.robot, "limits": [r.to_dict() for r in res]})
        return
    p = sc.pushes[index]
    click.echo(f"{sc.name}: push {index} at {p.point}, t = {p.t:g} s, direction {tuple(round(x, 3) for x in res[0].direction)}"
               f" (scenario: {float(sum(x * x for x in p.impulse)) ** 0.5:g} N s)")
    for r in res:
        if r.limit != r.limit:
            click.echo(f"  {r.law:>9s} {r.engine:>6s}: not recovered even with this push at 0 N s")
            continue
        note = " (the search bound itself recovered)" if r.bracket_hit else ""
        click.echo(f"  {r.law:>9s} {r.engine:>6s}: largest recoverable {r.limit:7.2f} N s (+-{r.tol:g}, "
                   f"{len(r.runs)} runs){note}")


