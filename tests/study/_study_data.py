"""Helpers: small real TDMS round-cut recordings and their manifest, for the study's mechanics."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from nptdms import ChannelObject, TdmsWriter

FS = 2000.0


def write_round(path: Path, u: np.ndarray, y: np.ndarray, fs: float = FS) -> Path:
    """One round cut as a TDMS file: group 'vibration', channels 'spindle' and 'base'."""
    props = {"wf_increment": 1.0 / fs, "unit_string": "g"}
    with TdmsWriter(str(path)) as writer:
        writer.write_segment([ChannelObject("vibration", "spindle", u, properties=props),
                              ChannelObject("vibration", "base", y, properties=props)])
    return path


def round_signals(rng: np.random.Generator, wear: float, seconds: float = 12.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Input noise and an output whose level grows with wear (only to have data)."""
    n = int(seconds * FS)
    u = rng.standard_normal(n)
    y = 0.5 * u + np.r_[0.0, u[:-1]] * 0.2 + (1 + wear / 200) * 0.1 * rng.standard_normal(n)
    return u, y


def write_manifest(path: Path, rows: list[dict[str, object]]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path




def chart_task(spec: dict, x: np.ndarray, n_train: int, chart: str = "chart") -> object:
    """A study ChartTask of tool T1 over the feature rows ``x`` (the first ``n_train``
    train, the rest monitor) with 40 segments per layer, 10 per round, wear 0..400 µm."""
    import pandas as pd

    from toolwatch.study._run import ChartTask

    n = len(x)
    rows = pd.DataFrame({"layer": np.repeat(np.arange(1, n // 40 + 1), 40),
                         "round": np.tile(np.repeat(np.arange(1, 5), 10), n // 40),
                         "segment": np.tile(np.arange(10), n // 10),
                         "wear": np.linspace(0, 400, n)})
    rows["phase"] = ["train"] * n_train + ["monitor"] * (n - n_train)
    return ChartTask("T1", chart, dict(spec), x[:n_train], x[n_train:], rows)
