# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
One HIL evaluation on one rig: gains in through the parameter services, a recorded step out.

A rig is a ``motor_sim`` + ``pid_controller`` pair in one namespace.  :meth:`RigRunner.evaluate`
does, in this order:

1. make sure the target is a pid_controller: it must declare ``kp``, ``ki``, ``kd`` and ``wd``
   as doubles (``list_parameters`` + ``describe_parameters``, once per controller lifetime);
   otherwise :class:`~dcmotor_ros.hil.errors.NotAController` stops the run, so the tuner never
   writes gains into an unrelated node; likewise the simulator must publish the rig's
   ``motor/velocity`` (:class:`~dcmotor_ros.hil.errors.NotASimulator`);
2. set the four gains with ONE ``set_parameters_atomically`` call and check ``successful``; a
   refusal is returned as a *rejected* evaluation with the controller's reason (penalized), and
   so is a loop that diverges with the gains (a non-finite command: at once, not retried);
3. publish the setpoint step (reliable, transient local, acknowledged before going on);
4. reset the controller then the simulator (their ``~/reset`` services);
5. record ``motor/velocity``, ``motor/current``, ``motor/voltage_command`` and
   ``motor/joint_states`` from the first tick after the reset for the horizon, by simulation
   time (:class:`~dcmotor_ros.hil.recorder.Recorder`);
6. score the recording with the same :class:`~dcmotor_ros.core.objective.Objective` as the model.

A recording with gaps or lost samples, a rig that stops ticking or does not answer, or a
process of the rig that died (``dcmotor hil`` says so on the rig's
:data:`~dcmotor_ros.hil.supervisor.EXIT_TOPIC`, or calls :meth:`RigRunner.fault`) raise
:class:`~dcmotor_ros.hil.errors.RigFault` for the pool to retry.  Every wait is bounded and says
what it waits for when it lasts more than :data:`NOTICE` s.  Works with the simulator in
lockstep (the default for tuning: deterministic, as fast as the middleware allows) and in real
time (the recording then takes the horizon in wall time).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Sequence

import numpy as np
from rcl_interfaces.msg import ParameterType
from rclpy._rclpy_pybind11 import NodeNameNonExistentError
from rclpy.node import Node
from rosbags.typesys import Stores, get_typestore
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import Float64

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.metrics import metrics_of
from dcmotor_ros.core.objective import Objective, PENALTY
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.ros.client import CallFailed, NoAnswer, NodeClient
from dcmotor_ros.ros.qos import DIAGNOSTICS_QOS, STEP_SETPOINT_QOS

from .errors import Diverged, Interrupted, NotAController, NotASimulator, RigFault, RigMissing
from .records import Evaluation, Recording, check_recording
from .recorder import Incomplete, Recorder, RecordingError
from .settings import rig_node, rig_topic
from .supervisor import EXIT_TOPIC

__all__ = ['RigRunner', 'Interrupted', 'RigFault', 'RigMissing', 'NotAController']

_TYPES = get_typestore(Stores.ROS2_JAZZY)

#: Fast DDS repairs a sample its reliable reader missed after the writer's next heartbeat,
#: every 3 s by default: a loop or a recording may stall that long and still be sound.
HEARTBEAT_PERIOD = 3.0
#: Seconds to wait for the repair of samples missing from a recorded window.
REPAIR_WAIT = HEARTBEAT_PERIOD + 2.0
#: Seconds without any tick before a rig counts as stopped.
STALL = HEARTBEAT_PERIOD + 3.0
#: Seconds of waiting after which a wait says what it is waiting for (then again as often).
NOTICE = 5.0
#: Bound of each parameter or reset call to a rig's node, s.
CALL_TIMEOUT = 5.0
#: Seconds a simulator node may be seen without its ``motor/velocity`` publisher before it is
#: refused as not a motor_sim (the graph learns a new node's endpoints one by one).
SIM_GRACE = 2 * HEARTBEAT_PERIOD


class RigRunner:
    """
    Drive one rig through step tests.

    Parameters
    ----------
    node : rclpy.node.Node
        The tuner's node, spun by an executor in another thread (service clients, publisher).
    recorder_node : rclpy.node.Node
        A node no executor spins, for the recorder's subscriptions.
    rig : str
        Namespace, ``'/'`` or ``'/rig0'``.
    simulator, controller : str
        Node names inside the rig namespace (``'/motor_sim'``, ``'/pid_controller'``).
    scenario : Scenario
        Setpoint and horizon of every step.
    objective : Objective
        The cost of a recording.
    wait_timeout : float
        Seconds to wait for missing nodes before :class:`RigMissing`.
    stop : threading.Event
        Set to abort whatever is waiting.
    log : callable
        ``log(text)`` for waiting notices.

    """

    def __init__(self, node: Node, recorder_node: Node, rig: str, simulator: str,
                 controller: str, scenario: Scenario, objective: Objective, *,
                 wait_timeout: float = 30.0, stop: threading.Event | None = None,
                 log: Callable[[str], None] = print) -> None:
        self.node = node
        self.rig = rig
        self.simulator = rig_node(rig, simulator)
        self.controller = rig_node(rig, controller)
        self.scenario = scenario
        self.objective = objective
        self.wait_timeout = wait_timeout
        self.stop = stop or threading.Event()
        self.log = log
        self.params = NodeClient(node, self.controller, timeout=CALL_TIMEOUT, stop=self.stop)
        self.sim_params = NodeClient(node, self.simulator, timeout=CALL_TIMEOUT, stop=self.stop)
        self.setpoint_pub = node.create_publisher(Float64, rig_topic(rig, 'setpoint'),
                                                  STEP_SETPOINT_QOS)
        self.recorder = Recorder(recorder_node, rig)
        self.period_ns = 1_000_000
        self.lockstep = True
        self.plant = cfg.PlantParams()
        self.controller_params = cfg.ControllerParams()
        self._current_gains = (self.controller_params.current_kp,
                               self.controller_params.current_ki)
        self.healthy = False
        self.last_stamp = 0
        self._offset = 0
        self._bag_last = -1
        self._fault: str | None = None
        self._exits = node.create_subscription(
            DiagnosticStatus, rig_topic(rig, EXIT_TOPIC),
            lambda msg: self.fault(msg.message), DIAGNOSTICS_QOS)

    def fault(self, reason: str) -> None:
        """
        Drop the attempt in flight: a process of the rig died (``reason`` names it).

        Thread-safe.  The wait in progress (or the next one) raises
        :class:`~dcmotor_ros.hil.errors.RigFault` with ``reason``, and the rig is waited for
        again before its next evaluation.
        """
        self._fault = reason
        self.healthy = False

    def _check_fault(self) -> None:
        reason, self._fault = self._fault, None
        if reason is not None:
            raise RigFault(reason)

    # -- presence -------------------------------------------------------------------------------

    def missing(self) -> list[str]:
        """Name what of the rig is not visible yet (nodes, services, topics)."""
        names = {(ns.rstrip('/') + '/' + n) for n, ns in
                 self.node.get_node_names_and_namespaces()}
        out = [n for n in (self.simulator, self.controller) if n not in names]
        for client in (self.sim_params, self.params):
            if not client.reset_ready() and client.target not in out:
                out.append(f'{client.target}/reset')
        if not self.params.parameter_services_ready() and self.controller not in out:
            out.append(f'{self.controller} parameter services')
        if not out:
            out += self.recorder.ensure_subscriptions()
        if not out and not self.recorder.matched():
            out.append(f'{rig_topic(self.rig, "motor/*")} publishers')
        return out

    def wait_ready(self, stop: threading.Event | None = None) -> None:
        """
        Wait until the rig's nodes, services and topics are there and the loop ticks.

        Also checks that the controller is a pid_controller and reads the plant and controller
        parameters the rig runs (for the hold of the current loop and the step alignment).

        Raises
        ------
        RigMissing
            After ``wait_timeout`` s, naming what is missing.
        NotAController
            When the controller node does not declare the four gains.
        Interrupted
            When ``stop`` is set.

        """
        stop = stop or self.stop
        t0 = time.monotonic()
        said = -math.inf
        while True:
            missing = self.missing()
            if not missing:
                try:
                    self._check_rig(stop)
                    break
                except RigFault as exc:  # a node seen but gone (killed, not yet forgotten)
                    missing = [str(exc)]
            waited = time.monotonic() - t0
            if waited >= self.wait_timeout:
                raise RigMissing(f'rig {self.rig}: gave up after {self.wait_timeout:g} s waiting '
                                 f'for {", ".join(missing)}', missing)
            if waited - said >= 5.0:
                self.log(f'rig {self.rig}: waiting for {", ".join(missing)} '
                         f'({waited:.0f} s of {self.wait_timeout:g} s)')
                said = waited
            if stop.wait(0.1):
                raise Interrupted('stopped')
        self._fault = None  # a death before now is the past of the processes that answer
        self.healthy = True

    def _check_rig(self, stop: threading.Event) -> None:
        """Verify the controller, read the rig's parameters, make sure the loop ticks."""
        self.verify()
        plant, ctrl = self.read_config()
        try:
            self.plant = cfg.from_mapping(cfg.PlantParams, plant, self.simulator)
            self.controller_params = cfg.from_mapping(cfg.ControllerParams, ctrl,
                                                      self.controller)
        except ConfigError as exc:
            raise NotAController(f'rig {self.rig}: unreadable parameters: {exc}') from None
        self.period_ns = int(round(1e9 / self.plant.rate_hz))
        mode = self._get(self.sim_params, ['mode']).get('mode', 'lockstep')
        self.lockstep = mode == 'lockstep'
        self._current_gains = (self.controller_params.current_kp,
                               self.controller_params.current_ki)
        if self._current_gains == (0.0, 0.0):
            raise RigFault(f'{self.controller} with its current loop off (current_kp = '
                           'current_ki = 0; restart it or set them)')
        if not self.recorder.alive(2.0):
            # A controller that never had a setpoint holds the loop (lockstep waits for it):
            # 0 rad/s starts it at rest.
            self._publish_setpoint(0.0)
            t1 = time.monotonic()
            while not self.recorder.alive(1.0):
                if time.monotonic() - t1 > 5.0:
                    raise RigFault(f'{self.simulator} publishing ticks')
                if stop.wait(0.05):
                    raise Interrupted('stopped')

    # -- services ------------------------------------------------------------------------------

    def _call(self, call: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Make one call of a :class:`NodeClient`; a missing or failed answer is a rig fault."""
        try:
            return call(*args, **kwargs)
        except (NoAnswer, CallFailed) as exc:
            self._check_fault()  # a process of the rig died: blame it, not the call
            self.healthy = False
            raise RigFault(str(exc)) from None

    def _get(self, client: NodeClient, names: Sequence[str]) -> dict:
        listed = self._call(client.list_parameters)
        have = [n for n in names if n in listed]
        if not have:
            return {}
        return self._call(client.get_parameters, have)

    def verify(self) -> None:
        """
        Check that the simulator is a motor_sim and the controller a pid_controller.

        The simulator must publish the rig's ``motor/velocity`` (its graph, not its parameters);
        the controller must declare kp, ki, kd, wd as doubles.

        Raises
        ------
        NotASimulator
            Naming the simulator node and the topic it does not publish.
        NotAController
            Naming the controller node and what it lacks.

        """
        ns, _, name = self.simulator.rpartition('/')
        velocity = rig_topic(self.rig, 'motor/velocity')
        # A motor_sim just (re)started may be seen before all its publishers are: refuse only
        # a node that has not published the velocity for SIM_GRACE s.
        t0 = time.monotonic()
        while velocity not in self._published(name, ns or '/'):
            if time.monotonic() - t0 >= SIM_GRACE:
                raise NotASimulator(f'{self.simulator} does not publish {velocity}: it is not '
                                    'a motor_sim; refusing to drive the rig with it')
            if self.stop.wait(0.1):
                raise Interrupted('stopped')
        listed = set(self._call(self.params.list_parameters))
        lacking = [n for n in GAIN_NAMES if n not in listed]
        if lacking:
            raise NotAController(f'{self.controller} does not declare {", ".join(lacking)}: it is '
                                 'not a pid_controller; refusing to write gains into it')
        desc = self._call(self.params.describe_parameters, GAIN_NAMES)
        wrong = [d.name for d in desc if d.type != ParameterType.PARAMETER_DOUBLE]
        if wrong:
            raise NotAController(f'{self.controller}: {", ".join(wrong)} not of type double: it '
                                 'is not a pid_controller; refusing to write gains into it')

    def _published(self, name: str, namespace: str) -> set[str]:
        """Return the topics node ``namespace/name`` publishes (RigFault: the node is gone)."""
        try:
            return {t for t, _ in self.node.get_publisher_names_and_types_by_node(
                name, namespace)}
        except NodeNameNonExistentError:
            raise RigFault(f'{self.simulator} gone from the graph') from None

    def read_config(self) -> tuple[dict, dict]:
        """Return the rig's plant and controller parameters as declared by its nodes."""
        plant = self._get(self.sim_params, list(cfg.field_specs(cfg.PlantParams)))
        ctrl = self._get(self.params, list(cfg.field_specs(cfg.ControllerParams)))
        return plant, ctrl

    def set_gains(self, gains: Sequence[float]) -> tuple[bool, str]:
        """Set the four gains in ONE ``set_parameters_atomically`` call; return (ok, reason)."""
        res = self._call(self.params.set_parameters_atomically,
                         {n: float(v) for n, v in zip(GAIN_NAMES, gains)})
        return bool(res.successful), res.reason

    def _reset(self, client: NodeClient) -> None:
        res = self._call(client.reset)
        if not res.success:
            raise RigFault(f'{client.target}/reset: {res.message}')

    # -- one evaluation ------------------------------------------------------------------------

    def evaluate(self, gains: Sequence[float], generation: int, individual: int,
                 attempt: int = 1) -> tuple[Evaluation, Recording | None]:
        """
        Score ``gains`` on the live loop.

        Returns
        -------
        evaluation, recording
            A *valid* evaluation and its recording, or a *rejected* one (penalized) and None.

        Raises
        ------
        RigFault
            When the recording is unfit or the rig does not answer (retry).
        Interrupted
            When ``stop`` is set.

        """
        t_wall = time.monotonic()
        gains = tuple(float(v) for v in gains)
        ok, reason = self.set_gains(gains)
        if not ok:
            return Evaluation(generation, individual, gains, PENALTY, status='rejected',
                              reason=reason or 'rejected without a reason', rig=self.rig,
                              attempts=attempt, start_ns=self._bag_stamp(self.last_stamp),
                              end_ns=self._bag_stamp(self.last_stamp),
                              wall_s=time.monotonic() - t_wall), None
        try:
            rec = self._record_step(gains)
        except Diverged as exc:
            self.log(f'evaluation {generation}/{individual} on {self.rig}: {exc}')
            return Evaluation(generation, individual, gains, PENALTY, status='rejected',
                              reason=str(exc), rig=self.rig, attempts=attempt,
                              start_ns=self._bag_stamp(self.last_stamp),
                              end_ns=self._bag_stamp(self.last_stamp),
                              wall_s=time.monotonic() - t_wall), None
        resp = rec.response(gains)
        cost = float(self.objective.score_response(resp)[0])
        ev = Evaluation(generation, individual, gains, cost, rig=self.rig, attempts=attempt,
                        metrics=metrics_of(resp), start_ns=int(rec.stamps[0]),
                        end_ns=int(rec.stamps[-1]), samples=len(rec),
                        wall_s=time.monotonic() - t_wall)
        return ev, rec

    def _record_step(self, gains: tuple) -> Recording:
        """Bring the loop to rest, step the setpoint, record the horizon; return it."""
        samples = self.scenario.samples(self.period_ns * 1e-9)
        r = float(self.scenario.setpoint)
        rec = self.recorder
        rec.arm()
        try:
            self._publish_setpoint(0.0)
            self._rest()
            mark = rec.count('motor/voltage_command')
            self._wait_commands(mark + 2)
            self._publish_setpoint(r)
            first, ticks_then = self._wait_first_nonzero(mark)
            if self.lockstep:
                self._wait_commands(max(first, mark) + samples + 1)
            else:  # the controller may skip ticks in real time: count the ticks
                self._until(lambda: rec.count('motor/joint_states') >= ticks_then + samples + 2,
                            f'{self.simulator} ticking through the horizon')
            self._check_finite(rec.commands(mark), 'after the setpoint step')
            cut = self._complete_cut(gains, samples, mark, first)
        except RecordingError as exc:
            raise RigFault(str(exc)) from None
        finally:
            rec.disarm()
        stamps = self._bag_stamps(cut['stamps'])
        js = cut['raw']['motor/joint_states']
        state = [_TYPES.deserialize_cdr(b, 'sensor_msgs/msg/JointState') for b in js]
        out = Recording(rig=self.rig, stamps=stamps, setpoint=np.full(samples, r),
                        velocity=cut['velocity'], current=cut['current'],
                        voltage=cut['voltage'],
                        position=np.array([_first(m.position) for m in state]),
                        velocity_true=np.array([_first(m.velocity) for m in state]),
                        effort=np.array([_first(m.effort) for m in state]), raw=cut['raw'])
        defect = check_recording(out, samples, self.period_ns)
        if defect:
            raise RigFault(defect)
        self.last_stamp = int(cut['stamps'][-1])
        return out

    def _publish_setpoint(self, value: float) -> None:
        self.setpoint_pub.publish(Float64(data=value))
        if not self.setpoint_pub.wait_for_all_acked(_duration(STALL)):
            self.healthy = False
            raise RigFault(f'{rig_topic(self.rig, "setpoint")}: not acknowledged by the '
                           f'controller within {STALL:g} s')

    def _rest(self) -> None:
        """
        Put plant and controller exactly at rest, with the setpoint 0.

        The current PI gains are held at 0 meanwhile: after a controller reset its command is
        then exactly 0 V whatever it measures, so the simulator's reset is not undone by a
        command computed from the motion before it.  Restored before returning (or raising).
        """
        rec = self.recorder
        try:
            self._hold(True)
            self._reset(self.params)
            self._wait_zero_commands()
            self._reset(self.sim_params)
            self._wait_commands(rec.count('motor/voltage_command') + 2)
            self._reset(self.params)
        finally:
            self._hold(False)

    def _hold(self, on: bool) -> None:
        values = (0.0, 0.0) if on else self._current_gains
        # Releasing the hold is not interruptible: a stopped tuner must not leave it on.
        res = self._call(self.params.set_parameters_atomically,
                         {n: float(v) for n, v in zip(('current_kp', 'current_ki'), values)},
                         what='set_parameters_atomically (current loop hold)',
                         interruptible=on)
        if not res.successful:
            raise RigFault(f'{self.controller}: current loop hold refused: {res.reason}')

    def _wait_zero_commands(self, n: int = 2) -> None:
        """Wait for ``n`` consecutive commands of exactly 0 V, all received after now."""
        rec = self.recorder
        cursor = [rec.count('motor/voltage_command')]
        run = [0]

        def check() -> bool:
            u = rec.commands(cursor[0])
            self._check_finite(u, 'at rest after its reset')
            cursor[0] += u.size
            for v in u:
                run[0] = run[0] + 1 if v == 0.0 else 0
            return run[0] >= n

        self._until(check, f'0 V commands from {self.controller} after its reset')

    def _check_finite(self, u: np.ndarray, when: str) -> None:
        """Raise Diverged when a command in ``u`` is not finite."""
        bad = np.flatnonzero(~np.isfinite(u))
        if bad.size:
            raise Diverged(f'diverged: {self.controller} commanded {u[bad[0]]} V {when} with '
                           'these gains')

    def _wait_commands(self, count: int) -> None:
        rec = self.recorder
        self._until(lambda: rec.count('motor/voltage_command') >= count,
                    f'{self.controller} answering the ticks')

    def _wait_first_nonzero(self, start: int) -> tuple[int, int]:
        """
        Wait for the first non-zero command from position ``start`` on.

        Returns
        -------
        position, ticks
            Its position in the command stream (-1 when none came within 50 horizons: the
            gains answer a step with 0 V) and the ticks recorded when it was seen.

        """
        rec = self.recorder
        cursor = [start]
        found: list[int] = []
        limit = start + 50 * self.scenario.samples(self.period_ns * 1e-9)

        def check() -> bool:
            u = rec.commands(cursor[0])
            nz = np.flatnonzero(u != 0.0)
            if nz.size:
                found.append(cursor[0] + int(nz[0]))
            cursor[0] += u.size
            return bool(found) or cursor[0] > limit

        self._until(check, f'{self.controller} answering the setpoint step',
                    stall=STALL + self.scenario.horizon)
        return (found[0] if found else -1), rec.count('motor/joint_states')

    def _until(self, predicate: Callable[[], bool], what: str, stall: float = STALL,
               timeout: float | None = None) -> None:
        """
        Poll ``predicate`` while ticks flow, saying what it waits for every NOTICE s.

        Raises
        ------
        RigFault
            When nothing moves for ``stall`` s, after ``timeout`` s in all (default:
            ``wait_timeout`` + 10 horizons), or when a process of the rig died.
        Interrupted
            When ``stop`` is set.

        """
        if timeout is None:
            timeout = self.wait_timeout + 10.0 * self.scenario.horizon
        rec = self.recorder
        t0 = time.monotonic()
        last, since, said = -1, t0, t0
        while not predicate():
            n = rec.count('motor/joint_states') + rec.count('motor/voltage_command')
            now = time.monotonic()
            if n != last:
                last, since = n, now
            elif now - since > stall:
                self.healthy = False
                raise RigFault(f'no tick from {self.rig} for {stall:g} s while waiting for '
                               f'{what}')
            if now - t0 > timeout:
                self.healthy = False
                raise RigFault(f'gave up waiting for {what} after {timeout:g} s ({n} messages '
                               'of the rig seen)')
            if now - said >= NOTICE:
                said = now
                self.log(f'rig {self.rig}: waiting for {what} ({now - t0:.0f} s of '
                         f'{timeout:g} s; {n} messages of the rig so far)')
            self._check_fault()
            if self.stop.wait(0.001):
                raise Interrupted('stopped')

    def _complete_cut(self, gains: tuple, samples: int, mark: int, first: int) -> dict:
        """
        Cut the step's window once it is complete.

        Samples the transport dropped reach the recorder when their writer repairs them (see
        :class:`~dcmotor_ros.hil.recorder.Incomplete`): wait up to ``REPAIR_WAIT`` s for them,
        recording on, before calling the recording unfit.
        """
        deadline = time.monotonic() + REPAIR_WAIT
        while True:
            ticks = self.recorder.ticks_since_arm(self.lockstep)
            try:
                return self._cut(ticks, gains, samples, mark, first)
            except Incomplete as exc:
                if time.monotonic() > deadline:
                    raise RigFault(f'{exc} (still after waiting {REPAIR_WAIT:g} s for repairs)'
                                   ) from None
            self._check_fault()
            if self.stop.wait(0.05):
                raise Interrupted('stopped')

    def _cut(self, ticks: Any, gains: tuple, samples: int, mark: int, first: int) -> dict:
        """
        Find the step's first tick, check the rest before it, cut the window.

        The first command computed with the new setpoint is the first non-zero one after the
        loop was at rest (position ``first`` in the command stream), less the leading zero
        commands the model predicts for these gains (usually none: with kp = kd = 0 the first
        answer is still 0 V); it answers the newest tick sampled before it was published.
        """
        u = ticks.values('motor/voltage_command')
        w = ticks.values('motor/velocity')
        i = ticks.values('motor/current')
        lead = self._leading_zeros(gains, samples)
        n_cmd = len(ticks.raw['motor/voltage_command'])
        if lead >= samples:  # the whole response is 0 V: any window at rest will do
            k0 = len(ticks) - samples - 1
        elif first < 0 or first >= n_cmd:
            raise RigFault('no response to the setpoint step recorded')
        else:
            k0 = ticks.tick_of_command(first) - lead
        k_rest = ticks.tick_of_command(mark) if mark < n_cmd else len(ticks)
        before = slice(max(k0 - 2, 0), k0)
        if np.isnan(u[before]).any() or np.isnan(w[before]).any() or np.isnan(i[before]).any():
            raise Incomplete(f'samples missing before the setpoint step (tick {k0})')
        if k0 - k_rest < 2 or np.any(u[before] != 0.0) or np.any(w[before] != 0.0) or \
                np.any(i[before] != 0.0):
            raise RigFault(f'the loop was not at rest before the setpoint step (tick {k0}: '
                           f'u {u[before].tolist()}, w {w[before].tolist()}, '
                           f'i {i[before].tolist()})')
        try:
            return ticks.window(k0, samples, self.period_ns, self.lockstep)
        except Incomplete:
            raise
        except RecordingError as exc:
            raise RigFault(str(exc)) from None

    def _leading_zeros(self, gains: tuple, samples: int) -> int:
        from dcmotor_ros.core.simulate import simulate
        n = min(samples, 5)
        resp = simulate(self.plant, self.controller_params, np.array([gains]),
                        Scenario(setpoint=self.scenario.setpoint, horizon=(n - 1) *
                                 self.period_ns * 1e-9))
        nz = np.flatnonzero(resp.voltage[0] != 0.0)
        return int(nz[0]) if nz.size else samples

    # -- bag time ------------------------------------------------------------------------------

    def _bag_stamps(self, stamps: np.ndarray) -> np.ndarray:
        """Shift a restarted simulator's stamps so the rig's bag time never runs backwards."""
        first = int(stamps[0])
        if first + self._offset <= self._bag_last:
            self._offset = self._bag_last + self.period_ns - first
        out = np.asarray(stamps, dtype=np.int64) + self._offset
        self._bag_last = int(out[-1])
        return out

    def _bag_stamp(self, sim_ns: int) -> int:
        return int(sim_ns) + self._offset

    def close(self) -> None:
        """Stop the recorder thread."""
        self.recorder.stop()


def _zeros_at_end(u: np.ndarray) -> int:
    """Return how many of the last values of ``u`` are exactly 0."""
    nz = np.flatnonzero(u != 0.0)
    return int(u.size - (nz[-1] + 1)) if nz.size else int(u.size)


def _first(a: Any) -> float:
    return float(a[0]) if len(a) else math.nan


def _duration(seconds: float):
    from rclpy.duration import Duration
    return Duration(nanoseconds=int(seconds * 1e9))
