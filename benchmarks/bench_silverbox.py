"""Silverbox benchmark: free-run RMS error (mV) of toolwatch's NARX and SysIdentPy's, one run.

Split of the nonlinear_benchmarks package as used in SysIdentPy's documentation:
estimation = first 75% of samples 40650-127400; tests = arrow 100-40575 and arrow without
extrapolation 100-32100; free-run simulation, the first 50 samples of each test give the
initial conditions and are not scored.

toolwatch's structure (lags, number of terms) is chosen on a validation part of the
estimation data only (its last 20%, by free-run NMSE), never on the tests.

Run: ``.venv/bin/python benchmarks/bench_silverbox.py [--quick | --skip-sysidentpy] [--json OUT]``
(or through ``benchmarks/run.py``, which calls ``main(quick)``).
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy.linalg  # noqa: F401  (SciPy's BLAS loaded before the limit: it caps loaded ones)
from scipy.io import loadmat
from threadpoolctl import threadpool_limits

from toolwatch._errors import ModelError
from toolwatch.narx import (
    NarxModel,
    candidate_terms,
    dictionary_columns,
    frols_signals,
    identify,
    search_lambda,
)

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "silverbox"
FS = 1e7 / 2**14
TESTS = {"arrow": (100, 40575), "arrow_no_extrapolation": (100, 32100)}
N_INIT = 50
LAGS = (4, 6, 8)
SIZES = (10, 20, 30, 40, 50, 60)
VALIDATION = 0.2


def load() -> tuple[np.ndarray, np.ndarray]:
    data = loadmat(DATA / "SNLS80mV.mat")
    return data["V1"].ravel().astype(float), data["V2"].ravel().astype(float)


def estimation_split(u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    start, stop = 40650, 127400
    n = int(0.75 * (stop - start))
    return u[start:start + n], y[start:start + n]


def rms_mv(sim: np.ndarray, y: np.ndarray) -> float:
    with np.errstate(all="ignore"):
        return float(1e3 * np.sqrt(np.mean((sim[N_INIT:] - y[N_INIT:]) ** 2)))


def score(simulate, u: np.ndarray, y: np.ndarray) -> dict[str, float]:
    out = {}
    for name, (a, b) in TESTS.items():
        out[name] = rms_mv(simulate(u[a:b], y[a:b]), y[a:b])
    return out


def select_structure(ue: np.ndarray, ye: np.ndarray) -> tuple[dict, list]:
    """Lags and model size by free-run NMSE on the validation part (one FROLS pass per lag)."""
    n_val = int(round(VALIDATION * len(ye)))
    n_fit = len(ye) - n_val
    table = []
    for lag in LAGS:
        cands = candidate_terms(lag, lag, 3)
        sel = frols_signals(ue[:n_fit], ye[:n_fit], lag, lag, 3, max_terms=max(SIZES))
        W = dictionary_columns(ue[:n_fit], ye[:n_fit], lag, lag, 3, sel.indices)
        target = ye[lag:n_fit]
        for k in SIZES:
            idx = sel.indices[:k]
            try:
                nmse = search_lambda(W[:, :k], target, [cands[i] for i in idx],
                                     ue[n_fit - lag:], ye[n_fit - lag:], fs=FS, skip=lag).nmse
            except ModelError:  # no stable λ for this size: not a candidate
                nmse = float("inf")
            table.append({"ny": lag, "nu": lag, "max_terms": k, "validation_nmse": nmse})
    best = min(table, key=lambda r: r["validation_nmse"])
    return best, table


def run_toolwatch(u: np.ndarray, y: np.ndarray) -> dict:
    ue, ye = estimation_split(u, y)
    t0 = time.perf_counter()
    best, table = select_structure(ue, ye)
    t_select = time.perf_counter() - t0
    kwargs = {"fs": FS, "ny": best["ny"], "nu": best["nu"], "degree": 3,
              "max_terms": best["max_terms"], "validation": VALIDATION}
    t0 = time.perf_counter()
    model = identify(ue, ye, **kwargs)
    t_fit = time.perf_counter() - t0
    tracemalloc.start()
    identify(ue, ye, **kwargs)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    lag = model.max_lag

    def simulate(ut: np.ndarray, yt: np.ndarray, m: NarxModel = model) -> np.ndarray:
        return m.simulate(ut, y0=yt[:lag])

    return {"structure": best, "selection_table": table, "selection_seconds": t_select,
            "fit_seconds": t_fit, "fit_peak_mib": peak / 2**20, "n_terms": model.n_terms,
            "lambda": model.lam, "stability_margin": model.stability_margin,
            "rms_mv": score(simulate, u, y), "summary": model.summary()}


def run_sysidentpy(u: np.ndarray, y: np.ndarray) -> dict:
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    from sysidentpy.parameter_estimation import LeastSquares

    ue, ye = estimation_split(u, y)
    model = FROLS(xlag=14, ylag=14, basis_function=Polynomial(degree=3),
                  estimator=LeastSquares(), err_tol=0.9999, order_selection=False,
                  n_terms=4495)
    tracemalloc.start()  # one fit (60-80 s): timed with tracemalloc on, as stated in docs
    t0 = time.perf_counter()
    model.fit(X=ue[:, None], y=ye[:, None])
    t_fit = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()

    def simulate(ut: np.ndarray, yt: np.ndarray) -> np.ndarray:
        return model.predict(X=ut[:, None], y=yt[:model.max_lag, None]).ravel()

    return {"structure": {"ny": 14, "nu": 14, "degree": 3, "err_tol": 0.9999},
            "fit_seconds": t_fit, "fit_peak_mib": peak / 2**20,
            "n_terms": int(model.n_terms), "rms_mv": score(simulate, u, y)}


def main(quick: bool = False, skip_sysidentpy: bool | None = None, threads: int = 1) -> dict:
    """Both fits on ``threads`` BLAS threads.

    SysIdentPy's fit takes minutes and about 9 GB: it is left out when ``quick`` (unless
    ``skip_sysidentpy=False`` asks for it); toolwatch's structure search and fit always run.
    """
    skip = quick if skip_sysidentpy is None else skip_sysidentpy
    with threadpool_limits(limits=threads):
        u, y = load()
        results = {"toolwatch": run_toolwatch(u, y), "threads": threads}
        if not skip:
            results["sysidentpy"] = run_sysidentpy(u, y)
    return results


def report(results: dict) -> None:
    print(results["toolwatch"]["summary"])
    print(f"\n{'':12} {'arrow mV':>9} {'no-extrap mV':>13} {'terms':>6} {'fit s':>8} "
          f"{'peak MiB':>9}")
    for name in ("toolwatch", "sysidentpy"):
        if name not in results:
            continue
        r = results[name]
        print(f"{name:12} {r['rms_mv']['arrow']:>9.3f} "
              f"{r['rms_mv']['arrow_no_extrapolation']:>13.3f} {r['n_terms']:>6} "
              f"{r['fit_seconds']:>8.2f} {r['fit_peak_mib']:>9.0f}")
    tw = results["toolwatch"]
    print(f"toolwatch structure {tw['structure']} chosen on validation in "
          f"{tw['selection_seconds']:.1f} s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="leave SysIdentPy out")
    parser.add_argument("--skip-sysidentpy", action="store_true")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--threads", type=int, default=1,
                        help="BLAS threads for both libraries (default 1: one core each)")
    args = parser.parse_args()
    out = main(quick=args.quick, skip_sysidentpy=args.skip_sysidentpy or None,
               threads=args.threads)
    report(out)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=float))
