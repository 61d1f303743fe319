# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A real-coded genetic algorithm with an ask/tell interface, numpy only.

The pieces are separated as in pymoo: a *problem* is anything with ``lower``, ``upper``
(arrays (D,)) and ``evaluate(X) -> cost`` for a whole population ``X`` (N, D) (minimization);
the *operators* are pure array functions of an explicit :class:`numpy.random.Generator` in
:mod:`dcmotor_ros.core.operators` (re-exported here), none of which leaves the bounds;
:class:`GA` is the ask/tell state machine and :func:`minimize` the loop that drives it.

:func:`make_config` gives two profiles: ``matlab``, MATLAB ``ga`` as the seed paper ran it, and
``default``, differential evolution under a geometric gene metric followed by a bound probe and
a compass-search polish (each step of both: docs/tuning.md, GA profiles).  Costs that are not
finite become :data:`MAX_PENALTY` before any ranking.  After every generation the whole state
can be written to a JSON checkpoint; :meth:`GA.load` continues from it to exactly the result of
an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Any, Callable, Mapping

import numpy as np

from . import checkpoint
from .errors import CheckpointError
from .operators import (compass_points, de_best1bin, face_points, lhs_init,
                        from_unit, polynomial_mutation, rank_scaling, sbx, scattered_crossover,
                        stochastic_uniform, to_unit, tournament, uniform_init, uniform_mutation)

__all__ = ['PENALTY', 'MAX_PENALTY', 'PROFILES', 'STOP_REASONS', 'GAConfig', 'GAResult', 'GA',
           'make_config', 'top_k', 'minimize', 'uniform_init', 'lhs_init', 'rank_scaling',
           'stochastic_uniform', 'tournament', 'scattered_crossover', 'uniform_mutation', 'sbx',
           'polynomial_mutation', 'de_best1bin', 'compass_points', 'face_points', 'to_unit',
           'from_unit']

#: Cost given to individuals whose cost is NaN or infinite; finite, so it can be ranked.
PENALTY = 1e9
#: The largest cost the GA ranks (a graded penalty's ceiling; what a non-finite cost becomes).
MAX_PENALTY = 3 * PENALTY
PROFILES = ('matlab', 'default')
STOP_REASONS = ('max_generations', 'max_evaluations', 'stall', 'target_cost', 'time_limit',
                'converged', 'callback')


# ---------------------------------------------------------------------------------------------
# Configuration and result.

@dataclasses.dataclass(frozen=True)
class GAConfig:
    """
    Settings of a GA run; build one with :func:`make_config`.

    Attributes
    ----------
    profile : str
        ``'matlab'`` or ``'default'`` (see the module docstring).
    population : int
        Individuals per generation.
    max_generations : int
        Generations after the initial population (``default``: the evaluation budget is
        ``population * max_generations``, polish included).
    elite_count : int
        ``matlab``: best individuals carried over unchanged (not re-evaluated).
    crossover_fraction : float
        ``matlab``: fraction of the non-elite children made by crossover.
    mutation_rate : float or None
        ``matlab``: per-gene probability of the uniform mutation (0.01).
    differential_weight : tuple of float
        ``default``: the differential weight F of each generation, drawn uniformly in this
        range (dither).
    crossover_rate : float
        ``default``: probability CR that a trial gene comes from the mutant.
    polish_fraction : float
        ``default``: share of the budget kept for the compass-search polish.
    stall_generations : int
        Window of the stall test.
    tolerance : float
        Stall test: average relative change of the best cost over the window.
    target_cost : float or None
        Stop as soon as the best cost is <= this.
    time_limit : float or None
        Stop after this wall time, s (checked after each generation).
    max_evaluations : int or None
        Hard cap on cost evaluations.
    polish_xtol : float
        ``default``: a compass search has converged when every step is below this (in unit
        coordinates, where each range is 1); the polish stops when no probe start is left.
    bound_probe : bool
        ``default``: start the polish by evaluating :func:`face_points` of the best point.
    scale_ratio : float
        ``default``: the ratio r >= 1 of the geometric gene metric the variation, the start
        and the polish work in (:func:`to_unit`; 1 is linear).

    """

    profile: str
    population: int
    max_generations: int
    elite_count: int
    crossover_fraction: float
    mutation_rate: float | None
    differential_weight: tuple = (0.5, 1.0)
    crossover_rate: float = 0.7
    polish_fraction: float = 0.0
    stall_generations: int = 50
    tolerance: float = 1e-6
    target_cost: float | None = None
    time_limit: float | None = None
    max_evaluations: int | None = None
    polish_xtol: float = 1e-7
    bound_probe: bool = True
    scale_ratio: float = 1.0

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f'profile: must be one of {", ".join(PROFILES)}, '
                             f'got {self.profile!r}')
        for name, low in (('population', 4), ('max_generations', 1), ('stall_generations', 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f'{name}: must be an integer >= {low}, got {v!r}')
        if not 0 <= self.elite_count < self.population:
            raise ValueError(f'elite_count: must be in [0, population), got {self.elite_count}')
        for name in ('crossover_fraction', 'mutation_rate', 'crossover_rate', 'polish_fraction'):
            if getattr(self, name) is None and name == 'mutation_rate':
                continue
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f'{name}: must be in [0, 1], got {getattr(self, name)!r}')
        w = tuple(self.differential_weight)
        if len(w) != 2 or not 0 < w[0] <= w[1] <= 2:
            raise ValueError('differential_weight: must be (low, high) with 0 < low <= high <= '
                             f'2, got {self.differential_weight!r}')
        object.__setattr__(self, 'differential_weight', (float(w[0]), float(w[1])))
        if not 1.0 <= self.scale_ratio < math.inf:
            raise ValueError(f'scale_ratio: must be finite and >= 1, got {self.scale_ratio!r}')
        object.__setattr__(self, 'scale_ratio', float(self.scale_ratio))
        if self.tolerance < 0:
            raise ValueError('tolerance: must be >= 0')
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f'time_limit: must be > 0 s, got {self.time_limit!r}')
        if self.max_evaluations is not None and self.max_evaluations < self.population:
            raise ValueError(f'max_evaluations: must be >= population ({self.population}), '
                             f'got {self.max_evaluations!r}')

    @property
    def budget(self) -> int | None:
        """Return the evaluation cap (``default``: at most population x max_generations)."""
        if self.profile == 'matlab':
            return self.max_evaluations
        nominal = self.population * self.max_generations
        return nominal if self.max_evaluations is None else min(nominal, self.max_evaluations)

    @property
    def expected_evaluations(self) -> int:
        """Return the evaluations a run does at most (a progress bar's length)."""
        if self.budget is not None:
            return self.budget
        return self.population + self.max_generations * (self.population - self.elite_count)


def make_config(profile: str = 'default', **overrides: Any) -> GAConfig:
    """
    Return the settings of a profile, with some of them replaced.

    Parameters
    ----------
    profile : str
        ``'matlab'`` or ``'default'``.
    **overrides
        Fields of :class:`GAConfig`; ``None`` values are ignored.  For ``matlab`` the elite
        count follows the population (ceil(0.05 N)) unless given.

    Examples
    --------
    >>> make_config('matlab').elite_count
    3

    """
    if profile not in PROFILES:
        raise ValueError(f'profile: must be one of {", ".join(PROFILES)}, got {profile!r}')
    overrides = {k: v for k, v in overrides.items() if v is not None}
    population = overrides.get('population', 50)
    if profile == 'matlab':
        base = dict(population=population, max_generations=150,
                    elite_count=math.ceil(0.05 * population), crossover_fraction=0.8,
                    mutation_rate=0.01)
    else:
        base = dict(population=population, max_generations=150, elite_count=0,
                    crossover_fraction=0.0, mutation_rate=None, polish_fraction=0.2,
                    scale_ratio=1e4)
    base.update(overrides)
    return GAConfig(profile=profile, **base)


_STOP_TEXT = {
    'max_generations': 'reached the maximum number of generations (default profile: used '
                       'their budget of population x generations evaluations)',
    'max_evaluations': 'used the evaluation budget',
    'stall': 'the best cost changed by less than the tolerance over the stall generations',
    'target_cost': 'reached the target cost',
    'time_limit': 'reached the wall-time limit',
    'converged': 'the polish converged (every step below its tolerance)',
    'callback': 'stopped by the caller',
    'cancelled': 'cancelled: the result of the generations done',
}


@dataclasses.dataclass(frozen=True)
class GAResult:
    """
    Outcome of a GA run; unpacks as ``x, cost = result``.

    Attributes
    ----------
    x : ndarray, shape (D,)
        Best point evaluated.
    cost : float
        Its cost.
    generations : int
        GA generations run after the initial population.
    polish_steps : int
        Bound-probe and compass-search steps (``default`` profile).
    evaluations : int
        Cost evaluations.
    stop_reason : str
        One of :data:`STOP_REASONS`.
    history : tuple of dict
        Per generation (or probe / polish step): ``generation`` (counting both), ``phase``
        (``'init'``, ``'ga'``, ``'probe'``, ``'polish'``), ``evaluations`` (cumulative),
        ``best`` (best so far), ``mean`` (mean cost of the points of that step, penalized ones
        left out), ``time`` (s).
    elapsed : float
        Wall time, s.
    population, costs : ndarray
        Final population (N, D) and its costs (N,).

    """

    x: np.ndarray
    cost: float
    generations: int
    polish_steps: int
    evaluations: int
    stop_reason: str
    history: tuple
    elapsed: float
    population: np.ndarray
    costs: np.ndarray

    def __iter__(self):
        return iter((self.x, self.cost))

    @property
    def stop_message(self) -> str:
        """Say the stop reason in words."""
        return _STOP_TEXT[self.stop_reason]


def top_k(result: GAResult, k: int) -> np.ndarray:
    """
    Return the ``k`` best distinct points of a GA result, its best point first.

    The best point, then the final population in its order (best first), with points equal to
    one already taken (relative 1e-9, absolute 1e-12) left out.

    Returns
    -------
    ndarray, shape (<= k, D)

    """
    rows = [result.x] + list(result.population)
    out: list[np.ndarray] = []
    for x in rows:
        if not any(np.allclose(x, y, rtol=1e-9, atol=1e-12) for y in out):
            out.append(np.asarray(x, dtype=float))
        if len(out) == k:
            break
    return np.array(out)


# ---------------------------------------------------------------------------------------------
# The ask/tell state machine.

def _sanitize(cost: np.ndarray) -> np.ndarray:
    cost = np.asarray(cost, dtype=float).ravel()
    return np.where(np.isfinite(cost), np.minimum(cost, MAX_PENALTY), MAX_PENALTY)


class GA:
    """
    Ask/tell genetic algorithm on a box.

    Parameters
    ----------
    lower, upper : array_like, shape (D,)
        Bounds of the genes, ``lower < upper``.
    config : GAConfig
        Profile and stopping rules.
    rng : numpy.random.Generator
        The only source of randomness; required (there is no unseeded fallback).
    clock : callable
        Wall clock in seconds (for the time limit and the history).

    Examples
    --------
    >>> ga = GA([0.0], [1.0], make_config('default', max_generations=10, population=8),
    ...         np.random.default_rng(1))
    >>> while not ga.done:
    ...     X = ga.ask()
    ...     entry = ga.tell((X[:, 0] - 0.25) ** 2)
    >>> round(float(ga.result().x[0]), 2)
    0.25

    """

    def __init__(self, lower: Any, upper: Any, config: GAConfig, rng: np.random.Generator,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError('rng must be a numpy.random.Generator (e.g. '
                            'numpy.random.default_rng(seed)); there is no unseeded fallback')
        self.lower = np.asarray(lower, dtype=float).ravel()
        self.upper = np.asarray(upper, dtype=float).ravel()
        if self.lower.shape != self.upper.shape or not np.all(self.lower < self.upper) or \
                not np.all(np.isfinite(self.lower)) or not np.all(np.isfinite(self.upper)):
            raise ValueError('bounds: need finite lower < upper for every gene')
        self.config = config
        self.rng = rng
        self._clock = clock
        self._t0 = clock()
        self._elapsed0 = 0.0
        self.X = np.empty((0, self.lower.size))
        self.cost = np.empty(0)
        self.generation = 0
        self.polish_steps = 0
        self.evaluations = 0
        self.phase = 'init'
        self.stop_reason: str | None = None
        self.history: list[dict] = []
        self.best_x = np.full(self.lower.size, np.nan)
        self.best_cost = math.inf
        self._pending: np.ndarray | None = None
        self._elite: tuple[np.ndarray, np.ndarray] | None = None
        self._step = np.zeros(self.lower.size)
        self._directions = np.eye(self.lower.size)
        self._step0 = self._step
        self._polish_cost: float | None = None
        self._polish_x = np.zeros(self.lower.size)
        self._starts: list[tuple[np.ndarray, float]] = []
        self._labels = np.empty(0, dtype=int)

    # -- the loop ---------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """Return True once a stopping rule has fired."""
        return self.stop_reason is not None

    @property
    def elapsed(self) -> float:
        """Wall time of the run so far (across resumes), s."""
        return self._elapsed0 + self._clock() - self._t0

    def ask(self) -> np.ndarray:
        """
        Return the points to evaluate next, shape (M, D); all inside the bounds.

        Raises
        ------
        RuntimeError
            When the run is over or the previous points were not told yet.

        """
        if self.done:
            raise RuntimeError(f'the GA has stopped ({self.stop_reason})')
        if self._pending is not None:
            raise RuntimeError('tell() the costs of the previous ask() first')
        cfg, rng = self.config, self.rng
        if self.phase == 'init' and cfg.profile == 'matlab':
            X = uniform_init(cfg.population, self.lower, self.upper, rng)
        elif self.phase == 'init':
            X = self._from_unit(lhs_init(cfg.population, *self._unit_box, rng))
        elif self.phase == 'ga' and cfg.profile == 'matlab':
            X = self._matlab_children()
        elif self.phase == 'ga':
            X = self._default_children()
        elif self.phase == 'probe':
            X = face_points(self.best_x, self.lower, self.upper,
                            None if self.lower.size <= 6 else 2)
        else:
            u = self._to_unit(self._polish_x)
            U = compass_points(u, self._step, *self._unit_box, self._directions)
            self._labels = self._direction_of(u, U)
            X = self._from_unit(U, u, self._polish_x)
        remaining = cfg.budget - self.evaluations if cfg.budget is not None else X.shape[0]
        self._pending = X[:max(remaining, 0)]
        return self._pending.copy()

    def tell(self, cost: Any) -> dict:
        """
        Take the costs of the points of the last :meth:`ask`; return the history entry.

        Non-finite costs become :data:`PENALTY`.  Then the stopping rules are checked.
        """
        if self._pending is None:
            raise RuntimeError('ask() first')
        X = self._pending
        cost = _sanitize(cost)
        if cost.shape != (X.shape[0],):
            raise ValueError(f'expected {X.shape[0]} costs, got {cost.size}')
        self._pending = None
        self.evaluations += X.shape[0]
        if X.shape[0]:
            i = int(np.argmin(cost))
            if cost[i] < self.best_cost:
                self.best_cost, self.best_x = float(cost[i]), X[i].copy()
        phase = self.phase
        if phase == 'init':
            self.X, self.cost = X, cost
        elif phase == 'ga':
            self._survive(X, cost)
            self.generation += 1
        elif phase == 'probe':
            self.polish_steps += 1
            self.phase = 'polish'
            self._polish_x, self._polish_cost = self.best_x.copy(), self.best_cost
            self._starts = [(X[i].copy(), float(cost[i])) for i in np.argsort(cost, kind='stable')
                            if cost[i] < PENALTY and not np.array_equal(X[i], self.best_x)]
            self._starts = self._starts[:self.lower.size]
        else:
            self._polish_update(X, cost)
            self.polish_steps += 1
        ok = cost[cost < PENALTY]
        entry = {'generation': self.generation + self.polish_steps, 'phase': phase,
                 'evaluations': self.evaluations, 'best': self.best_cost,
                 'mean': float(ok.mean()) if ok.size else PENALTY,
                 'time': round(self.elapsed, 6)}
        self.history.append(entry)
        if phase == 'init':
            self.phase = 'ga'
        self._check_stop()
        return entry

    def stop(self, reason: str = 'callback') -> None:
        """Stop the run from outside (e.g. a cancelled ROS goal)."""
        self.stop_reason = reason

    def result(self) -> GAResult:
        """Return the best point so far and how the run went (also before the run ends)."""
        order = np.argsort(self.cost, kind='stable')
        return GAResult(x=self.best_x.copy(), cost=self.best_cost, generations=self.generation,
                        polish_steps=self.polish_steps, evaluations=self.evaluations,
                        stop_reason=self.stop_reason or '', history=tuple(self.history),
                        elapsed=self.elapsed, population=self.X[order].copy(),
                        costs=self.cost[order].copy())

    # -- breeding ---------------------------------------------------------------------------

    def _matlab_children(self) -> np.ndarray:
        cfg, rng, X, cost = self.config, self.rng, self.X, self.cost
        n_elite = cfg.elite_count
        n_xover = int(round(cfg.crossover_fraction * (cfg.population - n_elite)))
        n_mut = cfg.population - n_elite - n_xover
        n_par = 2 * n_xover + n_mut
        parents = stochastic_uniform(rank_scaling(cost, n_par), n_par, rng)
        parents = rng.permutation(parents)
        kids_x = scattered_crossover(X[parents[0:2 * n_xover:2]], X[parents[1:2 * n_xover:2]],
                                     rng)
        kids_m = uniform_mutation(X[parents[2 * n_xover:]], self.lower, self.upper,
                                  cfg.mutation_rate, rng)
        elite = np.argsort(cost, kind='stable')[:n_elite]
        self._elite = (X[elite], cost[elite])
        return np.vstack([kids_x, kids_m])

    @property
    def _unit_box(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(self.lower.size), np.ones(self.lower.size)

    def _to_unit(self, X: np.ndarray) -> np.ndarray:
        return to_unit(X, self.lower, self.upper, self.config.scale_ratio)

    def _from_unit(self, U: np.ndarray, U0: np.ndarray | None = None,
                   X0: np.ndarray | None = None) -> np.ndarray:
        # Genes left where they were (U == U0) keep their exact value X0.
        X = from_unit(U, self.lower, self.upper, self.config.scale_ratio)
        return X if U0 is None else np.where(U == U0, X0, X)

    def _default_children(self) -> np.ndarray:
        cfg, rng = self.config, self.rng
        weight = rng.uniform(*cfg.differential_weight)
        U = self._to_unit(self.X)
        return self._from_unit(de_best1bin(U, int(np.argmin(self.cost)), weight,
                                           cfg.crossover_rate, *self._unit_box, rng),
                               U, self.X)

    def _survive(self, X: np.ndarray, cost: np.ndarray) -> None:
        if self.config.profile == 'matlab':
            ex, ec = self._elite
            self.X, self.cost = np.vstack([ex, X]), np.concatenate([ec, cost])
            return
        # One-to-one: trial i replaces member i when it is no worse.
        m = X.shape[0]
        better = np.flatnonzero(cost <= self.cost[:m])
        self.X, self.cost = self.X.copy(), self.cost.copy()
        self.X[better], self.cost[better] = X[better], cost[better]

    def _start_polish(self) -> None:
        # Search the axes (to reach bounds exactly) and the principal axes of the better half
        # of the population (to follow a ridge that runs across the axes); directions and
        # steps are in unit coordinates.
        d = self.lower.size
        top = self.X[np.argsort(self.cost, kind='stable')[:max(2, self.X.shape[0] // 2)]]
        z = self._to_unit(top)
        spread, axes = np.linalg.eigh(np.cov(z, rowvar=False).reshape(d, d))
        self._directions = np.vstack([np.eye(d), axes.T])
        self._step = np.clip(np.concatenate([z.std(axis=0), np.sqrt(np.abs(spread))]),
                             1e-3, 0.1)
        self._step0 = self._step.copy()
        self._polish_x, self._polish_cost = self.best_x.copy(), self.best_cost
        self.phase = 'probe' if self.config.bound_probe else 'polish'

    def _direction_of(self, u: np.ndarray, U: np.ndarray) -> np.ndarray:
        # The direction k of each compass point: the first whose +- step projects onto it.
        labels = np.full(U.shape[0], -1)
        for k, d in enumerate(self._directions):
            for sign in (1.0, -1.0):
                p = np.clip(u + sign * self._step[k] * d, 0.0, 1.0)
                labels[(labels < 0) & np.all(U == p, axis=1)] = k
        return labels

    def _polish_update(self, X: np.ndarray, cost: np.ndarray) -> None:
        # The step of a direction halves when neither of its points gains on the centre; the
        # centre moves to the best point if it gains, and the step of its direction doubles.
        labels = self._labels[:X.shape[0]]
        gained = np.zeros(self._step.size, dtype=bool)
        gained[labels[cost < self._polish_cost]] = True
        self._step = np.where(gained, self._step, 0.5 * self._step)
        if X.shape[0] and np.min(cost) < self._polish_cost:
            i = int(np.argmin(cost))
            self._step[labels[i]] = min(2.0 * self._step[labels[i]], 0.5)
            self._polish_x, self._polish_cost = X[i].copy(), float(cost[i])

    def _next_start(self) -> bool:
        # A converged compass search starts again from the best probe point not yet used,
        # with steps of at least 0.1: another basin beside a bound may be deeper.
        if not self._starts:
            return False
        self._polish_x, self._polish_cost = self._starts.pop(0)
        self._step = np.maximum(self._step0, 0.1)
        return True

    # -- stopping ---------------------------------------------------------------------------

    def _stalled(self) -> bool:
        cfg = self.config
        best = [h['best'] for h in self.history if h['phase'] in ('init', 'ga')]
        if len(best) <= cfg.stall_generations:
            return False
        old, new = best[-1 - cfg.stall_generations], best[-1]
        change = abs(old - new) / (cfg.stall_generations * max(1.0, abs(new)))
        return change <= cfg.tolerance

    def _check_stop(self) -> None:
        cfg = self.config
        budget = cfg.budget
        if self.stop_reason is not None:
            return
        if cfg.target_cost is not None and self.best_cost <= cfg.target_cost:
            self.stop_reason = 'target_cost'
        elif cfg.time_limit is not None and self.elapsed >= cfg.time_limit:
            self.stop_reason = 'time_limit'
        elif budget is not None and self.evaluations >= budget:
            self.stop_reason = 'max_evaluations' if cfg.max_evaluations is not None and \
                budget == cfg.max_evaluations else 'max_generations'
        elif self.phase in ('probe', 'polish'):
            if np.all(self._step <= cfg.polish_xtol) and not self._next_start():
                self.stop_reason = 'converged'
        elif cfg.profile == 'matlab':
            if self.generation >= cfg.max_generations:
                self.stop_reason = 'max_generations'
            elif self._stalled():
                self.stop_reason = 'stall'
        else:
            polish_start = budget - cfg.polish_fraction * budget
            if self.evaluations + cfg.population > polish_start or self._stalled():
                if cfg.polish_fraction > 0:
                    self._start_polish()
                else:
                    self.stop_reason = 'stall' if self._stalled() else 'max_generations'

    # -- checkpoints ------------------------------------------------------------------------

    def state(self) -> dict:
        """Return the whole state as JSON-compatible values (floats round-trip exactly)."""
        return {
            'config': dataclasses.asdict(self.config),
            'lower': self.lower.tolist(), 'upper': self.upper.tolist(),
            'rng': self.rng.bit_generator.state,
            'X': self.X.tolist(), 'cost': self.cost.tolist(),
            'generation': self.generation, 'polish_steps': self.polish_steps,
            'evaluations': self.evaluations, 'phase': self.phase,
            'stop_reason': self.stop_reason, 'history': self.history,
            'best_x': self.best_x.tolist(), 'best_cost': self.best_cost,
            'step': self._step.tolist(), 'directions': self._directions.tolist(),
            'polish_cost': self._polish_cost, 'polish_x': self._polish_x.tolist(),
            'step0': self._step0.tolist(),
            'starts': [[x.tolist(), c] for x, c in self._starts],
            'elapsed': self.elapsed,
        }

    def save(self, path: str | os.PathLike, meta: Mapping[str, Any] | None = None) -> None:
        """
        Write a checkpoint atomically (between ask and tell is not allowed).

        Parameters
        ----------
        path : path-like
            The JSON file; replaced as a whole, so a crash leaves the previous checkpoint.
        meta : mapping, optional
            Caller data stored alongside (e.g. the objective and scenario of the run), returned
            by :meth:`load` so the caller can check it continues the same run.

        """
        if self._pending is not None:
            raise RuntimeError('cannot checkpoint between ask() and tell()')
        checkpoint.write(path, {'state': self.state(), 'meta': dict(meta or {})})

    @classmethod
    def load(cls, path: str | os.PathLike, lower: Any = None, upper: Any = None,
             clock: Callable[[], float] = time.monotonic) -> tuple['GA', dict]:
        """
        Continue a run from a checkpoint written by :meth:`save`.

        Parameters
        ----------
        path : path-like
            The checkpoint.
        lower, upper : array_like, optional
            When given, the bounds the checkpoint must have.
        clock : callable
            Wall clock, s.

        Returns
        -------
        ga, meta : GA, dict
            The GA in the state of the checkpoint (RNG included) and the caller's meta data.

        Raises
        ------
        CheckpointError
            When the file is missing, truncated, modified, of another format, or for other
            bounds.

        """
        path = os.fspath(path)
        payload = checkpoint.read(path)
        try:
            s = payload['state']
            cfg = GAConfig(**s['config'])
            rng = np.random.Generator(getattr(np.random, s['rng']['bit_generator'])(0))
            rng.bit_generator.state = s['rng']
            ga = cls(s['lower'], s['upper'], cfg, rng, clock)
            ga.X = np.asarray(s['X'], dtype=float).reshape(-1, ga.lower.size)
            ga.cost = np.asarray(s['cost'], dtype=float)
            ga.generation, ga.polish_steps = int(s['generation']), int(s['polish_steps'])
            ga.evaluations, ga.phase = int(s['evaluations']), s['phase']
            ga.stop_reason, ga.history = s['stop_reason'], list(s['history'])
            ga.best_x = np.asarray(s['best_x'], dtype=float)
            ga.best_cost = float(s['best_cost'])
            ga._step = np.asarray(s['step'], dtype=float)
            ga._directions = np.asarray(s['directions'], dtype=float).reshape(-1, ga.lower.size)
            ga._polish_cost = None if s['polish_cost'] is None else float(s['polish_cost'])
            ga._polish_x = np.asarray(s['polish_x'], dtype=float)
            ga._step0 = np.asarray(s['step0'], dtype=float)
            ga._starts = [(np.asarray(x, dtype=float), float(c)) for x, c in s['starts']]
            ga._elapsed0 = float(s['elapsed'])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(f'{path}: the checkpoint is incomplete or invalid ({exc})') \
                from None
        if lower is not None and not np.array_equal(ga.lower, np.asarray(lower, float)) or \
                upper is not None and not np.array_equal(ga.upper, np.asarray(upper, float)):
            raise CheckpointError(f'{path}: the checkpoint was made with other gene bounds '
                                  f'({ga.lower.tolist()} .. {ga.upper.tolist()})')
        return ga, dict(payload.get('meta', {}))


def minimize(problem: Any, config: GAConfig, rng: np.random.Generator | None = None, *,
             callback: Callable[[GA, dict], bool | None] | None = None,
             checkpoint: str | os.PathLike | None = None,
             resume: str | os.PathLike | None = None,
             meta: Mapping[str, Any] | None = None, ga: GA | None = None) -> GAResult:
    """
    Minimize ``problem.evaluate`` over its box with the GA.

    Parameters
    ----------
    problem : object
        With ``lower``, ``upper`` (D,) and ``evaluate(X) -> cost`` (N, D) -> (N,).
    config : GAConfig
        Profile and stopping rules (ignored when resuming: the checkpoint's are used).
    rng : numpy.random.Generator
        Required unless resuming.
    callback : callable, optional
        ``callback(ga, entry)`` after every generation; returning True stops the run.
    checkpoint : path-like, optional
        Written after every generation, before the callback (so a run stopped by the
        callback or interrupted resumes from where it was).
    resume : path-like, optional
        A checkpoint to continue from.
    meta : mapping, optional
        Stored in the checkpoint (see :meth:`GA.save`).
    ga : GA, optional
        Continue this GA (e.g. one from :meth:`GA.load`) instead of starting one.

    Returns
    -------
    GAResult

    Examples
    --------
    >>> class Sphere:
    ...     lower, upper = np.zeros(2), np.ones(2)
    ...     def evaluate(self, X):
    ...         return ((X - 0.3) ** 2).sum(axis=1)
    >>> res = minimize(Sphere(), make_config('default', max_generations=40, population=10),
    ...                np.random.default_rng(0))
    >>> bool(res.cost < 1e-6)
    True

    """
    if ga is not None:
        pass
    elif resume is not None:
        ga, _ = GA.load(resume, problem.lower, problem.upper)
    else:
        if rng is None:
            raise TypeError('minimize needs an explicit rng (numpy.random.default_rng(seed))')
        ga = GA(problem.lower, problem.upper, config, rng)
    while not ga.done:
        X = ga.ask()
        entry = ga.tell(problem.evaluate(X))
        if checkpoint is not None:
            ga.save(checkpoint, meta)
        if callback is not None and callback(ga, entry):
            ga.stop('callback')
    return ga.result()
