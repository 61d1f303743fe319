# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The controller node's protection envelope on a lockstep rig: latched in the model's tick.

The controller's ``trip_current`` is below the current of the paper's step, so the step trips
it; in lockstep the node and :func:`~dcmotor_ros.core.simulate.simulate` with the same
parameters latch in the same tick and brake alike, and the node says the breach on
``/diagnostics`` at once.  ``~/clear_fault`` and a new gain set re-arm it; the held setpoint
then trips it again.
"""

import numpy as np
import pytest
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64

from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Scenario, simulate
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.client import NodeClient
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos

pytestmark = pytest.mark.ros

NS = '/envelope'
TRIP_CURRENT = 300.0
TICKS = 400  # the breach, then the brake well under way


@pytest.fixture
def rig(ros_env):
    sim = NodeProcess('motor_sim', ros_env, ['-p', 'mode:=lockstep', '-r', f'__ns:={NS}'])
    ctrl = NodeProcess('pid_controller', ros_env, ['-p', 'use_sim_time:=true', '-r',
                                                   f'__ns:={NS}', '-p',
                                                   f'trip_current:={TRIP_CURRENT}'])
    probe = Probe('probe_envelope', namespace=NS)
    try:
        probe.sim, probe.ctrl = sim, ctrl
        probe.velocity = probe.record(Float64, 'motor/velocity')
        probe.current = probe.record(Float64, 'motor/current')
        probe.commands = probe.record(Float64, 'motor/voltage_command',
                                      recorder_qos(latched=False))
        stamp = (lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        probe.diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                  field=lambda m: (stamp(m), m.status[0]))
        yield probe
    finally:
        probe.close()
        for p in (sim, ctrl):
            p.close()


def statuses(probe) -> list[tuple[int, dict]]:
    """Return (stamp, values with _level and _message) of every status of the controller."""
    out = []
    for stamp, status in probe.diag:
        values = {kv.key: kv.value for kv in status.values}
        if values.get('node') == f'{NS}/pid_controller':
            out.append((stamp, values | {'_level': status.level, '_message': status.message}))
    return out


def wait_status(probe, predicate, what: str, since: int = 0) -> tuple[int, dict]:
    """Wait for a status of the controller after the first ``since`` ones that satisfies."""
    def found():
        return next(((i, t, v) for i, (t, v) in enumerate(statuses(probe)) if i >= since and
                     predicate(v)), None)

    probe.wait(lambda: found() is not None, what, alive=probe.ctrl)
    i, stamp, values = found()
    return i, stamp, values


def test_breach_latched_in_the_models_tick_and_cleared(rig):
    rig.wait(lambda: rig.velocity and rig.current, 'the latched tick 0', START_TIMEOUT,
             alive=rig.sim)
    commands = rig.subscriptions['motor/voltage_command']
    rig.wait(lambda: commands.get_publisher_count() > 0, 'the controller publishing commands',
             START_TIMEOUT, alive=rig.ctrl)
    client = NodeClient(rig.node, f'{NS}/pid_controller', rig.executor, timeout=30.0,
                        services=('clear_fault', 'hold_for_step'))
    client.wait_ready()
    setpoint = rig.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
    rig.wait(lambda: setpoint.get_subscription_count() > 0, 'the controller subscribing')
    assert client.trigger('clear_fault').message == 'no envelope trip to clear'
    setpoint.publish(Float64(data=DEFAULT_SETPOINT))
    rig.wait(lambda: len(rig.commands) >= TICKS, f'{TICKS} lockstep ticks', 120.0,
             alive=rig.sim)

    model = simulate(PlantParams(), ControllerParams(trip_current=TRIP_CURRENT), None,
                     Scenario(horizon=(TICKS - 1) / 1000.0))
    k = int(model.trip_tick[0])
    assert 0 < k < TICKS // 2
    # The node latched in the model's tick and braked as the model does, tick for tick.
    np.testing.assert_allclose(rig.commands[:TICKS], model.voltage[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rig.current[:TICKS], model.current[0], rtol=0, atol=1e-9)
    n, stamp, first = wait_status(rig, lambda v: v['envelope_latched'] == 'True',
                                  'the trip on /diagnostics')
    assert first['_level'] == diagnostics.ERROR
    assert int(first['envelope_tick']) == k and int(first['envelope_trips']) == 1
    assert first['envelope_signal'] == 'current'
    assert float(first['envelope_limit']) == TRIP_CURRENT
    value = float(first['envelope_value'])
    assert value == pytest.approx(model.current[0, k], rel=0, abs=1e-9) and value > TRIP_CURRENT
    for text in ('measured current', repr(value), 'trip_current 300.0 A', f'at tick {k}'):
        assert text in first['_message'], first['_message']
    # Published in the tick of the breach (simulated time), not by the periodic status.
    assert stamp <= (k + 1) * 10**6, stamp
    rig.ctrl.wait_output(f'envelope trip: measured current .* at tick {k}')

    # ~/clear_fault re-arms it: control resumes from rest, and the step trips it again.
    answer = client.trigger('clear_fault')
    assert answer.success and 're-armed' in answer.message, answer.message
    n, _, cleared = wait_status(rig, lambda v: v['envelope_latched'] == 'False',
                                'the latch cleared', n)
    assert cleared['_level'] == diagnostics.OK
    assert cleared['envelope_tick'] == str(k)  # the last breach is still said
    n, _, second = wait_status(rig, lambda v: v['envelope_trips'] == '2', 'the second trip', n)
    assert second['envelope_latched'] == 'True' and int(second['envelope_tick']) > k

    # A parameter set that leaves the gains alone keeps the latch; a new gain set clears it.
    assert client.set_parameters_atomically({'trip_brake_gain': 20.0,
                                             'diagnostics_period': 0.2}).successful
    n = len(statuses(rig))
    n, _, kept = wait_status(rig, lambda v: True, 'a status after the set', n)
    assert kept['envelope_latched'] == 'True' and kept['envelope_trips'] == '2', kept
    assert client.set_parameters_atomically({'kp': 5.0}).successful
    n, _, _ = wait_status(rig, lambda v: v['envelope_latched'] == 'False',
                          'the latch cleared by the new gains', n)
    _, _, third = wait_status(rig, lambda v: v['envelope_trips'] == '3', 'the third trip', n)
    assert float(third['kp']) == 5.0

    # Held for a step: 0 V and the zero state on every tick at setpoint 0 (the law's answer
    # to the brake's motion would not be 0), until a setpoint other than 0.
    # Like ~/reset it re-arms the latched envelope (the third trip's).
    # The setpoint and the service call come by different ways: the hold is asked once the
    # controller reports the setpoint 0 (a hold met by the old setpoint ends at the next tick).
    setpoint.publish(Float64(data=0.0))
    n, _, _ = wait_status(rig, lambda v: float(v['setpoint']) == 0.0, 'the setpoint 0',
                          len(statuses(rig)))
    answer = client.trigger('hold_for_step')
    assert answer.success and answer.message.endswith(', envelope re-armed'), answer.message
    n = len(statuses(rig))
    n, _, held = wait_status(rig, lambda v: v['held_for_step'] == 'True', 'the hold', n)
    assert held['_level'] == diagnostics.OK and held['_message'] == 'held at rest for a step: 0 V'
    assert held['envelope_latched'] == 'False' and held['envelope_trips'] == '3'
    assert [float(held[name]) for name in ('velocity_integral', 'derivative_filter',
                                           'current_integral', 'current_reference')] == [0.0] * 4
    # Every command published after that status is held: a reader matched from now on gets
    # only those (the probe's own reader lags the 1 kHz stream).
    fresh = []
    sub = rig.node.create_subscription(Float64, 'motor/voltage_command',
                                       lambda m: fresh.append(m.data), recorder_qos(latched=False))
    rig.wait(lambda: len(fresh) >= 200, '200 held ticks', alive=rig.sim)
    rig.node.destroy_subscription(sub)
    assert fresh == [0.0] * len(fresh), fresh
    setpoint.publish(Float64(data=DEFAULT_SETPOINT))
    _, _, released = wait_status(rig, lambda v: v['held_for_step'] == 'False', 'the release', n)
    assert float(released['setpoint']) == DEFAULT_SETPOINT
