"""Monitoring: PCA, control charts, control limits, run rules, ARL, contributions and a
wear estimate.

The chain (Gui et al., Sec. II.C-D): standardise with the training mean and standard
deviation, project on the principal components (Eq. 11-12), chart the stream, set the
upper control limit from training, and alarm on a run of points above it.

Monitor
-------
Monitor             -- the whole chain as one estimator: fit / score / update / save / load
ChartResult         -- a scored stream: statistic, limit, above, run counts, alarm
PointResult         -- one streamed sample
Contributions       -- per-feature shares of the statistic
CalibrationWarning  -- the training set is too small for the nominal tail
TrainingDriftWarning -- the training rounds drift (not in control)
RECOMMENDED_CHART   -- Monitor parameters of the recommended chart (between-round covariance)
SKLEARN_CHECK_DECISIONS -- scikit-learn checks Monitor() does not pass, each with its reason
SKLEARN_STREAM_CHECKS   -- those of them that no parameters change (stream order, score)
MonitorNotFittedError   -- an untrained monitor used: toolwatch's and scikit-learn's error
save_monitor        -- write a trained monitor (with extractor / wear-estimate slots)
load_monitor        -- read one back, no training data needed

PCA
---
pca                 -- standardisation and principal components (Eq. 11-12)
PcaModel            -- the fitted transform

Charts
------
subgroup_statistics     -- moving-window subgroup means and covariances (Eq. 13)
in_control_reference    -- z̄ and C̄ averaged over the training subgroups (Eq. 14)
moving_window_t2        -- the paper's Hotelling T² of the subgroup means (Eq. 15)
mewma                   -- multivariate EWMA statistic (Lowry et al. 1992)
spe                     -- squared prediction error of the residual subspace

Training check and between-round covariance
-------------------------------------------
training_check          -- Mann-Kendall trend test on the training round medians
mann_kendall            -- Kendall's tau of a series against time, with its p-value
round_covariance        -- between- and within-round covariance (scale="rounds")
RoundCovariance         -- its result

Control limits
--------------
kde_limit               -- quantile of a Gaussian kernel density estimate (Eq. 16)
kde_bandwidth           -- the bandwidth rule used by kde_limit
chi2_limit              -- scaled χ² quantile
f_limit                 -- Phase II F limit of the subgroup T²
bootstrap_limit         -- block-bootstrap quantile of the training statistic
jackson_mudholkar_limit -- SPE limit (Jackson & Mudholkar 1979)

Run rules
---------
alarm_index             -- first point at which k successive (or k of m) points exceed
run_counts              -- the rule's count at every point

Run lengths
-----------
arl_simulate            -- ARL on iid Gaussian streams
arl_bootstrap           -- ARL on block-bootstrap resamples of the training stream
mewma_arl               -- zero-state ARL of a p-variate MEWMA chart
conditional_arl0        -- distribution of the conditional ARL0 by a round bootstrap
arl_rounds              -- ARL of a fixed chart on streams of resampled whole rounds
exact_round_arl         -- the same, exactly, by a Markov chain over rounds
ArlEstimate             -- an ARL with its standard error and censoring

Wear estimate
-------------
WearEstimator           -- features -> flank wear VB with a CV+ interval over tool lives
WearResult              -- an estimated stream: estimate, interval, run counts, alarm
WearPoint               -- one streamed sample of the estimate
UnboundedIntervalWarning -- too few training lives for a finite interval
leave_one_life_out      -- each life estimated by a fit on the others: error, coverage
LifeOutResult           -- its per-row and per-life results

Figures
-------
plot_chart              -- statistic, limit and alarm of a ChartResult
plot_contributions      -- bar chart or heat map of contributions
plot_wear               -- estimate, interval band, limit and alarm of a WearResult
"""

from toolwatch.monitor._arl import ArlEstimate, arl_bootstrap, arl_simulate, mewma_arl
from toolwatch.monitor._charts import (
    in_control_reference,
    mewma,
    moving_window_t2,
    spe,
    subgroup_statistics,
)
from toolwatch.monitor._conditional import arl_rounds, conditional_arl0, exact_round_arl
from toolwatch.monitor._limits import (
    bootstrap_limit,
    chi2_limit,
    f_limit,
    jackson_mudholkar_limit,
    kde_bandwidth,
    kde_limit,
)
from toolwatch.monitor._monitor import RECOMMENDED_CHART, Monitor, load_monitor
from toolwatch.monitor._pca import PcaModel, pca
from toolwatch.monitor._persist import save_monitor
from toolwatch.monitor._plot import plot_chart, plot_contributions
from toolwatch.monitor._results import (
    CalibrationWarning,
    ChartResult,
    Contributions,
    MonitorNotFittedError,
    PointResult,
    TrainingDriftWarning,
)
from toolwatch.monitor._rounds import RoundCovariance, round_covariance
from toolwatch.monitor._rules import alarm_index, run_counts
from toolwatch.monitor._sklearn import SKLEARN_CHECK_DECISIONS, SKLEARN_STREAM_CHECKS
from toolwatch.monitor._trend import mann_kendall, training_check
from toolwatch.monitor._wear import WearEstimator, WearPoint, WearResult
from toolwatch.monitor._wear_core import UnboundedIntervalWarning
from toolwatch.monitor._wear_cv import LifeOutResult, leave_one_life_out
from toolwatch.monitor._wear_plot import plot_wear

__all__ = [
    "RECOMMENDED_CHART",
    "SKLEARN_CHECK_DECISIONS",
    "SKLEARN_STREAM_CHECKS",
    "ArlEstimate",
    "CalibrationWarning",
    "ChartResult",
    "Contributions",
    "LifeOutResult",
    "Monitor",
    "MonitorNotFittedError",
    "PcaModel",
    "PointResult",
    "RoundCovariance",
    "TrainingDriftWarning",
    "UnboundedIntervalWarning",
    "WearEstimator",
    "WearPoint",
    "WearResult",
    "alarm_index",
    "arl_bootstrap",
    "arl_rounds",
    "arl_simulate",
    "bootstrap_limit",
    "chi2_limit",
    "conditional_arl0",
    "exact_round_arl",
    "f_limit",
    "in_control_reference",
    "jackson_mudholkar_limit",
    "kde_bandwidth",
    "kde_limit",
    "leave_one_life_out",
    "load_monitor",
    "mann_kendall",
    "mewma",
    "mewma_arl",
    "moving_window_t2",
    "pca",
    "plot_chart",
    "plot_contributions",
    "plot_wear",
    "round_covariance",
    "run_counts",
    "save_monitor",
    "spe",
    "subgroup_statistics",
    "training_check",
]
