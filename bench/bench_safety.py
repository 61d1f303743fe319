# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Whether the drive stays within its current limit, whatever the gains, on the model and live.

(a) Model: peak ``|i_a|`` (true current, at the samples) / the controller's ``current_limit`` on
the paper's step (36.652 rad/s, 2 s) for ``--samples`` random gain sets (seeded) in the paper's
bounds and in :data:`OPENED` bounds, at 0, 1 and 2 ticks of ``command_delay`` (1 tick: what the
real-time loop adds), on the paper's plant, the rigs of ``config/rigs`` (delay replaced) and the
paper's plant with the controller as (b) runs it (``model@270A``: limit and slew rate lowered).
(b) Live: a ``hil`` GA in the opened bounds, first lockstep, then real time with ``--load`` CPU
hogs beside it and the real-time rig's nodes at ``--rt-priority`` (SCHED_FIFO 50, memory locked, by
default: docs/nodes.md, Real-time scheduling), each on a fresh rig: the paper's drive whose bridge
trips at 1.3 x ``--abort-current`` after 1 ms (:func:`write_rig`), its pid_controller at its
defaults.  An ``--abort-current`` below the controller's 523 A limit lowers that limit to 0.9 x it
for the run; ``--abort-velocity`` (default 1.2 x setpoint) lets a share of random gain sets abort
on overshoot.  Per run: valid and aborted evaluations, the rig's own trips (the increase of its
``trips`` on /diagnostics over the job) and the abort latency ``safe_tick - breach_tick``, ticks
from the breach sample to the first tick the rig ran a safe-state command (aborts without a
recorded ``safe_tick`` are counted as ``latency_unrecorded``) and the simulator's stalls beyond
its catch-up (``sim_overruns``, ``sim_dropped_ticks``: the simulated plant waited).
Goals: peak <= 1.05 x current_limit at 0 and 1 tick; 0 rig trips in every run; latency <= 1
tick in lockstep, <= 3 ticks at p99 in real time under load; >= 1 valid evaluation per run.

Usage: ``python bench/bench_safety.py [--json] [--no-live] [--samples N] [--seed S]
[--population N] [--generations N] [--horizon S] [--abort-current A] [--abort-velocity V]
[--load N] [--rt-priority P] [--cpu LIST] [--[no-]lock-memory] [--domain-id ID]``.
``--json`` prints one object: ``peak_ratio`` (delay in ticks ->
the largest ratio), ``by_bounds``, ``by_plant``, ``worst`` (the worst gain set per bounds and
delay) and ``runs`` (one entry per run of (b)).  Benchmarks print figures; they never assert.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import tempfile
import threading

import numpy as np
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from dcmotor_ros.commands._args import scheduling_overrides, setting  # noqa: E402
from dcmotor_ros.commands.simulate import load_config  # noqa: E402
from dcmotor_ros.core.config import SchedulingParams  # noqa: E402
from dcmotor_ros.core.config import ControllerParams, PlantParams, replace  # noqa: E402
from dcmotor_ros.core.errors import DcMotorError  # noqa: E402
from dcmotor_ros.core.problem import PAPER_BOUNDS  # noqa: E402
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Scenario, simulate  # noqa: E402
from dcmotor_ros.hil import settings as st  # noqa: E402
from dcmotor_ros.hil import supervisor as sv  # noqa: E402

RIGS = os.path.join(HERE, os.pardir, 'config', 'rigs')
OPENED = {'kp': (0.0, 500.0), 'ki': (0.0, 2000.0), 'kd': (0.0, 50.0), 'wd': (0.1, 1000.0)}
BOUNDS = {'paper': PAPER_BOUNDS, 'opened': OPENED}
DELAYS = (0, 1, 2)
#: The rig's bridge trips above this share of abort_current, after TRIP_TIME s.
TRIP_SHARE, TRIP_TIME = 1.3, 0.001
#: A CPU hog that ends with its parent (the benchmark), however the benchmark ends.
HOG = 'import os\nparent = os.getppid()\nwhile os.getppid() == parent:\n    pass\n'


def random_gains(bounds: dict, n: int, rng: np.random.Generator) -> np.ndarray:
    """Return n gain vectors uniform in ``bounds``; shape (n, 4)."""
    lo = np.array([bounds[g][0] for g in ('kp', 'ki', 'kd', 'wd')])
    hi = np.array([bounds[g][1] for g in ('kp', 'ki', 'kd', 'wd')])
    return lo + (hi - lo) * rng.random((n, 4))


def plants(abort_current: float = 0.0) -> dict[str, tuple[PlantParams, ControllerParams]]:
    """
    Return the paper's plant and every shipped rig, read with the project's config reader.

    With an ``abort_current`` that lowers the controller's limit, also the paper's plant with
    the controller as a run of (b) sets it (``model@<limit>A``: limit and slew rate lowered).
    """
    from dcmotor_ros.hil.safety import run_limit_parameters
    out = {'model': (PlantParams(), ControllerParams())}
    c = ControllerParams()
    lowered = run_limit_parameters(abort_current, c.current_limit, c.current_slew_rate)
    if lowered:
        out[f'model@{lowered["current_limit"]:g}A'] = (PlantParams(), replace(c, **lowered))
    for path in sorted(glob.glob(os.path.join(RIGS, '*.yaml'))):
        out[os.path.splitext(os.path.basename(path))[0]] = load_config([path])
    return out


def peak_ratios(plant: PlantParams, ctrl: ControllerParams, gains: np.ndarray) -> np.ndarray:
    """Return peak |i_a| / current_limit of each gain set on the paper's step; shape (n,)."""
    resp = simulate(plant, ctrl, gains, Scenario())
    return resp.current_peak / ctrl.current_limit


def model_rows(samples: int, seed: int, abort_current: float = 0.0) -> list[dict]:
    """Return part (a): one row per plant, bounds set and delay."""
    rng = np.random.default_rng(seed)
    sets = {name: random_gains(b, samples, rng) for name, b in BOUNDS.items()}
    rows = []
    for plant_name, (plant, ctrl) in plants(abort_current).items():
        for bounds_name, gains in sets.items():
            for d in DELAYS:
                r = peak_ratios(replace(plant, command_delay=d), ctrl, gains)
                i = int(np.argmax(r))
                rows.append({'plant': plant_name, 'bounds': bounds_name, 'delay': d,
                             'max': float(r[i]), 'p99': float(np.quantile(r, 0.99)),
                             'over_1_05': int(np.sum(r > 1.05)), 'gains': gains[i].tolist()})
    return rows


def write_rig(path: str, abort_current: float) -> str:
    """Write the live rig's motor_sim parameters (the paper's drive with a bridge trip)."""
    with open(os.path.join(RIGS, 'paper.yaml'), encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    doc['/**/motor_sim']['ros__parameters'].update(
        overcurrent_trip=TRIP_SHARE * abort_current, overcurrent_trip_time=TRIP_TIME)
    with open(path, 'w', encoding='utf-8') as fh:
        yaml.safe_dump(doc, fh)
    return path


def aborts(bags: list[str]) -> dict:
    """Return the aborted evaluations of ``bags``: latencies (ticks), unrecorded, by signal."""
    from dcmotor_ros.hil.bag import read_evaluations
    aborted = [ev for bag in bags for ev in read_evaluations(bag) if ev.status == 'aborted']
    ticks = [ev.safe_tick - ev.breach_tick for ev in aborted if ev.safe_tick != -1]
    out = {f'abort_latency_ticks_{k}': (float(f(ticks)) if ticks else None)
           for k, f in (('median', np.median), ('p99', lambda x: np.quantile(x, 0.99)),
                        ('max', np.max))}
    out['latency_unrecorded'] = len(aborted) - len(ticks)
    out['aborted_on'] = {s: sum(ev.reason.startswith(f'motor/{s}') for ev in aborted)
                         for s in ('current', 'velocity')}
    return out


def live_run(session, env: dict, logs: str, work: str, lockstep: bool, load: int,
             args: argparse.Namespace) -> dict:
    """Run one GA of part (b) on a fresh rig; return its figures."""
    from dcmotor_ros.hil.pool import RigPool
    from dcmotor_ros.hil.runner import RigRunner
    from dcmotor_ros.hil.records import STATUSES
    from dcmotor_ros.hil.safety import Safety, run_current_limit
    from dcmotor_ros.hil.tuning import TuningJob
    from dcmotor_ros.hil.simstatus import SimulatorStatus
    mode = 'lockstep' if lockstep else 'realtime'
    ns = f'/bs_{mode}'
    s = st.from_mapping({
        'mode': 'hil', 'population_size': args.population, 'max_generations': args.generations,
        'horizon': args.horizon, 'abort_current': args.abort_current,
        'abort_velocity': args.abort_velocity, 'seed': args.seed, 'rigs': [ns],
        'output_dir': os.path.join(work, mode),
        **{f'bounds.{g}': list(v) for g, v in OPENED.items()}})
    rig = write_rig(os.path.join(work, 'rig.yaml'), args.abort_current)
    # The real-time rig runs as a HIL rig should on a shared machine: its scheduling
    # (docs/nodes.md, Real-time scheduling); lockstep never takes a priority.
    scheduling = {} if lockstep else scheduling_overrides(args, real_time=True)
    figures = {'mode': mode, 'load': load, 'scheduling': scheduling}
    stop = threading.Event()
    system = sv.Supervisor(env, logs, max_restarts=0, log=lambda t: None)
    hogs = sv.Supervisor(env, None, max_restarts=0, log=lambda t: None)
    runner = None
    trips = SimulatorStatus(session.rec, f'{ns}/motor_sim')
    try:
        system.start_rig(ns, lockstep, sim_params=rig, scheduling=scheduling)
        runner = RigRunner(session.node, session.rec, ns, s.simulator, s.controller,
                           Scenario(setpoint=s.setpoint, horizon=s.horizon), s.objective(),
                           wait_timeout=120, stop=stop, log=lambda t: None,
                           safety=Safety.from_settings(s))
        runner.wait_ready()
        pool = RigPool([runner], s.max_retries, stop, lambda t: None)
        for k in range(load):
            hogs.start(f'hog {k}', [sys.executable, '-c', HOG])
        before = trips.trips(timeout=60)
        ctrl = load_config([rig])[1]
        try:
            TuningJob(s, pool, controller=ctrl).run()
        except DcMotorError as exc:  # e.g. no valid evaluation: results.json says the rest
            figures['error'] = str(exc)
        after = trips.trips(timeout=60)
        # The simulator's stalls beyond its catch-up over the run (docs/nodes.md, real time).
        stalls = {k: int(trips.latest().get('values', {}).get(k, 0))
                  for k in ('overruns', 'dropped_ticks')}
    except DcMotorError as exc:  # the rig did not come up: the run's only figure
        return {**figures, 'error': str(exc)}
    finally:
        hogs.stop()
        trips.close()
        if runner is not None:
            runner.close()
        system.stop()
    try:
        with open(os.path.join(s.output_dir, 'results.json'), encoding='utf-8') as fh:
            doc = json.load(fh)
    except OSError:
        return figures
    counts = doc['evaluation_counts']
    return {**figures, 'evaluations': sum(int(counts[k]) for k in STATUSES),
            'valid': int(counts['valid']), 'aborted': int(counts['aborted']),
            'tripped': int(counts['tripped']), 'failed': int(counts['failed']),
            'outside_trips': int(counts.get('outside_trips', 0)),
            'rig_trips': None if None in (before, after) else after - before,
            'sim_overruns': stalls['overruns'], 'sim_dropped_ticks': stalls['dropped_ticks'],
            **aborts(doc['bags']),
            'current_limit': run_current_limit(s.abort_current, ctrl.current_limit),
            'wall_s': doc['job_wall_time_s']}


def live_runs(args: argparse.Namespace) -> list[dict]:
    """Run part (b): the lockstep GA, then the real-time GA beside ``--load`` CPU hogs."""
    from dcmotor_ros.testing.session import join_domain, TunerSession
    env, logs = join_domain(args.domain_id, 'bench_safety')
    session = TunerSession('bench_safety')
    try:
        with tempfile.TemporaryDirectory(prefix='bench_safety_') as work:
            return [live_run(session, env, logs, work, lockstep, load, args)
                    for lockstep, load in ((True, 0), (False, args.load))]
    finally:
        session.close()


def largest(rows: list[dict], **match) -> dict:
    """Return ``delay -> the largest ratio`` of the rows that match."""
    return {str(d): max(x['max'] for x in rows if x['delay'] == d and
                        all(x[k] == v for k, v in match.items())) for d in DELAYS}


def print_tables(rows: list[dict], runs: list[dict], args: argparse.Namespace) -> None:
    """Print the human tables of both parts."""
    print(f'(a) peak |i_a| / current_limit, paper step, {args.samples} gain sets per bounds set '
          f'(seed {args.seed})')
    print(f'{"plant":8s} {"bounds":7s} {"delay":>5s} {"max":>7s} {"p99":>7s} {">1.05":>6s}  '
          'worst gains (kp, ki, kd, wd)')
    for x in rows:
        g = ', '.join(f'{v:.4g}' for v in x['gains'])
        print(f'{x["plant"]:8s} {x["bounds"]:7s} {x["delay"]:5d} {x["max"]:7.3f} '
              f'{x["p99"]:7.3f} {x["over_1_05"]:6d}  {g}')
    print('largest ratio by delay:', ', '.join(f'{d} ticks {v:.3f}'
                                               for d, v in largest(rows).items()))
    if not runs:
        return
    print(f'\n(b) live hil GA, opened bounds, population {args.population} x {args.generations} '
          f'generations, horizon {args.horizon:g} s, abort_current {args.abort_current:g} A, '
          f'abort_velocity {args.abort_velocity:g} rad/s, bridge trip '
          f'{TRIP_SHARE * args.abort_current:g} A for {TRIP_TIME * 1e3:g} ms')

    def cell(v) -> str:
        return 'n/a' if v is None else f'{v:g}'

    print(f'{"mode":9s} {"load":>4s} {"evals":>5s} {"valid":>5s} {"abort":>5s} {"trip":>4s} '
          f'{"I/v":>5s} {"outside":>7s} {"rig trips":>9s} {"lat med":>7s} {"lat p99":>7s} '
          f'{"lat max":>7s} {"unrec":>5s} {"stalls":>6s} {"wall s":>7s}')
    for r in runs:
        if 'valid' not in r:
            print(f'{r["mode"]:9s} {r["load"]:4d} failed: {r["error"]}')
            continue
        if r.get('scheduling'):
            said = ', '.join(f'{k} {v}' for k, v in r['scheduling'].items())
            print(f'  the rig\'s nodes: {said}')
        print(f'{r["mode"]:9s} {r["load"]:4d} {r["evaluations"]:5d} {r["valid"]:5d} '
              f'{r["aborted"]:5d} {r["tripped"]:4d} '
              f'{r["aborted_on"]["current"]:>2d}/{r["aborted_on"]["velocity"]:<2d} '
              f'{r["outside_trips"]:7d} {cell(r["rig_trips"]):>9s} '
              f'{cell(r["abort_latency_ticks_median"]):>7s} '
              f'{cell(r["abort_latency_ticks_p99"]):>7s} '
              f'{cell(r["abort_latency_ticks_max"]):>7s} {r["latency_unrecorded"]:5d} '
              f'{r["sim_overruns"]:6d} {r["wall_s"]:7.1f}' +
              (f'  ({r["error"]})' if 'error' in r else ''))


def main(argv=None) -> int:
    """Run the benchmark and print its tables, or one JSON object with ``--json``."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    ap.add_argument('--samples', type=int, default=500, help='(a): gain sets per bounds set')
    ap.add_argument('--seed', type=int, default=2026, help='(a) gain sets and (b) GA seed')
    ap.add_argument('--no-live', action='store_true', help='part (a) only')
    ap.add_argument('--population', type=int, default=12, help='(b): GA population')
    ap.add_argument('--generations', type=int, default=4, help='(b): GA generations')
    ap.add_argument('--horizon', type=float, default=1.0, help='(b): step horizon, s')
    ap.add_argument('--abort-current', type=float, default=300.0,
                    help='(b): abort limit, A (the bridge trips at 1.3 x it)')
    ap.add_argument('--abort-velocity', type=float, default=1.2 * DEFAULT_SETPOINT,
                    help='(b): abort limit, rad/s (default 1.2 x setpoint)')
    ap.add_argument('--load', type=int, default=2, help='(b): CPU hogs beside the real-time run')
    ap.add_argument('--rt-priority', type=setting(SchedulingParams, 'realtime_priority'),
                    default=50, metavar='P',
                    help='(b): SCHED_FIFO priority of the real-time rig\'s nodes (0: normal '
                    'scheduling; default 50)')
    ap.add_argument('--cpu', type=setting(SchedulingParams, 'cpu_affinity'), default='',
                    metavar='LIST', help='(b): cores of the real-time rig\'s nodes')
    ap.add_argument('--lock-memory', action=argparse.BooleanOptionalAction, default=True,
                    help='(b): lock the real-time rig\'s memory (default: yes)')
    ap.add_argument('--domain-id', type=int, metavar='ID',
                    help='(b): ROS domain of the rigs and this process (default: a free one)')
    args = ap.parse_args(argv)

    try:
        with sv.handle_signals():  # a stop signal unwinds the finally blocks of (b)
            rows = model_rows(args.samples, args.seed, args.abort_current)
            runs = [] if args.no_live else live_runs(args)
    except sv.Signalled as exc:
        return sv.exit_code(exc)
    if args.json:
        worst = {b: {str(d): max((x for x in rows if x['bounds'] == b and x['delay'] == d),
                                 key=lambda x: x['max']) for d in DELAYS} for b in BOUNDS}
        print(json.dumps({
            'samples': args.samples, 'seed': args.seed,
            'peak_ratio': largest(rows),
            'by_bounds': {b: largest(rows, bounds=b) for b in BOUNDS},
            'by_plant': {p: largest(rows, plant=p)
                         for p in dict.fromkeys(x['plant'] for x in rows)},
            'worst': {b: {d: {'ratio': w['max'], 'plant': w['plant'], 'gains': w['gains']}
                          for d, w in ws.items()} for b, ws in worst.items()},
            'runs': runs,
        }, indent=2))
        return 0
    print_tables(rows, runs, args)
    return 0


if __name__ == '__main__':
    sys.exit(main())
