# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""Objectives: definitions against closed forms, composites, constraints, penalties, variants."""

import math
import types

import numpy as np
import pytest

from dcmotor_ros.core import ga
from dcmotor_ros.core.config import PAPER_GAINS, PlantParams
from dcmotor_ros.core.objective import (aborted_penalty, CONSTRAINT_OFFSET, Constraint,
                                        NOISE_BAND, Objective, OSCILLATION_BAND, PENALTY)
from dcmotor_ros.core.problem import (PAPER_BOUNDS, TuningProblem, bound_flags, gain_limits,
                                      make_variants, parse_bounds, parse_variation,
                                      widen_bounds)
from dcmotor_ros.core.simulate import Scenario, simulate

R, TAU, T_END, DT = 36.652, 0.1, 1.0, 1e-4


@pytest.fixture(scope='module')
def first_order():
    """Y = r (1 - exp(-t / tau)) on a fine grid: every error model has a closed form."""
    t = np.arange(0.0, T_END + DT / 2, DT)
    y = R * (1.0 - np.exp(-t / TAU))
    return t, y[None, :], np.full((1, t.size), R)


def closed_forms():
    q = math.exp(-T_END / TAU)
    q2 = math.exp(-2 * T_END / TAU)
    return {
        'iae': R * TAU * (1 - q),
        'itae': R * TAU ** 2 * (1 - q * (1 + T_END / TAU)),
        'ise': R ** 2 * TAU / 2 * (1 - q2),
        'squared_error': R ** 2 * TAU / 2 * (1 - q2),
        'itse': R ** 2 * (TAU / 2) ** 2 * (1 - q2 * (1 + 2 * T_END / TAU)),
        'peak_overshoot': 100.0 * q,
        'abs_error': R * q,
        'overshoot': 0.0,
        # The paper's literal sums have no dt (and weigh the first sample, e = r, fully).
        'itae_paper': R * TAU ** 2 * (1 - q * (1 + T_END / TAU)) / DT,
        'squared_error_paper': R ** 2 * TAU / 2 * (1 - q2) / DT + R ** 2 / 2,
        'peak_overshoot_paper': R * (1 - q),
    }


@pytest.mark.parametrize('name,expected', closed_forms().items())
def test_named_objectives_match_their_closed_forms(first_order, name, expected):
    cost = Objective.parse(name).score(*first_order)
    assert cost.shape == (1,)
    assert cost[0] == pytest.approx(expected, rel=1e-4, abs=1e-9)


@pytest.fixture(scope='module')
def paper_responses():
    gains = np.array([PAPER_GAINS[k] for k in ('itae', 'peak_overshoot', 'abs_error')])
    return simulate(PlantParams(), None, gains)


def test_composite_is_the_weighted_sum(paper_responses):
    r = paper_responses
    itae = Objective.parse('itae').score_response(r)
    over = Objective.parse('overshoot').score_response(r)
    effort = Objective.parse('effort').score_response(r)
    for spec in ('itae+10*overshoot', '10*overshoot + itae', 'overshoot*10+itae'):
        np.testing.assert_allclose(Objective.parse(spec).score_response(r), itae + 10 * over)
    np.testing.assert_allclose(Objective.parse('0.5*itae+2e-1*effort').score_response(r),
                               0.5 * itae + 0.2 * effort)
    assert str(Objective.parse('itae + 10*overshoot')) == 'itae+10*overshoot'


@pytest.mark.parametrize('spec,match', [
    ('', 'cannot read'), ('itae-overshoot', 'cannot read'), ('2*itae*3', 'cannot read'),
    ('bogus', 'unknown metric'), ('itae+0*overshoot', 'must be a finite number > 0'),
])
def test_bad_objectives_are_refused(spec, match):
    with pytest.raises(ValueError, match=match):
        Objective.parse(spec)


def test_constraints_rank_feasible_first_then_by_violation(paper_responses):
    r = paper_responses
    over = Objective.parse('overshoot').score_response(r)  # 1.45 %, 0 %, 0 %
    itae = Objective.parse('itae').score_response(r)
    cost = Objective.parse('itae', ['overshoot<=1']).score_response(r)
    assert cost[0] == pytest.approx(CONSTRAINT_OFFSET * (1 + (over[0] - 1) / 1))
    np.testing.assert_allclose(cost[1:], itae[1:])
    tighter = Objective.parse('itae', ['overshoot<=0.5']).score_response(r)
    assert tighter[0] > cost[0] > itae.max()
    assert Constraint.parse('settling_time < 0.5') == Constraint('settling_time', 0.5)
    with pytest.raises(ValueError, match='METRIC<=LIMIT'):
        Constraint.parse('overshoot>=5')


def test_nan_metrics_and_bad_samples_get_the_finite_penalty():
    t = np.linspace(0.0, 2.0, 2001)
    r = np.full((5, t.size), R)
    y = np.tile(R * (1 - np.exp(-t / 0.1)), (5, 1))
    y[1] = 0.0                          # never rises: rise_time is NaN
    y[2, 100] = np.nan                  # a lost sample
    y[3, 100:] = np.inf                 # diverged numerically
    y[4] = R * (1 + 0.2 * np.sin(60 * t))  # sustained oscillation (a limit cycle)
    cost = Objective.parse('itae+rise_time').score(t, y, r)
    assert np.all(np.isfinite(cost))
    assert cost[0] < PENALTY and np.all(cost[1:] == PENALTY)


def test_a_steady_offset_or_a_slow_approach_is_not_called_unstable():
    t = np.linspace(0.0, 2.0, 2001)
    r = np.full((3, t.size), R)
    y = np.vstack([np.full(t.size, 0.8 * R),            # P-only against a load: offset
                   R * (1 - np.exp(-t / 1.5)),           # slow but stable
                   R * (1 - np.exp(-t / 0.2) * np.cos(20 * t))])  # decaying oscillation
    assert not Objective.parse('itae').unstable(t, y, r).any()


#: The noise of the tests below: the laggy rig's tacho (config/rigs/laggy.yaml), 1 kHz, 1 s.
SIGMA = 0.2
NOISY_ROWS = 200


@pytest.fixture(scope='module')
def noisy():
    """Return a stable first-order step, 1 s at 1 kHz, and seeded white noise of SIGMA a row."""
    t = np.arange(1001) * 1e-3
    noise = np.random.default_rng(7).normal(0.0, SIGMA, (NOISY_ROWS, t.size))
    return t, R * (1 - np.exp(-t / 0.05)), noise, np.full((NOISY_ROWS, t.size), R)


def test_the_noise_of_a_stable_response_is_not_a_limit_cycle(noisy):
    t, y, noise, r = noisy
    # The swing of 250 noise samples (5.6 sigma on average) exceeds the 2 % band (3.7 sigma):
    # without the noise band most of these stable responses are called unstable ...
    flagged = Objective.parse('itae').unstable(t, y + noise, r)
    assert flagged.mean() > 0.3
    # ... and cost the penalty; with the noise known, none is.
    noiseless = Objective.parse('itae', noise_std=SIGMA)
    assert not noiseless.unstable(t, y + noise, r).any()
    assert np.all(noiseless.score(t, y + noise, r) < PENALTY)
    assert noiseless.penalty_reasons(t, y + noise, r) == [''] * NOISY_ROWS


def test_a_limit_cycle_above_the_noise_is_still_flagged(noisy):
    t, y, noise, r = noisy
    obj = Objective.parse('itae', noise_std=SIGMA)
    wave = np.sin(2 * np.pi * 23.0 * t)
    cycle = y + 3 * NOISE_BAND * SIGMA * wave + noise  # peak to peak 6 bands
    assert obj.unstable(t, cycle, r).all()
    assert set(obj.penalty_reasons(t, cycle, r)) == \
        {'oscillates without decaying after t = 0 s'}
    # Swinging twice the band, a cycle is flagged with the band as without it: what misses
    # some (12 %) is the decay rule, the noise making a quarter's swing 5 % smaller by chance.
    cycle = y + NOISE_BAND * SIGMA * wave + noise
    flagged = obj.unstable(t, cycle, r)
    assert flagged.mean() > 0.8
    np.testing.assert_array_equal(flagged, Objective.parse('itae').unstable(t, cycle, r))
    # A decaying oscillation in the same noise is not.
    decaying = R * (1 - np.exp(-t / 0.15) * np.cos(40 * t)) + noise
    assert not obj.unstable(t, decaying, r).any()


@pytest.mark.parametrize('sigma', [0.0, 0.05, 0.2, 1.0])
def test_the_band_is_the_larger_of_the_setpoint_share_and_the_noise(sigma):
    # A noiseless limit cycle swinging just above / just below max(2 % R, NOISE_BAND sigma).
    band = max(OSCILLATION_BAND * R, NOISE_BAND * sigma)
    t = np.arange(1001) * 1e-3
    cycle = np.sin(2 * np.pi * 20.0 * t) / 2  # peak to peak 1 (a sample at every peak)
    y = R + np.outer([1.01 * band, 0.99 * band], cycle)
    obj = Objective.parse('itae', noise_std=sigma)
    assert obj.unstable(t, y, np.full(y.shape, R)).tolist() == [True, False]
    assert float(obj.oscillation_band(R)) == pytest.approx(band, rel=1e-12)


def test_no_noise_is_the_check_without_a_band(paper_responses):
    assert Objective.parse('itae', noise_std=0.0) == Objective.parse('itae')
    r = paper_responses
    np.testing.assert_array_equal(Objective.parse('itae', noise_std=0.0).score_response(r),
                                  Objective.parse('itae').score_response(r))


@pytest.mark.parametrize('value', [-0.1, math.nan, math.inf])
def test_a_bad_noise_std_is_refused(value):
    with pytest.raises(ValueError, match='noise_std: must be a finite number >= 0'):
        Objective.parse('itae', noise_std=value)


def test_gains_that_make_the_loop_unstable_are_penalized():
    bounds = {'kp': (0, 1000), 'ki': (0, 5000), 'kd': (0, 10), 'wd': (1, 500)}
    problem = TuningProblem(Objective.parse('itae'), PlantParams(), bounds=bounds)
    X = np.array([[300.0, 0, 0, 1], [1000.0, 0, 0, 1], [500.0, 5000, 0, 1],
                  PAPER_GAINS['itae']])
    cost = problem.evaluate(X)
    assert np.all(np.isfinite(cost))
    assert np.all(cost[:3] == PENALTY) and cost[3] < 10
    # ... and a GA over a box full of unstable gains returns a stable, finite answer.
    res = ga.minimize(problem, ga.make_config('matlab', population=20, max_generations=5),
                      np.random.default_rng(0))
    assert res.cost < PENALTY and np.all(np.isfinite(res.costs))


def test_robust_aggregation_over_variants():
    obj_w = Objective.parse('itae', aggregate='worst')
    obj_m = Objective.parse('itae', aggregate='mean')
    rows = np.array([1.0, 3.0, 2.0, 10.0, 20.0, 30.0])
    np.testing.assert_array_equal(obj_w.aggregate_costs(rows, 3), [3.0, 30.0])
    np.testing.assert_array_equal(obj_m.aggregate_costs(rows, 3), [2.0, 20.0])
    plants, scenarios = make_variants(PlantParams(), Scenario(load_time=1.0),
                                      [parse_variation('inertia=+-20%', PlantParams()),
                                       parse_variation('load_torque=0,100', PlantParams())])
    assert len(plants) == len(scenarios) == 6
    assert sorted({p.inertia for p in plants}) == pytest.approx([1.552, 1.94, 2.328])
    assert [s.load_torque for s in scenarios] == [0, 100] * 3
    problem = TuningProblem(obj_w, plants, scenarios)
    X = np.array([PAPER_GAINS['itae'], PAPER_GAINS['abs_error']])
    resp = simulate(plants, None, X, scenarios)
    per_row = obj_w.row_costs(resp.t, resp.velocity, resp.reference, event_time=1.0)
    np.testing.assert_allclose(problem.evaluate(X), per_row.reshape(2, 6).max(axis=1))


def test_scores_arrays_recorded_elsewhere():
    t = np.linspace(0.0, 1.0, 1001)
    recorded = types.SimpleNamespace(t=t, velocity=R * (1 - np.exp(-t / TAU))[None, :],
                                     reference=np.full((1, t.size), R))
    assert Objective.parse('itae').score_response(recorded)[0] == pytest.approx(
        R * TAU ** 2 * (1 - math.exp(-10) * 11), rel=1e-4)
    with pytest.raises(ValueError, match='effort needs'):
        Objective.parse('effort').score_response(recorded)


def test_problem_evaluates_the_population_in_one_simulation():
    problem = TuningProblem(Objective.parse('itae'), PlantParams())
    X = np.array([PAPER_GAINS['itae'], [10.0, 0.0, 0.0, 1.0]])
    resp = simulate(PlantParams(), None, X)
    expected = Objective.parse('itae').score_response(resp)
    np.testing.assert_allclose(problem.evaluate(X), expected)
    assert problem.evaluations == 2
    np.testing.assert_array_equal(problem.lower, [0, 0, 0, 1])
    np.testing.assert_array_equal(problem.upper, [10, 100, 10, 50])


def test_bounds_parse_over_the_papers():
    b = parse_bounds(['kp=0:20,ki=0:5', 'wd=0.5:100'])
    assert b == {'kp': (0.0, 20.0), 'ki': (0.0, 5.0), 'kd': (0.0, 10.0), 'wd': (0.5, 100.0)}
    assert parse_bounds([]) == PAPER_BOUNDS


@pytest.mark.parametrize('spec,match', [
    ('kx=0:1', 'unknown gene'), ('kp=1', 'LOW:HIGH'), ('kp=5:1', 'LOW < HIGH'),
    ('kp=-1:1', 'must stay >= 0'), ('wd=0:10', 'must stay > 0'), ('kp=0:inf', 'finite'),
])
def test_bad_bounds_are_refused(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_bounds([spec])


@pytest.mark.parametrize('spec,match', [
    ('mass=1,2', 'NAME one of'), ('inertia=abc', 'numbers'),
    ('load_torque=+-10%', 'list in N m'), ('inertia=+-150%', '0 < X < 100'),
])
def test_bad_variations_are_refused(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_variation(spec, PlantParams())


def test_bound_flags_in_plain_words():
    flags = bound_flags([10.0, 0.0, 5.0, 50.0], PAPER_BOUNDS)
    assert flags[0] == ("kp is at its upper bound 10: the optimum may lie outside the paper's "
                        'range; widen --bounds (e.g. --bounds kp=0:20)')
    assert flags[1].startswith('ki is at its lower bound 0: this objective gains nothing from '
                               'integral action')
    assert flags[2].startswith('wd is at its upper bound 50')
    assert bound_flags([5.0, 50.0, 5.0, 20.0], PAPER_BOUNDS) == []
    # With kd = 0 the filter wd does not matter, so it is not flagged.
    assert [f.split()[0] for f in bound_flags([5.0, 50.0, 0.0, 1.0], PAPER_BOUNDS)] == ['kd']


def test_widen_bounds_moves_only_the_bounds_the_best_sits_on():
    b, why = widen_bounds([10.0, 50.0, 10.0, 1.0], PAPER_BOUNDS)
    assert b == {'kp': (0.0, 160.0), 'ki': (0.0, 100.0), 'kd': (0.0, 160.0),
                 'wd': (0.0625, 50.0)}
    assert why == ['kp sat on its upper bound 10: widened to 160',
                   'kd sat on its upper bound 10: widened to 160',
                   'wd sat on its lower bound 1: widened to 0.0625']
    assert widen_bounds([1.0, 1.0, 1.0, 50.0], PAPER_BOUNDS)[1] == \
        ['wd sat on its upper bound 50: widened to 800']
    # Inside the box, or on a lower bound of 0: nothing to widen; wd stays either way when kd
    # is 0.
    assert widen_bounds([5.0, 50.0, 5.0, 20.0], PAPER_BOUNDS) == (dict(PAPER_BOUNDS), [])
    assert widen_bounds([0.0, 0.0, 0.0, 1.0], PAPER_BOUNDS)[1] == []
    assert widen_bounds([1.0, 1.0, 0.0, 50.0], PAPER_BOUNDS)[1] == []


def test_widen_bounds_stops_at_the_controllers_limits():
    limits = gain_limits()
    assert limits['kp'] == (0.0, 1e4) and limits['wd'][0] > 0
    b, why = widen_bounds([1e4, 0.0, 0.0, 1.0], {**PAPER_BOUNDS, 'kp': (0.0, 1e4)})
    assert b['kp'] == (0.0, 1e4) and why == []
    b, why = widen_bounds([9000.0, 0.0, 0.0, 1.0], {**PAPER_BOUNDS, 'kp': (0.0, 9000.0)})
    assert b['kp'] == (0.0, 1e4) and why == ['kp sat on its upper bound 9000: widened to 10000']


def test_an_aborted_step_costs_more_the_earlier_and_the_farther_it_breaks_out():
    late_near = aborted_penalty(990, 1000, 101.0, 100.0)
    early_near = aborted_penalty(10, 1000, 101.0, 100.0)
    late_far = aborted_penalty(990, 1000, 180.0, 100.0)
    assert PENALTY < late_near < early_near and late_near < late_far
    assert aborted_penalty(0, 1000, -1e9, 100.0) == 3 * PENALTY  # the ceiling
    assert aborted_penalty(1000, 1000, 100.0, 100.0) == PENALTY   # the floor
    # The GA ranks them in that order, behind any valid cost (its ceiling keeps them apart).
    run = ga.GA([0.0], [1.0], ga.make_config('default', population=4, max_generations=2),
                np.random.default_rng(0))
    run.ask()
    run.tell([early_near, 0.5, late_far, late_near])
    assert list(run.result().costs) == [0.5, late_near, late_far, early_near]
