# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ga_tuner as a ROS service: ``autostart: false``, ``~/start``, ``~/cancel``, /diagnostics.

One node process, driven through its services and parameter services only, runs two tunings
one after the other in model mode (fast, no rig needed): the first to its end, the second,
reconfigured while idle, cancelled after its first generations.  One small live check: a HIL
run on a lockstep rig cancelled in its second generation ends after the evaluations in flight
with the outputs of the first.  Waits are on conditions with timeouts, never on bare sleeps.
"""

import json
import signal
import sys

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from std_srvs.srv import Trigger

from dcmotor_ros.hil import bag
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.hil.supervisor import rig_commands
from dcmotor_ros.ros.client import NoAnswer, NodeClient
from dcmotor_ros.ros.qos import recorder_qos
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT, TIMEOUT

pytestmark = pytest.mark.ros

STATUS = 'ga_tuner: tuning'
IDLE = {'mode': 'model', 'autostart': False, 'model_population_size': 4,
        'model_generations': 2, 'population_size': 4, 'max_generations': 2, 'horizon': 0.3,
        'seed': 1}


class Tuner:
    """The node process, a probe with clients of its services and the statuses it said."""

    def __init__(self, env, path):
        self.proc = NodeProcess([sys.executable, '-m', 'dcmotor_ros.ga_tuner_node',
                                 '--ros-args', '--params-file', str(path)], env)
        self.probe = Probe('service_probe')
        self.statuses = self.probe.record(
            DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
            field=lambda m: [s for s in m.status if s.name == STATUS])
        node = self.probe.node
        self.clients = {n: node.create_client(Trigger, f'/ga_tuner/{n}')
                        for n in ('start', 'cancel')}
        self.params = NodeClient(node, '/ga_tuner', self.probe.executor, timeout=TIMEOUT)
        self.probe.wait(lambda: all(c.service_is_ready() for c in self.clients.values()) and
                        self.params.parameter_services_ready(), 'the ga_tuner services',
                        START_TIMEOUT, alive=self.proc)
        # A service seen is not yet a service that answers: Fast DDS's server waits a short
        # while for the client's response reader and drops the answer if discovery is slower
        # (a loaded machine). One answered call proves the round trip before the tests call.
        self.probe.wait(self._answers, 'an answer of /ga_tuner/list_parameters',
                        START_TIMEOUT, alive=self.proc)

    def _answers(self):
        try:
            self.params.list_parameters(timeout=2.0)
        except NoAnswer:
            return False
        return True

    def call(self, name):
        future = self.clients[name].call_async(Trigger.Request())
        self.probe.wait(future.done, f'the answer of ~/{name}', alive=self.proc)
        return future.result()

    def latest(self):
        """Return the latest tuner status as a dict (message, hardware_id, values)."""
        found = [s for batch in self.statuses for s in batch]
        if not found:
            return {}
        s = found[-1]
        return {'_message': s.message, '_hardware_id': s.hardware_id, '_level': s.level,
                **{kv.key: kv.value for kv in s.values}}

    def wait_idle_after(self, run):
        self.probe.wait(lambda: self.latest().get('stage') == 'idle' and
                        self.latest().get('run') == str(run), f'run {run} to end',
                        120.0, alive=self.proc)
        return self.latest()

    def close(self):
        self.probe.close()
        self.proc.close()


def _tuner(ros_env, tmp_path, **params):
    path = tmp_path / 'ga_tuner.yaml'
    path.write_text(yaml.safe_dump({'ga_tuner': {'ros__parameters': {
        **IDLE, 'output_dir': str(tmp_path / 'first'), **params}}}))
    return Tuner(ros_env, path)


@pytest.fixture
def tuner(ros_env, tmp_path):
    t = _tuner(ros_env, tmp_path)
    try:
        yield t
    finally:
        t.close()


def test_two_tunings_through_the_services(tuner, tmp_path):
    # Idle: a status on /diagnostics, nothing to cancel.
    tuner.probe.wait(lambda: tuner.latest().get('stage') == 'idle', 'an idle status',
                     alive=tuner.proc)
    assert tuner.latest()['_hardware_id'] == '/'
    answer = tuner.call('cancel')
    assert not answer.success and answer.message == 'no tuning in flight'

    # The first run, with the start-up parameters, to its end.
    answer = tuner.call('start')
    assert answer.success, answer.message
    end = tuner.wait_idle_after(1)
    assert end['exit_code'] == '0' and end['_level'] == diagnostics.OK, end
    first = json.loads((tmp_path / 'first' / 'results.json').read_text())
    assert first['evaluations'] == 8 and first['stop_reason'] != 'cancelled'

    # Reconfigured while idle: a long run this time, into another directory.
    second = tmp_path / 'second'
    result = tuner.params.set_parameters_atomically(
        {'output_dir': str(second), 'model_generations': 100000, 'stall_generations': 100000,
         'model_population_size': 6, 'seed': 2})
    assert result.successful, result.reason
    answer = tuner.call('start')
    assert answer.success, answer.message
    # While it runs: a second start and a parameter set are refused, with a reason.
    answer = tuner.call('start')
    assert not answer.success and 'a tuning is in flight' in answer.message
    result = tuner.params.set_parameters_atomically({'seed': 5})
    assert not result.successful and 'a tuning is in flight' in result.reason
    assert tuner.params.get_parameters(['seed']) == {'seed': 2}
    tuner.probe.wait(lambda: tuner.latest().get('stage') == 'ga' and
                     int(tuner.latest()['generation']) >= 2, 'two generations of run 2',
                     alive=tuner.proc)
    answer = tuner.call('cancel')
    assert answer.success, answer.message
    end = tuner.wait_idle_after(2)
    assert end['exit_code'] == '0', end
    assert end['_level'] == diagnostics.WARN and 'cancelled' in end['_message'], end

    # The cancelled run's outputs: what was done, its checkpoint, its bag closed and readable.
    doc = json.loads((second / 'results.json').read_text())
    assert doc['stop_reason'] == 'cancelled'
    assert doc['settings']['model_population_size'] == 6 and doc['settings']['seed'] == 2
    assert 6 * 3 <= doc['evaluations'] < 6 * 100000
    assert doc['evaluations'] % 6 == 0  # whole generations only
    assert (second / 'checkpoint.json').is_file() and (second / 'pid_controller.yaml').is_file()
    assert len(bag.read_evaluations(second / 'bag')) == doc['evaluations']
    # Still up and idle: the node serves a third start.
    assert tuner.proc.proc.poll() is None


def test_parameters_are_declared_from_the_schema(tuner):
    names = tuner.params.list_parameters()
    assert {'autostart', 'bounds.kp', 'rigs', 'population_size'} <= set(names)
    auto, size, kp = tuner.params.describe_parameters(['autostart', 'population_size',
                                                       'bounds.kp'])
    assert auto.read_only and not size.read_only and not kp.read_only
    assert size.additional_constraints == 'integer >= 4'
    assert kp.description.endswith('[V/V]')
    # A bad value is refused by the schema's rule, naming the parameter; an int for a double[].
    result = tuner.params.set_parameters_atomically({'population_size': 2})
    assert not result.successful and 'population_size: must be an integer >= 4' in result.reason
    assert tuner.params.set_parameters_atomically({'bounds.kp': [0, 30]}).successful
    assert tuner.params.get_parameters(['bounds.kp']) == {'bounds.kp': [0.0, 30.0]}


def test_a_live_run_cancelled_mid_generation(ros_env, tmp_path):
    rig = [NodeProcess(cmd, ros_env) for _, cmd in rig_commands('/sv0', lockstep=True)]
    t = None
    try:
        t = _tuner(ros_env, tmp_path, mode='hil', rigs=['/sv0'], wait_timeout=60.0,
                   max_generations=50)
        answer = t.call('start')
        # Once, in a full suite run, the answer to this first and only call said run 1 was in
        # flight: the middleware handed the tuner the one request twice, so run 1 had started.
        assert answer.success or answer.message.startswith('a tuning is in flight (run 1)'), \
            (answer, t.proc.output())
        t.probe.wait(lambda: t.latest().get('stage') == 'ga', 'the first generation', 180.0,
                     alive=t.proc)
        assert t.call('cancel').success
        end = t.wait_idle_after(1)
        assert end['exit_code'] == '0', end
        doc = json.loads((tmp_path / 'first' / 'results.json').read_text())
        # The first generation is the result; the second's evaluations done are in the bag.
        assert doc['stop_reason'] == 'cancelled' and doc['evaluations'] == 4
        assert doc['cost_source'] == 'hil'
        assert 4 <= len(bag.read_evaluations(tmp_path / 'first' / 'bag')) < 8
        # The run's clients of the rig are gone with it (a long-lived tuner does not pile
        # them up): no one publishes the rig's setpoint any more.
        t.probe.wait(lambda: t.probe.node.count_publishers('/sv0/setpoint') == 0,
                     'the run\'s setpoint publisher destroyed', alive=t.proc)
    finally:
        if t is not None:
            t.close()
        for p in reversed(rig):
            p.stop(signal.SIGTERM)
            p.close()
