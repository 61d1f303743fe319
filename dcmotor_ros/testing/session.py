# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The tuner's side of a live test or benchmark, in a ROS domain of its own.

:func:`join_domain` puts this process (and the rigs it starts) in a free domain, localhost
only; :class:`TunerSession` holds the two nodes a :class:`~dcmotor_ros.hil.runner.RigRunner`
needs: one spun in a thread (service clients, publishers) and one no executor spins (the
recorders' and status readers' subscriptions, taken from by their own threads).
"""

from __future__ import annotations

import os

from dcmotor_ros.hil import processes as pr
from dcmotor_ros.ros.session import Session

__all__ = ['join_domain', 'TunerSession']


def join_domain(domain_id: int | None, name: str | None = None) -> tuple[dict, str | None]:
    """
    Put this process in an isolated ROS domain (``domain_id`` or a free one).

    Returns the rigs' environment and, with ``name``, the log directory ``out/<name>_logs``
    (created; else None).
    """
    env = pr.isolated_env(domain_id)
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION',
                'PYTHONUNBUFFERED'):
        os.environ[key] = env[key]
    os.environ.pop('ROS_STATIC_PEERS', None)
    if name is None:
        return env, None
    logs = os.path.join('out', f'{name}_logs')
    os.makedirs(logs, exist_ok=True)
    return env, logs


class TunerSession:
    """
    A spun node ``name`` and an unspun recorder node ``<name>_recorder``, started.

    What destroys an entity of the spun node from another thread goes through
    ``session.call`` (:meth:`~dcmotor_ros.ros.session.Session.call`).
    """

    def __init__(self, name: str = 'tuner_test') -> None:
        self.session = Session('single')
        self.node = self.session.add_node(name)
        self.rec = self.session.add_node(f'{name}_recorder', spun=False,
                                         start_parameter_services=False)
        self.session.start()

    def close(self) -> None:
        """Destroy both nodes and end the session."""
        self.session.close()
