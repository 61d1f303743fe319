# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A session's spin thread outlives subscriptions that other threads destroy while it spins.

The tuner, the ``dcmotor hil`` command and the tests drop subscriptions (a trip counter's, a
rig runner's) from their own threads while the session's thread spins.  rclpy's executor may
then raise ``InvalidHandle`` for a subscription's QoS event handler destroyed between listing
and use; a spin thread ended by it answers nothing more, so every later service call of the
process times out.  A switch interval of 1 us makes the interleaving that a loaded machine
gives now and then happen within a few cycles (unfixed, the thread died after about 20).
"""

import sys

import pytest
from rosutil import TIMEOUT, wait_until

from rcl_interfaces.srv import ListParameters
from std_msgs.msg import Float64

from dcmotor_ros.ros.session import Session

CYCLES = 2000


@pytest.fixture
def fast_switching():
    before = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


@pytest.mark.ros
@pytest.mark.parametrize('executor', ['single', 'events'])
def test_spin_thread_survives_subscriptions_destroyed_by_another_thread(executor,
                                                                        fast_switching):
    with Session(executor, period=0.001) as session:
        talker = session.add_node('session_talker')
        pub = talker.create_publisher(Float64, 'session_topic', 10)
        talker.create_timer(0.0005, lambda: pub.publish(Float64(data=1.0)))
        listener = session.add_node('session_listener')
        client = listener.create_client(ListParameters, '/session_talker/list_parameters')
        session.start()
        for _ in range(CYCLES):
            sub = listener.create_subscription(Float64, 'session_topic', lambda msg: None, 10)
            listener.destroy_subscription(sub)
            assert session._thread.is_alive(), 'the spin thread ended'
        sys.setswitchinterval(0.005)
        # What a dead spin thread would lose: the answer to a service call of this process.
        wait_until(client.service_is_ready, TIMEOUT, 'the talker\'s list_parameters service')
        future = client.call_async(ListParameters.Request())
        wait_until(future.done, TIMEOUT, 'the answer to list_parameters')
        assert 'use_sim_time' in future.result().result.names
