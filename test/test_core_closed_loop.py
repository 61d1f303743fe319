# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The closed loop: an independent state-space reference, anti-windup, gain changes and batching.

The reference is the discrete-time closed loop of the equations documented in
``dcmotor_ros.core.controller`` (no clip active), assembled here as one state-space model and run
with ``scipy.signal.dlsim``; the plant in it is the tests' own continuous-time model of the
paper's drive (``references.reference_plant``), discretized with ``control.c2d(..., 'zoh')``.
"""

import math

import numpy as np
import pytest
import scipy.signal
from references import reference_plant

from dcmotor_ros.core.config import ControllerParams, PAPER_GAINS, PlantParams, replace
from dcmotor_ros.core.controller import controller_step, N_CTRL_STATES, pack
from dcmotor_ros.core.plant import DiscretePlant, N_STATES, plant_output, plant_step
from dcmotor_ros.core.simulate import Scenario, simulate

GAIN_SETS = {**PAPER_GAINS, 'fast_filter': (2.0, 20.0, 0.5, 40.0)}
FIELDS = ('velocity', 'velocity_true', 'current', 'voltage')


def reference_closed_loop(p: PlantParams, c: ControllerParams, gains) -> tuple:
    """
    Close the documented controller equations (no clip active) around the plant.

    State ``z = [x_plant (5), I, f, I_c]``, input ``[r, T_load]``, outputs
    ``[w_m, w, i_m, u, v, c]`` at tick k (v and c are the unclipped PID and PI outputs).
    Every signal is a row over ``[z, input]``.
    """
    kp, ki, kd, wd = gains
    dt = c.dt
    plant = reference_plant(p)
    n = 8

    def unit(i):
        row = np.zeros(n + 2)
        row[i] = 1.0
        return row

    w_m = np.concatenate([plant.C[0], np.zeros(5)])
    i_m = np.concatenate([plant.C[1], np.zeros(5)])
    w = np.concatenate([plant.C[2], np.zeros(5)])
    integ, filt, integ_c, r, t_load = unit(5), unit(6), unit(7), unit(8), unit(9)
    e = c.tacho_gain * (r - w_m)
    d_in = e if c.derivative_on == 'error' else -c.tacho_gain * w_m
    v = kp * e + integ + kd * wd * (d_in - filt)
    e_i = v - c.current_sensor_gain * i_m
    u = c.current_kp * e_i + integ_c + c.back_emf_gain * w_m
    alpha = 1.0 - math.exp(-wd * dt)
    nxt = np.zeros((n, n + 2))
    nxt[:5, :5] = plant.A
    nxt[:5] += np.outer(plant.B[:, 0], u) + np.outer(plant.B[:, 1], t_load)
    nxt[5] = integ + ki * dt * e
    nxt[6] = filt + alpha * (d_in - filt)
    nxt[7] = integ_c + c.current_ki * dt * e_i
    out = np.array([w_m, w, i_m, u, v, u])
    return nxt[:, :n], nxt[:, n:], out[:, :n], out[:, n:], dt


def run_reference(p, c, gains, scenario):
    """Simulate the reference on the scenario's signals; (6, T)."""
    r, tl = scenario.signals(c.dt)
    _, y, _ = scipy.signal.dlsim(reference_closed_loop(p, c, gains), np.column_stack([r, tl]))
    assert y.shape == (r.size, 6)
    return y.T


def assert_close(actual, expected, rtol):
    """Compare sample by sample, relative to the peak of the signal."""
    peak = np.max(np.abs(expected))
    assert peak > 0.0
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * peak)


def assert_no_clip(y, p, c):
    """Assert that neither the PID, its slew limit, the current PI nor the input clipped."""
    assert np.max(np.abs(y[4])) < c.current_sensor_gain * c.current_slew_band * c.current_limit
    assert np.max(np.abs(y[5])) < 0.9 * min(c.voltage_limit, p.input_limit)


SMALL_STEP = Scenario(setpoint=1.0, horizon=2.0)


@pytest.mark.parametrize('antiwindup', ['conditional', 'back_calculation', 'none'])
@pytest.mark.parametrize('derivative_on', ['error', 'measurement'])
@pytest.mark.parametrize('gain_set', sorted(GAIN_SETS))
def test_unsaturated_closed_loop_equals_dlsim(gain_set, derivative_on, antiwindup):
    p = PlantParams()
    c = ControllerParams(derivative_on=derivative_on, antiwindup=antiwindup)
    gains = GAIN_SETS[gain_set]
    y = run_reference(p, c, gains, SMALL_STEP)
    assert_no_clip(y, p, c)
    resp = simulate(p, c, [gains], SMALL_STEP)
    for i, name in enumerate(FIELDS):
        assert_close(getattr(resp, name)[0], y[i], 1e-9)


@pytest.mark.parametrize('derivative_on', ['error', 'measurement'])
def test_unsaturated_load_step_equals_dlsim(derivative_on):
    p = PlantParams(viscous_friction=0.2)
    c = ControllerParams(derivative_on=derivative_on)
    scenario = Scenario(setpoint=1.5, horizon=3.0, load_torque=30.0, load_time=1.5)
    y = run_reference(p, c, PAPER_GAINS['itae'], scenario)
    assert_no_clip(y, p, c)
    resp = simulate(p, c, [PAPER_GAINS['itae']], scenario)
    for i, name in enumerate(FIELDS):
        assert_close(getattr(resp, name)[0], y[i], 1e-9)
    # The load visibly pulls the velocity down after 1.5 s (so the load input is exercised).
    no_load = simulate(p, c, [PAPER_GAINS['itae']], replace_load(scenario, 0.0))
    assert np.max(np.abs(resp.velocity_true - no_load.velocity_true)) > 1e-3


def replace_load(s: Scenario, torque: float) -> Scenario:
    """Return the scenario with another load torque."""
    return Scenario(setpoint=s.setpoint, horizon=s.horizon, load_torque=torque,
                    load_time=s.load_time, setpoint_time=s.setpoint_time)


def test_rate_2khz_closed_loop_equals_dlsim():
    p = PlantParams(rate_hz=2000.0)
    c = ControllerParams(rate_hz=2000.0)
    y = run_reference(p, c, PAPER_GAINS['abs_error'], SMALL_STEP)
    assert_no_clip(y, p, c)
    resp = simulate(p, c, [PAPER_GAINS['abs_error']], SMALL_STEP)
    for i, name in enumerate(FIELDS):
        assert_close(getattr(resp, name)[0], y[i], 1e-9)


def test_default_step_is_saturated_and_leaves_the_linear_reference():
    # The paper's step (1 V command = 36.652 rad/s) drives the current reference into its
    # limit (523 A), so the linear reference does not apply; the tests above would prove
    # nothing if the clip were not active here.
    p, c = PlantParams(), ControllerParams()
    resp = simulate(p, c)
    y = run_reference(p, c, c.gains, Scenario())
    assert np.max(np.abs(y[4])) > 3.0 * c.current_sensor_gain * c.current_limit
    assert 0.9 * c.current_limit < np.max(resp.current) < c.current_limit
    assert np.max(np.abs(resp.velocity_true[0] - y[1])) > 1.0


# -- anti-windup ------------------------------------------------------------------------------

def documented_tick(s, c: ControllerParams, gains, r, w_m, i_m):
    """One tick of the controller docstring's equations, envelope off; returns u, new s."""
    kp, ki, kd, wd = gains
    dt = c.dt
    integ, filt, integ_c, q, *latch = s
    e = c.tacho_gain * (r - w_m)
    d_in = e if c.derivative_on == 'error' else -c.tacho_gain * w_m
    v = kp * e + integ + kd * wd * (d_in - filt)
    lim_v = c.current_sensor_gain * c.current_limit
    v_s = min(max(v, -lim_v), lim_v)
    if c.current_slew_rate > 0.0:
        band = c.current_sensor_gain * c.current_slew_band * c.current_limit
        slew = c.current_sensor_gain * c.current_slew_rate * dt
        v_s = min(max(v_s, min(q, -band) - slew), max(q, band) + slew)
    e_i = v_s - c.current_sensor_gain * i_m
    cc = c.current_kp * e_i + integ_c + c.back_emf_gain * w_m
    u = min(max(cc, -c.voltage_limit), c.voltage_limit)

    def aw(integral, inc, unsat, sat, err, tt):
        if c.antiwindup == 'back_calculation':
            return integral + inc + dt / tt * (sat - unsat)
        if c.antiwindup == 'conditional' and sat != unsat and err * unsat > 0.0:
            return integral
        return integral + inc

    filt_new = filt + (1.0 - math.exp(-wd * dt)) * (d_in - filt)
    integ_new = aw(integ, ki * dt * e, v, v_s, e, c.tracking_time)
    integ_c_new = aw(integ_c, c.current_ki * dt * e_i, cc, u, e_i, c.current_tracking_time)
    return u, (integ_new, filt_new, integ_c_new, v_s, *latch), (v, v_s, e, cc, e_i)


# Gains and a current PI under which both loops spend 15-85 % of input_sequence saturated.
SEQUENCE_GAINS = (1.5, 5.0, 1.0, 20.0)
CURRENT_PI = {'current_kp': 1.0, 'current_ki': 20.0}


@pytest.fixture(scope='module')
def input_sequence():
    """Measurements that wander through both saturations and back; seeded."""
    rng = np.random.default_rng(20260204)
    k = np.arange(3000)
    r = 40.0 * np.sign(np.sin(2 * np.pi * k / 700.0))
    w_m = 40.0 * np.sin(2 * np.pi * k / 1100.0) + rng.normal(0.0, 2.0, k.size)
    i_m = 600.0 * np.sin(2 * np.pi * k / 450.0) + rng.normal(0.0, 10.0, k.size)
    return r, w_m, i_m


@pytest.mark.parametrize('derivative_on', ['error', 'measurement'])
@pytest.mark.parametrize('antiwindup', ['conditional', 'back_calculation', 'none'])
def test_controller_tick_follows_documented_equations(input_sequence, antiwindup, derivative_on):
    c = ControllerParams(antiwindup=antiwindup, derivative_on=derivative_on, **CURRENT_PI)
    gains = SEQUENCE_GAINS
    P = pack(c, [gains])
    S = np.zeros((1, N_CTRL_STATES))
    s = (0.0,) * N_CTRL_STATES
    saturated = [0, 0]
    n = input_sequence[0].size
    got, expected = np.empty((n, 1 + N_CTRL_STATES)), np.empty((n, 1 + N_CTRL_STATES))
    for k, (r, w_m, i_m) in enumerate(zip(*input_sequence)):
        got[k, 0] = controller_step(S, P, [r], [w_m], [i_m])[0]
        got[k, 1:] = S[0]
        expected[k, 0], s, (v, v_s, _, cc, _) = documented_tick(s, c, gains, r, w_m, i_m)
        expected[k, 1:] = s
        saturated[0] += v != v_s
        saturated[1] += cc != expected[k, 0]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    # Both loops spent a good part of the run in saturation and a good part out of it.
    assert 0.1 * n < saturated[0] < 0.9 * n
    assert 0.1 * n < saturated[1] < 0.9 * n


def test_conditional_never_integrates_further_into_saturation(input_sequence):
    c = ControllerParams(antiwindup='conditional', **CURRENT_PI)
    gains = SEQUENCE_GAINS
    P = pack(c, [gains])
    S = np.zeros((1, N_CTRL_STATES))
    counts = {'frozen': 0, 'unwinding': 0, 'linear': 0}
    for r, w_m, i_m in zip(*input_sequence):
        before = S[0].copy()
        u, _, (v, v_s, e, cc, e_i) = documented_tick(tuple(before), c, gains, r, w_m, i_m)
        controller_step(S, P, [r], [w_m], [i_m])
        # The reference is limited by its clamp and by its slew limit alike.
        for value, sat, err, idx, inc in ((v, v_s, e, 0, gains[1] * c.dt * e),
                                          (cc, u, e_i, 2, c.current_ki * c.dt * e_i)):
            if value != sat and err * value > 0.0:
                counts['frozen'] += 1
                assert S[0, idx] == before[idx]
            else:
                counts['unwinding' if value != sat else 'linear'] += 1
                assert S[0, idx] == pytest.approx(before[idx] + inc, rel=1e-12, abs=1e-15)
    assert counts['frozen'] > 100 and counts['linear'] > 100 and counts['unwinding'] > 10, \
        counts


def held_ticks(c: ControllerParams, gains, ticks, r, w_m=0.0, i_m=0.0):
    """Run ``ticks`` controller ticks on held measurements; return the final state."""
    P = pack(c, [gains])
    S = np.zeros((1, N_CTRL_STATES))
    for _ in range(ticks):
        controller_step(S, P, [r], [w_m], [i_m])
    return S[0]


def test_antiwindup_on_a_held_saturating_error():
    # Error held at e = Kt * 100 rad/s, output saturated: 'none' ramps, 'conditional' holds,
    # 'back_calculation' settles where ki * e + (v_s - v) / T_t = 0.  No slew limit: the
    # current PI sees the clamped reference from the first tick.
    gains = (2.0, 10.0, 0.5, 5.0)
    base = ControllerParams(current_slew_rate=0.0)
    e = base.tacho_gain * 100.0
    lim_v = base.current_sensor_gain * base.current_limit
    lim_u = base.voltage_limit
    ticks = 6000
    s_none = held_ticks(replace(base, antiwindup='none'), gains, ticks, 100.0)
    s_cond = held_ticks(replace(base, antiwindup='conditional'), gains, ticks, 100.0)
    s_back = held_ticks(replace(base, antiwindup='back_calculation'), gains, ticks, 100.0)
    assert s_none[0] == pytest.approx(ticks * gains[1] * base.dt * e, rel=1e-12)
    assert s_cond[0] == 0.0
    assert s_back[0] == pytest.approx(lim_v - gains[0] * e + base.tracking_time * gains[1] * e,
                                      rel=1e-9)
    # The current PI sees e_i = lim_v: conditional stops within one increment of the limit.
    step_c = base.current_ki * base.dt * lim_v
    assert 0.0 <= s_cond[2] - (lim_u - base.current_kp * lim_v) < step_c
    assert s_back[2] == pytest.approx(
        lim_u - base.current_kp * lim_v + base.current_tracking_time * base.current_ki * lim_v,
        rel=1e-9)
    assert s_none[2] == pytest.approx(ticks * step_c, rel=1e-12)


def test_antiwindup_modes_agree_unsaturated_and_differ_saturated():
    modes = ('conditional', 'back_calculation', 'none')
    gains = [PAPER_GAINS['itae']]
    small = [simulate(PlantParams(), ControllerParams(antiwindup=m), gains, SMALL_STEP)
             for m in modes]
    for other in small[1:]:
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(other, name), getattr(small[0], name))
    big = [simulate(PlantParams(), ControllerParams(antiwindup=m), gains) for m in modes]
    assert np.max(big[0].current) > 0.9 * ControllerParams().current_limit
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.max(np.abs(big[i].velocity_true - big[j].velocity_true)) > 1e-2
    # Without anti-windup the wound-up integrator overshoots the most.
    peaks = {m: np.max(r.velocity_true) for m, r in zip(modes, big)}
    assert peaks['none'] > max(peaks['conditional'], peaks['back_calculation'])


# -- gain changes and the one implementation ------------------------------------------------

def lockstep(p, c, rows, ticks, setpoint, switch=None):
    """
    Run plant_output / controller_step / plant_step by hand, N = 1, as the nodes do.

    ``switch = (k, P_new)`` replaces the packed parameters before tick k.  Returns arrays of
    u, measured velocity, measured current and true velocity, and the controller states.
    """
    dplant = DiscretePlant.from_params(p)
    X = np.zeros((1, N_STATES))
    S = np.zeros((1, N_CTRL_STATES))
    P = rows
    log = np.empty((4, ticks))
    states = np.empty((ticks, N_CTRL_STATES))
    for k in range(ticks):
        if switch is not None and k == switch[0]:
            P = switch[1]
        y = plant_output(X)
        w_true = X[0, 2]
        states[k] = S[0]
        u = controller_step(S, P, [setpoint], y[:, 0], y[:, 1])
        applied = plant_step(dplant, X, u, np.zeros(1))
        log[:, k] = applied[0], y[0, 0], y[0, 1], w_true
    return log, states


def test_ki_change_mid_run_does_not_kick_the_output():
    p, c = PlantParams(), ControllerParams()
    gains = np.array(PAPER_GAINS['itae'])
    new = gains.copy()
    new[1] *= 4.0
    k = 800
    base, states = lockstep(p, c, pack(c, [gains]), 1200, 5.0)
    changed, _ = lockstep(p, c, pack(c, [gains]), 1200, 5.0, switch=(k, pack(c, [new])))
    assert np.max(np.abs(base[0])) < c.voltage_limit
    # Up to and including tick k the command is unchanged: Ki only scales future increments.
    np.testing.assert_array_equal(changed[:, :k + 1], base[:, :k + 1])
    # An integrator storing the integral of the error would have jumped by (4 - 1) * I ...
    integral_term = states[k, 0]
    kick = 3.0 * integral_term * c.current_kp
    assert abs(kick) > 1e-2
    # ... and the new gain does act afterwards.
    assert np.max(np.abs(changed[0, k + 1:] - base[0, k + 1:])) > 1e-6


def test_lockstep_step_functions_reproduce_simulate():
    p = PlantParams()
    c = ControllerParams(antiwindup='back_calculation')
    gains = PAPER_GAINS['peak_overshoot']
    resp = simulate(p, c, [gains], Scenario(setpoint=20.0, horizon=1.5))
    log, _ = lockstep(p, c, pack(c, [gains]), resp.t.size, 20.0)
    np.testing.assert_array_equal(log[0], resp.voltage[0])
    np.testing.assert_array_equal(log[1], resp.velocity[0])
    np.testing.assert_array_equal(log[2], resp.current[0])
    np.testing.assert_array_equal(log[3], resp.velocity_true[0])


# -- batches and plant variants -------------------------------------------------------------

@pytest.fixture(scope='module')
def population():
    """Twenty gain vectors in the paper's initial ranges (Table 2); seeded."""
    rng = np.random.default_rng(7)
    lo = np.array([0.0, 0.0, 0.0, 1.0])
    hi = np.array([10.0, 100.0, 10.0, 50.0])
    return lo + (hi - lo) * rng.random((20, 4))


@pytest.mark.parametrize('controller, scenario', [
    (ControllerParams(), Scenario()),
    (ControllerParams(antiwindup='back_calculation', derivative_on='measurement'),
     Scenario(setpoint=-25.0, horizon=1.0, load_torque=400.0, load_time=0.4)),
    (ControllerParams(antiwindup='none'), Scenario(setpoint=3.0, horizon=1.0)),
])
def test_batch_equals_single_runs(population, controller, scenario):
    batch = simulate(PlantParams(), controller, population, scenario)
    assert batch.velocity.shape == (population.shape[0], scenario.samples(1e-3))
    np.testing.assert_array_equal(batch.gains, population)
    for i, g in enumerate(population):
        single = simulate(PlantParams(), controller, g, scenario)
        for name in FIELDS:
            a, b = getattr(batch, name)[i], getattr(single, name)[0]
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0.0)
            np.testing.assert_array_equal(a, b)  # bit for bit: the same arithmetic per row


def test_plant_variants_are_individual_major(population):
    variants = [PlantParams(), PlantParams(inertia=3.0), PlantParams(viscous_friction=0.5)]
    scenarios = [Scenario(horizon=1.0), Scenario(horizon=1.0, load_torque=300.0, load_time=0.5),
                 Scenario(setpoint=10.0, horizon=1.0)]
    gains = population[:4]
    batch = simulate(variants, ControllerParams(), gains, scenarios)
    n_v = len(variants)
    assert batch.velocity.shape[0] == len(gains) * n_v
    np.testing.assert_array_equal(batch.individual, np.repeat(np.arange(len(gains)), n_v))
    np.testing.assert_array_equal(batch.variant, np.tile(np.arange(n_v), len(gains)))
    for i, g in enumerate(gains):
        for v, (plant, scenario) in enumerate(zip(variants, scenarios)):
            row = i * n_v + v
            single = simulate(plant, ControllerParams(), g, scenario)
            np.testing.assert_array_equal(batch.gains[row], g)
            np.testing.assert_array_equal(batch.reference[row], single.reference[0])
            np.testing.assert_array_equal(batch.load_torque[row], single.load_torque[0])
            for name in FIELDS:
                np.testing.assert_array_equal(getattr(batch, name)[row],
                                              getattr(single, name)[0])
    # The variants really differ (otherwise the ordering check above proves nothing).
    assert np.max(np.abs(batch.velocity[0] - batch.velocity[1])) > 1e-2
    assert np.max(np.abs(batch.velocity[1] - batch.velocity[2])) > 1e-2


@pytest.mark.parametrize('gains, message', [
    ([[np.nan, 1.0, 1.0, 5.0]], r'gains row 0: .*finite'),
    ([[1.0, 1.0, 1.0, 5.0], [1.0, np.inf, 1.0, 5.0]], r'gains row 1: .*finite'),
    ([[1.0, 1.0, 1.0, 0.0]], r'gains row 0: .*wd > 0'),
    ([[1.0, 1.0, 1.0, -3.0]], r'gains row 0: .*wd > 0'),
    ([[1.0, 1.0, 1.0]], r'shape \(N, 4\)'),
])
def test_simulate_rejects_bad_gains(gains, message):
    with pytest.raises(ValueError, match=message):
        simulate(PlantParams(), ControllerParams(), gains)


def test_simulate_rejects_mismatched_inputs():
    with pytest.raises(ValueError, match='rate_hz'):
        simulate(PlantParams(rate_hz=500.0), ControllerParams())
    with pytest.raises(ValueError, match='2 scenarios for 3 plant variants'):
        simulate([PlantParams()] * 3, ControllerParams(), None, [Scenario()] * 2)
    with pytest.raises(ValueError, match='same horizon'):
        simulate([PlantParams()] * 2, ControllerParams(), None,
                 [Scenario(horizon=1.0), Scenario(horizon=2.0)])
    with pytest.raises(ValueError, match='horizon'):
        Scenario(horizon=0.0)
