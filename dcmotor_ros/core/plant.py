# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The drive of the seed paper: H-bridge, armature, inertia, current sensor and tacho.

Continuous-time state ``x = [v_c, i_a, w, theta, i_m, w_m]`` (converter voltage, armature
current, shaft velocity and angle, measured current and velocity, SI units), inputs
``[u, T_load]``.  The model is discretized exactly at the sample period with a zero-order hold
(matrix exponential), so the samples equal the continuous-time response for an input held over
each period.  The nonlinear effects of a rig that is not the model (:class:`PlantParams`:
command delay, dead zone, overcurrent trip, winding heating, Stribeck friction with sticking)
enter that exact linear step as inputs held over the period, so the matrices stay the nominal
ones and, with every effect at its default, the step is the linear one bit for bit.
:func:`plant_output` adds seeded sensor noise, saturation and quantization.  Extra state rows
(temperature, trip counters and latch, delay FIFO) exist only when a variant needs them
(:attr:`DiscretePlant.n_states`).  The equations: docs/controller.md (Plant); the effects, in
the order one period runs them: docs/rigs.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import numba
import numpy as np
import scipy.linalg

from .config import PlantParams
from .errors import ConfigError

__all__ = ['N_STATES', 'STATE_NAMES', 'AUX_STATE_NAMES', 'continuous', 'discretize',
           'check_discrete', 'DiscretePlant', 'SensorNoise', 'plant_output', 'plant_step']

STATE_NAMES = ('converter_voltage', 'armature_current', 'velocity', 'position',
               'measured_current', 'measured_velocity')
N_STATES = len(STATE_NAMES)
_VC, _IA, _W, _TH, _IM, _WM = range(N_STATES)
#: Auxiliary state rows after the six linear ones (then the delay FIFO, oldest first).
AUX_STATE_NAMES = ('temperature_rise', 'overcurrent_periods', 'tripped', 'trips')
_DT, _CNT, _TRIPPED, _TRIPS = range(N_STATES, N_STATES + len(AUX_STATE_NAMES))
_FIFO = N_STATES + len(AUX_STATE_NAMES)

# Columns of the packed rows of the nonlinear effects and sensors, one row per plant variant.
(_UMAX, _DZ, _DELAY, _TC, _TBRK, _WS, _K, _RA, _ALPHA, _RTH, _ETH, _TRIP, _NTRIP, _KT, _KS,
 _SW, _SI, _FS, _LSB, _CMIN, _CMAX) = range(21)
_N_PACKED = 21


def continuous(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """
    Continuous-time state-space matrices of the drive.

    Returns
    -------
    A : ndarray, shape (6, 6)
    B : ndarray, shape (6, 2)
        Columns: converter control input u (V, before saturation is not modelled here) and
        load torque (N m).

    """
    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, 2))
    A[_VC, _VC] = -1.0 / p.converter_time_constant
    B[_VC, 0] = p.converter_gain / p.converter_time_constant
    A[_IA, _VC] = 1.0 / p.armature_inductance
    A[_IA, _IA] = -p.armature_resistance / p.armature_inductance
    A[_IA, _W] = -p.motor_constant / p.armature_inductance
    A[_W, _IA] = p.motor_constant / p.inertia
    A[_W, _W] = -p.viscous_friction / p.inertia
    B[_W, 1] = -1.0 / p.inertia
    A[_TH, _W] = 1.0
    A[_IM, _IA] = 1.0 / p.current_sensor_time_constant
    A[_IM, _IM] = -1.0 / p.current_sensor_time_constant
    A[_WM, _W] = 1.0 / p.tacho_time_constant
    A[_WM, _WM] = -1.0 / p.tacho_time_constant
    return A, B


def discretize(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """
    Exact zero-order-hold discretization at ``p.dt``.

    Returns
    -------
    Ad : ndarray, shape (6, 6)
    Bd : ndarray, shape (6, 2)
        ``x[k+1] = Ad @ x[k] + Bd @ [u[k], T_load[k]]``.

    Examples
    --------
    >>> Ad, Bd = discretize(PlantParams())
    >>> Ad.shape, Bd.shape
    ((6, 6), (6, 2))

    """
    Ad, Bd = _discretize(p)
    return Ad.copy(), Bd.copy()


class _Linear(NamedTuple):
    """The fields of a plant that :func:`continuous` reads, and its rate: the cache key."""

    converter_time_constant: float
    converter_gain: float
    armature_inductance: float
    armature_resistance: float
    motor_constant: float
    inertia: float
    viscous_friction: float
    current_sensor_time_constant: float
    tacho_time_constant: float
    rate_hz: float

    @property
    def dt(self) -> float:
        """Sample period in seconds (as :attr:`PlantParams.dt`)."""
        return 1.0 / self.rate_hz

    @classmethod
    def of(cls, p: PlantParams) -> '_Linear':
        return cls(*(getattr(p, name) for name in cls._fields))


# The discretizations are cached by the linear part of a plant only: parameter sets that
# differ in friction, delay, dead zone, sensors or protection (an identification's Jacobian
# columns, the variants of a robust tuning) share one matrix exponential.

def _discretize(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """Discretize once per distinct linear part (the arrays are shared: do not modify)."""
    return _discretize_linear(_Linear.of(p))


def _discretize_effects(p: PlantParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return :func:`_effects_linear` of ``p``'s linear part (shared arrays)."""
    return _effects_linear(_Linear.of(p))


@functools.lru_cache(maxsize=256)
def _discretize_linear(p: _Linear) -> tuple[np.ndarray, np.ndarray]:
    A, B = continuous(p)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * p.dt)
    return E[:n, :n].copy(), E[:n, n:].copy()


@functools.lru_cache(maxsize=256)
def _effects_linear(p: _Linear) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the disturbance column and the stuck-shaft discretization of ``p``.

    The armature voltage disturbance column ``bv`` (6,) comes from its own augmented matrix
    exponential, so that ``Ad`` and ``Bd`` are exactly those of :func:`discretize`.  The stuck
    discretization ``(Sd (6, 6), Sb (6, 3))`` has the velocity and position rows frozen: they are
    set to identity rows and zero inputs after the exponential, so that a stuck shaft stays
    exactly where it is.
    """
    A, B = continuous(p)
    n = A.shape[0]
    bv = np.zeros(n)
    bv[_IA] = 1.0 / p.armature_inductance
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = bv
    col = scipy.linalg.expm(M * p.dt)[:n, n].copy()
    As, Bs = A.copy(), np.column_stack([B, bv])
    As[[_W, _TH], :] = 0.0
    Bs[[_W, _TH], :] = 0.0
    M = np.zeros((n + 3, n + 3))
    M[:n, :n] = As
    M[:n, n:] = Bs
    E = scipy.linalg.expm(M * p.dt)
    Sd, Sb = E[:n, :n].copy(), E[:n, n:].copy()
    for row in (_W, _TH):
        Sd[row, :] = 0.0
        Sd[row, row] = 1.0
        Sb[row, :] = 0.0
    return col, Sd, Sb


def _pack(p: PlantParams) -> np.ndarray:
    """Pack the effects and sensors of one variant into the row the compiled step reads."""
    q = np.zeros(_N_PACKED)
    q[_UMAX] = p.input_limit
    q[_DZ] = p.converter_dead_zone
    q[_DELAY] = p.command_delay
    q[_TC] = p.coulomb_friction
    q[_TBRK] = p.breakaway
    q[_WS] = p.stribeck_velocity
    q[_K] = p.motor_constant
    q[_RA] = p.armature_resistance
    q[_ALPHA] = p.resistance_temperature_coefficient
    q[_RTH] = p.thermal_resistance
    q[_ETH] = math.exp(-p.dt / p.thermal_time_constant)
    q[_TRIP] = p.overcurrent_trip
    q[_NTRIP] = max(1, math.ceil(p.overcurrent_trip_time / p.dt - 1e-9))
    q[_KT] = p.tacho_gain
    q[_KS] = p.current_sensor_gain
    q[_SW] = p.velocity_noise_std
    q[_SI] = p.current_noise_std
    q[_FS] = p.sensor_full_scale
    if p.adc_bits > 0:
        q[_LSB] = 2.0 * p.sensor_full_scale / 2.0 ** p.adc_bits
        q[_CMIN] = -2.0 ** (p.adc_bits - 1)
        q[_CMAX] = 2.0 ** (p.adc_bits - 1) - 1.0
    return q


def _aux_states(p: PlantParams) -> int:
    """Return the state rows ``p`` needs: 6, or 10 + its delay when an effect keeps state."""
    if p.thermal_resistance > 0.0 or p.overcurrent_trip > 0.0 or p.command_delay > 0:
        return _FIFO + p.command_delay
    return N_STATES


class SensorNoise:
    """
    The seeded sensor noise of one plant variant: standard normals, two per tick.

    Tick k draws ``(z_velocity, z_current)`` in this order from
    ``numpy.random.default_rng(noise_seed)``, and only when the variant has noise
    (``velocity_noise_std > 0`` or ``current_noise_std > 0``); the measurement adds
    ``std * z``.  :func:`~dcmotor_ros.core.simulate.simulate` takes :meth:`block` of the horizon,
    the ``motor_sim`` node :meth:`next` once per tick: the same numbers in the same order.
    """

    def __init__(self, p: PlantParams) -> None:
        self.active = p.velocity_noise_std > 0.0 or p.current_noise_std > 0.0
        self._rng = np.random.default_rng(p.noise_seed)
        self._zero = np.zeros(2)

    def next(self) -> np.ndarray:
        """Return the two standard normals of the next tick, shape (2,) (zeros if inactive)."""
        return self._rng.standard_normal(2) if self.active else self._zero

    def block(self, ticks: int) -> np.ndarray:
        """Return the standard normals of the next ``ticks`` ticks, shape (ticks, 2)."""
        if not self.active:
            return np.zeros((ticks, 2))
        return self._rng.standard_normal((ticks, 2))


#: Slack on the unit circle: the position integrator's eigenvalue is exactly 1.
STABILITY_SLACK = 1e-9


def check_discrete(Ad: np.ndarray, Bd: np.ndarray) -> str | None:
    """
    Say why discretized matrices are not a physical drive, or return None.

    A passive drive neither creates energy nor loses its numbers: every entry must be finite
    and every eigenvalue of ``Ad`` inside the unit circle, up to ``STABILITY_SLACK`` (the
    position integrator sits on it).

    Examples
    --------
    >>> check_discrete(*discretize(PlantParams())) is None
    True
    >>> check_discrete(2 * np.eye(6), np.zeros((6, 2)))
    'unstable: spectral radius 2 > 1'

    """
    if not (np.isfinite(Ad).all() and np.isfinite(Bd).all()):
        return 'not finite'
    radius = float(np.max(np.abs(np.linalg.eigvals(Ad))))
    if radius > 1.0 + STABILITY_SLACK:
        return f'unstable: spectral radius {radius:g} > 1'
    return None


def _defect(p: PlantParams) -> str | None:
    """:func:`check_discrete` of ``p``'s discretization, once per distinct linear part."""
    return _defect_linear(_Linear.of(p))


@functools.lru_cache(maxsize=256)
def _defect_linear(p: _Linear) -> str | None:
    return check_discrete(*_discretize_linear(p))


@dataclasses.dataclass(frozen=True)
class DiscretePlant:
    """
    One or more plant variants, discretized, stacked for the batch kernels.

    Attributes
    ----------
    Ad : ndarray, shape (V, 6, 6)
    Bd : ndarray, shape (V, 6, 2)
        The exact linear step of :func:`discretize`, columns u and T_load.
    u_max : ndarray, shape (V,)
        Converter input saturation of each variant, V.
    dt : float
        Common sample period, s.
    params : tuple of PlantParams
    Bx : ndarray, shape (V, 6, 3)
        ``Bd`` and the armature voltage disturbance column.
    Sd, Sb : ndarray, shapes (V, 6, 6) and (V, 6, 3)
        The stuck-shaft discretization (velocity and position frozen).
    Q : ndarray, shape (V, 21)
        Packed effects and sensors of each variant.
    n_states : int
        State rows: 6, or 10 + the longest delay when a variant has heating, a trip or a delay.

    """

    Ad: np.ndarray
    Bd: np.ndarray
    u_max: np.ndarray
    dt: float
    params: tuple
    Bx: np.ndarray
    Sd: np.ndarray
    Sb: np.ndarray
    Q: np.ndarray
    n_states: int

    @classmethod
    def from_params(cls, *params: PlantParams) -> 'DiscretePlant':
        """Discretize one or more plant variants; they must share the sample rate."""
        if not params:
            raise ValueError('at least one PlantParams is needed')
        rates = {p.rate_hz for p in params}
        if len(rates) != 1:
            raise ValueError(f'plant variants must share rate_hz, got {sorted(rates)}')
        for p in params:
            why = _defect(p)
            if why is not None:
                raise ConfigError(f'plant discretized at {p.rate_hz:g} Hz is {why}: {p}')
        mats = [_discretize(p) for p in params]  # stacked into new arrays below: no copies
        extra = [_discretize_effects(p) for p in params]
        Bd = np.ascontiguousarray([m[1] for m in mats])
        return cls(Ad=np.ascontiguousarray([m[0] for m in mats]), Bd=Bd,
                   u_max=np.array([p.input_limit for p in params]),
                   dt=params[0].dt, params=tuple(params),
                   Bx=np.ascontiguousarray(np.concatenate(
                       [Bd, np.array([e[0] for e in extra])[:, :, None]], axis=2)),
                   Sd=np.ascontiguousarray([e[1] for e in extra]),
                   Sb=np.ascontiguousarray([e[2] for e in extra]),
                   Q=np.ascontiguousarray([_pack(p) for p in params]),
                   n_states=max(_aux_states(p) for p in params))

    def rest(self, n: int = 1) -> np.ndarray:
        """Return n states at rest, at ambient temperature, without fault; (n, n_states)."""
        return np.zeros((n, self.n_states))

    def resize(self, X: np.ndarray) -> np.ndarray:
        """Return states ``X`` of another plant as states of this one (common rows kept)."""
        out = self.rest(X.shape[0])
        w = min(X.shape[1], self.n_states)
        out[:, :w] = X[:, :w]
        return out

    def reset(self, X: np.ndarray) -> None:
        """Put states ``X`` back at rest in place: motion, temperature, fault, FIFO; trips kept."""
        trips = self.trips(X).astype(float)
        X[:] = 0.0
        if X.shape[1] > _TRIPS:
            X[:, _TRIPS] = trips

    def clear_fault(self, X: np.ndarray) -> None:
        """Re-enable tripped bridges of states ``X`` in place (the overcurrent count restarts)."""
        if X.shape[1] > _TRIPPED:
            X[:, _CNT] = 0.0
            X[:, _TRIPPED] = 0.0

    def tripped(self, X: np.ndarray) -> np.ndarray:
        """Return whether each bridge of states ``X`` (N, n_states) is tripped, shape (N,)."""
        if X.shape[1] <= _TRIPPED:
            return np.zeros(X.shape[0], dtype=bool)
        return X[:, _TRIPPED] != 0.0

    def trips(self, X: np.ndarray) -> np.ndarray:
        """Return how many times each bridge of states ``X`` tripped, shape (N,) of int."""
        if X.shape[1] <= _TRIPS:
            return np.zeros(X.shape[0], dtype=np.int64)
        return X[:, _TRIPS].astype(np.int64)

    def temperature(self, X: np.ndarray, variant: int = 0) -> np.ndarray:
        """Return the winding temperature of states ``X`` (N, n_states), degC, shape (N,)."""
        ambient = self.params[variant].ambient_temperature
        if X.shape[1] <= _DT:
            return np.full(X.shape[0], ambient)
        return ambient + X[:, _DT]

    def current_range(self, variant: int = 0) -> tuple[float, float]:
        """
        Return the lowest and highest measured current the sensor can give, A.

        A measurement equal to either is at the sensor's full scale; (-inf, inf) without
        saturation.
        """
        q = self.Q[variant]
        if q[_FS] <= 0.0:
            return -math.inf, math.inf
        if q[_LSB] > 0.0:
            return q[_CMIN] * q[_LSB] / q[_KS], q[_CMAX] * q[_LSB] / q[_KS]
        return -q[_FS] / q[_KS], q[_FS] / q[_KS]

    def torque(self, x: np.ndarray, variant: int = 0) -> np.ndarray:
        """Electromagnetic torque K * i_a, N m, of states ``x`` (..., n_states)."""
        return self.params[variant].motor_constant * x[..., _IA]


# The per-sample functions allocate nothing and are compiled without numba's reference counting
# (_nrt=False): IR-inlined into the batch loop (inline='always'), their branches would otherwise
# keep an atomic incref/decref of every array argument per sample, which triples the cost of the
# ideal plant.
@numba.njit(cache=True, _nrt=False)
def _sensor(value: float, gain: float, q: np.ndarray) -> float:
    """Saturate and quantize one measurement (engineering units) in sensor volts."""
    v = value * gain
    lsb = q[_LSB]
    if lsb > 0.0:
        code = min(max(math.floor(v / lsb + 0.5), q[_CMIN]), q[_CMAX])
        return code * lsb / gain
    if abs(v) > q[_FS]:
        return math.copysign(q[_FS], v) / gain
    return value


@numba.njit(cache=True, _nrt=False)
def _measure(x: np.ndarray, q: np.ndarray, z_w: float, z_i: float) -> tuple[float, float]:
    """Measured velocity (rad/s) and current (A) of one state, with noise ``std * z``."""
    w_m = x[_WM]
    i_m = x[_IM]
    if q[_SW] > 0.0:
        w_m += q[_SW] * z_w
    if q[_SI] > 0.0:
        i_m += q[_SI] * z_i
    if q[_FS] > 0.0:
        w_m = _sensor(w_m, q[_KT], q)
        i_m = _sensor(i_m, q[_KS], q)
    return w_m, i_m


@numba.njit(cache=True, _nrt=False)
def _linear(a: np.ndarray, b: np.ndarray, x: np.ndarray, u: float, torque: float,
            volts: float, tmp: np.ndarray) -> None:
    """Exact linear step of the six linear states in place, inputs held over the period."""
    for i in range(N_STATES):
        acc = b[i, 0] * u + b[i, 1] * torque + b[i, 2] * volts
        for j in range(N_STATES):
            acc += a[i, j] * x[j]
        tmp[i] = acc
    for i in range(N_STATES):
        x[i] = tmp[i]


@numba.njit(cache=True, _nrt=False)
def _step(Ad: np.ndarray, Bx: np.ndarray, Sd: np.ndarray, Sb: np.ndarray, q: np.ndarray,
          x: np.ndarray, u: float, load: float, tmp: np.ndarray) -> float:
    """Advance one state vector by one period in place (``tmp``: scratch); return sat(u)."""
    u_max = q[_UMAX]
    us = min(max(u, -u_max), u_max)
    ua = us
    d = int(q[_DELAY])
    if d > 0:
        ua = x[_FIFO]
        for j in range(d - 1):
            x[_FIFO + j] = x[_FIFO + j + 1]
        x[_FIFO + d - 1] = us
    dz = q[_DZ]
    if dz > 0.0:
        ua = 0.0 if abs(ua) <= dz else ua - math.copysign(dz, ua)
    i0 = x[_IA]
    if q[_TRIP] > 0.0:
        x[_CNT] = x[_CNT] + 1.0 if abs(i0) > q[_TRIP] else 0.0
        if x[_TRIPPED] == 0.0 and x[_CNT] >= q[_NTRIP]:
            x[_TRIPPED] = 1.0
            x[_TRIPS] += 1.0
        if x[_TRIPPED] != 0.0:
            ua = 0.0
    volts = 0.0
    if q[_RTH] > 0.0:
        rise = x[_DT]
        ra_t = q[_RA] * (1.0 + q[_ALPHA] * rise)
        volts = -(ra_t - q[_RA]) * i0
        x[_DT] = q[_ETH] * rise + (1.0 - q[_ETH]) * q[_RTH] * i0 * i0 * ra_t
    t_brk = q[_TBRK]
    if t_brk <= 0.0:
        _linear(Ad, Bx, x, ua, load, volts, tmp)
        return us
    direction = 0.0
    w0 = x[_W]
    if w0 == 0.0:
        drive = q[_K] * i0 - load
        if abs(drive) <= t_brk:  # stuck: velocity and position frozen, exactly
            _linear(Sd, Sb, x, ua, load, volts, tmp)
            return us
        direction = 1.0 if drive > 0.0 else -1.0
        friction = direction * t_brk
    else:
        direction = 1.0 if w0 > 0.0 else -1.0
        r = w0 / q[_WS]
        friction = direction * (q[_TC] + (t_brk - q[_TC]) * math.exp(-r * r))
    _linear(Ad, Bx, x, ua, load + friction, volts, tmp)
    if x[_W] * direction <= 0.0:  # reached or crossed zero: stop, unless the drive reverses it
        drive = q[_K] * x[_IA] - load
        if not (drive * direction < 0.0 and abs(drive) > t_brk):
            x[_W] = 0.0
    return us


@numba.njit(cache=True)
def _output_batch(X: np.ndarray, Q: np.ndarray, variant: np.ndarray, Z: np.ndarray,
                  out: np.ndarray) -> None:
    for n in range(X.shape[0]):
        out[n, 0], out[n, 1] = _measure(X[n], Q[variant[n]], Z[n, 0], Z[n, 1])


@numba.njit(cache=True)
def _step_batch(Ad: np.ndarray, Bx: np.ndarray, Sd: np.ndarray, Sb: np.ndarray, Q: np.ndarray,
                variant: np.ndarray, X: np.ndarray, u: np.ndarray, load: np.ndarray,
                applied: np.ndarray) -> None:
    tmp = np.empty(N_STATES)
    for n in range(X.shape[0]):
        v = variant[n]
        applied[n] = _step(Ad[v], Bx[v], Sd[v], Sb[v], Q[v], X[n], u[n], load[n], tmp)


def _variants(n: int, variant: np.ndarray | None) -> np.ndarray:
    if variant is None:
        return np.zeros(n, dtype=np.int64)
    return np.ascontiguousarray(variant, dtype=np.int64)


def plant_output(X: np.ndarray, plant: DiscretePlant | None = None,
                 noise: np.ndarray | None = None,
                 variant: np.ndarray | None = None) -> np.ndarray:
    """
    Measurements of a batch of plant states.

    Parameters
    ----------
    X : ndarray, shape (N, n_states)
        Plant states.
    plant : DiscretePlant, optional
        Its sensors (noise, saturation, quantization); default: ideal sensors (the states).
    noise : ndarray, shape (N, 2), optional
        Standard normals of this tick for velocity and current (:meth:`SensorNoise.next`);
        default: none.
    variant : ndarray of int, shape (N,), optional
        Plant variant of each row (default: variant 0).

    Returns
    -------
    ndarray, shape (N, 2)
        Tacho-measured velocity (rad/s) and sensor-measured current (A).

    """
    n = X.shape[0]
    out = np.empty((n, 2))
    Q = plant.Q if plant is not None else _pack(PlantParams())[None, :]
    Z = np.zeros((n, 2)) if noise is None else np.ascontiguousarray(
        np.broadcast_to(np.asarray(noise, dtype=float), (n, 2)))
    _output_batch(np.ascontiguousarray(X), Q, _variants(n, variant), Z, out)
    return out


def plant_step(plant: DiscretePlant, X: np.ndarray, u: np.ndarray, load: np.ndarray,
               variant: np.ndarray | None = None) -> np.ndarray:
    """
    Advance a batch of plant states by one period, in place.

    This is the same compiled step that :func:`~dcmotor_ros.core.simulate.simulate` runs for
    every sample; the ``motor_sim`` node calls it with N = 1.

    Parameters
    ----------
    plant : DiscretePlant
        The discretized plant variants.
    X : ndarray, shape (N, plant.n_states), C-contiguous float64
        States at tick k, overwritten with the states at tick k + 1 (:meth:`DiscretePlant.rest`
        gives states at rest).
    u : ndarray, shape (N,)
        Converter command of tick k, V (saturated to +-input_limit, then delayed, dead zone,
        trip; docs/rigs.md).
    load : ndarray, shape (N,)
        Load torque held over the period, N m.
    variant : ndarray of int, shape (N,), optional
        Plant variant of each row (default: variant 0).

    Returns
    -------
    ndarray, shape (N,)
        The command of tick k after the input saturation, V.

    """
    n = X.shape[0]
    if X.ndim != 2 or X.shape[1] < plant.n_states or not X.flags.c_contiguous:
        raise ValueError(f'X must be C-contiguous of shape (N, {plant.n_states}), got '
                         f'{X.shape}')
    applied = np.empty(n)
    _step_batch(plant.Ad, plant.Bx, plant.Sd, plant.Sb, plant.Q, _variants(n, variant), X,
                np.ascontiguousarray(u, dtype=float), np.ascontiguousarray(load, dtype=float),
                applied)
    return applied
