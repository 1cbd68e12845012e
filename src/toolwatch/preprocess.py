"""Pre-processing of a snapshot before identification: detrend, decimate, band-pass.

The paper pre-processes each 1-s snapshot before NARX identification [1]_; here each
step is optional and recorded, so a feature table says how its segments were prepared.

Classes
-------
Preprocessor   -- the configured chain: ``apply(u, y, fs) -> Preprocessed``
Preprocessed   -- the result: ``u``, ``y``, ``fs`` and the ``steps`` applied

References
----------
.. [1] H. Gui, Z. Lang, J. Liu, H. Laalej, "Tool Condition Monitoring Based on Nonlinear
       Output Frequency Response Functions and Multivariate Control Chart", Sec. III.A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from typing import Any, Literal

import numpy as np

from toolwatch._checks import check_signal_pair
from toolwatch._errors import DataError

__all__ = ["Preprocessed", "Preprocessor"]

_DETRENDS = ("linear", "constant", None)
_ANTIALIAS = ("fir", "iir")
#: Largest integer factor scipy recommends for one IIR decimation stage.
_MAX_IIR_STAGE = 13
#: Largest up/down factor used to express a non-integer rate ratio.
_MAX_POLY_FACTOR = 10_000


@dataclass(frozen=True)
class Preprocessed:
    """A pre-processed input/output pair.

    Attributes
    ----------
    u, y : ndarray, shape (n,)
        Input and output after the steps.
    fs : float
        Their sampling rate in Hz.
    steps : tuple of dict
        The steps applied, in order, each with ``"step"`` and its parameters.
    """

    u: np.ndarray
    y: np.ndarray
    fs: float
    steps: tuple[dict[str, Any], ...]


class Preprocessor:
    r"""Detrend, anti-alias filter and decimate, and band-pass an input/output pair.

    Parameters
    ----------
    detrend : {"linear", "constant", None}
        Remove the least-squares line (``"linear"``), the mean (``"constant"``) or
        nothing (closed form; the same as :func:`scipy.signal.detrend`).
    target_fs : float, optional
        Model sampling rate in Hz (at most ``fs``). An integer ratio ``q = fs /
        target_fs`` filters with the FIR or IIR filter of :func:`scipy.signal.decimate`
        (zero phase; the FIR in polyphase form, see Notes); any other ratio
        :func:`scipy.signal.resample_poly` with ``up / down = target_fs / fs``.
    band : (low, high), optional
        Band-pass edges in Hz at the output rate; ``low`` may be None or 0 (low-pass)
        and ``high`` None (high-pass). Butterworth, applied forward and backward with
        :func:`scipy.signal.sosfiltfilt` (zero phase).
    band_order : int
        Order of the Butterworth prototype (the band-pass filter has twice this order).
    antialias : {"fir", "iir"}
        Anti-alias filter of :func:`scipy.signal.decimate`: a Hamming-windowed FIR of
        ``20 q + 1`` taps, or an order-8 Chebyshev I (in stages of at most 13).

    Notes
    -----
    Detrending removes :math:`\hat a + \hat b t` with :math:`(\hat a, \hat b)` the
    least-squares fit of :math:`x(t)`. Decimation by ``q`` filters with :math:`h` and
    keeps every ``q``-th sample. The FIR is symmetric (``2K + 1`` taps, ``K = 10 q``) and
    applied centred, :math:`x_d[m] = \sum_{k=-K}^{K} h[K + k]\, x[m q - k]` with
    :math:`x = 0` outside the record (zero phase); only the kept samples are computed, in
    polyphase form (one matrix product, see ``_fir_decimate``), the result of
    ``scipy.signal.decimate(x, q, ftype="fir")``. The IIR filter is applied
    forward-backward (zero phase). With the FIR (or the polyphase Kaiser filter of
    ``resample_poly``) the pass band is flat to 0.03 dB up to 0.8 of the new Nyquist
    frequency ``target_fs / 2`` and components beyond 1.2 times it are attenuated by at
    least 50 dB before they alias; use the model band below ``0.4 target_fs``. The IIR
    filter (Chebyshev I, 0.05 dB ripple, cut-off at 0.8 of the new Nyquist frequency)
    ripples by up to 0.1 dB per stage in its pass band once applied forward-backward.

    The band-pass Butterworth filter, designed by the bilinear transform, has

    .. math:: |H(e^{j\omega})|^2 = \frac{1}{1 + \left(\frac{\Omega^2 - \Omega_0^2}
              {\Omega B}\right)^{2N}}, \quad \Omega = 2 f_s \tan(\pi f / f_s),

    with :math:`\Omega_0^2 = \Omega_l \Omega_h` and :math:`B = \Omega_h - \Omega_l`
    from the pre-warped edges; forward-backward filtering squares it, so a tone's
    amplitude is scaled by :math:`|H|^2` (0.5, -6 dB, at the edges).

    Examples
    --------
    >>> import numpy as np
    >>> fs = 51200.0
    >>> t = np.arange(int(fs)) / fs
    >>> u = np.sin(2 * np.pi * 172.41 * t) + 0.01 * t
    >>> y = 0.5 * np.sin(2 * np.pi * 172.41 * t + 0.3)
    >>> out = Preprocessor(detrend="linear", target_fs=6400.0).apply(u, y, fs)
    >>> out.fs, out.u.shape, [s["step"] for s in out.steps]
    (6400.0, (6400,), ['detrend', 'decimate'])
    """

    def __init__(
        self,
        detrend: Literal["linear", "constant"] | None = "linear",
        target_fs: float | None = None,
        band: tuple[float | None, float | None] | None = None,
        band_order: int = 4,
        antialias: Literal["fir", "iir"] = "fir",
    ) -> None:
        self.detrend = detrend
        self.target_fs = target_fs
        self.band = band
        self.band_order = band_order
        self.antialias = antialias

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.to_config().items())
        return f"Preprocessor({args})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Preprocessor) and self.to_config() == other.to_config()

    def __hash__(self) -> int:
        return hash(repr(self))

    def to_config(self) -> dict[str, Any]:
        """JSON-serialisable parameters; :meth:`from_config` inverts it."""
        return {
            "detrend": self.detrend,
            "target_fs": None if self.target_fs is None else float(self.target_fs),
            "band": None if self.band is None else [
                None if e is None else float(e) for e in self.band],
            "band_order": int(self.band_order),
            "antialias": self.antialias,
        }

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> Preprocessor:
        """Build a preprocessor from :meth:`to_config` output (checked at once)."""
        allowed = {"detrend", "target_fs", "band", "band_order", "antialias"}
        unknown = set(config) - allowed
        if unknown:
            raise DataError(f"unknown preprocessing option(s) {sorted(unknown)}; "
                            f"allowed: {sorted(allowed)}")
        band = config.get("band")
        pre = cls(
            detrend=config.get("detrend", "linear"),
            target_fs=config.get("target_fs"),
            band=None if band is None else (band[0], band[1]),
            band_order=config.get("band_order", 4),
            antialias=config.get("antialias", "fir"),
        )
        pre._check_params()
        return pre

    def _check_params(self) -> None:
        if self.detrend not in _DETRENDS:
            raise DataError(f"detrend must be 'linear', 'constant' or None, got "
                            f"{self.detrend!r}")
        if self.antialias not in _ANTIALIAS:
            raise DataError(f"antialias must be 'fir' or 'iir', got {self.antialias!r}")
        if self.target_fs is not None and not _positive(self.target_fs):
            raise DataError(f"target_fs must be a positive rate in Hz, got {self.target_fs!r}")
        if not (isinstance(self.band_order, int) and 1 <= self.band_order <= 20):
            raise DataError(f"band_order must be an integer in 1..20, got {self.band_order!r}")
        if self.band is not None:
            if len(self.band) != 2:
                raise DataError(f"band must be (low, high) in Hz, got {self.band!r}")
            low, high = self.band
            if low is None and high is None:
                raise DataError("band (None, None) filters nothing; give low and/or high "
                                "in Hz, or band=None")
            for edge in (low, high):
                if edge is not None and not (_positive(edge) or edge == 0):
                    raise DataError(f"band edges must be non-negative Hz, got {self.band!r}")
            if low and high is not None and not low < high:
                raise DataError(f"band low edge {low:g} Hz must be below the high edge "
                                f"{high:g} Hz")

    def apply(self, u: object, y: object, fs: float) -> Preprocessed:
        """Pre-process one input/output pair.

        Parameters
        ----------
        u, y : array_like, shape (n,)
            Input and output signals sampled together (finite, not constant).
        fs : float
            Their sampling rate in Hz.

        Returns
        -------
        Preprocessed
            Signals, their (possibly new) sampling rate and the steps applied.

        Raises
        ------
        DataError
            Bad parameters, a ``target_fs`` above ``fs``, a band edge at or above the
            Nyquist frequency, a ratio ``fs / target_fs`` that no ``up/down`` of at
            most 10000 expresses, or signals too short for the filters.
        """
        self._check_params()
        if not _positive(fs):
            raise DataError(f"fs must be a positive sampling rate in Hz, got {fs!r}")
        ua, ya = check_signal_pair(u, y)
        fs = float(fs)
        steps: list[dict[str, Any]] = []
        lines: tuple[np.ndarray, np.ndarray] | None = None
        if self.detrend is not None:
            lines = (_line(ua, self.detrend), _line(ya, self.detrend))
            steps.append({"step": "detrend", "type": self.detrend})
        if self.target_fs is not None and not math.isclose(self.target_fs, fs, rel_tol=1e-12):
            ua, ya, fs, step = self._resample(ua, ya, fs, lines)
            steps.append(step)
        elif lines is not None:
            ua, ya = _remove_line(ua, lines[0]), _remove_line(ya, lines[1])
        if self.band is not None:
            ua, ya, step = self._bandpass(ua, ya, fs)
            steps.append(step)
        return Preprocessed(u=ua, y=ya, fs=fs, steps=tuple(steps))

    def _resample(
        self, u: np.ndarray, y: np.ndarray, fs: float,
        lines: tuple[np.ndarray, np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray, float, dict[str, Any]]:
        target = float(self.target_fs)  # type: ignore[arg-type]
        if target > fs:
            raise DataError(f"target_fs {target:g} Hz is above the sampling rate {fs:g} Hz; "
                            "toolwatch only decimates, choose target_fs <= fs")
        ratio = fs / target
        q = round(ratio)
        if math.isclose(ratio, q, rel_tol=1e-9) and self.antialias == "fir":
            # the filter is linear: decimate the record, then subtract the decimated line
            u = _fir_decimate(u, q, None if lines is None else lines[0])
            y = _fir_decimate(y, q, None if lines is None else lines[1])
            return u, y, fs / q, {"step": "decimate", "from_fs": fs, "to_fs": fs / q,
                                  "factor": q, "stages": [q], "ftype": "fir"}
        if lines is not None:
            u, y = _remove_line(u, lines[0]), _remove_line(y, lines[1])
        from scipy import signal  # only here: importing scipy.signal costs ~1 s of start-up

        if math.isclose(ratio, q, rel_tol=1e-9):
            stages = _iir_stages(q)
            try:
                for stage in stages:
                    u = signal.decimate(u, stage, ftype="iir", zero_phase=True)
                    y = signal.decimate(y, stage, ftype="iir", zero_phase=True)
            except ValueError as exc:
                raise DataError(f"signal of {u.size} samples is too short to decimate by "
                                f"{q} ({exc}); use longer snapshots") from exc
            return u, y, fs / q, {"step": "decimate", "from_fs": fs, "to_fs": fs / q,
                                  "factor": q, "stages": stages, "ftype": "iir"}
        frac = Fraction(target / fs).limit_denominator(_MAX_POLY_FACTOR)
        up, down = frac.numerator, frac.denominator
        if not math.isclose(fs * up / down, target, rel_tol=1e-9):
            raise DataError(f"the rate ratio {target:g}/{fs:g} Hz is not a ratio of integers "
                            f"up to {_MAX_POLY_FACTOR}; choose a target_fs that is")
        u = signal.resample_poly(u, up, down)
        y = signal.resample_poly(y, up, down)
        new_fs = fs * up / down
        return u, y, new_fs, {"step": "resample_poly", "from_fs": fs, "to_fs": new_fs,
                              "up": up, "down": down, "window": ["kaiser", 5.0]}

    def _bandpass(
        self, u: np.ndarray, y: np.ndarray, fs: float
    ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        low, high = self.band  # type: ignore[misc]
        nyquist = fs / 2
        if high is not None and high >= nyquist:
            raise DataError(f"band high edge {high:g} Hz is at or above the Nyquist "
                            f"frequency {nyquist:g} Hz; lower it or raise target_fs")
        if low is not None and low >= nyquist:
            raise DataError(f"band low edge {low:g} Hz is at or above the Nyquist "
                            f"frequency {nyquist:g} Hz; lower it or raise target_fs")
        wn: float | list[float]
        if low and high is not None:
            btype, wn = "bandpass", [low, high]
        elif high is not None:
            btype, wn = "lowpass", high
        else:
            btype, wn = "highpass", float(low)  # type: ignore[arg-type]
        from scipy import signal  # only here: importing scipy.signal costs ~1 s of start-up

        sos = signal.butter(self.band_order, wn, btype=btype, fs=fs, output="sos")
        try:
            u = signal.sosfiltfilt(sos, u)
            y = signal.sosfiltfilt(sos, y)
        except ValueError as exc:
            raise DataError(f"signal of {u.size} samples is too short for the {btype} "
                            f"filter ({exc}); use longer snapshots") from exc
        return u, y, {"step": "bandpass", "type": btype, "band": [low, high],
                      "order": self.band_order, "filter": "butter sosfiltfilt"}


def _positive(value: object) -> bool:
    return (isinstance(value, int | float | np.number) and not isinstance(value, bool)
            and math.isfinite(float(value)) and float(value) > 0)


@lru_cache(maxsize=8)
def _line_basis(n: int) -> np.ndarray:
    """Rows ``1 / n`` and ``τ / Σ τ²`` with ``τ = t - (n - 1) / 2`` the centred time."""
    tau = np.arange(n, dtype=float) - (n - 1) / 2.0
    tt = n * (n * n - 1.0) / 12.0  # Σ τ² over the centred sample times
    return np.stack((np.full(n, 1.0 / n), tau / tt if n > 1 else tau))


def _line(x: np.ndarray, kind: str) -> np.ndarray:
    """``(a, b)`` of the least-squares line ``a + b τ`` of ``x`` (``b = 0`` for the mean).

    With the centred time ``τ`` the normal equations decouple: ``a = x̄`` and
    ``b = Σ τ x / Σ τ²``, one pass over ``x`` for both.
    """
    line = _line_basis(x.size) @ x
    if kind == "constant":
        line[1] = 0.0
    return line


def _remove_line(x: np.ndarray, line: np.ndarray) -> np.ndarray:
    n = x.size
    tau = np.arange(n, dtype=float) - (n - 1) / 2.0
    out = x - line[0]
    if line[1]:
        out -= line[1] * tau
    return out


@lru_cache(maxsize=32)
def _fir_polyphase(q: int) -> np.ndarray:
    """Transposed polyphase matrix ``Hᵀ[p, j] = h[j q + p]`` of scipy's decimation FIR.

    ``h`` is the filter of ``scipy.signal.decimate(..., ftype="fir")`` for factor ``q``: a
    Hamming-windowed sinc of ``20 q + 1`` taps with cut-off at the new Nyquist frequency,
    zero-padded to ``21 q`` taps. Designed once per factor.
    """
    h = _firwin_lowpass(20 * q + 1, 1.0 / q)
    taps = np.zeros(21 * q)
    taps[: h.size] = h
    return np.ascontiguousarray(taps.reshape(21, q).T)


def _firwin_lowpass(numtaps: int, cutoff: float) -> np.ndarray:
    """``scipy.signal.firwin(numtaps, cutoff, window="hamming")``, in NumPy.

    The windowed-sinc low-pass: ``h[m] = c sinc(c (m - α))`` times the symmetric Hamming
    window, ``α = (numtaps - 1) / 2``, ``c`` the cut-off relative to the Nyquist frequency,
    scaled to unit gain at 0 Hz. Written out so that the default pre-processing does not
    import ``scipy.signal`` (about 1 s of start-up per process); bit for bit SciPy's
    (``tests/test_perf_preprocess.py``).
    """
    m = np.arange(numtaps) - 0.5 * (numtaps - 1)
    h = cutoff * np.sinc(cutoff * m)
    fac = np.linspace(-np.pi, np.pi, numtaps)
    h *= 0.54 + (1.0 - 0.54) * np.cos(fac)  # scipy.signal.windows.hamming(numtaps)
    return np.asarray(h / np.sum(h))


@lru_cache(maxsize=8)
def _decimated_line_basis(n: int, q: int) -> np.ndarray:
    """The two rows of :func:`_line_basis`'s line ``1, τ`` after :func:`_fir_decimate`."""
    tau = np.arange(n, dtype=float) - (n - 1) / 2.0
    return np.stack((_fir_decimate(np.ones(n), q), _fir_decimate(tau, q)))


def _fir_decimate(x: np.ndarray, q: int, line: np.ndarray | None = None) -> np.ndarray:
    """Zero-phase FIR decimation by ``q``, computing only the kept samples.

    ``x_d[m] = Σ_k h[k] x[m q + k - 10 q]`` (``x = 0`` outside the record; ``h``
    symmetric, its centre at tap ``10 q``): the result of
    ``scipy.signal.decimate(x, q, ftype="fir", zero_phase=True)``. In polyphase form, with
    the record cut into blocks ``X[r, p] = x[r q + p]``,
    ``x_d[m] = Σ_j (X Hᵀ)[m + j - 10, j]``: one product of ``X`` (``n/q × q``) with the
    ``q × 21`` polyphase matrix, then a sum along its 21 diagonals. With ``line = (a, b)``
    the decimated line ``a + b τ`` is subtracted (the same as detrending first: the
    filter is linear).
    """
    n = x.size
    Ht = _fir_polyphase(q)
    n_phase = Ht.shape[1]
    lead = (n_phase - 1) // 2  # the filter's centre, in blocks
    n_out = -(-n // q)
    if n % q:
        x = np.concatenate((x, np.zeros(n_out * q - n)))
    prod = x.reshape(n_out, q) @ Ht  # prod[r, j] = Σ_p x[r q + p] h[j q + p]
    out = np.zeros(n_out)
    for j in range(n_phase):
        first = max(0, lead - j)  # output m uses block m + j - lead
        last = min(n_out, n_out + lead - j)
        if last > first:
            out[first:last] += prod[first + j - lead: last + j - lead, j]
    if line is not None:
        out -= line @ _decimated_line_basis(n, q)
    return out


def _iir_stages(q: int) -> list[int]:
    """Factor ``q`` into stages of at most 13 (scipy's advice for IIR decimation)."""
    stages, rest = [], q
    for factor in range(_MAX_IIR_STAGE, 1, -1):
        while rest % factor == 0:
            stages.append(factor)
            rest //= factor
    if rest != 1:
        raise DataError(f"decimation factor {q} has a prime factor above {_MAX_IIR_STAGE}; "
                        "use antialias='fir' or another target_fs")
    return stages
