"""Loading: find a compiled build by robot name or description, load it and call its functions.

Holds :mod:`~zmpguard.runtime.loading.library` (``load_build``, ``Build``, the ctypes fast path
and ``casadi.external``). May import the runtime's base (``errors``, ``params``, ``manifest``,
...) and, to find or generate a build, the description parser and the key
(``zmpguard.codegen.description``, ``zmpguard.codegen.key``; the code generator itself only
when a build has to be generated). No other stage.
"""
