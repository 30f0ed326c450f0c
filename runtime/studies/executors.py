"""Where batch studies run: any :class:`concurrent.futures.Executor`, chosen by name.

Studies (:mod:`zmpguard.runtime.margins`, :mod:`zmpguard.runtime.montecarlo`)
split their work into tasks, each of which runs many compiled trajectories, and
hand the tasks to an executor. Results are collected by task index, never by
order of completion, so every executor gives the same numbers.

Specs accepted by :func:`open_executor`:

- ``serial``: in this process, one task after the other (:class:`SerialExecutor`);
- ``threads``: a thread pool (the compiled calls release the GIL);
- ``processes``: a process pool (``spawn``: fresh interpreters that open the
  build from its folder, see :func:`zmpguard.runtime.library.unpickle_build`;
  single-threaded BLAS/OpenMP, :data:`WORKER_ENV`);
- ``dask`` or ``dask=ADDRESS``: a Dask ``distributed`` client, on a local
  cluster of ``workers`` single-threaded worker processes, or on the scheduler at
  ``ADDRESS`` (e.g. ``tcp://10.0.0.5:8786``); needs ``pip install 'zmpguard[dask]'``.

Security. A Dask scheduler runs whatever code a connected client sends it, so
the local cluster zmpguard starts is reachable only with credentials: it
listens on 127.0.0.1 over TLS with a certificate made for this run only
(``distributed.security.Security.temporary()``; needs ``cryptography``), and a
client without it is refused. The security of ``dask=ADDRESS`` is that
scheduler's: zmpguard connects as Dask's configuration says (``distributed.comm.tls``
in ``~/.config/dask`` or ``DASK_DISTRIBUTED__COMM__...``); anyone who can reach an
unsecured ``tcp://`` scheduler can run code on its workers, so use ``tls://`` with
credentials across machines. Dask's own log lines (worker start-up, INFO) are
kept below WARNING.

Lost workers. A process worker killed meanwhile (out of memory, ``kill -9``)
loses only the tasks it held: :func:`run_tasks` keeps every finished result and
runs the lost tasks again on fresh workers, up to :data:`RETRIES` times, then
names the tasks it could not finish. Process workers watch their parent and
exit when it dies, so none run on after a killed study.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import BrokenExecutor, Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from typing import Any, Callable, Iterator, Sequence, TypeVar

from zmpguard.runtime.errors import ExecutorError

__all__ = ["SerialExecutor", "EXECUTOR_KINDS", "parse_executor", "open_executor", "run_tasks", "default_chunk", "WORKER_ENV",
           "MAX_WORKERS", "RETRIES", "max_workers"]

log = logging.getLogger(__name__)

T = TypeVar("T")

#: seconds to wait for a Dask scheduler before giving up
_CONNECT_S = 20

#: the executor kinds :func:`open_executor` knows
EXECUTOR_KINDS = ("serial", "threads", "processes", "dask")

#: the most workers of a remote Dask scheduler's tasks (``--workers`` only sizes them there)
MAX_WORKERS = 1024
#: how often a task lost with its worker process is run again
RETRIES = 2


def max_workers() -> int:
    """The most local workers (threads, processes, local Dask workers): 4 per core. Each
    process worker is an interpreter of about 150 MB with a build loaded, so 4 per core
    already oversubscribes; more would only cost memory and start-up time."""
    return 4 * (os.cpu_count() or 1)


#: set in the environment of process workers (unless already set): every worker is one
#: single-threaded trajectory runner, so thread pools of BLAS/OpenMP in each would only
#: oversubscribe the cores (Dask's nanny sets the same for its workers)
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _worker_env() -> Iterator[None]:
    """:data:`WORKER_ENV` in ``os.environ`` for the duration (a spawned child copies it)."""
    added = {k: v for k, v in WORKER_ENV.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _watch_parent(parent: int, period_s: float = 1.0) -> None:
    """In a worker process: exit at once when the parent ``parent`` is gone (killed with
    ``kill -9``, out of memory), instead of computing on for nobody."""

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, name="zmpguard-parent-watch", daemon=True).start()


class _WorkerPool(ProcessPoolExecutor):
    """A spawn process pool whose workers start with :data:`WORKER_ENV` and exit with their parent."""

    def __init__(self, max_workers: int, mp_context: Any) -> None:
        super().__init__(max_workers=max_workers, mp_context=mp_context, initializer=_watch_parent,
                         initargs=(os.getpid(),))

    def _spawn_process(self) -> None:  # the one place a worker process starts
        with _worker_env():
            super()._spawn_process()  # type: ignore[misc]


class _RenewingPool(Executor):
    """A :class:`_WorkerPool` that starts a fresh pool when a worker died and broke the old one,
    so the tasks it lost can be submitted again (:func:`run_tasks`)."""

    def __init__(self, workers: int) -> None:
        self._workers = workers
        self._lock = threading.Lock()
        self._pool = self._new()
        self.renewals = 0

    def _new(self) -> ProcessPoolExecutor:
        ctx = multiprocessing.get_context("spawn")
        if hasattr(ProcessPoolExecutor, "_spawn_process"):
            return _WorkerPool(self._workers, ctx)
        return ProcessPoolExecutor(max_workers=self._workers, mp_context=ctx, initializer=_watch_parent,
                                   initargs=(os.getpid(),))

    def renew(self) -> None:
        """Replace a broken pool (its lost tasks fail with ``BrokenProcessPool``)."""
        with self._lock:
            if getattr(self._pool, "_broken", False):
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._new()
                self.renewals += 1

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> "Future[T]":  # type: ignore[override]
        with self._lock:
            pool = self._pool
        return pool.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


class SerialExecutor(Executor):
    """Runs each task at ``submit``, in the calling thread (the reference for the others)."""

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> "Future[T]":  # type: ignore[override]
        fut: Future[T] = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # the future carries it, as a pool's would
            fut.set_exception(exc)
        return fut


def parse_executor(spec: str) -> tuple[str, str | None]:
    """Split ``"dask=tcp://host:8786"`` into ``("dask", "tcp://host:8786")``; check the kind."""
    kind, _, address = str(spec).partition("=")
    kind = kind.strip().lower()
    if kind not in EXECUTOR_KINDS:
        raise ExecutorError(f"unknown executor {spec!r}; choose serial, threads, processes, dask or dask=ADDRESS",
                            spec)
    if address and kind != "dask":
        raise ExecutorError(f"only dask takes an address ({spec!r}); write dask=ADDRESS", spec)
    return kind, (address.strip() or None)


@contextlib.contextmanager
def open_executor(spec: str = "serial", workers: int = 2) -> Iterator[Executor]:
    """An executor for ``spec`` (see the module docstring) with ``workers`` workers,
    shut down (and a local Dask cluster closed) on exit."""
    kind, address = parse_executor(spec)
    workers = int(workers)
    if workers < 1:
        raise ExecutorError(f"--workers must be >= 1, found {workers}", spec)
    cap = MAX_WORKERS if address else max_workers()
    if workers > cap and kind != "serial":
        raise ExecutorError(f"--workers {workers} is more than {cap} ({'the most tasks a remote scheduler is given' if address else f'4 per core on this machine of {os.cpu_count()} cores; each process worker is an interpreter of about 150 MB'}); "
                            f"pass --workers {min(cap, 2 * (os.cpu_count() or 1))} or fewer", spec)
    if kind == "serial":
        yield SerialExecutor()
    elif kind == "threads":
        with ThreadPoolExecutor(max_workers=workers) as ex:
            yield ex
    elif kind == "processes":
        # spawn: fresh interpreters (no inherited threads or loaded libraries); each
        # opens the build once from the folder its pickle names
        ex = _RenewingPool(workers)
        try:
            yield ex
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
    else:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError("the dask executor needs Dask: pip install 'zmpguard[dask]' "
                                "(or 'dask[distributed]')", spec) from None
        with _quiet_dask():
            if address:
                try:
                    client = Client(address, timeout=_CONNECT_S)
                except (Exception, MemoryError) as exc:  # noqa: BLE001 - a foreign server can answer anything
                    what = ("its reply is not Dask's (it claimed a message too large to hold)"
                            if isinstance(exc, MemoryError) else _short(exc))
                    raise ExecutorError(f"cannot reach a Dask scheduler at {address}: {what}; check the address "
                                        "and that `dask scheduler` runs there", spec) from None
                try:
                    yield client.get_executor()
                finally:
                    client.close()
            else:
                security = _temporary_security(spec)
                with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1", protocol="tls://", security=security,
                                  silence_logs=logging.WARNING) as cluster, \
                        Client(cluster, security=security) as client:
                    yield client.get_executor()


def _short(exc: BaseException) -> str:
    """An exception as a few words of one line (a foreign server's reply can be long)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 160 else text[:157] + "..."


def _temporary_security(spec: str) -> Any:
    """TLS credentials made for this cluster only (a self-signed certificate, in memory):
    the scheduler and workers require them of every client."""
    from distributed.security import Security

    try:
        return Security.temporary()
    except ImportError:
        raise ExecutorError("the local Dask cluster needs the cryptography package for its TLS credentials: "
                            "pip install 'zmpguard[dask]' (or cryptography)", spec) from None


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's loggers at WARNING for the duration (its INFO start-up lines would fill stderr,
    also under --json); workers inherit the level through the environment."""
    names = ("distributed", "dask")
    old = {n: logging.getLogger(n).level for n in names}
    env = {"DASK_LOGGING__DISTRIBUTED": "warning"}
    added = {k: v for k, v in env.items() if k not in os.environ}
    os.environ.update(added)
    for n in names:
        if logging.getLogger(n).getEffectiveLevel() < logging.WARNING:
            logging.getLogger(n).setLevel(logging.WARNING)
    try:
        yield
    finally:
        for n, level in old.items():
            logging.getLogger(n).setLevel(level)
        for k in added:
            os.environ.pop(k, None)


def default_chunk(n_items: int, workers: int, per_worker: int = 4, at_least: int = 1) -> int:
    """Items per task: about ``per_worker`` tasks per worker (balance) but at least ``at_least`` items."""
    return max(at_least, -(-int(n_items) // max(1, int(workers) * per_worker)))


def run_tasks(
    executor: Executor | None,
    fn: Callable[..., T],
    tasks: Sequence[tuple[Any, ...]],
    progress: Callable[[int, int], None] | None = None,
) -> list[T]:
    """``[fn(*args) for args in tasks]`` on ``executor`` (None: serial), in task order.

    Every task is submitted at once; ``progress(done, total)`` is called as tasks
    complete (in whatever order they do). A task's exception is raised here.
    """
    ex = executor if executor is not None else SerialExecutor()
    total = len(tasks)
    t0 = time.perf_counter()
    out: list[Any] = [None] * total
    done = 0
    pending = list(range(total))
    for attempt in range(RETRIES + 1):
        futures = {ex.submit(fn, *tasks[i]): i for i in pending}
        lost: list[int] = []
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                out[i] = fut.result()
            except BrokenExecutor:  # its worker died (killed, out of memory): the task is lost, not failed
                lost.append(i)
                continue
            done += 1
            if progress is not None:
                progress(done, total)
        if not lost:
            break
        renew = getattr(ex, "renew", None)
        if renew is None or attempt == RETRIES:
            raise ExecutorError(
                f"{len(lost)} of {total} tasks were lost: a worker process died (killed, or out of memory) "
                f"{'and the pool cannot be restarted' if renew is None else f'{attempt + 1} times'}; {done} "
                f"finished; lost: {', '.join(map(str, sorted(lost)[:10]))}{' ...' if len(lost) > 10 else ''}; "
                "run with fewer --workers or a smaller batch, or check the memory")
        log.warning("a worker process died: running %d lost task(s) again on fresh workers (%d kept)",
                    len(lost), done)
        renew()
        pending = sorted(lost)
    log.debug("%d tasks in %.2f s", total, time.perf_counter() - t0)
    return out
