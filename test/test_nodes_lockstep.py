# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Lockstep: the live nodes reproduce the core's batch simulation sample for sample.

Protocol under test (README, "Lockstep"): the simulator publishes tick 0 (latched) at start and
waits; the controller holds that tick until the first setpoint arrives, so the run is
``simulate(Scenario(setpoint=r))`` from t = 0, whatever the order in which the nodes and the
recorder discovered each other.

A lockstep run starts once, on the first setpoint, so each test gets a loop of its own (the
``loop`` fixture is per test): no test depends on another having run, or not run, before it.
"""

import signal

import numpy as np
import pytest
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos

pytestmark = pytest.mark.ros

SETPOINT = 30.0
TICKS = 2001  # 2 s at 1 kHz, the paper's horizon


@pytest.fixture
def loop(ros_env):
    sim = NodeProcess('motor_sim', ros_env, ['-p', 'mode:=lockstep'])
    ctrl = NodeProcess('pid_controller', ros_env, ['-p', 'use_sim_time:=true'])
    probe = Probe('probe_lockstep')
    try:
        probe.sim, probe.ctrl = sim, ctrl
        stamp = (lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        probe.velocity = probe.record(Float64, 'motor/velocity')
        probe.current = probe.record(Float64, 'motor/current')
        probe.joints = probe.record(JointState, 'motor/joint_states',
                                    field=lambda m: (stamp(m), m.velocity[0], m.position[0]))
        probe.clock = probe.record(Clock, '/clock',
                                   field=lambda m: m.clock.sec * 10**9 + m.clock.nanosec)
        probe.commands = probe.record(Float64, 'motor/voltage_command',
                                      recorder_qos(latched=False))
        yield probe
    finally:
        probe.close()
        for p in (sim, ctrl):
            p.close()


def test_lockstep_equals_batch_simulation(loop):
    # Tick 0 is latched: receiving it proves the simulator's writers matched the recorder.
    loop.wait(lambda: loop.velocity and loop.current and loop.joints and loop.clock,
              'the latched samples of tick 0', START_TIMEOUT, alive=loop.sim)
    assert loop.joints[0][0] == 0 and loop.clock[0] == 0
    # A service answer from the controller, asked after the recorder subscribed, proves the
    # controller has matched the recorder too (discovery data arrives in order).
    commands = loop.subscriptions['motor/voltage_command']
    loop.wait(lambda: commands.get_publisher_count() > 0, 'the controller publishing commands',
              START_TIMEOUT, alive=loop.ctrl)
    client = loop.client('/pid_controller')
    assert client.get_parameters(['use_sim_time']) == {'use_sim_time': True}
    setpoint = loop.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
    loop.wait(lambda: setpoint.get_subscription_count() > 0, 'the controller subscribing')
    assert loop.commands == [], 'the controller must hold tick 0 until a setpoint arrives'

    setpoint.publish(Float64(data=SETPOINT))
    streams = (loop.velocity, loop.current, loop.joints, loop.clock, loop.commands)
    loop.wait(lambda: min(map(len, streams)) >= TICKS, f'{TICKS} lockstep ticks', 120.0,
              alive=loop.sim)

    ref = simulate(PlantParams(), ControllerParams(), None,
                   Scenario(setpoint=SETPOINT, horizon=(TICKS - 1) / 1000.0))
    joints = np.array(loop.joints[:TICKS])
    np.testing.assert_array_equal(joints[:, 0], np.arange(TICKS) * 10**6)
    np.testing.assert_array_equal(np.array(loop.clock[:TICKS]), np.arange(TICKS) * 10**6)
    np.testing.assert_allclose(loop.velocity[:TICKS], ref.velocity[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(loop.current[:TICKS], ref.current[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(joints[:, 1], ref.velocity_true[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(loop.commands[:TICKS], ref.voltage[0], rtol=0, atol=1e-9)
    # The step did something: the loop is near the setpoint at the end of the horizon.
    assert abs(loop.velocity[TICKS - 1] - SETPOINT) < 0.02 * SETPOINT


def test_nodes_exit_cleanly_on_sigint(loop):
    # Both nodes up and matched with the probe before the signal.
    loop.wait(lambda: loop.velocity and loop.clock, 'the latched samples of tick 0',
              START_TIMEOUT, alive=loop.sim)
    commands = loop.subscriptions['motor/voltage_command']
    loop.wait(lambda: commands.get_publisher_count() > 0, 'the controller publishing commands',
              START_TIMEOUT, alive=loop.ctrl)
    for proc in (loop.ctrl, loop.sim):
        rc = proc.stop(signal.SIGINT)
        out = proc.output()
        assert rc == 0, out
        assert 'Traceback' not in out, out


def test_lockstep_reset_does_not_apply_the_command_in_flight(ros_env):
    # The probe is the controller: it answers each tick with 4 V, except that it calls the
    # simulator's ~/reset before answering one tick.  That answer was computed from the motion
    # before the reset; the reset motor must not get it, so the next tick is exactly at rest.
    # A namespace of its own: the module's `loop` rig may share the domain.
    sim = NodeProcess('motor_sim', ros_env, ['-p', 'mode:=lockstep', '-r', '__ns:=/reset'])
    try:
        with Probe('probe_reset', namespace='/reset') as probe:
            velocity = probe.record(Float64, 'motor/velocity')
            current = probe.record(Float64, 'motor/current')
            joints = probe.record(JointState, 'motor/joint_states',
                                  field=lambda m: (m.header.stamp.nanosec, m.velocity[0]))
            command = probe.node.create_publisher(Float64, 'motor/voltage_command',
                                                  COMMAND_QOS)
            probe.wait(lambda: velocity and current and joints, 'the latched tick 0',
                       START_TIMEOUT, alive=sim)
            probe.wait(lambda: command.get_subscription_count() > 0, 'the simulator subscribing')
            client = probe.client('/reset/motor_sim')

            def answer(volts: float, ticks: int) -> None:
                for _ in range(ticks):
                    n = len(joints)
                    command.publish(Float64(data=volts))
                    probe.wait(lambda: len(joints) > n and len(velocity) > n and
                               len(current) > n, 'the next tick', alive=sim)

            answer(4.0, 50)
            moving = len(joints) - 1
            assert joints[moving][1] > 0 and velocity[moving] > 0 and current[moving] > 0
            assert client.reset().success  # tick `moving` is still waiting for its answer
            answer(4.0, 1)  # the stale answer to tick `moving`
            assert joints[-1][0] == (moving + 1) * 10**6  # time went on
            assert (joints[-1][1], velocity[-1], current[-1]) == (0.0, 0.0, 0.0)
            answer(4.0, 1)  # fresh answers apply again
            assert current[-1] > 0 or velocity[-1] > 0 or joints[-1][1] > 0
    finally:
        sim.close()
