"""One extractor configuration: the same object from CLI flags, a TOML file and Python.

:class:`ExtractConfig` holds every choice of a feature extraction: which features, the
NOFRF band and orders, the model rate, the excitation amplitude, the NARX lags, degree,
terms and structure, log features, channel scaling, and how the recordings are cut
(length, every) and read (input and output channel, sampling rate). The keys of a TOML
file (``--config extract.toml``) are its field names, each also a CLI flag of the same
name (``model_rate`` is ``--model-rate``); docs/extract.md is the schema.

The defaults adapt to the recording: without a model rate, the model rate is the largest
of :data:`STANDARD_MODEL_RATES` at or below the sampling rate, and a band whose top order
does not fit under 0.4 times that rate is refused before any extraction.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from toolwatch._errors import DataError, FileFormatError

__all__ = ["BAND_FRACTION", "READING_KEYS", "STANDARD_MODEL_RATES", "ExtractConfig",
           "config_from_cli", "config_keys",
           "extractor_from_mapping", "load_config", "model_rate_for", "recording_rates"]

#: Model rates the default picks from (Hz): the paper's 51.2 kHz / 20 and the binary and
#: decimal fractions of common DAQ rates, largest first. All are multiples of 0.25 Hz.
STANDARD_MODEL_RATES = (2560.0, 2048.0, 2000.0, 1280.0, 1024.0, 1000.0, 640.0, 512.0,
                        500.0, 320.0, 256.0, 250.0, 200.0, 128.0, 125.0, 100.0, 64.0, 50.0)

#: The top NOFRF order's band must end below this fraction of the model rate: the
#: decimation filter is flat to 0.8 of the new Nyquist frequency (0.4 of the rate).
BAND_FRACTION = 0.4

_FEATURES = ("nofrf", "stats")
#: Keys that say how recordings are read and cut, not how features are computed.
READING_KEYS = ("length", "every", "input", "output", "fs")
#: Keys that only the NOFRF features use (an error with features = "stats").
_NOFRF_KEYS = ("band", "orders", "model_rate", "detrend", "amplitude", "amplitude_fraction", "lags",
               "degree", "terms", "structure", "log", "scaling", "resolution", "duration")
#: Keys of a stored extractor configuration (the feature table's and the monitor file's
#: ``to_config()``), recognised by :func:`extractor_from_mapping`.
_STORED_KEYS = frozenset({"preprocess", "identify", "model_structure"})


def _flag(key: str) -> str:
    return "--" + key.replace("_", "-")


@dataclass(frozen=True)
class ExtractConfig:
    """Every choice of one feature extraction (docs/extract.md).

    Parameters
    ----------
    features : {"nofrf", "stats"}
        The paper's NOFRF features, or its 8 signal statistics of one channel.
    band : (float, float)
        NOFRF excitation band ``[f1, f2]`` in Hz (paper: 167-177 around the 172.41 Hz
        tooth passing frequency).
    orders : int
        Highest NOFRF order ``N``.
    model_rate : float or None
        Rate the segments are decimated to before identification; None: the largest of
        :data:`STANDARD_MODEL_RATES` at or below the recording's rate.
    detrend : {"linear", "constant", "none"}
        Remove each segment's least-squares line, its mean, or nothing, before the
        decimation.
    amplitude : "operating", "paper" or float
        Excitation amplitude of the Volterra convergence check.
    amplitude_fraction : float
        Fraction of the operating level (with ``amplitude = "operating"``).
    lags : (int, int)
        NARX maximum output and input lags ``(ny, nu)``.
    degree : int
        NARX polynomial degree.
    terms : int
        Most terms FROLS selects.
    structure : {"segment", "life"}
        Terms selected per segment (paper) or once per tool life.
    log : bool
        Features ``log10 |G_n|``.
    scaling : "none", "metadata" or (float, float)
        Channel units: as recorded, divided by the file's sensor sensitivity (g), or
        divided by two declared factors.
    resolution : float
        NOFRF bin spacing in Hz.
    duration : float
        Time span of the Eq. 17 excitation in s.
    stats_channel : {"output", "input"}
        The channel of the signal statistics (``features = "stats"``).
    length, every : float
        Snapshot length and spacing in s (paper: 1 s every 5 s).
    input, output : str or None
        Input (spindle) and output (base) channel names; None: the file's roles.
    fs : float or None
        Sampling rate in Hz where the files do not store it.

    Examples
    --------
    >>> cfg = ExtractConfig.from_mapping({"band": [60, 64], "orders": 2})
    >>> cfg.resolved_model_rate(1000.0)
    1000.0
    >>> ExtractConfig().resolved_model_rate(51200.0)
    2560.0
    """

    features: str = "nofrf"
    band: tuple[float, float] = (167.0, 177.0)
    orders: int = 3
    model_rate: float | None = None
    detrend: str = "linear"
    amplitude: str | float = "operating"
    amplitude_fraction: float = 1.0
    lags: tuple[int, int] = (4, 4)
    degree: int = 3
    terms: int = 20
    structure: str = "segment"
    log: bool = False
    scaling: str | tuple[float, float] = "none"
    resolution: float = 0.25
    duration: float = 2.0
    stats_channel: str = "output"
    length: float = 1.0
    every: float = 5.0
    input: str | None = None
    output: str | None = None
    fs: float | None = None

    def __post_init__(self) -> None:
        _check(self)

    # ------------------------------------------------------------------ construction
    @classmethod
    def keys(cls) -> list[str]:
        """The valid keys (field names), in schema order."""
        return [f.name for f in fields(cls)]

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], source: str = "the configuration"
                     ) -> ExtractConfig:
        """A configuration from a dict of keys (a TOML table, a service request).

        An unknown key is a one-line :class:`DataError` naming it and the nearest valid
        key; values are checked as the constructor checks them.
        """
        if not isinstance(mapping, Mapping):
            raise DataError(f"{source} must be a table of keys, got {type(mapping).__name__}")
        check_keys(mapping, cls.keys(), source)
        values = {k: _plain(v) for k, v in mapping.items()}
        try:
            return cls(**values)
        except DataError as exc:
            raise DataError(f"{source}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """JSON and TOML friendly values (tuples as lists, None for unset)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def updated(self, **changes: Any) -> ExtractConfig:
        """A copy with ``changes`` (None values are left out: a flag not given)."""
        given = {k: _plain(v) for k, v in changes.items() if v is not None}
        check_keys(given, self.keys(), "the options")
        return replace(self, **given)

    # ------------------------------------------------------------------ derived
    @property
    def channels(self) -> tuple[str, str] | None:
        """``(input, output)`` channel names, or None for the file's roles."""
        if self.input is None or self.output is None:
            return None
        return (self.input, self.output)

    @property
    def extraction(self) -> dict[str, Any]:
        """How the recordings are read and cut, as the feature table stores it."""
        return {"channels": None if self.channels is None else list(self.channels),
                "fs": self.fs, "length": float(self.length), "every": float(self.every)}

    def resolved_model_rate(self, fs: float, *, check_band: bool = True,
                            where: str = "") -> float:
        """The model rate for recordings at ``fs`` Hz, refused with one line if unusable.

        ``model_rate`` if given (at most ``fs``), else :func:`model_rate_for`. With
        ``check_band`` the top order's band ``orders x f2`` must lie below
        :data:`BAND_FRACTION` of it. ``where`` names the recording in the message.
        """
        fs = float(fs)
        at = f" ({where})" if where else ""
        if self.model_rate is not None:
            rate = float(self.model_rate)
            if rate > fs * (1 + 1e-9):
                raise DataError(f"--model-rate {rate:g} Hz is above the sampling rate "
                                f"{fs:g} Hz{at}; toolwatch only decimates: give "
                                f"--model-rate <= {fs:g} or leave it out (the default adapts "
                                "to the recording)")
            given = True
        else:
            rate = model_rate_for(fs, where)
            given = False
        if check_band and self.features == "nofrf":
            top = self.orders * self.band[1]
            if not top < BAND_FRACTION * rate:
                how = "--model-rate" if given else "the model rate"
                raise DataError(
                    f"the order-{self.orders} band of --band {self.band[0]:g} "
                    f"{self.band[1]:g} reaches {top:g} Hz, not below {BAND_FRACTION:g} x "
                    f"{how} {rate:g} Hz = {BAND_FRACTION * rate:g} Hz (recording "
                    f"{where + ' ' if where else ''}at {fs:g} Hz); give --band F1 F2 with "
                    f"{self.orders} x F2 < {BAND_FRACTION * rate:g} Hz, fewer --orders, or "
                    "--features stats")
        return rate

    def preprocessor(self, fs: float, *, check_band: bool = True) -> Any:
        """The pre-processing of segments at ``fs`` Hz: detrend, decimation."""
        from toolwatch.preprocess import Preprocessor

        return Preprocessor(detrend=self._detrend,
                            target_fs=self.resolved_model_rate(fs, check_band=check_band))

    @property
    def _detrend(self) -> Any:
        return None if self.detrend == "none" else self.detrend

    def identify_options(self) -> dict[str, Any]:
        """The :func:`toolwatch.narx.identify` options that differ from its defaults."""
        out: dict[str, Any] = {}
        if self.lags != (4, 4):
            out["ny"], out["nu"] = self.lags
        if self.degree != 3:
            out["degree"] = self.degree
        if self.terms != 20:
            out["max_terms"] = self.terms
        return out

    def extractor(self, fs: float, *, where: str = "") -> Any:
        """The feature extractor for recordings at ``fs`` Hz (a one-line error if unusable).

        With ``structure = "life"`` the extractor still needs the life's terms
        (:func:`toolwatch.features.select_structure`, ``with_structure``).
        """
        if self.features == "stats":
            from toolwatch.features import SignalStatsExtractor

            return SignalStatsExtractor(channel=self.stats_channel)
        from toolwatch.features import NofrfExtractor
        from toolwatch.preprocess import Preprocessor

        rate = self.resolved_model_rate(fs, where=where)
        extractor = NofrfExtractor(
            preprocess=Preprocessor(detrend=self._detrend, target_fs=rate),
            identify=self.identify_options(), band=self.band, orders=self.orders,
            duration=self.duration, amplitude=self.amplitude, resolution=self.resolution,
            amplitude_fraction=self.amplitude_fraction, structure=self.structure,
            log=self.log, scaling=self.scaling)
        extractor.plan(rate)  # the excitation at this rate: its errors now, not per segment
        return extractor

    def extractor_for_files(self, files: Sequence[str | os.PathLike[str]]) -> Any:
        """The extractor for these recordings, refused before any extraction if unusable.

        Each file is opened (not read) for its sampling rate; the model rate is chosen
        for the lowest one, so every recording is decimated to the same rate.
        """
        if self.features == "stats":
            return self.extractor(0.0)
        rates = recording_rates(files, self.channels, self.fs, skip_unreadable=True)
        if not rates:
            if not files:
                raise DataError("no recordings given; pass one or more files to extract")
            recording_rates(files[:1], self.channels, self.fs)  # raises the first reason
        path, fs = min(rates.items(), key=lambda item: item[1])
        return self.extractor(fs, where=Path(path).name)


def check_keys(mapping: Mapping[str, Any], valid: Sequence[str], source: str) -> None:
    """A one-line DataError for the first unknown key, naming the nearest valid one."""
    for key in mapping:
        if key not in valid:
            near = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.5)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise DataError(f"{source}: unknown key {key!r}; {hint}valid keys: "
                            f"{', '.join(valid)} (docs/extract.md)")


def _plain(value: Any) -> Any:
    """Lists (TOML arrays) as tuples, so equal configurations compare equal."""
    return tuple(value) if isinstance(value, list) else value


def _number(value: Any, key: str, *, integer: bool = False, positive: bool = True) -> Any:
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DataError(f"{key} ({_flag(key)}) must be {kind}, got {value!r}")
    if integer and (not float(value).is_integer()):
        raise DataError(f"{key} ({_flag(key)}) must be {kind}, got {value!r}")
    if integer and positive and value < 1:
        raise DataError(f"{key} must be >= 1 ({_flag(key)}), got {value!r}")
    if not math.isfinite(value) or (positive and not value > 0):
        raise DataError(f"{key} ({_flag(key)}) must be a positive number, got {value!r}")
    return int(value) if integer else float(value)


def _pair(value: Any, key: str, what: str, *, integer: bool = False) -> tuple[Any, Any]:
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise DataError(f"{key} ({_flag(key)}) must be two {what}, got {value!r}")
    a, b = (_number(v, key, integer=integer) for v in value)
    return (a, b)


def _choice(value: Any, key: str, choices: Sequence[str]) -> str:
    if value not in choices:
        raise DataError(f"{key} ({_flag(key)}) must be {' or '.join(map(repr, choices))}, "
                        f"got {value!r}")
    return str(value)


def _check(c: ExtractConfig) -> None:
    """Check and normalise every field in place (frozen: via object.__setattr__)."""
    from toolwatch.features._units import check_scaling

    def put(key: str, value: Any) -> None:
        object.__setattr__(c, key, value)

    put("features", _choice(c.features, "features", _FEATURES))
    band = _pair(c.band, "band", "numbers F1 F2 in Hz")
    if not band[0] < band[1]:
        raise DataError(f"band [{band[0]:g}, {band[1]:g}] Hz is empty: --band F1 F2 needs "
                        "F1 < F2")
    put("band", band)
    put("orders", _number(c.orders, "orders", integer=True))
    if c.model_rate is not None:
        put("model_rate", None if c.model_rate == "auto"
            else _number(c.model_rate, "model_rate"))
    amplitude: Any = c.amplitude
    if isinstance(amplitude, str) and amplitude not in ("operating", "paper"):
        try:
            amplitude = float(amplitude)
        except ValueError:
            raise DataError(f"amplitude (--amplitude) must be 'operating', 'paper' or a "
                            f"number > 0, got {c.amplitude!r}") from None
    if not isinstance(amplitude, str):
        if isinstance(amplitude, bool) or not isinstance(amplitude, int | float) \
                or not (math.isfinite(amplitude) and amplitude > 0):
            raise DataError(f"the excitation amplitude (--amplitude) must be > 0, got "
                            f"{c.amplitude!r}; give a positive number, 'operating' or "
                            "'paper'")
        put("amplitude", float(amplitude))
    put("detrend", _choice(c.detrend, "detrend", ("linear", "constant", "none")))
    put("amplitude_fraction", _number(c.amplitude_fraction, "amplitude_fraction"))
    put("lags", _pair(c.lags, "lags", "positive integers NY NU", integer=True))
    put("degree", _number(c.degree, "degree", integer=True))
    put("terms", _number(c.terms, "terms", integer=True))
    put("structure", _choice(c.structure, "structure", ("segment", "life")))
    if not isinstance(c.log, bool):
        raise DataError(f"log (--log) must be true or false, got {c.log!r}")
    scaling: Any = c.scaling
    if isinstance(scaling, str) and "," in scaling:
        try:
            scaling = tuple(float(p) for p in scaling.split(","))
        except ValueError:
            raise DataError(f"scaling (--scaling) must be none, metadata or SU,SY (two "
                            f"numbers), got {c.scaling!r}") from None
    try:
        put("scaling", check_scaling(scaling))
    except DataError:
        raise DataError(f"scaling (--scaling) must be none, metadata or SU,SY (two numbers), "
                        f"got {c.scaling!r}") from None
    put("resolution", _number(c.resolution, "resolution"))
    put("duration", _number(c.duration, "duration"))
    put("stats_channel", _choice(c.stats_channel, "stats_channel", ("output", "input")))
    put("length", _number(c.length, "length"))
    put("every", _number(c.every, "every"))
    for key in ("input", "output"):
        value = getattr(c, key)
        if value is not None and not isinstance(value, str | int):
            raise DataError(f"{key} ({_flag(key)}) must be a channel name, got {value!r}")
        if value is not None:
            put(key, str(value))
    if (c.input is None) != (c.output is None):
        raise DataError("give both input and output channels (--input, --output), or "
                        "neither")
    if c.fs is not None:
        put("fs", _number(c.fs, "fs"))
    if c.features == "stats":
        changed = [k for k in _NOFRF_KEYS if getattr(c, k) != _DEFAULTS[k]]
        if changed:
            raise DataError(f"{', '.join(_flag(k) for k in changed)} apply to the NOFRF "
                            "features only; drop them or use --features nofrf")


_DEFAULTS: dict[str, Any] = {f.name: f.default for f in fields(ExtractConfig)}


def model_rate_for(fs: float, where: str = "") -> float:
    """The default model rate: the largest of :data:`STANDARD_MODEL_RATES` at or below fs.

    Examples
    --------
    >>> model_rate_for(51200.0), model_rate_for(10000.0), model_rate_for(1000.0)
    (2560.0, 2560.0, 1000.0)
    >>> model_rate_for(250.0)
    250.0
    """
    fs = float(fs)
    for rate in STANDARD_MODEL_RATES:
        if rate <= fs * (1 + 1e-9):
            return rate
    at = f" ({where})" if where else ""
    raise DataError(f"the sampling rate {fs:g} Hz{at} is below the lowest model rate "
                    f"{STANDARD_MODEL_RATES[-1]:g} Hz; record at {STANDARD_MODEL_RATES[-1]:g}"
                    " Hz or more, or use --features stats")


def load_config(path: str | os.PathLike[str]) -> ExtractConfig:
    """Read an extractor configuration from a TOML file (keys of :class:`ExtractConfig`)."""
    return ExtractConfig.from_mapping(config_keys(path), source=Path(path).name)


def config_keys(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The keys a TOML configuration file sets (checked), without the defaults."""
    p = Path(path)
    if not p.is_file():
        raise FileFormatError(f"no configuration file at {p}; write a TOML file with the "
                              "keys of docs/extract.md, e.g. band = [167, 177]")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{p.name} is not a TOML file ({' '.join(str(exc).split())});"
                              " write key = value lines, e.g. orders = 3") from None
    ExtractConfig.from_mapping(doc, source=p.name)  # the checks, with the file's name
    return dict(doc)


def config_from_cli(config_path: str | os.PathLike[str] | None = None, **flags: Any
                    ) -> ExtractConfig:
    """The configuration of a command: the TOML file's keys, then the flags given.

    Parameters
    ----------
    config_path : path, optional
        The ``--config`` file (TOML).
    **flags
        Keys of :class:`ExtractConfig` (``band``, ``orders``, ``model_rate``, ...); a
        None value is a flag not given and leaves the file's (or the default) value.
    """
    base = ExtractConfig() if config_path is None else load_config(config_path)
    try:
        return base.updated(**flags)
    except DataError as exc:
        text = str(exc).removeprefix("the options: ")
        raise DataError(text) from None


def recording_rates(files: Sequence[str | os.PathLike[str]],
                    channels: Sequence[str] | None = None, fs: float | None = None,
                    *, skip_unreadable: bool = False) -> dict[str, float]:
    """The sampling rate of each recording (opened, not read), by path.

    With ``skip_unreadable`` a file that cannot be opened is left out (a batch then
    records it as a failed row) instead of raising its one-line reason.
    """
    from toolwatch._errors import ToolwatchError
    from toolwatch.io import read

    out: dict[str, float] = {}
    for f in files:
        try:
            with read(f, channels=None if channels is None else tuple(channels),
                      fs=fs) as rec:
                out[os.fspath(f)] = float(rec.fs)
        except (ToolwatchError, OSError):
            if not skip_unreadable:
                raise
    return out


def extractor_from_mapping(mapping: Mapping[str, Any], fs: float | None = None) -> Any:
    """A feature extractor from a dict: the :class:`ExtractConfig` keys or a stored config.

    Parameters
    ----------
    mapping : mapping
        Either the keys of :class:`ExtractConfig` (as in a TOML file, e.g. ``{"band":
        [60, 64], "model_rate": 1000}``), or an extractor's stored ``to_config()`` (the
        feature table's and the monitor file's ``extractor``, recognised by its
        ``preprocess``, ``identify`` or ``model_structure`` keys or ``kind``).
    fs : float, optional
        The recordings' sampling rate, for the default model rate; without it the model
        rate is ``model_rate`` or 2560 Hz.

    Raises
    ------
    DataError
        An unknown key (naming the nearest valid one) or an unusable value.
    """
    from toolwatch.features import from_config

    if not isinstance(mapping, Mapping):
        raise DataError(f"an extractor configuration is a dict of keys, got "
                        f"{type(mapping).__name__}")
    if "kind" in mapping or _STORED_KEYS & set(mapping):
        return from_config(dict(mapping))
    config = ExtractConfig.from_mapping(mapping, source="the extractor configuration")
    rate = fs if fs is not None else (config.model_rate or STANDARD_MODEL_RATES[0])
    return config.extractor(rate)
