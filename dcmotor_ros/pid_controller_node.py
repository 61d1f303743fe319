# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``pid_controller`` node: the cascade PID of the core, one command per measurement tick.

A tick is complete when both ``motor/velocity`` and ``motor/current`` have arrived since the
last command; the node then runs :func:`~dcmotor_ros.core.controller.controller_step` (the
compiled step of the batch simulator, N = 1) with the latest ``setpoint`` and publishes
``motor/voltage_command``, then the setpoint it used on ``controller/setpoint``, so the n-th
sample of one answers the same tick as the n-th of the other.  Until the first setpoint arrives
a complete tick is held unanswered, so a lockstep run equals
:func:`~dcmotor_ros.core.simulate.simulate` from t = 0.  ``~/hold_for_step`` holds the loop at
rest, 0 V, until a step's first tick.  Parameter sets are checked with the core's rules and
applied between two ticks, the controller state kept.  Services, the watchdog, the
numeric-health fault and the protection envelope (``trip_current``, ``trip_velocity``):
docs/nodes.md (pid_controller) and docs/controller.md.
"""

import math
import sys

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

import numpy as np

from dcmotor_ros.blas import limit_blas_threads
from dcmotor_ros.core.config import ControllerNodeParams, ControllerParams
from dcmotor_ros.core.controller import (CTRL_STATE_NAMES, N_CTRL_STATES, TRIP_SIGNALS,
                                         controller_step, pack, trip_signal, trip_value)
from dcmotor_ros.ros import diagnostics, realtime
from dcmotor_ros.ros.params import ParameterBinding, ScreenedParameters
from dcmotor_ros.ros.qos import (COMMAND_QOS, COMMAND_SUB_QOS, DIAGNOSTICS_QOS,
                                 MEASUREMENT_SUB_QOS, OVERRIDABLE, own)
from dcmotor_ros.ros.runtime import run

__all__ = ['PidController', 'main']

#: The state of the law, published by name (the envelope's latch as ``envelope_*`` values).
_STATE_NAMES = CTRL_STATE_NAMES[:4]
_UNITS = {'current': 'A', 'velocity': 'rad/s'}


class PidController(ScreenedParameters, Node):
    """The cascade controller; the tick and the watchdog: docs/nodes.md."""

    def __init__(self) -> None:
        super().__init__('pid_controller')
        self._params = ParameterBinding(self, [ControllerParams, ControllerNodeParams],
                                        on_change=self._on_params, read_only=('rate_hz',))
        self._scheduling = realtime.configure(
            self._params[ControllerNodeParams],
            not self.get_parameter('use_sim_time').value, self.get_logger().warning)
        self._collector = realtime.TickCollector()
        self._packed = pack(self._params[ControllerParams])
        self._state = np.zeros((1, N_CTRL_STATES))
        # Load the compiled kernel now, not in the first tick (numba's cache loads lazily).
        controller_step(self._state.copy(), self._packed, 0.0, 0.0, 0.0)
        self._setpoint = None
        self._velocity = self._current = None
        self._command = 0.0
        self._ticks = 0
        self._invalid = {'motor/velocity': 0, 'motor/current': 0, 'setpoint': 0}
        self._last_tick = self.get_clock().now()
        self._starved = False
        self._fault = ''  # why the last tick faulted ('' while healthy)
        self._faults = 0
        self._gains = self._params[ControllerParams].gains
        self._trips = 0
        self._trip = {'signal': '', 'value': float('nan'), 'limit': float('nan'), 'tick': -1}
        self._held = False  # ~/hold_for_step: 0 V and the zero state until a setpoint not 0

        self._pub_command = self.create_publisher(Float64, 'motor/voltage_command',
                                                  own(COMMAND_QOS), **OVERRIDABLE)
        self._pub_setpoint = self.create_publisher(Float64, 'controller/setpoint',
                                                   own(COMMAND_QOS), **OVERRIDABLE)
        self._pub_diag = self.create_publisher(DiagnosticArray, diagnostics.TOPIC,
                                               DIAGNOSTICS_QOS)
        self.create_subscription(Float64, 'motor/velocity', self._on_velocity,
                                 own(MEASUREMENT_SUB_QOS), **OVERRIDABLE)
        self.create_subscription(Float64, 'motor/current', self._on_current,
                                 own(MEASUREMENT_SUB_QOS), **OVERRIDABLE)
        self.create_subscription(Float64, 'setpoint', self._on_setpoint, own(COMMAND_SUB_QOS),
                                 **OVERRIDABLE)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/clear_fault', self._on_clear_fault)
        self.create_service(Trigger, '~/hold_for_step', self._on_hold_for_step)
        self._msg_command = Float64()
        self._msg_setpoint = Float64()
        self._watchdog_timer = None
        self._diag_timer = None
        self._make_timers()
        self.create_timer(realtime.IDLE_COLLECT_PERIOD, self._collector.idle,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        node = self._params[ControllerNodeParams]
        self.get_logger().info(f'gains kp, ki, kd, wd = {self._params[ControllerParams].gains}; '
                               f'watchdog {node.watchdog_timeout:g} s; '
                               f'{self._scheduling.describe()}; waiting for a setpoint')

    # -- callbacks: translate messages to floats, one core call, floats to messages --------

    def _on_velocity(self, msg: Float64) -> None:
        if self._finite(msg.data, 'motor/velocity'):
            self._velocity = msg.data
            self._tick()

    def _on_current(self, msg: Float64) -> None:
        if self._finite(msg.data, 'motor/current'):
            self._current = msg.data
            self._tick()

    def _on_setpoint(self, msg: Float64) -> None:
        if self._finite(msg.data, 'setpoint'):
            first = self._setpoint is None
            self._setpoint = msg.data
            if first:
                self.get_logger().info(f'setpoint {msg.data:g} rad/s: control running')
            self._tick()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        latched, held = self._latched(), self._held
        self._state[:] = 0.0
        self._held = False
        response.success = True
        response.message = 'integrators and derivative filter zeroed' + (
            ', envelope re-armed' if latched else '') + (', hold ended' if held else '')
        if latched:
            self._rearmed('~/reset')
        return response

    def _on_clear_fault(self, request: Trigger.Request, response: Trigger.Response):
        response.success = True
        if not self._latched():
            response.message = 'no envelope trip to clear'
            return response
        self._state[:] = 0.0
        response.message = 'envelope re-armed: state reset'
        self._rearmed('~/clear_fault')
        return response

    def _on_hold_for_step(self, request: Trigger.Request, response: Trigger.Response):
        latched = self._latched()
        self._state[:] = 0.0
        self._held = True
        response.success = True
        response.message = ('held at rest: 0 V and the state at zero until a setpoint other '
                            'than 0' + (', envelope re-armed' if latched else ''))
        if latched:
            self._rearmed('~/hold_for_step')
        return response

    def _on_params(self, changed: dict) -> None:
        if ControllerParams in changed:
            params = changed[ControllerParams]
            self._packed = pack(params)
            gains, self._gains = self._gains, params.gains
            if gains != params.gains and self._latched():
                self._state[:] = 0.0
                self._rearmed('new gains')
        if ControllerNodeParams in changed:
            self._make_timers()

    # -- the tick -------------------------------------------------------------------------

    def _tick(self) -> None:
        """Answer a complete measurement tick once a setpoint is known."""
        if self._velocity is None or self._current is None or self._setpoint is None:
            return
        tripped = False
        if self._held and self._setpoint == 0.0:
            self._command = 0.0  # the state stays zero: the law has not run
        else:
            self._held = False
            tripped = self._run_law()
        latched = self._latched()
        self._msg_command.data = self._command
        self._pub_command.publish(self._msg_command)
        # The safe state's commands are computed with the setpoint 0: that is what is said.
        self._msg_setpoint.data = 0.0 if latched else self._setpoint
        self._pub_setpoint.publish(self._msg_setpoint)
        if tripped:
            self._on_trip()
        self._velocity = self._current = None
        self._ticks += 1
        self._last_tick = self.get_clock().now()
        if self._starved:
            self._starved = False
            self.get_logger().info('measurements resumed: control running')
            self._publish_diagnostics()
        self._collector.after_tick()

    def _run_law(self) -> bool:
        """One step of the cascade law (the command, the fault); True if it latched a trip."""
        armed = not self._latched()
        u = controller_step(self._state, self._packed, self._setpoint, self._velocity,
                            self._current)
        self._command = float(u[0])
        if not (math.isfinite(self._command) and np.isfinite(self._state).all()):
            self._on_fault()
        elif self._fault:
            self._fault = ''
            self.get_logger().info('state finite again: control resumed')
            self._publish_diagnostics()
        return armed and self._latched()

    def _latched(self) -> bool:
        return bool(trip_signal(self._state)[0])

    def _on_trip(self) -> None:
        """Say a breach of the envelope, latched by this tick, at once; count it."""
        signal = TRIP_SIGNALS[trip_signal(self._state)[0]]
        params = self._params[ControllerParams]
        self._trips += 1
        self._trip = {'signal': signal, 'value': float(trip_value(self._state)[0]),
                      'limit': getattr(params, f'trip_{signal}'), 'tick': self._ticks}
        self.get_logger().error(f'{self._trip_reason()}: braking, gains out of the loop until '
                                '~/clear_fault or a new gain set')
        self._publish_diagnostics()

    def _trip_reason(self) -> str:
        t = self._trip
        unit = _UNITS[t['signal']]
        return (f'envelope trip: measured {t["signal"]} {t["value"]!r} {unit} beyond '
                f'trip_{t["signal"]} {t["limit"]!r} {unit} at tick {t["tick"]}')

    def _rearmed(self, by: str) -> None:
        self.get_logger().info(f'{by}: envelope re-armed, state reset')
        self._publish_diagnostics()

    def _on_fault(self) -> None:
        """Fault on a non-finite state or command: 0 V, state reset, counted, ERROR."""
        values = zip(CTRL_STATE_NAMES + ('voltage_command',),
                     [*map(float, self._state[0]), self._command])
        bad = [f'{name} = {value!r}' for name, value in values if not math.isfinite(value)]
        reason = (f'non-finite {", ".join(bad)} after velocity {self._velocity!r} rad/s, '
                  f'current {self._current!r} A, setpoint {self._setpoint!r} rad/s')
        self._state[:] = 0.0
        self._command = 0.0
        self._faults += 1
        if not self._fault:
            self.get_logger().error(f'{reason}: 0 V commanded, state reset')
        self._fault = reason
        self._publish_diagnostics()

    def _finite(self, value: float, topic: str) -> bool:
        if math.isfinite(value):
            return True
        self._invalid[topic] += 1
        return False

    # -- watchdog and diagnostics ---------------------------------------------------------

    def _make_timers(self) -> None:
        node = self._params[ControllerNodeParams]
        for timer in (self._watchdog_timer, self._diag_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._watchdog_timer = None
        if node.watchdog_timeout > 0:
            self._watchdog_timer = self.create_timer(max(node.watchdog_timeout / 4, 1e-3),
                                                     self._check_watchdog)
        self._diag_timer = self.create_timer(node.diagnostics_period, self._publish_diagnostics)

    def _check_watchdog(self) -> None:
        timeout = self._params[ControllerNodeParams].watchdog_timeout
        held = self._velocity is not None and self._current is not None
        if self._starved or held or timeout <= 0 or self._ticks == 0:
            return
        age = (self.get_clock().now() - self._last_tick).nanoseconds / 1e9
        if age > timeout:
            self._starved = True
            self._command = 0.0
            self._msg_command.data = 0.0
            self._pub_command.publish(self._msg_command)
            self._msg_setpoint.data = self._setpoint
            self._pub_setpoint.publish(self._msg_setpoint)
            self.get_logger().warning(f'no measurements for {timeout:g} s: 0 V commanded, '
                                      'integrators held')
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        params = self._params[ControllerParams]
        namesakes, twin = diagnostics.namesakes(self)
        if self._fault:
            level, message = diagnostics.ERROR, f'{self._fault}: 0 V commanded, state reset'
        elif self._latched():
            level, message = diagnostics.ERROR, (f'{self._trip_reason()}: braking until '
                                                 '~/clear_fault')
        elif twin:
            level, message = diagnostics.WARN, twin
        elif self._starved:
            level, message = diagnostics.WARN, 'no measurements: 0 V commanded'
        elif self._setpoint is None:
            level, message = diagnostics.WARN, 'waiting for a setpoint'
        elif self._held:
            level, message = diagnostics.OK, 'held at rest for a step: 0 V'
        else:
            level, message = diagnostics.OK, 'running'
        values = {name: getattr(params, name) for name in ('kp', 'ki', 'kd', 'wd')}
        values.update({'setpoint': float('nan') if self._setpoint is None else self._setpoint,
                       'voltage_command': self._command, 'ticks': self._ticks,
                       'starved': self._starved, 'faults': self._faults,
                       'fault': self._fault, 'held_for_step': self._held,
                       'envelope_latched': self._latched(),
                       'envelope_trips': self._trips, 'same_name_nodes': namesakes,
                       **self._scheduling.values()})
        values.update({f'envelope_{k}': v for k, v in self._trip.items()})
        values.update(zip(_STATE_NAMES, map(float, self._state[0])))
        values.update({f'invalid_{k.replace("motor/", "")}': v for k, v in self._invalid.items()})
        self._pub_diag.publish(diagnostics.status_array(
            diagnostics.status_name(self.get_name(), 'loop'), level, message, values,
            self.get_clock().now().to_msg(),
            diagnostics.hardware_id(self._params[ControllerNodeParams].hardware_id,
                                    self.get_namespace()),
            self.get_fully_qualified_name()))


def main(args=None) -> int:
    """Run the ``pid_controller`` node until SIGINT/SIGTERM; exit code 2 on a bad parameter."""
    limit_blas_threads()  # no BLAS worker threads to hand work to, on its cores
    return run(PidController, 'pid_controller', args)


if __name__ == '__main__':
    sys.exit(main())
