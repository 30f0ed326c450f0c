"""Fuzzing zmpguard's input edges: malformed descriptions, URDFs and scenarios.

Each case is a mutation of a bundled file (deleted keys, wrong types, huge, NaN,
negative and tiny numbers, deep nesting, aliases and alias bombs, duplicate keys,
other encodings, binary bytes, truncation). A case passes when

* the API (``load_description`` / ``load_scenario``) raises a ``ZmpguardError``,
  or returns a model that passes the validity check at more postures (64 random
  ones) and round-trips, or a scenario; never another exception, never > 5 s;
* the CLI (``zmpguard scenario init FILE`` for descriptions, ``zmpguard simulate
  ROBOT --scenario FILE`` for scenarios; in-process through click's CliRunner)
  exits 0, or exits 2 with exactly one ``error:`` line of at most 2,000
  characters that names the field or the file, and no traceback.

Used by ``tests/test_fuzz.py`` (hypothesis drives :func:`make_case` through a
``random.Random``), and standalone::

    python tests/fuzz_inputs.py --cases 3000 --seed 1 [--cli]

prints the counts: cases, refused, accepted, tracebacks, hangs (per kind).
"""

from __future__ import annotations

import argparse
import copy
import os
import random
import re
import signal
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from helpers import paths as _paths

__all__ = ["KINDS", "Case", "make_case", "run_api", "run_cli", "check_cli", "Hang", "time_limit", "main"]

KINDS = ("description", "urdf", "scenario")
#: a case taking longer than this (s) is a hang
LIMIT_S = 5.0

_HERE = Path(__file__).resolve().parent
_ROOT = _HERE.parent


class Hang(BaseException):
    """Raised by the alarm in :func:`time_limit` (a BaseException: nothing in zmpguard catches it)."""


class time_limit:
    """``with time_limit(s):`` raises :class:`Hang` after ``s`` seconds (main thread, POSIX).

    An outer timer (the per-test guard of ``hang_guard.py``) is put back on exit with what is
    left of it, so nesting does not switch the outer limit off."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def __enter__(self) -> "time_limit":
        self.armed = hasattr(signal, "setitimer")
        if self.armed:
            def fire(signum: int, frame: Any) -> None:
                raise Hang(f"over {self.seconds} s")
            self.outer_left = signal.getitimer(signal.ITIMER_REAL)[0]
            self.started = time.monotonic()
            self.old = signal.signal(signal.SIGALRM, fire)
            signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self.old)
            if self.outer_left > 0:  # the outer timer, less the time spent here (at least 1 ms: 0 disarms)
                signal.setitimer(signal.ITIMER_REAL,
                                 max(self.outer_left - (time.monotonic() - self.started), 1e-3))


# ------------------------------------------------------------------ bases
def _bundled(folder: str, name: str) -> str:
    return (_ROOT / folder / name).read_text(encoding="utf-8")


_DESC_BASES: list[str] = []
_URDF_BASES: list[str] = []
_SCEN_BASES: list[tuple[str, str]] = []  # (robot, text)


def _bases() -> None:
    if _DESC_BASES:
        return
    sys.path.insert(0, str(_HERE))
    from random_trees import random_tree
    from zmpguard.codegen import RobotDescription, load_description

    for name in ("single_joint", "humanoid8"):
        _DESC_BASES.append(_bundled("codegen/robots", f"{name}.yaml"))
        _URDF_BASES.append(load_description(name).to_urdf())
    for seed in (1, 2):
        d = RobotDescription.from_dict(random_tree(np.random.default_rng(seed)))
        _DESC_BASES.append(d.to_yaml())
        _URDF_BASES.append(d.to_urdf())
    _SCEN_BASES.append(("single_joint", _bundled("runtime/scenarios", "single_joint_push.yaml")))
    _SCEN_BASES.append(("humanoid8", _bundled("runtime/scenarios", "one_leg_push.yaml")))


# -------------------------------------------------------------- mutations
_JUNK_NUMBERS = ["1e400", "-1e400", ".nan", ".inf", "-1", "0", "-0.0", "1e-300", "1e308", "1e155", "1e200",
                 "-1e200", "1" + "0" * 400, "1e-9", "1_000", "0x10", "017", "3.0e+2", "1e9", "-3.5"]
_JUNK_SNIPPETS = ["&a ", "*a", "*zz", "[", "]", "{", "}", ": :", "\t", "\x00", "\u00e9", "---\n", "!!python/object:os.system ",
                  "- ", "? ", "|", ">", "%YAML 1.1\n", "'", '"', "#", "<<: *a", "\ufeff", "\u202e"]


def _junk_value(rng: random.Random) -> Any:
    pick = rng.randrange(16)
    if pick == 0:
        return None
    if pick == 1:
        return rng.choice([True, False])
    if pick == 2:
        return rng.choice(["", "x", "heavy", "y", "-y", "weighted", "nearest", "tip", "1e-9"])
    if pick == 3:
        return "n" * rng.choice([65, 240, 5000])
    if pick == 4:
        return rng.choice([-1.0, 0.0, 1e-300, 1e308, 1e155, -1e200, 7.0, 0.5, 2.0, 1e9, 6.0])
    if pick == 5:
        return float(rng.choice(["nan", "inf", "-inf"]))
    if pick == 6:
        return 10 ** rng.choice([20, 400, 1000])
    if pick == 7:
        v: Any = 1.0
        for _ in range(rng.choice([5, 40, 100])):
            v = [v]
        return v
    if pick == 8:
        return [rng.random() for _ in range(rng.choice([0, 1, 3, 1000]))]
    if pick == 9:
        return {rng.choice(["a", "k", "ankle", "law"]): rng.random()}
    if pick == 10:
        return {1: 2, 3: [4]}
    if pick == 11:
        return [rng.choice([0.0, -0.1, 0.1]), rng.choice([0.0, 0.3, "x", None])]
    if pick == 12:
        return rng.choice([[], {}, [[]], [{}]])
    if pick == 13:
        return rng.randint(-5, 5)
    if pick == 14:
        return [1e200, 0.0]
    return rng.choice([0.05, 3.14, -3.14, 100.0, 1e-12])


def _mutate_data(data: Any, rng: random.Random) -> Any:
    d = copy.deepcopy(data)
    for _ in range(rng.randint(1, 4)):
        paths = _paths(d)
        if not paths:
            return _junk_value(rng)
        cont, key = rng.choice(paths)
        op = rng.randrange(5)
        if op == 0:
            del cont[key]
        elif op in (1, 2):
            cont[key] = _junk_value(rng)
        elif op == 3 and isinstance(cont, dict):
            cont[rng.choice(["extra", "mass", "K", "law", "x" * 100])] = _junk_value(rng)
        else:
            cont[key] = copy.deepcopy(rng.choice(paths)[0])  # a wrong-typed subtree
    return d


def _dump(data: Any) -> str:
    try:
        return yaml.safe_dump(data, sort_keys=False, width=10_000)
    except (yaml.YAMLError, RecursionError, ValueError):
        return "x: 1\n"


def _mutate_text(text: str, rng: random.Random) -> str:
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(9)
        if op == 0 and text:  # truncate
            text = text[: rng.randrange(len(text))]
        elif op == 1:  # insert a snippet
            i = rng.randrange(len(text) + 1)
            text = text[:i] + rng.choice(_JUNK_SNIPPETS) + text[i:]
        elif op == 2:  # a number becomes junk
            nums = list(re.finditer(r"(?<![\w.])-?\d+(\.\d*)?(e[-+]?\d+)?(?![\w.])", text))
            if nums:
                m = rng.choice(nums)
                text = text[: m.start()] + rng.choice(_JUNK_NUMBERS) + text[m.end():]
        elif op == 3:  # duplicate a line (duplicate keys)
            lines = text.splitlines()
            if lines:
                k = rng.randrange(len(lines))
                lines.insert(k, lines[k])
                text = "\n".join(lines)
        elif op == 4:  # delete a line
            lines = text.splitlines()
            if lines:
                del lines[rng.randrange(len(lines))]
                text = "\n".join(lines)
        elif op == 5:  # deep nesting
            n = rng.choice([40, 500, 5000])
            i = rng.randrange(len(text) + 1)
            text = text[:i] + "[" * n + "]" * rng.choice([0, n]) + text[i:]
        elif op == 6:  # an alias bomb
            levels = rng.choice([3, 9])
            bomb = "a: &a [" + ", ".join(["1"] * 9) + "]\n"
            for j in range(1, levels):
                p, c = chr(ord("a") + j - 1), chr(ord("a") + j)
                bomb += f"{c}: &{c} [" + ", ".join([f"*{p}"] * 9) + "]\n"
            text = bomb + text if rng.random() < 0.5 else text.replace("mass: ", "mass: *" + chr(ord("a") + levels - 1) + " #", 1)
            if not text.startswith("a: &a"):
                text = bomb + text
        elif op == 7:  # a long line
            text += "\nname: " + "z" * rng.choice([300, 100_000])
        else:  # tabs for indentation
            text = text.replace("  ", "\t", 1)
    return text


def _mutate_urdf(text: str, rng: random.Random) -> str:
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(8)
        if op == 0:
            attrs = list(re.finditer(r'="([^"]*)"', text))
            if attrs:
                m = rng.choice(attrs)
                junk = rng.choice(_JUNK_NUMBERS + ["", "x", "0 1", "0 0 0 0", "1 0 0", "0 -1 0", "fixed",
                                                    "prismatic", "continuous", "foot", "&amp;", "n" * 300])
                text = text[: m.start(1)] + junk + text[m.end(1):]
        elif op == 1 and text:
            i = rng.randrange(len(text))
            text = text[:i] + text[min(len(text), i + rng.randint(1, 60)):]
        elif op == 2:
            i = rng.randrange(len(text) + 1)
            text = text[:i] + rng.choice(["<", ">", "&", "<a>", "</robot>", "<!-- x -->", "\x00", "-->"]) + text[i:]
        elif op == 3:
            text = re.sub(r"<!-- zmpguard:.*?-->", "", text, flags=re.S)
        elif op == 4:
            n = rng.choice([40, 500])
            text = text.replace("</robot>", "<a>" * n + "</a>" * n + "</robot>", 1)
        elif op == 5:
            text = re.sub(r"<!-- zmpguard: ", "<!-- zmpguard: " + "[" * rng.choice([40, 5000]), text, count=1)
        elif op == 6:
            text = ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>'
                    + text.replace('<?xml version="1.0"?>', "").replace('name="', 'name="&b;', 1))
        else:
            lines = text.splitlines()
            if lines:
                k = rng.randrange(len(lines))
                lines.insert(k, lines[k])
                text = "\n".join(lines)
    return text


def _encode(text: str, rng: random.Random) -> bytes:
    pick = rng.randrange(12)
    if pick == 0:
        return text.replace("a", "\u00e4", 1).encode("latin-1", errors="replace")
    if pick == 1:
        return text.encode("utf-16")
    if pick == 2:
        return bytes(rng.randrange(256) for _ in range(rng.choice([10, 1000])))
    if pick == 3:
        return b"\xef\xbb\xbf" + text.encode("utf-8", errors="replace")
    return text.encode("utf-8", errors="replace")


@dataclass
class Case:
    """One malformed input: its kind, file bytes and suffix, and (scenarios) the robot."""

    kind: str
    content: bytes
    suffix: str
    robot: str = ""


def make_case(kind: str, rng: random.Random) -> Case:
    """A mutated input of ``kind`` (``description``, ``urdf`` or ``scenario``)."""
    _bases()
    if kind == "description":
        base = rng.choice(_DESC_BASES)
        text = _mutate_text(base, rng) if rng.random() < 0.5 else _dump(_mutate_data(yaml.safe_load(base), rng))
        return Case(kind, _encode(text, rng), ".yaml")
    if kind == "urdf":
        return Case(kind, _encode(_mutate_urdf(rng.choice(_URDF_BASES), rng), rng), ".urdf")
    robot, base = rng.choice(_SCEN_BASES)
    text = _mutate_text(base, rng) if rng.random() < 0.5 else _dump(_mutate_data(yaml.safe_load(base), rng))
    return Case(kind, _encode(text, rng), ".yaml", robot)


# ----------------------------------------------------------------- running
def _write(case: Case, folder: Path) -> Path:
    p = folder / f"case{case.suffix}"
    p.write_bytes(case.content)
    return p


_BUILD_INFO: dict[str, tuple] = {}


def _robot_info(robot: str) -> tuple:
    if robot not in _BUILD_INFO:
        from zmpguard.codegen import load_description

        d = load_description(robot)
        _BUILD_INFO[robot] = (d.joint_names, d.point_names(), d.support, d.limits)
    return _BUILD_INFO[robot]


def run_api(case: Case, folder: Path) -> str:
    """``"refused"`` or ``"accepted"``; raises on anything else (an exception, a
    :class:`Hang`, an accepted model that fails the wider validity check)."""
    from zmpguard.codegen import RobotDescription, load_description
    from zmpguard.codegen.validity import check_validity
    from zmpguard.runtime.errors import ZmpguardError
    from zmpguard.runtime.scenario import load_scenario

    path = _write(case, folder)
    with time_limit(LIMIT_S):
        try:
            if case.kind == "scenario":
                joints, points, support, limits = _robot_info(case.robot)
                load_scenario(path, joints, points, support, limits=limits)
                return "accepted"
            desc = load_description(path, support=(0.0, 0.3) if case.kind == "urdf" else None)
        except ZmpguardError:
            return "refused"
        check_validity(desc, n_random=64)
        assert RobotDescription.from_dict(desc.to_dict()) == desc
        return "accepted"


#: an error line names its field (``links[1].mass: ...``), its file, or the unknown key
_NAMED = re.compile(r"error: [^\s:][^:]{0,200}: ")


def check_cli(exit_code: int, stderr: str, output: str, path: Path) -> str:
    """``"accepted"`` (exit 0) or ``"refused"`` (exit 2, one good error line); else raise AssertionError."""
    assert "Traceback" not in output and "Traceback" not in stderr, output[-2000:]
    if exit_code == 0:
        return "accepted"
    assert exit_code == 2, (exit_code, output[-2000:])
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    others = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith(("error:", "WARNING "))]
    assert len(errors) == 1 and not others, stderr[-3000:]
    line = errors[0]
    assert len(line) <= 2000, len(line)
    assert _NAMED.match(line) or path.name in line or "unknown key" in line, line
    return "refused"


def run_cli(case: Case, folder: Path, build_dir: str | None = None) -> str:
    """The case through the CLI in-process; see :func:`check_cli`."""
    from click.testing import CliRunner

    from zmpguard.cli.main import main

    path = _write(case, folder)
    if case.kind == "scenario":
        args = ["simulate", case.robot, "--scenario", str(path), "--json"]
        if build_dir:
            args += ["--build-dir", build_dir]
    else:
        args = ["scenario", "init", str(path), "-o", str(folder / "out.yaml"), "--force"]
        if case.kind == "urdf":
            args += ["--support", "0", "0.3"]
    with time_limit(LIMIT_S):
        res = CliRunner().invoke(main, args)
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise AssertionError("".join(traceback.format_exception(res.exception))[-3000:])
    return check_cli(res.exit_code, res.stderr, res.output, path)


# ------------------------------------------------------------- standalone
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=1000, help="cases per kind")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cli", action="store_true", help="also run every case through the CLI (in-process)")
    ap.add_argument("--kinds", default=",".join(KINDS))
    args = ap.parse_args(argv)
    import logging

    logging.disable(logging.WARNING)  # the blend and build warnings are expected
    rng = random.Random(args.seed)
    totals: dict[str, int] = {"cases": 0, "refused": 0, "accepted": 0, "tracebacks": 0, "hangs": 0}
    build_dir = os.environ.get("ZMPGUARD_BUILD_DIR")
    if args.cli:  # compile the robots the scenario cases simulate before the clock runs
        from zmpguard.runtime.library import load_build

        for robot in ("single_joint", "humanoid8"):
            load_build(robot, build_root=build_dir)
    failures: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for kind in args.kinds.split(","):
            counts = dict.fromkeys(totals, 0)
            modes: list[tuple[str, Callable[[Case, Path], str]]] = [("api", run_api)]
            if args.cli:
                modes.append(("cli", lambda c, f: run_cli(c, f, build_dir)))
            for _ in range(args.cases):
                case = make_case(kind, rng)
                for mode, fn in modes:
                    counts["cases"] += 1
                    try:
                        counts[fn(case, folder)] += 1
                    except Hang:
                        counts["hangs"] += 1
                        failures.append(f"{kind}/{mode}: hang on {case.content[:200]!r}")
                    except BaseException as exc:  # noqa: BLE001 - counting is the point
                        if isinstance(exc, KeyboardInterrupt):
                            raise
                        counts["tracebacks"] += 1
                        failures.append(f"{kind}/{mode}: {type(exc).__name__}: {str(exc)[:300]} on "
                                        f"{case.content[:200]!r}")
            print(f"{kind:12s} " + "  ".join(f"{k} {v}" for k, v in counts.items()))
            for k in totals:
                totals[k] += counts[k]
    print(f"{'total':12s} " + "  ".join(f"{k} {v}" for k, v in totals.items())
          + f"  ({time.perf_counter() - t0:.1f} s)")
    for f in failures[:20]:
        print("  " + f)
    return 0 if totals["tracebacks"] == 0 and totals["hangs"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
