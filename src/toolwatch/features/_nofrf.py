"""The paper's features: |G_n| of a segment's NARX model over n [f1, f2] (Sec. II.C)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.features._base import unknown_key
from toolwatch.features._units import band_level, channel_scale, check_scaling
from toolwatch.narx import ModelStructure, NarxModel, fit_structure, identify
from toolwatch.nofrf import (
    PAPER_AMPLITUDE,
    PAPER_BAND,
    PAPER_DURATION,
    PAPER_RESOLUTION,
    Excitation,
    NofrfConvergenceWarning,
    NofrfPlan,
    NofrfResult,
    VolterraCheck,
    frequency_label,
    volterra_check,
)
from toolwatch.nofrf._gales import check_orders
from toolwatch.preprocess import Preprocessor

__all__ = ["DEFAULT_MODEL_FS", "NofrfExtractor"]

#: Model rate of the default pre-processing: 51.2 kHz / 20, above 4 x the 531 Hz top band.
DEFAULT_MODEL_FS = 2560.0

_CONFIG_KEYS = {"kind", "preprocess", "identify", "band", "orders", "duration", "amplitude",
                "resolution", "amplitude_fraction", "structure", "model_structure", "log",
                "scaling"}

#: Per-segment values the extractor reports beside the features (extra table columns).
INFO_COLUMNS = ("excitation_amplitude", "input_level", "scale_u", "scale_y",
                "convergence_ratio", "volterra_residual")

#: identify() options that only the term selection uses (not a fixed-structure refit).
_SELECTION_KEYS = {"max_terms", "criterion", "err_tol", "max_bytes"}
_IDENTIFY_DEFAULTS = {"ny": 4, "nu": 4, "degree": 3, "constant": False}


class NofrfExtractor:
    """Feature extractor: pre-process -> identify a NARX model -> GALEs -> ``|G_n|`` on bands.

    The defaults reproduce the paper's setting: the Eq. 17 excitation over [167, 177] Hz for
    ``-1 <= t <= 1``, orders 1-3 on ``n [167, 177]`` Hz at 0.25 Hz (41 + 81 + 121 = 243
    features), a 51.2 kHz segment detrended and decimated to 2560 Hz, and the
    :func:`toolwatch.narx.identify` defaults (lags 4/4, degree 3, 20 terms, λ tuned), the
    terms selected per segment.

    Parameters
    ----------
    preprocess : Preprocessor or dict, optional
        Pre-processing (default ``Preprocessor(detrend="linear", target_fs=2560.0)``).
    identify : dict, optional
        Keyword arguments of :func:`toolwatch.narx.identify` (``fs`` is the pre-processed
        rate). With a fixed structure, the selection options (``max_terms``,
        ``criterion``, ``err_tol``) apply to :func:`select_structure` and the rest
        (``lam``, ``validation``, ...) to each segment's refit.
    band : (float, float)
        Excitation band ``[f1, f2]`` in Hz.
    orders : int
        Highest NOFRF order ``N``.
    duration : float
        Time span of the Eq. 17 excitation.
    amplitude : "operating", "paper" or float
        Excitation amplitude ``A`` of Eq. 17 at which the Volterra series is checked
        (``G_n`` itself does not depend on it): ``"operating"`` (default) matches, per
        segment, the excitation's RMS over its record to ``amplitude_fraction`` times the
        RMS of the pre-processed (scaled) input in the band, the level the model works at;
        ``"paper"`` is ``3 / (2 pi)``; a number is used as is.
    amplitude_fraction : float
        The stated fraction of the operating level (default 1).
    resolution : float
        Bin spacing of the NOFRFs in Hz (the excitation is zero padded to ``fs /
        resolution`` samples); the model rate must be a multiple of it.
    structure : "segment", "life", ModelStructure or dict
        ``"segment"`` (default, the paper's): FROLS selects each segment's terms.
        ``"life"``: one term set per tool life, re-estimating only the coefficients per
        segment; give the terms with :meth:`with_structure` (from
        :func:`select_structure` on the tool's training segments) or pass the
        :class:`~toolwatch.narx.ModelStructure` (or its ``to_dict()``) here.
    log : bool
        Features ``log10 |G_n|`` instead of ``|G_n|`` (a zero ``|G_n|`` is then an error
        for that segment).
    scaling : "none", "metadata" or (float, float)
        Channel scaling applied before everything else: ``"none"`` (recorded units),
        ``"metadata"`` (each channel divided by its sensor sensitivity from the file, so
        the signals are in g; see :func:`toolwatch.features.channel_scale`), or two
        declared factors ``(s_u, s_y)`` the input and output are divided by.

    Notes
    -----
    The ``(u*)^n`` spectra on the bands depend only on the excitation; they are computed
    once per model rate (:class:`toolwatch.nofrf.NofrfPlan`) and reused for every segment.
    Since ``y_n`` scales as ``A^n`` and ``(u*)^n`` too, ``G_n`` is computed once at the
    plan's amplitude and the convergence is checked at the segment's own amplitude by
    rescaling (:func:`toolwatch.nofrf.volterra_check`, orders up to ``N + 2`` and the
    model's simulated response).
    """

    kind = "nofrf"

    def __init__(
        self,
        preprocess: Preprocessor | dict[str, Any] | None = None,
        identify: dict[str, Any] | None = None,
        band: tuple[float, float] = PAPER_BAND,
        orders: int = 3,
        duration: float = PAPER_DURATION,
        amplitude: str | float = "operating",
        resolution: float = PAPER_RESOLUTION,
        *,
        amplitude_fraction: float = 1.0,
        structure: str | ModelStructure | dict[str, Any] = "segment",
        log: bool = False,
        scaling: str | tuple[float, float] | list[float] = "none",
        model_structure: ModelStructure | dict[str, Any] | None = None,
    ) -> None:
        if preprocess is None:
            preprocess = Preprocessor(detrend="linear", target_fs=DEFAULT_MODEL_FS)
        elif isinstance(preprocess, dict):
            preprocess = Preprocessor.from_config(preprocess)
        elif not isinstance(preprocess, Preprocessor):
            raise DataError(f"preprocess must be a Preprocessor or its config dict, got "
                            f"{type(preprocess).__name__}")
        self.preprocess = preprocess
        identify = dict(identify or {})
        if "fs" in identify:
            raise DataError("do not set 'fs' in identify: the model rate is the "
                            "pre-processed rate (set preprocess target_fs instead)")
        self.identify = identify
        f1, f2 = (float(v) for v in band)
        if not (0 < f1 < f2):
            raise DataError(f"band must be (f1, f2) with 0 < f1 < f2 Hz, got {band!r}")
        self.band = (f1, f2)
        self.orders = check_orders(orders)
        self.duration = float(duration)
        self.amplitude = _check_amplitude(amplitude)
        fraction = float(amplitude_fraction)
        if not (math.isfinite(fraction) and fraction > 0):
            raise DataError(f"amplitude_fraction must be a positive number, got "
                            f"{amplitude_fraction!r}")
        self.amplitude_fraction = fraction
        self.resolution = float(resolution)
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise DataError(f"resolution must be a positive number of Hz, got {resolution!r}")
        if not isinstance(log, bool):
            raise DataError(f"log must be true or false, got {log!r}")
        self.log = log
        self.scaling = check_scaling(scaling)
        if isinstance(structure, str):
            if structure not in ("segment", "life"):
                raise DataError(f"structure must be 'segment', 'life' or a model structure, "
                                f"got {structure!r}")
            self.structure = structure
        else:
            self.structure, model_structure = "life", structure
        self.model_structure: ModelStructure | None = None
        if model_structure is not None:
            if self.structure != "life":
                raise DataError("a model structure was given with structure='segment'; use "
                                "structure='life' to fit it")
            self.model_structure = self._checked(ModelStructure.from_dict(model_structure))
        self._plans: dict[float, NofrfPlan] = {}

    # ------------------------------------------------------------------ structure
    def _orders_of_dictionary(self) -> dict[str, Any]:
        return {k: self.identify.get(k, v) for k, v in _IDENTIFY_DEFAULTS.items()}

    def _checked(self, structure: ModelStructure, fs: float | None = None) -> ModelStructure:
        fs = self.preprocess.target_fs if fs is None else fs
        structure.check(**self._orders_of_dictionary(), fs=fs)
        return structure

    def with_structure(self, structure: ModelStructure | dict[str, Any]) -> NofrfExtractor:
        """A copy of this extractor fitting ``structure``'s terms on every segment.

        Raises a one-line DataError when the structure's lags, degree or model rate do not
        match this extractor's.
        """
        config = self.to_config()
        config["structure"] = "life"
        config["model_structure"] = ModelStructure.from_dict(structure).to_dict()
        return NofrfExtractor.from_config(config)

    # ------------------------------------------------------------------ interface
    @property
    def names(self) -> list[str]:
        """``"G<n>@<f>Hz"`` (``"log10G<n>@<f>Hz"`` with ``log``) for every bin of ``n [f1, f2]``."""
        out = []
        tol = 1e-6
        prefix = "log10" if self.log else ""
        for n in range(1, self.orders + 1):
            lo = math.ceil(n * self.band[0] / self.resolution - tol)
            hi = math.floor(n * self.band[1] / self.resolution + tol)
            out += [prefix + frequency_label(n, k * self.resolution) for k in range(lo, hi + 1)]
        return out

    @property
    def info_columns(self) -> list[str]:
        """Per-segment values :meth:`extract_info` reports beside the features."""
        return list(INFO_COLUMNS)

    def plan(self, fs: float) -> NofrfPlan:
        """The excitation spectra at model rate ``fs`` (built once per rate)."""
        key = float(fs)
        if key not in self._plans:
            excitation = Excitation.sinc(*self.band, key, duration=self.duration,
                                         amplitude=self._plan_amplitude,
                                         resolution=self.resolution)
            self._plans[key] = NofrfPlan(excitation, self.orders, "characteristic")
        return self._plans[key]

    @property
    def _plan_amplitude(self) -> float:
        if self.amplitude == "operating":
            return 1.0
        return PAPER_AMPLITUDE if self.amplitude == "paper" else float(self.amplitude)

    def prepare(self, u: np.ndarray, y: np.ndarray, fs: float,
                channel_properties: Mapping[str, Mapping[str, Any]] | None = None
                ) -> tuple[np.ndarray, np.ndarray, float, tuple[float, float]]:
        """Scale the channels (``scaling``) and pre-process: ``(u, y, model fs, (s_u, s_y))``."""
        s_u, s_y = channel_scale(self.scaling, channel_properties)
        ua = np.asarray(u, dtype=float)
        ya = np.asarray(y, dtype=float)
        if (s_u, s_y) != (1.0, 1.0):
            ua, ya = ua / s_u, ya / s_y
        pre = self.preprocess.apply(ua, ya, fs)
        return pre.u, pre.y, pre.fs, (s_u, s_y)

    def _fit(self, u: np.ndarray, y: np.ndarray, fs: float) -> NarxModel:
        if self.structure == "segment":
            return identify(u, y, fs=fs, **self.identify)
        if self.model_structure is None:
            raise DataError("structure='life' needs the tool's terms: select them with "
                            "toolwatch.features.select_structure(extractor, segments) and use "
                            "extractor.with_structure(structure)")
        structure = self._checked(self.model_structure, fs)
        refit = {k: v for k, v in self.identify.items()
                 if k not in _SELECTION_KEYS and k not in _IDENTIFY_DEFAULTS}
        return fit_structure(u, y, structure, **refit)

    def identify_segment(self, u: np.ndarray, y: np.ndarray, fs: float,
                         channel_properties: Mapping[str, Mapping[str, Any]] | None = None
                         ) -> NarxModel:
        """Scale and pre-process one segment, and identify (or refit) its NARX model."""
        pu, py, pfs, _ = self.prepare(u, y, fs, channel_properties)
        return self._fit(pu, py, pfs)

    def nofrf(self, model: NarxModel) -> NofrfResult:
        """NOFRFs of ``model`` at this extractor's excitation, at the model's rate."""
        return self.plan(model.fs).evaluate(model)

    def _vector(self, result: NofrfResult) -> np.ndarray:
        mags = np.concatenate([o.magnitude for o in result.orders])
        if not self.log:
            return mags
        if np.any(mags == 0):
            order = next(o for o in result.orders if np.any(o.magnitude == 0))
            fix = ("use log=False, fewer orders or a structure whose terms reach that order"
                   if self.structure == "life" else
                   "use log=False or one structure per life (structure='life'), whose "
                   "terms do not change from segment to segment")
            raise DataError(f"|G_{order.order}| is 0 on this segment (its model has no term "
                            f"reaching order {order.order}), so log10|G| is undefined; {fix}")
        return np.log10(mags)

    def extract_model(self, model: NarxModel) -> np.ndarray:
        """The feature vector ``[|G_1|, ..., |G_N|]`` (or its log10) of an identified model."""
        return self._vector(self.nofrf(model))

    def extract_info(self, u: np.ndarray, y: np.ndarray, fs: float,
                     channel_properties: Mapping[str, Mapping[str, Any]] | None = None
                     ) -> tuple[np.ndarray, dict[str, float]]:
        """Features of one segment and the values of :attr:`info_columns`.

        Parameters
        ----------
        u, y : array_like
            The raw segment, in recorded units.
        fs : float
            Its sampling rate, Hz.
        channel_properties : mapping, optional
            ``{"u": {...}, "y": {...}}`` channel properties with ``"unit"`` (for
            ``scaling="metadata"``).

        Returns
        -------
        x : ndarray
            The features.
        info : dict
            ``excitation_amplitude`` (``A`` of Eq. 17 the series was checked at),
            ``input_level`` (RMS of the scaled, pre-processed input in the band),
            ``scale_u``, ``scale_y`` (the channel factors), ``convergence_ratio`` (largest
            growth rate per order up to ``N + 2`` at ``A``) and ``volterra_residual``
            (``||y - sum_{n<=N} y_n|| / ||y||`` against the model's simulated response
            to ``A``'s excitation).

        Warns
        -----
        NofrfConvergenceWarning
            When the convergence ratio at ``A`` is >= 1.
        """
        pu, py, pfs, (s_u, s_y) = self.prepare(u, y, fs, channel_properties)
        model = self._fit(pu, py, pfs)
        plan = self.plan(model.fs)
        result = plan.evaluate(model, warn=False)
        level = band_level(pu, pfs, self.band)
        amplitude = self._amplitude_for(level, plan)
        check = volterra_check(model, result, amplitude / self._plan_amplitude)
        _warn_divergence(check, amplitude)
        info = {"excitation_amplitude": amplitude, "input_level": level, "scale_u": s_u,
                "scale_y": s_y, "convergence_ratio": check.ratio,
                "volterra_residual": check.residual}
        return self._vector(result), info

    def _amplitude_for(self, level: float, plan: NofrfPlan) -> float:
        if self.amplitude != "operating":
            return self._plan_amplitude
        unit = plan.excitation.u  # the record at amplitude 1, before padding
        rms = float(np.sqrt(np.mean(unit * unit)))
        amplitude = self.amplitude_fraction * level / rms
        if not amplitude > 0:
            raise DataError("the input has no energy in the band "
                            f"[{self.band[0]:g}, {self.band[1]:g}] Hz, so the operating "
                            "amplitude is 0; check the input channel and the band, or give "
                            "amplitude='paper' or a number")
        return amplitude

    def extract(self, u: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
        """Feature vector of one segment (:meth:`extract_info` without the values)."""
        return self.extract_info(u, y, fs)[0]

    # ------------------------------------------------------------------ config
    def to_config(self) -> dict[str, Any]:
        return {"kind": self.kind, "preprocess": self.preprocess.to_config(),
                "identify": dict(self.identify), "band": list(self.band),
                "orders": self.orders, "duration": self.duration,
                "amplitude": self.amplitude, "amplitude_fraction": self.amplitude_fraction,
                "resolution": self.resolution, "structure": self.structure,
                "model_structure": (None if self.model_structure is None
                                    else self.model_structure.to_dict()),
                "log": self.log,
                "scaling": (list(self.scaling) if isinstance(self.scaling, tuple)
                            else self.scaling)}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> NofrfExtractor:
        unknown_key(config, _CONFIG_KEYS, "NOFRF extractor option")
        kwargs = {k: v for k, v in config.items() if k != "kind"}
        if "band" in kwargs:
            kwargs["band"] = tuple(kwargs["band"])
        return cls(**kwargs)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_plans"] = {}  # rebuilt on first use; keeps pickles small
        return state

    def __repr__(self) -> str:
        return (f"NofrfExtractor(band={self.band}, orders={self.orders}, "
                f"resolution={self.resolution:g}, structure={self.structure!r}, "
                f"amplitude={self.amplitude!r}, log={self.log}, scaling={self.scaling!r}, "
                f"preprocess={self.preprocess!r})")


def _check_amplitude(amplitude: Any) -> str | float:
    """``"operating"``, ``"paper"`` or a positive number; else a one-line DataError."""
    if isinstance(amplitude, str):
        if amplitude in ("operating", "paper"):
            return amplitude
        try:
            amplitude = float(amplitude)
        except ValueError:
            raise DataError(f"amplitude must be 'operating', 'paper' or a positive number, "
                            f"got {amplitude!r}") from None
    if isinstance(amplitude, bool):
        raise DataError(f"amplitude must be 'operating', 'paper' or a positive number, "
                        f"got {amplitude!r}")
    try:
        value = float(amplitude)
    except (TypeError, ValueError):
        raise DataError(f"amplitude must be 'operating', 'paper' or a positive number, "
                        f"got {amplitude!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise DataError(f"the excitation amplitude must be > 0, got {amplitude!r}; give a "
                        "positive number, 'operating' or 'paper'")
    return value


def _warn_divergence(check: VolterraCheck, amplitude: float) -> None:
    if check.ratio >= 1.0:
        warnings.warn(
            f"the Volterra series does not converge at the excitation amplitude A = "
            f"{amplitude:.3g}: the largest growth rate per order up to order "
            f"{check.check_orders} = {check.ratio:.3g} >= 1 (the orders 1..{check.orders} "
            f"miss {check.residual:.0%} of the model's simulated response); lower the "
            "amplitude or treat the higher-order NOFRFs with care",
            NofrfConvergenceWarning, stacklevel=3,
        )
