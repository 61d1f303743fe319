# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Benchmark of the ga_tuner's calibrated mode on rigs it is not told about.

    python bench/bench_calibrated.py [--json] [--rig FILE ...] [--box paper|open ...]
                                     [--methods calibrated,hil,hybrid_nominal] [--domain-id ID]
    python bench/bench_calibrated.py --score RESULTS.json --rig FILE [--json]

Default rigs ``config/rigs/{paper,sticky,laggy}.yaml`` and the benchmark's own
``bench/rigs/{light,heavy,noisy}.yaml``; lockstep, 1 s horizon, ITAE.  Every tuner setting not
named here is the default of ``dcmotor hil --mode calibrated`` (no budget flag).  Two boxes:
``paper``, the paper's bounds as the defaults give them (calibrated mode widens a bound its
model's best sits on), and ``open``, the bounds given as ``--bounds`` would give them
(:data:`OPEN_BOUNDS`, never widened).  Per rig and box:

- the rig's **true optimum** in the bounds the calibrated job ended with: the best of a long GA
  (population 50, 150 generations) and of scipy's differential evolution (polished) on the
  rig's own config (its params file, noise off: the model the rig runs, noiseless); on a rig
  with sensor noise also the **true optimum with noise**, the same search on the rig's config
  as it runs, its seeded noise on (the noise every live step meets, restarted by the reset
  before it: the problem the live scores see), and the **expected optimum**, the optimum of
  the rig's cost in expectation over its noise (the mean over the :data:`EXPECTED_SEEDS`
  realizations, none of them the rig's own; :func:`expected_optimum`);
- (a) ``calibrated``: the tuner on the live rig, never reading its parameters;
- (b) ``hil``: the GA on the live rig with (at most) as many live evaluations as (a) used;
- (c) ``hybrid_nominal``: the GA on the nominal paper model (not the rig's), its top 3
  re-scored on the live rig;

each with its live evaluations (retries included), wall time (the tuning job's, the rig
already up), the true cost of the picked gains (scored on the rig's own noiseless model), its
gap to the true optimum (and on a noisy rig the same with noise: ``true_cost_with_noise``,
``gap_with_noise``, and in expectation: ``true_cost_expected``, ``gap_expected``; None on a
noiseless rig), and the live runs that went wrong on the rig:

- ``tripped``: live runs that tripped the rig's overcurrent protection (the trip latched on a
  tick of the run's step), and ``aborted``: live runs
  the safety supervisor stopped at an abort limit, both as the tuner counted them
  (``evaluation_counts`` of the job's results document: in ``calibrated`` mode every live run,
  identification experiments and verifications alike); ``outside_trips``: the trips the tuner
  counted outside any run's step (``evaluation_counts['outside_trips']``);
- ``rig_trips``: the trips the rig itself counted during the job, the increase of the
  simulator's ``trips`` (its status on ``/diagnostics``, read from the first status published
  after the job; None when none came within
  :data:`~dcmotor_ros.hil.simstatus.STATUS_TIMEOUT`).  The simulator keeps the
  count over resets, so the trips of no run (between runs, after a ``~/clear_fault``) show
  here, and so do runs that tripped twice.

The rig processes are started once per rig (a motor_sim with the rig's params file, a
pid_controller at its defaults: the paper's gains are the safe gains) in the domain
``--domain-id`` (default: a free one) and the three jobs run in this process through the
tuner's own :class:`~dcmotor_ros.hil.pool.RigPool`.

On a noisy rig the gap that counts is ``gap_expected``: the noise of a real rig never repeats,
so the gains to find are the best in expectation.  The optimum of one realization (``with
noise``) fits that realization's noise: on ``bench/rigs/noisy.yaml`` in the open box, the
optimum of the rig's own model with another seed is 0.8-1.1 % above it, and 0.1-1.1 % above
the expected optimum, where the realization's own optimum is 0.7 % above the expected one.
The expected optimum is computed here on seeds of its own, independently of the tuner's
polish (:func:`dcmotor_ros.hil.calibration.expected_polish`, on the model's seeds).

``--json`` prints ``{"rigs": {NAME: {BOX: {"true_optimum": C, "true_optimum_with_noise": C or
None, "true_optimum_expected": C or None, "bounds": {...}, "identified": {...}, "truth": {...},
"intervals": {PARAMETER: {"status", "ci95", "holds"}},
"methods": {"calibrated" | "hil" | "hybrid_nominal": {"live_evaluations", "retries", "failed",
"wall_s", "true_cost", "gap", "true_cost_with_noise", "gap_with_noise", "true_cost_expected",
"gap_expected", "tripped", "aborted", "outside_trips", "rig_trips", "converged"}}}}}}``.  Times
are printed, never asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
import threading

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from dcmotor_ros.testing.session import join_domain, TunerSession  # noqa: E402

from dcmotor_ros.commands.simulate import load_config  # noqa: E402
from dcmotor_ros.core import config as cfg  # noqa: E402
from dcmotor_ros.core import ga  # noqa: E402
from dcmotor_ros.core.controller import GAIN_NAMES  # noqa: E402
from dcmotor_ros.core.errors import DcMotorError  # noqa: E402
from dcmotor_ros.core.objective import Objective  # noqa: E402
from dcmotor_ros.core.problem import TuningProblem  # noqa: E402
from dcmotor_ros.core.simulate import Scenario  # noqa: E402
from dcmotor_ros.hil import settings as st  # noqa: E402
from dcmotor_ros.hil import supervisor as sv  # noqa: E402
from dcmotor_ros.hil.records import STATUSES  # noqa: E402
from dcmotor_ros.hil.simstatus import SimulatorStatus  # noqa: E402

RIGS = ([os.path.join(ROOT, 'config', 'rigs', f'{n}.yaml') for n in ('paper', 'sticky', 'laggy')]
        + [os.path.join(HERE, 'rigs', f'{n}.yaml') for n in ('light', 'heavy', 'noisy')])
HORIZON = 1.0
#: The opened box, given as ``--bounds`` gives it (so never widened).
OPEN_BOUNDS = {'kp': [0.0, 500.0], 'ki': [0.0, 2000.0], 'kd': [0.0, 50.0], 'wd': [0.1, 1000.0]}
BOXES = {'paper': {}, 'open': {**{f'bounds.{g}': v for g, v in OPEN_BOUNDS.items()},
                               'widen_bounds': False}}
METHODS = ('calibrated', 'hil', 'hybrid_nominal')
#: Noise seeds of a noisy rig's expected cost: 32 realizations, none of them a rig's own (the
#: rig files' ``noise_seed`` is small) or the tuner's model's.
EXPECTED_SEEDS = range(1000, 1032)


def noiseless(plant: cfg.PlantParams) -> cfg.PlantParams:
    """Return ``plant`` with every sensor noise off (the rig's own noiseless model)."""
    quiet = {f.name: 0.0 for f in dataclasses.fields(plant) if f.name.endswith('noise_std')}
    return dataclasses.replace(plant, **quiet)


def true_problem(plant: cfg.PlantParams, ctrl: cfg.ControllerParams,
                 bounds: dict, with_noise: bool = False, objective: str = 'itae',
                 scenario: Scenario | None = None) -> TuningProblem:
    """
    Return the rig's own problem in ``bounds``: noiseless, or ``with_noise`` as the rig runs.

    With noise the objective's oscillation check knows the rig's velocity noise, as the
    calibrated job's knows the identified one (a swing within the noise band is no oscillation).
    """
    spec = Objective.parse(objective)
    if with_noise:
        spec = dataclasses.replace(spec, noise_std=plant.velocity_noise_std)
    return TuningProblem(spec, plant if with_noise else noiseless(plant),
                         scenario or Scenario(horizon=HORIZON), ctrl,
                         {g: tuple(v) for g, v in bounds.items()})


def expected_problem(plant: cfg.PlantParams, ctrl: cfg.ControllerParams,
                     bounds: dict, objective: str = 'itae',
                     scenario: Scenario | None = None) -> TuningProblem:
    """Return the rig's problem in expectation over its noise: the mean over EXPECTED_SEEDS."""
    if plant.noise_seed in EXPECTED_SEEDS:
        raise ValueError(f'noise_seed {plant.noise_seed}: one of the expected cost\'s seeds')
    spec = dataclasses.replace(Objective.parse(objective), aggregate='mean',
                               noise_std=plant.velocity_noise_std)
    return TuningProblem(spec, [dataclasses.replace(plant, noise_seed=s) for s in EXPECTED_SEEDS],
                         scenario or Scenario(horizon=HORIZON), ctrl,
                         {g: tuple(v) for g, v in bounds.items()})


def expected_optimum(problem: TuningProblem, starts: list[np.ndarray]) -> float:
    """
    Return the optimum of the expected cost ``problem``: a long GA, polished by Nelder-Mead.

    The polish starts from the GA's best and from each of ``starts`` (the picked gains, the
    optimum with noise), so the optimum is never above a pick's own polished cost.
    """
    from scipy.optimize import minimize
    best = ga.minimize(problem, ga.make_config('default', population=50, max_generations=150),
                       np.random.default_rng(0))
    costs = [float(best.cost)]
    for x0 in [best.x, *starts]:
        x0 = np.clip(np.asarray(x0, float), problem.lower, problem.upper)
        res = minimize(lambda x: float(problem.evaluate(x[None])[0]), x0, method='Nelder-Mead',
                       bounds=list(zip(problem.lower, problem.upper)),
                       options={'maxfev': 400, 'xatol': 1e-6, 'fatol': 1e-10})
        costs += [float(problem.evaluate(x0[None])[0]), float(res.fun)]
    return min(costs)


def true_optimum(problem: TuningProblem) -> tuple[float, np.ndarray]:
    """Return the best of a long GA and of polished differential evolution on ``problem``."""
    from scipy.optimize import differential_evolution
    best = ga.minimize(problem, ga.make_config('default', population=50, max_generations=150),
                       np.random.default_rng(0))
    de = differential_evolution(lambda X: problem.evaluate(np.atleast_2d(X.T)),
                                list(zip(problem.lower, problem.upper)), popsize=15,
                                maxiter=300, tol=1e-10, seed=0, polish=False, vectorized=True)
    de_cost = float(problem.evaluate(de.x[None])[0])
    return (de_cost, de.x) if de_cost < best.cost else (float(best.cost), best.x)


def intervals(doc: dict, truth: dict) -> dict:
    """
    Return ``parameter -> {status, ci95, holds}`` of a calibrated job's identification.

    ``holds``: whether the 95 % interval holds the rig's true value (None without an interval:
    a parameter flagged at a bound or not identifiable, or one the rig file does not give).
    """
    out = {}
    for k, u in (doc.get('identified_uncertainty') or {}).items():
        lo, hi = (math.nan, math.nan) if u.get('ci95') is None else \
            (math.nan if v is None else float(v) for v in u['ci95'])
        holds = None if k not in truth or not (math.isfinite(lo) and math.isfinite(hi)) \
            else bool(lo <= truth[k] <= hi)
        out[k] = {'status': u.get('status'), 'holds': holds,
                  'ci95': [lo, hi] if math.isfinite(lo) and math.isfinite(hi) else None}
    return out


def pool_of(session: TunerSession, ns: str, stop: threading.Event):
    from dcmotor_ros.hil.pool import RigPool
    from dcmotor_ros.hil.runner import RigRunner
    runner = RigRunner(session.node, session.rec, ns, '/motor_sim', '/pid_controller',
                       Scenario(horizon=HORIZON), Objective.parse('itae'), wait_timeout=120,
                       stop=stop, log=lambda t: None)
    runner.wait_ready()
    return RigPool([runner], max_retries=3, stop=stop, log=lambda t: None)


def run_job(pool, out: str, plant: cfg.PlantParams | None, ctrl: cfg.ControllerParams,
            **values) -> dict:
    """Run one tuning job on the live pool; return its results document."""
    from dcmotor_ros.hil.tuning import TuningJob
    s = st.from_mapping({'horizon': HORIZON, 'output_dir': out, 'rigs': pool.rigs, **values})
    return TuningJob(s, pool, plant=plant, controller=ctrl).run()


def live_count(doc: dict) -> int:
    """Return the live runs of a job (retries included)."""
    if doc['mode'] == 'calibrated':
        return int(doc['live_evaluations']['total'])
    c = doc['evaluation_counts']
    return int(sum(c[s] for s in STATUSES) + c['retries'])


def bench_rig(session: TunerSession, rig: str, env: dict, logs: str, work: str,
              boxes: list[str], methods: list[str]) -> dict:
    """Run the jobs of one rig, box by box; return ``box -> figures``."""
    name = os.path.splitext(os.path.basename(rig))[0]
    plant, ctrl = load_config([rig])
    ns = f'/bc_{name}'
    stop = threading.Event()
    system = sv.Supervisor(env, logs, max_restarts=0, log=lambda t: None)
    system.start_rig(ns, True, sim_params=os.path.abspath(rig))
    pool = None
    trips = SimulatorStatus(session.rec, f'{ns}/motor_sim')
    out = {}
    try:
        pool = pool_of(session, ns, stop)
        for box in boxes:
            docs, rig_trips = {}, {}
            before = trips.trips()

            def job(method: str, doc: dict) -> None:
                nonlocal before
                docs[method] = doc
                after = trips.trips()
                rig_trips[method] = None if None in (before, after) else after - before
                before = after

            where = os.path.join(work, name, box)
            job('calibrated', run_job(pool, os.path.join(where, 'calibrated'), None, ctrl,
                                      mode='calibrated', **BOXES[box]))
            n = live_count(docs['calibrated'])
            bounds = docs['calibrated']['bounds_used']
            fixed = {**{f'bounds.{g}': v for g, v in bounds.items()}, 'widen_bounds': False}
            if 'hil' in methods:
                population = 4 if n < 16 else 8
                job('hil', run_job(pool, os.path.join(where, 'hil'), None, ctrl, mode='hil',
                                   population_size=population,
                                   max_generations=max(1, n // population), **fixed))
            if 'hybrid_nominal' in methods:
                job('hybrid_nominal', run_job(pool, os.path.join(where, 'hybrid'),
                                              cfg.PlantParams(), ctrl, mode='hybrid', **fixed))
            problem = true_problem(plant, ctrl, bounds)
            optimum, x = true_optimum(problem)
            picks = {m: np.array([doc['gains'][g] for g in GAIN_NAMES])
                     for m, doc in docs.items()}
            noisy = expected = optimum_noisy = optimum_expected = None
            if noiseless(plant) != plant:
                noisy = true_problem(plant, ctrl, bounds, True)
                expected = expected_problem(plant, ctrl, bounds)
                optimum_noisy, x_noisy = true_optimum(noisy)
                optimum_expected = expected_optimum(expected, [x_noisy, *picks.values()])
            figures = {}
            for method, doc in docs.items():
                gains = picks[method]
                cost = float(problem.evaluate(gains[None])[0])
                cost_noisy, cost_expected = ((None, None) if noisy is None else
                                             (float(noisy.evaluate(gains[None])[0]),
                                              float(expected.evaluate(gains[None])[0])))
                counts = doc['evaluation_counts']
                figures[method] = {
                    'live_evaluations': live_count(doc), 'retries': int(counts['retries']),
                    'failed': int(counts['failed']), 'wall_s': doc['job_wall_time_s'],
                    'true_cost': cost, 'gap': cost / optimum - 1.0,
                    'true_cost_with_noise': cost_noisy,
                    'gap_with_noise': None if noisy is None else cost_noisy / optimum_noisy - 1,
                    'true_cost_expected': cost_expected,
                    'gap_expected': None if noisy is None else
                    cost_expected / optimum_expected - 1,
                    'tripped': int(counts['tripped']), 'aborted': int(counts['aborted']),
                    'outside_trips': int(counts.get('outside_trips', 0)),
                    'rig_trips': rig_trips[method], 'gains': doc['gains'],
                    'converged': doc.get('converged')}
            ident = docs['calibrated'].get('identified') or {}
            truth = {k: getattr(plant, k) for k in ident if hasattr(plant, k)}
            out[box] = {'true_optimum': optimum, 'true_optimum_with_noise': optimum_noisy,
                        'true_optimum_expected': optimum_expected,
                        'true_optimum_gains': dict(zip(GAIN_NAMES, x.tolist())),
                        'bounds': bounds, 'bounds_widened': docs['calibrated']['bounds_widened'],
                        'methods': figures, 'identified': ident, 'truth': truth,
                        'intervals': intervals(docs['calibrated'], truth)}
    finally:
        trips.close()
        if pool is not None:
            pool.close()
        system.stop()
    return out


def score(results: str, rig: str) -> dict:
    """
    Score the gains of a tuning run's ``results.json`` on the rig's truth: ``--score``.

    The rig's true optimum in the bounds the run ended with (``bounds_used``, else its
    settings' bounds), for the run's objective, setpoint and horizon; on a noisy rig also the
    expected optimum.  What ``make demo`` leaves in ``out/demo/results.json``, scored against
    ``config/rigs/sticky.yaml``, says how far it ended from the rig's optimum.
    """
    try:
        with open(results, encoding='utf-8') as f:
            doc = json.load(f)
        gains = np.array([float(doc['gains'][g]) for g in GAIN_NAMES])
        settings = doc['settings']
        bounds = doc.get('bounds_used') or settings['bounds']
        scenario = Scenario(setpoint=float(settings['setpoint']),
                            horizon=float(settings['horizon']))
        objective = str(doc['objective'])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f'bench_calibrated: --score {results}: not a tuning run\'s results '
                         f'({type(exc).__name__}: {exc})') from None
    plant, ctrl = load_config([rig])
    problem = true_problem(plant, ctrl, bounds, objective=objective, scenario=scenario)
    optimum, x = true_optimum(problem)
    cost = float(problem.evaluate(gains[None])[0])
    out = {'results': results, 'rig': rig, 'bounds': bounds, 'gains': doc['gains'],
           'true_optimum': optimum, 'true_optimum_gains': dict(zip(GAIN_NAMES, x.tolist())),
           'true_cost': cost, 'gap': cost / optimum - 1.0,
           'true_optimum_expected': None, 'true_cost_expected': None, 'gap_expected': None}
    if noiseless(plant) != plant:
        expected = expected_problem(plant, ctrl, bounds, objective, scenario)
        optimum_expected = expected_optimum(expected, [x, gains])
        cost_expected = float(expected.evaluate(gains[None])[0])
        out.update(true_optimum_expected=optimum_expected, true_cost_expected=cost_expected,
                   gap_expected=cost_expected / optimum_expected - 1.0)
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its table."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--rig', action='append', metavar='FILE',
                   help='a motor_sim params file (repeatable; default: paper, sticky, laggy)')
    p.add_argument('--domain-id', type=int, metavar='ID',
                   help='ROS domain of the rigs and this process (default: a free one)')
    p.add_argument('--box', action='append', choices=sorted(BOXES),
                   help='the bounds: paper (the defaults) and/or open (default: both)')
    p.add_argument('--methods', default=','.join(METHODS),
                   help=f'comma-separated, calibrated first (default: {",".join(METHODS)})')
    p.add_argument('--score', metavar='RESULTS',
                   help='no tuning: score the gains of a results.json (e.g. out/demo/results.json'
                   ') against the true optimum of the one --rig, in the bounds that run used')
    args = p.parse_args(argv)
    if args.score:
        if len(args.rig or ()) != 1:
            p.error('--score needs exactly one --rig: the rig the run tuned')
        res = score(args.score, args.rig[0])
        if args.json:
            print(json.dumps(res, indent=1))
            return 0
        used = ', '.join(f'{g} {lo:g}..{hi:g}' for g, (lo, hi) in res['bounds'].items())
        print(f'{res["results"]} on {res["rig"]}, bounds {used}:')
        print(f'  gains {res["gains"]}: true cost {res["true_cost"]:.6g}, true optimum '
              f'{res["true_optimum"]:.6g} at {res["true_optimum_gains"]}: gap '
              f'{100 * res["gap"]:.3g} %')
        if res['gap_expected'] is not None:
            print(f'  in expectation over the rig\'s noise: {res["true_cost_expected"]:.6g} '
                  f'against {res["true_optimum_expected"]:.6g}: gap '
                  f'{100 * res["gap_expected"]:.3g} %')
        return 0
    env, logs = join_domain(args.domain_id, 'bench_calibrated')
    figures: dict = {'rigs': {}, 'horizon_s': HORIZON, 'cores': os.cpu_count(),
                     'domain_id': int(env['ROS_DOMAIN_ID'])}
    session = TunerSession('bench_calibrated')
    try:
        with tempfile.TemporaryDirectory(prefix='bench_calibrated_') as work:
            for rig in args.rig or RIGS:
                name = os.path.splitext(os.path.basename(rig))[0]
                try:
                    figures['rigs'][name] = bench_rig(session, rig, env, logs, work,
                                                      args.box or list(BOXES),
                                                      args.methods.split(','))
                except DcMotorError as exc:  # one rig's failure is a figure, not the end
                    figures['rigs'][name] = {'error': str(exc)}
                if not args.json:
                    print(f'{name}: done', file=sys.stderr)
    finally:
        session.close()
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    print('| rig | box | true optimum | method | live runs | retries | failed | wall s | '
          'true cost | gap % | gap with noise % | gap expected % | tripped | aborted | '
          'trips outside runs | rig trips |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|')
    for name, res in figures['rigs'].items():
        if 'error' in res:
            print(f'| {name} | | | failed: {res["error"]} | | | | | | | | | | | | |')
            continue
        for box, b in res.items():
            for method, m in b['methods'].items():
                rig = 'n/a' if m['rig_trips'] is None else m['rig_trips']
                with_noise, expected = ('-' if m[k] is None else f'{100 * m[k]:.3g}'
                                        for k in ('gap_with_noise', 'gap_expected'))
                print(f'| {name} | {box} | {b["true_optimum"]:.6g} | {method} | '
                      f'{m["live_evaluations"]} | {m["retries"]} | {m["failed"]} | '
                      f'{m["wall_s"]:.1f} | {m["true_cost"]:.6g} | {100 * m["gap"]:.3g} | '
                      f'{with_noise} | {expected} | '
                      f'{m["tripped"]} | {m["aborted"]} | {m["outside_trips"]} | {rig} |')
    print()
    print('| rig | box | bounds used | parameter | identified | truth | error % | status | '
          '95 % interval holds the truth |')
    print('|---|---|---|---|---|---|---|---|---|')
    for name, res in figures['rigs'].items():
        for box, b in ({} if 'error' in res else res).items():
            used = ', '.join(f'{g} {lo:g}..{hi:g}' for g, (lo, hi) in b['bounds'].items())
            for k, v in b['identified'].items():
                truth = b['truth'].get(k)
                err = ('' if truth in (None, 0) else f'{100 * (v / truth - 1):.3g}')
                iv = b['intervals'].get(k, {})
                holds = {None: '-', True: 'yes', False: 'NO'}[iv.get('holds')]
                print(f'| {name} | {box} | {used} | {k} | {v:.5g} | {truth} | {err} | '
                      f'{iv.get("status", "-")} | {holds} |')
    return 0


if __name__ == '__main__':
    try:
        with sv.handle_signals():  # SIGTERM too unwinds the finally blocks (temporary files, rigs)
            code = main()
    except sv.Signalled as exc:
        code = sv.exit_code(exc)
    sys.exit(code)
