# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A simulator's status as it publishes it on ``/diagnostics``, and the trips it reports.

``motor_sim`` publishes its status once a second and at once on a change of its trip latch,
with its ``trips`` count (kept over resets and clears) and the stamp of the tick it was
published at.  :class:`SimulatorStatus` takes those statuses itself when asked, not through an
executor: a trip's status, sent before the next tick's samples, is then read before a step
whose samples came is judged.  Each increase of the count is a trip event dated in the clock of
the rig's samples, which the runner assigns to a step or to no run.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.polled import take_samples
from dcmotor_ros.ros.qos import recorder_qos

__all__ = ['SimulatorStatus', 'TripEvent', 'READ_DEPTH', 'STATUS_TIMEOUT']

#: Statuses of /diagnostics the reader keeps between two reads (every node's): minutes of them.
READ_DEPTH = 5000
#: Longest wait for the simulator's next status, s (it publishes one a second).
STATUS_TIMEOUT = 10.0

#: A trip: (stamp of the tick it was reported at, ns; trips added; the status's message).
TripEvent = tuple[int, int, str]


class SimulatorStatus:
    """
    Read one simulator's statuses from ``/diagnostics``, on demand (thread-safe).

    Parameters
    ----------
    node : rclpy.node.Node
        A node no executor spins (the reader is taken from by :meth:`read`).
    simulator : str
        Full name of the simulator node (``/rig0/motor_sim``): its statuses carry it as their
        value ``node``.

    """

    def __init__(self, node: Node, simulator: str) -> None:
        self.node = node
        self.simulator = simulator
        self._sub: Any = node.create_subscription(
            DiagnosticArray, diagnostics.TOPIC, lambda _: None,
            recorder_qos(READ_DEPTH, latched=False))
        self._read_lock = threading.Lock()
        self._lock = threading.Lock()
        self._status: dict = {}
        self._trips: int | None = None  # the count last seen
        self._events: list[TripEvent] = []

    def read(self) -> None:
        """Take the statuses received since the last read."""
        with self._read_lock:
            if self._sub is None:
                return
            try:
                for msg, _ in take_samples(self._sub):
                    self._on_diagnostics(msg)
            except Exception:  # noqa: BLE001 - node destroyed under us at shutdown
                return

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if values.get('node') != self.simulator:  # the publisher's full name
                continue
            with self._lock:
                self._status = {'level': status.level, 'message': status.message,
                                'values': values}
                if 'trips' not in values:
                    continue
                trips = int(values['trips'])
                if self._trips is not None and trips > self._trips:
                    # When it latched, in the clock of the rig's samples: the stamp of the
                    # tick the status was published at, as on motor/joint_states (k / rate_hz
                    # in lockstep; in real time the first tick's ROS time plus k / rate_hz,
                    # which overruns set apart from the status's own stamp).
                    stamp = int(values['tick_stamp'])
                    self._events.append((stamp, trips - self._trips, status.message))
                self._trips = trips  # a restarted simulator counts from 0 again

    def latest(self) -> dict:
        """Return the latest status: ``level``, ``message``, ``values`` ({} before the first)."""
        self.read()
        with self._lock:
            return dict(self._status)

    def cleared(self) -> None:
        """Note a cleared fault: a stale ERROR status is no longer the state."""
        with self._lock:
            if self._status.get('level') == diagnostics.ERROR:
                self._status['level'] = diagnostics.OK

    def take_trips(self) -> list[TripEvent]:
        """Return the trip events read so far that were not taken yet."""
        self.read()
        with self._lock:
            events, self._events = self._events, []
        return events

    def trips(self, timeout: float = STATUS_TIMEOUT) -> int | None:
        """
        Return the ``trips`` of the first status the simulator publishes from now on.

        A status is from now on when its ``steady_time`` (the simulator's monotonic clock, the
        same as this process's on one machine) is not before the call.  None when no such
        status came within ``timeout`` s.
        """
        since = time.monotonic()
        deadline = since + timeout
        while True:
            status = self.latest().get('values', {})
            if float(status.get('steady_time', '-inf')) >= since and 'trips' in status:
                return int(status['trips'])
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.02)

    def close(self) -> None:
        """Drop the reader (its node is spun by no executor: at once)."""
        with self._read_lock:
            if self._sub is not None:
                self.node.destroy_subscription(self._sub)
                self._sub = None
