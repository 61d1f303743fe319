# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Classical tunings of the velocity PID on the same plant, for comparison with the GA.

The velocity PID sees, from its output (current reference, sensor volts) to its input (tacho
volts), the closed current loop, the motor and the tacho lag.  :func:`velocity_plant` computes
that frequency response from the same state-space model the simulator discretizes, with the
zero-order hold's half-period delay and without saturations (a linear design).  From it,
:func:`loop_shaping` designs a PIDF for a phase margin (MATLAB ``pidtune``'s 60 degree goal),
with or without the GA's bounds, and :func:`ziegler_nichols` applies the ultimate-gain rules.
The results beside the GA's: docs/reproduce.md.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from .config import ControllerParams, PlantParams
from .plant import continuous

__all__ = ['Baseline', 'velocity_plant', 'pid_response', 'margins', 'loop_shaping',
           'ziegler_nichols', 'baselines']

_W = np.logspace(-2, 4, 6000)


@dataclasses.dataclass(frozen=True)
class Baseline:
    """
    A classical design: its gains and how it was obtained.

    Attributes
    ----------
    name : str
        Short name (``'loop-shaping 60 deg'``, ``'SIMC'``).
    gains : tuple of float
        kp, ki, kd, wd.
    phase_margin : float
        deg, of the linear loop.
    gain_margin : float
        dB (inf when the phase never crosses -180 deg).
    crossover : float
        Gain crossover frequency, rad/s.
    note : str
        How it was designed, in words.

    """

    name: str
    gains: tuple
    phase_margin: float
    gain_margin: float
    crossover: float
    note: str


def velocity_plant(w: np.ndarray, plant: PlantParams | None = None,
                   controller: ControllerParams | None = None) -> np.ndarray:
    """
    Frequency response seen by the velocity PID: tacho volts per sensor volt of current ref.

    Parameters
    ----------
    w : ndarray
        Frequencies, rad/s.
    plant, controller : optional
        Defaults: the paper's drive and the default current PI.

    Returns
    -------
    ndarray of complex, shape like ``w``

    """
    p = plant if plant is not None else PlantParams()
    c = controller if controller is not None else ControllerParams()
    A, B = continuous(p)
    n = A.shape[0]
    b = B[:, 0]
    # States [x, I_c]; u = ckp (v - Ks i_m) + I_c, dI_c/dt = cki (v - Ks i_m).
    Acl = np.zeros((n + 1, n + 1))
    Acl[:n, :n] = A
    Acl[:n, 4] -= b * c.current_kp * c.current_sensor_gain
    Acl[:n, n] = b
    Acl[n, 4] = -c.current_ki * c.current_sensor_gain
    Bcl = np.zeros(n + 1)
    Bcl[:n] = b * c.current_kp
    Bcl[n] = c.current_ki
    Ccl = np.zeros(n + 1)
    Ccl[5] = c.tacho_gain
    w = np.asarray(w, dtype=float)
    # Modal form: C (jw - A)^-1 B = sum_k (C v_k)(V^-1 B)_k / (jw - lambda_k), all w at once.
    lam, V = np.linalg.eig(Acl)
    left = Ccl @ V
    right = np.linalg.solve(V, Bcl)
    resp = (left * right) @ (1.0 / (1j * w.ravel()[None, :] - lam[:, None]))
    return (resp * np.exp(-0.5j * w.ravel() * p.dt)).reshape(w.shape)


def pid_response(gains: tuple, w: np.ndarray) -> np.ndarray:
    """Return the PIDF ``kp + ki/(jw) + kd wd jw/(jw + wd)`` at frequencies ``w`` (rad/s)."""
    kp, ki, kd, wd = gains
    s = 1j * np.asarray(w, dtype=float)
    return kp + ki / s + kd * wd * s / (s + wd)


def margins(gains: tuple, plant: PlantParams | None = None,
            controller: ControllerParams | None = None,
            _plant_response: np.ndarray | None = None) -> dict[str, float]:
    """
    Phase and gain margins of the velocity loop with these gains.

    Returns
    -------
    dict
        ``phase_margin`` (deg, at the last gain crossover), ``gain_margin`` (dB, inf if none),
        ``crossover`` (rad/s), ``crossings`` (number of gain crossovers).

    """
    G = velocity_plant(_W, plant, controller) if _plant_response is None else _plant_response
    L = pid_response(gains, _W) * G
    mag = np.abs(L)
    phase = np.unwrap(np.angle(L))
    above = mag >= 1.0
    cross = np.flatnonzero(above[:-1] & ~above[1:])
    if cross.size == 0:
        return {'phase_margin': float('nan'), 'gain_margin': float('inf'),
                'crossover': float('nan'), 'crossings': 0}
    k = cross[-1]
    pm = float(np.degrees(phase[k]) + 180.0)
    pm = (pm + 180.0) % 360.0 - 180.0
    below = np.flatnonzero((phase[:-1] > -np.pi) & (phase[1:] <= -np.pi))
    gm = float(-20 * np.log10(mag[below[0]])) if below.size else float('inf')
    return {'phase_margin': pm, 'gain_margin': gm, 'crossover': float(_W[k]),
            'crossings': int(cross.size)}


def _design(wc: float, pm: float, G: complex, a: float = 4.0, b: float = 10.0,
            pi_fallback: bool = False) -> tuple | None:
    """Solve ``L(j wc) = exp(j (pm - 180 deg))`` for kp, kd with ki = kp wc / a, wd = b wc."""
    target = np.exp(1j * np.radians(pm - 180.0)) / G
    wd = b * wc
    d = wd * 1j * wc / (1j * wc + wd)
    p = 1.0 - 1j / a
    M = np.array([[p.real, d.real], [p.imag, d.imag]])
    kp, kd = np.linalg.solve(M, [target.real, target.imag])
    if kd < 0 and pi_fallback:
        # The plant alone already has more phase than needed: a PI at |L(j wc)| = 1.
        kp, kd = 1.0 / abs(p * G), 0.0
    if kp <= 0 or kd < 0:
        return None
    return (float(kp), float(kp * wc / a), float(kd), float(wd))


def _peak_sensitivity(gains: tuple, Gw: np.ndarray) -> float:
    return float(np.max(1.0 / np.abs(1.0 + pid_response(gains, _W) * Gw)))


def loop_shaping(plant: PlantParams | None = None, controller: ControllerParams | None = None,
                 phase_margin: float = 60.0,
                 bounds: Mapping[str, tuple[float, float]] | None = None) -> Baseline:
    """
    Return a PIDF with the given phase margin (``pidtune``'s 60 deg goal).

    For a crossover ``wc`` the PIDF ``kp + ki/s + kd wd s/(s + wd)`` with ``ki = kp wc / 4``
    (the integral zero two octaves below crossover) and ``wd = 10 wc`` is solved for the
    ``kp, kd`` that put ``L(j wc)`` at magnitude 1 and the phase that gives the margin.
    Without ``bounds``: among the crossovers whose design has exactly that phase margin (within
    2 deg), one gain crossover and at least 6 dB gain margin, the one with the smallest peak
    sensitivity ``Ms = max |1 / (1 + L)|`` (the most robust).  With ``bounds``: the fastest
    crossover whose design (a PI where the plant's own phase suffices) keeps at least that
    phase margin with every gain inside the bounds (``wd`` clipped to its range).

    Parameters
    ----------
    plant, controller : optional
        The drive and the current loop (defaults: the paper's).
    phase_margin : float
        deg.
    bounds : mapping, optional
        ``gene -> (low, high)``.

    Raises
    ------
    ValueError
        When no crossover frequency gives an acceptable design.

    """
    wcs = np.logspace(-1, 3, 500)
    G = velocity_plant(wcs, plant, controller)
    Gw = velocity_plant(_W, plant, controller)
    best, best_key = None, None
    for wc, g in zip(wcs, G):
        gains = _design(float(wc), phase_margin, complex(g), pi_fallback=bounds is not None)
        if gains is None:
            continue
        if bounds is not None:
            gains = gains[:3] + (float(np.clip(gains[3], *bounds['wd'])),)
            if any(not bounds[n][0] <= v <= bounds[n][1]
                   for n, v in zip(('kp', 'ki', 'kd'), gains[:3])):
                continue
        m = margins(gains, _plant_response=Gw)
        if m['crossings'] != 1 or m['gain_margin'] < 6.0:
            continue
        if bounds is None:
            if abs(m['phase_margin'] - phase_margin) > 2.0:
                continue
            key = -_peak_sensitivity(gains, Gw)
        else:
            if m['phase_margin'] < phase_margin - 0.5:
                continue
            key = wc
        if best_key is None or key > best_key:
            best, best_key = (gains, m), key
    if best is None:
        raise ValueError(f'no PIDF reaches a {phase_margin:g} deg phase margin'
                         + (' inside the bounds' if bounds is not None else ''))
    gains, m = best
    ms = _peak_sensitivity(gains, Gw)
    if bounds is None:
        name = f'loop-shaping {phase_margin:g} deg'
        note = (f'{phase_margin:g} deg phase margin at the crossover with the smallest peak '
                f'sensitivity (Ms = {ms:.2f}); ki = kp wc / 4, wd = 10 wc')
    else:
        name = f'loop-shaping {phase_margin:g} deg, GA bounds'
        note = (f'fastest crossover keeping >= {phase_margin:g} deg phase margin with the gains '
                f'inside the GA bounds (Ms = {ms:.2f})')
    return Baseline(name=name, gains=gains, phase_margin=m['phase_margin'],
                    gain_margin=m['gain_margin'], crossover=m['crossover'], note=note)


def ziegler_nichols(plant: PlantParams | None = None,
                    controller: ControllerParams | None = None) -> Baseline:
    """
    Return the Ziegler-Nichols ultimate-gain PID, read off the frequency response.

    ``Ku = 1 / |G(j w180)|`` and ``Tu = 2 pi / w180`` at the phase crossover; ``kp = 0.6 Ku``,
    ``Ti = Tu / 2``, ``Td = Tu / 8``, derivative filter ``wd = 10 / Td``.
    """
    G = velocity_plant(_W, plant, controller)
    phase = np.unwrap(np.angle(G))
    k = np.flatnonzero((phase[:-1] > -np.pi) & (phase[1:] <= -np.pi))
    if k.size == 0:
        raise ValueError('the velocity loop has no phase crossover: no ultimate gain')
    w180 = float(_W[k[0]])
    ku, tu = 1.0 / float(abs(G[k[0]])), 2.0 * np.pi / w180
    kp, ti, td = 0.6 * ku, tu / 2.0, tu / 8.0
    gains = (kp, kp / ti, kp * td, 10.0 / td)
    m = margins(gains, plant, controller)
    return Baseline(name='Ziegler-Nichols', gains=tuple(float(g) for g in gains),
                    phase_margin=m['phase_margin'], gain_margin=m['gain_margin'],
                    crossover=m['crossover'],
                    note=f'ultimate gain Ku = {ku:.3g} at {w180:.3g} rad/s (Tu = {tu * 1e3:.3g} '
                         'ms); kp = 0.6 Ku, Ti = Tu/2, Td = Tu/8, wd = 10/Td')


def baselines(plant: PlantParams | None = None, controller: ControllerParams | None = None,
              bounds: Mapping[str, tuple[float, float]] | None = None) -> list[Baseline]:
    """Return the classical designs: loop-shaping (free and within ``bounds``), Ziegler-Nichols."""
    out = [loop_shaping(plant, controller)]
    if bounds is not None:
        try:
            out.append(loop_shaping(plant, controller, bounds=bounds))
        except ValueError:
            pass
    out.append(ziegler_nichols(plant, controller))
    return out
