"""The monitor's control limit and its calibration report (tail size, plug-in ARLs)."""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import stats

from toolwatch._errors import DataError
from toolwatch.monitor._arl import ArlEstimate, arl_bootstrap, arl_simulate
from toolwatch.monitor._charts import subgroup_sizes
from toolwatch.monitor._engines import SpeEngine
from toolwatch.monitor._limits import (
    bootstrap_limit,
    chi2_limit,
    f_limit,
    jackson_mudholkar_limit,
    kde_limit,
)
from toolwatch.monitor._params import arl_estimate_names
from toolwatch.monitor._results import is_number
from toolwatch.monitor._trend import training_check

if TYPE_CHECKING:
    from toolwatch.monitor._monitor import Monitor

logger = logging.getLogger(__name__)


def block_length(mon: Monitor, n: int) -> int:
    """Block of the bootstrap limit and ARL (and of pseudo-rounds without groups)."""
    if mon.block_length is not None:
        b = int(mon.block_length)
    elif mon.chart == "t2":
        b = 2 * int(mon.window)
    elif mon.chart == "mewma":
        b = math.ceil(2 * (2 - mon.lam) / mon.lam)
    else:
        b = math.ceil(n ** (1 / 3))
    return max(1, min(b, n))


def subgroup_bias(mon: Monitor, n: int) -> float:
    """``c`` with E[C̄] ≈ c Σ: the mean of (n_k - 1)/n_k over the training subgroups."""
    if mon.window == 1:
        return 1.0
    nk = subgroup_sizes(np.arange(1, n + 1), int(mon.window))
    return float(np.mean((nk - 1) / nk))


def control_limit(mon: Monitor, stat: np.ndarray) -> float:
    r"""The upper control limit from the training statistic, by ``mon.limit``.

    For ``scale="rounds"`` the KDE and bootstrap limits use the full-window training
    points only (the matrix is that of a ``w``-sample mean), χ² is :math:`\chi^2_{p}`
    and F is the Phase-II limit of one new observation against ``m`` training round
    means, :math:`p (m+1)(m-1) / (m (m-p))\, F_{p, m-p}` (Montgomery 2013, Sec. 11.3).
    """
    q = 1.0 - float(mon.alpha)
    n = len(stat)
    if is_number(mon.limit):
        return float(mon.limit)
    w = int(mon.window)
    if mon.chart == "t2" and mon.scale == "rounds" and n > w:
        stat = stat[w - 1 :]
    if mon.limit == "kde":
        return kde_limit(stat, q, mon.bandwidth)
    if mon.limit == "bootstrap":
        return bootstrap_limit(stat, q, block_length(mon, n), 1000, mon.random_state)
    eng = mon.engine_
    if isinstance(eng, SpeEngine):
        assert mon.pca_ is not None
        lam_res = mon.pca_.explained_variance[mon.pca_.n_components :]
        lam_res = lam_res[lam_res > 0]
        if mon.limit == "jm":
            return jackson_mudholkar_limit(lam_res, q)
        th1, th2 = float(lam_res.sum()), float((lam_res**2).sum())
        return chi2_limit(th1**2 / th2, q, th2 / th1)  # Box (1954): g χ²_h
    p = int(eng.W.shape[1])  # the rank kept (fewer than R' after singular="drop")
    if mon.chart == "mewma":
        return chi2_limit(p, q)
    if mon.scale == "rounds":
        if mon.limit == "chi2":
            return chi2_limit(p, q)
        m = int(mon.n_rounds_)
        if m <= p:
            raise DataError(f"the F limit of scale='rounds' needs more training rounds ({m}) "
                            f"than components ({p}); keep fewer components or use "
                            "limit='kde'")
        return float(p * (m + 1) * (m - 1) / (m * (m - p)) * stats.f.ppf(q, p, m - p))
    c = subgroup_bias(mon, n)
    factor = 1.0 / c if mon.scale == "subgroup" else mon.n_components_ / (c * w)
    if mon.limit == "chi2":
        return chi2_limit(p, q, factor)
    if w == 1:  # individuals: T²_std ~ p(m+1)(m-1)/(m(m-p)) F(p, m-p), C̄ = (m-1)/m S
        if n <= p:
            raise DataError(f"the F limit needs more training samples ({n}) than "
                            f"components ({p}); use limit='kde'")
        return float(factor * p * (n + 1) / (n - p) * stats.f.ppf(q, p, n - p))
    return f_limit(p, n / w, w, q, factor)


def effective_sample_size(mon: Monitor, n: int) -> float:
    """Roughly independent training values behind the limit (rounds for ``"rounds"``)."""
    if mon.chart == "t2" and mon.scale == "rounds":
        return float(mon.n_rounds_)
    if mon.chart == "t2":
        return n / int(mon.window)
    if mon.chart == "mewma":
        return n * mon.lam / (2.0 - mon.lam)
    return float(n)


def tail_report(mon: Monitor) -> dict[str, Any]:
    n = len(mon.train_statistic_)
    ess = effective_sample_size(mon, n)
    need = 1.0 / float(mon.alpha)
    warning = None
    if ess < need:
        warning = (
            f"training has {n} samples, about {ess:.0f} independent ones for this chart, "
            f"too few to place a {1 - mon.alpha:g} limit (needs about 1/alpha = "
            f"{need:.0f}); the limit is an extrapolation: read the ARL report"
        )
    return {
        "alpha": float(mon.alpha),
        "ucl": float(mon.ucl_),
        "limit": mon.limit if isinstance(mon.limit, str) else float(mon.limit),
        "run_length": int(mon.run_length),
        "rule": mon.rule,
        "n_train": n,
        "effective_sample_size": ess,
        "tail_needs": need,
        "tail_ok": ess >= need,
        "train_exceedances": int(mon.labels_.sum()),
        "warning": warning,
    }


def arl_kwargs(mon: Monitor) -> dict[str, Any]:
    return {
        "run_length": int(mon.run_length),
        "rule": mon.rule,
        "rule_window": mon.rule_window,
        "n_reps": int(mon.arl_reps),
        "max_len": int(mon.arl_max_len),
    }


def sim_stream(mon: Monitor, u: np.ndarray) -> np.ndarray:
    if isinstance(mon.engine_, SpeEngine):
        return mon.engine_.residual_scores(u)
    return u


def arl_report(mon: Monitor, u: np.ndarray) -> dict[str, Any]:
    """The tail report and the plug-in ARL estimates ``mon.arl_estimates`` asks for.

    Only the estimates asked for are computed and present (the others are absent, not
    NaN); each is seeded by ``mon.random_state`` alone, so with an integer seed it is the
    same number whichever others are computed.
    """
    report = tail_report(mon)
    eng = mon.engine_
    wanted = arl_estimate_names(mon.arl_estimates)
    b = block_length(mon, len(u))
    delta = float(mon.arl_noncentrality)
    stream = sim_stream(mon, u) if any(k.endswith("_bootstrap") for k in wanted) else u
    out: dict[str, ArlEstimate] = {}
    for label, nc in (("arl0", 0.0), ("arl1", delta)):
        if f"{label}_simulation" in wanted:
            out[f"{label}_simulation"] = arl_simulate(
                eng, mon.ucl_, eng.sim_mean, eng.sim_cov, nc,
                random_state=mon.random_state, **arl_kwargs(mon),
            )
        if f"{label}_bootstrap" in wanted:
            out[f"{label}_bootstrap"] = arl_bootstrap(
                eng, mon.ucl_, stream, nc, b, random_state=mon.random_state,
                **arl_kwargs(mon),
            )
    report.update({k: v.to_dict() for k, v in out.items()})
    report["noncentrality"] = delta
    report["block_length"] = b
    report["nominal_arl0_single_point"] = 1.0 / float(mon.alpha)
    logger.info("ARL estimates (ARL1 at %.2g): %s", delta,
                ", ".join(f"{k} {v.arl:.1f}" for k, v in out.items()))
    return report


def run_training_check(mon: Monitor, X: np.ndarray, u: np.ndarray, names: list[str],
                       grouping: str, ids: np.ndarray) -> dict[str, Any]:
    """The training check of a fitted monitor (:func:`training_check` on its chart input)."""
    if not mon.training_check:
        return {"test": None, "in_control": None, "warning": None, "drifting": []}
    loadings = None if mon.pca_ is None else mon.pca_.loadings
    if mon.chart == "spe":  # its input is x'; test the component scores x' P'
        assert loadings is not None
        u = u @ loadings
    feats = None if mon.pca_ is None else mon.pca_.standardize(X)
    report = training_check(u, mon.train_statistic_, ids, names,
                            float(mon.trend_alpha), loadings, mon.feature_names_in_,
                            grouping, startup(mon), feats)
    if report.get("note"):
        logger.info(report["note"])
    return report


def startup(mon: Monitor) -> int:
    """Training points before the statistic settles (growing window, EWMA start)."""
    if mon.chart == "t2":
        return int(mon.window) - 1
    return math.ceil(3.0 / float(mon.lam)) if mon.chart == "mewma" else 0
