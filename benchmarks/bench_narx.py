"""FROLS speed: toolwatch against SysIdentPy 0.9 in one run, plus per-segment identify time.

1. 50,000 samples, ny = nu = 4, degree 3 with the constant (165 candidates), 20 terms:
   toolwatch ``frols_signals`` (the route ``identify`` takes: DᵀD from product sums of the
   lagged signals, only the selected columns formed) against SysIdentPy ``FROLS``
   (LeastSquares, order_selection=False), each from the raw signals; the selected terms
   must be the same. Wall time (best of repeats) and tracemalloc peak memory. Also timed:
   toolwatch's dictionary route, ``build_dictionary`` + ``frols`` (D formed, one syrk).
2. A record starting from rest (500 zero samples): the ERRs of both (SysIdentPy 0.9's
   Householder step meets sign(0) = 0 there).
3. ``identify`` (dictionary, FROLS, λ search by differential evolution) on a 1-s segment at
   6.4 kHz (6400 samples, default ny = nu = 4, degree 3, 20 terms): median time on one core
   (BLAS limited to one thread by default, for both libraries).

Run: ``.venv/bin/python benchmarks/bench_narx.py [--quick] [--repeats N] [--json OUT]``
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
from threadpoolctl import threadpool_limits

from toolwatch.narx import Term, build_dictionary, candidate_terms, frols, frols_signals, identify


def system(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, n)
    e = 0.02 * rng.standard_normal(n)
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = (-0.605 * y[t - 1] - 0.163 * y[t - 2] ** 2 + 0.588 * u[t - 1]
                - 0.24 * u[t - 2] + 0.1 * y[t - 1] * u[t - 1] + e[t])
    return u, y


def timed(fn, repeats: int):
    """Best wall-clock and best CPU time of ``repeats`` calls, and the tracemalloc peak.

    Both libraries run single-threaded here, so on a machine shared with other jobs the
    CPU time is the better estimate of what an idle core takes.
    """
    best, best_cpu = np.inf, np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return best, best_cpu, peak / 2**20, out


def sysidentpy_term(code: np.ndarray) -> Term:
    y_lags = [int(c) - 1000 for c in code if 1000 < c < 2000]
    u_lags = [int(c) - 2000 for c in code if c > 2000]
    return Term(tuple(y_lags), tuple(u_lags))


def bench_frols(repeats: int) -> dict:
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    from sysidentpy.parameter_estimation import LeastSquares

    u, y = system(50_000, seed=0)

    cands = candidate_terms(4, 4, 3, constant=True)

    def ours():
        sel = frols_signals(u, y, 4, 4, 3, constant=True, max_terms=20)
        return [cands[i] for i in sel.indices], len(cands)

    def ours_dictionary():
        D, target, _ = build_dictionary(u, y, 4, 4, 3, constant=True)
        return [cands[i] for i in frols(D, target, max_terms=20).indices]

    def theirs():
        model = FROLS(xlag=4, ylag=4, basis_function=Polynomial(degree=3),
                      estimator=LeastSquares(), order_selection=False, n_terms=20)
        model.fit(X=u[:, None], y=y[:, None])
        return [sysidentpy_term(c) for c in model.final_model]

    t_ours, cpu_ours, mem_ours, (terms_ours, m) = timed(ours, repeats)
    t_dict, cpu_dict, mem_dict, terms_dict = timed(ours_dictionary, repeats)
    t_theirs, cpu_theirs, mem_theirs, terms_theirs = timed(theirs, max(1, repeats // 3))
    return {"n_samples": 50_000, "n_candidates": m, "n_terms": 20,
            "toolwatch_s": t_ours, "sysidentpy_s": t_theirs, "speedup": t_theirs / t_ours,
            "toolwatch_cpu_s": cpu_ours, "sysidentpy_cpu_s": cpu_theirs,
            "speedup_cpu": cpu_theirs / cpu_ours,
            "toolwatch_peak_mib": mem_ours, "sysidentpy_peak_mib": mem_theirs,
            "dictionary_route_s": t_dict, "dictionary_route_cpu_s": cpu_dict,
            "dictionary_route_peak_mib": mem_dict,
            "dictionary_route_speedup_cpu": cpu_theirs / cpu_dict,
            "dictionary_route_same_terms": terms_dict == terms_ours,
            "same_terms_same_order": terms_ours == terms_theirs,
            "same_term_set": set(terms_ours) == set(terms_theirs),
            "terms": [t.name for t in terms_ours]}


def leading_zeros() -> dict:
    """ERR on a record that starts from rest (500 zero samples), both libraries."""
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    from sysidentpy.parameter_estimation import LeastSquares

    u, y = system(2000, seed=2)
    u[:500] = 0.0
    y = np.zeros(2000)
    noise = 0.01 * np.random.default_rng(3).standard_normal(2000)
    for t in range(502, 2000):
        y[t] = (-0.605 * y[t - 1] - 0.163 * y[t - 2] ** 2 + 0.588 * u[t - 1]
                - 0.24 * u[t - 2] + noise[t])
    D, target, cands = build_dictionary(u, y, 2, 2, 2, constant=True)
    ours = frols(D, target, max_terms=4)
    model = FROLS(xlag=2, ylag=2, basis_function=Polynomial(degree=2), estimator=LeastSquares(),
                  order_selection=False, n_terms=4)
    model.fit(X=u[:, None], y=y[:, None])
    return {"toolwatch_terms": [cands[i].name for i in ours.indices],
            "toolwatch_err": ours.err.tolist(),
            "sysidentpy_terms": [sysidentpy_term(c).name for c in model.final_model],
            "sysidentpy_err": [float(v) for v in model.err[:4]]}


def bench_identify(repeats: int) -> dict:
    u, y = system(6400, seed=1)
    identify(u, y, fs=6400.0)
    times = []
    for _ in range(repeats * 10):
        t0 = time.perf_counter()
        model = identify(u, y, fs=6400.0)
        times.append(time.perf_counter() - t0)
    return {"n_samples": 6400, "median_ms": 1e3 * float(np.median(times)),
            "p90_ms": 1e3 * float(np.percentile(times, 90)),
            "lambda_evaluations": model.extra["lambda_search"]["evaluations"]}


def main(quick: bool = False, repeats: int | None = None, threads: int = 1) -> dict:
    """Run the three parts on ``threads`` BLAS threads.

    ``quick``: two repeats (a smoke run; the best of them is reported, so loading the
    compiled kernels in the first does not count).
    """
    n = (2 if quick else 5) if repeats is None else repeats
    with threadpool_limits(limits=threads):
        return {"frols": bench_frols(n), "identify": bench_identify(n),
                "leading_zeros": leading_zeros(), "threads": threads}


def report(res: dict) -> None:
    f = res["frols"]
    print(f"FROLS, {f['n_samples']} samples, {f['n_candidates']} candidates, 20 terms")
    for label, key in (("toolwatch ", "toolwatch"), ("SysIdentPy", "sysidentpy")):
        print(f"  {label} {f[key + '_s'] * 1e3:9.1f} ms  peak {f[key + '_peak_mib']:7.1f} MiB")
    print(f"  CPU time {f['toolwatch_cpu_s'] * 1e3:.1f} ms against "
          f"{f['sysidentpy_cpu_s'] * 1e3:.1f} ms: {f['speedup_cpu']:.1f}x")
    print(f"  toolwatch, dictionary formed (build_dictionary + frols) "
          f"{f['dictionary_route_s'] * 1e3:.1f} ms, CPU {f['dictionary_route_cpu_s'] * 1e3:.1f} ms "
          f"({f['dictionary_route_speedup_cpu']:.1f}x), peak "
          f"{f['dictionary_route_peak_mib']:.1f} MiB, same terms: "
          f"{f['dictionary_route_same_terms']}")
    print(f"  speed-up {f['speedup']:.1f}x; same terms in the same order: "
          f"{f['same_terms_same_order']} (same set: {f['same_term_set']})")
    i = res["identify"]
    print(f"identify, 6400 samples with λ search: median {i['median_ms']:.1f} ms, "
          f"p90 {i['p90_ms']:.1f} ms ({i['lambda_evaluations']} λ evaluations)")
    z = res["leading_zeros"]
    print("record starting from rest (500 zeros), 4 terms:")
    for lib in ("toolwatch", "sysidentpy"):
        pairs = ", ".join(f"{t} {e:.4f}" for t, e in zip(z[lib + "_terms"], z[lib + "_err"],
                                                          strict=True))
        print(f"  {lib:10} {pairs}; sum ERR {sum(z[lib + '_err']):.4f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two repeats (smoke run)")
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--threads", type=int, default=1,
                        help="BLAS threads for both libraries (default 1: one core each)")
    args = parser.parse_args()
    results = main(quick=args.quick, repeats=args.repeats, threads=args.threads)
    report(results)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
