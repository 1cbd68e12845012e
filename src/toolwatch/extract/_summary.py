"""What a batch run did: its summary, and one line per warning category of a table."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolwatch._errors import ToolwatchError

__all__ = ["ExtractionSummary", "warning_summary"]

#: A number in a failure reason (grouping ignores them).
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


@dataclass
class ExtractionSummary:
    """What one :func:`extract_features` run did.

    Attributes
    ----------
    output : Path
        The feature table.
    n_files : int
        Recordings given.
    n_segments : int
        Rows in the table after the run.
    n_skipped : int
        Segments found done (status ``"ok"``) from an earlier run and not recomputed.
    n_extracted : int
        Segments extracted in this run with status ``"ok"``.
    n_failed : int
        Files and segments that failed in this run.
    failures : list of dict
        ``{"file", "segment", "error"}`` of every row with status ``"error"`` in the table.
    warnings : list of str
        One line per warning category recorded in the table's ``warnings`` column
        (:func:`warning_summary`), e.g. how many segments' NOFRFs came from a Volterra
        series that does not converge.
    elapsed : float
        Wall-clock seconds of this run.
    """

    output: Path
    n_files: int
    n_segments: int = 0
    n_skipped: int = 0
    n_extracted: int = 0
    n_failed: int = 0
    failures: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    elapsed: float = 0.0

    @property
    def all_failed(self) -> bool:
        """Every row of the table failed (nothing to train or monitor on)."""
        return self.n_segments > 0 and len(self.failures) == self.n_segments

    @property
    def failed_fraction(self) -> float:
        """Rows with status ``"error"`` over all rows of the table (0 for an empty table)."""
        return len(self.failures) / self.n_segments if self.n_segments else 0.0

    def failure_lines(self) -> list[str]:
        """One line per distinct failure reason: count, reason, first file and segment.

        Reasons that differ only in their numbers (the snapshot, its time) count as one;
        the line shows the first one's text. E.g. ``"322 of 322 segments: the input has no
        energy in the band ... (first: r1.tdms segment 0)"``; reasons in order of first
        appearance.
        """
        groups: dict[tuple[bool, str], list[dict[str, Any]]] = {}
        for failure in self.failures:
            # reasons that differ only in their numbers (snapshot, time, count) are one
            key = (failure["segment"] is None, _NUMBER.sub("#", str(failure["error"])))
            groups.setdefault(key, []).append(failure)
        n_rows = sum(f["segment"] is not None for f in self.failures) + self.n_ok
        lines = []
        for (whole_file, _), rows in groups.items():
            first = rows[0]
            reason = str(first["error"])
            name = Path(str(first["file"])).name
            if whole_file:
                many = len(rows) > 1
                lines.append(f"{len(rows)} file{'s' if many else ''} unreadable: {reason}"
                             + (f" (first: {name})" if many else ""))
            else:
                lines.append(f"{len(rows)} of {n_rows} segments: {reason} (first: {name} "
                             f"segment {first['segment']})")
        return lines

    @property
    def n_ok(self) -> int:
        """Rows of the table with status ``"ok"``."""
        return self.n_segments - len(self.failures)

    @property
    def segments_per_second(self) -> float:
        """Segments attempted in this run per wall-clock second."""
        attempted = self.n_extracted + self.n_failed
        return attempted / self.elapsed if self.elapsed > 0 else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (the CLI's ``--json`` output)."""
        return {"output": str(self.output), "n_files": self.n_files,
                "n_segments": self.n_segments, "n_skipped": self.n_skipped,
                "n_extracted": self.n_extracted, "n_failed": self.n_failed,
                "failures": self.failures, "failure_summary": self.failure_lines(),
                "warnings": self.warnings, "elapsed_s": self.elapsed}


def _one_line(message: str) -> str:
    return " ".join(message.split())


def _reason(exc: BaseException) -> str:
    if isinstance(exc, ToolwatchError):
        return _one_line(str(exc))
    return _one_line(f"{type(exc).__name__}: {exc}")


#: Per warning category: the summary's words and where the message gives its size.
_WARNING_LINES: dict[str, tuple[str, str, str]] = {
    "NofrfConvergenceWarning": ("Volterra series not converging at the excitation amplitude",
                                r"=\s*([-+0-9.eE]+)\s*>=\s*1", "ratio"),
    "NofrfTruncationWarning": ("y_n not died out by the end of the padded record",
                               r"reaches\s+([-+0-9.eE]+)\s+of its peak", "tail"),
}


def warning_summary(warning_texts: Sequence[Any],
                    where: Sequence[str] | None = None) -> list[str]:
    """One line per warning category over the rows of a feature table.

    Parameters
    ----------
    warning_texts : sequence of str or None
        The table's ``warnings`` column, one entry per segment row (None or NaN: none).
    where : sequence of str, optional
        Per row, where it comes from (e.g. ``"r1.tdms segment 3"``); each line then ends
        with the first row of its category, ``" (first: r1.tdms segment 3)"``.

    Returns
    -------
    list of str
        E.g. ``"1987 of 3240 segments: Volterra series not converging at the excitation
        amplitude, ratio up to 1.9e+03"``; categories in order of first appearance.

    Examples
    --------
    >>> warning_summary([None, "NofrfConvergenceWarning: ... = 2.5 >= 1; lower ..."])
    ['1 of 2 segments: Volterra series not converging at the excitation amplitude, ratio up to 2.5']
    """
    counts: dict[str, int] = {}
    worst: dict[str, float] = {}
    example: dict[str, str] = {}
    first: dict[str, str] = {}
    for i, text in enumerate(warning_texts):
        if not isinstance(text, str) or not text:
            continue
        seen: set[str] = set()
        for line in text.split("\n"):
            category, _, message = line.partition(": ")
            if category not in seen:
                seen.add(category)
                counts[category] = counts.get(category, 0) + 1
                example.setdefault(category, message)
                if where is not None:
                    first.setdefault(category, where[i])
            if category in _WARNING_LINES:
                found = re.search(_WARNING_LINES[category][1], message)
                if found is not None:
                    try:
                        value = float(found.group(1).rstrip("."))
                    except ValueError:
                        continue
                    worst[category] = max(worst.get(category, -math.inf), value)
    total = len(warning_texts)
    lines = []
    for category, n in counts.items():
        head = f"{n} of {total} segments: "
        if category in _WARNING_LINES:
            words, _, figure = _WARNING_LINES[category]
            line = head + words
            if category in worst:
                line += f", {figure} up to {worst[category]:.3g}"
        else:
            line = head + f"{category} (e.g. {example[category][:160]})"
        if category in first:
            line += f" (first: {first[category]})"
        lines.append(line)
    return lines


