"""``zmpguard margins``: the largest recoverable impulse per point, direction, push time and law."""

from __future__ import annotations

import json

import click

from zmpguard.cli.common import (LAW_CHOICES, echo_json, load_robot_and_scenario, robot_options, scenario_option,
                                 writable_dir)
from zmpguard.cli.progress import LazyProgress
from zmpguard.cli.study_options import executor_options, output_options, split_floats, split_names

__all__ = ["margins"]


@click.command()
@click.argument("robot")
@scenario_option
@click.option("--points", default=None, help="Comma-separated named points (default: every pushable point).")
@click.option("--directions", "n_dirs", type=click.IntRange(min=1), default=16, show_default=True,
              help="Evenly spaced push directions, deg from +x toward +z (180: a push from the front); 3-D robots: "
                   "azimuths from +x toward +y, horizontal.")
@click.option("--times", default=None, help="Comma-separated push times, s (default: the scenario's first push).")
@click.option("--law", "laws", multiple=True, type=click.Choice(LAW_CHOICES),
              help="Laws to compare (repeatable; off = invariance control off; default: the scenario's law and off).")
@click.option("--tol", type=float, default=0.1, show_default=True, help="Bisection bracket width, N s.")
@click.option("--max", "hi", type=float, default=100.0, show_default=True, help="Upper end of the search, N s.")
@executor_options
@output_options("Write margins_<robot>.csv/.json (and with --plot the polar figures) here.",
                "Write one polar figure per push time (default folder: out).")
@robot_options("the margins")
def margins(robot, scenario, points, n_dirs, times, laws, tol, hi, executor, workers, out, plot, build_dir, support,
            as_json) -> None:
    """Map ROBOT's balance margins: bisect the push magnitude for every point x direction x time x law."""
    from zmpguard.runtime.studies.executors import open_executor
    from zmpguard.runtime.studies.margins import margin_map

    from zmpguard.cli.cmd_spatial import is_spatial_robot, spatial_robot_and_scenario

    spatial = is_spatial_robot(robot)
    if spatial:  # directions are azimuths in the horizontal plane
        from zmpguard.runtime.studies.spatial_studies import spatial_margin_map as margin_map  # noqa: F811

        build, sc = spatial_robot_and_scenario(robot, scenario, build_dir)
    else:
        build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, feature="margins")
    if plot and not out:
        out = "out"
    folder = writable_dir(out, "--out") if out else None  # fail before the study, not after
    bar = LazyProgress("margin tasks")
    try:
        with open_executor(executor, workers) as ex:
            mm = margin_map(build, sc, points=split_names(points), n_directions=n_dirs,
                            times=split_floats(times, "--times"), laws=list(laws) or None, tol=tol, hi=hi,
                            executor=ex, workers=workers, progress=bar)
    finally:
        bar.close()
    written = []
    if folder is not None:
        from zmpguard.runtime.files import atomic_write

        stem = f"margins_{build.robot}"
        written.append(mm.write_csv(folder / f"{stem}.csv"))
        js = folder / f"{stem}.json"
        atomic_write(js, lambda f: json.dump(mm.to_dict(), f, indent=1))
        written.append(js)
        if plot:
            from zmpguard.runtime.studies.margin_plots import margins_figure, save_figure

            for t in mm.times:
                written.append(save_figure(margins_figure(mm, t), folder / f"{stem}_t{t:g}.png"))
    if as_json:
        d = mm.to_dict()
        d["executor"], d["workers"], d["files"] = executor, workers, [str(p) for p in written]
        echo_json(d)
        return
    base = ", ".join(f"{lw}: {'recovers' if ok else 'FAILS'} unpushed" for lw, ok in mm.baseline.items())
    click.echo(f"{mm.scenario} on {mm.robot}: largest recoverable impulse, N s (+-{mm.tol:g}; "
               f"'>=' the search bound {mm.hi:g} recovered; '-' no margin); {base}")
    click.echo(mm.table())
    click.echo(f"{len(mm.margins)} margins, {mm.runs} runs in {mm.tasks} tasks, {mm.wall_s:.1f} s "
               f"({executor}, {workers} workers)")
    for p in written:
        click.echo(f"wrote {p}")
