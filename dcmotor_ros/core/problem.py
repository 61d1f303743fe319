# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The tuning problem: gene bounds, the scenario, plant variants and batch evaluation.

:class:`TuningProblem` binds an :class:`~dcmotor_ros.core.objective.Objective` to a plant (or
plant variants), the cascade controller and a scenario, and evaluates a whole population in one
call of the batch simulator; it is the ``problem`` the GA of :mod:`dcmotor_ros.core.ga`
minimizes.  :func:`parse_bounds` and :func:`parse_variation` read the command-line specs
(``kp=0:20``, ``inertia=+-10%``) into the values it takes.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Mapping, Sequence

import numpy as np

from .config import ControllerParams, PlantParams, field_specs, replace
from .controller import GAIN_NAMES
from .margins import PhaseMargins
from .objective import CONSTRAINT_OFFSET, PENALTY, Objective
from .plant import DiscretePlant
from .simulate import DEFAULT_SETPOINT, Response, Scenario, simulate

__all__ = ['PAPER_BOUNDS', 'parse_bounds', 'parse_variation', 'make_variants', 'bound_flags',
           'widen_bounds', 'gain_limits', 'WIDEN_FACTOR', 'check_min_phase_margin',
           'phase_margin_penalty', 'TuningProblem']

PAPER_BOUNDS = {'kp': (0.0, 10.0), 'ki': (0.0, 100.0), 'kd': (0.0, 10.0), 'wd': (1.0, 50.0)}


def parse_bounds(specs: Sequence[str] = (),
                 base: Mapping[str, tuple[float, float]] | None = None
                 ) -> dict[str, tuple[float, float]]:
    """
    Gene bounds from ``'kp=0:20'`` items (comma-separated or repeated) over the paper's bounds.

    Raises
    ------
    ValueError
        For an unknown gene, an unreadable range, ``lo >= hi``, a negative gain, or ``wd <= 0``.

    Examples
    --------
    >>> parse_bounds(['kp=0:20,ki=0:5'])['kp']
    (0.0, 20.0)

    """
    bounds = dict(PAPER_BOUNDS if base is None else base)
    for spec in specs:
        for item in filter(None, (s.strip() for s in spec.split(','))):
            name, _, rng = item.partition('=')
            name = name.strip()
            if name not in GAIN_NAMES:
                raise ValueError(f'bounds {item!r}: unknown gene {name!r} (genes: '
                                 f'{", ".join(GAIN_NAMES)})')
            try:
                lo, hi = (float(v) for v in rng.split(':'))
            except ValueError:
                raise ValueError(f'bounds {item!r}: expected {name}=LOW:HIGH, e.g. kp=0:20') \
                    from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f'bounds {item!r}: need finite LOW < HIGH')
            if lo < 0 or (name == 'wd' and lo <= 0):
                raise ValueError(f'bounds {item!r}: {name} must stay '
                                 f'{"> 0" if name == "wd" else ">= 0"}')
            bounds[name] = (lo, hi)
    return bounds


def parse_variation(spec: str, plant: PlantParams) -> tuple[str, list[float]]:
    """
    Read one robust-tuning variation: ``'inertia=+-20%'`` or ``'load_torque=0,50,100'``.

    ``+-X%`` gives the nominal value and X % below and above it.  The name is a
    :class:`~dcmotor_ros.core.config.PlantParams` field or ``load_torque`` (N m, stepped in at
    the scenario's load time).

    Raises
    ------
    ValueError
        For an unknown name or unreadable values.

    """
    name, sep, values = spec.partition('=')
    name = name.strip()
    known = sorted(field_specs(PlantParams)) + ['load_torque']
    if not sep or name not in known:
        raise ValueError(f'vary {spec!r}: expected NAME=V1,V2,... or NAME=+-X% with NAME one '
                         f'of {", ".join(known)}')
    values = values.strip()
    try:
        if values.startswith('+-') and values.endswith('%'):
            frac = float(values[2:-1]) / 100.0
            if not 0 < frac < 1:
                raise ValueError
            if name == 'load_torque':
                raise ValueError(f'vary {spec!r}: give load torques as a list in N m, e.g. '
                                 'load_torque=0,100')
            nominal = getattr(plant, name)
            return name, [nominal * (1 - frac), nominal, nominal * (1 + frac)]
        out = [float(v) for v in values.split(',')]
    except ValueError as exc:
        if str(exc).startswith('vary'):
            raise
        raise ValueError(f'vary {spec!r}: values must be numbers or +-X% with 0 < X < 100') \
            from None
    if not out or not all(math.isfinite(v) for v in out):
        raise ValueError(f'vary {spec!r}: values must be finite numbers')
    return name, out


def make_variants(plant: PlantParams, scenario: Scenario,
                  variations: Sequence[tuple[str, Sequence[float]]] = ()
                  ) -> tuple[list[PlantParams], list[Scenario]]:
    """
    Cross product of variations: one (plant, scenario) per combination, nominal when none.

    Returns
    -------
    plants, scenarios : lists of equal length V
        Ready for :func:`~dcmotor_ros.core.simulate.simulate` (rows individual-major).

    """
    if not variations:
        return [plant], [scenario]
    plants, scenarios = [], []
    names = [n for n, _ in variations]
    for combo in itertools.product(*(v for _, v in variations)):
        changes = dict(zip(names, combo))
        load = changes.pop('load_torque', None)
        plants.append(replace(plant, **changes) if changes else plant)
        scenarios.append(dataclasses.replace(scenario, load_torque=load)
                         if load is not None else scenario)
    return plants, scenarios


def bound_flags(x: Sequence[float], bounds: Mapping[str, tuple[float, float]],
                rel_tol: float = 1e-3) -> list[str]:
    """
    Say in plain words which genes ended on a bound.

    A gene is on a bound when it is within ``rel_tol`` of the range from it.  ``wd`` is not
    flagged when ``kd`` is 0 (the filter of an absent derivative term does not matter).

    Returns
    -------
    list of str
        One sentence per gene on a bound, e.g. ``'kp is at its upper bound 10: the optimum may
        lie outside the paper's range; widen --bounds (e.g. --bounds kp=0:20)'``.

    """
    out = []
    kd_off = False
    for name, value in zip(GAIN_NAMES, x):
        lo, hi = bounds[name]
        tol = rel_tol * (hi - lo)
        if name == 'kd':
            kd_off = value <= tol
        if name == 'wd' and kd_off:
            continue  # the filter of a derivative term that is off does not matter
        if value >= hi - tol:
            out.append(f"{name} is at its upper bound {hi:g}: the optimum may lie outside the "
                       f"paper's range; widen --bounds (e.g. --bounds {name}={lo:g}:{2 * hi:g})")
        elif value <= lo + tol:
            if lo == 0 and name == 'ki':
                out.append('ki is at its lower bound 0: this objective gains nothing from '
                           'integral action (expected for a pure setpoint step on this '
                           'integrating plant); add a load-torque step (--load-torque) to make '
                           'ki matter')
            elif lo == 0:
                out.append(f'{name} is at its lower bound 0: this objective gains nothing from '
                           f'the {"proportional" if name == "kp" else "derivative"} term')
            else:
                out.append(f'{name} is at its lower bound {lo:g}: the optimum may lie below '
                           f'it; widen --bounds (e.g. --bounds {name}={lo / 2:g}:{hi:g})')
    return out


#: Factor by which :func:`widen_bounds` moves a bound the best point sits on: large, so that
#: the few model runs reach an optimum far outside the paper's box (on the shipped rigs kp
#: goes from 10 to a few hundred and wd over decades) without many runs of the model GA.
WIDEN_FACTOR = 16.0


def gain_limits() -> dict[str, tuple[float, float]]:
    """Return ``gene -> (lowest, highest)`` the pid_controller accepts (its schema's rules)."""
    specs = field_specs(ControllerParams)
    out = {}
    for name in GAIN_NAMES:
        spec = specs[name]
        low = spec['ge'] if spec['ge'] is not None else spec['gt']
        out[name] = (float(low), float(spec['le']))
    return out


def widen_bounds(x: Sequence[float], bounds: Mapping[str, tuple[float, float]],
                 limits: Mapping[str, tuple[float, float]] | None = None,
                 factor: float = WIDEN_FACTOR, rel_tol: float = 1e-3
                 ) -> tuple[dict[str, tuple[float, float]], list[str]]:
    """
    Widen the bounds a best point sits on, so that a search can go on beyond them.

    An upper bound that ``x`` sits on (within ``rel_tol`` of the range, as :func:`bound_flags`
    decides) is multiplied by ``factor``, and so is the lower bound of ``wd`` divided, both
    within ``limits`` (default: :func:`gain_limits`); a lower bound of 0 stays (no gain is
    negative), and ``wd`` stays either way when ``kd`` is 0 (the filter of an absent derivative).

    Returns
    -------
    bounds, reasons
        The new bounds, and one sentence per bound moved (empty: nothing to widen).

    Examples
    --------
    >>> b, why = widen_bounds([10.0, 50.0, 0.0, 1.0], PAPER_BOUNDS)
    >>> b['kp'], b['ki'], why
    ((0.0, 160.0), (0.0, 100.0), ['kp sat on its upper bound 10: widened to 160'])

    """
    limits = limits or gain_limits()
    out = {n: (float(lo), float(hi)) for n, (lo, hi) in bounds.items()}
    reasons = []
    kd_off = False
    for name, value in zip(GAIN_NAMES, x):
        lo, hi = out[name]
        tol = rel_tol * (hi - lo)
        low_limit, high_limit = limits[name]
        if name == 'kd':
            kd_off = value <= tol
        if name == 'wd' and kd_off:
            continue
        if value >= hi - tol and hi < high_limit:
            new = min(hi * factor, high_limit)
            out[name] = (lo, new)
            reasons.append(f'{name} sat on its upper bound {hi:g}: widened to {new:g}')
        elif name == 'wd' and value <= lo + tol and lo > low_limit:
            new = max(lo / factor, low_limit)
            out[name] = (new, hi)
            reasons.append(f'{name} sat on its lower bound {lo:g}: widened to {new:g}')
    return out, reasons


def check_min_phase_margin(value: float) -> float:
    """
    Return the smallest phase margin a tuning accepts, deg, checked (0: no constraint).

    Raises
    ------
    ValueError
        Naming ``min_phase_margin`` unless the value is a finite number in [0, 180).

    Examples
    --------
    >>> check_min_phase_margin(45)
    45.0

    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(value, bool) or not (math.isfinite(x) and 0.0 <= x < 180.0):
        raise ValueError('min_phase_margin: must be a finite number >= 0 and < 180 deg '
                         f'(0: off), got {value!r}')
    return x


def phase_margin_penalty(cost: np.ndarray, phase_margin: np.ndarray,
                         min_phase_margin: float) -> np.ndarray:
    """
    Return ``cost`` with the constraint ``phase_margin >= min_phase_margin`` enforced, shape (N,).

    A violation counts as one of the objective's constraints (``violation = (min - pm) /
    max(min, 1)``): a feasible cost becomes ``CONSTRAINT_OFFSET * (1 + violation)``, a cost that
    violates another constraint already gains ``CONSTRAINT_OFFSET * violation``; a cost at
    :data:`PENALTY` or beyond (an unstable response) stays.

    Examples
    --------
    >>> phase_margin_penalty(np.array([0.2, 0.3]), np.array([60.0, 36.0]), 45.0) / 1e6
    array([2.0e-07, 1.2e+00])

    """
    cost = np.asarray(cost, dtype=float)
    pm = np.nan_to_num(np.asarray(phase_margin, dtype=float), nan=-180.0)
    violation = np.maximum(min_phase_margin - pm, 0.0) / max(min_phase_margin, 1.0)
    penalized = np.where(cost < CONSTRAINT_OFFSET, CONSTRAINT_OFFSET * (1.0 + violation),
                         cost + CONSTRAINT_OFFSET * violation)
    return np.where((violation > 0) & (cost < PENALTY), penalized, cost)


class TuningProblem:
    """
    The GA's problem: gene bounds and ``evaluate(X) -> cost`` by batch simulation.

    Parameters
    ----------
    objective : Objective
        What to minimize.
    plants : PlantParams or sequence of PlantParams
        The plant, or V variants of it for robust tuning.
    scenarios : Scenario or sequence of V Scenarios, optional
        The test (default: the paper's setpoint step, 2 s).
    controller : ControllerParams, optional
        Everything of the controller but the four genes.
    bounds : mapping, optional
        ``gene -> (low, high)`` for kp, ki, kd, wd (default: :data:`PAPER_BOUNDS`).
    min_phase_margin : float, optional
        Smallest phase margin of the velocity loop, deg (0: off): gains whose loop on a plant
        variant has a smaller one (:class:`~dcmotor_ros.core.margins.PhaseMargins`, the phase
        margin :func:`~dcmotor_ros.core.margins.margins` reports) are penalized
        (:func:`phase_margin_penalty`, on the smallest over the variants).

    Examples
    --------
    >>> problem = TuningProblem(Objective.parse('itae'), PlantParams())
    >>> problem.evaluate(np.array([[9.917, 7.689, 3.804, 2.019]])).shape
    (1,)

    """

    names = GAIN_NAMES

    def __init__(self, objective: Objective, plants: PlantParams | Sequence[PlantParams],
                 scenarios: Scenario | Sequence[Scenario] | None = None,
                 controller: ControllerParams | None = None,
                 bounds: Mapping[str, tuple[float, float]] | None = None,
                 min_phase_margin: float = 0.0) -> None:
        self.objective = objective
        self.min_phase_margin = check_min_phase_margin(min_phase_margin)
        plants = [plants] if isinstance(plants, PlantParams) else list(plants)
        self.plants = plants
        self.plant = DiscretePlant.from_params(*plants)
        self.n_variants = len(plants)
        if scenarios is None:
            scenarios = Scenario(setpoint=DEFAULT_SETPOINT)
        self.scenarios = [scenarios] * self.n_variants if isinstance(scenarios, Scenario) \
            else list(scenarios)
        self.controller = controller if controller is not None else ControllerParams()
        self.event_time = max(max(s.setpoint_time, s.load_time if s.load_torque else 0.0)
                              for s in self.scenarios)
        self.bounds = dict(PAPER_BOUNDS if bounds is None else bounds)
        self.lower = np.array([self.bounds[n][0] for n in GAIN_NAMES], dtype=float)
        self.upper = np.array([self.bounds[n][1] for n in GAIN_NAMES], dtype=float)
        self.evaluations = 0
        self._margins = [PhaseMargins(p, self.controller) for p in plants] \
            if self.min_phase_margin > 0 else []

    def simulate(self, X: np.ndarray) -> Response:
        """Simulate individuals ``X`` (N, 4) on every variant: a Response of N * V rows."""
        return simulate(self.plant, self.controller, np.atleast_2d(X), self.scenarios)

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        """
        Cost of each individual, one compiled simulation for the whole population.

        Parameters
        ----------
        X : ndarray, shape (N, 4)
            kp, ki, kd, wd of each individual.

        Returns
        -------
        ndarray, shape (N,)
            Finite costs (see :class:`Objective`), with :meth:`constrain` applied.

        """
        return self.evaluate_variants(X)[0]

    def evaluate_variants(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the cost of each individual (as :meth:`evaluate`) and its cost on each variant.

        The second array, shape (N, n_variants), holds the costs before aggregation and
        before :meth:`constrain`.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[0] == 0:
            return np.empty(0), np.empty((0, self.n_variants))
        self.evaluations += X.shape[0]
        r = self.simulate(X)
        rows = self.objective.row_costs(r.t, r.velocity, r.reference, r.voltage,
                                        self.event_time)
        cost = self.constrain(X, self.objective.aggregate_costs(rows, self.n_variants))
        return cost, rows.reshape(X.shape[0], self.n_variants)

    def phase_margins(self, X: np.ndarray) -> np.ndarray:
        """Return the smallest phase margin over the variants of each row of ``X``, deg (N,)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        margins = self._margins or [PhaseMargins(p, self.controller) for p in self.plants]
        return np.min([m(X) for m in margins], axis=0)

    def constrain(self, X: np.ndarray, cost: np.ndarray) -> np.ndarray:
        """Return the costs of ``X`` (N, 4) with ``min_phase_margin`` enforced (when > 0)."""
        if self.min_phase_margin <= 0:
            return np.asarray(cost, dtype=float)
        return phase_margin_penalty(cost, self.phase_margins(X), self.min_phase_margin)
