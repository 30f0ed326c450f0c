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
    "ControllerGaveUp",
    "AnalysisError",
    "ParameterError",
    "OutputError",
    "ExecutorError",
    "DistributionError",
    "PeerUnavailableError",
    "AnimationError",
    "EngineNotInstalledError",
    "ModelMismatchError",
    "KindError",
]


def _rebuild(cls: type, args: tuple, kwargs: dict) -> Exception:
    """Unpickle an error with its data fields (see ``_Fields.__reduce__``)."""
    return cls(*args, **kwargs)


class ZmpguardError(Exception):
    """Base class of every error raised by zmpguard on purpose."""


class _FieldError(ZmpguardError):
    """An error about one entry of an input: ``field`` names it, when known, and leads the message."""

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)


class _Fields(ZmpguardError):
    """An error that keeps its data fields across processes (executors pickle errors):
    it is rebuilt from the attributes named by ``_args`` (the constructor's positional
    arguments) and ``_kwargs`` (its keyword arguments)."""

    _args: tuple[str, ...] = ()
    _kwargs: tuple[str, ...] = ()

    def __reduce__(self):
        return (_rebuild, (type(self), tuple(getattr(self, a) for a in self._args),
                           {k: getattr(self, k) for k in self._kwargs}))


class _PathFixError(_Fields):
    """An error about a file or folder (``path``) with how to repair it (``fix``, also
    appended to the message as ``; fix: ...``)."""

    _args = ("_message",)
    _kwargs = ("path", "fix")

    def __init__(self, message: str, *, path: "str | os.PathLike[str] | None" = None,
                 fix: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.fix = fix
        self._message = message
        super().__init__(f"{message}; fix: {fix}" if fix else message)


class DescriptionError(_FieldError, ValueError):
    """A robot description (YAML, URDF or dict) is malformed or not physical.

    ``field`` names the offending entry (e.g. ``links[2].mass``) when known.
    """


class ScenarioError(_FieldError, ValueError):
    """A scenario file is malformed or does not fit the robot."""


class BuildError(ZmpguardError, RuntimeError):
    """Code generation or compilation failed."""


class CompilerNotFoundError(BuildError):
    """No working C compiler was found (``CC`` or ``cc``)."""


class LibraryError(_PathFixError, RuntimeError):
    """A compiled build is missing, stale, corrupt or does not match its manifest.

    Attributes:
        path: the build folder (or file) concerned, when known.
        fix: how to repair it (also appended to the message as ``; fix: ...``).
    """


class SimulationError(_Fields, RuntimeError):
    """A simulation could not proceed (non-finite state, bad inputs).

    Attributes:
        xp: for a run that became non-finite, the plant states so far
            ((3n, step + 1) array, rad, rad/s, N m), else None.
        log: the controller log so far ((n_log, step) array), else None.
        step: the step at which the state became non-finite, else None.
    """

    _args = ("_message",)
    _kwargs = ("xp", "log", "step")

    def __init__(self, message: str, *, xp: "np.ndarray | None" = None, log: "np.ndarray | None" = None,
                 step: int | None = None) -> None:
        self.xp = xp
        self.log = log
        self.step = step
        self._message = message
        super().__init__(message)


class ControllerGaveUp(SimulationError):
    """The controller refused a state in the middle of a run: its compiled call failed, or its command
    is not finite (a measured state beyond what its model can balance). Nothing was applied. A study
    running a physical plant ends that run there, as the run's failure; any other
    :class:`SimulationError` (a setup the controller was not built for, a bad argument) is the caller's
    to fix."""


class AnalysisError(ZmpguardError, RuntimeError):
    """A zero-dynamics or phase-plane analysis could not be carried out."""


class ParameterError(_FieldError, ValueError):
    """A controller parameter is out of range or has an unknown code.

    ``field`` names the parameter (e.g. ``law``, ``dt``).
    """


class OutputError(_PathFixError, OSError):
    """An output file or folder cannot be written (read-only, not a folder, no space).

    Attributes:
        path: the file or folder concerned.
        fix: how to repair it (also appended to the message as ``; fix: ...``).
    """

    def __str__(self) -> str:  # OSError would format (errno, strerror) otherwise
        return f"{self._message}; fix: {self.fix}" if self.fix else self._message


class ExecutorError(ZmpguardError, ValueError):
    """An executor spec or pool cannot be used (unknown kind, Dask missing, scheduler unreachable).

    ``spec`` holds the spec as given.
    """

    def __init__(self, message: str, spec: str | None = None) -> None:
        self.spec = spec
        super().__init__(message)


class DistributionError(_FieldError, ValueError):
    """A Monte-Carlo push distribution (YAML or dict) is malformed.

    ``field`` names the offending entry (e.g. ``impulse.uniform``) when known.
    """


class PeerUnavailableError(_Fields, RuntimeError):
    """The C++/Pinocchio benchmark peer cannot be built here: ``missing`` names
    what is absent (a C++ compiler, Pinocchio or Eigen headers) and ``fix`` how
    to provide it."""

    _args = ("missing", "fix")

    def __init__(self, missing: str, fix: str) -> None:
        self.missing = missing
        self.fix = fix
        super().__init__(f"C++/Pinocchio peer skipped: {missing}; {fix}")


class AnimationError(_Fields, RuntimeError):
    """An animation or report could not be written.

    Attributes:
        cause: what went wrong.
        fix: how to put it right (also appended to the message as ``; fix: ...``).
    """

    _args = ("cause",)
    _kwargs = ("fix",)

    def __init__(self, cause: str, *, fix: str | None = None) -> None:
        self.cause, self.fix = cause, fix
        super().__init__(f"{cause}; fix: {fix}" if fix else cause)


class EngineNotInstalledError(_Fields, ImportError):
    """An optional simulator (``engine``, e.g. ``mujoco``) is not installed; ``install`` says how."""

    _args = ("engine", "install")

    def __init__(self, engine: str, install: str) -> None:
        self.engine = engine
        self.install = install
        super().__init__(f"{engine} is not installed; install it with: {install}")


class ModelMismatchError(_Fields, RuntimeError):
    """An external simulator's model differs from the build's (``quantity``): nothing is run.

    Fix: regenerate the build from the same description, or report the exporter bug.
    """

    _args = ("quantity", "detail")

    def __init__(self, quantity: str, detail: str) -> None:
        self.quantity = quantity
        self.detail = detail
        super().__init__(f"{quantity}: {detail}; the simulator's model does not match the build, so nothing "
                         "was run (regenerate the build from the same description)")


class KindError(ScenarioError):
    """Something made for one model kind (planar or spatial) met the other: a 3-D scenario on a
    planar robot, a planar-only study or law on a 3-D robot. ``kind`` is the robot's kind,
    ``feature`` what was asked for; the message says what exists instead. A scenario error
    (the input does not fit the robot), so ``except ScenarioError`` sees it too."""

    def __init__(self, message: str, field: str | None = None, *, kind: str | None = None,
                 feature: str | None = None) -> None:
        self.kind = kind
        self.feature = feature
        super().__init__(message, field)

    def __reduce__(self):
        return (_rebuild, (type(self), (str(self)[len(self.field) + 2:] if self.field else str(self), self.field),
                           {"kind": self.kind, "feature": self.feature}))
