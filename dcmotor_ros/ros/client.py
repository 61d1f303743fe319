# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A synchronous client of another node's parameter services and its Trigger and SetBool services.

What ``ros2 param set`` and ``ros2 service call`` do, from Python: the tests and the tuner
drive the live nodes through it, never through the nodes' internals.  Every call waits on its
future with a bound, in one of two ways:

* with an ``executor`` (a test's probe, spun on demand): the call spins it until the answer;
* without (the caller's node is spun by a thread of its own, e.g. a
  :class:`~dcmotor_ros.ros.session.Session`): the call waits on an event that the future's done
  callback sets, and looks at the ``stop`` flag, if any, every :data:`STOP_CHECK` s.

A call that must not block its caller (the safety supervisor's, from a recorder's thread) is
started with :meth:`NodeClient.set_parameters_atomically_async`; whoever can wait then waits
for its future with :meth:`NodeClient.result`.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Mapping, Sequence

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from std_srvs.srv import SetBool, Trigger

from dcmotor_ros.core.errors import DcMotorError, Interrupted

__all__ = ['NodeClient', 'NoAnswer', 'CallFailed', 'Interrupted', 'STOP_CHECK']

#: Longest wait, s, before a threaded call looks at its stop flag again.
STOP_CHECK = 0.1


class NoAnswer(DcMotorError, TimeoutError):
    """A remote node did not answer a call within its bound; the message names the call."""


class CallFailed(DcMotorError, RuntimeError):
    """A call to a remote node ended with an error; the message names the call."""


class NodeClient:
    """
    Parameters and Trigger services (``~/reset``, ...) of one remote node.

    Parameters
    ----------
    node : rclpy.node.Node
        The caller's node (creates the service clients).
    target : str
        Fully qualified name of the remote node, e.g. ``/rig1/pid_controller``.
    executor : rclpy.executors.Executor, optional
        Executor spinning ``node``, spun while a call is pending; None when another thread
        spins ``node``.
    timeout : float
        Seconds to wait for the services and for each answer.
    stop : threading.Event, optional
        Set from outside to abandon a pending call (it raises :class:`Interrupted`).
    abort : threading.Event, optional
        Set from outside when the remote node is known to be gone: a pending interruptible
        call is abandoned at once (it raises :class:`CallFailed`), and so is every later one
        while it stays set.
    services : sequence of str
        The remote node's ``std_srvs/Trigger`` services to call (``~/reset``,
        ``~/clear_fault``), their clients created now.
    switches : sequence of str
        The remote node's ``std_srvs/SetBool`` services to call (``~/pause``), their clients
        created now; not waited for by :meth:`wait_ready` (a node may lack them).
    lazy_parameters : bool
        Create the parameter-service clients at the first parameter call, not now (a client
        of a node whose parameters are normally never read creates none).

    Raises
    ------
    NoAnswer
        From a call without an answer within ``timeout`` s (the message names the target and
        the call).
    CallFailed
        From a call whose future ended with an exception.

    """

    def __init__(self, node: Node, target: str, executor: Executor | None = None,
                 timeout: float = 10.0, stop: threading.Event | None = None, *,
                 abort: threading.Event | None = None, services: Sequence[str] = ('reset',),
                 switches: Sequence[str] = (), lazy_parameters: bool = False) -> None:
        self.target = target
        self.timeout = timeout
        self._node = node
        self._executor = executor
        self._stop = stop
        self._abort = abort
        self._lock = threading.Lock()
        self._param_client = None if lazy_parameters else AsyncParameterClient(node, target)
        self._triggers = {name: node.create_client(Trigger, f'{target}/{name}')
                          for name in services}
        self._switches = {name: node.create_client(SetBool, f'{target}/{name}')
                          for name in switches}

    @property
    def _params(self) -> AsyncParameterClient:
        """Return the parameter-service clients, created on first use."""
        with self._lock:
            if self._param_client is None:
                self._param_client = AsyncParameterClient(self._node, self.target)
            return self._param_client

    @property
    def has_parameter_clients(self) -> bool:
        """Whether the parameter-service clients exist (a lazy client's first call made)."""
        return self._param_client is not None

    # -- presence ----------------------------------------------------------------------------

    def parameter_services_ready(self) -> bool:
        """Return whether the remote parameter services are available now."""
        return self._params.services_are_ready()

    def service_ready(self, name: str, wait: float = 0.0) -> bool:
        """Return whether the remote service ``~/name`` is there (within ``wait`` s)."""
        client = self._triggers[name] if name in self._triggers else self._switches[name]
        return client.service_is_ready() or (wait > 0 and client.wait_for_service(wait))

    def reset_ready(self) -> bool:
        """Return whether the remote ``~/reset`` is available now."""
        return self.service_ready('reset')

    def wait_ready(self) -> None:
        """Wait until the remote parameter services and Trigger services are available."""
        if not (self._params.wait_for_services(self.timeout) and
                all(c.wait_for_service(self.timeout) for c in self._triggers.values())):
            raise NoAnswer(f'{self.target}: services not available after {self.timeout} s')

    # -- waiting -----------------------------------------------------------------------------

    def result(self, future: Future, what: str, timeout: float | None = None,
               interruptible: bool = True) -> Any:
        """
        Wait for ``future`` at most ``timeout`` s (default: the client's); return its result.

        ``what`` names the call in the errors; ``interruptible=False`` ignores the stop and the
        abort flags (a call that must go through, such as releasing a hold).
        """
        timeout = self.timeout if timeout is None else timeout
        if self._executor is not None:
            self._executor.spin_until_future_complete(future, timeout)
        else:
            done = threading.Event()
            future.add_done_callback(lambda _: done.set())
            deadline = time.monotonic() + timeout
            stop = self._stop if interruptible else None
            abort = self._abort if interruptible else None
            polled = stop is not None or abort is not None
            while not future.done():
                if stop is not None and stop.is_set():
                    future.cancel()
                    raise Interrupted('stopped')
                if abort is not None and abort.is_set():
                    future.cancel()
                    raise CallFailed(f'{what}: abandoned ({self.target} gone)')
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                done.wait(min(left, STOP_CHECK) if polled else left)
        if not future.done():
            future.cancel()
            raise NoAnswer(f'{what}: no answer within {timeout:g} s')
        if future.exception() is not None:
            raise CallFailed(f'{what}: {future.exception()}')
        return future.result()

    # -- calls -------------------------------------------------------------------------------

    def list_parameters(self, timeout: float | None = None) -> list[str]:
        """Return the names of the remote node's parameters."""
        return list(self.result(self._params.list_parameters(), 'list_parameters',
                                timeout).result.names)

    def describe_parameters(self, names: Sequence[str],
                            timeout: float | None = None) -> list[ParameterDescriptor]:
        """Return the descriptors of ``names``."""
        return list(self.result(self._params.describe_parameters(list(names)),
                                'describe_parameters', timeout).descriptors)

    def get_parameters(self, names: Sequence[str], timeout: float | None = None) -> dict[str, Any]:
        """Return the current values of ``names``."""
        names = list(names)
        values = self.result(self._params.get_parameters(names), 'get_parameters',
                             timeout).values
        return {n: parameter_value_to_python(v) for n, v in zip(names, values)}

    def set_parameters(self, values: Mapping[str, Any],
                       timeout: float | None = None) -> list[SetParametersResult]:
        """Set parameters one by one (``set_parameters`` service); one result each."""
        params = [Parameter(k, value=v) for k, v in values.items()]
        return list(self.result(self._params.set_parameters(params), 'set_parameters',
                                timeout).results)

    def set_parameters_atomically(self, values: Mapping[str, Any], timeout: float | None = None,
                                  what: str = 'set_parameters_atomically',
                                  interruptible: bool = True) -> SetParametersResult:
        """Set parameters all or nothing (``set_parameters_atomically`` service)."""
        return self.result(self.set_parameters_atomically_async(values), what, timeout,
                           interruptible).result

    def set_parameters_atomically_async(self, values: Mapping[str, Any]) -> Future:
        """
        Start a ``set_parameters_atomically`` call and return its future at once.

        Its result's ``result`` is the :class:`SetParametersResult`; wait for it with
        :meth:`result`.  Safe to call from any thread.
        """
        params = [Parameter(k, value=v) for k, v in values.items()]
        return self._params.set_parameters_atomically(params)

    def trigger(self, name: str, timeout: float | None = None,
                interruptible: bool = True) -> Trigger.Response:
        """Call the remote Trigger service ``~/name`` (one of ``services``)."""
        return self.result(self._triggers[name].call_async(Trigger.Request()),
                           f'{self.target}/{name}', timeout, interruptible)

    def switch(self, name: str, on: bool, timeout: float | None = None,
               interruptible: bool = True) -> SetBool.Response:
        """Call the remote SetBool service ``~/name`` (one of ``switches``) with ``on``."""
        return self.result(self._switches[name].call_async(SetBool.Request(data=bool(on))),
                           f'{self.target}/{name} {str(bool(on)).lower()}', timeout,
                           interruptible)

    def reset(self, timeout: float | None = None) -> Trigger.Response:
        """Call the remote ``~/reset`` (std_srvs/Trigger)."""
        return self.trigger('reset', timeout)
