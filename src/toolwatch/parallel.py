"""Executors: run one function over many items serially, in local processes or on Dask.

One interface, three implementations, so that scaling batch work out is a parameter and
not a rewrite (the design of tsfresh's ``utilities/distribution.py`` [1]_).

Executors
---------
Executor          -- the interface: ``map(fn, items, *, chunksize, progress)`` in input order
SerialExecutor    -- in this process, one item after another
ProcessExecutor   -- a local pool of worker processes (``concurrent.futures``, spawn-safe)
DaskExecutor      -- a Dask distributed cluster: a scheduler address or a LocalCluster
get_executor      -- build one of them by name

Every executor yields ``fn(item)`` in the order of ``items``, pulls ``items`` lazily and
keeps only a bounded number of them in flight, so an iterator over the segments of a long
recording is never materialised. An exception raised by ``fn`` is re-raised by the
iterator; callers that want to go on after a failing item catch it inside ``fn``.
``fn`` and the items must be picklable (module-level functions, plain objects) for the
process and Dask executors.

References
----------
.. [1] M. Christ, N. Braun, J. Neuffer, A. W. Kempa-Liehr, "Time Series FeatuRe
       Extraction on basis of Scalable Hypothesis tests (tsfresh -- A Python package)",
       Neurocomputing 307, pp. 72-77, 2018.
"""

from __future__ import annotations

import itertools
import logging
import os
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from types import TracebackType
from typing import Any, TypeVar

from toolwatch._errors import ToolwatchError

__all__ = ["DaskExecutor", "Executor", "ProcessExecutor", "SerialExecutor", "get_executor"]

logger = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

#: Chunks kept in flight per worker: enough to keep workers busy, few enough to bound memory.
_PENDING_PER_WORKER = 2


def available_cores() -> int:
    """Number of CPU cores this process may run on (its affinity mask, not the machine)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def _apply_chunk(fn: Callable[[Any], Any], chunk: list[Any]) -> list[Any]:
    """Apply ``fn`` to every item of one chunk (runs on the worker)."""
    return [fn(item) for item in chunk]


_BLAS_LIMIT: list[Any] = []


def _limit_blas_threads(n: int | None) -> None:
    """Worker initializer: cap the BLAS/OpenMP thread pools for the worker's lifetime.

    threadpoolctl limits the libraries already loaded, so NumPy's and SciPy's BLAS are
    loaded first.
    """
    if n is not None:
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits

        _BLAS_LIMIT.append(threadpool_limits(limits=n))


def _chunks(items: Iterable[T], size: int) -> Iterator[list[T]]:
    it = iter(items)
    while chunk := list(itertools.islice(it, size)):
        yield chunk


def _check_chunksize(chunksize: int | None) -> int:
    if chunksize is None:
        return 1
    if isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1:
        raise ToolwatchError(f"chunksize must be a positive integer, got {chunksize!r}")
    return chunksize


def _check_n_workers(n_workers: int | None) -> int:
    if n_workers is None:
        return available_cores()
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise ToolwatchError(f"n_workers must be a positive integer, got {n_workers!r}")
    return n_workers


class Executor(ABC):
    """Run ``fn`` over ``items``; results come back in input order.

    Executors are context managers: leaving the ``with`` block (or calling
    :meth:`close`) releases the worker processes or the cluster connection.

    Attributes
    ----------
    n_workers : int
        Number of items processed at the same time.
    """

    n_workers: int

    @abstractmethod
    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        chunksize: int | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> Iterator[R]:
        """Lazily yield ``fn(item)`` for every item, in the order of ``items``.

        Parameters
        ----------
        fn : callable
            Function of one item; picklable for the process and Dask executors.
        items : iterable
            The items; consumed lazily, at most a few chunks per worker ahead of the
            results already yielded.
        chunksize : int, optional
            Items sent to a worker in one task (default 1). Larger chunks amortise the
            per-task overhead of short functions.
        progress : callable, optional
            Called with the number of items just finished each time results are yielded
            (e.g. ``lambda n: bar.advance(task, n)``).

        Yields
        ------
        result
            ``fn(item)``, in input order. An exception raised by ``fn`` is raised here.
        """

    def close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        """Release workers and connections; the executor cannot be used afterwards."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _ordered(
        self,
        submit: Callable[[list[Any]], Any],
        result: Callable[[Any], list[R]],
        items: Iterable[T],
        chunksize: int | None,
        progress: Callable[[int], None] | None,
    ) -> Iterator[R]:
        """Submit chunks through ``submit``, keep a bounded window, yield in input order."""
        size = _check_chunksize(chunksize)
        window = max(1, _PENDING_PER_WORKER * self.n_workers)
        pending: deque[Any] = deque()
        chunks = _chunks(items, size)
        try:
            for chunk in chunks:
                pending.append(submit(chunk))
                if len(pending) >= window:
                    yield from self._pop(pending, result, progress)
            while pending:
                yield from self._pop(pending, result, progress)
        finally:
            for future in pending:
                future.cancel()

    @staticmethod
    def _pop(
        pending: deque[Any],
        result: Callable[[Any], list[R]],
        progress: Callable[[int], None] | None,
    ) -> Iterator[R]:
        out = result(pending.popleft())
        if progress is not None:
            progress(len(out))
        yield from out


class SerialExecutor(Executor):
    """Run everything in this process, one item after another (the reference result).

    Examples
    --------
    >>> from toolwatch.parallel import SerialExecutor
    >>> list(SerialExecutor().map(abs, [-1, 2, -3]))
    [1, 2, 3]
    """

    def __init__(self) -> None:
        self.n_workers = 1

    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        chunksize: int | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> Iterator[R]:
        size = _check_chunksize(chunksize)
        for chunk in _chunks(items, size):
            out = _apply_chunk(fn, chunk)
            if progress is not None:
                progress(len(out))
            yield from out

    def __repr__(self) -> str:
        return "SerialExecutor()"


class ProcessExecutor(Executor):
    """A pool of local worker processes (``concurrent.futures.ProcessPoolExecutor``).

    Parameters
    ----------
    n_workers : int, optional
        Worker processes; default the number of cores this process may use.
    start_method : {"spawn", "forkserver", "fork"}
        How workers start. ``"spawn"`` (default) starts clean interpreters, safe whatever
        threads the parent runs (progress bars, Dask, BLAS); each worker then imports
        toolwatch once, which costs about a second per pool, not per item.
    blas_threads : int or None
        Threads each worker's BLAS/OpenMP libraries may use (default 1, through
        threadpoolctl): with one item per worker per core, more threads only oversubscribe
        the cores. None leaves the libraries' defaults.

    Notes
    -----
    The pool starts on the first :meth:`map` and is reused by later calls until
    :meth:`close`. With ``"spawn"`` the calling script must guard its entry point with
    ``if __name__ == "__main__":``.
    """

    def __init__(
        self, n_workers: int | None = None, start_method: str = "spawn",
        blas_threads: int | None = 1,
    ) -> None:
        self.n_workers = _check_n_workers(n_workers)
        self.blas_threads = blas_threads
        if start_method not in ("spawn", "forkserver", "fork"):
            raise ToolwatchError(
                f"start_method must be 'spawn', 'forkserver' or 'fork', got {start_method!r}"
            )
        self.start_method = start_method
        self._pool: ProcessPoolExecutor | None = None

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            import multiprocessing

            context = multiprocessing.get_context(self.start_method)
            self._pool = ProcessPoolExecutor(
                max_workers=self.n_workers, mp_context=context,
                initializer=_limit_blas_threads, initargs=(self.blas_threads,),
            )
            logger.debug("started %d %s worker processes", self.n_workers, self.start_method)
        return self._pool

    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        chunksize: int | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> Iterator[R]:
        pool = self._get_pool()

        def submit(chunk: list[Any]) -> Future[list[R]]:
            return pool.submit(_apply_chunk, fn, chunk)

        return self._ordered(submit, Future.result, items, chunksize, progress)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __repr__(self) -> str:
        return f"ProcessExecutor(n_workers={self.n_workers}, start_method={self.start_method!r})"


class DaskExecutor(Executor):
    """A Dask distributed cluster: an existing scheduler, or a local cluster started here.

    Parameters
    ----------
    address : str, optional
        Scheduler address, e.g. ``"tcp://10.0.0.5:8786"``. Without it a
        ``distributed.LocalCluster`` is started and closed again by :meth:`close`.
    n_workers : int, optional
        Workers of the local cluster (default: the cores this process may use); ignored
        with ``address``, where the cluster's own workers count.
    processes : bool
        Local cluster only: workers in separate processes (default) or threads of this
        process (faster to start; the GIL then limits pure-Python work).
    threads_per_worker : int
        Local cluster only: threads per worker (default 1, one segment at a time).
    blas_threads : int or None
        Threads each worker process's BLAS/OpenMP libraries may use (default 1, through
        threadpoolctl, as for :class:`ProcessExecutor`), installed on every worker by a
        worker plugin. None leaves the workers' own settings. With ``processes=False``
        the workers are threads of this process and share its libraries: nothing is
        capped then.
    timeout : float
        Seconds to wait for the scheduler at ``address``.

    Notes
    -----
    Items are sent to the workers with the tasks, so each chunk travels once; results come
    back as each chunk finishes and are yielded in input order.
    """

    def __init__(
        self,
        address: str | None = None,
        n_workers: int | None = None,
        *,
        processes: bool = True,
        threads_per_worker: int = 1,
        timeout: float = 10.0,
        blas_threads: int | None = 1,
    ) -> None:
        from distributed import Client, LocalCluster

        self.address = address
        self.blas_threads = blas_threads
        self._cluster: Any = None
        if address is None:
            workers = _check_n_workers(n_workers)
            self._cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=threads_per_worker,
                processes=processes,
                dashboard_address=":0",
            )
            self.client = Client(self._cluster)
        else:
            if not isinstance(address, str) or "://" not in address:
                raise ToolwatchError(
                    f"Dask scheduler address must look like tcp://HOST:PORT, got {address!r}"
                )
            try:
                self.client = Client(address, timeout=timeout)
            except OSError as exc:
                raise ToolwatchError(
                    f"cannot reach the Dask scheduler at {address} ({exc}); "
                    "start it with `dask scheduler` or check the address"
                ) from exc
        if blas_threads is not None and (address is not None or processes):
            from toolwatch._dask_plugins import BlasCap

            self.client.register_plugin(BlasCap(blas_threads), name=BlasCap.name)
        info = self.client.scheduler_info()
        threads = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
        self.n_workers = max(1, threads)
        logger.debug("Dask client %s with %d worker threads", self.client, self.n_workers)

    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        chunksize: int | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> Iterator[R]:
        client = self.client

        def submit(chunk: list[Any]) -> Any:
            return client.submit(_apply_chunk, fn, chunk, pure=False)

        def result(future: Any) -> list[R]:
            out: list[R] = future.result()
            future.release()
            return out

        return self._ordered(submit, result, items, chunksize, progress)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __repr__(self) -> str:
        where = self.address if self.address is not None else "LocalCluster"
        return f"DaskExecutor({where!r}, n_workers={self.n_workers})"


def get_executor(
    kind: str = "serial", n_workers: int | None = None, address: str | None = None
) -> Executor:
    """Build an executor by name.

    Parameters
    ----------
    kind : {"serial", "processes", "dask"}
        :class:`SerialExecutor`, :class:`ProcessExecutor` or :class:`DaskExecutor`.
    n_workers : int, optional
        Worker processes (``"processes"``) or local-cluster workers (``"dask"`` without
        ``address``); default the cores this process may use. Must be 1 or None for
        ``"serial"``.
    address : str, optional
        Dask scheduler address (``tcp://HOST:PORT``); only with ``kind="dask"``.

    Returns
    -------
    Executor
        Use it as a context manager so that workers are released.

    Examples
    --------
    >>> from toolwatch.parallel import get_executor
    >>> with get_executor("serial") as ex:
    ...     list(ex.map(str, [1, 2]))
    ['1', '2']
    """
    if address is not None and kind != "dask":
        raise ToolwatchError(f"a scheduler address needs kind='dask', got kind={kind!r}")
    if kind == "serial":
        if n_workers not in (None, 1):
            raise ToolwatchError(
                f"the serial executor runs 1 worker, got n_workers={n_workers!r}; "
                "use kind='processes' for more"
            )
        return SerialExecutor()
    if kind == "processes":
        return ProcessExecutor(n_workers)
    if kind == "dask":
        return DaskExecutor(address, n_workers)
    raise ToolwatchError(
        f"unknown executor kind {kind!r}; use 'serial', 'processes' or 'dask'"
    )
