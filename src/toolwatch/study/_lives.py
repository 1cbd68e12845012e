"""The replication's lives: simulate one in memory, extract every feature set once.

A *life* is one tool's 6 layers × 6 round cuts, simulated round by round with
:func:`toolwatch.simulate.simulate_round` (no files), each snapshot cut out and passed
through every feature extractor in the same worker; the per-life feature tables are
written under ``DIR/lives/<life>/`` with a ``done.json`` marker written last, so an
interrupted replication resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import ToolwatchError

logger = logging.getLogger(__name__)

LAYERS = 6
ROUNDS = 6
TRAIN_LAYERS = 2  # the paper's training layers L1-L2
LIFE_FORMAT = "toolwatch.replicate.life/1"

#: Metadata columns of a life's feature tables, before the feature columns. ``wear`` is
#: the snapshot's VB (µm), ``round_wear`` the VB measured after its round cut; ``status``
#: ``"ok"`` or the reason the extractor rejected the snapshot; ``warnings`` the warning
#: categories the extractor raised there (empty when none).
LIFE_META = ("life", "seed", "tool", "kind", "null_vb_um", "layer", "round", "segment",
             "wear", "round_wear", "status", "warnings")


@dataclass(frozen=True)
class Life:
    """One simulated tool life.

    Attributes
    ----------
    seed : int
        Simulator seed (nuisances; tools beyond 3 also their wear rates).
    tool : int
        Tool number (1-3 are the paper's T1-T3 wear curves).
    constant_wear_um : float or None
        VB held for the whole life (a null life), or None for the wear path.
    """

    seed: int
    tool: int
    constant_wear_um: float | None = None

    @property
    def kind(self) -> str:
        """``"wear"`` or ``"null"``."""
        return "wear" if self.constant_wear_um is None else "null"

    @property
    def name(self) -> str:
        """``"s0003-T1"`` for a wear life, ``"s0003-null100"`` for a null life."""
        if self.constant_wear_um is None:
            return f"s{self.seed:04d}-T{self.tool}"
        return f"s{self.seed:04d}-null{self.constant_wear_um:g}"


def life_config(base: Any, life: Life) -> Any:
    """The simulator configuration of one life: its seed, and the constant wear if null."""
    config = base.replace(seed=life.seed)
    if life.constant_wear_um is None:
        return config
    return config.replace(wear_constant_um=float(life.constant_wear_um))


def fingerprint(life: Life, config: Any, snapshots: int,
                extractors: Mapping[str, Any]) -> str:
    """Hash of everything a life's tables depend on (the resume key)."""
    doc = {"format": LIFE_FORMAT, "life": life.name, "config": config.config_hash(),
           "snapshots": snapshots,
           "extractors": {k: e.to_config() for k, e in extractors.items()}}
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def life_done(folder: Path, key: str) -> bool:
    """Whether ``folder`` holds a finished life with this fingerprint."""
    marker = folder / "done.json"
    try:
        return bool(json.loads(marker.read_text()).get("fingerprint") == key)
    except (OSError, ValueError, AttributeError):
        return False


@dataclass(frozen=True)
class LifeJob:
    """One life to simulate and featurise (a picklable work item)."""

    life: Life
    config: Any
    snapshots: int
    extractors: dict[str, Any]
    folder: str
    key: str


def _extract(extractor: Any, u: np.ndarray, y: np.ndarray, fs: float,
             width: int) -> tuple[np.ndarray, str, str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            x = np.asarray(extractor.extract(u, y, fs), dtype=float)
            status = "ok"
        except ToolwatchError as exc:
            x, status = np.full(width, np.nan), " ".join(str(exc).split())[:200]
    kinds = sorted({w.category.__name__ for w in caught})
    return x, status, ",".join(kinds)


def run_life(job: LifeJob) -> dict[str, Any]:
    """Simulate one life round by round and write its feature tables (one per set).

    Runs in a worker with one BLAS thread (the cores are shared by the workers). Returns
    the life's name, the wall seconds spent simulating and extracting, the CPU seconds
    of the whole life (``cpu_s``), the snapshots each feature set rejected and the
    per-life model structures chosen.
    """
    from threadpoolctl import threadpool_limits

    from toolwatch.simulate import simulate_round

    life, config = job.life, job.config
    cpu0 = time.process_time()
    t_sim = t_ext = 0.0
    meta_rows: list[dict[str, Any]] = []
    values: dict[str, list[np.ndarray]] = {k: [] for k in job.extractors}
    widths = {k: len(e.names) for k, e in job.extractors.items()}
    per_set: dict[str, list[tuple[str, str]]] = {k: [] for k in job.extractors}
    # extractors whose structure is chosen per life wait for the end of training
    pending = {k: e for k, e in job.extractors.items() if _per_life(e)}
    active = {k: e for k, e in job.extractors.items() if k not in pending}
    training: list[tuple[np.ndarray, np.ndarray, float]] = []
    structures: dict[str, Any] = {}
    with threadpool_limits(limits=1):
        for layer in range(1, LAYERS + 1):
            if layer == TRAIN_LAYERS + 1 and pending:
                t1 = time.perf_counter()
                for name, extractor in pending.items():
                    fitted, structures[name] = _fit_life_structure(extractor, training, life)
                    for us, ys, fs in training:
                        x, status, warned = _extract(fitted, us, ys, fs, widths[name])
                        values[name].append(x)
                        per_set[name].append((status, warned))
                    active[name] = fitted
                training.clear()
                t_ext += time.perf_counter() - t1
            for rnd in range(1, ROUNDS + 1):
                t0 = time.perf_counter()
                u, y, fs, meta = simulate_round(config, life.tool, layer, rnd,
                                                snapshots=job.snapshots)
                t1 = time.perf_counter()
                t_sim += t1 - t0
                vb = [float(v) for v in meta.get("snapshot_vb_um",
                                                 [meta["vb_um"]] * len(meta["snapshot_starts"]))]
                for k, (us, ys) in enumerate(snapshots(u, y, fs, meta)):
                    if pending and layer <= TRAIN_LAYERS:
                        training.append((us, ys, fs))
                    for name, extractor in active.items():
                        x, status, warned = _extract(extractor, us, ys, fs, widths[name])
                        values[name].append(x)
                        per_set[name].append((status, warned))
                    meta_rows.append({"life": life.name, "seed": life.seed, "tool": life.tool,
                                      "kind": life.kind,
                                      "null_vb_um": (math.nan if life.constant_wear_um is None
                                                     else float(life.constant_wear_um)),
                                      "layer": layer, "round": rnd, "segment": k,
                                      "wear": vb[k], "round_wear": float(meta["vb_um"])})
                t_ext += time.perf_counter() - t1
    folder = Path(job.folder)
    folder.mkdir(parents=True, exist_ok=True)
    rejected = {}
    for name, extractor in job.extractors.items():
        frame = pd.DataFrame(meta_rows)
        frame["status"] = [s for s, _ in per_set[name]]
        frame["warnings"] = [w for _, w in per_set[name]]
        feats = pd.DataFrame(np.vstack(values[name]), columns=list(extractor.names))
        _write_parquet(pd.concat([frame, feats], axis=1), folder / f"{name}.parquet")
        rejected[name] = int((frame["status"] != "ok").sum())
    doc = {"format": LIFE_FORMAT, "fingerprint": job.key, "life": life.name,
           "simulate_s": t_sim, "extract_s": t_ext,
           "cpu_s": time.process_time() - cpu0, "rejected": rejected,
           "structures": structures}
    _write_text(folder / "done.json", json.dumps(doc, indent=2))
    return doc


def snapshots(u: np.ndarray, y: np.ndarray, fs: float,
              meta: Mapping[str, Any]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The snapshots of one simulated round cut, as ``simulate_round`` laid them out.

    Snapshot ``k`` starts at ``meta["snapshot_starts"][k]`` and lasts
    ``meta["snapshot_length_s"]`` (views, no copies).
    """
    n = int(round(float(meta["snapshot_length_s"]) * fs))
    return [(u[s:s + n], y[s:s + n]) for s in (int(v) for v in meta["snapshot_starts"])]


def _per_life(extractor: Any) -> bool:
    """Whether the extractor's model structure is to be chosen from the life's training."""
    return (getattr(extractor, "structure", None) == "life"
            and getattr(extractor, "model_structure", None) is None)


def _fit_life_structure(extractor: Any, training: list[tuple[np.ndarray, np.ndarray, float]],
                        life: Life) -> tuple[Any, Any]:
    """The extractor with the terms chosen from the life's training snapshots.

    :func:`toolwatch.features.select_structure` (FROLS on the pooled training
    regressions); returns the fitted extractor and the structure as a dict (or the
    reason the selection failed, in which case every snapshot of that set is rejected
    with it).
    """
    from toolwatch.features import select_structure

    try:
        structure = select_structure(extractor, training,
                                     info={"life": life.name, "train": "layers 1-2"})
    except ToolwatchError as exc:
        return _Rejecting(extractor, " ".join(str(exc).split())), {"error": str(exc)}
    return extractor.with_structure(structure), structure.to_dict()


class _Rejecting:
    """Stands in for an extractor whose per-life structure could not be chosen."""

    def __init__(self, extractor: Any, reason: str) -> None:
        self.names = list(extractor.names)
        self.reason = reason

    def extract(self, u: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
        raise ToolwatchError(f"no model structure for this life: {self.reason}")


def read_life(folder: Path, name: str) -> pd.DataFrame:
    """One feature set's table of one life (written by :func:`run_life`)."""
    return pd.read_parquet(folder / f"{name}.parquet")


def _write_parquet(frame: pd.DataFrame, path: Path) -> None:
    tmp = path.with_suffix(".parquet.part")
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(text)
    os.replace(tmp, path)
