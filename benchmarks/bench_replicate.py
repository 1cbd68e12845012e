"""The replication over seeds (issue 12): wall and CPU time, and the extrapolation to K = 10.

Runs :func:`toolwatch.study.replicate` on a pool of worker processes (2 by default, the
development machine's cores) and reports:

- wall seconds of each stage (lives: simulation and feature extraction; charts: every
  feature set × chart on every life and the sensitivity grid; figure);
- CPU seconds (user + system) of this process and of the workers (psutil), and the
  1-minute load average before and after (the machine may be shared);
- per life, the seconds spent simulating and extracting (from ``done.json``);
- the extrapolation to the full K = 10 run: CPU per life (lives and charts stages) times
  ``10 × (tools + 2)`` lives, over the workers — a lower bound for the wall time on an
  idle machine of that many cores (the target: under 30 minutes on 2 cores).

The replication's own results (``replication.json``, ``replication.png``) are left in
the output folder; docs/study.md quotes them with the command that produced them.

Run: ``python benchmarks/bench_replicate.py [--quick] [--seeds K] [--tools N]
[--workers W] [--out DIR]`` (default: full scale, K = 10, 3 tools, 2 workers, output in
``out/bench_replicate``). A rerun with the same output folder resumes: finished lives
are reused (and reported as such; their time is not counted again).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any


def _cpu() -> tuple[float, float]:
    """CPU seconds of this process and of its live workers (``_procs.cpu_seconds``)."""
    here = os.path.dirname(os.path.abspath(__file__))
    if here not in sys.path:
        sys.path.insert(0, here)
    from _procs import cpu_seconds

    return cpu_seconds()


def main(quick: bool = False, seeds: int = 10, tools: int | None = None, workers: int = 2,
         out: str | None = None) -> dict[str, Any]:
    """Run the replication once and return its timings and extrapolation."""
    from toolwatch.parallel import ProcessExecutor
    from toolwatch.study import REPLICATE_SCALES, replicate

    scale = REPLICATE_SCALES["quick" if quick else "full"]
    n_tools = scale["tools"] if tools is None else tools
    folder = Path(out or "out/bench_replicate")
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    worker_cpu = 0.0
    with ProcessExecutor(workers) as executor:
        c0 = _cpu()
        doc = replicate(seeds=seeds, tools=tools, quick=quick, out_dir=folder,
                        executor=executor)
        c1 = _cpu()  # before the pool closes: the workers are still children
        worker_cpu = c1[1] - c0[1]
    wall = time.perf_counter() - t0
    lives = doc["lives"]
    fresh = [life for life in lives if not life["reused"]]
    per_life = {k: (sum(life[k] for life in fresh) / len(fresh) if fresh else None)
                for k in ("simulate_s", "extract_s")}
    n_lives = len(lives)
    target_lives = 10 * (n_tools + 2)
    cpu_life = (sum(life["cpu_s"] for life in fresh) / len(fresh)) if fresh else None
    cpu_chart = sum(life["charts_cpu_s"] for life in lives) / n_lives
    cpu_k10 = None if cpu_life is None else (cpu_life + cpu_chart) * target_lives
    result = {
        "quick": quick, "seeds": seeds, "tools": n_tools, "workers": workers,
        "lives": n_lives, "lives_computed": len(fresh),
        "wall_s": wall, "stages_wall_s": doc["timings_s"],
        "cpu_s": {"main": c1[0] - c0[0], "workers": worker_cpu},
        "load_average": {"before": load0, "after": os.getloadavg()[0]},
        "per_life_s": {**per_life, "cpu_lives_stage": cpu_life, "cpu_charts_stage": cpu_chart},
        "extrapolated_k10": {
            "lives": target_lives, "cpu_s": cpu_k10,
            "wall_s_lower_bound_on_idle_cores": None if cpu_k10 is None else cpu_k10 / workers,
            "note": ("CPU per computed life (simulation and features) plus per life "
                     f"(charts and grid), times {target_lives} lives, over {workers} cores; "
                     "a lower bound: pool start-up, stragglers, the main process's summary "
                     "and other load come on top"),
        },
        "results": str(folder / "replication.json"),
    }
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--tools", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    json.dump(main(args.quick, args.seeds, args.tools, args.workers, args.out), sys.stdout,
              indent=2)
    sys.stdout.write("\n")
