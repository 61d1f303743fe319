# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Executor choice and the spin loop that every node's ``main`` runs.

The nodes use ``rclpy.experimental.EventsExecutor`` by default (``DCMOTOR_EXECUTOR=single``
selects the ``SingleThreadedExecutor``) and drive either one with ``spin_once`` in a loop, so
that timers fire and stop signals are seen (docs/nodes.md; ``bench/bench_hil.py`` compares
the two).  SIGINT, SIGTERM and SIGHUP only set a flag that the loop checks between two
callbacks; the node is then destroyed and the context shut down outside any callback, so no
callback is cut off mid-publish.  A node started by :mod:`dcmotor_ros.hil.supervisor` does not
outlive it (:mod:`dcmotor_ros.ros.lifetime`).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.ros.lifetime import on_stop_signal, STOP_SIGNALS
from dcmotor_ros.ros.qos import PROFILES_FILE
from dcmotor_ros.ros.realtime import collect_between_ticks

__all__ = ['BetweenTurns', 'EXECUTORS', 'DEFAULT_EXECUTOR', 'make_executor', 'spin_once', 'spin',
           'configure_middleware', 'init', 'run', 'bound_the_stop', 'STOP_BOUND']

EXECUTORS = ('events', 'single')
DEFAULT_EXECUTOR = 'events'


def configure_middleware() -> None:
    """
    Set middleware defaults before ``rclpy.init`` (the environment still wins).

    Fast DDS publishes synchronously (the sample leaves in ``publish()``, not from a middleware
    thread), which roughly halves the latency of the 1 kHz loop on a small machine; its default
    profiles come from this package's ``fastdds_profiles.xml`` (reliable writers heartbeat every
    ``HEARTBEAT_PERIOD_MS``, so a lost sample is repaired within a few ticks: see
    :mod:`dcmotor_ros.ros.qos`).
    """
    os.environ.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', 'SYNCHRONOUS')
    os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', PROFILES_FILE)


_STOP = threading.Event()

#: Seconds a node may take to stop after a stop signal; then it ends at once (128 + signal).
STOP_BOUND = 10.0


#: Seconds from a stop signal to the SIGALRM backstop, once :func:`bound_the_stop` ran.
_BACKSTOP: list[int] = []


def _arm_backstop() -> None:
    """Arm SIGALRM for the backstop; an alarm already due sooner (an orphan's) stays."""
    if _BACKSTOP:
        left = signal.alarm(_BACKSTOP[0])
        if 0 < left <= _BACKSTOP[0]:
            signal.alarm(left)


def _request_stop(signum: int, frame: object) -> None:
    on_stop_signal()
    _arm_backstop()
    _STOP.set()


def bound_the_stop(name: str, bound: float = STOP_BOUND) -> None:
    """
    End the process ``bound`` s after a stop signal if it has not ended by then.

    The stop is normally over in about a second (the spin loop sees the flag, the node is
    destroyed, the context shut down); a process whose main thread is stuck in the middleware
    meanwhile would never end.  The signal reaches a watcher thread through Python's wakeup
    fd, written by the C-level handler even while the main thread is blocked in C.  The watcher
    ends the process with one line and exit code 128 + the signal.  The watcher blocks the stop
    signals, so the kernel delivers them to the main thread, whose blocking call they
    interrupt; the first of the watcher and the main thread's handler to run arms SIGALRM for
    2 s after the bound, which ends the process all the same should the watcher not get the
    interpreter in time (the main thread holding it; an earlier alarm, an orphan's, stays).
    Call from the main thread, after the handlers are set.
    """
    read, write = os.pipe()
    os.set_blocking(write, False)
    signal.set_wakeup_fd(write, warn_on_full_buffer=False)
    _BACKSTOP[:] = [int(math.ceil(bound)) + 2]

    def watch() -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        got = os.read(read, 1)
        signum = got[0] if got else signal.SIGTERM
        _arm_backstop()
        time.sleep(bound)  # a process that stopped in time is gone before this returns
        os.write(2, f'{name}: still stopping {bound:g} s after signal {signum}; ended at once\n'
                 .encode())
        os._exit(128 + signum)

    threading.Thread(target=watch, name='stop-bound', daemon=True).start()


def init(args: list[str] | None = None) -> None:
    """
    Initialise rclpy for a node process: middleware defaults, stop signals to a stop flag.

    Use instead of ``rclpy.init`` in a node's ``main``; :func:`spin` returns once SIGINT,
    SIGTERM or SIGHUP came.  A process of a supervisor also ends when it dies (see
    :mod:`dcmotor_ros.ros.lifetime`).
    """
    configure_middleware()
    _STOP.clear()
    for sig in STOP_SIGNALS:
        signal.signal(sig, _request_stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def make_executor(kind: str | None = None, context: Context | None = None) -> Executor:
    """
    Return the executor ``kind`` (default: ``$DCMOTOR_EXECUTOR`` or ``DEFAULT_EXECUTOR``).

    ``context`` is the context it waits in (default: rclpy's global one).
    """
    kind = kind or os.environ.get('DCMOTOR_EXECUTOR', DEFAULT_EXECUTOR)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'DCMOTOR_EXECUTOR: must be one of {", ".join(EXECUTORS)}, got {kind!r}')


def spin_once(executor: Executor, timeout: float) -> None:
    """
    One turn of ``executor`` that survives an entity destroyed by another thread meanwhile.

    rclpy's executor lists a node's waitables (a subscription's QoS event handlers) before it
    marks them in use, and raises ``InvalidHandle`` when one was destroyed in between (upstream:
    ros2/rclpy issues 1142, 1206, 1355): a client thread that drops a subscription while this
    one spins would otherwise end the spin loop, and every later service call of the process
    would go unanswered.  The destroyed entity has left its node's lists before it is destroyed,
    so the next turn waits without it; nothing ready is lost (the turn took nothing).
    """
    try:
        executor.spin_once(timeout_sec=timeout)
    except InvalidHandle:
        pass


class BetweenTurns:
    """
    Calls from other threads run by the thread that spins an executor, between two turns.

    The way to destroy an entity of a node that another thread spins: rclpy's executor lists a
    turn's entities before it uses them, and one destroyed in between raises (see
    :func:`spin_once`) or, rarely, ends the process in rclpy's C code.  The spinning thread
    brackets its loop with :meth:`spinning` and calls :meth:`run_pending` after each turn;
    :meth:`call` from any thread waits for its turn, or runs at once when no thread spins (or the
    caller is the one that does).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: list[Callable[[], None]] = []
        self._owner: threading.Thread | None = None

    def spinning(self, active: bool) -> None:
        """Say that the calling thread starts (True) or ends (False) its spin loop."""
        with self._lock:
            self._owner = threading.current_thread() if active else None
        if not active:
            self.run_pending()  # calls queued while the loop ended

    def run_pending(self) -> None:
        """Run the calls queued so far (from the spinning thread, between two turns)."""
        with self._lock:
            pending, self._pending = self._pending, []
        for job in pending:
            job()

    def call(self, fn: Callable[[], object], timeout: float = 10.0) -> object:
        """
        Run ``fn()`` between two turns of the spinning thread; return its result.

        Raises what ``fn`` raised, or TimeoutError when the spinning thread did not take it
        within ``timeout`` s (it then still runs at the next turn).
        """
        done = threading.Event()
        box: dict = {}

        def job() -> None:
            try:
                box['value'] = fn()
            except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread
                box['error'] = exc
            finally:
                done.set()

        with self._lock:
            queued = self._owner is not None and self._owner is not threading.current_thread()
            if queued:
                self._pending.append(job)
        if not queued:
            job()
        elif not done.wait(timeout):
            raise TimeoutError(f'no turn of the spinning thread within {timeout:g} s to run '
                               f'{getattr(fn, "__name__", "a call")}')
        if 'error' in box:
            raise box['error']
        return box.get('value')


def spin(node: Node, executor: Executor | None = None) -> None:
    """
    Spin ``node`` until a stop signal (after :func:`init`) or ``rclpy.shutdown``.

    One ``spin_once`` per turn: the EventsExecutor's blocking ``spin()`` does not return to
    Python, so timers would not fire and signals would not be seen.  A stop signal is only a
    flag checked here (rclpy's own handlers shut the context down at once, under a callback).
    May raise what ``rclpy.spin`` raises: ``KeyboardInterrupt``, ``ExternalShutdownException``.
    """
    executor = executor or make_executor()
    executor.add_node(node)
    while rclpy.ok(context=node.context) and not _STOP.is_set():
        spin_once(executor, 0.1)


def run(make_node: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    """
    Run the node ``make_node()`` until a stop signal: a rig node executable's whole ``main``.

    Once the node is built the garbage collector runs only when the node calls it, between its
    ticks (:class:`~dcmotor_ros.ros.realtime.TickCollector`).

    Returns
    -------
    int
        0, or 2 when the node refused its parameters (the one-line ConfigError printed as
        ``NAME: error: ...``).

    """
    init(args)  # rclpy.init, with a stop signal ending spin() between two callbacks
    bound_the_stop(name)
    node = None
    try:
        node = make_node()
        collect_between_ticks()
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
