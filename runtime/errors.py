"""The one exception hierarchy of zmpguard, shared by every layer.

Every error a user can provoke (a malformed robot description, a bad scenario, a
stale build, a singular configuration) is a :class:`ZmpguardError`. Messages say
what was found and how to fix it.
"""

from __future__ import annotations

__all__ = [
    "ZmpguardError",
    "DescriptionError",
    "ScenarioError",
    "BuildError",
    "CompilerNotFoundError",
    "LibraryError",
    "SimulationError",
    "AnalysisError",
    "EngineNotInstalledError",
    "ModelMismatchError",
]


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
    """A compiled build is missing, stale, corrupt or does not match its manifest."""


class SimulationError(ZmpguardError, RuntimeError):
    """A simulation could not proceed (non-finite state, bad inputs)."""


class AnalysisError(ZmpguardError, RuntimeError):
    """A zero-dynamics or phase-plane analysis could not be carried out."""


class EngineNotInstalledError(ZmpguardError, ImportError):
    """An optional simulator (``engine``, e.g. ``mujoco``) is not installed; ``install`` says how."""

    def __init__(self, engine: str, install: str) -> None:
        self.engine = engine
        self.install = install
        super().__init__(f"{engine} is not installed; install it with: {install}")


class ModelMismatchError(SimulationError):
    """An external simulator's model differs from the build's (``quantity``): nothing is run.

    Fix: regenerate the build from the same description, or report the exporter bug.
    """

    def __init__(self, quantity: str, detail: str) -> None:
        self.quantity = quantity
        self.detail = detail
        super().__init__(f"{quantity}: {detail}; the simulator's model does not match the build, so nothing "
                         "was run (regenerate the build from the same description)")
