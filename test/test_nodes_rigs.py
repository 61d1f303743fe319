# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``dcmotor bringup`` with two namespaced rigs in one domain: no cross-talk, Ctrl-C stops all.

Each rig gets its own setpoint and must settle on it; a command published to one rig must not
reach the other.
"""

import argparse
import signal
import sys

import pytest
import yaml
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

from std_msgs.msg import Float64

from dcmotor_ros.commands import bringup
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos

pytestmark = pytest.mark.ros

RIGS = {'rig1': 20.0, 'rig2': 40.0}


def test_bringup_command_lines():
    parser = argparse.ArgumentParser()
    bringup.add_arguments(parser)
    cmds = bringup.commands(parser.parse_args(['--lockstep', '--ns', 'rig1', '--ns', '/rig2/']))
    assert len(cmds) == 4
    sim1, ctrl1, sim2, ctrl2 = cmds
    assert sim1[2] == 'dcmotor_ros.motor_sim_node'
    assert ctrl2[2] == 'dcmotor_ros.pid_controller_node'
    assert '__ns:=/rig1' in sim1 and '__ns:=/rig2' in ctrl2
    assert 'mode:=lockstep' in sim1 and 'use_sim_time:=true' in ctrl1
    assert '/clock:=/rig2/clock' in sim2 and '/clock:=/rig2/clock' in ctrl2


def test_two_rigs_do_not_cross_talk(ros_env, tmp_path):
    # Four loops at 1 kHz overload a busy 2-core machine, and this test is about names, not
    # rates: both rigs run at 250 Hz (simulator and controller alike), with a watchdog that
    # scheduling pauses do not trip.  A /** section applies in any namespace.
    params = tmp_path / 'rigs.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'watchdog_timeout': 1.0,
                                                                  'rate_hz': 250.0}}}))
    cmd = [sys.executable, '-m', 'dcmotor_ros.cli', 'bringup', '--ns', 'rig1', '--ns', 'rig2',
           '--sim-params', str(params), '--controller-params', str(params)]
    proc = NodeProcess(cmd, ros_env)
    try:
        with Probe('probe_rigs') as probe:
            # Latest samples only (depth 1): four 1 kHz topics are more than this probe needs.
            latest = recorder_qos(depth=1, latched=False)
            velocity = {rig: probe.record(Float64, f'/{rig}/motor/velocity', latest)
                        for rig in RIGS}
            commands = {rig: probe.record(Float64, f'/{rig}/motor/voltage_command', latest)
                        for rig in RIGS}
            setpoints = {rig: probe.node.create_publisher(Float64, f'/{rig}/setpoint',
                                                          COMMAND_QOS) for rig in RIGS}
            probe.wait(lambda: all(p.get_subscription_count() > 0 for p in setpoints.values())
                       and all(velocity.values()), 'both rigs up', START_TIMEOUT, alive=proc)
            for rig, value in RIGS.items():
                setpoints[rig].publish(Float64(data=value))

            def settled():
                return all(len(velocity[r]) > 50 and
                           all(abs(w - v) < 0.02 * v for w in velocity[r][-50:])
                           for r, v in RIGS.items())

            try:
                probe.wait(settled, 'each rig settling on its own setpoint', 60.0, alive=proc)
            except AssertionError as exc:
                state = {r: (len(velocity[r]), velocity[r][-3:], commands[r][-3:]) for r in RIGS}
                raise AssertionError(f'{exc}: {state}\n{proc.output()[-3000:]}') from None
            names = {(ns, n) for n, ns in probe.node.get_node_names_and_namespaces()}
            for rig in RIGS:
                assert (f'/{rig}', 'motor_sim') in names
                assert (f'/{rig}', 'pid_controller') in names
            topics = {t for t, _ in probe.node.get_topic_names_and_types()}
            assert '/motor/velocity' not in topics and '/setpoint' not in topics
            # The loops are independent: their steady commands differ (different speeds).
            assert abs(commands['rig1'][-1] - commands['rig2'][-1]) > 0.2
        assert proc.stop(signal.SIGINT) == 130, proc.output()  # 128 + SIGINT, nodes stopped
        assert 'Traceback' not in proc.output(), proc.output()
        assert proc.count(r'\[rig[12]\.(motor_sim|pid_controller)\]') >= 4
    finally:
        proc.close()
