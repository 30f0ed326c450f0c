"""zmpguard.bench: benchmarks of the compiled controller (``zmpguard bench``).

Sections (``zmpguard bench --section NAME,...``; see :mod:`.registry`):

* ``step``: the closed-loop step from the C loop and the Python fast path;
* ``scenario``: the push scenario compiled, through ``runtime.simulate`` and
  from Python-driven loops;
* ``references``: NumPy, Python over Pinocchio and CasADi's interpreter;
* ``peer``: the same closed loop in C++ over Pinocchio (:mod:`.peer`);
* ``spread``: the quiet-phase targets over repeated runs;
* ``profile``, ``builds``, ``portrait``, ``chains``: instruction counts, cold
  builds and warm loads, the phase portrait, chains of 1..16 links;
* ``scaling`` (not run by default): chains and trees of 1..32 joints against
  the C++ peer, with fitted exponents.

Every implementation is checked against the compiled trajectory before its
time is reported; times are medians over repeats with min and max.
``zmpguard.codegen`` is imported lazily, by the parts that generate code.
"""

from zmpguard.bench.registry import SECTIONS, Section, UnknownSectionError, section
from zmpguard.bench.report import dump_json, format_table
from zmpguard.bench.robots import chain_description, tree_description
from zmpguard.bench.run import UnknownConfigKeyError, check_targets, config_for, parse_setting, run_bench

__all__ = ["run_bench", "config_for", "parse_setting", "check_targets", "format_table", "dump_json", "SECTIONS", "Section",
           "section", "chain_description", "tree_description", "UnknownSectionError", "UnknownConfigKeyError"]
