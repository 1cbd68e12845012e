"""docs/walkthrough.md, run as written: user recordings with no toolwatch metadata.

The files are written with the formats' own libraries (npTDMS, soundfile, h5py, csv):
a 10 kHz TDMS tool life named ``{tool}_L{layer}_R{round}.tdms`` with a wear log, a
1 kHz WAV tool life with a manifest, a 250 Hz CSV, and an HDF5 round cut dropped into
a watched folder. Every ``$ toolwatch ...`` line of the walkthrough's ``console`` blocks
is run in order; a command followed by an ``error:`` line must exit 2 with that reason
(text up to a ``...``), every other one must exit 0.
"""

from __future__ import annotations

import csv
import glob
import json
import re
import shlex
from pathlib import Path

import h5py
import numpy as np
import pytest
import soundfile as sf
from nptdms import ChannelObject, TdmsWriter
from scipy.signal import lfilter

from toolwatch.cli import main

DOC = Path(__file__).resolve().parents[1] / "docs" / "walkthrough.md"


def _signals(rng, fs, seconds, tpf, vb):
    """Spindle u: the tooth passing frequency, its harmonic and noise; base y: a
    resonant path with a quadratic part that grows with the flank wear vb (µm)."""
    t = np.arange(int(round(seconds * fs))) / fs
    u = 0.2 * (np.sin(2 * np.pi * tpf * t) + 0.4 * np.sin(4 * np.pi * tpf * t + 0.3)
               + 0.5 * rng.standard_normal(t.size))
    lin = lfilter([0.0, 0.6, 0.25], [1.0, -0.5, 0.1], u)
    y = lin + (0.05 + 0.0004 * vb) * lin**2 + 0.004 * rng.standard_normal(t.size)
    return u, y


def _write_folder(root: Path) -> None:
    rng = np.random.default_rng(14)
    rec = root / "recordings"
    rec.mkdir()
    (root / "incoming").mkdir()
    wear = [("file", "wear_um")]
    for k, (layer, rnd) in enumerate([(1, 1), (1, 2), (2, 1), (2, 2), (3, 1), (3, 2)]):
        vb = 60.0 + 45.0 * k
        u, y = _signals(rng, 10_000.0, 2.0, 172.4, vb)
        name = f"T1_L{layer}_R{rnd}.tdms"
        props = {"wf_increment": 1e-4, "unit_string": "V"}
        with TdmsWriter(str(rec / name)) as w:
            w.write_segment([ChannelObject("accel", "spindle", u, properties=props),
                             ChannelObject("accel", "base", y, properties=props)])
        wear.append((f"recordings/{name}", f"{vb:g}"))
    with (root / "wear.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(wear)
    # the next round cut, as another DAQ program writes it: HDF5, a rate attribute
    u, y = _signals(rng, 10_000.0, 2.0, 172.4, 340.0)
    with h5py.File(root / "incoming" / "T1_L3_R3.h5", "w") as f:
        group = f.create_group("accel")
        group.attrs["fs"] = 10_000.0
        group.create_dataset("spindle", data=u)
        group.create_dataset("base", data=y)
    manifest = [("file", "tool", "layer", "round", "wear_um", "operator")]
    for k, word in enumerate(["first", "second", "third", "fourth"]):
        u, y = _signals(rng, 1000.0, 2.0, 42.0, 80.0 + 60.0 * k)
        sf.write(rec / f"T2_{word}.wav", np.column_stack([u, y]), 1000, subtype="FLOAT")
        manifest.append((f"recordings/T2_{word}.wav", "T2", str(1 + k // 2),
                         str(1 + k % 2), f"{80 + 60 * k}", "Ann" if k < 2 else "Bo"))
    with (root / "t2_manifest.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(manifest)
    fs, seconds = 250.0, 300.0
    u, y = _signals(rng, fs, seconds, 20.0, 100.0)
    with (root / "recordings" / "mill_250hz.csv").open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(("time", "spindle", "base"))
        out.writerows(zip(np.round(np.arange(u.size) / fs, 6), u, y, strict=True))
    toml = re.search(r"```toml\n(.*?)```", DOC.read_text(), re.S)
    assert toml is not None, "the walkthrough shows extract.toml"
    (root / "extract.toml").write_text(toml.group(1))


def _commands() -> list[tuple[list[str], str | None]]:
    """The walkthrough's commands, each with the error line it must give (or None)."""
    steps: list[tuple[list[str], str | None]] = []
    for block in re.findall(r"```console\n(.*?)```", DOC.read_text(), re.S):
        for line in block.splitlines():
            if line.startswith("$ toolwatch "):
                steps.append((shlex.split(line[len("$ toolwatch "):]), None))
            elif line.startswith("error: ") and steps:
                steps[-1] = (steps[-1][0], line)
    return steps


def _expand(argv: list[str]) -> list[str]:
    out: list[str] = []
    for a in argv:
        out += sorted(glob.glob(a)) if "*" in a else [a]
    if out[0] == "extract":
        out.append("--workers=1")
    return out


@pytest.mark.slow
def test_the_walkthrough_runs_as_written(tmp_path, monkeypatch, capsys):
    _write_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    steps = _commands()
    assert len(steps) >= 12
    outputs = {}
    for argv, error in steps:
        code = main(_expand(argv))
        out = capsys.readouterr()
        if error is None:
            assert code == 0, (argv, out.err)
        else:
            assert code == 2, (argv, out.err)
            assert out.err.count("\n") == 1 and "Traceback" not in out.err, out.err
            expected = error.split("...")[0]
            assert out.err.startswith(expected), (expected, out.err)
        outputs[" ".join(argv)] = out
    # T1: tool, layer, round from the names, the wear from the log, in every row
    from toolwatch.features import read_features, read_features_config

    meta, X, names = read_features(tmp_path / "t1.parquet")
    assert len(meta) == 24 and (meta["status"] == "ok").all() and np.isfinite(X).all()
    assert set(meta["tool"]) == {"T1"} and sorted(set(meta["layer"])) == [1, 2, 3]
    by_file = meta.groupby(meta["file"].map(lambda f: Path(f).name))["wear"].first()
    assert by_file["T1_L1_R1.tdms"] == 60.0 and by_file["T1_L3_R2.tdms"] == 285.0
    doc = read_features_config(tmp_path / "t1.parquet")
    assert doc["config"]["preprocess"]["target_fs"] == 2560.0  # adapted to 10 kHz
    # ... and said (issue 14: "a 10 kHz recording is accepted silently")
    t1_out = next(o.out for a, o in outputs.items() if a.startswith("extract recordings/T1"))
    assert "features: NOFRF orders 1-3 on 167-177 Hz (243 values), model rate 2560 Hz" \
        in t1_out
    assert doc["extraction"] == {"channels": ["spindle", "base"], "fs": None,
                                 "length": 0.5, "every": 0.5}
    # the monitor file carries the extractor and the segmentation of its table
    monitor = json.loads((tmp_path / "t1.monitor.json").read_text())
    assert monitor["extractor"] == doc["config"]
    assert monitor["extraction"] == doc["extraction"]
    # T2 at 1 kHz: model rate 1000 Hz, the manifest's columns in the table
    meta2, _, names2 = read_features(tmp_path / "t2.parquet")
    config2 = read_features_config(tmp_path / "t2.parquet")["config"]
    assert config2["preprocess"]["target_fs"] == 1000.0 and names2[0] == "G1@40Hz"
    assert list(meta2["operator"][meta2["segment"] == 0]) == ["Ann", "Ann", "Bo", "Bo"]
    assert sorted(set(meta2["wear"])) == [80.0, 140.0, 200.0, 260.0]
    t2 = json.loads(outputs["monitor t2.monitor.json t2.parquet --json"].out)
    assert len(t2["points"]) == 8  # layer 2: two files of four snapshots
    # the 250 Hz CSV: refused as NOFRF before any table was written, fine as statistics
    meta3, X3, _ = read_features(tmp_path / "mill.parquet")
    assert len(meta3) == 60 and np.isfinite(X3).all()
    # monitor on a recording: its four snapshots scored, as watch scores them below
    points = [line for line in outputs[
        "monitor t1.monitor.json incoming/T1_L3_R3.h5 --points"].out.splitlines()
        if re.match(r"\s+\d+\s", line)]
    assert len(points) == 4, points
    # watch: the HDF5 round cut cut into the training snapshots, each scored
    lines = [json.loads(line) for line in outputs[
        "watch incoming --monitor t1.monitor.json --once --json"].out.splitlines()]
    assert [line["segment_id"] for line in lines] == [f"T1_L3_R3.h5#{k}" for k in range(4)]
    assert all(line.get("statistic") is not None for line in lines), lines
    assert {line["tool"] for line in lines} == {"T1"}  # the monitor file's training tool
    # the same snapshots and features by both routes: the same statistics
    printed = [float(re.search(r"([-+0-9.eE]+)\s+(?:above)?\s*run \d+$", p).group(1))
               for p in points]
    np.testing.assert_allclose(printed, [line["statistic"] for line in lines], rtol=1e-4)
