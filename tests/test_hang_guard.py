"""The per-test time limit (tests/hang_guard.py): a blocked test fails with its stacks and the run goes on."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def _run(tmp_path: Path, body: str, limit: str) -> subprocess.CompletedProcess:
    (tmp_path / "conftest.py").write_text(f"import sys\nsys.path.insert(0, {str(HERE)!r})\npytest_plugins = ['hang_guard']\n")
    (tmp_path / "test_blocked.py").write_text(textwrap.dedent(body))
    env = {**os.environ, "ZMPGUARD_TEST_TIMEOUT": limit}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                           str(tmp_path)], capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)


@pytest.mark.heavy
def test_a_blocked_test_fails_and_the_next_one_runs(tmp_path):
    r = _run(tmp_path, """
        import socket, threading, time
        import pytest

        def test_waits_on_a_socket():
            a, b = socket.socketpair()
            a.recv(1)  # nobody ever sends

        def test_waits_on_a_lock():
            lock = threading.Lock()
            lock.acquire()
            lock.acquire()

        @pytest.mark.timeout(0)
        def test_unlimited_by_its_mark():
            time.sleep(1.5)

        def test_after():
            assert True
    """, "1")
    out = r.stdout + r.stderr
    assert r.returncode == 1, out
    assert "2 failed, 2 passed" in out, out
    assert "test_waits_on_a_socket: call ran past 1 s" in out and "test_waits_on_a_lock: call ran past 1 s" in out, out
    assert "Thread 0x" in out or "Current thread" in out, out  # every thread's stack was written


def test_the_guard_is_off_with_zero(tmp_path):
    r = _run(tmp_path, """
        import time

        def test_sleeps():
            time.sleep(1.5)
    """, "0")
    assert r.returncode == 0 and "1 passed" in r.stdout, r.stdout + r.stderr


def test_slow_tests_get_the_slow_limit(tmp_path):
    # a slow study may cold-compile a big robot for longer than the default tier's limit
    r = _run(tmp_path, """
        import time
        import pytest

        @pytest.mark.slow
        def test_slow_study():
            time.sleep(1.5)

        def test_default_tier():
            time.sleep(1.5)
    """, "1")
    out = r.stdout + r.stderr
    assert r.returncode == 1 and "1 failed, 1 passed" in out, out
    assert "test_default_tier: call ran past 1 s" in out and "test_slow_study: call ran past" not in out, out
