"""One conformance test of the CLI contract, run over every ``toolwatch`` subcommand.

The contract (DESIGN.md, "Interfaces"): ``--help`` for every subcommand; exit code 0 on
success; 2 on bad input with exactly one ``error: ...`` line on stderr and no traceback
(``toolwatch --debug CMD`` shows it); 1 with one line suggesting ``--debug`` on an
internal error; ``--json`` output that parses. Like MNE's shared reader test, each
command is one row of :data:`CASES`; the small valid inputs are real files written with
the project's own Python API (TDMS via npTDMS, a NARX model JSON, a Parquet feature
table, a monitor JSON, a study results folder, a SQLite database).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from string import Template

import numpy as np
import pytest
import typer.main
from nptdms import ChannelObject, TdmsWriter
from scipy.signal import lfilter

from toolwatch import __version__
from toolwatch.cli import app, main

FS = 2000.0
TEXT = "these are notes about the cut, not a recording\nsecond line\n"
SMALL_CHARTS = {
    "stats": {"features": "stats", "label": "signal features", "table": True, "chart": "t2",
              "pca": False, "window": 5, "limit": "kde", "alpha": 0.01, "run_length": 3,
              "arl": False},
}


@dataclass(frozen=True)
class Case:
    """One subcommand: the options its help must name and argv templates for each check.

    Templates use ``$name`` for the paths of the :func:`inputs` fixture and ``$out`` for a
    fresh folder of the test. ``bad`` pairs a regex of the expected message with argv
    whose option value is unusable.
    """

    options: tuple[str, ...]
    missing: tuple[tuple[str, ...], ...] = ()
    wrong: tuple[tuple[str, ...], ...] = ()
    bad: tuple[tuple[str, tuple[str, ...]], ...] = ()
    json: tuple[str, ...] | None = None
    json_lines: bool = False
    why_no_json: str = field(default="", compare=False)
    breaches: dict[int, str] = field(default_factory=dict, compare=False)


REC = ("--input", "spindle", "--output", "base")
CASES: dict[str, Case] = {
    "kernels": Case(("--build", "--json"), json=("kernels", "--json")),
    "info": Case(
        ("--input", "--output", "--fs", "--length", "--every", "--json"),
        missing=(("info", "$missing.tdms"),),
        wrong=(("info", "$text"), ("info", "$fake_tdms"), ("info", "$fake_npz")),
        bad=(("output 'base' has 100 NaN value", ("info", "$nan_rec", "--fs", "2000")),),
        json=("info", "$rec", "--length", "1", "--every", "1", "--json")),
    "identify": Case(
        ("--input", "--output", "--model", "--fs", "--ny", "--nu", "--degree", "--max-terms",
         "--criterion", "--err-tol", "--lambda", "--config", "--model-rate", "--segment",
         "--json"),
        missing=(("identify", "$missing.tdms", *REC),),
        wrong=(("identify", "$text", *REC), ("identify", "$fake_tdms", *REC)),
        bad=(("y has 100 NaN", ("identify", "$nan_rec", *REC, "--fs", "2000")),),
        json=("identify", "$rec", *REC, "--ny", "2", "--nu", "2", "--degree", "2",
              "--max-terms", "4", "--lambda", "1e-8", "--json")),
    "nofrf": Case(
        ("--band", "--orders", "--duration", "--amplitude", "--resolution", "--full", "--json",
         "--output", "--plot"),
        missing=(("nofrf", "$missing.json"),),
        wrong=(("nofrf", "$text"), ("nofrf", "$fake_json"), ("nofrf", "$table"),
               ("nofrf", "$monitor")),
        bad=(("--plot .*cannot write '.xyz' figures", ("nofrf", "$model", "--plot",
                                                       "$out/g.xyz")),),
        json=("nofrf", "$model", "--duration", "1", "--json")),
    "extract": Case(
        ("--table", "--input", "--output", "--fs", "--length", "--every", "--features",
         "--workers", "--scheduler", "--dask-local", "--overwrite", "--config", "--manifest",
         "--meta-from-name", "--wear-log", "--max-failed", "--json"),
        missing=(("extract", "$missing.tdms", "-o", "$out/f.parquet"),
                 ("extract", "$rec", "$missing.tdms", "-o", "$out/f.parquet")),
        wrong=(("extract", "$text", "-o", "$out/f.parquet"),
               ("extract", "$fake_tdms", "-o", "$out/f.parquet")),
        json=("extract", "$rec", "-o", "$out/f.parquet", "--features", "stats",
              "--every", "2", "--workers", "1", "--json")),
    "train": Case(
        ("--train-where", "--out", "--tool", "--chart", "--no-pca", "--components", "--window",
         "--limit", "--alpha", "--run-length", "--arl", "--json"),
        missing=(("train", "$missing.parquet", "--train-where", "time < 40"),),
        wrong=(("train", "$text", "--train-where", "time < 40"),
               ("train", "$fake_parquet", "--train-where", "time < 40"),
               ("train", "$model", "--train-where", "time < 40")),
        json=("train", "$table", "--train-where", "time < 40", "-o", "$out/m.json", "--json")),
    "monitor": Case(
        ("--where", "--tool", "--png", "--points", "--json"),
        missing=(("monitor", "$missing.json", "$table"), ("monitor", "$monitor",
                                                         "$missing.parquet")),
        wrong=(("monitor", "$text", "$table"), ("monitor", "$model", "$table"),
               ("monitor", "$table", "$table"),
               ("monitor", "$monitor", "$fake_parquet"), ("monitor", "$monitor", "$text")),
        bad=(("--png .*cannot write 'chart' figures", ("monitor", "$monitor", "$table",
                                                       "--png", "$out/chart")),
             ("--heatmap .*cannot write '.htm' figures", ("monitor", "$monitor", "$table",
                                                          "--heatmap", "$out/h.htm"))),
        json=("monitor", "$monitor", "$table", "--json")),
    "simulate": Case(
        ("--tools", "--layers", "--rounds", "--snapshots", "--seed", "--quick", "--workers",
         "--json"),
        wrong=(("simulate", "$text", "--tools", "1", "--layers", "1", "--rounds", "1"),),
        bad=(("layers must be 1..6", ("simulate", "$out/s", "--layers", "9")),),
        json=("simulate", "$out/sim", "--tools", "1", "--layers", "1", "--rounds", "1",
              "--snapshots", "1", "--quick", "--json")),
    "study": Case(
        ("--out", "--train-where", "--features", "--input", "--output", "--fs", "--workers",
         "--no-report", "--config", "--band", "--length", "--every", "--strict", "--json"),
        missing=(("study", "$missing.csv", "-o", "$out/r"),),
        bad=(("the order-3 band of --band 300 310 reaches 930 Hz",
              ("study", "$manifest", "-o", "$out/r", "--band", "300", "310")),),
        wrong=(("study", "$text", "-o", "$out/r"), ("study", "$fake_csv", "-o", "$out/r"),
               ("study", "$table", "-o", "$out/r"), ("study", "$manifest", "-o", "$text",
                                                      "--features", "stats")),
        json=("study", "$manifest", "-o", "$out/r", "--features", "stats", "--workers", "1",
              "--no-report", "--json")),
    "demo": Case(
        ("--out", "--cache", "--quick", "--tools", "--workers", "--json"),
        wrong=(("demo", "--quick", "--tools", "1", "--out", "$text", "--cache", "$out/c"),
               ("demo", "--quick", "--tools", "1", "--out", "$out/o", "--cache", "$text")),
        bad=(("tools must be a positive integer", ("demo", "--tools", "0", "--out", "$out/o",
                                                   "--cache", "$out/c")),),
        why_no_json="the smallest demo extracts NOFRF features of 216 snapshots (minutes); "
                    "its --json is the study's, checked here, and tests/study/test_demo.py "
                    "runs it"),
    "report": Case(
        ("--json",),
        missing=(("report", "$missing"),),
        wrong=(("report", "$text"), ("report", "$bad_results"), ("report", "$binary_results"),
               ("report", "$list_results")),
        json=("report", "$results", "--json")),
    "features-report": Case(
        ("--wear-column", "--json", "--output"),
        missing=(("features-report", "$missing.parquet"),),
        wrong=(("features-report", "$text"), ("features-report", "$fake_parquet")),
        bad=(("no 'vb' column", ("features-report", "$wear_table", "--wear-column", "vb")),),
        json=("features-report", "$wear_table", "--json")),
    "wear-train": Case(
        ("--wear-column", "--lives", "--out", "--monitor", "--where", "--components",
         "--alpha", "--log", "--coverage", "--weighting", "--limit", "--run-length", "--cv",
         "--json"),
        missing=(("wear-train", "$missing.parquet", "-o", "$out/w.json"),),
        wrong=(("wear-train", "$text", "-o", "$out/w.json"),
               ("wear-train", "$fake_parquet", "-o", "$out/w.json")),
        bad=(("wear column 'wear' is missing", ("wear-train", "$table", "-o", "$out/w.json")),
             ("two", ("wear-train", "$wear_table", "-o", "$out/w.json", "--where",
                      "tool == 'T1'"))),
        json=("wear-train", "$wear_table", "-o", "$out/w.json", "--json")),
    "wear-estimate": Case(
        ("--where", "--wear-column", "--points", "--png", "--json"),
        missing=(("wear-estimate", "$missing.json", "$wear_table"),
                 ("wear-estimate", "$wear_file", "$missing.parquet")),
        wrong=(("wear-estimate", "$text", "$wear_table"), ("wear-estimate", "$model",
                                                           "$wear_table"),
               ("wear-estimate", "$wear_file", "$text"),
               ("wear-estimate", "$wear_file", "$fake_parquet")),
        json=("wear-estimate", "$wear_file", "$wear_table", "--json")),
    "replicate": Case(
        ("--seeds", "--tools", "--quick", "--workers", "--no-grid", "--out", "--json"),
        wrong=(("replicate", "--seeds", "1", "--quick", "-o", "$text"),),
        bad=(("seeds", ("replicate", "--seeds", "0", "--quick", "-o", "$out/r")),),
        why_no_json="the smallest replication simulates and extracts two seeds of lives "
                    "(minutes); tests/study/test_replicate.py runs it and checks its JSON"),
    "serve": Case(
        ("--host", "--port", "--db", "--webhook", "--mqtt", "--mqtt-prefix", "--max-upload-mb",
         "--executor", "--dask-address", "--issue-token", "--role", "--list-tokens",
         "--revoke-token", "--read-auth", "--access-log", "--log-format", "--json"),
        missing=(("serve", "--db", "sqlite:///$missing/service.db", "--issue-token", "M1"),),
        wrong=(("serve", "--db", "sqlite:///$text", "--issue-token", "M1"),),
        bad=(("--log-format must be json or text", ("serve", "--log-format", "xml")),
             ("--role must be write or read", ("serve", "--issue-token", "M1", "--role", "boss"))),
        json=("serve", "--db", "sqlite:///$out/service.db", "--issue-token", "M1", "--json")),
    "watch": Case(
        ("--monitor", "--tool", "--machine", "--operation", "--db", "--fs", "--extractor",
         "--once", "--config", "--length", "--every", "--json"),
        missing=(("watch", "$missing", "--monitor", "$monitor", "--once"),
                 ("watch", "$segments", "--monitor", "$missing.json", "--once", "--db",
                  "sqlite:///$out/w.db")),
        wrong=(("watch", "$text", "--monitor", "$monitor", "--once"),
               ("watch", "$segments", "--monitor", "$text", "--once", "--db",
                "sqlite:///$out/w.db"),
               ("watch", "$segments", "--monitor", "$table", "--once", "--db",
                "sqlite:///$out/w.db")),
        bad=(("--extractor is not JSON", ("watch", "$segments", "--monitor", "$monitor",
                                          "--extractor", "{kind: stats", "--once", "--db",
                                          "sqlite:///$out/w.db")),),
        json=("watch", "$segments", "--monitor", "$monitor", "--extractor", "$extractor",
              "--fs", "2000", "--once", "--json", "--db", "sqlite:///$out/w.db"),
        json_lines=True),
}


def _write_tdms(path: Path, u: np.ndarray, y: np.ndarray) -> Path:
    props = {"wf_increment": 1.0 / FS, "unit_string": "g"}
    with TdmsWriter(str(path)) as writer:
        writer.write_segment([ChannelObject("vibration", "spindle", u, properties=props),
                              ChannelObject("vibration", "base", y, properties=props)])
    return path


def _signals(rng: np.random.Generator, seconds: float, gain: float = 1.0
             ) -> tuple[np.ndarray, np.ndarray]:
    """y(t) = 0.5 y(t-1) + 0.8 u(t-1) + 0.1 u(t-1) u(t-2), plus sensor noise."""
    n = int(seconds * FS)
    u = rng.standard_normal(n)
    u1, u2 = np.r_[0.0, u[:-1]], np.r_[0.0, 0.0, u[:-2]]
    y = lfilter([1.0], [1.0, -0.5], 0.8 * u1 + 0.1 * u1 * u2)
    return u, gain * y + 0.01 * rng.standard_normal(n)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Small valid inputs of every command, and files of the wrong kind."""
    from toolwatch.extract import extract_features
    from toolwatch.features import SignalStatsExtractor
    from toolwatch.monitor._tables import train_on_table
    from toolwatch.narx import identify
    from toolwatch.study import run_study

    d = tmp_path_factory.mktemp("cli_contract")
    rng = np.random.default_rng(3)
    paths: dict[str, Path] = {"missing": d / "no_such_file"}
    paths["text"] = d / "notes.txt"
    paths["text"].write_text(TEXT)
    for ext in ("tdms", "npz", "json", "parquet", "csv"):
        paths[f"fake_{ext}"] = d / f"notes.{ext}"
        paths[f"fake_{ext}"].write_text(TEXT)

    u, y = _signals(rng, 6.0)
    paths["rec"] = _write_tdms(d / "cut.tdms", u, y)
    paths["nan_rec"] = d / "gap.npz"
    y_gap = y.copy()
    y_gap[500:600] = np.nan
    np.savez(paths["nan_rec"], spindle=u, base=y_gap)
    paths["model"] = d / "model.json"
    identify(u, y, fs=FS, ny=2, nu=2, degree=2, max_terms=4, lam=1e-8).to_json(paths["model"])

    life = _write_tdms(d / "life.tdms", *_signals(rng, 60.0))
    paths["table"] = d / "features.parquet"
    extractor = SignalStatsExtractor()
    extract_features([life], paths["table"], extractor, length=1.0, every=1.0,
                     file_meta={str(life): {"tool": "T1"}})
    mon, _ = train_on_table(paths["table"], "time < 40", arl=False)
    paths["monitor"] = d / "monitor.json"
    mon.save(paths["monitor"])

    paths["segments"] = d / "segments"
    paths["segments"].mkdir()
    for k in range(2):
        np.save(paths["segments"] / f"seg{k:03d}.npy", np.vstack(_signals(rng, 1.0)))

    data = d / "rounds"
    data.mkdir()
    lines = ["file,tool,layer,round,wear_um"]
    for layer in (1, 2, 3):
        for rnd in (1, 2, 3):
            wear = 100.0 * layer + 20 * rnd
            name = f"T1_L{layer}_R{rnd}.tdms"
            _write_tdms(data / name, *_signals(rng, 32.0, gain=1 + wear / 400))
            lines.append(f"rounds/{name},T1,{layer},{rnd},{wear}")
    paths["manifest"] = d / "manifest.csv"
    paths["manifest"].write_text("\n".join(lines) + "\n")
    paths["results"] = d / "results"
    run_study(paths["manifest"], paths["results"], feature_sets=("stats",),
              extractors={"stats": extractor}, charts=SMALL_CHARTS)
    for kind, content in (("bad", TEXT.encode()), ("list", b"[1, 2]"),
                          ("binary", paths["table"].read_bytes())):
        paths[f"{kind}_results"] = d / f"{kind}_results"
        paths[f"{kind}_results"].mkdir()
        (paths[f"{kind}_results"] / "study.json").write_bytes(content)

    # two tool lives with measured wear, for the wear estimate and the features report
    wear_files, wear_meta = [], {}
    for tool in ("T1", "T2"):
        for k, wear in enumerate((80.0, 160.0, 240.0, 320.0)):
            f = _write_tdms(d / f"{tool}_{k}.tdms", *_signals(rng, 6.0, gain=1 + wear / 400))
            wear_files.append(f)
            wear_meta[str(f)] = {"tool": tool, "layer": k + 1, "round": 1, "wear": wear}
    paths["wear_table"] = d / "wear_features.parquet"
    extract_features(wear_files, paths["wear_table"], extractor, length=1.0, every=1.0,
                     file_meta=wear_meta)
    paths["wear_file"] = d / "wear.json"
    assert main(["wear-train", str(paths["wear_table"]), "-o", str(paths["wear_file"])]) == 0

    found = {k: str(v) for k, v in paths.items()}
    found["extractor"] = json.dumps(extractor.to_config())
    return found


def _argv(template: tuple[str, ...], inputs: dict[str, str], out: Path) -> list[str]:
    return [Template(a).substitute(inputs, out=str(out)) for a in template]


def _assert_one_error_line(code: int, err: str, expected_code: int = 2) -> None:
    assert code == expected_code, err
    assert "Traceback" not in err
    assert err.startswith("error: ") and err.endswith("\n"), repr(err)
    assert err.count("\n") == 1, f"several lines on stderr: {err!r}"


def _commands() -> dict[str, object]:
    group = typer.main.get_command(app)
    return dict(group.commands)  # type: ignore[attr-defined]


def test_every_subcommand_has_a_case() -> None:
    assert set(_commands()) == set(CASES)
    for name, case in CASES.items():
        assert "--json" in case.options, name
        assert (case.json is None) == bool(case.why_no_json), name


@pytest.mark.parametrize("name", sorted(CASES))
def test_help(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([name, "--help"]) == 0
    text = capsys.readouterr().out
    assert f"Usage: toolwatch {name}" in text
    declared = {opt for p in _commands()[name].params  # type: ignore[attr-defined]
                for opt in p.opts if opt.startswith("--")}
    for option in set(CASES[name].options) | declared:
        assert option in text, f"{name} --help does not mention {option}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_usage_error_is_one_line(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    code = main([name, "--no-such-option"])
    err = capsys.readouterr().err
    _assert_one_error_line(code, err)
    assert f"No such option: --no-such-option; see 'toolwatch {name} --help'" in err


def test_bad_option_type_is_one_line(inputs: dict[str, str],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["nofrf", inputs["model"], "--orders", "three"])
    err = capsys.readouterr().err
    _assert_one_error_line(code, err)
    assert re.match(r"error: Invalid value for '--orders'.*; see 'toolwatch nofrf --help'", err)


def _cases(kind: str) -> list[object]:
    """``(name, argv)`` of every case; a breach known but not yet fixed is a strict xfail."""
    return [pytest.param(name, argv, id=f"{name}-{i}", marks=[
                pytest.mark.xfail(strict=True, reason=case.breaches[i])]
                if kind == "wrong" and i in case.breaches else [])
            for name, case in sorted(CASES.items())
            for i, argv in enumerate(getattr(case, kind))]


@pytest.mark.parametrize("name, template", _cases("missing"))
def test_missing_input_exits_2(name: str, template: tuple[str, ...], inputs: dict[str, str],
                               tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(_argv(template, inputs, tmp_path))
    _assert_one_error_line(code, capsys.readouterr().err)


@pytest.mark.parametrize("name, template", _cases("wrong"))
def test_wrong_kind_of_file_exits_2(name: str, template: tuple[str, ...],
                                    inputs: dict[str, str], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    code = main(_argv(template, inputs, tmp_path))
    _assert_one_error_line(code, capsys.readouterr().err)


#: Commands whose smallest run takes seconds (ARL estimation of the default charts).
SLOW_JSON = {"study", "train"}


@pytest.mark.parametrize("name, message, template", [
    pytest.param(name, message, argv, id=f"{name}-{i}")
    for name, case in sorted(CASES.items()) for i, (message, argv) in enumerate(case.bad)])
def test_bad_option_value_exits_2(name: str, message: str, template: tuple[str, ...],
                                  inputs: dict[str, str], tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    code = main(_argv(template, inputs, tmp_path))
    err = capsys.readouterr().err
    _assert_one_error_line(code, err)
    assert re.search(message, err), err
    assert not any(tmp_path.iterdir()), "bad input must be refused before writing anything"


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=[pytest.mark.slow] if n in SLOW_JSON else [])
    for n, c in sorted(CASES.items()) if c.json is not None])
def test_json_output_parses(name: str, inputs: dict[str, str], tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    case = CASES[name]
    assert case.json is not None
    code = main(_argv(case.json, inputs, tmp_path))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    if case.json_lines:
        docs = [json.loads(line) for line in captured.out.splitlines() if line.strip()]
        assert len(docs) == 2 and all("error" not in d for d in docs), docs
    else:
        docs = [json.loads(captured.out)]
    assert all(isinstance(d, dict) and d for d in docs)


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"toolwatch {__version__}\n"


def test_internal_error_exits_1_with_one_line(inputs: dict[str, str],
                                              monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    import toolwatch.io

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("a bug\nover two lines")

    monkeypatch.setattr(toolwatch.io, "describe", broken)
    code = main(["info", inputs["rec"]])
    err = capsys.readouterr().err
    _assert_one_error_line(code, err, expected_code=1)
    assert "internal error (RuntimeError: a bug over two lines)" in err
    assert "--debug" in err
    with pytest.raises(RuntimeError, match="a bug"):
        main(["--debug", "info", inputs["rec"]])


def test_debug_raises_the_bad_input_error(inputs: dict[str, str]) -> None:
    from toolwatch._errors import FileFormatError

    with pytest.raises(FileFormatError, match="no such file"):
        main(["--debug", "info", inputs["missing"] + ".tdms"])


def _console_script() -> str:
    script = Path(sys.executable).with_name("toolwatch")
    assert script.is_file(), f"console script not installed at {script}"
    return str(script)


@pytest.mark.slow
def test_console_script(inputs: dict[str, str]) -> None:
    exe = _console_script()

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([exe, *args], capture_output=True, text=True, timeout=120)

    version = run("--version")
    assert version.returncode == 0 and version.stdout == f"toolwatch {__version__}\n"
    helped = run("identify", "--help")
    assert helped.returncode == 0 and "--max-terms" in helped.stdout
    missing = run("info", inputs["missing"] + ".tdms")
    _assert_one_error_line(missing.returncode, missing.stderr)
    assert "no such file" in missing.stderr
    wrong = run("info", inputs["fake_tdms"])
    _assert_one_error_line(wrong.returncode, wrong.stderr)
    shown = run("--debug", "info", inputs["missing"] + ".tdms")
    assert shown.returncode == 1 and "Traceback" in shown.stderr
    assert "FileFormatError: no such file" in shown.stderr
    listed = run("info", inputs["rec"], "--json")
    assert listed.returncode == 0, listed.stderr
    assert {c["name"] for c in json.loads(listed.stdout)["channels"]} >= {
        "vibration/spindle", "vibration/base"}
