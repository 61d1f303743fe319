# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Entities destroyed from other threads while a session's thread spins: between two turns.

The tuner, the ``dcmotor hil`` command and the tests drop subscriptions (a trip counter's, a
rig's) from their own threads while a session's thread spins.  Destroyed under a turn, rclpy's
executor raises ``InvalidHandle`` for it (an ended spin thread answers nothing more: every later
service call of the process times out) or, now and then, aborts the process in its C code.
So they are destroyed through :meth:`Session.call`, between two turns.  A switch interval of
1 us makes the interleavings of a loaded machine frequent.
"""

import sys
import threading

import pytest
from dcmotor_ros.testing.nodes import TIMEOUT, wait_until

from rcl_interfaces.srv import ListParameters
from std_msgs.msg import Float64

from dcmotor_ros.ros.runtime import BetweenTurns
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
def test_subscriptions_destroyed_between_turns_leave_the_spin_thread_serving(
        executor, fast_switching):
    with Session(executor, period=0.001) as session:
        talker = session.add_node('session_talker')
        pub = talker.create_publisher(Float64, 'session_topic', 10)
        talker.create_timer(0.0005, lambda: pub.publish(Float64(data=1.0)))
        listener = session.add_node('session_listener')
        client = listener.create_client(ListParameters, '/session_talker/list_parameters')
        session.start()
        for _ in range(CYCLES):
            sub = listener.create_subscription(Float64, 'session_topic', lambda msg: None, 10)
            assert session.call(lambda: listener.destroy_subscription(sub)) is True
            assert session._thread.is_alive(), 'the spin thread ended'
        sys.setswitchinterval(0.005)
        # What a dead spin thread would lose: the answer to a service call of this process.
        wait_until(client.service_is_ready, TIMEOUT, 'the talker\'s list_parameters service')
        future = client.call_async(ListParameters.Request())
        wait_until(future.done, TIMEOUT, 'the answer to list_parameters')
        assert 'use_sim_time' in future.result().result.names


def test_between_turns_runs_a_call_in_the_spinning_thread_or_at_once():
    gate = BetweenTurns()
    assert gate.call(threading.current_thread) is threading.current_thread()  # none spins
    turns, stop = [], threading.Event()

    def spin():
        gate.spinning(True)
        try:
            while not stop.is_set():
                turns.append(1)
                gate.run_pending()
                stop.wait(0.001)
        finally:
            gate.spinning(False)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        wait_until(lambda: turns, TIMEOUT, 'the first turn')
        assert gate.call(threading.current_thread) is spinner
        with pytest.raises(ZeroDivisionError):
            gate.call(lambda: 1 / 0)  # raised in the caller
        assert gate.call(lambda: gate.call(lambda: 7)) == 7  # the spinner's own call: at once
    finally:
        stop.set()
        spinner.join(TIMEOUT)
    assert gate.call(threading.current_thread) is threading.current_thread()


def test_between_turns_says_when_no_turn_came():
    gate = BetweenTurns()
    ran = []
    owner = threading.Thread(target=gate.spinning, args=(True,))
    owner.start()
    owner.join()  # it "spins" but never turns
    with pytest.raises(TimeoutError, match='no turn of the spinning thread within 0.05 s'):
        gate.call(lambda: ran.append(1), timeout=0.05)
    gate.spinning(False)  # the loop's end runs what was queued
    assert ran == [1]
