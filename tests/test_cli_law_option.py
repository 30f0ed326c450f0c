"""``--law`` on ``zmpguard demo`` and ``zmpguard validate``: the run with invariance control takes the given law
(the scenario's otherwise), ``off`` is refused (the other run is nominal control already). The runs themselves are
replaced by a stub that records the scenario it was given (no simulation, no new build: the session's humanoid8)."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main


class _Seen(Exception):
    pass


@pytest.fixture()
def seen(monkeypatch):
    laws: list[str] = []

    def stub(build, sc, *args, **kwargs):
        laws.append(sc.controller.law)
        raise _Seen

    import zmpguard.runtime.contact.validate as V
    import zmpguard.runtime.studies.demo as D

    monkeypatch.setattr(D, "run_comparison", stub)
    monkeypatch.setattr(V, "validate", stub)
    return laws


@pytest.mark.parametrize("command", ["demo", pytest.param("validate", marks=pytest.mark.mujoco)])
def test_law_reaches_the_run_with_invariance_control(h8, push, seen, tmp_path, command):
    if command == "validate":
        pytest.importorskip("mujoco")
    args = [command] + (["--out", str(tmp_path)] if command == "demo" else ["humanoid8"])
    for extra, want in (([], "capture"), (["--law", "weighted"], "weighted"), (["--law", "nearest"], "nearest"),
                        (["--scenario", "one_leg_push_paper"], "weighted")):
        r = CliRunner().invoke(main, args + extra)
        assert isinstance(r.exception, _Seen), r.output
        assert seen[-1] == want
    assert push.controller.law == "capture"  # the bundled one_leg_push's law, with no extra argument
    r = CliRunner().invoke(main, args + ["--law", "off"])
    assert r.exit_code == 2 and "--law" in r.output and "Traceback" not in r.output
