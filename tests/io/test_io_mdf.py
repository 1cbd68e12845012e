"""ASAM MDF reader (issue 16): files written by asammdf itself round-trip; damaged ones are
refused with one line (the conformance test of every reader covers the basic contract)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from asammdf import MDF, Signal
from iofiles import FS, N, signals, write_mf4

from toolwatch._errors import DataError, FileFormatError
from toolwatch.cli import main
from toolwatch.io import describe, read


def test_round_trip_with_units_rate_and_metadata(tmp_path):
    u, y = signals()
    path = write_mf4(tmp_path / "r.mf4", u, y)
    with read(path) as rec:
        assert rec.format == "mdf" and rec.channels == ("spindle", "base")
        assert rec.fs == pytest.approx(FS, rel=1e-12) and rec.n_samples == N
        assert rec.units == {"spindle": "m/s^2", "base": "g"}
        assert rec.metadata["version"] == "4.10"
        np.testing.assert_array_equal(rec.data(17, 1017)[1], y[17:1017])


def test_two_groups_same_names_and_other_rates(tmp_path):
    """Channel groups at different rates; a name in both groups gets its group number."""
    u, y = signals()
    t1, t2 = np.arange(N) / FS, np.arange(N // 2) / 500.0
    mdf = MDF(version="4.10")
    mdf.append([Signal(u, t1, name="spindle", unit="g"), Signal(y, t1, name="base")])
    mdf.append([Signal(u[: N // 2] * 2, t2, name="spindle"),
                Signal(np.arange(N // 2, dtype=np.int16), t2, name="counter")])
    path = tmp_path / "two.mf4"
    mdf.save(path, overwrite=True)
    mdf.close()
    with read(path, channels=("g0/spindle", "base")) as rec:
        assert rec.fs == pytest.approx(FS)
        np.testing.assert_array_equal(rec.data()[0], u)
    with read(path, channels=("g1/spindle", "counter")) as rec:
        assert rec.fs == pytest.approx(500.0) and rec.n_samples == N // 2
        np.testing.assert_array_equal(rec.data()[1], np.arange(N // 2))
    with pytest.raises(DataError, match=r"channel 'g0/spindle' is sampled at 2000 Hz but "
                                        r"'counter' at 500 Hz"):
        read(path, channels=("g0/spindle", "counter"))
    assert [c.name for c in describe(path).channels] == ["g0/spindle", "base", "g1/spindle",
                                                        "counter"]


def test_mdf3_file(tmp_path):
    u, y = signals()
    t = np.arange(N) / FS
    mdf = MDF(version="3.30")
    mdf.append([Signal(u, t, name="spindle"), Signal(y, t, name="base")])
    path = tmp_path / "old.mdf"
    mdf.save(path, overwrite=True)
    mdf.close()
    with read(path) as rec:
        assert rec.fs == pytest.approx(FS)
        np.testing.assert_allclose(rec.data()[1], y)


@pytest.mark.parametrize("cut", [0.2, 0.6, 0.97])
def test_truncated_mf4_is_refused_with_one_line(tmp_path, capsys, cut):
    u, y = signals()
    data = write_mf4(tmp_path / "full.mf4", u, y).read_bytes()
    path = tmp_path / "cut.mf4"
    path.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(FileFormatError, match=r"cut\.mf4") as info:
        with read(path) as rec:
            rec.data()
    assert "\n" not in str(info.value)
    assert main(["info", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err


def test_not_an_mdf_file(tmp_path):
    path = tmp_path / "x.mf4"
    path.write_bytes(b"MDF     4.10    " + bytes(48))
    with pytest.raises(FileFormatError, match=r"x\.mf4 is (not a readable|a damaged) MDF"):
        read(path)


def test_cli_info_on_mf4(tmp_path, capsys):
    u, y = signals()
    path = write_mf4(tmp_path / "r.mf4", u, y)
    assert main(["info", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "mdf" and doc["input"] == "spindle"
    assert doc["channels"][1]["unit"] == "g"
    assert doc["channels"][1]["rms"] == pytest.approx(np.sqrt(np.mean(y ** 2)))


def test_wrong_extension_names_mdf(tmp_path):
    u, y = signals()
    path = tmp_path / "r.dat"
    path.write_bytes(write_mf4(tmp_path / "r.mf4", u, y).read_bytes())
    with pytest.raises(FileFormatError, match=r"looks like ASAM MDF 4: rename it to \*\.mf4"):
        read(path)
