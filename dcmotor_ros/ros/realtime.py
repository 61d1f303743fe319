# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Real-time scheduling of a node process: SCHED_FIFO, CPU affinity, locked memory, the collector.

Opt-in, from the nodes' ``realtime_priority``, ``cpu_affinity`` and ``lock_memory`` parameters
(:class:`~dcmotor_ros.core.config.SchedulingParams`), applied once at start-up, before the first
tick, to every thread of the process (the middleware's receive threads deliver the samples the
tick waits for; threads started later inherit the setting).  A part the machine refuses (no
``CAP_SYS_NICE`` and an rtprio limit below the priority, no ``CAP_IPC_LOCK`` and a small
memlock limit) is one warning with the reason, and the node runs as it would without it; a
core the process may not run on is a :class:`~dcmotor_ros.core.errors.ConfigError` (exit 2).

The garbage collector is kept out of the tick in every node (:class:`TickCollector`): the
objects of the start-up are frozen out of its scans, automatic collection is off, and the node
collects the young generations after a tick's samples are out and everything at a slow timer.
What the options need from the machine and what they buy: docs/nodes.md (Real-time
scheduling).  Nothing here imports ROS.
"""

from __future__ import annotations

import ctypes
import gc
import os
import resource

from dcmotor_ros.core.config import format_cpulist, parse_cpulist
from dcmotor_ros.core.errors import ConfigError

__all__ = ['apply', 'apply_normal', 'configure', 'Applied', 'TickCollector',
           'collect_between_ticks', 'IDLE_COLLECT_PERIOD']

_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
#: Period of the nodes' full collection (:meth:`TickCollector.idle`), s.
IDLE_COLLECT_PERIOD = 1.0


class Applied:
    """What :func:`apply` set: ``priority`` (0: normal), ``cpus`` (() = any), ``locked``."""

    def __init__(self) -> None:
        self.priority = 0
        self.cpus: tuple[int, ...] = ()
        self.locked = False
        #: One line per part the machine refused, for the node's log.
        self.warnings: list[str] = []

    def values(self) -> dict:
        """Return the scheduling in force, as /diagnostics values."""
        return {'realtime_priority': self.priority, 'cpu_affinity': format_cpulist(self.cpus),
                'memory_locked': self.locked}

    def describe(self) -> str:
        """Say it in a few words, for the start-up line."""
        return (f'SCHED_FIFO {self.priority}' if self.priority else 'normal priority') + \
            (f', cores {format_cpulist(self.cpus)}' if self.cpus else '') + \
            (', memory locked' if self.locked else '')


def _threads() -> list[int]:
    """Return the thread ids of this process."""
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def _each_thread(call) -> None:
    """Call ``call(tid)`` for every thread; one that ended meanwhile is skipped."""
    for tid in _threads():
        try:
            call(tid)
        except ProcessLookupError:
            pass


def apply(priority: int, cpus: tuple[int, ...], lock_memory: bool) -> Applied:
    """
    Set the scheduling of every thread of this process; return what was set and refused.

    Parameters
    ----------
    priority : int
        0: leave the policy as it is; 1..99: SCHED_FIFO at that priority.
    cpus : tuple of int
        Cores to run on; () leaves the affinity as it is.
    lock_memory : bool
        ``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``: a page the process has touched
        is never swapped out (pages are locked as they are touched, so the start-up does not
        fault in the whole address space: about 1.1 GB for a node, most of it never used).

    Raises
    ------
    ConfigError
        For a core the process may not run on (none of the settings is applied then).

    """
    done = Applied()
    if cpus:
        allowed = os.sched_getaffinity(0)
        unknown = [c for c in cpus if c not in allowed]
        if unknown:
            raise ConfigError(f'cpu_affinity: core {format_cpulist(unknown)} is not one this '
                              f'process may run on (cores {format_cpulist(allowed)})')
        _each_thread(lambda tid: os.sched_setaffinity(tid, cpus))
        done.cpus = tuple(cpus)
    if priority > 0:
        try:
            _each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO,
                                                           os.sched_param(priority)))
            done.priority = priority
        except PermissionError:
            limit = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
            apply_normal()  # threads set before the refusal go back: all or nothing
            done.warnings.append(
                f'realtime_priority {priority}: SCHED_FIFO refused (the process has no '
                f'CAP_SYS_NICE and its rtprio limit is {limit}): running at normal priority')
    if lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) == 0:
            done.locked = True
        else:
            errno = ctypes.get_errno()
            limit = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
            done.warnings.append(
                f'lock_memory: mlockall refused ({os.strerror(errno)}; memlock limit '
                f'{"unlimited" if limit == resource.RLIM_INFINITY else f"{limit} B"}): '
                'memory not locked')
    return done


class TickCollector:
    """
    Python's cyclic garbage collector, run between ticks instead of inside them.

    :func:`collect_between_ticks` (the node process's ``main``, once the node is built)
    collects once, freezes what exists (the modules, the node, the compiled kernels: tens of
    thousands of objects a full collection would scan) and turns automatic collection off.
    :meth:`after_tick` collects the youngest generation
    when the allocations since the last collection reach the collector's own threshold (every
    tenth time the middle one too), once the tick's samples are published; :meth:`idle`, from a
    slow timer, collects everything.  So a collection never sits between a measurement and its
    command, and no cycle outlives a slow timer's period.
    """

    def __init__(self) -> None:
        self._threshold = gc.get_threshold()[0] or 700
        self._young = 0

    def after_tick(self) -> None:
        """Collect the young generation(s) if due (O(1) when not)."""
        if gc.get_count()[0] >= self._threshold:
            self._young += 1
            gc.collect(1 if self._young % 10 == 0 else 0)

    def idle(self) -> None:
        """Collect every generation (not the frozen start-up)."""
        gc.collect()


def apply_normal() -> None:
    """Set every thread of this process back to normal scheduling (SCHED_OTHER)."""
    _each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0)))


def configure(params, real_time: bool, warn) -> Applied:
    """
    Apply a node's :class:`~dcmotor_ros.core.config.SchedulingParams`; warn of each refusal.

    Parameters
    ----------
    params : SchedulingParams
        The node's values (``SimNodeParams`` and ``ControllerNodeParams`` hold them).
    real_time : bool
        Whether the node runs in real time; a priority is refused in lockstep (ConfigError).
    warn : callable
        ``warn(line)`` for each part the machine refused (the node logger's ``warning``).

    """
    if params.realtime_priority and not real_time:
        raise ConfigError(f'realtime_priority: {params.realtime_priority} is for real time '
                          'only; in lockstep the loop runs as fast as it can and SCHED_FIFO '
                          'would take the cores from every other process (use 0)')
    done = apply(params.realtime_priority, parse_cpulist(params.cpu_affinity),
                 params.lock_memory)
    for line in done.warnings:
        warn(line)
    return done


def collect_between_ticks() -> None:
    """
    Collect, freeze the start-up's objects, and take collection out of the allocator.

    For a node process, once its node is built (:func:`dcmotor_ros.ros.runtime.run`); the
    node's :class:`TickCollector` then collects between its ticks.  A node built in another
    process (a test's) leaves that process's collector as it is.
    """
    gc.collect()
    gc.freeze()
    gc.disable()
