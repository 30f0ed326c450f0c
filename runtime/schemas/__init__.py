"""JSON Schemas of zmpguard's input files, for editors and other tools.

* ``description.schema.json``: robot descriptions (``codegen/robots/*.yaml``);
* ``scenario.schema.json``: scenarios (``runtime/scenarios/*.yaml``);
* ``spatial_scenario.schema.json``: 3-D scenarios (``runtime/scenarios_spatial/*.yaml``).

They state the layout, the types and the ranges the loaders accept
(:mod:`zmpguard.codegen.description`, :mod:`zmpguard.runtime.scenario`; the
limits of :mod:`zmpguard.runtime.inputs`). The loaders remain the reference: they
also check what a schema cannot (the tree has one root and no cycle, names are
unique, postures lie within the robot's joint limits, M(q) is positive definite).
An editor that understands YAML schemas (e.g. the YAML language server) uses them
with a first line ``# yaml-language-server: $schema=<path to the file>``.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

__all__ = ["SCHEMAS", "load_schema", "schema_path"]

#: schema name -> file name
SCHEMAS = {"description": "description.schema.json", "scenario": "scenario.schema.json",
           "spatial_scenario": "spatial_scenario.schema.json"}


def schema_path(name: str) -> str:
    """The installed path of schema ``name`` (``description`` or ``scenario``)."""
    if name not in SCHEMAS:
        raise KeyError(f"no schema {name!r}; schemas: {', '.join(SCHEMAS)}")
    return str(resources.files("zmpguard.runtime.schemas") / SCHEMAS[name])


def load_schema(name: str) -> dict[str, Any]:
    """Schema ``name`` as a dict."""
    if name not in SCHEMAS:
        raise KeyError(f"no schema {name!r}; schemas: {', '.join(SCHEMAS)}")
    text = (resources.files("zmpguard.runtime.schemas") / SCHEMAS[name]).read_text(encoding="utf-8")
    return json.loads(text)
