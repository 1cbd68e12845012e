"""Batch extraction throughput (segments/s) per executor, and peak memory on a long recording.

``toolwatch.extract.extract_features`` end to end (TDMS read, default
``NofrfExtractor``, Parquet write) over a set of 51.2 kHz two-channel recordings written
here, with the serial executor, a process pool of 1 and 2 workers and a Dask
LocalCluster of 2 single-threaded worker processes, each on the same files; the tables
must be identical. Worker start-up (process spawn, cluster start) and warm-up (the first
snapshots of each worker: imports, numba caches, the NOFRF excitation plan) are measured
apart, before the timed run, since a batch pays them once.

Bounded memory: one long recording (one hour at 51.2 kHz in the full run, 2 minutes with
``--quick``) is written block by block to TDMS as float32 and extracted with 2 process
workers; the peak resident memory of the extracting process and of its workers is
reported beside the size the recording would take in memory as float64.

Stages: the serial route from file to feature row, CPU time per snapshot in each stage
(one BLAS thread): reading the snapshot, pre-processing, identification (FROLS and the
λ search), the NOFRFs (GALEs to order N + 2 and the FFT), the Volterra check, the rest of
the extractor, and the table (rows buffered, part files written, the table merged); and
the inter-process cost per snapshot, measured as the pickle round trip of a task and of
its result, and as the CPU of all processes of a 1-worker pool minus the serial run's on
the same files.

Start-up (``--startup``, also in the full run): whole commands in fresh interpreters, CPU
of the process and everything it waited for (``RUSAGE_CHILDREN``), median of 3:
``python -c "import numpy"`` (the floor), the imports of the extraction path, the same
plus one call of a cached numba kernel (numba's own first-use cost), ``toolwatch --help``,
and ``toolwatch extract`` on a 1-s and a 61-s recording (one snapshot a second), as
shipped (a pool of one worker process per core) and with ``--workers 1`` (extracted in
the command's own process), and on a 121-s recording: the 121-s run minus the 61-s run
over 60 is the CLI's cost per extra snapshot with every worker warm (with the pool, the
1-s run starts one worker's work only and the 61-s run also pays the second worker's
warm-up: the 61-s minus 1-s figure, also reported, includes it), the 1-s run minus that
is the start-up.
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def _write_tdms(path: Path, blocks: Any, fs: float, dtype: type = np.float64) -> int:
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    props = {"wf_increment": 1.0 / fs, "unit_string": "g"}
    n = 0
    with TdmsWriter(path) as writer:
        for i, (u, y) in enumerate(blocks):
            objs = [ChannelObject("vib", "spindle", u.astype(dtype), properties=props),
                    ChannelObject("vib", "base", y.astype(dtype), properties=props)]
            if i == 0:
                objs = [RootObject(properties={"tool": "T1"}), GroupObject("vib"), *objs]
            writer.write_segment(objs)
            n += u.size
    return n


def _run(files: list[Path], out: Path, executor: Any, every: float) -> dict[str, Any]:
    """One batch extraction; its rate and its table."""
    from toolwatch.extract import extract_features
    from toolwatch.features import NofrfExtractor, read_features

    t0 = time.perf_counter()
    summary = extract_features(files, out, NofrfExtractor(), every=every, executor=executor,
                               overwrite=True)
    wall = time.perf_counter() - t0
    _, X, _ = read_features(out)
    n = summary.n_extracted + summary.n_failed
    return {"segments": n, "failed": summary.n_failed, "wall_s": wall,
            "segments_per_s": n / wall, "load_average_1min": os.getloadavg()[0], "X": X}


def _peak_rss_mb() -> dict[str, float]:
    self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"extracting_process_mb": self_kb / 1024, "largest_worker_mb": child_kb / 1024}


def _warm_up(files: list[Path], folder: Path, executor: Any) -> float:
    """Seconds to extract a few snapshots: each worker's imports, numba caches, NOFRF plan.

    A batch pays this once per worker; the throughput figures are measured after it.
    """
    t0 = time.perf_counter()
    _run(files[:1], folder / "warm.parquet", executor, 4.0)
    return time.perf_counter() - t0


def throughput(folder: Path, quick: bool) -> dict[str, Any]:
    from _signals import FS, long_recording
    from toolwatch.parallel import DaskExecutor, ProcessExecutor, SerialExecutor

    n_files, seconds = (2, 8) if quick else (4, 30)
    files = []
    for i in range(n_files):
        path = folder / f"r{i}.tdms"
        _write_tdms(path, long_recording(seconds, seed=i), FS)
        files.append(path)
    out: dict[str, Any] = {"files": n_files, "seconds_per_file": seconds, "every_s": 1.0}
    runs = {}
    runs["serial"] = _run(files, folder / "serial.parquet", SerialExecutor(), 1.0)
    for n in (1, 2):
        t0 = time.perf_counter()
        with ProcessExecutor(n_workers=n) as ex:
            list(ex.map(abs, range(n)))  # start the pool: its start-up, measured alone
            startup = time.perf_counter() - t0
            warm_up = _warm_up(files, folder, ex)
            runs[f"processes_{n}"] = _run(files, folder / f"p{n}.parquet", ex, 1.0)
        runs[f"processes_{n}"].update(startup_s=startup, warm_up_s=warm_up)
    t0 = time.perf_counter()
    with DaskExecutor(n_workers=2, processes=True) as ex:
        startup = time.perf_counter() - t0
        warm_up = _warm_up(files, folder, ex)
        runs["dask_local_2"] = _run(files, folder / "dask.parquet", ex, 1.0)
    runs["dask_local_2"].update(startup_s=startup, warm_up_s=warm_up)
    ref = runs["serial"]["X"]
    for name, run in runs.items():
        X = run.pop("X")
        run["same_features_as_serial"] = bool(np.array_equal(X, ref, equal_nan=True))
        out[name] = run
    base = runs["serial"]["segments_per_s"]
    for name in runs:
        out[name]["speedup_vs_serial"] = runs[name]["segments_per_s"] / base
    return out


def _timed(patches: list[tuple[Any, str, str]], spent: dict[str, float]) -> list[Any]:
    """Wrap ``owner.name`` to add its CPU time to ``spent[stage]``; return the originals."""
    undo = []
    for owner, name, stage in patches:
        original = getattr(owner, name)

        def timed(*args: Any, _f: Any = original, _s: str = stage, **kwargs: Any) -> Any:
            c0 = time.process_time()
            try:
                return _f(*args, **kwargs)
            finally:
                spent[_s] += time.process_time() - c0

        setattr(owner, name, timed)
        undo.append((owner, name, original))
    return undo


def stages(folder: Path, quick: bool) -> dict[str, Any]:
    """CPU ms per snapshot in each stage of the serial route, and the IPC cost."""
    import pickle
    from collections import defaultdict

    import toolwatch.extract._batch as batch
    import toolwatch.extract._worker as worker
    import toolwatch.features._nofrf as fnofrf
    from _procs import cpu_seconds
    from _signals import FS, long_recording
    from toolwatch.extract import extract_features
    from toolwatch.extract._table import _Table
    from toolwatch.features import NofrfExtractor
    from toolwatch.nofrf import NofrfPlan
    from toolwatch.parallel import ProcessExecutor, SerialExecutor
    from toolwatch.preprocess import Preprocessor

    n_files, seconds = (1, 8) if quick else (2, 30)
    files = []
    for i in range(n_files):
        path = folder / f"s{i}.tdms"
        _write_tdms(path, long_recording(seconds, seed=10 + i), FS)
        files.append(path)
    n = n_files * seconds
    extract_features(files[:1], folder / "warm.parquet", NofrfExtractor(), every=4.0,
                     executor=SerialExecutor(), overwrite=True)  # kernels, plan, imports
    spent: dict[str, float] = defaultdict(float)
    undo = _timed([
        (batch, "_extract_segment", "worker_total"),
        (worker, "_extract_one", "extractor_total"),
        (Preprocessor, "apply", "preprocess"),
        (fnofrf, "identify", "identify"),
        (NofrfPlan, "evaluate", "gales_nofrf"),
        (fnofrf, "volterra_check", "volterra_check"),
        (_Table, "add", "table"), (_Table, "flush", "table"), (_Table, "merge", "table"),
    ], spent)
    try:
        c0 = time.process_time()
        extract_features(files, folder / "stages.parquet", NofrfExtractor(), every=1.0,
                         executor=SerialExecutor(), overwrite=True)
        total = time.process_time() - c0
    finally:
        for owner, name, original in reversed(undo):
            setattr(owner, name, original)
    ms = {k: 1e3 * v / n for k, v in spent.items()}
    out = {
        "read": ms["worker_total"] - ms["extractor_total"],
        "preprocess": ms["preprocess"],
        "identify": ms["identify"],
        "gales_nofrf": ms["gales_nofrf"],
        "volterra_check": ms["volterra_check"],
        "extractor_other": ms["extractor_total"] - ms["preprocess"] - ms["identify"]
        - ms["gales_nofrf"] - ms["volterra_check"],
        "table": ms["table"],
    }
    out["parent_other"] = 1e3 * total / n - ms["worker_total"] - ms["table"]
    out["total"] = 1e3 * total / n
    # IPC: what crosses between processes per snapshot, and a 1-worker pool against serial
    ex = NofrfExtractor()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        shared = worker._SharedExtractors({"nofrf": ex})
        spec = worker._ReadSpec(None, None, 1.0, 1.0)
        task = worker._Task(str(files[0]), 3, ("nofrf",), False)
        result = worker._extract_segment(shared, spec, task)
    pickle.dumps(shared)  # the extractors' pickle is made once per batch
    c0 = time.process_time()
    for _ in range(200):
        pickle.loads(pickle.dumps(task))
        pickle.loads(pickle.dumps(result))
    pickled = 1e3 * (time.process_time() - c0) / 200
    with ProcessExecutor(n_workers=1) as pool:
        extract_features(files[:1], folder / "pw.parquet", NofrfExtractor(), every=4.0,
                         executor=pool, overwrite=True)  # start and warm the worker
        p0, w0 = cpu_seconds()
        extract_features(files, folder / "pool.parquet", NofrfExtractor(), every=1.0,
                         executor=pool, overwrite=True)
        p1, w1 = cpu_seconds()
    pool_ms = 1e3 * ((p1 - p0) + (w1 - w0)) / n
    return {"snapshots": n, "cpu_ms_per_snapshot": out,
            "ipc": {"pickle_round_trip_ms": pickled,
                    "result_bytes": len(pickle.dumps(result)),
                    "pool_1_worker_cpu_ms_per_snapshot": pool_ms,
                    "pool_parent_cpu_ms_per_snapshot": 1e3 * (p1 - p0) / n,
                    "pool_worker_cpu_ms_per_snapshot": 1e3 * (w1 - w0) / n,
                    "pool_minus_serial_ms": pool_ms - out["total"]},
            "load_average_1min": os.getloadavg()[0]}


def _child_cpu(cmd: list[str], repeats: int = 3) -> dict[str, float]:
    """Median CPU (user + system, all processes) and wall seconds of ``cmd``."""
    import statistics
    import subprocess

    cpu, wall = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall.append(time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return {"cpu_s": statistics.median(cpu), "wall_s": statistics.median(wall)}


#: Length of the longer recording of the start-up runs: 60 extra snapshots, about a
#: second of CPU, against a start-up that varies by a few tenths from run to run.
LONG_S = 61


def startup(folder: Path) -> dict[str, Any]:
    """Whole-command CPU and wall time of the start-up and of the CLI per snapshot."""
    from _signals import FS, long_recording

    py = sys.executable
    cli = [py, "-m", "toolwatch"]
    files = {}
    for seconds in (1, LONG_S, 2 * LONG_S - 1):
        files[seconds] = folder / f"startup{seconds}.tdms"
        _write_tdms(files[seconds], long_recording(float(seconds), block=min(10.0, seconds),
                                                   seed=20), FS)
    path_imports = ("import toolwatch.preprocess, toolwatch.narx, toolwatch.nofrf, "
                    "toolwatch.io")
    kernel = "; import numpy as np; toolwatch.narx.NarxModel.from_json(" \
             "'{\"format\": \"toolwatch.narx/1\", \"fs\": 1.0, \"terms\": [{\"coef\": 0.5, " \
             "\"y_lags\": [1], \"u_lags\": []}]}').simulate(np.ones(4))"
    out: dict[str, Any] = {
        "python_numpy": _child_cpu([py, "-c", "import numpy"]),
        "extraction_path_imports": _child_cpu([py, "-c", path_imports]),
        "imports_and_first_numba_call": _child_cpu([py, "-c", path_imports + kernel]),
        "toolwatch_help": _child_cpu([*cli, "--help"]),
    }
    for workers in (None, 1):
        # no --workers: a pool of one process per core; --workers 1: this process, serially
        key = "default_pool" if workers is None else "workers_1_in_process"
        runs = {}
        for seconds, path in files.items():
            cmd = [*cli, "extract", str(path), "-o", str(folder / f"st{seconds}.parquet"),
                   "--every", "1", "--overwrite"]
            runs[seconds] = _child_cpu(cmd + ([] if workers is None else
                                              ["--workers", str(workers)]))
        longer = 2 * LONG_S - 1
        per_cpu = (runs[longer]["cpu_s"] - runs[LONG_S]["cpu_s"]) / (longer - LONG_S)
        per_wall = (runs[longer]["wall_s"] - runs[LONG_S]["wall_s"]) / (longer - LONG_S)
        out[f"extract_{key}"] = {
            "one_second_file": runs[1], f"{LONG_S}_second_file": runs[LONG_S],
            f"{longer}_second_file": runs[longer],
            "cpu_ms_per_extra_snapshot": 1e3 * per_cpu,
            "wall_ms_per_extra_snapshot": 1e3 * per_wall,
            "cpu_ms_per_extra_snapshot_incl_second_warm_up":
                1e3 * (runs[LONG_S]["cpu_s"] - runs[1]["cpu_s"]) / (LONG_S - 1),
            "startup_cpu_s": runs[1]["cpu_s"] - per_cpu,
            "startup_wall_s": runs[1]["wall_s"] - per_wall,
        }
    out["load_average_1min"] = os.getloadavg()[0]
    return out


def long_run(folder: Path, quick: bool) -> dict[str, Any]:
    from _signals import FS, long_recording
    from toolwatch.parallel import ProcessExecutor

    seconds = 120.0 if quick else 3600.0
    path = folder / "long.tdms"
    t0 = time.perf_counter()
    n = _write_tdms(path, long_recording(seconds), FS, dtype=np.float32)
    write_s = time.perf_counter() - t0
    before = _peak_rss_mb()
    with ProcessExecutor(n_workers=2) as ex:
        run = _run([path], folder / "long.parquet", ex, 5.0)
    run.pop("X")
    peak = _peak_rss_mb()
    path.unlink()
    return {"recording_s": seconds, "samples_per_channel": n,
            "file_mb": 2 * n * 4 / 2**20, "in_memory_float64_mb": 2 * n * 8 / 2**20,
            "write_s": write_s, **run, "peak_before_extraction": before,
            "peak_after_extraction": peak}


def main(quick: bool = False) -> dict[str, Any]:
    import scipy.linalg  # noqa: F401  (load SciPy's BLAS before limiting it)
    from threadpoolctl import threadpool_limits

    warnings.simplefilter("ignore")
    os.environ["PYTHONWARNINGS"] = "ignore"  # NOFRF convergence warnings in the workers
    threadpool_limits(limits=1)  # the serial run uses one core, like each worker
    with tempfile.TemporaryDirectory(prefix="toolwatch-bench-") as tmp:
        folder = Path(tmp)
        # the long run first: ru_maxrss is a high-water mark of the whole process
        result = {"cores": len(os.sched_getaffinity(0)), "long_recording": long_run(folder, quick)}
        result["stages"] = stages(folder, quick)
        result["startup"] = startup(folder)
        result["throughput"] = throughput(folder, quick)
    return result


if __name__ == "__main__":
    import json

    if "--startup" in sys.argv:  # the start-up figures alone
        with tempfile.TemporaryDirectory(prefix="toolwatch-bench-") as tmp:
            print(json.dumps(startup(Path(tmp)), indent=2))
    elif "--stages" in sys.argv:  # the stage breakdown alone
        import scipy.linalg  # noqa: F401  (load SciPy's BLAS before limiting it)
        from threadpoolctl import threadpool_limits

        warnings.simplefilter("ignore")
        threadpool_limits(limits=1)
        with tempfile.TemporaryDirectory(prefix="toolwatch-bench-") as tmp:
            print(json.dumps(stages(Path(tmp), "--quick" in sys.argv), indent=2))
    else:
        print(json.dumps(main(quick="--quick" in sys.argv), indent=2))
