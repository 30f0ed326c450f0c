"""Issue 29, the executors: the local Dask cluster needs its TLS credentials, Dask's INFO
lines stay off stderr, a killed process worker loses no finished result, workers die
with their parent, and --workers is bounded up front."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main
from zmpguard.runtime.errors import ExecutorError


def _square_or_die(i: int, marker: str) -> int:
    """Task ``i``: task 3 kills its own worker the first time it runs (a stand-in for the
    OOM killer or kill -9); every task returns ``i * i``."""
    if i == 3 and not os.path.exists(marker):
        Path(marker).write_text("killed once")
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.05)
    return i * i


def _always_die(i: int) -> int:
    os.kill(os.getpid(), signal.SIGKILL)
    return i


@pytest.mark.heavy
def test_killed_worker_keeps_finished_results_and_reruns_the_lost(tmp_path):
    from zmpguard.runtime.executors import open_executor, run_tasks

    seen = []
    with open_executor("processes", 2) as ex:
        out = run_tasks(ex, _square_or_die, [(i, str(tmp_path / "m")) for i in range(8)],
                        progress=lambda d, n: seen.append(d))
        assert ex.renewals >= 1
    assert out == [i * i for i in range(8)]
    assert seen == list(range(1, 9))  # each task counted once


@pytest.mark.heavy
def test_a_task_that_always_kills_its_worker_is_named(tmp_path):
    from zmpguard.runtime.executors import RETRIES, open_executor, run_tasks

    with open_executor("processes", 1) as ex:
        with pytest.raises(ExecutorError) as ei:
            run_tasks(ex, _always_die, [(0,)])
    msg = str(ei.value)
    assert "1 of 1 tasks were lost" in msg and f"{RETRIES + 1} times" in msg and "\n" not in msg


@pytest.mark.heavy
def test_workers_exit_when_the_parent_is_killed(tmp_path):
    pidfile = tmp_path / "worker.pid"
    script = textwrap.dedent(f"""
        import os, signal, sys, time
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from zmpguard.runtime.executors import open_executor
        import test_harden_executors as t
        with open_executor("processes", 1) as ex:
            ex.submit(t._write_pid_and_sleep, {str(pidfile)!r})
            while not os.path.exists({str(pidfile)!r}):
                time.sleep(0.05)
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    subprocess.run([sys.executable, "-c", script], timeout=60)
    pid = int(pidfile.read_text())
    for _ in range(100):  # the watch polls once a second
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(pid, signal.SIGKILL)
        pytest.fail("the worker ran on after its parent was killed")


def _write_pid_and_sleep(path: str) -> None:
    Path(path).write_text(str(os.getpid()))
    time.sleep(120)


@pytest.mark.parametrize("spec", ["processes", "threads", "dask"])
def test_workers_bounded_up_front(spec):
    from zmpguard.runtime.executors import max_workers, open_executor

    with pytest.raises(ExecutorError, match="--workers 10000 is more than"):
        with open_executor(spec, 10000):
            pass
    assert max_workers() == 4 * (os.cpu_count() or 1)


def test_cli_workers_bound_is_one_line():
    r = CliRunner().invoke(main, ["margins", "single_joint", "--workers", "10000"])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "--workers" in lines[0]


_INTRUDER = textwrap.dedent("""
    import os, sys
    from pathlib import Path
    from distributed import Client
    address, marker = sys.argv[1], sys.argv[2]
    try:
        c = Client(address, timeout=3)
    except Exception as exc:  # refused: what the test wants
        print("refused:", type(exc).__name__, str(exc)[:200])
        sys.exit(0)
    c.run(lambda: Path(marker).write_text(str(os.getpid())))
    print("connected")
""")


@pytest.mark.timeout(300)
@pytest.mark.heavy
def test_local_dask_cluster_requires_credentials(tmp_path):
    """Another local process without the run's credentials cannot run code on the cluster,
    over tls:// or tcp://. It is a separate interpreter (what an intruder is); whether it is
    refused at once or its handshake never completes, what counts is that its code never ran."""
    pytest.importorskip("distributed")
    pytest.importorskip("cryptography")

    from zmpguard.runtime.executors import open_executor

    with open_executor("dask", 1) as ex:
        addr = ex._client.scheduler.address
        assert addr.startswith("tls://127.0.0.1:")
        assert ex.submit(pow, 3, 2).result(timeout=30) == 9
        for plain in (addr, addr.replace("tls://", "tcp://")):
            marker = tmp_path / f"ran-{plain.split(':')[0]}"
            try:
                r = subprocess.run([sys.executable, "-c", _INTRUDER, plain, str(marker)],
                                   capture_output=True, text=True, timeout=60)
                said = r.stdout + r.stderr
            except subprocess.TimeoutExpired:
                said = "(its connection never completed in 60 s)"
            assert not marker.exists(), f"a client without credentials ran code on {plain}: {said}"
            assert "connected" not in said, said


def test_dask_address_answered_by_a_non_dask_server():
    """A port answered by something else: one line naming the address, not 'out of memory'."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]

    def answer():
        try:
            conn, _ = srv.accept()
            conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 1000000000000\r\n\r\n" + b"x" * 4096)
            time.sleep(3)
            conn.close()
        except OSError:
            pass

    threading.Thread(target=answer, daemon=True).start()
    import zmpguard.runtime.executors as exmod
    from zmpguard.runtime.executors import open_executor

    old = exmod._CONNECT_S
    exmod._CONNECT_S = 3
    try:
        with pytest.raises(ExecutorError) as ei:
            with open_executor(f"dask=tcp://127.0.0.1:{port}", 1):
                pass
    finally:
        exmod._CONNECT_S = old
        srv.close()
    assert f"127.0.0.1:{port}" in str(ei.value) and "memory" not in str(ei.value)


@pytest.mark.slow
def test_dask_cli_prints_no_info_lines(tmp_path):
    """A study on the local cluster: stdout is the JSON, stderr holds no INFO line."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-m", "zmpguard.cli", "margins", "single_joint", "--executor", "dask",
                        "--workers", "1", "--directions", "2", "--tol", "2", "--json"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "INFO" not in r.stderr and "distributed" not in r.stderr, r.stderr
