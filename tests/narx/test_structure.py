"""Fixed model structures: pooled FROLS against FROLS on the stacked dictionary built by
hand, coefficient refits against numpy least squares / ridge on hand-built regressors."""

import json

import numpy as np
import pytest

from toolwatch._errors import DataError, ToolwatchError
from toolwatch.narx import (
    ModelStructure,
    Term,
    build_dictionary,
    candidate_terms,
    fit_structure,
    frols,
    select_structure_pooled,
)


def _system(n, seed, gain=1.0):
    """y(t) = 0.5 y(t-1) - 0.2 y(t-2) + 0.8 u(t-1) + 0.3 u(t-1)u(t-2) - 0.1 y(t-1)^2 u(t-1)."""
    rng = np.random.default_rng(seed)
    u = gain * rng.standard_normal(n)
    e = 0.01 * rng.standard_normal(n)
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = (0.5 * y[t - 1] - 0.2 * y[t - 2] + 0.8 * u[t - 1] + 0.3 * u[t - 1] * u[t - 2]
                - 0.1 * y[t - 1] ** 2 * u[t - 1] + e[t])
    return u, y


TRUE = {Term((1,), ()), Term((2,), ()), Term((), (1,)), Term((), (1, 2)), Term((1, 1), (1,))}


def _column(term, u, y, lag):
    """Regressor of one term over t = lag..n-1, by explicit slicing (not the dictionary)."""
    n = len(y)
    col = np.ones(n - lag)
    for l in term.y_lags:
        col = col * y[lag - l:n - l]
    for l in term.u_lags:
        col = col * u[lag - l:n - l]
    return col


def test_pooled_selection_equals_frols_on_the_stacked_dictionary():
    segs = [_system(n, seed, gain) for n, seed, gain in ((400, 1, 1.0), (300, 2, 0.7),
                                                          (500, 3, 1.3))]
    got = select_structure_pooled(segs, fs=100.0, ny=2, nu=2, degree=3, max_terms=7,
                                  validation=0.25)
    blocks, targets = [], []
    for u, y in segs:
        n_est = len(y) - int(round(0.25 * len(y)))
        D, target, _ = build_dictionary(u[:n_est], y[:n_est], 2, 2, 3)
        blocks.append(D)
        targets.append(target)
    ref = frols(np.vstack(blocks), np.concatenate(targets), max_terms=7)
    cands = candidate_terms(2, 2, 3)
    assert list(got.terms) == [cands[i] for i in ref.indices]
    np.testing.assert_allclose(got.err, ref.err, rtol=1e-9, atol=1e-14)
    assert got.n_segments == 3 and got.n_samples == sum(len(t) for t in targets)
    assert TRUE <= set(got.terms)  # the five true terms are found on the pooled data


def test_pooled_selection_differs_from_selection_on_one_segment_in_general():
    # pooling is not a no-op: the sum of Gram matrices weighs each segment by its energy
    segs = [_system(300, s) for s in range(4)]
    pooled = select_structure_pooled(segs, fs=1.0, ny=2, nu=2, degree=3, max_terms=12)
    alone = [select_structure_pooled([s], fs=1.0, ny=2, nu=2, degree=3, max_terms=12)
             for s in segs]
    assert any(a.terms != pooled.terms for a in alone)


def test_fixed_fit_least_squares_equals_numpy_lstsq_on_hand_built_columns():
    u, y = _system(600, 7)
    structure = ModelStructure(terms=(Term((1,), ()), Term((), (1,)), Term((), (1, 2)),
                                      Term((2,), ())), fs=50.0, ny=2, nu=2, degree=3)
    model = fit_structure(u, y, structure, lam=0.0, validation=0.2)
    n_est = 600 - 120
    W = np.column_stack([_column(t, u[:n_est], y[:n_est], 2) for t in structure.terms])
    coef, *_ = np.linalg.lstsq(W, y[2:n_est], rcond=None)
    np.testing.assert_allclose(model.coef, coef, rtol=1e-10)
    assert model.terms == list(structure.terms) and model.fs == 50.0
    # ERR per term in the structure's order: squared QR projections over yᵀy
    q, _ = np.linalg.qr(W)
    np.testing.assert_allclose(model.err, (q.T @ y[2:n_est]) ** 2 / np.sum(y[2:n_est] ** 2),
                               rtol=1e-9)


@pytest.mark.parametrize("lam", [1e-3, 2.5])
def test_fixed_fit_ridge_equals_the_normal_equations(lam):
    u, y = _system(500, 11)
    structure = ModelStructure(terms=tuple(sorted(TRUE)), fs=1.0, ny=2, nu=2, degree=3)
    model = fit_structure(u, y, structure, lam=lam, validation=0.2)
    n_est = 400
    W = np.column_stack([_column(t, u[:n_est], y[:n_est], 2) for t in structure.terms])
    ref = np.linalg.solve(W.T @ W + lam * np.eye(W.shape[1]), W.T @ y[2:n_est])
    np.testing.assert_allclose(model.coef, ref, rtol=1e-9)


def test_fixed_fit_lambda_search_gives_the_ridge_solution_at_its_lambda():
    u, y = _system(800, 5)
    structure = ModelStructure(terms=tuple(sorted(TRUE)), fs=1.0, ny=2, nu=2, degree=3)
    model = fit_structure(u, y, structure)
    assert model.extra["structure"] == "fixed" and "lambda_search" in model.extra
    n_est = 640
    W = np.column_stack([_column(t, u[:n_est], y[:n_est], 2) for t in structure.terms])
    ref = np.linalg.solve(W.T @ W + model.lam * np.eye(W.shape[1]), W.T @ y[2:n_est])
    np.testing.assert_allclose(model.coef, ref, rtol=1e-7, atol=1e-12)
    truth = {Term((1,), ()): 0.5, Term((2,), ()): -0.2, Term((), (1,)): 0.8,
             Term((), (1, 2)): 0.3, Term((1, 1), (1,)): -0.1}
    np.testing.assert_allclose(model.coef, [truth[t] for t in model.terms], atol=0.01)


def test_structure_round_trips_through_json(tmp_path):
    segs = [_system(300, s) for s in range(2)]
    s = select_structure_pooled(segs, fs=2560.0, ny=2, nu=2, degree=3, max_terms=6,
                                info={"tool": "T1"})
    path = tmp_path / "structure.json"
    s.to_json(path)
    back = ModelStructure.from_json(path)
    assert back == s and back.terms == s.terms and back.err == s.err
    assert back.info["tool"] == "T1" and back.info["method"] == "pooled FROLS"
    assert ModelStructure.from_dict(json.loads(s.to_json())) == s


def test_structure_that_does_not_match_is_one_line_error():
    s = ModelStructure(terms=(Term((1,), ()), Term((), (1,))), fs=2560.0, ny=2, nu=2,
                       degree=3)
    s.check(ny=2, nu=2, degree=3, fs=2560.0)
    with pytest.raises(DataError, match=r"does not match the extractor: ny 2 \(extractor: 4\)"
                                        r"; fs 2560 Hz \(extractor: 6400 Hz\)"):
        s.check(ny=4, nu=2, degree=3, fs=6400.0)
    with pytest.raises(DataError, match="not in the dictionary of lags 2/2, degree 3"):
        ModelStructure(terms=(Term((3,), ()),), fs=1.0, ny=2, nu=2, degree=3)
    with pytest.raises(DataError, match="not a model structure"):
        ModelStructure.from_dict({"format": "toolwatch.narx/1", "terms": []})
    with pytest.raises(DataError, match="malformed model structure"):
        ModelStructure.from_dict({"format": "toolwatch.structure/1", "fs": 1.0})
    with pytest.raises(ToolwatchError, match="no segments"):
        select_structure_pooled([], fs=1.0, ny=2, nu=2, degree=2)
