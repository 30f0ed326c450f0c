"""One convention for where a command writes (cli/common.py): ``--out DIR`` is always a
folder, ``-o/--output FILE`` always the one file a command writes; the earlier ``--out FILE``
of the one-file commands still works, hidden."""

from __future__ import annotations

import click
import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main


def _commands() -> list[tuple[str, click.Command]]:
    ctx = click.Context(main)
    out = []
    for name in main.list_commands(ctx):
        cmd = main.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            out += [(f"{name} {sub}", cmd.get_command(ctx, sub)) for sub in cmd.list_commands(ctx)]
        else:
            out.append((name, cmd))
    return out


@pytest.mark.parametrize("name, cmd", _commands(), ids=[n for n, _ in _commands()])
def test_out_is_a_folder_and_output_a_file(name, cmd):
    for p in cmd.params:
        if not isinstance(p, click.Option) or p.hidden:
            continue
        if "--out" in p.opts:
            assert isinstance(p.type, click.Path) and not p.type.file_okay and "-o" not in p.opts, name
        if "-o" in p.opts or "--output" in p.opts:
            assert set(p.opts) == {"-o", "--output"}, (name, p.opts)
            assert isinstance(p.type, click.Path) and not p.type.dir_okay, name


def test_the_earlier_out_file_spelling_still_works(tmp_path):
    target = tmp_path / "s.yaml"
    r = CliRunner().invoke(main, ["scenario", "init", "single_joint", "--out", str(target), "--json"])
    assert r.exit_code == 0 and target.is_file(), r.output
    again = tmp_path / "t.yaml"
    r = CliRunner().invoke(main, ["scenario", "init", "single_joint", "--output", str(again), "--json"])
    assert r.exit_code == 0 and again.is_file(), r.output
    r = CliRunner().invoke(main, ["scenario", "init", "single_joint"])
    assert r.exit_code == 2 and "-o' / '--output" in r.output
