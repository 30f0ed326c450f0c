"""Code generation, compilation and publication of a zmpguard build.

Three separate steps (as in acados):

* :func:`generate` builds the symbolic model, writes C with
  ``casadi.CodeGenerator`` (CSE applied; one ``src/f_<name>.c`` per large
  function, small ones packed into ``src/f_group<k>.c``; ``src/zmpg_functions.h``
  includes all headers), a serialized ``casadi/<name>.casadi`` per function (the interpreter
  fallback), the hand-written C driver (``src/zmpg_driver.c``, from
  ``templates/``), the standalone controller (``standalone/``) and
  ``manifest.json``;
* :func:`compile` compiles the sources with the system C compiler (``CC`` or
  ``cc``) in parallel and links one shared library;
* :func:`build` does both into a temporary directory and publishes it
  atomically as ``<root>/<robot>-<key[:12]>``, reusing a valid build of the same
  key. The key hashes everything the library depends on (description, options,
  CasADi version, compiler identity, flags, the codegen sources).

Layout of a build directory::

    manifest.json              written last (atomic)
    libzmpguard_<robot>.so     the compiled library (absent for interpreter-only builds)
    src/                       f_<name>.c/.h, f_group<k>.c/.h, zmpg_functions.h, zmpg_driver.c/.h
    casadi/<name>.casadi       serialized functions (interpreter fallback)
    standalone/                controller.h, controller.c, zmpg_controller_gen.c/.h,
                               main.c, example.json
"""

from __future__ import annotations

import bisect
import contextlib
import datetime
import heapq
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import threading
import time
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

import casadi as ca
import numpy as np

from zmpguard.codegen.description import RobotDescription, load_description
from zmpguard.codegen.functions import build_functions, layouts, rollout_names
from zmpguard.codegen.key import BuildOptions, CompilerInfo, build_key, codegen_source_hash, compiler_identity
from zmpguard.codegen.model import build_model
from zmpguard.runtime.errors import BuildError, CompilerNotFoundError, LibraryError
from zmpguard.runtime.files import atomic_write_text, make_temp_dir
from zmpguard.runtime.manifest import (
    LOCK_DIR,
    MANIFEST_FORMAT,
    OLD_PREFIX,
    TEMP_PREFIX,
    build_dir_name,
    default_build_root,
    is_scratch_name,
    sha256_file,
    validate_build_dir,
)
from zmpguard.runtime.params import (ESTIMATOR_MAX_DELAY, ControllerParams, estimator_param_layout,
                                     estimator_state_layout, layout_size, manifest_codes)

__all__ = [
    "MANIFEST_FORMAT",
    "BuildOptions",
    "CompilerInfo",
    "GeneratedSources",
    "BuildResult",
    "generate",
    "compile",
    "build",
    "build_key",
    "compiler_identity",
    "codegen_source_hash",
    "drawing_segments",
    "split_unit",
    "static_helpers",
    "UnitCompiler",
    "default_build_root",
    "sweep_temp_dirs",
    "key_lock",
]

log = logging.getLogger(__name__)

_TEMPLATES = "templates"
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: functions the C driver needs
_REQUIRED = ("closed_loop", "controller")
#: CasADi instructions above which a function gets its own C file
_GROUP_LIMIT = 2000
#: lines of generated C above which a leaf function is moved to a unit of its own
_SPLIT_LINES = 1500
#: one generated function: its comment line, then the definition CasADi writes for it
_C_FUNC = re.compile(
    r"^/\* (?P<name>\w+):\(.*\*/\n"
    r"static (?P<proto>int (?P<sym>casadi_f\d+)\(const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem\)) \{\n", re.M)
_C_CALL = re.compile(r"\bcasadi_f\d+\(")
_C_PREFIX = re.compile(r"#define CASADI_PREFIX\(ID\) (\w+) ## ID")
_C_EXTERN_C_END = "\n#ifdef __cplusplus\n} /* extern \"C\" */\n#endif\n"
#: the definition of a helper CasADi writes with external linkage (casadi_sq, casadi_fmax, casadi_copy, ...)
_C_HELPER = re.compile(r"^(?=(?:casadi_real|casadi_int|void|int) casadi_(?!f\d+\()\w+\([^;\n]*\{)", re.M)


# ---------------------------------------------------------------- data types
@dataclass
class GeneratedSources:
    """Output of :func:`generate`.

    Attributes:
        path: build directory.
        robot: robot name.
        c_files: C files that make up the library.
        instructions: per-function CasADi instruction counts (after CSE).
        manifest: the manifest dict as written (updated by :func:`compile`).
        options: the build options.
        generate_s: wall time of generation, s.
    """

    path: Path
    robot: str
    c_files: list[Path]
    instructions: dict[str, int]
    manifest: dict[str, Any]
    options: BuildOptions
    generate_s: float


@dataclass
class BuildResult:
    """Output of :func:`build`.

    Attributes:
        path: published build directory.
        key: full build key (sha256 hex).
        reused: True when an existing valid build was used and nothing compiled.
        generate_s, compile_s: wall times, s (0 when reused).
        instructions: per-function CasADi instruction counts.
        robot: robot name.
        library: path of the shared library (None for an interpreter-only build).
        manifest: the manifest dict.
    """

    path: Path
    key: str
    reused: bool
    generate_s: float
    compile_s: float
    instructions: dict[str, int]
    robot: str
    library: Path | None
    manifest: dict[str, Any] = field(repr=False, default_factory=dict)


# ------------------------------------------------------------------ helpers
def _write_manifest(path: Path, manifest: Mapping[str, Any]) -> None:
    atomic_write_text(path / "manifest.json", json.dumps(manifest, indent=1, sort_keys=False) + "\n")


def _template(name: str) -> str:
    return (resources.files("zmpguard.codegen") / _TEMPLATES / name).read_text(encoding="utf-8")


def _render(text: str, values: Mapping[str, Any]) -> str:
    for k, v in values.items():
        text = text.replace(f"@{k}@", str(v))
    left = re.findall(r"@[A-Z_]+@", text)
    if left:
        raise BuildError(f"template placeholders left unfilled: {sorted(set(left))}")
    return text


def _c_double(x: float) -> str:
    return repr(float(x)) if np.isfinite(x) else "0.0"


def drawing_segments(description: RobotDescription, point_names: Sequence[str]) -> list[list[int]]:
    """Stick-figure segments as pairs of column indices into ``points(q)``.

    For each link: from its frame origin (its joint origin column; for the root
    the heel and toe points, or its first two named points) to each child joint
    origin and to each of its own named points; the root also gets heel-toe.
    """
    col = {name: i for i, name in enumerate(point_names)}
    children: dict[str, list] = {lk.name: [] for lk in description.links}
    for lk in description.links:
        if lk.parent is not None:
            children[lk.parent].append(lk)
    segs: list[list[int]] = []
    seen: set[tuple[int, int]] = set()

    def add(a: int, b: int) -> None:
        if a != b and (a, b) not in seen and (b, a) not in seen:
            seen.add((a, b))
            segs.append([a, b])

    for lk in description.links:
        child_cols = [col[f"joint:{c.joint.name}"] for c in children[lk.name]]
        own = [col[p] for p in lk.points]
        if lk.joint is None:
            names = list(lk.points)
            anchors = [col[p] for p in ("heel", "toe") if p in lk.points] or [col[p] for p in names[:2]]
            if len(anchors) >= 2:
                add(anchors[0], anchors[1])
            for a in anchors:
                for t in child_cols + [c for c in own if c not in anchors]:
                    add(a, t)
        else:
            o = col[f"joint:{lk.joint.name}"]
            for t in child_cols + own:
                add(o, t)
    return segs


def _prepare(name: str, f: ca.Function, cse: bool) -> ca.Function:
    """The function renamed to ``name``; SX functions rebuilt with CSE."""
    if f.is_a("SXFunction"):
        x = f.sx_in()
        out = f.call(x)
        if cse and out:
            out = ca.cse(out)
        return ca.Function(name, x, out, f.name_in(), f.name_out())
    return f if f.name() == name else _rename(name, f)


def _rename(name: str, f: ca.Function) -> ca.Function:
    x = f.mx_in()
    return ca.Function(name, x, f.call(x), f.name_in(), f.name_out())


def _io_info(f: ca.Function) -> dict[str, Any]:
    def one(sp: ca.Sparsity, nm: str) -> dict[str, Any]:
        return {"name": nm, "nnz": int(sp.nnz()), "rows": int(sp.size1()), "cols": int(sp.size2()),
                "dense": bool(sp.is_dense())}

    return {
        "inputs": [one(f.sparsity_in(i), f.name_in(i)) for i in range(f.n_in())],
        "outputs": [one(f.sparsity_out(i), f.name_out(i)) for i in range(f.n_out())],
    }


def _check_dense_vector(f: ca.Function, io: str, i: int, size: int | None, what: str) -> int:
    sp = f.sparsity_in(i) if io == "in" else f.sparsity_out(i)
    if not (sp.is_dense() and sp.size2() == 1) or (size is not None and sp.nnz() != size):
        raise BuildError(
            f"{what}: {io}put {i} of {f.name()} must be a dense column of size "
            f"{size if size is not None else 'n'}, found {sp.size1()}x{sp.size2()} nnz {sp.nnz()}"
        )
    return int(sp.nnz())


def _example_inputs(n: int, desc: RobotDescription, param_layout: list[tuple[str, int]]) -> dict[str, list[float]]:
    """A deterministic plant state, desired sample and parameters for main.c."""
    i = np.arange(n, dtype=float)
    q = 0.05 * (i + 1) * (-1.0) ** i
    qd = 0.1 * np.cos(i)
    tau = 0.5 * np.sin(i + 1)
    des = np.concatenate([np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)])
    if getattr(desc, "spatial", False):  # the support polygon's edges follow the planar entries
        from zmpguard.runtime.spatial import pack_spatial_params

        cp = ControllerParams.with_omega(n, 10.0, y_l=-1.0, y_u=1.0, law="nearest", dt=0.001)
        p = pack_spatial_params(cp, desc.support, layout=param_layout)
        return {"xp": list(np.concatenate([q, qd, tau])), "des": list(des), "p": [float(x) for x in p]}
    p = ControllerParams.with_omega(n, 10.0, y_l=desc.support[0], y_u=desc.support[1], law="nearest",
                                    dt=0.001).pack(param_layout)
    return {"xp": list(np.concatenate([q, qd, tau])), "des": list(des), "p": [float(x) for x in p]}


def static_helpers(path: Path, entries: Mapping[str, tuple[int, int]] | None = None) -> int:
    """Give the helper functions of a generated C file internal linkage; returns how many.
    ``entries`` (exported name -> number of inputs and the largest input's size) lets the
    exported SX entry points read null inputs as zeros once per call (:func:`_direct_inputs`).

    CasADi defines its helpers (``casadi_sq``, ``casadi_fmax``, ``casadi_copy``, ...) with
    external linkage. In a shared library compiled with ``-fPIC`` such a function may be
    interposed at load time, so the compiler does not inline it and every square, every
    ``fmax`` and every copy of the generated code is a call (about a tenth of the
    closed-loop step). Each unit has its own prefixed copy of the helpers, so ``static``
    changes no symbol another unit uses; the arithmetic is the same, only inlined."""
    text = path.read_text(encoding="utf-8")
    new, k = _C_HELPER.subn("static ", text)
    new = _direct_inputs(_block_copies(new), entries)
    if new != text:
        atomic_write_text(path, new)
    return k


#: CasADi's element-by-element copy and clear loops, as it writes them
_C_COPY_LOOP = "      for (i=0; i<n; ++i) *y++ = *x++;\n"
_C_CLEAR_LOOP = "    for (i=0; i<n; ++i) *x++ = 0;\n"
#: entries between which a copy or clear goes by memmove / memset (see _block_copies)
_BLOCK_MIN, _BLOCK_MAX = 4, 256


def _block_copies(text: str) -> str:
    """``casadi_copy`` and ``casadi_clear`` of a generated C file by ``memmove`` and ``memset``
    for a block of middle size.

    The MX glue copies every function output from the work vector (and a switch's skip branch
    its inputs): CasADi's loop moves one double per iteration (five instructions per entry at
    ``-O2``; the compiler cannot vectorise it, the two pointers may overlap), ``memmove`` moves
    them in vector blocks. Below ``_BLOCK_MIN`` entries the call costs more than the loop; from
    ``_BLOCK_MAX`` on, the C library switches to string instructions (``rep movsb``), which
    callgrind counts byte by byte, so the loop stays there (the instruction counts are the
    bench's figure under load). The bits are the same: ``memmove`` copies them, overlapping or
    not, and ``memset`` to 0 writes +0.0, what ``*x++ = 0`` writes. A file without CasADi's
    loops is returned as it is."""
    if _C_COPY_LOOP not in text and _C_CLEAR_LOOP not in text:
        return text
    block = f"n > {_BLOCK_MIN} && n < {_BLOCK_MAX}"
    text = text.replace(_C_COPY_LOOP, f"      if ({block}) memmove(y, x, (size_t) n * sizeof(*y));\n"
                                      f"      else{_C_COPY_LOOP[5:]}")
    text = text.replace(_C_CLEAR_LOOP, f"    if ({block}) memset(x, 0, (size_t) n * sizeof(*x));\n"
                                       f"    else{_C_CLEAR_LOOP[3:]}")
    return text.replace("#include <math.h>\n", "#include <math.h>\n#include <string.h>\n", 1)


#: one element of an input as CasADi's SX code reads it: a null input reads as zeros
_C_INPUT_READ = re.compile(r"\barg\[(\d+)\]\? (arg\[\1\]\[\d+\]) : 0\b")
#: the opening line of a generated function's definition (static or not)
_C_DEF = re.compile(r"^(?:static )?int (casadi_f\d+)\(const casadi_real\*\* arg, casadi_real\*\* res, "
                    r"casadi_int\* iw, casadi_real\* w, int mem\) \{\n", re.M)
#: a call of a generated function: its argument array, the caller's own (``arg``, ``arg+k``) or a new one
_C_CALL_ARGS = re.compile(r"\b(casadi_f\d+)\((arg1|arg|arg\+\d+), ")
#: a null input passed in a new argument array
_C_NULL_ARG = re.compile(r"\barg1\[\d+\]=0;")
#: an exported entry point as CasADi writes it: its generated function called with the caller's arrays
_C_ENTRY = re.compile(r"^CASADI_SYMBOL_EXPORT int (\w+)\(const casadi_real\*\* arg, casadi_real\*\* res, "
                      r"casadi_int\* iw, casadi_real\* w, int mem\)\{\n  return (casadi_f\d+)\(arg, res, iw, w, mem\);\n\}\n",
                      re.M)
#: any call of a generated function
_C_ANY_CALL = re.compile(r"\bcasadi_f\d+\(")


def _entry_zeros(text: str, entries: Mapping[str, tuple[int, int]], defs: Mapping[str, tuple[int, int]]) -> str:
    """The exported entry points named in ``entries`` whose generated function calls no other
    (an SX function) made to pass it an argument array with every null input replaced by a
    pointer to zeros: the function then reads its inputs without a test per element, and a null
    input still reads as zeros. ``entries``: name -> (inputs, the largest input's size)."""

    def wrap(m: re.Match[str]) -> str:
        name, callee = m.group(1), m.group(2)
        if name not in entries or callee not in defs or _C_ANY_CALL.search(text, *defs[callee]):
            return m.group(0)
        n_in, size = entries[name]
        if n_in < 1:
            return m.group(0)
        return (m.group(0).split("{\n", 1)[0] + "{\n"
                f"  /* a null input reads as zeros: substituted here once, not tested per element */\n"
                f"  static const casadi_real zeros[{max(size, 1)}];\n"
                f"  const casadi_real* a[{n_in}];\n"
                f"  int i;\n"
                f"  for (i=0; i<{n_in}; ++i) a[i] = arg[i] ? arg[i] : zeros;\n"
                f"  return {callee}(a, res, iw, w, mem);\n}}\n")

    return _C_ENTRY.sub(wrap, text)


def _direct_inputs(text: str, entries: Mapping[str, tuple[int, int]] | None = None) -> str:
    """Input elements of generated SX functions read without the null test where no
    caller can pass a null input.

    CasADi's SX code reads every input element as ``arg[i]? arg[i][k] : 0`` (a null input
    reads as zeros): a test and a branch per read, and so many small blocks that the
    compiler no longer pairs ``sin``/``cos`` into ``sincos`` or schedules across them (the
    reads are 3 % of the planar closed-loop step). A function called only from the file's
    own MX code gets pointers to work vectors (non-null) unless the call sets an argument to
    ``0``; a function called with its caller's own argument array (a switch's branches) is
    as safe as the caller. The others (an exported entry point, whose caller may pass null,
    and any function some call gives a null argument, or that such a function passes its
    array on to) keep the tests, except an exported SX function named in ``entries`` (name ->
    inputs, the largest input's size): its entry point substitutes zeros for a null input once
    (:func:`_entry_zeros`). The arithmetic is the same, so are the bits. Returns the
    text with the tests removed where that holds (the text itself when nothing changes)."""
    if not _C_INPUT_READ.search(text):
        return text
    defs = {}
    for m in _C_DEF.finditer(text):
        end = text.find("\n}\n", m.end())
        if end < 0:
            return text
        defs[m.group(1)] = (m.end(), end)
    if entries:
        text = _entry_zeros(text, entries, defs)
        defs = {m.group(1): (m.end(), text.find("\n}\n", m.end())) for m in _C_DEF.finditer(text)}
    spans = sorted((a, b, sym) for sym, (a, b) in defs.items())
    starts = [a for a, _, _ in spans]

    def caller(pos: int) -> str | None:
        k = bisect.bisect_right(starts, pos) - 1
        return spans[k][2] if k >= 0 and pos < spans[k][1] else None

    nullable: set[str] = set()
    passes: dict[str, set[str]] = {}  # caller -> the functions it passes its own array to
    for c in _C_CALL_ARGS.finditer(text):
        callee, how, who = c.group(1), c.group(2), caller(c.start())
        if who is None:
            nullable.add(callee)  # an exported entry point: its caller may pass null
        elif how == "arg1":
            a, b = defs[who]
            if _C_NULL_ARG.search(text, a, b):
                nullable.add(callee)
        else:
            passes.setdefault(who, set()).add(callee)
    todo = list(nullable)
    while todo:
        for callee in passes.get(todo.pop(), ()):
            if callee not in nullable:
                nullable.add(callee)
                todo.append(callee)
    out, k0 = [], 0
    for a, b, sym in spans:
        if sym in nullable:
            continue
        out += [text[k0:a], _C_INPUT_READ.sub(r"\2", text[a:b])]
        k0 = b
    out.append(text[k0:])
    return "".join(out)


def split_unit(path: Path, min_lines: int = _SPLIT_LINES) -> list[Path]:
    """Move the large leaf functions of a generated C file into files of their own.

    An MX function (the controller, the closed loop) brings every function it calls
    into its translation unit as a static function, so one unit would hold the rows,
    the QP iteration and the plant step, and compile alone on one core. Here each
    leaf function (one that calls no other generated function) longer than
    ``min_lines`` lines moves to ``<stem>_<k>.c``: the same preamble (prefix macros,
    helpers, constants, all static), then the definition made external; the original
    file keeps a prototype in its place. A file whose one large function has little
    beside it stays whole. Symbols keep CasADi's per-file prefix, so
    nothing else changes. Returns the new files (empty if nothing moved; a file
    whose layout is not recognised is left whole)."""
    text = path.read_text(encoding="utf-8")
    found = list(_C_FUNC.finditer(text))
    if not found or not text.endswith(_C_EXTERN_C_END):
        return []
    preamble = text[:found[0].start()]
    prefix = _C_PREFIX.search(preamble)
    if prefix is None:
        return []
    moved: list[tuple[int, int, str, str]] = []
    for m in found:
        end = text.find("\n}\n", m.end())
        if end < 0:
            return []
        end += 3
        body = text[m.end():end]
        if body.count("\n") < min_lines or _C_CALL.search(body):
            continue
        moved.append((m.start(), end, m.group("proto"), text[m.start():end].replace("static " + m.group("proto"),
                                                                                     m.group("proto"), 1)))
    rest = text.count("\n") - sum(text.count("\n", a, b) for a, b, _, _ in moved)
    if not moved or (len(moved) == 1 and rest < min_lines):
        return []  # one large function with little beside it: nothing would compile in parallel
    out: list[Path] = []
    rest, k0 = [], 0
    for k, (a, b, proto, definition) in enumerate(moved):
        unit = path.with_name(f"{path.stem}_{k}.c")
        # the unit's own symbols get a prefix of their own; the moved function keeps its name
        own = re.sub(rf"\b{prefix.group(1)}", f"{prefix.group(1)}{k}_", preamble)
        sym = _C_FUNC.match(definition.replace(proto, "static " + proto, 1)).group("sym")  # type: ignore[union-attr]
        atomic_write_text(unit, own + f"/* moved from {path.name} to compile in parallel */\n"
                          f"#undef {sym}\n#define {sym} {prefix.group(1)}{sym[len('casadi_'):]}\n"
                          + definition + _C_EXTERN_C_END)
        out.append(unit)
        rest += [text[k0:a], proto + ";\n"]
        k0 = b
    rest.append(text[k0:])
    atomic_write_text(path, "".join(rest))
    return out


def _sx_work(f: ca.Function) -> int:
    """The SX instructions ``f`` runs: its own for an SX function, those of the SX functions it
    calls for an MX one (each once): the size of the C its unit will hold, the compile order's key."""
    if f.is_a("SXFunction"):
        return int(f.n_instructions())
    return sum(int(g.n_instructions()) for g in f.find_functions() if g.is_a("SXFunction"))


def _offsets(layout: list[tuple[str, int]], prefix: str) -> str:
    lines, k = [], 0
    for name, size in layout:
        macro = re.sub(r"[^A-Za-z0-9]", "_", name).upper()
        lines.append(f"#define {prefix}{macro} {k} /* {name}: {size} */")
        k += size
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------- generate
def generate(
    description: "RobotDescription | str | os.PathLike[str] | Mapping[str, Any]",
    out_dir: "str | os.PathLike[str] | None" = None,
    options: BuildOptions = BuildOptions(),
    *,
    extra_functions: Mapping[str, ca.Function] | None = None,
    extra_rollouts: Sequence[str] = (),
    key: str | None = None,
    on_unit: Callable[[Path], None] | None = None,
) -> GeneratedSources:
    """Generate all sources of a build into ``out_dir`` (a new temporary
    directory when None) and write ``manifest.json`` (without library fields;
    :func:`compile` adds them).

    ``extra_functions`` adds functions to the registry (tests, experiments);
    ``extra_rollouts`` names further ``(x, p) -> x_next`` step functions (of the
    registry or the extras) that get a batched ``zmpg_rollout_<name>`` loop.
    ``on_unit`` is called with each C file as soon as it is final (a
    :class:`UnitCompiler`'s ``submit``: the units compile while the rest is
    generated); the units are generated in the order of their SX work, largest
    first (:func:`_sx_work`), so that the longest compiles start first.
    """
    t0 = time.perf_counter()
    desc = load_description(description)
    out = Path(out_dir) if out_dir is not None else make_temp_dir("zmpguard-")
    src, cas, sta = out / "src", out / "casadi", out / "standalone"
    for d in (out, src, cas, sta):
        d.mkdir(parents=True, exist_ok=True)

    model = build_model(desc)
    exported, interpreted_funcs = build_functions(model, options.actuators, options.backup)
    funcs: dict[str, ca.Function] = dict(exported)
    for name, f in (extra_functions or {}).items():
        if name in funcs:
            raise BuildError(f"extra function {name!r} clashes with an exported function; rename it")
        funcs[name] = f
    # registry rollouts apply where the robot exports them (e.g. n == 1 only)
    rollouts = list(dict.fromkeys([r for r in rollout_names() if r in funcs] + list(extra_rollouts)))
    for name in funcs:
        if not _IDENT.match(name) or name.startswith("zmpg_"):
            raise BuildError(
                f"function name {name!r} is not usable in C: use letters, digits and '_', "
                "not starting with a digit or 'zmpg_'"
            )
    for name in _REQUIRED:
        if name not in funcs:
            raise BuildError(f"the registry exports no {name!r} function; the C driver needs it")
    lay = layouts(model, options.backup)
    n = model.n
    nxp, ndes = 3 * n, 4 * n
    npar = sum(k for _, k in lay["param"])
    nlog = sum(k for _, k in lay["log"])
    cl = funcs["closed_loop"]
    if cl.n_in() != 3 or cl.n_out() != 2:
        raise BuildError("closed_loop must map (xp, des, p) -> (xp_next, log)")
    for i, size in enumerate((nxp, ndes, npar)):
        _check_dense_vector(cl, "in", i, size, "closed_loop")
    _check_dense_vector(cl, "out", 0, nxp, "closed_loop")
    _check_dense_vector(cl, "out", 1, nlog, "closed_loop")
    ro_dims: dict[str, tuple[int, int]] = {}
    for name in rollouts:
        if name not in funcs:
            raise BuildError(f"rollout {name!r} names no exported function; known: {', '.join(funcs)}")
        f = funcs[name]
        if f.n_in() != 2 or f.n_out() != 1:
            raise BuildError(f"rollout {name!r} must be a step function (x, p) -> x_next, "
                             f"found {f.n_in()} inputs and {f.n_out()} outputs")
        nx = _check_dense_vector(f, "in", 0, None, f"rollout {name}")
        npr = _check_dense_vector(f, "in", 1, None, f"rollout {name}")
        _check_dense_vector(f, "out", 0, nx, f"rollout {name}")
        ro_dims[name] = (nx, npr)

    instructions: dict[str, int] = {}
    info: dict[str, Any] = {}
    prepared: dict[str, ca.Function] = {}
    casadi_sha: dict[str, str] = {}  # every file the runtime may load is hashed in the manifest
    for name, f in funcs.items():
        g = _prepare(name, f, options.cse)
        prepared[name] = g
        try:
            instructions[name] = int(g.n_instructions())
        except RuntimeError:
            instructions[name] = 0
        g.save(str(cas / f"{name}.casadi"))
        casadi_sha[name] = sha256_file(cas / f"{name}.casadi")
        info[name] = _io_info(g)
    interpreted: dict[str, Any] = {}
    for name, f in interpreted_funcs.items():
        if name in funcs:
            raise BuildError(f"interpreted function {name!r} clashes with an exported function; rename it")
        f.save(str(cas / f"{name}.casadi"))
        casadi_sha[name] = sha256_file(cas / f"{name}.casadi")
        interpreted[name] = _io_info(f)
    # One translation unit per large function, small ones packed together (fewer
    # compiler start-ups); units compile in parallel, largest first.
    groups: list[list[str]] = []
    small: list[str] = []
    for name in sorted(prepared, key=lambda k: -instructions[k]):
        if instructions[name] >= _GROUP_LIMIT:
            groups.append([name])
        else:
            small.append(name)
    cur: list[str] = []
    for name in small:
        if cur and sum(instructions[k] for k in cur) + instructions[name] > _GROUP_LIMIT:
            groups.append(cur)
            cur = []
        cur.append(name)
    if cur:
        groups.append(cur)
    c_files: list[Path] = []
    units = [f"f_{members[0]}" if len(members) == 1 else f"f_group{k}" for k, members in enumerate(groups)]
    headers = [f'#include "{unit}.h"' for unit in units]
    work = {name: _sx_work(f) for name, f in prepared.items()}
    for k in sorted(range(len(groups)), key=lambda k: -sum(work[m] for m in groups[k])):
        unit, members = units[k], groups[k]
        cg = ca.CodeGenerator(f"{unit}.c", {"with_header": True})
        for name in members:
            cg.add(prepared[name])
        cg.generate(str(src) + os.sep)
        static_helpers(src / f"{unit}.c", {nm: (prepared[nm].n_in(), max((prepared[nm].nnz_in(i) for i in
                                                                       range(prepared[nm].n_in())), default=0))
                                           for nm in members})
        parts = split_unit(src / f"{unit}.c")
        for c in [src / f"{unit}.c", *parts]:
            c_files.append(c)
            if on_unit is not None:
                on_unit(c)
    atomic_write_text(src / "zmpg_functions.h", "/* all CasADi-generated functions of this build */\n"
                  "#ifndef ZMPG_FUNCTIONS_H\n#define ZMPG_FUNCTIONS_H\n" + "\n".join(headers) + "\n#endif\n")

    # the C driver
    ro_c = "\n".join(
        _render(_template("rollout.c.in"), {"NAME": nm, "NX": nx, "NPR": npr}) for nm, (nx, npr) in ro_dims.items()
    )
    ro_h = "\n".join(
        _render(_template("rollout.h.in"), {"NAME": nm, "NX": nx, "NPR": npr}) for nm, (nx, npr) in ro_dims.items()
    )
    common = {"ROBOT": desc.name, "FORMAT": MANIFEST_FORMAT, "N": n, "NXP": nxp, "NDES": ndes,
              "NP": npar, "NLOG": nlog}
    atomic_write_text(src / "zmpg_driver.h", _render(_template("driver.h.in"), {**common, "ROLLOUT_PROTOTYPES": ro_h}))
    atomic_write_text(src / "zmpg_driver.c", _render(_template("driver.c.in"), {
        **common,
        "N_ROLLOUTS": len(ro_dims),
        "ROLLOUTS": ro_c,
    }))
    c_files.append(src / "zmpg_driver.c")
    if on_unit is not None:
        on_unit(src / "zmpg_driver.c")

    # the standalone controller (plain C, no CasADi)
    ctrl = prepared["controller"]
    x = ctrl.sx_in() if ctrl.is_a("SXFunction") else ctrl.mx_in()
    standalone = ca.Function("zmpg_controller_eval", x, ctrl.call(x), ctrl.name_in(), ctrl.name_out())
    cg = ca.CodeGenerator("zmpg_controller_gen.c", {"with_header": True})
    cg.add(standalone)
    # gravity torques at rest, for zmpg_ctrl_reset (inverse dynamics with q' = q'' = 0)
    qs = ca.SX.sym("q", n)
    zero = ca.SX.zeros(n)
    cg.add(ca.Function("zmpg_gravity_eval", [qs], [funcs["inverse_dynamics"](qs, zero, zero)], ["q"], ["tau"]))
    # the disturbance estimator and the plant step its delay prediction takes (motor-model planar builds;
    # a spatial build's estimator runs in the library, not yet in the standalone C)
    has_est = "estimator" in prepared and not getattr(desc, "spatial", False)
    if has_est:
        for nm, f in (("zmpg_estimator_eval", prepared["estimator"]), ("zmpg_plant_eval", prepared["plant_step"])):
            xi = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
            cg.add(ca.Function(nm, xi, f.call(xi), f.name_in(), f.name_out()))
    cg.generate(str(sta) + os.sep)
    example = _example_inputs(n, desc, lay["param"])
    est_values = {"EST": "1" if has_est else "0", "EST_NEP": 1, "EST_NS": 1, "EST_OFFSETS": ""}
    if has_est:
        e_lay, s_lay = estimator_param_layout(n), estimator_state_layout(n)
        est_values.update(EST_NEP=layout_size(e_lay), EST_NS=layout_size(s_lay),
                          EST_OFFSETS=_offsets(e_lay, "ZMPG_EP_") + _offsets(s_lay, "ZMPG_ES_"))
    values = {**common, "KEY": (key or "unpublished")[:12], "JOINTS": ", ".join(desc.joint_names),
              "PARAM_OFFSETS": _offsets(lay["param"], "ZMPG_P_"), "LOG_OFFSETS": _offsets(lay["log"], "ZMPG_LOG_"),
              "MOTOR_K": ", ".join(_c_double(k) for k in desc.motor_K),
              "RIGID": "1" if options.actuators == "rigid" else "0", "MAX_DELAY": ESTIMATOR_MAX_DELAY,
              "SUPPORT": ", ".join(_c_double(x) for x in ([min(v[0] for v in desc.support), max(v[0] for v in desc.support)]
                                                         if getattr(desc, "spatial", False) else desc.support)),
              **est_values}
    atomic_write_text(sta / "controller.h", _render(_template("controller.h.in"), values))
    atomic_write_text(sta / "controller.c", _render(_template("controller.c.in"), values))
    atomic_write_text(sta / "main.c", _render(_template("main.c.in"), {
        **values,
        "XP": ", ".join(map(_c_double, example["xp"])),
        "DES": ", ".join(map(_c_double, example["des"])),
        "P": ", ".join(map(_c_double, example["p"])),
    }))
    atomic_write_text(sta / "example.json", json.dumps(example, indent=1) + "\n")

    generate_s = time.perf_counter() - t0
    manifest: dict[str, Any] = {
        "format_version": MANIFEST_FORMAT,
        "robot": desc.name,
        "key": key,
        "description": desc.to_dict(),
        "n": n,
        "joint_names": list(desc.joint_names),
        "point_names": list(model.point_names),
        # a spatial robot: the polygon's x-extent here, its vertices in support_polygon
        "support": ([min(v[0] for v in desc.support), max(v[0] for v in desc.support)]
                    if getattr(desc, "spatial", False) else [desc.support[0], desc.support[1]]),
        **({"model": "spatial", "support_polygon": [list(v) for v in desc.support]}
           if getattr(desc, "spatial", False) else {}),
        "layouts": {k: [[nm, int(sz)] for nm, sz in v] for k, v in lay.items()},
        "codes": manifest_codes(),
        "actuators": options.actuators,
        **({"swing_foot": _swing_foot(desc, options.backup)} if options.backup is not None else {}),
        "functions": info,
        "interpreted": interpreted,
        "casadi_sha256": casadi_sha,
        "instructions": instructions,
        "rollouts": {nm: {"nx": nx, "np": npr} for nm, (nx, npr) in ro_dims.items()},
        "rollout_names": list(ro_dims),
        "segments": drawing_segments(desc, model.point_names),
        "casadi_version": ca.__version__,
        "codegen_sha256": codegen_source_hash(),
        "options": options.to_dict(),
        "compiler": None,
        "flags": None,
        "library": None,
        "library_sha256": None,
        "generate_s": generate_s,
        "compile_s": None,
        "built_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    _write_manifest(out, manifest)
    log.info("generated %s sources for %s in %.2f s", len(c_files), desc.name, generate_s)
    return GeneratedSources(out, desc.name, c_files, instructions, manifest, options, generate_s)


def _swing_foot(desc: RobotDescription, backup: str) -> dict[str, Any]:
    """The manifest's record of the backup's swing foot (link, sole points, dependent joints)."""
    from zmpguard.codegen.double_support import resolve_swing_foot

    return resolve_swing_foot(desc, None if backup == "auto" else backup).to_dict()


# ------------------------------------------------------------------ compile
def _run_cc(argv: list[str], what: str) -> None:
    try:
        proc = subprocess.run(argv, capture_output=True, text=True)
    except OSError as exc:
        raise CompilerNotFoundError(f"could not run the C compiler {argv[0]}: {exc}") from None
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip()[-3000:]
        raise BuildError(
            f"{what} failed (status {proc.returncode}): {shlex.join(argv)}\n{tail}\n"
            "fix: check the compiler and flags (CC, --opt-level, extra flags); the generated "
            "sources are kept in the temporary directory only until the next build sweeps it"
        )


class UnitCompiler:
    """Compiles the translation units of one build directory in parallel (``options.jobs``
    compiler processes): :func:`build` hands its ``submit`` to :func:`generate` (``on_unit``), so
    units compile while the others are generated, and :func:`compile` submits what is left and
    links. Of the units waiting, the largest (in bytes of C) starts first whenever a process is
    free: the longest compiles do not end up last on one core. A context manager: on an error
    the units not yet started are dropped."""

    def __init__(self, path: Path, options: BuildOptions, cc: str | None = None, opt_level: int | None = None,
                 extra_flags: Sequence[str] = ()) -> None:
        self.info = compiler_identity(cc)
        self.flags = options.flags(opt_level=opt_level, extra_flags=list(options.extra_flags) + list(extra_flags))
        self.src, self.obj = path / "src", path / "obj"
        self.obj.mkdir(parents=True, exist_ok=True)
        self._pool = ThreadPoolExecutor(max_workers=max(1, options.jobs))
        self._jobs: dict[Path, Future[Path]] = {}
        self._waiting: list[tuple[int, int, Path]] = []  # a heap of (-bytes, order, file)
        self._lock = threading.Lock()

    def _one(self, c: Path) -> Path:
        o = self.obj / (c.stem + ".o")
        _run_cc(list(self.info.command) + self.flags + ["-I", str(self.src), "-c", str(c), "-o", str(o)],
                f"compiling {c.name}")
        return o

    def _largest(self) -> None:
        with self._lock:
            _, _, c = heapq.heappop(self._waiting)
        fut = self._jobs[c]
        if not fut.set_running_or_notify_cancel():
            return
        try:
            fut.set_result(self._one(c))
        except BaseException as exc:  # the caller's result() raises it
            fut.set_exception(exc)

    def submit(self, c: Path) -> None:
        """Queue the C file ``c`` (once; it must be final)."""
        if c in self._jobs:
            return
        with self._lock:
            self._jobs[c] = Future()
            heapq.heappush(self._waiting, (-c.stat().st_size, len(self._jobs), c))
        self._pool.submit(self._largest)

    def objects(self, c_files: Sequence[Path]) -> list[Path]:
        """The object files of ``c_files`` (in that order), the ones not submitted yet submitted
        now; waits for every compile."""
        for c in c_files:
            self.submit(c)
        return [self._jobs[c].result() for c in c_files]

    def close(self) -> None:
        for fut in self._jobs.values():
            fut.cancel()  # the ones not started
        self._pool.shutdown(wait=True)

    def __enter__(self) -> "UnitCompiler":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def compile(  # noqa: A001 - the acados-style step name
    sources: GeneratedSources,
    cc: str | None = None,
    opt_level: int | None = None,
    extra_flags: Sequence[str] = (),
    units: UnitCompiler | None = None,
) -> Path:
    """Compile generated sources into ``<path>/libzmpguard_<robot>.so``.

    The compiler is ``cc``, else ``$CC``, else ``cc``; flags ``-O<n> -fPIC`` (plus
    ``-march=native`` only with ``BuildOptions(native=True)``, plus the options'
    and ``extra_flags``), linked ``-shared`` with ``-lm -lpthread``. Translation
    units compile in parallel (``options.jobs``), the largest waiting first; ``units`` (a
    :class:`UnitCompiler` of the same flags) may have started some already.
    Updates the manifest (compiler, flags, library name and sha256) atomically, last.

    Raises :class:`CompilerNotFoundError` (no compiler) or :class:`BuildError`
    (with the compiler's stderr tail).
    """
    t0 = time.perf_counter()
    own = units is None
    uc = UnitCompiler(sources.path, sources.options, cc, opt_level, extra_flags) if units is None else units
    try:
        objs = uc.objects(sources.c_files)
    finally:
        if own:
            uc.close()
    info, flags, obj, base = uc.info, uc.flags, uc.obj, list(uc.info.command)
    lib_name = f"libzmpguard_{sources.robot}.so"
    lib_tmp = sources.path / f".{lib_name}.tmp"
    _run_cc(base + flags + ["-shared", "-o", str(lib_tmp)] + [str(o) for o in objs] + ["-lm", "-lpthread"],
            f"linking {lib_name}")
    lib = sources.path / lib_name
    os.replace(lib_tmp, lib)
    shutil.rmtree(obj, ignore_errors=True)
    compile_s = time.perf_counter() - t0
    m = sources.manifest
    m.update({
        "compiler": info.to_dict(),
        "flags": flags,
        "library": lib_name,
        "library_sha256": sha256_file(lib),
        "compile_s": compile_s,
        "built_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    })
    _write_manifest(sources.path, m)
    log.info("compiled %s in %.2f s", lib, compile_s)
    return lib


# -------------------------------------------------------------------- build
def sweep_temp_dirs(root: "str | os.PathLike[str]", max_age_s: float = 3600.0) -> list[Path]:
    """Remove temporary build directories (:data:`TEMP_PREFIX`, :data:`OLD_PREFIX`,
    and those of earlier versions) in ``root`` older than ``max_age_s`` seconds
    (left by killed builds). Returns the removed ones. A published build is never
    removed, whatever its robot is called."""
    removed = []
    now = time.time()
    try:
        entries = list(Path(root).iterdir())
    except OSError:
        return removed
    for p in entries:
        if p.name != LOCK_DIR and is_scratch_name(p.name) and p.is_dir():
            try:
                if now - p.stat().st_mtime > max_age_s:
                    shutil.rmtree(p, ignore_errors=True)
                    removed.append(p)
            except OSError:
                pass
    return removed


def _valid(path: Path, require_library: bool) -> dict[str, Any] | None:
    try:
        return validate_build_dir(path, require_library=require_library)
    except LibraryError as exc:
        log.debug("build %s not usable: %s", path, exc)
        return None


def _unwritable(root: Path, exc: OSError) -> BuildError:
    return BuildError(
        f"cannot write builds to {root} ({exc.strerror or exc}); fix: point ZMPGUARD_BUILD_DIR (or --build-dir) "
        "at a writable folder")


@contextlib.contextmanager
def key_lock(root: Path, name: str, say: Callable[[str], None] | None = None) -> Iterator[None]:
    """Hold the exclusive lock of build ``name`` in ``root`` (``fcntl.flock`` on
    ``<root>/.zmpguard~locks/<name>.lock``): concurrent builders of one key
    compile once, the others wait and then reuse the published build. The kernel
    releases the lock when its holder exits, also when killed. Without
    ``fcntl`` (Windows) this is a no-op and the atomic publish alone arbitrates."""
    if fcntl is None:  # pragma: no cover - not POSIX
        yield
        return
    lock_dir = root / LOCK_DIR
    nofollow = getattr(os, "O_NOFOLLOW", 0)
    try:
        lock_dir.mkdir(exist_ok=True)
        # never through a link: a planted symlink (the folder or the file) would make the
        # builder create or truncate a file at its target
        dfd = os.open(lock_dir, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | nofollow)
    except OSError as exc:
        if lock_dir.is_symlink():
            raise BuildError(f"the lock folder {lock_dir} is a symbolic link; fix: remove it (zmpguard "
                             "opens its locks only inside the build root)") from None
        raise _unwritable(root, exc) from None
    try:
        fd = os.open(f"{name}.lock", os.O_RDWR | os.O_CREAT | nofollow | getattr(os, "O_CLOEXEC", 0), 0o666,
                     dir_fd=dfd)
    except OSError as exc:
        if os.path.islink(lock_dir / f"{name}.lock"):
            raise BuildError(f"the lock file {lock_dir / f'{name}.lock'} is a symbolic link; fix: remove it "
                             "(zmpguard never opens a lock through a link)") from None
        raise _unwritable(root, exc) from None
    finally:
        os.close(dfd)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            msg = f"another process is building {name}; waiting for it"
            log.info("%s", msg)
            if say is not None:
                say(msg)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _publish(tmp: Path, final: Path, force: bool, require_library: bool) -> tuple[Path, bool]:
    """Move ``tmp`` to ``final``. Returns (path, ours). If another process
    published a valid build of the same key first, ``tmp`` is discarded."""
    for _attempt in range(5):
        try:
            os.rename(tmp, final)
            return final, True
        except OSError:
            if not final.exists() and not final.is_symlink():
                raise
        theirs = _valid(final, require_library)
        if theirs is not None and not force:
            shutil.rmtree(tmp, ignore_errors=True)
            log.info("another process published %s first; using it", final)
            return final, False
        # a broken (or, with force, an old) build is in the way: move it aside
        trash = final.with_name(f"{OLD_PREFIX}{final.name}-{uuid.uuid4().hex[:8]}")
        try:
            os.rename(final, trash)
        except OSError:
            continue  # someone else moved or replaced it; retry
        if trash.is_symlink():  # a link moved aside: remove the link, never its target
            trash.unlink(missing_ok=True)
        else:
            shutil.rmtree(trash, ignore_errors=True)
        force = False
    raise BuildError(f"could not publish {tmp} as {final} (concurrent replacements); retry the build")


def _reused(final: Path, key: str, robot: str, m: dict[str, Any]) -> BuildResult:
    lib = final / m["library"] if m.get("library") else None
    return BuildResult(final, key, True, 0.0, 0.0, dict(m.get("instructions", {})), robot, lib, m)


def build(
    description: "RobotDescription | str | os.PathLike[str] | Mapping[str, Any]",
    build_root: "str | os.PathLike[str] | None" = None,
    options: BuildOptions = BuildOptions(),
    force: bool = False,
    progress: Callable[[str], None] | None = None,
    *,
    cc: str | None = None,
    interpreter_only: bool = False,
    extra_functions: Mapping[str, ca.Function] | None = None,
    extra_rollouts: Sequence[str] = (),
) -> BuildResult:
    """Generate, compile and publish a build, reusing a valid one of the same key.

    Root: ``build_root``, else ``$ZMPGUARD_BUILD_DIR``, else the checkout's
    ``generated/`` folder, else the user cache dir (:func:`default_build_root`).
    The build directory is ``<root>/<robot>-<key[:12]>``; it is produced in a
    temporary directory inside the root and renamed into place after the
    manifest is written, so killed builds never leave a directory that loads.
    Concurrent builders of one key take turns (:func:`key_lock`): the first
    compiles, the others find its build valid and reuse it. ``interpreter_only``
    skips compilation (no library; the runtime evaluates the ``.casadi`` files).
    ``progress`` receives short stage messages. A valid build in a read-only
    root is reused; building there raises :class:`BuildError` naming the folder.
    """
    say = progress or (lambda msg: None)
    desc = load_description(description)
    root = Path(build_root) if build_root is not None else default_build_root()
    compiler = None if interpreter_only else compiler_identity(cc)
    key = build_key(desc, options, compiler, extra_functions=extra_functions, extra_rollouts=extra_rollouts)
    final = root / build_dir_name(desc.name, key)
    require_library = not interpreter_only
    if not force and final.exists():
        m = _valid(final, require_library)
        if m is not None:
            say(f"reusing {final}")
            return _reused(final, key, desc.name, m)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _unwritable(root, exc) from None
    with key_lock(root, final.name, say):
        if final.is_symlink() and (force or _valid(final, require_library) is None):
            raise BuildError(f"the build path {final} is a symbolic link (to {os.readlink(final)}) that "
                             f"{'would be replaced' if force else 'holds no valid build'}; fix: remove the link, "
                             "or point --build-dir (ZMPGUARD_BUILD_DIR) at the folder it names")
        if final.exists():
            m = _valid(final, require_library)
            if m is not None and not force:
                say(f"reusing {final} (built by another process)")
                return _reused(final, key, desc.name, m)
            if m is None:
                log.warning("build %s is stale or corrupt; rebuilding it", final)
        sweep_temp_dirs(root)
        try:
            tmp = make_temp_dir(f"{TEMP_PREFIX}{final.name}-", root)
        except OSError as exc:
            raise _unwritable(root, exc) from None
        try:
            compile_s = 0.0
            with contextlib.ExitStack() as stack:
                # the units compile while the others are generated (interpreter_only: none)
                uc = None if interpreter_only else stack.enter_context(UnitCompiler(tmp, options, cc, options.opt_level))
                say(f"generating {desc.name} sources" + ("" if uc is None else " (compiling them as they are written)"))
                src = generate(desc, tmp, options, extra_functions=extra_functions, extra_rollouts=extra_rollouts,
                               key=key, on_unit=None if uc is None else uc.submit)
                if uc is not None:
                    say(f"compiling {len(src.c_files)} C files")
                    t0 = time.perf_counter()
                    compile(src, cc=cc, opt_level=options.opt_level, units=uc)
                    compile_s = time.perf_counter() - t0  # what is left after generation
            path, ours = _publish(tmp, final, force, require_library)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    m = validate_build_dir(path, require_library=require_library)
    say(f"published {path}" if ours else f"using {path} published concurrently")
    lib = path / m["library"] if m.get("library") else None
    return BuildResult(path, key, False, src.generate_s, compile_s, dict(src.instructions), desc.name, lib, m)
