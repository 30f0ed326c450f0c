"""A per-test time limit, so that a test that blocks fails in minutes instead of eating CI's budget.

A pytest plugin (``pytest_plugins`` in ``conftest.py``). Each test (its setup, call and
teardown phases, each on its own clock) gets ``$ZMPGUARD_TEST_TIMEOUT`` seconds (default
:data:`DEFAULT_S`; ``0`` turns the guard off), or what its ``@pytest.mark.timeout(S)`` says.
Tests marked ``slow`` (the on-demand studies, which cold-compile talos3d or g1: 11-21 min of one
core under load) get ``$ZMPGUARD_SLOW_TEST_TIMEOUT`` seconds instead (default :data:`SLOW_S`).

Two layers, because a blocked test can be blocked in two ways:

* ``SIGALRM`` at the limit: the handler writes every thread's stack to stderr and raises
  :class:`TestTimeout` in the main thread. Blocking waits in Python (locks, sockets,
  ``subprocess.wait``, ``time.sleep``) are interrupted by a signal, so the test fails with its
  traceback and the run goes on.
* ``faulthandler.dump_traceback_later(limit + GRACE_S, exit=True)``: if the main thread is
  stuck where no signal handler can run (inside a C call that retries on EINTR), the stacks
  are written and the process ends. The run fails, but in minutes and saying where it hung.

Why not the ``pytest-timeout`` package: the project keeps its test dependencies to pytest,
hypothesis and the independent oracles, and this is thirty lines.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
from typing import Iterator

import pytest

__all__ = ["DEFAULT_S", "GRACE_S", "SLOW_S", "TestTimeout", "limit_for"]

#: seconds a test phase may take (the slowest default-tier test takes about a minute here)
DEFAULT_S = 600.0
#: seconds a phase of a ``slow`` test may take (a cold talos3d or g1 compile under load is over 600)
SLOW_S = 3600.0
#: seconds after the limit at which a test whose main thread cannot take the signal ends the run
GRACE_S = 60.0


class TestTimeout(Exception):
    """A test phase ran past its limit (``nodeid``, ``phase``, ``limit_s``)."""

    __test__ = False  # not a test class, whatever its name says

    def __init__(self, nodeid: str, phase: str, limit_s: float) -> None:
        self.nodeid, self.phase, self.limit_s = nodeid, phase, limit_s
        super().__init__(f"{nodeid}: {phase} ran past {limit_s:g} s (the stacks of every thread are on stderr); "
                         "find what it waits for, or mark it @pytest.mark.timeout(S) if it really needs longer")


def limit_for(item: pytest.Item) -> float:
    """The test's limit in seconds (0: no limit)."""
    mark = item.get_closest_marker("timeout")
    if mark is not None and mark.args:
        return float(mark.args[0])
    limit = float(os.environ.get("ZMPGUARD_TEST_TIMEOUT", DEFAULT_S))
    if limit > 0 and item.get_closest_marker("slow") is not None:
        return max(limit, float(os.environ.get("ZMPGUARD_SLOW_TEST_TIMEOUT", SLOW_S)))
    return limit


def _guarded(item: pytest.Item, phase: str) -> Iterator[None]:
    limit = limit_for(item)
    usable = (limit > 0 and hasattr(signal, "SIGALRM")
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield
        return

    def on_alarm(signum, frame):  # noqa: ARG001 - the signal handler's signature
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        raise TestTimeout(item.nodeid, phase, limit)

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    faulthandler.dump_traceback_later(limit + GRACE_S, exit=True)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        faulthandler.cancel_dump_traceback_later()
        signal.signal(signal.SIGALRM, old)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Iterator[None]:
    yield from _guarded(item, "setup")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Iterator[None]:
    yield from _guarded(item, "call")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item: pytest.Item) -> Iterator[None]:
    yield from _guarded(item, "teardown")
