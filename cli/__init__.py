"""The ``zmpguard`` command line (click); each command is a thin call into the library."""

__all__: list[str] = []
