# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Benchmark of the ga_tuner's scorers: live HIL evaluations per second and the model's.

    python bench/bench_tuner.py [--json] [--evaluations 8] [--horizon 1.0]

Brings up 1 and then 2 rigs (``motor_sim`` + ``pid_controller`` processes) in an isolated
localhost-only domain, in lockstep and in real time, and scores the same population of
``--evaluations`` gain sets (random in the paper's bounds, seed 0) through
:class:`~dcmotor_ros.hil.pool.RigPool` -- exactly the tuner's path: verify, one atomic set of
the four gains, rest, step, record, score.  Then the in-process batch model scores a population
of 50 repeatedly.  Reported, all measured in this run:

- HIL evaluations per second, lockstep and real time, 1 and 2 rigs, and the 2-rig speed-up;
- model-mode evaluations per second;
- the cost gap between the live and the model score of the same gains (median and max of
  |live - model| / model), per simulator mode.

``--json`` prints ``hil_evals_per_s_lockstep``, ``hil_evals_per_s_realtime`` (1 rig),
``rig_speedup_2`` (lockstep), ``model_evals_per_s`` and the rest of the figures.  Wall times
are printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from dcmotor_ros.core.config import PlantParams  # noqa: E402
from dcmotor_ros.core.objective import Objective  # noqa: E402
from dcmotor_ros.core.problem import PAPER_BOUNDS, TuningProblem  # noqa: E402
from dcmotor_ros.core.simulate import Scenario  # noqa: E402
from dcmotor_ros.hil import supervisor as sv  # noqa: E402
from dcmotor_ros.testing.session import join_domain, TunerSession  # noqa: E402


def population(n: int, seed: int = 0) -> np.ndarray:
    """Return ``n`` gain sets drawn uniformly in the paper's bounds."""
    lo = np.array([PAPER_BOUNDS[g][0] for g in ('kp', 'ki', 'kd', 'wd')])
    hi = np.array([PAPER_BOUNDS[g][1] for g in ('kp', 'ki', 'kd', 'wd')])
    return lo + np.random.default_rng(seed).random((n, 4)) * (hi - lo)


def model_rate(horizon: float, seconds: float = 3.0) -> float:
    """Model-mode evaluations per second (populations of 50, one batch call each)."""
    problem = TuningProblem(Objective.parse('itae'), PlantParams(), Scenario(horizon=horizon))
    X = population(50, 1)
    problem.evaluate(X)  # compile / warm the cache
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        problem.evaluate(X)
        n += X.shape[0]
    return n / (time.perf_counter() - t0)


def hil_rate(session: TunerSession, env: dict, logs: str, rigs: int, lockstep: bool,
             X: np.ndarray, horizon: float, tag: str) -> dict:
    """Score ``X`` on ``rigs`` fresh rigs; return evals/s and the live-vs-model gaps."""
    from dcmotor_ros.core.simulate import simulate
    from dcmotor_ros.hil.pool import RigPool
    from dcmotor_ros.hil.runner import RigRunner
    objective = Objective.parse('itae')
    scenario = Scenario(horizon=horizon)
    names = [f'/{tag}{i}' for i in range(rigs)]
    system = sv.Supervisor(env, logs, max_restarts=0, log=lambda t: None)
    runners = []
    try:
        for ns in names:
            system.start_rig(ns, lockstep)
        for ns in names:
            runners.append(RigRunner(session.node, session.rec, ns, '/motor_sim',
                                     '/pid_controller', scenario, objective, wait_timeout=120,
                                     log=lambda t: None))
        for r in runners:
            r.wait_ready()
        pool = RigPool(runners, max_retries=3, stop=threading.Event(), log=lambda t: None)
        pool.evaluate(X[:rigs], -1, None)  # warm-up: one evaluation per rig
        t0 = time.perf_counter()
        out = pool.evaluate(X, 0, None)
        wall = time.perf_counter() - t0
    finally:
        for r in runners:
            r.close()
        system.stop()
    model = objective.score_response(simulate(PlantParams(), None, X, scenario))
    live = np.array([ev.cost for ev, _ in out])
    ok = np.array([ev.valid for ev, _ in out]) & (model < 1e6)
    gap = np.abs(live[ok] - model[ok]) / model[ok]
    return {'evals_per_s': X.shape[0] / wall, 'wall_s': wall,
            'retries': int(sum(ev.attempts - 1 for ev, _ in out)),
            'valid': int(sum(ev.valid for ev, _ in out)),
            'gap_median': float(np.median(gap)) if gap.size else None,
            'gap_max': float(np.max(gap)) if gap.size else None}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--evaluations', type=int, default=8, help='gain sets per measurement')
    p.add_argument('--horizon', type=float, default=1.0, help='recorded time per evaluation')
    args = p.parse_args(argv)
    env, logs = join_domain(None, 'bench_tuner')
    X = population(args.evaluations)
    figures: dict = {'domain_id': int(env['ROS_DOMAIN_ID']), 'evaluations': args.evaluations,
                     'horizon_s': args.horizon, 'cores': os.cpu_count()}
    figures['model_evals_per_s'] = model_rate(args.horizon)
    session = TunerSession('bench_tuner')
    try:
        for mode, lockstep in (('lockstep', True), ('realtime', False)):
            for rigs in (1, 2):
                tag = f'{mode[:2]}{rigs}r'
                res = hil_rate(session, env, logs, rigs, lockstep, X, args.horizon, tag)
                figures[f'{mode}_{rigs}_rig'] = res
                if not args.json:
                    print(f'{mode:9} {rigs} rig(s): {res["evals_per_s"]:6.2f} evals/s '
                          f'({res["wall_s"]:.1f} s for {args.evaluations}), {res["retries"]} '
                          f'retries, live vs model gap median {res["gap_median"]:.2e} max '
                          f'{res["gap_max"]:.2e}', file=sys.stderr)
    finally:
        session.close()
    ls1, ls2 = figures['lockstep_1_rig'], figures['lockstep_2_rig']
    rt1, rt2 = figures['realtime_1_rig'], figures['realtime_2_rig']
    figures.update({
        'hil_evals_per_s_lockstep': ls1['evals_per_s'],
        'hil_evals_per_s_realtime': rt1['evals_per_s'],
        'rig_speedup_2': ls2['evals_per_s'] / ls1['evals_per_s'],
        'rig_speedup_2_realtime': rt2['evals_per_s'] / rt1['evals_per_s'],
        'model_over_hil_lockstep': figures['model_evals_per_s'] / ls1['evals_per_s'],
        'gap_lockstep_max': ls1['gap_max'], 'gap_realtime_median': rt1['gap_median'],
    })
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    print(f'model mode             {figures["model_evals_per_s"]:10.1f} evals/s '
          f'({args.horizon:g} s horizon, populations of 50)')
    print(f'HIL lockstep, 1 rig    {ls1["evals_per_s"]:10.2f} evals/s')
    print(f'HIL lockstep, 2 rigs   {ls2["evals_per_s"]:10.2f} evals/s (speed-up '
          f'{figures["rig_speedup_2"]:.2f} on {os.cpu_count()} cores)')
    print(f'HIL real time, 1 rig   {rt1["evals_per_s"]:10.2f} evals/s')
    print(f'HIL real time, 2 rigs  {rt2["evals_per_s"]:10.2f} evals/s (speed-up '
          f'{figures["rig_speedup_2_realtime"]:.2f})')
    print(f'live vs model cost gap, same gains: lockstep max {ls1["gap_max"]:.2e}, real time '
          f'median {rt1["gap_median"]:.2e} (max {rt1["gap_max"]:.2e})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
