"""The input-hardening layer: every byte a user hands zmpguard passes through here.

Robot descriptions (YAML, URDF), scenarios and the JSON a URDF comment carries are
read, decoded and parsed by these functions, so that malformed, hostile or simply
unusual input ends in one :class:`~zmpguard.runtime.errors.ZmpguardError` naming
the file or field, never in a traceback, a hang or a memory blow-up. The module
imports no symbolic code (no CasADi): the runtime uses it to read scenarios.

Every reader takes the error class to raise (``DescriptionError``,
``ScenarioError``: both ``(message, field)``), so the message names the layer's
own field path.

Limits and why (each is far above what a real input needs and far below what
would hurt):

* :data:`MAX_YAML_BYTES` = 2 MiB. The bundled 8-link humanoid is 4 kB; a 200-link
  description is about 100 kB. Parsing 2 MiB of YAML with the pure-Python loader
  takes about 1-2 s, so the bound also bounds the time.
* :data:`MAX_XML_BYTES` = 16 MiB. Public humanoid URDFs are 50 kB - 1 MB; expat
  parses 16 MiB in well under a second.
* :data:`MAX_DEPTH` = 32 nesting levels (YAML collections, XML elements, JSON in
  a URDF comment). The deepest legitimate structure is 5 (description ->
  ``links`` -> link -> ``joint`` -> ``limits``; URDF robot -> link -> collision ->
  geometry -> box). 32 is far from Python's recursion limit (1000), which the
  recursive YAML composer and ``json`` would otherwise hit (a RecursionError).
* :data:`MAX_ALIASES` = 100 alias uses and :data:`MAX_EXPANDED_NODES` = 100,000
  nodes after expanding every alias. An alias bomb (9 anchors of 9 aliases each
  expand to 9^9 = 387 million nodes) is refused from its node graph, counted with
  memoisation in time linear in the file, before anything expands it. Recursive
  aliases (``&a [*a]``) are refused too.
* :data:`MAX_NAME_LENGTH` = 64 characters for names (robots, links, joints,
  points). A robot name becomes part of a folder name (``.tmp-<name>-<key>-xxxx``,
  about 40 characters more) and of a library name; 64 keeps that under every file
  system's 255-byte limit with room to spare, and no robot needs longer names.
* :data:`EXCERPT_CHARS` = 60: messages quote at most this much of a value, built
  without ever forming the full ``repr`` (which for an alias bomb or a 4,300-digit
  integer would itself hang or raise).
"""

from __future__ import annotations

import copy
import math
import os
import re
import stat
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import yaml
from yaml.composer import Composer
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.events import AliasEvent
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader, ReaderError
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from zmpguard.runtime.errors import DescriptionError

__all__ = [
    "MAX_YAML_BYTES",
    "MAX_XML_BYTES",
    "MAX_DEPTH",
    "MAX_ALIASES",
    "MAX_EXPANDED_NODES",
    "MAX_NAME_LENGTH",
    "EXCERPT_CHARS",
    "ErrorClass",
    "excerpt",
    "read_bytes",
    "decode_text",
    "read_text",
    "load_yaml",
    "parse_xml",
    "check_structure",
    "number",
    "check_text",
    "check_name",
    "plain_stem",
    "safe_stem",
    "BIDI_CONTROLS",
    "neutralise_bidi",
    "check_source",
    "load_yaml_source",
    "MAX_NPZ_BYTES",
    "MAX_NPZ_INFLATED",
    "MAX_NPZ_MEMBERS",
    "NpzField",
    "read_npz",
    "npz_members",
    "read_summary",
]

MAX_YAML_BYTES = 2 * 1024 * 1024
MAX_XML_BYTES = 16 * 1024 * 1024
MAX_DEPTH = 32
MAX_ALIASES = 100
MAX_EXPANDED_NODES = 100_000
MAX_XML_ELEMENTS = 200_000
MAX_NAME_LENGTH = 64
EXCERPT_CHARS = 60

#: an error class taking ``(message, field=None)``: DescriptionError, ScenarioError
ErrorClass = Callable[..., Exception]

#: names: ASCII letters, digits, '_', '-' and '.' (they reach file and C symbol
#: names), not starting with '-' (a shell would read it as an option). A leading
#: '.' is allowed: the build folder contract tells such a build from a temporary one.
_NAME_RE = re.compile(r"[A-Za-z0-9_.][A-Za-z0-9_.\-]*\Z")


# ------------------------------------------------------------------ excerpts
def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """A short ``repr``-like text of ``value``: at most ``limit`` characters.

    Walks containers with a character budget instead of calling ``repr`` on the
    whole value, so it costs O(limit) even for a value that shares sub-lists
    billions of times (an expanded alias bomb) or an integer too large to print.
    """
    parts: list[str] = []
    budget = [limit + 1]

    def put(s: str) -> bool:
        parts.append(s[: budget[0]])
        budget[0] -= len(s)
        return budget[0] > 0

    def walk(v: Any, depth: int) -> bool:
        if depth > 8:
            return put("...")
        if isinstance(v, bool) or v is None:
            return put(repr(v))
        if isinstance(v, int):
            if v.bit_length() > 128:
                return put(f"<integer of {v.bit_length()} bits>")
            return put(repr(v))
        if isinstance(v, float):
            return put(repr(v))
        if isinstance(v, str):
            return put(repr(v[: limit + 2]))
        if isinstance(v, bytes):
            return put(repr(v[: limit + 2]))
        if isinstance(v, Mapping):
            if not put("{"):
                return False
            for i, (k, x) in enumerate(v.items()):
                if (i and not put(", ")) or not walk(k, depth + 1) or not put(": ") or not walk(x, depth + 1):
                    return False
            return put("}")
        if isinstance(v, (list, tuple)):
            if not put("["):
                return False
            for i, x in enumerate(v):
                if (i and not put(", ")) or not walk(x, depth + 1):
                    return False
            return put("]")
        return put(f"<{type(v).__name__}>")

    walk(value, 0)
    text = "".join(parts)
    if len(text) > limit:
        text = text[: max(0, limit - 3)] + "..."
    return text


# -------------------------------------------------------------------- files
def read_bytes(path: "str | os.PathLike[str]", max_bytes: int, error: ErrorClass = DescriptionError,
               what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; else ``error`` naming the file.

    FIFOs, devices and folders are refused before opening (reading a FIFO could
    block forever); the size is checked on ``stat`` and again while reading (a
    file that grows meanwhile cannot smuggle more in).
    """
    p = Path(path)
    try:
        with _open_regular(p, max_bytes, error, what) as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise error(f"{p} is over {max_bytes:,} bytes; a {what} may be at most {max_bytes:,} bytes")
    return data


def decode_text(data: bytes, source: str, error: ErrorClass = DescriptionError) -> str:
    """Decode UTF-8 (a UTF-8 byte-order mark is dropped); refuse anything else clearly.

    UTF-16/32 (by their byte-order marks), binary data (a NUL byte) and other
    8-bit encodings such as Latin-1 each get a message that names the position
    and says to save the file as UTF-8.
    """
    boms = {b"\xff\xfe\x00\x00": "UTF-32", b"\x00\x00\xfe\xff": "UTF-32",
            b"\xff\xfe": "UTF-16", b"\xfe\xff": "UTF-16"}
    for bom, enc in boms.items():
        if data.startswith(bom):
            raise error(f"{source} is {enc} text; save it as UTF-8")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    nul = data.find(b"\x00")
    if nul >= 0:
        raise error(f"{source} is binary (a NUL byte at offset {nul}) or UTF-16 without a byte-order mark; "
                    "expected UTF-8 text")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise error(f"{source} is not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, column {col} "
                    "(Latin-1 or Windows-1252?); save it as UTF-8") from None


def read_text(path: "str | os.PathLike[str]", max_bytes: int = MAX_YAML_BYTES,
              error: ErrorClass = DescriptionError, what: str = "file") -> str:
    """:func:`read_bytes` then :func:`decode_text`."""
    return decode_text(read_bytes(path, max_bytes, error, what), str(path), error)


# --------------------------------------------------------------------- YAML
class _LimitExceeded(yaml.YAMLError):
    """Raised inside the loader when a structural limit is hit (becomes ``error``)."""


class _Composer(Composer):
    """PyYAML's composer with a nesting-depth and an alias-count limit.

    The composer is recursive (one Python frame chain per nesting level), so the
    depth check must run here, before the recursion gets deep.
    """

    def compose_node(self, parent: Node | None, index: Any) -> Node:  # type: ignore[override]
        if self.check_event(AliasEvent):
            self._zg_aliases = getattr(self, "_zg_aliases", 0) + 1
            if self._zg_aliases > MAX_ALIASES:
                mark = self.peek_event().start_mark
                raise _LimitExceeded(f"more than {MAX_ALIASES} aliases (*name) at line {mark.line + 1}; "
                                     "write the values out")
            return super().compose_node(parent, index)
        depth = getattr(self, "_zg_depth", 0) + 1
        if depth > MAX_DEPTH:
            mark = self.peek_event().start_mark
            raise _LimitExceeded(f"nesting deeper than {MAX_DEPTH} levels at line {mark.line + 1}")
        self._zg_depth = depth
        try:
            return super().compose_node(parent, index)
        finally:
            self._zg_depth = depth - 1


_MERGE_TAG = "tag:yaml.org,2002:merge"


class _Constructor(SafeConstructor):
    """Safe construction, YAML 1.2 core-schema scalars, duplicate keys refused."""

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict:  # type: ignore[override]
        if isinstance(node, MappingNode):
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:
                    raise ConstructorError("while constructing a mapping", node.start_mark,
                                           f"found an unhashable key {excerpt(key)}", key_node.start_mark) from None
                if first is not None:
                    raise ConstructorError(
                        "while constructing a mapping", node.start_mark,
                        f"duplicate key {excerpt(key)} (first at line {first.line + 1}); give each key once",
                        key_node.start_mark)
                seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: ScalarNode) -> int:  # type: ignore[override]
        value = str(self.construct_scalar(node))
        sign = -1 if value.startswith("-") else 1
        body = value.lstrip("+-")
        if len(body) > 4000:  # int() refuses beyond 4,300 digits; the field check names smaller ones
            raise ConstructorError(None, None, f"an integer of {len(body)} digits is out of range",
                                   node.start_mark)
        if body.startswith("0o"):
            return sign * int(body[2:], 8)
        if body.startswith("0x"):
            return sign * int(body[2:], 16)
        return sign * int(body, 10)

    def construct_yaml_float(self, node: ScalarNode) -> float:  # type: ignore[override]
        value = str(self.construct_scalar(node)).lower()
        if value.lstrip("+-") == ".inf":
            return -math.inf if value.startswith("-") else math.inf
        if value == ".nan":
            return math.nan
        return float(value)


_Constructor.add_constructor("tag:yaml.org,2002:int", _Constructor.construct_yaml_int)
_Constructor.add_constructor("tag:yaml.org,2002:float", _Constructor.construct_yaml_float)


class _Resolver(BaseResolver):
    """The YAML 1.2 core schema: ``1e-9`` is a float, ``yes``/``on`` stay strings,
    ``017`` is 17, and dates are strings (PyYAML's default is YAML 1.1)."""


for _tag, _regexp, _first in (
    ("tag:yaml.org,2002:bool", r"^(?:true|True|TRUE|false|False|FALSE)$", "tTfF"),
    ("tag:yaml.org,2002:null", r"^(?:~|null|Null|NULL|)$", ["~", "n", "N", ""]),
    ("tag:yaml.org,2002:int", r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", "-+0123456789"),
    ("tag:yaml.org,2002:float",
     r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$",
     "-+0123456789."),
    (_MERGE_TAG, r"^(?:<<)$", "<"),
):
    _Resolver.add_implicit_resolver(_tag, re.compile(_regexp), list(_first))


# SafeConstructor.construct_yaml_bool looks the lower-cased word up in a YAML 1.1
# table, which holds the 1.2 words true/false too.
class _Loader(Reader, Scanner, Parser, _Composer, _Constructor, _Resolver):
    """Safe, limited YAML 1.2-style loader (pure Python, so every limit applies)."""

    def __init__(self, stream: str) -> None:
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        _Composer.__init__(self)
        _Constructor.__init__(self)
        _Resolver.__init__(self)


def _expanded_size(root: Node, limit: int) -> int:
    """Nodes in ``root`` with every alias expanded, counted with memoisation
    (linear in the node graph); raise when over ``limit`` or recursive."""
    memo: dict[int, int] = {}
    active: set[int] = set()
    # Iterative post-order walk (the graph is at most MAX_DEPTH deep, but aliases
    # can make it wide).
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        nid = id(node)
        if done:
            active.discard(nid)
            children = _children(node)
            total = 1 + sum(memo[id(c)] for c in children)
            memo[nid] = total
            if total > limit:
                raise _LimitExceeded(f"aliases expand to more than {limit:,} values (an alias bomb?) from line "
                                     f"{node.start_mark.line + 1}; write the values out")
            continue
        if nid in memo:
            continue
        if nid in active:
            raise _LimitExceeded(f"a recursive alias at line {node.start_mark.line + 1} (a value containing itself)")
        active.add(nid)
        stack.append((node, True))
        for c in _children(node):
            if id(c) in active:
                raise _LimitExceeded(f"a recursive alias at line {c.start_mark.line + 1} "
                                     "(a value containing itself)")
            if id(c) not in memo:
                stack.append((c, False))
    return memo[id(root)]


def _children(node: Node) -> list[Node]:
    if isinstance(node, SequenceNode):
        return list(node.value)
    if isinstance(node, MappingNode):
        return [n for kv in node.value for n in kv]
    return []


def _one_line_yaml_error(exc: yaml.YAMLError) -> str:
    """A PyYAML error (four lines with a caret) as one line with line and column."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = " ".join(str(exc.problem or "").split())
        # The constructor's context ("while constructing a mapping") adds nothing.
        context = "" if isinstance(exc, ConstructorError) else " ".join(str(exc.context or "").split())
        text = problem + (f" ({context})" if context and context not in problem else "")
        return where + text
    return " ".join(str(exc).split())


_FLOW_RUN = re.compile(r"[\[{](?:\s*[\[{]){%d}" % MAX_DEPTH)


def load_yaml(text: str, source: str, error: ErrorClass = DescriptionError,
              max_bytes: int = MAX_YAML_BYTES) -> Any:
    """Parse one YAML document safely under the limits of this module.

    Scalars follow the YAML 1.2 core schema (``1e-9`` is a float, ``yes`` a
    string); duplicate mapping keys are refused; nesting, aliases and their
    expansion are bounded. Any problem raises ``error`` in one line naming
    ``source``, the line and the column.
    """
    if not isinstance(text, str):
        raise error(f"{source}: expected YAML text, found {type(text).__name__}")
    if len(text) > max_bytes:
        raise error(f"{source} holds {len(text):,} characters; YAML input may be at most {max_bytes:,}")
    # A run of more than MAX_DEPTH flow openers ("[[[[..." or "{ [ {...") is refused at
    # once: PyYAML's scanner looks up to 1024 characters ahead for each possible
    # simple key, which costs about a second before the composer's depth check fires.
    # (Such a run inside a quoted string is refused too: no description or scenario
    # needs 33 brackets in a row.)
    run = _FLOW_RUN.search(text)
    if run is not None:
        line = text.count("\n", 0, run.start()) + 1
        raise error(f"{source} is not valid YAML: nesting deeper than {MAX_DEPTH} levels at line {line}")
    loader: _Loader | None = None
    try:
        loader = _Loader(text)  # the reader refuses control characters here already
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node, MAX_EXPANDED_NODES)
        return loader.construct_document(node)
    except ReaderError as exc:
        pos = int(exc.position)
        line, col = text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1
        char = exc.character if isinstance(exc.character, int) else ord(str(exc.character)[:1] or "?")
        raise error(f"{source} is not valid YAML: a control character (#x{char:04x}) at line {line}, column "
                    f"{col}; YAML allows only printable characters") from None
    except yaml.YAMLError as exc:
        raise error(f"{source} is not valid YAML: {_one_line_yaml_error(exc)}") from None
    except RecursionError:
        raise error(f"{source}: nesting too deep to read; at most {MAX_DEPTH} levels") from None
    except (ValueError, OverflowError) as exc:  # e.g. an int beyond int(str) digit limits
        raise error(f"{source} is not valid YAML: {excerpt(str(exc), 200)}") from None
    finally:
        if loader is not None:
            loader.dispose()


# ---------------------------------------------------------------------- XML
class _LimitedTarget:
    """An ElementTree parser target that keeps comments and bounds depth and size."""

    def __init__(self) -> None:
        self._tb = ET.TreeBuilder(insert_comments=True)
        self.depth = 0
        self.count = 0

    def start(self, tag: str, attrs: dict[str, str]) -> ET.Element:
        self.depth += 1
        self.count += 1
        if self.depth > MAX_DEPTH:
            raise _XMLLimit(f"elements nested deeper than {MAX_DEPTH} levels (at <{excerpt(tag, 40)}>)")
        if self.count > MAX_XML_ELEMENTS:
            raise _XMLLimit(f"more than {MAX_XML_ELEMENTS:,} elements")
        return self._tb.start(tag, attrs)

    def end(self, tag: str) -> ET.Element:
        self.depth -= 1
        return self._tb.end(tag)

    def data(self, data: str) -> None:
        self._tb.data(data)

    def comment(self, text: str) -> None:
        self._tb.comment(text)

    def close(self) -> ET.Element:
        return self._tb.close()


class _XMLLimit(Exception):
    pass


def parse_xml(text: str, source: str = "urdf", error: ErrorClass = DescriptionError,
              max_bytes: int = MAX_XML_BYTES) -> ET.Element:
    """Parse XML text (comments kept) with size, depth and element-count limits.

    Entity declarations (``<!ENTITY``) are refused outright: URDF never needs
    them, and refusing them rules out entity-expansion bombs and external
    entities whatever the expat version.
    """
    if not isinstance(text, str):
        raise error(f"expected URDF text, found {type(text).__name__}", field=source)
    if len(text) > max_bytes:
        raise error(f"{len(text):,} characters; URDF input may be at most {max_bytes:,}", field=source)
    if "<!ENTITY" in text:
        raise error("XML entity declarations (<!ENTITY ...>) are not supported; write the values out",
                    field=source)
    target = _LimitedTarget()
    try:
        parser = ET.XMLParser(target=target)  # type: ignore[arg-type]
        parser.feed(text)
        return parser.close()
    except _XMLLimit as exc:
        raise error(f"malformed XML: {exc}", field=source) from None
    except ET.ParseError as exc:
        raise error(f"malformed XML: {excerpt(str(exc), 200)}", field=source) from None
    except (ValueError, RecursionError) as exc:  # e.g. an encoding declaration in str input
        raise error(f"malformed XML: {excerpt(str(exc), 200)}", field=source) from None


# ------------------------------------------------------------ parsed values
def check_structure(value: Any, where: str, error: ErrorClass = DescriptionError,
                    max_depth: int = MAX_DEPTH, max_nodes: int = MAX_EXPANDED_NODES) -> None:
    """Refuse a parsed value (JSON, a dict from the API) nested deeper than
    ``max_depth`` or holding more than ``max_nodes`` values (shared sub-values
    count each time they appear, as every later walk over them would)."""
    count = 0
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        v, d = stack.pop()
        count += 1
        if count > max_nodes:
            raise error(f"more than {max_nodes:,} values", field=where)
        if d > max_depth:
            raise error(f"nested deeper than {max_depth} levels", field=where)
        if isinstance(v, Mapping):
            stack.extend((x, d + 1) for kv in v.items() for x in kv)
        elif isinstance(v, (list, tuple)):
            stack.extend((x, d + 1) for x in v)


def number(value: Any, where: str, error: ErrorClass = DescriptionError, *, lo: float | None = None,
           hi: float | None = None, positive: bool = False, unit: str = "") -> float:
    """``value`` as a finite float in ``[lo, hi]`` (and > 0 if ``positive``), else ``error``.

    Booleans are not numbers; integers too large for a float are refused, not an
    OverflowError.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"expected a number, found {excerpt(value)}", field=where)
    try:
        out = float(value)
    except OverflowError:
        raise error(f"number out of range: {excerpt(value)}", field=where) from None
    if not math.isfinite(out):
        raise error(f"expected a finite number, found {excerpt(value)}", field=where)
    u = f" {unit}" if unit else ""
    if positive and not out > 0:
        raise error(f"must be > 0{u}, found {out:g}", field=where)
    if lo is not None and out < lo:
        raise error(f"{out:g}{u} is below the smallest accepted value {lo:g}{u}", field=where)
    if hi is not None and out > hi:
        raise error(f"{out:g}{u} is above the largest accepted value {hi:g}{u}", field=where)
    return out


def check_text(value: Any, where: str, error: ErrorClass = DescriptionError, limit: int = 10_000) -> str:
    """``value`` as text of at most ``limit`` characters, else ``error`` at ``where``."""
    if not isinstance(value, str):
        raise error(f"expected text, found {excerpt(value)}", where)
    if len(value) > limit:
        raise error(f"{len(value):,} characters; at most {limit:,}", where)
    return value


def check_name(value: Any, where: str, error: ErrorClass = DescriptionError, what: str = "name") -> str:
    """A name: 1-64 ASCII letters, digits, ``_``, ``-``, ``.``, not starting with ``-``."""
    if not isinstance(value, str) or not value.strip():
        raise error(f"expected a non-empty {what}, found {excerpt(value)}", field=where)
    if len(value) > MAX_NAME_LENGTH:
        raise error(f"{what} {excerpt(value, 30)} has {len(value)} characters; at most {MAX_NAME_LENGTH}",
                    field=where)
    if not _NAME_RE.match(value):
        raise error(f"{what} {excerpt(value)} may hold only ASCII letters, digits, '_', '-' and '.', and may "
                    "not start with '-'", field=where)
    return value


def plain_stem(value: Any, where: str, error: ErrorClass = DescriptionError, what: str = "name") -> str:
    """A name that becomes part of a file name (a scenario's ``name``, a robot's): a
    :func:`check_name` name that is not ``.`` or ``..``, so that ``<out>/<name>_x.npz``
    stays inside ``<out>`` whatever the name says (no ``/``, no absolute path, no NUL,
    no bidirectional controls, no matplotlib mathtext ``$``)."""
    name = check_name(value, where, error, what)
    if name.strip(".") == "":
        raise error(f"{what} {excerpt(value)} is not a plain name; use letters, digits, '_', '-' or '.'",
                    field=where)
    return name


def safe_stem(text: str, fallback: str = "run") -> str:
    """A plain file stem made from any ``text`` (a file's stem, a derived name): every
    character outside ``[A-Za-z0-9_.-]`` becomes ``_``, a leading ``-`` or ``.`` is
    dropped and the result is cut to :data:`MAX_NAME_LENGTH`; ``fallback`` when nothing
    is left."""
    stem = re.sub(r"[^A-Za-z0-9_.\-]", "_", str(text)).lstrip("-.")[:MAX_NAME_LENGTH]
    return stem if stem.strip("._") else fallback


#: the Unicode bidirectional controls (embeddings, overrides, isolates, marks) that make
#: text display in another order than it is stored (the "Trojan Source" characters)
BIDI_CONTROLS = "\u061c\u200e\u200f\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069"
_BIDI_RE = re.compile(f"[{BIDI_CONTROLS}]")


def neutralise_bidi(text: str) -> str:
    """``text`` with every bidirectional control shown as its code (``<U+202E>``), so
    what a page or a terminal shows is what the text holds."""
    return _BIDI_RE.sub(lambda m: f"<U+{ord(m.group()):04X}>", str(text))


# ------------------------------------------------------------------- sources
def check_source(source: Any, what: str, where: str, error: ErrorClass = DescriptionError) -> "Mapping[str, Any] | str":
    """A ``what`` (``"robot"``, ``"scenario"``) given as a bundled name, a file path or a mapping.

    A mapping comes back as a deep copy after :func:`check_structure` (field ``where``); a name
    or path as its text, refused when it cannot be one (not a string or path, longer than
    4,096 characters, or holding a NUL byte).
    """
    if isinstance(source, Mapping):
        check_structure(source, where, error)
        return copy.deepcopy(dict(source))
    if not isinstance(source, (str, Path)):
        raise error(f"expected a {what} name, a file path or a mapping, found {type(source).__name__}")
    text = str(source)
    if len(text) > 4096 or "\x00" in text:
        raise error(f"not a {what} name or a file path: {excerpt(text)}")
    return text


def load_yaml_source(source: Any, what: str, error: ErrorClass, *, bundled: Callable[[], Sequence[str]],
                     bundled_text: Callable[[str], str], not_found: str) -> tuple[Mapping[str, Any], str]:
    """The top-level mapping of a YAML ``what`` (``"scenario"``) and where it came from.

    ``source`` is a mapping (a deep copy, checked by :func:`check_structure`; from
    ``what``), a YAML file path (from the path), or a name among ``bundled()``
    without a suffix (its text is ``bundled_text(name)``; from the name). A file
    wins over a bundled name of the same spelling. Anything else is an ``error``:
    the source's excerpt, ``not_found`` and the bundled names.
    """
    text_source = check_source(source, what, what, error)
    if not isinstance(text_source, str):
        return text_source, what
    path = Path(text_source)
    if path.exists():
        text = read_text(path, MAX_YAML_BYTES, error, what=f"{what} file")
        where = str(path)
    elif not path.suffix and text_source in bundled():
        text, where = bundled_text(text_source), text_source
    else:
        raise error(f"{excerpt(text_source)}{not_found}; bundled: {', '.join(bundled())}")
    data = load_yaml(text, where, error)
    if not isinstance(data, Mapping):
        raise error(f"{where}: expected a mapping at the top level, found {type(data).__name__}")
    return data, where


# ---------------------------------------------------------------------- .npz
#: a saved run's ``.npz`` on disk: a 60 s humanoid run at 1 kHz is about 20 MB
MAX_NPZ_BYTES = 512 * 1024 * 1024
#: the bytes its members may inflate to, all together (a zip bomb of a few MB can claim
#: gigabytes: each member's size is bounded from its header before anything inflates)
MAX_NPZ_INFLATED = 1024 * 1024 * 1024
#: members of a saved run (zmpguard writes about 30)
MAX_NPZ_MEMBERS = 64


class NpzField:
    """What one member of a ``.npz`` must be: ``kind`` (``"f"`` real numbers, also from
    integers and booleans; ``"i"`` integers (booleans too); ``"b"`` booleans or 0/1
    integers; ``"U"`` text; ``"json"`` one text holding a JSON object) and ``dims``, a
    tuple of sizes: an int, ``None`` (any) or a symbol (a str) that must be the same
    size in every member that names it. ``required`` members must be there."""

    __slots__ = ("kind", "dims", "required")

    def __init__(self, kind: str, dims: tuple = (), required: bool = False) -> None:
        self.kind, self.dims, self.required = kind, tuple(dims), required


def _npz_error(error: ErrorClass, path: Path, text: str, fix: str) -> Exception:
    return error(f"{path}: {text}; {fix}")


def read_npz(path: "str | os.PathLike[str]", spec: Mapping[str, NpzField], error: ErrorClass, *,
             fix: str = "give a .npz written by zmpguard", max_bytes: int = MAX_NPZ_BYTES,
             max_inflated: int = MAX_NPZ_INFLATED) -> dict[str, Any]:
    """The members of a ``.npz`` named in ``spec``, checked, as arrays (``"json"`` members
    as the parsed object); every other member is left unread.

    The file must be a regular file of at most ``max_bytes`` (a FIFO or a device is refused
    before it is opened); it must be a zip of at most :data:`MAX_NPZ_MEMBERS` ``.npy``
    members whose headers' sizes add up to at most ``max_inflated``; arrays of Python
    objects (pickles: reading one can run code) are refused, never loaded. Each member's
    dtype, rank and sizes are checked against ``spec`` (shared sizes by symbol) and its
    data must be whole. Any problem is one ``error`` naming the file, the member and
    ``fix``.
    """
    import zipfile

    import numpy as np
    from numpy.lib import format as npformat

    p = Path(path)
    fh = _open_regular(p, max_bytes, error, "saved run (.npz)")
    try:
        zf = zipfile.ZipFile(fh)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        fh.close()
        raise _npz_error(error, p, f"cannot read it: not a .npz file ({excerpt(str(exc), 80)})", fix) from None
    with fh, zf:
        infos = zf.infolist()
        if len(infos) > MAX_NPZ_MEMBERS:
            raise _npz_error(error, p, f"{len(infos):,} members; a saved run has at most {MAX_NPZ_MEMBERS}", fix)
        members: dict[str, Any] = {}
        for info in infos:
            key = info.filename[:-4] if info.filename.endswith(".npy") else None
            if key in spec and key not in members:
                members[key] = info
        declared = sum(int(i.file_size) for i in members.values())
        if declared > max_inflated:
            raise _npz_error(error, p, f"its members inflate to {declared:,} bytes; at most {max_inflated:,} are "
                                       "read (a zip bomb?)", fix)
        for key, f in spec.items():
            if f.required and key not in members:
                raise _npz_error(error, p, f"lacks {key!r}", fix)
        sizes: dict[str, tuple[int, str]] = {}
        out: dict[str, Any] = {}
        budget = max_inflated
        for key, info in members.items():
            f = spec[key]
            try:
                with zf.open(info) as fh:
                    version = npformat.read_magic(fh)
                    if version == (1, 0):
                        shape, fortran, dtype = npformat.read_array_header_1_0(fh)
                    elif version in ((2, 0), (3, 0)):
                        shape, fortran, dtype = npformat.read_array_header_2_0(fh)
                    else:
                        raise ValueError(f"unknown .npy version {version}")
                    if dtype.hasobject:
                        raise _npz_error(error, p, f"{key!r} holds pickled Python objects, which zmpguard refuses "
                                                   "to load (unpickling untrusted data can run code)", fix)
                    count = 1
                    for d in shape:
                        count *= int(d)
                    nbytes = count * dtype.itemsize
                    if nbytes > budget:
                        raise _npz_error(error, p, f"{key!r} claims {nbytes:,} bytes ({'x'.join(map(str, shape))} "
                                                   f"of {dtype}); at most {max_inflated:,} are read", fix)
                    budget -= nbytes
                    data = fh.read(nbytes)
            except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError) as exc:
                raise _npz_error(error, p, f"{key!r} is damaged ({excerpt(str(exc), 80)})", fix) from None
            if len(data) != nbytes:
                raise _npz_error(error, p, f"{key!r} is truncated ({len(data):,} of {nbytes:,} bytes)", fix)
            arr = np.frombuffer(bytearray(data), dtype=dtype)
            arr = arr.reshape(shape, order="F" if fortran else "C")
            out[key] = _npz_value(arr, key, f, p, error, fix, sizes)
    return out


def _open_regular(p: Path, max_bytes: int, error: ErrorClass, what: str) -> Any:
    """``p`` opened for reading (binary), checked on the open descriptor to be a regular
    file of at most ``max_bytes``: opened non-blocking, so a FIFO swapped in after a check
    on the name cannot block, and ``fstat`` judges the file actually opened."""
    _regular_file(p, max_bytes, error, what)  # the clear messages (missing, a folder, ...)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_size > max_bytes:
        os.close(fd)
        raise error(f"{p} changed while it was opened (not a regular file of at most {max_bytes:,} bytes); "
                    f"give a {what}")
    return os.fdopen(fd, "rb")


def _regular_file(p: Path, max_bytes: int, error: ErrorClass, what: str) -> int:
    """The size of ``p``, a regular file of at most ``max_bytes``; else ``error``."""
    try:
        st = p.stat()
    except FileNotFoundError:
        raise error(f"no such {what}: {p}") from None
    except OSError as exc:
        raise error(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{p} is a folder, expected a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{p} is not a regular file (a FIFO, socket or device); give a {what}")
    if st.st_size > max_bytes:
        raise error(f"{p} is {st.st_size:,} bytes; a {what} may be at most {max_bytes:,} bytes")
    return int(st.st_size)


def _npz_value(arr: Any, key: str, f: NpzField, p: Path, error: ErrorClass, fix: str,
               sizes: dict[str, tuple[int, str]]) -> Any:
    import json

    import numpy as np

    kind = arr.dtype.kind
    if f.kind in ("U", "json"):
        if kind not in "US":
            raise _npz_error(error, p, f"{key!r} must be text, found {arr.dtype}", fix)
        arr = arr.astype(str)
    elif f.kind == "f":
        if kind not in "fiub":
            raise _npz_error(error, p, f"{key!r} must be real numbers, found {arr.dtype}", fix)
        arr = arr.astype(float, copy=False)
    elif f.kind in ("i", "b"):
        if kind == "f" and arr.size and not np.all(np.isfinite(arr) & (arr == np.round(arr))):
            raise _npz_error(error, p, f"{key!r} must be integers", fix)
        if kind not in "fiub":
            raise _npz_error(error, p, f"{key!r} must be integers, found {arr.dtype}", fix)
        if f.kind == "b" and arr.size and not np.all((arr == 0) | (arr == 1)):
            raise _npz_error(error, p, f"{key!r} must hold only 0 and 1", fix)
    if f.kind == "json":
        if arr.ndim != 0:
            raise _npz_error(error, p, f"{key!r} must be one JSON text, found shape {arr.shape}", fix)
        text = str(arr)
        try:
            value = json.loads(text)
        except (ValueError, RecursionError) as exc:
            raise _npz_error(error, p, f"{key!r} is not valid JSON ({excerpt(str(exc), 60)})", fix) from None
        if not isinstance(value, dict):
            raise _npz_error(error, p, f"{key!r} must be a JSON object, found {type(value).__name__}", fix)
        check_structure(value, key, lambda m, field=None: error(f"{p}: {field}: {m}; {fix}"))
        return value
    if f.dims:
        if arr.ndim != len(f.dims):
            raise _npz_error(error, p, f"{key!r} has {arr.ndim} dimension(s), expected {len(f.dims)}", fix)
        for axis, (want, got) in enumerate(zip(f.dims, arr.shape)):
            if isinstance(want, int) and got != want:
                raise _npz_error(error, p, f"{key!r} has size {got} along axis {axis}, expected {want}", fix)
            if isinstance(want, str):
                seen = sizes.get(want)
                if seen is None:
                    sizes[want] = (int(got), key)
                elif seen[0] != got:
                    raise _npz_error(error, p, f"{key!r} has {got} along axis {axis} where {seen[1]!r} has "
                                               f"{seen[0]} (mismatched lengths)", fix)
    return arr


def npz_members(path: "str | os.PathLike[str]", error: ErrorClass, fix: str = "give a .npz written by zmpguard",
                max_bytes: int = MAX_NPZ_BYTES) -> set[str]:
    """The member names (without ``.npy``) of a ``.npz``, read from the zip directory only
    (a regular file of at most ``max_bytes``, at most :data:`MAX_NPZ_MEMBERS` members)."""
    import zipfile

    p = Path(path)
    try:
        with _open_regular(p, max_bytes, error, "saved run (.npz)") as fh, zipfile.ZipFile(fh) as zf:
            names = zf.namelist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise _npz_error(error, p, f"cannot read it: not a .npz file ({excerpt(str(exc), 80)})", fix) from None
    if len(names) > MAX_NPZ_MEMBERS:
        raise _npz_error(error, p, f"{len(names):,} members; a saved run has at most {MAX_NPZ_MEMBERS}", fix)
    return {n[:-4] for n in names if n.endswith(".npy")}


def read_summary(path: "str | os.PathLike[str]") -> dict[str, Any]:
    """The JSON object of a run's side-car summary (``STEM.json``), or ``{}`` when there is
    none or it is not one (a regular file of at most :data:`MAX_YAML_BYTES`, bounded depth
    and size; the run loads without it)."""
    import json

    p = Path(path)
    if not p.is_file():
        return {}
    try:
        value = json.loads(read_text(p, MAX_YAML_BYTES, DescriptionError, "run summary (.json)"))
        check_structure(value, str(p), DescriptionError)
    except (DescriptionError, ValueError, RecursionError):
        return {}
    return value if isinstance(value, dict) else {}
