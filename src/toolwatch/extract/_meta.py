"""Metadata for recordings that carry none: a manifest, the file names, a wear log.

A feature table's ``tool``, ``layer``, ``round`` and ``wear`` come from the recording's
own properties (TDMS root properties, HDF5 attributes) where it has them. A user's files
usually do not, so these give them, each overriding the one before:

- :func:`meta_from_names`: fields parsed out of the file names with a pattern such as
  ``"{tool}_L{layer}_R{round}.tdms"``;
- :func:`read_meta_manifest`: a CSV with a ``file`` column and any of ``tool``,
  ``layer``, ``round``, ``wear_um`` and further columns (kept as table columns);
- :func:`read_wear_log`: flank-wear measurements ``wear_um`` joined by ``file`` (one
  value per recording) or by ``time`` (interpolated at each snapshot's time).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import DataError, FileFormatError

__all__ = ["WearTimeline", "file_metadata", "join_meta", "meta_from_names", "read_meta_manifest",
           "read_wear_log"]

#: Pattern fields with their own regular expression (others match any text).
_FIELD_RE = {"layer": r"\d+", "round": r"\d+", "segment": r"\d+",
             "wear": r"[0-9]+(?:\.[0-9]*)?", "wear_um": r"[0-9]+(?:\.[0-9]*)?"}


def _key(path: str | os.PathLike[str]) -> str:
    return str(Path(path).expanduser().resolve())


def _value(text: str, column: str) -> Any:
    """A manifest cell as int, float or str (empty: None)."""
    text = text.strip()
    if text == "":
        return None
    if column in ("layer", "round"):
        try:
            number = float(text)
        except ValueError:
            number = math.nan
        if not (number.is_integer() and number >= 0):
            raise DataError(f"{column} {text!r} is not a whole number; number the "
                            f"{column}s 1, 2, ...")
        return int(number)
    if column in ("wear_um", "wear"):
        try:
            return float(text)
        except ValueError:
            raise DataError(f"wear_um {text!r} is not a number of µm; leave the cell "
                            "empty where the wear was not measured") from None
    return text


def _read_csv(path: Path, what: str, example: str) -> list[dict[str, str]]:
    import csv

    if not path.is_file():
        raise FileFormatError(f"{what} {path} not found; give a CSV file with the header "
                              f"{example}")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh, skipinitialspace=True))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise FileFormatError(f"{what} {path} is not a readable CSV table ({exc}); write "
                              f"it with the header {example}") from None
    if not rows:
        raise DataError(f"{what} {path.name} has no rows; add one row under the header "
                        f"{example}")
    return [{str(k).strip(): (v or "") for k, v in row.items() if k is not None}
            for row in rows]


def read_meta_manifest(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Per recording (absolute path), the metadata a manifest CSV gives it.

    Parameters
    ----------
    path : path
        CSV with a ``file`` column (paths relative to the manifest's folder, or absolute)
        and any of ``tool``, ``layer``, ``round``, ``wear_um`` (flank wear VB in µm) and
        other columns, which become columns of the feature table. Empty cells are unknown.

    Returns
    -------
    dict
        ``{file: {"tool": ..., "layer": ..., "round": ..., "wear": ..., <extra>: ...}}``
        with the cells that are not empty.
    """
    p = Path(path)
    header = "file,tool,layer,round,wear_um"
    rows = _read_csv(p, "manifest", header)
    if "file" not in rows[0]:
        raise DataError(f"manifest {p.name} has no 'file' column (it has "
                        f"{', '.join(rows[0])}); the header must start {header}")
    out: dict[str, dict[str, Any]] = {}
    for i, row in enumerate(rows):
        name = row["file"].strip()
        if not name:
            raise DataError(f"manifest {p.name} row {i + 2} names no file")
        f = Path(name).expanduser()
        f = f if f.is_absolute() else p.resolve().parent / f
        meta: dict[str, Any] = {}
        for column, cell in row.items():
            if column == "file":
                continue
            try:
                value = _value(cell, column)
            except DataError as exc:
                raise DataError(f"manifest {p.name} row {i + 2}: {exc}") from None
            if value is not None:
                meta["wear" if column in ("wear_um", "wear") else column] = value
        key = _key(f)
        if key in out:
            raise DataError(f"manifest {p.name} lists {name} twice (row {i + 2}); give each "
                            "recording one row")
        out[key] = meta
    return _typed_extras(out)


def _typed_extras(meta: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Extra columns whose every cell is a number become numbers (else text)."""
    extras = {k for m in meta.values() for k in m} - {"tool", "layer", "round", "wear"}
    for column in extras:
        cells = [m[column] for m in meta.values() if column in m]
        try:
            numbers = [float(c) for c in cells]
        except ValueError:
            continue
        for m, number in zip((m for m in meta.values() if column in m), numbers,
                             strict=True):
            m[column] = number
    return meta


def _pattern_regex(pattern: str) -> tuple[re.Pattern[str], list[str]]:
    parts = re.split(r"(\{[A-Za-z_][A-Za-z0-9_]*\})", pattern)
    names: list[str] = []
    regex = ""
    for part in parts:
        if part.startswith("{") and part.endswith("}"):
            name = part[1:-1]
            if name in names:
                raise DataError(f"--meta-from-name {pattern!r} names {{{name}}} twice")
            names.append(name)
            regex += f"(?P<{name}>{_FIELD_RE.get(name, r'[^/]+?')})"
        else:
            if "{" in part or "}" in part:
                raise DataError(f"--meta-from-name {pattern!r}: braces only around a field "
                                "name, e.g. {tool}_L{layer}_R{round}.tdms")
            regex += re.escape(part)
    if not names:
        raise DataError(f"--meta-from-name {pattern!r} has no {{field}}; e.g. "
                        "{tool}_L{layer}_R{round}.tdms")
    return re.compile(regex + r"\Z"), names


def meta_from_names(files: Sequence[str | os.PathLike[str]], pattern: str
                    ) -> dict[str, dict[str, Any]]:
    """Per recording, the fields of ``pattern`` parsed out of its file name.

    ``pattern`` is the file name with ``{field}`` where a value stands, e.g.
    ``"{tool}_L{layer}_R{round}.tdms"``; ``layer`` and ``round`` match digits, ``wear``
    (µm) a number, other fields any text. A pattern with ``/`` matches the end of the
    path. A file the pattern does not match is a one-line error naming it.
    """
    regex, _ = _pattern_regex(pattern)
    depth = pattern.count("/")
    out: dict[str, dict[str, Any]] = {}
    for f in files:
        path = Path(f)
        tail = "/".join(path.resolve().parts[-(depth + 1):])
        found = regex.match(tail)
        if found is None:
            raise DataError(f"file name {tail!r} does not match --meta-from-name "
                            f"{pattern!r}; rename the file or give its metadata with "
                            "--manifest")
        meta: dict[str, Any] = {}
        for name, text in found.groupdict().items():
            value = _value(text, name)
            meta["wear" if name == "wear_um" else name] = value
        out[_key(f)] = meta
    return out


@dataclass(frozen=True)
class WearTimeline:
    """Flank wear between measurements, for one recording: VB at a time into the file.

    ``times`` (s since the epoch, increasing) and ``wear`` (µm) are the measurements;
    ``start`` is the recording's start time. Calling it with a snapshot's time in the
    file gives the linear interpolation, NaN before the first and after the last
    measurement (not extrapolated).
    """

    times: tuple[float, ...]
    wear: tuple[float, ...]
    start: float

    def __call__(self, time_s: float) -> float:
        t = self.start + float(time_s)
        if not (math.isfinite(t) and self.times[0] <= t <= self.times[-1]):
            return math.nan
        return float(np.interp(t, self.times, self.wear))


def _timestamp(text: str, where: str) -> float:
    text = text.strip()
    try:
        return float(text)
    except ValueError:
        pass
    try:
        return datetime.fromisoformat(text).timestamp()
    except ValueError:
        raise DataError(f"{where}: time {text!r} is neither an ISO 8601 time "
                        "(2026-03-01T10:15:00) nor seconds since 1970") from None


def read_wear_log(path: str | os.PathLike[str], files: Sequence[str | os.PathLike[str]],
                  starts: Mapping[str, float] | None = None,
                  tools: Mapping[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Per recording, its wear from a wear log: ``{file: {"wear": µm or WearTimeline}}``.

    Parameters
    ----------
    path : path
        CSV with ``wear_um`` and either ``file`` (one measured value per recording, the
        file by path relative to the log's folder or by name) or ``time`` (ISO 8601, local
        time without a zone, or seconds since 1970), optionally ``tool`` (then a
        recording's wear comes from its tool's rows only, by its ``tool`` metadata).
    files : sequence of path
        The recordings.
    starts : mapping, optional
        With a ``time`` log: each recording's start time (s since 1970); by default the
        file's modification time minus its duration (a DAQ closes a file at its end).
    tools : mapping, optional
        With a ``tool`` column: each recording's tool (by absolute path) where its own
        metadata does not name it (from a manifest or the file names).
    """
    p = Path(path)
    example = "file,wear_um (or time,wear_um)"
    rows = _read_csv(p, "wear log", example)
    columns = set(rows[0])
    if "wear_um" not in columns or not ({"file", "time"} & columns):
        raise DataError(f"wear log {p.name} has the columns {', '.join(rows[0])}; it needs "
                        "wear_um and file (one value per recording) or time (measured "
                        "when)")
    values = []
    for i, row in enumerate(rows):
        try:
            values.append(_value(row["wear_um"], "wear_um"))
        except DataError as exc:
            raise DataError(f"wear log {p.name} row {i + 2}: {exc}") from None
    if "file" in columns:
        by_path: dict[str, float] = {}
        by_name: dict[str, list[float]] = {}
        for row, wear in zip(rows, values, strict=True):
            if wear is None or not row["file"].strip():
                continue
            given = Path(row["file"].strip()).expanduser()
            by_path[_key(given if given.is_absolute() else p.resolve().parent / given)] = wear
            by_name.setdefault(given.name, []).append(wear)
        out: dict[str, dict[str, Any]] = {}
        for f in files:
            key = _key(f)
            if key in by_path:
                out[key] = {"wear": by_path[key]}
            elif len(by_name.get(Path(f).name, [])) == 1:
                out[key] = {"wear": by_name[Path(f).name][0]}
        return out
    return _wear_by_time(p, rows, values, files,
                         {_key(k): v for k, v in (starts or {}).items()},
                         {_key(k): v for k, v in (tools or {}).items()})


def _wear_by_time(p: Path, rows: list[dict[str, str]], values: list[Any],
                  files: Sequence[str | os.PathLike[str]], starts: Mapping[str, float],
                  tools: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    series: dict[str | None, list[tuple[float, float]]] = {}
    for i, (row, wear) in enumerate(zip(rows, values, strict=True)):
        if wear is None:
            continue
        t = _timestamp(row["time"], f"wear log {p.name} row {i + 2}")
        tool = row.get("tool", "").strip() or None
        series.setdefault(tool, []).append((t, wear))
    if not series:
        raise DataError(f"wear log {p.name} has no wear_um values")
    out: dict[str, dict[str, Any]] = {}
    for f in files:
        key = _key(f)
        start, own_tool = _recording_start(key, starts.get(key))
        tool = tools.get(key, own_tool)
        points = series.get(None if tool is None else str(tool), series.get(None))
        if points is None:
            continue
        points = sorted(points)
        out[key] = {"wear": WearTimeline(tuple(t for t, _ in points),
                                         tuple(w for _, w in points), start)}
    return out


def _recording_start(path: str, start: float | None) -> tuple[float, str | None]:
    """A recording's start (default: its modification time minus its duration), its tool."""
    from toolwatch.extract._worker import _file_meta
    from toolwatch.io import read

    with read(path) as rec:
        tool = _file_meta(rec.metadata).get("tool")
        if start is None:
            start = os.stat(path).st_mtime - rec.n_samples / rec.fs
    return float(start), None if tool is None else str(tool)


def join_meta(files: Sequence[str | os.PathLike[str]],
              *sources: Mapping[str, Mapping[str, Any]] | None) -> dict[str, dict[str, Any]]:
    """Merge per-file metadata, later sources overriding earlier ones, key by key."""
    out: dict[str, dict[str, Any]] = {_key(f): {} for f in files}
    for source in sources:
        for key, meta in (source or {}).items():
            if key in out:
                out[key].update(meta)
    return {k: v for k, v in out.items() if v}


def file_metadata(files: Sequence[str | os.PathLike[str]], *,
                  manifest: str | os.PathLike[str] | None = None,
                  pattern: str | None = None,
                  wear_log: str | os.PathLike[str] | None = None
                  ) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """The recordings and their metadata from a manifest, file names and a wear log.

    Without ``files`` the manifest's files are the recordings (in its order); with both,
    each file must have a manifest row (by path, or by a name listed once). Returns the
    recordings (paths as given) and ``file_meta`` for
    :func:`toolwatch.extract.extract_features` (the names' fields, then the manifest's
    columns, then the wear log's wear).
    """
    rows = None if manifest is None else read_meta_manifest(manifest)
    chosen = [os.fspath(f) for f in files]
    if rows is not None:
        if not chosen:
            chosen = list(rows)
        else:
            names: dict[str, list[str]] = {}
            for key in rows:
                names.setdefault(Path(key).name, []).append(key)
            matched: dict[str, dict[str, Any]] = {}
            for f in chosen:
                key = _key(f)
                if key not in rows and len(names.get(Path(f).name, [])) == 1:
                    key_row = names[Path(f).name][0]
                    matched[key] = rows[key_row]
                elif key in rows:
                    matched[key] = rows[key]
                else:
                    raise DataError(f"{Path(f).name} has no row in the manifest "
                                    f"{os.fspath(manifest or '')}; add a row for it or leave the "
                                    "file out (without FILES the manifest's files are read)")
            rows = matched
    if not chosen:
        raise DataError("no recordings given; pass the files, or --manifest FILE.csv "
                        "listing them")
    by_name = None if pattern is None else meta_from_names(chosen, pattern)
    merged = join_meta(chosen, by_name, rows)
    if wear_log is not None:
        tools = {k: v["tool"] for k, v in merged.items() if "tool" in v}
        merged = join_meta(chosen, merged, read_wear_log(wear_log, chosen, tools=tools))
    return chosen, merged
