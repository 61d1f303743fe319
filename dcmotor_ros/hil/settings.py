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
from typing import Any, Mapping, NamedTuple

from dcmotor_ros.core import ga
from dcmotor_ros.core.config import check_value, field_specs, parameter
from dcmotor_ros.core.config import rule as config_rule
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.metrics import metric_names
from dcmotor_ros.core.objective import NOISE_BAND, Objective
from dcmotor_ros.core.problem import PAPER_BOUNDS
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT
from dcmotor_ros.outputs.files import ros_params_yaml

__all__ = ['Param', 'PARAMETERS', 'BOUNDS', 'SCHEMA', 'TunerSchema', 'MODES', 'TunerSettings',
           'from_mapping', 'check_run', 'rig_node', 'rig_topic', 'params_yaml', 'parse_gains']

MODES = ('model', 'hil', 'hybrid', 'calibrated')
STORAGES = ('mcap', 'sqlite3')


class Param(NamedTuple):
    """One ga_tuner parameter as the node declares it: default, unit, meaning, rule in words."""

    default: Any
    unit: str
    doc: str
    #: The rule in words (docs table, ParameterDescriptor.additional_constraints).
    rule: str = ''
    #: Only given at start-up (``--ros-args``); the others are writable while the node idles.
    read_only: bool = False


_GENES = ('kp', 'ki', 'kd', 'wd')
_BOUND_UNITS = {'kp': 'V/V', 'ki': '1/s', 'kd': 's', 'wd': 'rad/s'}


def _bounds_rule(gene: str) -> str:
    return f'[low, high] with 0 {"<" if gene == "wd" else "<="} low < high'


def _bounds_check(gene: str):
    def check(v: Any) -> str | None:
        ok = isinstance(v, (list, tuple)) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in v) and v[0] < v[1] and v[0] >= 0 and (gene != 'wd' or v[0] > 0)
        return None if ok else f'must be {_bounds_rule(gene)}, got {v!r}'
    return check


def _fitness(value: str) -> str | None:
    try:
        Objective.parse(value)
    except ValueError as exc:
        return str(exc)
    return None


def _non_zero(value: float) -> str | None:
    return None if value != 0.0 else f'must be non-zero (the metrics are relative to it), ' \
                                      f'got {value!r}'


def _fractions(value: tuple) -> str | None:
    if all(x != 0.0 and abs(x) <= 1.0 for x in value):
        return None
    return f'must be non-zero fractions with |x| <= 1, got {list(value)!r}'


def _node_name(value: str) -> str | None:
    return None if value.strip('/') else f'must be a node name, got {value!r}'


def _namespaces(value: tuple) -> str | None:
    if len(set(value)) != len(value):
        return f'must be distinct namespaces, got {list(value)!r}'
    if not all(rig.startswith('/') for rig in value):
        return f"must be absolute namespaces such as '/' or '/rig0', got {list(value)!r}"
    return None


def _gains(value: str) -> str | None:
    try:
        parse_gains(value)
    except ValueError as exc:
        return str(exc)
    return None


_p = parameter


@dataclasses.dataclass(frozen=True)
class TunerSettings:
    """
    Validated settings of a tuning run: the ga_tuner node's parameters (the schema).

    Each field is declared once with its default, unit, rule and meaning
    (:func:`~dcmotor_ros.core.config.parameter`, the mechanism of the core's parameter sets):
    the node's declarations and descriptors, the checks of :func:`from_mapping`,
    ``config/ga_tuner.yaml`` and the table of docs/ga_tuner.md come from them.  ``bounds``
    is the four parameters ``bounds.kp`` ... ``bounds.wd`` (:data:`BOUNDS`).
    """

    fitness: str = _p('itae', 'Objective: a metric (' + ', '.join(metric_names()) + ') or a '
                      'weighted sum such as itae+10*overshoot, on the tacho-measured velocity',
                      check=_fitness, rule='a metric or a weighted sum of metrics')
    measurement_noise_std: float = _p(
        0.0, 'Standard deviation of the white noise of the measured velocity the objective '
        f'scores: a sustained oscillation must swing more than {NOISE_BAND:g} times it, so '
        'that noise is not taken for a limit cycle; calibrated mode: the velocity noise '
        'identified replaces it', 'rad/s', ge=0.0)
    profile: str = _p('default', "GA profile: 'default' (differential variation, one-to-one "
                      "survival, polish) or 'matlab' (MATLAB ga as the paper ran it)",
                      choices=tuple(ga.PROFILES))
    population_size: int = _p(10, 'The live GA (mode hil, every individual scored on the live '
                              'loop): individuals per generation', ge=4)
    max_generations: int = _p(5, 'The live GA: maximum generations (default profile: the '
                              'budget is population_size x max_generations live runs)', ge=1)
    model_population_size: int = _p(50, 'The GA on a model (modes model, hybrid, calibrated): '
                                    'individuals per generation; a model evaluation costs '
                                    'about a millisecond, not a live run', ge=4)
    model_generations: int = _p(150, 'The GA on a model: maximum generations (the budget of '
                                'dcmotor tune: 50 x 150 model evaluations)', ge=1)
    stall_generations: int = _p(50, 'Stall window: when the best cost changed by <= 1e-6 '
                                '(relative, averaged) over this many generations, the matlab '
                                'profile stops and the default profile starts its polish', ge=1)
    seed: int = _p(0, 'Seed of the GA random generator', ge=0)
    min_phase_margin: float = _p(0.0, 'The GA on a model (modes model, hybrid, calibrated): '
                                 'smallest phase margin of the velocity loop on the model; '
                                 'gains with a smaller one are penalized like a violated '
                                 'constraint; 0: off; mode hil (no model) refuses a value > 0',
                                 'deg', ge=0.0, lt=180.0)
    bounds: tuple = tuple((n, *PAPER_BOUNDS[n]) for n in _GENES)
    setpoint: float = _p(DEFAULT_SETPOINT, 'Velocity setpoint step of every evaluation',
                         'rad/s', check=_non_zero, rule='non-zero')
    horizon: float = _p(2.0, 'Recorded (simulated) time of every evaluation', 's', gt=0.0)
    mode: str = _p('hil', "'model': GA on the in-process batch model; 'hil': every individual "
                   "scored on the live loop; 'hybrid': GA on the model read from the "
                   "simulator's parameters, the final top k re-scored on the live loop, best "
                   "HIL score wins; 'calibrated': identification experiments on the live loop, "
                   'GA on the identified model, the top k verified live, re-identified while '
                   'the model-vs-live gap exceeds calibration_tolerance (never reads the '
                   "simulator's parameters)", choices=MODES)
    hybrid_top_k: int = _p(3, 'Hybrid and calibrated modes: distinct best individuals of the '
                           'model verified on the live loop (per calibration round)', ge=1)
    calibration_tolerance: float = _p(0.02, 'Calibrated mode: largest relative gap |live - '
                                      'model| / model of the best verified gains that ends the '
                                      'calibration', gt=0.0, lt=1.0)
    calibration_rounds: int = _p(3, 'Calibrated mode: re-identifications (with the '
                                 'verification recordings added) after the first round, at '
                                 'most', ge=0)
    widen_bounds: bool = _p(True, 'Calibrated mode: when the best gains of the GA on the '
                            'identified model sit on an upper bound of kp, ki or kd or on the '
                            'lower bound of wd, widen that bound 4 x (within the controller\'s '
                            'own limits) and tune the model again, up to 6 times (a model run '
                            'costs seconds, not live runs); false: the bounds as given')
    calibration_steps: tuple = _p((1.0, -1.0, 0.25, -0.25, 0.02, -0.01), 'Calibrated mode: '
                                  'the identification experiments, setpoint steps as fractions '
                                  'of setpoint (one recording each, with the safe gains, over '
                                  'horizon)', check=_fractions, rule='non-zero, |x| <= 1')
    controller: str = _p('/pid_controller', 'Controller node, inside each rig namespace',
                         check=_node_name, rule='a node name')
    simulator: str = _p('/motor_sim', 'Simulator node, inside each rig namespace',
                        check=_node_name, rule='a node name')
    rigs: tuple = _p(('/',), 'Rig namespaces (a motor_sim + pid_controller pair each); '
                     'individuals are evaluated concurrently, one per rig', check=_namespaces,
                     rule='distinct absolute namespaces')
    bag_path: str = _p('', "rosbag2 directory to create (default: '<output_dir>/bag')")
    storage: str = _p('mcap', "Bag storage: 'mcap' (Jazzy's default) or 'sqlite3'",
                      choices=STORAGES)
    output_dir: str = _p('ga_tuner_results', 'Directory of results.json, pid_controller.yaml, '
                         'report.md, PNGs, the checkpoint and the bag')
    apply_best: bool = _p(False, 'At the end, set the best gains on every rig\'s controller')
    resume: str = _p('', 'Checkpoint to continue (its settings are used)')
    max_retries: int = _p(3, 'Retries of an evaluation whose recording has gaps or whose rig '
                          'died, before it is marked failed (penalized)', ge=0)
    wait_timeout: float = _p(30.0, 'Give up when a rig\'s nodes are missing for this long', 's',
                             gt=0.0)
    abort_current: float = _p(0.0, 'Safety supervisor: a measured |current| above this aborts '
                              'the evaluation (safe gains and setpoint 0 at once, penalized); '
                              "<= 0: 3 x the controller's current_limit", 'A',
                              rule='<= 0 means derived')
    abort_velocity: float = _p(0.0, 'Safety supervisor: a measured |velocity| above this aborts '
                               'the evaluation; <= 0: max(3 |setpoint|, |setpoint| + 10 rad/s)',
                               'rad/s', rule='<= 0 means derived')
    safe_gains: str = _p('', "Gains 'kp, ki, kd, wd' set on an abort and for rest by control; "
                         "'': the controller's gains when the tuner first sees it",
                         check=_gains, rule="'' or four finite numbers, kp, ki, kd >= 0, wd > 0")
    rest_velocity_tolerance: float = _p(1.5, 'At rest: |velocity| within this (rest by control, '
                                        'and the two ticks before every step); 4 steps of a '
                                        '10-bit tacho ADC over +-183 rad/s', 'rad/s', gt=0.0)
    rest_current_tolerance: float = _p(10.0, 'At rest: |current| within this', 'A', gt=0.0)
    rest_settle_time: float = _p(0.05, 'Rest by control (a rig without ~/reset): the loop must '
                                 'stay within the rest tolerances this long (simulation time)',
                                 's', ge=0.0)
    rest_timeout: float = _p(10.0, 'Rest by control: give the attempt up (retried) when the '
                             'loop is not at rest after this much simulation time', 's', gt=0.0)
    autostart: bool = _p(True, 'true: run one tuning at start-up and exit when it ends; false: '
                         'stay up idle, run a tuning on each ~/start call', read_only=True)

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


#: The specs of ``bounds.kp`` ... ``bounds.wd``: the range of each gene, [low, high].
BOUNDS: dict[str, dict[str, Any]] = {
    f'bounds.{g}': {'default': [*PAPER_BOUNDS[g]], 'type': list, 'unit': _BOUND_UNITS[g],
                    'doc': f'Range [low, high] of {g}' + (' (> 0)' if g == 'wd' else ''),
                    'check': _bounds_check(g), 'rule': _bounds_rule(g), 'read_only': False}
    for g in _GENES}


def _doc_rule(spec: Mapping[str, Any]) -> str:
    """Say a parameter's rule in words, as the docs table and the descriptor do."""
    kind = spec['type']
    if kind is bool:
        return 'true or false'
    stated = spec.get('rule') or ''
    if spec.get('choices'):
        return config_rule(spec)
    bounds = config_rule(spec)
    if kind is str:
        head = '' if stated else 'any string'
    elif kind is tuple:
        head = 'a non-empty list of ' + ('numbers' if isinstance(spec['default'][0], float)
                                         else 'strings')
    else:
        head = 'integer' if kind is int else 'finite'
    head = ' '.join(t for t in (head, bounds) if t)
    return ', '.join(t for t in (head, stated) if t)


def _plain(default: Any) -> Any:
    return list(default) if isinstance(default, tuple) else default


def _parameters() -> dict[str, Param]:
    specs = {n: sp for n, sp in field_specs(TunerSettings).items()}
    out: dict[str, Param] = {}
    for name, spec in specs.items():
        if name == 'bounds':
            continue
        out[name] = Param(_plain(spec['default']), spec['unit'], spec['doc'], _doc_rule(spec),
                          spec['read_only'])
        if name == 'min_phase_margin':  # the gene ranges follow the GA's own settings
            out.update({n: Param(b['default'], b['unit'], b['doc'], b['rule'])
                        for n, b in BOUNDS.items()})
    return out


#: name -> :class:`Param`: the parameters the node declares, in the order of the docs table.
PARAMETERS: dict[str, Param] = _parameters()


def from_mapping(values: Mapping[str, Any]) -> TunerSettings:
    """
    Build validated settings from parameter values (``bounds.kp`` or ``bounds`` dict keys).

    Every value is checked against its declaration (:class:`TunerSettings`, :data:`BOUNDS`),
    all or nothing.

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
    for gene in _GENES:
        key = f'bounds.{gene}'
        if key in values:
            v = values.pop(key)
            broken = BOUNDS[key]['check'](v)
            if broken:
                raise ConfigError(f'{key}: {broken}')
            bounds[gene] = (float(v[0]), float(v[1]))
    kw: dict[str, Any] = {'bounds': tuple((n, *bounds[n]) for n in _GENES)}
    for name, value in values.items():
        kw[name] = check_value(TunerSettings, name, value)
    return TunerSettings(**kw)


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
    return ros_params_yaml(
        '/**/ga_tuner',
        ((name, p.default, p.doc + (f' [{p.unit}]' if p.unit else ''))
         for name, p in PARAMETERS.items()),
        ['ga_tuner parameters. Load with `ros2 run dcmotor_ros ga_tuner --ros-args '
         '--params-file config/ga_tuner.yaml`.'],
        {'bounds': 'Gene ranges [low, high] (parameters bounds.kp ... bounds.wd)'})
