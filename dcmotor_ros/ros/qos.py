# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
QoS profiles of the HIL topics, shared by both nodes and by any tool that listens.

Every control-path topic is ``RELIABLE``: a lockstep tick must never be lost.  Measurement
writers keep ``WRITER_DEPTH`` samples so a reader that falls behind (a recorder on a loaded
machine) gets its gaps repaired; command writers keep one (``COMMAND_DEPTH``, see below); the
nodes' own readers keep one sample (``KEEP_LAST`` 1), the latest, which is the only useful one
in real time and the only one in flight in lockstep.

- Measurements (``motor/velocity``, ``motor/current``, ``motor/joint_states``) and ``/clock``
  are ``TRANSIENT_LOCAL``: an endpoint that matches late still receives the pending sample, so a
  lockstep loop starts whatever the order of discovery.  Volatile subscribers
  (``ros2 topic echo``, bag recorders) are compatible.
- Commands (``motor/voltage_command``, ``motor/load_torque``, ``setpoint``) are ``VOLATILE``:
  a stale command is never replayed into a new tick, and any reliable publisher matches.

Why a command writer keeps one sample.  A reliable reader delivers each writer's samples in
order: once one is lost (a receive queue overflowed, e.g. under a flood of foreign commands),
the later ones wait until the writer repairs the hole.  A volatile Fast DDS writer that is not
full announces what it holds only with its periodic heartbeat (every 3 s by default) and then
re-sends the whole unacknowledged backlog at once, which overflows the queue again: with 5000
samples kept, ``motor_sim`` saw the controller's commands in bursts every few seconds, for as long
as watched, after a 5 s flood had ended (issue 11).  A writer that keeps one sample is always
full, so every sample carries its heartbeat, and a lost sample is superseded by the next one
instead of repaired: the reader takes the latest command at once.  In lockstep one command is in
flight at a time, so nothing is lost by keeping one; a real-time recorder of the commands sees a
hole when a sample is lost in transport, which makes its window unfit (the runner retries).
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['WRITER_DEPTH', 'COMMAND_DEPTH', 'MEASUREMENT_QOS', 'MEASUREMENT_SUB_QOS',
           'COMMAND_QOS', 'COMMAND_SUB_QOS', 'CLOCK_QOS', 'DIAGNOSTICS_QOS', 'recorder_qos']

#: Samples a writer keeps for repairs (and, for latched topics, replays to a late reader).
WRITER_DEPTH = 5000
#: Samples a command writer keeps: the latest only (see the module docstring).
COMMAND_DEPTH = 1


def _profile(depth: int, latched: bool) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


MEASUREMENT_QOS = _profile(WRITER_DEPTH, latched=True)
MEASUREMENT_SUB_QOS = _profile(1, latched=True)
COMMAND_QOS = _profile(COMMAND_DEPTH, latched=False)
COMMAND_SUB_QOS = _profile(1, latched=False)
CLOCK_QOS = _profile(WRITER_DEPTH, latched=True)
DIAGNOSTICS_QOS = _profile(10, latched=False)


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
