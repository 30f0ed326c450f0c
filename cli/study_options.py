"""Options shared by the study commands (``margins``, ``montecarlo``): where they run."""

from __future__ import annotations

from typing import Any, Callable

import click

__all__ = ["executor_options", "split_names", "split_floats"]


def executor_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Add ``--executor serial|threads|processes|dask[=ADDRESS]`` and ``--workers N``."""
    f = click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
                     help="Parallel workers (threads, processes or local Dask workers; sizes the tasks).")(f)
    f = click.option("--executor", "executor", default="processes", show_default=True,
                     help="serial, threads, processes, dask (a local cluster) or dask=ADDRESS "
                          "(a running scheduler, e.g. dask=tcp://host:8786).")(f)
    return f


def split_names(value: str | None) -> list[str] | None:
    """``"a,b"`` -> ``["a", "b"]`` (None stays None)."""
    if value is None:
        return None
    return [v.strip() for v in value.split(",") if v.strip()]


def split_floats(value: str | None, option: str) -> list[float] | None:
    """``"1,2.5"`` -> ``[1.0, 2.5]``; a bad number is a usage error naming ``option``."""
    if value is None:
        return None
    try:
        return [float(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated numbers, found {value!r}", param_hint=option) from None
