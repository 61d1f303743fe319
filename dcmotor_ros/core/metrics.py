# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Performance metrics of step responses, batched, and the seed paper's error models.

All functions take arrays shaped (R, T) (rows of a batch, samples) and a time vector (T,), and
return one value per row.  Integrals are trapezoidal sums with the sample period, so a cost does
not depend on the sample rate; times are in seconds, velocities in rad/s.

The paper's five error models (:data:`PAPER_MODELS`) come twice: as intended (``itse``,
``itae``, ``peak_overshoot``, ``abs_error``, ``squared_error``) and as literally coded in the
paper (the same names with ``_paper``: no dt, ``itse_paper`` squares the velocity, not the
error; each one in docs/reproduce.md).  The reference is the setpoint in rad/s; the paper's is
183.26 / 5 x command (36.652 rad/s for 1 V).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

__all__ = ['iae', 'ise', 'itae', 'itse', 'overshoot', 'rise_time', 'settling_time',
           'steady_state_error', 'peak', 'peak_time', 'effort', 'step_info', 'METRICS',
           'PAPER_MODELS', 'evaluate', 'metric_names', 'metrics_of']


def _as2d(a: np.ndarray) -> np.ndarray:
    return np.atleast_2d(np.asarray(a, dtype=float))


def _final(r: np.ndarray) -> np.ndarray:
    """Return the final setpoint of each row, shape (R,)."""
    return _as2d(r)[:, -1]


def _error(y: np.ndarray, r: np.ndarray) -> np.ndarray:
    return _as2d(r) - _as2d(y)


def _integrate(f: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.trapezoid(f, t, axis=-1)


def iae(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Integral of the absolute error, rad."""
    return _integrate(np.abs(_error(y, r)), t)


def ise(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Integral of the squared error, rad^2/s."""
    return _integrate(_error(y, r) ** 2, t)


def itae(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """
    Integral of time times the absolute error, rad s.

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 1001)
    >>> float(itae(t, np.zeros((1, t.size)), np.ones((1, t.size)))[0])
    0.5

    """
    return _integrate(t * np.abs(_error(y, r)), t)


def itse(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Integral of time times the squared error, rad^2."""
    return _integrate(t * _error(y, r) ** 2, t)


def _sign(r: np.ndarray) -> np.ndarray:
    """Return the direction of each row's final setpoint (+1, or -1 for a negative one)."""
    return np.where(_final(r) < 0, -1.0, 1.0)


def peak(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Extreme value of the response in the direction of the setpoint, rad/s."""
    s = _sign(r)
    return s * np.max(_as2d(y) * s[:, None], axis=-1)


def peak_time(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Time of the extreme value in the direction of the setpoint, s."""
    return np.asarray(t)[np.argmax(_as2d(y) * _sign(r)[:, None], axis=-1)]


def _max(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.max(_as2d(y), axis=-1)


def overshoot(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Percent overshoot over the final setpoint: 100 max(0, peak - r) / |r|."""
    rf = _final(r)
    return 100.0 * np.maximum((peak(t, y, r) - rf) * _sign(r), 0.0) / np.abs(rf)


def _first_crossing(t: np.ndarray, y: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Time y first reaches ``level`` (R,), linearly interpolated; NaN if never."""
    t = np.asarray(t, dtype=float)
    above = y >= level[:, None]
    k = np.argmax(above, axis=-1)
    hit = above[np.arange(y.shape[0]), k]
    out = np.full(y.shape[0], np.nan)
    for i in np.flatnonzero(hit):
        j = k[i]
        if j == 0:
            out[i] = t[0]
            continue
        y0, y1 = y[i, j - 1], y[i, j]
        out[i] = t[j - 1] + (level[i] - y0) / (y1 - y0) * (t[j] - t[j - 1])
    return out


def rise_time(t: np.ndarray, y: np.ndarray, r: np.ndarray, lo: float = 0.1,
              hi: float = 0.9) -> np.ndarray:
    """
    Rise time from ``lo`` to ``hi`` of the final setpoint (10-90 %), s.

    Returns NaN for rows that never reach ``hi`` (for a positive setpoint; the response is
    mirrored for a negative one).

    """
    rf = _final(r)
    ys = _as2d(y) * _sign(r)[:, None]
    return _first_crossing(t, ys, hi * np.abs(rf)) - _first_crossing(t, ys, lo * np.abs(rf))


def settling_time(t: np.ndarray, y: np.ndarray, r: np.ndarray,
                  band: float = 0.02) -> np.ndarray:
    """
    Time after which the response stays within ``band`` (2 %) of the final setpoint, s.

    The time is that of the first sample of the final stretch inside the band; NaN when the
    last sample is outside (not settled within the horizon).

    """
    t = np.asarray(t, dtype=float)
    y = _as2d(y)
    rf = _final(r)
    outside = np.abs(y - rf[:, None]) > band * np.abs(rf)[:, None]
    last_out = y.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=-1)
    any_out = outside.any(axis=-1)
    idx = np.where(any_out, last_out + 1, 0)
    out = np.full(y.shape[0], np.nan)
    ok = idx < y.shape[1]
    out[ok] = t[idx[ok]]
    return out


def steady_state_error(t: np.ndarray, y: np.ndarray, r: np.ndarray,
                       tail: float = 0.05) -> np.ndarray:
    """Return the final setpoint minus the mean response over the last ``tail`` (5 %)."""
    y = _as2d(y)
    n = max(1, int(round(tail * y.shape[1])))
    return _final(r) - y[:, -n:].mean(axis=-1)


def effort(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Control effort: integral of the squared converter command, V^2 s."""
    return _integrate(_as2d(u) ** 2, t)


def _peak_overshoot(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    rf = _final(r)
    return 100.0 * np.abs(peak(t, y, r) - rf) / np.abs(rf)


def _abs_error(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.abs(peak(t, y, r) - _final(r))


def _abs_error_paper(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.abs(_max(t, y, r) - _final(r))


def _itse_paper(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.sum(np.abs((_as2d(r) - _as2d(y) ** 2) * t), axis=-1)


def _itae_paper(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.sum(np.abs(_error(y, r)) * t, axis=-1)


def _squared_error_paper(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    return np.sum(_error(y, r) ** 2, axis=-1)


Metric = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]

#: Every metric of a velocity response by name: f(t, y, r) -> (R,).  Units in the docstrings.
METRICS: dict[str, Metric] = {
    'iae': iae,
    'ise': ise,
    'itae': itae,
    'itse': itse,
    'overshoot': overshoot,
    'rise_time': rise_time,
    'settling_time': settling_time,
    'steady_state_error': steady_state_error,
    'peak': peak,
    'peak_time': peak_time,
    # The paper's error models as intended.
    'peak_overshoot': _peak_overshoot,
    'abs_error': _abs_error,
    'squared_error': ise,
    # ... and as literally coded in the paper.
    'itse_paper': _itse_paper,
    'itae_paper': _itae_paper,
    'peak_overshoot_paper': _max,
    'abs_error_paper': _abs_error_paper,
    'squared_error_paper': _squared_error_paper,
}

#: The paper's five error models in its order (section 5, Table 4).
PAPER_MODELS = ('itse', 'itae', 'peak_overshoot', 'abs_error', 'squared_error')


def metric_names() -> list[str]:
    """Return the names accepted by :func:`evaluate` (the velocity metrics and ``effort``)."""
    return sorted(METRICS) + ['effort']


def evaluate(name: str, t: np.ndarray, y: np.ndarray, r: np.ndarray,
             u: np.ndarray | None = None) -> np.ndarray:
    """
    Evaluate one named metric for every row.

    Parameters
    ----------
    name : str
        One of :func:`metric_names`.
    t : ndarray, shape (T,)
        Sample times, s.
    y : ndarray, shape (R, T)
        Velocity response, rad/s.
    r : ndarray, shape (R, T)
        Setpoint, rad/s.
    u : ndarray, shape (R, T), optional
        Converter command, V (needed by ``effort``).

    Returns
    -------
    ndarray, shape (R,)

    Raises
    ------
    KeyError
        For an unknown name; the message lists the known ones.

    """
    if name == 'effort':
        if u is None:
            raise ValueError('effort needs the converter command u')
        return effort(t, u)
    try:
        fn = METRICS[name]
    except KeyError:
        raise KeyError(f'unknown metric {name!r}; known: {", ".join(metric_names())}') from None
    return fn(t, y, r)


def step_info(t: np.ndarray, y: np.ndarray, r: np.ndarray,
              u: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """
    Step-response summary of every row, like python-control's ``step_info``.

    Returns
    -------
    dict
        ``overshoot`` (%), ``rise_time`` (s, 10-90 %), ``settling_time`` (s, 2 %),
        ``steady_state_error`` (rad/s), ``peak`` (rad/s), ``peak_time`` (s), ``iae``, ``ise``,
        ``itae``, ``itse`` and, with ``u``, ``effort`` (V^2 s); arrays of shape (R,).

    """
    names = ('overshoot', 'rise_time', 'settling_time', 'steady_state_error', 'peak',
             'peak_time', 'iae', 'ise', 'itae', 'itse')
    out = {n: METRICS[n](t, y, r) for n in names}
    if u is not None:
        out['effort'] = effort(t, u)
    return out


def metrics_of(resp: Any, row: int = 0) -> dict[str, float]:
    """
    Return the :func:`step_info` of one row of a response as plain floats.

    Parameters
    ----------
    resp
        A :class:`~dcmotor_ros.core.simulate.Response` (or anything with ``t``, ``velocity``,
        ``reference`` and ``voltage``, arrays of shape (R, T)).
    row
        The row (individual) to summarize.

    Returns
    -------
    dict[str, float]
        The metrics by name; NaN where a level is never reached.

    """
    info = step_info(resp.t, resp.velocity[row:row + 1], resp.reference[row:row + 1],
                     resp.voltage[row:row + 1])
    return {k: float(v[0]) for k, v in info.items()}
