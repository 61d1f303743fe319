# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""The GA's phase-margin constraint: batch phase margins, the penalty, the setting's rules."""

import numpy as np
import pytest

from dcmotor_ros.core.config import ControllerParams, PlantParams, replace
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.margins import PhaseMargins, margins
from dcmotor_ros.core.objective import CONSTRAINT_OFFSET, PENALTY, Objective
from dcmotor_ros.core.problem import (TuningProblem, check_min_phase_margin,
                                      phase_margin_penalty)
from dcmotor_ros.hil import settings as st

PAPER = [[9.917, 7.689, 3.804, 2.019], [9.039, 3.734, 8.223, 3.086],
         [8.883, 1.642, 7.605, 3.117], [10.0, 0.0, 0.125, 15.17]]


@pytest.mark.parametrize('delay', [0, 1, 3])
def test_batch_phase_margins_equal_those_of_margins(delay):
    rng = np.random.default_rng(delay)
    X = np.vstack([PAPER, np.column_stack([rng.uniform(0, 10, 16), rng.uniform(0, 100, 16),
                                           rng.uniform(0, 10, 16), rng.uniform(1, 50, 16)])])
    plant, ctrl = PlantParams(command_delay=delay), ControllerParams()
    got = PhaseMargins(plant, ctrl)(X)
    want = [margins(plant, replace(ctrl, **dict(zip(('kp', 'ki', 'kd', 'wd'), x))))
            .phase_margin_deg for x in X]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_no_gain_crossover_is_an_infinite_margin():
    # A tiny proportional gain: |L| < 1 everywhere but at the shaft's integrator.
    pm = PhaseMargins(PlantParams(), ControllerParams())
    got = pm(np.array([[1e-9, 0.0, 0.0, 1.0]]))
    want = margins(PlantParams(), replace(ControllerParams(), kp=1e-9, ki=0.0, kd=0.0))
    assert got[0] == pytest.approx(want.phase_margin_deg) or (np.isinf(got[0]) and
                                                              np.isinf(want.phase_margin_deg))


def test_penalty_ranks_feasible_first_and_violations_by_size():
    cost = np.array([0.2, 0.2, 0.2, 2e6, PENALTY])
    pm = np.array([60.0, 40.0, 10.0, 40.0, 10.0])
    out = phase_margin_penalty(cost, pm, 45.0)
    assert out[0] == 0.2
    assert CONSTRAINT_OFFSET < out[1] < out[2] < PENALTY
    assert out[3] == pytest.approx(2e6 + CONSTRAINT_OFFSET * 5.0 / 45.0)
    assert out[4] == PENALTY


def test_problem_penalizes_only_below_the_limit():
    X = np.array(PAPER[:2])  # phase margins 54.25 and 40.78 deg
    free = TuningProblem(Objective.parse('itae'), PlantParams())
    held = TuningProblem(Objective.parse('itae'), PlantParams(), min_phase_margin=45.0)
    c0, c1 = free.evaluate(X), held.evaluate(X)
    assert c1[0] == c0[0] and CONSTRAINT_OFFSET < c1[1] < PENALTY
    np.testing.assert_allclose(held.phase_margins(X), [54.25, 40.78], atol=0.01)


@pytest.mark.parametrize('value', [-1.0, 180.0, 200.0, float('nan'), float('inf'), 'x', True])
def test_bad_min_phase_margin_names_the_setting(value):
    with pytest.raises(ValueError, match='min_phase_margin: must be a finite number >= 0 and '
                       '< 180 deg'):
        check_min_phase_margin(value)
    with pytest.raises(ValueError, match='min_phase_margin'):
        TuningProblem(Objective.parse('itae'), PlantParams(), min_phase_margin=value)


@pytest.mark.parametrize('value', [-1.0, 180.0, float('nan')])
def test_ga_tuner_refuses_bad_min_phase_margin(value):
    with pytest.raises(ConfigError, match='min_phase_margin: must be'):
        st.from_mapping({'min_phase_margin': value})


def test_live_mode_refuses_the_constraint_it_cannot_apply():
    with pytest.raises(ConfigError, match="min_phase_margin: 45 deg constrains the GA on a "
                       "model .* mode 'hil'"):
        st.check_run(st.from_mapping({'mode': 'hil', 'min_phase_margin': 45.0}))
    for mode in ('model', 'hybrid', 'calibrated'):
        st.check_run(st.from_mapping({'mode': mode, 'min_phase_margin': 45.0}))
    st.check_run(st.from_mapping({'mode': 'hil'}))
