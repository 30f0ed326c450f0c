"""Executors and a Build that travels to workers: pickling, cold workers, Dask."""

from __future__ import annotations

import multiprocessing
import os
import pickle
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from zmpguard.runtime.errors import ExecutorError
from zmpguard.runtime.executors import SerialExecutor, default_chunk, open_executor, parse_executor, run_tasks
from zmpguard.runtime.library import load_build
from zmpguard.runtime.margins import margin_map
from zmpguard.runtime.scenario import load_scenario


def _square(x: int) -> int:
    time.sleep(0.01 * (x % 3))  # finish out of order
    return x * x


def test_parse_and_run_tasks_in_order():
    assert parse_executor("dask=tcp://10.0.0.5:8786") == ("dask", "tcp://10.0.0.5:8786")
    assert parse_executor("Threads") == ("threads", None)
    with pytest.raises(ExecutorError, match="unknown executor"):
        parse_executor("gpu")
    with pytest.raises(ExecutorError, match="only dask takes an address"):
        parse_executor("threads=4")
    seen = []
    with open_executor("threads", 3) as ex:
        out = run_tasks(ex, _square, [(i,) for i in range(10)], progress=lambda d, n: seen.append((d, n)))
    assert out == [i * i for i in range(10)] and seen[-1] == (10, 10) and len(seen) == 10
    assert run_tasks(SerialExecutor(), _square, [(3,)]) == [9]
    with pytest.raises(ZeroDivisionError):
        run_tasks(SerialExecutor(), lambda: 1 / 0, [()])
    assert default_chunk(128, 2) == 16 and default_chunk(3, 2) == 1 and default_chunk(100, 2, at_least=20) == 20


def test_build_pickles_by_key_and_path(h8):
    blob = pickle.dumps(h8)
    assert len(blob) < 50_000  # the key, the folder and the description, not a library
    b = pickle.loads(blob)
    assert (b.path, b.key, b.backend) == (h8.path, h8.key, h8.backend)
    assert pickle.loads(blob) is b  # opened once per process
    x = np.zeros(h8.n)
    assert np.array_equal(b.function("com")(x), h8.function("com")(x))


def _count_compiles(log: str) -> None:
    """Worker initializer: record every compile of this process in ``log``."""
    import zmpguard.codegen.build as cb

    original = cb.compile

    def counting(*args, **kwargs):
        with open(log, "a") as f:
            f.write(f"{os.getpid()}\n")
        return original(*args, **kwargs)

    cb.compile = counting


def _open_cold(blob: bytes, gate: str, n: int) -> tuple[str, str, int]:
    """Wait until ``n`` workers hold a task (so each opens the build cold), then unpickle it."""
    Path(gate, str(os.getpid())).touch()
    t0 = time.monotonic()
    while len(os.listdir(gate)) < n and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    b = pickle.loads(blob)
    return str(b.path), str(b.key), os.getpid()


# on demand: four cold interpreters (42 s under load); one compile per key among concurrent builders stays in
# the CI tier through test_seams::test_concurrent_cold_builders_compile_once and test_build::test_concurrent_builders
@pytest.mark.slow
def test_cold_process_workers_build_once(tmp_path, monkeypatch):
    # the sender's folder does not exist on the workers (as on another machine): each of
    # 4 cold workers must find or make the build in its own root, and the cache lets one compile
    sender = load_build("single_joint", build_root=tmp_path / "sender")
    blob = pickle.dumps(sender)
    shutil.rmtree(sender.path)
    monkeypatch.setenv("ZMPGUARD_BUILD_DIR", str(tmp_path / "worker"))
    log, gate = tmp_path / "compiles.log", tmp_path / "gate"
    gate.mkdir()
    log.touch()
    with ProcessPoolExecutor(4, mp_context=multiprocessing.get_context("spawn"), initializer=_count_compiles,
                             initargs=(str(log),)) as ex:
        got = list(ex.map(_open_cold, [blob] * 4, [str(gate)] * 4, [4] * 4))
    assert len({pid for _, _, pid in got}) == 4
    assert {(p, k) for p, k, _ in got} == {(str(tmp_path / "worker" / sender.path.name), sender.key)}
    compiles = log.read_text().split()
    assert len(compiles) == 1, f"{len(compiles)} of 4 cold workers compiled the same build"


def test_dask_local_cluster_equals_serial(h8):
    pytest.importorskip("distributed")
    sc = load_scenario("one_leg_push", h8.joint_names, h8.point_names, tuple(h8.support))
    kw = dict(points=["shoulder"], n_directions=2, laws=["weighted"], tol=5.0, chunk=1)
    ref = margin_map(h8, sc, executor=SerialExecutor(), **kw)
    with open_executor("dask", 2) as ex:
        got = margin_map(h8, sc, executor=ex, **kw)
    assert [m.to_dict() for m in got.margins] == [m.to_dict() for m in ref.margins]
    assert got.tasks == 2


def test_studies_bench_section(h8):
    from zmpguard.bench import SECTIONS
    from zmpguard.bench.studies import measure_studies

    assert "studies" in SECTIONS and not SECTIONS["studies"].default  # on demand: it starts process pools
    sc = load_scenario("one_leg_push", h8.joint_names, h8.point_names, tuple(h8.support))
    R = measure_studies(h8, sc, samples=30, pairs=1, task_samples=3, repeats=1)
    # ratios of CPU times (never asserted against a target here: timings are the bench's job)
    for k in ("trajectory_overhead", "lean_overhead", "simulate_overhead", "vs_unpushed_call"):
        lo, hi = R[f"study_{k}_spread"]
        assert 0 < lo <= R[f"study_{k}"] <= hi < 100
    assert R["study_tasks"] == 2 and R["study_s_per_1000"] == pytest.approx(
        1000 * R["study_wall_2_workers"]["median"] / 30)
    assert R["study_workers_used_2"] in (1, 2) and R["study_cpu_per_trajectory_2_ms"]["median"] > 0
    assert R["study_speedup_2v1"] == pytest.approx(R["study_wall_1_worker"]["median"]
                                                   / R["study_wall_2_workers"]["median"])


def _env_of_worker(name: str) -> str | None:
    import os

    return os.environ.get(name)


def test_process_workers_run_single_threaded_blas(monkeypatch):
    from zmpguard.runtime.executors import WORKER_ENV

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with open_executor("processes", 1) as ex:
        got = ex.submit(_env_of_worker, "OPENBLAS_NUM_THREADS").result()
    import os

    assert got == WORKER_ENV["OPENBLAS_NUM_THREADS"] == "1" and "OPENBLAS_NUM_THREADS" not in os.environ
