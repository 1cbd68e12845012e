"""The study takes the extractor configuration and the snapshot cutting of `extract`.

Issue 14: "`extract` and `study` expose no band, orders, target rate, excitation
amplitude, lags, degree or term count; `study` has no `--length/--every`."
"""

from __future__ import annotations

import pytest

from toolwatch.cli import main
from toolwatch.extract import ExtractConfig
from toolwatch.study import load_study, run_study


def _one_error_line(err: str) -> str:
    assert "Traceback" not in err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def test_band_that_cannot_fit_is_refused_before_anything_is_written(experiment, tmp_path,
                                                                    capsys):
    out = tmp_path / "o"
    # recordings at 2000 Hz: model rate 2000 Hz, order 3 of 300-310 Hz reaches 930 Hz > 800
    code = main(["study", str(experiment), "-o", str(out), "--band", "300", "310",
                 "--workers", "1", "--no-report"])
    err = _one_error_line(capsys.readouterr().err)
    assert code == 2
    assert "the order-3 band of --band 300 310 reaches 930 Hz" in err
    assert not out.exists()


def test_config_file_with_a_wrong_key_names_the_nearest(experiment, tmp_path, capsys):
    cfg = tmp_path / "extract.toml"
    cfg.write_text("bnad = [60, 64]\n")
    code = main(["study", str(experiment), "-o", str(tmp_path / "o"), "--config", str(cfg),
                 "--workers", "1", "--no-report"])
    err = _one_error_line(capsys.readouterr().err)
    assert code == 2 and "unknown key 'bnad'; did you mean 'band'?" in err


def test_study_flags_make_one_config(experiment, tmp_path, capsys, monkeypatch):
    import toolwatch.study
    from toolwatch._errors import ToolwatchError

    seen = {}

    def fake_run_study(manifest, out, **kw):
        seen.update(kw)
        raise ToolwatchError("stop here")

    monkeypatch.setattr(toolwatch.study, "run_study", fake_run_study)
    cfg = tmp_path / "extract.toml"
    cfg.write_text("every = 3.0\norders = 2\n")  # flags override the file's keys
    code = main(["study", str(experiment), "-o", str(tmp_path / "o"), "--config", str(cfg),
                 "--every", "2", "--length", "1.5", "--band", "60", "64", "--lags", "2", "3",
                 "--terms", "7", "--model-rate", "1000", "--strict", "--workers", "1"])
    assert code == 2 and capsys.readouterr().err == "error: stop here\n"
    config = seen["config"]
    assert isinstance(config, ExtractConfig)
    assert (config.every, config.length, config.orders, config.band, config.lags,
            config.terms, config.model_rate) == (2.0, 1.5, 2, (60.0, 64.0), (2, 3), 7, 1000.0)
    assert seen["strict"] is True


def test_config_cuts_the_snapshots(experiment, tmp_path):
    from test_run_study import CHARTS, EXTRACTORS

    result = run_study(experiment, tmp_path / "o", feature_sets=("stats",),
                       extractors=EXTRACTORS, charts=CHARTS,
                       config=ExtractConfig(features="stats", every=2.0, length=1.5))
    # 12-s recordings: snapshots of 1.5 s starting every 2 s -> 6 per round cut
    table = result.features["stats"]
    assert len(table) == 2 * 9 * 6
    assert sorted(set(table["time"])) == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
    back = load_study(tmp_path / "o")
    assert (back.config["extraction"]["every"], back.config["extraction"]["length"]) == \
        (2.0, 1.5)


@pytest.mark.slow
def test_nofrf_flags_reach_the_extractor(experiment, tmp_path):
    charts = {"nofrf": {"features": "nofrf", "label": "NOFRF", "table": "paper",
                        "chart": "t2", "pca": True, "window": 5, "limit": "kde",
                        "alpha": 0.01, "run_length": 3, "arl": False}}
    result = run_study(experiment, tmp_path / "o", feature_sets=("nofrf",), charts=charts,
                       config=ExtractConfig(orders=2, terms=6, lags=(2, 2), every=5.0))
    stored = result.config["extractors"]["nofrf"]
    assert stored["preprocess"]["target_fs"] == 2000.0  # adapted: the recordings' rate
    assert stored["identify"] == {"ny": 2, "nu": 2, "max_terms": 6}
    assert stored["orders"] == 2
    names = [c for c in result.features["nofrf"].columns if c.startswith("G")]
    assert len(names) == 41 + 81  # |G1| on 167-177 Hz and |G2| on 334-354 Hz at 0.25 Hz
