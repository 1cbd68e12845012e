"""The feature-extractor interface: one segment (u, y, fs) -> one feature vector."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class FeatureExtractor(Protocol):
    """What the study, batch extraction and the service need from a feature extractor.

    Implementations are plain picklable objects (they travel to worker processes and Dask
    workers) whose configuration round-trips through :meth:`to_config`.
    """

    kind: str

    @property
    def names(self) -> list[str]:
        """Feature column names, in the order of :meth:`extract`'s output."""
        ...

    def extract(self, u: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
        """Feature vector of one segment; raise ToolwatchError with the reason on bad input."""
        ...

    def to_config(self) -> dict[str, Any]:
        """JSON-serialisable configuration, including ``"kind"``; inverse of from_config."""
        ...


def from_config(config: dict[str, Any]) -> FeatureExtractor:
    """Build any extractor from its :meth:`~FeatureExtractor.to_config` output, by ``kind``."""
    from toolwatch._errors import DataError
    from toolwatch.features._nofrf import NofrfExtractor
    from toolwatch.features._stats import SignalStatsExtractor

    kinds: dict[str, Any] = {cls.kind: cls for cls in (NofrfExtractor, SignalStatsExtractor)}
    if not isinstance(config, dict) or "kind" not in config:
        raise DataError(f"a feature-extractor config is a dict with a 'kind' key (one of "
                        f"{sorted(kinds)}), got {config!r:.80}")
    kind = config["kind"]
    if kind not in kinds:
        raise DataError(f"unknown feature extractor kind {kind!r}; known: {sorted(kinds)}")
    extractor: FeatureExtractor = kinds[kind].from_config(config)
    return extractor


def unknown_key(config: Mapping[str, Any], valid: Iterable[str], what: str) -> None:
    """A one-line DataError for the first key of ``config`` not in ``valid``.

    The message names the key, the nearest valid key (if one is close) and all of them.
    """
    from toolwatch._errors import DataError

    allowed = sorted(set(valid) - {"kind"})
    for key in config:
        if key != "kind" and key not in allowed:
            near = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.5)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise DataError(f"unknown {what} {key!r}; {hint}allowed: {', '.join(allowed)}")
