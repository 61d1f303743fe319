# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``motor_sim`` node: the seed paper's drive at the PWM rate, in real time or in lockstep.

Every tick k it publishes the sensors' view of state x_k (``motor/velocity``, ``motor/current``)
and the true one (``motor/joint_states``), then advances the plant one period with the
voltage command held (:func:`~dcmotor_ros.core.plant.plant_step`, the batch simulator's step):

- ``realtime``: a steady-clock timer at ``rate_hz``; each tick reads the commands received
  since the previous one itself (:mod:`dcmotor_ros.ros.polled`) and holds the latest, the
  answer to tick k - 1 (one period of computation delay);
- ``lockstep``: tick k's samples and ``/clock`` are published and the plant advances only when
  the command for tick k has arrived, so the loop equals
  :func:`~dcmotor_ros.core.simulate.simulate` sample for sample.

Every effect of a rig (docs/rigs.md) is in the core's step and state.  Topics, services, the
watchdog, diagnostics and numeric health: docs/nodes.md (motor_sim) and docs/faults.md.
"""

import math
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

import numpy as np

from dcmotor_ros.blas import limit_blas_threads
from dcmotor_ros.core.config import field_specs, PlantParams, replace, SimNodeParams
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.core.plant import DiscretePlant, plant_output, plant_step, SensorNoise
from dcmotor_ros.ros import diagnostics, realtime
from dcmotor_ros.ros.params import ParameterBinding, ScreenedParameters
from dcmotor_ros.ros.polled import PolledSubscriptions
from dcmotor_ros.ros.lockstep import TickGate
from dcmotor_ros.ros.qos import (CLOCK_QOS, DIAGNOSTICS_QOS, MEASUREMENT_QOS, OVERRIDABLE, own,
                                 SIM_COMMAND_SUB_QOS, SIM_REALTIME_COMMAND_SUB_QOS)
from dcmotor_ros.ros.runtime import run

__all__ = ['MotorSim', 'main', 'DIAGNOSTICS_PERIOD', 'TEMPERATURE_EVERY', 'MAX_LOAD_TORQUE']

#: Period of the simulator's /diagnostics status, s (and at once on a watchdog change).
DIAGNOSTICS_PERIOD = 1.0
#: ``motor/temperature`` is published on every tick k with k % TEMPERATURE_EVERY == 0 (10 Hz at
#: 1 kHz: the winding's thermal time constants are seconds to minutes).
TEMPERATURE_EVERY = 100
#: Largest load torque accepted, N m (about 15 times the stall torque of the paper's drive at
#: the current sensor's full scale, K * 523 A = 643 N m); beyond it a command is counted invalid.
MAX_LOAD_TORQUE = 1e4
_POS, _VEL = 3, 2


class MotorSim(PolledSubscriptions, ScreenedParameters, Node):
    """The drive simulator; the tick and its timing: docs/nodes.md."""

    def __init__(self) -> None:
        super().__init__('motor_sim')
        self._params = ParameterBinding(self, [PlantParams, SimNodeParams],
                                        on_change=self._on_params,
                                        read_only=('rate_hz', 'mode', 'reset_service'))
        plant, sim = self._params[PlantParams], self._params[SimNodeParams]
        self._lockstep = sim.mode == 'lockstep'
        self._scheduling = realtime.configure(sim, not self._lockstep, self.get_logger().warning)
        self._collector = realtime.TickCollector()
        self._plant = DiscretePlant.from_params(plant)
        self.add_on_set_parameters_callback(self._check_plant)
        self._fault = ''  # why the state last turned non-finite, until a healthy status
        self._faults = 0
        self._period_ns = round(1e9 / plant.rate_hz)
        self._noise = SensorNoise(plant)
        self._x = self._plant.rest()
        self._u = np.zeros(1)
        self._load = np.zeros(1)
        self._variant = np.zeros(1, dtype=np.int64)
        # Load the compiled kernels now, not in the first tick (numba's cache loads lazily).
        plant_output(self._x, self._plant, np.zeros(2))
        plant_step(self._plant, self._x.copy(), self._u, self._load, self._variant)
        self._tripped = False
        self._full_scale_ticks = 0
        self._at_full_scale = False
        self._k = 0
        self._stamp0 = 0 if self._lockstep else self.get_clock().now().nanoseconds
        self._invalid = {'motor/voltage_command': 0, 'motor/load_torque': 0}
        self._stale = False  # lockstep: the next command answers a tick from before a reset
        self._stale_dropped = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._drive_enabled = True
        self._waiting_since = None
        self._wait_reported = False
        self._pause_until: float | None = None  # lockstep: steady time a ~/pause holds until
        self._held = False  # lockstep: tick k advanced to, not published (paused)
        self._overruns = 0
        self._dropped_ticks = 0  # ticks of the stalls beyond max_catch_up, not simulated
        self._commands = 0  # commands read since the previous tick
        self._commands_total = self._excess = self._excess_reported = 0
        self._commands_max = 0  # most commands in one tick since the last status
        self._ticks_without_command = 0
        self._watchdog_trips = 0

        # Lockstep: the pending tick waits for a controller that can receive it (ros/lockstep).
        self._gate = TickGate(self, self._publish_tick) if self._lockstep else None
        events = {'event_callbacks': self._gate.publisher_events} if self._gate else {}
        self._pub_velocity = self.create_publisher(Float64, 'motor/velocity', own(MEASUREMENT_QOS),
                                                   **events, **OVERRIDABLE)
        self._pub_current = self.create_publisher(Float64, 'motor/current', own(MEASUREMENT_QOS),
                                                  **events, **OVERRIDABLE)
        self._pub_joint = self.create_publisher(JointState, 'motor/joint_states',
                                                own(MEASUREMENT_QOS), **OVERRIDABLE)
        self._pub_temperature = self.create_publisher(
            Temperature, 'motor/temperature', own(MEASUREMENT_QOS, every=TEMPERATURE_EVERY),
            **OVERRIDABLE)
        self._pub_clock = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS) \
            if self._lockstep else None
        self._pub_diag = self.create_publisher(DiagnosticArray, diagnostics.TOPIC,
                                               DIAGNOSTICS_QOS)
        # Commands (docs/nodes.md, QoS): in lockstep each one advances the plant, so
        # they are callbacks of a reliable reader; in real time the tick reads the latest ones.
        if self._lockstep:
            commands = self.create_subscription(
                Float64, 'motor/voltage_command', self._on_command, own(SIM_COMMAND_SUB_QOS),
                event_callbacks=self._gate.command_events, **OVERRIDABLE)
        else:
            self._commands_reader = self.create_polled_subscription(
                Float64, 'motor/voltage_command', own(SIM_REALTIME_COMMAND_SUB_QOS),
                **OVERRIDABLE)
        # The load does not drive the clock: each advance reads it (reliable: one step of load
        # is one message), so that no flood of it queues work ahead of the tick either.
        self._loads_reader = self.create_polled_subscription(
            Float64, 'motor/load_torque', own(SIM_COMMAND_SUB_QOS), **OVERRIDABLE)
        if sim.reset_service:
            self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/clear_fault', self._on_clear_fault)
        self.create_service(SetBool, '~/pause', self._on_pause)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=self._steady)
        self._msg_velocity, self._msg_current = Float64(), Float64()
        self._msg_joint = JointState(name=['motor'], position=[0.0], velocity=[0.0],
                                     effort=[0.0])
        self._msg_clock = ClockMsg()
        self._msg_temperature = Temperature(variance=0.0)
        self._msg_temperature.header.frame_id = 'motor'

        if self._lockstep:
            self.create_timer(max(sim.watchdog_timeout, 0.05), self._check_wait,
                              clock=self._steady)
            self._gate.watch((self._pub_velocity, self._pub_current), commands)
        else:
            self.create_timer(1.0 / plant.rate_hz, self._on_tick, clock=self._steady)
        self.create_timer(realtime.IDLE_COLLECT_PERIOD, self._collector.idle, clock=self._steady)
        self.get_logger().info(
            f'{sim.mode} at {plant.rate_hz:g} Hz; watchdog {sim.watchdog_timeout:g} s; '
            f'{self._scheduling.describe()}')
        self._rate = plant.rate_hz
        self._t0 = self._last_command = time.monotonic()
        self._k0 = self._k

    # -- callbacks: translate messages to floats, one core call, floats to messages --------

    def _on_tick(self) -> None:
        """Real-time tick(s): read the commands, publish x_k, advance with the latest command."""
        for msg in self._commands_reader.take():
            self._on_command(msg)
        timeout = self._params[SimNodeParams].watchdog_timeout
        now = time.monotonic()
        if timeout > 0 and now - self._last_command > timeout:
            if self._drive_enabled:
                self._set_drive(False, f'no voltage command for {timeout:g} s: drive '
                                       'disabled (0 V applied)')
            self._u[0] = 0.0
        # Simulated time follows the steady clock: a timer call that came late (the process was
        # not scheduled) runs the ticks it owes, up to max_catch_up, the command held over them.
        # After a longer stall the plant waits instead (the debt is dropped, an overrun counted):
        # ticks the controller never saw would run it blind (8 held ticks took the paper's drive
        # from 93 A to its 390 A bridge trip).
        owed = int((now - self._t0) * self._rate) - (self._k - self._k0)
        if owed > self._params[SimNodeParams].max_catch_up:
            self._overruns += 1
            self._dropped_ticks += owed - 1
            self._t0, self._k0, owed = now, self._k, 1
        for _ in range(max(owed, 1)):
            self._publish_tick()
            self._advance()
        self._collector.after_tick()

    def _on_command(self, msg: Float64) -> None:
        if not math.isfinite(msg.data):
            self._invalid['motor/voltage_command'] += 1
            return
        self._u[0] = msg.data
        self._last_command = time.monotonic()
        self._commands += 1
        if self._stale:  # computed from the motion before the reset: not applied
            self._stale, self._u[0] = False, 0.0
            self._stale_dropped += 1
        if not self._drive_enabled:
            self._set_drive(True, 'voltage commands resumed: drive enabled')
        if self._lockstep:
            self._waiting_since = None
            if self._wait_reported:
                self._wait_reported = False
                self.get_logger().info('lockstep: voltage command received, running')
            self._advance()
            if self._paused():
                self._held = True
            else:
                self._publish_tick()
            self._collector.after_tick()

    def _on_load(self, msg: Float64) -> None:
        if not (math.isfinite(msg.data) and abs(msg.data) <= MAX_LOAD_TORQUE):
            self._invalid['motor/load_torque'] += 1
            return
        self._load[0] = msg.data

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self._plant.reset(self._x)
        self._u[0] = 0.0  # the command held was computed from the motion before the reset
        # In lockstep the last tick published before the reset is still awaiting its answer:
        # that command belongs to the old motion, so the reset motor advances with 0 V instead.
        # A paused loop has no tick awaiting an answer: the held one goes out after the reset.
        self._stale = self._lockstep and not self._held
        # The seeded noise starts again with the motion: a step from a reset meets the noise
        # simulate() gives the same rig (sample for sample when the reset's tick is the step's).
        self._noise = SensorNoise(self._plant.params[0])
        response.success = True
        response.message = f'state at rest from tick {self._k if self._held else self._k + 1}'
        self._check_trip()
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        """Lockstep: hold the simulated time after the tick being answered (true) or run on."""
        if not self._lockstep:
            response.success = False
            response.message = 'real time: the simulated time follows the clock, no pause'
            return response
        if request.data:
            lease = self._params[SimNodeParams].pause_lease
            if self._pause_until is None:
                self.get_logger().info(f'lockstep: ~/pause after tick {self._k}')
            self._pause_until = time.monotonic() + lease if lease > 0 else math.inf
            response.message = (f'paused at tick {self._k}' if self._held else
                                f'pausing after the command of tick {self._k}') + \
                (f' for at most {lease:g} s unless renewed' if lease > 0 else '')
        else:
            if self._pause_until is not None:
                self.get_logger().info(f'lockstep: running from tick {self._k}')
            self._pause_until = None
            response.message = f'running from tick {self._k}'
            self._release()
        response.success = True
        return response

    def _paused(self) -> bool:
        """Whether a pause holds the simulated time now; a lease that ran out ends it."""
        if self._pause_until is None:
            return False
        if time.monotonic() < self._pause_until:
            return True
        self._pause_until = None
        self.get_logger().warning(f'lockstep: the pause lease of '
                                  f'{self._params[SimNodeParams].pause_lease:g} s ran out '
                                  f'without a renewal: running from tick {self._k}')
        return False

    def _release(self) -> None:
        """Publish the held tick, if any (the loop runs on from it)."""
        if self._held:
            self._publish_tick()

    def _on_clear_fault(self, request: Trigger.Request, response: Trigger.Response):
        was = bool(self._plant.tripped(self._x)[0])
        self._plant.clear_fault(self._x)
        self._check_trip()
        response.success = True
        response.message = 'bridge re-enabled' if was else 'no fault to clear'
        return response

    def _check_plant(self, params: list) -> SetParametersResult:
        """Refuse a plant change whose discretized matrices are not a physical drive."""
        names = field_specs(PlantParams)
        changes = {p.name: p.value for p in params if p.name in names}
        try:
            if changes:
                DiscretePlant.from_params(replace(self._params[PlantParams], **changes))
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=f'rejected: {exc}')
        return SetParametersResult(successful=True)

    def _on_params(self, changed: dict) -> None:
        if PlantParams in changed:
            old, new = self._plant.params[0], changed[PlantParams]
            self._plant = DiscretePlant.from_params(new)
            self._x = self._plant.resize(self._x)
            noise = ('velocity_noise_std', 'current_noise_std', 'noise_seed')
            if any(getattr(old, n) != getattr(new, n) for n in noise):
                self._noise = SensorNoise(new)

    # -- the tick -------------------------------------------------------------------------

    def _publish_tick(self) -> None:
        """Publish the samples of tick k: the controller's inputs first, then the rest."""
        w_m, i_m = plant_output(self._x, self._plant, self._noise.next())[0]
        low, high = self._plant.current_range()
        full = bool(i_m <= low or i_m >= high)
        self._full_scale_ticks += full
        if full != self._at_full_scale:
            self._at_full_scale = full
            if full:
                self.get_logger().warning(f'measured current {i_m:g} A at the sensor full scale')
                self._publish_diagnostics()
        self._msg_velocity.data = float(w_m)
        self._msg_current.data = float(i_m)
        self._pub_current.publish(self._msg_current)
        self._pub_velocity.publish(self._msg_velocity)
        if self._lockstep:
            self._waiting_since = time.monotonic()
            self._held = False
        sec, nanosec = divmod(self._stamp0 + self._k * self._period_ns, 10**9)
        x = self._x[0]
        joint = self._msg_joint
        joint.header.stamp.sec, joint.header.stamp.nanosec = sec, nanosec
        joint.position[0] = float(x[_POS])
        joint.velocity[0] = float(x[_VEL])
        joint.effort[0] = float(self._plant.torque(x))
        self._pub_joint.publish(joint)
        if self._k % TEMPERATURE_EVERY == 0:
            temp = self._msg_temperature
            temp.header.stamp.sec, temp.header.stamp.nanosec = sec, nanosec
            temp.temperature = float(self._plant.temperature(self._x)[0])
            self._pub_temperature.publish(temp)
        if self._pub_clock is not None:
            self._msg_clock.clock.sec, self._msg_clock.clock.nanosec = sec, nanosec
            self._pub_clock.publish(self._msg_clock)

    def _advance(self) -> None:
        """Advance the plant over one period with the command and load held: x_k -> x_k+1."""
        for msg in self._loads_reader.take():
            self._on_load(msg)
        plant_step(self._plant, self._x, self._u, self._load, self._variant)
        self._k += 1
        if self._plant.params[0].overcurrent_trip > 0.0 and \
                bool(self._plant.tripped(self._x)[0]) != self._tripped:
            self._check_trip()
        self._count_commands()
        if not np.isfinite(self._x).all():
            self._on_fault()

    def _on_fault(self) -> None:
        """Fault on a non-finite state: 0 V, the state at rest, counted, ERROR."""
        reason = (f'non-finite state {self._x[0].tolist()} at tick {self._k} (command '
                  f'{float(self._u[0])!r} V, load {float(self._load[0])!r} N m)')
        self._plant.reset(self._x)
        self._u[0] = 0.0
        self._faults += 1
        if not self._fault:
            self.get_logger().error(f'{reason}: 0 V, state reset')
        self._fault = reason
        self._publish_diagnostics(healthy=False)

    def _count_commands(self) -> None:
        """Close the command count of the tick just advanced over."""
        n, self._commands = self._commands, 0
        self._commands_total += n
        self._commands_max = max(self._commands_max, n)
        self._excess += max(n - 1, 0)
        self._ticks_without_command += n == 0

    def _check_trip(self) -> None:
        """Say a change of the trip latch (core state) in the log and on /diagnostics."""
        tripped = bool(self._plant.tripped(self._x)[0])
        if tripped == self._tripped:
            return
        self._tripped = tripped
        if tripped:
            self.get_logger().error(f'{self._trip_reason()}: bridge off (0 V) until '
                                    '~/clear_fault or ~/reset')
        else:
            self.get_logger().info('bridge re-enabled')
        self._publish_diagnostics()

    def _trip_reason(self) -> str:
        p = self._plant.params[0]
        return (f'overcurrent trip: |i_a| > {p.overcurrent_trip:g} A for '
                f'{p.overcurrent_trip_time:g} s (trip {int(self._plant.trips(self._x)[0])})')

    # -- watchdog and diagnostics ---------------------------------------------------------

    def _set_drive(self, enabled: bool, why: str) -> None:
        self._drive_enabled = enabled
        self._watchdog_trips += not enabled
        if enabled:
            self.get_logger().info(why)
        else:
            self.get_logger().warning(why)
        self._publish_diagnostics()

    def _check_wait(self) -> None:
        self._gate.check()
        if self._held and not self._paused():
            self._release()
        timeout = self._params[SimNodeParams].watchdog_timeout
        if self._waiting_since is None or timeout <= 0 or self._wait_reported:
            return
        if time.monotonic() - self._waiting_since > timeout:
            self._wait_reported = True
            self.get_logger().warning(f'lockstep: waiting for the voltage command of tick '
                                      f'{self._k} (is a controller running?)')
            self._publish_diagnostics()

    def _publish_diagnostics(self, healthy: bool = True) -> None:
        sim = self._params[SimNodeParams]
        waiting = self._lockstep and self._waiting_since is not None and \
            time.monotonic() - self._waiting_since > max(sim.watchdog_timeout, 0.05)
        foreign = self._foreign_command_publishers()
        flooded = foreign and self._excess > self._excess_reported
        namesakes, twin = diagnostics.namesakes(self)
        if self._fault:
            level, message = diagnostics.ERROR, f'{self._fault}: 0 V, state reset'
        elif self._tripped:
            level, message = diagnostics.ERROR, self._trip_reason() + ': bridge off (0 V)'
        elif not self._drive_enabled:
            level, message = diagnostics.WARN, 'no voltage command: drive disabled (0 V)'
        elif twin:
            level, message = diagnostics.WARN, twin
        elif waiting:
            level, message = diagnostics.WARN, f'lockstep: waiting for command of tick {self._k}'
        elif flooded:
            level, message = diagnostics.WARN, ('commands faster than one per tick; foreign '
                                                'publishers: ' + ', '.join(foreign))
        elif self._at_full_scale:
            level, message = diagnostics.WARN, 'measured current at the sensor full scale'
        elif self._held:
            level, message = diagnostics.OK, f'lockstep: paused at tick {self._k}'
        else:
            level, message = diagnostics.OK, f'{sim.mode}: running'
        values = {'mode': sim.mode, 'tick': self._k, 'sim_time': self._k * self._period_ns / 1e9,
                  'tick_stamp': self._stamp0 + self._k * self._period_ns,
                  'steady_time': time.monotonic(),
                  'drive_enabled': self._drive_enabled, 'paused': self._held,
                  'voltage_command': float(self._u[0]),
                  'load_torque': float(self._load[0]),
                  'velocity': float(self._x[0, _VEL]),
                  'invalid_voltage_commands': self._invalid['motor/voltage_command'],
                  'invalid_load_torques': self._invalid['motor/load_torque'],
                  'overruns': self._overruns, 'dropped_ticks': self._dropped_ticks,
                  'stale_commands_dropped': self._stale_dropped,
                  'tripped': self._tripped, 'trips': int(self._plant.trips(self._x)[0]),
                  'temperature': float(self._plant.temperature(self._x)[0]),
                  'full_scale_ticks': self._full_scale_ticks,
                  'commands_received': self._commands_total,
                  'commands_per_tick_max': self._commands_max, 'excess_commands': self._excess,
                  'ticks_without_command': self._ticks_without_command,
                  'watchdog_trips': self._watchdog_trips,
                  'foreign_command_publishers': ' '.join(foreign),
                  'same_name_nodes': namesakes,
                  'faults': self._faults, 'fault': self._fault,
                  **self._scheduling.values()}
        if healthy:
            self._fault = ''
        self._commands_max, self._excess_reported = 0, self._excess
        self._pub_diag.publish(diagnostics.status_array(
            diagnostics.status_name(self.get_name(), 'drive'), level, message, values,
            self.get_clock().now().to_msg(),
            diagnostics.hardware_id(self._params[SimNodeParams].hardware_id,
                                    self.get_namespace()),
            self.get_fully_qualified_name()))

    def _foreign_command_publishers(self) -> list[str]:
        """Full names of the publishers of the command topic other than the rig's controller."""
        own = self.get_namespace().rstrip('/') + '/pid_controller'
        infos = self.get_publishers_info_by_topic(
            self.resolve_topic_name('motor/voltage_command'))
        names = (f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos)
        return sorted(name for name in names if name != own)


def main(args=None) -> int:
    """Run the ``motor_sim`` node until SIGINT/SIGTERM; exit code 2 on a bad parameter."""
    limit_blas_threads()  # no BLAS worker threads to hand work to, on its cores
    return run(MotorSim, 'motor_sim', args)


if __name__ == '__main__':
    sys.exit(main())
