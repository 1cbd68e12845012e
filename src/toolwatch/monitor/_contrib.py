"""Contributions: how much each original feature adds to a chart statistic."""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolwatch.monitor._engines import SpeEngine
from toolwatch.monitor._results import Contributions

if TYPE_CHECKING:
    from toolwatch.monitor._monitor import Monitor


def contributions(mon: Monitor, X: object, index: int | None = None) -> Contributions:
    r"""Which original features drive the statistic of each monitored sample of ``mon``.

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
    For T² and MEWMA with deviation :math:`d` of the chart input (:math:`z_k - \bar z`
    or :math:`Z_i`), factor :math:`g` and in-control matrix :math:`M` (:math:`\bar C`
    or :math:`\Sigma_Z`), the statistic :math:`g\, d M^{-1} d^T` splits over the
    standardised features as

    .. math:: c_j = g\, (d P'^T)_j\, (d M^{-1} P'^T)_j, \qquad \sum_j c_j = T^2,

    using :math:`P'^T P' = I` (Kourti & MacGregor 1996); a contribution can be
    negative. Without PCA, :math:`P' = I`. For SPE, :math:`c_j = e_j^2`, the squared
    residual of feature ``j``.

    References
    ----------
    .. [1] T. Kourti, J. F. MacGregor, "Multivariate SPC methods for process and
       product monitoring", *J. Quality Technology* 28(4), 409-428, 1996.
    """
    Xa = mon._check_X(X)
    u = mon._chart_input(Xa)
    eng = mon.engine_
    state = mon.train_state_["engine"]
    if isinstance(eng, SpeEngine):
        values = eng.residuals(u) ** 2
    else:
        d, g = eng.deviations(u, state)
        Minv = eng.W @ eng.W.T
        back, fwd = d, d @ Minv
        if mon.pca_ is not None:
            P = mon.pca_.loadings
            back, fwd = d @ P.T, fwd @ P.T
        values = g[:, None] * back * fwd
    res = mon.score(Xa)
    stat = res.statistic
    if index is None:
        index = res.alarm_index
    return Contributions(values, list(mon.feature_names_in_), stat, index, mon.chart)
