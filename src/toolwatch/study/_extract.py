"""Feature tables of a study, by the batch extraction of :mod:`toolwatch.extract`."""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import DataError
from toolwatch.features import FeatureExtractor, NofrfExtractor, read_features
from toolwatch.narx import ModelStructure
from toolwatch.study._manifest import round_label

logger = logging.getLogger(__name__)

#: Metadata columns of the study's feature tables, before the feature columns (those of
#: :data:`toolwatch.features.META_COLUMNS` that a study fills; ``wear`` is VB in µm), and
#: ``warnings``: what the extractor warned about on that segment (null when nothing).
META_COLUMNS = ("tool", "layer", "round", "segment", "time", "wear", "file", "warnings")


def extraction_config(length: float, every: float, channels: Sequence[str] | None,
                      fs: float | None) -> dict[str, Any]:
    """How the segments were cut, in the form the batch extraction stores with a table."""
    return {"channels": None if channels is None else [str(c) for c in channels],
            "fs": None if fs is None else float(fs),
            "length": float(length), "every": float(every)}


def study_extractors(config: Any, feature_sets: Sequence[str], files: Sequence[str]
                     ) -> dict[str, FeatureExtractor]:
    """The study's extractors from one :class:`toolwatch.extract.ExtractConfig`.

    ``nofrf``: the configuration's NOFRF extractor, its model rate chosen for the lowest
    sampling rate among ``files`` (a band that cannot fit is a one-line
    :class:`DataError` here, before any extraction); ``stats``: the 8 statistics of its
    ``stats_channel``. Other names are left out (the study then names them unknown).
    """
    from toolwatch.features import SignalStatsExtractor

    out: dict[str, FeatureExtractor] = {}
    if "nofrf" in feature_sets:
        nofrf = config if config.features == "nofrf" else config.updated(features="nofrf")
        out["nofrf"] = nofrf.extractor_for_files(list(files))
    if "stats" in feature_sets:
        out["stats"] = SignalStatsExtractor(channel=config.stats_channel)
    return out


def extract_features(
    manifest: pd.DataFrame,
    extractors: Mapping[str, FeatureExtractor],
    *,
    work_dir: str | Path | None = None,
    length: float = 1.0,
    every: float = 5.0,
    channels: Sequence[str] | None = None,
    fs: float | None = None,
    executor: Any = None,
    progress: Callable[[str, int, int], None] | None = None,
    train_where: str | None = None,
    structures: Mapping[str, Mapping[str, ModelStructure]] | None = None,
) -> tuple[dict[str, pd.DataFrame], list[str], dict[str, float], list[str]]:
    """Feature table of every feature set over all round cuts of ``manifest``.

    One run of :func:`toolwatch.extract.extract_features` over the manifest's files
    computes every feature set from a single read of each snapshot, in the executor's
    workers (resumable: a table left in ``work_dir`` by an earlier run with the same
    configuration is reused, segment by segment and set by set). Segments that failed
    (reader validation, extractor error) are left out of the returned tables and
    reported.

    Parameters
    ----------
    manifest : DataFrame
        As returned by :func:`read_manifest`.
    extractors : mapping of str to FeatureExtractor
        Feature set name -> extractor (e.g. ``{"nofrf": NofrfExtractor(), "stats": ...}``).
    work_dir : str or Path, optional
        Where the batch tables ``features_<set>.parquet`` go; a temporary folder if None.
    length, every : float
        Snapshot length and spacing in seconds (paper: a 1-s snapshot every 5 s).
    channels, fs : optional
        Passed to :func:`toolwatch.io.read` (input and output channel names; sampling
        rate for formats that do not store it).
    executor : toolwatch.parallel.Executor, optional
        Runs the extraction; serial in this process by default.
    progress : callable, optional
        ``progress(stage, done, total)`` in snapshots, stage ``"features (<sets>)"``.
    train_where : str, optional
        The study's training condition. Needed for a NOFRF extractor with
        ``structure="life"`` and no terms yet: each tool's terms are selected from that
        tool's training segments (:func:`select_tool_structures`) before its snapshots
        are extracted, one batch table ``features_<set>_<tool>.parquet`` per tool.
    structures : mapping, optional
        ``{set: {tool: ModelStructure}}`` already selected (skips the selection).

    Returns
    -------
    tables : dict of str to DataFrame
        Per feature set one row per usable segment: :data:`META_COLUMNS` then the
        extractor's feature names, ordered by tool, layer, round and segment.
    gaps : list of str
        Round cuts without a usable segment and segments left out, with the reasons.
    seconds : dict of str to float
        Wall-clock seconds of the extraction, ``{"features": ...}`` (all sets together).
    warnings : list of str
        Per feature set and warning category, how many segments the extractor warned
        about (:func:`toolwatch.extract.warning_summary`), e.g. ``"nofrf features: 1987 of
        3240 segments: Volterra series not converging at the excitation amplitude, ratio
        up to 1.9e+03"``.

    With per-life structures, each such table's ``attrs["structures"]`` holds
    ``{tool: ModelStructure.to_dict()}``.
    """
    from toolwatch.extract import extract_features as batch_extract

    files = list(manifest["file"])
    file_meta = {r.file: {"tool": r.tool, "layer": int(r.layer), "round": int(r["round"]),
                          "wear": float(r.wear_um)} for _, r in manifest.iterrows()}
    tables: dict[str, pd.DataFrame] = {}
    gaps: list[str] = []
    warned: list[str] = []
    stage = f"features ({', '.join(extractors)})"

    def _progress(done: int, total: int) -> None:
        if progress is not None:
            progress(stage, done, total)

    with tempfile.TemporaryDirectory(prefix="toolwatch-study-") as tmp:
        folder = Path(work_dir) if work_dir is not None else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        life = [n for n, ex in extractors.items() if _needs_structure(ex)]
        chosen: dict[str, dict[str, ModelStructure]] = {}
        if life:
            chosen = _structures_for(manifest, extractors, life, structures, train_where,
                                     progress=progress,
                                     length=length, every=every, channels=channels, fs=fs)
        plain = {n: ex for n, ex in extractors.items() if n not in life}
        runs: list[tuple[list[str], dict[str, Path], dict[str, FeatureExtractor],
                         pd.DataFrame]] = []
        if plain:
            runs.append((files, {n: folder / f"features_{n}.parquet" for n in plain}, plain,
                         manifest))
        for tool in dict.fromkeys(manifest["tool"]) if life else ():
            mine = manifest[manifest["tool"] == tool]
            tag = _file_tag(str(tool))
            runs.append((list(mine["file"]),
                         {n: folder / f"features_{n}_{tag}.parquet" for n in life},
                         {n: _with(extractors[n], chosen[n][str(tool)]) for n in life}, mine))
        parts: dict[str, list[pd.DataFrame]] = {}
        elapsed = 0.0
        for run_files, outputs, run_extractors, run_manifest in runs:
            summaries = batch_extract(run_files, outputs, run_extractors, channels=channels,
                                      fs=fs, length=length, every=every, executor=executor,
                                      progress=_progress, file_meta=file_meta)
            elapsed += max((s.elapsed for s in summaries.values()), default=0.0)
            for name, summary in summaries.items():
                meta, x, names = read_features(summary.output)
                table, set_gaps = _study_table(meta, x, names, run_manifest, name)
                parts.setdefault(name, []).append(table)
                gaps += set_gaps
                warned += [f"{name} features: {line}" for line in summary.warnings]
        for name in extractors:
            table = pd.concat(parts[name], ignore_index=True)
            table = table.sort_values(["tool", "layer", "round", "segment"], kind="stable")
            tables[name] = table.reset_index(drop=True)
            if name in life:
                tables[name].attrs["structures"] = {t: st.to_dict()
                                                    for t, st in chosen[name].items()}
    seconds = {"features": elapsed}
    for gap in gaps:
        logger.warning(gap)
    for line in warned:
        logger.info(line)
    return tables, gaps, seconds, warned


def _study_table(meta: pd.DataFrame, x: np.ndarray, names: list[str], manifest: pd.DataFrame,
                 name: str) -> tuple[pd.DataFrame, list[str]]:
    """Usable rows of one batch table, labelled from the manifest, and the gaps."""
    by_file = {str(Path(f).resolve()): r for f, r in zip(manifest["file"],
                                                          manifest.itertuples(), strict=True)}
    files = meta["file"].astype(str).to_numpy()
    status = meta["status"].astype(str).to_numpy()
    errors = meta["error"].astype(object).to_numpy()
    keep = np.zeros(len(meta), dtype=bool)
    gaps = []
    for file, r in by_file.items():
        mine = files == file
        ok = mine & (status == "ok")
        where = f"{r.tool} {round_label(r.layer, r.round)}"
        bad = np.flatnonzero(mine & ~ok)
        first = str(errors[bad[0]]) if bad.size else "the recording holds no snapshot"
        if not ok.any():
            gaps.append(f"{where}: no usable segment for the {name} features ({first})")
        elif bad.size:
            gaps.append(f"{where}: {bad.size} of {int(mine.sum())} segments left out of the "
                        f"{name} features (first: {first})")
        keep |= ok
    rows = meta[keep].reset_index(drop=True)
    labels = pd.DataFrame([by_file[f] for f in rows["file"].astype(str)])
    table = pd.DataFrame({
        "tool": labels["tool"].astype(str) if len(rows) else pd.Series(dtype=str),
        "layer": labels["layer"].astype(int) if len(rows) else pd.Series(dtype=int),
        "round": labels["round"].astype(int) if len(rows) else pd.Series(dtype=int),
        "segment": rows["segment"].astype(int),
        "time": rows["time"].astype(float),
        "wear": labels["wear_um"].astype(float) if len(rows) else pd.Series(dtype=float),
        "file": rows["file"].astype(str),
        "warnings": (rows["warnings"].astype("string") if "warnings" in rows.columns
                     else pd.Series([None] * len(rows), dtype="string")),
    })
    table = pd.concat([table, pd.DataFrame(x[keep], columns=names)], axis=1)
    table = table.sort_values(["tool", "layer", "round", "segment"], kind="stable")
    return table.reset_index(drop=True), gaps


def _needs_structure(extractor: FeatureExtractor) -> bool:
    return (isinstance(extractor, NofrfExtractor) and extractor.structure == "life"
            and extractor.model_structure is None)


def _with(extractor: FeatureExtractor, structure: ModelStructure) -> FeatureExtractor:
    assert isinstance(extractor, NofrfExtractor)
    return extractor.with_structure(structure)


def _file_tag(tool: str) -> str:
    """A tool name made safe for a file name."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in tool) or "tool"


def _structures_for(
    manifest: pd.DataFrame, extractors: Mapping[str, FeatureExtractor], life: list[str],
    given: Mapping[str, Mapping[str, ModelStructure]] | None, train_where: str | None, *,
    length: float, every: float, channels: Sequence[str] | None, fs: float | None,
    progress: Callable[[str, int, int], None] | None = None,
) -> dict[str, dict[str, ModelStructure]]:
    """Per life-structure feature set, each tool's structure: given, or selected now."""
    out: dict[str, dict[str, ModelStructure]] = {}
    tools = [str(t) for t in dict.fromkeys(manifest["tool"])]
    for name in life:
        have = {str(k): ModelStructure.from_dict(v)
                for k, v in ((given or {}).get(name) or {}).items()}
        missing = [t for t in tools if t not in have]
        if missing and train_where is None:
            raise DataError(f"the {name} features use structure='life': give train_where (the "
                            "training condition) so each tool's terms are selected from its "
                            "training segments, or pass the structures")
        ex = extractors[name]
        assert isinstance(ex, NofrfExtractor)
        stage = f"model structures ({name}, per tool)"
        for i, tool in enumerate(missing):
            if progress is not None:
                progress(stage, i, len(missing))
            have |= select_tool_structures(manifest[manifest["tool"].astype(str) == tool],
                                           ex, str(train_where), length=length, every=every,
                                           channels=channels, fs=fs)
        if missing and progress is not None:
            progress(stage, len(missing), len(missing))
        out[name] = have
    return out


def select_tool_structures(
    manifest: pd.DataFrame,
    extractor: NofrfExtractor,
    train_where: str,
    *,
    length: float = 1.0,
    every: float = 5.0,
    channels: Sequence[str] | None = None,
    fs: float | None = None,
) -> dict[str, ModelStructure]:
    """Each tool's model structure, selected from its training snapshots.

    Parameters
    ----------
    manifest : DataFrame
        As returned by :func:`read_manifest`.
    extractor : NofrfExtractor
        The extractor the structures are for (see :func:`toolwatch.features.select_structure`).
    train_where : str
        Condition on ``tool, layer, round, segment, time, wear, file`` (``time`` is
        ``segment * every`` s) selecting the training snapshots, as in :func:`run_study`.
    length, every, channels, fs
        The snapshots, as the extraction cuts them.

    Returns
    -------
    dict of str to ModelStructure
        Per tool; snapshots that fail the readers' validation are left out.
    """
    from toolwatch.extract import channel_properties
    from toolwatch.features import select_structure
    from toolwatch.io import read

    out: dict[str, ModelStructure] = {}
    for tool, rows in manifest.groupby(manifest["tool"].astype(str), sort=False):
        picked: list[tuple[str, int]] = []
        for r in rows.itertuples():
            with read(r.file, channels=channels, fs=fs) as rec:
                n = rec.n_segments(length, every)
            cand = pd.DataFrame({"tool": tool, "layer": int(r.layer), "round": int(r.round),
                                 "segment": np.arange(n), "time": np.arange(n) * every,
                                 "wear": float(r.wear_um), "file": r.file, "warnings": None})
            try:
                mask = np.asarray(cand.eval(train_where), dtype=bool).reshape(-1)
            except Exception as exc:  # noqa: BLE001 - pandas raises many types
                raise DataError(f"train_where {train_where!r} is not a condition on the "
                                f"columns {', '.join(cand.columns)} ({exc})") from exc
            if mask.shape != (n,):
                raise DataError(f"train_where {train_where!r} does not give one true/false "
                                "per snapshot")
            picked += [(r.file, int(k)) for k in np.flatnonzero(mask)]
        if not picked:
            raise DataError(f"train_where {train_where!r} selects no snapshot of tool {tool}, "
                            "so its model structure cannot be selected; choose layers that "
                            "exist")

        def segments(chosen: list[tuple[str, int]] = picked) -> Any:
            for file in dict.fromkeys(f for f, _ in chosen):
                with read(file, channels=channels, fs=fs) as rec:
                    props = channel_properties(rec)
                    for k in (k for f, k in chosen if f == file):
                        seg = rec.segment(k, length, every)
                        if not seg.problems:
                            yield (seg.u, seg.y, seg.fs, props)

        out[tool] = select_structure(extractor, segments(),
                                     info={"tool": tool, "train_where": train_where,
                                           "n_snapshots": len(picked)})
        logger.info("tool %s: %d terms selected from %d training snapshots", tool,
                    len(out[tool].terms), len(picked))
    return out
