# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ga_tuner's ``calibrated`` mode: its settings, and a run end to end.

The run is on a rig that is not the model (real nodes, real DDS, lockstep).

The rig's simulator is heavier and has viscous friction; its parameter services are remapped to
a name nobody asks, so a tuner that read the simulator's parameters would wait on services that
never answer and give up.  The same rig under ``hybrid`` mode (which reads them) shows it.
"""

import dataclasses
import json
import signal
import sys

import numpy as np
import pytest
import yaml

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core import ga
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.objective import CONSTRAINT_OFFSET, Objective
from dcmotor_ros.core.problem import TuningProblem
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.hil import bag
from dcmotor_ros.hil import settings as st
from dcmotor_ros.core.identify import StepTest
from dcmotor_ros.hil.calibration import (EXPERIMENT_GENERATION, MODEL_NOISE_SEED,
                                         NOISE_REALIZATIONS, VERIFY_GENERATION, Candidate,
                                         adc_resolution, expected_polish, experiments,
                                         sensor_noise, tuning_model, verified_costs)
from dcmotor_ros.hil.records import Evaluation
from dcmotor_ros.hil.records import STATUSES
from dcmotor_ros.hil.supervisor import rig_commands
from dcmotor_ros.testing.nodes import held_while_unused, IdleRig, NodeProcess

PAPER_GAINS = (9.917, 7.689, 3.804, 2.019)
#: The rig: 1.5 x the paper's inertia, viscous and Coulomb friction (the paper's drive has none).
RIG = {'inertia': 1.94 * 1.5, 'viscous_friction': 0.3, 'coulomb_friction': 10.0}
HORIZON = 0.5
GA = {'model_population_size': 20, 'model_generations': 30, 'seed': 0}
#: Where the run's quality is not what is checked: a small model GA, no widening.
SMALL_GA = {'model_population_size': 8, 'model_generations': 6, 'widen_bounds': False, 'seed': 0}
#: Every parameter service of a node (rclpy's ParameterService).
PARAM_SERVICES = ('describe_parameters', 'get_parameter_types', 'get_parameters',
                  'list_parameters', 'set_parameters', 'set_parameters_atomically')


@pytest.mark.parametrize('values, match', [
    ({'mode': 'calibrated', 'calibration_tolerance': 0.0},
     'calibration_tolerance: must be a finite number > 0 and < 1'),
    ({'calibration_rounds': -1}, 'calibration_rounds: must be an integer >= 0'),
    ({'calibration_steps': [1.0, 0.0]}, 'calibration_steps: must be non-zero fractions'),
    ({'calibration_steps': [2.0]}, 'calibration_steps: must be non-zero fractions'),
    ({'calibration_steps': ['a']}, 'calibration_steps: must be a non-empty list of finite'),
])
def test_bad_calibration_settings_name_the_parameter(values, match):
    with pytest.raises(ConfigError, match=match):
        st.from_mapping(values)


def test_experiments_step_both_ways_and_small():
    s = st.TunerSettings(mode='calibrated')
    scenarios = experiments(s.calibration_steps, s.setpoint, s.horizon)
    assert [sc.setpoint / s.setpoint for sc in scenarios] == [1.0, -1.0, 0.25, -0.25, 0.02, -0.01]
    assert {sc.horizon for sc in scenarios} == {s.horizon}


def _recordings(noise=(0.0, 0.0), lsb=None, seed=0):
    """Closed-loop step tests of the paper's drive, with added white noise and an ADC."""
    plant, ctrl = cfg.PlantParams(), cfg.ControllerParams()
    rng = np.random.default_rng(seed)
    out = []
    for sc in experiments((1.0, -0.25, 0.05), 36.652, 0.5):
        t = StepTest.simulated(plant, ctrl, PAPER_GAINS, sc)
        w = t.velocity + rng.normal(0.0, noise[0], t.velocity.size)
        i = t.current + rng.normal(0.0, noise[1], t.current.size)
        if lsb is not None:
            w = np.round(w * plant.tacho_gain / lsb) * lsb / plant.tacho_gain
            i = np.round(i * plant.current_sensor_gain / lsb) * lsb / plant.current_sensor_gain
        out.append(StepTest(w, i, t.voltage, t.gains, ctrl, sc))
    return plant, out


def test_sensor_noise_is_estimated_from_the_residuals():
    plant, tests = _recordings(noise=(0.2, 2.0))
    est = sensor_noise(plant, tests)
    assert est['velocity'] == pytest.approx(0.2, rel=0.05)
    assert est['current'] == pytest.approx(2.0, rel=0.05)
    # A model error (the wrong inertia: a smooth residual) barely moves the estimate.
    wrong = cfg.replace(plant, inertia=1.2 * plant.inertia)
    assert sensor_noise(wrong, tests)['velocity'] == pytest.approx(0.2, rel=0.1)
    assert sensor_noise(plant, _recordings()[1]) == {'velocity': 0.0, 'current': 0.0}


@pytest.mark.parametrize('bits', [10, 12])
def test_the_adc_is_found_from_the_recorded_values(bits):
    plant, tests = _recordings(noise=(0.2, 2.0), lsb=10.0 / 2 ** bits)
    assert adc_resolution(plant, tests) == (bits, 5.0)
    assert adc_resolution(plant, _recordings(noise=(0.2, 2.0))[1]) is None


@pytest.mark.parametrize('sigma', [0.1, 0.2, 0.4])
def test_sensor_noise_before_an_adc_is_estimated(sigma):
    # A 10-bit ADC over +-5 V: one code is 0.358 rad/s, 1.8 times the laggy rig's noise.
    plant, tests = _recordings(noise=(sigma, 2.0), lsb=10.0 / 2 ** 10)
    adc = adc_resolution(plant, tests)
    assert adc == (10, 5.0)
    assert sensor_noise(plant, tests, adc)['velocity'] == pytest.approx(sigma, rel=0.1)
    assert sensor_noise(plant, tests, adc)['current'] == pytest.approx(2.0, rel=0.1)


def test_the_model_s_noise_is_its_own_not_the_rig_s():
    # A noisy rig at motor_sim's default seed 0, recorded from a reset as a lockstep rig is.
    rig = cfg.PlantParams(velocity_noise_std=0.2, current_noise_std=2.0)
    ctrl = cfg.ControllerParams()
    tests = [StepTest.simulated(rig, ctrl, PAPER_GAINS, sc)
             for sc in experiments((1.0, -0.25, 0.05), 36.652, 0.5)]
    quiet = cfg.replace(rig, velocity_noise_std=0.0, current_noise_std=0.0)
    model, noise, adc = tuning_model(quiet, tests)
    assert adc is None and noise['velocity'] == pytest.approx(0.2, rel=0.1)
    assert model.noise_seed == MODEL_NOISE_SEED != rig.noise_seed
    # The model's step meets noise of its own: with the rig's seed it would replay the rig's
    # very samples and its cost would equal every live one, noise and all.
    again = StepTest.simulated(model, ctrl, PAPER_GAINS, tests[0].scenario)
    residual = again.velocity - tests[0].velocity
    assert np.std(residual) == pytest.approx(0.2 * np.sqrt(2.0), rel=0.2)
    replay = StepTest.simulated(cfg.replace(model, noise_seed=0), ctrl, PAPER_GAINS,
                                tests[0].scenario)
    assert np.std(replay.velocity - tests[0].velocity) < 0.01
    # A noiseless rig's model stays noiseless.
    clean = [StepTest.simulated(quiet, ctrl, PAPER_GAINS, t.scenario) for t in tests]
    assert tuning_model(quiet, clean)[0] == quiet


def test_a_noisy_model_s_verified_cost_is_the_mean_of_its_realizations():
    noisy = cfg.PlantParams(velocity_noise_std=0.2, current_noise_std=2.0,
                            noise_seed=MODEL_NOISE_SEED)
    objective = dataclasses.replace(Objective.parse('itae'), noise_std=0.2)
    scenario = Scenario(horizon=HORIZON)
    X = np.array([PAPER_GAINS, [60.0, 50.0, 0.6, 400.0]])
    mean, spread = verified_costs(TuningProblem(objective, noisy, scenario), X)
    # Independently: each realization its own problem of one plant, then the sample statistics.
    each = np.array([TuningProblem(objective, cfg.replace(noisy, noise_seed=MODEL_NOISE_SEED - j),
                                   scenario).evaluate(X) for j in range(NOISE_REALIZATIONS)])
    assert mean == pytest.approx(each.mean(axis=0), rel=1e-12)
    assert spread == pytest.approx(each.std(axis=0, ddof=1) / each.mean(axis=0), rel=1e-9)
    assert np.all(spread > 0.0)
    # Gains stable on one realization, penalized on others (the oscillation check): the mean
    # says so, and a penalty is no spread of the noise: no allowance.
    wild = np.array([[500.0, 2000.0, 50.0, 1000.0]])
    one = TuningProblem(objective, noisy, scenario).evaluate(wild)
    mean, spread = verified_costs(TuningProblem(objective, noisy, scenario), wild)
    assert one[0] < 10.0 < CONSTRAINT_OFFSET < mean[0] and spread[0] == 0.0
    # A noiseless model: its one cost, no spread.
    quiet = TuningProblem(objective, cfg.PlantParams(), scenario)
    mean, spread = verified_costs(quiet, X)
    assert np.array_equal(mean, quiet.evaluate(X)) and not spread.any()


def test_the_polish_minimizes_the_mean_over_the_model_s_realizations():
    noisy = cfg.PlantParams(velocity_noise_std=0.2, current_noise_std=2.0,
                            noise_seed=MODEL_NOISE_SEED)
    objective = dataclasses.replace(Objective.parse('itae'), noise_std=0.2)
    scenario = Scenario(horizon=HORIZON)
    problem = TuningProblem(objective, noisy, scenario)
    x, before, after = expected_polish(problem, np.array(PAPER_GAINS))
    assert after < before and np.all((x >= problem.lower) & (x <= problem.upper))
    # What it minimized, computed independently: one problem per realization.
    seeds = [MODEL_NOISE_SEED - j for j in range(NOISE_REALIZATIONS)]

    def mean(gains):
        return np.mean([TuningProblem(objective, cfg.replace(noisy, noise_seed=seed),
                                      scenario).evaluate(gains[None])[0] for seed in seeds])
    assert before == pytest.approx(mean(np.array(PAPER_GAINS)), rel=1e-12)
    assert after == pytest.approx(mean(x), rel=1e-12)
    assert expected_polish(TuningProblem(objective, cfg.PlantParams(), scenario),
                           np.array(PAPER_GAINS)) is None


def test_a_gap_within_the_noise_spread_is_agreement():
    def candidate(live, spread):
        ev = Evaluation(-2, 0, PAPER_GAINS, live, status='valid')
        return Candidate(np.array(PAPER_GAINS), 1.0, ev, None, 0, 'identified', spread)
    assert candidate(1.03, 0.01).within(0.02)  # 3 % <= 2 % + 2 x 1 %
    assert not candidate(1.03, 0.0).within(0.02)
    assert not candidate(1.05, 0.01).within(0.02)
    assert candidate(0.97, 0.01).within(0.02)  # both ways


def start_rig(ns, env, hide_parameters, held=False):
    """
    Start a lockstep rig with RIG's plant, the simulator's parameter services hidden.

    ``held``: the module's rig, held between the tests that use it (no pause lease).
    """
    (_, sim), (_, ctrl) = rig_commands(ns, lockstep=True)
    sim = sim + [a for k, v in RIG.items() for a in ('-p', f'{k}:={v}')]
    if held:
        sim += ['-p', 'pause_lease:=0']
    if hide_parameters:
        sim += [a for name in PARAM_SERVICES
                for a in ('-r', f'{ns}/motor_sim/{name}:={ns}/hidden/{name}')]
    return [NodeProcess(sim, env), NodeProcess(ctrl, env)]


def stop_all(procs):
    for p in reversed(procs):
        try:
            p.stop(signal.SIGTERM)
        finally:
            p.close()


def tuner(tmp_path, env, name, **params):
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump({'ga_tuner': {'ros__parameters': params}}))
    return NodeProcess([sys.executable, '-m', 'dcmotor_ros.ga_tuner_node', '--ros-args',
                        '--params-file', str(path)], env)


@pytest.fixture(scope='module')
def hidden_rig(ros_env):
    procs = start_rig('/c0', ros_env, hide_parameters=True, held=True)
    try:
        with IdleRig(procs, '/c0/motor_sim') as rig:
            yield rig
    finally:
        stop_all(procs)


@pytest.fixture(autouse=True)
def _hidden_rig_held_while_unused(request):
    """Hold /c0's time between the tests that use it (an idle lockstep loop takes a core)."""
    yield from held_while_unused(request, 'hidden_rig')


def true_problem():
    return TuningProblem(Objective.parse('itae'), cfg.replace(cfg.PlantParams(), **RIG),
                         Scenario(horizon=HORIZON), cfg.ControllerParams(),
                         st.TunerSettings().bounds_dict)


@pytest.mark.ros
@pytest.mark.slow
def test_calibrated_mode_finds_the_rigs_optimum_without_its_parameters(hidden_rig, ros_env,
                                                                       tmp_path):
    out = tmp_path / 'out'
    proc = tuner(tmp_path, ros_env, 'calibrated', mode='calibrated', rigs=['/c0'],
                 horizon=HORIZON, output_dir=str(out), wait_timeout=60.0, **GA)
    try:
        assert proc.wait_exit(timeout=300) == 0, proc.output()
    finally:
        proc.close()
    doc = json.loads((out / 'results.json').read_text())
    assert doc['mode'] == 'calibrated' and doc['cost_source'] == 'hil'
    # The model work (fits, GA runs) held the lockstep rig paused, and released it each time.
    sim_log = hidden_rig[0].output()
    pauses = hidden_rig[0].count(r'lockstep: ~/pause after tick')
    assert pauses >= 2 and hidden_rig[0].count(r'lockstep: running from tick') == pauses, sim_log
    assert 'ran out without a renewal' not in sim_log, sim_log
    # The rig was learnt, not read: the identified inertia is the rig's, not the nominal 1.94.
    assert doc['identified']['inertia'] == pytest.approx(RIG['inertia'], rel=0.01)
    assert doc['nominal_parameters']['inertia'] == cfg.PlantParams().inertia
    assert all(f['velocity'] > 90.0 for f in doc['fit_percent'])
    # Within the live budget, every live run accounted for (experiments first, in the bag).
    live = doc['live_evaluations']
    assert live['total'] <= 40 and live['experiments'] == 6 and live['retries'] == 0
    assert live['verifications'] == sum(len(r['candidates']) for r in doc['calibration_rounds'])
    counts = doc['evaluation_counts']
    assert counts['valid'] == live['evaluations'] and counts['failed'] == 0
    # evaluation_counts counts the same live runs by status, experiments and verifications.
    assert {s: counts[s] for s in STATUSES} == \
        {s: sum(r['status'] == s for r in live['runs']) for s in STATUSES}
    assert counts['retries'] == live['retries']
    evs = bag.read_evaluations(doc['bags'][0])
    n = live['experiments']
    assert [e.generation for e in evs[:n]] == [EXPERIMENT_GENERATION] * n
    assert {e.generation for e in evs[n:]} == {VERIFY_GENERATION}
    assert len(evs) == live['evaluations']
    # The picked gains' true cost (the rig's own noiseless model) is within 2 % of the rig's
    # optimum (a long GA on the rig's own model).
    problem = true_problem()
    best = ga.minimize(problem, ga.make_config('default', population=40, max_generations=60),
                       np.random.default_rng(1))
    gains = np.array([doc['gains'][n] for n in ('kp', 'ki', 'kd', 'wd')])
    true_cost = float(problem.evaluate(gains[None])[0])
    assert true_cost <= 1.02 * best.cost, (true_cost, best.cost)
    report = (out / 'report.md').read_text()
    assert '## Calibration' in report and '| `inertia` | 1.94 |' in report


@pytest.mark.ros
def test_hybrid_mode_reads_the_simulator_and_fails_on_the_hidden_rig(hidden_rig, ros_env,
                                                                     tmp_path):
    # The control of the test above: a mode that asks the simulator's parameter services
    # finds none on this rig and gives up, naming them.
    proc = tuner(tmp_path, ros_env, 'hybrid', mode='hybrid', rigs=['/c0'], horizon=HORIZON,
                 output_dir=str(tmp_path / 'out'), wait_timeout=8.0, model_population_size=4,
                 model_generations=1)
    try:
        assert proc.wait_exit(timeout=120) == 1, proc.output()
        assert '/c0/motor_sim parameter services' in proc.output() or \
            'list_parameters: no answer' in proc.output()
    finally:
        proc.close()


@pytest.mark.ros
@pytest.mark.slow
def test_a_calibrated_run_on_a_noisy_lockstep_rig_is_reproduced_to_the_bit(ros_env, tmp_path):
    # Each step's first tick is the reset's, and the reset restarts the seeded noise: the same
    # command twice gives the same recordings, so the same identification, gains and costs.
    (_, sim), (_, ctrl) = rig_commands('/c1', lockstep=True)
    noisy = {**RIG, 'velocity_noise_std': 0.05, 'current_noise_std': 0.5, 'noise_seed': 11}
    procs = [NodeProcess(sim + [a for k, v in noisy.items() for a in ('-p', f'{k}:={v}')],
                         ros_env), NodeProcess(ctrl, ros_env)]
    docs = []
    try:
        for run in range(2):
            out = tmp_path / f'out{run}'
            proc = tuner(tmp_path, ros_env, f'run{run}', mode='calibrated', rigs=['/c1'],
                         horizon=HORIZON, output_dir=str(out), wait_timeout=60.0,
                         calibration_rounds=0, **SMALL_GA)
            try:
                assert proc.wait_exit(timeout=300) == 0, proc.output()
            finally:
                proc.close()
            docs.append(json.loads((out / 'results.json').read_text()))
    finally:
        stop_all(procs)
    first, second = docs
    assert first['identified']['inertia'] == pytest.approx(RIG['inertia'], rel=0.05)
    for key in ('identified', 'identified_noise_std', 'gains', 'cost', 'model_cost'):
        assert first[key] == second[key], (key, first[key], second[key])
    costs = [[r['cost'] for r in doc['live_evaluations']['runs']] for doc in docs]
    assert costs[0] == costs[1] and len(costs[0]) >= 7
