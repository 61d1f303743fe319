# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""The ga_tuner's settings and its tuning job in model mode (no ROS needed)."""

import dataclasses
import json
import os
import pathlib
import threading

import numpy as np
import pytest
from pngs import assert_png, BODE, RESPONSE, WIDE

from dcmotor_ros.core.errors import CheckpointError, ConfigError
from dcmotor_ros.core.objective import Objective
from dcmotor_ros.hil import bag
from dcmotor_ros.hil import settings as st
from dcmotor_ros.hil.errors import Cancelled, Interrupted
from dcmotor_ros.core.ga import top_k
from dcmotor_ros.hil.tuning import TuningJob

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_config_file_is_generated_from_the_parameter_table():
    text = (REPO / 'config' / 'ga_tuner.yaml').read_text()
    assert text == st.params_yaml()
    from dcmotor_ros.core.config import read_params_file
    for namespace in ('/', '/lab/tuner'):  # the section applies to the tuner in any namespace
        values = read_params_file(REPO / 'config' / 'ga_tuner.yaml', 'ga_tuner',
                                  namespace=namespace)
        assert st.from_mapping(values) == st.TunerSettings()


@pytest.mark.parametrize('values, match', [
    ({'mode': 'live'}, "mode: must be one of 'model', 'hil', 'hybrid'"),
    ({'fitness': 'itea'}, "fitness: unknown metric 'itea'"),
    ({'bounds.wd': [0.0, 5.0]}, r'bounds.wd: must be \[low, high\] with 0 < low'),
    ({'bounds.kp': [3.0, 1.0]}, 'bounds.kp'),
    ({'population_size': 2}, 'population_size: must be an integer >= 4'),
    ({'setpoint': 0.0}, 'setpoint: must be non-zero'),
    ({'rigs': ['rig0']}, 'rigs: must be absolute namespaces'),
    ({'rigs': ['/a', '/a']}, 'rigs: must be distinct'),
    ({'storage': 'rosbag1'}, "storage: must be one of 'mcap', 'sqlite3'"),
    ({'horizon': -1.0}, 'horizon: must be a finite number > 0'),
    ({'measurement_noise_std': -0.1}, 'measurement_noise_std: must be a finite number >= 0'),
    ({'measurement_noise_std': float('nan')}, 'measurement_noise_std: must be a finite'),
    ({'colour': 'red'}, 'colour: unknown ga_tuner parameter'),
])
def test_bad_settings_name_the_parameter(values, match):
    with pytest.raises(ConfigError, match=match):
        st.from_mapping(values)


def test_the_objective_of_the_settings_knows_the_measurement_noise(tmp_path):
    s = _settings(tmp_path, fitness='itae+10*overshoot', measurement_noise_std=0.2)
    assert s.objective() == Objective.parse('itae+10*overshoot', noise_std=0.2)
    assert TuningJob(s).objective == s.objective()
    assert st.TunerSettings().objective() == Objective.parse('itae')  # no band by default


def test_rig_names():
    assert st.rig_node('/', '/pid_controller') == '/pid_controller'
    assert st.rig_node('/rig1', 'pid_controller') == '/rig1/pid_controller'
    assert st.rig_topic('/rig1', 'motor/velocity') == '/rig1/motor/velocity'
    assert st.rig_topic('/', 'setpoint') == '/setpoint'


def _settings(tmp_path, **kw):
    base = {'mode': 'model', 'model_population_size': 8, 'model_generations': 4,
            'horizon': 0.5, 'output_dir': str(tmp_path / 'out')}
    base.update(kw)
    return st.from_mapping(base)


def test_model_mode_outputs(tmp_path):
    entries = []
    doc = TuningJob(_settings(tmp_path), progress=entries.append).run()
    out = tmp_path / 'out'
    for name in ('results.json', 'pid_controller.yaml', 'report.md', 'checkpoint.json'):
        assert (out / name).is_file(), name
    assert_png(out / 'response.png', RESPONSE)
    assert_png(out / 'convergence.png', WIDE)
    assert json.loads((out / 'results.json').read_text())['cost'] == doc['cost']
    assert [e['generation'] for e in entries] == [h['generation'] for h in doc['history']]
    assert entries[-1]['evaluations'] == doc['evaluations'] == 32
    assert {'best_gains', 'eta_s', 'expected_evaluations'} <= set(entries[0])
    # The bag of a model run holds one evaluation record per model evaluation.
    evs = bag.read_evaluations(out / 'bag')
    assert len(evs) == doc['evaluations'] and {e.source for e in evs} == {'model'}
    assert min(e.cost for e in evs) == doc['cost']
    report = (out / 'report.md').read_text()
    assert 'Mode **model**' in report and '![response](response.png)' in report
    assert doc['bag_skipped'] == [] and 'cannot be read' not in report
    yaml_text = (out / 'pid_controller.yaml').read_text()
    assert f'kp: {doc["gains"]["kp"]!r}' in yaml_text


def test_model_mode_reports_the_margins_and_holds_the_phase_margin(tmp_path):
    from dcmotor_ros.core.config import ControllerParams, PlantParams, replace
    from dcmotor_ros.core.margins import margins
    doc = TuningJob(_settings(tmp_path, min_phase_margin=60.0)).run()
    out = tmp_path / 'out'
    saved = json.loads((out / 'results.json').read_text())
    want = margins(PlantParams(), replace(ControllerParams(), **doc['gains']))
    assert saved['margins_model'] == 'model' and saved['settings']['min_phase_margin'] == 60.0
    assert saved['margins']['phase_margin_deg'] == pytest.approx(want.phase_margin_deg,
                                                                 rel=1e-12)
    assert want.phase_margin_deg >= 60.0 and saved['cost'] < 1e6
    assert_png(out / 'margins.png', BODE)
    report = (out / 'report.md').read_text()
    assert '## Stability margins' in report and '![margins](margins.png)' in report
    assert 'penalized a phase margin below 60 deg' in report


def test_a_damaged_piece_of_the_bag_is_named_in_the_report(tmp_path):
    piece = tmp_path / 'out' / 'bag' / 'bag_0.mcap'

    def damage(entry):  # the first generation's piece, once it is closed
        if entry['generation'] == 0:
            os.truncate(piece, piece.stat().st_size // 2)

    lines = []
    doc = TuningJob(_settings(tmp_path), progress=damage, log=lines.append).run()
    (skipped,) = doc['bag_skipped']
    assert skipped.startswith(f'{piece}: cannot be read (')
    assert f'warning: {skipped}' in lines
    assert json.loads((tmp_path / 'out' / 'results.json').read_text())['bag_skipped'] == [
        skipped]
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert f'\n- {skipped}\n' in report
    # The topic table counts the readable pieces: 3 generations of 8.
    assert '| `/ga_tuner/evaluation` | diagnostic_msgs/msg/DiagnosticStatus | 24 |' in report


def test_a_constraint_the_live_mode_cannot_apply_is_refused(tmp_path):
    with pytest.raises(ConfigError, match='min_phase_margin: 30 deg constrains the GA on a model'):
        TuningJob(_settings(tmp_path, mode='hil', min_phase_margin=30.0), live=object())


def test_interrupted_model_run_resumes_to_the_same_result(tmp_path):
    full = TuningJob(_settings(tmp_path / 'a')).run()
    stop = threading.Event()

    def after_two(entry):
        if entry['generation'] >= 1:
            stop.set()

    s = _settings(tmp_path / 'b')
    with pytest.raises(Interrupted):
        TuningJob(s, progress=after_two, stop=stop).run()
    assert bag.read_evaluations(tmp_path / 'b' / 'out' / 'bag')  # closed and readable
    # The resume continues from the checkpoint alone: a damaged bag does not matter to it.
    (tmp_path / 'b' / 'out' / 'bag' / 'bag_0.mcap').unlink()
    resumed = TuningJob(dataclasses.replace(s, resume=s.checkpoint)).run()
    assert resumed['gains'] == full['gains'] and resumed['cost'] == full['cost']
    assert resumed['evaluations'] == full['evaluations']
    assert resumed['bags'] == [str(tmp_path / 'b' / 'out' / 'bag'),
                               str(tmp_path / 'b' / 'out' / 'bag_2')]


def test_cancelled_model_run_outputs_what_was_done(tmp_path):
    full = TuningJob(_settings(tmp_path / 'a')).run()
    cancel = threading.Event()
    entries = []

    def after_two(entry):
        entries.append(entry)
        if entry['generation'] >= 1:
            cancel.set()

    s = _settings(tmp_path / 'b')
    doc = TuningJob(s, progress=after_two, cancel=cancel).run()
    out = tmp_path / 'b' / 'out'
    assert doc['stop_reason'] == 'cancelled' and doc['evaluations'] == 16 < full['evaluations']
    assert doc['cost'] == entries[-1]['best'] >= full['cost']
    for name in ('results.json', 'pid_controller.yaml', 'report.md', 'checkpoint.json'):
        assert (out / name).is_file(), name
    assert len(bag.read_evaluations(out / 'bag')) == 16
    # The checkpoint is the last complete generation's: resuming finishes the full run.
    resumed = TuningJob(dataclasses.replace(s, resume=s.checkpoint)).run()
    assert resumed['gains'] == full['gains'] and resumed['cost'] == full['cost']


def test_a_run_cancelled_before_its_first_generation_has_no_result(tmp_path):
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(Cancelled, match='before the first generation'):
        TuningJob(_settings(tmp_path), cancel=cancel).run()
    assert bag.read_evaluations(tmp_path / 'out' / 'bag') == []  # closed and readable
    assert not (tmp_path / 'out' / 'results.json').exists()


def test_resume_of_another_run_is_refused(tmp_path):
    (tmp_path / 'x.json').write_text('{"format": "something else"}')
    with pytest.raises(CheckpointError, match='not a dcmotor_ros GA checkpoint'):
        TuningJob(_settings(tmp_path, resume=str(tmp_path / 'x.json')))


def test_live_modes_need_rigs(tmp_path):
    with pytest.raises(ValueError, match="mode 'hil' needs live rigs"):
        TuningJob(_settings(tmp_path, mode='hil'))


def test_top_k_is_distinct_and_best_first():
    class R:
        x = np.array([1.0, 2.0, 3.0, 4.0])
        population = np.array([[1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0], [0.5, 2, 3, 4],
                               [0.7, 2, 3, 4]])
    got = top_k(R, 3)
    assert got.tolist() == [[1, 2, 3, 4], [0.5, 2, 3, 4], [0.7, 2, 3, 4]]


@pytest.mark.parametrize('mode', ['model', 'hil', 'hybrid', 'calibrated'])
def test_the_ga_budget_follows_the_cost_of_an_evaluation(tmp_path, mode):
    # Live runs in mode hil, a batch simulation of a model in the others: separate budgets.
    s = _settings(tmp_path, mode=mode, population_size=6, max_generations=3,
                  model_population_size=40, model_generations=90)
    job = TuningJob(s, live=None if mode == 'model' else object())
    expected = (6, 3) if mode == 'hil' else (40, 90)
    assert (job.config.population, job.config.max_generations) == expected


def test_the_model_budget_defaults_to_that_of_dcmotor_tune():
    from dcmotor_ros.commands.tune import DEFAULTS
    s = st.TunerSettings()
    assert (s.model_population_size, s.model_generations) == (DEFAULTS['population'],
                                                              DEFAULTS['generations'])
    # The live budget: 50 live runs of the horizon, the defaults of dcmotor hil and the node.
    assert (s.population_size, s.max_generations) == (10, 5)
