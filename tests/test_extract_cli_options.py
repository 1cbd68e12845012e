"""`toolwatch extract` flags for the NOFRF extractor: structure per life, amplitude, log
features, channel scaling, lags/degree/terms/band/orders/model rate; bad values exit 2."""

import json

import numpy as np
import pytest
from nptdms import ChannelObject, RootObject, TdmsWriter

from toolwatch.cli import main
from toolwatch.features import from_config, read_features, read_features_config
from toolwatch.narx import ModelStructure, NarxModel, Term

FS = 2560.0


def _write(path, seed, sens=100.0):
    model = NarxModel([Term((1,)), Term((2,)), Term((), (1,)), Term((), (1, 2))],
                      [1.2, -0.5, 0.6, 0.2], fs=FS)
    rng = np.random.default_rng(seed)
    u = 0.2 * rng.standard_normal(int(3 * FS))
    y = model.simulate(u) + 1e-3 * rng.standard_normal(u.size)
    props = {"wf_increment": 1.0 / FS, "unit_string": "V", "sensitivity_mV_per_g": sens}
    with TdmsWriter(str(path)) as w:
        w.write_segment([RootObject(properties={"tool": "T1", "layer": 1 + seed % 2,
                                                "round": 1}),
                         ChannelObject("acc", "spindle", u * sens / 1000, properties=props),
                         ChannelObject("acc", "base", y * sens / 1000, properties=props)])
    return path


@pytest.fixture
def files(tmp_path):
    return [str(_write(tmp_path / f"r{i}.tdms", i)) for i in range(2)]


BASE = ["--length", "1", "--every", "1", "--workers", "1", "--model-rate", "2560",
        "--lags", "2", "2", "--degree", "2", "--terms", "4", "--orders", "2"]


def test_life_structure_log_and_metadata_scaling_from_flags(files, tmp_path, capsys):
    table = tmp_path / "f.parquet"
    code = main(["extract", *files, "-o", str(table), *BASE, "--structure", "life",
                 "--train-where", "layer <= 1", "--log", "--scaling", "metadata",
                 "--amplitude-fraction", "0.5", "--json"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_failed"] == 0 and summary["n_extracted"] == 6
    doc = read_features_config(table)
    config = doc["config"]
    assert config["structure"] == "life" and config["log"] and config["scaling"] == "metadata"
    assert config["identify"] == {"ny": 2, "nu": 2, "degree": 2, "max_terms": 4}
    assert config["amplitude_fraction"] == 0.5
    saved = ModelStructure.from_json(tmp_path / "f.structure.json")
    assert ModelStructure.from_dict(config["model_structure"]) == saved
    assert saved.info["n_snapshots"] == 3  # layer 1: the first file's three snapshots
    assert set(saved.terms) == {Term((1,)), Term((2,)), Term((), (1,)), Term((), (1, 2))}
    meta, X, names = read_features(table)
    assert names[0] == "log10G1@167Hz" and names[-1] == "log10G2@354Hz"
    assert np.all(np.isfinite(X))
    np.testing.assert_allclose(meta["scale_u"], 0.1)
    assert (meta["excitation_amplitude"] > 0).all()
    # the stored config rebuilds the extractor (as the monitor file will)
    assert from_config(config).to_config() == config


def test_structure_file_and_bad_flags_exit_2(files, tmp_path, capsys):
    wrong = ModelStructure(terms=(Term((1,)), Term((), (1,))), fs=FS, ny=4, nu=4, degree=3)
    wrong.to_json(tmp_path / "s.json")
    out = str(tmp_path / "g.parquet")
    cases = [
        (["--structure-file", str(tmp_path / "s.json")], "does not match the extractor"),
        (["--amplitude", "0"], "excitation amplitude (--amplitude) must be > 0"),
        (["--amplitude", "loud"], "amplitude (--amplitude) must be 'operating', 'paper'"),
        (["--scaling", "1,x"], "scaling (--scaling) must be none, metadata or SU,SY"),
        (["--structure", "tool"], "structure (--structure) must be 'segment' or 'life'"),
        (["--train-where", "layer <= 1"], "use it with --structure life"),
    ]
    for extra, message in cases:
        assert main(["extract", *files, "-o", out, *BASE, *extra]) == 2, extra
        assert message in capsys.readouterr().err, extra
    assert main(["extract", *files, "-o", out, "--features", "stats", "--log"]) == 2
    assert "apply to the NOFRF features only" in capsys.readouterr().err
