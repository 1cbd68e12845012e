"""Identification of many segments at once: a failed segment keeps its reason."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolwatch._errors import ToolwatchError
from toolwatch.narx._estimate import identify
from toolwatch.narx._model import NarxModel

__all__ = ["BatchItem", "identify_batch"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchItem:
    """One segment of :func:`identify_batch`: the model, or why there is none."""

    index: int
    model: NarxModel | None
    reason: str | None


def identify_batch(pairs: Iterable[tuple[np.ndarray, np.ndarray]],
                   **kwargs: Any) -> list[BatchItem]:
    """Identify one model per ``(u, y)`` segment; a failed segment is kept with its reason.

    Parameters
    ----------
    pairs : iterable of (u, y)
        The segments.
    **kwargs
        Passed to :func:`identify`.

    Returns
    -------
    list of BatchItem
        In input order; ``model`` is ``None`` and ``reason`` the one-line message for a
        segment that could not be identified (bad data, no stable λ, ...).
    """
    out = []
    for i, (u, y) in enumerate(pairs):
        try:
            out.append(BatchItem(i, identify(u, y, **kwargs), None))
        except ToolwatchError as exc:
            logger.info("segment %d: %s", i, exc)
            out.append(BatchItem(i, None, str(exc)))
    return out
