"""The command line a run or report was made with, for its provenance."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import click

__all__ = ["command_line"]


def command_line() -> str:
    """``zmpguard <arguments>`` as typed, when called as the ``zmpguard`` program
    (or ``python -m zmpguard...``); else the click command path (called from Python)."""
    prog = Path(sys.argv[0]).name if sys.argv else ""
    if prog == "zmpguard" or prog == "__main__.py":
        return shlex.join(["zmpguard", *sys.argv[1:]])
    ctx = click.get_current_context(silent=True)
    return f"{ctx.command_path if ctx else 'zmpguard'} (arguments not recorded: called from Python)"
