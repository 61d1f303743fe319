# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``motor_sim`` node: the seed paper's drive at the PWM rate, in real time or in lockstep.

Every tick k it publishes the sensors' view of state x_k (``motor/velocity``, ``motor/current``),
the shaft's true state (``motor/joint_states``, stamped with the simulation time k / rate_hz),
then advances x_k to x_{k+1} with :func:`~dcmotor_ros.core.plant.plant_step`, the compiled step
of the batch simulator, over one period with the voltage command held:

- ``realtime``: a steady-clock timer at ``rate_hz``; the command held over period k is the
  latest one received before tick k, i.e. the controller's answer to tick k - 1 (one period of
  computation delay, as in a real digital drive).  Simulated time follows the steady clock: a
  late timer call runs the ticks it owes (up to ``MAX_CATCH_UP``, beyond that an overrun);
- ``lockstep``: tick k's samples and ``/clock`` (k / rate_hz) are published, and the plant
  advances only when the command for tick k has arrived; the loop then equals
  :func:`~dcmotor_ros.core.simulate.simulate` sample for sample.  Tick 0 waits until a
  controller can receive it (:class:`~dcmotor_ros.ros.lockstep.TickGate`), and the pending tick
  is published again for a controller that joins later (a restarted one).

Reset (``~/reset``): the state goes back to rest and the command held to 0 V; in lockstep the
command answering the last tick published before the reset (computed from the old motion) is
not applied: the reset motor advances over that period with 0 V, so the next tick is at rest.

Watchdog (real time): no command for ``watchdog_timeout`` -> 0 V applied (drive disabled) until
commands resume; said once in the log and on ``/diagnostics``.  In lockstep time stands still
while a command is awaited, so no command is ever late; a wait longer than ``watchdog_timeout``
of wall time is reported once.
"""

import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

import numpy as np

from dcmotor_ros.core.config import PlantParams, SimNodeParams
from dcmotor_ros.core.plant import DiscretePlant, N_STATES, plant_output, plant_step
from dcmotor_ros.ros import diagnostics
from dcmotor_ros.ros.params import ParameterBinding, ScreenedParameters
from dcmotor_ros.ros.lockstep import TickGate
from dcmotor_ros.ros.qos import (CLOCK_QOS, COMMAND_SUB_QOS, DIAGNOSTICS_QOS,
                                 MEASUREMENT_QOS, OVERRIDABLE)
from dcmotor_ros.ros.runtime import run

__all__ = ['MotorSim', 'main', 'DIAGNOSTICS_PERIOD']

#: Period of the simulator's /diagnostics status, s (and at once on a watchdog change).
DIAGNOSTICS_PERIOD = 1.0
#: Ticks a late real-time timer call may catch up at once; a longer stall is an overrun.
MAX_CATCH_UP = 10
_POS, _VEL = 3, 2


class MotorSim(ScreenedParameters, Node):
    """The drive simulator; see the module docstring for the tick and its timing."""

    def __init__(self) -> None:
        super().__init__('motor_sim')
        self._params = ParameterBinding(self, [PlantParams, SimNodeParams],
                                        on_change=self._on_params,
                                        read_only=('rate_hz', 'mode'))
        plant, sim = self._params[PlantParams], self._params[SimNodeParams]
        self._lockstep = sim.mode == 'lockstep'
        self._plant = DiscretePlant.from_params(plant)
        self._period_ns = round(1e9 / plant.rate_hz)
        self._rng = np.random.default_rng(sim.noise_seed)
        self._x = np.zeros((1, N_STATES))
        self._u = np.zeros(1)
        self._load = np.zeros(1)
        self._variant = np.zeros(1, dtype=np.int64)
        # Load the compiled kernels now, not in the first tick (numba's cache loads lazily).
        plant_output(self._x)
        plant_step(self._plant, self._x.copy(), self._u, self._load, self._variant)
        self._k = 0
        self._invalid = {'motor/voltage_command': 0, 'motor/load_torque': 0}
        self._stale = False  # lockstep: the next command answers a tick from before a reset
        self._stale_dropped = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._drive_enabled = True
        self._waiting_since = None
        self._wait_reported = False
        self._overruns = 0

        # Lockstep: the pending tick waits for a controller that can receive it (ros/lockstep).
        self._gate = TickGate(self, self._publish_tick) if self._lockstep else None
        events = {'event_callbacks': self._gate.publisher_events} if self._gate else {}
        self._pub_velocity = self.create_publisher(Float64, 'motor/velocity', MEASUREMENT_QOS,
                                                   **events, **OVERRIDABLE)
        self._pub_current = self.create_publisher(Float64, 'motor/current', MEASUREMENT_QOS,
                                                  **events, **OVERRIDABLE)
        self._pub_joint = self.create_publisher(JointState, 'motor/joint_states',
                                                MEASUREMENT_QOS, **OVERRIDABLE)
        self._pub_clock = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS) \
            if self._lockstep else None
        self._pub_diag = self.create_publisher(DiagnosticArray, diagnostics.TOPIC,
                                               DIAGNOSTICS_QOS)
        commands = self.create_subscription(
            Float64, 'motor/voltage_command', self._on_command, COMMAND_SUB_QOS,
            **({'event_callbacks': self._gate.command_events} if self._gate else {}),
            **OVERRIDABLE)
        self.create_subscription(Float64, 'motor/load_torque', self._on_load,
                                 COMMAND_SUB_QOS, **OVERRIDABLE)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=self._steady)
        self._msg_velocity, self._msg_current = Float64(), Float64()
        self._msg_joint = JointState(name=['motor'], position=[0.0], velocity=[0.0],
                                     effort=[0.0])
        self._msg_clock = ClockMsg()

        if self._lockstep:
            self.create_timer(max(sim.watchdog_timeout, 0.05), self._check_wait,
                              clock=self._steady)
            self._gate.watch((self._pub_velocity, self._pub_current), commands)
        else:
            self.create_timer(1.0 / plant.rate_hz, self._on_tick, clock=self._steady)
        self.get_logger().info(
            f'{sim.mode} at {plant.rate_hz:g} Hz; watchdog {sim.watchdog_timeout:g} s')
        self._rate = plant.rate_hz
        self._t0 = self._last_command = time.monotonic()
        self._k0 = self._k

    # -- callbacks: translate messages to floats, one core call, floats to messages --------

    def _on_tick(self) -> None:
        """Real-time tick(s): publish x_k, then advance with the command in effect."""
        timeout = self._params[SimNodeParams].watchdog_timeout
        now = time.monotonic()
        if timeout > 0 and now - self._last_command > timeout:
            if self._drive_enabled:
                self._set_drive(False, f'no voltage command for {timeout:g} s: drive '
                                       'disabled (0 V applied)')
            self._u[0] = 0.0
        # Simulated time follows the steady clock: a timer call that came late (the process was
        # not scheduled) runs the ticks it owes, up to MAX_CATCH_UP; beyond that the debt is
        # dropped and counted as an overrun.
        owed = int((now - self._t0) * self._rate) - (self._k - self._k0)
        if owed > MAX_CATCH_UP:
            self._overruns += 1
            self._t0, self._k0, owed = now, self._k, 1
        for _ in range(max(owed, 1)):
            self._publish_tick()
            self._advance()

    def _on_command(self, msg: Float64) -> None:
        if not math.isfinite(msg.data):
            self._invalid['motor/voltage_command'] += 1
            return
        self._u[0] = msg.data
        self._last_command = time.monotonic()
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
            self._publish_tick()

    def _on_load(self, msg: Float64) -> None:
        if not math.isfinite(msg.data):
            self._invalid['motor/load_torque'] += 1
            return
        self._load[0] = msg.data

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self._x[:] = 0.0
        self._u[0] = 0.0  # the command held was computed from the motion before the reset
        # In lockstep the last tick published before the reset is still awaiting its answer:
        # that command belongs to the old motion, so the reset motor advances with 0 V instead.
        self._stale = self._lockstep
        response.success = True
        response.message = f'state at rest from tick {self._k + 1}'
        return response

    def _on_params(self, changed: dict) -> None:
        if PlantParams in changed:
            self._plant = DiscretePlant.from_params(changed[PlantParams])
        if SimNodeParams in changed:
            self._rng = np.random.default_rng(changed[SimNodeParams].noise_seed)

    # -- the tick -------------------------------------------------------------------------

    def _publish_tick(self) -> None:
        """Publish the samples of tick k: the controller's inputs first, then the rest."""
        w_m, i_m = plant_output(self._x)[0]
        std = self._params[SimNodeParams].velocity_noise_std
        if std > 0.0:
            w_m += self._rng.normal(0.0, std)
        self._msg_velocity.data = float(w_m)
        self._msg_current.data = float(i_m)
        self._pub_current.publish(self._msg_current)
        self._pub_velocity.publish(self._msg_velocity)
        if self._lockstep:
            self._waiting_since = time.monotonic()
        sec, nanosec = divmod(self._k * self._period_ns, 10**9)
        x = self._x[0]
        joint = self._msg_joint
        joint.header.stamp.sec, joint.header.stamp.nanosec = sec, nanosec
        joint.position[0] = float(x[_POS])
        joint.velocity[0] = float(x[_VEL])
        joint.effort[0] = float(self._plant.torque(x))
        self._pub_joint.publish(joint)
        if self._pub_clock is not None:
            self._msg_clock.clock.sec, self._msg_clock.clock.nanosec = sec, nanosec
            self._pub_clock.publish(self._msg_clock)

    def _advance(self) -> None:
        """Advance the plant over one period with the command and load held: x_k -> x_k+1."""
        plant_step(self._plant, self._x, self._u, self._load, self._variant)
        self._k += 1

    # -- watchdog and diagnostics ---------------------------------------------------------

    def _set_drive(self, enabled: bool, why: str) -> None:
        self._drive_enabled = enabled
        if enabled:
            self.get_logger().info(why)
        else:
            self.get_logger().warning(why)
        self._publish_diagnostics()

    def _check_wait(self) -> None:
        self._gate.check()
        timeout = self._params[SimNodeParams].watchdog_timeout
        if self._waiting_since is None or timeout <= 0 or self._wait_reported:
            return
        if time.monotonic() - self._waiting_since > timeout:
            self._wait_reported = True
            self.get_logger().warning(f'lockstep: waiting for the voltage command of tick '
                                      f'{self._k} (is a controller running?)')
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        sim = self._params[SimNodeParams]
        waiting = self._lockstep and self._waiting_since is not None and \
            time.monotonic() - self._waiting_since > max(sim.watchdog_timeout, 0.05)
        if not self._drive_enabled:
            level, message = diagnostics.WARN, 'no voltage command: drive disabled (0 V)'
        elif waiting:
            level, message = diagnostics.WARN, f'lockstep: waiting for command of tick {self._k}'
        else:
            level, message = diagnostics.OK, f'{sim.mode}: running'
        values = {'mode': sim.mode, 'tick': self._k, 'sim_time': self._k * self._period_ns / 1e9,
                  'steady_time': time.monotonic(),
                  'drive_enabled': self._drive_enabled, 'voltage_command': float(self._u[0]),
                  'load_torque': float(self._load[0]),
                  'velocity': float(self._x[0, _VEL]),
                  'invalid_voltage_commands': self._invalid['motor/voltage_command'],
                  'invalid_load_torques': self._invalid['motor/load_torque'],
                  'overruns': self._overruns, 'stale_commands_dropped': self._stale_dropped}
        self._pub_diag.publish(diagnostics.status_array(
            self.get_fully_qualified_name(), level, message, values,
            self.get_clock().now().to_msg()))


def main(args=None) -> int:
    """Run the ``motor_sim`` node until SIGINT/SIGTERM; exit code 2 on a bad parameter."""
    return run(MotorSim, 'motor_sim', args)


if __name__ == '__main__':
    sys.exit(main())
