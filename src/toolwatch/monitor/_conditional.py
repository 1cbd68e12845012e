"""In-control ARL with the estimation error in it: bootstrap over training rounds.

A trained chart's in-control run length depends on how well its reference and limit were
estimated: the *conditional* ARL0 of that chart on the real process is a random quantity
over training sets. Its plug-in figure (the chart taken as the truth) is optimistic. This
module estimates its distribution by the bootstrap of Gandy & Kvaløy (2013): resample the
training *rounds* with replacement, refit the whole monitor on the resample, and run the
refitted chart on streams of the original training rounds; the spread of those ARL0 values
stands for the spread of the real chart's ARL0 over training sets.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
from sklearn.base import clone
from threadpoolctl import threadpool_limits

from toolwatch._errors import DataError
from toolwatch.monitor._arl import ArlEstimate, _check_reps, _estimate, run_lengths
from toolwatch.monitor._engines import Engine, SpeEngine, T2Engine

if TYPE_CHECKING:
    from toolwatch.monitor._monitor import Monitor


PROCESSES = ("effects", "rounds")


class RoundStream:
    r"""Replicate streams of rounds laid end to end: resampled whole, or with new effects.

    Parameters
    ----------
    data : ndarray, shape (P, d)
        One row per sample, in the chart's simulation space.
    ids : ndarray of int, shape (P,)
        Round of every row (``0 .. m-1``); each round keeps its samples' order.
    rng : numpy Generator
    prefill : bool, default False
        The first draw of each stream fills a moving window: it is the end of a random
        round, and monitoring then starts at the beginning of a fresh one (the convention
        of :func:`exact_round_arl`).
    effects : bool, default False
        ``False``: each new round is a training round drawn with replacement.
        ``True``: it is the within-round residuals of a random training round,
        :math:`t_p - \bar t_r`, moved to a new round mean
        :math:`\bar{\bar t} + \sum_s g_s (\bar t_s - \bar{\bar t})` with
        :math:`g_s \sim N(0, 1/(m-1))` iid, whose covariance is exactly the covariance
        :math:`S_B` of the training round means. New rounds then differ from every
        training round, as a new round cut does.

    Notes
    -----
    Each replicate stream remembers where it is, so a round cut by the end of one chunk of
    :func:`~toolwatch.monitor._arl.run_lengths` goes on in the next (``draw_active``).
    """

    def __init__(self, data: np.ndarray, ids: np.ndarray, rng: np.random.Generator,
                 prefill: bool = False, effects: bool = False) -> None:
        data = np.asarray(data, dtype=float)
        ids = np.asarray(ids, dtype=np.int64)
        order = np.argsort(ids, kind="stable")  # rows grouped by round, order kept
        self.sizes = np.bincount(ids)
        self.starts = np.concatenate([[0], np.cumsum(self.sizes)[:-1]])
        self.flat = data[order]
        means = np.add.reduceat(self.flat, self.starts, axis=0) / self.sizes[:, None]
        self.grand = means.mean(axis=0)
        self.spread = (means - self.grand) / np.sqrt(max(self.sizes.size - 1, 1))
        self.resid = self.flat - np.repeat(means, self.sizes, axis=0)
        self.rng = rng
        self.pending: dict[int, np.ndarray] = {}
        self.prefill = prefill
        self.effects = effects

    def _rounds(self, length: int) -> np.ndarray:
        """Enough new rounds, laid end to end, for ``length`` samples (a few more)."""
        count = -(-length // int(self.sizes.min())) if length > 0 else 0
        pick = self.rng.integers(self.sizes.size, size=count)
        lens = self.sizes[pick]
        offsets = np.cumsum(lens) - lens
        idx = np.repeat(self.starts[pick] - offsets, lens) + np.arange(int(lens.sum()))
        if not self.effects:
            return self.flat[idx]
        new_means = self.grand + self.rng.standard_normal((count, self.sizes.size)) @ self.spread
        return self.resid[idx] + np.repeat(new_means, lens, axis=0)

    def _rows(self, rep: int, length: int) -> np.ndarray:
        if self.prefill and rep not in self.pending:
            self.pending[rep] = self.flat[:0]
            rows = self._rounds(length)
            return rows[len(rows) - length :]
        have = self.pending.get(rep, self.flat[:0])
        rows = np.concatenate([have, self._rounds(length - len(have))])
        self.pending[rep] = rows[length:]
        return rows[:length]

    def draw(self, active: np.ndarray, length: int) -> np.ndarray:
        """The next ``length`` samples of each replicate stream in ``active``."""
        return np.stack([self._rows(int(a), length) for a in active])


#: Largest Markov chain (rounds x run counts) solved directly; beyond it, simulation.
MAX_STATES = 2000


def _round_flags(engine: Engine, ucl: float, data: np.ndarray, rounds: list[np.ndarray]
                 ) -> list[np.ndarray] | None:
    """Exceedances of round ``j`` after each round ``i``: ``out[j]``, shape (m, n_j).

    Only the first ``w - 1`` points of a round see the round before; the rest are
    computed once. None where the chart's memory is not confined to the previous round
    (MEWMA, or a round shorter than the ``w - 1`` samples a T² window reaches back).
    """
    if isinstance(engine, T2Engine):
        back = engine.window - 1
        if min(r.size for r in rounds) < back:
            return None
    elif isinstance(engine, SpeEngine):
        back = 0
    else:
        return None
    m, d = len(rounds), data.shape[1]
    out = []
    for rj in rounds:
        x = data[rj]
        if back:
            tails = np.stack([data[ri[ri.size - back :]] for ri in rounds])
            head, _ = engine.fast(np.ascontiguousarray(np.broadcast_to(x[:back], (m, back, d))),
                                  {"history": tails})
            rest, _ = engine.fast(x[None, back:], {"history": x[None, :back]})
            stat = np.concatenate([head, np.broadcast_to(rest, (m, rest.shape[1]))], axis=1)
        else:
            state = {"history": x[None, :0]} if isinstance(engine, T2Engine) else {}
            stat = np.broadcast_to(engine.fast(x[None], state)[0], (m, rj.size))
        out.append(stat > ucl)
    return out


def _round_outcomes(f: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Alarm position (1-based, 0 = none) and the run count left, for start counts 0..k-1.

    ``f`` has shape (m, n): one round's exceedances after each of ``m`` previous rounds.
    Returns two arrays of shape (m, k).
    """
    m, n = f.shape
    idx = np.arange(n)
    last_false = np.maximum.accumulate(np.where(~f, idx, -1), axis=1)
    run0 = idx - last_false  # run count at each point, started from 0
    lead = np.where((~f).any(axis=1), np.argmax(~f, axis=1), n)  # leading exceedances
    hit = run0 >= k
    p_int = np.where(hit.any(axis=1), np.argmax(hit, axis=1) + 1, 0)
    c = np.arange(k)[None, :]
    early = (k - c) <= lead[:, None]  # the start count plus the leading run reaches k
    pos = np.where(early, k - c, p_int[:, None])
    end = np.where(lead[:, None] == n, c + n, run0[:, -1][:, None])
    return pos, np.where(pos > 0, 0, end)


def _reaches(A: np.ndarray, target: np.ndarray) -> np.ndarray:
    """States with a path (edges ``A[s, t]``) into ``target``, ``target`` included."""
    got = target.copy()
    while True:
        new = got | (A @ got)
        if (new == got).all():
            return got
        got = new


def exact_round_arl(engine: Engine, ucl: float, data: np.ndarray, ids: np.ndarray,
                    run_length: int = 7) -> float | None:
    r"""In-control ARL on streams of whole rounds drawn with replacement, without simulation.

    For the "k successive points" rule and a chart whose window reaches back at most into
    the previous round (T² with every round at least ``w - 1`` long, SPE), the
    exceedances in a round depend only on that round and the one before. The stream is
    then a Markov chain on (round, run count at its end) and the ARL solves

    .. math:: E_{j,c} = \frac{1}{m} \sum_{j'} \left[ a_{j j' c} \text{ if round } j'
              \text{ alarms, else } n_{j'} + E_{j', c'} \right],

    with :math:`a` the alarm position inside round :math:`j'` and :math:`c'` the run count
    it leaves; the stream starts after a random round (its tail fills the window) with
    count 0. Returns ``inf`` when the stream can run forever without an alarm, and None
    when the chart's memory is longer or the chain too large (then :func:`arl_rounds`
    simulates).
    """
    ids = np.asarray(ids, dtype=np.int64)
    m, k = int(ids.max()) + 1, int(run_length)
    if m * k > MAX_STATES:
        return None
    rounds = [np.flatnonzero(ids == r) for r in range(m)]
    flags = _round_flags(engine, ucl, np.asarray(data, dtype=float), rounds)
    if flags is None:
        return None
    n = np.array([r.size for r in rounds], dtype=float)
    pos = np.zeros((m, m, k))  # previous round i, round j, start count c
    left = np.zeros((m, m, k), dtype=np.int64)
    for j in range(m):
        pos[:, j], left[:, j] = _round_outcomes(flags[j], k)
    alarm = pos > 0
    size = m * k
    # state (i, c): round i just ended with run count c; step to round j, chance 1/m
    r = (np.where(alarm, pos, n[None, :, None]).sum(axis=1) / m).reshape(size)  # (i, c)
    P4 = np.zeros((m, k, m, k))
    ii, jj, cc = np.nonzero(~alarm)
    np.add.at(P4, (ii, cc, jj, left[ii, jj, cc]), 1.0 / m)
    P = P4.reshape(size, size)
    # E is finite where an alarm is certain: no reachable state is one that never alarms
    A = P > 0
    can_alarm = _reaches(A, alarm.any(axis=1).reshape(size))
    finite = ~_reaches(A, ~can_alarm)
    E = np.full(size, np.inf)
    if finite.any():
        f = np.flatnonzero(finite)
        E[f] = np.linalg.solve(np.eye(f.size) - P[np.ix_(f, f)], r[f])
    first = np.where(alarm[:, :, 0], pos[:, :, 0], n[None, :] + E.reshape(m, k)[
        np.arange(m)[None, :], left[:, :, 0]])
    return float(first.mean())


def arl_rounds(
    engine: Engine,
    ucl: float,
    data: np.ndarray,
    ids: np.ndarray,
    run_length: int = 7,
    rule: str = "successive",
    rule_window: int | None = None,
    n_reps: int = 200,
    max_len: int = 20000,
    random_state: int | np.random.Generator | None = 0,
    process: str = "rounds",
) -> ArlEstimate:
    """In-control ARL of a fixed chart on streams of rounds (:class:`RoundStream`).

    ``process="rounds"``: training rounds resampled whole; exact
    (:func:`exact_round_arl`, ``method="rounds-exact"``, ``se = 0``) for the successive
    rule when the chart's memory stays within the previous round, else simulated
    (``method="rounds"``). ``process="effects"``: new rounds, the training rounds'
    residuals with new round means (``method="effects"``), always simulated. The moving
    window is prefilled from the stream itself.
    """
    if process not in PROCESSES:
        raise DataError(f"process must be one of {PROCESSES}, got {process!r}")
    d = np.asarray(data, dtype=float)
    if d.ndim == 1:
        d = d[:, None]
    if rule == "successive" and process == "rounds":
        arl = exact_round_arl(engine, ucl, d, ids, run_length)
        if arl is not None:
            return ArlEstimate(arl, 0.0, 0, 0, 0, "rounds-exact", 0.0)
    _check_reps(n_reps, max_len)
    rng = np.random.default_rng(random_state)
    stream = RoundStream(d, ids, rng, prefill=isinstance(engine, T2Engine),
                         effects=process == "effects")
    rl = run_lengths(engine, None, ucl, run_length, rule, rule_window, n_reps, max_len,
                     dim=d.shape[1], draw_active=stream.draw)
    return _estimate(rl, max_len, process, 0.0)


def _sim_space(mon: Monitor, X: np.ndarray) -> np.ndarray:
    from toolwatch.monitor._calibration import sim_stream

    return sim_stream(mon, mon._chart_input(X))


def _refits(mon: Monitor, X: np.ndarray, ids: np.ndarray, rounds: list[np.ndarray],
            names: list[str], n_boot: int, rng: np.random.Generator, kw: dict[str, Any]
            ) -> tuple[list[float], int, int]:
    """ARL0 on the original rounds of ``n_boot`` monitors refit on resampled rounds."""
    m = len(rounds)
    values: list[float] = []
    censored = failed = 0
    for _ in range(n_boot):
        pick = rng.integers(0, m, m)
        rows = np.concatenate([rounds[r] for r in pick])
        groups = np.repeat(np.arange(m), [rounds[r].size for r in pick])
        star = clone(mon).set_params(arl=False, arl_boot=0, training_check=False)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                star.fit(X[rows], groups=groups, feature_names=names)
        except DataError:
            failed += 1
            continue
        est = arl_rounds(star.engine_, star.ucl_, _sim_space(star, X), ids, random_state=rng,
                         **kw)
        values.append(est.arl)
        censored += int(est.n_censored > 0 or not np.isfinite(est.arl))
    return values, censored, failed


def conditional_arl0(
    mon: Monitor,
    X: np.ndarray,
    ids: np.ndarray,
    n_boot: int = 40,
    n_reps: int = 20,
    max_len: int = 10000,
    random_state: int | None = 0,
    process: str = "effects",
) -> dict[str, Any]:
    """Bootstrap distribution of the conditional in-control ARL of a trained monitor.

    Parameters
    ----------
    mon : Monitor
        The trained monitor (its parameters are reused; it is not changed).
    X : ndarray, shape (P1, R)
        Its training features, in stream order.
    ids : ndarray of int, shape (P1,)
        Training round of every row (or pseudo-rounds: consecutive blocks).
    n_boot : int, default 40
        Bootstrap refits.
    n_reps, max_len : int
        Replicate streams per refit and their length cap (a refit with no alarm on any
        stream within ``max_len`` has ARL0 ``>= max_len``).
    random_state : int, optional
    process : {"effects", "rounds"}, default "effects"
        The stand-in for the process the ARL is measured on (:class:`RoundStream`):
        new rounds (training residuals with new round means of the training rounds'
        covariance), or the training rounds themselves resampled whole (exact where
        :func:`exact_round_arl` applies). Only ``"effects"`` shows a chart rounds unlike
        any training round, the usual source of false alarms.

    Returns
    -------
    dict
        ``values`` (ARL0 of each refit, in samples), ``q10``, ``median``, ``mean``,
        ``plugin`` (the trained chart itself on the same round streams), ``n_boot``,
        ``n_failed`` (refits that could not be fitted, e.g. a singular covariance),
        ``n_censored`` (refits whose ARL0 is a lower bound), ``n_reps``, ``max_len``,
        ``n_rounds``, ``method``, ``process``.

    Notes
    -----
    For :math:`b = 1..B`: draw :math:`m` of the :math:`m` training rounds with
    replacement, concatenate them into a training stream :math:`D^*_b`, refit the whole
    monitor (standardisation, PCA, reference, covariance, limit) on it, and estimate the
    in-control ARL of the refitted chart on streams of rounds made from the *original*
    training rounds (:class:`RoundStream`), the stand-in for the process. The values
    :math:`\\mathrm{ARL}_0(\\hat\\theta^*_b; \\hat F)` estimate the distribution of
    :math:`\\mathrm{ARL}_0(\\hat\\theta; F)` over training sets [1]_; the 10 % quantile
    is the figure to quote ("in 90 % of training sets the chart runs at
    least this long before a false alarm"). Rounds, not points, are resampled, because
    samples of one round share its round effect. The Monte Carlo error of each value
    (``n_reps`` streams) widens the distribution a little.

    References
    ----------
    .. [1] A. Gandy, J. T. Kvaløy, "Guaranteed conditional performance of control charts
       via bootstrap methods", *Scand. J. Statist.* 40(4), 647-668, 2013.
    .. [2] W. A. Jones, C. W. Champ, S. E. Rigdon, "The performance of exponentially
       weighted moving average charts with estimated parameters", *Technometrics* 43(2),
       156-167, 2001.
    """
    if n_boot < 2:
        raise DataError(f"the ARL0 bootstrap needs n_boot >= 2, got {n_boot}")
    _check_reps(n_reps, max_len)
    ids = np.asarray(ids, dtype=np.int64)
    m = int(ids.max()) + 1
    rounds = [np.flatnonzero(ids == r) for r in range(m)]
    rng = np.random.default_rng(random_state)
    kw: dict[str, Any] = {"run_length": int(mon.run_length), "rule": mon.rule,
          "rule_window": mon.rule_window, "n_reps": int(n_reps), "max_len": int(max_len),
          "process": process}
    plugin = arl_rounds(mon.engine_, mon.ucl_, _sim_space(mon, X), ids, random_state=rng, **kw)
    names = list(mon.feature_names_in_)
    with threadpool_limits(1):  # many small refits: one BLAS thread is faster
        values, censored, failed = _refits(mon, X, ids, rounds, names, n_boot, rng, kw)
    v = np.asarray(values)
    return {
        "method": "round bootstrap (Gandy & Kvaloy 2013)",
        "values": v.tolist(),
        "q10": float(np.quantile(v, 0.1, method="inverted_cdf")) if v.size else None,
        "median": float(np.quantile(v, 0.5, method="inverted_cdf")) if v.size else None,
        "mean": float(v.mean()) if v.size else None,
        "plugin": plugin.to_dict(),
        "n_boot": int(n_boot),
        "n_failed": failed,
        "n_censored": censored,
        "n_reps": int(n_reps),
        "max_len": int(max_len),
        "n_rounds": m,
        "process": process,
    }
