# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
ROS parameters declared from the core's parameter dataclasses, validated, applied atomically.

:class:`ParameterBinding` declares one ROS parameter per field of a dataclass of
:mod:`dcmotor_ros.core.config` (or of a :class:`Schema`, like the ga_tuner's table), with a
:class:`~rcl_interfaces.msg.ParameterDescriptor` built from the field's metadata; it checks
every set with the core's own rules, answers a bad one with
``SetParametersResult(successful=False, reason=...)`` naming the parameter and the rule, and
hands the node the new frozen dataclasses once per set (an atomic set arrives whole).
Start-up values (``--params-file``, ``-p``) go through the same rules; an unknown key or a bad
value raises :class:`~dcmotor_ros.core.errors.ConfigError` in one line.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Iterable, Mapping, Protocol

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from dcmotor_ros.core.config import ROS_KEYS, check_value, field_specs, from_mapping, replace, rule
from dcmotor_ros.core.errors import ConfigError

__all__ = ['ParameterBinding', 'ScreenedParameters', 'Schema', 'FieldSchema', 'describe']

_TYPES = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER, str: Parameter.Type.STRING,
          bool: Parameter.Type.BOOL}
_ARRAYS = {float: Parameter.Type.DOUBLE_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
           str: Parameter.Type.STRING_ARRAY, bool: Parameter.Type.BOOL_ARRAY}


class Schema(Protocol):
    """What :class:`ParameterBinding` needs of a node's parameters."""

    def specs(self) -> Mapping[str, Mapping[str, Any]]:
        """Return ``name -> spec`` (``default``, ``type``, ``doc``, ``unit`` and the rule)."""

    def check(self, name: str, value: Any) -> Any:
        """Return one value converted to its type; raise ConfigError naming the rule."""

    def build(self, values: Mapping[str, Any], where: str) -> Any:
        """Return the frozen object of a complete mapping; a ConfigError names ``where``."""

    def replace(self, current: Any, changes: Mapping[str, Any]) -> Any:
        """Return ``current`` with ``changes``, checked together."""


class FieldSchema:
    """A parameter dataclass of :mod:`dcmotor_ros.core.config` as a :class:`Schema`."""

    def __init__(self, cls: type) -> None:
        self.cls = cls

    def specs(self) -> dict[str, dict[str, Any]]:
        """Return the dataclass fields described, see core.config.field_specs."""
        return field_specs(self.cls)

    def check(self, name: str, value: Any) -> Any:
        """Check one value (:func:`~dcmotor_ros.core.config.check_value`)."""
        return check_value(self.cls, name, value)

    def build(self, values: Mapping[str, Any], where: str) -> Any:
        """Return the dataclass of ``values``."""
        return from_mapping(self.cls, values, where)

    def replace(self, current: Any, changes: Mapping[str, Any]) -> Any:
        """Return ``current`` with ``changes``."""
        return replace(current, **changes)


def _ros_type(spec: Mapping[str, Any]) -> Parameter.Type:
    if spec['type'] is list:
        return _ARRAYS[type(spec['default'][0])]
    return _TYPES[spec['type']]


def describe(name: str, spec: Mapping[str, Any], read_only: bool = False) -> ParameterDescriptor:
    """
    Build the ParameterDescriptor of one parameter from its spec.

    The description carries the unit in brackets; a lower bound (``gt``/``ge``, with ``le`` as
    the upper one, else +inf) becomes a FloatingPointRange (an IntegerRange for an integer
    field with ``ge``); strict bounds and choices (or a schema's ``rule`` in words) are stated
    in ``additional_constraints`` and enforced by :class:`ParameterBinding`.
    """
    unit = f' [{spec["unit"]}]' if spec['unit'] else ''
    desc = ParameterDescriptor(name=name, type=_ros_type(spec).value,
                               description=spec['doc'] + unit, read_only=read_only,
                               additional_constraints=spec.get('rule') or rule(spec))
    if spec['type'] is float and (spec.get('gt') is not None or spec.get('ge') is not None):
        low = spec['gt'] if spec.get('gt') is not None else spec['ge']
        high = spec['le'] if spec.get('le') is not None else math.inf
        desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                        to_value=float(high), step=0.0)]
    elif spec['type'] is int and spec.get('ge') is not None:
        high = spec['le'] if spec.get('le') is not None else 2**63 - 1
        desc.integer_range = [IntegerRange(from_value=int(spec['ge']), to_value=int(high),
                                           step=1)]
    return desc


def _overrides(node: Node) -> dict[str, Parameter]:
    """Parameter values given at start-up (files and ``-p``) for this node."""
    # Private: rclpy 7.1 has no public accessor (test/test_private_apis.py watches this one).
    return dict(node._parameter_overrides)  # noqa: SLF001


class ParameterBinding:
    """
    The ROS parameters of a node, bound to one frozen dataclass per parameter class.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose parameters these are.
    classes : sequence of dataclass types or schemas
        Parameter classes of :mod:`dcmotor_ros.core.config`, or :class:`Schema` objects; their
        names must not clash.
    on_change : callable, optional
        ``on_change(changed)`` after every successful set, with ``changed`` a dict
        ``class -> new instance`` of the classes whose values changed (all of one set at once).
    read_only : iterable of str
        Fields that can only be given at start-up (besides those whose spec says
        ``read_only``).

    Raises
    ------
    ConfigError
        At construction, naming the node and the key: an unknown start-up parameter or a value
        breaking its field's rule.

    Examples
    --------
    >>> binding = ParameterBinding(node, [ControllerParams], on_change=node.apply)
    >>> binding[ControllerParams].kp
    9.917

    """

    def __init__(self, node: Node, classes: Iterable[type],
                 on_change: Callable[[dict[type, Any]], None] | None = None,
                 read_only: Iterable[str] = ()) -> None:
        self._node = node
        self._classes = tuple(classes)
        self._on_change = on_change
        self._schemas = {cls: FieldSchema(cls) if dataclasses.is_dataclass(cls) else cls
                         for cls in self._classes}
        self._specs = {cls: dict(sch.specs()) for cls, sch in self._schemas.items()}
        self._owner = {name: cls for cls in self._classes for name in self._specs[cls]}
        self._pending: dict[type, Any] = {}
        where = node.get_fully_qualified_name()
        given = _overrides(node)
        for name in given:
            if name not in self._owner and name not in ROS_KEYS and \
                    not name.startswith('qos_overrides.'):
                raise ConfigError(f'{where}: {name}: unknown parameter (known: '
                                  f'{", ".join(sorted(self._owner))})')
        ro = set(read_only)
        values: dict[type, dict[str, Any]] = {cls: {} for cls in self._classes}
        for name, cls in self._owner.items():
            spec = self._specs[cls][name]
            value = spec['default']
            if name in given:
                try:
                    value = self._schemas[cls].check(name, given[name].value)
                except ConfigError as exc:
                    raise ConfigError(f'{where}: {exc}') from None
            node.declare_parameter(name, value, describe(name, spec, name in ro or
                                                         bool(spec.get('read_only'))),
                                   ignore_override=True)
            values[cls][name] = value
        self._values = {cls: self._schemas[cls].build(v, where) for cls, v in values.items()}
        node.add_pre_set_parameters_callback(self._coerce)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def __getitem__(self, cls: type) -> Any:
        """Return the dataclass instance of parameter class ``cls`` now in force."""
        return self._values[cls]

    def _coerce(self, params: list[Parameter]) -> list[Parameter]:
        """Accept integers for floats (``ros2 param set node kp 10``, ``[0, 20]`` for bounds)."""
        out = []
        for p in params:
            cls = self._owner.get(p.name)
            kind = _ros_type(self._specs[cls][p.name]) if cls is not None else None
            if kind == Parameter.Type.DOUBLE and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif kind == Parameter.Type.DOUBLE_ARRAY and \
                    p.type_ == Parameter.Type.INTEGER_ARRAY:
                p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
            out.append(p)
        return out

    def screen(self, params: Iterable[Parameter]) -> str | None:
        """
        Return why a set must be refused before rclpy sees it, naming the culprit, or None.

        rclpy's own reasons for a value of the wrong type ("Wrong parameter type, expected
        'Type.DOUBLE' got 'Type.STRING'") and for an unknown name ("Invalid access to
        undeclared parameter(s): []") do not say which parameter; these do.
        """
        where = self._node.get_fully_qualified_name()
        for p in params:
            cls = self._owner.get(p.name)
            if cls is not None:
                if p.type_ == Parameter.Type.NOT_SET:
                    return f'rejected: {p.name}: cannot be undeclared (nothing changed)'
                try:
                    self._schemas[cls].check(p.name, p.value)
                except ConfigError as exc:
                    return f'rejected: {exc} (nothing changed)'
            elif not self._node.has_parameter(p.name):
                return (f'rejected: {p.name}: not a parameter of {where} (known: '
                        f'{", ".join(sorted(self._owner))}; nothing changed)')
        return None

    def _candidates(self, params: list[Parameter]) -> dict[type, Any]:
        """Return the new instance of every class a set touches; raise ConfigError if bad."""
        changes: dict[type, dict[str, Any]] = {}
        for p in params:
            cls = self._owner.get(p.name)
            if cls is None:
                continue
            changes.setdefault(cls, {})[p.name] = self._schemas[cls].check(p.name, p.value)
        return {cls: self._schemas[cls].replace(self._values[cls], c)
                for cls, c in changes.items()}

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        try:
            self._pending = self._candidates(params)
        except ConfigError as exc:
            self._pending = {}
            return SetParametersResult(successful=False, reason=f'rejected: {exc}')
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Parameter]) -> None:
        changed = {cls: new for cls, new in self._pending.items() if new != self._values[cls]}
        self._pending = {}
        self._values.update(changed)
        if changed and self._on_change is not None:
            self._on_change(changed)


class ScreenedParameters:
    """
    Mixin of a :class:`~rclpy.node.Node` whose :class:`ParameterBinding` is ``self._params``.

    Every set (both parameter services call :meth:`set_parameters_atomically`) is screened by
    :meth:`ParameterBinding.screen` first, so that an unknown name or a value of the wrong type
    is refused with a reason naming the parameter; nothing is applied.
    """

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """Refuse a set naming an unknown parameter or a bad value; else set it atomically."""
        binding = getattr(self, '_params', None)
        reason = binding.screen(parameter_list) if binding is not None else None
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return super().set_parameters_atomically(parameter_list)
