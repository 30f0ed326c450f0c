"""``zmpguard montecarlo``: random pushes, the recovery rate with its interval, failures to replay."""

from __future__ import annotations

import csv
import json

import click

from zmpguard.cli.common import (LAW_CHOICES, echo_json, load_robot_and_scenario, robot_options, scenario_option,
                                 writable_dir)
from zmpguard.cli.progress import LazyProgress
from zmpguard.cli.study_options import executor_options, output_options, sampling_options

__all__ = ["montecarlo"]


@click.command()
@click.argument("robot")
@scenario_option
@sampling_options(required=False, seed_help="Seed: sample i is drawn from SeedSequence(seed, spawn_key=(i,)).",
                  distribution_help="YAML overriding the default push distribution (keys points, direction_deg, "
                                    "impulse, time).")
@click.option("--law", "laws", multiple=True, type=click.Choice(LAW_CHOICES),
              help="Laws to run on the same pushes (repeatable; default: the scenario's law).")
@click.option("--bins", type=click.IntRange(min=1), default=12, show_default=True,
              help="Impulse bins of the recovery curve.")
@click.option("--worst", "n_worst", type=click.IntRange(min=0), default=10, show_default=True,
              help="Failures to list (smallest impulse first).")
@click.option("--replay", type=click.IntRange(min=0), default=None,
              help="Re-run sample K of --seed exactly (same --distribution and --law) and print its summary.")
@click.option("--backup", "with_backup", is_flag=True,
              help="Also run every push with the stepping backup (the scenario's backup: block, or its defaults): "
                   "the law LAW+step beside LAW on the same pushes (planar robots; a backup build is compiled once).")
@executor_options
@output_options("Write montecarlo_<robot>.json/.csv (with --plot the figure; with --replay the run) here.",
                "Write the recovery curve and scatter figure (default folder: out).")
@robot_options("the study")
def montecarlo(robot, scenario, samples, seed, distribution, laws, bins, n_worst, replay, with_backup, executor, workers,
               out, plot, build_dir, support, as_json) -> None:
    """Push ROBOT at random (point, direction, impulse, time) and report how often it recovers."""
    from zmpguard.runtime.studies.montecarlo import STEP_SUFFIX, load_distribution, monte_carlo
    from zmpguard.runtime.studies.montecarlo import replay as run_replay

    from zmpguard.cli.cmd_spatial import is_spatial_robot, spatial_robot_and_scenario

    if replay is None and samples is None:
        raise click.UsageError("give --samples N (or --replay K to re-run one sample)")
    spatial = is_spatial_robot(robot)
    if spatial:
        from zmpguard.runtime.studies.spatial_studies import spatial_distribution, spatial_monte_carlo

        if replay is not None:
            raise click.UsageError("--replay is for planar robots; a 3-D sample: zmpguard simulate ROBOT "
                                   "--scenario FILE with its push")
        if with_backup:
            raise click.UsageError("--backup is for planar robots (the 3-D step is not built yet)")
        build, sc = spatial_robot_and_scenario(robot, scenario, build_dir)
        dist = spatial_distribution(distribution, build, sc)
    else:
        build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, feature="montecarlo")
        dist = load_distribution(distribution, build, sc)
    settings = None
    if with_backup:
        from zmpguard.runtime.running.backup import BackupSettings, load_backup_build

        settings = sc.backup or BackupSettings()
        build = load_backup_build(build, settings)
    if plot and not out:
        out = "out"
    folder = writable_dir(out, "--out") if out else None
    if replay is not None:
        law = laws[0] if laws else None
        push, res = run_replay(build, sc, seed, replay, dist, law, backup=settings)
        files = []
        if folder is not None:
            files = list(res.save(folder, stem=f"montecarlo_{build.robot}_seed{seed}_{replay}").values())
            if plot and settings is not None:
                from zmpguard.runtime.views.backup_plots import save_backup_figures

                files += list(save_backup_figures(res, build.segments, folder,
                                                  stem=f"montecarlo_{build.robot}_seed{seed}_{replay}").values())
            elif plot:
                from zmpguard.runtime.views.plots import save_figures

                files += list(save_figures(res, build.segments, folder,
                                           stem=f"montecarlo_{build.robot}_seed{seed}_{replay}").values())
        if as_json:
            echo_json({"seed": seed, "push": push, "summary": res.summary, "files": [str(p) for p in files]})
            return
        s = res.summary
        if settings is not None:
            click.echo(f"sample {replay} of seed {seed}: {push['impulse']:.3f} N s at {push['point']}, "
                       f"{push['direction_deg']:.1f} deg, t = {push['time']:.4f} s; law {s['law']} with the step: "
                       f"{'recovered' if s['recovered'] else 'NOT recovered'}"
                       + (f" ({s['failure']})" if s.get("failure") else "")
                       + (f"; stepped at {s['backup_at']:.3f} s, touchdown {s['touchdown_at']:.3f} s, step "
                          f"{s['step_length']:+.3f} m" if s.get("touchdown_at") is not None else
                          ("; stepped at {:.3f} s, no touchdown".format(s["backup_at"]) if s.get("backup_at")
                           is not None else "; no step (the trigger did not fire)")))
            for p in files:
                click.echo(f"wrote {p}")
            return
        click.echo(f"sample {replay} of seed {seed}: {push['impulse']:.3f} N s at {push['point']}, "
                   f"{push['direction_deg']:.1f} deg, t = {push['time']:.4f} s; law {s['law']}: "
                   f"{'recovered' if s['recovered'] else 'NOT recovered'} (ZMP {s['zmp_min']:.4f}..{s['zmp_max']:.4f} m, "
                   f"final error {s['final_error']:.3g} rad, lowest body point {s['min_body_z']:.3f} m)")
        for p in files:
            click.echo(f"wrote {p}")
        return
    bar = LazyProgress("monte carlo tasks")
    try:
        from zmpguard.runtime.studies.executors import open_executor

        with open_executor(executor, workers) as ex:
            run = spatial_monte_carlo if spatial else monte_carlo
            kw = {"backup": settings} if settings is not None else {}
            mc = run(build, sc, samples, seed=seed, distribution=dist, laws=list(laws) or None,
                     executor=ex, workers=workers, progress=bar, bins=bins, **kw)
    finally:
        bar.close()
    mc.extra = {"executor": executor, "workers": workers}
    files = []
    if folder is not None:
        from zmpguard.runtime.files import atomic_write

        stem = f"montecarlo_{build.robot}"
        js = folder / f"{stem}.json"
        atomic_write(js, lambda f: json.dump(mc.to_dict(n_worst), f, indent=1))
        cols = ["index", "law", "point", "direction_deg", "impulse", "time", "recovered", "max_violation_mm",
                "foot_tips_at", "final_error", "min_body_z", "diverged", "failure", "decided_at"]
        if settings is not None:
            cols += ["stepped", "one_foot_recovered", "backup_at", "touchdown_at", "step_length"]

        def write(f) -> None:
            w = csv.writer(f)
            w.writerow(cols)
            for r in mc.records:
                w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])

        cs = folder / f"{stem}.csv"
        atomic_write(cs, write)
        files += [js, cs]
        if plot:
            from zmpguard.runtime.studies.margin_plots import montecarlo_figure, save_figure

            files.append(save_figure(montecarlo_figure(mc), folder / f"{stem}.png"))
    if as_json:
        d = mc.to_dict(n_worst)
        d["files"] = [str(p) for p in files]
        echo_json(d)
        return
    click.echo(f"{mc.scenario} on {mc.robot}: {mc.samples} random pushes (seed {mc.seed}), {mc.wall_s:.1f} s in "
               f"{mc.tasks} tasks ({executor}, {workers} workers)")
    for lw in mc.laws:
        r = mc.rate(lw)
        click.echo(f"  {lw:>9s}: recovered {r['recovered']}/{r['n']} = {100 * r['rate']:.1f} % "
                   f"(95 % Wilson {100 * r['ci'][0]:.1f}-{100 * r['ci'][1]:.1f} %)")
    if "off" in mc.laws:
        for lw in mc.laws:
            if lw == "off":
                continue
            nw = mc.never_worse(lw)
            click.echo(f"  never worse than nominal: {lw} misses {len(nw['worse'])} pushes that off recovers"
                       + (f" ({', '.join(map(str, nw['worse'][:10]))}{', ...' if len(nw['worse']) > 10 else ''})"
                          if nw["worse"] else "")
                       + f"; {len(nw['worse_within_limits'])} of them with nominal control's joints within their "
                         f"limits (off recovers {nw['off_recovered_past_limits']} pushes only past a joint's limit)")
    click.echo("recovered fraction by impulse (N s): " + "  ".join(mc.laws))
    rows = {lw: mc.curve(lw) for lw in mc.laws}
    for b in range(bins):
        lo, hi = rows[mc.laws[0]][b]["lo"], rows[mc.laws[0]][b]["hi"]
        cells = []
        for lw in mc.laws:
            c = rows[lw][b]
            cells.append("   -" if c["n"] == 0 else f"{c['rate']:5.2f} [{c['ci'][0]:.2f}, {c['ci'][1]:.2f}] n={c['n']}")
        click.echo(f"  {lo:6.1f}-{hi:6.1f}: " + "   ".join(cells))
    for lw in mc.laws:
        worst = mc.worst(lw, n_worst)
        stepped = lw.endswith(STEP_SUFFIX)
        if worst:
            click.echo(f"smallest pushes {lw} does not recover from (replay: zmpguard montecarlo {robot} --seed "
                       f"{seed} --replay K --law {lw.removesuffix(STEP_SUFFIX)}{' --backup' if stepped else ''}"
                       f"{' --distribution ' + distribution if distribution else ''}):")
        for w in worst:
            click.echo(f"  K={w['index']:<6d} {w['impulse']:6.2f} N s at {w['point']:<11s} {w['direction_deg']:6.1f} deg, "
                       f"t = {w['time']:.3f} s" + (f": {w['failure']}" if w.get("failure") else ""))
    for p in files:
        click.echo(f"wrote {p}")
