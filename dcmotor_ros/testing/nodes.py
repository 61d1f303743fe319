# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Node processes, an in-process probe node, bounded condition waits: for tests and benchmarks.

Nothing here sleeps to synchronise: :meth:`Probe.wait` spins the probe's executor until a
condition holds and fails with what it was waiting for after a timeout.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Iterator

from dcmotor_ros.hil.processes import package_root
from dcmotor_ros.ros.client import NodeClient
from dcmotor_ros.ros.lifetime import PARENT_ENV
from dcmotor_ros.ros.session import Session

#: Generous timeouts: a loaded 2-core CI machine, numba caches possibly cold.
START_TIMEOUT = 60.0
TIMEOUT = 30.0

#: The checkout under test: node processes import the package from here, whatever is installed.
REPO = package_root()

#: Executor of the probe ('single' or 'events'); the probe spins it with spin_once, where the
#: SingleThreadedExecutor measured faster for many subscriptions.
EXECUTOR = os.environ.get('DCMOTOR_PROBE_EXECUTOR', 'single')

MODULES = {'motor_sim': 'dcmotor_ros.motor_sim_node',
           'pid_controller': 'dcmotor_ros.pid_controller_node'}


class NodeProcess:
    """
    A node started as its own process, its output kept in a file (never a full pipe).

    Parameters
    ----------
    name : str
        ``motor_sim`` or ``pid_controller``, or a full command list.
    env : dict
        Environment (the session's isolated ROS domain: the ``ros_env`` fixture).
    ros_args : list of str
        Arguments after ``--ros-args``.

    """

    def __init__(self, name: str | list[str], env: dict, ros_args: list[str] = ()) -> None:
        if isinstance(name, str):
            cmd = [sys.executable, '-m', MODULES[name]]
            if ros_args:
                cmd += ['--ros-args', *ros_args]
        else:
            cmd = list(name)
        self.cmd = cmd
        env = dict(env)
        env['PYTHONPATH'] = os.pathsep.join(p for p in (REPO, env.get('PYTHONPATH')) if p)
        # A node of the package dies with this test process, as with its supervisor
        # (dcmotor_ros.ros.lifetime): a test run killed by a signal leaves no node behind to
        # disturb the next one.
        env.setdefault(PARENT_ENV, str(os.getpid()))
        self._log = tempfile.NamedTemporaryFile('w+', prefix='node-', suffix='.log',
                                                delete=False)
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     cwd=REPO)

    def output(self) -> str:
        """Everything the process printed so far."""
        with open(self._log.name, encoding='utf-8', errors='replace') as fh:
            return fh.read()

    def count(self, pattern: str) -> int:
        """Occurrences of the regular expression ``pattern`` in the output."""
        return len(re.findall(pattern, self.output()))

    def wait_output(self, pattern: str, timeout: float = START_TIMEOUT) -> None:
        """Wait until the output matches ``pattern`` (the process must stay alive)."""
        wait_until(lambda: re.search(pattern, self.output()) is not None, timeout,
                   f'{pattern!r} in the output of {self.cmd}', alive=self)

    def stop(self, sig: int = signal.SIGINT, timeout: float = TIMEOUT) -> int:
        """Send ``sig``, wait for the exit, return the exit code (kill on timeout)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                raise AssertionError(f'{self.cmd} did not exit {timeout} s after signal {sig}:\n'
                                     + self.output())
        self._log.close()
        return self.proc.returncode

    def wait_exit(self, timeout: float = START_TIMEOUT) -> int:
        """Wait for the process to end by itself; return its exit code."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop(signal.SIGKILL)
            raise AssertionError(f'{self.cmd} still running after {timeout} s:\n'
                                 + self.output())

    def close(self) -> None:
        """Stop the process if it still runs (SIGINT, then SIGKILL) and remove its log."""
        if self.proc.poll() is None:
            # SIGINT first: a supervisor (dcmotor bringup) must stop its own children.
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(TIMEOUT)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        os.unlink(self._log.name)


# A foreign publisher of Float64 (reliable, volatile, keep last 5000: the controller's writer
# QoS) that sends -5.0 as fast as it can for a while: it prints when a subscriber matched and
# when it has sent its last message.
FLOODER = '''
import sys, time
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
topic, seconds, name = sys.argv[1], float(sys.argv[2]), sys.argv[3]
rclpy.init()
node = rclpy.create_node(name)
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
pub = node.create_publisher(Float64, topic, qos)
deadline = time.monotonic() + 60.0
while pub.get_subscription_count() == 0:  # discovery has no event here: a bounded poll
    if time.monotonic() > deadline:
        sys.exit(f'{name}: no subscriber of {topic} matched within 60 s')
    time.sleep(0.01)
print('flooding', flush=True)
msg, n, end = Float64(data=-5.0), 0, time.monotonic() + seconds
while time.monotonic() < end:
    pub.publish(msg)
    n += 1
print(f'sent {n}', flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def flooders(topic: str, seconds: float, count: int, env: dict) -> list[NodeProcess]:
    """Start ``count`` foreign publishers flooding ``topic`` (nodes ``flooder_<i>``)."""
    return [NodeProcess([sys.executable, '-c', FLOODER, topic, str(seconds), f'flooder_{i}'],
                        env) for i in range(count)]


def wait_until(predicate: Callable[[], bool], timeout: float, what: str,
               step: Callable[[], None] | None = None, alive: NodeProcess | None = None) -> None:
    """
    Wait until ``predicate()`` is true, calling ``step()`` (or a short pause) in between.

    Raises AssertionError naming ``what`` after ``timeout`` seconds, or at once if the process
    ``alive`` has ended.
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if alive is not None and alive.proc.poll() is not None:
            raise AssertionError(f'{alive.cmd} ended (rc {alive.proc.returncode}) while waiting '
                                 f'for {what}:\n{alive.output()}')
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
        if step is not None:
            step()
        else:
            time.sleep(0.02)


class Probe:
    """
    The test's own node in its own context, spun only while the test waits.

    Examples
    --------
    >>> with Probe('probe') as probe:
    ...     values = probe.record(Float64, 'motor/velocity')
    ...     probe.wait(lambda: len(values) > 10, 'ten samples')

    """

    def __init__(self, name: str = 'probe', namespace: str = '') -> None:
        self.session = Session(EXECUTOR)
        self.context, self.executor = self.session.context, self.session.executor
        self.node = self.session.add_node(name, namespace=namespace)
        self.subscriptions: dict = {}

    def __enter__(self) -> 'Probe':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.session.close()

    def spin(self, seconds: float = 0.05) -> None:
        """Process callbacks for up to ``seconds`` (one wait of the executor)."""
        self.session.spin_once(seconds)

    def wait(self, predicate: Callable[[], bool], what: str, timeout: float = TIMEOUT,
             alive: NodeProcess | None = None) -> None:
        """Spin until ``predicate()`` holds; fail naming ``what`` after ``timeout``."""
        wait_until(predicate, timeout, what, step=self.spin, alive=alive)

    def record(self, msg_type: type, topic: str, qos: Any = None,
               field: Callable[[Any], Any] = lambda m: m.data) -> list:
        """Subscribe to ``topic`` and return the list that receives ``field(msg)``."""
        from dcmotor_ros.ros.qos import recorder_qos
        values: list = []
        self.subscriptions[topic] = self.node.create_subscription(
            msg_type, topic, lambda m: values.append(field(m)),
            qos if qos is not None else recorder_qos())
        return values

    @contextlib.contextmanager
    def recording(self, msg_type: type, topic: str, qos: Any = None,
                  field: Callable[[Any], Any] = lambda m: m.data) -> Iterator[list]:
        """Record ``topic`` inside a ``with`` block only (keeps a busy probe from lagging)."""
        values = self.record(msg_type, topic, qos, field)
        try:
            yield values
        finally:
            self.node.destroy_subscription(self.subscriptions.pop(topic))

    def client(self, target: str, switches: tuple[str, ...] = ()) -> NodeClient:
        """
        Return a parameter/reset client of the node ``target``, its services waited for.

        ``switches``: SetBool services of the node to call too (``pause``), waited for too.
        """
        client = NodeClient(self.node, target, self.executor, timeout=TIMEOUT,
                            switches=switches)
        client.wait_ready()
        for name in switches:
            if not client.service_ready(name, TIMEOUT):
                raise AssertionError(f'{target}/{name}: no service after {TIMEOUT} s')
        return client


def dcmotor(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    """Run ``dcmotor ARGS`` from this checkout; return the finished process (text output)."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in (REPO, env.get('PYTHONPATH')) if p)
    main = 'import sys; from dcmotor_ros.cli import main; sys.exit(main())'
    return subprocess.run([sys.executable, '-c', main, *args], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


class IdleRig:
    """
    A test module's lockstep rig, its simulated time held while no test uses it.

    A lockstep loop that has been started runs as fast as the transport lets it, at rest too
    (its two nodes take about a core between them): so between the tests that use the rig its
    time is held (the simulator's ``~/pause``, :meth:`idle`) and let go before the next one
    (:meth:`use`); a paused loop runs on exactly where it stopped.

    Parameters
    ----------
    procs : list of NodeProcess
        The rig's processes (simulator first); :attr:`procs`, indexable like the list.
    simulator : str
        The simulator's full name, e.g. ``'/t0/motor_sim'``.

    """

    def __init__(self, procs: list, simulator: str) -> None:
        self.procs = procs
        self.simulator = simulator
        self._probe: Probe | None = None
        self._client: NodeClient | None = None

    def __getitem__(self, i: int) -> NodeProcess:
        return self.procs[i]

    def _switch(self, on: bool) -> None:
        if any(p.proc.poll() is not None for p in self.procs):
            return  # a test stopped the rig: nothing to hold
        if self._client is None:
            self._probe = probe = Probe(f'idle_{self.simulator.strip("/").replace("/", "_")}')
            self._client = NodeClient(probe.node, self.simulator, probe.executor,
                                      timeout=TIMEOUT, services=(), switches=('pause',),
                                      lazy_parameters=True)
            if not self._client.service_ready('pause', TIMEOUT):
                raise AssertionError(f'{self.simulator}/pause: no service after {TIMEOUT} s')
        answer = self._client.switch('pause', on)
        if not answer.success:
            raise AssertionError(f'{self.simulator}/pause {on}: {answer.message}')

    def use(self) -> None:
        """Let the rig's time run (before a test that uses it)."""
        if self._client is not None:
            self._switch(False)

    def idle(self) -> None:
        """Hold the rig's time (after a test that used it)."""
        self._switch(True)

    def close(self) -> None:
        """Let the time run and destroy the probe (before the rig's processes stop)."""
        try:
            self.use()
        finally:
            if self._probe is not None:
                self._probe.close()

    def __enter__(self) -> 'IdleRig':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def held_while_unused(request: Any, fixture: str) -> Iterator[None]:
    """
    Be the body of an autouse fixture that holds the module's :class:`IdleRig` ``fixture``.

    A test that uses the rig gets it running and holds it when it ends; the others leave it
    held.  A module-scoped fixture that uses the rig calls :meth:`IdleRig.use` itself (it is
    set up before this).
    """
    if fixture not in request.fixturenames:
        yield
        return
    rig = request.getfixturevalue(fixture)
    rig.use()
    yield
    rig.idle()
