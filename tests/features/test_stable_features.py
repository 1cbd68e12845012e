"""Stable NOFRF features (issue 13, items 1-2): a fixed structure per life, the excitation
at the operating point, log features and declared channel units, each against an
independent route (analytic scaling law, hand-built regressors, Parseval on sines)."""

import json
import math
import warnings

import numpy as np
import pytest
from nptdms import ChannelObject, TdmsWriter

from toolwatch._errors import DataError
from toolwatch.extract import extract_features
from toolwatch.features import (
    INFO_COLUMNS,
    NofrfExtractor,
    band_level,
    channel_scale,
    from_config,
    read_features,
    select_structure,
)
from toolwatch.narx import ModelStructure, NarxModel, Term, select_structure_pooled
from toolwatch.nofrf import PAPER_AMPLITUDE, Excitation, NofrfConvergenceWarning, nofrf
from toolwatch.preprocess import Preprocessor

FS = 2560.0
TERMS = (Term((1,)), Term((2,)), Term((), (1,)), Term((), (2,)), Term((1, 1)),
         Term((1,), (1,)), Term((), (1, 2)), Term((), (1, 1, 1)), Term((1, 1, 1)))


def _true_model() -> NarxModel:
    theta = 2 * np.pi * 172.41 / FS
    coef = [2 * 0.9 * np.cos(theta), -0.81, 0.5, 0.2, 0.1, -0.2, 0.15, 0.05, -0.02]
    return NarxModel(list(TERMS), coef, fs=FS)


def _segment(seed, level=0.3, noise=1e-3):
    rng = np.random.default_rng(seed)
    u = level * rng.standard_normal(int(FS))
    y = _true_model().simulate(u) + noise * rng.standard_normal(u.size)
    return u, y


def _extractor(**kw):
    options = {"preprocess": Preprocessor(detrend=None),
               "identify": {"ny": 2, "nu": 2, "degree": 3, "max_terms": 9, "lam": 0.0}}
    return NofrfExtractor(**(options | kw))


def _structure():
    return ModelStructure(terms=TERMS, fs=FS, ny=2, nu=2, degree=3)


# ---------------------------------------------------------------- channel scaling
@pytest.mark.parametrize("s", [0.1, 7.0])
def test_scaling_both_channels_by_s_divides_g_n_by_s_to_the_n_minus_one(s):
    """Analytic: y' = s y, u' = s u is the model with c_pq s^(1-p-q), so G_n' = G_n / s^(n-1)."""
    ex = _extractor().with_structure(_structure())
    u, y = _segment(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        base = ex.extract(u, y, FS)
        scaled = ex.extract(s * u, s * y, FS)
    names = ex.names
    for n in (1, 2, 3):
        cols = [i for i, name in enumerate(names) if name.startswith(f"G{n}@")]
        np.testing.assert_allclose(scaled[cols], base[cols] / s ** (n - 1), rtol=1e-7)


def test_declared_scaling_undoes_a_gain_and_is_recorded():
    u, y = _segment(2)
    g = 1.1
    plain = _extractor().with_structure(_structure())
    declared = _extractor(scaling=(g, g)).with_structure(_structure())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        x0 = plain.extract(u, y, FS)
        x1, info = declared.extract_info(g * u, g * y, FS)
    np.testing.assert_allclose(x1, x0, rtol=1e-8)
    assert info["scale_u"] == info["scale_y"] == g
    assert declared.to_config()["scaling"] == [g, g]


def _write_tdms(path, u, y, sens_u, sens_y):
    """Volts = g x sensitivity / 1000, written by npTDMS as a DAQ would."""
    def props(sens):
        return {"wf_increment": 1.0 / FS, "unit_string": "V", "sensitivity_mV_per_g": sens}
    with TdmsWriter(str(path)) as w:
        w.write_segment([ChannelObject("accel", "spindle", u * sens_u / 1000, props(sens_u)),
                         ChannelObject("accel", "base", y * sens_y / 1000, props(sens_y))])


def test_metadata_scaling_makes_features_invariant_to_a_recorded_gain_change(tmp_path):
    u, y = _segment(3)
    u, y = np.tile(u, 2), np.tile(y, 2)  # two 1-s snapshots per file
    _write_tdms(tmp_path / "a.tdms", u, y, 100.0, 100.0)
    _write_tdms(tmp_path / "b.tdms", u, y, 110.0, 100.0)  # spindle sensor 10 % hotter
    files = [tmp_path / "a.tdms", tmp_path / "b.tdms"]
    tables = {}
    for scaling in ("metadata", "none"):
        ex = _extractor(scaling=scaling).with_structure(_structure())
        out = tmp_path / f"{scaling}.parquet"
        summary = extract_features(files, out, ex, length=1.0, every=1.0)
        assert summary.n_failed == 0
        tables[scaling] = read_features(out)
    meta, X, names = tables["metadata"]
    assert list(meta.columns[-len(INFO_COLUMNS):]) == list(INFO_COLUMNS)
    np.testing.assert_allclose(meta["scale_u"], [0.1, 0.1, 0.11, 0.11])
    np.testing.assert_allclose(X[2:], X[:2], rtol=1e-7)  # same physical vibration
    _, raw, _ = tables["none"]
    g2 = [i for i, n in enumerate(names) if n.startswith("G2@")]
    # unscaled, the gain shows up as a change of the features (G2: u gain 1.1 -> / 1.1^2)
    np.testing.assert_allclose(raw[2:, g2], raw[:2, g2] / 1.1**2, rtol=1e-6)


def test_metadata_scaling_without_a_sensitivity_is_one_line_error():
    with pytest.raises(DataError, match="no sensor sensitivity"):
        channel_scale("metadata", {"u": {"unit": "V"}, "y": {"unit": "V"}})
    with pytest.raises(DataError, match="needs the channels' properties"):
        _extractor(scaling="metadata").extract(*_segment(4), FS)
    with pytest.raises(DataError, match="converts volts only"):
        channel_scale("metadata", {"u": {"unit": "m/s^2", "sensitivity_mV_per_g": 100},
                                   "y": {"unit": "V", "sensitivity_mV_per_g": 100}})
    with pytest.raises(DataError, match="scaling must be"):
        _extractor(scaling=(1.0, -2.0))


# ---------------------------------------------------------------- operating amplitude
def test_band_level_is_the_rms_of_the_in_band_sine():
    t = np.arange(int(4 * FS)) / FS
    u = 0.3 * np.sin(2 * np.pi * 172.0 * t) + 2.0 * np.sin(2 * np.pi * 400.0 * t)
    assert band_level(u, FS, (167.0, 177.0)) == pytest.approx(0.3 / math.sqrt(2), rel=1e-9)


def test_operating_amplitude_matches_the_excitation_rms_to_the_input_level():
    u, y = _segment(5)
    ex = _extractor(amplitude_fraction=0.5).with_structure(_structure())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        x, info = ex.extract_info(u, y, FS)
    level = band_level(u, FS, (167.0, 177.0))
    unit = Excitation.sinc(167.0, 177.0, FS, duration=2.0, amplitude=1.0).u
    assert info["input_level"] == pytest.approx(level)
    assert info["excitation_amplitude"] == pytest.approx(0.5 * level / np.sqrt(np.mean(unit**2)))
    # Parseval: the unit Eq. 17 record's RMS is about pi sqrt(2 (f2 - f1) / T)
    assert np.sqrt(np.mean(unit**2)) == pytest.approx(np.pi * np.sqrt(10.0), rel=0.02)
    # the features themselves do not depend on the amplitude
    paper = _extractor(amplitude="paper").with_structure(_structure())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        xp, info_p = paper.extract_info(u, y, FS)
    np.testing.assert_allclose(x, xp, rtol=1e-9)
    assert info_p["excitation_amplitude"] == PAPER_AMPLITUDE


def test_convergence_columns_equal_direct_simulation_at_the_operating_amplitude():
    u, y = _segment(6)
    ex = _extractor().with_structure(_structure())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        _, info = ex.extract_info(u, y, FS)
        model = ex.identify_segment(u, y, FS)
        a = info["excitation_amplitude"]
        at_a = nofrf(model, Excitation.sinc(167.0, 177.0, FS, amplitude=a, resolution=0.25))
    sim = model.simulate(at_a.excitation.padded())
    total = sum(o.y_n for o in at_a.orders)
    assert info["volterra_residual"] == pytest.approx(
        np.linalg.norm(sim - total) / np.linalg.norm(sim), rel=1e-5)
    assert info["convergence_ratio"] == pytest.approx(at_a.convergence_ratios.max(), rel=1e-9)
    assert len(at_a.convergence_ratios) == 4  # orders up to N + 2 = 5


def test_the_check_follows_the_input_level_and_warns_where_the_series_diverges():
    ex = _extractor().with_structure(_structure())
    with warnings.catch_warnings():
        warnings.simplefilter("error", NofrfConvergenceWarning)
        _, quiet = ex.extract_info(*_segment(7, level=0.03), FS)
    assert quiet["convergence_ratio"] < 1
    with pytest.warns(NofrfConvergenceWarning, match=r"A = .*order 5 = [0-9.e+]+ >= 1"):
        _, loud = ex.extract_info(*_segment(7, level=0.3), FS)
    assert loud["convergence_ratio"] >= 1
    # ten times the input level: ten times the amplitude (the models differ: own fits)
    assert loud["excitation_amplitude"] == pytest.approx(10 * quiet["excitation_amplitude"],
                                                         rel=1e-9)


@pytest.mark.parametrize("bad", [0.0, -1.0, "loud", math.nan])
def test_amplitude_not_positive_is_one_line_error(bad):
    with pytest.raises(DataError, match="amplitude"):
        NofrfExtractor(amplitude=bad)


# ---------------------------------------------------------------- log features
def test_log_features_are_log10_of_the_magnitudes_and_named_so():
    u, y = _segment(8)
    lin = _extractor().with_structure(_structure())
    log = _extractor(log=True).with_structure(_structure())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        np.testing.assert_allclose(log.extract(u, y, FS), np.log10(lin.extract(u, y, FS)),
                                   rtol=1e-12)
    assert log.names[0] == "log10G1@167Hz" and log.names[-1] == "log10G3@531Hz"


def test_log_of_a_zero_nofrf_is_one_line_error():
    linear = ModelStructure(terms=(Term((1,)), Term((2,)), Term((), (1,))), fs=FS, ny=2,
                            nu=2, degree=3)
    ex = _extractor(log=True).with_structure(linear)
    with pytest.raises(DataError, match=r"\|G_2\| is 0 .* log10\|G\| is undefined"):
        ex.extract(*_segment(9), FS)


# ---------------------------------------------------------------- structure per life
def test_life_extractor_fits_the_structures_terms_by_least_squares_on_each_segment():
    u, y = _segment(10)
    ex = _extractor().with_structure(_structure())
    model = ex.identify_segment(u, y, FS)
    assert tuple(model.terms) == TERMS
    lag, n_est = 2, int(FS) - int(round(0.2 * FS))
    cols = []
    for t in TERMS:  # regressors built by slicing, independently of the dictionary code
        c = np.ones(n_est - lag)
        for l in t.y_lags:
            c = c * y[lag - l:n_est - l]
        for l in t.u_lags:
            c = c * u[lag - l:n_est - l]
        cols.append(c)
    ref, *_ = np.linalg.lstsq(np.column_stack(cols), y[lag:n_est], rcond=None)
    np.testing.assert_allclose(model.coef, ref, rtol=1e-8)


def test_select_structure_pools_the_preprocessed_training_segments():
    segs = [_segment(s) for s in range(3)]
    ex = _extractor(scaling=(2.0, 2.0), identify={"ny": 2, "nu": 2, "degree": 3,
                                                   "max_terms": 9})
    got = select_structure(ex, [(u, y, FS) for u, y in segs], info={"tool": "T9"})
    ref = select_structure_pooled([(u / 2, y / 2) for u, y in segs], fs=FS, ny=2, nu=2,
                                  degree=3, max_terms=9)
    assert got.terms == ref.terms and got.info["tool"] == "T9"
    assert set(got.terms) == set(TERMS)  # noise-free enough: the true terms


def test_structure_travels_in_the_config_and_through_json():
    ex = _extractor(log=True, amplitude_fraction=0.5).with_structure(_structure())
    config = json.loads(json.dumps(ex.to_config()))
    assert config["structure"] == "life" and config["model_structure"]["ny"] == 2
    back = from_config(config)
    assert isinstance(back, NofrfExtractor)
    assert back.model_structure == _structure() and back.to_config() == config


def test_structure_that_does_not_match_the_extractor_is_one_line_error():
    wrong = ModelStructure(terms=(Term((1,)), Term((), (1,))), fs=FS, ny=4, nu=4, degree=3)
    with pytest.raises(DataError, match=r"does not match the extractor: ny 4 \(extractor: 2\)"):
        _extractor().with_structure(wrong)
    other_rate = ModelStructure(terms=(Term((1,)), Term((), (1,))), fs=6400.0, ny=4, nu=4,
                                degree=3)
    with pytest.raises(DataError, match=r"fs 6400 Hz \(extractor: 2560 Hz\)"):
        NofrfExtractor().with_structure(other_rate)
    with pytest.raises(DataError, match="structure='life' needs the tool's terms"):
        _extractor(structure="life").extract(*_segment(11), FS)
    with pytest.raises(DataError, match="structure must be"):
        NofrfExtractor(structure="round")


def test_the_operating_point_warning_is_summarised_with_its_ratio():
    from toolwatch.extract import warning_summary

    ex = _extractor().with_structure(_structure())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, info = ex.extract_info(*_segment(7, level=0.3), FS)
    text = "\n".join(f"{w.category.__name__}: {w.message}" for w in caught)
    assert warning_summary([text, None]) == [
        "1 of 2 segments: Volterra series not converging at the excitation amplitude, "
        f"ratio up to {info['convergence_ratio']:.3g}"]
