# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The trip counter of one simulator as it publishes it on ``/diagnostics``: the rig's own count.

``motor_sim`` keeps its ``trips`` over resets and clears and says it in every status (one a
second, and at once on a change of the trip latch), so the increase of the count over a job is
every trip of the rig: those of the runs' steps and those of no run.  Benchmarks and tests
compare the tuner's counts with it.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from . import diagnostics
from .qos import DIAGNOSTICS_QOS

__all__ = ['TripCounter', 'STATUS_TIMEOUT']

#: Longest wait for the simulator's next status on /diagnostics, s (it publishes one a second).
STATUS_TIMEOUT = 10.0


class TripCounter:
    """
    Read the ``trips`` of one simulator from its statuses on ``/diagnostics``.

    Parameters
    ----------
    node : rclpy.node.Node
        A node that an executor spins (the subscription's callbacks run there).
    simulator : str
        Full name of the simulator node (``/rig0/motor_sim``): its statuses carry it as their
        value ``node``.
    call : callable, optional
        How :meth:`close` runs the destruction when another thread spins ``node``
        (:meth:`~dcmotor_ros.ros.session.Session.call`); default: at once.

    """

    def __init__(self, node: Node, simulator: str,
                 call: Callable[[Callable[[], Any]], Any] | None = None) -> None:
        self.node = node
        self._call = call or (lambda fn: fn())
        self.simulator = simulator
        self._changed = threading.Condition()
        self._values: dict[str, str] = {}
        self._sub = node.create_subscription(DiagnosticArray, diagnostics.TOPIC, self._on_status,
                                             DIAGNOSTICS_QOS)

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if values.get('node') == self.simulator:
                with self._changed:
                    self._values = values
                    self._changed.notify_all()

    def read(self, timeout: float = STATUS_TIMEOUT) -> int | None:
        """
        Return the ``trips`` of the first status the simulator publishes from now on.

        A status is from now on when its ``steady_time`` (the simulator's monotonic clock, the
        same as this process's on one machine) is not before the call.  None when no such
        status came within ``timeout`` s.
        """
        since = time.monotonic()

        def fresh() -> bool:
            return float(self._values.get('steady_time', '-inf')) >= since

        with self._changed:
            if not self._changed.wait_for(fresh, timeout):
                return None
            return int(self._values['trips'])

    def close(self) -> None:
        """Drop the subscription (through ``call``: between two turns of the spin thread)."""
        self._call(lambda: self.node.destroy_subscription(self._sub))
