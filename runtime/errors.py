"""The one exception hierarchy of zmpguard, shared by every layer.

Every error a user can provoke (a malformed robot description, a bad scenario, a
stale build, a singular configuration) is a :class:`ZmpguardError`. Messages say
what was found and how to fix it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

__all__ = [
    "ZmpguardError",
    "DescriptionError",
    "ScenarioError",
    "BuildError",
    "CompilerNotFoundError",
    "LibraryError",
    "SimulationError",
    "AnalysisError",
    "ParameterError",
    "OutputError",
    "ExecutorError",
    "DistributionError",
    "PeerUnavailableError",
    "AnimationError",
    "EngineNotInstalledError",
    "ModelMismatchError",
]


def _rebuild(cls: type, args: tuple, kwargs: dict) -> Exception:
    """Unpickle an error with its data fields (see ``__reduce__`` below)."""
    return cls(*args, **kwargs)


class ZmpguardError(Exception):
    """Base class of every error raised by zmpguard on purpose."""


class DescriptionError(ZmpguardError, ValueError):
    """A robot description (YAML, URDF or dict) is malformed or not physical.

    ``field`` names the offending entry (e.g. ``links[2].mass``) when known.
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class ScenarioError(ZmpguardError, ValueError):
    """A scenario file is malformed or does not fit the robot."""

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class BuildError(ZmpguardError, RuntimeError):
    """Code generation or compilation failed."""


class CompilerNotFoundError(BuildError):
    """No working C compiler was found (``CC`` or ``cc``)."""


class LibraryError(ZmpguardError, RuntimeError):
    """A compiled build is missing, stale, corrupt or does not match its manifest.

    Attributes:
        path: the build folder (or file) concerned, when known.
        fix: how to repair it (also appended to the message as ``; fix: ...``).
    """

    def __init__(self, message: str, *, path: "str | os.PathLike[str] | None" = None,
                 fix: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.fix = fix
        self._message = message
        super().__init__(f"{message}; fix: {fix}" if fix else message)

    def __reduce__(self):  # keep the fields across processes (executors pickle errors)
        return (_rebuild, (type(self), (self._message,), {"path": self.path, "fix": self.fix}))


class SimulationError(ZmpguardError, RuntimeError):
    """A simulation could not proceed (non-finite state, bad inputs).

    Attributes:
        xp: for a run that became non-finite, the plant states so far
            ((3n, step + 1) array, rad, rad/s, N m), else None.
        log: the controller log so far ((n_log, step) array), else None.
        step: the step at which the state became non-finite, else None.
    """

    def __init__(self, message: str, *, xp: "np.ndarray | None" = None, log: "np.ndarray | None" = None,
                 step: int | None = None) -> None:
        self.xp = xp
        self.log = log
        self.step = step
        super().__init__(message)

    def __reduce__(self):  # keep the fields across processes (executors pickle errors)
        return (_rebuild, (type(self), self.args, {"xp": self.xp, "log": self.log, "step": self.step}))



class AnalysisError(ZmpguardError, RuntimeError):
    """A zero-dynamics or phase-plane analysis could not be carried out."""


class ParameterError(ZmpguardError, ValueError):
    """A controller parameter is out of range or has an unknown code.

    ``field`` names the parameter (e.g. ``law``, ``dt``).
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class OutputError(ZmpguardError, OSError):
    """An output file or folder cannot be written (read-only, not a folder, no space).

    Attributes:
        path: the file or folder concerned.
        fix: how to repair it (also appended to the message as ``; fix: ...``).
    """

    def __init__(self, message: str, *, path: "str | os.PathLike[str] | None" = None,
                 fix: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.fix = fix
        self._message = message
        super().__init__(f"{message}; fix: {fix}" if fix else message)

    def __str__(self) -> str:  # OSError would format (errno, strerror) otherwise
        return f"{self._message}; fix: {self.fix}" if self.fix else self._message

    def __reduce__(self):  # keep the fields across processes (executors pickle errors)
        return (_rebuild, (type(self), (self._message,), {"path": self.path, "fix": self.fix}))


class ExecutorError(ZmpguardError, ValueError):
    """An executor spec or pool cannot be used (unknown kind, Dask missing, scheduler unreachable).

    ``spec`` holds the spec as given.
    """

    def __init__(self, message: str, spec: str | None = None) -> None:
        self.spec = spec
        super().__init__(message)


class DistributionError(ZmpguardError, ValueError):
    """A Monte-Carlo push distribution (YAML or dict) is malformed.

    ``field`` names the offending entry (e.g. ``impulse.uniform``) when known.
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class PeerUnavailableError(ZmpguardError, RuntimeError):
    """The C++/Pinocchio benchmark peer cannot be built here: ``missing`` names
    what is absent (a C++ compiler, Pinocchio or Eigen headers) and ``fix`` how
    to provide it."""

    def __init__(self, missing: str, fix: str) -> None:
        self.missing = missing
        self.fix = fix
        super().__init__(f"C++/Pinocchio peer skipped: {missing}; {fix}")

    def __reduce__(self):  # keep the fields across processes (executors pickle errors)
        return (_rebuild, (type(self), (self.missing, self.fix), {}))


class AnimationError(ZmpguardError, RuntimeError):
    """An animation or report could not be written.

    Attributes:
        cause: what went wrong.
        fix: how to put it right (also appended to the message as ``; fix: ...``).
    """

    def __init__(self, cause: str, *, fix: str | None = None) -> None:
        self.cause, self.fix = cause, fix
        super().__init__(f"{cause}; fix: {fix}" if fix else cause)

    def __reduce__(self):  # keep the fields across processes (executors pickle errors)
        return (_rebuild, (type(self), (self.cause,), {"fix": self.fix}))


class EngineNotInstalledError(ZmpguardError, ImportError):
    """An optional simulator (``engine``, e.g. ``mujoco``) is not installed; ``install`` says how."""

    def __init__(self, engine: str, install: str) -> None:
        self.engine = engine
        self.install = install
        super().__init__(f"{engine} is not installed; install it with: {install}")

    def __reduce__(self):  # keep the fields across processes (executors pickle errors)
        return (_rebuild, (type(self), (self.engine, self.install), {}))


class ModelMismatchError(ZmpguardError, RuntimeError):
    """An external simulator's model differs from the build's (``quantity``): nothing is run.

    Fix: regenerate the build from the same description, or report the exporter bug.
    """

    def __init__(self, quantity: str, detail: str) -> None:
        self.quantity = quantity
        self.detail = detail
        super().__init__(f"{quantity}: {detail}; the simulator's model does not match the build, so nothing "
                         "was run (regenerate the build from the same description)")

    def __reduce__(self):  # keep the fields across processes (executors pickle errors)
        return (_rebuild, (type(self), (self.quantity, self.detail), {}))
