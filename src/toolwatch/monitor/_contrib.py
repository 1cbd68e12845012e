"""Contributions: how much each original feature adds to a chart statistic."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from toolwatch._errors import DataError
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


#: A NOFRF feature name, ``"G2@340.25Hz"`` or ``"log10G2@340.25Hz"``: order and frequency.
_NOFRF_NAME = re.compile(r"^(?:log10)?G(?P<order>\d+)@(?P<freq>[0-9.eE+-]+)Hz$")


def is_nofrf_name(name: object) -> bool:
    """Whether a feature name is a NOFRF bin, ``"G<n>@<f>Hz"`` (or ``"log10G<n>@<f>Hz"``)."""
    return _NOFRF_NAME.match(str(name)) is not None


def feature_groups(names: Sequence[str], bands_per_order: int = 4) -> dict[str, list[int]]:
    """Group feature columns by NOFRF order and frequency band; other features alone.

    Each order's bins (``"G<n>@<f>Hz"``) are split into ``bands_per_order`` sub-bands of
    equal width over that order's frequency range, labelled ``"G2 334-339 Hz"``; a
    feature whose name is not a NOFRF bin (e.g. the signal statistics) is its own group.

    Returns
    -------
    dict of str to list of int
        Group label -> column positions, in the order the groups first appear.
    """
    if isinstance(bands_per_order, bool) or not isinstance(bands_per_order, int) \
            or bands_per_order < 1:
        raise DataError(f"bands_per_order must be a positive integer, got {bands_per_order!r}")
    parsed = [_NOFRF_NAME.match(str(n)) for n in names]
    span: dict[int, tuple[float, float]] = {}
    for m in parsed:
        if m is not None:
            order, f = int(m["order"]), float(m["freq"])
            lo, hi = span.get(order, (f, f))
            span[order] = (min(lo, f), max(hi, f))
    groups: dict[str, list[int]] = {}
    for j, (name, m) in enumerate(zip(names, parsed, strict=True)):
        if m is None:
            groups.setdefault(str(name), []).append(j)
            continue
        order, f = int(m["order"]), float(m["freq"])
        lo, hi = span[order]
        width = (hi - lo) / bands_per_order
        k = min(int((f - lo) / width), bands_per_order - 1) if width > 0 else 0
        a, b = lo + k * width, lo + (k + 1) * width if width > 0 else hi
        groups.setdefault(f"G{order} {a:.4g}-{b:.4g} Hz", []).append(j)
    return groups


def group_contributions(contrib: Contributions, bands_per_order: int = 4) -> Contributions:
    """Contributions summed over groups of features (:func:`feature_groups`).

    Neighbouring NOFRF bins are strongly correlated, so the per-feature contributions
    of one band are nearly equal and a top-20 bar chart shows 20 identical bars; summed
    by order and band they say which order and which part of its band drive the
    statistic. Each row still sums to the statistic.

    Returns
    -------
    Contributions
        ``values`` of shape (n, groups), ``names`` the group labels, ``extra["groups"]``
        the member feature names of each group.
    """
    groups = feature_groups(contrib.names, bands_per_order)
    values = np.column_stack([contrib.values[:, idx].sum(axis=1) for idx in groups.values()])
    members = {label: [contrib.names[j] for j in idx] for label, idx in groups.items()}
    return Contributions(values, list(groups), contrib.statistic, contrib.index, contrib.chart,
                         {**contrib.extra, "groups": members})
