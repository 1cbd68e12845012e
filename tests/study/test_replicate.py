"""``toolwatch replicate --seeds 2 --quick`` end to end, resume, and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from toolwatch.cli import main
from toolwatch.study import NULL_WEAR_UM, plan_lives, replicate, replication_markdown

#: Every measure docs/study.md pre-registered, as keys of the JSON entries.
WEAR_KEYS = {"features", "chart", "lives", "lives_alarmed", "vb_at_alarm_um",
             "rounds_after_vb300", "share_in_window", "share_before_250", "share_after_320",
             "share_never"}
NULL_KEYS = {"features", "chart", "null_vb_um", "share_false_alarm", "false_alarms_per_life",
             "run_length_first", "arl0_observed", "arl0_observed_is_lower_bound",
             "arl0_plugin", "arl0_conditional", "plugin_verdict", "conditional_verdict"}
GRID_KEYS = {"features", "window", "alpha", "run_length", "scale", "pca", "train",
             "median_vb_at_alarm_um", "share_alarmed_layer3", "share_in_window",
             "share_never", "share_null_false_alarm"}
SETS = {"nofrf", "nofrf_life", "stats", "harmonics", "rms"}


@pytest.fixture(scope="module")
def replicated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict]:
    """Seed 0 first (no grid), one of its lives then left unfinished (as if the run had
    been killed during it), then ``toolwatch replicate --seeds 2 --quick`` in the same
    folder: the other seed-0 lives must be reused, the lost one and seed 1 computed."""
    out = tmp_path_factory.mktemp("replication")
    replicate(seeds=1, quick=True, out_dir=out, grid=False)
    lost = plan_lives(1, 2)[-1].name
    before = {p.parent.name: p.stat().st_mtime_ns for p in (out / "lives").glob("*/nofrf.parquet")}
    kept = pd.read_parquet(out / "lives" / lost / "stats.parquet")
    (out / "lives" / lost / "done.json").unlink()
    code = main(["replicate", "--seeds", "2", "--quick", "--workers", "2", "-o", str(out),
                 "--json"])
    assert code == 0
    first = {"lost": lost, "mtimes": before, "stats": kept}
    return out, json.loads((out / "replication.json").read_text()), first


@pytest.mark.slow
def test_quick_replication_holds_every_measure(replicated):
    out, doc, _ = replicated
    assert doc["config"]["seeds"] == 2 and doc["config"]["tools"] == 2
    lives = doc["lives"]
    assert [life["kind"] for life in lives].count("wear") == 4
    assert sorted({life["constant_wear_um"] for life in lives if life["kind"] == "null"}) == \
        list(NULL_WEAR_UM)
    charts = {"paper", "mewma"} | ({"recommended"} if doc["config"][
        "recommended_chart_available"] else set())
    assert {(e["features"], e["chart"]) for e in doc["wear"]} == {
        (s, c) for s in SETS for c in charts}
    for e in doc["wear"]:
        assert WEAR_KEYS <= set(e)
        assert set(e["vb_at_alarm_um"]) == {"n", "median", "q10", "q90"}
        shares = (e["share_in_window"] + e["share_before_250"] + e["share_after_320"]
                  + e["share_never"])
        assert shares == pytest.approx(1.0)
    assert len(doc["null"]) == len(SETS) * len(charts) * len(NULL_WEAR_UM)
    for e in doc["null"]:
        assert NULL_KEYS <= set(e)
        assert len(e["run_length_first"]) == 2  # one null life per seed and VB
        assert e["arl0_plugin"] is not None and math.isfinite(e["arl0_plugin"])
    assert doc["grid"] and GRID_KEYS <= set(doc["grid"][0])
    assert {e["features"] for e in doc["grid"]} == SETS
    scales = {e["scale"] for e in doc["grid"]}
    assert {"paper", "subgroup"} <= scales
    assert {e["features"] for e in doc["scatter"]} == {"nofrf", "nofrf_life"}
    assert {e["lives"] for e in doc["scatter"]} == {"wear", "null"}
    estimate = doc["wear_estimate"]
    assert estimate["available"], estimate  # 4 wear lives: leave one out, train on 3
    for name in SETS:
        got = estimate["sets"][name]["by_life"]
        if "error" not in got:
            assert got["median_abs_error_um"] >= 0 and 0 <= got["coverage"] <= 1
            assert 0 <= got["share_unbounded"] <= 1
        assert "by_tool" in estimate["sets"][name]  # 2 tools: an error saying so
    assert {"recommended_false_alarm_share_le_5pct", "reported_arl0_within_2x",
            "fixed_structure_scatter_ratio", "wear_estimate"} <= set(doc["done_when"])
    assert (out / "replication.png").stat().st_size > 10_000
    outcomes = pd.read_parquet(out / "outcomes.parquet")
    assert len(outcomes) == len(lives) * len(SETS) * len(charts)
    tables = replication_markdown(doc)
    # one row in the wear table, one per null VB, one in the grid table (scale "paper")
    assert tables.count("| nofrf_life | paper |") == 1 + len(NULL_WEAR_UM) + 1


@pytest.mark.slow
def test_outcomes_agree_with_the_life_tables(replicated):
    """VB at the alarm is the wear of the monitored snapshot at the alarm index."""
    out, _, _ = replicated
    outcomes = pd.read_parquet(out / "outcomes.parquet")
    for row in outcomes[outcomes["alarm"].notna()].head(10).itertuples():
        table = pd.read_parquet(out / "lives" / row.life / f"{row.features}.parquet")
        ok = table[table["status"] == "ok"].sort_values(["layer", "round", "segment"])
        monitored = ok[ok["layer"] >= 3].reset_index(drop=True)
        assert len(monitored) == row.n_monitor
        assert monitored["wear"].iloc[int(row.alarm)] == row.alarm_vb_um


@pytest.mark.slow
def test_interrupted_replication_resumes(replicated):
    out, doc, first = replicated
    lost = first["lost"]
    reused = {life["life"]: life["reused"] for life in doc["lives"]}
    seed0 = {life.name for life in plan_lives(1, 2)}
    assert {name for name, r in reused.items() if r} == seed0 - {lost}
    for name, mtime in first["mtimes"].items():
        now = (out / "lives" / name / "nofrf.parquet").stat().st_mtime_ns
        assert (now == mtime) == (name != lost)  # only the lost life was recomputed
    redone = pd.read_parquet(out / "lives" / lost / "stats.parquet")
    pd.testing.assert_frame_equal(redone, first["stats"])  # same seed, same numbers


@pytest.mark.parametrize("args, message", [
    (["replicate", "--seeds", "0", "-o", "{tmp}/r"], "seeds must be a positive integer"),
    (["replicate", "--seeds", "2", "--tools", "0", "-o", "{tmp}/r"],
     "tools must be a positive integer"),
    (["replicate", "--seeds", "1", "-o", "{tmp}/file"], "is a file"),
    (["demo", "--quick", "--constant-wear", "-5", "-o", "{tmp}/d", "--cache", "{tmp}/c"],
     "constant wear must be a finite VB"),
    (["demo", "--quick", "--constant-wear", "nan", "-o", "{tmp}/d", "--cache", "{tmp}/c"],
     "constant wear must be a finite VB"),
    (["demo", "--quick", "--freeze-wear-after", "7", "-o", "{tmp}/d", "--cache", "{tmp}/c"],
     "freeze layer must be a layer of the experiment"),
    (["demo", "--quick", "--freeze-wear-after", "0", "-o", "{tmp}/d", "--cache", "{tmp}/c"],
     "freeze layer must be a layer of the experiment"),
])
def test_bad_input_one_line_exit_2(tmp_path, capsys, args, message):
    (tmp_path / "file").write_text("not a folder")
    code = main([a.replace("{tmp}", str(tmp_path)) for a in args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "r").exists() and not (tmp_path / "c").exists()


class _Stop(Exception):
    pass


@pytest.mark.parametrize("options, folder", [
    ({"constant_wear_um": 100.0}, "constant-wear-100um"),
    ({"freeze_wear_after": 2}, "freeze-after-L2"),
    ({}, ""),
])
def test_demo_passes_the_wear_variant_to_the_simulator(tmp_path, monkeypatch, options, folder):
    import toolwatch.simulate as simulate
    from toolwatch.study import run_demo

    seen = {}

    def fake(out_dir, **kwargs):
        seen.update(kwargs, out_dir=Path(out_dir))
        raise _Stop

    monkeypatch.setattr(simulate, "simulate_experiment", fake)
    with pytest.raises(_Stop):
        run_demo(tmp_path / "out", quick=True, cache_dir=tmp_path / "cache", n_workers=1,
                 **options)
    assert seen["constant_wear_um"] == options.get("constant_wear_um")
    assert seen["freeze_wear_after"] == options.get("freeze_wear_after")
    assert seen["out_dir"] == tmp_path / "cache" / folder  # the default cache is kept


def test_in_memory_snapshots_equal_the_files_the_study_reads(tmp_path):
    """The replication's route (simulate_round in memory, cut by its layout) and the
    study's (TDMS files, read and cut by toolwatch.io) give the same snapshots."""
    import numpy as np

    from toolwatch.io import read
    from toolwatch.simulate import MillingConfig, simulate_experiment, simulate_round
    from toolwatch.study._lives import snapshots

    simulate_experiment(tmp_path, tools=1, layers=1, rounds=1, snapshots=3, quick=True)
    config = MillingConfig().replace(snapshot_s=0.25)
    u, y, fs, meta = simulate_round(config, 1, 1, 1, snapshots=3)
    mine = snapshots(u, y, fs, meta)
    with read(tmp_path / "T1_L1_R1.tdms", channels=("spindle", "base")) as rec:
        theirs = list(rec.segments(length=0.25, every=0.25))
    assert len(mine) == len(theirs) == 3
    for (us, ys), seg in zip(mine, theirs, strict=True):
        np.testing.assert_allclose(us, seg.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ys, seg.y, rtol=0, atol=1e-12)
