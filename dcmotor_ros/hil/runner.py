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
3. bring the loop to rest, setpoint 0 (see *Rest* below);
4. publish the setpoint step (reliable, transient local, acknowledged before going on);
5. record ``motor/velocity``, ``motor/current``, ``motor/voltage_command``,
   ``motor/joint_states`` and ``controller/setpoint`` from the step's first tick for the
   horizon, by simulation time (:class:`~dcmotor_ros.hil.recorder.Recorder`), the safety
   supervisor watching every sample (:mod:`~dcmotor_ros.hil.safety`);
6. score the recording with the same :class:`~dcmotor_ros.core.objective.Objective` as the model.

The rig is not assumed to be the model: the runner never reads the simulator's parameters
(``read_plant=False``, the default; ``hybrid`` mode sets it to build its model from them).  The
period is the controller's ``rate_hz``; lockstep or real time is the ``mode`` value of the
simulator's status on ``/diagnostics`` (a status, not a physical parameter).  The step's first
tick is the first one whose command the controller computed with the new setpoint (it
publishes that setpoint with each command on ``controller/setpoint``), whatever the command.

Rest: with the simulator's ``~/reset`` the loop is put exactly at rest (controller reset,
simulator reset, the current loop held at 0 V meanwhile).  Without it (``reset_service: false``,
a real rig) the loop is brought to rest by control: the safe gains (one atomic call), setpoint
0, until ``|velocity|`` and ``|current|`` stay within the rest tolerances for the settle time
(at most ``rest_timeout`` s of ticks), then the controller's integrators are reset (its
``~/reset``) and the gains under test set.  Either way the two ticks before the step must be
within the tolerances.

Outcomes besides *valid* and *rejected*: *aborted* (a sample beyond an abort limit: the safe
gains and setpoint 0 are set at once from the recorder's thread, the recording is cut at the
breach tick, penalized) and *tripped* (the simulator's ``trips`` on ``/diagnostics`` went up
with a trip that latched on a tick of the step, penalized, the simulator's message as reason).
A trip is cleared with the loop at rest: the safe gains (one atomic call), setpoint 0, the
controller's ``~/reset``, then the simulator's ``~/clear_fault`` (never with the gains under
test and the step still on: the bridge would trip again at once).  A trip that latched outside
any run's step (between runs, between a run's gains and its step, after a step) is blamed on no
run: it is logged and counted in :attr:`RigRunner.outside_trips`.

A recording with gaps or lost samples, a rig that stops ticking or does not answer, or a
process of the rig that died (``dcmotor hil`` says so on the rig's
:data:`~dcmotor_ros.hil.supervisor.EXIT_TOPIC`, or calls :meth:`RigRunner.fault`) raise
:class:`~dcmotor_ros.hil.errors.RigFault` for the pool to retry.  A known death is the cause
given for every failure until the rig is waited for again, and a pending call is abandoned the
moment it is known (:meth:`RigRunner.fault`).  Every wait is bounded and says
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
from rclpy.node import Node, NodeNameNonExistentError
from rosbags.typesys import Stores, get_typestore
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from std_msgs.msg import Float64

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.metrics import metrics_of
from dcmotor_ros.core.objective import aborted_penalty, Objective, PENALTY
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.client import CallFailed, NoAnswer, NodeClient
from dcmotor_ros.ros.polled import take_samples
from dcmotor_ros.ros.qos import DIAGNOSTICS_QOS, recorder_qos, STEP_SETPOINT_QOS

from .errors import Diverged, Interrupted, NotAController, NotASimulator, RigFault, RigMissing
from .records import Evaluation, Recording, check_recording
from .recorder import Incomplete, offered_qos, Recorder, RecordingError
from .safety import (Breach, Safety, Supervisor, abort_limits, run_current_limit,
                     run_limit_parameters)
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
#: Statuses of /diagnostics the runner's reader keeps between two reads (every node's).
DIAGNOSTICS_READ_DEPTH = 5000
#: Seconds of waiting after which a wait says what it is waiting for (then again as often).
NOTICE = 5.0
#: Bound of each parameter or Trigger call to a rig's node, s.
CALL_TIMEOUT = 5.0
#: The controller's Trigger services the runner calls.
CONTROLLER_SERVICES = ('reset', 'hold_for_step')
#: The controller's protection envelope, armed with each step's abort limits.
ENVELOPE = ('trip_current', 'trip_velocity')
#: Seconds a failed call or wait waits for the notice of a death of the rig's process (sent by
#: ``dcmotor hil`` within milliseconds of the death) before the failure is its own reason.
FAULT_GRACE = 0.5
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
    safety : Safety, optional
        Abort limits, safe gains, rest tolerances (defaults: :class:`Safety`'s).
    read_plant : bool
        Read the simulator's physical parameters into :attr:`plant` (``hybrid`` mode's model);
        False (the default): never call the simulator's parameter services, :attr:`plant`
        stays the nominal :class:`~dcmotor_ros.core.config.PlantParams`.
    rest : str
        ``'auto'``: rest by the simulator's ``~/reset`` when it offers one, else by control;
        ``'control'``: always by control (a rig whose reset must not be used).

    """

    def __init__(self, node: Node, recorder_node: Node, rig: str, simulator: str,
                 controller: str, scenario: Scenario, objective: Objective, *,
                 wait_timeout: float = 30.0, stop: threading.Event | None = None,
                 log: Callable[[str], None] = print, safety: Safety | None = None,
                 read_plant: bool = False, rest: str = 'auto') -> None:
        if rest not in ('auto', 'control'):
            raise ValueError(f"rest: 'auto' or 'control', got {rest!r}")
        self.node = node
        self.rig = rig
        self.simulator = rig_node(rig, simulator)
        self.controller = rig_node(rig, controller)
        self.scenario = scenario
        self.objective = objective
        self.wait_timeout = wait_timeout
        self.stop = stop or threading.Event()
        self.log = log
        self.safety = safety or Safety()
        self.read_plant = read_plant
        self.rest = rest
        # A pending call is abandoned when a process of the rig dies (fault()), not left to
        # time out: the death is the cause given.
        self._fault_event = threading.Event()
        self.params = NodeClient(node, self.controller, timeout=CALL_TIMEOUT, stop=self.stop,
                                 abort=self._fault_event, services=CONTROLLER_SERVICES)
        # The simulator's ~/reset and ~/clear_fault; its parameter services only with
        # read_plant (a lazy client creates none until a parameter call, which never comes).
        self.sim = NodeClient(node, self.simulator, timeout=CALL_TIMEOUT, stop=self.stop,
                              abort=self._fault_event, services=('reset', 'clear_fault'),
                              lazy_parameters=not read_plant)
        self._status_lock = threading.Lock()
        self._status: dict = {}  # the simulator's latest /diagnostics status
        self._trips: int | None = None  # the simulator's trip count last seen
        self._trip_events: list[tuple[int, int, str]] = []  # (stamp ns, trips, message)
        #: Trips of the rig outside any run's step, not yet taken (:meth:`take_outside_trips`).
        self.outside_trips = 0
        self._step_from: int | None = None  # raw stamp of the last tick before the step
        self._step_span = (0, 0)  # raw stamps of the first and last tick of the last step
        # The simulator's statuses are taken by this runner when it reads them (status(),
        # trips settled after a step), not by the executor: a trip's status, sent before the
        # next tick's samples, is then read before a step whose samples came is judged, never
        # left behind in an executor callback not yet run.  Room for minutes of statuses of
        # every node between two reads.
        self._diag = recorder_node.create_subscription(
            DiagnosticArray, diagnostics.TOPIC, lambda _: None,
            recorder_qos(DIAGNOSTICS_READ_DEPTH, latched=False))
        self._diag_lock = threading.Lock()
        self.setpoint_pub = node.create_publisher(Float64, rig_topic(rig, 'setpoint'),
                                                  STEP_SETPOINT_QOS)
        self.recorder = Recorder(recorder_node, rig)
        self.supervisor = Supervisor(self._on_breach)
        self.recorder.supervisor = self.supervisor
        self._abort_future: Any = None
        self.has_reset = True
        self._rest_said: bool | None = None  # the rest logged last
        self.safe_gains: tuple | None = None
        #: The controller's current_limit when the runner first saw it, A (the rig's own).
        self.rig_current_limit: float | None = None
        self.rig_slew_rate: float | None = None  # its current_slew_rate then, A/s
        #: The controller's trip_current and trip_velocity when first seen (its own envelope).
        self.rig_envelope: dict[str, float] | None = None
        self._limits = (math.inf, math.inf)  # the abort limits of the step in hand (A, rad/s)
        self.period_ns = 1_000_000
        self.lockstep = True
        self.plant = cfg.PlantParams()
        self.controller_params = cfg.ControllerParams()
        self.healthy = False
        self.last_stamp = 0
        self._offset = 0
        self._bag_last = -1
        self._horizon = scenario.horizon  # of the evaluation in progress (bounds the waits)
        self._fault: str | None = None
        self._fault_lock = threading.Lock()
        self._exits = node.create_subscription(
            DiagnosticStatus, rig_topic(rig, EXIT_TOPIC),
            lambda msg: self.fault(msg.message), DIAGNOSTICS_QOS)

    def fault(self, reason: str) -> None:
        """
        Drop the attempt in flight: a process of the rig died (``reason`` names it).

        Thread-safe.  From now until the rig is waited for again (:meth:`wait_ready`), every
        call and wait of the runner that fails, times out or is still pending fails at once
        with :class:`~dcmotor_ros.hil.errors.RigFault` and ``reason``: the death is the cause
        given, whichever timeout would have fired first.
        """
        with self._fault_lock:
            first = self._fault is None
            self._fault = reason
            self.healthy = False
            self._fault_event.set()
        if first:
            self.log(f'rig {self.rig}: {reason}; the attempt in flight is dropped')

    def _check_fault(self) -> None:
        """Raise RigFault naming the process of the rig that died, if one did."""
        reason = self._fault
        if reason is not None:
            raise RigFault(reason)

    def _failure(self, message: str) -> RigFault:
        """
        Return the RigFault of a failed call or wait: a death of the rig's process first.

        A failure with no death known yet waits :data:`FAULT_GRACE` s for one (its notice
        may be on its way) before ``message`` is the reason.
        """
        self.healthy = False
        if self._fault is None:
            self._fault_event.wait(FAULT_GRACE)
        return RigFault(self._fault or message)

    def _clear_faults(self) -> None:
        """Forget the deaths seen so far: the rig is being waited for again."""
        with self._fault_lock:
            self._fault = None
            self._fault_event.clear()

    # -- presence -------------------------------------------------------------------------------

    def missing(self) -> list[str]:
        """Name what of the rig is not visible yet (nodes, services, topics)."""
        names = {(ns.rstrip('/') + '/' + n) for n, ns in
                 self.node.get_node_names_and_namespaces()}
        out = [n for n in (self.simulator, self.controller) if n not in names]
        if not self.params.reset_ready() and self.controller not in out:
            out.append(f'{self.controller}/reset')
        if not self.params.parameter_services_ready() and self.controller not in out:
            out.append(f'{self.controller} parameter services')
        if self.read_plant and not self.sim.parameter_services_ready() and \
                self.simulator not in out:
            out.append(f'{self.simulator} parameter services')
        if not out:
            out += self.recorder.ensure_subscriptions()
        if not out and not self.recorder.matched():
            out.append(f'{rig_topic(self.rig, "motor/*")} publishers')
        if not out and 'level' not in self.status():
            out.append(f'{self.simulator} status on {diagnostics.TOPIC}')
        return out

    def wait_ready(self, stop: threading.Event | None = None) -> None:
        """
        Wait until the rig's nodes, services and topics are there and the loop ticks.

        Also checks that the controller is a pid_controller (with ``~/hold_for_step`` on a rig
        with a simulator ``~/reset``), reads its parameters (the period, its own current limit
        and envelope, the safe gains on first sight) and, with ``read_plant`` only, the
        simulator's.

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
        # After a death, the ticks of the processes that died (and the graph's memory of them)
        # prove nothing: the rig is back when it ticks again after now.
        fresh = t0 if self._fault is not None else None
        # A death seen before now is the past of the processes waited for: those that answer.
        self._clear_faults()
        said = -math.inf
        while True:
            missing = self.missing()
            if not missing:
                try:
                    self._check_rig(stop, fresh)
                    break
                except RigFault as exc:  # a node seen but gone (killed, not yet forgotten)
                    missing = [str(exc)]
                    self._clear_faults()  # known now: wait for the processes that answer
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
        # A death during the wait stays known: the next evaluation fails at once, naming it.
        self.healthy = self._fault is None

    def _check_rig(self, stop: threading.Event, fresh: float | None = None) -> None:
        """
        Verify the controller, read the rig's parameters, make sure the loop ticks.

        ``fresh``: a monotonic time after which a tick must have come (after a death);
        default: a tick within the last 2 s.
        """
        self.verify()
        plant, ctrl = self.read_config()
        try:
            if self.read_plant:
                self.plant = cfg.from_mapping(cfg.PlantParams, plant, self.simulator)
            self.controller_params = cfg.from_mapping(cfg.ControllerParams, ctrl,
                                                      self.controller)
        except ConfigError as exc:
            raise NotAController(f'rig {self.rig}: unreadable parameters: {exc}') from None
        self.period_ns = int(round(1e9 / self.controller_params.rate_hz))
        self.lockstep = self.status().get('values', {}).get('mode') == 'lockstep'
        if self.safe_gains is None:  # the gains the controller had when first seen
            self.safe_gains = tuple(self.safety.safe_gains or self.controller_params.gains)
        if self.rig_current_limit is None:
            self.rig_current_limit = self.controller_params.current_limit
            self.rig_slew_rate = self.controller_params.current_slew_rate
        if self.rig_envelope is None:
            self.rig_envelope = {n: getattr(self.controller_params, n) for n in ENVELOPE}
        has_reset = self.rest == 'auto' and self.sim.service_ready('reset', wait=2.0)
        if has_reset != self._rest_said:  # on first sight and on a change only
            self._rest_said = has_reset
            self.log(f'rig {self.rig}: ' + ('rest by the simulator\'s ~/reset' if has_reset else
                                            f'no {self.simulator}/reset: rest by control'))
        # Seen with its ~/reset, a pid_controller's ~/hold_for_step is seen within SIM_GRACE.
        if has_reset and not self.params.service_ready('hold_for_step', wait=SIM_GRACE):
            raise NotAController(f'{self.controller} offers no ~/hold_for_step: not a '
                                 'pid_controller that can be held at rest for a step')
        self.has_reset = has_reset
        if (self.controller_params.current_kp, self.controller_params.current_ki) == (0.0, 0.0):
            raise RigFault(f'{self.controller} with its current loop off (current_kp = '
                           'current_ki = 0; restart it or set them)')

        def ticking(within: float) -> bool:
            return (self.recorder.alive(within) if fresh is None
                    else self.recorder.arrived_since(fresh))

        if not ticking(2.0):
            # A controller that never had a setpoint holds the loop (lockstep waits for it):
            # 0 rad/s starts it at rest.
            self._publish_setpoint(0.0)
            t1 = time.monotonic()
            while not ticking(1.0):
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
            raise self._failure(str(exc)) from None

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
        """
        Return the rig's plant and controller parameters as declared by its nodes.

        The plant's only with ``read_plant`` (else ``{}``: a real rig has no physical
        parameters to read).
        """
        plant = self._get(self.sim, list(cfg.field_specs(cfg.PlantParams))) \
            if self.read_plant else {}
        ctrl = self._get(self.params, list(cfg.field_specs(cfg.ControllerParams)))
        return plant, ctrl

    # -- the simulator's status, trips -----------------------------------------------------

    def _read_diagnostics(self) -> None:
        """Take the statuses received since the last read (thread-safe)."""
        with self._diag_lock:
            try:
                for msg, _ in take_samples(self._diag):
                    self._on_diagnostics(msg)
            except Exception:  # noqa: BLE001 - node destroyed under us at shutdown
                return

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if values.get('node') != self.simulator:  # the publisher's full name
                continue
            with self._status_lock:
                self._status = {'level': status.level, 'message': status.message,
                                'values': values}
                if 'trips' not in values:
                    continue
                trips = int(values['trips'])
                if self._trips is not None and trips > self._trips:
                    # When it latched, in the clock of the rig's samples: the stamp of the
                    # tick the status was published at, as on motor/joint_states (k / rate_hz
                    # in lockstep; in real time the first tick's ROS time plus k / rate_hz,
                    # which overruns set apart from the status's own stamp).
                    stamp = int(values['tick_stamp'])
                    self._trip_events.append((stamp, trips - self._trips, status.message))
                self._trips = trips  # a restarted simulator counts from 0 again

    def status(self) -> dict:
        """Return the simulator's latest status: ``level``, ``message``, ``values`` (or {})."""
        self._read_diagnostics()
        with self._status_lock:
            return dict(self._status)

    def _settle_trips(self, first_ns: float = math.inf, last_ns: float = math.inf) -> str:
        """
        Account for the trips reported so far: in the step ``(first_ns, last_ns]`` or outside.

        A trip latched on a tick after the step's first tick, up to its last, is the step's: its
        message is returned ('' when none).  Every other trip (between runs, between a run's
        gains and its step, after its step) is counted in :attr:`outside_trips` and logged,
        blamed on no run.  Without a step (the default) every trip reported is outside.
        """
        self._read_diagnostics()
        with self._status_lock:
            events, self._trip_events = self._trip_events, []
        why = ''
        for stamp, n, message in events:
            if first_ns < stamp <= last_ns:
                why = message or 'level ERROR'
                continue
            self.outside_trips += n
            self.log(f'rig {self.rig}: {self.simulator} tripped outside any run\'s step (at '
                     f'{stamp * 1e-9:.3f} s of the rig: {message}); counted outside the runs')
        return why

    def take_outside_trips(self) -> int:
        """
        Return the trips of the rig outside any run's step since the last call, and reset.

        Call it between evaluations (none in flight on this rig): every trip reported until
        then that no step claimed is outside.
        """
        self._settle_trips()
        n, self.outside_trips = self.outside_trips, 0
        return n

    def _clear_fault(self, why: str) -> None:
        """
        Clear a trip with the loop at rest: safe gains, setpoint 0, controller reset, clear.

        The safe gains (one atomic call) and the setpoint 0 come first, then the controller's
        ``~/reset`` (its integrators wound up during the 0 V of the trip), and only then the
        simulator's ``~/clear_fault``: the re-enabled bridge meets a controller at rest, not
        the gains under test and the step.  RigFault when the simulator has no
        ``~/clear_fault`` or a call is refused.
        """
        if not self.sim.service_ready('clear_fault', wait=2.0):
            self.healthy = False
            raise RigFault(f'{self.simulator} tripped ({why}) and offers no ~/clear_fault')
        res = self._call(self.params.set_parameters_atomically, self._safe_parameters(),
                         what='set_parameters_atomically (safe gains)', interruptible=False)
        if not res.successful:
            self.healthy = False
            raise RigFault(f'{self.controller}: safe gains refused: {res.reason}')
        self._publish_setpoint(0.0)
        if self.params.reset_ready():
            self._trigger(self.params, 'reset')
        self._trigger(self.sim, 'clear_fault')
        with self._status_lock:  # cleared: a stale ERROR status is no longer the state
            if self._status.get('level') == diagnostics.ERROR:
                self._status['level'] = diagnostics.OK
        self.log(f'rig {self.rig}: {self.simulator} tripped ({why}); fault cleared at rest '
                 '(safe gains, setpoint 0, controller reset)')

    @property
    def run_current_limit(self) -> float:
        """Return the controller's current limit during the run, A (see ``abort_current``)."""
        rig = self.rig_current_limit or self.controller_params.current_limit
        return run_current_limit(self.safety.abort_current, rig)

    def _arm(self, setpoint: float) -> None:
        """Derive the abort limits of a step to ``setpoint`` (the envelope's and supervisor's)."""
        current_limit = self.rig_current_limit or self.controller_params.current_limit
        self._limits = abort_limits(self.safety.abort_current, self.safety.abort_velocity,
                                    current_limit, setpoint)

    def _envelope(self) -> dict[str, float]:
        """
        Return the controller's envelope for the step in hand: the abort limits.

        A limit of the rig's own envelope that is tighter stays (0 there means off).
        """
        own = self.rig_envelope or {}
        specs = cfg.field_specs(cfg.ControllerParams)
        out = {}
        for name, limit in zip(ENVELOPE, self._limits):
            mine = own.get(name, 0.0)
            limit = min(limit, specs[name]['le'])  # beyond the parameter's bound: as good as off
            out[name] = float(min(mine, limit) if mine > 0 else limit)
        return out

    def _gain_call(self, gains: Sequence[float]) -> dict[str, float]:
        """
        Return the parameters of one gain set's atomic call.

        The four gains, the controller's envelope armed with the step's abort limits, and the
        run's current limit where it is lowered: one call, so no tick runs the gains under test
        without the envelope that guards them.
        """
        values = {n: float(v) for n, v in zip(GAIN_NAMES, gains)}
        if math.isfinite(self._limits[0]):
            values.update(self._envelope())
        if self.rig_current_limit is not None:
            values.update(run_limit_parameters(self.safety.abort_current,
                                               self.rig_current_limit, self.rig_slew_rate))
        return values

    def set_gains(self, gains: Sequence[float], step: bool = True) -> tuple[bool, str]:
        """
        Set the four gains in ONE ``set_parameters_atomically`` call; return (ok, reason).

        ``step``: the gains of a step under test (the envelope armed with its abort limits);
        False: gains to keep (the tuned ones applied), with the controller's own envelope.
        """
        values = self._gain_call(gains)
        if not step:
            values.update(self.rig_envelope or {})
        res = self._call(self.params.set_parameters_atomically, values)
        if res.successful and not step:
            self._trigger(self.params, 'reset')  # a hold for a step ends: the gains regulate
        return bool(res.successful), res.reason

    def restore(self, timeout: float = 2.0) -> str:
        """
        Give the controller back the safe gains, its own current limit and envelope (at the end).

        Then ``~/reset``: a controller held for a step regulates its setpoint again.

        Best effort, not interruptible, bounded by ``timeout`` s: returns '' or the problem.
        """
        if self.safe_gains is None:
            return ''
        values = {n: float(v) for n, v in zip(GAIN_NAMES, self.safe_gains)}
        if self.rig_current_limit is not None:
            values.update(current_limit=self.rig_current_limit,
                          current_slew_rate=self.rig_slew_rate)
        values.update(self.rig_envelope or {})
        try:
            res = self.params.set_parameters_atomically(values, timeout=timeout,
                                                        interruptible=False)
        except (NoAnswer, CallFailed) as exc:
            return f'{self.controller}: the safe gains not restored ({exc})'
        if not res.successful:
            return f'{self.controller}: {res.reason}'
        try:  # a hold for a step ends: the safe gains regulate the setpoint from rest
            self.params.trigger('reset', timeout=timeout, interruptible=False)
        except (NoAnswer, CallFailed) as exc:
            return f'{self.controller}: still held for a step ({exc})'
        return ''

    def _trigger(self, client: NodeClient, name: str) -> None:
        """Call ``client``'s Trigger service ``~/name``; RigFault when it answers failure."""
        res = self._call(client.trigger, name)
        if not res.success:
            raise RigFault(f'{client.target}/{name}: {res.message}')

    # -- one evaluation ------------------------------------------------------------------------

    def evaluate(self, gains: Sequence[float], generation: int, individual: int,
                 attempt: int = 1, scenario: Scenario | None = None
                 ) -> tuple[Evaluation, Recording | None]:
        """
        Score ``gains`` on the live loop.

        Parameters
        ----------
        gains : sequence of 4 floats
            kp, ki, kd, wd.
        generation, individual, attempt : int
            Where the evaluation belongs (copied into its record).
        scenario : Scenario, optional
            Setpoint and horizon of this step (an identification experiment's size and
            direction); default: the runner's.

        Returns
        -------
        evaluation, recording
            A *valid* evaluation and its recording; an *aborted* one (penalized) and the
            recording cut at the breach; a *tripped* one (penalized) and its recording or None;
            a *rejected* one (penalized) and None.

        Raises
        ------
        RigFault
            When the recording is unfit or the rig does not answer (retry).
        Interrupted
            When ``stop`` is set.

        """
        self._check_fault()  # a death since the rig was last waited for: this attempt is lost
        t_wall = time.monotonic()
        gains = tuple(float(v) for v in gains)
        scenario = scenario or self.scenario
        self._horizon = scenario.horizon
        self._step_from = None
        if self.status().get('level') == diagnostics.ERROR:  # a trip seen after the last one
            self._clear_fault(self.status().get('message') or 'level ERROR')
        self._settle_trips()  # every trip so far is outside this run's step
        self._arm(scenario.setpoint)
        if not self.has_reset:
            self._rest_by_control()
        ok, reason = self.set_gains(gains)
        if not ok:
            return Evaluation(generation, individual, gains, PENALTY, status='rejected',
                              reason=reason or 'rejected without a reason', rig=self.rig,
                              attempts=attempt, start_ns=self._bag_stamp(self.last_stamp),
                              end_ns=self._bag_stamp(self.last_stamp),
                              wall_s=time.monotonic() - t_wall), None
        try:
            rec, breach = self._record_step(gains, scenario)
        except Diverged as exc:
            self.log(f'evaluation {generation}/{individual} on {self.rig}: {exc}')
            return Evaluation(generation, individual, gains, PENALTY, status='rejected',
                              reason=str(exc), rig=self.rig, attempts=attempt,
                              start_ns=self._bag_stamp(self.last_stamp),
                              end_ns=self._bag_stamp(self.last_stamp),
                              wall_s=time.monotonic() - t_wall), None
        except RigFault as exc:
            # No window: a trip after the last tick seen before the step is the step's.
            why = self._settle_trips(self._step_from) if self._step_from is not None else ''
            if not why:
                raise
            self._clear_fault(why)
            return Evaluation(generation, individual, gains, PENALTY, status='tripped',
                              reason=f'{why} ({exc})', rig=self.rig, attempts=attempt,
                              start_ns=self._bag_stamp(self.last_stamp),
                              end_ns=self._bag_stamp(self.last_stamp),
                              wall_s=time.monotonic() - t_wall), None
        why = self._settle_trips(*self._step_span)
        if why or self.status().get('level') == diagnostics.ERROR:
            self._clear_fault(why or self.status().get('message') or 'level ERROR')
        resp = rec.response(gains)
        ev = Evaluation(generation, individual, gains, PENALTY, rig=self.rig, attempts=attempt,
                        metrics=metrics_of(resp), start_ns=int(rec.stamps[0]),
                        end_ns=int(rec.stamps[-1]), samples=len(rec),
                        initial_velocity=float(rec.velocity[0]))
        if breach is not None:
            ev.status, ev.reason = 'aborted', breach['reason']
            ev.breach_tick, ev.end_tick = breach['tick'], len(rec) - 1
            if breach['latency'] > 0:
                ev.safe_tick = breach['tick'] + breach['latency']
            # Graded: the GA learns towards gains that stay within the limits longer.
            ev.cost = aborted_penalty(breach['tick'], scenario.samples(self.period_ns * 1e-9),
                                      breach['value'], breach['limit'])
        elif why:
            ev.status, ev.reason = 'tripped', why
        else:
            ev.cost = float(self.objective.score_response(resp)[0])
        ev.wall_s = time.monotonic() - t_wall
        return ev, rec

    def _record_step(self, gains: tuple, scenario: Scenario) -> tuple[Recording, dict | None]:
        """
        Bring the loop to rest, step the setpoint, record the horizon; return it.

        Returns
        -------
        recording, breach
            The recording (cut at the breach tick when the supervisor aborted the step) and
            the breach (``reason``, ``tick`` from the step's first tick, ``latency``: the
            ticks from the breach to the first tick the rig ran with a command computed with
            the setpoint 0, the controller's envelope or the supervisor's, -1 if not recorded)
            or None.

        """
        samples = scenario.samples(self.period_ns * 1e-9)
        r = float(scenario.setpoint)
        rec = self.recorder
        breach = None
        rec.arm()
        try:
            if self.has_reset:
                self._rest()  # braked, then held for the step at 0 V, the simulator reset
            else:
                self._publish_setpoint(0.0)
            mark = rec.count('motor/voltage_command')
            self._wait_commands(mark + 2)
            self._step_from = rec.last_stamp()
            self.supervisor.arm(*self._limits)
            self._publish_setpoint(r)
            first, ticks_then = self._wait_first_applied(mark, r, samples)
            sup = self.supervisor
            fired = sup.fired
            if fired.is_set():
                pass
            elif self.lockstep:
                self._until(lambda: fired.is_set() or
                            rec.count('motor/voltage_command') >= first + samples + 1,
                            f'{self.controller} answering the ticks')
            else:  # the controller may skip ticks in real time: count the ticks
                self._until(lambda: fired.is_set() or
                            rec.count('motor/joint_states') >= ticks_then + samples + 2,
                            f'{self.simulator} ticking through the horizon')
            sup.disarm()
            found = sup.breach if fired.is_set() else None
            if found is not None:
                self._finish_abort()
            else:
                cut = self._complete_cut(lambda ticks: self._cut(ticks, samples, mark, first))
                found = cut.pop('missed', None)
                breach = cut.pop('latched', None)
                if found is not None:
                    # A sample beyond the abort limits the supervisor had not been shown when
                    # the horizon's commands were counted (the recorder takes one topic after
                    # another): its verdict and its safe state, now.
                    self._on_breach(found)
                    self._finish_abort()
            self._check_finite(rec.commands(mark), 'after the setpoint step')
            if found is not None:
                cut, breach = self._complete_cut(
                    lambda ticks: self._cut_aborted(ticks, samples, mark, first, r, found))
        except RecordingError as exc:
            raise RigFault(str(exc)) from None
        finally:
            self.supervisor.disarm()
            rec.disarm()
        n = len(cut['stamps'])
        stamps = self._bag_stamps(cut['stamps'])
        js = cut['raw']['motor/joint_states']
        state = [_TYPES.deserialize_cdr(b, 'sensor_msgs/msg/JointState') for b in js]
        out = Recording(rig=self.rig, stamps=stamps, setpoint=np.full(n, r),
                        velocity=cut['velocity'], current=cut['current'],
                        voltage=cut['voltage'],
                        position=np.array([_first(m.position) for m in state]),
                        velocity_true=np.array([_first(m.velocity) for m in state]),
                        effort=np.array([_first(m.effort) for m in state]), raw=cut['raw'])
        defect = check_recording(out, n, self.period_ns)
        if defect:
            raise RigFault(defect)
        self.last_stamp = int(cut['stamps'][-1])
        self._step_span = (int(cut['stamps'][0]), int(cut['stamps'][-1]))
        return out, breach

    # -- the safety supervisor ---------------------------------------------------------------

    def _safe_parameters(self) -> dict[str, float]:
        return self._gain_call(self.safe_gains or self.controller_params.gains)

    def _on_breach(self, breach: Breach) -> None:
        """
        In the recorder's take thread: safe gains (one atomic call) and setpoint 0, now.

        The second layer: the controller's envelope, armed with the same limits, has braked
        since the breach tick unless it missed the sample (a tick skipped in real time).  The
        setpoint 0 goes first, so the safe gains (which re-arm a latched envelope) meet it.
        The call is only started here (the take thread must not block); :meth:`_finish_abort`
        waits for its answer.
        """
        self.setpoint_pub.publish(Float64(data=0.0))
        self._abort_future = self.params.set_parameters_atomically_async(self._safe_parameters())

    def _finish_abort(self) -> None:
        """Wait for the supervisor's calls to be answered and acknowledged; RigFault if not."""
        # Not interruptible: a stopped tuner must not leave the gains under test on.
        res = self._call(self.params.result, self._abort_future,
                         'set_parameters_atomically (safe gains)', interruptible=False).result
        if not res.successful:
            self.healthy = False
            raise RigFault(f'{self.controller}: safe gains refused: {res.reason}')
        if not self._acked(STALL):
            raise self._failure(f'{rig_topic(self.rig, "setpoint")}: setpoint 0 not '
                                'acknowledged')
        # Let the commands computed with setpoint 0 come in (the measured latency).
        self._wait_commands(self.recorder.count('motor/voltage_command') + 2)

    def _cut_aborted(self, ticks: Any, samples: int, mark: int, first: int, setpoint: float,
                     breach: Breach) -> tuple[dict, dict | None]:
        """
        Cut the step's window at the breach tick; return it and the breach record.

        The verdict is the window's: the first sample in it beyond an abort limit (the
        supervisor, shown one topic after another, may have seen a later one first), and none
        when the breach came after the horizon (the safe state came after the step).
        """
        rows = np.flatnonzero(ticks.index[breach.topic] == breach.row)
        if not rows.size:
            raise Incomplete(f'{breach.topic}: the breach sample not lined up yet')
        kb = int(rows[0])
        if first < 0:  # the breach was seen before the step's first command
            first = self._first_applied(mark, setpoint)
        if first >= len(ticks.raw['motor/voltage_command']):
            raise Incomplete("the step's first command not lined up yet")
        k0 = min(ticks.tick_of_command(first), kb)
        earlier = self._first_beyond(ticks, k0, kb - k0)
        if earlier is not None:
            k, breach = earlier
            kb = k0 + k
        if kb - k0 >= samples:
            self.log(f'{self.rig}: {breach.reason(kb - k0)}, after the horizon of '
                     f'{samples} ticks: the step itself stayed within the limits')
            cut = self._cut(ticks, samples, mark, first)
            cut.pop('missed', None)  # none: the window was searched above
            return cut, cut.pop('latched', None)
        self._check_rest(ticks, k0, mark)
        try:
            cut = ticks.window(k0, min(kb - k0 + 1, samples), self.period_ns, self.lockstep)
        except Incomplete:
            raise
        except RecordingError as exc:
            raise RigFault(str(exc)) from None
        # Row k holds the command the rig runs with from tick k + 1 on.
        sp = ticks.values('controller/setpoint', slice(kb, None))
        known = np.flatnonzero(~(sp != 0.0))  # 0, or not lined up yet (NaN)
        if known.size and np.isnan(sp[known[0]]):
            raise Incomplete('controller/setpoint: the safe state\'s setpoint not lined up yet')
        after = int(known[0]) + 1 if known.size else -1
        reason = breach.reason(kb - k0) + (f' (the safe state in effect {after} ticks later)'
                                           if after > 0 else '')
        return cut, {'reason': reason, 'tick': kb - k0, 'latency': after,
                     'value': breach.value, 'limit': breach.limit}

    def _first_beyond(self, ticks: Any, k0: int, n: int) -> tuple[int, Breach] | None:
        """Return the first sample of the ticks ``k0 .. k0 + n - 1`` beyond an abort limit."""
        current, velocity = self._limits
        first = None
        for topic, limit in (('motor/velocity', velocity), ('motor/current', current)):
            v = ticks.values(topic, slice(k0, k0 + n))
            bad = np.flatnonzero(~(np.abs(v) <= limit) & ~np.isnan(v))
            if bad.size and (first is None or bad[0] < first[0]):
                k = int(bad[0])
                first = (k, Breach(topic, float(v[k]), limit, int(ticks.index[topic][k0 + k])))
        return first  # (its tick from k0, the breach)

    def _first_applied(self, mark: int, setpoint: float) -> int:
        """Return the position of the first command from ``mark`` on with ``setpoint``."""
        sp = self.recorder.applied_setpoints(mark)
        known = np.flatnonzero(~(sp != setpoint))  # the setpoint, or not lined up yet (NaN)
        if not known.size or np.isnan(sp[known[0]]):
            raise Incomplete("controller/setpoint: the step's first command not lined up yet")
        return mark + int(known[0])

    # -- rest ----------------------------------------------------------------------------------

    def _rest_by_control(self) -> None:
        """
        Bring the loop to rest without ``~/reset``: safe gains, setpoint 0, settle, reset.

        Waits until ``|velocity| <= rest_velocity_tolerance`` and ``|current| <=
        rest_current_tolerance`` on ``rest_settle_time`` s of consecutive ticks, at most
        ``rest_timeout`` s of ticks; then resets the controller's integrators.

        Raises
        ------
        RigFault
            When the safe gains are refused or the loop does not settle in time.

        """
        sf = self.safety
        res = self._call(self.params.set_parameters_atomically, self._safe_parameters(),
                         what='set_parameters_atomically (safe gains)')
        if not res.successful:
            raise RigFault(f'{self.controller}: safe gains refused: {res.reason}')
        rec = self.recorder
        rec.arm()
        try:
            self._publish_setpoint(0.0)
            dt = self.period_ns * 1e-9
            need = max(1, int(math.ceil(sf.rest_settle_time / dt)))
            limit = int(math.ceil(sf.rest_timeout / dt))
            streams = {'motor/velocity': sf.rest_velocity_tolerance,
                       'motor/current': sf.rest_current_tolerance}
            cursor = {name: 0 for name in streams}
            run = {name: 0 for name in streams}
            last = {name: math.nan for name in streams}

            def settled() -> bool:
                for name, tol in streams.items():
                    v = rec.samples(name, cursor[name])
                    cursor[name] += v.size
                    for x in v:
                        run[name] = run[name] + 1 if abs(x) <= tol else 0
                    if v.size:
                        last[name] = float(v[-1])
                if all(n >= need for n in run.values()):
                    return True
                if cursor['motor/velocity'] > limit:
                    raise RigFault(
                        f'{self.rig}: not at rest after {sf.rest_timeout:g} s of control with '
                        f'the safe gains (waiting for |velocity| <= '
                        f'{sf.rest_velocity_tolerance:g} rad/s and |current| <= '
                        f'{sf.rest_current_tolerance:g} A for {sf.rest_settle_time:g} s; last '
                        f'{last["motor/velocity"]:.4g} rad/s, {last["motor/current"]:.4g} A)')
                return False

            self._until(settled, f'{self.rig} coming to rest with the safe gains',
                        timeout=self._bound() + sf.rest_timeout)
            self._trigger(self.params, 'reset')
        finally:
            rec.disarm()

    def _check_rest(self, ticks: Any, k0: int, mark: int) -> None:
        """
        Check the two ticks before ``k0``: recorded, setpoint 0, within the tolerances.

        After rest by control the current is not checked there: it was held within its
        tolerance while settling, but the integrators' reset and the gains under test answer
        the residual velocity error at once (a stiff set draws tens of amperes against 1 rad/s),
        and that is the state the step starts from.
        """
        u = ticks.values('motor/voltage_command')
        w = ticks.values('motor/velocity')
        i = ticks.values('motor/current')
        n_cmd = len(ticks.raw['motor/voltage_command'])
        k_rest = ticks.tick_of_command(mark) if mark < n_cmd else len(ticks)
        before = slice(max(k0 - 2, 0), k0)
        sp = ticks.values('controller/setpoint', before)
        if np.isnan(u[before]).any() or np.isnan(w[before]).any() or \
                np.isnan(i[before]).any() or np.isnan(sp).any():
            raise Incomplete(f'samples missing before the setpoint step (tick {k0})')
        sf = self.safety
        if k0 - k_rest < 2 or np.any(sp != 0.0) or \
                np.any(np.abs(w[before]) > sf.rest_velocity_tolerance) or \
                self.has_reset and np.any(np.abs(i[before]) > sf.rest_current_tolerance):
            raise RigFault(f'the loop was not at rest before the setpoint step (tick {k0}: '
                           f'setpoint {sp.tolist()}, u {u[before].tolist()}, '
                           f'w {w[before].tolist()}, i {i[before].tolist()})')

    # -- the step ------------------------------------------------------------------------------

    def _publish_setpoint(self, value: float) -> None:
        self.setpoint_pub.publish(Float64(data=value))
        if not self._acked(STALL):
            raise self._failure(f'{rig_topic(self.rig, "setpoint")}: not acknowledged by the '
                                f'controller within {STALL:g} s')

    def _acked(self, timeout: float) -> bool:
        """
        Wait until the setpoint's readers acknowledged it, at most ``timeout`` s.

        False at once when a process of the rig died meanwhile (its reader never will).
        """
        deadline = time.monotonic() + timeout
        while not self._fault_event.is_set():
            left = deadline - time.monotonic()
            if self.setpoint_pub.wait_for_all_acked(_duration(min(max(left, 0.0), 0.1))):
                return True
            if left <= 0:
                return False
        return False

    def _rest(self) -> None:
        """
        Put plant and controller exactly at rest, with the setpoint 0, held for the step.

        The motor is first braked with the current loop on and the setpoint 0 (:meth:`_brake`:
        the gains under test, already set, brake within the controller's current limit).  The
        controller is then held for the step (``~/hold_for_step``): 0 V on every tick and its
        state at zero, so the simulator's reset is not undone by a command computed from the
        motion before it, and the gains under test do not answer the rest's sensor noise.  The
        step's setpoint releases the hold on the tick that receives it, from the zero state.
        """
        rec = self.recorder
        self._brake()
        self._trigger(self.params, 'hold_for_step')
        self._wait_zero_commands()
        self._trigger(self.sim, 'reset')
        self._wait_commands(rec.count('motor/voltage_command') + 2)

    def _brake(self) -> None:
        """
        Slow the motor with the current loop on and the setpoint 0, before the rest's hold.

        The hold commands 0 V: on a motor still turning that shorts its back-EMF (the paper's
        drive at 36.7 rad/s: towards 4.5 kA within its 74 ms armature time constant), and a
        bridge's overcurrent protection trips.  With the current loop on, the braking current
        stays within the controller's limit.  Waits for ``|velocity| <=
        rest_velocity_tolerance`` on two consecutive ticks, at most ``rest_timeout`` s of ticks
        (the hold follows all the same: the reset makes the rest exact).
        """
        sf = self.safety
        rec = self.recorder
        start = rec.count('motor/velocity')
        cursor, run = [start], [0]
        limit = int(math.ceil(sf.rest_timeout / (self.period_ns * 1e-9)))
        self._publish_setpoint(0.0)

        def slow() -> bool:
            v = rec.samples('motor/velocity', cursor[0])
            cursor[0] += v.size
            for x in v:
                run[0] = run[0] + 1 if abs(x) <= sf.rest_velocity_tolerance else 0
            return run[0] >= 2 or cursor[0] - start > limit

        self._until(slow, f'{self.rig} braking to rest', timeout=self._bound() + sf.rest_timeout)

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

    def _wait_first_applied(self, start: int, setpoint: float, samples: int) -> tuple[int, int]:
        """
        Wait for the first command from position ``start`` on computed with ``setpoint``.

        Returns
        -------
        position, ticks
            Its position in the command stream (-1 when the supervisor fired first) and the
            ticks recorded when it was seen.

        """
        rec = self.recorder
        cursor = [start]
        found: list[int] = []

        def check() -> bool:
            sp = rec.applied_setpoints(cursor[0])
            hit = np.flatnonzero(sp == setpoint)
            if hit.size:
                found.append(cursor[0] + int(hit[0]))
                return True
            nan = np.flatnonzero(np.isnan(sp))  # not taken yet: look again from there
            cursor[0] += int(nan[0]) if nan.size else sp.size
            return self.supervisor.fired.is_set()

        self._until(check, f'a command of {self.controller} computed with the setpoint step',
                    stall=STALL + samples * self.period_ns * 1e-9)
        return (found[0] if found else -1), rec.count('motor/joint_states')

    def _bound(self) -> float:
        """Return the default bound of a wait, s: ``wait_timeout`` + 10 horizons."""
        return self.wait_timeout + 10.0 * self._horizon

    def _until(self, predicate: Callable[[], bool], what: str, stall: float = STALL,
               timeout: float | None = None) -> None:
        """
        Poll ``predicate`` while ticks flow, saying what it waits for every NOTICE s.

        Raises
        ------
        RigFault
            When nothing moves for ``stall`` s, after ``timeout`` s in all (default:
            :meth:`_bound`), or when a process of the rig died.
        Interrupted
            When ``stop`` is set.

        """
        if timeout is None:
            timeout = self._bound()
        rec = self.recorder
        t0 = time.monotonic()
        last, since, said = -1, t0, t0
        while not predicate():
            self._check_fault()
            n = rec.count('motor/joint_states') + rec.count('motor/voltage_command')
            now = time.monotonic()
            if n != last:
                last, since = n, now
            elif now - since > stall:
                raise self._failure(f'no tick from {self.rig} for {stall:g} s while waiting '
                                    f'for {what}')
            if now - t0 > timeout:
                raise self._failure(f'gave up waiting for {what} after {timeout:g} s ({n} '
                                    'messages of the rig seen)')
            if now - said >= NOTICE:
                said = now
                self.log(f'rig {self.rig}: waiting for {what} ({now - t0:.0f} s of '
                         f'{timeout:g} s; {n} messages of the rig so far)')
            if self.stop.wait(0.001):
                raise Interrupted('stopped')

    def _complete_cut(self, cut: Callable[[Any], Any]) -> Any:
        """
        Cut the step's window once it is complete: ``cut(ticks)``.

        Samples the transport dropped reach the recorder when their writer repairs them (see
        :class:`~dcmotor_ros.hil.recorder.Incomplete`): wait up to ``REPAIR_WAIT`` s for them,
        recording on, before calling the recording unfit.
        """
        deadline = time.monotonic() + REPAIR_WAIT
        while True:
            ticks = self.recorder.ticks_since_arm(self.lockstep)
            try:
                return cut(ticks)
            except Incomplete as exc:
                self._check_fault()
                if time.monotonic() > deadline:
                    raise self._failure(f'{exc} (still after waiting {REPAIR_WAIT:g} s for '
                                        'repairs)') from None
            if self.stop.wait(0.05):
                raise Interrupted('stopped')

    def _cut(self, ticks: Any, samples: int, mark: int, first: int) -> dict:
        """
        Find the step's first tick, check the rest before it, cut the window.

        The step's first tick is the one the first command computed with the new setpoint
        answers (position ``first`` in the command stream, known from ``controller/setpoint``):
        the newest tick sampled before that command was published.
        """
        n_cmd = len(ticks.raw['motor/voltage_command'])
        if first < 0 or first >= n_cmd:
            raise RigFault('no response to the setpoint step recorded')
        k0 = ticks.tick_of_command(first)
        self._check_rest(ticks, k0, mark)
        try:
            cut = ticks.window(k0, samples, self.period_ns, self.lockstep)
        except Incomplete:
            raise
        except RecordingError as exc:
            raise RigFault(str(exc)) from None
        latched = self._cut_latched(ticks, cut, k0)
        missed = self._first_beyond(ticks, k0, samples)
        if missed is not None and (latched is None or missed[0] <= latched['latched']['tick']):
            cut['missed'] = missed[1]  # the supervisor's breach, not shown to it in time
            return cut
        return latched or cut

    def _cut_latched(self, ticks: Any, cut: dict, k0: int) -> dict | None:
        """
        Cut a window at the tick the controller's envelope latched, if it did (else None).

        The supervisor did not fire (the rig's own envelope is tighter than the abort limits,
        or a sample the supervisor saw within them): the commands computed with the setpoint 0
        from a tick of the step on say the latch.  The cut window carries the breach as
        ``latched`` (as :meth:`_cut_aborted`'s), the measured signal beyond the envelope named.
        """
        sp = ticks.values('controller/setpoint', slice(k0, k0 + len(cut['stamps'])))
        if not sp.size or sp[0] == 0.0:
            return None
        zero = np.flatnonzero(sp == 0.0)
        if not zero.size:
            return None
        kb = int(zero[0])
        envelope = self._envelope()
        value, limit, name = float(cut['velocity'][kb]), envelope['trip_velocity'], 'velocity'
        if abs(cut['current'][kb]) > envelope['trip_current'] > 0:
            value, limit, name = float(cut['current'][kb]), envelope['trip_current'], 'current'
        unit = 'A' if name == 'current' else 'rad/s'
        out = ticks.window(k0, kb + 1, self.period_ns, self.lockstep)
        out['latched'] = {
            'reason': f'{self.controller}\'s envelope latched at tick {kb} of the step '
                      f'(measured {name} {value:.6g} {unit}, trip_{name} {limit:g} {unit}): '
                      'braked from that tick on',
            'tick': kb, 'latency': 1, 'value': value, 'limit': limit}
        return out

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

    def offered_qos(self) -> dict:
        """
        Return rig topic -> the QoS profiles its publishers offered, read from the graph.

        The recorded topics' as the recorder found them when it subscribed; ``setpoint``'s
        (this runner's publisher and any other) read now.
        """
        out = dict(self.recorder.offered)
        out['setpoint'] = offered_qos(self.node.get_publishers_info_by_topic(
            rig_topic(self.rig, 'setpoint')))
        return out

    def close(self) -> None:
        """Stop the recorder (its thread and subscriptions)."""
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
