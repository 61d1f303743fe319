# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The live runner on rigs that are not the model: supervisor, rest by control, trips, no peeking.

Real nodes, real DDS, lockstep, this session's isolated domain.  One rig (``/s0``) of today's
motor_sim serves the supervisor, the parameter-service and the forced rest-by-control tests;
the tests of a rig without ``~/reset`` and of a tripping rig need motor_sim's
``reset_service`` and ``overcurrent_trip`` parameters (the realistic rigs) and are skipped, with
the reason, on a motor_sim that lacks them.
"""

import json
import pathlib
import sys
import time

import numpy as np
import pytest
import yaml
from test_tuner_hil import Live, PAPER, evaluate, model, start_rig, stop_all

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.objective import PENALTY, Objective
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import bag
from dcmotor_ros.hil.supervisor import rig_commands
from dcmotor_ros.hil.runner import RigRunner
from dcmotor_ros.hil.safety import Safety, abort_limits
from dcmotor_ros.hil.simstatus import SimulatorStatus
from dcmotor_ros.testing.nodes import held_while_unused, IdleRig, NodeProcess, START_TIMEOUT

pytestmark = pytest.mark.ros

#: Overshoots to 56.6 rad/s on the paper's drive (the model), far beyond 45 rad/s.
DIVERGING = (2.0, 100.0, 0.0, 1.0)
ABORT_VELOCITY = 45.0
ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM_FIELDS = set(cfg.field_specs(cfg.SimNodeParams)) | set(cfg.field_specs(cfg.PlantParams))


def needs(name):
    """Skip unless motor_sim declares ``name`` (the realistic rigs of docs/rigs.md)."""
    return pytest.mark.skipif(name not in SIM_FIELDS, reason=f'motor_sim has no {name} '
                              'parameter (the realistic rigs of docs/rigs.md)')


@pytest.fixture(scope='module')
def rig(ros_env):
    procs = start_rig('/s0', ros_env, held=True)
    try:
        with IdleRig(procs, '/s0/motor_sim') as rig:
            yield rig
    finally:
        stop_all(procs)


@pytest.fixture(autouse=True)
def _rig_held_while_unused(request):
    """Hold /s0's time between the tests that use it (an idle lockstep loop takes a core)."""
    yield from held_while_unused(request, 'rig')


@pytest.fixture(scope='module')
def live():
    lv = Live()
    try:
        yield lv
    finally:
        lv.close()


@pytest.fixture(autouse=True)
def restored(request):
    """Give the controllers their own gains, limit and envelope back after a test's runners."""
    live = request.getfixturevalue('live') if 'live' in request.fixturenames else None
    before = len(live.runners) if live else 0
    yield
    for r in reversed(live.runners[before:] if live else ()):
        r.restore()
        r.close()  # its recorder's subscriptions would take every later test's messages too
    if live:
        del live.runners[before:]


def runner(live, rig, **kw):
    """Return a runner of ``live``'s node with the RigRunner options ``kw``."""
    r = RigRunner(live.node, live.rec, rig, '/motor_sim', '/pid_controller',
                  Scenario(horizon=0.3), Objective.parse('itae'), wait_timeout=60.0,
                  log=lambda text: None, **kw)
    live.runners.append(r)
    return r


def test_derived_abort_limits():
    assert abort_limits(0.0, 0.0, 523.0, 36.652) == (1569.0, 109.956)
    assert abort_limits(-1.0, 0.0, 100.0, -2.0) == (300.0, 12.0)
    assert abort_limits(50.0, 45.0, 523.0, 36.652) == (50.0, 45.0)


def test_the_supervisor_aborts_a_diverging_step_within_5_ticks(rig, live):
    r = runner(live, '/s0', safety=Safety(abort_velocity=ABORT_VELOCITY))
    r.wait_ready()
    ev, rec = evaluate(r, DIVERGING)
    ref = model(DIVERGING, 0.3)
    breach = int(np.argmax(np.abs(ref.velocity[0]) > ABORT_VELOCITY))
    assert ev.status == 'aborted', ev.reason
    assert 'motor/velocity' in ev.reason and f'at tick {breach}' in ev.reason
    assert ev.breach_tick == breach
    # The graded penalty: 1 + the share of the horizon left + the relative excess (<= 1).
    excess = min(abs(ref.velocity[0, breach]) / ABORT_VELOCITY - 1.0, 1.0)
    samples = Scenario(horizon=0.3).samples(1e-3)
    assert ev.cost == pytest.approx(PENALTY * (1.0 + (1.0 - breach / samples) + excess),
                                    rel=1e-9)
    assert ev.end_tick == len(rec) - 1 and 0 <= ev.end_tick - ev.breach_tick <= 5
    # The controller's envelope, armed with the same limits in the gains' atomic call, braked
    # from the breach tick: the rig ran the safe state's command from the next tick on.
    assert ev.safe_tick == ev.breach_tick + 1, ev
    assert r.rig_envelope == {'trip_current': 0.0, 'trip_velocity': 0.0}
    # The recording is the live step up to the breach: the model's, sample for sample.
    np.testing.assert_allclose(rec.velocity, ref.velocity[0, :len(rec)], rtol=0, atol=1e-9)
    assert abs(rec.velocity[-1]) > ABORT_VELOCITY >= np.abs(rec.velocity[:-1]).max()
    # The safe gains (the controller's at first sight) are on the controller.
    assert r.safe_gains != DIVERGING
    assert r._get(r.params, ['kp', 'ki', 'kd', 'wd']) == dict(zip(('kp', 'ki', 'kd', 'wd'),
                                                                  r.safe_gains))
    # The next evaluation starts from rest: it is the model's step exactly.
    ev2, rec2 = evaluate(r, PAPER)
    assert ev2.valid and ev2.initial_velocity == 0.0, ev2.reason
    np.testing.assert_allclose(rec2.velocity, model(PAPER, 0.3).velocity[0], rtol=0, atol=1e-9)


#: Within 45 rad/s over the 0.3 s horizon (39 rad/s at most), beyond it from tick 376 (the model).
LATE = (2.5, 10.0, 0.05, 1.5)


def batched(recorder, order, pause=0.5):
    """Make ``recorder``'s thread take every ``pause`` s, the topics ``order`` first."""
    take = recorder._take_all
    with recorder._lock:
        recorder._subs = {**{name: recorder._subs[name] for name in order}, **recorder._subs}

    def late():
        time.sleep(pause)
        return take()

    recorder._take_all = late


@pytest.mark.parametrize('gains, order', [
    (DIVERGING, ('motor/voltage_command',)),
    (LATE, ('motor/velocity', 'motor/current'))], ids=['commands-first', 'measurements-first'])
def test_the_verdict_does_not_depend_on_the_order_the_samples_are_taken(rig, live, gains, order):
    # The recorder takes one topic after another.  Taken in batches of hundreds of ticks, the
    # commands that end the horizon may be counted before the measurements they answer are
    # checked (a breach missed), or the measurements after the horizon checked before the
    # commands that end it are counted (a breach after the step).  The verdict is the model's.
    r = runner(live, '/s0', safety=Safety(abort_velocity=ABORT_VELOCITY))
    r.wait_ready()
    batched(r.recorder, order)
    ev, rec = evaluate(r, gains)
    ref = model(gains, 0.3)
    over = np.abs(ref.velocity[0]) > ABORT_VELOCITY
    if over.any():
        breach = int(np.argmax(over))
        assert ev.status == 'aborted' and 'motor/velocity' in ev.reason, ev.reason
        assert ev.breach_tick == breach and ev.safe_tick == breach + 1, ev
        np.testing.assert_allclose(rec.velocity, ref.velocity[0, :breach + 1], rtol=0,
                                   atol=1e-9)
    else:
        assert np.abs(model(gains, 0.6).velocity[0]).max() > ABORT_VELOCITY  # it can fail
        assert ev.valid, ev.reason
        np.testing.assert_allclose(rec.velocity, ref.velocity[0], rtol=0, atol=1e-9)


def test_the_gains_call_arms_the_envelope_and_the_end_gives_the_rigs_own_back(rig, live):
    r = runner(live, '/s0', safety=Safety(abort_velocity=ABORT_VELOCITY))
    r.wait_ready()
    ev, _ = evaluate(r, PAPER)
    assert ev.valid, ev.reason
    names = ['trip_current', 'trip_velocity', 'kp']
    assert r._get(r.params, names) == {'trip_current': 3 * 523.0,
                                       'trip_velocity': ABORT_VELOCITY, 'kp': PAPER[0]}
    assert r.restore() == ''
    assert r._get(r.params, names[:2]) == {'trip_current': 0.0, 'trip_velocity': 0.0}


def test_a_tighter_envelope_of_the_rig_aborts_the_step_where_it_latched(rig, live):
    own = runner(live, '/s0')
    own.wait_ready()
    assert own.params.set_parameters_atomically({'trip_velocity': 30.0}).successful
    r = runner(live, '/s0', safety=Safety(abort_velocity=ABORT_VELOCITY))
    r.wait_ready()
    assert r.rig_envelope['trip_velocity'] == 30.0
    ev, rec = evaluate(r, DIVERGING)
    # The rig's own 30 rad/s stays (tighter than the 45 rad/s abort limit): the controller
    # latches where the model with that envelope does, and brakes before the supervisor's
    # limit is reached.  The braked step is no valid response: aborted at the latch.
    params = cfg.replace(cfg.ControllerParams(), trip_velocity=30.0, trip_current=3 * 523.0)
    ref = simulate(cfg.PlantParams(), params, np.array([DIVERGING]), Scenario(horizon=0.3))
    k = int(ref.trip_tick[0])
    assert 0 < k and np.abs(ref.velocity[0]).max() < ABORT_VELOCITY
    assert ev.status == 'aborted' and "envelope latched at tick" in ev.reason, ev.reason
    assert ev.breach_tick == k and ev.safe_tick == k + 1 and ev.end_tick == k
    assert 'trip_velocity 30 rad/s' in ev.reason, ev.reason
    np.testing.assert_allclose(rec.velocity, ref.velocity[0, :k + 1], rtol=0, atol=1e-9)
    assert ev.cost > PENALTY
    assert r._get(r.params, ['trip_velocity']) == {'trip_velocity': 30.0}


def test_the_runner_never_calls_the_simulators_parameter_services(rig, live):
    created = []
    create = live.node.create_client

    def recording(srv_type, name, *args, **kw):
        created.append(name)
        return create(srv_type, name, *args, **kw)

    live.node.create_client = recording
    try:
        r = runner(live, '/s0')
        r.wait_ready()
        ev, _ = evaluate(r, PAPER)
    finally:
        live.node.create_client = create
    assert ev.valid, ev.reason
    sim = [n for n in created if n.startswith('/s0/motor_sim/')]
    assert sorted(set(sim)) == ['/s0/motor_sim/clear_fault', '/s0/motor_sim/pause',
                                '/s0/motor_sim/reset'], sim
    assert not r.sim.has_parameter_clients and r.plant == cfg.PlantParams()
    # read_plant (hybrid mode) is what creates them: the check above can fail.
    created.clear()
    live.node.create_client = recording
    try:
        runner(live, '/s0', read_plant=True)
    finally:
        live.node.create_client = create
    assert any(n.startswith('/s0/motor_sim/get_parameters') for n in created), created


def test_rest_by_control_on_a_rig_whose_reset_is_not_used(rig, live):
    r = runner(live, '/s0', rest='control')
    r.wait_ready()
    assert not r.has_reset
    for k in range(2):  # the first step leaves the motor at speed: the second comes to rest
        ev, rec = evaluate(r, PAPER)
        assert ev.valid, ev.reason
        assert abs(ev.initial_velocity) <= r.safety.rest_velocity_tolerance
        assert rec.velocity[-1] > 30.0
    # Within the tolerance, not exactly at rest: the simulator's reset was not used.
    assert ev.initial_velocity != 0.0
    # A step of another size and direction (an identification experiment), same runner.
    ev, rec = evaluate(r, PAPER, scenario=Scenario(setpoint=-10.0, horizon=0.2))
    assert ev.valid and len(rec) == 201 and rec.velocity[-1] < -9.0, ev.reason
    assert np.all(rec.setpoint == -10.0)


# ---------------------------------------------------------------------------------------------
# The realistic rigs (docs/rigs.md).

#: A controller without the current-limit law (docs/controller.md): its current PI overshoots
#: the current limit, so the rig's own overcurrent protection is what stops a step.
UNPROTECTED = {'back_emf_gain': 0.0, 'current_slew_rate': 0.0}


def start_sim(ns, env, controller=None, **params):
    """Start a lockstep rig whose simulator gets ``params``, its controller ``controller``."""
    (_, sim), (_, ctrl) = rig_commands(ns, lockstep=True)

    def overrides(values):
        return [a for k, v in (values or {}).items() for a in ('-p', f'{k}:={json.dumps(v)}')]

    return [NodeProcess(sim + overrides(params), env),
            NodeProcess(ctrl + overrides(controller), env)]


@needs('reset_service')
def test_rest_by_control_on_a_rig_without_reset(ros_env, live):
    procs = start_sim('/s1', ros_env, reset_service=False)
    r = runner(live, '/s1')
    try:
        r.wait_ready()
        assert not r.has_reset
        for _ in range(2):
            ev, rec = evaluate(r, PAPER)
            assert ev.valid, ev.reason
            assert abs(ev.initial_velocity) <= r.safety.rest_velocity_tolerance
    finally:
        # The rig ends with the test: nothing to give back to it afterwards (``restored``).
        live.runners.remove(r)
        r.close()
        stop_all(procs)


def run_tuner(tmp_path, env, rigs, expect: int | None, **params) -> tuple[str, dict]:
    """
    Run a ga_tuner node in mode hil on ``rigs`` with ``params``; return (output, results).

    ``expect``: its exit code (None: 0 when a live evaluation was valid, else 1).
    """
    out = tmp_path / 'out'
    path = tmp_path / 'ga_tuner.yaml'
    path.write_text(yaml.safe_dump({'ga_tuner': {'ros__parameters': {
        'mode': 'hil', 'horizon': 0.3, 'wait_timeout': 60.0, 'rigs': rigs,
        'output_dir': str(out), **params}}}))
    proc = NodeProcess([sys.executable, '-m', 'dcmotor_ros.ga_tuner_node', '--ros-args',
                        '--params-file', str(path)], env)
    try:
        code = proc.wait_exit(timeout=150)
        text = proc.output()
    finally:
        proc.close()
    doc = json.loads((out / 'results.json').read_text())
    if expect is None:
        expect = 0 if doc['evaluation_counts']['valid'] else 1
    assert code == expect, text
    return text, doc


@needs('overcurrent_trip')
def test_a_trip_is_cleared_and_counted(ros_env, tmp_path):
    procs = start_sim('/s2', ros_env, controller=UNPROTECTED, overcurrent_trip=300.0)
    try:
        text, doc = run_tuner(tmp_path, ros_env, ['/s2'], None, population_size=4,
                              max_generations=1, seed=3)
    finally:
        stop_all(procs)
    assert 'fault cleared' in text
    counts = doc['evaluation_counts']
    assert counts['tripped'] >= 1 and counts['failed'] == 0, counts


def test_the_tuner_counts_aborted_evaluations(rig, ros_env, tmp_path):
    # Bounds in which about half of the steps pass 45 rad/s (42 % of 400 random sets on the
    # model), and 8 individuals: both outcomes in one generation.
    _, doc = run_tuner(tmp_path, ros_env, ['/s0'], 0, population_size=8, max_generations=1,
                       seed=1, abort_velocity=ABORT_VELOCITY,
                       bounds={'kp': [1.0, 3.0], 'ki': [0.0, 30.0], 'kd': [0.0, 0.1],
                               'wd': [1.0, 2.0]})
    evs = bag.read_evaluations(doc['bags'][0])
    # Lockstep: an evaluation is aborted exactly when the model's step crosses the limit.
    crossing = {e.gains: bool(np.abs(model(e.gains, 0.3).velocity[0]).max() > ABORT_VELOCITY)
                for e in evs}
    assert [e.status for e in evs] == ['aborted' if crossing[e.gains] else 'valid' for e in evs], \
        [(e.gains, e.status, e.reason) for e in evs]
    counts = doc['evaluation_counts']
    assert counts['aborted'] == sum(crossing.values()) >= 1, counts
    assert counts['valid'] == len(evs) - counts['aborted'] >= 1, counts
    assert all(PENALTY < e.cost < 3 * PENALTY and e.end_tick - e.breach_tick <= 5 for e in evs
               if e.status == 'aborted')


def test_a_run_of_nothing_but_aborts_fails_and_offers_no_gains(rig, live, ros_env, tmp_path):
    # Every step aborts (the supervisor's limit far below any step's velocity): no gain set
    # passed the rig, so the run is a failure of the work, whatever the GA's best penalty;
    # apply_best has nothing to apply, and the rig gets its own gains back.
    text, doc = run_tuner(tmp_path, ros_env, ['/s0'], 1, population_size=4, max_generations=1,
                          seed=1, abort_velocity=1.0, apply_best=True)
    out = tmp_path / 'out'
    n = doc['evaluations']
    assert n >= 4 and f'no valid live evaluation: {n} aborted, 0 tripped' in text, text
    assert doc['status'] == 'failed' and doc['failure'].startswith('no valid live evaluation')
    assert doc['evaluation_counts']['valid'] == 0 and doc['evaluation_counts']['aborted'] == n
    assert not (out / 'pid_controller.yaml').exists()
    assert not (out / 'pid_controller.load.yaml').exists()
    assert '**The run failed**' in (out / 'report.md').read_text()
    assert doc['applied'] is None
    r = runner(live, '/s0')
    r.wait_ready()
    now = r._get(r.params, ['kp', 'ki', 'kd', 'wd', 'trip_velocity'])
    assert now == {**dict(zip(('kp', 'ki', 'kd', 'wd'), PAPER)), 'trip_velocity': 0.0}, now


def test_an_abort_current_below_the_controllers_limit_lowers_it(rig, live, ros_env, tmp_path):
    # abort_current 300 A below the controller's 523 A: the controller's own limit is 270 A
    # during the run, so no step, abort or rest draws more; afterwards the rig's controller
    # has its own limit and the safe gains back.
    text, doc = run_tuner(tmp_path, ros_env, ['/s0'], 0, population_size=4, max_generations=1,
                          seed=2, abort_current=300.0)
    out = tmp_path / 'out'
    assert "current_limit 523 A is lowered to 270 A for the run" in text, text
    evs = bag.read_evaluations(doc['bags'][0])
    # Valid: the supervisor saw no sample beyond 300 A in any step.
    assert evs and all(e.status == 'valid' for e in evs), [e.reason for e in evs]
    # The model the run compares with has the run's limit too: on this lockstep rig (the
    # paper's drive) it gives the live cost of the best gains.
    assert doc['model_cost'] == pytest.approx(doc['cost'], rel=1e-9), (doc['model_cost'],
                                                                       doc['cost'])
    tuned = yaml.safe_load((out / 'pid_controller.yaml').read_text())
    tuned = tuned['/**/pid_controller']['ros__parameters']
    # The slew rate of the current reference is scaled with the limit (the law's shape kept).
    assert tuned['current_limit'] == 270.0
    assert tuned['current_slew_rate'] == pytest.approx(20000.0 * 270.0 / 523.0, rel=1e-12)
    r = runner(live, '/s0')
    r.wait_ready()
    now = r._get(r.params, ['kp', 'ki', 'kd', 'wd', 'current_limit', 'current_slew_rate'])
    assert now == {**dict(zip(('kp', 'ki', 'kd', 'wd'), PAPER)), 'current_limit': 523.0,
                   'current_slew_rate': 20000.0}


def test_safety_settings_are_checked():
    from dcmotor_ros.core.errors import ConfigError
    from dcmotor_ros.hil import settings as st
    s = st.from_mapping({'safe_gains': '1, 2, 0.5, 3', 'abort_current': 50.0})
    sf = Safety.from_settings(s)
    assert sf.safe_gains == (1.0, 2.0, 0.5, 3.0) and sf.abort_current == 50.0
    assert Safety.from_settings(st.from_mapping({})).safe_gains is None
    with pytest.raises(ConfigError, match='safe_gains: four finite numbers'):
        st.from_mapping({'safe_gains': '1, 2, 3'})
    with pytest.raises(ConfigError, match='rest_velocity_tolerance: must be a finite number > 0'):
        st.from_mapping({'rest_velocity_tolerance': 0.0})


def steps_that_trip(plant, gains, horizon, ctrl=None):
    """Return, per gain set, whether its step trips ``plant`` within ``horizon`` (the model)."""
    g = np.array(gains)
    scenario = Scenario(horizon=horizon)
    ctrl = ctrl or cfg.ControllerParams()
    tripping = simulate(plant, ctrl, g, scenario)
    untripped = simulate(cfg.replace(plant, overcurrent_trip=0.0), ctrl, g, scenario)
    # A trip puts 0 V on the motor from the tick it latches: the shaft's motion departs there.
    return [bool(v) for v in (tripping.velocity_true != untripped.velocity_true).any(axis=1)]


@needs('overcurrent_trip')
def test_runs_tripped_and_trips_outside_runs_add_up_to_the_rigs_trips(ros_env, live, tmp_path):
    # The trip rig's protection (550 A for 5 ms) and a controller without its current-limit
    # law: the paper's gains stay below it, about half of this seed's population does not.
    trip = yaml.safe_load((ROOT / 'config' / 'rigs' / 'trip.yaml').read_text())[
        '/**/motor_sim']['ros__parameters']
    procs = start_sim('/s3', ros_env, controller=UNPROTECTED, **trip)
    counter = SimulatorStatus(live.rec, '/s3/motor_sim')
    out = tmp_path / 'out'
    params = tmp_path / 'trips.yaml'
    params.write_text(yaml.safe_dump({'ga_tuner': {'ros__parameters': {
        'mode': 'hil', 'population_size': 8, 'max_generations': 1, 'horizon': 0.2,
        'seed': 2, 'wait_timeout': 60.0, 'rigs': ['/s3'], 'output_dir': str(out)}}}))
    proc = None
    try:
        # The first status after start-up: discovery on a loaded machine may take a while.
        before = counter.trips(timeout=START_TIMEOUT)
        proc = NodeProcess([sys.executable, '-m', 'dcmotor_ros.ga_tuner_node', '--ros-args',
                            '--params-file', str(params)], ros_env)
        assert proc.wait_exit(timeout=120) == 0, proc.output()
        after = counter.trips(timeout=START_TIMEOUT)
    finally:
        counter.close()
        if proc is not None:
            proc.close()
        stop_all(procs)
    doc = json.loads((out / 'results.json').read_text())
    evs = bag.read_evaluations(doc['bags'][0])
    counts = doc['evaluation_counts']
    outside = doc['outside_trips']['/s3']
    assert None not in (before, after)
    assert counts['failed'] == 0 and len(evs) == 8, counts
    # Lockstep: a run is tripped exactly when its step trips the rig's model.
    plant = cfg.replace(cfg.PlantParams(), **trip)
    truth = steps_that_trip(plant, [e.gains for e in evs], 0.2,
                            cfg.replace(cfg.ControllerParams(), **UNPROTECTED))
    assert [e.status == 'tripped' for e in evs] == truth, [(e.status, e.reason) for e in evs]
    assert sum(truth) >= 2, truth  # the check above can fail
    assert counts['tripped'] + outside == counts['outside_trips'] + counts['tripped'] \
        == after - before, (counts, outside, before, after)


def test_applied_best_gains_keep_the_controllers_own_envelope(rig, live, ros_env, tmp_path):
    _, doc = run_tuner(tmp_path, ros_env, ['/s0'], 0, population_size=4, max_generations=1,
                       seed=4, apply_best=True, abort_velocity=ABORT_VELOCITY)
    assert doc['applied'] is True, doc.get('apply_problems')
    r = runner(live, '/s0')
    r.wait_ready()
    names = ['kp', 'ki', 'kd', 'wd', 'trip_current', 'trip_velocity']
    got = r._get(r.params, names)
    r.safe_gains = cfg.ControllerParams().gains  # what the rig gets back after the test
    # The tuned gains stay; the envelope armed for the steps (45 rad/s) does not.
    assert [got[n] for n in names[:4]] == [doc['gains'][n] for n in names[:4]]
    assert got['trip_current'] == 0.0 and got['trip_velocity'] == 0.0, got
