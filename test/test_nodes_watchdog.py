# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Watchdogs: each node alone, with the test playing the other side of the loop.

Simulator without commands -> 0 V (drive disabled), said once; controller without measurements
-> 0 V once and integrators held; both resume by themselves.
"""

import pytest
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64

from dcmotor_ros.ros.qos import COMMAND_QOS, MEASUREMENT_QOS, recorder_qos

pytestmark = pytest.mark.ros

DISABLED = 'drive disabled'
STARVED = 'no measurements for'


@pytest.fixture(scope='module')
def nodes(ros_env):
    # Each node alone in its namespace; the probe plays the missing half.
    # Timeouts long enough that a loaded machine's pauses between the probe's messages do not
    # trip them; the trips under test are seconds of silence.
    sim = NodeProcess('motor_sim', ros_env, ['-r', '__ns:=/wd_sim', '-p', 'watchdog_timeout:=0.5'])
    ctrl = NodeProcess('pid_controller', ros_env,
                       ['-r', '__ns:=/wd_ctrl', '-p', 'diagnostics_period:=0.1',
                        '-p', 'watchdog_timeout:=1.0', '-p', 'hardware_id:=bench_a'])
    probe = Probe('probe_watchdog')
    try:
        probe.sim, probe.ctrl = sim, ctrl
        probe.diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                  field=lambda m: m.status[0])
        yield probe
    finally:
        probe.close()
        for p in (sim, ctrl):
            p.close()


def _latest(probe, name, hardware_id):
    for status in reversed(probe.diag):
        if status.name == name and status.hardware_id == hardware_id:
            return {kv.key: kv.value for kv in status.values}
    return {}


def test_simulator_watchdog(nodes):
    sim = nodes.sim
    velocity = nodes.record(Float64, '/wd_sim/motor/velocity')
    command = nodes.node.create_publisher(Float64, '/wd_sim/motor/voltage_command', COMMAND_QOS)
    # No controller: 0 V, said once in the log and on /diagnostics.
    sim.wait_output(DISABLED)
    # hardware_id: the namespace by default (the controller's is given: bench_a).
    nodes.wait(lambda: _latest(nodes, 'motor_sim: drive', '/wd_sim').get('drive_enabled') ==
               'False',
               'drive_enabled False on /diagnostics', START_TIMEOUT, alive=sim)
    nodes.wait(lambda: command.get_subscription_count() > 0, 'the simulator subscribing')
    assert sim.count(DISABLED) == 1

    # Commands resume: the drive is enabled again, and the motor turns.
    def driving():
        command.publish(Float64(data=2.0))
        return 'commands resumed' in sim.output() and velocity and velocity[-1] > 0.1

    nodes.wait(driving, 'the drive re-enabled and turning', alive=sim)
    # Commands stop again: the watchdog trips a second time, by itself.
    sim.wait_output(f'{DISABLED}[\\s\\S]*resumed[\\s\\S]*{DISABLED}')
    assert sim.count(DISABLED) == 2


def test_controller_watchdog(nodes):
    ctrl = nodes.ctrl
    commands = nodes.record(Float64, '/wd_ctrl/motor/voltage_command',
                            recorder_qos(latched=False))
    vel = nodes.node.create_publisher(Float64, '/wd_ctrl/motor/velocity', MEASUREMENT_QOS)
    cur = nodes.node.create_publisher(Float64, '/wd_ctrl/motor/current', MEASUREMENT_QOS)
    setpoint = nodes.node.create_publisher(Float64, '/wd_ctrl/setpoint', COMMAND_QOS)
    nodes.wait(lambda: min(p.get_subscription_count() for p in (vel, cur, setpoint)) > 0 and
               nodes.subscriptions['/wd_ctrl/motor/voltage_command'].get_publisher_count() > 0,
               'the controller matched', START_TIMEOUT, alive=ctrl)
    nodes.client('/wd_ctrl/pid_controller')  # barrier: the controller matched our readers
    setpoint.publish(Float64(data=10.0))

    def tick():
        vel.publish(Float64(data=1.0))
        cur.publish(Float64(data=0.0))

    for n in range(1, 21):
        tick()
        nodes.wait(lambda: len(commands) >= n, f'command {n}', alive=ctrl)
    assert all(u != 0.0 for u in commands)
    # Measurements stop: 0 V once, integrators held.
    ctrl.wait_output(STARVED)
    nodes.wait(lambda: len(commands) == 21 and commands[-1] == 0.0, 'the 0 V command')
    nodes.wait(lambda: _latest(nodes, 'pid_controller: loop', 'bench_a').get('starved') == 'True',
               'starved on /diagnostics')
    held = _latest(nodes, 'pid_controller: loop', 'bench_a')['velocity_integral']
    n_diag = len(nodes.diag)
    nodes.wait(lambda: len(nodes.diag) >= n_diag + 3, 'three more diagnostics')
    assert _latest(nodes, 'pid_controller: loop', 'bench_a')['velocity_integral'] == held
    assert ctrl.count(STARVED) == 1 and len(commands) == 21
    # Measurements resume: control resumes by itself from the held integrators.
    tick()
    nodes.wait(lambda: len(commands) == 22, 'a command after the resume', alive=ctrl)
    assert commands[-1] != 0.0
    ctrl.wait_output('measurements resumed')
