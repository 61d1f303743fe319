# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The live loop in real time: topics, ticks, a closed-loop step, parameter sets, resets, NaN input.

One simulator and one controller serve the whole module.  Each test stands alone: before it the
``fresh`` fixture sets every parameter of both nodes back to the value the module started with
and resets both nodes (``~/reset``), through their real services, then steps the setpoint from
rest.  ``DCMOTOR_TEST_ORDER=reverse`` (or ``shuffle:SEED``) runs them in another order.

The tick rate is a figure of the machine, not a property to assert: ``bench/bench_hil.py``
prints it (and the jitter and latency).  Here the ticks must arrive, one simulation period
apart, and be answered.
"""

import dataclasses
import math
import signal
import time

import pytest
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from dcmotor_ros.core.config import (ControllerNodeParams, ControllerParams, PlantParams,
                                     SimNodeParams)
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos

pytestmark = pytest.mark.ros

SETPOINT = DEFAULT_SETPOINT
#: Every parameter of each node, from the schemas the nodes declare them from.
PARAMETERS = {
    'sim': [f.name for c in (PlantParams, SimNodeParams) for f in dataclasses.fields(c)],
    'ctrl': [f.name for c in (ControllerParams, ControllerNodeParams)
             for f in dataclasses.fields(c)],
}


@pytest.fixture(scope='module')
def rig(ros_env):
    # Watchdogs that a loaded machine's scheduling pauses do not trip (test_nodes_watchdog
    # tests them).
    sim = NodeProcess('motor_sim', ros_env, ['-p', 'watchdog_timeout:=1.0'])
    ctrl = NodeProcess('pid_controller', ros_env, ['-p', 'diagnostics_period:=0.2',
                                                   '-p', 'watchdog_timeout:=1.0'])
    probe = Probe('probe_realtime')
    try:
        # Latest samples only (depth 1) where a test needs the state, not every sample: the
        # probe's Python executor must not fall behind on a loaded machine.
        latest = recorder_qos(depth=1, latched=False)
        probe.velocity = probe.record(Float64, 'motor/velocity', latest)
        probe.current = probe.record(Float64, 'motor/current', latest)
        probe.diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                  field=lambda m: m.status[0])
        probe.setpoint = probe.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
        probe.sim, probe.ctrl = sim, ctrl
        probe.wait(lambda: len(probe.velocity) > 0, 'the first velocity sample',
                   START_TIMEOUT, alive=sim)
        probe.sim_client = probe.client('/motor_sim')
        probe.ctrl_client = probe.client('/pid_controller')
        probe.wait(lambda: probe.setpoint.get_subscription_count() > 0,
                   'the controller subscribing to setpoint', alive=ctrl)
        probe.clients = {'sim': probe.sim_client, 'ctrl': probe.ctrl_client}
        probe.initial = {k: c.get_parameters(PARAMETERS[k]) for k, c in probe.clients.items()}
        yield probe
    finally:
        probe.close()
        for p in (sim, ctrl):
            p.close()


@pytest.fixture(autouse=True)
def fresh(rig):
    """Before each test: the module's start-up parameters, both nodes reset, a step from rest."""
    return _fresh(rig)


def _fresh(rig):
    for key, client in rig.clients.items():
        changed = {n: v for n, v in client.get_parameters(PARAMETERS[key]).items()
                   if v != rig.initial[key][n]}
        if changed:
            result = client.set_parameters_atomically(
                {n: rig.initial[key][n] for n in changed})
            assert result.successful, f'{client.target}: restoring {changed}: {result.reason}'
        assert client.get_parameters(PARAMETERS[key]) == rig.initial[key]
    for client in (rig.ctrl_client, rig.sim_client):
        response = client.reset()
        assert response.success, f'{client.target}: {response.message}'
    for values in (rig.velocity, rig.current, rig.diag):
        values.clear()
    rig.setpoint.publish(Float64(data=SETPOINT))
    for p in (rig.sim, rig.ctrl):
        assert p.proc.poll() is None, p.output()
    return rig


def _settle(rig):
    """Wait until the velocity has stayed within 2 % of the setpoint for 50 samples."""
    def settled():
        tail = rig.velocity[-50:]
        return len(tail) == 50 and all(abs(w - SETPOINT) < 0.02 * SETPOINT for w in tail)

    n = len(rig.velocity)
    rig.wait(lambda: len(rig.velocity) > n + 50 and settled(),
             'the velocity settling within 2 % of the setpoint', 60.0)


def _status(probe, name, hardware_id='/'):
    """Return the latest diagnostics status ``name`` of rig ``hardware_id`` as a dict."""
    for status in reversed(probe.diag):
        if status.name == name and status.hardware_id == hardware_id:
            values = {kv.key: kv.value for kv in status.values}
            return values | {'_message': status.message, '_level': status.level}
    return None


def _value(status, key):
    return next(kv.value for kv in status.values if kv.key == key)


def test_fresh_restores_the_start_up_parameters(rig):
    # What `fresh` undoes before every test, proved here on changes to both nodes.
    assert rig.ctrl_client.set_parameters_atomically({'kp': 1.0, 'current_limit': 400}).successful
    assert rig.sim_client.set_parameters({'viscous_friction': 0.02})[0].successful
    assert rig.ctrl_client.get_parameters(PARAMETERS['ctrl']) != rig.initial['ctrl']
    _fresh(rig)
    assert rig.ctrl_client.get_parameters(PARAMETERS['ctrl']) == rig.initial['ctrl']
    assert rig.sim_client.get_parameters(PARAMETERS['sim']) == rig.initial['sim']
    assert rig.initial['ctrl']['kp'] == 9.917  # the module started on the defaults


def test_topics_and_types(rig):
    names = dict(rig.node.get_topic_names_and_types())
    assert names['/motor/velocity'] == ['std_msgs/msg/Float64']
    assert names['/motor/current'] == ['std_msgs/msg/Float64']
    assert names['/motor/joint_states'] == ['sensor_msgs/msg/JointState']
    assert names['/motor/voltage_command'] == ['std_msgs/msg/Float64']
    assert names['/motor/load_torque'] == ['std_msgs/msg/Float64']
    assert names['/setpoint'] == ['std_msgs/msg/Float64']
    assert names['/diagnostics'] == ['diagnostic_msgs/msg/DiagnosticArray']
    assert '/clock' not in names  # real time: no simulated clock
    services = dict(rig.node.get_service_names_and_types())
    assert services['/motor_sim/reset'] == ['std_srvs/srv/Trigger']
    assert services['/pid_controller/reset'] == ['std_srvs/srv/Trigger']
    assert services['/pid_controller/set_parameters_atomically'] == \
        ['rcl_interfaces/srv/SetParametersAtomically']


def test_ticks_and_stamps(rig):
    with rig.recording(JointState, 'motor/joint_states', recorder_qos(latched=False),
                       field=lambda m: m) as joints:
        rig.wait(lambda: len(joints) >= 200, '200 joint states')
    joints = joints[:200]
    stamps = [j.header.stamp.sec * 10**9 + j.header.stamp.nanosec for j in joints]
    # Simulation time advances by exactly one period per tick, with no gap on the topic.
    assert all(b - a == 10**6 for a, b in zip(stamps, stamps[1:]))
    # ... on the node's clock: ROS time (the system clock's), not a count from 1970.
    assert abs(stamps[0] - time.time_ns()) < 3600 * 10**9
    assert joints[0].name == ['motor']
    assert len(joints[0].position) == len(joints[0].velocity) == len(joints[0].effort) == 1
    # The simulator's own count: ticks go on, and simulated time is tick / rate_hz.  (How
    # many per wall second is bench/bench_hil.py's figure.)
    n = len(rig.diag)
    sim = ('motor_sim: drive', '/')  # status name, hardware_id (the namespace by default)
    rig.wait(lambda: sum((s.name, s.hardware_id) == sim for s in rig.diag[n:]) >= 2,
             'two simulator diagnostics')
    first, last = [s for s in rig.diag[n:] if (s.name, s.hardware_id) == sim][:2]
    assert int(_value(last, 'tick')) > int(_value(first, 'tick')) > 0
    for status in (first, last):
        assert float(_value(status, 'sim_time')) == pytest.approx(
            int(_value(status, 'tick')) / 1000.0, rel=0, abs=1e-12)


def test_closed_loop_step_settles(rig):
    _settle(rig)  # the step from rest that `fresh` started
    assert all(math.isfinite(i) for i in rig.current[-50:])
    # The controller commands once per tick: the commands keep pace with the measurements.
    with rig.recording(Float64, 'motor/current', recorder_qos(latched=False)) as current, \
            rig.recording(Float64, 'motor/voltage_command', recorder_qos(latched=False)) as cmd:
        # Counted from the first sample of both (the readers match at different times).
        rig.wait(lambda: len(cmd) and len(current), 'a command and a current sample')
        n_cmd, n_current = len(cmd), len(current)
        rig.wait(lambda: len(cmd) >= n_cmd + 200, '200 commands')
        assert len(cmd) - n_cmd <= len(current) - n_current + 5
    rig.wait(lambda: (_status(rig, 'pid_controller: loop') or {}).get('_message') == 'running',
             'the controller reporting running on /diagnostics')


def test_atomic_gain_change_keeps_integrator(rig):
    _settle(rig)
    with rig.recording(Float64, 'motor/voltage_command', recorder_qos(latched=False)) as cmd:
        rig.wait(lambda: len(cmd) >= 50, '50 commands before the change')
        n = len(cmd)
        result = rig.ctrl_client.set_parameters_atomically(
            {'kp': 8.0, 'ki': 5.0, 'kd': 3.0, 'wd': 2.5})
        assert result.successful, result.reason
        assert rig.ctrl_client.get_parameters(['kp', 'ki', 'kd', 'wd']) == \
            {'kp': 8.0, 'ki': 5.0, 'kd': 3.0, 'wd': 2.5}
        rig.wait(lambda: len(cmd) >= n + 100, '100 commands after the change')
    window = cmd[:n + 100]
    steps = [abs(b - a) for a, b in zip(window, window[1:])]
    # Settled: e ~ 0 and the integral term is kept, so the command does not jump.
    assert max(steps) < 0.05, max(steps)
    rig.wait(lambda: (_status(rig, 'pid_controller: loop') or {}).get('kp') == '8.0',
             'the new kp on /diagnostics')


@pytest.mark.parametrize('name, value, words', [
    ('kp', -1.0, ['kp']),
    ('ki', float('nan'), ['ki']),
    ('kd', float('inf'), ['kd', 'finite']),
    ('wd', 0.0, ['wd', '>= 0.001']),
    ('antiwindup', 'clamp', ['antiwindup', 'one of']),
    ('tracking_time', 1e-4, ['tracking_time', 'sample period']),
    ('kp', 'ten', ['kp', "got 'ten'"]),  # screened before rclpy's type check, which names none
    ('derivative_on', 1.5, ['derivative_on', 'one of']),
])
def test_bad_controller_parameter_rejected(rig, name, value, words):
    before = rig.ctrl_client.get_parameters([name])
    result, = rig.ctrl_client.set_parameters({name: value})
    assert not result.successful
    for word in words:
        assert word in result.reason, result.reason
    assert rig.ctrl_client.get_parameters([name]) == before


def test_bad_atomic_set_changes_nothing(rig):
    before = rig.ctrl_client.get_parameters(['kp', 'ki', 'kd', 'wd'])
    result = rig.ctrl_client.set_parameters_atomically({'kp': 5.0, 'ki': 1.0, 'kd': 1.0,
                                                        'wd': -2.0})
    assert not result.successful and 'wd' in result.reason
    assert rig.ctrl_client.get_parameters(['kp', 'ki', 'kd', 'wd']) == before


def test_wrong_type_in_an_atomic_set_is_named_and_changes_nothing(rig):
    before = rig.ctrl_client.get_parameters(['kp', 'ki', 'kd', 'wd'])
    result = rig.ctrl_client.set_parameters_atomically({'kp': 5.0, 'ki': 'fast', 'kd': 1.0,
                                                        'wd': 2.0})
    assert not result.successful
    assert "ki: must be a finite number >= 0 and <= 100000, got 'fast'" in result.reason, \
        result.reason
    assert rig.ctrl_client.get_parameters(['kp', 'ki', 'kd', 'wd']) == before


def test_unknown_parameter_is_named(rig):
    before = rig.ctrl_client.get_parameters(['kp'])
    result, = rig.ctrl_client.set_parameters({'kpp': 5.0})
    assert not result.successful
    assert 'kpp: not a parameter of /pid_controller' in result.reason, result.reason
    assert 'kp, ' in result.reason  # the known names are listed
    result = rig.ctrl_client.set_parameters_atomically({'kp': 5.0, 'gain': 1.0})
    assert not result.successful and 'gain: not a parameter' in result.reason, result.reason
    assert rig.ctrl_client.get_parameters(['kp']) == before  # the atomic set: all or nothing


def test_integer_accepted_for_float_parameter(rig):
    result, = rig.ctrl_client.set_parameters({'current_limit': 500})
    assert result.successful, result.reason
    assert rig.ctrl_client.get_parameters(['current_limit']) == {'current_limit': 500.0}


def test_simulator_parameters(rig):
    bad, = rig.sim_client.set_parameters({'inertia': -1.0})
    assert not bad.successful and 'inertia' in bad.reason
    typed, = rig.sim_client.set_parameters({'inertia': 'heavy'})
    assert not typed.successful and "inertia: must be" in typed.reason, typed.reason
    unknown, = rig.sim_client.set_parameters({'inertia_kg': 2.0})
    assert not unknown.successful and 'inertia_kg: not a parameter of /motor_sim' in \
        unknown.reason, unknown.reason
    ro, = rig.sim_client.set_parameters({'rate_hz': 500.0})
    assert not ro.successful and 'read-only' in ro.reason
    before = rig.sim_client.get_parameters(['inertia', 'rate_hz'])
    good, = rig.sim_client.set_parameters({'viscous_friction': 0.01})
    assert good.successful, good.reason
    assert rig.sim_client.get_parameters(['viscous_friction']) == {'viscous_friction': 0.01}
    assert rig.sim_client.get_parameters(['inertia', 'rate_hz']) == before  # the bad sets


def test_nan_inputs_ignored_and_counted(rig):
    load = rig.node.create_publisher(Float64, 'motor/load_torque', COMMAND_QOS)
    command = rig.node.create_publisher(Float64, 'motor/voltage_command', COMMAND_QOS)
    rig.wait(lambda: load.get_subscription_count() > 0 and command.get_subscription_count() > 0,
             'the simulator subscribing')
    # The counters are the process's (a reset does not clear them): count from their values now.
    rig.wait(lambda: _status(rig, 'motor_sim: drive') is not None, 'a simulator status')
    start = _status(rig, 'motor_sim: drive')
    loads, commands = int(start['invalid_load_torques']), int(start['invalid_voltage_commands'])
    load.publish(Float64(data=float('nan')))

    def counted():
        # The simulator keeps the latest command only (depth 1): the controller's next command
        # may overwrite ours before it is read, so send it until it has been counted.
        s = _status(rig, 'motor_sim: drive')
        if int(s['invalid_voltage_commands']) == commands:
            command.publish(Float64(data=float('inf')))
            return False
        return int(s['invalid_load_torques']) == loads + 1

    try:
        rig.wait(counted, 'the simulator counting the invalid inputs')
    except AssertionError as exc:
        raise AssertionError(f'{exc}: {_status(rig, "motor_sim: drive")}') from None
    assert all(math.isfinite(w) for w in rig.velocity[-50:])
    assert math.isfinite(float(_status(rig, 'motor_sim: drive')['load_torque']))


def test_resets(rig):
    assert rig.ctrl_client.reset().success
    stamp = (lambda m: (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.position[0],
                        m.velocity[0]))
    with rig.recording(JointState, 'motor/joint_states', recorder_qos(latched=False),
                       field=stamp) as joints:
        rig.wait(lambda: len(joints) > 0, 'a joint state')
        response = rig.sim_client.reset()
        assert response.success, response.message
        # Back to rest: position and velocity exactly 0 at the first tick after the reset.
        rig.wait(lambda: any(p == 0.0 and v == 0.0 for _, p, v in joints), 'a state at rest')
    # Time is kept monotonic through the reset.
    stamps = [t for t, _, _ in joints]
    assert all(b - a == 10**6 for a, b in zip(stamps, stamps[1:]))


def _stall(rig, seconds):
    """
    Stop the simulator process for ``seconds`` (SIGSTOP, SIGCONT): a stall of its timer.

    Return the monotonic time of the SIGCONT (the clock of the statuses' ``steady_time``).
    """
    rig.sim.proc.send_signal(signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        rig.sim.proc.send_signal(signal.SIGCONT)
    return time.monotonic()


def _status_after(rig, since):
    """Wait for a simulator status of a tick more than 100 ticks after ``since``; return it."""
    def ready():
        status = _status(rig, 'motor_sim: drive')
        return status is not None and int(status['tick']) > int(since['tick']) + 100
    rig.wait(ready, 'a simulator status after the stall')
    return _status(rig, 'motor_sim: drive')


def _tick_offset(rig, since, count=3):
    """
    Return ``tick - 1000 steady_time`` at its largest over ``count`` simulator statuses.

    The statuses are the first ``count`` stamped after the monotonic time ``since``; the last
    of them is returned too, as a dict.  A status is published a scheduling delay after its
    last tick (over 30 ms on a loaded machine at normal priority; a stall's catch-up runs its
    owed ticks in one timer call), which lowers its offset and never raises it: the largest
    of a few is the simulator's own.
    """
    def settled():
        return [s for s in rig.diag if s.name == 'motor_sim: drive' and s.hardware_id == '/'
                and float(_value(s, 'steady_time')) > since]

    rig.wait(lambda: len(settled()) >= count, f'{count} simulator statuses after {since:.3f} s')
    statuses = settled()[:count]
    offsets = [int(_value(s, 'tick')) - 1000.0 * float(_value(s, 'steady_time'))
               for s in statuses]
    return max(offsets), {kv.key: kv.value for kv in statuses[-1].values}


def test_a_stall_longer_than_the_catch_up_freezes_the_plant_and_is_counted(rig):
    rig.wait(lambda: _status(rig, 'motor_sim: drive') is not None, 'a simulator status')
    start = _status(rig, 'motor_sim: drive')
    _stall(rig, 0.3)
    after = _status_after(rig, start)
    # One stall beyond max_catch_up (2 ticks at the defaults): the ticks of the stall are not
    # run blind with the command held, they are dropped and counted.  (A loaded machine may
    # add stalls of its own: at least.)
    assert int(after['overruns']) >= int(start['overruns']) + 1
    assert int(after['dropped_ticks']) >= int(start['dropped_ticks']) + 200
    # With a catch-up longer than the stall, simulated time keeps wall time through it.
    assert rig.sim_client.set_parameters({'max_catch_up': 1000})[0].successful
    before, start = _tick_offset(rig, time.monotonic())
    resumed = _stall(rig, 0.3)
    # From 0.5 s after the stall: its catch-up is over.
    offset, end = _tick_offset(rig, resumed + 0.5)
    assert int(end['dropped_ticks']) == int(start['dropped_ticks'])
    # Dropped, the stall would put the simulator 300 ticks behind wall time.
    assert offset == pytest.approx(before, abs=20)
