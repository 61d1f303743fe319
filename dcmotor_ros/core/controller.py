# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The cascade controller: velocity PID with derivative filter, then a current PI.

One tick k, with the measurements ``w_m`` (rad/s) and ``i_m`` (A) of sample k and the setpoint
``r`` (rad/s), computes the converter command ``u[k]`` (V) and the controller state of tick
k + 1: the velocity PID (derivative on the error or on the measurement, filtered at ``wd``)
gives the current reference, clipped to the current limit and slew-limited; the current PI
with back-emf compensation gives the command, clipped to the voltage limit; both integrators
have anti-windup (back-calculation, conditional integration or none).  The continuous-time
equivalent of the velocity PID is ``C(s) = kp + ki / s + kd * wd * s / (s + wd)``.

A measurement beyond ``trip_current`` or ``trip_velocity`` latches the protection envelope's
braking safe state in that same tick, until the state is reset.  The same compiled function
runs inside the batch simulator and, with N = 1, in the ``pid_controller`` node.  Every
equation, in the order the code runs them: docs/controller.md.
"""

from __future__ import annotations

import numba
import numpy as np

from .config import ANTIWINDUP_MODES, DERIVATIVE_MODES, ControllerParams

__all__ = ['N_CTRL_STATES', 'CTRL_STATE_NAMES', 'TRIP_SIGNALS', 'BRAKE_FRACTION', 'pack',
           'controller_step', 'trip_signal', 'trip_value', 'GAIN_NAMES']

GAIN_NAMES = ('kp', 'ki', 'kd', 'wd')
#: The columns of a controller state: I, f, I_c, q of the law, then the envelope's latch (the code
#: of the signal that breached, 0 while armed, and its measured value).
CTRL_STATE_NAMES = ('velocity_integral', 'derivative_filter', 'current_integral',
                    'current_reference', 'trip_signal', 'trip_value')
N_CTRL_STATES = len(CTRL_STATE_NAMES)
_TRIP, _TRIP_VALUE = 4, 5
#: The signal of a latch by its code: 0 none, 1 the measured current, 2 the measured velocity.
TRIP_SIGNALS = ('', 'current', 'velocity')
#: The braking current reference of the safe state is within this fraction of the envelope.
BRAKE_FRACTION = 0.5

# Columns of the packed parameter rows, one row per controller of a batch.
(_KP, _KIDT, _KDWD, _ALPHA, _CKP, _CKIDT, _LIM_V, _LIM_U, _BT, _BTC, _KT, _KS, _AW,
 _DON, _KE, _SLEW, _BAND, _TRIP_I, _TRIP_W, _KB, _LIM_B) = range(21)
N_PACKED = 21


def pack(params: ControllerParams, gains: np.ndarray | None = None) -> np.ndarray:
    """
    Pack controller parameters into the rows the compiled kernels read.

    Parameters
    ----------
    params : ControllerParams
        Everything but the four genes when ``gains`` is given.
    gains : array_like, shape (N, 4) or (4,), optional
        ``kp, ki, kd, wd`` of each controller of the batch; default: those of ``params``.

    Returns
    -------
    ndarray, shape (N, 21), C-contiguous

    """
    if gains is None:
        gains = np.array([params.gains])
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    if g.ndim != 2 or g.shape[1] != 4:
        raise ValueError(f'gains must have shape (N, 4) (kp, ki, kd, wd), got {g.shape}')
    dt = params.dt
    rows = np.empty((g.shape[0], N_PACKED))
    rows[:, _KP] = g[:, 0]
    rows[:, _KIDT] = g[:, 1] * dt
    rows[:, _KDWD] = g[:, 2] * g[:, 3]
    rows[:, _ALPHA] = -np.expm1(-g[:, 3] * dt)
    rows[:, _CKP] = params.current_kp
    rows[:, _CKIDT] = params.current_ki * dt
    rows[:, _LIM_V] = params.current_sensor_gain * params.current_limit
    rows[:, _LIM_U] = params.voltage_limit
    rows[:, _BT] = dt / params.tracking_time
    rows[:, _BTC] = dt / params.current_tracking_time
    rows[:, _KT] = params.tacho_gain
    rows[:, _KS] = params.current_sensor_gain
    rows[:, _AW] = ANTIWINDUP_MODES.index(params.antiwindup)
    rows[:, _DON] = DERIVATIVE_MODES.index(params.derivative_on)
    rows[:, _KE] = params.back_emf_gain
    rows[:, _SLEW] = params.current_sensor_gain * params.current_slew_rate * dt
    rows[:, _BAND] = params.current_sensor_gain * params.current_slew_band * params.current_limit
    # An envelope that is off never trips: no finite measurement exceeds infinity.
    rows[:, _TRIP_I] = params.trip_current or np.inf
    rows[:, _TRIP_W] = params.trip_velocity or np.inf
    rows[:, _KB] = params.current_sensor_gain * params.trip_brake_gain
    rows[:, _LIM_B] = params.current_sensor_gain * BRAKE_FRACTION * min(
        params.trip_current or params.current_limit, params.current_limit)
    return rows


@numba.njit(cache=True, inline='always')
def _integrate(integral: float, increment: float, unsat: float, sat: float, err: float,
               tracking: float, mode: float) -> float:
    """One anti-windup integrator update; mode 0 back-calculation, 1 conditional, 2 none."""
    if mode == 0.0:
        return integral + increment + tracking * (sat - unsat)
    if mode == 1.0 and sat != unsat and err * unsat > 0.0:
        return integral
    return integral + increment


@numba.njit(cache=True, inline='always')
def _current_loop(s: np.ndarray, p: np.ndarray, v_s: float, w_m: float, i_m: float) -> float:
    """Run the current PI on reference ``v_s`` (sensor volts): updates I_c and q; returns u, V."""
    e_i = v_s - p[_KS] * i_m
    c = p[_CKP] * e_i + s[2] + p[_KE] * w_m
    u = min(max(c, -p[_LIM_U]), p[_LIM_U])
    s[3] = v_s
    s[2] = _integrate(s[2], p[_CKIDT] * e_i, c, u, e_i, p[_BTC], p[_AW])
    return u


@numba.njit(cache=True, inline='always')
def _control(s: np.ndarray, p: np.ndarray, r: float, w_m: float, i_m: float) -> float:
    """One controller tick in place on state ``s`` (6,) with packed row ``p``; returns u, V."""
    if s[_TRIP] == 0.0:
        if abs(i_m) > p[_TRIP_I]:
            s[_TRIP], s[_TRIP_VALUE] = 1.0, i_m
        elif abs(w_m) > p[_TRIP_W]:
            s[_TRIP], s[_TRIP_VALUE] = 2.0, w_m
    if s[_TRIP] != 0.0:
        s[0] = s[1] = 0.0
        brake = min(max(-p[_KB] * w_m, -p[_LIM_B]), p[_LIM_B])
        return _current_loop(s, p, brake, w_m, i_m)
    e = p[_KT] * (r - w_m)
    d_in = e if p[_DON] == 0.0 else -p[_KT] * w_m
    v = p[_KP] * e + s[0] + p[_KDWD] * (d_in - s[1])
    v_s = min(max(v, -p[_LIM_V]), p[_LIM_V])
    if p[_SLEW] > 0.0:
        v_s = min(max(v_s, min(s[3], -p[_BAND]) - p[_SLEW]), max(s[3], p[_BAND]) + p[_SLEW])
    s[1] += p[_ALPHA] * (d_in - s[1])
    s[0] = _integrate(s[0], p[_KIDT] * e, v, v_s, e, p[_BT], p[_AW])
    return _current_loop(s, p, v_s, w_m, i_m)


@numba.njit(cache=True)
def _control_batch(S: np.ndarray, P: np.ndarray, r: np.ndarray, w_m: np.ndarray,
                   i_m: np.ndarray, u: np.ndarray) -> None:
    for n in range(S.shape[0]):
        u[n] = _control(S[n], P[n], r[n], w_m[n], i_m[n])


def controller_step(S: np.ndarray, P: np.ndarray, r: np.ndarray, w_m: np.ndarray,
                    i_m: np.ndarray) -> np.ndarray:
    """
    One control tick for a batch of controllers, updating their states in place.

    Parameters
    ----------
    S : ndarray, shape (N, 6), C-contiguous float64
        Controller states (:data:`CTRL_STATE_NAMES`): ``[I, f, I_c, q]`` and the envelope's
        latch; zeros is the reset state (the envelope armed).
    P : ndarray, shape (N, 21)
        Packed parameters from :func:`pack`.
    r, w_m, i_m : array_like, shape (N,)
        Setpoint (rad/s), measured velocity (rad/s), measured current (A) of this tick.

    Returns
    -------
    ndarray, shape (N,)
        Converter command, V.

    Examples
    --------
    >>> p = ControllerParams()
    >>> S = np.zeros((1, N_CTRL_STATES))
    >>> u = controller_step(S, pack(p), [36.652], [0.0], [0.0])
    >>> round(float(u[0]), 4)
    0.5381

    """
    n = S.shape[0]
    u = np.empty(n)

    def vec(a):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (n,)))

    _control_batch(S, P, vec(r), vec(w_m), vec(i_m), u)
    return u


def trip_signal(S: np.ndarray) -> np.ndarray:
    """
    Return the code of the signal that latched the envelope of each state (0: armed).

    The code indexes :data:`TRIP_SIGNALS`; ``S`` has shape (N, 6); the result (N,) of int.
    """
    return S[:, _TRIP].astype(np.int64)


def trip_value(S: np.ndarray) -> np.ndarray:
    """Return the measured value that latched each envelope (A or rad/s; 0 while armed), (N,)."""
    return S[:, _TRIP_VALUE].copy()
