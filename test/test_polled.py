# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Polled subscriptions (dcmotor_ros.ros.polled) and the simulator's command readers.

In one process and one context of the test's own: a node with a polled subscription spun by
each executor of rclpy 7.1 never runs a callback for it, and its reads return what arrived,
oldest first, at most the depth (the latest ones).  Then the real ``motor_sim`` in each mode,
its command reader as the ROS graph shows it.
"""

import time

import pytest
from dcmotor_ros.testing.nodes import NodeProcess, START_TIMEOUT, TIMEOUT, wait_until

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from dcmotor_ros.ros.polled import PolledSubscriptions, take_samples
from dcmotor_ros.ros.qos import COMMAND_QOS, SIM_REALTIME_COMMAND_SUB_QOS
from dcmotor_ros.ros.session import Session

DEPTH = 5


class Reader(PolledSubscriptions, Node):
    def __init__(self, context):
        super().__init__('polled_reader', context=context)
        self.called = []
        self.polled = self.create_polled_subscription(Float64, 'polled_topic', QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE))
        self.spun = self.create_subscription(Float64, 'polled_topic', self.called.append, 100)


@pytest.mark.ros
@pytest.mark.parametrize('executor', ['events', 'single'])
def test_polled_subscription_is_read_by_its_node_only(executor):
    with Session(executor) as session:
        reader = Reader(session.context)
        session.nodes.append(reader)
        session.executor.add_node(reader)
        talker = session.add_node('polled_talker', spun=False)
        pub = talker.create_publisher(Float64, 'polled_topic', COMMAND_QOS)
        # The polled subscription is in the graph, like any other, but not in the executor's list.
        assert [s for s in reader.subscriptions] == [reader.spun]
        wait_until(lambda: pub.get_subscription_count() == 2, TIMEOUT, 'both readers matched',
                   step=session.spin_once)
        for i in range(3):
            pub.publish(Float64(data=float(i)))
        wait_until(lambda: len(reader.called) == 3, TIMEOUT, 'the spun reader\'s 3 callbacks',
                   step=session.spin_once)
        assert reader.polled.take() == [Float64(data=0.0), Float64(data=1.0), Float64(data=2.0)]
        assert reader.polled.take() == []
        # More than the depth: the latest DEPTH, oldest first (the middleware overwrote the rest).
        for i in range(3 * DEPTH):
            pub.publish(Float64(data=float(i)))
        wait_until(lambda: len(reader.called) == 3 + 3 * DEPTH, TIMEOUT, 'the spun callbacks',
                   step=session.spin_once)
        assert [m.data for m in reader.polled.take()] == [float(i) for i in
                                                          range(2 * DEPTH, 3 * DEPTH)]
        # take_samples bounds a read and gives the message info too.
        pub.publish(Float64(data=7.0))
        pub.publish(Float64(data=8.0))
        deadline = time.monotonic() + TIMEOUT
        taken = []
        while not taken and time.monotonic() < deadline:
            session.spin_once()
            taken = list(take_samples(reader.polled.subscription, limit=1))
        (msg, info), = taken
        assert msg.data == 7.0 and info['source_timestamp'] > 0
        assert [m.data for m in reader.polled.take()] == [8.0]


def _reader_qos(ros_env, mode):
    """Start a ``motor_sim`` in ``mode``; return its input readers' QoS as the graph shows them."""
    ns = f'/polled_{mode}'
    sim = NodeProcess('motor_sim', ros_env, ['-r', f'__ns:={ns}', '-p', f'mode:={mode}'])
    try:
        with Session() as session:
            node = session.add_node('polled_probe')
            found = {}

            def seen():
                # The endpoint may be seen before the node that owns it (the graph's node names
                # come on a topic of their own): wait for both.
                for name in ('voltage_command', 'load_torque'):
                    infos = node.get_subscriptions_info_by_topic(f'{ns}/motor/{name}')
                    if len(infos) == 1 and infos[0].node_name == 'motor_sim':
                        found[name] = infos[0].qos_profile
                return len(found) == 2

            wait_until(seen, START_TIMEOUT, f'the simulator subscribing to its inputs in {ns}',
                       step=session.spin_once, alive=sim)
            return found
    finally:
        sim.close()


@pytest.mark.ros
def test_simulator_input_readers_per_mode(ros_env):
    # The graph carries reliability and durability, not the depth (test_faults_nodes sees the
    # real-time depth bound the commands read per tick).  Real time: best effort, read by the tick.
    realtime, lockstep = _reader_qos(ros_env, 'realtime'), _reader_qos(ros_env, 'lockstep')
    assert realtime['voltage_command'].reliability == ReliabilityPolicy.BEST_EFFORT == \
        SIM_REALTIME_COMMAND_SUB_QOS.reliability
    assert realtime['voltage_command'].durability == DurabilityPolicy.VOLATILE
    # Lockstep: every command advances the plant, so reliable.
    assert lockstep['voltage_command'].reliability == ReliabilityPolicy.RELIABLE
    # The load, read by each advance in both modes: reliable (a load step is one message).
    assert realtime['load_torque'].reliability == lockstep['load_torque'].reliability == \
        ReliabilityPolicy.RELIABLE
