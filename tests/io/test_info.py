"""describe() / `toolwatch info`: statistics against NumPy on the whole arrays."""

from __future__ import annotations

import json

import numpy as np
import pytest
from iofiles import FS, N, signals, write_npy, write_tdms

import toolwatch.io._info as info_mod
from toolwatch._checks import clipped_fraction
from toolwatch.cli import main
from toolwatch.io import describe


@pytest.mark.parametrize("chunk", [info_mod.CHUNK, 999])
def test_statistics_match_numpy(tmp_path, monkeypatch, chunk):
    monkeypatch.setattr(info_mod, "CHUNK", chunk)
    u, y = signals()
    y = np.clip(y, -0.2, 0.25)
    u = u.copy()
    u[[5, 1500]] = np.nan
    spare = np.zeros(N)
    summary = describe(write_tdms(tmp_path / "r.tdms", u, y, extra=spare))
    assert [c.name for c in summary.channels] == ["accel/spindle", "accel/base", "accel/spare"]
    assert summary.input is None and summary.n_segments is None
    cu, cy, cs = summary.channels
    finite = u[np.isfinite(u)]
    assert cu.nan_count == 2 and cu.inf_count == 0
    assert cu.min == finite.min() and cu.max == finite.max()
    assert cu.rms == pytest.approx(np.sqrt(np.mean(finite ** 2)), rel=1e-12)
    assert cu.fs == FS and cu.duration == pytest.approx(N / FS) and cu.unit == "m/s^2"
    # clipped beyond prediction: the samples at each rail less 3 x the one sample at the
    # nearest level inside (a continuous-valued signal), counted directly
    excess = (y == y.min()).sum() - 3 + (y == y.max()).sum() - 3
    assert cy.clipped_fraction == pytest.approx(excess / N, rel=1e-12)
    assert cy.at_rails == round(clipped_fraction(y) * N)
    assert cy.clipped_fraction > 0.05
    assert cs.clipped_fraction == 1.0 and cs.rms == 0.0
    assert "first at sample 5" in cu.problems[0]
    assert "is clipped" in cy.problems[0] and "is constant" in cs.problems[0]
    summary.raise_for_problems()  # nothing chosen: listed, not raised


def test_cli_info_json_and_table(tmp_path, capsys):
    u, y = signals()
    path = write_npy(tmp_path / "r.npy", u, y)
    assert main(["info", str(path), "--fs", "2000", "--length", "0.5", "--every", "0.25",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["fs"] == 2000.0 and doc["input"] == "0" and doc["output"] == "1"
    assert doc["n_segments"] == 7
    assert [c["role"] for c in doc["channels"]] == ["input", "output"]
    assert doc["channels"][1]["rms"] == pytest.approx(np.sqrt(np.mean(y ** 2)))
    assert main(["info", str(path), "--fs", "2000"]) == 0
    out = capsys.readouterr().out
    assert "r.npy (npy), 2 channel(s)" in out and "4000" in out


def test_cli_info_lists_problems_of_unused_channels_without_failing(tmp_path, capsys):
    u, y = signals()
    path = write_tdms(tmp_path / "r.tdms", u, y, extra=np.zeros(N))
    assert main(["info", str(path), "--input", "spindle", "--output", "base"]) == 0
    captured = capsys.readouterr()
    assert "spare" in captured.out
    assert "warning: channel 'accel/spare' is constant" in captured.err
