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
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from typing import Any, Callable, Iterator, Sequence, TypeVar

from zmpguard.runtime.errors import ExecutorError

__all__ = ["SerialExecutor", "EXECUTOR_KINDS", "parse_executor", "open_executor", "run_tasks", "default_chunk", "WORKER_ENV"]

log = logging.getLogger(__name__)

T = TypeVar("T")

#: seconds to wait for a Dask scheduler before giving up
_CONNECT_S = 20

#: the executor kinds :func:`open_executor` knows
EXECUTOR_KINDS = ("serial", "threads", "processes", "dask")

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


class _WorkerPool(ProcessPoolExecutor):
    """A spawn process pool whose workers start with :data:`WORKER_ENV`."""

    def _spawn_process(self) -> None:  # the one place a worker process starts
        with _worker_env():
            super()._spawn_process()  # type: ignore[misc]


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
    if kind == "serial":
        yield SerialExecutor()
    elif kind == "threads":
        with ThreadPoolExecutor(max_workers=workers) as ex:
            yield ex
    elif kind == "processes":
        # spawn: fresh interpreters (no inherited threads or loaded libraries); each
        # opens the build once from the folder its pickle names
        pool = _WorkerPool if hasattr(ProcessPoolExecutor, "_spawn_process") else ProcessPoolExecutor
        with pool(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            yield ex
    else:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError("the dask executor needs Dask: pip install 'zmpguard[dask]' "
                                "(or 'dask[distributed]')", spec) from None
        if address:
            try:
                client = Client(address, timeout=_CONNECT_S)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {exc}; check the address "
                                    "and that `dask scheduler` runs there", spec) from None
            try:
                yield client.get_executor()
            finally:
                client.close()
        else:
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                              silence_logs=logging.WARNING) as cluster, Client(cluster) as client:
                yield client.get_executor()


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
    futures = {ex.submit(fn, *args): i for i, args in enumerate(tasks)}
    out: list[Any] = [None] * total
    done = 0
    for fut in as_completed(futures):
        out[futures[fut]] = fut.result()
        done += 1
        if progress is not None:
            progress(done, total)
    log.debug("%d tasks in %.2f s", total, time.perf_counter() - t0)
    return out
