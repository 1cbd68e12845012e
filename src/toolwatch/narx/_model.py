"""The polynomial NARX model (paper Eq. 1-2, 7) and its JSON file format.

A model is a list of monomial terms with coefficients::

    y(t) = sum_m theta_m * prod_{l in y_lags_m} y(t-l) * prod_{l in u_lags_m} u(t-l)

Signals are taken as zero before t = 0 (the system starts from rest), the convention of
both :meth:`NarxModel.predict` and :meth:`NarxModel.simulate`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolwatch._aot import kernel
from toolwatch._errors import ModelError

FORMAT = "toolwatch.narx/1"

#: The free-run simulation loop (``narx/_kernels.py``), AOT-compiled or JIT.
_simulate_kernel = kernel("simulate")


@dataclass(frozen=True, order=True)
class Term:
    """One monomial: the product of ``y(t-l)`` for ``l in y_lags`` and ``u(t-l)`` for ``u_lags``.

    Lags are stored sorted; a repeated lag is a power (``y_lags=(1, 1)`` is ``y(t-1)^2``).
    The empty term (no lags) is the constant.
    """

    y_lags: tuple[int, ...] = ()
    u_lags: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        ys = tuple(sorted(int(v) for v in self.y_lags))
        us = tuple(sorted(int(v) for v in self.u_lags))
        if any(v < 1 for v in ys + us):
            raise ModelError(f"term lags must be >= 1, got y_lags={ys}, u_lags={us}")
        object.__setattr__(self, "y_lags", ys)
        object.__setattr__(self, "u_lags", us)

    @property
    def degree(self) -> int:
        return len(self.y_lags) + len(self.u_lags)

    @property
    def is_constant(self) -> bool:
        return self.degree == 0

    @property
    def max_lag(self) -> int:
        return max(self.y_lags + self.u_lags, default=0)

    @property
    def name(self) -> str:
        """Readable name, e.g. ``y(t-1)^2 u(t-2)``; ``1`` for the constant."""
        parts = []
        for sym, lags in (("y", self.y_lags), ("u", self.u_lags)):
            for lag in sorted(set(lags)):
                power = lags.count(lag)
                parts.append(f"{sym}(t-{lag})" + (f"^{power}" if power > 1 else ""))
        return " ".join(parts) if parts else "1"

    def __str__(self) -> str:
        return self.name

    def values(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The regressor ``d_m(t)`` for t = 0..len-1, signals zero before t = 0."""
        n = len(y)
        out = np.ones(n)
        for sig, lags in ((y, self.y_lags), (u, self.u_lags)):
            for lag in lags:
                shifted = np.zeros(n)
                if lag < n:
                    shifted[lag:] = sig[: n - lag]
                out *= shifted
        return out


def _lag_matrix(lag_lists: Sequence[tuple[int, ...]]) -> np.ndarray:
    width = max((len(v) for v in lag_lists), default=0)
    mat = np.zeros((len(lag_lists), max(width, 1)), dtype=np.int64)
    for i, lags in enumerate(lag_lists):
        mat[i, : len(lags)] = lags
    return mat


@dataclass
class NarxModel:
    """A polynomial NARX model (paper Eq. 2): terms, coefficients and provenance.

    Parameters
    ----------
    terms : sequence of Term
        The selected model terms ``d_m``.
    coef : array_like, shape (M0,)
        The parameters ``alpha`` (Eq. 4-5), one per term.
    fs : float
        Sampling rate of the signals the model describes, in Hz.
    err : array_like, shape (M0,), optional
        Error reduction ratio of each term at its selection (FROLS).
    lam : float, optional
        Ridge penalty λ of Eq. 5.
    ny, nu, degree : int, optional
        Maximum lags and polynomial degree of the candidate dictionary; taken from the
        terms when not given.
    extra : dict
        Any other keys of the model file (fit statistics, provenance); kept on round trip.
    """

    terms: list[Term]
    coef: np.ndarray
    fs: float
    err: np.ndarray | None = None
    lam: float | None = None
    ny: int | None = None
    nu: int | None = None
    degree: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.terms = [t if isinstance(t, Term) else Term(*t) for t in self.terms]
        self.coef = np.asarray(self.coef, dtype=float).reshape(-1)
        if len(self.coef) != len(self.terms):
            raise ModelError(f"{len(self.terms)} terms but {len(self.coef)} coefficients")
        if len(set(self.terms)) != len(self.terms):
            raise ModelError("the model lists the same term twice; merge their coefficients")
        if not np.all(np.isfinite(self.coef)):
            raise ModelError("the model has a non-finite coefficient")
        if self.err is not None:
            self.err = np.asarray(self.err, dtype=float).reshape(-1)
            if len(self.err) != len(self.terms):
                raise ModelError(f"{len(self.terms)} terms but {len(self.err)} ERR values")
        self.fs = float(self.fs)
        if not (math.isfinite(self.fs) and self.fs > 0):
            raise ModelError(f"fs must be a positive sampling rate in Hz, got {self.fs}")
        if self.ny is None:
            self.ny = max((max(t.y_lags, default=0) for t in self.terms), default=0)
        if self.nu is None:
            self.nu = max((max(t.u_lags, default=0) for t in self.terms), default=0)
        if self.degree is None:
            self.degree = max((t.degree for t in self.terms), default=0)

    # ------------------------------------------------------------------ structure
    @property
    def n_terms(self) -> int:
        return len(self.terms)

    @property
    def max_lag(self) -> int:
        return max((t.max_lag for t in self.terms), default=0)

    @property
    def term_names(self) -> list[str]:
        return [t.name for t in self.terms]

    @property
    def has_constant(self) -> bool:
        return any(t.is_constant for t in self.terms)

    def ar_coefficients(self) -> np.ndarray:
        """``a[l-1]`` = coefficient of the linear term ``y(t-l)`` (the AR part ``c_{1,0}``)."""
        n = max((t.y_lags[0] for t in self.terms if t.y_lags and t.degree == 1), default=0)
        a = np.zeros(n)
        for t, c in zip(self.terms, self.coef, strict=True):
            if t.degree == 1 and t.y_lags:
                a[t.y_lags[0] - 1] = c
        return a

    def input_coefficients(self) -> np.ndarray:
        """``b[l-1]`` = coefficient of the linear term ``u(t-l)`` (``c_{0,1}``)."""
        n = max((t.u_lags[0] for t in self.terms if t.u_lags and t.degree == 1), default=0)
        b = np.zeros(n)
        for t, c in zip(self.terms, self.coef, strict=True):
            if t.degree == 1 and t.u_lags:
                b[t.u_lags[0] - 1] = c
        return b

    @property
    def poles(self) -> np.ndarray:
        """Roots of ``z^n - a_1 z^(n-1) - ... - a_n`` (the linear AR part)."""
        a = self.ar_coefficients()
        if len(a) == 0 or not np.any(a):
            return np.zeros(0, dtype=complex)
        return np.roots(np.concatenate(([1.0], -a))).astype(complex)

    @property
    def spectral_radius(self) -> float:
        p = self.poles
        return float(np.max(np.abs(p))) if len(p) else 0.0

    @property
    def stability_margin(self) -> float:
        """``1 - max|pole|``: positive when the linear AR part is stable."""
        return 1.0 - self.spectral_radius

    @property
    def is_stable(self) -> bool:
        return self.spectral_radius < 1.0

    # ------------------------------------------------------------------ evaluation
    def regressors(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Matrix ``W`` (n, M0) of the model's terms evaluated on measured ``u``, ``y``."""
        u, y = _as_pair(u, y)
        if not self.terms:
            return np.zeros((len(y), 0))
        return np.column_stack([t.values(u, y) for t in self.terms])

    def predict(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One-step-ahead prediction ``ŷ(t)`` from measured past ``y`` and ``u``."""
        return self.regressors(u, y) @ self.coef

    def simulate(self, u: np.ndarray, y0: np.ndarray | None = None) -> np.ndarray:
        """Free-run simulation driven by ``u`` (past outputs are the model's own).

        ``y0`` optionally fixes the first ``len(y0)`` outputs (e.g. measured values);
        otherwise the system starts from rest. A compiled loop: one pass, O(n M0).
        """
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        init = np.zeros(0) if y0 is None else np.ascontiguousarray(y0, dtype=float).reshape(-1)
        if len(init) > len(u):
            raise ModelError(f"y0 has {len(init)} samples, more than the {len(u)} of u")
        ylag = _lag_matrix([t.y_lags for t in self.terms])
        ulag = _lag_matrix([t.u_lags for t in self.terms])
        with np.errstate(all="ignore"):
            return _simulate_kernel(u, np.ascontiguousarray(self.coef, dtype=float), ylag,
                                    ulag, init)

    # ------------------------------------------------------------------ reporting
    def summary(self) -> str:
        """A readable table: one row per term with coefficient, ERR and cumulative ERR.

        Followed by λ, the stability margin of the linear AR part and, for an identified
        model, the one-step and free-run fits (NMSE) of ``extra["fit"]``.
        """
        width = max([len("term")] + [len(n) for n in self.term_names])
        lines = [f"{'#':>3}  {'term':<{width}}  {'coefficient':>13}  {'ERR':>10}  {'sum ERR':>8}"]
        total = 0.0
        for i, (name, c) in enumerate(zip(self.term_names, self.coef, strict=True)):
            if self.err is None:
                lines.append(f"{i + 1:>3}  {name:<{width}}  {c:>13.6g}")
                continue
            total += float(self.err[i])
            lines.append(f"{i + 1:>3}  {name:<{width}}  {c:>13.6g}  {self.err[i]:>10.4g}  "
                         f"{total:>8.6f}")
        lam = "none" if self.lam is None else f"{self.lam:.4g}"
        lines.append(f"terms {self.n_terms} (ny={self.ny}, nu={self.nu}, degree={self.degree}), "
                     f"fs {self.fs:g} Hz, lambda {lam}, stability margin "
                     f"{self.stability_margin:.4g} ({'stable' if self.is_stable else 'UNSTABLE'})")
        fit = self.extra.get("fit", {})
        labels = (("nmse_one_step_estimation", "one-step NMSE (estimation)"),
                  ("nmse_one_step_validation", "one-step NMSE (validation)"),
                  ("nmse_free_run_validation", "free-run NMSE (validation)"))
        parts = [f"{label} {fit[key]:.4g}" for key, label in labels if key in fit]
        if parts:
            lines.append(", ".join(parts))
        return "\n".join(lines)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        terms = []
        for i, (t, c) in enumerate(zip(self.terms, self.coef, strict=True)):
            entry: dict[str, Any] = {"coef": float(c), "y_lags": list(t.y_lags),
                                     "u_lags": list(t.u_lags)}
            if self.err is not None:
                entry["err"] = float(self.err[i])
            terms.append(entry)
        out: dict[str, Any] = {"format": FORMAT, "fs": self.fs, "ny": self.ny, "nu": self.nu,
                               "degree": self.degree}
        if self.lam is not None:
            out["lambda"] = float(self.lam)
        out["terms"] = terms
        for key, value in self.extra.items():
            out.setdefault(key, value)
        return out

    def to_json(self, path: str | Path | None = None) -> str:
        """The model in the ``toolwatch.narx/1`` format; written to ``path`` if given."""
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NarxModel:
        if not isinstance(data, dict):
            raise ModelError("a NARX model file holds one JSON object")
        fmt = data.get("format")
        if fmt != FORMAT:
            raise ModelError(
                f"not a toolwatch NARX model (format {fmt!r}, expected {FORMAT!r}); "
                "write it with 'toolwatch identify' or add the format key"
            )
        for key in ("fs", "terms"):
            if key not in data:
                raise ModelError(f"the model file has no {key!r} key")
        raw_terms = data["terms"]
        if not isinstance(raw_terms, list):
            raise ModelError("'terms' must be a list of {coef, y_lags, u_lags} objects")
        terms, coef, errs = [], [], []
        for i, entry in enumerate(raw_terms):
            try:
                terms.append(Term(tuple(entry.get("y_lags", [])), tuple(entry.get("u_lags", []))))
                coef.append(float(entry["coef"]))
            except (KeyError, TypeError, AttributeError, ValueError) as exc:
                raise ModelError(f"term {i} of the model file is malformed ({exc})") from None
            errs.append(entry.get("err"))
        err = np.array(errs, dtype=float) if errs and all(e is not None for e in errs) else None
        known = {"format", "fs", "ny", "nu", "degree", "lambda", "terms"}
        extra = {k: v for k, v in data.items() if k not in known}
        lam = data.get("lambda")
        return cls(terms=terms, coef=np.array(coef), fs=data["fs"], err=err,
                   lam=None if lam is None else float(lam), ny=data.get("ny"),
                   nu=data.get("nu"), degree=data.get("degree"), extra=extra)

    @classmethod
    def from_json(cls, source: str | Path) -> NarxModel:
        """Load a model from a JSON string or a path to a ``.json`` file."""
        text = str(source)
        if isinstance(source, Path) or not text.lstrip().startswith("{"):
            path = Path(source)
            if not path.exists():
                raise ModelError(f"model file not found: {path}")
            try:
                text = path.read_text(encoding="utf-8")
            except UnicodeDecodeError:
                raise ModelError(f"{path} is not a text (JSON) file; give the model JSON "
                                 "written by 'toolwatch identify'") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            msg = f"the model file is not valid JSON ({exc.msg} at line {exc.lineno})"
            raise ModelError(msg) from None
        return cls.from_dict(data)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, NarxModel):
            return NotImplemented
        return self.to_dict() == other.to_dict()


def _as_pair(u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = np.asarray(u, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    if len(u) != len(y):
        raise ModelError(f"u has {len(u)} samples but y has {len(y)}; give signals of equal length")
    return u, y


def terms_from_names(items: Iterable[tuple[Sequence[int], Sequence[int]]]) -> list[Term]:
    """Build terms from ``(y_lags, u_lags)`` pairs."""
    return [Term(tuple(y), tuple(u)) for y, u in items]
