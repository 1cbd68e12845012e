"""NOFRFs ``G_n = F[y_n] / F[(u*)^n]`` (paper Eq. 10) and the feature vector of Sec. II.C."""

from __future__ import annotations

import csv
import json
import logging
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._errors import DataError, ModelError, ToolwatchError
from toolwatch.narx import NarxModel
from toolwatch.nofrf._excitation import Excitation
from toolwatch.nofrf._gales import check_gale_model, gale_orders
from toolwatch.nofrf._gales import check_orders as _check_orders

__all__ = [
    "DEFAULT_THRESHOLD",
    "EXTRA_CHECK_ORDERS",
    "TAIL_TOLERANCE",
    "NofrfConvergenceWarning",
    "NofrfOrder",
    "NofrfPlan",
    "NofrfResult",
    "NofrfTruncationWarning",
    "frequency_label",
    "nofrf",
    "nofrf_features",
    "write_nofrf",
]

logger = logging.getLogger(__name__)

#: Relative spectral energy ``|U_n| / max |U_n|`` above which a bin belongs to Ω_n.
DEFAULT_THRESHOLD = 1e-3
#: Orders beyond the highest NOFRF that the convergence check runs by default.
EXTRA_CHECK_ORDERS = 2
#: Largest ``max |y_n|`` over the last 1 % of the padded record, relative to its peak, that
#: passes without a :class:`NofrfTruncationWarning`.
TAIL_TOLERANCE = 1e-6


class NofrfConvergenceWarning(UserWarning):
    """``||y_{n+1}|| >= ||y_n||``: the Volterra series does not converge at this amplitude."""


class NofrfTruncationWarning(UserWarning):
    """``y_n`` has not died out by the end of the padded record, so ``F[y_n]`` is truncated."""


def frequency_label(order: int, freq: float) -> str:
    """Feature name of ``|G_order|`` at ``freq`` Hz, e.g. ``"G2@340.25Hz"``."""
    text = np.format_float_positional(round(float(freq), 6), trim="-")
    return f"G{order}@{text}Hz"


@dataclass(eq=False)
class NofrfOrder:
    """The n-th order NOFRF on one band.

    Attributes
    ----------
    order : int
        ``n``.
    freqs : ndarray, shape (K_n,)
        Frequencies of the band's FFT bins, Hz.
    G : ndarray of complex, shape (K_n,)
        ``G_n`` on those bins (Eq. 10).
    y_n : ndarray, shape (n_fft,)
        The n-th order output over the padded record.
    band : (float, float)
        The band asked for, Hz (``n [f1, f2]``, or the span of Ω_n).
    energy : ndarray, shape (K_n,)
        ``|U_n| / max |U_n|`` on ``freqs``: how much of ``(u*)^n`` each bin carries.
    threshold : float
        The energy threshold that defines Ω_n.
    """

    order: int
    freqs: np.ndarray
    G: np.ndarray
    y_n: np.ndarray
    band: tuple[float, float]
    energy: np.ndarray
    threshold: float

    @property
    def magnitude(self) -> np.ndarray:
        """``|G_n|`` on ``freqs``."""
        return np.abs(self.G)

    @property
    def in_omega(self) -> np.ndarray:
        """Mask of the bins of ``freqs`` where ``(u*)^n`` has energy (Ω_n)."""
        return self.energy >= self.threshold

    @property
    def labels(self) -> list[str]:
        """Feature names ``"G<n>@<f>Hz"``."""
        return [frequency_label(self.order, f) for f in self.freqs]


@dataclass(eq=False)
class NofrfResult:
    """NOFRFs of one model at one excitation, orders 1..N.

    Attributes
    ----------
    orders : list of NofrfOrder
        One entry per order; ``result[n]`` is order ``n`` (1-based).
    excitation : Excitation
        The input ``u*`` and its FFT grid.
    bands : str
        ``"characteristic"`` (``n [f1, f2]``), ``"full"`` (Ω_n) or ``"custom"``.
    convergence_ratios : ndarray, shape (K - 1,)
        ``||y_{n+1}||_2 / ||y_n||_2`` for n = 1..K-1, where ``K >= N`` is the plan's
        ``check_orders`` (default ``N + 2``: two orders beyond the highest NOFRF, so a
        series whose terms only start growing above order ``N`` is caught); a ratio >= 1
        means the series is not converging at this excitation amplitude. Where
        ``y_n = 0`` (the even orders of an odd system) the entry is the rate per order
        from the nearest lower non-zero order, ``(||y_{n+1}|| / ||y_k||)^(1/(n+1-k))``,
        so that every entry scales with the amplitude.
    norms : ndarray, shape (K,)
        ``||y_n||_2`` for n = 1..K (orders above ``N`` are computed for this check only).
    tail_ratios : ndarray, shape (N,)
        ``max |y_n|`` over the last 1 % of the padded record over ``max |y_n|`` (0 where
        ``y_n = 0``): what of the response the DFT cuts off, about the relative error it
        leaves in ``G_n``.
    """

    orders: list[NofrfOrder]
    excitation: Excitation
    bands: str
    convergence_ratios: np.ndarray = field(default_factory=lambda: np.zeros(0))
    norms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tail_ratios: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __getitem__(self, n: int) -> NofrfOrder:
        if not 1 <= n <= len(self.orders):
            raise IndexError(f"order {n} not computed; orders are 1..{len(self.orders)}")
        return self.orders[n - 1]

    def __len__(self) -> int:
        return len(self.orders)

    @property
    def max_order(self) -> int:
        return len(self.orders)

    @property
    def resolution(self) -> float:
        """Bin spacing, Hz: ``fs / n_fft``."""
        return self.excitation.resolution

    @property
    def n_fft(self) -> int:
        return self.excitation.n_fft

    @property
    def zero_padding(self) -> int:
        """Zeros appended to the excitation record before the GALEs and the FFT."""
        return self.excitation.zero_padding

    @property
    def converges(self) -> bool:
        """True when every ``||y_{n+1}|| / ||y_n||`` is below 1."""
        return bool(np.all(self.convergence_ratios < 1.0))

    def features(self) -> tuple[np.ndarray, list[str]]:
        """``|G_n|`` over the bands, concatenated, and their labels: see :func:`nofrf_features`."""
        return nofrf_features(self)

    def to_dict(self, include_series: bool = False) -> dict[str, Any]:
        """JSON-serialisable summary (complex G as real and imaginary parts)."""
        ex = self.excitation
        out: dict[str, Any] = {
            "excitation": ex.description, "fs": ex.fs, "band": ex.band,
            "n_samples": ex.n_samples, "n_fft": ex.n_fft, "zero_padding": ex.zero_padding,
            "resolution": ex.resolution, "bands": self.bands,
            "convergence_ratios": self.convergence_ratios.tolist(),
            "convergence_orders": int(len(self.norms)),
            "converges": self.converges, "tail_ratios": self.tail_ratios.tolist(),
            "orders": [],
        }
        for o in self.orders:
            entry: dict[str, Any] = {
                "order": o.order, "band": list(o.band), "threshold": o.threshold,
                "freqs": o.freqs.tolist(), "magnitude": o.magnitude.tolist(),
                "G_real": o.G.real.tolist(), "G_imag": o.G.imag.tolist(),
                "energy": o.energy.tolist(),
            }
            if include_series:
                entry["y_n"] = o.y_n.tolist()
            out["orders"].append(entry)
        return out


def _convergence_ratios(norms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Growth per order of the series: ``||y_{n+1}|| / ||y_n||``, bridging zero orders.

    Parameters
    ----------
    norms : ndarray, shape (N,)
        ``||y_1||, ..., ||y_N||``.

    Returns
    -------
    ratios : ndarray, shape (N - 1,)
        For n = 1..N-1, ``(||y_{n+1}|| / ||y_k||)^(1 / (n + 1 - k))`` with ``k <= n`` the
        highest order below ``n + 1`` whose output is non-zero (``k = n`` unless ``y_n = 0``,
        as for the even orders of an odd system); 0 where ``y_{n+1} = 0`` or no lower order
        is non-zero.
    below : ndarray of int, shape (N - 1,)
        That ``k`` for each entry (0 where there is none).

    Notes
    -----
    Each ratio is a rate per order: for the input ``a u*`` every entry scales with ``a``,
    whether or not orders in between vanish, so ``>= 1`` means the terms of
    :math:`\\sum_n a^n y_n` stop shrinking.
    """
    ratios = np.zeros(max(len(norms) - 1, 0))
    below = np.zeros(len(ratios), dtype=int)
    k = 1 if len(norms) and norms[0] > 0 else 0
    for n in range(1, len(norms)):  # order n + 1 against order k <= n
        if norms[n] > 0 and k > 0:
            ratios[n - 1] = (norms[n] / norms[k - 1]) ** (1.0 / (n + 1 - k))
            below[n - 1] = k
        if norms[n] > 0:
            k = n + 1
    return ratios, below


def _tail_ratios(y_orders: list[np.ndarray]) -> np.ndarray:
    """``max |y_n|`` over the last 1 % of the record relative to ``max |y_n|``, per order."""
    out = np.zeros(len(y_orders))
    for i, y in enumerate(y_orders):
        peak = np.max(np.abs(y)) if y.size else 0.0
        if peak > 0:
            out[i] = np.max(np.abs(y[-max(1, y.size // 100):])) / peak
    return out


def nofrf_features(result: NofrfResult) -> tuple[np.ndarray, list[str]]:
    """The feature vector of Sec. II.C: ``x = [|G_1|, ..., |G_N|]`` over the bands.

    Returns
    -------
    x : ndarray, shape (R,)
        ``R = K_1 + ... + K_N`` magnitudes (243 in the paper's setting).
    labels : list of str
        ``"G<n>@<f>Hz"`` for each entry.
    """
    x = np.concatenate([o.magnitude for o in result.orders])
    labels = [lab for o in result.orders for lab in o.labels]
    return x, labels


def _select_bins(freqs: np.ndarray, lo: float, hi: float, resolution: float) -> np.ndarray:
    tol = 1e-6 * resolution
    return np.flatnonzero((freqs >= lo - tol) & (freqs <= hi + tol))


class NofrfPlan:
    """What depends only on the excitation: the ``(u*)^n`` spectra on the chosen bands.

    Build once, then :meth:`evaluate` many models (the NOFRF feature extractor does this
    for every segment). :func:`nofrf` is ``NofrfPlan(...).evaluate(model)``.

    Parameters
    ----------
    excitation : Excitation
    orders : int
        Highest order ``N``.
    bands : {"characteristic", "full"} or sequence of (float, float)
        ``"characteristic"``: every bin of ``n [f1, f2]`` (the paper's features);
        ``"full"``: Ω_n, every bin where ``|U_n| >= threshold max |U_n|``; or one
        ``(lo, hi)`` band in Hz per order.
    threshold : float
        Relative energy threshold of Ω_n (default 1e-3).
    check_orders : int, optional
        Highest order ``K >= N`` whose output enters the convergence check (default
        ``N + 2``); orders above ``N`` are run through the GALEs for their norms only.
    """

    def __init__(
        self,
        excitation: Excitation,
        orders: int = 3,
        bands: str | Sequence[tuple[float, float]] = "characteristic",
        threshold: float = DEFAULT_THRESHOLD,
        check_orders: int | None = None,
    ) -> None:
        if not isinstance(excitation, Excitation):
            raise DataError(f"expected an Excitation, got {type(excitation).__name__}; build "
                            "one with Excitation.paper(fs), Excitation.sinc or from_array")
        self.excitation = excitation
        self.max_order = _check_orders(orders)
        self.check_order = (self.max_order + EXTRA_CHECK_ORDERS if check_orders is None
                            else _check_orders(check_orders))
        if self.check_order < self.max_order:
            raise DataError(f"check_orders must be >= orders ({self.max_order}), got "
                            f"{check_orders}; the check covers every NOFRF order")
        threshold = float(threshold)
        if not (math.isfinite(threshold) and 0 < threshold < 1):
            raise ToolwatchError(f"threshold must be in (0, 1), got {threshold}")
        self.threshold = threshold
        fs, nyq = excitation.fs, excitation.fs / 2
        freqs = excitation.freqs
        u_pad = excitation.padded()
        self.u = u_pad
        if isinstance(bands, str):
            if bands not in ("characteristic", "full"):
                raise ToolwatchError(f"bands must be 'characteristic', 'full' or a list of "
                                     f"(lo, hi) pairs, got {bands!r}")
            self.bands = bands
            custom = None
        else:
            custom = [(float(lo), float(hi)) for lo, hi in bands]
            if len(custom) != self.max_order:
                raise ToolwatchError(f"give one (lo, hi) band per order: {self.max_order} "
                                     f"orders but {len(custom)} bands")
            self.bands = "custom"
        if excitation.band is not None:
            for n in range(1, self.max_order + 1):
                top = n * excitation.band[1]
                if top >= nyq:
                    raise DataError(
                        f"the order-{n} harmonic band {n} x [{excitation.band[0]:g}, "
                        f"{excitation.band[1]:g}] Hz reaches {top:g} Hz, beyond the Nyquist "
                        f"frequency fs/2 = {nyq:g} Hz; raise the model rate above {2 * top:g} "
                        f"Hz or use orders <= {n - 1}"
                    )
        self.index: list[np.ndarray] = []
        self.u_spectra: list[np.ndarray] = []
        self.energy: list[np.ndarray] = []
        self.band_of: list[tuple[float, float]] = []
        for n in range(1, self.max_order + 1):
            spectrum = np.fft.rfft(u_pad**n)
            mag = np.abs(spectrum)
            rel = mag / mag.max()
            if self.bands == "full":
                idx = np.flatnonzero(rel >= threshold)
                band = (float(freqs[idx[0]]), float(freqs[idx[-1]]))
            else:
                band = excitation.characteristic_band(n) if custom is None else custom[n - 1]
                if not band[1] > band[0]:
                    raise DataError(f"the order-{n} band [{band[0]:g}, {band[1]:g}] Hz is "
                                    "empty; give lo < hi")
                if band[1] >= nyq:
                    raise DataError(
                        f"the order-{n} band [{band[0]:g}, {band[1]:g}] Hz reaches beyond the "
                        f"Nyquist frequency fs/2 = {nyq:g} Hz; raise the model rate above "
                        f"{2 * band[1]:g} Hz or use fewer orders"
                    )
                idx = _select_bins(freqs, band[0], band[1], excitation.resolution)
                if idx.size == 0:
                    raise DataError(f"the order-{n} band [{band[0]:g}, {band[1]:g}] Hz holds "
                                    f"no FFT bin at {excitation.resolution:g} Hz spacing; "
                                    "widen it or refine the resolution")
                zero = mag[idx] == 0
                if np.any(zero):
                    raise DataError(
                        f"(u*)^{n} has no energy at {int(zero.sum())} bin(s) of the order-{n} "
                        f"band, the first at {freqs[idx][zero][0]:g} Hz, where G_{n} is "
                        "undefined; choose a band where the excitation has energy"
                    )
            self.index.append(idx)
            self.u_spectra.append(spectrum[idx])
            self.energy.append(rel[idx])
            self.band_of.append(band)
        self.freqs = [freqs[i] for i in self.index]
        logger.debug("NOFRF plan: %s, %d orders, bands %s, fs %g Hz", excitation, self.max_order,
                     self.bands, fs)

    @property
    def n_features(self) -> int:
        return int(sum(len(i) for i in self.index))

    @property
    def labels(self) -> list[str]:
        return [frequency_label(n + 1, f) for n, fr in enumerate(self.freqs) for f in fr]

    def evaluate(self, model: NarxModel, *, warn: bool = True) -> NofrfResult:
        """NOFRFs of ``model`` at this plan's excitation (Eq. 10).

        ``warn=False``: no :class:`NofrfConvergenceWarning` (for a caller that checks the
        convergence at another amplitude, :func:`volterra_check`).
        """
        model = check_gale_model(model)
        ex = self.excitation
        if abs(model.fs - ex.fs) > 1e-9 * ex.fs:
            raise ModelError(
                f"the model runs at {model.fs:g} Hz but the excitation is sampled at {ex.fs:g} "
                "Hz; build the excitation at the model rate, e.g. Excitation.paper(model.fs)"
            )
        all_orders = gale_orders(model, self.u, self.check_order)
        y_orders = all_orders[:self.max_order]
        spectra = np.fft.rfft(np.stack(y_orders), axis=-1)  # one call for the N orders
        results = []
        for n, y_n in enumerate(y_orders, start=1):
            idx = self.index[n - 1]
            y_spec = spectra[n - 1, idx]
            results.append(NofrfOrder(
                order=n, freqs=self.freqs[n - 1], G=y_spec / self.u_spectra[n - 1], y_n=y_n,
                band=self.band_of[n - 1], energy=self.energy[n - 1], threshold=self.threshold,
            ))
        norms = np.sqrt([np.einsum("i,i->", y, y) for y in all_orders])  # no BLAS call
        ratios, below = _convergence_ratios(norms)
        growing = np.flatnonzero(ratios >= 1.0)
        if growing.size and warn:
            n = int(growing[0]) + 1
            k = int(below[n - 1])
            zero = f"order {n} is zero" if k + 1 == n else f"orders {k + 1}..{n} are zero"
            step = (f"||y_{n + 1}|| / ||y_{n}||" if k == n else
                    f"(||y_{n + 1}|| / ||y_{k}||)^(1/{n + 1 - k}) ({zero})")
            warnings.warn(
                f"the Volterra series does not converge at this excitation amplitude: "
                f"{step} = {ratios[n - 1]:.3g} >= 1; lower the excitation "
                "amplitude or treat the higher-order NOFRFs with care",
                NofrfConvergenceWarning, stacklevel=2,
            )
        tails = _tail_ratios(y_orders)
        if np.any(tails > TAIL_TOLERANCE):
            n = int(np.argmax(tails > TAIL_TOLERANCE)) + 1
            warnings.warn(
                f"y_{n} has not died out by the end of the {ex.n_fft}-sample padded record "
                f"(its last 1 % reaches {tails[n - 1]:.2g} of its peak; largest AR pole "
                f"|p| = {model.spectral_radius:.6g}), so G_{n} carries an error of about that "
                "size; use a longer record (finer resolution) or a better damped model",
                NofrfTruncationWarning, stacklevel=2,
            )
        return NofrfResult(orders=results, excitation=ex, bands=self.bands,
                           convergence_ratios=ratios, norms=norms, tail_ratios=tails)


def nofrf(
    model: NarxModel,
    excitation: Excitation | None = None,
    orders: int = 3,
    *,
    bands: str | Sequence[tuple[float, float]] = "characteristic",
    threshold: float = DEFAULT_THRESHOLD,
    check_orders: int | None = None,
) -> NofrfResult:
    """Nonlinear output frequency response functions of a NARX model by the GALEs.

    Parameters
    ----------
    model : NarxModel
        Polynomial NARX model (no constant term, stable AR part).
    excitation : Excitation, optional
        The input ``u*`` at the model's rate; default the paper's,
        ``Excitation.paper(model.fs)``.
    orders : int
        Highest order ``N`` (default 3).
    bands : {"characteristic", "full"} or sequence of (float, float)
        Where to evaluate ``G_n``: ``n [f1, f2]`` (default, the paper's features), Ω_n
        (every bin where ``(u*)^n`` has energy above ``threshold``), or one band per order.
    threshold : float
        Ω_n holds the bins with ``|F[(u*)^n]| >= threshold * max |F[(u*)^n]|``.
    check_orders : int, optional
        Highest order of the convergence check, default ``orders + 2``.

    Returns
    -------
    NofrfResult
        Per order the frequencies, complex ``G_n``, ``|G_n|``, the series ``y_n`` and the
        band; the resolution and zero padding of the grid; the convergence ratios.

    Warns
    -----
    NofrfConvergenceWarning
        When ``||y_{n+1}|| / ||y_n|| >= 1`` for some n (also in ``convergence_ratios``).
    NofrfTruncationWarning
        When some ``y_n`` has not died out by the end of the padded record
        (``tail_ratios`` above ``TAIL_TOLERANCE``).

    Notes
    -----
    With ``y_n`` from :func:`gales` driven by the zero-padded ``u*`` (Eq. 8-9),

    .. math:: G_n(j\\bar\\omega) = \\frac{F[y_n]}{F[(u^*)^n]}, \\quad \\bar\\omega \\in
              \\bar\\Omega_n   \\qquad (10)

    on the FFT bins ``k fs / n_fft``. The paper's features take all bins of
    ``n [f1, f2]``; at the ends of the higher-order bands ``(u*)^n`` is weak (about
    ``1e-6`` of its peak at the ends of the third-order band of Eq. 17), which each order's
    ``energy`` reports.

    References
    ----------
    .. [1] Z. Q. Lang, S. A. Billings, "Energy transfer properties of non-linear systems in
           the frequency domain", Int. J. Control 78(5), 2005.
    .. [2] Y.-P. Zhu, Z. Q. Lang, H.-L. Mao, H. Laalej, Mech. Syst. Signal Process. 163,
           108179, 2022.
    """
    if excitation is None:
        excitation = Excitation.paper(check_gale_model(model).fs)
    return NofrfPlan(excitation, orders, bands, threshold, check_orders).evaluate(model)


def write_nofrf(result: NofrfResult, path: str | Path) -> Path:
    """Write a result to ``.json`` (:meth:`NofrfResult.to_dict`) or ``.csv`` (one row a bin).

    The CSV columns are ``order, freq_hz, G_real, G_imag, magnitude, energy``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    elif suffix == ".csv":
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["order", "freq_hz", "G_real", "G_imag", "magnitude", "energy"])
            for o in result.orders:
                for row in zip(o.freqs, o.G.real, o.G.imag, o.magnitude, o.energy, strict=True):
                    writer.writerow([o.order, *(repr(float(v)) for v in row)])
    else:
        raise DataError(f"cannot write NOFRFs to {path.name!r}: use a .json or .csv file")
    return path
