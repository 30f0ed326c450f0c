"""A progress bar that appears only when a run takes longer than a second."""

from __future__ import annotations

import sys
import time

import click

__all__ = ["LazyProgress"]


class LazyProgress:
    """Callable ``(done, total)``; draws a bar on stderr once 1 s has passed, when
    stderr is a terminal."""

    def __init__(self, label: str, delay: float = 1.0, enabled: bool = True) -> None:
        # a bar only on a terminal: on a pipe or a log file click would print its
        # label as a stray line (mixed into --json output when stderr joins stdout)
        isatty = getattr(sys.stderr, "isatty", None)
        self.label, self.delay = label, delay
        self.enabled = bool(enabled and isatty is not None and isatty())
        self.t0 = time.perf_counter()
        self.bar = None
        self.shown = 0

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            if time.perf_counter() - self.t0 < self.delay or done >= total:
                return
            self.bar = click.progressbar(length=total, label=self.label, file=sys.stderr)
            self.bar.__enter__()
        self.bar.update(done - self.shown)
        self.shown = done

    def close(self) -> None:
        """Finish the bar if it was drawn."""
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None
