"""A study's results on disk: ``save_study`` and ``load_study`` (``study.json`` and tables)."""

from __future__ import annotations

import json
import platform
from importlib import metadata
from pathlib import Path

import pandas as pd

from toolwatch.features import read_features, write_features
from toolwatch.study._extract import META_COLUMNS
from toolwatch.study._table import alternatives_table
from toolwatch.study._types import ChartTrace, Skipped, StudyResult

FORMAT = "toolwatch.study/1"


def software_versions() -> dict[str, str]:
    """Versions of Python and of the libraries the study's numbers depend on."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("toolwatch", "numpy", "scipy", "pandas", "scikit-learn", "numba",
                 "matplotlib", "pyarrow", "npTDMS"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def save_study(result: StudyResult, out_dir: str | Path, *, tables: bool = True) -> Path:
    """Write a study's results to ``out_dir`` (the inverse of :func:`load_study`).

    Files: ``features_<set>.parquet``, ``charts.parquet`` (every chart point),
    ``table_ii.csv``, ``alarms.csv``, ``manifest.csv`` and ``study.json``
    (configuration, timings, versions, gaps, alarm points). ``tables=False`` rewrites
    only ``study.json``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if tables:
        for name, frame in result.features.items():
            feats = frame.drop(columns=list(META_COLUMNS))
            write_features(out / f"features_{name}.parquet", frame[list(META_COLUMNS)],
                           feats.to_numpy(dtype=float), list(feats.columns),
                           result.config["extractors"].get(name),
                           extraction=result.config["extraction"])
        chart_rows = [trace.rows.assign(tool=trace.tool, chart=trace.chart,
                                        features=trace.features)
                      for trace in result.charts.values()]
        if chart_rows:
            pd.concat(chart_rows, ignore_index=True).to_parquet(out / "charts.parquet",
                                                                index=False)
        result.table.to_csv(out / "table_ii.csv", index=False)
        if result.alternatives.columns.empty:  # a result built by hand: derive it
            result.alternatives = alternatives_table(
                result.alarms, result.manifest, result.config.get("charts", {}),
                float(result.config.get("wear_threshold_um", 300.0)),
                skipped=result.skipped)
        result.alternatives.to_csv(out / "alternatives.csv", index=False)
        result.alarms.to_csv(out / "alarms.csv", index=False)
        result.manifest.to_csv(out / "manifest.csv", index=False)
    doc = {"format": FORMAT, "config": result.config, "timings": result.timings,
           "versions": result.versions, "gaps": result.gaps, "warnings": result.warnings,
           "skipped": [s.to_dict() for s in result.skipped],
           "charts": [{"tool": t.tool, "chart": t.chart, "features": t.features,
                       "alarm": t.alarm, "arl0": t.arl0, "arl0_censored": t.arl0_censored,
                       "notes": t.notes}
                      for t in result.charts.values()]}
    (out / "study.json").write_text(json.dumps(doc, indent=2, default=str))
    result.out_dir = out
    return out


def load_study(out_dir: str | Path) -> StudyResult:
    """Read back what :func:`save_study` wrote.

    Raises
    ------
    FileFormatError
        ``out_dir`` holds no study results.
    """
    from toolwatch._errors import FileFormatError

    out = Path(out_dir)
    doc_path = out / "study.json"
    if not doc_path.is_file():
        raise FileFormatError(f"{out} holds no study results (no study.json); run "
                              "'toolwatch study MANIFEST --out DIR' or 'toolwatch demo' first")
    try:
        doc = json.loads(doc_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{doc_path} is not valid JSON ({exc}); rerun the study") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FileFormatError(f"{doc_path} has format {found!r}, expected "
                              f"{FORMAT!r}; rerun the study with this version")
    features = {p.stem.removeprefix("features_"): _read_table(p)
                for p in sorted(out.glob("features_*.parquet"))}
    charts: dict[tuple[str, str], ChartTrace] = {}
    points = (pd.read_parquet(out / "charts.parquet") if (out / "charts.parquet").is_file()
              else pd.DataFrame(columns=["tool", "chart"]))
    for entry in doc["charts"]:
        sel = points[(points["tool"].astype(str) == str(entry["tool"]))
                     & (points["chart"] == entry["chart"])]
        rows = sel.drop(columns=["tool", "chart", "features"]).reset_index(drop=True)
        charts[(str(entry["tool"]), entry["chart"])] = ChartTrace(
            str(entry["tool"]), entry["chart"], entry["features"], rows, entry["alarm"],
            entry["arl0"], list(entry.get("notes", [])), bool(entry.get("arl0_censored")))
    manifest = pd.read_csv(out / "manifest.csv", dtype={"tool": str})
    alarms = _read_alarms(out / "alarms.csv")
    skipped = [Skipped.from_dict(d) for d in doc.get("skipped", [])]
    alt_path = out / "alternatives.csv"
    alternatives = (pd.read_csv(alt_path, dtype=str, keep_default_na=False)
                    if alt_path.is_file() else
                    alternatives_table(alarms, manifest, doc["config"].get("charts", {}),
                                       float(doc["config"].get("wear_threshold_um", 300.0)),
                                       skipped=skipped))
    return StudyResult(manifest=manifest, features=features, charts=charts,
                       table=pd.read_csv(out / "table_ii.csv", dtype=str,
                                         keep_default_na=False),
                       alarms=alarms,
                       gaps=list(doc["gaps"]), timings=dict(doc["timings"]),
                       config=dict(doc["config"]), versions=dict(doc["versions"]),
                       out_dir=out, warnings=list(doc.get("warnings", [])),
                       skipped=skipped, alternatives=alternatives)


def _read_table(path: Path) -> pd.DataFrame:
    meta, x, names = read_features(path)
    ok = (meta["status"].astype(str) == "ok").to_numpy()
    if "warnings" not in meta.columns:  # tables written before warnings were recorded
        meta["warnings"] = pd.Series([None] * len(meta), dtype="string")
    meta = meta.loc[ok, list(META_COLUMNS)].astype({"tool": str, "layer": int, "round": int,
                                                   "segment": int, "file": str})
    return pd.concat([meta.reset_index(drop=True), pd.DataFrame(x[ok], columns=names)],
                     axis=1)


def _read_alarms(path: Path) -> pd.DataFrame:
    text = ["tool", "alarm_round", "vb_round", "first_monitor_round"]
    alarms = pd.read_csv(path, dtype=dict.fromkeys(text, str))
    alarms[text] = alarms[text].fillna("")
    return alarms
