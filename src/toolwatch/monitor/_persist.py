"""The monitor file: one JSON document holding everything a trained monitor scores with.

``"format": "toolwatch.monitor/1"``. Besides the fitted state, the file has three opaque
slots that other stages fill: ``extractor`` (the feature extractor's configuration, as
the feature table's Parquet metadata carries it), ``extraction`` (how the training
recordings were read and cut: ``{"channels", "fs", "length", "every"}``, the table's
``extraction`` entry) and ``wear_estimate`` (the wear regression of
``monitor/_wear.py``). With the first two a monitor file is self-contained: ``watch``
and the service cut the same snapshots and compute the same features as training.
Keys a file lacks load as their defaults, so files written before a slot existed still
load.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolwatch._errors import FileFormatError
from toolwatch.monitor._engines import Engine, MewmaEngine, SpeEngine, T2Engine
from toolwatch.monitor._pca import PcaModel

if TYPE_CHECKING:
    from toolwatch.monitor._monitor import Monitor

FORMAT = "toolwatch.monitor/1"


def monitor_to_dict(mon: Monitor) -> dict[str, Any]:
    """Everything needed to score without the training data, as JSON types."""
    import scipy
    import sklearn

    from toolwatch import __version__

    eng = mon.engine_
    W = None if isinstance(eng, SpeEngine) else eng.W.tolist()
    chart: dict[str, Any] = {"W": W,
                             "sim_mean": eng.sim_mean.tolist(),
                             "sim_cov": np.atleast_2d(eng.sim_cov).tolist()}
    if mon.z_bar_ is not None:
        chart["z_bar"] = np.asarray(mon.z_bar_).tolist()
        chart["C_bar"] = np.asarray(mon.C_bar_).tolist()
    return {
        "format": FORMAT,
        "config": mon.get_params(),
        "versions": {"toolwatch": __version__, "numpy": np.__version__,
                     "scipy": scipy.__version__, "scikit-learn": sklearn.__version__},
        "n_features_in": mon.n_features_in_,
        "feature_names": list(mon.feature_names_in_),
        "standardization": {"mean": mon.mean_.tolist(), "scale": mon.scale_.tolist()},
        "pca": None if mon.pca_ is None else mon.pca_.to_dict(),
        "n_components": mon.n_components_,
        "dropped_components": list(mon.dropped_components_),
        "chart": chart,
        "ucl": float(mon.ucl_),
        "train_statistic": mon.train_statistic_.tolist(),
        "train_state": mon.train_state_,
        "state": mon.state_,
        "arl_report": mon.arl_report_,
        "extra": getattr(mon, "extra_", {}),
        "training_check": getattr(mon, "training_check_", None),
        "n_rounds": getattr(mon, "n_rounds_", None),
        "round_covariance": None if getattr(mon, "between_round_covariance_", None) is None
        else {"between": np.asarray(mon.between_round_covariance_).tolist(),
              "within": np.asarray(mon.within_round_covariance_).tolist()},
        "extractor": getattr(mon, "extractor_", None),
        "extraction": getattr(mon, "extraction_", None),
        "wear_estimate": getattr(mon, "wear_estimate_", None),
    }


def engine_from(mon: Monitor, ch: dict[str, Any]) -> Engine:
    """Rebuild the chart engine of ``mon`` from the file's ``chart`` section."""
    sim_mean = np.asarray(ch["sim_mean"], dtype=float)
    sim_cov = np.asarray(ch["sim_cov"], dtype=float)
    eng: Engine
    if mon.chart == "spe":
        assert mon.pca_ is not None
        eng = SpeEngine(mon.pca_.loadings, mon.pca_.residual_loadings)
    elif mon.chart == "t2":
        eng = T2Engine(np.asarray(ch["z_bar"], dtype=float), np.asarray(ch["W"], dtype=float),
                       int(mon.window), mon.scale)
    else:
        eng = MewmaEngine(np.asarray(ch["z_bar"], dtype=float),
                          np.asarray(ch["W"], dtype=float), float(mon.lam),
                          mon.mewma_covariance)
    eng.sim_mean, eng.sim_cov = sim_mean, sim_cov
    return eng


def monitor_from_dict(cls: type[Monitor], d: dict[str, Any]) -> Monitor:
    """Rebuild a trained monitor from :func:`monitor_to_dict` output."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise FileFormatError(f"not a toolwatch monitor (format {got!r}, expected {FORMAT!r})")
    try:
        config = dict(d["config"])
        if isinstance(config.get("arl_estimates"), list):  # a tuple, as JSON writes it
            config["arl_estimates"] = tuple(config["arl_estimates"])
        mon = cls(**config)
        mon.n_features_in_ = int(d["n_features_in"])
        mon.feature_names_in_ = list(d["feature_names"])
        mon.mean_ = np.asarray(d["standardization"]["mean"], dtype=float)
        mon.scale_ = np.asarray(d["standardization"]["scale"], dtype=float)
        mon.pca_ = None if d["pca"] is None else PcaModel.from_dict(d["pca"])
        mon.n_components_ = int(d["n_components"])
        mon.dropped_components_ = tuple(d["dropped_components"])
        ch = d["chart"]
        mon.z_bar_ = None if "z_bar" not in ch else np.asarray(ch["z_bar"], dtype=float)
        mon.C_bar_ = None if "C_bar" not in ch else np.asarray(ch["C_bar"], dtype=float)
        mon.engine_ = engine_from(mon, ch)
        mon.ucl_ = float(d["ucl"])
        mon.train_statistic_ = np.asarray(d["train_statistic"], dtype=float)
        mon.labels_ = mon.train_statistic_ > mon.ucl_
        mon.train_state_ = d["train_state"]
        mon.state_ = d["state"]
        mon.arl_report_ = d["arl_report"]
        mon.extra_ = d.get("extra", {})
        mon.training_check_ = d.get("training_check") or {
            "test": None, "in_control": None, "warning": None, "drifting": [],
            "note": "monitor file written before the training check"}
        mon.n_rounds_ = int(d.get("n_rounds") or 0)
        rc = d.get("round_covariance")
        mon.between_round_covariance_ = None if rc is None else np.asarray(rc["between"], float)
        mon.within_round_covariance_ = None if rc is None else np.asarray(rc["within"], float)
        mon.extractor_ = d.get("extractor")
        setattr(mon, "extraction_", d.get("extraction"))  # noqa: B010 - slot of this file
        mon.wear_estimate_ = d.get("wear_estimate")
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(
            f"monitor file is incomplete or corrupt ({exc!r}); retrain it"
        ) from None
    return mon


def save_monitor(path: str | Path, mon: Monitor, extra: dict[str, Any] | None = None) -> Path:
    """Write a trained monitor to one JSON file.

    Parameters
    ----------
    path : str or Path
    mon : Monitor
        A fitted monitor.
    extra : dict, optional
        Top-level slots to set before writing: ``"extractor"``, ``"extraction"`` and
        ``"wear_estimate"`` (opaque JSON dicts, stored as ``mon.extractor_`` /
        ``mon.extraction_`` / ``mon.wear_estimate_``); any other key goes into
        ``mon.extra_``.
    """
    for key, value in (extra or {}).items():
        if key == "extractor":
            mon.extractor_ = value
        elif key == "extraction":
            setattr(mon, "extraction_", value)  # noqa: B010 - slot of this file
        elif key == "wear_estimate":
            mon.wear_estimate_ = value
        else:
            mon.extra_ = {**getattr(mon, "extra_", {}), key: value}
    p = Path(path)
    p.write_text(json.dumps(monitor_to_dict(mon), indent=1))
    return p


def read_monitor_file(path: str | Path) -> dict[str, Any]:
    """The JSON document of a monitor file, with a one-line reason when it is not one."""
    p = Path(path)
    if not p.is_file():
        raise FileFormatError(f"no monitor file at {p}; train one with `toolwatch train`")
    try:
        d = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{p} is not a JSON monitor file ({exc}); retrain it") from None
    if not isinstance(d, dict):
        raise FileFormatError(f"{p} is not a toolwatch monitor (a JSON {type(d).__name__})")
    return d
