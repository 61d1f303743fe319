# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Files a tuning run leaves behind: the controller's ROS parameter file and a JSON record.

``pid_controller.yaml`` is a ``ros__parameters`` file for the ``pid_controller`` node that holds
the tuned gains together with the rest of the controller they were tuned with (current PI,
limits, anti-windup, rate), so ``ros2 run dcmotor_ros pid_controller --ros-args --params-file
pid_controller.yaml`` runs exactly the controller that was scored.  Its section is
``/**/pid_controller:``, which applies to the controller in any namespace (``-r __ns:=/rig0``);
``pid_controller:`` alone would apply to ``/pid_controller`` only.  ``pid_controller.load.yaml``
(:data:`LOAD_SAFE`) is the same without the parameters a running controller cannot change
(``rate_hz``, read-only), so ``ros2 param load /rig0/pid_controller pid_controller.load.yaml``
sets every one of them.  :func:`tune_record` shapes a
:class:`~dcmotor_ros.core.ga.GAResult` as the JSON of ``dcmotor tune --json``; the ``ga_tuner``
node writes the same two files.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from dcmotor_ros.core.config import ControllerParams, PlantParams, field_specs, replace
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.margins import Margins, margins

__all__ = ['jsonable', 'write_json', 'ros_params_yaml', 'params_yaml', 'write_params_file',
           'with_unit', 'tune_record',
           'gains_margins', 'margins_json', 'SECTION', 'READ_ONLY', 'LOAD_SAFE']

#: Section name of the controller's files: the pid_controller node in any namespace.
SECTION = '/**/pid_controller'
#: The controller's read-only parameters (start-up only): left out of the load-safe file.
READ_ONLY = ('rate_hz',)
#: File name of the load-safe variant beside ``pid_controller.yaml``.
LOAD_SAFE = 'pid_controller.load.yaml'


def jsonable(obj: Any) -> Any:
    """Convert numpy values, tuples and dataclasses to JSON types; NaN and inf become None."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: str | os.PathLike, doc: Any) -> str:
    """Write ``doc`` as JSON (strict: no NaN), creating the directory; return the path."""
    path = os.fspath(path)
    if os.path.dirname(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(jsonable(doc), fh, indent=1, allow_nan=False)
        fh.write('\n')
    return path


def _yaml_value(v: Any) -> str:
    """Render a parameter value as ROS 2 parameter files (and rcl's parser) read it."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_yaml_value(x) for x in v) + ']'
    return str(v)


def ros_params_yaml(section: str, params: Iterable[tuple[str, Any, str]],
                    header: Sequence[str] = (), groups: Mapping[str, str] | None = None) -> str:
    """
    Render one node's section of a ROS 2 parameters file (``--ros-args --params-file``).

    Parameters
    ----------
    section : str
        The node's key, e.g. ``/**/pid_controller``.
    params : iterable of (name, value, comment)
        In order; each under its comment ('' for none).  A dotted name (``bounds.kp``) is
        written nested, under its prefix.
    header : sequence of str
        Comment lines for the top of the file.
    groups : mapping, optional
        Prefix -> the comment written above it.

    """
    lines = [f'# {h}' for h in header]
    lines += [f"'{section}':", '  ros__parameters:']
    opened = None
    for name, value, comment in params:
        prefix, _, key = name.rpartition('.')
        if prefix != opened:
            opened = prefix
            if prefix:
                if (groups or {}).get(prefix):
                    lines.append(f'    # {groups[prefix]}')
                lines.append(f'    {prefix}:')
        indent = '      ' if prefix else '    '
        if comment:
            lines.append(f'{indent}# {comment}')
        lines.append(f'{indent}{key}: {_yaml_value(value)}')
    return '\n'.join(lines) + '\n'


def params_yaml(controller: ControllerParams, header: Sequence[str] = (),
                load_safe: bool = False) -> str:
    """
    Render a controller as a ``/**/pid_controller`` ``ros__parameters`` file.

    Parameters
    ----------
    controller : ControllerParams
        Its fields are written, each under a comment with its description and unit.
    header : sequence of str
        Comment lines for the top of the file.
    load_safe : bool
        Leave out :data:`READ_ONLY` (for ``ros2 param load`` on a running controller, which
        refuses to set them) and say so in the header.

    Returns
    -------
    str
        YAML text.

    """
    header = list(header)
    skipped = READ_ONLY if load_safe else ()
    if load_safe:
        kept = ', '.join(f'{n} = {_yaml_value(getattr(controller, n))}' for n in READ_ONLY)
        header += ['Load-safe: without the read-only parameters, which a running controller '
                   'keeps', f'(tuned with {kept}). Load onto a running controller with',
                   '`ros2 param load /<namespace>/pid_controller pid_controller.load.yaml`.']
    return ros_params_yaml(SECTION, ((name, getattr(controller, name), with_unit(spec))
                                     for name, spec in field_specs(ControllerParams).items()
                                     if name not in skipped), header)


def with_unit(spec: Mapping[str, Any]) -> str:
    """Return a parameter's description with its unit: ``'Armature resistance [Ohm]'``."""
    return spec['doc'] + (f' [{spec["unit"]}]' if spec.get('unit') else '')


def write_params_file(path: str | os.PathLike, controller: ControllerParams,
                      header: Sequence[str] = (), load_safe: bool = False) -> str:
    """Write :func:`params_yaml` to ``path``, creating the directory; return the path."""
    path = os.fspath(path)
    if os.path.dirname(path):
        os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(params_yaml(controller, header, load_safe))
    return path


def gains_margins(plant: PlantParams, controller: ControllerParams,
                  gains: Sequence[float]) -> Margins:
    """Return the margins of the velocity loop of ``plant`` with ``gains`` (kp, ki, kd, wd)."""
    return margins(plant, replace(controller, **dict(zip(GAIN_NAMES, (float(g) for g in gains)))))


def margins_json(m: Margins) -> dict:
    """Shape the margins as the ``margins`` of ``dcmotor simulate --json`` (null: inf, none)."""
    return {k: None if v is None or not math.isfinite(v) else float(v)
            for k, v in m.as_dict().items()}


def tune_record(result: Any, *, objective: str, settings: Mapping[str, Any],
                metrics: Mapping[str, Any], bound_flags: Sequence[str],
                variant_costs: Sequence[float] = (), margins: Margins | None = None) -> dict:
    """
    Shape a GA result as the JSON document of ``dcmotor tune --json``.

    Returns
    -------
    dict
        ``gains`` {kp, ki, kd, wd}, ``cost``, ``objective``, ``profile``, ``seed``,
        ``generations``, ``polish_steps``, ``evaluations``, ``stop_reason``,
        ``stop_message``, ``wall_time_s``, ``metrics`` (step metrics of the best gains on the
        nominal plant, tacho-measured velocity; ``null`` if not reached), ``bound_flags``,
        ``variant_costs``, ``margins`` (the stability margins of the best gains,
        :func:`margins_json`; ``null`` without ``margins``), ``settings`` (everything the run
        was started with) and ``history`` (per generation: ``generation``, ``phase``,
        ``evaluations``, ``best``, ``mean``, ``time``).

    """
    return jsonable({
        'gains': dict(zip(GAIN_NAMES, (float(v) for v in result.x))),
        'cost': result.cost,
        'objective': objective,
        'profile': settings.get('profile'),
        'seed': settings.get('seed'),
        'generations': result.generations,
        'polish_steps': result.polish_steps,
        'evaluations': result.evaluations,
        'stop_reason': result.stop_reason,
        'stop_message': result.stop_message,
        'wall_time_s': result.elapsed,
        'metrics': {k: float(np.asarray(v).ravel()[0]) for k, v in metrics.items()},
        'bound_flags': list(bound_flags),
        'variant_costs': list(variant_costs),
        'margins': None if margins is None else margins_json(margins),
        'settings': dict(settings),
        'history': list(result.history),
    })
