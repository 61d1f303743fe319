# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""``dcmotor simulate``: one closed-loop (or open-loop) step response of the drive."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from dcmotor_ros.commands._args import check_memory, check_outputs, finite, number, UsageError
from dcmotor_ros.core import config
from dcmotor_ros.core.margins import MARGIN_KEYS, Margins, margins
from dcmotor_ros.core.metrics import step_info
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, Response, Scenario, simulate
from dcmotor_ros.outputs.files import margins_json

HELP = 'Simulate a step response of the drive and print its metrics.'


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--config PARAMS_YAML`` (repeatable) and ``--namespace NS`` to a command's parser."""
    parser.add_argument('--config', metavar='PARAMS_YAML', action='append', default=[],
                        help='ROS 2 parameter file with a motor_sim and/or pid_controller '
                        'section (repeatable; later files win); default: the paper\'s values')
    parser.add_argument('--namespace', metavar='NS', default='/',
                        help='namespace of the rig whose sections of the --config files apply, '
                        'by the rules of --params-file (default: /)')


def load_config(paths: list[str], namespace: str = '/'
                ) -> tuple[config.PlantParams, config.ControllerParams]:
    """
    Read plant and controller parameters from ROS 2 parameter files, all or nothing.

    The sections that apply are those ``--ros-args --params-file`` would apply to ``motor_sim``
    and ``pid_controller`` in ``namespace`` (``/**/motor_sim:`` in any, ``motor_sim:`` only
    in ``/``).

    Raises
    ------
    ConfigError
        Naming the file and the key of the first bad entry.

    """
    plant: dict = {}
    ctrl: dict = {}
    for path in paths:
        plant.update(config.read_params_file(
            path, 'motor_sim', (config.PlantParams, config.SimNodeParams), namespace))
        ctrl.update(config.read_params_file(
            path, 'pid_controller', (config.ControllerParams, config.ControllerNodeParams),
            namespace))
    source = ', '.join(paths)
    p, = config.split(plant, config.PlantParams, source=source)
    c, = config.split(ctrl, config.ControllerParams, source=source)
    return p, c


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the flags of ``dcmotor simulate``."""
    g = parser.add_argument_group('gains (default: the pid_controller config, i.e. the '
                                  'paper\'s ITAE gains)')
    for name, unit in (('kp', 'V/V'), ('ki', '1/s'), ('kd', 's'), ('wd', 'rad/s')):
        g.add_argument(f'--{name}', type=finite, metavar='X', help=f'{name} [{unit}]')
    parser.add_argument('--setpoint', type=finite, default=DEFAULT_SETPOINT, metavar='RAD_S',
                        help='velocity setpoint step at t = 0 [rad/s] (default: 36.652, the '
                        'paper\'s 1 V command)')
    parser.add_argument('--horizon', type=number(float, 0, True), default=2.0, metavar='S',
                        help='simulated time [s] (default: 2)')
    parser.add_argument('--load-torque', type=finite, default=0.0, metavar='NM',
                        help='load torque step [N m] (default: 0)')
    parser.add_argument('--load-time', type=finite, default=0.0, metavar='S',
                        help='time of the load torque step [s] (default: 0)')
    parser.add_argument('--open-loop', type=finite, default=None, metavar='VOLTS',
                        help='hold the converter input at VOLTS, no controller')
    add_config_argument(parser)
    parser.add_argument('--json', metavar='FILE', help='write the response and metrics as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='write velocity/current/voltage PNG')
    parser.add_argument('--margins', action='store_true',
                        help='also print the gain, phase and delay margins of the linearized '
                        'velocity loop; with --json they go under "margins", with --plot '
                        'a Bode plot of the loop goes to FILE_bode.png')


def response_json(resp: Response, metrics: dict, gains: dict | None) -> dict:
    """Shape one response row as the JSON of ``dcmotor simulate --json``."""
    def clean(a):
        return [None if not math.isfinite(v) else v for v in np.asarray(a, float).tolist()]

    return {
        't': clean(resp.t), 'velocity': clean(resp.velocity[0]),
        'velocity_true': clean(resp.velocity_true[0]), 'current': clean(resp.current[0]),
        'voltage': clean(resp.voltage[0]), 'setpoint': clean(resp.reference[0]),
        'metrics': {k: (None if not math.isfinite(float(v[0])) else float(v[0]))
                    for k, v in metrics.items()},
        'gains': gains,
    }


METRIC_UNITS = {'overshoot': '%', 'rise_time': 's', 'settling_time': 's',
                'steady_state_error': 'rad/s', 'peak': 'rad/s', 'peak_time': 's',
                'iae': 'rad', 'ise': 'rad^2/s', 'itae': 'rad s', 'itse': 'rad^2',
                'effort': 'V^2 s'}


def format_metrics(metrics: dict) -> str:
    """Render a metrics dict (one row) as an aligned two-column table."""
    lines = []
    for k, v in metrics.items():
        x = float(np.asarray(v).ravel()[0])
        if math.isfinite(x):
            lines.append(f'  {k:<20} {x:>12.6g} {METRIC_UNITS.get(k, "")}')
        else:
            lines.append(f'  {k:<20} {"not reached":>12}')
    return '\n'.join(lines)


MARGIN_UNITS = dict(zip(MARGIN_KEYS, ('', 'dB', 'deg', 'rad/s', 'rad/s', 's')))


def format_margins(m: Margins) -> str:
    """Render the margins as an aligned table ('none' for a crossover that does not exist)."""
    lines = [f'  {k:<22} {"none" if v is None else format(v, ".6g"):>12} '
             f'{"" if v is None else MARGIN_UNITS[k]}'.rstrip() for k, v in m.as_dict().items()]
    lines.append(f'  closed loop {"stable" if m.closed_loop_stable else "UNSTABLE"}')
    if not m.open_loop_stable:
        lines.append('  the loop has poles outside the unit circle (the current loop is '
                     'unstable): the margins are not distances to instability')
    return '\n'.join(lines)


def bode_path(plot: str) -> str:
    """Return where ``--plot FILE.png --margins`` writes the Bode plot: ``FILE_bode.png``."""
    root, ext = os.path.splitext(plot)
    return f'{root}_bode{ext or ".png"}'


def run(args: argparse.Namespace) -> int:
    """Run ``dcmotor simulate``."""
    plant, ctrl = load_config(args.config, args.namespace)
    changes = {k: getattr(args, k) for k in ('kp', 'ki', 'kd', 'wd') if getattr(args, k)
               is not None}
    ctrl = config.replace(ctrl, **changes)
    scenario = Scenario(setpoint=args.setpoint, horizon=args.horizon,
                        load_torque=args.load_torque, load_time=args.load_time)
    if args.setpoint == 0.0:
        raise UsageError('--setpoint: must be non-zero (the metrics are relative to it)')
    if args.margins and args.open_loop is not None:
        raise UsageError('--margins: the margins are those of the controller\'s loop; not '
                         'with --open-loop')
    check_memory(f'--horizon {args.horizon:g} s', 1, scenario.samples(1.0 / plant.rate_hz))
    check_outputs(None, {'--json': args.json, '--plot': args.plot})
    resp = simulate(plant, ctrl, scenario=scenario, open_loop=args.open_loop)
    metrics = step_info(resp.t, resp.velocity, resp.reference, resp.voltage)
    gains = None if args.open_loop is not None else dict(zip(('kp', 'ki', 'kd', 'wd'),
                                                             ctrl.gains))
    what = (f'open loop at {args.open_loop:g} V' if gains is None else
            'kp={kp:g} ki={ki:g} kd={kd:g} wd={wd:g}'.format(**gains))
    print(f'step to {args.setpoint:g} rad/s over {args.horizon:g} s, {what}')
    print(format_metrics(metrics))
    loop = None
    if args.margins:
        loop = margins(plant, ctrl)
        print(f'margins of the velocity loop (linearized, command_delay '
              f'{plant.command_delay} tick{"" if plant.command_delay == 1 else "s"}):')
        print(format_margins(loop))
    for path in (args.json, args.plot):
        if path and os.path.dirname(path):
            os.makedirs(os.path.dirname(path), exist_ok=True)
    if args.json:
        doc = response_json(resp, metrics, gains)
        if loop is not None:
            doc['margins'] = margins_json(loop)
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(doc, fh)
        print(f'wrote {args.json}', file=sys.stderr)
    if args.plot:
        from dcmotor_ros.outputs.plots import plot_margins, plot_response
        plot_response(args.plot, resp.t, resp.velocity, resp.current, resp.voltage,
                      resp.reference, labels=['measured velocity'], title=what,
                      velocity_true=resp.velocity_true)
        print(f'wrote {args.plot}', file=sys.stderr)
        if loop is not None:
            print(f'wrote {plot_margins(bode_path(args.plot), loop, title=what)}',
                  file=sys.stderr)
    return 0
