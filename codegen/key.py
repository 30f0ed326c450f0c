"""The build key: a sha256 over everything a compiled build depends on.

Kept apart from :mod:`zmpguard.codegen.build` so that finding a build by robot
name (:func:`zmpguard.runtime.library.load_build`) needs the description, the
options and the compiler identity but none of the symbolic stack (model,
controller, code generator). This module imports no CasADi symbolics; the
CasADi *version* enters the key through :func:`zmpguard.runtime.manifest.casadi_version`.

The key hashes: the manifest format, the description (its canonical dict), the
build options, the CasADi version, the compiler (resolved path and version), the
flags, the codegen sources (``codegen/*.py`` and ``templates/*``) and any extra
functions. Change any of them and the build folder name changes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shlex
import shutil
import subprocess
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, Sequence

from zmpguard.codegen.description import RobotDescription
from zmpguard.runtime.errors import BuildError, CompilerNotFoundError
from zmpguard.runtime.manifest import MANIFEST_FORMAT, casadi_version

__all__ = ["BuildOptions", "CompilerInfo", "build_key", "compiler_identity", "codegen_source_hash", "canonical_json"]


def canonical_json(obj: Any) -> str:
    """Canonical JSON (sorted keys, no spaces, no NaN) of what enters a hash."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class BuildOptions:
    """Options that change the compiled library (all enter the build key).

    Attributes:
        opt_level: ``-O<n>`` optimisation level (0-3).
        native: add ``-march=native`` (faster, not portable to other CPUs).
        extra_flags: further compiler flags, appended verbatim.
        cse: apply ``casadi.cse`` to every SX function before generating C.
        jobs: parallel compiler processes.
        actuators: ``motor`` (the motor model, eq. (2): relative degree 1) or ``rigid``
            (torques are the input: relative degree 0, :mod:`zmpguard.codegen.control_rigid`).
            A separate controller, so a separate key: caches of the two modes never mix.
        backup: the swing foot of the stepping backup (:mod:`zmpguard.codegen.step_control`): a link
            name, or ``"auto"`` for the default of :func:`~zmpguard.codegen.double_support.resolve_swing_foot`;
            None (the default): no backup functions, and the build is exactly the one-foot build.
    """

    opt_level: int = 2
    native: bool = False
    extra_flags: tuple[str, ...] = ()
    cse: bool = True
    jobs: int = 2
    actuators: str = "motor"
    backup: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.opt_level, int) or not 0 <= self.opt_level <= 3:
            raise BuildError(f"opt_level must be 0, 1, 2 or 3, found {self.opt_level!r}")
        object.__setattr__(self, "extra_flags", tuple(str(f) for f in self.extra_flags))
        if self.jobs < 1:
            raise BuildError(f"jobs must be >= 1, found {self.jobs}")
        if self.actuators not in ("motor", "rigid"):
            raise BuildError(f"actuators must be 'motor' or 'rigid', found {self.actuators!r}")
        if self.backup is not None and (not isinstance(self.backup, str) or not self.backup):
            raise BuildError(f"backup must be a link name or 'auto', found {self.backup!r}")
        if self.backup is not None and self.actuators != "motor":
            raise BuildError("the stepping backup is built for the motor model only; use actuators='motor'")

    def flags(self, opt_level: int | None = None, extra_flags: Sequence[str] | None = None) -> list[str]:
        """Compiler flags for one translation unit (without ``-c``/``-o``)."""
        lvl = self.opt_level if opt_level is None else opt_level
        out = [f"-O{lvl}", "-fPIC", "-std=c99", "-D_POSIX_C_SOURCE=200809L"]
        if self.native:
            out.append("-march=native")
        out += list(self.extra_flags if extra_flags is None else extra_flags)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (``jobs`` excluded: it does not change the result)."""
        d = dataclasses.asdict(self)
        d.pop("jobs")
        d["extra_flags"] = list(self.extra_flags)
        if self.actuators == "motor":  # the default: motor builds keep the options (and keys) they had
            d.pop("actuators")
        if self.backup is None:  # no backup: the options (and keys) of the one-foot build
            d.pop("backup")
        return d


@dataclass(frozen=True)
class CompilerInfo:
    """A resolved C compiler: ``command`` (argument list), ``path`` (resolved
    executable) and ``version`` (first line of ``--version``)."""

    command: tuple[str, ...]
    path: str
    version: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"command": list(self.command), "path": self.path, "version": self.version}


@lru_cache(maxsize=1)
def codegen_source_hash() -> str:
    """sha256 over the zmpguard codegen sources (``*.py`` and ``templates/*``),
    so any change of the code generator invalidates existing builds."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    files = sorted(list(root.glob("*.py")) + list((root / "templates").glob("*")))
    for f in files:
        if f.is_file():
            h.update(f.relative_to(root).as_posix().encode())
            h.update(b"\0")
            h.update(f.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def _compiler_command(cc: str | None) -> tuple[tuple[str, ...], str]:
    if cc is not None:
        return tuple(shlex.split(cc)), "the cc argument"
    env = os.environ.get("CC")
    if env:
        return tuple(shlex.split(env)), "the CC environment variable"
    return ("cc",), "the default"


@lru_cache(maxsize=16)
def _identity(command: tuple[str, ...], origin: str) -> CompilerInfo:
    hint = (
        "install a C compiler (e.g. `apt-get install gcc`) or point CC at one "
        "(CC=/usr/bin/gcc); without one zmpguard.runtime.load_build falls back to the "
        "much slower CasADi interpreter"
    )
    if not command:
        raise CompilerNotFoundError(f"empty C compiler command from {origin}; {hint}")
    exe = shutil.which(command[0])
    if exe is None:
        raise CompilerNotFoundError(f"C compiler {command[0]!r} (from {origin}) not found; {hint}")
    try:
        proc = subprocess.run(
            [exe, *command[1:], "--version"], capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CompilerNotFoundError(
            f"C compiler {exe} (from {origin}) could not be run: {exc}; {hint}"
        ) from None
    if proc.returncode != 0:
        raise CompilerNotFoundError(
            f"C compiler {exe} (from {origin}) failed `--version` with status {proc.returncode}: "
            f"{(proc.stderr or proc.stdout).strip()[-500:]}; {hint}"
        )
    first = (proc.stdout or proc.stderr).strip().splitlines()
    return CompilerInfo(
        command=(exe, *command[1:]), path=os.path.realpath(exe), version=first[0] if first else "unknown"
    )


def compiler_identity(cc: str | None = None) -> CompilerInfo:
    """Resolve the C compiler (``cc`` argument, else ``$CC``, else ``cc``).

    Raises :class:`CompilerNotFoundError` when it is missing or does not run.
    """
    return _identity(*_compiler_command(cc))


def _extra_hash(extra_functions: Mapping[str, Any] | None, extra_rollouts: Sequence[str]) -> str:
    h = hashlib.sha256()
    for name in sorted(extra_functions or {}):
        h.update(name.encode() + b"\0")
        h.update(extra_functions[name].serialize().encode())  # type: ignore[index]
    h.update(canonical_json(list(extra_rollouts)).encode())
    return h.hexdigest()


def build_key(
    description: RobotDescription,
    options: BuildOptions = BuildOptions(),
    compiler: CompilerInfo | None = None,
    *,
    extra_functions: Mapping[str, Any] | None = None,
    extra_rollouts: Sequence[str] = (),
) -> str:
    """The build key (sha256 hex) of a description built with ``options`` by
    ``compiler`` (None: an interpreter-only build without a library)."""
    payload = {
        "format": MANIFEST_FORMAT,
        "description": description.to_dict(),
        "options": options.to_dict(),
        "casadi": casadi_version(),
        "compiler": None if compiler is None else {"path": compiler.path, "version": compiler.version},
        "flags": options.flags() if compiler is not None else None,
        "codegen": codegen_source_hash(),
        "extra": _extra_hash(extra_functions, extra_rollouts)
        if (extra_functions or extra_rollouts) else None,
    }
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()
