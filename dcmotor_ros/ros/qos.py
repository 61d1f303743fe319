# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
QoS profiles of the HIL topics, shared by both nodes and by any tool that listens.

Every control-path writer is ``RELIABLE``: a lockstep tick must never be lost.  Writers keep
``WRITER_DEPTH`` samples so a reader that falls behind (a recorder on a loaded machine) gets
its gaps repaired; the controller's readers keep one sample (``KEEP_LAST`` 1), the latest,
which is the only useful one in real time and the only one in flight in lockstep (the
simulator's command readers differ: see Floods below).

- Measurements (``motor/velocity``, ``motor/current``, ``motor/joint_states``) and ``/clock``
  are published ``TRANSIENT_LOCAL``: a transient-local reader that matches late (a recorder)
  still receives the samples it missed; volatile readers (``ros2 topic echo``) are compatible.
- The controller reads them ``VOLATILE`` (``MEASUREMENT_SUB_QOS``), so that any reliable
  publisher feeds it, volatile (``ros2 topic pub``, ``ros2 bag play``) or transient-local (the
  simulator); a transient-local reader would not match a volatile writer.  A lockstep loop
  still starts whatever the order of discovery: the simulator holds its pending tick until the
  controller's readers are matched (:class:`~dcmotor_ros.ros.lockstep.TickGate`).
- ``OVERRIDABLE``: the nodes create their topic endpoints with
  ``QoSOverridingOptions.with_default_policies()``, so that ROS 2's standard overrides apply at
  start-up, e.g. ``-p qos_overrides./motor/velocity.subscription.reliability:=best_effort``
  for a best-effort (sensor-data) publisher; the override names the fully qualified topic.
- Commands (``motor/voltage_command``, ``motor/load_torque``, ``setpoint``) are ``VOLATILE``:
  a stale command is never replayed into a new tick, and any reliable publisher matches.
- The step-test runner's ``setpoint`` publisher (``STEP_SETPOINT_QOS``) keeps its one pending
  step (``TRANSIENT_LOCAL``, depth 1); the command subscribers, volatile, match it.
- ``ga_tuner/progress`` (``PROGRESS_QOS``) keeps the last 10 reports for a late listener.
- The bag recorder subscribes with the reliability of the publishers it finds
  (:func:`matching_qos`), so that a best-effort publisher is recorded too.

Floods (issue 11).  Two mechanisms kept the simulator's command path broken after a flood of
foreign commands (three publishers as fast as they can for a few seconds):

- reliable delivery into a short reader: a reliable reader delivers each writer's samples in
  order, so after a sample it could not store the later ones wait for the repair, which the
  writer sends when its heartbeat asks what the reader missed.  With a one-sample reader and
  Fast DDS's 3 s heartbeat the controller's commands came through in bursts every few seconds,
  for as long as watched; with ``SIM_COMMAND_DEPTH`` samples and a ``HEARTBEAT_PERIOD_MS``
  heartbeat, the simulator was still left without commands for seconds in 3 of 11 floods;
- the executor: rclpy's ``EventsExecutor`` queues one event per sample received, without bound;
  with a best-effort reader served by it, the simulator's tick stopped for over a minute after
  a 3 s flood, behind the queue.

So in real time the simulator reads its commands itself, once per tick
(:mod:`~dcmotor_ros.ros.polled`), from a ``BEST_EFFORT`` reader that keeps the latest
``SIM_REALTIME_COMMAND_DEPTH`` (``SIM_REALTIME_COMMAND_SUB_QOS``): nothing is repaired or waited
for, what a flood sends beyond the depth is overwritten in the reader by the middleware, and a
tick's work is bounded by the depth.  A command lost on the way (best effort; not seen on one
host) leaves the previous one in force for one more tick, as in a drive's command register.
Any publisher matches a best-effort reader, reliable (the controller) or not.

In lockstep every command advances the plant, so the simulator's reader stays reliable, with
``SIM_COMMAND_DEPTH`` samples, served by the executor; the node processes' writers send a
heartbeat every ``HEARTBEAT_PERIOD_MS`` (the Fast DDS profile ``fastdds_profiles.xml`` of this
package, loaded by :func:`~dcmotor_ros.ros.runtime.configure_middleware` unless
``FASTRTPS_DEFAULT_PROFILES_FILE`` names another), so a hole is repaired within a few ticks.
The same profile shortens the participants' lease (``LEASE_DURATION_S``), so that a killed
node's readers are dropped within seconds.  A lockstep loop has one command source by design:
a foreign publisher advances the plant with its commands (counted and named on
``/diagnostics``).

Writers keep their depth, so recorders still get every command repaired.
"""

import copy
import os
from typing import Iterable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

__all__ = ['WRITER_DEPTH', 'MEASUREMENT_QOS', 'MEASUREMENT_SUB_QOS', 'COMMAND_QOS',
           'COMMAND_SUB_QOS', 'SIM_COMMAND_DEPTH', 'SIM_COMMAND_SUB_QOS',
           'SIM_REALTIME_COMMAND_DEPTH', 'SIM_REALTIME_COMMAND_SUB_QOS', 'CLOCK_QOS',
           'DIAGNOSTICS_QOS', 'STEP_SETPOINT_QOS', 'PROGRESS_QOS', 'HEARTBEAT_PERIOD_MS',
           'LEASE_DURATION_S', 'LEASE_ANNOUNCEMENT_S',
           'PROFILES_FILE', 'OVERRIDABLE', 'own', 'recorder_qos', 'matching_qos']

#: Samples a writer keeps for repairs (and, for latched topics, replays to a late reader).
WRITER_DEPTH = 5000
#: Samples the simulator's command readers keep (see the module docstring).
SIM_COMMAND_DEPTH = 100
#: Commands the real-time simulator's command reader keeps, the most one tick reads.
SIM_REALTIME_COMMAND_DEPTH = 20
#: Heartbeat period of the node processes' reliable writers, ms (in ``PROFILES_FILE``).
HEARTBEAT_PERIOD_MS = 50
#: How long the other participants keep a participant they no longer hear from, s, and how
#: often a participant announces itself (``PROFILES_FILE``; Fast DDS: 20 s and 3 s).  A killed
#: node's readers stay matched until then, so a reliable writer waiting for every reader's
#: acknowledgement (the tuner's ``setpoint``) waited up to 20 s for a dead controller.
LEASE_DURATION_S = 5
LEASE_ANNOUNCEMENT_S = 1
#: The Fast DDS XML profile that sets them.
PROFILES_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'fastdds_profiles.xml')


def _profile(depth: int, latched: bool, best_effort: bool = False) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                   else ReliabilityPolicy.RELIABLE),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


MEASUREMENT_QOS = _profile(WRITER_DEPTH, latched=True)
MEASUREMENT_SUB_QOS = _profile(1, latched=False)
COMMAND_QOS = _profile(WRITER_DEPTH, latched=False)
COMMAND_SUB_QOS = _profile(1, latched=False)
SIM_COMMAND_SUB_QOS = _profile(SIM_COMMAND_DEPTH, latched=False)
SIM_REALTIME_COMMAND_SUB_QOS = _profile(SIM_REALTIME_COMMAND_DEPTH, latched=False,
                                        best_effort=True)
CLOCK_QOS = _profile(WRITER_DEPTH, latched=True)
DIAGNOSTICS_QOS = _profile(10, latched=False)
STEP_SETPOINT_QOS = _profile(1, latched=True)
PROGRESS_QOS = _profile(10, latched=True)

#: Keyword arguments of ``create_publisher``/``create_subscription`` that let the standard
#: ``qos_overrides.<topic>.<publisher|subscription>.<policy>`` parameters change a profile.
#: rclpy applies an override to the profile object it is given, in place: pass each endpoint
#: its own copy (:func:`own`), or an override of one topic leaks into every endpoint created
#: from the same profile after it.
OVERRIDABLE = {'qos_overriding_options': QoSOverridingOptions.with_default_policies()}


def own(qos: QoSProfile) -> QoSProfile:
    """Return a copy of ``qos`` for one endpoint created with :data:`OVERRIDABLE`."""
    return copy.copy(qos)


def recorder_qos(depth: int = 10000, latched: bool = True) -> QoSProfile:
    """
    Return the QoS of a subscriber that must see every sample of a run (a test, a recorder).

    Parameters
    ----------
    depth : int
        Samples the subscriber may queue before its callbacks run.
    latched : bool
        ``TRANSIENT_LOCAL`` (receive the pending sample on matching) for the measurement
        topics; must be False for the command topics, whose volatile publishers would not match
        a transient-local subscriber.

    """
    return _profile(depth, latched)


def matching_qos(publishers: Iterable, depth: int) -> QoSProfile:
    """
    Return a volatile ``KEEP_LAST`` QoS whose reliability matches every publisher of a topic.

    Parameters
    ----------
    publishers : iterable of rclpy.topic_endpoint_info.TopicEndpointInfo
        The topic's publishers (``node.get_publishers_info_by_topic``).
    depth : int
        Samples the subscriber may queue.

    Returns
    -------
    QoSProfile
        ``BEST_EFFORT`` when any publisher is best effort (a reliable reader would not match
        it), else ``RELIABLE``.

    """
    best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                      for i in publishers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                      else ReliabilityPolicy.RELIABLE)
