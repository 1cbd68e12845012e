"""BLAS/OpenMP thread caps for work parallelised over segments (used by ``parallel``).

toolwatch parallelises over segments; the matrices of one segment are small, so BLAS
threads inside a segment only fight the workers for the cores (through the CLI they
tripled the CPU per segment for no gain in wall time). Every executor runs its work with
one BLAS thread unless the user set the count (:data:`BLAS_ENV_VARS`).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Iterator
from typing import Any

from toolwatch._errors import ToolwatchError

__all__ = ["BLAS_ENV_VARS", "BlasThreads", "limit_blas_threads", "resolve_blas_threads"]


#: Environment variables through which a user sets the BLAS/OpenMP thread count; when any
#: of them is set, ``blas_threads="auto"`` leaves the libraries alone.
BLAS_ENV_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                 "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")

BlasThreads = int | str | None


def resolve_blas_threads(blas_threads: BlasThreads = "auto") -> int | None:
    """The BLAS/OpenMP thread cap a worker applies: ``"auto"`` is 1 unless the user set one.

    Parameters
    ----------
    blas_threads : int, "auto" or None
        ``"auto"`` (the executors' default): 1 thread, unless one of
        :data:`BLAS_ENV_VARS` is set in this process's environment, which is then left to
        the libraries (None). An int caps at that many threads; None never caps.

    Returns
    -------
    int or None
        The cap, or None for the libraries' own setting.
    """
    if blas_threads is None:
        return None
    if blas_threads == "auto":
        return None if any(os.environ.get(v) for v in BLAS_ENV_VARS) else 1
    if isinstance(blas_threads, bool) or not isinstance(blas_threads, int) or (
        blas_threads < 1
    ):
        raise ToolwatchError(
            f"blas_threads must be a positive integer, 'auto' or None, got {blas_threads!r}"
        )
    return blas_threads


class _ProcessBlasCap:
    """The BLAS/OpenMP cap of work run in this process, set by each thread that runs it.

    Each thread sets and restores the cap itself (threadpoolctl's limits): OpenMP limits
    are per thread, and for OpenBLAS's process-wide pool threadpoolctl lets the first
    thread hold the limit while the others' identical requests wait on it. A thread
    leaving while another still runs may restore the libraries' count for the rest of
    that one's chunk, never for longer. The scan of the loaded libraries (about a
    millisecond, a tenth of a small segment's work) is kept and redone only when modules
    were imported since, which may have loaded new ones; setting the cap then costs
    microseconds.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._controller: Any = None
        self._n_modules = -1

    def _get_controller(self) -> Any:
        with self._lock:
            if self._controller is None or len(sys.modules) != self._n_modules:
                import numpy  # noqa: F401 - threadpoolctl caps only loaded libraries
                import scipy.linalg  # noqa: F401
                from threadpoolctl import ThreadpoolController

                self._controller = ThreadpoolController()
                self._n_modules = len(sys.modules)
            return self._controller

    @contextlib.contextmanager
    def hold(self, n: int | None) -> Iterator[None]:
        if n is None:
            yield
            return
        with self._get_controller().limit(limits=n):
            yield


_IN_PROCESS_CAP = _ProcessBlasCap()


def limit_blas_threads(
    blas_threads: BlasThreads = "auto",
) -> contextlib.AbstractContextManager[None]:
    """Context manager: cap this process's BLAS/OpenMP pools while work over segments runs.

    What :class:`SerialExecutor` does around each chunk, for code that runs segments in
    this process without an executor. Nested and concurrent uses (threads) share one cap.

    Parameters
    ----------
    blas_threads : int, "auto" or None
        See :func:`resolve_blas_threads`.

    Examples
    --------
    >>> from toolwatch.parallel import limit_blas_threads
    >>> with limit_blas_threads():
    ...     pass
    """
    return _IN_PROCESS_CAP.hold(resolve_blas_threads(blas_threads))


_BLAS_LIMIT: list[Any] = []


def _limit_blas_threads(n: BlasThreads) -> None:
    """Worker initializer: cap the BLAS/OpenMP thread pools for the worker's lifetime.

    ``"auto"`` is resolved here, in the worker, against the worker's environment.
    threadpoolctl limits the libraries already loaded, so NumPy's and SciPy's BLAS are
    loaded first.
    """
    cap = resolve_blas_threads(n)
    if cap is not None:
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits

        _BLAS_LIMIT.append(threadpool_limits(limits=cap))
