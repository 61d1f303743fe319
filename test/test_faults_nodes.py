# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Fault injection into the live nodes: a flood of foreign commands, absurd values.

Real processes, real DDS.  The flood: a real-time ``motor_sim`` + ``pid_controller`` rig in its
own namespace, settled on the setpoint, then three foreign publishers of
``motor/voltage_command`` (each a small rclpy process, ``dcmotor_ros.testing.nodes.FLOODER``)
sending as fast as they can; the simulator must count them and, once they are gone, the loop
must be back to normal within 1 s.  Absurd values: a ``pid_controller`` alone, the test playing
the simulator.
"""

import math
import re
import signal
import time
from xml.etree import ElementTree

import pytest
from dcmotor_ros.testing.nodes import flooders, NodeProcess, Probe, START_TIMEOUT

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64

from dcmotor_ros.core.config import PlantParams
from dcmotor_ros.core.plant import check_discrete, discretize, DiscretePlant
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT
from dcmotor_ros.motor_sim_node import MAX_LOAD_TORQUE
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.qos import (COMMAND_QOS, HEARTBEAT_PERIOD_MS, LEASE_ANNOUNCEMENT_S,
                                 LEASE_DURATION_S, MEASUREMENT_QOS, PROFILES_FILE,
                                 recorder_qos)

NS = '/flood'
SIM, CTRL = f'{NS}/motor_sim', f'{NS}/pid_controller'
FLOODERS = 3
FLOOD_SECONDS = 3.0
#: The loop is back to normal this long after the flood ends ...
RECOVERY = 1.0
#: ... and stays so over a window longer than Fast DDS's default heartbeat period (3 s), which
#: would pace the commands of a short reliable reader in bursts.
WINDOW = 4.0


@pytest.fixture(scope='module')
def rig(ros_env):
    # Watchdogs that a loaded machine's scheduling pauses do not trip (as in
    # test_nodes_realtime); the broken rig tripped the simulator's for seconds on end.
    sim = NodeProcess('motor_sim', ros_env, ['-r', f'__ns:={NS}', '-p', 'watchdog_timeout:=1.0'])
    ctrl = NodeProcess('pid_controller', ros_env, ['-r', f'__ns:={NS}',
                                                   '-p', 'watchdog_timeout:=1.0'])
    probe = Probe('probe_faults')
    try:
        probe.env, probe.sim, probe.ctrl = ros_env, sim, ctrl
        probe.velocity = probe.record(Float64, f'{NS}/motor/velocity',
                                      recorder_qos(depth=1, latched=False))
        # (receipt time, status) of every /diagnostics status of this rig's nodes
        probe.diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                  field=lambda m: (time.monotonic(), m.status[0]))
        probe.setpoint = probe.node.create_publisher(Float64, f'{NS}/setpoint', COMMAND_QOS)
        probe.wait(lambda: len(probe.velocity) > 0 and
                   probe.setpoint.get_subscription_count() > 0,
                   'the rig running and the controller subscribing', START_TIMEOUT, alive=sim)
        probe.client(CTRL)  # barrier: the controller's services (and so the node) are up
        yield probe
    finally:
        probe.close()
        for p in (sim, ctrl):
            p.close()


def _of(status, name: str) -> bool:
    """Whether ``status`` is the node ``name``'s (``/ns/node``): ``node: task`` of rig ``/ns``."""
    ns, node = name.rsplit('/', 1)
    task = {'motor_sim': 'drive', 'pid_controller': 'loop'}[node]
    return status.name == f'{node}: {task}' and status.hardware_id == (ns or '/')


def _statuses(probe, name):
    """Return the statuses of node ``name`` so far, each as a dict of its values."""
    return [{kv.key: kv.value for kv in s.values} | {'_level': s.level, '_message': s.message}
            for _, s in probe.diag if _of(s, name)]


def _settle(probe):
    def settled():
        tail = probe.velocity[-50:]
        return len(tail) == 50 and all(abs(w - DEFAULT_SETPOINT) < 0.02 * DEFAULT_SETPOINT
                                       for w in tail)

    probe.setpoint.publish(Float64(data=DEFAULT_SETPOINT))
    n = len(probe.velocity)
    probe.wait(lambda: len(probe.velocity) > n + 50 and settled(),
               'the velocity settling within 2 % of the setpoint', 60.0, alive=probe.sim)


@pytest.mark.ros
def test_command_flood_counted_and_recovered(rig):
    _settle(rig)
    n = len(_statuses(rig, SIM))
    rig.wait(lambda: len(_statuses(rig, SIM)) > n, 'a simulator status', alive=rig.sim)
    before = _statuses(rig, SIM)[-1]
    floods = flooders(f'{NS}/motor/voltage_command', FLOOD_SECONDS, FLOODERS, rig.env)
    try:
        for f in floods:
            rig.wait(lambda: 'flooding' in f.output() or f.proc.poll() is not None,
                     'a flooder matching the simulator', START_TIMEOUT)
        # The flood ends when the flooders have gone (their publishers with them).
        rig.wait(lambda: all(f.proc.poll() is not None for f in floods),
                 'the flooders to finish', START_TIMEOUT + FLOOD_SECONDS)
        end = time.monotonic()
        for f in floods:
            assert f.proc.returncode == 0 and re.search(r'sent [1-9]', f.output()), f.output()
    finally:
        for f in floods:
            f.close()

    # The simulator's clock is steady_time (CLOCK_MONOTONIC, the same clock as ours): wait for
    # its statuses covering the recovery window.
    rig.wait(lambda: float(_statuses(rig, SIM)[-1]['steady_time']) > end + RECOVERY + WINDOW,
             'the simulator status after the recovery window', START_TIMEOUT, alive=rig.sim)
    statuses = _statuses(rig, SIM)
    during = [s for s in statuses if float(before['steady_time']) < float(s['steady_time']) <= end]
    after = [s for s in statuses if float(s['steady_time']) >= end + RECOVERY]
    assert during and len(after) >= 3

    # During the flood: the simulator's clock ran (its statuses show the tick advancing), the
    # foreign commands were counted and their publishers named.
    ticks = [int(s['tick']) for s in [before, *during]]
    assert ticks == sorted(ticks) and ticks[-1] > ticks[0], ticks
    assert int(after[0]['excess_commands']) > int(before['excess_commands'])
    assert max(int(s['commands_per_tick_max']) for s in during) > 1
    flooded = [s for s in during if 'flooder_' in s['foreign_command_publishers']]
    assert flooded and any(s['_level'] == diagnostics.WARN and 'foreign' in s['_message']
                           for s in flooded)

    # From 1 s after the flood on: the drive enabled, the watchdog not tripping, no foreign
    # publisher left, the controller's commands read and applied.
    seen = [(s['steady_time'], s['drive_enabled'], s['watchdog_trips'], s['commands_received'],
             s['excess_commands'], s['_message']) for s in after]
    ctrl = [(c.get('ticks'), c.get('starved'), c['_message']) for c in _statuses(rig, CTRL)[-5:]]
    assert all(s['drive_enabled'] == 'True' for s in after), (seen, ctrl)
    assert len({s['watchdog_trips'] for s in after}) == 1, seen
    assert all(s['foreign_command_publishers'] == '' and s['_level'] == diagnostics.OK
               for s in after), seen
    assert int(after[-1]['commands_received']) > int(after[0]['commands_received'])
    # ... and the loop back on the setpoint.
    _settle(rig)


def test_fastdds_profile_matches_the_constants():
    # One fact, two forms: the XML profile Fast DDS reads and the constant the docs quote.
    root = ElementTree.parse(PROFILES_FILE).getroot()
    period = root.find('.//{*}data_writer[@is_default_profile="true"]/{*}times/'
                       '{*}heartbeatPeriod')
    ms = int(period.find('{*}sec').text) * 1000 + int(period.find('{*}nanosec').text) / 1e6
    assert ms == HEARTBEAT_PERIOD_MS
    discovery = root.find('.//{*}participant[@is_default_profile="true"]/{*}rtps/{*}builtin/'
                          '{*}discovery_config')
    for tag, seconds in (('leaseDuration', LEASE_DURATION_S),
                         ('leaseAnnouncement', LEASE_ANNOUNCEMENT_S)):
        d = discovery.find(f'{{*}}{tag}')
        assert int(d.find('{*}sec').text) + int(d.find('{*}nanosec').text) / 1e9 == seconds


CTRL_NS = '/fault_ctrl'


@pytest.fixture(scope='module')
def controller(ros_env):
    # No watchdog: the test's ticks come when it sends them.
    ctrl = NodeProcess('pid_controller', ros_env, ['-r', f'__ns:={CTRL_NS}',
                                                   '-p', 'watchdog_timeout:=0.0'])
    probe = Probe('probe_faults_ctrl')
    try:
        probe.ctrl = ctrl
        probe.commands = probe.record(Float64, f'{CTRL_NS}/motor/voltage_command',
                                      recorder_qos(latched=False))
        probe.diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                  field=lambda m: (time.monotonic(), m.status[0]))
        pubs = [probe.node.create_publisher(Float64, f'{CTRL_NS}/{topic}', qos)
                for topic, qos in (('motor/velocity', MEASUREMENT_QOS),
                                   ('motor/current', MEASUREMENT_QOS),
                                   ('setpoint', COMMAND_QOS))]
        probe.velocity, probe.current, probe.setpoint = pubs
        commands = probe.subscriptions[f'{CTRL_NS}/motor/voltage_command']
        probe.wait(lambda: min(p.get_subscription_count() for p in pubs) > 0 and
                   commands.get_publisher_count() > 0, 'the controller matched', START_TIMEOUT,
                   alive=ctrl)
        probe.params = probe.client(f'{CTRL_NS}/pid_controller')  # barrier, as in the others
        yield probe
    finally:
        probe.close()
        ctrl.close()


def _tick(probe, velocity, current=0.0):
    """Play one simulator tick; return the controller's answer."""
    n = len(probe.commands)
    probe.velocity.publish(Float64(data=velocity))
    probe.current.publish(Float64(data=current))
    probe.wait(lambda: len(probe.commands) > n, f'the answer to velocity {velocity!r}',
               alive=probe.ctrl)
    return probe.commands[-1]


@pytest.mark.ros
@pytest.mark.parametrize('values, rule', [
    ({'kp': 1e308, 'ki': 1e308, 'kd': 1e308, 'wd': 1e308}, 'kp: must be a finite number >= 0 '
                                                           'and <= 10000'),
    ({'ki': 1e6}, 'ki: must be a finite number >= 0 and <= 100000'),
    ({'wd': 1e-300}, 'wd: must be a finite number >= 0.001 and <= 1e+06'),
    ({'voltage_limit': 1e9}, 'voltage_limit: must be a finite number >= 0.001 and <= 1000'),
    ({'tacho_gain': 1e-300}, 'tacho_gain: must be a finite number >= 1e-06 and <= 100'),
])
def test_absurd_controller_parameters_refused(controller, values, rule):
    before = controller.params.get_parameters(list(values))
    result = controller.params.set_parameters_atomically(values)
    assert not result.successful and rule in result.reason, result.reason
    assert controller.params.get_parameters(list(values)) == before


def _ctrl_status(probe):
    for _, status in reversed(probe.diag):
        if _of(status, f'{CTRL_NS}/pid_controller'):
            return {kv.key: kv.value for kv in status.values} | {'_level': status.level,
                                                                 '_message': status.message}
    return {}


@pytest.mark.ros
def test_non_finite_controller_state_faults_and_recovers(controller):
    # Within the bounds, back-calculation anti-windup and a measured 1e308 rad/s overflow the
    # velocity integral (kp * e = -inf, and the back-calculation feeds v_s - v = +inf back).
    result = controller.params.set_parameters_atomically({'antiwindup': 'back_calculation',
                                                          'kp': 1e4})
    assert result.successful, result.reason
    controller.setpoint.publish(Float64(data=10.0))
    assert _tick(controller, 1.0) != 0.0
    faults = int(_ctrl_status(controller).get('faults', 0))

    assert _tick(controller, 1e308) == 0.0  # the fault: 0 V
    controller.wait(lambda: _ctrl_status(controller).get('_level') == diagnostics.ERROR,
                    'the fault on /diagnostics', alive=controller.ctrl)
    status = _ctrl_status(controller)
    assert 'non-finite velocity_integral' in status['_message'], status
    assert '1e+308' in status['fault'] and int(status['faults']) == faults + 1
    assert all(float(status[k]) == 0.0
               for k in ('velocity_integral', 'derivative_filter', 'current_integral'))
    controller.ctrl.wait_output('non-finite velocity_integral')

    # The next valid input resumes control: no ~/reset.
    u = _tick(controller, 1.0)
    assert u != 0.0 and math.isfinite(u)
    controller.wait(lambda: _ctrl_status(controller).get('_level') == diagnostics.OK,
                    'the controller healthy again on /diagnostics', alive=controller.ctrl)
    assert int(_ctrl_status(controller)['faults']) == faults + 1
    controller.ctrl.wait_output('control resumed')


@pytest.mark.ros
def test_a_restarted_node_is_not_its_own_namesake(ros_env, tmp_path):
    # A node killed without a goodbye stays in the graph of those that knew it for a lease
    # (here 30 s, Fast DDS's own default is 20 s); the node started in its place does not see
    # it (the dead one announces nothing, and discovery is not relayed), so its status counts
    # 1 node of its name and no WARN.
    ns, args = '/ghost', ['-r', '__ns:=/ghost', '-p', 'diagnostics_period:=0.2']
    profile = tmp_path / 'lease30.xml'
    with open(PROFILES_FILE, encoding='utf-8') as fh:
        text = fh.read()
    assert text.count(f'<sec>{LEASE_DURATION_S}</sec>') == 1
    profile.write_text(text.replace(f'<sec>{LEASE_DURATION_S}</sec>', '<sec>30</sec>'))
    with Probe('probe_ghost') as probe:
        statuses = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                field=lambda m: m.status[0])

        def names():
            return [n for n, space in probe.node.get_node_names_and_namespaces()
                    if space == ns and n == 'pid_controller']

        first = NodeProcess('pid_controller',
                            {**ros_env, 'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile)}, args)
        try:
            probe.wait(lambda: any(_of(s, f'{ns}/pid_controller') for s in statuses),
                       'a status of the first controller', START_TIMEOUT, alive=first)
        finally:
            first.stop(signal.SIGKILL)
        statuses.clear()
        second = NodeProcess('pid_controller', ros_env, args)
        try:
            # The probe, which knew the first, sees both.
            probe.wait(lambda: len(names()) == 2, 'the second controller beside the ghost',
                       START_TIMEOUT, alive=second)
            probe.wait(lambda: sum(_of(s, f'{ns}/pid_controller') for s in statuses) >= 5,
                       '5 statuses of the second controller', alive=second)
            assert len(names()) == 2
        finally:
            second.stop()
    mine = [{kv.key: kv.value for kv in s.values} for s in statuses
            if _of(s, f'{ns}/pid_controller')]
    assert all(v['same_name_nodes'] == '1' for v in mine), mine
    assert not any('nodes named' in s.message for s in statuses)


SIM_NS = '/fault_sim'


@pytest.fixture(scope='module')
def simulator(ros_env):
    sim = NodeProcess('motor_sim', ros_env, ['-r', f'__ns:={SIM_NS}',
                                             '-p', 'watchdog_timeout:=0.0'])
    probe = Probe('probe_faults_sim')
    try:
        probe.sim = sim
        probe.diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                  field=lambda m: (time.monotonic(), m.status[0]))
        probe.load = probe.node.create_publisher(Float64, f'{SIM_NS}/motor/load_torque',
                                                 COMMAND_QOS)
        probe.wait(lambda: probe.load.get_subscription_count() > 0, 'the simulator subscribing',
                   START_TIMEOUT, alive=sim)
        probe.params = probe.client(f'{SIM_NS}/motor_sim')
        yield probe
    finally:
        probe.close()
        sim.close()


@pytest.mark.ros
@pytest.mark.parametrize('values, rule', [
    ({'inertia': 1e-300}, 'inertia: must be a finite number >= 1e-07 and <= 10000'),
    ({'armature_inductance': 1e-300}, 'armature_inductance: must be a finite number >= 1e-07 '
                                      'and <= 100'),
    ({'viscous_friction': 1e308}, 'viscous_friction: must be a finite number >= 0 and <= 10000'),
    ({'tacho_time_constant': 1e9}, 'tacho_time_constant: must be a finite number >= 1e-07 and '
                                   '<= 1000'),
])
def test_absurd_plant_parameters_refused(simulator, values, rule):
    before = simulator.params.get_parameters(list(values))
    result = simulator.params.set_parameters_atomically(values)
    assert not result.successful and rule in result.reason, result.reason
    assert simulator.params.get_parameters(list(values)) == before


@pytest.mark.ros
def test_load_torque_beyond_the_bound_counted_like_nan(simulator):
    def status():
        for _, s in reversed(simulator.diag):
            if _of(s, f'{SIM_NS}/motor_sim'):
                return {kv.key: kv.value for kv in s.values}
        return {}

    simulator.wait(lambda: status(), 'a simulator status', alive=simulator.sim)
    invalid = int(status()['invalid_load_torques'])
    simulator.load.publish(Float64(data=1e308))
    simulator.wait(lambda: int(status()['invalid_load_torques']) == invalid + 1,
                   'the 1e308 N m load torque counted invalid', alive=simulator.sim)
    assert float(status()['load_torque']) == 0.0 and status()['velocity'] == '0.0'
    simulator.load.publish(Float64(data=MAX_LOAD_TORQUE))  # the bound itself is a load
    simulator.wait(lambda: float(status()['load_torque']) == MAX_LOAD_TORQUE,
                   'the bound accepted', alive=simulator.sim)
    assert int(status()['invalid_load_torques']) == invalid + 1


def test_discretized_matrices_checked():
    good = discretize(PlantParams())
    assert check_discrete(*good) is None
    nan = good[0].copy()
    nan[2, 2] = math.nan
    assert check_discrete(nan, good[1]) == 'not finite'
    assert check_discrete(1.01 * good[0], good[1]).startswith('unstable: spectral radius')
    # The corners of the bounds discretize into a physical drive.
    for corner in ({'inertia': 1e-7, 'armature_inductance': 1e-7, 'rate_hz': 1.0},
                   {'inertia': 1e4, 'armature_resistance': 1e-6, 'rate_hz': 1e6},
                   {'viscous_friction': 1e4, 'inertia': 1e-7, 'converter_time_constant': 1e3}):
        DiscretePlant.from_params(PlantParams(**corner))
