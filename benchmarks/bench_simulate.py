"""Speed of the milling simulator, with the textbook axial-slice force model as peer.

1. Force evaluation: the closed-form integral of a helical tooth's force
   (``toolwatch.simulate._kernel.tooth_force``) against the usual time-domain route, the
   end mill cut into axial slices (Altintas' textbook form), numba-compiled too, at
   20 and 80 slices; calls per second and the slices' error against the closed form.
2. Round cuts: one round cut of the paper (30 snapshots of 1 s at 51.2 kHz plus run-in)
   in this process: wall and CPU seconds (CPU time is the steadier figure on a shared
   machine), CPU ms per snapshot, simulated samples per second, CPU time scaled to 108
   round cuts; the same with linear bearings in the same run.
3. The experiment: ``simulate_experiment`` over ``toolwatch.parallel``'s process pool
   with every core: wall time, disk per round cut (int32 TDMS), extrapolated to the
   paper's 3 tools x 36 round cuts when fewer are run (``--quick``: 4 round cuts of 30
   snapshots; full: all 108, written under ``benchmarks/results/simulate/``).

Run: ``python benchmarks/bench_simulate.py [--quick | --round]`` or through
``benchmarks/run.py`` (``--round``: section 2 alone).
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

HERE = Path(__file__).resolve().parent
FOLDER = HERE / "results" / "simulate"


@njit(cache=True)
def sliced_force(phi_j, lag, st, ex, k_beta, a, b, c, ktc, krc, kte, kre, n):
    """Peer: the tooth as ``n`` axial slices, each with its own angle (textbook form)."""
    dz = lag / k_beta / n
    fx = 0.0
    fy = 0.0
    for i in range(n):
        phi = phi_j - k_beta * (i + 0.5) * dz
        ang = phi % (2 * math.pi)
        if ang < st or ang > ex:
            continue
        s, co = math.sin(phi), math.cos(phi)
        h = a * s + b * co + c
        ft = kte * dz
        fr = kre * dz
        if h > 0:
            ft += ktc * h * dz
            fr += krc * h * dz
        fx += -ft * co - fr * s
        fy += ft * s - fr * co
    return fx, fy


@njit(cache=True)
def _loop_closed(phis, lag, st, ex, kb, a, b):
    out = 0.0
    for p in phis:
        fx, fy, _ = _tooth_force(p, lag, st, ex, kb, a, b, 0.0, 1544.3, 219.4, 24.0, 43.0,
                                 0.0, 0.0, 0.3)
        out += fx + fy
    return out


@njit(cache=True)
def _loop_sliced(phis, lag, st, ex, kb, a, b, n):
    out = 0.0
    for p in phis:
        fx, fy = sliced_force(p, lag, st, ex, kb, a, b, 0.0, 1544.3, 219.4, 24.0, 43.0, n)
        out += fx + fy
    return out


from toolwatch.simulate._kernel import tooth_force as _tooth_force  # noqa: E402


def force_evaluation(n_calls: int) -> dict[str, Any]:
    from toolwatch.simulate import MillingConfig

    cfg = MillingConfig()
    st, ex = cfg.immersion_angles()
    kb = 2 * math.tan(math.radians(cfg.helix_deg)) / cfg.diameter_mm
    lag = kb * cfg.axial_depth_mm
    phis = np.random.default_rng(0).uniform(0, 2 * np.pi, n_calls)
    a, b = cfg.feed_per_tooth_mm, 0.004
    _loop_closed(phis[:10], lag, st, ex, kb, a, b)
    t0 = time.perf_counter()
    _loop_closed(phis, lag, st, ex, kb, a, b)
    closed = time.perf_counter() - t0
    out: dict[str, Any] = {"calls": n_calls, "closed_form_ns_per_call": closed / n_calls * 1e9}
    engaged = []
    for p in phis[:2000]:
        fx, fy, _ = _tooth_force(p, lag, st, ex, kb, a, b, 0.0, 1544.3, 219.4, 24.0, 43.0,
                                 0.0, 0.0, 0.3)
        engaged.append((p, fx, fy))
    for n in (20, 80):
        _loop_sliced(phis[:10], lag, st, ex, kb, a, b, n)
        t0 = time.perf_counter()
        _loop_sliced(phis, lag, st, ex, kb, a, b, n)
        dt = time.perf_counter() - t0
        err = max(math.hypot(fx - sx, fy - sy) for (p, fx, fy) in engaged
                  for sx, sy in [sliced_force(p, lag, st, ex, kb, a, b, 0.0, 1544.3, 219.4,
                                              24.0, 43.0, n)])
        out[f"slices_{n}_ns_per_call"] = dt / n_calls * 1e9
        out[f"slices_{n}_over_closed_form"] = dt / closed
        out[f"slices_{n}_max_error_n"] = err
    return out


def one_round() -> dict[str, Any]:
    """One round cut (30 snapshots) in this process, the default simulator and, in the
    same run, the same with linear bearings (the cost of the bearing correction)."""
    from toolwatch.simulate import MillingConfig
    from toolwatch.simulate._experiment import _simulate_counts

    out: dict[str, Any] = {}
    for name, cfg in (("default", MillingConfig()),
                      ("linear_bearings", MillingConfig(bearing_mode=None))):
        _simulate_counts(cfg, 1, 1, 1, 1, 0)  # compile / load the numba cache
        t0, c0 = time.perf_counter(), time.process_time()
        cu, _, _, _ = _simulate_counts(cfg, 1, 3, 1, 30, 0)
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[name] = {"seconds": dt, "cpu_seconds": cpu, "cpu_ms_per_snapshot": cpu / 30 * 1e3,
                     "samples_per_channel": int(cu.size),
                     "msamples_per_s": cu.size / dt / 1e6,
                     "full_scale_cpu_seconds": cpu * 108}
    return out


def experiment(quick: bool) -> dict[str, Any]:
    from toolwatch.parallel import available_cores, get_executor
    from toolwatch.simulate import simulate_experiment

    shutil.rmtree(FOLDER, ignore_errors=True)
    tools, layers, rounds = (1, 1, 4) if quick else (3, 6, 6)
    n_rounds = tools * layers * rounds
    cores = available_cores()
    with get_executor("processes", n_workers=cores) as ex:
        list(ex.map(_warm, range(cores)))
        t0 = time.perf_counter()
        manifest = simulate_experiment(FOLDER, tools=tools, layers=layers, rounds=rounds,
                                       snapshots=30, executor=ex)
        dt = time.perf_counter() - t0
    files = [FOLDER / line.split(",")[0] for line in manifest.read_text().splitlines()[1:]]
    size = sum(f.stat().st_size for f in files)
    out = {"workers": cores, "round_cuts": n_rounds, "seconds": dt,
           "mb_per_round_cut": size / n_rounds / 1e6,
           "full_scale_seconds": dt / n_rounds * 108,
           "full_scale_gb": size / n_rounds * 108 / 1e9}
    if quick:
        shutil.rmtree(FOLDER, ignore_errors=True)
    return out


def _warm(_: int) -> int:
    from toolwatch.simulate import MillingConfig
    from toolwatch.simulate._experiment import _simulate_counts

    _simulate_counts(MillingConfig(snapshot_s=0.05), 1, 1, 1, 1, 0)
    return 0


def main(quick: bool = False) -> dict[str, Any]:
    return {
        "force_evaluation": force_evaluation(200_000 if quick else 2_000_000),
        "one_round_cut": one_round(),
        "experiment": experiment(quick),
    }


if __name__ == "__main__":
    if "--round" in sys.argv:  # the per-snapshot figure alone
        print(json.dumps(one_round(), indent=2))
    else:
        print(json.dumps(main(quick="--quick" in sys.argv), indent=2))
