# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The default profile far outside the paper's box, against an independent reference optimum.

A light rotor (inertia 0.05 kg m^2, the paper's drive otherwise) on a 0.3 s step with the gain
box opened 50 to 20 times (kp 0..500, ki 0..2000, kd 0..50, wd 0.1..1000).  The landscape has
basins far apart: kp = ki = 0, kd ~ 50, wd ~ 0.3 (ITAE 0.021), kp ~ 18, ki ~ 1560, wd = 1000
(0.0133, where scipy's ``differential_evolution`` followed by L-BFGS-B ends) and the narrow
one of small gains, kp ~ 3.8, ki ~ 0, kd ~ 0.31, wd ~ 13.7 (0.00816, where L-BFGS-B from the
box's lower corner ends), within 1 % of every range in kp and kd.  Each seed must beat the
first reference and the median of ten seeds must be within 1 % of the better one.
"""

import numpy as np
import pytest
from scipy.optimize import differential_evolution, minimize

from dcmotor_ros.core import ga
from dcmotor_ros.core.config import PlantParams, replace
from dcmotor_ros.core.objective import Objective
from dcmotor_ros.core.problem import TuningProblem, parse_bounds
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Scenario

OPEN = ['kp=0:500,ki=0:2000,kd=0:50,wd=0.1:1000']


@pytest.fixture(scope='module')
def problem():
    return TuningProblem(Objective.parse('itae'), replace(PlantParams(), inertia=0.05),
                         Scenario(setpoint=DEFAULT_SETPOINT, horizon=0.3),
                         bounds=parse_bounds(OPEN))


def _cost(problem, x):
    return float(problem.evaluate(np.asarray(x)[None, :])[0])


@pytest.fixture(scope='module')
def de_reference(problem):
    bounds = list(zip(problem.lower, problem.upper))
    de = differential_evolution(lambda x: problem.evaluate(np.asarray(x).T), bounds,
                                vectorized=True, updating='deferred', popsize=15, maxiter=200,
                                tol=0.0, polish=False, seed=1)
    polished = minimize(lambda x: _cost(problem, x), de.x, method='L-BFGS-B', bounds=bounds)
    return min(float(de.fun), float(polished.fun))


@pytest.fixture(scope='module')
def corner_reference(problem):
    r = minimize(lambda x: _cost(problem, x), problem.lower, method='L-BFGS-B',
                 bounds=list(zip(problem.lower, problem.upper)))
    return float(r.fun), r.x


@pytest.fixture(scope='module')
def runs(problem):
    return [ga.minimize(problem, ga.make_config('default'), np.random.default_rng(seed))
            for seed in range(10)]


@pytest.mark.slow
@pytest.mark.parametrize('seed', range(10))
def test_every_seed_beats_differential_evolution(runs, de_reference, seed):
    res = runs[seed]
    assert res.evaluations <= 50 * 150
    assert res.cost <= 1.01 * de_reference
    # Not the derivative-only basin kp = ki = 0, kd ~ 50.
    assert res.x[0] > 1.0 and res.x[2] < 1.0


@pytest.mark.slow
def test_median_of_ten_seeds_reaches_the_best_reference(runs, corner_reference):
    best, x = corner_reference
    costs = [res.cost for res in runs]
    assert best < 0.0085  # the narrow basin of small gains, not one of the others
    assert np.median(costs) <= 1.01 * best
    median_run = runs[int(np.argsort(costs)[len(costs) // 2])]
    np.testing.assert_allclose(median_run.x[[0, 2, 3]], x[[0, 2, 3]], rtol=0.05)
