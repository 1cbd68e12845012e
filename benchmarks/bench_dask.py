"""The demo's feature extraction on every executor: serial, 2 processes, Dask, a "cluster".

The demo's work (``run_demo``: the simulator's TDMS round cuts, 30 snapshots of 1 s at
51.2 kHz each, the NOFRF and signal-statistics feature sets in one pass) on a slice of
its round cuts, the same files for every run, each run writing fresh tables:

1. ``serial, BLAS default``: in this process with the BLAS libraries' own thread count
   (``SerialExecutor(blas_threads=None)``, what ``--workers 1`` ran before issue 17);
2. ``serial``: the same with one BLAS thread (the default now);
3. ``processes x2``: ``ProcessExecutor(2)``, tasks sized automatically;
4. ``dask x2``: a ``distributed.LocalCluster`` of 2 worker processes, tasks sized
   automatically, and ``dask x2 as before`` (``chunksize=1``, Dask's profiler and its
   nanny's heap setting: what Dask ran before issue 17);
5. ``dask cluster x2``: a scheduler and a ``dask worker --nworkers 2`` started as
   separate commands (as on a cluster), the recordings copied to a shared folder the
   workers read from and run from another directory; this process only plans and writes.

Every pool is started and warmed up (imports, numba caches, the NOFRF excitation plan)
on one other round cut before its timed run; its start-up is reported apart. Times are
wall seconds and CPU seconds (user + system) of this process and of its worker processes
(psutil); speed-ups are against ``serial`` in the same run. Every table must equal the
serial one. The load average is reported beside the figures: on a shared machine the
wall-time ratios are only as good as the idle cores.

Run: ``python benchmarks/bench_dask.py [--round-cuts N]`` (default 6 round cuts, 180
snapshots; the demo has 108 round cuts, 3240 snapshots). Figures: docs/scaling.md.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)

from _procs import cpu_seconds  # noqa: E402

LENGTH = 1.0  # the demo's snapshots: 1 s, back to back
KW = {"length": LENGTH, "every": LENGTH}


def _extractors() -> dict[str, Any]:
    from toolwatch.features import NofrfExtractor, SignalStatsExtractor

    return {"nofrf": NofrfExtractor(), "stats": SignalStatsExtractor(channel="output")}


def _timed(fn: Callable[[], Any]) -> tuple[Any, dict[str, float]]:
    load = os.getloadavg()[0]
    c0, w0 = cpu_seconds(), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - w0
    c1 = cpu_seconds()
    return out, {"wall_s": wall, "cpu_main_s": c1[0] - c0[0],
                 "cpu_workers_s": c1[1] - c0[1], "load_average_1min": load}


def _run(files: list[Path], out: Path, executor: Any, chunksize: int | None = None
         ) -> dict[str, float]:
    from toolwatch.extract import extract_features

    out.mkdir(parents=True, exist_ok=True)
    outputs = {name: out / f"{name}.parquet" for name in _extractors()}
    summaries, timing = _timed(lambda: extract_features(
        [str(f) for f in files], outputs, _extractors(), executor=executor,
        chunksize=chunksize, overwrite=True, **KW))
    timing["snapshots"] = summaries["nofrf"].n_segments
    timing["failed"] = summaries["nofrf"].n_failed
    return timing


def _tables(out: Path) -> dict[str, np.ndarray]:
    from toolwatch.features import read_features

    return {name: read_features(out / f"{name}.parquet")[1] for name in _extractors()}


def _external_cluster(tmp: Path, workdir: Path) -> tuple[str, list[subprocess.Popen[bytes]]]:
    """A scheduler and one ``dask worker --nworkers 2`` started as commands (a cluster)."""
    dask = str(Path(sys.executable).with_name("dask"))
    sched_file = tmp / "scheduler.json"
    log = open(tmp / "cluster.log", "wb")  # noqa: SIM115 - lives with the processes
    procs = [subprocess.Popen([dask, "scheduler", "--scheduler-file", str(sched_file),
                               "--port", "0", "--dashboard-address", ":0"],
                              stdout=log, stderr=log, cwd=workdir)]
    for _ in range(600):
        if sched_file.exists() and sched_file.stat().st_size:
            break
        time.sleep(0.1)
    address = json.loads(sched_file.read_text())["address"]
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    env["DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED"] = "False"  # as docs/scaling.md says
    procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2",
                                   "--nthreads", "1", "--no-dashboard",
                                   "--local-directory", str(workdir)],
                                  stdout=log, stderr=log, cwd=workdir, env=env))
    return address, procs


def _wait_for_workers(client: Any, n: int) -> None:
    client.wait_for_workers(n, timeout=120)


def main(n_round_cuts: int = 6) -> dict[str, Any]:
    from toolwatch.parallel import DaskExecutor, ProcessExecutor, SerialExecutor
    from toolwatch.simulate import simulate_experiment

    tmp = Path(tempfile.mkdtemp(prefix="bench-dask-", dir=os.environ.get("BENCH_TMP")))
    results: dict[str, Any] = {"round_cuts": n_round_cuts, "cores": os.cpu_count(),
                               "affinity": len(os.sched_getaffinity(0))}
    procs: list[subprocess.Popen[bytes]] = []
    try:
        with ProcessExecutor(2) as ex:  # the demo's simulator, the demo's settings
            layers = -(-(n_round_cuts + 1) // 6)
            simulate_experiment(tmp / "cache", tools=1, layers=layers, rounds=6,
                                snapshots=30, executor=ex)
        all_files = sorted((tmp / "cache").glob("*.tdms"))
        warm, files = all_files[:1], all_files[1:1 + n_round_cuts]
        runs: dict[str, dict[str, float]] = {}

        for name, blas in (("serial, BLAS default", None), ("serial", "auto")):
            ex = SerialExecutor(blas_threads=blas)
            _run(warm, tmp / "warm", ex)
            runs[name] = _run(files, tmp / name.replace(", ", "_").replace(" ", "_"), ex)
        reference = _tables(tmp / "serial")

        def pooled(name: str, make: Callable[[], Any], chunksize: int | None = None,
                   inputs: list[Path] | None = None) -> None:
            _, start = _timed(lambda: pool.__setitem__(0, make()))
            ex = pool[0]
            try:
                _, warmed = _timed(lambda: _run(inputs[:1] if inputs else warm,
                                                tmp / f"warm_{len(runs)}", ex))
                out = tmp / f"run_{len(runs)}"
                runs[name] = {**_run(inputs[1:] if inputs else files, out, ex, chunksize),
                              "start_s": start["wall_s"], "warm_up_s": warmed["wall_s"]}
                got = _tables(out)
                runs[name]["same_tables_as_serial"] = all(
                    np.array_equal(got[k], reference[k], equal_nan=True) for k in got)
            finally:
                ex.close()

        pool: dict[int, Any] = {}
        pooled("processes x2", lambda: ProcessExecutor(2))
        pooled("dask x2", lambda: DaskExecutor(n_workers=2))
        pooled("dask x2 as before (1 snapshot/task, profiler, Dask's heap)",
               lambda: DaskExecutor(n_workers=2, profile=True, heap_reuse=False), chunksize=1)

        # a "cluster": recordings in a shared folder, scheduler and workers started apart
        shared = tmp / "shared"
        shared.mkdir()
        for f in [*warm, *files]:
            shutil.copy2(f, shared / f.name)
        workdir = tmp / "worker_home"
        workdir.mkdir()
        address, procs = _external_cluster(tmp, workdir)

        def connect() -> Any:
            ex = DaskExecutor(address, timeout=60)
            _wait_for_workers(ex.client, 2)
            ex.n_workers = 2
            return ex

        pooled("dask cluster x2 (shared folder)", connect,
               inputs=[shared / f.name for f in [*warm, *files]])
        base = runs["serial"]["wall_s"]
        for r in runs.values():
            r["speedup_vs_serial"] = base / r["wall_s"]
            r["cpu_per_snapshot_ms"] = 1e3 * (r["cpu_main_s"] + r["cpu_workers_s"]) / max(
                1, r["snapshots"])
            r["wall_per_snapshot_ms"] = 1e3 * r["wall_s"] / max(1, r["snapshots"])
        results["runs"] = runs
        return results
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    n = 6
    if "--round-cuts" in sys.argv:
        n = int(sys.argv[sys.argv.index("--round-cuts") + 1])
    print(json.dumps(main(n), indent=2))
