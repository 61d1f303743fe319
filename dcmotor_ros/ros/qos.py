# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
QoS profiles of the HIL topics, shared by both nodes and by any tool that listens.

Control-path writers are ``RELIABLE`` and keep ``WRITER_DEPTH`` samples, so a reader that falls
behind gets its gaps repaired.  Measurements and ``/clock`` are ``TRANSIENT_LOCAL`` (a late
recorder still gets them); the controller reads them ``VOLATILE`` so that any reliable
publisher feeds it (``ros2 topic pub``, ``ros2 bag play``); commands and setpoints are
``VOLATILE`` (a stale command is never replayed).  The real-time simulator reads its commands
``BEST_EFFORT``, itself, once per tick (:data:`SIM_REALTIME_COMMAND_SUB_QOS`,
:mod:`~dcmotor_ros.ros.polled`), so a flood cannot stall its tick; in lockstep its reader is
reliable (:data:`SIM_COMMAND_SUB_QOS`).  The package's Fast DDS profile (:data:`PROFILES_FILE`)
sets the writers' heartbeat and the participants' lease.  Every profile, and why: docs/nodes.md
(QoS, and why).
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
#: Samples the lockstep simulator's command reader keeps (docs/nodes.md, QoS).
SIM_COMMAND_DEPTH = 100
#: Commands the real-time simulator's command reader keeps, the most one tick reads.
SIM_REALTIME_COMMAND_DEPTH = 20
#: Heartbeat period of the node processes' reliable writers, ms (in ``PROFILES_FILE``).
HEARTBEAT_PERIOD_MS = 50
#: How long the other participants keep a participant they stop hearing from, s, and how
#: often a participant announces itself (``PROFILES_FILE``; Fast DDS: 20 s and 3 s).  A killed
#: node's readers stay matched until then, and a reliable writer that waits for every reader's
#: acknowledgement (the tuner's ``setpoint``) waits that long for a dead controller.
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


def own(qos: QoSProfile, every: int = 1) -> QoSProfile:
    """
    Return a copy of ``qos`` for one endpoint created with :data:`OVERRIDABLE`.

    ``every``: the endpoint carries one sample every ``every`` ticks; its ``depth`` is divided
    by it (at least 1), so that it keeps the same span of time as a writer of every tick does
    (:data:`WRITER_DEPTH` samples: 5 s at 1 kHz), not ``every`` times as long: the middleware
    holds every kept sample in memory, so a sparse writer with the full depth would grow its
    history for minutes (``motor/temperature``, every 100th tick: 500 s).
    """
    out = copy.copy(qos)
    if every > 1:
        out.depth = max(qos.depth // every, 1)
    return out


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
