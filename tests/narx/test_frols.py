"""FROLS against a plain modified-Gram-Schmidt FROLS on the data matrix, and its properties."""

import numpy as np
import pytest
from _reference import mgs_frols
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from toolwatch._errors import DataError, ModelError
from toolwatch.narx import build_dictionary, frols, frols_signals, information_criterion
from toolwatch.narx._frols import _frols_signals, _qr_project, qr_project


def _narx_data(n, rng, oversample=False, leading_zeros=0):
    u = rng.standard_normal(n)
    if oversample:  # strongly collinear lags: input band-limited to 2% of Nyquist
        b, a = signal.butter(4, 0.02)
        u = signal.lfilter(b, a, u)
        u /= u.std()
    u[:leading_zeros] = 0.0
    e = 0.01 * rng.standard_normal(n)
    e[:leading_zeros] = 0.0
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = (0.5 * y[t - 1] - 0.2 * y[t - 2] + 0.8 * u[t - 1] + 0.1 * u[t - 2] * y[t - 1]
                - 0.05 * y[t - 1] ** 3 + e[t])
    return u, y


@pytest.mark.parametrize(("oversample", "leading_zeros"), [(False, 0), (True, 0), (False, 300),
                                                            (True, 300)])
def test_selection_and_err_equal_plain_mgs_frols(oversample, leading_zeros):
    u, y = _narx_data(3000, np.random.default_rng(7), oversample, leading_zeros)
    D, target, _ = build_dictionary(u, y, 3, 3, 3)
    if oversample:
        assert np.linalg.cond(D) > 1e8
    idx, err = mgs_frols(D, target, 15)
    fast = frols(D, target, max_terms=15)
    np.testing.assert_array_equal(fast.indices, idx)
    np.testing.assert_allclose(fast.err, err, rtol=0, atol=1e-9)
    for route in ("products", "dictionary"):  # from the signals, D formed or not
        sig, tgt = _frols_signals(u, y, 3, 3, 3, constant=False, max_terms=15, err_tol=None,
                                  criterion=None, collinear_tol=1e-10,
                                  max_bytes=2**31, route=route)
        np.testing.assert_array_equal(sig.indices, idx)
        np.testing.assert_allclose(sig.err, err, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(tgt, target)
    np.testing.assert_array_equal(frols_signals(u, y, 3, 3, 3, max_terms=15).indices, idx)


@pytest.mark.parametrize("kwargs", [{"criterion": "bic", "max_terms": 12},
                                    {"err_tol": 1e-3, "max_terms": 30},
                                    {"max_terms": None}])
def test_frols_signals_equals_frols_on_the_formed_dictionary(kwargs):
    """Same terms, ERRs, coefficients and criterion values with and without forming D."""
    u, y = _narx_data(1200, np.random.default_rng(15))
    D, target, _ = build_dictionary(u, y, 2, 2, 3, constant=True)
    ref = frols(D, target, **kwargs)
    got = frols_signals(u, y, 2, 2, 3, constant=True, **kwargs)
    np.testing.assert_array_equal(got.indices, ref.indices)
    np.testing.assert_allclose(got.err, ref.err, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(got.coef, ref.coef, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(got.criterion_values, ref.criterion_values, rtol=1e-10)
    assert got.n_samples == ref.n_samples == len(target)


def test_frols_signals_bad_input():
    rng = np.random.default_rng(16)
    u, y = rng.standard_normal(200), rng.standard_normal(200)
    with pytest.raises(DataError, match="u has 200 samples but y has 199"):
        frols_signals(u, y[:-1], 2, 2, 2)
    with pytest.raises(DataError, match="y has 1 NaN"):
        frols_signals(u, np.r_[y[:-1], np.nan], 2, 2, 2)
    with pytest.raises(DataError, match="the lags need more than 8"):
        frols_signals(u[:8], y[:8], 8, 2, 2)
    with pytest.raises(ModelError, match="ny must be >= 1"):
        frols_signals(u, y, 0, 2, 2)
    with pytest.raises(ModelError, match="unknown criterion"):
        frols_signals(u, y, 2, 2, 2, criterion="hqc")
    with pytest.raises(ModelError, match=r"FROLS on 10,625 candidates needs 2\.5 GiB"):
        frols_signals(u, y, 2, 2, 20)
    with pytest.raises(ModelError, match="would have 8,259,887 candidate terms"):
        frols_signals(np.sin(np.arange(20000.0)), np.cos(np.arange(20000.0)), 30, 30, 5)
    with pytest.raises(ModelError, match="route must be"):
        _frols_signals(u, y, 2, 2, 2, constant=False, max_terms=3, err_tol=None,
                       criterion=None, collinear_tol=1e-10, max_bytes=2**31, route="fast")


def test_leading_zeros_do_not_break_err():
    """Signals from rest: the first rows of D are all zero (SysIdentPy 0.9's Householder
    step divides by eps there); the true terms still come first with sane ERRs."""
    rng = np.random.default_rng(8)
    n, rest = 2000, 500
    u = rng.uniform(-1, 1, n)
    e = 0.01 * rng.standard_normal(n)
    u[:rest] = e[:rest] = 0.0
    y = np.zeros(n)
    for t in range(2, n):  # output nonlinearity y(t-2)^2
        y[t] = -0.605 * y[t - 1] - 0.163 * y[t - 2] ** 2 + 0.588 * u[t - 1] - 0.24 * u[t - 2] + e[t]
    D, target, terms = build_dictionary(u, y, 2, 2, 3)
    assert not D[:rest - 2].any()
    res = frols(D, target, max_terms=4)
    assert {terms[i].name for i in res.indices} == {"y(t-1)", "y(t-2)^2", "u(t-1)", "u(t-2)"}
    assert np.all((res.err >= 0) & (res.err <= 1)) and 0.99 < res.err.sum() <= 1 + 1e-12
    np.testing.assert_allclose(mgs_frols(D, target, 4)[1], res.err, rtol=0, atol=1e-9)


def test_coefficients_are_the_least_squares_solution():
    u, y = _narx_data(1500, np.random.default_rng(9))
    D, target, _ = build_dictionary(u, y, 2, 2, 2)
    res = frols(D, target, max_terms=6)
    expected = np.linalg.lstsq(D[:, res.indices], target, rcond=None)[0]
    np.testing.assert_allclose(res.coef, expected, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("criterion", ["aic", "bic", "fpe"])
def test_criterion_in_one_pass_equals_refitting_every_size(criterion):
    u, y = _narx_data(1500, np.random.default_rng(10))
    D, target, _ = build_dictionary(u, y, 2, 2, 3)
    res = frols(D, target, max_terms=12, criterion=criterion)
    full, _ = mgs_frols(D, target, 12)
    n = len(target)
    refit = []
    for k in range(1, 13):  # the slow route: least squares for each model size
        W = D[:, full[:k]]
        resid = target - W @ np.linalg.lstsq(W, target, rcond=None)[0]
        var = resid @ resid / n
        extra = {"aic": 2 * k, "bic": k * np.log(n), "fpe": n * np.log((n + k) / (n - k))}
        refit.append(n * np.log(var) + extra[criterion])
    np.testing.assert_allclose(res.criterion_values, refit, rtol=1e-9)
    assert len(res.indices) == int(np.argmin(refit)) + 1
    np.testing.assert_array_equal(res.indices, full[: len(res.indices)])


def test_err_tolerance_stops_at_the_first_size_reaching_it():
    u, y = _narx_data(1500, np.random.default_rng(11))
    D, target, _ = build_dictionary(u, y, 2, 2, 3)
    res = frols(D, target, max_terms=30, err_tol=1e-3)
    _, err = mgs_frols(D, target, 30)
    k = int(np.argmax(1 - np.cumsum(err) <= 1e-3)) + 1
    assert len(res.indices) == k and res.esr <= 1e-3


def test_exactly_collinear_candidate_is_never_selected():
    rng = np.random.default_rng(12)
    a, b = rng.standard_normal(500), rng.standard_normal(500)
    D = np.column_stack([a, b, a + b, 2 * a])
    res = frols(D, 3 * a + b + 0.01 * rng.standard_normal(500), max_terms=4)
    assert len(res.indices) == 2 and set(res.indices.tolist()) <= {0, 1, 2}


def test_bad_arguments():
    D = np.random.default_rng(0).standard_normal((50, 3))
    with pytest.raises(ModelError, match="unknown criterion 'hqc'"):
        frols(D, D[:, 0], criterion="hqc")
    with pytest.raises(ModelError, match="err_tol must be in"):
        frols(D, D[:, 0], err_tol=1.5)
    with pytest.raises(DataError, match="the output y is zero"):
        frols(D, np.zeros(50))
    with pytest.raises(DataError, match="D must be"):
        frols(D, np.ones(10))
    with pytest.raises(ModelError, match="unknown criterion"):
        information_criterion("xyz", 0.1, 10, 1, 1.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), su=st.floats(1e-3, 1e3), sy=st.floats(1e-3, 1e3))
def test_err_properties_and_scale_invariance(seed, su, sy):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(300)
    y = np.convolve(u, [0.0, 1.0, -0.4], "full")[:300] + 0.3 * u**2 + 0.2 * rng.standard_normal(300)
    D, target, _ = build_dictionary(u, y, 2, 2, 2)
    base = frols(D, target, max_terms=8)
    assert np.all((base.err >= 0) & (base.err <= 1))
    assert base.err.sum() <= 1 + 1e-12
    D2, target2, _ = build_dictionary(su * u, sy * y, 2, 2, 2)
    scaled = frols(D2, target2, max_terms=8)
    np.testing.assert_array_equal(scaled.indices, base.indices)
    np.testing.assert_allclose(scaled.err, base.err, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("cond", [1e2, 1e6, 1e10])
def test_qr_projection_matches_householder_qr(cond):
    rng = np.random.default_rng(13)
    q0, _ = np.linalg.qr(rng.standard_normal((2000, 12)))
    W = q0 @ np.diag(np.logspace(0, -np.log10(cond), 12)) @ np.linalg.qr(
        rng.standard_normal((12, 12)))[0]
    y = W @ rng.standard_normal(12) + 1e-3 * rng.standard_normal(2000)
    r, qty = qr_project(W, y)
    q_ref, r_ref = np.linalg.qr(W)
    signs = np.sign(np.diag(r)) * np.sign(np.diag(r_ref))
    np.testing.assert_allclose(signs[:, None] * r, r_ref, rtol=0, atol=1e-12 * np.abs(r_ref).max())
    np.testing.assert_allclose(signs * qty, q_ref.T @ y, rtol=1e-9, atol=1e-12)


def test_refit_falls_back_to_householder_when_the_second_cholesky_fails():
    # a wrong WᵀW (identity) passes the first Cholesky; Q1 = W then has a zero column, so
    # the second Cholesky fails and the refit must still be W's QR (Householder on Q1)
    rng = np.random.default_rng(21)
    W = np.asfortranarray(rng.standard_normal((500, 5)))
    W[:, 2] = 0.0
    y = rng.standard_normal(500)
    r, qty = _qr_project(W.copy(order="F"), y, np.eye(5), overwrite=True)
    q_ref, r_ref = np.linalg.qr(W)
    signs = np.where(np.diag(r) * np.diag(r_ref) < 0, -1.0, 1.0)
    np.testing.assert_allclose(signs[:, None] * r, r_ref, rtol=0, atol=1e-12 * np.abs(r_ref).max())
    keep = np.abs(np.diag(r_ref)) > 1e-12  # Qᵀy is fixed only on the nonzero pivots
    np.testing.assert_allclose((signs * qty)[keep], (q_ref.T @ y)[keep], rtol=1e-9, atol=1e-12)


def test_frols_signals_at_degree_one_and_unequal_lags():
    """Degree 1 takes the formed dictionary, ny != nu the product sums: both equal frols."""
    u, y = _narx_data(800, np.random.default_rng(17))
    for ny, nu, degree in ((6, 3, 1), (1, 4, 2), (5, 2, 3)):
        D, target, _ = build_dictionary(u, y, ny, nu, degree)
        ref = frols(D, target, max_terms=6)
        got = frols_signals(u, y, ny, nu, degree, max_terms=6)
        np.testing.assert_array_equal(got.indices, ref.indices)
        np.testing.assert_allclose(got.err, ref.err, rtol=1e-9, atol=1e-13)


def test_frols_signals_checks_its_options_before_any_work():
    rng = np.random.default_rng(18)
    u, y = rng.standard_normal(200), rng.standard_normal(200)
    with pytest.raises(ModelError, match="max_terms must be >= 1, got 0"):
        frols_signals(u, y, 2, 2, 2, max_terms=0)
    with pytest.raises(ModelError, match=r"err_tol must be in \[0, 1\), got 1.0"):
        frols_signals(u, y, 2, 2, 2, err_tol=1.0)
    with pytest.raises(ModelError, match="unknown criterion"):  # before sizing D (8.3M terms)
        frols_signals(np.sin(np.arange(20000.0)), np.cos(np.arange(20000.0)), 30, 30, 5,
                      criterion="hqc")
    upper = frols_signals(u, y, 2, 2, 2, criterion="BIC", max_terms=8)
    lower = frols_signals(u, y, 2, 2, 2, criterion="bic", max_terms=8)
    assert upper.criterion == lower.criterion == "bic"
    np.testing.assert_array_equal(upper.indices, lower.indices)


@pytest.mark.parametrize("ny, nu, degree, expected", [
    (6, 3, 1, "dictionary"), (2, 2, 2, "products"), (3, 3, 3, "products"),
    (15, 15, 2, "products"), (45, 45, 2, "dictionary")])
def test_frols_signals_takes_the_route_its_docstring_states(monkeypatch, ny, nu, degree,
                                                            expected):
    """Degree 1 and unplannable product sums form the dictionary; otherwise the sums."""
    import toolwatch.narx._frols as module

    calls = []
    for name in ("build_dictionary", "dictionary_gram", "lagged_gram"):
        real = getattr(module, name)
        monkeypatch.setattr(module, name,
                            lambda *a, _real=real, _name=name, **k: calls.append(_name)
                            or _real(*a, **k))
    u, y = _narx_data(110, np.random.default_rng(19))  # 65..108 rows: syrk below the shifts
    frols_signals(u, y, ny, nu, degree, max_terms=4)
    assert calls == (["build_dictionary"] if expected == "dictionary" else ["lagged_gram"])
    calls.clear()
    monkeypatch.setattr(module, "SHIFT_GRAM_MIN_FLOPS", 0.0)  # any D: DᵀD from its shifts
    frols_signals(u, y, ny, nu, degree, max_terms=4)
    assert calls == (["build_dictionary", "dictionary_gram"] if expected == "dictionary"
                     else ["lagged_gram"])


def test_frols_signals_refuses_a_huge_correlation_matrix_before_forming_the_dictionary(
        monkeypatch):
    """140 lagged signals at degree 2: the product sums are not plannable (17 million), so the
    dictionary route; its 10,010 candidates need 2.2 GiB of correlation matrix, refused
    before D (a small 30 x 10,010 here) is built."""
    import toolwatch.narx._frols as module

    monkeypatch.setattr(module, "build_dictionary",
                        lambda *a, **k: pytest.fail("D was formed before the Gram-size check"))
    rng = np.random.default_rng(26)
    u, y = rng.standard_normal(100), rng.standard_normal(100)
    with pytest.raises(ModelError, match=r"FROLS on 10,010 candidates needs 2\.2 GiB"):
        frols_signals(u, y, 70, 70, 2)


def test_err_tol_zero_is_accepted_and_stops_only_at_max_terms():
    """err_tol is in [0, 1): 0 is allowed (stop only on an exact fit), which noisy data never
    reaches, so the selection is the max_terms one of frols on the formed dictionary."""
    rng = np.random.default_rng(27)
    u = rng.standard_normal(600)
    y = np.convolve(u, [0.0, 0.8, -0.3], "same") + 0.1 * u**2 + 0.05 * rng.standard_normal(600)
    D, target, _ = build_dictionary(u, y, 2, 2, 2)
    ref = frols(D, target, max_terms=5)
    np.testing.assert_array_equal(frols(D, target, max_terms=5, err_tol=0.0).indices,
                                  ref.indices)
    got = frols_signals(u, y, 2, 2, 2, max_terms=5, err_tol=0.0)
    np.testing.assert_array_equal(got.indices, ref.indices)
    np.testing.assert_allclose(got.err, ref.err, rtol=1e-9, atol=1e-13)
