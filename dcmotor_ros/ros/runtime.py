# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Executor choice and the spin loop that every node's ``main`` runs.

``bench/bench_hil.py`` measures both executors of rclpy 7.1 on the real nodes.  On this stack
``rclpy.experimental.EventsExecutor`` carries about twice the messages per second of the
``SingleThreadedExecutor``, but its blocking ``spin()`` never returns to Python (timers do not
fire, signals are not seen), so the nodes drive it with ``spin_once`` in a loop, which works for
both executors.  ``DCMOTOR_EXECUTOR=single`` selects the SingleThreadedExecutor instead.

SIGINT, SIGTERM and SIGHUP only set a flag that the spin loop checks between two callbacks; the
node is then destroyed and the context shut down outside any callback.  (rclpy's own handlers
shut the context down at once, so a timer callback running at that moment fails to publish and
the node ends with a traceback.)

A node started by :mod:`dcmotor_ros.hil.supervisor` does not outlive it: :func:`die_with_parent`
asks the kernel for SIGTERM when the parent named in ``DCMOTOR_PARENT_PID`` dies, and a stop
signal that finds the process orphaned gives it :data:`ORPHAN_GRACE` s before SIGALRM (whose
default action ends the process, whatever Python is doing) makes sure it ends.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
from typing import Callable

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dcmotor_ros.core.errors import ConfigError

__all__ = ['EXECUTORS', 'DEFAULT_EXECUTOR', 'STOP_SIGNALS', 'PARENT_ENV', 'ORPHAN_GRACE',
           'make_executor', 'spin', 'configure_middleware', 'die_with_parent', 'orphaned',
           'on_stop_signal', 'init', 'run']

EXECUTORS = ('events', 'single')
DEFAULT_EXECUTOR = 'events'


def configure_middleware() -> None:
    """
    Set middleware defaults before ``rclpy.init`` (the environment still wins).

    Fast DDS publishes synchronously (the sample leaves in ``publish()``, not from a middleware
    thread), which roughly halves the latency of the 1 kHz loop on a small machine.
    """
    os.environ.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', 'SYNCHRONOUS')


#: The signals that stop a node gracefully.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: Environment variable with the pid of the supervisor that started this process.
PARENT_ENV = 'DCMOTOR_PARENT_PID'
#: Seconds an orphaned process has to stop cleanly before SIGALRM ends it.
ORPHAN_GRACE = 3

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """
    Get SIGTERM from the kernel when the supervisor in ``DCMOTOR_PARENT_PID`` dies.

    Does nothing without that variable (a node started by hand or by ``ros2 launch``).  Exits
    at once if the parent is already gone (it died between the fork and this call).
    """
    parent = os.environ.get(PARENT_ENV)
    if not parent:
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), 'prctl(PR_SET_PDEATHSIG)')
    if os.getppid() != int(parent):
        os._exit(128 + signal.SIGTERM)


def orphaned() -> bool:
    """Whether the supervisor that started this process is gone."""
    parent = os.environ.get(PARENT_ENV)
    return bool(parent) and os.getppid() != int(parent)


def on_stop_signal() -> None:
    """Call from a stop-signal handler: an orphan gets ``ORPHAN_GRACE`` s, then SIGALRM."""
    if orphaned():
        signal.alarm(ORPHAN_GRACE)


_STOP = threading.Event()


def _request_stop(signum: int, frame: object) -> None:
    on_stop_signal()
    _STOP.set()


def init(args: list[str] | None = None) -> None:
    """
    Initialise rclpy for a node process: middleware defaults, stop signals to a stop flag.

    Use instead of ``rclpy.init`` in a node's ``main``; :func:`spin` returns once SIGINT,
    SIGTERM or SIGHUP came.  A process of a supervisor also ends when it dies
    (:func:`die_with_parent`).
    """
    configure_middleware()
    _STOP.clear()
    for sig in STOP_SIGNALS:
        signal.signal(sig, _request_stop)
    die_with_parent()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def make_executor(kind: str | None = None) -> Executor:
    """Return the executor ``kind`` (default: ``$DCMOTOR_EXECUTOR`` or ``DEFAULT_EXECUTOR``)."""
    kind = kind or os.environ.get('DCMOTOR_EXECUTOR', DEFAULT_EXECUTOR)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind == 'single':
        return SingleThreadedExecutor()
    raise ValueError(f'DCMOTOR_EXECUTOR: must be one of {", ".join(EXECUTORS)}, got {kind!r}')


def spin(node: Node, executor: Executor | None = None) -> None:
    """
    Spin ``node`` until a stop signal (after :func:`init`) or ``rclpy.shutdown``.

    May raise what ``rclpy.spin`` raises: ``KeyboardInterrupt``, ``ExternalShutdownException``.
    """
    executor = executor or make_executor()
    executor.add_node(node)
    while rclpy.ok(context=node.context) and not _STOP.is_set():
        executor.spin_once(timeout_sec=0.1)


def run(make_node: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    """
    Run the node ``make_node()`` until a stop signal: a node executable's whole ``main``.

    Returns
    -------
    int
        0, or 2 when the node refused its parameters (the one-line ConfigError printed as
        ``NAME: error: ...``).

    """
    init(args)  # rclpy.init, with a stop signal ending spin() between two callbacks
    node = None
    try:
        node = make_node()
        spin(node)
    except ConfigError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
