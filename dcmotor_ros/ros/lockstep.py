# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The lockstep start: a simulator's pending tick is published when a controller can receive it.

In lockstep the simulator publishes tick k and waits for its voltage command.  The controller's
measurement subscriptions are ``VOLATILE`` (so that ``ros2 topic pub`` and ``ros2 bag play``
can feed it, see :mod:`dcmotor_ros.ros.qos`): a sample published before the controller's
readers matched the simulator's writers never reaches them.  :class:`TickGate` therefore holds
the pending tick until

- a controller is there: the ``motor/voltage_command`` subscription is matched to a publisher,
- and every measurement writer is matched to every subscription the ROS graph shows on its
  topic (at least one),

and then has it published, once.  The gate opens again (the same tick published once more, when
the condition holds) only when the last command publisher went away: a restarted controller
never saw the tick its predecessor left unanswered, and nobody else would answer it.  A tick is
thus never published twice to a controller that may already have it, so the controller never
integrates one tick twice and the loop stays equal to the batch simulation.

The condition is checked on every matched event of those endpoints and on :meth:`check` (the
simulator's steady timer: the graph may learn of a reader after the writer matched it).
"""

from __future__ import annotations

from typing import Callable, Sequence

from rclpy.event_handler import (PublisherEventCallbacks, QoSPublisherMatchedInfo,
                                 QoSSubscriptionMatchedInfo, SubscriptionEventCallbacks)
from rclpy.node import Node

__all__ = ['TickGate']


class TickGate:
    """
    Hold a lockstep simulator's pending tick until a controller can receive it.

    Parameters
    ----------
    node : rclpy.node.Node
        The simulator.
    publish : callable
        Publishes the pending tick (its samples, joint state and clock).

    Examples
    --------
    >>> gate = TickGate(node, self._publish_tick)
    >>> pub = node.create_publisher(Float64, 'motor/velocity', qos,
    ...                             event_callbacks=gate.publisher_events)
    >>> sub = node.create_subscription(Float64, 'motor/voltage_command', cb, qos,
    ...                                event_callbacks=gate.command_events)
    >>> gate.watch([pub, ...], sub)

    """

    def __init__(self, node: Node, publish: Callable[[], None]) -> None:
        self._node = node
        self._publish = publish
        self._writers: Sequence = ()
        self._commands = None
        self.held = True
        self.publisher_events = PublisherEventCallbacks(matched=self._on_writer_matched)
        self.command_events = SubscriptionEventCallbacks(matched=self._on_command_matched)

    def watch(self, writers: Sequence, commands) -> None:
        """Name the measurement publishers and the command subscription, then :meth:`check`."""
        self._writers, self._commands = tuple(writers), commands
        self.check()

    def running(self) -> None:
        """Say that a command arrived: the simulator publishes the next tick itself."""
        self.held = False

    def ready(self) -> bool:
        """Return whether a controller is there and every known reader is matched."""
        if self._commands is None or self._commands.get_publisher_count() < 1:
            return False
        for w in self._writers:
            known = len(self._node.get_subscriptions_info_by_topic(w.topic_name))
            if w.get_subscription_count() < max(known, 1):
                return False
        return True

    def check(self) -> None:
        """Publish the held tick if the condition holds now."""
        if self.held and self.ready():
            self.held = False
            self._publish()

    def _on_writer_matched(self, info: QoSPublisherMatchedInfo) -> None:
        self.check()

    def _on_command_matched(self, info: QoSSubscriptionMatchedInfo) -> None:
        if info.current_count == 0 and info.current_count_change < 0:
            self.held = True  # the controller went away: its successor needs the tick again
        self.check()
