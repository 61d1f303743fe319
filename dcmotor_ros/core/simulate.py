# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Closed-loop batch simulation of many controllers on one or more plant variants.

Each sample k runs, for every row of the batch: measure (``plant_output``), control
(``controller_step``, or the open-loop input of the sample), record, then advance the plant over
the period (``plant_step``).  These are the same compiled functions that the ROS nodes call with
N = 1, with every effect of the rig (friction, delay, dead zone, heating, trip, sensor noise,
saturation and quantization; docs/rigs.md), so a lockstep run of the nodes reproduces
:func:`simulate` to rounding, seeded noise included.

Rows are the cross product of gain vectors and plant variants, individual-major: row
``i * V + v`` holds individual ``i`` on variant ``v``.
"""

from __future__ import annotations

import dataclasses
from typing import Iterator, Sequence

import numba
import numpy as np

from .config import ControllerParams, PlantParams
from .controller import _TRIP, N_CTRL_STATES, N_PACKED, _control, pack
from .plant import DiscretePlant, SensorNoise, _measure, _step

__all__ = ['Scenario', 'Response', 'simulate', 'reference_velocity', 'DEFAULT_SETPOINT',
           'ARRAYS', 'memory_bytes']

#: The paper's reference: a 1 V command times 183.26 / 5, in rad/s.
DEFAULT_SETPOINT = 183.26 / 5.0
#: Float64 arrays of shape (rows, samples) that :func:`simulate` and the scoring of its response
#: hold at once, at most: the 4 outputs, reference, load, noise and the metrics' temporaries
#: (tracemalloc measures a peak of 11.0 such arrays for 1 row, 9.1 for 20 rows).
ARRAYS = 12


def reference_velocity(command_volts: float = 1.0) -> float:
    """Velocity (rad/s) the paper associates with a command in volts: 183.26 / 5 x command."""
    return 183.26 / 5.0 * command_volts


@dataclasses.dataclass(frozen=True)
class Scenario:
    """
    A test: setpoint step, optional load-torque step, horizon.

    Attributes
    ----------
    setpoint : float
        Velocity setpoint after ``setpoint_time``, rad/s (0 before).
    horizon : float
        Simulated time, s; samples at ``k * dt`` for ``k = 0 .. round(horizon / dt)``.
    load_torque : float
        Load torque after ``load_time``, N m (0 before).
    load_time : float
        Time of the load step, s.
    setpoint_time : float
        Time of the setpoint step, s.

    """

    setpoint: float = DEFAULT_SETPOINT
    horizon: float = 2.0
    load_torque: float = 0.0
    load_time: float = 0.0
    setpoint_time: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f'{f.name}: must be a finite number, got {v!r}')
        if self.horizon <= 0:
            raise ValueError(f'horizon: must be > 0 s, got {self.horizon!r}')
        if self.load_time < 0 or self.setpoint_time < 0:
            raise ValueError('load_time and setpoint_time: must be >= 0 s')

    def samples(self, dt: float) -> int:
        """Count the samples of the horizon, t = 0 included."""
        return int(round(self.horizon / dt)) + 1

    def signals(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Setpoint (rad/s) and load torque (N m) at each sample, shape (T,) each."""
        t = np.arange(self.samples(dt)) * dt
        # A small tolerance so that a step at 0.5 s falls on the sample nearest 0.5 s.
        eps = 1e-9 * dt
        r = np.where(t + eps >= self.setpoint_time, self.setpoint, 0.0)
        tl = np.where(t + eps >= self.load_time, self.load_torque, 0.0)
        return r, tl


@dataclasses.dataclass(frozen=True)
class Response:
    """
    Simulated responses of a batch; unpacks as ``t, velocity = response``.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Sample times, s.
    velocity : ndarray, shape (R, T)
        Tacho-measured velocity, rad/s (what the controller sees).
    velocity_true : ndarray, shape (R, T)
        Shaft velocity, rad/s.
    current : ndarray, shape (R, T)
        Sensor-measured armature current, A.
    voltage : ndarray, shape (R, T)
        Converter command of each tick after the input saturation, V (with ``command_delay``
        d it takes effect over period k + d; then the dead zone and the trip apply).
    reference : ndarray, shape (R, T)
        Setpoint of each row, rad/s.
    load_torque : ndarray, shape (R, T)
        Load torque of each row, N m.
    gains : ndarray, shape (R, 4)
        kp, ki, kd, wd of each row (NaN in open loop).
    individual, variant : ndarray of int, shape (R,)
        Gain vector and plant variant of each row.
    current_peak : ndarray, shape (R,), optional
        Largest armature current ``|i_a|`` at the samples of each row, A: the true current, which
        the controller does not see (simulated responses only; None for a recording).
    trip_tick : ndarray of int, shape (R,), optional
        Sample of each row at which the controller's protection envelope latched (the first
        measurement beyond ``trip_current`` or ``trip_velocity``), -1 when it did not
        (simulated responses only).
    trip_signal : ndarray of int, shape (R,), optional
        Which signal latched it, a code of
        :data:`~dcmotor_ros.core.controller.TRIP_SIGNALS` (1 current, 2 velocity; 0 none).

    """

    t: np.ndarray
    velocity: np.ndarray
    velocity_true: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    reference: np.ndarray
    load_torque: np.ndarray
    gains: np.ndarray
    individual: np.ndarray
    variant: np.ndarray
    current_peak: np.ndarray | None = None
    trip_tick: np.ndarray | None = None
    trip_signal: np.ndarray | None = None

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.t, self.velocity))

    @property
    def dt(self) -> float:
        """Sample period, s."""
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0

    def row(self, i: int) -> 'Response':
        """Return the response of row ``i`` alone (arrays of shape (1, T))."""
        sl = slice(i, i + 1)
        rows = [None if a is None else a[sl]
                for a in (self.current_peak, self.trip_tick, self.trip_signal)]
        return Response(self.t, self.velocity[sl], self.velocity_true[sl], self.current[sl],
                        self.voltage[sl], self.reference[sl], self.load_torque[sl],
                        self.gains[sl], self.individual[sl], self.variant[sl], *rows)


@numba.njit(cache=True)
def _closed_loop(Ad, Bx, Sd, Sb, Q, case, P, ref, load, noise, open_loop, use_open_loop,
                 X, S, w_m_out, w_out, i_m_out, u_out, i_peak, trip_tick,
                 trip_signal):  # pragma: no cover - compiled
    tmp = np.empty(Ad.shape[1])
    for n in range(X.shape[0]):
        c = case[n]
        x = X[n]
        s = S[n]
        p = P[n]
        q = Q[c]
        ad = Ad[c]
        bx = Bx[c]
        sd = Sd[c]
        sb = Sb[c]
        z = noise[c]
        peak = 0.0
        trip_tick[n], trip_signal[n] = -1, 0
        for k in range(ref.shape[1]):
            peak = max(peak, abs(x[1]))
            w_m, i_m = _measure(x, q, z[k, 0], z[k, 1])
            if use_open_loop:
                u = open_loop[n, k]
            else:
                u = _control(s, p, ref[c, k], w_m, i_m)
                if trip_tick[n] < 0 and s[_TRIP] != 0.0:
                    trip_tick[n], trip_signal[n] = k, int(s[_TRIP])
            w_m_out[n, k] = w_m
            w_out[n, k] = x[2]
            i_m_out[n, k] = i_m
            u_out[n, k] = _step(ad, bx, sd, sb, q, x, u, load[c, k], tmp)
        i_peak[n] = peak


def memory_bytes(rows: int, samples: int) -> int:
    """
    Return the bytes a simulation of ``rows`` responses of ``samples`` needs at its peak.

    ``ARRAYS`` float64 arrays of shape (rows, samples), scoring included: compare it with the
    memory available before simulating.

    Examples
    --------
    >>> memory_bytes(1, 2001)
    192096

    """
    return ARRAYS * 8 * int(rows) * int(samples)


def simulate(plant: PlantParams | Sequence[PlantParams] | DiscretePlant,
             controller: ControllerParams | None = None,
             gains: np.ndarray | None = None,
             scenario: Scenario | Sequence[Scenario] | None = None,
             *, open_loop: float | np.ndarray | None = None) -> Response:
    """
    Simulate N controllers on V plant variants from rest, in one compiled call.

    Parameters
    ----------
    plant : PlantParams, sequence of PlantParams, or DiscretePlant
        The plant, or V variants of it (robust tuning); all share ``rate_hz``.
    controller : ControllerParams, optional
        Everything but the genes when ``gains`` is given (default: ``ControllerParams()``).
        Its ``rate_hz`` must equal the plant's.
    gains : array_like, shape (N, 4) or (4,), optional
        kp, ki, kd, wd of each individual; default: the gains of ``controller``.
    scenario : Scenario or sequence of V Scenarios, optional
        The test; one per variant, or one for all (default: ``Scenario()``, the paper's step).
        All must have the same horizon.
    open_loop : float or array_like of shape (T,) or (N, T), optional
        Open loop instead of the controller: the voltage command of every sample (a float
        holds it over the horizon; N rows are N input sequences, in place of N gain vectors).
        It takes the path of a controller's command: input saturation, ``command_delay``, dead
        zone, trip.

    Returns
    -------
    Response
        Arrays of shape (N * V, T).

    Notes
    -----
    Sensor noise comes from the plant parameters (``velocity_noise_std``, ``current_noise_std``,
    ``noise_seed``): every row on variant v sees the noise that a ``motor_sim`` node started
    with variant v's parameters draws (:class:`~dcmotor_ros.core.plant.SensorNoise`), so all the
    individuals of a batch are compared on the same noise (common random numbers).

    Examples
    --------
    >>> t, w = simulate(PlantParams(), ControllerParams(), [[9.917, 7.689, 3.804, 2.019]])
    >>> w.shape
    (1, 2001)

    """
    dplant = plant if isinstance(plant, DiscretePlant) else DiscretePlant.from_params(
        *([plant] if isinstance(plant, PlantParams) else plant))
    n_var = dplant.Ad.shape[0]
    controller = controller if controller is not None else ControllerParams()
    if abs(controller.dt - dplant.dt) > 1e-15 * dplant.dt and open_loop is None:
        raise ValueError(f'controller rate_hz {controller.rate_hz:g} differs from the plant '
                         f'rate_hz {1.0 / dplant.dt:g}')
    scenarios = [Scenario()] if scenario is None else (
        [scenario] if isinstance(scenario, Scenario) else list(scenario))
    if len(scenarios) == 1:
        scenarios = scenarios * n_var
    if len(scenarios) != n_var:
        raise ValueError(f'{len(scenarios)} scenarios for {n_var} plant variants')
    if len({s.samples(dplant.dt) for s in scenarios}) != 1:
        raise ValueError('all scenarios must have the same horizon')
    sig = [s.signals(dplant.dt) for s in scenarios]
    ref = np.ascontiguousarray([s[0] for s in sig])
    load = np.ascontiguousarray([s[1] for s in sig])
    n_t = ref.shape[1]

    if open_loop is not None:
        u_ol = np.asarray(open_loop, dtype=float)
        u_ol = np.ascontiguousarray(np.broadcast_to(u_ol, (1, n_t)) if u_ol.ndim == 0 else
                                    np.atleast_2d(u_ol))
        if u_ol.ndim != 2 or u_ol.shape[1] != n_t:
            raise ValueError(f'open_loop: must be a voltage or of shape (T,) or (N, T) with T = '
                             f'{n_t} samples, got shape {np.shape(open_loop)}')
        if not np.isfinite(u_ol).all():
            raise ValueError('open_loop: voltages must be finite')
        g = np.full((u_ol.shape[0], 4), np.nan)
    else:
        g = np.atleast_2d(np.asarray(controller.gains if gains is None else gains, float))
        if g.ndim != 2 or g.shape[1] != 4:
            raise ValueError(f'gains must have shape (N, 4) (kp, ki, kd, wd), got {g.shape}')
        bad = ~np.isfinite(g).all(axis=1) | (g[:, 3] <= 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f'gains row {i}: kp, ki, kd must be finite and wd > 0, got '
                             f'{g[i].tolist()}')
    n_ind = g.shape[0]
    rows = n_ind * n_var
    individual = np.repeat(np.arange(n_ind), n_var)
    variant = np.tile(np.arange(n_var), n_ind)
    P = pack(controller, g)[individual] if open_loop is None else np.zeros((rows, N_PACKED))
    P = np.ascontiguousarray(P)
    u_rows = u_ol[individual] if open_loop is not None else np.zeros((0, 0))
    noise = np.ascontiguousarray([SensorNoise(p).block(n_t) for p in dplant.params])
    X = dplant.rest(rows)
    S = np.zeros((rows, N_CTRL_STATES))
    out = [np.empty((rows, n_t)) for _ in range(4)]
    peak = np.empty(rows)
    trip_tick, trip_signal = np.empty(rows, dtype=np.int64), np.empty(rows, dtype=np.int64)
    _closed_loop(dplant.Ad, dplant.Bx, dplant.Sd, dplant.Sb, dplant.Q, variant, P, ref, load,
                 noise, np.ascontiguousarray(u_rows), open_loop is not None, X, S, *out, peak,
                 trip_tick, trip_signal)
    return Response(t=np.arange(n_t) * dplant.dt, velocity=out[0], velocity_true=out[1],
                    current=out[2], voltage=out[3], reference=ref[variant],
                    load_torque=load[variant], gains=g[individual],
                    individual=individual, variant=variant, current_peak=peak,
                    trip_tick=trip_tick, trip_signal=trip_signal)
