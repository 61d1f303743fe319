# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``diagnostic_msgs`` status of a node, built from plain values, named as diagnostic_updater does.

Every node publishes a :class:`~diagnostic_msgs.msg.DiagnosticArray` on the absolute, standard
``/diagnostics`` topic (what ``rqt_robot_monitor`` and the diagnostic aggregator read).  A
status is named ``<node>: <task>`` (diagnostic_updater's convention: ``motor_sim: drive``,
``pid_controller: loop``, ``ga_tuner: tuning``) and its ``hardware_id`` says which rig it is
about: the node's ``hardware_id`` parameter, by default its namespace (``/rig0``), so several
rigs share the topic and a monitor tells them apart.  The first value, ``node``, is the full
name of the node that published the status, so that a program (the tuner's runner) finds the
status of one node whatever ``hardware_id`` a user chose.
"""

from __future__ import annotations

from typing import Any, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ['TOPIC', 'status', 'status_array', 'status_name', 'hardware_id', 'nodes_named',
           'namesakes', 'OK', 'WARN', 'ERROR']

TOPIC = '/diagnostics'
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def nodes_named(node: Any, full_name: str) -> int:
    """Return how many nodes of the graph ``node`` sees are named ``full_name`` (``/ns/name``)."""
    return sum(1 for name, ns in node.get_node_names_and_namespaces()
               if ns.rstrip('/') + '/' + name == full_name)


def namesakes(node: Any) -> tuple[int, str]:
    """
    Return how many nodes of the graph have the full name of ``node``, and a WARN message.

    The count is 1 when the node is alone with its name; the message is '' then.  Two rigs
    of one namespace in one domain mix their topics: each controller answers both simulators.
    (A restarted node does not see the one killed before it: that one announces nothing any
    more, and discovery is not relayed.)
    """
    own = node.get_fully_qualified_name()
    n = nodes_named(node, own)
    return n, (f'{n} nodes named {own} in the graph: another rig of this namespace in the '
               'domain (their topics mix)' if n > 1 else '')


def _text(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def status_name(node: str, task: str) -> str:
    """Return the status name of ``task`` of node ``node`` (its name, not namespace)."""
    return f'{node}: {task}'


def hardware_id(given: str, namespace: str) -> str:
    """Return the ``hardware_id`` parameter ``given``, or the node's namespace when empty."""
    return given or namespace


def status(name: str, level: bytes, message: str, values: Mapping[str, Any],
           hardware: str, node: str = '') -> DiagnosticStatus:
    """
    One DiagnosticStatus.

    Parameters
    ----------
    name : str
        Status name (:func:`status_name`).
    level : bytes
        ``OK``, ``WARN`` or ``ERROR``.
    message : str
        One line for humans.
    values : mapping
        Key -> value; floats are written with ``repr`` so they read back exactly.
    hardware : str
        The ``hardware_id`` (:func:`hardware_id`).
    node : str, optional
        Full name of the publishing node, the value ``node`` (first) when given.

    """
    if node:
        values = {'node': node, **values}
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware,
                            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])


def status_array(name: str, level: bytes, message: str, values: Mapping[str, Any],
                 stamp: Any, hardware: str, node: str = '') -> DiagnosticArray:
    """
    One-status DiagnosticArray stamped ``stamp`` (builtin_interfaces/Time).

    The other arguments are those of :func:`status`.
    """
    msg = DiagnosticArray(status=[status(name, level, message, values, hardware, node)])
    msg.header.stamp = stamp
    return msg
