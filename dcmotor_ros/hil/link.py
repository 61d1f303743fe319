# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The runner's line to one rig: clients, setpoint writer, recorder, and its bounded waits.

Every call is bounded (:data:`CALL_TIMEOUT`); every wait is bounded, stalls when no tick comes
for :data:`STALL` s, says what it waits for every :data:`NOTICE` s and ends at once on a stop.
A death of one of the rig's processes (:meth:`RigLink.fault`) is the cause given for every
failure from then until the rig is waited for again, whichever timeout fires first; a failure
with no death known waits :data:`FAULT_GRACE` s for its notice before it is its own reason.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from std_msgs.msg import Float64

from dcmotor_ros.ros.client import CallFailed, NoAnswer, NodeClient
from dcmotor_ros.ros.qos import DIAGNOSTICS_QOS, STEP_SETPOINT_QOS

from .errors import Diverged, Interrupted, RigFault
from .recorder import Recorder
from .settings import rig_node, rig_topic
from .supervisor import EXIT_TOPIC

__all__ = ['RigLink', 'HEARTBEAT_PERIOD', 'STALL', 'NOTICE', 'CALL_TIMEOUT', 'FAULT_GRACE']

#: Fast DDS repairs a sample its reliable reader missed after the writer's next heartbeat:
#: every 50 ms with the package's profile, every 3 s with Fast DDS's own default, which a rig's
#: nodes started without the profile have.  The waits allow for the longer one: a loop or a
#: recording may stall that long and still be sound.
HEARTBEAT_PERIOD = 3.0
#: Seconds without any tick before a rig counts as stopped.
STALL = HEARTBEAT_PERIOD + 3.0
#: Seconds of waiting after which a wait says what it is waiting for (then again as often).
NOTICE = 5.0
#: Bound of each parameter or Trigger call to a rig's node, s.
CALL_TIMEOUT = 5.0
#: The controller's Trigger services the runner calls.
CONTROLLER_SERVICES = ('reset', 'hold_for_step')
#: Seconds a failed call or wait waits for the notice of a death of the rig's process (sent by
#: ``dcmotor hil`` within milliseconds of the death) before the failure is its own reason.
FAULT_GRACE = 0.5


class RigLink:
    """
    One rig as the runner reaches it: clients, setpoint writer, recorder, bounded waits.

    Parameters
    ----------
    node : rclpy.node.Node
        The tuner's node, spun by an executor in another thread (service clients, publisher).
    recorder_node : rclpy.node.Node
        A node no executor spins, for the recorder's subscriptions.
    rig, simulator, controller : str
        The rig's namespace and its nodes' names inside it.
    wait_timeout : float
        Seconds a wait may take beyond the step's horizons (:meth:`bound`).
    stop : threading.Event
        Set to abort whatever is waiting.
    log : callable
        ``log(text)`` for waiting notices.
    read_plant : bool
        Give the simulator's client its parameter services (else it creates none).

    """

    def __init__(self, node: Node, recorder_node: Node, rig: str, simulator: str,
                 controller: str, *, wait_timeout: float, stop: threading.Event,
                 log: Callable[[str], None], read_plant: bool) -> None:
        self.node = node
        self.rig = rig
        self.simulator = rig_node(rig, simulator)
        self.controller = rig_node(rig, controller)
        self.wait_timeout = wait_timeout
        self.stop = stop
        self.log = log
        #: The step's horizon in hand, s (bounds the waits); the loop's period, ns; lockstep.
        self.horizon = 0.0
        self.period_ns = 1_000_000
        self.lockstep = True
        #: False after a failure, until the rig is ready again.
        self.healthy = False
        # A pending call is abandoned when a process of the rig dies (fault()), not left to
        # time out: the death is the cause given.
        self.fault_event = threading.Event()
        self._fault: str | None = None
        self._fault_lock = threading.Lock()
        self.params = NodeClient(node, self.controller, timeout=CALL_TIMEOUT, stop=stop,
                                 abort=self.fault_event, services=CONTROLLER_SERVICES)
        # The simulator's ~/reset, ~/clear_fault and ~/pause; its parameter services only with
        # read_plant (a lazy client creates none until a parameter call, which never comes).
        self.sim = NodeClient(node, self.simulator, timeout=CALL_TIMEOUT, stop=stop,
                              abort=self.fault_event, services=('reset', 'clear_fault'),
                              switches=('pause',), lazy_parameters=not read_plant)
        self.setpoint_pub = node.create_publisher(Float64, rig_topic(rig, 'setpoint'),
                                                  STEP_SETPOINT_QOS)
        self.recorder = Recorder(recorder_node, rig)
        self._exits = node.create_subscription(
            DiagnosticStatus, rig_topic(rig, EXIT_TOPIC),
            lambda msg: self.fault(msg.message), DIAGNOSTICS_QOS)

    # -- deaths of the rig's processes -------------------------------------------------------

    @property
    def dead(self) -> str | None:
        """Return the death known since the rig was last waited for (its notice), or None."""
        return self._fault

    def fault(self, reason: str) -> None:
        """Drop the attempt in flight: a process of the rig died (thread-safe, see the module)."""
        with self._fault_lock:
            first = self._fault is None
            self._fault = reason
            self.healthy = False
            self.fault_event.set()
        if first:
            self.log(f'rig {self.rig}: {reason}; the attempt in flight is dropped')

    def check_fault(self) -> None:
        """Raise RigFault naming the process of the rig that died, if one did."""
        reason = self._fault
        if reason is not None:
            raise RigFault(reason)

    def failure(self, message: str) -> RigFault:
        """Return the RigFault of a failed call or wait: a death of the rig's process first."""
        self.healthy = False
        if self._fault is None:
            self.fault_event.wait(FAULT_GRACE)
        return RigFault(self._fault or message)

    def clear_faults(self) -> None:
        """Forget the deaths seen so far: the rig is being waited for again."""
        with self._fault_lock:
            self._fault = None
            self.fault_event.clear()

    # -- calls -------------------------------------------------------------------------------

    def call(self, call: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Make one call of a :class:`NodeClient`; a missing or failed answer is a rig fault."""
        try:
            return call(*args, **kwargs)
        except (NoAnswer, CallFailed) as exc:
            raise self.failure(str(exc)) from None

    def get(self, client: NodeClient, names: Sequence[str]) -> dict:
        """Return the values of those of ``names`` that ``client``'s node declares."""
        listed = self.call(client.list_parameters)
        have = [n for n in names if n in listed]
        if not have:
            return {}
        return self.call(client.get_parameters, have)

    def trigger(self, client: NodeClient, name: str) -> None:
        """Call ``client``'s Trigger service ``~/name``; RigFault when it answers failure."""
        res = self.call(client.trigger, name)
        if not res.success:
            raise RigFault(f'{client.target}/{name}: {res.message}')

    def publish_setpoint(self, value: float) -> None:
        """Publish the setpoint and wait for the controller's acknowledgement (RigFault)."""
        self.setpoint_pub.publish(Float64(data=value))
        if not self.acked(STALL):
            raise self.failure(f'{rig_topic(self.rig, "setpoint")}: not acknowledged by the '
                               f'controller within {STALL:g} s')

    def acked(self, timeout: float) -> bool:
        """
        Wait until the setpoint's readers acknowledged it, at most ``timeout`` s.

        False at once when a process of the rig died meanwhile (its reader never will).
        """
        deadline = time.monotonic() + timeout
        while not self.fault_event.is_set():
            left = deadline - time.monotonic()
            if self.setpoint_pub.wait_for_all_acked(_duration(min(max(left, 0.0), 0.1))):
                return True
            if left <= 0:
                return False
        return False

    # -- waits -------------------------------------------------------------------------------

    def bound(self) -> float:
        """Return the default bound of a wait, s: ``wait_timeout`` + 10 horizons."""
        return self.wait_timeout + 10.0 * self.horizon

    def until(self, predicate: Callable[[], bool], what: str, stall: float = STALL,
              timeout: float | None = None) -> None:
        """
        Poll ``predicate`` while ticks flow, saying what it waits for every NOTICE s.

        Raises
        ------
        RigFault
            When nothing moves for ``stall`` s, after ``timeout`` s in all (default:
            :meth:`bound`), or when a process of the rig died.
        Interrupted
            When ``stop`` is set.

        """
        if timeout is None:
            timeout = self.bound()
        rec = self.recorder
        t0 = time.monotonic()
        last, since, said = -1, t0, t0
        while not predicate():
            self.check_fault()
            n = rec.count('motor/joint_states') + rec.count('motor/voltage_command')
            now = time.monotonic()
            if n != last:
                last, since = n, now
            elif now - since > stall:
                raise self.failure(f'no tick from {self.rig} for {stall:g} s while waiting '
                                   f'for {what}')
            if now - t0 > timeout:
                raise self.failure(f'gave up waiting for {what} after {timeout:g} s ({n} '
                                   'messages of the rig seen)')
            if now - said >= NOTICE:
                said = now
                self.log(f'rig {self.rig}: waiting for {what} ({now - t0:.0f} s of '
                         f'{timeout:g} s; {n} messages of the rig so far)')
            if self.stop.wait(0.001):
                raise Interrupted('stopped')

    def wait_commands(self, count: int) -> None:
        """Wait until the recorder holds ``count`` commands of the controller."""
        rec = self.recorder
        self.until(lambda: rec.count('motor/voltage_command') >= count,
                   f'{self.controller} answering the ticks')

    def wait_zero_commands(self, n: int = 2) -> None:
        """Wait for ``n`` consecutive commands of exactly 0 V, all received after now."""
        rec = self.recorder
        cursor = [rec.count('motor/voltage_command')]
        run = [0]

        def check() -> bool:
            u = rec.commands(cursor[0])
            self.check_finite(u, 'at rest after its reset')
            cursor[0] += u.size
            for v in u:
                run[0] = run[0] + 1 if v == 0.0 else 0
            return run[0] >= n

        self.until(check, f'0 V commands from {self.controller} after its reset')

    def wait_settled(self, limits: dict[str, float], since: dict[str, int], need: int,
                     limit: int, what: str, timeout: float,
                     on_timeout: Callable[[dict], RigFault] | None = None) -> None:
        """
        Wait for ``need`` consecutive samples of every topic of ``limits`` within its limit.

        ``limits``: recorded topic -> tolerance; ``since``: topic -> the recorded sample to
        start from.  At most ``limit`` velocity samples from there: then RigFault from
        ``on_timeout(the last values)``, or without it the wait ends unsettled.
        """
        rec = self.recorder
        cursor = dict(since)
        start = cursor['motor/velocity']
        run = {name: 0 for name in limits}
        last = {name: math.nan for name in limits}

        def settled() -> bool:
            for name, tol in limits.items():
                v = rec.samples(name, cursor[name])
                cursor[name] += v.size
                for x in v:
                    run[name] = run[name] + 1 if abs(x) <= tol else 0
                if v.size:
                    last[name] = float(v[-1])
            if all(n >= need for n in run.values()):
                return True
            if cursor['motor/velocity'] - start > limit:
                if on_timeout is not None:
                    raise on_timeout(last)
                return True
            return False

        self.until(settled, what, timeout=timeout)

    def check_finite(self, u: np.ndarray, when: str) -> None:
        """Raise Diverged when a command in ``u`` is not finite."""
        bad = np.flatnonzero(~np.isfinite(u))
        if bad.size:
            raise Diverged(f'diverged: {self.controller} commanded {u[bad[0]]} V {when} with '
                           'these gains')


def _duration(seconds: float):
    from rclpy.duration import Duration
    return Duration(nanoseconds=int(seconds * 1e9))
