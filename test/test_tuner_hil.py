# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ga_tuner end to end: real nodes, real DDS, this session's isolated domain, small budgets.

One lockstep rig (``/t0``) serves most tests; the fault test kills and restarts the simulator
of a rig of its own (``/t1``); the ``dcmotor hil`` tests are in test_tuner_dcmotor_hil.py.
Waits are on conditions with timeouts, never on bare sleeps.
"""

import json
import os
import signal
import sys
import threading
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from pngs import assert_png, RESPONSE, WIDE

from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.controller import controller_step, N_CTRL_STATES, pack
from dcmotor_ros.core.objective import Objective, PENALTY
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import bag
from dcmotor_ros.hil import pool as pool_module
from dcmotor_ros.hil.errors import NotAController, NotASimulator, RigFault, RigMissing
from dcmotor_ros.hil.supervisor import rig_commands
from dcmotor_ros.hil.runner import RigRunner
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.qos import PROGRESS_QOS
from dcmotor_ros.testing.nodes import (held_while_unused, IdleRig, NodeProcess, Probe,
                                       START_TIMEOUT, wait_until)
from dcmotor_ros.testing.session import TunerSession

pytestmark = pytest.mark.ros

PAPER = (9.917, 7.689, 3.804, 2.019)
SMALL = {'mode': 'hil', 'population_size': 4, 'max_generations': 2, 'horizon': 0.3,
         'seed': 3, 'wait_timeout': 60.0}


def start_rig(ns, env, held=False):
    """
    Start the two processes of a lockstep rig; return them (simulator first).

    ``held``: a module's rig, whose time :class:`IdleRig` holds between the tests that use it
    (as long as it likes: no pause lease).
    """
    (_, sim), (_, ctrl) = rig_commands(ns, lockstep=True)
    return [NodeProcess(sim + (['-p', 'pause_lease:=0'] if held else []), env),
            NodeProcess(ctrl, env)]


def stop_all(procs):
    for p in reversed(procs):
        if p.proc.poll() is None:
            p.proc.send_signal(signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.stop(signal.SIGTERM)
        finally:
            p.close()


@pytest.fixture(scope='module')
def rig0(ros_env):
    procs = start_rig('/t0', ros_env, held=True)
    try:
        with IdleRig(procs, '/t0/motor_sim') as rig:
            yield rig
    finally:
        stop_all(procs)


@pytest.fixture(autouse=True)
def _rig0_held_while_unused(request):
    """Hold /t0's time between the tests that use it (an idle lockstep loop takes a core)."""
    yield from held_while_unused(request, 'rig0')


class Live(TunerSession):
    """This test's own rclpy session (a spun node, a recorder node) and the runners it made."""

    def __init__(self) -> None:
        super().__init__('tuner_test')
        self.runners = []

    def runner(self, rig, controller='/pid_controller', horizon=0.3, wait_timeout=60.0,
               simulator='/motor_sim'):
        r = RigRunner(self.node, self.rec, rig, simulator, controller,
                      Scenario(horizon=horizon), Objective.parse('itae'),
                      wait_timeout=wait_timeout, log=lambda text: None)
        self.runners.append(r)
        return r

    def close_runners(self) -> None:
        """Close the runners made so far (each holds its recorder's subscriptions)."""
        while self.runners:
            self.runners.pop().close()

    def close(self) -> None:
        self.close_runners()
        super().close()


@pytest.fixture(scope='module')
def live():
    lv = Live()
    try:
        yield lv
    finally:
        lv.close()


@pytest.fixture(autouse=True)
def _runners_closed_after_each_test(request):
    """Close a test's runners when it ends: a later test's process is not fed their samples."""
    yield
    if 'live' in request.fixturenames:
        request.getfixturevalue('live').close_runners()


def evaluate(runner, gains, generation=0, individual=0, scenario=None):
    """One evaluation, retried like the pool does (a loaded machine may lose a sample)."""
    for attempt in range(1, 4):
        try:
            return runner.evaluate(gains, generation, individual, attempt, scenario=scenario)
        except RigFault:
            if attempt == 3:
                raise


def model(gains, horizon):
    return simulate(PlantParams(), ControllerParams(), np.array([gains]),
                    Scenario(horizon=horizon))


# ---------------------------------------------------------------------------------------------
# One evaluation through the parameter services.

def test_live_step_equals_the_batch_model(rig0, live):
    runner = live.runner('/t0')
    runner.wait_ready()
    # kp = kd = 0: the first answer to the step is 0 V, the window must still start there.
    for gains in (PAPER, (3.0, 1.0, 0.5, 10.0), (0.0, 5.0, 0.0, 3.0)):
        ev, rec = evaluate(runner, gains)
        assert ev.valid, ev.reason
        ref = model(gains, 0.3)
        assert ev.samples == ref.t.size == len(rec)
        np.testing.assert_allclose(rec.velocity, ref.velocity[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(rec.voltage, ref.voltage[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(rec.velocity_true, ref.velocity_true[0], rtol=0, atol=1e-9)
        assert ev.cost == pytest.approx(Objective.parse('itae').score_response(ref)[0],
                                        rel=1e-12)
        assert np.all(np.diff(rec.stamps) == 1_000_000)
    # The step over, the gains under test brake the motor (setpoint 0) instead of holding the
    # step's speed until the next rest: the simulator's shaft comes to rest by itself.
    ev, _ = evaluate(runner, PAPER)
    assert ev.valid, ev.reason
    deadline = time.monotonic() + 30.0
    while abs(float(runner.status()['values']['velocity'])) > 0.5:
        assert time.monotonic() < deadline, f'not braked after the step: {runner.status()}'
        time.sleep(0.05)
    # The hold of the current loop is released after every evaluation.
    held = ('current_kp', 'current_ki', 'back_emf_gain')
    assert runner._get(runner.params, held) == {n: getattr(ControllerParams(), n) for n in held}


def status_after(runner, since, timeout=10.0):
    """Return the first simulator status published at or after ``since`` (monotonic s)."""
    deadline = time.monotonic() + timeout
    while True:
        status = runner.status()
        values = status.get('values', {})
        if float(values.get('steady_time', '-1')) >= since:
            return status
        assert time.monotonic() < deadline, f'no simulator status after {since} in {timeout} s'
        time.sleep(0.05)


def test_the_pool_holds_a_lockstep_rig_during_model_work(live, ros_env, monkeypatch):
    # A lease of 0.5 s: only the pool's renewals (every 0.1 s here) keep the rig paused for
    # the 1.5 s of "model work"; released, it runs on and evaluates as the model says.
    (_, sim), (_, ctrl) = rig_commands('/t3', lockstep=True)
    procs = [NodeProcess(sim + ['-p', 'pause_lease:=0.5'], ros_env), NodeProcess(ctrl, ros_env)]
    monkeypatch.setattr(pool_module, 'PAUSE_RENEW', 0.1)
    try:
        runner = live.runner('/t3')
        runner.wait_ready()
        ev, _ = evaluate(runner, PAPER)  # the loop runs (a fresh one waits for its tick 0)
        assert ev.valid, ev.reason
        pool = pool_module.RigPool([runner], max_retries=2, stop=threading.Event(),
                                   log=lambda text: None)
        with pool.paused():
            start = time.monotonic()
            first = status_after(runner, start + 0.2)
            last = status_after(runner, start + 1.5)
        running = status_after(runner, time.monotonic() + 0.2)
        # Diagnostics values are text: 'True' / 'False', the tick a decimal integer.
        assert first['values']['paused'] == last['values']['paused'] == 'True', (first, last)
        assert last['message'] == f'lockstep: paused at tick {first["values"]["tick"]}'
        assert last['values']['tick'] == first['values']['tick'], (first, last)
        assert running['values']['paused'] == 'False', running
        assert int(running['values']['tick']) > int(last['values']['tick']), running
        ev, rec = evaluate(runner, PAPER)
        assert ev.valid, ev.reason
        np.testing.assert_allclose(rec.velocity, model(PAPER, 0.3).velocity[0], rtol=0,
                                   atol=1e-9)
    finally:
        stop_all(procs)


#: A noisy rig with two ticks of command delay, and a stiff gain set of an opened box: at
#: setpoint 0 it turns the 0.05 rad/s of tacho noise into tens to hundreds of amperes.
NOISY = {'velocity_noise_std': 0.05, 'command_delay': 2, 'noise_seed': 7}
STIFF = (80.0, 2000.0, 0.5, 10.0)


def test_stiff_gains_on_a_noisy_rig_step_from_an_exact_rest(live, ros_env):
    (_, sim), (_, ctrl) = rig_commands('/t2', lockstep=True)
    sim += [a for k, v in NOISY.items() for a in ('-p', f'{k}:={v}')]
    procs = [NodeProcess(sim, ros_env), NodeProcess(ctrl, ros_env)]
    # The rest holds the time for the reset, which restarts the seeded noise: the step's first
    # tick is the reset's, so every step meets the model's noise, sample for sample.
    ref = simulate(PlantParams(**NOISY), ControllerParams(), np.array([STIFF]),
                   Scenario(horizon=0.3))
    try:
        runner = live.runner('/t2')
        runner.wait_ready()
        for individual in range(3):
            # Not retried: a rest that the gains under test disturb would raise RigFault here.
            ev, rec = runner.evaluate(STIFF, 0, individual)
            assert ev.valid, (ev.status, ev.reason)
            # The step starts from the held rest: the plant at rest, 0 V in the delay line...
            assert rec.velocity_true[0] == 0.0 and rec.position[0] == 0.0
            # ... and the controller's state zero: its first command is the law's answer from
            # the zero state (with the parameters the step ran with) to that tick's measurement.
            used = ControllerParams(**runner.read_config()[1])
            assert used.gains == STIFF
            u0 = controller_step(np.zeros((1, N_CTRL_STATES)), pack(used), [rec.setpoint[0]],
                                 [rec.velocity[0]], [rec.current[0]])
            assert rec.voltage[0] == float(u0[0])
            assert rec.velocity[0] != 0.0  # the noise is on: the rest is held, not measured
            assert len(rec) == ref.t.size
            for live_values, model_values in ((rec.velocity, ref.velocity[0]),
                                              (rec.current, ref.current[0]),
                                              (rec.voltage, ref.voltage[0]),
                                              (rec.velocity_true, ref.velocity_true[0])):
                np.testing.assert_allclose(live_values, model_values, rtol=0, atol=1e-9)
            assert ev.cost == pytest.approx(
                Objective.parse('itae').score_response(ref)[0], rel=1e-12)
    finally:
        stop_all(procs)


def test_the_bag_records_what_the_graph_says(rig0, live, tmp_path):
    runner = live.runner('/t0')
    runner.wait_ready()
    ev, rec = evaluate(runner, PAPER)
    assert ev.valid, ev.reason
    # Lockstep: the joint states are stamped with the simulated time (the rig's /clock).
    assert rec.stamps[0] % 1_000_000 == 0 and rec.stamps[-1] < 3600 * 10**9
    with bag.BagWriter(tmp_path / 'b', distro='jazzy') as writer:
        writer.write_recording(rec, runner.offered_qos())
        writer.write_evaluation(ev)
    with open(tmp_path / 'b' / 'metadata.yaml', encoding='utf-8') as fh:
        info = yaml.safe_load(fh)['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: t['topic_metadata']
              for t in info['topics_with_message_count']}
    for name in bag.RIG_TOPICS:
        meta = topics[f'/t0/{name}']
        pubs = live.node.get_publishers_info_by_topic(f'/t0/{name}')
        assert pubs, name
        # The hash rosbag2 records is the one the publishers announce.
        assert meta['type_description_hash'] == str(pubs[0].topic_type_hash), name
        assert [(q['reliability'], q['durability']) for q in meta['offered_qos_profiles']] == [
            (p.qos_profile.reliability.name.lower(), p.qos_profile.durability.name.lower())
            for p in pubs], name
    latched = {n: topics[f'/t0/{n}']['offered_qos_profiles'][0]['durability']
               for n in bag.RIG_TOPICS}
    assert latched == {'setpoint': 'transient_local', 'motor/velocity': 'transient_local',
                       'motor/current': 'transient_local',
                       'motor/joint_states': 'transient_local',
                       'motor/voltage_command': 'volatile'}
    assert topics['/ga_tuner/evaluation']['offered_qos_profiles'] == []


def test_a_rejected_gain_set_is_recorded_with_its_reason(rig0, live):
    runner = live.runner('/t0')
    runner.wait_ready()
    before = runner._get(runner.params, ['kp', 'ki', 'kd', 'wd'])
    ev, rec = evaluate(runner, (-1.0, 1.0, 1.0, 2.0), 4, 7)
    assert rec is None and ev.status == 'rejected' and ev.cost == PENALTY
    assert 'kp' in ev.reason and (ev.generation, ev.individual) == (4, 7)
    assert runner._get(runner.params, ['kp', 'ki', 'kd', 'wd']) == before


def test_the_tuner_refuses_a_node_that_is_not_a_controller(rig0, live):
    runner = live.runner('/t0', controller='/motor_sim')
    with pytest.raises(NotAController, match=r'/t0/motor_sim does not declare kp, ki, kd, wd'):
        runner.wait_ready()


def test_the_tuner_refuses_a_simulator_that_is_not_a_motor_sim(rig0, live):
    runner = live.runner('/t0', simulator='/pid_controller')
    with pytest.raises(NotASimulator, match=r'/t0/pid_controller does not publish '
                       r'/t0/motor/velocity: it is not a motor_sim'):
        runner.wait_ready()


def test_missing_nodes_are_named(live):
    runner = live.runner('/absent', wait_timeout=1.0)
    with pytest.raises(RigMissing, match='gave up after 1 s waiting for /absent/motor_sim, '
                       '/absent/pid_controller'):
        runner.wait_ready()


def test_a_second_simulator_of_the_rigs_name_is_named_and_not_driven(live, ros_env):
    # Two rigs of one namespace in one domain: a recording would interleave both simulators.
    (_, sim), (_, ctrl) = rig_commands('/dup', lockstep=True)
    procs = [NodeProcess(sim, ros_env), NodeProcess(sim, ros_env), NodeProcess(ctrl, ros_env)]
    try:
        def names():
            return [ns + '/' + n for n, ns in live.node.get_node_names_and_namespaces()]

        wait_until(lambda: names().count('/dup/motor_sim') == 2
                   and '/dup/pid_controller' in names(), START_TIMEOUT, 'the nodes of /dup')
        runner = live.runner('/dup', wait_timeout=4.0)
        with pytest.raises(RigMissing, match=r'gave up after 4 s waiting for one /dup/motor_sim '
                           r'\(2 in the graph: another rig of namespace /dup in ROS_DOMAIN_ID '
                           + os.environ['ROS_DOMAIN_ID']):
            runner.wait_ready()
        # The simulators say it themselves.
        deadline = time.monotonic() + 30.0
        warn = '2 nodes named /dup/motor_sim in the graph'
        while warn not in runner.status().get('message', ''):
            assert time.monotonic() < deadline, f'no WARN of the namesake: {runner.status()}'
            time.sleep(0.05)
        status = runner.status()
        assert status['level'] == diagnostics.WARN and \
            status['values']['same_name_nodes'] == '2', status
    finally:
        stop_all(procs)


# ---------------------------------------------------------------------------------------------
# The node.

def tuner(tmp_path, env, name, **params):
    values = {**SMALL, **params}
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump({'ga_tuner': {'ros__parameters': values}}))
    cmd = [sys.executable, '-m', 'dcmotor_ros.ga_tuner_node', '--ros-args', '--params-file',
           str(path)]
    return NodeProcess(cmd, env)


@pytest.fixture(scope='module')
def reference_run(rig0, ros_env, tmp_path_factory):
    """One uninterrupted HIL run on /t0; its progress messages and results."""
    rig0.use()  # set up before the test's own fixtures let the rig's time run
    tmp = tmp_path_factory.mktemp('reference')
    out = tmp / 'out'
    with Probe('progress_probe') as probe:
        progress = probe.record(DiagnosticStatus, '/ga_tuner/progress', PROGRESS_QOS,
                                field=lambda m: {v.key: v.value for v in m.values})
        proc = tuner(tmp, ros_env, 'ref', rigs=['/t0'], output_dir=str(out))
        try:
            assert proc.wait_exit(timeout=150) == 0, proc.output()
            probe.wait(lambda: any(p['stage'] == 'done' for p in progress), 'the done message')
            log = proc.output()
        finally:
            proc.close()
    return {'out': out, 'progress': list(progress), 'log': log,
            'doc': json.loads((out / 'results.json').read_text())}


def test_hil_run_outputs_bag_and_progress(reference_run):
    out, doc = reference_run['out'], reference_run['doc']
    for name in ('results.json', 'pid_controller.yaml', 'report.md', 'checkpoint.json'):
        assert (out / name).is_file(), name
    assert_png(out / 'response.png', RESPONSE)
    assert_png(out / 'convergence.png', WIDE)
    assert doc['mode'] == 'hil' and doc['cost_source'] == 'hil'
    assert doc['evaluation_counts']['valid'] == doc['evaluations'] == 8
    # A log line and a progress message per generation.
    gens = [p for p in reference_run['progress'] if p['stage'] == 'ga']
    assert [int(p['generation']) for p in gens] == [0, 1]
    assert {'evaluations', 'best_cost', 'best_gains', 'eta_s', 'kp', 'wd'} <= set(gens[0])
    assert reference_run['log'].count('generation ') >= 2
    # The bag: every evaluation's messages and records.
    path = doc['bags'][0]
    topics = bag.bag_topics(path)
    assert topics['/ga_tuner/evaluation'] == ('diagnostic_msgs/msg/DiagnosticStatus', 8)
    n = Scenario(horizon=0.3).samples(1e-3)
    for name, kind in bag.RIG_TOPICS.items():
        count = 8 if name == 'setpoint' else 8 * n
        assert topics[f'/t0/{name}'] == (kind, count), name
    evs = bag.read_evaluations(path)
    assert all(e.valid and e.rig == '/t0' for e in evs)
    best = min(evs, key=lambda e: e.cost)
    rec = bag.read_recording(path, best)
    assert Objective.parse('itae').score_response(rec.response())[0] == best.cost == doc['cost']
    assert list(best.gains) == [doc['gains'][k] for k in ('kp', 'ki', 'kd', 'wd')]
    # rosbag2's records: the distro, the profiles offered on the rig's topics.
    with open(f'{path}/metadata.yaml', encoding='utf-8') as fh:
        info = yaml.safe_load(fh)['rosbag2_bagfile_information']
    assert info['ros_distro'] == (os.environ.get('ROS_DISTRO') or 'jazzy')
    offered = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
               for t in info['topics_with_message_count']}
    assert offered['/t0/motor/velocity'][0]['durability'] == 'transient_local'
    assert offered['/t0/motor/voltage_command'][0]['durability'] == 'volatile'
    assert offered['/t0/setpoint'] and offered['/ga_tuner/evaluation'] == []
    # The live cost of the best gains is the model's (lockstep).
    assert doc['hil_cost'] == pytest.approx(doc['model_cost'], rel=1e-12)


def test_sigterm_closes_the_bag_and_resume_continues(reference_run, rig0, ros_env, tmp_path):
    out = tmp_path / 'out'
    with Probe('progress_probe2') as probe:
        progress = probe.record(DiagnosticStatus, '/ga_tuner/progress', PROGRESS_QOS,
                                field=lambda m: {v.key: v.value for v in m.values})
        proc = tuner(tmp_path, ros_env, 'first', rigs=['/t0'], output_dir=str(out))
        try:
            probe.wait(lambda: any(p['stage'] == 'ga' for p in progress), 'generation 0',
                       timeout=120, alive=proc)
            proc.proc.send_signal(signal.SIGTERM)
            assert proc.wait_exit(timeout=60) == 130, proc.output()
            assert 'continue with resume:=' in proc.output()
        finally:
            proc.close()
    evs = bag.read_evaluations(out / 'bag')  # closed and valid
    assert len(evs) >= 4 and all(e.valid for e in evs)
    assert (out / 'checkpoint.json').is_file() and not (out / 'results.json').exists()
    proc = tuner(tmp_path, ros_env, 'resume', rigs=['/t0'], output_dir=str(out),
                 resume=str(out / 'checkpoint.json'))
    try:
        assert proc.wait_exit(timeout=150) == 0, proc.output()
    finally:
        proc.close()
    doc = json.loads((out / 'results.json').read_text())
    ref = reference_run['doc']
    assert doc['gains'] == ref['gains'] and doc['cost'] == ref['cost']
    assert doc['history'][-1]['evaluations'] == ref['history'][-1]['evaluations']
    assert doc['bags'] == [str(out / 'bag'), str(out / 'bag_2')]


def test_a_killed_and_restarted_simulator_is_retried(ros_env, tmp_path):
    procs = start_rig('/t1', ros_env)
    out = tmp_path / 'out'
    proc = None
    try:
        with Probe('progress_probe3') as probe:
            progress = probe.record(DiagnosticStatus, '/ga_tuner/progress', PROGRESS_QOS,
                                    field=lambda m: {v.key: v.value for v in m.values})
            proc = tuner(tmp_path, ros_env, 'fault', rigs=['/t1'], output_dir=str(out))
            probe.wait(lambda: any(p['stage'] == 'ga' for p in progress), 'generation 0',
                       timeout=120, alive=proc)
        procs[0].proc.kill()
        procs[0].proc.wait()
        proc.wait_output(r'retrying \(1/3\)', timeout=60)
        procs[0] = NodeProcess(rig_commands('/t1', lockstep=True)[0][1], ros_env)
        assert proc.wait_exit(timeout=150) == 0, proc.output()
    finally:
        if proc is not None:
            proc.close()
        stop_all(procs)
    doc = json.loads((out / 'results.json').read_text())
    counts = doc['evaluation_counts']
    assert counts['failed'] == 0 and counts['rejected'] == 0 and counts['retries'] >= 1
    evs = bag.read_evaluations(doc['bags'][0])
    assert len(evs) == doc['evaluations'] and all(e.valid for e in evs)
    assert any(e.attempts > 1 for e in evs)


def test_tuner_without_rigs_waits_naming_them_then_gives_up(ros_env, tmp_path):
    proc = tuner(tmp_path, ros_env, 'nobody', rigs=['/nobody'], wait_timeout=2.0,
                 output_dir=str(tmp_path / 'o'))
    try:
        assert proc.wait_exit(timeout=60) == 1
        text = proc.output()
        assert 'waiting for /nobody/motor_sim, /nobody/pid_controller' in text
        assert 'gave up after 2 s' in text
    finally:
        proc.close()


def test_sigint_while_waiting_ends_the_tuner(ros_env, tmp_path):
    proc = tuner(tmp_path, ros_env, 'waiting', rigs=['/nobody'], wait_timeout=60.0,
                 output_dir=str(tmp_path / 'o'))
    try:
        proc.wait_output('waiting for /nobody/motor_sim')
        proc.proc.send_signal(signal.SIGINT)
        assert proc.wait_exit(timeout=20) == 130
        assert 'Traceback' not in proc.output()
    finally:
        proc.close()
