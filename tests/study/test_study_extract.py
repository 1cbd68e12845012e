"""Feature tables of a study: values by an independent route, gaps for unusable rounds."""

from __future__ import annotations

import numpy as np
from _study_data import FS, write_round
from nptdms import TdmsFile

from toolwatch.features import SignalStatsExtractor
from toolwatch.study import read_manifest
from toolwatch.study._extract import extract_features


def test_stats_features_equal_statistics_of_the_raw_snapshots(experiment, tmp_path):
    manifest, _ = read_manifest(experiment)
    tables, gaps, seconds, warned = extract_features(manifest, {"stats": SignalStatsExtractor()},
                                             work_dir=tmp_path / "out")
    table = tables["stats"]
    assert gaps == []
    assert len(table) == 18 * 3  # 12 s rounds: snapshots at 0, 5 and 10 s
    assert list(table.columns[:8]) == ["tool", "layer", "round", "segment", "time", "wear",
                                       "file", "warnings"]
    row = table[(table["tool"] == "T2") & (table["layer"] == 3) & (table["round"] == 1)
                & (table["segment"] == 2)].iloc[0]
    y = TdmsFile.read(row["file"])["vibration"]["base"][:]
    snap = y[int(10 * FS):int(11 * FS)]
    energy = snap**2 / np.sum(snap**2)
    expected = [snap.mean(), snap.var(), np.mean((snap - snap.mean())**3) / snap.std()**3,
                np.mean((snap - snap.mean())**4) / snap.std()**4,
                -np.sum(energy * np.log(energy)), np.median(snap), snap.max() - snap.min(),
                np.abs(snap).max() / np.sqrt(np.mean(snap**2))]
    np.testing.assert_allclose(row[SignalStatsExtractor().names].to_numpy(float), expected,
                               rtol=1e-10)
    assert row["wear"] == 320.0 and row["time"] == 10.0
    assert seconds["features"] > 0 and warned == []


def test_round_with_no_usable_segment_is_a_gap(experiment, tmp_path):
    manifest, _ = read_manifest(experiment)
    dead = manifest[(manifest["tool"] == "T1") & (manifest["layer"] == 2)
                    & (manifest["round"] == 2)]["file"].iloc[0]
    n = int(12 * FS)
    write_round(tmp_path / "data" / dead.rsplit("/", 1)[-1], np.random.default_rng(0)
                .standard_normal(n), np.zeros(n))
    short = manifest[(manifest["tool"] == "T2") & (manifest["layer"] == 1)
                     & (manifest["round"] == 1)]["file"].iloc[0]
    write_round(tmp_path / "data" / short.rsplit("/", 1)[-1], np.ones(100), np.ones(100))
    tables, gaps, _, _ = extract_features(manifest, {"stats": SignalStatsExtractor()})
    table = tables["stats"]
    assert not ((table["tool"] == "T1") & (table["layer"] == 2) & (table["round"] == 2)).any()
    assert len(table) == 16 * 3
    assert any(g.startswith("T1 L2-R2: no usable segment for the stats features") and
               "constant" in g for g in gaps)
    assert any(g.startswith("T2 L1-R1: no usable segment") and "longer than the recording" in g
               for g in gaps)


def _narx_experiment(tmp_path, fs=2560.0):
    """2 tools x 2 layers x 2 rounds at the model rate, output from a known NARX model."""
    from _study_data import write_manifest

    from toolwatch.narx import NarxModel, Term

    model = NarxModel([Term((1,)), Term((2,)), Term((), (1,)), Term((), (1, 2)),
                       Term((1,), (1,))], [1.2, -0.5, 0.6, 0.2, -0.1], fs=fs)
    rng = np.random.default_rng(3)
    rows = []
    (tmp_path / "data").mkdir()
    for tool in ("T1", "T2"):
        for layer in (1, 2):
            for rnd in (1, 2):
                u = 0.2 * rng.standard_normal(int(7 * fs))
                y = model.simulate(u) + 1e-3 * rng.standard_normal(u.size)
                name = f"{tool}_L{layer}_R{rnd}.tdms"
                write_round(tmp_path / "data" / name, u, y, fs=fs)
                rows.append({"file": f"data/{name}", "tool": tool, "layer": layer,
                             "round": rnd, "wear_um": 100.0 * layer})
    return write_manifest(tmp_path / "manifest.csv", rows)


def test_life_structure_is_selected_per_tool_from_its_training_snapshots(tmp_path):
    import pytest

    from toolwatch._errors import DataError
    from toolwatch.features import NofrfExtractor, read_features_config, select_structure
    from toolwatch.preprocess import Preprocessor
    from toolwatch.study._extract import select_tool_structures

    manifest, _ = read_manifest(_narx_experiment(tmp_path))
    ex = NofrfExtractor(preprocess=Preprocessor(detrend="linear"), structure="life",
                        identify={"ny": 2, "nu": 2, "degree": 2, "max_terms": 6})
    with pytest.raises(DataError, match="structure='life': give train_where"):
        extract_features(manifest, {"nofrf": ex})
    tables, gaps, _, _ = extract_features(manifest, {"nofrf": ex}, train_where="layer <= 1",
                                          work_dir=tmp_path / "out")
    table = tables["nofrf"]
    assert gaps == [] and len(table) == 2 * 4 * 2  # 7-s rounds: snapshots at 0 and 5 s
    structures = table.attrs["structures"]
    assert set(structures) == {"T1", "T2"}
    # independent route: the training snapshots read by hand with npTDMS, pooled
    for tool in ("T1", "T2"):
        segs = []
        for r in manifest[(manifest["tool"] == tool) & (manifest["layer"] <= 1)].itertuples():
            f = TdmsFile.read(r.file)["vibration"]
            u, y = f["spindle"][:], f["base"][:]
            segs += [(u[k:k + 2560], y[k:k + 2560], 2560.0) for k in (0, 5 * 2560)]
        ref = select_structure(ex, segs)
        assert structures[tool]["terms"] == ref.to_dict()["terms"]
        doc = read_features_config(tmp_path / "out" / f"features_nofrf_{tool}.parquet")
        assert doc["config"]["model_structure"]["terms"] == ref.to_dict()["terms"]
    direct = select_tool_structures(manifest, ex, "layer <= 1")
    assert direct["T1"].to_dict()["terms"] == structures["T1"]["terms"]
    # the per-segment convergence columns stay in the batch tables, not among the features
    assert "convergence_ratio" not in table.columns
