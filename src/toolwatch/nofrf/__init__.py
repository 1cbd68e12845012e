"""Nonlinear output frequency response functions by the GALEs (paper Sec. II.B, Eq. 6-10).

Excitation
----------
Excitation        -- the input u* and its FFT grid: Eq. 17 sinc, the paper's setting, any array

GALEs
-----
gales             -- n-th order outputs y_1..y_N of a polynomial NARX model (Eq. 8-9)

NOFRFs
------
nofrf             -- G_n = F[y_n] / F[(u*)^n] on the characteristic bands or Ω_n (Eq. 10)
NofrfPlan         -- the excitation-only part, built once to evaluate many models
NofrfResult       -- per order: freqs, complex G, magnitude, y_n, band; grid; convergence
NofrfOrder        -- one order of a result
nofrf_features    -- |G_1..G_N| over the bands as one vector with labels (Sec. II.C)
frequency_label   -- the feature name "G<n>@<f>Hz"
write_nofrf       -- a result to .json or .csv
volterra_check    -- the series at another amplitude: growth rate per order, residual
                     against the model's own simulated response
VolterraCheck     -- its result
NofrfConvergenceWarning -- ||y_{n+1}|| >= ||y_n||: the series diverges at this amplitude
NofrfTruncationWarning  -- y_n has not died out by the end of the padded record

Plots
-----
plot_nofrf        -- |G_1..G_N| against frequency, like the paper's Fig. 3
"""

from toolwatch.nofrf._convergence import VolterraCheck, volterra_check
from toolwatch.nofrf._excitation import (
    PAPER_AMPLITUDE,
    PAPER_BAND,
    PAPER_DURATION,
    PAPER_RESOLUTION,
    Excitation,
)
from toolwatch.nofrf._gales import gales
from toolwatch.nofrf._nofrf import (
    DEFAULT_THRESHOLD,
    EXTRA_CHECK_ORDERS,
    TAIL_TOLERANCE,
    NofrfConvergenceWarning,
    NofrfOrder,
    NofrfPlan,
    NofrfResult,
    NofrfTruncationWarning,
    frequency_label,
    nofrf,
    nofrf_features,
    write_nofrf,
)
from toolwatch.nofrf._plot import plot_nofrf

__all__ = [
    "DEFAULT_THRESHOLD",
    "EXTRA_CHECK_ORDERS",
    "PAPER_AMPLITUDE",
    "PAPER_BAND",
    "PAPER_DURATION",
    "PAPER_RESOLUTION",
    "Excitation",
    "NofrfConvergenceWarning",
    "NofrfOrder",
    "NofrfPlan",
    "NofrfResult",
    "NofrfTruncationWarning",
    "TAIL_TOLERANCE",
    "VolterraCheck",
    "frequency_label",
    "gales",
    "nofrf",
    "nofrf_features",
    "plot_nofrf",
    "volterra_check",
    "write_nofrf",
]
