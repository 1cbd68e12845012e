"""The trained monitor: standardise -> PCA -> chart -> limit -> run rule, in one estimator.

The result types live in ``_results``, the limit and its calibration report in
``_calibration``, the file format in ``_persist``.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from toolwatch._errors import DataError, NotFittedError
from toolwatch.monitor._arl import ArlEstimate, arl_simulate
from toolwatch.monitor._calibration import arl_kwargs, arl_report, control_limit, tail_report
from toolwatch.monitor._charts import in_control_reference, whitening
from toolwatch.monitor._engines import Engine, MewmaEngine, SpeEngine, T2Engine
from toolwatch.monitor._limits import check_quantile
from toolwatch.monitor._pca import PcaModel, pca, standardization
from toolwatch.monitor._persist import (
    monitor_from_dict,
    monitor_to_dict,
    read_monitor_file,
    save_monitor,
)
from toolwatch.monitor._results import (
    CalibrationWarning,
    ChartResult,
    Contributions,
    PointResult,
    check_matrix,
    check_times,
    is_number,
)
from toolwatch.monitor._rules import check_rule, run_counts

logger = logging.getLogger(__name__)

__all__ = ["CalibrationWarning", "ChartResult", "Contributions", "Monitor", "PointResult",
           "load_monitor"]

CHARTS = ("t2", "mewma", "spe")
LIMITS = ("kde", "f", "chi2", "bootstrap", "jm")


class Monitor(BaseEstimator):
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
    scale : {"paper", "subgroup"}, default "paper"
        Factor of Eq. 15: ``R'`` as written, or the subgroup size ``n_k``.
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
    arl_noncentrality : float, default 1.0
        Mean shift for ARL1, in in-control standard deviations along the first component.
    arl_reps, arl_max_len : int
        Replicate streams and their length cap for the ARL estimates.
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
        Upper control limit (``threshold_`` is the same number).
    train_statistic_ : ndarray, shape (P1,)
        The chart statistic over the training stream.
    labels_ : ndarray of bool, shape (P1,)
        Training points above the limit.
    arl_report_ : dict
        ARL0 / ARL1 by simulation and block bootstrap, the effective sample size and a
        warning when the training set is too small for the tail. Both are plug-in
        estimates (the training estimates taken as the truth), so ARL0 is an upper bound
        for a small training set.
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
        arl_noncentrality: float = 1.0,
        arl_reps: int = 100,
        arl_max_len: int = 10000,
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
        self.arl_noncentrality = arl_noncentrality
        self.arl_reps = arl_reps
        self.arl_max_len = arl_max_len
        self.random_state = random_state

    # ------------------------------------------------------------------ validation
    def _validate_params(self) -> None:
        if self.chart not in CHARTS:
            raise DataError(f"chart must be one of {CHARTS}, got {self.chart!r}")
        check_quantile(self.alpha, "alpha", "0.001 for a 0.1 % false-alarm level")
        if not (is_number(self.limit) or self.limit in LIMITS):
            raise DataError(f"limit must be one of {LIMITS} or a number, got {self.limit!r}")
        if self.limit == "jm" and self.chart != "spe":
            raise DataError("limit='jm' (Jackson-Mudholkar) is for chart='spe' only")
        if self.limit == "f" and self.chart != "t2":
            raise DataError(f"limit='f' is defined for chart='t2' only, not {self.chart!r}")
        if self.chart == "spe" and not self.pca:
            raise DataError("chart='spe' needs pca=True: the SPE lives in the residual subspace")
        if isinstance(self.window, bool) or not isinstance(self.window, int | np.integer) or (
            self.window < 1
        ):
            raise DataError(f"window must be a positive integer, got {self.window!r}")
        if self.scale not in ("paper", "subgroup"):
            raise DataError(f"scale must be 'paper' or 'subgroup', got {self.scale!r}")
        if not (is_number(self.lam) and 0.0 < float(self.lam) <= 1.0):
            raise DataError(f"lam must be in (0, 1], got {self.lam!r}")
        if self.mewma_covariance not in ("asymptotic", "exact"):
            raise DataError(
                f"mewma_covariance must be 'asymptotic' or 'exact', got {self.mewma_covariance!r}"
            )
        if self.singular not in ("raise", "drop"):
            raise DataError(f"singular must be 'raise' or 'drop', got {self.singular!r}")
        check_rule(self.rule, self.run_length, self.rule_window)
        if self.block_length is not None and (
            isinstance(self.block_length, bool) or int(self.block_length) < 1
        ):
            raise DataError(f"block_length must be a positive integer, got {self.block_length!r}")

    # ------------------------------------------------------------------ fitting
    def fit(
        self, X: object, times: object = None, feature_names: list[str] | None = None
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
                f"training has {n} samples but {what} = {need}; train on more samples or "
                "keep fewer components"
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
        self.arl_report_ = arl_report(self, u) if self.arl else tail_report(self)
        if self.arl_report_.get("warning"):
            warnings.warn(self.arl_report_["warning"], CalibrationWarning, stacklevel=2)
        return self

    @property
    def threshold_(self) -> float:
        """The upper control limit (PyOD's name for ``ucl_``)."""
        self._check_fitted()
        return float(self.ucl_)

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
        if self.chart == "t2":
            self.z_bar_, self.C_bar_ = in_control_reference(u, self.window)  # Eq. 14
            W, self.dropped_components_ = whitening(self.C_bar_, self.singular, names)
            t2 = T2Engine(self.z_bar_, W, int(self.window), self.scale)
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
            raise NotFittedError(
                "this Monitor is not trained yet; call fit(X) or Monitor.load(path)"
            )

    def _check_X(self, X: object) -> np.ndarray:
        Xa = check_matrix(X)
        if Xa.shape[1] != self.n_features_in_:
            raise DataError(
                f"X has {Xa.shape[1]} features but the monitor was trained on "
                f"{self.n_features_in_}; extract the features with the training configuration"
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

    def score(self, X: object, times: object = None) -> ChartResult:
        """Chart statistic, exceedances and the alarm for samples following training.

        Parameters
        ----------
        X : array_like, shape (n, R)
            Monitoring feature vectors in stream order.
        times : array_like, shape (n,), optional
            Their times; ``alarm_time`` is read from these.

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

        Parameters
        ----------
        X : array_like, shape (n, R)
            Monitoring samples, as given to :meth:`score`.
        index : int, optional
            The point to read by default (the alarm of ``score(X)`` if not given).

        Returns
        -------
        Contributions
            ``values`` of shape (n, R); each row sums to the statistic.

        Notes
        -----
        For T² and MEWMA with deviation :math:`d` of the chart input (:math:`z_k - \\bar z`
        or :math:`Z_i`), factor :math:`g` and in-control matrix :math:`M` (:math:`\\bar C`
        or :math:`\\Sigma_Z`), the statistic :math:`g\\, d M^{-1} d^T` splits over the
        standardised features as

        .. math:: c_j = g\\, (d P'^T)_j\\, (d M^{-1} P'^T)_j, \\qquad \\sum_j c_j = T^2,

        using :math:`P'^T P' = I` (Kourti & MacGregor 1996); a contribution can be
        negative. Without PCA, :math:`P' = I`. For SPE, :math:`c_j = e_j^2`, the squared
        residual of feature ``j``.

        References
        ----------
        .. [1] T. Kourti, J. F. MacGregor, "Multivariate SPC methods for process and
           product monitoring", *J. Quality Technology* 28(4), 409-428, 1996.
        """
        self._check_fitted()
        Xa = self._check_X(X)
        u = self._chart_input(Xa)
        eng = self.engine_
        state = self.train_state_["engine"]
        if isinstance(eng, SpeEngine):
            values = eng.residuals(u) ** 2
        else:
            d, g = eng.deviations(u, state)
            Minv = eng.W @ eng.W.T
            back, fwd = d, d @ Minv
            if self.pca_ is not None:
                P = self.pca_.loadings
                back, fwd = d @ P.T, fwd @ P.T
            values = g[:, None] * back * fwd
        res = self.score(Xa)
        stat = res.statistic
        if index is None:
            index = res.alarm_index
        return Contributions(values, list(self.feature_names_in_), stat, index, self.chart)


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
