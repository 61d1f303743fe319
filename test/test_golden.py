# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Golden results: the headline figures of the project, pinned so a refactor that moves them fails.

- ``dcmotor tune`` with every default (seed 0, the default profile, ITAE on the tacho-measured
  velocity, the paper's bounds kp 0..10, ki 0..100, kd 0..10, wd 1..50): cost 0.203170 at
  kp = 10, ki = 0, kd = 0.125, wd = 15.18, after 94 generations and 147 polish steps (6925
  evaluations) of the default profile's differential variation and its
  rotated compass polish from several starts, both in the geometric gene metric;
- ``dcmotor simulate`` with every default (the paper's ITAE gains 9.917, 7.689, 3.804, 2.019 on
  the paper's plant): ITAE 0.935680, overshoot 1.54362 %.

The values were produced by the commands themselves (``dcmotor tune --json F``, ``dcmotor
simulate --json F``).  The run is deterministic; the relative tolerance of 1e-6 only leaves room
for the last bits of floating point on another machine or numba version.  A change of any
default (seed, profile, bounds, horizon, objective, plant, the GA's operators or its polish)
moves them: such a change must update this file on purpose, with the new figures in the docs.
"""

import json

import pytest

from dcmotor_ros.cli import main
from dcmotor_ros.core.config import PAPER_GAINS
from dcmotor_ros.core.problem import PAPER_BOUNDS

RTOL = 1e-6

#: ``dcmotor tune`` with every default.
TUNE_COST = 0.20316953886150363
TUNE_GAINS = {'kp': 10.0, 'ki': 0.0, 'kd': 0.12510798347577343, 'wd': 15.177903006987846}
TUNE_RUN = {'generations': 94, 'polish_steps': 147, 'evaluations': 6925,
            'stop_reason': 'converged'}

#: ``dcmotor simulate`` with every default: metrics of the paper's ITAE gains.
SIMULATE_METRICS = {'itae': 0.9356799246120422, 'overshoot': 1.5436239411949937,
                    'rise_time': 0.10604413344322586, 'settling_time': 0.734,
                    'steady_state_error': -0.3821363341509141, 'iae': 4.360782653351301}


def _run(*argv):
    """Run ``dcmotor ARGV`` in this process; return its exit code (argparse exits included)."""
    try:
        return main(list(argv))
    except SystemExit as exc:
        return exc.code


@pytest.fixture(scope='module')
def tuned(tmp_path_factory):
    path = tmp_path_factory.mktemp('golden') / 'tune.json'
    assert _run('tune', '--quiet', '--json', str(path)) == 0
    return json.loads(path.read_text())


def test_tune_defaults_are_the_headline_run(tuned):
    # The defaults the headline is quoted for: if one changes, the figures below are another
    # run's and the docs must say so.
    assert (tuned['objective'], tuned['profile'], tuned['seed']) == ('itae', 'default', 0)
    settings = tuned['settings']
    assert (settings['population'], settings['generations'], settings['horizon'],
            settings['setpoint'], settings['bounds']) == (50, 150, 2.0, 36.652, [])
    assert PAPER_BOUNDS == {'kp': (0.0, 10.0), 'ki': (0.0, 100.0), 'kd': (0.0, 10.0),
                            'wd': (1.0, 50.0)}


def test_tune_headline_cost(tuned):
    assert tuned['cost'] == pytest.approx(TUNE_COST, rel=RTOL)
    assert f'{tuned["cost"]:.6f}' == '0.203170'
    # The cost is the ITAE of the gains reported, not another figure of the run.
    assert tuned['metrics']['itae'] == pytest.approx(tuned['cost'], rel=1e-12)


def test_tune_headline_gains(tuned):
    assert set(tuned['gains']) == set(TUNE_GAINS)
    for name, value in TUNE_GAINS.items():
        # ki = 0 exactly: a relative tolerance alone would demand bit equality there.
        assert tuned['gains'][name] == pytest.approx(value, rel=RTOL, abs=1e-12), name


def test_tune_headline_run_shape(tuned):
    assert {k: tuned[k] for k in TUNE_RUN} == TUNE_RUN
    assert len(tuned['history']) == TUNE_RUN['generations'] + TUNE_RUN['polish_steps'] + 1


def test_simulate_default_response(tmp_path):
    path = tmp_path / 'simulate.json'
    assert _run('simulate', '--json', str(path)) == 0
    doc = json.loads(path.read_text())
    assert tuple(doc['gains'][k] for k in ('kp', 'ki', 'kd', 'wd')) == PAPER_GAINS['itae']
    for name, value in SIMULATE_METRICS.items():
        assert doc['metrics'][name] == pytest.approx(value, rel=RTOL), name
