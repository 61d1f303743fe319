# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
What the GA minimizes: named and composite objectives, their weights, constraints, penalties.

An :class:`Objective` turns recorded responses into one finite cost per individual: a weighted
sum of metrics (``'itae'``, ``'itae+10*overshoot'``), offset by :data:`CONSTRAINT_OFFSET` and
graded by the violation when a constraint is violated, :data:`PENALTY` when a metric is not
finite or the response diverged or oscillates without decaying; so every feasible individual
ranks before every infeasible one, and NaN never reaches the ranking.  ``y`` is the
tacho-measured velocity (what a live rig observes).  Over several plant variants the costs are
aggregated by their worst case or their mean.  The objective needs only arrays, so the
``ga_tuner`` scores live recordings with it; :mod:`dcmotor_ros.core.problem` binds it to the
model.  The formulas: docs/tuning.md (Objectives).
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, Sequence

import numpy as np

from . import ga, metrics

__all__ = ['PENALTY', 'CONSTRAINT_OFFSET', 'aborted_penalty', 'AGGREGATES', 'OSCILLATION_BAND',
           'NOISE_BAND', 'Term', 'Constraint', 'Objective']

#: Cost of an individual whose objective is not finite (NaN/inf metric) or whose response is
#: unstable; finite, so it ranks last but never poisons the ranking (the GA's own PENALTY).
PENALTY = ga.PENALTY

#: Cost offset of an individual that violates a constraint (plus its scaled violation).
CONSTRAINT_OFFSET = 1e6
AGGREGATES = ('worst', 'mean')
#: Smallest peak-to-peak swing of a sustained oscillation, relative to the final setpoint.
OSCILLATION_BAND = 0.02
#: Smallest peak-to-peak swing of a sustained oscillation, in standard deviations of the
#: measurement noise: the range of the noise alone practically never reaches it.  The range
#: of n white Gaussian samples averages 5.64 sigma at n = 250 (the last quarter of a 1 s
#: horizon at 1 kHz) and exceeds 8.44 sigma with probability 1e-3 at n = 1000 (a 4 s
#: horizon), 9 sigma with 6e-6 at n = 250.  The margin over white noise is for the closed
#: loop and the ADC, which colour and step the measured noise: on the laggy rig's model
#: (0.2 rad/s, 10-bit ADC, 250 samples, 300 seeds, the paper's gains and the rig's optimum)
#: the swing averages 6.9 sigma and 8 sigma flags up to 5 % of the responses, 9 sigma none.
NOISE_BAND = 9.0


def aborted_penalty(breach_tick: int, samples: int, value: float, limit: float) -> float:
    """
    Return the cost of a step aborted at a safety limit: worse the earlier and the farther.

    ``PENALTY * (1 + (1 - breach_tick / samples) + min(|value| / limit - 1, 1))``: between
    :data:`PENALTY` (a breach on the last tick, just beyond the limit) and ``3 * PENALTY``, so
    the GA ranks every aborted step behind every valid one and, among them, learns towards the
    gains that stay within the envelope longer and by less.

    Examples
    --------
    >>> aborted_penalty(500, 1000, 110.0, 100.0) / PENALTY
    1.6
    >>> aborted_penalty(10, 1000, 110.0, 100.0) > aborted_penalty(500, 1000, 110.0, 100.0)
    True

    """
    early = 1.0 - min(max(breach_tick, 0), samples) / max(samples, 1)
    far = min(max(abs(value) / limit - 1.0, 0.0), 1.0) if limit > 0 else 1.0
    return float(PENALTY * (1.0 + early + far))


_NUMBER = r'[0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?'
_TERM = re.compile(rf'^\s*(?:({_NUMBER})\s*\*\s*)?([a-z_]+)\s*(?:\*\s*({_NUMBER}))?\s*$')
_CONSTRAINT = re.compile(rf'^\s*([a-z_]+)\s*<=?\s*(-?{_NUMBER})\s*$')


def _check_metric(name: str) -> str:
    if name not in metrics.metric_names():
        raise ValueError(f'unknown metric {name!r}; known: {", ".join(metrics.metric_names())}')
    return name


@dataclasses.dataclass(frozen=True)
class Term:
    """One weighted metric of a composite objective: ``weight * metric``."""

    weight: float
    metric: str


@dataclasses.dataclass(frozen=True)
class Constraint:
    """An upper limit on a metric, ``metric <= limit``, enforced as a penalty."""

    metric: str
    limit: float

    @classmethod
    def parse(cls, text: str) -> 'Constraint':
        """
        Parse ``'overshoot<=5'`` (or ``'overshoot<5'``).

        Raises
        ------
        ValueError
            For text of another form or an unknown metric.

        """
        m = _CONSTRAINT.match(text.lower())
        if not m:
            raise ValueError(f'constraint {text!r}: expected METRIC<=LIMIT, e.g. overshoot<=5')
        return cls(_check_metric(m.group(1)), float(m.group(2)))

    def __str__(self) -> str:
        return f'{self.metric}<={self.limit:g}'


@dataclasses.dataclass(frozen=True)
class Objective:
    """
    A weighted sum of named metrics with penalty constraints, aggregated over plant variants.

    Attributes
    ----------
    terms : tuple of Term
        ``cost = sum(weight * metric)``; metric names are those of
        :func:`dcmotor_ros.core.metrics.metric_names`.
    constraints : tuple of Constraint
        ``metric <= limit``; a violation adds ``CONSTRAINT_OFFSET * (1 + sum of violations /
        max(|limit|, 1))``.
    aggregate : str
        Over the plant variants of one individual: ``'worst'`` (maximum) or ``'mean'``.
    divergence_limit : float
        A response with ``|y| > divergence_limit * |final setpoint|`` anywhere, a non-finite
        sample, or a sustained oscillation (:meth:`unstable`) costs :data:`PENALTY`.
    noise_std : float
        Standard deviation of the white measurement noise of the scored velocity, rad/s (0:
        noiseless).  A sustained oscillation must swing more than :data:`NOISE_BAND` times it
        (and more than :data:`OSCILLATION_BAND` of the setpoint), so that the noise of a
        stable response is not taken for a limit cycle.

    Examples
    --------
    >>> obj = Objective.parse('itae+10*overshoot', constraints=['overshoot<=5'])
    >>> str(obj)
    'itae+10*overshoot s.t. overshoot<=5'

    """

    terms: tuple
    constraints: tuple = ()
    aggregate: str = 'worst'
    divergence_limit: float = 5.0
    noise_std: float = 0.0

    def __post_init__(self) -> None:
        if not self.terms:
            raise ValueError('an objective needs at least one metric')
        for term in self.terms:
            _check_metric(term.metric)
            if not (math.isfinite(term.weight) and term.weight > 0):
                raise ValueError(f'weight of {term.metric}: must be a finite number > 0, '
                                 f'got {term.weight!r}')
        if self.aggregate not in AGGREGATES:
            raise ValueError(f'aggregate: must be one of {", ".join(AGGREGATES)}, '
                             f'got {self.aggregate!r}')
        if not self.divergence_limit > 0:
            raise ValueError('divergence_limit: must be > 0')
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f'noise_std: must be a finite number >= 0 rad/s, '
                             f'got {self.noise_std!r}')

    @classmethod
    def parse(cls, spec: str, constraints: Sequence[str | Constraint] = (),
              aggregate: str = 'worst', noise_std: float = 0.0) -> 'Objective':
        """
        Build an objective from ``'itae'``, ``'itae+10*overshoot'``, ``'0.5*iae + effort*2'``.

        ``constraints``, ``aggregate`` and ``noise_std`` as the attributes of the class.

        Raises
        ------
        ValueError
            Naming the term that cannot be read or the unknown metric.

        """
        terms = []
        for part in spec.lower().split('+'):
            m = _TERM.match(part)
            if not m or (m.group(1) and m.group(3)):
                raise ValueError(f'fitness {spec!r}: cannot read term {part.strip()!r}; write '
                                 'metrics joined by +, each optionally times a positive '
                                 'weight, e.g. itae+10*overshoot')
            weight = float(m.group(1) or m.group(3) or 1.0)
            terms.append(Term(weight, _check_metric(m.group(2))))
        cons = tuple(c if isinstance(c, Constraint) else Constraint.parse(c)
                     for c in constraints)
        return cls(tuple(terms), cons, aggregate, noise_std=float(noise_std))

    def __str__(self) -> str:
        text = '+'.join(t.metric if t.weight == 1.0 else f'{t.weight:g}*{t.metric}'
                        for t in self.terms)
        if self.constraints:
            text += ' s.t. ' + ', '.join(str(c) for c in self.constraints)
        return text

    @property
    def metric_names(self) -> tuple[str, ...]:
        """Return the metrics the objective reads (terms, then constraints)."""
        names = [t.metric for t in self.terms] + [c.metric for c in self.constraints]
        return tuple(dict.fromkeys(names))

    def row_costs(self, t: np.ndarray, velocity: np.ndarray, reference: np.ndarray,
                  voltage: np.ndarray | None = None,
                  event_time: float | None = None) -> np.ndarray:
        """
        Cost of every recorded response, before aggregation over variants.

        Parameters
        ----------
        t : ndarray, shape (T,)
            Sample times, s.
        velocity : ndarray, shape (R, T)
            Measured velocity, rad/s.
        reference : ndarray, shape (R, T)
            Setpoint, rad/s.
        voltage : ndarray, shape (R, T), optional
            Converter command, V (needed by the ``effort`` metric).
        event_time : float, optional
            Time of the last event (setpoint or load step), s, for :meth:`unstable`.

        Returns
        -------
        ndarray, shape (R,)
            Finite costs: the weighted sum, or the constraint / instability penalties.

        """
        y = np.atleast_2d(np.asarray(velocity, dtype=float))
        r = np.atleast_2d(np.asarray(reference, dtype=float))
        t = np.asarray(t, dtype=float)
        values = self._metric_values(t, y, r, voltage)
        with np.errstate(invalid='ignore', over='ignore'):
            cost = sum(term.weight * values[term.metric] for term in self.terms)
            violation = np.zeros(y.shape[0])
            for c in self.constraints:
                violation += np.maximum(values[c.metric] - c.limit, 0.0) / max(abs(c.limit), 1.0)
            cost = np.where(violation > 0, CONSTRAINT_OFFSET * (1.0 + violation), cost)
        bad = self.unstable(t, y, r, event_time) | ~np.isfinite(cost) | (cost > PENALTY)
        return np.where(bad, PENALTY, cost)

    def unstable(self, t: np.ndarray, y: np.ndarray, r: np.ndarray,
                 event_time: float | None = None) -> np.ndarray:
        """
        Flag diverged or sustained-oscillation responses, shape (R,).

        A row is flagged when a sample is not finite, when ``|y|`` exceeds
        ``divergence_limit`` times the final setpoint, or when it oscillates without decaying
        after the last event (``event_time``; default: the last change of the setpoint): over
        the last quarter of the time after the event the error crosses its mean at least
        twice, spans more than the band (:meth:`oscillation_band`), and spans at least 95 % of
        what it spanned in the quarter before (a limit cycle or a growing oscillation, not a
        slow stable approach, nor the measurement noise of a stable response).
        """
        diverged, oscillating, _ = self._instability(t, y, r, event_time)
        return (diverged >= 0) | oscillating

    def oscillation_band(self, setpoint: np.ndarray | float) -> np.ndarray:
        """
        Return the smallest peak-to-peak swing of a sustained oscillation, rad/s.

        ``max(OSCILLATION_BAND * |setpoint|, NOISE_BAND * noise_std)``, with a setpoint of 0
        taken as 1 rad/s.

        Examples
        --------
        >>> float(Objective.parse('itae').oscillation_band(36.652))
        0.73304
        >>> float(Objective.parse('itae', noise_std=0.2).oscillation_band(36.652))
        1.8

        """
        scale = np.abs(np.asarray(setpoint, dtype=float))
        scale = np.where(scale > 0, scale, 1.0)
        return np.maximum(OSCILLATION_BAND * scale, NOISE_BAND * self.noise_std)

    def penalty_reasons(self, t: np.ndarray, velocity: np.ndarray, reference: np.ndarray,
                        voltage: np.ndarray | None = None,
                        event_time: float | None = None) -> list[str]:
        """
        Say why each response costs :data:`PENALTY` (``''`` for one that does not).

        Arguments as in :meth:`row_costs`.  The reasons, in the order they are checked:
        ``'diverged at t = 0.31 s'`` (the first sample not finite or beyond
        ``divergence_limit`` times the setpoint), ``'oscillates without decaying after t =
        0.5 s'``, ``'itae is not finite'``, ``'cost 2e+09 beyond the penalty'``.

        Examples
        --------
        >>> t = np.arange(5) * 0.1
        >>> Objective.parse('iae').penalty_reasons(t, [[0, 1, 2, 99, 1]], [[1, 1, 1, 1, 1]])
        ['diverged at t = 0.3 s']

        """
        y = np.atleast_2d(np.asarray(velocity, dtype=float))
        r = np.atleast_2d(np.asarray(reference, dtype=float))
        t = np.asarray(t, dtype=float)
        diverged, oscillating, event = self._instability(t, y, r, event_time)
        costs = self.row_costs(t, y, r, voltage, event_time)
        values = self._metric_values(t, y, r, voltage)
        out = []
        for i in range(y.shape[0]):
            bad = [m for m in self.metric_names if not np.isfinite(values[m][i])]
            if diverged[i] >= 0:
                out.append(f'diverged at t = {t[diverged[i]]:.3g} s')
            elif oscillating[i]:
                out.append(f'oscillates without decaying after t = {event:.3g} s')
            elif bad:
                out.append(f'{", ".join(bad)} {"is" if len(bad) == 1 else "are"} not finite')
            elif costs[i] >= PENALTY:
                out.append(f'cost beyond the penalty {PENALTY:g}')
            else:
                out.append('')
        return out

    def _instability(self, t: np.ndarray, y: np.ndarray, r: np.ndarray,
                     event_time: float | None) -> tuple[np.ndarray, np.ndarray, float]:
        """
        Return the first diverged sample of each row (-1: none), the oscillating rows, the event.

        See :meth:`unstable` for the rules.
        """
        t = np.asarray(t, dtype=float)
        y = np.atleast_2d(np.asarray(y, dtype=float))
        r = np.atleast_2d(np.asarray(r, dtype=float))
        scale = np.abs(r[:, -1])
        scale = np.where(scale > 0, scale, 1.0)
        yf = np.where(np.isfinite(y), y, 0.0)
        beyond = ~np.isfinite(y) | (np.abs(yf) > self.divergence_limit * scale[:, None])
        diverged = np.where(beyond.any(axis=-1), np.argmax(beyond, axis=-1), -1)
        none = np.zeros(y.shape[0], dtype=bool)
        if event_time is None:
            steps = np.flatnonzero(np.any(np.diff(r, axis=-1) != 0, axis=0))
            event_time = float(t[steps[-1] + 1]) if steps.size else float(t[0])
        span = t[-1] - event_time
        if span <= 0:
            return diverged, none, event_time
        e = r[:, -1:] - yf
        a = (t >= event_time + 0.5 * span) & (t < event_time + 0.75 * span)
        b = t >= event_time + 0.75 * span
        if a.sum() < 4 or b.sum() < 4:
            return diverged, none, event_time
        ptp_a = np.ptp(e[:, a], axis=-1)
        ptp_b = np.ptp(e[:, b], axis=-1)
        eb = e[:, b] - e[:, b].mean(axis=-1, keepdims=True)
        crossings = np.count_nonzero(np.diff(np.signbit(eb), axis=-1), axis=-1)
        oscillating = ((crossings >= 2) & (ptp_b > self.oscillation_band(r[:, -1])) &
                       (ptp_b >= 0.95 * ptp_a))
        return diverged, oscillating, event_time

    def _metric_values(self, t, y, r, voltage) -> dict[str, np.ndarray]:
        out = {}
        with np.errstate(all='ignore'):
            for name in self.metric_names:
                out[name] = np.asarray(metrics.evaluate(name, t, y, r, voltage), dtype=float)
        return out

    def aggregate_costs(self, row_costs: np.ndarray, n_variants: int = 1) -> np.ndarray:
        """Aggregate row costs (individual-major, N * V) to one cost per individual (N,)."""
        c = np.asarray(row_costs, dtype=float).reshape(-1, n_variants)
        return c.max(axis=1) if self.aggregate == 'worst' else c.mean(axis=1)

    def score(self, t: np.ndarray, velocity: np.ndarray, reference: np.ndarray,
              voltage: np.ndarray | None = None, n_variants: int = 1,
              event_time: float | None = None) -> np.ndarray:
        """
        Cost of each individual from its responses on ``n_variants`` variants.

        Parameters
        ----------
        t, velocity, reference, voltage
            As in :meth:`row_costs`; rows individual-major (row ``i * V + v``).
        n_variants : int
            Responses per individual.
        event_time : float, optional
            Time of the last setpoint or load step, s (see :meth:`unstable`).

        Returns
        -------
        ndarray, shape (R // n_variants,)

        """
        return self.aggregate_costs(
            self.row_costs(t, velocity, reference, voltage, event_time), n_variants)

    def score_response(self, response: Any, n_variants: int = 1,
                       event_time: float | None = None) -> np.ndarray:
        """Score a :class:`~dcmotor_ros.core.simulate.Response` or any object with its arrays."""
        return self.score(response.t, response.velocity, response.reference,
                          getattr(response, 'voltage', None), n_variants, event_time)
