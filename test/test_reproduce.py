# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""``dcmotor reproduce``, its report, the conclusions check and the classical baselines."""

import copy
import json
import math

import control
import numpy as np
import pytest
from pngs import assert_png, grid, WIDE

from dcmotor_ros.outputs import reproduce_report as report
from dcmotor_ros.cli import main
from dcmotor_ros.core import baseline
from dcmotor_ros.core.config import ControllerParams, PAPER_GAINS, PlantParams
from dcmotor_ros.core.problem import PAPER_BOUNDS
from dcmotor_ros.core.plant import continuous


def reproduce(*argv):
    try:
        return main(['reproduce', *argv])
    except SystemExit as exc:
        return exc.code


@pytest.fixture(scope='module')
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('rep')
    code = reproduce('--out', str(out), '--population', '8', '--generations', '3', '--quiet',
                     '--json', str(out / 'data.json'))
    return code, out, json.loads((out / 'data.json').read_text())


def test_small_reproduction_writes_the_report_and_figures(small_run):
    code, out, data = small_run
    assert code == 0
    text = (out / 'report.md').read_text()
    assert '## Table 4 side by side' in text and '## The paper\'s conclusions, measured' in text
    for name in ('fig5_itse.png', 'fig6_itae.png', 'fig7_peak_overshoot.png',
                 'fig8_abs_error.png', 'fig9_squared_error.png', 'overlay.png',
                 'baselines.png', 'convergence.png'):
        assert_png(out / name, grid(5) if name == 'convergence.png' else WIDE)
        assert f']({name})' in text
    assert set(data['runs']) == {'itse', 'itae', 'peak_overshoot', 'abs_error',
                                 'squared_error'}
    # The paper's values, ours and the re-simulated paper gains all appear as computed.
    assert '| ITAE | paper | 9.917 | 7.689 | 3.804 | 2.019 | 67 |' in text
    for model, by in data['runs'].items():
        for profile, r in by.items():
            row = ' | '.join(f'{v:.4g}' for v in r['gains'])
            assert f'ours, {profile} | {row} | {r["generations"]}' in text
            assert r['seed'] == list(report.MODEL_TITLES).index(model)
    itae = data['paper']['itae']['metrics']['itae']
    assert f'{itae:.4g}' in text and 'does not give its current controller' in text
    assert len(data['baselines']) == 3 and 'Ziegler-Nichols' in text


def test_report_numbers_come_from_the_data(small_run):
    _, _, data = small_run
    data = copy.deepcopy(dict(data, runtime_s=12.345))
    run = data['runs']['itae']['default']
    run['gains'] = [1.25, 2.5, 3.75, 4.125]
    text = report.render(data)
    assert 'in 12.3 s' in text
    assert f'ours, default | 1.25 | 2.5 | 3.75 | 4.125 | {run["generations"]}' in text


def test_bad_models_are_refused(tmp_path, capsys):
    assert reproduce('--out', str(tmp_path), '--models', 'itae,bogus') == 2
    assert 'bogus' in capsys.readouterr().err


def test_subset_of_models(tmp_path):
    assert reproduce('--out', str(tmp_path), '--population', '6', '--generations', '2',
                     '--models', 'itae', '--quiet') == 0
    text = (tmp_path / 'report.md').read_text()
    assert 'ITAE' in text and 'Squared error' not in text.split('## Step metrics')[0]


@pytest.mark.slow
def test_full_reproduction(tmp_path):
    assert reproduce('--out', str(tmp_path), '--quiet', '--json',
                     str(tmp_path / 'd.json')) == 0
    data = json.loads((tmp_path / 'd.json').read_text())
    assert all(r['matlab']['stop_reason'] in ('stall', 'max_generations')
               for r in data['runs'].values())
    # The default profile reaches the ITAE optimum of the paper's bounds (test_golden's).
    assert data['runs']['itae']['default']['cost'] == pytest.approx(0.2032, abs=1e-4)


# -- the conclusions check -------------------------------------------------------------------


def _m(rise, over, sse, dev):
    return {'rise_time': rise, 'overshoot': over, 'steady_state_error': sse, 'abs_error': dev}


def test_conclusions_hold_when_the_numbers_agree():
    metrics = {'itae': _m(0.10, 8.0, 0.001, 3.0), 'abs_error': _m(0.50, 0.0, 0.3, 0.01),
               'itse': _m(0.12, 2.0, 0.05, 1.0)}
    checks = report.check_conclusions(metrics, 36.652)
    assert [c['holds'] for c in checks] == [True, True, True, True, True]


def test_conclusions_fail_when_the_numbers_disagree():
    metrics = {'itae': _m(0.20, 0.0, 0.5, 0.5), 'abs_error': _m(0.10, 3.0, 0.1, 2.0),
               'itse': _m(math.nan, 1.0, 0.05, 1.0)}
    checks = report.check_conclusions(metrics, 36.652)
    assert [c['holds'] for c in checks] == [False, False, False, False, False]
    assert 'ITSE not reached' in checks[0]['detail']  # counted as the slowest


def test_conclusions_need_their_models():
    checks = report.check_conclusions({'itse': _m(0.1, 0, 0, 0)}, 36.652)
    assert len(checks) == 5 and all(c['holds'] is None for c in checks)


# -- classical baselines ---------------------------------------------------------------------


def _loop_tf():
    """Return the velocity loop's plant, built independently with python-control."""
    p, c = PlantParams(), ControllerParams()
    A, B = continuous(p)
    # Current PI u = C(s) (v - Ks i_m); the PID sees v -> Kt w_m.
    pi = control.tf([c.current_kp, c.current_ki], [1, 0])
    i_m = control.ss(A, B[:, :1], np.eye(6)[4:5], 0)
    w_m = control.ss(A, B[:, :1], np.eye(6)[5:6], 0)
    return c.tacho_gain * w_m * control.feedback(pi, i_m * c.current_sensor_gain)


def test_velocity_plant_matches_python_control():
    G = _loop_tf()
    w = np.logspace(-1, 3, 50)
    ours = baseline.velocity_plant(w) * np.exp(0.5j * w * PlantParams().dt)
    ref = np.array([complex(G(1j * wk)) for wk in w])
    np.testing.assert_allclose(ours, ref, rtol=1e-6)


def test_low_frequency_gain_has_the_back_emf_closed_form():
    # dw/dt = K i / J with the current loop short of tracking at DC: the back emf acts like
    # a capacitor K^2/(J s), so the PI integrator's loop gain at DC is cki Kc Ks J / K^2.
    p, c = PlantParams(), ControllerParams()
    l0 = c.current_ki * p.converter_gain * c.current_sensor_gain * p.inertia / \
        p.motor_constant ** 2
    k_int = c.tacho_gain * p.motor_constant / (c.current_sensor_gain * p.inertia) * l0 / \
        (1 + l0)
    w = 1e-3
    assert abs(w * baseline.velocity_plant(np.array([w]))[0]) == pytest.approx(k_int, rel=1e-4)


@pytest.mark.filterwarnings('ignore::RuntimeWarning')  # python-control's polynomial margins
def test_margins_agree_with_python_control():
    G = _loop_tf()
    for gains in (PAPER_GAINS['itae'], PAPER_GAINS['abs_error']):
        kp, ki, kd, wd = gains
        C = control.tf([kp + kd * wd, kp * wd + ki, ki * wd], [1, wd, 0])
        gm, pm, _, wc = control.margin(control.ss(C) * G)
        ours = baseline.margins(gains)
        # Ours includes the ZOH half-sample delay: a fraction of a degree at these crossovers.
        assert ours['crossover'] == pytest.approx(wc, rel=5e-3)
        assert ours['phase_margin'] == pytest.approx(pm - np.degrees(0.5e-3 * wc), abs=0.3)


def test_loop_shaping_meets_its_phase_margin():
    free = baseline.loop_shaping()
    assert free.phase_margin == pytest.approx(60.0, abs=2.0) and free.gain_margin >= 6.0
    kp, ki, kd, wd = free.gains
    assert ki == pytest.approx(kp * free.crossover / 4, rel=0.05)
    bounded = baseline.loop_shaping(bounds=PAPER_BOUNDS)
    assert bounded.phase_margin >= 59.5
    assert all(lo <= v <= hi for v, (lo, hi) in zip(bounded.gains, PAPER_BOUNDS.values()))


def test_ziegler_nichols_reads_the_ultimate_gain():
    zn = baseline.ziegler_nichols()
    G = baseline.velocity_plant(baseline._W)
    ku = zn.gains[0] / 0.6
    # At the ultimate gain, a P controller puts the loop on the -1 point.
    L = ku * G
    k = np.argmin(np.abs(L + 1))
    assert abs(L[k] + 1) < 0.02
    assert zn.gains[3] == pytest.approx(10 / (zn.gains[2] / zn.gains[0]))
