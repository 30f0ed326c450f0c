"""``zmpguard simulate`` for a spatial (3-D) robot: the bundled one-foot scenarios
(:mod:`zmpguard.runtime.spatial_demo`) on the compiled build; the work is the runtime's."""

from __future__ import annotations

from typing import Any

import click

__all__ = ["is_spatial_robot", "simulate_spatial_cli", "validate_spatial_cli", "limit_spatial_cli",
           "spatial_robot_and_scenario", "demo_spatial_cli"]


def is_spatial_robot(robot: str) -> bool:
    """Whether ``robot`` (a bundled name or a description file) is a spatial description."""
    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.errors import ZmpguardError

    try:
        return bool(getattr(load_description(robot), "spatial", False))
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


def simulate_spatial_cli(robot: str, scenario: str | None, law: str | None, out: str | None, plot: bool,
                         build_dir: str | None, as_json: bool) -> None:
    """Run the 3-D scenario and print (or write) its summary and figures."""
    from zmpguard.cli.common import echo_json
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.studies.spatial_demo import run_spatial_scenario

    sc = _scenario_for(robot, scenario)
    if law is not None:
        sc = sc.with_law(law)
    law = sc.law
    name = sc.name
    build = load_build(robot, build_root=build_dir)
    res = run_spatial_scenario(build, sc)
    files: dict[str, Any] = {}
    if out:
        files.update({k: str(v) for k, v in res.save(out, f"{name}_{law}").items()})
    if plot and out:
        import matplotlib.pyplot as plt

        from zmpguard.runtime.views.spatial_plots import plot_snapshots_3d, plot_zmp_time, plot_zmp_top

        for key, fig in (("zmp_top", plot_zmp_top(res)), ("zmp_time", plot_zmp_time(res)),
                         ("snapshots", plot_snapshots_3d(res, [0.0, 0.3, 0.6, 1.5]))):
            path = f"{out}/{name}_{law}_{key}.png"
            fig.savefig(path, dpi=110, bbox_inches="tight")
            plt.close(fig)
            files[f"figure.{key}"] = path
    s = res.summary
    if as_json:
        echo_json({**s, "scenario": name, "files": files})
        return
    verdict = "recovered" if s["recovered"] else (
        f"tipped over the {s['tip_edge']} edge at t = {s['tip_at']:.3f} s" if s["tipped"] else "not recovered")
    click.echo(f"{name} on {build.robot} (3-D): law={law}: {verdict}; ZMP max "
               f"{s['zmp_max_outside_support'] * 1e3:+.2f} mm outside the support polygon (<= 0: inside), "
               f"min f_z {s['min_fz']:.1f} N, friction {s['max_friction_ratio']:.3f}, "
               f"{s['n_steps']} steps in {s['wall_s']:.2f} s")
    for key, path in files.items():
        click.echo(f"{key}: {path}")


def validate_spatial_cli(robot: str, scenario: str | None, out: str | None, build_dir: str | None,
                         as_json: bool) -> None:
    """``validate`` of a 3-D scenario on MuJoCo, with and without invariance control."""
    import json

    from zmpguard.cli.common import echo_json
    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.files import atomic_write_text
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.studies.spatial_demo import validate_spatial_scenario

    sc = _scenario_for(robot, scenario)
    name = sc.name
    build = load_build(robot, build_root=build_dir)
    # the scenario's own law (capture, nearest, ...) against nominal control only
    rows = {law: validate_spatial_scenario(build, sc, law).summary for law in dict.fromkeys((sc.law, "off"))}
    if out:
        atomic_write_text(f"{out}/{name}_validate.json", json.dumps(rows, indent=1) + "\n")
    if as_json:
        echo_json({"scenario": name, "runs": rows})
        return
    for law, s in rows.items():
        verdict = "recovered" if s["recovered"] else (
            f"the sole rolled about an edge at t = {s['rolled_at']:.3f} s" if s["rolled"] else
            f"a body point went into the floor at t = {s['below_ground_at']:.3f} s"
            if s.get("below_ground_at") is not None else "not recovered")
        click.echo(f"{name} on {build.robot} (MuJoCo, sole free): law={law}: {verdict}; sole lift max "
                   f"{s['max_lift_mm']:.2f} mm, tilt max {s['max_tilt_deg']:.2f} deg, CoP - ZMP at rest "
                   f"{s['cop_vs_zmp_before_push_mm']:.2g} mm")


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


def demo_spatial_cli(out: str, robot: str, scenario: str | None, report: bool, build_dir: str | None,
                     as_json: bool) -> None:
    """``demo --robot ROBOT3D``: the bundled frontal and lateral pushes (or ``scenario``) under the
    capture law, nearest and nominal control only, with figures, data and the HTML reports."""
    from pathlib import Path

    from zmpguard.cli.common import echo_json
    from zmpguard.cli.invocation import command_line
    from zmpguard.codegen.description import load_description
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.studies.spatial_demo import DEMO_SCENARIOS, as_spatial_scenario, spatial_demo

    desc = load_description(robot)
    scs = [as_spatial_scenario(s, desc) for s in ([scenario] if scenario else DEMO_SCENARIOS)]
    build = load_build(robot, build_root=build_dir)
    runs = spatial_demo(build, out, scenarios=scs, report=report, command=command_line())
    rows = {name: {law: r.summary for law, r in by_law.items()} for name, by_law in runs.items()}
    if as_json:
        echo_json({"robot": build.robot, "runs": rows, "out": str(Path(out).resolve())})
        return
    for name, by_law in rows.items():
        sc = next(s for s in scs if s.name == name)
        pushes = ", ".join(f"{sum(x * x for x in p.impulse) ** 0.5:g} N s at {p.point} t={p.t:g} s" for p in sc.pushes)
        click.echo(f"{name} on {build.robot} (3-D, {sc.duration:g} s; {pushes}):")
        for law, s in by_law.items():
            verdict = "recovered" if s["recovered"] else (
                f"tipped over the {s['tip_edge']} edge at t = {s['tip_at']:.3f} s" if s["tipped"] else "not recovered")
            pred = s.get("predicted_failure_at")
            click.echo(f"  {law:>8s}: {verdict}; ZMP max {s['zmp_max_outside_support'] * 1e3:+.2f} mm outside the "
                       f"polygon, final posture error {s['final_posture_error']:.2g} rad"
                       + (f", failure predicted at t = {pred:.3f} s" if pred is not None else ""))
    click.echo(f"figures, data{' and reports' if report else ''}: {Path(out).resolve()}")
