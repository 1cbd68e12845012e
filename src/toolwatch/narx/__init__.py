"""Polynomial NARX identification (paper Sec. II.A, Eq. 1-5).

Identification
--------------
identify        -- dictionary -> FROLS -> ridge with λ search: one call, a NarxModel
identify_batch  -- identify many segments; a failed one keeps its reason, the rest go on

Building blocks
---------------
candidate_terms -- all monomials up to degree ℓ of y(t-1..ny), u(t-1..nu)
n_candidates    -- how many there are
build_dictionary -- the dictionary matrix D and target y of Eq. 3
dictionary_gram -- DᵀD from the dictionary's shift structure (lagged columns are delays)
lagged_gram     -- DᵀD and Dᵀy from sums of products of the lagged signals, D never formed
dictionary_columns -- only the chosen columns of D
frols           -- forward orthogonal least squares term selection by ERR (Billings 2013)
frols_signals   -- FROLS on the dictionary of (u, y) without forming it
information_criterion -- AIC, BIC, FPE from the error-to-signal ratio
ridge           -- (WᵀW + λI)⁻¹Wᵀy, Eq. 5
search_lambda   -- λ by differential evolution: stable, robust, accurate

Fixed structure
---------------
ModelStructure  -- a term set without coefficients, selected once for many segments (JSON)
select_structure_pooled -- FROLS on the pooled regression of several segments
fit_structure   -- coefficients of a fixed term set on one segment (ridge, λ search)

Model
-----
NarxModel -- terms, coefficients, ERR, λ; predict, simulate, poles, summary, JSON round trip
Term      -- one monomial of lagged outputs and inputs

Results
-------
FrolsResult  -- selected columns, ERR, coefficients, criterion values
LambdaSearch -- chosen λ, parameters, objective, margin
BatchItem    -- one segment of identify_batch
"""

from toolwatch.narx._batch import BatchItem, identify_batch
from toolwatch.narx._dictionary import (
    build_dictionary,
    candidate_terms,
    dictionary_columns,
    dictionary_gram,
    lagged_gram,
    n_candidates,
)
from toolwatch.narx._estimate import (
    LambdaSearch,
    identify,
    ridge,
    search_lambda,
)
from toolwatch.narx._frols import (
    CRITERIA,
    FrolsResult,
    frols,
    frols_signals,
    information_criterion,
)
from toolwatch.narx._model import FORMAT, NarxModel, Term
from toolwatch.narx._structure import (
    STRUCTURE_FORMAT,
    ModelStructure,
    fit_structure,
    select_structure_pooled,
)

__all__ = [
    "CRITERIA",
    "FORMAT",
    "STRUCTURE_FORMAT",
    "BatchItem",
    "FrolsResult",
    "LambdaSearch",
    "ModelStructure",
    "NarxModel",
    "Term",
    "build_dictionary",
    "candidate_terms",
    "dictionary_columns",
    "dictionary_gram",
    "fit_structure",
    "frols",
    "frols_signals",
    "identify",
    "identify_batch",
    "information_criterion",
    "lagged_gram",
    "n_candidates",
    "ridge",
    "search_lambda",
    "select_structure_pooled",
]
