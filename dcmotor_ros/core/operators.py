# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The GA's operators: pure functions of arrays and an explicit :class:`numpy.random.Generator`.

Populations are arrays (N, D), bounds arrays (D,).  No operator ever returns a point outside
the bounds (the tests check every one); none touches a global random state.

* initialization: :func:`uniform_init`, :func:`lhs_init` (Latin hypercube);
* selection: :func:`rank_scaling` + :func:`stochastic_uniform` (MATLAB ``ga``'s defaults),
  :func:`tournament`;
* crossover: :func:`scattered_crossover` (MATLAB), :func:`sbx` (simulated binary, Deb & Agrawal);
* mutation: :func:`uniform_mutation` (MATLAB's "Uniform"), :func:`polynomial_mutation` (Deb);
* differential variation: :func:`de_best1bin` (differential evolution's best/1/bin);
* local points of the polish: :func:`compass_points`, :func:`face_points` (the bound probe);
* the geometric gene metric: :func:`to_unit`, :func:`from_unit`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['uniform_init', 'lhs_init', 'rank_scaling', 'stochastic_uniform', 'tournament',
           'scattered_crossover', 'uniform_mutation', 'sbx', 'polynomial_mutation',
           'de_best1bin', 'compass_points', 'face_points', 'to_unit', 'from_unit']


def uniform_init(n: int, lower: np.ndarray, upper: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """Return ``n`` points drawn uniformly in the box, shape (n, D) (MATLAB gacreationuniform)."""
    return lower + rng.random((n, lower.size)) * (upper - lower)


def lhs_init(n: int, lower: np.ndarray, upper: np.ndarray,
             rng: np.random.Generator) -> np.ndarray:
    """Return ``n`` Latin-hypercube points: each gene's range cut in n strata, one point each."""
    strata = rng.permuted(np.tile(np.arange(n), (lower.size, 1)), axis=1).T
    return lower + (strata + rng.random((n, lower.size))) / n * (upper - lower)


def rank_scaling(cost: np.ndarray, n_parents: int) -> np.ndarray:
    """
    Return MATLAB ``fitscalingrank``: expectation proportional to 1 / sqrt(rank), sum n_parents.

    Examples
    --------
    >>> rank_scaling(np.array([3.0, 1.0, 2.0]), 3).round(3)
    array([0.758, 1.313, 0.929])

    """
    order = np.argsort(cost, kind='stable')
    expectation = np.empty(cost.size)
    expectation[order] = 1.0 / np.sqrt(np.arange(1, cost.size + 1))
    return n_parents * expectation / expectation.sum()


def stochastic_uniform(expectation: np.ndarray, n_parents: int,
                       rng: np.random.Generator) -> np.ndarray:
    """
    Return MATLAB ``selectionstochunif``: indices of ``n_parents`` parents.

    A line with one section per individual, of length proportional to its expectation, is
    walked in equal steps from a uniform random start within the first step.
    """
    wheel = np.cumsum(expectation) / np.sum(expectation)
    positions = (rng.random() + np.arange(n_parents)) / n_parents
    return np.minimum(np.searchsorted(wheel, positions, side='right'), expectation.size - 1)


def tournament(cost: np.ndarray, n: int, rng: np.random.Generator, size: int = 2) -> np.ndarray:
    """Return the indices of ``n`` winners of tournaments of ``size`` drawn with replacement."""
    entrants = rng.integers(0, cost.size, (n, size))
    return entrants[np.arange(n), np.argmin(cost[entrants], axis=1)]


def scattered_crossover(p1: np.ndarray, p2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Return MATLAB ``crossoverscattered``: each gene of a child from one parent or the other."""
    return np.where(rng.random(p1.shape) > 0.5, p2, p1)


def uniform_mutation(X: np.ndarray, lower: np.ndarray, upper: np.ndarray, rate: float,
                     rng: np.random.Generator) -> np.ndarray:
    """Return MATLAB ``mutationuniform``: each gene redrawn in its range with probability rate."""
    mask = rng.random(X.shape) < rate
    fresh = lower + rng.random(X.shape) * (upper - lower)
    return np.where(mask, fresh, X)


def _sbx_beta_q(u: np.ndarray, beta: np.ndarray, eta: float) -> np.ndarray:
    alpha = 2.0 - beta ** -(eta + 1.0)
    with np.errstate(divide='ignore', invalid='ignore'):
        low = (u * alpha) ** (1.0 / (eta + 1.0))
        high = (1.0 / (2.0 - u * alpha)) ** (1.0 / (eta + 1.0))
    return np.where(u <= 1.0 / alpha, low, high)


def sbx(p1: np.ndarray, p2: np.ndarray, lower: np.ndarray, upper: np.ndarray, eta: float,
        rng: np.random.Generator, prob: float = 0.9,
        gene_prob: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """
    Bounded simulated binary crossover (Deb and Agrawal; DEAP ``cxSimulatedBinaryBounded``).

    Parameters
    ----------
    p1, p2 : ndarray, shape (M, D)
        Paired parents.
    lower, upper : ndarray, shape (D,)
        Bounds; the spread distribution is truncated to them.
    eta : float
        Distribution index: large values give children close to their parents.
    rng : numpy.random.Generator
        Source of randomness.
    prob : float
        Probability that a pair is crossed at all.
    gene_prob : float
        Probability that a gene of a crossed pair is recombined.

    Returns
    -------
    c1, c2 : ndarray, shape (M, D)
        Children, within the bounds.

    """
    shape = p1.shape
    do = (rng.random((shape[0], 1)) < prob) & (rng.random(shape) < gene_prob) & \
        (np.abs(p1 - p2) > 1e-14)
    x1, x2 = np.minimum(p1, p2), np.maximum(p1, p2)
    span = np.where(do, x2 - x1, 1.0)
    u = rng.random(shape)
    bq1 = _sbx_beta_q(u, 1.0 + 2.0 * (x1 - lower) / span, eta)
    bq2 = _sbx_beta_q(u, 1.0 + 2.0 * (upper - x2) / span, eta)
    c1 = np.clip(0.5 * (x1 + x2 - bq1 * (x2 - x1)), lower, upper)
    c2 = np.clip(0.5 * (x1 + x2 + bq2 * (x2 - x1)), lower, upper)
    swap = rng.random(shape) < 0.5
    c1, c2 = np.where(swap, c2, c1), np.where(swap, c1, c2)
    return np.where(do, c1, p1), np.where(do, c2, p2)


def polynomial_mutation(X: np.ndarray, lower: np.ndarray, upper: np.ndarray, eta: float,
                        rate: float, rng: np.random.Generator) -> np.ndarray:
    """
    Bounded polynomial mutation (Deb; DEAP ``mutPolynomialBounded``), each gene with ``rate``.

    Returns
    -------
    ndarray, shape (N, D)
        Mutated copy of ``X``, within the bounds.

    """
    span = upper - lower
    d1 = (X - lower) / span
    d2 = (upper - X) / span
    u = rng.random(X.shape)
    power = 1.0 / (eta + 1.0)
    lo_val = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - d1) ** (eta + 1.0)
    hi_val = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * (1.0 - d2) ** (eta + 1.0)
    delta = np.where(u < 0.5, lo_val ** power - 1.0, 1.0 - hi_val ** power)
    mask = rng.random(X.shape) < rate
    return np.where(mask, np.clip(X + delta * span, lower, upper), X)


def compass_points(x: np.ndarray, step: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                   directions: np.ndarray | None = None) -> np.ndarray:
    """
    Return the points ``x +- step_k d_k`` projected onto the box, without repeats or ``x``.

    Parameters
    ----------
    x : ndarray, shape (D,)
        The centre.
    step : ndarray, shape (K,)
        Step along each direction.
    lower, upper : ndarray, shape (D,)
        Bounds.
    directions : ndarray, shape (K, D), optional
        The directions ``d_k`` (default: the K = D axes).

    Returns
    -------
    ndarray, shape (M, D), M <= 2 K

    """
    d = np.eye(x.size) if directions is None else np.asarray(directions, dtype=float)
    moves = np.asarray(step, dtype=float)[:, None] * d
    pts = np.clip(x + np.concatenate([moves, -moves])[np.argsort(
        np.tile(np.arange(len(d)), 2), kind='stable')], lower, upper)
    pts = pts[np.any(pts != x, axis=1)]
    _, first = np.unique(pts, axis=0, return_index=True)
    return pts[np.sort(first)]


def de_best1bin(X: np.ndarray, best: int, weight: float, crossover: float,
                lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """
    Return differential evolution's "best/1/bin" trial points, one per member of ``X``.

    Trial i takes each gene with probability ``crossover`` (and one gene always) from the
    mutant ``X[best] + weight (X[r1] - X[r2])``, r1, r2 and i distinct, and the others from
    ``X[i]`` (Storn and Price; scipy's default strategy).  A gene the mutant puts outside the
    bounds is redrawn uniformly within them, as scipy does.

    Parameters
    ----------
    X : ndarray, shape (N, D), N >= 3
        The population.
    best : int
        Row of the best member.
    weight : float
        Differential weight F.
    crossover : float
        Crossover probability CR.
    lower, upper : ndarray, shape (D,)
        Bounds.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray, shape (N, D)

    """
    n, d = X.shape
    r = np.argsort(rng.random((n, n - 1)), axis=1)[:, :2]
    r = r + (r >= np.arange(n)[:, None])  # skip the member itself
    mutant = X[best] + weight * (X[r[:, 0]] - X[r[:, 1]])
    take = rng.random((n, d)) < crossover
    take[np.arange(n), rng.integers(0, d, n)] = True
    trial = np.where(take, mutant, X)
    fresh = lower + rng.random((n, d)) * (upper - lower)
    return np.where((trial < lower) | (trial > upper), fresh, trial)


def face_points(x: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                max_changed: int | None = None) -> np.ndarray:
    """
    Return the points with each gene at its lower bound, its value in ``x`` or its upper bound.

    All 3^D - 1 combinations other than ``x`` (only those changing at most ``max_changed``
    genes when given), without repeats: a cheap jump onto the faces and corners of the box,
    where the optima of gain tuning often lie (kp at its maximum, ki at 0).

    Returns
    -------
    ndarray, shape (M, D)

    """
    d = x.size
    choice = np.array(np.meshgrid(*[np.arange(3)] * d, indexing='ij')).reshape(d, -1).T
    if max_changed is not None:
        choice = choice[np.count_nonzero(choice, axis=1) <= max_changed]
    table = np.stack([x, lower, upper])
    pts = table[choice, np.arange(d)]
    pts = pts[np.any(pts != x, axis=1)]
    _, first = np.unique(pts, axis=0, return_index=True)
    return pts[np.sort(first)]


def to_unit(X: np.ndarray, lower: np.ndarray, upper: np.ndarray, ratio: float) -> np.ndarray:
    """
    Return the unit coordinates ``u`` in [0, 1] of points of the box, under a geometric metric.

    ``u = log(1 + (ratio - 1) f) / log(ratio)`` of the fraction ``f = (x - lower) / (upper -
    lower)``: the inverse of :func:`from_unit`.  With ``ratio`` 1 the metric is linear (``u =
    f``); with ``ratio`` 1e4 the top decade of each range takes a quarter of ``u``, and so
    does each of the three below it.

    Parameters
    ----------
    X : ndarray, shape (..., D)
        Points in the box.
    lower, upper : ndarray, shape (D,)
        Bounds.
    ratio : float
        >= 1.

    Returns
    -------
    ndarray, shape (..., D)

    """
    f = np.clip((np.asarray(X, dtype=float) - lower) / (upper - lower), 0.0, 1.0)
    if ratio == 1.0:
        return f
    return np.clip(np.log1p((ratio - 1.0) * f) / math.log(ratio), 0.0, 1.0)


def from_unit(U: np.ndarray, lower: np.ndarray, upper: np.ndarray, ratio: float) -> np.ndarray:
    """
    Return the points of the box at unit coordinates ``U`` (the inverse of :func:`to_unit`).

    ``x = lower + (upper - lower) (ratio^u - 1) / (ratio - 1)``; ``u`` = 0 and 1 give the bounds
    exactly, and no point is outside them.

    Returns
    -------
    ndarray, shape (..., D)

    """
    U = np.asarray(U, dtype=float)
    f = U if ratio == 1.0 else np.expm1(U * math.log(ratio)) / (ratio - 1.0)
    X = np.clip(lower + (upper - lower) * f, lower, upper)
    return np.where(U >= 1.0, upper, np.where(U <= 0.0, lower, X))
