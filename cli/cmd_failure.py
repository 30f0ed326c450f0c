"""``zmpguard failure``: how well the compiled failure criterion predicts that a robot will not recover;
``zmpguard capture``: ZMP, capture point and support against time, law by law, for one push."""

from __future__ import annotations

import json

import click

from zmpguard.cli.common import (LAW_CHOICES, echo_json, load_robot_and_scenario, output_file_option, robot_options,
                                 scenario_option, writable_dir)
from zmpguard.cli.progress import LazyProgress
from zmpguard.cli.study_options import executor_options, output_options, sampling_options

__all__ = ["failure", "capture"]


@click.command()
@click.argument("robot")
@scenario_option
@sampling_options(required=True, seed_help="Seed (the same samples as zmpguard montecarlo --seed).",
                  distribution_help="YAML overriding the default push distribution (as for montecarlo).")
@click.option("--law", type=click.Choice(LAW_CHOICES), default=None, help="Law (default: the scenario's).")
@click.option("--engine", type=click.Choice(["own", "mujoco"]), default=None,
              help="3-D robots: judge each push on the own plant (default) or on MuJoCo with the sole free "
                   "(the verdict of zmpguard validate).")
@executor_options
@output_options("Write failure_<scenario>_<law>.json (with --plot the confusion matrix and lead-time histogram).",
                "Write the figures (default folder: out).")
@robot_options("the study (confusion matrix, lead times, the margin sweep)")
def failure(robot, scenario, samples, seed, distribution, law, engine, executor, workers, out, plot, build_dir, support,
            as_json) -> None:
    """Push ROBOT at random and compare the compiled failure prediction with the verdict."""
    from zmpguard.runtime.studies.executors import open_executor
    from zmpguard.runtime.studies.failure import confusion_figure, failure_study, lead_time_figure, study_figure
    from zmpguard.runtime.studies.montecarlo import load_distribution

    from zmpguard.cli.cmd_spatial import is_spatial_robot, spatial_robot_and_scenario

    spatial = is_spatial_robot(robot)
    if spatial:
        from zmpguard.runtime.studies.spatial_studies import spatial_distribution, spatial_failure_study

        build, sc = spatial_robot_and_scenario(robot, scenario, build_dir)
        dist = spatial_distribution(distribution, build, sc)
    else:
        if engine is not None:
            raise click.UsageError("--engine is for 3-D robots; planar robots: zmpguard validate ROBOT for MuJoCo")
        build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, feature="failure")
        dist = load_distribution(distribution, build, sc)
    if plot and not out:
        out = "out"
    folder = writable_dir(out, "--out") if out else None
    bar = LazyProgress("failure study tasks")
    try:
        with open_executor(executor, workers) as ex:
            kw = {"engine": engine or "own"} if spatial else {}
            run = spatial_failure_study if spatial else failure_study
            st = run(build, sc, samples, seed=seed, distribution=dist, law=law, executor=ex, workers=workers,
                     progress=bar, **kw)
    finally:
        bar.close()
    files = []
    if folder is not None:
        from zmpguard.runtime.files import atomic_write
        from zmpguard.runtime.studies.margin_plots import save_figure

        stem = f"failure_{st.scenario}_{st.law}" + ("_mujoco" if engine == "mujoco" else "")
        js = folder / f"{stem}.json"
        atomic_write(js, lambda f: json.dump(st.to_dict() | {"records": st.records}, f, indent=1))
        files.append(js)
        if plot:
            files.append(save_figure(study_figure(st), folder / f"{stem}.png"))
            files.append(save_figure(confusion_figure(st), folder / f"{stem}_confusion.png"))
            files.append(save_figure(lead_time_figure(st), folder / f"{stem}_lead_times.png"))
            files.append(save_figure(lead_time_figure(st, kind="warning"), folder / f"{stem}_warning_times.png"))
    if as_json:
        echo_json(st.to_dict() | {"files": [str(p) for p in files]})
        return
    c = st.confusion()

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.3f}"

    click.echo(f"{st.scenario} on {st.robot}, law {st.law}: {st.samples} random pushes (seed {st.seed}), "
               f"{st.wall_s:.1f} s; criterion margin {1e3 * st.fail_margin:g} mm")
    click.echo(f"  will not recover: {c['tp'] + c['fn']} of {c['n']}")
    click.echo(f"  confusion            predicted fails  predicted recovers")
    click.echo(f"    fails              {c['tp']:>15d}  {c['fn']:>18d}")
    click.echo(f"    recovers           {c['fp']:>15d}  {c['tn']:>18d}")
    click.echo(f"  precision {pct(c['precision'])}, recall {pct(c['recall'])}")
    if c["lead_median_s"] is not None:
        click.echo(f"  push to prediction: median {1e3 * c['lead_median_s']:.0f} ms, 90 % {1e3 * c['lead_p90_s']:.0f} ms, "
                   f"max {1e3 * c['lead_max_s']:.0f} ms; {c['at_push_step']} at the push step, "
                   f"{c['before_push']} before the push")
    if c["late_failures"]:
        click.echo(f"  failures whose verdict comes > 50 ms after the push: {c['late_failures']}, predicted "
                   f"{c['late_predicted']}, push to prediction median {1e3 * (c['late_lead_median_s'] or 0):.0f} ms, "
                   f"{100 * (c['late_within_100ms'] or 0):.0f} % within 100 ms")
    if c["warning_median_s"] is not None:
        click.echo(f"  prediction to the failure verdict: median {1e3 * c['warning_median_s']:.0f} ms")
    for p in files:
        click.echo(f"wrote {p}")


@click.command()
@click.argument("robot")
@scenario_option
@click.option("--push", "index", type=int, default=0, show_default=True, help="Which push of the scenario to scale.")
@click.option("--impulse", type=float, default=None, help="Its magnitude, N s (default: the scenario's).")
@click.option("--law", "laws", multiple=True, type=click.Choice(LAW_CHOICES),
              help="Laws to overlay (repeatable; default: weighted and capture).")
@output_file_option("The figure (PNG).", default="capture.png")
@click.option("--phase", "phase_out", type=click.Path(dir_okay=False), default=None,
              help="Also write the CoM phase plane with the zero dynamics' separatrix (PNG).")
@robot_options("the runs' verdicts, the zero dynamics' eigenvalue and the figure paths")
def capture(robot, scenario, index, impulse, laws, out, phase_out, build_dir, support, as_json) -> None:
    """Plot ZMP, capture point and support against time for one push of ROBOT's scenario, law by law."""
    from pathlib import Path

    import numpy as np

    from zmpguard.runtime.running.batch import scale_push
    from zmpguard.runtime.running.simulate import simulate
    from zmpguard.runtime.studies.failure import capture_figure
    from zmpguard.runtime.studies.margin_plots import save_figure

    build, sc = load_robot_and_scenario(robot, scenario, build_dir, support, feature="failure")
    if impulse is not None:
        sc = scale_push(sc, index, impulse)
    path = Path(out)
    writable_dir(path.parent if str(path.parent) else ".", "-o/--output")
    ax = None
    runs = []
    results = []
    for k, law in enumerate(laws or ("weighted", "capture")):
        res = simulate(build, sc.with_law(law), warn=False)
        results.append(res)
        fig = capture_figure(res, ax=ax, support=build.support, color=f"C{k}")
        ax = fig.axes[0]
        s = res.summary
        runs.append({"law": law, "recovered": s["recovered"], "failure": s["failure"],
                     "predicted_failure_at": s["predicted_failure_at"], "max_violation_mm": s["max_violation_mm"]})
    ax.set_title(f"{sc.name}: push {index} of {abs(float(sc.pushes[index].impulse[0])):g} N s; "
                 + ", ".join(f"{r['law']} {'recovers' if r['recovered'] else 'fails'}" for r in runs), fontsize=9)
    files = [save_figure(ax.figure, path)]
    zd = None
    if phase_out:
        from zmpguard.runtime.studies.failure import com_phase_figure
        from zmpguard.runtime.studies.phase import equilibrium_near

        # the zero dynamics with the ZMP held at the heel bound, at the rest posture on its
        # equilibrium manifold nearest the final posture: a saddle, +-omega
        y_l = float(sc.admissible[0])
        eq, _ = equilibrium_near(build, y_l, sc.trajectory.final)
        lam = np.asarray(eq.eigenvalues)
        om = float(np.max(lam.real))
        com = np.ravel(np.asarray(build.function("com")(eq.q), float))
        zd = {"edge": y_l, "unstable_eigenvalue": om, "type": eq.type,
              "pendulum_rate": float(np.sqrt(float(build.description.get("gravity", 9.81)) / com[1])),
              "com_height": float(com[1])}
        cp = sc.controller_params(build.description)
        fig = com_phase_figure(results, edge=y_l, omega=zd["pendulum_rate"], inset=cp.cp_inset, after=sc.pushes[index].t)
        fig.axes[0].set_title(f"CoM phase plane after the push; zero dynamics at the heel: saddle, +-{om:.2f} 1/s", fontsize=9)
        fp = Path(phase_out)
        writable_dir(fp.parent if str(fp.parent) else ".", "--phase")
        files.append(save_figure(fig, fp))
    if as_json:
        echo_json({"scenario": sc.name, "runs": runs, "zero_dynamics": zd, "files": [str(f) for f in files]})
        return
    for r in runs:
        click.echo(f"  {r['law']:>9s}: {'recovered' if r['recovered'] else 'NOT recovered: ' + str(r['failure'])}"
                   + (f"; failure predicted at t = {r['predicted_failure_at']:.3f} s"
                      if r["predicted_failure_at"] is not None else ""))
    if zd is not None:
        click.echo(f"  zero dynamics with the ZMP held at {zd['edge']:.3f} m: {zd['type']}, unstable eigenvalue "
                   f"{zd['unstable_eigenvalue']:.3f} 1/s (pendulum sqrt(g/c_z) = {zd['pendulum_rate']:.3f} 1/s)")
    for f in files:
        click.echo(f"wrote {f}")
