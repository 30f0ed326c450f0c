"""Options shared by the study commands (``margins``, ``montecarlo``, ``failure``): where they run,
what they sample and where they write."""

from __future__ import annotations

from typing import Any, Callable

import click

__all__ = ["executor_options", "sampling_options", "output_options", "split_names", "split_floats"]


def executor_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Add ``--executor serial|threads|processes|dask[=ADDRESS]`` and ``--workers N``."""
    f = click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
                     help="Parallel workers (threads, processes or local Dask workers; sizes the tasks).")(f)
    f = click.option("--executor", "executor", default="processes", show_default=True,
                     help="serial, threads, processes, dask (a local cluster) or dask=ADDRESS "
                          "(a running scheduler, e.g. dask=tcp://host:8786).")(f)
    return f


def sampling_options(*, required: bool, seed_help: str,
                     distribution_help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Add ``--samples N`` (``required`` or default None), ``--seed S`` (default 0) and
    ``--distribution FILE``: the random pushes of a study (``runtime.montecarlo``)."""

    def deco(f: Callable[..., Any]) -> Callable[..., Any]:
        f = click.option("--distribution", type=click.Path(dir_okay=False), default=None, help=distribution_help)(f)
        f = click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help=seed_help)(f)
        # a required --samples has no default at all (click's "unset"), an optional one None
        extra: dict[str, Any] = {"required": True} if required else {"default": None}
        return click.option("--samples", type=click.IntRange(min=1), help="Number of random pushes.", **extra)(f)

    return deco


def output_options(out_help: str, plot_help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Add ``--out DIR`` (default None: nothing written) and the ``--plot`` flag (figures;
    the commands write them to ``out``, default folder ``out``)."""

    def deco(f: Callable[..., Any]) -> Callable[..., Any]:
        f = click.option("--plot", is_flag=True, help=plot_help)(f)
        return click.option("--out", type=click.Path(file_okay=False), default=None, help=out_help)(f)

    return deco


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
