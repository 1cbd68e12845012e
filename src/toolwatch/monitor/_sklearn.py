"""The monitor as a scikit-learn outlier detector: ``score_samples``, ``decision_function``,
``predict``, and the decisions behind the scikit-learn checks it does not pass.

scikit-learn's outlier detectors (``IsolationForest``, ``LocalOutlierFactor``) share one
convention [1]_: ``score_samples`` is lower for more abnormal samples,
``decision_function = score_samples - offset_`` is negative for outliers, and ``predict``
is +1 for inliers and -1 for outliers, with ``decision_function >= 0`` exactly where
``predict`` is +1. :class:`SklearnOutlierMixin` gives the monitor these three methods on
the chart statistic, so ``make_pipeline(StandardScaler(), Monitor()).predict(X)`` and
``roc_auc_score(is_normal, mon.decision_function(X))`` work as with any other detector.

References
----------
.. [1] scikit-learn developers, "Novelty and Outlier Detection", scikit-learn user guide,
       section 2.7 (``predict``, ``decision_function``, ``score_samples``, ``offset_``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from toolwatch.monitor._results import ChartResult, check_matrix

__all__ = ["SKLEARN_CHECK_DECISIONS", "SKLEARN_STREAM_CHECKS", "SklearnOutlierMixin"]

_SMALL = ("the default monitor needs at least n_components + window (20) training rows "
          "and refuses fewer with a DataError; this check fits on 10-21 rows (it passes "
          "with window=5)")
_STREAM = ("a moving-window chart scores a stream: a sample's statistic depends on the "
           "samples before it (Eq. 13-15), so reordering or subsetting X changes it")
_SCORE = ("score(X, times) returns the chart over the stream (a ChartResult), the API "
          "the CLI, study and service use, not scikit-learn's score(X, y) -> float; the "
          "per-sample outputs are score_samples, decision_function and predict")
_ALPHA = ("the limit is the 1 - alpha = 0.999 quantile of the in-control statistic "
          "(Eq. 16): on the check's 300 in-control samples no point is above it, while the "
          "check expects some (its detectors' contamination); it passes with alpha=0.05")

#: The scikit-learn estimator checks that ``Monitor()`` (default parameters) does not
#: pass, each with the reason: a decision, not a defect. Use as
#: ``check_estimator(Monitor(), expected_failed_checks=SKLEARN_CHECK_DECISIONS)``.
#: ``Monitor(window=5, alpha=0.05)`` passes every check but :data:`SKLEARN_STREAM_CHECKS`.
SKLEARN_CHECK_DECISIONS: dict[str, str] = {
    "check_fit_score_takes_y": "the second argument of fit and score is the samples' "
                               "times (the stream's clock), not y; " + _SCORE,
    "check_pipeline_consistency": _SCORE,
    "check_methods_sample_order_invariance": _STREAM,
    "check_methods_subset_invariance": _STREAM,
    "check_outliers_fit_predict": _ALPHA,
    "check_outliers_train": _ALPHA,
    **dict.fromkeys((
        "check_estimators_dtypes", "check_estimators_fit_returns_self",
        "check_readonly_memmap_input", "check_estimators_overwrite_params",
        "check_dont_overwrite_parameters", "check_n_features_in_after_fitting",
        "check_estimators_nan_inf", "check_f_contiguous_array_estimator",
        "check_dict_unchanged", "check_fit2d_predict1d",
        "check_classifier_data_not_an_array",
    ), _SMALL),
}

#: The checks that fail whatever the parameters: the stream and ``score`` decisions.
SKLEARN_STREAM_CHECKS: dict[str, str] = {
    name: SKLEARN_CHECK_DECISIONS[name]
    for name in ("check_fit_score_takes_y", "check_pipeline_consistency",
                 "check_methods_sample_order_invariance", "check_methods_subset_invariance")
}


class _Chart(Protocol):
    """What the mixin uses of :class:`Monitor`."""

    ucl_: float

    def score(self, X: object, times: object = None) -> ChartResult: ...

    def _check_fitted(self) -> None: ...

    def _statistic(self, X: object) -> np.ndarray: ...

    def decision_function(self, X: object) -> np.ndarray: ...


class SklearnOutlierMixin:
    """``score_samples``, ``decision_function`` and ``predict`` on the chart statistic.

    Every method scores ``X`` as :meth:`Monitor.score` does: as the stream following
    training (the first windows hold the last training samples), without moving the
    live stream. The point-wise label is the statistic against the limit; the alarm of
    the run rule (``run_length`` successive points above it) is
    :attr:`ChartResult.alarm_index`.
    """

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "ucl_")

    @property
    def offset_(self) -> float:
        """``-ucl_``: ``decision_function = score_samples - offset_`` (scikit-learn's name)."""
        if not hasattr(self, "ucl_"):
            raise AttributeError("offset_ is learned by fit; this Monitor is not trained yet")
        return -float(self.ucl_)

    def _statistic(self: _Chart, X: object) -> np.ndarray:
        self._check_fitted()
        Xa = check_matrix(X, two_d=True)
        return np.asarray(self.score(Xa).statistic, dtype=float)

    def score_samples(self: _Chart, X: object) -> np.ndarray:
        """Minus the chart statistic of each sample: the lower, the more abnormal.

        Parameters
        ----------
        X : array_like, shape (n, R)
            Feature vectors in stream order, following training.

        Returns
        -------
        ndarray of float, shape (n,)
            ``-score(X).statistic`` (scikit-learn's sign; the statistic itself is
            higher for more anomalous samples).
        """
        return -self._statistic(X)

    def decision_function(self: _Chart, X: object) -> np.ndarray:
        """The limit minus the chart statistic: negative above the limit.

        Returns
        -------
        ndarray of float, shape (n,)
            ``ucl_ - score(X).statistic`` = ``score_samples(X) - offset_``; positive in
            control, negative for a point above the limit (scikit-learn's sign: its
            checks require ``decision_function >= 0`` exactly where ``predict`` is +1).
        """
        statistic = self._statistic(X)  # NotFittedError first on an untrained monitor
        return float(self.ucl_) - statistic

    def predict(self: _Chart, X: object) -> np.ndarray:
        """+1 for a point in control, -1 for a point above the limit.

        Returns
        -------
        ndarray of int, shape (n,)
            As scikit-learn's outlier detectors: ``where(decision_function(X) >= 0, 1,
            -1)``. The run rule's alarm (``run_length`` successive points above the
            limit) is :attr:`ChartResult.alarm_index` of :meth:`score`.
        """
        return np.where(self.decision_function(X) >= 0, 1, -1).astype(int)
