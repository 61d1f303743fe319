# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The lockstep start: a simulator's pending tick is published when a controller can receive it.

The controller's measurement readers are ``VOLATILE`` (:mod:`dcmotor_ros.ros.qos`), so a
sample published before they matched never reaches them.  :class:`TickGate` holds the pending
tick until a controller is there that the gate has not served yet (a ``motor/voltage_command``
publisher of a new participant, with subscriptions on both measurement topics) and every
measurement writer is matched to every subscription the graph shows, then has it published
once.  A controller that joins later (a restarted one) gets the pending tick once more; no
tick is published twice to a controller that may have it, so none is integrated twice.  One
controller per rig.  The condition is checked on every matched event of those endpoints and on
:meth:`TickGate.check` (the simulator's steady timer).  More in docs/nodes.md (lockstep).
"""

from __future__ import annotations

from typing import Callable, Sequence

from rclpy.event_handler import (PublisherEventCallbacks, QoSPublisherMatchedInfo,
                                 QoSSubscriptionMatchedInfo, SubscriptionEventCallbacks)
from rclpy.node import Node

__all__ = ['TickGate']


def _participant(info) -> bytes:
    """Return the participant part (GUID prefix) of an endpoint's gid."""
    return bytes(info.endpoint_gid[:12])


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
        self._served: set[bytes] = set()
        self.publisher_events = PublisherEventCallbacks(matched=self._on_writer_matched)
        self.command_events = SubscriptionEventCallbacks(matched=self._on_command_matched)

    def watch(self, writers: Sequence, commands) -> None:
        """Name the measurement publishers and the command subscription, then :meth:`check`."""
        self._writers, self._commands = tuple(writers), commands
        self.check()

    def ready(self) -> bool:
        """
        Return whether a controller that has not seen the pending tick can receive it now.

        A newcomer is a command publisher of a participant not served yet (a DDS GUID's first
        12 bytes name its participant); it must read both measurement topics, and every
        measurement writer must be matched to every subscription the graph shows on its topic.
        """
        if self._commands is None:
            return False
        pubs = self._node.get_publishers_info_by_topic(self._commands.topic_name)
        newcomers = {_participant(i) for i in pubs} - self._served
        if not newcomers:
            return False
        for w in self._writers:
            subs = self._node.get_subscriptions_info_by_topic(w.topic_name)
            if not any(_participant(i) in newcomers for i in subs) or \
                    w.get_subscription_count() < len(subs):
                return False
        return True

    def check(self) -> None:
        """Publish the held tick if the condition holds now."""
        if self.held and self.ready():
            self.held = False
            pubs = self._node.get_publishers_info_by_topic(self._commands.topic_name)
            self._served |= {_participant(i) for i in pubs}
            self._publish()
            self._node.get_logger().info('lockstep: the controller\'s readers are matched; '
                                         'pending tick published')

    def _on_writer_matched(self, info: QoSPublisherMatchedInfo) -> None:
        self.check()

    def _on_command_matched(self, info: QoSSubscriptionMatchedInfo) -> None:
        if info.current_count_change > 0:
            self.held = True  # a controller (re)joins: it has not seen the pending tick
        self.check()
