"""Dask workers: the C heap reuses a snapshot's arrays (no page faults per snapshot)."""

import sys

import pytest

from toolwatch.parallel import DaskExecutor


def _faults_of_fresh_arrays(_):
    """Minor page faults of 200 allocate-fill-free cycles of a 1 MiB array."""
    import resource

    import numpy as np

    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(200):
        a = np.empty(2**17)
        a.fill(1.0)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_dask_workers_reuse_the_heap_instead_of_faulting_fresh_pages():
    import dask
    import distributed  # noqa: F401 - loads its configuration

    # the nanny's default environment (MALLOC_TRIM_THRESHOLD_=65536) is what is fixed
    assert dask.config.get("distributed.nanny.pre-spawn-environ")["MALLOC_TRIM_THRESHOLD_"]
    with DaskExecutor(n_workers=1, heap_reuse=False) as ex:
        dask_default = list(ex.map(_faults_of_fresh_arrays, [0, 1]))[-1]
    with DaskExecutor(n_workers=1) as ex:
        reused = list(ex.map(_faults_of_fresh_arrays, [0, 1]))[-1]
    # 200 x 256 pages of 4 KiB when each array is fresh memory; a few with reuse
    assert dask_default > 200 * 200
    assert reused < 2000
