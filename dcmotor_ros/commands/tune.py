# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""``dcmotor tune``: tune the velocity PID with the genetic algorithm on the batch simulator."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Any

import numpy as np

from dcmotor_ros.commands._args import (add_overwrite_argument, check_memory, check_outputs,
                                        number, UsageError)
from dcmotor_ros.commands.simulate import (add_config_argument, format_margins, format_metrics,
                                           load_config)
from dcmotor_ros.core import config as cfg
from dcmotor_ros.core import ga
from dcmotor_ros.core.errors import CheckpointError
from dcmotor_ros.core.metrics import metric_names, step_info
from dcmotor_ros.core.objective import AGGREGATES, Objective
from dcmotor_ros.core.margins import Margins
from dcmotor_ros.core.problem import (TuningProblem, bound_flags, check_min_phase_margin,
                                      make_variants, parse_bounds, parse_variation)
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Scenario, simulate
from dcmotor_ros.outputs.files import (LOAD_SAFE, gains_margins, tune_record, write_json,
                                       write_params_file)

HELP = 'Tune the velocity PID (kp, ki, kd, wd) with the genetic algorithm.'

#: Every setting of a run and its default; a checkpoint stores them, --resume restores them.
DEFAULTS: dict[str, Any] = {
    'fitness': 'itae', 'constraint': [], 'max_overshoot': None, 'profile': 'default',
    'seed': 0, 'population': 50, 'generations': 150, 'max_evaluations': None,
    'time_limit': None, 'target_cost': None, 'stall_generations': 50, 'tolerance': 1e-6,
    'bounds': [], 'horizon': 2.0, 'setpoint': DEFAULT_SETPOINT, 'load_torque': 0.0,
    'load_time': None, 'vary': [], 'aggregate': 'worst', 'config': [], 'min_phase_margin': 0.0,
}


def add_run_arguments(parser: argparse.ArgumentParser, profile: bool = True) -> None:
    """Declare the flags shared by ``tune`` and ``reproduce`` (defaults None = not given)."""
    g = parser.add_argument_group('genetic algorithm')
    if profile:
        g.add_argument('--profile', choices=ga.PROFILES, default=None,
                       help="'default' (differential evolution's best/1/bin, one-to-one "
                       "survival, then a bound-projected polish) or 'matlab' (MATLAB ga as "
                       "the paper ran it); default: default")
    g.add_argument('--seed', type=number(int, 0), default=None, metavar='N',
                   help='seed of the random generator; same seed, same result (default: 0)')
    g.add_argument('--population', type=number(int, 4), default=None, metavar='N',
                   help='individuals per generation (default: 50)')
    g.add_argument('--generations', type=number(int, 1), default=None, metavar='N',
                   help='maximum generations; the default profile spends population x N '
                   'evaluations (default: 150)')
    add_config_argument(parser)
    parser.add_argument('--quiet', action='store_true',
                        help='no progress output on stderr')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the flags of ``dcmotor tune``."""
    parser.add_argument('--fitness', default=None, metavar='SPEC',
                        help='metric to minimize, or a weighted sum such as itae+10*overshoot; '
                        f'metrics: {", ".join(metric_names())} (default: itae)')
    parser.add_argument('--constraint', action='append', default=None, metavar='METRIC<=X',
                        help='penalty constraint, e.g. settling_time<=0.5 (repeatable)')
    parser.add_argument('--max-overshoot', type=number(float, 0), default=None, metavar='PCT',
                        help='shorthand for --constraint overshoot<=PCT [%%]')
    parser.add_argument('--min-phase-margin', type=number(float), default=None, metavar='DEG',
                        help='smallest phase margin of the velocity loop on the model [deg], '
                        '0 <= DEG < 180; gains below it are penalized like a violated '
                        '--constraint (default: 0, off)')
    add_run_arguments(parser)
    g = parser.add_argument_group('stopping (besides --generations)')
    g.add_argument('--max-evaluations', type=number(int, 1), default=None, metavar='N',
                   help='cap on cost evaluations (default: none)')
    g.add_argument('--time-limit', type=number(float, 0, True), default=None, metavar='S',
                   help='wall-time limit [s], checked after each generation (default: none)')
    g.add_argument('--target-cost', type=number(float), default=None, metavar='C',
                   help='stop once the best cost is <= C (default: none)')
    g.add_argument('--stall-generations', type=number(int, 1), default=None, metavar='N',
                   help='stall window [generations] (default: 50)')
    g.add_argument('--tolerance', type=number(float, 0), default=None, metavar='TOL',
                   help='stall test: average relative change of the best cost over the window '
                   '(default: 1e-6)')
    g = parser.add_argument_group('problem')
    g.add_argument('--bounds', action='append', default=None, metavar='GENE=LO:HI',
                   help="gene ranges over the paper's kp=0:10, ki=0:100, kd=0:10, wd=1:50; "
                   'comma-separated or repeated, e.g. --bounds kp=0:20,ki=0:50')
    g.add_argument('--horizon', type=number(float, 0, True), default=None, metavar='S',
                   help='simulated time per evaluation [s] (default: 2)')
    g.add_argument('--setpoint', type=number(float), default=None, metavar='RAD_S',
                   help='setpoint step at t = 0 [rad/s] (default: 36.652)')
    g.add_argument('--load-torque', type=number(float), default=None, metavar='NM',
                   help='load-torque step [N m] at --load-time (disturbance rejection; '
                   'default: 0)')
    g.add_argument('--load-time', type=number(float, 0), default=None, metavar='S',
                   help='time of the load-torque step [s] (default: half the horizon)')
    g.add_argument('--vary', action='append', default=None, metavar='NAME=VALUES',
                   help='robust tuning over plant variants: NAME=V1,V2,... or NAME=+-X%%, NAME '
                   'a motor_sim parameter or load_torque; repeated flags multiply')
    g.add_argument('--aggregate', choices=AGGREGATES, default=None,
                   help='cost over the variants: worst (max) or mean (default: worst)')
    g = parser.add_argument_group('output')
    g.add_argument('--out', metavar='DIR',
                   help='write pid_controller.yaml (and its ros2-param-load-safe variant '
                   'pid_controller.load.yaml), response.png, convergence.png, margins.png (the '
                   'Bode plot of the best gains), result.json and checkpoint.json there')
    add_overwrite_argument(g)
    g.add_argument('--json', metavar='FILE', help='write the result as JSON')
    g.add_argument('--checkpoint', metavar='FILE',
                   help='checkpoint after every generation (default: the --resume file, else '
                   'DIR/checkpoint.json with --out, else none)')
    g.add_argument('--resume', metavar='FILE',
                   help='continue the run of this checkpoint, with its settings')


# ---------------------------------------------------------------------------------------------
# Settings -> problem and GA configuration.

def explicit_settings(args: argparse.Namespace) -> dict[str, Any]:
    """Return the settings given on the command line (the flags not left at None)."""
    given = {k: getattr(args, k, None) for k in DEFAULTS}
    return {k: v for k, v in given.items() if v is not None and v != []}


def build(settings: dict[str, Any], plant: cfg.PlantParams,
          ctrl: cfg.ControllerParams) -> tuple[TuningProblem, ga.GAConfig, Scenario]:
    """
    Build the problem and the GA configuration of a run from its settings.

    Returns
    -------
    problem, config, nominal scenario

    """
    constraints = list(settings['constraint'])
    if settings['max_overshoot'] is not None:
        constraints.append(f'overshoot<={settings["max_overshoot"]}')
    objective = Objective.parse(settings['fitness'], constraints, settings['aggregate'])
    bounds = parse_bounds(settings['bounds'])
    horizon, load = settings['horizon'], settings['load_torque']
    load_time = settings['load_time'] if settings['load_time'] is not None else \
        (horizon / 2.0 if load else 0.0)
    if settings['setpoint'] == 0.0:
        raise UsageError('--setpoint: must be non-zero (the metrics are relative to it)')
    if load_time >= horizon:
        raise UsageError(f'--load-time: must be inside the horizon ({horizon:g} s), '
                         f'got {load_time:g}')
    scenario = Scenario(setpoint=settings['setpoint'], horizon=horizon, load_torque=load,
                        load_time=load_time)
    try:
        min_pm = check_min_phase_margin(settings.get('min_phase_margin', 0.0))
    except ValueError as exc:
        raise UsageError(f'--min-phase-margin: {str(exc).partition(": ")[2]}') from None
    variations = [parse_variation(v, plant) for v in settings['vary']]
    plants, scenarios = make_variants(plant, scenario, variations)
    problem = TuningProblem(objective, plants, scenarios, ctrl, bounds, min_pm)
    config = ga.make_config(settings['profile'], population=settings['population'],
                            max_generations=settings['generations'],
                            max_evaluations=settings['max_evaluations'],
                            time_limit=settings['time_limit'],
                            target_cost=settings['target_cost'],
                            stall_generations=settings['stall_generations'],
                            tolerance=settings['tolerance'])
    check_memory(f'--population {config.population} with --horizon {horizon:g} s',
                 config.population * problem.n_variants, scenario.samples(1.0 / plant.rate_hz))
    return problem, config, scenario


class Progress:
    """
    Per-generation progress on stderr: a tqdm bar on a terminal, else one line per generation.

    Parameters
    ----------
    quiet : bool
        No output at all.
    total : int
        Expected evaluations (the bar's length).
    label : str
        Prefix of each line / the bar.

    """

    def __init__(self, quiet: bool, total: int, label: str = 'tune') -> None:
        self.label = label
        self.bar = None
        self.mode = 'quiet' if quiet else ('bar' if sys.stderr.isatty() else 'lines')
        if self.mode == 'bar':
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit='eval', desc=label, file=sys.stderr,
                            leave=False, dynamic_ncols=True)

    def __call__(self, run: ga.GA, entry: dict) -> None:
        """Report one generation (a GA ``tell`` entry)."""
        if self.mode == 'bar':
            self.bar.update(entry['evaluations'] - self.bar.n)
            self.bar.set_postfix_str(f'gen {entry["generation"]} best {entry["best"]:.6g}')
        elif self.mode == 'lines':
            print(f'{self.label}: gen {entry["generation"]:4d} {entry["phase"]:<6} evals '
                  f'{entry["evaluations"]:6d} best {entry["best"]:.6g} mean '
                  f'{entry["mean"]:.6g} {entry["time"]:.2f} s', file=sys.stderr, flush=True)

    def close(self) -> None:
        """Remove the bar."""
        if self.bar is not None:
            self.bar.close()


def run_ga(problem: TuningProblem, config: ga.GAConfig, seed: int, *, quiet: bool,
           label: str = 'tune', checkpoint: str | None = None, meta: dict | None = None,
           resume: ga.GA | None = None) -> ga.GAResult:
    """Run (or continue) the GA with progress output; return its result."""
    progress = Progress(quiet, config.expected_evaluations, label)
    try:
        return ga.minimize(problem, config, np.random.default_rng(seed), callback=progress,
                           checkpoint=checkpoint, meta=meta, ga=resume)
    finally:
        progress.close()


def best_response(problem: TuningProblem, x: np.ndarray, plant: cfg.PlantParams,
                  scenario: Scenario) -> tuple[Any, Any]:
    """Simulate gains ``x`` on the nominal plant and scenario, and on every variant if several."""
    nominal = simulate(plant, problem.controller, x[None, :], scenario)
    variants = problem.simulate(x[None, :]) if problem.n_variants > 1 else None
    return nominal, variants


# ---------------------------------------------------------------------------------------------
# The command.

def _resume_settings(args: argparse.Namespace) -> tuple[ga.GA, dict]:
    run, meta = ga.GA.load(args.resume)
    if meta.get('command') != 'tune' or 'settings' not in meta:
        raise CheckpointError(f'{args.resume}: not a checkpoint of dcmotor tune')
    saved = meta['settings']
    for key, value in explicit_settings(args).items():
        if saved.get(key) != value:
            flag = '--' + key.replace('_', '-')
            raise UsageError(f'{flag}: the checkpoint was started with {saved.get(key)!r}; '
                             f'--resume continues that run as it was, so drop {flag} or start '
                             'a new run')
    return run, meta


def run(args: argparse.Namespace) -> int:
    """Run ``dcmotor tune``."""
    resumed = None
    if args.resume:
        resumed, meta = _resume_settings(args)
        settings = dict(meta['settings'])
        plant = cfg.from_mapping(cfg.PlantParams, meta['plant'], args.resume)
        ctrl = cfg.from_mapping(cfg.ControllerParams, meta['controller'], args.resume)
    else:
        settings = {**DEFAULTS, **explicit_settings(args)}
        plant, ctrl = load_config(settings['config'], args.namespace)
    problem, config, scenario = build(settings, plant, ctrl)
    check_outputs(args.out, {'--json': args.json,
                             '--checkpoint' if args.checkpoint else '--resume':
                             args.checkpoint or args.resume},
                  overwrite=args.overwrite, resume=args.resume)
    if resumed is not None and (not np.array_equal(resumed.lower, problem.lower) or
                                not np.array_equal(resumed.upper, problem.upper)):
        raise CheckpointError(f'{args.resume}: the checkpoint has other gene bounds')
    checkpoint = args.checkpoint or args.resume or (
        os.path.join(args.out, 'checkpoint.json') if args.out else None)
    if checkpoint and os.path.dirname(checkpoint):
        os.makedirs(os.path.dirname(checkpoint), exist_ok=True)
    meta = {'command': 'tune', 'settings': settings, 'plant': dataclasses.asdict(plant),
            'controller': dataclasses.asdict(ctrl)}
    result = run_ga(problem, config, settings['seed'], quiet=args.quiet, checkpoint=checkpoint,
                    meta=meta, resume=resumed)

    nominal, variants = best_response(problem, result.x, plant, scenario)
    info = step_info(nominal.t, nominal.velocity, nominal.reference, nominal.voltage)
    flags = bound_flags(result.x, problem.bounds)
    variant_costs = problem.objective.row_costs(
        variants.t, variants.velocity, variants.reference, variants.voltage,
        problem.event_time).tolist() if variants is not None else []
    objective = str(problem.objective)
    loop = gains_margins(plant, ctrl, result.x)
    print_summary(result, settings, objective, scenario, problem, info, flags, variant_costs,
                  loop)

    record = tune_record(result, objective=objective, settings=settings, metrics=info,
                         bound_flags=flags, variant_costs=variant_costs, margins=loop)
    written = []
    if args.json:
        written.append(write_json(args.json, record))
    if args.out:
        written += write_outputs(args.out, result, record, ctrl, objective, settings,
                                 nominal, variants, loop)
    if checkpoint:
        written.append(checkpoint)
    if not args.quiet:
        for path in written:
            print(f'wrote {path}', file=sys.stderr)
    return 0


def print_summary(result: ga.GAResult, settings: dict, objective: str, scenario: Scenario,
                  problem: TuningProblem, info: dict, flags: list[str],
                  variant_costs: list[float], loop: Margins) -> None:
    """Print the outcome of a tuning run on stdout."""
    kp, ki, kd, wd = result.x
    what = f'step to {scenario.setpoint:g} rad/s over {scenario.horizon:g} s'
    if scenario.load_torque:
        what += f', load torque {scenario.load_torque:g} N m at {scenario.load_time:g} s'
    if problem.n_variants > 1:
        what += f', {problem.n_variants} plant variants ({settings["aggregate"]} case)'
    polish = f' + {result.polish_steps} polish steps' if result.polish_steps else ''
    print(f'objective    {objective} on the tacho-measured velocity; {what}')
    print(f'profile      {settings["profile"]}, seed {settings["seed"]}, population '
          f'{settings["population"]}')
    print(f'gains        kp={kp:.6g} ki={ki:.6g} kd={kd:.6g} wd={wd:.6g}')
    print(f'cost         {result.cost:.6g}')
    print(f'generations  {result.generations}{polish}, {result.evaluations} evaluations, '
          f'{result.elapsed:.2f} s')
    print(f'stopped      {result.stop_reason}: {result.stop_message}')
    if variant_costs:
        print('variants     ' + ', '.join(f'{c:.6g}' for c in variant_costs))
    print('step metrics of the best gains (nominal plant):')
    print(format_metrics(info))
    print('margins of the best gains (nominal plant, velocity loop linearized):')
    print(format_margins(loop))
    for flag in flags:
        print(f'note: {flag}')


def write_outputs(out: str, result: ga.GAResult, record: dict, ctrl: cfg.ControllerParams,
                  objective: str, settings: dict, nominal: Any, variants: Any,
                  loop: Margins) -> list[str]:
    """Write pid_controller.yaml, result.json, response.png, convergence.png, margins.png."""
    from dcmotor_ros.outputs import plots
    os.makedirs(out, exist_ok=True)
    tuned = cfg.replace(ctrl, **dict(zip(('kp', 'ki', 'kd', 'wd'),
                                         (float(v) for v in result.x))))
    header = [f'pid_controller parameters tuned by `dcmotor tune` (objective {objective}, '
              f'profile {settings["profile"]}, seed {settings["seed"]}):',
              f'cost {result.cost:.6g} after {result.generations} generations, '
              f'{result.evaluations} evaluations (stop: {result.stop_reason}).',
              'Load with `ros2 run dcmotor_ros pid_controller --ros-args --params-file '
              'pid_controller.yaml`.']
    paths = [write_params_file(os.path.join(out, 'pid_controller.yaml'), tuned, header),
             write_params_file(os.path.join(out, LOAD_SAFE), tuned, header[:2], load_safe=True),
             write_json(os.path.join(out, 'result.json'), record)]
    kp, ki, kd, wd = result.x
    title = f'{objective}: kp={kp:.4g} ki={ki:.4g} kd={kd:.4g} wd={wd:.4g}'
    resp, labels = nominal, ['nominal plant']
    if variants is not None:
        resp = variants
        labels = [f'variant {i}' for i in range(variants.velocity.shape[0])]
    paths.append(plots.plot_response(os.path.join(out, 'response.png'), resp.t, resp.velocity,
                                     resp.current, resp.voltage, resp.reference, labels=labels,
                                     title=title, velocity_true=resp.velocity_true))
    paths.append(plots.plot_convergence(os.path.join(out, 'convergence.png'),
                                        {settings['profile']: result.history},
                                        title=f'{objective}, profile {settings["profile"]}'))
    paths.append(plots.plot_margins(os.path.join(out, 'margins.png'), loop,
                                    title=f'{title} (nominal plant)'))
    return paths


__all__ = ['HELP', 'add_arguments', 'run', 'build', 'run_ga', 'Progress', 'DEFAULTS']
