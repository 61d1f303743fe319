# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Typed, validated parameters of the drive and of its controller.

Every parameter is a field of a frozen dataclass whose metadata (unit, description, physical
range, allowed names) is the single source of truth: the YAML loader validates against it, the
ROS nodes declare their parameters from it and the docs' tables are written from it.

The files read here are ROS 2 parameter files (``--ros-args --params-file``), which may hold
several nodes' sections; :func:`read_params_file` returns what rcl gives one node in one
namespace (its Notes give the rules).  Unknown keys, wrong types and non-physical values raise
:class:`~dcmotor_ros.core.errors.ConfigError` naming the key and the file, and nothing is
returned half-loaded.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
from typing import Any, Callable, Mapping, Sequence

import yaml

from .errors import ConfigError


class _Loader(yaml.SafeLoader):
    """Safe YAML loader that reads ``1e-3`` as a float, as the ROS 2 parameter parser does."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'''),
    list('-+0123456789.'))

__all__ = [
    'PlantParams', 'SimNodeParams', 'ControllerParams', 'ControllerNodeParams',
    'SchedulingParams', 'parse_cpulist', 'format_cpulist',
    'read_params_file', 'section_pattern', 'PARAMS_KEY', 'from_mapping', 'replace',
    'check_value', 'field_specs', 'rule', 'parameter', 'ROS_KEYS',
    'PAPER_GAINS', 'ANTIWINDUP_MODES', 'DERIVATIVE_MODES',
]

ANTIWINDUP_MODES = ('back_calculation', 'conditional', 'none')
DERIVATIVE_MODES = ('error', 'measurement')

#: Optimized gains of the seed paper's Table 4 (kp, ki, kd, wd); ITSE and squared error are not
#: given in the paper.
PAPER_GAINS = {
    'itae': (9.917, 7.689, 3.804, 2.019),
    'peak_overshoot': (9.039, 3.734, 8.223, 3.086),
    'abs_error': (8.883, 1.642, 7.605, 3.117),
}

#: Parameters that rclpy itself declares or interprets; a node accepts them without a schema
#: and a parameter file may hold them.
ROS_KEYS = frozenset({'use_sim_time', 'start_type_description_service'})


def parameter(default: Any, doc: str, unit: str = '', *, gt: float | None = None,
              ge: float | None = None, lt: float | None = None, le: float | None = None,
              choices: tuple[str, ...] | None = None,
              check: Callable[[Any], str | None] | None = None, rule: str | None = None,
              read_only: bool = False) -> Any:
    """
    Declare a parameter: a dataclass field with its description, unit and rule.

    The type is the default's (a tuple: a list of the type of its first item, never empty).
    ``gt``, ``ge``, ``lt``, ``le`` bound a number (each item of a list of numbers); ``choices``
    the values of a string.  ``check(value)``, for a rule the bounds cannot say, returns why
    the value breaks it (``'must be non-zero, got 0.0'``) or None; ``rule`` says the rule in
    the docs.
    ``read_only``: given at start-up only.
    """
    meta = {'doc': doc, 'unit': unit, 'gt': gt, 'ge': ge, 'lt': lt, 'le': le,
            'choices': choices, 'check': check, 'rule': rule, 'read_only': read_only}
    return dataclasses.field(default=default, metadata=meta)


_p = parameter

_BOUND_OPS = (('gt', '>'), ('ge', '>='), ('lt', '<'), ('le', '<='))


def rule(spec: Mapping[str, Any], quoted: bool = False) -> str:
    """
    Say the rule of a field in words: ``'> 0 and <= 1'``, ``'one of a, b'`` ('' when none).

    ``quoted`` writes the choices as Python literals (``one of 'a', 'b'``), as error messages do.
    A rule a field states in words (its ``check``'s) is not said here.
    """
    if spec.get('choices'):
        return 'one of ' + ', '.join(repr(c) if quoted else c for c in spec['choices'])
    return ' and '.join(f'{op} {spec[key]:g}' for key, op in _BOUND_OPS
                        if spec.get(key) is not None)


def _number_rule(spec: Mapping[str, Any]) -> str:
    return ('a finite number ' + rule(spec)).rstrip()


def _int_rule(spec: Mapping[str, Any]) -> str:
    """Say the range of an integer field in words."""
    return ' and '.join(f'{op} {spec[key]:g}' for key, op in _BOUND_OPS
                        if spec.get(key) is not None)


def _within(spec: Mapping[str, Any], value: float) -> bool:
    """Return whether ``value`` keeps the bounds of ``spec``."""
    return all(spec.get(key) is None or test(value, spec[key]) for key, test in (
        ('gt', lambda v, b: v > b), ('ge', lambda v, b: v >= b), ('lt', lambda v, b: v < b),
        ('le', lambda v, b: v <= b)))


def field_specs(cls: type) -> dict[str, dict[str, Any]]:
    """
    Describe the fields of a parameter dataclass.

    Returns
    -------
    dict
        ``name -> {'default', 'type', 'doc', 'unit', 'gt', 'ge', 'le', 'choices'}``.

    """
    return {name: dict(spec) for name, spec in _specs(cls).items()}


@functools.lru_cache(maxsize=None)
def _specs(cls: type) -> dict[str, dict[str, Any]]:
    """:func:`field_specs`, once per class (shared: read, never modify)."""
    out = {}
    for f in dataclasses.fields(cls):
        spec = dict(f.metadata)
        spec['default'] = f.default
        spec['type'] = type(f.default)
        out[f.name] = spec
    return out


def check_value(cls: type, name: str, value: Any) -> Any:
    """
    Check one value against the rule of field ``name`` of ``cls``.

    Returns
    -------
    The value converted to the field's type (an int given for a float becomes a float).

    Raises
    ------
    ConfigError
        Naming the field and the rule when the value is of the wrong type or out of range.

    """
    specs = _specs(cls)
    if name not in specs:
        raise ConfigError(f'{name}: unknown parameter (known: {", ".join(sorted(specs))})')
    spec = specs[name]
    kind = spec['type']
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f'{name}: must be {_number_rule(spec)}, got {value!r}')
        value = float(value)
        if not math.isfinite(value) or not _within(spec, value):
            raise ConfigError(f'{name}: must be {_number_rule(spec)}, got {value!r}')
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f'{name}: must be an integer, got {value!r}')
        if not _within(spec, value):
            raise ConfigError(f'{name}: must be an integer {_int_rule(spec)}, got {value!r}')
    elif kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f'{name}: must be true or false, got {value!r}')
    elif kind is str:
        if not isinstance(value, str) or (spec['choices'] and value not in spec['choices']):
            # A number given on the command line (-p name:=1) arrives as a number.
            hint = (f" (a number as a string: -p {name}:=\"'{value}'\")"
                    if isinstance(value, (int, float)) and not isinstance(value, bool) else '')
            raise ConfigError(f'{name}: must be {rule(spec, quoted=True) or "a string"}, '
                              f'got {value!r}{hint}')
    elif kind is tuple:
        value = _check_list(name, spec, value)
    check = spec.get('check')
    if check is not None:
        broken = check(value)
        if broken:
            raise ConfigError(f'{name}: {broken}')
    return value


def _check_list(name: str, spec: Mapping[str, Any], value: Any) -> tuple:
    """Check a list parameter (its items of the type of the default's first); return a tuple."""
    item = type(spec['default'][0])
    given = value
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not len(value):
        value = None
    elif item is float:
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
               for x in value):
            value = tuple(float(x) for x in value)
        else:
            value = None
    elif all(isinstance(x, item) for x in value):
        value = tuple(value)
    else:
        value = None
    if value is None:
        what = 'finite numbers' if item is float else 'strings'
        raise ConfigError(f'{name}: must be a non-empty list of {what}, got {given!r}')
    if item is float and not all(_within(spec, x) for x in value):
        raise ConfigError(f'{name}: must be a list of numbers {rule(spec)}, got {list(value)!r}')
    return value


def _validate(obj: Any) -> None:
    for f in dataclasses.fields(obj):
        value = check_value(type(obj), f.name, getattr(obj, f.name))
        object.__setattr__(obj, f.name, value)


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """
    The drive of the seed paper (Tables 1 and 3) and its sample rate.

    Defaults are the paper's values.  States and signals are SI: volts, amperes, rad/s, N m.

    Bounds keep the discretized model meaningful: from a micro-motor to a mill
    drive, inertia 1e-7 to 1e4 kg m^2, inductance 1e-7 to 1e2 H, resistance 1e-6 to 1e4 Ohm,
    motor constant 1e-4 to 1e3 N m/A, viscous friction up to 1e4 N m/(rad/s); time constants
    100 ns to 1000 s; gains 1e-3 to 1e4 (converter) and 1e-6 to 1e2 V per unit (sensors); the
    converter input up to 1 kV; 1 Hz to 1 MHz.  Beyond them, the matrix exponential of the
    zero-order hold under- or overflows (an inertia of 1e-300 kg m^2 gives NaN velocities).  The
    discretized matrices are checked too (:func:`~dcmotor_ros.core.plant.check_discrete`).
    The rig effects: friction torques up to 1e4 N m, noise up to 1e6 (rad/s or A), sensor
    range and dead zone up to 1 kV, a resistance coefficient up to 1/K, thermal resistance up to
    1e3 K/W and time constant 1 ms to 1e7 s, trip current up to 1e7 A and time up to an hour.
    """

    rate_hz: float = _p(1000.0, 'Sample and PWM rate; the plant is discretized exactly '
                        '(zero-order hold) at 1/rate_hz', 'Hz', ge=1.0, le=1e6)
    converter_gain: float = _p(48.0, 'H-bridge gain, 240 V / 5 V', 'V/V', ge=1e-3, le=1e4)
    converter_time_constant: float = _p(0.5e-3, 'H-bridge first-order lag', 's', ge=1e-7,
                                        le=1e3)
    input_limit: float = _p(5.0, 'Converter control input saturation, +-', 'V', ge=1e-3,
                            le=1e3)
    armature_resistance: float = _p(0.0099, 'Armature resistance Ra', 'Ohm', ge=1e-6, le=1e4)
    armature_inductance: float = _p(0.73e-3, 'Armature inductance La', 'H', ge=1e-7, le=1e2)
    motor_constant: float = _p(1.23, 'Back-emf and torque constant K', 'V/(rad/s) = N m/A',
                               ge=1e-4, le=1e3)
    inertia: float = _p(1.94, 'Moment of inertia J', 'kg m^2', ge=1e-7, le=1e4)
    viscous_friction: float = _p(0.0, 'Viscous friction b', 'N m/(rad/s)', ge=0.0, le=1e4)
    current_sensor_gain: float = _p(5.0 / 523.0, 'Current sensor gain, 5/523', 'V/A',
                                    ge=1e-6, le=1e2)
    current_sensor_time_constant: float = _p(0.8e-3, 'Current sensor lag', 's', ge=1e-7,
                                             le=1e3)
    tacho_gain: float = _p(5.0 / 183.26, 'Tacho-generator gain, 5/183.26', 'V/(rad/s)',
                           ge=1e-6, le=1e2)
    tacho_time_constant: float = _p(25e-3, 'Tacho-generator lag', 's', ge=1e-7, le=1e3)
    # -- a rig that is not the model (docs/rigs.md); every default leaves the paper's drive --
    coulomb_friction: float = _p(0.0, 'Kinetic (Coulomb) friction torque T_C', 'N m', ge=0.0,
                                 le=1e4)
    breakaway_friction: float = _p(0.0, 'Static friction at standstill T_brk; 0 means equal '
                                   'to coulomb_friction, else must be >= it', 'N m', ge=0.0,
                                   le=1e4)
    stribeck_velocity: float = _p(0.1, 'Velocity scale w_s of the Stribeck fall from breakaway '
                                  'to Coulomb friction', 'rad/s', ge=1e-6,
                                  le=1e4)
    command_delay: int = _p(0, 'Extra transport/computation delay: the command answering tick '
                            'k is applied over [k + d, k + d + 1)', 'ticks', ge=0, le=1000)
    velocity_noise_std: float = _p(0.0, 'Standard deviation of white noise added to the '
                                   'measured (tacho) velocity', 'rad/s', ge=0.0,
                                   le=1e6)
    current_noise_std: float = _p(0.0, 'Standard deviation of white noise added to the '
                                  'measured current', 'A', ge=0.0, le=1e6)
    noise_seed: int = _p(0, 'Seed of the generator of the tacho and current noise', ge=0)
    adc_bits: int = _p(0, 'Quantization of both sensor signals over +-sensor_full_scale '
                       '(2^adc_bits codes); 0 = ideal', 'bits', ge=0, le=32)
    sensor_full_scale: float = _p(0.0, 'Sensor voltage range, +-; both measurements saturate '
                                  'there (5 V: 523 A, 183.26 rad/s); 0 = no saturation', 'V',
                                  ge=0.0, le=1e3)
    converter_dead_zone: float = _p(0.0, 'Converter input magnitude below which the bridge '
                                    'outputs 0 V (linear beyond it, offset by the dead zone); '
                                    'after the input saturation', 'V', ge=0.0,
                                    le=1e3)
    resistance_temperature_coefficient: float = _p(
        0.0, 'alpha of Ra(T) = Ra (1 + alpha (T - ambient_temperature)); copper 0.00393', '1/K',
        ge=0.0, le=1.0)
    thermal_resistance: float = _p(0.0, 'Winding-to-ambient thermal resistance: the winding '
                                   'heats by the copper losses i^2 Ra(T) over it; 0 = no '
                                   'heating', 'K/W', ge=0.0,
                                   le=1e3)
    thermal_time_constant: float = _p(600.0, 'Winding thermal time constant', 's',
                                      ge=1e-3, le=1e7)
    ambient_temperature: float = _p(25.0, 'Ambient temperature, at which Ra = '
                                    'armature_resistance', 'degC', ge=-273.15,
                                    le=1e3)
    overcurrent_trip: float = _p(0.0, 'The bridge trips (0 V, latched until ~/clear_fault or '
                                 '~/reset) after abs(i_a) > overcurrent_trip for '
                                 'overcurrent_trip_time; 0 = never', 'A', ge=0.0,
                                 le=1e7)
    overcurrent_trip_time: float = _p(0.005, 'How long abs(i_a) must exceed overcurrent_trip to '
                                      'trip (rounded up to whole periods, at least one)', 's',
                                      ge=0.0, le=3600.0)

    @property
    def dt(self) -> float:
        """Sample period in seconds."""
        return 1.0 / self.rate_hz

    @property
    def armature_time_constant(self) -> float:
        """La / Ra in seconds (73.74 ms for the paper's motor)."""
        return self.armature_inductance / self.armature_resistance

    @property
    def breakaway(self) -> float:
        """Effective breakaway friction T_brk, N m (coulomb_friction when given as 0)."""
        return self.breakaway_friction if self.breakaway_friction > 0.0 else \
            self.coulomb_friction

    def __post_init__(self) -> None:
        _validate(self)
        if 0.0 < self.breakaway_friction < self.coulomb_friction:
            raise ConfigError(f'breakaway_friction: must be 0 (= coulomb_friction) or >= '
                              f'coulomb_friction {self.coulomb_friction!r}, got '
                              f'{self.breakaway_friction!r}')
        if self.adc_bits > 0 and self.sensor_full_scale <= 0.0:
            raise ConfigError(f'sensor_full_scale: must be > 0 when adc_bits > 0 (the range '
                              f'quantized), got {self.sensor_full_scale!r}')


def parse_cpulist(text: str) -> tuple[int, ...]:
    """
    Read a Linux CPU list (``'1'``, ``'0,2'``, ``'0-3'``, ``''`` for none), sorted, each once.

    Raises
    ------
    ValueError
        Saying what is wrong with the list.

    """
    cpus: set[int] = set()
    for part in (p.strip() for p in text.split(',')):
        if not part and not text.strip():
            continue
        low, sep, high = part.partition('-')
        try:
            first, last = int(low), int(high if sep else low)
        except ValueError:
            raise ValueError(f'{part!r} is not a core number or a range a-b') from None
        if first < 0 or last < first:
            raise ValueError(f'{part!r} is not a core number or a range a-b with a <= b')
        cpus.update(range(first, last + 1))
    return tuple(sorted(cpus))


def format_cpulist(cpus) -> str:
    """Write cores as a CPU list, ranges folded: ``(0, 1, 2, 5)`` -> ``'0-2,5'``."""
    out, run = [], []
    for cpu in sorted(cpus):
        if run and cpu == run[-1] + 1:
            run.append(cpu)
            continue
        if run:
            out.append(f'{run[0]}-{run[-1]}' if len(run) > 1 else str(run[0]))
        run = [cpu]
    if run:
        out.append(f'{run[0]}-{run[-1]}' if len(run) > 1 else str(run[0]))
    return ','.join(out)


def _check_cpulist(text: str) -> str | None:
    """Say why ``text`` is not a CPU list (the schema's check), or None."""
    try:
        parse_cpulist(text)
    except ValueError as exc:
        return f"must be a CPU list such as '1', '0,1' or '0-3' ('' = any core): {exc}"
    return None


@dataclasses.dataclass(frozen=True)
class SchedulingParams:
    """
    Real-time scheduling of a node process, applied at start-up (both nodes; docs/nodes.md).

    Real time only: in lockstep the loop runs as fast as it can and SCHED_FIFO would take the
    cores from everything else.
    """

    realtime_priority: int = _p(0, '0: normal scheduling; 1-99: SCHED_FIFO at this priority '
                                'for every thread of the node (needs CAP_SYS_NICE or an rtprio '
                                'limit; refused: one warning, normal scheduling); real time '
                                "only (motor_sim mode 'realtime', pid_controller use_sim_time "
                                'false)', ge=0, le=99, read_only=True)
    cpu_affinity: str = _p('', "Cores the node runs on, a CPU list such as '1', '0,1' or '0-3'"
                           "; '': any core (a core the process may not use: refused at "
                           'start-up)', check=_check_cpulist, rule='a CPU list',
                           read_only=True)
    lock_memory: bool = _p(False, 'Lock the process memory at start-up (mlockall), so no page '
                           'of it is swapped out or faulted in again during the ticks '
                           '(refused: one warning)', read_only=True)


@dataclasses.dataclass(frozen=True)
class SimNodeParams(SchedulingParams):
    """
    Parameters of the ``motor_sim`` node that are not physics.

    The sensor noise (``velocity_noise_std``, ``current_noise_std``, ``noise_seed``) is in
    :class:`PlantParams`, so that the batch model reads it from the same parameter file.
    """

    mode: str = _p('realtime', "'realtime': a timer at rate_hz, the latest command held; "
                   "'lockstep': tick k+1 only after the command for tick k arrived",
                   choices=('realtime', 'lockstep'))
    watchdog_timeout: float = _p(0.1, 'No voltage command for this long -> 0 V applied (drive '
                                 'disabled) until commands resume; 0 disables the watchdog',
                                 's', ge=0.0, le=3600.0)
    max_catch_up: int = _p(2, 'Real time: the most ticks one late timer call runs, with the '
                           'command held over them; after a longer stall the simulated time '
                           'waits (the debt dropped, an overrun counted), so the controller '
                           'answers every tick of the plant but those', 'ticks', ge=1, le=1000)
    pause_lease: float = _p(30.0, 'Lockstep: the longest a ~/pause holds the simulated time '
                            'without being renewed (another ~/pause); then the loop runs on, '
                            'so a client that died while it held a pause leaves no frozen '
                            'rig; 0: a pause holds until ~/pause false', 's', ge=0.0,
                            le=86400.0)
    reset_service: bool = _p(True, 'Offer ~/reset (state back to rest); false: no ~/reset, as '
                             'a real rig cannot be put back at rest by a service')
    hardware_id: str = _p('', "hardware_id of the /diagnostics status (the rig); '': the "
                          'node namespace')


def _current_pi_defaults(bandwidth: float = 200.0) -> tuple[float, float]:
    """Derive the current PI gains (pole-zero cancellation of tau_a; docs/controller.md)."""
    p = PlantParams()
    dc_gain = p.converter_gain / p.armature_resistance * p.current_sensor_gain
    kp = bandwidth * p.armature_time_constant / dc_gain
    return kp, kp / p.armature_time_constant


_CKP, _CKI = _current_pi_defaults()


def _back_emf_default() -> float:
    """Command volts that cancel the back-emf of 1 rad/s: K / Kc (docs/controller.md)."""
    p = PlantParams()
    return p.motor_constant / p.converter_gain


_KE = _back_emf_default()


def _brake_gain_default(bandwidth: float = 20.0) -> float:
    """Braking current per rad/s that stops the drive at ``bandwidth`` rad/s: J / K of it."""
    p = PlantParams()
    return bandwidth * p.inertia / p.motor_constant


_KB = _brake_gain_default()


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """
    The cascade controller: velocity PID with derivative filter, current PI, limits.

    The velocity PID acts on the tacho-voltage error ``tacho_gain * (setpoint - velocity)`` in
    volts, so the paper's gains keep their meaning; its output is a current reference in current
    sensor volts.  Defaults are the paper's ITAE gains (Table 4) and the current PI derived in
    docs/controller.md (pole-zero cancellation of tau_a for a 200 rad/s current loop).

    Bounds keep the arithmetic meaningful: a gain beyond them turns the state into
    inf or NaN without commanding anything a drive could do.  The gains may be 1000 times the
    paper's search range (kp <= 1e4, ki <= 1e5, kd <= 1e3); wd from 1e-3 rad/s (a derivative
    that filters for ~17 min) to 1e6 rad/s (far above any sample rate: the filter passes
    through); the current PI 100 times its derived defaults or more; the limits from 1 mA / 1 mV
    to 1e5 A / 1e3 V; tracking times up to 1e4 s; the sensor gains the controller assumes from
    1e-6 to 1e2 V per unit (the paper's are ~1e-2); 1 Hz to 1 MHz.
    """

    kp: float = _p(9.917, 'Velocity PID proportional gain (paper Kp)', 'V/V', ge=0.0, le=1e4)
    ki: float = _p(7.689, 'Velocity PID integral gain (paper Ki)', '1/s', ge=0.0, le=1e5)
    kd: float = _p(3.804, 'Velocity PID derivative gain (paper Kd)', 's', ge=0.0, le=1e3)
    wd: float = _p(2.019, 'Derivative filter cut-off (paper wd, Simulink N)', 'rad/s',
                   ge=1e-3, le=1e6)
    current_kp: float = _p(_CKP, 'Current PI proportional gain', 'V/V', ge=0.0, le=1e4)
    current_ki: float = _p(_CKI, 'Current PI integral gain', '1/s', ge=0.0, le=1e6)
    current_limit: float = _p(523.0, 'Limit of the current reference (velocity PID output), '
                              '+-; 523 A is the current sensor full scale (5 V)', 'A',
                              ge=1e-3, le=1e5)
    voltage_limit: float = _p(5.0, 'Limit of the voltage command (current PI output), +-',
                              'V', ge=1e-3, le=1e3)
    back_emf_gain: float = _p(_KE, 'Back-emf compensation: command volts added per rad/s of '
                              'measured velocity (K / Kc of the drive: 1.23 / 48); 0 = off',
                              'V/(rad/s)', ge=0.0, le=1e3)
    current_slew_rate: float = _p(20000.0, 'Slew limit of the current reference beyond '
                                  'current_slew_band (no limit within it); 0 = off', 'A/s',
                                  ge=0.0, le=1e9)
    current_slew_band: float = _p(0.3, 'Fraction of current_limit within which the current '
                                  'reference is not slew limited', ge=0.0, le=1.0)
    trip_current: float = _p(0.0, 'Protection envelope: abs(measured current) above it latches '
                             'the safe state in that tick (setpoint 0, brake, velocity PID '
                             'integrator and filter reset) until a state reset; 0 = off', 'A',
                             ge=0.0, le=1e5)
    trip_velocity: float = _p(0.0, 'Protection envelope: abs(measured velocity) above it '
                              'latches the safe state in that tick, as trip_current; 0 = off',
                              'rad/s', ge=0.0, le=1e6)
    trip_brake_gain: float = _p(_KB, 'Braking current reference per rad/s of measured velocity '
                                'in the safe state, clipped to half of the smaller of '
                                'trip_current (when on) and current_limit (20 J / K of the '
                                'drive: a 20 rad/s stop)', 'A/(rad/s)', ge=0.0, le=1e5)
    antiwindup: str = _p('conditional', 'Anti-windup of both integrators',
                         choices=ANTIWINDUP_MODES)
    tracking_time: float = _p(0.1, 'Back-calculation tracking time constant of the velocity '
                              'PID (>= the sample period)', 's', gt=0.0, le=1e4)
    current_tracking_time: float = _p(0.01, 'Back-calculation tracking time constant of the '
                                      'current PI (>= the sample period)', 's', gt=0.0,
                                      le=1e4)
    derivative_on: str = _p('error', 'Input of the derivative term: the error, or minus the '
                            'measurement (no kick on setpoint steps)', choices=DERIVATIVE_MODES)
    tacho_gain: float = _p(5.0 / 183.26, 'Tacho gain the controller assumes (converts rad/s '
                           'to tacho volts)', 'V/(rad/s)', ge=1e-6, le=1e2)
    current_sensor_gain: float = _p(5.0 / 523.0, 'Current sensor gain the controller assumes '
                                    '(converts A to sensor volts)', 'V/A', ge=1e-6, le=1e2)
    rate_hz: float = _p(1000.0, 'Control rate: one command per measurement tick', 'Hz',
                        ge=1.0, le=1e6)

    @property
    def dt(self) -> float:
        """Sample period in seconds."""
        return 1.0 / self.rate_hz

    @property
    def gains(self) -> tuple[float, float, float, float]:
        """Return the paper's four genes (kp, ki, kd, wd)."""
        return (self.kp, self.ki, self.kd, self.wd)

    def __post_init__(self) -> None:
        _validate(self)
        for name in ('tracking_time', 'current_tracking_time'):
            if getattr(self, name) < self.dt:
                raise ConfigError(f'{name}: must be >= the sample period 1/rate_hz = '
                                  f'{self.dt:g} s, got {getattr(self, name)!r}')


@dataclasses.dataclass(frozen=True)
class ControllerNodeParams(SchedulingParams):
    """Parameters of the ``pid_controller`` node that are not the control law."""

    watchdog_timeout: float = _p(0.1, 'No measurement for this long -> 0 V commanded and '
                                 'integrators held until measurements resume; 0 disables',
                                 's', ge=0.0, le=3600.0)
    diagnostics_period: float = _p(1.0, 'Period of the state published on /diagnostics', 's',
                                   ge=1e-3, le=3600.0)
    hardware_id: str = _p('', "hardware_id of the /diagnostics status (the rig); '': the "
                          'node namespace')


def from_mapping(cls: type, values: Mapping[str, Any], source: str = '') -> Any:
    """
    Build a parameter dataclass from a mapping, all or nothing.

    Parameters
    ----------
    cls : type
        One of the parameter dataclasses of this module.
    values : mapping
        Field name -> value; missing fields take their defaults.
    source : str
        Where the values come from (a file name), prefixed to error messages.

    Raises
    ------
    ConfigError
        Naming the source and the key at the first unknown key or invalid value.

    """
    prefix = f'{source}: ' if source else ''
    try:
        clean = {k: check_value(cls, k, v) for k, v in values.items()}
        return cls(**clean)
    except ConfigError as exc:
        raise ConfigError(f'{prefix}{exc}') from None


def replace(obj: Any, **changes: Any) -> Any:
    """Return a copy of a parameter dataclass with fields changed, validated all or nothing."""
    values = dataclasses.asdict(obj)
    values.update(changes)
    return from_mapping(type(obj), values)


#: Key of a node's parameters in a ROS 2 parameter file (rcl takes any key that starts so).
PARAMS_KEY = 'ros__parameters'
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*\Z')


def _valid_section_name(name: str) -> bool:
    """
    Return whether rcl accepts ``name`` as a node name key.

    The name, made absolute, is ``/``-separated tokens, each a ROS name token (letters, digits
    and ``_``, not starting with a digit), ``*`` or ``**``; no empty token.
    """
    tokens = name[1:].split('/') if name.startswith('/') else name.split('/')
    return all(t in ('*', '**') or _TOKEN.match(t) for t in tokens)


def section_pattern(name: str) -> re.Pattern:
    r"""
    Return the pattern of node names a section name applies to, as rclpy and rclcpp build it.

    A leading ``/`` is added, then every ``/*`` becomes ``(/\w+)``, so ``/**`` matches any
    namespace (``(/\w+)*``) and a final ``/*`` any one node name; the pattern must match the
    node's fully qualified name entirely.

    Examples
    --------
    >>> bool(section_pattern('/**/pid_controller').fullmatch('/rig0/pid_controller'))
    True
    >>> bool(section_pattern('pid_controller').fullmatch('/rig0/pid_controller'))
    False

    """
    name = name if name.startswith('/') else '/' + name
    return re.compile(name.replace('/*', r'(/\w+)'), re.ASCII)


def _fqn(node: str, namespace: str) -> str:
    if not _TOKEN.match(node):
        raise ConfigError(f'{node!r} is not a valid node name')
    namespace = namespace if namespace.startswith('/') else '/' + namespace
    if namespace != '/' and not all(_TOKEN.match(t) for t in namespace[1:].split('/')):
        raise ConfigError(f'{namespace!r} is not a valid namespace')
    return namespace.rstrip('/') + '/' + node


def _value(loader: yaml.SafeLoader, node: yaml.Node, where: str) -> Any:
    if isinstance(node, yaml.ScalarNode):
        return loader.construct_object(node, deep=True)
    if isinstance(node, yaml.SequenceNode) and \
            all(isinstance(i, yaml.ScalarNode) for i in node.value):
        return loader.construct_object(node, deep=True)
    raise ConfigError(f'{where}: a parameter value is a scalar or a list of scalars')


def _parameters(loader, node, prefix: str, where: str, out: dict) -> None:
    """Flatten a ``ros__parameters`` mapping into ``out`` (nested keys joined by ``.``)."""
    for key, value in node.value:
        name = prefix + str(loader.construct_object(key))
        if isinstance(value, yaml.MappingNode):
            _parameters(loader, value, name + '.', where, out)
        else:
            out[name] = _value(loader, value, f'{where}: {name}')


def _sections(loader, node, prefix: str, path: str, out: dict) -> None:
    """Collect ``section name -> parameters`` as rcl does: nested names joined by ``/``."""
    if not isinstance(node, yaml.MappingNode):
        raise ConfigError(f'{path}: section {prefix!r} must hold exactly one mapping '
                          f"'{PARAMS_KEY}' (or further node names)")
    keys = [(loader.construct_object(k), v) for k, v in node.value]
    params = [v for k, v in keys if isinstance(k, str) and k.startswith(PARAMS_KEY)]
    if params and (not prefix or len(params) != len(keys)):
        raise ConfigError(f'{path}: section {prefix!r} must hold exactly one mapping '
                          f"'{PARAMS_KEY}' (or further node names)")
    if params:
        if not _valid_section_name(prefix):
            raise ConfigError(f'{path}: {prefix!r} is not a valid node name key (names, '
                              "'*' or '**' joined by '/')")
        for body in params:
            if not isinstance(body, yaml.MappingNode):
                raise ConfigError(f'{path}: section {prefix!r} must hold exactly one mapping '
                                  f"'{PARAMS_KEY}'")
            _parameters(loader, body, '', f'{path}: {prefix}', out.setdefault(prefix, {}))
        return
    for key, value in keys:
        if not isinstance(key, str) or not key:
            raise ConfigError(f'{path}: node name {key!r} is not a string')
        if not isinstance(value, yaml.MappingNode):
            raise ConfigError(f'{path}: section {prefix + key!r} must hold exactly one mapping '
                              f"'{PARAMS_KEY}'")
        joined = prefix + key if not prefix or prefix.endswith('/') else prefix + '/' + key
        _sections(loader, value, joined, path, out)


def read_params_file(path: str | os.PathLike, node: str, schemas: tuple[type, ...] = (),
                     namespace: str = '/') -> dict[str, Any]:
    """
    Read the parameters a ROS 2 parameter file gives one node, by rcl's rules.

    Parameters
    ----------
    path : path-like
        A YAML file of the ``<node name key>: {ros__parameters: {...}}`` form.
    node : str
        Node name.
    schemas : tuple of dataclass types
        When given, every parameter must be a field of one of them (or a ROS-owned name:
        :data:`ROS_KEYS`, ``qos_overrides.*``); values are checked against the field's rule.
    namespace : str
        The node's namespace (``/`` the root, ``/rig0`` ...).

    Returns
    -------
    dict
        Parameter name (nested names joined by ``.``) -> value.

    Raises
    ------
    ConfigError
        When the file is missing, not YAML, not of the ROS form, names a section as rcl does
        not accept, or gives this node an unknown key or an invalid value; the message names
        the file and the key.

    Notes
    -----
    The rules are rcl's (``rcl_yaml_param_parser``) and rclpy's/rclcpp's that apply them to a
    node.  Nested keys above ``ros__parameters`` are joined by ``/`` (``/rig0: {motor_sim:
    ...}`` is ``/rig0/motor_sim``); a key is ``/``-separated ROS name tokens, ``*`` or ``**``
    (a key that starts with ``ros__parameters`` is the parameters).  A section applies when
    its name, given a leading ``/`` and with ``/*`` read as "one more name" (so ``/**`` is
    "any namespace"), matches the node's fully qualified name: ``pid_controller`` and
    ``/pid_controller`` apply only to the root namespace, ``/**/pid_controller`` to any,
    ``/rig0/pid_controller`` to ``/rig0``.  Sections spelled identically are merged; the
    matching sections then apply in the order of their first appearance, later over earlier
    (the order in the file, not how specific a name is).

    """
    path = os.fspath(path)
    fqn = _fqn(node, namespace)
    try:
        with open(path, encoding='utf-8') as fh:
            loader = _Loader(fh)
            try:
                doc = loader.get_single_node()
            finally:
                loader.dispose()
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from None
    if doc is None or (isinstance(doc, yaml.ScalarNode) and doc.value in ('', '~', 'null')):
        return {}
    if not isinstance(doc, yaml.MappingNode):
        raise ConfigError(f'{path}: expected a mapping of node names to ros__parameters')
    sections: dict[str, dict[str, Any]] = {}
    try:
        _sections(loader, doc, '', path, sections)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from None
    merged: dict[str, Any] = {}
    for name, params in sections.items():
        if section_pattern(name).fullmatch(fqn):
            merged.update(params)
    if schemas:
        for key, value in merged.items():
            if key in ROS_KEYS or key.startswith('qos_overrides.'):
                continue
            owner = next((s for s in schemas if key in field_specs(s)), None)
            if owner is None:
                raise ConfigError(f'{path}: {node}.{key}: unknown parameter')
            try:
                check_value(owner, key, value)
            except ConfigError as exc:
                raise ConfigError(f'{path}: {node}.{exc}') from None
    return merged


def split(values: Mapping[str, Any], *classes: type, source: str = '') -> tuple[Any, ...]:
    """Build one dataclass per class from the keys of ``values`` that belong to it."""
    out = []
    for cls in classes:
        names = field_specs(cls)
        out.append(from_mapping(cls, {k: v for k, v in values.items() if k in names}, source))
    return tuple(out)
