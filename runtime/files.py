"""Atomic file writes, shared by every layer that publishes a file.

A reader (or a crash) never sees a half-written file: the content goes to a
temporary file in the same folder, is flushed to disk, and replaces the target
with ``os.replace``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Callable

__all__ = ["atomic_write", "atomic_write_text"]


def atomic_write(path: "str | os.PathLike[str]", write: Callable[[Any], None], binary: bool = False) -> None:
    """Publish ``path`` atomically: ``write(f)`` fills a temporary file (opened
    ``"wb"`` or ``"w"``) that then replaces ``path``; on any error the temporary
    file is removed and ``path`` is left as it was."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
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
