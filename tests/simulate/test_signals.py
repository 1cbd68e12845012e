"""The simulated signals: spectra, nuisances, sensors, DAQ, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from toolwatch._errors import ToolwatchError
from toolwatch.simulate import MillingConfig, round_conditions, simulate_round

CFG = MillingConfig()


@pytest.fixture(scope="module")
def snapshot():
    return simulate_round(CFG, tool=1, layer=3, round=2, snapshots=1)


def _spectrum(x, fs):
    return np.fft.rfftfreq(len(x), 1 / fs), np.abs(np.fft.rfft(x * np.hanning(len(x))))


def _line_ratio(f, X, f0, half=1.5, band=20.0):
    near = np.abs(f - f0) <= half
    around = (np.abs(f - f0) <= band) & ~near
    return X[near].max() / np.median(X[around])


def test_tooth_passing_line_and_harmonics_in_both_spectra(snapshot):
    u, y, fs, meta = snapshot
    tpf = 2586.3 / 60 * 4
    assert meta["tooth_passing_hz"] == pytest.approx(tpf)
    for x in (u, y):
        f, X = _spectrum(x, fs)
        for k in range(1, 6):
            assert _line_ratio(f, X, k * tpf) > 20.0
        # the tooth passing line stands out against the band between the harmonics
        mid = (f > 1.3 * tpf) & (f < 1.7 * tpf)
        assert X[np.abs(f - tpf) <= 1.5].max() > 10 * np.median(X[mid])


def test_background_pump_line_and_its_absence():
    # four 1-s snapshots, spectra averaged: the floor-noise background is random, one
    # snapshot's bins around the line scatter too much to tell "no line" reliably
    def averaged(cfg):
        _, y, fs, _ = simulate_round(cfg, tool=1, layer=3, round=2, snapshots=4)
        parts = [_spectrum(part, fs) for part in np.split(y, 4)]
        return parts[0][0], np.sqrt(np.mean([p[1] ** 2 for p in parts], axis=0))

    f, X = averaged(CFG)
    assert _line_ratio(f, X, CFG.pump_hz, band=8.0) > 5.0
    f, X = averaged(CFG.replace(pump_n=0.0))
    assert _line_ratio(f, X, CFG.pump_hz, band=8.0) < 3.0


def test_speed_jitter_broadens_the_tooth_passing_harmonics():
    def spread(jitter):
        u, _, fs, _ = simulate_round(CFG.replace(speed_jitter=jitter), snapshots=1)
        f, X = _spectrum(u, fs)
        f0 = 6 * CFG.tooth_passing_hz
        band = np.abs(f - f0) < 8.0
        p = X[band] ** 2
        centre = np.sum(p * f[band]) / np.sum(p)
        return np.sqrt(np.sum(p * (f[band] - centre) ** 2) / np.sum(p))

    assert spread(2e-3) > 1.3 * spread(0.0)


def test_quantisation_step_is_range_over_2_to_24(snapshot):
    u, y, _, meta = snapshot
    lsb = 10.0 / 2**24
    assert meta["lsb_v"] == pytest.approx(lsb)
    for x in (u, y):
        counts = x / lsb
        np.testing.assert_allclose(counts, np.rint(counts), atol=1e-6)
        assert np.abs(counts).max() < 2**23
        assert np.unique(np.rint(counts)).size > 1000  # not clipped, uses the range


def test_sensor_sensitivity_scales_the_output():
    base = simulate_round(CFG, snapshots=1)
    double = simulate_round(CFG.replace(base_sensitivity_mv_g=1000.0,
                                        spindle_sensitivity_mv_g=20.0), snapshots=1)
    assert np.std(double[1]) / np.std(base[1]) == pytest.approx(2.0, rel=0.01)
    assert np.std(double[0]) / np.std(base[0]) == pytest.approx(2.0, rel=0.02)
    meta = base[3]
    assert abs(meta["base_sensitivity_mv_g"] / 500.0 - 1) < 4 * CFG.sensitivity_tolerance
    assert abs(meta["spindle_sensitivity_mv_g"] / 10.0 - 1) < 4 * CFG.sensitivity_tolerance


def test_signal_levels_are_those_of_the_sensors(snapshot):
    u, y, _, meta = snapshot
    u_g = u / (meta["spindle_sensitivity_mv_g"] * 1e-3)
    y_g = y / (meta["base_sensitivity_mv_g"] * 1e-3)
    # milling vibration of the order of 0.1-10 g rms, within both sensors' ranges
    assert 0.05 < np.std(u_g) < 20.0
    assert 0.05 < np.std(y_g) < 10.0


def test_deterministic_by_seed():
    a = simulate_round(CFG, tool=2, layer=1, round=1, snapshots=1, seed=5)
    b = simulate_round(CFG, tool=2, layer=1, round=1, snapshots=1, seed=5)
    c = simulate_round(CFG, tool=2, layer=1, round=1, snapshots=1, seed=6)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


def test_nuisances_material_coolant_and_wear_within_a_round():
    conds = [round_conditions(CFG, 1, layer, r) for layer in range(1, 7) for r in range(1, 7)]
    wp = np.array([c.workpiece for c in conds])
    assert set(wp) == {0, 1}  # tool 1 cuts layers 1-4 of one workpiece, 5-6 of the next
    mat = np.array([c.material_factor for c in conds])
    assert np.std(mat) > 0.005
    assert abs(np.mean(mat[wp == 0]) - np.mean(mat[wp == 1])) > 0.001
    coolant = np.array([c.coolant_pct for c in conds])
    assert np.all((coolant >= 4.0) & (coolant <= 8.0))
    assert np.ptp(coolant) > 0.5
    vb = conds[20].vb_um
    assert np.all(np.diff(vb) > 0) and vb[-1] < conds[20].vb_end_um
    assert np.all(np.abs(conds[0].runout_um) < 5 * CFG.runout_um)


def test_idle_machine_background_levels():
    idle = CFG.replace(ktc=1e-9, krc=1e-9, kte=0.0, kre=0.0, wear_sigma0_mpa=0.0,
                       wear_tau0_mpa=0.0)
    u, y, _, meta = simulate_round(idle, snapshots=1)
    u_g = np.std(u) / (meta["spindle_sensitivity_mv_g"] * 1e-3)
    y_g = np.std(y) / (meta["base_sensitivity_mv_g"] * 1e-3)
    assert 0.1 < u_g < 0.4  # ~0.2 g rms idle at the spindle housing
    assert 0.01 < y_g < 0.04  # ~0.02 g rms at the base


def test_wear_changes_the_relation_between_the_sensors():
    """Process damping and the wear-land forces change how the cut couples the sides."""

    def transfer(layer, rnd):
        u, y, fs, _ = simulate_round(CFG, tool=1, layer=layer, round=rnd, snapshots=1)
        f, puu = signal.welch(u, fs, nperseg=4096)
        _, pyu = signal.csd(u, y, fs, nperseg=4096)
        band = (f > 1500) & (f < 2500)
        return np.median(np.abs(pyu[band]) / puu[band])

    assert abs(np.log(transfer(6, 6) / transfer(1, 2))) > 0.1


def test_bad_round_arguments():
    with pytest.raises(ToolwatchError, match="layer must be 1..6"):
        simulate_round(CFG, layer=7, snapshots=1)
    with pytest.raises(ToolwatchError, match="snapshots must be a positive integer"):
        simulate_round(CFG, snapshots=0)
    with pytest.raises(ToolwatchError, match="radial depth 20.0 mm exceeds the tool diameter"):
        MillingConfig(radial_depth_mm=20.0)
    with pytest.raises(ToolwatchError, match="unknown MillingConfig field"):
        CFG.replace(spindle_rpm=3000)
