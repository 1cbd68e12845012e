"""The monitor's parameters: the accepted values, the recommended chart, and their check."""

from __future__ import annotations

import difflib
from typing import TYPE_CHECKING, Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.monitor._charts import T2_SCALES
from toolwatch.monitor._limits import check_quantile
from toolwatch.monitor._results import is_number
from toolwatch.monitor._rules import check_rule

if TYPE_CHECKING:
    from toolwatch.monitor._monitor import Monitor

CHARTS = ("t2", "mewma", "spe")
#: The recommended chart: the moving-window T² with the between-round covariance
#: (``scale="rounds"``, fit with ``groups``) and the Phase-II F limit over the training
#: rounds, which holds the estimation error of a covariance from ``m`` round means.
RECOMMENDED_CHART: dict[str, Any] = {"chart": "t2", "scale": "rounds", "limit": "f"}
#: Without ``groups``, training is cut into at most this many consecutive blocks.
MAX_PSEUDO_ROUNDS = 50
LIMITS = ("kde", "f", "chi2", "bootstrap", "jm")
#: The plug-in ARL estimates ``fit`` can compute (``arl_estimates``), in the order it runs them.
ARL_ESTIMATES = ("arl0_simulation", "arl0_bootstrap", "arl1_simulation", "arl1_bootstrap")


def arl_estimate_names(value: object) -> tuple[str, ...]:
    """The estimates ``arl_estimates`` asks for, in :data:`ARL_ESTIMATES` order.

    ``"all"`` is every one; a name is that one; a tuple or list is those named. Raises
    :class:`DataError` (one line, with the nearest valid value) for anything else.
    """
    allowed = f"'all', one of {ARL_ESTIMATES} or a tuple of them"
    choices: tuple[str, ...]
    if isinstance(value, str):
        if value == "all":
            return ARL_ESTIMATES
        names: tuple[object, ...] = (value,)
        choices = ("all", *ARL_ESTIMATES)
    elif isinstance(value, tuple | list):
        if not value:
            raise DataError(f"arl_estimates is empty; name at least one of {ARL_ESTIMATES} "
                            "(arl=False computes none)")
        names, choices = tuple(value), ARL_ESTIMATES
    else:
        raise DataError(f"arl_estimates must be {allowed}, got {value!r}; e.g. 'all'")
    for name in names:
        if name not in ARL_ESTIMATES:
            near = difflib.get_close_matches(str(name), choices, n=1, cutoff=0.0)[0]
            raise DataError(f"arl_estimates must be {allowed}, got {value!r}; "
                            f"did you mean {near!r}?")
    return tuple(k for k in ARL_ESTIMATES if k in names)


def validate_params(mon: Monitor) -> None:
    """Check the constructor arguments (at the start of ``fit``, scikit-learn style)."""
    if mon.arl_process not in ("effects", "rounds"):
        raise DataError(f"arl_process must be 'effects' or 'rounds', got {mon.arl_process!r}")
    if mon.chart not in CHARTS:
        raise DataError(f"chart must be one of {CHARTS}, got {mon.chart!r}")
    check_quantile(mon.alpha, "alpha", "0.001 for a 0.1 % false-alarm level")
    if not (is_number(mon.limit) or mon.limit in LIMITS):
        raise DataError(f"limit must be one of {LIMITS} or a number, got {mon.limit!r}")
    if mon.limit == "jm" and mon.chart != "spe":
        raise DataError("limit='jm' (Jackson-Mudholkar) is for chart='spe' only")
    if mon.limit == "f" and mon.chart != "t2":
        raise DataError(f"limit='f' is defined for chart='t2' only, not {mon.chart!r}")
    if mon.chart == "spe" and not mon.pca:
        raise DataError("chart='spe' needs pca=True: the SPE lives in the residual subspace")
    if isinstance(mon.window, bool) or not isinstance(mon.window, int | np.integer) or (
        mon.window < 1
    ):
        raise DataError(f"window must be a positive integer, got {mon.window!r}")
    if mon.scale not in T2_SCALES:
        raise DataError(f"scale must be one of {T2_SCALES}, got {mon.scale!r}")
    if mon.scale == "rounds" and mon.chart != "t2":
        raise DataError(f"scale='rounds' is for chart='t2', not {mon.chart!r}")
    check_quantile(mon.trend_alpha, "trend_alpha", "0.05")
    arl_estimate_names(mon.arl_estimates)
    if isinstance(mon.arl_boot, bool) or not isinstance(mon.arl_boot, int | np.integer) or (
        mon.arl_boot < 0 or mon.arl_boot == 1
    ):
        raise DataError(f"arl_boot must be 0 (none) or an integer >= 2, got {mon.arl_boot!r}")
    if not (is_number(mon.lam) and 0.0 < float(mon.lam) <= 1.0):
        raise DataError(f"lam must be in (0, 1], got {mon.lam!r}")
    if mon.mewma_covariance not in ("asymptotic", "exact"):
        raise DataError(
            f"mewma_covariance must be 'asymptotic' or 'exact', got {mon.mewma_covariance!r}"
        )
    if mon.singular not in ("raise", "drop"):
        raise DataError(f"singular must be 'raise' or 'drop', got {mon.singular!r}")
    check_rule(mon.rule, mon.run_length, mon.rule_window)
    if mon.block_length is not None and (
        isinstance(mon.block_length, bool) or int(mon.block_length) < 1
    ):
        raise DataError(f"block_length must be a positive integer, got {mon.block_length!r}")
