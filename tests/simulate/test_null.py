"""Null experiment (wear held constant) and counterfactual (wear frozen after a layer)."""

from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest

from toolwatch._errors import ToolwatchError
from toolwatch.cli import main
from toolwatch.simulate import MillingConfig, round_conditions, simulate_experiment, wear_curve

POSITIONS = [(1, 1, 1), (1, 2, 6), (2, 4, 3), (3, 6, 6)]


@pytest.mark.parametrize(("tool", "layer", "rnd"), POSITIONS)
def test_constant_wear_holds_vb_and_keeps_every_nuisance(tool, layer, rnd):
    base = MillingConfig()
    null = base.replace(wear_constant_um=180.0)
    a = round_conditions(base, tool, layer, rnd, snapshots=5)
    b = round_conditions(null, tool, layer, rnd, snapshots=5)
    np.testing.assert_array_equal(b.vb_um, np.full(5, 180.0))
    assert b.vb_end_um == 180.0
    # the nuisances are those of the wearing life, draw for draw
    assert (b.workpiece, b.material_factor, b.coolant_pct, b.force_factor) == (
        a.workpiece, a.material_factor, a.coolant_pct, a.force_factor)
    np.testing.assert_array_equal(a.runout_um, b.runout_um)
    assert a.sensitivity_mv_g == b.sensitivity_mv_g


@pytest.mark.parametrize("after", [1, 2, 5])
def test_frozen_wear_follows_the_curve_then_stays(after):
    cfg = MillingConfig(wear_freeze_after_layer=after)
    top = wear_curve(2, float(after * 6))
    for layer in range(1, 7):
        for rnd in (1, 6):
            c = round_conditions(cfg, 2, layer, rnd, snapshots=4)
            done = (layer - 1) * 6 + rnd - 1
            if layer <= after:
                free = round_conditions(MillingConfig(), 2, layer, rnd, snapshots=4)
                np.testing.assert_array_equal(c.vb_um, free.vb_um)
                assert c.vb_end_um == pytest.approx(float(wear_curve(2, done + 1.0)))
            else:
                np.testing.assert_allclose(c.vb_um, top, rtol=0, atol=1e-12)
                assert c.vb_end_um == pytest.approx(float(top))


def test_wear_override_is_part_of_the_cache_key():
    hashes = {MillingConfig().config_hash(),
              MillingConfig(wear_constant_um=100.0).config_hash(),
              MillingConfig(wear_constant_um=100.5).config_hash(),
              MillingConfig(wear_freeze_after_layer=2).config_hash(),
              MillingConfig(wear_freeze_after_layer=3).config_hash()}
    assert len(hashes) == 5


@pytest.mark.parametrize(("changes", "match"), [
    ({"wear_constant_um": -1.0}, "constant wear must be a finite, non-negative"),
    ({"wear_constant_um": math.nan}, "constant wear must be a finite, non-negative"),
    ({"wear_constant_um": math.inf}, "constant wear must be a finite, non-negative"),
    ({"wear_constant_um": True}, "constant wear must be a finite, non-negative"),
    ({"wear_freeze_after_layer": 0}, r"freeze layer must be 1\.\.6"),
    ({"wear_freeze_after_layer": 7}, r"freeze layer must be 1\.\.6"),
    ({"wear_freeze_after_layer": 2.0}, r"freeze layer must be 1\.\.6"),
    ({"wear_constant_um": 150.0, "wear_freeze_after_layer": 2}, "not both"),
])
def test_bad_wear_override(changes, match):
    with pytest.raises(ToolwatchError, match=match):
        MillingConfig(**changes)


def test_bad_experiment_wear_options(tmp_path):
    with pytest.raises(ToolwatchError, match="not both"):
        simulate_experiment(tmp_path, constant_wear_um=100.0, freeze_wear_after=1)
    with pytest.raises(ToolwatchError, match=r"freeze layer must be 1\.\.3 \(the layers"):
        simulate_experiment(tmp_path, layers=3, freeze_wear_after=4)
    with pytest.raises(ToolwatchError, match="constant wear must be"):
        simulate_experiment(tmp_path, constant_wear_um=-5.0)
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_cli_constant_and_frozen_wear(tmp_path, capsys):
    code = main(["simulate", str(tmp_path / "null"), "--tools", "1", "--layers", "2",
                 "--rounds", "1", "--snapshots", "1", "--quick", "--constant-wear", "150"])
    assert code == 0
    with (tmp_path / "null" / "manifest.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["wear_um"]) for r in rows] == [150.0, 150.0]
    for argv, reason in (
            (["--constant-wear", "-3"], "constant wear must be a finite, non-negative"),
            (["--constant-wear", "nan"], "constant wear must be a finite, non-negative"),
            (["--layers", "2", "--freeze-wear-after", "3"], r"freeze layer must be 1..2"),
            (["--constant-wear", "100", "--freeze-wear-after", "1"], "not both")):
        capsys.readouterr()
        assert main(["simulate", str(tmp_path / "bad"), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1
        assert re.search(reason, err), err


def test_cache_key_covers_version_and_source(tmp_path, monkeypatch):
    import hashlib

    from toolwatch.simulate import _config

    cfg = MillingConfig()
    key = cfg.config_hash()
    # the source hash recomputed here from the files themselves
    folder = tmp_path / "simulate"
    folder.mkdir()
    digest = hashlib.sha256()
    for path in sorted(_config.Path(_config.__file__).parent.glob("*.py")):
        (folder / path.name).write_bytes(path.read_bytes())
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    assert _config.source_hash() == digest.hexdigest() == _config.source_hash(folder)
    # a modified wear law (one changed constant in the source) is a different simulator
    wear = folder / "_wear.py"
    wear.write_text(wear.read_text() + "\nACCEL_POWER = 5.0\n")
    changed = _config.source_hash(folder)
    assert changed != digest.hexdigest()
    monkeypatch.setattr(_config, "_package_source_hash", lambda: changed)
    assert cfg.config_hash() != key
    monkeypatch.undo()
    assert cfg.config_hash() == key
    monkeypatch.setattr(_config, "SIMULATOR_VERSION", _config.SIMULATOR_VERSION + 1)
    assert cfg.config_hash() != key


def test_a_changed_law_does_not_reuse_the_cache(tmp_path, monkeypatch):
    from nptdms import TdmsFile

    from toolwatch.simulate import _config

    simulate_experiment(tmp_path, tools=1, layers=1, rounds=1, snapshots=1, quick=True)
    path = tmp_path / "T1_L1_R1.tdms"
    before = TdmsFile.read(path).properties["config_hash"]
    monkeypatch.setattr(_config, "_package_source_hash", lambda: "another simulator")
    simulate_experiment(tmp_path, tools=1, layers=1, rounds=1, snapshots=1, quick=True)
    after = TdmsFile.read(path).properties["config_hash"]
    assert after != before and after == MillingConfig(snapshot_s=0.25).config_hash()
