"""Within-round scatter of the NOFRF features: per-snapshot against per-life structure.

For each simulated experiment given (a folder written by ``toolwatch simulate``), the
study's extraction runs twice on the same snapshots: the paper's per-snapshot term
selection (``structure="segment"``) and one structure per tool life selected from its
training snapshots (``structure="life"``, pooled FROLS on ``--train-where``), its
coefficients refitted per snapshot with the λ search (``life``) or by plain least
squares (``life_ls``, ``identify={"lam": 0.0}``). Per
segment it takes ``log10 mean|G_n|`` over each order's band, and reports per tool and
order the standard deviation within each round cut (min, median, max over the rounds),
the layer medians of ``log10 mean|G2|``, and the convergence columns at the operating
amplitude (median growth rate per order up to order 5, share of segments >= 1, median
Volterra residual).

Run: ``python benchmarks/bench_stable_features.py out/h13_wear out/h13_null``
(each folder from e.g. ``toolwatch simulate out/h13_wear --tools 2 --layers 6
--rounds 2 --snapshots 6``); writes ``out/bench_stable_features.json``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def _order_means(table: pd.DataFrame) -> pd.DataFrame:
    """``log10 mean|G_n|`` per segment and order, beside tool/layer/round."""
    out = table[["tool", "layer", "round", "wear"]].copy()
    for n in (1, 2, 3):
        cols = [c for c in table.columns if c.startswith(f"G{n}@")]
        with np.errstate(divide="ignore"):
            out[f"G{n}"] = np.log10(table[cols].to_numpy(float).mean(axis=1))
    return out


def _summary(table: pd.DataFrame, batch: pd.DataFrame) -> dict[str, Any]:
    means = _order_means(table)
    out: dict[str, Any] = {}
    for tool, rows in means.groupby("tool"):
        entry: dict[str, Any] = {}
        for n in (1, 2, 3):
            finite = rows[np.isfinite(rows[f"G{n}"])]
            sd = finite.groupby(["layer", "round"])[f"G{n}"].std(ddof=1).to_numpy()
            entry[f"sd_log10_G{n}"] = {"min": float(np.min(sd)), "median": float(np.median(sd)),
                                        "max": float(np.max(sd))}
            entry[f"zero_G{n}"] = int((~np.isfinite(rows[f"G{n}"])).sum())
        entry["layer_median_log10_G2"] = [
            round(float(v), 3) for v in rows.groupby("layer")["G2"].median().to_numpy()]
        entry["wear_by_layer"] = [round(float(v), 1)
                                  for v in rows.groupby("layer")["wear"].median().to_numpy()]
        mine = batch[batch["tool"].astype(str) == str(tool)]
        ratio = mine["convergence_ratio"].to_numpy(float)
        entry["convergence_ratio_median"] = float(np.nanmedian(ratio))
        entry["share_ratio_ge_1"] = float(np.mean(ratio >= 1))
        entry["volterra_residual_median"] = float(np.nanmedian(
            mine["volterra_residual"].to_numpy(float)))
        entry["excitation_amplitude_median"] = float(np.nanmedian(
            mine["excitation_amplitude"].to_numpy(float)))
        entry["n_segments"] = len(rows)
        out[str(tool)] = entry
    return out


def run(folder: Path, train_where: str, work: Path) -> dict[str, Any]:
    from toolwatch.features import NofrfExtractor, read_features
    from toolwatch.study import read_manifest
    from toolwatch.study._extract import extract_features

    manifest, _ = read_manifest(folder / "manifest.csv")
    extractors = {"segment": NofrfExtractor(), "life": NofrfExtractor(structure="life"),
                  "life_ls": NofrfExtractor(structure="life", identify={"lam": 0.0})}
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tables, gaps, _, _ = extract_features(manifest, extractors, work_dir=work,
                                              length=1.0, every=1.0,
                                              train_where=train_where)
    seconds = time.perf_counter() - t0
    result: dict[str, Any] = {"folder": str(folder), "train_where": train_where,
                              "seconds": round(seconds, 1), "gaps": gaps}
    for name in extractors:
        parts = sorted(p for p in work.glob(f"features_{name}*.parquet")
                       if p.stem == f"features_{name}"
                       or p.stem.startswith(f"features_{name}_") and name != "life"
                       or name == "life" and not p.stem.startswith("features_life_ls"))
        batch = pd.concat([read_features(p)[0] for p in parts], ignore_index=True)
        result[name] = _summary(tables[name], batch)
    result["structures"] = {t: [" ".join(f"y{v}" for v in term["y_lags"])
                                + " " + " ".join(f"u{v}" for v in term["u_lags"])
                                for term in st["terms"]]
                            for t, st in tables["life"].attrs["structures"].items()}
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--train-where", default="layer <= 2")
    parser.add_argument("-o", "--output", type=Path,
                        default=Path("out/bench_stable_features.json"))
    args = parser.parse_args()
    results = []
    for folder in args.folders:
        work = args.output.parent / f"bench_stable_{folder.name}"
        work.mkdir(parents=True, exist_ok=True)
        results.append(run(folder, args.train_where, work))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=1) + "\n")
    for res in results:
        print(res["folder"], f"({res['seconds']} s)", res["gaps"][:3])
        for name in ("segment", "life", "life_ls"):
            for tool, e in res[name].items():
                sds = " / ".join(f"{e[f'sd_log10_G{n}']['min']:.3f}-"
                                 f"{e[f'sd_log10_G{n}']['max']:.3f}" for n in (1, 2, 3))
                print(f"  {name:7s} tool {tool}: SD log10 mean|G1|,|G2|,|G3| {sds}; "
                      f"layer medians log10 mean|G2| {e['layer_median_log10_G2']}; "
                      f"ratio median {e['convergence_ratio_median']:.3g} "
                      f"(>= 1: {e['share_ratio_ge_1']:.0%}), residual median "
                      f"{e['volterra_residual_median']:.3g}")


if __name__ == "__main__":
    main()
