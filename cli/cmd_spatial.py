"""The 3-D studies' command-line parts (``zmpguard limit --engine``, ``margins``, ``montecarlo`` and
``failure`` on a spatial robot): load the build and its scenario; the work is the runtime's."""

from __future__ import annotations

from typing import Any

import click

__all__ = ["is_spatial_robot", "limit_spatial_cli", "parse_sweep", "spatial_robot_and_scenario", "sweep_spatial_cli"]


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
                      tol: float, build_dir: str | None, as_json: bool, verdict: str = "recovered") -> None:
    """``limit`` of a 3-D robot: one push of its scenario bisected per law and engine."""
    from zmpguard.cli.common import echo_json
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.studies.spatial_limits import scaled_push, spatial_push_limits

    sc = _scenario_for(robot, scenario)
    scaled_push(sc, index, 1.0)  # a push that does not exist is one line before any build
    laws = laws or [sc.law, "off"]
    build = load_build(robot, build_root=build_dir)
    res = spatial_push_limits(build, sc, laws, engines, index=index, hi=hi, tol=tol, verdict=verdict)
    if as_json:
        echo_json({"scenario": sc.name, "robot": build.robot, "verdict": verdict,
                   "limits": [r.to_dict() for r in res]})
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




def parse_sweep(text: str) -> list[float]:
    """``"START:STOP:STEP"`` (N s) -> the magnitudes START, START + STEP, ... up to STOP; a bad
    value is a usage error naming ``--sweep``."""
    try:
        a, b, h = (float(x) for x in text.split(":"))
    except ValueError:
        raise click.BadParameter(f"expected START:STOP:STEP in N s (e.g. 20:42:1), found {text!r}",
                                 param_hint="--sweep") from None
    if not (h > 0 and 0 <= a <= b and (b - a) / h <= 1000):
        raise click.BadParameter(f"need 0 <= START <= STOP, STEP > 0 and at most 1000 magnitudes, found {text!r}",
                                 param_hint="--sweep")
    n = int((b - a) / h + 1e-9)
    return [a + i * h for i in range(n + 1)]


def sweep_spatial_cli(robot: str, scenario: str | None, index: int, laws: list[str], engines: list[str],
                      magnitudes: list[float], out: str | None, build_dir: str | None, as_json: bool) -> None:
    """``limit --sweep`` of a 3-D robot: one push of its scenario at every magnitude per law and engine."""
    import json

    from zmpguard.cli.common import echo_json, writable_dir
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.studies.spatial_limits import scaled_push, spatial_push_sweep

    sc = _scenario_for(robot, scenario)
    scaled_push(sc, index, 1.0)  # a push that does not exist is one line before any build
    folder = writable_dir(out, "--out") if out else None  # fail before the runs, not after
    laws = laws or [sc.law, "off"]
    build = load_build(robot, build_root=build_dir)
    res = {f"{law} {eng}": spatial_push_sweep(build, sc, magnitudes, law, index=index, engine=eng)
           for law in laws for eng in engines}
    doc = {"scenario": sc.name, "robot": build.robot, "push": index, "sweeps": res}
    files = []
    if folder is not None:
        from zmpguard.runtime.files import atomic_write_text, write_pngs
        from zmpguard.runtime.views.spatial_plots import plot_push_sweep

        stem = f"sweep_{build.robot}_{sc.name}"
        js = folder / f"{stem}.json"
        atomic_write_text(js, json.dumps(doc, indent=1) + "\n")
        fig = plot_push_sweep(res, title=f"{build.robot}, {sc.name}: push {index} scaled")
        files = [js, *write_pngs({sc.name: fig}, folder, f"sweep_{build.robot}", 110, tight=True).values()]
    if as_json:
        echo_json({**doc, "files": [str(p) for p in files]})
        return
    for key, recs in res.items():
        marks = " ".join(f"{r['magnitude']:g}{'' if r['recovered'] else '!'}{'' if r['flat'] else '~'}" for r in recs)
        click.echo(f"  {key:>16s}: {marks}")
    click.echo("  (! not recovered, ~ the sole rolled: a corner more than 0.5 mm above the floor; own plant: never)")
    for p in files:
        click.echo(f"wrote {p}")
