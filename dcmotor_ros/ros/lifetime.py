# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A supervised process does not outlive its supervisor (the child's side of the supervision).

:mod:`dcmotor_ros.hil.supervisor` starts every child with its own pid in ``DCMOTOR_PARENT_PID``.
The child calls :func:`die_with_parent` as it starts (``dcmotor_ros/__init__.py`` does, before
rclpy or numpy are imported, so even a child still loading its modules is covered): the kernel
then sends it SIGTERM when that parent dies (``PR_SET_PDEATHSIG``), and a child whose parent
died before the call exits at once.  The stop-signal handlers of the nodes call
:func:`on_stop_signal`: an orphan gets :data:`ORPHAN_GRACE` s to stop cleanly, then SIGALRM
(whose default action ends the process, whatever Python is doing) ends it.  Nothing here imports
ROS.
"""

from __future__ import annotations

import os
import signal

__all__ = ['PARENT_ENV', 'ORPHAN_GRACE', 'STOP_SIGNALS', 'die_with_parent', 'orphaned',
           'on_stop_signal']

#: Environment variable with the pid of the supervisor that started this process.
PARENT_ENV = 'DCMOTOR_PARENT_PID'
#: Seconds an orphaned process has to stop cleanly before SIGALRM ends it.
ORPHAN_GRACE = 3
#: The signals that stop a node or a command gracefully.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_PR_SET_PDEATHSIG = 1
_parent: int | None = None


def die_with_parent() -> None:
    """
    Get SIGTERM from the kernel when the supervisor in ``DCMOTOR_PARENT_PID`` dies.

    Does nothing without that variable (a node started by hand or by ``ros2 launch``).  The
    variable is removed from the environment, so a process this one starts is not taken for a
    child of the supervisor.  Exits at once if the parent is already gone.
    """
    global _parent
    parent = os.environ.pop(PARENT_ENV, None)
    if not parent:
        return
    import ctypes
    _parent = int(parent)
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), 'prctl(PR_SET_PDEATHSIG)')
    if os.getppid() != _parent:
        os._exit(128 + signal.SIGTERM)


def orphaned() -> bool:
    """Whether the supervisor that started this process is gone."""
    return _parent is not None and os.getppid() != _parent


def on_stop_signal() -> None:
    """Call from a stop-signal handler: an orphan gets ``ORPHAN_GRACE`` s, then SIGALRM."""
    if orphaned():
        signal.alarm(ORPHAN_GRACE)
