# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``ga_tuner`` node's parameters: names, defaults, units, rules, in one table.

The node declares its ROS parameters from :data:`PARAMETERS` through :data:`SCHEMA` and
:class:`~dcmotor_ros.ros.params.ParameterBinding` (a ParameterDescriptor each, with the unit,
the rule and the read-only flag), ``config/ga_tuner.yaml`` and the table of docs/ga_tuner.md
are written from it, and :func:`from_mapping` turns a mapping of them into a validated, frozen
:class:`TunerSettings`.
"""

from __future__ import annotations

import array
import dataclasses
import math
import os
from typing import Any, Mapping, NamedTuple, Sequence

from dcmotor_ros.core import ga
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.metrics import metric_names
from dcmotor_ros.core.objective import NOISE_BAND, Objective
from dcmotor_ros.core.problem import PAPER_BOUNDS, check_min_phase_margin
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT

__all__ = ['Param', 'PARAMETERS', 'SCHEMA', 'TunerSchema', 'MODES', 'TunerSettings',
           'from_mapping', 'check_run', 'rig_node', 'rig_topic', 'params_yaml', 'parse_gains']

MODES = ('model', 'hil', 'hybrid', 'calibrated')
STORAGES = ('mcap', 'sqlite3')


class Param(NamedTuple):
    """One ga_tuner parameter: its default (the type follows it), unit, meaning and rule."""

    default: Any
    unit: str
    doc: str
    #: The rule in words (docs table, ParameterDescriptor.additional_constraints).
    rule: str = ''
    #: Only given at start-up (``--ros-args``); the others are writable while the node idles.
    read_only: bool = False


def _bounds(gene: str, unit: str) -> Param:
    low = '0 < low' if gene == 'wd' else '0 <= low'
    return Param([*PAPER_BOUNDS[gene]], unit, f'Range [low, high] of {gene}' +
                 (' (> 0)' if gene == 'wd' else ''), f'[low, high], {low} < high')


_INT = 'integer >= {}'.format

#: name -> :class:`Param`: the schema the node declares its parameters from.
PARAMETERS: dict[str, Param] = {
    'fitness': Param('itae', '', 'Objective: a metric (' + ', '.join(metric_names()) + ') or a '
                     'weighted sum such as itae+10*overshoot, on the tacho-measured velocity',
                     'a metric or a weighted sum of metrics'),
    'measurement_noise_std': Param(0.0, 'rad/s', 'Standard deviation of the white noise of '
                                   'the measured velocity the objective scores: a sustained '
                                   f'oscillation must swing more than {NOISE_BAND:g} times it, '
                                   'so that noise is not taken for a limit cycle; calibrated '
                                   'mode: the velocity noise identified replaces it',
                                   'finite >= 0'),
    'profile': Param('default', '', "GA profile: 'default' (differential variation, "
                     "one-to-one survival, polish) or 'matlab' (MATLAB ga as the paper ran it)",
                     'one of ' + ', '.join(ga.PROFILES)),
    'population_size': Param(10, '', 'The live GA (mode hil, every individual scored on '
                             'the live loop): individuals per generation', _INT(4)),
    'max_generations': Param(5, '', 'The live GA: maximum generations (default profile: '
                             'the budget is population_size x max_generations live runs)',
                             _INT(1)),
    'model_population_size': Param(50, '', 'The GA on a model (modes model, hybrid, '
                                   'calibrated): individuals per generation; a model '
                                   'evaluation costs about a millisecond, not a live run',
                                   _INT(4)),
    'model_generations': Param(150, '', 'The GA on a model: maximum generations (the budget '
                               'of dcmotor tune: 50 x 150 model evaluations)', _INT(1)),
    'stall_generations': Param(50, '', 'Stall window: when the best cost changed by <= 1e-6 '
                               '(relative, averaged) over this many generations, the matlab '
                               'profile stops and the default profile starts its polish',
                               _INT(1)),
    'seed': Param(0, '', 'Seed of the GA random generator', _INT(0)),
    'min_phase_margin': Param(0.0, 'deg', 'The GA on a model (modes model, hybrid, '
                              'calibrated): smallest phase margin of the velocity loop on the '
                              'model; gains with a smaller one are penalized like a violated '
                              'constraint; 0: off; mode hil (no model) refuses a value > 0',
                              'finite, 0 <= x < 180'),
    'bounds.kp': _bounds('kp', 'V/V'),
    'bounds.ki': _bounds('ki', '1/s'),
    'bounds.kd': _bounds('kd', 's'),
    'bounds.wd': _bounds('wd', 'rad/s'),
    'setpoint': Param(DEFAULT_SETPOINT, 'rad/s', 'Velocity setpoint step of every evaluation',
                      'finite, non-zero'),
    'horizon': Param(2.0, 's', 'Recorded (simulated) time of every evaluation', 'finite > 0'),
    'mode': Param('hil', '', "'model': GA on the in-process batch model; 'hil': every "
                  "individual scored on the live loop; 'hybrid': GA on the model read from the "
                  "simulator's parameters, the final top k re-scored on the live loop, best HIL "
                  "score wins; 'calibrated': identification experiments on the live loop, GA on "
                  'the identified model, the top k verified live, re-identified while the '
                  "model-vs-live gap exceeds calibration_tolerance (never reads the simulator's "
                  'parameters)', 'one of ' + ', '.join(MODES)),
    'hybrid_top_k': Param(3, '', 'Hybrid and calibrated modes: distinct best individuals of the '
                          'model verified on the live loop (per calibration round)', _INT(1)),
    'calibration_tolerance': Param(0.02, '', 'Calibrated mode: largest relative gap |live - '
                                   'model| / model of the best verified gains that ends the '
                                   'calibration', 'finite, > 0 and < 1'),
    'calibration_rounds': Param(3, '', 'Calibrated mode: re-identifications (with the '
                                'verification recordings added) after the first round, at most',
                                _INT(0)),
    'widen_bounds': Param(True, '', 'Calibrated mode: when the best gains of the GA on the '
                          'identified model sit on an upper bound of kp, ki or kd or on the '
                          'lower bound of wd, widen that bound 4 x (within the controller\'s '
                          'own limits) and tune the model again, up to 6 times (a model run '
                          'costs seconds, not live runs); false: the bounds as given',
                          'true or false'),
    'calibration_steps': Param([1.0, -1.0, 0.25, -0.25, 0.02, -0.01], '', 'Calibrated mode: the '
                               'identification experiments, setpoint steps as fractions of '
                               'setpoint (one recording each, with the safe gains, over horizon)',
                               'non-empty list of finite non-zero numbers, |x| <= 1'),
    'controller': Param('/pid_controller', '', 'Controller node, inside each rig namespace',
                        'a node name'),
    'simulator': Param('/motor_sim', '', 'Simulator node, inside each rig namespace',
                       'a node name'),
    'rigs': Param(['/'], '', 'Rig namespaces (a motor_sim + pid_controller pair each); '
                  'individuals are evaluated concurrently, one per rig',
                  'distinct absolute namespaces'),
    'bag_path': Param('', '', "rosbag2 directory to create (default: '<output_dir>/bag')",
                      'any string'),
    'storage': Param('mcap', '', "Bag storage: 'mcap' (Jazzy's default) or 'sqlite3'",
                     'one of ' + ', '.join(STORAGES)),
    'output_dir': Param('ga_tuner_results', '', 'Directory of results.json, '
                        'pid_controller.yaml, report.md, PNGs, the checkpoint and the bag',
                        'any string'),
    'apply_best': Param(False, '', 'At the end, set the best gains on every rig\'s controller',
                        'true or false'),
    'resume': Param('', '', 'Checkpoint to continue (its settings are used)', 'any string'),
    'max_retries': Param(3, '', 'Retries of an evaluation whose recording has gaps or whose '
                         'rig died, before it is marked failed (penalized)', _INT(0)),
    'wait_timeout': Param(30.0, 's', 'Give up when a rig\'s nodes are missing for this long',
                          'finite > 0'),
    'abort_current': Param(0.0, 'A', 'Safety supervisor: a measured |current| above this '
                           'aborts the evaluation (safe gains and setpoint 0 at once, '
                           "penalized); <= 0: 3 x the controller's current_limit",
                           'finite; <= 0 means derived'),
    'abort_velocity': Param(0.0, 'rad/s', 'Safety supervisor: a measured |velocity| above this '
                            'aborts the evaluation; <= 0: max(3 |setpoint|, |setpoint| + 10 '
                            'rad/s)', 'finite; <= 0 means derived'),
    'safe_gains': Param('', '', "Gains 'kp, ki, kd, wd' set on an abort and for rest by "
                        "control; '': the controller's gains when the tuner first sees it",
                        "'' or four finite numbers, kp, ki, kd >= 0, wd > 0"),
    'rest_velocity_tolerance': Param(1.5, 'rad/s', 'At rest: |velocity| within this (rest by '
                                     'control, and the two ticks before every step); 4 steps of '
                                     'a 10-bit tacho ADC over +-183 rad/s', 'finite > 0'),
    'rest_current_tolerance': Param(10.0, 'A', 'At rest: |current| within this', 'finite > 0'),
    'rest_settle_time': Param(0.05, 's', 'Rest by control (a rig without ~/reset): the loop '
                              'must stay within the rest tolerances this long (simulation time)',
                              'finite >= 0'),
    'rest_timeout': Param(10.0, 's', 'Rest by control: give the attempt up (retried) when the '
                          'loop is not at rest after this much simulation time', 'finite > 0'),
    'autostart': Param(True, '', 'true: run one tuning at start-up and exit when it ends; '
                       'false: stay up idle, run a tuning on each ~/start call',
                       'true or false', read_only=True),
}


@dataclasses.dataclass(frozen=True)
class TunerSettings:
    """Validated settings of a tuning run (see :data:`PARAMETERS` for meanings and units)."""

    fitness: str = PARAMETERS['fitness'][0]
    measurement_noise_std: float = PARAMETERS['measurement_noise_std'][0]
    profile: str = PARAMETERS['profile'][0]
    population_size: int = PARAMETERS['population_size'][0]
    max_generations: int = PARAMETERS['max_generations'][0]
    model_population_size: int = PARAMETERS['model_population_size'][0]
    model_generations: int = PARAMETERS['model_generations'][0]
    stall_generations: int = PARAMETERS['stall_generations'][0]
    seed: int = PARAMETERS['seed'][0]
    min_phase_margin: float = PARAMETERS['min_phase_margin'][0]
    bounds: tuple = tuple((n, *PAPER_BOUNDS[n]) for n in ('kp', 'ki', 'kd', 'wd'))
    setpoint: float = DEFAULT_SETPOINT
    horizon: float = PARAMETERS['horizon'][0]
    mode: str = PARAMETERS['mode'][0]
    hybrid_top_k: int = PARAMETERS['hybrid_top_k'][0]
    calibration_tolerance: float = PARAMETERS['calibration_tolerance'][0]
    calibration_rounds: int = PARAMETERS['calibration_rounds'][0]
    widen_bounds: bool = PARAMETERS['widen_bounds'][0]
    calibration_steps: tuple = tuple(PARAMETERS['calibration_steps'][0])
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
    abort_current: float = PARAMETERS['abort_current'][0]
    abort_velocity: float = PARAMETERS['abort_velocity'][0]
    safe_gains: str = PARAMETERS['safe_gains'][0]
    rest_velocity_tolerance: float = PARAMETERS['rest_velocity_tolerance'][0]
    rest_current_tolerance: float = PARAMETERS['rest_current_tolerance'][0]
    rest_settle_time: float = PARAMETERS['rest_settle_time'][0]
    rest_timeout: float = PARAMETERS['rest_timeout'][0]
    autostart: bool = True

    @property
    def bounds_dict(self) -> dict[str, tuple[float, float]]:
        """Return ``gene -> (low, high)``."""
        return {n: (lo, hi) for n, lo, hi in self.bounds}

    @property
    def checkpoint(self) -> str:
        """Checkpoint written after every generation."""
        return os.path.join(self.output_dir, 'checkpoint.json')

    def objective(self) -> Objective:
        """Return the objective of the run: ``fitness`` with ``measurement_noise_std``."""
        return Objective.parse(self.fitness, noise_std=self.measurement_noise_std)

    def to_dict(self) -> dict:
        """Return JSON-ready settings (bounds as ``{gene: [low, high]}``)."""
        d = dataclasses.asdict(self)
        d['bounds'] = {n: [lo, hi] for n, lo, hi in self.bounds}
        d['rigs'] = list(self.rigs)
        d['calibration_steps'] = list(self.calibration_steps)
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
        elif isinstance(default, list) and isinstance(default[0], float):
            # A ROS double array arrives as array.array('d'): any sequence of numbers.
            _check(isinstance(value, Sequence) and not isinstance(value, str) and
                   len(value) > 0 and
                   all(isinstance(x, (int, float)) and not isinstance(x, bool) and
                       math.isfinite(x) for x in value), name,
                   'a non-empty list of finite numbers', value)
            value = tuple(float(x) for x in value)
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
    _check(s.measurement_noise_std >= 0.0, 'measurement_noise_std', '>= 0 rad/s',
           s.measurement_noise_std)
    _check(s.profile in ga.PROFILES, 'profile', 'one of ' + ', '.join(ga.PROFILES), s.profile)
    _check(s.mode in MODES, 'mode', 'one of ' + ', '.join(MODES), s.mode)
    _check(s.storage in STORAGES, 'storage', 'one of ' + ', '.join(STORAGES), s.storage)
    _check(s.population_size >= 4, 'population_size', 'an integer >= 4', s.population_size)
    _check(s.max_generations >= 1, 'max_generations', 'an integer >= 1', s.max_generations)
    _check(s.model_population_size >= 4, 'model_population_size', 'an integer >= 4',
           s.model_population_size)
    _check(s.model_generations >= 1, 'model_generations', 'an integer >= 1',
           s.model_generations)
    _check(s.stall_generations >= 1, 'stall_generations', 'an integer >= 1',
           s.stall_generations)
    _check(s.seed >= 0, 'seed', 'an integer >= 0', s.seed)
    try:
        check_min_phase_margin(s.min_phase_margin)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _check(s.setpoint != 0.0, 'setpoint', 'non-zero (the metrics are relative to it)',
           s.setpoint)
    _check(s.horizon > 0.0, 'horizon', '> 0 s', s.horizon)
    _check(s.hybrid_top_k >= 1, 'hybrid_top_k', 'an integer >= 1', s.hybrid_top_k)
    _check(0.0 < s.calibration_tolerance < 1.0, 'calibration_tolerance', 'in (0, 1)',
           s.calibration_tolerance)
    _check(s.calibration_rounds >= 0, 'calibration_rounds', 'an integer >= 0',
           s.calibration_rounds)
    _check(all(x != 0.0 and abs(x) <= 1.0 for x in s.calibration_steps), 'calibration_steps',
           'non-zero fractions with |x| <= 1', list(s.calibration_steps))
    _check(s.max_retries >= 0, 'max_retries', 'an integer >= 0', s.max_retries)
    _check(s.wait_timeout > 0.0, 'wait_timeout', '> 0 s', s.wait_timeout)
    for name in ('rest_velocity_tolerance', 'rest_current_tolerance', 'rest_timeout'):
        _check(getattr(s, name) > 0.0, name, '> 0', getattr(s, name))
    _check(s.rest_settle_time >= 0.0, 'rest_settle_time', '>= 0 s', s.rest_settle_time)
    try:
        parse_gains(s.safe_gains)
    except ValueError as exc:
        raise ConfigError(f'safe_gains: {exc}') from None
    _check(len(set(s.rigs)) == len(s.rigs), 'rigs', 'distinct namespaces', list(s.rigs))
    for rig in s.rigs:
        _check(rig.startswith('/'), 'rigs', "absolute namespaces such as '/' or '/rig0'",
               list(s.rigs))
    for name in ('controller', 'simulator'):
        _check(bool(getattr(s, name).strip('/')), name, 'a node name', getattr(s, name))
    return s


def check_run(s: TunerSettings) -> None:
    """
    Refuse settings that are valid one by one but cannot run together.

    ``min_phase_margin`` constrains the GA on a model: mode ``hil`` has none.

    Raises
    ------
    ConfigError
        Naming the setting.

    """
    if s.mode == 'hil' and s.min_phase_margin > 0:
        raise ConfigError(f'min_phase_margin: {s.min_phase_margin:g} deg constrains the GA on a '
                          "model (modes model, hybrid, calibrated); mode 'hil' scores every "
                          'individual live and has no model: set it to 0 or use another mode')


def parse_gains(text: str) -> tuple[float, float, float, float] | None:
    """
    Parse ``'kp, ki, kd, wd'`` (commas or spaces); ``''`` gives None (the controller's gains).

    Raises
    ------
    ValueError
        When the text is not four finite numbers, kp, ki, kd >= 0 and wd > 0.

    """
    parts = text.replace(',', ' ').split()
    if not parts:
        return None
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f'not four numbers: {text!r}') from None
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or \
            min(values[:3]) < 0 or values[3] <= 0:
        raise ValueError(f'four finite numbers kp, ki, kd >= 0 and wd > 0, got {text!r}')
    return values  # type: ignore[return-value]


def _param_value(name: str, value: Any) -> Any:
    """
    Return a parameter value as plain Python of its parameter's type.

    rclpy gives arrays as ``array.array``; an integer stands for a float (``[0, 20]``).
    """
    default = PARAMETERS[name].default if name in PARAMETERS else None
    if isinstance(value, (array.array, tuple)):
        value = list(value)
    whole = (lambda v: isinstance(v, int) and not isinstance(v, bool))
    if isinstance(default, float) and whole(value):
        return float(value)
    if isinstance(default, list) and isinstance(default[0], float) and isinstance(value, list):
        return [float(v) if whole(v) else v for v in value]
    return value


class TunerSchema:
    """
    The ga_tuner's parameters as a schema of :class:`~dcmotor_ros.ros.params.ParameterBinding`.

    The same interface as the core's parameter dataclasses have through
    :mod:`dcmotor_ros.core.config` (``field_specs``, ``check_value``, ``from_mapping``,
    ``replace``): what a node needs to declare, describe, check and apply its parameters.
    """

    name = 'ga_tuner'

    def specs(self) -> dict[str, dict[str, Any]]:
        """Return ``name -> {'default', 'type', 'doc', 'unit', 'rule', 'read_only'}``."""
        return {name: {'default': p.default, 'type': type(p.default), 'doc': p.doc,
                       'unit': p.unit, 'rule': p.rule, 'read_only': p.read_only}
                for name, p in PARAMETERS.items()}

    def check(self, name: str, value: Any) -> Any:
        """Check one value alone (the others at their defaults); return it as plain Python."""
        value = _param_value(name, value)
        from_mapping({name: value})
        return value

    def build(self, values: Mapping[str, Any], where: str = '') -> TunerSettings:
        """Return the settings of parameter values; a ConfigError is prefixed ``where``."""
        try:
            return from_mapping({k: _param_value(k, v) for k, v in values.items()})
        except ConfigError as exc:
            raise ConfigError(f'{where}: {exc}' if where else str(exc)) from None

    def replace(self, settings: TunerSettings, changes: Mapping[str, Any]) -> TunerSettings:
        """Return ``settings`` with parameter values ``changes``, checked together."""
        changed = {k: _param_value(k, v) for k, v in changes.items()}
        return from_mapping({**settings.to_dict(), **changed})


#: The schema the ga_tuner node binds its parameters with.
SCHEMA = TunerSchema()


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
    for name, (default, unit, doc, *_) in PARAMETERS.items():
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
