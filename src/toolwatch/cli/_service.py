"""``watch``: score the segment files a DAQ writes into a folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from toolwatch._errors import FileFormatError, ToolwatchError
from toolwatch.cli._common import (
    ConfigOpt,
    EveryOpt,
    FsOpt,
    InputOpt,
    LengthOpt,
    OutputOpt,
    app,
    console,
    err_console,
    json_text,
)
from toolwatch.cli._storage import _open_storage


@app.command()
def watch(
    directory: Path = typer.Argument(..., help="Folder the DAQ writes segment files into."),
    monitor: Path = typer.Option(..., "--monitor", help="Trained monitor file."),
    tool: str = typer.Option(
        None, help="Tool id of the segments [the monitor file's training tool, else T1]."),
    machine: str = typer.Option("local", help="Machine name."),
    operation: str = typer.Option("default", help="Operation name."),
    db: str = typer.Option(None, "--db", help="SQLAlchemy URL [default: DIR/toolwatch.db]."),
    config: ConfigOpt = None,
    length: LengthOpt = None,
    every: EveryOpt = None,
    input_ch: InputOpt = None,
    output_ch: OutputOpt = None,
    fs: FsOpt = None,
    extractor: str = typer.Option(
        None, help="Override of the monitor file's extractor: JSON of the keys of "
                   "docs/extract.md or a stored extractor config."),
    once: bool = typer.Option(False, help="Score the files already there, then exit."),
    json_out: bool = typer.Option(False, "--json", help="One JSON line per segment."),
) -> None:
    """Score the recordings written into DIR with a trained monitor, like the service does.

    Each file is cut into the snapshots the monitor was trained on (its length, every and
    channels; --length/--every/--input/--output/--config override them) and every snapshot
    is scored; a monitor file without a segmentation scores each .npy or .tdms file as one
    segment.
    """
    import time

    from toolwatch.service import FolderWatcher, default_url, watch_setup
    from toolwatch.service._watcher import result_line

    if not directory.is_dir():
        raise FileFormatError(f"{directory} is not a folder; give the folder the DAQ writes "
                              "segment files into")
    try:
        monitor_text = monitor.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError(f"{monitor} is not a monitor JSON file; give the file written "
                              "by 'toolwatch train'") from None
    reading, cut, extractor_config = _watch_settings(
        monitor_text, config, extractor,
        {"length": length, "every": every, "input": input_ch, "output": output_ch, "fs": fs})
    tool = tool or _trained_tool(monitor_text) or "T1"
    url = db or default_url(directory)
    engine, _ = watch_setup(_open_storage(url), machine, tool, operation, monitor_text,
                            extractor_config)

    def show(item: Any) -> None:
        line = result_line(item)
        if json_out:
            typer.echo(json_text(line))
        elif "error" in line:
            err_console.print(f"{line['segment_id']}: error: {line['error']}", highlight=False)
        else:
            stat = "learning" if line["statistic"] is None else (
                f"T2 {line['statistic']:.4g} limit {line['limit']:.4g} run {line['run']}")
            console.print(f"{line['segment_id']}: {stat}{'  ALARM' if line['alarm'] else ''}",
                          highlight=False)

    watcher = FolderWatcher(engine, directory, machine, tool, operation, fs=reading.fs,
                            on_result=show, length=reading.length if cut else None,
                            every=reading.every if cut else None, channels=reading.channels)
    if once:
        watcher.score_existing()
        return
    err_console.print(f"watching {directory} (database {url}); Ctrl-C to stop", highlight=False)
    with watcher:
        while True:
            time.sleep(1.0)


def _watch_settings(monitor_text: str, config: Path | None, extractor: str | None,
                    flags: dict[str, Any]) -> tuple[Any, bool, dict[str, Any] | None]:
    """How to read the files, whether to cut them, and the extractor override.

    The monitor file's extraction, then the --config file's keys, then the flags; the
    files are cut into snapshots when one of them gives a length or spacing. The
    override is None where the monitor file's extractor is used.
    """
    from toolwatch.extract import ExtractConfig, extractor_from_mapping
    from toolwatch.extract._config import READING_KEYS, config_keys
    from toolwatch.service._watcher import monitor_extraction

    keys: dict[str, Any] = {}
    stored = monitor_extraction(monitor_text) or {}
    for key in ("length", "every", "fs"):
        if stored.get(key) is not None:
            keys[key] = stored[key]
    if stored.get("channels"):
        keys["input"], keys["output"] = stored["channels"]
    from_file = config_keys(config) if config is not None else {}
    keys.update({k: v for k, v in from_file.items() if k in READING_KEYS})
    keys.update({k: v for k, v in flags.items() if v is not None})
    reading = ExtractConfig.from_mapping(
        {k: v for k, v in keys.items() if k in READING_KEYS}, source="the reading options")
    override: dict[str, Any] | None = None
    if extractor:
        try:
            given = json.loads(extractor)
        except json.JSONDecodeError as exc:
            raise ToolwatchError(f"--extractor is not JSON ({exc.msg}); give the extractor "
                                 "configuration, e.g. '{\"features\": \"stats\"}'") from None
        override = extractor_from_mapping(given, fs=reading.fs).to_config()
    elif any(k not in READING_KEYS for k in from_file):
        cfg = ExtractConfig.from_mapping(from_file, source=config.name if config else "")
        override = cfg.extractor(_model_rate_hint(monitor_text, reading.fs)).to_config()
    if override is not None:
        _check_feature_count(monitor_text, override)
    return reading, any(k in keys for k in ("length", "every")), override


def _trained_tool(monitor_text: str) -> str | None:
    """The tool a monitor file was trained on (``extra.tool``), if it names one."""
    try:
        tool = (json.loads(monitor_text).get("extra") or {}).get("tool")
    except (AttributeError, json.JSONDecodeError):
        return None
    return None if tool is None else str(tool)


def _model_rate_hint(monitor_text: str, fs: float | None) -> float:
    """The rate an override extractor is built for: --fs, or the monitor's model rate."""
    if fs is not None:
        return float(fs)
    try:
        stored = json.loads(monitor_text).get("extractor") or {}
        return float(stored["preprocess"]["target_fs"])
    except (AttributeError, KeyError, TypeError, ValueError, json.JSONDecodeError):
        return 2560.0


def _check_feature_count(monitor_text: str, extractor: dict[str, Any]) -> None:
    from toolwatch.features import from_config

    try:
        n_trained = int(json.loads(monitor_text)["n_features_in"])
    except (KeyError, TypeError, ValueError, json.JSONDecodeError):
        return  # not a monitor file: registering it gives the reason
    n = len(from_config(extractor).names)
    if n != n_trained:
        raise ToolwatchError(f"the extractor override gives {n} features, the monitor was "
                             f"trained on {n_trained}; drop the override (the monitor file "
                             "names its extractor) or train a monitor on these features")
