"""The trained monitor: standardise -> PCA -> chart -> limit -> run rule, in one estimator.

The result types live in ``_results``, the limit and its calibration report in
``_calibration``, the file format in ``_persist``, the reported-ARL properties in
``_reported``, the scikit-learn outlier-detector methods in ``_sklearn``.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, OutlierMixin

from toolwatch._errors import DataError
from toolwatch.monitor._arl import ArlEstimate, arl_simulate
from toolwatch.monitor._calibration import (
    arl_kwargs,
    arl_report,
    block_length,
    control_limit,
    run_training_check,
    tail_report,
)
from toolwatch.monitor._charts import in_control_reference, whitening
from toolwatch.monitor._conditional import conditional_arl0
from toolwatch.monitor._contrib import contributions as chart_contributions
from toolwatch.monitor._engines import Engine, MewmaEngine, SpeEngine, T2Engine
from toolwatch.monitor._params import MAX_PSEUDO_ROUNDS, RECOMMENDED_CHART, validate_params
from toolwatch.monitor._pca import PcaModel, pca, standardization
from toolwatch.monitor._persist import (
    monitor_from_dict,
    monitor_to_dict,
    read_monitor_file,
    save_monitor,
)
from toolwatch.monitor._reported import ReportedArlMixin
from toolwatch.monitor._results import (
    CalibrationWarning,
    ChartResult,
    Contributions,
    MonitorNotFittedError,
    PointResult,
    TrainingDriftWarning,
    check_matrix,
    check_times,
)
from toolwatch.monitor._rounds import rounds_reference
from toolwatch.monitor._rules import check_rule, run_counts
from toolwatch.monitor._sklearn import SklearnOutlierMixin
from toolwatch.monitor._trend import block_ids, round_ids

logger = logging.getLogger(__name__)

__all__ = ["CalibrationWarning", "ChartResult", "Contributions", "Monitor", "PointResult",
           "RECOMMENDED_CHART", "TrainingDriftWarning", "load_monitor"]

class Monitor(ReportedArlMixin, SklearnOutlierMixin, OutlierMixin, BaseEstimator):
    """Tool condition monitor: standardise, PCA, control chart, limit and run rule.

    Parameters
    ----------
    chart : {"t2", "mewma", "spe"}, default "t2"
        ``"t2"`` is the paper's moving-window Hotelling T² (Eq. 13-15); ``"mewma"`` the
        multivariate EWMA of Lowry et al. (1992); ``"spe"`` the squared prediction error
        of the residual subspace (needs ``pca=True`` and fewer components than features).
    pca : bool, default True
        Project onto principal components (Eq. 11-12). The paper's signal-feature baseline
        uses ``pca=False`` (standardisation only).
    n_components : float or int, default 0.99
        Cumulative variance fraction to keep, or a number of components.
    window : int, default 20
        Moving-window length ``w`` of the T² chart.
    scale : {"paper", "subgroup", "rounds"}, default "paper"
        ``"paper"``: Eq. 13-15 as written (factor ``R'``, ``C̄`` of Eq. 14);
        ``"subgroup"``: factor ``n_k``; ``"rounds"`` (the recommended chart, needs
        ``groups`` in :meth:`fit`): ``C̄`` replaced by the covariance of a window mean
        with the variation between rounds in it, :math:`M_w = \\hat\\Sigma_B +
        \\hat\\Sigma_W / w` (:func:`round_covariance`), factor 1.
    lam : float, default 0.1
        MEWMA smoothing constant.
    mewma_covariance : {"asymptotic", "exact"}, default "asymptotic"
    limit : {"kde", "f", "chi2", "bootstrap", "jm"} or float, default "kde"
        How the upper control limit is set from training: Gaussian KDE (Eq. 16),
        parametric F or χ², the block-bootstrap quantile, Jackson-Mudholkar (SPE only), or
        a fixed number.
    alpha : float, default 0.001
        Nominal false-alarm probability per point; the limit is the ``1 - alpha`` quantile.
    bandwidth : {"scott", "silverman"} or float, default "scott"
        KDE bandwidth rule.
    run_length : int, default 7
        ``k`` of the alarm rule (7 successive points above the limit).
    rule : {"successive", "k_of_m"}, default "successive"
    rule_window : int, optional
        ``m`` for ``rule="k_of_m"``.
    singular : {"raise", "drop"}, default "raise"
        What to do with a singular in-control covariance.
    block_length : int, optional
        Block length of the bootstrap limit and ARL (default ``2 w`` for T²,
        ``2 (2 - λ)/λ`` for MEWMA, :math:`P_1^{1/3}` for SPE).
    arl : bool, default True
        Estimate ARL0 and ARL1 when fitting (``arl_report_``).
    arl_estimates : "all", str or tuple of str, default "all"
        Which plug-in estimates ``fit`` computes (with ``arl=True``): ``"all"`` is
        ``("arl0_simulation", "arl0_bootstrap", "arl1_simulation", "arl1_bootstrap")``;
        one of these names or a tuple of them computes only those, and only those are in
        ``arl_report_`` (the tail report is always there). Each is seeded by
        ``random_state`` alone, so with an integer seed it is the same number whichever
        others are computed (with a ``Generator`` they share its draws, in that order).
    arl_noncentrality : float, default 1.0
        Mean shift for ARL1, in in-control standard deviations along the first component.
    arl_reps, arl_max_len : int
        Replicate streams and their length cap for the ARL estimates.
    training_check : bool, default True
        Run the Mann-Kendall trend test on the training rounds (``training_check_``)
        and warn (:class:`TrainingDriftWarning`) when they drift.
    trend_alpha : float, default 0.05
        Family-wise level of that test (Bonferroni over the series tested).
    arl_boot : int, default 40
        Bootstrap refits over training rounds for the conditional ARL0 distribution
        (0: none; only with ``arl=True``).
    arl_boot_reps : int, default 20
        Replicate streams per refit.
    arl_process : {"effects", "rounds"}, default "effects"
        What the bootstrapped charts run on: new rounds (training residuals with new
        round means) or the training rounds resampled whole (:func:`conditional_arl0`).
    random_state : int, default 0

    Attributes
    ----------
    n_features_in_ : int
    feature_names_in_ : list of str
    mean_, scale_ : ndarray, shape (n_features_in_,)
        Training standardisation.
    pca_ : PcaModel or None
    n_components_ : int
        ``R'``, dimension of the chart input.
    z_bar_, C_bar_ : ndarray
        In-control mean and covariance (Eq. 14) for T²; the sample mean and covariance
        for MEWMA; ``None`` for SPE.
    ucl_ : float
        Upper control limit (``threshold_`` is the same number; ``offset_`` is
        ``-ucl_``, scikit-learn's offset of ``decision_function``).
    train_statistic_ : ndarray, shape (P1,)
        The chart statistic over the training stream.
    labels_ : ndarray of bool, shape (P1,)
        Training points above the limit.
    arl_report_ : dict
        ARL0 / ARL1 by simulation and block bootstrap (those ``arl_estimates`` names),
        the effective sample size and a warning when the training set is too small for
        the tail. Both are plug-in estimates (the training estimates taken as the
        truth), so ARL0 is an upper bound for a small training set.
    training_check_ : dict
        The training check (:func:`training_check`): per series its Kendall tau,
        p-value and direction, the names of what drifts and the warning text.
    n_rounds_ : int
        Training rounds (``groups``), or pseudo-rounds of ``block_length`` consecutive
        samples without groups.
    between_round_covariance_, within_round_covariance_ : ndarray or None
        :math:`\\hat\\Sigma_B`, :math:`\\hat\\Sigma_W` of the chart input
        (``scale="rounds"`` only).
    arl0_plugin_ : float
        Reported in-control ARL with the chart taken as the truth: on streams of
        resampled training rounds when the round bootstrap ran, else the block bootstrap.
    arl0_q10_, arl0_median_ : float
        10 % quantile and median of the conditional ARL0 over round-bootstrap refits
        (NaN without it); ``arl0_distribution_`` holds every refit's value. These are the
        figures to quote; see :func:`conditional_arl0`.
    extractor_ : dict or None
        The feature extractor's configuration (opaque; set by whoever trains from a
        feature table) so that a service needs nothing else.
    wear_estimate_ : dict or None
        The wear estimate (opaque; filled by ``monitor/_wear.py``), saved with the file.
    dropped_components_ : tuple of int
        With ``singular="drop"``: the chart-input variables involved in the null
        directions of a singular covariance (the directions, not these variables, are
        left out; ``engine_.W.shape[1]`` is the rank kept).

    Notes
    -----
    ``fit`` treats its rows as the start of one tool's stream; ``score`` and ``update``
    continue that stream, so the first monitoring windows hold the last training samples.
    ``score`` always continues from the end of training and does not change the live
    stream; ``update`` advances it one sample at a time, with arithmetic identical to
    ``score`` (same numbers to the last bit), and ``reset`` rewinds it.

    As a scikit-learn outlier detector (``make_pipeline(StandardScaler(), Monitor())``):
    ``score_samples(X)`` is ``-score(X).statistic``, ``decision_function(X)`` is
    ``ucl_ - score(X).statistic`` (negative above the limit) and ``predict(X)`` is +1 in
    control and -1 above the limit, scikit-learn's signs; ``fit_predict(X)`` is
    ``fit(X).predict(X)``. Fitted attributes raise ``AttributeError`` before ``fit``
    (so ``dir`` and tab completion work), methods :class:`NotFittedError`. The
    scikit-learn checks it does not pass, and why: ``SKLEARN_CHECK_DECISIONS``.
    """

    def __init__(
        self,
        chart: str = "t2",
        pca: bool = True,
        n_components: float | int = 0.99,
        window: int = 20,
        scale: str = "paper",
        lam: float = 0.1,
        mewma_covariance: str = "asymptotic",
        limit: str | float = "kde",
        alpha: float = 0.001,
        bandwidth: str | float = "scott",
        run_length: int = 7,
        rule: str = "successive",
        rule_window: int | None = None,
        singular: str = "raise",
        block_length: int | None = None,
        arl: bool = True,
        arl_estimates: str | tuple[str, ...] = "all",
        arl_noncentrality: float = 1.0,
        arl_reps: int = 100,
        arl_max_len: int = 10000,
        training_check: bool = True,
        trend_alpha: float = 0.05,
        arl_boot: int = 40,
        arl_boot_reps: int = 20,
        arl_process: str = "effects",
        random_state: int = 0,
    ) -> None:
        self.chart = chart
        self.pca = pca
        self.n_components = n_components
        self.window = window
        self.scale = scale
        self.lam = lam
        self.mewma_covariance = mewma_covariance
        self.limit = limit
        self.alpha = alpha
        self.bandwidth = bandwidth
        self.run_length = run_length
        self.rule = rule
        self.rule_window = rule_window
        self.singular = singular
        self.block_length = block_length
        self.arl = arl
        self.arl_estimates = arl_estimates
        self.arl_noncentrality = arl_noncentrality
        self.arl_reps = arl_reps
        self.arl_max_len = arl_max_len
        self.training_check = training_check
        self.trend_alpha = trend_alpha
        self.arl_boot = arl_boot
        self.arl_boot_reps = arl_boot_reps
        self.arl_process = arl_process
        self.random_state = random_state

    # ------------------------------------------------------------------ validation
    def _validate_params(self) -> None:
        validate_params(self)

    # ------------------------------------------------------------------ fitting
    def fit(
        self, X: object, times: object = None, feature_names: list[str] | None = None,
        groups: object = None,
    ) -> Monitor:
        """Learn the in-control model and the limit from the training stream.

        Parameters
        ----------
        X : array_like, shape (P1, R)
            Training feature vectors in stream order (e.g. the tool's layers 1-2).
        times : array_like, shape (P1,), optional
            Time of each sample (kept for the stream's last time).
        feature_names : list of str, optional
            Names of the ``R`` features, used by :meth:`contributions`.
        groups : array_like, shape (P1,), optional
            The round (cut) of every training sample, any labels (scikit-learn's
            ``groups``). Needed by ``scale="rounds"``; used by the training check and the
            ARL0 bootstrap, which otherwise take consecutive blocks of
            ``block_length`` samples as pseudo-rounds (longer blocks where that would
            give more than 50).

        Returns
        -------
        self
        """
        self._validate_params()
        Xa = check_matrix(X)
        t = check_times(times, len(Xa))
        n, r = Xa.shape
        if feature_names is not None and len(feature_names) != r:
            raise DataError(f"feature_names has {len(feature_names)} names but X has {r} features")
        self.n_features_in_ = r
        self.feature_names_in_ = (
            list(feature_names) if feature_names is not None else [f"x{j}" for j in range(r)]
        )
        if n < 3:
            raise DataError(f"training has {n} samples; a monitor needs many more (say 100+)")
        if groups is None and self.scale == "rounds":
            raise DataError(
                "scale='rounds' needs the round of every training row: fit(X, groups=rounds) "
                "(on the command line --group-by, default the layer and round columns)"
            )
        if groups is not None:
            self._round_ids = round_ids(groups, n)
            grouping = "groups"
        else:
            b = max(block_length(self, n), -(-n // MAX_PSEUDO_ROUNDS))
            self._round_ids = block_ids(n, b)
            grouping = f"blocks of {b} samples"
        self.n_rounds_ = int(self._round_ids.max()) + 1
        self.extractor_: dict[str, Any] | None = None
        self.wear_estimate_: dict[str, Any] | None = None
        if self.pca:
            self.pca_: PcaModel | None = pca(Xa, self.n_components)
            self.mean_, self.scale_ = self.pca_.mean, self.pca_.scale
            names = [f"component {i + 1}" for i in range(self.pca_.n_components)]
        else:
            self.pca_ = None
            self.mean_, self.scale_, _ = standardization(Xa)
            names = self.feature_names_in_
        u = self._chart_input(Xa)
        self.n_components_ = (
            self.pca_.n_components if self.chart == "spe" and self.pca_ else int(u.shape[1])
        )
        need = self.n_components_ + (self.window if self.chart == "t2" else 2)
        if n < need:
            what = "components + window" if self.chart == "t2" else "components + 2"
            raise DataError(
                f"training has {n} samples but {what} = {need} ({n} samples of {r} "
                "feature(s)); train on more samples or keep fewer components"
            )
        self.engine_ = self._build_engine(u, names)
        self.train_statistic_, engine_state = self.engine_.exact(u, self.engine_.initial_state())
        self.ucl_ = control_limit(self, self.train_statistic_)
        self.labels_ = self.train_statistic_ > self.ucl_
        keep = self._n_flags()
        counts = run_counts(self.labels_, self.rule, self.rule_window)
        self.train_state_ = {
            "engine": engine_state,
            "run": int(counts[-1]) if self.rule == "successive" else 0,
            "flags": self.labels_[n - min(keep, n) :].tolist() if keep else [],
            "n_seen": n,
            "last_time": None if t is None else float(t[-1]),
        }
        self.state_ = json.loads(json.dumps(self.train_state_))
        self.training_check_ = run_training_check(self, Xa, u, names, grouping,
                                                  self._round_ids)
        self.arl_report_ = arl_report(self, u) if self.arl else tail_report(self)
        if self.arl and self.arl_boot:
            self.arl_report_["arl0_conditional"] = conditional_arl0(
                self, Xa, self._round_ids, int(self.arl_boot), int(self.arl_boot_reps),
                int(self.arl_max_len), self.random_state, self.arl_process,
            )
        del self._round_ids
        if self.training_check_.get("warning"):
            warnings.warn(self.training_check_["warning"], TrainingDriftWarning, stacklevel=2)
        if self.arl_report_.get("warning"):
            warnings.warn(self.arl_report_["warning"], CalibrationWarning, stacklevel=2)
        return self

    def _chart_input(self, X: np.ndarray) -> np.ndarray:
        if self.pca_ is None:
            return (X - self.mean_) / self.scale_
        if self.chart == "spe":
            return self.pca_.standardize(X)
        return self.pca_.transform(X)

    def _build_engine(self, u: np.ndarray, names: list[str]) -> Engine:
        self.dropped_components_: tuple[int, ...] = ()
        if self.chart == "spe":
            assert self.pca_ is not None
            if self.pca_.n_components >= self.n_features_in_:
                raise DataError(
                    "chart='spe' needs fewer components than features; lower n_components"
                )
            self.z_bar_, self.C_bar_ = None, None
            lam_res = self.pca_.explained_variance[self.pca_.n_components :]
            eng = SpeEngine(self.pca_.loadings, self.pca_.residual_loadings)
            eng.sim_mean, eng.sim_cov = np.zeros(lam_res.size), np.diag(lam_res)
            return eng
        sim_mean, sim_cov = u.mean(axis=0), np.atleast_2d(np.cov(u.T))
        self.between_round_covariance_ = self.within_round_covariance_ = None
        if self.chart == "t2" and self.scale == "rounds":
            z_bar, C_bar, rc = rounds_reference(u, self._round_ids, self.window)
            self.z_bar_, self.C_bar_ = z_bar, C_bar
            self.between_round_covariance_ = rc.between_component
            self.within_round_covariance_ = rc.within
        elif self.chart == "t2":
            z_bar, C_bar = in_control_reference(u, self.window)  # Eq. 14
            self.z_bar_, self.C_bar_ = z_bar, C_bar
        if self.chart == "t2":
            W, self.dropped_components_ = whitening(C_bar, self.singular, names)
            t2 = T2Engine(z_bar, W, int(self.window), self.scale)
            t2.sim_mean, t2.sim_cov = sim_mean, sim_cov
            return t2
        self.z_bar_, self.C_bar_ = sim_mean, sim_cov
        W, self.dropped_components_ = whitening(sim_cov, self.singular, names)
        mw = MewmaEngine(sim_mean, W, float(self.lam), self.mewma_covariance)
        mw.sim_mean, mw.sim_cov = sim_mean, sim_cov
        return mw

    def simulate_arl(self, noncentrality: float = 0.0, **kwargs: Any) -> ArlEstimate:
        """ARL of the trained chart for a mean shift, on Gaussian streams.

        ``kwargs`` override ``n_reps``, ``max_len`` and ``random_state``. The bootstrap
        needs the training stream, which a loaded monitor does not keep; its figures are in
        ``arl_report_``.
        """
        self._check_fitted()
        kw = arl_kwargs(self)
        kw.update({k: v for k, v in kwargs.items() if k in ("n_reps", "max_len")})
        eng = self.engine_
        return arl_simulate(eng, self.ucl_, eng.sim_mean, eng.sim_cov, noncentrality,
                            random_state=kwargs.get("random_state", self.random_state), **kw)

    # ------------------------------------------------------------------ scoring
    def _check_fitted(self) -> None:
        if not hasattr(self, "ucl_"):
            raise MonitorNotFittedError(
                "this Monitor is not trained yet; call fit(X) or Monitor.load(path)"
            )

    def _check_X(self, X: object) -> np.ndarray:
        Xa = check_matrix(X)
        if Xa.shape[1] != self.n_features_in_:
            raise DataError(
                f"X has {Xa.shape[1]} features, but Monitor is expecting "
                f"{self.n_features_in_} features as input (those it was trained on); "
                "extract the features with the training configuration"
            )
        return Xa

    def _n_flags(self) -> int:
        """How many past exceedance flags the rule needs (``m - 1`` for k of m)."""
        if self.rule == "k_of_m":
            return check_rule(self.rule, self.run_length, self.rule_window) - 1
        return 0

    def _advance(
        self, X: np.ndarray, state: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        u = self._chart_input(X)
        stat, engine_state = self.engine_.exact(u, state["engine"])
        above = stat > self.ucl_
        counts = run_counts(above, self.rule, self.rule_window, np.asarray(state["flags"], bool),
                            int(state["run"]))
        keep = self._n_flags()
        flags = np.concatenate([np.asarray(state["flags"], dtype=bool), above])
        new_state = {
            "engine": engine_state,
            "run": int(counts[-1]) if self.rule == "successive" and len(counts) else state["run"],
            "flags": flags[len(flags) - min(keep, len(flags)) :].tolist() if keep else [],
            "n_seen": int(state["n_seen"]) + len(X),
            "last_time": state.get("last_time"),
        }
        return stat, above, counts, new_state

    def score(self, X: object, times: object = None, *, y: object = None) -> ChartResult:
        """Chart statistic, exceedances and the alarm for samples following training.

        Parameters
        ----------
        X : array_like, shape (n, R)
            Monitoring feature vectors in stream order.
        times : array_like, shape (n,), optional
            Their times; ``alarm_time`` is read from these.
        y : None
            Ignored (scikit-learn's target, accepted by name for its tools).

        Returns
        -------
        ChartResult
            Higher statistic = more anomalous.
        """
        self._check_fitted()
        Xa = self._check_X(X)
        t = check_times(times, len(Xa))
        stat, above, counts, _ = self._advance(Xa, self.train_state_)
        hits = np.flatnonzero(counts >= self.run_length)
        idx = int(hits[0]) if hits.size else None
        start = int(self.train_state_["n_seen"])
        return ChartResult(
            statistic=stat, limit=float(self.ucl_), above=above, run_length_at=counts,
            alarm_index=idx,
            alarm_time=None if (idx is None or t is None) else float(t[idx]),
            index=np.arange(start, start + len(Xa)), times=t, chart=self.chart,
            run_length=int(self.run_length),
        )

    def update(self, x: object, time: float | None = None) -> PointResult:
        """Score one new sample and advance the live stream (river's ``learn_one`` style).

        Higher ``statistic`` = more anomalous; the arithmetic is that of :meth:`score`, so
        streaming a sequence gives exactly the batch numbers.
        """
        self._check_fitted()
        xa = self._check_X(np.asarray(x, dtype=float).reshape(1, -1))
        stat, above, counts, new_state = self._advance(xa, self.state_)
        new_state["last_time"] = None if time is None else float(time)
        index = int(self.state_["n_seen"])
        self.state_ = new_state
        return PointResult(
            statistic=float(stat[0]), limit=float(self.ucl_), above=bool(above[0]),
            run=int(counts[0]), alarm=bool(counts[0] >= self.run_length), index=index,
            time=None if time is None else float(time),
        )

    def reset(self) -> Monitor:
        """Rewind the live stream to the end of training."""
        self._check_fitted()
        self.state_ = json.loads(json.dumps(self.train_state_))
        return self

    def state_dict(self) -> dict[str, Any]:
        """The live stream's state as plain JSON types (window contents, run count)."""
        self._check_fitted()
        return json.loads(json.dumps(self.state_))

    def load_state_dict(self, d: dict[str, Any]) -> Monitor:
        """Resume the live stream from a :meth:`state_dict`."""
        self._check_fitted()
        keys = {"engine", "run", "flags", "n_seen"}
        if not isinstance(d, dict) or not keys <= set(d):
            raise DataError(f"a monitor state needs the keys {sorted(keys)}; pass state_dict()")
        ref = self.train_state_["engine"]
        if set(d["engine"]) != set(ref):
            raise DataError(
                f"this state is for another chart (keys {sorted(d['engine'])}, "
                f"expected {sorted(ref)})"
            )
        if "history" in ref:
            h = np.asarray(d["engine"]["history"], dtype=float)
            if h.size and (h.ndim != 2 or h.shape[1] != self.n_components_):
                raise DataError(
                    f"state window has shape {h.shape}, expected rows of {self.n_components_}"
                )
        self.state_ = json.loads(json.dumps(d))
        return self

    # ------------------------------------------------------------------ diagnosis
    def contributions(self, X: object, index: int | None = None) -> Contributions:
        """Which original features drive the statistic of each monitored sample.

        ``values[i, j]`` is feature ``j``'s share of the statistic of sample ``i``; each
        row sums to it (Kourti & MacGregor 1996). See :func:`toolwatch.monitor._contrib.
        contributions` for the decomposition. ``index`` is the point read by default (the
        alarm of ``score(X)`` if not given).
        """
        self._check_fitted()
        return chart_contributions(self, X, index)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """Everything needed to score without the training data, as JSON types."""
        self._check_fitted()
        return monitor_to_dict(self)

    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> Path:
        """Write the trained monitor to one JSON file (see :func:`save_monitor`)."""
        self._check_fitted()
        return save_monitor(path, self, extra)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Monitor:
        """Rebuild a trained monitor from :meth:`to_dict` output."""
        return monitor_from_dict(cls, d)

    @classmethod
    def load(cls, path: str | Path) -> Monitor:
        """Read a monitor written by :meth:`save`; no training data needed."""
        return monitor_from_dict(cls, read_monitor_file(path))


def load_monitor(path: str | Path) -> Monitor:
    """Read a monitor file: the trained monitor with its ``extractor_`` and ``wear_estimate_``."""
    return Monitor.load(path)
