# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Start and stop: parameter files, bad configuration, SIGTERM (the launch file: test_launch.py).

The processes of a test are started together so their start-up costs overlap.
"""

import os
import signal

import pytest
import yaml
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

#: The checkout under test (its config/, launch/, setup.py and package.xml).
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.ros

CONFIG = os.path.join(REPO, 'config')


def _section(name):
    with open(os.path.join(CONFIG, f'{name}.yaml'), encoding='utf-8') as fh:
        return yaml.safe_load(fh)[f'/**/{name}']['ros__parameters']


def test_params_files_load_and_sigterm_ends_cleanly(ros_env, tmp_path):
    # Non-default values prove the files are read.
    sim_file, ctrl_file = tmp_path / 'motor_sim.yaml', tmp_path / 'pid_controller.yaml'
    sim_values = _section('motor_sim') | {'inertia': 2.5, 'watchdog_timeout': 0.25}
    ctrl_values = _section('pid_controller') | {'kp': 4.5, 'antiwindup': 'back_calculation'}
    sim_file.write_text(yaml.safe_dump({'motor_sim': {'ros__parameters': sim_values}}))
    ctrl_file.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'use_sim_time': False}},
                                         'pid_controller': {'ros__parameters': ctrl_values}}))
    procs = [NodeProcess('motor_sim', ros_env, ['--params-file', str(sim_file)]),
             NodeProcess('pid_controller', ros_env, ['--params-file', str(ctrl_file)])]
    try:
        with Probe('probe_files') as probe:
            for proc, name, values in zip(procs, ('motor_sim', 'pid_controller'),
                                          (sim_values, ctrl_values)):
                proc.wait_output('watchdog')
                client = probe.client(f'/{name}')
                assert client.get_parameters(list(values)) == values
        for proc in procs:
            assert proc.stop(signal.SIGTERM) == 0, proc.output()
            assert 'Traceback' not in proc.output(), proc.output()
    finally:
        for proc in procs:
            proc.close()


@pytest.mark.parametrize('node, body, words', [
    ('motor_sim', {'motor_sim': {'ros__parameters': {'inertial': 1.0}}},
     ['inertial', 'unknown parameter']),
    ('motor_sim', {'/**': {'ros__parameters': {'inertia': -1.0}}}, ['inertia', '>= 1e-07']),
    ('pid_controller', {'pid_controller': {'ros__parameters': {'antiwindup': 'clamp'}}},
     ['antiwindup', 'one of']),
    ('pid_controller', {'pid_controller': {'ros__parameters': {'wd': 0.0}}}, ['wd', '>= 0.001']),
])
def test_bad_config_stops_with_one_line(ros_env, tmp_path, node, body, words):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(body))
    proc = NodeProcess(node, ros_env, ['--params-file', str(path)])
    try:
        assert proc.wait_exit(START_TIMEOUT) == 2
        lines = [line for line in proc.output().splitlines() if line.strip()]
        assert len(lines) == 1, lines
        assert lines[0].startswith(f'{node}: error: ')
        for word in words:
            assert word in lines[0]
    finally:
        proc.close()
