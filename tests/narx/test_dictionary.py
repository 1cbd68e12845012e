"""Candidate dictionary: counts, names, columns against Term.values, size and lag checks."""

import math

import numpy as np
import pytest

from toolwatch._errors import DataError, ModelError
from toolwatch.narx import (
    Term,
    build_dictionary,
    candidate_terms,
    dictionary_columns,
    dictionary_gram,
    frols,
    lagged_gram,
    n_candidates,
)


@pytest.mark.parametrize(("ny", "nu", "degree"), [(1, 1, 1), (2, 3, 2), (4, 4, 3), (3, 1, 4)])
def test_candidate_count_is_the_number_of_monomials(ny, nu, degree):
    terms = candidate_terms(ny, nu, degree)
    assert len(terms) == math.comb(ny + nu + degree, degree) - 1 == n_candidates(ny, nu, degree)
    assert len(set(terms)) == len(terms)
    assert all(1 <= t.degree <= degree for t in terms)
    with_constant = candidate_terms(ny, nu, degree, constant=True)
    assert with_constant[0] == Term() and with_constant[1:] == terms


def test_term_names_are_readable():
    names = [t.name for t in candidate_terms(1, 1, 2)]
    assert names == ["y(t-1)", "u(t-1)", "y(t-1)^2", "y(t-1) u(t-1)", "u(t-1)^2"]
    assert "y(t-1)^2 u(t-2)" in {t.name for t in candidate_terms(2, 2, 3)}


def test_columns_equal_each_term_evaluated_directly():
    rng = np.random.default_rng(3)
    u, y = rng.standard_normal(200), rng.standard_normal(200)
    D, target, terms = build_dictionary(u, y, 3, 2, 3, constant=True)
    assert D.shape == (197, len(terms)) and D.flags.f_contiguous
    np.testing.assert_array_equal(target, y[3:])
    for k, term in enumerate(terms):  # Term.values is a separate, zero-padded route
        np.testing.assert_allclose(D[:, k], term.values(u, y)[3:], rtol=1e-14, atol=0)


def test_absurd_dictionary_says_how_big_it_would_be():
    u = np.random.default_rng(0).standard_normal(10_000)
    with pytest.raises(ModelError, match=r"would have 135,750 candidate terms x 9,980 "
                                         r"samples = 10\.1 GiB"):
        build_dictionary(u, u[::-1].copy(), 20, 20, 4)


@pytest.mark.parametrize(("ny", "nu", "degree", "match"),
                         [(0, 2, 2, "ny must be >= 1"), (2, 0, 2, "nu must be >= 1"),
                          (2, 2, 0, "degree must be >= 1"), (2.5, 2, 2, "whole number")])
def test_zero_or_non_integer_orders_are_refused(ny, nu, degree, match):
    with pytest.raises(ModelError, match=match):
        build_dictionary(np.ones(10), np.arange(10.0), ny, nu, degree)


def test_too_few_samples_for_the_lags():
    with pytest.raises(DataError, match="the lags need more than 8"):
        build_dictionary(np.arange(8.0), np.arange(8.0), 8, 2, 2)


@pytest.mark.parametrize("ny, nu, degree, constant", [
    (4, 4, 3, False), (2, 3, 2, True), (8, 8, 3, False), (1, 1, 3, False), (3, 1, 2, False),
    (1, 4, 3, True)])
def test_dictionary_gram_equals_the_direct_product(ny, nu, degree, constant):
    """The shift-structured DᵀD against the plain matrix product."""
    rng = np.random.default_rng(ny * 10 + nu)
    n = 700
    u = rng.standard_normal(n)
    y = 0.1 * np.cumsum(rng.standard_normal(n)) + 0.5
    D, _, _ = build_dictionary(u, y, ny, nu, degree, constant=constant)
    gram = dictionary_gram(D, u, y, ny, nu, degree, constant=constant)
    direct = D.T @ D
    np.testing.assert_allclose(gram, direct, rtol=0, atol=1e-12 * np.abs(direct).max())


def test_frols_with_a_given_gram_selects_the_same():
    rng = np.random.default_rng(3)
    u = rng.standard_normal(900)
    y = np.convolve(u, [0.0, 0.8, -0.3], "same") + 0.1 * u ** 2
    D, target, _ = build_dictionary(u, y, 3, 3, 3)
    plain = frols(D, target, max_terms=8)
    given = frols(D, target, max_terms=8, gram=dictionary_gram(D, u, y, 3, 3, 3))
    np.testing.assert_array_equal(plain.indices, given.indices)
    np.testing.assert_allclose(plain.err, given.err, rtol=1e-10)
    with pytest.raises(DataError, match=r"gram must be DᵀD of shape \(83, 83\)"):
        frols(D, target, gram=np.eye(3))


def _signals(kind, n, rng):
    u = rng.standard_normal(n)
    y = 0.1 * np.cumsum(rng.standard_normal(n)) + 0.5
    if kind == "oversampled":  # neighbouring lags nearly equal: a badly conditioned D
        u = np.convolve(u, np.ones(40) / 40, "same")
        y = np.convolve(y, np.ones(40) / 40, "same")
    elif kind == "from_rest":  # the first rows of D are all zero
        u[:200] = 0.0
        y[:200] = 0.0
    elif kind == "scaled":  # very different channel scales
        u, y = 1e4 * u, 1e-3 * y
    return u, y


@pytest.mark.parametrize("kind", ["plain", "oversampled", "from_rest", "scaled"])
@pytest.mark.parametrize("ny, nu, degree, constant", [
    (4, 4, 3, True), (4, 4, 3, False), (2, 3, 2, True), (1, 1, 1, False), (3, 1, 4, False),
    (1, 5, 3, True), (6, 2, 2, False)])
def test_lagged_gram_equals_the_dictionary_product(kind, ny, nu, degree, constant):
    """DᵀD and Dᵀy from product sums against the BLAS products of the formed dictionary:
    equal up to rounding, entry by entry, relative to the columns' norms."""
    rng = np.random.default_rng(100 * ny + 10 * nu + degree)
    u, y = _signals(kind, 900, rng)
    D, target, _ = build_dictionary(u, y, ny, nu, degree, constant=constant)
    gram, dty = lagged_gram(u, y, ny, nu, degree, constant=constant)
    direct = D.T @ D
    norms = np.sqrt(np.diag(direct))
    assert gram.shape == direct.shape and dty.shape == (D.shape[1],)
    np.testing.assert_array_less(np.abs(gram - direct), 1e-13 * np.outer(norms, norms) + 1e-300)
    np.testing.assert_array_less(np.abs(dty - D.T @ target),
                                 1e-13 * norms * np.linalg.norm(target) + 1e-300)
    np.testing.assert_array_equal(gram, gram.T)


def test_lagged_gram_counts_each_row_once():
    """Integer signals: every sum is exact in floating point, so the entries are equal."""
    rng = np.random.default_rng(5)
    u = rng.integers(-3, 4, 400).astype(float)
    y = rng.integers(-3, 4, 400).astype(float)
    D, target, _ = build_dictionary(u, y, 3, 2, 3, constant=True)
    gram, dty = lagged_gram(u, y, 3, 2, 3, constant=True)
    np.testing.assert_array_equal(gram, D.T @ D)
    np.testing.assert_array_equal(dty, D.T @ target)
    assert gram[0, 0] == len(target)  # the constant column: n - max(ny, nu) ones


def test_dictionary_columns_are_the_dictionary_columns_bit_for_bit():
    rng = np.random.default_rng(6)
    u, y = rng.standard_normal(300), rng.standard_normal(300)
    D, _, _ = build_dictionary(u, y, 3, 4, 3, constant=True)
    cols = np.array([0, 5, 119, 7, D.shape[1] - 1, 5])
    W = dictionary_columns(u, y, 3, 4, 3, cols, constant=True)
    assert W.flags.f_contiguous
    np.testing.assert_array_equal(W, D[:, cols])
    assert dictionary_columns(u, y, 3, 4, 3, [], constant=True).shape == (len(D), 0)
    with pytest.raises(ModelError, match=r"column indices must be in 0\.\.119"):
        dictionary_columns(u, y, 3, 4, 3, [120], constant=True)


def test_lagged_gram_refuses_orders_it_cannot_plan():
    u = np.random.default_rng(0).standard_normal(500)
    with pytest.raises(ModelError, match=r"cannot plan the 90,858,768 product sums of 60 "
                       r"lagged signals at degree 3 .* use build_dictionary"):
        lagged_gram(u, u, 30, 30, 3)
    with pytest.raises(DataError, match="the lags need more than 8"):
        lagged_gram(np.arange(8.0), np.arange(8.0), 8, 2, 2)
    with pytest.raises(DataError, match="u has 8 samples but y has 9"):
        lagged_gram(np.arange(8.0), np.arange(9.0), 2, 2, 2)


@pytest.mark.parametrize("n_rows", [1, 397, 511, 512, 513, 1024, 1025, 1536])
@pytest.mark.parametrize("ny, nu, degree, constant", [(2, 3, 2, True), (3, 1, 4, False)])
def test_lagged_gram_at_the_edges_of_its_row_blocks(n_rows, ny, nu, degree, constant):
    """Rows are summed in blocks of 512: counts just below, at and above a block edge.
    Small integer signals keep every sum exact, so the entries must be equal."""
    rng = np.random.default_rng(n_rows)
    lag = max(ny, nu)
    u = rng.integers(-2, 3, n_rows + lag).astype(float)
    y = rng.integers(-2, 3, n_rows + lag).astype(float)
    D, target, _ = build_dictionary(u, y, ny, nu, degree, constant=constant)
    assert len(target) == n_rows
    gram, dty = lagged_gram(u, y, ny, nu, degree, constant=constant)
    np.testing.assert_array_equal(gram, D.T @ D)
    np.testing.assert_array_equal(dty, D.T @ target)


@pytest.mark.parametrize("ny, nu, degree, constant", [(3, 4, 3, True), (2, 1, 4, False)])
def test_every_dictionary_column_in_reverse_order_bit_for_bit(ny, nu, degree, constant):
    rng = np.random.default_rng(7)
    u, y = rng.standard_normal(250), rng.standard_normal(250)
    D, _, _ = build_dictionary(u, y, ny, nu, degree, constant=constant)
    cols = np.arange(D.shape[1])[::-1]
    np.testing.assert_array_equal(
        dictionary_columns(u, y, ny, nu, degree, cols, constant=constant), D[:, cols])


def test_dictionary_columns_refuses_bad_indices():
    u = np.random.default_rng(8).standard_normal(100)
    with pytest.raises(ModelError, match=r"column indices must be in 0\.\.119, got -1\.\.3"):
        dictionary_columns(u, u, 3, 4, 3, [-1, 0, 3], constant=True)
    with pytest.raises(ModelError, match="column indices must be integers, got an array of "
                       "float64"):
        dictionary_columns(u, u, 3, 4, 3, [1.5, 2.0], constant=True)
    with pytest.raises(ModelError, match="column indices must be integers, got an array of "
                       "bool"):
        dictionary_columns(u, u, 3, 4, 3, np.ones(119, dtype=bool))


@pytest.mark.parametrize("ny, nu, degree", [(20, 20, 1), (15, 15, 2), (1, 30, 2)])
def test_lagged_gram_with_many_lagged_signals(ny, nu, degree):
    """Many signals at a low degree: thousands of sums whose positions in the walk are
    computed from their factors; every entry exact for small integer signals."""
    rng = np.random.default_rng(9)
    u = rng.integers(-3, 4, 300).astype(float)
    y = rng.integers(-3, 4, 300).astype(float)
    D, target, _ = build_dictionary(u, y, ny, nu, degree, constant=True)
    gram, dty = lagged_gram(u, y, ny, nu, degree, constant=True)
    np.testing.assert_array_equal(gram, D.T @ D)
    np.testing.assert_array_equal(dty, D.T @ target)


@pytest.mark.parametrize("tiny_input", [True, False])
def test_lagged_gram_scales_so_no_partial_product_overflows(tiny_input):
    """Channels 1e±150 apart: some monomials overflow in D and in DᵀD, but an entry that
    is finite there (u·y times y², say) must be finite and equal here, although the
    partial product y³ of its row terms is not representable."""
    rng = np.random.default_rng(10)
    small, large = 1e-150 * rng.standard_normal(300), 1e150 * rng.standard_normal(300)
    u, y = (small, large) if tiny_input else (large, small)
    with np.errstate(over="ignore", invalid="ignore"):
        D, target, _ = build_dictionary(u, y, 1, 1, 2)
        direct, direct_y = D.T @ D, D.T @ target
    gram, dty = lagged_gram(u, y, 1, 1, 2)
    finite = np.isfinite(direct)
    assert 0 < finite.sum() < finite.size
    np.testing.assert_array_equal(np.isfinite(gram), finite)
    np.testing.assert_allclose(gram[finite], direct[finite], rtol=1e-13, atol=0)
    finite_y = np.isfinite(direct_y)
    np.testing.assert_allclose(dty[finite_y], direct_y[finite_y], rtol=1e-13, atol=0)


def test_lagged_gram_scales_by_magnitude_not_by_the_largest_value():
    """A channel that is negative apart from a few tiny positive samples: its largest value
    is 1e-300 but its largest magnitude is about 3, and the power of two must follow the
    magnitude (scaling by 2^996 would overflow every product)."""
    rng = np.random.default_rng(22)
    u = -np.abs(rng.standard_normal(400))
    u[::50] = 1e-300
    y = rng.standard_normal(400)
    D, target, _ = build_dictionary(u, y, 2, 2, 2, constant=True)
    gram, dty = lagged_gram(u, y, 2, 2, 2, constant=True)
    direct = D.T @ D
    norms = np.sqrt(np.diag(direct))
    assert np.isfinite(gram).all() and np.isfinite(dty).all()
    np.testing.assert_array_less(np.abs(gram - direct), 1e-13 * np.outer(norms, norms))
    np.testing.assert_array_less(np.abs(dty - D.T @ target),
                                 1e-13 * norms * np.linalg.norm(target))


def test_lagged_gram_scales_the_target_so_dty_does_not_overflow():
    """y near the top of the float range, u small and positive: u(t-1)·y(t) summed over the
    rows is finite (about 1e305), but the same sum with y unscaled and u scaled to [0.5, 1)
    is above the largest double; the entry must be finite and equal to Dᵀy's."""
    rng = np.random.default_rng(23)
    u = 1e-3 * (1.0 + rng.random(300))
    y = 1.5e306 * (1.0 + rng.random(300))
    with np.errstate(over="ignore", invalid="ignore"):
        D, target, terms = build_dictionary(u, y, 1, 1, 2)
        direct_y = D.T @ target
    _, dty = lagged_gram(u, y, 1, 1, 2)
    only_u = np.array([not t.y_lags for t in terms])  # u(t-1), u(t-1)^2
    assert np.isfinite(direct_y[only_u]).all()
    np.testing.assert_allclose(dty[only_u], direct_y[only_u], rtol=1e-13, atol=0)


def test_lagged_gram_refuses_a_gram_matrix_too_big_to_hold():
    """Plannable product sums (316,251 for 4 signals at degree 25) but 23,750 candidates:
    the Gram matrix and its int32 plan would need 6.3 GiB."""
    u = np.random.default_rng(24).standard_normal(200)
    with pytest.raises(ModelError, match=r"the Gram matrix of 23,750 candidates and its plan "
                                         r"need 6\.3 GiB, more than 2\.0 GiB"):
        lagged_gram(u, u[::-1].copy(), 2, 2, 25)


def test_dictionary_exactly_at_max_bytes_is_allowed():
    """``max_bytes`` is the largest size allowed: 98 rows x 14 columns x 8 bytes fits in
    10,976 bytes and not in one byte less."""
    rng = np.random.default_rng(25)
    u, y = rng.standard_normal(100), rng.standard_normal(100)
    D, _, _ = build_dictionary(u, y, 2, 2, 2, max_bytes=98 * 14 * 8)
    assert D.nbytes == 98 * 14 * 8
    with pytest.raises(ModelError, match=r"14 candidate terms x 98 samples = 10\.7 KiB, more "
                                         r"than the 10\.7 KiB allowed"):
        build_dictionary(u, y, 2, 2, 2, max_bytes=98 * 14 * 8 - 1)


def test_power_of_two_scaling_equals_ldexp_down_to_subnormals():
    """The product-sum route scales its signals by powers of two with a multiply; it must
    give exactly ``np.ldexp``'s values, subnormal results included, and fall back to
    ``ldexp`` where the factor itself is not representable."""
    from toolwatch.narx._dictionary import _scale_by_powers_of_two

    rng = np.random.default_rng(3)
    magnitudes = np.array([1e-300, 1e300, 1.0, 1e-5, 1e-290, 1e10, 1e-310, 1e-320])
    exponents = np.array([-3, -996, 0, -1022, 40, -1060, 1024, 1030])
    rows = rng.standard_normal((8, 500)) * magnitudes[:, None]
    got = rows.copy()
    _scale_by_powers_of_two(got, exponents)
    np.testing.assert_array_equal(got, np.ldexp(rows, exponents[:, None]))
    one = rows[3].copy()
    _scale_by_powers_of_two(one, np.array(-1070))
    np.testing.assert_array_equal(one, np.ldexp(rows[3], -1070))
