# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A rig that is not the model, live: real node processes, real DDS, an isolated domain.

- lockstep with every effect on (friction, delay, dead zone, heating, an armed trip, seeded
  noise, 10-bit ADC at 5 V full scale) equals :func:`simulate` of the same parameter file;
- an overcurrent trip: 0 V, ERROR on /diagnostics with ``trips``, ``~/clear_fault``
  re-enables; ``reset_service: false`` offers no ``~/reset``;
- ``dcmotor hil --sim-params RIG.yaml`` runs its rig with that file.
"""

import json
import pathlib

import numpy as np
import pytest
import yaml
from dcmotor_ros.testing.nodes import dcmotor, NodeProcess, Probe, START_TIMEOUT

from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from dcmotor_ros.commands.simulate import load_config
from dcmotor_ros.core.plant import DiscretePlant, plant_step
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Scenario, simulate
from dcmotor_ros.motor_sim_node import TEMPERATURE_EVERY
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos

pytestmark = pytest.mark.ros

RIGS = pathlib.Path(__file__).resolve().parent.parent / 'config' / 'rigs'
TICKS = 2001


def every_effect(tmp_path: pathlib.Path) -> pathlib.Path:
    """
    Write a parameter file: the sticky and the laggy rig's effects, and an armed trip.

    The trip is at 700 A: with the delay, the loop's current overshoots 600 A, not 700 A.
    """
    values = {}
    for rig in ('sticky', 'laggy'):
        doc = yaml.safe_load((RIGS / f'{rig}.yaml').read_text())
        values.update(doc['/**/motor_sim']['ros__parameters'])
    values.update(overcurrent_trip=700.0, overcurrent_trip_time=0.005, noise_seed=7)
    path = tmp_path / 'every_effect.yaml'
    path.write_text(yaml.safe_dump({'/**/motor_sim': {'ros__parameters': values}}))
    return path


def test_lockstep_with_every_effect_equals_simulate(ros_env, tmp_path):
    params = every_effect(tmp_path)
    ns = '/effects'
    sim = NodeProcess('motor_sim', ros_env, ['--params-file', str(params), '-p',
                                             'mode:=lockstep', '-r', f'__ns:={ns}',
                                             '-r', f'/clock:={ns}/clock'])
    ctrl = NodeProcess('pid_controller', ros_env, ['-p', 'use_sim_time:=true', '-r',
                                                   f'__ns:={ns}', '-r', f'/clock:={ns}/clock'])
    try:
        with Probe('probe_effects', namespace=ns) as probe:
            velocity = probe.record(Float64, 'motor/velocity')
            current = probe.record(Float64, 'motor/current')
            joints = probe.record(JointState, 'motor/joint_states',
                                  field=lambda m: (m.velocity[0], m.position[0]))
            temperature = probe.record(Temperature, 'motor/temperature',
                                       field=lambda m: (m.header.stamp.sec * 10**9 +
                                                        m.header.stamp.nanosec, m.temperature))
            commands = probe.record(Float64, 'motor/voltage_command', recorder_qos(latched=False))
            probe.wait(lambda: velocity and current and joints, 'the latched tick 0',
                       START_TIMEOUT, alive=sim)
            subs = probe.subscriptions['motor/voltage_command']
            probe.wait(lambda: subs.get_publisher_count() > 0, 'the controller publishing',
                       START_TIMEOUT, alive=ctrl)
            setpoint = probe.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
            probe.wait(lambda: setpoint.get_subscription_count() > 0, 'the controller')
            setpoint.publish(Float64(data=DEFAULT_SETPOINT))
            streams = (velocity, current, joints, commands)
            probe.wait(lambda: min(map(len, streams)) >= TICKS, f'{TICKS} ticks', 180.0,
                       alive=sim)
            probe.wait(lambda: len(temperature) > (TICKS - 1) // TEMPERATURE_EVERY,
                       'the temperatures of the run', alive=sim)
    finally:
        for p in (sim, ctrl):
            p.close()

    plant, ctrl_params = load_config([str(params)])
    ref = simulate(plant, ctrl_params, None,
                   Scenario(setpoint=DEFAULT_SETPOINT, horizon=(TICKS - 1) / 1000.0))
    js = np.array(joints[:TICKS])
    np.testing.assert_allclose(velocity[:TICKS], ref.velocity[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(current[:TICKS], ref.current[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(js[:, 0], ref.velocity_true[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(commands[:TICKS], ref.voltage[0], rtol=0, atol=1e-9)
    # Every effect acted: quantized noisy measurements, a shaft stuck at first, heating.
    lsb = 2.0 * plant.sensor_full_scale / 2 ** plant.adc_bits / plant.tacho_gain
    codes = np.asarray(velocity[:TICKS]) / lsb
    np.testing.assert_allclose(codes, np.round(codes), rtol=0, atol=1e-6)
    assert js[1, 0] == 0.0 and js[-1, 0] > 30.0
    # The published temperatures are those of the core state, replayed with the commands.
    dplant = DiscretePlant.from_params(plant)
    X = dplant.rest()
    expect = []
    for k in range(TICKS):
        if k % TEMPERATURE_EVERY == 0:
            expect.append((k * 10**6, dplant.temperature(X)[0]))
        plant_step(dplant, X, [commands[k]], [0.0])
    got = np.array(temperature[:len(expect)])
    np.testing.assert_array_equal(got[:, 0], [e[0] for e in expect])
    np.testing.assert_allclose(got[:, 1], [e[1] for e in expect], rtol=0, atol=1e-9)
    assert got[-1, 1] > plant.ambient_temperature + 1.0


def _latest(diag, name):
    """Return the latest status of node ``name`` (its full name, the status's value ``node``)."""
    for status in reversed(diag):
        if any(kv.key == 'node' and kv.value == name for kv in status.values):
            return status
    return None


def test_tripped_rig_is_an_error_until_clear_fault(ros_env):
    # The probe is the controller of a lockstep rig with trip.yaml: 5 V on every tick draws
    # far more than 550 A, the bridge trips; clear_fault re-enables it.
    ns = '/tripped'
    name = f'{ns}/motor_sim'
    sim = NodeProcess('motor_sim', ros_env, ['--params-file', str(RIGS / 'trip.yaml'), '-p',
                                             'mode:=lockstep', '-p', 'reset_service:=false',
                                             '-r', f'__ns:={ns}', '-r', f'/clock:={ns}/clock'])
    try:
        with Probe('probe_trip', namespace=ns) as probe:
            joints = probe.record(JointState, 'motor/joint_states',
                                  field=lambda m: (m.velocity[0], m.effort[0]))
            diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                field=lambda m: m.status[0])
            # A controller reads both measurements: the simulator's lockstep tick gate publishes
            # the first tick once such a reader and a command publisher are in the graph.
            probe.record(Float64, 'motor/velocity')
            probe.record(Float64, 'motor/current')
            command = probe.node.create_publisher(Float64, 'motor/voltage_command', COMMAND_QOS)
            probe.wait(lambda: joints, 'the latched tick 0', START_TIMEOUT, alive=sim)
            probe.wait(lambda: command.get_subscription_count() > 0, 'the simulator')

            sent = []

            def answer(volts: float, ticks: int) -> None:
                for _ in range(ticks):
                    n = len(joints)
                    command.publish(Float64(data=volts))
                    sent.append(volts)
                    probe.wait(lambda: len(joints) > n, 'the next tick', alive=sim)

            answer(5.0, 40)
            probe.wait(lambda: (s := _latest(diag, name)) is not None and
                       s.level == DiagnosticStatus.ERROR and 'overcurrent' in s.message,
                       'ERROR on /diagnostics', alive=sim)
            values = {kv.key: kv.value for kv in _latest(diag, name).values}
            assert values['trips'] == '1' and values['tripped'] == 'True'
            assert 'overcurrent trip' in sim.output()
            answer(5.0, 100)  # latched: 0 V whatever is commanded
            # No ~/reset on this rig (reset_service: false); ~/clear_fault re-enables.
            services = dict(probe.node.get_service_names_and_types())
            assert f'{name}/clear_fault' in services and f'{name}/reset' not in services
            client = probe.node.create_client(Trigger, f'{name}/clear_fault')
            assert client.wait_for_service(START_TIMEOUT)
            future = client.call_async(Trigger.Request())
            probe.wait(future.done, 'the clear_fault answer', alive=sim)
            assert future.result().success and 're-enabled' in future.result().message
            cleared_at = len(sent)
            probe.wait(lambda: (s := _latest(diag, name)) is not None and
                       s.level != DiagnosticStatus.ERROR, 'the ERROR cleared on /diagnostics',
                       alive=sim)
            answer(0.05, 20)  # 2.4 V on the armature: about 240 A at stall
            values = {kv.key: kv.value for kv in _latest(diag, name).values}
            assert values['trips'] == '1' and values['tripped'] == 'False'
    finally:
        sim.close()
    # The rig's motion is the core's with the same commands and the fault cleared at the same
    # tick: the trip applied 0 V from its period to the clear (the core tests prove that), and
    # without the trip the motion would have differed.
    plant, _ = load_config([str(RIGS / 'trip.yaml')])
    ideal = DiscretePlant.from_params(load_config([])[0])
    dplant = DiscretePlant.from_params(plant)
    X, Xi = dplant.rest(), ideal.rest()
    tripped, differs = [], False
    for k, volts in enumerate(sent):
        if k == cleared_at:
            dplant.clear_fault(X)
        assert joints[k][0] == pytest.approx(X[0, 2], rel=0, abs=1e-9)
        assert joints[k][1] == pytest.approx(dplant.torque(X[0]), rel=0, abs=1e-6)
        differs |= abs(X[0, 2] - Xi[0, 2]) > 1e-3
        tripped.append(bool(dplant.tripped(X)[0]))
        plant_step(dplant, X, [volts], [0.0])
        plant_step(ideal, Xi, [volts], [0.0])
    assert differs and any(tripped[:40]) and all(tripped[40:cleared_at])
    assert not any(tripped[cleared_at:])


def test_reset_service_is_start_up_only(ros_env):
    sim = NodeProcess('motor_sim', ros_env, ['-r', '__ns:=/noreset', '-p',
                                             'reset_service:=false'])
    try:
        with Probe('probe_noreset') as probe:
            client = probe.node.create_client(Trigger, '/noreset/motor_sim/clear_fault')
            probe.wait(lambda: client.service_is_ready(), 'the simulator\'s services',
                       START_TIMEOUT, alive=sim)
            services = dict(probe.node.get_service_names_and_types())
            assert '/noreset/motor_sim/reset' not in services
            params = AsyncParameterClient(probe.node, '/noreset/motor_sim')
            assert params.wait_for_services(START_TIMEOUT)
            future = params.set_parameters([Parameter('reset_service', value=True)])
            probe.wait(future.done, 'the set_parameters answer', alive=sim)
            result = future.result().results[0]
            assert not result.successful and 'read-only' in result.reason.lower()
    finally:
        sim.close()


def test_dcmotor_hil_sim_params_runs_the_rig(tmp_path):
    # One live evaluation on the sticky rig equals `dcmotor simulate --config` of that rig (the
    # tuner reads nothing of the file; the rig's own parameters make it sticky).
    rig = str(RIGS / 'sticky.yaml')
    live_json, model_json = tmp_path / 'live.json', tmp_path / 'model.json'
    res = dcmotor('hil', '--gains', '9.917', '7.689', '3.804', '2.019', '--horizon', '0.5',
                  '--sim-params', rig, '--json', str(live_json), '--out', str(tmp_path / 'one'))
    assert res.returncode == 0, res.stdout + res.stderr
    sim = dcmotor('simulate', '--horizon', '0.5', '--config', rig, '--json', str(model_json))
    assert sim.returncode == 0, sim.stderr
    a, b = json.loads(live_json.read_text()), json.loads(model_json.read_text())
    for key in ('t', 'velocity', 'velocity_true', 'current', 'voltage'):
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-9, err_msg=key)
    paper = simulate(load_config([])[0], load_config([])[1], None, Scenario(horizon=0.5))
    assert np.max(np.abs(np.asarray(a['velocity']) - paper.velocity[0])) > 0.1  # not the paper
    bad = dcmotor('hil', '--gains', '1', '1', '1', '1', '--sim-params', str(tmp_path / 'no.yaml'),
                  '--out', str(tmp_path / 'bad'))
    assert bad.returncode != 0 and 'no.yaml' in bad.stderr
