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
    of the left-out lives; and the same leaving one *tool* out (all its seeds), with the
    share of unbounded intervals and the median interval width.
    ``{"available": False, "reason": ...}`` when the monitor has no wear estimate or
    there are fewer than three wear lives.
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
        entry: dict[str, Any] = {"lives": len(wear)}
        # by life (the pre-registered measure) and by tool: the simulator gives tools 1-3
        # the same wear curve in every seed, so only leaving a whole tool out tests a
        # wear curve the estimate has not seen
        for by, groups in (("life", table["life"]), ("tool", table["tool"])):
            if groups.nunique() < 3:
                entry[f"by_{by}"] = {"error": f"{groups.nunique()} {by}s; need at least 3"}
                continue
            entry[f"by_{by}"] = _one(loo, table, feats, groups.to_numpy())
        out["sets"][name] = entry
    return out


def _one(loo: Any, table: pd.DataFrame, feats: list[str], groups: np.ndarray
         ) -> dict[str, Any]:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = loo(table[feats].to_numpy(dtype=float), table["wear"].to_numpy(dtype=float),
                      groups, coverage=0.9)
    except ToolwatchError as exc:
        return {"error": " ".join(str(exc).split())}
    pred = res.predictions
    mon = (table["layer"] >= 3).to_numpy()
    err = np.abs(pred["estimate"].to_numpy(dtype=float) - pred["vb"].to_numpy(dtype=float))
    lo = pred["lower"].to_numpy(dtype=float)
    hi = pred["upper"].to_numpy(dtype=float)
    bounded = np.isfinite(lo) & np.isfinite(hi)
    covered = pred["covered"].to_numpy(dtype=bool)
    return {
        "groups": int(len(np.unique(groups))), "snapshots": int(mon.sum()),
        "median_abs_error_um": float(np.median(err[mon])),
        "coverage": float(covered[mon].mean()),
        "share_unbounded": float((~bounded[mon]).mean()),
        "median_width_um": (float(np.median((hi - lo)[mon & bounded]))
                            if (mon & bounded).any() else None),
        "median_abs_error_all_layers_um": float(res.median_abs_error),
        "coverage_all_layers": float(res.coverage),
        "target": "median absolute error <= 30 um, coverage 85-95 % (issue 13)",
    }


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
