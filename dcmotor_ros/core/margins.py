# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Stability margins of the velocity loop: gain, phase and delay margin, and their crossovers.

The loop is the discrete one the simulator runs at the controller's ``dt``: the exact ZOH plant,
its ``command_delay`` of d ticks (z^-d on the converter command, inside the current loop), the
current PI closed with its back-emf compensation (part of the current loop), the velocity
PID; broken at the velocity measurement the PID reads.  It is linearized: no
saturation (input, current and voltage limits, the current reference's slew limit, the
protection envelope), no friction but the viscous one,
no dead zone, trip, heating, noise, sensor saturation or quantization.  The frequency response
is evaluated from the state-space form (a polynomial form is ill-conditioned here: the velocity
integrator and the shaft make a double pole at z = 1), and the crossovers are bracketed on a
dense logarithmic grid up to the Nyquist frequency and refined.  docs/margins.md gives the
equations and the paper's gains' margins.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.optimize

from .config import ControllerParams, PlantParams
from .errors import ConfigError
from .plant import check_discrete, discretize

__all__ = ['Margins', 'MARGIN_KEYS', 'loop_state_space', 'loop_response', 'margins',
           'frequency_grid', 'PhaseMargins']

#: The scalar margins, in the order :meth:`Margins.as_dict` gives them.
MARGIN_KEYS = ('gain_margin', 'gain_margin_db', 'phase_margin_deg', 'crossover_rad_s',
               'phase_crossover_rad_s', 'delay_margin_s')

# The plant rows kept (the shaft angle feeds nothing and is seen by nobody).
_PLANT_ROWS = (0, 1, 2, 4, 5)
_IM, _WM = 3, 4  # measured current and velocity among the rows kept
_N_X = len(_PLANT_ROWS)
_I, _F, _IC = _N_X, _N_X + 1, _N_X + 2  # velocity integral, derivative filter, current integral
_N = _N_X + 3
_CHUNK = 4096  # frequencies solved at once
_SLACK = 1e-9  # on the unit circle: the velocity integral and the shaft put poles at z = 1
_REFINEMENTS = 20  # secant steps on a gain crossover, at most (3 or 4 are needed)
_FTOL = 1e-13  # |log |L|| at a gain crossover refined


@dataclasses.dataclass(frozen=True)
class Margins:
    """
    The margins of the velocity loop and its frequency response.

    A margin whose crossover does not exist (within the grid) is ``inf`` and that crossover's
    frequency is ``None``: no phase crossover gives ``gain_margin = gain_margin_db = inf``, no
    gain crossover ``phase_margin_deg = inf`` and, if the closed loop is stable,
    ``delay_margin_s = inf``.  With several crossovers, the margins are the worst ones, as
    MATLAB's ``margin`` and python-control's ``stability_margins`` choose them.

    Attributes
    ----------
    gain_margin : float
        Factor on the loop gain that brings the loop to the stability limit, at the phase
        crossover whose margin is nearest 1 (in dB); < 1 means a gain reduction.
    gain_margin_db : float
        ``20 log10(gain_margin)``, dB.
    phase_margin_deg : float
        ``180 + angle L`` at the gain crossover with the smallest ``|phase margin|``, deg in
        [-180, 180).
    crossover_rad_s : float or None
        That gain crossover (``|L| = 1``), rad/s.
    phase_crossover_rad_s : float or None
        That phase crossover (``angle L = -180 deg``), rad/s.
    delay_margin_s : float
        Extra delay in the loop that brings it to the stability limit, s: the smallest
        ``(phase margin mod 360 deg) / crossover`` over the gain crossovers (with one crossover,
        ``phase_margin / crossover``); 0 when the closed loop is unstable already.
    closed_loop_stable : bool
        Every pole of the closed (linearized) loop is inside the unit circle.
    open_loop_stable : bool
        No pole of ``L`` is outside the unit circle (its double pole at z = 1 is on it).  When
        one is (the current loop unstable, e.g. with a long command delay), the margins do not
        measure a distance to instability (the Nyquist criterion counts encirclements then).
    omega : ndarray, shape (F,)
        The frequency grid, rad/s, up to the Nyquist frequency ``pi / dt``.
    response : ndarray of complex, shape (F,)
        The loop's frequency response ``L(exp(j omega dt))`` on it.
    dt : float
        Sample period of the loop, s.

    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    crossover_rad_s: float | None
    phase_crossover_rad_s: float | None
    delay_margin_s: float
    closed_loop_stable: bool
    open_loop_stable: bool
    omega: np.ndarray
    response: np.ndarray
    dt: float

    def as_dict(self) -> dict:
        """Return the six scalar margins (:data:`MARGIN_KEYS`), ``inf`` and ``None`` kept."""
        return {k: getattr(self, k) for k in MARGIN_KEYS}


def _check_rates(plant: PlantParams, controller: ControllerParams) -> None:
    if abs(controller.dt - plant.dt) > 1e-15 * plant.dt:
        raise ValueError(f'controller rate_hz {controller.rate_hz:g} differs from the plant '
                         f'rate_hz {plant.rate_hz:g}')


def _delay_free(plant: PlantParams, controller: ControllerParams) -> tuple:
    """
    Return the loop with its delay channel open, ``(A (8, 8), B (8, 3), C (2, 8), D (2, 3))``.

    States ``[v_c, i_a, w, i_m, w_m, I, f, I_c]``; inputs ``[w_in, u, r]`` (the velocity the PID
    reads, the converter command applied, a current reference added to the PID's); outputs
    ``[w_m, c]`` (the measured velocity, the command computed).  Every signal below is a row
    over ``[state, input]``.
    """
    Ad, Bd = discretize(plant)
    why = check_discrete(Ad, Bd)
    if why is not None:
        raise ConfigError(f'plant discretized at {plant.rate_hz:g} Hz is {why}: {plant}')
    c = controller
    dt = c.dt
    unit = np.eye(_N + 3)
    x, w_in, u, r = unit[:_N_X], unit[_N], unit[_N + 1], unit[_N + 2]
    e = -c.tacho_gain * w_in                      # the error, with the setpoint at 0
    d_in = e                                      # both derivative_on modes at setpoint 0
    kdwd = c.kd * c.wd
    alpha = -math.expm1(-c.wd * dt)
    v = c.kp * e + unit[_I] + kdwd * (d_in - unit[_F]) + r
    e_i = v - c.current_sensor_gain * x[_IM]
    # The back-emf compensation belongs to the current loop: it stays closed, on w_m.
    cmd = c.current_kp * e_i + unit[_IC] + c.back_emf_gain * x[_WM]
    rows = np.zeros((_N, _N + 3))
    a = Ad[np.ix_(_PLANT_ROWS, _PLANT_ROWS)]
    rows[:_N_X, :_N_X] = a
    rows[:_N_X] += np.outer(Bd[_PLANT_ROWS, 0], u)
    rows[_I] = unit[_I] + c.ki * dt * e
    rows[_F] = unit[_F] + alpha * (d_in - unit[_F])
    rows[_IC] = unit[_IC] + c.current_ki * dt * e_i
    out = np.array([x[_WM], cmd])
    return rows[:, :_N], rows[:, _N:], out[:, :_N], out[:, _N:]


def loop_state_space(plant: PlantParams, controller: ControllerParams
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    State-space form of the velocity loop ``L(z) = C (zI - A)^-1 B + D``, delay included.

    ``L`` is minus the transfer from the velocity the PID reads to the measured velocity, so
    that the loop closed is ``x+ = (A - B C) x`` (unity negative feedback); ``k L`` closed is
    ``A - k B C``.

    Parameters
    ----------
    plant : PlantParams
        The drive; its ``command_delay`` d adds d states (the command FIFO).
    controller : ControllerParams
        The cascade controller; ``rate_hz`` must equal the plant's.

    Returns
    -------
    A : ndarray, shape (8 + d, 8 + d)
        States ``[v_c, i_a, w, i_m, w_m, I, f, I_c]``, then the FIFO (oldest first).
    B : ndarray, shape (8 + d, 1)
    C : ndarray, shape (1, 8 + d)
    D : ndarray, shape (1, 1)

    """
    _check_rates(plant, controller)
    a, b, c, d = _delay_free(plant, controller)
    n, k = a.shape[0], plant.command_delay
    A = np.zeros((n + k, n + k))
    B = np.zeros((n + k, 1))
    if k == 0:  # u = c, and c does not depend on u (d[1, 1] = 0)
        A[:] = a + np.outer(b[:, 1], c[1])
        B[:, 0] = b[:, 0] + b[:, 1] * d[1, 0]
    else:
        A[:n, :n] = a
        A[:n, n] = b[:, 1]                         # the applied command: the oldest entry
        A[n:n + k - 1, n + 1:n + k] = np.eye(k - 1)
        A[n + k - 1, :n] = c[1]                    # the command computed enters last
        B[:n, 0] = b[:, 0]
        B[n + k - 1, 0] = d[1, 0]
    C = np.zeros((1, n + k))
    C[0, :n] = c[0]
    return A, -B, C, -d[:1, :1]


def frequency_grid(dt: float, decades: float = 6.0, per_decade: int = 400) -> np.ndarray:
    """
    Return a logarithmic grid of ``decades`` decades up to the Nyquist frequency, rad/s.

    Examples
    --------
    >>> w = frequency_grid(1e-3)
    >>> bool(w[-1] == np.pi / 1e-3), w.size
    (True, 2401)

    """
    nyquist = math.pi / dt
    w = np.logspace(math.log10(nyquist) - decades, math.log10(nyquist),
                    int(round(decades * per_decade)) + 1)
    w[-1] = nyquist
    return w


def _paths(plant: PlantParams, controller: ControllerParams):
    """
    Return ``omega (F,) -> (F, 2)``: to the measured velocity from ``w_in`` and from ``r``.

    The delay-free loop is solved at each frequency (the matrices built once) and the
    command delay closed on it as the exact factor ``z^-d``.  The path from ``r`` (the current
    reference) is the current loop ``T(z)``, which the velocity gains do not change.
    """
    _check_rates(plant, controller)
    a, b, c, d = _delay_free(plant, controller)
    eye = np.eye(a.shape[0])
    dt, ticks = controller.dt, float(plant.command_delay)

    def paths(omega: np.ndarray) -> np.ndarray:
        out = np.empty((omega.size, 2), dtype=complex)
        for start in range(0, omega.size, _CHUNK):
            z = np.exp(1j * omega[start:start + _CHUNK] * dt)
            M = c @ np.linalg.solve(z[:, None, None] * eye - a,
                                    np.broadcast_to(b, (z.size,) + b.shape)) + d
            delay = z ** -ticks
            # u = delay * c closed: y_j = M0j + M01 delay M1j / (1 - M11 delay), j = w_in, r
            g = M[:, 0, 1] * delay / (1.0 - M[:, 1, 1] * delay)
            out[start:start + _CHUNK] = M[:, 0, ::2] + g[:, None] * M[:, 1, ::2]
        return out

    return paths


def _evaluator(plant: PlantParams, controller: ControllerParams):
    """Return ``omega (F,) -> L(exp(j omega dt)) (F,)``, the matrices built once."""
    paths = _paths(plant, controller)
    return lambda omega: -paths(omega)[:, 0]


def loop_response(plant: PlantParams, controller: ControllerParams,
                  omega: np.ndarray) -> np.ndarray:
    """
    Frequency response ``L(exp(j omega dt))`` of the velocity loop, shape of ``omega``.

    The delay-free loop is evaluated from its state-space form (one 8 x 8 solve per
    frequency) and the command delay closed on it as the exact factor ``z^-d``, so the cost
    does not grow with the delay; it equals :func:`loop_state_space`'s ``C (zI - A)^-1 B + D``.
    """
    w = np.asarray(omega, dtype=float)
    return _evaluator(plant, controller)(w.ravel()).reshape(w.shape)


def _roots(f, omega: np.ndarray, values: np.ndarray, keep: np.ndarray) -> list[float]:
    """Return the roots of ``f`` bracketed by sign changes of ``values`` on ``omega``."""
    s = np.sign(values)
    out = [float(w) for w in omega[(values == 0.0) & keep]]
    for i in np.flatnonzero(s[:-1] * s[1:] < 0):
        out.append(scipy.optimize.brentq(f, omega[i], omega[i + 1], xtol=1e-14,
                                         rtol=8.9e-16))
    return sorted(out)


def margins(plant: PlantParams, controller: ControllerParams,
            omega: np.ndarray | None = None) -> Margins:
    """
    Gain, phase and delay margins of the linearized velocity loop.

    Parameters
    ----------
    plant : PlantParams
        The drive (with its ``command_delay``); its nonlinear effects are left out.
    controller : ControllerParams
        The gains ``kp, ki, kd, wd`` and the current PI; ``rate_hz`` must equal the plant's.
    omega : array_like, optional
        Increasing frequencies in (0, pi / dt], rad/s, on which crossovers are bracketed
        (default: :func:`frequency_grid`, 6 decades up to the Nyquist frequency, 400 + 80 d
        a decade, so that a delay of d ticks turns the phase by < 0.1 rad from one frequency
        to the next); a crossover outside it, or two within one of its steps, is not found.

    Returns
    -------
    Margins

    Raises
    ------
    ValueError
        When the rates differ or ``omega`` is not an increasing grid in (0, pi / dt].

    Examples
    --------
    >>> m = margins(PlantParams(), ControllerParams())
    >>> m.open_loop_stable, m.closed_loop_stable, m.gain_margin > 1, m.phase_margin_deg > 0
    (True, True, True, True)

    """
    _check_rates(plant, controller)
    dt = controller.dt
    nyquist = math.pi / dt
    w = frequency_grid(dt, per_decade=400 + 80 * plant.command_delay) if omega is None else \
        np.asarray(omega, dtype=float)
    if w.ndim != 1 or w.size < 2 or not np.isfinite(w).all() or w[0] <= 0.0 or \
            np.any(np.diff(w) <= 0.0) or w[-1] > nyquist * (1.0 + 1e-12):
        raise ValueError(f'omega: must be an increasing grid in (0, pi / dt = {nyquist:g}] '
                         'rad/s')
    evaluate = _evaluator(plant, controller)
    resp = evaluate(w)

    def at(x: float) -> complex:
        return complex(evaluate(np.array([x]))[0])

    with np.errstate(divide='ignore'):
        gains = _roots(lambda x: math.log(abs(at(x))), w, np.log(np.abs(resp)), resp != 0.0)
    phases = [x for x in _roots(lambda x: at(x).imag, w, resp.imag, resp.real < 0.0)
              if at(x).real < 0.0]
    if w[-1] >= nyquist * (1.0 - 1e-12) and resp[-1].real < 0.0 and \
            (not phases or phases[-1] < w[-2]):
        phases.append(float(w[-1]))  # L is real at z = -1: a crossing of the negative axis

    gm, gm_db, w180 = math.inf, math.inf, None
    if phases:
        gms = np.array([1.0 / abs(at(x)) for x in phases])
        i = int(np.argmin(np.abs(np.log(gms))))
        gm, w180 = float(gms[i]), phases[i]
        gm_db = 20.0 * math.log10(gm)
    A, B, C, _ = loop_state_space(plant, controller)
    closed = A - B @ C
    if controller.ki == 0.0:  # the velocity integral holds, seen by nothing: not a loop pole
        keep = np.arange(closed.shape[0]) != _I
        closed = closed[np.ix_(keep, keep)]
    stable = bool(np.max(np.abs(np.linalg.eigvals(closed))) < 1.0)
    pm, wc, dm = math.inf, None, math.inf if stable else 0.0
    if gains:
        pms = np.array([np.remainder(np.angle(at(x), deg=True), 360.0) - 180.0 for x in gains])
        i = int(np.argmin(np.abs(pms)))
        pm, wc = float(pms[i]), gains[i]
        if stable:  # a delay turns each crossover clockwise, by pm_i mod 360 to reach -1
            dm = float(np.min(np.radians(np.remainder(pms, 360.0)) / np.array(gains)))
    radius = np.max(np.abs(np.linalg.eigvals(A)))
    return Margins(gain_margin=gm, gain_margin_db=gm_db, phase_margin_deg=pm,
                   crossover_rad_s=wc, phase_crossover_rad_s=w180, delay_margin_s=dm,
                   closed_loop_stable=stable,
                   open_loop_stable=bool(radius <= 1.0 + _SLACK), omega=w, response=resp,
                   dt=dt)


def _pid(X: np.ndarray, dt: float, z: np.ndarray) -> np.ndarray:
    """
    Return the velocity PID ``C_v(z)`` of gains ``X`` (N, 4) at ``z``, shape (N, F) or (N,).

    ``kp + ki dt / (z - 1) + kd wd (z - 1) / (z - 1 + alpha)``, ``alpha = 1 - exp(-wd dt)``:
    the controller's forward-Euler integral and exactly discretized derivative filter.
    """
    kp, ki, kd, wd = (X[:, i] for i in range(4))
    if z.ndim == 2:
        kp, ki, kd, wd = (g[:, None] for g in (kp, ki, kd, wd))
    alpha = -np.expm1(-wd * dt)
    return kp + ki * dt / (z - 1.0) + kd * wd * (z - 1.0) / (z - 1.0 + alpha)


class PhaseMargins:
    """
    The phase margin of many velocity gains on one loop, as :func:`margins` reports it.

    The loop factors as ``L = tacho_gain C_v(z) T(z)``: ``T`` (the current loop with the
    command delay, from the current reference to the measured velocity) is evaluated once on
    :func:`margins`' grid, so a population costs one array product, a bracketing of the gain
    crossovers and batched secant steps on them (one 8 x 8 solve per crossover and step).

    Parameters
    ----------
    plant : PlantParams
        The drive (with its ``command_delay``).
    controller : ControllerParams
        Everything of the controller but the four gains; ``rate_hz`` must equal the plant's.

    Examples
    --------
    >>> pm = PhaseMargins(PlantParams(), ControllerParams())
    >>> X = np.array([[9.917, 7.689, 3.804, 2.019], [9.039, 3.734, 8.223, 3.086]])
    >>> np.round(pm(X), 2)
    array([54.25, 40.78])

    """

    def __init__(self, plant: PlantParams, controller: ControllerParams) -> None:
        self._paths = _paths(plant, controller)
        self.dt = controller.dt
        self.tacho_gain = controller.tacho_gain
        self.omega = frequency_grid(self.dt, per_decade=400 + 80 * plant.command_delay)
        self._z = np.exp(1j * self.omega * self.dt)
        with np.errstate(divide='ignore'):
            self._log_t = np.log(np.abs(self.tacho_gain * self._paths(self.omega)[:, 1]))
        self._t2 = np.exp(2.0 * self._log_t)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """
        Return the phase margin of each row of ``X`` (N, 4: kp, ki, kd, wd), deg, shape (N,).

        In [-180, 180) at the gain crossover of the smallest ``|phase margin|``; ``inf`` for
        gains whose loop has no gain crossover on the grid.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        w = self.omega
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            c = _pid(X, self.dt, self._z[None, :])
            s = np.sign((c.real ** 2 + c.imag ** 2) * self._t2[None, :] - 1.0)  # |L|^2 - 1
        rows, cols = np.nonzero(s[:, :-1] * s[:, 1:] < 0)
        zr, zc = np.nonzero(s == 0.0)
        # Each bracket refined on x = log omega by secant steps from its two ends (log |L| is
        # smooth on one grid step), kept inside the bracket.
        a, b = np.log(w[cols]), np.log(w[cols + 1])
        with np.errstate(divide='ignore'):
            fa = np.log(np.abs(c[rows, cols])) + self._log_t[cols]
            fb = np.log(np.abs(c[rows, cols + 1])) + self._log_t[cols + 1]
        lo, hi = a, b
        x = b
        for _ in range(_REFINEMENTS):
            if not rows.size:
                break
            with np.errstate(divide='ignore', invalid='ignore'):
                x = np.clip(np.where(fb != fa, b - fb * (b - a) / (fb - fa), b), lo, hi)
            a, fa = b, fb
            b, fb = x, self._log_gain(X[rows], np.exp(x))
            if np.all(np.abs(fb) < _FTOL):
                break
        rows = np.concatenate([rows, zr])
        at = np.concatenate([np.exp(x), w[zc]])
        loop = self.tacho_gain * _pid(X[rows], self.dt, np.exp(1j * at * self.dt)) * \
            self._paths(at)[:, 1]
        pms = np.remainder(np.angle(loop, deg=True), 360.0) - 180.0
        out = np.full(X.shape[0], np.inf)
        order = np.lexsort((np.abs(pms), rows))  # by row, the smallest |pm| first
        first = np.ones(order.size, dtype=bool)
        first[1:] = rows[order][1:] != rows[order][:-1]
        out[rows[order][first]] = pms[order][first]
        return out

    def _log_gain(self, X: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Return ``log |L|`` of each row of ``X`` at its own frequency ``omega`` (N,)."""
        z = np.exp(1j * omega * self.dt)
        with np.errstate(divide='ignore'):
            return np.log(np.abs(self.tacho_gain * _pid(X, self.dt, z) *
                                 self._paths(omega)[:, 1]))
