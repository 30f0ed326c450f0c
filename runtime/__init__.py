"""Load compiled zmpguard builds, simulate, analyse and plot (no code generation here)."""

from zmpguard.runtime.errors import *  # noqa: F401,F403
from zmpguard.runtime.errors import __all__ as _errors_all

__all__ = list(_errors_all)
