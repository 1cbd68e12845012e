"""A model structure fixed over many segments: pooled FROLS selection, coefficient refits.

The paper selects a NARX model's terms anew for every 1-s snapshot; a term set that
changes from one snapshot to the next moves the NOFRFs with it. Here the terms are
selected once, by FROLS on the pooled data of several segments (a tool's training
snapshots), and only the coefficients are estimated per snapshot, by the same ridge with
λ search as :func:`toolwatch.narx.identify`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._checks import check_signal_pair
from toolwatch._errors import DataError, ModelError
from toolwatch.narx._dictionary import (
    DEFAULT_MAX_BYTES,
    _check_dictionary_size,
    _check_orders,
    build_dictionary,
    candidate_terms,
    dictionary_columns,
    lagged_gram,
    n_candidates,
    product_sums_plannable,
)
from toolwatch.narx._estimate import (
    LAM_BOUNDS,
    _check_fit_options,
    _coefficients,
    _fit_report,
    _Svd,
)
from toolwatch.narx._frols import _check_gram_size, _check_options, _frols_gram, qr_project
from toolwatch.narx._model import NarxModel, Term

__all__ = ["STRUCTURE_FORMAT", "ModelStructure", "fit_structure", "select_structure_pooled"]

STRUCTURE_FORMAT = "toolwatch.structure/1"


@dataclass(frozen=True, eq=False)
class ModelStructure:
    """The terms of a polynomial NARX model, without coefficients, and where they fit.

    Attributes
    ----------
    terms : tuple of Term
        The selected monomials, in order of selection.
    fs : float
        Model rate in Hz the terms were selected at (a lag is a number of samples).
    ny, nu, degree : int
        The dictionary the terms were selected from.
    constant : bool
        Whether that dictionary had the constant term.
    err : tuple of float
        Error reduction ratio of each term on the pooled data (Eq. 4).
    n_segments, n_samples : int
        Segments pooled and rows of the pooled regression.
    info : dict
        Provenance (method, tool, training condition, ...); JSON values, kept as given.
    """

    terms: tuple[Term, ...]
    fs: float
    ny: int
    nu: int
    degree: int
    constant: bool = False
    err: tuple[float, ...] = ()
    n_segments: int = 0
    n_samples: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_orders(self.ny, self.nu, self.degree)
        if not (math.isfinite(self.fs) and self.fs > 0):
            raise DataError(f"a model structure needs a positive model rate fs, got {self.fs}")
        if not self.terms:
            raise DataError("a model structure needs at least one term")
        cands = set(candidate_terms(self.ny, self.nu, self.degree, self.constant))
        outside = [str(t) for t in self.terms if t not in cands]
        if outside:
            raise DataError(f"term(s) {', '.join(outside)} are not in the dictionary of lags "
                            f"{self.ny}/{self.nu}, degree {self.degree}; fix the structure file")
        if len(set(self.terms)) != len(self.terms):
            raise DataError("a model structure lists a term twice; fix the structure file")

    @property
    def indices(self) -> np.ndarray:
        """Column of each term in :func:`candidate_terms` (the dictionary's order)."""
        where = {t: i for i, t in enumerate(candidate_terms(self.ny, self.nu, self.degree,
                                                            self.constant))}
        return np.array([where[t] for t in self.terms], dtype=np.int64)

    @property
    def term_names(self) -> list[str]:
        return [t.name for t in self.terms]

    def check(self, *, ny: int, nu: int, degree: int, fs: float | None = None,
              constant: bool = False) -> None:
        """Raise a one-line DataError unless the structure fits that dictionary and rate."""
        wrong = [f"{name} {mine} (extractor: {theirs})"
                 for name, mine, theirs in (("ny", self.ny, ny), ("nu", self.nu, nu),
                                            ("degree", self.degree, degree),
                                            ("constant", self.constant, constant))
                 if mine != theirs]
        if fs is not None and abs(float(fs) - self.fs) > 1e-9 * self.fs:
            wrong.append(f"fs {self.fs:g} Hz (extractor: {float(fs):g} Hz)")
        if wrong:
            raise DataError(f"the model structure does not match the extractor: "
                            f"{'; '.join(wrong)}; select the structure with this extractor "
                            "or use the extractor it was selected with")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (one factor per lag entry, as in the NARX model file)."""
        return {"format": STRUCTURE_FORMAT, "fs": self.fs, "ny": self.ny, "nu": self.nu,
                "degree": self.degree, "constant": self.constant,
                "terms": [{"y_lags": list(t.y_lags), "u_lags": list(t.u_lags),
                           **({"err": self.err[i]} if i < len(self.err) else {})}
                          for i, t in enumerate(self.terms)],
                "n_segments": self.n_segments, "n_samples": self.n_samples,
                "info": dict(self.info)}

    @classmethod
    def from_dict(cls, data: Any) -> ModelStructure:
        """Inverse of :meth:`to_dict`; a one-line DataError for anything malformed."""
        if isinstance(data, ModelStructure):
            return data
        if not isinstance(data, dict) or data.get("format") != STRUCTURE_FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise DataError(f"not a model structure (format {got!r}, expected "
                            f"{STRUCTURE_FORMAT!r}); write it with ModelStructure.to_json")
        try:
            raw = data["terms"]
            terms = tuple(Term(tuple(int(v) for v in t.get("y_lags", ())),
                               tuple(int(v) for v in t.get("u_lags", ()))) for t in raw)
            err = tuple(float(t["err"]) for t in raw if "err" in t)
            return cls(terms=terms, fs=float(data["fs"]), ny=int(data["ny"]),
                       nu=int(data["nu"]), degree=int(data["degree"]),
                       constant=bool(data.get("constant", False)),
                       err=err if len(err) == len(terms) else (),
                       n_segments=int(data.get("n_segments", 0)),
                       n_samples=int(data.get("n_samples", 0)),
                       info=dict(data.get("info") or {}))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise DataError(f"malformed model structure ({type(exc).__name__}: {exc}); "
                            "it needs fs, ny, nu, degree and terms with y_lags/u_lags") from exc

    def to_json(self, path: str | Path | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_json(cls, source: str | Path) -> ModelStructure:
        """From a JSON string or a file path."""
        text = str(source)
        if not text.lstrip().startswith("{"):
            path = Path(source)
            if not path.is_file():
                raise DataError(f"model structure file {path} not found")
            text = path.read_text()
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DataError(f"model structure is not valid JSON ({exc})") from exc
        return cls.from_dict(data)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ModelStructure):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.terms, self.fs, self.ny, self.nu, self.degree, self.constant))


def _gram_of(u: np.ndarray, y: np.ndarray, ny: int, nu: int, degree: int, constant: bool,
             max_bytes: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``DᵀD``, ``Dᵀy`` and ``yᵀy`` of one segment's dictionary (rows ``t >= max lag``)."""
    lag = max(ny, nu)
    if degree >= 2 and product_sums_plannable(ny + nu, degree):
        gram, dty = lagged_gram(u, y, ny, nu, degree, constant=constant)
        target = y[lag:]
    else:
        _check_dictionary_size(len(y) - lag, n_candidates(ny, nu, degree, constant),
                               max_bytes)
        D, target, _ = build_dictionary(u, y, ny, nu, degree, constant=constant,
                                        max_bytes=max_bytes)
        gram, dty = D.T @ D, D.T @ target
    return np.asarray(gram, dtype=float), np.asarray(dty, dtype=float), float(target @ target)


def select_structure_pooled(
    segments: Iterable[tuple[np.ndarray, np.ndarray]],
    *,
    fs: float,
    ny: int = 4,
    nu: int = 4,
    degree: int = 3,
    max_terms: int = 20,
    constant: bool = False,
    err_tol: float | None = None,
    criterion: str | None = None,
    validation: float = 0.2,
    collinear_tol: float = 1e-10,
    max_bytes: int = DEFAULT_MAX_BYTES,
    info: dict[str, Any] | None = None,
) -> ModelStructure:
    """Select one term set for many segments by FROLS on their pooled regression.

    Parameters
    ----------
    segments : iterable of (u, y)
        Input and output of each segment, at the model rate ``fs`` (pre-processed).
    fs : float
        Model rate, Hz (recorded in the structure).
    ny, nu, degree, max_terms, constant, err_tol, criterion
        As for :func:`toolwatch.narx.identify`.
    validation : float
        Share at the end of each segment left out of the selection, as
        :func:`~toolwatch.narx.identify` leaves it out of its FROLS (its λ search uses it).
    collinear_tol, max_bytes
        As for :func:`toolwatch.narx.frols_signals`.
    info : dict, optional
        Provenance kept in the structure.

    Returns
    -------
    ModelStructure
        The terms in order of selection with their pooled ERRs.

    Notes
    -----
    Stacking the segments' dictionaries ``D = [D_1; ...; D_K]`` and targets
    ``y = [y_1; ...; y_K]`` (each with its own first ``max(ny, nu)`` rows dropped, so no
    lag crosses a segment boundary), the FROLS quantities are sums over segments,

    .. math:: D^T D = \\sum_k D_k^T D_k, \\quad D^T y = \\sum_k D_k^T y_k, \\quad
              y^T y = \\sum_k y_k^T y_k ,

    each from :func:`toolwatch.narx.lagged_gram` without forming ``D_k``; the selection
    (Eq. 4, :func:`toolwatch.narx.frols`) is then exactly FROLS on the stacked regression,
    and the ERRs are refitted on the stacked selected columns. Pooled selection was chosen
    over counting the terms each segment's own FROLS picks: it is one deterministic
    optimisation of the same ERR criterion over all the training data (no tie rule for
    equal counts, no per-segment selections that differ only by noise), its cost is one
    Gram matrix per segment, and the result is checkable against FROLS on the stacked
    dictionary.
    """
    fs = float(fs)
    if not (math.isfinite(fs) and fs > 0):
        raise ModelError(f"fs must be a positive sampling rate in Hz, got {fs}")
    if not 0.0 <= validation < 1.0:
        raise ModelError(f"validation must be a share in [0, 1), got {validation}")
    _check_orders(ny, nu, degree)
    criterion = _check_options(max_terms, err_tol, criterion)
    ny, nu, degree = int(ny), int(nu), int(degree)
    lag = max(ny, nu)
    m = n_candidates(ny, nu, degree, constant)
    _check_gram_size(m)
    gram = np.zeros((m, m))
    dty = np.zeros(m)
    yy = 0.0
    parts: list[tuple[np.ndarray, np.ndarray]] = []
    for k, (u, y) in enumerate(segments):
        ua, ya = check_signal_pair(u, y, min_samples=2)
        n_est = len(ya) - int(round(validation * len(ya)))
        if n_est <= lag + 1:
            raise DataError(f"segment {k} has {len(ya)} samples, too few for lags {ny}/{nu}; "
                            "give longer segments")
        ua, ya = ua[:n_est], ya[:n_est]
        g, d, e = _gram_of(ua, ya, ny, nu, degree, constant, max_bytes)
        gram += g
        dty += d
        yy += e
        parts.append((ua, ya))
    if not parts:
        raise DataError("no segments to select a model structure from; give at least one")
    if yy == 0.0:
        raise DataError("the output y is zero over every segment; nothing to model")
    target = np.concatenate([y[lag:] for _, y in parts])

    def columns(idx: np.ndarray) -> np.ndarray:
        return np.asfortranarray(np.vstack([
            dictionary_columns(u, y, ny, nu, degree, idx, constant=constant)
            for u, y in parts]))

    sel = _frols_gram(gram, dty, target, yy, columns, max_terms=max_terms, err_tol=err_tol,
                      criterion=criterion, collinear_tol=collinear_tol)
    cands = candidate_terms(ny, nu, degree, constant)
    return ModelStructure(terms=tuple(cands[i] for i in sel.indices), fs=fs, ny=ny, nu=nu,
                          degree=degree, constant=bool(constant),
                          err=tuple(float(e) for e in sel.err), n_segments=len(parts),
                          n_samples=len(target),
                          info={"method": "pooled FROLS", "max_terms": int(max_terms),
                                "validation": validation, **(info or {})})


def fit_structure(
    u: np.ndarray,
    y: np.ndarray,
    structure: ModelStructure,
    *,
    lam: str | float = "auto",
    validation: float = 0.2,
    lam_bounds: tuple[float, float] = LAM_BOUNDS,
    min_margin: float = 1e-3,
    seed: int = 0,
) -> NarxModel:
    """Estimate the coefficients of a fixed term set on one segment (Eq. 5), no selection.

    Parameters
    ----------
    u, y : array_like, shape (n,)
        Input and output at the structure's model rate.
    structure : ModelStructure
        The terms to fit.
    lam, validation, lam_bounds, min_margin, seed
        As for :func:`toolwatch.narx.identify`: ridge ``(WᵀW + λI)⁻¹Wᵀy`` on the first
        ``1 - validation`` of the record, λ tuned on the rest (stability, robustness,
        held-out free-run error) when ``lam="auto"``.

    Returns
    -------
    NarxModel
        The structure's terms with this segment's coefficients; ``err`` is each term's
        ERR on this segment in the structure's order; ``extra`` holds ``"fit"``,
        ``"structure"`` (``"fixed"``) and ``"lambda_search"`` as for ``identify``.
    """
    if not isinstance(structure, ModelStructure):
        raise DataError(f"structure must be a ModelStructure, got {type(structure).__name__}")
    _check_fit_options(validation, lam)
    s = structure
    lag = max(s.ny, s.nu)
    ua, ya = check_signal_pair(u, y, min_samples=2)
    n = len(ya)
    n_val = int(round(validation * n))
    n_est = n - n_val
    k = len(s.terms)
    if n_est < lag + 2 * k + 1 or (n_val and n_val < lag + 10):
        raise DataError(f"{n} samples are too few for lags {s.ny}/{s.nu} and {k} terms with "
                        f"{validation:.0%} held out; give a longer record")
    terms: Sequence[Term] = list(s.terms)
    W = dictionary_columns(ua[:n_est], ya[:n_est], s.ny, s.nu, s.degree, s.indices,
                           constant=s.constant)
    target = ya[lag:n_est]
    yy = float(target @ target)
    if yy == 0.0:
        raise DataError("the output y is zero over the fitted samples; nothing to model")
    r, qty = qr_project(W, target)
    err = qty * qty / max(yy, float(qty @ qty))
    svd = _Svd(r, qty)
    extra: dict[str, Any] = {"structure": "fixed"}
    u_val, y_val = ua[n_est - lag:], ya[n_est - lag:]
    lam_value, coef = _coefficients(svd, terms, u_val, y_val, s.fs, lam, lam_bounds,
                                    min_margin, lag, seed, extra)
    model = NarxModel(terms=list(terms), coef=coef, fs=s.fs, err=err, lam=lam_value,
                      ny=s.ny, nu=s.nu, degree=s.degree, extra=extra)
    extra["fit"] = _fit_report(model, target, W, u_val, y_val, lag, n_est, n_val)
    return model
