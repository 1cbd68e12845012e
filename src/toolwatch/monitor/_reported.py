"""The monitor's reported in-control ARL and limit, read from what ``fit`` learned.

Fitted attributes computed on access (properties): on an unfitted monitor they raise
``AttributeError`` like any missing attribute, so ``hasattr``, ``dir()`` and IPython's
tab completion work before ``fit``; the methods that need a trained monitor raise
:class:`~toolwatch._errors.NotFittedError` instead.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ReportedArlMixin"]


class ReportedArlMixin:
    """``arl0_plugin_``, ``arl0_distribution_``, ``arl0_q10_``, ``arl0_median_``,
    ``threshold_``."""

    def _fitted(self, name: str) -> dict[str, Any]:
        """``arl_report_``, or the AttributeError of a missing fitted attribute ``name``."""
        report = self.__dict__.get("arl_report_")
        if report is None or "ucl_" not in self.__dict__:
            raise AttributeError(
                f"{name} is learned by fit; this Monitor is not trained yet (call fit(X) "
                "or Monitor.load(path))"
            )
        return dict(report)

    def _conditional(self, name: str) -> dict[str, Any] | None:
        c = self._fitted(name).get("arl0_conditional")
        return c if isinstance(c, dict) and c.get("values") else None

    @property
    def arl0_plugin_(self) -> float:
        """Plug-in in-control ARL (samples): the chart taken as the truth."""
        c = self._conditional("arl0_plugin_")
        if c is not None:
            return float(c["plugin"]["arl"])
        rep = self._fitted("arl0_plugin_")
        for key in ("arl0_bootstrap", "arl0_simulation"):
            if isinstance(rep.get(key), dict):
                return float(rep[key]["arl"])
        return float("nan")

    @property
    def arl0_distribution_(self) -> np.ndarray:
        """Conditional ARL0 of every round-bootstrap refit (empty without the bootstrap)."""
        c = self._conditional("arl0_distribution_")
        return np.asarray([] if c is None else c["values"], dtype=float)

    @property
    def arl0_q10_(self) -> float:
        """10 % quantile of the conditional ARL0 distribution (NaN without it)."""
        c = self._conditional("arl0_q10_")
        return float("nan") if c is None else float(c["q10"])

    @property
    def arl0_median_(self) -> float:
        """Median of the conditional ARL0 distribution (NaN without it)."""
        c = self._conditional("arl0_median_")
        return float("nan") if c is None else float(c["median"])

    @property
    def threshold_(self) -> float:
        """The upper control limit (PyOD's name for ``ucl_``)."""
        if "ucl_" not in self.__dict__:
            raise AttributeError("threshold_ is learned by fit; this Monitor is not trained "
                                 "yet (call fit(X) or Monitor.load(path))")
        return float(self.__dict__["ucl_"])
