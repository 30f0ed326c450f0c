"""``zmpguard simulate`` and ``zmpguard demo``."""

from __future__ import annotations

import json
from pathlib import Path

import click

from zmpguard.cli.progress import LazyProgress

__all__ = ["simulate", "demo"]

_LAWS = ["min-norm", "nearest", "weighted"]


def _load(robot: str, scenario: str | None, build_dir: str | None):
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.scenario import default_scenario, load_scenario

    build = load_build(robot, build_root=build_dir)
    name = scenario or default_scenario(build.manifest["robot"])
    sc = load_scenario(name, build.joint_names, build.point_names, tuple(build.support))
    return build, sc


def _table(rows: dict[str, dict], keys) -> str:
    heads = list(rows)
    lines = [f"{'':24s}" + "".join(f"{h:>16s}" for h in heads)]
    for k in keys:
        cells = []
        for h in heads:
            v = rows[h].get(k)
            cells.append(f"{v:16.4g}" if isinstance(v, float) else f"{str(v):>16s}")
        lines.append(f"{k:24s}" + "".join(cells))
    return "\n".join(lines)


def _verdict_lines(rows: dict[str, dict]) -> str:
    """Why each run failed (``failure``) and its warnings, one line each (verdicts against the real foot)."""
    lines = []
    for head, s in rows.items():
        lines.append(f"{head}: " + ("recovered" if s.get("recovered") else f"not recovered: {s.get('failure')}"))
        lines += [f"{head}: warning: {w}" for w in s.get("warnings") or []]
    return "\n".join(lines)


@click.command()
@click.argument("robot")
@click.option("--scenario", "scenario", default=None, help="Bundled scenario name or YAML file (default: the robot's).")
@click.option("--no-invariance", is_flag=True, help="Nominal control only (corrective law off).")
@click.option("--law", type=click.Choice(_LAWS), default=None, help="Corrective law (default: the scenario's).")
@click.option("--switching", type=click.Choice(["predictive", "paper"]), default=None,
              help="Sampled-time switching (predictive) or the paper's law (12) exactly.")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None, help="Write .npz/.csv/summary here.")
@click.option("--plot", is_flag=True, help="Also write the figures (ZMP, joints, mode, snapshots) to --out.")
@click.option("--build-dir", default=None, type=click.Path(file_okay=False), help="Root of compiled builds.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def simulate(robot, scenario, no_invariance, law, switching, out, plot, build_dir, as_json) -> None:
    """Simulate ROBOT (bundled name or description file) in a scenario."""
    from zmpguard.runtime.simulate import simulate as run

    build, sc = _load(robot, scenario, build_dir)
    if law:
        sc = sc.with_law(law)
    if no_invariance:
        sc = sc.with_law("off")
    if switching:
        sc = sc.with_switching(switching)
    bar = LazyProgress("simulating", enabled=True)
    try:
        res = run(build, sc, progress=bar)
    finally:
        bar.close()
    if plot and not out:
        out = "out"
    if out:
        res.save(out)
    if plot:
        from zmpguard.runtime.plots import save_figures

        for path in save_figures(res, build.segments, out).values():
            if not as_json:
                click.echo(f"figure: {path}")
    if as_json:
        click.echo(json.dumps(res.summary))
    else:
        s = res.summary
        click.echo(f"{sc.name} on {build.manifest['robot']}: law={s['law']} switching={s['switching']}")
        click.echo(_table({"run": s}, ("zmp_min", "zmp_max", "max_violation_mm", "corrective_fraction",
                                        "final_error", "diverged", "recovered", "steps", "wall_s")))
        click.echo(_verdict_lines({"run": s}))


@click.command()
@click.option("--out", "out", type=click.Path(file_okay=False), default="out/demo", show_default=True,
              help="Folder for the figures and data.")
@click.option("--scenario", "scenario", default="one_leg_push", show_default=True)
@click.option("--robot", default="humanoid8", show_default=True)
@click.option("--build-dir", default=None, type=click.Path(file_okay=False), help="Root of compiled builds.")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as one JSON object.")
def demo(out, scenario, robot, build_dir, as_json) -> None:
    """The humanoid push demo: the scenario with and without invariance control."""
    from zmpguard.runtime.demo import COMPARISON_KEYS, run_comparison

    build, sc = _load(robot, scenario, build_dir)
    bar = LazyProgress("simulating both runs")
    try:
        res = run_comparison(build, sc, out, progress=bar)
    finally:
        bar.close()
    if as_json:
        click.echo(json.dumps(res.comparison))
        return
    click.echo(f"{sc.name} on {build.manifest['robot']} ({sc.duration:g} s at dt = {sc.dt * 1e3:g} ms; "
               f"pushes: " + ", ".join(f"{abs(p.impulse[0]):g} N s at {p.point} t={p.t:g} s" for p in sc.pushes) + ")")
    click.echo(_table({"with invariance": res.with_ic.summary, "without": res.without_ic.summary}, COMPARISON_KEYS))
    click.echo(_verdict_lines({"with invariance": res.with_ic.summary, "without": res.without_ic.summary}))
    inside = res.with_ic.summary["max_violation_mm"] <= 0.1
    click.echo(f"ZMP inside [{sc.bounds[0]:g}, {sc.bounds[1]:g}] m with invariance control: "
               f"{'yes' if inside else 'NO'} (max violation {res.with_ic.summary['max_violation_mm']:.4f} mm); "
               f"without: min {res.without_ic.summary['zmp_min']:.3f} m, max {res.without_ic.summary['zmp_max']:.3f} m")
    click.echo(f"figures and data: {Path(out).resolve()}")
    for key in sorted(res.files):
        if key.startswith("figure."):
            click.echo(f"  {res.files[key]}")
