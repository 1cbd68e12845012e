"""NofrfExtractor: segment -> identified model -> |G_n| on the paper's bands."""

import pickle
import warnings

import numpy as np
import pytest

from toolwatch._errors import DataError
from toolwatch.features import FeatureExtractor, NofrfExtractor, from_config
from toolwatch.narx import NarxModel, Term
from toolwatch.nofrf import Excitation, NofrfConvergenceWarning, nofrf
from toolwatch.preprocess import Preprocessor

FS = 2560.0


def _true_model() -> NarxModel:
    theta = 2 * np.pi * 172.41 / FS
    terms = [Term((1,)), Term((2,)), Term((), (1,)), Term((1, 1)), Term((1,), (1,)),
             Term((), (1, 2))]
    coef = [2 * 0.9 * np.cos(theta), -0.81, 0.5, 0.1, -0.2, 0.15]
    return NarxModel(terms, coef, fs=FS)


def test_defaults_are_the_papers_setting():
    ex = NofrfExtractor()
    assert isinstance(ex, FeatureExtractor) and ex.kind == "nofrf"
    names = ex.names
    assert len(names) == 243
    assert names[0] == "G1@167Hz" and names[40] == "G1@177Hz" and names[41] == "G2@334Hz"
    assert names[121] == "G2@354Hz" and names[122] == "G3@501Hz" and names[-1] == "G3@531Hz"
    assert ex.preprocess.target_fs == 2560.0
    assert names == ex.plan(2560.0).labels == ex.plan(3200.0).labels


def test_features_of_a_recovered_model_equal_the_true_models_nofrfs():
    """Noise-free data of a known model: identification recovers it, so do the features."""
    model = _true_model()
    u = 0.1 * np.random.default_rng(0).standard_normal(int(FS))
    y = model.simulate(u)
    ex = NofrfExtractor(preprocess=Preprocessor(detrend=None),
                        identify={"ny": 2, "nu": 2, "degree": 2, "max_terms": 6, "lam": 0.0,
                                  "validation": 0.0},
                        amplitude=1e-4)
    fitted = ex.identify_segment(u, y, FS)
    assert set(fitted.terms) == set(model.terms)
    x = ex.extract(u, y, FS)
    expected = nofrf(model, Excitation.paper(FS).scaled(1e-4 * 2 * np.pi / 3)).features()[0]
    np.testing.assert_allclose(x, expected, rtol=1e-6)


def test_nofrfs_do_not_depend_on_the_excitation_amplitude():
    """y_n is homogeneous of degree n in u*, like (u*)^n: G_n is amplitude-free (Eq. 10)."""
    model = _true_model()
    small = NofrfExtractor(amplitude=1e-4).extract_model(model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        paper = NofrfExtractor().extract_model(model)
    np.testing.assert_allclose(paper, small, rtol=1e-9)


def test_default_extractor_on_a_51k2_segment():
    fs = 51200.0
    rng = np.random.default_rng(1)
    t = np.arange(int(fs)) / fs
    u = np.sin(2 * np.pi * 172.41 * t) + 0.2 * rng.standard_normal(t.size)
    y = 0.6 * np.roll(u, 20) + 0.1 * np.roll(u, 20) ** 2 + 0.01 * rng.standard_normal(t.size)
    ex = NofrfExtractor()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        x = ex.extract(u, y, fs)
    assert x.shape == (243,) and np.all(np.isfinite(x)) and np.all(x >= 0)


# resolution 0.5 Hz = 1/T leaves no zero padding: the truncation warning is right there
@pytest.mark.filterwarnings("ignore::toolwatch.nofrf.NofrfTruncationWarning")
def test_config_round_trip_and_pickle():
    ex = NofrfExtractor(preprocess={"detrend": "constant", "target_fs": 3200.0},
                        identify={"max_terms": 10}, band=(100.0, 110.0), orders=2,
                        resolution=0.5, amplitude=1e-4)
    config = ex.to_config()
    again = from_config(config)
    assert isinstance(again, NofrfExtractor) and again.to_config() == config
    assert again.names == ex.names and len(ex.names) == 21 + 41
    ex.extract_model(NarxModel(_true_model().terms, _true_model().coef, fs=3200.0))
    clone = pickle.loads(pickle.dumps(ex))
    assert clone.to_config() == config and clone._plans == {}
    model = NarxModel(_true_model().terms, _true_model().coef, fs=3200.0)
    np.testing.assert_array_equal(clone.extract_model(model), ex.extract_model(model))


def test_from_config_builds_every_kind_and_explains_bad_configs():
    assert from_config({"kind": "signal_stats"}).kind == "signal_stats"
    with pytest.raises(DataError, match=r"unknown feature extractor kind 'wavelet'; known: "):
        from_config({"kind": "wavelet"})
    with pytest.raises(DataError, match="a dict with a 'kind' key"):
        from_config({"orders": 3})
    with pytest.raises(DataError, match=r"unknown NOFRF extractor option 'order'; did you "
                                        r"mean 'orders'\?"):
        from_config({"kind": "nofrf", "order": 3})
    with pytest.raises(DataError, match="do not set 'fs' in identify"):
        NofrfExtractor(identify={"fs": 100.0})
    with pytest.raises(DataError, match="band must be"):
        NofrfExtractor(band=(177.0, 167.0))


def test_model_rate_too_low_for_the_third_order_band_is_explained():
    ex = NofrfExtractor(preprocess=Preprocessor(detrend=None, target_fs=1000.0))
    with pytest.raises(DataError, match="order-3 harmonic band"):
        ex.extract_model(NarxModel(_true_model().terms, _true_model().coef, fs=1000.0))


def _h1_magnitude(model: NarxModel, freqs: np.ndarray) -> np.ndarray:
    """|B(e^{-jw}) / A(e^{-jw})| from the linear coefficients (no GALEs)."""
    z = np.exp(-1j * 2 * np.pi * freqs / model.fs)
    b, a = model.input_coefficients(), model.ar_coefficients()
    num = sum(c * z ** (k + 1) for k, c in enumerate(b))
    return np.abs(num / (1 - sum(c * z ** (k + 1) for k, c in enumerate(a))))


def test_a_linear_model_has_zero_higher_order_features():
    theta = 2 * np.pi * 172.41 / FS
    model = NarxModel([Term((1,)), Term((2,)), Term((), (1,))],
                      [2 * 0.9 * np.cos(theta), -0.81, 0.5], fs=FS)
    x = NofrfExtractor().extract_model(model)
    assert x.shape == (243,) and not np.any(x[41:])
    np.testing.assert_allclose(x[:41], _h1_magnitude(model, np.arange(167, 177.125, 0.25)),
                               rtol=1e-10)


def test_a_48k_segment_is_resampled_by_a_non_integer_factor():
    """48 kHz -> 2560 Hz is 4/75 (resample_poly); G_1 is still H_1 of the identified model."""
    fs = 48000.0
    rng = np.random.default_rng(1)
    t = np.arange(int(fs)) / fs
    u = np.sin(2 * np.pi * 172.41 * t) + 0.2 * rng.standard_normal(t.size)
    y = 0.6 * np.roll(u, 20) + 0.1 * np.roll(u, 20) ** 2 + 0.01 * rng.standard_normal(t.size)
    ex = NofrfExtractor()
    model = ex.identify_segment(u, y, fs)
    assert model.fs == 2560.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        x = ex.extract_model(model)
    np.testing.assert_allclose(x[:41], _h1_magnitude(model, np.arange(167, 177.125, 0.25)),
                               rtol=1e-9)
