"""What the monitoring engine answers and the helpers its modules share.

:class:`SegmentResult` is the answer to one posted segment; :class:`LifeConfig` what a
segment needs before it is scored. The helpers turn a trained monitor into the text the
database keeps and back, find the extractor a monitor file names, and run a feature
extractor from its configuration (cached per configuration, also on Dask workers).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from toolwatch._errors import ToolwatchError


class NotFound(ToolwatchError):
    """An unknown machine, or no monitor for the tool and operation (HTTP 404)."""


class Conflict(ToolwatchError):
    """A segment id reused with different data, an alarm acknowledged twice (HTTP 409)."""


class LifeFailed(Conflict):
    """A segment for a life whose teach-in fit failed (HTTP 409, with the error)."""


@dataclass(frozen=True)
class SegmentResult:
    """The answer to one posted segment.

    ``statistic`` (T²), ``limit`` (UCL), ``above`` and ``run`` are None while the life is
    learning. The ``wear_*`` fields are the wear estimate (µm), its prediction interval
    (a bound None where unbounded), the run of segments whose lower bound is at or above
    the wear limit and the wear alarm; all None when the life's monitor has no wear
    estimate. ``duplicate`` is True when the segment id had been scored before and this is
    the stored result.
    """

    machine: str
    tool: str
    operation: str
    life: int
    segment_id: str
    seq: int
    time: float
    phase: str
    statistic: float | None
    limit: float | None
    above: bool | None
    run: int | None
    alarm: bool
    latency_ms: float
    duplicate: bool = False
    wear_um: float | None = None
    wear_lower_um: float | None = None
    wear_upper_um: float | None = None
    wear_run: int | None = None
    wear_alarm: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class LifeConfig:
    """What a segment needs before it is scored: the life's extractor and TDMS channels."""

    extractor: dict[str, Any]
    channels: tuple[str, str] | None


def extract_features(item: tuple[str, np.ndarray, np.ndarray, float]) -> list[float]:
    config_json, u, y, fs = item
    return [float(v) for v in extractor_from(config_json).extract(u, y, fs)]


@lru_cache(maxsize=32)
def extractor_from(config_json: str) -> Any:
    from toolwatch.features import from_config

    return from_config(json.loads(config_json))


def monitor_to_text(monitor: Any) -> str:
    return json.dumps(monitor.to_dict())


def monitor_from_text(text: str) -> Any:
    from toolwatch.monitor import Monitor

    return Monitor.from_dict(json.loads(text))


def file_extractor(doc: Any) -> dict[str, Any] | None:
    """The extractor configuration a monitor file names, top-level or in its ``extra``."""
    if not isinstance(doc, dict):
        return None
    for where in (doc, doc.get("extra")):
        if isinstance(where, dict) and isinstance(where.get("extractor"), dict):
            return dict(where["extractor"])
    return None


def optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def channel_pair(channels: Any) -> tuple[str, str] | None:
    return None if channels is None else (str(channels[0]), str(channels[1]))
