# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``dcmotor bringup``: start simulator and controller of one or more rigs, as processes.

For machines without ``ros2 launch`` (the package registry has no launch); the same as
``launch/hil.launch.py``.  Each rig is a ``motor_sim`` and a ``pid_controller`` in the rig's
namespace; ``--lockstep`` runs the simulator in lockstep, the controller on simulated time, and
gives each rig its own clock topic (``/<ns>/clock``) so that rigs do not share a time.

The nodes are children of :class:`~dcmotor_ros.hil.supervisor.Supervisor` (the one of
``dcmotor hil``): they cannot outlive this command, even when it is SIGKILLed.  Ctrl-C, SIGTERM
and SIGHUP stop every node cleanly (exit code 130, 143, 129: 128 + the signal, as a shell
reports it); a node that ends by itself is named in one line and the others are stopped (exit
code 1).  The namespaces are checked before any node starts: valid ROS names, each once.
"""

from __future__ import annotations

import argparse
import os
import sys

from dcmotor_ros.commands._args import (add_scheduling_arguments, scheduling_overrides,
                                        UsageError)
from dcmotor_ros.hil import supervisor as sv

HELP = 'start motor_sim and pid_controller (one pair per --ns) as processes; Ctrl-C stops all'

__all__ = ['HELP', 'add_arguments', 'run', 'commands']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the flags of ``dcmotor bringup``."""
    parser.add_argument('--lockstep', action='store_true',
                        help='simulator in lockstep mode, controller on simulated time')
    parser.add_argument('--ns', action='append', default=[], metavar='NS',
                        help='namespace of a rig (repeat for several rigs; default: /)')
    parser.add_argument('--sim-params', metavar='FILE',
                        help='ros__parameters file for motor_sim (e.g. config/motor_sim.yaml)')
    parser.add_argument('--controller-params', metavar='FILE',
                        help='ros__parameters file for pid_controller')
    add_scheduling_arguments(parser)


def _namespaces(args: argparse.Namespace) -> list[str]:
    """
    Return the rigs' namespaces (``rig1``, ``/rig1`` and ``/rig1/`` alike), checked.

    Raises
    ------
    UsageError
        For a namespace that is not a valid ROS name (rclpy's own rule) or one given twice.

    """
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace
    seen: dict[str, str] = {}
    for given in args.ns:
        ns = '/' + given.strip('/')
        try:
            validate_namespace(ns)
        except InvalidNamespaceException as exc:
            # Its first line is the rule ('Invalid namespace: ... must not ...:'); then the name.
            rule = str(exc).splitlines()[0].removeprefix('Invalid namespace: ').rstrip(':')
            raise UsageError(f'--ns {given!r}: not a valid ROS namespace ({ns!r}): {rule}'
                             ) from None
        if ns in seen:
            raise UsageError(f'--ns {given!r}: the namespace {ns} is given twice (as '
                             f'{seen[ns]!r} before): one rig per namespace')
        seen[ns] = given
    return list(seen) or ['/']


def commands(args: argparse.Namespace) -> list[list[str]]:
    """Return the command line of every node process, simulators first."""
    scheduling = scheduling_overrides(args, not args.lockstep)
    return [argv for ns in _namespaces(args)
            for _, argv in sv.rig_commands(ns, args.lockstep, args.sim_params,
                                           args.controller_params, scheduling)]


def run(args: argparse.Namespace) -> int:
    """Start the nodes, wait until a stop signal or until one ends, stop them all."""
    def log(text: str) -> None:
        print(f'dcmotor bringup: {text}', file=sys.stderr, flush=True)

    namespaces = _namespaces(args)
    scheduling = scheduling_overrides(args, not args.lockstep)
    # No restarts: a node that ends by itself ends the bringup, as ``ros2 launch`` does.
    system = sv.Supervisor(dict(os.environ), max_restarts=0, log=log)
    with sv.handle_signals():
        try:
            for ns in namespaces:
                system.start_rig(ns, args.lockstep, args.sim_params, args.controller_params,
                                 scheduling)
            print(f'dcmotor bringup: {len(system.children)} nodes started; Ctrl-C stops them',
                  flush=True)
            child, code = system.serve(lambda child, code: True)
            log(f'{child.name} (pid {child.pid}) {sv.exit_text(code)}; stopping the others')
            system.stop()
            return 1
        except KeyboardInterrupt as exc:
            codes = system.stop()  # SIGTERM: also ends a node still importing, silently
            print(f'dcmotor bringup: stopped by {exc} (exit codes of the nodes {codes})',
                  flush=True)
            return sv.exit_code(exc)
