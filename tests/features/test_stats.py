"""Signal statistics against closed forms and scipy."""

import numpy as np
import pytest
from scipy import stats

from toolwatch._errors import DataError
from toolwatch.features import STAT_NAMES, SignalStatsExtractor, signal_statistics


def test_square_wave_closed_forms():
    x = np.tile([1.0, -1.0], 500) * 2.0
    v = dict(zip(STAT_NAMES, signal_statistics(x), strict=True))
    assert v["mean"] == pytest.approx(0.0)
    assert v["variance"] == pytest.approx(4.0)
    assert v["skewness"] == pytest.approx(0.0, abs=1e-12)
    assert v["kurtosis"] == pytest.approx(1.0)
    assert v["entropy"] == pytest.approx(np.log(1000))
    assert v["range"] == pytest.approx(4.0)
    assert v["crest_factor"] == pytest.approx(1.0)


def test_gaussian_against_scipy():
    x = np.random.default_rng(3).standard_normal(200_000) + 0.5
    v = dict(zip(STAT_NAMES, signal_statistics(x), strict=True))
    assert v["kurtosis"] == pytest.approx(stats.kurtosis(x, fisher=False))
    assert v["kurtosis"] == pytest.approx(3.0, abs=0.05)
    assert v["median"] == pytest.approx(np.median(x))
    assert v["entropy"] < np.log(x.size)


def test_extractor_picks_channel_and_rejects_dead_channel():
    rng = np.random.default_rng(0)
    u, y = rng.standard_normal(100), 3 * rng.standard_normal(100)
    ex = SignalStatsExtractor()
    assert ex.names == list(STAT_NAMES)
    np.testing.assert_array_equal(ex.extract(u, y, 1.0), signal_statistics(y))
    np.testing.assert_array_equal(SignalStatsExtractor("input").extract(u, y, 1.0),
                                  signal_statistics(u))
    with pytest.raises(DataError, match="output is constant"):
        ex.extract(u, np.zeros(100), 1.0)


@pytest.mark.filterwarnings("ignore:Precision loss occurred")  # SciPy, constant signal
def test_skewness_and_kurtosis_equal_scipy_bit_for_bit():
    """The moments are computed without scipy.stats but must be SciPy's values exactly:
    Gaussian, heavy-tailed, quantised and offset signals of many lengths and scales, and
    the constant signal (NaN in both)."""
    from toolwatch.features._stats import _skew_kurtosis

    rng = np.random.default_rng(7)
    signals = []
    for i in range(120):
        n = int(rng.integers(3, 60_000))
        x = rng.standard_normal(n) * 10 ** rng.uniform(-6, 6) + rng.uniform(-2, 2)
        if i % 3 == 0:
            x = rng.standard_t(3, n) + 1e3
        if i % 5 == 0:
            x = np.round(x * 100) / 100
        signals.append(x)
    signals += [np.full(100, 3.3), np.zeros(50), np.array([1.0, -2.0, 4.0])]
    for x in signals:
        got = np.array(_skew_kurtosis(x))
        want = np.array([stats.skew(x), stats.kurtosis(x, fisher=False)])
        np.testing.assert_array_equal(got, want)


@pytest.mark.filterwarnings("ignore:Precision loss occurred")
def test_statistics_equal_their_direct_formulas_bit_for_bit():
    """signal_statistics takes shortcuts (one max/min pass, no mask copy without zeros,
    moments without SciPy); each value must equal the direct formula exactly."""
    rng = np.random.default_rng(21)
    for i in range(60):
        n = int(rng.integers(2, 20_000))
        x = rng.standard_normal(n) * 10 ** rng.uniform(-4, 4) + rng.uniform(-3, 3)
        if i % 3 == 0:
            x[rng.integers(0, n, size=max(1, n // 7))] = 0.0
        if i % 5 == 0:
            x = -np.abs(x)
        energy = x * x
        p = energy[energy > 0] / energy.sum()
        want = np.array([x.mean(), x.var(), stats.skew(x), stats.kurtosis(x, fisher=False),
                         -np.sum(p * np.log(p)), np.median(x), np.ptp(x),
                         np.max(np.abs(x)) / np.sqrt(energy.sum() / x.size)])
        np.testing.assert_array_equal(signal_statistics(x), want)
