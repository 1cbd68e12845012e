"""NOFRFs against routes that do not use the GALEs (checks 2-4 of issue 4)."""

import warnings

import numpy as np
import pytest

from toolwatch._errors import DataError, ModelError, ToolwatchError
from toolwatch.narx import NarxModel, Term
from toolwatch.nofrf import (
    Excitation,
    NofrfConvergenceWarning,
    NofrfPlan,
    NofrfTruncationWarning,
    gales,
    nofrf,
    nofrf_features,
)

FS = 2560.0


def resonant_ar(radius: float, freq: float = 172.41) -> list[float]:
    theta = 2 * np.pi * freq / FS
    return [2 * radius * np.cos(theta), -radius**2]


# ---------------------------------------------------------------- Billings & Peyton Jones GFRFs
def h1(model: NarxModel, w):
    """H_1(e^{jw}) = B(e^{-jw}) / A(e^{-jw}) from the linear coefficients."""
    w = np.asarray(w, dtype=float)
    b, a = model.input_coefficients(), model.ar_coefficients()
    num = sum(c * np.exp(-1j * w * (l + 1)) for l, c in enumerate(b))
    den = 1 - sum(c * np.exp(-1j * w * (l + 1)) for l, c in enumerate(a))
    return num / den


def h2(model: NarxModel, w1, w2):
    """Symmetric H_2(w1, w2) by the recursive formula of Billings & Peyton Jones (1990).

    H_2^asym = [sum c_{0,2} e^{-j(w1 m1 + w2 m2)}
               + sum c_{1,1} H_1(w1) e^{-j(w1 l1 + w2 m1)}
               + sum c_{2,0} H_1(w1) H_1(w2) e^{-j(w1 l1 + w2 l2)}]
               / (1 - sum c_{1,0} e^{-j(w1+w2) l})
    """
    def asym(x1, x2):
        num = 0.0 + 0.0j
        for term, c in zip(model.terms, model.coef, strict=True):
            if term.degree != 2:
                continue
            if not term.y_lags:
                m1, m2 = term.u_lags
                num += c * np.exp(-1j * (x1 * m1 + x2 * m2))
            elif not term.u_lags:
                l1, l2 = term.y_lags
                num += c * h1(model, x1) * h1(model, x2) * np.exp(-1j * (x1 * l1 + x2 * l2))
            else:
                num += c * h1(model, x1) * np.exp(-1j * (x1 * term.y_lags[0] + x2 * term.u_lags[0]))
        a = model.ar_coefficients()
        den = 1 - sum(c * np.exp(-1j * (x1 + x2) * (l + 1)) for l, c in enumerate(a))
        return num / den

    return 0.5 * (asym(w1, w2) + asym(w2, w1))


# ---------------------------------------------------------------- check 2: linear model
def test_linear_model_g1_is_analytic_h1_on_the_paper_band():
    a1, a2 = resonant_ar(0.9)
    model = NarxModel([Term((1,)), Term((2,)), Term((), (1,)), Term((), (3,))],
                      [a1, a2, 0.7, -0.2], fs=FS)
    result = nofrf(model, Excitation.paper(FS), orders=1)
    g1 = result[1]
    expected = h1(model, 2 * np.pi * g1.freqs / FS)
    np.testing.assert_allclose(g1.G, expected, rtol=1e-11)
    np.testing.assert_allclose(g1.magnitude, np.abs(expected), rtol=1e-11)


def test_g1_of_a_nonlinear_model_is_h1_on_all_of_omega_1(milling_like_model):
    result = nofrf(milling_like_model, Excitation.paper(FS).scaled(1e-3), orders=3,
                   bands="full")
    g1 = result[1]
    assert np.all(g1.in_omega)
    np.testing.assert_allclose(g1.G, h1(milling_like_model, 2 * np.pi * g1.freqs / FS),
                               rtol=1e-9)


def test_g1_for_a_user_array_is_h1_wherever_the_noise_has_energy(milling_like_model):
    x = np.random.default_rng(4).standard_normal(1024)
    result = nofrf(milling_like_model, Excitation.from_array(x, FS), orders=1, bands="full")
    g1 = result[1]
    assert len(g1.freqs) > 900
    np.testing.assert_allclose(g1.G, h1(milling_like_model, 2 * np.pi * g1.freqs / FS),
                               rtol=1e-9)


# ---------------------------------------------------------------- check 3: second order
def _steady_component(y, period_samples, k):
    """Complex amplitude c_k of e^{j 2 pi k t / P} in the last P samples (P | len(y))."""
    tail = y[-period_samples:]
    return np.fft.fft(tail)[k] / period_samples


@pytest.mark.parametrize(("k1", "k2"), [(35, 35), (35, 51), (12, 80)])
def test_second_order_tone_response_is_billings_peyton_jones_h2(milling_like_model, k1, k2):
    period = 512  # bins k fs / 512: the tones complete whole periods in every 512 samples
    t = np.arange(8 * period)  # the resonance (|pole| 0.95) has died out after 7 periods
    w1, w2 = 2 * np.pi * k1 / period, 2 * np.pi * k2 / period
    u = np.cos(w1 * t) + (np.cos(w2 * t) if k2 != k1 else 0.0)
    y2 = gales(milling_like_model, u, 2)[1]
    c_sum = _steady_component(y2, period, k1 + k2)
    if k1 == k2:  # (1/2)^2 H_2(w, w) at 2w
        np.testing.assert_allclose(c_sum, 0.25 * h2(milling_like_model, w1, w1), rtol=1e-8)
    else:  # 2 (1/2)^2 H_2(w1, w2) at w1 + w2 and H_2(w1, -w2) at w1 - w2
        np.testing.assert_allclose(c_sum, 0.5 * h2(milling_like_model, w1, w2), rtol=1e-8)
        c_diff = _steady_component(y2, period, abs(k1 - k2))
        expected = 0.5 * h2(milling_like_model, max(w1, w2), -min(w1, w2))
        np.testing.assert_allclose(c_diff, expected, rtol=1e-8)


# ---------------------------------------------------------------- check 4: amplitude scaling
def test_amplitude_scaling_least_squares_agrees_with_gales(milling_like_model):
    """Lang & Billings (2005): Y(a) = sum_n a^n Y_n, solved per bin from simulations."""
    excitation = Excitation.paper(FS).scaled(1e-3)
    result = nofrf(milling_like_model, excitation, orders=3)
    assert result.converges and result.convergence_ratios.max() < 0.2
    u = excitation.padded()
    amplitudes = np.array([-1.0, -0.8, -0.6, -0.4, -0.2, 0.2, 0.4, 0.6, 0.8, 1.0])
    n_fit = 8
    spectra = np.array([np.fft.rfft(milling_like_model.simulate(a * u)) for a in amplitudes])
    vander = amplitudes[:, None] ** np.arange(1, n_fit + 1)
    y_fit, *_ = np.linalg.lstsq(vander, spectra, rcond=None)
    for n in (1, 2, 3):
        order = result[n]
        idx = np.round(order.freqs / excitation.resolution).astype(int)
        u_n = np.fft.rfft(u**n)[idx]
        g_ls = y_fit[n - 1, idx] / u_n
        strong = order.energy > 1e-2
        np.testing.assert_allclose(g_ls[strong], order.G[strong], rtol=1e-5)
        # near the band ends (u*)^n is weak: compare Y_n = G_n U_n on the whole band
        np.testing.assert_allclose(g_ls * u_n, order.G * u_n, rtol=0,
                                   atol=1e-5 * np.abs(order.G * u_n).max())


# ---------------------------------------------------------------- the paper's setting
def test_paper_setting_has_41_81_121_bins_at_quarter_hertz(milling_like_model):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        result = nofrf(milling_like_model, Excitation.paper(FS), orders=3)
    assert result.resolution == 0.25 and result.n_fft == 4 * int(FS)
    assert result.excitation.n_samples == 2 * int(FS)
    assert result.zero_padding == 2 * int(FS)
    assert [len(o.freqs) for o in result.orders] == [41, 81, 121]
    for n, o in enumerate(result.orders, start=1):
        assert o.band == (167.0 * n, 177.0 * n)
        np.testing.assert_allclose(o.freqs, np.arange(167 * n, 177 * n + 0.125, 0.25))
        assert np.all(np.isfinite(o.G))
    x, labels = nofrf_features(result)
    assert x.shape == (243,) and len(labels) == 243
    assert labels[0] == "G1@167Hz" and labels[41] == "G2@334Hz" and labels[-1] == "G3@531Hz"
    assert "G2@340.25Hz" in labels
    np.testing.assert_array_equal(x[41:122], result[2].magnitude)


def test_paper_excitation_is_eq17_with_its_t0_limit_and_flat_band():
    ex = Excitation.paper(FS)
    t = np.arange(-FS, FS) / FS  # -1 <= t < 1
    k = np.flatnonzero(t != 0)
    direct = 3 / (2 * np.pi) * (np.sin(2 * np.pi * 177 * t[k]) - np.sin(2 * np.pi * 167 * t[k]))
    np.testing.assert_allclose(ex.u[k], direct / t[k], rtol=1e-12)
    centre = ex.u[ex.n_samples // 2]
    assert centre == pytest.approx(30.0)  # 2 pi (3 / 2 pi) (177 - 167)
    tiny = 1e-9  # the t = 0 sample is the limit of Eq. 17
    limit = 3 / (2 * np.pi) * (np.sin(2 * np.pi * 177 * tiny) - np.sin(2 * np.pi * 167 * tiny))
    assert centre == pytest.approx(limit / tiny, rel=1e-10)
    # continuous-time transform A pi = 1.5 on 167 < |f| < 177: the DFT is fs times that
    spectrum = np.abs(np.fft.rfft(ex.padded())) / FS
    f = ex.freqs
    inside = (f > 169) & (f < 175)
    np.testing.assert_allclose(spectrum[inside], 1.5, rtol=0.06)  # ripple of a 2-s record
    assert spectrum[(f < 150) | (f > 200)].max() < 0.05


def test_resolution_by_record_length_and_padding():
    ex = Excitation.sinc(100, 110, 1000.0, duration=4.0)
    assert ex.n_fft == 2 * ex.n_samples
    ex = Excitation.sinc(100, 110, 1000.0, duration=4.0, resolution=0.125)
    assert ex.n_fft == 8000 and ex.resolution == 0.125 and ex.zero_padding == 4000


def test_convergence_ratio_is_reported_when_the_series_diverges(milling_like_model):
    small = nofrf(milling_like_model, Excitation.paper(FS).scaled(1e-3), orders=3)
    assert small.converges and np.all(small.convergence_ratios < 0.1)
    with pytest.warns(NofrfConvergenceWarning, match=r"\|\|y_2\|\| / \|\|y_1\|\| = \d"):
        big = nofrf(milling_like_model, Excitation.paper(FS), orders=3)
    assert not big.converges and big.convergence_ratios[0] > 1
    # the ratio scales with the amplitude: order n+1 over order n gains one factor a
    np.testing.assert_allclose(big.convergence_ratios / small.convergence_ratios, 1e3,
                               rtol=1e-9)


def test_plan_reused_for_many_models_gives_the_same_result(milling_like_model):
    ex = Excitation.paper(FS).scaled(1e-3)
    plan = NofrfPlan(ex, orders=3)
    other = NarxModel(milling_like_model.terms, milling_like_model.coef * 0.9, fs=FS)
    for model in (milling_like_model, other):
        direct = nofrf(model, ex, orders=3)
        np.testing.assert_array_equal(plan.evaluate(model).features()[0], direct.features()[0])
    assert plan.labels == direct.features()[1] and plan.n_features == 243


def test_default_excitation_is_the_papers(milling_like_model):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NofrfConvergenceWarning)
        result = nofrf(milling_like_model)
    assert result.excitation.band == (167.0, 177.0) and len(result.features()[0]) == 243


# ---------------------------------------------------------------- bad input
def test_bad_excitations_are_explained():
    with pytest.raises(DataError, match=r"must lie inside \(0, fs/2\) = \(0, 500\) Hz"):
        Excitation.sinc(450, 550, 1000.0)
    with pytest.raises(DataError, match="must lie inside"):
        Excitation.sinc(0, 10, 1000.0)
    with pytest.raises(DataError, match=r"band \[177, 167\] Hz is empty"):
        Excitation.sinc(177, 167, 1000.0)
    with pytest.raises(DataError, match="needs fs / resolution to be a whole number"):
        Excitation.paper(1000.1)
    with pytest.raises(DataError, match="all zeros"):
        Excitation.from_array(np.zeros(10), 100.0)
    with pytest.raises(DataError, match="shorter than the 10-sample record"):
        Excitation.from_array(np.ones(10), 100.0, n_fft=8)


def test_harmonic_band_beyond_nyquist_names_the_order():
    model = NarxModel([Term((1,)), Term((), (1,))], [0.5, 1.0], fs=1000.0)
    with pytest.raises(DataError, match=r"order-3 harmonic band .* reaches 531 Hz, beyond the "
                                        r"Nyquist frequency fs/2 = 500 Hz.*orders <= 2"):
        nofrf(model, Excitation.paper(1000.0), orders=3)
    assert len(nofrf(model, Excitation.paper(1000.0), orders=2)) == 2


def test_bands_at_the_nyquist_frequency_are_refused():
    # f2 = fs/2 exactly, and an order-3 band ending exactly at fs/2 = 531 Hz
    with pytest.raises(DataError, match=r"\[167, 500\] Hz must lie inside \(0, fs/2\)"):
        Excitation.sinc(167, 500, 1000.0)
    model = NarxModel([Term((1,)), Term((), (1,))], [0.5, 1.0], fs=1062.0)
    with pytest.raises(DataError, match=r"order-3 harmonic band .* reaches 531 Hz, beyond the "
                                        r"Nyquist frequency fs/2 = 531 Hz; raise the model rate "
                                        r"above 1062 Hz"):
        nofrf(model, Excitation.paper(1062.0), orders=3)
    just_above = NarxModel(model.terms, model.coef, fs=1062.5)
    result = nofrf(just_above, Excitation.paper(1062.5), orders=3)
    assert [len(o.freqs) for o in result.orders] == [41, 81, 121]
    np.testing.assert_allclose(result[1].G, h1(just_above, 2 * np.pi * result[1].freqs / 1062.5),
                               rtol=1e-10)


def test_bad_models_and_orders_are_explained(milling_like_model):
    ex = Excitation.paper(FS)
    with pytest.raises(ModelError, match="runs at 1000 Hz but the excitation is sampled at 2560"):
        nofrf(NarxModel([Term((1,)), Term((), (1,))], [0.5, 1.0], fs=1000.0), ex)
    with pytest.raises(ModelError, match="constant term"):
        nofrf(NarxModel([Term(), Term((), (1,))], [0.1, 1.0], fs=FS), ex)
    with pytest.raises(ToolwatchError, match="orders must be >= 1"):
        nofrf(milling_like_model, ex, orders=0)
    with pytest.raises(ToolwatchError, match="bands must be 'characteristic', 'full'"):
        nofrf(milling_like_model, ex, bands="wide")
    with pytest.raises(DataError, match="has no band"):
        nofrf(milling_like_model, Excitation.from_array(np.ones(64), FS))


def test_convergence_of_an_odd_system_bridges_the_zero_even_orders():
    # y = a1 y(t-1) + a2 y(t-2) + u(t-1) + 0.05 y(t-1)^3: y_2 = y_4 = 0, so ||y_3|| / ||y_2||
    # is undefined; the rate per order step is (||y_3|| / ||y_1||)^(1/2), linear in the amplitude
    a1, a2 = resonant_ar(0.9)
    model = NarxModel([Term((1,)), Term((2,)), Term((), (1,)), Term((1, 1, 1))],
                      [a1, a2, 1.0, 0.05], fs=FS)
    small = nofrf(model, Excitation.paper(FS).scaled(1e-3), orders=5, check_orders=5)
    ys = [o.y_n for o in small.orders]
    assert not np.any(ys[1]) and not np.any(ys[3]) and np.any(ys[4])
    norm = [np.linalg.norm(y) for y in ys]
    rate = np.sqrt(norm[2] / norm[0])
    np.testing.assert_allclose(small.convergence_ratios,
                               [0.0, rate, 0.0, np.sqrt(norm[4] / norm[2])], rtol=1e-12)
    assert small.converges
    scale = 1.2 / rate  # go just past divergence
    with pytest.warns(NofrfConvergenceWarning,
                      match=r"\(\|\|y_3\|\| / \|\|y_1\|\|\)\^\(1/2\) \(order 2 is zero\) = 1.2 "):
        big = nofrf(model, Excitation.paper(FS).scaled(1e-3 * scale), orders=5,
                    check_orders=5)
    assert not big.converges
    np.testing.assert_allclose(big.convergence_ratios, scale * small.convergence_ratios,
                               rtol=1e-9)


def test_a_response_that_outlasts_the_padding_is_reported():
    """Radius 0.999 at 172 Hz rings past the 2-s padding: G_1 is off H_1 by about the tail."""
    def resonator(radius):
        return NarxModel([Term((1,)), Term((2,)), Term((), (1,))],
                         [*resonant_ar(radius), 1.0], fs=FS)

    ringing = resonator(0.999)
    with pytest.warns(NofrfTruncationWarning, match=r"y_1 has not died out by the end of the "
                                                    r"10240-sample padded record .* \|p\| = 0.999"):
        result = nofrf(ringing, Excitation.paper(FS), orders=1)
    g1 = result[1]
    error = np.max(np.abs(g1.G / h1(ringing, 2 * np.pi * g1.freqs / FS) - 1))
    tail = result.tail_ratios[0]
    assert 1e-4 < error and tail / 10 < error < 10 * tail
    with warnings.catch_warnings():
        warnings.simplefilter("error", NofrfTruncationWarning)
        damped = nofrf(resonator(0.99), Excitation.paper(FS), orders=1)
    assert damped.tail_ratios[0] < 1e-12
