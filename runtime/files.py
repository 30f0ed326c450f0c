"""Atomic file writes and scratch folders, shared by every layer that publishes a file.

A reader (or a crash) never sees a half-written file: the content goes to a
temporary file in the same folder, is flushed to disk, and replaces the target
with ``os.replace``. Published files and folders get the permissions an
ordinary ``open``/``mkdir`` would give them (``0o666``/``0o777`` minus the
process umask), not the private ``0o600``/``0o700`` of :mod:`tempfile`.

A target is only ever a regular file or a new name (:func:`check_target`): a
symbolic link is never replaced (the link would silently become a file and the
file it names would keep its old content), nor is a device, FIFO or folder.
Every failure is an :class:`~zmpguard.runtime.errors.OutputError` that names the
target, never the temporary file.

:func:`publish_together` makes several outputs (a run's ``.npz``, ``.csv``,
summary, figures, report) appear all or none: inside it each write is staged and
the files are moved into place only when every one was written; a full disk
halfway publishes nothing and names the file that could not be written.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import stat
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

from zmpguard.runtime.errors import OutputError

__all__ = ["atomic_write", "atomic_write_text", "write_pngs", "current_umask", "make_temp_dir", "check_target",
           "check_new_target", "publish_together", "staged"]

_UMASK_LOCK = threading.Lock()

#: the staged writes of the innermost :func:`publish_together` (None: publish at once)
_BATCH: "contextvars.ContextVar[list[tuple[Path, Path]] | None]" = contextvars.ContextVar("zmpguard_batch",
                                                                                          default=None)


def _why(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "no space left on the device"
    if exc.errno == errno.EDQUOT:
        return "disk quota exceeded"
    return exc.strerror or str(exc)


def check_target(path: "str | os.PathLike[str]", option: str | None = None) -> Path:
    """``path`` as a place a file may be published: absent, or a regular file (not a
    symbolic link, device, FIFO, socket or folder), in a folder that exists. Else an
    :class:`OutputError` naming ``path`` (and ``option``, e.g. ``-o``)."""
    p = Path(path)
    where = f"{option} {p}" if option else str(p)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{where}: cannot write there ({_why(exc)})", path=p,
                          fix="choose another output path") from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise OutputError(f"{where} is a symbolic link (to {os.readlink(p)}); zmpguard never replaces a link",
                              path=p, fix="write to the file it names, or remove the link first")
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{where} is a folder, expected a file name", path=p, fix="give a file path")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{where} is not a regular file (a device, FIFO or socket); zmpguard replaces only "
                              "regular files", path=p, fix="choose another output path")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{where}: the folder {parent} does not exist", path=p,
                          fix=f"create {parent} first, or choose a path in an existing folder")
    return p


def check_new_target(path: "str | os.PathLike[str]", force: bool, option: str = "-o") -> Path:
    """:func:`check_target`, and refuse an existing file unless ``force`` (``--force``)."""
    p = check_target(path, option)
    if not force and os.path.lexists(p):
        raise OutputError(f"{option} {p} exists", path=p, fix="pass --force to overwrite it, or choose another name")
    return p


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
    ``0o666 & ~umask``. ``path`` must pass :func:`check_target`; inside
    :func:`publish_together` the file is staged and published with the others."""
    path = check_target(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OutputError(f"cannot write {path} ({_why(exc)})", path=path,
                          fix="check the folder's permissions and free space") from None
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8", "newline": ""})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        batch = _BATCH.get()
        if batch is not None:
            for i, (old_tmp, target) in enumerate(batch):  # written twice: the later content wins
                if target == path:
                    Path(old_tmp).unlink(missing_ok=True)
                    del batch[i]
                    break
            batch.append((Path(tmp), path))
            return
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OutputError(f"cannot write {path} ({_why(exc)}); it was left as it was", path=path,
                              fix="free space or choose another output folder") from None
        raise


@contextlib.contextmanager
def publish_together() -> Iterator[None]:
    """All of the files written inside (by :func:`atomic_write`) appear together, or none:
    each is staged next to its target and moved into place at the end, when every write
    succeeded; on an error the staged files are removed and the targets are left as they
    were. Nested uses join the outermost one. :func:`staged` finds a staged file's content."""
    if _BATCH.get() is not None:
        yield
        return
    batch: list[tuple[Path, Path]] = []
    token = _BATCH.set(batch)
    try:
        yield
    except BaseException:
        for tmp, _ in batch:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        _BATCH.reset(token)
    for k, (tmp, target) in enumerate(batch):
        try:
            check_target(target)
            os.replace(tmp, target)
        except OSError as exc:
            for t, _ in batch[k:]:
                t.unlink(missing_ok=True)
            done = ", ".join(str(t) for _, t in batch[:k]) or "none"
            raise OutputError(f"cannot publish {target} ({_why(exc)}); published before it: {done}", path=target,
                              fix="free space or choose another output folder") from None


def staged(path: "str | os.PathLike[str]") -> Path:
    """Where the content of ``path`` is now: its staged file inside :func:`publish_together`
    when it was written there, else ``path``."""
    p = Path(path)
    for tmp, target in _BATCH.get() or ():
        if target == p:
            return tmp
    return p


def atomic_write_text(path: "str | os.PathLike[str]", text: str) -> None:
    """:func:`atomic_write` of a text."""
    atomic_write(path, lambda f: f.write(text))


def write_pngs(figures: Mapping[str, Any], out: Path, stem: str, dpi: int, tight: bool = False) -> dict[str, Path]:
    """Publish each matplotlib figure of ``figures`` (name -> figure) atomically as
    ``<out>/<stem>_<name>.png`` at ``dpi`` (``tight``: cropped to the drawing,
    ``bbox_inches="tight"``), all of them or none (:func:`publish_together`); returns
    name -> path, in the figures' order."""
    paths = {}
    extra = {"bbox_inches": "tight"} if tight else {}
    with publish_together():  # every figure, or none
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
