# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""The GA core: operators, profiles, stopping rules, determinism, penalties, checkpoints."""

import json
import math

import numpy as np
import pytest

from dcmotor_ros.core import ga
from dcmotor_ros.core.config import PlantParams
from dcmotor_ros.core.errors import CheckpointError
from dcmotor_ros.core.objective import Objective
from dcmotor_ros.core.problem import TuningProblem

LO = np.array([0.0, 0.0, 0.0, 1.0])
HI = np.array([10.0, 100.0, 10.0, 50.0])


class Quadratic:
    """A cheap problem on the paper's box with its optimum inside."""

    lower, upper = LO, HI
    target = np.array([3.0, 40.0, 7.0, 20.0])

    def __init__(self):
        self.calls = 0

    def evaluate(self, X):
        self.calls += 1
        return (((X - self.target) / (HI - LO)) ** 2).sum(axis=1)


class Corner(Quadratic):
    """Optimum on a corner of the box (like ITAE: kp at its maximum, ki and kd at 0)."""

    target = np.array([12.0, -5.0, -1.0, 20.0])


def rng(seed=0):
    return np.random.default_rng(seed)


def points(n=200, seed=0):
    """Random points in the box, a share of them exactly on its faces."""
    g = rng(seed)
    X = LO + g.random((n, 4)) * (HI - LO)
    mask = g.random((n, 4))
    X = np.where(mask < 0.15, LO, np.where(mask > 0.85, HI, X))
    return X


def inside(X):
    return np.all((X >= LO) & (X <= HI))


# -- operators -----------------------------------------------------------------------------


@pytest.mark.parametrize('seed', range(5))
def test_no_operator_leaves_the_bounds(seed):
    g = rng(seed)
    X, Y = points(seed=seed), points(seed=seed + 100)
    assert inside(ga.uniform_init(300, LO, HI, g))
    assert inside(ga.lhs_init(300, LO, HI, g))
    assert inside(ga.scattered_crossover(X, Y, g))
    assert inside(ga.uniform_mutation(X, LO, HI, 0.5, g))
    for eta in (0.5, 2.0, 15.0, 100.0):
        c1, c2 = ga.sbx(X, Y, LO, HI, eta, g, prob=1.0, gene_prob=1.0)
        assert inside(c1) and inside(c2)
        assert inside(ga.polynomial_mutation(X, LO, HI, eta, 1.0, g))
    for weight in (0.5, 1.0, 2.0):
        assert inside(ga.de_best1bin(X, 0, weight, 0.7, LO, HI, g))
    directions = np.linalg.qr(g.normal(size=(4, 4)))[0] * (HI - LO)
    for x in X[:20]:
        assert inside(ga.compass_points(x, np.full(4, 0.7), LO, HI, directions))
        assert inside(ga.compass_points(x, 0.7 * (HI - LO), LO, HI))
        assert inside(ga.face_points(x, LO, HI))


def test_de_best1bin_mixes_the_best_and_a_difference_of_two_others():
    # Members on a line x_i = i e: every trial gene from the mutant is best + F (r1 - r2) with
    # r1 != r2 != i, i.e. a non-zero multiple of F; genes from the member keep its value, and
    # each trial takes at least one gene from the mutant.
    n, best, weight = 12, 3, 0.5
    lo, hi = np.full(4, -1e3), np.full(4, 1e3)
    X = np.arange(n, dtype=float)[:, None] * np.ones(4)
    T = ga.de_best1bin(X, best, weight, 0.5, lo, hi, rng())
    from_mutant = T != X
    assert from_mutant.any(axis=1).all()
    diff = (T[from_mutant] - best) / weight
    assert np.all(diff == np.round(diff)) and np.all(diff != 0)
    assert np.all(np.abs(diff) <= n - 1)
    # A mutant gene outside the bounds is redrawn inside them.
    assert inside(ga.de_best1bin(points(), 0, 2.0, 1.0, LO, HI, rng()))


def test_compass_points_follow_the_given_directions():
    x = np.array([5.0, 50.0, 5.0, 25.0])
    d = np.array([[1.0, 1.0, 0.0, 0.0]])
    P = ga.compass_points(x, np.array([2.0]), LO, HI, d)
    assert P.tolist() == [[7.0, 52.0, 5.0, 25.0], [3.0, 48.0, 5.0, 25.0]]
    # Projected onto the box and without repeats: both moves of a long step clip to faces.
    P = ga.compass_points(x, np.array([100.0]), LO, HI, d)
    assert P.tolist() == [[10.0, 100.0, 5.0, 25.0], [0.0, 0.0, 5.0, 25.0]]


@pytest.mark.parametrize('ratio', [1.0, 10.0, 1e4])
def test_the_gene_metric_maps_the_box_onto_the_unit_cube_and_back(ratio):
    X = points()
    U = ga.to_unit(X, LO, HI, ratio)
    assert np.all((U >= 0) & (U <= 1))
    # The bounds are 0 and 1 exactly, and back; inside, the round trip is exact to rounding.
    np.testing.assert_array_equal(U == 0, X == LO)
    np.testing.assert_array_equal(U == 1, X == HI)
    back = ga.from_unit(U, LO, HI, ratio)
    assert inside(back) and np.all(back[X == LO] == np.broadcast_to(LO, X.shape)[X == LO])
    np.testing.assert_allclose(back, X, rtol=1e-12, atol=1e-12)
    assert inside(ga.from_unit(rng().random((100, 4)), LO, HI, ratio))


def test_the_geometric_metric_gives_each_decade_an_equal_share():
    # With ratio 1e4 the fractions (1e4^(k/4) - 1) / (1e4 - 1) of the range, about 0, 1e-3,
    # 1e-2, 1e-1 and 1, sit at u = k / 4.
    lo, hi = np.array([2.0]), np.array([12.0])
    u = np.arange(5)[:, None] / 4
    x = lo + (hi - lo) * (1e4 ** u - 1) / (1e4 - 1)
    np.testing.assert_allclose(ga.to_unit(x, lo, hi, 1e4), u, atol=1e-12)
    np.testing.assert_allclose(ga.from_unit(u, lo, hi, 1e4), x, rtol=1e-12)


def test_lhs_puts_one_point_in_every_stratum():
    X = ga.lhs_init(20, LO, HI, rng())
    strata = np.floor((X - LO) / (HI - LO) * 20).astype(int)
    for j in range(4):
        assert sorted(strata[:, j]) == list(range(20))


def test_rank_scaling_is_matlab_fitscalingrank():
    cost = np.array([5.0, 1.0, 3.0, 2.0])
    e = ga.rank_scaling(cost, 6)
    ranks = np.array([4, 1, 3, 2])
    expected = 1 / np.sqrt(ranks)
    np.testing.assert_allclose(e, 6 * expected / expected.sum())
    assert e.sum() == pytest.approx(6.0)


def test_stochastic_uniform_gives_each_parent_floor_or_ceil_of_its_expectation():
    cost = rng(1).random(50)
    n_par = 85
    e = ga.rank_scaling(cost, n_par)
    for seed in range(20):
        counts = np.bincount(ga.stochastic_uniform(e, n_par, rng(seed)), minlength=50)
        assert counts.sum() == n_par
        assert np.all(counts >= np.floor(e) - 1e-9) and np.all(counts <= np.ceil(e) + 1e-9)


def test_tournament_never_picks_the_worst_of_two_distinct_entrants():
    cost = np.arange(10.0)
    winners = ga.tournament(cost, 10000, rng(), size=2)
    # The worst (index 9) wins only against itself: about 1 % of tournaments.
    assert np.mean(winners == 9) < 0.02
    assert np.mean(winners == 0) > 0.15


def test_scattered_crossover_takes_every_gene_from_a_parent():
    X, Y = points(seed=3), points(seed=4)
    C = ga.scattered_crossover(X, Y, rng())
    assert np.all((C == X) | (C == Y))


def test_sbx_children_are_near_the_parents_for_a_large_eta():
    X, Y = points(seed=5), points(seed=6)
    c1, c2 = ga.sbx(X, Y, LO, HI, 1000.0, rng(), prob=1.0, gene_prob=1.0)
    lo, hi = np.minimum(X, Y), np.maximum(X, Y)
    spread = np.maximum(hi - lo, 1e-12)
    near = (np.abs(np.minimum(c1, c2) - lo) <= 0.05 * spread + 1e-9) & \
        (np.abs(np.maximum(c1, c2) - hi) <= 0.05 * spread + 1e-9)
    assert near.mean() > 0.95


def test_uniform_mutation_rate_is_the_share_of_genes_redrawn():
    X = points(2000, seed=7)
    M = ga.uniform_mutation(X, LO, HI, 0.01, rng())
    assert 0.005 < np.mean(M != X) < 0.015


def test_face_points_are_every_bound_combination():
    x = (LO + HI) / 2
    P = ga.face_points(x, LO, HI)
    assert P.shape == (3 ** 4 - 1, 4)
    assert len({tuple(p) for p in P}) == P.shape[0]
    assert np.all((P == LO) | (P == HI) | (P == x))


# -- profiles and runs -----------------------------------------------------------------------


def test_matlab_profile_is_what_the_paper_ran():
    c = ga.make_config('matlab')
    assert (c.population, c.elite_count, c.crossover_fraction, c.mutation_rate,
            c.max_generations, c.stall_generations, c.tolerance) == (50, 3, 0.8, 0.01, 150, 50,
                                                                     1e-6)
    assert ga.make_config('matlab', population=100).elite_count == 5


def test_matlab_generation_keeps_the_elite_and_evaluates_only_the_children():
    problem = Quadratic()
    run = ga.GA(LO, HI, ga.make_config('matlab', max_generations=5), rng())
    run.tell(problem.evaluate(run.ask()))
    best3 = np.sort(run.cost)[:3]
    X = run.ask()
    assert X.shape == (47, 4)
    run.tell(problem.evaluate(X))
    assert run.X.shape == (50, 4)
    np.testing.assert_array_equal(run.cost[:3], best3)
    assert run.evaluations == 50 + 47


@pytest.mark.parametrize('profile', ga.PROFILES)
@pytest.mark.parametrize('problem_cls', [Quadratic, Corner])
def test_both_profiles_solve_easy_problems(profile, problem_cls):
    res = ga.minimize(problem_cls(), ga.make_config(profile), rng(2))
    assert inside(res.x[None, :])
    clipped = np.clip(problem_cls.target, LO, HI)
    optimum = problem_cls().evaluate(clipped[None, :])[0]
    # MATLAB's uniform mutation at rate 0.01 is coarse; the default profile polishes.
    assert res.cost - optimum <= (5e-2 if profile == 'matlab' else 1e-8)


def test_default_profile_reaches_a_corner_exactly():
    res = ga.minimize(Corner(), ga.make_config('default'), rng(0))
    assert res.x[0] == HI[0] and res.x[1] == LO[1] and res.x[2] == LO[2]


@pytest.mark.parametrize('profile', ga.PROFILES)
def test_same_seed_same_result_other_seed_other_result(profile):
    cfg = ga.make_config(profile, max_generations=30)
    a = ga.minimize(Quadratic(), cfg, rng(7))
    b = ga.minimize(Quadratic(), cfg, rng(7))
    c = ga.minimize(Quadratic(), cfg, rng(8))
    strip = [{k: v for k, v in h.items() if k != 'time'} for h in a.history]
    assert strip == [{k: v for k, v in h.items() if k != 'time'} for h in b.history]
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.population, b.population)
    assert (a.cost, a.generations, a.evaluations) == (b.cost, b.generations, b.evaluations)
    assert a.history[0]['best'] != c.history[0]['best']


def test_same_seed_same_result_on_the_motor():
    problem = TuningProblem(Objective.parse('itae'), PlantParams())
    cfg = ga.make_config('default', population=10, max_generations=6)
    a = ga.minimize(problem, cfg, rng(3))
    b = ga.minimize(problem, cfg, rng(3))
    np.testing.assert_array_equal(a.x, b.x)
    assert [h['best'] for h in a.history] == [h['best'] for h in b.history]


def test_no_rng_no_run():
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        ga.GA(LO, HI, ga.make_config('default'), None)
    with pytest.raises(TypeError, match='explicit rng'):
        ga.minimize(Quadratic(), ga.make_config('default'))
    with pytest.raises(TypeError):
        ga.GA(LO, HI, ga.make_config('default'), 42)


def test_ask_and_tell_must_alternate():
    run = ga.GA(LO, HI, ga.make_config('default'), rng())
    with pytest.raises(RuntimeError, match='ask'):
        run.tell(np.zeros(50))
    run.ask()
    with pytest.raises(RuntimeError, match='tell'):
        run.ask()
    with pytest.raises(ValueError, match='expected 50 costs'):
        run.tell(np.zeros(3))


@pytest.mark.parametrize('profile', ga.PROFILES)
def test_nan_and_inf_costs_never_reach_the_ranking(profile):
    class Poisoned(Quadratic):
        def evaluate(self, X):
            c = super().evaluate(X)
            c[X[:, 0] > 5] = np.nan
            c[X[:, 1] > 80] = np.inf
            c[X[:, 2] > 9] = -np.inf
            return c

    res = ga.minimize(Poisoned(), ga.make_config(profile, max_generations=20), rng(1))
    assert np.all(np.isfinite(res.costs)) and math.isfinite(res.cost)
    assert np.all(res.costs <= ga.PENALTY)
    assert all(math.isfinite(h['best']) and math.isfinite(h['mean']) for h in res.history)
    assert res.x[0] <= 5 and res.x[1] <= 80 and res.x[2] <= 9


# -- stopping rules ------------------------------------------------------------------------------


class Flat(Quadratic):
    def evaluate(self, X):
        return np.ones(X.shape[0])


def test_stall_stops_the_matlab_profile_after_the_window():
    res = ga.minimize(Flat(), ga.make_config('matlab'), rng())
    assert res.stop_reason == 'stall' and res.generations == 50
    assert 'tolerance' in res.stop_message


def test_max_generations_stops_the_matlab_profile():
    res = ga.minimize(Quadratic(), ga.make_config('matlab', max_generations=7,
                                                  stall_generations=50), rng())
    assert res.stop_reason == 'max_generations' and res.generations == 7
    assert res.evaluations == 50 + 7 * 47


def test_target_cost_stops_when_reached():
    res = ga.minimize(Quadratic(), ga.make_config('default', target_cost=1e-2), rng())
    assert res.stop_reason == 'target_cost' and res.cost <= 1e-2


def test_time_limit_stops_on_the_wall_clock():
    t = [0.0]

    def clock():
        t[0] += 1.0
        return t[0]

    run = ga.GA(LO, HI, ga.make_config('matlab', time_limit=5.0), rng(), clock=clock)
    res = ga.minimize(Quadratic(), run.config, ga=run)
    assert res.stop_reason == 'time_limit' and res.generations < 5


@pytest.mark.parametrize('profile', ga.PROFILES)
def test_evaluation_budget_is_never_exceeded(profile):
    problem = Quadratic()
    counted = []

    class Counting(Quadratic):
        def evaluate(self, X):
            counted.append(X.shape[0])
            return problem.evaluate(X)

    res = ga.minimize(Counting(), ga.make_config(profile, max_evaluations=333), rng())
    assert res.evaluations == sum(counted) <= 333
    assert res.stop_reason == 'max_evaluations'


def test_default_profile_ends_with_a_polish_within_its_budget():
    res = ga.minimize(Quadratic(), ga.make_config('default', max_generations=40), rng())
    assert res.polish_steps > 0 and res.evaluations <= 50 * 40
    assert res.stop_reason in ('converged', 'max_generations')
    assert {h['phase'] for h in res.history} >= {'init', 'ga', 'probe', 'polish'}


def test_callback_can_stop_the_run():
    res = ga.minimize(Quadratic(), ga.make_config('matlab'), rng(),
                      callback=lambda run, entry: entry['generation'] >= 3)
    assert res.stop_reason == 'callback' and res.generations == 3


# -- checkpoints ---------------------------------------------------------------------------------


class Interrupt(Exception):
    pass


def _uninterrupted(problem, cfg, seed):
    return ga.minimize(problem, cfg, rng(seed))


@pytest.mark.parametrize('profile,stop_at', [('matlab', 4), ('default', 5), ('default', 33)])
def test_resume_gives_exactly_the_uninterrupted_result(tmp_path, profile, stop_at):
    cfg = ga.make_config(profile, population=12, max_generations=40)
    full = _uninterrupted(Quadratic(), cfg, 11)
    path = tmp_path / 'ck.json'

    class Crashing(Quadratic):
        def evaluate(self, X):
            if self.calls == stop_at:
                raise Interrupt
            return super().evaluate(X)

    with pytest.raises(Interrupt):
        ga.minimize(Crashing(), cfg, rng(11), checkpoint=path, meta={'who': 'test'})
    run, meta = ga.GA.load(path, LO, HI)
    assert meta == {'who': 'test'} and not run.done
    resumed = ga.minimize(Quadratic(), cfg, ga=run, checkpoint=path)
    np.testing.assert_array_equal(resumed.x, full.x)
    np.testing.assert_array_equal(resumed.population, full.population)
    assert (resumed.cost, resumed.generations, resumed.polish_steps, resumed.evaluations,
            resumed.stop_reason) == (full.cost, full.generations, full.polish_steps,
                                     full.evaluations, full.stop_reason)
    assert [h['best'] for h in resumed.history] == [h['best'] for h in full.history]


def test_resume_by_path(tmp_path):
    cfg = ga.make_config('matlab', max_generations=10)
    full = _uninterrupted(Quadratic(), cfg, 5)
    path = tmp_path / 'ck.json'
    ga.minimize(Quadratic(), cfg, rng(5), checkpoint=path,
                callback=lambda run, entry: entry['generation'] == 4)
    res = ga.minimize(Quadratic(), cfg, resume=path)
    np.testing.assert_array_equal(res.x, full.x)
    assert res.evaluations == full.evaluations


def _checkpoint(tmp_path):
    path = tmp_path / 'ck.json'
    ga.minimize(Quadratic(), ga.make_config('matlab', max_generations=2), rng(),
                checkpoint=path)
    return path


def test_truncated_checkpoint_is_reported_as_corrupted(tmp_path):
    path = _checkpoint(tmp_path)
    path.write_text(path.read_text()[:-40])
    with pytest.raises(CheckpointError, match='corrupted'):
        ga.GA.load(path)


def test_edited_checkpoint_fails_its_checksum(tmp_path):
    path = _checkpoint(tmp_path)
    doc = json.loads(path.read_text())
    doc['payload']['state']['generation'] += 1
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match='checksum'):
        ga.GA.load(path)


def test_other_files_are_not_checkpoints(tmp_path):
    other = tmp_path / 'other.json'
    other.write_text('{"kp": 1}')
    with pytest.raises(CheckpointError, match='not a dcmotor_ros GA checkpoint'):
        ga.GA.load(other)
    with pytest.raises(CheckpointError, match='cannot read'):
        ga.GA.load(tmp_path / 'missing.json')


def test_checkpoint_with_other_bounds_is_refused(tmp_path):
    path = _checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match='other gene bounds'):
        ga.GA.load(path, LO, HI * 2)


def test_checkpoint_round_trips_the_rng_state(tmp_path):
    path = tmp_path / 'ck.json'
    run = ga.GA(LO, HI, ga.make_config('default'), rng(9))
    run.tell(Quadratic().evaluate(run.ask()))
    run.save(path)
    loaded, _ = ga.GA.load(path)
    assert loaded.rng.random() == run.rng.random()
    np.testing.assert_array_equal(loaded.ask(), run.ask())


@pytest.mark.parametrize('bad,match', [
    (dict(population=2), 'population'),
    (dict(crossover_fraction=1.5), 'crossover_fraction'),
    (dict(time_limit=0.0), 'time_limit'),
    (dict(max_evaluations=3), 'max_evaluations'),
    (dict(differential_weight=(1.0, 0.5)), 'differential_weight'),
    (dict(crossover_rate=1.5), 'crossover_rate'),
    (dict(scale_ratio=0.5), 'scale_ratio'),
    (dict(scale_ratio=math.inf), 'scale_ratio'),
])
def test_config_is_validated(bad, match):
    with pytest.raises(ValueError, match=match):
        ga.make_config('default', **bad)
    with pytest.raises(ValueError, match='profile'):
        ga.make_config('pygad')
