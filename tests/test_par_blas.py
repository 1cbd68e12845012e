"""One BLAS thread per worker wherever toolwatch runs segments, unless the user sets it."""

import os
import threading

import pytest
from threadpoolctl import threadpool_info

from toolwatch._errors import ToolwatchError
from toolwatch.parallel import (
    BLAS_ENV_VARS,
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    get_executor,
    limit_blas_threads,
    resolve_blas_threads,
)


def _threads(_=None):
    """The thread counts of every BLAS/OpenMP pool loaded in the calling process."""
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    return sorted({pool["num_threads"] for pool in threadpool_info()})


@pytest.fixture
def no_user_setting(monkeypatch):
    for var in BLAS_ENV_VARS:
        monkeypatch.delenv(var, raising=False)


def test_auto_is_one_thread_unless_the_user_set_one(no_user_setting, monkeypatch):
    assert resolve_blas_threads() == 1
    assert resolve_blas_threads(3) == 3
    assert resolve_blas_threads(None) is None
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert resolve_blas_threads("auto") is None


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "one"])
def test_bad_blas_threads_is_a_one_line_error(bad):
    with pytest.raises(ToolwatchError, match="blas_threads must be a positive integer"):
        SerialExecutor(blas_threads=bad)


def test_serial_executor_caps_blas_inside_fn_and_restores_it(no_user_setting):
    before = _threads()
    assert list(SerialExecutor().map(_threads, [0, 1])) == [[1], [1]]
    with get_executor("serial") as ex:  # what the CLI builds for --workers 1
        assert list(ex.map(_threads, [0])) == [[1]]
    assert _threads() == before


def test_serial_executor_leaves_a_user_setting(monkeypatch):
    before = _threads()
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    assert list(SerialExecutor().map(_threads, [0])) == [before]
    assert list(SerialExecutor(blas_threads=None).map(_threads, [0])) == [before]


def test_threads_running_work_are_capped_and_restored(no_user_setting):
    """Threads (the service's request handlers) running work at the same time."""
    # load every BLAS the work below loads (scipy's own OpenBLAS is imported lazily): a
    # library first loaded inside a capped section keeps the cap, which is not restored
    import scipy.linalg  # noqa: F401

    list(SerialExecutor().map(_threads, [0]))
    before = _threads()
    inside, barrier = [], threading.Barrier(2, timeout=10)

    def work():
        with limit_blas_threads():
            barrier.wait()  # both inside at once
            inside.append(_threads())
            barrier.wait()

    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert inside == [[1], [1]]
    # each thread restores the count it saved: when the first one in leaves first, the
    # cap can stay on for this process (_blas.py) - never a count above the user's
    assert set(_threads()) <= set(before) | {1}
    t = threading.Thread(target=lambda: inside.append(list(SerialExecutor().map(_threads, [0]))))
    t.start()
    t.join(10)
    assert inside[-1] == [[1]]  # a later thread's work is capped too
    assert set(_threads()) <= set(before) | {1}


def test_process_workers_inherit_a_user_setting(monkeypatch):
    """With OPENBLAS_NUM_THREADS set the workers keep it (the pool does not cap them)."""
    for var in BLAS_ENV_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with ProcessExecutor(n_workers=1) as ex:
        assert list(ex.map(_threads, [0])) == [[2]]
    with ProcessExecutor(n_workers=1, blas_threads=1) as ex:  # an explicit cap still caps
        assert list(ex.map(_threads, [0])) == [[1]]


def test_dask_worker_threads_of_this_process_are_capped(no_user_setting):
    from toolwatch.parallel import DaskExecutor

    # one worker thread: threads overlapping in one process can lift each other's cap for
    # the rest of a chunk (_blas.py), which this test does not pin
    with DaskExecutor(n_workers=1, processes=False, threads_per_worker=1) as ex:
        assert list(ex.map(_threads, [0, 1, 2], chunksize=1)) == [[1], [1], [1]]


def test_a_local_dask_cluster_leaves_the_users_blas_setting_as_it_was(monkeypatch):
    """Dask's nannies set OMP/OPENBLAS/MKL_NUM_THREADS=1 in this process; once the
    executor is closed the environment is the user's again (unset stays unset)."""
    for name in BLAS_ENV_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")
    with DaskExecutor(n_workers=1) as ex:
        assert list(ex.map(abs, [-2])) == [2]
    assert os.environ.get("MKL_NUM_THREADS") == "3"
    assert all(os.environ.get(v) is None for v in BLAS_ENV_VARS if v != "MKL_NUM_THREADS")
