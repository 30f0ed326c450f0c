"""Options and helpers every ``zmpguard`` command shares, so that one flag means
one thing everywhere.

* ``--build-dir DIR``: the root of compiled builds, on every command that builds
  or loads one (default ``$ZMPGUARD_BUILD_DIR``, the checkout's ``generated/``,
  else the user cache). The earlier spellings (``-o/--output`` of ``generate``,
  ``--build-root`` of ``bench``) still work, hidden from the help (deprecated).
* ``--support HEEL TOE``: the support interval of a URDF robot, on every command
  that takes a ROBOT (URDF has no such field).
* ``--law``: ``off`` is nominal control only (invariance control off) on every
  command; ``min-norm``, ``nearest``, ``weighted`` are the paper's laws (14), (15), (17).
* ``--json``: every command prints one JSON object (or list) instead of text.
* ``--out DIR`` is always a folder: where a command that writes several files puts them
  (simulate, validate, demo, margins, montecarlo, failure, actuators, plot).
  ``-o/--output FILE`` is always the one file a command writes (animate, report, capture,
  phase, import, scenario init). The earlier ``--out FILE`` of the one-file commands still
  works, hidden; ``generate``'s hidden ``-o/--output`` is the deprecated spelling of
  ``--build-dir``, the one exception, kept for old scripts.

No logic lives here beyond parsing: the commands call the library.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Iterable

import click

from zmpguard.runtime.params import ACTUATORS, LAWS, SWITCHING

__all__ = [
    "LAW_CHOICES",
    "SWITCHING_CHOICES",
    "ACTUATOR_CHOICES",
    "build_dir_option",
    "output_file_option",
    "constraints_option",
    "support_option",
    "json_option",
    "actuators_option",
    "robot_options",
    "scenario_option",
    "robot_description",
    "load_robot",
    "load_robot_and_scenario",
    "writable_dir",
    "echo_json",
    "table",
]

#: the corrective laws a command accepts (the parameter module's codes); ``off`` means invariance control off
LAW_CHOICES: tuple[str, ...] = tuple(LAWS)
#: the switching laws (``predictive``: sampled-time; ``paper``: the paper's law (12) exactly)
SWITCHING_CHOICES: tuple[str, ...] = tuple(SWITCHING)
#: the actuator modes (``motor``: the motor model; ``rigid``: the torques are the input)
ACTUATOR_CHOICES: tuple[str, ...] = tuple(ACTUATORS)

_BUILD_HELP = ("Root folder of compiled builds (default: $ZMPGUARD_BUILD_DIR, the checkout's generated/, "
               "or the user cache).")


def build_dir_option(*legacy: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--build-dir DIR`` (passed to the command as ``build_dir``), plus the
    hidden, deprecated ``legacy`` spellings of the same option."""

    def keep(ctx: click.Context, param: click.Parameter, value: Any) -> None:
        if value is not None:
            ctx.params["build_dir"] = value
        else:
            ctx.params.setdefault("build_dir", None)

    def old(ctx: click.Context, param: click.Parameter, value: Any) -> None:
        if value is not None:  # silent: scripts written for the old name keep working
            ctx.params["build_dir"] = value

    def deco(f: Callable[..., Any]) -> Callable[..., Any]:
        if legacy:
            f = click.option(*legacy, "_legacy_build_dir", type=click.Path(file_okay=False), default=None,
                             hidden=True, expose_value=False, callback=old)(f)
        return click.option("--build-dir", "_build_dir", type=click.Path(file_okay=False), default=None,
                            expose_value=False, callback=keep, help=_BUILD_HELP)(f)

    return deco


def output_file_option(help: str, default: str | None = None) -> Callable[[Callable[..., Any]], Callable[..., Any]]:  # noqa: A002
    """``-o/--output FILE`` (passed to the command as ``out``; ``default`` when not given), plus
    the hidden earlier spelling ``--out FILE`` of the same option."""

    def keep(ctx: click.Context, param: click.Parameter, value: Any) -> None:
        if value is not None:
            ctx.params["out"] = value
        else:
            ctx.params.setdefault("out", default)

    def old(ctx: click.Context, param: click.Parameter, value: Any) -> None:
        if value is not None:  # silent: scripts written for the old name keep working
            ctx.params["out"] = value

    def deco(f: Callable[..., Any]) -> Callable[..., Any]:
        f = click.option("--out", "_legacy_output", type=click.Path(dir_okay=False), default=None, hidden=True,
                         expose_value=False, callback=old)(f)
        shown = f" [default: {default}]" if default else ""
        return click.option("-o", "--output", "_output", type=click.Path(dir_okay=False), default=None,
                            expose_value=False, callback=keep, metavar="FILE", help=help + shown)(f)

    return deco


def support_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--support HEEL TOE`` (m, foot frame x) for a URDF robot, passed as ``support``."""
    return click.option("--support", nargs=2, type=float, default=None, metavar="HEEL TOE",
                        help="Support interval (m) of a URDF robot (URDF has no such field).")(f)


def actuators_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--actuators motor|rigid`` (passed as ``actuators``; default: the scenario's, else motor)."""
    return click.option("--actuators", type=click.Choice(ACTUATOR_CHOICES), default=None,
                        help="motor: the motor model tau' + K tau = v (the ZMP of relative degree 1); rigid: the "
                             "torques are the input (relative degree 0, its own build). Default: the scenario's, "
                             "else motor.")(f)


def constraints_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--constraints KEY=VALUE[,KEY=VALUE...]``: the scenario's ``constraints:`` block
    with these settings replaced (``runtime.scenario.override_constraints``)."""
    return click.option("--constraints", "constraints", default=None, metavar="KEY=VALUE[,...]",
                        help="Override the scenario's constraints: block, e.g. joint_limits=off,zmp_margin=0 "
                             "(joint_limits, velocity_limits, torque_limits, input_limits: on/off; zmp_margin m, "
                             "friction mu, min_normal_force N: a number or off; joint_limit_rate, "
                             "velocity_limit_rate 1/s).")(f)


def json_option(what: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--json`` (passed as ``as_json``)."""
    return click.option("--json", "as_json", is_flag=True, help=f"Print {what} as one JSON object.")


def robot_options(what: str, *, actuators: bool = False) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """The options of a command that loads ROBOT's build: ``--build-dir``, ``--support``,
    with ``actuators`` also ``--actuators``, and ``--json`` printing ``what`` (in this order
    in the help)."""

    def deco(f: Callable[..., Any]) -> Callable[..., Any]:
        f = json_option(what)(f)
        if actuators:
            f = actuators_option(f)
        return build_dir_option()(support_option(f))

    return deco


#: the help of ``--scenario`` where it names the scenario to run
_SCENARIO_HELP = "Bundled scenario name or YAML file (default: the robot's)."


def scenario_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--scenario NAME|FILE`` (passed as ``scenario``; default: the robot's bundled scenario)."""
    return click.option("--scenario", "scenario", default=None, help=_SCENARIO_HELP)(f)


def robot_description(robot: str, support: Iterable[float] | None = None) -> Any:
    """The description of ROBOT (bundled name, YAML or URDF path; ``support`` for a URDF), parsed
    without CasADi: what a command checks before it builds anything."""
    from zmpguard.codegen.description import load_description

    if support:
        sup = [float(x) for x in support]
        return load_description(robot, support=(sup[0], sup[1]))
    return load_description(robot)


def load_robot(robot: str, build_dir: str | None, support: Iterable[float] | None = None,
               actuators: str | None = None, feature: str | None = None) -> Any:
    """The build of ROBOT (bundled name, YAML or URDF path) for ``actuators`` (motor or
    rigid; None: motor), generated when missing. ``feature`` (a key of
    :data:`zmpguard.runtime.kinds.ONLY`, e.g. ``"margins"``) is refused in one line before
    anything is built when it does not exist for the robot's model kind."""
    from zmpguard.runtime.kinds import require_kind
    from zmpguard.runtime.loading.library import load_build

    desc = robot_description(robot, support)
    for f in (feature, "actuators" if actuators == "rigid" else None):
        if f:
            require_kind(desc, f, desc.name)
    return load_build(desc if support else robot, build_root=build_dir, actuators=actuators)


def load_robot_and_scenario(robot: str, scenario: str | None, build_dir: str | None,
                            support: Iterable[float] | None = None,
                            actuators: str | None = None, feature: str | None = None,
                            laws: Iterable[str | None] = ()) -> tuple[Any, Any]:
    """The build of ROBOT and the scenario (a bundled name or YAML file; default:
    the robot's bundled scenario), of either model kind. ``actuators`` (``--actuators``) picks the
    build's actuator mode and switches the scenario to it; None: the scenario's ``actuators``.

    Checked before anything is built: ``feature`` and ``laws`` exist for the robot's kind
    (:func:`zmpguard.runtime.kinds.require_kind`), the scenario is of the robot's kind, and a 3-D
    scenario fits the robot's joints, limits and points."""
    from zmpguard.runtime.errors import ScenarioError
    from zmpguard.runtime.kinds import SPATIAL, kind_of, require_kind
    from zmpguard.runtime.loading.library import load_build
    from zmpguard.runtime.setup.scenario import default_scenario, load_scenario_for, scenario_actuators

    desc = robot_description(robot, support)
    for f in (feature, *laws, "actuators" if actuators == "rigid" else None):
        if f:
            require_kind(desc, f, desc.name)
    if scenario is None:
        try:
            scenario = default_scenario(desc.name)
        except ScenarioError as exc:
            raise ScenarioError(f"{exc}; pass --scenario FILE") from None
    if kind_of(desc) == SPATIAL:
        sc = load_scenario_for(desc, scenario)  # the whole file checked against the robot, before the build
        return load_build(desc if support else robot, build_root=build_dir), sc
    mode = actuators or scenario_actuators(scenario)
    build = load_robot(robot, build_dir, support, actuators=mode)
    sc = load_scenario_for(build, scenario)
    return build, sc.with_actuators(mode)


def writable_dir(path: "str | os.PathLike[str]", option: str) -> Path:
    """Create ``path`` (and parents) and check it takes files; else raise
    :class:`~zmpguard.runtime.errors.OutputError` naming the option (one line)."""
    from zmpguard.runtime.errors import OutputError

    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / f".zmpguard-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"{option} {p}: cannot write there ({exc.strerror or exc})", path=p,
                          fix=f"pass a writable folder to {option}") from None
    return p


def echo_json(data: Any) -> None:
    """Print one JSON document (paths as strings)."""
    click.echo(json.dumps(data, default=str))


def table(rows: dict[str, dict[str, Any]], keys: Iterable[str]) -> str:
    """Columns ``rows`` (name -> summary), one line per key."""
    heads = list(rows)
    lines = [f"{'':24s}" + "".join(f"{h:>16s}" for h in heads)]
    for k in keys:
        cells = []
        for h in heads:
            v = rows[h].get(k)
            cells.append(f"{v:16.4g}" if isinstance(v, float) else f"{str(v):>16s}")
        lines.append(f"{k:24s}" + "".join(cells))
    return "\n".join(lines)
