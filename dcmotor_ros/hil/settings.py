# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``ga_tuner`` node's parameters: names, defaults, units, rules, in one table.

The node declares its ROS parameters from :data:`PARAMETERS` (with a ParameterDescriptor each),
``config/ga_tuner.yaml`` and the README's table are written from it, and
:func:`from_mapping` turns a mapping of them into a validated, frozen :class:`TunerSettings`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Mapping

from dcmotor_ros.core import ga
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.metrics import metric_names
from dcmotor_ros.core.objective import Objective
from dcmotor_ros.core.problem import PAPER_BOUNDS
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT

__all__ = ['PARAMETERS', 'MODES', 'TunerSettings', 'from_mapping', 'rig_node', 'rig_topic',
           'params_yaml']

MODES = ('model', 'hil', 'hybrid')
STORAGES = ('mcap', 'sqlite3')

#: name -> (default, unit, description).  Types follow the defaults (ROS parameter types).
PARAMETERS: dict[str, tuple[Any, str, str]] = {
    'fitness': ('itae', '', 'Objective: a metric (' + ', '.join(metric_names()) + ') or a '
                'weighted sum such as itae+10*overshoot, on the tacho-measured velocity'),
    'profile': ('default', '', "GA profile: 'default' (tournament, SBX, polynomial mutation, "
                "polish) or 'matlab' (MATLAB ga as the paper ran it)"),
    'population_size': (20, '', 'Individuals per generation'),
    'max_generations': (10, '', 'Maximum generations (default profile: the budget is '
                        'population_size x max_generations evaluations)'),
    'stall_generations': (50, '', 'Stall window: when the best cost changed by <= 1e-6 '
                          '(relative, averaged) over this many generations, the matlab profile '
                          'stops and the default profile starts its polish'),
    'seed': (0, '', 'Seed of the GA random generator'),
    'bounds.kp': ([*PAPER_BOUNDS['kp']], 'V/V', 'Range [low, high] of kp'),
    'bounds.ki': ([*PAPER_BOUNDS['ki']], '1/s', 'Range [low, high] of ki'),
    'bounds.kd': ([*PAPER_BOUNDS['kd']], 's', 'Range [low, high] of kd'),
    'bounds.wd': ([*PAPER_BOUNDS['wd']], 'rad/s', 'Range [low, high] of wd (> 0)'),
    'setpoint': (DEFAULT_SETPOINT, 'rad/s', 'Velocity setpoint step of every evaluation'),
    'horizon': (2.0, 's', 'Recorded (simulated) time of every evaluation'),
    'mode': ('hil', '', "'model': GA on the in-process batch model; 'hil': every individual "
             "scored on the live loop; 'hybrid': GA on the model, the final top k re-scored on "
             'the live loop, best HIL score wins'),
    'hybrid_top_k': (3, '', 'Hybrid mode: distinct best individuals re-scored on the live loop'),
    'controller': ('/pid_controller', '', 'Controller node, inside each rig namespace'),
    'simulator': ('/motor_sim', '', 'Simulator node, inside each rig namespace'),
    'rigs': (['/'], '', 'Rig namespaces (a motor_sim + pid_controller pair each); '
             'individuals are evaluated concurrently, one per rig'),
    'bag_path': ('', '', "rosbag2 directory to create (default: '<output_dir>/bag')"),
    'storage': ('mcap', '', "Bag storage: 'mcap' (Jazzy's default) or 'sqlite3'"),
    'output_dir': ('ga_tuner_results', '', 'Directory of results.json, pid_controller.yaml, '
                   'report.md, PNGs, the checkpoint and the bag'),
    'apply_best': (False, '', 'At the end, set the best gains on every rig\'s controller'),
    'resume': ('', '', 'Checkpoint to continue (its settings are used)'),
    'max_retries': (3, '', 'Retries of an evaluation whose recording has gaps or whose rig '
                    'died, before it is marked failed (penalized)'),
    'wait_timeout': (30.0, 's', 'Give up when a rig\'s nodes are missing for this long'),
}


@dataclasses.dataclass(frozen=True)
class TunerSettings:
    """Validated settings of a tuning run (see :data:`PARAMETERS` for meanings and units)."""

    fitness: str = PARAMETERS['fitness'][0]
    profile: str = PARAMETERS['profile'][0]
    population_size: int = PARAMETERS['population_size'][0]
    max_generations: int = PARAMETERS['max_generations'][0]
    stall_generations: int = PARAMETERS['stall_generations'][0]
    seed: int = PARAMETERS['seed'][0]
    bounds: tuple = tuple((n, *PAPER_BOUNDS[n]) for n in ('kp', 'ki', 'kd', 'wd'))
    setpoint: float = DEFAULT_SETPOINT
    horizon: float = PARAMETERS['horizon'][0]
    mode: str = PARAMETERS['mode'][0]
    hybrid_top_k: int = PARAMETERS['hybrid_top_k'][0]
    controller: str = PARAMETERS['controller'][0]
    simulator: str = PARAMETERS['simulator'][0]
    rigs: tuple = ('/',)
    bag_path: str = ''
    storage: str = 'mcap'
    output_dir: str = PARAMETERS['output_dir'][0]
    apply_best: bool = False
    resume: str = ''
    max_retries: int = PARAMETERS['max_retries'][0]
    wait_timeout: float = PARAMETERS['wait_timeout'][0]

    @property
    def bounds_dict(self) -> dict[str, tuple[float, float]]:
        """Return ``gene -> (low, high)``."""
        return {n: (lo, hi) for n, lo, hi in self.bounds}

    @property
    def checkpoint(self) -> str:
        """Checkpoint written after every generation."""
        return os.path.join(self.output_dir, 'checkpoint.json')

    def to_dict(self) -> dict:
        """Return JSON-ready settings (bounds as ``{gene: [low, high]}``)."""
        d = dataclasses.asdict(self)
        d['bounds'] = {n: [lo, hi] for n, lo, hi in self.bounds}
        d['rigs'] = list(self.rigs)
        return d


def _check(cond: bool, name: str, rule: str, value: Any) -> None:
    if not cond:
        raise ConfigError(f'{name}: must be {rule}, got {value!r}')


def from_mapping(values: Mapping[str, Any]) -> TunerSettings:
    """
    Build validated settings from parameter values (``bounds.kp`` or ``bounds`` dict keys).

    Raises
    ------
    ConfigError
        Naming the parameter and its rule at the first bad value.

    """
    values = dict(values)
    unknown = [k for k in values if k not in PARAMETERS and k != 'bounds']
    if unknown:
        raise ConfigError(f'{unknown[0]}: unknown ga_tuner parameter')
    bounds = dict(PAPER_BOUNDS)
    for k, v in dict(values.pop('bounds', {}) or {}).items():
        values[f'bounds.{k}'] = v
    for gene in ('kp', 'ki', 'kd', 'wd'):
        key = f'bounds.{gene}'
        if key in values:
            v = values.pop(key)
            ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in v) and v[0] < v[1] and v[0] >= 0 and (gene != 'wd' or v[0] > 0)
            _check(ok, key, f'[low, high] with 0 {"<" if gene == "wd" else "<="} low < high',
                   v)
            bounds[gene] = (float(v[0]), float(v[1]))
    kw: dict[str, Any] = {'bounds': tuple((n, *bounds[n]) for n in ('kp', 'ki', 'kd', 'wd'))}
    for name, value in values.items():
        default = PARAMETERS[name][0]
        if isinstance(default, bool):
            _check(isinstance(value, bool), name, 'true or false', value)
        elif isinstance(default, int):
            _check(isinstance(value, int) and not isinstance(value, bool), name, 'an integer',
                   value)
        elif isinstance(default, float):
            _check(isinstance(value, (int, float)) and not isinstance(value, bool) and
                   math.isfinite(value), name, 'a finite number', value)
            value = float(value)
        elif isinstance(default, list):
            _check(isinstance(value, (list, tuple)) and value and
                   all(isinstance(x, str) for x in value), name, 'a non-empty list of strings',
                   value)
            value = tuple(value)
        else:
            _check(isinstance(value, str), name, 'a string', value)
        kw[name] = value
    s = TunerSettings(**kw)
    try:
        Objective.parse(s.fitness)
    except ValueError as exc:
        raise ConfigError(f'fitness: {exc}') from None
    _check(s.profile in ga.PROFILES, 'profile', 'one of ' + ', '.join(ga.PROFILES), s.profile)
    _check(s.mode in MODES, 'mode', 'one of ' + ', '.join(MODES), s.mode)
    _check(s.storage in STORAGES, 'storage', 'one of ' + ', '.join(STORAGES), s.storage)
    _check(s.population_size >= 4, 'population_size', 'an integer >= 4', s.population_size)
    _check(s.max_generations >= 1, 'max_generations', 'an integer >= 1', s.max_generations)
    _check(s.stall_generations >= 1, 'stall_generations', 'an integer >= 1',
           s.stall_generations)
    _check(s.seed >= 0, 'seed', 'an integer >= 0', s.seed)
    _check(s.setpoint != 0.0, 'setpoint', 'non-zero (the metrics are relative to it)',
           s.setpoint)
    _check(s.horizon > 0.0, 'horizon', '> 0 s', s.horizon)
    _check(s.hybrid_top_k >= 1, 'hybrid_top_k', 'an integer >= 1', s.hybrid_top_k)
    _check(s.max_retries >= 0, 'max_retries', 'an integer >= 0', s.max_retries)
    _check(s.wait_timeout > 0.0, 'wait_timeout', '> 0 s', s.wait_timeout)
    _check(len(set(s.rigs)) == len(s.rigs), 'rigs', 'distinct namespaces', list(s.rigs))
    for rig in s.rigs:
        _check(rig.startswith('/'), 'rigs', "absolute namespaces such as '/' or '/rig0'",
               list(s.rigs))
    for name in ('controller', 'simulator'):
        _check(bool(getattr(s, name).strip('/')), name, 'a node name', getattr(s, name))
    return s


def rig_node(rig: str, node: str) -> str:
    """Return the fully qualified name of ``node`` inside rig namespace ``rig``."""
    return rig.rstrip('/') + '/' + node.strip('/')


def rig_topic(rig: str, topic: str) -> str:
    """Return the fully qualified name of a rig-relative topic."""
    return rig.rstrip('/') + '/' + topic


def params_yaml() -> str:
    """Render ``config/ga_tuner.yaml`` (every parameter with its default and description)."""
    lines = ['# ga_tuner parameters. Load with `ros2 run dcmotor_ros ga_tuner --ros-args '
             '--params-file config/ga_tuner.yaml`.', "'/**/ga_tuner':", '  ros__parameters:']
    for name, (default, unit, doc) in PARAMETERS.items():
        unit = f' [{unit}]' if unit else ''
        indent = '    '
        if name.startswith('bounds.'):
            if name == 'bounds.kp':
                lines.append('    # Gene ranges [low, high] (parameters bounds.kp ... bounds.wd)')
                lines.append('    bounds:')
            indent = '      '
            name = name[len('bounds.'):]
        lines.append(f'{indent}# {doc}{unit}')
        if isinstance(default, bool):
            text = 'true' if default else 'false'
        elif isinstance(default, str):
            text = "'" + default + "'"
        elif isinstance(default, list):
            text = '[' + ', '.join(repr(x) if isinstance(x, float) else f"'{x}'"
                                   for x in default) + ']'
        else:
            text = repr(default)
        lines.append(f'{indent}{name}: {text}')
    return '\n'.join(lines) + '\n'
