# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The protection envelope of the controller's tick: latched in the tick of the breach, held.

The references are a run with the envelope off (the breach tick is the first sample beyond the
limit there, since the two runs are equal up to it) and a plain-Python re-implementation of the
law of docs/controller.md replayed on the recorded measurements.
"""

import numpy as np
import pytest
from test_core_closed_loop import documented_tick

from dcmotor_ros.core.config import ControllerParams, PAPER_GAINS, PlantParams, replace
from dcmotor_ros.core.controller import (BRAKE_FRACTION, controller_step, N_CTRL_STATES, pack,
                                         trip_signal, trip_value, TRIP_SIGNALS)
from dcmotor_ros.core.simulate import Scenario, simulate

#: Limits that the paper's step (36.652 rad/s, up to 497 A measured) crosses.
TRIP_CURRENT = 300.0
TRIP_VELOCITY = 30.0
FIELDS = ('velocity', 'velocity_true', 'current', 'voltage')


def envelope_tick(s, c: ControllerParams, gains, r, w_m, i_m):
    """One tick with the envelope, in plain Python (conditional anti-windup); returns u, s."""
    integ, filt, integ_c, q, sig, val = s
    if sig == 0:
        if c.trip_current > 0 and abs(i_m) > c.trip_current:
            sig, val = 1, i_m
        elif c.trip_velocity > 0 and abs(w_m) > c.trip_velocity:
            sig, val = 2, w_m
    if sig == 0:
        return documented_tick(s, c, gains, r, w_m, i_m)[:2]
    ks = c.current_sensor_gain
    envelope = c.trip_current if c.trip_current > 0 else c.current_limit
    lim = ks * BRAKE_FRACTION * min(envelope, c.current_limit)
    ref = max(-lim, min(lim, -ks * c.trip_brake_gain * w_m))
    e_i = ref - ks * i_m
    cc = c.current_kp * e_i + integ_c + c.back_emf_gain * w_m
    u = max(-c.voltage_limit, min(c.voltage_limit, cc))
    if not (cc != u and e_i * cc > 0.0):
        integ_c += c.current_ki * c.dt * e_i
    return u, (0.0, 0.0, integ_c, ref, sig, val)


def kernel_states(c: ControllerParams, r, w_m, i_m) -> np.ndarray:
    """Run the compiled tick over measurement sequences; return its states, (T, 6)."""
    P, S = pack(c), np.zeros((1, N_CTRL_STATES))
    out = []
    for rk, wk, ik in zip(r, w_m, i_m):
        controller_step(S, P, rk, wk, ik)
        out.append(S[0].copy())
    return np.array(out)


def replay(c: ControllerParams, gains, r, w_m, i_m):
    """Run :func:`envelope_tick` over measurement sequences; return commands and states."""
    s = (0.0,) * N_CTRL_STATES
    u, states = [], []
    for rk, wk, ik in zip(r, w_m, i_m):
        uk, s = envelope_tick(s, c, gains, rk, wk, ik)
        u.append(uk)
        states.append(s)
    return np.array(u), np.array(states)


@pytest.mark.parametrize('signal, limits, measured', [
    ('current', {'trip_current': TRIP_CURRENT}, 'current'),
    ('velocity', {'trip_velocity': TRIP_VELOCITY}, 'velocity'),
    ('current', {'trip_current': TRIP_CURRENT, 'trip_velocity': TRIP_VELOCITY}, 'current'),
])
def test_breach_latches_in_the_tick_it_happens(signal, limits, measured):
    plant, free = PlantParams(), ControllerParams()
    ctrl = replace(free, **limits)
    base, resp = simulate(plant, free), simulate(plant, ctrl)
    limit = limits[f'trip_{signal}']
    k = int(np.flatnonzero(np.abs(getattr(base, measured)[0]) > limit)[0])
    assert 0 < k < resp.t.size - 100
    assert base.trip_tick[0] == -1 and base.trip_signal[0] == 0
    assert resp.trip_tick[0] == k and TRIP_SIGNALS[resp.trip_signal[0]] == signal
    # Equal up to the breach; the command of the breach tick is already the brake's.
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(resp, name)[0, :k], getattr(base, name)[0, :k])
    np.testing.assert_array_equal(resp.current[0, :k + 1], base.current[0, :k + 1])
    assert resp.voltage[0, k] < base.voltage[0, k]
    # The independent law on the recorded measurements gives every command and the latch.
    u, states = replay(ctrl, ctrl.gains, resp.reference[0], resp.velocity[0], resp.current[0])
    np.testing.assert_allclose(resp.voltage[0], u, rtol=1e-12, atol=1e-12)
    assert np.all(states[:k, 4] == 0) and np.all(states[k:, 4] == TRIP_SIGNALS.index(signal))
    assert states[k, 5] == getattr(resp, measured)[0, k]


@pytest.mark.parametrize('limits', [{'trip_current': TRIP_CURRENT},
                                    {'trip_velocity': TRIP_VELOCITY}])
def test_safe_state_brakes_within_the_envelope(limits):
    ctrl = replace(ControllerParams(), **limits)
    resp = simulate(PlantParams(), ctrl)
    k = resp.trip_tick[0]
    states = kernel_states(ctrl, resp.reference[0], resp.velocity[0], resp.current[0])
    envelope = min(limits.get('trip_current', ctrl.current_limit), ctrl.current_limit)
    ref = states[k:, 3] / ctrl.current_sensor_gain
    # The reference brakes (against the motion) within the fraction of the envelope: the
    # setpoint is 0 and the gains under test are out; by hand in the breach tick.
    bound = BRAKE_FRACTION * envelope
    assert np.max(np.abs(ref)) <= bound * (1 + 1e-12)
    assert np.all(ref * resp.velocity[0, k:] <= 0.0)
    brake = -ctrl.trip_brake_gain * resp.velocity[0, k]
    assert ref[0] == pytest.approx(max(-bound, min(bound, brake)), rel=1e-12)
    assert np.all(states[k:, :2] == 0.0)
    # The measured current is back within the envelope after 50 ms, and the drive stops.
    assert np.max(np.abs(resp.current[0, k + 50:])) <= envelope
    assert abs(resp.velocity_true[0, -1]) < 0.01
    assert np.all(resp.reference[0] > 30.0)  # ... although the setpoint stays up


def test_latch_held_until_the_state_is_reset():
    ctrl = replace(ControllerParams(), trip_current=TRIP_CURRENT, trip_velocity=TRIP_VELOCITY)
    P = pack(ctrl)
    S = np.zeros((1, N_CTRL_STATES))
    r = 36.652
    controller_step(S, P, r, 5.0, 100.0)
    assert trip_signal(S)[0] == 0
    # Both signals beyond in one tick: the current is named.
    controller_step(S, P, r, -31.0, -301.5)
    assert trip_signal(S)[0] == 1 and trip_value(S)[0] == -301.5
    # Measurements back inside the envelope do not release it: the brake goes on.
    s = tuple(S[0])
    for w_m, i_m in ((10.0, 50.0), (0.0, 0.0), (-2.0, 10.0)):
        u = controller_step(S, P, r, w_m, i_m)[0]
        expected, s = envelope_tick(s, ctrl, ctrl.gains, r, w_m, i_m)
        assert u == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert trip_signal(S)[0] == 1 and trip_value(S)[0] == -301.5
    # A reset of the state re-arms it: the law of the gains again, as from rest.
    S[:] = 0.0
    fresh = np.zeros((1, N_CTRL_STATES))
    assert controller_step(S, P, r, 0.0, 0.0)[0] == controller_step(fresh, P, r, 0.0, 0.0)[0]
    assert trip_signal(S)[0] == 0
    controller_step(S, P, r, 30.5, 0.0)
    assert trip_signal(S)[0] == 2 and trip_value(S)[0] == 30.5


def test_off_when_zero():
    plant = PlantParams()
    gains = np.array(list(PAPER_GAINS.values()))
    off = simulate(plant, ControllerParams(), gains)
    beyond = simulate(plant, replace(ControllerParams(), trip_current=1e5, trip_velocity=1e6),
                      gains)
    assert np.all(off.trip_tick == -1) and np.all(off.trip_signal == 0)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(off, name), getattr(beyond, name))
    # The same runs cross any small limit at once.
    low = simulate(plant, replace(ControllerParams(), trip_current=1.0), gains)
    assert np.all((low.trip_tick >= 0) & (low.trip_tick < 10))


def test_batch_reports_each_row():
    plant = [PlantParams(), replace(PlantParams(), inertia=3.0)]
    ctrl = replace(ControllerParams(), trip_current=TRIP_CURRENT)
    gains = np.array([PAPER_GAINS['itae'], (1.0, 0.5, 0.0, 1.0)])
    resp = simulate(plant, ctrl, gains, Scenario(horizon=1.0))
    assert resp.trip_tick.shape == (4,) and list(resp.trip_signal) == [1, 1, 0, 0]
    for i in range(4):
        one = simulate(plant[resp.variant[i]], ctrl, gains[resp.individual[i]],
                       Scenario(horizon=1.0))
        row = resp.row(i)
        assert row.trip_tick[0] == one.trip_tick[0] and row.trip_signal[0] == one.trip_signal[0]
        np.testing.assert_array_equal(row.voltage, one.voltage)
