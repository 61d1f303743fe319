# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""``dcmotor reproduce``: the seed paper's GA study (Table 4, Figs. 5-9) in one command."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

from dcmotor_ros.outputs import reproduce_report as report
from dcmotor_ros.commands._args import add_overwrite_argument, check_outputs, number, UsageError
from dcmotor_ros.commands.simulate import load_config
from dcmotor_ros.commands.tune import DEFAULTS, add_run_arguments, build, run_ga
from dcmotor_ros.core import baseline, metrics
from dcmotor_ros.core.problem import PAPER_BOUNDS, bound_flags
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Scenario, simulate
from dcmotor_ros.outputs.files import jsonable, write_json

HELP = "Reproduce the paper's study: GA tuning for its five error models, report.md."

_STEP_KEYS = ('overshoot', 'rise_time', 'settling_time', 'steady_state_error', 'peak', 'iae',
              'ise', 'itae', 'itse')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the flags of ``dcmotor reproduce``."""
    parser.add_argument('--out', required=True, metavar='DIR',
                        help='write report.md and the figures there')
    add_run_arguments(parser, profile=False)
    parser.add_argument('--horizon', type=number(float, 0, True), default=2.0, metavar='S',
                        help='simulated time per evaluation [s] (default: 2)')
    parser.add_argument('--models', default=','.join(metrics.PAPER_MODELS), metavar='LIST',
                        help='comma-separated subset of the paper\'s error models (default: '
                        'all five)')
    parser.add_argument('--literal', action='store_true',
                        help='score the error models as literally coded in the paper '
                        '(the *_paper metrics) instead of as intended')
    parser.add_argument('--json', metavar='FILE', help='write all the data of the report')
    add_overwrite_argument(parser)


def _metrics(resp) -> list[dict]:
    info = metrics.step_info(resp.t, resp.velocity, resp.reference)
    dev = metrics.evaluate('abs_error', resp.t, resp.velocity, resp.reference)
    rows = []
    for i in range(resp.velocity.shape[0]):
        row = {k: float(info[k][i]) for k in _STEP_KEYS}
        row['abs_error'] = float(dev[i])
        rows.append(row)
    return rows


def run(args: argparse.Namespace) -> int:
    """Run ``dcmotor reproduce``."""
    t0 = time.monotonic()
    models = [m.strip() for m in args.models.split(',') if m.strip()]
    unknown = [m for m in models if m not in metrics.PAPER_MODELS]
    if unknown or not models:
        raise UsageError(f'--models: unknown model(s) {", ".join(unknown) or "(none)"}; the '
                         f'paper\'s are {", ".join(metrics.PAPER_MODELS)}')
    plant, ctrl = load_config(args.config, args.namespace)
    base = dict(DEFAULTS, seed=args.seed if args.seed is not None else 0,
                population=args.population or 50, generations=args.generations or 150,
                horizon=args.horizon)
    scenario = Scenario(setpoint=DEFAULT_SETPOINT, horizon=args.horizon)
    check_outputs(args.out, {'--json': args.json}, overwrite=args.overwrite)

    runs: dict = {}
    for model in models:
        runs[model] = {}
        for profile in ('matlab', 'default'):
            settings = dict(base, profile=profile,
                            seed=base['seed'] + metrics.PAPER_MODELS.index(model),
                            fitness=f'{model}_paper' if args.literal else model)
            problem, config, _ = build(settings, plant, ctrl)
            res = run_ga(problem, config, settings['seed'], quiet=args.quiet,
                         label=f'{model}/{profile}')
            runs[model][profile] = {
                'gains': [float(v) for v in res.x], 'cost': res.cost,
                'generations': res.generations, 'polish_steps': res.polish_steps,
                'evaluations': res.evaluations, 'stop_reason': res.stop_reason,
                'seed': settings['seed'], 'wall_time_s': res.elapsed,
                'bound_flags': bound_flags(res.x, problem.bounds),
                'history': list(res.history)}

    paper = {m: {'gains': list(report.PAPER_TABLE4[m]['gains']),
                 'generations': report.PAPER_TABLE4[m]['generations']}
             for m in models if report.PAPER_TABLE4[m]['gains'] is not None}
    classical = baseline.baselines(plant, ctrl, PAPER_BOUNDS)

    # Every controller of the report in one batch simulation.
    keys = [('run', m, p) for m in models for p in ('matlab', 'default')]
    keys += [('paper', m, None) for m in paper]
    keys += [('baseline', i, None) for i in range(len(classical))]
    gains = [runs[k[1]][k[2]]['gains'] if k[0] == 'run' else
             paper[k[1]]['gains'] if k[0] == 'paper' else list(classical[k[1]].gains)
             for k in keys]
    resp = simulate(plant, ctrl, np.array(gains), scenario)
    rows = _metrics(resp)
    index = {k: i for i, k in enumerate(keys)}
    for m in models:
        for p in ('matlab', 'default'):
            runs[m][p]['metrics'] = rows[index[('run', m, p)]]
    for m in paper:
        paper[m]['metrics'] = rows[index[('paper', m, None)]]
        paper[m]['margins'] = baseline.margins(tuple(paper[m]['gains']), plant, ctrl)
    baselines = []
    for i, b in enumerate(classical):
        d = dataclasses.asdict(b)
        d['metrics'] = rows[index[('baseline', i, None)]]
        d['in_bounds'] = all(lo <= v <= hi for v, (lo, hi) in
                             zip(b.gains, PAPER_BOUNDS.values()))
        baselines.append(d)

    conclusions = {
        f'ours, {p} profile': report.check_conclusions(
            {m: runs[m][p]['metrics'] for m in models}, DEFAULT_SETPOINT)
        for p in ('matlab', 'default')}
    conclusions['the paper\'s own gains (ITAE, peak overshoot, abs error only)'] = \
        report.check_conclusions({m: paper[m]['metrics'] for m in paper}, DEFAULT_SETPOINT)

    os.makedirs(args.out, exist_ok=True)
    figures = _figures(args.out, resp, index, models, paper, classical, runs)
    data = {'settings': dict(seed=base['seed'], population=base['population'],
                             generations=base['generations'], horizon=args.horizon,
                             setpoint=DEFAULT_SETPOINT, literal=args.literal, models=models,
                             stall_generations=base['stall_generations']),
            'dt': plant.dt, 'plant': dataclasses.asdict(plant),
            'controller': dataclasses.asdict(ctrl), 'runs': runs, 'paper': paper,
            'baselines': baselines, 'conclusions': conclusions, 'figures': figures}
    data['runtime_s'] = time.monotonic() - t0
    path = os.path.join(args.out, 'report.md')
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(report.render(jsonable(data)))
    written = [path] + [os.path.join(args.out, f) for f in figures.values()]
    if args.json:
        written.append(write_json(args.json, data))
    print(_summary(runs, data['runtime_s']))
    if not args.quiet:
        for p in written:
            print(f'wrote {p}', file=sys.stderr)
    return 0


def _summary(runs: dict, runtime: float) -> str:
    lines = [f'{"model":<16} {"profile":<8} {"kp":>8} {"ki":>9} {"kd":>8} {"wd":>8} '
             f'{"gens":>5} {"cost":>10}']
    for m, by in runs.items():
        for p, r in by.items():
            kp, ki, kd, wd = r['gains']
            lines.append(f'{m:<16} {p:<8} {kp:8.4g} {ki:9.4g} {kd:8.4g} {wd:8.4g} '
                         f'{r["generations"]:5d} {r["cost"]:10.4g}')
    lines.append(f'done in {runtime:.1f} s')
    return '\n'.join(lines)


def _figures(out: str, resp, index: dict, models: list, paper: dict, classical: list,
             runs: dict) -> dict:
    from dcmotor_ros.outputs import plots
    figures = {}
    t, ref = resp.t, resp.reference[:1]
    for m in models:
        rows = [index[('run', m, 'matlab')], index[('run', m, 'default')]]
        labels = ['ours, matlab profile', 'ours, default profile']
        if m in paper:
            rows.append(index[('paper', m, None)])
            labels.append("paper's gains")
        name = f'fig{5 + list(report.MODEL_TITLES).index(m)}_{m}.png'
        plots.plot_velocity_overlay(os.path.join(out, name), t, resp.velocity[rows], ref,
                                    labels, title=f'Motor speed optimized for '
                                    f'{report.MODEL_TITLES[m]}')
        figures[m] = name
    rows = [index[('run', m, 'matlab')] for m in models]
    plots.plot_velocity_overlay(os.path.join(out, 'overlay.png'), t, resp.velocity[rows], ref,
                                [report.MODEL_TITLES[m] for m in models],
                                title='All error models, matlab profile')
    figures['overlay'] = 'overlay.png'
    rows, labels = [], []
    if 'itae' in models:
        rows += [index[('run', 'itae', 'matlab')], index[('run', 'itae', 'default')]]
        labels += ['GA ITAE, matlab', 'GA ITAE, default']
    rows += [index[('baseline', i, None)] for i in range(len(classical))]
    labels += [b.name for b in classical]
    plots.plot_velocity_overlay(os.path.join(out, 'baselines.png'), t, resp.velocity[rows], ref,
                                labels, title='GA against classical tunings')
    figures['baselines'] = 'baselines.png'
    plots.plot_convergence_grid(os.path.join(out, 'convergence.png'),
                                {report.MODEL_TITLES[m]: {p: runs[m][p]['history']
                                                          for p in ('matlab', 'default')}
                                 for m in models})
    figures['convergence'] = 'convergence.png'
    return figures


__all__ = ['HELP', 'add_arguments', 'run']
