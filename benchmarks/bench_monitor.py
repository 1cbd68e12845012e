"""Monitoring speed against peers, same data, one run.

Data: the paper's sizes, one tool: 360 training and 720 monitoring feature vectors of
R = 243 correlated features (Gaussian, 99 % variance kept by PCA).

1. Scoring: ``Monitor.score`` (order-exact arithmetic, so ``update`` matches it to the
   bit) against the plain route a user would write with peers: scikit-learn ``PCA``
   ``transform`` + NumPy cumulative-sum window means + BLAS quadratic form. Also
   ``Monitor.update`` per sample (the service's path).
2. KDE limit (Eq. 16): ``kde_limit`` (Brent on the mean of normal CDFs) against SciPy
   ``gaussian_kde.integrate_box_1d`` inside the same Brent search.
3. ARL: ``arl_simulate`` (replicate streams vectorised with NumPy) against scoring each
   replicate stream with ``Monitor.score`` in a loop; samples per second, same chart.
4. MEWMA ARL accuracy against the published values (Lowry et al. 1992; spc).
5. Calibration (not speed; the figures of docs/monitoring.md): iid N(0, I) features, the
   paper's chart with Eq. 15's factor R' and with the subgroup size, KDE limit at 0.999,
   7 successive points. The UCL over training seeds, and the run lengths the trained
   monitor reports (``arl_report_``: plug-in simulation and block bootstrap) beside the
   run lengths of the same trained chart on fresh streams of the true process.
6. Rounds (issue 13): features with a random effect per round cut (12 training rounds of
   30 samples, 3 features, between-round SD ``beta`` times the within-round SD). For the
   paper's chart, the subgroup-scaled one and the recommended chart
   (``RECOMMENDED_CHART``: between-round covariance, F limit), fit with the rounds as
   ``groups``: the ARL0 each reports (plug-in, and the 10 % quantile and median of the
   round bootstrap) beside the true conditional ARL0 of that trained chart (fresh
   streams of new rounds of the same process, ``Monitor.score``) and the share of
   24-round null lives (720 samples) with a false alarm. And, for ``scale="rounds"``,
   the share of new rounds whose full-window T² exceeds the limit at ``alpha = 0.05``
   with the F, χ² and KDE limits (60 training sets, 10 new rounds each).

Run: ``.venv/bin/python benchmarks/bench_monitor.py [--quick] [--no-calibration]
[--rounds-only] [--json OUT]``
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, stats
from sklearn.decomposition import PCA

from toolwatch.monitor import (
    RECOMMENDED_CHART,
    CalibrationWarning,
    Monitor,
    TrainingDriftWarning,
    arl_simulate,
    kde_limit,
    mewma_arl,
)


def _best(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def paper_sized(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    latent = rng.standard_normal((1080, 12)) @ rng.standard_normal((12, 243))
    X = latent + 0.05 * rng.standard_normal((1080, 243))
    return X[:360], X[360:]


def peer_t2(train: np.ndarray, w: int = 20) -> Any:
    """sklearn PCA + cumsum window means + BLAS T² (Eq. 13-15), as a user would write.

    Returns ``score(mon)``; the training part (PCA, z̄, C̄) is done once, as in ours.
    """
    mu, sd = train.mean(0), train.std(0, ddof=1)
    skl = PCA(n_components=0.99, svd_solver="full").fit((train - mu) / sd)
    t_tr = skl.transform((train - mu) / sd)
    r = t_tr.shape[1]

    def windows(t: np.ndarray) -> np.ndarray:
        c = np.vstack([np.zeros((1, r)), np.cumsum(t, 0)])
        k = np.arange(1, len(t) + 1)
        nk = np.minimum(k, w)
        return (c[k] - c[k - nk]) / nk[:, None]

    z_bar = windows(t_tr).mean(0)
    Cs = [np.cov(t_tr[max(0, i - w + 1) : i + 1].T, bias=True) if i else np.zeros((r, r))
          for i in range(len(t_tr))]
    C_inv = np.linalg.inv(np.mean(Cs, axis=0))

    def score(mon: np.ndarray) -> np.ndarray:
        t = skl.transform((np.vstack([train[-(w - 1) :], mon]) - mu) / sd)
        c = np.vstack([np.zeros((1, r)), np.cumsum(t, 0)])
        z = (c[w:] - c[:-w]) / w
        d = z - z_bar
        return r * np.einsum("ij,jk,ik->i", d, C_inv, d)

    return score


def bench_scoring(repeats: int) -> dict[str, Any]:
    train, mon = paper_sized()
    m = Monitor(arl=False).fit(train)
    ours = _best(lambda: m.score(mon), repeats)
    peer_score = peer_t2(train)
    ref = peer_score(mon)
    peer = _best(lambda: peer_score(mon), repeats)
    m.reset()
    t0 = time.perf_counter()
    for x in mon:
        m.update(x)
    per_update = (time.perf_counter() - t0) / len(mon)
    rel = float(np.max(np.abs(m.score(mon).statistic - ref) / ref))
    return {
        "n_train": len(train), "n_monitor": len(mon), "n_features": train.shape[1],
        "n_components": m.n_components_,
        "score_s": ours, "peer_score_s": peer, "ratio_score_to_peer": ours / peer,
        "update_us_per_sample": 1e6 * per_update,
        "max_rel_diff_vs_peer": rel,
    }


def bench_kde(repeats: int) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    out = {}
    for n in (360, 10_000):
        v = rng.chisquare(5, n)
        ours = _best(lambda v=v: kde_limit(v, 0.999), repeats)
        kde = stats.gaussian_kde(v)
        h = float(np.sqrt(kde.covariance[0, 0]))

        def scipy_route(v: np.ndarray = v, kde: Any = kde, h: float = h) -> float:
            return float(optimize.brentq(lambda x: kde.integrate_box_1d(-np.inf, x) - 0.999,
                                         v.min() - 10 * h, v.max() + 10 * h, xtol=1e-10))

        peer = _best(scipy_route, repeats)
        out[f"n{n}"] = {"ours_s": ours, "scipy_s": peer, "ratio": ours / peer,
                        "abs_diff": abs(kde_limit(v, 0.999) - scipy_route())}
    return out


def bench_arl(quick: bool) -> dict[str, Any]:
    """Useful samples (the run lengths summed) per second, three routes, ARL0 and ARL1."""
    rng = np.random.default_rng(2)
    train = rng.standard_normal((2000, 4))
    m = Monitor(pca=False, window=5, alpha=0.01, run_length=3, arl=False).fit(train)
    eng = m.engine_
    eigval, eigvec = np.linalg.eigh(eng.sim_cov)
    root = eigvec * np.sqrt(eigval)
    out: dict[str, Any] = {}
    for label, delta, max_len in (("arl0", 0.0, 4000), ("arl1", 1.0, 4000)):
        reps = 50 if quick else 200
        shift = delta * np.sqrt(eigval[-1]) * eigvec[:, -1]
        t0 = time.perf_counter()
        est = arl_simulate(eng, m.ucl_, eng.sim_mean, eng.sim_cov, delta, run_length=3,
                           n_reps=reps, max_len=max_len, random_state=3)
        vec = est.arl * reps / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        lengths = []
        for _ in range(reps):
            x = eng.sim_mean + rng.standard_normal((max_len, 4)) @ root.T + shift
            res = m.score(x)
            lengths.append(max_len if res.alarm_index is None else res.alarm_index + 1)
        loop = float(np.sum(lengths)) / (time.perf_counter() - t0)
        n_seq = 10 if quick else 30
        t0, seq_samples = time.perf_counter(), 0
        for _ in range(n_seq):
            m.reset()
            for _ in range(max_len):
                seq_samples += 1
                x = eng.sim_mean + rng.standard_normal(4) @ root.T + shift
                if m.update(x).alarm:
                    break
        seq = seq_samples / (time.perf_counter() - t0)
        out[label] = {"n_reps": reps, "arl_vectorised": est.arl, "arl_score_loop":
                      float(np.mean(lengths)), "vectorised_samples_per_s": vec,
                      "score_loop_samples_per_s": loop, "update_loop_samples_per_s": seq,
                      "speedup_vs_score_loop": vec / loop, "speedup_vs_update_loop": vec / seq}
    return out


def bench_mewma(quick: bool) -> dict[str, Any]:
    reps = 2000 if quick else 10000
    a0 = mewma_arl(2, 0.1, 8.66, 0.0, n_reps=reps, random_state=4)
    a1 = mewma_arl(2, 0.1, 8.66, 1.0, n_reps=reps, random_state=5)
    return {"arl0": a0.arl, "arl0_se": a0.se, "arl0_published": 200.0,
            "arl1": a1.arl, "arl1_se": a1.se, "arl1_published": 10.1, "n_reps": reps}


def _true_run_length(m: Monitor, shift: np.ndarray, reps: int, max_len: int,
                     rng: np.random.Generator) -> dict[str, float]:
    """ARL of the trained chart on fresh N(shift, I) streams, scored with ``Monitor.score``."""
    lengths = []
    for _ in range(reps):
        res = m.score(rng.standard_normal((max_len, shift.size)) + shift)
        lengths.append(max_len if res.alarm_index is None else res.alarm_index + 1)
    rl = np.asarray(lengths, dtype=float)
    return {"arl": float(rl.mean()), "se": float(rl.std(ddof=1) / np.sqrt(reps)),
            "n_censored": int((rl >= max_len).sum())}


def bench_calibration(quick: bool) -> dict[str, Any]:
    """UCL spread and ARLs (reported vs true) of the paper's chart on iid Gaussian data."""
    n_seeds, n_arl, reps, max_len = (4, 1, 30, 3000) if quick else (8, 3, 100, 5000)
    out: dict[str, Any] = {}
    for p1, r in ((120, 5), (360, 10)):
        for scale in ("paper", "subgroup"):
            ucl, runs = [], []
            for seed in range(n_seeds):
                rng = np.random.default_rng(seed)
                m = Monitor(pca=False, scale=scale, arl=seed < n_arl, arl_reps=reps,
                            arl_max_len=max_len, random_state=seed)
                m.fit(rng.standard_normal((p1, r)))
                ucl.append(m.ucl_)
                if seed >= n_arl:
                    continue
                rep = m.arl_report_
                _, eigvec = np.linalg.eigh(m.engine_.sim_cov)
                shift = eigvec[:, -1]  # the direction arl_report_ shifts; δ = 1 for Σ = I
                runs.append({
                    "seed": seed, "ucl": m.ucl_,
                    "max_first_w": float(m.train_statistic_[:20].max()),
                    "max_rest": float(m.train_statistic_[20:].max()),
                    "reported": {k: rep[k] for k in ("arl0_simulation", "arl0_bootstrap",
                                                     "arl1_simulation", "arl1_bootstrap")},
                    "true_arl0": _true_run_length(m, 0 * shift, reps, max_len, rng),
                    "true_arl1": _true_run_length(m, shift, reps, max_len, rng),
                    "true_arl_delta2": _true_run_length(m, 2 * shift, reps, max_len, rng),
                })
            out[f"P1={p1},R={r},{scale}"] = {"ucl_over_seeds": ucl, "runs": runs}
    return out


def _round_stream(rng: np.random.Generator, n_rounds: int, beta: float, per: int = 30,
                  d: int = 3) -> tuple[np.ndarray, np.ndarray]:
    ids = np.repeat(np.arange(n_rounds), per)
    effects = beta * rng.standard_normal((n_rounds, d))
    return effects[ids] + rng.standard_normal((ids.size, d)), ids


def bench_rounds(quick: bool) -> dict[str, Any]:
    """Reported ARL0 (plug-in, round-bootstrap q10 / median) against the true one."""
    n_seeds, n_streams, stream_rounds = (4, 10, 60) if quick else (12, 30, 200)
    charts = {"paper": {}, "subgroup": {"scale": "subgroup"}, "recommended": RECOMMENDED_CHART}
    out: dict[str, Any] = {}
    for beta in (0.0, 0.5):
        for name, params in charts.items():
            rows = []
            for seed in range(n_seeds):
                rng = np.random.default_rng(1000 * seed + int(10 * beta))
                X, ids = _round_stream(rng, 12, beta)
                t0 = time.perf_counter()
                m = Monitor(pca=False, arl_reps=30, arl_max_len=5000, random_state=seed,
                            **params).fit(X, groups=ids)
                fit_s = time.perf_counter() - t0
                lengths, life_alarms = [], 0
                for _ in range(n_streams):  # fresh rounds of the same process
                    Y, _ = _round_stream(rng, stream_rounds, beta)
                    a = m.score(Y).alarm_index
                    lengths.append(Y.shape[0] if a is None else a + 1)
                    life_alarms += a is not None and a < 720
                rl = np.asarray(lengths, dtype=float)
                rows.append({
                    "seed": seed, "ucl": m.ucl_, "fit_s": fit_s,
                    "reported_plugin": m.arl0_plugin_, "reported_q10": m.arl0_q10_,
                    "reported_median": m.arl0_median_,
                    "true_arl0": float(rl.mean()),
                    "true_censored": int((rl >= stream_rounds * 30).sum()),
                    "null_life_false_alarm_share": life_alarms / n_streams,
                    "training_check_in_control": m.training_check_["in_control"],
                })
            out[f"beta={beta},{name}"] = rows
    return out


def bench_rounds_limits(quick: bool) -> dict[str, Any]:
    """Per-new-round exceedance of the between-round chart's limits at alpha = 0.05."""
    n_sets, alpha = (20 if quick else 60), 0.05
    out: dict[str, Any] = {}
    for limit in ("f", "chi2", "kde"):
        hits = total = 0
        for s in range(n_sets):
            rng = np.random.default_rng(100 + s)
            X, ids = _round_stream(rng, 12, 1.0, per=20, d=2)
            m = Monitor(pca=False, scale="rounds", limit=limit, alpha=alpha, arl=False,
                        training_check=False).fit(X, groups=ids)
            Y, _ = _round_stream(rng, 10, 1.0, per=20, d=2)
            stat = m.score(Y).statistic[np.arange(19, 200, 20)]  # window = one new round
            hits += int((stat > m.ucl_).sum())
            total += stat.size
        out[limit] = {"alpha": alpha, "exceedance": hits / total, "n": total}
    return out


def main(quick: bool = False, calibration: bool = True,
         rounds_only: bool = False) -> dict[str, Any]:
    warnings.simplefilter("ignore", CalibrationWarning)
    warnings.simplefilter("ignore", TrainingDriftWarning)
    if rounds_only:
        return {"rounds_limits": bench_rounds_limits(quick), "rounds": bench_rounds(quick)}
    repeats = 3 if quick else 7
    out = {"scoring": bench_scoring(repeats), "kde_limit": bench_kde(repeats),
           "arl": bench_arl(quick), "mewma_arl": bench_mewma(quick)}
    if calibration:
        out["calibration"] = bench_calibration(quick)
        out["rounds_limits"] = bench_rounds_limits(quick)
        out["rounds"] = bench_rounds(quick)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--no-calibration", action="store_true",
                        help="Skip the calibration studies (sections 5-6, a few minutes).")
    parser.add_argument("--rounds-only", action="store_true",
                        help="Only section 6 (reported against true ARL0 with round effects).")
    args = parser.parse_args()
    result = main(args.quick, not args.no_calibration, args.rounds_only)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text)
