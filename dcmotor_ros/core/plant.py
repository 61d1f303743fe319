# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The drive of the seed paper: H-bridge, armature, inertia, current sensor and tacho.

Continuous-time model (SI units), state ``x = [v_c, i_a, w, theta, i_m, w_m]``::

    dv_c/dt  = (Kc * sat(u) - v_c) / tau_c        H-bridge (averaged), u in V, |u| <= u_max
    di_a/dt  = (v_c - Ra * i_a - K * w) / La      armature
    dw/dt    = (K * i_a - b * w - T_load) / J     inertia
    dtheta/dt = w
    di_m/dt  = (i_a - i_m) / tau_i                current sensor, i_m in A (sensor V / Ks)
    dw_m/dt  = (w - w_m) / tau_w                  tacho, w_m in rad/s (tacho V / Kt)

with inputs ``[u, T_load]``.  The sensors' gains are applied where volts are needed (in the
controller); their states are kept in engineering units so the published measurements are the
states themselves.

The model is discretized exactly at the sample period ``dt`` with a zero-order hold (matrix
exponential of the augmented matrix), so the samples equal the continuous-time response for an
input held over each period.
"""

from __future__ import annotations

import dataclasses
import functools

import numba
import numpy as np
import scipy.linalg

from .config import PlantParams
from .errors import ConfigError

__all__ = ['N_STATES', 'STATE_NAMES', 'continuous', 'discretize', 'check_discrete',
           'DiscretePlant', 'plant_output', 'plant_step']

STATE_NAMES = ('converter_voltage', 'armature_current', 'velocity', 'position',
               'measured_current', 'measured_velocity')
N_STATES = len(STATE_NAMES)
_VC, _IA, _W, _TH, _IM, _WM = range(N_STATES)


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


@functools.lru_cache(maxsize=64)
def _discretize(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """Discretize once per distinct (frozen, hashable) parameter set."""
    A, B = continuous(p)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * p.dt)
    return E[:n, :n].copy(), E[:n, n:].copy()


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


@dataclasses.dataclass(frozen=True)
class DiscretePlant:
    """
    One or more plant variants, discretized, stacked for the batch kernels.

    Attributes
    ----------
    Ad : ndarray, shape (V, 6, 6)
    Bd : ndarray, shape (V, 6, 2)
    u_max : ndarray, shape (V,)
        Converter input saturation of each variant, V.
    dt : float
        Common sample period, s.
    params : tuple of PlantParams

    """

    Ad: np.ndarray
    Bd: np.ndarray
    u_max: np.ndarray
    dt: float
    params: tuple

    @classmethod
    def from_params(cls, *params: PlantParams) -> 'DiscretePlant':
        """Discretize one or more plant variants; they must share the sample rate."""
        if not params:
            raise ValueError('at least one PlantParams is needed')
        rates = {p.rate_hz for p in params}
        if len(rates) != 1:
            raise ValueError(f'plant variants must share rate_hz, got {sorted(rates)}')
        mats = [discretize(p) for p in params]
        for p, (Ad, Bd) in zip(params, mats):
            why = check_discrete(Ad, Bd)
            if why is not None:
                raise ConfigError(f'plant discretized at {p.rate_hz:g} Hz is {why}: {p}')
        return cls(Ad=np.ascontiguousarray([m[0] for m in mats]),
                   Bd=np.ascontiguousarray([m[1] for m in mats]),
                   u_max=np.array([p.input_limit for p in params]),
                   dt=params[0].dt, params=tuple(params))

    def torque(self, x: np.ndarray, variant: int = 0) -> np.ndarray:
        """Electromagnetic torque K * i_a, N m, of states ``x`` (..., 6)."""
        return self.params[variant].motor_constant * x[..., _IA]


@numba.njit(cache=True, inline='always')
def _output(x: np.ndarray) -> tuple[float, float]:
    """Measured velocity (rad/s) and measured current (A) of one state vector."""
    return x[_WM], x[_IM]


@numba.njit(cache=True, inline='always')
def _step(Ad: np.ndarray, Bd: np.ndarray, u_max: float, x: np.ndarray, u: float,
          load: float, tmp: np.ndarray) -> float:
    """Advance one state vector by one period in place (``tmp``: scratch); return applied u."""
    ua = min(max(u, -u_max), u_max)
    n = x.shape[0]
    for i in range(n):
        acc = Bd[i, 0] * ua + Bd[i, 1] * load
        for j in range(n):
            acc += Ad[i, j] * x[j]
        tmp[i] = acc
    for i in range(n):
        x[i] = tmp[i]
    return ua


@numba.njit(cache=True)
def _output_batch(X: np.ndarray, out: np.ndarray) -> None:
    for n in range(X.shape[0]):
        out[n, 0], out[n, 1] = _output(X[n])


@numba.njit(cache=True)
def _step_batch(Ad: np.ndarray, Bd: np.ndarray, u_max: np.ndarray, variant: np.ndarray,
                X: np.ndarray, u: np.ndarray, load: np.ndarray, applied: np.ndarray) -> None:
    tmp = np.empty(X.shape[1])
    for n in range(X.shape[0]):
        v = variant[n]
        applied[n] = _step(Ad[v], Bd[v], u_max[v], X[n], u[n], load[n], tmp)


def plant_output(X: np.ndarray) -> np.ndarray:
    """
    Measurements of a batch of plant states.

    Parameters
    ----------
    X : ndarray, shape (N, 6)
        Plant states.

    Returns
    -------
    ndarray, shape (N, 2)
        Tacho-measured velocity (rad/s) and sensor-measured current (A).

    """
    out = np.empty((X.shape[0], 2))
    _output_batch(X, out)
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
    X : ndarray, shape (N, 6), C-contiguous float64
        States at tick k, overwritten with the states at tick k + 1.
    u : ndarray, shape (N,)
        Converter control input held over the period, V (saturated to +-input_limit).
    load : ndarray, shape (N,)
        Load torque held over the period, N m.
    variant : ndarray of int, shape (N,), optional
        Plant variant of each row (default: variant 0).

    Returns
    -------
    ndarray, shape (N,)
        The applied (saturated) converter input, V.

    """
    n = X.shape[0]
    if variant is None:
        variant = np.zeros(n, dtype=np.int64)
    applied = np.empty(n)
    _step_batch(plant.Ad, plant.Bd, plant.u_max, variant, X,
                np.ascontiguousarray(u, dtype=float), np.ascontiguousarray(load, dtype=float),
                applied)
    return applied
