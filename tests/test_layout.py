"""The runtime's layout by stage: the documented import paths resolve, the earlier module
paths are the very modules of the stage layout (one table, ``zmpguard.runtime.MOVED``), and
each stage imports only the base and the stages before it (an AST scan, no imports run)."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

import zmpguard.runtime as rt

ROOT = Path(__file__).resolve().parents[1]
RUNTIME = ROOT / "runtime"
#: the stages in import order: a module may import the base and the stages before its own
STAGES = ("loading", "setup", "running", "contact", "views", "studies")


def _resolve(dotted: str) -> object:
    """The object a dotted name documents: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def _documented() -> list[str]:
    """Every ``zmpguard.runtime.…`` dotted name the README and the documentation site mention."""
    text = "\n".join(p.read_text(encoding="utf-8") for p in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))])
    return sorted({m.rstrip(".") for m in re.findall(r"zmpguard\.runtime(?:\.[A-Za-z_][A-Za-z0-9_]*)+", text)})


def test_readme_names_paths():
    names = _documented()
    assert "zmpguard.runtime.simulate" in names and "zmpguard.runtime.controller.Controller" in names, names


@pytest.mark.parametrize("dotted", _documented())
def test_every_documented_path_resolves(dotted):
    assert _resolve(dotted) is not None


@pytest.mark.parametrize("old, new", sorted(rt.MOVED.items()))
def test_earlier_module_path_is_the_same_module(old, new):
    a = importlib.import_module(f"zmpguard.runtime.{old}")
    b = importlib.import_module(f"zmpguard.runtime.{new}")
    assert a is b
    assert a.__name__ == a.__spec__.name == f"zmpguard.runtime.{new}"  # the module keeps its own spec
    assert getattr(rt, old) is b


def test_documented_functions_under_both_paths():
    from zmpguard.runtime.controller import Controller
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.running.controller import Controller as C2
    from zmpguard.runtime.scenario import load_scenario, load_scenario_for
    from zmpguard.runtime.simulate import simulate

    assert Controller is C2 and Controller.__module__ == "zmpguard.runtime.running.controller"
    assert load_build is rt.load_build and load_scenario is rt.load_scenario
    assert callable(simulate) and callable(load_scenario_for)


def test_every_moved_module_exists_once():
    for old, new in rt.MOVED.items():
        stage, name = new.split(".")
        assert stage in STAGES and name == old
        assert (RUNTIME / stage / f"{name}.py").is_file()
        assert not (RUNTIME / f"{old}.py").exists(), f"runtime/{old}.py is back beside runtime/{new}.py"


def _imports(path: Path, prefix: str = "zmpguard.") -> list[tuple[int, str]]:
    """(line, module) of every import of a module starting with ``prefix`` in a file (top level
    and inside functions)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
            if node.module == "zmpguard.runtime":
                out += [(node.lineno, f"zmpguard.runtime.{a.name}") for a in node.names]
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
    return [(ln, m) for ln, m in out if m.startswith(prefix)]


def _stage(module: str) -> str | None:
    """The stage of a ``zmpguard.runtime`` module (None: the base, or not the runtime)."""
    parts = module.split(".")
    if parts[:2] != ["zmpguard", "runtime"] or len(parts) < 3:
        return None
    return parts[2] if parts[2] in STAGES else None


def test_stages_import_only_the_base_and_earlier_stages():
    bad = []
    for path in sorted(RUNTIME.rglob("*.py")):
        rel = path.relative_to(RUNTIME)
        own = rel.parts[0] if len(rel.parts) > 1 and rel.parts[0] in STAGES else None
        rank = -1 if own is None else STAGES.index(own)
        for line, mod in _imports(path):
            st = _stage(mod)
            if st is not None and STAGES.index(st) > rank:
                bad.append(f"runtime/{rel}:{line} ({own or 'base'}) imports {mod} ({st})")
    assert not bad, "\n".join(bad)


@pytest.mark.heavy
def test_package_code_imports_moved_modules_by_their_stage_path():
    """The old paths are for users; zmpguard's own code names the stage path."""
    bad = []
    for top in ("runtime", "cli", "bench", "codegen", "benchmarks", "zmpguard_top"):
        for path in sorted((ROOT / top).rglob("*.py")):
            for line, mod in _imports(path):
                parts = mod.split(".")
                if parts[:2] == ["zmpguard", "runtime"] and len(parts) == 3 and parts[2] in rt.MOVED:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod} (now zmpguard.runtime."
                               f"{rt.MOVED[parts[2]]})")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("stage", STAGES)
def test_each_stage_says_what_it_holds_and_may_import(stage):
    mod = importlib.import_module(f"zmpguard.runtime.{stage}")
    assert mod.__doc__ and "May import" in " ".join(mod.__doc__.split()), stage


def test_every_runtime_package_is_installed():
    """CI installs non-editable: a subpackage missing from pyproject's packages would vanish."""
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    pkgs = set(cfg["packages"])
    for init in RUNTIME.rglob("__init__.py"):
        rel = init.parent.relative_to(RUNTIME)
        name = ".".join(("zmpguard", "runtime", *rel.parts))
        assert name in pkgs, f"{name} is not in pyproject.toml's packages"
    for data in ("scenarios", "scenarios_spatial", "schemas"):
        assert f"zmpguard.runtime.{data}" in pkgs and f"zmpguard.runtime.{data}" in cfg["package-data"]


def test_test_modules_do_not_import_one_another():
    """Shared cases live in tests/helpers.py (and random_trees.py), never in a test module or conftest."""
    tests = ROOT / "tests"
    names = {p.stem for p in tests.glob("*.py")}
    bad = []
    for path in sorted(tests.glob("*.py")):
        for line, mod in _imports(path, prefix=""):
            top = mod.split(".")
            if top[0] == "tests" or (top[0] in names and (top[0].startswith("test_") or top[0] == "conftest")):
                bad.append(f"tests/{path.name}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


@pytest.mark.heavy
def test_no_private_name_is_imported_across_modules():
    """A name with a leading underscore is its module's own: no other module imports it (or
    reaches it as ``module._name``)."""
    bad = []
    for top in ("runtime", "cli", "bench", "codegen", "benchmarks", "zmpguard_top"):
        for path in sorted((ROOT / top).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            modules = set()
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("zmpguard"):
                    for a in node.names:
                        modules.add(a.asname or a.name)
                        if a.name.startswith("_") and not a.name.startswith("__"):
                            bad.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {a.name} from {node.module}")
                elif isinstance(node, ast.Import):
                    modules.update((a.asname or a.name.split(".")[0]) for a in node.names if a.name.startswith("zmpguard"))
            for node in ast.walk(tree):
                if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
                        and node.attr.startswith("_") and not node.attr.startswith("__")):
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} uses {node.value.id}.{node.attr}")
    assert not bad, "\n".join(bad)


#: the modules that may read the word "spatial" as a model kind: the one decision, and the
#: parsers of the YAML that carries it (a 3-D scenario's ``model: spatial``)
_KIND_READERS = {"runtime/kinds.py", "runtime/setup/scenario_spatial.py"}


def test_is_it_spatial_is_decided_in_one_place():
    """runtime/, cli/ and bench/ ask zmpguard.runtime.kinds.kind_of: no other module compares
    with "spatial", reads a ``spatial`` flag or a ``model`` entry."""
    bad = []
    for top in ("runtime", "cli", "bench"):
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel in _KIND_READERS:
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Compare) and any(
                        isinstance(c, ast.Constant) and c.value == "spatial" for c in [node.left, *node.comparators]):
                    bad.append(f"{rel}:{node.lineno} compares with 'spatial'")
                if isinstance(node, ast.Call) and node.args and isinstance(node.args[-1 if isinstance(
                        node.func, ast.Name) and node.func.id == "getattr" else 0], ast.Constant):
                    arg = node.args[1] if isinstance(node.func, ast.Name) and node.func.id == "getattr" and \
                        len(node.args) > 1 else node.args[0]
                    name = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", "")
                    if isinstance(arg, ast.Constant) and ((name == "getattr" and arg.value == "spatial")
                                                          or (name == "get" and arg.value == "model")):
                        bad.append(f"{rel}:{node.lineno} reads {arg.value!r} itself")
    assert not bad, "\n".join(bad)
