"""`toolwatch identify` on a real file: table, model JSON, --json, exit code 2 on bad input."""

import json

import numpy as np

from toolwatch.cli import main
from toolwatch.narx import NarxModel


def _recording(path, n=3000):
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, n)
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = 0.2 * y[t - 1] + 0.1 * y[t - 1] * u[t - 1] + 0.9 * u[t - 2] + 0.01 * rng.normal()
    np.savez(path, spindle=u, base=y)
    return u, y


def test_identify_writes_the_model_and_prints_the_table(tmp_path, capsys):
    _recording(tmp_path / "cut.npz")
    out = tmp_path / "model.json"
    code = main(["identify", str(tmp_path / "cut.npz"), "--input", "spindle", "--output", "base",
                 "--fs", "6400",
                 "--model-rate", "6400", "--detrend", "none",
                 "--ny", "2", "--nu", "2", "--degree", "2", "--criterion", "bic",
                 "-o", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    model = NarxModel.from_json(out)
    assert set(model.term_names) == {"y(t-1)", "y(t-1) u(t-1)", "u(t-2)"}
    assert model.fs == 6400.0 and model.extra["source"]["input"] == "spindle"
    for word in ("y(t-1) u(t-1)", "ERR", "lambda", "stability margin", "free-run NMSE"):
        assert word in text


def test_identify_json_output(tmp_path, capsys):
    _recording(tmp_path / "cut.npz")
    code = main(["identify", str(tmp_path / "cut.npz"), "--input", "spindle", "--output", "base",
                 "--fs", "6400",
                 "--model-rate", "6400", "--detrend", "none",
                 "--ny", "2", "--nu", "2", "--degree", "2", "--max-terms", "3",
                 "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "toolwatch.narx/1" and len(doc["terms"]) == 3
    assert {"nmse_one_step_validation", "nmse_free_run_validation"} <= set(doc["fit"])


def test_identify_bad_input_exits_2_with_one_line(tmp_path, capsys):
    _recording(tmp_path / "cut.npz")
    code = main(["identify", str(tmp_path / "cut.npz"), "--input", "spindle", "--output", "base",
                 "--fs", "6400",
        "--model-rate", "6400", "--detrend", "none", "--ny", "0"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ny must be >= 1") and err.count("\n") == 1
    code = main(["identify", str(tmp_path / "cut.npz"), "--input", "spindle", "--output", "base",
                 "--fs", "6400",
        "--model-rate", "6400", "--detrend", "none", "--lambda", "lots"])
    assert code == 2 and "--lambda must be 'auto' or a number" in capsys.readouterr().err
