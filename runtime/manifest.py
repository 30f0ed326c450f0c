"""The build-folder contract shared by code generation and the runtime.

A published build is the folder ``<root>/<robot>-<key[:12]>`` holding
``manifest.json`` (written last), the shared library and ``casadi/*.casadi``.
This module owns everything both sides must agree on, and nothing symbolic:

* :data:`MANIFEST_FORMAT`, the version of the manifest / folder layout / C ABI;
* the names of the folders that are *not* builds (:data:`TEMP_PREFIX`,
  :data:`OLD_PREFIX`, :data:`LOCK_DIR`); they contain ``~``, which a robot name
  may never hold, so no robot (not even one called ``.tmp-x``) collides with them;
* :func:`build_dir_name`, :func:`default_build_root`, :func:`sha256_file`;
* :func:`read_manifest` and :func:`check_manifest` (every field the runtime uses:
  presence, type, size and consistency, so a stale, partial or foreign manifest
  is refused with a fix instead of failing later with a ``KeyError``);
* :func:`validate_build_dir` (the above plus the CasADi version, the folder name
  against the key, the serialized functions and the library's sha256, checked
  *before* the library is ever opened).

Imported by :mod:`zmpguard.codegen.build` (which writes builds) and by
:mod:`zmpguard.runtime.library` (which loads them); it imports neither.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any, Mapping

from zmpguard.runtime.errors import LibraryError

__all__ = [
    "MANIFEST_FORMAT",
    "TEMP_PREFIX",
    "OLD_PREFIX",
    "LOCK_DIR",
    "LEGACY_PREFIXES",
    "BUILD_DIR_RE",
    "build_dir_name",
    "is_scratch_name",
    "default_build_root",
    "sha256_file",
    "fix_hint",
    "read_manifest",
    "check_manifest",
    "validate_build_dir",
    "casadi_version",
]

#: version of the manifest / build directory layout / C driver ABI
MANIFEST_FORMAT = 1
#: prefix of the temporary directories of unfinished builds (never loaded).
#: ``~`` is not allowed in robot names, so no build folder starts like this.
TEMP_PREFIX = ".zmpguard~tmp-"
#: prefix of replaced builds moved aside before deletion (never loaded)
OLD_PREFIX = ".zmpguard~old-"
#: folder of the per-key lock files (one builder compiles a key at a time)
LOCK_DIR = ".zmpguard~locks"
#: the prefixes of earlier zmpguard versions; swept only when the name is not a
#: published build's (a robot may be called ``.tmp-x``)
LEGACY_PREFIXES = (".tmp-", ".old-")
#: a published build folder: robot name, '-', the first 12 hex digits of the key
BUILD_DIR_RE = re.compile(r"(?P<robot>.+)-(?P<key>[0-9a-f]{12})")

_SHA = re.compile(r"[0-9a-f]{64}")
_LIB = re.compile(r"lib[A-Za-z0-9_.\-]+\.(so|dylib|dll)")
_FUNC = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def build_dir_name(robot: str, key: str) -> str:
    """The folder name of the build of ``robot`` with build key ``key``."""
    return f"{robot}-{key[:12]}"


def is_scratch_name(name: str) -> bool:
    """True for a temporary or replaced build folder (never a published build)."""
    if name.startswith((TEMP_PREFIX, OLD_PREFIX)) or name == LOCK_DIR:
        return True
    return name.startswith(LEGACY_PREFIXES) and BUILD_DIR_RE.fullmatch(name) is None


def casadi_version() -> str:
    """The running CasADi version (the binary interface the build was made for)."""
    import casadi

    return str(casadi.__version__)


def default_build_root() -> Path:
    """Where builds live: ``$ZMPGUARD_BUILD_DIR``, else the ``generated/`` folder
    of a source checkout (editable install, next to ``pyproject.toml``), else
    ``$XDG_CACHE_HOME/zmpguard`` (default ``~/.cache/zmpguard``)."""
    env = os.environ.get("ZMPGUARD_BUILD_DIR")
    if env:
        return Path(env).expanduser()
    checkout = Path(__file__).resolve().parent.parent
    if (checkout / "generated").is_dir() and (checkout / "pyproject.toml").is_file():
        return checkout / "generated"
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache).expanduser() / "zmpguard"


def sha256_file(path: "str | os.PathLike[str]") -> str:
    """sha256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fix_hint(path: Path, manifest: Mapping[str, Any] | None = None) -> str:
    """How to repair a bad build folder (without the ``fix:`` label)."""
    robot = (manifest or {}).get("robot")
    if not isinstance(robot, str) or not robot:
        robot = "<robot or description.yaml>"
    return (f"delete {path} and run `zmpguard generate {robot}` "
            "(or call load_build(..., rebuild='auto') with the robot name or description)")


def _bad(path: Path, what: str, manifest: Mapping[str, Any] | None = None) -> LibraryError:
    return LibraryError(f"{path}: {what}", path=path, fix=fix_hint(path, manifest))


def read_manifest(path: "str | os.PathLike[str]") -> dict[str, Any]:
    """Read ``<path>/manifest.json``; raise :class:`LibraryError` if missing or not a JSON object."""
    p = Path(path)
    mf = p / "manifest.json"
    if not mf.is_file():
        raise LibraryError(f"{p} is not a zmpguard build: no manifest.json", path=p, fix=fix_hint(p))
    try:
        data = json.loads(mf.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LibraryError(f"{mf} is corrupt ({exc})", path=p, fix=fix_hint(p)) from None
    if not isinstance(data, dict):
        raise LibraryError(f"{mf} is corrupt (not a JSON object)", path=p, fix=fix_hint(p))
    return data


# ------------------------------------------------------------ the schema
def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _str_list(v: Any) -> bool:
    return isinstance(v, list) and all(isinstance(s, str) and s for s in v)


def _layout(v: Any) -> bool:
    return isinstance(v, list) and all(
        isinstance(e, list) and len(e) == 2 and isinstance(e[0], str) and _is_int(e[1]) and e[1] >= 1 for e in v)


def _io(v: Any) -> bool:
    if not isinstance(v, dict) or not isinstance(v.get("inputs"), list) or not isinstance(v.get("outputs"), list):
        return False
    return all(isinstance(a, dict) and _is_int(a.get("nnz")) and _is_int(a.get("rows")) and _is_int(a.get("cols"))
               for a in v["inputs"] + v["outputs"])


def check_manifest(path: "str | os.PathLike[str]", m: Mapping[str, Any]) -> None:
    """Check every manifest field the runtime reads: presence, type, size and
    consistency (e.g. ``joint_names`` has ``n`` entries, ``closed_loop`` takes
    (3n, 4n, n_param) and returns (3n, n_log), segments index ``point_names``).

    Unknown extra fields are accepted (later versions add fields without a
    format bump). Raises :class:`LibraryError` naming the field and the fix.
    """
    p = Path(path)
    fmt = m.get("format_version")
    if fmt != MANIFEST_FORMAT:
        raise _bad(p, f"manifest format version {fmt!r}, this zmpguard reads version {MANIFEST_FORMAT}", m)

    def need(field: str, ok: bool, want: str) -> None:
        if not ok:
            found = m.get(field, "<missing>")
            text = json.dumps(found)[:60] if not isinstance(found, str) or found != "<missing>" else found
            raise _bad(p, f"manifest field {field!r} must be {want}, found {text} "
                          "(a partial or foreign build)", m)

    need("robot", isinstance(m.get("robot"), str) and bool(m.get("robot")), "a non-empty string")
    need("key", m.get("key") is None or (isinstance(m.get("key"), str) and bool(_SHA.fullmatch(m["key"]))),
         "a sha256 hex string or null")
    need("n", _is_int(m.get("n")) and m["n"] >= 1, "an integer >= 1")
    n = int(m["n"])
    need("joint_names", _str_list(m.get("joint_names")) and len(m["joint_names"]) == n, f"a list of {n} names")
    need("point_names", _str_list(m.get("point_names")) and len(m["point_names"]) >= 1, "a list of names")
    need("support", isinstance(m.get("support"), list) and len(m["support"]) == 2
         and all(_is_num(x) for x in m["support"]) and m["support"][0] < m["support"][1],
         "[heel, toe] with heel < toe (m)")
    need("description", isinstance(m.get("description"), dict) and isinstance(m["description"].get("links"), list)
         and len(m["description"]["links"]) >= 1, "a description dict with its links")
    need("casadi_version", isinstance(m.get("casadi_version"), str), "a version string")
    lay = m.get("layouts")
    need("layouts", isinstance(lay, dict) and _layout(lay.get("param")) and _layout(lay.get("log")),
         "{param: [[name, size], ...], log: [[name, size], ...]}")
    n_param = sum(int(s) for _, s in lay["param"])  # type: ignore[index]
    n_log = sum(int(s) for _, s in lay["log"])  # type: ignore[index]
    funcs = m.get("functions")
    need("functions", isinstance(funcs, dict) and bool(funcs)
         and all(isinstance(k, str) and _FUNC.fullmatch(k) and _io(v) for k, v in funcs.items()),
         "a dict of function name -> {inputs, outputs}")
    cl = funcs.get("closed_loop")  # type: ignore[union-attr]
    need("functions", cl is not None, "a dict that lists closed_loop")
    sizes_in = [a["nnz"] for a in cl["inputs"]]
    sizes_out = [a["nnz"] for a in cl["outputs"]]
    need("functions", sizes_in == [3 * n, 4 * n, n_param] and sizes_out == [3 * n, n_log],
         f"closed_loop (xp, des, p) -> (xp_next, log) of sizes ({3 * n}, {4 * n}, {n_param}) -> "
         f"({3 * n}, {n_log}); found {sizes_in} -> {sizes_out}")
    interp = m.get("interpreted", {})
    need("interpreted", isinstance(interp, dict) and all(isinstance(k, str) and _FUNC.fullmatch(k) and _io(v)
                                                         for k, v in interp.items()),
         "a dict of function name -> {inputs, outputs}")
    hashes = m.get("casadi_sha256")
    need("casadi_sha256", isinstance(hashes, dict) and all(
        isinstance(hashes.get(k), str) and bool(_SHA.fullmatch(hashes[k])) for k in [*funcs, *interp]),  # type: ignore[list-item]
        "the sha256 of every casadi/<name>.casadi file (builds of an older zmpguard lack it: regenerate)")
    names = m.get("rollout_names", [])
    rolls = m.get("rollouts", {})
    need("rollout_names", _str_list(names) and all(r in funcs for r in names),  # type: ignore[operator]
         "a list of exported function names")
    need("rollouts", isinstance(rolls, dict) and all(
        isinstance(rolls.get(r), dict) and _is_int(rolls[r].get("nx")) and rolls[r]["nx"] >= 1
        and _is_int(rolls[r].get("np")) and rolls[r]["np"] >= 0 for r in names),
        "{name: {nx, np}} for every rollout name")
    n_pts = len(m["point_names"])
    segs = m.get("segments", [])
    need("segments", isinstance(segs, list) and all(
        isinstance(s, list) and len(s) == 2 and all(_is_int(i) and 0 <= i < n_pts for i in s) for s in segs),
        f"a list of [i, j] column pairs below {n_pts}")
    lib = m.get("library")
    need("library", lib is None or (isinstance(lib, str) and bool(_LIB.fullmatch(lib))),
         "null or a library file name inside the build folder")
    if lib is not None:
        need("library_sha256", isinstance(m.get("library_sha256"), str) and bool(_SHA.fullmatch(m["library_sha256"])),
             "the sha256 hex digest of the library")


def validate_build_dir(path: "str | os.PathLike[str]", require_library: bool = True) -> dict[str, Any]:
    """Check a build directory and return its manifest.

    Checks: not a temporary directory of an unfinished build; the manifest
    schema (:func:`check_manifest`); CasADi version equal to the running one;
    the folder name matches the key; the serialized functions exist; the library
    (required unless ``require_library`` is False) exists and its sha256 matches
    the manifest. Raises :class:`LibraryError` saying what is wrong and how to fix it.
    """
    p = Path(path)
    if is_scratch_name(p.name):
        raise LibraryError(
            f"{p} is the temporary directory of an unfinished or replaced build and is never loaded",
            path=p, fix="delete it and load the published build (or run `zmpguard generate`)")
    if not p.is_dir():
        raise LibraryError(f"no build directory {p}", path=p, fix="run `zmpguard generate <robot>`")
    m = read_manifest(p)
    check_manifest(p, m)
    ver = m["casadi_version"]
    if ver != casadi_version():
        raise _bad(p, f"built with CasADi {ver!r} but CasADi {casadi_version()} is running (stale build)", m)
    key, robot = m.get("key"), m["robot"]
    mt = BUILD_DIR_RE.fullmatch(p.name)
    if mt and isinstance(key, str) and mt.group("robot") == robot and mt.group("key") != key[:12]:
        raise _bad(p, f"manifest key {key[:12]} does not match the folder name", m)
    funcs = m["functions"]
    lib = m.get("library")
    if lib is None:
        if require_library:
            raise _bad(p, "interpreter-only build without a compiled library", m)
        for name in funcs:
            if not (p / "casadi" / f"{name}.casadi").is_file():
                raise _bad(p, f"serialized function casadi/{name}.casadi is missing", m)
    else:
        lp = p / lib
        if not lp.is_file():
            raise _bad(p, f"library {lib} is missing", m)
        digest = sha256_file(lp)
        if digest != m["library_sha256"]:
            raise _bad(p, f"library {lib} is corrupt or was modified (sha256 {digest[:12]}... differs "
                          f"from the manifest's {m['library_sha256'][:12]}...)", m)
    return m
