# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A rig that is not the model: friction, delay, dead zone, heating, trip, sensors (no ROS).

References are independent of ``dcmotor_ros.core.plant``: a fine-step (1 us) explicit Euler
integration of the nonlinear ODE with its own stick/slip logic, closed forms, and the ideal
(all effects off) response with the effect applied by hand to its input or output.
"""

import math
import pathlib

import numba
import numpy as np
import pytest

from dcmotor_ros.commands.simulate import load_config
from dcmotor_ros.core.config import ControllerParams, PlantParams, replace
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.metrics import step_info
from dcmotor_ros.core.plant import DiscretePlant, plant_output, plant_step
from dcmotor_ros.core.simulate import Scenario, simulate

P0 = PlantParams()
FIELDS = ('velocity', 'velocity_true', 'current', 'voltage')
# A sticky drive: Coulomb and breakaway friction (N m), Stribeck velocity (rad/s).
STICKY = replace(P0, inertia=2.91, coulomb_friction=20.0, breakaway_friction=30.0,
                 stribeck_velocity=0.5)


def assert_same(a, b):
    """Assert that two responses are equal, sample for sample, bit for bit."""
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# -- defaults -----------------------------------------------------------------------------------

def test_effects_at_their_defaults_are_the_linear_plant():
    # Effect parameters that do nothing while their switch is 0 (stribeck_velocity, thermal time
    # constant, ambient, trip time, alpha without heating) change nothing, bit for bit.
    idle = replace(P0, stribeck_velocity=3.0, thermal_time_constant=5.0,
                   ambient_temperature=40.0, overcurrent_trip_time=0.1,
                   resistance_temperature_coefficient=0.00393, noise_seed=9)
    assert DiscretePlant.from_params(idle).n_states == 6
    for kwargs in ({}, {'open_loop': 2.0}):
        assert_same(simulate(idle, ControllerParams(), **kwargs),
                    simulate(P0, ControllerParams(), **kwargs))


# -- friction -----------------------------------------------------------------------------------

@numba.njit(cache=False)
def euler_reference(u, dt, sub, p, load):  # pragma: no cover - compiled
    """
    Explicit Euler at dt / sub of the nonlinear drive, with stick/slip, inputs held per sample.

    ``p = (Kc, tau_c, Ra, La, K, J, b, T_C, T_brk, w_s, tau_i, tau_w)``; returns velocity,
    position and measured current at the samples, shape (3, T).
    """
    kc, tc, ra, la, k, j, b, t_c, t_brk, w_s, tau_i, tau_w = p
    h = dt / sub
    vc = ia = w = th = im = 0.0
    out = np.empty((3, u.size))
    for n in range(u.size):
        out[0, n], out[1, n], out[2, n] = w, th, im
        for _ in range(sub):
            drive = k * ia - load
            if w == 0.0:
                if abs(drive) <= t_brk:
                    dw = 0.0
                else:
                    dw = (drive - math.copysign(t_brk, drive)) / j
            else:
                f = t_c + (t_brk - t_c) * math.exp(-(w / w_s) ** 2)
                dw = (drive - b * w - math.copysign(f, w)) / j
            w_new = w + h * dw
            if w != 0.0 and w_new * w <= 0.0:
                w_new = 0.0  # friction stops it; the drive may start it again next sub-step
            th += h * w
            im += h * (ia - im) / tau_i
            ia += h * (vc - ra * ia - k * w) / la
            vc += h * (kc * u[n] - vc) / tc
            w = w_new
    return out


def friction_input(n: int) -> np.ndarray:
    """Open-loop volts: up through breakaway, hold, down through zero, hold negative."""
    t = np.arange(n) * 1e-3
    return np.interp(t, [0.0, 0.5, 1.0, 2.0, 3.0], [0.0, 0.02, 0.02, -0.02, -0.02])


@pytest.mark.parametrize('load', [0.0, 5.0])
def test_friction_equals_fine_step_reference(load):
    p = STICKY
    scenario = Scenario(horizon=3.0, load_torque=load)
    n = scenario.samples(p.dt)
    u = friction_input(n)
    resp = simulate(p, open_loop=u, scenario=scenario)
    args = (p.converter_gain, p.converter_time_constant, p.armature_resistance,
            p.armature_inductance, p.motor_constant, p.inertia, p.viscous_friction,
            p.coulomb_friction, p.breakaway, p.stribeck_velocity,
            p.current_sensor_time_constant, p.tacho_time_constant)
    ref = euler_reference(u, p.dt, 1000, args, load)
    w, w_ref = resp.velocity_true[0], ref[0]
    peak = np.max(np.abs(w_ref))
    assert peak > 0.3  # it moved both ways ...
    assert np.min(w_ref) < -0.3 * peak and np.max(w_ref) > 0.3 * peak
    # ... and stuck: at the start, and on the way through zero.
    stuck_ref = w_ref == 0.0
    assert stuck_ref[:100].all() and stuck_ref[1200:].sum() > 50
    # Tolerance: 0.3 % of the peak velocity, 0.5 % of the peak current (the friction torque held
    # over a 1 ms period and the breakaway found at period boundaries, against 1 us Euler steps;
    # measured 0.07 % and 0.11 %).
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=0.003 * peak)
    np.testing.assert_allclose(resp.current[0], ref[2], rtol=0,
                               atol=0.005 * np.max(np.abs(ref[2])))
    # Stuck exactly where the reference is stuck, but for a few periods at each transition.
    changes = np.count_nonzero(np.diff(stuck_ref.astype(int)))
    assert np.count_nonzero((w == 0.0) != stuck_ref) <= 3 * changes


@pytest.mark.parametrize('load', [0.0, 12.0, -12.0])
def test_stuck_below_breakaway_exactly(load):
    # Held volts whose stall torque plus the load stays within the breakaway friction: the shaft
    # never moves, not by one ulp, and the position stays exactly 0.
    p = STICKY
    i_stall = 0.8 * (p.breakaway - abs(load)) / p.motor_constant
    volts = i_stall * p.armature_resistance / p.converter_gain * (1 if load <= 0 else -1)
    resp = simulate(p, open_loop=volts, scenario=Scenario(horizon=2.0, load_torque=load))
    assert np.all(resp.velocity_true == 0.0)
    assert np.all(resp.velocity == 0.0)
    assert np.max(np.abs(resp.current)) > 0.5 * i_stall
    dplant = DiscretePlant.from_params(p)
    X = dplant.rest()
    for _ in range(500):
        plant_step(dplant, X, [volts], [load])
    assert X[0, 2] == 0.0 and X[0, 3] == 0.0


def test_starts_beyond_breakaway():
    p = STICKY
    volts = 1.2 * p.breakaway / p.motor_constant * p.armature_resistance / p.converter_gain
    resp = simulate(p, open_loop=volts, scenario=Scenario(horizon=1.0))
    w = resp.velocity_true[0]
    assert w[-1] > 0.0 and np.all(w >= 0.0)
    start = np.argmax(w > 0.0)
    # It starts once K i_a exceeds T_brk (the current sensor lags i_a, so look after).
    assert p.motor_constant * resp.current[0, start + 5] > 0.9 * p.breakaway


@pytest.mark.parametrize('b', [0.0, 2.0])
@pytest.mark.parametrize('w0', [5.0, -5.0])
def test_friction_alone_never_reverses_the_velocity(b, w0):
    # A shaft spinning at w0 with no drive (0 V, and an armature inductance so large, the
    # schema's bound of 100 H, that the back-emf drives no current worth a torque) coasts down
    # on friction alone: it stops at exactly 0.0 and stays there, never crossing zero.
    p = replace(STICKY, viscous_friction=b, armature_inductance=1e2)
    dplant = DiscretePlant.from_params(p)
    X = dplant.rest()
    X[0, 2] = w0
    w = np.empty(3000)
    for k in range(w.size):
        w[k] = X[0, 2]
        plant_step(dplant, X, [0.0], [0.0])
    assert np.max(np.abs(p.motor_constant * X[0, 1])) < 0.01 * p.coulomb_friction
    assert np.all(w * np.sign(w0) >= 0.0)
    stop = int(np.argmax(w == 0.0))
    assert 100 < stop and np.all(w[stop:] == 0.0)
    # Friction at least T_C decelerated it: it stopped within |w0| J / T_C.
    assert stop * p.dt <= abs(w0) * p.inertia / p.coulomb_friction + p.dt


def test_the_drive_may_reverse_the_shaft():
    # Regenerative braking at 0 V: the back-emf current, still flowing when the shaft passes
    # zero, exceeds the breakaway friction and reverses it (the drive, not friction).
    scenario = Scenario(horizon=3.0)
    u = np.where(np.arange(scenario.samples(STICKY.dt)) < 1000, 0.5, 0.0)
    w = simulate(STICKY, open_loop=u, scenario=scenario).velocity_true[0]
    assert np.max(w) > 5.0 and np.min(w) < 0.0


# -- command path: delay, dead zone, trip ------------------------------------------------------

def test_delay_is_an_exact_shift_of_the_ideal_response():
    scenario = Scenario(horizon=0.8, load_torque=60.0, load_time=0.3)
    n = scenario.samples(P0.dt)
    u = 3.0 * np.sin(np.arange(n) / 40.0) + 2.5  # saturates at 5 V near its peaks
    ideal = simulate(P0, open_loop=u, scenario=scenario)
    for d in (1, 2, 7):
        shifted = np.concatenate([np.zeros(d), u[:-d]])
        expect = simulate(P0, open_loop=shifted, scenario=scenario)
        got = simulate(replace(P0, command_delay=d), open_loop=u, scenario=scenario)
        for name in ('velocity', 'velocity_true', 'current'):
            np.testing.assert_array_equal(getattr(got, name), getattr(expect, name))
        np.testing.assert_array_equal(got.voltage, ideal.voltage)  # the command, not delayed


def test_delay_in_closed_loop_delays_the_first_effect():
    ideal = simulate(P0, ControllerParams(), scenario=Scenario(horizon=0.2))
    got = simulate(replace(P0, command_delay=2), ControllerParams(),
                   scenario=Scenario(horizon=0.2))
    # The first command acts two periods later: measurements stay at 0 two periods longer.
    first = int(np.argmax(ideal.current[0] != 0.0))
    assert np.all(got.current[0, :first + 2] == 0.0) and got.current[0, first + 2] != 0.0
    assert np.max(np.abs(got.velocity - ideal.velocity)) > 1e-3


def test_dead_zone_is_exact():
    dz = 0.4
    scenario = Scenario(horizon=0.6)
    n = scenario.samples(P0.dt)
    u = 7.0 * np.sin(np.arange(n) / 30.0)  # through the dead zone and beyond the saturation
    s = np.clip(u, -P0.input_limit, P0.input_limit)
    bridge = np.where(np.abs(s) <= dz, 0.0, s - np.copysign(dz, s))
    expect = simulate(P0, open_loop=bridge, scenario=scenario)
    got = simulate(replace(P0, converter_dead_zone=dz), open_loop=u, scenario=scenario)
    for name in ('velocity', 'velocity_true', 'current'):
        np.testing.assert_array_equal(getattr(got, name), getattr(expect, name))
    np.testing.assert_array_equal(got.voltage[0], s)
    assert np.count_nonzero(bridge == 0.0) > 10


def run_steps(dplant, u, ticks, X=None):
    """Run plant_step ``ticks`` times with held volts; return states before each tick."""
    X = dplant.rest() if X is None else X
    out = np.empty((ticks, X.shape[1]))
    for k in range(ticks):
        out[k] = X[0]
        plant_step(dplant, X, [u], [0.0])
    return out, X


def test_overcurrent_trip_latches_zero_volts_and_clears():
    trip, trip_time = 800.0, 0.0042  # -> 5 periods
    p = replace(P0, overcurrent_trip=trip, overcurrent_trip_time=trip_time)
    ideal = DiscretePlant.from_params(P0)
    dplant = DiscretePlant.from_params(p)
    hist, _ = run_steps(ideal, 2.0, 60)
    over = np.abs(hist[:, 1]) > trip
    k_trip = next(k for k in range(4, 60) if over[k - 4:k + 1].all())
    # Reference: the ideal plant with 0 V from the tripping period on.
    X = ideal.rest()
    ref = []
    for k in range(200):
        ref.append(X[0, :6].copy())
        plant_step(ideal, X, [2.0 if k < k_trip else 0.0], [0.0])
    got, X = run_steps(dplant, 2.0, 200)
    np.testing.assert_array_equal(got[:, :6], np.array(ref))
    assert dplant.tripped(X)[0] and dplant.trips(X)[0] == 1
    # The state before the tripping period is not tripped yet, the one after it is.
    assert not dplant.tripped(got[k_trip:k_trip + 1])[0]
    assert dplant.tripped(got[k_trip + 1:k_trip + 2])[0]
    # Latched while the current is far below the trip; clear_fault re-enables the bridge.
    assert abs(X[0, 1]) < trip
    dplant.clear_fault(X)
    plant_step(dplant, X, [2.0], [0.0])
    assert not dplant.tripped(X)[0] and X[0, 0] > 0.0
    # It trips again (count 2); reset puts it at rest, re-enabled, the count kept.
    run_steps(dplant, 2.0, 100, X)
    assert dplant.tripped(X)[0] and dplant.trips(X)[0] == 2
    dplant.reset(X)
    assert not dplant.tripped(X)[0] and dplant.trips(X)[0] == 2
    assert np.all(X[0, :6] == 0.0)


# -- heating ------------------------------------------------------------------------------------

def stalled_equilibrium(dplant, volts):
    """States at the electrical equilibrium of a stalled shaft under held volts."""
    p = dplant.params[0]
    X = dplant.rest()
    X[0, 0] = p.converter_gain * volts
    X[0, 1] = X[0, 4] = X[0, 0] / p.armature_resistance
    return X


def test_heating_equals_closed_form_for_a_constant_current():
    # A stalled shaft (breakaway 1e4 N m, the bound, far above the 596 N m stall torque) at its
    # electrical equilibrium: the
    # current is constant, and with alpha = 0 the rise is R_th i^2 Ra (1 - exp(-t / tau)).
    p = replace(P0, thermal_resistance=0.05, thermal_time_constant=2.0,
                coulomb_friction=1e4, ambient_temperature=30.0)
    dplant = DiscretePlant.from_params(p)
    X = stalled_equilibrium(dplant, 0.1)
    i = X[0, 1]
    hist, X = run_steps(dplant, 0.1, 4000, X)
    np.testing.assert_allclose(hist[:, 1], i, rtol=1e-12)
    t = np.arange(4000) * p.dt
    rise = p.thermal_resistance * i ** 2 * p.armature_resistance * -np.expm1(-t / 2.0)
    temperature = dplant.temperature(hist)
    np.testing.assert_allclose(temperature, 30.0 + rise, rtol=1e-9)
    assert temperature[-1] - 30.0 > 10.0


def test_hot_winding_draws_less_current():
    # With alpha, the stall current follows v_c / Ra(T) as the winding heats (tau_th >> La/Ra).
    alpha = 0.00393
    p = replace(P0, thermal_resistance=0.05, thermal_time_constant=2.0, coulomb_friction=1e4,
                resistance_temperature_coefficient=alpha)
    dplant = DiscretePlant.from_params(p)
    X = stalled_equilibrium(dplant, 0.1)
    i0 = X[0, 1]
    _, X = run_steps(dplant, 0.1, 6000, X)
    rise = dplant.temperature(X)[0] - p.ambient_temperature
    assert rise > 5.0
    expected = X[0, 0] / (p.armature_resistance * (1.0 + alpha * rise))
    assert X[0, 1] == pytest.approx(expected, rel=2e-3)
    assert X[0, 1] < 0.97 * i0


# -- sensors ------------------------------------------------------------------------------------

def test_noise_is_seeded_and_drawn_in_the_node_order():
    p = replace(P0, velocity_noise_std=0.5, current_noise_std=3.0, noise_seed=11)
    scenario = Scenario(horizon=0.5)
    ideal = simulate(P0, ControllerParams(), scenario=scenario, open_loop=1.0)
    got = simulate(p, ControllerParams(), scenario=scenario, open_loop=1.0)
    z = np.random.default_rng(11).standard_normal((scenario.samples(p.dt), 2))
    np.testing.assert_array_equal(got.velocity[0], ideal.velocity[0] + 0.5 * z[:, 0])
    np.testing.assert_array_equal(got.current[0], ideal.current[0] + 3.0 * z[:, 1])
    np.testing.assert_array_equal(got.velocity_true, ideal.velocity_true)
    # plant_output with the noise of one tick gives the same numbers.
    dplant = DiscretePlant.from_params(p)
    X = dplant.rest()
    y = plant_output(X, dplant, z[0])
    np.testing.assert_array_equal(y[0], [0.5 * z[0, 0], 3.0 * z[0, 1]])


def quantize(value, gain, fs, bits):
    """Quantize in sensor volts: round half up, codes -2^(b-1) .. 2^(b-1) - 1."""
    lsb = 2.0 * fs / 2.0 ** bits
    code = np.clip(np.floor(value * gain / lsb + 0.5), -2.0 ** (bits - 1), 2.0 ** (bits - 1) - 1)
    return code * lsb / gain


def test_quantization_and_saturation_are_exact():
    scenario = Scenario(horizon=1.0)
    u = np.where(np.arange(scenario.samples(P0.dt)) < 600, 5.0, -5.0)
    ideal = simulate(P0, open_loop=u, scenario=scenario)
    # Saturation alone at 5 V: 523 A and 183.26 rad/s; values inside are untouched.
    sat = simulate(replace(P0, sensor_full_scale=5.0), open_loop=u, scenario=scenario)
    for name, gain in (('velocity', P0.tacho_gain), ('current', P0.current_sensor_gain)):
        x = getattr(ideal, name)[0]
        clipped = np.abs(x * gain) > 5.0
        assert clipped.sum() > 10 and (~clipped).sum() > 10, name
        np.testing.assert_array_equal(getattr(sat, name)[0],
                                      np.where(clipped, np.copysign(5.0, x) / gain, x))
    assert np.max(sat.velocity) == pytest.approx(183.26, rel=1e-12)
    # A 10-bit ADC over +-5 V.
    q = simulate(replace(P0, sensor_full_scale=5.0, adc_bits=10), open_loop=u,
                 scenario=scenario)
    for name, gain in (('velocity', P0.tacho_gain), ('current', P0.current_sensor_gain)):
        np.testing.assert_array_equal(getattr(q, name)[0],
                                      quantize(getattr(ideal, name)[0], gain, 5.0, 10))
    assert len(np.unique(q.velocity)) < 1024
    dplant = DiscretePlant.from_params(replace(P0, sensor_full_scale=5.0, adc_bits=10))
    low, high = dplant.current_range()
    assert np.min(q.current) == low and np.max(q.current) == high
    assert high == pytest.approx(523.0 * 511 / 512, rel=1e-12)


# -- open-loop input and validation -------------------------------------------------------------

def test_open_loop_per_sample_input():
    scenario = Scenario(horizon=0.3)
    n = scenario.samples(P0.dt)
    rows = np.vstack([np.full(n, 1.0), np.linspace(-2.0, 2.0, n)])
    both = simulate(P0, open_loop=rows, scenario=scenario)
    assert both.velocity.shape == (2, n)
    assert_same(both.row(0), simulate(P0, open_loop=1.0, scenario=scenario))
    assert_same(both.row(1), simulate(P0, open_loop=rows[1], scenario=scenario))
    with pytest.raises(ValueError, match='open_loop'):
        simulate(P0, open_loop=np.ones(n - 1), scenario=scenario)
    with pytest.raises(ValueError, match='open_loop'):
        simulate(P0, open_loop=np.full(n, np.nan), scenario=scenario)


@pytest.mark.parametrize('changes, field', [
    ({'coulomb_friction': 20.0, 'breakaway_friction': 10.0}, 'breakaway_friction'),
    ({'adc_bits': 10}, 'sensor_full_scale'),
    ({'command_delay': -1}, 'command_delay'),
    ({'command_delay': 1.0}, 'command_delay'),
    ({'adc_bits': 40, 'sensor_full_scale': 5.0}, 'adc_bits'),
    ({'noise_seed': -3}, 'noise_seed'),
    ({'stribeck_velocity': 0.0}, 'stribeck_velocity'),
    ({'overcurrent_trip': -1.0}, 'overcurrent_trip'),
])
def test_invalid_effects_are_rejected_naming_the_field(changes, field):
    with pytest.raises(ConfigError, match=field):
        replace(P0, **changes)


def test_breakaway_zero_means_coulomb():
    assert replace(P0, coulomb_friction=20.0).breakaway == 20.0
    assert replace(P0, coulomb_friction=20.0, breakaway_friction=20.0).breakaway == 20.0


# -- the shipped rigs ---------------------------------------------------------------------------

RIGS = pathlib.Path(__file__).resolve().parent.parent / 'config' / 'rigs'


@pytest.mark.parametrize('rig', ['paper', 'sticky', 'laggy', 'trip'])
def test_shipped_rig_loads_and_simulates(rig):
    path = RIGS / f'{rig}.yaml'
    assert path.read_text().startswith('# Rig'), 'each rig says what it represents'
    plant, ctrl = load_config([str(path)])
    resp = simulate(plant, ctrl)
    ideal = simulate(P0, ControllerParams())
    itae = step_info(resp.t, resp.velocity, resp.reference)['itae'][0]
    assert np.isfinite(itae)
    assert (plant == P0) == (rig == 'paper')
    if rig in ('paper', 'trip'):  # the paper's gains do not trip the trip rig
        assert_same(resp, ideal)
    else:
        assert np.max(np.abs(resp.velocity - ideal.velocity)) > 0.1


def test_trip_rig_trips_aggressive_gains_only():
    # Aggressive gains overshoot past the trip's 550 A once the controller's current-limit
    # law is off (no back-emf compensation, no slew limit); with it on, they stay within the
    # 523 A limit and do not trip either.
    plant, ctrl = load_config([str(RIGS / 'trip.yaml')])
    bare = replace(ctrl, back_emf_gain=0.0, current_slew_rate=0.0)
    aggressive = (10.0, 100.0, 10.0, 50.0)
    for c, gains, trips in ((ctrl, ctrl.gains, False), (bare, ctrl.gains, False),
                            (bare, aggressive, True), (ctrl, aggressive, False)):
        got = simulate(plant, c, [gains])
        ideal = simulate(P0, c, [gains])
        assert np.any(got.velocity_true != ideal.velocity_true) == trips, (c, gains)


def test_setup_installs_the_rigs():
    setup = (RIGS.parent.parent / 'setup.py').read_text()
    assert "glob('config/rigs/*.yaml')" in setup
    assert sorted(p.stem for p in RIGS.glob('*.yaml')) == ['laggy', 'paper', 'sticky', 'trip']
