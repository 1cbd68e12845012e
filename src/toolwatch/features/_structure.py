"""One model structure per tool life: the terms selected once from its training segments."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.features._nofrf import _IDENTIFY_DEFAULTS, NofrfExtractor
from toolwatch.narx import ModelStructure, select_structure_pooled

__all__ = ["select_structure"]

#: identify() options that the pooled selection takes.
_SELECT_KEYS = ("ny", "nu", "degree", "max_terms", "constant", "err_tol", "criterion",
                "validation", "max_bytes")


def select_structure(
    extractor: NofrfExtractor,
    segments: Iterable[Any],
    *,
    info: Mapping[str, Any] | None = None,
) -> ModelStructure:
    """Select the terms of a tool life from its training segments (pooled FROLS).

    Parameters
    ----------
    extractor : NofrfExtractor
        The extractor the structure is for: its scaling, pre-processing and
        ``identify`` options (lags, degree, ``max_terms``, ``criterion``, ``err_tol``,
        ``validation``) are used.
    segments : iterable
        Raw training segments, each ``(u, y, fs)`` or ``(u, y, fs, channel_properties)``
        (the latter for ``scaling="metadata"``), or an object with ``u``, ``y``, ``fs``
        attributes (a :class:`toolwatch.io.Segment`).
    info : mapping, optional
        Provenance stored in the structure (e.g. ``{"tool": "T1", "train_where": ...}``).

    Returns
    -------
    ModelStructure
        Give it to :meth:`NofrfExtractor.with_structure`.

    Notes
    -----
    Each segment is scaled and pre-processed exactly as the extractor does before
    identification; the terms are then chosen by
    :func:`toolwatch.narx.select_structure_pooled`, FROLS on the sum of the segments'
    Gram matrices (the stacked regression of all training samples).
    """
    if not isinstance(extractor, NofrfExtractor):
        raise DataError(f"select_structure needs a NofrfExtractor, got "
                        f"{type(extractor).__name__}")
    prepared: list[tuple[np.ndarray, np.ndarray]] = []
    rate: float | None = None
    for k, seg in enumerate(segments):
        if hasattr(seg, "u") and hasattr(seg, "y") and hasattr(seg, "fs"):
            u, y, fs, props = seg.u, seg.y, seg.fs, getattr(seg, "channel_properties", None)
        elif isinstance(seg, tuple | list) and len(seg) in (3, 4):
            u, y, fs = seg[:3]
            props = seg[3] if len(seg) == 4 else None
        else:
            raise DataError(f"training segment {k} must be (u, y, fs) or (u, y, fs, "
                            f"channel_properties), got {type(seg).__name__}")
        pu, py, pfs, _ = extractor.prepare(u, y, fs, props)
        if rate is not None and abs(pfs - rate) > 1e-9 * rate:
            raise DataError(f"training segment {k} comes out at {pfs:g} Hz, the others at "
                            f"{rate:g} Hz; pre-process to one model rate (target_fs)")
        rate = pfs
        prepared.append((pu, py))
    if rate is None:
        raise DataError("no training segments to select the model structure from; check "
                        "the training condition (train_where)")
    options: dict[str, Any] = {**_IDENTIFY_DEFAULTS, "max_terms": 20, "validation": 0.2}
    options |= {k: v for k, v in extractor.identify.items() if k in _SELECT_KEYS}
    return select_structure_pooled(prepared, fs=rate, **options,
                                   info=dict(info or {}))
