"""``zmpguard robustness``: the controller on a robot that is not its model (MuJoCo, free foot), one row per change."""

from __future__ import annotations

import json

import click

from zmpguard.cli.common import LAW_CHOICES, echo_json, load_robot_and_scenario, robot_options, scenario_option, writable_dir
from zmpguard.cli.progress import LazyProgress
from zmpguard.cli.study_options import executor_options, output_options

__all__ = ["robustness"]


@click.command()
@click.argument("robot")
@scenario_option
@click.option("--perturb", "perturb", multiple=True,
              help="One row (repeatable): items joined by ';', e.g. 'mass.trunk=-10%', 'com.trunk=+0.02', "
                   "'K=-20%', 'damping=0.5', 'noise=0.002,0.02', 'delay=5ms;wrench', 'ground_friction=0.3', "
                   "'ground_stiffness=0.02', 'none'. Default: the bundled set of rows.")
@click.option("--mode", "modes", multiple=True, type=click.Choice(["on", "off", "exact"]),
              help="Run with the scenario's disturbance estimator (on), without it (off), and/or with the "
                   "controller built for the changed robot itself (exact: the reference, one more build per row "
                   "that changes masses, CoMs, inertias or K; for a row with a delay, the ideal prediction over "
                   "it); default on and off.")
@click.option("--law", type=click.Choice(LAW_CHOICES), default=None, help="Corrective law (default: the scenario's).")
@click.option("--push-limit", "push_limit", is_flag=True,
              help="Also bisect the largest multiple of the scenario's first push each row recovers (slow).")
@click.option("--verdict", type=click.Choice(["recovered", "standing"]), default="recovered", show_default=True,
              help="What a --push-limit run must achieve: recovered (the posture back within 0.01 rad too) or "
                   "standing (no tip, no body point on the floor; the posture not judged).")
@click.option("--samples", type=click.IntRange(min=1), default=None,
              help="Monte-Carlo mode: this many random robots (every link mass, the heaviest link's CoM, every "
                   "inertia and motor K drawn at random) instead of the rows.")
@click.option("--width", "widths", multiple=True, metavar="KEY=VALUE",
              help="Monte-Carlo mode: a draw's width (repeatable): mass, inertia, K relative, com in m (defaults "
                   "mass=0.1, com=0.02, inertia=0.2, K=0.2); e.g. --width K=0 keeps the motors as modelled.")
@click.option("--measure", "measured", multiple=True, type=click.Choice(["wrench", "torque"]),
              help="Monte-Carlo mode: the controller is also given this measurement (repeatable): the sole's "
                   "wrench, the motors' torques (as the row items wrench and torque).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the noise and of the Monte-Carlo robots (sample i: SeedSequence(seed, spawn_key=(i,))).")
@executor_options
@output_options("Write robustness_<robot>.json (with --plot the figure) here.",
                "Write the figure of the rows (default folder: out).")
@robot_options("the study")
def robustness(robot, scenario, perturb, modes, law, push_limit, verdict, samples, widths, measured, seed, executor,
               workers, out, plot, build_dir, support, as_json) -> None:
    """Run ROBOT's scenario on MuJoCo with the world changed (masses, CoMs, motors, noise, delay, ground), the
    controller keeping its model, with and without the disturbance estimator."""
    from zmpguard.runtime.studies.executors import open_executor
    from zmpguard.runtime.files import atomic_write
    from zmpguard.runtime.studies.robustness import (DEFAULT_ROWS, MODES, monte_carlo_robustness, parse_perturbation,
                                             parse_widths, plot_robustness)
    from zmpguard.runtime.studies.robustness import robustness as run
    from zmpguard.runtime.contact.validate import require_mujoco

    require_mujoco()
    w = parse_widths(widths)  # a bad width: one line before any build
    if (widths or measured) and samples is None:
        raise click.UsageError("--width and --measure set a Monte-Carlo draw; give --samples N too (a row takes "
                               "the items wrench and torque in --perturb)")
    if samples is not None and (perturb or push_limit):
        raise click.UsageError("--samples draws random robots; it takes no --perturb or --push-limit")
    build, sc = load_robot_and_scenario(robot, scenario, build_dir, support)
    if law is not None:
        sc = sc.with_law(law)
    modes = list(modes) or list(MODES)
    if plot and not out:
        out = "out"
    folder = writable_dir(out, "--out") if out else None
    stem = f"robustness_{build.robot}"
    files = []
    bar = LazyProgress("robustness runs")
    if samples is not None:
        try:
            with open_executor(executor, workers) as ex:
                res = monte_carlo_robustness(build, sc, samples, seed=seed, modes=modes, widths=w, executor=ex,
                                             workers=workers, progress=bar, measured=measured)
        finally:
            bar.close()
        if folder is not None:
            p = folder / f"{stem}_mc.json"
            atomic_write(p, lambda f: json.dump(res, f, indent=1))
            files.append(p)
        if as_json:
            echo_json(dict(res, files=[str(p) for p in files]))
            return
        click.echo(f"{sc.name} on {build.robot}, MuJoCo (free foot): {samples} random robots (seed {seed}), "
                   f"{res['wall_s']:.1f} s")
        for m in modes:
            r = res["recovery"][m]
            click.echo(f"  estimator {m:>3s}: recovered {r['recovered']}/{r['n']} = {100 * r['rate']:.1f} % "
                       f"(95 % Wilson {100 * r['ci'][0]:.1f}-{100 * r['ci'][1]:.1f} %)")
        for p in files:
            click.echo(f"wrote {p}")
        return
    perts = [parse_perturbation(s, build) for s in (perturb or DEFAULT_ROWS)]
    try:
        with open_executor(executor, workers) as ex:
            study = run(build, sc, perts, modes=modes, push_limit=push_limit, executor=ex, seed=seed, progress=bar,
                        verdict=verdict)
    finally:
        bar.close()
    if folder is not None:
        p = folder / f"{stem}.json"
        atomic_write(p, lambda f: json.dump(study.to_dict(), f, indent=1))
        files.append(p)
        if plot:
            from zmpguard.runtime.studies.margin_plots import save_figure

            files.append(save_figure(plot_robustness(study), folder / f"{stem}.png"))
    if as_json:
        echo_json(dict(study.to_dict(), files=[str(p) for p in files]))
        return
    click.echo(f"{sc.name} on {build.robot}, MuJoCo (free foot), law {sc.controller.law if hasattr(sc, 'controller') else sc.law}; estimator "
               f"{', '.join(modes)}; {len(perts)} rows in {study.wall_s:.1f} s")
    label = {"on": "estimator on", "off": "estimator off", "exact": "exact model (reference)"}
    head = f"{'change':24s}" + "".join(f" | {label[m]:^52s}" for m in modes)
    click.echo(head)
    click.echo(f"{'':24s}" + " | recovered pitch deg lift mm |CoP-ZMP| mm posture rad" * len(modes)
               + ("  push limit N s" if push_limit else ""))
    for r in study.rows:
        line = f"{r['perturb'][:24]:24s}"
        for m in modes:
            s = r[m]
            lim = f" {s['push_limit']:5.1f}" if push_limit else ""
            line += (f" | {'yes' if s['recovered'] else 'NO':>9s} {s['max_pitch_deg']:9.3f} {s['lift_mm']:7.2f} "
                     f"{s['cop_vs_zmp_mm']:11.2f} {s['final_error']:11.4f}{lim}")
        click.echo(line)
    for p in files:
        click.echo(f"wrote {p}")
