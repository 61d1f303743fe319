# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
PNG figures of responses and tuning runs (matplotlib, headless Agg backend).

Kept out of the core so that the core does not import matplotlib.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dcmotor_ros.core.margins import Margins  # noqa: E402

__all__ = ['plot_response', 'plot_velocity_overlay', 'plot_convergence',
           'plot_convergence_grid', 'plot_live_vs_model', 'plot_margins']


def plot_response(path: str | os.PathLike, t: np.ndarray, velocity: np.ndarray,
                  current: np.ndarray, voltage: np.ndarray, reference: np.ndarray,
                  labels: Sequence[str] | None = None, title: str = '',
                  velocity_true: np.ndarray | None = None) -> str:
    """
    Write velocity, current and voltage against time to a PNG.

    Parameters
    ----------
    path : path-like
        Output PNG.
    t : ndarray, shape (T,)
        Time, s.
    velocity, current, voltage, reference : ndarray, shape (R, T) or (T,)
        Measured velocity (rad/s), measured current (A), converter command (V), setpoint
        (rad/s); one line per row.
    labels : sequence of str, optional
        Legend of each row.
    title : str
        Figure title.
    velocity_true : ndarray, optional
        Shaft velocity (rad/s), drawn dashed.

    Returns
    -------
    str
        The path written.

    """
    velocity, current, voltage, reference = (np.atleast_2d(a) for a in
                                             (velocity, current, voltage, reference))
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7), constrained_layout=True)
    for i in range(velocity.shape[0]):
        label = labels[i] if labels else None
        line, = axes[0].plot(t, velocity[i], label=label)
        if velocity_true is not None:
            axes[0].plot(t, np.atleast_2d(velocity_true)[i], '--', color=line.get_color(),
                         lw=0.8)
        axes[1].plot(t, current[i], color=line.get_color())
        axes[2].plot(t, voltage[i], color=line.get_color())
    axes[0].plot(t, reference[0], 'k:', lw=1.0, label='setpoint')
    axes[0].set_ylabel('velocity [rad/s]')
    axes[1].set_ylabel('current [A]')
    axes[2].set_ylabel('converter command [V]')
    axes[2].set_xlabel('time [s]')
    axes[0].legend(loc='lower right', fontsize='small')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)


def plot_velocity_overlay(path: str | os.PathLike, t: np.ndarray, velocity: np.ndarray,
                          reference: np.ndarray, labels: Sequence[str], title: str = '') -> str:
    """Write several velocity responses against the setpoint to one PNG; return the path."""
    velocity = np.atleast_2d(velocity)
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    for i in range(velocity.shape[0]):
        ax.plot(t, velocity[i], label=labels[i])
    ax.plot(t, np.atleast_2d(reference)[0], 'k:', lw=1.0, label='setpoint')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('velocity [rad/s]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='lower right', fontsize='small')
    if title:
        ax.set_title(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)


def _convergence_axes(ax, histories: dict[str, Sequence[dict]], penalty: float) -> None:
    for label, hist in histories.items():
        ev = np.array([h['evaluations'] for h in hist], dtype=float)
        best = np.array([h['best'] for h in hist], dtype=float)
        mean = np.array([h['mean'] if h['mean'] is not None else np.nan for h in hist],
                        dtype=float)
        best[best >= penalty] = np.nan
        mean[mean >= penalty] = np.nan
        line, = ax.plot(ev, best, label=f'{label}: best')
        ga = np.array([h['phase'] in ('init', 'ga') for h in hist])
        ax.plot(ev[ga], mean[ga], ':', color=line.get_color(), label=f'{label}: mean')
        if (~ga).any():
            ax.plot(ev[~ga], best[~ga], '.', color=line.get_color(), ms=3)
    ax.set_yscale('log')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(loc='upper right', fontsize='small')


def plot_convergence(path: str | os.PathLike, histories: dict[str, Sequence[dict]],
                     title: str = '', penalty: float = 1e6) -> str:
    """
    Write the best (solid) and generation-mean (dotted) cost against evaluations to a PNG.

    Parameters
    ----------
    path : path-like
        Output PNG.
    histories : dict
        ``label -> history`` (a GA result's ``history``: dicts with ``evaluations``, ``best``,
        ``mean``, ``phase``); one pair of lines per label, polish steps as dots.
    title : str
        Figure title.
    penalty : float
        Costs at or above this (penalized individuals) are left out of the plot.

    Returns
    -------
    str
        The path written.

    """
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    _convergence_axes(ax, histories, penalty)
    ax.set_xlabel('cost evaluations')
    ax.set_ylabel('cost')
    if title:
        ax.set_title(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)


def plot_convergence_grid(path: str | os.PathLike,
                          panels: dict[str, dict[str, Sequence[dict]]],
                          penalty: float = 1e6) -> str:
    """Write one convergence panel (as :func:`plot_convergence`) per entry; return the path."""
    n = len(panels)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(11, 3.2 * rows), squeeze=False,
                             constrained_layout=True)
    for ax, (title, histories) in zip(axes.ravel(), panels.items()):
        _convergence_axes(ax, histories, penalty)
        ax.set_title(title)
        ax.set_xlabel('cost evaluations')
        ax.set_ylabel('cost')
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return os.fspath(path)


def plot_live_vs_model(path: str, recs: Sequence[tuple[dict, Any]], rows: Sequence[int],
                       model: Any, setpoint: float) -> str:
    """
    Plot the velocity of each hybrid candidate on the live loop (solid) and the model (dashed).

    ``recs`` pairs each candidate's row with its live recording, ``rows`` are their rows in the
    model's response ``model``.
    """
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    for (h, r), i in zip(recs, rows):
        n = min(r.t.size, model.t.size)
        line, = ax.plot(r.t[:n], r.velocity[:n], label=f'#{i} live loop ({r.rig})')
        ax.plot(model.t[:n], model.velocity[i, :n], '--', color=line.get_color(), lw=1.0,
                label=f'#{i} model')
    ax.plot(model.t, np.full(model.t.size, setpoint), 'k:', lw=1.0, label='setpoint')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('velocity [rad/s]')
    ax.set_title('hybrid: top candidates, model (dashed) vs live loop (solid)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='lower right', fontsize='small', ncol=2)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _phase_deg(m: Margins) -> np.ndarray:
    """Unwrap the loop's phase, in deg, on the branch where the margins read it."""
    phase = np.degrees(np.unwrap(np.angle(m.response)))
    if m.crossover_rad_s is not None:
        at, target = m.crossover_rad_s, m.phase_margin_deg - 180.0
    elif m.phase_crossover_rad_s is not None:
        at, target = m.phase_crossover_rad_s, -180.0
    else:
        at, target = m.omega[0], np.remainder(phase[0], -360.0)
    here = np.interp(np.log(at), np.log(m.omega), phase)
    return phase + 360.0 * np.round((target - here) / 360.0)


def plot_margins(path: str | os.PathLike, m: Margins, title: str = '') -> str:
    """
    Write the Bode plot of the velocity loop with its margins marked to a PNG.

    Parameters
    ----------
    path : path-like
        Output PNG.
    m : Margins
        The loop's margins and frequency response (:func:`dcmotor_ros.core.margins.margins`).
    title : str
        Figure title (the margins are added to it).

    Returns
    -------
    str
        The path written.

    """
    with np.errstate(divide='ignore'):
        mag = 20.0 * np.log10(np.abs(m.response))
    phase = _phase_deg(m)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), constrained_layout=True)
    ax_m.semilogx(m.omega, mag)
    ax_p.semilogx(m.omega, phase)
    ax_m.axhline(0.0, color='k', lw=0.8)
    ax_p.axhline(-180.0, color='k', lw=0.8)
    if m.phase_crossover_rad_s is not None:
        w = m.phase_crossover_rad_s
        for ax in (ax_m, ax_p):
            ax.axvline(w, color='C3', ls=':', lw=1.0)
        ax_m.annotate('', xy=(w, 0.0), xytext=(w, -m.gain_margin_db),
                      arrowprops={'arrowstyle': '<->', 'color': 'C3'})
        ax_m.text(w, -m.gain_margin_db / 2.0, f' GM {m.gain_margin_db:.3g} dB', color='C3',
                  va='center')
    if m.crossover_rad_s is not None:
        w = m.crossover_rad_s
        for ax in (ax_m, ax_p):
            ax.axvline(w, color='C2', ls=':', lw=1.0)
        ax_p.annotate('', xy=(w, -180.0), xytext=(w, m.phase_margin_deg - 180.0),
                      arrowprops={'arrowstyle': '<->', 'color': 'C2'})
        ax_p.text(w, m.phase_margin_deg / 2.0 - 180.0,
                  f' PM {m.phase_margin_deg:.3g} deg\n delay margin {m.delay_margin_s:.3g} s',
                  color='C2', va='center')
    ax_m.set_ylabel('|L| [dB]')
    ax_p.set_ylabel('phase of L [deg]')
    ax_p.set_xlabel('frequency [rad/s] (up to Nyquist)')
    finite = mag[np.isfinite(mag)]
    if finite.size:
        ax_m.set_ylim(max(finite.min(), -120.0) - 5.0, min(finite.max(), 120.0) + 5.0)
    for ax in (ax_m, ax_p):
        ax.grid(True, which='both', alpha=0.3)
    stable = 'stable' if m.closed_loop_stable else 'UNSTABLE'
    ax_m.set_title(f'{title}\nvelocity loop (linearized), closed loop {stable}' if title else
                   f'velocity loop (linearized), closed loop {stable}')
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return os.fspath(path)
