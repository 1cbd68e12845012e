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

BLAS threads
------------
resolve_blas_threads -- the cap a worker applies: ``"auto"`` is 1 unless the user set one
limit_blas_threads   -- context manager: the same cap for work run in this process
BLAS_ENV_VARS        -- the environment variables that count as the user's setting

Every executor yields ``fn(item)`` in the order of ``items``, pulls ``items`` lazily and
keeps only a bounded number of them in flight, so an iterator over the segments of a long
recording is never materialised. Without a ``chunksize`` the items are grouped into tasks
of about :attr:`Executor.task_seconds` of work each, so a short function is not dominated
by the per-task cost. The work runs with one BLAS/OpenMP thread per worker (in this
process too) unless the user set the thread count (:data:`BLAS_ENV_VARS`): toolwatch
parallelises over segments, and BLAS threads inside each small segment only fight the
workers for the cores. An exception raised by ``fn`` is re-raised by the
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
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from types import TracebackType
from typing import Any, TypeVar

from toolwatch._blas import (
    BLAS_ENV_VARS,
    BlasThreads,
    _limit_blas_threads,
    limit_blas_threads,
    resolve_blas_threads,
)
from toolwatch._errors import ToolwatchError

__all__ = ["BLAS_ENV_VARS", "DaskExecutor", "Executor", "ProcessExecutor", "SerialExecutor",
           "available_cores", "get_executor", "limit_blas_threads", "resolve_blas_threads"]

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


def _apply_chunk(fn: Callable[[Any], Any], chunk: list[Any]) -> tuple[list[Any], float]:
    """Apply ``fn`` to every item of one chunk (runs on the worker); also its CPU-bound
    wall time on the worker, which sizes the next chunks."""
    t0 = time.perf_counter()
    out = [fn(item) for item in chunk]
    return out, time.perf_counter() - t0


def _apply_chunk_capped(fn: Callable[[Any], Any], chunk: list[Any],
                        blas_threads: BlasThreads) -> tuple[list[Any], float]:
    """:func:`_apply_chunk` holding this process's BLAS cap (Dask worker threads)."""
    with limit_blas_threads(blas_threads):
        return _apply_chunk(fn, chunk)


def _check_chunksize(chunksize: int | None) -> int | None:
    if chunksize is None:
        return None
    if isinstance(chunksize, bool) or not isinstance(chunksize, int) or chunksize < 1:
        raise ToolwatchError(f"chunksize must be a positive integer, got {chunksize!r}")
    return chunksize


class _ChunkSizer:
    """How many items the next task carries.

    A given ``chunksize`` is used as it is. Without one (``None``) the first task carries
    one item and later tasks as many as fill ``task_seconds`` of worker time at the
    per-item time measured on the workers (the last chunk's, growing at most fourfold per
    task so that a worker's start-up or a slow first item does not make the chunks too
    small for long), at most :data:`MAX_AUTO_CHUNK` items and, when the number of items is
    known, at most a quarter of each worker's share, so that the last tasks still spread
    over the workers (joblib's ``batch_size="auto"`` works the same way).
    """

    def __init__(self, chunksize: int | None, task_seconds: float, n_workers: int,
                 n_items: int | None) -> None:
        self.fixed = _check_chunksize(chunksize)
        self.task_seconds = task_seconds
        self.size = 1
        self.cap = MAX_AUTO_CHUNK
        if n_items is not None:
            self.cap = max(1, min(self.cap, -(-n_items // (4 * max(1, n_workers)))))

    def next(self) -> int:
        return self.fixed if self.fixed is not None else self.size

    def record(self, n_items: int, seconds: float) -> None:
        if self.fixed is not None or n_items == 0:
            return
        per_item = max(seconds / n_items, 1e-6)
        ideal = int(self.task_seconds / per_item)
        self.size = max(1, min(ideal, 4 * self.size, self.cap))


#: Largest chunk ``chunksize=None`` makes (bounds what a chunk holds in memory).
MAX_AUTO_CHUNK = 256


def _chunks(items: Iterable[T], sizer: _ChunkSizer) -> Iterator[list[T]]:
    it = iter(items)
    while chunk := list(itertools.islice(it, sizer.next())):
        yield chunk


def _n_items(items: Iterable[Any]) -> int | None:
    try:
        return len(items)  # type: ignore[arg-type]
    except TypeError:
        return None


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
            Items sent to a worker in one task. Default: sized automatically, from one
            item to as many as fill :attr:`task_seconds` of worker time at the per-item
            time measured on the workers (one item per chunk in this process), so that
            the per-task cost (inter-process transfer, Dask's scheduler) is amortised
            without the caller having to choose.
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

    #: Worker seconds a task aims at with ``chunksize=None`` (see :class:`_ChunkSizer`).
    task_seconds: float = 0.25

    def _ordered(
        self,
        submit: Callable[[list[Any]], Any],
        result: Callable[[Any], tuple[list[R], float]],
        items: Iterable[T],
        chunksize: int | None,
        progress: Callable[[int], None] | None,
    ) -> Iterator[R]:
        """Submit chunks through ``submit``, keep a bounded window, yield in input order."""
        sizer = _ChunkSizer(chunksize, self.task_seconds, self.n_workers, _n_items(items))
        window = max(1, _PENDING_PER_WORKER * self.n_workers)
        pending: deque[Any] = deque()
        try:
            for chunk in _chunks(items, sizer):
                pending.append(submit(chunk))
                if len(pending) >= window:
                    yield from self._pop(pending, result, progress, sizer)
            while pending:
                yield from self._pop(pending, result, progress, sizer)
        finally:
            for future in pending:
                future.cancel()

    @staticmethod
    def _pop(
        pending: deque[Any],
        result: Callable[[Any], tuple[list[R], float]],
        progress: Callable[[int], None] | None,
        sizer: _ChunkSizer,
    ) -> Iterator[R]:
        out, seconds = result(pending.popleft())
        sizer.record(len(out), seconds)
        if progress is not None:
            progress(len(out))
        yield from out


class SerialExecutor(Executor):
    """Run everything in this process, one item after another (the reference result).

    Parameters
    ----------
    blas_threads : int, "auto" or None
        Threads this process's BLAS/OpenMP libraries may use while ``fn`` runs (default
        ``"auto"``: 1 unless the user set :data:`BLAS_ENV_VARS`; see
        :func:`resolve_blas_threads`). The work is parallel over segments, not inside
        one: BLAS threads on these small matrices cost CPU (3x per segment measured
        through the CLI) and save no wall time. The cap holds only while ``fn`` runs,
        not while the caller handles the results.

    Examples
    --------
    >>> from toolwatch.parallel import SerialExecutor
    >>> list(SerialExecutor().map(abs, [-1, 2, -3]))
    [1, 2, 3]
    """

    def __init__(self, blas_threads: BlasThreads = "auto") -> None:
        self.n_workers = 1
        self.blas_threads = blas_threads
        resolve_blas_threads(blas_threads)  # reject a bad value here, not in map

    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        chunksize: int | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> Iterator[R]:
        # in this process there is no per-task cost to amortise: one item per chunk by default
        sizer = _ChunkSizer(1 if chunksize is None else chunksize, 0.0, 1, None)
        for chunk in _chunks(items, sizer):
            with limit_blas_threads(self.blas_threads):
                out, _ = _apply_chunk(fn, chunk)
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
    blas_threads : int, "auto" or None
        Threads each worker's BLAS/OpenMP libraries may use, through threadpoolctl
        (default ``"auto"``: 1 unless the user set :data:`BLAS_ENV_VARS`, which the
        workers inherit): with one item per worker per core, more threads only
        oversubscribe the cores. None leaves the libraries' defaults.

    Notes
    -----
    The pool starts on the first :meth:`map` and is reused by later calls until
    :meth:`close`. With ``"spawn"`` the calling script must guard its entry point with
    ``if __name__ == "__main__":``.
    """

    def __init__(
        self, n_workers: int | None = None, start_method: str = "spawn",
        blas_threads: BlasThreads = "auto",
    ) -> None:
        self.n_workers = _check_n_workers(n_workers)
        resolve_blas_threads(blas_threads)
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

        def submit(chunk: list[Any]) -> Future[tuple[list[R], float]]:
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
    profile : bool
        Local cluster only: run Dask's statistical profiler in the workers (it samples
        every thread's stack every 10 ms for the dashboard's profile page). Off by
        default: on the demo's extraction it cost more CPU than it left to the work
        (docs/scaling.md). On a cluster of your own, start the workers with
        ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` for the same.
    heap_reuse : bool
        Let each worker process's C heap reuse freed memory (a worker plugin,
        :class:`toolwatch._dask_plugins.HeapReuse`, on every worker, also a cluster's):
        Dask's nanny sets ``MALLOC_TRIM_THRESHOLD_=65536``, which made every snapshot's
        arrays fresh pages (4000 page faults per snapshot, twice a process worker's CPU).
        Default True; False keeps Dask's setting.
    blas_threads : int, "auto" or None
        Threads each worker process's BLAS/OpenMP libraries may use (default ``"auto"``,
        resolved in each worker against its own environment, as for
        :class:`ProcessExecutor`), installed on every worker by a worker plugin. None
        leaves the workers' own settings. With ``processes=False``
        the workers are threads of this process and share its libraries: each task then
        holds this process's cap (:func:`limit_blas_threads`) while it runs.
    timeout : float
        Seconds to wait for the scheduler at ``address``.

    Notes
    -----
    ``fn`` is scattered to the workers once per :meth:`map` (not sent with every task);
    the items travel with the tasks, each chunk once, and results come back as each chunk
    finishes and are yielded in input order. Tasks aim at :attr:`task_seconds` of work
    (0.5 s; Dask's per-task cost is a few milliseconds), so many snapshots share a task.
    A task reads its snapshots from the files named in its items: on a cluster, put the
    recordings on a folder every worker sees under the same path.
    """

    task_seconds = 0.5

    def __init__(
        self,
        address: str | None = None,
        n_workers: int | None = None,
        *,
        processes: bool = True,
        threads_per_worker: int = 1,
        timeout: float = 10.0,
        blas_threads: BlasThreads = "auto",
        profile: bool = False,
        heap_reuse: bool = True,
    ) -> None:
        import dask
        from distributed import Client, LocalCluster

        resolve_blas_threads(blas_threads)
        self.address = address
        self.blas_threads = blas_threads
        self._processes = processes
        self._cluster: Any = None
        # Dask's nannies write OMP/MKL/OPENBLAS_NUM_THREADS=1 into this process's
        # environment; close() puts back what the user had (blas_threads="auto" reads it)
        self._blas_env = {v: os.environ.get(v) for v in BLAS_ENV_VARS}
        if address is None:
            workers = _check_n_workers(n_workers)
            # the workers (nannies) take the configuration in force when they start
            with dask.config.set({"distributed.worker.profile.enabled": bool(profile)}):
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
        if address is not None or processes:
            from toolwatch._dask_plugins import BlasCap, HeapReuse

            if blas_threads is not None:
                self.client.register_plugin(BlasCap(blas_threads), name=BlasCap.name)
            if heap_reuse:
                self.client.register_plugin(HeapReuse(), name=HeapReuse.name)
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
        # the function travels once to each worker, not with every task
        fn_future = client.scatter(fn, broadcast=True, hash=False)
        in_process = self._cluster is not None and not self._processes

        def submit(chunk: list[Any]) -> Any:
            if in_process:  # worker threads of this process: cap its pools per task
                return client.submit(_apply_chunk_capped, fn_future, chunk,
                                     self.blas_threads, pure=False)
            return client.submit(_apply_chunk, fn_future, chunk, pure=False)

        def result(future: Any) -> tuple[list[R], float]:
            out: tuple[list[R], float] = future.result()
            future.release()
            return out

        def run() -> Iterator[R]:
            try:
                yield from self._ordered(submit, result, items, chunksize, progress)
            finally:
                fn_future.release()

        return run()

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
            for name, value in self._blas_env.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value

    def __repr__(self) -> str:
        where = self.address if self.address is not None else "LocalCluster"
        return f"DaskExecutor({where!r}, n_workers={self.n_workers})"


def get_executor(
    kind: str = "serial", n_workers: int | None = None, address: str | None = None,
    *, blas_threads: BlasThreads = "auto",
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
    blas_threads : int, "auto" or None
        BLAS/OpenMP threads per worker (:func:`resolve_blas_threads`; default 1 unless the
        user set :data:`BLAS_ENV_VARS`).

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
        return SerialExecutor(blas_threads=blas_threads)
    if kind == "processes":
        return ProcessExecutor(n_workers, blas_threads=blas_threads)
    if kind == "dask":
        return DaskExecutor(address, n_workers, blas_threads=blas_threads)
    raise ToolwatchError(
        f"unknown executor kind {kind!r}; use 'serial', 'processes' or 'dask'"
    )
