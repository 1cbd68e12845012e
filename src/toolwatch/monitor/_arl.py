"""Average run lengths of a chart by simulation and by block bootstrap."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from toolwatch._errors import DataError
from toolwatch.monitor._charts import whitening
from toolwatch.monitor._engines import Engine, MewmaEngine
from toolwatch.monitor._limits import block_bootstrap_indices
from toolwatch.monitor._rules import check_rule

_CELLS = 250_000  # floats per simulated chunk (cache sized): bounds memory, not the result
_FIRST_CHUNK = 32  # chunks start short and double, so early alarms waste little work


@dataclass(frozen=True)
class ArlEstimate:
    """An average run length with its Monte Carlo standard error.

    Attributes
    ----------
    arl : float
        Mean number of samples up to and including the alarm point.
    se : float
        Standard error of ``arl`` (sample standard deviation / sqrt(n_reps)).
    n_reps : int
        Replicate streams.
    n_censored : int
        Streams with no alarm within ``max_len`` samples (counted as ``max_len``, so
        ``arl`` is then a lower bound).
    max_len : int
        Longest stream simulated.
    method : str
        ``"simulation"`` (Gaussian streams) or ``"bootstrap"`` (resampled training stream).
    noncentrality : float
        Size of the mean shift, :math:`\\sqrt{\\mu^T \\Sigma^{-1} \\mu}` (0: in control).
    """

    arl: float
    se: float
    n_reps: int
    n_censored: int
    max_len: int
    method: str
    noncentrality: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_lengths(
    engine: Engine,
    draw: Callable[[int, int], np.ndarray] | None,
    ucl: float,
    run_length: int = 7,
    rule: str = "successive",
    rule_window: int | None = None,
    n_reps: int = 200,
    max_len: int = 20000,
    chunk_multiple: int = 1,
    prefill: Callable[[int, int], np.ndarray] | None = None,
    dim: int = 1,
    draw_active: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> np.ndarray:
    """Run lengths of ``n_reps`` replicate streams drawn by ``draw(n_streams, length)``.

    ``draw`` returns an array ``(n_streams, length, d)`` in the engine's simulation space;
    ``prefill`` (default ``draw``) fills a moving window before the first monitored
    sample. Streams are advanced chunk by chunk; those that have alarmed are dropped. A
    stream with no alarm within ``max_len`` gets run length ``max_len + 1``.
    ``draw_active(ids, length)``, when given, replaces both: it is told which replicate
    streams are still running, so a stream can continue where its last chunk ended
    (whole resampled rounds, :class:`RoundStream`).
    """
    m = check_rule(rule, run_length, rule_window)
    rl = np.full(n_reps, max_len + 1, dtype=np.int64)
    active = np.arange(n_reps)

    def sample(n: int, length: int) -> np.ndarray:
        if draw_active is not None:
            return draw_active(active, length)
        assert draw is not None, "run_lengths needs draw or draw_active"
        return draw(n, length)

    first = prefill if prefill is not None and draw_active is None else sample
    state = engine.fast_init(first, n_reps)
    run = np.zeros(n_reps, dtype=np.int64)
    flags = np.zeros((n_reps, m - 1), dtype=bool)
    pos, grow = 0, _FIRST_CHUNK
    while pos < max_len and active.size:
        length = max(16, min(grow, _CELLS // (active.size * max(dim, 1))))
        length = min(-(-length // chunk_multiple) * chunk_multiple, max_len - pos)
        grow *= 2
        stat, state = engine.fast(sample(active.size, length), state)
        above = stat > ucl
        idx = np.arange(length)
        if rule == "successive":
            floor = (-1 - run)[:, None]
            last_false = np.maximum.accumulate(np.where(~above, idx, floor), axis=1)
            counts = idx - last_false
            run = counts[:, -1]
        else:
            ext = np.concatenate([flags, above], axis=1).astype(np.int64)
            c = np.concatenate([np.zeros((ext.shape[0], 1), np.int64), np.cumsum(ext, axis=1)], 1)
            counts = c[:, m : m + length] - c[:, :length]
            flags = ext[:, ext.shape[1] - (m - 1) :].astype(bool)
        hit = counts >= run_length
        done = hit.any(axis=1)
        rl[active[done]] = pos + np.argmax(hit[done], axis=1) + 1
        keep = ~done
        active = active[keep]
        state = {k: v[keep] for k, v in state.items()}
        run, flags = run[keep], flags[keep]
        pos += length
    return rl


def _estimate(rl: np.ndarray, max_len: int, method: str, delta: float) -> ArlEstimate:
    capped = np.minimum(rl, max_len)
    n = rl.size
    se = float(capped.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return ArlEstimate(float(capped.mean()), se, int(n), int((rl > max_len).sum()), int(max_len),
                       method, float(delta))


def shift_vector(cov: np.ndarray, noncentrality: float) -> np.ndarray:
    """Mean shift of the given noncentrality along the direction of largest variance."""
    cov = np.atleast_2d(cov)
    eigval, eigvec = np.linalg.eigh(cov)
    v = eigvec[:, -1]
    return noncentrality * np.sqrt(max(float(eigval[-1]), 0.0)) * v


def _check_reps(n_reps: int, max_len: int) -> None:
    if n_reps < 2 or max_len < 1:
        raise DataError(f"need n_reps >= 2 and max_len >= 1, got {n_reps} and {max_len}")


def arl_simulate(
    engine: Engine,
    ucl: float,
    mean: np.ndarray,
    cov: np.ndarray,
    noncentrality: float = 0.0,
    run_length: int = 7,
    rule: str = "successive",
    rule_window: int | None = None,
    n_reps: int = 200,
    max_len: int = 20000,
    random_state: int | np.random.Generator | None = 0,
) -> ArlEstimate:
    """ARL of a chart on iid Gaussian streams, by Monte Carlo simulation.

    Parameters
    ----------
    engine : chart engine
        The chart (its in-control reference and whitening fixed, as after training).
    ucl : float
        Upper control limit.
    mean, cov : ndarray
        In-control mean and covariance of one sample in the engine's simulation space.
    noncentrality : float, default 0
        Mean shift :math:`\\delta = \\sqrt{\\mu^T \\Sigma^{-1} \\mu}` applied from the first
        monitored sample, along the direction of largest variance (0 gives ARL0).
    run_length, rule, rule_window
        The alarm rule, see :func:`alarm_index`.
    n_reps, max_len : int
        Replicate streams and their maximum length.
    random_state : int or Generator, optional

    Returns
    -------
    ArlEstimate

    Notes
    -----
    A moving-window chart starts with its window already full of in-control samples, as
    when monitoring continues from training; MEWMA starts from zero (the zero-state ARL
    of the published tables). The run length counts samples up to and including the alarm.

    On a trained monitor ``mean`` and ``cov`` are the training estimates, taken as the
    truth: this is the plug-in ARL. It leaves out the estimation error of the chart's own
    reference and limit, so for a small training set it overstates the in-control ARL of
    that chart on the real process (2-5 times at ``P1 = 120``, see docs/monitoring.md).

    References
    ----------
    .. [1] Lowry et al., *Technometrics* 34(1), 1992 (MEWMA ARLs by simulation).
    """
    _check_reps(n_reps, max_len)
    rng = np.random.default_rng(random_state)
    mean = np.atleast_1d(np.asarray(mean, dtype=float))
    cov = np.atleast_2d(np.asarray(cov, dtype=float))
    eigval, eigvec = np.linalg.eigh(cov)
    root = eigvec * np.sqrt(np.clip(eigval, 0.0, None))
    shift = shift_vector(cov, noncentrality)

    def in_control(n: int, length: int) -> np.ndarray:
        white = rng.standard_normal((n * length, mean.size))
        return (mean + white @ root.T).reshape(n, length, mean.size)

    def draw(n: int, length: int) -> np.ndarray:
        return in_control(n, length) + shift

    rl = run_lengths(engine, draw, ucl, run_length, rule, rule_window, n_reps, max_len,
                     prefill=in_control, dim=mean.size)
    return _estimate(rl, max_len, "simulation", noncentrality)


def arl_bootstrap(
    engine: Engine,
    ucl: float,
    stream: np.ndarray,
    noncentrality: float = 0.0,
    block_length: int = 40,
    run_length: int = 7,
    rule: str = "successive",
    rule_window: int | None = None,
    n_reps: int = 200,
    max_len: int = 20000,
    random_state: int | np.random.Generator | None = 0,
) -> ArlEstimate:
    """ARL of a chart on moving-block bootstrap resamples of the training stream.

    Replicate streams are concatenations of blocks of ``block_length`` consecutive training
    samples (Künsch 1989), so they keep the training stream's distribution and its short
    range dependence without a Gaussian assumption. ``noncentrality`` adds a mean shift
    as in :func:`arl_simulate`, measured with the training covariance. The resamples
    come from the stream that set the chart's reference and limit, so, like the plug-in
    simulation, this ARL0 is optimistic for a small training set.
    """
    _check_reps(n_reps, max_len)
    rng = np.random.default_rng(random_state)
    s = np.asarray(stream, dtype=float)
    if s.ndim == 1:
        s = s[:, None]
    b = int(min(max(block_length, 1), len(s)))
    shift = shift_vector(np.cov(s.T), noncentrality) if noncentrality else np.zeros(s.shape[1])

    def in_control(n: int, length: int) -> np.ndarray:
        return s[block_bootstrap_indices(len(s), length, b, rng, n)]

    def draw(n: int, length: int) -> np.ndarray:
        return in_control(n, length) + shift

    rl = run_lengths(engine, draw, ucl, run_length, rule, rule_window, n_reps, max_len,
                     chunk_multiple=b, prefill=in_control, dim=s.shape[1])
    return _estimate(rl, max_len, "bootstrap", noncentrality)


def mewma_arl(
    p: int,
    lam: float,
    h: float,
    noncentrality: float = 0.0,
    n_reps: int = 4000,
    max_len: int = 20000,
    covariance: str = "asymptotic",
    random_state: int | np.random.Generator | None = 0,
) -> ArlEstimate:
    """Zero-state ARL of a ``p``-variate MEWMA chart with limit ``h``, by simulation.

    Observations are standard normal (ARL depends on the shift only through its
    noncentrality); the chart signals at the first :math:`T_i^2 > h`.

    References
    ----------
    .. [1] Lowry et al., *Technometrics* 34(1), 46-53, 1992.
    """
    engine = MewmaEngine(np.zeros(p), whitening(np.eye(p))[0], lam, covariance)
    return arl_simulate(engine, h, np.zeros(p), np.eye(p), noncentrality, 1, "successive",
                        None, n_reps, max_len, random_state)
