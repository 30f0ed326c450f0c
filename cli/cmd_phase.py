"""``zmpguard phase``: zero-dynamics phase analysis for a constant ZMP (paper Sec. V-A)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from zmpguard.cli.common import LAW_CHOICES, echo_json, load_robot, output_file_option, robot_options
from zmpguard.runtime.defaults import PHASE_GRID, PHASE_HORIZON, PHASE_OMEGA

__all__ = ["phase"]

log = logging.getLogger(__name__)


@click.command()
@click.argument("robot")
@click.option("--zmp", "rstar", type=float, required=True, help="Held ZMP r* (m, world x on the ground).")
@click.option("--switch-at", type=float, default=None,
              help="Also analyse the switched system: ZMP at the heel for q < Q, at the toe above (rad, 1 joint).")
@click.option("--grid", type=click.IntRange(3, 401), default=PHASE_GRID, show_default=True,
              help="Grid size N (N x N initial conditions of the switched analysis).")
@click.option("--horizon", type=click.FloatRange(min=0.0, min_open=True), default=PHASE_HORIZON, show_default=True,
              help="Integration horizon (s).")
@output_file_option("Figure path (default out/phase_<robot>_<zmp>.png; switching/equilibrium figures beside it).")
@click.option("--omega", type=float, default=PHASE_OMEGA, show_default=True,
              help="Nominal gains (triple pole at -omega, 1/s) for the corrective-mode eigenvalues.")
@click.option("--law", type=click.Choice(LAW_CHOICES), default=None,
              help="Corrective law for the corrective-mode eigenvalues (default nearest; off: invariance "
                   "control off, so no corrective mode to analyse).")
@click.option("--scenario", default=None, help="Take gains, law and weights from this scenario instead.")
@click.option("--posture", default=None,
              help="n > 1: start the equilibrium search here: 'start', 'final' (the scenario's) or "
                   "comma-separated angles in rad.")
@robot_options("the analysis (and the figure paths)")
def phase(robot: str, rstar: float, switch_at: float | None, grid: int, horizon: float, out: str | None,
          omega: float, law: str, scenario: str | None, posture: str | None, build_dir: str | None,
          support: tuple[float, float] | None, as_json: bool) -> None:
    """Equilibria, their types, singularities and portraits of the zero dynamics of ROBOT
    (a bundled name or a description path) with the ZMP held at --zmp."""
    from zmpguard.cli.common import writable_dir
    from zmpguard.runtime.setup.scenario import load_scenario_for
    from zmpguard.runtime.studies.phase import controller_params
    from zmpguard.runtime.studies.phase_plots import write_phase_report

    if scenario and law is not None:
        raise click.UsageError(f"--law {law} contradicts --scenario (the scenario's law is used); give one of them")
    law = law or "nearest"
    build = load_robot(robot, build_dir, support, feature="phase")
    name = build.robot
    path = Path(out) if out else Path("out") / f"phase_{name}_{rstar:g}.png"
    writable_dir(path.parent, "-o/--output")
    sc = load_scenario_for(build, scenario) if scenario else None
    # law off: the nominal controller never enters corrective mode; the gains still
    # define the controller, the corrective-mode eigenvalues are left out
    p = sc.params(build) if sc else controller_params(build, omega, "nearest" if law == "off" else law)
    q0 = None
    if posture in ("start", "final"):
        if sc is None:
            raise click.UsageError(f"--posture {posture} needs --scenario")
        q0 = sc.start if posture == "start" else sc.trajectory.final
    elif posture:
        try:
            q0 = [float(v) for v in posture.split(",")]
        except ValueError:
            raise click.UsageError("--posture takes 'start', 'final' or comma-separated angles (rad)") from None
    res, paths = write_phase_report(build, rstar, path, switch_at=switch_at, grid=grid, horizon=horizon,
                                    controller=p, posture=q0)
    data = res.to_dict()
    if law == "off" and not sc:
        data.pop("corrective_mode", None)
    data["figures"] = [str(p) for p in paths]
    if as_json:
        echo_json(data)
        return
    ex = data["existence"]
    click.echo(f"{name}: ZMP held at r* = {rstar:g} m; equilibria exist: {ex['exists']} ({ex['condition']})")
    for e in res.equilibria:
        lam = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in e.eigenvalues if abs(z) > 1e-6) or "all zero"
        click.echo(f"  q* = {[round(v, 6) for v in e.q.tolist()]} rad  type {e.type}  eigenvalues {lam}")
    if res.singularities is not None:
        click.echo(f"  singularities: {res.singularities.note} {res.singularities.q_in_range}")
    if res.switched is not None:
        click.echo(f"  switched at q = {switch_at:g}: bounded fraction {res.switched.fraction:.3f}")
    cm = data.get("corrective_mode")
    if cm:
        lam = sorted((complex(*z) for z in cm["eigenvalues"]), key=lambda z: -z.real)
        shown = ", ".join(f"{z.real:.4g}" + (f"{z.imag:+.2g}j" if abs(z.imag) > 1e-6 else "") for z in lam[:3])
        click.echo(f"  held in corrective mode ({cm['law']}): {cm['unstable']} unstable eigenvalue(s); "
                   f"largest {shown}, ... ({len(lam)} in all)")
    for p in paths:
        click.echo(f"  wrote {p}")
