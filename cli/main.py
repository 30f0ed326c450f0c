"""The click group ``zmpguard``; subcommands live in ``cli/cmd_*.py`` and load lazily.

Each command is a thin shell over the library: it parses options, calls one
function of :mod:`zmpguard.runtime` or :mod:`zmpguard.codegen`, and prints the
result (a table, or one JSON object with ``--json``). Errors of the
:class:`~zmpguard.runtime.errors.ZmpguardError` hierarchy become a one-line
message and exit status 2, never a traceback.
"""

from __future__ import annotations

import importlib
import logging
import sys

import click

__all__ = ["main", "COMMANDS", "MAX_ERROR_CHARS"]

#: command name -> "module:attribute" of its click command
COMMANDS: dict[str, str] = {
    "robots": "zmpguard.cli.cmd_robots:robots",
    "generate": "zmpguard.cli.cmd_generate:generate",
    "simulate": "zmpguard.cli.cmd_simulate:simulate",
    "demo": "zmpguard.cli.cmd_simulate:demo",
    "limit": "zmpguard.cli.cmd_limit:limit",
    "actuators": "zmpguard.cli.cmd_actuators:actuators",
    "margins": "zmpguard.cli.cmd_margins:margins",
    "montecarlo": "zmpguard.cli.cmd_montecarlo:montecarlo",
    "phase": "zmpguard.cli.cmd_phase:phase",
    "plot": "zmpguard.cli.cmd_plot:plot",
    "bench": "zmpguard.cli.cmd_bench:bench",
    "validate": "zmpguard.cli.cmd_validate:validate",
    "scenario": "zmpguard.cli.cmd_scenario:scenario",
    "import": "zmpguard.cli.cmd_import:import_cmd",
    "animate": "zmpguard.cli.cmd_animate:animate",
    "report": "zmpguard.cli.cmd_report:report",
    "failure": "zmpguard.cli.cmd_failure:failure",
    "capture": "zmpguard.cli.cmd_failure:capture",
    "robustness": "zmpguard.cli.cmd_robustness:robustness",
}


class _LazyGroup(click.Group):
    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,  # type: ignore[override]
             **extra):
        # click's standalone mode prints a usage error as a usage line, a hint and the message (three
        # lines and a blank); bad input gets one line here, like every other refusal, so click runs
        # non-standalone and this method does the standalone part (exit statuses as click's)
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "zmpguard"
            _fail(f"{exc.format_message()} (see '{where} --help')")
        except click.exceptions.Abort:
            click.echo("Aborted!", err=True)
            sys.exit(1)
        except click.ClickException as exc:  # a file click itself could not open, ...
            _fail(exc.format_message())
        # non-standalone click returns an Exit's code (--help, --version: 0) or the command's value
        sys.exit(rv if isinstance(rv, int) else 0)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = COMMANDS.get(cmd_name)
        if target is None:
            return None
        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)

    def invoke(self, ctx: click.Context):  # type: ignore[override]
        from zmpguard.runtime.errors import ZmpguardError

        try:
            return super().invoke(ctx)
        except ZmpguardError as exc:
            _fail(str(exc))
        except OSError as exc:  # a file or folder at the edge: unreadable, unwritable, missing
            where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
            _fail(f"{exc.strerror or exc}{':' if where else ''}{where}")
        except UnicodeError as exc:
            _fail(f"text is not valid UTF-8: {exc}; save the file as UTF-8")
        except RecursionError:
            _fail("input nested too deeply to process")
        except MemoryError:  # sizes are bounded up front; this is a machine with less memory than they allow
            _fail("ran out of memory: this machine cannot hold what the command was asked to compute; ask for less "
                  "(a shorter run, a smaller grid, fewer samples or workers)")


#: the longest error line the CLI prints (characters)
MAX_ERROR_CHARS = 2000


def _fail(message: str) -> None:
    """Print ``error: <message>`` on one line of at most MAX_ERROR_CHARS and exit 2."""
    line = "error: " + " ".join(message.split())
    if len(line) > MAX_ERROR_CHARS:
        line = line[: MAX_ERROR_CHARS - 3] + "..."
    click.echo(line, err=True)
    sys.exit(2)


@click.group(cls=_LazyGroup)
@click.version_option(package_name="zmpguard", prog_name="zmpguard", message="%(prog)s %(version)s")
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug).")
def main(verbose: int) -> None:
    """zmpguard: invariance-controlled ZMP balance for legged robots, planar and 3-D."""
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
