"""The demo's stages on a slice of the paper's experiment: CPU seconds per unit of work.

All on one pool of 2 worker processes, warmed up first (spawn, imports, numba caches,
the NOFRF excitation plan: paid once per pool, reported apart); CPU seconds are user +
system of this process and of the workers (psutil), per stage.

1. Simulation: ``simulate_experiment`` of a few round cuts (30 snapshots of 1 s at
   51.2 kHz each); wall and CPU seconds per round cut, disk per round cut.
2. Feature extraction, both ways in the same run on the same files:
   - *two passes* (the previous study): one ``extract_features`` run per feature set
     (NOFRF, then the 8 signal statistics), each reading every snapshot;
   - *one pass* (now): one run with both extractors, every snapshot read once, in the
     workers.
   The tables must be identical. CPU seconds per snapshot, split into this process and
   the workers.
3. The full demo by CPU-time arithmetic: CPU per round cut x 108 plus CPU per snapshot x
   3240, over 2 cores — a lower bound for the wall time on an idle 2-core machine
   (charts, figures and start-up come on top; see docs/performance.md).

4. With ``--study DIR`` (a folder written by ``toolwatch demo``), the stages after the
   extraction on the same warm pool, each both ways in the same run:
   - the 27 charts with the monitor's conditional ARL0 refits (``arl_boot`` 40, the
     monitor's default, which the study never reports) and without (the study's charts
     now); the traces (statistic, limit, alarm, ARL0, notes) must be identical;
   - the 10 figures drawn in this process and on the pool (``make_figures(...,
     executor=)``); the PNGs must be identical pixel for pixel.

CPU times are process times; on a shared machine they grow with the load too (caches,
hyper-threads), so the load average is reported beside them.

Run: ``python benchmarks/bench_demo.py [--quick] [--study DIR]`` (quick: 4 round cuts,
full: 12).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _cpu() -> tuple[float, float]:
    """CPU seconds of this process and of its live workers (``_procs.cpu_seconds``)."""
    here = os.path.dirname(os.path.abspath(__file__))
    if here not in sys.path:
        sys.path.insert(0, here)
    from _procs import cpu_seconds

    return cpu_seconds()


def _timed(fn: Any) -> tuple[Any, dict[str, float]]:
    """Run ``fn()``; its wall time and the CPU time of this process and the workers."""
    load = os.getloadavg()[0]
    c0, w0 = _cpu(), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - w0
    c1 = _cpu()
    return out, {"wall_s": wall, "cpu_main_s": c1[0] - c0[0], "cpu_workers_s": c1[1] - c0[1],
                 "load_average_1min": load}


def main(quick: bool = False, study: str | None = None) -> dict[str, Any]:
    from toolwatch.parallel import get_executor

    layers, rounds = (1, 4) if quick else (2, 6)
    tmp = Path(tempfile.mkdtemp(prefix="bench-demo-"))
    try:
        with get_executor("processes", n_workers=2) as executor:
            out = _measure(tmp, layers, rounds, executor)
            if study is not None:
                out["after_extraction"] = _after_extraction(Path(study), tmp, executor)
            return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _after_extraction(folder: Path, tmp: Path, ex: Any) -> dict[str, Any]:
    """Charts with and without the conditional ARL0, figures here and on the pool."""
    from matplotlib.image import imread

    from toolwatch.report import make_figures
    from toolwatch.study import DEFAULT_CHARTS, load_study
    from toolwatch.study._run import _run_charts

    result = load_study(folder)
    train_where = result.config.get("train_where", "layer <= 2")
    with_refits = {name: {k: v for k, v in spec.items() if k != "arl_boot"}
                   for name, spec in DEFAULT_CHARTS.items()}

    def charts(specs: dict[str, Any]) -> Any:
        return _run_charts(result.manifest, specs, result.features, train_where, [], False,
                           ex, None)

    old, t_old = _timed(lambda: charts(with_refits))
    new, t_new = _timed(lambda: charts(DEFAULT_CHARTS))
    same_traces = old.keys() == new.keys() and all(
        old[k].rows.equals(new[k].rows) and (old[k].alarm, old[k].arl0, old[k].notes)
        == (new[k].alarm, new[k].arl0, new[k].notes) for k in old)
    here, t_here = _timed(lambda: make_figures(result, tmp / "figures_here"))
    pool, t_pool = _timed(lambda: make_figures(result, tmp / "figures_pool", executor=ex))
    same_pngs = list(here) == list(pool) and all(
        np.array_equal(imread(here[k]), imread(pool[k])) for k in here)
    return {"charts": len(new), "charts_with_conditional_arl0": t_old,
            "charts_without": t_new, "same_traces": same_traces, "figures": len(pool),
            "figures_in_this_process": t_here, "figures_on_the_pool": t_pool,
            "same_pngs": same_pngs}


def _measure(tmp: Path, layers: int, rounds: int, ex: Any) -> dict[str, Any]:
    from toolwatch.extract import extract_features
    from toolwatch.features import NofrfExtractor, SignalStatsExtractor, read_features
    from toolwatch.simulate import simulate_experiment

    extractors = {"nofrf": NofrfExtractor(), "stats": SignalStatsExtractor(channel="output")}
    kw = {"length": 1.0, "every": 1.0}
    # start-up (spawn, imports, numba caches, the NOFRF plan) paid once per pool: untimed
    _, startup = _timed(lambda: extract_features(
        sorted(simulate_experiment(tmp / "warm", tools=1, layers=1, rounds=4, snapshots=1,
                                   executor=ex).parent.glob("*.tdms")),
        {n: tmp / f"warm_{n}.parquet" for n in extractors}, extractors, executor=ex, **kw))
    _, sim = _timed(lambda: simulate_experiment(tmp / "cache", tools=1, layers=layers,
                                                rounds=rounds, snapshots=30, executor=ex))
    files = sorted((tmp / "cache").glob("*.tdms"))
    n_rounds = len(files)

    def two_passes() -> int:
        n = 0
        for name, extractor in extractors.items():
            n = extract_features(files, tmp / f"two_{name}.parquet", extractor, executor=ex,
                                 **kw).n_segments
        return n

    def one_pass() -> int:
        outputs = {name: tmp / f"one_{name}.parquet" for name in extractors}
        return extract_features(files, outputs, extractors, executor=ex,
                                **kw)["nofrf"].n_segments

    n_seg, two = _timed(two_passes)
    _, one = _timed(one_pass)
    same = all(np.array_equal(read_features(tmp / f"two_{n}.parquet")[1],
                              read_features(tmp / f"one_{n}.parquet")[1], equal_nan=True)
               for n in extractors)
    sim_round = (sim["cpu_main_s"] + sim["cpu_workers_s"]) / n_rounds
    seg_one = (one["cpu_main_s"] + one["cpu_workers_s"]) / n_seg
    seg_two = (two["cpu_main_s"] + two["cpu_workers_s"]) / n_seg
    full_cpu = 108 * sim_round + 3240 * seg_one
    disk = sum(f.stat().st_size for f in files)
    return {
        "round_cuts": n_rounds, "snapshots": n_seg, "warm_up": startup,
        "simulate": {**sim, "cpu_per_round_cut_s": sim_round,
                     "disk_per_round_cut_mb": disk / n_rounds / 1e6},
        "extract_two_passes": {**two, "cpu_per_snapshot_ms": 1e3 * seg_two},
        "extract_one_pass": {**one, "cpu_per_snapshot_ms": 1e3 * seg_one},
        "one_pass_cpu_saving": 1.0 - seg_one / seg_two,
        "one_pass_wall_speedup": two["wall_s"] / one["wall_s"],
        "same_tables": same,
        "full_demo_cpu_s_simulate_and_extract": full_cpu,
        "full_demo_idle_2_core_lower_bound_s": full_cpu / 2,
    }


if __name__ == "__main__":
    args = sys.argv[1:]
    study_dir = args[args.index("--study") + 1] if "--study" in args else None
    print(json.dumps(main(quick="--quick" in args, study=study_dir), indent=2))
