# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``colcon build`` of the package into a temporary workspace, then the executable ``ros2 run`` runs.

colcon-core and colcon-ros come from the package registry; the build uses this venv's python.
After ``. install/setup.sh`` the executable at ``install/dcmotor_ros/lib/dcmotor_ros/motor_sim``
(the path ``ros2 run dcmotor_ros motor_sim`` resolves) must start and publish.
"""

import os
import shutil
import subprocess
import sys

import pytest
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

from std_msgs.msg import Float64

#: The checkout under test (its config/, launch/, setup.py and package.xml).
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SOURCES = ('setup.py', 'setup.cfg', 'package.xml', 'resource', 'config', 'launch', 'dcmotor_ros')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp('ws')
    pkg = ws / 'src' / 'dcmotor_ros'
    pkg.mkdir(parents=True)
    for name in SOURCES:
        src = os.path.join(REPO, name)
        if os.path.isdir(src):
            shutil.copytree(src, pkg / name, ignore=shutil.ignore_patterns('__pycache__'))
        else:
            shutil.copy(src, pkg / name)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE='1')
    build = subprocess.run([sys.executable, '-m', 'colcon', 'build', '--base-paths', 'src'],
                           cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout + build.stderr
    return ws


def test_install_layout(workspace):
    install = workspace / 'install'
    for exe in ('motor_sim', 'pid_controller'):
        assert os.access(install / 'dcmotor_ros' / 'lib' / 'dcmotor_ros' / exe, os.X_OK)
    share = install / 'dcmotor_ros' / 'share' / 'dcmotor_ros'
    for path in ('package.xml', 'config/motor_sim.yaml', 'config/pid_controller.yaml',
                 'launch/hil.launch.py'):
        assert (share / path).is_file(), path
    assert (install / 'dcmotor_ros' / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'dcmotor_ros').is_file()
    assert (install / 'setup.sh').is_file()


def test_sourced_environment_imports_the_install(workspace, ros_env):
    exe = workspace / 'install' / 'dcmotor_ros' / 'lib' / 'dcmotor_ros' / 'motor_sim'
    python = exe.read_text().splitlines()[0][2:].strip()  # the shebang: this venv's python
    env = {k: v for k, v in ros_env.items() if k != 'PYTHONPATH'}
    out = subprocess.run(['bash', '-c', '. install/setup.sh && ' + python +
                          ' -c "import dcmotor_ros.motor_sim_node as m; print(m.__file__)"'],
                         cwd=workspace, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith(str(workspace / 'install')), out.stdout


def test_sourced_executable_publishes(workspace, ros_env):
    script = ('. install/setup.sh && '
              'exec install/dcmotor_ros/lib/dcmotor_ros/motor_sim --ros-args -r __ns:=/colcon')
    env = {k: v for k, v in ros_env.items() if k != 'PYTHONPATH'}
    proc = NodeProcess(['bash', '-c', f'cd {workspace} && {script}'], env)
    try:
        with Probe('probe_colcon') as probe:
            velocity = probe.record(Float64, '/colcon/motor/velocity')
            probe.wait(lambda: len(velocity) >= 10, 'ten velocity samples', START_TIMEOUT,
                       alive=proc)
        assert proc.stop() == 0, proc.output()
        assert 'Traceback' not in proc.output()
    finally:
        proc.close()
