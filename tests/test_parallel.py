"""Executors: every one gives the serial result, in input order, lazily, with errors raised."""

import itertools
import math
import time

import pytest

from toolwatch._errors import ToolwatchError
from toolwatch.parallel import (
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    get_executor,
)


def _slow_square(x: int) -> int:
    # later items finish first, so an executor yielding in completion order would fail
    time.sleep(0.002 * (8 - x % 8))
    return x * x


def _blas_threads(_):
    import numpy  # noqa: F401 - load BLAS as real work would (a worker may not have yet)
    from threadpoolctl import threadpool_info

    return sorted({pool["num_threads"] for pool in threadpool_info()})


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise ToolwatchError("item 3 is bad")
    return x


@pytest.fixture(scope="module")
def process_executor():
    with ProcessExecutor(n_workers=2) as ex:
        yield ex


@pytest.fixture(scope="module")
def dask_executor():
    with DaskExecutor(n_workers=2, processes=False) as ex:
        yield ex


@pytest.fixture(params=["serial", "processes", "dask"])
def executor(request, process_executor, dask_executor):
    return {"serial": SerialExecutor(), "processes": process_executor,
            "dask": dask_executor}[request.param]


@pytest.mark.parametrize("chunksize", [1, 3])
def test_results_in_input_order(executor, chunksize):
    items = list(range(23))
    got = list(executor.map(_slow_square, items, chunksize=chunksize))
    assert got == [x * x for x in items]


def test_progress_counts_every_item(executor):
    done = []
    out = list(executor.map(math.sqrt, range(10), chunksize=4, progress=done.append))
    assert len(out) == 10
    assert sum(done) == 10
    assert done == [4, 4, 2]


def test_error_of_fn_is_raised_with_its_message(executor):
    with pytest.raises(ToolwatchError, match="item 3 is bad"):
        list(executor.map(_fail_on_three, range(6)))


def test_items_are_pulled_lazily(process_executor):
    pulled = []

    def items():
        for i in itertools.count():
            pulled.append(i)
            yield i

    results = process_executor.map(_slow_square, items(), chunksize=2)
    first = [next(results) for _ in range(3)]
    assert first == [0, 1, 4]
    # bounded window: 2 chunks per worker, 2 workers, 2 items per chunk, plus one chunk
    assert len(pulled) <= (2 * 2 + 1) * 2
    results.close()


def test_process_workers_use_one_blas_thread(process_executor):
    assert list(process_executor.map(_blas_threads, [0, 1])) == [[1], [1]]


def test_dask_workers_use_one_blas_thread():
    import dask
    import distributed  # noqa: F401 - loads its configuration

    # Dask's nanny sets OMP/OPENBLAS_NUM_THREADS=1 for the processes it spawns; without
    # that, only toolwatch's worker plugin caps the workers' pools
    with dask.config.set({"distributed.nanny.pre-spawn-environ": {}}), \
            DaskExecutor(n_workers=1, processes=True) as ex:
        assert list(ex.map(_blas_threads, [0, 1])) == [[1], [1]]


def test_executor_reusable_across_maps(process_executor):
    assert list(process_executor.map(abs, [-1, -2])) == [1, 2]
    assert list(process_executor.map(abs, [-3])) == [3]


def test_get_executor_kinds():
    with get_executor("serial") as ex:
        assert isinstance(ex, SerialExecutor)
    with get_executor("processes", n_workers=2) as ex:
        assert isinstance(ex, ProcessExecutor)
        assert ex.n_workers == 2


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "threads"}, "unknown executor kind 'threads'"),
        ({"kind": "serial", "n_workers": 4}, "serial executor runs 1 worker"),
        ({"kind": "processes", "address": "tcp://h:1"}, "needs kind='dask'"),
        ({"kind": "processes", "n_workers": 0}, "n_workers must be a positive integer"),
        ({"kind": "dask", "address": "localhost:8786"}, "must look like tcp://HOST:PORT"),
    ],
)
def test_get_executor_bad_arguments(kwargs, message):
    with pytest.raises(ToolwatchError, match=message):
        get_executor(**kwargs)


def test_bad_chunksize():
    with pytest.raises(ToolwatchError, match="chunksize must be a positive integer, got 0"):
        list(SerialExecutor().map(abs, [1], chunksize=0))


def test_unreachable_scheduler_is_reported():
    with pytest.raises(ToolwatchError, match="cannot reach the Dask scheduler"):
        DaskExecutor("tcp://127.0.0.1:9", timeout=1.0)


def test_dask_executor_on_a_scheduler_address():
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                      dashboard_address=":0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        with get_executor("dask", address=cluster.scheduler_address) as ex:
            assert ex.n_workers == 2
            assert list(ex.map(_slow_square, range(5))) == [0, 1, 4, 9, 16]
        # the executor closed its client, not the cluster it did not start
        assert cluster.scheduler.status.name == "running"


def _sleep_10ms(x: int) -> int:
    time.sleep(0.01)
    return x


def test_auto_chunks_grow_to_the_task_time_and_keep_the_order(process_executor):
    """chunksize=None: one item first, then tasks of about task_seconds of work each."""
    sizes = []
    got = list(process_executor.map(_sleep_10ms, list(range(100)), progress=sizes.append))
    assert got == list(range(100))
    assert sum(sizes) == 100
    assert sizes[0] == 1
    # 0.25 s of 10 ms items is 25 per task, capped at a quarter of each worker's share
    cap = -(-100 // (4 * 2))
    assert max(sizes) == cap
    assert len(sizes) < 20  # one task per item would be 100


def test_chunk_sizer_rules():
    from toolwatch.parallel import MAX_AUTO_CHUNK, _ChunkSizer

    fixed = _ChunkSizer(7, 0.25, 2, 1000)
    fixed.record(7, 100.0)
    assert fixed.next() == 7
    auto = _ChunkSizer(None, 0.25, 2, None)
    assert auto.next() == 1
    auto.record(1, 5.0)  # a slow first item (worker start-up): stays at one
    assert auto.next() == 1
    auto.record(1, 0.001)  # then fast items: grows at most fourfold per task
    assert auto.next() == 4
    for _ in range(10):
        auto.record(auto.next(), auto.next() * 0.001)
    assert auto.next() == 250  # 0.25 s / 1 ms
    auto.record(1, 1e-9)
    assert auto.next() == MAX_AUTO_CHUNK
