# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Standard tools can drive the controller: QoS that matches them, and a recorded bag replayed.

- A volatile reliable publisher (what ``ros2 topic pub`` and ``ros2 bag play`` create) feeds
  the controller's measurements; the controller answers with the command the core computes.
- A best-effort (sensor-data) publisher does not match by default, and does once the user says
  so with ROS 2's standard override ``qos_overrides.<topic>.subscription.reliability``.
- Lockstep starts without latched controller readers: the tick gate.
- Replay: the measurements of a bag the tuner recorded, published tick by tick into a fresh
  controller with the recorded gains, give back the recorded commands bit for bit.
"""

import json

import numpy as np
import pytest
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_check_compatible,
                       QoSCompatibility, QoSProfile, ReliabilityPolicy)
from dcmotor_ros.testing.nodes import (dcmotor, NodeProcess, Probe, START_TIMEOUT, TIMEOUT,
                                       wait_until)
from std_msgs.msg import Float64

from dcmotor_ros.core.config import ControllerParams, from_mapping, PlantParams, replace
from dcmotor_ros.core.controller import controller_step, N_CTRL_STATES, pack
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import bag
from dcmotor_ros.outputs.files import write_params_file
from dcmotor_ros.ros.qos import MEASUREMENT_SUB_QOS, recorder_qos, STEP_SETPOINT_QOS

pytestmark = pytest.mark.ros

SETPOINT, VELOCITY, CURRENT = 20.0, 1.5, 3.0


def profile(reliability: ReliabilityPolicy) -> QoSProfile:
    """Return a volatile KEEP_LAST 10 profile of ``reliability`` (``ros2 topic pub``'s kind)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=reliability,
                      durability=DurabilityPolicy.VOLATILE)


def first_command(controller: ControllerParams = ControllerParams()) -> float:
    """Return the core's answer of a fresh controller to the test's one tick."""
    state = np.zeros((1, N_CTRL_STATES))
    return float(controller_step(state, pack(controller), SETPOINT, VELOCITY, CURRENT)[0])


def drive(ns: str, reliability: ReliabilityPolicy, env: dict, ros_args=()) -> list:
    """Start a controller in ``ns``, feed it from ``reliability`` publishers; return commands."""
    node = NodeProcess('pid_controller', env, ['-r', f'__ns:={ns}', *ros_args])
    try:
        with Probe('qos_probe', namespace=ns) as probe:
            commands = probe.record(Float64, 'motor/voltage_command', recorder_qos(latched=False))
            qos = profile(reliability)
            pubs = [probe.node.create_publisher(Float64, t, qos)
                    for t in ('setpoint', 'motor/velocity', 'motor/current')]
            probe.wait(lambda: all(p.get_subscription_count() > 0 for p in pubs),
                       'the controller matching the publishers', START_TIMEOUT, alive=node)
            # The sensor topics' subscriptions, as the graph shows them, say what they accept.
            for topic in ('motor/velocity', 'motor/current'):
                sub, = probe.node.get_subscriptions_info_by_topic(f'{ns}/{topic}')
                assert sub.qos_profile.durability == DurabilityPolicy.VOLATILE
                assert sub.qos_profile.reliability == reliability

            def tick() -> None:  # best effort may lose a sample: send the tick again
                for pub, value in zip(pubs, (SETPOINT, VELOCITY, CURRENT)):
                    pub.publish(Float64(data=value))
                probe.spin(0.05)

            wait_until(lambda: any(c != 0.0 for c in commands), TIMEOUT, 'a command', tick,
                       alive=node)
            return commands
    finally:
        node.close()


def test_a_volatile_reliable_publisher_drives_the_controller(ros_env):
    commands = drive('/qos_volatile', ReliabilityPolicy.RELIABLE, ros_env)
    # The first computed answer is the core's, bit for bit (a watchdog 0 V is not an answer).
    assert first_command() in commands


def test_a_best_effort_publisher_needs_the_standard_override(ros_env):
    # By default a best-effort writer and the controller's reliable reader do not match.
    check = qos_check_compatible(profile(ReliabilityPolicy.BEST_EFFORT), MEASUREMENT_SUB_QOS)
    assert check[0] == QoSCompatibility.ERROR and 'reliab' in check[1].lower()
    ns = '/qos_sensor'
    overrides = []
    for topic in ('setpoint', 'motor/velocity', 'motor/current'):
        overrides += ['-p', f'qos_overrides.{ns}/{topic}.subscription.reliability:=best_effort']
    commands = drive(ns, ReliabilityPolicy.BEST_EFFORT, ros_env, overrides)
    assert first_command() in commands


# -- replay of a recorded bag -----------------------------------------------------------------

@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Run a short lockstep tuning (``dcmotor hil``); return its bag, a recording, controller."""
    out = tmp_path_factory.mktemp('hil')
    done = dcmotor('hil', '--rigs', '1', '--generations', '1', '--population', '4',
                   '--horizon', '0.3', '--out', str(out), '--quiet', timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    path = out / 'bag'
    ev = next(e for e in bag.read_evaluations(path) if e.status == 'valid')
    custom = json.loads(bag.read_custom_data(path)[bag.CONTROLLER_KEY])
    ctrl = replace(from_mapping(ControllerParams, custom), **dict(zip(('kp', 'ki', 'kd', 'wd'),
                                                                      ev.gains)))
    return path, bag.read_recording(path, ev), ctrl


def test_replayed_measurements_give_back_the_recorded_commands(recorded, tmp_path, ros_env):
    path, rec, ctrl = recorded
    assert rec.voltage.size > 100 and np.any(rec.voltage != 0.0)
    params = write_params_file(tmp_path / 'pid_controller.yaml', ctrl)
    ns = '/replay'
    node = NodeProcess('pid_controller', ros_env, ['-r', f'__ns:={ns}', '--params-file', params,
                                                   '-p', 'watchdog_timeout:=0.0'])
    try:
        with Probe('replay_probe', namespace=ns) as probe:
            commands = probe.record(Float64, 'motor/voltage_command', recorder_qos(latched=False))
            qos = profile(ReliabilityPolicy.RELIABLE)  # what ros2 bag play offers
            setpoint, velocity, current = (probe.node.create_publisher(Float64, t, qos) for t in
                                           ('setpoint', 'motor/velocity', 'motor/current'))
            probe.wait(lambda: all(p.get_subscription_count() > 0
                                   for p in (setpoint, velocity, current)),
                       'the controller matching the replay', START_TIMEOUT, alive=node)
            setpoint.publish(Float64(data=float(rec.setpoint[0])))
            assert np.all(rec.setpoint == rec.setpoint[0])
            for k in range(rec.velocity.size):  # lockstep: one tick, then its answer
                current.publish(Float64(data=float(rec.current[k])))
                velocity.publish(Float64(data=float(rec.velocity[k])))
                probe.wait(lambda: len(commands) > k, f'the command of tick {k}', alive=node)
            assert len(commands) == rec.voltage.size
            np.testing.assert_array_equal(np.array(commands), rec.voltage)
    finally:
        node.close()


# -- the lockstep start without latched readers -----------------------------------------------

def test_a_controller_started_late_gets_the_pending_tick(ros_env):
    # The simulator holds tick 0 while no controller is there, a controller started later (its
    # readers volatile) gets it, and the loop is the batch model's.
    ns, ticks = '/late', 200
    sim = NodeProcess('motor_sim', ros_env, ['-p', 'mode:=lockstep', '-r', f'__ns:={ns}'])
    ctrl_args = ['-p', 'use_sim_time:=true', '-r', f'__ns:={ns}']
    ctrls = []
    try:
        with Probe('late_probe', namespace=ns) as probe:
            velocity = probe.record(Float64, 'motor/velocity')
            commands = probe.record(Float64, 'motor/voltage_command', recorder_qos(latched=False))
            setpoint = probe.node.create_publisher(Float64, 'setpoint', STEP_SETPOINT_QOS)
            sim.wait_output('lockstep at')
            probe.wait(lambda: probe.subscriptions['motor/velocity'].get_publisher_count() > 0,
                       'the simulator publishing', START_TIMEOUT, alive=sim)
            # No command publisher yet: the gate cannot open, whatever the timing.
            assert velocity == []
            ctrls.append(NodeProcess('pid_controller', ros_env, ctrl_args))
            reader = probe.subscriptions['motor/voltage_command']
            probe.wait(lambda: setpoint.get_subscription_count() > 0 and
                       reader.get_publisher_count() > 0, 'the controller',
                       START_TIMEOUT, alive=ctrls[0])
            setpoint.publish(Float64(data=SETPOINT))  # it holds tick 0 until then
            probe.wait(lambda: len(commands) >= ticks, f'{ticks} lockstep ticks', 120.0,
                       alive=sim)
            ref = simulate(PlantParams(), ControllerParams(), None,
                           Scenario(setpoint=SETPOINT, horizon=(ticks - 1) / 1000.0))
            np.testing.assert_allclose(velocity[:ticks], ref.velocity[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(commands[:ticks], ref.voltage[0], rtol=0, atol=1e-9)
    finally:
        for p in ctrls + [sim]:
            p.close()


def test_an_override_changes_its_own_topic_only(ros_env):
    # rclpy applies an override to the profile object it is given, in place; the nodes give
    # every endpoint its own copy (dcmotor_ros.ros.qos.own), so the override of one topic does
    # not leak into the endpoints created after it from the same profile.
    ns = '/qos_own'
    sim = NodeProcess('motor_sim', ros_env, ['-r', f'__ns:={ns}', '-p',
                                             f'qos_overrides.{ns}/motor/velocity.publisher.'
                                             'reliability:=best_effort'])
    ctrl = NodeProcess('pid_controller', ros_env, ['-r', f'__ns:={ns}', '-p',
                                                   f'qos_overrides.{ns}/motor/velocity.'
                                                   'subscription.reliability:=best_effort'])
    try:
        with Probe('probe_qos_own') as probe:
            seen = {}

            def endpoints():
                for topic in ('velocity', 'current', 'joint_states', 'temperature'):
                    infos = probe.node.get_publishers_info_by_topic(f'{ns}/motor/{topic}')
                    if len(infos) == 1 and infos[0].node_name == 'motor_sim':
                        seen[('pub', topic)] = infos[0].qos_profile.reliability
                for topic in ('velocity', 'current'):
                    infos = probe.node.get_subscriptions_info_by_topic(f'{ns}/motor/{topic}')
                    if len(infos) == 1 and infos[0].node_name == 'pid_controller':
                        seen[('sub', topic)] = infos[0].qos_profile.reliability
                return len(seen) == 6

            probe.wait(endpoints, 'the rig\'s measurement endpoints in the graph', START_TIMEOUT,
                       alive=sim)
    finally:
        sim.close()
        ctrl.close()
    best, reliable = ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE
    assert seen == {('pub', 'velocity'): best, ('pub', 'current'): reliable,
                    ('pub', 'joint_states'): reliable, ('pub', 'temperature'): reliable,
                    ('sub', 'velocity'): best, ('sub', 'current'): reliable}
