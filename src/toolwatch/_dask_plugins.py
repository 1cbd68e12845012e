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


#: glibc ``mallopt`` parameters (``malloc.h``): M_TRIM_THRESHOLD, M_MMAP_THRESHOLD.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


class HeapReuse(WorkerPlugin):
    """Dask worker plugin: let the worker's C heap keep and reuse freed memory (glibc).

    Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also fixes
    glibc's mmap threshold at 128 KiB: every array above it is a fresh ``mmap`` whose
    pages fault in on first use, and freeing it returns them. A snapshot's arrays (51 200
    samples, the NARX dictionary) are such arrays, so on the demo's extraction a worker
    took about 4000 page faults and 20 ms of system time per snapshot, twice the CPU of a
    process worker. This plugin sets, through ``mallopt``, what glibc's own adaptive
    rule reaches for such a workload: arrays up to ``mmap_threshold`` (32 MiB) come from
    the heap, and the heap is trimmed back to the system above ``trim_threshold``
    (128 MiB), which bounds what a worker keeps. No effect where the C library is not
    glibc.
    """

    name = "toolwatch-heap-reuse"

    def __init__(self, trim_threshold: int = 2**27, mmap_threshold: int = 2**25) -> None:
        self.trim_threshold = trim_threshold
        self.mmap_threshold = mmap_threshold
        self.applied = False

    def setup(self, worker: Any) -> None:
        import ctypes
        import ctypes.util

        name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(name)
            mallopt = libc.mallopt
        except (OSError, AttributeError, TypeError):  # not glibc: nothing to tune
            return
        ok_trim = mallopt(_M_TRIM_THRESHOLD, int(self.trim_threshold))
        ok_mmap = mallopt(_M_MMAP_THRESHOLD, int(self.mmap_threshold))
        self.applied = bool(ok_trim and ok_mmap)
