# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""`dcmotor simulate`: output, files, and one clear line with exit code 2 for bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest
from pngs import assert_png, BODE, RESPONSE

from dcmotor_ros.cli import main
from dcmotor_ros.core.config import ControllerParams, PlantParams, replace
from dcmotor_ros.core.margins import MARGIN_KEYS, margins
from dcmotor_ros.core.simulate import Scenario, simulate


def test_json_and_plot_hold_the_simulated_response(tmp_path, capsys):
    out_json = tmp_path / 'r.json'
    out_png = tmp_path / 'sub' / 'r.png'
    rc = main(['simulate', '--kp', '5', '--ki', '1', '--kd', '0.5', '--wd', '10',
               '--horizon', '0.5', '--json', str(out_json), '--plot', str(out_png)])
    assert rc == 0
    doc = json.loads(out_json.read_text())
    assert set(doc) == {'t', 'velocity', 'velocity_true', 'current', 'voltage', 'setpoint',
                        'metrics', 'gains'}
    assert doc['gains'] == {'kp': 5.0, 'ki': 1.0, 'kd': 0.5, 'wd': 10.0}
    ref = simulate(PlantParams(), replace(ControllerParams(), kp=5.0, ki=1.0, kd=0.5, wd=10.0),
                   scenario=Scenario(horizon=0.5))
    np.testing.assert_array_equal(doc['velocity'], ref.velocity[0])
    np.testing.assert_array_equal(doc['t'], ref.t)
    assert doc['metrics']['itae'] == pytest.approx(
        float(np.trapezoid(ref.t * np.abs(ref.reference[0] - ref.velocity[0]), ref.t)))
    assert_png(out_png, RESPONSE)
    printed = capsys.readouterr().out
    assert 'itae' in printed and 'kp=5' in printed


def test_margins_are_printed_and_written(tmp_path, capsys):
    cfg = tmp_path / 'p.yaml'
    cfg.write_text('motor_sim:\n  ros__parameters:\n    command_delay: 2\n')
    out_json, out_png = tmp_path / 'r.json', tmp_path / 'r.png'
    assert main(['simulate', '--margins', '--horizon', '0.2', '--config', str(cfg),
                 '--json', str(out_json), '--plot', str(out_png)]) == 0
    expected = margins(PlantParams(command_delay=2), ControllerParams()).as_dict()
    doc = json.loads(out_json.read_text())
    assert list(doc['margins']) == list(MARGIN_KEYS)
    assert doc['margins'] == expected
    assert expected != margins(PlantParams(), ControllerParams()).as_dict()  # the delay counts
    assert_png(out_png, RESPONSE)
    assert_png(tmp_path / 'r_bode.png', BODE)
    printed = capsys.readouterr().out
    assert 'command_delay 2 ticks' in printed and 'closed loop stable' in printed
    rows = {line.split()[0]: line.split()[1:] for line in printed.splitlines() if line}
    assert rows['phase_margin_deg'] == [f'{expected["phase_margin_deg"]:.6g}', 'deg']
    assert rows['delay_margin_s'] == [f'{expected["delay_margin_s"]:.6g}', 's']


def test_margins_without_crossover_are_null_in_json(tmp_path, capsys):
    out_json = tmp_path / 'r.json'
    assert main(['simulate', '--margins', '--kp', '0', '--ki', '0', '--kd', '0', '--horizon',
                 '0.1', '--json', str(out_json)]) == 0
    assert json.loads(out_json.read_text())['margins'] == {
        'gain_margin': None, 'gain_margin_db': None, 'phase_margin_deg': None,
        'crossover_rad_s': None, 'phase_crossover_rad_s': None, 'delay_margin_s': 0.0}
    rows = {line.split()[0]: line.split()[1:] for line in capsys.readouterr().out.splitlines()}
    assert rows['gain_margin'] == ['inf'] and rows['gain_margin_db'] == ['inf', 'dB']
    assert rows['crossover_rad_s'] == ['none'] and rows['closed'] == ['loop', 'UNSTABLE']


def test_open_loop_holds_the_input(tmp_path):
    out = tmp_path / 'o.json'
    assert main(['simulate', '--open-loop', '0.5', '--horizon', '0.3', '--json', str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc['gains'] is None
    assert set(doc['voltage']) == {0.5}


def test_load_step_slows_the_motor():
    base = simulate(PlantParams(), ControllerParams(), scenario=Scenario(horizon=1.0))
    loaded = simulate(PlantParams(), ControllerParams(),
                      scenario=Scenario(horizon=1.0, load_torque=200.0, load_time=0.5))
    k = 500
    np.testing.assert_array_equal(base.velocity[0, :k + 1], loaded.velocity[0, :k + 1])
    assert loaded.velocity_true[0, -1] < base.velocity_true[0, -1]


def test_config_file_is_used(tmp_path, capsys):
    cfg = tmp_path / 'p.yaml'
    cfg.write_text('pid_controller:\n  ros__parameters:\n    kp: 2.5\n')
    assert main(['simulate', '--horizon', '0.1', '--config', str(cfg)]) == 0
    assert 'kp=2.5' in capsys.readouterr().out


@pytest.mark.parametrize('argv, culprit', [
    (['--kp', '-1'], 'kp: must be a finite number >= 0'),
    (['--wd', '0'], 'wd: must be a finite number >= 0.001'),
    (['--horizon', 'abc'], "--horizon: not a number: 'abc'"),
    (['--horizon', 'nan'], "--horizon: must be finite"),
    (['--horizon', '-1'], 'horizon: must be > 0'),
    (['--setpoint', '0'], '--setpoint: must be non-zero'),
    (['--config', '/nonexistent.yaml'], '/nonexistent.yaml: cannot read'),
    (['--bogus'], 'unrecognized arguments: --bogus'),
    (['--margins', '--open-loop', '1'], '--margins: the margins are those of the controller'),
])
def test_bad_input_is_one_line_and_exit_2(argv, culprit, capsys):
    try:
        rc = main(['simulate', *argv])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    assert rc == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and culprit in lines[0], lines


def test_bad_config_value_names_file_and_key_in_a_real_process(tmp_path):
    cfg = tmp_path / 'bad.yaml'
    cfg.write_text('motor_sim:\n  ros__parameters:\n    inertia: -2.0\n')
    proc = subprocess.run([sys.executable, '-m', 'dcmotor_ros.cli', 'simulate', '--config',
                           str(cfg)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f'dcmotor simulate: error: {cfg}: motor_sim.inertia: must '
                                   'be a finite number >= 1e-07 and <= 10000, got -2.0')
