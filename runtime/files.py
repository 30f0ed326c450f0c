"""Atomic file writes and scratch folders, shared by every layer that publishes a file.

A reader (or a crash) never sees a half-written file: the content goes to a
temporary file in the same folder, is flushed to disk, and replaces the target
with ``os.replace``. Published files and folders get the permissions an
ordinary ``open``/``mkdir`` would give them (``0o666``/``0o777`` minus the
process umask), not the private ``0o600``/``0o700`` of :mod:`tempfile`.
"""

from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable, Mapping

__all__ = ["atomic_write", "atomic_write_text", "write_pngs", "current_umask", "make_temp_dir"]

_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process umask, read without changing it (``/proc/self/status`` on
    Linux; elsewhere set-and-restore under a lock)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def atomic_write(path: "str | os.PathLike[str]", write: Callable[[Any], None], binary: bool = False) -> None:
    """Publish ``path`` atomically: ``write(f)`` fills a temporary file (opened
    ``"wb"`` or ``"w"``) that then replaces ``path``; on any error the temporary
    file is removed and ``path`` is left as it was. The file ends with mode
    ``0o666 & ~umask``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8", "newline": ""})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: "str | os.PathLike[str]", text: str) -> None:
    """:func:`atomic_write` of a text."""
    atomic_write(path, lambda f: f.write(text))


def write_pngs(figures: Mapping[str, Any], out: Path, stem: str, dpi: int, tight: bool = False) -> dict[str, Path]:
    """Publish each matplotlib figure of ``figures`` (name -> figure) atomically as
    ``<out>/<stem>_<name>.png`` at ``dpi`` (``tight``: cropped to the drawing,
    ``bbox_inches="tight"``); returns name -> path, in the figures' order."""
    paths = {}
    extra = {"bbox_inches": "tight"} if tight else {}
    for name, fig in figures.items():
        path = out / f"{stem}_{name}.png"
        atomic_write(path, lambda f, fig=fig: fig.savefig(f, dpi=dpi, format="png", **extra), binary=True)
        paths[name] = path
    return paths


def make_temp_dir(prefix: str, dir: "str | os.PathLike[str] | None" = None) -> Path:  # noqa: A002
    """A new uniquely named folder (``tempfile.mkdtemp``) with mode
    ``0o777 & ~umask``, for a build that is renamed into place when complete."""
    path = Path(tempfile.mkdtemp(prefix=prefix, dir=dir))
    os.chmod(path, 0o777 & ~current_umask())
    return path
