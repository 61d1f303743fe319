# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Lockstep: the live nodes reproduce the core's batch simulation sample for sample.

Protocol under test (README, "Lockstep"): the simulator publishes tick 0 (latched) at start and
waits; the controller holds that tick until the first setpoint arrives, so the run is
``simulate(Scenario(setpoint=r))`` from t = 0, whatever the order in which the nodes and the
recorder discovered each other.

A lockstep run starts once, on the first setpoint, so each test gets a loop of its own (the
``loop`` fixture is per test): no test depends on another having run, or not run, before it.
"""

import signal
import time

import numpy as np
import pytest
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos

pytestmark = pytest.mark.ros

SETPOINT = 30.0
TICKS = 2001  # 2 s at 1 kHz, the paper's horizon


@pytest.fixture
def loop(ros_env):
    sim = NodeProcess('motor_sim', ros_env, ['-p', 'mode:=lockstep'])
    ctrl = NodeProcess('pid_controller', ros_env, ['-p', 'use_sim_time:=true'])
    probe = Probe('probe_lockstep')
    try:
        probe.sim, probe.ctrl = sim, ctrl
        stamp = (lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        probe.velocity = probe.record(Float64, 'motor/velocity')
        probe.current = probe.record(Float64, 'motor/current')
        probe.joints = probe.record(JointState, 'motor/joint_states',
                                    field=lambda m: (stamp(m), m.velocity[0], m.position[0]))
        probe.clock = probe.record(Clock, '/clock',
                                   field=lambda m: m.clock.sec * 10**9 + m.clock.nanosec)
        probe.commands = probe.record(Float64, 'motor/voltage_command',
                                      recorder_qos(latched=False))
        yield probe
    finally:
        probe.close()
        for p in (sim, ctrl):
            p.close()


def assert_the_models_step(loop):
    """Wait for TICKS ticks of the loop's step and compare every stream with the model's."""
    streams = (loop.velocity, loop.current, loop.joints, loop.clock, loop.commands)
    loop.wait(lambda: min(map(len, streams)) >= TICKS, f'{TICKS} lockstep ticks', 120.0,
              alive=loop.sim)
    ref = simulate(PlantParams(), ControllerParams(), None,
                   Scenario(setpoint=SETPOINT, horizon=(TICKS - 1) / 1000.0))
    joints = np.array(loop.joints[:TICKS])
    np.testing.assert_array_equal(joints[:, 0], np.arange(TICKS) * 10**6)
    np.testing.assert_array_equal(np.array(loop.clock[:TICKS]), np.arange(TICKS) * 10**6)
    np.testing.assert_allclose(loop.velocity[:TICKS], ref.velocity[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(loop.current[:TICKS], ref.current[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(joints[:, 1], ref.velocity_true[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(loop.commands[:TICKS], ref.voltage[0], rtol=0, atol=1e-9)


def test_lockstep_equals_batch_simulation(loop):
    # Tick 0 is latched: receiving it proves the simulator's writers matched the recorder.
    loop.wait(lambda: loop.velocity and loop.current and loop.joints and loop.clock,
              'the latched samples of tick 0', START_TIMEOUT, alive=loop.sim)
    assert loop.joints[0][0] == 0 and loop.clock[0] == 0
    # A service answer from the controller, asked after the recorder subscribed, proves the
    # controller has matched the recorder too (discovery data arrives in order).
    commands = loop.subscriptions['motor/voltage_command']
    loop.wait(lambda: commands.get_publisher_count() > 0, 'the controller publishing commands',
              START_TIMEOUT, alive=loop.ctrl)
    client = loop.client('/pid_controller')
    assert client.get_parameters(['use_sim_time']) == {'use_sim_time': True}
    setpoint = loop.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
    loop.wait(lambda: setpoint.get_subscription_count() > 0, 'the controller subscribing')
    assert loop.commands == [], 'the controller must hold tick 0 until a setpoint arrives'

    setpoint.publish(Float64(data=SETPOINT))
    assert_the_models_step(loop)
    # The step did something: the loop is near the setpoint at the end of the horizon.
    assert abs(loop.velocity[TICKS - 1] - SETPOINT) < 0.02 * SETPOINT


def wait_up(loop):
    """Wait for the latched tick 0 and for the controller publishing commands to the probe."""
    loop.wait(lambda: loop.velocity and loop.clock, 'the latched samples of tick 0',
              START_TIMEOUT, alive=loop.sim)
    commands = loop.subscriptions['motor/voltage_command']
    loop.wait(lambda: commands.get_publisher_count() > 0, 'the controller publishing commands',
              START_TIMEOUT, alive=loop.ctrl)


def test_nodes_exit_cleanly_on_sigint(loop):
    # Both nodes up and matched with the probe before the signal.
    wait_up(loop)
    for proc in (loop.ctrl, loop.sim):
        rc = proc.stop(signal.SIGINT)
        out = proc.output()
        assert rc == 0, out
        assert 'Traceback' not in out, out


class ProbeController:
    """
    A lockstep ``motor_sim`` alone in ``ns``, with a probe that plays its controller.

    The probe reads both measurements (the simulator holds tick 0 until a controller does) and
    answers ticks with :meth:`answer`; ``client`` is the simulator's service client.
    """

    def __init__(self, ros_env, ns: str, args: tuple[str, ...] = (),
                 switches: tuple[str, ...] = ()) -> None:
        self.sim = NodeProcess('motor_sim', ros_env,
                               ['-p', 'mode:=lockstep', *args, '-r', f'__ns:={ns}'])
        self._probe = Probe(f'probe{ns.replace("/", "_")}', namespace=ns)
        self._ns, self._switches = ns, switches

    def __enter__(self) -> 'ProbeController':
        probe = self.probe = self._probe.__enter__()
        self.velocity = probe.record(Float64, 'motor/velocity')
        self.current = probe.record(Float64, 'motor/current')
        self.joints = probe.record(JointState, 'motor/joint_states',
                                   field=lambda m: (m.header.stamp.nanosec, m.velocity[0]))
        self.command = probe.node.create_publisher(Float64, 'motor/voltage_command',
                                                   COMMAND_QOS)
        probe.wait(lambda: self.velocity and self.current and self.joints,
                   'the latched tick 0', START_TIMEOUT, alive=self.sim)
        probe.wait(lambda: self.command.get_subscription_count() > 0,
                   'the simulator subscribing')
        self.client = probe.client(f'{self._ns}/motor_sim', switches=self._switches)
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._probe.__exit__(*exc)
        finally:
            self.sim.close()

    def answer(self, volts: float, ticks: int) -> None:
        """Answer ``ticks`` ticks with ``volts``, each once the next tick arrived."""
        streams = (self.joints, self.velocity, self.current)
        for _ in range(ticks):
            n = len(self.joints)
            self.command.publish(Float64(data=volts))
            self.probe.wait(lambda: min(map(len, streams)) > n, 'the next tick',
                            alive=self.sim)


def test_lockstep_reset_does_not_apply_the_command_in_flight(ros_env):
    # The probe is the controller: it answers each tick with 4 V, except that it calls the
    # simulator's ~/reset before answering one tick.  That answer was computed from the motion
    # before the reset; the reset motor must not get it, so the next tick is exactly at rest.
    # A namespace of its own: the module's `loop` rig may share the domain.
    with ProbeController(ros_env, '/reset') as rig:
        joints, velocity, current = rig.joints, rig.velocity, rig.current
        rig.answer(4.0, 50)
        moving = len(joints) - 1
        assert joints[moving][1] > 0 and velocity[moving] > 0 and current[moving] > 0
        assert rig.client.reset().success  # tick `moving` is still waiting for its answer
        rig.answer(4.0, 1)  # the stale answer to tick `moving`
        assert joints[-1][0] == (moving + 1) * 10**6  # time went on
        assert (joints[-1][1], velocity[-1], current[-1]) == (0.0, 0.0, 0.0)
        rig.answer(4.0, 1)  # fresh answers apply again
        assert current[-1] > 0 or velocity[-1] > 0 or joints[-1][1] > 0


def spin_for(probe, seconds):
    """Take what arrives for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        probe.spin(0.05)


def test_a_paused_loop_holds_its_time_and_runs_on_where_it_stopped(loop):
    wait_up(loop)
    sim = loop.client('/motor_sim', switches=('pause',))
    setpoint = loop.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
    loop.wait(lambda: setpoint.get_subscription_count() > 0, 'the controller subscribing')
    setpoint.publish(Float64(data=SETPOINT))
    loop.wait(lambda: len(loop.joints) >= 300, '300 lockstep ticks', 60.0, alive=loop.sim)
    answer = sim.switch('pause', True)
    assert answer.success and answer.message.startswith('pausing after the command of tick'), \
        answer.message
    # What was in flight arrives (a loaded machine's probe may be hundreds of ticks behind the
    # loop), up to the joint state of tick k; then nothing: the simulated time stands still.
    k = int(answer.message.split('tick ')[1].split()[0])
    loop.wait(lambda: len(loop.joints) > k, f'the joint state of tick {k}', alive=loop.sim)
    spin_for(loop, 0.5)
    held = len(loop.joints)
    assert held == k + 1 and len(loop.commands) <= held, (k, held)
    assert held < TICKS - 100  # paused within the step, not after it
    answer = sim.switch('pause', False)
    assert answer.success and answer.message.startswith('running from tick'), answer.message
    # The paused run is the unpaused one, tick for tick: the model's.
    assert_the_models_step(loop)


def test_a_pause_lease_runs_out_and_a_reset_applies_to_the_held_tick(ros_env):
    # The probe is the controller (4 V per tick).  A pause holds the tick after the answer;
    # a reset while paused puts the held tick at rest, and the answer to it applies (it is no
    # stale command); a pause nobody renews ends after pause_lease by itself.
    with ProbeController(ros_env, '/pause', ('-p', 'pause_lease:=0.5'),
                         switches=('pause',)) as rig:
        joints, velocity, client = rig.joints, rig.velocity, rig.client
        rig.answer(4.0, 50)
        assert client.switch('pause', True).success
        n = len(joints)
        rig.command.publish(Float64(data=4.0))  # answers the last tick: advances, held
        spin_for(rig.probe, 0.2)
        assert len(joints) == n
        assert client.reset().success
        assert client.switch('pause', False).success
        rig.probe.wait(lambda: len(joints) > n, 'the held tick', 10.0, alive=rig.sim)
        assert joints[-1][0] == n * 10**6 and (joints[-1][1], velocity[-1]) == (0.0, 0.0)
        rig.answer(4.0, 1)  # the answer to the held tick applies: the motor moves
        assert joints[-1][1] > 0 or velocity[-1] > 0
        # No renewal: the lease ends the pause after 0.5 s, the held tick goes out.
        assert client.switch('pause', True).success
        n = len(joints)
        t0 = time.monotonic()
        rig.command.publish(Float64(data=4.0))
        rig.probe.wait(lambda: len(joints) > n, 'the tick held until the lease ran out', 10.0,
                       alive=rig.sim)
        assert time.monotonic() - t0 >= 0.4
        assert rig.sim.stop(signal.SIGINT) == 0
        assert 'the pause lease of 0.5 s ran out' in rig.sim.output(), rig.sim.output()
