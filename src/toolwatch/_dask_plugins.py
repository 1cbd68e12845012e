"""Dask worker plugins of :mod:`toolwatch.parallel` (imported only with Dask in use)."""

from __future__ import annotations

from typing import Any

from distributed import WorkerPlugin


class BlasCap(WorkerPlugin):
    """Dask worker plugin: cap the worker process's BLAS/OpenMP pools while it lives.

    Dask workers are processes toolwatch does not start (a scheduler address) or starts
    through Dask's nanny, so the cap is installed on each worker, also on workers that
    join later, instead of in a pool initializer.
    """

    name = "toolwatch-blas-threads"

    def __init__(self, n: int | str) -> None:
        self.n = n
        self._limit: Any = None

    def setup(self, worker: Any) -> None:
        from toolwatch._blas import resolve_blas_threads

        cap = resolve_blas_threads(self.n)  # "auto": against the worker's environment
        if cap is None:
            return
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits

        self._limit = threadpool_limits(limits=cap)

    def teardown(self, worker: Any) -> None:
        if self._limit is not None:
            self._limit.restore_original_limits()
