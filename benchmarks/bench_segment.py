"""Per-segment latency of the NOFRF feature extraction, its stage breakdown, FROLS vs SysIdentPy.

One core (the process is pinned to one CPU and BLAS to one thread), the default
``NofrfExtractor`` (detrend, decimate 51.2 kHz -> 2560 Hz, NARX lags 4/4, degree 3,
20 terms, λ searched, GALEs to order 3, 243 features) on 1-s, 51.2 kHz two-channel
segments. Budget (issue 7): median <= 25 ms.

Breakdown: cProfile over the same segments; the cumulative time of each stage's entry
function, scaled to the un-profiled median (profiling inflates Python-heavy stages, so
the shares are approximate).

Peer: the FROLS term selection of SysIdentPy 0.9.0 on the same pre-processed segment,
same lags, degree and number of terms, against ``frols_signals`` here (the route
``identify`` takes)
(with the constant term, which SysIdentPy always offers); whether the selected terms
are the same, in the same order, is reported as a cross-check.
"""

from __future__ import annotations

import cProfile
import os
import pstats
import statistics
import time
import warnings
from typing import Any

import numpy as np

#: stage name -> (module path suffix, function name) of its entry point
STAGES = {
    "preprocess": ("toolwatch/preprocess.py", "apply"),
    "gram": ("toolwatch/narx/_dictionary.py", "lagged_gram"),
    "frols": ("toolwatch/narx/_frols.py", "_frols_signals"),
    "lambda_search": ("toolwatch/narx/_estimate.py", "_search"),
    "identify_total": ("toolwatch/narx/_estimate.py", "identify"),
    "gales_nofrf": ("toolwatch/nofrf/_nofrf.py", "evaluate"),
    "extract_total": ("toolwatch/features/_nofrf.py", "extract"),
}


def one_core() -> None:
    """Pin this process to one CPU and its BLAS to one thread."""
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    except AttributeError:  # pragma: no cover - not on Linux
        pass
    import scipy.linalg  # noqa: F401  (load SciPy's BLAS before limiting it)
    from threadpoolctl import threadpool_limits

    globals()["_LIMIT"] = threadpool_limits(limits=1)


def _cumulative(stats: pstats.Stats, path: str, func: str) -> float:
    total = 0.0
    for (filename, _line, name), (_cc, _nc, _tt, ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        if name == func and filename.replace("\\", "/").endswith(path):
            total += ct
    return total


def latency(extractor: Any, segments: list, fs: float) -> dict[str, Any]:
    """Wall-clock and CPU time per segment.

    On a machine shared with other work the pinned core is not ours alone: the CPU time
    of this (single-threaded) process is then the better estimate of the latency on an
    idle core, and the wall-clock time what was observed.
    """
    wall, cpu = [], []
    for u, y in segments:
        t0, c0 = time.perf_counter(), time.process_time()
        extractor.extract(u, y, fs)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    ms = np.array(wall) * 1e3
    cpu_ms = np.array(cpu) * 1e3
    return {"n_segments": len(segments), "median_ms": float(np.median(ms)),
            "p10_ms": float(np.percentile(ms, 10)), "p90_ms": float(np.percentile(ms, 90)),
            "min_ms": float(ms.min()), "median_cpu_ms": float(np.median(cpu_ms)),
            "load_average_1min": os.getloadavg()[0], "budget_ms": 25.0,
            "within_budget": bool(min(np.median(ms), np.median(cpu_ms)) <= 25.0)}


def breakdown(extractor: Any, segments: list, fs: float, median_ms: float) -> dict[str, Any]:
    profile = cProfile.Profile()
    profile.enable()
    for u, y in segments:
        extractor.extract(u, y, fs)
    profile.disable()
    stats = pstats.Stats(profile)
    cum = {k: _cumulative(stats, *v) for k, v in STAGES.items()}
    total = cum["extract_total"]
    n = len(segments)
    parts = {
        "preprocess": cum["preprocess"],
        "gram": cum["gram"],
        "frols": cum["frols"] - cum["gram"],
        "lambda_search": cum["lambda_search"],
        "identify_other": cum["identify_total"] - cum["frols"] - cum["lambda_search"],
        "gales_nofrf": cum["gales_nofrf"],
    }
    parts["features_other"] = total - sum(parts.values())
    out: dict[str, Any] = {"profiled_ms_per_segment": 1e3 * total / n}
    for name, seconds in parts.items():
        share = seconds / total if total > 0 else float("nan")
        out[name] = {"share": share, "ms_at_median": share * median_ms}
    return out


def timed_breakdown(extractor: Any, segments: list, fs: float) -> dict[str, Any]:
    """CPU ms per segment in each stage, by timing the stages' entry points directly.

    Five wrappers per segment cost microseconds, unlike cProfile's per-call overhead,
    so these are the figures to compare with the latency; cProfile finds the stages.
    """
    from collections import defaultdict

    import toolwatch.narx._estimate as estimate
    import toolwatch.narx._frols as frols_module
    from toolwatch.nofrf._nofrf import NofrfPlan
    from toolwatch.preprocess import Preprocessor

    spent: dict[str, float] = defaultdict(float)
    patched = []

    def wrap(owner: Any, name: str, stage: str) -> None:
        original = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            c0 = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                spent[stage] += time.process_time() - c0

        setattr(owner, name, timed)
        patched.append((owner, name, original))

    wrap(Preprocessor, "apply", "preprocess")
    wrap(frols_module, "lagged_gram", "gram")  # called inside _frols_signals
    wrap(estimate, "_frols_signals", "frols")
    wrap(estimate, "_search", "lambda_search")
    wrap(NofrfPlan, "evaluate", "gales_nofrf")
    try:
        c0 = time.process_time()
        for u, y in segments:
            extractor.extract(u, y, fs)
        total = time.process_time() - c0
    finally:
        for owner, name, original in reversed(patched):
            setattr(owner, name, original)
    n = len(segments)
    out = {stage: 1e3 * seconds / n for stage, seconds in spent.items()}
    out["frols"] -= out.get("gram", 0.0)  # selection and refit, the Gram apart
    out["other"] = 1e3 * total / n - sum(out.values())
    out["total"] = 1e3 * total / n
    return {"cpu_ms_per_segment": out}


def _sysidentpy_terms(model: Any) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """SysIdentPy's regressor codes (1000+k: y(t-k), 2000+k: u(t-k), 0: the constant) as
    (y_lags, u_lags), in its order of selection."""
    terms = []
    for row in model.final_model:
        ys = tuple(sorted(int(c) - 1000 for c in row if 1000 < c < 2000))
        us = tuple(sorted(int(c) - 2000 for c in row if c > 2000))
        terms.append((ys, us))
    return terms


def frols_vs_sysidentpy(extractor: Any, segments: list, fs: float,
                        repeats: int) -> dict[str, Any]:
    """Term selection of both on the same pre-processed segments and the same dictionary.

    SysIdentPy's ``Polynomial`` basis always offers the constant term, so toolwatch's
    dictionary has ``constant=True`` here (165 candidates, not the default 164):
    with the constant on one side only, SysIdentPy picks it a few steps in and the two
    greedy paths part from there (``same_terms_share_default_dictionary``).
    """
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    from sysidentpy.parameter_estimation import LeastSquares

    from toolwatch.narx import candidate_terms, frols_signals

    opts = {"ny": 4, "nu": 4, "degree": 3, "max_terms": 20} | extractor.identify
    ny, nu, degree, k = opts["ny"], opts["nu"], opts["degree"], opts["max_terms"]
    ours, peer, same_order, same_set, same_default, err_gap = [], [], [], [], [], []
    cands = candidate_terms(ny, nu, degree, constant=True)
    cands0 = candidate_terms(ny, nu, degree)
    for u, y in segments[:repeats]:
        pre = extractor.preprocess.apply(u, y, fs)
        t0 = time.perf_counter()
        res = frols_signals(pre.u, pre.y, ny, nu, degree, constant=True, max_terms=k)
        ours.append(time.perf_counter() - t0)
        mine = [(tuple(sorted(cands[i].y_lags)), tuple(sorted(cands[i].u_lags)))
                for i in res.indices]
        model = FROLS(order_selection=False, n_terms=k, ylag=ny, xlag=nu,
                      basis_function=Polynomial(degree=degree), estimator=LeastSquares())
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.fit(X=pre.u.reshape(-1, 1), y=pre.y.reshape(-1, 1))
        peer.append(time.perf_counter() - t0)
        theirs = _sysidentpy_terms(model)
        same_order.append(mine == theirs)
        same_set.append(len(set(mine) & set(theirs)) / k)
        err_gap.append(abs(float(res.err.sum()) - float(np.sum(model.err[:k]))))
        default = {(tuple(sorted(cands0[i].y_lags)), tuple(sorted(cands0[i].u_lags)))
                   for i in frols_signals(pre.u, pre.y, ny, nu, degree, max_terms=k).indices}
        same_default.append(len(default & set(theirs)) / k)
    ours_ms, peer_ms = 1e3 * statistics.median(ours), 1e3 * statistics.median(peer)
    return {"samples": int(pre.u.size), "candidates": len(cands), "terms": k,
            "toolwatch_ms": ours_ms, "sysidentpy_ms": peer_ms,
            "speedup_vs_sysidentpy": peer_ms / ours_ms,
            "same_terms_same_order_share": statistics.mean(same_order),
            "same_terms_share": statistics.mean(same_set),
            "max_sum_err_difference": max(err_gap),
            "same_terms_share_default_dictionary": statistics.mean(same_default)}


def main(quick: bool = False) -> dict[str, Any]:
    one_core()
    import sys

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _signals import FS, segment
    from toolwatch.features import NofrfExtractor

    warnings.simplefilter("ignore")  # NOFRF convergence warnings on some segments
    n = 6 if quick else 40
    segments = [segment(seed) for seed in range(n)]
    extractor = NofrfExtractor()
    for u, y in segments[:2]:  # JIT compilation and the excitation plan, not timed
        extractor.extract(u, y, FS)
    lat = latency(extractor, segments, FS)
    return {
        "config": extractor.to_config(),
        "latency": lat,
        "breakdown": breakdown(extractor, segments[: max(3, n // 2)], FS, lat["median_ms"]),
        "timed_breakdown": timed_breakdown(extractor, segments, FS),
        "frols_vs_sysidentpy": frols_vs_sysidentpy(extractor, segments, FS,
                                                   3 if quick else 10),
        "paper_seconds_per_result": [6.0, 10.0],
        "speedup_vs_paper_low": 6.0 / (lat["median_ms"] / 1e3),
    }


def latency_only(n: int = 40) -> dict[str, Any]:
    """Latency and the timed stage breakdown only (no cProfile pass, no peer): the figures
    to compare two versions of the code run one after the other on a shared machine."""
    one_core()
    import sys

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _signals import FS, segment
    from toolwatch.features import NofrfExtractor

    warnings.simplefilter("ignore")
    segments = [segment(seed) for seed in range(n)]
    extractor = NofrfExtractor()
    for u, y in segments[:2]:
        extractor.extract(u, y, FS)
    return {"latency": latency(extractor, segments, FS),
            "timed_breakdown": timed_breakdown(extractor, segments, FS)}


if __name__ == "__main__":
    import json
    import sys

    if "--latency" in sys.argv:
        print(json.dumps(latency_only(6 if "--quick" in sys.argv else 40), indent=2))
    else:
        print(json.dumps(main(quick="--quick" in sys.argv), indent=2))
