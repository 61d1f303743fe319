# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
An rclpy session of a process that is not a node executable: a context, nodes, one executor.

The ``dcmotor hil`` command, the node tests' probe and the benchmarks talk to the live nodes
from a context of their own (so that they never share rclpy's global one), through nodes that
one executor spins, either on demand (:meth:`Session.spin_once`, a test waiting on a condition)
or in a thread of its own (:meth:`Session.start`, a client whose futures complete while the
caller waits on them).

Examples
--------
>>> with Session() as session:
...     node = session.add_node('probe')
...     session.start()

"""

from __future__ import annotations

import threading
from typing import Any, Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, ShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .runtime import BetweenTurns, make_executor, spin_once

__all__ = ['Session']


class Session:
    """
    A context of its own, the nodes created in it and the executor that spins them.

    Parameters
    ----------
    executor : str, optional
        ``'single'`` or ``'events'`` (default: ``$DCMOTOR_EXECUTOR``, see
        :func:`~dcmotor_ros.ros.runtime.make_executor`).
    period : float
        Longest wait of one executor turn, s (how soon :meth:`close` stops the thread).

    """

    def __init__(self, executor: str | None = None, period: float = 0.05) -> None:
        self.context = Context()
        # Signals stay the process's own (rclpy installs no handlers for a context not global).
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = make_executor(executor, context=self.context)
        self.nodes: list[Node] = []
        self.period = period
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._between = BetweenTurns()

    def __enter__(self) -> 'Session':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def add_node(self, name: str, spun: bool = True, **kwargs: Any) -> Node:
        """
        Create a node in the session's context.

        Parameters
        ----------
        name : str
            Node name.
        spun : bool
            Add it to the executor (False: its owner takes its messages itself, as the
            :class:`~dcmotor_ros.hil.recorder.Recorder` does).
        **kwargs
            Passed to :class:`rclpy.node.Node` (``namespace``, ``start_parameter_services``).

        """
        node = Node(name, context=self.context, **kwargs)
        self.nodes.append(node)
        if spun:
            self.executor.add_node(node)
        return node

    def spin_once(self, timeout: float | None = None) -> None:
        """Process the callbacks ready within ``timeout`` s (default: :attr:`period`)."""
        spin_once(self.executor, self.period if timeout is None else timeout)

    def start(self) -> None:
        """Spin the executor in a thread of its own until :meth:`close`."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._spin, name='rclpy-session', daemon=True)
            self._thread.start()

    def call(self, fn: Callable[[], Any], timeout: float = 10.0) -> Any:
        """
        Run ``fn()`` between two turns of the spin thread (at once when none spins).

        What another thread destroys of the session's spun nodes goes through here
        (``session.call(lambda: node.destroy_subscription(sub))``):
        :class:`~dcmotor_ros.ros.runtime.BetweenTurns`.
        """
        return self._between.call(fn, timeout)

    def _spin(self) -> None:
        self._between.spinning(True)
        try:
            while not self._stop.is_set():
                try:
                    self.spin_once()
                except (ExternalShutdownException, ShutdownException):
                    return
                self._between.run_pending()
        finally:
            self._between.spinning(False)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (waiting at most ``timeout`` s), destroy the nodes, shut down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.executor.shutdown()
        for node in reversed(self.nodes):
            node.destroy_node()
        self.nodes.clear()
        rclpy.try_shutdown(context=self.context)
