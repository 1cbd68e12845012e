"""Covariance of a window mean with the variation between rounds in it (``scale="rounds"``).

The paper's ``C̄`` (Eq. 14) averages covariances *within* moving windows, so it holds the
snapshot-to-snapshot scatter only. Between round cuts the features also move (set-up,
temperature, chip load), and a chart that does not know this alarms on every ordinary
round-to-round change. Here the chart input is modelled as a one-way random-effects
layout: sample ``p`` of round ``r`` is :math:`t_p = \\mu + b_r + e_p` with round effects
:math:`b_r \\sim (0, \\Sigma_B)` and within-round scatter :math:`e_p \\sim (0, \\Sigma_W)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolwatch._errors import DataError


@dataclass(frozen=True)
class RoundCovariance:
    """Between- and within-round moments of a training stream.

    Attributes
    ----------
    means : ndarray, shape (m, d)
        Round means :math:`\\bar t_r`, rounds in stream order.
    sizes : ndarray of int, shape (m,)
        Samples per round :math:`n_r`.
    between : ndarray, shape (d, d)
        Sample covariance of the round means, :math:`S_B` (``ddof=1``).
    within : ndarray, shape (d, d)
        Pooled within-round covariance :math:`\\hat\\Sigma_W`.
    between_component : ndarray, shape (d, d)
        :math:`\\hat\\Sigma_B`, the positive semi-definite part of
        :math:`S_B - \\hat\\Sigma_W\\, \\overline{n^{-1}}`.
    """

    means: np.ndarray
    sizes: np.ndarray
    between: np.ndarray
    within: np.ndarray
    between_component: np.ndarray

    @property
    def n_rounds(self) -> int:
        return int(self.sizes.size)

    def window_mean_covariance(self, window: int) -> np.ndarray:
        """:math:`M_w = \\hat\\Sigma_B + \\hat\\Sigma_W / w`: covariance of a ``w``-sample mean."""
        return self.between_component + self.within / float(window)


def _psd_part(A: np.ndarray) -> np.ndarray:
    vals, vecs = np.linalg.eigh((A + A.T) / 2)
    return (vecs * np.clip(vals, 0.0, None)) @ vecs.T


def round_covariance(t: np.ndarray, ids: np.ndarray) -> RoundCovariance:
    """Between- and within-round covariance of a stream whose rounds are ``ids``.

    Parameters
    ----------
    t : ndarray, shape (P, d)
        Chart input (PCA scores or standardised features).
    ids : ndarray of int, shape (P,)
        Round of each sample, ``0 .. m-1``.

    Returns
    -------
    RoundCovariance

    Notes
    -----
    With :math:`m` rounds of :math:`n_r` samples, round means :math:`\\bar t_r` and
    :math:`N = \\sum_r n_r`,

    .. math::
        S_B = \\frac{1}{m-1} \\sum_r (\\bar t_r - \\bar{\\bar t})^T (\\bar t_r - \\bar{\\bar t}),
        \\qquad
        \\hat\\Sigma_W = \\frac{1}{N - m} \\sum_r \\sum_{p \\in r}
        (t_p - \\bar t_r)^T (t_p - \\bar t_r),

    and since :math:`E[S_B] = \\Sigma_B + \\Sigma_W \\overline{n^{-1}}` for the unweighted
    mean of round means (:math:`\\overline{n^{-1}}` the mean of :math:`1/n_r`), the
    moment estimate of the between-round covariance is
    :math:`\\hat\\Sigma_B = [S_B - \\hat\\Sigma_W \\overline{n^{-1}}]_+`, negative
    eigenvalues set to zero (the ANOVA estimator of a variance component, truncated) [1]_.

    References
    ----------
    .. [1] S. R. Searle, G. Casella, C. E. McCulloch, *Variance Components*, Wiley, 1992,
       Sec. 3.5 (one-way classification, ANOVA estimators).
    """
    t = np.asarray(t, dtype=float)
    ids = np.asarray(ids, dtype=np.int64)
    m = int(ids.max()) + 1
    if m < 3:
        raise DataError(
            f"the training stream has {m} round(s); a between-round covariance needs at "
            "least 3 (more rounds than chart components for the F limit)"
        )
    sizes = np.bincount(ids, minlength=m)
    if (sizes == 0).any():
        raise DataError("round ids must be 0 .. m-1 with every round present")
    d = t.shape[1]
    sums = np.zeros((m, d))
    np.add.at(sums, ids, t)
    means = sums / sizes[:, None]
    resid = t - means[ids]
    n = int(sizes.sum())
    if n <= m:
        raise DataError(f"{n} samples in {m} rounds: every round needs 2+ samples for the "
                        "within-round scatter")
    within = resid.T @ resid / (n - m)
    between = np.atleast_2d(np.cov(means.T, ddof=1))
    comp = _psd_part(between - within * float(np.mean(1.0 / sizes)))
    return RoundCovariance(means, sizes, between, within, comp)


def rounds_reference(
    t: np.ndarray, ids: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray, RoundCovariance]:
    """In-control mean and window-mean covariance for ``scale="rounds"``.

    Returns ``z_bar`` (the mean of the round means), :math:`M_w = \\hat\\Sigma_B +
    \\hat\\Sigma_W / w` (the covariance of the mean of ``w`` samples of one round, which
    takes the place of Eq. 14's ``C̄``) and the :class:`RoundCovariance`. With these the
    in-control :math:`T^2_k = (z_k - \\bar z) M_w^{-1} (z_k - \\bar z)^T` has mean about
    :math:`R'` whatever the split of the variance between and within rounds.
    """
    rc = round_covariance(t, ids)
    return rc.means.mean(axis=0), rc.window_mean_covariance(window), rc
