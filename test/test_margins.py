# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The velocity loop's margins against python-control, closed-form checks and the simulator.

The reference loop is built here from python-control's pieces: the drive of
``references.reference_plant`` (``control.c2d`` of its physics), the command delay ``z^-d``, the
current PI and the velocity PID written as discrete transfer functions from the equations of
docs/controller.md, the current loop closed with ``control.feedback``; its margins are
python-control's ``stability_margins`` on its frequency response data (``control.frd``).
"""

import math

import control as ct
import numpy as np
import pytest
from references import reference_plant

from dcmotor_ros.core.config import ControllerParams, PAPER_GAINS, PlantParams, replace
from dcmotor_ros.core.margins import (frequency_grid, loop_response, loop_state_space,
                                      MARGIN_KEYS, margins)
from dcmotor_ros.core.simulate import Scenario, simulate

#: Slow (python-control references, simulations: about 60 s of CPU): make test, not make check.
pytestmark = pytest.mark.slow

GAIN_SETS = {**PAPER_GAINS, 'fast_filter': (2.0, 20.0, 0.5, 40.0),
             'pi_only': (6.0, 4.0, 0.0, 2.0), 'stiff': (30.0, 60.0, 1.0, 20.0)}
DELAYS = (0, 1, 2)


def controller(gains) -> ControllerParams:
    """Return the default controller with the gains ``(kp, ki, kd, wd)``."""
    return replace(ControllerParams(), **dict(zip(('kp', 'ki', 'kd', 'wd'), gains)))


def reference_loop(p: PlantParams, c: ControllerParams) -> ct.StateSpace:
    """
    Build the velocity loop ``L`` (tacho-volt error to measured velocity) with python-control.

    ``C_v(z) = kp + ki dt / (z - 1) + kd wd (z - 1) / (z - 1 + alpha)`` (forward Euler integral,
    ZOH-discretized derivative filter), ``C_i(z) = current_kp + current_ki dt / (z - 1)``.
    """
    dt = c.dt
    plant = reference_plant(p)[:2, 0]  # u -> [w_m, i_m]
    delay = ct.tf([1.0], [1.0] + [0.0] * p.command_delay, dt)
    current_pi = ct.tf([c.current_kp, c.current_ki * dt - c.current_kp], [1.0, -1.0], dt)
    alpha = -math.expm1(-c.wd * dt)
    pid = (ct.tf([c.kp], [1.0], dt) + ct.tf([c.ki * dt], [1.0, -1.0], dt)
           + ct.tf([c.kd * c.wd, -c.kd * c.wd], [1.0, alpha - 1.0], dt))
    # The current loop: u = z^-d (C_i (v - Ks i_m) + Ke w_m), closed around the plant (the
    # back-emf compensation Ke w_m is part of it, a positive feedback of the measured velocity).
    sensor = ct.ss([], np.zeros((0, 2)), np.zeros((1, 0)), [[0.0, c.current_sensor_gain]], dt)
    compensation = ct.ss([], np.zeros((0, 2)), np.zeros((1, 0)), [[-c.back_emf_gain, 0.0]], dt)
    feedback = ct.ss(current_pi) * sensor + compensation
    inner = (ct.feedback(plant * ct.ss(delay), feedback) * ct.ss(current_pi))[0, 0]
    return c.tacho_gain * ct.ss(pid) * inner


def reference_grid(dt: float) -> np.ndarray:
    """Return the grid of python-control's margins: 4 decades below Nyquist, 100 a decade."""
    return frequency_grid(dt, decades=4.0, per_decade=100)


def reference_margins(loop) -> tuple:
    """Return python-control's gm, pm (deg), wpc, wgc on the loop's frequency response data."""
    data = loop if isinstance(loop, ct.FrequencyResponseData) else \
        ct.frd(loop, reference_grid(loop.dt))
    gm, pm, _, wpc, wgc, _ = ct.stability_margins(data)
    return gm, pm, wpc, wgc


def max_pole(loop: ct.StateSpace, gain: float = 1.0) -> complex:
    """
    Return the closed-loop pole of ``gain * loop`` (negative feedback) of largest modulus.

    The reference's realization holds the current PI's integrator twice (in the current
    loop's feedback and in series with the reference): their difference is a mode at z = 1
    that no input reaches and no output sees, whatever the gain; it is left out.
    """
    poles = ct.feedback(gain * loop).poles()
    poles = poles[np.abs(poles - 1.0) > 1e-9]
    return poles[np.argmax(np.abs(poles))]


@pytest.fixture(scope='module', params=DELAYS, ids=lambda d: f'delay{d}')
def plant(request):
    """Return the paper's drive with 0, 1 or 2 ticks of command delay."""
    return PlantParams(command_delay=request.param)


@pytest.mark.parametrize('name', sorted(GAIN_SETS))
def test_frequency_response_equals_python_control(plant, name):
    c = controller(GAIN_SETS[name])
    omega = frequency_grid(c.dt)
    expected = ct.frd(reference_loop(plant, c), omega).complex.ravel()
    # 1e-6, not 1e-12: at the lowest frequencies, near the double pole at z = 1, any
    # realization's response is conditioned like 1 / (omega dt)^2 (1e11 at the grid's start)
    np.testing.assert_allclose(loop_response(plant, c, omega), expected, rtol=1e-6)
    # the state-space form of the core, evaluated by python-control, is the same loop
    A, B, C, D = loop_state_space(plant, c)
    ss = ct.frd(ct.ss(A, B, C, D, c.dt), omega).complex.ravel()
    np.testing.assert_allclose(ss, expected, rtol=1e-6)


@pytest.mark.parametrize('name', sorted(GAIN_SETS))
def test_margins_equal_python_control(plant, name):
    c = controller(GAIN_SETS[name])
    m = margins(plant, c)
    gm, pm, wpc, wgc = reference_margins(reference_loop(plant, c))
    assert m.closed_loop_stable and m.open_loop_stable
    assert 1.5 < m.gain_margin < 100.0 and 20.0 < m.phase_margin_deg < 90.0  # not degenerate
    assert m.gain_margin == pytest.approx(gm, rel=1e-6)
    assert m.gain_margin_db == pytest.approx(20.0 * math.log10(gm), rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert m.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-6)
    assert m.crossover_rad_s == pytest.approx(wgc, rel=1e-6)
    assert m.delay_margin_s == pytest.approx(math.radians(pm) / wgc, rel=1e-6)
    assert list(m.as_dict()) == list(MARGIN_KEYS)


@pytest.mark.parametrize('name', sorted(GAIN_SETS))
def test_loop_scaled_by_the_gain_margin_is_marginally_stable(plant, name):
    c = controller(GAIN_SETS[name])
    m = margins(plant, c)
    loop = reference_loop(plant, c)
    pole = max_pole(loop, m.gain_margin)
    assert abs(pole) == pytest.approx(1.0, abs=1e-7)
    assert abs(np.angle(pole)) == pytest.approx(m.phase_crossover_rad_s * c.dt, rel=1e-6)
    assert abs(max_pole(loop, 0.99 * m.gain_margin)) < 1.0 < \
        abs(max_pole(loop, 1.01 * m.gain_margin))
    # the core's own closed loop says the same
    A, B, C, _ = loop_state_space(plant, c)
    radius = np.max(np.abs(np.linalg.eigvals(A - m.gain_margin * B @ C)))
    assert radius == pytest.approx(1.0, abs=1e-7)


def shift_register(ticks: int, dt: float) -> ct.StateSpace:
    """Return ``z^-ticks`` as a shift register (a transfer function of that degree is slow)."""
    if ticks == 0:
        return ct.ss([], [], [], [[1.0]], dt)
    return ct.ss(np.eye(ticks, k=1), np.eye(ticks)[:, -1:], np.eye(ticks)[:1], [[0.0]], dt)


@pytest.mark.parametrize('name', sorted(GAIN_SETS))
def test_extra_delay_of_the_delay_margin_is_the_stability_limit(plant, name):
    c = controller(GAIN_SETS[name])
    m = margins(plant, c)
    ticks = m.delay_margin_s / c.dt
    loop = reference_loop(plant, c)
    below, above = math.floor(ticks), math.ceil(ticks)
    assert above > below  # the limit falls between two whole ticks
    assert abs(max_pole(loop * shift_register(below, c.dt))) < 1.0 < \
        abs(max_pole(loop * shift_register(above, c.dt)))
    # a delay leaves |L| unchanged: the phase margin falls by exactly w_c * delay
    omega = reference_grid(c.dt)
    delayed = ct.frd(loop, omega) * ct.frd(np.exp(-1j * omega * below * c.dt), omega)
    _, pm, _, wgc = reference_margins(delayed)
    assert wgc == pytest.approx(m.crossover_rad_s, rel=1e-6)
    assert pm == pytest.approx(m.phase_margin_deg - math.degrees(wgc * below * c.dt),
                               abs=1e-5)


@pytest.mark.parametrize('scale', [0.5, 2.0, 3.0])
def test_gains_scaled_scale_the_gain_margin(scale):
    # kp, ki, kd scale C_v (wd fixed) and so L: the margin scales, the phase crossover stays
    p = PlantParams()
    kp, ki, kd, wd = PAPER_GAINS['itae']
    m = margins(p, controller((kp, ki, kd, wd)))
    s = margins(p, controller((scale * kp, scale * ki, scale * kd, wd)))
    assert s.gain_margin == pytest.approx(m.gain_margin / scale, rel=1e-9)
    assert s.phase_crossover_rad_s == pytest.approx(m.phase_crossover_rad_s, rel=1e-9)
    assert s.crossover_rad_s != pytest.approx(m.crossover_rad_s, rel=1e-3)


def oscillation(v: np.ndarray, dt: float) -> tuple[float, float]:
    """Return the growth of the swing (last 0.5 s over the 0.5 s before) and its rad/s."""
    n = int(round(0.5 / dt))
    late, early = v[-n:], v[-2 * n:-n]
    swing = np.ptp(late) / np.ptp(early)
    x = late - late.mean()
    crossings = np.flatnonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0)
    period = 2.0 * (crossings[-1] - crossings[0]) * dt / (crossings.size - 1)
    return swing, 2.0 * math.pi / period


@pytest.mark.parametrize('delay', [0, 2])
@pytest.mark.parametrize('factor, grows', [(0.95, False), (1.05, True)])
def test_phase_margin_near_zero_oscillates_in_the_simulator(delay, factor, grows):
    # the ITAE gains times factor * gain margin: a loop at the edge of stability, both sides
    p = PlantParams(command_delay=delay)
    kp, ki, kd, wd = PAPER_GAINS['itae']
    k = factor * margins(p, controller((kp, ki, kd, wd))).gain_margin
    c = controller((k * kp, k * ki, k * kd, wd))
    m = margins(p, c)
    assert abs(m.phase_margin_deg) < 5.0 and m.closed_loop_stable is not grows
    assert (m.delay_margin_s == 0.0) is grows
    resp = simulate(p, c, scenario=Scenario(setpoint=0.01, horizon=4.0))
    assert np.max(np.abs(resp.voltage)) < 0.5 * c.voltage_limit  # linear: nothing clips
    swing, rad_s = oscillation(resp.velocity[0], c.dt)
    assert (swing > 1.05) if grows else (swing < 0.95), swing
    assert rad_s == pytest.approx(m.phase_crossover_rad_s, rel=0.03)


def test_no_crossover_is_inf_and_none():
    p = PlantParams()
    m = margins(p, controller((0.0, 0.0, 0.0, 2.0)))  # L = 0
    assert m.as_dict() == {'gain_margin': math.inf, 'gain_margin_db': math.inf,
                           'phase_margin_deg': math.inf, 'crossover_rad_s': None,
                           'phase_crossover_rad_s': None, 'delay_margin_s': 0.0}
    assert not m.closed_loop_stable  # the poles at z = 1 stay: no delay margin
    # |L| = 1 far below the grid (kp tiny, a single integrator): a phase crossover only
    m = margins(p, controller((1e-6, 0.0, 0.0, 2.0)))
    assert m.crossover_rad_s is None and m.phase_margin_deg == math.inf
    assert m.phase_crossover_rad_s > 0.0 and m.gain_margin > 1e4


def test_bad_input_names_the_culprit():
    with pytest.raises(ValueError, match='controller rate_hz 500 differs from the plant rate_hz'):
        margins(PlantParams(), replace(ControllerParams(), rate_hz=500.0))
    with pytest.raises(ValueError, match=r'omega: must be an increasing grid in \(0, pi / dt'):
        margins(PlantParams(), ControllerParams(), omega=[1.0, 1e4])
    with pytest.raises(ValueError, match='omega: must be an increasing'):
        margins(PlantParams(), ControllerParams(), omega=[2.0, 1.0])


def test_an_unstable_current_loop_is_flagged():
    # 7 ticks of command delay: the current loop itself oscillates, L has poles outside
    m = margins(PlantParams(command_delay=7), ControllerParams())
    assert not m.open_loop_stable and not m.closed_loop_stable and m.delay_margin_s == 0.0
    assert margins(PlantParams(command_delay=5), ControllerParams()).open_loop_stable


def test_a_crossing_at_the_nyquist_frequency_is_a_phase_crossover():
    # one tick of delay makes L(-1) real negative: scaled by 1 / |L(-1)|, z = -1 is a pole
    p, c = PlantParams(command_delay=1), ControllerParams()
    nyquist = math.pi / c.dt
    m = margins(p, c, omega=np.linspace(0.95 * nyquist, nyquist, 100))
    assert m.phase_crossover_rad_s == nyquist
    assert m.gain_margin == pytest.approx(1.0 / abs(loop_response(p, c, [nyquist])[0]))
    A, B, C, _ = loop_state_space(p, c)
    poles = np.linalg.eigvals(A - m.gain_margin * B @ C)
    assert np.min(np.abs(poles + 1.0)) < 1e-6
    # without the delay L(-1) > 0: no crossing there
    assert margins(PlantParams(), c, omega=np.linspace(0.95 * nyquist, nyquist, 100)) \
        .phase_crossover_rad_s is None
