# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The default profile far outside the paper's box, against an independent reference optimum.

A light rotor (inertia 0.05 kg m^2, the paper's drive otherwise) on a 0.3 s step with the gain
box opened 50 to 20 times (kp 0..500, ki 0..2000, kd 0..50, wd 0.1..1000): the optimum is inside
the box in kp, ki and kd, away from every corner.  The reference is scipy's
``differential_evolution`` followed by L-BFGS-B on the same :class:`TuningProblem`.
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


@pytest.fixture(scope='module')
def reference(problem):
    bounds = list(zip(problem.lower, problem.upper))
    de = differential_evolution(lambda x: problem.evaluate(np.asarray(x).T), bounds,
                                vectorized=True, updating='deferred', popsize=15, maxiter=200,
                                tol=0.0, polish=False, seed=1)
    polished = minimize(lambda x: float(problem.evaluate(x[None, :])[0]), de.x,
                        method='L-BFGS-B', bounds=bounds)
    return min(float(de.fun), float(polished.fun))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason='known, open: with the current-limit law the default '
                   'profile ends in the basin kp = ki = 0, kd ~ 50, wd ~ 0.3 (ITAE 0.021, the '
                   'reference 0.0133); a restart or island scheme is the next step')
@pytest.mark.parametrize('seed', range(3))
def test_default_profile_reaches_the_reference_optimum(problem, reference, seed):
    res = ga.minimize(problem, ga.make_config('default'), np.random.default_rng(seed))
    assert res.evaluations <= 50 * 150
    assert res.cost <= 1.01 * reference
    # Far from the paper's box: the optimum found is not one of its corners.
    assert 10.0 < res.x[0] < 500.0 and 100.0 < res.x[1] < 2000.0
