"""Exports for a quality department: one tool life's history and its alarm log.

The history is one row per segment: the chart (T², limit, above, run, alarm), the wear
estimate where the life has one, and the feature vector, one column per feature named as
the extractor names it. The alarm log is one row per alarm onset (chart and wear) with
its acknowledgement. Both as CSV (text, ``,``-separated, a header row, empty cells for
nulls) or Parquet (pyarrow, typed columns, nulls kept).
"""

from __future__ import annotations

import csv
import io
import re
from typing import Any

from toolwatch._errors import ToolwatchError

#: The formats of :func:`export_table`.
FORMATS = {"csv": "text/csv; charset=utf-8", "parquet": "application/vnd.apache.parquet"}
#: What :func:`export_table` exports.
WHATS = ("history", "alarms")

_HISTORY_KEYS = ("seq", "segment_id", "time", "phase", "statistic", "limit", "above", "run",
                 "alarm", "latency_ms", "wear_um", "wear_lower_um", "wear_upper_um",
                 "wear_run", "wear_alarm")
_ALARM_KEYS = ("kind", "id", "seq", "segment_id", "time", "value", "limit", "run",
               "reason", "operator", "note", "ack_time")


def history_columns(history: dict[str, Any], names: list[str] | None) -> dict[str, list[Any]]:
    """The columns of a life's history export from :meth:`EngineQueries.history` output
    (with features): metadata, chart, wear estimate, then one column per feature."""
    rows = history["segments"]
    cols: dict[str, list[Any]] = {
        "machine": [history["machine"]] * len(rows), "tool": [history["tool"]] * len(rows),
        "operation": [history["operation"]] * len(rows), "life": [history["life"]] * len(rows),
    }
    for key in _HISTORY_KEYS:
        cols[key] = [r.get(key) for r in rows]
    width = max((len(r["features"]) for r in rows), default=0)
    if names is None or len(names) != width:
        names = [f"x{j}" for j in range(width)]
    for j, name in enumerate(names):
        column = f"feature:{name}"
        cols[column] = [r["features"][j] if j < len(r["features"]) else None for r in rows]
    return cols


def alarm_columns(log: dict[str, Any]) -> dict[str, list[Any]]:
    """The columns of a life's alarm log (:meth:`AlarmHandling.alarm_log` output)."""
    rows = log["alarms"]
    cols: dict[str, list[Any]] = {
        "machine": [log["machine"]] * len(rows), "tool": [log["tool"]] * len(rows),
        "operation": [log["operation"]] * len(rows), "life": [log["life"]] * len(rows),
    }
    for key in _ALARM_KEYS:
        cols["alarm_id" if key == "id" else key] = [r.get(key) for r in rows]
    return cols


def export_table(columns: dict[str, list[Any]], fmt: str) -> bytes:
    """``columns`` as a CSV or Parquet file's bytes."""
    if fmt == "csv":
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(list(columns))
        for row in zip(*columns.values(), strict=True):
            writer.writerow(["" if v is None else _cell(v) for v in row])
        return text.getvalue().encode("utf-8")
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({name: pa.array(values) for name, values in columns.items()})
        buf = io.BytesIO()
        pq.write_table(table, buf)
        return buf.getvalue()
    raise ToolwatchError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r:.40}")


def file_name(machine: str, tool: str, life: int, what: str, fmt: str) -> str:
    """A download name made of safe characters only: ``M1_T7_life3_history.csv``."""
    stem = "_".join(re.sub(r"[^A-Za-z0-9.-]+", "-", part).strip("-.") or "x"
                    for part in (machine, tool, f"life{life}", what))
    return f"{stem}.{fmt}"


def _cell(value: Any) -> Any:
    if isinstance(value, float):
        return repr(value)  # shortest text that reads back to the same double
    return value
