# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The current loop honours its limit: the true armature current stays within current_limit.

The gain sets are the worst of ``bench/bench_safety.py`` (seed 2026, 500 sets per bounds set)
before and after the back-emf compensation and the slew limit of the current reference
(docs/controller.md), rounded to 4 digits.
"""

import pathlib

import numpy as np
import pytest

from dcmotor_ros.commands.simulate import load_config
from dcmotor_ros.core.config import ControllerParams, PlantParams, replace
from dcmotor_ros.core.controller import controller_step, N_CTRL_STATES, pack
from dcmotor_ros.core.plant import DiscretePlant, plant_output, plant_step
from dcmotor_ros.core.simulate import Scenario, simulate

RIGS = pathlib.Path(__file__).resolve().parent.parent / 'config' / 'rigs'
#: Worst under the clamp alone (paper bounds, delay 0 and 1; opened bounds, delay 0 and 1; laggy
#: rig).
WORST_CLAMP_ONLY = [(8.134, 43.7, 9.628, 14.38), (4.775, 21.98, 9.992, 37.4),
                    (497.2, 1.191, 0.1722, 136.2), (493.4, 378.0, 2.204, 515.4),
                    (420.2, 183.4, 0.5193, 93.87)]
#: Worst under the full law: clamp, back-emf compensation, slew limit (model, sticky rig).
WORST_FULL_LAW = [(350.1, 153.6, 6.509, 57.18), (9.589, 82.31, 8.493, 24.97),
                  (374.5, 613.5, 8.727, 91.19)]
GAINS = np.array(WORST_CLAMP_ONLY + WORST_FULL_LAW)
LIMIT_MARGIN = 1.05


def plants():
    """Return the paper's plant and each shipped rig (name, plant, controller)."""
    out = [('model', PlantParams(), ControllerParams())]
    for path in sorted(RIGS.glob('*.yaml')):
        out.append((path.stem, *load_config([str(path)])))
    return out


@pytest.mark.parametrize('delay', [0, 1])
@pytest.mark.parametrize('name, plant, ctrl', plants(), ids=[p[0] for p in plants()])
def test_worst_gain_sets_stay_within_the_limit(name, plant, ctrl, delay):
    resp = simulate(replace(plant, command_delay=delay), ctrl, GAINS, Scenario())
    ratio = resp.current_peak / ctrl.current_limit
    assert np.all(ratio <= LIMIT_MARGIN), dict(zip(map(tuple, GAINS), ratio))
    # The limit is reached: the sets are hard ones, not sets the limit never concerns.
    assert np.max(ratio) > 0.95


@pytest.mark.parametrize('delay', [0, 1])
def test_the_clamp_alone_overshoots_on_the_same_sets(delay):
    # Without back-emf compensation and slew limit the same sets overshoot: the test above
    # would fail on the law without its current-limit terms.
    bare = ControllerParams(back_emf_gain=0.0, current_slew_rate=0.0)
    resp = simulate(replace(PlantParams(), command_delay=delay), bare,
                    np.array(WORST_CLAMP_ONLY[:4]), Scenario())
    assert np.max(resp.current_peak / bare.current_limit) > 1.1


def test_current_peak_is_the_largest_armature_current_at_the_samples():
    # The public per-tick functions, run by hand as the nodes run them, give the same peak.
    p, c = replace(PlantParams(), command_delay=1), ControllerParams()
    resp = simulate(p, c, GAINS[:2])
    dplant = DiscretePlant.from_params(p)
    X = dplant.rest(2)
    S = np.zeros((2, N_CTRL_STATES))
    P = pack(c, GAINS[:2])
    peak = np.zeros(2)
    for r in resp.reference[0]:
        peak = np.maximum(peak, np.abs(X[:, 1]))
        y = plant_output(X, dplant)
        plant_step(dplant, X, controller_step(S, P, [r, r], y[:, 0], y[:, 1]), np.zeros(2))
    np.testing.assert_array_equal(resp.current_peak, peak)
    # The sensor (lagged) never shows the whole peak.
    assert np.all(np.max(np.abs(resp.current), axis=1) < resp.current_peak)


def independent_ticks(c: ControllerParams, gains, r, w_m, i_m):
    """Re-implement the law of docs/controller.md for a few ticks; return the commands."""
    kp, ki, kd, wd = gains
    ks, kt, dt = c.current_sensor_gain, c.tacho_gain, c.dt
    lim = ks * c.current_limit
    band = ks * c.current_slew_band * c.current_limit
    step = ks * c.current_slew_rate * dt
    integ = filt = integ_c = ref = 0.0
    out = []
    for rk, wk, ik in zip(r, w_m, i_m):
        e = kt * (rk - wk)
        v = kp * e + integ + kd * wd * (e - filt)
        v_s = max(min(max(-lim, min(lim, v)), max(ref, band) + step), min(ref, -band) - step)
        e_i = v_s - ks * ik
        cc = c.current_kp * e_i + integ_c + c.back_emf_gain * wk
        u = max(-c.voltage_limit, min(c.voltage_limit, cc))
        filt += (1.0 - np.exp(-wd * dt)) * (e - filt)
        if not (v != v_s and e * v > 0.0):
            integ += ki * dt * e
        if not (cc != u and e_i * cc > 0.0):
            integ_c += c.current_ki * dt * e_i
        ref = v_s
        out.append((u, v_s))
    return np.array(out)


def test_law_against_an_independent_reimplementation():
    # A setpoint step, then a reversal: the reference is slew limited beyond the band on the way
    # up and on the way down, and the back-emf term acts on the measured velocity.
    c = ControllerParams()
    gains = c.gains
    r = [36.652] * 6 + [-36.652] * 6
    w_m = np.linspace(0.0, 20.0, 12)
    i_m = np.linspace(0.0, 300.0, 12)
    expected = independent_ticks(c, gains, r, w_m, i_m)
    S = np.zeros((1, N_CTRL_STATES))
    P = pack(c, [gains])
    got = np.array([(controller_step(S, P, [rk], [wk], [ik])[0], S[0, 3])
                    for rk, wk, ik in zip(r, w_m, i_m)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    # First tick by hand: the reference jumps to the band plus one slew step (1.5 V + 0.1912 V
    # of current sensor, 177 A), the command is current_kp times that.
    first = c.current_sensor_gain * (0.3 * 523.0 + 20000.0 * 1e-3)
    assert got[0, 1] == pytest.approx(first, rel=1e-12)
    assert got[0, 0] == pytest.approx(c.current_kp * first, rel=1e-12)
    # The slew limit binds in both directions: the reference moves by one step per tick.
    moves = np.diff(got[:, 1])
    step = c.current_sensor_gain * 20.0
    assert np.sum(np.isclose(moves, step)) >= 3 and np.sum(np.isclose(moves, -step)) >= 3
