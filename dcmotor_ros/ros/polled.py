# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Subscriptions that their node reads at its own pace, not through the executor.

A polled subscription is an ordinary rclpy subscription of the node (in the ROS graph, with the
node's QoS overrides) that no executor serves: :class:`PolledSubscriptions` leaves it out of
``Node.subscriptions``, the list the executors of rclpy 7.1 build their work from, and the node
takes its samples when it wants them (:meth:`PolledSubscription.take`), e.g. once per control
period.  The middleware keeps the latest ``depth`` samples (``KEEP_LAST``), so the work of one
read is bounded by the depth whatever the arrival rate, and no callback runs per sample: a
flood of a topic cannot queue work ahead of the node's timers (docs/nodes.md, QoS).
"""

from __future__ import annotations

from typing import Any, Iterator

from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

__all__ = ['take_samples', 'PolledSubscription', 'PolledSubscriptions']


def take_samples(sub: Subscription, limit: int | None = None) -> Iterator[tuple[Any, dict]]:
    """
    Yield ``(message, info)`` for the samples ``sub`` holds, oldest first, at most ``limit``.

    ``message`` is serialized bytes for a subscription created with ``raw=True``; ``info`` is
    rclpy's message info (``source_timestamp``, ``received_timestamp``, ...).  For a
    subscription that no executor serves: an unspun node's (the bag recorder's) or a polled one.
    """
    taken = 0
    while limit is None or taken < limit:
        with sub.handle:  # take_message: private, rclpy 7.1 has no public take
            sample = sub.handle.take_message(sub.msg_type, sub.raw)
        if sample is None:
            return
        taken += 1
        yield sample


class PolledSubscription:
    """
    A subscription read by :meth:`take`.

    Create it with :meth:`PolledSubscriptions.create_polled_subscription`.
    """

    def __init__(self, subscription: Subscription, depth: int) -> None:
        self.subscription = subscription
        self.depth = depth

    def take(self) -> list[Any]:
        """Return the messages received since the last call, oldest first (at most ``depth``)."""
        return [msg for msg, _ in take_samples(self.subscription, self.depth)]


def _not_called(msg: Any) -> None:  # pragma: no cover - no executor sees the subscription
    raise AssertionError('a polled subscription has no callback')


class PolledSubscriptions:
    """
    Mixin of a :class:`rclpy.node.Node` that owns polled subscriptions (list it before ``Node``).

    Examples
    --------
    >>> class Drive(PolledSubscriptions, Node):
    ...     def __init__(self):
    ...         super().__init__('drive')
    ...         self._commands = self.create_polled_subscription(Float64, 'command', qos)
    ...         self.create_timer(0.001, self._tick)
    ...     def _tick(self):
    ...         for msg in self._commands.take(): ...

    """

    _polled: tuple = ()  # the subscriptions left out of ``subscriptions``

    def create_polled_subscription(self, msg_type: type, topic: str, qos: QoSProfile,
                                   **kwargs: Any) -> PolledSubscription:
        """
        Create a subscription that no executor serves; ``kwargs`` go to ``create_subscription``.

        ``qos`` must keep the last samples: its ``depth`` bounds each
        :meth:`PolledSubscription.take`.
        """
        sub = self.create_subscription(msg_type, topic, _not_called, qos, **kwargs)
        self._polled = (*self._polled, sub)
        return PolledSubscription(sub, qos.depth)

    @property
    def subscriptions(self) -> Iterator[Subscription]:
        """Return the subscriptions an executor serves: the node's, without the polled ones."""
        return (s for s in super().subscriptions if all(s is not p for p in self._polled))
