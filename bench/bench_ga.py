# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Benchmark of the GA against scipy, PyGAD and DEAP on an ITAE tuning problem.

Every method minimizes the same batch objective (ITAE of the tacho-measured velocity, the
paper's 36.652 rad/s step, by default 2 s at 1 kHz on the paper's plant with the gains in the
paper's Table 2 bounds; ``--config`` reads the plant and controller from motor_sim /
pid_controller parameter files as ``dcmotor simulate --config`` does, ``--bounds`` and
``--horizon`` set the box and the simulated time as in ``dcmotor tune``) through one
:class:`Budget` wrapper that counts evaluations, keeps the best point seen and refuses to
evaluate past the budget, so "final cost" means the same for all: the best cost evaluated
within the budget.  Budgets: the paper's 50 x 150 = 7 500 evaluations and a small one, 1 000.

    python bench/bench_ga.py [--seeds 10] [--budgets 7500,1000] [--methods M,...]
        [--config RIG_YAML ...] [--bounds GENE=LO:HI ...] [--horizon S] [--json]

Prints a table per budget (median / best / worst final cost, gap of the median to the best
known, median evaluations to reach within 1 % of the best known, median wall time).
``--json`` prints one object instead: ``best_known`` (with ``best_known_source``, and the
reference search's ``reference_search`` and ``reference_search_x``), ``budgets``, and
``methods`` -- per method ``median_cost``, ``best_cost``, ``worst_cost``, ``median_wall_s``,
``median_evals_to_1pct`` and ``reached_1pct`` at the paper's budget (the first of
``--budgets``), and the same per budget under ``by_budget``.  Needs
``requirements-bench.txt`` (PyGAD, DEAP).  Wall times are measured here and never asserted.
The best known optimum is the best of three long differential-evolution runs and an L-BFGS-B
multistart (from the box's corners and centre), each polished, and of every benchmark run.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time

import numpy as np
from scipy.optimize import differential_evolution, minimize as sp_minimize

from dcmotor_ros.commands.simulate import load_config
from dcmotor_ros.core import ga
from dcmotor_ros.core.objective import Objective
from dcmotor_ros.core.problem import TuningProblem, parse_bounds
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Scenario


class BudgetExhausted(Exception):
    """Raised to a method that asks for an evaluation beyond its budget."""


class Budget:
    """
    The shared objective: evaluates a batch, counts, tracks the best, stops at the budget.

    Rows beyond the remaining budget are not evaluated (they get ``ga.PENALTY``) and a call
    with nothing left raises :class:`BudgetExhausted`.
    """

    def __init__(self, problem: TuningProblem, budget: int | None) -> None:
        self.problem = problem
        self.lower, self.upper = problem.lower, problem.upper
        self.budget = budget
        self.used = 0
        self.best = np.inf
        self.best_x = None
        self.trace: list[tuple[int, float]] = []
        self.out_of_bounds = 0

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        left = X.shape[0] if self.budget is None else self.budget - self.used
        if left <= 0:
            raise BudgetExhausted
        n = min(left, X.shape[0])
        bad = np.any((X[:n] < self.lower) | (X[:n] > self.upper), axis=1)
        self.out_of_bounds += int(bad.sum())
        cost = np.full(X.shape[0], ga.PENALTY)
        cost[:n] = self.problem.evaluate(np.clip(X[:n], self.lower, self.upper))
        self.used += n
        i = int(np.argmin(cost[:n]))
        if cost[i] < self.best:
            self.best, self.best_x = float(cost[i]), X[i].copy()
        self.trace.append((self.used, self.best))
        return cost

    def evals_to(self, level: float) -> float:
        """Return evaluations until the best first got <= level (inf if never)."""
        for used, best in self.trace:
            if best <= level:
                return used
        return np.inf


# ---------------------------------------------------------------------------------------------
# The methods: each takes (Budget, budget, seed) and spends at most the budget.

def ours(profile: str, **overrides):
    def run(obj: Budget, budget: int, seed: int) -> None:
        config = ga.make_config(profile, max_evaluations=budget, **overrides)
        ga.minimize(obj, config, np.random.default_rng(seed))
    return run


def scipy_de(obj: Budget, budget: int, seed: int) -> None:
    """Run scipy ``differential_evolution`` (defaults, vectorized, no polish) to the budget."""
    def f(x):
        return obj.evaluate(np.asarray(x).T)
    try:
        differential_evolution(f, list(zip(obj.lower, obj.upper)), vectorized=True,
                               updating='deferred', maxiter=100000, tol=0.0, polish=False,
                               seed=seed)
    except BudgetExhausted:
        pass


def pygad_ga(obj: Budget, budget: int, seed: int) -> None:
    """Run PyGAD 3.9 with its defaults (steady-state selection, single point, random mutation)."""
    import pygad
    import logging

    def fitness(ga_instance, solutions, idx):
        return (-obj.evaluate(np.asarray(solutions))).tolist()

    def on_generation(ga_instance):
        return 'stop' if obj.used >= budget else None

    logger = logging.getLogger('bench_pygad')
    logger.addHandler(logging.NullHandler())
    logger.propagate = False
    inst = pygad.GA(num_generations=100000, num_parents_mating=10, sol_per_pop=50,
                    num_genes=obj.lower.size, fitness_func=fitness, fitness_batch_size=50,
                    gene_space=[{'low': lo, 'high': hi} for lo, hi in zip(obj.lower, obj.upper)],
                    gene_type=float, on_generation=on_generation, random_seed=seed,
                    suppress_warnings=True, logger=logger)
    try:
        inst.run()
    except BudgetExhausted:
        pass


def deap_easimple(obj: Budget, budget: int, seed: int) -> None:
    """Run DEAP ``eaSimple``: tournament 3, bounded SBX (eta 15, p 0.9), polynomial (eta 20)."""
    from deap import algorithms, base, creator, tools
    if not hasattr(creator, 'BenchFitnessMin'):
        creator.create('BenchFitnessMin', base.Fitness, weights=(-1.0,))
        creator.create('BenchIndividual', list, fitness=creator.BenchFitnessMin)
    random.seed(seed)  # DEAP draws from Python's global random module
    lo, hi = obj.lower.tolist(), obj.upper.tolist()
    tb = base.Toolbox()
    tb.register('individual', lambda: creator.BenchIndividual(
        [random.uniform(a, b) for a, b in zip(lo, hi)]))
    tb.register('population', tools.initRepeat, list, tb.individual)
    tb.register('evaluate', lambda ind: None)
    tb.register('mate', tools.cxSimulatedBinaryBounded, eta=15.0, low=lo, up=hi)
    tb.register('mutate', tools.mutPolynomialBounded, eta=20.0, low=lo, up=hi,
                indpb=1.0 / len(lo))
    tb.register('select', tools.selTournament, tournsize=3)

    def batch_map(_fn, individuals):
        individuals = list(individuals)
        if not individuals:
            return []
        cost = obj.evaluate(np.array(individuals, dtype=float))
        return [(float(c),) for c in cost]

    tb.register('map', batch_map)
    try:
        algorithms.eaSimple(tb.population(n=50), tb, cxpb=0.9, mutpb=1.0, ngen=100000,
                            verbose=False)
    except BudgetExhausted:
        pass


METHODS = {
    'ours-default': ours('default'),
    'ours-matlab': ours('matlab'),
    'ours-default-no-probe': ours('default', bound_probe=False),
    'ours-default-linear': ours('default', scale_ratio=1.0),
    'scipy-DE': scipy_de,
    'PyGAD': pygad_ga,
    'DEAP-eaSimple': deap_easimple,
}


def _polish(problem: TuningProblem, x0: np.ndarray) -> tuple[float, np.ndarray]:
    """Bounded L-BFGS-B from x0, cost and central-difference gradient in one batch call."""
    lo, hi = problem.lower, problem.upper
    h = 1e-6 * (hi - lo)

    def fun(x):
        pts = [x] + [np.clip(x + s * h[i] * np.eye(4)[i], lo, hi) for i in range(4)
                     for s in (1, -1)]
        pts = np.array(pts)
        c = problem.evaluate(pts)
        grad = np.array([(c[1 + 2 * i] - c[2 + 2 * i]) /
                         max(pts[1 + 2 * i, i] - pts[2 + 2 * i, i], 1e-300) for i in range(4)])
        return float(c[0]), grad

    r = sp_minimize(fun, x0, jac=True, method='L-BFGS-B', bounds=list(zip(lo, hi)),
                    options={'maxiter': 100})
    return float(r.fun), np.clip(r.x, lo, hi)


def best_known(problem: TuningProblem) -> tuple[float, np.ndarray, str]:
    """
    Return the best of long differential evolutions and a multistart, both polished.

    Three DE runs (popsize 25, 200 generations, seeds 0-2) each followed by L-BFGS-B, and
    L-BFGS-B from the 16 corners and the centre of the box (a two-level factorial design).
    """
    def f(x):
        return problem.evaluate(np.asarray(x).T)
    bounds = list(zip(problem.lower, problem.upper))
    best = (np.inf, None, '')
    for seed in range(3):
        r = differential_evolution(f, bounds, vectorized=True, updating='deferred', popsize=25,
                                   maxiter=200, tol=0.0, polish=False, seed=seed)
        for fun, x in ((float(r.fun), r.x), _polish(problem, r.x)):
            if fun < best[0]:
                best = (fun, np.asarray(x), f'long DE (seed {seed}) + L-BFGS-B')
    corners = np.array(np.meshgrid(*[np.arange(2)] * 4, indexing='ij')).reshape(4, -1).T
    starts = [np.stack([problem.lower, problem.upper])[c, np.arange(4)] for c in corners]
    for x0 in starts + [(problem.lower + problem.upper) / 2]:
        fun, x = _polish(problem, x0)
        if fun < best[0]:
            best = (fun, x, 'L-BFGS-B from a corner or the centre of the box')
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seeds', type=int, default=10, help='runs per method (default 10)')
    parser.add_argument('--budgets', default='7500,1000',
                        help='comma-separated evaluation budgets (default 7500,1000)')
    parser.add_argument('--methods', default=','.join(METHODS),
                        help='comma-separated subset of: ' + ', '.join(METHODS))
    parser.add_argument('--config', metavar='RIG_YAML', action='append', default=[],
                        help='motor_sim / pid_controller parameter file (repeatable, later '
                        'files win), read as dcmotor simulate --config; default: the paper')
    parser.add_argument('--bounds', metavar='GENE=LO:HI', action='append', default=[],
                        help="gene ranges over the paper's, as dcmotor tune --bounds")
    parser.add_argument('--horizon', type=float, default=2.0, metavar='S',
                        help='simulated time per evaluation [s] (default: 2)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    args = parser.parse_args(argv)
    budgets = [int(b) for b in args.budgets.split(',')]
    names = [m.strip() for m in args.methods.split(',')]
    unknown = sorted(set(names) - set(METHODS))
    if unknown:
        parser.error(f'--methods: unknown {", ".join(unknown)} (known: {", ".join(METHODS)})')
    if not args.horizon > 0:
        parser.error(f'--horizon: must be > 0 s, got {args.horizon!r}')
    try:
        bounds = parse_bounds(args.bounds)
    except ValueError as exc:
        parser.error(f'--bounds: {exc}')
    log = sys.stderr

    try:
        plant, ctrl = load_config(args.config)
    except (ValueError, OSError) as exc:
        parser.error(f'--config: {exc}')
    problem = TuningProblem(Objective.parse('itae'), plant,
                            Scenario(setpoint=DEFAULT_SETPOINT, horizon=args.horizon), ctrl,
                            bounds)
    what = (f'ITAE over {args.horizon:g} s, plant {", ".join(args.config) or "of the paper"}, '
            'bounds ' + ', '.join(f'{k} {lo:g}..{hi:g}' for k, (lo, hi) in bounds.items()))
    problem.evaluate(np.array([[1.0, 1.0, 1.0, 1.0]]))  # compile outside any timing
    t0 = time.perf_counter()
    known, known_x, source = best_known(problem)
    print(f'best known ({source}): {known:.10g} at {np.round(known_x, 6).tolist()} '
          f'({time.perf_counter() - t0:.1f} s)', file=log)

    # A full paper-scale run: matlab profile, 50 x 150 generations, stall rule off.
    t0 = time.perf_counter()
    full = ga.minimize(problem, ga.make_config('matlab', stall_generations=150),
                       np.random.default_rng(0))
    paper_scale_s = time.perf_counter() - t0
    print(f'paper-scale run (matlab profile, {full.generations} generations, '
          f'{full.evaluations} evaluations): {paper_scale_s:.2f} s', file=log)

    raw: dict = {n: {b: [] for b in budgets} for n in names}
    for b in budgets:
        for name in names:
            for seed in range(args.seeds):
                obj = Budget(problem, b)
                t0 = time.perf_counter()
                METHODS[name](obj, b, seed)
                wall = time.perf_counter() - t0
                raw[name][b].append({'cost': obj.best, 'wall': wall, 'used': obj.used,
                                     'budget': obj, 'oob': obj.out_of_bounds})
            costs = [r['cost'] for r in raw[name][b]]
            print(f'{b:5d} {name:<30} median {np.median(costs):.6g}', file=log)

    # The best known is the better of the reference search and everything any run found.
    ref_known, ref_x = known, known_x
    best_run, best_name, best_obj = min(((r['cost'], n, r['budget']) for n in names
                                         for b in budgets for r in raw[n][b]),
                                        key=lambda t: t[0])
    if best_run < known:
        known, known_x = best_run, np.clip(best_obj.best_x, problem.lower, problem.upper)
        source = f'a {best_name} run; reference search: {ref_known:.10g}'
    for n in names:
        for b in budgets:
            for r in raw[n][b]:
                r['to1'] = r.pop('budget').evals_to(known * 1.01)

    def summary(runs):
        costs = np.array([r['cost'] for r in runs])
        to1 = np.array([r['to1'] for r in runs], dtype=float)
        med_to1 = float(np.median(to1))
        return {'median_cost': float(np.median(costs)), 'best_cost': float(costs.min()),
                'worst_cost': float(costs.max()),
                'median_gap_pct': float((np.median(costs) / known - 1.0) * 100.0),
                'median_evals_to_1pct': med_to1 if np.isfinite(med_to1) else None,
                'reached_1pct': int(np.isfinite(to1).sum()), 'runs': len(runs),
                'median_evaluations': float(np.median([r['used'] for r in runs])),
                'median_wall_s': float(np.median([r['wall'] for r in runs])),
                'out_of_bounds': int(sum(r['oob'] for r in runs))}

    table = {n: {b: summary(raw[n][b]) for b in budgets} for n in names}
    if args.json:
        doc = {'problem': what, 'config': args.config, 'bounds': bounds,
               'horizon': args.horizon, 'best_known': known, 'best_known_source': source,
               'best_known_x': known_x.tolist(), 'reference_search': ref_known,
               'reference_search_x': ref_x.tolist(),
               'budgets': budgets, 'seeds': args.seeds,
               'paper_scale_run_s': paper_scale_s,
               'methods': {n: {**table[n][budgets[0]],
                               'by_budget': {str(b): table[n][b] for b in budgets}}
                           for n in names}}
        print(json.dumps(doc, indent=1))
        return 0
    print(f'{what}; {args.seeds} seeds per method; best known {known:.10g} rad s ({source}) '
          f'at {np.round(known_x, 6).tolist()}')
    print(f'paper-scale run (matlab profile, 50 x 150, stall off): {paper_scale_s:.2f} s wall')
    for b in budgets:
        print(f'\nbudget {b} evaluations')
        print(f'{"method":<30} {"median":>10} {"best":>10} {"worst":>10} {"gap %":>8} '
              f'{"evals to 1 %":>13} {"reached":>8} {"evals":>7} {"wall s":>7}')
        for n in names:
            s = table[n][b]
            to1 = f'{s["median_evals_to_1pct"]:.0f}' if s['median_evals_to_1pct'] else '-'
            print(f'{n:<30} {s["median_cost"]:10.6g} {s["best_cost"]:10.6g} '
                  f'{s["worst_cost"]:10.6g} {s["median_gap_pct"]:8.2f} {to1:>13} '
                  f'{s["reached_1pct"]:>4}/{s["runs"]:<3} {s["median_evaluations"]:7.0f} '
                  f'{s["median_wall_s"]:7.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
