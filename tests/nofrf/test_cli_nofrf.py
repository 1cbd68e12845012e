"""The ``toolwatch nofrf`` command: outputs, and bad input as exit code 2 with one line."""

import csv
import json

import numpy as np
import pytest

from toolwatch.cli import main
from toolwatch.narx import NarxModel, Term
from toolwatch.nofrf import Excitation, nofrf


def _model(tmp_path, **overrides):
    terms = [Term((1,)), Term((2,)), Term((), (1,)), Term((1, 1)), Term((1,), (1, 2))]
    model = NarxModel(terms, [1.5, -0.81, 0.5, 1e-3, 2e-4], fs=2560.0)
    data = model.to_dict() | overrides
    path = tmp_path / "model.json"
    path.write_text(json.dumps(data))
    return model, path


def test_json_output_csv_and_plot(tmp_path, capsys):
    model, path = _model(tmp_path)
    rc = main(["nofrf", str(path), "--band", "167", "177", "--orders", "3", "--json",
               "-o", str(tmp_path / "g.csv"), "--plot", str(tmp_path / "g.png"),
               "--amplitude", "0.01"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    doc = json.loads(out.out)
    assert [len(o["freqs"]) for o in doc["orders"]] == [41, 81, 121]
    assert doc["resolution"] == 0.25 and doc["zero_padding"] == 5120 and doc["converges"]
    expected = nofrf(model, Excitation.paper(2560.0).scaled(1e-3), orders=3)
    np.testing.assert_allclose(doc["orders"][2]["magnitude"], expected[3].magnitude, rtol=1e-9)
    with (tmp_path / "g.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 243 and rows[41]["order"] == "2" and float(rows[41]["freq_hz"]) == 334
    g = complex(float(rows[0]["G_real"]), float(rows[0]["G_imag"]))
    assert g == pytest.approx(expected[1].G[0], rel=1e-12)
    assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_text_output_and_divergence_warning(tmp_path, capsys):
    _, path = _model(tmp_path)
    assert main(["nofrf", str(path)]) == 0
    out = capsys.readouterr()
    assert "G3: 121 bins on 501-531 Hz" in out.out and "0.25 Hz" in out.out
    assert "warning: the Volterra series does not converge" in out.err
    assert "||y_3|| / ||y_2|| =" in out.err


@pytest.mark.parametrize(
    ("args", "overrides", "message"),
    [
        (["--orders", "0"], {}, "orders must be >= 1"),
        (["--band", "177", "167"], {}, r"band \[177, 167\] Hz is empty"),
        (["--band", "1200", "1300"], {}, r"must lie inside \(0, fs/2\) = \(0, 1280\) Hz"),
        (["--band", "430", "440"], {}, "order-3 harmonic band .* beyond the Nyquist"),
        ([], {"format": "sysidentpy"}, "not a toolwatch NARX model"),
        ([], {"terms": [{"coef": 0.1, "y_lags": [], "u_lags": []},
                        {"coef": 1.0, "y_lags": [], "u_lags": [1]}]},
         "constant term .* zero equilibrium"),
        ([], {"terms": [{"coef": 1.2, "y_lags": [1], "u_lags": []},
                        {"coef": 1.0, "y_lags": [], "u_lags": [1]}]}, "unstable"),
        (["-o", "g.xlsx"], {}, "use a .json or .csv file"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, overrides, message):
    _, path = _model(tmp_path, **overrides)
    args = [a if a != "g.xlsx" else str(tmp_path / a) for a in args]
    assert main(["nofrf", str(path), *args, "--amplitude", "0.01"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert __import__("re").search(message, err), err


def test_missing_model_file(tmp_path, capsys):
    assert main(["nofrf", str(tmp_path / "nope.json")]) == 2
    assert "model file not found" in capsys.readouterr().err


def test_convergence_check_orders_default_two_beyond_and_the_flag(tmp_path, capsys):
    model, path = _model(tmp_path)
    assert main(["nofrf", str(path), "--orders", "2", "--amplitude", "0.01", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["convergence_orders"] == 4 and len(doc["convergence_ratios"]) == 3
    direct = nofrf(model, Excitation.sinc(167, 177, 2560.0, amplitude=0.01, resolution=0.25),
                   orders=4, check_orders=4)
    norms = [np.linalg.norm(o.y_n) for o in direct.orders]
    np.testing.assert_allclose(doc["convergence_ratios"],
                               [norms[1] / norms[0], norms[2] / norms[1], norms[3] / norms[2]],
                               rtol=1e-9)
    assert main(["nofrf", str(path), "--orders", "2", "--check-orders", "2",
                 "--amplitude", "0.01", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["convergence_orders"] == 2
