"""The rails/clipping check of ``toolwatch info`` and of snapshots (issue 14, item 4):
samples at the extreme value beyond what the distribution predicts; few ADC levels are
"quantised", not "clipped"; strict JSON from describe()."""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest
from iofiles import FS, N, signals, write_hdf5, write_npy

import toolwatch.io._info as info_mod
from toolwatch._checks import clipped_fraction, clipped_problem
from toolwatch.cli import main
from toolwatch.io import describe
from toolwatch.io._rails import ALLOWANCE, RailScan, rail_check


def _summary(tmp_path, u, y):
    return describe(write_npy(tmp_path / "r.npy", u, y), fs=FS)


def test_min_and_max_samples_alone_are_not_rails(tmp_path):
    """Was: clean signals 'at rails 0.0026 %' (their min and max sample counted)."""
    u, y = signals()
    s = _summary(tmp_path, u, y)
    for c in s.channels:
        assert c.at_rails == 2  # the min and the max sample
        assert c.clipped_fraction == 0.0 and c.problems == [] and c.notes == []
        assert c.levels is None  # thousands of distinct values


@pytest.mark.parametrize("chunk", [info_mod.CHUNK, 997])
def test_eight_adc_levels_are_quantised_not_clipped(tmp_path, monkeypatch, chunk):
    """Was: a quiet air cut with 8 ADC levels flagged 'clipped 4 %'."""
    monkeypatch.setattr(info_mod, "CHUNK", chunk)
    rng = np.random.default_rng(11)
    step = 0.01
    quiet = np.clip(np.round(rng.standard_normal(20_000) * 1.1), -4, 3) * step  # 8 levels
    u, _ = signals(quiet.size)
    assert np.unique(quiet).size == 8
    # the old rule (every sample at min or max) calls it clipped
    n_old = round(clipped_fraction(quiet) * quiet.size)
    assert clipped_problem("y", n_old, quiet.size, quiet.min(), quiet.max()) is not None
    s = _summary(tmp_path, u, quiet)
    c = s.channels[1]
    assert c.levels == 8 and c.problems == [] and c.clipped_fraction == 0.0
    assert c.notes == [f"output '1' is quantised: 8 distinct levels over 20000 samples "
                       f"(step {step:g}); raise the sensor gain or use a finer DAQ range "
                       "for more resolution"]
    assert s.problems == []


def test_quantised_and_clipped_is_clipped(tmp_path):
    rng = np.random.default_rng(12)
    x = np.round(rng.standard_normal(20_000) * 200) / 200  # ~1600 levels
    x = np.clip(x, -1.5, 1.5)  # 6.7 % of the samples pile up on the two rails
    u, _ = signals(x.size)
    c = _summary(tmp_path, u, x).channels[1]
    n_lo, n_hi = (x == -1.5).sum(), (x == 1.5).sum()
    next_lo = (x == x[x > -1.5].min()).sum()
    next_hi = (x == x[x < 1.5].max()).sum()
    excess = n_lo - ALLOWANCE * next_lo + n_hi - ALLOWANCE * next_hi
    assert c.clipped_fraction == pytest.approx(excess / x.size, rel=1e-12)
    assert c.clipped_fraction > 0.05
    assert "is clipped" in c.problems[0] and "beyond what its distribution predicts" \
        in c.problems[0]


def test_sine_peaking_at_the_top_of_a_level_is_not_clipped():
    """The arcsine bound: the extreme level of a finely quantised sine holds at most
    1 / (sqrt(2) - 1) = 2.41 times the samples of the next one (< ALLOWANCE)."""
    step = 1.0 / 50.4999  # the peak sits just below the top of level 50
    t = np.arange(400_000)
    x = np.round(np.sin(2 * np.pi * t / 97.123456) / step) * step
    top = (x == x.max()).sum()
    below = (x == np.unique(x)[-2]).sum()
    assert 2.0 < top / below < 1 / (math.sqrt(2) - 1) + 0.05  # the analytic bound holds
    problems, notes = rail_check(x, "sine")
    assert problems == [] and notes == []  # 101 levels: not quantised either
    clipped = np.clip(x, -0.8, 0.8)
    assert "sine is clipped" in rail_check(clipped, "sine")[0][0]


def test_rail_scan_chunks_equal_the_whole_array():
    rng = np.random.default_rng(4)
    x = np.clip(np.round(rng.standard_normal(5000) * 30), -60, 45)
    whole = RailScan(float(x.min()), float(x.max()))
    whole.update(x)
    parts = RailScan(float(x.min()), float(x.max()))
    for a in range(0, x.size, 333):
        parts.update(x[a:a + 333])
    assert parts == whole
    assert whole.at_rail == [(x == -60).sum(), (x == 45).sum()]
    assert whole.next_count == [(x == -59).sum(), (x == 44).sum()]


def test_snapshots_use_the_same_check(tmp_path):
    from toolwatch.io import read

    rng = np.random.default_rng(5)
    quiet = np.clip(np.round(rng.standard_normal(N) * 1.1), -4, 3) * 0.01
    u, _ = signals()
    with read(write_npy(tmp_path / "q.npy", u, quiet), fs=FS) as rec:
        segs = list(rec.segments(0.5, 0.5, on_invalid="keep"))
    assert segs and all(s.problems == () for s in segs)


def test_huge_spike_gives_a_finite_rms_and_strict_json(tmp_path, capsys):
    """Was: `"rms": Infinity` for a 1e200 spike."""
    u, y = signals()
    y = y.copy()
    y[100] = 1e200
    s = _summary(tmp_path, u, y)
    assert s.channels[1].rms == pytest.approx(1e200 / math.sqrt(N), rel=1e-9)
    json.dumps(s.to_dict(), allow_nan=False)
    assert main(["info", str(tmp_path / "r.npy"), "--fs", str(FS), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["channels"][1]["rms"] == pytest.approx(1e200 / math.sqrt(N), rel=1e-9)


def test_non_finite_values_become_null_with_their_paths(tmp_path):
    u, y = signals()
    path = write_hdf5(tmp_path / "r.h5", u, y)
    with h5py.File(path, "a") as f:
        f.attrs["gain"] = np.inf
        f.attrs["offset"] = np.nan
    y_nan = np.full(N, np.nan)
    d = describe(path).to_dict()
    json.dumps(d, allow_nan=False)
    assert d["metadata"]["attributes"]["gain"] is None
    assert sorted(d["nonfinite_as_null"]) == ["metadata.attributes.gain",
                                              "metadata.attributes.offset"]
    d2 = _summary(tmp_path, u, y_nan).to_dict()
    assert d2["channels"][1]["rms"] is None and d2["channels"][1]["min"] is None
    assert "nonfinite_as_null" not in d2  # None, not NaN, from the start
