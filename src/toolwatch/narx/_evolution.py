"""Differential evolution over one variable, the λ search's optimiser, without SciPy's set-up.

``scipy.optimize.differential_evolution`` spends about as long on its own bookkeeping
(argument checks, a seeded ``RandomState``, per-candidate Python calls, the result object)
as the λ search spends on its objective. The search needs one case only: one variable,
strategy ``best1bin``, ``updating="deferred"``, ``vectorized=True``, no polishing, no
constraints, an initial population given as an array. This module runs that case with
the same arithmetic and the same stream of random numbers in the same order, so it returns
the same ``x`` as SciPy (tested against it in ``tests/narx/test_perf_evolution.py``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Evolution", "evolve_1d"]

_STATES: dict[int, dict[str, Any]] = {}
_LOCAL = threading.local()


def _generator(seed: int) -> np.random.RandomState:
    """``np.random.RandomState(seed)``, restored from a cached state (seeding costs 0.2 ms).

    One generator per thread is kept and reset; the stream is that of a fresh
    ``RandomState(seed)``.
    """
    state = _STATES.get(seed)
    if state is None:
        state = _STATES[seed] = np.random.RandomState(seed).get_state(legacy=False)
    rng = getattr(_LOCAL, "rng", None)
    if rng is None:
        rng = _LOCAL.rng = np.random.RandomState(seed)
    rng.set_state(state)
    return rng


@dataclass(frozen=True)
class Evolution:
    """Result of :func:`evolve_1d`: the best ``x``, its objective, generations and calls."""

    x: float
    fun: float
    generations: int
    calls: int


def evolve_1d(
    func: Callable[[np.ndarray], np.ndarray],
    bounds: tuple[float, float],
    init: np.ndarray,
    *,
    seed: int,
    maxiter: int,
    tol: float,
    mutation: tuple[float, float] = (0.5, 1.0),
) -> Evolution:
    """Minimise ``func`` over ``[low, high]`` by differential evolution (best/1/bin).

    Parameters
    ----------
    func : callable
        ``func(xs) -> values``, both shape ``(S,)``: the objective of a whole population.
    bounds : (float, float)
        ``(low, high)``.
    init : array_like, shape (S,) or (S, 1)
        The initial population (``S >= 5``), clipped to the bounds.
    seed : int
        Seed of the legacy ``np.random.RandomState`` stream (SciPy's ``seed=`` argument).
    maxiter : int
        Most generations.
    tol : float
        Stop once ``std(energies) <= tol * |mean(energies)|``.
    mutation : (float, float)
        Dithering range of the differential weight, drawn once per generation.

    Returns
    -------
    Evolution

    Notes
    -----
    Each generation: the weight ``F ~ U(mutation)``; for every member ``i`` two others
    ``r0, r1`` (a shuffle of the population index, ``i`` left out); the trial
    ``x_best + F (x_r0 - x_r1)`` in the unit-scaled variable (with one variable the
    binomial crossover always takes the mutant); a trial outside ``[0, 1]`` is redrawn
    uniformly; a trial replaces its member when not worse; the best is moved to the
    front. This is ``scipy.optimize.differential_evolution(func, [bounds], init=init,
    seed=seed, maxiter=maxiter, tol=tol, polish=False, vectorized=True,
    updating="deferred")`` step by step, random draws included.

    References
    ----------
    .. [1] R. Storn, K. Price, "Differential evolution - a simple and efficient heuristic
       for global optimization over continuous spaces", J. Global Optim. 11, 341-359, 1997.
    """
    lo, hi = float(bounds[0]), float(bounds[1])
    mid = 0.5 * (lo + hi)
    span = abs(lo - hi)
    inv = 1.0 / span if span > 0 else 0.0
    pop = np.clip((np.asarray(init, dtype=float).reshape(-1) - mid) * inv + 0.5, 0.0, 1.0)
    size = pop.size
    if size < 5:
        raise ValueError(f"the population needs at least 5 members, got {size}")
    rng = _generator(int(seed))
    index = np.arange(size)
    width = min(6, size)
    members = np.arange(size)[:, None]

    def scaled(p: np.ndarray) -> np.ndarray:
        return mid + (p - 0.5) * span

    energies = np.array(func(scaled(pop)), dtype=float).reshape(-1)  # a copy: sorted in place
    calls = 1
    _promote(pop, energies)
    generations = 0
    for _ in range(maxiter):
        generations += 1
        if np.all(np.isinf(energies)):  # as SciPy: an all-infinite start is evaluated again
            energies = np.array(func(scaled(pop)), dtype=float).reshape(-1)
            calls += 1
            _promote(pop, energies)
        weight = rng.uniform(mutation[0], mutation[1])
        picks = np.empty((size, width), dtype=np.int64)
        for i in range(size):  # SciPy's _select_samples: one shuffle per member
            rng.shuffle(index)
            picks[i] = index[:width]
        # r0, r1: the first two of each member's six that are not the member itself
        first = np.argsort(picks == members, axis=1, kind="stable")[:, :2]
        pairs = np.take_along_axis(picks, first, axis=1)
        trial = pop[0] + weight * (pop[pairs[:, 0]] - pop[pairs[:, 1]])
        # SciPy's crossover fill points (all 0 for one variable) and crossover draws: with
        # one variable the mutant is always taken, but the draws move the stream
        rng.randint(1, size=size, dtype=np.int64)
        rng.uniform(size=(size, 1))
        outside = (trial > 1) | (trial < 0)
        if n_out := int(np.count_nonzero(outside)):
            trial[outside] = rng.uniform(size=n_out)
        trial_energies = np.array(func(scaled(trial)), dtype=float).reshape(-1)
        calls += 1
        better = trial_energies <= energies
        pop = np.where(better, trial, pop)
        energies = np.where(better, trial_energies, energies)
        _promote(pop, energies)
        if not np.any(np.isinf(energies)) and \
                np.std(energies) <= tol * np.abs(np.mean(energies)):
            break
    return Evolution(x=float(scaled(pop[:1])[0]), fun=float(energies[0]),
                     generations=generations, calls=calls)


def _promote(pop: np.ndarray, energies: np.ndarray) -> None:
    """Swap the lowest energy (first of equals) into position 0, in place."""
    best = int(np.argmin(energies))
    pop[[0, best]] = pop[[best, 0]]
    energies[[0, best]] = energies[[best, 0]]
