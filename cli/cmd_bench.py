"""``zmpguard bench``: timings of the compiled controller against the alternatives (zmpguard.bench)."""

from __future__ import annotations

import sys
import time

import click

from zmpguard.cli.common import build_dir_option

__all__ = ["bench"]


@click.command()
@click.option("--robot", default="humanoid8", show_default=True, help="Robot of the step, scenario and peer benchmarks.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the table.")
@click.option("--quick", is_flag=True, help="Fewer repeats and short horizons (the C++ peer is compiled once, then reused).")
@click.option("--section", "sections", default=None, metavar="NAME[,NAME...]",
              help="Run only these sections (their requirements are added); --list-sections names them.")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="Override one section setting, e.g. --set repeats=3 --set chains=[1,2] (repeatable).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write the scaling figure (PNG/PDF/SVG) when the scaling section ran.")
@click.option("--native", is_flag=True,
              help="Compile both sides for this CPU (-O3 -march=native builds and C++ peers); portable flags otherwise.")
@click.option("--list-sections", is_flag=True, help="List the sections and exit.")
@build_dir_option("--build-root")
def bench(robot: str, as_json: bool, quick: bool, sections: str | None, settings: tuple[str, ...],
          plot_path: str | None, native: bool, list_sections: bool, build_dir: str | None) -> None:
    """Benchmark the compiled closed loop: per-step times, the push scenario against a Python loop,
    CasADi's interpreter, NumPy and Pinocchio from Python, the same loop in C++ over Pinocchio,
    cold builds and warm loads, the phase-portrait rollout and scaling."""
    from zmpguard.bench import (SECTIONS, UnknownConfigKeyError, UnknownSectionError, config_for, dump_json,
                                format_table, parse_setting, run_bench)

    if list_sections:
        for name, s in SECTIONS.items():
            click.echo(f"{name:<12} {'default' if s.default else 'on demand':<10} {s.summary}")
        return
    names = None if sections is None else [s.strip() for s in sections.split(",") if s.strip()]
    try:
        config = dict(parse_setting(s) for s in settings)
        config_for(quick, config)
        if names is not None:
            from zmpguard.bench.registry import resolve

            resolve(names)
    except (ValueError, UnknownConfigKeyError, UnknownSectionError) as exc:
        from zmpguard.runtime.errors import ParameterError

        raise ParameterError(str(exc)) from None  # one line and exit 2, like every refusal
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        click.echo(f"[{time.perf_counter() - t0:6.1f} s] {msg}", err=True)

    result = run_bench(robot=robot, quick=quick, progress=progress, build_root=build_dir, config=config,
                       sections=names, native=native)
    if plot_path:
        if not result.get("scaling"):
            raise click.UsageError("--plot needs the scaling section (add --section scaling)")
        from zmpguard.bench.plots import save_scaling_plot

        save_scaling_plot(result["scaling"], plot_path)
        result["scaling"]["plot"] = plot_path
    if as_json:
        click.echo(dump_json(result))
    else:
        click.echo(format_table(result))
    sys.stdout.flush()
