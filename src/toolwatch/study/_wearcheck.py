"""Issue 13's wear-estimate measure on the replication: leave one wear life out."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolwatch._errors import ToolwatchError
from toolwatch.study._lives import LIFE_META, Life, read_life


def wear_estimate_check(lives: Sequence[Life], out_dir: Path | None,
                        sets: Sequence[str]) -> dict[str, Any]:
    """Median absolute error and 90 % interval coverage of the wear estimate, per set.

    Leave one wear life out (``toolwatch.monitor.leave_one_life_out``, every snapshot of
    the other wear lives to train on), measured on the monitored snapshots (layers 3-6)
    of the left-out lives. ``{"available": False, "reason": ...}`` when the monitor has
    no wear estimate or there are fewer than three wear lives.
    """
    loo = _leave_one_life_out()
    if loo is None:
        return {"available": False, "reason": "the monitor has no leave_one_life_out"}
    wear = [life for life in lives if life.kind == "wear"]
    if out_dir is None or len(wear) < 3:
        return {"available": False,
                "reason": f"{len(wear)} wear lives; leaving one out needs at least 3"}
    out: dict[str, Any] = {"available": True, "coverage_nominal": 0.9, "sets": {}}
    for name in sets:
        frames = []
        for life in wear:
            t = read_life(out_dir / "lives" / life.name, name)
            frames.append(t[t["status"] == "ok"])
        table = pd.concat(frames, ignore_index=True)
        feats = [c for c in table.columns if c not in LIFE_META]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = loo(table[feats].to_numpy(dtype=float),
                          table["wear"].to_numpy(dtype=float), table["life"].to_numpy(),
                          coverage=0.9)
        except ToolwatchError as exc:
            out["sets"][name] = {"error": " ".join(str(exc).split())}
            continue
        pred = res.predictions
        mon = (table["layer"] >= 3).to_numpy()
        err = np.abs(pred["estimate"].to_numpy(dtype=float) - pred["vb"].to_numpy(dtype=float))
        covered = pred["covered"].to_numpy(dtype=bool)
        out["sets"][name] = {
            "lives": len(wear), "snapshots": int(mon.sum()),
            "median_abs_error_um": float(np.median(err[mon])),
            "coverage": float(covered[mon].mean()),
            "median_abs_error_all_layers_um": float(res.median_abs_error),
            "coverage_all_layers": float(res.coverage),
            "target": "median absolute error <= 30 um, coverage 85-95 % (issue 13)",
        }
    return out


def _leave_one_life_out() -> Any:
    """``toolwatch.monitor.leave_one_life_out``, or its module's while not exported."""
    import toolwatch.monitor as monitor

    loo = getattr(monitor, "leave_one_life_out", None)
    if loo is not None:
        return loo
    try:
        from toolwatch.monitor._wear_cv import leave_one_life_out
    except ImportError:
        return None
    return leave_one_life_out
