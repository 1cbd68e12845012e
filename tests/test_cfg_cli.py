"""Issue 14's defects at the command line, each reproduced: extract that exits 0 when
every segment failed and repeats one line per segment, metadata for files that carry
none, a query on an empty column, identify unlike the extractor, non-JSON --json."""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
import typer.main
from click.testing import CliRunner

from toolwatch.cli import app, main
from toolwatch.extract import ExtractConfig, file_metadata

DOCS = Path(__file__).resolve().parents[1] / "docs" / "extract.md"


def _csv(path: Path, u: np.ndarray, y: np.ndarray, fs: float) -> Path:
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(("time", "spindle", "base"))
        out.writerows(zip(np.arange(u.size) / fs, u, y, strict=True))
    return path


def _noise(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    return u, 0.5 * u + 0.1 * rng.standard_normal(n)


def test_every_config_key_is_documented_and_every_flag_in_help():
    text = DOCS.read_text()
    command = typer.main.get_command(app)
    helps = {name: CliRunner().invoke(command, [name, "--help"], terminal_width=200).output
             for name in ("extract", "identify", "nofrf", "watch")}
    for key in ExtractConfig.keys():
        flag = "--" + key.replace("_", "-")
        assert re.search(rf"\| `{key}` \| `{flag}", text), f"{key} not in the schema table"
        assert flag in helps["extract"], f"{flag} not in extract --help"
    for flag in ("--config", "--manifest", "--meta-from-name", "--wear-log", "--max-failed"):
        assert flag in helps["extract"] and flag in text
    for flag in ("--config", "--model-rate", "--lags", "--degree", "--terms", "--segment",
                 "--detrend"):
        assert flag in helps["identify"], flag
    for flag in ("--config", "--band", "--orders", "--amplitude", "--resolution"):
        assert flag in helps["nofrf"], flag
    for flag in ("--config", "--length", "--every", "--input", "--output", "--extractor"):
        assert flag in helps["watch"], flag


def test_extract_exits_1_when_every_segment_failed_with_one_line(tmp_path, capsys):
    # issue 14: "322 rows, 0 extracted ... 322 failed" exited 0 with 322 identical lines
    fs = 250.0
    u, y = _noise(int(60 * fs))
    path = _csv(tmp_path / "dead.csv", np.full(u.size, 0.25), y, fs)
    out = tmp_path / "f.parquet"
    code = main(["extract", str(path), "--features", "stats", "--every", "1", "--workers",
                 "1", "-o", str(out)])
    err = capsys.readouterr().err.splitlines()
    assert code == 1
    failed = [line for line in err if line.startswith("failed: ")]
    assert len(failed) == 1, err
    assert failed[0].startswith("failed: 60 of 60 segments: ") and \
        failed[0].endswith("(first: dead.csv segment 0)")
    assert err[-1].startswith("error: every one of the 60 segments failed")


def test_max_failed_sets_the_tolerated_fraction(tmp_path, capsys):
    fs = 250.0
    u, y = _noise(int(40 * fs))
    u[: u.size // 2] = 0.25  # the first 20 one-second snapshots have a dead input
    path = _csv(tmp_path / "half.csv", u, y, fs)
    args = ["extract", str(path), "--features", "stats", "--every", "1", "--workers", "1",
            "--json"]
    assert main([*args, "-o", str(tmp_path / "a.parquet")]) == 0  # default: only all
    doc = json.loads(capsys.readouterr().out)
    assert doc["n_failed"] == 20 and len(doc["failure_summary"]) == 1
    assert main([*args, "-o", str(tmp_path / "b.parquet"), "--max-failed", "0.25"]) == 1
    assert "50% of the 40 segments failed, more than --max-failed 0.25" in \
        capsys.readouterr().err
    assert main([*args, "-o", str(tmp_path / "c.parquet"), "--max-failed", "2"]) == 2


def test_manifest_names_and_wear_log_give_user_files_their_metadata(tmp_path):
    fs = 250.0
    files = []
    for name in ("T7_L1_R1.csv", "T7_L2_R3.csv"):
        files.append(_csv(tmp_path / name, *_noise(int(10 * fs)), fs))
    by_name = file_metadata(files, pattern="{tool}_L{layer}_R{round}.csv")[1]
    assert [by_name[str(f.resolve())] for f in files] == [
        {"tool": "T7", "layer": 1, "round": 1}, {"tool": "T7", "layer": 2, "round": 3}]
    (tmp_path / "m.csv").write_text("file,tool,layer,round,wear_um,coolant\n"
                                    "T7_L1_R1.csv,T9,1,1,,on\nT7_L2_R3.csv,T9,2,1,120,off\n")
    listed, meta = file_metadata([], manifest=tmp_path / "m.csv",
                                 pattern="{tool}_L{layer}_R{round}.csv")
    assert [Path(f).name for f in listed] == ["T7_L1_R1.csv", "T7_L2_R3.csv"]
    first, second = (meta[str(f.resolve())] for f in files)
    assert first == {"tool": "T9", "layer": 1, "round": 1, "coolant": "on"}  # wear unknown
    assert second == {"tool": "T9", "layer": 2, "round": 1, "wear": 120.0, "coolant": "off"}
    # a wear log by time: the file (10 s) ends at its modification time, the wear is
    # measured 20 s before that and at that time: linear in between
    end = float(int(os.stat(files[0]).st_mtime))
    os.utime(files[1], (end, end))
    (tmp_path / "w.csv").write_text(f"time,wear_um\n{end - 20:.0f},100\n{end:.0f},200\n")
    timed = file_metadata(files, wear_log=tmp_path / "w.csv")[1]
    timeline = timed[str(files[1].resolve())]["wear"]
    assert timeline(0.0) == pytest.approx(150.0) and timeline(5.0) == pytest.approx(175.0)
    assert np.isnan(timeline(11.0))  # after the last measurement: not extrapolated
    with pytest.raises(Exception, match="does not match --meta-from-name"):
        file_metadata(files, pattern="{tool}-{layer}.csv")
    with pytest.raises(Exception, match="other.csv has no row in the manifest"):
        file_metadata([_csv(tmp_path / "other.csv", *_noise(2500), fs)],
                      manifest=tmp_path / "m.csv")


def test_extract_writes_the_metadata_and_a_query_names_empty_columns(tmp_path, capsys):
    fs = 250.0
    files = [_csv(tmp_path / f"T1_L{k}_R1.csv", *_noise(int(30 * fs), k), fs)
             for k in (1, 2, 3)]
    plain = tmp_path / "plain.parquet"
    base = ["--features", "stats", "--workers", "1"]
    assert main(["extract", *map(str, files), *base, "-o", str(plain)]) == 0
    capsys.readouterr()
    # issue 14: "where-expression 'layer <= 2' is not a condition on each row"
    assert main(["train", str(plain), "--train-where", "layer <= 2", "-o",
                 str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert "uses the column 'layer', which is empty in plain.parquet" in err
    assert "--meta-from-name" in err and err.count("\n") == 1
    assert main(["train", str(plain), "--train-where", "layr <= 2", "-o",
                 str(tmp_path / "m.json")]) == 2
    assert "did you mean 'layer'?" in capsys.readouterr().err
    (tmp_path / "wear.csv").write_text("file,wear_um\nT1_L1_R1.csv,50\nT1_L3_R1.csv,250\n")
    named = tmp_path / "named.parquet"
    assert main(["extract", *map(str, files), *base, "-o", str(named), "--meta-from-name",
                 "{tool}_L{layer}_R{round}.csv", "--wear-log", str(tmp_path / "wear.csv")]) == 0
    from toolwatch.features import read_features

    meta, _, _ = read_features(named)
    assert list(meta.groupby("layer")["wear"].first().fillna(-1)) == [50.0, -1.0, 250.0]
    assert main(["train", str(named), "--train-where", "layer <= 2", "--window", "3",
                 "--no-arl", "-o", str(tmp_path / "m.json")]) == 0


def test_identify_fits_the_model_the_extractor_fits(tmp_path, capsys):
    # issue 14: identify fitted at the file's full rate on the whole file (free-run
    # NMSE 0.91 against the extractor's); now it pre-processes as the extractor does
    from scipy.signal import butter, lfilter, sosfilt

    from toolwatch.narx import NarxModel
    from toolwatch.preprocess import Preprocessor

    fs = 10_000.0
    rng = np.random.default_rng(5)
    u = sosfilt(butter(4, 800.0, fs=fs, output="sos"), rng.standard_normal(int(3 * fs)))
    lin = lfilter([0.0, 0.05], [1.0, -0.95], u)
    y = lin + 0.05 * lin**2 + 0.01 * rng.standard_normal(u.size)
    path = _csv(tmp_path / "r.csv", u, y, fs)
    out = tmp_path / "model.json"
    assert main(["identify", str(path), "--input", "spindle", "--output", "base",
                 "--segment", "1", "--length", "1", "--every", "1", "--lags", "2", "2",
                 "--degree", "2", "--terms", "5", "-o", str(out)]) == 0
    model = NarxModel.from_json(out)
    # the default model rate for 10 kHz (the CSV's time column gives 10 kHz to ~1e-13)
    assert model.fs == pytest.approx(2560.0, rel=1e-9)
    # independent route: snapshot 1 decimated by the preprocessor, identified directly
    from toolwatch.io import read
    from toolwatch.narx import identify

    with read(path) as rec:  # the file's samples and rate, as identify read them
        seg = rec.segment(1, 1.0, 1.0)
    pre = Preprocessor(detrend="linear", target_fs=2560.0).apply(seg.u, seg.y, seg.fs)
    direct = identify(pre.u, pre.y, fs=pre.fs, ny=2, nu=2, degree=2, max_terms=5)
    assert model.term_names == direct.term_names
    np.testing.assert_allclose(model.coef, direct.coef, rtol=1e-9, atol=1e-12)
    assert model.to_dict()["lambda"] == direct.to_dict()["lambda"]
    capsys.readouterr()


def test_info_json_is_strict_json(tmp_path, capsys):
    # issue 14: `info --json` printed "rms": Infinity for a 1e200 spike
    fs = 250.0
    u, y = _noise(int(10 * fs))
    y[100] = 1e200
    path = _csv(tmp_path / "spike.csv", u, y, fs)
    main(["info", str(path), "--json"])
    text = capsys.readouterr().out
    doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    rms = [c["rms"] for c in doc["channels"]]
    # either finite (an RMS that does not overflow) or null and listed: never Infinity
    assert all(r is not None for r in rms) or doc.get("nonfinite_as_null"), doc


def test_info_says_what_the_extract_defaults_make_of_the_rate(tmp_path, capsys):
    slow = _csv(tmp_path / "slow.csv", *_noise(2500), 250.0)
    fast = _csv(tmp_path / "fast.csv", *_noise(20_000), 10_000.0)
    assert main(["info", str(slow)]) == 0
    assert ("extract defaults: model rate 250 Hz; the paper's band 167-177 Hz (orders 1-3) "
            "does not fit: give --band F1 F2 with 3 x F2 < 100 Hz") in capsys.readouterr().out
    assert main(["info", str(fast)]) == 0
    assert "model rate 2560 Hz; the paper's band 167-177 Hz (orders 1-3) fits" in \
        capsys.readouterr().out
