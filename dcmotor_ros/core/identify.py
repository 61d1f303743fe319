# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Identification of the drive from recorded closed-loop step responses, by simulation error.

Each recording (a :class:`StepTest`) is a step test of the live loop: the controller and its
gains, the setpoint step and horizon, and the measured tacho velocity, sensor current and the
controller's voltage command of every tick.  :func:`identify` finds the plant parameters whose
closed-loop simulation (the project's own :func:`~dcmotor_ros.core.simulate.simulate`, run with
the recorded gains) reproduces the recordings best in the least-squares sense::

    r = [(w_sim - w) / s_w, (i_sim - i) / s_i, (u_sim - u) / s_u]   over every tick and test

with each signal divided by its RMS over the recordings (``s_w``, ``s_i``, ``s_u``).  The voltage
command is part of the residual because in closed loop it carries the armature resistance: the
current loop hides ``Ra`` from the current and the velocity, not from the command it needs.

The free parameters are named fields of :class:`~dcmotor_ros.core.config.PlantParams`; a name
that is not a field (yet) is skipped and reported in :attr:`Identification.skipped`.  Strictly
positive fields are fitted as ``log(p / p0)`` (positive by construction, scale-free); fields
that may be 0 (friction) linearly in units of a positive scale, with a lower bound of 0; integer
fields (``command_delay``) by search over their values, one continuous fit per value.  The solver
is :func:`scipy.optimize.least_squares` (trust region reflective, bounds); its Jacobian is a
finite difference whose perturbed parameter sets are the plant variants of ONE batch simulation.

Uncertainty: ``cov = s^2 (J^T J)^-1`` at the solution, ``s^2`` the residual variance; the
95 % interval is ``theta +- t(0.975, dof) sqrt(cov_ii)`` in the fitted coordinate, mapped back
(so a log-fitted parameter's interval is positive and asymmetric).  It assumes white residuals:
model error that leaves structure in them makes the interval optimistic.

Fit % (MATLAB's ``compare``): ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``, of the velocity and
of the current of each recording; :func:`validate` computes it on recordings not fitted.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np
import scipy.optimize
import scipy.stats

from .config import ControllerParams, PlantParams, field_specs
from .errors import IdentificationError
from .plant import DiscretePlant
from .simulate import Scenario, simulate

__all__ = ['StepTest', 'FreeParameter', 'Estimate', 'Fit', 'Identification', 'identify',
           'validate', 'predict', 'fit_percent', 'free_parameters', 'DEFAULT_FREE',
           'SIGNALS']

#: What the issue asks to identify, in this order; names not in PlantParams are skipped.
DEFAULT_FREE = ('inertia', 'viscous_friction', 'coulomb_friction', 'breakaway_friction',
                'command_delay', 'armature_resistance', 'motor_constant')
#: The recorded signals the residual compares, in this order.
SIGNALS = ('velocity', 'current', 'voltage')
#: Scale of the fields that may be 0 (nominal 0 gives no scale): a typical magnitude.
_ZERO_SCALES = {'viscous_friction': 0.1, 'coulomb_friction': 1.0, 'breakaway_friction': 1.0}
#: Relative step of the finite-difference Jacobian in the fitted coordinate.
_STEP = 1e-5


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
        Fitted as ``log(p / scale)`` (strictly positive fields), else as ``p / scale``.
    lower : float
        Lower bound of a linearly fitted field (0 for friction).
    integer : bool
        An integer field (searched over its values, not fitted by the solver).

    """

    name: str
    scale: float
    log: bool = True
    lower: float = 0.0
    integer: bool = False

    def to_value(self, x: float) -> float:
        """Map the fitted coordinate to the parameter."""
        return self.scale * math.exp(x) if self.log else self.scale * x

    def to_x(self, value: float) -> float:
        """Map the parameter to the fitted coordinate."""
        return math.log(value / self.scale) if self.log else value / self.scale

    @property
    def x_lower(self) -> float:
        """Lower bound of the fitted coordinate."""
        return -np.inf if self.log else self.lower / self.scale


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
        if spec['type'] is int:
            free.append(FreeParameter(name, 1.0, log=False, integer=True,
                                      lower=spec['ge'] if spec['ge'] is not None else 0))
        elif spec['gt'] is not None and spec['gt'] >= 0.0:
            free.append(FreeParameter(name, float(value), log=True))
        else:
            lower = spec['ge'] if spec['ge'] is not None else -np.inf
            scale = abs(float(value)) or _ZERO_SCALES.get(name, 1.0)
            free.append(FreeParameter(name, scale, log=False, lower=lower))
    return free, skipped


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """
    Fit % as MATLAB's compare defines it: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    100 is a perfect fit, 0 no better than the mean of ``y``; it can be negative.  NaN when
    ``y`` is constant.

    Examples
    --------
    >>> fit_percent(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 1.0]))
    29.289321881345245

    """
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        return math.nan
    return 100.0 * (1.0 - float(np.linalg.norm(y - yhat)) / den)


@dataclasses.dataclass(frozen=True)
class Estimate:
    """One identified parameter: value, standard error and 95 % confidence interval."""

    name: str
    value: float
    nominal: float
    std: float
    ci95: tuple
    unit: str = ''


@dataclasses.dataclass(frozen=True)
class Fit:
    """Fit % of the velocity and of the current of one recording; ``fitted``: used in the fit."""

    name: str
    velocity: float
    current: float
    fitted: bool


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
        Name -> :class:`Estimate`, for every identified parameter (an integer one with std 0).
    fits : tuple of Fit
        Fit % of each recording fitted.
    skipped : dict
        Name -> reason, for requested parameters not identified.
    rms : float
        RMS of the normalized residual at the solution (0 for a perfect fit).
    scales : dict
        Signal -> the RMS each residual was divided by.
    nfev : int
        Simulations of the residual (each a batch of every recording).
    search : dict
        For an integer parameter searched: value -> final cost of the fit with it.
    message : str
        The solver's last message.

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
            'units': {k: e.unit for k, e in self.estimates.items()},
            'fit_percent': [{'name': f.name, 'velocity': num(f.velocity),
                             'current': num(f.current), 'fitted': f.fitted}
                            for f in self.fits],
            'skipped': dict(self.skipped), 'rms': num(self.rms),
            'scales': {k: num(v) for k, v in self.scales.items()}, 'nfev': self.nfev,
            'search': {k: {str(v): num(c) for v, c in d.items()}
                       for k, d in self.search.items()},
            'message': self.message,
            'params': dataclasses.asdict(self.params),
        }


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
    _check_tests(tests, result.params)
    return _fits(predict(result.params, tests), tests, False)


def _check_tests(tests: Sequence[StepTest], plant: PlantParams) -> None:
    if not tests:
        raise IdentificationError('no recordings to identify from')
    for t in tests:
        if abs(t.controller.dt - plant.dt) > 1e-12 * plant.dt:
            raise IdentificationError(f'{t.name or "recording"}: sampled at '
                                      f'{t.controller.rate_hz:g} Hz, the plant at '
                                      f'{plant.rate_hz:g} Hz')


class _Problem:
    """The residual of one fit (integer fields fixed) and its finite-difference Jacobian."""

    def __init__(self, tests: Sequence[StepTest], base: PlantParams,
                 free: Sequence[FreeParameter], scales: dict,
                 progress: Callable[[int, float], None] | None) -> None:
        self.tests = tests
        self.base = base
        self.free = free
        self.weights = np.array([1.0 / scales[s] for s in SIGNALS])
        self.measured = np.concatenate([
            (np.stack([t.signal(s) for s in SIGNALS]) * self.weights[:, None]).ravel()
            for t in tests])
        self.progress = progress
        self.nfev = 0
        self.lower = np.array([f.x_lower for f in free])

    def params(self, x: np.ndarray) -> PlantParams:
        changes = {f.name: f.to_value(float(v)) for f, v in zip(self.free, x)}
        if 'breakaway_friction' in changes:
            # The rule of the field: breakaway >= Coulomb friction (0 meaning equal): a fit
            # below it is the same friction as breakaway = Coulomb.
            coulomb = changes.get('coulomb_friction', getattr(self.base, 'coulomb_friction', 0))
            changes['breakaway_friction'] = max(changes['breakaway_friction'], coulomb)
        try:
            return dataclasses.replace(self.base, **changes)
        except ValueError as exc:
            raise IdentificationError(f'the fit left the physical range: {exc}') from None

    def residuals(self, sets: list[PlantParams]) -> np.ndarray:
        """Residual vectors of each parameter set, shape (S, n)."""
        sim = predict(sets, self.tests)
        r = np.concatenate([(s * self.weights[None, :, None]).reshape(len(sets), -1)
                            for s in sim], axis=1)
        return r - self.measured[None, :]

    def fun(self, x: np.ndarray) -> np.ndarray:
        r = self.residuals([self.params(x)])[0]
        self.nfev += 1
        if self.progress is not None:
            self.progress(self.nfev, 0.5 * float(r @ r))
        return r

    def jac(self, x: np.ndarray) -> np.ndarray:
        """Central differences (forward at a lower bound), all sets in one batch call."""
        sets, plan = [], []
        for j, f in enumerate(self.free):
            h = _STEP * max(1.0, abs(x[j]))
            xp = x.copy()
            xp[j] += h
            sets.append(self.params(xp))
            if x[j] - h >= self.lower[j]:
                xm = x.copy()
                xm[j] -= h
                sets.append(self.params(xm))
                plan.append((j, h, True))
            else:
                plan.append((j, h, False))
        needs_base = any(not central for _, _, central in plan)
        if needs_base:
            sets.append(self.params(x))
        r = self.residuals(sets)
        J = np.empty((r.shape[1], len(self.free)))
        k = 0
        for j, h, central in plan:
            if central:
                J[:, j] = (r[k] - r[k + 1]) / (2.0 * h)
                k += 2
            else:
                J[:, j] = (r[k] - r[-1]) / h
                k += 1
        return J


def _scales(tests: Sequence[StepTest]) -> dict:
    out = {}
    for s in SIGNALS:
        y = np.concatenate([t.signal(s) for t in tests])
        rms = float(np.sqrt(np.mean(y * y)))
        out[s] = rms if rms > 0.0 else 1.0
    return out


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
        Residual evaluations allowed per continuous fit.
    progress : callable, optional
        Called as ``progress(nfev, cost)`` after every residual evaluation.

    Returns
    -------
    Identification

    Raises
    ------
    IdentificationError
        When there are no recordings, they do not match the plant's rate, nothing is left to
        fit, or the solver leaves the physical range.

    Examples
    --------
    >>> truth = PlantParams(inertia=2.5, armature_resistance=0.012)
    >>> rec = StepTest.simulated(truth, ControllerParams(), PAPER_GAINS['itae'], Scenario())
    >>> result = identify([rec], free=['inertia', 'armature_resistance'])
    >>> round(result.identified['inertia'], 3)
    2.5

    """
    nominal = nominal if nominal is not None else PlantParams()
    tests = list(tests)
    _check_tests(tests, nominal)
    params, skipped = free_parameters(list(free), nominal)
    cont = [f for f in params if not f.integer]
    ints = [f for f in params if f.integer]
    if not params:
        raise IdentificationError('nothing to identify: none of '
                                  f'{", ".join(free) or "()"} is a PlantParams field')
    if len(ints) > 1:
        raise IdentificationError(f'one integer parameter at a time, got '
                                  f'{[f.name for f in ints]}')
    scales = _scales(tests)
    candidates = [None] if not ints else [int(d) for d in delays]
    if ints and not candidates:
        raise IdentificationError(f'{ints[0].name}: no values to search (delays is empty)')
    best = None
    search: dict = {}
    nfev = 0
    for d in candidates:
        base = nominal if d is None else dataclasses.replace(nominal, **{ints[0].name: d})
        prob = _Problem(tests, base, cont, scales, progress)
        x0 = np.array([max(f.to_x(getattr(nominal, f.name)), f.x_lower) for f in cont])
        if cont:
            sol = scipy.optimize.least_squares(
                prob.fun, x0, jac=prob.jac, bounds=(prob.lower, np.inf), method='trf',
                x_scale=1.0, ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=max_nfev)
            x, r, message = sol.x, sol.fun, sol.message
        else:
            x, r, message = x0, prob.fun(x0), 'integer search only'
        nfev += prob.nfev
        cost = 0.5 * float(r @ r)
        if d is not None:
            search[d] = cost
        if best is None or cost < best[0]:
            best = (cost, d, x, r, prob, message)
    cost, d, x, r, prob, message = best
    estimates = _estimates(prob, x, r, nominal)
    if d is not None:
        f = ints[0]
        estimates[f.name] = Estimate(f.name, d, getattr(nominal, f.name), 0.0, (d, d),
                                     field_specs(PlantParams)[f.name]['unit'])
    plant = prob.params(x) if cont else prob.base
    sim = predict(plant, tests)
    return Identification(params=plant, nominal=nominal, estimates=estimates,
                          fits=_fits(sim, tests, True), skipped=skipped,
                          rms=math.sqrt(2.0 * cost / max(r.size, 1)), scales=scales,
                          nfev=nfev, search={ints[0].name: search} if ints else {},
                          message=str(message))


def _estimates(prob: _Problem, x: np.ndarray, r: np.ndarray, nominal: PlantParams) -> dict:
    """Values, standard errors and 95 % intervals from the Jacobian at the solution."""
    out = {}
    if not prob.free:
        return out
    J = prob.jac(x)
    dof = max(r.size - x.size, 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    q = float(scipy.stats.t.ppf(0.975, dof))
    units = field_specs(PlantParams)
    for j, f in enumerate(prob.free):
        sx = math.sqrt(max(float(cov[j, j]), 0.0))
        value = f.to_value(float(x[j]))
        if f.log:
            std = value * sx
            ci = (f.to_value(x[j] - q * sx), f.to_value(x[j] + q * sx))
        else:
            std = f.scale * sx
            ci = (value - q * std, value + q * std)
        out[f.name] = Estimate(f.name, value, float(getattr(nominal, f.name)), std, ci,
                               units[f.name]['unit'])
    return out
