# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
One HIL evaluation on one rig: gains in through the parameter services, a recorded step out.

:meth:`RigRunner.evaluate` coordinates: the rig's checks (:mod:`.presence`); the gains, the
envelope armed with the step's abort limits and the run's current limit in ONE
``set_parameters_atomically`` call; the rest (:mod:`.rest`); the setpoint step and its recorded
window (:mod:`.window`), the safety supervisor watching every sample (:mod:`.safety`); the
simulator's trips (:mod:`.simstatus`); the score, with the same
:class:`~dcmotor_ros.core.objective.Objective` as the model.  Outcomes: *valid*, *rejected*
(gains refused, or a non-finite command), *aborted* (a sample beyond an abort limit),
*tripped* (a trip latched on a tick of the step).  An unfit recording, a rig that stops or a
process of the rig that died raise RigFault for the pool to retry; every call and wait is
bounded (:mod:`.link`).  The rig is not assumed to be the model: the simulator's parameters
are read in ``hybrid`` mode only.  The protocol in full: docs/ga_tuner.md.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Sequence

import numpy as np
from rclpy.node import Node
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.errors import ConfigError, DcMotorError
from dcmotor_ros.core.metrics import metrics_of
from dcmotor_ros.core.objective import aborted_penalty, Objective, PENALTY
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.client import CallFailed, NoAnswer, NodeClient

from . import presence
from .errors import Diverged, Interrupted, NotAController, RigFault, RigMissing
from .link import RigLink, STALL
from .records import Evaluation, Recording, check_recording
from .recorder import offered_qos, RecordingError
from .rest import Rest
from .safety import (Breach, Safety, Supervisor, abort_limits, run_current_limit,
                     run_limit_parameters)
from .settings import rig_topic
from .simstatus import SimulatorStatus
from .window import StepWindow

__all__ = ['RigRunner', 'Interrupted', 'RigFault', 'RigMissing', 'NotAController']

_TYPES = get_typestore(Stores.ROS2_JAZZY)

#: The controller's protection envelope, armed with each step's abort limits.
ENVELOPE = ('trip_current', 'trip_velocity')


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
        self.link = RigLink(node, recorder_node, rig, simulator, controller,
                            wait_timeout=wait_timeout, stop=stop or threading.Event(), log=log,
                            read_plant=read_plant)
        self.link.horizon = scenario.horizon
        self.scenario = scenario
        self.objective = objective
        self.safety = safety or Safety()
        self.read_plant = read_plant
        self.rest = rest
        self.status_reader = SimulatorStatus(recorder_node, self.link.simulator)
        self._at_rest = Rest(self.link, self.safety)
        #: Trips of the rig outside any run's step, not yet taken (:meth:`take_outside_trips`).
        self.outside_trips = 0
        self._step_from: int | None = None  # raw stamp of the last tick before the step
        self._step_span = (0, 0)  # raw stamps of the first and last tick of the last step
        self.supervisor = Supervisor(self._on_breach)
        self.recorder.supervisor = self.supervisor
        self._abort_future: Any = None
        self.has_reset = True
        self._rest_said: bool | None = None  # the rest logged last
        self._restored = False  # the safe gains given back since the last evaluation
        self._no_pause_said = False  # a simulator without ~/pause said once in the log
        self._pausable: bool | None = None  # lockstep with ~/pause (found on the first step)
        self._held_step = False  # this step's rest held the simulated time for the reset
        self.safe_gains: tuple | None = None
        #: The controller's current_limit when the runner first saw it, A (the rig's own).
        self.rig_current_limit: float | None = None
        self.rig_slew_rate: float | None = None  # its current_slew_rate then, A/s
        #: The controller's trip_current and trip_velocity when first seen (its own envelope).
        self.rig_envelope: dict[str, float] | None = None
        self._limits = (math.inf, math.inf)  # the abort limits of the step in hand (A, rad/s)
        self.plant = cfg.PlantParams()
        self.controller_params = cfg.ControllerParams()
        self.last_stamp = 0
        self._offset = 0
        self._bag_last = -1

    # -- the rig (its line: names, clients, recorder, bounded waits) ---------------------------

    node = property(lambda self: self.link.node)
    rig = property(lambda self: self.link.rig)
    simulator = property(lambda self: self.link.simulator)
    controller = property(lambda self: self.link.controller)
    params = property(lambda self: self.link.params, doc='The controller\'s client.')
    sim = property(lambda self: self.link.sim, doc='The simulator\'s client.')
    recorder = property(lambda self: self.link.recorder)
    setpoint_pub = property(lambda self: self.link.setpoint_pub)
    stop = property(lambda self: self.link.stop)
    log = property(lambda self: self.link.log)
    wait_timeout = property(lambda self: self.link.wait_timeout)
    period_ns = property(lambda self: self.link.period_ns, doc='The loop\'s period, ns.')
    lockstep = property(lambda self: self.link.lockstep, doc='The simulator runs in lockstep.')

    @property
    def healthy(self) -> bool:
        """Return whether the rig was ready and nothing failed since."""
        return self.link.healthy

    @healthy.setter
    def healthy(self, value: bool) -> None:
        self.link.healthy = value

    def fault(self, reason: str) -> None:
        """
        Drop the attempt in flight: a process of the rig died (``reason`` names it).

        Thread-safe.  From now until the rig is waited for again (:meth:`wait_ready`), every
        call and wait of the runner that fails, times out or is still pending fails at once
        with :class:`~dcmotor_ros.hil.errors.RigFault` and ``reason``: the death is the cause
        given, whichever timeout would have fired first.
        """
        self.link.fault(reason)

    def _get(self, client: NodeClient, names: Sequence[str]) -> dict:
        return self.link.get(client, names)

    # -- presence ------------------------------------------------------------------------------

    def missing(self) -> list[str]:
        """Name what of the rig is not visible yet (nodes, services, topics)."""
        return presence.missing(self.link, self.status_reader, self.read_plant)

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
        presence.wait_ready(self.link, self.missing, lambda fresh: self._check_rig(stop, fresh),
                            stop)

    def _check_rig(self, stop: threading.Event, fresh: float | None = None) -> None:
        """
        Verify the controller, read the rig's parameters, make sure the loop ticks.

        ``fresh``: a monotonic time after which a tick must have come (after a death);
        default: a tick within the last 2 s.
        """
        link = self.link
        if fresh is None:  # after a death, the dead process may stay in the graph for a lease
            presence.ensure_alone(link)
        presence.verify(link, link.stop)
        plant, ctrl = self.read_config()
        try:
            if self.read_plant:
                self.plant = cfg.from_mapping(cfg.PlantParams, plant, self.simulator)
            self.controller_params = cfg.from_mapping(cfg.ControllerParams, ctrl,
                                                      self.controller)
        except ConfigError as exc:
            raise NotAController(f'rig {self.rig}: unreadable parameters: {exc}') from None
        link.period_ns = int(round(1e9 / self.controller_params.rate_hz))
        link.lockstep = self.status().get('values', {}).get('mode') == 'lockstep'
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
        if has_reset and not self.params.service_ready('hold_for_step',
                                                       wait=presence.SIM_GRACE):
            raise NotAController(f'{self.controller} offers no ~/hold_for_step: not a '
                                 'pid_controller that can be held at rest for a step')
        self.has_reset = has_reset
        self._pausable = None  # asked again on the next step (the rig may have restarted)
        if (self.controller_params.current_kp, self.controller_params.current_ki) == (0.0, 0.0):
            raise RigFault(f'{self.controller} with its current loop off (current_kp = '
                           'current_ki = 0; restart it or set them)')
        presence.ensure_ticking(link, stop, fresh)

    def verify(self) -> None:
        """Check that the simulator is a motor_sim and the controller a pid_controller."""
        presence.verify(self.link, self.stop)

    def read_config(self) -> tuple[dict, dict]:
        """
        Return the rig's plant and controller parameters as declared by its nodes.

        The plant's only with ``read_plant`` (else ``{}``: a real rig has no physical
        parameters to read).
        """
        return presence.read_config(self.link, self.read_plant)

    # -- the simulator's status, trips -----------------------------------------------------

    def status(self) -> dict:
        """Return the simulator's latest status: ``level``, ``message``, ``values`` (or {})."""
        return self.status_reader.latest()

    def _settle_trips(self, first_ns: float = math.inf, last_ns: float = math.inf) -> str:
        """
        Account for the trips reported so far: in the step ``(first_ns, last_ns]`` or outside.

        A trip latched on a tick after the step's first tick, up to its last, is the step's: its
        message is returned ('' when none).  Every other trip (between runs, between a run's
        gains and its step, after its step) is counted in :attr:`outside_trips` and logged,
        blamed on no run.  Without a step (the default) every trip reported is outside.
        """
        why = ''
        for stamp, n, message in self.status_reader.take_trips():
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
        link = self.link
        if not self.sim.service_ready('clear_fault', wait=2.0):
            self.healthy = False
            raise RigFault(f'{self.simulator} tripped ({why}) and offers no ~/clear_fault')
        res = link.call(self.params.set_parameters_atomically, self._safe_parameters(),
                        what='set_parameters_atomically (safe gains)', interruptible=False)
        if not res.successful:
            self.healthy = False
            raise RigFault(f'{self.controller}: safe gains refused: {res.reason}')
        link.publish_setpoint(0.0)
        if self.params.reset_ready():
            link.trigger(self.params, 'reset')
        link.trigger(self.sim, 'clear_fault')
        self.status_reader.cleared()
        self.log(f'rig {self.rig}: {self.simulator} tripped ({why}); fault cleared at rest '
                 '(safe gains, setpoint 0, controller reset)')

    # -- gains and limits ----------------------------------------------------------------------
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
        res = self.link.call(self.params.set_parameters_atomically, values)
        if res.successful and not step:
            self.link.trigger(self.params, 'reset')  # a hold for a step ends: the gains regulate
        return bool(res.successful), res.reason

    def restore(self, timeout: float = 2.0) -> str:
        """
        Give the controller back the safe gains, its own current limit and envelope (at the end).

        First the loop is braked to rest with the setpoint 0 and the gains in force (within the
        current limit; skipped when the run was stopped or the rig does not answer): the
        controller's reset must not meet a turning motor, which its zeroed integrators would
        jolt.  Then the one atomic call, and ``~/reset``: a controller held for a step regulates
        its setpoint again.  Last, a simulator status published after all this is read, so the
        trips counted next (:meth:`take_outside_trips`) are every trip until now.  Once per
        run: a second call before the next evaluation does nothing.

        Best effort, bounded by the rest's timeout and ``timeout`` s per call; the gains go in
        even when the run was stopped.  Returns '' or the problem.
        """
        if self.safe_gains is None or self._restored:
            return ''
        self.brake_to_rest()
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
        self._restored = True
        self.status_reader.trips(timeout=timeout)
        return ''

    def pause(self, on: bool) -> bool:
        """
        Hold (``on``) or release the simulated time of a lockstep rig (its ``~/pause``).

        Return whether the simulator took it.  Best effort: a real-time rig, a simulator
        without ``~/pause`` (said once in the log) or one that does not answer keeps running.
        """
        if not self.lockstep or self.link.dead:
            return False
        if not self.sim.service_ready('pause'):
            if not self._no_pause_said:
                self._no_pause_said = True
                self.log(f'rig {self.rig}: {self.simulator} has no ~/pause; it keeps running '
                         'while the tuner works on the model')
            return False
        try:
            return bool(self.sim.switch('pause', on, interruptible=False).success)
        except DcMotorError as exc:
            self.log(f'rig {self.rig}: ~/pause {str(on).lower()}: {exc}')
            return False

    def brake_to_rest(self) -> None:
        """
        Brake the loop to rest with the setpoint 0 and the gains in force (at a run's end).

        Best effort: skipped, with a line in the log, when the run was stopped, the rig does not
        answer or the loop is not at rest within ``rest_timeout``.
        """
        rec = self.recorder
        rec.arm()
        try:
            self._at_rest.brake()
        except DcMotorError as exc:  # stopped, a dead rig, or not at rest in rest_timeout
            self.log(f'rig {self.rig}: not braked to rest before the gains to keep ({exc})')
        finally:
            rec.disarm()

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
        self.link.check_fault()  # a death since the rig was last waited for: this attempt is lost
        self._restored = False
        t_wall = time.monotonic()
        gains = tuple(float(v) for v in gains)
        scenario = scenario or self.scenario
        self.link.horizon = scenario.horizon
        self._step_from = None
        if self.status().get('level') == diagnostics.ERROR:  # a trip seen after the last one
            self._clear_fault(self.status().get('message') or 'level ERROR')
        self._settle_trips()  # every trip so far is outside this run's step
        self._arm(scenario.setpoint)
        if not self.has_reset:
            self._at_rest.by_control(self._safe_parameters())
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
        link = self.link
        samples = scenario.samples(self.period_ns * 1e-9)
        r = float(scenario.setpoint)
        rec = self.recorder
        breach = None
        rec.arm()
        held = self._held_step = False
        try:
            if self.has_reset:
                # Braked, held for the step at 0 V, the simulator reset (in lockstep with the
                # time held, so the reset's tick is the step's first: the same noise each time).
                held = self._held_step = self._at_rest.exact(hold_time=self._can_hold())
            else:
                link.publish_setpoint(0.0)
            mark = rec.count('motor/voltage_command')
            window = StepWindow(link, samples, mark, r, self._limits, self._envelope(),
                                self._check_rest)
            if not held:
                link.wait_commands(mark + 2)
            self._step_from = rec.last_stamp()
            sup = self.supervisor
            sup.arm(*self._limits)
            link.publish_setpoint(r)  # acknowledged: at the controller before the held tick
            if held:
                held = False
                self._at_rest.release()
            fired = sup.fired
            first, ticks_then = window.wait_first_applied(fired)
            if fired.is_set():
                pass
            elif self.lockstep:
                link.until(lambda: fired.is_set() or
                           rec.count('motor/voltage_command') >= first + samples + 1,
                           f'{self.controller} answering the ticks')
            else:  # the controller may skip ticks in real time: count the ticks
                link.until(lambda: fired.is_set() or
                           rec.count('motor/joint_states') >= ticks_then + samples + 2,
                           f'{self.simulator} ticking through the horizon')
            sup.disarm()
            found = sup.breach if fired.is_set() else None
            if found is not None:
                self._finish_abort()
            else:
                cut = window.complete(lambda ticks: window.cut(ticks, first))
                found = cut.pop('missed', None)
                breach = cut.pop('latched', None)
                if found is not None:
                    # A sample beyond the abort limits the supervisor had not been shown when
                    # the horizon's commands were counted (the recorder takes one topic after
                    # another): its verdict and its safe state, now.
                    self._on_breach(found)
                    self._finish_abort()
            link.check_finite(rec.commands(mark), 'after the setpoint step')
            if found is not None:
                cut, breach = window.complete(
                    lambda ticks: window.cut_aborted(ticks, first, found))
            else:
                # The step is recorded: the gains under test brake the motor within the current
                # limit from now on, rather than hold the step's speed until the next rest (or,
                # after the last run, until the rig gets its safe gains back).
                self.setpoint_pub.publish(Float64(data=0.0))
        except RecordingError as exc:
            raise RigFault(str(exc)) from None
        finally:
            if held:  # an error between the hold and the step: the time runs on
                self._at_rest.abandon()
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

    def _check_rest(self, ticks: Any, k0: int, mark: int) -> None:
        self._at_rest.check(ticks, k0, mark, exact=self.has_reset, held=self._held_step)

    def _can_hold(self) -> bool:
        """Return whether the step's rest can hold the simulated time (lockstep, ~/pause)."""
        if self._pausable is None:
            self._pausable = self.lockstep and self.sim.service_ready('pause', wait=2.0)
        return self._pausable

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
        link = self.link
        # Not interruptible: a stopped tuner must not leave the gains under test on.
        res = link.call(self.params.result, self._abort_future,
                        'set_parameters_atomically (safe gains)', interruptible=False).result
        if not res.successful:
            self.healthy = False
            raise RigFault(f'{self.controller}: safe gains refused: {res.reason}')
        if not link.acked(STALL):
            raise link.failure(f'{rig_topic(self.rig, "setpoint")}: setpoint 0 not '
                               'acknowledged')
        # Let the commands computed with setpoint 0 come in (the measured latency).
        link.wait_commands(self.recorder.count('motor/voltage_command') + 2)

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
        """Stop the recorder (its thread and subscriptions) and the status reader."""
        self.recorder.stop()
        self.status_reader.close()


def _first(a: Any) -> float:
    return float(a[0]) if len(a) else math.nan
