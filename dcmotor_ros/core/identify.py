# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Identification of the drive from recorded closed-loop step responses, by simulation error.

Each recording (a :class:`StepTest`) is a step test of the live loop: the controller and its
gains, the setpoint step and horizon, and the measured velocity, current and voltage command of
every tick.  :func:`identify` finds the plant parameters whose closed-loop simulation (the
project's own :func:`~dcmotor_ros.core.simulate.simulate`, with the recorded gains) reproduces
the recordings best in the least-squares sense, each signal divided by its RMS, every field
within its schema's bounds: a global stage simulates a grid of starts in one batch, the best
are refined by :func:`scipy.optimize.least_squares`.  Parameters neither at a bound nor
confounded get a standard error and an interval; the others a status and a reason.  The
method, its limits and the data it needs: docs/identification.md.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np
import scipy.optimize
import scipy.special

from .config import ControllerParams, PlantParams, field_specs
from .errors import ConfigError, FitError, IdentificationError
from .plant import DiscretePlant
from .simulate import Scenario, simulate

__all__ = ['StepTest', 'FreeParameter', 'Estimate', 'Fit', 'Identification', 'identify',
           'validate', 'predict', 'fit_percent', 'free_parameters', 'check_recordings',
           'DEFAULT_FREE', 'SIGNALS', 'STATUSES', 'COLLINEAR', 'RESOLUTION',
           'MIN_SAMPLES_PER_PARAMETER', 'interval_digits']

#: What :func:`identify` fits by default, in this order; names not in PlantParams are skipped.
DEFAULT_FREE = ('inertia', 'viscous_friction', 'coulomb_friction', 'breakaway_friction',
                'stribeck_velocity', 'converter_dead_zone', 'command_delay',
                'armature_resistance', 'motor_constant')
#: The recorded signals the residual compares, in this order.
SIGNALS = ('velocity', 'current', 'voltage')
#: Status of an :class:`Estimate`: with an interval; at a bound of the model; not determined by
#: the recordings; an integer found by search (exact, no interval).
STATUSES = ('identified', 'at_bound', 'not_identifiable', 'searched')
#: Variance inflation (of the column-normalized J^T J) beyond which a parameter is confounded.
COLLINEAR = 1e8
#: Residual standard deviation assumed at least (fraction of each signal's RMS): a recording
#: resolves no better, so a noiseless simulated one gets narrow intervals, not zero-width ones.
RESOLUTION = 1e-6
#: Recorded ticks needed (over all recordings) per free parameter.
MIN_SAMPLES_PER_PARAMETER = 20
#: Scale of the fields that may be 0 (nominal 0 gives no scale): a typical magnitude.
_ZERO_SCALES = {'viscous_friction': 0.1, 'coulomb_friction': 1.0, 'breakaway_friction': 1.0,
                'converter_dead_zone': 0.01}
#: Relative step of the finite-difference Jacobian in the fitted coordinate.
_STEP = 1e-5
#: Global stage: inertias (times the nominal) and (Coulomb, excess) frictions (fractions of the
#: recorded peak torque K max|i|) simulated as plant variants of one batch, for every delay.
_INERTIA_FACTORS = (1.0 / 27.0, 1.0 / 9.0, 1.0 / 3.0, 1.0, 3.0)
_FRICTION_STARTS = ((0.0, 0.0), (0.0, 0.01), (0.01, 0.0), (0.01, 0.005), (0.03, 0.0),
                    (0.03, 0.015), (0.1, 0.0), (0.1, 0.05))
#: Half-width of a 95 % interval in log units beyond which a parameter counts as not identified
#: (e^10: a factor 22000 either way).
_WIDEST = 10.0
#: Local fits from the best starts of the global stage.
_LOCAL_FITS = 3
#: Row-samples simulated per batch call of the global stage (bounds its memory).
_BATCH_ROW_SAMPLES = 1_000_000


@dataclasses.dataclass(frozen=True)
class StepTest:
    """
    One recorded closed-loop step response and what it takes to simulate it.

    Attributes
    ----------
    velocity, current, voltage : ndarray, shape (T,)
        Measured tacho velocity (rad/s), measured current (A), voltage command (V) of each tick.
    gains : tuple of 4 floats
        kp, ki, kd, wd in effect during the recording.
    controller : ControllerParams
        The rest of the controller (current PI, limits, anti-windup, rate).
    scenario : Scenario
        Setpoint step, horizon and load; ``scenario.samples(controller.dt)`` must be T.
    name : str
        Where it comes from (file and evaluation), for reports and errors.

    """

    velocity: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    gains: tuple
    controller: ControllerParams
    scenario: Scenario
    name: str = ''

    def __post_init__(self) -> None:
        n = self.scenario.samples(self.controller.dt)
        for sig in SIGNALS:
            a = np.asarray(getattr(self, sig), dtype=float)
            if a.shape != (n,):
                raise IdentificationError(f'{self.name or "recording"}: {sig} has shape '
                                          f'{a.shape}, the scenario needs ({n},)')
            if not np.all(np.isfinite(a)):
                raise IdentificationError(f'{self.name or "recording"}: {sig} has non-finite '
                                          'samples')
            object.__setattr__(self, sig, a)
        g = tuple(float(v) for v in self.gains)
        if len(g) != 4:
            raise IdentificationError(f'{self.name or "recording"}: gains must be kp, ki, kd, '
                                      f'wd, got {self.gains!r}')
        object.__setattr__(self, 'gains', g)

    def __len__(self) -> int:
        return int(self.velocity.size)

    @property
    def t(self) -> np.ndarray:
        """Sample times, s, shape (T,)."""
        return np.arange(len(self)) * self.controller.dt

    def signal(self, name: str) -> np.ndarray:
        """Return one of :data:`SIGNALS`."""
        return getattr(self, name)

    @classmethod
    def simulated(cls, plant: PlantParams, controller: ControllerParams, gains: Sequence[float],
                  scenario: Scenario, name: str = '') -> 'StepTest':
        """Return the noiseless closed-loop response of ``plant`` as a recording."""
        r = simulate(plant, controller, np.array([gains], float), scenario)
        return cls(r.velocity[0], r.current[0], r.voltage[0], tuple(gains), controller,
                   scenario, name)


@dataclasses.dataclass(frozen=True)
class FreeParameter:
    """
    A PlantParams field to fit, and how.

    Attributes
    ----------
    name : str
        Field name.
    scale : float
        Positive unit of the fitted coordinate: the nominal value for a log-fitted field.
    log : bool
        Fitted as ``log(p / scale)`` (fields with a positive lower bound), else ``p / scale``.
    lower, upper : float
        The field's range from its schema (of the excess, for ``excess_of``).
    integer : bool
        An integer field (searched over its values, not fitted by the solver).
    excess_of : str
        Fitted as its excess over that field (``breakaway_friction`` over
        ``coulomb_friction``), so the model's rule ``breakaway >= coulomb`` holds by
        construction.

    """

    name: str
    scale: float
    log: bool = True
    lower: float = 0.0
    upper: float = math.inf
    integer: bool = False
    excess_of: str = ''

    def to_value(self, x: float) -> float:
        """Map the fitted coordinate to the parameter (to the excess, for ``excess_of``)."""
        return self.scale * math.exp(x) if self.log else self.scale * x

    def to_x(self, value: float) -> float:
        """Map the parameter to the fitted coordinate, clipped to the bounds."""
        value = min(max(value, self.lower), self.upper)
        x = math.log(value / self.scale) if self.log else value / self.scale
        return min(max(x, self.x_lower), self.x_upper)

    @property
    def x_lower(self) -> float:
        """Lower bound of the fitted coordinate."""
        return math.log(self.lower / self.scale) if self.log else self.lower / self.scale

    @property
    def x_upper(self) -> float:
        """Upper bound of the fitted coordinate."""
        return math.log(self.upper / self.scale) if self.log else self.upper / self.scale


def free_parameters(names: Sequence[str], nominal: PlantParams
                    ) -> tuple[list[FreeParameter], dict[str, str]]:
    """
    Describe how each named field is fitted; say why the others are skipped.

    Parameters
    ----------
    names : sequence of str
        Field names of PlantParams to fit.
    nominal : PlantParams
        Starting point; the scale of log-fitted fields.

    Returns
    -------
    free : list of FreeParameter
        The fields that exist and can be fitted, in the order given.
    skipped : dict
        Name -> reason, for names that are not (yet) PlantParams fields.

    Raises
    ------
    IdentificationError
        For a field that cannot be fitted (a string, the sample rate) or a name given twice.

    """
    specs = field_specs(PlantParams)
    free, skipped = [], {}
    if len(set(names)) != len(names):
        raise IdentificationError(f'free parameters named twice: {list(names)}')
    for name in names:
        if name not in specs:
            skipped[name] = 'not a PlantParams field in this version: kept out of the fit'
            continue
        spec = specs[name]
        value = getattr(nominal, name)
        if name == 'rate_hz' or spec['type'] not in (int, float):
            raise IdentificationError(f'{name}: cannot be identified (the sample rate and '
                                      'non-numeric fields are fixed)')
        lower = spec['gt'] if spec['gt'] is not None else spec['ge']
        lower = -math.inf if lower is None else float(lower)
        upper = math.inf if spec['le'] is None else float(spec['le'])
        if spec['type'] is int:
            free.append(FreeParameter(name, 1.0, log=False, integer=True,
                                      lower=max(lower, 0.0), upper=upper))
        elif name == 'breakaway_friction':
            excess = nominal.breakaway - nominal.coulomb_friction
            free.append(FreeParameter(name, excess or _ZERO_SCALES[name], log=False, lower=0.0,
                                      upper=upper, excess_of='coulomb_friction'))
        elif lower > 0.0:
            free.append(FreeParameter(name, float(value), log=True, lower=lower, upper=upper))
        else:
            scale = abs(float(value)) or _ZERO_SCALES.get(name, 1.0)
            free.append(FreeParameter(name, scale, log=False, lower=lower, upper=upper))
    if 'breakaway_friction' not in names and nominal.breakaway_friction > 0.0:
        # The breakaway stays: the Coulomb friction may not exceed it.
        free = [dataclasses.replace(f, upper=min(f.upper, nominal.breakaway_friction))
                if f.name == 'coulomb_friction' else f for f in free]
    return free, skipped


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """
    Fit % as MATLAB's compare defines it: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    100 is a perfect fit, 0 no better than the mean of ``y``; it can be negative.  NaN when
    ``y`` is constant.

    Examples
    --------
    >>> round(fit_percent(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 1.0])), 6)
    29.289322

    """
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - yhat)) / den)


@dataclasses.dataclass(frozen=True)
class Estimate:
    """
    One identified parameter: value, standard error and 95 % confidence interval.

    ``status`` is one of :data:`STATUSES`; only an ``'identified'`` parameter has an interval
    (``std`` and ``ci95`` are NaN otherwise) and ``reason`` says why the others have none.
    """

    name: str
    value: float
    nominal: float
    std: float
    ci95: tuple
    unit: str = ''
    status: str = 'identified'
    reason: str = ''


@dataclasses.dataclass(frozen=True)
class Identification:
    """
    The result of :func:`identify`.

    Attributes
    ----------
    params : PlantParams
        The nominal parameters with the identified ones in place.
    nominal : PlantParams
        The starting point.
    estimates : dict
        Name -> :class:`Estimate`, for every fitted parameter (flagged ones included).
    fits : tuple of Fit
        Fit % of each recording fitted.
    skipped : dict
        Name -> reason, for every requested parameter without an interval: names that are not
        PlantParams fields (kept out of the fit), and fitted ones at a bound or not
        identifiable from these runs (``'<status>: <reason>'``; their value is in
        :attr:`estimates`).
    rms : float
        RMS of the normalized residual at the solution (0 for a perfect fit).
    scales : dict
        Signal -> the RMS each residual was divided by.
    nfev : int
        Residual evaluations (each a batch of every recording) of the local fits.
    search : dict
        For an integer parameter: value -> lowest cost of the global stage with it.
    message : str
        The solver's last message.
    starts : int
        Parameter sets simulated by the global stage.

    """

    params: PlantParams
    nominal: PlantParams
    estimates: dict
    fits: tuple
    skipped: dict
    rms: float
    scales: dict
    nfev: int
    search: dict
    message: str
    starts: int = 0

    @property
    def identified(self) -> dict:
        """Return name -> identified value."""
        return {k: e.value for k, e in self.estimates.items()}

    def to_dict(self) -> dict:
        """Return a JSON-ready dict (non-finite numbers as None)."""
        def num(v):
            return None if not math.isfinite(float(v)) else float(v)

        return {
            'identified': {k: num(e.value) for k, e in self.estimates.items()},
            'nominal': {k: num(e.nominal) for k, e in self.estimates.items()},
            'std': {k: num(e.std) for k, e in self.estimates.items()},
            'ci95': {k: [num(e.ci95[0]), num(e.ci95[1])] for k, e in self.estimates.items()},
            'status': {k: e.status for k, e in self.estimates.items()},
            'reason': {k: e.reason for k, e in self.estimates.items() if e.reason},
            'units': {k: e.unit for k, e in self.estimates.items()},
            'fit_percent': [{'name': f.name, 'velocity': num(f.velocity),
                             'current': num(f.current), 'fitted': f.fitted}
                            for f in self.fits],
            'skipped': dict(self.skipped), 'rms': num(self.rms),
            'scales': {k: num(v) for k, v in self.scales.items()}, 'nfev': self.nfev,
            'starts': self.starts,
            'search': {k: {str(v): num(c) for v, c in d.items()}
                       for k, d in self.search.items()},
            'message': self.message,
            'params': dataclasses.asdict(self.params),
        }


@dataclasses.dataclass(frozen=True)
class Fit:
    """Fit % of the velocity and of the current of one recording; ``fitted``: used in the fit."""

    name: str
    velocity: float
    current: float
    fitted: bool


def predict(params: PlantParams | Sequence[PlantParams], tests: Sequence[StepTest]
            ) -> list[np.ndarray]:
    """
    Simulate every recording's step test on one or more parameter sets.

    Recordings that share the controller and the scenario go into one batch call, their gains
    as individuals and the parameter sets as plant variants.

    Parameters
    ----------
    params : PlantParams or sequence of S PlantParams
        The plant(s); all share the recordings' rate.
    tests : sequence of StepTest
        The recordings.

    Returns
    -------
    list of ndarray, shape (S, 3, T_m)
        Per recording: simulated velocity, current, voltage (:data:`SIGNALS`) on each set.

    """
    sets = [params] if isinstance(params, PlantParams) else list(params)
    out: list = [None] * len(tests)
    groups: dict = {}
    for m, test in enumerate(tests):
        groups.setdefault((test.controller, test.scenario), []).append(m)
    n_var = len(sets)
    plant = DiscretePlant.from_params(*sets)  # once for all the groups
    for (controller, scenario), members in groups.items():
        gains = np.array([tests[m].gains for m in members], dtype=float)
        r = simulate(plant, controller, gains, scenario)
        for j, m in enumerate(members):
            rows = slice(j * n_var, (j + 1) * n_var)
            out[m] = np.stack([r.velocity[rows], r.current[rows], r.voltage[rows]], axis=1)
    return out


def _fits(sim: list[np.ndarray], tests: Sequence[StepTest], fitted: bool) -> tuple:
    return tuple(Fit(t.name, fit_percent(t.velocity, s[0, 0]), fit_percent(t.current, s[0, 1]),
                     fitted) for t, s in zip(tests, sim))


def validate(result: Identification, tests: Sequence[StepTest]) -> tuple:
    """
    Fit % of the identified model on recordings (typically ones it was not fitted to).

    Returns
    -------
    tuple of Fit
        One per recording, ``fitted=False``.

    """
    if tests:
        _check_rate(tests, result.params)
    return _fits(predict(result.params, tests), tests, False)


def check_recordings(tests: Sequence[StepTest], plant: PlantParams, n_free: int = 1) -> None:
    """
    Refuse recordings that cannot identify ``n_free`` parameters of ``plant``.

    Raises
    ------
    IdentificationError
        When there are none, one is sampled at another rate, they hold fewer than
        :data:`MIN_SAMPLES_PER_PARAMETER` ticks per free parameter, or none of them moves.

    """
    if not tests:
        raise IdentificationError('no recordings to identify from')
    _check_rate(tests, plant)
    ticks = sum(len(t) for t in tests)
    need = MIN_SAMPLES_PER_PARAMETER * max(n_free, 1)
    if ticks < need:
        raise IdentificationError(
            f'too few samples: {ticks} tick(s) in {len(tests)} recording(s) cannot identify '
            f'{n_free} parameter(s); at least {need} are needed '
            f'({MIN_SAMPLES_PER_PARAMETER} per parameter)')
    if all(np.ptp(t.velocity) == 0.0 for t in tests):
        raise IdentificationError(f'no excitation: the velocity of all {len(tests)} '
                                  'recording(s) is constant')


def _check_rate(tests: Sequence[StepTest], plant: PlantParams) -> None:
    for t in tests:
        if abs(t.controller.dt - plant.dt) > 1e-12 * plant.dt:
            raise IdentificationError(f'{t.name or "recording"}: sampled at '
                                      f'{t.controller.rate_hz:g} Hz, the plant at '
                                      f'{plant.rate_hz:g} Hz')


class _Problem:
    """The residual of the recordings, its finite-difference Jacobian, the parameter map."""

    def __init__(self, tests: Sequence[StepTest], base: PlantParams,
                 free: Sequence[FreeParameter], scales: dict,
                 progress: Callable[[int, float], None] | None) -> None:
        self.tests = tests
        self.base = base
        self.free = list(free)
        self.weights = np.array([1.0 / scales[s] for s in SIGNALS])
        self.measured = np.concatenate([
            (np.stack([t.signal(s) for s in SIGNALS]) * self.weights[:, None]).ravel()
            for t in tests])
        self.progress = progress
        self.nfev = 0
        self.lower = np.array([f.x_lower for f in self.free])
        self.upper = np.array([f.x_upper for f in self.free])

    def with_base(self, base: PlantParams) -> '_Problem':
        """Return the same problem on another base (an integer field changed)."""
        other = object.__new__(_Problem)
        other.__dict__.update(self.__dict__, base=base, nfev=0)
        return other

    def values(self, x: np.ndarray) -> dict:
        """Field name -> value of the fitted coordinates ``x`` (breakaway >= Coulomb)."""
        changes = {f.name: f.to_value(float(v)) for f, v in zip(self.free, x)}
        for f in self.free:
            if f.excess_of:
                total = changes.get(f.excess_of, getattr(self.base, f.excess_of)) + \
                    changes[f.name]
                changes[f.name] = min(total, f.upper)
        return changes

    def params(self, x: np.ndarray, base: PlantParams | None = None) -> PlantParams:
        try:
            return dataclasses.replace(base or self.base, **self.values(x))
        except ValueError as exc:
            raise FitError(f'the fit left the model: {exc}') from None

    def residuals(self, sets: list[PlantParams]) -> np.ndarray:
        """Residual vectors of each parameter set, shape (S, n)."""
        try:
            sim = predict(sets, self.tests)
        except ConfigError as exc:
            raise FitError(f'the fit left the model: {exc}') from None
        r = np.concatenate([(s * self.weights[None, :, None]).reshape(len(sets), -1)
                            for s in sim], axis=1)
        return r - self.measured[None, :]

    def fun(self, x: np.ndarray) -> np.ndarray:
        r = self.residuals([self.params(x)])[0]
        self.nfev += 1
        if self.progress is not None:
            self.progress(self.nfev, 0.5 * float(r @ r))
        return r

    def jac(self, x: np.ndarray, cols: Sequence[int] | None = None) -> np.ndarray:
        """Central differences (one-sided at a bound) of ``cols``, in one batch call."""
        cols = range(len(self.free)) if cols is None else cols
        sets, plan = [self.params(x)], []
        for j in cols:
            h = _STEP * max(1.0, abs(x[j]))
            sides = []
            for sign in (1.0, -1.0):
                xs = x.copy()
                xs[j] += sign * h
                if self.lower[j] <= xs[j] <= self.upper[j]:
                    sets.append(self.params(xs))
                    sides.append(len(sets) - 1)
                else:
                    sides.append(0)
            plan.append((sides, h * ((sides[0] > 0) + (sides[1] > 0))))
        r = self.residuals(sets)
        J = np.empty((r.shape[1], len(plan)))
        for k, ((up, down), span) in enumerate(plan):
            J[:, k] = (r[up] - r[down]) / span if span > 0 else 0.0
        return J

    def solve(self, x0: np.ndarray, fixed: dict, max_nfev: int
              ) -> tuple[np.ndarray, np.ndarray, str, np.ndarray]:
        """
        Least squares from ``x0`` with the coordinates ``fixed`` (index -> value) held.

        Returns the solution, its residual, the solver's message and the active bounds (-1
        lower, 1 upper, 0 none) of every coordinate.
        """
        full = x0.copy()
        full[list(fixed)] = list(fixed.values())
        idx = [j for j in range(len(full)) if j not in fixed]
        active = np.zeros(len(full), dtype=int)
        for j, v in fixed.items():
            active[j] = -1 if v <= self.lower[j] else (1 if v >= self.upper[j] else 0)

        def embed(z: np.ndarray) -> np.ndarray:
            x = full.copy()
            x[idx] = z
            return x

        if not idx:
            return full, self.fun(full), 'every coordinate fixed', active
        sol = scipy.optimize.least_squares(
            lambda z: self.fun(embed(z)), full[idx], jac=lambda z: self.jac(embed(z), idx),
            bounds=(self.lower[idx], self.upper[idx]), method='trf', x_scale=1.0,
            ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=max_nfev)
        active[idx] = sol.active_mask
        return embed(sol.x), sol.fun, str(sol.message), active


def _scales(tests: Sequence[StepTest]) -> dict:
    out = {}
    for s in SIGNALS:
        y = np.concatenate([t.signal(s) for t in tests])
        rms = float(np.sqrt(np.mean(y * y)))
        out[s] = rms if rms > 0.0 else 1.0
    return out


def _grid(prob: _Problem, x0: np.ndarray, tests: Sequence[StepTest]) -> list[np.ndarray]:
    """Return the starting points of the global stage: inertia x frictions, around ``x0``."""
    index = {f.name: j for j, f in enumerate(prob.free)}
    peak = prob.base.motor_constant * max(float(np.max(np.abs(t.current))) for t in tests)
    inertias = [None]
    if 'inertia' in index:
        f = prob.free[index['inertia']]
        inertias = sorted({f.to_x(f.to_value(x0[index['inertia']]) * k)
                           for k in _INERTIA_FACTORS})
    frictions = [(None, None)]
    if 'coulomb_friction' in index or 'breakaway_friction' in index:
        frictions = [(None, None)] + [(c * peak, e * peak) for c, e in _FRICTION_STARTS]
    out = []
    for xi in inertias:
        for c, e in frictions:
            x = x0.copy()
            if xi is not None:
                x[index['inertia']] = xi
            for name, v in (('coulomb_friction', c), ('breakaway_friction', e)):
                if v is not None and name in index:
                    x[index[name]] = prob.free[index[name]].to_x(v)
            if not any(np.array_equal(x, y) for y in out):
                out.append(x)
    return out


def _global(prob: _Problem, x0: np.ndarray, bases: list[PlantParams],
            tests: Sequence[StepTest]) -> list[tuple[float, int, np.ndarray]]:
    """Cost of every (base, grid point), simulated in batches; sorted, cheapest first."""
    points = [(b, x) for b in range(len(bases)) for x in _grid(prob, x0, tests)]
    rows = max(len(t) for t in tests) * max(1, len(tests))
    per_call = max(1, _BATCH_ROW_SAMPLES // rows)
    out = []
    for k in range(0, len(points), per_call):
        chunk = points[k:k + per_call]
        r = prob.residuals([prob.params(x, bases[b]) for b, x in chunk])
        for (b, x), rr in zip(chunk, r):
            out.append((0.5 * float(rr @ rr), b, x))
    out.sort(key=lambda c: c[0])
    return out


def _pick(ranked: list, n: int) -> list:
    """Return the local fits' starts: the best, again (frictionless), the best of another base."""
    picks = [ranked[0], ranked[0]]
    other = next((c for c in ranked if c[1] != ranked[0][1]), None)
    picks.append(other if other is not None else ranked[min(1, len(ranked) - 1)])
    return picks[:n]


def identify(tests: Sequence[StepTest], nominal: PlantParams | None = None,
             free: Sequence[str] = DEFAULT_FREE, *, delays: Sequence[int] = range(6),
             max_nfev: int = 200, progress: Callable[[int, float], None] | None = None
             ) -> Identification:
    """
    Fit plant parameters to recorded closed-loop step responses by simulation error.

    Parameters
    ----------
    tests : sequence of StepTest
        The recordings (any mix of gains, setpoints and horizons; one rate).
    nominal : PlantParams, optional
        Starting point and the value of every field not fitted (default: the paper's drive).
    free : sequence of str
        PlantParams field names to fit (default :data:`DEFAULT_FREE`); names that are not
        fields are skipped (see :attr:`Identification.skipped`).
    delays : sequence of int
        Values tried for an integer field (``command_delay``, ticks).
    max_nfev : int
        Residual evaluations allowed per local fit.
    progress : callable, optional
        Called as ``progress(nfev, cost)`` after every residual evaluation of a local fit.

    Returns
    -------
    Identification

    Raises
    ------
    IdentificationError
        Before the fit, for recordings that cannot identify what is asked
        (:func:`check_recordings`), or nothing to fit.
    FitError
        When the recordings determine none of the continuous parameters asked for.

    Examples
    --------
    >>> from dcmotor_ros.core.config import PAPER_GAINS
    >>> truth = PlantParams(inertia=2.5, armature_resistance=0.012)
    >>> rec = StepTest.simulated(truth, ControllerParams(), PAPER_GAINS['itae'], Scenario())
    >>> result = identify([rec], free=['inertia', 'armature_resistance'])
    >>> round(result.identified['inertia'], 3)
    2.5

    """
    nominal = nominal if nominal is not None else PlantParams()
    tests = list(tests)
    params, skipped = free_parameters(list(free), nominal)
    cont = [f for f in params if not f.integer]
    ints = [f for f in params if f.integer]
    if not params:
        raise IdentificationError('nothing to identify: none of '
                                  f'{", ".join(free) or "()"} is a PlantParams field')
    if len(ints) > 1:
        raise IdentificationError(f'one integer parameter at a time, got '
                                  f'{[f.name for f in ints]}')
    check_recordings(tests, nominal, len(params))
    candidates = [None] if not ints else [int(d) for d in delays]
    if ints and not candidates:
        raise IdentificationError(f'{ints[0].name}: no values to search (delays is empty)')
    if ints:
        f = ints[0]
        bad = [d for d in candidates if not f.lower <= d <= f.upper]
        if bad:
            raise IdentificationError(f'{f.name}: values {bad} are outside {f.lower:g} .. '
                                      f'{f.upper:g}')
    bases = [nominal if d is None else dataclasses.replace(nominal, **{ints[0].name: d})
             for d in candidates]
    scales = _scales(tests)
    prob = _Problem(tests, nominal, cont, scales, progress)
    x0 = np.array([f.to_x(_start_value(f, nominal)) for f in cont])
    ranked = _global(prob, x0, bases, tests)
    search = {}
    for cost, b, _ in ranked:
        search.setdefault(candidates[b], cost)
    best, nfev = None, 0
    names = [f.name for f in cont]
    frictionless = {j: (cont[j].x_lower if f != 'stribeck_velocity' else None)
                    for j, f in enumerate(names)
                    if f in ('coulomb_friction', 'breakaway_friction', 'stribeck_velocity')}
    fits = {}
    for k, (_, b, xs) in enumerate(_pick(ranked, _LOCAL_FITS if cont else 1)):
        local = prob.with_base(bases[b])
        # The second fit is the frictionless model: friction can only trap the solver where
        # the data have none (the breakaway acts through stick-slip events, not smoothly).
        fixed = {j: xs[j] if v is None else v for j, v in frictionless.items()} \
            if k == 1 and frictionless else {}
        if cont:
            x, r, message, active = local.solve(xs, fixed, max_nfev)
        else:
            x, r, message, active = xs, local.fun(xs), 'integer search only', np.zeros(0)
        nfev += local.nfev
        cost = 0.5 * float(r @ r)
        fits[candidates[b]] = min(cost, fits.get(candidates[b], math.inf))
        if best is None or cost < best[0]:
            best = (cost, b, x, r, local, message, active)
    cost, b, x, r, prob, message, active = best
    estimates = _estimates(prob, x, r, nominal, active) if cont else {}
    if ints:
        f = ints[0]
        d = candidates[b]
        others = sorted((c, v) for v, c in fits.items() if v != d)
        why = f'the best fit of {candidates} (cost {cost:.4g})'
        if others:
            why += f'; the best with {others[0][1]}: {others[0][0]:.4g}'
        estimates[f.name] = Estimate(f.name, d, getattr(nominal, f.name), math.nan,
                                     (math.nan, math.nan),
                                     field_specs(PlantParams)[f.name]['unit'], 'searched', why)
    flagged = {k: f'{e.status}: {e.reason}' for k, e in estimates.items()
               if e.status in ('at_bound', 'not_identifiable')}
    if cont and all(estimates[f.name].status != 'identified' for f in cont):
        raise FitError('these recordings identify none of ' + ', '.join(
            f'{k} ({why})' for k, why in flagged.items()))
    plant = prob.params(x) if cont else prob.base
    sim = predict(plant, tests)
    return Identification(params=plant, nominal=nominal, estimates=estimates,
                          fits=_fits(sim, tests, True), skipped={**skipped, **flagged},
                          rms=math.sqrt(2.0 * cost / max(r.size, 1)), scales=scales,
                          nfev=nfev, search={ints[0].name: search} if ints else {},
                          message=message, starts=len(ranked))


def _start_value(f: FreeParameter, nominal: PlantParams) -> float:
    """Nominal value of a fitted coordinate (the excess over Coulomb, for breakaway)."""
    if f.excess_of:
        return nominal.breakaway - getattr(nominal, f.excess_of)
    return float(getattr(nominal, f.name))


def _bound_reason(f: FreeParameter, side: int, unit: str) -> str:
    if f.excess_of:
        return (f'equal to {f.excess_of} (the model\'s floor: breakaway >= Coulomb): no '
                'static friction above it shows in these runs')
    bound = f.lower if side < 0 else f.upper
    if side < 0 and bound == 0.0:
        return 'at 0, its lower bound: these runs show none of it'
    return (f'at its {"lower" if side < 0 else "upper"} bound {bound:g} {unit} (the '
            'schema\'s range): the data push past it')


def interval_digits(lo: float, hi: float, digits: int = 5,
                    value: float | None = None) -> tuple[str, str]:
    """
    Return the ends of an interval as text, with as many significant digits as tell them apart.

    At least ``digits``, at most 15; with ``value``, the ends also differ from it at that
    precision: a narrow interval of a noiseless recording reads as an interval, never as
    ``2.9105 .. 2.9105``.

    Examples
    --------
    >>> interval_digits(2.91047, 2.91052)
    ('2.91047', '2.91052')

    """
    for n in range(digits, 16):
        a, b = f'{lo:.{n}g}', f'{hi:.{n}g}'
        v = f'{value:.{n}g}' if value is not None else ''
        if a != b and (value is None or (a != v or lo == value) and (b != v or hi == value)):
            break
    return a, b


def _interval(value: float, std: float, q: float, f: FreeParameter,
              floor: float) -> tuple[float, float] | None:
    """
    Return the 95 % interval of ``value`` (None: too wide to say anything).

    A log-fitted field: ``value exp(+-q std / value)``, positive.  A linear one (a field whose
    range starts at 0): ``value +- q std``, cut at its ``floor`` (0, the Coulomb friction for
    the breakaway) and its upper bound, so a value near 0 has an interval that reaches 0.
    """
    if f.log:
        width = q * std / value
        return None if width > _WIDEST else (value * math.exp(-width), value * math.exp(width))
    half = q * std
    if half > math.exp(_WIDEST) * f.scale:
        return None
    return max(value - half, floor), min(value + half, f.upper)


def _estimates(prob: _Problem, x: np.ndarray, r: np.ndarray, nominal: PlantParams,
               active: np.ndarray) -> dict:
    """Values, flags and 95 % intervals from the Jacobian at the solution."""
    free = prob.free
    units = field_specs(PlantParams)
    values = prob.values(x)
    flags: dict = {}
    for j, f in enumerate(free):
        side = int(active[j]) if active.size else 0
        tol = 1e-9 * max(1.0, abs(x[j]))
        if side == 0 and x[j] - prob.lower[j] <= tol:
            side = -1
        elif side == 0 and prob.upper[j] - x[j] <= tol:
            side = 1
        if side:
            flags[j] = ('at_bound', _bound_reason(f, side, units[f.name]['unit']))
    excess = next((values[f.name] - values.get(f.excess_of, getattr(prob.base, f.excess_of))
                   for f in free if f.excess_of), None)
    if excess is None:
        excess = prob.base.breakaway - prob.base.coulomb_friction
    for j, f in enumerate(free):
        if f.name == 'stribeck_velocity' and excess <= 0.0 and j not in flags:
            flags[j] = ('not_identifiable', 'shapes the friction only when breakaway_friction '
                        'exceeds coulomb_friction; here they are equal')
    J = prob.jac(x)
    norms = np.linalg.norm(J, axis=0)
    keep = [j for j in range(len(free)) if j not in flags]
    top = max((norms[j] for j in keep), default=0.0)
    for j in list(keep):
        if not norms[j] > 1e-9 * top:
            flags[j] = ('not_identifiable', 'the recordings do not depend on it (its '
                        'Jacobian column is zero)')
            keep.remove(j)
    while keep:
        Jn = J[:, keep] / norms[keep]
        G = Jn.T @ Jn
        try:
            vif = np.diag(np.linalg.inv(G))
        except np.linalg.LinAlgError:
            vif = np.full(len(keep), np.inf)
        w = int(np.argmax(np.where(np.isfinite(vif), vif, np.inf)))
        if np.isfinite(vif[w]) and vif[w] <= COLLINEAR:
            break
        corr = np.abs(G[w]).copy()
        corr[w] = -1.0
        partner = free[keep[int(np.argmax(corr))]].name if len(keep) > 1 else ''
        flags[keep[w]] = ('not_identifiable', f'confounded with {partner} in these runs '
                          f'(correlation {corr.max():.6f})' if partner else
                          'its Jacobian column is singular')
        keep.pop(w)
    dof = max(r.size - len(keep), 1)
    s2 = max(float(r @ r) / dof, RESOLUTION ** 2)
    q = float(scipy.special.stdtrit(dof, 0.975))  # Student's t, 97.5 % quantile
    cov = s2 * np.linalg.inv(J[:, keep].T @ J[:, keep]) if keep else np.zeros((0, 0))
    pos = {j: k for k, j in enumerate(keep)}
    out = {}
    for j, f in enumerate(free):
        value = float(values[f.name])
        status, reason = flags.get(j, ('identified', ''))
        std, ci = math.nan, (math.nan, math.nan)
        if status == 'identified':
            grad = np.zeros(len(keep))
            grad[pos[j]] = value if f.log else f.scale
            if f.excess_of:
                c = next((i for i, g in enumerate(free) if g.name == f.excess_of), None)
                if c in pos:
                    grad[pos[c]] = free[c].scale
            std = math.sqrt(max(float(grad @ cov @ grad), 0.0))
            floor = values[f.excess_of] if f.excess_of in values else \
                getattr(prob.base, f.excess_of) if f.excess_of else f.lower
            ci = _interval(value, std, q, f, floor)
            if ci is None:
                status, reason = 'not_identifiable', (
                    f'its 95 % interval would span more than a factor e^{2 * _WIDEST:g} '
                    f'(relative standard error {std / value:.3g})' if f.log else
                    f'its 95 % interval would reach e^{_WIDEST:g} times its scale '
                    f'{f.scale:g} (standard error {std:.3g})')
                std, ci = math.nan, (math.nan, math.nan)
            elif not ci[0] < value < ci[1]:
                status, reason = 'not_identifiable', 'no interval resolves it (zero width)'
                std, ci = math.nan, (math.nan, math.nan)
        out[f.name] = Estimate(f.name, value, float(getattr(nominal, f.name)), std, ci,
                               units[f.name]['unit'], status, reason)
    ws, brk = out.get('stribeck_velocity'), out.get('breakaway_friction')
    if ws is not None and brk is not None and ws.status == 'not_identifiable' and \
            brk.status == 'identified':
        # Without the Stribeck fall the breakaway acts at standstill only, through stick and
        # slip events whose timing is not smooth in it: the local derivative does not bound it.
        out[brk.name] = dataclasses.replace(
            brk, std=math.nan, ci95=(math.nan, math.nan), status='not_identifiable',
            reason='acts at standstill only (the Stribeck velocity is not identified), through '
            'stick-slip events the Jacobian does not see: no interval')
    return out
