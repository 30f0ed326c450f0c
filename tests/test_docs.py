"""The documentation site (``mkdocs.yml``, ``docs/``) and the README.

* The site builds with warnings as errors (``mkdocs build --strict``: broken links and
  anchors, pages left out of the navigation, docstrings mkdocstrings cannot read), in a
  temporary folder; skipped where MkDocs is not installed (``pip install '.[docs]'``).
* Every fenced code block says what it is: ``python``, ``bash`` and ``yaml`` blocks are
  checked here, everything else (``text``, ``c``, ``json``) is output or an excerpt and is
  marked as such by its tag. An untagged block fails, naming the page and line.
* ``bash`` blocks: every ``zmpguard`` command names a real command, and its options and
  arguments parse with that command's own click parser (a renamed option fails here).
* ``python`` blocks compile; each is run by a test (the plug-in loop by
  ``tests/test_validate.py``, the others here in a fresh namespace).
* ``yaml`` blocks parse.
"""

from __future__ import annotations

import ast
import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import click
import pytest
import yaml

from zmpguard.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
#: fence tags: checked here (python, bash, yaml) or output and excerpts (the rest)
TAGS = {"python", "bash", "yaml", "text", "c", "json"}
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.S | re.M)
#: python blocks run elsewhere (a marker string in the block -> the test that runs it)
RUN_ELSEWHERE = {"Controller(build, sc": "tests/test_validate.py::test_docs_plug_in_example_runs_and_never_fails_at_rest"}


def _blocks(lang: str | None = None) -> list[tuple[str, int, str, str]]:
    """``(page, line, tag, body)`` of every fenced block (of one tag)."""
    out = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            tag = m.group(1).strip()
            if lang is None or tag == lang:
                out.append((str(page.relative_to(ROOT)), text.count("\n", 0, m.start()) + 1, tag, m.group(2)))
    return out


def _id(block: tuple[str, int, str, str]) -> str:
    return f"{block[0]}:{block[1]}"


def test_every_code_block_says_what_it_is():
    bad = [f"{p}:{n}: ```{tag}" for p, n, tag, _ in _blocks() if tag not in TAGS]
    assert not bad, ("tag each block: python, bash or yaml (checked by tests/test_docs.py) or text, c, json "
                     "(output, synopses and excerpts): " + "; ".join(bad))


def _zmpguard_commands(body: str) -> list[list[str]]:
    """The ``zmpguard ...`` invocations of a bash block (after ``&&``, ``;``, with ``.venv/bin/``)."""
    out = []
    for line in body.replace("\\\n", " ").splitlines():
        lex = shlex.shlex(line, posix=True, punctuation_chars=True)
        lex.whitespace_split, lex.commenters = True, "#"
        words: list[str] = []
        for w in [*lex, ";"]:
            if w in (";", "&&", "||", "|", "&"):
                if words and Path(words[0]).name == "zmpguard":
                    out.append(words[1:])
                words = []
            else:
                words.append(w)
    return out


def _parse(args: list[str]) -> None:
    """Resolve the (sub)command and parse its options with click's own parser (no type
    conversion, so files that do not exist here are fine); raise on an unknown command or
    option or a missing value."""
    cmd: click.Command = main
    args = list(args)
    ctx = click.Context(cmd, info_name="zmpguard")
    while isinstance(cmd, click.Group):
        opts, rest, _ = cmd.make_parser(ctx).parse_args(list(args))
        if not rest:
            return
        sub = cmd.get_command(ctx, rest[0])
        if sub is None:
            raise click.UsageError(f"no command {rest[0]!r} in {ctx.info_name}")
        args = args[args.index(rest[0]) + 1:]
        cmd, ctx = sub, click.Context(sub, info_name=rest[0], parent=ctx)
    cmd.make_parser(ctx).parse_args(args)


@pytest.mark.parametrize("block", _blocks("bash"), ids=_id)
def test_bash_blocks_name_real_commands_and_options(block):
    page, line, _, body = block
    for args in _zmpguard_commands(body):
        try:
            _parse(args)
        except click.ClickException as exc:
            pytest.fail(f"{page}:{line}: zmpguard {shlex.join(args)}: {exc.format_message()}")


def test_the_checks_refuse_a_wrong_option_and_command():
    _parse(["simulate", "humanoid8", "--scenario", "x.yaml", "--json"])
    _parse(["scenario", "init", "humanoid8", "-o", "s.yaml"])
    with pytest.raises(click.NoSuchOption):
        _parse(["simulate", "humanoid8", "--no-such-option"])
    with pytest.raises(click.UsageError):
        _parse(["no-such-command"])
    assert _zmpguard_commands("python3 -m venv .venv && .venv/bin/zmpguard demo --out out/demo  # a comment") == [
        ["demo", "--out", "out/demo"]]
    assert _zmpguard_commands("zmpguard robustness h8 --perturb 'delay=5ms;wrench'; zmpguard robots") == [
        ["robustness", "h8", "--perturb", "delay=5ms;wrench"], ["robots"]]


def test_the_readme_quickstart_is_the_two_commands():
    """The README's Quickstart keeps the demo and the test commands, which must work on a fresh machine."""
    bodies = [b for p, _, _, b in _blocks("bash") if p == "README.md"]
    assert "python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/zmpguard demo --out out/demo\n" in bodies
    assert ("python3 -m venv .venv && .venv/bin/pip install '.[test]' && .venv/bin/python -m pytest -q tests\n"
            in bodies)


@pytest.mark.parametrize("block", _blocks("yaml"), ids=_id)
def test_yaml_blocks_parse(block):
    assert yaml.safe_load(block[3]) is not None


@pytest.mark.parametrize("block", _blocks("python"), ids=_id)
def test_python_blocks_compile(block):
    ast.parse(block[3], filename=_id(block))


#: python blocks that take more than a few seconds (rendering an animation): the slow tier runs them
#: blocks run on demand only: an animation, and anything on talos3d (its cold compile takes minutes: 11-21 min
#: of one core under load here, more than the whole CI tier's budget)
SLOW_BLOCKS = ("animate(", 'load_build("talos3d")')


@pytest.mark.build
@pytest.mark.parametrize("block", [
    pytest.param(b, marks=[pytest.mark.slow] if any(k in b[3] for k in SLOW_BLOCKS) else [], id=_id(b))
    for b in _blocks("python") if not any(k in b[3] for k in RUN_ELSEWHERE)])
def test_python_blocks_run(block, tmp_path, monkeypatch):
    """Each block runs as written, in a fresh namespace, in an empty folder (it may write files)."""
    monkeypatch.chdir(tmp_path)
    exec(compile(block[3], _id(block), "exec"), {"__name__": "docs_block"})


def test_python_blocks_run_elsewhere_exist():
    """Each block run by another test is still there, once (the other test finds it by the same marker)."""
    for marker in RUN_ELSEWHERE:
        assert sum(marker in b for _, _, _, b in _blocks("python")) == 1, marker


@pytest.mark.docs
@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None,
                    reason="MkDocs is not installed (pip install '.[docs]'): the site is not built")
def test_site_builds_with_warnings_as_errors(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-f", str(ROOT / "mkdocs.yml"),
                           "-d", str(tmp_path / "site")], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    html = (tmp_path / "site" / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    for command in main.commands:  # the CLI reference is generated from click: every command is there
        assert f"zmpguard {command}" in html, command
    api = (tmp_path / "site" / "reference" / "api" / "index.html").read_text(encoding="utf-8")
    assert "Controller" in api and "load_description" in api


def test_the_api_reference_lists_every_runtime_module():
    """Every module of ``zmpguard.runtime`` (the stage layout: ``runtime/<stage>/<name>.py``) has
    its section in the API reference, so a module a helper adds is documented when it lands."""
    root = Path(__file__).resolve().parents[1]
    api = (root / "docs" / "reference" / "api.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"^::: (zmpguard\.[\w.]+)$", api, flags=re.M))
    modules = {"zmpguard.runtime." + ".".join(p.relative_to(root / "runtime").with_suffix("").parts)
               for p in (root / "runtime").rglob("*.py") if p.name != "__init__.py"}
    assert not modules - listed, f"add to docs/reference/api.md: {sorted(modules - listed)}"
    gone = [name for name in sorted(listed) if importlib.util.find_spec(name) is None]
    assert not gone, f"docs/reference/api.md names modules that do not exist: {gone}"


def test_every_command_is_shown_on_a_guide_page():
    """Each command and subcommand of the CLI appears as ``zmpguard <command>`` on a page of the
    guide (the generated reference aside), so a command a helper adds is explained where users read."""
    root = Path(__file__).resolve().parents[1]
    pages = "\n".join(p.read_text(encoding="utf-8") for p in (root / "docs").rglob("*.md")
                      if "reference" not in p.relative_to(root / "docs").parts)
    ctx = click.Context(main)
    names = []
    for c in main.list_commands(ctx):
        cmd = main.get_command(ctx, c)
        names.append(c)
        if isinstance(cmd, click.Group):
            names += [f"{c} {s}" for s in cmd.list_commands(ctx)]
    missing = [n for n in names if not re.search(rf"zmpguard {re.escape(n)}\b", pages)]
    assert not missing, f"no guide page shows: {missing}"
